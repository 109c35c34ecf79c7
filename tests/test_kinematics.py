"""The discrete rod's frames and centerline (Cayley map per cell) and the supports held at position level.

Oracles: the exact helix of a rod of constant curvature (second-order convergence of the
rebuild), the support constraints themselves (a clamped, pinned or sliding far end stays on
its support to round-off during a large 3D motion, not only up to O(ds²)), and the rebuild's
defining property that every static box cell conserves the global internal force.
"""
import numpy as np
import pytest

from rodfmu import End, Fluid, Loads, Numerics, Perturbation, Scene, Simulation
from rodfmu.core.kinematics import reconstruct, rotate


def _kbar(y):
    """κ̄ (N, 3) [1/m]: the cell strains of the box rows."""
    return 0.5 * (y[1:, :3] + y[:-1, :3])


def _helix(kappa, s):
    """Exact r(s), R(s) of a rod with constant body-frame κ from r = 0, R = I (Rodrigues)."""
    k = np.linalg.norm(kappa)
    K = np.array([[0, -kappa[2], kappa[1]], [kappa[2], 0, -kappa[0]], [-kappa[1], kappa[0], 0]])
    R = np.eye(3) + np.sin(s * k) / k * K + (1 - np.cos(s * k)) / k ** 2 * K @ K
    integral = s * np.eye(3) + (1 - np.cos(s * k)) / k ** 2 * K + (s - np.sin(s * k) / k) / k ** 2 * K @ K
    return integral @ np.array([0.0, 0.0, 1.0]), R


def _rebuild(kappa, N, L=1.0):
    y = np.zeros((N + 1, 12))
    y[:, :3] = kappa
    q, r = np.empty((N + 1, 4)), np.empty((N + 1, 3))
    reconstruct(_kbar(y), L / N, np.array([1.0, 0, 0, 0]), np.zeros(3), q, r)
    a3 = np.empty(3)
    rotate(q[-1], np.array([0.0, 0.0, 1.0]), a3)
    return r[-1], a3


def test_rebuild_of_a_helix_converges_at_second_order():
    kappa = np.array([1.1, -2.0, 3.0])            # bent and twisted: a helix, 2.5 turns of frame
    r_exact, R_exact = _helix(kappa, 1.0)
    errors = []
    for N in (16, 32, 64, 128):
        r, a3 = _rebuild(kappa, N)
        errors.append(np.linalg.norm(r - r_exact) + np.linalg.norm(a3 - R_exact[:, 2]))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(np.abs(orders - 2.0) < 0.05), orders


def _violent(end_kind, N=16, steps=600):
    """Large out-of-plane swings of a rod whose far end is `end_kind`, from a straight start
    (sliding) or from a buckled base state (clamped, pinned), with drag and follower force."""
    from rodfmu.base_state import base_state
    if end_kind == "sliding":
        scene = Scene(start=End("clamped"), end=End("sliding"), fluid=Fluid(drag="morison"),
                      loads=Loads(F=0.5), numerics=Numerics(N=N, dt=0.005),
                      perturbation=Perturbation(amplitude=20.0, plane="out", duration=1.0),
                      outputs=Outputs_shape(), t_end=steps * 0.005)
        sim = Simulation(scene)
    else:
        bs = base_state("FF" if end_kind == "clamped" else "PF", 0.3, N=N)
        scene = bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=30.0),
                         numerics=Numerics(N=N, dt=0.005),
                         perturbation=Perturbation(amplitude=2.0, plane="out", duration=0.5),
                         outputs=Outputs_shape(), t_end=steps * 0.005)
        sim = Simulation(scene, state=bs.state, rates=np.zeros_like(bs.state))
    start_r, start_q = sim.centerline(), sim.frames()
    sim.run()
    return sim, start_r, start_q


def Outputs_shape():
    from rodfmu import Outputs
    return Outputs(shape=True)


@pytest.mark.parametrize("end_kind", ["clamped", "pinned", "sliding"])
def test_far_support_is_held_to_round_off_during_violent_motion(end_kind):
    sim, r0, q0 = _violent(end_kind)
    res = sim.results
    shapes = res["centerline"]
    assert np.abs(shapes - r0[None]).max() > 0.2 * sim.scene.rod.L        # it really moved
    L = sim.scene.rod.L
    far = shapes[:, -1, :] - r0[-1]
    assert np.abs(shapes[:, 0, :] - r0[0]).max() < 1e-14 * L               # s = 0 clamp
    if end_kind == "sliding":
        assert np.abs(far[:, :2]).max() < 1e-12 * L                       # slides along e3 only
    else:
        assert np.abs(far).max() < 1e-12 * L
    if end_kind != "pinned":                                              # frame held too
        assert np.abs(res["quaternions"][:, -1, :] - q0[-1]).max() < 1e-12


def test_static_cell_conserves_the_global_internal_force():
    """LM box row at rest, no load: (I + x̂) f_{j+1} = (I − x̂) f_j ⇒ R_{j+1} f_{j+1} = R_j f_j."""
    rng = np.random.default_rng(3)
    N, ds = 7, 0.13
    y = np.zeros((N + 1, 12))
    y[:, :3] = rng.normal(size=(N + 1, 3))
    y[0, 9:12] = rng.normal(size=3)
    for j in range(N):
        x = 0.25 * ds * (y[j, :3] + y[j + 1, :3])
        X = np.array([[0, -x[2], x[1]], [x[2], 0, -x[0]], [-x[1], x[0], 0]])
        y[j + 1, 9:12] = np.linalg.solve(np.eye(3) + X, (np.eye(3) - X) @ y[j, 9:12])
    q, r = np.empty((N + 1, 4)), np.empty((N + 1, 3))
    reconstruct(_kbar(y), ds, np.array([1.0, 0, 0, 0]), np.zeros(3), q, r)
    F = np.array([_rot(q[k], y[k, 9:12]) for k in range(N + 1)])
    assert np.abs(F - F[0]).max() < 1e-14 * np.abs(F[0]).max() * 10


def _rot(q, v):
    out = np.empty(3)
    rotate(q, np.ascontiguousarray(v), out)
    return out
