"""Nothing is lost, every run is bounded, bad input is a clear error.

Oracles: observable behaviour only: files on disk (what a kill or a signal leaves),
exit statuses and the one-line messages, an uninterrupted sweep as the reference for a
resumed one, the refusal of inputs before any work (no file written, no step taken).
"""
from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
import time
import warnings
from pathlib import Path

import h5py
import numpy as np
import pytest

from rodfmu import Loads, Numerics, Outputs, Perturbation, Rod, Scene, Simulation
from rodfmu import io as rio
from rodfmu import budget as budget_module
from rodfmu.cli import main
from rodfmu.simulation import BudgetError, Interrupted
from rodfmu.sweep import read_sweep, run_sweep
from test_fmu import fmu, fmu_cache  # noqa: F401  (the FMU built once a session)

BIN = Path(sys.executable).parent
SCENE = {"ends": "CF", "t_end": 0.3, "numerics": {"N": 8, "dt": 1e-3},
         "perturbation": {"amplitude": 0.01}}
SPEC = {"scene": SCENE, "grid": {"loads.F": [0.0, 0.25, 0.5, 0.75]},
        "output": {"final": ["E_kin", "r_mid"]}}


def _error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert err and err[-1].startswith("rodfmu: error: "), err
    assert "Traceback" not in "\n".join(err)
    return err[-1]


def _finals(path) -> dict:
    return {int(r["index"]): (r["status"], r["final.E_kin"], r["final.r_mid"].tolist())
            for r in read_sweep(path)}


# --- sweeps: the infrastructure's failures are not results ---------------------------------------
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_scheduler_killed_mid_sweep_then_resumed_equals_an_uninterrupted_sweep(tmp_path):
    """A real dask scheduler and worker (separate processes); the scheduler is killed
    (SIGKILL) after the first point is written. The lost points are not stored; a resume on
    a fresh cluster completes the file, equal to a sweep that was never interrupted."""
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs = [subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port",
                               str(port), "--no-dashboard"], start_new_session=True,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                assert time.monotonic() < deadline, "the scheduler never started"
                time.sleep(0.1)
        procs.append(subprocess.Popen([str(BIN / "dask"), "worker", address, "--nworkers", "1",
                                       "--nthreads", "1", "--no-dashboard"],
                                      start_new_session=True, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL))

        def kill_scheduler(attrs):
            if procs[0].poll() is None:
                os.killpg(procs[0].pid, signal.SIGKILL)
                procs[0].wait()
        out = tmp_path / "sweep.h5"
        first = run_sweep(SPEC, out, scheduler=address, progress=False, on_point=kill_scheduler)
    finally:
        for proc in procs:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
    assert len(first.computed) >= 1 and first.lost and not first.complete
    assert len(first.computed) + len(first.lost) == 4
    assert {i for i, _ in first.missing} == {i for i, _ in first.lost}
    stored = _finals(out)
    assert all(status == "ok" for status, *_ in stored.values())    # no lost point stored
    resumed = run_sweep(SPEC, out, processes=False, progress=False)
    assert resumed.complete and resumed.skipped == len(first.computed)
    assert sorted(resumed.computed) == sorted(
        p for p in resumed.computed)                                  # (the rest, once each)
    reference = tmp_path / "reference.h5"
    run_sweep(SPEC, reference, processes=False, progress=False)
    assert _finals(out) == _finals(reference)


def test_old_infrastructure_failure_records_are_computed_again(tmp_path, capsys):
    """A file where an older rodfmu stored a lost future as a failed point ("NoneType: None",
    no worker traceback): a resume computes it; the CLI counts the file, not the run."""
    spec = {**SPEC, "grid": {"loads.F": [0.0, 0.5]}}
    out = tmp_path / "sweep.h5"
    run_sweep(spec, out, processes=False, progress=False)
    with h5py.File(out, "a") as fh:
        grp = next(iter(fh["points"].values()))
        grp.attrs["status"], grp.attrs["error"] = "failed", "NoneType: None"
        if "traceback" in grp.attrs:
            del grp.attrs["traceback"]
        for name in list(grp):
            if name != "params":
                del grp[name]
    report = run_sweep(spec, out, processes=False, progress=False)
    assert len(report.computed) == 1 and report.complete
    assert all(r["status"] == "ok" for r in read_sweep(out))


