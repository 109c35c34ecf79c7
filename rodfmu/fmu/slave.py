"""RodFMU: the rod of :mod:`rodfmu` as an FMI 2.0 co-simulation slave.

The slave is an adapter and nothing more: FMI parameters build a
:class:`rodfmu.Scene`, ``doStep`` calls :meth:`rodfmu.Simulation.advance_to`,
outputs are read from :meth:`rodfmu.Simulation.outputs`. No physics lives here.

It runs in RodFMU's model process (:mod:`rodfmu.fmu.runtime`), a frozen program with its own
Python that the FMU's C face starts for each instance; rodfmu itself is imported at
``fmi2ExitInitializationMode`` (not at ``fmi2Instantiate``, which stays quick).

The slave is a pythonfmu ``Fmi2Slave`` called through RodFMU's own FMI face
(``rodfmu/fmu/native``, over :mod:`rodfmu.fmu.protocol`), which turns an exception's ``fmi2_status`` attribute into
the FMI status (none: ``fmi2Error``) and sends every message to the host's logger.
Failures and the status they give:

- a bad parameter or input (at ``fmi2ExitInitializationMode`` or ``fmi2SetReal``),
  a fixed parameter changed after initialization, ``fmi2SetReal`` on an output, a
  call out of order: :class:`FmuError`, ``fmi2Error``, with a message naming the
  FMU variable, its allowed range and unit; the instance can be freed or reset;
- a fixed parameter set again to its current value: accepted (``fmi2OK``);
- a failed step inside ``fmi2DoStep`` (Newton, or the local error test of
  numerics.controller = pi): ``do_step`` returns False (``fmi2Discard``) and logs an error with the time
  and the test that failed, with its numbers; the rod stays at its last
  accepted internal step (:meth:`RodFMU.last_successful_time`), and a master may
  roll back with ``fmi2SetFMUstate``.

Nothing here is ``fmi2Fatal``: no failure of the rod leaves the process in an
unknown state.
"""
from __future__ import annotations

import importlib
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional
from xml.etree.ElementTree import Element

import numpy as np

from pythonfmu import Boolean, Fmi2Causality, Integer, Real, String
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Initial, Fmi2Status, Fmi2Variability

from . import completion as _completion
from .protocol import NOTICE

# What this build is; the runtime fills it before the first instance (the C face passes it).
BUILD: dict = {"id": "unbuilt", "version": "unbuilt", "seeds": None}

STATE_MAGIC = b"RodFMU-state-3\n"    # first bytes of a serialized FMU state (snapshot_io.MAGIC)
_RECORD_NEVER = 10 ** 9              # Outputs.every: the FMU keeps no history in memory


# --- the one table of variables ---------------------------------------------------------------
@dataclass(frozen=True)
class Parameter:
    """An FMI input or parameter and the scene key it fills (``name``, e.g. ``numerics.dt``).

    ``field`` is the name rodfmu's own messages use where it is not ``name`` (``slack``); the
    slave rewrites it to ``name`` in every message. ``lo``/``hi`` are the range rodfmu.scene
    validates (``lo_open``: the bound itself is refused); they become ``min``/``max`` in the
    model description (FMI bounds are inclusive: an open bound is written as its value and
    said in the description). ``choices``: an Enumeration, item values 1, 2, ... in order.
    """
    name: str
    kind: type
    default: Any
    unit: Optional[str]
    description: str
    tunable: bool = False          # True: causality input (continuous), set between steps
    quantity: Optional[str] = None
    lo: Optional[float] = None
    hi: Optional[float] = None
    lo_open: bool = False
    choices: tuple = ()            # ((item, description), ...) for an Enumeration
    type_name: Optional[str] = None
    allowed: Optional[str] = None  # the allowed values in words, where min/max say too little
    item_of: Optional[str] = None  # a String naming an item of this Enumeration (hosts that
                                   # cannot set Enumerations: libcosim, ecos)
    field: str = ""                # the name rodfmu's own messages use, if not ``name``

    def __post_init__(self):
        if not self.field:
            object.__setattr__(self, "field", self.name)

    def range_text(self) -> str:
        """The allowed values, in FMU terms (for messages and documentation)."""
        if self.allowed:
            return self.allowed
        if self.choices:
            return ", ".join(f"{i} = {item}" for i, (item, _) in enumerate(self.choices, 1))
        unit = f" [{self.unit}]" if self.unit not in (None, "1") else ""
        if self.lo is None and self.hi is None:
            return f"any finite value{unit}" if self.kind is Real else "true or false"
        if self.hi is None:
            return f"{self.name} {'>' if self.lo_open else '>='} {_num(self.lo)}{unit}"
        return f"{_num(self.lo)} <= {self.name} <= {_num(self.hi)}{unit}"


@dataclass(frozen=True)
class Output:
    """An FMI output read from ``Simulation.outputs()[key]`` (component ``index`` of a vector).

    ``initial``: the parameters (and inputs) its value right after initialization depends on
    (ModelStructure/InitialUnknowns); ``()`` = none (zero at rest).
    """
    name: str
    kind: type
    unit: Optional[str]
    key: str
    index: Optional[int]
    description: str
    quantity: Optional[str] = None
    initial: tuple = ()
    discrete: bool = False         # changes only at communication points (a count)


_num = _completion.shortest


