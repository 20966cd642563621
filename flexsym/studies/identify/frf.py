"""Frequency response of a record: the H1 estimate with Welch averaging, coherence, resonance peaks.

H1 = P_tau,y / P_tau,tau, with cross and auto spectra averaged over Hann-windowed, 50 %
overlapping segments. scipy's ``csd(x, y)`` averages conj(X) Y, so ``csd(tau, y) / welch(tau)``
is H1 (the other order gives conj(H1)). H1 is unbiased by noise on the output, which is where
the noise is (encoder quantisation, gauges); the coherence gamma^2 = |P_tau,y|^2 / (P_tau,tau P_yy)
says, per frequency, how much of the output the torque explains.

Detrending: a position output (theta_c, theta_t, kappa_k) is differenced twice, centrally,
before the spectra are taken: a_k = (y[k+1] - 2 y[k] + y[k-1]) / dt^2. That removes the rigid
drift of theta_c exactly (a ramp, the bias rotation of a sweep, has zero second difference,
and a constant curvature offset goes too), where a per-segment linear detrend would leave
the curvature of a slowly changing speed to leak into the low bins. The central difference is
an LTI filter with the real, known response D(omega) = -(2 sin(omega dt / 2) / dt)^2, so the
position FRF is recovered exactly as H1(tau -> a) / D, and s^2 H (Fig. 3's joint acceleration)
is at hand. tip_acc is an acceleration already. Each segment is then linearly detrended.

The sampled FRF includes the zero-order hold of the 4 kHz loop: the torque is held over a
sample, which for omega dt << 1 is a delay of dt/2 (the modal fit models it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage, signal

from flexsym.errors import InputError
from flexsym.files.record import Record

ACCELERATION_OUTPUTS = ("tip_acc",)
POSITION_OUTPUTS = ("theta_c", "theta_t")
MIN_AVERAGES = 3
"""At least 3 segments (50 % overlap: the record spans 2 segments): coherence of 1 segment is 1."""
BINS_BELOW_LOWEST = 4
"""The lowest frequency used must be >= 4 bins (the Hann main lobe is +-2 bins; DC leaks below)."""
SEGMENT_S = 8.0
"""Preferred segment, s: 0.125 Hz bins, so the half-power width 2 zeta f of a 1 %-damped mode spans 2 bins from
12.5 Hz up (the first mode of dma is 14.2 Hz)."""


@dataclass(frozen=True)
class Frf:
    """H1 estimate from a record: output per unit torque at frequencies f."""

    f: np.ndarray  #: Hz, 0 .. fs/2
    H: np.ndarray  #: complex FRF of the output as recorded (rad/(N m), 1/(m N m) or rad/s^2/(N m))
    coherence: np.ndarray  #: gamma^2 in [0, 1]
    Pxx: np.ndarray  #: torque PSD, (N m)^2/Hz
    output: str  #: the record column
    order: int  #: 0 for a position output, 2 for an acceleration (H = s^order x position FRF)
    averages: int  #: number of Welch segments
    sample_rate_hz: float  #: Hz
    source: str  #: the record it came from

    @property
    def resolution_hz(self) -> float:
        return float(self.f[1] - self.f[0])

    @property
    def lowest_hz(self) -> float:
        """Lowest frequency this estimate resolves, Hz (BINS_BELOW_LOWEST bins)."""
        return BINS_BELOW_LOWEST * self.resolution_hz

    @property
    def acceleration(self) -> np.ndarray:
        """s^2 times the position FRF: Fig. 3's joint acceleration for theta_c, (rad/s^2)/(N m)."""
        return self.H * (2j * np.pi * self.f) ** (2 - self.order)


def output_order(record: Record, output: str) -> int:
    """0 for positions (theta_c, theta_t, kappa_k), 2 for tip_acc; InputError for anything else."""
    if output in ACCELERATION_OUTPUTS:
        return 2
    if output in POSITION_OUTPUTS or (output.startswith("kappa_") and output[6:].isdigit()):
        return 0
    raise InputError(f"output: unknown output {output!r} (theta_c, theta_t, tip_acc or kappa_K)")


