"""The one front door to the solver: a :class:`Simulation` steps a :class:`~rodfmu.scene.Scene`.

The Python API, the CLI and the FMU slave all talk to this class and to
nothing below it. It packs the scene into arrays once, keeps the state and the
counters, and calls the numba core (``rodfmu.core``) once per step.
"""
from __future__ import annotations

import copy
import math
from typing import Optional

import numpy as np

from .core import layout as lay
from .core.diagnostics import end_loads, end_power, energies, follower_moment, load_powers
from .core.discretization import KL, KU, NBC, cell_history
from .core.banded import band_width
from .controllers import ConstantStep, PIController
from .core.generalized_alpha import (BACKWARD_EULER, generalized_alpha, local_error_norm, new_rates,
                                     predict)
from .core.kinematics import advance_pose, reconstruct
from .core.supports import (SUPPORT_CLAMP, SUPPORT_NONE, SUPPORT_PIN, SUPPORT_SLIDE,
                            project_onto_support, strain_energy)
from .core.newton import CONVERGED, STATUS_TEXT, newton_solve
from .scene import Scene

from .ends import END_COMPONENTS as _END_COMPONENTS, SUPPORT_CODES as _SUPPORT_CODES
SUPPORT_TOL = 1e-13          # scaled pose error (position/L, angle) the projection leaves
SUPPORT_MAX_ITER = 8         # Gauss–Newton iterations of one projection
_DRAG_CODES = {"none": lay.DRAG_NONE, "morison": lay.DRAG_MORISON, "linear": lay.DRAG_LINEAR}


class SolverError(RuntimeError):
    """Newton failed even at the smallest allowed step. The message says what to change."""

    def __init__(self, message, t, residual, status):
        super().__init__(message)
        self.t = t
        self.residual = residual
        self.status = status


# --- budgets (in the spirit of CVODE's mxstep): every call of advance_to/run is bounded ---------
MAX_STEPS_PER_CALL = 1_000_000      # internal steps one advance_to/run may take (max_steps=)
MAX_WORK_PER_CALL = 1e10            # steps × (N + 1) nodes one call may take
MAX_RECORD_BYTES = 2 ** 30          # memory the recorded samples of one Simulation may hold
_SAMPLE_OVERHEAD = 112              # bytes of a numpy array object around a recorded value


class BudgetError(SolverError):
    """A call would exceed (or did exceed) its step, work or recording budget; the message
    gives the numbers and what to change. Raised before any step when the estimate is over
    budget, else at a step boundary: the state is that of the last accepted step."""

    def __init__(self, message, t):
        super().__init__(message, t=t, residual=math.nan, status="budget")


class Interrupted(RuntimeError):
    """:meth:`Simulation.request_stop` was called (a signal, a timeout): the run stopped at
    a step boundary, so the state is that of the last accepted step at time ``t``."""

    def __init__(self, message, t):
        super().__init__(message)
        self.t = t


def sample_bytes(scene: Scene) -> int:
    """Bytes one recorded sample of ``scene`` holds, from the outputs it asks for (an
    estimate for :func:`work_estimate` before a Simulation exists)."""
    o, nodes = scene.outputs, scene.numerics.N + 1
    sizes = [1, 1, 1]                                    # t, newton_iterations, step_rejections
    sizes += [1] * 10 if o.energies else []
    sizes += [1] if o.omega3_mid else []
    sizes += [3] if o.kinematics else []
    sizes += [3] * 4 if o.end_loads else []
    sizes += [3] if o.follower_moment else []
    sizes += [3 * nodes, 4 * nodes] if o.shape else []
    sizes += [12 * nodes] if o.state else []
    return sum(8 * n + _SAMPLE_OVERHEAD for n in sizes)