# The start values are the paper's Table 1 (= rodfmu's Rod, Fluid defaults; a test checks),
# the flapping scene of examples/demo.py (F = 25 N/m ≈ 2 F_cr, a kick; out of plane, as in
# examples/fmu_flapping.py), and
# numerics chosen from the work–precision table in docs/accuracy.md (N = 32, dt = 25 ms:
# flapping frequency within about 1 %, 66× faster than real time; docs/fmu.md).
BC_CHOICES = (("FF", "clamped at s = 0, clamped at s = L"),
              ("PF", "clamped at s = 0, pinned at s = L"),
              ("CF", "clamped at s = 0, free at s = L (cantilever)"),
              ("HF", "clamped at s = 0, hinged at s = L (turns about a2 only, the normal of the "
                     "base state's plane)"))
DRAG_CHOICES = (("none", "no fluid"),
                ("morison", "Morison drag (quadratic: fluid.rho_f, fluid.C_n, fluid.C_t, rod.d)"),
                ("linear", "linear (resistive-force) drag (fluid.c_n, fluid.c_t)"))
PLANE_CHOICES = (("in", "along a1: in the plane of a planar base state"),
                 ("out", "along a2: out of that plane"))
CONTROLLER_CHOICES = (
    ("constant", "internal steps of numerics.dt, halved only where Newton fails; the tolerance "
                 "of fmi2SetupExperiment is not used"),
    ("pi", "error-controlled internal steps <= numerics.dt (PI controller) with rtol = atol = "
           "the tolerance of fmi2SetupExperiment (1e-3 if none)"))
DEFAULT_N, DEFAULT_DT, DEFAULT_TOLERANCE = 32, 0.025, 1e-3
# The names are the scene's keys (rodfmu.Scene, TOML), so one vocabulary serves the Python
# API, scene files, the CLI's --set and the FMU; docs/fmu.md lists what must differ.
PARAMETERS = (
    Parameter("loads.F", Real, 25.0, "N/m",
              "follower force density along the tangent, toward s = 0 for F > 0 (input: "
              "a new value acts from the next doStep on)", tunable=True,
              quantity="ForcePerLength"),
    Parameter("loads.P_tip", Real, 0.0, "N",
              "tip follower force -P_tip a3 at the free end s = L; only with ends = CF (Beck's "
              "column); input: a new value acts from the next doStep on", tunable=True,
              quantity="Force"),
    *(Parameter(f"loads.gravity_{c}", Real, 0.0, "m/s2",
                f"gravity, global {c} (the straight rod lies along z from s = 0; the base "
                "state is computed without it): weight less buoyancy in the fluid, "
                "docs/dead_loads.md", quantity="Acceleration", field=f"loads.gravity[{i}]")
      for i, c in enumerate("xyz")),
    Parameter("base_state.slack", Real, 0.3, "1",
              "pre-stress 1 - L_ee/L of the base state: 1e-4 <= slack <= 0.7 for ends = FF, "
              "PF or HF, slack = 0 for ends = CF (the straight rod)", quantity="Strain", lo=0.0,
              hi=0.7, allowed="base_state.slack = 0 with ends = 3 (CF), 1e-4 <= "
                              "base_state.slack <= 0.7 with ends = 1, 2 or 4 (FF, PF, HF)",
              field="slack"),
    Parameter("rod.A", Real, 0.8, "1", "torsional-to-bending stiffness ratio GJ/EI (> 0)",
              quantity="StiffnessRatio", lo=0.0, lo_open=True),
    Parameter("fluid.C_n", Real, 0.1, "1",
              "Morison normal drag coefficient C_perp (fluid.drag = morison)",
              quantity="DragCoefficient", lo=0.0),
    Parameter("fluid.C_t", Real, 0.01, "1",
              "Morison tangential drag coefficient C_par (fluid.drag = morison)",
              quantity="DragCoefficient", lo=0.0),
    Parameter("fluid.c_n", Real, 1.0, "N.s/m2",
              "linear drag per length and speed, normal (fluid.drag = linear)",
              quantity="DampingPerLength", lo=0.0),
    Parameter("fluid.c_t", Real, 0.5, "N.s/m2",
              "linear drag per length and speed, tangential (fluid.drag = linear)",
              quantity="DampingPerLength", lo=0.0),
    Parameter("rod.EI", Real, 29.231, "N.m2", "bending stiffness (> 0)",
              quantity="BendingStiffness", lo=0.0, lo_open=True),
    Parameter("rod.m", Real, 0.2019, "kg/m", "mass per unit length (> 0)",
              quantity="LinearDensity", lo=0.0, lo_open=True),
    Parameter("rod.L", Real, 8.0, "m", "length (> 0)", quantity="Length",
              lo=0.0, lo_open=True),
    Parameter("rod.d", Real, 0.0096, "m", "diameter, for drag and rotary inertia (> 0)",
              quantity="Diameter", lo=0.0, lo_open=True),
    Parameter("fluid.rho_f", Real, 1000.0, "kg/m3", "fluid density (Morison drag)",
              quantity="Density", lo=0.0),
    Parameter("ends", Integer, "FF", None, "end conditions", choices=BC_CHOICES,
              type_name="RodFMU.Ends"),
    Parameter("fluid.drag", Integer, "morison", None, "drag law", choices=DRAG_CHOICES,
              type_name="RodFMU.DragLaw"),
    Parameter("numerics.N", Integer, DEFAULT_N, None,
              "number of cells along the rod. Buys accuracy at order 2 (space error dominates:"
              " flapping frequency 1.0 % off at N = 24, 0.6 % at 32, 0.2 % at 48); cost per step "
              "about proportional to N",
              lo=4, hi=100_000),
    Parameter("numerics.dt", Real, DEFAULT_DT, "s",
              "largest internal time step (> 0); doStep takes steps of at most dt. Time error "
              "order 2, small next to the space error down to dt = 0.04 s for the flapping; "
              "cost proportional to 1/dt", quantity="Time", lo=0.0, lo_open=True),
    Parameter("numerics.rho_inf", Real, 0.5, "1",
              "generalized-alpha high-frequency spectral radius (0: most damping, 1: none)",
              quantity="SpectralRadius", lo=0.0, hi=1.0),
    Parameter("numerics.controller", Integer, "constant", None,
              "internal step control. constant: reproducible in every host, the cheapest for a "
              "steady motion (the PI controller costs 1.3-1.6x the CPU of a constant step "
              "at equal error on the flapping limit cycle). pi: honours the host's tolerance "
              "and follows changes of time scale (a kicked or suddenly loaded start); "
              "docs/accuracy.md",
              choices=CONTROLLER_CHOICES, type_name="RodFMU.Controller"),
    Parameter("numerics.max_newton", Integer, 12, None,
              "Newton iterations allowed per internal step before the step is halved",
              lo=1, hi=100),
    Parameter("perturbation.amplitude", Real, 0.05, "N/m",
              "amplitude of the kick amplitude*sin(pi s/L)*sin^2(pi t/duration); 0 = none",
              quantity="ForcePerLength"),
    Parameter("perturbation.plane", Integer, "out", None,
              "direction of the kick at perturbation.angle = 0", choices=PLANE_CHOICES,
              type_name="RodFMU.KickPlane"),
    Parameter("perturbation.angle", Real, 0.0, "rad",
              "turns the kick about the rod's axis a3, from the plane's director toward the "
              "next one (a1 toward a2)", quantity="Angle"),
    Parameter("perturbation.lag", Real, 0.0, "s",
              "delay of the kick's a2 component, which then acts for lag <= t <= lag + "
              "duration: with a lag the kick turns about the rod's axis and can start a swirl",
              quantity="Time", lo=0.0),
    Parameter("perturbation.duration", Real, 0.5, "s",
              "each component of the kick acts for duration seconds (> 0), from t = 0 "
              "(absolute time) or from t = lag", quantity="Time", lo=0.0, lo_open=True),
    Parameter("rotary_inertia", Boolean, True, None,
              "include the rotary inertia of the cross-sections"),
)
# Each Enumeration also by its item's name, a String: libcosim (0.0.6) and ecos ignore or
# cannot set Enumeration variables, but set Strings ("" = the Enumeration decides).
PARAMETERS += tuple(
    Parameter(f"{q.name}_name", String, "", None,
              f"{q.name} by name, for hosts that cannot set Enumerations: one of "
              f"{', '.join(i for i, _ in q.choices)}; empty: {q.name} decides",
              allowed="'' or " + ", ".join(i for i, _ in q.choices), item_of=q.name,
              field=q.field)
    for q in PARAMETERS if q.choices)
