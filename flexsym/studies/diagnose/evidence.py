"""What is left when the catalogue is exhausted: the residual against its floor, and what it looks like
(diagnosis, after the fit).

* The floor is measured on the records themselves: theta_c's is the encoder step q/sqrt(12), the link signals'
  the scatter of the residual's second difference (`flexsym.studies.diagnose.fit.Problem`; white noise passes it, the
  smooth residual of a missing effect does not). In these units the residual sum of squares over the kept
  windows is chi-square with `dof` degrees of freedom when the model lacks nothing. `FloorTest` calls the
  residual significant when it is both improbable (z = (RSS - dof)/sqrt(2 dof) above Z_MIN) and large
  (RMS over floor above 1 + RATIO_MIN: the floor estimate itself is good to a few per cent).
* The library: hub torques the catalogue does not name, one column each (`terms`): sin/cos(k theta_c) for
  k = 1..HARMONICS, sgn(theta_c'), friction along the turn sgn(theta_c') sin/cos(k theta_c) at the harmonics the
  catalogue's position_dependent_friction is fitted at (`flexsym.bench.effects.FRICTION_HARMONICS`),
  theta_c', |theta_c'| theta_c', exp(-(theta_c'/v)^2) sgn(theta_c') on a
  grid of v, theta_c'', the recorded torque and copies of it delayed by DELAYS ticks. Each column's
  response (through the model, re-initialised in each sliding window like the residual) enters the normal
  equations per window, `LibraryStats`: G = A'A, g = A'r, s = r'r in noise units. Stuck windows are left
  out: a hub torque on a stuck joint is taken by friction.
* The evidence: correlations of the residual with each term's response (its square is the share of the
  residual that torque would explain), the share explained by each position harmonic (cycles per
  revolution, the sin/cos pair together), the same by motion phase, and the spectrum of the residual torque
  estimated as J d^2/dt^2 of the theta_c residual (rigid-body balance over the window; the re-initialised
  free response has no second derivative in the rigid mode), peaks in Hz.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.signal import find_peaks, savgol_coeffs, savgol_filter

from flexsym.bench.effects import FRICTION_HARMONICS, EffectSetting
from flexsym.studies.diagnose.analysis import PHASES, phase
from flexsym.studies.diagnose.fit import Problem
from flexsym.studies.diagnose.predict import Scenario
from flexsym.studies.diagnose.schedule import Measured

Z_MIN = 5.0  #: chi-square excess of a significant residual, standard deviations
RATIO_MIN = 0.1  #: and RMS over floor at least 1 + this
HARMONICS = 64  #: position harmonics in the library, cycles per revolution
STRIBECK_GRID = (0.03, 0.1, 0.3, 0.8)  #: rad/s
DELAYS = (1, 2, 4)  #: ticks
ACCEL_HALF_WIDTH = 0.02  #: s, Savitzky-Golay half-width of the acceleration estimate
TORQUE_SMOOTH = 0.01  #: s, half-width of the second derivative of the theta_c residual (residual torque)
SPECTRUM_RESOLUTION = 0.25  #: Hz, of the residual torque's spectrum (zero-padded)
PEAKS = 3
PEAK_OVER_NOISE = 10.0  #: a spectrum peak stands this far above what the encoder's noise alone gives there


def terms() -> tuple[str, ...]:
    """The names of the library's terms, in column order."""
    out = [f"{f}({k} theta)" for k in range(1, HARMONICS + 1) for f in ("sin", "cos")]
    out += ["sgn(theta')"] + [f"sgn(theta') {f}({k:g} theta)" for k in FRICTION_HARMONICS for f in ("sin", "cos")]
    out += ["theta'", "|theta'| theta'"]
    out += [f"exp(-(theta'/{v:g})^2) sgn(theta')" for v in STRIBECK_GRID]
    out += ["theta''", "tau"] + [f"tau(t - {d} dt)" for d in DELAYS]
    return tuple(out)


def acceleration(m: Measured) -> np.ndarray:
    """theta_c'' from the encoder (Savitzky-Golay), rad/s^2."""
    half = max(3, int(round(ACCEL_HALF_WIDTH / m.dt)))
    return savgol_filter(m.theta_c, 2 * half + 1, 3, deriv=2, delta=m.dt, mode="interp")


