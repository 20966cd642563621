"""Closing the loop (diagnosis, step 3): the augmented arm file, planning and feedforward with its effects, and
the error before and after, on the record (replayed) and on a fresh simulated experiment.

* The augmented arm is the declared one with `[effects.<name>]` tables (arm-format.md); the bench reads them
  (`flexsym.plant.Bench` applies `flexsym.effects.arm_effects`), and so does the planner here.
* Planning: `planning_model` applies the arm's model effects (tip payload, modal changes) to the planning
  modes, so the plan of eq. (11) is made for the arm as found.
* Feedforward: `CompensatedPlanLaw` is `flexsym.control.PlanLaw` with eq. (13) generalised to the arm's
  friction law (position-dependent and Stribeck levels, changed Coulomb and viscous coefficients), the
  external torques (gravity) cancelled on the reference, an input delay led by evaluating the feedforward
  delay s ahead, and the torque gain divided out of the whole command (feedforward and PD: the loop gain
  stays the designed one). The references the PD tracks are the plan's.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from flexsym.arm import Arm
from flexsym.control import KD, KP, LawController, OpenLoop, PlanLaw, ReferenceSamples, make_controller, sgn
from flexsym.effects import EffectSetting, JointFriction, arm_effects, of_kind
from flexsym.errors import InputError
from flexsym.metrics import tracking_metrics
from flexsym.model import ModalModel
from flexsym.modes import compute_modes
from flexsym.plan import Plan, make_plan
from flexsym.plant import PLANT_MODES, Bench, simulate
from flexsym.record import FORMAT, Record


def augmented_arm(arm: Arm, settings: Sequence[EffectSetting]) -> Arm:
    """The arm with the effects added as [effects.NAME] tables (a name already declared is refused)."""
    effects = dict(arm.effects)
    for s in settings:
        if s.name in effects:
            raise InputError(f"arm '{arm.name}': [effects.{s.name}] is declared already")
        effects[s.name] = {k: float(v) for k, v in s.values.items()}
    added = ", ".join(s.name for s in settings)
    return replace(arm, name=f"{arm.name} + {added}" if added else arm.name, effects=effects)


def planning_model(arm: Arm) -> ModalModel:
    """The planner's model of the arm: its planning modes with the arm file's model effects applied."""
    modes = compute_modes(arm)
    for s in of_kind(arm_effects(arm), "model"):
        modes = s.build(modes)
    return ModalModel(modes)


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
    settings = arm_effects(arm)
    law = JointFriction(arm.friction.Fs, arm.friction.Fv)
    for s in of_kind(settings, "friction"):
        law = s.build(law)
    gain, delay = 1.0, 0.0
    for s in of_kind(settings, "command"):
        if s.name == "torque_gain":
            gain *= s.values["factor"]
        elif s.name == "input_delay":
            delay += s.values["delay"]
        else:
            raise InputError(f"arm '{arm.name}': no feedforward compensation of '{s.name}'")
    return Compensation(law, gain, delay, tuple(s.build() for s in of_kind(settings, "external")))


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


def compensated_controller(kind: str, plan: Plan, arm: Arm, *, kp: float = KP, kd: float = KD) -> LawController:
    """'ff+fc' or 'ff+fc+pd' (flexsym.control) for a plan on an arm with the arm's effects compensated."""
    if kind not in ("ff+fc", "ff+fc+pd"):
        raise InputError(f"controller '{kind}': the compensated feedforward exists for ff+fc and ff+fc+pd")
    c = compensation(arm)
    gains = (kp / c.gain, kd / c.gain) if kind == "ff+fc+pd" else (0.0, 0.0)
    law = CompensatedPlanLaw(plan, *gains, None, arm.actuator.torque_max, c)
    return LawController(law, arm.sensors.sample_rate_hz, name=kind + " compensated")


# ---------------------------------------------------------------------------------------------
# Before and after


def replay(record: Record, arm: Arm, modes: int) -> np.ndarray:
    """theta_c (rad, encoder) of the bench of `arm` (its effects included, no sensor noise) when the record's
    torque is played open loop from rest at the record's first reading."""
    bench = Bench(arm, modes, noise=None)
    run = simulate(bench, OpenLoop(record.tau), record.n_samples / record.sample_rate_hz,
                   theta0=float(record.column("theta_c")[0]))
    return run.theta_c


@dataclass(frozen=True)
class Replay:
    """The recorded torque played open loop on the declared and on the augmented arm, against the record."""

    source: str
    rms_before: float  #: RMS of theta_c(model) - theta_c(record), rad
    rms_after: float  #: rad
    final_before: float  #: theta_c(model) - theta_c(record) at the end, rad
    final_after: float  #: rad
    theta_before: np.ndarray  #: rad
    theta_after: np.ndarray  #: rad

    @property
    def samples(self) -> int:
        return len(self.theta_before)


