"""Conjugate rows (issue 19): a NumPy model of the box scheme whose far pose is an exact
invariant AND whose energy identity is exact, written apart from the numba kernels so that it
can be checked before any kernel is touched (docs/supports.md, "Conjugate rows").

Three variants of the semi-discrete rod, on the same nodal unknowns y_j = (κ, v, ω, f):

* ``box``        the box rows of eqs. (1)–(4): exact energy identity, the pose drifts O(ds²);
* ``geometric``  the box momentum rows with the geometric compatibility rows of
                 core/compatibility.py: exact pose, energy defect O(ds²);
* ``conjugate``  the geometric compatibility rows written in a *cell strain* k̃ (the Cayley
                 parameter of the cell is x = (ds/2) k̃) with the box momentum rows in k̃, and
                 k̃ found cell by cell from the nodal means by the cell law

                     B κ̄ = A(k̃) (B k̃ − D(k̃)ᵀ f̄) − c d(k̃) × (f̄ × k̃),

                 A = I + c k̃ k̃ᵀ, d = e3 − c k̃3 k̃/s, s = 1 + c|k̃|², D = ∂d/∂k̃, c = ds²/4:
                 exact pose and exact identity for the energy Σ ds ½ k̃·B k̃ + kinetic.

Time: the θ-method (θ = 1/2 + 5 dt/s: second order) with k̃ (a cell quantity) as the
differential strain variable, k̃_{n+1} = k̃_n + (k̃_θ − k̃_n)/θ, so f̄ never needs a rate; the
implicit midpoint rule (θ = 1/2) keeps the energy exactly but not the fast mode that the cell
law gives f (it alternates and grows). Nothing here imports the solver except --flapping's
base state.

The commands of docs/supports.md's tables (the released clamped rod; CPU minutes each):

    .venv/bin/python benchmarks/conjugate_rows.py --identity     # algebraic power/pose checks
    .venv/bin/python benchmarks/conjugate_rows.py --variants box geometric --ns 12 24 48 \
        --dts 0.02 0.01 0.005 --t-end 1 --damping 0              # midpoint rule
    .venv/bin/python benchmarks/conjugate_rows.py --variants conjugate --ns 12 24 48 \
        --dts 0.02 0.01 0.005 --t-end 0.5                        # θ = 1/2 + 5 dt
    .venv/bin/python benchmarks/conjugate_rows.py --order --ns 12 24 48 96 --dts 0.01 --t-end 0.3
    .venv/bin/python benchmarks/conjugate_rows.py --flapping --ns 16 --dts 0.01 --t-end 0.5
    .venv/bin/python benchmarks/conjugate_rows.py --modes --ns 8 --variants box conjugate
"""
from __future__ import annotations

import argparse
import math

import numpy as np
from scipy.linalg import lu_factor, lu_solve

E3 = np.array([0.0, 0.0, 1.0])


# ----------------------------------------------------------------------------- rod ---------
class Rod:
    """The package's default rod (scene.Rod): EI [N m²], GJ = 0.8 EI, m [kg/m], L [m],
    rotary inertia J = m d²/16 diag(1, 1, 2) [kg m]."""

    def __init__(self, N, EI=29.231, A=0.8, m=0.2019, L=8.0, d=0.0096):
        self.N, self.L, self.m = N, L, m
        self.ds = L / N
        self.c = 0.25 * self.ds ** 2
        self.B = np.array([EI, EI, A * EI])
        self.J = m * d ** 2 / 16.0 * np.array([1.0, 1.0, 2.0])


# ------------------------------------------------------------------------ cell law ---------
def _dot(a, b):
    return np.sum(a * b, axis=-1)


def chord_dir(k, c):
    """d = e3 − c k3 k / s (per cell)."""
    s = 1.0 + c * _dot(k, k)
    return E3 - (c * k[..., 2] / s)[..., None] * k


def d_rate(k, u, c):
    """D(k) u: the rate of d along k̇ = u."""
    s = 1.0 + c * _dot(k, k)
    b = 2.0 * c * c * k[..., 2] * _dot(k, u) / s ** 2
    return (-(c / s)[..., None] * (u[..., 2:3] * k + k[..., 2:3] * u) + b[..., None] * k)


