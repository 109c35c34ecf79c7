"""Announcements of the waits a user would otherwise sit through in silence.

Two steps can take longer than a couple of seconds before anything else is printed: numba
compiling the numerical kernels (the first run after an install or an update of rodfmu) and
the construction of a base state that is not cached yet. Each announces itself once, with
what is happening and how long it usually takes, through :func:`notify`: on stderr, or
wherever a host routes the lines with :func:`set_sink` (the FMU sends them to its logger).
"""
from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Callable, Optional

# measured on one core (docs/performance.md, "Compile"): 25 s with an empty numba cache
COMPILE_NOTICE = ("compiling the numerical kernels with numba: once after an install or an "
                  "update, usually 25-60 s (longer on a busy machine); later runs load them "
                  "in about 1 s")

_sink: Optional[Callable[[str], None]] = None
_said: set = set()


def set_sink(sink: Optional[Callable[[str], None]]) -> None:
    """Send the notices to ``sink(line)`` instead of stderr (None: back to stderr)."""
    global _sink
    _sink = sink


def notify(text: str, once: Optional[str] = None) -> None:
    """Say ``text`` (one line, prefixed ``rodfmu: ``); with ``once``, only the first time
    that key is given in this process."""
    if once is not None:
        if once in _said:
            return
        _said.add(once)
    line = f"rodfmu: {text}"
    if _sink is not None:
        _sink(line)
    else:
        print(line, file=sys.stderr, flush=True)


_folders: Optional[list] = None     # set by a host that keeps the kernels elsewhere (the FMU)


def set_kernel_folders(folders: Optional[list]) -> None:
    """Look for the compiled kernels in ``folders`` (None: numba's usual places)."""
    global _folders
    _folders = folders


def _kernel_folders() -> list:
    """Where numba keeps rodfmu's compiled core: ``rodfmu/core/__pycache__``, or under
    ``$NUMBA_CACHE_DIR`` when that is set (or where :func:`set_kernel_folders` says)."""
    if _folders is not None:
        return list(_folders)
    if os.environ.get("NUMBA_CACHE_DIR"):
        return [Path(os.environ["NUMBA_CACHE_DIR"])]
    return [Path(__file__).resolve().parent / "core" / "__pycache__"]


def kernels_compiled(folders: Optional[list] = None) -> bool:
    """True if numba's cache holds the core's assembly kernel for this Python (then the
    kernels load in about a second); False means the next step compiles them."""
    tag = f"py{sys.version_info.major}{sys.version_info.minor}"
    pattern = f"discretization.assemble-*.{tag}.nbi"
    for folder in folders if folders is not None else _kernel_folders():
        try:
            if next(Path(folder).rglob(pattern), None) is not None:
                return True
        except OSError:
            continue
    return False


def announce_compile() -> None:
    """Announce numba's first compilation of the kernels, if it is about to happen."""
    if "compile" not in _said and not kernels_compiled():
        notify(COMPILE_NOTICE, once="compile")
