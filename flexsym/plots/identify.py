"""Figures of the identification: Fig. 3 (measured FRF vs the identified model) and the friction regression."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from flexsym.plots import STYLE, save
from flexsym.studies.identify.friction import FrictionFit
from flexsym.studies.identify.methods import Identification
from flexsym.studies.identify.modal_fit import ModalFit

_UNITS = {"theta_c": r"(rad/s$^2$)/(N m)", "theta_t": r"(rad/s$^2$)/(N m)", "tip_acc": r"(rad/s$^2$)/(N m)"}


def _db(h: np.ndarray) -> np.ndarray:
    return 20 * np.log10(np.maximum(np.abs(h), 1e-300))


def frf_figure(fit: ModalFit, path: str | os.PathLike,
               reference: Callable[[np.ndarray], np.ndarray] | None = None, reference_label: str = "plant model",
               ) -> None:
    """Fig. 3 style: |s^2 H| in dB against Hz, measured (H1) and identified, phase, coherence.

    For theta_c this is the joint acceleration FRF of the paper's Fig. 3. `reference(f)` may add
    another FRF of the same output (the simulated plant's own model, say), in the units of fit.frf.H.
    """
    frf = fit.frf
    lo, hi = fit.band_hz
    sel = (frf.f >= lo) & (frf.f <= hi)
    f = frf.f[sel]
    fine = np.linspace(lo, hi, 4000)
    to_acc = (2j * np.pi * fine) ** (2 - frf.order)
    model = fit.response(fine) * to_acc
    measured = frf.acceleration[sel]
    what = "joint acceleration" if fit.output == "theta_c" else f"{fit.output} (as acceleration)"
    unit = _UNITS.get(fit.output, r"(1/(m s$^2$))/(N m)")
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(3, 1, figsize=(7.5, 7.5), sharex=True, gridspec_kw={"height_ratios": [3, 1.6, 1]})
        ax[0].plot(f, _db(measured), color="0.35", lw=0.8, label="plant (H1 estimate)")
        ax[0].plot(fine, _db(model), color="C3", lw=1.4, ls="--", label="identified model")
        # the measured phase is drawn on the model's branch (model phase + phase of the ratio), so a
        # value at -179 deg next to a model at +179 deg shows as the 2 deg it differs by
        at_f = fit.response(f) * (2j * np.pi * f) ** (2 - frf.order)
        ax[1].plot(f, np.degrees(np.angle(at_f) + np.angle(measured / at_f)), ".", color="0.35", ms=1.5)
        ax[1].plot(fine, np.degrees(np.angle(model)), color="C3", lw=1.0, ls="--")
        if reference is not None:
            ref = reference(fine) * to_acc
            ax[0].plot(fine, _db(ref), color="C0", lw=0.9, ls=":", label=reference_label)
        for fi in fit.frequencies_hz:
            for a in ax:
                a.axvline(fi, color="C3", lw=0.6, alpha=0.4)
        ax[0].set_ylabel(f"|{what}| [dB re 1 {unit}]")
        ax[0].legend(loc="lower right")
        labels = ", ".join(f"{fi:.2f}" for fi in fit.frequencies_hz)
        ax[0].set_title(f"{what} frequency response, plant vs identified model: f = {labels} Hz, "
                        f"fit rmse {fit.fit_rmse:.3f}", fontsize=9)
        ax[1].set_ylabel("phase [deg]")
        ax[1].set_ylim(-200, 200)
        ax[1].set_yticks([-180, -90, 0, 90, 180])
        ax[2].plot(f, frf.coherence[sel], color="C2", lw=0.8)
        ax[2].set_ylim(0, 1.05)
        ax[2].set_ylabel(r"coherence $\gamma^2$")
        ax[2].set_xlabel("frequency [Hz]")
        ax[2].set_xlim(lo, hi)
        save(fig, path)


def _as_recorded(H: np.ndarray, f: np.ndarray, dt: float, differenced: bool) -> np.ndarray:
    """An FRF of the twice-differenced output back to the output as recorded (discrete.py notes)."""
    if not differenced:
        return H
    z = np.exp(2j * np.pi * f * dt)
    return H * z * dt**2 / (z - 1) ** 2


def identification_figure(result: Identification, path: str | os.PathLike) -> None:
    """The identification at a glance. h1: the Fig. 3 figure (:func:`frf_figure`). periodic, subspace: the
    measured FRF (periodic: the excited lines with +-2 sigma; subspace: the plain whole-record FFT ratio, leakage
    and all) against the fitted model, its phase, and the stabilisation diagram with the selected modes."""
    if result.modal_fit is not None:
        frf_figure(result.modal_fit, path)
        return
    dt = 1 / result.sample_rate_hz
    lo, hi = result.band_hz
    differenced = result.output_order == 0
    if result.periodic is not None:
        f = result.periodic.f
        H = _as_recorded(result.periodic.H, f, dt, differenced)
        err = np.abs(_as_recorded(result.periodic.sigma, f, dt, differenced))
        label = f"periodic FRF, {result.periodic.periods} periods of {result.periodic.period} samples"
    else:
        u, y = result.signals
        dt = result.model.dt  # the signals as fitted, decimated where the method decimated them
        f_all = np.fft.rfftfreq(len(u), dt)
        with np.errstate(divide="ignore", invalid="ignore"):
            H_all = np.fft.rfft(y) / np.fft.rfft(u)
        sel = (f_all >= lo) & (f_all <= hi)
        f, H = f_all[sel], _as_recorded(H_all[sel], f_all[sel], dt, differenced)
        err = None
        label = "whole-record FFT ratio Y/U (not averaged, leaks)"
    to_acc = (2j * np.pi * f) ** (2 - result.output_order)
    fine = np.linspace(max(lo, 1e-3), hi, 3000)
    model = result.response(fine) * (2j * np.pi * fine) ** (2 - result.output_order)
    at_f = result.response(f) * to_acc
    measured = H * to_acc
    what = "joint acceleration" if result.output == "theta_c" else f"{result.output} (as acceleration)"
    with plt.rc_context(STYLE):
        fig = plt.figure(figsize=(11, 7))
        grid = fig.add_gridspec(2, 2, width_ratios=[1.5, 1], height_ratios=[3, 1.6])
        mag = fig.add_subplot(grid[0, 0])
        phase = fig.add_subplot(grid[1, 0], sharex=mag)
        diag = fig.add_subplot(grid[:, 1])
        if err is not None:
            rel = np.minimum(2 * err / np.abs(H), 0.99)
            mag.fill_between(f, _db(measured * (1 - rel)), _db(measured * (1 + rel)), color="0.8", lw=0,
                             label=r"$\pm 2\sigma$ from the period scatter")
        mag.plot(f, _db(measured), ".-" if err is not None else "-", color="0.35", ms=3, lw=0.7, label=label)
        mag.plot(fine, _db(model), color="C3", lw=1.3, ls="--",
                 label=f"identified sampled modal model ({result.method})")
        phase.plot(f, np.degrees(np.angle(at_f) + np.angle(measured / at_f)), ".", color="0.35", ms=2.5)
        phase.plot(fine, np.degrees(np.angle(model)), color="C3", lw=1.0, ls="--")
        for fi in result.frequencies_hz:
            for a in (mag, phase):
                a.axvline(fi, color="C3", lw=0.6, alpha=0.4)
        mag.set_ylabel(f"|{what}| per N m [dB]")
        mag.legend(loc="lower right", fontsize=7)
        labels = ", ".join(f"{fi:.3g} Hz ({z:.2%})" for fi, z in zip(result.frequencies_hz, result.damping,
                                                                         strict=True))
        mag.set_title(f"{Path(result.source).name}: {what}, method {result.method}\nf (zeta) = {labels}; "
                      f"fit rmse {result.fit_rmse:.3f}, SNR >= {result.snr_min:.0f} dB", fontsize=8)
        phase.set_ylabel("phase [deg]")
        phase.set_ylim(-200, 200)
        phase.set_yticks([-180, -90, 0, 90, 180])
        phase.set_xlabel("frequency [Hz]")
        phase.set_xlim(lo, hi)
        d = result.diagram
        for n, fr, z, st in zip(d.orders, d.freq_hz, d.damping, d.stable, strict=True):
            keep = (z > 0) & (z < 0.5) & (fr <= 0.5 * result.sample_rate_hz)
            diag.plot(fr[keep & ~st], np.full((keep & ~st).sum(), n), "o", mfc="none", mec="0.6", ms=4)
            diag.plot(fr[keep & st], np.full((keep & st).sum(), n), "o", color="C0", ms=4)
        diag.plot([], [], "o", mfc="none", mec="0.6", label="pole")
        diag.plot([], [], "o", color="C0", label="stable (f 1 %, zeta 25 % to the order below)")
        for fi in d.modes_hz:
            diag.axvline(fi, color="C3", lw=0.8, alpha=0.6)
        diag.axvspan(0, lo, color="0.92")
        diag.axvspan(hi, 0.5 * result.sample_rate_hz, color="0.92")
        diag.set_xlim(0, 0.5 * result.sample_rate_hz)
        diag.set_xlabel("frequency [Hz] (shaded: outside the excited band)")
        diag.set_ylabel("model order")
        diag.set_title("stabilisation diagram (PO-MOESP)\nred: the selected modes", fontsize=8)
        diag.legend(loc="lower right", fontsize=7)
        save(fig, path)


def friction_figure(fit: FrictionFit, path: str | os.PathLike) -> None:
    """Steady torque against joint speed, one point per constant-speed run, and the regression lines."""
    v = np.array([r.speed for r in fit.runs])
    tau = np.array([r.torque - fit.J * r.acceleration for r in fit.runs])  # what friction takes of it
    err = np.array([r.torque_std for r in fit.runs])
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(6.5, 4.2))
        ax.errorbar(v, tau, yerr=err, fmt="o", ms=4, color="0.3", capsize=2,
                    label=r"steady runs (mean torque $-$ J a, $\pm$1 std)")
        grid = np.linspace(min(v.min(), 0), max(v.max(), 0), 400)
        ax.plot(grid, fit.Fs * np.sign(grid) + fit.Fv * grid, color="C3",
                label=rf"$F_s$ sgn(v) + $F_v$ v: $F_s$ = {fit.Fs:.4f} N m, $F_v$ = {fit.Fv:.4f} N m s/rad")
        for reg, side, color in ((fit.positive, grid > 0, "C0"), (fit.negative, grid < 0, "C1")):
            ax.plot(grid[side], reg.coef[0] + reg.coef[1] * grid[side], ls=":", color=color,
                    label=f"per direction: {reg.coef[0]:+.4f} N m + {reg.coef[1]:.4f} v")
        ax.axhline(0, color="0.7", lw=0.6)
        ax.axvline(0, color="0.7", lw=0.6)
        ax.set_xlabel(r"joint speed $\dot\theta_c$ [rad/s]")
        ax.set_ylabel(r"steady torque $\tau_{ss}$ [N m]")
        ax.set_title("joint friction from constant-speed runs (linear regression, paper Sect. 4)", fontsize=9)
        ax.legend(fontsize=7, loc="upper left")
        save(fig, path)