PARAMETER = {p.name: p for p in PARAMETERS}

# What each output is at t = start time, right after initialization: the base state at rest,
# which rodfmu.base_state computes from the ends, the slack, N and the whole rod (m and d
# move it at round-off level, ~1e-15 relative: declared too)
_SHAPE = ("ends", "base_state.slack", "rod.EI", "rod.A", "rod.m", "rod.L", "rod.d", "numerics.N")
_LOADED = _SHAPE


def _vector(name, unit, key, description, quantity, initial):
    return tuple(Output(f"{name}_{c}", Real, unit, key, i, f"{description}, global {c}",
                        quantity, initial)
                 for i, c in enumerate("xyz"))


OUTPUTS = (
    *_vector("M0", "N.m", "M0", "moment the rod exerts on its support at s = 0", "Torque",
             _LOADED),
    *_vector("ML", "N.m", "ML", "moment the rod exerts on its support at s = L", "Torque",
             _LOADED),
    *_vector("F0", "N", "F0", "force the rod exerts on its support at s = 0", "Force", _LOADED),
    *_vector("FL", "N", "FL", "force the rod exerts on its support at s = L", "Force", _LOADED),
    Output("E_bend", Real, "J", "E_bend", None, "bending energy", "Energy", _LOADED),
    Output("E_twist", Real, "J", "E_twist", None, "twisting energy", "Energy", _LOADED),
    Output("E_strain", Real, "J", "E_strain", None, "strain energy E_bend + E_twist", "Energy",
           _LOADED),
    Output("E_kin", Real, "J", "E_kin", None, "kinetic energy, translation + rotation",
           "Energy"),
    Output("W_follower", Real, "J", "W_follower", None,
           "work done by the follower forces (F and P_tip) since the start", "Energy"),
    Output("W_drag", Real, "J", "W_drag", None, "work done by the drag since the start (<= 0)",
           "Energy"),
    Output("W_applied", Real, "J", "W_applied", None,
           "work done by the perturbation kick and by gravity", "Energy"),
    Output("W_supports", Real, "J", "W_supports", None,
           "work of holding the far support (O(ds^2); 0 for a free far end; "
           "docs/supports.md)",
           "Energy"),
    Output("omega3_mid", Real, "rad/s", "omega3_mid", None, "twist rate omega.a3 at s = L/2",
           "AngularVelocity"),
    *_vector("Mf", "N.m", "Mf", "moment of the follower force about the midpoint", "Torque",
             (*_SHAPE, "loads.F")),
    *_vector("r_mid", "m", "r_mid", "centerline position at s = L/2", "Position", _SHAPE),
    # counts, declared Real (whole numbers, variability discrete): hosts that read every
    # output with fmi2GetReal (cofmupy) must be able to read these too
    Output("newton_iterations", Real, "1", "newton_iterations", None,
           "Newton iterations since the start (cumulative; a whole number)", "Count",
           discrete=True),
    Output("step_rejections", Real, "1", "step_rejections", None,
           "internal steps cut in half since the start (cumulative; a whole number)", "Count",
           discrete=True),
)

