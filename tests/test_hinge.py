"""The hinge end: v = 0, turning only about the section's a2 axis, no moment about it.

Oracles: Euler's buckling loads of a column clamped at s = 0 and hinged at s = L under axial
end compression — in the hinge plane (e1–e3, turning about a2) the hinge is a pin and the load
is the clamped–pinned (β L)² EI/L² with tan β L = β L (20.19 EI/L²); out of that plane it is
a clamp for bending and torsion and the load is the clamped–clamped 4π² EI/L². A ball joint
(pinned end) gives 20.19 EI/L² in both planes. The loads are the smallest compressions P at
which the static problem of the straight rod, linearised, becomes singular in one plane: a
generalized eigenproblem in P of the solver's own static Jacobian (box rows, end rows, the far
support's position-level rows), whose error must fall at the box scheme's second order in N;
the compression of the HF base state at a tiny slack is the same in-plane load.
Then the base state HF: the planar problem of a hinge is the pin's, so the HF state is the PF
state (checked against an independent shooting solver in test_base_state.py), but the hinge
also holds the rotation about e3 that a ball joint leaves neutral. And the hinge holds its
axis, at either end, during violent motion.

``.venv/bin/python tests/test_hinge.py`` prints the buckling loads against N, and the HF and PF
base states' smallest singular values and slowest frequencies (the numbers in docs/supports.md).
"""
import math

import numpy as np
import pytest
import scipy.linalg
from scipy.optimize import brentq

from rodfmu import End, Fluid, Loads, Numerics, Outputs, Perturbation, Rod, Scene, Simulation
from rodfmu.base_state import base_state, static_jacobian
from rodfmu.core import layout as lay
from rodfmu.core.kinematics import rotate

ROD = Rod()
BETA_L = brentq(lambda b: math.tan(b) - b, 4.0, 4.6)      # clamped–pinned: tan βL = βL
EXACT = {"pinned": BETA_L ** 2, "clamped": 4.0 * math.pi ** 2}   # P L²/EI
# The two bending planes of the straight rod: (κ about the normal of the plane, shear force
# in it). In-plane: the e1–e3 plane, turning about a2 (the hinge axis); out: the e2–e3 plane.
PLANES = {"in": (lay.KAP + 1, lay.FRC), "out": (lay.KAP, lay.FRC + 1)}
NS = (16, 32, 64)


def buckling_load(ends, plane, N, rod=ROD):
    """Smallest P L²/EI > 0 at which the linearised static problem of the straight rod under
    axial compression P [N] (f = −P a3) is singular in ``plane``.

    The static Jacobian is affine in P (only κ × f involves it), A(P) = A0 + P A1; the
    columns of one bending plane and the rows that touch them form a square block that
    touches no other column (checked), so P is an eigenvalue of A0 x = −P A1 x on it."""
    y = np.zeros((N + 1, lay.NVAR))
    A0 = static_jacobian(ends, rod, y)
    y[:, lay.FRC + 2] = -1.0                       # P = 1 N
    A1 = static_jacobian(ends, rod, y) - A0
    cols = [lay.NVAR * k + c for k in range(N + 1) for c in PLANES[plane]]
    rows = np.flatnonzero(np.abs(A0[:, cols]).sum(1) + np.abs(A1[:, cols]).sum(1))
    others = np.setdiff1d(np.arange(A0.shape[1]), cols)
    assert not np.any(A0[np.ix_(rows, others)]) and not np.any(A1[np.ix_(rows, others)])
    assert len(rows) == len(cols)                  # 2N box rows + 2 far support/end rows
    lam = scipy.linalg.eigvals(A0[np.ix_(rows, cols)], -A1[np.ix_(rows, cols)])
    lam = lam[np.isfinite(lam)]
    lam = lam[(lam.real > 0) & (np.abs(lam.imag) < 1e-9 * np.abs(lam))].real
    return float(lam.min()) * rod.L ** 2 / rod.EI


# (ends code, plane, the classical column it is)
COLUMNS = [("HF", "in", "pinned"), ("HF", "out", "clamped"),
           ("PF", "in", "pinned"), ("PF", "out", "pinned")]


@pytest.mark.parametrize("ends, plane, column", COLUMNS)
def test_euler_load_in_and_out_of_the_hinge_plane_at_second_order(ends, plane, column):
    loads = np.array([buckling_load(ends, plane, N) for N in NS])
    err = loads - EXACT[column]
    orders = np.log2(err[:-1] / err[1:])
    # measured: orders 2.013, 2.003 (pin-like plane), 2.024, 2.006 (clamp-like plane)
    assert np.all(err > 0) and np.all(np.abs(orders - 2.0) < 0.05), (loads, orders)
    # Richardson: with the observed order 2, (4 P_64 − P_32)/3 is left with the O(N⁻⁴)
    # remainder only, far below the error at N = 64 (8.6e-4 and 1.6e-3 relative): measured
    # 2.6e-6 and 8.8e-6 relative, 0.3 % and 0.55 % of it; the bound is 2 % of it
    extrapolated = (4.0 * loads[-1] - loads[-2]) / 3.0
    assert abs(extrapolated / EXACT[column] - 1.0) < 0.02 * abs(err[-1]) / EXACT[column]


