"""RodFMU in other hosts and other processes, as a recipient would run it.

A clean Debian root with no Python, as an unprivileged user with an empty environment; fmpy
on other CPython versions with nothing but fmpy; a plain C host: refusals, the state
machine, a Discard, a double free, a model process killed or hung during doStep, 20
instances in one host, a host killed without freeing, an extraction path that needs
percent-encoding; libcosimpy with a second FMU driving the rod's input F; shipped kernels
that are tampered with; checkpoint/restart across processes.

Each subprocess test states what it measures through observable facts (statuses, logged
messages, processes, files, numbers), never through timings.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu

from rodfmu.io import cache_root
from test_fmu import extracted, fmu, fmu_build, fmu_cache, refs, unzipped  # noqa: F401

H = 0.01
# a small scene: cantilever, straight, at rest, kicked, follower loads on, no fluid
SMALL = {"ends": "CF", "base_state.slack": 0.0, "loads.F": 5.0, "loads.P_tip": 3.0,
         "fluid.drag": "none", "perturbation.amplitude": 0.05, "numerics.N": 8,
         "numerics.dt": 0.01}
T_SMALL = 0.1
OUTPUTS = ["E_bend", "E_kin", "W_follower", "r_mid_x", "F0_z", "M0_y"]


def typed(fmu_path, values: dict) -> dict:
    """``values`` with enumeration items given by name turned into their integer values."""
    md = read_model_description(fmu_path)
    by_name = {v.name: v for v in md.modelVariables}
    out = {}
    for name, value in values.items():
        v = by_name[name]
        if v.type == "Enumeration" and isinstance(value, str):
            value = next(int(i.value) for i in v.declaredType.items if i.name == value)
        out[name] = value
    return out


def fmpy_outputs(fmu_path, values, outputs=OUTPUTS, stop=T_SMALL, **kwargs):
    r = simulate_fmu(extracted(fmu_path), start_values=typed(fmu_path, values), stop_time=stop,
                     output_interval=H, output=outputs, **kwargs)
    return r["time"], np.column_stack([r[n] for n in outputs]).astype(float)


def _python(args, env_changes, cwd):
    env = dict(os.environ)
    for key, value in env_changes.items():
        if value is None:
            env.pop(key, None)
        else:
            env[key] = value
    return subprocess.run([sys.executable, *args], env=env, cwd=cwd, capture_output=True,
                          text=True, timeout=600)


CHECKPOINT = r"""
import json, sys
import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
path, folder, mode = sys.argv[1], sys.argv[2], sys.argv[3]
md = read_model_description(path)
vr = {v.name: v.valueReference for v in md.modelVariables}
kind = {v.name: v.type for v in md.modelVariables}
outs = [v.valueReference for v in md.modelVariables if v.causality == "output"
        and v.type == "Real"]
fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier="RodFMU",
                instanceName=mode)
fmu.instantiate()
fmu.setupExperiment(startTime=0.0)
if mode == "save":
    for k, v in json.loads(sys.argv[4]).items():
        {"Real": fmu.setReal, "Integer": fmu.setInteger, "Enumeration": fmu.setInteger,
         "Boolean": fmu.setBoolean, "String": fmu.setString}[kind[k]]([vr[k]], [v])
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    t = 0.0
    for _ in range(5):
        fmu.doStep(t, 0.01)
        t += 0.01
    open(folder + "/state.bin", "wb").write(fmu.serializeFMUstate(fmu.getFMUstate()))
    json.dump(t, open(folder + "/t.json", "w"))
else:               # restart: no initialization, the state brings everything
    fmu.setFMUstate(fmu.deSerializeFMUstate(open(folder + "/state.bin", "rb").read()))
    t = json.load(open(folder + "/t.json"))
rows = []
for _ in range(5):
    fmu.doStep(t, 0.01)
    t += 0.01
    rows.append(fmu.getReal(outs))
