"""Pre-stressed base states: stable buckled equilibria made by bringing the ends together.

Method, in three stages that each use the time stepper of
:class:`~rodfmu.Simulation`, so the base state is an equilibrium of exactly the
discrete equations the dynamics integrate:

1. **Quasi-static compression**, as in the paper. The rod starts from its first
   Euler mode with a tiny amplitude (planar, in the e1–e3 plane) and the s = 0
   clamp is driven toward s = L along e3 with a smooth velocity profile, under
   heavy linear drag and ρ∞ = 0, until the requested slack is reached. By
   symmetry the state stays exactly planar.
2. **Static polish**: implicit steps of length ≫ the slowest bending period,
   with ρ∞ = 0 (every mode is annihilated) and the far support held at its
   exact nominal pose (``L (1 − slack)`` along e3, frame of the s = 0 clamp;
   core/supports.py), repeated until the static residual — the box rows *and*
   the support's pose — meets ``POLISH_TOL``; v and ω are then set to zero.
3. **Stability and branch switching**: the linearised dynamics
   ``(A + λ B) x = 0`` at the equilibrium (drag off, so the spectrum is that of
   the conservative rod) give the squared frequencies ω² = −λ² of the slowest
   modes, split into planar and out-of-plane families. For clamped–clamped
   rods one out-of-plane mode is neutral (ω² = 0: rotating the shape about e3
   while untwisting each section, docs/supports.md); it is identified by its
   eigenvector and set aside. If an out-of-plane mode is unstable (ω² < 0; FF past
   the secondary bifurcation) the state is pushed along that eigenvector and
   relaxed dynamically to the bent-and-twisted equilibrium, which is polished
   and checked again.

An implicit solver with long steps also converges to *unstable* equilibria,
which is why stage 3 checks stability rather than assuming it.

Base states are cached in HDF5 (one file per parameter set, N included),
written atomically and verified by a checksum when read.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from .core import layout as lay
from .core.banded import band_width
from .core.discretization import KL, KU, assemble
from .core.kinematics import reconstruct
from .core.held import SUPPORT_SLOTS
from .core.cell_law import cell_strain_jacobians
from .core.supports import (SUPPORT_NONE, cell_jacobians, position_rows, support_error,
                            support_rows)
from .io import atomic_h5
from .core.generalized_alpha import MASS_ONLY, STATIC
from .ends import END_COMPONENTS, SUPPORT_CODES
from .errors import ParameterError
from .model import cell_strains, characteristic_scales, pack_parameters
from .notices import announce_compile, notify
from .scene import (END_CODES, End, Fluid, Loads, Numerics, Outputs, Rod, Scene,
                    check_base_state_code, check_slack)
from .simulation import Simulation

METHOD_VERSION = "4"          # bump when the construction changes: old cache entries are ignored
# 4: the mirror image of a state that breaks the plane is chosen by its handedness
SEED_AMPLITUDE = 1e-3         # initial Euler-mode rotation amplitude [rad]
COMPRESSION_PERIODS = 8.0     # compression time in bending time scales √(mL⁴/EI)
RELAX_DRAG = 2.0              # linear drag during construction, times m/T [N s/m²]
NEUTRAL_OMEGA2 = 0.5          # |ω²| T² below this is the neutral rotation mode (see stability)
MAX_BRANCH_SWITCHES = 4       # unstable equilibria left along an unstable mode before giving up
RELAX_KINETIC = 1e-9          # relaxation stops when E_K < this × E_S ...
RELAX_MAX_PERIODS = 3000.0    # ... or after this many bending time scales
POLISH_TOL = 1e-12           # scaled static residual a polished equilibrium must reach
POLISH_MAX_STEPS = 200       # ... within this many long implicit steps
POLISH_STALL = 4             # stop when the residual has not halved over this many steps
DENSE_EIG_MAX_N = 64          # above this N the stability analysis is sparse (shift-invert)
SPARSE_MODES = 60             # ... and finds the eigenvalues λ nearest SPARSE_SHIFT
SPARSE_SHIFT = 0.01           # ... [1/T]: next to the neutral λ = 0, not on it
FAMILIES = ("all", "planar", "out_of_plane")   # of linearized_eigenvalues
PLANAR = np.array([lay.KAP + 1, lay.VEL, lay.VEL + 2, lay.OMG + 1, lay.FRC, lay.FRC + 2])
OUT_OF_PLANE = np.array([lay.KAP, lay.KAP + 2, lay.VEL + 1, lay.OMG, lay.OMG + 2, lay.FRC + 1])
PLANAR_ROWS = np.array([lay.ROW_LM, lay.ROW_LM + 2, lay.ROW_AM + 1, lay.ROW_PC, lay.ROW_PC + 2,
                        lay.ROW_OC + 1])     # the balance-law components in the e1–e3 plane
OUT_OF_PLANE_ROWS = np.array([lay.ROW_LM + 1, lay.ROW_AM, lay.ROW_AM + 2, lay.ROW_PC + 1,
                              lay.ROW_OC, lay.ROW_OC + 2])


@dataclass(frozen=True)
class BaseState:
    """A static equilibrium at rest.

    state: (N+1, 12) nodal (κ, v = 0, ω = 0, f), body frame; centerline (N+1, 3) [m];
    end_loads: F0, M0, FL, ML [N, N m] exerted by the rod on its supports (global);
    branch: 'planar' or 'twisted'; stability: the slowest squared frequencies
    [rad²/s²] (planar, out_of_plane), the count of neutral modes set aside (neutral) and
    whether all others are ≥ 0 (see :func:`stability`);
    residual: largest scaled static residual.
    """
    ends: str
    slack: float
    rod: Rod
    N: int
    state: np.ndarray
    centerline: np.ndarray
    end_loads: dict
    branch: str
    stability: dict
    residual: float
    energies: dict = field(default_factory=dict)
    compatibility: str = "box"      # the rows it is an equilibrium of: 'box' or 'conjugate'

    def scene(self, **kwargs) -> Scene:
        """A :class:`Scene` with this base state's rod, ends and N (other sections from kwargs).
        Its numerics must use the rows the base state is an equilibrium of: the conjugate rows
        for a conjugate base state, other rows otherwise (they share the box rows' statics)."""
        default = Numerics(N=self.N, compatibility="conjugate") \
            if self.compatibility == "conjugate" else Numerics(N=self.N)
        numerics = kwargs.pop("numerics", default)
        if numerics.N != self.N:
            raise ParameterError("numerics.N", numerics.N, f"the base state's N = {self.N}",
                                 "1", low=self.N, high=self.N,
                                 message=f"numerics.N = {numerics.N} differs from the base "
                                         f"state's N = {self.N}")
        if (numerics.compatibility == "conjugate") != (self.compatibility == "conjugate"):
            need = "'conjugate'" if self.compatibility == "conjugate" else "not 'conjugate'"
            raise ParameterError("numerics.compatibility", numerics.compatibility,
                                 f"{need} (the base state's rows)",
                                 message=f"numerics.compatibility = {numerics.compatibility!r} "
                                         f"with a base state of the {self.compatibility} rows: "
                                         "a base state is an equilibrium of the rows it was "
                                         "computed with; compute it with base_state(..., "
                                         f"compatibility={numerics.compatibility!r})")
        return Scene.with_ends(self.ends, rod=self.rod, numerics=numerics, **kwargs)


# --- public entry point ------------------------------------------------------------------------
def base_state(ends: str, slack: float, rod: Rod = Rod(), N: int = 64,
               cache: Optional[os.PathLike] = "default",
               compatibility: str = "box") -> BaseState:
    """Stable buckled equilibrium of an FF or PF rod with ``slack = 1 − L_ee/L``.

    Parameters
    ----------
    ends : 'FF' (clamped–clamped) or 'PF' (clamped at s = 0, pinned at s = L)
    slack : float, 1 − L_ee/L [1], in ``rodfmu.scene.SLACK_RANGE`` (inclusive)
    rod : Rod
    N : cells
    cache : folder for the HDF5 cache, 'default' (``rodfmu.io.cache_root()/base_states``:
        ``$RODFMU_CACHE_DIR``, else XDG or ``~/.cache/rodfmu``), or None for no cache.
    compatibility : the rows it is an equilibrium of, 'box' (also right for the geometric
        rows: at rest they are the box rows) or 'conjugate' (docs/supports.md)
    """
    check_base_state_code(ends)
    slack = check_slack(slack)                      # the one rule (CLI, sweeps, FMU)
    Numerics(N=N)                                   # validates N
    _check_rows(compatibility)
    _check_inextensible(rod)
    _check_dense_budget(N)
    folder = _cache_folder(cache)
    key = _cache_key(ends, slack, rod, N, compatibility)
    if folder is not None:
        hit = _read_cache(folder / f"{key}.h5", key, ends, slack, rod, N, compatibility)
        if hit is not None:
            return hit
    announce_compile()
    notify(f"computing the base state {ends}, slack {slack:g}, A {rod.A:g}, N {N} (not cached "
           f"yet; usually 2-10 s{'' if folder is None else ', then cached in ' + str(folder)})")
    result = _construct(ends, slack, rod, N, compatibility)
    if folder is not None:
        try:
            _write_cache(folder / f"{key}.h5", key, result)
        except OSError as err:      # a read-only or full cache must not cost the result
            warnings.warn(f"base state not cached in {folder}: {err}", RuntimeWarning)
    return result


MAX_DENSE_BYTES = 2 ** 31      # memory budget of the dense stability analysis
ROWS = ("box", "conjugate")     # the rows a base state can be an equilibrium of


def _check_rows(compatibility: str) -> None:
    if compatibility not in ROWS:
        raise ParameterError("compatibility", compatibility, "one of 'box', 'conjugate'",
                             choices=ROWS)


def _check_inextensible(rod: Rod) -> None:
    """Base states are the Kirchhoff rod's (docs/stretch.md): a rod that stretches is refused."""
    if rod.stretches:
        name = "rod.EA" if math.isfinite(rod.EA) else "rod.GA"
        raise ParameterError(name, getattr(rod, name[4:]), "inf for a base state", "N",
                             message=f"{name} = {getattr(rod, name[4:]):g}: base states are "
                                     "those of the inextensible, unshearable rod; give the "
                                     "stretched rod a base state's state as its start instead")


def _check_dense_budget(N: int) -> None:
    """Refuse up front an N whose dense eigenproblem (12(N+1))² would not fit the budget.
    (Above DENSE_EIG_MAX_N the analysis is sparse and needs far less; the budget is kept as
    the FMU and the CLI state it, docs/reliability.md.)"""
    rows = lay.NVAR * (N + 1)
    need = 4 * 8 * rows ** 2        # A, B, ggev's copies and eigenvectors, 8 bytes each
    if need > MAX_DENSE_BYTES:
        n_max = int(math.sqrt(MAX_DENSE_BYTES / 32)) // lay.NVAR - 1
        raise ParameterError(
            "N", N, f"<= {n_max}", "1", high=n_max,
            message=f"N = {N}: the stability analysis of a base state uses dense "
                    f"matrices of 12(N+1) = {rows} rows, about {need / 2 ** 30:.3g} GiB, "
                    f"more than the budget of {MAX_DENSE_BYTES / 2 ** 30:.3g} GiB "
                    f"(rodfmu.base_state.MAX_DENSE_BYTES): use N <= {n_max}")


def planar_equilibrium(ends: str, slack: float, rod: Rod = Rod(), N: int = 64,
                       compatibility: str = "box"):
    """The planar buckled equilibrium (stable or not) and its static residual: stages 1–2
    (the compression with the box rows, the polish with ``compatibility``'s)."""
    return polish(ends, rod, N, _compress(ends, slack, rod, N), slack=slack,
                  compatibility=compatibility)


def secondary_bifurcation_slack(rod: Rod = Rod(), N: int = 32,
                                bracket: tuple[float, float] = (0.3, 0.7),
                                xtol: float = 1e-3) -> float:
    """Slack at which the planar FF equilibrium loses out-of-plane stability (paper Fig. 2).

    The root in slack of the slowest non-neutral out-of-plane ω² of the planar
    branch (scipy's brentq); raises ValueError if the bracket holds no sign change.
    """
    from scipy.optimize import brentq

    def omega2(slack):
        y, _ = planar_equilibrium("FF", slack, rod, N)
        return stability("FF", rod, y)["out_of_plane"][0]

    lo, hi = bracket
    f_lo, f_hi = omega2(lo), omega2(hi)
    if f_lo * f_hi > 0:
        raise ParameterError("bracket", bracket, "slacks on both sides of the bifurcation", "1",
                             message=f"no secondary bifurcation of the FF planar branch for "
                                     f"slack in [{lo}, {hi}] at A = {rod.A}: out-of-plane "
                                     f"ω² = {f_lo:.3g}, {f_hi:.3g}")
    return float(brentq(omega2, lo, hi, xtol=xtol))


def _construct(ends, slack, rod, N, compatibility="box"):
    state, residual = planar_equilibrium(ends, slack, rod, N, compatibility)
    for _ in range(MAX_BRANCH_SWITCHES):
        stab = stability(ends, rod, state, compatibility=compatibility)
        if stab["stable"]:
            break
        state = _relax(ends, rod, N, state, stab["unstable_mode"], compatibility)
        state, residual = polish(ends, rod, N, state, slack=slack, compatibility=compatibility)
    else:
        raise RuntimeError(f"no stable {ends} base state found at slack {slack} after "
                           f"{MAX_BRANCH_SWITCHES} branch switches; try a larger N")
    twisted = abs(state[:, lay.KAP + 2]).max() * rod.L > 1e-6
    return _finish(ends, slack, rod, N, state, "twisted" if twisted else "planar", stab, residual,
                   compatibility)


# --- stage 1: compression -----------------------------------------------------------------------
def _seed_state(ends, rod, N):
    """First Euler mode, tiny amplitude, in the e1–e3 plane, f = 0 (consistent with the ends)."""
    s = np.linspace(0.0, rod.L, N + 1)
    y = np.zeros((N + 1, lay.NVAR))
    k = 2.0 * math.pi / rod.L
    if ends == "FF":     # θ = a sin(2πs/L): end frames and axis unchanged
        y[:, lay.KAP + 1] = SEED_AMPLITUDE * k * np.cos(k * s)
    else:                # θ = a [sin(3qs) − sin(qs)/3], q = π/2L: θ(0) = 0, κ(L) = θ'(L) = 0, ∫θ = 0
        q = math.pi / (2.0 * rod.L)
        y[:, lay.KAP + 1] = SEED_AMPLITUDE * q * (3.0 * np.cos(3.0 * q * s) - np.cos(q * s) / 3.0)
    return y


def _construction_scene(ends, rod, N, start, dt, rho_inf=0.0, t_end=0.0, F=0.0,
                        compatibility="auto"):
    T = rod.time_scale
    return Scene(rod=rod, start=start, end=End(END_CODES[ends][1]), loads=Loads(F=F),
                 fluid=Fluid(drag="linear", c_n=RELAX_DRAG * rod.m / T, c_t=RELAX_DRAG * rod.m / T),
                 numerics=Numerics(N=N, dt=dt, rho_inf=rho_inf, newton_tol=1e-11,
                                   compatibility=_scene_rows(compatibility)),
                 outputs=Outputs(energies=False, end_loads=False, omega3_mid=False),
                 t_end=t_end)


def _compress(ends, slack, rod, N):
    """Drive the s = 0 clamp along +e3 until the ends are ``slack · L`` closer than in the seed."""
    T = rod.time_scale
    duration = COMPRESSION_PERIODS * T
    seed = _seed_state(ends, rod, N)
    sim0 = Simulation(_construction_scene(ends, rod, N, End("clamped"), dt=T), state=seed)
    chord = sim0.centerline()
    seed_slack = 1.0 - np.linalg.norm(chord[-1] - chord[0]) / rod.L
    travel = (slack - seed_slack) * rod.L
    peak = 2.0 * travel / duration              # ∫ peak sin²(πt/τ) dt = peak τ / 2

    def motion(t):
        v = peak * math.sin(math.pi * min(t, duration) / duration) ** 2
        return (0.0, 0.0, v), (0.0, 0.0, 0.0)

    scene = _construction_scene(ends, rod, N, End("driven", motion=motion), dt=T / 200.0,
                                t_end=duration)
    sim = Simulation(scene, state=seed)
    sim.run()
    return sim.y


# --- stage 2: static polish ---------------------------------------------------------------------
def far_support(rod: Rod, slack: float):
    """Nominal pose of the s = L support of a base state, relative to the s = 0 clamp:
    ``L (1 − slack)`` along e3, the clamp's own orientation."""
    return np.array([0.0, 0.0, rod.L * (1.0 - slack)]), np.array([1.0, 0.0, 0.0, 0.0])


def _scene_rows(compatibility):
    """The scene's numerics.compatibility for a base state's rows ('box' is the scenes' 'auto')."""
    return "conjugate" if compatibility == "conjugate" else "auto"


def polish(ends, rod, N, state, steps=6, F=0.0, slack=None, support=None, tol=POLISH_TOL,
           compatibility="box"):
    """The static equilibrium near ``state`` by long implicit ρ∞ = 0 steps (20 bending time
    scales each), then v = ω = 0.

    Parameters
    ----------
    ends : an end code of ``rodfmu.scene.END_CODES`` ('FF', 'PF'; 'CF' for continuation)
    rod : Rod;  N : cells;  state : (N+1, 12) nodal (κ, v, ω, f), body frame, SI units
    steps : at least this many steps
    F : follower force density [N/m] of the equilibrium
    slack : 1 − L_ee/L [1]: hold the far support at its nominal pose for it (:func:`far_support`);
        None with ``support`` None: where ``state`` puts it
    support : (position [m] (3,), unit quaternion (4,)) of the far support relative to the
        s = 0 clamp, instead of ``slack``
    tol : stop once the scaled static residual [1] is below it (at most POLISH_MAX_STEPS
        steps, fewer if it stalls: no equilibrium nearby, e.g. past a fold)
    compatibility : the rows, 'box' or 'conjugate' (:func:`base_state`)

    Returns (state (N+1, 12), scaled static residual [1]).
    """
    T = rod.time_scale
    if support is None and slack is not None:
        support = far_support(rod, slack)
    sim = Simulation(_construction_scene(ends, rod, N, End("clamped"), dt=20.0 * T, F=F,
                                         compatibility=compatibility),
                     state=state, far_support=support)
    if support is None:
        support = (sim.centerline()[-1] - sim.centerline()[0], sim.frames()[-1])
    residual = np.inf
    history = []
    for k in range(POLISH_MAX_STEPS):
        sim.step()
        if k + 1 >= steps:
            y = sim.y.copy()
            y[:, lay.VEL:lay.OMG + 3] = 0.0
            residual = static_residual(ends, rod, y, F, support=support,
                                       compatibility=compatibility)
            history.append(residual)
            # done, or no longer converging (no equilibrium nearby, e.g. past a fold)
            if residual <= tol or (len(history) > POLISH_STALL
                                   and residual > 0.5 * history[-1 - POLISH_STALL]):
                break
    return y, residual


# Which end-condition slot at s = L each position-level support row takes over in the static
# problem (core.held.SUPPORT_SLOTS, the same slots as in every step): at rest the far velocity
# rows are implied by the others (the compatibility rows carry v = ω = 0 from s = 0 to s = L),
# so the support's pose rows replace them and the static system stays square, with only the
# physical null space left.


def _support_rows(ends, rod, y, support, want_jacobian, compatibility="box"):
    """(kind, slots, g scaled (m,), J scaled (m, 12(N+1)) or None) of the far support of ``ends``.

    ``support``: (position, quaternion) of the far support relative to the s = 0 clamp, or
    None (then g = 0: only the Jacobian is wanted). The pose is rebuilt from the cell strains
    of ``compatibility``'s rows (κ̄, or the conjugate rows' k̃: then J has f columns too)."""
    N = y.shape[0] - 1
    scene = Scene.with_ends(ends, rod=rod, numerics=Numerics(
        N=N, compatibility=_scene_rows(compatibility)))
    kind = SUPPORT_CODES.get(scene.end.kind, SUPPORT_NONE)
    m = support_rows(kind)
    if m == 0:
        return kind, (), np.zeros(0), None
    ds = rod.L / N
    q0, r0 = np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3)
    quats, cl = np.empty((N + 1, 4)), np.empty((N + 1, 3))
    g = np.zeros(6)
    par, flags = pack_parameters(scene)
    kc = cell_strains(par, flags, y)
    if support is None:
        reconstruct(kc, ds, q0, r0, quats, cl)
        r_s, q_s = cl[-1].copy(), quats[-1].copy()
    else:
        r_s, q_s = np.asarray(support[0], float), np.asarray(support[1], float)
    support_error(kc, ds, q0, r0, q_s, r_s, kind, quats, cl, g)
    scale = np.ones(m)
    scale[:position_rows(kind)] = 1.0 / rod.L
    J = None
    if want_jacobian:
        D = np.zeros((N, 6, 3))                      # ∂g/∂k̃_j
        cell_jacobians(kc, ds, q_s, kind, quats, cl, D)
        Kk, Kf = np.empty((N, 3, 3)), np.empty((N, 3, 3))
        cell_strain_jacobians(y, par, flags, Kk, Kf)
        J = np.zeros((m, N + 1, lay.NVAR))           # half of each cell to each of its nodes
        for part, K in ((slice(lay.KAP, lay.KAP + 3), Kk), (slice(lay.FRC, lay.FRC + 3), Kf)):
            cell = 0.5 * np.einsum("jab,jbi->aji", D[:, :m], K)
            J[:, :-1, part] += cell
            J[:, 1:, part] += cell
        J = J.reshape(m, -1) * scale[:, None]
    return kind, SUPPORT_SLOTS[kind], g[:m] * scale, J