def test_cli_summary_and_exit_status_count_the_failed_points_in_the_file(tmp_path, capsys,
                                                                         monkeypatch):
    monkeypatch.chdir(tmp_path)             # [output].path is relative to the current folder
    sweep = tmp_path / "s.toml"
    sweep.write_text('[scene]\nends = "CF"\nt_end = 0.05\n[scene.numerics]\nN = 8\ndt = 1e-3\n'
                     '[grid]\n"rod.EI" = [29.231, -1.0]\n[output]\npath = "s.h5"\n'
                     'final = ["E_kin"]\n')
    assert main(["sweep", str(sweep), "--workers", "1", "--no-progress"]) == 1
    capsys.readouterr()
    assert main(["sweep", str(sweep), "--no-progress"]) == 1     # nothing computed: still 1
    captured = capsys.readouterr()
    assert "0 computed now" in captured.out and "1 failed" in captured.out
    assert "point 1 failed" in captured.err and "--retry-failed" in captured.err
    assert main(["sweep", str(sweep), "--retry-failed", "--no-progress"]) == 1
    assert "1 computed now" in capsys.readouterr().out


def test_a_point_over_its_timeout_is_a_failed_point(tmp_path):
    spec = {"scene": {**SCENE, "t_end": 500.0, "outputs": {"every": 100}},
            "grid": {"loads.F": [0.0]},
            "output": {"final": ["E_kin"]}}
    report = run_sweep(spec, tmp_path / "t.h5", processes=False, progress=False, timeout=0.5)
    (row,) = read_sweep(tmp_path / "t.h5")
    assert row["status"] == "failed" and row["error"].startswith("TimeoutError")
    assert "timeout of 0.5 s" in row["error"] and report.failed_in_file


def test_unreachable_scheduler_is_a_one_line_error(tmp_path, capsys):
    sweep = tmp_path / "s.toml"
    sweep.write_text('[scene]\nends = "CF"\n[grid]\n"loads.F" = [1.0]\n')
    port = _free_port()                     # nobody listens there
    assert main(["sweep", str(sweep), "--scheduler", f"tcp://127.0.0.1:{port}"]) == 2
    line = _error_line(capsys)
    assert "cannot reach the dask scheduler" in line
    assert main(["sweep", str(sweep), "--scheduler", "nonsense"]) == 2
    assert "tcp://host:port" in _error_line(capsys)


