"""One implicit step of the rod: generalized-α in time, the box scheme's Newton solve.

Two layers, so that the time discretisation can be tested on its own:

* :class:`TimeScheme` — the generalized-α member (α_m, α_f, γ for a ρ∞), the
  backward-Euler start rule, the predictor and the rate update. Nothing in it
  knows the rod: a test runs it on a scalar oscillator (``tests/test_stepper.py``).
* :class:`Stepper` — :meth:`Stepper.attempt` tries one step of the rod: end values
  and the kick at both ends of the step, the level-n history, the predictor, one
  Newton solve (:meth:`Stepper.solve`, the one place that calls the core's Newton),
  the new rates and the local error estimate with the controller's verdict. It owns
  its work arrays. A held far support is enforced inside that Newton solve
  (:mod:`rodfmu.core.held`, ``Numerics.supports = 'step'``, set up by
  :meth:`Stepper.hold_in_step`), or :meth:`Stepper.hold_supports` projects an accepted
  state onto it (:mod:`rodfmu.core.supports`, 'projection').

A :class:`StepResult` says what happened; nothing is committed by :meth:`attempt`:
the caller (``Simulation``) books work and pose, projects, and swaps the state in.

Extending (one place each):

* another time scheme: like :class:`MidpointScheme` (a branch in :meth:`Stepper.prepare` and
  :meth:`Stepper.attempt`), or its coefficients in :meth:`TimeScheme.coefficients` (the 4-vector
  ``(c_rate, c_hist, a_m, a_k)`` that ``discretization.assemble`` and ``cell_history``
  read), its rate update in :meth:`TimeScheme.rates`, its start rule in
  :meth:`TimeScheme.member`/:meth:`TimeScheme.started`;
* another Newton (a simplified one that keeps its factors): :meth:`Stepper.solve`, the only
  call of the core's Newton; state that must survive a rollback goes into
  :meth:`Stepper.state`/:meth:`Stepper.restore` (the snapshot and its checks follow).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from .core import layout as lay
from .core.banded import band_width
from .core.cell_law import cell_strain_jacobians, stable_cell_strains, strain_columns
from .core.dead_loads import (D_DT, D_P0, D_PL, D_Q0, D_REPLAY, D_TURNS, D_W, DB_BC, DB_FLOATS,
                              DB_JAC, DB_KICK, dead_block, dead_loads)
from .core.discretization import KL, KU, cell_history, strain_history
from .core.generalized_alpha import BACKWARD_EULER, generalized_alpha, new_rates, predict
from .core.held import (B_FLOATS, B_MU, B_TN, F_CONJUGATE, F_DS, F_EI, F_ERROR, F_EXTRAP, F_L,
                        F_Q0, F_QS, F_R0, F_RS, F_T, F_W, commit_multipliers, multiplier_history,
                        multiplier_work, no_support, support_block, support_residual)
from .core.newton import (CONVERGED, NS_FACTOR, STATUS_TEXT, forget_factor, newton_solve,
                          newton_state, restored_factor, simplified_newton_solve)
from .core.supports import SUPPORT_NONE, project_onto_support, strain_energy
from .ends import SUPPORT_CODES
from .model import compatibility_rows, support_method, weight_density

SUPPORT_TOL = 1e-13          # scaled pose error (position/L, angle) the projection leaves
SUPPORT_MAX_ITER = 8         # Gauss–Newton iterations of one projection


class TimeScheme:
    """Generalized-α for ``M ẏ + Φ(y) = 0`` (Chung & Hulbert 1993; Jansen, Whiting &
    Hulbert 2000): the residual of a step of ``dt`` is

        M [α_m ẏ_{n+1} + (1 − α_m) ẏ_n] + α_f Φ(y_{n+1}) + (1 − α_f) Φ(y_n) = 0,
        ẏ_{n+1} = c_rate (y_{n+1} − y_n) − c_hist ẏ_n,   c_rate = 1/(γ dt), c_hist = (1 − γ)/γ,

    with (α_m, α_f, γ) of :func:`rodfmu.core.generalized_alpha.generalized_alpha` (ρ∞).
    Start rule: when the initial rates are unknown (``start_with_euler``, True or a number
    of steps), the first step(s) are backward Euler (α_m = α_f = γ = 1: needs no ẏ_n; an
    O(dt²) error once, global order 2 kept); every later step is the ρ∞ member. The adaptive
    controller takes two: the first one's rate ẏ₁ = (y₁ − y₀)/h holds the jump of the stiff
    components onto their slow manifold (a load switched on), the second's is a derivative.
    """

    def __init__(self, rho_inf: float, start_with_euler: int = 0):
        self.rho_inf = float(rho_inf)
        self.alpha = generalized_alpha(rho_inf)
        self.euler_steps = int(start_with_euler)    # backward-Euler steps still to take

    @property
    def start_with_euler(self) -> bool:
        """Whether the next step is backward Euler."""
        return self.euler_steps > 0

    def member(self):
        """The :class:`~rodfmu.core.generalized_alpha.AlphaCoefficients` of the next step."""
        return BACKWARD_EULER if self.start_with_euler else self.alpha

    def coefficients(self, dt: float) -> np.ndarray:
        """(c_rate [1/s], c_hist, a_m = 1 − α_m, a_k = 1 − α_f) of the next step of ``dt`` [s]."""
        return self.member().newton_coefficients(dt)

    @staticmethod
    def predict(y_n, yd_n, dt, out) -> None:
        """Newton's starting point ``y_n + dt ẏ_n`` into ``out``."""
        predict(y_n, yd_n, dt, out)

    @staticmethod
    def rates(y_new, y_n, yd_n, coef, out) -> None:
        """ẏ_{n+1} = c_rate (y_{n+1} − y_n) − c_hist ẏ_n into ``out`` (2-D arrays)."""
        new_rates(y_new, y_n, yd_n, coef[0], coef[1], out)

    def started(self) -> None:
        """A step was accepted: one backward-Euler step fewer to take."""
        self.euler_steps = max(0, self.euler_steps - 1)


