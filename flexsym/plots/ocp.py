"""Figures of the optimal-control problems: torque profiles side by side, and the minimum-norm convergence."""

from __future__ import annotations

import os
from collections.abc import Mapping

import matplotlib.pyplot as plt
import numpy as np

from flexsym.planning.ocp import TorqueProfile
from flexsym.planning.plan import Plan
from flexsym.plots import STYLE, save


def profiles_figure(profiles: Mapping[str, Plan | TorqueProfile], path: str | os.PathLike, *,
                    torque_max: float | None = None) -> None:
    """Joint reference, torque and nominal tip deflection of several plans of one move (Plan or TorqueProfile).

    The tip deflection w(l) is the model's own output along each planned motion: what the nominal arm does with
    that torque, without feedback.
    """
    first = next(iter(profiles.values()))
    T = first.T
    ends = np.array([-0.05 * T, 1.15 * T])
    deg = 180 / np.pi
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(3, 1, figsize=(7, 7.5), sharex=True)
        for i, (label, p) in enumerate(profiles.items()):
            # a sampled profile on its own grid (exact, and the steps show); a plan finely
            steps = isinstance(p, TorqueProfile)
            t = np.sort(np.concatenate([ends, p.t])) if steps else np.linspace(*ends, 3000)
            s = p.evaluate(t)
            C, _ = p.model.output("tip_deflection")
            style = {"color": f"C{i}", "drawstyle": "steps-post" if steps else "default"}
            ax[0].plot(t, s.theta_c * deg, color=f"C{i}", label=label)
            ax[1].plot(t, s.tau_d, **style, label=f"{label}: peak {np.max(np.abs(s.tau_d)):.3f} N m")
            ax[2].plot(t, 1e3 * (s.x @ C), color=f"C{i}", label=label)
        if torque_max is not None:
            for sign in (1, -1):
                ax[1].axhline(sign * torque_max, color="0.4", lw=0.8, ls="--")
        ax[0].set_ylabel(r"joint reference $\theta_{c,d}$ [deg]")
        ax[1].set_ylabel(r"torque $\tau_d$ [N m]")
        ax[1].legend(loc="upper right")
        ax[2].set_ylabel("nominal tip deflection $w(l)$ [mm]")
        ax[2].set_xlabel("t [s]")
        ax[0].legend(loc="lower right")
        for a in ax:
            a.axvspan(0, T, color="0.93", zorder=-1)
        fig.suptitle(f"{np.degrees(first.theta_f - first.theta_i):.0f} deg in {T:g} s, n_e = {first.model.n}")
        save(fig, path)


def convergence_figure(errors: Mapping[str, tuple[np.ndarray, np.ndarray]], path: str | os.PathLike) -> None:
    """Torque error of the minimum-norm OCP against the closed-form plan, per step size (log-log).

    errors: label -> (steps dt in s, max |tau - tau_d| / peak tau_d).
    """
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(6, 4.2))
        for i, (label, (dt, e)) in enumerate(errors.items()):
            ax.loglog(dt, e, "o-", color=f"C{i}", label=label)
        dt_all = np.concatenate([np.asarray(d) for d, _ in errors.values()])
        e_all = np.concatenate([np.asarray(e) for _, e in errors.values()])
        ref = np.array([dt_all.min(), dt_all.max()])
        for order, ls in ((1, ":"), (2, "--")):
            ax.loglog(ref, 2 * e_all.max() * (ref / ref[1]) ** order, color="0.5", ls=ls, lw=0.9,
                      label=f"order {order}")
        ax.set_xlabel("step dt [s]")
        ax.set_ylabel(r"max $|\tau - \tau_d|$ / peak $\tau_d$")
        ax.set_title("minimum-norm OCP against the closed-form polynomial plan")
        ax.legend()
        save(fig, path)
