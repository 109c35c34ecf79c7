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

import errno
import json
import os
import socket
import stat
import tempfile
import time
import warnings
from contextlib import contextmanager
from dataclasses import asdict
from pathlib import Path

CACHE_ENV = "RODFMU_CACHE_DIR"          # the one variable: API, CLI and FMU
OLD_CACHE_ENV = "RODFMU_CACHE"          # read with a DeprecationWarning
STALE_AFTER = 86400.0                   # [s] age after which an unnamed temporary is stale
MAX_TEXT_BYTES = 1 << 20                # a scene or sweep file (TOML) read at most
MAX_NAME_BYTES = 255                    # one component of a path (NAME_MAX of Linux and macOS)


# --- what may be read and what may be written -------------------------------------------------
def read_regular(path, what: str = "input", limit: int = MAX_TEXT_BYTES) -> bytes:
    """The bytes of the regular file ``path``, at most ``limit`` of them; an OSError or a
    ValueError naming ``what`` otherwise. Opened without blocking (a FIFO would wait for a
    writer forever) and checked on the open descriptor (no race with a swapped name), then
    read up to ``limit`` + 1 bytes (a device such as /dev/zero never ends)."""
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    try:
        _require_regular(os.fstat(fd), path, what)
        with os.fdopen(fd, "rb", closefd=False) as fh:
            data = fh.read(limit + 1)
    finally:
        os.close(fd)
    if len(data) > limit:
        raise ValueError(f"{path}: the {what} is larger than {limit} bytes (the limit of a "
                         f"{what}); is it the right file?")
    return data


def check_regular_input(path, what: str = "input", limit: float = None):
    """``path`` as a Path if it is a regular file (after links) of at most ``limit`` bytes,
    else a ValueError naming ``what``: for readers that open by name (h5py)."""
    path = Path(path)
    _require_regular(os.stat(path), path, what)
    if limit is not None and path.stat().st_size > limit:
        raise ValueError(f"{path}: the {what} is {path.stat().st_size} bytes, more than the "
                         f"limit of {limit:.0f}")
    return path


def _require_regular(st, path, what) -> None:
    if not stat.S_ISREG(st.st_mode):
        kind = ("a folder" if stat.S_ISDIR(st.st_mode) else "a FIFO" if stat.S_ISFIFO(st.st_mode)
                else "a device" if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode)
                else "a socket" if stat.S_ISSOCK(st.st_mode) else "not a regular file")
        raise ValueError(f"{path}: the {what} is {kind}, not a regular file; give a file")


def check_output_target(path) -> Path:
    """``path`` as a Path if a file may be written there by a rename: a new name, or an
    existing regular file that is not a symbolic link (no device, FIFO, socket or folder,
    nothing written through a link); a name without NUL and with components of at most
    MAX_NAME_BYTES bytes. A ValueError says why not."""
    text = os.fspath(path)
    if "\x00" in text:
        raise ValueError(f"output {text!r}: a file name cannot contain a NUL character")
    for part in Path(text).parts:
        if len(os.fsencode(part)) > MAX_NAME_BYTES:
            raise ValueError(f"output {text[:60]}...: the name {part[:40]}... is "
                             f"{len(os.fsencode(part))} bytes, more than {MAX_NAME_BYTES}")
    path = Path(text)
    try:
        st = os.lstat(path)
    except (FileNotFoundError, NotADirectoryError):      # a new name (its folder is checked
        return path                                      # by whoever makes it)
    except OSError as exc:
        raise ValueError(f"output {path}: {exc.strerror or exc}") from None
    if stat.S_ISLNK(st.st_mode):
        raise ValueError(f"output {path} is a symbolic link (to {os.readlink(path)}); rodfmu "
                         "does not write through links: give the target's own name")
    if stat.S_ISDIR(st.st_mode):
        raise ValueError(f"output {path} is a folder; give a file name, e.g. {path / 'out.h5'}")
    if not stat.S_ISREG(st.st_mode):
        _require_regular(st, path, "output")
    return path


class NoSpaceError(OSError):
    """The disk filled up while a file was written: the previous file is intact."""