def replay_check(record: Record, declared: Arm, augmented: Arm, modes: int) -> Replay:
    meas = record.column("theta_c")
    before = replay(record, declared, modes)
    after = before if augmented == declared else replay(record, augmented, modes)
    rms = [float(np.sqrt(np.mean((x - meas) ** 2))) for x in (before, after)]
    return Replay(record.source, rms[0], rms[1], float(before[-1] - meas[-1]), float(after[-1] - meas[-1]),
                  before, after)


@dataclass(frozen=True)
class Move:
    """A rest-to-rest slew for the fresh experiment."""

    theta_i: float  #: rad
    theta_f: float  #: rad
    T: float  #: s
    controller: str = "ff+fc+pd"
    degree: int | None = 19


@dataclass(frozen=True)
class Experiment:
    """One slew on the bench of the augmented arm (the arm as found), planned with the declared arm and with
    the augmented one (compensated feedforward): the joint error before and after."""

    move: Move
    final_before: float  #: theta_c - theta_f at the end, rad
    final_after: float  #: rad
    rms_before: float  #: RMS of theta_c - theta_c,ref over the run, rad
    rms_after: float  #: rad
    runs: tuple[Any, Any]  #: the two `flexsym.plant.Run`s
    laws: tuple[PlanLaw, PlanLaw]


def fresh_experiment(declared: Arm, augmented: Arm, move: Move, truth: Arm | None = None, *, modes: int = 8,
                     window: float = 1.0, seed: int = 0) -> Experiment:
    """Plan `move` with the declared arm and with the augmented arm (each with its effects compensated: none for
    an arm file without [effects], where this is `flexsym.control.make_controller`'s law), run both on the bench
    of `truth` (default: the augmented arm) for T + window s, and compare the joint errors."""
    bench = Bench(truth or augmented, modes)
    before, after = (compensated_controller(move.controller, make_plan(planning_model(arm), move.T, move.theta_f,
                                                                       move.theta_i, move.degree), arm)
                     for arm in (declared, augmented))
    out = []
    for ctrl in (before, after):
        run = simulate(bench, ctrl, move.T + window, theta0=move.theta_i, seed=seed)
        ref = ctrl.law.reference(run.t)
        m = tracking_metrics(run.columns(), ctrl.law, resolution=bench.resolution, window=window)
        out.append((run, m.final_joint_error, float(np.sqrt(np.mean((run.theta_c - ref.theta_c) ** 2)))))
    (rb, fb, eb), (ra, fa, ea) = out
    return Experiment(move, fb, fa, eb, ea, (rb, ra), (before.law, after.law))


def simulated_record(arm: Arm, move: Move, effects: Sequence[EffectSetting] = (), *, seed: int = 0,
                     modes: int = PLANT_MODES, window: float = 1.0) -> Record:
    """The slew `move` with its controller (planned with `arm`) on the bench of `arm` with extra effects the arm
    file does not declare, for T + window s, as an in-memory record (what `flexsym simulate --out` writes)."""
    plan = make_plan(ModalModel(compute_modes(arm)), move.T, move.theta_f, move.theta_i, move.degree)
    controller = make_controller(move.controller, plan, arm)
    bench = Bench(arm, modes, effects=tuple(effects))
    run = simulate(bench, controller, move.T + window, theta0=move.theta_i, seed=seed)
    name = f"<{math.degrees(move.theta_f - move.theta_i):g} deg slew, {move.controller}" + \
        "".join(f", {s}" for s in effects) + f", seed {seed}>"
    return Record({"format": FORMAT, "sample_rate_hz": bench.sample_rate_hz, "arm": arm.name,
                   "kappa_positions_m": list(bench.kappa_positions_m), "controller": controller.describe()},
                  run.columns(), source=name)


def default_move(record: Record) -> Move:
    """The paper's 180 deg slew from the record's first reading, with the record's kind of controller (its
    metadata: feedback or not). In 2.5 s rather than the paper's 2.2 s: its peak torque, 0.88 N m, leaves no
    room below the 1 N m limit for a torque gain below 1 to be compensated."""
    ctrl = record.metadata.get("controller")
    feedback = not isinstance(ctrl, dict) or ctrl.get("feedback", True)
    theta_i = float(record.column("theta_c")[0])
    return Move(theta_i, theta_i + math.pi, 2.5, "ff+fc+pd" if feedback else "ff+fc")
