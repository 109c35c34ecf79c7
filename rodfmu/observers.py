"""What a simulation observes of the rod, step by step: work, pose, recorded samples.

Each observer reads the state the stepper produced and never changes it:

* :class:`WorkIntegrals` — the work of the loads (W_follower, W_drag, W_applied,
  W_ends) by the trapezoidal rule in time, W_supports booked by the stepper (the work
  of the in-step support multipliers, or the strain energy the projection changed),
  and the initial energy E0 for E_balance.
* :class:`Pose` — the pose (q0, r0) of the s = 0 section, advanced with its
  velocities, the far support's pose, and the frames and centerline rebuilt from κ.
* :class:`Recorder` — the recorded samples, within a byte budget;
  :func:`sample_outputs` — the outputs a scene asks for, at one time.

Each gives its state as a dict (``state()``) and takes it back (``restore``), for
:class:`rodfmu.simulation.Snapshot`.
"""
from __future__ import annotations

import copy

import numpy as np

from . import budget
from .budget import SAMPLE_OVERHEAD, BudgetError
from .core import layout as lay
from .core.cell_law import cell_strains, strain_columns
from .core.diagnostics import end_loads, end_power, energies, follower_moment, load_powers
from .core.kinematics import advance_pose, quat_mul, reconstruct, rotate
from .model import checked_array

WORK_NAMES = ("W_follower", "W_drag", "W_applied", "W_ends", "W_supports")


class WorkIntegrals:
    """Work [J] done on the rod since the start, and its initial energy E0 [J].

    ``work``: dict of :data:`WORK_NAMES`; ``E0``: E_strain + E_kin at the start (None when
    the scene asks for no energies, and then no work is integrated either)."""

    def __init__(self, model, y):
        self.model = model
        self.work = {name: 0.0 for name in WORK_NAMES}
        self.E0 = self.energy(y) if model.scene.outputs.energies else None
        self._pow_n = np.zeros(3)
        self._pow_new = np.zeros(3)

    @property
    def active(self) -> bool:
        return self.E0 is not None

    def energy(self, y) -> float:
        """E_strain + E_kin [J] of ``y``."""
        e = np.empty(5)
        energies(y, self.model.par, self.model.flags, e)
        return float(e.sum())

    def accumulate(self, y_n, result, fext_n, fext_new) -> None:
        """Trapezoidal rule in time for the powers of the loads over an accepted step
        (second order, like the stepper); ``result`` a :class:`~rodfmu.stepper.StepResult`."""
        m = self.model
        load_powers(y_n, m.par, m.flags, fext_n, self._pow_n)
        load_powers(result.y, m.par, m.flags, fext_new, self._pow_new)
        h = 0.5 * result.dt
        self.work["W_follower"] += h * (self._pow_n[0] + self._pow_new[0])
        self.work["W_drag"] += h * (self._pow_n[1] + self._pow_new[1])
        if result.external:
            self.work["W_applied"] += h * (self._pow_n[2] + self._pow_new[2])
        if m.ends_do_work:
            p = h * (end_power(y_n, m.par) + end_power(result.y, m.par))
            sc = m.scene
            moved = (sc.start.motion is not None or sc.end.motion is not None
                     or any(sc.loads.start_force) or any(sc.loads.end_force))
            key = "W_follower" if sc.loads.P_tip != 0.0 and not moved else "W_ends"
            self.work[key] += p

    def book_supports(self, delta: float) -> None:
        """Work [J] of holding the far support over a step (``Stepper.support_work``)."""
        self.work["W_supports"] += delta

    def state(self) -> dict:
        return {**self.work, "E0": self.E0}

    def restore(self, st: dict) -> None:
        self.work = {name: st[name] for name in WORK_NAMES}
        self.E0 = st["E0"]


def _unit_quaternion(name, value) -> np.ndarray:
    """``value`` (4,) as a unit quaternion (w, x, y, z), or a ValueError naming ``name``."""
    q = checked_array(name, value, (4,))
    norm = float(np.linalg.norm(q))
    if norm == 0.0:
        raise ValueError(f"{name} must not be zero (a rotation's quaternion (w, x, y, z))")
    return q / norm


