"""What is simulated: a validated, immutable description of one rod scene.

A :class:`Scene` is checked once, when it is built; every error is a
``ValueError`` that names the field, its unit and the allowed range, so a
scene that constructs is a scene the solver can run. Defaults are the
reference paper's Table 1 (SI units throughout).

Scenes also come from TOML (:meth:`Scene.from_toml`) with the same sections as
the dataclasses below; unknown keys are errors, not warnings.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, fields, replace
from typing import Any, Callable, Mapping, Optional, Sequence

from .errors import ParameterError

END_KINDS = ("clamped", "pinned", "free", "sliding", "driven", "hinge")
MOVING_ENDS = ("driven", "sliding")      # the end kinds a motion(t) may move
DRAG_LAWS = ("none", "morison", "linear")
PLANES = ("in", "out")
END_CODES = {"FF": ("clamped", "clamped"), "PF": ("clamped", "pinned"), "CF": ("clamped", "free"),
             "HF": ("clamped", "hinge")}
# The end codes a base state (rodfmu.base_state) exists for: a buckled rod between two held
# ends. The one list of the API, the CLI, sweeps and the FMU.
BASE_STATE_ENDS = ("FF", "PF", "HF")
# Scene's keys that are not tables (``ends`` is the shortcut for [start]/[end]).
TOP_LEVEL_KEYS = ("ends", "rotary_inertia", "t_end")


# --- small validators, one message format -----------------------------------------------------
# Each raises a ParameterError whose attributes are the field's whole rule (allowed, unit,
# low/high or choices), whatever the value broke; the message says what was wrong with it.
# `rodfmu schema` reads the rules from these attributes.
def _number(name: str, value: Any, unit: str, allowed: str = "any finite number",
            low: Optional[float] = None, high: Optional[float] = None) -> float:
    """``value`` as a float; ``allowed``, ``low``, ``high``: the caller's whole rule."""
    rule = dict(allowed=allowed, unit=unit, low=low, high=high)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(name, value, message=f"{name} must be a number [{unit}], got "
                             f"{value!r}", **rule)
    value = float(value)
    if not math.isfinite(value):
        raise ParameterError(name, value, message=f"{name} must be finite [{unit}], got "
                             f"{value!r}", **rule)
    return value


def _positive(name: str, value: Any, unit: str) -> float:
    value = _number(name, value, unit, "> 0", low=0.0)
    if value <= 0.0:
        raise ParameterError(name, value, "> 0", unit, low=0.0)
    return value


def _non_negative(name: str, value: Any, unit: str) -> float:
    value = _number(name, value, unit, ">= 0", low=0.0)
    if value < 0.0:
        raise ParameterError(name, value, ">= 0", unit, low=0.0)
    return value


def _in_range(name: str, value: Any, lo: float, hi: float, unit: str = "1") -> float:
    allowed = f"[{lo}, {hi}]"
    value = _number(name, value, unit, allowed, low=lo, high=hi)
    if not lo <= value <= hi:
        raise ParameterError(name, value, allowed, unit, low=lo, high=hi,
                             message=f"{name} must be in {allowed} [{unit}], got {value!r}")
    return value


def _integer(name: str, value: Any, lo: int, hi: int) -> int:
    allowed = f"integer in [{lo}, {hi}]"
    if isinstance(value, bool) or not isinstance(value, int) and not (
            isinstance(value, float) and value.is_integer()):
        raise ParameterError(name, value, allowed, "1", low=lo, high=hi,
                             message=f"{name} must be an {allowed}, got {value!r}")
    value = int(value)
    if not lo <= value <= hi:
        raise ParameterError(name, value, allowed, "1", low=lo, high=hi,
                             message=f"{name} must be an {allowed}, got {value!r}")
    return value


def _vector(name: str, value: Any, unit: str) -> tuple[float, float, float]:
    """``value`` as three finite floats (a list in a scene file)."""
    allowed = "three finite numbers (x, y, z)"
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Sequence) \
            or len(value) != 3:
        raise ParameterError(name, value, allowed, unit,
                             message=f"{name} must be {allowed} [{unit}], got {value!r}")
    return tuple(_number(f"{name}[{i}]", v, unit, allowed) for i, v in enumerate(value))


def _stiffness(name: str, value: Any, section: float) -> float:
    """A stiffness [N]: a number > 0, ``inf`` (rigid) or ``"section"`` (the given value)."""
    if value == "section":
        return section
    allowed = "> 0, inf (rigid: the default) or 'section'"
    if isinstance(value, str):
        raise ParameterError(name, value, allowed, "N", low=0.0,
                             message=f"{name} must be {allowed} [N], got {value!r}")
    if isinstance(value, (int, float)) and not isinstance(value, bool) and value == math.inf:
        return math.inf
    value = _number(name, value, "N", allowed, low=0.0)
    if value <= 0.0:
        raise ParameterError(name, value, allowed, "N", low=0.0)
    return value


