"""rodfmu.sweep: grid points on dask.distributed, one HDF5 file, resume after a kill, failures kept.

Scenes are tiny cantilevers (N = 8, a few hundred steps) so the cost is the cluster's start-up.
"""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from rodfmu import Scene, Simulation
from rodfmu.sweep import expand_grid, load_sweep_file, read_sweep, run_sweep

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "sweeps"
SCENE = {"ends": "CF", "t_end": 0.3, "numerics": {"N": 8, "dt": 1e-3},
         "perturbation": {"amplitude": 0.01}}


def _spec(grid, **output):
    return {"scene": SCENE, "grid": grid, "output": {"final": ["E_kin", "r_mid"], **output}}


def _points(path):
    return {int(r["index"]): r for r in read_sweep(path)}


class _Stop(Exception):
    pass


def test_two_points_on_worker_processes(tmp_path):
    out = tmp_path / "sweep.h5"
    report = run_sweep(_spec({"loads.F": [0.0, 0.5]}, series=["r_mid"]), out,
                       processes=True, progress=True)
    assert report.n_points == 2 and len(report.computed) == 2 and not report.failed
    pts = _points(out)
    assert sorted(pts) == [0, 1]
    for i, F in enumerate([0.0, 0.5]):
        p = pts[i]
        assert p["status"] == "ok" and p["complete"] and p["loads.F"] == F
        assert p["pid"] != os.getpid()            # computed on a worker process
        assert p["n_steps"] == 300
        # The point ran the scene the grid describes: same numbers as that scene run here.
        direct = Simulation(Scene.from_dict({**SCENE, "loads": {"F": F}})).run()
        np.testing.assert_array_equal(p["final.r_mid"], direct["r_mid"][-1])
        np.testing.assert_array_equal(p["series.r_mid"], direct["r_mid"])
        np.testing.assert_array_equal(p["series.t"], direct["t"])
    assert not (tmp_path / "sweep.h5.parts").exists()   # all merged: sidecars removed


def test_failed_points_are_recorded_and_the_others_complete(tmp_path):
    out = tmp_path / "sweep.h5"
    spec = _spec({"numerics.N": [8, 2], "base_state.slack": [0.0, 0.1]})
    report = run_sweep(spec, out, processes=False, progress=False)
    pts = _points(out)
    assert len(pts) == 4 and len(report.failed) == 3
    ok = [p for p in pts.values() if p["status"] == "ok"]
    assert len(ok) == 1 and ok[0]["numerics.N"] == 8 and ok[0]["base_state.slack"] == 0.0
    errors = {(p["numerics.N"], p["base_state.slack"]): p["error"] for p in pts.values()}
    assert "numerics.N must be an integer in [4" in errors[(2, 0.0)]
    assert "base_state.slack needs ends 'FF'" in errors[(8, 0.1)]
    fields_ = {(p["numerics.N"], p["base_state.slack"]): p.get("error_field") for p in pts.values()}
    assert fields_[(2, 0.0)] == "numerics.N" and fields_[(8, 0.1)] == "ends"   # ParameterError
    failed_key = next(p["key"] for p in pts.values() if p["status"] == "failed")
    with h5py.File(out, "r") as fh:
        assert "Traceback" in fh[f"points/{failed_key}"].attrs["traceback"]
    # A failure is a result: a rerun keeps it unless asked to retry.
    assert run_sweep(spec, out, processes=False, progress=False).computed == []
    again = run_sweep(spec, out, processes=False, progress=False, retry_failed=True)
    assert len(again.computed) == 3 and again.skipped == 1


def test_analyses_that_find_nothing_are_recorded_per_quantity(tmp_path):
    out = tmp_path / "sweep.h5"
    spec = _spec({"loads.F": [0.5]}, frequency=["r_mid[0]", "nope"], swirl=True)
    spec["output"]["final"].append("W_drag")
    spec["scene"] = {**SCENE, "outputs": {"energies": False}}
    run_sweep(spec, out, processes=False, progress=False)
    p = _points(out)[0]
    assert p["status"] == "ok"                 # the simulation itself succeeded
    assert "NoOscillationError" in p["frequency.r_mid[0].error"]   # 0.3 s: no full cycle
    assert "'nope' is not recorded" in p["frequency.nope.error"]
    assert "'W_drag' is not recorded" in p["final_errors.W_drag.error"]
    assert "does not swirl" in p["swirl.error"]


@pytest.mark.parametrize("damage", ["none", "main-file-unreadable", "incomplete-group"])
def test_interrupted_sweep_resumes_without_recomputing(tmp_path, damage):
    out = tmp_path / "sweep.h5"
    spec = _spec({"loads.F": [0.0, 0.25, 0.5]})

    def stop_after_first(attrs):
        raise _Stop(attrs["key"])
    with pytest.raises(_Stop) as stopped:
        run_sweep(spec, out, processes=False, progress=False, on_point=stop_after_first)
    first = stopped.value.args[0]
    before = {r["key"]: r for r in read_sweep(out)}
    assert list(before) == [first]
    if damage == "main-file-unreadable":           # a crash while the main file was open
        out.write_bytes(b"not an HDF5 file")
    elif damage == "incomplete-group":              # a crash mid-merge, sidecar lost too
        for part in (tmp_path / "sweep.h5.parts").iterdir():
            part.unlink()
        with h5py.File(out, "a") as fh:
            del fh[f"points/{first}"].attrs["complete"]

    report = run_sweep(spec, out, processes=False, progress=False)
    after = {r["key"]: r for r in read_sweep(out)}
    assert len(after) == 3
    if damage == "incomplete-group":                # nothing trustworthy was left: recompute
        assert report.skipped == 0 and first in report.computed
        return
    assert report.skipped == 1 and first not in report.computed and len(report.computed) == 2
    assert after[first]["finished"] == before[first]["finished"]     # the very same record
    assert after[first]["run"] == 1
    assert {int(after[k]["run"]) for k in report.computed} == {2}


