"""PyElastica peer of the clamped–clamped flapping scene (benchmark only; needs ``pip install pyelastica``).

PyElastica (Gazzola et al., *Forward and inverse problems in the mechanics of soft filaments*,
R. Soc. open sci. 5, 2018) discretizes a *shearable, extensible* Cosserat rod on a staggered
grid (positions and velocities on N + 1 nodes, directors and angular velocities on N elements)
and integrates it explicitly (``PositionVerlet``, second order, symplectic). rodfmu's rod is
inextensible and unshearable; PyElastica approaches it with a large shear/stretch stiffness,
which sets its largest stable step.

What is the same scene, and what had to change:

* Rod: EI, GJ (shear modulus 0.4 E, so that GJ = 0.8 EI), m (density m/(π r²)), the rotary
  inertia ρ diag(I, I, 2I) of the solid section (PyElastica's own, identical to rodfmu's).
* Shear/stretch stiffness: PyElastica's physical one for this section (E A, (27/28) G A with
  E = EI/I) times ``stiffness`` (1 = the real steel-like rod, strains ~1e-5; smaller values
  soften it, trading an extensibility error for a larger stable step).
* Ends: ``FixedConstraint`` on the end nodes and end elements (PyElastica's clamp).
* Follower force: a forcing class adding −F l0 t̂ per element (t̂ the element tangent, l0
  its rest length), half to each node; Morison drag (paper eq. 7): a forcing class with the
  element velocity (mean of its two nodes) split into normal and tangential parts.
* Initial state: rodfmu's state at time t0 on the flapping limit cycle (from a fine rodfmu
  run) mapped onto PyElastica's grid: node velocities from rodfmu's nodes, element directors
  and angular velocities from rodfmu's frame at the element midpoint, element tangents and
  lengths from rodfmu's internal force f (shear/stretch strain σ = S⁻¹ f, so that PyElastica's
  internal force starts equal to rodfmu's), positions by summing the element vectors from the
  clamp at s = 0. The end elements take the clamp frames (a PyElastica clamp fixes the end
  element's director); the O(ds²) miss at the far clamp that this leaves is closed by turning
  the interior elements through a smooth small rotation field (:func:`close_polyline`), so
  both clamps sit where rodfmu's are. PyElastica has no perturbation pulse; none is needed on
  the limit cycle.
"""
from __future__ import annotations

import math
import time

import numpy as np
from numba import njit

from rodfmu.extras import require

ea = require("elastica", "the PyElastica peer (benchmarks/pyelastica_peer.py; --no-peer skips it)")

ALPHA_SHEAR = 27.0 / 28.0     # PyElastica's Timoshenko shear factor (factory_function.allocate)


def quat_to_matrix(q):
    """Rotation matrices (n, 3, 3), body → global, of unit quaternions (n, 4) (w, x, y, z)."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def section_stiffness(rod, stiffness: float):
    """(E, G, shear/stretch diagonal (3,)) for PyElastica from rodfmu's Rod [Pa, Pa, N]."""
    r = 0.5 * rod.d
    area, inertia = math.pi * r * r, math.pi * r ** 4 / 4.0
    E = rod.EI / inertia
    G = rod.A * rod.EI / (2.0 * inertia)            # GJ = G · 2I = A · EI
    S = stiffness * np.array([ALPHA_SHEAR * G * area, ALPHA_SHEAR * G * area, E * area])
    return E, G, S


def map_state(snap: dict, n_elems: int, S: np.ndarray):
    """PyElastica arrays (positions (3, n+1), directors (3, 3, n), velocities (3, n+1),
    omegas (3, n)) from a rodfmu snapshot on N_ref cells; N_ref / n_elems must be even, so that
    every element midpoint is a rodfmu node."""
    y, quats, L = snap["y"], snap["quaternions"], snap["L"]
    n_ref = y.shape[0] - 1
    step = n_ref // n_elems
    if n_ref % n_elems or step % 2:
        raise ValueError(f"the snapshot's N = {n_ref} must be an even multiple of n_elems = {n_elems}")
    R = quat_to_matrix(quats)                              # (N_ref+1, 3, 3) body → global
    mid = step // 2 + step * np.arange(n_elems)            # rodfmu node at each element midpoint
    Rm = R[mid].copy()
    Rm[0], Rm[-1] = R[0], R[-1]                            # a PyElastica clamp holds the end element
    f = y[mid, 9:12]
    sigma = f / S                                          # σ = S⁻¹ n: start with rodfmu's force
    for _ in range(2):                                     # PyElastica's force is Qᵀ S σ / e
        sigma = f * np.linalg.norm(sigma + [0, 0, 1], axis=1)[:, None] / S
    l0 = L / n_elems
    steps = l0 * np.einsum("kij,kj->ki", Rm, sigma + [0.0, 0.0, 1.0])
    start, end = snap["centerline"][0], snap["centerline"][-1]
    close_polyline(steps, Rm, end - start, L)
    pos = np.vstack([start, start + np.cumsum(steps, axis=0)])
    nodes = step * np.arange(n_elems + 1)
    vel = np.einsum("kij,kj->ki", R[nodes], y[nodes, 3:6])
    omega = y[mid, 6:9]                                    # body frame, as PyElastica keeps ω
    directors = np.transpose(Rm, (2, 1, 0)).copy()         # d_i = row i of Q = Rᵀ: [i, :, k]
    return pos.T.copy(), directors, vel.T.copy(), omega.T.copy()


