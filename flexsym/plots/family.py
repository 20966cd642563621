"""Figures of a payload-scheduled plan family (flexsym.planning.family) and of its closed-loop check."""

from __future__ import annotations

import os
from collections.abc import Mapping

import matplotlib.pyplot as plt
import numpy as np

from flexsym.planning.family import PlanFamily
from flexsym.plots import STYLE, save


def family_figure(family: PlanFamily, path: str | os.PathLike, count: int = 5) -> None:
    """tau_d (eq. 11) and the joint reference's deviation from the mean payload's, at `count` payloads of the range,
    and the first modes' frequencies over the range (from the interpolants)."""
    lo, hi = family.payload
    t = np.linspace(-0.05 * family.T, 1.1 * family.T, 2000)
    mean = family.at(family.mean).evaluate(t)
    grid = np.linspace(lo, hi, 101)
    freqs = np.array([family.at(float(m)).model.modes.frequencies_hz for m in grid])
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(3, 1, figsize=(7, 8))
        for k, mp in enumerate(np.linspace(lo, hi, count)):
            p = family.at(float(mp)).evaluate(t)
            color = plt.cm.viridis(k / max(count - 1, 1))
            ax[0].plot(t, p.tau_d, color=color, label=f"Mp = {mp:.3g} kg")
            ax[1].plot(t, np.degrees(p.theta_c - mean.theta_c) * 1e3, color=color)
        ax[0].set_ylabel(r"$\tau_d$ [N m]  (eq. 11)")
        ax[0].legend(ncol=2)
        ax[1].set_ylabel(r"$\theta_{c,d} - \theta_{c,d}(\bar M_p)$ [mdeg]")
        ax[1].set_xlabel("t [s]")
        for a in ax[:2]:
            a.axvspan(0, family.T, color="0.9", zorder=-1)
        for i in range(freqs.shape[1]):
            ax[2].plot(grid, freqs[:, i] / freqs[0, i], label=f"mode {i + 1} ({freqs[0, i]:.3g} Hz at {lo:g} kg)")
        ax[2].set_xlabel("payload mass Mp [kg]")
        ax[2].set_ylabel("f / f(lo)")
        ax[2].legend()
        bound = max(family.bound.values())
        fig.suptitle(f"plan family: {np.degrees(family.theta_f - family.theta_i):.0f} deg in {family.T:g} s over "
                     f"Mp in [{lo:g}, {hi:g}] kg; Chebyshev degree {family.chebyshev_degree}, bound {bound:.1e}")
        save(fig, path)


def scheduling_figure(payloads: np.ndarray, residual: Mapping[str, np.ndarray], peak: Mapping[str, np.ndarray],
                      first_mode_hz: np.ndarray, path: str | os.PathLike, title: str) -> None:
    """Closed-loop check over the payload range: the residual tip vibration and the peak torque of each law
    (same keys in residual and peak), and the first link mode's frequency."""
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(3, 1, figsize=(7, 8), sharex=True)
        for k, (name, r) in enumerate(residual.items()):
            ax[0].semilogy(payloads, np.asarray(r) * 1e3, "o-", color=f"C{k}", ms=3, label=name)
            ax[1].plot(payloads, peak[name], "o-", color=f"C{k}", ms=3, label=name)
        ax[0].set_ylabel("residual tip deflection [mrad]")
        ax[0].legend(loc="lower left", bbox_to_anchor=(0.0, 1.0), ncol=len(residual))  # above the curves
        ax[1].set_ylabel("peak |tau| [N m]")
        ax[2].plot(payloads, first_mode_hz, "k.-")
        ax[2].set_ylabel("first link mode [Hz]")
        ax[2].set_xlabel("payload mass Mp [kg]")
        fig.suptitle(title, y=0.995)
        save(fig, path)