np.save(folder + f"/{mode}.npy", np.array(rows))
fmu.terminate()
fmu.freeInstance()
"""


def test_serialized_state_restarts_in_a_new_process(fmu, fmu_cache, tmp_path):
    """Checkpoint/restart: a state saved by one process continues bit for bit in another
    that never initialised (the state carries parameters, rod and the FMI state)."""
    env = {"RODFMU_CACHE_DIR": str(fmu_cache)}
    for mode in ("save", "restart"):
        done = _python(["-c", CHECKPOINT, str(fmu), str(tmp_path), mode,
                        json.dumps(typed(fmu, SMALL))], env, tmp_path)
        assert done.returncode == 0, done.stderr[-3000:]
    np.testing.assert_array_equal(np.load(tmp_path / "restart.npy"),
                                  np.load(tmp_path / "save.npy"))


STEP_FMU_C = r"""
/* "Step": a tiny FMI 2.0 co-simulation FMU in C: output y = level for t >= t_on, else 0. */
#include <stdlib.h>
#include <string.h>
typedef void *C;
typedef unsigned int VR;
typedef enum { OK, Warning, Discard, Error, Fatal, Pending } S;
typedef struct { double level, t_on, t, y; } unit;
#define API __attribute__((visibility("default")))
API const char *fmi2GetTypesPlatform(void) { return "default"; }
API const char *fmi2GetVersion(void) { return "2.0"; }
API C fmi2Instantiate(const char *n, int type, const char *guid, const char *res,
                      const void *cb, int visible, int log) {
    if (type != 1 || strcmp(guid, "{8c4e810f-3df3-4a00-8276-176fa3c9f000}")) return NULL;
    return calloc(1, sizeof(unit));
}
API void fmi2FreeInstance(C c) { free(c); }
API S fmi2SetDebugLogging(C c, int on, size_t n, const char *const cats[]) { return OK; }
API S fmi2SetupExperiment(C c, int td, double tol, double t0, int sd, double stop) {
    ((unit *)c)->t = t0; return OK;
}
static void update(unit *u) { u->y = u->t >= u->t_on - 1e-12 ? u->level : 0.0; }
API S fmi2EnterInitializationMode(C c) { return OK; }
API S fmi2ExitInitializationMode(C c) { update(c); return OK; }
API S fmi2Terminate(C c) { return OK; }
API S fmi2Reset(C c) { memset(c, 0, sizeof(unit)); return OK; }
API S fmi2GetReal(C c, const VR vr[], size_t n, double v[]) {
    unit *u = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] > 2) return Error;
        v[i] = vr[i] == 0 ? u->level : vr[i] == 1 ? u->t_on : u->y;
    }
    return OK;
}
API S fmi2SetReal(C c, const VR vr[], size_t n, const double v[]) {
    unit *u = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] == 0) u->level = v[i]; else if (vr[i] == 1) u->t_on = v[i]; else return Error;
    }
    return OK;
}
API S fmi2DoStep(C c, double t, double h, int np) {
    unit *u = c; u->t = t + h; update(u); return OK;
}
#define NO(name, ...) API S name(__VA_ARGS__) { return Error; }
NO(fmi2GetInteger, C c, const VR vr[], size_t n, int v[])
NO(fmi2GetBoolean, C c, const VR vr[], size_t n, int v[])
NO(fmi2GetString, C c, const VR vr[], size_t n, const char *v[])
NO(fmi2SetInteger, C c, const VR vr[], size_t n, const int v[])
NO(fmi2SetBoolean, C c, const VR vr[], size_t n, const int v[])
NO(fmi2SetString, C c, const VR vr[], size_t n, const char *const v[])
NO(fmi2GetFMUstate, C c, void **s)
NO(fmi2SetFMUstate, C c, void *s)
NO(fmi2FreeFMUstate, C c, void **s)
NO(fmi2SerializedFMUstateSize, C c, void *s, size_t *n)
NO(fmi2SerializeFMUstate, C c, void *s, char b[], size_t n)
NO(fmi2DeSerializeFMUstate, C c, const char b[], size_t n, void **s)
NO(fmi2GetDirectionalDerivative, C c, const VR u[], size_t nu, const VR z[], size_t nz,
   const double dv[], double dz[])
NO(fmi2SetRealInputDerivatives, C c, const VR vr[], size_t n, const int o[], const double v[])
NO(fmi2GetRealOutputDerivatives, C c, const VR vr[], size_t n, const int o[], double v[])
NO(fmi2CancelStep, C c)
NO(fmi2GetStatus, C c, int k, S *v)
NO(fmi2GetRealStatus, C c, int k, double *v)
NO(fmi2GetIntegerStatus, C c, int k, int *v)
NO(fmi2GetBooleanStatus, C c, int k, int *v)
NO(fmi2GetStringStatus, C c, int k, const char **v)
"""

STEP_MD = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Step" guid="{8c4e810f-3df3-4a00-8276-176fa3c9f000}"
  variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="Step" canHandleVariableCommunicationStepSize="true"/>
  <ModelVariables>
    <ScalarVariable name="level" valueReference="0" causality="parameter" variability="fixed"
      initial="exact"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="t_on" valueReference="1" causality="parameter" variability="fixed"
      initial="exact"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="y" valueReference="2" causality="output" variability="discrete"
      initial="calculated"><Real/></ScalarVariable>
  </ModelVariables>
  <ModelStructure><Outputs><Unknown index="3"/></Outputs>
    <InitialUnknowns><Unknown index="3"/></InitialUnknowns></ModelStructure>
</fmiModelDescription>
"""