def _rotation(phi):
    """Rotation matrix of the rotation vector phi (3,) (Rodrigues)."""
    a = np.linalg.norm(phi)
    if a < 1e-300:
        return np.eye(3)
    k = phi / a
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(a) * K + (1.0 - math.cos(a)) * K @ K


def close_polyline(steps, frames, gap_target, L, iterations=6):
    """Make the element vectors ``steps`` (n, 3) sum to ``gap_target`` (3,) by turning the
    interior elements (and their ``frames`` (n, 3, 3), in place) through a smooth rotation
    field φ(s) = Σ c_aj sin(jπs/L) e_a, j = 1, 2 (least-norm c). Why: a PyElastica clamp keeps
    its end element along the clamp, so summing rodfmu's element vectors from s = 0 misses the
    far clamp by O(ds²) (4 cm at 32 elements); turning elements (rather than stretching them)
    changes no strain, only the shape, smoothly and by O(ds²)."""
    n = steps.shape[0]
    s = (np.arange(n) + 0.5) * L / n
    shapes = np.array([np.sin(np.pi * s / L), np.sin(2.0 * np.pi * s / L)])
    shapes[:, [0, -1]] = 0.0                               # the clamped end elements stay
    axes = np.eye(3)
    for _ in range(iterations):
        gap = gap_target - steps.sum(axis=0)
        if np.linalg.norm(gap) < 1e-13 * L:
            break
        J = np.column_stack([np.cross(axes[a], steps).T @ shapes[j] for a in range(3) for j in range(2)])
        c = np.linalg.lstsq(J, gap, rcond=None)[0].reshape(3, 2)
        phi = (c @ shapes).T                               # (n, 3)
        for k in range(1, n - 1):
            Q = _rotation(phi[k])
            steps[k] = Q @ steps[k]
            frames[k] = Q @ frames[k]
    return steps, frames


# --- external forcing: follower force and Morison drag (numba kernels, PyElastica's style) ----
@njit(cache=True)
def _follower(F, tangents, rest_lengths, out):
    for k in range(rest_lengths.size):
        for i in range(3):
            g = -0.5 * F * rest_lengths[k] * tangents[i, k]
            out[i, k] += g
            out[i, k + 1] += g


@njit(cache=True)
def _morison(c_n, c_t, velocity, tangents, rest_lengths, out):
    for k in range(rest_lengths.size):
        vt = 0.0
        v = np.empty(3)
        for i in range(3):
            v[i] = 0.5 * (velocity[i, k] + velocity[i, k + 1])
            vt += v[i] * tangents[i, k]
        vn2 = 0.0
        for i in range(3):
            vn2 += (v[i] - vt * tangents[i, k]) ** 2
        vn = math.sqrt(vn2)
        for i in range(3):
            vni = v[i] - vt * tangents[i, k]
            g = -0.5 * rest_lengths[k] * (c_n * vn * vni + c_t * abs(vt) * vt * tangents[i, k])
            out[i, k] += g
            out[i, k + 1] += g


class FollowerForce(ea.NoForces):
    """Distributed follower force: density F [N/m] along −t̂ (toward s = 0 for F > 0)."""

    def __init__(self, F: float):
        super().__init__()
        self.F = float(F)

    def apply_forces(self, system, time=0.0):
        _follower(self.F, system.tangents, system.rest_lengths, system.external_forces)


class MorisonDrag(ea.NoForces):
    """Paper eq. (7): −½ρ_f d [C⊥ |v⊥| v⊥ + π C∥ |v∥| v∥] per unit length, on element velocities."""

    def __init__(self, rho_f: float, d: float, C_n: float, C_t: float):
        super().__init__()
        self.c_n = 0.5 * rho_f * d * C_n
        self.c_t = 0.5 * rho_f * d * math.pi * C_t

    def apply_forces(self, system, time=0.0):
        _morison(self.c_n, self.c_t, system.velocity_collection, system.tangents,
                 system.rest_lengths, system.external_forces)


