"""The residual and what it looks like (diagnosis, between prediction and fit).

The residual of a model is what is left in each window after its prediction and the re-initialisation
(`flexsym.studies.diagnose.predict`). Three views of it:

* errors: its RMS per channel, in the channel's unit;
* spectrum: its power spectral density per channel (Hann-windowed periodograms of the windows, averaged),
  where a wrong mode shows up as a line at the mode's frequency and friction as low-frequency power;
* correlations, by motion phase (accelerating, coasting, decelerating, at rest before or after the motion):
  for each signal s in theta_c, cos theta_c, sin theta_c, dtheta_c, sgn(dtheta_c), tau and dtau/dt, the
  correlation of the residual with the response of the model to a hub torque proportional to s, after the
  same re-initialisation. Its square is the share of the residual such a torque would explain: a residual
  that correlates with sgn(dtheta_c) is Coulomb friction, with tau a torque gain, with dtau/dt a delay.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from flexsym.bench.effects import EffectSetting
from flexsym.studies.diagnose.fit import Problem
from flexsym.studies.diagnose.predict import Scenario
from flexsym.studies.diagnose.schedule import Window

SIGNALS = ("theta_c", "cos theta_c", "sin theta_c", "dtheta_c", "sgn(dtheta_c)", "tau", "dtau/dt")
PHASES = ("accelerating", "coasting", "decelerating", "at rest before", "at rest after")
COAST = 0.2  #: a sliding window whose speed changes by less than this share of its mean speed is coasting


def _signal(name: str, m) -> np.ndarray:
    return {"theta_c": lambda: m.theta_c - m.theta_c[0], "cos theta_c": lambda: np.cos(m.theta_c),
            "sin theta_c": lambda: np.sin(m.theta_c), "dtheta_c": lambda: m.speed,
            "sgn(dtheta_c)": lambda: m.mode.astype(float), "tau": lambda: m.tau,
            "dtau/dt": lambda: np.gradient(m.tau, m.dt)}[name]()


def phase(problem: Problem, w: Window) -> str:
    """The motion phase of a window (module docstring)."""
    m = problem.meas[w.record]
    if w.sign == 0:
        before = any(v.record == w.record and v.sign and v.start > w.start for v in problem.windows)
        return "at rest before" if before else "at rest after"
    v = w.sign * m.speed[w.start : w.stop]
    change = v[-1] - v[0]
    if abs(change) <= COAST * float(np.mean(v)):
        return "coasting"
    return "accelerating" if change > 0 else "decelerating"


@dataclass(frozen=True)
class Residual:
    """The residual of one model over the records' kept windows (module docstring)."""

    windows: tuple[Window, ...]
    channels: tuple[str, ...]  #: all channels seen
    pieces: tuple[np.ndarray, ...]  #: per window (L, C_used) residual in physical units
    used: tuple[tuple[str, ...], ...]  #: channels of each piece
    rms: dict[str, float]  #: per channel, in its unit
    frequencies: np.ndarray  #: Hz
    psd: dict[str, np.ndarray]  #: per channel, unit^2/Hz
    correlation: dict[str, dict[str, float]]  #: phase -> signal -> correlation (NaN: no window)


def residual(problem: Problem, extra: Sequence[EffectSetting] = (), correlations: bool = True) -> Residual:
    """The residual of the declared arm with the extra effects (module docstring)."""
    proj = problem.project([tuple(extra)])[0]
    keep = [j for j, k in enumerate(problem.keep) if k]
    wins, pieces, used = [], [], []
    for j in keep:
        w = problem.windows[j]
        m = problem.meas[w.record]
        names = tuple(m.channels[i] for i in problem.used(m, w))
        sigma = np.array([problem.sigma[c] for c in names])
        pieces.append(proj[j].reshape(w.stop - w.start, len(names)) * sigma)
        wins.append(w)
        used.append(names)
    channels = tuple(dict.fromkeys(c for u in used for c in u))
    rms, psd = {}, {}
    L = pieces[0].shape[0] if pieces else 1
    dt = problem.meas[0].dt
    hann = np.hanning(L)
    freqs = np.fft.rfftfreq(L, dt)
    for c in channels:
        cols = [p[:, u.index(c)] for p, u in zip(pieces, used, strict=True) if c in u]
        rms[c] = float(np.sqrt(np.mean(np.concatenate(cols) ** 2)))
        spectra = [np.abs(np.fft.rfft(x * hann)) ** 2 for x in cols]
        psd[c] = 2 * dt * np.mean(spectra, axis=0) / np.sum(hann**2)
    corr = _correlations(problem, extra, proj) if correlations else {}
    return Residual(tuple(wins), channels, tuple(pieces), tuple(used), rms, freqs, psd, corr)


def _correlations(problem: Problem, extra: Sequence[EffectSetting], proj: list[np.ndarray]
                  ) -> dict[str, dict[str, float]]:
    """Per phase and signal: the correlation of the projected residual with the projected response to a hub
    torque proportional to the signal."""
    pred = problem.predictor
    responses: list[list[np.ndarray]] = [[] for _ in SIGNALS]
    for m in problem.meas:
        base = pred.scenario(m, tuple(extra))
        scs = [Scenario(base.key, base.model_effects, _signal(s, m)) for s in SIGNALS]
        ys = pred.predict(m, scs)
        for j, w in enumerate(problem.windows):
            if w.record != m.index:
                continue
            used = problem.used(m, w)
            weights = np.array([1.0 / problem.sigma[m.channels[i]] for i in used])
            U = problem.basis(w, base)
            for k, y in enumerate(ys):
                r = (y[w.start : w.stop, used] * weights).reshape(-1)
                responses[k].append((j, r - U @ (U.T @ r)))
    out: dict[str, dict[str, float]] = {}
    phases = [phase(problem, w) for w in problem.windows]
    for ph in PHASES:
        idx = [j for j, p in enumerate(phases) if p == ph and problem.keep[j]]
        out[ph] = {}
        for name, resp in zip(SIGNALS, responses, strict=True):
            by_window = dict(resp)
            a = np.concatenate([by_window[j] for j in idx]) if idx else np.zeros(0)
            r = np.concatenate([proj[j] for j in idx]) if idx else np.zeros(0)
            den = float(np.linalg.norm(a) * np.linalg.norm(r))
            out[ph][name] = float(a @ r / den) if den > 0 else float("nan")
    return out
