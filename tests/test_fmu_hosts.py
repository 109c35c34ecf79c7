"""RodFMU in other hosts and other processes: warm numba cache, unwritable HOME, untouched
resources, checkpoint/restart, two builds in one process, a damaged bundle, a missing
package; libcosimpy with a second FMU driving the rod's input F; a plain C host (no
environment variables) through RodFMU's native FMI face: refusals, the state machine,
a Discard and its status, a double free, memory over 300 instantiate/free cycles.

Each subprocess test states what it measures through observable facts (numba's cache
statistics, files, exit codes, statuses, logged messages), never through timings.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu

from test_fmu import fmu, fmu_build, fmu_cache, refs, unzipped  # noqa: F401  (fixtures)

H = 0.01
# a small scene: cantilever, straight, at rest, kicked, follower loads on, no fluid
SMALL = dict(bc="CF", slack=0.0, F=5.0, P_tip=3.0, drag="none", perturbation=0.05, N=8,
             dt=0.01)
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
    r = simulate_fmu(fmu_path, start_values=typed(fmu_path, values), stop_time=stop,
                     output_interval=H, output=outputs, **kwargs)
    return r["time"], np.column_stack([r[n] for n in outputs]).astype(float)


RUN_AND_REPORT = r"""
import json, sys
from fmpy import simulate_fmu
from numba.core.registry import CPUDispatcher
path, package, values = sys.argv[1], sys.argv[2], json.loads(sys.argv[3])
r = simulate_fmu(path, start_values=values, stop_time=0.02, output_interval=0.01)
hits = misses = 0
for name, module in list(sys.modules.items()):
    if name == package or name.startswith(package + "."):
        for obj in vars(module).values():
            if isinstance(obj, CPUDispatcher):
                hits += sum(obj.stats.cache_hits.values())
                misses += sum(obj.stats.cache_misses.values())
print(json.dumps({"hits": hits, "misses": misses, "E_kin": float(r["E_kin"][-1]),
                  "file": sys.modules[package].__file__}))
"""


def _python(args, env_changes, cwd):
    env = dict(os.environ)
    for key, value in env_changes.items():
        if value is None:
            env.pop(key, None)
        else:
            env[key] = value
    return subprocess.run([sys.executable, *args], env=env, cwd=cwd, capture_output=True,
                          text=True, timeout=600)


def bundled_package(fmu_path) -> str:
    """Name of the rodfmu copy inside the FMU (read from it: sources may change meanwhile)."""
    if Path(fmu_path).is_dir():
        names = [p.relative_to(fmu_path).as_posix() for p in Path(fmu_path).rglob("*")]
    else:
        names = zipfile.ZipFile(fmu_path).namelist()
    return next(n.split("/")[1] for n in names
                if n.startswith("resources/rodfmu_v") and n.endswith("/__init__.py"))


def _report(fmu_path, env_changes, cwd):
    package = bundled_package(fmu_path)
    done = _python(["-c", RUN_AND_REPORT, str(fmu_path), package,
                    json.dumps(typed(fmu_path, SMALL))], env_changes, cwd)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


# --- numba's cache across processes ---------------------------------------------------------------
def test_second_process_finds_a_warm_numba_cache(fmu, fmu_cache, tmp_path):
    """simulate_fmu extracts to a fresh temporary folder each time; the second process must
    still load every compiled function from the cache (no cache miss at all)."""
    env = {"RODFMU_CACHE_DIR": str(fmu_cache)}
    first = _report(fmu, env, tmp_path)
    (tmp_path / "elsewhere").mkdir()
    second = _report(fmu, env, tmp_path / "elsewhere")
    assert second["misses"] == 0 and second["hits"] > 0, second
    assert second["E_kin"] == first["E_kin"]


def test_unwritable_home_and_read_only_resources(fmu, fmu_cache, tmp_path):
    """HOME cannot be created (it sits under a file): the cache falls back to the user's
    private folder in TMPDIR; the extracted FMU's files are never written to."""
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("")
    folder = Path(extract(fmu, unzipdir=tmp_path / "fmu"))
    for path in folder.rglob("*"):
        path.chmod(path.stat().st_mode & ~0o222)
    before = {p: p.stat().st_mtime_ns for p in folder.rglob("*")}
    try:
        got = _report(folder, {"HOME": str(blocker / "home"), "XDG_CACHE_HOME": None,
                               "RODFMU_CACHE_DIR": None, "TMPDIR": str(fmu_cache.parent)},
                      tmp_path)
        after = {p: p.stat().st_mtime_ns for p in folder.rglob("*")}
    finally:
        for path in folder.rglob("*"):
            path.chmod(path.stat().st_mode | 0o200)
    assert after == before
    assert Path(got["file"]).is_relative_to(fmu_cache)