def _no_space(exc: BaseException) -> bool:
    return (getattr(exc, "errno", None) in (errno.ENOSPC, errno.EDQUOT)
            or "No space left" in str(exc) or "Disk quota" in str(exc))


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
    path = check_output_target(path)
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
def atomic_h5(path, copy_of=None):
    """Yield an open ``h5py.File`` that becomes ``path`` only if the block completes.

    The target must be a new name or a regular file (:func:`check_output_target`); the file
    is built whole in a temporary beside it (starting from a copy of ``copy_of``, to edit an
    existing file) and renamed once (:func:`atomic_path`). A full disk raises
    :class:`NoSpaceError` ("no space left ...") with the previous file intact."""
    import h5py
    folder = os.path.dirname(os.path.abspath(os.fspath(check_output_target(path))))
    os.makedirs(folder, exist_ok=True)
    clean_stale_temporaries(folder)
    with atomic_path(path, prefix=_temp_prefix(), suffix=".h5") as tmp:
        if copy_of is not None:
            import shutil
            shutil.copyfile(check_regular_input(copy_of, "results file"), tmp)
        with h5py.File(tmp, "r+" if copy_of is not None else "w") as fh:
            yield fh


@contextmanager
def atomic_path(path, prefix: str = ".tmp-", suffix: str = None):
    """Yield the name of a new temporary file beside ``path`` (for a writer that takes a file
    name: h5py, matplotlib, ffmpeg); it becomes ``path`` by one rename if the block completes:
    flushed (``fsync``), renamed (``os.replace``), the folder flushed. The target must be a new
    name or a regular file (:func:`check_output_target`); a full disk raises
    :class:`NoSpaceError` ("no space left ...") with the previous file intact."""
    path = check_output_target(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=prefix, suffix=path.suffix if suffix is None else suffix,
                               dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)          # mkstemp's 0600 would outlive the rename
        _fsync_path(tmp)                       # the data on disk before the name points at it
        os.replace(tmp, path)
        _fsync_path(path.parent, directory=True)    # and the rename itself
    except BaseException as exc:
        if os.path.exists(tmp):
            os.remove(tmp)
        if isinstance(exc, Exception) and _no_space(exc):
            raise NoSpaceError(errno.ENOSPC, f"no space left on the device writing {path} "
                               f"({exc}); the previous file, if any, is intact") from exc
        raise


