"""Friction from constant-speed runs: tau_ss = Fs sgn(v) + Fv v by linear regression (paper, Sect. 4).

At a constant joint speed the arm does not accelerate, so the mean torque the loop needs is the
mean friction torque: a constant-speed run gives one point (v, tau_ss) of the friction curve. The
runs are found in the record itself, from t, tau and theta_c only (no metadata needed, so a record
of a real arm works): the speed is the encoder difference over a sliding 0.1 s window (0.1 s x 0.5
rad/s is 130 counts: fine resolution), a run is a stretch whose every sample has that speed
within 2 % (or 0.02 rad/s) over the `min_duration` window around it. Per run,
v = (theta_c(end) - theta_c(start)) / duration and tau_ss = mean(tau).

Then ordinary least squares on the runs, with 95 % confidence intervals from the Student t
quantile and the residual scatter: jointly, tau_ss = Fs sgn(v) + Fv v + J a (the arm file's
symmetric model), and per direction, tau_ss - J a = F0 + Fv v (F0 = +-Fs), which shows an
asymmetry the joint model would hide. The term J a is the paper's regression refined: a speed
loop still settling leaves a small mean acceleration a over a run (measured from the speed at
its two ends), 2e-3 rad/s^2 on the dma ladder, whose J a = 0.15 mN m is 0.3 % of Fs and three
times the intervals' half-width; with J as a third (nuisance) regressor the intervals hold the
plant's values, without it they miss them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage, stats

from flexsym.errors import InputError
from flexsym.files.record import Record
from flexsym.model.arm import Arm
from flexsym.studies.dataquality import DataQuality, check_record

SPEED_WINDOW = 0.1  #: s, window of the speed estimate
MIN_SPEED = 0.05  #: rad/s, slower stretches are not runs (stiction, quantisation)


@dataclass(frozen=True)
class SteadyRun:
    """One constant-speed stretch of a record."""

    start: float  #: s
    stop: float  #: s
    speed: float  #: mean joint speed, rad/s
    acceleration: float  #: mean joint acceleration (speed change over the run / its duration), rad/s^2
    torque: float  #: mean torque, N m
    torque_std: float  #: scatter of the torque over the run, N m


@dataclass(frozen=True)
class Regression:
    """tau = a x1 + b x2 fitted over runs: estimates and 95 % confidence intervals."""

    coef: np.ndarray  #: estimates
    ci: np.ndarray  #: (k, 2) confidence intervals at `level`
    rms: float  #: residual RMS, N m
    dof: int  #: degrees of freedom of the residual
    level: float = 0.95


@dataclass(frozen=True)
class FrictionFit:
    """Joint friction identified from constant-speed runs."""

    Fs: float  #: Coulomb level, N m
    Fv: float  #: viscous coefficient, N m s/rad
    Fs_ci: tuple[float, float]  #: 95 % confidence interval, N m
    Fv_ci: tuple[float, float]  #: 95 % confidence interval, N m s/rad
    J: float  #: inertia of the residual-acceleration term, kg m^2 (a nuisance parameter, coarse)
    positive: Regression  #: tau - J a = F0 + Fv v over the runs with v > 0: coef (F0, Fv)
    negative: Regression  #: the same with v < 0 (F0 ~ -Fs)
    runs: tuple[SteadyRun, ...]
    rms: float  #: residual RMS of the joint fit, N m
    source: str
    data_quality: DataQuality | None = None  #: the record's (flexsym.studies.dataquality)


def steady_runs(record: Record, min_duration: float = 1.0, tolerance: float = 0.02) -> list[SteadyRun]:
    """Constant-speed stretches of the record (module notes); needs theta_c.

    A sample is steady if the speed over the `min_duration` window centred on it stays within
    `tolerance` of its mid-range (or 0.02 rad/s, whichever is larger); neighbouring steady
    stretches at the same speed (a loop still ringing a little) are merged.
    """
    theta = record.column("theta_c", needed_by="identify-friction")
    fs = record.sample_rate_hz
    h = max(1, int(round(SPEED_WINDOW * fs / 2)))
    w = max(1, int(round(min_duration * fs / 2)))
    if len(theta) <= 2 * (h + w):
        raise InputError(f"{record.source}: {record.n_samples / fs:.3g} s is too short for constant-speed runs of "
                         f"{min_duration:g} s")
    v = np.zeros(len(theta))
    v[h:-h] = (theta[2 * h :] - theta[: -2 * h]) / (2 * h / fs)
    hi = ndimage.maximum_filter1d(v, 2 * w + 1)
    lo = ndimage.minimum_filter1d(v, 2 * w + 1)
    mid = 0.5 * (hi + lo)
    steady = (np.abs(mid) >= MIN_SPEED) & (hi - lo <= np.maximum(tolerance * np.abs(mid), 0.02))
    steady[: h + w] = steady[-h - w :] = False  # windows reaching past the ends of v
    labels, count = ndimage.label(steady)
    pieces = [np.flatnonzero(labels == i) for i in range(1, count + 1)]
    merged: list[list[int]] = []
    for idx in pieces:
        a, b = int(idx[0]), int(idx[-1])
        if merged:
            pa, pb = merged[-1]
            same = abs(mid[a] - mid[pb]) <= max(tolerance * abs(mid[pb]), 0.02)
            if same and (a - pb) / fs < min_duration:
                merged[-1][1] = b
                continue
        merged.append([a, b])
    runs = []
    for a, b in merged:
        duration = (b - a) / fs
        if duration < 0.5 * min_duration:
            continue
        tau = record.tau[a:b]
        dv = v[b - h] - v[a + h]  # speeds over the first and the last window of the run
        runs.append(SteadyRun(a / fs, b / fs, float((theta[b] - theta[a]) / duration),
                              float(dv / (duration - 2 * h / fs)), float(tau.mean()), float(tau.std())))
    return runs


def _ols(X: np.ndarray, y: np.ndarray, level: float = 0.95) -> Regression:
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    resid = y - X @ coef
    dof = len(y) - X.shape[1]
    s2 = float(resid @ resid) / dof
    cov = s2 * np.linalg.inv(X.T @ X)
    half = stats.t.ppf(0.5 + level / 2, dof) * np.sqrt(np.diag(cov))
    return Regression(coef, np.column_stack([coef - half, coef + half]), float(np.sqrt(np.mean(resid**2))), dof,
                      level)


def identify_friction(record: Record, min_duration: float = 1.0, *, arm: Arm | None = None) -> FrictionFit:
    """Fs, Fv with 95 % confidence intervals from the constant-speed runs of a record (Sect. 4).

    Refuses a record with fewer than 3 runs in either direction (each per-direction line needs a
    residual to give an interval), and one whose tau or theta_c the data-quality checks find broken
    (`flexsym.studies.dataquality`, against the bounds of `arm` if given).
    """
    quality = check_record(record, arm, required=("tau", "theta_c"))
    record = quality.record
    runs = steady_runs(record, min_duration)
    v = np.array([r.speed for r in runs])
    acc = np.array([r.acceleration for r in runs])
    tau = np.array([r.torque for r in runs])
    pos, neg = v > 0, v < 0
    if pos.sum() < 3 or neg.sum() < 3:
        raise InputError(
            f"{record.source}: found {int(pos.sum())} constant-speed run(s) with positive and {int(neg.sum())} "
            f"with negative speed (each at least {min_duration:g} s steady); the regression needs 3 in each "
            "direction (record one with 'flexsym experiment friction')"
        )
    joint = _ols(np.column_stack([np.sign(v), v, acc]), tau)
    J = float(joint.coef[2])
    steady = tau - J * acc
    per = [_ols(np.column_stack([np.ones(m.sum()), v[m]]), steady[m]) for m in (pos, neg)]
    return FrictionFit(float(joint.coef[0]), float(joint.coef[1]), tuple(map(float, joint.ci[0])),
                       tuple(map(float, joint.ci[1])), J, per[0], per[1], tuple(runs), joint.rms, record.source,
                       quality)