def _choice(name: str, value: Any, options: Sequence[str]) -> str:
    if value not in options:
        raise ParameterError(name, value, "one of " + ", ".join(map(repr, options)),
                             choices=options)
    return value


def _flag(name: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise ParameterError(name, value, "true or false", choices=(True, False))
    return value


SLACK_RANGE = (1e-4, 0.7)      # slack = 1 - L_ee/L of a base state (FF, PF, HF), inclusive


def check_slack(value: Any, name: str = "slack") -> float:
    """The one rule for the slack 1 − L_ee/L [1] of a base state: a number in SLACK_RANGE
    (rodfmu.base_state, the CLI, sweeps and the FMU apply it). ``name``: the dotted field
    the caller's user wrote (``"base_state.slack"``). Raises :class:`ParameterError`."""
    return _in_range(name, value, *SLACK_RANGE)


def base_state_ends(start_kind: str, end_kind: str) -> Optional[str]:
    """The code in BASE_STATE_ENDS of a scene with these end kinds, or None."""
    for code in BASE_STATE_ENDS:
        if END_CODES[code] == (start_kind, end_kind):
            return code
    return None


def check_base_state_ends(start_kind: str, end_kind: str) -> str:
    """The base-state code ('FF', 'PF' or 'HF') of these end kinds; a ParameterError (field
    ``ends``) if no base state exists for them."""
    code = base_state_ends(start_kind, end_kind)
    if code is None:
        raise ParameterError(
            "ends", (start_kind, end_kind), " or ".join(map(repr, BASE_STATE_ENDS)),
            choices=BASE_STATE_ENDS,
            message="base_state.slack needs ends 'FF' (clamped-clamped), 'PF' (clamped-pinned) "
                    "or 'HF' (clamped-hinged), "
                    f"got start.kind = {start_kind!r}, end.kind = {end_kind!r}")
    return code


def check_base_state_code(code: Any, name: str = "ends") -> str:
    """``code`` if it is one of BASE_STATE_ENDS, else a ParameterError naming ``name``."""
    return _choice(name, code, BASE_STATE_ENDS)


def load_toml(path) -> dict:
    """Parse a TOML file (``tomllib``, or ``tomli`` on Python 3.10): the one reader of scene,
    sweep and CLI files. An unreadable file raises OSError; a file that is not a regular file
    (a FIFO, a device), larger than :data:`rodfmu.io.MAX_TEXT_BYTES`, not UTF-8, not TOML or
    nested too deeply raises ValueError naming the file (and the byte or line)."""
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib
    from .io import read_regular
    raw = read_regular(path, "TOML file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not a text file in UTF-8 (byte {exc.start}: "
                         f"{raw[exc.start:exc.start + 1]!r}); TOML files are UTF-8") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: invalid TOML: {exc}") from None
    except RecursionError:
        raise ValueError(f"{path}: invalid TOML: arrays or tables nested too deeply") from None


HELD_ENDS = ("clamped", "pinned", "driven", "hinge")


def taut_without_state(scene) -> Optional[str]:
    """Why ``scene`` cannot start from the straight rod (None if it can): between two held
    ends a straight inextensible rod is taut, its tension indeterminate. The rule of
    :class:`rodfmu.Simulation` (no initial state) and of ``rodfmu validate``/``run``."""
    if scene.start.kind in HELD_ENDS and scene.end.kind in HELD_ENDS and not scene.rod.stretches:
        return (f"a straight inextensible rod between a {scene.start.kind} and a "
                f"{scene.end.kind} end is taut (its tension is indeterminate and the Jacobian "
                "singular): start from a base state")
    return None


# Magnitudes a rod field may have, and the dimensionless groups it may form: outside them the
# characteristic scales (time √(mL⁴/EI), force EI/L², ...) overflow or lose every digit, and
# the solver would fail with a message naming the wrong thing.
ROD_MAGNITUDE = (1e-30, 1e30)
ROD_GROUPS = {"A": (1e-6, 1e6), "d/L": (1e-9, 1.0), "time scale": (1e-9, 1e9)}


def _checked_rod_scales(rod) -> None:
    units = {"EI": "N m^2", "A": "1", "m": "kg/m", "L": "m", "d": "m"}
    lo, hi = ROD_MAGNITUDE
    for name, unit in units.items():
        value = getattr(rod, name)
        if not lo <= value <= hi:
            raise ParameterError(f"rod.{name}", value, f"[{lo:g}, {hi:g}]", unit, low=lo, high=hi,
                                 message=f"rod.{name} must be in [{lo:g}, {hi:g}] [{unit}], got "
                                 f"{value!r}: outside, the rod's characteristic scales overflow")
    # (group, value, field to blame, the group in words, why); unit of each group: 1, 1, s
    checks = (("A", rod.A, "rod.A", "rod.A = GJ/EI", "torsion and bending stiffness differ by "
               "more than the solver's precision can carry"),
              ("d/L", rod.d / rod.L, "rod.d", "rod.d / rod.L", "a Kirchhoff rod is slender (d < L)"),
              ("time scale", math.sqrt(rod.m / rod.EI) * rod.L ** 2, "rod.m",
               "the bending time scale sqrt(rod.m rod.L^4 / rod.EI) [s]",
               "set rod.EI, rod.m and rod.L to physical values"))
    for key, value, name, what, why in checks:
        a, b = ROD_GROUPS[key]
        if not a <= value <= b:
            raise ParameterError(name, getattr(rod, name[4:]), f"{what} in [{a:g}, {b:g}]",
                                 "s" if key == "time scale" else "1", low=a, high=b,
                                 message=f"{what} must be in [{a:g}, {b:g}], got {value:.3g}: "
                                 f"{why}")


# --- the sections -----------------------------------------------------------------------------
@dataclass(frozen=True)
class Rod:
    """Uniform, isotropic rod (paper Table 1): inextensible and unshearable by default.

    EI [N m²] bending stiffness; A [1] = GJ/EI; m [kg/m] mass per length;
    L [m] length; d [m] diameter (drag and rotary inertia of a solid circle).
    EA [N] axial and GA [N] shear stiffness (the shear coefficient included): ``inf`` (the
    default) keeps the Kirchhoff rod of the paper, a number makes it stretch or shear (the
    special Cosserat rod, docs/stretch.md), ``"section"`` takes the solid circle's value
    (:meth:`section_stiffness`).
    """
    EI: float = 29.231
    A: float = 0.8
    m: float = 0.2019
    L: float = 8.0
    d: float = 0.0096
    EA: float = math.inf
    GA: float = math.inf

    def __post_init__(self):
        for name, unit in (("EI", "N m^2"), ("A", "1"), ("m", "kg/m"), ("L", "m"), ("d", "m")):
            object.__setattr__(self, name, _positive(f"rod.{name}", getattr(self, name), unit))
        _checked_rod_scales(self)
        section = dict(zip(("EA", "GA"), self.section_stiffness()))
        for name in ("EA", "GA"):
            object.__setattr__(self, name, _stiffness(f"rod.{name}", getattr(self, name),
                                                      section[name]))

    def section_stiffness(self) -> tuple[float, float]:
        """(EA, k GA) [N] of a solid circle of diameter d with this EI and GJ: E = 64 EI/(π d⁴),
        G = 32 GJ/(π d⁴), ν = EI/GJ − 1, and Cowper's coefficient k = 6(1 + ν)/(7 + 6ν)."""
        area = math.pi * self.d ** 2 / 4.0
        E = 64.0 * self.EI / (math.pi * self.d ** 4)
        G = 32.0 * self.GJ / (math.pi * self.d ** 4)
        nu = 1.0 / self.A - 1.0
        return E * area, 6.0 * (1.0 + nu) / (7.0 + 6.0 * nu) * G * area

    @property
    def stretches(self) -> bool:
        """True if the rod stretches or shears (a finite EA or GA)."""
        return math.isfinite(self.EA) or math.isfinite(self.GA)

    @property
    def GJ(self) -> float:
        """Torsional stiffness [N m²]."""
        return self.A * self.EI

    @property
    def rotary_inertia(self) -> tuple[float, float, float]:
        """I_m = ρ diag(I, I, 2I) per unit length [kg m], ρ = m/(πd²/4), I = πd⁴/64."""
        j = self.m * self.d ** 2 / 16.0
        return (j, j, 2.0 * j)

    @property
    def time_scale(self) -> float:
        """Bending time scale √(m L⁴ / EI) [s]."""
        return math.sqrt(self.m * self.L ** 4 / self.EI)


@dataclass(frozen=True)
class Fluid:
    """Drag law and its coefficients.

    drag: 'none', 'morison' (paper eq. 7) or 'linear' (resistive force theory).
    rho_f [kg/m³]; C_n, C_t [1] Morison normal/tangential coefficients;
    c_n, c_t [N s/m²] linear drag per unit length and unit speed.
    """
    drag: str = "morison"
    rho_f: float = 1000.0
    C_n: float = 0.1
    C_t: float = 0.01
    c_n: float = 1.0
    c_t: float = 0.5

    def __post_init__(self):
        _choice("fluid.drag", self.drag, DRAG_LAWS)
        object.__setattr__(self, "rho_f", _non_negative("fluid.rho_f", self.rho_f, "kg/m^3"))
        for name in ("C_n", "C_t"):
            object.__setattr__(self, name, _non_negative(f"fluid.{name}", getattr(self, name), "1"))
        for name in ("c_n", "c_t"):
            object.__setattr__(self, name, _non_negative(f"fluid.{name}", getattr(self, name),
                                                         "N s/m^2"))


@dataclass(frozen=True)
class End:
    """Condition at one end.

    kind: 'clamped' (v = ω = 0), 'pinned' (v = 0, κ = 0), 'free' (f = applied
    force, κ = 0), 'sliding' (a clamp that slides freely along a3: v⊥ = 0, ω = 0,
    f3 = applied axial force), 'hinge' (v = 0, turns only about the section's a2 axis, no
    moment about it: ω1 = ω3 = 0, κ2 = 0; a2 is normal to the plane planar base states
    buckle in) or 'driven' (v and ω prescribed). ``motion(t)`` returns the
    body-frame (v [m/s], ω [rad/s]) of a driven end at time t [s]; Python API only. A
    'sliding' end may have a ``motion`` too: it turns with ω(t) and moves across its axis
    with (v1, v2)(t) while it slides freely along it (v3 is not read); held at s = L, its
    support moves with it.
    """
    kind: str = "clamped"
    motion: Optional[Callable[[float], tuple[Sequence[float], Sequence[float]]]] = None

    def __post_init__(self):
        # field names without the section: an End does not know whether it is the start or
        # the end (Scene.from_dict adds it)
        try:
            _choice("kind", self.kind, END_KINDS)
        except ParameterError as err:
            raise ParameterError("kind", self.kind, err.allowed, choices=END_KINDS,
                                 message=f"end {err}") from None
        if self.kind == "driven" and not callable(self.motion):
            raise ParameterError("motion", self.motion, "a callable t -> (v(3), omega(3))",
                                 message="a 'driven' end needs motion: a callable "
                                         "t -> (v(3), omega(3))")
        if self.kind not in MOVING_ENDS and self.motion is not None:
            raise ParameterError("motion", self.motion, "None unless kind is 'driven' or 'sliding'",
                                 message=f"motion is only for 'driven' and 'sliding' ends, not "
                                         f"{self.kind!r}")
        if self.motion is not None and not callable(self.motion):
            raise ParameterError("motion", self.motion, "a callable t -> (v(3), omega(3))",
                                 message="motion must be a callable t -> (v(3), omega(3))")


@dataclass(frozen=True)
class Loads:
    """Loads. Follower (body-frame, active): F [N/m] force density, toward s = 0 for F > 0;
    P_tip [N] force −P_tip a3 on the end s = L: a follower force at a free end
    (Beck's column), an axial compression at a sliding end (Euler's column).

    Dead (world-fixed, docs/dead_loads.md), in the global frame in which the straight
    rod lies along e3 from s = 0: ``gravity`` [m/s²], the rod's weight less its buoyancy
    in the fluid (the fluid is there when its drag law is not 'none'); ``start_force`` and
    ``end_force`` [N], forces on a free end at s = 0 and s = L."""
    F: float = 0.0
    P_tip: float = 0.0
    gravity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    start_force: tuple[float, float, float] = (0.0, 0.0, 0.0)
    end_force: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self):
        object.__setattr__(self, "F", _number("loads.F", self.F, "N/m"))
        object.__setattr__(self, "P_tip", _number("loads.P_tip", self.P_tip, "N"))
        object.__setattr__(self, "gravity", _vector("loads.gravity", self.gravity, "m/s^2"))
        for name in ("start_force", "end_force"):
            object.__setattr__(self, name, _vector(f"loads.{name}", getattr(self, name), "N"))

    @property
    def dead(self) -> bool:
        """True if any world-fixed load acts."""
        return any(self.gravity) or any(self.start_force) or any(self.end_force)


