"""RodFMU through fmpy: the FMU face adds nothing and loses nothing.

Oracles: the Python API on the same scene, written out here by hand from the
parameter list (not through the slave's mapping); the FF elastica in closed form
and a shooting solution for PF (extrapolated in N at the scheme's order 2); the
energy balance converging at order 2 in dt; bit-identical replays.

The FMU is built once per session into a temporary folder; its frozen runtime and kernels
come from the build cache (``build/fmu-runtime``, made once per version of the sources). The
FMU runs in a model process of its own: nothing of it is imported into this process.

Enumerations (``ends``, ``fluid.drag``, ``perturbation.plane``, ``numerics.controller``) take their item
numbers (``ends = 1`` is FF); :func:`item` gives them by name.
"""
from __future__ import annotations

import ctypes
import json
import math
import os
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import calloc, extract, free, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.logging import addLoggerProxy
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2LastSuccessfulTime,
                       fmi2Terminated, printLogMessage)
from fmpy.validation import validate_fmu
from scipy.integrate import solve_ivp
from scipy.optimize import brentq, fsolve
from scipy.special import ellipe, ellipk

import rodfmu
from rodfmu import Fluid, Loads, Numerics, Outputs, Perturbation, Rod, Scene, Simulation
from rodfmu.base_state import base_state

ROOT = Path(__file__).resolve().parents[1]
DISCARD, ERROR = 2, 3


from rodfmu.fmu import build as fmu_build  # noqa: E402
from rodfmu.io import cache_root  # noqa: E402
BUILD_CACHE = cache_root() / "fmu-runtime"   # the frozen runtimes, shared with make fmu
import rodfmu.fmu.slave as slave  # noqa: E402  (the variables' table)
OUTPUT_NAMES = [o.name for o in slave.OUTPUTS]
ENUMS = {p.name: [name for name, _ in p.choices] for p in slave.PARAMETERS if p.choices}


def item(variable: str, name: str) -> int:
    """The value of Enumeration item ``name`` of ``variable`` (1, 2, ...)."""
    return ENUMS[variable].index(name) + 1


# Small scenes (N = 16, 100 steps): every drag law, both planes, P_tip, all three end codes.
SCENES = {
    "FF": {"ends": item("ends", "FF"), "base_state.slack": 0.3, "loads.F": 10.0,
           "fluid.drag": item("fluid.drag", "morison"), "perturbation.amplitude": 0.05,
           "perturbation.plane": item("perturbation.plane", "in"), "numerics.N": 16,
           "numerics.dt": 0.01},
    "PF": {"ends": item("ends", "PF"), "base_state.slack": 0.3, "loads.F": 10.0,
           "fluid.drag": item("fluid.drag", "linear"), "perturbation.amplitude": 0.05,
           "perturbation.plane": item("perturbation.plane", "out"), "numerics.N": 16,
           "numerics.dt": 0.01},
    "CF": {"ends": item("ends", "CF"), "base_state.slack": 0.0, "loads.F": 5.0, "loads.P_tip": 3.0,
           "fluid.drag": item("fluid.drag", "none"), "perturbation.amplitude": 0.05,
           "perturbation.plane": item("perturbation.plane", "in"), "numerics.N": 16,
           "numerics.dt": 0.01},
}
H = 0.01          # communication step [s]
T_END = 1.0


# --- the built FMU (shared with test_fmu_hosts.py) ------------------------------------------
@pytest.fixture(scope="session")
def fmu_cache(tmp_path_factory):
    """The FMU's cache folder for this session: private (0700), as a temp fallback must be."""
    path = tmp_path_factory.getbasetemp() / "tmp" / f"rodfmu-cache-{os.getuid()}"
    path.mkdir(mode=0o700, parents=True, exist_ok=True)
    old = os.environ.get("RODFMU_CACHE_DIR")
    os.environ["RODFMU_CACHE_DIR"] = str(path)
    yield path
    if old is None:
        os.environ.pop("RODFMU_CACHE_DIR", None)
    else:
        os.environ["RODFMU_CACHE_DIR"] = old


@pytest.fixture(scope="session")
def fmu(tmp_path_factory, fmu_cache):
    path = tmp_path_factory.getbasetemp() / "fmu" / "RodFMU.fmu"
    if not path.exists():
        fmu_build.build_fmu(path, cache_dir=BUILD_CACHE)
    return path


@pytest.fixture(scope="session")
def unzipped(fmu):
    return extract(fmu)


@pytest.fixture(scope="session")
def refs(fmu):
    return {v.name: v.valueReference for v in read_model_description(fmu).modelVariables}


@pytest.fixture(scope="session")
def bundle_cache(fmu_cache):
    """Where the Python API keeps the base states it compares the FMU with."""
    return fmu_cache / "python-api"


# fmpy's logger proxy (the FMI logger is variadic: ctypes cannot receive it) formats the
# message and passes it to ONE process-wide Python logger, the last one given to
# addLoggerProxy, whichever FMU instance (or simulate_fmu's default callbacks) logs. A
# logger that is garbage-collected leaves it pointing at freed memory (a segfault at the
# next message). So there is one logger for the whole process, never freed; it routes each
# message by the componentEnvironment of the instance's callbacks (a number per Instance),
# and every callbacks struct handed to an FMU is kept too.
_SINKS: dict[int, list[tuple[int, str]]] = {}
_ARRIVALS: dict[int, list[tuple[float, str]]] = {}     # (perf_counter, category) of each
_CALLBACKS: list[fmi2CallbackFunctions] = []


def _route(env, instance_name, status, category, message):
    sink = _SINKS.get(env or 0)
    if sink is None:                    # not an Instance (simulate_fmu): print, as fmpy does
        printLogMessage(env, instance_name, status, category, message)
    else:
        sink.append((status, message.decode()))
        _ARRIVALS[env].append((time.perf_counter(), category.decode()))


_LOGGER = fmi2CallbackLoggerTYPE(_route)
_ALLOCATE = fmi2CallbackAllocateMemoryTYPE(calloc)
_FREE = fmi2CallbackFreeMemoryTYPE(free)


