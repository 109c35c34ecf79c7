"""FMU benchmark (issue 4): the cost of the FMI face, and the time to initialise RodFMU.

1. **Cost per doStep.** The same internal steps (FF base state at slack 0.3,
   N = 32, F = 25 N/m, Morison drag, a kick) advanced over 1 s: at the FMU's default
   numerics (dt = 25 ms, communication steps of 50 ms: 2 internal steps each, the row the
   ≤ 5 % target is about), and at dt = 1 ms in communication steps of 1, 10 and 100
   internal steps, through

   - the Python API: ``Simulation.advance_to`` (bare), and with ``outputs()``
     read after each communication step (what the FMU computes in every doStep);
   - fmpy's ``FMU2Slave``: ``doStep`` alone, and with ``getReal`` of every
     Real output after each step (what a master does).

   Wall time (the FMU computes in its model process, so this process's CPU time would not
   see its work), minimum over ``--repeats`` interleaved repetitions from the same state (rolled back with
   ``Simulation.set_state`` and ``fmi2SetFMUstate``). The ratio FMU / Python
   API, like for like, is the FMI overhead.

2. **Time to initialise**, each in a fresh process, with the FMU extracted to a
   fresh folder and an empty HOME and cache (a machine that never ran RodFMU): at the
   default parameters (their base state is shipped in the FMU) and at slack 0.25 (its base
   state is computed). Wall time of ``fmi2Instantiate`` (the model process starts),
   ``fmi2ExitInitializationMode`` (kernels loaded from the FMU, base state, Simulation)
   and the first ``fmi2DoStep``, and of the whole process.

Run from the repository root (the FMU is built first if missing or stale)::

    .venv/bin/python benchmarks/bench_fmu.py               # ≈ 2 min
    .venv/bin/python benchmarks/bench_fmu.py --quick       # smoke run
    .venv/bin/python benchmarks/bench_fmu.py --spin        # the socket watched or not
    .venv/bin/python benchmarks/bench_fmu.py --kernels     # host's kernels vs x86-64-v3
    .venv/bin/python benchmarks/bench_fmu.py --steady OLD.fmu   # a running co-simulation

Writes ``results/benchmarks/bench_fmu.md`` and ``bench_fmu.json``.
"""
from __future__ import annotations

import argparse
import atexit
import json
import os
import platform
import shutil
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
RESULTS = Path("results") / "benchmarks"   # in the current folder (-o/--out: elsewhere)
from rodfmu.fmu.build import ensure_fmu  # noqa: E402
DEFAULT_DEST = REPO / "build" / "RodFMU.fmu"
BUILD_CACHE = None                  # the runtime cache: $RODFMU_CACHE_DIR/fmu-runtime

from rodfmu import Fluid, Loads, Numerics, Outputs, Perturbation, Simulation  # noqa: E402
from rodfmu.base_state import base_state  # noqa: E402

SCENE = {"ends": "FF", "base_state.slack": 0.3, "loads.F": 25.0, "fluid.drag": "morison",
         "perturbation.amplitude": 0.05, "perturbation.plane": "out", "numerics.N": 32}
# Enumeration items of the FMU (bc = 1 is FF, ...), as its model description numbers them
ITEMS = {"ends": ("FF", "PF", "CF", "HF"), "fluid.drag": ("none", "morison", "linear"),
         "perturbation.plane": ("in", "out"), "numerics.controller": ("constant", "pi")}


def fmu_values(values: dict) -> dict:
    """``values`` with Enumeration item names replaced by their numbers."""
    return {k: ITEMS[k].index(v) + 1 if k in ITEMS and isinstance(v, str) else v
            for k, v in values.items()}
SPAN = 1.0                        # simulated time per timing [s]
# (internal step dt [s], internal steps per communication step): first the FMU's default
# numerics (dt = 25 ms, DefaultExperiment stepSize 50 ms), then fine steps in blocks
ROWS = ((0.025, 2), (1e-3, 1), (1e-3, 10), (1e-3, 100))

