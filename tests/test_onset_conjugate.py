"""The onset and fold solvers with the conjugate rows (rodfmu.onset, compatibility="conjugate").

Oracles, none of them the solver against itself: central finite differences of the static
residual (its Jacobian, the far pose rows' f columns included); the far velocity rows (the
pencil with the pose rows standing in for them must have their eigenvalues: the far pose is
an exact invariant of the conjugate rows, and a control shows that it is not of the box rows);
base_state's own static residual (a separate implementation of the support rows); the box rows'
onsets (the same limit: conjugate minus box falls at order 2 in ds); the docs' Richardson
values of the FF and PF folds (box rows, N = 32 and 48) and the literature's Beck and Leipholz
loads.
"""
import copy

import numpy as np
import pytest
import scipy.linalg

from rodfmu import Rod
from rodfmu.base_state import static_residual
from rodfmu.core import layout as lay
from rodfmu.errors import ParameterError
from rodfmu.onset import (_FAMILIES, _MASS, _STATIC, StaticProblem, branch_point, flapping_onset,
                          flutter_load, follower_branch, static_branch, _problem)

ROD = Rod()
T = ROD.time_scale
N_SMALL = 12
F_LOADED = 6.0          # N/m: about half the FF and PF folds at slack 0.3


@pytest.fixture(scope="module", params=["FF", "PF"])
def loaded(request):
    """(problem, z, F) at a loaded planar conjugate equilibrium, N = 12."""
    ends = request.param
    pt = follower_branch(ends, 0.3, [F_LOADED], ROD, N=N_SMALL, compatibility="conjugate")[-1]
    problem = _problem(ends, 0.3, ROD, N_SMALL, compatibility="conjugate")
    return problem, problem.unknowns(pt.state), pt.F


def _central_differences(problem, z, p, h=1e-6):
    """[∂G/∂z | ∂G/∂p] by central differences, each unknown stepped by h times its natural
    size (the scene's variable scales; p by h × 1 N/m)."""
    size = np.r_[np.tile(problem.var[_FAMILIES["planar"][0]], problem.N + 1), 1.0]
    J = np.empty((z.size, z.size + 1))
    for i in range(z.size + 1):
        step = h * size[i]
        if i < z.size:
            zp, zm = z.copy(), z.copy()
            zp[i] += step
            zm[i] -= step
            J[:, i] = (problem.residual(zp, p) - problem.residual(zm, p)) / (2.0 * step)
        else:
            J[:, i] = (problem.residual(z, p + step) - problem.residual(z, p - step)) / (2.0 * step)
    return J * size, size


def test_the_static_jacobian_is_the_residuals_derivative(loaded):
    problem, z, F = loaded
    J_fd, size = _central_differences(problem, z, F)
    J = problem.jacobian(z, F) * size
    # scaled rows and unknowns are O(1): central differences with h = 1e-6 err by about
    # h² |G'''| + ε |G| / h ≈ 1e-12 + 1e-10; 1e-6 of each row's largest entry leaves room for
    # third derivatives and cancelling terms four orders larger than that
    row_size = np.abs(J).max(axis=1, keepdims=True)
    err = np.abs(J - J_fd) / row_size
    assert err.max() < 1e-6, err.max()
    # the far pose rows have f columns (through K_f) and the test sees them: without them the
    # pose rows are off by far more than the bound
    n = problem.n
    pose = [i for i, r in enumerate(problem.rows["planar"]) if r >= n - 6
            and problem.kind is not None]
    fcols = [i for i, c in enumerate(problem.cols["planar"]) if c % lay.NVAR >= lay.FRC]
    assert pose
    no_f = J.copy()
    no_f[np.ix_(pose, fcols)] = 0.0
    assert (np.abs(no_f - J_fd) / row_size).max() > 100.0 * 1e-6


def _pencil(problem, z, p, family, rows, pose_rows):
    """Dense (A, B) of the linearisation with the far pose rows (as StaticProblem.pencil) or
    with the far velocity rows of the kernel (the support's pose rows not put in)."""
    q = copy.copy(problem)
    if not pose_rows:
        q.kind = None                  # _system then keeps the kernel's far end rows
    y, loads = q.state(z), q._loads(p)
    _, A = q._system(y, loads, rows, _STATIC, True)
    _, B = q._system(y, loads, rows, _MASS, True)
    B[:6] = 0.0
    B[-6:] = 0.0
    r, c = q.rows[family], q.cols[family]
    return A[np.ix_(r, c)], B[np.ix_(r, c)]


def _moving(A, B):
    lam = scipy.linalg.eig(A, -B, right=False)
    lam = lam[np.isfinite(lam) & (np.abs(lam) * T < 1e4)]
    return lam[np.abs(lam) * T > 1e-3]          # the pose modes and the neutral rotation out


def _mismatch(a, b):
    """Largest relative distance of an eigenvalue of a from the nearest of b, and back."""
    d = np.abs(a[:, None] - b[None, :]) / np.abs(a)[:, None]
    return max(d.min(axis=1).max(), d.min(axis=0).max())


