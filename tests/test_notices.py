"""No silent wait: numba's first compilation and an uncached base state announce themselves
on stderr (or a host's sink), once, with what happens and how long it usually takes."""
import sys

import numpy as np
import pytest

from rodfmu import Numerics, Scene, Simulation, notices
from rodfmu.base_state import base_state


@pytest.fixture(autouse=True)
def fresh_notices(monkeypatch):
    monkeypatch.setattr(notices, "_said", set())
    monkeypatch.setattr(notices, "_sink", None)


def test_kernels_compiled_reads_numba_index_files(tmp_path):
    assert not notices.kernels_compiled([tmp_path])
    tag = f"py{sys.version_info.major}{sys.version_info.minor}"
    (tmp_path / "x" / "y").mkdir(parents=True)                   # NUMBA_CACHE_DIR nests
    (tmp_path / "x" / "y" / "discretization.assemble-120.py20.nbi").write_text("")
    assert not notices.kernels_compiled([tmp_path])            # another Python's kernels
    (tmp_path / "x" / "y" / f"discretization.assemble-120.{tag}.nbi").write_text("")
    assert notices.kernels_compiled([tmp_path])


def test_numba_cache_dir_is_where_the_kernels_are_looked_for(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    assert notices._kernel_folders() == [tmp_path]
    assert not notices.kernels_compiled()


def _cantilever():
    return Scene.with_ends("CF", numerics=Numerics(N=4, dt=1e-3), t_end=1e-3)


@pytest.mark.parametrize("cold", [True, False])
def test_a_cold_kernel_cache_is_announced_once(monkeypatch, capsys, cold):
    monkeypatch.setattr(notices, "kernels_compiled", lambda folders=None: not cold)
    Simulation(_cantilever())
    Simulation(_cantilever())
    err = capsys.readouterr().err
    assert err.count("compiling the numerical kernels") == (1 if cold else 0)
    if cold:
        assert "usually 25-60 s" in err and err.startswith("rodfmu: ")


def test_an_uncached_base_state_is_announced_and_a_cached_one_is_not(tmp_path, capsys):
    lines = []
    notices.set_sink(lines.append)              # a host's logger (the FMU) gets the lines
    first = base_state("FF", 0.3, N=8, cache=tmp_path)
    assert any("computing the base state FF, slack 0.3" in x and str(tmp_path) in x
               for x in lines)
    lines.clear()
    again = base_state("FF", 0.3, N=8, cache=tmp_path)
    assert not any("base state" in x for x in lines)
    assert np.array_equal(first.state, again.state)
    assert capsys.readouterr().err == ""        # all of it went to the sink