@dataclass(frozen=True)
class Perturbation:
    """A small kick: the force density ``amplitude · sin(π s/L) · sin²(π t/duration)``
    along a1 ('in': in the plane of a planar base state) or a2 ('out'), for
    0 ≤ t ≤ duration. amplitude [N/m], duration [s]; amplitude 0 = no kick.

    Any direction: ``angle`` [rad] turns the kick about the rod's axis a3, from the
    plane's director toward the next one (a1 toward a2, a2 toward −a1); the kick's
    components along a1 and a2 are then ``cos θ`` and ``sin θ`` of it (θ = angle, plus
    π/2 for 'out'). ``lag`` [s] ≥ 0 delays the a2 component: its pulse acts for
    lag ≤ t ≤ lag + duration, so the kick turns and can start a swirl (angle = π/4,
    lag = duration: a kick along a1, then one along a2, each amplitude/√2)."""
    amplitude: float = 0.0
    plane: str = "in"
    duration: float = 0.5
    angle: float = 0.0
    lag: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "amplitude",
                           _number("perturbation.amplitude", self.amplitude, "N/m"))
        _choice("perturbation.plane", self.plane, PLANES)
        object.__setattr__(self, "duration",
                           _positive("perturbation.duration", self.duration, "s"))
        object.__setattr__(self, "angle", _number("perturbation.angle", self.angle, "rad"))
        object.__setattr__(self, "lag", _non_negative("perturbation.lag", self.lag, "s"))

    @property
    def direction(self) -> tuple[float, float]:
        """Weights (c1, c2) of the kick along a1 and a2 (exact for angle = 0)."""
        if self.angle == 0.0:
            return (1.0, 0.0) if self.plane == "in" else (0.0, 1.0)
        theta = self.angle + (0.0 if self.plane == "in" else 0.5 * math.pi)
        return (math.cos(theta), math.sin(theta))


