"""Figures of the planner comparison: applied torques, tip deflection (whole run and the residual window), and
the sensitivity of the residual vibration to the plant's frequency error."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from flexsym.bench.laws import PLANNERS, ROBUST
from flexsym.plots import STYLE, save
from flexsym.studies.compare import FREQ_ERROR, Comparison, PlannerResult

#: the planners of the output-based method and the OCP, and those built on the rigid polynomial
FAMILIES = {"flat output and OCP": ("polynomial", "polynomial_min_degree", "bang_coast_bang"),
            "robust closed loop (issue 13)": ("polynomial", "polynomial_robust", "bang_coast_bang_robust"),
            "rigid polynomial, PD, shaping": ("rigid_pd", "zv", "zvd", "ei")}


def _color(name: str) -> str:
    return f"C{PLANNERS.index(name)}"


def _families(c: Comparison) -> list[tuple[str, list[PlannerResult]]]:
    out = [(title, [c.planners[n] for n in names if n in c.planners]) for title, names in FAMILIES.items()]
    return [(title, rs) for title, rs in out if rs]


def _title(c: Comparison) -> str:
    m = c.move
    return (f"{np.degrees(m.theta_f - m.theta_i):.0f} deg in {m.T:g} s, {c.bench.modes}-mode plant, "
            f"limit {c.torque_max_used:.3g} N m")


def torque_figure(c: Comparison, path: str | os.PathLike) -> None:
    """Applied torque of every planner over the move and 0.2 s after it, with the limits."""
    fams = _families(c)
    T = c.move.T
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(len(fams), 1, figsize=(7.5, 3.0 * len(fams)), sharex=True, squeeze=False)
        for ax, (title, results) in zip(axes[:, 0], fams, strict=True):
            for r in results:
                keep = r.run.t <= T + 0.2
                ax.plot(r.run.t[keep], r.run.tau[keep], color=_color(r.name), lw=1.0,
                        label=f"{r.name}: peak {r.metrics.peak_torque:.2f} N m")
            for sign in (1, -1):
                ax.axhline(sign * c.torque_max_used, color="0.4", lw=0.8, ls="--")
                if c.torque_max_lifted:
                    ax.axhline(sign * c.torque_max_arm, color="0.4", lw=0.8, ls=":")
            ax.axvspan(0, T, color="0.94", zorder=-1)
            ax.set_title(title)
            ax.set_ylabel("applied torque [N m]")
            ax.legend(loc="upper right", fontsize=8)
        axes[-1, 0].set_xlabel("t [s]")
        note = f" (dashed: limit used; dotted: the arm's {c.torque_max_arm:g} N m)" if c.torque_max_lifted else ""
        fig.suptitle(_title(c) + note, fontsize=9)
        save(fig, path)


def deflection_figure(c: Comparison, path: str | os.PathLike) -> None:
    """Tip deflection theta_t - theta_c over the run (measured, as the metrics), and zoomed on [T, T + window]
    from the true state, below the sensor floor (legend: the measured and the true residual peak)."""
    fams = _families(c)
    T = c.move.T
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(len(fams), 2, figsize=(10, 3.0 * len(fams)), squeeze=False)
        for row, (title, results) in zip(axes, fams, strict=True):
            for r in results:
                d = r.run.theta_t - r.run.theta_c
                after = r.run.t >= T
                row[0].plot(r.run.t, np.degrees(d), color=_color(r.name), lw=0.9,
                            label=f"{r.name}: peak {np.degrees(r.peak_tip_deflection):.2f} deg")
                true = r.run.true("theta_t") - r.run.theta_c_true
                peaks = (r.metrics.residual_tip_deflection_peak, r.at_factor(1.0).true_residual_tip_deflection_peak)
                row[1].plot(r.run.t[after], 1e3 * true[after], color=_color(r.name), lw=0.8,
                            label=f"{r.name}: {1e3 * peaks[0]:.2f} / {1e3 * peaks[1]:.2f} mrad")
            row[0].axvspan(0, T, color="0.94", zorder=-1)
            row[0].set_ylabel(r"$\theta_t - \theta_c$ [deg]")
            row[0].set_title(title)
            row[1].set_ylabel(r"true $\theta_t - \theta_c$ after T [mrad]")
            row[1].set_title("residual, true state (peak: measured / true)")
            for ax in row:
                ax.legend(loc="upper right", fontsize=7)
        for ax in axes[-1]:
            ax.set_xlabel("t [s]")
        fig.suptitle(_title(c), fontsize=9)
        save(fig, path)


def sensitivity_figure(c: Comparison, path: str | os.PathLike) -> None:
    """Residual vibration against the ratio of the plant's true frequencies to the planning model's: the
    measured peak tip deflection (the table's), the same from the true state, and the tip acceleration RMS."""
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(1, 3, figsize=(13, 4))
        for r in c.planners.values():
            f = np.array(sorted(r.sensitivity))
            o = [r.sensitivity[x] for x in f]
            style = {"color": _color(r.name), "marker": "o", "ms": 3, "lw": 2.2 if r.name in ROBUST else 1.0,
                     "label": r.name}
            ax[0].semilogy(f, [1e3 * x.metrics.residual_tip_deflection_peak for x in o], **style)
            ax[1].semilogy(f, [1e3 * x.true_residual_tip_deflection_peak for x in o], **style)
            ax[2].semilogy(f, [x.metrics.residual_tip_acc_rms for x in o], **style)
        ax[0].set_title("measured (encoder, tip sensor noise)")
        ax[0].set_ylabel("residual tip deflection peak [mrad]")
        ax[1].set_title("true state (no sensor floor)")
        ax[1].set_ylabel("residual tip deflection peak [mrad]")
        ax[2].set_title("measured")
        ax[2].set_ylabel(r"residual tip acceleration RMS [rad/s$^2$]")
        for a in ax:
            a.set_xlabel("true frequencies / planning model's")
            a.axvline(1.0, color="0.5", lw=0.8)
        ax[1].legend(fontsize=8)
        fig.suptitle(_title(c) + f"; residual over [T, T + {c.window:g} s]; planners keep the nominal model",
                     fontsize=9)
        save(fig, path)


def summary_figure(comparisons: Sequence[Comparison], path: str | os.PathLike) -> None:
    """Per planner against the move time: applied peak torque, the measured residual tip deflection on the
    nominal plant (its sensor floor is about 0.4-0.6 mrad), and the worse of the frequencies 10 % off."""
    Ts = [c.move.T for c in comparisons]
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(1, 3, figsize=(13, 4))
        for name in PLANNERS:
            rs = [c.planners[name] for c in comparisons if name in c.planners]
            if len(rs) != len(comparisons):
                continue
            style = {"color": _color(name), "marker": "o", "ms": 4, "lw": 1.0, "label": name}
            ax[0].semilogy(Ts, [r.metrics.peak_torque for r in rs], **style)
            ax[1].semilogy(Ts, [1e3 * r.metrics.residual_tip_deflection_peak for r in rs], **style)
            worst = [max(r.at_factor(1 - FREQ_ERROR).metrics.residual_tip_deflection_peak,
                         r.at_factor(1 + FREQ_ERROR).metrics.residual_tip_deflection_peak) for r in rs]
            ax[2].semilogy(Ts, [1e3 * w for w in worst], **style)
        ax[0].set_ylabel("applied peak torque [N m]")
        ax[1].set_ylabel("residual tip deflection peak [mrad]")
        ax[1].set_title("nominal plant (measured; sensor floor ~0.5 mrad)")
        ax[2].set_ylabel("residual tip deflection peak [mrad]")
        ax[2].set_title(f"worse of true frequencies -{100 * FREQ_ERROR:g} % / +{100 * FREQ_ERROR:g} %")
        for a in ax:
            a.set_xlabel("move time T [s]")
        ax[0].legend(fontsize=8)
        c0 = comparisons[0]
        fig.suptitle(f"{np.degrees(c0.move.theta_f - c0.move.theta_i):.0f} deg slews, {c0.bench.modes}-mode plant "
                     "with friction, encoder and noise; same joint PD for all", fontsize=9)
        save(fig, path)


def comparison_figures(c: Comparison, out_dir: str | os.PathLike, prefix: str = "compare") -> list[Path]:
    """The three figures as <prefix>_torque.png, <prefix>_tip_deflection.png, <prefix>_sensitivity.png."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = [out / f"{prefix}_{name}.png" for name in ("torque", "tip_deflection", "sensitivity")]
    for draw, f in zip((torque_figure, deflection_figure, sensitivity_figure), files, strict=True):
        draw(c, f)
    return files