def work_estimate(scene: Scene, t0: float, t1: float, dt: Optional[float] = None,
                  max_steps: Optional[int] = None,
                  bytes_per_sample: Optional[float] = None) -> dict:
    """Steps, node-steps and recording bytes to go from ``t0`` to ``t1`` [s] with steps of
    ``dt`` (default ``numerics.dt``); raises :class:`BudgetError` if over budget.

    The one rule for ``Simulation.advance_to``/``run``, ``rodfmu run`` and ``rodfmu validate``.
    """
    dt = scene.numerics.dt if dt is None else dt
    if bytes_per_sample is None:
        bytes_per_sample = sample_bytes(scene)
    limit = MAX_STEPS_PER_CALL if max_steps is None else max_steps
    span = max(0.0, t1 - t0)
    steps = span / dt if span > 0 else 0.0
    nodes = scene.numerics.N + 1
    work = steps * nodes
    samples = steps / scene.outputs.every
    est = {"steps": steps, "work": work, "record_bytes": samples * bytes_per_sample}
    where = (f"going from t = {t0:.6g} s to t = {t1:.6g} s with steps of {dt:.3g} s needs "
             f"{steps:.3g} steps")
    if steps > limit:
        raise BudgetError(f"{where}, more than the budget of one call, max_steps = {limit:.6g} "
                          "(rodfmu.simulation.MAX_STEPS_PER_CALL): shorten t_end, lengthen "
                          "numerics.dt, or pass max_steps= to advance_to/run", t=t0)
    if max_steps is None and work > MAX_WORK_PER_CALL:
        raise BudgetError(f"{where} × {nodes} nodes = {work:.3g} node-steps, more than the "
                          f"budget of one call, {MAX_WORK_PER_CALL:.3g} "
                          "(rodfmu.simulation.MAX_WORK_PER_CALL): shorten t_end, lower "
                          "numerics.N, or pass max_steps= to advance_to/run", t=t0)
    if est["record_bytes"] > MAX_RECORD_BYTES:
        raise BudgetError(f"{where}; recording every {scene.outputs.every} steps would hold "
                          f"{est['record_bytes'] / 2 ** 20:.4g} MiB of samples, more than "
                          f"{MAX_RECORD_BYTES / 2 ** 20:.4g} MiB "
                          "(rodfmu.simulation.MAX_RECORD_BYTES): raise outputs.every or turn "
                          "outputs off (outputs.shape is the large one)", t=t0)
    return est


