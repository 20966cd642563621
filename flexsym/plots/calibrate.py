"""The calibration's figure: worst-case residual against the move time for every planner, the target, the choice."""

from __future__ import annotations

import os

import matplotlib.pyplot as plt
import numpy as np

from flexsym.plots import STYLE


def search_figure(cal, path: str | os.PathLike) -> None:
    """Worst-case true residual tip deflection over the certification grid (mrad, log scale) against T for every
    planner (its scan and bisection trials; trials whose nominal feedforward exceeds the torque limit drawn as
    crosses at the top), the target line and the recommended planner's certified point."""
    target = 1e3 * cal.target
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(7.5, 4.5))
        values = [1e3 * t.worst for c in cal.certificates.values() for t in c.trials if t.worst is not None]
        top = max(values + [10 * target]) * 1.5
        colors = plt.get_cmap("tab10")
        for j, (name, c) in enumerate(cal.certificates.items()):
            run = [(t.T, 1e3 * t.worst) for t in c.trials if t.worst is not None]
            over = [t.T for t in c.trials if t.worst is None and t.feedforward_peak is not None]
            color = colors(j % 10)
            if run:
                T, w = np.array(run).T
                ax.plot(T, w, "o-", color=color, ms=3.5, lw=1.2,
                        label=name + (f" ({c.T:.3g} s)" if c.T is not None else " (none)"))
            if over:
                ax.plot(over, np.full(len(over), top), "x", color=color, ms=5, clip_on=False,
                        label=None if run else f"{name} (over the torque limit)")
        ax.axhline(target, color="k", ls="--", lw=1)
        ax.annotate(f"target {target:g} mrad", (ax.get_xlim()[0], target), xytext=(4, 4), textcoords="offset points",
                    fontsize=8)
        if cal.recommended:
            c = cal.certificates[cal.recommended]
            ax.plot([c.T], [1e3 * c.worst], marker="*", color="r", ms=16, ls="none", zorder=5,
                    label=f"recommended: {cal.recommended}, T = {c.T:.4g} s")
        ax.set_yscale("log")
        ax.set_ylim(top=top * 1.2)
        ax.set_xlabel("move time T [s]")
        ax.set_ylabel("worst-case true residual tip deflection [mrad]")
        ax.set_title(f"{np.degrees(cal.theta_f - cal.theta_i):g} deg over the box: frequency x "
                     f"{cal.box.freq[0]:.3f}-{cal.box.freq[1]:.3f}, friction x {cal.box.friction[0]:g}-"
                     f"{cal.box.friction[1]:g}, payload + {cal.box.payload[0]:g}-{cal.box.payload[1]:g} kg", fontsize=9)
        ax.legend(fontsize=7, ncol=2, loc="upper right")
        fig.set_layout_engine("constrained")
        fig.savefig(path)
        plt.close(fig)
