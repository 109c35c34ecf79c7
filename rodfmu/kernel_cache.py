"""numba's cache of rodfmu's kernels: used only from a folder that is the user's own, and
only the files rodfmu wrote there.

numba (``@njit(cache=True)``) keeps each compiled kernel as an index (``*.nbi``) and data
(``*.nbc``) file and loads them with :mod:`pickle`: a cache file can run code. So, before
rodfmu's kernels are defined (``rodfmu/__init__.py`` calls :func:`guard` first):

1. every folder numba would use for rodfmu's modules (``__pycache__`` beside the sources, or
   under ``$NUMBA_CACHE_DIR``) must be owned by this user and not writable by group or
   others, and not a link; if one is not, numba is pointed at a private folder,
   ``<rodfmu cache>/numba`` (mode 0700), for this process;
2. when numba writes a kernel file there, its SHA-256 goes into the folder's manifest
   ``rodfmu-kernels.json`` (under a lock, by one rename);
3. when numba reads one, the bytes are read once, hashed, and unpickled only if the manifest
   lists that hash; a file it does not list (written by something else, or changed since)
   is treated as absent: numba compiles the kernel again and overwrites it.

What this does not do (docs/reliability.md): it is not a signature. Whoever can write the
folder as this user can write the manifest too; the check keeps out files that other
users, other tools or a copied cache put there, and damage, not this user's own processes.
The FMU's copy of rodfmu has its own kernels and checks (rodfmu.fmu).
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
import stat
import tempfile
from pathlib import Path
from typing import Optional

try:
    import fcntl
except ImportError:            # Windows: the manifest's updates are not serialized
    fcntl = None

MANIFEST = "rodfmu-kernels.json"
LOCK = ".rodfmu-kernels.lock"
FORMAT = "rodfmu-kernels-1"


def folder_problem(folder: Path) -> Optional[str]:
    """Why ``folder`` may not hold rodfmu's kernels (None if it may): a link, another owner,
    writable by group or others. A folder that does not exist yet is fine (numba makes it
    with this user's umask; it is checked again at the next start)."""
    try:
        st = os.lstat(folder)
    except FileNotFoundError:
        return None
    if stat.S_ISLNK(st.st_mode):
        return f"{folder} is a symbolic link"
    if hasattr(os, "getuid") and st.st_uid != os.getuid():
        return f"{folder} belongs to uid {st.st_uid}, not to this user ({os.getuid()})"
    if st.st_mode & 0o022:
        return f"{folder} is writable by group or others (mode {stat.S_IMODE(st.st_mode):o})"
    return None


def read_manifest(folder: Path) -> dict:
    """{file name: SHA-256} of the folder's manifest ({} if absent or not one)."""
    try:
        data = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    files = data.get("files") if isinstance(data, dict) and data.get("format") == FORMAT \
        else None
    return {k: v for k, v in files.items() if isinstance(v, str)} if isinstance(files, dict) \
        else {}


def record(path: Path) -> None:
    """Put the SHA-256 of the kernel file ``path`` (just written by numba) in its folder's
    manifest: read, update and replace under an exclusive lock (concurrent processes)."""
    folder = path.parent
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    with open(folder / LOCK, "a+b") as lock:
        if fcntl is not None:
            fcntl.flock(lock, fcntl.LOCK_EX)
        files = read_manifest(folder)
        files[path.name] = digest
        fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".json", dir=folder)
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                json.dump({"format": FORMAT, "files": files}, fh, indent=0, sort_keys=True)
            os.replace(tmp, folder / MANIFEST)
        except BaseException:
            if os.path.exists(tmp):
                os.remove(tmp)
            raise


def verified_bytes(path: Path) -> Optional[bytes]:
    """The bytes of the kernel file ``path`` if its folder's manifest lists their SHA-256,
    else None (absent, not a regular file, unlisted or changed). Read once: what is hashed
    is what numba unpickles."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError:
        return None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            return None
        with os.fdopen(fd, "rb", closefd=False) as fh:
            data = fh.read()
    finally:
        os.close(fd)
    listed = read_manifest(path.parent).get(path.name)
    return data if listed == hashlib.sha256(data).hexdigest() else None


_GUARDED: set = set()          # folders whose kernel files the hooks check


def _guarded(path) -> bool:
    return Path(path).parent in _GUARDED


def install_hooks() -> None:
    """Route numba's reads and writes of cache files in the guarded folders through
    :func:`verified_bytes` and :func:`record` (numba.core.caching.IndexDataCacheFile; the
    files of other packages are left to numba)."""
    import io
    import pickle

    from numba.core import caching
    cls = caching.IndexDataCacheFile
    if getattr(cls, "_rodfmu_checked", False):
        return
    open_for_write, load_index, load_data = cls._open_for_write, cls._load_index, cls._load_data

    @contextlib.contextmanager
    def _open_for_write(self, filepath):
        with open_for_write(self, filepath) as fh:
            yield fh
        if _guarded(filepath):
            record(Path(filepath))

    def _load_index(self):
        if not _guarded(self._index_path):
            return load_index(self)
        data = verified_bytes(Path(self._index_path))
        if data is None:
            return {}                      # as numba does for a missing index: compile
        stream = io.BytesIO(data)
        if pickle.load(stream) != self._version:
            return {}
        stamp, overloads = pickle.loads(stream.read())
        return overloads if stamp == self._source_stamp else {}

    def _load_data(self, name):
        path = self._data_path(name)
        if not _guarded(path):
            return load_data(self, name)
        data = verified_bytes(Path(path))
        if data is None:                   # numba's load() treats OSError as a miss
            raise OSError(f"{path}: not in {MANIFEST}")
        return pickle.loads(data)

    cls._open_for_write, cls._load_index, cls._load_data = (_open_for_write, _load_index,
                                                            _load_data)
    cls._rodfmu_checked = True


def cache_folders(package_dir: Path) -> list:
    """The folders numba would keep the kernels of ``package_dir``'s modules in (its own
    locators, in their order: ``$NUMBA_CACHE_DIR``, then ``__pycache__`` beside the source)."""
    from numba.core import caching

    def probe():            # a function object: the locators read its first line number
        return None
    folders = set()
    for source in sorted(package_dir.rglob("*.py")):
        for cls in caching.CacheImpl._locator_classes:
            try:
                locator = cls.from_function(probe, str(source))
            except Exception:        # a locator that cannot handle this file
                locator = None
            if locator is not None:
                folders.add(Path(locator.get_cache_path()))
                break
    return sorted(folders)


def guard(package_dir: Path) -> dict:
    """Apply rules 1–3 of the module docstring to the kernels of ``package_dir`` (before its
    jitted modules are imported). Returns {"folders", "redirected"} (the first problem
    found, or None)."""
    from numba.core import config

    from .io import cache_root
    folders = cache_folders(package_dir)
    problems = [p for p in map(folder_problem, folders) if p]
    redirected = None
    if problems:
        private = cache_root() / "numba"
        private.mkdir(mode=0o700, parents=True, exist_ok=True)
        os.chmod(private, 0o700)
        config.CACHE_DIR = str(private)
        redirected = problems[0]
        folders = [f for f in cache_folders(package_dir) if not folder_problem(f)]
    _GUARDED.update(folders)
    install_hooks()
    return {"folders": folders, "redirected": redirected}
