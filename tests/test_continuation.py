"""Pseudo-arclength continuation (rodfmu.continuation) on problems with closed-form branches.

Oracles: the fold of z² + p = 0 at (0, 0), the branch point of the pitchfork z (p − z²) = 0 at
p = 0, the circle z² + p² = 1 (two folds at p = ±1, z = 0, and the start reached again after
an arclength 2π), and where an event function of a known branch changes sign.
"""
import math

import numpy as np
import pytest

from rodfmu.continuation import Branch, ContinuationPoint, continue_branch


def _fold_problem():
    residual = lambda z, p: np.array([z[0] ** 2 + p])
    jacobian = lambda z, p: np.array([[2.0 * z[0], 1.0]])
    return residual, jacobian


def test_fold_is_passed_located_and_the_branch_comes_back():
    residual, jacobian = _fold_problem()
    br = continue_branch(residual, jacobian, np.array([-1.2]), -1.0, p_end=-1.0, ds=0.1,
                         ds_min=1e-6, ds_max=0.2)
    assert isinstance(br, Branch) and isinstance(br.points[0], ContinuationPoint)
    assert br.stopped == "reached p_end"
    assert br.points[0].z[0] == pytest.approx(-1.0, abs=1e-10)      # corrected at fixed p0
    assert br.points[-1].p == -1.0                                   # landed exactly
    assert br.points[-1].z[0] == pytest.approx(1.0, abs=1e-10)      # on the other side
    folds = [e for e in br.events if e["kind"] == "fold"]
    assert len(folds) == 1
    # at the located fold the tangent's p-component vanishes: z = 0 to the Newton tolerance
    assert abs(folds[0]["z"][0]) < 1e-8 and abs(folds[0]["p"]) < 1e-10
    assert br.points[folds[0]["index"]].z[0] < 0.0 < br.points[folds[0]["index"] + 1].z[0]
    assert np.all(np.diff(br.p()[:folds[0]["index"] + 1]) > 0)      # p rose to the fold ...
    assert np.all(np.diff(br.p()[folds[0]["index"] + 1:]) < 0)      # ... and fell after it


def test_a_matrix_free_jacobian_passes_and_locates_the_fold_as_the_dense_one():
    """The same fold problem, in 3 unknowns (two decoupled linear rows), with the Jacobian
    given only as a LinearOperator: GMRES solves the bordered systems."""
    from scipy.sparse.linalg import LinearOperator
    residual = lambda z, p: np.array([z[0] ** 2 + p, 2.0 * z[1] - z[0], z[2] + 3.0 * p])
    dense = lambda z, p: np.array([[2.0 * z[0], 0.0, 0.0, 1.0], [-1.0, 2.0, 0.0, 0.0],
                                   [0.0, 0.0, 1.0, 3.0]])
    operator = lambda z, p: LinearOperator((3, 4), matvec=lambda v: dense(z, p) @ v)
    runs = [continue_branch(residual, jac, np.array([-1.2, 0.0, 0.0]), -1.0, p_end=-1.0,
                            ds=0.1, ds_min=1e-6, ds_max=0.2) for jac in (dense, operator)]
    for br in runs:
        assert br.stopped == "reached p_end" and br.points[-1].z[0] == pytest.approx(1.0, abs=1e-9)
        folds = [e for e in br.events if e["kind"] == "fold"]
        assert len(folds) == 1 and abs(folds[0]["z"][0]) < 1e-7 and abs(folds[0]["p"]) < 1e-9
    assert np.allclose(runs[0].p(), runs[1].p(), rtol=0, atol=1e-9)


def test_branch_point_of_the_pitchfork_is_found_by_an_event():
    residual = lambda z, p: np.array([z[0] * (p - z[0] ** 2)])
    jacobian = lambda z, p: np.array([[p - 3.0 * z[0] ** 2, z[0]]])
    det = lambda pt: pt.p - 3.0 * pt.z[0] ** 2          # ∂G/∂z: zero at the branch point
    br = continue_branch(residual, jacobian, np.array([0.0]), -1.0, p_end=1.0, ds=0.13,
                         ds_min=1e-6, ds_max=0.3, monitor=lambda z, p: {"z2": z[0] ** 2},
                         events={"branch point": det})
    assert br.stopped == "reached p_end" and br.points[-1].p == 1.0
    assert np.all(br.values("z2") == 0.0)                 # stayed on the trivial branch
    hits = [e for e in br.events if e["kind"] == "branch point"]
    assert len(hits) == 1 and abs(hits[0]["p"]) < 1e-10
    assert hits[0]["data"] == {"z2": 0.0}


def test_circle_is_followed_all_the_way_around():
    residual = lambda z, p: np.array([z[0] ** 2 + p ** 2 - 1.0])
    jacobian = lambda z, p: np.array([[2.0 * z[0], 2.0 * p]])
    ds = 0.05
    n = int(2.0 * math.pi / ds) + 3                     # a little more than one revolution
    br = continue_branch(residual, jacobian, np.array([1.0]), 0.0, p_end=2.0, ds=ds,
                         ds_min=ds, ds_max=ds, max_points=n,
                         events={"z = 0.3": lambda pt: pt.z[0] - 0.3})
    assert br.stopped == "max_points"
    z, p = np.array([pt.z[0] for pt in br.points]), br.p()
    assert np.abs(z ** 2 + p ** 2 - 1.0).max() < 1e-10
    angle = np.unwrap(np.arctan2(p, z))
    assert angle[-1] > 2.0 * math.pi                   # once around, counter-clockwise
    assert np.all(np.diff(angle) > 0)
    folds = [e for e in br.events if e["kind"] == "fold"]
    assert [round(e["p"], 9) for e in folds] == [1.0, -1.0]
    assert all(abs(e["z"][0]) < 1e-8 for e in folds)
    crossings = [e for e in br.events if e["kind"] == "z = 0.3"]
    assert len(crossings) == 2                            # at p = +√0.91, then −√0.91
    assert [e["p"] for e in crossings] == pytest.approx([math.sqrt(0.91), -math.sqrt(0.91)],
                                                          abs=1e-10)


def test_step_is_halved_where_newton_fails_and_the_run_stops_below_ds_min():
    def residual(z, p):                     # no solution past p = 0.5: Newton cannot converge
        return np.array([z[0] - p]) if p < 0.5 else np.array([np.nan])
    jacobian = lambda z, p: np.array([[1.0, -1.0]])
    br = continue_branch(residual, jacobian, np.array([0.0]), 0.0, p_end=1.0, ds=0.1,
                         ds_min=1e-4, ds_max=0.1)
    assert br.stopped.startswith("step too small")
    assert 0.5 - 1e-4 < br.points[-1].p < 0.5


def test_uncorrectable_start_is_reported():
    residual = lambda z, p: np.array([z[0] ** 2 + 1.0])      # no real root
    jacobian = lambda z, p: np.array([[2.0 * z[0], 0.0]])
    br = continue_branch(residual, jacobian, np.array([0.3]), 0.0, p_end=1.0, ds=0.1,
                         ds_min=1e-4, ds_max=0.1)
    assert br.stopped.startswith("newton failed") and br.points == []