class MidpointScheme:
    """The implicit midpoint rule for ``M ẏ + Φ(y) = 0`` (``Numerics(scheme="midpoint")``):

        M (y_{n+1} − y_n)/dt + Φ((y_n + y_{n+1})/2) = 0.

    It is a backward-Euler step of dt/2 to the midpoint y_m (the unknown of Newton, with
    backward Euler's coefficients at dt/2: no level-n history, no ẏ_n), then
    y_{n+1} = 2 y_m − y_n. The rod's energy is a quadratic form of the cell means of
    (κ, v, ω) and the box rows balance its rate exactly at any state, so every step gives
    E_{n+1} − E_n = dt · P(y_m) (P: power of loads, drag and ends) to the Newton tolerance:
    no energy is created or removed at any dt, whatever ρ∞ says (ρ∞ is not used).

    The algebraic unknowns (f, and ω without rotary inertia) carry no mass: the next step
    never reads them, and 2 y_m − y_n would carry any inconsistency of y_n (a start with
    f = 0, a load switched on) as an undamped ± alternation. They are the constraint forces
    (and rates) of the midpoint and are reported there, y_{n+1} := y_m (as values at
    t_{n+1} first order in dt; their means and ranges are not shifted). The rates are the
    step's secant, ẏ_{n+1} := (y_{n+1} − y_n)/dt, used only by the predictor and as outputs.
    """

    start_with_euler = False          # needs no ẏ_n: every step is the same
    euler_steps = 0

    def __init__(self, rotary_inertia: bool):
        # columns of the algebraic unknowns: f (9–11), and ω (6–8) without rotary inertia
        first = lay.FRC if rotary_inertia else lay.OMG
        self.algebraic = slice(first, lay.FRC + 3)

    @staticmethod
    def coefficients(dt: float) -> np.ndarray:
        """Backward Euler's (c_rate, c_hist, a_m, a_k) for the half step dt/2 [s] to y_m."""
        return BACKWARD_EULER.newton_coefficients(0.5 * dt)

    @staticmethod
    def predict(y_n, yd_n, dt, out) -> None:
        """Newton's starting point for the midpoint, ``y_n + (dt/2) ẏ_n``, into ``out``."""
        predict(y_n, yd_n, 0.5 * dt, out)

    def finish(self, y_m, y_n, yd_n, dt, y_out, yd_out) -> None:
        """From the midpoint ``y_m`` (copied, untouched) to y_{n+1} in ``y_out`` and
        ẏ_{n+1} = (y_{n+1} − y_n)/dt in ``yd_out``."""
        np.multiply(y_m, 2.0, out=y_out)
        y_out -= y_n
        y_out[:, self.algebraic] = y_m[:, self.algebraic]
        new_rates(y_out, y_n, yd_n, 1.0 / dt, 0.0, yd_out)

    def started(self) -> None:
        """Nothing changes from step to step."""


