"""RodFMU in other hosts and other processes: warm numba cache, unwritable HOME, untouched
resources, a second importer (libcosimpy), a plain C host, two builds in one process,
a damaged FMU.

Each subprocess test states what it measures through observable facts (numba's cache
statistics, files, exit codes), never through timings.
"""
from __future__ import annotations

import json
import os
import shutil
import site
import subprocess
import sys
import sysconfig
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu

from test_fmu import (H, OUTPUT_NAMES, SCENES, Instance, assert_round_off, fmpy_run,  # noqa: F401
                      fmu, fmu_build, fmu_cache, refs, unzipped)

SMALL = SCENES["CF"] | {"N": 8}
T_SMALL = 0.1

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


def _report(fmu_path, env_changes, cwd):
    package = fmu_build.bundle_identity()["package"]
    done = _python(["-c", RUN_AND_REPORT, str(fmu_path), package, json.dumps(SMALL)],
                   env_changes, cwd)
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


def test_damaged_bundle_is_refused(fmu, tmp_path):
    """A bundled file changed after the build: the FMU refuses to run it, and says why."""
    folder = Path(extract(fmu, unzipdir=tmp_path / "fmu"))
    package = fmu_build.bundle_identity()["package"]
    scene = folder / "resources" / package / "scene.py"
    scene.write_text(scene.read_text() + "\n# edited\n")
    code = ("import sys; from fmpy import simulate_fmu; "
            "simulate_fmu(sys.argv[1], start_values={'bc': 'CF', 'slack': 0.0}, "
            "stop_time=0.01, output_interval=0.01, debug_logging=True)")
    done = _python(["-c", code, str(folder)], {"RODFMU_CACHE_DIR": str(tmp_path / "cache")},
                   tmp_path)
    assert done.returncode == 1 and "FMICallException" in done.stderr
    assert "does not match the hash stamped at build time" in done.stdout


CHECKPOINT = r"""
import json, sys
import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
path, folder, mode = sys.argv[1], sys.argv[2], sys.argv[3]
md = read_model_description(path)
vr = {v.name: v.valueReference for v in md.modelVariables}
outs = [v.valueReference for v in md.modelVariables if v.causality == "output"
        and v.type == "Real"]
fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier="RodFMU",
                instanceName=mode)
fmu.instantiate()
fmu.setupExperiment(startTime=0.0)
if mode == "save":
    for k, v in json.loads(sys.argv[4]).items():
        {str: fmu.setString, int: fmu.setInteger}.get(type(v), fmu.setReal)([vr[k]], [v])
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
    that never initialised (the state carries parameters and rod)."""
    env = {"RODFMU_CACHE_DIR": str(fmu_cache)}
    for mode in ("save", "restart"):
        done = _python(["-c", CHECKPOINT, str(fmu), str(tmp_path), mode, json.dumps(SMALL)],
                       env, tmp_path)
        assert done.returncode == 0, done.stderr[-3000:]
    np.testing.assert_array_equal(np.load(tmp_path / "restart.npy"),
                                  np.load(tmp_path / "save.npy"))


# --- two builds in one process ----------------------------------------------------------------------
def test_two_builds_in_one_process_each_run_their_own_code(fmu, unzipped, refs, tmp_path):
    source = tmp_path / "rodfmu"
    shutil.copytree(Path(fmu_build.ROOT) / "rodfmu", source,
                    ignore=shutil.ignore_patterns("__pycache__"))
    init = source / "__init__.py"
    init.write_text(init.read_text().replace('__version__ = "', '__version__ = "9.9.9+'))
    other = fmu_build.build_fmu(tmp_path / "other" / "RodFMU.fmu", package_dir=source)
    ident_a = fmu_build.bundle_identity()
    ident_b = fmu_build.bundle_identity(source)
    assert ident_a["package"] != ident_b["package"]
    a = Instance(unzipped, refs, name="a").init(**SMALL)
    other_dir = extract(other)
    b = Instance(other_dir, {v.name: v.valueReference
                             for v in read_model_description(other).modelVariables},
                 name="b").init(**SMALL)
    pkg_a, pkg_b = sys.modules[ident_a["package"]], sys.modules[ident_b["package"]]
    assert pkg_a.__version__ != pkg_b.__version__ == ident_b["version"]
    assert pkg_a.Simulation is not pkg_b.Simulation
    np.testing.assert_array_equal(a.outputs(), b.outputs())     # same physics, own code
    a.free()
    b.free()