def _band_matrix(ab, n, sparse=False):
    """The n × n matrix of the band storage ``ab`` (banded.py): dense, or scipy LIL (rows
    to be replaced next) when ``sparse``."""
    cols = np.repeat(np.arange(n), KL + KU + 1)
    rows = cols + np.tile(np.arange(-KU, KL + 1), n)
    keep = (rows >= 0) & (rows < n)
    rows, cols = rows[keep], cols[keep]
    vals = ab[cols, KL + KU + rows - cols]
    if sparse:
        from scipy.sparse import coo_matrix
        nz = vals != 0.0
        return coo_matrix((vals[nz], (rows[nz], cols[nz])), shape=(n, n)).tolil()
    J = np.zeros((n, n))
    J[rows, cols] = vals
    return J


def _jacobian_parts(ends, rod, y, want_mass, F=0.0, fluid=Fluid(drag="none"), support=None,
                    want_jacobian=True, sparse=False, compatibility="box"):
    """Static residual r, dense static Jacobian A and mass part B (end rows zero) at state y,
    under follower force F [N/m] and drag ``fluid``. The far support's position-level rows
    (against ``support``, see :func:`_support_rows`) take the place of its velocity rows.
    Returns (A or None, max |r|, B or None), dense arrays, or scipy CSC matrices if ``sparse``.

    With ``want_mass`` (the linearised dynamics) the compatibility rows are the geometric ones
    (core/compatibility.py): only with them are the pose rows exactly equivalent to the far
    velocity rows for every mode with λ ≠ 0, so that dropping the velocity rows removes the
    spurious pose modes and nothing else. (At rest both kinds of rows agree; their
    linearisations differ at O(ds²) for twisted states.) With ``compatibility`` 'conjugate'
    both are the conjugate rows, whose far pose is an exact invariant too."""
    N = y.shape[0] - 1
    rows = "conjugate" if compatibility == "conjugate" else "geometric" if want_mass else "box"
    scene = Scene.with_ends(ends, rod=rod, fluid=fluid, loads=Loads(F=F),
                            numerics=Numerics(N=N, compatibility=rows))
    par, flags = pack_parameters(scene)
    var, row = characteristic_scales(scene)
    bc_idx = np.array([END_COMPONENTS[scene.start.kind], END_COMPONENTS[scene.end.kind]])
    n = lay.NVAR * (N + 1)
    res = np.empty(n)
    ab = np.empty((n, band_width(KL, KU)))
    zero_hist = np.zeros((N, lay.NVAR))
    fext = np.zeros((N, 3))
    zeros = np.zeros_like(y)
    kind, slots, g, G = _support_rows(ends, rod, y, support, want_jacobian, compatibility)
    far_rows = [n - 6 + k for k in slots]

    def system(coef, jac):
        assemble(y, y, zeros, zero_hist, par, flags, fext, coef, bc_idx, np.zeros((2, 6)),
                 row, var, res, ab, jac)
        r = res.copy()
        r[far_rows] = g
        if not jac:
            return None, r
        return _band_matrix(ab, n, sparse), r

    # y_n = y and zero history: the residual is the static one and A its Jacobian
    A, r = system(STATIC.newton_coefficients(1.0), want_jacobian)
    rmax = float(np.abs(r).max())
    if A is not None and far_rows:
        A[far_rows] = G
    if not want_mass:
        return A, rmax, None
    B, _ = system(MASS_ONLY.newton_coefficients(1.0), True)      # ∂(M ẏ̄)/∂y, ∂ẏ/∂y = 1
    B[:6] = 0.0
    B[-6:] = 0.0
    if sparse:
        return A.tocsc(), rmax, B.tocsc()
    return A, rmax, B


