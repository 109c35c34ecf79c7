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
from rodfmu.io import cache_root  # noqa: E402
RUNTIME_CACHE = cache_root() / "fmu-runtime"   # before states_fmu points RODFMU_CACHE_DIR away
sys.path.insert(0, str(ROOT / "tests"))

from rodfmu import Loads, Numerics, Outputs, Rod, Scene, Simulation  # noqa: E402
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
    from rodfmu.fmu import build
    fmu = build.build_fmu(tmp / "RodFMU.fmu", cache_dir=RUNTIME_CACHE)
    unzipped = extract(fmu, unzipdir=tmp / "unzipped")
    refs = {v.name: v.valueReference for v in read_model_description(unzipped).modelVariables}
    import test_security as ts
    inst = ts.Instance(unzipped, refs).init(ts.SMALL)
    inst.step()
    blob = inst.fmu.serializeFMUstate(inst.fmu.getFMUstate())
    face = ts.face_header(blob)
    before = inst.outputs()
    marker, victim = tmp / "marker", tmp / "victim.h5"
    victim.write_bytes(b"precious")
    attacks = ts.attack_blobs("rodfmu", marker, victim, face)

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
                  {"params": params | {"numerics.N": 4}}, {"params": params | {"rod.EI": -1.0}},
                  {"sim.__class__": 1.0}, {"params": {}}, {"t0": math.inf},
                  {"bundle": "0" * 64}, {"sim.model.par": fields["sim.model.par"][:3]},
                  {"initialized": "yes"}]
    n_ref = sum(refused(face + sio.encode(fields | f, kind="fmu")) for f in bad_fields)
    row("FMU state: re-encoded with a valid checksum but values that do not fit (shapes, NaN, "
        "N, parameters, build)", len(bad_fields), f"{n_ref} refused", len(bad_fields) - n_ref)
    inst.free()
    return fmu


def numba_cache(fmu: Path, tmp: Path):
    """The FMU's shipped kernels damaged in its extraction: refused by the manifest, compiled
    again, and the run goes on."""
    from fmpy import extract
    probe = ("import sys\nfrom fmpy import simulate_fmu\n"
             "r = simulate_fmu(sys.argv[1], start_values={'bc': 3, 'slack': 0.0, 'N': 8, "
             "'dt': 0.01}, stop_time=0.02, output_interval=0.01, output=['E_kin'])\n"
             "print(len(r))\n")
    damages = {"index truncated": lambda p: p.write_bytes(p.read_bytes()[:20]),
               "index emptied": lambda p: p.write_bytes(b""),
               "index garbage": lambda p: p.write_bytes(os.urandom(200)),
               "data garbage": lambda p: p.write_bytes(b"\x80\x04" + os.urandom(100)),
               "data truncated": lambda p: p.write_bytes(p.read_bytes()[:50])}
    ok = 0
    for what, damage in damages.items():
        folder = Path(extract(fmu, unzipdir=tmp / f"fmu-{what.replace(' ', '-')}"))
        from rodfmu.fmu.runtime import kernel_cpu
        files = sorted((folder / "resources" / "kernels" / kernel_cpu()).glob(
            "*.nbi" if what.startswith("index") else "*.nbc"))
        damage(RNG.choice(files))
        out = subprocess.run([sys.executable, "-c", probe, str(folder)], capture_output=True,
                             text=True, timeout=900)
        ok += out.returncode == 0 and out.stdout.split()[-1] == "3"
    row("FMU kernels: a damaged index or data file in the extraction (truncated, emptied, "
        "garbage)", len(damages), f"{ok} initialised and ran", len(damages) - ok)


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
    for data in flipped(pristine, trials):
        path.write_bytes(data)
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


