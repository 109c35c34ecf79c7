"""The model: a scene packed into the arrays the numba core reads, held once.

:class:`Model` owns the scene as it runs: the packed parameters and flags, the
characteristic scales, the end conditions and their right-hand sides, and the
live loads. ``Model.scene`` is always the scene that runs: a load changed between
steps replaces the scene (``dataclasses.replace``) and repacks the parameters, so
a saved file, a snapshot and the next step all see the same F and P_tip.
"""
from __future__ import annotations

import dataclasses
import json
import math

import numpy as np

from .core import layout as lay
from .core.cell_law import cell_strains as _cell_strains
from .core.discretization import NBC
from .ends import END_COMPONENTS, SUPPORT_CODES
from .errors import ParameterError
from .scene import Scene

_DRAG_CODES = {"none": lay.DRAG_NONE, "morison": lay.DRAG_MORISON, "linear": lay.DRAG_LINEAR}
TIP_LOADED_ENDS = ("free", "sliding")      # end kinds at s = L that P_tip may load


def support_method(scene: Scene) -> str:
    """'none', 'step' or 'projection': how ``scene``'s far end is held (Numerics.supports)."""
    if scene.end.kind not in SUPPORT_CODES:
        return "none"
    method = scene.numerics.supports
    if method == "auto":
        method = "step" if scene.start.kind == "clamped" else "projection"
    return method


_COMPAT_CODES = {"box": lay.COMPAT_BOX, "geometric": lay.COMPAT_GEOMETRIC,
                 "conjugate": lay.COMPAT_CONJUGATE}


def compatibility_rows(scene: Scene) -> str:
    """'box', 'geometric' or 'conjugate': the compatibility rows ``scene`` runs with
    (Numerics.compatibility)."""
    rows = scene.numerics.compatibility
    if rows == "auto":
        # with the projection, the 'pi' estimate would read the box rows' projected drift as
        # an error, and the midpoint rule has no damping for the energy that projecting that
        # drift feeds into torsional waves (docs/hard_cases.md): both take the rows whose far
        # pose is an invariant. Held in the step, nothing is projected: the box rows.
        # (A rod that stretches or shears has the box rows only: docs/stretch.md.)
        projected = support_method(scene) == "projection"
        needs_invariant = scene.numerics.controller == "pi" or scene.numerics.scheme == "midpoint"
        rows = ("geometric" if projected and needs_invariant and not scene.rod.stretches
                else "box")
    return rows


def pack_parameters(scene: Scene):
    """(par, flags) arrays of :mod:`rodfmu.core.layout` for ``scene``."""
    rod, fluid = scene.rod, scene.fluid
    par = np.zeros(lay.NPAR)
    flags = np.zeros(lay.NFLAGS, dtype=np.int64)
    par[lay.P_EI1] = par[lay.P_EI2] = rod.EI
    par[lay.P_GJ] = rod.GJ
    par[lay.P_M] = rod.m
    par[lay.P_J1:lay.P_J3 + 1] = rod.rotary_inertia
    par[lay.P_DS] = rod.L / scene.numerics.N
    par[lay.P_FOLLOW] = scene.loads.F
    flags[lay.S_FOLLOW] = scene.loads.F != 0.0
    flags[lay.S_ROTARY] = scene.rotary_inertia
    flags[lay.S_DRAG] = _DRAG_CODES[fluid.drag]
    flags[lay.S_COMPAT] = _COMPAT_CODES[compatibility_rows(scene)]
    flags[lay.S_STRETCH] = rod.stretches
    par[lay.P_CS] = 1.0 / rod.GA                  # 0 for a rod that does not shear
    par[lay.P_CE] = 1.0 / rod.EA
    if fluid.drag == "morison":
        par[lay.P_DRAG_N] = 0.5 * fluid.rho_f * rod.d * fluid.C_n
        par[lay.P_DRAG_T] = 0.5 * fluid.rho_f * rod.d * math.pi * fluid.C_t
    elif fluid.drag == "linear":
        par[lay.P_DRAG_N] = fluid.c_n
        par[lay.P_DRAG_T] = fluid.c_t
    return par, flags


def cell_strains(par, flags, y) -> np.ndarray:
    """The cell strains k̃ (N, 3) [1/m] of state ``y`` (N+1, 12) that its frames, centerline and
    strain energy are built from: κ̄ per cell, or the cell law's with the conjugate rows
    (docs/supports.md). A ValueError if a cell law has no solution (a cell past its
    buckling load)."""
    out = np.empty((y.shape[0] - 1, 3))
    if not _cell_strains(y, par, flags, out):
        raise ValueError("a cell of the conjugate rows is past its buckling load (the cell "
                         "law has no solution): numerics.N must be larger")
    return out