def gcc():
    if shutil.which("gcc") is None:
        pytest.skip("needs gcc (the FMU build needs it too)")
    return "gcc"


@pytest.fixture(scope="module")
def step_fmu(tmp_path_factory):
    """A second, independent FMU (C, no Python): y = level from t_on on."""
    folder = tmp_path_factory.mktemp("step_fmu")
    (folder / "step.c").write_text(STEP_FMU_C)
    subprocess.run([gcc(), "-shared", "-fPIC", "-O1", "-fvisibility=hidden", "-o",
                    str(folder / "Step.so"), str(folder / "step.c")], check=True,
                   capture_output=True)
    path = folder / "Step.fmu"
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("modelDescription.xml", STEP_MD)
        zf.write(folder / "Step.so", "binaries/linux64/Step.so")
    return path


# the FF flapping scene (bc = FF is the default: libcosim 0.0.6 cannot set Enumerations),
# at rest in its base state until F arrives
DRIVEN = {"base_state.slack": 0.3, "loads.F": 0.0, "perturbation.amplitude": 0.0, "numerics.N": 8,
          "numerics.dt": 0.01}
F_ON, T_ON, T_DRIVEN = 20.0, 0.05, 0.3


def test_libcosimpy_drives_f_from_another_fmu(fmu, refs, step_fmu):
    """libcosim connects Step.y to RodFMU's input F: the rod is at rest until the force
    arrives and then moves exactly as fmpy makes it move with the same F signal."""
    pytest.importorskip("libcosimpy")
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave
    log_output_level(CosimLogLevel.ERROR)
    md = read_model_description(fmu)
    by_name = {v.name: v for v in md.modelVariables}
    assert by_name["loads.F"].causality == "input"
    assert int(by_name["ends"].start) == typed(fmu, {"ends": "FF"})["ends"]
    execution = CosimExecution.from_step_size(round(H * 1e9))       # nanoseconds
    observer = CosimObserver.create_time_series()
    execution.add_observer(observer)
    rod = execution.add_local_slave(CosimLocalSlave(fmu_path=str(fmu), instance_name="rod"))
    src = execution.add_local_slave(CosimLocalSlave(fmu_path=str(step_fmu), instance_name="F"))
    kinds = {v.name: v.type for v in md.modelVariables}
    for name, value in typed(fmu, DRIVEN).items():
        setter = {"Real": execution.real_initial_value, "Integer": execution.integer_initial_value,
                  "Enumeration": execution.integer_initial_value,
                  "Boolean": execution.boolean_initial_value}[kinds[name]]
        setter(rod, refs[name], value)
    execution.real_initial_value(src, 0, F_ON)
    execution.real_initial_value(src, 1, T_ON)
    assert execution.connect_real_variables(src, 2, rod, refs["loads.F"]) == 0     # 0: success
    for name in ("E_kin", "W_follower"):
        assert observer.start_time_series(rod, value_reference=refs[name],
                                          variable_type=CosimVariableType.REAL)
    assert execution.simulate_until(round(T_DRIVEN * 1e9))
    got = {}
    for name in ("E_kin", "W_follower"):
        times, _, values = observer.time_series_real_samples(
            rod, value_reference=refs[name], from_step=0, sample_count=1000)
        got[name] = dict(zip(np.round(np.array(times) * 1e-9, 9), values))
    signal = np.array([(0.0, 0.0), (T_ON, 0.0), (T_ON, F_ON), (T_DRIVEN, F_ON)],
                      dtype=[("time", float), ("loads.F", float)])
    times, want = fmpy_outputs(fmu, DRIVEN, ["E_kin", "W_follower"], stop=T_DRIVEN,
                               input=signal)
    for j, name in enumerate(("E_kin", "W_follower")):
        common = [t for t in np.round(times, 9) if t in got[name]]
        assert len(common) >= len(times) - 2
        a = np.array([got[name][t] for t in common])
        b = want[[list(np.round(times, 9)).index(t) for t in common], j]
        assert np.all(np.abs(a - b) <= 1e-10 * np.abs(want[:, j]).max() + 1e-300), name
    before = [got["W_follower"][t] for t in common if t <= T_ON + 1e-9]
    assert max(abs(w) for w in before) == 0.0           # no force, no work
    assert got["E_kin"][common[-1]] > 1e3 * max(abs(got["E_kin"][t]) for t in common
                                                if t <= T_ON + 1e-9) + 1e-12


