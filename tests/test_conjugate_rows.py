"""Conjugate rows (docs/supports.md, "Conjugate rows"): the NumPy model of
benchmarks/conjugate_rows.py, checked against the two laws it is built to keep at once.

Oracles, both independent of the rows' algebra: (1) the power balance dE/dt = [f·v + Bκ·ω]₀ᴸ
for one instant of the semi-discrete dynamics (a state and rates that satisfy every row), with
E = Σ ds (½ m|v̄|² + ½ ω̄·J ω̄ + ½ k̃·B k̃); (2) the far end's motion, the complex-step
derivative of the Cayley rebuild along k̃̇, equals its nodal velocities (so a far end held at
v = ω = 0 keeps its pose). The box rows satisfy (1) and not (2), the geometric rows (2) and not
(1): the checks tell the three apart. Then a short run (the θ-method, θ = 1/2 + 5 dt/s) of a
clamped–clamped rod released from a 3D shape: the energy identity, with the θ-method's exactly
known loss, holds to Newton's tolerance, and the far pose moves only by the time integrator's
error (order 2 in dt at N = 24; at N = 12 the fast mode of f the cell law brings keeps it from
converging at that order, docs/supports.md).
"""
import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

_spec = importlib.util.spec_from_file_location(
    "conjugate_rows", Path(__file__).resolve().parents[1] / "benchmarks" / "conjugate_rows.py")
cr = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(cr)


@pytest.mark.parametrize("N", [8, 16, 32])
def test_conjugate_rows_keep_the_power_balance_and_the_far_pose_at_once(N):
    """Random motion (κ ~ 0.2 1/m, f ~ 10 N): conjugate rows, power defect below 1e-12 of the
    power's parts (measured about 1e-16 with these seeds) and far-pose rate defect below
    1e-12 (measured 2e-15);
    the box rows' pose-rate defect and the geometric rows' power defect are above 1e-5
    (measured 7e-3 … 3e-2 and 4e-4 … 5e-3)."""
    rng = np.random.default_rng(N)
    rod = cr.Rod(N)
    found = {}
    for variant in ("box", "geometric", "conjugate"):
        y, kt, u, vr, wr = cr.random_motion(variant, rod, rng, scale=0.2)
        yb = 0.5 * (y[1:] + y[:-1])
        size = rod.ds * np.sum(np.abs(rod.m * np.sum(yb[:, 3:6] * vr, axis=1))
                               + np.abs(np.sum(yb[:, 6:9] * rod.J * wr, axis=1))
                               + np.abs(np.sum(rod.B * kt * u, axis=1)))
        found[variant] = (abs(cr.power_defect(variant, rod, y, kt, u, vr, wr)) / size,
                          cr.pose_rate_defect(rod, y, kt, u))
    assert found["conjugate"][0] < 1e-12 and found["conjugate"][1] < 1e-12
    assert found["box"][0] < 1e-12 and found["box"][1] > 1e-5
    assert found["geometric"][1] < 1e-12 and found["geometric"][0] > 1e-5


def test_the_cell_law_is_the_identity_at_first_order_and_its_strain_converges_as_ds2():
    """k̃ − κ̄ is O(ds²): for a fixed cell state (κ̄, f̄), halving ds divides it by 4 (observed
    order within 0.1 of 2 from N = 16 on; measured 2.07, 2.02, 2.00; 2.25 from N = 8 to 16)."""
    kb = np.array([[0.3, -0.2, 0.25]])
    fb = np.array([[4.0, -3.0, -20.0]])
    diffs = []
    for N in (16, 32, 64, 128):
        diffs.append(np.abs(cr.cell_strain(kb, fb, cr.Rod(N)) - kb).max())
    orders = [math.log2(a / b) for a, b in zip(diffs, diffs[1:])]
    assert all(abs(p - 2.0) < 0.1 for p in orders), orders


def test_theta_run_keeps_the_energy_identity_exactly_and_the_pose_at_order_two_in_dt():
    """Clamped–clamped rod (N = 24) released from rest in a 3D shape, 0.3 s, far end held by
    its velocity rows alone, the θ-method with θ = 1/2 + 5 dt/s: E − E0 + D (D the θ-method's
    own loss, exactly known for an energy quadratic in v̄, ω̄, k̃) below 1e-9 J (measured
    ≤ 1e-13; E0 = 12.8 J, D ≈ 0.01–0.04 J) at dt = 0.02 and 0.01 s, and the largest far-pose
    error (measured 1.1e-4, 2.5e-5) falls with dt at an observed order within 0.3 of 2
    (measured 2.09)."""
    errs = []
    for dt in (0.02, 0.01):
        e, pose, _, _ = cr.run("conjugate", 24, dt, 0.3, "CC")
        assert e < 1e-9
        errs.append(pose)
    assert abs(math.log2(errs[0] / errs[1]) - 2.0) < 0.3, errs