INIT_PROBE = r"""
import json, sys, time
t_start = time.perf_counter()
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
path, values = sys.argv[1], json.loads(sys.argv[2])
md = read_model_description(path)
vr = {v.name: v.valueReference for v in md.modelVariables}
t0 = time.perf_counter()
fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier="RodFMU",
                instanceName="bench")
fmu.instantiate()
t1 = time.perf_counter()
fmu.setupExperiment(startTime=0.0)
for k, v in values.items():
    {str: fmu.setString, int: fmu.setInteger}.get(type(v), fmu.setReal)([vr[k]], [v])
fmu.enterInitializationMode()
fmu.exitInitializationMode()
t2 = time.perf_counter()
fmu.doStep(0.0, float(md.defaultExperiment.stepSize))
t3 = time.perf_counter()
fmu.terminate()
fmu.freeInstance()
print(json.dumps({"imports": t0 - t_start, "instantiate": t1 - t0, "initialize": t2 - t1,
                  "first_step": t3 - t2}))
"""


# --- 1. cost per doStep --------------------------------------------------------------------------
def python_api(cache_dir, dt):
    """A Simulation of SCENE at internal step dt (its base state read from the FMU's cache:
    the same numbers)."""
    N = SCENE["numerics.N"]
    bs = base_state(SCENE["ends"], SCENE["base_state.slack"], N=N, cache=cache_dir)
    scene = bs.scene(fluid=Fluid(drag=SCENE["fluid.drag"]), loads=Loads(F=SCENE["loads.F"]),
                     perturbation=Perturbation(amplitude=SCENE["perturbation.amplitude"],
                                               plane=SCENE["perturbation.plane"]),
                     numerics=Numerics(N=N, dt=dt),
                     outputs=Outputs(follower_moment=True, every=10 ** 9))
    return Simulation(scene, state=bs.state, rates=np.zeros_like(bs.state))


def _unzip_folder() -> str:
    """A folder for one extraction (about 300 MB: the FMU carries its runtime), removed when
    this process ends."""
    folder = tempfile.mkdtemp(prefix="rodfmu-bench-unzipped-")
    atexit.register(shutil.rmtree, folder, ignore_errors=True)
    return folder


def fmu_slave(fmu_path, dt):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    md = read_model_description(fmu_path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(fmu_path, unzipdir=_unzip_folder()),
                    modelIdentifier="RodFMU", instanceName="bench")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    for k, v in fmu_values({**SCENE, "numerics.dt": dt}).items():
        {str: fmu.setString, int: fmu.setInteger}.get(type(v), fmu.setReal)([vr[k]], [v])
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    reals = [v.valueReference for v in md.modelVariables
             if v.causality == "output" and v.type == "Real"]
    return fmu, reals


def _timed(run):
    w0 = time.perf_counter()
    run()
    return time.perf_counter() - w0


def doStep_costs(fmu_path, repeats):
    """{(dt, block, variant): min wall seconds per communication step}."""
    cache = Path(tempfile.gettempdir()) / "rodfmu-bench-bs"
    pairs = {dt: (python_api(cache, dt), fmu_slave(fmu_path, dt)) for dt, _ in ROWS}
    starts = {dt: (sim.get_state(), fmu.getFMUstate()) for dt, (sim, (fmu, _)) in pairs.items()}
    best = {}
    for _ in range(repeats):
        for dt, block in ROWS:
            sim, (fmu, reals) = pairs[dt]
            start_py, start_fmu = starts[dt]
            h = block * dt
            n = max(1, round(SPAN / h))

            def py(read):
                sim.set_state(start_py)
                for k in range(1, n + 1):
                    sim.advance_to(k * h)
                    if read:
                        sim.outputs()

            def fm(read):
                fmu.setFMUstate(start_fmu)
                t = 0.0
                for _ in range(n):
                    fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
                    t += h
                    if read:
                        fmu.getReal(reals)

            # interleaved, so that a change of the machine's load hits every variant alike
            for variant, run in (("python", lambda: py(False)), ("python+outputs", lambda: py(True)),
                                 ("fmu", lambda: fm(False)), ("fmu+getReal", lambda: fm(True))):
                key = (dt, block, variant)
                best[key] = min(best.get(key, np.inf), _timed(run) / n)
    for dt, (_, (fmu, _)) in pairs.items():
        fmu.freeFMUstate(starts[dt][1])
        fmu.terminate()
        fmu.freeInstance()
    return best


