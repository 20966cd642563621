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
from flexsym.model.arm import Friction
from flexsym.model.modal import ModalModel
from flexsym.model.modes import compute_modes
from flexsym.studies.compare import scaled_arm

LIMIT = 4.0  # N m: above every nominal feedforward of the 180 deg move in 1.2 s


@pytest.fixture(scope="module")
def arm():
    return preset("dma")


@pytest.fixture(scope="module")
def laws(arm):
    move = PlannerTask(ModalModel(compute_modes(arm)), Move(theta_f=math.pi, T=1.2, degree=19), arm.friction)
    return {n: replace(planner_law(n, move), torque_max=LIMIT) for n in ("polynomial", "zvd", "rigid_pd")}


def _variant(arm, f: float, k: float, **kw) -> Bench:
    fr = Friction(arm.friction.Fs * k, arm.friction.Fv * k)
    return Bench(scaled_arm(replace(arm, friction=fr), f), torque_max=LIMIT, **kw)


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


def test_refusals(arm, laws):
    ok = _variant(arm, 1.0, 1.0)
    law = LawController(laws["polynomial"], 4000.0)
    with pytest.raises(InputError, match="command effects"):
        simulate_batch([_variant(arm, 1.0, 1.0, effects=(parse_effect("torque_gain:factor=0.9"),))], [law], 1.0)
    with pytest.raises(InputError, match="position or speed"):
        simulate_batch([_variant(arm, 1.0, 1.0, effects=(parse_effect("position_dependent_friction:a=0.3"),))],
                       [law], 1.0)
    with pytest.raises(InputError, match="one controller per bench"):
        simulate_batch([ok, ok], [law], 1.0)
    with pytest.raises(InputError, match="tracking law"):
        simulate_batch([ok], [OpenLoop([0.1, 0.2])], 1.0)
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