def test_hf_base_state_at_tiny_slack_carries_the_discrete_euler_load():
    """The other route to the in-plane load: the compression of the HF base state as the slack
    goes to zero is the N = 16 eigenvalue above. Near onset an Euler column's load rises
    linearly in the slack, P/P_cr − 1 = c·slack with c of order one (1/2 for a pinned–pinned
    column), so at slack 1e-4 the two agree to well within 1e-4 (measured 4.0e-5)."""
    N, slack = 16, 1e-4
    bs = base_state("HF", slack, N=N, cache=None)
    P = -bs.end_loads["F0"][2] * ROD.L ** 2 / ROD.EI
    assert bs.branch == "planar"
    assert 0.0 < P / buckling_load("HF", "in", N) - 1.0 < slack


def _a2(q):
    out = np.empty(3)
    rotate(np.ascontiguousarray(q), np.array([0.0, 1.0, 0.0]), out)
    return out


def test_hf_base_state_is_the_pf_state_with_the_rotation_about_e3_held():
    N, slack = 16, 0.3
    hf = base_state("HF", slack, N=N, cache=None)
    pf = base_state("PF", slack, N=N, cache=None)
    assert hf.branch == "planar" and hf.stability["stable"]
    assert hf.stability["neutral"] == 0 and pf.stability["neutral"] > 0
    scale = np.abs(pf.state).max(axis=0) + 1e-300
    assert np.abs((hf.state - pf.state) / scale).max() < 1e-9
    # the static Jacobian: PF keeps the neutral rotation about e3 (one zero singular value),
    # the hinge holds it (measured: smallest 5.0e-5 of the largest; `python tests/test_hinge.py`)
    sv_hf = np.linalg.svd(static_jacobian("HF", hf.rod, hf.state), compute_uv=False)
    sv_pf = np.linalg.svd(static_jacobian("PF", pf.rod, pf.state), compute_uv=False)
    assert sv_pf[-1] < 1e-12 * sv_pf[0] and sv_hf[-1] > 1e-6 * sv_hf[0]
    # reactions balance, the far end sits where asked, no moment about the hinge
    r, L, loads = hf.centerline, hf.rod.L, hf.end_loads
    P = np.linalg.norm(loads["F0"])
    assert np.abs(loads["F0"] + loads["FL"]).max() < 1e-10 * P
    moment = loads["M0"] + loads["ML"] + np.cross(r[-1] - r[0], loads["FL"])
    assert np.abs(moment).max() < 1e-10 * P * L
    assert np.abs(r[-1] - r[0] - [0.0, 0.0, L * (1.0 - slack)]).max() < 1e-11 * L
    assert abs(loads["ML"][1]) < 1e-10 * P * L


def _run_kicked(scene, state, steps):
    sim = Simulation(scene, state=state, rates=None if state is None else np.zeros_like(state))
    start_r, start_q = sim.centerline(), sim.frames()
    sim.run()
    return sim, start_r, start_q


@pytest.mark.parametrize("ends", ["HF", "PF"])
def test_far_hinge_is_held_and_turns_only_about_its_axis_during_violent_motion(ends):
    """A kick across both planes far past flapping onset. The far end stays on its support;
    a hinge keeps its axis a2 along e2 while it turns about it; the end rows that fix κ
    (hinge: κ2 = 0; ball joint: κ = 0) hold after every step, projection included."""
    N, steps, dt = 16, 600, 0.005
    bs = base_state(ends, 0.3, N=N, cache=None)
    scene = bs.scene(fluid=Fluid(drag="morison"), loads=Loads(F=30.0),
                     numerics=Numerics(N=N, dt=dt),
                     perturbation=Perturbation(amplitude=2.0, angle=0.7, duration=0.5),
                     outputs=Outputs(shape=True, state=True), t_end=steps * dt)
    sim, r0, q0 = _run_kicked(scene, bs.state, steps)
    res, L = sim.results, bs.rod.L
    shapes, quats, states = res["centerline"], res["quaternions"], res["state"]
    assert np.abs(shapes[:, :, 1]).max() > 0.05 * L                       # out of plane too
    assert np.abs(shapes[:, -1, :] - r0[-1]).max() < 1e-12 * L            # position held
    a3 = np.array([_a3(q) for q in quats[:, -1]])
    assert np.abs(a3 - _a3(q0[-1])).max() > 0.05                         # the end turned
    far = states[:, -1]
    if ends == "HF":
        a2 = np.array([_a2(q) for q in quats[:, -1]])
        assert np.abs(a2 - [0.0, 1.0, 0.0]).max() < 1e-12                # axis held
        assert np.abs(far[:, [lay.OMG, lay.OMG + 2]]).max() < 1e-12 / ROD.time_scale
        assert np.abs(far[:, lay.KAP + 1]).max() < 1e-12 / L
    else:
        assert np.abs(far[:, lay.KAP:lay.KAP + 3]).max() < 1e-12 / L