class MidSpanRecorder(ea.CallBackBaseClass):
    """Every ``every`` steps: time and the mid-span node's position (n_elems even)."""

    def __init__(self, every: int, store: dict):
        super().__init__()
        self.every, self.store = every, store

    def make_callback(self, system, time, current_step):
        if current_step % self.every == 0:
            self.store["t"].append(float(time))
            self.store["r_mid"].append(system.position_collection[:, system.n_elems // 2].copy())


class _Simulator(ea.BaseSystemCollection, ea.Constraints, ea.Forcing, ea.CallBacks):
    pass


def build(snap: dict, scene, n_elems: int, stiffness: float, every: int):
    """A finalized PyElastica simulator of the flapping scene started from ``snap``.
    Returns (simulator, rod, store of recorded samples)."""
    rod_p, fluid = scene.rod, scene.fluid
    if n_elems % 2:
        raise ValueError(f"n_elems must be even (a node at mid-span), got {n_elems}")
    E, G, S = section_stiffness(rod_p, stiffness)
    pos, directors, vel, omega = map_state(snap, n_elems, S)
    r = 0.5 * rod_p.d
    density = rod_p.m / (math.pi * r * r)
    # Built unstrained along d3 (rest lengths L/n, masses, inertias), then strained in place.
    l0 = rod_p.L / n_elems
    straight = np.hstack([pos[:, :1], pos[:, :1] + l0 * np.cumsum(directors[2], axis=1)])
    rod = ea.CosseratRod.straight_rod(n_elems, pos[:, 0].copy(), np.array([0.0, 0.0, 1.0]),
                                      np.array([1.0, 0.0, 0.0]), rod_p.L, r, density,
                                      youngs_modulus=E, shear_modulus=G,
                                      position=straight, directors=directors)
    for i in range(3):
        rod.shear_matrix[i, i, :] = S[i]
    rod.position_collection[:] = pos
    rod.velocity_collection[:] = vel
    rod.omega_collection[:] = omega
    sim = _Simulator()
    sim.append(rod)
    sim.constrain(rod).using(ea.FixedConstraint, constrained_position_idx=(0, -1),
                             constrained_director_idx=(0, -1))
    sim.add_forcing_to(rod).using(FollowerForce, F=scene.loads.F)
    if fluid.drag == "morison":
        sim.add_forcing_to(rod).using(MorisonDrag, rho_f=fluid.rho_f, d=rod_p.d,
                                      C_n=fluid.C_n, C_t=fluid.C_t)
    elif fluid.drag != "none":
        raise ValueError(f"fluid.drag = {fluid.drag!r}: only 'morison' or 'none' here")
    store = {"t": [], "r_mid": []}
    sim.collect_diagnostics(rod).using(MidSpanRecorder, every=every, store=store)
    sim.finalize()
    return sim, rod, store


def run(snap: dict, scene, n_elems: int, stiffness: float, dt: float, t_end: float,
        sample_dt: float = 0.005, blowup: float = 100.0) -> dict:
    """Integrate from ``snap['t']`` to ``t_end`` [s] with PositionVerlet steps ``dt`` [s].

    Returns t, x_mid, cpu and wall [s], steps, stable (False at the first non-finite or
    faster-than-``blowup`` m/s node, where the run stops)."""
    every = max(1, int(round(sample_dt / dt)))
    sim, rod, store = build(snap, scene, n_elems, stiffness, every)
    stepper = ea.PositionVerlet()
    n = int(math.ceil((t_end - snap["t"]) / dt - 1e-9))
    t = np.float64(snap["t"])
    stable, check = True, max(1, int(round(0.01 / dt)))
    c0, w0 = time.process_time(), time.perf_counter()
    for i in range(n):
        t = stepper.step(sim, t, dt)
        if i % check == 0 and not np.max(np.abs(rod.velocity_collection)) < blowup:
            stable = False
            break
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    r_mid = np.array(store["r_mid"]).reshape(-1, 3)
    return {"t": np.array(store["t"]), "x_mid": r_mid[:, 0], "cpu": cpu, "wall": wall, "steps": i + 1,
            "stable": stable and bool(np.all(np.isfinite(r_mid)))}


def largest_stable_dt(snap, scene, n_elems, stiffness, dt_lo, dt_hi, probe_time=0.05,
                      rtol=0.1):
    """Bisect (geometrically) the largest PositionVerlet step that stays bounded over
    ``probe_time`` [s]; ``dt_lo`` must be stable. Returns (dt_stable, dt_unstable, probes),
    probes = [(dt, stable, CPU s per step)]."""
    probes = []

    def ok(dt):
        res = run(snap, scene, n_elems, stiffness, dt, snap["t"] + probe_time, sample_dt=1.0)
        probes.append((dt, res["stable"], res["cpu"] / res["steps"]))
        return res["stable"]

    if not ok(dt_lo):
        raise RuntimeError(f"PyElastica step {dt_lo:g} s is already unstable")
    while ok(dt_hi):
        dt_lo, dt_hi = dt_hi, 2.0 * dt_hi
    while dt_hi / dt_lo > 1.0 + rtol:
        mid = math.sqrt(dt_lo * dt_hi)
        if ok(mid):
            dt_lo = mid
        else:
            dt_hi = mid
    return dt_lo, dt_hi, probes


def stiff_dt_estimate(rod, stiffness: float) -> float:
    """2/ω of PyElastica's stiffest element mode (shear against rotary inertia of one element:
    ω² = α G A / (ρ I) = 4 α G / (ρ r²)) [s]; the axial wave at ds is slower for these rods."""
    r = 0.5 * rod.d
    E, G, S = section_stiffness(rod, stiffness)
    rho = rod.m / (math.pi * r * r)
    return 2.0 / math.sqrt(S[0] / (rho * math.pi * r ** 4 / 4.0))