def d_transpose(k, f, c):
    """D(k)ᵀ f."""
    s = 1.0 + c * _dot(k, k)
    kf = _dot(k, f)
    out = -(c / s)[..., None] * (k[..., 2:3] * f)
    out[..., 2] -= c / s * kf
    return out + (2.0 * c * c * k[..., 2] * kf / s ** 2)[..., None] * k


def cell_moment(k, fb, rod):
    """The nodal-mean moment B κ̄ [N m] that the cell law assigns to a cell strain k̃ and f̄."""
    c = rod.c
    w = rod.B * k - d_transpose(k, fb, c)
    aw = w + c * _dot(k, w)[..., None] * k
    return aw - c * np.cross(chord_dir(k, c), np.cross(fb, k))


def cell_strain(kb, fb, rod, k0=None, tol=1e-15):
    """k̃ (N, 3) [1/m] solving cell_moment(k̃, f̄) = B κ̄, cell by cell (Newton, complex-step
    3 × 3 Jacobians)."""
    k = (kb if k0 is None else k0).astype(complex).copy()
    target = rod.B * kb
    h = 1e-30
    for _ in range(50):
        r = cell_moment(k.real.astype(complex), fb, rod) - target
        jac = np.empty(k.shape[:-1] + (3, 3))
        for col in range(3):
            z = k.real.astype(complex)
            z[..., col] += 1j * h
            jac[..., :, col] = cell_moment(z, fb, rod).imag / h
        dk = np.linalg.solve(jac, -r.real[..., None])[..., 0]
        k = k.real + dk
        if np.max(np.abs(dk)) <= tol * (1.0 + np.max(np.abs(k))):
            return k.real
    raise RuntimeError("cell law did not converge (a cell past its buckling load c|f| ~ EI?)")


# --------------------------------------------------------------------------- rows ----------
def cell_rows(variant, rod, y, kt, u, vb_rate, wb_rate, fe):
    """The twelve rows of every cell, (N, 12) = (LM, AM, PC, OC), given nodal y (N+1, 12), the
    cell strain kt and its rate u (N, 3), the cell-mean rates of v and ω, and f_e (N, 3)."""
    ds, c = rod.ds, rod.c
    yb = 0.5 * (y[1:] + y[:-1])
    dy = (y[1:] - y[:-1]) / ds
    kb, vb, wb, fb = yb[:, 0:3], yb[:, 3:6], yb[:, 6:9], yb[:, 9:12]
    dk, dv, dw, df = dy[:, 0:3], dy[:, 3:6], dy[:, 6:9], dy[:, 9:12]
    lm = rod.m * vb_rate - df + rod.m * np.cross(wb, vb) - np.cross(kt, fb) - fe
    am = (rod.J * wb_rate - rod.B * dk + np.cross(wb, rod.J * wb)
          - np.cross(kt, rod.B * kb) + np.cross(fb, E3))
    if variant == "box":
        pc = -dv - np.cross(kt, vb) + np.cross(wb, E3)
        oc = u - dw - np.cross(kt, wb)
    else:
        d = chord_dir(kt, c)
        pc = (-dv - np.cross(kt, vb) + np.cross(wb, d) + c * np.cross(kt, np.cross(dw, d))
              + d_rate(kt, u, c))
        oc = u - dw - np.cross(kt, wb) - c * _dot(kt, dw)[:, None] * kt
    return np.hstack([lm, am, pc, oc])


def strain(variant, rod, y, k0=None):
    """The cell strain the rows use: κ̄ for box/geometric, the cell law's k̃ for conjugate."""
    kb = 0.5 * (y[1:, 0:3] + y[:-1, 0:3])
    if variant != "conjugate":
        return kb
    return cell_strain(kb, 0.5 * (y[1:, 9:12] + y[:-1, 9:12]), rod, k0)


def energy(rod, y, kt):
    """E [J] = Σ ds (½ m |v̄|² + ½ ω̄·J ω̄ + ½ k̃·B k̃)."""
    yb = 0.5 * (y[1:] + y[:-1])
    vb, wb = yb[:, 3:6], yb[:, 6:9]
    return rod.ds * np.sum(0.5 * rod.m * _dot(vb, vb) + 0.5 * _dot(wb, rod.J * wb)
                           + 0.5 * _dot(kt, rod.B * kt))


# ------------------------------------------------------------------------ rebuild ----------
def quat_mul(p, q):
    return np.array([p[0] * q[0] - p[1:] @ q[1:],
                     *(p[0] * q[1:] + q[0] * p[1:] + np.cross(p[1:], q[1:]))])