# FMI unit name -> SI base-unit exponents
UNITS = {
    "1": {}, "s": {"s": 1}, "m": {"m": 1}, "N": {"kg": 1, "m": 1, "s": -2},
    "N/m": {"kg": 1, "s": -2}, "N.m": {"kg": 1, "m": 2, "s": -2}, "J": {"kg": 1, "m": 2, "s": -2},
    "N.m2": {"kg": 1, "m": 3, "s": -2}, "N.s/m2": {"kg": 1, "m": -1, "s": -1},
    "kg/m": {"kg": 1, "m": -1}, "kg/m3": {"kg": 1, "m": -3}, "rad/s": {"rad": 1, "s": -1},
    "rad": {"rad": 1}, "m/s2": {"m": 1, "s": -2},
}


# --- errors the host sees ------------------------------------------------------------------
class FmuError(Exception):
    """An error of one call: the FMI face returns ``fmi2_status`` ("error": this call
    failed, the instance can be freed or reset and the process is sound)."""

    def __init__(self, message: str, fmi2_status: str = "error"):
        super().__init__(message)
        self.fmi2_status = fmi2_status


# rodfmu's Python field names -> FMU variable names, longest first ("numerics.rtol/atol" is
# the tolerance of fmi2SetupExperiment)
_RENAMES = sorted([(p.field, p.name) for p in PARAMETERS
                   if p.field != p.name and not p.item_of]
                  + [("numerics.rtol/atol", "the tolerance of fmi2SetupExperiment"),
                     ("numerics.rtol", "the tolerance of fmi2SetupExperiment"),
                     ("numerics.atol", "the tolerance of fmi2SetupExperiment"),
                     ("numerics.min_dt_ratio", "numerics.dt"),
                     ("end kind", "ends")], key=lambda kv: -len(kv[0]))
_RENAME_RE = re.compile("|".join(rf"(?<![\w.]){re.escape(f)}(?![\w])" for f, _ in _RENAMES))
_RENAME = dict(_RENAMES)


def fmu_names(text: str) -> str:
    """``text`` with the few names of rodfmu's messages that are not FMU variables
    (``slack``, ``numerics.rtol``, ...) replaced by what the FMU calls them."""
    return _RENAME_RE.sub(lambda m: _RENAME[m.group(0)], text)


def parameter_of(err: Exception) -> Optional[Parameter]:
    """The FMU parameter a rodfmu refusal is about: from the ``field`` of a
    :class:`rodfmu.errors.ParameterError`; for a plain ValueError, from the scene field its
    message starts with; None if neither names one."""
    field = getattr(err, "field", None)
    if isinstance(field, str):
        return next((q for q in PARAMETERS if q.field == field), None)
    text = str(err)
    return next((q for q in sorted(PARAMETERS, key=lambda q: -len(q.field))
                 if text.startswith(q.field + " ")), None)


def step_failure(err) -> str:
    """Which test of the internal step failed (rodfmu.simulation.SolverError's ``test``),
    with its numbers: Newton's scaled residual only when Newton failed."""
    test = getattr(err, "test", "newton")
    if test == "error":
        return (f"the local error test failed (scaled error {err.error:.3g} > 1, "
                "numerics.controller = pi)")
    if test == "non-finite":         # inf or NaN in the state, a work integral or an output
        return "a step went non-finite (inf or NaN; the scene's numbers overflow)"
    return f"Newton failed (scaled residual {err.residual:.3g})"


# --- budgets (rodfmu.simulation.BudgetError, rodfmu.base_state's dense budget) in FMU terms ----
def _budget_error(pkg):
    """rodfmu.simulation.BudgetError of the bundle (a SolverError: caught before it)."""
    simulation = importlib.import_module(f"{pkg.__name__}.simulation")
    return getattr(simulation, "BudgetError", ())


def budget_message(text: str, current_time: float, step_size: float, reached: float) -> str:
    """The message of a doStep refused or stopped by the step/work budget of one call:
    rodfmu's numbers, then what to change in FMU terms (not the Python API's hints)."""
    numbers = text.split(" (rodfmu.simulation.")[0]
    stopped = re.search(r"took (\d+) steps \(max_steps\) and is only at t = (\S+) s", text)
    if stopped:                                             # stopped: the steps shrank
        numbers = (f"it took {stopped.group(1)} internal steps, the budget of one "
                   f"fmi2DoStep, and reached only t = {stopped.group(2)} s")
        hint = ("the internal steps shrank (Newton halving the step, or numerics.controller = 2 "
                "(tolerance) shortening it); use a smaller communication step, a larger "
                "max_newton or tolerance, or change the parameters")
    else:                                                   # refused before the first step
        numbers = re.sub(r"the budget of one call, (max_steps = )?", "the budget of one "
                         "fmi2DoStep, ", numbers)
        numbers += " node-steps" if "node-steps, more than" in numbers else " internal steps"
        hint = ("nothing was computed in this doStep; use smaller communication steps "
                "(the budget is per fmi2DoStep), or a larger dt or a smaller N")
    return (f"RodFMU: fmi2DoStep(t = {current_time:.9g} s, step = {step_size:.6g} s) is over "
            f"budget: {fmu_names(numbers)}. The rod stays at "
            f"t = {reached:.9g} s (last accepted internal step); {hint}")


