"""Short versions of the paper's results (full runs: examples/paper/*.py, docs/paper.md).

Coarse rods (N = 16) and short records, so that each test takes seconds. The oracles are the
paper's qualitative claims, checked on quantities the tests compute themselves:
- onset of planar flapping of a clamped–clamped (FF) rod: static below F_cr, flapping above it,
  with F_cr = 12.81 N/m at slack 0.3, N = 16 measured by bisection (docs/paper.md, bracket
  [12.75, 12.87] N/m); the test uses ±15 %, the spread of F_cr over N = 16…32 and dt;
- a pinned–clamped (PF) rod with the follower force toward the pin: no instability;
- a PF rod below onset: an out-of-plane kick does not take it out of its plane;
- a twisted FF base state swirls about e3, in the opposite sense when F is reversed (the base
  state is symmetric under the half turn that swaps the ends, which maps F to −F and the swirl
  about e3 to its opposite);
- a cantilever with a tip follower force flutters in a plane after an in-plane kick and whirls
  about e3 without reversing after a 3D kick (paper Fig. 8a).

Two claims of the paper are *not* reproduced by rodfmu (see docs/paper.md): PF flapping stays
planar (rodfmu's pinned end is a ball joint, and PF flapping whirls; kept as a strict xfail), and
periodic flips of the swirl (in rodfmu the time to the first flip grows like N², so no test
asserts a flip at a coarse N).
"""
import math

import numpy as np
import pytest

from rodfmu import Loads, Numerics, Outputs, Perturbation, Rod, Scene, Simulation
from rodfmu.base_state import base_state

ROD = Rod()
N = 16
F_CR_FF_03 = 12.81            # [N/m] FF, slack 0.3, N = 16, dt = 0.01 s (measured, see docstring)
KICK = dict(amplitude=0.01, duration=0.5)


def _run_base(ends, slack, F, plane, t_end, dt=0.01, shape=False, every=5):
    bs = base_state(ends, slack, rod=ROD, N=N)
    scene = bs.scene(loads=Loads(F=F), numerics=Numerics(N=N, dt=dt), t_end=t_end,
                     perturbation=Perturbation(plane=plane, **KICK),
                     outputs=Outputs(energies=True, end_loads=True, omega3_mid=True, shape=shape,
                                     every=every))
    return Simulation(scene, state=bs.state, rates=np.zeros_like(bs.state)).run(), bs


def _snaps_through(x):
    """The mid-span crosses the axis: the rod flaps from its buckled side to the other."""
    return bool(np.any(np.sign(x) != np.sign(x[0])))


def _out_of_plane(centerline):
    """Largest distance [m] of the nodes from the best plane containing e3, per sample."""
    xy = centerline[:, :, :2]
    return np.array([np.abs(p @ np.linalg.svd(p, full_matrices=False)[2][1]).max() for p in xy])


@pytest.mark.parametrize("factor, flaps", [(0.85, False), (1.15, True)], ids=["below", "above"])
def test_ff_planar_flapping_appears_above_f_cr_only(factor, flaps):
    res, _ = _run_base("FF", 0.3, factor * F_CR_FF_03, "in", t_end=60.0)
    t, x = res["t"], res["r_mid"][:, 0]
    assert _snaps_through(x) == flaps
    assert abs(res["r_mid"][:, 1]).max() == 0.0           # an in-plane kick stays in plane
    if not flaps:   # the disturbance dies out: the last 15 s move less than the first 15 s
        early, late = (t > 1.0) & (t < 15.0), t > 45.0
        assert np.ptp(x[late]) < 0.5 * np.ptp(x[early])


@pytest.mark.parametrize("F", [-10.0, -40.0])
def test_pf_follower_force_toward_the_pin_is_stable(F):
    res, _ = _run_base("PF", 0.3, F, "in", t_end=40.0)
    t, x = res["t"], res["r_mid"][:, 0]
    assert not _snaps_through(x)
    early, late = (t > 1.0) & (t < 10.0), t > 30.0
    assert np.ptp(x[late]) < 0.2 * np.ptp(x[early])


def test_pf_below_onset_stays_planar_under_out_of_plane_kick():
    res, _ = _run_base("PF", 0.3, 5.0, "out", t_end=20.0, shape=True, every=10)
    oop = _out_of_plane(res["centerline"])
    # the kick displaces the rod by ~1e-3 m; it must not grow (no out-of-plane instability)
    assert oop.max() < 1e-2
    assert oop[res["t"] > 10.0].max() <= 1.5 * oop[res["t"] <= 10.0].max()