def rotate(q, v):
    t = 2.0 * np.cross(q[1:], v)
    return v + q[0] * t + np.cross(q[1:], t)


def far_pose(rod, kt):
    """(r_N [m], q_N) from s = 0 at the origin with the identity frame: the Cayley step and
    chord of x = (ds/2) k̃ per cell (kinematics.py's maps, written again here)."""
    q = np.array([1.0, 0.0, 0.0, 0.0], dtype=kt.dtype)
    r = np.zeros(3, dtype=kt.dtype)
    for x in 0.5 * rod.ds * kt:
        s = 1.0 + x @ x
        r = r + rod.ds * rotate(q, np.array([x[1], -x[0], 1.0]) / s)
        q = quat_mul(q, np.concatenate([[1.0], x]) / np.sqrt(s))       # complex-step safe
    return r, q


def pose_error(rod, kt, r_ref, q_ref):
    """max(|r_N − r_ref|/L, rotation angle [rad] between q_N and q_ref)."""
    r, q = far_pose(rod, kt)
    rel = quat_mul(np.array([q_ref[0], *(-q_ref[1:])]), q)
    return max(np.abs(r - r_ref).max() / rod.L, 2.0 * np.linalg.norm(rel[1:]))


# ---------------------------------------------------------------------- θ-method ----------
class ThetaStep:
    """The θ-method on the rows above, all rows at the θ-point: unknown y_θ (N+1, 12); v, ω, κ
    at n+1 are y_n + (y_θ − y_n)/θ, the cell strain k̃_{n+1} = k̃_n + (k̃_θ − k̃_n)/θ, f is
    algebraic (its θ-point value is kept); the ends are clamped at s = 0 and clamped
    ('CC': v = ω = 0, no pose row) or free ('CF': κ = f = 0) at s = L."""

    def __init__(self, variant, rod, ends, y0, load):
        self.variant, self.rod, self.ends, self.load = variant, rod, ends, load
        self.y = y0.copy()
        # the initial shape is given by its cell strain (the rebuild's), k̃_0 = κ̄ of y0: nodal κ
        # and f are then the cell law's and the rows' (solved by the first step); k̃ from y0's
        # f (zero) instead would start off the cell law and kick the fast mode of f
        self.kt = 0.5 * (y0[1:, 0:3] + y0[:-1, 0:3])
        self.t = 0.0
        self.newton = 0
        self.theta = 0.5                 # 0.5: implicit midpoint; > 0.5: the θ-method, damped
        self.loss = 0.0                  # the θ-method's energy loss so far [J]

    def residual(self, ym, dt):
        rod = self.rod
        km = strain(self.variant, rod, ym, self._k_guess)
        self._k_guess = km
        u = (km - self.kt) / (self.theta * dt)
        rate = (ym - self.y) / (self.theta * dt)
        rb = 0.5 * (rate[1:] + rate[:-1])
        fe = self.load(self.t + self.theta * dt, rod)
        rows = cell_rows(self.variant, rod, ym, km, u, rb[:, 3:6], rb[:, 6:9], fe)
        start = ym[0, 3:9]                                   # v = ω = 0 at s = 0
        end = ym[-1, 3:9] if self.ends == "CC" else np.concatenate([ym[-1, 0:3], ym[-1, 9:12]])
        return np.concatenate([start, rows.ravel(), end]), km

    def _jacobian(self, ym, dt):
        """Central differences, three colours of nodes: cell j's rows see nodes j, j+1 only."""
        nnode = ym.shape[0]
        n = ym.size
        jac = np.zeros((n, n))
        owner = np.empty(n, dtype=int)                       # the node a row sees, per colour
        for g in range(3):
            for row in range(n):
                if row < 6:
                    node = 0
                elif row >= n - 6:
                    node = nnode - 1
                else:
                    k = (row - 6) // 12
                    node = k if k % 3 == g else k + 1
                owner[row] = node if node % 3 == g else -1
            rows = np.nonzero(owner >= 0)[0]
            for col in range(12):
                h = 1e-6 * (1.0 + np.abs(ym[g::3, col]))
                yp = ym.copy()
                yp[g::3, col] += h
                rp, _ = self.residual(yp, dt)
                yp[g::3, col] -= 2 * h
                rm, _ = self.residual(yp, dt)
                hh = np.zeros(nnode)
                hh[g::3] = h
                jac[rows, 12 * owner[rows] + col] = (rp - rm)[rows] / (2 * hh[owner[rows]])
        return jac

    def step(self, dt, tol=1e-11):
        ym = self.y.copy()
        self._k_guess = self.kt
        r, km = self.residual(ym, dt)
        jac = self._jacobian(ym, dt)
        lu = lu_factor(jac)
        last = np.inf
        for it in range(40):
            dy = lu_solve(lu, -r).reshape(ym.shape)
            ym += dy
            size = np.abs(dy).max()
            if size > 0.3 * last:                            # slow contraction: refresh J
                lu = lu_factor(self._jacobian(ym, dt))
            last = size
            self._k_guess = km
            r, km = self.residual(ym, dt)
            self.newton += 1
            if np.abs(dy).max() < tol * (1.0 + np.abs(ym).max()) and np.abs(r).max() < 1e-9:
                break
        else:
            raise RuntimeError(f"Newton did not converge at t = {self.t}")
        rod = self.rod
        fe = self.load(self.t + self.theta * dt, rod)
        vb = 0.5 * (ym[1:, 3:6] + ym[:-1, 3:6])
        work = dt * rod.ds * np.sum(fe * vb)
        y_new = self.y + (ym - self.y) / self.theta
        # the θ-method's own loss: for E quadratic in (v̄, ω̄, k̃), E_{n+1} − E_n = (rows' power at
        # the θ-point) dt − (θ − ½) ΔᵀQΔ exactly, Δ the step's change
        dyb = 0.5 * ((y_new - self.y)[1:] + (y_new - self.y)[:-1])
        dk = (km - self.kt) / self.theta
        self.loss += (self.theta - 0.5) * rod.ds * np.sum(
            rod.m * dyb[:, 3:6] ** 2 + rod.J * dyb[:, 6:9] ** 2 + rod.B * dk ** 2)
        y_new[:, 9:12] = ym[:, 9:12]                        # f is algebraic: its midpoint value
        self.y = y_new
        self.kt = self.kt + (km - self.kt) / self.theta
        self.f3_min = min(getattr(self, "f3_min", np.inf), ym[:, 11].min())
        self.t += dt
        return work