def dense_message(err, N: int) -> str:
    """rodfmu.base_state's refusal (a ParameterError on N, ``high`` its largest value) of an N
    whose dense stability analysis is over budget, naming the FMU variable N (the base state
    is what slack > 0 asks for)."""
    detail = str(err).split(": ", 1)[-1].split(" (rodfmu.base_state.")[0]
    bound = f"N <= {err.high}" if getattr(err, "high", None) is not None else "a smaller N"
    return (f"RodFMU parameter numerics.N = {N} is too large for a pre-stressed rod "
            f"(base_state.slack > 0, which starts from a base state): {detail}; use {bound} "
            f"with ends = 1 (FF), "
            f"2 (PF) or 4 (HF), or ends = 3 (CF) with base_state.slack = 0 (no base state; "
            f"there {PARAMETER['numerics.N'].range_text()})")


def section(params: dict, part: str) -> dict:
    """The fields of one scene section from parameters named by scene keys:
    ``{"rod.EI": 29.2, ...}`` -> ``{"EI": 29.2, ...}`` for part "rod"."""
    return {name.split(".", 1)[1]: value for name, value in params.items()
            if name.startswith(part + ".") and not PARAMETER[name].item_of}


# --- the one call into base states -------------------------------------------------------------
def initial_state(pkg, bc: str, slack: float, rod, N: int, seeds: Optional[str]):
    """Rest state (N+1, 12) of the rod pre-stressed to ``slack``; None = the straight rod.

    This is the only place that asks for a base state: a verified copy of one the FMU ships
    (``seeds``: the defaults' base states, made at build time) or
    ``rodfmu.base_state.base_state``, computed here (it validates ``slack`` itself). The
    model process has no HDF5: computed states are kept in memory for its lifetime.
    """
    held = bc in importlib.import_module(f"{pkg.__name__}.scene").BASE_STATE_ENDS
    code = f"{[item for item, _ in BC_CHOICES].index(bc) + 1} ({bc})"    # as the FMU numbers it
    if slack == 0.0:
        if held:
            raise ValueError(f"slack must be > 0 for ends = {code}: a straight inextensible rod "
                             "between two held ends is taut (its tension is indeterminate); "
                             "pre-stress it (e.g. slack = 0.3) or use ends = 3 (CF)")
        return None
    if not held:
        raise ValueError(f"slack must be 0 for ends = {code} (only a rod held at both ends can be "
                         f"compressed), got {slack!r}")
    bs = importlib.import_module(f"{pkg.__name__}.base_state")
    key = bs.cache_key(bc, slack, rod, N)
    if key not in _BASE_STATES:
        _BASE_STATES[key] = (_seed(seeds, key, N)
                             or bs.base_state(bc, slack, rod=rod, N=N, cache=None)).state
    return _BASE_STATES[key].copy()


_BASE_STATES: dict = {}      # base-state key -> state, for the model process's lifetime


def _seed(folder: Optional[str], key: str, N: int):
    """A shipped base state (``<key>.npz``: numbers only, no pickle), or None."""
    path = Path(folder or "") / f"{key}.npz"
    if not folder or not path.is_file():
        return None
    with np.load(path, allow_pickle=False) as data:
        state = np.array(data["state"], dtype=np.float64)
    if state.shape != (N + 1, 12) or not np.all(np.isfinite(state)):
        return None
    return _Seed(state)


@dataclass(frozen=True)
class _Seed:
    state: np.ndarray


# --- serialized states: data only (rodfmu.snapshot_io), no pickle ---------------------------------
def _package():
    """rodfmu itself, imported when a scene is first built (numpy, numba, the kernels)."""
    return importlib.import_module(__name__.rsplit(".", 2)[0])


def _snapshot_io():
    return importlib.import_module(__name__.rsplit(".", 2)[0] + ".snapshot_io")


# --- the slave ---------------------------------------------------------------------------------
_STOP, _START, _STEP = 20.0, 0.0, 0.05     # DefaultExperiment: 20 s of 3D flapping, 400 doSteps


