"""The paper's Figs. 4-9 from simulated slews (flexsym.bench.experiment.Slew): torque, joint, tip, tip acceleration."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib.pyplot as plt
import numpy as np

from flexsym.plots import STYLE, save

if TYPE_CHECKING:
    from flexsym.bench.experiment import Slew

DEG = 180 / np.pi
_LABEL = {"ff": "feedforward (11)", "ff+fc": "feedforward (11) + friction comp. (13)",
          "ff+fc+pd": "rest-to-rest (11) + (13) + joint PD (12)", "rigid_pd": "comparison law (14) + (13)"}


def _motion(ax: plt.Axes, T: float) -> None:
    ax.axvspan(0, T, color="0.93", zorder=-1)
    ax.set_xlabel("t [s]")


def _torque(ax: plt.Axes, s: Slew) -> None:
    run, law = s.run, s.controller.law
    zero = np.zeros_like(run.t)
    ax.plot(run.t, run.tau, lw=0.8, label=r"applied $\tau$")
    ax.plot(run.t, law.evaluate(run.t, zero, zero)[1], "--", color="C3", lw=1, label="feedforward incl. (13)")
    limit = s.run.bench.saturation
    if limit < 1.5 * np.max(np.abs(run.tau)):
        for y in (-limit, limit):
            ax.axhline(y, color="0.5", lw=0.6, ls=":")
    ax.set_ylabel("torque [N m]")
    ax.legend(loc="upper right")
    _motion(ax, s.law.T)


def _bending(ax: plt.Axes, s: Slew) -> None:
    # The paper defines the bending from theta (Fig. 5b) but quotes 1.5 deg, which is theta_t - theta_c,
    # the bending strain gauges measure from the clamped joint: both are drawn.
    run = s.run
    tip = run.true("theta_t")
    ax.plot(run.t, (tip - run.x[:, 0]) * DEG, color="C2", lw=0.8, label=r"$\theta_t - \theta$")
    ax.plot(run.t, (tip - run.true("theta_c")) * DEG, color="C4", lw=0.8, alpha=0.8, label=r"$\theta_t - \theta_c$")
    ax.set_ylabel("tip bending [deg]")
    ax.legend(loc="upper right")
    _motion(ax, s.law.T)


def _angle(ax: plt.Axes, err_ax: plt.Axes, s: Slew, name: str) -> None:
    run, ref = s.run, s.controller.law.reference(s.run.t)
    meas = run.theta_c if name == "theta_c" else run.theta_t
    target = ref.theta_c if name == "theta_c" else ref.theta_t
    sym = r"\theta_c" if name == "theta_c" else r"\theta_t"
    ax.plot(run.t, meas * DEG, lw=1, label=f"${sym}$ measured")
    ax.plot(run.t, target * DEG, "--", lw=1, label="reference")
    ax.set_ylabel(f"${sym}$ [deg]")
    ax.legend(loc="lower right")
    _motion(ax, s.law.T)
    err = (meas - target) * DEG
    err_ax.plot(run.t, err, lw=0.8, color="C3")
    err_ax.set_ylabel(f"${sym}$ error [deg]")
    err_ax.set_title(f"peak |error| {np.max(np.abs(err)):.3f} deg", fontsize=8)
    _motion(err_ax, s.law.T)


def _pair(title: str, path: Path, left: tuple, right: tuple) -> Path:
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
        for a, (draw, s, sub) in zip(ax, (left, right), strict=True):
            draw(a, s)
            a.set_title(sub)
        fig.suptitle(title)
        save(fig, path)
    return path


def fig4(s: Slew, path: Path) -> Path:
    """Fig. 4: the applied feedforward torque (friction compensation included, none after T)."""
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(7, 3.6))
        _torque(ax, s)
        fig.suptitle(f"Fig. 4 - applied torque, {_LABEL[s.kind]}")
        save(fig, path)
    return path


def fig5(s: Slew, path: Path) -> Path:
    """Fig. 5: clamped joint angle (a) and tip bending (b) under feedforward."""
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(1, 3, figsize=(13, 3.6))
        _angle(ax[0], ax[1], s, "theta_c")
        _bending(ax[2], s)
        ax[0].set_title("(a) clamped joint angle")
        ax[2].set_title("(b) bending at the tip")
        fig.suptitle(f"Fig. 5 - {_LABEL[s.kind]}: final joint error "
                     f"{s.metrics.final_joint_error * DEG:+.3f} deg")
        save(fig, path)
    return path


def fig6(s: Slew, path: Path) -> Path:
    """Fig. 6: applied torque with the joint PD (a), tip bending (b)."""
    return _pair(f"Fig. 6 - {_LABEL[s.kind]}", path, (_torque, s, "(a) applied torque"),
                 (_bending, s, "(b) bending at the tip"))


def fig7(s: Slew, path: Path) -> Path:
    """Fig. 7: clamped joint angle (a) and tip angle (b) with their references and errors."""
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(2, 2, figsize=(10, 6.4), sharex=True)
        _angle(ax[0, 0], ax[1, 0], s, "theta_c")
        _angle(ax[0, 1], ax[1, 1], s, "theta_t")
        for a in ax[0]:
            a.set_xlabel("")
        fig.suptitle(f"Fig. 7 - {_LABEL[s.kind]}: (a) clamped joint angle, (b) tip angle")
        save(fig, path)
    return path


def fig8(s: Slew, path: Path) -> Path:
    """Fig. 8: the comparison law: applied torque (a), tip bending (b)."""
    return _pair(f"Fig. 8 - {_LABEL[s.kind]}, 7th-degree rigid reference", path,
                 (_torque, s, "(a) applied torque"), (_bending, s, "(b) bending at the tip"))


def fig9(rest: Slew, rigid: Slew, path: Path) -> Path:
    """Fig. 9: tip acceleration of the rest-to-rest method (a) and of the comparison law (b), same scale."""
    lim = 1.05 * max(np.max(np.abs(s.run.tip_acc)) for s in (rest, rigid))
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(1, 2, figsize=(10, 3.8), sharey=True)
        for a, s, sub in zip(ax, (rest, rigid), ("(a) rest-to-rest method", "(b) comparison law (14)"), strict=True):
            m = s.metrics
            a.plot(s.run.t, s.run.tip_acc, lw=0.6)
            _motion(a, s.law.T)
            a.set_ylim(-lim, lim)
            a.set_title(f"{sub}\nafter T: rms {m.residual_tip_acc_rms:.2f}, peak {m.residual_tip_acc_peak:.2f} "
                        r"rad/s$^2$", fontsize=8)
            inset = a.inset_axes((0.6, 0.08, 0.38, 0.3))
            after = s.run.t >= s.law.T
            inset.plot(s.run.t[after], s.run.tip_acc[after], lw=0.5, color="C1")
            inset.set_title("after T", fontsize=7)
            inset.tick_params(labelsize=6)
        ax[0].set_ylabel(r"tip acceleration $\ddot\theta_t$ [rad/s$^2$]")
        fig.suptitle("Fig. 9 - tip acceleration")
        save(fig, path)
    return path


def paper_figures(slews: Mapping[str, Slew], folder: Path) -> list[Path]:
    """Figs. 4-9 as PNG files in folder, from the slews of flexsym.bench.experiment.paper_slews."""
    folder.mkdir(parents=True, exist_ok=True)
    ff, pd, rigid = slews["ff+fc"], slews["ff+fc+pd"], slews["rigid_pd"]
    return [fig4(ff, folder / "fig4_feedforward_torque.png"), fig5(ff, folder / "fig5_feedforward_joint_tip.png"),
            fig6(pd, folder / "fig6_pd_torque_bending.png"), fig7(pd, folder / "fig7_pd_joint_tip.png"),
            fig8(rigid, folder / "fig8_comparison_torque_bending.png"),
            fig9(pd, rigid, folder / "fig9_tip_acceleration.png")]
