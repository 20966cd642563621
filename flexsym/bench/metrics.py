"""Figures of merit of one slew, from measured signals (a simulated `Run` or a record).

All in SI units, angles in rad. Errors are measured minus reference (positive: ahead of it). The
residual window is [T, T + window]:

* residual vibration: RMS and peak of the tip acceleration, and the peak of the tip deflection
  |theta_t - theta_c| (tip angle relative to the hub), as the strain gauges and the accelerometer see it;
* hunting_counts: encoder count changes in the window. Nothing the planner does moves the hub after
  T; the counts come from the joint loop itself. On the DMA arm (Fs = 0.0504 N m, one count
  q = 2 pi/16000 rad) a stuck joint breaks loose only when the PD torque kp e plus the reaction of the
  ringing link exceed Fs. With the paper's kp = 36.25 N m/rad a count is worth kp q = 0.014 N m, so the
  joint rests anywhere within +-3 counts and only a strongly ringing link (the rigid comparison law on
  fast moves) makes it walk. With kp q > Fs (kp > 128 N m/rad) and the target between two counts, the
  PD kicks the joint across the count edge and back: a limit cycle of +-1 count, which the
  controller's `deadband_counts` (zero position error within the band once the reference is at
  rest) stops. A friction compensation that stays on at rest (as in the example record) does it too.
* settling_time: from t = 0 until the tip angle stays within +-band of theta_f to the end of the data.
* first_mode (runs on the bench only, not from signals): damping ratio and natural frequency of the lowest
  oscillatory mode of the linearised loop the run had (`flexsym.model.lti.first_mode`): under the joint PD the hub
  on the PD spring swinging with the first link mode; feedforward only, the first mode of the open arm.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from flexsym.errors import InputError, param_error
from flexsym.model.modal import LoopMode

BAND = math.radians(0.1)  #: default settling band, rad
WINDOW = 1.0  #: default residual window after T, s


@dataclass(frozen=True)
class Metrics:
    peak_torque: float  #: max |tau|, N m
    final_joint_error: float  #: theta_c - theta_f at the last sample, rad
    peak_joint_error: float  #: max |theta_c - theta_c,ref|, rad
    peak_tip_error: float  #: max |theta_t - theta_t,ref|, rad
    residual_tip_acc_rms: float  #: rad/s^2, over [T, T + window]
    residual_tip_acc_peak: float  #: rad/s^2
    residual_tip_deflection_peak: float  #: max |theta_t - theta_c| over the window, rad
    hunting_counts: int  #: encoder count changes over the window
    settling_time: float | None  #: s from t = 0; None if the tip is outside the band at the end
    first_mode: LoopMode | None = None  #: of the linearised loop of a bench run; None for metrics of signals alone

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        if self.first_mode is None:
            del d["first_mode"]
        return d


def slew_metrics(t: np.ndarray, tau: np.ndarray, theta_c: np.ndarray, theta_t: np.ndarray, tip_acc: np.ndarray, *,
                 T: float, theta_f: float, theta_c_ref: np.ndarray, theta_t_ref: np.ndarray, resolution: float,
                 window: float = WINDOW, band: float = BAND) -> Metrics:
    """Metrics of one slew ending at T at theta_f; references sampled at t; resolution = encoder step, rad
    (0 for an ideal encoder, then any change of theta_c counts)."""
    if not (math.isfinite(window) and window > 0):
        raise param_error("window", f"must be a finite time > 0 s, got {window!r}")
    if not (math.isfinite(band) and band > 0):
        raise param_error("band", f"must be > 0, got {band!r}")
    dt = t[1] - t[0] if len(t) > 1 else 0.0
    if t[-1] + dt < T + window - 1e-9:  # the last sample holds until t[-1] + dt
        raise InputError(f"window: the data end at t = {t[-1]:g} s, before T + window = {T + window:g} s",
                         param="window")
    w = (t >= T - 1e-9 * max(T, 1.0)) & (t <= T + window + 1e-9)
    counts = np.round(theta_c[w] / resolution) if resolution else theta_c[w]
    outside = np.flatnonzero(np.abs(theta_t - theta_f) > band)
    if outside.size == 0:
        settling: float | None = float(t[0])
    elif outside[-1] == len(t) - 1:
        settling = None
    else:
        settling = float(t[outside[-1] + 1])
    return Metrics(
        peak_torque=float(np.max(np.abs(tau))),
        final_joint_error=float(theta_c[-1] - theta_f),
        peak_joint_error=float(np.max(np.abs(theta_c - theta_c_ref))),
        peak_tip_error=float(np.max(np.abs(theta_t - theta_t_ref))),
        residual_tip_acc_rms=float(np.sqrt(np.mean(tip_acc[w] ** 2))),
        residual_tip_acc_peak=float(np.max(np.abs(tip_acc[w]))),
        residual_tip_deflection_peak=float(np.max(np.abs(theta_t[w] - theta_c[w]))),
        hunting_counts=int(np.count_nonzero(np.diff(counts))),
        settling_time=settling,
    )


def tracking_metrics(columns: Mapping[str, np.ndarray], law: Any, *, resolution: float, window: float = WINDOW,
                     band: float = BAND, source: str = "run") -> Metrics:
    """Metrics of a run's or a record's columns (t, tau, theta_c, theta_t, tip_acc) against the references
    of a tracking law (`flexsym.bench.controllers.PlanLaw` or `RigidLaw`: its T, theta_f and reference(t))."""
    missing = [c for c in ("t", "tau", "theta_c", "theta_t", "tip_acc") if c not in columns]
    if missing:
        raise InputError(f"{source}: column '{missing[0]}' is required by the metrics but absent")
    t = np.asarray(columns["t"])
    ref = law.reference(t)
    return slew_metrics(t, columns["tau"], columns["theta_c"], columns["theta_t"], columns["tip_acc"], T=law.T,
                        theta_f=law.theta_f, theta_c_ref=ref.theta_c, theta_t_ref=ref.theta_t, resolution=resolution,
                        window=window, band=band)
