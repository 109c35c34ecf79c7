"""Fault injection: the table of docs/reliability.md (fault classes tried, with counts).

    .venv/bin/python benchmarks/faults.py            # about 3 min on 2 cores; prints Markdown

Every row tries one class of bad input or fault and counts the outcomes; the "bad" column
counts outcomes that break a promise of docs/reliability.md (code run from a state, a
damaged value served, a traceback instead of a message, a partial file, a lost result)
and must be 0. The FMU rows build the FMU into a temporary folder first.
"""
from __future__ import annotations

import argparse
import contextlib
import importlib.util
import io
import math
import os
import random
import signal
import socket
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import h5py
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from rodfmu import Loads, Numerics, Rod, Scene, Simulation  # noqa: E402
from rodfmu import snapshot_io as sio  # noqa: E402
from rodfmu.cli import main as cli_main  # noqa: E402

ROWS: list[tuple[str, int, str, int]] = []      # (class, tried, outcome, bad)
RNG = random.Random(11)


def row(what, tried, outcome, bad):
    ROWS.append((what, tried, outcome, bad))
    print(f"  {what}: {tried} tried, {outcome}, bad {bad}", file=sys.stderr, flush=True)


def small_sim():
    sc = Scene.with_ends("CF", loads=Loads(F=5.0), numerics=Numerics(N=8, dt=0.01), t_end=0.1)
    sim = Simulation(sc)
    sim.advance_to(0.05)
    return sc, sim