def test_killed_sweep_process_resumes(tmp_path):
    """A real kill (SIGKILL to the CLI process and its dask workers) after the quick point is
    written; the slow point dies with it. The rerun computes only the slow point."""
    sweep = tmp_path / "kill.toml"
    sweep.write_text('[scene]\nends = "CF"\n[scene.numerics]\nN = 8\ndt = 1e-3\n'
                     '[grid]\nt_end = [0.05, 20.0]\n'
                     '[output]\npath = "kill.h5"\nfinal = ["r_mid"]\n')
    out, parts = tmp_path / "kill.h5", tmp_path / "kill.h5.parts"
    log = tmp_path / "stderr.txt"
    with open(log, "wb") as err:
        proc = subprocess.Popen([sys.executable, "-m", "rodfmu", "sweep", str(sweep),
                                 "--no-progress"], start_new_session=True, cwd=tmp_path,
                                stdout=subprocess.DEVNULL, stderr=err)
    try:
        deadline = time.monotonic() + 60
        while not (parts.is_dir() and any(parts.glob("[!.]*.h5"))):
            assert proc.poll() is None, log.read_text()
            assert time.monotonic() < deadline, "the quick point never finished"
            time.sleep(0.02)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)        # the process group this test started
        proc.wait()
    spec = load_sweep_file(sweep)
    keys = {p["params"]["t_end"]: p["key"] for p in expand_grid(spec)}
    report = run_sweep(spec, out, processes=False, progress=False)
    assert report.computed == [keys[20.0]] and report.skipped == 1
    pts = {float(r["t_end"]): r for r in read_sweep(out)}
    assert pts[0.05]["run"] == 1 and pts[20.0]["run"] >= 1
    assert pts[0.05]["pid"] != os.getpid() and pts[20.0]["pid"] == os.getpid()
    assert pts[20.0]["t_final"] == pytest.approx(20.0)


@pytest.mark.parametrize("change, match", [
    ({"grid": {"loads.Q": [1.0]}}, "no field 'Q'"),
    ({"grid": {"nope": [1.0]}}, "section.field"),
    ({"grid": {"loads.F": []}}, "non-empty list"),
    ({"grid": {"loads.F": 1.0}}, "non-empty list"),
    ({"output": {"fequency": ["x"]}}, "unknown key output.fequency"),
    ({"output": {"frequency": ["r_mid(0)"]}}, "not an output name"),
    ({"output": {"t_start": -1.0}}, "t_start must be a number >= 0"),
    ({"output": {"t_start": 2.0, "t_stop": 1.0}}, "t_stop must be > output.t_start"),
    ({"base_state": {"slak": 0.1}}, "unknown key base_state.slak"),
    ({"scenery": {}}, r"unknown sweep table \[scenery\]"),
])
def test_bad_sweep_specs_are_clear_errors(change, match):
    spec = {**_spec({"loads.F": [0.0]}), **change}
    with pytest.raises(ValueError, match=match):
        expand_grid(spec)


def test_grid_is_the_cartesian_product_and_keys_are_stable():
    spec = _spec({"loads.F": [0.0, 1.0, 2.0], "rod.A": [0.8, 1.0], "t_end": [0.1]})
    pts = expand_grid(spec)
    assert len(pts) == 6
    assert [p["params"]["rod.A"] for p in pts[:2]] == [0.8, 1.0]    # last key fastest
    assert pts[3]["scene"]["loads"]["F"] == 1.0 and pts[3]["scene"]["rod"]["A"] == 1.0
    assert len({p["key"] for p in pts}) == 6
    assert [p["key"] for p in expand_grid(spec)] == [p["key"] for p in pts]
    assert SCENE.get("loads") is None                                # the spec is not mutated


@pytest.mark.parametrize("path", sorted(EXAMPLES.glob("*.toml")), ids=lambda p: p.name)
def test_example_sweep_files_are_valid(path):
    spec = load_sweep_file(path)
    assert spec["output"]["path"] == path.with_suffix(".h5").name   # in the current folder
    points = expand_grid(spec)
    assert points
    for p in points:
        Scene.from_dict(p["scene"])


@pytest.mark.parametrize("compatibility", ["auto", "conjugate"])
def test_a_point_starts_from_the_base_state_of_its_rows(compatibility, tmp_path, monkeypatch):
    # the base state a point starts from is an equilibrium of the rows its scene steps with
    from rodfmu.base_state import base_state
    from rodfmu.sweep import initial_state
    monkeypatch.setenv("RODFMU_CACHE_DIR", str(tmp_path / "cache"))
    scene = Scene.from_dict({"ends": "FF", "numerics": {"N": 8, "compatibility": compatibility}})
    rows = "conjugate" if compatibility == "conjugate" else "box"
    expected = base_state("FF", 0.2, N=8, compatibility=rows).state
    np.testing.assert_array_equal(initial_state(scene, {"slack": 0.2}), expected)
    other = base_state("FF", 0.2, N=8, compatibility="box" if rows == "conjugate" else
                       "conjugate").state
    assert np.abs(other - expected).max() > 1e-6 * np.abs(expected).max()   # O(ds²) apart
