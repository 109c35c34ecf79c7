"""Files and folders: HDF5 written atomically, the output check, the one cache folder.

An HDF5 file is written to a temp file in the same folder, flushed to disk
(``fsync``), then renamed over the target (``os.replace``) and the folder entry is
flushed too: a crash or a kill at any moment leaves the previous file (or none), never
a partial one. The temp file is named ``.tmp-<host>-<pid>-<random>.h5``, so a later
writer in the same folder removes the temporaries of writers that died (same host, a pid
that no longer exists) and those older than a day of the old naming.

This module imports only the standard library at import time (h5py when writing), so
the FMU's loader can use :func:`cache_root` before it imports the rest of rodfmu.
"""
from __future__ import annotations

import json
import os
import socket
import tempfile
import time
import warnings
from contextlib import contextmanager
from dataclasses import asdict
from pathlib import Path

CACHE_ENV = "RODFMU_CACHE_DIR"          # the one variable: API, CLI and FMU
OLD_CACHE_ENV = "RODFMU_CACHE"          # read with a DeprecationWarning
STALE_AFTER = 86400.0                   # [s] age after which an unnamed temporary is stale


# --- the one cache folder -----------------------------------------------------------------------
def _usable_folder(path: Path, private: bool = False) -> bool:
    """True if ``path`` exists or can be made, and a file can be written in it."""
    try:
        path.mkdir(mode=0o700, parents=True, exist_ok=True)
        if private and hasattr(os, "getuid"):   # a shared temp folder (POSIX): only one we
            st = path.stat()                   # own and nobody else can write
            if st.st_uid != os.getuid() or st.st_mode & 0o022:
                return False
        fd, probe = tempfile.mkstemp(dir=path, prefix=".probe-")
        os.close(fd)
        os.remove(probe)
        return True
    except OSError:
        return False


def cache_root() -> Path:
    """Per-user folder for base states, and for the FMU its bundled code and numba's cache.

    ``$RODFMU_CACHE_DIR`` if set (``$RODFMU_CACHE``, the API's old name, still works with a
    DeprecationWarning), else ``$XDG_CACHE_HOME/rodfmu`` or ``~/.cache/rodfmu``; if none of
    these is writable (e.g. HOME read-only), ``<tempdir>/rodfmu-cache-<uid>`` (private to
    the user), and as a last resort a fresh temporary folder.
    """
    candidates = []
    if os.environ.get(CACHE_ENV):
        candidates.append(Path(os.environ[CACHE_ENV]))
    elif os.environ.get(OLD_CACHE_ENV):
        warnings.warn(f"${OLD_CACHE_ENV} is deprecated: set ${CACHE_ENV} (one variable for the "
                      "Python API, the CLI and the FMU)", DeprecationWarning, stacklevel=2)
        candidates.append(Path(os.environ[OLD_CACHE_ENV]))
    xdg = os.environ.get("XDG_CACHE_HOME")
    try:
        candidates.append(Path(xdg) / "rodfmu" if xdg else Path.home() / ".cache" / "rodfmu")
    except RuntimeError:        # no HOME and no password entry
        pass
    for path in candidates:
        if _usable_folder(path):
            return path
    user = os.getuid() if hasattr(os, "getuid") else os.environ.get("USERNAME", "user")
    shared_tmp = Path(tempfile.gettempdir()) / f"rodfmu-cache-{user}"
    if _usable_folder(shared_tmp, private=True):
        return shared_tmp
    return Path(tempfile.mkdtemp(prefix="rodfmu-cache-"))


def numba_cache_files() -> list:
    """numba's compiled kernels of rodfmu (``*.nbi`` index and ``*.nbc`` data files): in the
    ``__pycache__`` folders of this package and of the FMU's unpacked copies of it
    (``cache_root()/bundle-*``). Base states are not among them. ``make clean`` deletes these;
    numba compiles again on first use (about 10 s of CPU, docs/performance.md). A folder a
    user named in ``$NUMBA_CACHE_DIR`` is theirs to empty."""
    roots = [Path(__file__).resolve().parent]
    cache = cache_root()
    roots += sorted(p for p in cache.glob("bundle-*") if p.is_dir())
    found = []
    for root in roots:
        for pattern in ("*.nbi", "*.nbc"):
            found += [p for p in root.rglob(pattern) if p.parent.name == "__pycache__"]
    return sorted(found)