# --- 1b. where a doStep's extra time goes ---------------------------------------------------------
def _child_cpu_seconds(pid: int) -> float:
    """utime + stime of process ``pid`` [s] (/proc/<pid>/stat)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _model_process() -> int:
    """The pid of this process's model process (its one child running the FMU's runtime)."""
    runtime = "rodfmu-runtime"
    for entry in os.scandir("/proc"):
        if entry.name.isdigit():
            try:
                with open(f"/proc/{entry.name}/stat") as f:
                    stat = f.read()
            except OSError:
                continue
            if f"({runtime})" in stat and int(stat.rsplit(")", 1)[1].split()[1]) == os.getpid():
                return int(entry.name)
    raise RuntimeError("no model process of this benchmark found")


def request_handler(dt):
    """The model process's request handler (``runtime.Server``) in this process, its slave
    initialised with SCENE at internal step ``dt`` [s]: what the model process runs, without
    the socket."""
    from rodfmu.fmu import protocol as P, runtime as R
    server = R.Server([])
    server.handle(P.NEW, P.Reader(P.Writer().str("").str("bench").u8(0).bytes()))
    slave = server.slave
    slave.setup_experiment(0.0)
    setters = {v.name: v.setter for v in slave.vars.values()}
    for k, v in fmu_values({**SCENE, "numerics.dt": dt}).items():
        setters[k](v)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    return server


def breakdown(fmu_path, dt=1e-3, n=2000, repeats=3) -> dict:
    """ms per doStep of one internal step: the API's CPU time (advance_to + outputs), the
    slave's do_step in this process (the model process's Python around the step, without
    the socket), and the model process's CPU time and the host's wall time through the FMU.
    The differences say which part of the FMU's extra cost is the process boundary itself."""
    from rodfmu.fmu import protocol as P
    cache = Path(tempfile.gettempdir()) / "rodfmu-bench-bs"
    sim = python_api(cache, dt)
    server = request_handler(dt)
    fmu, _ = fmu_slave(fmu_path, dt)
    child = _model_process()
    best, t_fmu = {}, 0.0

    def keep(key, value):
        best[key] = min(best.get(key, np.inf), value * 1e3 / n)
    for _ in range(repeats):
        c0, t = time.process_time(), sim.t
        for k in range(1, n + 1):
            sim.advance_to(t + k * dt)
            sim.outputs()
        keep("API, CPU", time.process_time() - c0)
        c0, t = time.process_time(), server.slave._sim.t
        for _ in range(n):
            server.handle(P.STEP, P.Reader(struct.pack("<dd", t, dt)))
            t += dt
        keep("model process's request handler in this process, CPU", time.process_time() - c0)
        c0, w0 = _child_cpu_seconds(child), time.perf_counter()
        for _ in range(n):
            fmu.doStep(currentCommunicationPoint=t_fmu, communicationStepSize=dt)
            t_fmu += dt
        keep("model process, CPU", _child_cpu_seconds(child) - c0)
        keep("FMU doStep, host wall", time.perf_counter() - w0)
    fmu.terminate()
    fmu.freeInstance()
    return best


