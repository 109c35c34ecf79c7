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


def error_constant(rho_inf):
    """Normalised local error constant C₃/σ(1) [1] of generalized-α's y-sequence.

    On ẏ = λ y, eliminating the rates from the two rows of a step gives the two-step linear
    multistep method ρ(E) y_n = h λ σ(E) y_n with
    ρ(ζ) = (α_m ζ + 1 − α_m)(ζ − 1) and σ(ζ) = (γ ζ + 1 − γ)(α_f ζ + 1 − α_f).
    Its error constant C₃ = Σ α_j j³/6 − Σ β_j j²/2, divided by σ(1) (the error that
    accumulates per step, Hairer, Nørsett & Wanner I, §III.2), is what a step adds to the
    global error: −h³ y‴/12 at ρ∞ = 1 (the trapezoidal rule), −h³ y‴/9 at ρ∞ = 0.5,
    −h³ y‴/3 at ρ∞ = 0. The spurious root −(1 − α_m)/α_m (−0.2 at ρ∞ = 0.5) does not enter.
    """
    a = generalized_alpha(rho_inf)
    rho = np.polymul([a.alpha_m, 1.0 - a.alpha_m], [1.0, -1.0])[::-1]
    sigma = np.polymul([a.gamma, 1.0 - a.gamma], [a.alpha_f, 1.0 - a.alpha_f])[::-1]
    j = np.arange(3.0)
    c3 = np.dot(rho, j ** 3) / 6.0 - np.dot(sigma, j ** 2) / 2.0
    return float(c3 / sigma.sum())


@njit(cache=True)
def history_error_norm(y_new, y_n, y_n1, y_n2, h, h1, h2, c_err, t_ref, theta, noise,
                       varscale, rtol, atol, ncols):
    """Scaled error norm of the step of ``h`` [s] to ``y_new`` from the states alone (a
    Milne device on the last four accepted states; the rates are not read).

    y‴ ≈ 6 D³y, the third divided difference of y_{n+1}, y_n, y_{n−1}, y_{n−2} (steps h,
    h1, h2 [s] back); the step adds LTE = |c_err| h³ |y‴| to the global error (c_err:
    :func:`error_constant`). Per component it is measured against
    (atol·varscale + rtol·|y_new|)·(h/t_ref)^theta + noise·varscale: theta = 1 is the error
    per unit step of t_ref [s] (global error ∝ tolerance), theta = 0 the error per step;
    ``noise`` [1] is what four Newton solutions leave in D³ (the Newton tolerance), below
    which no estimate can see. RMS over nodes and the first ``ncols`` columns.
    """
    acc = 0.0
    c = 6.0 * abs(c_err) * h ** 3 / (h + h1 + h2)
    w = (h / t_ref) ** theta
    for k in range(y_new.shape[0]):
        for col in range(ncols):
            d1a = (y_new[k, col] - y_n[k, col]) / h
            d1b = (y_n[k, col] - y_n1[k, col]) / h1
            d1c = (y_n1[k, col] - y_n2[k, col]) / h2
            d3 = (d1a - d1b) / (h + h1) - (d1b - d1c) / (h1 + h2)     # (h + h1 + h2) D³y
            tol = (atol * varscale[col] + rtol * abs(y_new[k, col])) * w + noise * varscale[col]
            e = c * d3 / tol
            acc += e * e
    return (acc / (y_new.shape[0] * ncols)) ** 0.5
