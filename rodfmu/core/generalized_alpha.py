"""Generalized-α in time for the first-order DAE ``M ẏ + K y' + G(y) = 0``.

Chung & Hulbert (1993); Jansen, Whiting & Hulbert (2000). Second order for every
high-frequency spectral radius ``ρ∞ ∈ [0, 1]``; ``ρ∞ = 1`` is the trapezoidal
rule (no numerical damping), smaller ρ∞ damps the unresolved high frequencies
(torsional and axial waves) harder. The residual weighs level n+1 by
``α_m`` (rates) and ``α_f`` (everything else):

    M [α_m ẏ_{n+1} + (1 − α_m) ẏ_n] + α_f Φ(y_{n+1}) + (1 − α_f) Φ(y_n) = 0,
    y_{n+1} = y_n + dt [(1 − γ) ẏ_n + γ ẏ_{n+1}].

The algebraic unknowns (the internal force f) and the algebraic rows (position
compatibility) are enforced in the same weighted form.
"""
from dataclasses import dataclass

import numpy as np
from numba import njit


@dataclass(frozen=True)
class AlphaCoefficients:
    """α_m, α_f, γ of one member of the family."""
    alpha_m: float
    alpha_f: float
    gamma: float

    def newton_coefficients(self, dt):
        """(c_rate [1/s], c_hist [1], 1 − α_m, 1 − α_f) as used by discretization.assemble and
        cell_history, for a step ``dt`` [s]: ẏ_{n+1} = c_rate (y_{n+1} − y_n) − c_hist ẏ_n,
        and the level-n weights of the rates and of the rest."""
        return np.array([1.0 / (self.gamma * dt), (1.0 - self.gamma) / self.gamma,
                         1.0 - self.alpha_m, 1.0 - self.alpha_f])


def generalized_alpha(rho_inf):
    """Second-order member with high-frequency spectral radius ``rho_inf``."""
    alpha_m = (3.0 - rho_inf) / (2.0 * (1.0 + rho_inf))
    alpha_f = 1.0 / (1.0 + rho_inf)
    return AlphaCoefficients(alpha_m, alpha_f, 0.5 + alpha_m - alpha_f)


# First step when the initial rates are unknown: one backward-Euler step is a
# member of the family, needs no ẏ_n, and costs O(dt²) once (global order 2 kept).
BACKWARD_EULER = AlphaCoefficients(1.0, 1.0, 1.0)

# Two degenerate members for the linearised statics and dynamics (rodfmu.base_state). With
# γ = 1 and dt = 1 s the rate is ẏ = y − y_n, so ∂ẏ/∂y = 1; then
#   STATIC    weighs the rates by α_m = 0 and K y' + G(y) by α_f = 1: with y_n = y and no
#             history the residual is the static one and its Jacobian the static A;
#   MASS_ONLY weighs the rates by 1 and the rest by 0: the Jacobian is the mass part B = M
#             (cell-averaged), so that (A + λ B) x = 0 is the linearised dynamics.
STATIC = AlphaCoefficients(alpha_m=0.0, alpha_f=1.0, gamma=1.0)
MASS_ONLY = AlphaCoefficients(alpha_m=1.0, alpha_f=0.0, gamma=1.0)


@njit(cache=True)
def predict(y_n, yd_n, dt, out):
    """Constant-rate predictor ``y_n + dt ẏ_n``: Newton's starting point."""
    for k in range(y_n.shape[0]):
        for c in range(y_n.shape[1]):
            out[k, c] = y_n[k, c] + dt * yd_n[k, c]


@njit(cache=True)
def new_rates(y, y_n, yd_n, c_rate, c_hist, out):
    """out = ẏ_{n+1} = c_rate (y_{n+1} − y_n) − c_hist ẏ_n."""
    for k in range(y.shape[0]):
        for c in range(y.shape[1]):
            out[k, c] = c_rate * (y[k, c] - y_n[k, c]) - c_hist * yd_n[k, c]


@njit(cache=True)
def local_error_norm(yd_prev, yd_n, yd_new, dt_prev, dt, y_new, varscale, rtol, atol, ncols):
    """RMS over nodes and the first ``ncols`` columns of dt³ |d³y/dt³| / 12 / (atol·scale + rtol·|y|).

    d³y/dt³ ≈ 2 (s₂ − s₁)/(dt_prev + dt), s₁, s₂ the slopes of ẏ over the last
    two steps (controllers.py explains the constant).
    """
    acc = 0.0
    c3 = dt ** 3 / 12.0 * 2.0 / (dt_prev + dt)
    for k in range(y_new.shape[0]):
        for c in range(ncols):
            s2 = (yd_new[k, c] - yd_n[k, c]) / dt
            s1 = (yd_n[k, c] - yd_prev[k, c]) / dt_prev
            e = c3 * (s2 - s1) / (atol * varscale[c] + rtol * abs(y_new[k, c]))
            acc += e * e
    return (acc / (y_new.shape[0] * ncols)) ** 0.5
