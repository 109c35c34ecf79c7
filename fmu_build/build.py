"""Build ``build/RodFMU.fmu``: the RodFMU slave plus a version-unique copy of rodfmu.

    python fmu_build/build.py [--dest build/RodFMU.fmu] [--if-stale]

The bundled package is renamed ``rodfmu_v<version>_<hash>`` (``<hash>``: the
first 12 hex digits of a SHA-256 over the package files and the loader source).
The slave (``rodfmu/fmu/slave.py``), its runtime loader (``rodfmu/fmu/loader.py``) and its
pythonfmu workarounds (``rodfmu/fmu/completion.py``)
become the top-level modules ``rodfmu_slave_<same>``, ``rodfmu_fmu_loader_<same>`` and
``rodfmu_fmu_completion_<same>`` of ``resources/``; the loader's :data:`~rodfmu.fmu.loader.BUNDLE` is stamped with these
names and the package hash. All FMUs of a host process share one ``sys.modules``:
distinct names keep two builds from ever running each other's code, and identical
builds share one import (the same code).

rodfmu imports its own modules relatively, so renaming the top folder is all the
renaming there is; the build refuses a package with an absolute
``import rodfmu`` (it would escape the bundle).

The FMU's binary is RodFMU's own FMI 2.0 face (``fmu_build/native``), compiled here with
the system C compiler for the Python running this script; pythonfmu's export library is
not shipped (see docs/fmu.md, "The native FMI face"). ``--warm`` then runs the new FMU
once so that numba compiles its kernels into the user's cache at build time.
"""
from __future__ import annotations

import argparse
import ast
import hashlib
import json
import os
import re
import subprocess
import shutil
import sys
import tempfile
import zipfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
PACKAGE = ROOT / "rodfmu"
DEFAULT_DEST = ROOT / "build" / "RodFMU.fmu"
_STAMP_LINE = 'BUNDLE: dict = {"package": None, "version": None, "sha256": None, "tag": None}'
_ABSOLUTE_IMPORT = re.compile(r"^\s*(from\s+rodfmu[\s.]|import\s+rodfmu\b)", re.M)

sys.path.insert(0, str(HERE))
from native import compile as native  # noqa: E402  (the FMI face: fmu_build/native)