@pytest.mark.xfail(strict=True, reason="paper: PF flapping stays planar; rodfmu's pinned end is "
                   "a ball joint and PF flapping whirls out of its plane (docs/paper.md)")
def test_pf_flapping_stays_planar_under_out_of_plane_kick():
    res, _ = _run_base("PF", 0.3, 20.0, "out", t_end=10.0, shape=True, every=10)
    assert _out_of_plane(res["centerline"]).max() < 0.1


def _swirl(F):
    res, bs = _run_base("FF", 0.65, F, "in", t_end=100.0, dt=0.02)
    t = res["t"]
    phi = np.unwrap(np.arctan2(res["r_mid"][:, 1], res["r_mid"][:, 0]))
    k = t >= 20.0                    # after the start-up transient of the sudden F
    return t[k], phi[k], res["omega3_mid"][k], res["E_twist"][k], bs


def test_twisted_ff_state_swirls_about_e3_and_reverses_with_f():
    t, phi, w3, e_t, bs = _swirl(2.0)
    assert bs.branch == "twisted"
    rate = np.polyfit(t, phi, 1)[0]
    assert abs(phi[-1] - phi[0]) > 2.0 * math.pi        # more than a turn in 80 s
    # the swirl keeps its sense: the azimuth never goes back by more than a few degrees
    back = np.maximum.accumulate(np.sign(rate) * phi) - np.sign(rate) * phi
    assert back.max() < math.radians(5.0)
    assert np.all(np.sign(w3) == np.sign(w3[0]))         # no flip in this record
    assert e_t.min() > 0.25 * bs.energies["E_twist"]      # still twisted
    t2, phi2, _, _, _ = _swirl(-2.0)
    rate2 = np.polyfit(t2, phi2, 1)[0]
    assert rate2 == pytest.approx(-rate, rel=1e-3)   # exact symmetry, up to the base state's residual


def _cantilever(P, planes, t_end):
    """Tip follower force P; kicks in ``planes`` one after the other (a new Simulation, whose
    clock restarts at 0, for each kick after the first)."""
    def scene(plane, t):
        return Scene.with_ends("CF", rod=ROD, loads=Loads(P_tip=P), t_end=t,
                               numerics=Numerics(N=N, dt=0.01),
                               perturbation=Perturbation(plane=plane, **KICK),
                               outputs=Outputs(energies=False, end_loads=False, omega3_mid=True,
                                               shape=True, every=5))
    sim = Simulation(scene(planes[0], KICK["duration"] if len(planes) > 1 else t_end))
    sim.run()
    if len(planes) > 1:
        sim = Simulation(scene(planes[1], t_end - KICK["duration"]), state=sim.y, rates=sim.yd)
        sim.run()
    res = sim.results
    return res["t"], res["centerline"][:, -1, :], res["omega3_mid"]


P_CAPTION = 20.2 * math.pi ** 2 * ROD.EI / (4.0 * ROD.L ** 2)   # paper Fig. 8 caption, 2.5 × Beck


def test_cantilever_tip_follower_flaps_in_plane_after_planar_kick():
    t, tip, _ = _cantilever(P_CAPTION, ["in"], t_end=30.0)
    x = tip[t > 10.0, 0]
    assert np.all(tip[:, 1] == 0.0)
    assert np.sum(np.diff(np.sign(x)) != 0) >= 4          # flaps through the axis repeatedly
    assert np.ptp(x) > 0.5 * ROD.L                         # large amplitude (limit cycle)


def test_cantilever_tip_follower_whirls_without_flips_after_3d_kick():
    t, tip, w3 = _cantilever(P_CAPTION, ["in", "out"], t_end=30.0)
    k = t > 15.0
    phi = np.unwrap(np.arctan2(tip[k, 1], tip[k, 0]))
    radius = np.hypot(tip[k, 0], tip[k, 1])
    assert np.all(np.sign(np.diff(phi)) == np.sign(phi[-1] - phi[0]))   # never turns back
    assert abs(phi[-1] - phi[0]) > 4.0 * math.pi                        # > 2 turns in 15 s
    assert radius.max() < 1.1 * radius.min()                            # a steady whirl
    assert np.all(np.sign(w3[k]) == np.sign(w3[k][0]))