def _finite_time(name: str, value) -> float:
    """A time [s] argument as a finite float, or a ValueError naming it."""
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number [s], got {value!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite [s], got {value!r}")
    return value


def compatibility_rows(scene: Scene) -> str:
    """'box' or 'geometric': the compatibility rows ``scene`` runs with (Numerics.compatibility)."""
    rows = scene.numerics.compatibility
    if rows == "auto":
        held = scene.end.kind in _SUPPORT_CODES
        rows = "geometric" if held and scene.numerics.controller == "pi" else "box"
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
    flags[lay.S_COMPAT] = compatibility_rows(scene) == "geometric"
    if fluid.drag == "morison":
        par[lay.P_DRAG_N] = 0.5 * fluid.rho_f * rod.d * fluid.C_n
        par[lay.P_DRAG_T] = 0.5 * fluid.rho_f * rod.d * math.pi * fluid.C_t
    elif fluid.drag == "linear":
        par[lay.P_DRAG_N] = fluid.c_n
        par[lay.P_DRAG_T] = fluid.c_t
    return par, flags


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


class Simulation:
    """Time integration of one scene.

    Parameters
    ----------
    scene : Scene
    state : array (N+1, 12), optional
        Initial (κ, v, ω, f) per node, body frame. Default: straight rod at rest.
    rates : array (N+1, 12), optional
        Initial time derivatives. Default: zero for the straight rod (exact);
        for a given ``state`` without rates, the first step is backward Euler.
    t0 : float
        Initial time [s].
    far_support : (position (3,) [m], quaternion (4,)), optional
        Pose of the s = L support relative to the s = 0 support (in its frame). Default:
        where ``state`` puts the far end. A clamped, pinned or sliding end at s = L is held
        there at position level (see :mod:`rodfmu.core.supports`).

    Counters: ``n_steps`` (accepted steps, halved ones included),
    ``n_newton`` (Newton iterations), ``n_rejected`` (steps cut in half).
    """

    def __init__(self, scene: Scene, state: Optional[np.ndarray] = None,
                 rates: Optional[np.ndarray] = None, t0: float = 0.0, far_support=None):
        if not isinstance(scene, Scene):
            raise ValueError(f"scene must be a rodfmu.Scene, got {type(scene).__name__}")
        held = {"clamped", "pinned", "driven"}
        if state is None and scene.start.kind in held and scene.end.kind in held:
            raise ValueError(
                f"a straight inextensible rod between a {scene.start.kind} and a {scene.end.kind} "
                "end is taut (its tension is indeterminate and the Jacobian singular): start from a "
                "base state (rodfmu.base_state.base_state(...).state) or use a 'sliding' end")
        self.scene = scene
        num = scene.numerics
        n = num.N
        shape = (n + 1, lay.NVAR)
        self.y = self._checked_array("state", state, shape)
        self.yd = self._checked_array("rates", rates, shape)
        self._start_with_euler = state is not None and rates is None
        self.t = float(t0)
        self._alpha = generalized_alpha(num.rho_inf)
        self._par, self._flags = pack_parameters(scene)
        self._varscale, self._rowscale = characteristic_scales(scene)
        self._bc_idx = np.array([_END_COMPONENTS[scene.start.kind],
                                 _END_COMPONENTS[scene.end.kind]], dtype=np.int64)
        self._bc_val = np.zeros((2, NBC))
        self._s_mid = (np.arange(n) + 0.5) * self._par[lay.P_DS]
        # work arrays, allocated once
        self._y1 = np.empty(shape)
        self._yd1 = np.empty(shape)
        self._yd_prev = np.empty(shape)           # rates one step back (error estimate)
        self._dt_prev = None                      # set once two steps of rates are the integrator's
        self._rates_trusted = False               # given or zero initial rates may not fit the loads
        if num.controller == "pi":
            self._controller = PIController(num.rtol, num.atol, num.dt,
                                            num.dt_max if num.dt_max > 0 else math.inf)
        else:
            self._controller = ConstantStep(num.dt)
        self._dt_next = self._controller.initial()
        self._error_columns = 9 if scene.rotary_inertia else 6   # κ, v (, ω): the differential unknowns
        self._hist = np.empty((n, lay.NVAR))
        self._fext_a = np.zeros((n, 3))
        self._fext_b = np.zeros((n, 3))
        self._ab = np.empty((lay.NVAR * (n + 1), band_width(KL, KU)))
        self._ipiv = np.empty(lay.NVAR * (n + 1), dtype=np.int64)
        self._res = np.empty(lay.NVAR * (n + 1))
        self._newton_out = np.zeros(3)
        self._pow_a = np.zeros(3)
        self._pow_b = np.zeros(3)
        # pose of the s = 0 section; origin midway between the ends of the initial shape
        self._q0 = np.array([1.0, 0.0, 0.0, 0.0])
        self._r0 = np.zeros(3)
        self._quats = np.empty((n + 1, 4))
        self._centerline = np.empty((n + 1, 3))
        reconstruct(self.y, self._par[lay.P_DS], self._q0, self._r0, self._quats, self._centerline)
        r_far, q_far = self._centerline[-1].copy(), self._quats[-1].copy()
        if far_support is not None:
            r_far = self._checked_array("far_support position", far_support[0], (3,))
            q_far = self._checked_array("far_support quaternion", far_support[1], (4,))
            q_far /= np.linalg.norm(q_far)
        self._r0[:] = -0.5 * r_far                 # origin midway between the supports
        self._support = _SUPPORT_CODES.get(scene.end.kind, SUPPORT_NONE)
        self._q_far = q_far
        self._r_far = r_far + self._r0
        self._stiff = self._par[[lay.P_EI1, lay.P_EI2, lay.P_GJ]].copy()
        self._support_J = np.empty((6, 3 * (n + 1)) if self._support != SUPPORT_NONE else (0, 0))
        self.support_error = 0.0                 # scaled pose error left by the last projection
        self.support_correction = 0.0            # ... and the one it removed
        self._support_info = np.zeros(2)
        if self._support != SUPPORT_NONE:
            self._hold_supports(self.y)
        self._kinematics_fresh = False
        self._tracks_pose = scene.start.kind != "clamped"
        self._ends_do_work = "driven" in (scene.start.kind, scene.end.kind) or scene.loads.P_tip != 0
        # bookkeeping
        self.n_steps = 0
        self.n_newton = 0
        self.n_rejected = 0
        self.work = {"W_follower": 0.0, "W_drag": 0.0, "W_applied": 0.0, "W_ends": 0.0,
                     "W_supports": 0.0}          # see _hold_supports
        self._records: dict[str, list] = {}
        self._steps_since_record = 0
        self._energy0 = None
        if scene.outputs.energies:
            self._energy0 = self._energy_total()
        self.record()

    # --- public API --------------------------------------------------------------------------
    @property
    def follower_force(self) -> float:
        """Follower force density F [N/m] used by the next step."""
        return float(self._par[lay.P_FOLLOW])

    def set_follower_force(self, F: float) -> None:
        """Change F [N/m] between steps (piecewise constant in time; a host may modulate it)."""
        F = float(F)
        if not math.isfinite(F):
            raise ValueError(f"F must be finite [N/m], got {F!r}")
        self._par[lay.P_FOLLOW] = F
        self._flags[lay.S_FOLLOW] = F != 0.0

    def set_tip_force(self, P: float) -> None:
        """Change P_tip [N] between steps: the force −P a3 on a free or sliding end s = L."""
        P = float(P)
        if not math.isfinite(P):
            raise ValueError(f"P_tip must be finite [N], got {P!r}")
        if P != 0.0 and self.scene.end.kind not in ("free", "sliding"):
            raise ValueError(f"P_tip needs a 'free' or 'sliding' end at s = L, got {self.scene.end.kind!r}")
        self.scene = self.scene.replace(loads=self.scene.loads.__class__(F=self.scene.loads.F,
                                                                          P_tip=P))
        self._ends_do_work = ("driven" in (self.scene.start.kind, self.scene.end.kind)
                              or self.scene.end.kind in ("free", "sliding"))

    def step(self, dt: Optional[float] = None) -> None:
        """Advance by one step [s]: ``dt`` (default ``numerics.dt``) for the constant
        controller; for 'pi' the controller's next step, at most ``dt``.

        1. Loads are those set now (F is constant over the step).
        2. The step is tried; if Newton fails (or, for 'pi', the error test fails)
           it is retried shorter (``n_rejected`` counts the retries), down to
           ``numerics.dt · numerics.min_dt_ratio``.
        3. Below that floor a :class:`SolverError` is raised; the state is left at
           the last accepted step, so nothing computed is lost.
        4. On success ``t``, the state, the work integrals and the counters advance,
           and outputs are recorded every ``outputs.every`` steps.
        """
        if dt is not None:
            dt = _finite_time("dt", dt)
            if not dt > 0.0:
                raise ValueError(f"dt must be > 0 [s], got {dt!r}")
            if self.t + dt == self.t:
                raise ValueError(f"dt = {dt!r} s is below the resolution of t = {self.t!r} s")
        floor = self.scene.numerics.dt * self.scene.numerics.min_dt_ratio
        if self._controller.adaptive:
            self._advance_adaptive(self._dt_next if dt is None else min(float(dt), self._dt_next),
                                   floor)
        else:
            self._advance(self.scene.numerics.dt if dt is None else float(dt), floor)
        self._steps_since_record += 1
        if self._steps_since_record >= self.scene.outputs.every:
            self.record()

    def advance_to(self, t: float, progress: bool = False,
                   max_steps: Optional[int] = None) -> None:
        """Step until time ``t`` [s]; the last step is shortened to land on ``t`` exactly.

        Bounded: before the first step the number of steps is estimated and a call over
        budget (``max_steps``, default :data:`MAX_STEPS_PER_CALL`; node-steps
        :data:`MAX_WORK_PER_CALL`; recorded bytes :data:`MAX_RECORD_BYTES`) is refused with
        the numbers (:class:`BudgetError`); a call whose steps shrink (halving, the 'pi'
        controller) stops with :class:`BudgetError` once it has taken ``max_steps``.
        After :meth:`request_stop` it stops at the next step boundary (:class:`Interrupted`).
        """
        t = _finite_time("t", t)
        if max_steps is not None and (isinstance(max_steps, bool) or not max_steps >= 1):
            raise ValueError(f"max_steps must be >= 1, got {max_steps!r}")
        dt = self.scene.numerics.dt if not self._controller.adaptive else self._dt_next
        work_estimate(self.scene, self.t, t, dt, max_steps, self._sample_bytes())
        limit = MAX_STEPS_PER_CALL if max_steps is None else max_steps
        first = self.n_steps
        n_left = max(0, math.ceil((t - self.t) / dt - 1e-9))
        bar = None
        if progress:
            from tqdm import tqdm
            bar = tqdm(total=n_left, unit="step", desc=f"t -> {t:g} s")
        while self.t < t - 1e-12 * max(1.0, abs(t)):
            if getattr(self, "_stop_requested", False):
                self._stop_requested = False
                raise Interrupted(f"stopped on request at t = {self.t:.9g} s "
                                  "(the last accepted step)", t=self.t)
            if self.n_steps - first >= limit:
                raise BudgetError(f"advance_to(t = {t:.9g} s) took {limit} steps (max_steps) "
                                  f"and is only at t = {self.t:.9g} s: the steps shrank "
                                  "(halving or the 'pi' controller); pass a larger max_steps "
                                  "or change the scene", t=self.t)
            self.step(min(self.scene.numerics.dt if not self._controller.adaptive
                          else self._dt_next, t - self.t))
            if bar is not None:
                bar.update(1)
                bar.set_postfix(t=f"{self.t:.4g}", newton=self.n_newton, cuts=self.n_rejected,
                                refresh=False)
        if bar is not None:
            bar.close()

    def run(self, progress: bool = False, max_steps: Optional[int] = None) -> dict:
        """Integrate to ``scene.t_end``; returns :attr:`results` (budget: :meth:`advance_to`)."""
        self.advance_to(self.scene.t_end, progress=progress, max_steps=max_steps)
        return self.results

    def request_stop(self) -> None:
        """Ask a running :meth:`advance_to` to stop at the next step boundary (safe from a
        signal handler or another thread); it raises :class:`Interrupted`."""
        self._stop_requested = True

    def outputs(self) -> dict:
        """Current values of the outputs the scene asks for (a dict of floats and arrays)."""
        sc = self.scene.outputs
        out: dict = {"t": self.t, "newton_iterations": self.n_newton,
                     "step_rejections": self.n_rejected}
        if sc.energies:
            e = np.empty(4)
            energies(self.y, self._par, self._flags, e)
            out.update(E_bend=e[0], E_twist=e[1], E_strain=e[0] + e[1], E_kin=e[2] + e[3],
                       E_kin_rot=e[3], **self.work)
            out["E_balance"] = (e.sum() - self._energy0 - sum(self.work.values()))
        if sc.omega3_mid:
            out["omega3_mid"] = self._at_mid_span(self.y[:, lay.OMG + 2])
        if sc.kinematics:
            self._update_kinematics()
            out["r_mid"] = np.array([self._at_mid_span(self._centerline[:, i]) for i in range(3)])
        if sc.end_loads:
            loads = np.empty((4, 3))
            end_loads(self.y, self._par, self._quats[0], self._quats[-1], loads)
            out.update(F0=loads[0], M0=loads[1], FL=loads[2], ML=loads[3])
        if sc.follower_moment:
            mf = np.empty(3)
            follower_moment(self._quats, self._centerline, self._par, mf)
            out["Mf"] = mf
        if sc.shape:
            out["centerline"] = self._centerline.copy()
            out["quaternions"] = self._quats.copy()
        if sc.state:
            out["state"] = self.y.copy()
        return out

    def record(self) -> None:
        """Append the current outputs to :attr:`results` (at most :data:`MAX_RECORD_BYTES`)."""
        row = {key: np.copy(value) for key, value in self.outputs().items()}
        size = sum(v.nbytes + _SAMPLE_OVERHEAD for v in row.values())
        held = getattr(self, "_record_bytes", 0)
        if held + size > MAX_RECORD_BYTES:
            raise BudgetError(f"recording stopped at t = {self.t:.9g} s: the samples would hold "
                              f"more than {MAX_RECORD_BYTES / 2 ** 20:.4g} MiB "
                              "(rodfmu.simulation.MAX_RECORD_BYTES); raise outputs.every or "
                              "turn outputs off", t=self.t)
        for key, value in row.items():
            self._records.setdefault(key, []).append(value)
        self._record_bytes = held + size
        self._steps_since_record = 0

    def _sample_bytes(self) -> int:
        """Bytes one recorded sample holds (from the last sample)."""
        return sum(np.asarray(v[-1]).nbytes + _SAMPLE_OVERHEAD
                   for v in self._records.values() if v)

    @property
    def results(self) -> dict:
        """Recorded outputs as numpy arrays, one row per sample."""
        return {k: np.array(v) for k, v in self._records.items()}

    def centerline(self) -> np.ndarray:
        """Centerline positions (N+1, 3) [m], global frame, at the current time."""
        self._update_kinematics()
        return self._centerline.copy()

    def frames(self) -> np.ndarray:
        """Section orientations as quaternions (N+1, 4), body to global."""
        self._update_kinematics()
        return self._quats.copy()

    def get_state(self) -> dict:
        """Everything that determines the future: a deep copy (for rollback and FMU states)."""
        keep = ("y", "yd", "t", "_start_with_euler", "_q0", "_r0", "n_steps", "n_newton",
                "n_rejected", "work", "_records", "_steps_since_record", "_energy0",
                "_yd_prev", "_dt_prev", "_dt_next", "_controller", "_rates_trusted")
        st = {k: copy.deepcopy(getattr(self, k)) for k in keep}
        st["par"] = self._par.copy()
        st["flags"] = self._flags.copy()
        return st

    def set_state(self, st: dict) -> None:
        """Restore a :meth:`get_state` snapshot (copied, so the snapshot stays reusable).

        Checked first (:func:`rodfmu.snapshot_io.check_simulation_state`: known fields,
        shapes for this N, finiteness, the packed parameters of this scene); a snapshot that
        does not fit raises :class:`rodfmu.snapshot_io.StateError` and changes nothing.
        """
        from .snapshot_io import check_simulation_state
        st = check_simulation_state(self, st)
        for k, v in st.items():
            if k == "par":
                self._par[:] = v
            elif k == "flags":
                self._flags[:] = v
            else:
                setattr(self, k, copy.deepcopy(v))
        self._kinematics_fresh = False
        self._record_bytes = sum(np.asarray(r).nbytes + _SAMPLE_OVERHEAD
                                 for rows in self._records.values() for r in rows)

    def save(self, path, xdmf: Optional[bool] = None) -> None:
        """Write results, final state and scene to HDF5 atomically (temp file + rename).

        When the shape is recorded (``outputs.shape``; ``xdmf=None``) or ``xdmf=True``, an XDMF
        sidecar ``<path>.xmf`` for ParaView/VisIt is written too (:mod:`rodfmu.viz.xdmf`).
        """
        from .io import save_simulation
        save_simulation(self, path)
        if xdmf or (xdmf is None and self.scene.outputs.shape):
            from .viz.xdmf import write_xdmf
            write_xdmf(path)

    # --- the work of one step --------------------------------------------------------------
    def _advance(self, dt, floor):
        """Constant steps: a failed step becomes two half steps (recursively)."""
        if self._attempt(dt)[0]:
            return
        if 0.5 * dt < floor:
            raise self._failure_error(dt, floor)
        self.n_rejected += 1
        self._advance(0.5 * dt, floor)
        self._advance(0.5 * dt, floor)

    def _advance_adaptive(self, h, floor):
        """One accepted step of the PI controller; ``h`` shorter than its proposal only to land on a time."""
        clipped = h < self._dt_next
        accepted, h_next = self._attempt(h)
        while not accepted:
            self.n_rejected += 1
            if h_next < floor:
                raise self._failure_error(h, floor)
            h = h_next
            accepted, h_next = self._attempt(h)
        if not clipped or h_next < self._dt_next:
            self._dt_next = h_next

    def _failure_error(self, dt, floor):
        status, t1, err = self._failure
        it, upd, res = self._newton_out
        if status == "error":
            what = (f"the local error test failed (scaled error {err:.3g} > 1): numerics.rtol/atol "
                    f"cannot be met")
        else:
            what = (f"{STATUS_TEXT[status]} (scaled residual {res:.3g}, scaled update {upd:.3g} "
                    f"after {int(it)} iterations)")
        return SolverError(
            f"Newton failed at t = {t1:.6g} s: {what} with the step already cut to {dt:.3g} s "
            f"(floor {floor:.3g} s). Try a smaller numerics.dt, a larger numerics.N, a smaller "
            f"numerics.rho_inf (more numerical damping) or a smaller load.",
            t=t1, residual=res, status=status)

    def _attempt(self, dt):
        """Try one step of ``dt``; commit it if accepted. Returns (accepted, proposed next step)."""
        t1 = self.t + dt
        alpha = BACKWARD_EULER if self._start_with_euler else self._alpha
        coef = alpha.newton_coefficients(dt)
        self._set_end_values(t1)
        external = self._applied_force(self.t, self._fext_a) | self._applied_force(t1, self._fext_b)
        self._flags[lay.S_EXTERNAL] = external
        cell_history(self.y, self.yd, self._par, self._flags, self._fext_a, coef[2], coef[3],
                     self._hist)
        predict(self.y, self.yd, dt, self._y1)
        status = newton_solve(self._y1, self.y, self.yd, self._hist, self._par, self._flags,
                              self._fext_b, coef, self._bc_idx, self._bc_val, self._rowscale,
                              self._varscale, self.scene.numerics.newton_tol,
                              self.scene.numerics.max_newton, self._ab, self._ipiv, self._res,
                              self._newton_out)
        self.n_newton += int(self._newton_out[0])
        if status != CONVERGED:
            self._failure = (status, t1, None)
            return self._controller.adapt_step_size(dt, None)
        new_rates(self._y1, self.y, self.yd, coef[0], coef[1], self._yd1)
        err = 0.0
        if self._controller.adaptive and self._dt_prev is not None:
            c = self._controller
            err = local_error_norm(self._yd_prev, self.yd, self._yd1, self._dt_prev, dt, self._y1,
                                   self._varscale, c.rtol, c.atol, self._error_columns)
        accepted, h_next = self._controller.adapt_step_size(dt, err)
        if not accepted:
            self._failure = ("error", t1, err)
            return False, h_next
        if self.scene.outputs.energies:
            self._accumulate_work(dt, external)
        if self._tracks_pose:
            advance_pose(self._q0, self._r0, self.y[0, lay.VEL:lay.VEL + 3],
                         self.y[0, lay.OMG:lay.OMG + 3], self._y1[0, lay.VEL:lay.VEL + 3],
                         self._y1[0, lay.OMG:lay.OMG + 3], dt)
        if self._support != SUPPORT_NONE:
            self._hold_supports(self._y1, book=True)
        if self._controller.adaptive:
            self._yd_prev[:] = self.yd
            # the error estimate needs ẏ at both ends of the previous step from generalized-α
            # itself: initial rates (given, or zero while a load is switched on) and the rates of
            # a backward-Euler start are not, and would make the estimate refuse every step
            self._dt_prev = dt if self._rates_trusted else None
            self._rates_trusted = not self._start_with_euler
        self.yd, self._yd1 = self._yd1, self.yd
        self.y, self._y1 = self._y1, self.y
        self.t = t1
        self.n_steps += 1
        self._start_with_euler = False
        self._kinematics_fresh = self._support != SUPPORT_NONE   # the projection rebuilt the rod
        return True, h_next

    def _hold_supports(self, y, book=False):
        """Project ``y``'s κ onto the far support's pose constraints (in place). With ``book``
        the strain energy the projection changes is booked as ``W_supports`` (an O(ds²)
        discretization effect: undoing a drift costs the reaction's work), so that E_balance
        stays a check of the time integration. The rates are left alone: projecting them too
        (J κ̇ = 0), or recomputing them from the projected state, was measured to spoil the
        energy balance's convergence in dt."""
        ds = self._par[lay.P_DS]
        books = book and self.scene.outputs.energies
        before = strain_energy(y, ds, self._stiff) if books else 0.0
        self.support_error = project_onto_support(
            y, ds, self._stiff, self._q0, self._r0, self._q_far, self._r_far,
            self._support, SUPPORT_TOL, SUPPORT_MAX_ITER, self._quats, self._centerline,
            self._support_J, self._support_info)
        self.support_correction = float(self._support_info[0])
        if books:
            self.work["W_supports"] += strain_energy(y, ds, self._stiff) - before


    def _accumulate_work(self, dt, external):
        """Trapezoidal rule in time for the powers of the loads (second order, like the stepper)."""
        load_powers(self.y, self._par, self._flags, self._fext_a, self._pow_a)
        load_powers(self._y1, self._par, self._flags, self._fext_b, self._pow_b)
        h = 0.5 * dt
        self.work["W_follower"] += h * (self._pow_a[0] + self._pow_b[0])
        self.work["W_drag"] += h * (self._pow_a[1] + self._pow_b[1])
        if external:
            self.work["W_applied"] += h * (self._pow_a[2] + self._pow_b[2])
        if self._ends_do_work:
            p = h * (end_power(self.y, self._par) + end_power(self._y1, self._par))
            key = "W_follower" if self.scene.loads.P_tip != 0.0 else "W_ends"
            self.work[key] += p

    def _set_end_values(self, t):
        """Right-hand sides of the end conditions at time ``t``."""
        for e, end in enumerate((self.scene.start, self.scene.end)):
            if end.kind == "driven":
                v, w = end.motion(t)
                self._bc_val[e, :3] = v
                self._bc_val[e, 3:] = w
            elif end.kind in ("free", "sliding") and e == 1:
                self._bc_val[e, 2] = -self.scene.loads.P_tip      # f3(L) = −P

    def _applied_force(self, t, out) -> bool:
        """Perturbation pulse at time ``t`` into ``out`` (N, 3); False (and zeros) when inactive."""
        p = self.scene.perturbation
        out[:] = 0.0
        if p.amplitude == 0.0:
            return False
        active = False
        for k, (weight, start) in enumerate(zip(p.direction, (0.0, p.lag))):   # a1, a2
            if weight != 0.0 and start <= t <= start + p.duration:
                shape = p.amplitude * np.sin(np.pi * self._s_mid / self.scene.rod.L)
                out[:, k] = weight * shape * np.sin(np.pi * (t - start) / p.duration) ** 2
                active = True
        return active

    def _update_kinematics(self):
        if not self._kinematics_fresh:
            reconstruct(self.y, self._par[lay.P_DS], self._q0, self._r0, self._quats,
                        self._centerline)
            self._kinematics_fresh = True

    def _energy_total(self):
        e = np.empty(4)
        energies(self.y, self._par, self._flags, e)
        return float(e.sum())

    def _at_mid_span(self, nodal):
        n = nodal.shape[0] - 1
        return float(nodal[n // 2]) if n % 2 == 0 else float(0.5 * (nodal[n // 2] + nodal[n // 2 + 1]))

    @staticmethod
    def _checked_array(name, value, shape):
        if value is None:
            return np.zeros(shape)
        arr = np.array(value, dtype=float)
        if arr.shape != shape:
            raise ValueError(f"{name} must have shape {shape} (N+1 nodes × 12), got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be finite everywhere")
        return arr
