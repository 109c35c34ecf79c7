"""RodFMU in two more hosts of issue 18, each as a user installs it from PyPI: ecospy and
cofmupy.

Each host gets a venv of its own, made once per machine under the cache folder that
test_fmu_hosts.py keeps its venvs in (``~/.cache/rodfmu/test-hosts``), with only what the
host needs. It runs the FMU (the ``fmu`` fixture of test_fmu.py) in a subprocess for 0.1 s
in steps of 0.01 s, and the oracle is fmpy in this process with the same start values,
step and stop time: the same model process code, so equal to 1e-12.

- ecospy 0.7.2: its wheel's ``libecosc.so`` needs ``libtbb.so.12``, which the wheel does
  not carry (its README lists ``libtbb-dev`` among the build requirements only); PyPI's
  ``tbb`` wheel puts it in the venv's ``lib``. Its integer setters do not reach Enumeration
  variables ("No variable named 'ends' of type int registered"), so ``ends_name`` (a String)
  chooses ``ends``.
- cofmupy 1.0.0: installed without its GUI and server dependencies (streamlit, flask,
  altair, scikit-learn, pyarrow: 948 MB and over two minutes), with those its Coordinator
  imports, at the versions it pins. It sets every variable with fmi2SetReal and gives every
  input 0 before initialization: loads.F = 0 unless the configuration sets it, and neither ``ends``
  nor ``ends_name`` can be set from it (the FMU refuses fmi2SetReal on the Enumeration, naming
  fmi2SetInteger).
"""
from __future__ import annotations

import json
import os
import subprocess

import numpy as np
import pytest

from test_fmu import fmu, fmu_cache  # noqa: F401  (the fixtures)
from test_fmu_hosts import HOSTS, T_SMALL, _gone, _pyenv_python, fmpy_outputs, typed

OUTS = ["E_kin", "F0_z", "M0_y", "r_mid_x", "W_follower"]      # Real outputs compared
LOADED = {"loads.F": 30.0}                                       # the second scene: F = 30 N


def host_venv(name: str, installs: list[list[str]]) -> str:
    """A CPython 3.11 venv ``HOSTS/name`` with ``pip install`` of each list in turn (kept
    between runs); the test is skipped, with pip's words, if a package cannot be installed."""
    venv = HOSTS / name
    python = venv / "bin" / "python"
    if not (venv / ".ready").exists():
        subprocess.run([_pyenv_python(11), "-m", "venv", "--clear", str(venv)], check=True,
                       capture_output=True)
        for args in installs:
            # --no-compile: byte-compiling 500 MB of packages doubles the install time
            done = subprocess.run([str(python), "-m", "pip", "install", "-q", "--no-compile",
                                   *args], capture_output=True, text=True, timeout=600)
            if done.returncode != 0:
                pytest.skip(f"pip install {' '.join(args)} failed: {done.stderr[-800:]}")
        (venv / ".ready").write_text(json.dumps(installs) + "\n")
    return str(python)


def run_host(python: str, script: str, fmu, cases: list, tmp_path, env=()) -> list:
    """Run ``script`` (FMU path, JSON list of cases) with TMPDIR = tmp_path, where the host
    extracts the FMU; returns the JSON its last line prints, after checking that no model
    process is left once the host has exited."""
    environ = dict(os.environ, TMPDIR=str(tmp_path), **dict(env))
    done = subprocess.run([python, "-c", script, str(fmu), json.dumps(cases)],
                          capture_output=True, text=True, timeout=600, cwd=tmp_path,
                          env=environ)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert _gone(tmp_path), "a model process outlived its host"
    return json.loads(done.stdout.strip().splitlines()[-1]), done


def assert_equals_fmpy(got: list, fmu, values: dict):
    _, want = fmpy_outputs(fmu, typed(fmu, values), OUTS, stop=T_SMALL)
    np.testing.assert_allclose(got, want[-1], rtol=1e-12, atol=1e-12 * np.abs(want[-1]).max())


# --- ecospy ------------------------------------------------------------------------------------------
ECOSPY = r"""
import json, sys
from ecospy import EcosLib, EcosSimulation, EcosSimulationStructure
EcosLib.set_log_level("warn")
path, cases = sys.argv[1], json.loads(sys.argv[2])
outs = %r
results = []
for case in cases:
    with EcosSimulationStructure() as ss:
        ss.add_model("rod", path)
        if case:
            ss.add_parameter_set("init", {"rod::" + k: v for k, v in case.items()})
        with EcosSimulation(structure=ss, step_size=0.01) as sim:
            assert sim.init(parameter_set="init" if case else None)
            sim.step_until(0.1)
            results.append([sim.get_time(), [sim.get_real("rod::" + n) for n in outs],
                            sim.get_string("rod::ends_name")])
            sim.terminate()
print(json.dumps(results))
""" % (OUTS,)