CONTROLLERS = ("constant", "pi")
COMPATIBILITY = ("auto", "box", "geometric", "conjugate")     # see docs/supports.md
# the conjugate rows' fast mode of f needs generalized-α's damping: measured (FF, slack 0.3,
# F = 10 N/m, out-of-plane kick, dt 10/5/2.5 ms) ρ∞ = 0.95 runs at N = 12 and 24, 0.97 at
# N = 12, 0.99 and 1 fail at every dt
CONJUGATE_RHO_INF_MAX = 0.95
SCHEMES = ("generalized-alpha", "midpoint")       # time integrators, see Numerics
NEWTON_SOLVERS = ("auto", "simplified", "full")   # the step's Newton, see Numerics
SUPPORTS = ("auto", "step", "projection")        # how a held far end is held, see Numerics


@dataclass(frozen=True)
class Numerics:
    """N cells; dt [s] step (the first step for controller 'pi'); rho_inf ∈ [0, 1]
    high-frequency spectral radius; newton_tol [1] on the scaled update;
    max_newton iterations; min_dt_ratio: the smallest step the halving may reach,
    as a fraction of dt. controller: 'constant' (fixed dt) or 'pi' (adaptive: an H211b
    PI law on generalized-α's local error, estimated from the last four states, held to
    rtol, atol [1] × (h/T)^(1/3) with T the rod's time scale; it starts with two
    backward-Euler steps, so it needs no initial rates; docs/accuracy.md); dt_max [s]:
    largest adaptive step (0: no limit). compatibility: the rows of eqs. (3)–(4), 'box' (the
    plain box scheme, whose semi-discrete energy balance is exact; the far support then
    drifts at O(ds²) and is projected back after each step, its energy booked as
    W_supports) or 'geometric' (exact time derivatives of the rebuilt frames and chords:
    the far pose is an exact invariant, at an O(ds²) energy-balance defect); 'auto' (the
    default) is 'geometric' for the 'pi' controller with a held far end (its error
    estimate would see the box rows' projected drift as an error no step removes) and for
    the midpoint scheme with a held far end (projecting that drift feeds energy into
    torsional waves it does not damp), 'box' otherwise; 'conjugate' (the geometric rows in
    each cell's strain k̃, found from κ̄ and f̄ by a cell law, with momentum rows conjugate to
    them: the far pose and the energy identity hold together, nothing is booked to
    W_supports; held in the step, so not with the projection, the midpoint scheme or a start
    that is not clamped; a coarse rod under a large compression is refused); see
    docs/supports.md. scheme: the
    time integrator, 'generalized-alpha' (numerical damping of unresolved waves set by
    rho_inf) or 'midpoint' (the implicit midpoint rule: with the box rows the energy
    balance holds exactly at any dt, for conservative runs and fast waves that must not
    be damped; rho_inf is ignored; controller must be 'constant'; docs/hard_cases.md).
    newton: the solver of each step, 'simplified' (keeps one Jacobian factorization over
    iterations and steps while it contracts: each answer within the Newton tolerance of full
    Newton's, 2–2.5× faster per step) or 'full' (a new Jacobian every iteration: converged
    to round-off, for a conservation law that must hold to the tolerance over very many
    steps); 'auto' (the default) is 'full' for the midpoint scheme (its exact energy
    balance), 'simplified' otherwise; docs/performance.md.
    supports: how a clamped, pinned, hinged or sliding end at s = L is held at position
    level, 'step' (its pose rows replace its velocity rows in every step's Newton system:
    the pose holds to the Newton tolerance after every step, nothing is changed after the
    step; needs a clamped start) or 'projection' (κ projected onto the support after every
    step); 'auto' (the default) is 'step' with a clamped start, 'projection' otherwise;
    docs/supports.md."""
    N: int = 64
    dt: float = 1e-3
    rho_inf: float = 0.5
    newton_tol: float = 1e-10
    max_newton: int = 12
    min_dt_ratio: float = 2.0 ** -12
    controller: str = "constant"
    rtol: float = 1e-4
    atol: float = 1e-4
    dt_max: float = 0.0
    compatibility: str = "auto"
    scheme: str = "generalized-alpha"
    newton: str = "auto"
    supports: str = "auto"

    def __post_init__(self):
        object.__setattr__(self, "N", _integer("numerics.N", self.N, 4, 100_000))
        object.__setattr__(self, "dt", _positive("numerics.dt", self.dt, "s"))
        object.__setattr__(self, "rho_inf", _in_range("numerics.rho_inf", self.rho_inf, 0.0, 1.0))
        object.__setattr__(self, "newton_tol",
                           _in_range("numerics.newton_tol", self.newton_tol, 1e-15, 1e-2))
        object.__setattr__(self, "max_newton", _integer("numerics.max_newton", self.max_newton, 1, 100))
        object.__setattr__(self, "min_dt_ratio",
                           _in_range("numerics.min_dt_ratio", self.min_dt_ratio, 1e-12, 1.0))
        _choice("numerics.controller", self.controller, CONTROLLERS)
        object.__setattr__(self, "rtol", _in_range("numerics.rtol", self.rtol, 0.0, 1.0))
        object.__setattr__(self, "atol", _in_range("numerics.atol", self.atol, 1e-14, 1.0))
        object.__setattr__(self, "dt_max", _non_negative("numerics.dt_max", self.dt_max, "s"))
        _choice("numerics.compatibility", self.compatibility, COMPATIBILITY)
        _choice("numerics.scheme", self.scheme, SCHEMES)
        _choice("numerics.newton", self.newton, NEWTON_SOLVERS)
        _choice("numerics.supports", self.supports, SUPPORTS)
        if self.compatibility == "conjugate" and self.scheme == "midpoint":
            raise ParameterError("numerics.compatibility", self.compatibility, "'auto', 'box' "
                                 "or 'geometric' with numerics.scheme 'midpoint'",
                                 choices=("auto", "box", "geometric"),
                                 message="numerics.compatibility = 'conjugate' needs numerics."
                                         "scheme = 'generalized-alpha': the cell law gives the "
                                         "internal force a fast mode that the midpoint rule "
                                         "does not damp (docs/supports.md)")
        if self.compatibility == "conjugate" and self.rho_inf > CONJUGATE_RHO_INF_MAX:
            raise ParameterError("numerics.rho_inf", self.rho_inf, f"in [0, "
                                 f"{CONJUGATE_RHO_INF_MAX}] with numerics.compatibility "
                                 "'conjugate'",
                                 message=f"numerics.rho_inf must be in [0, {CONJUGATE_RHO_INF_MAX}]"
                                         f" with numerics.compatibility = 'conjugate', got "
                                         f"{self.rho_inf!r}: the cell law gives the internal "
                                         "force a fast mode that generalized-alpha must damp "
                                         "(docs/supports.md)")
        if self.compatibility == "conjugate" and self.supports == "projection":
            raise ParameterError("numerics.supports", self.supports, "'auto' or 'step' with "
                                 "numerics.compatibility 'conjugate'", choices=("auto", "step"),
                                 message="numerics.compatibility = 'conjugate' holds the far "
                                         "support in the step; numerics.supports = "
                                         "'projection' is not available with it")
        if self.scheme == "midpoint" and self.controller == "pi":
            raise ParameterError("numerics.scheme", self.scheme, "'generalized-alpha' when "
                                 "numerics.controller is 'pi'", choices=("generalized-alpha",),
                                 message="numerics.scheme = 'midpoint' needs numerics.controller"
                                         " = 'constant': the 'pi' controller's error estimate "
                                         "is generalized-alpha's")

    @property
    def base_state_rows(self) -> str:
        """The rows a base state for these numerics must be an equilibrium of
        (``rodfmu.base_state.base_state(..., compatibility=)``): 'conjugate' with the conjugate
        rows, else 'box' (the box and geometric rows share their equilibria)."""
        return "conjugate" if self.compatibility == "conjugate" else "box"


