"""The command line: run / validate / base-state / sweep / schema through ``main([...])``.

Runs use a tiny cantilever (N = 8, five steps) so the file takes seconds. The
base-state and sweep modules are replaced by stand-ins that record how they are
called: these tests check the wiring of the CLI, not the physics.
"""
import re
import subprocess
import sys
import types
from pathlib import Path

import h5py
import numpy as np
import pytest

from rodfmu import Rod, Scene
from rodfmu.cli import FIELD_HELP, main, scene_schema, schema_markdown
from rodfmu.sweep import SweepReport

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "rodfmu" / "scenes").glob("*.toml"))

DT, STEPS = 1e-2, 5
TINY = f"""\
ends = "CF"
t_end = {DT * STEPS}
[numerics]
N = 8
dt = {DT}
[perturbation]
amplitude = 0.1
duration = {DT * STEPS}
"""


@pytest.fixture
def tiny(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    return path


def _error_line(capsys):
    """The single stderr line of a rejected input (and nothing on stdout)."""
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("rodfmu: error: ")
    assert "Traceback" not in err
    assert out == ""
    return lines[0]


# --- run ---------------------------------------------------------------------------------------
def test_run_writes_results(tiny, tmp_path, capsys):
    out = tmp_path / "out.h5"
    assert main(["run", str(tiny), "-o", str(out)]) == 0
    with h5py.File(out, "r") as fh:
        t = fh["results/t"][:]
        assert fh.attrs["n_steps"] == STEPS
        assert fh["state"].shape == (9, 12)
        assert {"E_kin", "E_bend", "F0", "omega3_mid"} <= set(fh["results"])
    np.testing.assert_allclose(t, DT * np.arange(STEPS + 1), rtol=0, atol=1e-12)
    stdout = capsys.readouterr().out
    assert re.search(rf"^steps\s+{STEPS}$", stdout, re.M)
    for name in ("Newton iterations", "step rejections", "E_kin [J]", "W_drag [J]"):
        assert name in stdout


def test_run_t_end_override(tiny, tmp_path):
    out = tmp_path / "short.h5"
    assert main(["run", str(tiny), "-o", str(out), "--t-end", str(2 * DT), "-q"]) == 0
    with h5py.File(out, "r") as fh:
        assert fh.attrs["t"] == pytest.approx(2 * DT, abs=1e-12)
        assert fh.attrs["n_steps"] == 2


def test_run_default_output_is_scene_name_here(tiny, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["run", str(tiny), "-q", "--t-end", "0"]) == 0
    assert (tmp_path / "tiny.h5").is_file()


def test_run_solver_failure_saves_partial_results(tmp_path, capsys):
    # One Newton iteration and no halving: the first step cannot converge.
    path = tmp_path / "hard.toml"
    path.write_text(TINY.replace("[numerics]", "[numerics]\nmax_newton = 1\nmin_dt_ratio = 1.0"))
    out = tmp_path / "partial.h5"
    assert main(["run", str(path), "-o", str(out), "-q"]) == 1
    err = capsys.readouterr().err
    assert "rodfmu: error: Newton failed" in err and str(out) in err
    with h5py.File(out, "r") as fh:
        assert fh["results/t"][:].tolist() == [0.0]


BAD = [  # (id, file text, text the error must contain: the key)
    ("unknown key", TINY + "typo = 1\n", "perturbation.typo"),
    ("unknown section", TINY + "[solver]\ndt = 1\n", "'solver'"),
    ("wrong type", TINY + '[rod]\nEI = "stiff"\n', "rod.EI"),
    ("table for a number", TINY + "[rod.EI]\nx = 1\n", "rod.EI"),
    ("negative stiffness", TINY + "[rod]\nEI = -1.0\n", "rod.EI must be > 0"),
    ("N below 4", TINY.replace("N = 8", "N = 3"), "numerics.N"),
    ("slack >= 1", 'ends = "FF"\n[base_state]\nslack = 1.0\n', "base_state.slack"),
    ("slack as a string", 'ends = "FF"\n[base_state]\nslack = "0.3"\n', "base_state.slack"),
    ("base_state unknown key", 'ends = "FF"\n[base_state]\nslak = 0.3\n', "base_state.slak"),
    ("base_state without slack", 'ends = "FF"\n[base_state]\n', "base_state.slack"),
    ("base_state not a table", 'ends = "FF"\nbase_state = 0.3\n', "[base_state]"),
    ("base_state of a cantilever", TINY + "[base_state]\nslack = 0.3\n",
     "base_state.slack needs ends 'FF'"),
    ("malformed TOML", "[rod\nEI = 1\n", "invalid TOML"),
]


@pytest.mark.parametrize("command", ["run", "validate"])
@pytest.mark.parametrize("text, key", [pytest.param(t, k, id=i) for i, t, k in BAD])
def test_bad_scene_file(tmp_path, capsys, command, text, key):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    assert main([command, str(path)]) == 2
    line = _error_line(capsys)
    assert key in line and str(path) in line


@pytest.mark.parametrize("command", ["run", "validate"])
def test_missing_scene_file(tmp_path, capsys, command):
    assert main([command, str(tmp_path / "nope.toml")]) == 2
    assert "cannot read" in _error_line(capsys)


def test_bad_t_end(tiny, capsys):
    assert main(["run", str(tiny), "--t-end", "-1"]) == 2
    assert "t_end must be >= 0" in _error_line(capsys)


# --- base states: the CLI's wiring, with a stand-in module -------------------------------------
class FakeBaseStates:
    """Stand-in for rodfmu.base_state: records calls, returns a fixed state."""

    def __init__(self, N):
        self.calls, self.rows = [], []
        self.state = np.zeros((N + 1, 12))
        self.state[:, 1] = 0.25          # some curvature κ2 [1/m], recognisable in the output
        self.module = types.ModuleType("rodfmu.base_state")
        self.module.base_state = self.base_state

    def base_state(self, ends, slack, rod=None, N=64, compatibility="box"):
        self.calls.append((ends, slack, rod, N))
        self.rows.append(compatibility)
        if slack > 0.7:
            raise ValueError(f"slack must be in (0, 0.7], got {slack!r}")
        loads = {"F0": np.array([0.0, 0.0, -20.0]), "M0": np.zeros(3),
                 "FL": np.array([0.0, 0.0, 20.0]), "ML": np.zeros(3)}
        return types.SimpleNamespace(state=self.state, end_loads=loads, branch="planar",
                                     slack=slack, stability={"min_eigenvalue": 1.5})


@pytest.fixture
def fake_base(monkeypatch):
    fake = FakeBaseStates(N=8)
    monkeypatch.setitem(sys.modules, "rodfmu.base_state", fake.module)
    return fake


def test_run_starts_from_the_base_state(tmp_path, fake_base):
    path = tmp_path / "ff.toml"
    path.write_text('ends = "FF"\nt_end = 0.0\n[rod]\nA = 1.0\n[numerics]\nN = 8\n'
                    "[base_state]\nslack = 0.3\n")
    out = tmp_path / "ff.h5"
    assert main(["run", str(path), "-o", str(out), "-q"]) == 0
    assert fake_base.calls == [("FF", 0.3, Rod(A=1.0), 8)]
    with h5py.File(out, "r") as fh:
        np.testing.assert_array_equal(fh["state"][:], fake_base.state)
        np.testing.assert_array_equal(fh["rates"][:], 0.0)   # at rest


@pytest.mark.parametrize("compatibility, rows", [("box", "box"), ("geometric", "box"),
                                                 ("conjugate", "conjugate")])
def test_run_asks_for_the_base_state_of_the_scenes_rows(tmp_path, fake_base, compatibility,
                                                        rows):
    path = tmp_path / "ff.toml"
    path.write_text(f'ends = "FF"\nt_end = 0.0\n[numerics]\nN = 8\ncompatibility = '
                    f'"{compatibility}"\n[base_state]\nslack = 0.3\n')
    assert main(["run", str(path), "-o", str(tmp_path / "ff.h5"), "-q"]) == 0
    assert fake_base.rows == [rows]
    assert main(["base-state", "--ends", "FF", "--slack", "0.3", "--N", "8",
                 "--compatibility", rows]) == 0
    assert fake_base.rows == [rows, rows]


def test_run_base_state_error_is_one_line(tmp_path, fake_base, capsys):
    path = tmp_path / "ff.toml"
    path.write_text('ends = "PF"\n[numerics]\nN = 8\n[base_state]\nslack = 0.9\n')
    assert main(["run", str(path)]) == 2
    assert "base_state.slack must be in [0.0001, 0.7]" in _error_line(capsys)
    assert fake_base.calls == []        # the one slack rule refuses it before any work


def test_base_state_command(fake_base, capsys):
    assert main(["base-state", "--ends", "PF", "--slack", "0.5", "--A", "1.2", "--N", "8"]) == 0
    assert fake_base.calls == [("PF", 0.5, Rod(A=1.2), 8)]
    out = capsys.readouterr().out
    assert "branch      planar" in out
    # P = -F0_z = 20 N; P L^2/EI with Table 1's L = 8 m, EI = 29.231 N m^2
    assert f"P L^2/EI = {20.0 * 64 / 29.231:.6g}" in out
    assert re.search(r"^FL \[N\]\s+0\s+0\s+20$", out, re.M)
    assert "min_eigenvalue = 1.5" in out


@pytest.mark.parametrize("argv, key", [
    (["--slack", "1.5"], "--slack"),
    (["--slack", "0"], "--slack"),
    (["--slack", "nan"], "--slack"),
    (["--slack", "0.3", "--A", "-1"], "rod.A must be > 0"),
])
def test_base_state_command_bad_input(fake_base, capsys, argv, key):
    assert main(["base-state", "--ends", "FF", *argv]) == 2
    assert key in _error_line(capsys)
    assert fake_base.calls == []


def test_run_with_the_real_base_state_module(tmp_path, monkeypatch):
    # The stand-in above must match the real signature: run once through the real module.
    from rodfmu import base_state as module
    monkeypatch.setenv("RODFMU_CACHE_DIR", str(tmp_path / "cache"))
    path = tmp_path / "pf.toml"
    path.write_text('ends = "PF"\nt_end = 0.0\n[numerics]\nN = 8\n[base_state]\nslack = 0.2\n')
    out = tmp_path / "pf.h5"
    assert main(["run", str(path), "-o", str(out), "-q"]) == 0
    expected = module.base_state("PF", 0.2, rod=Rod(), N=8).state
    with h5py.File(out, "r") as fh:
        np.testing.assert_array_equal(fh["state"][:], expected)


def test_a_conjugate_scene_starts_from_its_own_equilibrium(tmp_path, monkeypatch):
    # Oracle: a base state with no load and no kick stays at rest. The box rows' equilibrium
    # is off the conjugate rows' by O(ds^2) and would start to move (|v| ~ 3e-3 m/s at N = 16).
    monkeypatch.setenv("RODFMU_CACHE_DIR", str(tmp_path / "cache"))
    path = tmp_path / "ff.toml"
    path.write_text('ends = "FF"\nt_end = 0.2\n[numerics]\nN = 8\ncompatibility = '
                    '"conjugate"\n[base_state]\nslack = 0.2\n')
    out = tmp_path / "ff.h5"
    assert main(["run", str(path), "-o", str(out), "-q"]) == 0
    with h5py.File(out, "r") as fh:
        E_kin, E_bend = fh["results/E_kin"][:], fh["results/E_bend"][:]
    assert E_kin.max() <= 1e-20 * E_bend[0]


# --- sweep: delegated to rodfmu.sweep ----------------------------------------------------------
@pytest.fixture
def fake_sweep(monkeypatch):
    """rodfmu.sweep.run_sweep_file replaced by a stand-in that records its arguments."""
    calls = []

    def run_sweep_file(path, scheduler=None, out=None, **options):
        calls.append((path, scheduler, out, options))
        if "bad" in str(path):
            raise ValueError("sweep.values must be a list, got 3")
        failed = [(1, "SolverError: ...")] if "failing" in str(path) else []
        return SweepReport(path=Path("sweep.h5"), n_points=2, computed=[0, 1], skipped=0,
                           failed=failed, failed_in_file=failed)

    monkeypatch.setattr("rodfmu.sweep.run_sweep_file", run_sweep_file)
    return calls


def test_sweep_delegates(tmp_path, fake_sweep, capsys):
    path = tmp_path / "sweep.toml"
    path.write_text("")
    assert main(["sweep", str(path), "--scheduler", "tcp://127.0.0.1:8786"]) == 0
    assert fake_sweep == [(str(path), "tcp://127.0.0.1:8786", None,
                           {"n_workers": None, "retry_failed": False, "timeout": None,
                            "progress": True})]
    assert "sweep.h5" in capsys.readouterr().out


def test_sweep_with_failed_points_exits_one(tmp_path, fake_sweep, capsys):
    path = tmp_path / "failing.toml"
    path.write_text("")
    assert main(["sweep", str(path)]) == 1
    captured = capsys.readouterr()
    assert "1 failed" in captured.out and "point 1 failed" in captured.err


def test_sweep_bad_file(tmp_path, fake_sweep, capsys):
    path = tmp_path / "bad.toml"
    path.write_text("")
    assert main(["sweep", str(path)]) == 2
    assert "sweep.values" in _error_line(capsys)
    assert main(["sweep", str(tmp_path / "missing.toml")]) == 2
    assert "cannot read" in _error_line(capsys)


def test_sweep_options_reach_run_sweep_file(tmp_path, fake_sweep):
    path = tmp_path / "sweep.toml"
    path.write_text("")
    assert main(["sweep", str(path), "--out", "o.h5", "--workers", "3", "--retry-failed",
                 "--timeout", "60", "--no-progress"]) == 0
    assert fake_sweep == [(str(path), None, "o.h5", {"n_workers": 3, "retry_failed": True,
                                                     "timeout": 60.0, "progress": False})]


def test_python_m_rodfmu_is_the_cli():
    """``python -m rodfmu ARGS`` is ``rodfmu ARGS`` (rodfmu/__main__.py); the sweep module
    has no command line of its own (it does not import the CLI)."""
    import rodfmu.sweep
    proc = subprocess.run([sys.executable, "-m", "rodfmu", "--version"], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0 and proc.stdout.strip() == f"rodfmu {rodfmu.__version__}"
    assert not hasattr(rodfmu.sweep, "main")


# --- validate, schema, docs and examples -------------------------------------------------------
def _validated(path, capsys):
    """The scene `rodfmu validate` prints, read back."""
    assert main(["validate", str(path)]) == 0
    data = tomllib.loads(capsys.readouterr().out)
    return data.pop("base_state", None), Scene.from_dict(data)


def test_validate_prints_a_complete_equal_scene(tiny, capsys):
    base, scene = _validated(tiny, capsys)
    assert base is None
    assert scene == Scene.from_toml(tiny)


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_example_validates_round_trip(path, capsys):
    base, scene = _validated(path, capsys)
    data = tomllib.loads(path.read_text())
    assert base == data.get("base_state")
    data.pop("base_state", None)
    assert scene == Scene.from_dict(data)


def test_the_paper_scenes_have_examples():
    assert [p.name for p in EXAMPLES] == ["cf_beck.toml", "ff_flapping.toml", "ff_twisted.toml",
                                         "pf_flapping.toml"]


def _key_units(text):
    """{key: unit} from lines `key = value  # [unit] ...`, keys prefixed by their [section]."""
    section, found = "", {}
    for line in text.splitlines():
        if m := re.match(r"\[(\w+)\]", line):
            section = m[1] + "."
        elif m := re.match(r"(\w+)\s*=.*#\s*\[([^\]]*)\]", line):
            found[section + m[1]] = m[2]
    return found


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_example_lists_every_key_with_its_unit(path):
    units = {r.key: r.unit for r in scene_schema()}
    found = _key_units(path.read_text())
    expected = set(units) - {"start.kind", "end.kind"}   # given by `ends`
    if "base_state.slack" not in found:
        expected.discard("base_state.slack")              # optional: straight rod
    assert set(found) == expected
    assert found == {k: units[k] for k in found}


def test_schema_defaults_are_the_real_defaults():
    # Every documented key with its documented default is accepted and gives Scene().
    data: dict = {}
    for row in scene_schema():
        if row.key in ("ends", "base_state.slack"):
            continue
        *section, name = row.key.split(".")
        target = data.setdefault(section[0], {}) if section else data
        target[name] = tomllib.loads(f"x = {row.default}")["x"]
    assert Scene.from_dict(data) == Scene()


def test_every_key_has_a_description():
    assert {r.key for r in scene_schema()} == set(FIELD_HELP)


def test_docs_table_is_the_generated_schema():
    text = (ROOT / "docs" / "scenes.md").read_text()
    block = text.split("<!-- schema:begin -->\n")[1].split("<!-- schema:end -->")[0]
    assert block == schema_markdown(), "regenerate the table of docs/scenes.md: rodfmu schema"


def test_schema_command(capsys):
    assert main(["schema"]) == 0
    assert capsys.readouterr().out == schema_markdown()


@pytest.mark.parametrize("command", ["run", "validate", "base-state", "sweep", "schema"])
def test_help_has_worked_examples(capsys, command):
    with pytest.raises(SystemExit) as info:
        main([command, "--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert "examples:" in out and f"rodfmu {command}" in out


def test_usage_error_exits_2(capsys):
    with pytest.raises(SystemExit) as info:
        main(["base-state", "--ends", "CF", "--slack", "0.3"])
    assert info.value.code == 2


def test_exit_status_of_a_real_process(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[rod]\nEI = -1.0\n")
    proc = subprocess.run([sys.executable, "-m", "rodfmu.cli", "validate", str(path)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        f"rodfmu: error: {path}: rod.EI must be > 0 [N m^2], got -1.0"]


@pytest.mark.parametrize("module", ["rodfmu.orbits.commands", "rodfmu.viz.commands",
                                    "rodfmu.sweep"])
def test_subcommand_modules_do_not_import_the_cli(module):
    """The CLI imports its subcommand modules, never the other way round (CliError lives in
    rodfmu.errors): a fresh interpreter importing one of them has no rodfmu.cli."""
    code = f"import sys, {module}; print('rodfmu.cli' in sys.modules)"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "False"


# --- --set, example, the names in --help ----------------------------------------------------------
@pytest.mark.parametrize("assignment, section, name, value", [
    ("numerics.N=48", "numerics", "N", 48),
    ("loads.F=20", "loads", "F", 20.0),
    ("fluid.drag=linear", "fluid", "drag", "linear"),             # a bare word is a string
    ('fluid.drag="none"', "fluid", "drag", "none"),
    ("outputs.shape=true", "outputs", "shape", True),
    ("t_end=0.02", None, "t_end", 0.02),
])
def test_set_overrides_one_key_of_the_file(tiny, capsys, assignment, section, name, value):
    assert main(["validate", str(tiny), "--set", assignment]) == 0
    scene = Scene.from_dict(tomllib.loads(capsys.readouterr().out))
    assert getattr(getattr(scene, section) if section else scene, name) == value


def test_set_is_repeatable_and_reaches_the_run(tiny, tmp_path, capsys):
    out = tmp_path / "o.h5"
    assert main(["run", str(tiny), "-q", "-o", str(out), "--set", "numerics.N=6",
                 "--set", "t_end=0.03"]) == 0
    with h5py.File(out) as fh:
        assert fh["state"].shape[0] == 7                      # N + 1 nodes
        assert fh.attrs["t"] == pytest.approx(0.03)


@pytest.mark.parametrize("assignment, named", [
    ("numerics.Q=1", "--set numerics.Q: [numerics] has no field 'Q'"),
    ("bogus.x=1", "--set bogus.x: a key must be 'section.field'"),
    ("numerics.N=abc", "numerics.N must be an integer"),
    ("numerics.N=2", "numerics.N must be an integer in [4, 100000]"),
    ("loads.F", "give KEY=VALUE"),
])
def test_set_errors_name_the_key(tiny, capsys, assignment, named):
    assert main(["validate", str(tiny), "--set", assignment]) == 2
    assert named in _error_line(capsys)


def test_example_writes_every_shipped_scene(tmp_path, monkeypatch, capsys):
    from rodfmu.scenes import example_names
    monkeypatch.chdir(tmp_path)
    for name in example_names():
        assert main(["example", name]) == 0
        assert (tmp_path / f"{name}.toml").read_bytes() == (ROOT / "rodfmu" / "scenes" /
                                                            f"{name}.toml").read_bytes()
    capsys.readouterr()
    assert main(["example", "cf_beck"]) == 2                  # an existing file is kept
    assert "--force" in _error_line(capsys)
    assert main(["example", "nope"]) == 2
    assert "one of cf_beck, ff_flapping" in _error_line(capsys)


def _help_texts():
    import argparse
    from rodfmu.cli import build_parser
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return [parser.format_help()] + [p.format_help() for p in sub.choices.values()]


def test_every_scene_named_in_help_is_shipped():
    """`rodfmu --help` and each command's help name example scenes: each must exist, either as
    `rodfmu example NAME` or as NAME.toml of a shipped example (placeholders aside)."""
    from rodfmu.scenes import example_names
    names = set(example_names())
    text = "\n".join(_help_texts())
    cited = set(re.findall(r"rodfmu example (\w+)", text)) - {"--list"}
    cited |= set(re.findall(r"rodfmu (?:run|validate) (\w+)\.toml", text))
    placeholders = {"scene", "my"}
    assert cited - placeholders <= names and cited & names
