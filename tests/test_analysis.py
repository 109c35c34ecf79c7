"""rodfmu.analysis on synthetic signals whose frequencies, flip times and rates are known exactly.

Every tolerance is derived from the signal (the comment next to it says how), not tuned.
Notation: A amplitude, ω angular frequency, dt sample step, n number of settled cycles.
A bound used repeatedly: the least-squares slope of crossing time against cycle count, over n
cycles whose crossing times each err by at most ε, errs by at most ~3ε/n (Σ|k−k̄| / Σ(k−k̄)²).
"""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.signal import sawtooth

from rodfmu.analysis import (NoOscillationError, bisect_onset, dominant_frequency, growth_rate,
                             phase_portrait, plot_limit_cycle, swirl_and_flip_rates)

OMEGA = 2 * math.pi * 1.3          # [rad/s]
PERIOD = 2 * math.pi / OMEGA
DT = 0.005                         # ≈ 154 samples per period
T = np.arange(0.0, 30.0, DT)       # ≈ 39 periods


# --- dominant_frequency ---------------------------------------------------------------------
def test_pure_sine():
    est = dominant_frequency(T, 2.0 * np.sin(OMEGA * T + 0.3) + 0.7)
    # The crossing fit is a line through the samples within the band |y| < 0.1 A, where the
    # sine departs from its tangent by at most (0.1)^3/6 A: each crossing errs by at most
    # 1.7e-4/ω ≈ 2.7e-5 T, so the period by 3·2.7e-5/n ≈ 2.2e-6 (n ≥ 37); 1e-5 keeps margin.
    assert est.period == pytest.approx(PERIOD, rel=1e-5)
    assert est.omega == pytest.approx(OMEGA, rel=1e-5)
    # 64 phase bins average the sine over 1/64 of a cycle and may miss the crest by half a bin:
    # amplitude low by at most 1 − cos(π/64) + (π/64)²/6 ≈ 1.6e-3.
    assert est.amplitude == pytest.approx(2.0, rel=2e-3)
    assert est.mean == pytest.approx(0.7, abs=2e-3 * 2.0)
    assert not est.fft_disagrees
    # Hann + 8x zero padding + log-parabola: far below a quarter bin (1/(4·30 s)) for one tone.
    assert abs(est.omega_fft - OMEGA) < 2 * math.pi * 0.25 / 30.0
    assert est.n_cycles >= 35


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_sine_with_noise(seed):
    sigma = 0.1                                    # SNR 10 (amplitude 1)
    rng = np.random.default_rng(seed)
    est = dominant_frequency(T, np.sin(OMEGA * T) + sigma * rng.standard_normal(T.size))
    # Each crossing time jitters by at most σ/(Aω) ≈ 0.012 s in std (one sample's worth; the
    # band fit averages several); the slope over n ≈ 37 up + 37 down crossings has std
    # σ_t·√(12/(2n(n²−1))) ≈ 1.3e-4 s ≈ 1.7e-4 T. Tolerance: 5 std, 8.6e-4.
    assert est.period == pytest.approx(PERIOD, rel=8.6e-4)
    assert not est.fft_disagrees
    # The noise does not look like a transient: the whole record (minus the half period the
    # moving mean trims and the first partial cycle) is settled.
    assert est.t_transient < 2 * PERIOD


def test_settling_transient_is_discarded():
    # Amplitude settles as 1 − 0.8 e^{−t/τ} while the frequency settles as ω(1 + 0.3 e^{−t/τ}):
    # a limit cycle whose frequency depends on its amplitude, as in flapping.
    tau = 3.0
    phase = OMEGA * T + 0.3 * OMEGA * tau * (1 - np.exp(-T / tau))
    est = dominant_frequency(T, (1 - 0.8 * np.exp(-T / tau)) * np.sin(phase))
    # After the reported transient end the instantaneous frequency lies in
    # [ω, ω(1 + 0.3 e^{−t_tr/τ})], so the estimate must too (plus the 1e-5 crossing error).
    excess = 0.3 * math.exp(-est.t_transient / tau)
    assert -1e-5 <= est.omega / OMEGA - 1.0 <= excess + 1e-5
    # The transient was really cut where the amplitude had settled: at t_tr the envelope is
    # short of 1 by at most about settle_rtol = 2 %; allow twice that, since a cycle's RMS
    # averages the envelope over a cycle and, in the transient, the one-period moving mean
    # (final period) leaks ~1 % of the faster early cycles. Then the frequency excess is
    # ≤ 0.3/0.8 · 4 % = 1.5 %, half of the 3 % (0.3 τ/30 s) of the whole record.
    assert 0.8 * math.exp(-est.t_transient / tau) <= 2 * 0.02
    assert est.amplitude == pytest.approx(1.0, abs=0.8 * math.exp(-est.t_transient / tau) + 2e-3)