@pytest.mark.parametrize("family", ["planar", "out_of_plane"])
def test_the_pose_rows_stand_in_for_the_far_velocity_rows(loaded, family):
    problem, z, F = loaded
    A, B = problem.pencil(z, F, family)
    with_pose = _moving(A.toarray(), B.toarray())
    with_velocity = _moving(*_pencil(problem, z, F, family, "conjugate", pose_rows=False))
    assert with_pose.size == with_velocity.size >= 10
    # the same eigenvalues to the dense QZ's accuracy (measured: ≤ 3e-9) ...
    assert _mismatch(with_pose, with_velocity) < 1e-6
    # ... where rows whose far pose is not invariant (the box rows, the same state) differ
    # at O(ds²) (measured: 4e-4 to 0.13 at N = 12)
    box = [_moving(*_pencil(problem, z, F, family, "box", pose_rows=k)) for k in (True, False)]
    assert _mismatch(*box) > 1e-4


def test_the_start_and_a_branch_point_are_conjugate_equilibria(loaded):
    problem, z, F = loaded
    y = problem.state(z)
    # base_state's residual (its own support rows) of the conjugate rows: the equilibrium ...
    assert static_residual(problem.ends, ROD, y, F=F, slack=0.3, compatibility="conjugate") < 1e-10
    # ... not of the box rows (the two differ at O(ds²))
    assert static_residual(problem.ends, ROD, y, F=F, slack=0.3) > 1e-6
    pt = branch_point(problem.ends, ROD, y, F, slack=0.3, compatibility="conjugate")
    assert pt.residual < 1e-10
    assert abs(pt.slowest) * T > 1.0 and abs(pt.leading.real) * T < 1e-6   # stable, in plane


# --- the onsets converge to the box rows' limit ----------------------------------------------
# docs/analysis.md, "FF and PF at slack 0.3": the folds' Richardson values of the box rows
# (N = 32, 48), given to 3 decimals
DOCS_FOLD = {"FF": 12.080, "PF": 9.230}
FOLD_NS = (16, 32, 64)


@pytest.fixture(scope="module", params=["FF", "PF"])
def fold_ladder(request):
    ends = request.param
    out = {}
    for rows in ("box", "conjugate"):
        out[rows] = [flapping_onset(ends, 0.3, ROD, N=N, F_max=20.0, n_scan=6,
                                    compatibility=rows) for N in FOLD_NS]
    return ends, out


def test_the_folds_converge_to_the_box_rows_limit(fold_ladder):
    ends, out = fold_ladder
    assert all(o.kind == "fold" for rows in out.values() for o in rows)
    box = np.array([o.F_cr for o in out["box"]])
    conj = np.array([o.F_cr for o in out["conjugate"]])
    gap = conj - box
    orders = np.log2(gap[:-1] / gap[1:])
    assert np.all((1.8 < orders) & (orders < 2.2)), (box, conj, orders)
    r1 = conj[1] + (conj[1] - conj[0]) / 3.0           # Richardson, order 2
    r2 = conj[2] + (conj[2] - conj[1]) / 3.0
    # the docs' value to its last digit, within how far the extrapolation still moves
    assert abs(r2 - DOCS_FOLD[ends]) <= abs(r2 - r1) + 0.0005, (conj, r1, r2)


@pytest.mark.parametrize("load, exact, power", [("P_tip", 20.05, 2), ("F", 40.05, 3)],
                         ids=["beck", "leipholz"])
def test_beck_and_leipholz_with_the_conjugate_rows(load, exact, power):
    unit = ROD.EI / ROD.L ** power
    ns = (8, 16, 32)
    onsets = {rows: [flutter_load(load, ROD, N, p_range=(0.75 * exact * unit, 1.25 * exact * unit),
                                  n_scan=4, compatibility=rows) for N in ns]
              for rows in ("box", "conjugate")}
    assert all(o.kind == "hopf" and o.omega > 0.0 for rows in onsets.values() for o in rows)
    box = np.array([o.F_cr for o in onsets["box"]]) / unit
    conj = np.array([o.F_cr for o in onsets["conjugate"]]) / unit
    gap = conj - box
    orders = np.log2(gap[:-1] / gap[1:])
    assert np.all((1.8 < orders) & (orders < 2.2)), (box, conj, orders)
    # the literature's load: nearer than the box rows' at every N (measured: 0.06 % and
    # 0.02 % off at N = 32, box rows 0.55 % and 0.61 %)
    assert np.all(np.abs(conj - exact) < np.abs(box - exact)), (box, conj)


# --- the keyword ---------------------------------------------------------------------------
@pytest.mark.parametrize("call", [
    lambda c: StaticProblem("CF", ROD, 8, compatibility=c),
    lambda c: static_branch("CF", 0.0, ROD, 8, p_end=1.0, compatibility=c),
    lambda c: flapping_onset("CF", 0.0, ROD, 8, compatibility=c),
    lambda c: follower_branch("CF", 0.0, [1.0], ROD, 8, compatibility=c),
    lambda c: branch_point("CF", ROD, np.zeros((9, lay.NVAR)), 0.0, compatibility=c),
    lambda c: flutter_load("F", ROD, 8, compatibility=c),
], ids=["StaticProblem", "static_branch", "flapping_onset", "follower_branch", "branch_point",
        "flutter_load"])
@pytest.mark.parametrize("value", ["geometric", "Conjugate", "auto"])
def test_a_wrong_compatibility_is_named(call, value):
    with pytest.raises(ParameterError, match="compatibility") as err:
        call(value)
    assert err.value.field == "compatibility" and err.value.value == value
    assert err.value.choices == ("box", "conjugate")
    assert "'box', 'conjugate'" in str(err.value)
