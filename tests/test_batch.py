"""The batched bench (flexsym.bench.batch) against one-at-a-time runs of flexsym.bench.plant.simulate."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from flexsym.bench.batch import residual_peaks, simulate_batch
from flexsym.bench.controllers import LawController, OpenLoop
from flexsym.bench.effects import parse_effect
from flexsym.bench.experiment import true_residual_tip_deflection
from flexsym.bench.laws import Move, PlannerTask, planner_law
from flexsym.bench.metrics import tracking_metrics
from flexsym.bench.plant import Bench, simulate
from flexsym.errors import InputError
from flexsym.files.armfile import preset
from flexsym.model.modal import ModalModel
from flexsym.model.modes import compute_modes
from flexsym.studies.robustness import variant_effects

LIMIT = 4.0  # N m: above every nominal feedforward of the 180 deg move in 1.2 s


@pytest.fixture(scope="module")
def arm():
    return preset("dma")


@pytest.fixture(scope="module")
def laws(arm):
    move = PlannerTask(ModalModel(compute_modes(arm)), Move(theta_f=math.pi, T=1.2, degree=19), arm.friction)
    return {n: replace(planner_law(n, move), torque_max=LIMIT) for n in ("polynomial", "zvd", "rigid_pd")}


def _variant(arm, f: float, k: float, effects=(), **kw) -> Bench:
    return Bench(arm, torque_max=LIMIT, effects=variant_effects(0.0, f, k) + tuple(effects), **kw)


def test_batch_equals_one_at_a_time(arm, laws):
    benches, controllers = [], []
    for f, k in ((0.8, 1.0), (1.0, 0.5), (1.0, 1.0), (1.15, 2.0)):
        for law in laws.values():
            benches.append(_variant(arm, f, k))
            controllers.append(LawController(law, 4000.0))
    # a bench without friction, one with an ideal encoder and no noise, one with a payload (model effect) and more
    # Coulomb friction (friction effect), and a controller with a deadband
    benches += [_variant(arm, 1.0, 1.0, friction=False), _variant(arm, 0.9, 1.0, encoder=False, noise=None),
                _variant(arm, 1.0, 1.0, effects=(parse_effect("tip_payload:Mp=0.05"),
                                                 parse_effect("coulomb_friction:delta=0.01"))),
                _variant(arm, 1.0, 1.0)]
    controllers += [LawController(laws["polynomial"], 4000.0), LawController(laws["zvd"], 4000.0),
                    LawController(laws["rigid_pd"], 4000.0),
                    LawController(laws["rigid_pd"], 4000.0, deadband=3 * 2 * math.pi / 16000)]
    batch = simulate_batch(benches, controllers, 1.9, theta0=0.3, seed=4)
    peaks = residual_peaks(benches, controllers, 1.9, window=0.7, theta0=0.3, seed=4)
    for i, (b, c, r) in enumerate(zip(benches, controllers, batch, strict=True)):
        s = simulate(b, c, 1.9, theta0=0.3, seed=4)
        # the peaks alone, against those of the one-at-a-time run (1.9 s = T + 0.7 s)
        true = true_residual_tip_deflection(s, c.law.T)
        measured = tracking_metrics(s.columns(), c.law, resolution=b.resolution, window=0.7)
        np.testing.assert_allclose(peaks[i], [true, measured.residual_tip_deflection_peak], rtol=0, atol=1e-12)
        assert r.events == s.events, i
        np.testing.assert_array_equal(r.stuck, s.stuck)
        n = b.model.n
        for name in ("theta_c_true", "theta_c", "theta_t"):
            np.testing.assert_allclose(getattr(r, name), getattr(s, name), rtol=0, atol=1e-12, err_msg=f"{i} {name}")
        # the torque sees the angles through kp + 2 kd f_s (1 - a) ~ 1e2 N m/rad (the velocity estimate differences
        # the reading at 4 kHz): 1e-12 rad is 1e-10 N m
        for name in ("tau", "tau_motor"):
            np.testing.assert_allclose(getattr(r, name), getattr(s, name), rtol=0, atol=1e-10, err_msg=f"{i} {name}")
        np.testing.assert_allclose(r.x[:, : n + 1], s.x[:, : n + 1], rtol=0, atol=1e-12)  # theta, delta
        # rates, the tip acceleration and the curvature to 1e-11 of their peak: 1e-12 rad on a move of pi rad is
        # 3e-13 of its peak, and a rate gains the ratio of the ringing mode's frequency to the move's (~ 30)
        for name, a, d in (("rates", r.x[:, n + 1 :], s.x[:, n + 1 :]), ("tip_acc", r.tip_acc, s.tip_acc),
                           ("kappa", r.kappa, s.kappa)):
            np.testing.assert_allclose(a, d, rtol=0, atol=1e-11 * np.max(np.abs(d)), err_msg=f"{i} {name}")
        assert r.controller == s.controller
    events = [r.events for r in batch]
    assert sum(e > 0 for e in events) >= len(batch) - 1  # stick-slip in every run with friction
    assert max(events) >= 10


def test_the_batch_runs_every_effect_and_controller_the_plant_does(arm, laws):
    # command, external and position-dependent friction effects, a computation delay, an open loop and a Python
    # controller (called between ticks): each variant of one batch is its one-at-a-time run
    law = LawController(laws["polynomial"], 4000.0)

    class Hold:  # a controller outside the loop's tables
        def reset(self) -> None:
            pass

        def step(self, k: int, t: float, theta_c_meas: float) -> float:
            return 0.2 - 2.0 * (theta_c_meas - 0.3)

    cases = [(_variant(arm, 1.0, 1.0, effects=(parse_effect("torque_gain:factor=0.9"),
                                               parse_effect("input_delay:delay=3e-4"))), law),
             (_variant(arm, 1.0, 1.0, effects=(parse_effect("position_dependent_friction:a=0.3,k=2"),
                                               parse_effect("gravity:tilt=0.05"))), law),
             (_variant(arm, 1.0, 1.0, effects=(parse_effect("stribeck_friction"), parse_effect("dead_zone"),
                                               parse_effect("computation_delay"))), law),
             (_variant(arm, 1.0, 1.0), OpenLoop(np.full(2000, 0.08))), (_variant(arm, 1.1, 1.0), Hold())]
    benches, controllers = zip(*cases, strict=True)
    for b, c, r in zip(benches, controllers, simulate_batch(benches, controllers, 0.6, theta0=0.3, seed=2),
                       strict=True):
        s = simulate(b, c, 0.6, theta0=0.3, seed=2)
        assert r.events == s.events
        # the same loop, one variant or several: the same arithmetic up to the order of the sums (1e-12 rad)
        np.testing.assert_allclose(r.x, s.x, rtol=0, atol=1e-12 * max(1.0, np.max(np.abs(s.x))))
        np.testing.assert_allclose(r.tau_motor, s.tau_motor, rtol=0, atol=1e-10)


def test_refusals(arm, laws):
    ok = _variant(arm, 1.0, 1.0)
    law = LawController(laws["polynomial"], 4000.0)
    with pytest.raises(InputError, match="one controller per bench"):
        simulate_batch([ok, ok], [law], 1.0)
    with pytest.raises(InputError, match="number of modes"):
        simulate_batch([ok, Bench(arm, modes=6, torque_max=LIMIT)], [law, law], 1.0)
    with pytest.raises(InputError, match="duration"):
        simulate_batch([ok], [law], -1.0)
    with pytest.raises(InputError, match="window: the data end at t = 1.49975 s, before T \\+ window = 1.7 s"):
        residual_peaks([ok], [law], 1.5, window=0.5)  # T = 1.2 s
    with pytest.raises(InputError, match="window: must be a finite time > 0 s"):
        residual_peaks([ok], [law], 1.5, window=0.0)


def test_a_torque_that_is_not_finite_is_reported(arm, laws):
    ok, law = _variant(arm, 1.0, 1.0), laws["polynomial"]
    # kd = NaN: the first torque is NaN, as it is one at a time (flexsym.bench.plant.simulate stops there too)
    bad = LawController(replace(law, kd=math.nan), 4000.0)
    with pytest.raises(RuntimeError, match="controller returned torque nan at t = 0 s"):
        simulate(ok, bad, 0.1)
    with pytest.raises(RuntimeError, match="controller 1 returned torque nan at t = 0 s"):
        simulate_batch([ok, ok], [LawController(law, 4000.0), bad], 0.1)
