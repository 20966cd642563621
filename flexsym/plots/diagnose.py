"""Figures of a diagnosis (flexsym.studies.diagnose.Diagnosis): replay and prediction errors before and after, the
residual's
spectrum and correlations, the ranking, and the fresh experiment."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib.pyplot as plt
import numpy as np

from flexsym.errors import InputError
from flexsym.plots import STYLE, save

if TYPE_CHECKING:
    from flexsym.studies.diagnose import Diagnosis
    from flexsym.studies.diagnose.analysis import Residual

DEG = 180 / math.pi
BEFORE, AFTER = "C3", "C0"


def _label(d: Diagnosis) -> str:
    return "declared arm" if not d.settings else "declared arm + " + d.effect


def replay(d: Diagnosis, path: Path) -> Path:
    """The recorded torque replayed open loop: theta_c of the model minus the record's, per record."""
    n = len(d.replays)
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(n, 1, figsize=(8, 2.4 * n + 0.6), squeeze=False, sharex=True)
        for a, r, m in zip(ax[:, 0], d.replays, d.problem.meas, strict=True):
            a.plot(m.t, (r.theta_before - m.theta_c) * DEG, color=BEFORE, lw=0.9, label="declared arm")
            if d.settings:
                a.plot(m.t, (r.theta_after - m.theta_c) * DEG, color=AFTER, lw=0.9, label=_label(d))
            a.set_ylabel(r"$\theta_c$ error [deg]")
            a.set_title(f"{Path(r.source).name}: RMS {r.rms_before * DEG:.3g} -> {r.rms_after * DEG:.3g} deg",
                        fontsize=8)
            a.legend(loc="upper left")
        ax[-1, 0].set_xlabel("t [s]")
        fig.suptitle("recorded torque replayed on the model (open loop, from the first reading)")
        save(fig, path)
    return path


def _channel_series(res: Residual, record: int, channel: str) -> list[tuple[np.ndarray, np.ndarray]]:
    out = []
    for w, piece, used in zip(res.windows, res.pieces, res.used, strict=True):
        if w.record == record and channel in used:
            out.append((np.arange(w.start, w.stop), piece[:, used.index(channel)]))
    return out


def prediction(d: Diagnosis, path: Path) -> Path:
    """The windowed prediction error (what the diagnosis fits) of theta_c and of the tip acceleration."""
    channels = ["theta_c"] + [c for c in ("tip_acc",) if c in d.before.channels]
    scale = {"theta_c": (DEG, r"$\theta_c$ error [deg]"), "tip_acc": (1.0, r"$\ddot\theta_t$ error [rad/s$^2$]")}
    n = len(d.problem.meas)
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(n, len(channels), figsize=(5 * len(channels), 2.4 * n + 0.6), squeeze=False)
        for i, m in enumerate(d.problem.meas):
            for j, ch in enumerate(channels):
                a = ax[i, j]
                k, label = scale[ch]
                for res, color, name in ((d.before, BEFORE, "declared arm"), (d.after, AFTER, _label(d))):
                    for first, (idx, e) in enumerate(_channel_series(res, i, ch)):
                        a.plot(m.t[idx], e * k, color=color, lw=0.6, label=name if first == 0 else None)
                    if not d.settings:
                        break
                a.set_ylabel(label)
                a.set_title(f"{Path(m.source).name}", fontsize=8)
                a.legend(loc="upper right", fontsize=7)
                a.set_xlabel("t [s]")
        fig.suptitle(f"prediction error in the {int(d.problem.keep.sum())} windows (re-initialised from the "
                     "measured state)")
        save(fig, path)
    return path


def spectrum(d: Diagnosis, path: Path) -> Path:
    """Power spectral density of the residual, before and after, with the model's frequencies."""
    channels = ["theta_c"] + [c for c in ("tip_acc", "kappa_1") if c in d.before.channels]
    modes = d.problem.predictor.base_modes.frequencies_hz
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(1, len(channels), figsize=(4.6 * len(channels), 3.4), squeeze=False)
        for a, ch in zip(ax[0], channels, strict=True):
            f = d.before.frequencies
            a.semilogy(f[1:], d.before.psd[ch][1:], color=BEFORE, lw=0.8, label="declared arm")
            if d.settings:
                a.semilogy(f[1:], d.after.psd[ch][1:], color=AFTER, lw=0.8, label=_label(d))
            for fm in modes[modes < f[-1]]:
                a.axvline(fm, color="0.6", lw=0.5, ls=":")
            a.set_xscale("log")
            a.set_xlabel("frequency [Hz] (dotted: pinned modes)")
            a.set_title(ch, fontsize=8)
            a.legend(loc="lower left")
        ax[0, 0].set_ylabel("PSD [unit$^2$/Hz]")
        fig.suptitle("spectrum of the residual")
        save(fig, path)
    return path


