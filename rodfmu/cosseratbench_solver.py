"""rodfmu as a solver of cosseratbench, the third-party rod benchmark (``pip install
rodfmu[cosseratbench]``; registered as the entry point ``rodfmu`` of the group
``cosseratbench.solvers``, so ``cosseratbench run cantilever -s rodfmu`` finds it).

What it maps (docs/benchmark.md): one rod or several independent ones; clamped, pinned and
free ends; gravity and point loads (dead, world-fixed: rodfmu's ``loads.gravity``,
``start_force``, ``end_force``); the rod's stretch and shear (rodfmu's special Cosserat rod,
EA = E A and k G A with Cowper's k of the suite's E and G); any starting centerline, turned into
the rod's curvatures; the suite's mass-proportional damping at twice the slowest frequency where
a scenario is quasi-static, none where it is not; an end that turns about its slide axis on a
schedule (rodfmu's sliding end with a motion, its support following it), and a driven clamp
(rodfmu's 'driven' end, held by its velocities). It declares STRETCH and SHEAR, no contact, so
the suite reports scenarios with contact as unsupported; what else falls outside rodfmu's model
is a NotImplementedError that names it (the suite reports it as unsupported too).

The frame: rodfmu's straight rod lies along e3 from s = 0 with its section's a1 along e1;
the rod's starting frame at s = 0 (its tangent, and ``normal`` made perpendicular to it)
is the rotation Q from that frame to the suite's world, and every load, position and
director goes through Q.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy.spatial.transform import Rotation

from . import Simulation, SolverError, __version__
from .budget import BudgetError
from .errors import ParameterError
from .scene import End, Fluid, Loads, Numerics, Outputs, Rod, Scene

try:                                       # the suite is an optional extra
    from cosseratbench.scenario import End as RodEnd
    from cosseratbench.scenario import EndCondition
    from cosseratbench.solver import Capability, Diverged
    from cosseratbench.trajectory import Trajectory
except ImportError as err:                 # pragma: no cover - the message is the point
    raise ImportError("the cosseratbench adapter needs the extra: pip install "
                      "'rodfmu[cosseratbench]'") from err

END_KINDS = {EndCondition.CLAMPED: "clamped", EndCondition.PINNED: "pinned",
             EndCondition.FREE: "free"}
STEPS_PER_FRAME = {True: 1, False: 10}     # quasi-static: one step per frame; dynamic: ten
# a dynamic step resolves the slowest period 800×: the pendulum's period error is then 4e-5,
# near the 2.5e-5 that its finite amplitude gives a linear reference (docs/benchmark.md)
DT_MAX_PERIODS = 1.0 / 800.0


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def _cayley(x) -> np.ndarray:
    """cay(x) = (I − x̂)⁻¹ (I + x̂) (3, 3): the turn of one cell of the box scheme."""
    xh = np.array([[0.0, -x[2], x[1]], [x[2], 0.0, -x[0]], [-x[1], x[0], 0.0]])
    return np.linalg.solve(np.eye(3) - xh, np.eye(3) + xh)


def start_frame(nodes, normal) -> np.ndarray:
    """Q (3, 3): columns a1, a2, a3 of the section at s = 0 in the world frame, a3 the
    tangent (second-order one-sided difference of ``nodes``), a1 ``normal`` made
    perpendicular to it."""
    t = _unit(-3.0 * nodes[0] + 4.0 * nodes[1] - nodes[2]) if len(nodes) > 2 else \
        _unit(nodes[1] - nodes[0])
    a1 = np.asarray(normal, dtype=float)
    a1 = _unit(a1 - a1.dot(t) * t)
    return np.column_stack([a1, np.cross(t, a1), t])


def curvatures(nodes, Q, ds, ends) -> np.ndarray:
    """Nodal κ (N+1, 3) [1/m] of an untwisted rod through ``nodes`` (N+1, 3), world frame,
    starting in frame Q: cell j turns by cay(x_j), x_j = (ds/2) κ̄_j, chosen so that its chord
    (kinematics.cell_chord) points from node j to j+1; nodal values are the means of their
    cells, zero at a free or pinned end (its moment-free condition)."""
    R = Q.copy()
    n = len(nodes) - 1
    mean = np.zeros((n, 3))
    for j in range(n):
        u = R.T @ _unit(nodes[j + 1] - nodes[j])           # chord ∝ (x2, −x1, 1)
        x = np.array([-u[1] / u[2], u[0] / u[2], 0.0])
        mean[j] = 2.0 * x / ds
        R = R @ _cayley(x)
    kappa = np.zeros((n + 1, 3))
    kappa[1:-1] = 0.5 * (mean[1:] + mean[:-1])
    for node, cell, other in ((0, 0, 1), (n, n - 1, n - 2)):
        if ends[0 if node == 0 else 1] == "clamped" and n > 1:
            kappa[node] = 1.5 * mean[cell] - 0.5 * mean[other]
    return kappa


def _matrix(q) -> np.ndarray:
    """R(q) (..., 3, 3) of unit quaternions (..., 4), (w, x, y, z), body → global."""
    q = np.asarray(q, dtype=float)
    flat = Rotation.from_quat(q.reshape(-1, 4)[:, [1, 2, 3, 0]]).as_matrix()
    return flat.reshape(q.shape[:-1] + (3, 3))


def _body_rates(motion, Q, q_end, duration, slides):
    """rodfmu's End.motion for the suite's Motion of the end whose starting frame is
    ``q_end`` (rodfmu's global frame): t -> (v, ω), body frame, R_end(t)ᵀ of the world's.
    At the motion's sample times (where its rates jump) the mean of both sides, so that the
    step's trapezoidal rule integrates the schedule's piecewise-linear turn to O(dt²). A
    sliding end (``slides``) turns about its own axis only: ω = (0, 0, ω·a3)."""
    R0 = _matrix(q_end)
    eps = 1e-9 * duration

    def rates(t):
        (va, wa), (vb, wb) = motion.rates(max(t - eps, 0.0)), motion.rates(t + eps)
        R = motion.pose(t)[1]
        to_body = R0.T @ Q.T @ R.T
        v, w = to_body @ (0.5 * (va + vb)), to_body @ (0.5 * (wa + wb))
        if slides:
            w = np.array([0.0, 0.0, w[2]])
        return v, w

    return rates


def stretch_ratio(spec, n_elements) -> np.ndarray:
    """The stretch λ = d(arc)/d(rest arc) (N+1,) of a pre-stretched start (the suite's
    ``rest_arc_length``) at the nodes, evenly spaced in rest arc length; ones without one."""
    if spec.rest_arc_length is None:
        return np.ones(n_elements + 1)
    points = np.asarray(spec.centerline, dtype=float)
    arc = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))))
    rest = np.asarray(spec.rest_arc_length, dtype=float)
    ratio = np.gradient(arc, rest)
    return np.interp(np.linspace(0.0, rest[-1], n_elements + 1), rest, ratio)


class RodfmuSolver:
    """cosseratbench's ``Solver``: rodfmu's special Cosserat rod (module docstring).

    ``time_step_scale`` multiplies the step (the suite's ``--vary time_step_scale``)."""

    name = "rodfmu"
    capabilities = frozenset({Capability.STRETCH, Capability.SHEAR})     # no contact
    backend_version = __version__

    def __init__(self, time_step_scale: float = 1.0):
        if not (isinstance(time_step_scale, (int, float)) and time_step_scale > 0):
            raise ValueError(f"time_step_scale must be a number > 0, got {time_step_scale!r}")
        self.time_step_scale = float(time_step_scale)

    # --- the suite's two calls ---------------------------------------------------------------
    def settings(self, scenario, *, n_elements: int, n_frames: int) -> dict:
        dt, steps = self._steps(scenario, n_frames)
        return {"model": "special Cosserat rod (stretch, shear), box scheme",
                "integrator": "generalized-alpha (implicit), rho_inf 0.5",
                "time_step": dt, "steps_per_frame": steps,
                "damping_rate": self._damping_rate(scenario)}

    def run(self, scenario, *, n_elements: int, n_frames: int):
        if scenario.obstacles:
            raise NotImplementedError("contact with obstacles")
        positions, directors = [], []
        times = None
        for spec in scenario.rods:
            times, p, d = self._run_rod(scenario, spec, n_elements, n_frames)
            positions.append(p)
            directors.append(d)
        return Trajectory(times, tuple(positions), tuple(directors))

    # --- one rod -------------------------------------------------------------------------------
    def _steps(self, scenario, n_frames):
        """(dt [s], steps per frame): frames land on the suite's times exactly."""
        interval = scenario.duration / (n_frames - 1)
        steps = STEPS_PER_FRAME[bool(scenario.quasi_static)]
        if not scenario.quasi_static:
            period = 2.0 * math.pi / scenario.slowest_frequency()
            steps = max(steps, math.ceil(interval / (DT_MAX_PERIODS * period)))
        steps = max(1, math.ceil(steps / self.time_step_scale))
        return interval / steps, steps

    @staticmethod
    def _damping_rate(scenario) -> float:
        """The suite's damping where dissipation is allowed: 2 × the slowest frequency [1/s]."""
        return 2.0 * scenario.slowest_frequency() if scenario.quasi_static else 0.0

    def _scene(self, scenario, spec, n_elements, n_frames, Q, ends):
        mat = spec.material
        E, G, area = mat.youngs_modulus, mat.shear_modulus, math.pi * spec.radius ** 2
        EI = E * math.pi * spec.radius ** 4 / 4.0
        m = mat.density * area
        nu = E / (2.0 * G) - 1.0
        k = 6.0 * (1.0 + nu) / (7.0 + 6.0 * nu)            # Cowper's, a solid circle
        rod = Rod(EI=EI, A=2.0 * G / E, m=m, L=spec.length, d=2.0 * spec.radius, EA=E * area,
                  GA=k * G * area)
        forces = {RodEnd.START: np.zeros(3), RodEnd.END: np.zeros(3)}
        for load in spec.loads:
            forces[load.at] = forces[load.at] + np.asarray(load.force, dtype=float)
        if ends[1] in ("sliding", "driven"):
            # on a sliding end only its axial part acts (_end_motion), on a driven one nothing
            forces[RodEnd.END] = np.zeros(3)
        rate = self._damping_rate(scenario)
        fluid = (Fluid(drag="linear", rho_f=0.0, c_n=rate * m, c_t=rate * m) if rate
                 else Fluid(drag="none"))
        dt, steps = self._steps(scenario, n_frames)
        body = Q.T                                          # world → rodfmu's global frame
        loads = Loads(gravity=tuple(body @ np.asarray(scenario.gravity, dtype=float)),
                      start_force=tuple(body @ forces[RodEnd.START]),
                      end_force=tuple(body @ forces[RodEnd.END]))
        return Scene(rod=rod, fluid=fluid, start=End(ends[0]), end=End(ends[1]), loads=loads,
                     numerics=Numerics(N=n_elements, dt=dt),
                     outputs=Outputs(shape=True, energies=False, end_loads=False, every=steps),
                     t_end=scenario.duration)

    def _run_rod(self, scenario, spec, n_elements, n_frames):
        if spec.motion(RodEnd.START) is not None:
            raise NotImplementedError("a moving end at the rod's start")
        motion = spec.motion(RodEnd.END)
        ends = (END_KINDS[spec.start], END_KINDS[spec.end] if motion is None else
                "sliding" if motion.slides_along is not None else "driven")
        nodes = spec.nodes(n_elements)
        Q = start_frame(nodes, spec.normal)
        ds = spec.length / n_elements
        scene = self._scene(scenario, spec, n_elements, n_frames, Q, ends)
        state = np.zeros((n_elements + 1, 12))
        state[:, 0:3] = curvatures(nodes, Q, ds, ends)
        state[:, 11] = scene.rod.EA * (stretch_ratio(spec, n_elements) - 1.0)   # f3 = EA ε
        far = None
        if ends[1] != "free" and ends[0] != "free":
            # the far frame at rest (a driven end needs its motion: held still here)
            held = End("sliding" if ends[1] == "sliding" else ends[1].replace("driven", "clamped"))
            probe = Simulation(scene.replace(end=held), state=state)
            far = (Q.T @ (nodes[-1] - nodes[0]), probe.frames()[-1])
        if motion is not None:
            scene = self._end_motion(scene, spec, motion, Q, far, scenario.duration)
        sim = None
        try:
            sim = Simulation(scene, state=state, far_support=far)
            start = sim.centerline()[0]
            sim.run()
        except BudgetError as err:
            raise NotImplementedError(f"a run within rodfmu's budgets ({err})") from err
        except SolverError as err:
            raise Diverged(str(err), time=None if sim is None else sim.t) from err
        except ParameterError as err:
            raise NotImplementedError(f"what rodfmu's model allows ({err})") from err
        r = sim.results
        world = (r["centerline"] - start) @ Q.T + nodes[0]
        return r["t"], world, self._directors(r["quaternions"], world, Q)

    @staticmethod
    def _end_motion(scene, spec, motion, Q, far, duration):
        """``scene`` with its end at s = L moved by the suite's ``motion``; a sliding end takes
        the load along its slide axis, which must be its tangent, as its axial force."""
        if far is None:
            raise NotImplementedError("a moving end on a rod with a free start")
        loads = scene.loads
        if scene.end.kind == "sliding":
            a3 = Q @ _matrix(far[1])[:, 2]                  # the end's tangent, world frame
            if abs(abs(float(a3 @ motion.axis)) - 1.0) > 1e-9:
                raise NotImplementedError("a slide axis other than the end's tangent")
            force = sum((np.asarray(ld.force, dtype=float) for ld in spec.loads
                         if ld.at is RodEnd.END), np.zeros(3))
            loads = dataclasses.replace(loads, P_tip=-float(force @ a3))   # f3(L) = −P_tip
        end = End(scene.end.kind, motion=_body_rates(motion, Q, far[1], duration,
                                                     scene.end.kind == "sliding"))
        return scene.replace(end=end, loads=loads)

    @staticmethod
    def _directors(quats, world, Q):
        """Each element's d1 (T, N, 3), world frame: the mean a1 of its nodes, made
        perpendicular to the element."""
        a1 = _matrix(quats)[..., 0] @ Q.T
        mean = 0.5 * (a1[:, 1:] + a1[:, :-1])
        t = world[:, 1:] - world[:, :-1]
        t /= np.linalg.norm(t, axis=-1, keepdims=True)
        d1 = mean - np.sum(mean * t, axis=-1, keepdims=True) * t
        return d1 / np.linalg.norm(d1, axis=-1, keepdims=True)

