"""Figures of the identification: Fig. 3 (measured FRF vs the identified model) and the friction regression."""

from __future__ import annotations

import os
from collections.abc import Callable

import matplotlib.pyplot as plt
import numpy as np

from flexsym.identify.friction import FrictionFit
from flexsym.identify.modal_fit import ModalFit
from flexsym.plots import STYLE, save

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