# --- a second importer: libcosimpy -------------------------------------------------------------------
def test_libcosimpy_agrees_with_fmpy(fmu, refs):
    libcosim = pytest.importorskip("libcosimpy")
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave
    log_output_level(CosimLogLevel.ERROR)
    execution = CosimExecution.from_step_size(round(H * 1e9))       # nanoseconds
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    rod = execution.add_local_slave(CosimLocalSlave(fmu_path=str(fmu), instance_name="rod"))
    for name, value in SMALL.items():
        setter = {str: execution.string_initial_value, int: execution.integer_initial_value,
                  float: execution.real_initial_value}[type(value)]
        setter(rod, refs[name], value)
    assert execution.simulate_until(round(T_SMALL * 1e9))
    reals = [n for n in OUTPUT_NAMES if n not in ("newton_iterations", "step_rejections")]
    got = np.array(observer.last_real_values(rod, [refs[n] for n in reals]))
    _, want = fmpy_run(fmu, SMALL, stop=T_SMALL)
    want = want[-1, [OUTPUT_NAMES.index(n) for n in reals]]
    scale = np.maximum(np.abs(want), 1e-300)
    assert np.all(np.abs(got - want) <= 1e-10 * scale + 1e-300), (got, want)
    assert libcosim is not None


# --- a plain C host ------------------------------------------------------------------------------------
C_HOST = r"""
/* Minimal FMI 2.0 co-simulation host: dlopen, instantiate, set parameters, step, print. */
#include <dlfcn.h>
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

static void logger(void *env, const char *name, fmi2Status status, const char *category,
                   const char *message, ...) {
    fprintf(stderr, "[%s status %d] %s\n", name, (int)status, message);
}

static void *sym(void *lib, const char *name) {
    void *f = dlsym(lib, name);
    if (!f) { fprintf(stderr, "missing %s\n", name); exit(2); }
    return f;
}

#define CHECK(call) do { fmi2Status s_ = (call); if (s_ != fmi2OK) { \
    fprintf(stderr, "%s -> status %d\n", #call, (int)s_); return 3; } } while (0)

/* argv: library resources-uri guid t_end h output-vrs(a,b,..) [r|i|s:vr=value]... */
int main(int argc, char **argv) {
    if (argc < 7) return 2;
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 2; }
    fmi2Component (*instantiate)(const char *, int, const char *, const char *,
                                 const fmi2CallbackFunctions *, int, int) =
        sym(lib, "fmi2Instantiate");
    fmi2Status (*setup)(fmi2Component, int, double, double, int, double) =
        sym(lib, "fmi2SetupExperiment");
    fmi2Status (*enter)(fmi2Component) = sym(lib, "fmi2EnterInitializationMode");
    fmi2Status (*exit_init)(fmi2Component) = sym(lib, "fmi2ExitInitializationMode");
    fmi2Status (*set_real)(fmi2Component, const fmi2ValueReference *, size_t, const double *) =
        sym(lib, "fmi2SetReal");
    fmi2Status (*set_int)(fmi2Component, const fmi2ValueReference *, size_t, const int *) =
        sym(lib, "fmi2SetInteger");
    fmi2Status (*set_str)(fmi2Component, const fmi2ValueReference *, size_t,
                          const char *const *) = sym(lib, "fmi2SetString");
    fmi2Status (*get_real)(fmi2Component, const fmi2ValueReference *, size_t, double *) =
        sym(lib, "fmi2GetReal");
    fmi2Status (*do_step)(fmi2Component, double, double, int) = sym(lib, "fmi2DoStep");
    fmi2Status (*terminate)(fmi2Component) = sym(lib, "fmi2Terminate");
    void (*free_instance)(fmi2Component) = sym(lib, "fmi2FreeInstance");

    double t_end = atof(argv[4]), h = atof(argv[5]);
    fmi2ValueReference out[64];
    size_t n_out = 0;
    for (char *tok = strtok(argv[6], ","); tok && n_out < 64; tok = strtok(NULL, ","))
        out[n_out++] = (fmi2ValueReference)atoi(tok);

    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = instantiate("chost", 1, argv[3], argv[2], &cb, 0, 1);
    if (!c) { fprintf(stderr, "instantiate failed\n"); return 3; }
    CHECK(setup(c, 0, 0.0, 0.0, 0, 0.0));
    for (int i = 7; i < argc; i++) {
        fmi2ValueReference vr = (fmi2ValueReference)atoi(argv[i] + 2);
        const char *value = strchr(argv[i], '=') + 1;
        if (argv[i][0] == 'r') { double v = atof(value); CHECK(set_real(c, &vr, 1, &v)); }
        else if (argv[i][0] == 'i') { int v = atoi(value); CHECK(set_int(c, &vr, 1, &v)); }
        else { CHECK(set_str(c, &vr, 1, &value)); }
    }
    CHECK(enter(c));
    CHECK(exit_init(c));
    double y[64], t = 0.0;
    int n_steps = (int)(t_end / h + 0.5);
    for (int k = 0; k < n_steps; k++) {
        CHECK(do_step(c, t, h, 1));
        t += h;
        CHECK(get_real(c, out, n_out, y));
        printf("%.17g", t);
        for (size_t j = 0; j < n_out; j++) printf(",%.17g", y[j]);
        printf("\n");
    }
    fflush(stdout);
    CHECK(terminate(c));
    free_instance(c);
    return 0;
}
"""