def segment_length(record: Record, lowest_hz: float | None = None) -> int:
    """Welch segment (samples): about SEGMENT_S long, but at least a quarter of the record (7 averages)
    and at most half of it (MIN_AVERAGES); longer if `lowest_hz` needs it.

    Long segments keep the leakage of lightly damped modes small (their ringing outlasts a short
    segment and reads as extra damping), averages keep the variance down. A segment of length L
    resolves f >= BINS_BELOW_LOWEST / L; a record too short for `lowest_hz` even with MIN_AVERAGES
    segments is refused: it must last BINS_BELOW_LOWEST (MIN_AVERAGES + 1) / 2 / lowest_hz
    (8 periods of it).
    """
    n = record.n_samples - 2  # the central difference uses one sample at each end
    fs = record.sample_rate_hz
    # even lengths, half-overlapping: k segments tile (k + 1) half-segments exactly
    shortest, longest = 2 * (n // 8), 2 * (n // (MIN_AVERAGES + 1))
    nperseg = min(max(2 * round(SEGMENT_S * fs / 2), shortest), longest)
    if lowest_hz is not None:
        needed = 2 * math.ceil(BINS_BELOW_LOWEST * fs / lowest_hz / 2)
        if needed > longest:
            duration = record.n_samples / fs
            raise InputError(
                f"{record.source}: {duration:.3g} s is too short for the lowest requested frequency "
                f"{lowest_hz:g} Hz: resolving it with {MIN_AVERAGES} averaged segments takes "
                f"{BINS_BELOW_LOWEST * (MIN_AVERAGES + 1) / 2 / lowest_hz:.3g} s (8 of its periods)"
            )
        nperseg = max(nperseg, needed)
    return nperseg


def estimate_frf(record: Record, output: str = "theta_c", nperseg: int | None = None,
                 order: int | None = None) -> Frf:
    """H1 and coherence of torque -> `output` (Welch, Hann, 50 % overlap; see the module notes).

    The record needs `t`, `tau` and the output column; `nperseg` defaults to
    :func:`segment_length`; `order` (0 position-like, 2 acceleration-like) to :func:`output_order`.
    """
    order = output_order(record, output) if order is None else order
    y = record.column(output, needed_by=f"identify --output {output}")
    u = record.tau
    fs = record.sample_rate_hz
    dt = 1.0 / fs
    if order == 0:
        y = (y[2:] - 2 * y[1:-1] + y[:-2]) / dt**2
        u = u[1:-1]
    nperseg = segment_length(record) if nperseg is None else 2 * (int(nperseg) // 2)
    averages = (len(u) - nperseg) // (nperseg // 2) + 1 if nperseg else 0
    if averages < MIN_AVERAGES:
        raise InputError(f"{record.source}: {record.n_samples} samples are too few for {MIN_AVERAGES} averaged "
                         f"segments of {nperseg}")
    kw = {"fs": fs, "window": "hann", "nperseg": nperseg, "noverlap": nperseg // 2, "detrend": "linear"}
    f, Pxx = signal.welch(u, **kw)
    _, Pyy = signal.welch(y, **kw)
    _, Pxy = signal.csd(u, y, **kw)  # conj(U) Y: the order for H1
    with np.errstate(divide="ignore", invalid="ignore"):
        H = np.where(Pxx > 0, Pxy / Pxx, 0.0)
        coh = np.where((Pxx > 0) & (Pyy > 0), np.abs(Pxy) ** 2 / (Pxx * Pyy), 0.0)
        if order == 0:
            D = -((2 * np.sin(np.pi * f * dt)) / dt) ** 2
            H = np.where(D != 0, H / D, 0.0)
    return Frf(f, H, np.clip(coh, 0.0, 1.0), Pxx, output, order, averages, fs, record.source)


def excited_band(frf: Frf, lo: float | None = None, hi: float | None = None,
                 floor_db: float = -30.0) -> tuple[float, float]:
    """The band the torque excites: where its PSD is within `floor_db` of its peak, clipped to [lo, hi].

    `lo` defaults to frf.lowest_hz, the lowest frequency the segments resolve.
    """
    lo = frf.lowest_hz if lo is None else lo
    hi = frf.f[-1] if hi is None else min(hi, frf.f[-1])
    inside = (frf.f >= lo) & (frf.f <= hi)
    if not inside.any():
        raise InputError(f"{frf.source}: no frequency bin in {lo:g}-{hi:g} Hz")
    peak = frf.Pxx[inside].max()
    strong = inside & (frf.Pxx >= peak * 10 ** (floor_db / 10))
    idx = np.flatnonzero(strong)
    return float(frf.f[idx[0]]), float(frf.f[idx[-1]])


@dataclass(frozen=True)
class Peak:
    """A resonance found by peak picking on |s^2 H|."""

    f_hz: float  #: peak frequency, Hz
    zeta: float  #: half-power estimate of the damping ratio (the width counted as at least one bin)
    coherence: float  #: gamma^2 at the peak


def find_resonances(frf: Frf, band: tuple[float, float], min_coherence: float = 0.8,
                    prominence_db: float = 10.0, smooth_bins: int = 5) -> list[Peak]:
    """Resonance peaks of |s^2 H| in `band` with a coherent response.

    The acceleration FRF is searched because its rigid part is flat (1/J for theta_c), so the
    peaks stand out against a level background. The log-magnitude is first averaged over
    `smooth_bins` bins, weighted by coherence: a resonance spans several bins (the Hann main
    lobe alone is 4), a noise spike one, so after smoothing only resonances keep
    `prominence_db` above their surroundings. A peak counts if the mean coherence over those
    bins is at least `min_coherence`: coherent energy, not noise, put it there.
    """
    f, mag = frf.f, np.abs(frf.acceleration)
    inside = np.flatnonzero((f >= band[0]) & (f <= band[1]) & (mag > 0))  # mag = 0 only where Pxx = 0
    if inside.size < smooth_bins:
        return []
    db = 20 * np.log10(mag[inside])
    coh = frf.coherence[inside]
    coh_mean = ndimage.uniform_filter1d(coh, smooth_bins)
    smooth = ndimage.uniform_filter1d(db * coh, smooth_bins) / np.maximum(coh_mean, 1e-12)
    idx, _ = signal.find_peaks(smooth, prominence=prominence_db)
    m, fi = mag[inside], f[inside]
    peaks = []
    for i in idx:
        if coh_mean[i] < min_coherence:
            continue
        start = max(i - smooth_bins, 0)
        j = start + int(np.argmax(m[start : i + smooth_bins + 1]))  # the raw maximum near the smoothed one
        half = m[j] / math.sqrt(2)
        a, b = j, j
        while a > 0 and m[a] > half:
            a -= 1
        while b < len(m) - 1 and m[b] > half:
            b += 1
        width = max(fi[b] - fi[a], frf.resolution_hz)
        peaks.append(Peak(float(fi[j]), float(width / (2 * fi[j])), float(coh[j])))
    return peaks
