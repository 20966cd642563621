"""Closing the loop (diagnosis, step 3): the augmented arm file, the record replayed on the declared and on the
augmented arm, and the default fresh experiment (run by `flexsym.bench.experiment.fresh_experiment`).

The augmented arm is the declared one with `[effects.<name>]` tables (docs/arm-format.md); the bench reads them
and so does the planner (`flexsym.bench.compensation`), both through `flexsym.bench.effects.apply_effects`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from flexsym.bench.controllers import OpenLoop
from flexsym.bench.effects import EffectSetting
from flexsym.bench.laws import Move
from flexsym.bench.plant import Bench, simulate
from flexsym.errors import InputError
from flexsym.files.record import Record
from flexsym.model.arm import Arm


def augmented_arm(arm: Arm, settings: Sequence[EffectSetting]) -> Arm:
    """The arm with the effects added as [effects.NAME] tables (a name already declared is refused)."""
    effects = dict(arm.effects)
    for s in settings:
        if s.name in effects:
            raise InputError(f"arm '{arm.name}': [effects.{s.name}] is declared already")
        effects[s.name] = {k: float(v) for k, v in s.values.items()}
    added = ", ".join(s.name for s in settings)
    return replace(arm, name=f"{arm.name} + {added}" if added else arm.name, effects=effects)


def replay(record: Record, arm: Arm, modes: int) -> np.ndarray:
    """theta_c (rad, encoder) of the bench of `arm` (its effects included, no sensor noise) when the record's
    torque is played open loop from rest at the record's first reading; inf throughout if the model diverges
    (discovered terms can feed the motion back unstably), so the never-worse rule rejects it."""
    bench = Bench(arm, modes, noise=None)
    try:
        with np.errstate(all="ignore"):
            run = simulate(bench, OpenLoop(record.tau), record.n_samples / record.sample_rate_hz,
                           theta0=float(record.column("theta_c")[0]))
    except (OverflowError, ValueError) as exc:  # the state went to inf or nan (the encoder cannot count it)
        if isinstance(exc, InputError):
            raise
        return np.full(record.n_samples, math.inf)  # a model that diverges replays as badly as can be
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


def default_move(record: Record) -> Move:
    """The paper's 180 deg slew from the record's first reading, with the record's kind of controller (its
    metadata: feedback or not). In 2.5 s rather than the paper's 2.2 s: its peak torque, 0.88 N m, leaves no
    room below the 1 N m limit for a torque gain below 1 to be compensated."""
    ctrl = record.metadata.get("controller")
    feedback = not isinstance(ctrl, dict) or ctrl.get("feedback", True)
    theta_i = float(record.column("theta_c")[0])
    return Move(theta_i=theta_i, theta_f=theta_i + math.pi, T=2.5, controller="ff+fc+pd" if feedback else "ff+fc")
