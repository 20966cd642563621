"""FRF from a periodic excitation: whole periods, no window, noise from the period-to-period scatter.

A periodic torque (a multisine, a sweep repeated) puts all its power on the DFT lines k fs / P of
its period P. Once the arm is in steady state every period of the output is the same up to noise,
so the DFT of one whole period sees no leakage at those lines (the response is periodic in the
block: a rectangular "window" of exactly one period is no window), and a lightly damped peak is
as sharp as the line spacing allows. Per period p and excited line k, U_p(k) and Y_p(k); then

    H(k) = mean_p Y_p(k) / mean_p U_p(k),   sigma_H^2(k) = var_p(Y_p(k) / U_p(k)) / m

(m periods; the ratio of means is unbiased by noise on the torque too). The per-line SNR is
|H|^2 / sigma_H^2, the quality measure instead of Welch coherence; the coherence over the periods,
|sum conj(U_p) Y_p|^2 / (sum |U_p|^2 sum |Y_p|^2), is reported for comparison with H1.

Detection: the smallest lag L (past the input's first decorrelation) at which the input repeats,
RMS(u[k + L] - u[k]) <= PERIODIC_TOL RMS(u): the measured torque of a closed loop holds the
feedback's answer to encoder noise (a PD on a differenced encoder adds 20 % of RMS on the test
arms), so the match is far from exact; a random input stays near sqrt(2) at every lag.
Refused (InputError): a period that does not divide the record, fewer than two periods. The
transient is not guessed here: the caller
says how many leading periods to drop (from the decay of the identified modes, see `methods`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexsym.errors import InputError

PERIODIC_TOL = 0.3
EXCITED_LINE = 1e-3
"""A line is excited when its torque amplitude is within 60 dB of the strongest line."""
MIN_PERIOD = 16


def detect_period(u: np.ndarray) -> int | None:
    """The input's period in samples, or None (see the module notes)."""
    u = np.asarray(u, dtype=float) - np.mean(u)
    n = len(u)
    if not np.any(u):
        return None
    lags = np.arange(1, n // 2 + 1)
    # sum_k (u[k + L] - u[k])^2 over k < n - L, from cumulative sums and the FFT autocorrelation
    c = np.concatenate([[0.0], np.cumsum(u**2)])
    spectrum = np.fft.rfft(u, 2 * n)
    acf = np.fft.irfft(np.abs(spectrum) ** 2)[: n // 2 + 1][1:]
    sq = (c[n] - c[lags]) + c[n - lags] - 2 * acf
    d = np.sqrt(np.maximum(sq, 0) / (n - lags)) / np.sqrt(c[n] / n)
    after = np.maximum.accumulate(d) > 0.5  # past the first decorrelation
    hits = np.flatnonzero(after & (lags >= MIN_PERIOD) & (d <= PERIODIC_TOL))
    if not hits.size:
        return None
    first = hits[0]  # the lag of the best match among the near ones (a slow input matches over a few lags)
    run = first + int(np.argmin(d[first : first + 8]))
    return int(lags[run])


def count_periods(n_samples: int, period: int, source: str) -> int:
    """Whole periods in the record; InputError if the period does not divide it or there are fewer than 2."""
    if period < MIN_PERIOD:
        raise InputError(f"period: {period} samples is shorter than {MIN_PERIOD}")
    if n_samples % period:
        raise InputError(f"{source}: the period of {period} samples does not divide the record of {n_samples} "
                         f"samples ({n_samples / period:.3g} periods): cut the record to whole periods")
    m = n_samples // period
    if m < 2:
        raise InputError(f"{source}: the record holds {m} period of {period} samples; the periodic FRF needs at "
                         "least two (its noise comes from the period-to-period scatter)")
    return m


@dataclass(frozen=True)
class PeriodicFrf:
    """FRF at the excited lines of a periodic record (of the output as fitted: differenced for positions)."""

    f: np.ndarray  #: excited lines in the band, Hz
    H: np.ndarray  #: complex FRF
    sigma: np.ndarray  #: standard deviation of H
    coherence: np.ndarray  #: over the periods
    period: int  #: samples
    periods: int  #: periods averaged
    dropped: int  #: leading periods dropped (transient)
    u_period: np.ndarray  #: the averaged period of the input
    y_period: np.ndarray  #: the averaged period of the output

    @property
    def snr(self) -> np.ndarray:
        """|H|^2 / sigma_H^2 per line."""
        return np.abs(self.H) ** 2 / self.sigma**2


def periodic_frf(u: np.ndarray, y: np.ndarray, period: int, dropped: int, band: tuple[float, float],
                 sample_rate_hz: float, source: str) -> PeriodicFrf:
    """H, sigma_H, coherence at the excited lines within `band` from the periods after the first `dropped`."""
    m = len(u) // period - dropped
    if m < 2:
        raise InputError(f"{source}: {m} period(s) left after dropping {dropped} transient period(s); the periodic "
                         "FRF needs two")
    start = dropped * period
    U = np.fft.rfft(u[start : start + m * period].reshape(m, period), axis=1)
    Y = np.fft.rfft(y[start : start + m * period].reshape(m, period), axis=1)
    f = np.fft.rfftfreq(period, 1.0 / sample_rate_hz)
    U_mean, Y_mean = U.mean(axis=0), Y.mean(axis=0)
    amp = np.abs(U_mean)
    lines = (f > 0) & (f >= band[0]) & (f <= band[1]) & (amp > EXCITED_LINE * amp.max())
    if not lines.any():
        raise InputError(f"{source}: the periodic torque excites no line in {band[0]:.3g}-{band[1]:.3g} Hz")
    Hp = Y[:, lines] / U[:, lines]
    H = Y_mean[lines] / U_mean[lines]
    sigma = np.sqrt(np.var(Hp, axis=0, ddof=1) / m)
    sigma = np.maximum(sigma, 1e-12 * np.abs(H))  # a noise-free simulation has no scatter at all
    Uk, Yk = U[:, lines], Y[:, lines]
    coh = np.abs(np.sum(np.conj(Uk) * Yk, axis=0)) ** 2 / (np.sum(np.abs(Uk) ** 2, 0) * np.sum(np.abs(Yk) ** 2, 0))
    blocks = slice(start, start + m * period)
    return PeriodicFrf(f[lines], H, sigma, coh, period, m, dropped, u[blocks].reshape(m, period).mean(axis=0),
                       y[blocks].reshape(m, period).mean(axis=0))
