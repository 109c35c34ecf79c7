"""Committed figures are what their scripts make now: the numbers a figure plots (stored in
its PNG by the script) are computed again here, at a few of its points, by the script's own
function. (What the numbers must be is tested elsewhere: the base states against the
elastica and a shooting solver in test_base_state.py.)"""
import importlib.util
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
IMG = ROOT / "docs" / "img"


def _script(name):
    spec = importlib.util.spec_from_file_location(name, ROOT / "examples" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def fig1iv():
    figures = _script("base_state_figures")
    return figures, figures.figure_data(IMG / "fig1iv_end_load.png")


def test_fig1iv_is_current(fig1iv):
    """Three points of the committed Fig. 1(iv) (a planar one, the fold's neighbourhood and a
    twisted one of each branch) equal the script's end loads now."""
    figures, data = fig1iv
    assert np.allclose(data["slack"], figures.SLACKS_1IV)
    pick = [0, 8, len(data["slack"]) - 1]
    slacks = [data["slack"][i] for i in pick]
    for ends in ("FF", "PF"):
        loads, branch = figures.end_loads(ends, slacks, data["N"])
        assert loads == pytest.approx([data[f"{ends}_load_N"][i] for i in pick], rel=1e-6)
        assert branch == [data[f"{ends}_branch"][i] for i in pick]