def characteristic_scales(scene: Scene):
    """Sizes of (κ, v, ω, f) [1/m, m/s, 1/s, N] and of the four balance laws.

    Returns (varscale (12,), rowscale (12,)); rowscale multiplies residual rows
    so that every row is O(1) for O(1) dimensionless unknowns.
    """
    rod = scene.rod
    L, T = rod.L, rod.time_scale
    var = np.repeat([1.0 / L, L / T, 1.0 / T, rod.EI / L ** 2], 3)
    row = np.repeat([L ** 3 / rod.EI, L ** 2 / rod.EI, T, L * T], 3)
    return var, row


def checked_array(name, value, shape):
    """``value`` as a finite float array of ``shape`` (zeros if None), or a ValueError."""
    if value is None:
        return np.zeros(shape)
    arr = np.array(value, dtype=float)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape} (N+1 nodes × 12), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite everywhere")
    return arr


def ends_do_work(scene: Scene) -> bool:
    """True if the ends can do work on the rod: a driven end, a tip force P_tip ≠ 0 or a
    dead end force.

    The one formula: the work observer books end power only then (as ``W_follower``
    for P_tip, a follower force at a free end; ``W_ends`` for a driven end or a dead force)."""
    loads = scene.loads
    return ("driven" in (scene.start.kind, scene.end.kind) or loads.P_tip != 0.0
            or any(loads.start_force) or any(loads.end_force)
            or scene.start.motion is not None or scene.end.motion is not None)


def weight_density(scene: Scene) -> np.ndarray:
    """The rod's weight less its buoyancy per unit length [N/m], global frame:
    (m − ρ_f π d²/4) g in a fluid (a drag law other than 'none'), m g without one."""
    rod, fluid = scene.rod, scene.fluid
    displaced = fluid.rho_f * math.pi * rod.d ** 2 / 4.0 if fluid.drag != "none" else 0.0
    return (rod.m - displaced) * np.array(scene.loads.gravity)


def checked_loads(scene: Scene, F: float, P_tip: float):
    """(F [N/m], P_tip [N]) as floats, or a ValueError naming the load (finite; P_tip ≠ 0
    only on a free or sliding end at s = L)."""
    F, P_tip = float(F), float(P_tip)
    if not math.isfinite(F):
        raise ValueError(f"F must be finite [N/m], got {F!r}")
    if not math.isfinite(P_tip):
        raise ValueError(f"P_tip must be finite [N], got {P_tip!r}")
    if P_tip != 0.0 and scene.end.kind not in TIP_LOADED_ENDS:
        raise ValueError(f"P_tip needs a 'free' or 'sliding' end at s = L, "
                         f"got {scene.end.kind!r}")
    return F, P_tip


def scene_fingerprint(scene: Scene) -> str:
    """JSON of everything of ``scene`` a trajectory depends on: all but F and P_tip (they
    travel with a state) and t_end (a driven end's motion by its qualified name)."""
    def default(obj):
        return f"{getattr(obj, '__module__', '?')}.{getattr(obj, '__qualname__', type(obj).__name__)}"
    data = dataclasses.asdict(scene)
    del data["loads"]["F"], data["loads"]["P_tip"], data["t_end"]
    return json.dumps(data, default=default, sort_keys=True)


