"""The install as a user gets it: a lean plain install, optional imports that name their
extra, the package data that the CLI promises, the version."""
import importlib.metadata as md
import re
import sys
from pathlib import Path

import pytest

import rodfmu
from rodfmu.extras import EXTRAS, MissingExtra, require

ROOT = Path(__file__).resolve().parents[1]

# what the plain install may pull in: the solver, base states, plots, HDF5, progress bars
PLAIN = {"numpy", "numba", "scipy", "h5py", "matplotlib", "tqdm", "tomli"}


def _requirements():
    """(name, extra or None) of every requirement of the installed rodfmu."""
    out = []
    for req in md.requires("rodfmu") or []:
        name = re.match(r"[A-Za-z0-9_.-]+", req).group(0).lower()
        extra = re.search(r"extra\s*==\s*['\"]([^'\"]+)", req)
        out.append((name, extra.group(1) if extra else None))
    return out


def test_plain_install_is_lean():
    plain = {name for name, extra in _requirements() if extra is None}
    assert plain == PLAIN


def test_every_optional_module_belongs_to_a_declared_extra():
    declared = {(name, extra) for name, extra in _requirements() if extra}
    for module, (extra, distribution) in EXTRAS.items():
        base = re.match(r"[A-Za-z0-9_.-]+", distribution).group(0).lower()
        assert (base, extra) in declared, (module, extra)


def test_test_extra_brings_the_fmu_extra():
    assert ("rodfmu", "test") in _requirements()
    test_req = [r for r in md.requires("rodfmu") if r.startswith("rodfmu")]
    assert any("fmu" in r and "sweeps" in r for r in test_req)


@pytest.mark.parametrize("module", sorted(EXTRAS))
def test_a_missing_optional_package_names_its_extra(module, monkeypatch):
    monkeypatch.setitem(sys.modules, module, None)         # `import module` now fails
    with pytest.raises(MissingExtra) as err:
        require(module, "this feature")
    extra = EXTRAS[module][0]
    assert err.value.extra == extra
    assert f"pip install 'rodfmu[{extra}]'" in str(err.value)
    assert isinstance(err.value, ModuleNotFoundError)       # what callers catch today


def test_cli_reports_a_missing_extra_in_one_line(tmp_path, monkeypatch, capsys):
    from rodfmu.cli import main
    monkeypatch.setitem(sys.modules, "distributed", None)
    sweep = tmp_path / "s.toml"
    sweep.write_text('[scene]\nends = "CF"\nt_end = 0.01\n[grid]\n"loads.F" = [1.0]\n')
    monkeypatch.chdir(tmp_path)
    assert main(["sweep", str(sweep), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["rodfmu: error: a sweep (dask.distributed) needs the optional package "
                   "dask[distributed]: pip install 'rodfmu[sweeps]'"]


def test_version_is_one_number():
    assert md.version("rodfmu") == rodfmu.__version__
    assert re.fullmatch(r"\d+\.\d+\.\d+([ab]\d+|rc\d+|\.dev\d+)?", rodfmu.__version__)
    changelog = (ROOT / "CHANGELOG.md").read_text()
    assert f"## {rodfmu.__version__}" in changelog


def test_package_data_is_declared():
    """py.typed and the example scenes are in the package folder and in package-data, so a
    wheel carries them (``rodfmu example`` reads them through importlib.resources)."""
    from rodfmu.scenes import example_names
    assert (ROOT / "rodfmu" / "py.typed").is_file()
    assert example_names() == sorted(p.stem for p in (ROOT / "rodfmu" / "scenes").glob("*.toml"))
    text = (ROOT / "pyproject.toml").read_text()
    assert '"py.typed"' in text and '"scenes/*.toml"' in text
