"""RodFMU: the rod of :mod:`rodfmu` as an FMI 2.0 co-simulation slave (pythonfmu).

The slave is an adapter and nothing more: FMI parameters build a
:class:`rodfmu.Scene`, ``doStep`` calls :meth:`rodfmu.Simulation.advance_to`,
outputs are read from :meth:`rodfmu.Simulation.outputs`. No physics lives here.

This file is also the FMU's runtime loader, so everything the FMU needs at run
time beyond the bundled package is in it:

- ``fmu_build/build.py`` stamps :data:`BUNDLE` and bundles a copy of ``rodfmu``
  under a version-unique package name (``rodfmu_v<version>_<hash>``); this
  module itself is bundled under a matching unique name. Python shares
  ``sys.modules`` between all FMUs of a process, so a unique name is what keeps
  an FMU of one rodfmu version from running another version's code.
- numba (0.68) finds a function's on-disk cache by the folder of its source
  file (``__pycache__`` next to it, or a sub-folder of ``NUMBA_CACHE_DIR`` named
  by a hash of that folder's path), and importers extract an FMU to a fresh
  temporary folder each time: a new folder, a cold cache. So the package is
  imported, not from ``resources/``, but from a stable copy in a per-user cache
  folder (:func:`cache_root`), verified against the content hash stamped at
  build time. numba then caches next to that copy (or under ``NUMBA_CACHE_DIR``
  if the host set it, still keyed by the stable path), and the second process
  finds a warm cache, whatever the extraction folder.

Failures and the FMI status they give (pythonfmu 0.7 turns every Python
exception into ``fmi2Fatal``; only ``do_step`` returning False gives a softer
``fmi2Discard``):

- bad parameter (at ``fmi2ExitInitializationMode``), a fixed parameter set after
  initialization, a non-finite tunable (at ``fmi2SetReal``), a communication point
  that is not the slave's time (at ``fmi2DoStep``): ``fmi2Fatal``, message naming
  the parameter;
- Newton failure inside ``fmi2DoStep``: ``fmi2Discard`` (the slave could not
  complete the step; ``fmi2Terminated`` becomes true), an ``fmi2Error`` log
  message with the time and the residual; the state stays at the last accepted
  internal step, and a master may roll back with ``fmi2SetFMUstate``.

Messages reach the host's logger only when logging is on (pythonfmu forwards
nothing otherwise). The process survives all of these and can instantiate again.
"""
from __future__ import annotations

import ctypes
import functools
import hashlib
import importlib
import importlib.util
import io
import os
import pickle
import shutil
import sys
import tempfile
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional
from xml.etree.ElementTree import Element, SubElement

import numpy as np

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Integer, Real, String
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Initial, Fmi2Status, Fmi2Variability

# Stamped by fmu_build/build.py into the bundled copy of this file; None here = not built.
BUNDLE: dict = {"package": None, "version": None, "sha256": None, "tag": None}

STATE_MAGIC = b"RodFMU-state-1\n"    # first bytes of a serialized FMU state
_CACHE_ENV = "RODFMU_CACHE_DIR"      # overrides the per-user cache folder
_RECORD_NEVER = 10 ** 9              # Outputs.every: the FMU keeps no history in memory


# --- the one table of variables ---------------------------------------------------------------
@dataclass(frozen=True)
class Parameter:
    """An FMI parameter and the scene field it fills (``field`` names it in error messages)."""
    name: str
    kind: type
    default: Any
    unit: Optional[str]
    field: str
    description: str
    tunable: bool = False


@dataclass(frozen=True)
class Output:
    """An FMI output read from ``Simulation.outputs()[key]`` (component ``index`` of a vector)."""
    name: str
    kind: type
    unit: Optional[str]
    key: str
    index: Optional[int]
    description: str