@dataclass(frozen=True)
class Outputs:
    """Which outputs are computed and recorded; each costs nothing when off.
    state: the nodal (κ, v, ω, f), body frame, (N+1, 12) per sample (for fields such as the
    tension f3 in plots and movies). every: record one sample per ``every`` steps."""
    energies: bool = True
    end_loads: bool = True
    omega3_mid: bool = True
    follower_moment: bool = False
    shape: bool = False
    state: bool = False
    every: int = 1

    def __post_init__(self):
        for f in fields(self):
            if f.name != "every":
                _flag(f"outputs.{f.name}", getattr(self, f.name))
        object.__setattr__(self, "every", _integer("outputs.every", self.every, 1, 10 ** 9))

    @property
    def kinematics(self) -> bool:
        """True if any requested output needs the frames or the centerline."""
        return self.end_loads or self.follower_moment or self.shape


# The tables of a scene, in the order of Scene's fields: the one list of Scene, its TOML
# reader, the schema and the sweep grid.
SECTIONS = {"rod": Rod, "fluid": Fluid, "start": End, "end": End, "loads": Loads,
            "perturbation": Perturbation, "numerics": Numerics, "outputs": Outputs}


@dataclass(frozen=True)
class Scene:
    """One simulation: rod, fluid, ends at s = 0 and s = L, loads, effects, numerics, outputs.

    t_end [s] is the time :meth:`rodfmu.Simulation.run` integrates to.
    rotary_inertia switches the I_m terms of eq. (2) on or off.
    """
    rod: Rod = field(default_factory=Rod)
    fluid: Fluid = field(default_factory=Fluid)
    start: End = field(default_factory=End)
    end: End = field(default_factory=End)
    loads: Loads = field(default_factory=Loads)
    perturbation: Perturbation = field(default_factory=Perturbation)
    numerics: Numerics = field(default_factory=Numerics)
    outputs: Outputs = field(default_factory=Outputs)
    rotary_inertia: bool = True
    t_end: float = 1.0

    def __post_init__(self):
        for name, cls in SECTIONS.items():
            if not isinstance(getattr(self, name), cls):
                raise ParameterError(name, getattr(self, name), f"a {cls.__name__}")
        _flag("rotary_inertia", self.rotary_inertia)
        object.__setattr__(self, "t_end", _non_negative("t_end", self.t_end, "s"))
        if self.loads.P_tip != 0.0 and self.end.kind not in ("free", "sliding"):
            raise ParameterError("loads.P_tip", self.loads.P_tip,
                                 "0 unless end.kind is 'free' or 'sliding'", "N",
                                 message="loads.P_tip needs a 'free' or 'sliding' end at s = L, "
                                         f"got {self.end.kind!r}")
        for key, end in (("start_force", self.start), ("end_force", self.end)):
            if any(getattr(self.loads, key)) and end.kind != "free":
                where = key.split("_")[0]
                raise ParameterError(f"loads.{key}", getattr(self.loads, key),
                                     f"(0, 0, 0) unless {where}.kind is 'free'", "N",
                                     message=f"loads.{key} acts on a 'free' end; {where}.kind "
                                             f"is {end.kind!r}")
        if self.rod.stretches:
            num = self.numerics
            if num.scheme != "generalized-alpha" or num.compatibility not in ("auto", "box"):
                raise ParameterError("numerics.compatibility", num.compatibility,
                                     "'auto' or 'box', with numerics.scheme 'generalized-alpha', "
                                     "for a rod that stretches or shears", choices=("auto", "box"),
                                     message=f"numerics.compatibility = {num.compatibility!r} "
                                             f"with numerics.scheme = {num.scheme!r}: a rod that "
                                             "stretches or shears (finite rod.EA or rod.GA) runs "
                                             "with the box rows ('auto' or 'box') and "
                                             "generalized-α")
        if self.loads.dead and self.numerics.scheme != "generalized-alpha":
            raise ParameterError("numerics.scheme", self.numerics.scheme,
                                 "'generalized-alpha' with dead loads", choices=("generalized-alpha",),
                                 message="dead loads (loads.gravity, start_force, end_force) "
                                         "need numerics.scheme = 'generalized-alpha'")
        if self.start.kind == "free" and self.end.kind == "free":
            raise ParameterError("end.kind", self.end.kind, "not 'free' when start.kind is 'free'",
                                 message="both ends free: the rod has no support; clamp or pin "
                                         "one end")
        if self.numerics.supports == "step" and self.start.kind != "clamped":
            raise ParameterError("numerics.supports", self.numerics.supports,
                                 "'auto' or 'projection' unless start.kind is 'clamped'",
                                 choices=("auto", "projection"),
                                 message="numerics.supports = 'step' needs a clamped start (the "
                                         "far pose is rebuilt from the s = 0 section, which "
                                         f"must not move during the step); got start.kind "
                                         f"{self.start.kind!r}")
        if (self.numerics.compatibility == "conjugate" and self.start.kind != "clamped"
                and self.end.kind in ("clamped", "pinned", "hinge", "sliding")):
            raise ParameterError("numerics.compatibility", self.numerics.compatibility,
                                 "'auto', 'box' or 'geometric' unless start.kind is 'clamped' "
                                 "or the far end is free or driven",
                                 choices=("auto", "box", "geometric"),
                                 message="numerics.compatibility = 'conjugate' holds the far "
                                         "support in the step, which needs a clamped start; got "
                                         f"start.kind {self.start.kind!r}")

    # --- convenience constructors ----------------------------------------------------------
    @classmethod
    def with_ends(cls, code: str, **kwargs) -> "Scene":
        """Scene with the paper's end codes: 'FF' clamped–clamped, 'PF' clamped–pinned,
        'CF' clamped–free (cantilever); and 'HF', clamped at s = 0, hinged at s = L."""
        _choice("ends", code, tuple(END_CODES))
        a, b = END_CODES[code]
        return cls(start=End(a), end=End(b), **kwargs)

    def replace(self, **changes) -> "Scene":
        """A copy with some sections replaced (validated again)."""
        return replace(self, **changes)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "Scene":
        """Build from nested mappings with the section names of the dataclasses.

        ``ends = "FF"`` may replace ``[start]``/``[end]``; unknown keys are errors.
        """
        data = dict(data)
        kwargs: dict[str, Any] = {}
        code = data.pop("ends", None)
        if code is not None:
            _choice("ends", code, tuple(END_CODES))
            if "start" in data or "end" in data:
                raise ParameterError("ends", code, "absent when [start] or [end] is given",
                                     message="give either ends = 'FF'|'PF'|'CF'|'HF' or "
                                             "[start]/[end], not both")
            kwargs["start"], kwargs["end"] = (End(k) for k in END_CODES[code])
        for key, value in data.items():
            if key in SECTIONS:
                kwargs[key] = _section(key, value)
            elif key in TOP_LEVEL_KEYS:
                kwargs[key] = value
            else:
                allowed = (*TOP_LEVEL_KEYS, *sorted(SECTIONS))
                raise ParameterError(key, value, "a key of a scene", choices=allowed,
                                     message=f"unknown key {key!r}; allowed: "
                                             + ", ".join(allowed))
        return cls(**kwargs)

    @classmethod
    def from_toml(cls, path: str | os.PathLike) -> "Scene":
        """Read a scene file (schema: docs/scenes.md, or ``rodfmu schema``)."""
        return cls.from_dict(load_toml(path))