def write_text_atomic(path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` by one rename (:func:`atomic_path`)."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


# --- what a results file may hold, and its checksum -----------------------------------------------
MAX_READ_BYTES = 4 * 2 ** 30            # declared bytes of the datasets of one file read at most
CHECKSUM_ATTR = "sha256"                # attribute of a results file: its data's SHA-256
VIEWS_GROUP = "xdmf"                    # derived views (rodfmu.viz.xdmf): virtual rows of itself


class FileCheckError(ValueError):
    """A file refused by :func:`check_h5_structure` or :func:`verify_checksum`."""


def check_h5_structure(fh, path, budget: float = None) -> int:
    """Refuse an HDF5 file whose datasets are not all its own bytes: external links, soft
    links, external raw storage, virtual datasets (but the ``xdmf`` views of this same
    file), datasets that declare more bytes than they store (unallocated chunks read as
    zeros), dtypes other than numbers and bools; and files that declare more than
    ``budget`` bytes (default MAX_READ_BYTES) of data. Returns the declared bytes."""
    import h5py
    budget = MAX_READ_BYTES if budget is None else budget
    total = 0
    stack = [("", fh)]
    while stack:
        prefix, group = stack.pop()
        for name in group:
            where = f"{prefix}{name}"
            link = group.get(name, getlink=True)
            if not isinstance(link, h5py.HardLink):
                raise FileCheckError(f"{path}: /{where} is a {type(link).__name__} (to "
                                     f"{getattr(link, 'filename', '')}:{getattr(link, 'path', '')}"
                                     "); rodfmu reads only what a file holds itself")
            obj = group[name]
            if isinstance(obj, h5py.Group):
                stack.append((where + "/", obj))
            elif isinstance(obj, h5py.Dataset):
                total += _checked_dataset(obj, where, path)
    if total > budget:
        raise FileCheckError(f"{path}: its datasets declare {total / 2 ** 30:.4g} GiB, more "
                             f"than the budget of {budget / 2 ** 30:.4g} GiB "
                             "(rodfmu.io.MAX_READ_BYTES)")
    return total


def _checked_dataset(dset, where, path) -> int:
    if dset.external:
        raise FileCheckError(f"{path}: /{where} keeps its data in external files "
                             f"({dset.external[0][0]}...); refused")
    if dset.is_virtual:
        sources = {m.file_name for m in dset.virtual_sources()}
        if not where.startswith(VIEWS_GROUP + "/") or sources != {"."}:
            raise FileCheckError(f"{path}: /{where} is a virtual dataset (sources "
                                 f"{sorted(sources)[:2]}); refused")
        return 0                                    # its bytes are counted where they are
    if dset.dtype.kind not in "biuf":
        raise FileCheckError(f"{path}: /{where} has dtype {dset.dtype}; a results file holds "
                             "numbers")
    declared = dset.size * dset.dtype.itemsize
    if declared > MAX_READ_BYTES:
        raise FileCheckError(f"{path}: /{where} declares shape {dset.shape}, "
                             f"{declared / 2 ** 30:.4g} GiB, more than the budget of "
                             f"{MAX_READ_BYTES / 2 ** 30:.4g} GiB (rodfmu.io.MAX_READ_BYTES)")
    if dset.id.get_create_plist().get_nfilters() == 0 and dset.id.get_storage_size() < declared:
        raise FileCheckError(f"{path}: /{where} declares {declared} bytes (shape "
                             f"{dset.shape}) but stores {dset.id.get_storage_size()}: the rest "
                             "would read as fill values; refused")
    return declared


def _checksummed(fh) -> list:
    names = [f"results/{k}" for k in sorted(fh["results"])] if "results" in fh else []
    return names + [k for k in ("state", "rates") if k in fh]


def data_checksum(fh) -> str:
    """SHA-256 (hex) of a results file's data: every ``results/*`` dataset, ``state`` and
    ``rates`` (name, dtype, shape and little-endian bytes of each) and the ``scene``
    attribute. The ``xdmf`` views are derived from these and not covered."""
    import hashlib

    import numpy as np
    h = hashlib.sha256(b"rodfmu-results-1\0")
    for name in _checksummed(fh):
        arr = np.ascontiguousarray(fh[name][()])
        arr = arr.astype(arr.dtype.newbyteorder("<"), copy=False)
        h.update(f"{name}\0{arr.dtype.str}\0{arr.shape}\0".encode())
        h.update(arr.tobytes())
    scene = fh.attrs.get("scene", "")
    h.update(b"scene\0" + (scene.encode() if isinstance(scene, str) else bytes(scene)))
    return h.hexdigest()


def verify_checksum(fh, path) -> None:
    """A FileCheckError unless the file's ``sha256`` attribute is the checksum of its data."""
    stored = fh.attrs.get(CHECKSUM_ATTR)
    if stored is None:
        raise FileCheckError(f"{path} has no checksum of its data (written before rodfmu "
                             "checksummed its results, or not by rodfmu): pass --no-verify (verify=False) to read it anyway")
    if data_checksum(fh) != (stored if isinstance(stored, str) else str(stored)):
        raise FileCheckError(f"{path}: its data do not match their checksum (the file was "
                             "damaged or changed after rodfmu wrote it); pass --no-verify "
                             "(verify=False) to read it anyway")


def scene_json(scene) -> str:
    """The scene as JSON (driven-end callables are named, not serialised)."""
    def default(obj):
        return getattr(obj, "__qualname__", repr(obj))
    return json.dumps(asdict(scene), default=default, sort_keys=True)


def save_simulation(sim, path, interrupted: str = "", also=None) -> None:
    """Results (one dataset per output), final state and rates, the scene as JSON, and the
    SHA-256 of these (:func:`data_checksum`, attribute ``sha256``, checked on read).

    ``interrupted`` (e.g. "SIGTERM at t = 1.2 s") is stored as the attribute
    ``interrupted``: the file then holds the results up to that time only. ``also(fh, path)``
    adds to the open temporary file before its rename (the ``xdmf`` views of
    :func:`rodfmu.viz.xdmf.add_views`), so the file appears whole or not at all.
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
        fh.attrs[CHECKSUM_ATTR] = data_checksum(fh)
        if also is not None:
            also(fh, path)