def ranking(d: Diagnosis, path: Path) -> Path:
    """Held-out gain of every effect (and the pairs), significant ones marked."""
    from flexsym.studies.diagnose.fit import significant

    r = d.ranking
    rows = [(f.candidate.name, f.gain, significant(f, r.excess)) for f in r.singles]
    rows += [(f.candidate.name + " (over best)", f.gain, False) for f in r.pairs]
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(7, 0.3 * len(rows) + 1.2))
        y = np.arange(len(rows))[::-1]
        gains = np.array([g for _, g, _ in rows])
        ax.barh(y, np.sign(gains) * np.log10(1 + np.abs(gains)), color=["C2" if s else "0.6" for *_, s in rows])
        ax.set_yticks(y, [n for n, *_ in rows])
        ax.axvline(0, color="0.3", lw=0.6)
        ax.set_xlabel("sign(gain) log10(1 + |held-out gain|), gain in noise units (green: significant)")
        ax.set_title(f"answer: {d.effect}", fontsize=9)
        save(fig, path)
    return path


def correlations(d: Diagnosis, path: Path) -> Path:
    """Correlation of the declared arm's residual with the response to torques like each signal, by phase."""
    corr = d.before.correlation
    phases = list(corr)
    signals = list(next(iter(corr.values())))
    M = np.array([[corr[p][s] for s in signals] for p in phases])
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(7.5, 3.2))
        im = ax.imshow(M, cmap="RdBu_r", vmin=-1, vmax=1, aspect="auto")
        ax.set_xticks(range(len(signals)), signals, rotation=30, ha="right")
        ax.set_yticks(range(len(phases)), phases)
        ax.grid(False)
        for i in range(len(phases)):
            for j in range(len(signals)):
                if not math.isnan(M[i, j]):
                    ax.text(j, i, f"{M[i, j]:+.2f}", ha="center", va="center", fontsize=7)
        fig.colorbar(im, ax=ax, label="correlation")
        ax.set_title("residual vs. the response to a hub torque like each signal", fontsize=9)
        save(fig, path)
    return path


def experiment(d: Diagnosis, path: Path) -> Path:
    """The fresh experiment: joint error of the slew planned with the declared and with the augmented arm."""
    e = d.experiment
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(8, 3.4))
        for run, law, color, name in zip(e.runs, e.laws, (BEFORE, AFTER), ("planned with the declared arm",
                                         "planned with the augmented arm, compensated"), strict=True):
            ref = law.reference(run.t)
            ax.plot(run.t, (run.theta_c - ref.theta_c) * DEG, color=color, lw=0.9, label=name)
        ax.axvspan(0, e.move.T, color="0.93", zorder=-1)
        ax.set_xlabel("t [s]")
        ax.set_ylabel(r"$\theta_c - \theta_{c,ref}$ [deg]")
        ax.legend(loc="best")
        ax.set_title(f"fresh experiment ({e.move.controller}, {math.degrees(e.move.theta_f - e.move.theta_i):g} deg in "
                     f"{e.move.T:g} s): final error {e.final_before * DEG:+.3g} -> {e.final_after * DEG:+.3g} deg",
                     fontsize=8)
        save(fig, path)
    return path


def figures(d: Diagnosis, folder: str | os.PathLike) -> list[Path]:
    """All figures of a diagnosis as PNG files in folder."""
    out = Path(folder)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"plot: cannot create the folder '{out}' ({exc.strerror})") from None
    files = [replay(d, out / "replay.png"), prediction(d, out / "prediction.png"),
             spectrum(d, out / "spectrum.png"), ranking(d, out / "ranking.png"),
             correlations(d, out / "correlations.png")]
    if d.experiment:
        files.append(experiment(d, out / "experiment.png"))
    return files