# --- failures before the slave can run: reported with logging off, status fmi2Error -------------
FAILING_RUN = r"""
import sys
from fmpy import simulate_fmu
from fmpy.fmi1 import FMICallException
if sys.argv[2] == "hide-numba":          # this process's Python lacks numba
    class Hide:
        def find_spec(self, name, path=None, target=None):
            if name == "numba" or name.startswith("numba."):
                raise ModuleNotFoundError(f"No module named {name!r}", name=name)
    sys.meta_path.insert(0, Hide())
messages = []
try:
    simulate_fmu(sys.argv[1], start_values={"slack": 0.0, "bc": 3}, stop_time=0.01,
                 output_interval=0.01, debug_logging=False,
                 logger=lambda *args: messages.append(args))
except FMICallException as err:
    print("STATUS", err.status)
for _, _, status, category, text in messages:
    print("LOG", status, category.decode(), text.decode())
"""


@pytest.mark.parametrize("case", ["damaged", "hide-numba"])
def test_failure_before_the_model_runs_reaches_the_logger_with_logging_off(fmu, tmp_path, case):
    """A damaged bundle, a Python without numba: fmi2Error (not fatal), the reason and what
    to do in the logger (category set) although the host turned logging off."""
    folder = Path(extract(fmu, unzipdir=tmp_path / "fmu"))
    if case == "damaged":
        scene = folder / "resources" / bundled_package(fmu) / "scene.py"
        scene.write_text(scene.read_text() + "\n# edited\n")
    done = _python(["-c", FAILING_RUN, str(folder), case],
                   {"RODFMU_CACHE_DIR": str(tmp_path / "cache")}, tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "STATUS 3" in done.stdout, done.stdout
    errors = [line for line in done.stdout.splitlines() if line.startswith("LOG 3 logStatusError")]
    want = ("does not match the hash stamped at build time" if case == "damaged"
            else f"install it with: {sys.executable} -m pip install numba")
    assert any(want in line for line in errors), done.stdout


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


# --- two builds in one process ----------------------------------------------------------------------
def test_two_builds_in_one_process_each_run_their_own_code(fmu, tmp_path):
    from fmpy.fmi2 import FMU2Slave
    source = tmp_path / "rodfmu"
    shutil.copytree(Path(fmu_build.ROOT) / "rodfmu", source,
                    ignore=shutil.ignore_patterns("__pycache__"))
    init = source / "__init__.py"
    init.write_text(init.read_text().replace('__version__ = "', '__version__ = "9.9.9+'))
    other = fmu_build.build_fmu(tmp_path / "other" / "RodFMU.fmu", package_dir=source)
    package_a, ident_b = bundled_package(fmu), fmu_build.bundle_identity(source)
    assert package_a != ident_b["package"] == bundled_package(other)
    rows, instances = [], []
    for path in (fmu, other):
        md = read_model_description(path)
        kind = {v.name: v for v in md.modelVariables}
        inst = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier="RodFMU",
                         instanceName=str(path))
        inst.instantiate()
        inst.setupExperiment(startTime=0.0)
        for name, value in typed(path, SMALL).items():
            setter = inst.setReal if kind[name].type == "Real" else inst.setInteger
            setter([kind[name].valueReference], [value])
        inst.enterInitializationMode()
        inst.exitInitializationMode()
        inst.doStep(0.0, H)
        rows.append(inst.getReal([kind[n].valueReference for n in OUTPUTS]))
        instances.append(inst)
    pkg_a, pkg_b = sys.modules[package_a], sys.modules[ident_b["package"]]
    assert pkg_a.__version__ != pkg_b.__version__ == ident_b["version"]
    assert pkg_a.Simulation is not pkg_b.Simulation
    np.testing.assert_array_equal(rows[0], rows[1])         # same physics, own code
    for inst in instances:
        inst.terminate()
        inst.freeInstance()