def static_jacobian(ends: str, rod: Rod, y: np.ndarray, F: float = 0.0,
                    compatibility: str = "box") -> np.ndarray:
    """Dense Jacobian (12(N+1) square) of the static problem at ``y``: the box rows (or the
    conjugate rows), the s = 0 end rows and the far support's position-level rows. Its null
    space is the equilibrium's physical neutral directions (FF: one, the rotation about e3;
    see docs/supports.md)."""
    return _jacobian_parts(ends, rod, y, want_mass=False, F=F, compatibility=compatibility)[0]


def static_residual(ends: str, rod: Rod, y: np.ndarray, F: float = 0.0, slack=None,
                    support=None, compatibility: str = "box") -> float:
    """Largest scaled residual of the static equations at ``y`` under a follower force density
    F [N/m]: the box rows K y' + G(y) = 0 (or the conjugate rows), the end rows, and — given
    ``slack`` (or an explicit far ``support`` pose) — the far support's pose error
    (position/L, angle [rad])."""
    if support is None and slack is not None:
        support = far_support(rod, slack)
    return _jacobian_parts(ends, rod, y, want_mass=False, F=F, support=support,
                           want_jacobian=False, compatibility=compatibility)[1]


def linearized_eigenvalues(ends: str, rod: Rod, y: np.ndarray, F: float = 0.0,
                           fluid: Fluid = Fluid(drag="none"), family: str = "all",
                           modes: Optional[int] = None, compatibility: str = "box"):
    """Finite eigenvalues λ [1/s] and eigenvectors (N+1, 12, k) of the dynamics linearised at
    the static state ``y``: ``(A + λ B) x = 0``. Growth where Re λ > 0. Morison drag has a zero
    Jacobian at rest, so it does not damp the linearisation; linear drag does.

    family: 'all', or for a planar state (in the e1–e3 plane) 'planar' / 'out_of_plane', the
    two exactly decoupled halves of the problem (the neutral rotation mode is out of plane).
    modes: None for all of them (dense QZ) up to N = DENSE_EIG_MAX_N and the SPARSE_MODES
    nearest λ = SPARSE_SHIFT/T above; a number for that many nearest it (sparse shift-invert
    Arnoldi: O(N) per iteration where QZ costs O(N³)).
    """
    import scipy.linalg

    N = y.shape[0] - 1
    if modes is None and N > DENSE_EIG_MAX_N:
        modes = SPARSE_MODES
    A, _, B = _jacobian_parts(ends, rod, y, want_mass=True, F=F, fluid=fluid,
                              sparse=modes is not None, compatibility=compatibility)
    if family != "all":
        if family not in FAMILIES:
            raise ParameterError("family", family, "one of " + ", ".join(map(repr, FAMILIES)),
                                 choices=FAMILIES)
        cols_c = PLANAR if family == "planar" else OUT_OF_PLANE
        rows_c = PLANAR_ROWS if family == "planar" else OUT_OF_PLANE_ROWS
        scene = Scene.with_ends(ends, rod=rod, numerics=Numerics(N=N))
        bc = [END_COMPONENTS[scene.start.kind], END_COMPONENTS[scene.end.kind]]
        rows = [k for k in range(6) if bc[0][k] in cols_c]
        rows += [6 + lay.NVAR * j + r for j in range(N) for r in rows_c]
        rows += [6 + lay.NVAR * N + k for k in range(6) if bc[1][k] in cols_c]
        cols = [lay.NVAR * k + c for k in range(N + 1) for c in cols_c]
        A, B = (A[rows][:, cols], B[rows][:, cols]) if modes else (A[np.ix_(rows, cols)],
                                                                  B[np.ix_(rows, cols)])
    if modes:
        lam, vec = _nearest_eigenvalues(A, B, modes, SPARSE_SHIFT / rod.time_scale)
    else:
        lam, vec = scipy.linalg.eig(A, -B)
    finite = np.isfinite(lam) & (np.abs(lam) < 1e6 / rod.time_scale)
    lam, vec = lam[finite], vec[:, finite]
    if family != "all":
        full = np.zeros((N + 1, lay.NVAR, vec.shape[1]), dtype=vec.dtype)
        full[:, cols_c, :] = vec.reshape(N + 1, len(cols_c), -1)
        return lam, full
    return lam, vec.reshape(N + 1, lay.NVAR, -1)