def host_environment() -> dict:
    """What a plain C host needs to run RodFMU: libpython preloaded (the FMU's library does
    not link it) and the site-packages holding numpy and numba on PYTHONPATH."""
    libpython = Path(sysconfig.get_config_var("LIBDIR")) / sysconfig.get_config_var("INSTSONAME")
    return {"LD_PRELOAD": str(libpython), "PYTHONPATH": os.pathsep.join(site.getsitepackages())}


@pytest.fixture(scope="module")
def c_host(tmp_path_factory):
    if shutil.which("gcc") is None or not sysconfig.get_config_var("Py_ENABLE_SHARED"):
        pytest.skip("needs gcc and a shared libpython")
    folder = tmp_path_factory.mktemp("c_host")
    (folder / "host.c").write_text(C_HOST)
    subprocess.run(["gcc", "-O1", "-Wall", "-Werror", "-o", str(folder / "host"),
                    str(folder / "host.c"), "-ldl"], check=True, capture_output=True)
    return folder / "host"


def _run_c_host(c_host, fmu, refs, fmu_cache, values, outputs, cwd):
    folder = Path(extract(fmu, unzipdir=cwd / "fmu"))
    md = read_model_description(fmu)
    kind = {str: "s", int: "i", float: "r"}
    args = [str(c_host), str(folder / "binaries" / "linux64" / "RodFMU.so"),
            (folder / "resources").as_uri(), md.guid, str(T_SMALL), str(H),
            ",".join(str(refs[n]) for n in outputs)]
    args += [f"{kind[type(v)]}:{refs[k]}={v if isinstance(v, str) else repr(v)}"
             for k, v in values.items()]
    env = dict(os.environ) | host_environment() | {"RODFMU_CACHE_DIR": str(fmu_cache)}
    return subprocess.run(args, env=env, cwd=cwd, capture_output=True, text=True, timeout=600)


def test_plain_c_host_runs_the_fmu_and_exits_cleanly(c_host, fmu, refs, fmu_cache, tmp_path):
    outputs = ["E_bend", "E_kin", "W_follower", "r_mid_x", "F0_z", "M0_y"]
    done = _run_c_host(c_host, fmu, refs, fmu_cache, SMALL, outputs, tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    rows = np.array([[float(x) for x in line.split(",")] for line in done.stdout.split()])
    times, want = fmpy_run(fmu, SMALL, stop=T_SMALL)
    np.testing.assert_allclose(rows[:, 0], times[1:], rtol=1e-12)
    want = want[1:, [OUTPUT_NAMES.index(n) for n in outputs]]
    scale = np.abs(want).max(axis=0)
    assert np.all(np.abs(rows[:, 1:] - want) <= 1e-10 * scale)


def test_c_host_survives_a_refused_parameter(c_host, fmu, refs, fmu_cache, tmp_path):
    done = _run_c_host(c_host, fmu, refs, fmu_cache, SMALL | {"EI": -1.0}, ["E_kin"], tmp_path)
    assert done.returncode == 3, done.stderr[-3000:]      # the host's own exit, not an abort
    assert "RodFMU parameter EI" in done.stderr and "exit_init(c) -> status 4" in done.stderr
