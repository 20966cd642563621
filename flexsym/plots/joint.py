"""Figure of elastic-joint plans: motor torque, motor / hub / tip angles, tip deflection."""

from __future__ import annotations

import os
from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np

from flexsym.planning.joint import signals
from flexsym.planning.plan import Plan
from flexsym.plots import STYLE, save


def joint_figure(plans: Sequence[Plan], path: str | os.PathLike, title: str = "") -> None:
    """One column per distinct T, one line style per arm: torque, angles, tip deflection."""
    times = sorted({p.T for p in plans}, reverse=True)
    names = list(dict.fromkeys(p.model.modes.arm.name for p in plans))
    deg = 180 / np.pi
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(3, len(times), figsize=(5.2 * len(times), 8), sharex="col", squeeze=False)
        for plan in plans:
            col = times.index(plan.T)
            style = ["-", "--", ":", "-."][names.index(plan.model.modes.arm.name) % 4]
            t = np.linspace(-0.05 * plan.T, 1.25 * plan.T, 2500)
            s = signals(plan, t)
            name = plan.model.modes.arm.name
            ax[0, col].plot(t, s.tau_d, style, color="C3", label=name)
            ax[1, col].plot(t, s.theta_m * deg, style, color="C0", label=rf"motor $\theta_m$, {name}")
            ax[1, col].plot(t, s.theta_hub * deg, style, color="C1", label=rf"hub, {name}")
            ax[1, col].plot(t, s.theta_t * deg, style, color="C2", label=rf"tip $\theta_t$, {name}")
            ax[2, col].plot(t, s.tip_deflection * 1e3, style, color="C4", label=name)
        for col, T in enumerate(times):
            ax[0, col].set_title(f"T = {T:g} s")
            ax[2, col].set_xlabel("t [s]")
            for a in ax[:, col]:
                a.axvspan(0, T, color="0.92", zorder=-1)
        ax[0, 0].set_ylabel(r"motor torque $\tau_d$ [N m]")
        ax[1, 0].set_ylabel("angle [deg]")
        ax[2, 0].set_ylabel(r"tip deflection $w(l)$ [mm]")
        ax[0, 0].legend()
        ax[1, 0].legend(fontsize="small", ncol=1)
        if title:
            fig.suptitle(title)
        save(fig, path)