def signals(m: Measured) -> np.ndarray:
    """The library's terms evaluated on a record, (K, terms)."""
    th, v, s = m.theta_c, m.speed, m.mode.astype(float)
    k = np.arange(1, HARMONICS + 1)
    harm = np.empty((m.n, 2 * HARMONICS))
    harm[:, 0::2], harm[:, 1::2] = np.sin(np.outer(th, k)), np.cos(np.outer(th, k))
    friction = [s * f(k * th) for k in FRICTION_HARMONICS for f in (np.sin, np.cos)]  # the catalogue's harmonics
    cols = [s, *friction, v, np.abs(v) * v] + [np.exp(-((v / vs) ** 2)) * s for vs in STRIBECK_GRID]
    cols += [acceleration(m), m.tau] + [np.r_[np.zeros(d), m.tau[:-d]] for d in DELAYS]
    return np.column_stack([harm] + cols)


@dataclass(frozen=True)
class LibraryStats:
    """Per sliding window j: G_j = A_j'A_j, g_j = A_j'r_j, s_j = r_j'r_j of the library's projected responses A_j
    and the residual r_j (noise units), and the window's index in the problem."""

    names: tuple[str, ...]
    index: np.ndarray  #: window indices (into problem.windows)
    G: np.ndarray  #: (windows, p, p)
    g: np.ndarray  #: (windows, p)
    s: np.ndarray  #: (windows,)


def library_stats(problem: Problem, extra: Sequence[EffectSetting] = (), chunk: int = 32) -> LibraryStats:
    """The library's normal equations over the kept sliding windows of the model with `extra` (module docstring);
    the responses are evaluated `chunk` terms at a time, over the windows only (`Predictor.window_responses`)."""
    pred = problem.predictor
    proj = problem.project([tuple(extra)])[0]
    names = terms()
    index = [j for j, w in enumerate(problem.windows) if w.sign and problem.keep[j]]
    p = len(names)
    G, g = np.zeros((len(index), p, p)), np.zeros((len(index), p))
    s = np.array([proj[j] @ proj[j] for j in index])
    row = {j: i for i, j in enumerate(index)}
    for m in problem.meas:
        mine = [j for j in index if problem.windows[j].record == m.index]
        if not mine:
            continue
        base = pred.scenario(m, tuple(extra))
        S = signals(m)
        cols: dict[int, list[np.ndarray]] = {j: [] for j in mine}
        for a in range(0, p, chunk):
            ys = pred.window_responses(m, [Scenario(base.key, base.model_effects, S[:, c])
                                           for c in range(a, min(a + chunk, p))], [problem.windows[j] for j in mine])
            for k, j in enumerate(mine):
                w = problem.windows[j]
                used = problem.used(m, w)
                weights = np.array([1.0 / problem.sigma[m.channels[i]] for i in used])
                U = problem.basis(w, base)
                R = np.column_stack([(y[k][:, used] * weights).reshape(-1) for y in ys])
                cols[j].append(R - U @ (U.T @ R))
        for j in mine:
            A = np.hstack(cols[j])
            G[row[j]] = A.T @ A
            g[row[j]] = A.T @ proj[j]
    return LibraryStats(names, np.array(index, dtype=int), G, g, s)


@dataclass(frozen=True)
class FloorTest:
    """The residual against the noise and quantisation floor (module docstring)."""

    rss: float  #: noise units, kept windows
    dof: float

    @property
    def ratio(self) -> float:
        """Residual RMS over the floor."""
        return math.sqrt(max(self.rss, 0.0) / self.dof)

    @property
    def z(self) -> float:
        return (self.rss - self.dof) / math.sqrt(2 * self.dof)

    @property
    def significant(self) -> bool:
        return self.z > Z_MIN and self.ratio > 1 + RATIO_MIN


def floor_test(problem: Problem, rss: float | None = None) -> FloorTest:
    """The test on the kept windows; `rss` of the model tested (default: the declared arm's)."""
    keep = problem.keep
    return FloorTest(float(problem.s0[keep].sum() if rss is None else rss), float(problem.dof[keep].sum()))