def pulse(amplitude=3.0, t_pulse=0.4):
    """A body-frame force density [N/m] (a1: a sin bump, a2: a tilted one), sin² in time."""
    def load(t, rod):
        s = (np.arange(rod.N) + 0.5) * rod.ds / rod.L
        a = amplitude * math.sin(math.pi * t / t_pulse) ** 2 if t < t_pulse else 0.0
        out = np.zeros((rod.N, 3))
        out[:, 0] = a * np.sin(math.pi * s)
        out[:, 1] = 0.7 * a * np.sin(2 * math.pi * s)
        return out
    return load


# θ = 1/2 + DAMPING dt [1/s]: second order, and damped enough for the fast mode that the cell
# law's dependence on f̄ gives f (the plain midpoint rule, θ = 1/2, lets it alternate and grow)
DAMPING = 5.0


def released(rod, ends, bend):
    """A rod at rest in a 3D shape that is no equilibrium: κ(s) = bend (sin πs/L + 0.3,
    0.5 cos 2πs/L, 0.4) [1/m], times (1 − s/L) for a free far end (κ(L) = 0 there)."""
    s = np.linspace(0.0, 1.0, rod.N + 1)
    y0 = np.zeros((rod.N + 1, 12))
    y0[:, 0] = bend * (np.sin(math.pi * s) + 0.3)
    y0[:, 1] = bend * 0.5 * np.cos(2 * math.pi * s)
    y0[:, 2] = bend * 0.4
    if ends == "CF":
        y0[:, 0:3] *= (1.0 - s)[:, None]
    return y0