# Defaults are the paper's Table 1 (= rodfmu's Rod, Fluid, Numerics defaults; a test checks).
PARAMETERS = (
    Parameter("F", Real, 0.0, "N/m", "loads.F",
              "follower force density along the tangent, toward s = 0 for F > 0", tunable=True),
    Parameter("P_tip", Real, 0.0, "N", "loads.P_tip",
              "tip follower force -P_tip a3 at a free end s = L (bc = CF: Beck's column)",
              tunable=True),
    Parameter("slack", Real, 0.3, "1", "slack",
              "pre-stress 1 - L_ee/L of the base state, in (0, 0.7] for FF and PF; 0 for CF"),
    Parameter("A", Real, 0.8, "1", "rod.A", "torsional-to-bending stiffness ratio GJ/EI"),
    Parameter("C_n", Real, 0.1, "1", "fluid.C_n", "Morison normal drag coefficient C_perp"),
    Parameter("C_t", Real, 0.01, "1", "fluid.C_t", "Morison tangential drag coefficient C_par"),
    Parameter("c_n", Real, 1.0, "N.s/m2", "fluid.c_n", "linear drag, normal (drag = linear)"),
    Parameter("c_t", Real, 0.5, "N.s/m2", "fluid.c_t", "linear drag, tangential (drag = linear)"),
    Parameter("EI", Real, 29.231, "N.m2", "rod.EI", "bending stiffness"),
    Parameter("m", Real, 0.2019, "kg/m", "rod.m", "mass per unit length"),
    Parameter("L", Real, 8.0, "m", "rod.L", "length"),
    Parameter("d", Real, 0.0096, "m", "rod.d", "diameter (drag and rotary inertia)"),
    Parameter("rho_f", Real, 1000.0, "kg/m3", "fluid.rho_f", "fluid density (Morison drag)"),
    Parameter("bc", String, "FF", None, "ends",
              "ends: FF clamped-clamped, PF clamped-pinned, CF clamped-free"),
    Parameter("drag", String, "morison", None, "fluid.drag", "drag law: morison, linear or none"),
    Parameter("N", Integer, 64, None, "numerics.N", "number of cells along the rod (>= 4)"),
    Parameter("dt", Real, 1e-3, "s", "numerics.dt", "largest internal time step"),
    Parameter("rho_inf", Real, 0.5, "1", "numerics.rho_inf",
              "generalized-alpha high-frequency spectral radius in [0, 1]"),
    Parameter("max_newton", Integer, 12, None, "numerics.max_newton",
              "Newton iterations allowed per internal step (1 to 100)"),
    Parameter("perturbation", Real, 0.0, "N/m", "perturbation.amplitude",
              "amplitude of the kick amplitude*sin(pi s/L)*sin^2(pi t/duration); 0 = none"),
    Parameter("perturbation_plane", String, "in", None, "perturbation.plane",
              "kick along a1 (in: in-plane) or a2 (out: out-of-plane)"),
    Parameter("perturbation_duration", Real, 0.5, "s", "perturbation.duration",
              "the kick acts for 0 <= t <= duration"),
    Parameter("rotary_inertia", Boolean, True, None, "rotary_inertia",
              "include the rotary inertia of the cross-sections"),
)


def _vector(name, unit, key, description):
    return tuple(Output(f"{name}_{c}", Real, unit, key, i, f"{description}, global {c}")
                 for i, c in enumerate("xyz"))


OUTPUTS = (
    *_vector("M0", "N.m", "M0", "moment the rod exerts on its support at s = 0"),
    *_vector("ML", "N.m", "ML", "moment the rod exerts on its support at s = L"),
    *_vector("F0", "N", "F0", "force the rod exerts on its support at s = 0"),
    *_vector("FL", "N", "FL", "force the rod exerts on its support at s = L"),
    Output("E_bend", Real, "J", "E_bend", None, "bending energy"),
    Output("E_twist", Real, "J", "E_twist", None, "twisting energy"),
    Output("E_strain", Real, "J", "E_strain", None, "strain energy E_bend + E_twist"),
    Output("E_kin", Real, "J", "E_kin", None, "kinetic energy, translation + rotation"),
    Output("W_follower", Real, "J", "W_follower", None,
           "work done by the follower forces (F and P_tip) since the start"),
    Output("W_drag", Real, "J", "W_drag", None, "work done by the drag since the start (<= 0)"),
    Output("W_applied", Real, "J", "W_applied", None, "work done by the perturbation kick"),
    Output("omega3_mid", Real, "rad/s", "omega3_mid", None, "twist rate omega.a3 at s = L/2"),
    *_vector("Mf", "N.m", "Mf", "moment of the follower force about the midpoint"),
    *_vector("r_mid", "m", "r_mid", "centerline position at s = L/2"),
    Output("newton_iterations", Integer, None, "newton_iterations", None,
           "Newton iterations since the start (cumulative)"),
    Output("step_rejections", Integer, None, "step_rejections", None,
           "internal steps cut in half since the start (cumulative)"),
)