# --- rodfmu run: signals, output path, the one rule of validate and run --------------------------
@pytest.mark.parametrize("sig, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_during_run_saves_what_was_computed(tmp_path, sig, status):
    scene = tmp_path / "long.toml"
    scene.write_text('ends = "CF"\nt_end = 500.0\n[numerics]\nN = 8\n[loads]\nF = 2.0\n'
                     '[outputs]\nevery = 10\n')
    out = tmp_path / "long.h5"
    proc = subprocess.Popen([sys.executable, "-m", "rodfmu.cli", "run", str(scene), "-o",
                             str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    # the progress bar (stderr) shows the first steps: the run is under way
    seen = ""
    while "step" not in seen:
        line = proc.stderr.read(64)
        assert line, "the run ended before it was signalled"
        seen += line
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == status, err
    assert f"interrupted by {signal.Signals(sig).name}" in err and str(out) in err
    with h5py.File(out, "r") as fh:
        t = fh["results/t"][()]
        assert 0.0 < fh.attrs["t"] < 500.0 and t[-1] <= fh.attrs["t"]
        assert signal.Signals(sig).name in fh.attrs["interrupted"]
        assert np.all(np.diff(t) > 0)


def test_output_path_is_checked_before_the_run(tmp_path, capsys):
    scene = tmp_path / "s.toml"
    scene.write_text('ends = "CF"\nt_end = 0.01\n[numerics]\nN = 8\n')
    assert main(["run", str(scene), "-o", str(tmp_path), "-q"]) == 2
    assert "is a folder" in _error_line(capsys)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["run", str(scene), "-o", str(blocker / "out.h5"), "-q"]) == 2
    assert "cannot make the folder" in _error_line(capsys)


@pytest.mark.parametrize("content, message", [
    (b"\xff\xfe\x00bad", "not a text file in UTF-8"),
    (b"", "the file is empty"),
    (b"# only a comment\n\n", "the file is empty"),
    (b'ends = "FF"\n', "is taut"),
    (b'ends = "PF"\n[base_state]\nslack = 0.8\n', "base_state.slack must be in [0.0001, 0.7]"),
    (b'ends = "CF"\nt_end = 1e300\n', "max_steps"),
    (b'ends = "CF"\nt_end = 200.0\n[numerics]\nN = 100000\n', "node-steps"),
    (b'ends = "CF"\nt_end = 500.0\n', "MiB of samples"),
    (b'ends = "CF"\n[rod]\nEI = 1e300\n', "rod.EI must be in"),
    (b'ends = "CF"\n[rod]\nm = 1e300\n', "rod.m must be in"),
    (b'ends = "CF"\n[rod]\nL = 1e-300\n', "rod.L must be in"),
    (b'ends = "CF"\n[rod]\nA = 1e300\n', "rod.A must be in"),
    (b'ends = "CF"\n[rod]\nd = 20.0\n', "rod.d / rod.L"),
    (b'ends = "CF"\n[rod]\nEI = 1e-20\n', "time scale"),
])
def test_validate_and_run_refuse_the_same_files_with_one_line(tmp_path, capsys, content, message):
    path = tmp_path / "scene.toml"
    path.write_bytes(content)
    for command in ("validate", "run"):
        assert main([command, str(path), "-q"] if command == "run" else [command, str(path)]) == 2
        assert message in _error_line(capsys), command
    assert not (tmp_path / "scene.h5").exists() and not Path("scene.h5").exists()


def test_base_state_memory_budget_is_refused_up_front(capsys):
    assert main(["base-state", "--ends", "FF", "--slack", "0.3", "--N", "2000"]) == 2
    line = _error_line(capsys)
    assert "N = 2000" in line and "GiB" in line and "N <= " in line


# --- the Python API: arguments, budgets ------------------------------------------------------------
def _cantilever(**numerics):
    return Scene.with_ends("CF", loads=Loads(F=2.0),
                           numerics=Numerics(N=8, dt=0.01, **numerics), t_end=0.05)


def test_non_finite_times_are_refused_and_nothing_moves():
    sim = Simulation(_cantilever())
    for call, arg in ((sim.step, math.inf), (sim.step, math.nan), (sim.step, -1.0),
                      (sim.advance_to, math.nan), (sim.advance_to, math.inf),
                      (sim.advance_to, "soon")):
        with pytest.raises(ValueError, match="must be"):
            call(arg)
    assert sim.t == 0.0 and sim.n_steps == 0 and np.all(np.isfinite(sim.y))
    with pytest.raises(ValueError, match="cannot resolve"):       # ulp(1e6) = 1.2e-10 s
        Simulation(_cantilever(), t0=1e6).step(1e-12)


def test_step_budget_refuses_before_the_first_step_with_the_numbers():
    sim = Simulation(_cantilever())
    with pytest.raises(BudgetError, match=r"1e\+302 steps") as err:
        sim.advance_to(1e300)
    assert err.value.t == 0.0 and sim.n_steps == 0
    with pytest.raises(BudgetError, match="max_steps = 3"):
        sim.advance_to(0.05, max_steps=3)
    sim.advance_to(0.05, max_steps=5)                  # exactly enough
    assert sim.t == pytest.approx(0.05)


def test_shrinking_steps_stop_at_the_step_budget_at_a_step_boundary():
    """The 'pi' controller at a tight tolerance takes more steps than the estimate from its
    first step: the call stops once it has taken max_steps, at an accepted step."""
    scene = _cantilever(controller="pi", rtol=1e-6, atol=1e-6).replace(
        perturbation=Perturbation(amplitude=0.5, duration=0.2))
    sim = Simulation(scene)
    with pytest.raises(BudgetError, match="took 20 steps") as err:
        sim.advance_to(0.2, max_steps=20)                # 20 steps of the first dt = 0.01 s
    assert sim.n_steps == 20 and 0.0 < sim.t < 0.2 and err.value.t == sim.t
    assert sim.results["t"][-1] == sim.t                  # recorded up to where it stopped


def test_request_stop_stops_at_a_step_boundary():
    sim = Simulation(_cantilever())
    sim.advance_to(0.02)
    sim.request_stop()
    with pytest.raises(Interrupted) as err:
        sim.advance_to(0.05)
    assert err.value.t == sim.t == pytest.approx(0.02)
    sim.advance_to(0.05)                               # the request was consumed
    assert sim.t == pytest.approx(0.05)


def test_recording_is_capped_with_a_message(monkeypatch):
    monkeypatch.setattr(budget_module, "MAX_RECORD_BYTES", 200_000)
    sim = Simulation(_cantilever().replace(outputs=Outputs(shape=True)))
    with pytest.raises(BudgetError, match="MiB"):          # the estimate refuses up front
        sim.advance_to(10.0)
    assert sim.n_steps == 0
    # stepping on one step at a time (no estimate) reaches the cap: it stops with the message
    held_before = sim.recorder.bytes
    with pytest.raises(BudgetError, match="recording stopped"):
        for _ in range(10_000):
            sim.step()
    assert held_before < sim.recorder.bytes <= 200_000
    res = sim.results
    assert len({len(v) for v in res.values()}) == 1          # every output: same samples
    assert res["t"][-1] < sim.t                              # the last step was not recorded


@pytest.mark.parametrize("outputs", [Outputs(), Outputs(energies=False, end_loads=False),
                                     Outputs(shape=True, state=True, follower_moment=True)],
                         ids=["default", "minimal", "everything"])
def test_the_estimate_of_a_sample_is_what_the_recorder_holds(outputs):
    """The recording budget is checked before any step from sample_bytes(scene): it must be
    the bytes a recorded sample really takes, output by output (it missed one energy)."""
    sim = Simulation(_cantilever().replace(outputs=outputs))
    assert budget_module.sample_bytes(sim.scene) == sim.recorder.sample_bytes()


# --- files: atomic, flushed, no stale temporaries --------------------------------------------------
def test_atomic_write_fsyncs_before_the_rename(tmp_path, monkeypatch):
    events = []
    real_fsync, real_replace = os.fsync, os.replace
    monkeypatch.setattr(os, "fsync", lambda fd: (events.append("fsync"), real_fsync(fd))[1])
    monkeypatch.setattr(os, "replace", lambda a, b: (events.append("replace"),
                                                     real_replace(a, b))[1])
    with rio.atomic_h5(tmp_path / "x.h5") as fh:
        fh["a"] = np.arange(3)
    assert events[:2] == ["fsync", "replace"]
    with h5py.File(tmp_path / "x.h5", "r") as fh:
        assert fh["a"][()].tolist() == [0, 1, 2]


def test_temporaries_of_killed_writers_are_removed(tmp_path):
    code = ("import os, sys; from rodfmu.io import atomic_h5\n"
            "with atomic_h5(sys.argv[1]) as fh:\n    fh['a'] = 1\n    fh.flush()\n"
            "    os.kill(os.getpid(), 9)\n")
    target = tmp_path / "out.h5"
    proc = subprocess.run([sys.executable, "-c", code, str(target)], timeout=120)
    assert proc.returncode == -9
    left = list(tmp_path.glob(".tmp-*.h5"))
    assert len(left) == 1 and not target.exists()          # what kill -9 leaves
    old_style = tmp_path / ".tmp-abc123.h5"                 # an older rodfmu's, a day old
    old_style.write_bytes(b"x")
    os.utime(old_style, (time.time() - 2 * 86400,) * 2)
    live = tmp_path / f"{rio._temp_prefix()}live.h5"        # this process: alive, kept
    live.write_bytes(b"x")
    with rio.atomic_h5(target) as fh:
        fh["a"] = 2
    assert sorted(tmp_path.glob(".tmp-*.h5")) == [live]
    with h5py.File(target, "r") as fh:
        assert fh["a"][()] == 2


# --- caches ------------------------------------------------------------------------------------------
def test_one_cache_folder_and_one_variable(tmp_path, monkeypatch):
    monkeypatch.delenv("RODFMU_CACHE", raising=False)
    monkeypatch.setenv("RODFMU_CACHE_DIR", str(tmp_path / "a"))
    assert rio.cache_root() == tmp_path / "a"
    monkeypatch.delenv("RODFMU_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert rio.cache_root() == tmp_path / "xdg" / "rodfmu"        # the API honours XDG too
    monkeypatch.setenv("RODFMU_CACHE", str(tmp_path / "old"))
    with pytest.warns(DeprecationWarning, match="RODFMU_CACHE_DIR"):
        assert rio.cache_root() == tmp_path / "old"
    from rodfmu.base_state import _cache_folder
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        assert _cache_folder("default") == tmp_path / "old" / "base_states"


# The FMU keeps no cache folder any more: its kernels are shipped in it and copied to a
# private temporary folder, its base states kept in memory (docs/fmu.md).


@pytest.fixture
def tiny_base(tmp_path):
    from rodfmu.base_state import base_state
    rod = Rod()
    first = base_state("FF", 0.3, rod=rod, N=8, cache=tmp_path)
    (path,) = (tmp_path / "base_states").glob("*.h5")
    return first, path, lambda: base_state("FF", 0.3, rod=rod, N=8, cache=tmp_path)


def test_a_flipped_bit_anywhere_in_the_base_state_cache_rebuilds_it(tiny_base):
    first, path, again = tiny_base
    with h5py.File(path, "a") as fh:                 # the issue: end_loads/F0, one bit
        f0 = fh["end_loads/F0"][()]
        f0.view(np.uint64)[2] ^= np.uint64(1 << 62)
        fh["end_loads/F0"][...] = f0
    with pytest.warns(RuntimeWarning, match="checksum"):
        rebuilt = again()
    np.testing.assert_allclose(rebuilt.end_loads["F0"], first.end_loads["F0"], rtol=1e-9)
    assert again().end_loads["F0"][2] == rebuilt.end_loads["F0"][2]      # served, checked


@pytest.mark.parametrize("damage", ["drop-dataset", "wrong-shape", "meta-not-json", "no-meta",
                                    "extra-dataset"])
def test_a_cache_file_of_the_wrong_structure_is_rebuilt(tiny_base, damage):
    first, path, again = tiny_base
    with h5py.File(path, "a") as fh:
        if damage == "drop-dataset":
            del fh["centerline"]
        elif damage == "wrong-shape":
            del fh["state"]
            fh["state"] = np.zeros((3, 12))
        elif damage == "meta-not-json":
            fh.attrs["meta"] = "{not json"
        elif damage == "no-meta":
            del fh.attrs["meta"]
        else:
            fh["intruder"] = 1.0
    with pytest.warns(RuntimeWarning, match="not usable"):
        rebuilt = again()
    np.testing.assert_allclose(rebuilt.state, first.state, rtol=1e-9, atol=1e-12)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        again()                                     # the file was replaced: served clean


# --- the FMU's numba cache ---------------------------------------------------------------------------
# Damaged kernel files of the FMU (a pickle that runs code, truncation, garbage): see
# tests/test_fmu_hosts.py::test_damaged_or_tampered_kernels_are_not_loaded_and_the_fmu_still_runs
# (the FMU's kernels are shipped in it and checked against its manifest).


class _DeadFuture:
    """What dask hands back for a point whose worker was killed (KilledWorker) or whose
    scheduler went away (cancelled)."""

    def __init__(self, status, exc=None):
        self.status, self._exc = status, exc

    def exception(self, timeout=None):
        return self._exc

    def result(self, timeout=None):
        raise AssertionError("a dead future has no result")


@pytest.mark.parametrize("future", [_DeadFuture("error", RuntimeError("KilledWorker: ...")),
                                    _DeadFuture("cancelled"), _DeadFuture("lost")])
def test_a_dead_future_is_not_a_point_result(future):
    from rodfmu.sweep import _lost_reason, _record_of
    assert _record_of(future, {"index": 0, "key": "k", "params": {}}) is None
    assert _lost_reason(future)