def _nearest_eigenvalues(A, B, k, sigma):
    """The k eigenvalues λ of (A + λ B) x = 0 nearest ``sigma`` [1/s] and their eigenvectors,
    by Arnoldi on (A + σ B)⁻¹ B, whose eigenvalues are −1/(λ − σ): B is singular (the
    algebraic unknowns have no mass), and its null space goes to the eigenvalue 0 of the
    operator, far from the ones wanted. One sparse LU of A + σ B."""
    from scipy.sparse.linalg import LinearOperator, eigs, splu
    lu = splu((A + sigma * B).tocsc())
    n = A.shape[0]
    op = LinearOperator((n, n), matvec=lambda v: lu.solve(B @ v), dtype=float)
    nu, vec = eigs(op, k=min(k, n - 2), which="LM", v0=np.ones(n) / np.sqrt(n), tol=1e-12)
    return sigma - 1.0 / nu, vec


# --- stage 3: stability ---------------------------------------------------------------------------
def stability(ends: str, rod: Rod, y: np.ndarray, count: int = 6,
              modes: Optional[int] = None, compatibility: str = "box") -> dict:
    """Slowest squared frequencies ω² [rad²/s²] of the linearised, undamped dynamics at ``y``.

    Returns a dict: ``planar`` and ``out_of_plane`` (sorted lists of ω², each
    mode assigned to the family holding most of its eigenvector), ``neutral``
    (how many computed eigenvalues were set aside as the neutral rotation: a count, 0 when
    there is none), ``stable`` (all non-neutral ω² ≥ −tol)
    and ``unstable_mode`` (the eigenvector (N+1, 12) of the most unstable mode, or None).
    The neutral rotation about e3 (FF; also PF, whose pin is a ball joint) is a
    defective double λ = 0, which eig resolves only to |ω²| T² ~ 0.1 (measured up
    to 0.13), and its computed eigenvectors need not look like the mode; so every
    |ω²| T² < NEUTRAL_OMEGA2 is counted as neutral. A physical mode that soft
    (growth rate < 0.13/s at Table 1 values) is missed: this only happens within
    ~1e-4 in slack of a bifurcation. ``modes``: as :func:`linearized_eigenvalues` (above
    N = DENSE_EIG_MAX_N only the slowest SPARSE_MODES eigenvalues are computed).
    """
    lam, vec = linearized_eigenvalues(ends, rod, y, modes=modes, compatibility=compatibility)
    omega2 = -(lam ** 2).real
    var = characteristic_scales(Scene(rod=rod, numerics=Numerics(N=y.shape[0] - 1)))[0]
    modes = vec / var[None, :, None]
    weight_out = np.sum(np.abs(modes[:, OUT_OF_PLANE]) ** 2, axis=(0, 1))
    weight_in = np.sum(np.abs(modes[:, PLANAR]) ** 2, axis=(0, 1))
    T2 = rod.time_scale ** 2
    neutral = np.abs(omega2) * T2 < NEUTRAL_OMEGA2
    tol = 1e-7 / T2
    planar, out, unstable = [], [], None
    order = np.argsort(omega2)
    seen = set()
    for i in order:
        key = round(omega2[i] * rod.time_scale ** 2, 6)   # ±λ pairs give the same ω²
        if key in seen or neutral[i]:
            continue
        seen.add(key)
        if omega2[i] < -tol and unstable is None:
            unstable = np.real(modes[:, :, i] * var[None, :])
        (out if weight_out[i] > weight_in[i] else planar).append(float(omega2[i]))
    nonneutral = planar + out
    return {"planar": planar[:count], "out_of_plane": out[:count],
            "neutral": int(neutral.sum()),
            "stable": bool(min(nonneutral) >= -tol), "unstable_mode": unstable}