# --- output files ---------------------------------------------------------------------------------
def check_output_path(path) -> Path:
    """Refuse, before any work, an output path that cannot be written: a folder, a file in
    a folder that cannot be made or written. Raises ValueError saying why."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"output {path} is a folder; give a file name, e.g. {path / 'out.h5'}")
    folder = path.parent if str(path.parent) else Path(".")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"output {path}: cannot make the folder {folder}: "
                         f"{exc.strerror or exc}") from None
    if not folder.is_dir():
        raise ValueError(f"output {path}: {folder} is not a folder")
    try:
        fd, probe = tempfile.mkstemp(prefix=".probe-", dir=folder)
        os.close(fd)
        os.remove(probe)
    except OSError as exc:
        raise ValueError(f"output {path}: cannot write in {folder}: "
                         f"{exc.strerror or exc}") from None
    if path.exists() and not os.access(path, os.W_OK) and not os.access(folder, os.W_OK):
        raise ValueError(f"output {path} exists and cannot be replaced")
    return path


def _temp_prefix() -> str:
    host = socket.gethostname().replace("-", "_")[:40] or "host"
    return f".tmp-{host}-{os.getpid()}-"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):
        return True
    return True


def clean_stale_temporaries(folder) -> list:
    """Remove the ``.tmp-*.h5`` files of writers that died; return the paths removed.

    A temporary of this naming is stale when its writer ran on this host and its pid is
    gone; one of any other naming (older rodfmu) when it is older than a day.
    """
    folder = Path(folder)
    removed = []
    host = socket.gethostname().replace("-", "_")[:40] or "host"
    try:
        entries = list(folder.glob(".tmp-*.h5"))
    except OSError:
        return removed
    now = time.time()
    for tmp in entries:
        parts = tmp.name[len(".tmp-"):].split("-")
        try:
            if len(parts) >= 3 and parts[1].isdigit():
                stale = parts[0] == host and not _pid_alive(int(parts[1]))
            else:
                stale = now - tmp.stat().st_mtime > STALE_AFTER
            if stale:
                tmp.unlink()
                removed.append(tmp)
        except OSError:
            continue
    return removed


def _fsync_path(path, directory=False) -> None:
    flags = os.O_RDONLY | (getattr(os, "O_DIRECTORY", 0) if directory else 0)
    try:
        fd = os.open(path, flags)
    except OSError:
        if directory:
            return          # some systems cannot open a folder: nothing to flush then
        raise
    try:
        os.fsync(fd)
    except OSError:
        if not directory:
            raise
    finally:
        os.close(fd)


@contextmanager
def atomic_h5(path):
    """Yield an open ``h5py.File`` that becomes ``path`` only if the block completes."""
    import h5py
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    clean_stale_temporaries(folder)
    fd, tmp = tempfile.mkstemp(prefix=_temp_prefix(), suffix=".h5", dir=folder)
    os.close(fd)
    try:
        with h5py.File(tmp, "w") as fh:
            yield fh
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)          # mkstemp's 0600 would outlive the rename
        _fsync_path(tmp)                       # the data on disk before the name points at it
        os.replace(tmp, path)
        _fsync_path(folder, directory=True)    # and the rename itself
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def scene_json(scene) -> str:
    """The scene as JSON (driven-end callables are named, not serialised)."""
    def default(obj):
        return getattr(obj, "__qualname__", repr(obj))
    return json.dumps(asdict(scene), default=default, sort_keys=True)


def save_simulation(sim, path, interrupted: str = "") -> None:
    """Results (one dataset per output), final state and rates, the scene as JSON.

    ``interrupted`` (e.g. "SIGTERM at t = 1.2 s") is stored as the attribute
    ``interrupted``: the file then holds the results up to that time only.
    """
    import numpy as np
    with atomic_h5(path) as fh:
        grp = fh.create_group("results")
        for key, value in sim.results.items():
            grp.create_dataset(key, data=np.asarray(value))
        fh.create_dataset("state", data=sim.y)
        fh.create_dataset("rates", data=sim.yd)
        fh.attrs["t"] = sim.t
        fh.attrs["scene"] = scene_json(sim.scene)
        fh.attrs["n_steps"] = sim.n_steps
        fh.attrs["n_newton"] = sim.n_newton
        fh.attrs["n_rejected"] = sim.n_rejected
        if interrupted:
            fh.attrs["interrupted"] = interrupted
