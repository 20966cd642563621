"""The feedforward of an arm as found: planning on its model effects and compensating its friction and effects.

* Planning: `planning_model` applies the arm file's model effects (tip payload, modal changes) to the planning
  modes, so the plan of eq. (11) is made for the arm as found.
* Feedforward: `CompensatedPlanLaw` is `flexsym.bench.controllers.PlanLaw` with eq. (13) generalised to the arm's
  friction law (position-dependent and Stribeck levels, changed Coulomb and viscous coefficients), the
  external torques (gravity, the discovered terms) cancelled on the reference, an input delay led by
  evaluating the feedforward delay s ahead, and the torque gain divided out of the whole command
  (feedforward and PD: the loop gain stays the designed one; the discovered torque terms count as a gain).
  The references the PD tracks are the plan's.

The effects come from `flexsym.bench.effects.apply_effects`, as on the bench and in the diagnosis' predictor.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from flexsym.bench.controllers import LawController, PlanLaw, ReferenceSamples, gains_or_default, sgn
from flexsym.bench.effects import JointFriction, apply_effects, torque_terms_gain
from flexsym.errors import InputError, param_error
from flexsym.files.armfile import DISCOVERED
from flexsym.model.arm import Arm
from flexsym.model.modal import ModalModel
from flexsym.model.modes import compute_modes
from flexsym.planning.plan import Plan


def planning_model(arm: Arm) -> ModalModel:
    """The planner's model of the arm: its planning modes with the arm file's model effects applied."""
    return ModalModel(apply_effects(arm).modes(compute_modes(arm)))


@dataclass(frozen=True)
class Compensation:
    """What the feedforward cancels for an arm file's friction and effects (module docstring)."""

    friction: JointFriction  #: the joint friction law with the friction effects
    gain: float = 1.0  #: torque gain (actual / commanded)
    delay: float = 0.0  #: s
    externals: tuple[Callable[[float, float], float], ...] = ()  #: extra hub torques torque(t, theta_c), N m

    def torque(self, t: np.ndarray, theta_ref: np.ndarray, dtheta_ref: np.ndarray) -> np.ndarray:
        """Friction the reference motion meets minus the external torques on it, N m (eq. 13 generalised)."""
        level = self.friction.levels(theta_ref, np.abs(dtheta_ref))[0]
        tau = level * sgn(dtheta_ref) + self.friction.Fv * dtheta_ref
        for e in self.externals:
            tau = tau - np.array([e(ti, th) for ti, th in zip(t, theta_ref, strict=True)])
        return tau


def compensation(arm: Arm) -> Compensation:
    """The compensation of an arm file's friction and [effects]; InputError for a command effect it cannot
    invert (only the torque gain and the input delay can)."""
    applied = apply_effects(arm)
    gain, delay = 1.0, 0.0
    for s in applied.of_kind("command"):
        if s.name == "torque_gain":
            gain *= s.values["factor"]
        elif s.name == "input_delay":
            delay += s.values["delay"]
        else:
            raise InputError(f"arm '{arm.name}': no feedforward compensation of '{s.name}'")
    for s in applied.settings:
        if s.name == DISCOVERED:  # its torque terms: a gain on the slowly varying command
            gain *= torque_terms_gain(s.values)
    return Compensation(applied.friction, gain, delay, tuple(applied.externals()))


@dataclass(frozen=True)
class CompensatedPlanLaw(PlanLaw):
    """PlanLaw whose model feedforward carries the compensation of the arm's effects (module docstring); its
    `friction` stays None because the compensation includes the friction."""

    compensation: Compensation = Compensation(JointFriction(0.0, 0.0))

    def reference(self, t: np.ndarray) -> ReferenceSamples:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        c = self.compensation
        now = self.plan.evaluate(t)
        ahead = self.plan.evaluate(t + c.delay) if c.delay else now
        inside = (t + c.delay >= 0) & (t + c.delay <= self.plan.T)  # before and after the motion: no friction
        fc = np.where(inside, c.torque(t + c.delay, ahead.theta_c, ahead.dtheta_c), 0.0)
        return ReferenceSamples(now.t, (ahead.tau_d + fc) / c.gain, now.theta_c, now.dtheta_c, now.theta_t)

    def describe(self) -> dict[str, Any]:
        c = self.compensation
        return {**super().describe(), "friction_compensation": True, "effects_compensated": {
            "torque_gain": c.gain, "input_delay": c.delay, "external_torques": len(c.externals)}}


def compensated_controller(kind: str, plan: Plan, arm: Arm, *, kp: float | None = None, kd: float | None = None,
                           ) -> LawController:
    """'ff+fc' or 'ff+fc+pd' (flexsym.bench.controllers) for a plan on an arm with the arm's effects compensated; kp, kd
    None: the arm's `control.pd_gains`."""
    if kind not in ("ff+fc", "ff+fc+pd"):
        raise param_error("controller", f"'{kind}': the compensated feedforward exists for ff+fc and ff+fc+pd")
    c = compensation(arm)
    kp, kd = gains_or_default(arm, plan.model, kp, kd)
    gains = (kp / c.gain, kd / c.gain) if kind == "ff+fc+pd" else (0.0, 0.0)
    law = CompensatedPlanLaw(plan, *gains, None, arm.actuator.torque_max, c)
    return LawController(law, arm.sensors.sample_rate_hz, name=kind + " compensated")