def _relax(ends, rod, N, y, mode, compatibility="box"):
    """Push an equilibrium along an unstable mode and follow the damped dynamics until it
    settles. The mode's sign is an eigensolver's arbitrary choice (it differs between machines
    with their round-off), and the two signs settle into mirror images (y → −y) when the mode
    breaks the plane: of those, the state is the one whose total twist is ≥ 0
    (:func:`_handedness`), so that a base state is the same on every machine."""
    settled = _settle(ends, rod, N, y, mode, compatibility)
    if _handedness(settled, rod) < 0.0:
        mirror = _settle(ends, rod, N, y, -mode, compatibility)
        if _handedness(mirror, rod) > 0.0:
            settled = mirror
    return settled.y


def _handedness(sim, rod) -> float:
    """The rod's total twist ∫κ3 ds [rad] (the nodes' trapezoidal rule): its sign flips with the
    mirror image, and a swirl's Ω has that sign; 0 within round-off (1e-9 rad) for a planar
    state."""
    k3 = sim.y[:, lay.KAP + 2]
    total = float(np.sum(k3) - 0.5 * (k3[0] + k3[-1])) * rod.L / (k3.shape[0] - 1)
    return 0.0 if abs(total) <= 1e-9 else total


def _settle(ends, rod, N, y, mode, compatibility):
    """The Simulation of ``y`` pushed along ``mode`` once its damped dynamics have settled."""
    kick = mode / np.abs(mode[:, lay.KAP:lay.KAP + 3]).max()
    y = y + 0.05 / rod.L * kick
    y[:, lay.VEL:lay.OMG + 3] = 0.0
    T = rod.time_scale
    scene = _construction_scene(ends, rod, N, End("clamped"), dt=T / 10.0,
                                compatibility=compatibility).replace(
        outputs=Outputs(energies=True, end_loads=False, omega3_mid=False))
    sim = Simulation(scene, state=y)
    while sim.t < RELAX_MAX_PERIODS * T:
        sim.advance_to(sim.t + 5.0 * T)
        out = sim.outputs()
        if out["E_kin"] < RELAX_KINETIC * out["E_strain"]:
            break
    return sim