# FMI unit name -> SI base-unit exponents
UNITS = {
    "1": {}, "s": {"s": 1}, "m": {"m": 1}, "N": {"kg": 1, "m": 1, "s": -2},
    "N/m": {"kg": 1, "s": -2}, "N.m": {"kg": 1, "m": 2, "s": -2}, "J": {"kg": 1, "m": 2, "s": -2},
    "N.m2": {"kg": 1, "m": 3, "s": -2}, "N.s/m2": {"kg": 1, "m": -1, "s": -1},
    "kg/m": {"kg": 1, "m": -1}, "kg/m3": {"kg": 1, "m": -3}, "rad/s": {"rad": 1, "s": -1},
}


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
    """Per-user folder for bundled code, numba's cache and base states.

    ``$RODFMU_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/rodfmu`` or
    ``~/.cache/rodfmu``; if none of these is writable (e.g. HOME read-only),
    ``<tempdir>/rodfmu-cache-<uid>`` (private to the user), and as a last resort
    a fresh temporary folder (then every process compiles again).
    """
    candidates = []
    if os.environ.get(_CACHE_ENV):
        candidates.append(Path(os.environ[_CACHE_ENV]))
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


def _install_copy(src: Path, dest: Path, sha: str) -> None:
    """Copy the package ``src`` to ``dest`` atomically (temp folder + rename), verified."""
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


# --- the one call into base states -------------------------------------------------------------
def initial_state(pkg, bc: str, slack: float, rod, N: int, cache_dir: Path):
    """Rest state (N+1, 12) of the rod pre-stressed to ``slack``; None = the straight rod.

    This is the only place that asks for a base state: ``rodfmu.base_state.base_state``
    computes it, or loads it from ``cache_dir`` (it validates ``slack`` itself).
    Builds whose rodfmu has no ``base_state`` module refuse ``slack != 0``.
    """
    held = bc in ("FF", "PF")
    if slack == 0.0:
        if held:
            raise ValueError(f"slack must be > 0 for bc = {bc!r}: a straight inextensible rod "
                             "between two held ends is taut (its tension is indeterminate); "
                             "pre-stress it (e.g. slack = 0.3) or use bc = 'CF'")
        return None
    if not held:
        raise ValueError(f"slack must be 0 for bc = {bc!r} (only a rod held at both ends can be "
                         f"compressed), got {slack!r}")
    name = f"{pkg.__name__}.base_state"
    try:
        base_state = importlib.import_module(name).base_state
    except ModuleNotFoundError as err:
        if err.name != name:
            raise
        raise ValueError("slack > 0 is not available: this build of rodfmu has no base_state "
                         "module (pre-stressed base states)") from None
    return base_state(bc, slack, rod=rod, N=N, cache=cache_dir).state


def set_tip_force(sim, P_tip: float) -> None:
    """Change P_tip [N] between steps (Simulation reads it from its frozen scene)."""
    setter = getattr(sim, "set_tip_force", None)
    if setter is not None:
        setter(P_tip)
        return
    loads = sim.scene.loads
    sim.scene = sim.scene.replace(loads=type(loads)(F=loads.F, P_tip=P_tip))
    # Simulation decides once, at construction, whether the ends do work; P_tip changes that.
    ends = (sim.scene.start.kind, sim.scene.end.kind)
    sim._ends_do_work = "driven" in ends or P_tip != 0.0


# --- serialized states: pickle restricted to numpy arrays and rodfmu's own classes ------------
class _StateUnpickler(pickle.Unpickler):
    """Unpickles what Simulation.get_state holds (arrays, numbers, containers, the step
    controller) and refuses any other global, so a state blob cannot run arbitrary code."""
    _NUMPY = {("numpy", "ndarray"), ("numpy", "dtype"), *(
        (f"numpy.{core}.{mod}", name) for core in ("core", "_core")
        for mod, name in (("multiarray", "_reconstruct"), ("multiarray", "scalar"),
                          ("numeric", "_frombuffer")))}

    def find_class(self, module, name):
        package = BUNDLE["package"]
        ours = package is not None and (module == package or module.startswith(package + "."))
        if (module, name) in self._NUMPY:
            return super().find_class(module, name)
        if ours:
            if package not in sys.modules:     # a new process: this module sits in resources/
                load_bundle(Path(__file__).resolve().parent)
            found = super().find_class(module, name)
            if isinstance(found, type):
                return found
        raise pickle.UnpicklingError(f"RodFMU state: {module}.{name} is not allowed")