class RodFMU(_completion.CompletedSlave):
    """Nonlinear 3D dynamics of a pre-stressed active Kirchhoff rod (rodfmu), FMI 2.0 CS."""

    author = "rodfmu developers"
    description = (
        "3D nonlinear dynamics of a pre-stressed active Kirchhoff rod (follower forces, "
        "Morison/linear drag), generalized-alpha in time, box scheme in space. Inputs loads.F, "
        "loads.P_tip. "
        f"Defaults N = {DEFAULT_N}, dt = {DEFAULT_DT} s: flapping frequency, clamp moment and "
        "force within about 1 %, 66x faster than real time on one core; N = 48, "
        "dt = 0.02 s: within 0.5 %, 39x. numerics.controller = pi uses the tolerance of "
        "fmi2SetupExperiment for error-controlled steps (<= dt): costlier. Carries its own "
        "runtime: needs Linux x86-64 and nothing else.")
    default_experiment = DefaultExperiment(start_time=_START, stop_time=_STOP, step_size=_STEP)
    log_categories = {**_completion.CompletedSlave.log_categories, NOTICE:
                      "Notices of a wait of more than a couple of seconds (computing a base "
                      "state), sent as it begins, also with debug logging off."}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.version = BUILD["version"]
        # item names for Enumerations; "_tolerance" travels with FMU states
        self._params = {p.name: p.default for p in PARAMETERS} | {"_tolerance": None}
        self._values = {o.name: 0 if o.kind is Integer else 0.0 for o in OUTPUTS}
        self._t0 = 0.0
        self._pkg = None
        self._sim = None
        self._terminated = False
        for p in PARAMETERS:
            self.register_variable(p.kind(
                p.name,
                causality=Fmi2Causality.input if p.tunable else Fmi2Causality.parameter,
                variability=(Fmi2Variability.continuous if p.tunable
                             else Fmi2Variability.fixed),
                description=p.description,
                getter=lambda p=p: self._get_parameter(p),
                setter=lambda value, p=p: self._set_parameter(p, value)))
        for o in OUTPUTS:
            self.register_variable(o.kind(
                o.name, causality=Fmi2Causality.output, initial=Fmi2Initial.calculated,
                variability=(Fmi2Variability.discrete if o.kind is Integer or o.discrete
                             else Fmi2Variability.continuous),
                description=o.description, getter=lambda name=o.name: self._values[name],
                setter=lambda value, o=o: self._set_output(o, value)))

    # --- FMI callbacks -----------------------------------------------------------------------
    def setup_experiment(self, start_time: float, stop_time=None, tolerance=None):
        if not math.isfinite(start_time):
            raise FmuError(f"RodFMU: the start time of fmi2SetupExperiment must be finite [s], "
                           f"got {start_time!r}")
        self._t0 = float(start_time)
        # used with numerics.controller = pi only (0 or absent: DEFAULT_TOLERANCE)
        self._params["_tolerance"] = (float(tolerance) if tolerance is not None and tolerance
                                      else None)

    def exit_initialization_mode(self):
        self._pkg = _package()
        scene = self._scene()
        p = self._params
        try:
            state = initial_state(self._pkg, p["ends"], p["base_state.slack"], scene.rod,
                                  scene.numerics.N,
                                  BUILD["seeds"])
        except ValueError as err:
            if getattr(err, "field", None) == "N":   # N too large for a base state's analysis
                raise FmuError(dense_message(err, p["numerics.N"])) from None
            raise self._refusal(err, PARAMETER["base_state.slack"]) from None
        # A base state is at rest: zero rates (as examples/demo.py does). With a tolerance
        # (the PI controller) no rates: a backward-Euler first step, as zero rates do not fit
        # the loads and the error estimate would refuse every step (docs/accuracy.md).
        rates = (None if state is None or scene.numerics.controller == "pi"
                 else np.zeros_like(state))
        if p["_tolerance"] is not None and p["numerics.controller"] == "constant":
            self.log(f"RodFMU: the tolerance {p['_tolerance']!r} of fmi2SetupExperiment is not "
                     "used: numerics.controller = 1 (constant steps of numerics.dt); set "
                     "numerics.controller = 2 "
                     "(tolerance) for error-controlled steps", Fmi2Status.ok)
        try:            # a start time that cannot resolve dt is refused (rodfmu.clock)
            self._sim = self._pkg.Simulation(scene, state=state, rates=rates, t0=self._t0)
        except ValueError as err:
            raise FmuError(f"RodFMU: the startTime of fmi2SetupExperiment is refused: "
                           f"{fmu_names(str(err))}") from None
        self._terminated = False
        self._refresh_outputs()

    def do_step(self, current_time: float, step_size: float) -> bool:
        sim = self._initialized("fmi2DoStep")
        if self._terminated:
            raise FmuError("RodFMU: fmi2DoStep after fmi2Terminate; call fmi2Reset and "
                           "initialize again, or fmi2FreeInstance")
        if not (math.isfinite(step_size) and step_size > 0.0):
            raise FmuError(f"RodFMU: the communication step size of fmi2DoStep must be finite "
                           f"and > 0 [s], got {step_size!r}")
        if abs(current_time - sim.t) > 1e-9 * max(1.0, abs(current_time)):
            raise FmuError(f"RodFMU: fmi2DoStep at t = {current_time!r} s but the rod is at "
                           f"t = {sim.t!r} s (use fmi2SetFMUstate to go back in time)")
        try:
            sim.advance_to(current_time + step_size)
        except _budget_error(self._pkg) as err:
            # over the work budget of one call (rodfmu.simulation, in the spirit of CVODE's
            # mxstep): refused before the first internal step, or stopped at a step boundary
            # once the steps shrank; either way the rod is sound at its last accepted step
            self._refresh_outputs()
            self.log(budget_message(str(err), current_time, step_size, sim.t),
                     Fmi2Status.discard)
            return False
        except self._pkg.SolverError as err:
            self._refresh_outputs()
            self.log(f"RodFMU: {step_failure(err)} in fmi2DoStep(t = {current_time:.9g} s, "
                     f"step = {step_size:.6g} s) at t = {err.t:.9g} s. The rod stays at "
                     f"t = {sim.t:.9g} s (last accepted internal step). {fmu_names(str(err))}",
                     Fmi2Status.error)
            return False
        self._refresh_outputs()
        return True

    def terminate(self):
        self._terminated = True

    def last_successful_time(self):
        """Where the rod is [s] (after a discarded doStep: its last accepted internal step),
        for fmi2GetRealStatus(fmi2LastSuccessfulTime); None before initialization."""
        return None if self._sim is None else float(self._sim.t)

    # pythonfmu's setters do not check a variable's type (rodfmu/fmu/completion.py)
    def refusal(self, message: str) -> Exception:
        return FmuError(f"RodFMU: {message}")

    def type_name_of(self, var) -> str:
        spec = PARAMETER.get(var.name)
        return "Enumeration" if spec is not None and spec.choices else type(var).__name__

    def right_call_for(self, var) -> str:
        spec = PARAMETER.get(var.name)
        if spec is not None and spec.choices:
            return "fmi2SetInteger (an Enumeration: " + spec.range_text() + ")"
        return f"fmi2Set{type(var).__name__}"

    # --- parameters --------------------------------------------------------------------------
    def _get_parameter(self, p: Parameter):
        if p.item_of:
            return self._params[p.name]
        value = self._params[p.name]
        if p.choices and isinstance(value, str):
            return [item for item, _ in p.choices].index(value) + 1
        return value

    def _set_parameter(self, p: Parameter, value) -> None:
        if p.item_of:
            return self._set_item_name(p, value)
        if p.choices:       # an Enumeration: store the item name (unknown values stay raw)
            items = [item for item, _ in p.choices]
            value = items[value - 1] if 1 <= value <= len(items) else value
        if self._sim is not None and not p.tunable:
            if value == self._params[p.name] and type(value) is type(self._params[p.name]):
                return          # set again to its value (e.g. by a compliance checker): fine
            raise FmuError(
                f"RodFMU parameter {p.name} is fixed after initialization: it keeps "
                f"{self._describe(p, self._params[p.name])}, refused "
                f"{self._describe(p, value)}. Setting it to its current value is accepted; to "
                f"change it, fmi2Reset, set {p.name} and initialize again")
        if self._sim is not None:
            if p.name == "loads.F":
                self._tunable(p, self._sim.set_follower_force, value)
            else:
                self._check_tip_force(value)
                self._tunable(p, self._sim.set_tip_force, value)
        self._params[p.name] = value

    def _set_item_name(self, p: Parameter, value) -> None:
        """``ends_name = "PF"`` is ``ends = 2``; "" leaves the Enumeration as it is."""
        enum = PARAMETER[p.item_of]
        items = [item for item, _ in enum.choices]
        if not isinstance(value, str) or (value and value not in items):
            raise FmuError(f"RodFMU parameter {p.name} = {value!r} is not an item of "
                           f"{enum.name} (allowed: {p.range_text()})")
        if value == self._params[p.name]:
            return
        if value:
            self._set_parameter(enum, items.index(value) + 1)   # the Enumeration's own rules
        elif self._sim is not None:
            raise FmuError(f"RodFMU parameter {p.name} is fixed after initialization (it is "
                           f"{self._params[p.name]!r}); fmi2Reset to change it")
        self._params[p.name] = value

    def _set_output(self, o: Output, value) -> None:
        raise FmuError(f"RodFMU: {o.name} is an output (causality output, computed by "
                       f"fmi2DoStep): it cannot be set (got {value!r})")

    @staticmethod
    def _describe(p: Parameter, value) -> str:
        if p.choices and isinstance(value, str):
            return f"{[i for i, _ in p.choices].index(value) + 1} ({value})"
        unit = f" {p.unit}" if p.unit not in (None, "1") else ""
        return f"{value!r}{unit}"

    def _check_tip_force(self, P_tip) -> None:
        if P_tip != 0.0 and self._params["ends"] != "CF":
            raise FmuError(f"RodFMU input loads.P_tip = {P_tip!r} N needs a free end at s = L, i.e. "
                           f"ends = 3 (CF); this rod has ends = "
                           f"{self._describe(PARAMETER['ends'], self._params['ends'])}. Keep "
                           "loads.P_tip = 0 or choose ends = CF")

    def _tunable(self, p: Parameter, func, *args):
        try:
            func(*args)
        except ValueError as err:
            raise self._refusal(err, p) from None

    def _refusal(self, err: Exception, p: Optional[Parameter] = None) -> FmuError:
        """A rodfmu ValueError as an FmuError naming the FMU variable and its range."""
        text = str(err)
        if p is None:
            p = parameter_of(err)
        if p is None:
            return FmuError(f"RodFMU: {fmu_names(text)}")
        kind = "input" if p.tunable else "parameter"
        return FmuError(f"RodFMU {kind} {p.name}: {fmu_names(text)} (allowed: "
                        f"{p.range_text()})")

    def _scene(self):
        """The Scene of the current parameters; errors name the FMU variable and its range."""
        R, p = self._pkg, self._params
        for q in PARAMETERS:
            if q.choices and not isinstance(p[q.name], str):
                raise FmuError(f"RodFMU parameter {q.name} = {p[q.name]!r} is not one of its "
                               f"Enumeration items (allowed: {q.range_text()})")
        self._check_tip_force(p["loads.P_tip"])
        numerics = dict(N=p["numerics.N"], dt=p["numerics.dt"], rho_inf=p["numerics.rho_inf"],
                        max_newton=p["numerics.max_newton"])
        if p["numerics.controller"] == "pi":
            tol = p.get("_tolerance") or DEFAULT_TOLERANCE
            numerics.update(controller="pi", rtol=tol, atol=tol, dt_max=p["numerics.dt"])
        try:
            loads = section(p, "loads")
            loads["gravity"] = tuple(loads.pop(f"gravity_{c}") for c in "xyz")
            return R.Scene.with_ends(
                p["ends"],
                rod=R.Rod(**section(p, "rod")), fluid=R.Fluid(**section(p, "fluid")),
                loads=R.Loads(**loads),
                perturbation=R.Perturbation(**section(p, "perturbation")),
                numerics=R.Numerics(**numerics),
                outputs=R.Outputs(energies=True, end_loads=True, omega3_mid=True,
                                  follower_moment=True, every=_RECORD_NEVER),
                rotary_inertia=p["rotary_inertia"])
        except ValueError as err:
            raise self._refusal(err) from None

    # --- outputs and state -------------------------------------------------------------------
    def _initialized(self, what: str):
        if self._sim is None:
            raise FmuError(f"RodFMU: {what} before fmi2ExitInitializationMode")
        return self._sim

    def output_values(self) -> list:
        """Every output's value [its unit], in the order of :data:`OUTPUTS` (all are Real):
        what the face keeps after a doStep to answer fmi2GetReal without a round trip."""
        return [self._values[o.name] for o in OUTPUTS]

    def _refresh_outputs(self) -> None:
        out = self._sim.outputs()
        for o in OUTPUTS:
            value = out[o.key] if o.index is None else out[o.key][o.index]
            self._values[o.name] = int(value) if o.kind is Integer else float(value)

    def _get_fmu_state(self):
        # F and P_tip are tunable parameters: the loads travel with params
        return {"bundle": BUILD["id"], "params": dict(self._params), "t0": self._t0,
                "sim": None if self._sim is None else self._sim.get_state()}

    def _set_fmu_state(self, state) -> None:
        """Restore a state, all or nothing: checked against this build, the parameter table
        and the simulation it describes before anything of this instance changes."""
        if "invalid" in state:
            raise FmuError(state["invalid"])
        if state.get("bundle") != BUILD["id"]:
            raise FmuError("RodFMU: this FMU state was made by a different RodFMU build "
                           f"(build {str(state.get('bundle'))[:16]}, this one is "
                           f"{str(BUILD['id'])[:16]})")
        params, t0 = state.get("params"), state.get("t0")
        names = {p.name for p in PARAMETERS}
        if (not isinstance(params, dict) or not names <= set(params)
                or not set(params) <= names | {"_tolerance"}
                or not all(v is None or isinstance(v, (int, float, str))
                           for v in params.values())):
            raise FmuError("RodFMU: this FMU state does not hold the parameters of this FMU")
        if isinstance(t0, bool) or not isinstance(t0, (int, float)) or not math.isfinite(t0):
            raise FmuError(f"RodFMU: FMU state: start time {t0!r} is not a finite number")
        if state["sim"] is None:
            self._params, self._t0, self._sim = dict(params), float(t0), None
            return
        old = self._params
        fixed_changed = any(params.get(k) != old.get(k) for k in set(params) | set(old)
                            if k not in ("loads.F", "loads.P_tip"))
        self._pkg = self._pkg or _package()
        try:
            self._params = dict(params)
            scene = self._scene()           # validates every parameter, names the bad one
            sim = self._sim
            if sim is None or fixed_changed:
                # Only the scene matters here: set_state below replaces every array.
                blank = np.zeros((scene.numerics.N + 1, 12))
                sim = self._pkg.Simulation(scene, state=blank, rates=blank, t0=float(t0))
            saved = sim.get_state() if sim is self._sim else None
            try:
                sim.set_state(state["sim"])     # checked first; it carries the loads
                self._check_loads(sim, params)
            except BaseException:
                if saved is not None:
                    sim.set_state(saved)
                raise
        except ValueError as err:           # snapshot_io.StateError, a bad parameter
            self._params = old
            raise FmuError(f"RodFMU: FMU state refused: {fmu_names(str(err))}") from None
        except BaseException:
            self._params = old
            raise
        self._sim, self._t0 = sim, float(t0)
        self._refresh_outputs()

    @staticmethod
    def _check_loads(sim, params: dict) -> None:
        """The inputs a state names must be the loads its simulation applies (a crafted state
        could say one thing and carry another)."""
        loads = sim.scene.loads
        for name, applied, unit in (("loads.F", loads.F, "N/m"),
                                    ("loads.P_tip", loads.P_tip, "N")):
            if params.get(name) != applied:
                raise ValueError(f"the state says {name} = {params.get(name)!r} {unit} but its "
                                 f"simulation applies {name} = {applied!r} {unit}")

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        snap = _snapshot_io()
        fields = {"bundle": state["bundle"], "params": state["params"], "t0": state["t0"],
                  "initialized": state["sim"] is not None}
        if state["sim"] is not None:
            fields.update(snap.simulation_fields(state["sim"], prefix="sim."))
        return snap.encode(fields, kind="fmu")

    @staticmethod
    def _fmu_state_from_bytes(data: bytes):
        # No exception may leave here (pythonfmu bug 2, and no instance to compensate for):
        # a bad state is refused when it is set. Nothing here runs code from the bytes:
        # snapshot_io parses JSON and raw little-endian numbers; format 1 (a pickle) is
        # refused unread.
        data = bytes(data)
        if not data.startswith(b"RodFMU-state-"):
            return {"invalid": "RodFMU: these bytes are not a serialized RodFMU state"}
        try:
            snap = _snapshot_io()
            fields = snap.decode(data, kind="fmu")
            initialized = fields.get("initialized")
            if not isinstance(initialized, bool):
                raise snap.StateError("field 'initialized' missing")
            return {"bundle": fields.get("bundle"), "params": fields.get("params"),
                    "t0": fields.get("t0"),
                    "sim": snap.simulation_snapshot(fields, prefix="sim.") if initialized
                    else None}
        except Exception as err:
            return {"invalid": f"RodFMU: cannot read this FMU state: {err}"}

    # --- modelDescription ----------------------------------------------------------------------
    def to_xml(self, model_options=dict()) -> Element:
        """pythonfmu's modelDescription, completed (rodfmu/fmu/completion.py): units and
        quantities, min/max, shortest round-trip numbers, Enumerations, outputs
        ``calculated`` with their InitialUnknowns, inputs without direct feedthrough."""
        root = _completion.complete_model_description(
            super().to_xml(model_options), PARAMETERS, OUTPUTS, UNITS, (_START, _STOP, _STEP),
            self._start_text)
        # the FMU is rodfmu's build (its own C face and runtime); pythonfmu declares variables
        root.set("generationTool", f"rodfmu {BUILD['version']} (rodfmu fmu build)")
        return root

    @staticmethod
    def _start_text(p: Parameter) -> str:
        if p.kind is String:
            return p.default
        if p.choices:
            return str([item for item, _ in p.choices].index(p.default) + 1)
        if p.kind is Boolean:
            return "true" if p.default else "false"
        return _num(p.default)