def _finish(ends, slack, rod, N, y, branch, stab, residual, compatibility="box"):
    scene = Scene.with_ends(ends, rod=rod, fluid=Fluid(drag="none"),
                            numerics=Numerics(N=N, compatibility=_scene_rows(compatibility)),
                            outputs=Outputs(shape=True))
    sim = Simulation(scene, state=y, rates=np.zeros_like(y))
    out = sim.outputs()
    loads = {k: np.asarray(out[k]) for k in ("F0", "M0", "FL", "ML")}
    stab = {k: v for k, v in stab.items() if k != "unstable_mode"}
    energies = {"E_bend": out["E_bend"], "E_twist": out["E_twist"]}
    return BaseState(ends=ends, slack=slack, rod=rod, N=N, state=y, centerline=out["centerline"],
                     end_loads=loads, branch=branch, stability=stab, residual=residual,
                     energies=energies, compatibility=compatibility)


# --- cache -------------------------------------------------------------------------------------
CACHE_FORMAT = "rodfmu-base-state/2"   # the checksum covers every dataset and the metadata


def _cache_folder(cache):
    if cache is None:
        return None
    if cache == "default":
        from .io import cache_root     # the one cache folder of the API, the CLI and the FMU
        cache = cache_root()
    return Path(cache) / "base_states"


