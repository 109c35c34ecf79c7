"""The one front door to the solver: a :class:`Simulation` steps a :class:`~rodfmu.scene.Scene`.

The Python API, the CLI and the FMU slave all talk to this class and to nothing below
it. It composes the parts (docs/architecture.md): the :class:`~rodfmu.model.Model`
(the packed scene and its live loads), the :class:`~rodfmu.stepper.Stepper` (one
generalized-α step), the :class:`~rodfmu.controllers.StepController` (step sizes and
their error estimator) and the observers (:mod:`rodfmu.observers`: work, pose,
recorded samples); it keeps the state (t, y, ẏ) and the counters.
"""
from __future__ import annotations

import dataclasses
import math
import os
from typing import Optional

import numpy as np

from . import budget
from .budget import (MAX_RECORD_BYTES, MAX_STEPS_PER_CALL, MAX_WORK_PER_CALL,  # noqa: F401
                     BudgetError, Interrupted, SolverError, finite_time,
                     sample_bytes, work_estimate)
from .clock import Clock, check_time_resolution
from .controllers import StepController
from .core import layout as lay
from .ends import END_COMPONENTS as _END_COMPONENTS, SUPPORT_CODES as _SUPPORT_CODES  # noqa: F401
from .notices import announce_compile
from .model import (Model, characteristic_scales, checked_array,  # noqa: F401
                    compatibility_rows, pack_parameters)
from .observers import Pose, Recorder, WorkIntegrals, sample_outputs
from .scene import Scene
from .snapshot import PARTS, Snapshot
from .stepper import SUPPORT_MAX_ITER, SUPPORT_TOL, Stepper, failure_text  # noqa: F401