def test_van_der_pol_limit_cycle_with_growth_from_rest():
    # A real non-sinusoidal limit cycle (μ = 3), started near the unstable origin: its
    # amplitude grows, then settles. Oracle: the period of upward crossings found by the
    # integrator's event location on its dense output (rtol 1e-11), independent of the
    # sampled signal the extractor sees.
    mu = 3.0

    def rhs(_, y):
        return [y[1], mu * (1 - y[0] ** 2) * y[1] - y[0]]

    def event(_, y):
        return y[0]
    event.direction = 1
    sol = solve_ivp(rhs, (0, 200), [0.01, 0.0], method="DOP853", rtol=1e-11, atol=1e-12,
                    dense_output=True, events=event)
    period = np.diff(sol.t_events[0])[-1]
    t = np.arange(0.0, 200.0, 0.01)
    est = dominant_frequency(t, sol.sol(t)[0])
    # The waveform is periodic, so a consistent crossing rule has a constant error per cycle
    # that cancels in the period; what remains is the sample-set variation of the band fit,
    # bounded by one sample of 0.01 s per crossing: 3·0.01/n/T with n ≥ 15 → 2.3e-4.
    assert est.period == pytest.approx(period, rel=3 * 0.01 / 15 / period)
    assert est.t_transient >= sol.t_events[0][0]   # the growth from rest was discarded
    assert est.n_cycles >= 15
    assert est.amplitude == pytest.approx(2.02, abs=0.01)   # van der Pol amplitude ≈ 2.02 at μ = 3
    assert not est.fft_disagrees


def test_non_sinusoidal_periodic_signal():
    # Asymmetric triangle (slow rise, fast fall) plus a second harmonic: a sawtooth-like
    # limit cycle whose period is exactly 2π/ω.
    x = sawtooth(OMEGA * T, 0.85) + 0.3 * np.sin(2 * OMEGA * T + 1.0)
    est = dominant_frequency(T, x)
    # Constant-per-cycle crossing bias cancels; the band fit's sample-set variation is at most
    # one sample dt per crossing: 3·dt/n/T with n ≥ 35.
    assert est.period == pytest.approx(PERIOD, rel=3 * DT / 35 / PERIOD)
    assert not est.fft_disagrees


@pytest.mark.parametrize("mean", [
    pytest.param(lambda t: 0.05 * t, id="ramp"),
    pytest.param(lambda t: 0.5 * np.sin(0.05 * OMEGA * t) + 0.05 * t, id="slow-sine+ramp"),
    pytest.param(lambda t: 0.5 * np.sin(0.1 * OMEGA * t + 1.0), id="4-cycles-per-record"),
])
def test_slowly_varying_mean(mean):
    est = dominant_frequency(T, np.sin(OMEGA * T) + mean(T))
    # The one-period moving mean follows a mean m(t) up to m''T²/24; for 0.5 sin(νt) with
    # νT = 0.1·2π that residual is ≤ 8e-3 A and drifts at rate ≤ 8e-3 A ν, moving crossings at
    # ≤ 8e-3 ν/ω = 8e-4 of the period per period. Tolerance 1e-3.
    assert est.period == pytest.approx(PERIOD, rel=1e-3)
    assert est.amplitude == pytest.approx(1.0, rel=1e-2)


def test_fft_check_flags_crossings_at_a_harmonic():
    # sin θ + 0.9 sin 2θ crosses its mean 4 times per period (sin θ (1 + 1.8 cos θ) = 0),
    # so the crossings report 2ω while the strongest spectral line is ω: flagged.
    est = dominant_frequency(T, np.sin(OMEGA * T) + 0.9 * np.sin(2 * OMEGA * T))
    assert est.fft_disagrees
    assert est.omega_fft == pytest.approx(OMEGA, rel=1e-3)


@pytest.mark.parametrize("x", [
    pytest.param(np.full(T.size, 3.0), id="constant"),
    pytest.param(np.exp(-T), id="monotone-decay"),
    pytest.param(np.exp(0.15 * T) * np.sin(OMEGA * T), id="still-growing"),
])
def test_no_settled_oscillation_raises(x):
    with pytest.raises(NoOscillationError):
        dominant_frequency(T, x)