@pytest.fixture(scope="module")
def ecospy_python():
    return host_venv("ecospy-0.7.2", [["ecospy==0.7.2", "tbb==2023.2.0"]])


def test_ecospy_runs_the_fmu_with_fmpys_numbers_and_ends_name_chooses_ends(
        ecospy_python, fmu, tmp_path):
    """ecospy 0.7.2 (libecos, in process): default parameters, then loads.F = 30 with
    ends_name = "PF": fmpy's numbers for the defaults and for F = 30, ends = PF (which are
    not those of F = 30 with the default ends = FF)."""
    lib = os.path.join(os.path.dirname(os.path.dirname(ecospy_python)), "lib")  # libtbb.so.12
    env = {"LD_LIBRARY_PATH": os.pathsep.join(
        p for p in (lib, os.environ.get("LD_LIBRARY_PATH")) if p)}
    cases = [{}, LOADED | {"ends_name": "PF"}]
    got, done = run_host(ecospy_python, ECOSPY, fmu, cases, tmp_path, env.items())
    assert "warning" not in done.stdout + done.stderr, done.stdout + done.stderr
    for t, _, _ in got:
        assert abs(t - T_SMALL) < 1e-12
    assert got[0][2] == "" and got[1][2] == "PF"
    assert_equals_fmpy(got[0][1], fmu, {})
    assert_equals_fmpy(got[1][1], fmu, LOADED | {"ends": "PF"})
    _, ff = fmpy_outputs(fmu, LOADED, OUTS, stop=T_SMALL)
    assert np.abs(np.array(got[1][1]) - ff[-1]).max() > 1e-3 * np.abs(ff[-1]).max()


# --- cofmupy -----------------------------------------------------------------------------------------
# what cofmupy 1.0.0's Coordinator imports, at the versions it pins (its other requirements
# are for its GUI and server)
COFMUPY_RUNTIME = ["fmpy==0.3.20", "networkx==3.2.1", "numpy", "scipy", "pandas", "plotly",
                   "matplotlib", "confluent-kafka"]

COFMUPY = r"""
import json, sys
from cofmupy import Coordinator
path, cases = sys.argv[1], json.loads(sys.argv[2])
outs = %r
results = []
for case in cases:
    c = Coordinator()
    try:
        c.start({"fmus": [{"id": "rod", "path": path, "initialization": case}],
                 "connections": [], "data_storages": []})
    except Exception as e:
        results.append(["refused", type(e).__name__, str(e)])
        continue
    for _ in range(10):
        c.do_step(0.01)
    results.append([c.master.current_time, [c.get_variable(("rod", n))[0] for n in outs],
                    c.get_variable(("rod", "loads.F"))[0]])
print(json.dumps(results))
""" % (OUTS,)


@pytest.fixture(scope="module")
def cofmupy_python():
    return host_venv("cofmupy-1.0.0", [["--no-deps", "cofmupy==1.0.0"], COFMUPY_RUNTIME])


def test_cofmupy_runs_the_fmu_with_fmpys_numbers_and_is_told_how_to_set_ends(
        cofmupy_python, fmu, tmp_path):
    """cofmupy 1.0.0 (fmpy 0.3.20 underneath): with no initialization it sets the input
    loads.F to 0 (fmpy's numbers for F = 0); with F = 30, fmpy's for F = 30. Setting ends,
    which cofmupy does with fmi2SetReal, is refused with fmi2Error and a message naming
    fmi2SetInteger and the items."""
    cases = [{}, LOADED, LOADED | {"ends": 2}]
    got, done = run_host(cofmupy_python, COFMUPY, fmu, cases, tmp_path)
    for t, _, _ in got[:2]:
        assert abs(t - T_SMALL) < 1e-12
    assert got[0][2] == 0.0 and got[1][2] == 30.0
    assert_equals_fmpy(got[0][1], fmu, {"loads.F": 0.0})
    assert_equals_fmpy(got[1][1], fmu, LOADED)
    assert got[2][:2] == ["refused", "FMICallException"] and "status 3" in got[2][2], got[2]
    assert ("fmi2SetReal on ends, which is of type Enumeration: use fmi2SetInteger"
            in done.stdout + done.stderr), done.stdout + done.stderr