LANDING = 2.0 ** -10     # a remainder up to this fraction of a step joins advance_to's last step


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
        Initial time [s]; refused where floats cannot resolve ``numerics.dt``
        (:func:`rodfmu.clock.check_time_resolution`: below 8.4e6 s for dt = 1 ms).
    far_support : (position (3,) [m], quaternion (4,)), optional
        Pose of the s = L support relative to the s = 0 support (in its frame). Default:
        where ``state`` puts the far end. A clamped, pinned, hinged or sliding end at s = L is held
        there at position level (``numerics.supports``: inside every step,
        :mod:`rodfmu.core.held`, or by a projection after it, :mod:`rodfmu.core.supports`).
    start_pose : (position (3,) [m], quaternion (4,)), optional
        Where the s = 0 section is in the global frame, and how it is turned (body to
        global, (w, x, y, z)): a rod in any direction and position, in which ``loads.gravity``
        and the dead end forces are given. Default: the section's frame is the global one (a
        straight rod lies along e3) and the origin is midway between the supports.

    Counters: ``n_steps`` (accepted steps, halved ones included),
    ``n_newton`` (Newton iterations), ``n_rejected`` (steps cut in half).
    The time ``t`` [s] is the exact sum of the accepted steps (:class:`rodfmu.clock.Clock`).
    A step whose state, work or outputs are not finite is a :class:`SolverError`.
    """

    def __init__(self, scene: Scene, state: Optional[np.ndarray] = None,
                 rates: Optional[np.ndarray] = None, t0: float = 0.0, far_support=None,
                 start_pose=None):
        if not isinstance(scene, Scene):
            raise ValueError(f"scene must be a rodfmu.Scene, got {type(scene).__name__}")
        held = {"clamped", "pinned", "driven", "hinge"}
        if state is None and scene.start.kind in held and scene.end.kind in held:
            raise ValueError(
                f"a straight inextensible rod between a {scene.start.kind} and a {scene.end.kind} "
                "end is taut (its tension is indeterminate and the Jacobian singular): start from a "
                "base state (rodfmu.base_state.base_state(...).state) or use a 'sliding' end")
        shape = (scene.numerics.N + 1, lay.NVAR)
        announce_compile()          # the first kernel call below may compile for a minute
        self.y = checked_array("state", state, shape)
        self.yd = checked_array("rates", rates, shape)
        t0 = check_time_resolution("t0", finite_time("t0", t0), scene.numerics.dt)
        self.clock = Clock(t0)
        self.model = Model(scene)
        self.controller = StepController(scene.numerics, shape, self.model.varscale, 6,
                                         scene.rod.time_scale)
        # the adaptive controller always starts with two backward-Euler steps: they need no
        # initial rates (zero rates under a load switched on do not fit the loads); the
        # first one's rate holds the stiff components' jump onto their slow manifold, the
        # second's is a derivative (ẏ₂ = f(y₂)); its estimate starts after them
        euler = 2 if self.controller.adaptive else int(state is not None and rates is None)
        self.stepper = Stepper(self.model, self.controller, start_with_euler=euler)
        self.pose = Pose(self.model, self.y, far_support, start_pose)
        self.stepper.follow_pose(self.pose)
        if self.stepper.holds_support:     # a consistent start: the state on its support
            self.stepper.hold_supports(self.y, self.pose)
            self.stepper.hold_in_step(self.pose)
        self.stepper.start_strains(self.y, self.yd)
        self.pose.fresh = False
        self.n_steps = self.n_newton = self.n_rejected = 0
        self.work_integrals = WorkIntegrals(self.model, self.y)
        self.recorder = Recorder(scene.outputs.every)
        self._stop_requested = False
        self._zeros = None
        self.record()

    # --- the scene as it runs, and its live loads ------------------------------------------
    @property
    def t(self) -> float:
        """Time [s] of the current state: the exact sum of the accepted steps, rounded once."""
        return self.clock.t

    @property
    def scene(self) -> Scene:
        """The scene that runs (live loads included)."""
        return self.model.scene

    @property
    def follower_force(self) -> float:
        """Follower force density F [N/m] used by the next step."""
        return self.model.scene.loads.F

    def set_follower_force(self, F: float) -> None:
        """Change F [N/m] between steps (piecewise constant in time; a host may modulate it)."""
        self.model.set_loads(F=F)

    def set_tip_force(self, P: float) -> None:
        """Change P_tip [N] between steps: the force −P a3 on a free or sliding end s = L."""
        self.model.set_loads(P_tip=P)

    @property
    def work(self) -> dict:
        """Work [J] done on the rod since the start (W_follower, W_drag, ...)."""
        return self.work_integrals.work

    @property
    def support_error(self) -> float:
        """Scaled pose error (position/L, angle) of the far support after the last step: what
        its Newton solve left (held in the step) or the projection left (projected)."""
        return self.stepper.support_error

    @property
    def support_correction(self) -> float:
        """Scaled pose error the last projection removed (held in the step: only the one
        projection at the start, which puts a given state on its support)."""
        return self.stepper.support_correction

    # --- stepping ----------------------------------------------------------------------------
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
            dt = finite_time("dt", dt)
            if not dt > 0.0:
                raise ValueError(f"dt must be > 0 [s], got {dt!r}")
            check_time_resolution("t", self.t, dt)
        if self.controller.adaptive:
            h_next = self.controller.dt_next
            self._step(h_next if dt is None else min(dt, h_next))
        else:
            self._step(self.scene.numerics.dt if dt is None else dt)

    def _step(self, h, land_at=None) -> None:
        """One step of ``h`` [s] (halved or, for 'pi', shortened on failure); when it covers
        ``h`` and ``land_at`` is given, the time is ``land_at`` [s] exactly."""
        num = self.scene.numerics
        floor = num.dt * num.min_dt_ratio
        if self.controller.adaptive:
            taken = self._advance_adaptive(h, floor)
        else:
            self._advance(h, floor)
            taken = h
        if land_at is not None and taken == h:
            self.clock.land(land_at)
        if self.recorder.due():
            self.record()

    def _next_dt(self) -> float:
        return self.controller.dt_next if self.controller.adaptive else self.scene.numerics.dt

    def advance_to(self, t: float, progress: bool = False,
                   max_steps: Optional[int] = None) -> None:
        """Step until time ``t`` [s]; the last step is shortened to land on ``t`` exactly (a
        remainder up to :data:`LANDING` of a step joins it instead of becoming a step of its
        own). ``t`` must be a number, not before the current time, and resolve the step
        (:func:`rodfmu.clock.check_time_resolution`); else a ValueError before any step.

        Bounded: before the first step the number of steps is estimated and a call over
        budget (``max_steps``, default :data:`MAX_STEPS_PER_CALL`; node-steps
        :data:`MAX_WORK_PER_CALL`; recorded bytes :data:`MAX_RECORD_BYTES`) is refused with
        the numbers (:class:`BudgetError`); a call whose steps shrink (halving, the 'pi'
        controller) stops with :class:`BudgetError` once it has taken ``max_steps``.
        After :meth:`request_stop` it stops at the next step boundary (:class:`Interrupted`).
        """
        t = finite_time("t", t)
        if t < self.t:
            raise ValueError(f"t = {t!r} s is before the current time t = {self.t!r} s: "
                             "advance_to only goes forward (set_state goes back)")
        if max_steps is not None and (isinstance(max_steps, bool)
                                      or not isinstance(max_steps, (int, np.integer))
                                      or not max_steps >= 1):
            raise ValueError(f"max_steps must be an integer >= 1, got {max_steps!r}")
        # the adaptive controller's steps are not known in advance (its first ones are short
        # for a fine tolerance): the estimate takes the larger of its proposal and numerics.dt
        dt = (max(self._next_dt(), self.scene.numerics.dt) if self.controller.adaptive
              else self._next_dt())
        work_estimate(self.scene, self.t, t, dt, max_steps, self.recorder.sample_bytes())
        check_time_resolution("t", t, self.scene.numerics.dt)
        limit = budget.MAX_STEPS_PER_CALL if max_steps is None else max_steps
        first = self.n_steps
        bar = None
        if progress:
            from tqdm import tqdm
            bar = tqdm(total=max(0, math.ceil((t - self.t) / dt - 1e-9)), unit="step",
                       desc=f"t -> {t:g} s")
        while self.clock.remaining(t) > 0.0:
            if self._stop_requested:
                self._stop_requested = False
                raise Interrupted(f"stopped on request at t = {self.t:.9g} s "
                                  "(the last accepted step)", t=self.t)
            if self.n_steps - first >= limit:
                raise BudgetError(f"advance_to(t = {t:.9g} s) took {limit} steps (max_steps) "
                                  f"and is only at t = {self.t:.9g} s: the steps shrank "
                                  "(halving or the 'pi' controller); pass a larger max_steps "
                                  "or change the scene", t=self.t)
            h, rest = self._next_dt(), self.clock.remaining(t)
            # the last step lands on t; a remainder below LANDING of a step (round-off of
            # fl(t0 + n dt) against t) joins it instead of becoming a step of its own
            landing = rest <= h * (1.0 + LANDING)
            self._step(rest if landing else h, land_at=t if landing else None)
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

    def _advance(self, dt, floor):
        """Constant steps: a failed step becomes two half steps (recursively)."""
        if self._attempt(dt).accepted:
            return
        if 0.5 * dt < floor:
            raise self._failure_error(dt, floor)
        self.n_rejected += 1
        self._advance(0.5 * dt, floor)
        self._advance(0.5 * dt, floor)

    def _advance_adaptive(self, h, floor) -> float:
        """One accepted step of the PI controller; ``h`` shorter than its proposal only to
        land on a time. Returns the step taken [s]."""
        clipped = h < self.controller.dt_next
        result = self._attempt(h)
        while not result.accepted:
            self.n_rejected += 1
            if result.dt_next < floor:
                raise self._failure_error(h, floor)
            h = result.dt_next
            result = self._attempt(h)
        self.controller.propose(result.dt_next, clipped)
        return h

    def _attempt(self, dt):
        """Try one step of ``dt`` [s]; on acceptance book work and pose, hold the supports
        and commit. Returns the :class:`~rodfmu.stepper.StepResult`."""
        st = self.stepper
        result = st.attempt(self.y, self.yd, self.t, dt)
        self.n_newton += result.iterations
        if not result.accepted:
            self._failure = result
            return result
        if not (self._finite(result.y) and self._finite(result.yd)):
            raise self._non_finite(result, dt, "the state")
        # the work and the pose see the state Newton solved for (for the midpoint scheme, y_m)
        y_a, seen = (self.y, result) if result.y_mid is None else (
            result.y_mid, dataclasses.replace(result, y=result.y_mid))
        work, q0, r0 = dict(self.work_integrals.work), self.pose.q0.copy(), self.pose.r0.copy()
        if self.work_integrals.active:
            self.work_integrals.accumulate(y_a, seen, st.fext_n, st.fext_new)
        q_far, r_far = self.pose.q_far.copy(), self.pose.r_far.copy()
        self.pose.advance(y_a, seen.y, dt)
        if st.support_moves:                          # where the step held it
            self.pose.q_far[:], self.pose.r_far[:] = st.moved_support
        if st.projects:
            self.work_integrals.book_supports(
                st.hold_supports(result.y, self.pose, energy=self.work_integrals.active))
        elif st.in_step and self.work_integrals.active:
            self.work_integrals.book_supports(st.support_work(y_a, seen.y, dt))
        # a sum is finite when every term is (an overflow of the sum is an overflow too); the
        # pose (q0, r0) moves with the velocities checked above, over a finite dt
        bad = ("the work integrals" if self.work_integrals.active
               and not math.isfinite(sum(self.work_integrals.work.values()))
               else "the projected state" if st.holds_support and not self._finite(result.y)
               else None)
        if bad:
            self.work_integrals.work = work          # nothing of the step is kept
            self.pose.q0[:], self.pose.r0[:], self.pose.fresh = q0, r0, False
            self.pose.q_far[:], self.pose.r_far[:] = q_far, r_far
            raise self._non_finite(result, dt, bad)
        st.accepted(self.y, self.yd, dt)
        self.y, st.y_new = st.y_new, self.y
        self.yd, st.yd_new = st.yd_new, self.yd
        self.clock.advance(dt)
        self.n_steps += 1
        return result

    def _finite(self, a) -> bool:
        """True if every entry of the (N+1, 12) array ``a`` is finite: its dot product with
        zeros is 0, NaN if any entry is NaN or inf (no temporary, no overflow; 1.5 µs at
        N = 8 where ``np.isfinite(a).all()`` takes 6; an inf makes numpy warn "invalid value
        in dot" once, just before the SolverError)."""
        if self._zeros is None:
            self._zeros = np.zeros(self.y.size)
        return a.ravel().dot(self._zeros) == 0.0

    @staticmethod
    def _non_finite(result, dt, what) -> SolverError:
        """The error of a step from ``result.t`` over ``dt`` [s] that made ``what`` non-finite
        (nothing of that step is committed)."""
        t1 = result.t + dt
        return SolverError(
            f"the step from t = {result.t:.9g} s to {t1:.9g} s made {what} non-finite (inf or "
            f"NaN) although Newton converged: the scene's numbers overflow (a load, a drag "
            f"coefficient or a kick far beyond the rod's scales); the state is that of "
            f"t = {result.t:.9g} s", t=t1, status="non-finite", test="non-finite",
            iterations=result.iterations)

    def _failure_error(self, dt, floor) -> SolverError:
        r = self._failure
        t1 = r.t + r.dt
        newton = r.newton_failed
        return SolverError(
            f"{'Newton' if newton else 'The step'} failed at t = {t1:.6g} s: "
            f"{failure_text(r).removeprefix('Newton failed: ')} with the step already cut to "
            f"{dt:.3g} s (floor {floor:.3g} s). {self._cell_buckling_text()}Try a smaller "
            "numerics.dt, a larger numerics.N, a smaller numerics.rho_inf (more numerical "
            "damping) or a smaller load.",
            t=t1, status=r.status, test="newton" if newton else "error",
            residual=r.residual if newton else math.nan,
            update=r.update if newton else math.nan,
            error=math.nan if newton else r.error, iterations=r.iterations)

    def _cell_buckling_text(self) -> str:
        """If the failed attempt ended on a cell past its buckling load (the conjugate rows: its
        cell law has no stable root there), that load and the N that would keep the cells 4×
        below it (docs/supports.md); else ''."""
        if not self.stepper.cell_law_failed:
            return ""
        rod = self.scene.rod
        y = self.stepper.y_new                  # where the failed attempt ended
        f3 = 0.5 * (y[1:, lay.FRC + 2] + y[:-1, lay.FRC + 2])
        compression = max(0.0, -float(f3.min()))
        c = 0.25 * self.model.ds ** 2
        stiff = min(0.5 * rod.GJ, rod.EI)       # GJ + 2c f̄3 > 0 (twist), EI + c f̄3 > 0
        limit = stiff / c                       # a straight cell's buckling load [N]
        need = math.ceil(rod.L * math.sqrt(compression / stiff))     # 4 c |f̄3| ≤ stiff
        return (f"With numerics.compatibility = 'conjugate' a cell of this N buckles under about "
                f"{limit:.3g} N of compression (a straight cell); the failed step ended on a "
                f"buckled cell, with {compression:.3g} N on the most compressed one (numerics.N "
                f"≥ {max(need, self.scene.numerics.N + 1)} keeps it 4× below; or the box "
                "rows). ")

    # --- outputs -----------------------------------------------------------------------------
    def outputs(self) -> dict:
        """Current values of the outputs the scene asks for (a dict of floats and arrays);
        a :class:`SolverError` naming the first output that is not finite."""
        with np.errstate(over="ignore", invalid="ignore"):      # refused below, by name
            out = sample_outputs(self.model, self.pose, self.work_integrals, self.y,
                                 {"t": self.t, "newton_iterations": self.n_newton,
                                  "step_rejections": self.n_rejected})
        if not self._outputs_finite(out):
            for key, value in out.items():
                if not np.isfinite(value).all():
                    raise SolverError(
                        f"output {key} is not finite (inf or NaN) at t = {self.t:.9g} s: the "
                        "scene's numbers overflow the rod's scales (a load, a drag coefficient "
                        "or a kick); the results hold the samples before it", t=self.t,
                        status="non-finite", test="non-finite")
        return out

    def _outputs_finite(self, out) -> bool:
        """Cheap test (4 µs, where np.isfinite of each output took 90): the scalar outputs'
        sum. The vector outputs (end loads, r_mid, Mf, the shape) are products of the state,
        checked after each step, and of the frames rebuilt from its κ (a κ whose frames
        cannot be built raises); the scalars (energies, work) are where an overflow shows.
        False may be an overflow of the sum only: the caller then looks at each output."""
        total = 0.0
        for value in out.values():
            if type(value) is not np.ndarray:
                total += value
        total = float(total)                  # a Python float: inf - inf is NaN, silently
        return total - total == 0.0           # NaN for an inf or a NaN term

    def record(self) -> None:
        """Append the current outputs to :attr:`results` (at most :data:`MAX_RECORD_BYTES`)."""
        self.recorder.append(self.outputs(), self.t)

    @property
    def results(self) -> dict:
        """Recorded outputs as numpy arrays, one row per sample."""
        return self.recorder.results

    def centerline(self) -> np.ndarray:
        """Centerline positions (N+1, 3) [m], global frame, at the current time."""
        self.pose.update(self.y)
        return self.pose.centerline.copy()

    def frames(self) -> np.ndarray:
        """Section orientations as quaternions (N+1, 4), body to global."""
        self.pose.update(self.y)
        return self.pose.quats.copy()

    # --- state -------------------------------------------------------------------------------
    def _parts(self) -> dict:
        return {"model": self.model, "stepper": self.stepper, "controller": self.controller,
                "pose": self.pose, "work": self.work_integrals, "recorder": self.recorder,
                "clock": self.clock}

    def get_state(self) -> Snapshot:
        """Everything that determines the future (a :class:`~rodfmu.snapshot.Snapshot`, a deep
        copy: for rollback and FMU states), each part's own state."""
        counters = {"n_steps": self.n_steps, "n_newton": self.n_newton,
                    "n_rejected": self.n_rejected}
        parts = {name: part.state() for name, part in self._parts().items()}
        return Snapshot(t=self.t, y=self.y.copy(), yd=self.yd.copy(), counters=counters,
                        **parts).copy()

    def set_state(self, snapshot: Snapshot) -> None:
        """Restore a :meth:`get_state` snapshot (copied, so the snapshot stays reusable).

        Checked first (:func:`rodfmu.snapshot_io.check_snapshot`: known fields, shapes for
        this N, finiteness, ranges, the packed parameters and the scene of this simulation,
        loads this scene allows); a snapshot that does not fit raises
        :class:`rodfmu.snapshot_io.StateError` naming the mismatch and changes nothing (if
        applying it fails anyway, the state before is put back). The far support's pose
        travels with the state: an accepted state continues bit for bit.
        """
        from .snapshot_io import StateError, check_snapshot
        before = self.get_state()
        try:
            snap = check_snapshot(self, snapshot, current=before).copy()
        except StateError:
            raise
        except Exception as err:      # a value no check foresaw: refused, nothing changed
            raise StateError(f"state refused: {type(err).__name__}: {err}") from err
        try:
            self._apply(snap)
            self.outputs()        # frames rebuilt from κ, every output finite, or refused
        except BaseException as err:
            self._apply(before)
            if not isinstance(err, Exception):
                raise
            raise StateError(f"state refused while restoring it ({type(err).__name__}: "
                             f"{err}); the state before is kept") from err

    def _apply(self, snap: Snapshot) -> None:
        self.clock.t = snap.t
        self.y[:], self.yd[:] = snap.y, snap.yd
        self.n_steps, self.n_newton, self.n_rejected = (
            snap.counters[k] for k in ("n_steps", "n_newton", "n_rejected"))
        parts = self._parts()
        for name in PARTS:
            parts[name].restore(getattr(snap, name))
        self.stepper.hold_in_step(self.pose)    # the in-step rows hold the restored pose

    def save(self, path: str | os.PathLike, xdmf: Optional[bool] = None) -> None:
        """Write results, final state and scene to HDF5 atomically (temp file + rename), with
        the SHA-256 of the data (checked when rodfmu reads the file).

        When the shape is recorded (``outputs.shape``; ``xdmf=None``) or ``xdmf=True``, an XDMF
        sidecar ``<path>.xmf`` for ParaView/VisIt is written too (:mod:`rodfmu.viz.xdmf`).
        """
        from .io import save_simulation
        if not (xdmf or (xdmf is None and self.scene.outputs.shape)):
            save_simulation(self, path)
            return
        from .viz.xdmf import add_views, write_sidecar
        save_simulation(self, path, also=add_views)      # the views inside the one rename
        write_sidecar(path)


__all__ = ["Simulation", "Snapshot", "SolverError", "BudgetError", "Interrupted",
           "work_estimate", "sample_bytes", "compatibility_rows", "pack_parameters",
           "characteristic_scales"]
