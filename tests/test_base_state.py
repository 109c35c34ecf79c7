"""Base states against the exact elastica, an independent shooting solver, and stability facts.

Oracles written here: the FF elastica in closed form (complete elliptic
integrals), a shooting solution of the planar PF elastica (scipy ODE + root
finding), the Euler loads, order-2 convergence in N, and the paper's
secondary bifurcation (slack ≈ 0.60 at A = 0.8, later for larger A).
"""
import math

import h5py
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq, fsolve
from scipy.special import ellipe, ellipk

from rodfmu import Fluid, Outputs, Rod, Scene, Simulation
from rodfmu import base_state as bsm
from rodfmu.base_state import base_state, planar_equilibrium, stability, static_residual
from rodfmu.io import atomic_h5

ROD = Rod()
P_SCALE = ROD.EI / ROD.L ** 2


def _end_force(ends, slack, N):
    """F0 (global) of the planar equilibrium: the force the rod exerts on the s = 0 clamp."""
    y, _ = planar_equilibrium(ends, slack, ROD, N)
    scene = Scene.with_ends(ends, fluid=Fluid(drag="none"), numerics=bsm.Numerics(N=N))
    return Simulation(scene, state=y, rates=np.zeros_like(y)).outputs()["F0"]


def _ff_elastica_load(slack):
    """P L²/EI = 16 K(m)², slack = 2 (1 − E(m)/K(m))."""
    m = brentq(lambda m: 2 * (1 - ellipe(m) / ellipk(m)) - slack, 1e-12, 1 - 1e-12)
    return 16 * ellipk(m) ** 2 * P_SCALE


def _pf_shooting(slack):
    """Planar elastica, clamped at s = 0, pinned on the axis at s = L: (axial P, transverse H).

    x along e3, z along e1, θ from e3 toward e1; internal force n = (n_x, n_z) is
    uniform; EI θ'' + cos θ n_z − sin θ n_x = 0; θ(0) = 0, θ'(L) = 0, z(L) = 0,
    x(L) = L (1 − slack).
    """
    L, EI = ROD.L, ROD.EI

    def ends(p):
        nx, nz, k0 = p
        rhs = lambda s, u: [math.cos(u[2]), math.sin(u[2]), u[3],
                            -(math.cos(u[2]) * nz - math.sin(u[2]) * nx) / EI]
        u = solve_ivp(rhs, (0, L), [0, 0, 0, k0], rtol=1e-12, atol=1e-12).y[:, -1]
        return [u[3] * L, u[1] / L, u[0] / L - (1 - slack)]

    best = None
    for k0 in (2.0, 1.0, 0.5):          # initial curvature guesses [1/m]; keep the buckled root
        sol, info, ok, _ = fsolve(ends, [-20 * P_SCALE, 4 * P_SCALE, k0 / L], full_output=True,
                                  xtol=1e-13)
        if ok == 1 and np.abs(ends(sol)).max() < 1e-10:
            best = sol
            break
    assert best is not None, "shooting failed"
    return -best[0], abs(best[1])


@pytest.mark.parametrize("slack", [0.05, 0.3, 0.5])
def test_ff_planar_branch_matches_elastica(slack):
    P = -_end_force("FF", slack, N=96)[2]
    assert abs(P / _ff_elastica_load(slack) - 1) < 2e-3


@pytest.mark.parametrize("slack", [0.1, 0.3, 0.5])
def test_pf_planar_branch_matches_shooting(slack):
    P_ref, H_ref = _pf_shooting(slack)
    F0 = _end_force("PF", slack, N=96)
    assert abs(-F0[2] / P_ref - 1) < 2e-3
    assert abs(abs(F0[0]) / H_ref - 1) < 2e-3


@pytest.mark.parametrize("ends, critical", [("FF", 4 * math.pi ** 2), ("PF", 20.19)])
def test_onset_loads_as_slack_vanishes(ends, critical):
    """Euler loads 4π² EI/L² (FF) and 20.19 EI/L² (PF: tan kL = kL); P ≈ P_cr (1 + O(slack))."""
    P = -_end_force(ends, 1e-3, N=96)[2]
    assert abs(P / (critical * P_SCALE) - 1) < 2e-3


def test_end_load_converges_at_order_two():
    exact = _ff_elastica_load(0.3)
    errors = [abs(-_end_force("FF", 0.3, N)[2] - exact) for N in (16, 32, 64)]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all((orders > 1.8) & (orders < 2.3)), orders