class Model:
    """The packed scene: parameters, flags, scales, end conditions and loads, held once.

    Arrays (read by the core, never reallocated, so that the stepper may keep them):
    ``par`` (NPAR,), ``flags`` (NFLAGS,), ``varscale``/``rowscale`` (12,), ``bc_idx``
    (2, 6) the fixed components per end, ``bc_val`` (2, 6) their values at the time of
    the last :meth:`set_end_values`, ``s_mid`` (N,) [m] the cell midpoints.
    """

    def __init__(self, scene: Scene):
        self.scene = scene
        self.par, self.flags = pack_parameters(scene)
        self.varscale, self.rowscale = characteristic_scales(scene)
        self.bc_idx = np.array([END_COMPONENTS[scene.start.kind],
                                END_COMPONENTS[scene.end.kind]], dtype=np.int64)
        self.bc_val = np.zeros((2, NBC))
        self.s_mid = (np.arange(scene.numerics.N) + 0.5) * self.par[lay.P_DS]
        self._kick = (None, None)        # (amplitude, its shape at s_mid): _kick_shape
        self.stiffness = self.par[[lay.P_EI1, lay.P_EI2, lay.P_GJ]].copy()   # EI1, EI2, GJ [N m²]

    @property
    def ds(self) -> float:
        """Cell length [m]."""
        return float(self.par[lay.P_DS])

    def cell_strains(self, y) -> np.ndarray:
        """The cell strains k̃ (N, 3) [1/m] of ``y`` (:func:`cell_strains`)."""
        return cell_strains(self.par, self.flags, y)

    @property
    def ends_do_work(self) -> bool:
        return ends_do_work(self.scene)

    def set_loads(self, F: float = None, P_tip: float = None) -> None:
        """Change F [N/m] and/or P_tip [N] (between steps): the scene is replaced and the
        parameters repacked in place. Checked first; on a ValueError nothing changes."""
        loads = self.scene.loads
        F, P_tip = checked_loads(self.scene, loads.F if F is None else F,
                                 loads.P_tip if P_tip is None else P_tip)
        self.scene = dataclasses.replace(self.scene,
                                         loads=dataclasses.replace(loads, F=F, P_tip=P_tip))
        par, flags = pack_parameters(self.scene)
        self.par[:] = par
        external = self.flags[lay.S_EXTERNAL]        # set per step by the stepper
        self.flags[:] = flags
        self.flags[lay.S_EXTERNAL] = external

    def set_end_values(self, t: float) -> None:
        """Right-hand sides of the end conditions at time ``t`` [s] into ``bc_val``."""
        for e, end in enumerate((self.scene.start, self.scene.end)):
            if end.kind == "driven":
                v, w = end.motion(t)
                self.bc_val[e, :3] = v
                self.bc_val[e, 3:] = w
                continue
            if end.kind == "sliding" and end.motion is not None:
                v, w = end.motion(t)             # across the axis and the turn; v3 is free
                if w[0] != 0.0 or w[1] != 0.0:
                    raise ParameterError(
                        f"{('start', 'end')[e]}.motion", (v, w), "ω = (0, 0, ω3): a sliding "
                        "end turns about its axis only", "rad/s",
                        message=f"a sliding end turns about its axis only: its motion gave "
                                f"ω = {tuple(w)} at t = {t!r} s; use a 'driven' end to turn "
                                "it otherwise")
                self.bc_val[e, :2] = v[:2]
                self.bc_val[e, 3:] = w
            if end.kind == "free":
                self.bc_val[e, :3] = 0.0          # the force rows; the dead end force's image
            if end.kind in TIP_LOADED_ENDS and e == 1:   # is added on top (core/dead_loads.py)
                self.bc_val[e, 2] = -self.scene.loads.P_tip      # f3(L) = −P

    def applied_force(self, t: float, out: np.ndarray) -> bool:
        """The kick's force density [N/m] at time ``t`` [s] into ``out`` (N, 3), body frame;
        False (and zeros) when it is not acting."""
        p = self.scene.perturbation
        out[:] = 0.0
        if p.amplitude == 0.0:
            return False
        active = False
        for k, (weight, start) in enumerate(zip(p.direction, (0.0, p.lag))):   # a1, a2
            if weight != 0.0 and start <= t <= start + p.duration:
                out[:, k] = weight * self._kick_shape(p.amplitude) * \
                    np.sin(np.pi * (t - start) / p.duration) ** 2
                active = True
        return active

    def _kick_shape(self, amplitude: float) -> np.ndarray:
        """amplitude · sin(π s/L) at the cell midpoints [N/m], made once per amplitude (two
        calls a step while a kick acts; s_mid and L are fixed for the model's life)."""
        if self._kick[0] != amplitude:
            self._kick = (amplitude, amplitude * np.sin(np.pi * self.s_mid / self.scene.rod.L))
        return self._kick[1]

    # --- state ---------------------------------------------------------------------------------
    def state(self) -> dict:
        """What evolves: the loads (F [N/m], P_tip [N]); ``par`` is the packed scene they run
        with and ``scene`` the scene's JSON without its loads and t_end (fingerprints: a
        snapshot fits only a model of the same scene)."""
        return {"F": self.scene.loads.F, "P_tip": self.scene.loads.P_tip, "par": self.par.copy(),
                "scene": scene_fingerprint(self.scene)}

    def restore(self, st: dict) -> None:
        self.set_loads(F=st["F"], P_tip=st["P_tip"])