# --- 1c. two suspects of the boundary's cost, each against its alternative in one run -------------
KERNEL_PROBE = r"""
import sys, time
sys.path.insert(0, sys.argv[1])
import bench_fmu as B
from pathlib import Path
sim = B.python_api(Path(sys.argv[2]), B.ROWS[0][0])
start, h = sim.get_state(), B.ROWS[0][0] * B.ROWS[0][1]
def run():
    sim.set_state(start)
    for k in range(1, 101):
        sim.advance_to(k * h)
        sim.outputs()
run()
print(min(B._timed(run) for _ in range(int(sys.argv[3]))) / 100)
"""


def kernel_costs(rounds=3, repeats=20) -> dict:
    """{cpu: [ms per doStep of the API at the default numerics, one per round]}: the API with
    the host's own kernels against the API with kernels compiled for x86-64-v3 (the FMU's set),
    each in a fresh process, alternated. The v3 cache is compiled once into a temporary folder
    (about a minute, not timed)."""
    cache = Path(tempfile.gettempdir()) / "rodfmu-bench-bs"
    v3 = Path(tempfile.mkdtemp(prefix="rodfmu-bench-v3-"))
    atexit.register(shutil.rmtree, v3, ignore_errors=True)
    envs = {"host": {}, "x86-64-v3": {"NUMBA_CPU_NAME": "x86-64-v3", "NUMBA_CACHE_DIR": str(v3)}}
    out = {cpu: [] for cpu in envs}
    for r in range(rounds + 1):                 # round 0 compiles (and is not kept)
        for cpu, extra in envs.items():
            done = subprocess.run([sys.executable, "-c", KERNEL_PROBE, str(HERE), str(cache),
                                   str(1 if r == 0 else repeats)], env={**os.environ, **extra},
                                  capture_output=True, text=True)
            if done.returncode:
                raise RuntimeError(f"the {cpu} probe failed:\n{done.stderr[-2000:]}")
            if r:
                out[cpu].append(float(done.stdout.split()[-1]) * 1e3)
    return out


def spin_costs(fmu_path, repeats=20) -> dict:
    """{RODFMU_SPIN_US: (API+outputs ms, FMU+getReal ms)} per doStep at the default numerics,
    minimum over interleaved repetitions: the face and the model process blocking at once
    (0) against watching the socket first (200 µs, what the default does on a machine with a
    core to spare). Each setting has an instance of its own (the model process reads the
    variable when it starts, the face at every call)."""
    dt, block = ROWS[0]
    h, n = dt * block, round(SPAN / (dt * block))
    sim = python_api(Path(tempfile.gettempdir()) / "rodfmu-bench-bs", dt)
    start = sim.get_state()
    old = os.environ.get("RODFMU_SPIN_US")
    pairs = {}
    for us in ("0", "200"):
        os.environ["RODFMU_SPIN_US"] = us
        fmu, reals = fmu_slave(fmu_path, dt)
        pairs[us] = (fmu, reals, fmu.getFMUstate())
    best = {us: [np.inf, np.inf] for us in pairs}

    def api():
        sim.set_state(start)
        for k in range(1, n + 1):
            sim.advance_to(k * h)
            sim.outputs()
    try:
        for _ in range(repeats):
            for us, (fmu, reals, state) in pairs.items():
                os.environ["RODFMU_SPIN_US"] = us

                def through_fmu():
                    fmu.setFMUstate(state)
                    for k in range(n):
                        fmu.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
                        fmu.getReal(reals)
                best[us][0] = min(best[us][0], _timed(api) / n * 1e3)
                best[us][1] = min(best[us][1], _timed(through_fmu) / n * 1e3)
    finally:
        for fmu, _, state in pairs.values():
            fmu.freeFMUstate(state)
            fmu.terminate()
            fmu.freeInstance()
        if old is None:
            os.environ.pop("RODFMU_SPIN_US", None)
        else:
            os.environ["RODFMU_SPIN_US"] = old
    return {us: tuple(v) for us, v in best.items()}


