"""The FMU's runtime loader: the bundled rodfmu, imported from a stable, verified copy.

``fmu_build/build.py`` writes this file into the FMU's ``resources/`` as a top-level
module (``rodfmu_fmu_loader_<tag>``) and stamps :data:`BUNDLE` in that copy; the slave
(:mod:`rodfmu.fmu.slave`, also top-level there as ``rodfmu_slave_<tag>``) imports it.
Standard library only: it runs before any of rodfmu is imported.

- The package is bundled under a version-unique name (``rodfmu_v<version>_<hash>``).
  Python shares ``sys.modules`` between all FMUs of a process, so a unique name is what
  keeps an FMU of one rodfmu version from running another version's code.
- numba (0.68) finds a function's on-disk cache by the folder of its source file
  (``__pycache__`` next to it, or a sub-folder of ``NUMBA_CACHE_DIR`` named by a hash of
  that folder's path), and importers extract an FMU to a fresh temporary folder each
  time: a new folder, a cold cache. So the package is imported, not from ``resources/``,
  but from a stable copy in a per-user cache folder (:func:`cache_root`), verified
  against the content hash stamped at build time. numba then caches next to that copy
  (or under ``NUMBA_CACHE_DIR`` if the host set it, still keyed by the stable path), and
  the second process finds a warm cache, whatever the extraction folder.
"""
from __future__ import annotations

import hashlib
import importlib
import importlib.util
import io
import os
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

# Stamped by fmu_build/build.py into the bundled copy of this file; None here = not built.
BUNDLE: dict = {"package": None, "version": None, "sha256": None, "tag": None}


# --- the bundled package: a stable, verified copy in a per-user cache folder -------------------
_LOAD_LOCK = threading.Lock()