def cache_key(ends: str, slack: float, rod: Rod, N: int, compatibility: str = "box") -> str:
    """The name a base state of these parameters is stored under (32 hex digits): the cache
    here, and the base states the FMU ships (rodfmu.fmu)."""
    return _cache_key(ends, slack, rod, N, compatibility)


def _cache_key(ends, slack, rod, N, compatibility="box"):
    ident = {"ends": ends, "slack": slack, "rod": asdict(rod), "N": N, "method": METHOD_VERSION}
    if compatibility != "box":          # the box rows' keys stay those of before
        ident["compatibility"] = compatibility
    ident = json.dumps(ident, sort_keys=True)
    return hashlib.sha256(ident.encode()).hexdigest()[:32]


def _checksum(key: str, meta: str, arrays: dict) -> str:
    """SHA-256 over the key, the metadata JSON and every array served (name, shape, bytes)."""
    digest = hashlib.sha256(f"{CACHE_FORMAT}\0{key}\0{meta}\0".encode())
    for name in sorted(arrays):
        arr = np.ascontiguousarray(arrays[name], dtype="<f8")
        digest.update(f"{name}\0{arr.shape}\0".encode() + arr.tobytes())
    return digest.hexdigest()


def _served_arrays(bs: BaseState) -> dict:
    return {"state": bs.state, "centerline": bs.centerline,
            **{f"end_loads/{k}": v for k, v in bs.end_loads.items()}}


