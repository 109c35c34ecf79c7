"""Committed figures are what their scripts make now: the numbers a figure plots (stored in
its PNG by the script, rodfmu.viz.figdata) are computed again here, at a few of its points,
by the script's own functions. (What the numbers must be is tested elsewhere: the base
states against the elastica and a shooting solver in test_base_state.py, the dynamics in
test_paper_short.py, test_orbits.py, test_onset.py.)

Tolerance: every recomputation repeats the script's own arithmetic (same scene, N, dt,
solver), so the numbers agree to round-off; rel 1e-6 is far above round-off and far below
any change of the model or the numerics. Long runs are recomputed over their first part
only: a run's samples do not depend on where it stops (fixed dt; the scene's t_end only ends
the loop), so the first samples of a shorter run are the figure's first samples.

The wp_*.png figures (work-precision, benchmarks/work_precision.py) and bench_core.png (a
benchmark of wall time) are not checked here.
"""
import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from rodfmu.viz.figdata import figure_data

ROOT = Path(__file__).resolve().parents[1]
IMG = ROOT / "docs" / "img"
REL = 1e-6


def _script(path):
    """The script ``examples/<path>.py`` as a module (its main() is not run)."""
    name = "figscript_" + path.replace("/", "_")
    spec = importlib.util.spec_from_file_location(name, ROOT / "examples" / f"{path}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _data(name):
    """The numbers of the committed figure docs/img/<name>."""
    return figure_data(IMG / name)


def close(actual, expected, rel=REL):
    """Equal to ``rel`` of the largest magnitude of ``expected`` (values near zero in a
    series that is not are compared at that scale, not at their own)."""
    actual, expected = np.asarray(actual, float), np.asarray(expected, float)
    scale = max(float(np.max(np.abs(expected))), 1e-300)
    return actual.shape == expected.shape and np.allclose(actual, expected, rtol=rel,
                                                          atol=rel * scale)


# --- examples/base_state_figures.py ------------------------------------------------------------
@pytest.fixture(scope="module")
def base_figures():
    return _script("base_state_figures")


def test_fig1iv_is_current(base_figures):
    """Three points of the committed Fig. 1(iv) (a planar one, the fold's neighbourhood and a
    twisted one of each branch) equal the script's end loads now."""
    data = _data("fig1iv_end_load.png")
    assert np.allclose(data["slack"], base_figures.SLACKS_1IV)
    pick = [0, 8, len(data["slack"]) - 1]
    slacks = [data["slack"][i] for i in pick]
    for ends in ("FF", "PF"):
        loads, branch = base_figures.end_loads(ends, slacks, data["N"])
        assert loads == pytest.approx([data[f"{ends}_load_N"][i] for i in pick], rel=REL)
        assert branch == [data[f"{ends}_branch"][i] for i in pick]


def test_fig2_is_current(base_figures):
    """One point of Fig. 2 (A = 0.8, the paper's rod) is the script's bifurcation slack now
    (the cheapest check: one bracketed search, each point costs the same)."""
    data = _data("fig2_bifurcation.png")
    k = data["A"].index(0.8)
    assert base_figures.bifurcation_slack(0.8, data["N"]) == pytest.approx(data["slack"][k], rel=REL)


def test_base_state_shapes_are_current():
    """The two shapes of base_state_shapes.png (stored to 1e-6 m) are the base states now."""
    from rodfmu.base_state import base_state
    data = _data("base_state_shapes.png")
    for slack in (0.5, 0.65):
        stored = data[f"slack {slack}"]
        bs = base_state("FF", slack, N=data["N"])
        assert bs.branch == stored["branch"]
        assert np.allclose(bs.centerline, stored["centerline"], atol=1e-6)
        assert float(bs.energies["E_twist"]) == pytest.approx(stored["E_twist"], rel=REL, abs=1e-9)


# --- examples/paper/static_branch.py -----------------------------------------------------------
def test_static_branch_is_current():
    """The first points of the committed FF branch at the smallest N (continuation from
    F = 0) are the script's compute() now, run for those points only."""
    sb = _script("paper/static_branch")
    branches = _data("static_branch.png")["branches"]
    b = min((b for b in branches if b["ends"] == "FF"), key=lambda b: b["N"])
    n = 4
    new = sb.compute("FF", b["slack"], b["N"], n, 1.0)
    for old, pt in zip(b["points"][:n], new["points"]):
        assert pt["F"] == pytest.approx(old["F"], rel=REL, abs=1e-12)
        assert pt["x_mid"] == pytest.approx(old["x_mid"], rel=REL)
        assert pt["stable"] == old["stable"]


# --- examples/paper/fig3_onset_frequency.py ----------------------------------------------------
@pytest.fixture(scope="module")
def fig3():
    return _script("paper/fig3_onset_frequency")


def test_fig3a_continuation_point_is_current(fig3):
    """The static-continuation cross of Fig. 3(a) at slack 0.3 is rodfmu.onset's F_cr now."""
    data = _data("paper_fig3a_onset.png")
    row = next(r for r in data["continuation"] if r["slack"] == 0.3)
    new = fig3.continuation_onset({"ends": row["ends"], "slack": 0.3, "N": row["N"]})
    assert new["F_cr"] == pytest.approx(row["F_cr"], rel=REL)
    assert new["kind"] == row["kind"]


def test_fig3a_onset_bracket_is_current(fig3):
    """The error bar of one time-stepper point of Fig. 3(a) (FF, slack 0.3, F switched on
    with the kick) is still a bracket: the rod stays static at its lower end and flaps at
    its upper one (two of the bisection's runs; the bisection is these runs repeated)."""
    data = _data("paper_fig3a_onset.png")
    row = next(r for r in data["onsets"] if r["ends"] == "FF" and r["slack"] == 0.3
               and r["ramp"] == 0.0)
    fluid = fig3.Fluid(**row["fluid"])
    assert not fig3.flaps("FF", 0.3, row["lo"], row["N"], row["dt"], fluid, ramp=0.0)
    assert fig3.flaps("FF", 0.3, row["hi"], row["N"], row["dt"], fluid, ramp=0.0)
    assert row["F_cr"] == pytest.approx(0.5 * (row["lo"] + row["hi"]), rel=1e-12)


def test_fig3b_point_is_current(fig3):
    """One point of Fig. 3(b) (the cantilever at F = 20 N/m, Morison drag) is the flapping
    frequency of the script's sweep point now (run_point on its spec, no dask)."""
    from rodfmu.sweep import expand_grid, run_point
    data = _data("paper_fig3b_frequency.png")
    drag = data["drags"][0]
    curve = next(c for c in drag["curves"] if c["ends"] == "CF")
    k = curve["F"].index(20.0)
    spec = fig3.frequency_spec("CF", [], [20.0], data["N"], data["dt"], drag["fluid"],
                               data["t_end"])
    rec = run_point(expand_grid(spec)[0])
    assert rec["attrs"]["status"] == "ok", rec["attrs"]["error"]
    assert rec["groups"]["frequency/r_mid[0]"]["omega"] == pytest.approx(curve["omega"][k], rel=REL)


# --- examples/paper/fig4_5_swirling.py ---------------------------------------------------------
@pytest.fixture(scope="module")
def fig4_5():
    return _script("paper/fig4_5_swirling")


def test_fig4a_base_state_is_current(fig4_5):
    """The shape of Fig. 4(a) is the script's twisted base state now."""
    data = _data("paper_fig4a_base_state.png")
    bs = fig4_5.twisted_state(data["N"])
    assert (bs.slack, bs.branch) == (data["slack"], data["branch"])
    assert close(bs.centerline, data["centerline"])


def test_fig4_5_series_are_current(fig4_5, tmp_path, monkeypatch):
    """The first 40 s of the series of Figs. 4–5 (moment, energies, ω3, work, azimuth of the
    N = 24 run) are the script's simulate() now (its cache redirected: a fresh run)."""
    monkeypatch.setattr(fig4_5, "WORK", tmp_path)
    data = _data("paper_fig4_5_moment_energy_omega3.png")
    work = _data("paper_fig5_work_azimuth.png")
    N = data["Ns"][0]
    _, res = fig4_5.simulate(N, data["dt"], 40.0)
    t = np.asarray(data["t"])
    n = int(np.sum(t <= 40.0 + 1e-9))
    k = data["stride"]
    assert n >= 5 and close(res["t"][::k][:n], t[:n])
    for key in ("Mf", "E_twist", "E_bend", "E_strain", "E_kin", "omega3_mid"):
        assert close(res[key][::k][:n], np.asarray(data[key])[:n]), key
    k = work["stride"]
    n = int(np.sum(np.asarray(work["t"]) <= 40.0 + 1e-9))
    for key in ("W_follower", "W_drag"):
        assert close(res[key][::k][:n], np.asarray(work[key])[:n]), key
    turns = fig4_5.azimuth(res["r_mid"]) / (2 * math.pi)
    assert close(turns[::k][:n], np.asarray(work["turns"][0]["turns"])[:n])


# --- examples/paper/fig6_7_swirl_flip_rates.py -------------------------------------------------
def test_fig6_7_rate_is_current():
    """One point of Figs. 6–7 (A = 0.8, slack 0.65, F = 1 N/m: both measures of ω1) is the
    script's sweep point now (its spec, run_point without dask, swirl_summary)."""
    from rodfmu.sweep import expand_grid, run_point
    fig = _script("paper/fig6_7_swirl_flip_rates")
    data = _data("paper_fig6_7_rates.png")
    row = next(r for r in data["rates"] if r["case"] == "A = 0.8" and r["slack"] == 0.65
               and r["F"] == 1.0)
    rec = run_point(expand_grid(fig.spec(row["rod"], [0.65], [1.0], data["N"], data["dt"],
                                         data["t_rates"]))[0])
    assert rec["attrs"]["status"] == "ok", rec["attrs"]["error"]
    ds = rec["datasets"]
    res = {"t": ds["series/t"], "omega3_mid": ds["series/omega3_mid"], "r_mid": ds["series/r_mid"]}
    s = fig.swirl_summary(res, t_swirl=(fig.SWIRL_T0, min(data["t_rates"], res["t"][-1])))
    assert s["omega1"] == pytest.approx(row["omega1"], rel=REL)
    assert s["omega1_geometric"] == pytest.approx(row["omega1_geometric"], rel=REL)


# --- examples/paper/fig8_cantilever.py ---------------------------------------------------------
def test_fig8_planar_cycle_is_current():
    """The planar limit cycle of Fig. 8 (the caption's load, in-plane kick: tip path, speed,
    end shape, frequency) is the script's simulate() and measure() now (the whole run)."""
    fig = _script("paper/fig8_cantilever")
    data = _data("paper_fig8_cantilever.png")
    case = data["cases"][0]
    m = fig.measure("planar kick", fig.simulate(case["P"], "planar", data["t_end"], data["N"],
                                                data["dt"]))
    new, old = fig.curve_data(m), case["planar"]
    for key in ("t", "tip", "speed", "vx", "end_shape"):
        assert close(new[key], old[key]), key
    assert new["omega"] == pytest.approx(old["omega"], rel=REL)


# --- examples/paper/pf_planar.py ---------------------------------------------------------------
def test_pf_planar_pin_run_is_current():
    """The first 10 s of the mid-span of the PF rod pushed toward its pin (F = −10 N/m, in-plane
    kick, third panel) are the script's simulate() now."""
    fig = _script("paper/pf_planar")
    data = _data("paper_pf_planar.png")
    run = next(r for r in data["pin"] if r["F"] == -10.0)
    res = fig.simulate("PF", 0.3, -10.0, "in", 10.0, data["N"], data["dt"])
    k = run["stride"]
    n = int(np.sum(np.asarray(run["t"]) <= 10.0 + 1e-9))
    assert n >= 5
    assert close(res["r_mid"][::k, :2][:n], np.asarray(run["r_mid"])[:n])
    assert close(res["out_of_plane"][::k][:n], np.asarray(run["out_of_plane"])[:n],)


# --- examples/paper/movie_*.py: the README's stills --------------------------------------------
def _check_still(name, sim):
    data = _data(name)
    res = sim.results
    i = data["index"]
    assert res["t"][i] == pytest.approx(data["t"], abs=1e-9)
    assert close(res["centerline"][i], data["centerline"])
    panel = {"E_kin": lambda: res["E_kin"][i], "M0.y": lambda: res["M0"][i, 1],
             "Mf.x": lambda: res["Mf"][i, 0], "Mf.y": lambda: res["Mf"][i, 1],
             "E_twist": lambda: res["E_twist"][i]}
    for key, value in data["panel"].items():
        assert float(panel[key]()) == pytest.approx(value, rel=REL, abs=1e-12), key


def test_ff_flapping_stills_are_current():
    """The stills at 0 and 3 s of the flapping movie are the script's simulate() now, run
    to 3 s (the 30 s still would take the whole movie run: not checked)."""
    mod = _script("paper/movie_ff_flapping")
    args = mod.mc.parse(mod.__doc__, [])
    sim = mod.simulate(args.N, args.dt, 3.0)
    for t in ("000.0", "003.0"):
        _check_still(f"movie_ff_flapping_{t}s.png", sim)


def test_swirl_still_is_current():
    """The first still (20 s) of the swirl movie is the script's simulate() now, run to 20 s
    (the cheapest of the three; 35 and 50 s are the same run continued)."""
    mod = _script("paper/movie_swirl")
    args = mod.mc.parse(mod.__doc__, [], dt=0.02)
    _, sim = mod.simulate(args.N, args.dt, 20.0)
    _check_still("movie_swirl_020.0s.png", sim)


# --- examples/paper/orbits_study.py ------------------------------------------------------------
@pytest.fixture(scope="module")
def orbits():
    return _script("paper/orbits_study")


@pytest.mark.parametrize("A", (0.8, 1.0))
def test_orbits_swirl_branch_is_current(orbits, A):
    """The point of each curve of orbits_swirl_branch.png where its branch starts (F = 2 N/m,
    at the N the figure gives it) is the script's rotating wave now."""
    data = _data("orbits_swirl_branch.png")
    b = next(b for b in data["branches"] if b["A"] == A)
    k = int(np.argmin(np.abs(np.asarray(b["F"]) - data["F_start"])))
    assert b["F"][k] == pytest.approx(data["F_start"], abs=1e-12)
    _, rw = orbits.swirl_wave(A, b["N"], data["F_start"])
    assert rw.Omega == pytest.approx(b["Omega"][k], rel=REL)
    assert rw.leading.real == pytest.approx(b["growth"][k], rel=REL)


FLAPPING_FIGURES = ("_A", "_B", "_B24", "_Blow")
FLAPPING_COMMANDS = {     # the commands of docs/orbits.md (long continuations, 30-70 points;
                          # the diagram then: `diagram -o docs/img`)
    "_A": "flapping --N 16 --F0 12 --F-low 0.5 --F-high 13.13 --max-points 60 --tag _A",
    "_B": "flapping --N 16 --F0 20 --F-low 12 --F-high 40 --max-points 30 --tag _B",
    "_B24": "flapping --N 24 --F0 20 --F-low 19.9 --F-high 40 --max-points 30 --tag _B24",
    "_Blow": "flapping --N 16 --F0 20 --F-low 10 --F-high 20.01 --max-points 70 --tag _Blow",
}


@pytest.mark.parametrize("tag", FLAPPING_FIGURES)
def test_orbits_flapping_branch_is_the_documented_command(tag):
    """The committed branch figure was made by the command docs/orbits.md gives for it (the
    setup it stores is that command's), so the docs' numbers and the figure are one run."""
    words = FLAPPING_COMMANDS[tag].split()
    docs = " ".join((ROOT / "docs" / "orbits.md").read_text().split())
    assert " ".join(words[1:]) in docs
    opts = dict(zip(words[1::2], words[2::2]))
    data = _data(f"orbits_flapping_branch{tag}.png")
    assert [b["N"] for b in data["branches"]] == [int(opts["--N"])]
    for key, opt in (("F0", "--F0"), ("F_low", "--F-low"), ("F_high", "--F-high"),
                     ("max_points", "--max-points")):
        assert data[key] == float(opts[opt]), key
    assert data["tag"] == tag


@pytest.mark.parametrize("tag", FLAPPING_FIGURES)
def test_orbits_flapping_branch_is_current(orbits, tag):
    """The first point of the committed branch (the cycle at F0, where the continuation
    starts) is the script's periodic orbit now: period, largest speed, multipliers."""
    data = _data(f"orbits_flapping_branch{tag}.png")
    b = data["branches"][0]
    rows = np.asarray(b["rows"])
    k = int(np.argmin(np.abs(rows[:, 0] - data["F0"])))
    assert rows[k, 0] == pytest.approx(data["F0"], abs=1e-12)
    _, po = orbits.flapping_orbit(b["N"], data["F0"], data["slack"])
    assert po.T == pytest.approx(rows[k, 1], rel=REL)
    assert abs(po.in_plane[0]) == pytest.approx(rows[k, 3], rel=REL)


def test_orbits_flapping_diagram_shows_the_branches():
    """The diagram plots families A and B as the branch figures _A and _B store them (it is
    drawn from their numbers; their points are checked above)."""
    data = _data("orbits_flapping_diagram.png")
    for tag in ("A", "B"):
        branch = _data(f"orbits_flapping_branch_{tag}.png")
        rows = next(b["rows"] for b in branch["branches"] if b["N"] == data["N"])
        rows = np.asarray(rows)
        assert close(np.asarray(data[tag]), rows[np.argsort(rows[:, 0])])
