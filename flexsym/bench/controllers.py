"""Controllers of the experiment (paper, eqs. 11-14) behind one per-tick interface.

Two layers:

* a *torque law* maps (t, theta_c, dtheta_c) to a torque: `PlanLaw` is the rest-to-rest law of
  eqs. (11)-(13), `RigidLaw` the comparison law of eq. (14); the C evaluator generated from a plan
  is another law with the same call signature;
* a *controller* is called once per control tick with the encoder reading and returns the torque
  command: `LawController` estimates the joint velocity from encoder differences and evaluates a
  law; `OpenLoop` plays a torque sequence.

Velocity estimate. The encoder of the DMA arm resolves q = 2 pi / 16000 rad, so at 4 kHz one count per
tick is 1.57 rad/s: raw differences are useless for the D term. `LawController` low-pass filters the
backward difference with a first-order filter, v_k = a v_{k-1} + (1 - a) (theta_k - theta_{k-1}) f_s,
a = exp(-2 pi f_c / f_s), f_c = 300 Hz by default (a = 0.62 at 4 kHz): a count step moves the
estimate by 0.59 rad/s (0.012 N m through kd = 0.02) and decays in 0.5 ms, while the lag at the
first mode (14 Hz) is 2.7 deg. It is the filter the example record `dma_slew_180deg.csv` shows.

Deadband. With the hub stuck, the PD term kp e changes in steps of kp q = 0.0142 N m per count; a
controller option `deadband_counts` zeroes the position error while |e| <= deadband q (flexsym.bench.metrics
explains the hunting it is meant to stop). Off by default.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Protocol, runtime_checkable

import numpy as np

from flexsym.bench.kernel import filtered_velocity, pd_torque, velocity_filter
from flexsym.errors import InputError
from flexsym.model.arm import Arm, Friction
from flexsym.model.modal import ModalModel
from flexsym.model.modes import compute_modes
from flexsym.paper import KD, KP, RIGID_DEGREE, VELOCITY_CUTOFF_HZ
from flexsym.planning.joint import motor_pd_gains
from flexsym.planning.plan import Plan
from flexsym.planning.trajectory import RestToRest


class TorqueLaw(Protocol):
    def __call__(self, t: float, theta_c: float, dtheta_c: float) -> float: ...


@runtime_checkable
class Controller(Protocol):
    def reset(self) -> None: ...

    def step(self, k: int, t: float, theta_c_meas: float) -> float: ...


def sgn(v: np.ndarray) -> np.ndarray:
    """sgn(v) = (v > 0) - (v < 0): zero at zero (the reference at rest asks for no compensation)."""
    v = np.asarray(v, dtype=float)
    return (v > 0).astype(float) - (v < 0)


@dataclass(frozen=True)
class ReferenceSamples:
    """The references a tracking law uses, sampled at t (rest values outside [0, T])."""

    t: np.ndarray  #: s
    tau_model: np.ndarray  #: model feedforward: tau_d of eq. (11), or J y_d'' of eq. (14), N m
    theta_c: np.ndarray  #: joint reference theta_c,d (eq. 12) or y_d (eq. 14), rad
    dtheta_c: np.ndarray  #: its derivative, rad/s
    theta_t: np.ndarray  #: the tip angle the motion is meant to give, rad


def friction_compensation(dtheta_ref: np.ndarray, friction: Friction | None) -> np.ndarray:
    """Eq. (13): tau_F,d = Fs sgn(dtheta_c,d) + Fv dtheta_c,d (zero without a friction model)."""
    dtheta_ref = np.asarray(dtheta_ref, dtype=float)
    if friction is None:
        return np.zeros_like(dtheta_ref)
    return friction.Fs * sgn(dtheta_ref) + friction.Fv * dtheta_ref


class TrackingLaw:
    """Feedforward + friction compensation + joint PD on a reference, clipped (eqs. 12-14)."""

    kp: float
    kd: float
    friction: Friction | None
    torque_max: float

    def reference(self, t: np.ndarray) -> ReferenceSamples:
        raise NotImplementedError

    def evaluate(self, t: np.ndarray, theta_c: np.ndarray, dtheta_c: np.ndarray) -> tuple[np.ndarray, ...]:
        """(tau, tau_ff, theta_c_ref, dtheta_c_ref) at times t for measured angle and velocity (arrays).

        tau = clip(tau_ff + kp (theta_c_ref - theta_c) + kd (dtheta_c_ref - dtheta_c), +-torque_max),
        tau_ff = model feedforward + eq. (13) on the reference velocity.
        """
        r = self.reference(t)
        tau_ff = r.tau_model + friction_compensation(r.dtheta_c, self.friction)
        tau = tau_ff + self.kp * (r.theta_c - theta_c) + self.kd * (r.dtheta_c - dtheta_c)
        return np.clip(tau, -self.torque_max, self.torque_max), tau_ff, r.theta_c, r.dtheta_c

    def __call__(self, t: float, theta_c: float, dtheta_c: float) -> float:
        return float(self.evaluate(np.array([t]), np.array([theta_c]), np.array([dtheta_c]))[0][0])

    def describe(self) -> dict[str, Any]:
        return {"kp": self.kp, "kd": self.kd, "feedback": bool(self.kp or self.kd),
                "friction_compensation": self.friction is not None,
                "torque_max": self.torque_max if math.isfinite(self.torque_max) else None}


@dataclass(frozen=True)
class PlanLaw(TrackingLaw):
    """The rest-to-rest law: tau_d (eq. 11) + friction compensation (eq. 13) + joint PD on theta_c,d (eq. 12).

    kp = kd = 0 is pure feedforward, friction = None leaves out eq. (13).
    """

    plan: Plan
    kp: float = KP  #: N m/rad
    kd: float = KD  #: N m s/rad
    friction: Friction | None = None
    torque_max: float = math.inf  #: N m

    @property
    def T(self) -> float:
        return self.plan.T

    @property
    def theta_f(self) -> float:
        return self.plan.theta_f

    def reference(self, t: np.ndarray) -> ReferenceSamples:
        p = self.plan.evaluate(t)
        return ReferenceSamples(p.t, p.tau_d, p.theta_c, p.dtheta_c, p.theta_t)

    def describe(self) -> dict[str, Any]:
        return {"law": "rest-to-rest (eqs. 11-13)", "modes": self.plan.model.n, "degree": self.plan.degree,
                **super().describe()}


@dataclass(frozen=True)
class RigidLaw(TrackingLaw):
    """The comparison law of eq. (14): tau = J y_d'' + kp (y_d - theta_c) + kd (y_d' - dtheta_c) + eq. (13) on y_d',
    y_d the rest-to-rest polynomial of degree 7 from theta_i to theta_f in T (rigid model, J of eq. 3)."""

    J: float  #: kg m^2
    T: float  #: s
    theta_i: float  #: rad
    theta_f: float  #: rad
    kp: float = KP
    kd: float = KD
    friction: Friction | None = None
    torque_max: float = math.inf
    degree: int = RIGID_DEGREE

    @cached_property
    def poly(self) -> RestToRest:
        return RestToRest(self.degree)

    def reference(self, t: np.ndarray) -> ReferenceSamples:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        Y = self.poly.derivatives(t / self.T, 2)
        Y *= ((self.theta_f - self.theta_i) / self.T ** np.arange(3))[:, None]
        Y[0] += self.theta_i
        Y[1:, (t < 0) | (t > self.T)] = 0.0
        return ReferenceSamples(t, self.J * Y[2], Y[0], Y[1], Y[0])

    def describe(self) -> dict[str, Any]:
        return {"law": "rigid comparison (eq. 14)", "degree": self.degree, **super().describe()}


@dataclass
class LawController:
    """A torque law on the encoder: velocity from filtered encoder differences (module docstring).

    Called with t = k / sample_rate_hz. For `PlanLaw` and `RigidLaw` the references are sampled once
    on the tick grid, and each tick is plain float arithmetic equal to `law.evaluate`; any other law
    (the C evaluator) is called each tick.
    """

    law: TorqueLaw
    sample_rate_hz: float  #: Hz
    velocity_cutoff_hz: float = VELOCITY_CUTOFF_HZ
    deadband: float = 0.0  #: rad; position errors within +-deadband count as zero
    name: str = "law"
    _state: tuple[float | None, float] = field(default=(None, 0.0), init=False, repr=False)

    def __post_init__(self) -> None:
        if not self.deadband >= 0:
            raise InputError(f"deadband_counts must be >= 0, got {self.deadband!r}")
        if self.deadband and not isinstance(self.law, TrackingLaw):
            raise InputError("deadband_counts needs a law with references (PlanLaw, RigidLaw)")
        self._a = velocity_filter(self.velocity_cutoff_hz, self.sample_rate_hz)

    @cached_property
    def _grid(self) -> tuple[list[float], list[float], list[float], tuple[float, float, float]]:
        law = self.law
        assert isinstance(law, TrackingLaw)
        n = int(math.ceil(law.T * self.sample_rate_hz)) + 1
        t = np.arange(n) / self.sample_rate_hz
        r = law.reference(t)
        ff = r.tau_model + friction_compensation(r.dtheta_c, law.friction)
        rest = law.reference(np.array([law.T + 1.0]))
        return ff.tolist(), r.theta_c.tolist(), r.dtheta_c.tolist(), (0.0, float(rest.theta_c[0]), 0.0)

    def reset(self) -> None:
        self._state = (None, 0.0)

    def velocity(self, theta_c_meas: float) -> float:
        """Update and return the filtered velocity estimate, rad/s."""
        prev, v = self._state
        v = filtered_velocity(self._a, v, theta_c_meas, 0.0 if prev is None else prev, self.sample_rate_hz,
                              prev is None)
        self._state = (theta_c_meas, v)
        return v

    def step(self, k: int, t: float, theta_c_meas: float) -> float:
        v = self.velocity(theta_c_meas)
        law = self.law
        if not isinstance(law, TrackingLaw):
            return float(law(t, theta_c_meas, v))
        ff, r, vr, rest = self._grid
        if 0 <= k < len(ff):
            f, e, w = ff[k], r[k] - theta_c_meas, vr[k]
        else:
            f, e, w = rest[0], rest[1] - theta_c_meas, rest[2]
            if -self.deadband <= e <= self.deadband:
                e = 0.0
        return pd_torque(f, e, w, v, law.kp, law.kd, law.torque_max)

    def describe(self) -> dict[str, Any]:
        d = {"controller": self.name}
        if isinstance(self.law, TrackingLaw):
            d.update(self.law.describe())
        d.update({"velocity_filter": f"first-order low-pass {self.velocity_cutoff_hz:g} Hz on encoder differences",
                  "deadband_rad": self.deadband})
        return d


@dataclass
class OpenLoop:
    """Plays torque_samples[k] at tick k (zero after the end), whatever the encoder says."""

    torque_samples: Sequence[float]

    def __post_init__(self) -> None:
        self._tau = [float(x) for x in np.asarray(self.torque_samples, dtype=float)]

    def reset(self) -> None:
        pass

    def step(self, k: int, t: float, theta_c_meas: float) -> float:
        return self._tau[k] if 0 <= k < len(self._tau) else 0.0

    def describe(self) -> dict[str, Any]:
        return {"controller": "open loop", "feedback": False, "friction_compensation": False}


def pd_gains(arm: Arm, model: ModalModel | None = None, velocity_cutoff_hz: float = VELOCITY_CUTOFF_HZ,
             ) -> tuple[float, float]:
    """The joint PD's default (kp, kd): the paper's (KP, KD) for a rigid joint; for an elastic joint the PD on the
    motor angle of `flexsym.planning.joint.motor_pd_gains`, for `model` (default: the arm's planning model) with the
    arm's
    friction, encoder and sample rate."""
    if arm.joint is None:
        return KP, KD
    s = arm.sensors
    return motor_pd_gains(model or ModalModel(compute_modes(arm)), arm.friction, sample_rate_hz=s.sample_rate_hz,
                          encoder_counts=s.encoder_counts_per_rev, velocity_cutoff_hz=velocity_cutoff_hz)


def gains_or_default(arm: Arm, model: ModalModel | None, kp: float | None, kd: float | None,
                     velocity_cutoff_hz: float = VELOCITY_CUTOFF_HZ) -> tuple[float, float]:
    """(kp, kd) as given, `pd_gains` of the arm (for `model`) where one is None."""
    if kp is not None and kd is not None:
        return kp, kd
    default = pd_gains(arm, model, velocity_cutoff_hz)
    return default[0] if kp is None else kp, default[1] if kd is None else kd