def flipped(pristine: bytes, trials: int):
    """``trials`` copies of ``pristine``, each with one random bit flipped (RNG)."""
    for _ in range(trials):
        data = bytearray(pristine)
        bit = RNG.randrange(len(data) * 8)
        data[bit // 8] ^= 1 << (bit % 8)
        yield bytes(data)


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


# --- issue 21: restores, NaN, time, files, caches ------------------------------------------------
def restores(tmp: Path):
    """A state restored into a simulation built anew continues bit for bit; a state of
    another scene or with values out of range is refused and changes nothing."""
    from rodfmu import Perturbation
    from rodfmu.base_state import base_state
    bases = {s: base_state("FF", s, rod=Rod(), N=8, cache=tmp) for s in (0.3, 0.4)}
    kick = Perturbation(amplitude=2.0, plane="out", duration=0.05)
    scene = Scene.with_ends("FF", perturbation=kick, numerics=Numerics(N=8, dt=0.005))
    same = tried = 0
    for t_state in (0.0, 0.05, 0.1):
        ref = Simulation(scene, state=bases[0.3].state)
        ref.advance_to(t_state)
        blob = sio.dumps_simulation(ref)
        ref.advance_to(t_state + 0.2)
        for start in (np.zeros_like(ref.y), bases[0.4].state, bases[0.3].state):
            tried += 1
            other = Simulation(scene, state=start, rates=np.zeros_like(ref.y))
            sio.loads_simulation(other, blob)
            other.advance_to(t_state + 0.2)
            same += np.array_equal(other.y, ref.y) and np.array_equal(
                other.outputs()["FL"], ref.outputs()["FL"])
    row("Simulation state restored into one built anew (blank, slack 0.4, slack 0.3) at 3 "
        "times", tried, f"{same} continued bit for bit", tried - same)
    sc, sim = small_sim()
    changes = {"numerics.dt": {"numerics": Numerics(N=8, dt=0.005)},
               "numerics.rho_inf": {"numerics": Numerics(N=8, dt=0.01, rho_inf=0.1)},
               "rotary_inertia": {"rotary_inertia": False},
               "perturbation.amplitude": {"perturbation": kick}}
    crafted = {"counters.n_steps": 2 ** 60, "controller.dt_next": -0.01,
               "controller.dt_prev": -1.0, "controller.err_prev": 0.0, "clock.t_lo": 1e-3,
               "recorder.steps_since_record": 5, "pose.q_far": np.ones(4),
               "work.E0": None, "model.scene": "{"}
    refused = 0
    for field, change in changes.items():
        other = Simulation(sc.replace(**change))
        before = sio.simulation_fields(other.get_state())
        try:
            other.set_state(sim.get_state())
        except sio.StateError as err:
            refused += field in str(err) and _same(sio.simulation_fields(other.get_state()),
                                                   before)
    for key, value in crafted.items():
        snap = sim.get_state()
        part, _, entry = key.partition(".")
        getattr(snap, part)[entry] = value
        before = sio.simulation_fields(sim.get_state())
        try:
            sim.set_state(snap)
        except sio.StateError:
            refused += _same(sio.simulation_fields(sim.get_state()), before)
    n = len(changes) + len(crafted)
    row("Simulation.set_state: a state of another scene (dt, rho_inf, rotary inertia, kick) or "
        "crafted (counters 2^60, dt_next < 0, dt_prev < 0, err_prev 0, t_lo, "
        "steps_since_record, q_far, E0, scene)", n,
        f"{refused} refused naming the field, state unchanged", n - refused)


def _same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(
        np.array_equal(a[k], b[k]) if isinstance(a[k], np.ndarray) else a[k] == b[k] for k in a)


def non_finite(tmp: Path):
    """NaN or inf after a step is a SolverError; the CLI exits 1 with the finite part saved."""
    from rodfmu import Fluid, Perturbation
    from rodfmu.stepper import Stepper
    real = Stepper.attempt
    cases = {"state NaN": ("y", math.nan), "rates inf": ("yd", math.inf)}
    errors = 0
    for what, (attr, value) in cases.items():
        sc, sim = small_sim()

        def poisoned(self, y, yd, t, dt, attr=attr, value=value):
            result = real(self, y, yd, t, dt)
            getattr(result, attr)[2, 4] = value
            return result
        Stepper.attempt = poisoned
        try:
            sim.advance_to(0.1)
        except rodfmu_solver_error():
            errors += sim.t == 0.05 and bool(np.isfinite(sim.y).all())
        finally:
            Stepper.attempt = real
    y = np.zeros((9, 12))
    y[:, 3] = 1e160
    try:
        Simulation(small_sim()[0], state=y)
    except rodfmu_solver_error() as err:
        errors += "E_kin" in str(err)
    drag = Scene.with_ends("CF", fluid=Fluid(rho_f=1e300), numerics=Numerics(N=8, dt=0.01),
                           perturbation=Perturbation(amplitude=1.0, duration=0.1), t_end=0.3)
    sim = Simulation(drag)
    try:
        sim.run()
    except rodfmu_solver_error():
        errors += bool(np.isfinite(sim.y).all())
    scene = tmp / "drag.toml"
    scene.write_text('ends = "CF"\nt_end = 0.3\n[fluid]\nrho_f = 1e300\n[numerics]\nN = 8\n'
                     'dt = 0.01\n[perturbation]\namplitude = 1.0\nduration = 0.1\n')
    with contextlib.redirect_stderr(io.StringIO()) as err:
        status = cli_main(["run", str(scene), "-q", "-o", str(tmp / "drag.h5")])
    with h5py.File(tmp / "drag.h5", "r") as fh:
        errors += status == 1 and bool(np.isfinite(fh["results/E_kin"][()]).all()) \
            and len(err.getvalue().strip().splitlines()) == 1
    n = len(cases) + 3
    row("Non-finite step: NaN state or inf rates after a converged step (injected), an "
        "output overflowing (E_kin of v = 1e160 m/s), rho_f = 1e300 with a kick (API, "
        "`rodfmu run`)", n, f"{errors} SolverErrors at the last finite state (CLI: exit 1, "
        "finite results saved)", n - errors)


def rodfmu_solver_error():
    from rodfmu.simulation import SolverError
    return SolverError


def times():
    """Times that cannot resolve dt, into the past, or not numbers: refused up front."""
    scene = Scene.with_ends("CF", numerics=Numerics(N=8, dt=0.01))
    refused = 0
    starts = (1e10, 1e12, 1e300, math.nan, math.inf, "0")
    for t0 in starts:
        try:
            Simulation(scene, t0=t0)
        except ValueError:
            refused += 1
    sim = Simulation(scene)
    sim.advance_to(0.05)
    calls = [(sim.step, "0.01"), (sim.step, True), (sim.advance_to, "1"),
             (sim.advance_to, -1.0), (sim.advance_to, 0.04)]
    for func, arg in calls:
        try:
            func(arg)
        except ValueError:
            refused += sim.t == 0.05
    far = Simulation(scene, t0=1e6)
    far.advance_to(1e6 + 1.0)
    exact = far.t == 1e6 + 1.0 and far.n_steps == 100
    n = len(starts) + len(calls) + 1
    row("Time: t0 = 1e10, 1e12, 1e300 s at dt = 0.01 s (cannot resolve dt), NaN, inf, '0'; "
        "step('0.01'), step(True), advance_to('1'), into the past; t0 = 1e6 s + 1 s",
        n, f"{refused} refused up front; t0 = 1e6: {'lands exactly, 100 steps' if exact else 'off'}",
        n - refused - exact)


def _one_line_cli(args, timeout=10.0):
    err = io.StringIO()
    t0 = time.monotonic()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            status = cli_main(args)
        except BaseException as exc:          # a traceback: a broken promise
            return False, f"{type(exc).__name__}"
    lines = err.getvalue().strip().splitlines()
    return (status in (1, 2) and len(lines) == 1 and lines[0].startswith("rodfmu: error: ")
            and time.monotonic() - t0 < timeout), lines[0] if lines else ""


def outputs(tmp: Path):
    """Outputs that are not a new name or a regular file; a full disk."""
    import errno

    import rodfmu.io as rio
    scene = tmp / "s.toml"
    scene.write_text('ends = "CF"\nt_end = 0.05\n[numerics]\nN = 8\ndt = 0.01\n'
                     '[outputs]\nshape = true\n')
    good_run = tmp / "good.h5"
    with contextlib.redirect_stdout(io.StringIO()):
        cli_main(["run", str(scene), "-q", "-o", str(good_run)])
    victim = tmp / "victim"
    victim.write_bytes(b"precious")
    for ext in ("h5", "png", "mp4", "xmf"):
        (tmp / f"link.{ext}").symlink_to(victim)
        os.mkfifo(tmp / f"fifo.{ext}")
    targets = {"/dev/full": "/dev/full", "FIFO": "fifo.{}", "symlink": "link.{}",
               "NUL": "a\x00.{}", "300-byte name": "x" * 300 + ".{}", "folder": str(tmp)}
    good = tried = 0
    for what, name in targets.items():
        out = {ext: str(tmp / name.format(ext)) for ext in ("h5", "png", "mp4", "xmf")}
        for args in (["run", str(scene), "-q", "-o", out["h5"]],
                     ["plot", str(good_run), "-o", out["png"]],
                     ["animate", str(good_run), "-q", "-o", out["mp4"]],
                     ["export-xdmf", str(good_run), "-o", out["xmf"]]):
            tried += 1
            ok, _ = _one_line_cli(args)
            good += ok and victim.read_bytes() == b"precious"
    before = good_run.read_bytes()
    real = rio._fsync_path

    def full(path, directory=False):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
    rio._fsync_path = full
    try:
        tried += 1
        ok, line = _one_line_cli(["run", str(scene), "-q", "-o", str(good_run)])
        good += ok and "no space left" in line and good_run.read_bytes() == before
        tried += 1
        ok, line = _one_line_cli(["export-xdmf", str(good_run)])
        good += ok and "no space left" in line and good_run.read_bytes() == before
    finally:
        rio._fsync_path = real
    real_mkstemp = tempfile.mkstemp

    def read_only(*args, **kwargs):           # a read-only mount (root ignores modes)
        raise OSError(errno.EROFS, os.strerror(errno.EROFS))
    tempfile.mkstemp = read_only
    try:
        for args in (["run", str(scene), "-q", "-o", str(tmp / "ro.h5")],
                     ["plot", str(good_run), "-o", str(tmp / "ro.png")],
                     ["export-xdmf", str(good_run)]):
            tried += 1
            ok, line = _one_line_cli(args)
            good += ok and "Read-only" in line and good_run.read_bytes() == before
    finally:
        tempfile.mkstemp = real_mkstemp
    left = len(list(tmp.glob(".tmp-*")))
    row("Outputs: /dev/full, a FIFO, a symlink, a NUL or a 300-byte name, a folder x run, "
        "plot, animate, export-xdmf; a full disk (ENOSPC) during run and export-xdmf; a "
        "read-only folder (EROFS) x run, plot, export-xdmf", tried,
        f"{good} one-line errors, target unchanged (full disk: 'no space left', previous file "
        f"intact); {left} temporaries left", tried - good + left)


def results_files(tmp: Path):
    """Damaged results files (checksum) and crafted ones (links, external or virtual data,
    declared shapes, unwritten chunks, non-numbers)."""
    from rodfmu.viz.results import Results, ResultsError
    sim = Simulation(Scene.with_ends("CF", numerics=Numerics(N=8, dt=0.01), t_end=0.05,
                                     outputs=Outputs(shape=True)))
    sim.run()
    path = tmp / "run.h5"
    sim.save(path)
    pristine = path.read_bytes()
    with h5py.File(path, "r") as fh:
        reference = {k: fh["results"][k][()] for k in fh["results"]}
    outcome = {"refused": 0, "identical": 0, "different": 0}
    trials = 200
    for data in flipped(pristine, trials):
        path.write_bytes(data)
        try:
            with Results.open(path) as res:
                same = all(np.array_equal(res[k], v) for k, v in reference.items())
            outcome["identical" if same else "different"] += 1
        except ResultsError:
            outcome["refused"] += 1
        except Exception:
            outcome["different"] += 1
    row("Results file: random single-bit flips, read with the checksum", trials,
        f"{outcome['refused']} refused, {outcome['identical']} read identical (flip in unused "
        "bytes)", outcome["different"])
    outside = tmp / "outside.bin"
    outside.write_bytes(np.arange(6.0).tobytes())
    with h5py.File(tmp / "other.h5", "w") as other:
        other["t"] = np.arange(6.0)
    builders = {
        "external storage": lambda g: g.create_dataset("t", shape=(6,), dtype="<f8",
                                                       external=[(str(outside), 0, 48)]),
        "external link": lambda g: g.__setitem__("t", h5py.ExternalLink(str(tmp / "other.h5"),
                                                                        "/t")),
        "virtual, source missing": lambda g: g.create_virtual_dataset("t", _layout(tmp), 0.0),
        "declared (1e8, 9, 3)": lambda g: (g.__setitem__("t", np.arange(6.0)), g.create_dataset(
            "centerline", shape=(10 ** 8, 9, 3), dtype="<f8", chunks=(1, 9, 3))),
        "unwritten chunks": lambda g: (g.__setitem__("t", np.arange(6.0)), g.create_dataset(
            "E_kin", shape=(6,), dtype="<f8", chunks=(2,))),
        "strings": lambda g: g.__setitem__("t", np.array([b"0", b"1"])),
        "1 KiB garbage in the centerline": None,
        "no checksum": "strip",
    }
    good = tried = 0
    for what, build in builders.items():
        crafted = tmp / f"crafted-{len(ROWS)}-{tried}.h5"
        if build is None or build == "strip":
            crafted.write_bytes(pristine)
            with h5py.File(crafted, "r+") as fh:
                if build is None:
                    c = fh["results/centerline"]
                    flat = c[()].reshape(-1)
                    flat[:128] = np.frombuffer(os.urandom(1024), dtype=np.float64)
                    c[...] = flat.reshape(c.shape)
                else:
                    del fh.attrs["sha256"]
        else:
            with h5py.File(crafted, "w") as fh:
                build(fh.create_group("results"))
        for args in (["plot", str(crafted), "-o", str(tmp / "p.png")],
                     ["export-xdmf", str(crafted)],
                     ["animate", str(crafted), "-q", "-o", str(tmp / "m.mp4")]):
            tried += 1
            ok, _ = _one_line_cli(args)
            good += ok and not (tmp / "p.png").exists() and not (tmp / "m.mp4").exists()
    row("Results file crafted: external raw storage (/etc/passwd-like), external link, virtual "
        "dataset with its source missing, a declared (1e8, 9, 3) centerline, unwritten chunks, "
        "strings, 1 KiB of garbage in the centerline, no checksum x plot, export-xdmf, animate",
        tried, f"{good} one-line errors, nothing written", tried - good)


def _layout(tmp):
    layout = h5py.VirtualLayout(shape=(6,), dtype="<f8")
    layout[:] = h5py.VirtualSource(str(tmp / "missing.h5"), "t", shape=(6,))
    return layout


def reads(tmp: Path):
    """Inputs that never end or block; memory-hungry requests; peers that do not speak dask."""
    from test_files import _peer as peer
    os.mkfifo(tmp / "fifo.toml")
    (tmp / "big.toml").write_bytes(b"# " + b"x" * (2 << 20) + b"\n")
    (tmp / "deep.toml").write_text("a = " + "[" * 100_000 + "]" * 100_000 + "\n")
    sim = Simulation(Scene.with_ends("CF", numerics=Numerics(N=8, dt=0.01), t_end=0.05,
                                     outputs=Outputs(shape=True)))
    sim.run()
    sim.save(tmp / "run.h5")
    (tmp / "sweep.toml").write_text('[scene]\nends = "CF"\n[grid]\n"loads.F" = [1.0]\n')

    cases = [[cmd, str(path)] + (["-q", "-o", str(tmp / "o.h5")] if cmd == "run" else [])
             for cmd in ("validate", "run")
             for path in (tmp / "fifo.toml", "/dev/zero", tmp / "big.toml", tmp / "deep.toml")]
    cases += [["animate", str(tmp / "run.h5"), "-q", "-o", str(tmp / "m.mp4"), "--speed", "1e-9"],
              ["animate", str(tmp / "run.h5"), "-q", "-o", str(tmp / "m.mp4"), "--size",
               "100000x100000"],
              ["animate", str(tmp / "run.h5"), "-q", "-o", str(tmp / "m.mp4"), "--dpi", "1000000"]]
    cases += [["sweep", str(tmp / "sweep.toml"), "--scheduler", peer(reply), "--out",
               str(tmp / "sw.h5")] for reply in (None, b"", b"\xff" * 16 + b"garbage",
                                                  b"HTTP/1.1 400 Bad Request\r\n\r\n")]
    good = sum(_one_line_cli(args)[0] for args in cases)
    row("Reads: a FIFO, /dev/zero, a 2 MiB and a 100 000-deep TOML x validate and run; animate "
        "--speed 1e-9, --size 100000x100000, --dpi 1e6; --scheduler a port that is silent, "
        "closes, answers garbage or HTTP", len(cases), f"{good} one-line errors within 10 s",
        len(cases) - good)


def package_kernels(tmp: Path):
    """Valid pickles put in place of the package's numba cache files, in a fresh process."""
    import pickle
    import textwrap
    pkg = tmp / "pkg"
    pkg.mkdir(mode=0o700)
    (pkg / "tinykernel.py").write_text("from numba import njit\n\n\n@njit(cache=True)\n"
                                       "def f(x):\n    return 2 * x + 1\n")
    script = textwrap.dedent("""
        import sys
        from pathlib import Path
        from rodfmu import kernel_cache as kc
        kc.guard(Path(sys.argv[1]))
        sys.path.insert(0, sys.argv[1])
        import tinykernel
        print(tinykernel.f(20))
    """)
    run = lambda: subprocess.run([sys.executable, "-c", script, str(pkg)], capture_output=True,
                                 text=True, timeout=300)
    run()
    marker = tmp / "marker"
    payload = pickle.dumps(_Opener(marker))
    good = tried = 0
    for which in ("*.nbc", "*.nbi", "*.nb?"):
        for path in (pkg / "__pycache__").glob(which):
            path.write_bytes(payload)
        out = run()
        tried += 1
        good += out.returncode == 0 and out.stdout.split()[-1] == "41" and not marker.exists()
    row("Package numba cache: live pickles in place of the data, the index, or both, fresh "
        "process", tried, f"{good} compiled again, payload never loaded", tried - good)


class _Opener:
    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return (open, (str(self.path), "w"))


def main(argv=None):
    argparse.ArgumentParser(description=__doc__.strip().splitlines()[0]).parse_args(argv)
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        for sub in ("api", "fmu", "cli", "cache", "atomic", "sig", "sweep", "restores",
                    "nonfinite", "outputs", "results", "reads", "kernels"):
            (tmp / sub).mkdir()
        states_api()
        restores(tmp / "restores")
        non_finite(tmp / "nonfinite")
        times()
        outputs(tmp / "outputs")
        results_files(tmp / "results")
        reads(tmp / "reads")
        package_kernels(tmp / "kernels")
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