# --- pythonfmu 0.7 bugs, worked around from this side ---------------------------------------------
# 1. Every fmi2Instantiate runs pythonfmu's findClass, which Py_DECREFs the *borrowed* dict
#    of this module: each instance steals one reference to it.
# 2. A Python exception in a callback makes pythonfmu release its references to the instance,
#    its class and its log queue (handle_py_exception -> cleanPyObject), and fmi2FreeInstance
#    releases them again: one reference stolen from each.
# A stolen reference leaves an object's count one below its holders; the garbage collector
# then frees it while it is still held (a segfault in a later collection). The compensation
# is a bare Py_IncRef per theft: a reference no holder owns. (Keeping the object in a list
# would add a holder too and compensate nothing.) If the theft does not happen after all
# (no fmi2FreeInstance after an error), the object merely leaks.
# 3. At process exit the C++ exit handlers destroy the FMU library's static shared_ptr
#    `pyState`, then the library's destructor function assigns it again: a double release
#    ("free(): corrupted unsorted chunks", exit status 134). The library is never unloaded
#    before exit (it has GNU-unique symbols), so every host hits this at exit. The library
#    exports finalizePythonInterpreter(), which empties that pointer; registered with libc's
#    __cxa_atexit after the library's own exit handler, it runs first, and both later
#    releases then see null. Works whether the host or pythonfmu started Python.
_Py_IncRef = ctypes.pythonapi.Py_IncRef
_Py_IncRef.argtypes, _Py_IncRef.restype = [ctypes.py_object], None


def _compensate_theft(*objects) -> None:
    """One bare reference to each object, for one that pythonfmu will release unowned."""
    for obj in objects:
        _Py_IncRef(obj)


_GUARDED_LIBRARIES: set = set()     # FMU libraries whose exit is guarded (bug 3)


def _guard_library_exit(resources, model_identifier: str) -> None:
    """Register the FMU library's finalizePythonInterpreter to run at exit (bug 3; Linux)."""
    if not sys.platform.startswith("linux"):
        return
    library = os.path.realpath(Path(resources).parent / "binaries" / "linux64"
                               / f"{model_identifier}.so")
    if library in _GUARDED_LIBRARIES or not os.path.isfile(library):
        return
    try:    # dlopen of a loaded library returns that same library: the host's copy
        finalize = ctypes.CDLL(library).finalizePythonInterpreter
        cxa_atexit = ctypes.CDLL(None).__cxa_atexit
    except (OSError, AttributeError):
        return
    cxa_atexit.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
    if cxa_atexit(ctypes.cast(finalize, ctypes.c_void_p), None, None) == 0:
        _GUARDED_LIBRARIES.add(library)


def _reported(method):
    """Wrap an FMI callback: on an exception, compensate pythonfmu's thefts (bug 2)."""
    @functools.wraps(method)
    def wrapper(self, *args):
        try:
            return method(self, *args)
        except BaseException:
            _compensate_theft(self, type(self), self.log_queue)     # bug 2
            raise
    return wrapper


