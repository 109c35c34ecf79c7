"""Every example scene shipped in the package (``rodfmu example NAME``) does what its name says.

Each file is run briefly as written (its rod, ends, base state, loads and kick), on a coarse
grid (N = 16; the files use N = 64) so that the whole module stays short, and its signature is
checked against what a scene of that name must show:

- a *flapping* scene starts from a base state, an equilibrium at F = 0: with the file's F the
  mid-span snaps through the end-to-end axis again and again, while the same scene at F = 0
  stays put (the kick alone moves it by millimetres);
- a *twisted* scene swirls: its mid-span turns about e3 by more than half a turn, always the
  same way, while at F = 0 the twisted base state stays put;
- *Beck's* column flutters: the kicked straight cantilever's kinetic energy grows by orders of
  magnitude and its mid-span oscillates about the axis.
"""
from pathlib import Path

import numpy as np
import pytest

from rodfmu import Loads, Numerics, Simulation
from rodfmu.cli import _base_state_ends, compute_base_state, load_scene_file

SCENES = sorted((Path(__file__).resolve().parents[1] / "rodfmu" / "scenes").glob("*.toml"))


def run(path, t_end, dt, F=None):
    scene, slack = load_scene_file(path)
    loads = scene.loads if F is None else Loads(F=F, P_tip=scene.loads.P_tip)
    scene = scene.replace(numerics=Numerics(N=16, dt=dt, rho_inf=scene.numerics.rho_inf),
                          loads=loads, t_end=t_end)
    state = rates = None
    if slack is not None:
        base = compute_base_state(_base_state_ends(scene, path), slack, scene.rod, 16)
        state, rates = base.state, np.zeros_like(base.state)
    return Simulation(scene, state=state, rates=rates).run()


def sign_changes(x):
    s = np.sign(x[np.abs(x) > 1e-3 * np.abs(x).max()])
    return int(np.sum(s[1:] != s[:-1]))


def check_flapping(path):
    res = run(path, t_end=12.0, dt=0.01)
    x = res["r_mid"][:, 0]                    # in-plane mid-span displacement (plane e1-e3)
    assert sign_changes(x) >= 2               # snaps through the axis, back and forth
    assert res["E_kin"].max() > 1.0           # J: large motion, not the kick's millimetres
    still = run(path, t_end=4.0, dt=0.01, F=0.0)
    moved = np.linalg.norm(still["r_mid"] - still["r_mid"][0], axis=1).max()
    assert moved < 0.01                       # m: the base state is an equilibrium


def check_swirl(path):
    res = run(path, t_end=40.0, dt=0.02)
    t, r = res["t"], res["r_mid"]
    assert np.hypot(r[:, 0], r[:, 1]).min() > 0.5      # m: the mid-span stays off the axis ...
    phi = np.unwrap(np.arctan2(r[:, 1], r[:, 0]))
    late = t >= 10.0                                   # after the start-up transient
    assert abs(phi[late][-1] - phi[late][0]) > np.pi   # ... and turns about it
    rate = np.diff(phi[late])
    assert np.all(np.sign(rate) == np.sign(rate.sum()))   # always the same way
    still = run(path, t_end=10.0, dt=0.02, F=0.0)
    q = still["r_mid"]
    assert np.linalg.norm(q - q[0], axis=1).max() < 1e-3  # m: the twisted base state stays put


def check_beck(path):
    res = run(path, t_end=40.0, dt=0.02)
    t, ek = res["t"], res["E_kin"]
    assert ek[t >= 25.0].max() > 100.0 * ek[t <= 1.0].max()   # grows far beyond the kick
    assert sign_changes(res["r_mid"][t >= 10.0, 0]) >= 3        # an oscillation: flutter


SIGNATURES = {"ff_flapping": check_flapping, "pf_flapping": check_flapping,
              "ff_twisted": check_swirl, "cf_beck": check_beck}


def test_every_scene_has_a_signature():
    assert {p.stem for p in SCENES} == set(SIGNATURES)


@pytest.mark.parametrize("path", SCENES, ids=[p.stem for p in SCENES])
def test_scene_does_what_its_name_says(path):
    assert "PLACEHOLDER" not in path.read_text()
    SIGNATURES[path.stem](path)
