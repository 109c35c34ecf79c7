"""The rotation about e3 that maps rod states to rod states, and the planes of planar motion.

A rod clamped at s = 0 with its axis on e3, whose far support (if any) lies on e3
with a frame turned about e3, and whose stiffness, inertia and drag are isotropic
about the tangent, has a symmetry: turning the whole rod by φ about e3 (and each
section's frame with it, D ↦ R_z D R_zᵀ, so that the clamp stays clamped) turns
every body-frame vector (κ, v, ω, f) by φ about the body's third axis. On a state
x = (y, ẏ) that is the same 2 × 2 rotation of components (1, 2) of all 8 vectors
of every node. Its generator G x (a quarter turn of those components) is the
neutral direction of every planar orbit, and the rotating waves turn along it.
"""
from __future__ import annotations

import numpy as np

from ..core import layout as lay

# body components of a motion in the plane (e1, e3): bending about a2
_IN_PLANE = (lay.KAP + 1, lay.VEL, lay.VEL + 2, lay.OMG + 1, lay.FRC, lay.FRC + 2)
_OUT_OF_PLANE = (lay.KAP, lay.KAP + 2, lay.VEL + 1, lay.OMG, lay.OMG + 2, lay.FRC + 1)


def _pairs(n_nodes):
    """Indices (first, second) of the (1, 2) components of every vector in a state vector."""
    first = []
    for block in range(2):                          # y, then ẏ
        for node in range(n_nodes):
            base = block * lay.NVAR * n_nodes + lay.NVAR * node
            first += [base + c for c in (lay.KAP, lay.VEL, lay.OMG, lay.FRC)]
    first = np.array(first)
    return first, first + 1


def rotate(x, phi, n_nodes):
    """x turned by φ [rad] about e3 (see the module docstring); x may have columns."""
    a, b = _pairs(n_nodes)
    out = np.array(x, dtype=float)
    c, s = np.cos(phi), np.sin(phi)
    out[a] = c * x[a] - s * x[b]
    out[b] = s * x[a] + c * x[b]
    return out


def generator(x, n_nodes):
    """G x = d/dφ rotate(x, φ) at φ = 0."""
    a, b = _pairs(n_nodes)
    out = np.zeros_like(x)
    out[a] = -x[b]
    out[b] = x[a]
    return out


def plane_split(x, n_nodes, tol=1e-9):
    """(in-plane, out-of-plane) index arrays of a state vector if ``x`` moves in a plane
    through e3 — (e1, e3) or (e2, e3) — else None. The relative size of the out-of-plane
    part must be below ``tol`` (pass x divided by its scales: the parts have units)."""
    for swap in (False, True):
        idx_in, idx_out = [], []
        for block in range(2):
            for node in range(n_nodes):
                base = block * lay.NVAR * n_nodes + lay.NVAR * node
                idx_in += [base + _swap12(c) if swap else base + c for c in _IN_PLANE]
                idx_out += [base + _swap12(c) if swap else base + c for c in _OUT_OF_PLANE]
        idx_in, idx_out = np.array(idx_in), np.array(idx_out)
        size = np.abs(x[idx_in]).max()
        if size > 0 and np.abs(x[idx_out]).max() <= tol * size:
            return idx_in, idx_out
    return None


def _swap12(c):
    """The component index with body axes 1 and 2 exchanged (a motion in the (e2, e3) plane)."""
    base, k = divmod(c, 3)
    return 3 * base + {0: 1, 1: 0, 2: 2}[k]