def run(variant, N, dt, t_end, ends="CC", amplitude=0.0, bend=0.3, follower=0.0, y0=None,
        damping=DAMPING):
    """The rod released at rest from ``released`` (or ``y0``), pulsed by ``pulse(amplitude)``
    and loaded by a follower force density ``follower`` [N/m] (f_e = −F a3): largest
    |E − E0 − W + D| [J] (D the θ-method's own loss, known exactly: this is the semi-discrete
    energy identity's defect) and far pose error over the run, W [J] (the loads' work), and the
    stepper (sim.loss = D). The θ-method with θ = 1/2 + damping·dt (damping = 0: the implicit
    midpoint rule, D = 0)."""
    rod = Rod(N)
    if y0 is None:
        y0 = released(rod, ends, bend)
    bump = pulse(amplitude)

    def load(t, rod):
        out = bump(t, rod)
        out[:, 2] -= follower
        return out
    sim = ThetaStep(variant, rod, ends, y0, load)
    sim.theta = 0.5 + damping * dt
    r0, q0 = far_pose(rod, sim.kt)
    e0, w = energy(rod, sim.y, sim.kt), 0.0
    worst_e = worst_pose = 0.0
    nstep = int(round(t_end / dt))
    for _ in range(nstep):
        w += sim.step(dt)
        worst_e = max(worst_e, abs(energy(rod, sim.y, sim.kt) - e0 - w + sim.loss))
        worst_pose = max(worst_pose, pose_error(rod, sim.kt, r0, q0))
    return worst_e, worst_pose, w, sim


# ------------------------------------------------------------ algebraic identity -----------
def random_motion(variant, rod, rng, scale=1.0):
    """A state and rates that satisfy the OC and PC rows exactly (ω random, v marched along the
    rod from v_0 through the PC rows, k̃ rate from the OC rows), with the cell-mean rates of v, ω
    from the LM and AM rows at f_e = 0: one instant of the semi-discrete dynamics."""
    N, ds, c = rod.N, rod.ds, rod.c
    y = np.zeros((N + 1, 12))
    y[:, 0:3] = scale * rng.normal(size=(N + 1, 3))
    y[:, 6:9] = rng.normal(size=(N + 1, 3))
    y[:, 9:12] = 10.0 * rng.normal(size=(N + 1, 3))
    y[0, 3:6] = rng.normal(size=3)
    kt = strain(variant, rod, y)
    wb = 0.5 * (y[1:, 6:9] + y[:-1, 6:9])
    dw = (y[1:, 6:9] - y[:-1, 6:9]) / ds
    u = dw + np.cross(kt, wb)
    if variant != "box":
        u += c * _dot(kt, dw)[:, None] * kt
    for j in range(N):                                       # PC rows: (I/ds + ½k̂) v_{j+1} = ...
        k = kt[j]
        kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        rhs = np.cross(wb[j], E3)
        if variant != "box":
            d = chord_dir(k, c)
            rhs = (np.cross(wb[j], d) + c * np.cross(k, np.cross(dw[j], d))
                   + d_rate(k, u[j], c))
        v0 = y[j, 3:6]
        y[j + 1, 3:6] = np.linalg.solve(np.eye(3) / ds + 0.5 * kx, v0 / ds - 0.5 * kx @ v0 + rhs)
    zero = np.zeros((N, 3))
    rows = cell_rows(variant, rod, y, kt, u, zero, zero, zero)
    vb_rate = -rows[:, 0:3] / rod.m                          # LM rows hold with these rates
    wb_rate = -rows[:, 3:6] / rod.J
    return y, kt, u, vb_rate, wb_rate


def power_defect(variant, rod, y, kt, u, vb_rate, wb_rate):
    """dE/dt − [f·v + Bκ·ω]₀ᴸ [W]: zero when the rows are power-conjugate."""
    yb = 0.5 * (y[1:] + y[:-1])
    de = rod.ds * np.sum(rod.m * _dot(yb[:, 3:6], vb_rate) + _dot(yb[:, 6:9], rod.J * wb_rate)
                         + _dot(rod.B * kt, u))
    flux = [y[i, 9:12] @ y[i, 3:6] + (rod.B * y[i, 0:3]) @ y[i, 6:9] for i in (0, -1)]
    return de - (flux[1] - flux[0])


def identity(seed=1):
    rng = np.random.default_rng(seed)
    print("variant     N   power defect / |dE/dt parts|   pose-rate defect (complex step, scaled)")
    for variant in ("box", "geometric", "conjugate"):
        for N in (8, 16, 32):
            rod = Rod(N)
            y, kt, u, vr, wr = random_motion(variant, rod, rng, scale=0.2)
            yb = 0.5 * (y[1:] + y[:-1])
            size = rod.ds * np.sum(np.abs(rod.m * _dot(yb[:, 3:6], vr))
                                   + np.abs(_dot(yb[:, 6:9], rod.J * wr))
                                   + np.abs(_dot(rod.B * kt, u)))
            pd = power_defect(variant, rod, y, kt, u, vr, wr)
            print(f"{variant:10s} {N:3d}   {pd / size:12.2e}                 "
                  f"{pose_rate_defect(rod, y, kt, u):10.2e}")