# --- a second importer: libcosimpy, with a second FMU driving the rod's input F ----------------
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
DRIVEN = dict(slack=0.3, F=0.0, perturbation=0.0, N=8, dt=0.01)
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
    assert by_name["F"].causality == "input"
    assert int(by_name["bc"].start) == typed(fmu, {"bc": "FF"})["bc"]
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
    assert execution.connect_real_variables(src, 2, rod, refs["F"]) == 0     # 0: success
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
                      dtype=[("time", float), ("F", float)])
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
C_HOST = r"""
/* Minimal FMI 2.0 co-simulation host: dlopen, instantiate, set, step, print; no Python.
 * argv: library resources-uri guid mode t_end h outputs(vr,vr,..) [r|i|b|s:vr=value]...
 *   [bad:r|i:vr=value] [f:vr]
 * mode run:    an instance with the bad values (if any) first: its status, then free it;
 *              then one with the good values, stepped to t_end, never terminated or freed
 * mode fsm:    the state machine's refusals, a double free, a Discard and its status
 * mode cycles: instantiate/initialize/step/free N times, resident memory along the way */
#include <dlfcn.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef void *fmi2Component;
typedef unsigned int fmi2ValueReference;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef struct {
    void (*logger)(void *, const char *, fmi2Status, const char *, const char *, ...);
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(void *, fmi2Status);
    void *componentEnvironment;
} fmi2CallbackFunctions;

static int n_logged;
/* a logger that reads its category (a NULL category would crash it) */
static void logger(void *env, const char *name, fmi2Status status, const char *category,
                   const char *message, ...) {
    n_logged++;
    fprintf(stderr, "LOG %d [%s] (%zu) %s: %s\n", (int)status, category, strlen(category),
            name, message);
}

static void *lib;
static void *sym(const char *name) {
    void *f = dlsym(lib, name);
    if (!f) { fprintf(stderr, "missing %s\n", name); exit(2); }
    return f;
}

typedef fmi2Status (*status_fn)();
static fmi2Component (*instantiate)(const char *, int, const char *, const char *,
                                    const fmi2CallbackFunctions *, int, int);
static fmi2Status (*setup)(fmi2Component, int, double, double, int, double);
static fmi2Status (*enter)(fmi2Component), (*exit_init)(fmi2Component);
static fmi2Status (*set_real)(fmi2Component, const fmi2ValueReference *, size_t, const double *);
static fmi2Status (*set_int)(fmi2Component, const fmi2ValueReference *, size_t, const int *);
static fmi2Status (*set_bool)(fmi2Component, const fmi2ValueReference *, size_t, const int *);
static fmi2Status (*set_str)(fmi2Component, const fmi2ValueReference *, size_t,
                             const char *const *);
static fmi2Status (*get_real)(fmi2Component, const fmi2ValueReference *, size_t, double *);
static fmi2Status (*do_step)(fmi2Component, double, double, int);
static fmi2Status (*terminate)(fmi2Component);
static fmi2Status (*real_status)(fmi2Component, int, double *);
static fmi2Status (*bool_status)(fmi2Component, int, int *);
static fmi2Status (*get_state)(fmi2Component, void **);
static fmi2Status (*set_state)(fmi2Component, void *);
static fmi2Status (*free_state)(fmi2Component, void **);
static void (*free_instance)(fmi2Component);

static fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
static const char *uri, *guid;

static int set_values(fmi2Component c, int argc, char **argv, int first, const char *prefix) {
    size_t np = strlen(prefix);
    for (int i = first; i < argc; i++) {
        if (strncmp(argv[i], prefix, np) != 0) continue;
        const char *item = argv[i] + np;
        if (item[1] != ':') continue;
        fmi2ValueReference vr = (fmi2ValueReference)atoi(item + 2);
        const char *value = strchr(item, '=') + 1;
        fmi2Status s;
        if (item[0] == 'r') { double v = atof(value); s = set_real(c, &vr, 1, &v); }
        else if (item[0] == 'i') { int v = atoi(value); s = set_int(c, &vr, 1, &v); }
        else if (item[0] == 'b') { int v = atoi(value); s = set_bool(c, &vr, 1, &v); }
        else if (item[0] == 's') s = set_str(c, &vr, 1, &value);
        else continue;
        if (s != fmi2OK) return s;
    }
    return fmi2OK;
}

static fmi2Component initialized(const char *name, int argc, char **argv, int bad,
                                 fmi2Status *status) {
    fmi2Component c = instantiate(name, 1, guid, uri, &cb, 0, 0);   /* logging off */
    if (!c) { *status = fmi2Fatal; return NULL; }
    *status = setup(c, 0, 0.0, 0.0, 0, 0.0);
    if (*status == fmi2OK) *status = set_values(c, argc, argv, 8, "");
    if (*status == fmi2OK && bad) *status = set_values(c, argc, argv, 8, "bad:");
    if (*status == fmi2OK) *status = enter(c);
    if (*status == fmi2OK) *status = exit_init(c);
    return c;
}

static long resident_kb(void) {
    long pages = 0, rss = 0;
    FILE *f = fopen("/proc/self/statm", "r");
    if (f) { if (fscanf(f, "%ld %ld", &pages, &rss) != 2) rss = 0; fclose(f); }
    return rss * 4;
}

int main(int argc, char **argv) {
    if (argc < 8) return 2;
    lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 2; }
    uri = argv[2];
    guid = argv[3];
    const char *mode = argv[4];
    double t_end = atof(argv[5]), h = atof(argv[6]);
    fmi2ValueReference out[64], f_vr = 0;
    size_t n_out = 0;
    for (char *tok = strtok(argv[7], ","); tok && n_out < 64; tok = strtok(NULL, ","))
        out[n_out++] = (fmi2ValueReference)atoi(tok);
    int bad = 0;
    for (int i = 8; i < argc; i++) {
        if (strncmp(argv[i], "bad:", 4) == 0) bad = 1;
        if (strncmp(argv[i], "f:", 2) == 0) f_vr = (fmi2ValueReference)atoi(argv[i] + 2);
    }
    *(void **)&instantiate = sym("fmi2Instantiate");
    *(void **)&setup = sym("fmi2SetupExperiment");
    *(void **)&enter = sym("fmi2EnterInitializationMode");
    *(void **)&exit_init = sym("fmi2ExitInitializationMode");
    *(void **)&set_real = sym("fmi2SetReal");
    *(void **)&set_int = sym("fmi2SetInteger");
    *(void **)&set_bool = sym("fmi2SetBoolean");
    *(void **)&set_str = sym("fmi2SetString");
    *(void **)&get_real = sym("fmi2GetReal");
    *(void **)&do_step = sym("fmi2DoStep");
    *(void **)&terminate = sym("fmi2Terminate");
    *(void **)&real_status = sym("fmi2GetRealStatus");
    *(void **)&bool_status = sym("fmi2GetBooleanStatus");
    *(void **)&get_state = sym("fmi2GetFMUstate");
    *(void **)&set_state = sym("fmi2SetFMUstate");
    *(void **)&free_state = sym("fmi2FreeFMUstate");
    *(void **)&free_instance = sym("fmi2FreeInstance");
    fmi2Status s;
    int n_steps = (int)(t_end / h + 0.5);

    if (strcmp(mode, "run") == 0) {
        if (bad) {
            fmi2Component a = initialized("bad", argc, argv, 1, &s);
            printf("BAD %d\n", (int)s);
            free_instance(a);
        }
        fmi2Component c = initialized("good", argc, argv, 0, &s);
        if (s != fmi2OK) { printf("GOOD init %d\n", (int)s); return 3; }
        double y[64], t = 0.0;
        for (int k = 0; k < n_steps; k++) {    /* communication points as fmpy makes them */
            double next = (k + 1) * h;
            if ((s = do_step(c, t, next - t, 1)) != fmi2OK) { printf("GOOD step %d\n", (int)s); return 3; }
            t = next;
            get_real(c, out, n_out, y);
            printf("ROW %.17g", t);
            for (size_t j = 0; j < n_out; j++) printf(",%.17g", y[j]);
            printf("\n");
        }
        return 0;       /* neither fmi2Terminate nor fmi2FreeInstance: the exit must be clean */
    }

    if (strcmp(mode, "fsm") == 0) {
        double y, inf = INFINITY;
        fmi2Component c = instantiate("fsm", 1, guid, uri, &cb, 0, 0);
        printf("step_before_init %d\n", (int)do_step(c, 0.0, h, 1));
        printf("exit_before_enter %d\n", (int)exit_init(c));
        setup(c, 0, 0.0, 0.0, 0, 0.0);
        set_values(c, argc, argv, 8, "");
        enter(c);
        printf("setup_in_init_mode %d\n", (int)setup(c, 0, 0.0, 0.0, 0, 0.0));
        printf("init %d\n", (int)exit_init(c));
        printf("step_h_inf %d\n", (int)do_step(c, 0.0, inf, 1));
        printf("step_h_nan %d\n", (int)do_step(c, 0.0, NAN, 1));
        printf("step_h_negative %d\n", (int)do_step(c, 0.0, -h, 1));
        printf("set_output %d\n", (int)set_real(c, out, 1, &h));
        double t = 0.0;
        void *saved = NULL;
        printf("get_state %d\n", (int)get_state(c, &saved));
        double F = 5.0;
        set_real(c, &f_vr, 1, &F);       /* one Newton iteration cannot follow a load */
        printf("starved_step %d\n", (int)do_step(c, t, h, 1));
        int terminated = 0;
        y = -1.0;
        s = real_status(c, 2, &y);
        printf("last_successful_time %d %.17g\n", (int)s, y);
        s = bool_status(c, 3, &terminated);
        printf("terminated_status %d %d\n", (int)s, terminated);
        printf("step_after_discard %d\n", (int)do_step(c, t, h, 1));
        printf("set_state %d\n", (int)set_state(c, saved));
        F = 0.0;
        set_real(c, &f_vr, 1, &F);
        printf("step_after_rollback %d\n", (int)do_step(c, t, h, 1));
        free_state(c, &saved);
        printf("terminate %d\n", (int)terminate(c));
        printf("step_after_terminate %d\n", (int)do_step(c, t + h, h, 1));
        printf("get_after_terminate %d\n", (int)get_real(c, out, 1, &y));
        free_instance(c);
        free_instance(c);                /* a double free is harmless */
        printf("double_free done\n");
        printf("logged %d\n", n_logged);
        return 0;
    }

    if (strncmp(mode, "cycles:", 7) == 0) {
        int n = atoi(mode + 7);
        double t;
        for (int k = 1; k <= n; k++) {
            fmi2Component c = initialized("cycle", argc, argv, 0, &s);
            if (s != fmi2OK) { printf("cycle %d init %d\n", k, (int)s); return 3; }
            t = 0.0;
            for (int j = 0; j < n_steps; j++, t += h) do_step(c, t, h, 1);
            terminate(c);
            free_instance(c);
            if (k % 50 == 0 || k == n / 6 || k == n) printf("RSS %d %ld\n", k, resident_kb());
        }
        return 0;
    }
    return 2;
}
"""