def steady_costs(fmu_paths, repeats=9, n=200) -> dict:
    """ms per doStep at the default numerics on a co-simulation that goes on (no rollback
    between repetitions: the flapping after its start), minimum over ``repeats`` interleaved
    blocks of ``n`` doSteps: the API (advance_to + outputs()), the model process's request
    handler run in this process (the API plus the slave's Python), and doStep + getReal through
    each FMU of ``fmu_paths`` (each with a process of its own, the default watching rule)."""
    from rodfmu.fmu import protocol as P
    dt, block = ROWS[0]
    h = dt * block
    sim = python_api(Path(tempfile.gettempdir()) / "rodfmu-bench-bs", dt)
    server = request_handler(dt)
    fmus = {str(path): fmu_slave(path, dt) for path in fmu_paths}
    clock = {name: 0.0 for name in fmus}      # each FMU's communication point [s]

    def api():
        for _ in range(n):
            sim.advance_to(sim.t + h)
            sim.outputs()

    def handler():
        for _ in range(n):
            server.handle(P.STEP, P.Reader(struct.pack("<dd", server.slave._sim.t, h)))

    def through(name):
        fmu, reals = fmus[name]

        def run():
            t = clock[name]
            for _ in range(n):
                fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
                fmu.getReal(reals)
                t += h
            clock[name] = t
        return run
    runs = {"API + outputs()": api, "request handler in this process": handler,
            **{f"FMU + getReal: {name}": through(name) for name in fmus}}
    best = {}
    try:
        for _ in range(repeats):
            for what, run in runs.items():
                best[what] = min(best.get(what, np.inf), _timed(run) / n * 1e3)
    finally:
        for fmu, _ in fmus.values():
            fmu.terminate()
            fmu.freeInstance()
    return best


# --- 2. time to initialise -----------------------------------------------------------------------
INIT_CASES = {"defaults (base state shipped)": {}, "slack 0.25 (base state computed)":
              {"base_state.slack": 0.25}}


def init_times(fmu_path, repeats):
    """{case: [timings...]}, each in a fresh process with an empty HOME and cache."""
    return {case: [_probe(fmu_path, values) for _ in range(repeats)]
            for case, values in INIT_CASES.items()}


def _probe(fmu_path, values):
    home = Path(tempfile.mkdtemp(prefix="rodfmu-bench-home-"))
    env = {k: v for k, v in os.environ.items() if not k.startswith(("RODFMU", "XDG", "NUMBA"))}
    env.update(HOME=str(home), TMPDIR=str(home))
    try:
        w0 = time.perf_counter()
        done = subprocess.run([sys.executable, "-c", INIT_PROBE, str(fmu_path),
                               json.dumps(fmu_values(values))],
                              env=env, capture_output=True, text=True, check=True)
        result = json.loads(done.stdout.strip().splitlines()[-1])
        result["process"] = time.perf_counter() - w0
    finally:
        shutil.rmtree(home, ignore_errors=True)
    return result


