"""Static branches under follower forces, their folds and Hopf points (paper Fig. 3a).

The planar static state of an FF, PF or CF rod is followed in the load — the follower force
density F [N/m], or the tip follower force P_tip [N] of a cantilever — by pseudo-arclength
continuation (:func:`rodfmu.continuation.continue_branch`), through its folds. The unknowns
are the in-plane half of the nodal (κ, v, ω, f) (in- and out-of-plane decouple exactly at a
planar state); the equations are the box rows, the s = 0 end rows and, for a held far end,
its position-level pose rows (docs/supports.md), the same static problem as the base states'.
With ``compatibility="conjugate"`` (every public function here takes it) they are the
conjugate rows instead (docs/supports.md, "Conjugate rows"): the static rows in the cell
strains k̃ of the cell law, the far pose rebuilt from k̃ (so its rows' Jacobian has f columns,
through K_f), the pencil the conjugate rows' linearised dynamics and the start a conjugate
base state; the box rows' results are unchanged.

At every point the dynamics linearised there, ``(A + λ B) x = 0`` (B singular: f and the
end rows are algebraic), give the eigenvalues λ near the imaginary axis, in-plane and
out-of-plane separately, by shift-invert Arnoldi (:func:`eigenvalues_near_axis`): shifts
σ = iω along the axis up to a physical frequency cap, a few times the highest bending
frequency the grid resolves, far below the grid scale, where the box scheme's eigenvalues
mean nothing physical (a dense QZ of the whole pencil reports grid-scale eigenvalues with
tiny positive real parts there). The follower force is not conservative, so λ is complex in
general, but without damping the spectrum is symmetric about both axes: a static state is
lost at a **Hopf** point (two imaginary pairs collide and leave the axis: flutter, at the
frequency Im λ), at a **fold** of the branch (a real pair through 0) or at a branch point
(divergence: a real crossing without a fold).

Morison drag has a zero Jacobian at rest, so it does not damp the linearisation: the onset
computed here is that of the undamped rod, as it must be for quadratic drag (an
infinitesimal oscillation feels no drag). The time-stepper method, bisection on whether a
kick grows, is :func:`rodfmu.analysis.bisect_onset`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np
import scipy.sparse
import scipy.sparse.linalg

from .base_state import (OUT_OF_PLANE, OUT_OF_PLANE_ROWS, PLANAR, PLANAR_ROWS, SUPPORT_SLOTS,
                         _check_rows, _support_rows, far_support, planar_equilibrium, polish)
from .continuation import Branch, ContinuationPoint, continue_branch
from .core import layout as lay
from .core.banded import band_width
from .core.discretization import KL, KU, assemble
from .core.kinematics import reconstruct
from .ends import END_COMPONENTS, SUPPORT_CODES
from .scene import Fluid, Numerics, Rod, Scene
from .model import cell_strains as _model_cell_strains, characteristic_scales, pack_parameters

NEUTRAL_LAMBDA = 0.7      # Im λ T above this: an oscillatory eigenvalue
NEUTRAL_BAND = 1e-3       # |λ| T below this: the neutral rotation about e3, a defective double
                          # λ = 0 that shift-invert resolves to |λ| T ≲ 2e-5 (dense QZ: ~0.3)
GROWTH_TOL = 1e-6         # Re λ T above this counts as growth
TRACK_TOL = 1e-10         # scaled static residual of each continuation point (base states: 1e-12)
FREQUENCY_CAP = 3.0       # eigenvalues up to this × the bending frequency of mode N/4
ARNOLDI_K = 12            # eigenvalues per shift
COVER = 0.9               # a shift's disc counts as covering the axis to this fraction of its radius
MAX_SHIFTS = 200
BACKWARD_TOL = 1e-12      # largest backward error of an eigenpair kept
# the far rows each held end's pose rows replace (the velocity rows, implied at rest by the
# compatibility rows: docs/supports.md), for the end kinds of FF and PF
_FAMILIES = {"planar": (PLANAR, PLANAR_ROWS), "out_of_plane": (OUT_OF_PLANE, OUT_OF_PLANE_ROWS)}


# --- the static problem and its linearisation ------------------------------------------------
class StaticProblem:
    """The planar static equations of ``ends`` ('FF', 'PF', 'CF') at N cells, as a function
    of the in-plane unknowns z (6(N+1),: the PLANAR columns of the nodal state, v = ω = 0 at
    a solution) and one load parameter p: ``load`` = 'F' (follower force density [N/m]) or
    'P_tip' (tip follower force [N], CF). The other load is fixed (``F``, ``P_tip``).
    ``support``: the far support's pose (position [m], quaternion), for FF and PF.

    ``compatibility``: the rows, 'box' (default) or 'conjugate' (docs/supports.md): with
    'conjugate' the static rows, the far pose rows (rebuilt from the cell strains k̃, their
    Jacobian with κ columns through K_κ and f columns through K_f) and the pencil are the
    conjugate rows'.

    residual(z, p): scaled residual (6(N+1),), rows as in base_state.static_residual (the far
    velocity rows replaced by the pose rows); jacobian(z, p): dense (n, n + 1) [∂G/∂z | ∂G/∂p].
    """

    def __init__(self, ends: str, rod: Rod = Rod(), N: int = 32, support=None, load: str = "F",
                 F: float = 0.0, P_tip: float = 0.0, rotary_inertia: bool = True,
                 compatibility: str = "box"):
        if load not in ("F", "P_tip"):
            raise ValueError(f"load must be 'F' or 'P_tip', got {load!r}")
        _check_rows(compatibility)
        self.compatibility = compatibility
        self.ends, self.rod, self.N, self.load = ends, rod, N, load
        self.loads = {"F": float(F), "P_tip": float(P_tip)}
        self.rotary_inertia = rotary_inertia
        scene = self._scene("box")
        self.start_kind, self.end_kind = scene.start.kind, scene.end.kind
        self.bc_idx = np.array([END_COMPONENTS[self.start_kind], END_COMPONENTS[self.end_kind]])
        self.var, self.row = characteristic_scales(scene)
        self.kind = SUPPORT_CODES.get(self.end_kind)
        self.support = support if self.kind is not None else None
        if self.kind is not None and support is None:
            raise ValueError(f"{ends}: the far support's pose is needed (base_state.far_support)")
        self.n = lay.NVAR * (N + 1)
        self.rows = {f: self._rows(f) for f in _FAMILIES}
        self.cols = {f: np.array([lay.NVAR * k + c for k in range(N + 1) for c in _FAMILIES[f][0]])
                     for f in _FAMILIES}

    def _scene(self, compatibility):
        return Scene.with_ends(self.ends, rod=self.rod, fluid=Fluid(drag="none"),
                               numerics=Numerics(N=self.N, compatibility=compatibility),
                               rotary_inertia=self.rotary_inertia)

    def _rows(self, family):
        cols_c, rows_c = _FAMILIES[family]
        rows = [k for k in range(6) if self.bc_idx[0][k] in cols_c]
        rows += [6 + lay.NVAR * j + r for j in range(self.N) for r in rows_c]
        rows += [6 + lay.NVAR * self.N + k for k in range(6) if self.bc_idx[1][k] in cols_c]
        return np.array(rows)

    # state <-> unknowns
    def state(self, z) -> np.ndarray:
        """The nodal state (N+1, 12) of in-plane unknowns z (out-of-plane components zero)."""
        y = np.zeros((self.N + 1, lay.NVAR))
        y[:, PLANAR] = np.asarray(z).reshape(self.N + 1, len(PLANAR))
        return y

    def unknowns(self, y) -> np.ndarray:
        return np.asarray(y)[:, PLANAR].ravel().copy()

    def scale(self, p_ref: float) -> np.ndarray:
        """Typical sizes (n + 1,) of (z, p) for the arclength: the scene's variable sizes
        (f from the load p_ref), each over √(N+1) so the norm is an RMS over the nodes."""
        var = self.var.copy()
        var[lay.FRC:lay.FRC + 3] = p_ref * (self.rod.L if self.load == "F" else 1.0)
        z = np.tile(var[PLANAR], self.N + 1) * math.sqrt(self.N + 1)
        return np.r_[z, p_ref]

    # assembly
    def _system(self, y, loads, compatibility, coef, want_jac):
        """Scaled residual (n,) and dense Jacobian (n, n) or None of the full 12(N+1) system
        with the far velocity rows replaced by the pose rows (as base_state's)."""
        par, flags = pack_parameters(self._scene(compatibility))
        par[lay.P_FOLLOW] = loads["F"]
        flags[lay.S_FOLLOW] = 1               # on at F = 0 too: ∂G/∂F is wanted there
        bc_val = np.zeros((2, 6))
        if self.end_kind == "free":
            bc_val[1, 2] = -loads["P_tip"]    # f3(L) = −P: a follower force on the free end
        n, N = self.n, self.N
        res = np.empty(n)
        ab = np.empty((n, band_width(KL, KU)))
        assemble(y, y, np.zeros_like(y), np.zeros((N, lay.NVAR)), par, flags, np.zeros((N, 3)),
                 coef, self.bc_idx, bc_val, self.row, self.var, res, ab, want_jac)
        J = _dense(ab, n) if want_jac else None
        if self.kind is not None:
            far = [n - 6 + k for k in SUPPORT_SLOTS[self.kind]]
            try:
                _, _, g, G = _support_rows(self.ends, self.rod, y, self.support, want_jac,
                                           compatibility)
            except ValueError:           # a cell law without solution: NaN rows, a shorter step
                g, G = np.full(len(far), np.nan), np.full((len(far), n), np.nan)
            res[far] = g
            if want_jac:
                J[far] = G
        return res, J

    def cell_strains(self, y) -> np.ndarray:
        """The cell strains (N, 3) [1/m] the shape of ``y`` is rebuilt from: κ̄ for the box
        rows, the cell law's k̃ for the conjugate rows (a ValueError where a cell is past its
        buckling load)."""
        return _model_cell_strains(*pack_parameters(self._scene(self.compatibility)), y)

    def _loads(self, p):
        loads = dict(self.loads)
        loads[self.load] = float(p)
        return loads

    def residual(self, z, p) -> np.ndarray:
        res, _ = self._system(self.state(z), self._loads(p), self.compatibility, _STATIC, False)
        return res[self.rows["planar"]]

    def jacobian(self, z, p) -> np.ndarray:
        y = self.state(z)
        rows = self.compatibility
        res, J = self._system(y, self._loads(p), rows, _STATIC, True)
        # G is affine in either load (a body-frame force density; an end value; the cell law
        # does not see the load), so a unit difference is its exact derivative
        res1, _ = self._system(y, self._loads(p + 1.0), rows, _STATIC, False)
        r, c = self.rows["planar"], self.cols["planar"]
        return np.hstack([J[np.ix_(r, c)], (res1 - res)[r, None]])

    def pencil(self, z, p, family: str = "planar"):
        """Sparse (A, B) of the linearised undamped dynamics ``(A + λ B) x = 0`` at the planar
        state z, restricted to one family ('planar' or 'out_of_plane'). As in
        base_state.linearized_eigenvalues, the compatibility rows are the geometric ones for
        the box rows' problem and the conjugate rows for the conjugate one: only with these is
        the far pose an exact invariant, so that the pose rows are equivalent to the far
        velocity rows for λ ≠ 0 (tests/test_onset_conjugate.py checks it for both)."""
        y, loads = self.state(z), self._loads(p)
        rows = "conjugate" if self.compatibility == "conjugate" else "geometric"
        _, A = self._system(y, loads, rows, _STATIC, True)
        _, B = self._system(y, loads, rows, _MASS, True)
        B[:6] = 0.0
        B[-6:] = 0.0
        r, c = self.rows[family], self.cols[family]
        scale = np.tile(self.var[_FAMILIES[family][0]], self.N + 1)   # column equilibration
        return (scipy.sparse.csc_matrix(A[np.ix_(r, c)] * scale),
                scipy.sparse.csc_matrix(B[np.ix_(r, c)] * scale))


_STATIC = np.array([1.0, 0.0, 1.0, 0.0])   # generalized-α weights: wm = 0, wk = 1: K y' + G(ȳ)
_MASS = np.array([1.0, 0.0, 0.0, 1.0])     # wm = 1, wk = 0: the rate part M ẏ̄


def _dense(ab, n):
    """Dense (n, n) matrix of the band storage of core.discretization (ab[j, KL + KU + i − j])."""
    J = np.zeros((n, n))
    for j in range(n):
        lo, hi = max(0, j - KU), min(n, j + KL + 1)
        J[lo:hi, j] = ab[j, KL + KU + np.arange(lo, hi) - j]
    return J


# --- eigenvalues near the imaginary axis -----------------------------------------------------
def frequency_cap(rod: Rod, N: int) -> float:
    """Highest |Im λ| [rad/s] trusted: FREQUENCY_CAP × (π N/4)² / T, the bending frequency of
    mode N/4 (8 cells per wavelength; its box-scheme error is a few per cent)."""
    return FREQUENCY_CAP * (math.pi * N / 4.0) ** 2 / rod.time_scale


def _shift_invert(A, B, sigma, k):
    """The k eigenvalues of (A + λB)x = 0 nearest sigma, (A + σB)⁻¹ B x = μ x, λ = σ − 1/μ,
    and the backward error of each: |(A + λB)x| / ((|A| + |λ| |B|) |x|)."""
    lu = scipy.sparse.linalg.splu((A + sigma * B).astype(complex).tocsc())
    Bc = B.astype(complex)
    n = A.shape[0]
    op = scipy.sparse.linalg.LinearOperator((n, n), matvec=lambda x: lu.solve(Bc @ x),
                                            dtype=complex)
    v0 = np.ones(n, dtype=complex)          # deterministic start
    mu, vec = scipy.sparse.linalg.eigs(op, k=min(k, n - 2), which="LM", v0=v0, tol=0.0)
    keep = np.abs(mu) > 0.0
    mu, vec = mu[keep], vec[:, keep]
    lam = sigma - 1.0 / mu
    nA, nB = scipy.sparse.linalg.norm(A, 1), scipy.sparse.linalg.norm(B, 1)
    err = (np.linalg.norm(A @ vec + (B @ vec) * lam, axis=0)
           / ((nA + np.abs(lam) * nB) * np.linalg.norm(vec, axis=0)))
    return lam, err


def _accurate(A, B, sigma, k):
    """:func:`_shift_invert` at sigma, each eigenvalue whose backward error exceeds
    BACKWARD_TOL computed again with a shift at itself (near a defective eigenvalue, e.g. the
    neutral double λ = 0, the Ritz values of the others are polluted to ~1e-8)."""
    lam, err = _shift_invert(A, B, sigma, k)
    good = list(lam[err <= BACKWARD_TOL])
    for rough in lam[err > BACKWARD_TOL]:
        again, e2 = _shift_invert(A, B, rough * (1.0 + 1e-9) + 1e-12, 4)
        j = int(np.argmin(np.abs(again - rough)))
        if e2[j] <= BACKWARD_TOL:
            good.append(again[j])
    return lam, np.array(good)


def eigenvalues_near_axis(A, B, omega_max: float, time_scale: float, k: int = ARNOLDI_K):
    """Eigenvalues λ [1/s] of ``(A + λ B) x = 0`` (sparse, B singular allowed) with
    0 ≤ Im λ ≤ omega_max [rad/s] and near the axis, by shift-invert Arnoldi at shifts
    σ = iω from ω = 0 up: each shift finds the k nearest eigenvalues, i.e. every eigenvalue
    in the disc of radius r = the k-th distance; the next shift is placed so that the discs
    overlap on the axis (each covering a strip |Re λ| ≤ 0.44 r around it). Complex λ are
    returned with Im λ ≥ 0 only (the spectrum of a real pencil is symmetric), sorted by Im λ.
    """
    # a shift off the axis by 1/T: near the defective neutral λ = 0 (FF, PF out of plane) a
    # shift within ~0.1/T pollutes the other Ritz values to a backward error of ~1e-8
    off = 1.0 / time_scale
    found, top, center = [], 0.0, 0.0
    for _ in range(MAX_SHIFTS):
        lam, good = _accurate(A, B, off + 1j * center, k)
        r = float(np.abs(lam - (off + 1j * center)).max())
        if center - COVER * r > top and center > top:      # a gap below this disc: step back
            center = 0.5 * (top + center)
            continue
        found.append(good)
        top = center + COVER * r
        if top >= omega_max:
            break
        center = top + r
    lam = np.concatenate(found)
    lam = lam[(lam.imag >= -1e-9 * np.abs(lam)) & (lam.imag <= omega_max)]
    lam = np.where(np.abs(lam.imag) <= 1e-9 * np.abs(lam), lam.real + 0j, lam)
    return _unique(lam, 1e-7 / time_scale)


def _unique(lam, atol):
    """Distinct values of lam (within atol + 1e-9 |λ|), sorted by Im λ then Re λ."""
    lam = lam[np.lexsort((lam.real, lam.imag))]
    keep = []
    for x in lam:
        if not any(abs(x - y) <= atol + 1e-9 * abs(x) for y in keep):
            keep.append(x)
    return np.array(keep)


def spectrum(problem: StaticProblem, z, p, out_of_plane: bool = True) -> dict:
    """In-plane and out-of-plane eigenvalues near the axis at the planar state z under load p,
    and the leading ones: the monitor of the static continuation. Keys (λ in 1/s):
    eigenvalues, eigenvalues_out (arrays); leading (largest Re λ, in plane), oscillatory
    (largest Re λ with Im λ T > NEUTRAL_LAMBDA), slowest (smallest |λ|), omega2_min (the
    smallest −λ² T² in plane: < 0 past a real crossing), collision (see :func:`_collision`:
    < 0 past a Hopf point); the same with _out for the
    out-of-plane family, whose neutral rotation (|λ| T < NEUTRAL_BAND) is set aside;
    stable_in, stable (both families); residual; x_mid [m], the in-plane mid-span
    displacement; M0 [N m], the clamp moment EI κ2(0). Without ``out_of_plane`` the _out
    entries are NaN, or for the straight isotropic cantilever (its out-of-plane bending is
    the in-plane one) copies of the in-plane ones."""
    rod = problem.rod
    T, cap = rod.time_scale, frequency_cap(rod, problem.N)
    out = {"residual": float(np.abs(problem.residual(z, p)).max())}
    for family, tag in (("planar", ""), ("out_of_plane", "_out")):
        if tag and not out_of_plane:
            keys = ("eigenvalues", "leading", "oscillatory", "slowest", "omega2_min", "collision")
            nan = {"eigenvalues": np.zeros(0, complex), "omega2_min": np.nan, "collision": np.nan}
            out.update({k + tag: out[k] if problem.ends == "CF" else nan.get(k, complex(np.nan))
                        for k in keys})
            continue
        lam = eigenvalues_near_axis(*problem.pencil(z, p, family), cap, T)
        if tag:
            lam = lam[np.abs(lam) * T > NEUTRAL_BAND]
        osc = lam[lam.imag * T > NEUTRAL_LAMBDA]
        out["eigenvalues" + tag] = lam
        out["leading" + tag] = complex(lam[np.argmax(lam.real)]) if lam.size else complex(np.nan)
        out["oscillatory" + tag] = complex(osc[np.argmax(osc.real)]) if osc.size else complex(np.nan)
        out["slowest" + tag] = complex(lam[np.argmin(np.abs(lam))]) if lam.size else complex(np.nan)
        out["omega2_min" + tag] = float((-(lam ** 2)).real.min() * T ** 2) if lam.size else np.nan
        out["collision" + tag] = _collision(osc)
    out["stable_in"] = bool(out["leading"].real * T <= GROWTH_TOL)
    out["stable"] = bool(out["stable_in"] and not out["leading_out"].real * T > GROWTH_TOL)
    if not np.isfinite(out["leading_out"]):
        out["stable"] = None                      # not known: out of plane not computed
    out.update(_shape_measures(problem, z))
    return out


def _collision(osc) -> float:
    """min over pairs of Re (μ_i − μ_j)² / (|μ_i| + |μ_j|)², μ = λ², over the oscillatory λ
    (Im λ > 0). Undamped, the spectrum is symmetric about both axes, so flutter starts where
    two imaginary pairs collide: before, every μ = −ω² is real and distinct (all terms > 0);
    after, the pair λ = ±a + ib gives μ and its conjugate, whose term is −4 (Im μ)² < 0. The
    minimum is a continuous function of the load that crosses zero linearly at the collision
    (Re λ itself rises as a square root from a flat zero, which a secant cannot locate)."""
    mu = osc ** 2
    if mu.size < 2:
        return 1.0
    d = mu[:, None] - mu[None, :]
    rel = (d ** 2).real / (np.abs(mu)[:, None] + np.abs(mu)[None, :]) ** 2
    return float(rel[~np.eye(mu.size, dtype=bool)].min())


def _shape_measures(problem, z):
    y = problem.state(z)
    N = problem.N
    quats, cl = np.empty((N + 1, 4)), np.empty((N + 1, 3))
    reconstruct(problem.cell_strains(y), problem.rod.L / N, np.array([1.0, 0.0, 0.0, 0.0]),
                np.zeros(3), quats, cl)
    return {"x_mid": float(cl[N // 2, 0]), "M0": float(problem.rod.EI * y[0, lay.KAP + 1])}


def _events(T):
    """Event functions on the monitor's data: Hopf (two imaginary pairs collide and leave the
    axis: :func:`_collision` through 0) and divergence (a real pair through
    0: the smallest −λ² T² changes sign; out of plane it is located where |λ| T leaves the
    neutral band, NEUTRAL_BAND, a negligible offset), in plane and out of plane."""
    return {"hopf": lambda pt: -pt.data["collision"],
            "divergence": lambda pt: -pt.data["omega2_min"],
            "hopf_out_of_plane": lambda pt: -pt.data["collision_out"],
            "divergence_out_of_plane": lambda pt: -pt.data["omega2_min_out"]}


# --- static branches ------------------------------------------------------------------------
@dataclass(frozen=True)
class BranchPoint:
    """One planar static equilibrium on the branch: F [N/m] (or P_tip [N]), the leading
    in-plane eigenvalue λ [1/s] (largest real part), the slowest in-plane one (smallest |λ|:
    it goes to 0 at a fold), the leading out-of-plane one (neutral rotation excluded), the
    static residual, the in-plane eigenvalues and the state (N+1, 12)."""
    F: float
    leading: complex
    slowest: complex
    leading_out_of_plane: complex
    residual: float
    eigenvalues: np.ndarray = field(repr=False)
    state: np.ndarray = field(repr=False)


@dataclass(frozen=True)
class Onset:
    """F_cr [N/m] (or P_cr [N]), kind 'hopf', 'fold' or 'divergence', omega [rad/s] = Im λ at
    onset, the branch's points (BranchPoint) up to the onset and a little past it, and the
    continuation itself (rodfmu.continuation.Branch: every point, every event)."""
    F_cr: float
    kind: str
    omega: float
    branch: list
    continuation: Optional[Branch] = field(default=None, repr=False)


def _problem(ends, slack, rod, N, load="F", rotary_inertia=True, compatibility="box"):
    support = None if ends == "CF" else far_support(rod, slack)
    return StaticProblem(ends, rod, N, support=support, load=load, rotary_inertia=rotary_inertia,
                         compatibility=compatibility)


def _start(ends, slack, rod, N, compatibility="box"):
    """The planar F = 0 state: the straight cantilever, or the polished planar base state
    (of the ``compatibility`` rows)."""
    if ends == "CF":
        return np.zeros((N + 1, lay.NVAR))
    return planar_equilibrium(ends, slack, rod, N, compatibility=compatibility)[0]


def static_branch(ends: str, slack: float, rod: Rod = Rod(), N: int = 32, p_end: float = 40.0,
                  p_ref: Optional[float] = None, load: str = "F", max_points: int = 200,
                  rotary_inertia: bool = True, progress: bool = False,
                  p_start: float = 0.0, out_of_plane: bool = True,
                  stop_at: Sequence[str] = (), compatibility: str = "box") -> Branch:
    """The planar static branch of ``ends`` at ``slack`` from load 0 toward ``p_end`` (F [N/m]
    or, with load='P_tip', the cantilever's tip follower force [N]), through its folds, with
    :func:`spectrum` on every point and the events fold, hopf, divergence, hopf_out_of_plane,
    divergence_out_of_plane located on it. p_ref: the load step's scale (default p_end/20:
    no step exceeds it). p_start: the first load (the F = 0 state is corrected there first).
    Stops at p_end, after max_points, or where the step collapses. compatibility: the rows,
    'box' or 'conjugate' (:class:`StaticProblem`; the start is then the conjugate rows'
    planar base state)."""
    problem = _problem(ends, slack, rod, N, load, rotary_inertia, compatibility)
    p_ref = p_end / 20.0 if p_ref is None else p_ref
    z0 = problem.unknowns(_start(ends, slack, rod, N, compatibility))
    events = _events(rod.time_scale)
    out_of_plane = out_of_plane and ends != "CF"    # the straight cantilever: out = in plane
    monitor = lambda z, p: spectrum(problem, z, p, out_of_plane=out_of_plane)
    if not out_of_plane:
        events = {k: v for k, v in events.items() if not k.endswith("out_of_plane")}
    return continue_branch(problem.residual, problem.jacobian, z0, p_start,
                           p_end=p_end, ds=0.25, ds_min=1e-6, ds_max=1.0, tol=TRACK_TOL,
                           max_points=max_points, scale=problem.scale(p_ref),
                           monitor=monitor, events=events, progress=progress,
                           stop_at=stop_at)


def _branch_point(problem, pt) -> BranchPoint:
    d = pt.data
    return BranchPoint(F=float(pt.p), leading=d["leading"], slowest=d["slowest"],
                       leading_out_of_plane=d["leading_out"], residual=d["residual"],
                       eigenvalues=d["eigenvalues"], state=problem.state(pt.z))


LOSSES = ("hopf", "fold", "divergence")      # in-plane losses of the planar static state


def first_loss(branch: Branch, families=LOSSES) -> Optional[dict]:
    """The first event of the given kinds along the branch (by point index, then arclength
    order of detection), or None."""
    hits = [e for e in branch.events if e["kind"] in families]
    return hits[0] if hits else None


def flapping_onset(ends: str, slack: float, rod: Rod = Rod(), N: int = 32, F_max: float = 40.0,
                   n_scan: int = 20, rtol: float = 1e-3, load: str = "F",
                   rotary_inertia: bool = True, F_min: float = 0.0,
                   out_of_plane: bool = False, compatibility: str = "box") -> Onset:
    """Smallest load at which the planar static state loses in-plane stability, and how.

    The branch is continued from load 0 with steps of at most F_max/n_scan in the load; the
    first in-plane Hopf point, fold or divergence met is located on it by the continuation's
    event location (to about 1e-9 of the step in arclength: far below ``rtol``, which is
    kept for callers). F_min: where the search starts (the state below it is taken as
    stable). out_of_plane: compute the out-of-plane spectrum too (BranchPoint's
    leading_out_of_plane; NaN without). The continuation stops at the first loss.
    compatibility: the rows, 'box' or 'conjugate' (:func:`static_branch`). Raises
    ValueError if the static state is stable up to F_max."""
    _check_rows(compatibility)
    br = static_branch(ends, slack, rod, N, p_end=F_max, p_ref=(F_max - F_min) / n_scan,
                       load=load, max_points=20 * n_scan, rotary_inertia=rotary_inertia,
                       p_start=F_min, out_of_plane=out_of_plane, stop_at=LOSSES,
                       compatibility=compatibility)
    problem = _problem(ends, slack, rod, N, load, rotary_inertia, compatibility)
    hit = first_loss(br)
    if hit is None:
        raise ValueError(f"no loss of stability of the {ends} static state up to F_max = {F_max} "
                         f"(slack {slack}; continuation: {br.stopped}); try a larger F_max")
    omega = abs(hit["data"]["oscillatory"].imag) if hit["kind"] == "hopf" else 0.0
    points = [_branch_point(problem, pt) for pt in br.points[:hit["index"] + 2]]
    return Onset(F_cr=float(hit["p"]), kind=hit["kind"], omega=float(omega), branch=points,
                 continuation=br)


def follower_branch(ends: str, slack: float, F_values: Sequence[float], rod: Rod = Rod(),
                    N: int = 32, compatibility: str = "box") -> list:
    """Equilibria and leading eigenvalues (BranchPoint) at F_values (increasing) on the planar
    branch from F = 0 (CF: the straight cantilever). Stops early, with what it has, where the
    branch turns back at a fold before the next value. compatibility: the rows, 'box' or
    'conjugate' (:class:`StaticProblem`)."""
    problem = _problem(ends, slack, rod, N, compatibility=compatibility)
    z = problem.unknowns(_start(ends, slack, rod, N, compatibility))
    F0, points = 0.0, []
    p_ref = max(max(F_values, default=1.0), 1.0) / 20.0
    for F in F_values:
        br = continue_branch(problem.residual, problem.jacobian, z, F0, p_end=float(F),
                             ds=0.25, ds_min=1e-6, ds_max=1.0, tol=TRACK_TOL,
                             scale=problem.scale(p_ref), direction=1 if F >= F0 else -1)
        if br.stopped != "reached p_end" or any(e["kind"] == "fold" for e in br.events):
            break
        last = br.points[-1]
        last.data.update(spectrum(problem, last.z, last.p))
        points.append(_branch_point(problem, last))
        z, F0 = last.z, last.p
    return points


def branch_point(ends: str, rod: Rod, y: np.ndarray, F: float, slack: Optional[float] = None,
                 compatibility: str = "box") -> BranchPoint:
    """Polish ``y`` to the equilibrium at follower force F (far support where ``y`` puts it, or
    at ``slack``) and analyse its stability. compatibility: the rows, 'box' or 'conjugate'
    (the polish's and :class:`StaticProblem`'s; the far pose then rebuilt from k̃)."""
    _check_rows(compatibility)
    N = y.shape[0] - 1
    y, residual = polish(ends, rod, N, y, F=F, slack=slack, compatibility=compatibility)
    support = None if ends == "CF" else (far_support(rod, slack) if slack is not None
                                         else _far_pose(rod, y, ends, compatibility))
    problem = StaticProblem(ends, rod, N, support=support, compatibility=compatibility)
    z = problem.unknowns(y)
    pt = ContinuationPoint(z=z, p=float(F), tangent=np.zeros(z.size + 1),
                           data=spectrum(problem, z, F))
    return _branch_point(problem, pt)


def _far_pose(rod, y, ends="FF", compatibility="box"):
    N = y.shape[0] - 1
    quats, cl = np.empty((N + 1, 4)), np.empty((N + 1, 3))
    scene = Scene.with_ends(ends, rod=rod, numerics=Numerics(N=N, compatibility=compatibility))
    kc = _model_cell_strains(*pack_parameters(scene), y)
    reconstruct(kc, rod.L / N, np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3),
                quats, cl)
    return cl[-1].copy(), quats[-1].copy()


def flutter_load(load: str = "P_tip", rod: Rod = Rod(), N: int = 32,
                 p_range: Optional[tuple[float, float]] = None,
                 n_scan: int = 10, rotary_inertia: bool = False,
                 compatibility: str = "box") -> Onset:
    """Beck's (load='P_tip': tip follower force [N]) or Leipholz's (load='F': distributed
    follower force [N/m]) flutter load of the straight cantilever, as the Hopf point of its
    (straight, hence trivially continued) static branch. Classical columns: no rotary inertia
    by default. p_range: (start, end) of the search [N or N/m] (default 0 to 30 EI/L² or
    60 EI/L³), in n_scan steps. compatibility: the rows, 'box' or 'conjugate'."""
    if p_range is None:
        p_range = (0.0, 30.0 * rod.EI / rod.L ** 2 if load == "P_tip" else 60.0 * rod.EI / rod.L ** 3)
    return flapping_onset("CF", 0.0, rod, N, F_max=p_range[1], n_scan=n_scan, load=load,
                          rotary_inertia=rotary_inertia, F_min=p_range[0],
                          compatibility=compatibility)