@pytest.fixture(scope="module")
def c_host(tmp_path_factory):
    folder = tmp_path_factory.mktemp("c_host")
    (folder / "host.c").write_text(C_HOST)
    subprocess.run([gcc(), "-O1", "-Wall", "-Werror", "-o", str(folder / "host"),
                    str(folder / "host.c"), "-ldl", "-lm"], check=True, capture_output=True)
    return folder / "host"


def _run_c_host(c_host, fmu, fmu_cache, mode, values, outputs, cwd, extra=(), t_end=T_SMALL):
    """Run the C host with **no environment** but RodFMU's cache folder (so the test does
    not write to the user's cache): no LD_PRELOAD, no PYTHONPATH, no PATH, no HOME."""
    folder = cwd / "fmu"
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
    return subprocess.run(args, env={"RODFMU_CACHE_DIR": str(fmu_cache)}, cwd=cwd,
                          capture_output=True, text=True, timeout=600)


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
                       extra=lambda item, _: ["bad:" + item("EI", -1.0)])
    assert done.returncode == 0, done.stdout + done.stderr[-3000:]
    assert "BAD 3" in done.stdout
    errors = [m for m in _logged(done.stderr) if m[0] == 3]
    assert errors and all(cat == "logStatusError" for _, cat, _ in errors)
    assert any("EI" in text and "-1" in text for _, _, text in errors), errors
    rows = np.array([[float(x) for x in line[4:].split(",")]
                     for line in done.stdout.splitlines() if line.startswith("ROW ")])
    times, want = fmpy_outputs(fmu, SMALL)
    np.testing.assert_allclose(rows[:, 0], times[1:], rtol=1e-12)
    scale = np.abs(want[1:]).max(axis=0)
    assert np.all(np.abs(rows[:, 1:] - want[1:]) <= 1e-10 * scale)