# --- the slave ---------------------------------------------------------------------------------
class RodFMU(Fmi2Slave):
    """Nonlinear 3D dynamics of a pre-stressed active Kirchhoff rod (rodfmu), FMI 2.0 CS."""

    author = "rodfmu developers"
    description = ("3D nonlinear dynamics of a pre-stressed active Kirchhoff rod (follower "
                   "forces, Morison/linear drag), generalized-alpha in time, box scheme in space")
    version = BUNDLE["version"] or "unbuilt"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=2.0, step_size=0.01)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        _compensate_theft(globals())        # pythonfmu bug 1, see above
        if self.resources:
            _guard_library_exit(self.resources, self.modelName)
        self._params = {p.name: p.default for p in PARAMETERS}
        self._values = {o.name: 0 if o.kind is Integer else 0.0 for o in OUTPUTS}
        self._t0 = 0.0
        self._pkg = None
        self._sim = None
        for p in PARAMETERS:
            self.register_variable(p.kind(
                p.name, causality=Fmi2Causality.parameter,
                variability=Fmi2Variability.tunable if p.tunable else Fmi2Variability.fixed,
                description=p.description,
                getter=lambda name=p.name: self._params[name],
                setter=lambda value, p=p: self._set_parameter(p, value)))
        for o in OUTPUTS:
            self.register_variable(o.kind(
                o.name, causality=Fmi2Causality.output, initial=Fmi2Initial.exact,
                variability=(Fmi2Variability.discrete if o.kind is Integer
                             else Fmi2Variability.continuous),
                description=o.description, getter=lambda name=o.name: self._values[name]))

    # --- FMI callbacks -----------------------------------------------------------------------
    @_reported
    def setup_experiment(self, start_time: float, stop_time=None, tolerance=None):
        self._t0 = float(start_time)

    @_reported
    def exit_initialization_mode(self):
        self._pkg = load_bundle(self.resources)
        scene = self._scene()
        p = self._params
        cache = cache_root() / f"bundle-{BUNDLE['tag']}"    # base_state adds base_states/
        state = self._checked("slack", initial_state, self._pkg, p["bc"], p["slack"], scene.rod,
                              scene.numerics.N, cache)
        # a base state is at rest: zero rates are exact (as examples/demo.py does)
        rates = None if state is None else np.zeros_like(state)
        self._sim = self._pkg.Simulation(scene, state=state, rates=rates, t0=self._t0)
        self._refresh_outputs()

    @_reported
    def do_step(self, current_time: float, step_size: float) -> bool:
        sim = self._initialized("doStep")
        if not step_size > 0.0:
            raise ValueError(f"RodFMU: communication step must be > 0 [s], got {step_size!r}")
        if abs(current_time - sim.t) > 1e-9 * max(1.0, abs(current_time)):
            raise ValueError(f"RodFMU: doStep at t = {current_time!r} s but the rod is at "
                             f"t = {sim.t!r} s (use fmi2SetFMUstate to go back in time)")
        try:
            sim.advance_to(current_time + step_size)
        except self._pkg.SolverError as err:
            self._refresh_outputs()
            self.log(f"RodFMU: Newton failed in doStep(t = {current_time:.9g} s, step = "
                     f"{step_size:.6g} s) at t = {err.t:.9g} s, scaled residual {err.residual:.3g}."
                     f" The rod stays at t = {sim.t:.9g} s (last accepted internal step). {err}",
                     Fmi2Status.error)
            return False
        self._refresh_outputs()
        return True

    set_real = _reported(Fmi2Slave.set_real)
    set_integer = _reported(Fmi2Slave.set_integer)
    set_boolean = _reported(Fmi2Slave.set_boolean)
    set_string = _reported(Fmi2Slave.set_string)
    terminate = _reported(Fmi2Slave.terminate)

    # --- parameters --------------------------------------------------------------------------
    def _set_parameter(self, p: Parameter, value) -> None:
        if self._sim is not None and not p.tunable:
            raise ValueError(f"RodFMU: parameter {p.name} is fixed: it cannot change after "
                             f"initialization (got {value!r}, keeps {self._params[p.name]!r}); "
                             "use fmi2Reset and initialize again")
        if self._sim is not None:
            if p.name == "F":
                self._checked("F", self._sim.set_follower_force, value)
            else:
                self._checked("P_tip", set_tip_force, self._sim, value)
        self._params[p.name] = value

    def _scene(self):
        """The Scene of the current parameters; errors name the FMU parameter."""
        R, p = self._pkg, self._params
        return self._checked(None, lambda: R.Scene.with_ends(
            p["bc"],
            rod=R.Rod(EI=p["EI"], A=p["A"], m=p["m"], L=p["L"], d=p["d"]),
            fluid=R.Fluid(drag=p["drag"], rho_f=p["rho_f"], C_n=p["C_n"], C_t=p["C_t"],
                          c_n=p["c_n"], c_t=p["c_t"]),
            loads=R.Loads(F=p["F"], P_tip=p["P_tip"]),
            perturbation=R.Perturbation(amplitude=p["perturbation"],
                                        plane=p["perturbation_plane"],
                                        duration=p["perturbation_duration"]),
            numerics=R.Numerics(N=p["N"], dt=p["dt"], rho_inf=p["rho_inf"],
                                max_newton=p["max_newton"]),
            outputs=R.Outputs(energies=True, end_loads=True, omega3_mid=True,
                              follower_moment=True, every=_RECORD_NEVER),
            rotary_inertia=p["rotary_inertia"]))

    @staticmethod
    def _checked(name: Optional[str], func, *args):
        """Call ``func``; a ValueError is raised again naming the FMU parameter.

        With ``name`` None the parameter is found from the scene field the message
        starts with ("rod.EI must be > 0 ..." -> EI).
        """
        try:
            return func(*args)
        except ValueError as err:
            text = str(err)
            if name is None:
                fields = sorted(PARAMETERS, key=lambda q: -len(q.field))
                name = next((q.name for q in fields if text.startswith(q.field + " ")), "?")
            raise ValueError(f"RodFMU parameter {name}: {text}") from None

    # --- outputs and state -------------------------------------------------------------------
    def _initialized(self, what: str):
        if self._sim is None:
            raise RuntimeError(f"RodFMU: {what} before fmi2ExitInitializationMode")
        return self._sim

    def _refresh_outputs(self) -> None:
        out = self._sim.outputs()
        for o in OUTPUTS:
            value = out[o.key] if o.index is None else out[o.key][o.index]
            self._values[o.name] = int(value) if o.kind is Integer else float(value)

    def _get_fmu_state(self):
        return {"bundle": BUNDLE["sha256"], "params": dict(self._params), "t0": self._t0,
                "sim": None if self._sim is None else self._sim.get_state()}

    @_reported
    def _set_fmu_state(self, state) -> None:
        if "invalid" in state:
            raise ValueError(state["invalid"])
        if state.get("bundle") != BUNDLE["sha256"]:
            raise ValueError("RodFMU: this FMU state was made by a different RodFMU build")
        fixed_changed = any(state["params"][p.name] != self._params[p.name]
                            for p in PARAMETERS if not p.tunable)
        self._params, self._t0 = dict(state["params"]), state["t0"]
        if state["sim"] is None:
            self._sim = None
            return
        if self._sim is None or fixed_changed:
            # Only the scene matters here: set_state below replaces every array.
            self._pkg = self._pkg or load_bundle(self.resources)
            scene = self._scene()
            blank = np.zeros_like(state["sim"]["y"])
            self._sim = self._pkg.Simulation(scene, state=blank, rates=blank, t0=self._t0)
        self._sim.set_state(state["sim"])
        set_tip_force(self._sim, self._params["P_tip"])
        self._refresh_outputs()

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        return STATE_MAGIC + pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)

    @staticmethod
    def _fmu_state_from_bytes(data: bytes):
        # No exception may leave here (pythonfmu bug 2, and no instance to compensate for):
        # a bad state is refused when it is set.
        if not data.startswith(STATE_MAGIC):
            return {"invalid": "RodFMU: these bytes are not a serialized RodFMU state"}
        try:
            return _StateUnpickler(io.BytesIO(data[len(STATE_MAGIC):])).load()
        except Exception as err:
            return {"invalid": f"RodFMU: cannot read this FMU state: {err}"}

    # --- modelDescription: units -------------------------------------------------------------
    def to_xml(self, model_options=dict()) -> Element:
        """pythonfmu's modelDescription plus units (pythonfmu 0.7 has no unit attribute)."""
        root = super().to_xml(model_options)
        units = {v.name: v.unit for v in (*PARAMETERS, *OUTPUTS) if v.unit is not None}
        for sv in root.find("ModelVariables"):
            unit = units.get(sv.get("name"))
            if unit is not None and sv.find("Real") is not None:
                sv.find("Real").set("unit", unit)
        definitions = Element("UnitDefinitions")
        for name in sorted(set(units.values())):
            unit = SubElement(definitions, "Unit", name=name)
            SubElement(unit, "BaseUnit", {k: str(v) for k, v in UNITS[name].items()})
        # the schema wants UnitDefinitions right after CoSimulation
        root.insert(list(root).index(root.find("CoSimulation")) + 1, definitions)
        return root