def pose_rate_defect(rod, y, kt, u, h=1e-30):
    """How far the far end's rebuilt motion is from its nodal velocities, scaled:
    max(|ṙ_N − v_pred|/(1 + max|v|), |ω_N^rebuilt − ω_pred|/(1 + max|ω|)). ṙ_N and Ṙ_N are the
    complex-step derivatives of the rebuild (s = 0 held at the origin) along k̃̇ = u; the nodal
    prediction removes the rigid motion that node 0's velocities v_0, ω_0 give the whole rod."""
    rc, qc = far_pose(rod, kt + 1j * h * u)
    r, q = rc.real, qc.real
    rdot, qdot = rc.imag / h, qc.imag / h
    q_inv = np.array([q[0], *(-q[1:])])
    w_rebuilt = 2.0 * quat_mul(q_inv, qdot)[1:]
    v0, w0 = y[0, 3:6], y[0, 6:9]
    v_pred = rotate(q, y[-1, 3:6]) - v0 - np.cross(w0, r)
    w_pred = y[-1, 6:9] - rotate(q_inv, w0)
    return max(np.abs(rdot - v_pred).max() / (1.0 + np.abs(y[:, 3:6]).max()),
               np.abs(w_rebuilt - w_pred).max() / (1.0 + np.abs(y[:, 6:9]).max()))


def centerline(rod, kt):
    """Nodal positions (N+1, 3) [m] rebuilt from k̃ (far_pose's maps, every node)."""
    q = np.array([1.0, 0.0, 0.0, 0.0])
    r = [np.zeros(3)]
    for x in 0.5 * rod.ds * kt:
        s = 1.0 + x @ x
        r.append(r[-1] + rod.ds * rotate(q, np.array([x[1], -x[0], 1.0]) / s))
        q = quat_mul(q, np.concatenate([[1.0], x]) / np.sqrt(s))
    return np.array(r)