def test_c_host_state_machine_discard_and_double_free(c_host, fmu, fmu_cache, tmp_path):
    """Calls out of order, steps of inf/nan/negative size, setReal on an output, doStep after
    fmi2Terminate: fmi2Error (3) with a message each. One Newton iteration per step cannot
    follow a kicked, loaded rod: fmi2Discard (2), then LastSuccessfulTime and Terminated
    answer fmi2OK, doStep is refused until fmi2SetFMUstate rolls back. A double
    fmi2FreeInstance is harmless."""
    starved = SMALL | {"F": 0.0, "P_tip": 0.0, "perturbation": 0.5, "max_newton": 1}
    done = _run_c_host(c_host, fmu, fmu_cache, "fsm", starved, ["E_kin"], tmp_path,
                       extra=lambda item, by_name: [f"f:{by_name['F'].valueReference}"],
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


def test_c_host_300_instantiate_free_cycles_do_not_grow(c_host, fmu, fmu_cache, tmp_path):
    """300 cycles of instantiate, initialize, two steps, terminate, free in one process:
    resident memory grows by less than 4 MB from cycle 100 to 300 (13 kB per cycle;
    pythonfmu's library kept a class object alive per instance, 85 kB per cycle)."""
    done = _run_c_host(c_host, fmu, fmu_cache, "cycles:300", SMALL, ["E_kin"], tmp_path,
                       t_end=2 * H)
    assert done.returncode == 0, done.stdout + done.stderr[-3000:]
    rss = {int(k): int(v) for _, k, v in (line.split() for line in done.stdout.splitlines()
                                           if line.startswith("RSS "))}
    assert rss[300] - rss[100] < 4096, rss


# --- Python hosts: another CPython version, exit without freeing, freeing at shutdown ---------------
CTYPES_HOST = r"""
import ctypes, pathlib, re, sys
folder = pathlib.Path(sys.argv[1])
guid = re.search(r'guid="([^"]+)"', (folder / "modelDescription.xml").read_text()).group(1)
lib = ctypes.CDLL(str(folder / "binaries" / "linux64" / "RodFMU.so"))
LOG = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                       ctypes.c_char_p)
logger = LOG(lambda env, name, status, cat, msg: print("LOG", status, cat.decode(), msg.decode()))
class Callbacks(ctypes.Structure):
    _fields_ = [("logger", LOG), ("allocate", ctypes.c_void_p), ("free", ctypes.c_void_p),
                ("step_finished", ctypes.c_void_p), ("environment", ctypes.c_void_p)]
callbacks = Callbacks(logger, None, None, None, None)
lib.fmi2Instantiate.restype = ctypes.c_void_p
c = lib.fmi2Instantiate(b"other", 1, guid.encode(), (folder / "resources").as_uri().encode(),
                        ctypes.byref(callbacks), 0, 0)
print("COMPONENT", c)
"""


def _other_cpython():
    """A CPython 3.x, x != ours: on PATH, or installed next to ours (pyenv's layout)."""
    for minor in range(9, 15):
        if minor == sys.version_info.minor:
            continue
        found = [shutil.which(f"python3.{minor}"),
                 *sorted(Path(sys.base_prefix).parent.glob(f"3.{minor}.*/bin/python3.{minor}"))]
        for exe in filter(None, found):
            if subprocess.run([exe, "-c", "pass"], capture_output=True).returncode == 0:
                return str(exe), f"3.{minor}"
    pytest.skip("no CPython of another minor version on PATH or next to this one")


def test_a_python_host_of_another_version_gets_a_clear_refusal(unzipped, tmp_path):
    """The face is compiled for the build's CPython: another version's process is told so
    (fmi2Instantiate returns NULL, an error with a category), and nothing crashes."""
    exe, version = _other_cpython()
    done = subprocess.run([exe, "-c", CTYPES_HOST, str(unzipped)], capture_output=True,
                          text=True, timeout=120, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "COMPONENT None" in done.stdout
    want = (f"LOG 3 logStatusError RodFMU was built for CPython {sys.version_info.major}."
            f"{sys.version_info.minor}, but this process runs Python {version}")
    assert want in done.stdout, done.stdout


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
fmu.setInteger([vr["bc"], vr["N"]], [int(sys.argv[3]), 8])
fmu.setReal([vr["slack"], vr["dt"]], [0.0, 0.01])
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
    cf = typed(fmu, {"bc": "CF"})["bc"]
    done = _python(["-c", LEFT_ALIVE, str(fmu), how, str(cf)],
                   {"RODFMU_CACHE_DIR": str(fmu_cache)}, tmp_path)
    assert done.returncode == 0 and "STEPPED" in done.stdout, done.stderr[-3000:]


# --- the build says what to install ------------------------------------------------------------------
def test_the_build_says_what_to_install_when_a_piece_is_missing(monkeypatch):
    """No C compiler, no Python headers: the build stops and names the package to install."""
    native = fmu_build.native       # fmu_build/native/compile.py, as build.py uses it
    monkeypatch.setenv("CC", "no-such-compiler-rodfmu")
    with pytest.raises(native.NativeBuildError, match=r"apt-get install gcc"):
        native.compiler()
    monkeypatch.setattr(native.sysconfig, "get_paths",
                        lambda *a, **k: {"include": "/no/such/include", "purelib": "/no"})
    version = f"{sys.version_info.major}.{sys.version_info.minor}"
    with pytest.raises(native.NativeBuildError, match=rf"apt-get install python{version}-dev"):
        native.python_facts()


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
execution.integer_initial_value(rod, refs["N"], 8)
print("RAN", execution.simulate_until(50_000_000), flush=True)
"""


def test_libcosimpy_process_ends_without_errors(fmu, fmu_cache, tmp_path):
    """libcosim terminates and frees its instances from exit handlers, after Python has shut
    down: fmi2Terminate is then accepted silently and the process exits with status 0."""
    pytest.importorskip("libcosimpy")
    done = _python(["-c", LIBCOSIM_RUN, str(fmu)], {"RODFMU_CACHE_DIR": str(fmu_cache)},
                   tmp_path)
    assert done.returncode == 0 and "RAN True" in done.stdout, done.stderr[-3000:]
    assert "error" not in (done.stdout + done.stderr).lower(), done.stdout + done.stderr
