"""Test-session settings.

The suite's linear algebra is on small matrices (dense eigenproblems of a few hundred
unknowns, banded solves): BLAS threads cost more in start-up and contention than they
gain there, by up to 10× on a loaded 2-core machine (measured with tests/test_onset.py).
One thread per process, set before numpy is imported; a user's explicit setting wins.
"""
import os
import tempfile

import pytest

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")


@pytest.fixture(scope="session", autouse=True)
def temporary_files_under_pytests_folder(tmp_path_factory):
    """$TMPDIR for the session (and every process it starts) under pytest's own folder,
    which pytest prunes to the last three sessions. fmpy's extract() leaves its folder
    behind, and an FMU that carries its runtime unzips to about 300 MB: in /tmp each
    session left a few of them for good."""
    folder = tmp_path_factory.mktemp("tmp")
    before = os.environ.get("TMPDIR")
    os.environ["TMPDIR"] = str(folder)
    tempfile.tempdir = None                 # gettempdir() reads TMPDIR again
    yield folder
    if before is None:
        os.environ.pop("TMPDIR", None)
    else:
        os.environ["TMPDIR"] = before
    tempfile.tempdir = None


@pytest.fixture
def replay():
    """``replay(sim)``: 20 steps, get_state, 30 steps, set_state, the same 30 steps again.
    Returns (the state after the first 30, the state after the replay), both (N+1, 12)."""
    def run(sim, before=20, after=30):
        for _ in range(before):
            sim.step()
        snap = sim.get_state()
        for _ in range(after):
            sim.step()
        first = sim.y.copy()
        sim.set_state(snap)
        for _ in range(after):
            sim.step()
        return first, sim.y.copy()
    return run