@pytest.mark.parametrize("t, x, match", [
    (np.arange(5.0), np.arange(5.0), "at least"),
    (T, T[:-1], "equal length"),
    (T[::-1], T, "increasing"),
    (T, np.where(T > 1, np.nan, 0.0), "finite"),
])
def test_bad_input_is_a_clear_error(t, x, match):
    with pytest.raises(ValueError, match=match):
        dominant_frequency(t, x)


def test_uneven_sampling():
    rng = np.random.default_rng(3)
    t = np.sort(rng.uniform(0.0, 30.0, 8000))
    est = dominant_frequency(t, np.sin(OMEGA * t))
    # Linear interpolation onto an even grid errs by ≤ ω² g²/8 (g the largest gap), moving
    # each crossing by ≤ ε = ω g²/8; with the 3ε/n bound (n ≥ 35) the period errs by
    # ≤ 3 ε/(n T).
    eps = OMEGA * np.diff(t).max() ** 2 / 8
    assert est.period == pytest.approx(PERIOD, rel=3 * eps / (35 * PERIOD))


# --- swirl and flips ------------------------------------------------------------------------
FLIPS = np.array([3.0, 7.5, 11.0, 16.2, 20.0, 26.5])
DELTA = 0.05                       # flip duration scale [s]


def _swirl_signal(t, flips, omega=2.0, wiggle=0.1):
    """ω3 = Ω (1 + wiggle·sin 3t) Π_k tanh((t − t_k)/δ): sign changes exactly at the t_k."""
    sign = np.prod(np.tanh((t[:, None] - flips[None, :]) / DELTA), axis=1)
    return omega * (1 + wiggle * np.sin(3.0 * t)) * sign


def test_flip_times_and_directions_exact_signal():
    t = np.arange(0.0, 30.0, 0.002)
    res = swirl_and_flip_rates(t, _swirl_signal(t, FLIPS))
    assert res.n_flips == FLIPS.size
    # Before t_0 every factor is −1 (six of them): ω3 > 0, so the first flip goes to negative.
    assert list(res.flip_directions) == [-1, 1, -1, 1, -1, 1]
    # Near a flip ω3 ≈ ±Ω(t − t_k)/δ, odd about t_k to O((t−t_k)³): the band fit is exact
    # up to the sampling asymmetry, far below dt.
    np.testing.assert_allclose(res.flip_times, FLIPS, atol=0.002)


@pytest.mark.parametrize("seed", [0, 1])
def test_flips_with_noise_do_not_multiply(seed):
    t = np.arange(0.0, 30.0, 0.002)
    rng = np.random.default_rng(seed)
    w = _swirl_signal(t, FLIPS) + 0.1 * rng.standard_normal(t.size)   # σ = 5 % of Ω
    res = swirl_and_flip_rates(t, w)
    assert res.n_flips == FLIPS.size
    # The flip time is clamped inside the band crossing, which spans h/(Ω/δ) on each side of
    # the zero, h = 0.25 Ω by default (> 4σ): error ≤ 0.25 δ·(1 + wiggle) + dt.
    np.testing.assert_allclose(res.flip_times, FLIPS, atol=0.25 * DELTA * 1.1 + 0.002)


def test_flip_rate_and_swirl_rate_regular_flips():
    period = 8.0                                # flips every 4 s, a full swirl-flip cycle 8 s
    flips = np.arange(2.0, 38.0, period / 2)
    t = np.arange(0.0, 40.0, 0.002)
    omega, azimuth_rate = 2.0, 0.7
    w = _swirl_signal(t, flips, omega=omega, wiggle=0.0)
    # The mid-span point turns about e3 at ±0.7 rad/s with the swirl direction (radius 0.3 m).
    phi = np.concatenate(([0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(t)))) * azimuth_rate / omega
    r_mid = np.column_stack((0.3 * np.cos(phi), 0.3 * np.sin(phi), np.full(t.size, 0.1)))
    res = swirl_and_flip_rates(t, w, r_mid=r_mid)
    # ω2 = 2π / (time between flips of the same direction) = 2π/8 exactly.
    assert res.omega2 == pytest.approx(2 * math.pi / period, rel=1e-6)
    assert res.mean_flip_interval == pytest.approx(period / 2, rel=1e-6)
    # ω1 = mean |ω3| = Ω (1 − (dip area of 1 − |tanh| per flip = 2δ ln 2)·n_flips / duration).
    dip = 2 * DELTA * math.log(2.0) * flips.size / 40.0
    assert res.omega1 == pytest.approx(omega * (1 - dip), rel=1e-4)
    assert res.omega1_geometric == pytest.approx(azimuth_rate * (1 - dip), rel=1e-4)