def _share(G: np.ndarray, g: np.ndarray, s: float, cols: Sequence[int]) -> float:
    """Share of the residual the terms `cols` explain together (least squares over the windows summed)."""
    if s <= 0:
        return float("nan")
    idx = np.asarray(cols)
    Gs = G[np.ix_(idx, idx)]
    if not np.trace(Gs) > 0:
        return 0.0
    c = np.linalg.lstsq(Gs + 1e-12 * np.trace(Gs) * np.eye(len(idx)), g[idx], rcond=None)[0]
    return float(c @ g[idx] / s)


def _correlation(G: np.ndarray, g: np.ndarray, s: float, i: int) -> float:
    den = math.sqrt(G[i, i] * s)
    return float(g[i] / den) if den > 0 else float("nan")


def residual_torque_spectrum(problem: Problem, pieces: Sequence[np.ndarray], used: Sequence[Sequence[str]],
                             J: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(frequencies Hz, PSD (N m)^2/Hz, the PSD white encoder noise alone would give) of the residual torque
    J d^2/dt^2 of the theta_c residual, averaged over the sliding windows (Savitzky-Golay second derivative
    inside each window, where it is exact for the re-initialised rigid mode; Hann-windowed, zero-padded to
    SPECTRUM_RESOLUTION, the true resolution is one over the window); `pieces` and `used` as in
    `analysis.Residual`, one per kept window in order."""
    dt = problem.meas[0].dt
    nfft = 1 << int(math.ceil(math.log2(1.0 / (SPECTRUM_RESOLUTION * dt))))
    half = max(3, int(round(TORQUE_SMOOTH / dt)))
    taps = savgol_coeffs(2 * half + 1, 3, deriv=2, delta=dt, use="conv")
    kept = [w for w, k in zip(problem.windows, problem.keep, strict=True) if k]
    freqs = np.fft.rfftfreq(nfft, dt)
    total, count = np.zeros(len(freqs)), 0
    for w, piece, names in zip(kept, pieces, used, strict=True):
        if not w.sign or "theta_c" not in names:
            continue
        tau = J * np.convolve(piece[:, list(names).index("theta_c")], taps, mode="valid")
        hann = np.hanning(len(tau))
        total += 2 * dt * np.abs(np.fft.rfft((tau - tau.mean()) * hann, nfft)) ** 2 / np.sum(hann**2)
        count += 1
    h = np.abs(np.fft.rfft(taps, nfft))
    noise = 2 * dt * (J * h * problem.sigma.get("theta_c", 0.0)) ** 2
    return freqs, total / max(count, 1), noise


def spectrum_peaks(freqs: np.ndarray, psd: np.ndarray, noise: np.ndarray, count: int = PEAKS) -> list[float]:
    """The largest peaks from 0.5 Hz to the smoothing's pass band (fs / (4 half + 2)) that stand PEAK_OVER_NOISE
    above the noise's PSD there, Hz (at most `count`, largest first)."""
    dt = 1.0 / (2 * freqs[-1])
    band = (freqs >= 0.5) & (freqs <= 1.0 / (dt * (4 * max(3, int(round(TORQUE_SMOOTH / dt))) + 2)))
    f, p = freqs[band], psd[band]
    if not p.size:
        return []
    idx, _ = find_peaks(p)
    idx = idx[p[idx] > PEAK_OVER_NOISE * noise[band][idx]]
    order = np.argsort(-p[idx])[:count]
    return [float(f[i]) for i in idx[order]]


def _by_channel(problem: Problem, pieces: Sequence[np.ndarray], used: Sequence[Sequence[str]]) -> dict[str, float]:
    out = {}
    for c, sigma in problem.sigma.items():
        cols = [p[:, list(u).index(c)] for p, u in zip(pieces, used, strict=True) if c in u]
        if cols:
            out[c] = float(np.sqrt(np.mean(np.concatenate(cols) ** 2))) / sigma
    return out


def evidence(problem: Problem, lib: LibraryStats, test: FloorTest, pieces: Sequence[np.ndarray],
             used: Sequence[Sequence[str]], J: float) -> dict[str, Any]:
    """The evidence of `flexsym diagnose --json` for the residual of the final model (module docstring)."""
    names = list(lib.names)
    G, g, s = lib.G.sum(0), lib.g.sum(0), float(lib.s.sum())
    harm = sorted(({"cycles_per_rev": k, "share": _share(G, g, s, [2 * k - 2, 2 * k - 1])}
                   for k in range(1, HARMONICS + 1)), key=lambda h: -h["share"])
    corr = {"velocity_sign": "sgn(theta')", "velocity": "theta'", "acceleration": "theta''", "torque": "tau"}
    phases = np.array([phase(problem, problem.windows[j]) for j in lib.index])
    by_phase: dict[str, dict[str, float]] = {}
    for ph in PHASES:
        sel = phases == ph
        if not sel.any():
            continue
        Gp, gp, sp = lib.G[sel].sum(0), lib.g[sel].sum(0), float(lib.s[sel].sum())
        dof = float(problem.dof[lib.index[sel]].sum())
        best = max(range(1, HARMONICS + 1), key=lambda k: _share(Gp, gp, sp, [2 * k - 2, 2 * k - 1]))
        by_phase[ph] = {"rms_over_floor": math.sqrt(sp / dof),
                        **{key: _correlation(Gp, gp, sp, names.index(t)) for key, t in corr.items()},
                        "best_harmonic": best,
                        "best_harmonic_share": _share(Gp, gp, sp, [2 * best - 2, 2 * best - 1])}
    freqs, psd, noise = residual_torque_spectrum(problem, pieces, used, J)
    return {
        "significant": test.significant, "rms_over_floor": test.ratio, "z": test.z,
        "rms_over_floor_by_channel": _by_channel(problem, pieces, used),
        "floor": dict(problem.sigma),
        "floor_meaning": "per channel, what the record itself shows of its noise: theta_c the encoder step "
                         "q/sqrt(12), the link's signals the scatter of the residual's second difference",
        "spectrum_peaks_hz": spectrum_peaks(freqs, psd, noise),
        "position_harmonics": [{"cycles_per_rev": h["cycles_per_rev"], "share": h["share"]} for h in harm[:5]],
        **{key: _correlation(G, g, s, names.index(t)) for key, t in corr.items()},
        "by_phase": by_phase,
        "meaning": "correlations of the residual with the response to a hub torque proportional to each signal; "
                   "share: the part of the residual (sliding windows, noise units) such torques explain",
    }


RAD_CHANNELS = ("theta_c", "theta_t")  #: what the user's tracking and tip deflection are measured in
MATERIAL_SHARE = 1 / 3  #: the default materiality: this share of the encoder's own quantisation error (RMS
#: q/sqrt(12)); an error below it changes the RMS joint error the encoder reports by under 6 % (sqrt(1 + 1/9))


@dataclass(frozen=True)
class Materiality:
    """Whether what the model leaves is large enough to matter (paper units: rad of joint angle and tip angle):
    per angle channel, the RMS of the residual above its noise floor, sqrt(max(rms^2 - floor^2, 0)), against a
    tolerance (`default_materiality` or the user's --materiality)."""

    tolerance: float  #: rad
    excess: dict[str, float]  #: rad, per angle channel

    @property
    def size(self) -> float:
        return max(self.excess.values(), default=0.0)

    @property
    def material(self) -> bool:
        return self.size > self.tolerance


def default_materiality(problem: Problem) -> float:
    """MATERIAL_SHARE of the joint angle's noise floor (the encoder's step q/sqrt(12), or the scatter of theta_c
    without an encoder), rad."""
    return MATERIAL_SHARE * problem.sigma["theta_c"]


def materiality(problem: Problem, pieces: Sequence[np.ndarray], used: Sequence[Sequence[str]],
                tolerance: float | None = None) -> Materiality:
    """The residual `pieces` (physical units, `analysis.Residual`) against the tolerance (module docstring)."""
    excess = {}
    for c in RAD_CHANNELS:
        cols = [p[:, list(u).index(c)] for p, u in zip(pieces, used, strict=True) if c in u]
        if cols:
            rms2 = float(np.mean(np.concatenate(cols) ** 2))
            excess[c] = math.sqrt(max(rms2 - problem.sigma[c] ** 2, 0.0))
    return Materiality(default_materiality(problem) if tolerance is None else tolerance, excess)