# --- a plain C host: no Python, no environment variables ---------------------------------------------
C_HOST = Path(__file__).with_name("fmu_c_host.c")   # the host: dlopen, instantiate, step



@pytest.fixture(scope="module")
def c_host(tmp_path_factory):
    folder = tmp_path_factory.mktemp("c_host")
    subprocess.run([gcc(), "-O1", "-Wall", "-Werror", "-o", str(folder / "host"),
                    str(C_HOST), "-ldl", "-lm", "-lpthread"], check=True, capture_output=True)
    return folder / "host"


def _run_c_host(c_host, fmu, fmu_cache, mode, values, outputs, cwd, extra=(), t_end=T_SMALL,
                env=None, folder=None, popen=False):
    """Run the C host with **no environment** (unless ``env``): no LD_PRELOAD, no
    PYTHONPATH, no PATH, no HOME."""
    folder = folder or cwd / "fmu"
    if not folder.exists():
        extract(fmu, unzipdir=folder)
    md = read_model_description(fmu)
    by_name = {v.name: v for v in md.modelVariables}
    kind = {"Real": "r", "Integer": "i", "Enumeration": "i", "Boolean": "b", "String": "s"}
    args = [str(c_host), str(folder / "binaries" / "linux64" / "RodFMU.so"),
            (folder / "resources").as_uri(), md.guid, mode, str(t_end), str(H),
            ",".join(str(by_name[n].valueReference) for n in outputs)]

    def item(name, value):
        v = by_name[name]
        return f"{kind[v.type]}:{v.valueReference}={value if isinstance(value, str) else repr(value)}"
    args += [item(k, v) for k, v in typed(fmu, values).items()]
    args += list(extra) if not callable(extra) else extra(item, by_name)
    if popen:
        return subprocess.Popen(args, env=env or {}, cwd=cwd, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
    return subprocess.run(args, env=env or {}, cwd=cwd, capture_output=True, text=True,
                          timeout=600)


def runtime_processes(folder: Path) -> list:
    """pids of model processes started from the FMU extracted in ``folder``."""
    found = []
    for proc in Path("/proc").iterdir():
        try:
            if proc.name.isdigit() and Path(os.readlink(proc / "exe")).is_relative_to(folder):
                found.append(int(proc.name))
        except OSError:
            continue
    return found


def _gone(folder: Path, seconds=5.0) -> bool:
    deadline = time.monotonic() + seconds
    while runtime_processes(folder) and time.monotonic() < deadline:
        time.sleep(0.05)
    return not runtime_processes(folder)


def _logged(stderr):
    """(status, category, text) of each message the C host's logger got."""
    out = []
    for line in stderr.splitlines():
        if line.startswith("LOG "):
            status, rest = line[4:].split(" ", 1)
            category = rest[1:rest.index("]")]
            out.append((int(status), category, rest.split(": ", 1)[1]))
    return out


def test_c_host_refuses_a_bad_parameter_then_runs_and_exits_without_freeing(
        c_host, fmu, fmu_cache, tmp_path):
    """No environment variables: the FMU finds its Python itself. A negative EI gives
    fmi2Error (3) and a message naming EI, with logging off and a category the logger
    reads; a second instance in the same process then runs and agrees with fmpy; main
    returns without fmi2Terminate/fmi2FreeInstance and the process exits with status 0."""
    done = _run_c_host(c_host, fmu, fmu_cache, "run", SMALL, OUTPUTS, tmp_path,
                       extra=lambda item, _: ["bad:" + item("rod.EI", -1.0)])
    assert done.returncode == 0, done.stdout + done.stderr[-3000:]
    assert "BAD 3" in done.stdout
    errors = [m for m in _logged(done.stderr) if m[0] == 3]
    assert errors and all(cat == "logStatusError" for _, cat, _ in errors)
    assert any("rod.EI" in text and "-1" in text for _, _, text in errors), errors
    assert_rows_equal_fmpy(done.stdout, fmu, SMALL)
    assert _gone(tmp_path / "fmu")          # exit without freeing: no model process left


def assert_rows_equal_fmpy(stdout, fmu, values, t_end=T_SMALL):
    """The C host's ROW lines are fmpy's numbers for the same scene: the same model process
    code, so equal to 1e-12 of each output's scale (they are bit for bit in practice)."""
    rows = np.array([[float(x) for x in line[4:].split(",")]
                     for line in stdout.splitlines() if line.startswith("ROW ")])
    times, want = fmpy_outputs(fmu, values, stop=t_end)
    assert rows.shape == (len(times) - 1, len(OUTPUTS) + 1), stdout[-2000:]
    np.testing.assert_allclose(rows[:, 0], times[1:], rtol=1e-12)
    scale = np.abs(want[1:]).max(axis=0)
    assert np.all(np.abs(rows[:, 1:] - want[1:]) <= 1e-12 * scale)


def test_c_host_state_machine_discard_and_double_free(c_host, fmu, fmu_cache, tmp_path):
    """Calls out of order, steps of inf/nan/negative size, setReal on an output, doStep after
    fmi2Terminate: fmi2Error (3) with a message each. One Newton iteration per step cannot
    follow a kicked, loaded rod: fmi2Discard (2), then LastSuccessfulTime and Terminated
    answer fmi2OK, doStep is refused until fmi2SetFMUstate rolls back. A double
    fmi2FreeInstance is harmless."""
    starved = SMALL | {"loads.F": 0.0, "loads.P_tip": 0.0, "perturbation.amplitude": 0.5,
                       "numerics.max_newton": 1}
    done = _run_c_host(c_host, fmu, fmu_cache, "fsm", starved, ["E_kin"], tmp_path,
                       extra=lambda item, by_name: [f"f:{by_name['loads.F'].valueReference}"],
                       t_end=0.0)
    assert done.returncode == 0, done.stdout + done.stderr[-3000:]
    got = dict(line.split(" ", 1) for line in done.stdout.splitlines())
    for call in ("step_before_init", "exit_before_enter", "setup_in_init_mode", "step_h_inf",
                 "step_h_nan", "step_h_negative", "set_output", "step_after_discard",
                 "step_after_terminate"):
        assert got[call] == "3", (call, got)
    for call in ("init", "get_state", "set_state", "terminate", "get_after_terminate"):
        assert got[call] == "0", (call, got)
    assert got["starved_step"] == "2"
    status, t_last = got["last_successful_time"].split()
    assert status == "0" and float(t_last) == 0.0    # the rod is still at the step's start
    assert got["terminated_status"] == "0 1"
    assert got["step_after_rollback"] in ("0", "2")  # stepping is allowed again
    assert got["double_free"] == "done"
    logged = _logged(done.stderr)
    assert int(got["logged"]) == len(logged) and all(c for _, c, _ in logged)
    texts = " | ".join(t for _, _, t in logged)
    for needle in ('fmi2DoStep is not allowed in state "instantiated"',
                   "communicationStepSize = inf", "communicationStepSize = nan",
                   "communicationStepSize = -0.01", "E_kin", "Newton failed",
                   'not allowed in state "terminated"'):
        assert needle in texts, needle


def test_c_host_instantiate_free_cycles_leave_nothing_behind(c_host, fmu, fmu_cache, tmp_path):
    """30 cycles of instantiate, initialize, two steps, terminate, free in one process: each
    model process is reaped by fmi2FreeInstance (none left after any cycle) and the host's
    resident memory grows by less than 1 MB from cycle 10 to 30."""
    done = _run_c_host(c_host, fmu, fmu_cache, "cycles:30", SMALL, ["E_kin"], tmp_path,
                       t_end=2 * H)
    assert done.returncode == 0, done.stdout + done.stderr[-3000:]
    rss = {int(k): (int(v), int(n)) for _, k, v, n in
           (line.split() for line in done.stdout.splitlines() if line.startswith("RSS "))}
    assert all(children == 0 for _, children in rss.values()), rss
    assert rss[30][0] - rss[10][0] < 1024, rss


@pytest.mark.parametrize("how", ["kill", "stop"])
def test_a_model_process_killed_or_hung_in_do_step_is_an_error_and_a_new_instance_works(
        c_host, fmu, fmu_cache, tmp_path, how):
    """kill -9 of the model process during a long fmi2DoStep, or SIGSTOP (a hang, bounded
    by RODFMU_CALL_TIMEOUT = 3 s): the host gets fmi2Error with what happened, the instance
    refuses further calls, fmi2FreeInstance reaps the child, and a new instance in the same
    host runs and agrees with fmpy. The dead process's kernel copy (7 MB) is removed by the
    next model process, which removes its own when freed: nothing is left in TMPDIR."""
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    done = _run_c_host(c_host, fmu, fmu_cache, how, SMALL, OUTPUTS, tmp_path,
                       env={"RODFMU_CALL_TIMEOUT": "3", "TMPDIR": str(tmp)})
    assert done.returncode == 0, done.stdout + done.stderr[-3000:]
    got = dict(line.split(" ", 1) for line in done.stdout.splitlines()
               if not line.startswith("ROW "))
    assert got["SIGNALLED"] == "1" and got["LONG_STEP"] == "3" and got["GET_AFTER"] == "3"
    assert got["CHILDREN_AFTER_FREE"] == "0" and got["FRESH"] == "0"
    texts = " | ".join(t for s, _, t in _logged(done.stderr) if s == 3)
    want = ("was killed by signal 9" if how == "kill"
            else "gave no answer within 3 s (RODFMU_CALL_TIMEOUT)")
    assert want in texts and "fmi2Reset starts a new model process" in texts, texts
    assert_rows_equal_fmpy(done.stdout, fmu, SMALL)
    assert list(tmp.glob("rodfmu-kernels-*")) == []


def test_twenty_instances_in_one_host_each_in_its_own_process(c_host, fmu, fmu_cache, tmp_path):
    """20 instances at once: 20 model processes, stepped in turn, each ending where one
    instance alone ends (fmpy), all reaped by fmi2FreeInstance."""
    done = _run_c_host(c_host, fmu, fmu_cache, "many:20", SMALL, OUTPUTS, tmp_path,
                       t_end=5 * H)
    assert done.returncode == 0, done.stdout + done.stderr[-3000:]
    got = [line for line in done.stdout.splitlines()]
    assert "CHILDREN 20" in got and "CHILDREN_AFTER_FREE 0" in got
    last = np.array([[float(x) for x in line.split(",")[1:]] for line in got
                     if line.startswith("LAST ")])
    _, want = fmpy_outputs(fmu, SMALL, stop=5 * H)
    assert last.shape == (20, len(OUTPUTS))
    assert np.all(last == want[-1]), (last, want[-1])


def test_a_host_killed_without_freeing_leaves_no_model_process(c_host, fmu, fmu_cache, tmp_path):
    """kill -9 of the host itself: the model process sees its socket close and ends,
    removing its kernel copy."""
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    proc = _run_c_host(c_host, fmu, fmu_cache, "orphan", SMALL, ["E_kin"], tmp_path,
                       popen=True, env={"TMPDIR": str(tmp)})
    line = proc.stdout.readline()
    assert line.startswith("INIT 0 CHILD "), line + proc.stderr.read()
    child = int(line.split()[-1])
    assert child > 0 and runtime_processes(tmp_path / "fmu") == [child]
    assert len(list(tmp.glob(f"rodfmu-kernels-{child}-*"))) == 1
    proc.kill()
    proc.wait()
    assert _gone(tmp_path / "fmu")
    assert list(tmp.glob("rodfmu-kernels-*")) == []


def test_a_resource_uri_with_a_space_and_an_accent_is_decoded(c_host, fmu, fmu_cache, tmp_path):
    """fmuResourceLocation is a URI: an extraction folder "é x" arrives as %C3%A9%20x."""
    folder = tmp_path / "dossier é x" / "fmu"
    extract(fmu, unzipdir=folder)
    assert "%C3%A9%20x" in (folder / "resources").as_uri()
    done = _run_c_host(c_host, fmu, fmu_cache, "run", SMALL, OUTPUTS, tmp_path, folder=folder)
    assert done.returncode == 0, done.stdout + done.stderr[-3000:]
    assert_rows_equal_fmpy(done.stdout, fmu, SMALL)


@pytest.mark.parametrize("damage", ["pickle", "truncated-index", "garbage-data"])
def test_damaged_or_tampered_kernels_are_not_loaded_and_the_fmu_still_runs(
        c_host, fmu, fmu_cache, tmp_path, damage):
    """A shipped kernel file replaced by another pickle (code, if numba unpickled it),
    truncated, or garbage: the manifest check refuses it before numba sees it, the host is
    warned, the kernel is compiled instead and the numbers are the same."""
    import pickle
    folder = tmp_path / "fmu"
    extract(fmu, unzipdir=folder)
    from rodfmu.fmu.runtime import kernel_cpu
    kernels = folder / "resources" / "kernels" / kernel_cpu()      # the set this CPU loads
    marker = tmp_path / "pwned"
    if damage == "pickle":
        victim = sorted(kernels.glob("*.nbc"))[0]
        victim.write_bytes(pickle.dumps(_Evil(str(marker))))
    elif damage == "truncated-index":
        victim = sorted(kernels.glob("*.nbi"))[0]
        victim.write_bytes(victim.read_bytes()[:20])
    else:
        victim = sorted(kernels.glob("*.nbc"))[-1]
        victim.write_bytes(b"\x80\x04garbage, not a pickle")
    done = _run_c_host(c_host, fmu, fmu_cache, "run", SMALL, OUTPUTS, tmp_path, folder=folder)
    assert done.returncode == 0, done.stdout + done.stderr[-3000:]
    assert not marker.exists()
    warnings = [t for s, _, t in _logged(done.stderr) if s == 1]
    assert any("checksum mismatch" in t and victim.name in t for t in warnings), warnings
    assert_rows_equal_fmpy(done.stdout, fmu, SMALL)


class _Evil:
    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return (open, (self.path, "w"))


# --- Python hosts: another CPython version, exit without freeing, freeing at shutdown ---------------
# --- fmpy on other CPython versions, with nothing but fmpy installed ----------------------------------
def _pyenv_python(minor: int) -> str:
    """CPython 3.<minor>: pyenv's build (its shim refuses to run a version not selected), else
    one on PATH that runs."""
    root = Path(os.environ.get("PYENV_ROOT", Path.home() / ".pyenv")) / "versions"
    found = sorted(root.glob(f"3.{minor}.*/bin/python3.{minor}")) if root.is_dir() else []
    for exe in [*map(str, reversed(found)), shutil.which(f"python3.{minor}")]:
        if exe and subprocess.run([exe, "-c", "pass"], capture_output=True).returncode == 0:
            return exe
    pytest.skip(f"no CPython 3.{minor} on this machine (pyenv or PATH)")


HOSTS = cache_root() / "test-hosts"     # venvs of other CPythons, kept between runs


@pytest.fixture(scope="module", params=[9, 13], ids=["cpython3.9", "cpython3.13"])
def other_python(request):
    """A venv of another CPython with only fmpy in it (kept in the cache between runs)."""
    venv = HOSTS / f"py3{request.param}"
    python = venv / "bin" / "python"
    if not (venv / ".ready").exists():
        subprocess.run([_pyenv_python(request.param), "-m", "venv", "--clear", str(venv)],
                       check=True, capture_output=True)
        subprocess.run([str(python), "-m", "pip", "install", "-q", "fmpy"], check=True,
                       capture_output=True, timeout=600)
        (venv / ".ready").write_text("fmpy\n")
    return str(python)


OTHER_HOST = r"""
import json, sys
from fmpy import simulate_fmu
r = simulate_fmu(sys.argv[1], start_values=json.loads(sys.argv[2]), stop_time=0.1,
                 output_interval=0.01, output=json.loads(sys.argv[3]))
print(json.dumps([[float(r[n][-1]) for n in json.loads(sys.argv[3])],
                  sys.version.split()[0], sorted(m for m in ("numpy", "numba") if m in sys.modules)]))
"""


def test_fmpy_on_another_cpython_runs_the_fmu_with_the_same_numbers(other_python, fmu, tmp_path):
    """The FMU carries its runtime: fmpy on CPython 3.9 or 3.13 (numpy is fmpy's, no numba,
    no rodfmu) gets the numbers fmpy on this Python gets."""
    done = subprocess.run([other_python, "-c", OTHER_HOST, str(fmu),
                           json.dumps(typed(fmu, SMALL)), json.dumps(OUTPUTS)],
                          capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    values, version, loaded = json.loads(done.stdout.strip().splitlines()[-1])
    assert version.split(".")[:2] != [str(v) for v in sys.version_info[:2]]
    assert "numba" not in loaded
    _, want = fmpy_outputs(fmu, SMALL)
    # the same model process; fmpy versions differ in how they compute communication points
    # (fmpy 0.3.21 on 3.9), which moves the last bits
    np.testing.assert_allclose(values, want[-1], rtol=1e-12, atol=1e-12 * np.abs(want).max())


LEFT_ALIVE = r"""
import sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
path, how = sys.argv[1], sys.argv[2]
md = read_model_description(path)
vr = {v.name: v.valueReference for v in md.modelVariables}
fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier="RodFMU",
                instanceName="left")
fmu.instantiate()
fmu.setupExperiment(startTime=0.0)
fmu.setInteger([vr["ends"], vr["numerics.N"]], [int(sys.argv[3]), 8])
fmu.setReal([vr["base_state.slack"], vr["numerics.dt"]], [0.0, 0.01])
fmu.enterInitializationMode()
fmu.exitInitializationMode()
fmu.doStep(0.0, 0.01)

class FreeAtShutdown:              # freed while the interpreter tears its modules down
    def __del__(self):
        fmu.freeInstance()
if how == "free-at-shutdown":
    sys.modules["__main__"].keeper = FreeAtShutdown()
print("STEPPED")
"""


@pytest.mark.parametrize("how", ["never-free", "free-at-shutdown"])
def test_a_python_host_that_never_frees_or_frees_at_shutdown_exits_cleanly(fmu, fmu_cache,
                                                                             tmp_path, how):
    cf = typed(fmu, {"ends": "CF"})["ends"]
    done = _python(["-c", LEFT_ALIVE, str(fmu), how, str(cf)],
                   {"RODFMU_CACHE_DIR": str(fmu_cache)}, tmp_path)
    assert done.returncode == 0 and "STEPPED" in done.stdout, done.stderr[-3000:]


# --- the build says what to install ------------------------------------------------------------------
def test_the_build_says_what_to_install_when_a_piece_is_missing(monkeypatch):
    """No C compiler, no PyInstaller: the build stops before anything long, naming the fix."""
    monkeypatch.setenv("CC", "no-such-compiler-rodfmu")
    with pytest.raises(fmu_build.BuildError, match=r"apt-get install gcc"):
        fmu_build.compiler()
    monkeypatch.delenv("CC")
    monkeypatch.setitem(sys.modules, "PyInstaller", None)
    with pytest.raises(fmu_build.BuildError, match=r"pip install 'rodfmu\[fmu\]'"):
        fmu_build.freeze_runtime(Path("/nonexistent"), Path("/nonexistent"))


LIBCOSIM_RUN = r"""
import sys
from fmpy import read_model_description
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimSlave import CosimLocalSlave
log_output_level(CosimLogLevel.ERROR)
refs = {v.name: v.valueReference for v in read_model_description(sys.argv[1]).modelVariables}
execution = CosimExecution.from_step_size(10_000_000)
rod = execution.add_local_slave(CosimLocalSlave(fmu_path=sys.argv[1], instance_name="rod"))
execution.integer_initial_value(rod, refs["numerics.N"], 8)
print("RAN", execution.simulate_until(50_000_000), flush=True)
"""


LIBCOSIM_NAMED = r"""
import json, sys
from fmpy import read_model_description
from libcosimpy.CosimEnums import CosimVariableType
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimObserver import CosimObserver
from libcosimpy.CosimSlave import CosimLocalSlave
log_output_level(CosimLogLevel.ERROR)
refs = {v.name: v.valueReference for v in read_model_description(sys.argv[1]).modelVariables}
execution = CosimExecution.from_step_size(10_000_000)
observer = CosimObserver.create_last_value()
execution.add_observer(observer)
rod = execution.add_local_slave(CosimLocalSlave(fmu_path=sys.argv[1], instance_name="rod"))
for name, value in json.loads(sys.argv[2]).items():
    {str: execution.string_initial_value, int: execution.integer_initial_value,
     float: execution.real_initial_value}[type(value)](rod, refs[name], value)
execution.simulate_until(100_000_000)
print(json.dumps(observer.last_real_values(rod, [refs["E_kin"], refs["F0_z"]])))
"""


def test_libcosimpy_chooses_enumerations_by_name(fmu, tmp_path):
    """libcosim ignores Enumeration variables; ends_name = "CF" and fluid.drag_name = "none"
    (Strings) choose them: the cantilever of fmpy with bc = 3, drag = 1."""
    pytest.importorskip("libcosimpy")
    values = {"ends_name": "CF", "fluid.drag_name": "none", "base_state.slack": 0.0,
              "loads.F": 5.0, "loads.P_tip": 3.0, "perturbation.amplitude": 0.05, "numerics.N": 8, "numerics.dt": 0.01}
    done = _python(["-c", LIBCOSIM_NAMED, str(fmu), json.dumps(values)], {}, tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    got = json.loads(done.stdout.strip().splitlines()[-1])
    _, want = fmpy_outputs(fmu, SMALL, ["E_kin", "F0_z"])
    assert got == list(want[-1])


def test_libcosimpy_process_ends_without_errors(fmu, fmu_cache, tmp_path):
    """libcosim terminates and frees its instances from exit handlers, after Python has shut
    down: fmi2Terminate is then accepted silently and the process exits with status 0."""
    pytest.importorskip("libcosimpy")
    done = _python(["-c", LIBCOSIM_RUN, str(fmu)], {"RODFMU_CACHE_DIR": str(fmu_cache)},
                   tmp_path)
    assert done.returncode == 0 and "RAN True" in done.stdout, done.stderr[-3000:]
    assert "error" not in (done.stdout + done.stderr).lower(), done.stdout + done.stderr