@dataclass(slots=True)
class StepResult:
    """What :meth:`Stepper.attempt` did. ``y``, ``yd`` are the stepper's work arrays
    (valid until its next attempt): the solution at ``t`` + ``dt`` when Newton converged.

    status: 'converged' (and accepted), 'error' (Newton converged, the local error test
    failed), or the Newton failure (:data:`rodfmu.core.newton.STATUS_TEXT`).
    iterations, update, residual: of Newton (scaled, see :mod:`rodfmu.core.newton`);
    error: the scaled local error norm (0 when not estimated; None when Newton failed);
    dt_next [s]: the controller's next step; external: the kick acted in the step.
    """
    accepted: bool
    status: str
    t: float
    dt: float
    y: np.ndarray
    yd: np.ndarray
    iterations: int
    update: float
    residual: float
    error: Optional[float]
    dt_next: float
    external: bool
    y_mid: Optional[np.ndarray] = None      # the midpoint scheme's y_m: loads and pose act there

    @property
    def newton_failed(self) -> bool:
        return self.status not in ("converged", "error")


class Stepper:
    """Generalized-α steps of one :class:`~rodfmu.model.Model`, its step-size
    controller (:class:`~rodfmu.controllers.StepController`) deciding acceptance.

    Work arrays (allocated once): ``y_new``/``yd_new`` (N+1, 12), ``hist`` (N, 12) the
    level-n part of the residual, ``fext_n``/``fext_new`` (N, 3) [N/m] the kick at both
    ends of the step, ``ab`` the banded Jacobian, ``ipiv``, ``res``, ``newton_out`` (3,).
    """

    def __init__(self, model, controller, start_with_euler: bool = False):
        self.model = model
        self.controller = controller
        num = model.scene.numerics
        self.midpoint = num.scheme == "midpoint"
        self.scheme = (MidpointScheme(model.scene.rotary_inertia) if self.midpoint
                       else TimeScheme(num.rho_inf, start_with_euler))
        self.newton_tol, self.max_newton = num.newton_tol, num.max_newton
        n = num.N
        shape = (n + 1, lay.NVAR)
        self.y_new = np.empty(shape)
        self.yd_new = np.empty(shape)
        self.hist = np.empty((n, lay.NVAR))
        self.fext_n = np.zeros((n, 3))
        self.fext_new = np.zeros((n, 3))
        self.ab = np.empty((lay.NVAR * (n + 1), band_width(KL, KU)))
        self.ipiv = np.empty(lay.NVAR * (n + 1), dtype=np.int64)
        self.res = np.empty(lay.NVAR * (n + 1))
        self.newton_out = np.zeros(3)
        # the simplified Newton's kept factorization (rodfmu.core.newton): its state array, the
        # point its Jacobian was taken at (a snapshot carries both) and the factors' extents
        self.newton_state = newton_state()
        # Numerics.newton 'auto': full Newton for the midpoint rule, whose exact energy balance
        # must hold to the tolerance over any number of steps (the simplified Newton's answers,
        # within 0.15 tol of full Newton's, let it drift by 1.7e-10 over 8000 steps)
        solver = num.newton if num.newton != "auto" else ("full" if self.midpoint else "simplified")
        self.full_newton = solver == "full"
        self.factor_restored = False         # a restore happened: rebuild before the next solve
        self.y_jac = np.zeros(shape)
        self.ext = np.zeros((lay.NVAR * (n + 1), 2), dtype=np.int64)
        self.y_mid = np.empty(shape) if self.midpoint else None
        self.support = SUPPORT_CODES.get(model.scene.end.kind, SUPPORT_NONE)
        self.in_step = support_method(model.scene) == "step"
        self.sup = (support_block(self.support, n + 1, strain_columns(model.flags))
                    if self.in_step else no_support(n + 1))
        # the conjugate rows' cell strains k̃_n [1/m] and their rates k̃̇_n [1/(m s)] (N, 3): the
        # cell variable their OC rows step (core/discretization.py); unread by the other rows
        self.conjugate = compatibility_rows(model.scene) == "conjugate"
        self.strains = np.zeros((n, 3))
        self.strain_rates = np.zeros((n, 3))
        self.strains_new = np.zeros((n, 3))       # of the last converged attempt
        self.support_J = np.empty((6, 3 * (n + 1)) if self.support != SUPPORT_NONE else (0, 0))
        self.support_info = np.zeros(2)
        self.support_error = 0.0                 # scaled pose error left after the last step
        self.cell_law_failed = False             # the last attempt ended on a buckled cell
        self.support_correction = 0.0            # ... and the one it removed
        self.dead = self._dead_block(n)
        self.pose = None              # the Pose the dead loads and a moving support read
        self.moved_support = None     # (q, r) of a moving far support after the last prepare

    def _dead_block(self, n):
        """The dead loads' block (core/dead_loads.py) of the model's scene (off: empty)."""
        scene = self.model.scene
        dead = dead_block(n + 1, scene.loads.dead)
        if scene.loads.dead:
            fl = dead[DB_FLOATS]
            fl[D_W:D_W + 3] = weight_density(scene)
            fl[D_P0:D_P0 + 3] = scene.loads.start_force
            fl[D_PL:D_PL + 3] = scene.loads.end_force
            fl[D_TURNS] = scene.start.kind != "clamped"
        return dead

    def follow_pose(self, pose) -> None:
        """Read the s = 0 section's quaternion from ``pose`` (:class:`~rodfmu.observers.Pose`)
        at the start of every step: the frames the dead loads are rebuilt from start there;
        and a moving far support's pose (Pose.moved_support)."""
        self.pose = pose

    @property
    def support_moves(self) -> bool:
        """Whether the far support moves with its end's motion (a sliding end with one)."""
        return self.holds_support and self.model.scene.end.motion is not None

    # --- one step ---------------------------------------------------------------------------
    def prepare(self, y, yd, t, dt) -> tuple:
        """Everything fixed during a step of ``dt`` [s] from (``y``, ``yd``) at ``t`` [s]: end
        values at t + dt, the kick at t and t + dt, the history, the predictor into ``y_new``.
        Returns (coefficients, external)."""
        m = self.model
        coef = self.scheme.coefficients(dt)
        if self.midpoint:
            # the rows hold at the midpoint: end values the mean of both ends' (so that
            # 2 y_m − y_n lands on the value at t + dt), the kick at t + dt/2 (both arrays,
            # so that the work's trapezoidal rule sees the force the step used)
            m.set_end_values(t + dt)
            late = m.bc_val.copy()
            m.set_end_values(t)
            m.bc_val += late
            m.bc_val *= 0.5
            external = m.applied_force(t + 0.5 * dt, self.fext_new)
            self.fext_n[:] = self.fext_new
        else:
            m.set_end_values(t + dt)
            external = m.applied_force(t, self.fext_n) | m.applied_force(t + dt, self.fext_new)
        if self.model.scene.loads.dead:
            external = self._dead_loads_at_level_n(y, dt)
        if self.support_moves:              # the support at t + dt: held there by the rows, or
            self.moved_support = self.pose.moved_support(t, dt)     # the projection after
            if self.in_step:
                fl = self.sup[B_FLOATS]
                fl[F_QS:F_QS + 4], fl[F_RS:F_RS + 3] = self.moved_support
        m.flags[lay.S_EXTERNAL] = external
        if self.midpoint:          # backward Euler's a_m = a_k = 0: no level-n history
            self.hist[:] = 0.0
        else:
            cell_history(y, yd, self.strain_rates, m.par, m.flags, self.fext_n, coef[2], coef[3],
                         self.hist)
            multiplier_history(self.hist, coef[3], self.sup)
            if self.conjugate:
                strain_history(self.strains, self.strain_rates, coef, self.hist)
        self.scheme.predict(y, yd, dt, self.y_new)
        return coef, external

    def _dead_loads_at_level_n(self, y, dt) -> bool:
        """Add the dead loads of ``y`` to ``fext_n``, and give the block what Newton rebuilds
        them from: the kick at t + dt, the end values without them, the step's start pose and
        dt. Returns True (the applied force acts)."""
        m, dead = self.model, self.dead
        fl = dead[DB_FLOATS]
        fl[D_Q0:D_Q0 + 4] = self.pose.q0
        fl[D_DT] = dt
        dead[DB_KICK][:] = self.fext_n
        dead_loads(y, y, m.par, m.flags, dead, self.fext_n, m.bc_idx, np.empty((0, 6)), False)
        dead[DB_KICK][:] = self.fext_new
        dead[DB_BC][:] = m.bc_val
        return True

    def solve(self, y, yd, coef) -> int:
        """Newton on the step's residual for ``y_new`` (in place, from its content): the one
        call of the core's Newton. Returns its status; ``newton_out`` holds (iterations,
        scaled update, scaled residual). The simplified Newton keeps its factorization in
        ``ab``, ``ipiv``, ``ext`` from call to call (described by ``newton_state`` and
        ``y_jac``): nothing else may write them."""
        m = self.model
        if self.factor_restored:             # marked here, not in restore: a snapshot taken
            restored_factor(self.newton_state)   # before the next step stays the restored one
            rebuild = not self.full_newton and self.newton_state[NS_FACTOR] == 2.0
            self.dead[DB_FLOATS][D_REPLAY] = 1.0 if rebuild else 0.0
            self.factor_restored = False
        if self.full_newton:
            return newton_solve(self.y_new, y, yd, self.hist, m.par, m.flags, self.fext_new,
                                coef, m.bc_idx, m.bc_val, m.rowscale, m.varscale,
                                self.newton_tol, self.max_newton, self.ab, self.ipiv, self.res,
                                self.newton_out, self.sup, self.dead)
        return simplified_newton_solve(
            self.y_new, y, yd, self.hist, m.par, m.flags, self.fext_new, coef, m.bc_idx,
            m.bc_val, m.rowscale, m.varscale, self.newton_tol, self.max_newton, self.ab,
            self.ipiv, self.ext, self.res, self.newton_out, self.newton_state, self.y_jac,
            self.sup, self.dead)

    def attempt(self, y, yd, t, dt) -> StepResult:
        """Try one step of ``dt`` [s] from (``y``, ``yd``) at ``t`` [s]; nothing is committed."""
        coef, external = self.prepare(y, yd, t, dt)
        status = self.solve(y, yd, coef)
        its, upd, res = self.newton_out
        # the evidence a failure message may name a cell's buckling by: Newton stopped at a
        # state where a cell's law has no stable root (docs/supports.md)
        self.cell_law_failed = self.conjugate and bool(np.isfinite(self.y_new).all()) and not \
            stable_cell_strains(self.y_new, self.model.par, self.model.flags, self.strains_new)
        if status == CONVERGED and self.cell_law_failed:
            status = -1                   # Newton's answer has a cell past its buckling load
        if status != CONVERGED:
            _, dt_next = self.controller.adapt_step_size(dt, None)
            text = CELL_LAW_FAILED if status == -1 else STATUS_TEXT[status]
            return StepResult(False, text, t, dt, self.y_new, self.yd_new,
                              int(its), upd, res, None, dt_next, external)
        if self.in_step:        # the pose error Newton left (the rows saw the last iterate)
            self.support_error = self._pose_error(y, coef)
        if self.midpoint:       # Newton solved for y_m; the constant controller accepts
            self.y_mid[:] = self.y_new
            self.scheme.finish(self.y_mid, y, yd, dt, self.y_new, self.yd_new)
            _, dt_next = self.controller.adapt_step_size(dt, 0.0)
            return StepResult(True, "converged", t, dt, self.y_new, self.yd_new, int(its), upd,
                              res, 0.0, dt_next, external, self.y_mid)
        self.scheme.rates(self.y_new, y, yd, coef, self.yd_new)
        err = self.controller.error_norm(yd, self.yd_new, self.y_new, dt)
        accepted, dt_next = self.controller.adapt_step_size(dt, err)
        if not accepted:
            forget_factor(self.newton_state)      # the retry is another problem
        return StepResult(accepted, "converged" if accepted else "error", t, dt, self.y_new,
                          self.yd_new, int(its), upd, res, err, dt_next, external)

    def solve_from(self, y, yd, t, dt):
        """Newton for one step of ``dt`` [s] from (``y``, ``yd``) at ``t`` [s] into ``y_new``
        and its rates into ``yd_new``, with no error test and nothing booked (the step map of
        :mod:`rodfmu.orbits`). Returns (the step's coefficients, None) or (coefficients, the
        text of Newton's failure)."""
        coef, _ = self.prepare(y, yd, t, dt)
        status = self.solve(y, yd, coef)
        if status != CONVERGED:
            return coef, (f"{STATUS_TEXT[status]} (scaled residual "
                          f"{self.newton_out[2]:.3g})")
        self.scheme.rates(self.y_new, y, yd, coef, self.yd_new)
        return coef, None

    def step_rows(self):
        """The step's residual and its exact tangent as vectors and matrices
        (:class:`rodfmu.step_tangent.StepRows`), for this stepper's model."""
        from .step_tangent import StepRows
        return StepRows(self.model)

    def start_strains(self, y, yd) -> None:
        """The conjugate rows' k̃ and k̃̇ of a start from (``y``, ``yd``): k̃̇ = K_κ κ̄̇ + K_f f̄̇
        (a start from unknown rates takes backward-Euler steps, which do not read it)."""
        if not self.conjugate:
            return
        m = self.model
        self.strains[:] = m.cell_strains(y)
        n = self.strains.shape[0]
        Kk, Kf = np.empty((n, 3, 3)), np.empty((n, 3, 3))
        cell_strain_jacobians(y, m.par, m.flags, Kk, Kf)
        kd = 0.5 * (yd[1:, lay.KAP:lay.KAP + 3] + yd[:-1, lay.KAP:lay.KAP + 3])
        fd = 0.5 * (yd[1:, lay.FRC:lay.FRC + 3] + yd[:-1, lay.FRC:lay.FRC + 3])
        self.strain_rates[:] = (np.einsum("jab,jb->ja", Kk, kd)
                                + np.einsum("jab,jb->ja", Kf, fd))

    def accepted(self, y_n, yd_n, dt) -> None:
        """Book an accepted step (from ``y_n``, ``yd_n``) with the controller and the scheme."""
        if self.conjugate:             # k̃_{n+1} (attempt's) and k̃̇_{n+1}, the step's coefficients
            coef = self.scheme.coefficients(dt)
            self.strain_rates *= -coef[1]
            self.strain_rates += coef[0] * (self.strains_new - self.strains)
            self.strains[:] = self.strains_new
        self.controller.accepted(y_n, self.y_new, dt, self.scheme.start_with_euler)
        self.scheme.started()
        if self.in_step:
            commit_multipliers(self.sup)

    # --- supports -----------------------------------------------------------------------------
    @property
    def holds_support(self) -> bool:
        return self.support != SUPPORT_NONE

    @property
    def projects(self) -> bool:
        """Whether the far support is held by the projection after each step."""
        return self.holds_support and not self.in_step

    def hold_in_step(self, pose) -> None:
        """Give the in-step support rows their poses: the s = 0 section (fixed: a clamped
        start) and the far support, from ``pose`` (:class:`~rodfmu.observers.Pose`)."""
        if not self.in_step:
            return
        fl, m = self.sup[B_FLOATS], self.model
        fl[F_Q0:F_Q0 + 4], fl[F_R0:F_R0 + 3] = pose.q0, pose.r0
        fl[F_QS:F_QS + 4], fl[F_RS:F_RS + 3] = pose.q_far, pose.r_far
        fl[F_DS], fl[F_L], fl[F_T] = m.ds, m.scene.rod.L, m.scene.rod.time_scale
        fl[F_EI] = m.stiffness[0]
        fl[F_W:F_W + 3] = m.stiffness[0] / m.stiffness     # the energy metric, EI B⁻¹
        fl[F_EXTRAP] = 1.0 if self.midpoint else 0.0     # rows at y_{n+1} = 2 y_m − y_n
        fl[F_CONJUGATE] = 1.0 if self.conjugate else 0.0

    def support_work(self, y_n, y_new, dt) -> float:
        """Work [J] the in-step support multipliers did over the accepted step from ``y_n``
        to ``y_new`` of ``dt`` [s] (0 unless held in the step)."""
        if not self.in_step or self.conjugate:
            # the conjugate rows keep the pose and the energy together: the multipliers only
            # remove the time integrator's error, and their work is part of E_balance's O(dt²)
            return 0.0
        return float(multiplier_work(y_n, y_new, dt, self.sup))

    def _pose_error(self, y_n, coef) -> float:
        """Scaled far pose error of the solution in ``y_new`` (rebuilt once more)."""
        m = self.model
        support_residual(self.y_new, y_n, m.par, m.flags, coef, self.sup, self.res, False)
        return float(self.sup[B_FLOATS][F_ERROR])

    def hold_supports(self, y, pose, energy: bool = False) -> float:
        """Project ``y``'s κ (in place) onto the far support's pose constraints; rebuilds
        ``pose``'s frames and centerline. Returns the strain energy [J] the projection
        changed when ``energy`` (else 0): an O(ds²) discretization effect, booked as
        W_supports so that E_balance stays a check of the time integration. The rates are
        left alone: projecting them too (J κ̇ = 0), or recomputing them from the projected
        state, was measured to spoil the energy balance's convergence in dt."""
        m = self.model
        before = strain_energy(y, m.ds, m.stiffness) if energy else 0.0
        self.support_error = project_onto_support(
            y, m.par, m.flags, pose.q0, pose.r0, pose.q_far, pose.r_far, self.support,
            SUPPORT_TOL, SUPPORT_MAX_ITER, pose.quats, pose.centerline, self.support_J,
            self.support_info)
        self.support_correction = float(self.support_info[0])
        pose.fresh = True
        return strain_energy(y, m.ds, m.stiffness) - before if energy else 0.0

    # --- state ----------------------------------------------------------------------------------
    def state(self) -> dict:
        return {"euler_steps": self.scheme.euler_steps,
                "support_error": self.support_error,
                "support_correction": self.support_correction,
                "support_mu": self.sup[B_MU].copy(), "support_t": self.sup[B_TN].copy(),
                "strains": self.strains.copy(), "strain_rates": self.strain_rates.copy(),
                "newton": self.newton_state, "y_jac": self.y_jac,
                "dead_jac": self.dead[DB_JAC].copy()}

    def restore(self, st: dict) -> None:
        if not self.midpoint:
            self.scheme.euler_steps = int(st["euler_steps"])
        self.support_error = st["support_error"]
        self.support_correction = st["support_correction"]
        self.sup[B_MU][:] = st["support_mu"]
        self.sup[B_TN][:] = st["support_t"]
        self.strains[:], self.strain_rates[:] = st["strains"], st["strain_rates"]
        self.newton_state[:], self.y_jac[:] = st["newton"], st["y_jac"]
        self.dead[DB_JAC][:] = st["dead_jac"]     # the dead loads' images of that Jacobian
        self.factor_restored = True               # rebuilt from y_jac: replays bit for bit


CELL_LAW_FAILED = ("a cell of the conjugate rows is past its buckling load at Newton's answer "
                   "(its cell law has no stable root there)")


def failure_text(result: StepResult) -> str:
    """Which test failed in ``result``, with its numbers (for :class:`SolverError`)."""
    if result.status == "error":
        return (f"the local error test failed (scaled error {result.error:.3g} > 1): "
                "numerics.rtol/atol cannot be met")
    return (f"Newton failed: {result.status} (scaled residual {result.residual:.3g}, scaled "
            f"update {result.update:.3g} after {result.iterations} iterations)")