# --- states, Python API -------------------------------------------------------------------------
def states_api():
    sc, sim = small_sim()
    blob = sio.dumps_simulation(sim)
    other = Simulation(sc)
    refused = 0
    for bit in range(len(blob) * 8):
        bad = bytearray(blob)
        bad[bit // 8] ^= 1 << (bit % 8)
        try:
            sio.loads_simulation(other, bytes(bad))
        except sio.StateError:
            refused += 1
    row("Simulation state: every single-bit flip", len(blob) * 8, f"{refused} refused",
        len(blob) * 8 - refused)
    cuts = list(range(0, len(blob), 7))
    refused = 0
    for n in cuts:
        try:
            sio.loads_simulation(other, blob[:n])
        except sio.StateError:
            refused += 1
    row("Simulation state: truncated (every 7th length)", len(cuts), f"{refused} refused",
        len(cuts) - refused)
    st = sim.get_state
    cases = {"y (5, 12)": ("y", np.zeros((5, 12))), "y NaN": ("y", np.full((9, 12), math.nan)),
             "yd inf": ("yd", np.full((9, 12), math.inf)), "t inf": ("t", math.inf),
             "t NaN": ("t", math.nan), "n_steps -1": ("counters.n_steps", -1),
             "n_newton 1.5": ("counters.n_newton", 1.5), "par short": ("model.par", np.zeros(3)),
             "par of another rod": ("model.par", None), "q0 not unit": ("pose.q0", np.ones(4)),
             "work missing entry": ("work", {"W_drag": 0.0}), "controller str": ("controller", "pi"),
             "unknown field": ("stepper.__dict__", {}), "F NaN": ("model.F", math.nan),
             "records ragged": ("recorder.records", None)}
    refused = 0
    for key, value in cases.values():
        snap = st()
        part, _, entry = key.partition(".")
        if key == "model.par":
            value = snap.model["par"][:3] if value is not None else snap.model["par"].copy()
            value[1] *= 2.0
        if key == "recorder.records":
            value = dict(snap.recorder["records"])
            first = next(iter(value))
            value[first] = value[first][:-1]
        if entry:
            getattr(snap, part)[entry] = value
        else:
            setattr(snap, part, value)
        before = sim.get_state()
        try:
            sim.set_state(snap)
        except sio.StateError:
            after = sim.get_state()
            refused += np.array_equal(after.y, before.y) and after.t == before.t
    row("Simulation.set_state: wrong shapes, non-finite, foreign fields", len(cases),
        f"{refused} refused, state unchanged", len(cases) - refused)


# --- states, through the FMU ---------------------------------------------------------------------
def states_fmu(tmp: Path):
    os.environ["RODFMU_CACHE_DIR"] = str(tmp / "cache")
    from fmpy import extract, read_model_description
    from fmpy.fmi1 import FMICallException
    spec = importlib.util.spec_from_file_location("rodfmu_fmu_build", ROOT / "fmu_build" /
                                                  "build.py")
    build = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = build
    spec.loader.exec_module(build)
    fmu = build.build_fmu(tmp / "RodFMU.fmu")
    unzipped = extract(fmu)
    refs = {v.name: v.valueReference for v in read_model_description(unzipped).modelVariables}
    import test_security as ts
    inst = ts.Instance(unzipped, refs).init(**ts.SMALL)
    inst.step()
    blob = inst.fmu.serializeFMUstate(inst.fmu.getFMUstate())
    face = ts.face_header(blob)
    before = inst.outputs()
    marker, victim = tmp / "marker", tmp / "victim.h5"
    victim.write_bytes(b"precious")
    package = build.bundle_identity()["package"]
    attacks = ts.attack_blobs(package, marker, victim, face)

    def refused(data):
        try:
            inst.fmu.setFMUstate(inst.fmu.deSerializeFMUstate(data))
        except FMICallException:
            return np.array_equal(inst.outputs(), before)
        return False
    n_ref = sum(refused(b) for b in attacks.values())
    effects = int(marker.exists()) + int(victim.read_bytes() != b"precious")
    row("FMU state: crafted pickles (Popen via <bundle>.analysis, h5py.File truncation, "
        "object dtype, huge shape, foreign object)", len(attacks),
        f"{n_ref} refused, {effects} side effects", len(attacks) - n_ref + effects)
    bits = RNG.sample(range(len(face) * 8, len(blob) * 8), 200)
    n_ref = 0
    for bit in bits:
        bad = bytearray(blob)
        bad[bit // 8] ^= 1 << (bit % 8)
        n_ref += refused(bytes(bad))
    row("FMU state: random single-bit flips in the slave's bytes", len(bits),
        f"{n_ref} refused", len(bits) - n_ref)
    n_acc = 0
    head_bits = list(range(len(face) * 8))
    for bit in head_bits:
        bad = bytearray(blob)
        bad[bit // 8] ^= 1 << (bit % 8)
        try:
            inst.fmu.setFMUstate(inst.fmu.deSerializeFMUstate(bytes(bad)))
            n_acc += 1
        except FMICallException:
            pass
    row(f"FMU state: every single-bit flip in the C face's {len(face)}-byte header (its own "
        "CRC-32)", len(head_bits), f"{len(head_bits) - n_acc} refused, {n_acc} accepted",
        n_acc)
    inst.fmu.setFMUstate(inst.fmu.deSerializeFMUstate(blob))
    fields = sio.decode(blob[len(face):])
    params = fields["params"]
    bad_fields = [{"sim.y": np.zeros((5, 12))}, {"sim.y": np.full_like(fields["sim.y"], np.nan)},
                  {"params": params | {"N": 4}}, {"params": params | {"EI": -1.0}},
                  {"sim.__class__": 1.0}, {"params": {}}, {"t0": math.inf},
                  {"bundle": "0" * 64}, {"sim.par": fields["sim.par"][:3]},
                  {"initialized": "yes"}]
    n_ref = sum(refused(face + sio.encode(fields | f, kind="fmu")) for f in bad_fields)
    row("FMU state: re-encoded with a valid checksum but values that do not fit (shapes, NaN, "
        "N, parameters, build)", len(bad_fields), f"{n_ref} refused", len(bad_fields) - n_ref)
    inst.free()
    return fmu


def numba_cache(fmu: Path, tmp: Path):
    probe = ("import sys\nfrom fmpy import simulate_fmu\n"
             "r = simulate_fmu(sys.argv[1], start_values={'bc': 3, 'slack': 0.0, 'N': 8, "
             "'dt': 0.01}, stop_time=0.02, output_interval=0.01, output=['E_kin'])\n"
             "print(len(r))\n")
    env = os.environ | {"RODFMU_CACHE_DIR": str(tmp / "cache")}
    run = lambda: subprocess.run([sys.executable, "-c", probe, str(fmu)], env=env,
                                 capture_output=True, text=True, timeout=900)
    run()
    folder = next((tmp / "cache").glob("bundle-*/rodfmu_*"))
    damages = {"index truncated": lambda p: p.write_bytes(p.read_bytes()[:20]),
               "index emptied": lambda p: p.write_bytes(b""),
               "index garbage": lambda p: p.write_bytes(os.urandom(200)),
               "data garbage": lambda p: p.write_bytes(b"\x80\x04" + os.urandom(100)),
               "data truncated": lambda p: p.write_bytes(p.read_bytes()[:50])}
    ok = 0
    for what, damage in damages.items():
        files = sorted(folder.rglob("*.nbi" if what.startswith("index") else "*.nbc"))
        damage(RNG.choice(files))
        out = run()
        ok += out.returncode == 0 and out.stdout.split()[-1] == "3"
    row("FMU numba cache: a damaged index or data file (truncated, emptied, garbage), "
        "new process", len(damages), f"{ok} initialised and ran", len(damages) - ok)


# --- CLI and scene values ------------------------------------------------------------------------
CLI_FILES = [b"\xff\xfe\x00bad", b"", b"# only a comment\n", b"[[[", b'ends = "FF"\n',
             b'ends = "PF"\n[base_state]\nslack = 0.8\n', b'ends = "XX"\n',
             b'ends = "CF"\nt_end = 1e300\n', b'ends = "CF"\nt_end = 1e9\n',
             b'ends = "CF"\nt_end = 200.0\n[numerics]\nN = 100000\n',
             b'ends = "CF"\n[rod]\nEI = 1e300\n', b'ends = "CF"\n[rod]\nm = 1e300\n',
             b'ends = "CF"\n[rod]\nL = 1e300\n', b'ends = "CF"\n[rod]\nd = 1e300\n',
             b'ends = "CF"\n[rod]\nA = 1e300\n', b'ends = "CF"\n[rod]\nL = 1e-300\n',
             b'ends = "CF"\n[rod]\nEI = nan\n', b'ends = "CF"\n[numerics]\ndt = -1.0\n',
             b'ends = "CF"\n[base_state]\nslack = 0.3\n', b'ends = "CF"\n[nope]\nx = 1\n']


def cli_files(tmp: Path):
    good = 0
    for i, content in enumerate(CLI_FILES):
        path = tmp / f"scene{i}.toml"
        path.write_bytes(content)
        for command in ("validate", "run"):
            err = io.StringIO()
            with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
                status = cli_main([command, str(path)] + (["-q", "-o", str(tmp / "o.h5")]
                                                          if command == "run" else []))
            lines = err.getvalue().strip().splitlines()
            good += (status == 2 and len(lines) == 1 and lines[0].startswith("rodfmu: error: ")
                     and not (tmp / "o.h5").exists())
    n = 2 * len(CLI_FILES)
    row("CLI: bad scene files (non-UTF-8, empty, FF without base state, slack, budgets, "
        "extreme values...) x validate and run", n, f"{good} one-line errors, exit 2, "
        "no output file", n - good)
    args = [["run", str(tmp / "scene0.toml"), "-o", str(tmp)],
            ["sweep", str(tmp / "s.toml"), "--scheduler", f"tcp://127.0.0.1:{free_port()}"],
            ["sweep", str(tmp / "s.toml"), "--scheduler", "nonsense"],
            ["base-state", "--ends", "FF", "--slack", "0.3", "--N", "2000"],
            ["base-state", "--ends", "FF", "--slack", "0.9"]]
    (tmp / "s.toml").write_text('[scene]\nends = "CF"\n[grid]\n"loads.F" = [1.0]\n')
    (tmp / "scene0.toml").write_text('ends = "CF"\nt_end = 0.01\n[numerics]\nN = 8\n')
    good = 0
    for a in args:
        err = io.StringIO()
        t0 = time.monotonic()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            status = cli_main(a)
        lines = err.getvalue().strip().splitlines()
        good += status == 2 and len(lines) == 1 and time.monotonic() - t0 < 10
    row("CLI: output is a folder, unreachable or malformed --scheduler, base state over the "
        "memory budget or out of range", len(args), f"{good} one-line errors within 10 s",
        len(args) - good)


def extreme_values():
    named = tried = 0
    for field in ("EI", "A", "m", "L", "d"):
        for value in (1e300, 1e-300, 1e31, 1e-31, math.inf, math.nan, -1.0, 0.0):
            tried += 1
            try:
                Rod(**{field: value})
            except ValueError as err:
                named += f"rod.{field}" in str(err)
    for kw in ({"EI": 1e-20}, {"m": 1e20}, {"d": 20.0}, {"A": 1e-9}):
        tried += 1
        try:
            Rod(**kw)
        except ValueError as err:
            named += any(f"rod.{k}" in str(err) or "time scale" in str(err) for k in kw)
    row("Rod: extreme or meaningless values (1e±300, 1e±31, inf, NaN, <= 0, bad groups)",
        tried, f"{named} refused naming the field", tried - named)
    sim = Simulation(Scene.with_ends("CF", numerics=Numerics(N=8, dt=0.01), t_end=1e12))
    calls = [(sim.step, math.inf), (sim.step, math.nan), (sim.step, -1.0), (sim.step, 0.0),
             (sim.advance_to, math.nan), (sim.advance_to, math.inf), (sim.advance_to, "x"),
             (sim.advance_to, 1e300), (sim.advance_to, 1e9), (sim.run, None)]
    refused = 0
    for func, arg in calls:
        t0 = time.monotonic()
        try:
            func() if arg is None else func(arg)
        except ValueError:
            refused += 1
        except rodfmu_budget_error():
            refused += time.monotonic() - t0 < 1.0
    refused = refused if sim.t == 0.0 and sim.n_steps == 0 else 0
    row("Simulation.step/advance_to/run: inf, NaN, <= 0, not a number, 1e9..1e300 s", len(calls),
        f"{refused} refused before any step", len(calls) - refused)


def rodfmu_budget_error():
    from rodfmu.simulation import BudgetError
    return BudgetError


# --- files ---------------------------------------------------------------------------------------
def base_state_cache(tmp: Path):
    from rodfmu.base_state import base_state
    first = base_state("FF", 0.3, rod=Rod(), N=8, cache=tmp)
    (path,) = (tmp / "base_states").glob("*.h5")
    pristine = path.read_bytes()
    outcome = {"identical": 0, "rebuilt": 0, "different": 0, "exception": 0}
    trials = 200
    for _ in range(trials):
        data = bytearray(pristine)
        bit = RNG.randrange(len(data) * 8)
        data[bit // 8] ^= 1 << (bit % 8)
        path.write_bytes(bytes(data))
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                got = base_state("FF", 0.3, rod=Rod(), N=8, cache=tmp)
            same = (np.array_equal(got.state, first.state)
                    and all(np.array_equal(got.end_loads[k], first.end_loads[k])
                            for k in first.end_loads))
            if any("not usable" in str(w.message) for w in caught):
                outcome["rebuilt"] += 1
                same = np.allclose(got.state, first.state, rtol=1e-9, atol=1e-12)
            elif same:
                outcome["identical"] += 1
            if not same:
                outcome["different"] += 1
        except Exception:
            outcome["exception"] += 1
    row("Base-state cache file: random single-bit flips", trials,
        f"{outcome['rebuilt']} rebuilt, {outcome['identical']} served identical (flip in "
        "unused bytes)", outcome["different"] + outcome["exception"])


def atomic_kills(tmp: Path):
    code = ("import sys, numpy as np\nfrom rodfmu.io import atomic_h5\n"
            "for i in range(1000):\n    with atomic_h5(sys.argv[1]) as fh:\n"
            "        fh['a'] = np.full(200_000, float(i))\n")
    target = tmp / "atomic.h5"
    trials, good = 20, 0
    for _ in range(trials):
        proc = subprocess.Popen([sys.executable, "-c", code, str(target)])
        time.sleep(RNG.uniform(1.5, 3.0))
        proc.kill()
        proc.wait()
        try:
            with h5py.File(target, "r") as fh:
                a = fh["a"][()]
            good += a.shape == (200_000,) and np.all(a == a[0])
        except OSError:
            good += not target.exists()
    left = len(list(tmp.glob(".tmp-*.h5")))
    from rodfmu.io import atomic_h5
    with atomic_h5(target) as fh:
        fh["a"] = np.zeros(1)
    after = len(list(tmp.glob(".tmp-*.h5")))
    row("HDF5 write killed (SIGKILL at a random time)", trials,
        f"{good} left the previous or the new file whole; {left} temporaries left, {after} "
        "after the next write", trials - good + after)


def signals(tmp: Path):
    scene = tmp / "long.toml"
    scene.write_text('ends = "CF"\nt_end = 500.0\n[numerics]\nN = 8\n[loads]\nF = 2.0\n'
                     '[outputs]\nevery = 10\n')
    good, trials = 0, 0
    for sig in (signal.SIGINT, signal.SIGTERM) * 2:
        trials += 1
        out = tmp / f"sig{trials}.h5"
        proc = subprocess.Popen([sys.executable, "-m", "rodfmu.cli", "run", str(scene), "-o",
                                 str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True)
        seen = ""
        while "step" not in seen:
            seen += proc.stderr.read(64)
        time.sleep(RNG.uniform(0.0, 1.0))
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=120)
        try:
            with h5py.File(out, "r") as fh:
                ok = 0 < fh.attrs["t"] < 500 and "interrupted" in fh.attrs
        except OSError:
            ok = False
        good += ok and proc.returncode == 128 + sig and "saved to" in err
    row("SIGINT / SIGTERM during `rodfmu run`", trials, f"{good} saved the results so far, "
        "said so, exit 128 + signal", trials - good)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def sweep_scheduler_kill(tmp: Path):
    from rodfmu.sweep import read_sweep, run_sweep
    spec = {"scene": {"ends": "CF", "t_end": 0.3, "numerics": {"N": 8, "dt": 1e-3}},
            "grid": {"loads.F": [0.0, 0.25, 0.5, 0.75, 1.0, 1.25]},
            "output": {"final": ["E_kin", "r_mid"]}}
    bindir = Path(sys.executable).parent
    reference = tmp / "reference.h5"
    run_sweep(spec, reference, processes=False, progress=False)
    ref = {r["key"]: r["final.E_kin"] for r in read_sweep(reference)}
    trials, good, lost_total = 3, 0, 0
    for trial in range(trials):
        port = free_port()
        sched = subprocess.Popen([str(bindir / "dask"), "scheduler", "--host", "127.0.0.1",
                                  "--port", str(port), "--no-dashboard"],
                                 start_new_session=True, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.DEVNULL)
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                time.sleep(0.1)
        worker = subprocess.Popen([str(bindir / "dask"), "worker", f"tcp://127.0.0.1:{port}",
                                   "--nworkers", "2", "--nthreads", "1", "--no-dashboard"],
                                  start_new_session=True, stdout=subprocess.DEVNULL,
                                  stderr=subprocess.DEVNULL)
        out = tmp / f"sweep{trial}.h5"

        def kill(attrs, n=[0]):
            n[0] += 1
            if n[0] == trial + 1 and sched.poll() is None:
                os.killpg(sched.pid, signal.SIGKILL)
        first = run_sweep(spec, out, scheduler=f"tcp://127.0.0.1:{port}", progress=False,
                          on_point=kill)
        for p in (sched, worker):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
            p.wait()
        lost_total += len(first.lost)
        stored_failed = sum(r["status"] != "ok" for r in read_sweep(out))
        resumed = run_sweep(spec, out, processes=False, progress=False)
        got = {r["key"]: r["final.E_kin"] for r in read_sweep(out)}
        good += resumed.complete and got == ref and stored_failed == 0
    row("Sweep: dask scheduler SIGKILLed mid-sweep (separate scheduler and worker processes), "
        "then resumed", trials, f"{lost_total} points lost in all, none stored; {good} resumes "
        "complete and equal to an uninterrupted sweep", trials - good)


def main(argv=None):
    argparse.ArgumentParser(description=__doc__.strip().splitlines()[0]).parse_args(argv)
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        for sub in ("api", "fmu", "cli", "cache", "atomic", "sig", "sweep"):
            (tmp / sub).mkdir()
        states_api()
        extreme_values()
        cli_files(tmp / "cli")
        base_state_cache(tmp / "cache")
        atomic_kills(tmp / "atomic")
        signals(tmp / "sig")
        sweep_scheduler_kill(tmp / "sweep")
        fmu = states_fmu(tmp / "fmu")
        numba_cache(fmu, tmp / "fmu")
    print("| fault class | tried | outcome | broken promises |")
    print("|---|---:|---|---:|")
    for what, tried, outcome, bad in ROWS:
        print(f"| {what} | {tried} | {outcome} | {bad} |")
    print(f"\n(total {sum(r[1] for r in ROWS)} faults, {time.monotonic() - t0:.0f} s)")


if __name__ == "__main__":
    main()