def _write_cache(path, key, bs: BaseState):
    meta = {"ends": bs.ends, "slack": bs.slack, "rod": asdict(bs.rod), "N": bs.N,
            "branch": bs.branch, "stability": bs.stability, "residual": bs.residual,
            "energies": bs.energies}
    if bs.compatibility != "box":
        meta["compatibility"] = bs.compatibility
    meta = json.dumps(meta)
    arrays = _served_arrays(bs)
    if os.path.lexists(path) and not os.path.isfile(path) or os.path.islink(path):
        os.remove(path)          # our own name in our folder: a FIFO or link there is replaced
    with atomic_h5(path) as fh:
        for name, value in arrays.items():
            fh.create_dataset(name, data=np.asarray(value, dtype="<f8"))
        fh.attrs["format"] = CACHE_FORMAT
        fh.attrs["key"] = key
        fh.attrs["meta"] = meta
        fh.attrs["checksum"] = _checksum(key, meta, arrays)


_LOAD_NAMES = ("F0", "M0", "FL", "ML")


def _read_cache(path, key, ends, slack, rod, N, compatibility="box"):
    """The cached base state, or None if absent, damaged, of another structure or not for
    these parameters (then it is built again and the file replaced). Everything served is
    covered by the checksum."""
    if not path.exists():
        return None
    import h5py

    from .io import check_h5_structure, check_regular_input
    try:
        with h5py.File(check_regular_input(path, "base-state cache file"), "r") as fh:
            check_h5_structure(fh, path)        # no links, external or virtual data
            if fh.attrs.get("format") != CACHE_FORMAT or fh.attrs.get("key") != key:
                raise ValueError("another format or key")
            meta_text = fh.attrs["meta"]
            meta_text = meta_text.decode() if isinstance(meta_text, bytes) else str(meta_text)
            arrays = {"state": fh["state"][()], "centerline": fh["centerline"][()],
                      **{f"end_loads/{k}": fh[f"end_loads/{k}"][()] for k in _LOAD_NAMES}}
            if set(fh.keys()) != {"state", "centerline", "end_loads"} \
                    or set(fh["end_loads"].keys()) != set(_LOAD_NAMES):
                raise ValueError("unexpected datasets")
            checksum = fh.attrs["checksum"]
        shapes = {"state": (N + 1, lay.NVAR), "centerline": (N + 1, 3),
                  **{f"end_loads/{k}": (3,) for k in _LOAD_NAMES}}
        for name, shape in shapes.items():
            arr = arrays[name]
            if arr.shape != shape or arr.dtype != np.float64 or not np.all(np.isfinite(arr)):
                raise ValueError(f"{name}: shape {arr.shape}, dtype {arr.dtype}")
        if _checksum(key, meta_text, arrays) != checksum:
            raise ValueError("checksum mismatch")
        meta = json.loads(meta_text)
        if meta["ends"] != ends or meta["slack"] != slack or meta["N"] != N \
                or meta["rod"] != asdict(rod) or meta.get("compatibility", "box") != compatibility:
            return None
        result = BaseState(ends=ends, slack=slack, rod=rod, N=N, state=arrays["state"],
                           centerline=arrays["centerline"],
                           end_loads={k: arrays[f"end_loads/{k}"] for k in _LOAD_NAMES},
                           branch=str(meta["branch"]), stability=dict(meta["stability"]),
                           residual=float(meta["residual"]), energies=dict(meta["energies"]),
                           compatibility=compatibility)
    except Exception as err:            # any damage or structure: rebuild, say so once
        warnings.warn(f"base-state cache file {path} is not usable ({type(err).__name__}: "
                      f"{err}); building the base state again", RuntimeWarning)
        return None
    return result
