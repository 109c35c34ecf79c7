"""Test-session settings.

The suite's linear algebra is on small matrices (dense eigenproblems of a few hundred
unknowns, banded solves): BLAS threads cost more in start-up and contention than they
gain there, by up to 10× on a loaded 2-core machine (measured with tests/test_onset.py).
One thread per process, set before numpy is imported; a user's explicit setting wins.
"""
import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