def test_ff_planar_and_stable_at_half_slack():
    bs = base_state("FF", 0.5, N=32, cache=None)
    assert bs.branch == "planar" and bs.stability["stable"]
    assert bs.energies["E_twist"] == 0.0 and np.abs(bs.centerline[:, 1]).max() == 0.0
    assert bs.residual < 1e-10


@pytest.fixture(scope="module")
def twisted():
    return base_state("FF", 0.65, N=32, cache=None)


def test_ff_twisted_past_secondary_bifurcation(twisted):
    assert twisted.branch == "twisted" and twisted.stability["stable"]
    assert twisted.energies["E_twist"] > 1.0                     # J; E_B ≈ 105 J
    assert np.abs(twisted.centerline[:, 1]).max() > 0.1          # out of the e1–e3 plane [m]
    assert twisted.residual < 1e-10


def test_twisted_state_stays_put_when_run(twisted):
    scene = twisted.scene(fluid=Fluid(drag="morison"), numerics=bsm.Numerics(N=32, dt=0.05),
                          t_end=20.0, outputs=Outputs(end_loads=False))
    sim = Simulation(scene, state=twisted.state, rates=np.zeros_like(twisted.state))
    sim.run()
    assert np.abs(sim.y[:, 3:9]).max() < 1e-8                    # velocities stay at round-off
    assert np.abs(sim.y - twisted.state).max() < 1e-8


def test_secondary_bifurcation_near_paper_value_and_later_for_stiffer_twist():
    """Paper: slack ≈ 0.60 at A = 0.8, increasing with A. At slack 0.63 the planar FF state
    is out-of-plane unstable for A = 0.8 and stable for A = 1.0."""
    assert 0.58 < bsm.secondary_bifurcation_slack(ROD, N=24, bracket=(0.55, 0.65), xtol=5e-3) < 0.62
    omega2 = {}
    for A in (0.8, 1.0):
        rod = Rod(A=A)
        y, _ = planar_equilibrium("FF", 0.63, rod, 24)
        omega2[A] = stability("FF", rod, y)["out_of_plane"][0]
    assert omega2[0.8] < 0 < omega2[1.0]


def test_pf_never_twists():
    bs = base_state("PF", 0.65, N=32, cache=None)
    assert bs.branch == "planar" and bs.stability["stable"]
    assert bs.energies["E_twist"] == 0.0


def test_pinned_end_sits_on_the_axis():
    bs = base_state("PF", 0.4, N=32, cache=None)
    r = bs.centerline
    assert np.abs(r[-1, :2]).max() < 1e-3 * ROD.L                # O(ds²) reconstruction
    assert abs(np.linalg.norm(r[-1] - r[0]) / ROD.L - 0.6) < 2e-3


def test_static_residual_detects_a_non_equilibrium():
    y, res = planar_equilibrium("FF", 0.3, ROD, 16)
    assert res < 1e-10
    y[:, 1] *= 1.01
    assert static_residual("FF", ROD, y) > 1e-4


# --- cache ------------------------------------------------------------------------------------------
def test_cache_hit_is_bit_identical(tmp_path):
    a = base_state("FF", 0.2, N=16, cache=tmp_path)
    files = list((tmp_path / "base_states").glob("*.h5"))
    assert len(files) == 1
    mtime = files[0].stat().st_mtime_ns
    b = base_state("FF", 0.2, N=16, cache=tmp_path)
    assert files[0].stat().st_mtime_ns == mtime                  # read, not rewritten
    assert np.array_equal(a.state, b.state) and a.state.tobytes() == b.state.tobytes()
    c = base_state("FF", 0.2, N=20, cache=tmp_path)              # N is part of the key
    assert c.state.shape == (21, 12)


def test_corrupt_cache_is_rebuilt(tmp_path):
    a = base_state("FF", 0.2, N=16, cache=tmp_path)
    path = next((tmp_path / "base_states").glob("*.h5"))
    with h5py.File(path, "r+") as fh:
        fh["state"][3, 1] += 1.0                                 # silent corruption
    b = base_state("FF", 0.2, N=16, cache=tmp_path)
    assert np.array_equal(a.state, b.state)
    path.write_bytes(b"not an hdf5 file")                        # torn file
    c = base_state("FF", 0.2, N=16, cache=tmp_path)
    assert np.array_equal(a.state, c.state)


