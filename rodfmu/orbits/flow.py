"""The time stepper as a map, with its exact tangent: the ground the orbit solvers stand on.

A generalized-α step with a fixed step ``dt`` maps a state ``x = (y, ẏ)`` (both
(N+1, 12), flattened into one vector of ``2 · 12(N+1)`` numbers) to the next one,
``x₁ = Φ(x; dt, p)``: Newton on the step's residual R(y₁; y₀, ẏ₀) = 0, the new
rates, and the projection of κ onto the far support (rodfmu.core.supports).
Periodic orbits are fixed points of Φ^M, rotating waves fixed points of a
rotated Φ; both need DΦ, which is exact and cheap here:

* R is affine in ẏ₀ and in y₀'s rate term, and its dependence on y₀ through the
  level-n history is the same box-scheme Jacobian that ``assemble`` builds for
  y₁, evaluated at y₀ with other weights. So ∂R/∂y₀ and ∂R/∂ẏ₀ are banded
  matrices assembled by the kernels the stepper uses (the stepper's own tangent,
  :mod:`rodfmu.step_tangent`, which holds the knowledge of the core's band layout),
  and δy₁ = −(∂R/∂y₁)⁻¹ (∂R/∂y₀ δy₀ + ∂R/∂ẏ₀ δẏ₀): one banded solve per column
  with the factors of the converged step.
* The projection onto the support enters through its derivative on κ, by
  central differences of the projection itself: its whole Jacobian (3(N+1)
  directions per step; the tangent projector of the constraint manifold is not
  enough: see :meth:`StepMap._projection_jacobian`) for a dense monodromy, or one
  directional difference per product for the matrix-free solvers
  (``step(..., keep="products")``, :mod:`.krylov`).
* R is affine in the step size's rate coefficient and in the follower loads, so
  their derivatives are exact one-sided differences of R.

Only autonomous scenes qualify: clamped s = 0 end, no driven ends, no perturbation
pulse (loads constant in time).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy import sparse

from ..controllers import StepController
from ..core import layout as lay
from ..errors import ParameterError
from ..model import Model
from ..observers import Pose
from ..scene import Scene
from ..step_tangent import StepTangent
from ..stepper import Stepper

NEWTON_TOL = 1e-12        # scaled Newton update of one step: far below the orbit tolerances
PARAMETERS = ("F", "P_tip")


class StepFailed(RuntimeError):
    """Newton did not converge on one step of the map (the message says where)."""


@dataclass
class StepRecord:
    """What one step leaves for its tangent: the states and the step's own tangent."""
    x0: np.ndarray
    x1: np.ndarray
    y_raw: np.ndarray         # y₁ before the support projection
    step: StepTangent         # factored ∂R/∂y₁ at the converged y₁, [∂R/∂y₀ | ∂R/∂ẏ₀]
    proj: sparse.csr_matrix     # ∂y_projected/∂y (κ rows: the projection's derivative), or None
    coef: np.ndarray          # the step's (c_rate, c_hist, a_m, a_k)
    directional: bool = False   # the projection's derivative by one difference per product

    @property
    def nbytes(self) -> int:
        """Memory [bytes] the record holds."""
        return (self.step.nbytes + self.x0.nbytes + self.x1.nbytes + self.y_raw.nbytes
                + (0 if self.proj is None else self.proj.data.nbytes + self.proj.indices.nbytes))