def split_key(name: str, where: str = "") -> tuple[Optional[str], str]:
    """(table, field) of a dotted key of a scene file: ``"numerics.N"`` -> ``("numerics",
    "N")``, ``"t_end"`` -> ``(None, "t_end")``, ``"base_state.slack"`` -> ``("base_state",
    "slack")``. A key that names no field is a ParameterError naming ``where + name`` and
    listing what is allowed. The one rule of ``rodfmu run --set`` and a sweep's grid keys."""
    if name in TOP_LEVEL_KEYS:
        return None, name
    if name == "base_state.slack":
        return "base_state", "slack"
    head, _, tail = name.partition(".")
    if head in SECTIONS and tail:
        names = [f.name for f in fields(SECTIONS[head]) if f.name != "motion"]
        if tail in names:
            return head, tail
        raise ParameterError(f"{where}{name}", name, "a field of [" + head + "]", choices=names,
                             message=f"{where}{name}: [{head}] has no field {tail!r}; "
                                     "allowed: " + ", ".join(names))
    raise ParameterError(f"{where}{name}", name, "'section.field', 'base_state.slack' or a "
                         "top-level scene key",
                         message=f"{where}{name}: a key must be 'section.field' (sections: "
                                 f"{', '.join(SECTIONS)}), 'base_state.slack' or one of "
                                 f"{', '.join(TOP_LEVEL_KEYS)}")