def test_steady_swirl_without_flips():
    t = np.arange(0.0, 10.0, 0.01)
    res = swirl_and_flip_rates(t, np.full(t.size, -1.5) + 0.05 * np.sin(7 * t))
    assert res.n_flips == 0
    assert math.isnan(res.omega2)
    # |∫ω3 dt| / duration for a signal that keeps its sign is its mean magnitude, exactly
    # 1.5 − 0.05 (1 − cos 7τ)/(7τ) over [0, τ]; the trapezoidal rule errs by ~(7 dt)²/12.
    tau = t[-1]
    assert res.omega1 == pytest.approx(1.5 - 0.05 * (1 - math.cos(7 * tau)) / (7 * tau),
                                       rel=1e-5)


# --- growth rate ----------------------------------------------------------------------------
@pytest.mark.parametrize("rate, offset", [(-0.2, 0.3), (0.1, 0.0), (-0.5, 5.0), (0.02, -1.0)])
def test_growth_rate_of_exponential_envelope(rate, offset):
    est = growth_rate(T, np.exp(rate * T) * np.sin(OMEGA * T + 0.4) + offset)
    # Each envelope sample is the vertex of a least-squares parabola a + bθ² through the
    # middle half (|θ| ≤ W = π/4) of a half cycle of cos θ: the quartic term biases the vertex
    # by −0.0857 W⁴/24 ≈ −1.4e-3 (cancels in the log slope) and a window edge moving by one
    # sample (ω dt = 0.04 rad) changes that bias by ≤ 4·3.6e-3 W³·0.04 ≈ 3e-4 =: ε. The log
    # slope over a span S of envelope samples then errs by ≤ 3ε/S.
    span = est.peak_times[-1] - est.peak_times[0]
    assert est.rate == pytest.approx(rate, abs=3 * 3e-4 / span)
    assert est.peak_amplitudes.size >= 10


@pytest.mark.parametrize("rate", [0.1, -0.1])
def test_growth_rate_with_noise(rate):
    rng = np.random.default_rng(7)
    x = np.exp(rate * T) * np.sin(OMEGA * T) + 0.01 * rng.standard_normal(T.size)
    est = growth_rate(T, x)
    # Peaks below 10 σ are not used and the parabola averages ~77 samples, so the envelope
    # errors are nearly unbiased and independent: the truth lies within 5 standard errors.
    assert abs(est.rate - rate) < 5 * est.stderr
    assert est.stderr < 0.02 * abs(rate)        # and the test has teeth


def test_growth_rate_needs_an_oscillation():
    with pytest.raises(NoOscillationError):
        growth_rate(T, np.exp(-T))


# --- bisection ------------------------------------------------------------------------------
def test_bisect_onset_brackets_a_known_threshold():
    calls = []

    def unstable(F):
        calls.append(F)
        return F > 1.2345
    res = bisect_onset(unstable, 0.5, 4.0, rtol=1e-3)
    assert res.lo <= 1.2345 < res.hi
    assert res.hi - res.lo <= 1e-3 * res.estimate
    # two end checks + ceil(log2(3.5 / (1e-3 · 1.2345))) = 12 halvings
    assert len(calls) == 2 + math.ceil(math.log2(3.5 / (1e-3 * 1.2345)))
    assert [f for f, _ in res.evaluations] == calls


@pytest.mark.parametrize("lo, hi, match", [(2.0, 4.0, "lower lo"), (0.1, 1.0, "raise hi"),
                                           (3.0, 1.0, "lo < hi")])
def test_bisect_onset_rejects_bad_brackets(lo, hi, match):
    with pytest.raises(ValueError, match=match):
        bisect_onset(lambda F: F > 1.2345, lo, hi)


# --- phase portraits ------------------------------------------------------------------------
def test_phase_portrait_of_sine_is_a_circle():
    x, v = phase_portrait(T, np.sin(OMEGA * T))
    # np.gradient is second order: dx/dt errs by (ω dt)²/6 ≈ 2.8e-4 relative inside,
    # first order (ω dt/2 ≈ 2e-2) at the two end samples, which are excluded.
    r = np.hypot(x, v / OMEGA)[1:-1]
    np.testing.assert_allclose(r, 1.0, atol=(OMEGA * DT) ** 2 / 6 * 1.01)


def test_plot_limit_cycle_writes_png(tmp_path):
    path = tmp_path / "cycle.png"
    fig = plot_limit_cycle(T, np.sin(OMEGA * T), t_start=5.0, path=path, labels=("x", "v"),
                           title="sine")
    assert path.stat().st_size > 1000
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert fig.axes[0].get_xlabel() == "x"