class Instance:
    """An fmpy FMU2Slave on the extracted FMU, with a logger that keeps every message."""

    def __init__(self, unzipped, refs, name="rod", logging=True):
        md = read_model_description(unzipped)
        self.refs = refs
        self.messages: list[tuple[int, str]] = []
        self.arrivals: list[tuple[float, str]] = []        # when, and under which category
        env = len(_CALLBACKS) + 1
        _SINKS[env], _ARRIVALS[env] = self.messages, self.arrivals
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = _LOGGER
        self._callbacks.allocateMemory = _ALLOCATE
        self._callbacks.freeMemory = _FREE
        self._callbacks.componentEnvironment = env
        _CALLBACKS.append(self._callbacks)
        # again each time: another module (or simulate_fmu with a logger) may have
        # registered its own logger since; this one lives as long as the process
        addLoggerProxy(ctypes.byref(self._callbacks))
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped,
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate(callbacks=self._callbacks, loggingOn=logging)
        self.t = 0.0

    def set(self, values: dict):
        """Set FMU variables by name: ``{"loads.F": 20.0, "ends": 2}``."""
        for name, value in values.items():
            vr = [self.refs[name]]
            if isinstance(value, str):
                self.fmu.setString(vr, [value])
            elif isinstance(value, bool):
                self.fmu.setBoolean(vr, [value])
            elif isinstance(value, int):
                self.fmu.setInteger(vr, [value])
            else:
                self.fmu.setReal(vr, [value])

    def init(self, values: dict = None, start=0.0):
        self.fmu.setupExperiment(startTime=start)
        self.t = start
        self.set(values or {})
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()
        return self

    def step(self, h=H):
        self.fmu.doStep(currentCommunicationPoint=self.t, communicationStepSize=h)
        self.t += h

    def outputs(self):
        # every output is Real (the counts too: hosts read all outputs with fmi2GetReal)
        return np.array(self.fmu.getReal([self.refs[n] for n in OUTPUT_NAMES]), dtype=float)

    def run(self, n):
        rows = []
        for _ in range(n):
            self.step()
            rows.append(self.outputs())
        return np.array(rows)

    def free(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


# --- the Python API on the same scene, written out from the parameter list -------------------
def python_simulation(values: dict, cache, tolerance=None) -> Simulation:
    v = {p.name: p.default for p in slave.PARAMETERS if not p.item_of} | values
    v |= {k: ENUMS[k][v[k] - 1] for k in ENUMS if isinstance(v[k], int)}
    rod = Rod(EI=v["rod.EI"], A=v["rod.A"], m=v["rod.m"], L=v["rod.L"], d=v["rod.d"])
    steps = ({} if v["numerics.controller"] == "constant" else
             dict(controller="pi", rtol=tolerance, atol=tolerance, dt_max=v["numerics.dt"]))
    kwargs = dict(rod=rod,
                  fluid=Fluid(drag=v["fluid.drag"], rho_f=v["fluid.rho_f"], C_n=v["fluid.C_n"],
                                       C_t=v["fluid.C_t"], c_n=v["fluid.c_n"], c_t=v["fluid.c_t"]),
                  loads=Loads(F=v["loads.F"], P_tip=v["loads.P_tip"],
                              gravity=tuple(v[f"loads.gravity_{c}"] for c in "xyz")),
                  perturbation=Perturbation(amplitude=v["perturbation.amplitude"],
                                            plane=v["perturbation.plane"],
                                            duration=v["perturbation.duration"],
                                            angle=v["perturbation.angle"],
                                            lag=v["perturbation.lag"]),
                  numerics=Numerics(N=v["numerics.N"], dt=v["numerics.dt"],
                                    rho_inf=v["numerics.rho_inf"],
                                    max_newton=v["numerics.max_newton"], **steps),
                  outputs=Outputs(follower_moment=True), rotary_inertia=v["rotary_inertia"])
    if v["base_state.slack"] == 0.0:
        return Simulation(Scene.with_ends(v["ends"], **kwargs))
    bs = base_state(v["ends"], v["base_state.slack"], rod=rod, N=v["numerics.N"], cache=cache)
    return Simulation(Scene.with_ends(v["ends"], **kwargs), state=bs.state,
                      rates=None if steps else np.zeros_like(bs.state))


def python_outputs(sim: Simulation) -> np.ndarray:
    out = sim.outputs()
    row = []
    for name in OUTPUT_NAMES:
        key, _, axis = name.rpartition("_")
        row.append(out[key]["xyz".index(axis)] if axis in "xyz" and key in out else out[name])
    return np.array(row, dtype=float)


def assert_round_off(a, b):
    """Equal up to round-off: 1e-10 of each output's scale over the run."""
    scale = np.maximum(np.abs(b).max(axis=0), 1e-300)
    worst = (np.abs(a - b).max(axis=0) / scale)
    bad = {OUTPUT_NAMES[i]: worst[i] for i in np.flatnonzero(worst > 1e-10)}
    assert not bad, f"FMU and Python API differ (relative to scale): {bad}"


_EXTRACTED: dict = {}


def extracted(fmu) -> str:
    """The FMU unzipped once per session (simulate_fmu would unzip its 120 MB every call)."""
    if str(fmu) not in _EXTRACTED:
        _EXTRACTED[str(fmu)] = extract(fmu) if Path(fmu).is_file() else str(fmu)
    return _EXTRACTED[str(fmu)]


def fmpy_run(fmu, values, stop=T_END, **kwargs):
    r = simulate_fmu(extracted(fmu), start_values=values, stop_time=stop, output_interval=H,
                     output=OUTPUT_NAMES, **kwargs)
    return r["time"], np.column_stack([r[n] for n in OUTPUT_NAMES]).astype(float)


# --- model description ------------------------------------------------------------------------
def test_fmpy_validate_reports_no_problems(fmu):
    assert validate_fmu(str(fmu)) == []


def test_fmu_manipulation_toolbox_checker_is_clean(fmu):
    fmutool = Path(sys.executable).with_name("fmutool")
    if not fmutool.exists():
        pytest.skip("fmu-manipulation-toolbox is not installed (pip install -e '.[test]')")
    done = subprocess.run([str(fmutool), "-input", str(fmu), "-check"], capture_output=True,
                          text=True, timeout=300)
    text = done.stdout + done.stderr
    assert done.returncode == 0, text
    assert "compliant with FMI-2.0" in text and "No semantic error" in text, text
    assert "ERROR" not in text and "WARNING" not in text, text


def _xml(fmu):
    with zipfile.ZipFile(fmu) as zf:
        return ET.fromstring(zf.read("modelDescription.xml"))


def test_causality_variability_units_and_calculated_outputs(fmu):
    md = read_model_description(fmu)
    var = {v.name: v for v in md.modelVariables}
    assert {p.name for p in slave.PARAMETERS} | set(OUTPUT_NAMES) == set(var)
    assert {n for n, v in var.items() if v.causality == "input"} == {"loads.F", "loads.P_tip"}
    assert all(var[n].variability == "continuous" and var[n].start is not None
               for n in ("loads.F", "loads.P_tip"))
    assert {v.variability for v in var.values() if v.causality == "parameter"} == {"fixed"}
    assert all(var[n].causality == "output" and var[n].initial == "calculated"
               and var[n].start is None for n in OUTPUT_NAMES)
    assert (var["rod.EI"].unit, var["loads.F"].unit, var["M0_y"].unit, var["E_kin"].unit) == (
        "N.m2", "N/m", "N.m", "J")
    assert all(v.quantity for v in var.values() if v.type == "Real")
    # ModelStructure: every output, no direct feedthrough of the inputs; at t0 the outputs
    # depend on parameters only (checked against the FMU itself below)
    assert [u.variable.name for u in md.outputs] == OUTPUT_NAMES
    assert all(u.dependencies == [] for u in md.outputs)
    assert [u.variable.name for u in md.initialUnknowns] == OUTPUT_NAMES


def test_min_max_are_the_ranges_rodfmu_validates(fmu):
    """Every range rodfmu.scene validates appears as min/max; `rodfmu schema` reads the
    ranges from the validators' own messages (an independent reading)."""
    from rodfmu.cli import scene_schema
    schema = {r.key: r.allowed for r in scene_schema()}
    var = {v.name: v for v in read_model_description(fmu).modelVariables}
    for p in slave.PARAMETERS:
        allowed = schema.get(p.field)
        if p.choices or p.item_of or allowed in (None,
                                                 "true or false") or p.name == "base_state.slack":
            continue
        v = var[p.name]
        lo = None if v.min is None else float(v.min)
        hi = None if v.max is None else float(v.max)
        if allowed in ("> 0", ">= 0"):
            assert (lo, hi) == (0.0, None), p.name
        elif allowed.startswith("integer in ["):
            assert f"integer in [{int(lo)}, {int(hi)}]" == allowed, p.name
        elif allowed.startswith("["):
            assert f"[{lo}, {hi}]" == allowed, p.name
        else:
            assert (allowed, lo, hi) == ("any finite number", None, None), p.name
    # slack: (0, 0.7] for held ends (rodfmu.base_state), exactly 0 for CF
    assert (float(var["base_state.slack"].min), float(var["base_state.slack"].max)) == (0.0, 0.7)


def test_enumerations_are_rodfmus_choices_and_numbers_read_back(fmu):
    from rodfmu.scene import CONTROLLERS, DRAG_LAWS, END_CODES, PLANES
    md = read_model_description(fmu)
    var = {v.name: v for v in md.modelVariables}
    items = {name: [i.name for i in var[name].declaredType.items]
             for name in ("ends", "fluid.drag", "perturbation.plane", "numerics.controller")}
    assert all(var[n].type == "Enumeration" for n in items)
    assert items["ends"] == list(END_CODES) and set(items["fluid.drag"]) == set(DRAG_LAWS)
    assert items["perturbation.plane"] == list(PLANES)
    assert items["numerics.controller"] == list(CONTROLLERS)
    assert [int(i.value) for i in var["fluid.drag"].declaredType.items] == [1, 2, 3]
    # shortest round-trip numbers in the XML text: d is 0.0096, not 0.009599999999999999
    starts = {sv.get("name"): next(iter(sv)).get("start") for sv in _xml(fmu).iter("ScalarVariable")}
    assert (starts["rod.d"], starts["rod.EI"], starts["numerics.dt"]) == ("0.0096", "29.231",
            "0.025")
    assert all(float(repr(float(x))) == float(x) and repr(float(x)) == x
               for n, x in starts.items() if x and var[n].type == "Real")


def test_defaults_are_rodfmus_and_the_default_experiment_flaps(fmu):
    """Physical start values are the Python API's (the paper's Table 1); the scene is the
    flapping FF rod of examples/demo.py, so that the default experiment shows it flap."""
    md = read_model_description(fmu)
    start = {v.name: v.start for v in md.modelVariables}
    rod, fluid, num, pert = Rod(), Fluid(), Numerics(), Perturbation()
    expected = {"rod.EI": rod.EI, "rod.A": rod.A, "rod.m": rod.m, "rod.L": rod.L, "rod.d": rod.d,
                "fluid.rho_f": fluid.rho_f, "fluid.C_n": fluid.C_n, "fluid.C_t": fluid.C_t,
                "fluid.c_n": fluid.c_n, "fluid.c_t": fluid.c_t,
                "fluid.drag": item("fluid.drag", fluid.drag), "numerics.rho_inf": num.rho_inf,
                "numerics.max_newton": num.max_newton, "perturbation.duration": pert.duration,
                "perturbation.angle": 0.0, "perturbation.lag": 0.0, "ends": item("ends", "FF"),
                "base_state.slack": 0.3, "loads.F": 25.0, "loads.P_tip": 0.0,
                "perturbation.amplitude": 0.05,
                "perturbation.plane": item("perturbation.plane", "out"), "numerics.N": 32,
                "numerics.dt": 0.025,
                "numerics.controller": item("numerics.controller", "constant")}
    for name, value in expected.items():
        assert type(value)(start[name]) == value, name
    ex = md.defaultExperiment
    assert (float(ex.startTime), float(ex.stopTime), float(ex.stepSize)) == (0.0, 20.0, 0.05)
    r = simulate_fmu(extracted(fmu), stop_time=6.0, output=["r_mid_x", "r_mid_y", "omega3_mid"])
    assert np.ptp(r["r_mid_x"]) > 1.0 and np.ptp(r["r_mid_y"]) > 0.1      # it flaps, in 3D
    assert np.abs(r["omega3_mid"]).max() > 0.01


T0_PROBES = {"rod.m": 0.3, "rod.d": 0.02, "fluid.rho_f": 500.0, "fluid.C_n": 0.3,
             "fluid.C_t": 0.05, "numerics.dt": 0.02, "numerics.rho_inf": 0.8,
             "numerics.max_newton": 20, "perturbation.amplitude": 0.3,
             "perturbation.duration": 0.7, "perturbation.angle": 0.4, "rotary_inertia": False,
             "loads.F": 7.0, "rod.EI": 40.0, "rod.L": 6.0}


def test_initial_unknowns_list_what_the_outputs_at_t0_depend_on(fmu, unzipped, refs):
    """Change one parameter at a time: an output at t0 (right after initialization) may
    change only if its InitialUnknowns dependencies list that parameter (EI, L and F do
    change some)."""
    md = read_model_description(fmu)
    deps = {u.variable.name: {d.name for d in u.dependencies} for u in md.initialUnknowns}
    base = SCENES["FF"] | {"numerics.N": 8}

    def at_t0(**changes):
        inst = Instance(unzipped, refs).init(base | changes)
        out = inst.outputs()
        inst.free()
        return out

    ref = at_t0()
    for name, value in T0_PROBES.items():
        changed = {OUTPUT_NAMES[i] for i in np.flatnonzero(at_t0(**{name: value}) != ref)}
        listed = {o for o in OUTPUT_NAMES if name in deps[o]}
        assert changed <= listed, (name, changed - listed)
        if name in ("rod.EI", "rod.L", "loads.F"):        # the test can see a dependency
            assert changed, (name, "listed but changes nothing")


# --- fixed parameters, outputs, calls: what is refused and what is accepted ----------------------
def test_fixed_parameters_set_again_to_their_value_are_accepted(unzipped, refs):
    """As the FMU Compliance Checker does before every step: each fixed parameter set to its
    current value changes nothing; a changed value is refused with fmi2Error."""
    md = read_model_description(unzipped)
    fixed = [v for v in md.modelVariables if v.variability == "fixed"]
    alone = Instance(unzipped, refs, name="alone").init(SCENES["CF"])
    want = alone.run(5)
    alone.free()
    inst = Instance(unzipped, refs).init(SCENES["CF"])
    rows = []
    for _ in range(5):
        for v in fixed:
            kind = {"Enumeration": "Integer"}.get(v.type, v.type)
            value = getattr(inst.fmu, f"get{kind}")([v.valueReference])
            if kind == "String":            # fmpy's getString gives bytes, setString wants str
                value = [x.decode() for x in value]
            getattr(inst.fmu, f"set{kind}")([v.valueReference], value)
        rows.append(inst.run(1)[0])
    inst.free()
    np.testing.assert_array_equal(np.array(rows), want)
    assert not [m for s, m in inst.messages if s >= 2], inst.messages


@pytest.mark.parametrize("values, words", [
    ({"rod.L": 4.0}, ["parameter rod.L is fixed", "keeps 8.0 m", "refused 4.0 m", "fmi2Reset"]),
    ({"ends": item("ends", "PF")}, ["parameter ends is fixed", "keeps 3 (CF)", "refused 2 (PF)"]),
    ({"numerics.N": 17}, ["parameter numerics.N is fixed", "keeps 16", "refused 17"]),
    ({"loads.F": float("nan")}, ["RodFMU input loads.F: F must be finite", "allowed: any finite value"]),
    (dict(E_kin=1.0), ["E_kin is an output", "cannot be set"]),
    ({"numerics.N": 16.0},
     ["fmi2SetReal on numerics.N, which is of type Integer: use fmi2SetInteger"]),
], ids=["rod.L", "ends", "numerics.N", "F-nan", "output", "wrong-type"])
def test_refused_changes_after_initialization(unzipped, refs, values, words):
    inst = Instance(unzipped, refs).init(SCENES["CF"])
    inst.step()
    with pytest.raises(FMICallException) as err:
        inst.set(values)
    assert err.value.status == ERROR
    text = " ".join(m for _, m in inst.messages)
    assert all(w in text for w in words), inst.messages
    inst.fmu.freeInstance()
    _alive(unzipped, refs)


@pytest.mark.parametrize("t, h, words", [
    (0.5, H, "at t = 0.5 s but the rod is at t = 0.01 s"),
    (0.01, float("inf"), "finite"),
], ids=["wrong-time", "infinite-step"])
def test_step_from_a_wrong_time_or_of_infinite_size_is_refused(unzipped, refs, t, h, words):
    inst = Instance(unzipped, refs).init(SCENES["CF"])
    inst.step()
    with pytest.raises(FMICallException) as err:
        inst.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
    assert err.value.status == ERROR
    assert any(words in m for _, m in inst.messages), inst.messages
    inst.fmu.freeInstance()
    _alive(unzipped, refs)


# --- the FMU equals the Python API ------------------------------------------------------------
@pytest.mark.parametrize("bc", list(SCENES))
def test_fmpy_equals_python_api(fmu, bundle_cache, bc):
    times, got = fmpy_run(fmu, SCENES[bc])
    sim = python_simulation(SCENES[bc], bundle_cache)
    want = []
    for t in times:
        sim.advance_to(t)
        want.append(python_outputs(sim))
    assert times[-1] == pytest.approx(T_END)
    assert np.abs(got).max() > 0 and got[-1, OUTPUT_NAMES.index("newton_iterations")] > 0
    assert_round_off(got, np.array(want))


def test_gravity_through_the_fmu_equals_python_api(fmu, bundle_cache):
    """The cantilever under its own weight across it (loads.gravity_x), a dead load: fmpy's run
    is the Python API's, and the work of gravity is booked in W_applied."""
    values = SCENES["CF"] | {"loads.gravity_x": 2.0, "perturbation.amplitude": 0.0}
    times, got = fmpy_run(fmu, values)
    sim = python_simulation(values, bundle_cache)
    want = []
    for t in times:
        sim.advance_to(t)
        want.append(python_outputs(sim))
    assert_round_off(got, np.array(want))
    assert got[-1, OUTPUT_NAMES.index("W_applied")] > 0.0      # the weight has done work


# --- end loads at rest: the elastica ------------------------------------------------------------
def _ff_elastica(slack, rod=Rod()):
    """FF elastica (first mode): P L²/EI = 16 K(m)², slack = 2 (1 − E(m)/K(m))."""
    m = brentq(lambda m: 2 * (1 - ellipe(m) / ellipk(m)) - slack, 1e-12, 1 - 1e-12)
    return 16 * ellipk(m) ** 2 * rod.EI / rod.L ** 2, 0.0


def _pf_elastica(slack, rod=Rod()):
    """PF elastica by shooting: clamped at s = 0, pinned on the axis at s = L.

    Returns (axial P, transverse H) of the uniform internal force; θ from e3 toward
    e1, EI θ'' = sin θ n_3 − cos θ n_1, θ(0) = 0, θ'(L) = 0, x1(L) = 0, x3(L) = L_ee.
    """
    L, EI = rod.L, rod.EI

    def mismatch(p):
        n3, n1, k0 = p
        rhs = lambda s, u: [math.sin(u[2]), math.cos(u[2]), u[3],
                            (math.sin(u[2]) * n3 - math.cos(u[2]) * n1) / EI]
        u = solve_ivp(rhs, (0, L), [0, 0, 0, k0], rtol=1e-12, atol=1e-12).y[:, -1]
        return [u[3] * L, u[0] / L, u[1] / L - (1 - slack)]

    scale = EI / L ** 2
    for k0 in (2.0, 1.0, 0.5, 3.0):       # [1/L]; keep the first buckled root found
        p, _, ok, _ = fsolve(mismatch, [-20 * scale, -4 * scale, k0 / L], full_output=True,
                             xtol=1e-13)
        if ok == 1 and np.abs(mismatch(p)).max() < 1e-9 and p[0] < 0:
            return -p[0], abs(p[1])
    raise AssertionError("PF shooting did not converge")


@pytest.mark.parametrize("bc, elastica", [("FF", _ff_elastica), ("PF", _pf_elastica)])
def test_end_loads_at_rest_match_the_elastica(unzipped, refs, bc, elastica):
    """F = 0, no kick: the rest state's end load, Richardson-extrapolated from N = 16, 32
    (the box scheme is second order), is the elastica's to 0.2 %."""
    loads = {}
    for N in (16, 32):
        inst = Instance(unzipped, refs).init(
            {"ends": item("ends", bc), "base_state.slack": 0.3, "numerics.N": N,
             "numerics.dt": 0.05, "loads.F": 0.0, "perturbation.amplitude": 0.0})
        inst.step(0.5)          # at rest it stays at rest
        F0 = inst.fmu.getReal([refs["F0_x"], refs["F0_z"]])
        inst.free()
        loads[N] = np.array([-F0[1], abs(F0[0])])
    P, H_ = (4 * loads[32] - loads[16]) / 3
    P_ref, H_ref = elastica(0.3)
    assert abs(P / P_ref - 1) < 2e-3
    if H_ref:
        assert abs(H_ / H_ref - 1) < 2e-3


# --- energy balance on the FMU outputs -----------------------------------------------------------
def test_energy_balance_of_fmu_outputs_converges_at_order_two(fmu):
    """E_strain + E_kin − E0 − W_follower − W_drag − W_applied − W_supports → 0 as dt², from
    outputs only (W_supports: the O(ds²) energy of holding the far clamp, docs/supports.md)."""
    worst = []
    for dt in (0.01, 0.005):
        _, y = fmpy_run(fmu, SCENES["FF"] | {"numerics.dt": dt})
        col = {n: y[:, i] for i, n in enumerate(OUTPUT_NAMES)}
        e = col["E_strain"] + col["E_kin"]          # row 0: t = 0, the base state at rest
        balance = (e - e[0] - col["W_follower"] - col["W_drag"] - col["W_applied"]
                   - col["W_supports"])
        worst.append(np.abs(balance).max() / np.abs(col["W_follower"]).max())
    assert math.log2(worst[0] / worst[1]) > 1.7


@pytest.mark.parametrize("switch", [False, True], ids=["P_tip-from-start", "P_tip-switched-on"])
def test_energy_balance_with_a_tip_follower_force(unzipped, refs, switch):
    """Beck's column below flutter; P_tip set from the start, or switched on by a master
    mid-run (the tip's work must then be counted from the switch on)."""
    worst = []
    for dt in (0.01, 0.005):
        P_tip = 0.0 if switch else SCENES["CF"]["loads.P_tip"]
        inst = Instance(unzipped, refs).init(SCENES["CF"] | {"numerics.dt": dt,
                                                             "loads.P_tip": P_tip})
        rows = [inst.outputs()]
        for k in range(100):
            if switch and k == 30:
                inst.set({"loads.P_tip": SCENES["CF"]["loads.P_tip"]})
            inst.step()
            rows.append(inst.outputs())
        inst.free()
        col = dict(zip(OUTPUT_NAMES, np.array(rows).T))
        e = col["E_strain"] + col["E_kin"]
        balance = e - e[0] - col["W_follower"] - col["W_drag"] - col["W_applied"]
        worst.append(np.abs(balance).max() / np.abs(col["W_follower"]).max())
    assert math.log2(worst[0] / worst[1]) > 1.7


# --- a master changes F mid-run -------------------------------------------------------------------
T_SWITCH, F_ON = 0.3, 25.0


def test_f_changed_through_fmpy_input_follows_python_api(fmu, bundle_cache):
    values = SCENES["FF"] | {"loads.F": 0.0, "perturbation.amplitude": 0.0}
    signal = np.array([(0.0, 0.0), (T_SWITCH, 0.0), (T_SWITCH, F_ON), (T_END, F_ON)],
                      dtype=[("time", float), ("loads.F", float)])
    times, got = fmpy_run(fmu, values, input=signal)
    sim = python_simulation(values, bundle_cache)
    want = []
    for t in times:
        if abs(sim.t - T_SWITCH) < 1e-9:
            sim.set_follower_force(F_ON)
        sim.advance_to(t)
        want.append(python_outputs(sim))
    assert_round_off(got, np.array(want))
    w = got[:, OUTPUT_NAMES.index("W_follower")]
    assert np.all(w[times <= T_SWITCH + 1e-9] == 0.0) and np.all(w[times > T_SWITCH + 0.05] != 0)


def test_f_changed_by_set_real_equals_fmpy_input(fmu, unzipped, refs):
    values = SCENES["FF"] | {"loads.F": 0.0, "perturbation.amplitude": 0.0}
    signal = np.array([(0.0, 0.0), (T_SWITCH, 0.0), (T_SWITCH, F_ON), (T_END, F_ON)],
                      dtype=[("time", float), ("loads.F", float)])
    _, via_input = fmpy_run(fmu, values, input=signal)
    inst = Instance(unzipped, refs).init(values)
    n_switch = round(T_SWITCH / H)
    rows = inst.run(n_switch)
    inst.set({"loads.F": F_ON})
    rows = np.vstack([rows, inst.run(round(T_END / H) - n_switch)])
    inst.free()
    assert_round_off(rows, via_input[1:])


# --- bad parameters, Newton failure: status, message, the host survives ------------------------
# (variable, values, words the message must hold: the FMU variable and its allowed range)
BAD = [
    ("rod.EI", {"rod.EI": float("nan")}, ["parameter rod.EI", "finite", "rod.EI > 0.0 [N.m2]"]),
    ("rod.EI", {"rod.EI": -1.0}, ["parameter rod.EI", "> 0", "rod.EI > 0.0 [N.m2]"]),
    ("rod.A", {"rod.A": -0.5}, ["parameter rod.A", "rod.A > 0.0"]),
    ("base_state.slack", {"base_state.slack": 1.0},
     ["parameter base_state.slack",
      "1e-4 <= base_state.slack <= 0.7 with ends = 1, 2 or 4"]),
    ("base_state.slack", {"base_state.slack": 0.2, "ends": item("ends", "CF")},
     ["parameter base_state.slack", "must be 0 for ends"]),
    ("base_state.slack", {"base_state.slack": 0.0, "ends": item("ends", "FF")},
     ["parameter base_state.slack", "must be > 0 for ends"]),
    ("ends", {"ends": 7}, ["parameter ends = 7", "1 = FF, 2 = PF, 3 = CF"]),
    ("fluid.drag", {"fluid.drag": 0}, ["parameter fluid.drag = 0", "1 = none, 2 = morison, 3 = linear"]),
    ("numerics.N", {"numerics.N": 3}, ["parameter numerics.N", "4 <= numerics.N <= 100000"]),
    ("numerics.dt", {"numerics.dt": 0.0}, ["parameter numerics.dt", "numerics.dt > 0.0 [s]"]),
    ("numerics.rho_inf", {"numerics.rho_inf": 2.0},
     ["parameter numerics.rho_inf", "0.0 <= numerics.rho_inf <= 1.0"]),
    ("numerics.max_newton", {"numerics.max_newton": 0},
     ["parameter numerics.max_newton", "1 <= numerics.max_newton <= 100"]),
    ("perturbation.lag", {"perturbation.lag": -1.0}, ["parameter perturbation.lag", ">= 0"]),
    ("loads.P_tip", {"loads.P_tip": 1.0, "ends": item("ends", "FF")},
     ["input loads.P_tip = 1.0 N", "ends = 3 (CF)"]),
]
# what only the Python API has: its module paths, constructors and keys the FMU does not expose
PYTHON_ONLY = ("rodfmu.", "Rod(", "Fluid(", "Loads(", "Numerics(", "Perturbation(",
               "numerics.rtol", "numerics.atol", "numerics.min_dt_ratio")


def _alive(unzipped, refs):
    """A fresh instance in this process still works."""
    inst = Instance(unzipped, refs, name="after").init(SCENES["CF"])
    inst.step()
    assert inst.outputs()[OUTPUT_NAMES.index("newton_iterations")] > 0
    inst.free()


@pytest.mark.parametrize("name, values, words", BAD,
                         ids=[f"{b[0]}-{i}" for i, b in enumerate(BAD)])
def test_bad_parameter_is_an_error_naming_the_fmu_variable_and_its_range(
        unzipped, refs, name, values, words):
    inst = Instance(unzipped, refs, logging=False)      # errors are logged all the same
    with pytest.raises(FMICallException) as err:
        inst.init(values)
    assert err.value.status == ERROR and err.value.function == "fmi2ExitInitializationMode"
    text = " ".join(m for _, m in inst.messages)
    assert all(w in text for w in words), inst.messages
    assert not any(f in text for f in PYTHON_ONLY), inst.messages
    inst.fmu.freeInstance()
    _alive(unzipped, refs)


def test_n_too_large_for_a_base_state_is_refused_naming_n(unzipped, refs):
    """slack > 0 starts from a base state, whose stability analysis is dense in 12(N+1)
    rows: rodfmu refuses N over its memory budget up front; the FMU names N (not slack)."""
    n_max = next(n for n in range(10_000) if 32 * (12 * (n + 2)) ** 2 > 2 ** 31)  # 4 arrays
    inst = Instance(unzipped, refs, logging=False)
    with pytest.raises(FMICallException) as err:
        inst.init(SCENES["FF"] | {"numerics.N": 2000})
    assert err.value.status == ERROR and err.value.function == "fmi2ExitInitializationMode"
    text = " ".join(m for _, m in inst.messages)
    assert "parameter numerics.N = 2000" in text and f"N <= {n_max}" in text, inst.messages
    assert "parameter base_state.slack" not in text and "rodfmu." not in text, inst.messages
    inst.fmu.freeInstance()
    _alive(unzipped, refs)


def test_a_step_over_the_step_budget_is_discarded_with_its_numbers(unzipped, refs):
    """dt = 1 ns: one doStep of 0.01 s would take 1e7 internal steps, over rodfmu's budget
    of one call (1e6): refused before any step, as a budget refusal (not Newton's)."""
    inst = Instance(unzipped, refs, logging=False).init(SCENES["CF"] | {"numerics.dt": 1e-9})
    before = inst.outputs()
    with pytest.raises(FMICallException) as err:
        inst.step()
    assert err.value.status == DISCARD
    text = " ".join(m for status, m in inst.messages if status == DISCARD)
    assert "over budget" in text and "1e+07 steps" in text and "1e+06 internal steps" in text
    assert "Newton" not in text and "max_steps" not in text, inst.messages
    assert inst.fmu.getRealStatus(fmi2LastSuccessfulTime) == 0.0
    np.testing.assert_array_equal(inst.outputs(), before)       # nothing was computed
    inst.fmu.freeInstance()
    _alive(unzipped, refs)


def test_a_step_whose_internal_steps_shrink_past_the_budget_is_discarded(monkeypatch):
    """The budget also stops a doStep at a step boundary once its steps have shrunk (here
    the PI controller of numerics.controller = pi, with the budget of one call lowered to 3
    steps): do_step refuses (fmi2Discard in the face), says where the rod stopped, and a
    rollback works. The slave is driven directly, in this process: the budget is a constant
    of the model process, which a test cannot lower from outside."""
    import rodfmu.budget
    rod = slave.RodFMU(instance_name="budget")
    values = SCENES["FF"] | {"numerics.controller": item("numerics.controller", "pi"),
                             "numerics.dt": 0.05}
    for name, value in values.items():
        rod._set_parameter(slave.PARAMETER[name], value)
    rod.setup_experiment(0.0, None, None)
    rod.exit_initialization_mode()
    monkeypatch.setattr(rodfmu.budget, "MAX_STEPS_PER_CALL", 3)
    t, done = 0.0, True
    for _ in range(40):
        saved, t_saved = rod._get_fmu_state(), t
        done = rod.do_step(t, 0.05)
        if not done:
            break
        t += 0.05
    assert not done
    text = " ".join(m.msg for m in rod._get_log_queue() if int(m.status) == DISCARD)
    assert "took 3 internal steps" in text and "Newton failed" not in text, text
    reached = float(text.split("The rod stays at t = ")[1].split(" s")[0])
    assert t_saved < reached < t_saved + 0.05
    assert rod.last_successful_time() == pytest.approx(reached, abs=1e-8)
    monkeypatch.undo()
    rod._set_fmu_state(saved)
    assert rod.do_step(t_saved, 0.05)


@pytest.mark.parametrize("start", [1e12, 1e300])
def test_a_start_time_that_cannot_resolve_dt_is_refused(unzipped, refs, start):
    """At startTime 1e12 s floats are 1.2e-4 s apart: steps of dt = 0.01 s would move the
    clock by rounding and the rod not at all. fmi2Error at initialization, naming
    startTime and the largest time that resolves dt (rodfmu.clock)."""
    inst = Instance(unzipped, refs, logging=False)
    with pytest.raises(FMICallException) as err:
        inst.init(SCENES["CF"], start=start)
    assert err.value.status == ERROR and err.value.function == "fmi2ExitInitializationMode"
    text = " ".join(m for _, m in inst.messages)
    assert "startTime" in text and "cannot resolve steps of dt = 0.01 s" in text, text
    inst.fmu.freeInstance()


# One Newton iteration per step suffices for a rod at rest; once F is switched on it cannot.
NEWTON_STARVED = SCENES["CF"] | {"loads.F": 0.0, "loads.P_tip": 0.0,
                                 "perturbation.amplitude": 0.0, "numerics.max_newton": 1}


def test_newton_failure_discards_the_step_and_the_instance_can_roll_back(unzipped, refs):
    inst = Instance(unzipped, refs).init(NEWTON_STARVED)
    inst.run(3)
    saved, t_saved, before = inst.fmu.getFMUstate(), inst.t, inst.outputs()
    inst.set({"loads.F": 5.0})
    with pytest.raises(FMICallException) as err:
        inst.step()
    assert err.value.status == DISCARD
    assert inst.fmu.getBooleanStatus(fmi2Terminated)
    text = " ".join(m for status, m in inst.messages if status == 3)
    assert "Newton failed" in text and "t = 0.03" in text and "residual" in text
    assert "smaller numerics.dt, a larger numerics.N" in text       # FMU variables' names
    assert not any(f in text for f in PYTHON_ONLY), text
    reached = float(text.split("The rod stays at t = ")[1].split(" s")[0])
    assert t_saved <= reached < t_saved + H
    assert inst.fmu.getRealStatus(fmi2LastSuccessfulTime) == pytest.approx(reached, abs=1e-9)
    inst.fmu.setFMUstate(saved)                        # a master may roll back and go on
    inst.t = t_saved
    np.testing.assert_array_equal(inst.outputs(), before)
    inst.set({"loads.F": 0.0})
    inst.run(2)
    inst.free()
    _alive(unzipped, refs)


def test_newton_failure_under_simulate_fmu_ends_the_run_early(fmu):
    signal = np.array([(0.0, 0.0), (0.05, 0.0), (0.05, 5.0), (T_END, 5.0)],
                      dtype=[("time", float), ("loads.F", float)])
    times, _ = fmpy_run(fmu, NEWTON_STARVED, input=signal)
    assert times[-1] == pytest.approx(0.05)


# --- two instances, reset, FMU states --------------------------------------------------------------
def test_two_instances_stepped_alternately_equal_each_alone(unzipped, refs):
    alone = {}
    for bc in ("FF", "CF"):
        inst = Instance(unzipped, refs, name=bc).init(SCENES[bc])
        alone[bc] = inst.run(30)
        inst.free()
    a = Instance(unzipped, refs, name="a").init(SCENES["FF"])
    b = Instance(unzipped, refs, name="b").init(SCENES["CF"])
    rows = {"FF": [], "CF": []}
    for _ in range(30):
        for bc, inst in (("FF", a), ("CF", b)):
            inst.step()
            rows[bc].append(inst.outputs())
    a.free()
    b.free()
    for bc in rows:
        np.testing.assert_array_equal(np.array(rows[bc]), alone[bc])


def test_reset_restores_defaults_and_replays(unzipped, refs):
    inst = Instance(unzipped, refs).init(SCENES["CF"])
    first = inst.run(10)
    inst.fmu.reset()
    assert inst.fmu.getReal([refs["loads.F"]]) == [25.0]
    assert inst.fmu.getInteger([refs["ends"]]) == [1]
    inst.t = 0.0
    inst.init(SCENES["CF"])
    np.testing.assert_array_equal(inst.run(10), first)
    inst.free()


def test_state_rollback_replays_bit_for_bit(unzipped, refs):
    inst = Instance(unzipped, refs).init(SCENES["FF"])
    inst.run(10)
    state, t0 = inst.fmu.getFMUstate(), inst.t
    blob = inst.fmu.serializeFMUstate(state)
    first = inst.run(15)
    inst.fmu.setFMUstate(state)
    inst.t = t0
    np.testing.assert_array_equal(inst.run(15), first)
    inst.fmu.setFMUstate(inst.fmu.deSerializeFMUstate(blob))
    inst.t = t0
    np.testing.assert_array_equal(inst.run(15), first)
    inst.fmu.freeFMUstate(state)
    inst.free()


def test_serialized_state_restores_into_a_fresh_instance(unzipped, refs):
    """The state carries the parameters: an instance initialised as another scene (FF, its
    own base state) becomes the saved CF one."""
    inst = Instance(unzipped, refs, name="src").init(SCENES["CF"])
    inst.run(10)
    blob, t_saved = inst.fmu.serializeFMUstate(inst.fmu.getFMUstate()), inst.t
    first = inst.run(10)
    inst.free()
    other = Instance(unzipped, refs, name="dst").init(SCENES["FF"])
    other.fmu.setFMUstate(other.fmu.deSerializeFMUstate(blob))
    other.t = t_saved
    np.testing.assert_array_equal(other.run(10), first)
    other.free()


def test_foreign_bytes_are_refused_as_a_state(unzipped, refs):
    inst = Instance(unzipped, refs).init(SCENES["CF"])
    with pytest.raises(FMICallException) as err:    # refused when read or when set
        bad = inst.fmu.deSerializeFMUstate(b"RodFMU-state-1\n" + b"cos\nsystem\n(S'true'\ntR.")
        inst.fmu.setFMUstate(bad)
    assert err.value.status == ERROR
    assert any("not a serialized RodFMU state" in m for _, m in inst.messages), inst.messages
    inst.fmu.freeInstance()
    _alive(unzipped, refs)


def test_fmu_runs_its_own_runtime_not_the_hosts_packages(fmu, tmp_path):
    """A host whose numba, scipy and rodfmu are broken (each raises on import, first on its
    PYTHONPATH; numpy stays: fmpy needs it) runs the FMU with the same numbers: none of them
    is loaded into the host, and the model process takes none of the host's PYTHON*
    variables."""
    broken = tmp_path / "broken"
    for name in ("numba", "rodfmu", "scipy"):
        (broken / name).mkdir(parents=True)
        (broken / name / "__init__.py").write_text(f"raise ImportError('broken {name}')\n")
    code = ("import sys, json; from fmpy import simulate_fmu; "
            "r = simulate_fmu(sys.argv[1], start_values=json.loads(sys.argv[2]), "
            "stop_time=0.05, output_interval=0.01, output=['E_kin', 'F0_z']); "
            "print(json.dumps({'numbers': [float(r['E_kin'][-1]), float(r['F0_z'][-1])], "
            "'loaded': [m for m in ('numba', 'rodfmu', 'scipy') if m in sys.modules]}))")
    env = os.environ | {"PYTHONPATH": str(broken)}
    done = subprocess.run([sys.executable, "-c", code, str(fmu), json.dumps(SCENES["CF"])],
                          env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    got = json.loads(done.stdout.strip().splitlines()[-1])
    assert got["loaded"] == []
    _, want = fmpy_run(fmu, SCENES["CF"], stop=0.05)
    assert got["numbers"] == [want[-1, OUTPUT_NAMES.index("E_kin")],
                              want[-1, OUTPUT_NAMES.index("F0_z")]]


# --- inputs, tolerance, disturbances in any direction ---------------------------------------------
def test_tip_force_input_from_fmpy_follows_the_python_api(fmu, bundle_cache):
    """P_tip is an input: a master's signal switches it on mid-run, as set_tip_force does."""
    values = SCENES["CF"] | {"loads.P_tip": 0.0}
    signal = np.array([(0.0, 0.0), (T_SWITCH, 0.0), (T_SWITCH, 4.0), (T_END, 4.0)],
                      dtype=[("time", float), ("loads.P_tip", float)])
    times, got = fmpy_run(fmu, values, input=signal)
    sim = python_simulation(values, bundle_cache)
    want = []
    for t in times:
        if abs(sim.t - T_SWITCH) < 1e-9:
            sim.set_tip_force(4.0)
        sim.advance_to(t)
        want.append(python_outputs(sim))
    assert_round_off(got, np.array(want))


def test_controller_pi_uses_the_hosts_tolerance(fmu, bundle_cache):
    """numerics.controller = pi: the PI controller with rtol = atol = the tolerance given to
    fmi2SetupExperiment and steps <= dt; fixed (the default) ignores the tolerance."""
    values = SCENES["FF"] | {"numerics.controller": item("numerics.controller", "pi")}
    times, got = fmpy_run(fmu, values, stop=0.3, relative_tolerance=1e-3)
    sim = python_simulation(values, bundle_cache, tolerance=1e-3)
    want = []
    for t in times:
        sim.advance_to(t)
        want.append(python_outputs(sim))
    assert_round_off(got, np.array(want))
    _, fixed = fmpy_run(fmu, SCENES["FF"], stop=0.3)
    _, fixed_tol = fmpy_run(fmu, SCENES["FF"], stop=0.3, relative_tolerance=1e-3)
    np.testing.assert_array_equal(fixed_tol, fixed)
    n = OUTPUT_NAMES.index("newton_iterations")
    assert got[-1, n] != fixed[-1, n]


SWIRL = {"ends": item("ends", "CF"), "base_state.slack": 0.0, "loads.F": 0.0, "loads.P_tip": 22.8,
         "perturbation.amplitude": 0.05, "perturbation.angle": math.pi / 4,
         "perturbation.duration": 0.5, "numerics.N": 12, "numerics.dt": 0.02}


def test_a_turning_kick_through_the_fmu_starts_a_swirl(fmu):
    """Beck's column above flutter (the paper's Fig. 8 cantilever): a kick along one
    direction gives planar flapping (the mid-span stays on that line, ω3 = 0); with the a2
    component lagging, the mid-span circles the axis one way, on and on, and the rod twists."""
    def mid_span(lag):
        r = simulate_fmu(extracted(fmu), start_values=SWIRL | {"perturbation.lag": lag},
                         stop_time=8.0,
                         output_interval=0.05, output=["r_mid_x", "r_mid_y", "omega3_mid"])
        return r["time"], r["r_mid_x"], r["r_mid_y"], r["omega3_mid"]

    t, x, y, w3 = mid_span(0.0)
    sv = np.linalg.svd(np.column_stack([x, y]), compute_uv=False)
    assert sv[1] < 1e-9 * sv[0] and np.abs(w3).max() < 1e-9       # on one line: planar
    t, x, y, w3 = mid_span(0.5)
    late = t > 1.0
    turn = np.diff(np.unwrap(np.arctan2(y[late], x[late])))
    assert (np.all(turn > 0) or np.all(turn < 0)) and abs(turn.sum()) > 2 * math.pi
    assert np.hypot(x[late], y[late]).min() > 0.02       # it never passes through the axis
    assert np.abs(w3).max() > 0.1


# --- what goes with the FMU: its documentation, the cross-check folder -------------------------------
def test_the_fmu_carries_its_documentation(fmu):
    from html.parser import HTMLParser
    with zipfile.ZipFile(fmu) as zf:
        page = zf.read("documentation/index.html").decode()
    HTMLParser().feed(page)
    for name in [p.name for p in slave.PARAMETERS] + OUTPUT_NAMES:
        assert f"<code>{name}</code>" in page, name
    for words in ("fmi2Discard", "fmi2Error", "nothing else: no Python",
                  "RodFMU.Ends",
                  "N.m2", "[0.0, 0.7]"):
        assert words in page, words


def test_cross_check_folder_validates(fmu, tmp_path):
    """fmpy's vendor-repository check finds the FMU and no problem; the reference is the
    default experiment with at most 10 signals, and the rod flaps in it."""
    from rodfmu.fmu import crosscheck as cross_check
    folder = cross_check.write_cross_check(fmu, tmp_path)
    count, problems = cross_check.validate(tmp_path)
    # the repository's rule that an FMU be at most 10 MB cannot hold for one that carries
    # its runtime (docs/fmu.md): that is the only problem
    assert count == 1 and len(problems) == 1 and "larger than 10 MB" in problems[0], problems
    ref = np.genfromtxt(folder / "RodFMU_ref.csv", delimiter=",", names=True)
    assert ref.dtype.names[0] == "time" and len(ref.dtype.names) <= 11
    assert ref["time"][-1] == 20.0 and np.ptp(ref["r_mid_x"]) > 1.0
    inputs = np.genfromtxt(folder / "RodFMU_in.csv", delimiter=",", names=True, deletechars="")
    assert inputs.dtype.names == ("time", "loads.F", "loads.P_tip")


def test_a_wait_is_announced_while_it_lasts_with_logging_off(unzipped, refs):
    """A base state that is not shipped (slack 0.27 at N = 128) is computed in
    fmi2ExitInitializationMode, seconds of a host's wait. With debug logging off its notice
    reaches the logger under logNotice, and while the computation runs: more than half of
    the call's time comes after it (a notice sent with the call's reply would come at its
    end, as it did before)."""
    inst = Instance(unzipped, refs, name="notice", logging=False)
    try:
        inst.fmu.setupExperiment(startTime=0.0)
        inst.set({"base_state.slack": 0.27, "numerics.N": 128})
        inst.fmu.enterInitializationMode()
        called = time.perf_counter()
        inst.fmu.exitInitializationMode()
        returned = time.perf_counter()
        inst.fmu.terminate()
    finally:
        inst.fmu.freeInstance()
    arrivals = [at for (at, category), (_, text) in zip(inst.arrivals, inst.messages)
                if category == "logNotice" and "computing the base state" in text]
    assert arrivals, inst.messages
    assert returned - arrivals[0] > 0.5 * (returned - called), (arrivals[0] - called,
                                                                returned - called)