def order(ns, dt, t_end, ends, bend):
    """Space order: the mid-rod position r(L/2, t_end) at N, 2N, 4N, per variant, and the
    conjugate minus box difference (both must tend to the same rod at O(ds²))."""
    mids = {}
    for variant in ("box", "conjugate"):
        for N in ns:
            _, _, _, sim = run(variant, N, dt, t_end, ends, 0.0, bend)
            mids[variant, N] = centerline(sim.rod, sim.kt)[N // 2]
    for variant in ("box", "conjugate"):
        e = [np.linalg.norm(mids[variant, a] - mids[variant, b]) for a, b in zip(ns, ns[1:])]
        rates = [math.log2(e0 / e1) for e0, e1 in zip(e, e[1:])]
        print(f"{variant:10s} |r(N) − r(2N)| at L/2:", " ".join(f"{x:.3e}" for x in e),
              " observed order", " ".join(f"{x:.2f}" for x in rates))
    dif = [np.linalg.norm(mids["conjugate", n] - mids["box", n]) for n in ns]
    print("conjugate − box at L/2:", " ".join(f"{x:.3e}" for x in dif), " ratios",
          " ".join(f"{a / b:.2f}" for a, b in zip(dif, dif[1:])))


def flapping(N, dt, t_end, follower=25.0, amplitude=1.0, variants=("box", "conjugate")):
    """The FF scene without drag: the package's clamped–clamped base state (slack 0.3, box
    rows) under the follower load, kicked in plane by a pulse; per variant the energy balance,
    the pose error and the largest compression and c|f̄3|/GJ reached (the cell law's twist
    entry GJ + 2c f̄3 must stay positive)."""
    from rodfmu.base_state import base_state
    y0 = base_state("FF", 0.3, N=N).state
    print(f"FF base state, follower {follower} N/m, pulse {amplitude} N/m, no drag, {t_end} s")
    print("variant     N   dt      max|E-E0-W+D| [J]  max far-pose error  W [J]   min f3 [N]  "
          "2c|f3|/GJ")
    for variant in variants:
        try:
            e, p, w, sim = run(variant, N, dt, t_end, "CC", amplitude, 0.0, follower, y0)
        except RuntimeError as err:
            print(f"{variant:10s} {N:3d}  {dt:6.4f}  failed: {err}")
            continue
        f3 = sim.f3_min
        print(f"{variant:10s} {N:3d}  {dt:6.4f}  {e:12.3e}     {p:12.3e}      {w:8.4f}  "
              f"{f3:9.1f}   {2 * sim.rod.c * abs(min(f3, 0.0)) / sim.rod.B[2]:.3f}", flush=True)


def modes(N, variants, dt=1e-4):
    """Eigenvalues λ [1/s] of the semi-discrete rod linearised about the released state after
    0.011 s, from the backward-Euler step map: λ = (1 − 1/μ)/dt for each eigenvalue μ of
    ∂X_{n+1}/∂X_n, X = (k̃, v, ω) (central differences; |μ| < 1e-3, the constraints, dropped)."""
    for variant in variants:
        rod = Rod(N)
        base = ThetaStep(variant, rod, "CC", released(rod, "CC", 0.3), pulse(0.0))
        base.theta = 1.0
        for h in (0.01, 1e-3, dt):                           # f consistent, then small steps
            base.step(h)
        y0 = base.y.copy()

        def pack(y, k):
            return np.concatenate([k.ravel(), y[:, 3:9].ravel()])

        def advance(x):
            s = ThetaStep(variant, rod, "CC", y0, pulse(0.0))
            s.theta = 1.0
            s.kt = x[:3 * N].reshape(N, 3).copy()
            s.y = y0.copy()
            s.y[:, 3:9] = x[3 * N:].reshape(N + 1, 6)
            s.step(dt, tol=1e-13)
            return pack(s.y, s.kt)
        x0 = pack(y0, base.kt)
        phi = np.empty((x0.size, x0.size))
        for i in range(x0.size):
            h = 1e-6 * (1.0 + abs(x0[i]))
            xp, xm = x0.copy(), x0.copy()
            xp[i] += h
            xm[i] -= h
            phi[:, i] = (advance(xp) - advance(xm)) / (2 * h)
        mu = np.linalg.eigvals(phi)
        lam = (1.0 - 1.0 / mu[np.abs(mu) > 1e-3]) / dt
        lam = lam[np.argsort(-np.abs(lam))]
        print(f"{variant:10s} N = {N}: largest |λ| [1/s]",
              " ".join(f"{z.real:.3g}{z.imag:+.3g}j" for z in lam[:6]),
              f"; Re λ from {lam.real.min():.3g} to {lam.real.max():.3g}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--identity", action="store_true")
    ap.add_argument("--ns", type=int, nargs="*", default=[12, 24])
    ap.add_argument("--dts", type=float, nargs="*", default=[0.02, 0.01])
    ap.add_argument("--t-end", type=float, default=1.0)
    ap.add_argument("--ends", default="CC")
    ap.add_argument("--amplitude", type=float, default=0.0)
    ap.add_argument("--bend", type=float, default=0.3)
    ap.add_argument("--order", action="store_true")
    ap.add_argument("--variants", nargs="*", default=["box", "geometric", "conjugate"])
    ap.add_argument("--flapping", action="store_true")
    ap.add_argument("--modes", action="store_true")
    ap.add_argument("--follower", type=float, default=25.0)
    ap.add_argument("--damping", type=float, default=DAMPING)
    args = ap.parse_args()
    if args.modes:
        for N in args.ns:
            modes(N, args.variants)
        return
    if args.flapping:
        for N in args.ns:
            flapping(N, args.dts[0], args.t_end, args.follower, max(args.amplitude, 1.0),
                     args.variants)
        return
    if args.order:
        order(args.ns, args.dts[0], args.t_end, args.ends, args.bend)
        return
    if args.identity:
        identity()
        return
    print(f"released rod, ends {args.ends}, bend {args.bend} 1/m, pulse {args.amplitude} N/m, "
          f"{args.t_end} s, θ = 1/2 + {args.damping} dt")
    print("variant     N   dt      max|E-E0-W+D| [J]  max far-pose error  D [J]      Newton")
    for variant in args.variants:
        for N in args.ns:
            for dt in args.dts:
                e, p, w, sim = run(variant, N, dt, args.t_end, args.ends, args.amplitude, args.bend,
                                  damping=args.damping)
                print(f"{variant:10s} {N:3d}  {dt:6.4f}  {e:12.3e}       {p:12.3e}      "
                      f"{sim.loss:9.3e}  {sim.newton}", flush=True)


if __name__ == "__main__":
    main()