def tree_sha256(folder) -> str:
    """SHA-256 over the relative paths and contents of the files of a package tree.

    Caches (``__pycache__``, numba's files) and dotfiles are left out: they change
    while the code does not.
    """
    folder = Path(folder)
    digest = hashlib.sha256()
    for path in sorted(folder.rglob("*")):
        rel = path.relative_to(folder)
        if (path.is_dir() or "__pycache__" in rel.parts
                or any(p.startswith(".") for p in rel.parts) or path.suffix == ".pyc"):
            continue
        digest.update(rel.as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


_RULE: dict = {}


def _cache_rule():
    """The bundled ``rodfmu.io`` (standard library only at import), loaded by its path: the
    one cache-folder rule of the API, the CLI and the FMU, before the bundle is imported.
    An unbuilt loader (tests) uses ``rodfmu/io.py`` of its own package."""
    if "module" not in _RULE:
        here = Path(__file__).resolve().parent
        files = ([here / BUNDLE["package"] / "io.py"] if BUNDLE["package"] else []) + [
            here.parent / "io.py"]                      # rodfmu/fmu/loader.py, unbuilt
        path = next((f for f in files if f.is_file()), None)
        if path is None:
            raise RuntimeError(f"RodFMU: the cache rule (rodfmu/io.py) is missing from {here}: "
                               "the FMU is damaged; rebuild it (make fmu)")
        name = f"_rodfmu_cache_rule_{BUNDLE['tag'] or 'unbuilt'}"
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        _RULE["module"] = module
    return _RULE["module"]


def cache_root() -> Path:
    """Per-user folder for bundled code, numba's cache and base states: ``rodfmu.io.cache_root``
    (``$RODFMU_CACHE_DIR``, else ``$XDG_CACHE_HOME/rodfmu`` or ``~/.cache/rodfmu``, else a
    private folder in the temp folder; as a last resort a fresh temporary folder, and then
    every process compiles again)."""
    return _cache_rule().cache_root()


def _discard_damaged_numba_cache(package_dir: Path) -> list:
    """Remove numba cache files (``*.nbi`` index, ``*.nbc`` data) of the bundle that are not
    whole pickles, so that numba compiles those functions again instead of failing.

    The check walks the opcodes (``pickletools.genops``): it executes nothing, and it finds
    truncation and garbled opcodes or strings (numba raises EOFError, UnpicklingError or
    UnicodeDecodeError on these). Damage inside the compiled code's bytes is not seen here.
    Returns the files removed.
    """
    import pickletools
    folders = [d / "__pycache__" for d in [package_dir, *package_dir.rglob("*")] if d.is_dir()]
    numba_dir = os.environ.get("NUMBA_CACHE_DIR")
    if numba_dir:       # numba's user cache: a sub-folder per source folder (numba 0.5x-0.6x)
        try:
            from numba.core.caching import _CacheLocator
            folders += [Path(numba_dir) / _CacheLocator.get_suitable_cache_subpath(
                str(d / "x.py")) for d in [package_dir, *package_dir.rglob("*")] if d.is_dir()]
        except (ImportError, AttributeError):
            pass

    def whole(data: bytes, count: int) -> bool:
        stream = io.BytesIO(data)
        try:
            for _ in range(count):
                for _op in pickletools.genops(stream):
                    pass
        except Exception:
            return False
        return stream.tell() == len(data) if count == 2 else True

    removed = []
    for folder in folders:
        if not folder.is_dir():
            continue
        for index in folder.glob("*.nbi"):
            base = index.name[:-len(".nbi")]
            data_files = list(folder.glob(glob_escape(base) + ".*.nbc"))
            try:
                ok = whole(index.read_bytes(), 2) and all(whole(f.read_bytes(), 1)
                                                          for f in data_files)
            except OSError:
                continue
            if not ok:
                for f in [index, *data_files]:
                    try:
                        f.unlink()
                        removed.append(f)
                    except OSError:
                        pass
    return removed


def glob_escape(text: str) -> str:
    return "".join(f"[{c}]" if c in "*?[" else c for c in text)


def _install_copy(src: Path, dest: Path, sha: str) -> None:
    """Copy the package ``src`` to ``dest`` atomically (temp folder + rename), verified.

    Temporary and stale folders that killed installers left behind (older than an hour)
    are removed first."""
    for left in [*dest.parent.glob(".tmp-*"), *dest.parent.glob(".stale-*")]:
        try:
            if left.is_dir() and time.time() - left.stat().st_mtime > 3600:
                shutil.rmtree(left, ignore_errors=True)
        except OSError:
            pass
    tmp = Path(tempfile.mkdtemp(prefix=".tmp-", dir=dest.parent))
    try:
        shutil.copytree(src, tmp / "pkg", ignore=shutil.ignore_patterns("__pycache__"))
        if tree_sha256(tmp / "pkg") != sha:
            raise RuntimeError(f"RodFMU: the bundled package in {src} does not match the hash "
                               "stamped at build time: the FMU is damaged; rebuild it (make fmu)")
        if dest.exists():   # a stale or damaged copy: move it aside atomically, then delete
            stale = Path(tempfile.mkdtemp(prefix=".stale-", dir=dest.parent))
            os.replace(dest, stale / "pkg")
            shutil.rmtree(stale, ignore_errors=True)
        try:
            os.rename(tmp / "pkg", dest)
        except OSError:     # another process installed it first: fine if it verifies
            if not dest.exists() or tree_sha256(dest) != sha:
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def load_bundle(resources) -> Any:
    """Import the bundled rodfmu (stamped name) from its stable copy; returns the module.

    Refuses with a clear error if the code found is not the code this FMU was
    built with (version or content hash).
    """
    package, sha = BUNDLE["package"], BUNDLE["sha256"]
    if package is None:
        raise RuntimeError("RodFMU: this slave file was not stamped by fmu_build/build.py; "
                           "build the FMU with `make fmu`")
    with _LOAD_LOCK:
        module = sys.modules.get(package)
        if module is None:
            dest = cache_root() / f"bundle-{BUNDLE['tag']}" / package
            dest.parent.mkdir(parents=True, exist_ok=True)
            if not dest.is_dir() or tree_sha256(dest) != sha:
                _install_copy(Path(resources) / package, dest, sha)
            _discard_damaged_numba_cache(dest)      # damaged cache files: compile again
            module = _import_from(package, dest)
        if getattr(module, "__version__", None) != BUNDLE["version"]:
            raise RuntimeError(f"RodFMU: module {package} reports rodfmu version "
                               f"{getattr(module, '__version__', None)!r}, this FMU was built "
                               f"from {BUNDLE['version']!r}; refusing to run mismatched code")
        return module


def _import_from(package: str, folder: Path):
    """Import ``folder`` as the package ``package`` without touching ``sys.path``."""
    spec = importlib.util.spec_from_file_location(
        package, folder / "__init__.py", submodule_search_locations=[str(folder)])
    module = importlib.util.module_from_spec(spec)
    sys.modules[package] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        for name in [n for n in sys.modules if n == package or n.startswith(package + ".")]:
            del sys.modules[name]
        raise
    return module
