"""Python half of RodFMU's native FMI 2.0 face (the C half is fmi2_python.c).

The build compiles this file's source into the C library as a string; the library
executes it once per process as the module ``_rodfmu_face_<hash>`` (``<hash>``: of
this source, so two builds with different faces never share one). It does only
what is easier in Python than in C: find the slave class in the bundle, turn an
exception into an FMI status and a message, drain the slave's log queue. The C
half owns the FMI state machine and every call into the slave's methods.

Nothing here imports numpy or anything outside the standard library: a missing
package must be reported, not hit.
"""
from __future__ import annotations

import importlib
import os
import sys
import traceback
import urllib.parse
import urllib.request

OK, WARNING, DISCARD, ERROR, FATAL = range(5)
STATUS_OF = {"ok": OK, "warning": WARNING, "discard": DISCARD, "error": ERROR, "fatal": FATAL}
CATEGORY_OF = {OK: "logAll", WARNING: "logStatusWarning", DISCARD: "logStatusDiscard",
               ERROR: "logStatusError", FATAL: "logStatusFatal"}

# Set by the C half right after it executes this module.
BUILD_PYTHON = None     # the Python the FMU was built with (for install hints when embedded)
EMBEDDED = False        # True when the C half started the interpreter itself (no host Python)

# module name (import name) -> distribution name, where they differ
_DISTRIBUTIONS = {"yaml": "pyyaml", "sklearn": "scikit-learn", "PIL": "pillow",
                  "skimage": "scikit-image"}

_classes: dict = {}     # slave module name -> slave class
first_initialization_done = False   # per process: the first ExitInitializationMode has run


def resources_path(uri: str) -> str:
    """The folder of an ``fmuResourceLocation`` (a file URI; a plain path is accepted)."""
    if uri.startswith("file:"):
        parsed = urllib.parse.urlparse(uri)
        if parsed.netloc not in ("", "localhost"):
            raise ValueError(f"RodFMU: resource location {uri!r} is not on this machine")
        path = urllib.request.url2pathname(parsed.path)
    else:
        path = uri
    path = path.rstrip("/") or "/"
    if not os.path.isdir(path):
        raise FileNotFoundError(f"RodFMU: the resource folder {path!r} (from fmuResourceLocation "
                                f"{uri!r}) does not exist: is the FMU extracted completely?")
    return path


def slave_class(resources: str):
    """The slave class of the bundle in ``resources`` (imported once per process)."""
    try:
        with open(os.path.join(resources, "slavemodule.txt")) as f:
            module_name = f.readline().strip()
    except OSError as err:
        raise FileNotFoundError(f"RodFMU: {resources}/slavemodule.txt cannot be read ({err}): "
                                "the FMU is damaged; rebuild it (make fmu)") from None
    cls = _classes.get(module_name)
    if cls is not None:
        return cls
    if resources not in sys.path:       # the bundled pythonfmu and the slave live here
        sys.path.insert(0, resources)
    module = importlib.import_module(module_name)
    best, depth = None, -1
    for obj in vars(module).values():
        if isinstance(obj, type) and obj.__module__ == module_name:
            mro = [c.__name__ for c in obj.__mro__]
            if "Fmi2Slave" in mro[1:] and len(mro) > depth and not getattr(
                    obj, "__abstractmethods__", None):
                best, depth = obj, len(mro)
    if best is None:
        raise TypeError(f"RodFMU: module {module_name} defines no Fmi2Slave subclass: "
                        "the FMU is damaged; rebuild it (make fmu)")
    _classes[module_name] = best
    return best


def new_instance(uri: str, instance_name: str, visible: bool, address: int):
    """(slave, its log queue, its log categories) for one fmi2Instantiate."""
    resources = resources_path(uri)
    cls = slave_class(resources)
    slave = cls(instance_name=instance_name, resources=resources, logger=address,
                visible=bool(visible))
    categories = tuple(str(c) for c in getattr(slave, "log_categories", {}) or {})
    return slave, slave._get_log_queue(), categories


def _install_hint(err: ImportError) -> str:
    name = (getattr(err, "name", None) or "").partition(".")[0]
    if not name:
        return ""
    python = BUILD_PYTHON if EMBEDDED or not sys.executable else sys.executable
    dist = _DISTRIBUTIONS.get(name, name)
    hint = (f" The Python package {dist!r} is missing in the Python that runs this FMU "
            f"(Python {sys.version.split()[0]}, {sys.prefix}); install it with: "
            f"{python} -m pip install {dist}")
    try:
        import sysconfig
        managed = os.path.isfile(os.path.join(sysconfig.get_path("stdlib"), "EXTERNALLY-MANAGED"))
    except Exception:       # noqa: BLE001  (a hint must never fail)
        managed = False
    if managed and sys.prefix == sys.base_prefix:
        hint += (f" (this Python is managed by the system, which may refuse pip: then run the "
                 f"host in a virtual environment, or install the system's package, e.g. "
                 f"apt-get install python3-{dist})")
    return hint


def describe(exc_type, exc, tb, where: str):
    """(FMI status, message) of an exception raised by a slave method called for ``where``.

    ``exc.fmi2_status`` ("warning", "discard", "error", "fatal") chooses the status;
    without it the status is fmi2Error (FMI 2.0: this instance cannot go on, the
    process can). Messages that do not start with "RodFMU" get the FMI function,
    the exception type and the innermost source line, so that a bug is findable.
    """
    if exc is None:
        exc = exc_type() if isinstance(exc_type, type) else RuntimeError(str(exc_type))
    status = STATUS_OF.get(str(getattr(exc, "fmi2_status", "error")).lower(), ERROR)
    if status == OK:
        status = ERROR
    text = str(exc) or type(exc).__name__
    if isinstance(exc, ImportError):
        text = text.rstrip(".") + "." + _install_hint(exc)
    if not text.startswith("RodFMU"):
        where_in = ""
        frames = traceback.extract_tb(tb) if tb is not None else []
        if frames:
            last = frames[-1]
            where_in = f" (at {os.path.basename(last.filename)}:{last.lineno} in {last.name})"
        text = f"RodFMU: {where} failed: {type(exc).__name__}: {text}{where_in}"
    return status, text


def drain(queue) -> list:
    """The slave's queued log messages as (status, category, text); empties the queue."""
    out = []
    for entry in queue:
        status = int(getattr(entry, "status", OK))
        category = getattr(entry, "category", None) or CATEGORY_OF.get(status, "logAll")
        out.append((status, str(category), str(getattr(entry, "msg", entry))))
    del queue[:]
    return out
