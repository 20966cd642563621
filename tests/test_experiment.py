"""The one experiment entry point (flexsym.bench.experiment.experiment): a move, a bench, a law -> a run with its
outcome and record, whichever way the law is given."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from flexsym.bench.controllers import LawController
from flexsym.bench.experiment import experiment, simulated_record
from flexsym.bench.laws import Move, make_controller
from flexsym.bench.plant import Bench
from flexsym.errors import InputError
from flexsym.files.armfile import preset
from flexsym.model.modal import ModalModel
from flexsym.model.modes import compute_modes

ARM = preset("dma")
MOVE = Move(theta_f=math.pi / 2, T=0.8, theta_i=0.2)


def test_a_name_a_law_and_a_controller_are_the_same_run() -> None:
    bench = Bench(ARM, 4, torque_max=3.0)
    by_name = experiment(bench, "ff+fc+pd", MOVE, window=0.3, seed=1)
    plan = MOVE.plan(ModalModel(compute_modes(ARM)))
    controller = make_controller("ff+fc+pd", plan, ARM, torque_max=3.0)
    by_controller = experiment(bench, controller, theta_i=MOVE.theta_i, window=0.3, seed=1)
    by_law = experiment(bench, replace(controller.law, torque_max=math.inf), MOVE, window=0.3, seed=1)
    for other in (by_controller, by_law):  # the same loop on the same bench: the same arithmetic
        np.testing.assert_array_equal(other.run.x, by_name.run.x)
    assert by_name.run.theta_c_true[0] == pytest.approx(0.2)  # from the move's start
    assert by_law.law.torque_max == 3.0  # the bench's limit
    o = by_name.outcome
    assert o.true_residual_tip_deflection_peak > 0 and o.metrics.peak_torque <= 3.0
    record = by_name.to_record()
    assert record.metadata["controller"]["controller"] == "ff+fc+pd" and len(record.columns["t"]) == 4400


def test_the_record_convenience_is_the_entry_points_run() -> None:
    record = simulated_record(ARM, MOVE, seed=2, window=0.3)
    s = experiment(Bench(ARM), MOVE.controller, MOVE, seed=2, window=0.3)
    np.testing.assert_array_equal(record.columns["theta_t"], s.run.theta_t)


def test_refusals() -> None:
    bench = Bench(ARM, 4)
    law = make_controller("ff", MOVE.plan(ModalModel(compute_modes(ARM))), ARM).law
    with pytest.raises(InputError, match="needs a move"):
        experiment(bench, "ff")
    with pytest.raises(InputError, match="start angle"):
        experiment(bench, law)
    with pytest.raises(InputError, match="start angle"):
        experiment(bench, LawController(law, 4000.0))
    with pytest.raises(InputError, match="plant_modes"):
        experiment(Bench(ARM, 2), "ff", MOVE)
    with pytest.raises(InputError, match="window"):
        experiment(bench, "ff", MOVE, window=0.0)