class Pose:
    """Pose of the s = 0 section (``q0`` quaternion body → global, ``r0`` [m]), the far
    support's (``q_far``, ``r_far`` [m]), and the frames ``quats`` (N+1, 4) and
    ``centerline`` (N+1, 3) [m] rebuilt from the cell strains (``fresh``: they belong to the current y).

    ``far_support`` (position [m], quaternion) relative to the s = 0 support, in its frame,
    default: where ``y`` puts the far end. ``start_pose`` (position [m], quaternion) places
    the s = 0 section in the global frame; default: the section's frame is the global one and
    the origin is midway between the supports."""

    def __init__(self, model, y, far_support=None, start_pose=None):
        n = model.scene.numerics.N
        self.model = model
        self.q0 = np.array([1.0, 0.0, 0.0, 0.0])
        self.r0 = np.zeros(3)
        self.quats = np.empty((n + 1, 4))
        self.centerline = np.empty((n + 1, 3))
        self._strains = np.empty((n, strain_columns(model.flags)))   # rebuilt from, kept
        reconstruct(self.strains(y), model.ds, self.q0, self.r0, self.quats, self.centerline)
        r_far, q_far = self.centerline[-1].copy(), self.quats[-1].copy()
        if far_support is not None:
            r_far = checked_array("far_support position", far_support[0], (3,))
            q_far = _unit_quaternion("far_support quaternion", far_support[1])
        if start_pose is None:
            self.r0[:] = -0.5 * r_far             # origin midway between the supports
        else:                                     # the same rod, turned and moved
            self.r0[:] = checked_array("start_pose position", start_pose[0], (3,))
            self.q0[:] = _unit_quaternion("start_pose quaternion", start_pose[1])
            turned = np.empty(3)
            rotate(self.q0, r_far, turned)
            r_far = turned
            q = np.empty(4)
            quat_mul(self.q0, q_far, q)
            q_far = q
        self.q_far = q_far
        self.r_far = r_far + self.r0
        self.tracks = model.scene.start.kind != "clamped"   # a clamp at s = 0 never moves
        self.fresh = False

    def advance(self, y_n, y_new, dt) -> None:
        """Move (q0, r0) over a step of ``dt`` [s] with the s = 0 velocities of both levels."""
        if self.tracks:
            advance_pose(self.q0, self.r0, y_n[0, lay.VEL:lay.VEL + 3],
                         y_n[0, lay.OMG:lay.OMG + 3], y_new[0, lay.VEL:lay.VEL + 3],
                         y_new[0, lay.OMG:lay.OMG + 3], dt)
        self.fresh = False

    def moved_support(self, t, dt):
        """The far support's pose (q, r) [m] after a step from ``t`` over ``dt`` [s] when the
        far end moves (End.motion, a sliding end): its body-frame rates at both ends of the
        step, integrated as :meth:`advance` integrates the s = 0 pose. The pose itself is
        not changed."""
        motion = self.model.scene.end.motion
        q, r = self.q_far.copy(), self.r_far.copy()
        (v_a, w_a), (v_b, w_b) = motion(t), motion(t + dt)
        across = np.array([1.0, 1.0, 0.0])       # the end slides freely along a3: v3 is its own
        advance_pose(q, r, across * np.asarray(v_a, float), np.asarray(w_a, float),
                     across * np.asarray(v_b, float), np.asarray(w_b, float), dt)
        return q, r

    def strains(self, y) -> np.ndarray:
        """The cell strains of ``y`` (Model.cell_strains), in a kept array: (N, 3) [1/m], or
        (N, 6) with the stretch and shear strains [1] of a rod that stretches (cell_law.py)."""
        if not cell_strains(y, self.model.par, self.model.flags, self._strains):
            self.model.cell_strains(y)        # raises, naming the cause
        return self._strains

    def update(self, y) -> None:
        """Rebuild frames and centerline from ``y``'s κ unless they are current."""
        if not self.fresh:
            reconstruct(self.strains(y), self.model.ds, self.q0, self.r0, self.quats,
                        self.centerline)
            self.fresh = True

    def state(self) -> dict:
        # the far support's pose is part of the state: a simulation built anew (another
        # initial state, or none) continues where the state's support holds the rod
        return {"q0": self.q0.copy(), "r0": self.r0.copy(), "q_far": self.q_far.copy(),
                "r_far": self.r_far.copy()}

    def restore(self, st: dict) -> None:
        self.q0[:] = st["q0"]
        self.r0[:] = st["r0"]
        self.q_far = np.array(st["q_far"], dtype=float)
        self.r_far = np.array(st["r_far"], dtype=float)
        self.fresh = False


_IMMUTABLE_NUMBERS = (float, int, np.float64, np.int64)   # 8 bytes each in results()