def set_key(data: dict, name: str, value: Any, where: str = "") -> None:
    """Set the dotted key ``name`` (see :func:`split_key`) of the scene-file dict ``data``
    (nested tables, as read from TOML; ``base_state`` is one of them) to ``value``, in place.
    The value is checked when the Scene is built from ``data``, which names the key."""
    table, key = split_key(name, where)
    if table is None:
        data[key] = value
        return
    section = data.setdefault(table, {})
    if not isinstance(section, dict):
        raise ParameterError(f"{where}{table}", section, "a table",
                             message=f"[{table}] must be a table to set {name!r}")
    section[key] = value


def _section(key: str, value: Any):
    """The section ``key`` of a scene (a SECTIONS class) from its TOML table ``value``."""
    if not isinstance(value, Mapping):
        raise ParameterError(key, value, "a table of fields",
                             message=f"[{key}] must be a table of fields, got {value!r}")
    known = sorted({f.name for f in fields(SECTIONS[key])} - {"motion"})
    for k in value:
        if k not in known:
            raise ParameterError(f"{key}.{k}", value[k], "a field of the section", choices=known,
                                 message=f"unknown key {key}.{k}; allowed: {', '.join(known)}")
    try:
        return SECTIONS[key](**value)
    except ParameterError as err:
        if SECTIONS[key] is not End:
            raise
        # End cannot know which end it is: say it here (start.kind / end.kind)
        hint = (" (a driven end's motion is a Python callable: use the Python API)"
                if value.get("kind") == "driven" else "")
        raise ParameterError(f"{key}.kind", value.get("kind", "clamped"), err.allowed,
                             choices=err.choices, message=f"{key}.kind: {err}{hint}") from None