def test_killed_write_leaves_no_partial_file(tmp_path):
    target = tmp_path / "x.h5"
    with pytest.raises(KeyboardInterrupt):
        with atomic_h5(target) as fh:
            fh.create_dataset("a", data=np.arange(10))
            raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("kwargs, field", [
    ({"ends": "CF", "slack": 0.3}, "ends"), ({"ends": "FF", "slack": 0.9}, "slack"),
    ({"ends": "FF", "slack": float("nan")}, "slack"), ({"ends": "FF", "slack": 0.3, "N": 2}, "N"),
])
def test_bad_arguments_are_refused(kwargs, field):
    with pytest.raises(ValueError, match=field):
        base_state(cache=None, **kwargs)


def test_unwritable_cache_still_returns_the_state(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")                                      # a file where a folder should be
    with pytest.warns(RuntimeWarning, match="not cached"):
        bs = base_state("FF", 0.2, N=16, cache=blocker)
    assert bs.residual < 1e-10


def test_make_clean_lists_the_numba_files_and_keeps_the_base_states(tmp_path, monkeypatch):
    # `make clean` deletes rodfmu.io.numba_cache_files(): the package's and the FMU bundles'
    # numba files, never a cached base state
    from rodfmu.io import numba_cache_files
    monkeypatch.setenv("RODFMU_CACHE_DIR", str(tmp_path))
    kernel = tmp_path / "bundle-x" / "pkg" / "core" / "__pycache__" / "k.f-1.py311.nbi"
    kernel.parent.mkdir(parents=True)
    kernel.write_bytes(b"")
    state = tmp_path / "base_states" / "abc.h5"
    state.parent.mkdir()
    state.write_bytes(b"")
    files = numba_cache_files()
    assert kernel in files and state not in files
    assert all(p.suffix in (".nbi", ".nbc") and p.parent.name == "__pycache__" for p in files)


@pytest.mark.parametrize("ends, slack", [("FF", 0.65), ("FF", 0.3), ("PF", 0.4)])
def test_sparse_stability_finds_the_slowest_modes_of_the_dense_one(ends, slack):
    """Above N = DENSE_EIG_MAX_N the stability analysis takes the SPARSE_MODES eigenvalues
    nearest 0 by shift-invert Arnoldi (ARPACK) instead of all of them by QZ (LAPACK): two
    independent eigensolvers of one problem, which must agree on the slowest ω² of both
    families, the neutral count and the verdict (here at N = 24, where QZ is cheap). They
    agree to 1e-6 relative: measured 7e-8 at most, at the sixth out-of-plane mode (the QZ's
    accuracy on this pencil with its many infinite eigenvalues), 1e-10 for the slowest."""
    from rodfmu import Rod
    from rodfmu.base_state import SPARSE_MODES, stability
    bs = base_state(ends, slack, rod=Rod(A=0.8), N=24)
    dense = stability(ends, bs.rod, bs.state)
    sparse = stability(ends, bs.rod, bs.state, modes=SPARSE_MODES)
    for family in ("planar", "out_of_plane"):
        assert np.allclose(sparse[family], dense[family], rtol=1e-6, atol=0.0), family
    assert (sparse["neutral"], sparse["stable"]) == (dense["neutral"], dense["stable"])


def test_a_twisted_base_state_is_the_same_whichever_sign_its_eigensolver_gives(monkeypatch):
    """The twisted state is reached by pushing the unstable planar state along its unstable
    mode, an eigenvector whose sign is the eigensolver's (it differs between machines), and
    the two signs settle into mirror images. Oracle: with the mode's sign flipped the base
    state is the same to 1e-9, and it is the mirror image of total twist ∫κ3 ds ≥ 0."""
    import rodfmu.base_state as module
    first = module.base_state("FF", 0.65, N=12, cache=None)
    real = module.stability

    def flipped(*args, **kwargs):
        out = real(*args, **kwargs)
        if out.get("unstable_mode") is not None:
            out["unstable_mode"] = -out["unstable_mode"]
        return out
    monkeypatch.setattr(module, "stability", flipped)
    second = module.base_state("FF", 0.65, N=12, cache=None)
    assert first.branch == second.branch != "planar"
    assert np.abs(first.state - second.state).max() <= 1e-9 * np.abs(first.state).max()
    k3 = first.state[:, 2]
    assert (k3.sum() - 0.5 * (k3[0] + k3[-1])) * first.rod.L / 12 > 1.0      # rad