class Recorder:
    """Recorded samples (one dict of outputs per sample), at most
    :data:`rodfmu.budget.MAX_RECORD_BYTES`;
    one sample per ``outputs.every`` steps (``steps_since_record`` counts toward it)."""

    def __init__(self, every: int):
        self.every = every
        self.records: dict[str, list] = {}
        self.steps_since_record = 0
        self.bytes = 0

    def append(self, row: dict, t: float) -> None:
        """Record a copy of ``row`` (the outputs at time ``t`` [s]); BudgetError if over budget."""
        # numbers of the types the outputs are are immutable and kept as they are (a 0-d copy
        # of each cost 1 µs, a third of a sample's time at N = 16) and counted as the 8-byte
        # entries results() makes of them; anything else is copied, arrays included
        copies, size = {}, SAMPLE_OVERHEAD * len(row)
        for key, value in row.items():
            if type(value) in _IMMUTABLE_NUMBERS:
                size += 8
            else:
                value = np.array(value)
                size += value.nbytes
            copies[key] = value
        row = copies
        limit = budget.MAX_RECORD_BYTES
        if self.bytes + size > limit:
            raise BudgetError(f"recording stopped at t = {t:.9g} s: the samples would hold "
                              f"more than {limit / 2 ** 20:.4g} MiB "
                              "(rodfmu.simulation.MAX_RECORD_BYTES); raise outputs.every or "
                              "turn outputs off", t=t)
        for key, value in row.items():
            self.records.setdefault(key, []).append(value)
        self.bytes += size
        self.steps_since_record = 0

    def due(self) -> bool:
        """Count a step; True when a sample is due."""
        self.steps_since_record += 1
        return self.steps_since_record >= self.every

    def sample_bytes(self) -> int:
        """Bytes one recorded sample holds (from the last sample)."""
        return sum(np.asarray(v[-1]).nbytes + SAMPLE_OVERHEAD
                   for v in self.records.values() if v)

    @property
    def results(self) -> dict:
        return {k: np.array(v) for k, v in self.records.items()}

    def state(self) -> dict:
        return {"records": copy.deepcopy(self.records),
                "steps_since_record": self.steps_since_record}

    def restore(self, st: dict) -> None:
        self.records = copy.deepcopy(st["records"])
        self.steps_since_record = st["steps_since_record"]
        self.bytes = sum(np.asarray(r).nbytes + SAMPLE_OVERHEAD
                         for rows in self.records.values() for r in rows)


def sample_outputs(model, pose, work, y, counters: dict) -> dict:
    """The outputs ``model.scene.outputs`` asks for, of the state ``y`` (README, "Outputs"):
    energies [J], E_balance, omega3_mid [rad/s], r_mid [m], end loads [N, N m], Mf [N m],
    the shape; ``counters`` (t, newton_iterations, step_rejections) first."""
    sc, m = model.scene.outputs, model
    out: dict = dict(counters)
    if sc.energies:
        e = np.empty(5)
        energies(y, m.par, m.flags, e)          # e[4]: stretch and shear, 0 for Kirchhoff's rod
        out.update(E_bend=e[0], E_twist=e[1], E_strain=e[0] + e[1] + e[4], E_kin=e[2] + e[3],
                   E_kin_rot=e[3], **work.work)
        out["E_balance"] = (e.sum() - work.E0 - sum(work.work.values()))
    if sc.omega3_mid:
        out["omega3_mid"] = at_mid_span(y[:, lay.OMG + 2])
    if sc.kinematics:
        pose.update(y)
        out["r_mid"] = np.array([at_mid_span(pose.centerline[:, i]) for i in range(3)])
    if sc.end_loads:
        loads = np.empty((4, 3))
        end_loads(y, m.par, pose.quats[0], pose.quats[-1], loads)
        out.update(F0=loads[0], M0=loads[1], FL=loads[2], ML=loads[3])
    if sc.follower_moment:
        mf = np.empty(3)
        follower_moment(pose.quats, pose.centerline, m.par, mf)
        out["Mf"] = mf
    if sc.shape:
        out["centerline"] = pose.centerline.copy()
        out["quaternions"] = pose.quats.copy()
    if sc.state:
        out["state"] = y.copy()
    return out


def at_mid_span(nodal) -> float:
    """Value at s = L/2 of a nodal array (N+1,): the middle node, or the mean of two."""
    n = nodal.shape[0] - 1
    return float(nodal[n // 2]) if n % 2 == 0 else float(0.5 * (nodal[n // 2] + nodal[n // 2 + 1]))
