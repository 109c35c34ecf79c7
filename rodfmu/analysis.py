"""Analysis of rod outputs: frequencies, swirl and flip rates, growth rates, onset of flapping.

Pure numpy/scipy on recorded time series (``sim.results``); nothing here runs the solver.

- :func:`dominant_frequency`: frequency of a periodic output from zero crossings (of the
  signal minus its local mean), after discarding a transient detected automatically, with
  an FFT cross-check.
- :func:`swirl_and_flip_rates`: swirl rate ω1 and flip rate ω2 of a swirling clamped–clamped
  rod from ``omega3_mid`` (paper Figs. 4–7).
- :func:`growth_rate`: exponential growth/decay rate of an oscillation envelope (stable or
  unstable?), and :func:`bisect_onset`: the time-stepper half of the F_cr method.
- :func:`phase_portrait`, :func:`plot_limit_cycle`: limit cycles (paper Fig. 8).

Signals must be sampled finely (many samples per cycle); they may be sampled unevenly,
in which case they are linearly interpolated onto an even grid.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable, Optional, Sequence

import numpy as np

if TYPE_CHECKING:                        # matplotlib is imported when a plot is made
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

HYSTERESIS = 0.1       # default band of the zero-crossing trigger, fraction of the half range
NOISE_BAND = 4.0       # the band is at least this many noise standard deviations wide
SETTLE_RTOL = 0.02     # cycle amplitudes within 2 % of the final ones count as settled
MIN_CYCLES = 3         # fewest settled cycles a frequency is measured on
FFT_PAD = 8            # zero padding of the FFT check (finer grid for the peak refinement)
FFT_AGREE_BINS = 0.25  # FFT and crossings agree within a quarter of an FFT bin (or rtol)
MIN_SAMPLES = 16
PEAK_WINDOW = 0.25     # envelope peaks: parabola through the middle half of each half cycle
PEAK_SNR = 10.0        # ... and only peaks at least 10 noise standard deviations high
PHASE_BINS = 64        # bins of the phase-averaged waveform (amplitude of the limit cycle)


class NoOscillationError(ValueError):
    """The signal does not oscillate (or not long enough, or does not settle) for the estimate."""


@dataclass(frozen=True)
class FrequencyEstimate:
    """Result of :func:`dominant_frequency`.

    Attributes
    ----------
    omega : float
        Angular frequency [rad/s] from the zero crossings of the settled part.
    period : float
        2π/omega [s].
    amplitude : float
        Half the peak-to-peak height of the phase-averaged settled cycle [unit of x].
    mean : float
        Mean of x over the settled cycles [unit of x].
    t_transient : float
        Time [s] at which the settled part starts (start of the first settled cycle).
    n_cycles : int
        Number of settled cycles the estimate uses.
    period_spread : float
        Standard deviation of the individual settled cycle periods [s] (0 for a strictly
        periodic signal; large for a quasi-periodic one).
    omega_fft : float
        Angular frequency [rad/s] of the largest FFT peak of the settled part (Hann window,
        zero padding, quadratic interpolation of the log magnitude).
    fft_disagrees : bool
        True when |omega_fft − omega| exceeds max(agree_rtol·omega, a quarter of an FFT bin).
    """
    omega: float
    period: float
    amplitude: float
    mean: float
    t_transient: float
    n_cycles: int
    period_spread: float
    omega_fft: float
    fft_disagrees: bool


@dataclass(frozen=True)
class SwirlFlipRates:
    """Result of :func:`swirl_and_flip_rates` (definitions in its docstring).

    omega1 [rad/s] swirl rate from omega3_mid; omega1_geometric [rad/s] from the azimuth of
    the mid-span point about the axis (nan without r_mid); omega2 [rad/s] flip rate;
    flip_times [s] and flip_directions (+1: ω3 from negative to positive, −1: the reverse);
    mean_flip_interval [s] between consecutive flips; hysteresis [rad/s] used.
    """
    omega1: float
    omega1_geometric: float
    omega2: float
    flip_times: np.ndarray
    flip_directions: np.ndarray
    mean_flip_interval: float
    hysteresis: float

    @property
    def n_flips(self) -> int:
        return int(self.flip_times.size)


@dataclass(frozen=True)
class GrowthRate:
    """Result of :func:`growth_rate`.

    rate [1/s] (> 0 growing, < 0 decaying) of the envelope A(t) ∝ exp(rate·t); stderr [1/s]
    its standard error from the fit residuals; peak_times [s] and peak_amplitudes
    [unit of x]: the envelope samples that were fitted.
    """
    rate: float
    stderr: float
    peak_times: np.ndarray
    peak_amplitudes: np.ndarray


@dataclass(frozen=True)
class OnsetBracket:
    """Result of :func:`bisect_onset`: stable at ``lo``, unstable at ``hi``, ``estimate`` =
    their midpoint; ``evaluations`` lists every (value, is_unstable) tried, in order."""
    lo: float
    hi: float
    estimate: float
    evaluations: list = field(default_factory=list)


# --- checks and small signal tools ------------------------------------------------------------
def _checked(t, x, name: str = "x"):
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    if t.ndim != 1 or x.ndim != 1 or t.shape != x.shape:
        raise ValueError(f"t and {name} must be 1-D arrays of equal length, got shapes "
                         f"{t.shape} and {x.shape}")
    if t.size < MIN_SAMPLES:
        raise ValueError(f"{name} needs at least {MIN_SAMPLES} samples, got {t.size}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(x))):
        raise ValueError(f"t and {name} must be finite")
    if np.any(np.diff(t) <= 0.0):
        raise ValueError("t must be strictly increasing")
    return t, x


def _after(t, x, t_start, t_stop=None):
    """The samples with t_start <= t <= t_stop (either bound may be None)."""
    if t_start is None and t_stop is None:
        return t, x
    keep = np.ones(t.size, bool)
    if t_start is not None:
        keep &= t >= t_start
    if t_stop is not None:
        keep &= t <= t_stop
    if keep.sum() < MIN_SAMPLES:
        raise ValueError(f"the window t_start = {t_start!r}, t_stop = {t_stop!r} [s] leaves "
                         f"fewer than {MIN_SAMPLES} samples of the record [{t[0]:g}, {t[-1]:g}] s")
    return t[keep], x[keep]


def _even(t, x):
    """(t, x, dt) on an even grid: unchanged if already even, else linear interpolation."""
    dt = float(np.median(np.diff(t)))
    if np.max(np.abs(np.diff(t) - dt)) <= 1e-6 * dt:
        return t, x, dt
    te = t[0] + dt * np.arange(int(math.floor((t[-1] - t[0]) / dt + 1e-9)) + 1)
    return te, np.interp(te, t, x), dt


def _noise_sigma(x) -> float:
    """Noise standard deviation from second differences (a smooth signal barely has any):
    var(x[i-1] − 2x[i] + x[i+1]) = 6σ² for white noise; median absolute deviation for robustness."""
    d2 = np.diff(x, 2)
    return float(np.median(np.abs(d2 - np.median(d2))) / 0.6745 / math.sqrt(6.0))


def _fft_peak(y, dt) -> float:
    """Frequency [Hz] of the largest spectral peak of y (Hann window, zero padding, quadratic
    interpolation of the log magnitude around the peak); peaks below 2 cycles per record are
    ignored (the window's leakage of the mean lives there)."""
    n = y.size
    nfft = FFT_PAD * (1 << int(math.ceil(math.log2(n))))
    mag = np.abs(np.fft.rfft((y - y.mean()) * np.hanning(n), n=nfft))
    kmin = max(1, int(math.ceil(2.0 * nfft / n)))
    if kmin >= mag.size - 2:
        raise NoOscillationError("record too short for a spectral estimate (< 2 cycles)")
    k = kmin + int(np.argmax(mag[kmin:-1]))
    a, b, c = np.log(mag[k - 1:k + 2] + 1e-300)
    den = a - 2.0 * b + c
    delta = 0.5 * (a - c) / den if den < 0.0 else 0.0
    return (k + delta) / (nfft * dt)


def _moving_mean(x, width: int):
    """Centred boxcar mean over ``width`` samples, 'valid' part; returns (mean, offset) with
    mean[i] centred on sample offset + i. Over one period it removes a periodic signal."""
    width = max(1, min(int(width), x.size))
    c = np.concatenate(([0.0], np.cumsum(x)))
    return (c[width:] - c[:-width]) / width, width // 2


def _detrended(t, x, dt, period):
    """(t, x − local mean over one period, local mean), trimmed by half a period at each end."""
    m, off = _moving_mean(x, int(round(period / dt)))
    sl = slice(off, off + m.size)
    return t[sl], x[sl] - m, m


def _band(y, hysteresis: float) -> float:
    """Trigger band: a fraction of the half range of the last third (the settled part, if any),
    widened to NOISE_BAND standard deviations of the noise."""
    tail = y[-max(MIN_SAMPLES, y.size // 3):]
    half_range = 0.5 * (np.percentile(tail, 99.5) - np.percentile(tail, 0.5))
    return max(hysteresis * half_range, NOISE_BAND * _noise_sigma(y))


def _crossings(t, y, band: float):
    """Crossings of zero with hysteresis: y must go from below −band to above +band (or back).

    Returns (times, directions, brackets). Each time is the root of a least-squares line
    through the samples from the last one outside the band before to the first one outside it
    after (two points: linear interpolation); noise inside the band does not add crossings.
    """
    side = np.where(y > band, 1, np.where(y < -band, -1, 0))
    idx = np.flatnonzero(side)
    if idx.size < 2:
        return np.empty(0), np.empty(0, dtype=int), np.empty((0, 2), dtype=int)
    s = side[idx]
    ch = np.flatnonzero(s[1:] != s[:-1])
    lo, hi = idx[ch], idx[ch + 1]
    times = np.empty(ch.size)
    for n, (i, j) in enumerate(zip(lo, hi)):
        slope, icpt = np.polyfit(t[i:j + 1] - t[i], y[i:j + 1], 1)
        root = -icpt / slope if slope * s[ch[n] + 1] > 0 else 0.5 * (t[j] - t[i])
        times[n] = t[i] + min(max(root, 0.0), t[j] - t[i])
    return times, s[ch + 1].astype(int), np.column_stack((lo, hi))


# --- frequency ------------------------------------------------------------------------------
def dominant_frequency(t: Sequence[float], x: Sequence[float], *, t_start: Optional[float] = None,
                       settle_rtol: float = SETTLE_RTOL, hysteresis: float = HYSTERESIS,
                       min_cycles: int = MIN_CYCLES,
                       agree_rtol: float = 0.01) -> FrequencyEstimate:
    """Angular frequency of a periodic signal, after its transient, by zero crossings + FFT check.

    1. A rough period from the FFT sets the width of a moving mean; ``y = x − mean`` over one
       period removes a constant or slowly varying mean (and leaves a periodic signal periodic).
    2. Crossings of ``y = 0`` are found with a hysteresis trigger (band: ``hysteresis`` × half
       range, at least 4 noise standard deviations) and refined by a least-squares line
       through the samples across the band.
    3. Cycles run from one upward crossing to the next; a cycle's amplitude is √2 × its RMS.
       Going back from the end, cycles whose amplitude is within ``settle_rtol`` of the median
       of the last fifth are *settled*; the transient ends where the first of them starts.
    4. The period is the least-squares slope of crossing time against cycle count (upward and
       downward crossings, each with its own offset) over the settled cycles.
    5. The FFT check is run on the settled part; ``fft_disagrees`` flags a mismatch.

    Parameters
    ----------
    t : array (n,)
        Sample times [s], strictly increasing.
    x : array (n,)
        Signal, any unit.
    t_start : float, optional
        Ignore samples before this time [s] (e.g. a perturbation pulse).
    settle_rtol : float
        Relative tolerance on the cycle amplitude that defines "settled".
    hysteresis : float
        Trigger band as a fraction of the half range of y.
    min_cycles : int
        Fewest settled cycles needed.
    agree_rtol : float
        Relative tolerance of the FFT cross-check.

    Returns
    -------
    FrequencyEstimate

    Raises
    ------
    NoOscillationError
        Fewer than ``min_cycles`` settled cycles (no oscillation, too short a record, or an
        amplitude still growing or decaying at the end: see :func:`growth_rate`).
    """
    for name, value, lo, hi in (("settle_rtol", settle_rtol, 0.0, 1.0),
                                ("hysteresis", hysteresis, 0.0, 0.9),
                                ("agree_rtol", agree_rtol, 0.0, 1.0)):
        if not lo < value < hi:
            raise ValueError(f"{name} must be in ({lo}, {hi}), got {value!r}")
    if int(min_cycles) < 2:
        raise ValueError(f"min_cycles must be an integer >= 2, got {min_cycles!r}")
    t, x = _after(*_checked(t, x), t_start)
    t, x, dt = _even(t, x)
    if np.ptp(x) == 0.0:
        raise NoOscillationError("the signal is constant")
    # The moving mean spans the spectral period, not the crossing period: if the two differ
    # (crossings at a harmonic), a window of the crossing period would cancel the fundamental.
    rough = 1.0 / _fft_peak(x - np.polyval(np.polyfit(t - t[0], x, 1), t - t[0]), dt)
    ty, y, m = _detrended(t, x, dt, rough)
    est = _settled_cycles(ty, y, _band(y, hysteresis), settle_rtol, int(min_cycles))
    period = est["period"]
    k0, k1 = est["first"], est["last"]
    xs = (y + m)[k0:k1]
    f_fft = _fft_peak(y[k0:k1], dt)
    omega, omega_fft = 2.0 * math.pi / period, 2.0 * math.pi * f_fft
    tol = max(agree_rtol * omega, 2.0 * math.pi * FFT_AGREE_BINS / (ty[k1 - 1] - ty[k0]))
    return FrequencyEstimate(
        omega=omega, period=period, amplitude=_phase_amplitude(ty[k0:k1], y[k0:k1], period),
        mean=float(xs.mean()), t_transient=float(ty[k0]), n_cycles=est["n_cycles"],
        period_spread=est["spread"], omega_fft=omega_fft,
        fft_disagrees=bool(abs(omega_fft - omega) > tol))


def _settled_cycles(t, y, band, rtol, min_cycles) -> dict:
    times, dirs, brackets = _crossings(t, y, band)
    up = np.flatnonzero(dirs > 0)
    if up.size < min_cycles + 1:
        raise NoOscillationError(f"only {max(up.size - 1, 0)} full cycles found (need "
                                 f"{min_cycles}); run longer or check that the signal oscillates")
    # sample ranges of the cycles between consecutive upward crossings
    starts = np.searchsorted(t, times[up])
    amp = np.array([math.sqrt(2.0) * np.std(y[a:b]) for a, b in zip(starts[:-1], starts[1:])])
    ref = np.median(amp[-max(min_cycles, amp.size // 5):])
    # white noise of std σ moves √2·std(y) over M samples by about √(2/M)·σ: allow 3 of those
    jitter = 3.0 * math.sqrt(2.0) * _noise_sigma(y) / np.sqrt(np.diff(starts))
    ok = np.abs(amp - ref) <= rtol * ref + jitter
    first = amp.size
    while first > 0 and ok[first - 1]:
        first -= 1
    n_cycles = amp.size - first
    if n_cycles < min_cycles:
        raise NoOscillationError(
            f"the cycle amplitude did not settle to settle_rtol = {rtol:g}: only {n_cycles} "
            f"settled cycles at the end (need {min_cycles}); run longer, raise settle_rtol, or "
            "use growth_rate() for a growing or decaying oscillation")
    t0, t1 = times[up[first]], times[up[-1]]
    sel = (times >= t0 - 1e-12) & (times <= t1 + 1e-12)
    period = _period_fit(times[sel], dirs[sel])
    cyc = np.diff(times[up[first:]])
    return {"period": period, "n_cycles": int(n_cycles), "spread": float(np.std(cyc)),
            "first": int(starts[first]), "last": int(starts[-1])}


def _period_fit(times, dirs) -> float:
    """Least-squares period from t_k = c_dir + k·T, k counting crossings of one direction."""
    rows, rhs = [], []
    for col, d in enumerate((1, -1)):
        tk = times[dirs == d]
        for k, tt in enumerate(tk):
            rows.append([k, col == 0, col == 1])
            rhs.append(tt)
    sol, *_ = np.linalg.lstsq(np.array(rows, dtype=float), np.array(rhs), rcond=None)
    return float(sol[0])


def _phase_amplitude(t, y, period) -> float:
    """Half peak-to-peak of the cycle averaged over phase bins (noise averages out)."""
    n_bins = int(max(4, min(PHASE_BINS, round(period / (t[1] - t[0])) // 2)))
    phase = ((t - t[0]) / period) % 1.0
    b = np.minimum((phase * n_bins).astype(int), n_bins - 1)
    count = np.bincount(b, minlength=n_bins)
    wave = np.bincount(b, weights=y, minlength=n_bins)[count > 0] / count[count > 0]
    return float(0.5 * np.ptp(wave))


# --- swirl and flips ------------------------------------------------------------------------
def swirl_and_flip_rates(t: Sequence[float], omega3_mid: Sequence[float], *,
                         r_mid: Optional[np.ndarray] = None,
                         axis: Sequence[float] = (0.0, 0.0, 1.0),
                         hysteresis: Optional[float] = None,
                         t_start: Optional[float] = None) -> SwirlFlipRates:
    """Swirl rate ω1 and flip rate ω2 of a swirling rod (paper §III E–F, Figs. 4–7).

    Definitions (the paper gives none in formulas; these follow its text):

    - A **flip** is a reversal of the swirl direction, seen as a sign change of ``omega3_mid``
      (paper Fig. 5d). A flip counts only when ω3 passes from beyond ``−h`` to beyond ``+h`` (or
      back): noise and small wiggles near zero do not count. The flip time is the zero crossing.
    - **ω2, flip rate** [rad/s] = 2π / (mean time between flips *of the same direction*): the
      swirl-flip sequence is a relaxation oscillation (+swirl, flip, −swirl, flip) whose period
      holds two flips, so ω2 is the angular frequency of that oscillation, comparable with ω1.
      With only one flip of each direction, the period is taken as twice their interval.
      ``mean_flip_interval`` (≈ π/ω2) is returned too, for the other convention.
    - **ω1, swirl rate** [rad/s] = the time mean of |omega3_mid| over the swirl intervals,
      computed as Σ |∫ ω3 dt| over the intervals between flips divided by their total duration
      (robust to noise). The paper plots ω3 at mid-span "as a measure of the swirling frequency"
      (Fig. 5c caption), so ω1 taken from it is what its Figs. 6–7 can be compared with.
    - ``omega1_geometric`` [rad/s] (only with ``r_mid``): the mean rate at which the mid-span
      point turns about ``axis`` (e3, the end-to-end axis), Σ|Δφ| over the swirl intervals /
      their duration, φ its unwrapped azimuth. This is the swirl rate in the geometric sense;
      it equals ω1 only if the mid-span section turns rigidly with the shape about a tangent
      along e3, so the two are reported side by side rather than assumed equal.

    Parameters
    ----------
    t : array (n,)
        Sample times [s].
    omega3_mid : array (n,)
        ω·a3 at mid-span [rad/s].
    r_mid : array (n, 3), optional
        Mid-span position [m], global frame (``sim.results["r_mid"]``).
    axis : 3 floats
        Swirl axis (default e3).
    hysteresis : float, optional
        Trigger band h [rad/s]; default: the larger of 0.25 × median |ω3| and 4 noise
        standard deviations.
    t_start : float, optional
        Ignore samples before this time [s].
    """
    t, w = _checked(t, omega3_mid, "omega3_mid")
    keep = np.ones(t.size, bool) if t_start is None else t >= t_start
    t, w = _after(t, w, t_start)
    if hysteresis is None:
        h = max(0.25 * float(np.median(np.abs(w))), NOISE_BAND * _noise_sigma(w))
    elif not (isinstance(hysteresis, (int, float)) and hysteresis > 0.0):
        raise ValueError(f"hysteresis must be > 0 [rad/s], got {hysteresis!r}")
    else:
        h = float(hysteresis)
    if h == 0.0:
        raise NoOscillationError("omega3_mid is zero: the rod does not swirl")
    times, dirs, _ = _crossings(t, w, h)
    edges = np.concatenate(([t[0]], times, [t[-1]]))
    duration = t[-1] - t[0]
    omega1 = sum(abs(_integral(t, w, a, b)) for a, b in zip(edges[:-1], edges[1:])) / duration
    omega1_geo = math.nan
    if r_mid is not None:
        phi = _azimuth(np.asarray(r_mid, dtype=float)[keep], axis)
        turn = [abs(np.interp(b, t, phi) - np.interp(a, t, phi))
                for a, b in zip(edges[:-1], edges[1:])]
        omega1_geo = float(sum(turn) / duration)
    return SwirlFlipRates(omega1=float(omega1), omega1_geometric=omega1_geo,
                          omega2=_flip_rate(times, dirs),
                          flip_times=times, flip_directions=dirs,
                          mean_flip_interval=float(np.mean(np.diff(times))) if times.size > 1
                          else math.nan, hysteresis=h)


def _flip_rate(times, dirs) -> float:
    periods, weights = [], []
    for d in (1, -1):
        td = times[dirs == d]
        if td.size >= 2:
            periods.append((td[-1] - td[0]) / (td.size - 1))
            weights.append(td.size - 1)
    if periods:
        return float(2.0 * math.pi / np.average(periods, weights=weights))
    if times.size == 2:
        return float(2.0 * math.pi / (2.0 * (times[1] - times[0])))
    return math.nan


def _integral(t, y, a, b) -> float:
    """∫_a^b y dt with the trapezoidal rule on the samples, linear interpolation at a and b."""
    inside = (t > a) & (t < b)
    tt = np.concatenate(([a], t[inside], [b]))
    yy = np.concatenate(([np.interp(a, t, y)], y[inside], [np.interp(b, t, y)]))
    return float(np.sum(0.5 * (yy[1:] + yy[:-1]) * np.diff(tt)))


def _azimuth(r, axis):
    if r.ndim != 2 or r.shape[1] != 3:
        raise ValueError(f"r_mid must have shape (n, 3), got {r.shape}")
    e3 = np.asarray(axis, dtype=float)
    if e3.shape != (3,) or not np.linalg.norm(e3) > 0.0:
        raise ValueError(f"axis must be a nonzero 3-vector, got {axis!r}")
    e3 = e3 / np.linalg.norm(e3)
    e1 = np.cross(e3, [1.0, 0.0, 0.0] if abs(e3[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(e3, e1)
    return np.unwrap(np.arctan2(r @ e2, r @ e1))


# --- growth and onset -----------------------------------------------------------------------
def growth_rate(t: Sequence[float], x: Sequence[float], *, t_start: Optional[float] = None,
                t_stop: Optional[float] = None, hysteresis: float = 0.05) -> GrowthRate:
    """Exponential growth (> 0) or decay (< 0) rate [1/s] of an oscillation's envelope.

    Only samples in [t_start, t_stop] are used: fit the linear phase (after a perturbation
    pulse, before a growing oscillation saturates), where the envelope is exponential.

    x is centred by a moving mean over one (FFT) period; each half cycle between crossings
    of zero (hysteresis trigger, band ``hysteresis`` × half range, at least 4 noise σ) gives
    its extreme |y| (refined by a parabola through three samples); the average of two
    consecutive extremes (which cancels a residual offset of the centre line) is the envelope
    sample, and the rate is the least-squares slope of its logarithm against time.

    Raises NoOscillationError when fewer than four half-cycle extremes are found.
    """
    t, x = _after(*_checked(t, x), t_start, t_stop)
    t, x, dt = _even(t, x)
    if np.ptp(x) == 0.0:
        raise NoOscillationError("the signal is constant")
    try:
        period = 1.0 / _fft_peak(x - np.polyval(np.polyfit(t - t[0], x, 1), t - t[0]), dt)
    except NoOscillationError:
        period = t[-1] - t[0]
    if 2.0 * period < t[-1] - t[0]:
        t, y, _ = _detrended(t, x, dt, period)
    else:
        y = x - np.mean(x)
    sigma = _noise_sigma(y)
    tc, dirs, _ = _crossings(t, y, max(hysteresis * 0.5 * np.ptp(y), NOISE_BAND * sigma))
    tp, ap = [], []
    for a, b, d in zip(tc[:-1], tc[1:], dirs[:-1]):     # one half cycle, sign d
        tk, ak = _peak(t, d * y, a + PEAK_WINDOW * (b - a), b - PEAK_WINDOW * (b - a))
        if ak >= PEAK_SNR * sigma:  # smaller peaks are biased upward by the noise
            tp.append(tk)
            ap.append(ak)
    if len(ap) < 4:
        raise NoOscillationError(f"only {len(ap)} half-cycle extremes found (need 4): "
                                 "the signal does not oscillate enough for an envelope fit")
    tp, ap = np.array(tp), np.array(ap)
    te, ae = 0.5 * (tp[1:] + tp[:-1]), 0.5 * (ap[1:] + ap[:-1])
    coef, cov = np.polyfit(te, np.log(ae), 1, cov=True) if te.size > 3 else (
        np.polyfit(te, np.log(ae), 1), np.full((2, 2), np.nan))
    return GrowthRate(rate=float(coef[0]), stderr=float(math.sqrt(cov[0, 0])),
                      peak_times=te, peak_amplitudes=ae)


def _peak(t, y, a, b):
    """(time, value) of the vertex of a least-squares parabola through the samples of y in
    [a, b] (the middle of a half cycle; chosen by time, not by value, so that noise does not
    bias the selection); the largest sample if the vertex falls outside."""
    sel = np.flatnonzero((t >= a) & (t <= b))
    if sel.size == 0:
        return 0.5 * (a + b), -math.inf
    k = sel[np.argmax(y[sel])]
    if sel.size < 5:
        return t[k], y[k]
    tc = t[sel] - t[k]
    c2, c1, c0 = np.polyfit(tc, y[sel], 2)
    if c2 >= 0.0 or not tc[0] <= -0.5 * c1 / c2 <= tc[-1]:
        return t[k], y[k]
    tv = -0.5 * c1 / c2
    return t[k] + tv, c0 + 0.5 * c1 * tv


def bisect_onset(is_unstable: Callable[[float], bool], lo: float, hi: float, *,
                 rtol: float = 1e-2, atol: float = 0.0, max_evaluations: int = 60,
                 check_bracket: bool = True) -> OnsetBracket:
    """Bisect for the onset value (e.g. F_cr [N/m]) between a stable ``lo`` and unstable ``hi``.

    ``is_unstable(value) -> bool`` runs whatever decides stability (typically a short
    simulation with a small perturbation and ``growth_rate(...).rate > 0``). Bisection stops
    when ``hi − lo <= max(rtol·|midpoint|, atol)``; it assumes one transition in [lo, hi].

    Raises ValueError if the bracket is invalid (with ``check_bracket``, both ends are
    evaluated first: lo must be stable and hi unstable) or the tolerance is not reached
    within ``max_evaluations`` calls.
    """
    lo, hi = float(lo), float(hi)
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise ValueError(f"need finite lo < hi, got lo = {lo!r}, hi = {hi!r}")
    if not (0.0 <= rtol < 1.0 and atol >= 0.0 and (rtol > 0.0 or atol > 0.0)):
        raise ValueError(f"need 0 <= rtol < 1, atol >= 0, not both 0; got {rtol!r}, {atol!r}")
    evaluations: list = []

    def call(value):
        if len(evaluations) >= max_evaluations:
            raise ValueError(f"bisect_onset: tolerance not reached in max_evaluations = "
                             f"{max_evaluations} calls (bracket [{lo:g}, {hi:g}])")
        res = bool(is_unstable(value))
        evaluations.append((value, res))
        return res

    if check_bracket:
        if call(lo):
            raise ValueError(f"is_unstable(lo = {lo:g}) is True: lower lo below the onset")
        if not call(hi):
            raise ValueError(f"is_unstable(hi = {hi:g}) is False: raise hi above the onset")
    while hi - lo > max(rtol * abs(0.5 * (lo + hi)), atol):
        mid = 0.5 * (lo + hi)
        if call(mid):
            hi = mid
        else:
            lo = mid
    return OnsetBracket(lo=lo, hi=hi, estimate=0.5 * (lo + hi), evaluations=evaluations)


# --- limit cycles ---------------------------------------------------------------------------
def phase_portrait(t: Sequence[float], x: Sequence[float], *,
                   t_start: Optional[float] = None) -> tuple[np.ndarray, np.ndarray]:
    """(x, dx/dt) for a phase portrait; dx/dt by second-order differences (uneven t allowed)."""
    t, x = _after(*_checked(t, x), t_start)
    return x, np.gradient(x, t)


def plot_limit_cycle(t: Sequence[float], x: Sequence[float], y: Optional[Sequence[float]] = None,
                     *, t_start: Optional[float] = None, path: Optional[str | os.PathLike] = None,
                     ax: Optional[Axes] = None,
                     labels: tuple[str, str] = ("x", "dx/dt"),
                     title: Optional[str] = None) -> Figure:
    """Plot a limit cycle: y against x (e.g. tip velocity against tip height, paper Fig. 8a),
    or dx/dt against x when y is None. Draws into ``ax`` if given, else into a new Agg figure
    (no pyplot, no global backend change); saves a PNG to ``path`` if given.
    Returns the matplotlib Figure."""
    if y is None:
        xs, ys = phase_portrait(t, x, t_start=t_start)
    else:
        tt, xs = _after(*_checked(t, x), t_start)
        _, ys = _after(*_checked(t, y, "y"), t_start)
    if ax is None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        fig = Figure(figsize=(4.5, 4.0), layout="constrained")
        FigureCanvasAgg(fig)
        ax = fig.add_subplot()
    fig = ax.figure
    ax.plot(xs, ys, lw=0.8)
    ax.plot(xs[-1:], ys[-1:], "o", ms=4)
    ax.set_xlabel(labels[0])
    ax.set_ylabel(labels[1])
    if title:
        ax.set_title(title)
    if path is not None:
        fig.savefig(path, dpi=120)
    return fig