def _load_loader():
    """rodfmu/fmu/loader.py by its path (standard library only: rodfmu is not imported)."""
    import importlib.util
    spec = importlib.util.spec_from_file_location("_rodfmu_build_loader",
                                                  PACKAGE / "fmu" / "loader.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


tree_sha256 = _load_loader().tree_sha256      # the FMU checks with the same function

NATIVE_STAMP = "resources/native_build.json"    # what the FMU's binaries were built for


def package_version(package_dir: Path) -> str:
    """``__version__`` of the package, read from its ``__init__.py`` without importing it."""
    tree = ast.parse((package_dir / "__init__.py").read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "__version__"
                                                for t in node.targets):
            return ast.literal_eval(node.value)
    raise ValueError(f"{package_dir}/__init__.py defines no __version__")


def bundle_identity(package_dir: Path = PACKAGE) -> dict:
    """Names and hashes of the bundle the current sources give (see the module docstring)."""
    package_dir = Path(package_dir)
    version = package_version(package_dir)
    sha = tree_sha256(package_dir)
    loader = (package_dir / "fmu" / "loader.py").read_bytes()
    tag_hash = hashlib.sha256(sha.encode() + b"\0" + loader).hexdigest()[:12]
    tag = f"v{re.sub(r'[^0-9A-Za-z]', '_', version)}_{tag_hash}"
    return {"package": f"rodfmu_{tag}", "version": version, "sha256": sha, "tag": tag,
            "slave_module": f"rodfmu_slave_{tag}", "loader_module": f"rodfmu_fmu_loader_{tag}",
            "completion_module": f"rodfmu_fmu_completion_{tag}"}


def _check_relative_imports(package_dir: Path) -> None:
    for path in sorted(package_dir.rglob("*.py")):
        if _ABSOLUTE_IMPORT.search(path.read_text()):
            raise ValueError(f"{path}: absolute 'import rodfmu' would escape the bundle; "
                             "use a relative import")


def _stamped_loader(package_dir: Path, identity: dict) -> str:
    path = package_dir / "fmu" / "loader.py"
    source = path.read_text()
    if source.count(_STAMP_LINE) != 1:
        raise ValueError(f"{path}: the BUNDLE line to stamp was not found exactly once")
    stamp = {k: identity[k] for k in ("package", "version", "sha256", "tag")}
    return source.replace(_STAMP_LINE, f"BUNDLE: dict = {stamp!r}")


def build_fmu(dest=DEFAULT_DEST, package_dir=PACKAGE) -> Path:
    """Write the FMU to ``dest`` (folder or ``.fmu`` path) and return its path."""
    from pythonfmu.builder import FmuBuilder

    package_dir = Path(package_dir).resolve()
    _check_relative_imports(package_dir)
    native.compiler(), native.python_facts()     # say what is missing before anything else
    identity = bundle_identity(package_dir)
    dest = Path(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="rodfmu-build-") as tmp:
        tmp = Path(tmp)
        script = tmp / f"{identity['slave_module']}.py"
        script.write_text((package_dir / "fmu" / "slave.py").read_text())
        loader = tmp / f"{identity['loader_module']}.py"
        loader.write_text(_stamped_loader(package_dir, identity))
        completion = tmp / f"{identity['completion_module']}.py"     # pythonfmu workarounds
        completion.write_text((package_dir / "fmu" / "completion.py").read_text())
        bundled = tmp / identity["package"]
        shutil.copytree(package_dir, bundled,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc", ".*"))
        if tree_sha256(bundled) != identity["sha256"]:
            raise RuntimeError("the copied package does not match its hash (files changing "
                               "during the build?)")
        try:
            path = FmuBuilder.build_FMU(script, dest=dest, project_files=[bundled, loader, completion],
                                        canGetAndSetFMUstate=True, canSerializeFMUstate=True)
        finally:
            # the builder imports the slave from tmp and leaves it on sys.path / sys.modules
            for name in ("slave_module", "loader_module", "completion_module"):
                sys.modules.pop(identity[name], None)
            while str(tmp) in sys.path:
                sys.path.remove(str(tmp))
    install_native_face(Path(path))
    from cross_check import add_documentation   # documentation/index.html, from the XML
    add_documentation(Path(path))
    return Path(path)


def install_native_face(fmu: Path) -> None:
    """Replace pythonfmu's export libraries in ``fmu`` by RodFMU's FMI face, compiled here."""
    with zipfile.ZipFile(fmu) as zf:
        kept = [(info, zf.read(info)) for info in zf.infolist()
                if not info.filename.startswith("binaries/") and info.filename != NATIVE_STAMP]
        guid = re.search(rb'\bguid="([^"]+)"', zf.read("modelDescription.xml")).group(1)
    with tempfile.TemporaryDirectory(prefix="rodfmu-native-") as tmp:
        libraries = native.compile_face(tmp, guid.decode())
        folder = native.platform_folder()
        partial = fmu.with_name(fmu.name + ".partial")
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as zf:
            for info, data in kept:
                zf.writestr(info, data)
            for library in libraries:
                zf.write(library, f"binaries/{folder}/{library.name}")
            zf.writestr(NATIVE_STAMP, json.dumps(native.describe(), indent=1) + "\n")
        os.replace(partial, fmu)


WARM_SCENE: dict = {}    # the FMU's defaults: their base state is cached too


def warm_cache(fmu: Path) -> float:
    """Run ``fmu`` once in a new process (default cache folder): numba compiles its kernels
    now, not in a user's first fmi2ExitInitializationMode. Returns the wall time [s]."""
    import time
    code = ("import sys, json; from fmpy import simulate_fmu; "
            "simulate_fmu(sys.argv[1], start_values=json.loads(sys.argv[2]), stop_time=0.1, "
            "output_interval=0.05)")
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", code, str(fmu), json.dumps(WARM_SCENE)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"warming the cache with {fmu} failed:\n{done.stderr[-3000:]}")
    return time.perf_counter() - start


def is_current(fmu: Path, package_dir: Path = PACKAGE) -> bool:
    """True if ``fmu`` exists and was built from the current sources."""
    if not Path(fmu).is_file():
        return False
    identity = bundle_identity(Path(package_dir))
    names = [f"resources/{identity[k]}.py" for k in ("slave_module", "loader_module", "completion_module")]
    with zipfile.ZipFile(fmu) as zf:
        if not all(n in zf.namelist() for n in names) or NATIVE_STAMP not in zf.namelist():
            return False
        stamp = json.loads(zf.read(NATIVE_STAMP))
    return (stamp.get("native_sha256") == native.sources_sha256()
            and stamp.get("python_full") == sys.version.split()[0])


def ensure_fmu(dest=DEFAULT_DEST) -> Path:
    """Build ``dest`` unless it is already built from the current sources."""
    dest = Path(dest)
    return dest if is_current(dest) else build_fmu(dest)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dest", default=str(DEFAULT_DEST), help="FMU path (default: %(default)s)")
    parser.add_argument("--if-stale", action="store_true",
                        help="do nothing if the FMU is already built from the current sources")
    parser.add_argument("--warm", action="store_true",
                        help="after building, run the FMU once so numba's cache is warm")
    args = parser.parse_args(argv)
    try:
        stale = not (args.if_stale and is_current(Path(args.dest)))
        path = build_fmu(args.dest) if stale else Path(args.dest)
    except native.NativeBuildError as err:
        print(err, file=sys.stderr)
        return 2
    print(f"{path}  ({bundle_identity()['package']})")
    if args.warm and stale:
        print("warming numba's cache (compiles once: 0.5-1.5 min) ...", flush=True)
        print(f"  done in {warm_cache(path):.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