class StepMap:
    """Φ(x; dt, p) of one autonomous scene, and its tangent.

    Parameters
    ----------
    scene : Scene
        Clamped at s = 0, no driven end, no perturbation; its numerics give ρ∞,
        the compatibility rows and the Newton iteration limit.
    far_support : (position (3,) [m], quaternion (4,)), optional
        Pose of the s = L support (as ``Simulation``'s); default: where ``state``
        (the first state the map sees, e.g. a base state) puts the far end.
    state : (N+1, 12), optional
        Used only to place the far support when ``far_support`` is None.
    """

    def __init__(self, scene: Scene, far_support=None, state=None):
        if (scene.start.kind != "clamped" or "driven" in (scene.start.kind, scene.end.kind)
                or scene.end.motion is not None):
            raise ParameterError("start.kind", scene.start.kind, "'clamped' at s = 0 and no "
                                 "driven end (orbits need an autonomous scene)")
        if scene.perturbation.amplitude != 0.0:
            raise ParameterError("perturbation.amplitude", scene.perturbation.amplitude,
                                 "0 (orbits need loads constant in time)", "N/m")
        if scene.numerics.scheme != "generalized-alpha":
            raise ParameterError("numerics.scheme", scene.numerics.scheme,
                                 "'generalized-alpha' (the tangent is that scheme's)")
        if scene.numerics.compatibility == "conjugate":
            raise ParameterError("numerics.compatibility", scene.numerics.compatibility,
                                 "'auto', 'box' or 'geometric' (the orbit map projects the far "
                                 "support after the step, which the conjugate rows do not)",
                                 choices=("auto", "box", "geometric"))
        # the stepper's own step, with a Newton tolerance far below the orbit tolerances and
        # full Newton: a kept factorization would make the step depend (within the tolerance)
        # on the steps before, and the map must be a function of its argument alone. The far
        # support is projected after the step: the tangent below is that map's (the in-step
        # rows of core/held.py would need their border in the tangent solves too)
        num = dataclasses.replace(scene.numerics, newton_tol=NEWTON_TOL,
                                  max_newton=max(scene.numerics.max_newton, 20),
                                  controller="constant", newton="full", supports="projection")
        self.scene = scene = dataclasses.replace(scene, numerics=num)
        self.N = num.N
        self.shape = (self.N + 1, lay.NVAR)
        self.ny = lay.NVAR * (self.N + 1)
        self.n = 2 * self.ny
        if scene.loads.dead:
            raise ParameterError("loads.gravity", scene.loads.gravity,
                                 "no dead loads in an orbit's step map",
                                 message="periodic orbits and their Floquet multipliers are "
                                         "not offered with dead loads (loads.gravity, "
                                         "start_force, end_force): the step map's tangent "
                                         "does not carry them yet")
        if scene.rod.stretches:
            raise ParameterError("rod.EA", scene.rod.EA, "inf for an orbit's step map", "N",
                                 message="periodic orbits are the inextensible rod's: rod.EA "
                                         "and rod.GA must be inf (docs/stretch.md)")
        self.model = Model(scene)
        y = np.zeros(self.shape) if state is None else np.asarray(state, float)
        self.pose = Pose(self.model, y, far_support)
        controller = StepController(num, self.shape, self.model.varscale, 9)
        self.stepper = Stepper(self.model, controller)
        self.rows = self.stepper.step_rows()
        self.varscale = self.model.varscale
        self.holds_support = self.stepper.holds_support
        self.set("F", scene.loads.F)

    # --- parameters ----------------------------------------------------------------------
    def get(self, name: str) -> float:
        """Value of a parameter of :data:`PARAMETERS` (F [N/m], P_tip [N])."""
        if name not in PARAMETERS:
            raise ParameterError("parameter", name, f"one of {PARAMETERS}")
        return float(getattr(self.model.scene.loads, name))

    def set(self, name: str, value: float) -> None:
        """Set F [N/m] or P_tip [N] (the tip force needs a free or sliding far end)."""
        if name not in PARAMETERS:
            raise ParameterError("parameter", name, f"one of {PARAMETERS}")
        self.model.set_loads(**{name: float(value)})
        self.model.flags[lay.S_FOLLOW] = 1    # F is a parameter here: keep its term in R
        self.model.set_end_values(0.0)

    # --- states ------------------------------------------------------------------------------
    def pack(self, y: np.ndarray, yd: np.ndarray) -> np.ndarray:
        """x = (y, ẏ) flattened, (2 · 12(N+1),)."""
        return np.concatenate([np.ravel(y), np.ravel(yd)])

    def unpack(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(y, ẏ) views (N+1, 12) of a state vector."""
        return x[:self.ny].reshape(self.shape), x[self.ny:].reshape(self.shape)

    def scales(self) -> np.ndarray:
        """Typical sizes of the entries of x (κ, v, ω, f and their rates, the stepper's
        variable scales; rates per time scale of the rod)."""
        T = self.scene.rod.time_scale
        row = np.tile(self.varscale, self.N + 1)
        return np.concatenate([row, row / T])

    # --- the map -----------------------------------------------------------------------------
    def coefficients(self, dt: float) -> np.ndarray:
        return self.stepper.scheme.coefficients(dt)

    def step(self, x0: np.ndarray, dt: float,
             keep: bool | str = False) -> np.ndarray | tuple[np.ndarray, StepRecord]:
        """x₁ = Φ(x₀; dt): the stepper's step (rodfmu.stepper); with ``keep`` also the
        :class:`StepRecord` its tangent needs: ``True`` (or ``"dense"``) with the support
        projection's whole Jacobian, for tangents of many columns; ``"products"`` without it
        (each tangent column differences the projection once: for the matrix-free solvers,
        O(N) per step instead of O(N²))."""
        if not (isinstance(keep, bool) or keep in ("dense", "products")):
            raise ParameterError("keep", keep, "False, True, 'dense' or 'products'")
        y0, yd0 = self.unpack(np.asarray(x0, float))
        y0, yd0 = y0.copy(), yd0.copy()
        st = self.stepper
        coef, failure = st.solve_from(y0, yd0, 0.0, dt)
        if failure:
            raise StepFailed(f"step of {dt:.4g} s: {failure}")
        y1, yd1 = st.y_new.copy(), st.yd_new.copy()
        y_raw = y1.copy() if keep else None
        if self.holds_support:
            self._project(y1)
        x1 = self.pack(y1, yd1)
        if not keep:
            return x1
        return x1, self._record(y0, yd0, y_raw, x1, coef, keep == "products")

    def flow(self, x0: np.ndarray, dt: float, steps: int) -> np.ndarray:
        """x after ``steps`` steps of ``dt`` [s]."""
        x = np.asarray(x0, float)
        for _ in range(steps):
            x = self.step(x, dt)
        return x

    # --- the tangent -------------------------------------------------------------------------
    def _record(self, y0, yd0, y_raw, x1, coef, directional=False):
        try:
            step = self.rows.tangent(y_raw, y0, yd0, coef)
        except np.linalg.LinAlgError as err:
            raise StepFailed(str(err)) from None
        proj = None
        if self.holds_support and not directional:
            proj = _embed_kappa(self._projection_jacobian(y_raw), self.N, self.ny)
        return StepRecord(self.pack(y0, yd0), x1, y_raw, step, proj, coef,
                          directional and self.holds_support)

    def _project(self, y):
        """Project ``y``'s κ onto the far support in place (the stepper's projection)."""
        self.stepper.hold_supports(y, self.pose)

    def _projection_jacobian(self, y_raw):
        """∂κ_projected/∂κ (3(N+1), 3(N+1)) at the unprojected y, by central differences.

        The tangent projector Π = I − W⁻¹Jᵀ(JW⁻¹Jᵀ)⁻¹J is this derivative only where the
        correction vanishes; with the box rows one step's correction is up to ~1e-2 (scaled)
        at N = 12–24 (docs/orbits.md), and Π would be wrong by as much. The projection is a
        smooth map converged far below the difference step (1e-13 against h = 1e-6 of κ's
        scale), so differences are accurate to ~1e-9.
        """
        k = 3 * (self.N + 1)
        h = 1e-6 / self.scene.rod.L        # against the projection's tolerance of 1e-13
        D = np.empty((k, k))
        y = np.array(y_raw)
        for c in range(k):
            node, comp = divmod(c, 3)
            yp = y.copy()
            yp[node, comp] += h
            self._project(yp)
            ym = y.copy()
            ym[node, comp] -= h
            self._project(ym)
            D[:, c] = (yp[:, :3] - ym[:, :3]).ravel() / (2.0 * h)
        return D

    def tangent(self, rec: StepRecord, V: np.ndarray) -> np.ndarray:
        """DΦ V for the columns of V (n, k) (∂Φ/∂dt, ∂Φ/∂p: :meth:`dstep`)."""
        V = np.atleast_2d(V.T).T
        dy, dyd = V[:self.ny], V[self.ny:]
        coef = rec.coef
        dy1 = rec.step.apply(V)
        dyd1 = coef[0] * (dy1 - dy) - coef[1] * dyd
        self._through_projection(rec, dy1)
        return np.concatenate([dy1, dyd1])

    def _through_projection(self, rec, dy1):
        """dy1 (ny,) or (ny, k) of the unprojected step, through the support projection."""
        if rec.proj is not None:
            dy1[:] = rec.proj @ dy1
        elif rec.directional:
            cols, kap = dy1.reshape(self.ny, -1), _kappa_rows(self.N)
            for c in range(cols.shape[1]):
                cols[kap, c] = self._projection_derivative(rec.y_raw, cols[kap, c])

    def _projection_derivative(self, y_raw, d_kappa):
        """(∂κ_projected/∂κ) d_kappa at the unprojected y, by one central difference along
        d_kappa (the difference of :meth:`_projection_jacobian`, along one direction: the
        step is h = 1e-6/L per unit of the direction's largest entry)."""
        size = np.abs(d_kappa).max()
        if size == 0.0:
            return d_kappa
        h = 1e-6 / (self.scene.rod.L * size)
        kap = (slice(None), slice(0, 3))
        yp, ym = np.array(y_raw), np.array(y_raw)
        yp[kap] += h * d_kappa.reshape(-1, 3)
        ym[kap] -= h * d_kappa.reshape(-1, 3)
        self._project(yp)
        self._project(ym)
        return (yp[kap] - ym[kap]).ravel() / (2.0 * h)

    def dstep(self, rec: StepRecord, dt: float, name: str = "dt") -> np.ndarray:
        """∂Φ/∂dt [per s] or ∂Φ/∂p (p = 'F' [per N/m], 'P_tip' [per N]) at a recorded step.

        R is affine in each (in dt through the rate coefficient c_rate = 1/(γ dt), whose
        change also moves ẏ₁), so a one-sided difference of R is exact to round-off.
        """
        y0, yd0 = self.unpack(rec.x0)
        y1 = rec.y_raw.copy()
        coef = self.coefficients(dt)
        base = self.rows.residual(y1, y0.copy(), yd0.copy(), coef)
        if name == "dt":
            # R is affine in c_rate = 1/(γ dt): differentiate in c_rate, exactly, then chain
            h = 1e-6 * coef[0]
            coef_h = coef.copy()
            coef_h[0] += h
            moved = self.rows.residual(y1, y0.copy(), yd0.copy(), coef_h)
        else:
            old = self.get(name)
            h = 1e-6 * max(abs(old), 1.0)
            self.set(name, old + h)
            moved = self.rows.residual(y1, y0.copy(), yd0.copy(), coef)
            self.set(name, old)
        dR = (moved - base) / h
        dy1 = rec.step.solve(dR)
        dyd1 = coef[0] * dy1
        if name == "dt":          # ẏ₁ = c_rate (y₁ − y₀) − c_hist ẏ₀ moves with c_rate too
            dyd1 = dyd1 + (y1 - y0).ravel()
            dc_ddt = -coef[0] / dt
            dy1 *= dc_ddt
            dyd1 *= dc_ddt
        self._through_projection(rec, dy1)
        return np.concatenate([dy1, dyd1])


def _kappa_rows(N):
    """Indices of κ in a flattened y (the rows the support projection moves)."""
    return (lay.NVAR * np.arange(N + 1)[:, None] + np.arange(3)[None, :]).ravel()


def _embed_kappa(D, N, ny):
    """The (ny, ny) sparse identity with the κ rows and columns replaced by D."""
    kap = _kappa_rows(N)
    keep = np.setdiff1d(np.arange(ny), kap)
    rows = np.concatenate([keep, np.repeat(kap, kap.size)])
    cols = np.concatenate([keep, np.tile(kap, kap.size)])
    vals = np.concatenate([np.ones(keep.size), D.ravel()])
    return sparse.csr_matrix((vals, (rows, cols)), shape=(ny, ny))
