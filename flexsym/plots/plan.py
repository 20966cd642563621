"""Figure of a plan (eqs. 10-11)."""

from __future__ import annotations

import os

import matplotlib.pyplot as plt
import numpy as np

from flexsym.planning.plan import Plan
from flexsym.plots import STYLE, save


def plan_figure(plan: Plan, path: str | os.PathLike) -> None:
    """The planned motion: output, joint and tip references, nominal torque (eq. 11), deflection."""
    t = np.linspace(-0.05 * plan.T, 1.15 * plan.T, 3000)
    p = plan.evaluate(t)
    deg = 180 / np.pi
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(3, 1, figsize=(7, 7.5), sharex=True)
        ax[0].plot(t, p.y_d * deg, label="design output $y_d$")
        ax[0].plot(t, p.theta_c * deg, "--", label=r"clamped joint $\theta_{c,d}$")
        ax[0].plot(t, p.theta_t * deg, ":", label=r"tip $\theta_t$")
        ax[0].set_ylabel("angle [deg]")
        ax[0].legend()
        ax[1].plot(t, p.tau_d, color="C3")
        ax[1].set_ylabel(r"$\tau_d$ [N m]  (eq. 11)")
        # theta_t - theta_c is what the strain gauges see (the paper's "bending of 1.5 deg")
        ax[2].plot(t, (p.theta_t - p.theta_c) * deg, color="C2",
                   label=r"tip bending from the joint $\theta_t - \theta_c$")
        ax[2].plot(t, (p.theta_t - p.x[:, 0]) * deg, color="C4", alpha=0.7,
                   label=r"tip from the rigid angle $\theta_t - \theta$")
        ax[2].set_ylabel("angle [deg]")
        ax[2].set_xlabel("t [s]")
        ax[2].legend()
        for a in ax:
            a.axvspan(0, plan.T, color="0.9", zorder=-1)
        fig.suptitle(f"rest-to-rest plan: {np.degrees(plan.theta_f - plan.theta_i):.0f} deg in {plan.T:g} s, "
                     f"n_e = {plan.model.n}, degree {plan.degree}")
        save(fig, path)