def _a3(q):
    out = np.empty(3)
    rotate(np.ascontiguousarray(q), np.array([0.0, 0.0, 1.0]), out)
    return out


def test_hinge_at_s0_turns_only_about_its_axis():
    """A hinged–free rod, kicked across both planes: the s = 0 section stays at the origin
    with a2 along e2 (its pose is tracked from v, ω at s = 0) while it swings about a2."""
    N, steps, dt = 16, 200, 0.005
    scene = Scene(start=End("hinge"), end=End("free"), fluid=Fluid(drag="morison"),
                  numerics=Numerics(N=N, dt=dt),
                  perturbation=Perturbation(amplitude=0.5, angle=0.7, duration=0.5),
                  outputs=Outputs(shape=True), t_end=steps * dt)
    sim, r0, q0 = _run_kicked(scene, None, steps)
    res, L = sim.results, scene.rod.L
    shapes, quats = res["centerline"], res["quaternions"]
    assert np.abs(shapes[:, 0, :] - r0[0]).max() < 1e-12 * L
    assert np.abs(np.array([_a2(q) for q in quats[:, 0]]) - [0.0, 1.0, 0.0]).max() < 1e-12
    assert np.abs(np.array([_a3(q) for q in quats[:, 0]]) - [0.0, 0.0, 1.0]).max() > 1e-3
    assert np.abs(shapes[:, -1, 1]).max() > 1e-3 * L                      # bent out of plane


def test_hinge_scene_from_toml_and_cli(tmp_path, monkeypatch):
    monkeypatch.setenv("RODFMU_CACHE_DIR", str(tmp_path / "cache"))
    from rodfmu.cli import main
    scene = 't_end = 0.05\n[start]\nkind = "clamped"\n[end]\nkind = "hinge"\n' \
            '[numerics]\nN = 8\ndt = 0.01\n'
    (tmp_path / "plain.toml").write_text(scene)
    assert Scene.from_toml(tmp_path / "plain.toml").end == End("hinge")
    path = tmp_path / "hinge.toml"
    path.write_text(scene + '[base_state]\nslack = 0.3\n')          # HF, from its base state
    out = tmp_path / "hinge.h5"
    assert main(["run", str(path), "-o", str(out), "-q"]) == 0
    assert out.exists()


def test_fmu_bc_hf_starts_from_the_hf_base_state(tmp_path):
    """The FMU's one call into base states (ends = 4, HF) gives the API's HF state."""
    import rodfmu
    from rodfmu.fmu.slave import BC_CHOICES, initial_state
    from rodfmu.scene import END_CODES
    assert [code for code, _ in BC_CHOICES] == list(END_CODES)
    state = initial_state(rodfmu, "HF", 0.3, ROD, 8, tmp_path)
    assert np.array_equal(state, base_state("HF", 0.3, N=8, cache=tmp_path).state)
    with pytest.raises(ValueError, match="slack must be > 0 for ends = 4"):
        initial_state(rodfmu, "HF", 0.0, ROD, 8, tmp_path)


if __name__ == "__main__":
    for ends in ("HF", "PF"):
        bs = base_state(ends, 0.3, N=16, cache=None)
        sv = np.linalg.svd(static_jacobian(ends, bs.rod, bs.state), compute_uv=False)
        print(f"{ends} base state, slack 0.3, N = 16: smallest singular values of the static "
              f"Jacobian / largest {sv[-1] / sv[0]:.2g}, {sv[-2] / sv[0]:.2g}; neutral modes "
              f"{bs.stability['neutral']}; slowest ω² [rad²/s²] planar "
              f"{bs.stability['planar'][0]:.4g}, out of plane "
              f"{bs.stability['out_of_plane'][0]:.4g}")
    for ends, plane, column in COLUMNS:
        loads = np.array([buckling_load(ends, plane, N) for N in (8,) + NS])
        err = loads - EXACT[column]
        print(f"{ends} {plane:3s} exact {EXACT[column]:.6f}  "
              + "  ".join(f"N={N}: {p:.6f}" for N, p in zip((8,) + NS, loads))
              + "  orders " + " ".join(f"{o:.3f}" for o in np.log2(err[:-1] / err[1:])))
