"""The hand-derived Jacobian equals a central finite-difference Jacobian of the residual."""
import numpy as np
import pytest

from rodfmu import End, Fluid, Loads, Numerics, Rod, Scene
from rodfmu.core import layout as lay
from rodfmu.core.banded import band_width
from rodfmu.core.discretization import KL, KU, assemble
from rodfmu.ends import END_COMPONENTS
from rodfmu.model import characteristic_scales, pack_parameters

END_PAIRS = [("clamped", "free"), ("clamped", "clamped"), ("clamped", "pinned"),
             ("pinned", "driven"), ("driven", "sliding"), ("free", "clamped"), ("hinge", "hinge")]


def _end(kind):
    return End(kind, motion=lambda t: ((0, 0, 0), (0, 0, 0))) if kind == "driven" else End(kind)


def _dense(ab, n):
    J = np.zeros((n, n))
    for j in range(n):
        for i in range(max(0, j - KU), min(n, j + KL + 1)):
            J[i, j] = ab[j, KL + KU + i - j]
    return J


@pytest.mark.parametrize("drag", ["morison", "linear", "none"])
@pytest.mark.parametrize("ends", END_PAIRS)
@pytest.mark.parametrize("rotary", [True, False])
@pytest.mark.parametrize("rows", ["box", "geometric", "conjugate"])
def test_jacobian_matches_finite_differences(drag, ends, rotary, rows):
    """Also for the geometric compatibility rows (core/compatibility.py, complex-step Jacobian)
    and the conjugate rows (the cell law's k̃, cell_law.py, through the implicit function
    theorem)."""
    rng = np.random.default_rng(hash((drag, ends, rotary, rows)) % 2 ** 32)
    N = 6
    # a scene refuses the conjugate rows with a held far end and a start that is not clamped
    # (they hold the support in the step); the rows themselves are the same for every end
    packed = rows if rows != "conjugate" or ends[0] == "clamped" else "box"
    scene = Scene(start=_end(ends[0]), end=_end(ends[1]), fluid=Fluid(drag=drag),
                  loads=Loads(F=1.3), numerics=Numerics(N=N, compatibility=packed),
                  rotary_inertia=rotary)
    par, flags = pack_parameters(scene)
    codes = {"box": lay.COMPAT_BOX, "geometric": lay.COMPAT_GEOMETRIC,
             "conjugate": lay.COMPAT_CONJUGATE}
    assert flags[lay.S_COMPAT] == codes[packed]
    flags[lay.S_COMPAT] = codes[rows]
    _assert_jacobian(scene, par, flags, ends, rng)


def _assert_jacobian(scene, par, flags, ends, rng):
    """assemble's Jacobian at a random state of ``scene``'s rod equals central differences."""
    N = scene.numerics.N
    flags[lay.S_EXTERNAL] = 1
    var, row = characteristic_scales(scene)
    n = lay.NVAR * (N + 1)
    y, y_n, yd_n = (rng.normal(size=(N + 1, lay.NVAR)) for _ in range(3))
    hist, fext = rng.normal(size=(N, lay.NVAR)), rng.normal(size=(N, 3))
    coef = np.array([1.0 / (0.6 * 0.01), 0.3, 0.2, 0.35])
    bc_idx = np.array([END_COMPONENTS[ends[0]], END_COMPONENTS[ends[1]]])
    bc_val = rng.normal(size=(2, 6))
    res, ab = np.empty(n), np.empty((n, band_width(KL, KU)))

    def residual(out, jac):
        assemble(y, y_n, yd_n, hist, par, flags, fext, coef, bc_idx, bc_val, row, var, out, ab, jac)

    residual(res, True)
    J = _dense(ab, n)
    J_fd = _central_differences(residual, y.reshape(-1), n)
    assert np.abs(J - J_fd).max() <= 1e-6 * np.abs(J_fd).max()


def _central_differences(residual, flat, n):
    """∂residual/∂flat by central differences; ``residual(out, False)`` reads ``flat``."""
    J_fd = np.zeros((n, n))
    r_plus, r_minus = np.empty(n), np.empty(n)
    for j in range(n):
        h = 1e-6 * max(1.0, abs(flat[j]))
        old = flat[j]
        flat[j] = old + h
        residual(r_plus, False)
        flat[j] = old - h
        residual(r_minus, False)
        flat[j] = old
        J_fd[:, j] = (r_plus - r_minus) / (2 * h)
    return J_fd


@pytest.mark.parametrize("drag", ["morison", "none"])
@pytest.mark.parametrize("ends", END_PAIRS)
def test_jacobian_of_a_rod_that_stretches_and_shears(drag, ends):
    """The special Cosserat rod's terms (C ḟ in M, ω × C f, f × C f: docs/stretch.md), with a
    compliance of the size of the state's forces so that they count."""
    rng = np.random.default_rng(hash((drag, ends, "stretch")) % 2 ** 32)
    N = 6
    scene = Scene(rod=Rod(EA=3.0, GA=2.0), start=_end(ends[0]), end=_end(ends[1]),
                  fluid=Fluid(drag=drag), loads=Loads(F=1.3), numerics=Numerics(N=N))
    par, flags = pack_parameters(scene)
    assert flags[lay.S_STRETCH] == 1 and par[lay.P_CE] == 1.0 / 3.0
    _assert_jacobian(scene, par, flags, ends, rng)