def clean_root_init(fmu_path, repeats):
    """First initialization in a clean Debian root (no Python; tests/clean_root.py) by the C
    host of the tests, as nobody with an empty environment, a fresh extraction each time:
    the host's INIT_SECONDS (fmi2Instantiate to the end of fmi2ExitInitializationMode)."""
    sys.path.insert(0, str(REPO / "tests"))
    import clean_root
    from fmpy import read_model_description
    root = clean_root.make_root()
    host = Path(tempfile.mkdtemp(prefix="rodfmu-bench-host-")) / "host"
    subprocess.run(["gcc", "-O1", "-o", str(host), str(REPO / "tests" / "fmu_c_host.c"),
                    "-ldl", "-lm", "-lpthread"], check=True)
    md = read_model_description(fmu_path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    times = []
    with clean_root.Proc(root):
        for k in range(repeats):
            inside = clean_root.install(root, fmu_path, host, name=f"rodfmu-bench-{k}")
            done = clean_root.run_host(root, inside, [md.guid, "run", "0.05", "0.05",
                                                      str(vr["E_kin"])])
            line = next(l for l in done.stdout.splitlines() if l.startswith("INIT_SECONDS"))
            times.append(float(line.split()[1]))
            shutil.rmtree(root / str(inside).lstrip("/"), ignore_errors=True)
    return times


# --- 3. the FMU's default numerics: accuracy and cost -------------------------------------------------
# The flapping scene of docs/accuracy.md (FF, slack 0.3, F = 25 N/m, in-plane kick 0.01 N/m);
# errors over 15-25 s against a fine run, CPU seconds per simulated second.
CANDIDATES = ((24, 0.04), (32, 0.025), (48, 0.02), (64, 1e-3))
REFERENCE = (128, 0.005)


def _flapping(N, dt, t_end=25.0):
    from rodfmu import Scene
    from rodfmu.analysis import dominant_frequency
    bs = base_state("FF", 0.3, N=N, cache=Path(tempfile.gettempdir()) / "rodfmu-bench-bs")
    scene = Scene.with_ends("FF", loads=Loads(F=25.0),
                            perturbation=Perturbation(amplitude=0.01, plane="in"),
                            numerics=Numerics(N=N, dt=dt),
                            outputs=Outputs(every=max(1, round(0.01 / dt))), t_end=t_end)
    sim = Simulation(scene, state=bs.state, rates=np.zeros_like(bs.state))
    c0 = time.process_time()
    r = sim.run()
    cpu = time.process_time() - c0
    t = r["t"]
    k = t >= 15.0
    w = np.hanning(k.sum())
    mean = lambda y: float((w * y[k]).sum() / w.sum())     # Hann-weighted, as docs/accuracy.md
    return {"omega": dominant_frequency(t, r["r_mid"][:, 0], t_start=15.0).omega,
            "M0_y rms": mean(r["M0"][:, 1] ** 2) ** 0.5, "E_bend mean": mean(r["E_bend"]),
            "F0_z mean": mean(r["F0"][:, 2]), "cpu_per_s": cpu / t_end}


def default_numerics(fmu_path):
    """Errors and cost of the candidate (N, dt); the FMU's default experiment through fmpy
    with numerics.controller constant and pi (CPU s of this process per simulated second)."""
    from fmpy import simulate_fmu
    ref = _flapping(*REFERENCE)
    rows = []
    for N, dt in CANDIDATES:
        got = _flapping(N, dt)
        rows.append({"N": N, "dt": dt, "cpu_per_s": got["cpu_per_s"],
                     **{k: abs(got[k] / ref[k] - 1) for k in ref if k != "cpu_per_s"}})
    runs = []
    simulate_fmu(fmu_path, stop_time=0.1)                  # compile / load the cache first
    for label, values, tol in (("constant", {}, None),
                               ("pi, tolerance 1e-2", {"numerics.controller": 2}, 1e-2),
                               ("pi, tolerance 1e-3", {"numerics.controller": 2}, 1e-3)):
        c0, w0 = time.process_time(), time.perf_counter()
        r = simulate_fmu(fmu_path, start_values=values, relative_tolerance=tol)
        runs.append({"mode": label, "cpu": time.process_time() - c0,
                     "wall": time.perf_counter() - w0, "t_end": float(r["time"][-1]),
                     "newton": int(r["newton_iterations"][-1]),
                     "cuts": int(r["step_rejections"][-1])})
    return {"reference": {"N": REFERENCE[0], "dt": REFERENCE[1], **ref}, "rows": rows,
            "fmu_runs": runs}


# --- report ---------------------------------------------------------------------------------------
def report_defaults(d) -> list:
    lines = ["", "## The FMU's default numerics (flapping scene of docs/accuracy.md, 15-25 s)", "",
             f"Reference N = {d['reference']['N']}, dt = {d['reference']['dt']} s "
             f"(ω = {d['reference']['omega']:.4f} rad/s).", "",
             "| N | dt [s] | error ω | error M0_y RMS | error mean E_bend | error mean F0_z | "
             "CPU s per simulated s | × real time |", "|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in d["rows"]:
        lines.append(f"| {r['N']} | {r['dt']:g} | {r['omega']:.2%} | {r['M0_y rms']:.2%} | "
                     f"{r['E_bend mean']:.2%} | {r['F0_z mean']:.2%} | {r['cpu_per_s']:.4f} | "
                     f"{1 / r['cpu_per_s']:.0f} |")
    lines += ["", "Default experiment through fmpy (20 s; process CPU s, wall s):", "",
              "| numerics.controller | reached t [s] | CPU s | wall s | Newton iterations | step cuts |",
              "|---|---:|---:|---:|---:|---:|"]
    for r in d["fmu_runs"]:
        lines.append(f"| {r['mode']} | {r['t_end']:g} | {r['cpu']:.2f} | {r['wall']:.2f} | "
                     f"{r['newton']} | {r['cuts']} |")
    return lines


def report(costs, inits, args, defaults=None) -> str:
    lines = [f"# bench_fmu ({platform.processor() or platform.machine()}, "
             f"{os.cpu_count()} cores, python {platform.python_version()})", "",
             f"`{' '.join(['.venv/bin/python', 'benchmarks/bench_fmu.py', *args])}`", "",
             f"Scene: FF, slack {SCENE['base_state.slack']}, N = {SCENE['numerics.N']}, "
             f"F = {SCENE['loads.F']} N/m, Morison drag, out-of-plane kick; {SPAN:g} s "
             "simulated.", "",
             "## Cost per communication step (wall ms, min over repeats)", "",
             "| dt [s] | internal steps / doStep | Python API | + outputs() | FMU doStep | "
             "+ getReal | FMU / API (bare) | FMU+getReal / API+outputs |",
             "|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for dt, block in ROWS:
        c = {v: costs[(dt, block, v)] * 1e3 for v in
             ("python", "python+outputs", "fmu", "fmu+getReal")}
        label = f"{dt:g} (the FMU's default)" if (dt, block) == ROWS[0] else f"{dt:g}"
        lines.append(f"| {label} | {block} | {c['python']:.3f} | {c['python+outputs']:.3f} | "
                     f"{c['fmu']:.3f} | {c['fmu+getReal']:.3f} | "
                     f"{c['fmu'] / c['python']:.3f} | "
                     f"{c['fmu+getReal'] / c['python+outputs']:.3f} |")
    lines += ["", "## Time to initialise, fresh process, fresh extraction (wall s, median)", "",
              "| case | instantiate | exitInitializationMode | first doStep | "
              "instantiate → first step | whole process |", "|---|---:|---:|---:|---:|---:|"]
    for state, runs in inits.items():
        med = {k: float(np.median([r[k] for r in runs])) for k in runs[0]}
        total = med["instantiate"] + med["initialize"] + med["first_step"]
        lines.append(f"| {state} | {med['instantiate']:.2f} | {med['initialize']:.2f} | "
                     f"{med['first_step']:.2f} | {total:.2f} | {med['process']:.2f} |")
    if defaults is not None:
        lines += report_defaults(defaults)
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=5, help="timing repetitions (default 5)")
    p.add_argument("--init-repeats", type=int, default=2, help="fresh-process repetitions")
    p.add_argument("--quick", action="store_true", help="1 repetition of each")
    p.add_argument("--fmu", type=Path, default=DEFAULT_DEST)
    p.add_argument("--clean-root", type=int, default=0, metavar="N",
                   help="also time N first initializations in a clean Debian root (root only)")
    p.add_argument("--breakdown", action="store_true",
                   help="only: where a doStep of one internal step spends its extra time "
                        "(CPU of the API, of the model process's handler in this process, of "
                        "the model process; the host's wall time)")
    p.add_argument("--defaults", action="store_true",
                   help="also measure the accuracy and cost of the FMU's default numerics "
                        "(about 2 min more)")
    p.add_argument("--kernels", action="store_true",
                   help="only: the API at the default numerics with the host's kernels against "
                        "the FMU's x86-64-v3 set (fresh processes, alternated; a minute to "
                        "compile the v3 set first)")
    p.add_argument("--spin", action="store_true",
                   help="only: the default row with the socket watched (RODFMU_SPIN_US=200) "
                        "against blocking at once (0), interleaved")
    p.add_argument("--steady", nargs="*", type=Path, metavar="OTHER_FMU",
                   help="only: doStep + getReal on a co-simulation that goes on, against the "
                        "API and the slave's handler in this process, for --fmu and each "
                        "OTHER_FMU (e.g. one built from an earlier commit), interleaved")
    argv = sys.argv[1:] if argv is None else argv
    args = p.parse_args(argv)
    if args.quick:
        args.repeats = args.init_repeats = 1
    if args.kernels:
        rows = kernel_costs()
        print("| kernels | API + outputs(), ms per doStep at the default numerics (one per "
              "round, min of 20) |\n|---|---|")
        for cpu, ms in rows.items():
            print(f"| {cpu} | {', '.join(f'{v:.4f}' for v in ms)} |")
        return 0
    fmu_path = ensure_fmu(args.fmu, cache_dir=BUILD_CACHE)
    if args.spin:
        rows = spin_costs(fmu_path, repeats=max(args.repeats, 5))
        print(f"| RODFMU_SPIN_US | API + outputs() [ms] | FMU + getReal [ms] | ratio |  "
              f"(default numerics, min of {max(args.repeats, 5)}, load {os.getloadavg()[0]:.2f})"
              "\n|---:|---:|---:|---:|")
        for us, (a, f) in rows.items():
            print(f"| {us} | {a:.4f} | {f:.4f} | {f / a:.3f} |")
        return 0
    if args.steady is not None:
        repeats = max(args.repeats, 9)
        rows = steady_costs([fmu_path, *args.steady], repeats=repeats)
        api = rows["API + outputs()"]
        print(f"| ms per doStep at the default numerics, a run that goes on (min of {repeats} "
              f"blocks of 200) | ms | ÷ API |\n|---|---:|---:|")
        for what, ms in rows.items():
            print(f"| {what} | {ms:.4f} | {ms / api:.3f} |")
        return 0
    if args.breakdown:
        rows = breakdown(fmu_path, repeats=args.repeats)
        print("| ms per doStep of one internal step (dt = 1 ms, N = 32; minimum of "
              f"{args.repeats}) | |\n|---|---:|")
        for what, ms in rows.items():
            print(f"| {what} | {ms:.3f} |")
        return 0
    print("time to initialise (fresh processes) ...", flush=True)
    inits = init_times(fmu_path, args.init_repeats)
    print("cost per doStep ...", flush=True)
    costs = doStep_costs(fmu_path, args.repeats)
    defaults = None
    if args.defaults:
        print("default numerics ...", flush=True)
        defaults = default_numerics(fmu_path)
    text = report(costs, inits, argv, defaults)
    if args.clean_root:
        print("first initialization in a clean Debian root ...", flush=True)
        clean = clean_root_init(fmu_path, args.clean_root)
        text += ("\n## First initialization in a clean Debian 12 root (C host, nobody, env -i)"
                 f"\n\nDefault parameters, fresh extraction each: {', '.join(f'{t:.2f}' for t in clean)}"
                 " s (fmi2Instantiate to the end of fmi2ExitInitializationMode).\n")
    print(text)
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "bench_fmu.md").write_text(text)
    (RESULTS / "bench_fmu.json").write_text(json.dumps(
        {"costs_ms": {f"{dt:g}/{b}/{v}": c * 1e3 for (dt, b, v), c in costs.items()},
         "init_s": inits,
         "defaults": defaults},
        indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
