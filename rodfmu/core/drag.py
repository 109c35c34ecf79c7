"""Fluid drag per unit length, body-frame components, with exact Jacobians.

The tangent is ``t = a3``, so in body components ``v⊥ = (v1, v2, 0)`` and
``v∥ = v3``. Both laws are written ``f = −(c⊥ φ(v⊥) + c∥ ψ(v∥))``:

* Morison, paper eq. (7): ``f_M = −½ρ_f d [C⊥ |v×t| t×(v×t) + π C∥ (v·t)|v·t| t]``;
  ``t×(v×t) = v⊥``, so ``c⊥ = ½ρ_f d C⊥`` and ``c∥ = ½ρ_f d π C∥`` [kg/m²].
* linear (resistive force theory): ``f_D = −(c⊥ v⊥ + c∥ v∥ t)`` [c in kg/(m s)].

``|v⊥| v⊥`` is C¹ but not C² at v⊥ = 0; its Jacobian ``|v⊥| I + v⊥ v⊥ᵀ/|v⊥|``
tends to 0 there, and that limit is what Newton is given.
"""
import math

from numba import njit

from .layout import DRAG_MORISON


@njit(cache=True)
def drag_components(v, kind, c_n, c_t):
    """The drag force density [N/m] for body velocity ``v`` (3,), as three numbers (a tuple
    lives on the stack: the residual calls this once per cell)."""
    if kind == DRAG_MORISON:
        vn = math.sqrt(v[0] * v[0] + v[1] * v[1])
        return -c_n * vn * v[0], -c_n * vn * v[1], -c_t * abs(v[2]) * v[2]
    return -c_n * v[0], -c_n * v[1], -c_t * v[2]


@njit(cache=True)
def drag_force(v, kind, c_n, c_t, out):
    """Write the drag force density [N/m] for body velocity ``v`` (3,) into ``out`` (3,)."""
    out[0], out[1], out[2] = drag_components(v, kind, c_n, c_t)


@njit(cache=True)
def drag_jacobian_rows(v, kind, c_n, c_t):
    """∂f_drag/∂v (3, 3) as a tuple of three rows (on the stack, as :func:`drag_components`)."""
    if kind == DRAG_MORISON:
        vn = math.sqrt(v[0] * v[0] + v[1] * v[1])
        d22 = -2.0 * c_t * abs(v[2])
        if vn > 0.0:
            d01 = -c_n * v[0] * v[1] / vn
            return ((-c_n * (vn + v[0] * v[0] / vn), d01, 0.0),
                    (d01, -c_n * (vn + v[1] * v[1] / vn), 0.0), (0.0, 0.0, d22))
        return ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, d22))
    return ((-c_n, 0.0, 0.0), (0.0, -c_n, 0.0), (0.0, 0.0, -c_t))
