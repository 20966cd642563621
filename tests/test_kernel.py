"""The bench's one tick (flexsym.bench.kernel) and what is built from it: the diagnosis' tick matrices and the
OCP's sampled loop are the kernel's, held to its runs at 1e-10."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexsym.bench import kernel
from flexsym.bench.controllers import KD, KP, VELOCITY_CUTOFF_HZ, LawController, OpenLoop
from flexsym.bench.effects import frequency_factor, parse_effect
from flexsym.bench.kernel import BenchLoop
from flexsym.bench.plant import Bench, simulate
from flexsym.files.armfile import preset
from flexsym.model.modal import ModalModel
from flexsym.model.modes import compute_modes
from flexsym.planning import ocp
from flexsym.studies.compare import ProfileLaw
from flexsym.studies.diagnose.predict import _slide_run, tick_matrices

ARM = preset("dma")
QUIET = {"encoder": False, "noise": None}


def test_the_diagnosis_steps_the_kernels_tick() -> None:
    # the same matrices, and stepped through their eigenvectors (a different path from the kernel's products)
    # the diagnosis' sliding run of a torque sequence is the kernel's run of it: 1e-10 rad over 0.4 s of motion
    bench = Bench(ARM, 8, friction=False, effects=(parse_effect("tip_payload:Mp=0.03"),), **QUIET)
    st = bench.stepper
    tm = tick_matrices(bench.model, 0.0, st.dt)
    for a, b in ((tm.Phi, st.tick[0]), (tm.Gam, st.tick[1]), (tm.Phis, st.stuck_tick), (tm.P, st.P), (tm.g, st.g)):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-10 * np.max(np.abs(b)))
    u = 0.2 * np.sin(np.arange(1600) / 50.0) + 0.05
    run = simulate(bench, OpenLoop(u), 0.4, theta0=0.3)
    rows = np.vstack([bench.model.output("theta_c")[0], bench.model.output("theta_t")[0]])
    x0 = np.zeros((st.N, 1))
    x0[0] = 0.3
    O, _ = _slide_run(tm, x0, u[:, None], rows)
    np.testing.assert_allclose(O[:-1, :, 0], run.x @ rows.T, rtol=0, atol=1e-10)
    assert np.ptp(run.theta_c) > 0.1  # it moved


@pytest.mark.parametrize("factor", [0.9, 1.1])
def test_the_ocp_loop_is_the_kernels_controller_on_the_kernels_plant(factor: float) -> None:
    # an OCP profile under the joint PD: the sampled loop's linear map, stepped from rest, against the kernel's run
    # of the same law on the linear bench (no friction, ideal encoder, no clip) with the frequencies x factor:
    # 1e-10 rad (the loop gain kp + 2 kd f_s (1 - a) ~ 1e2 N m/rad carries rounding, 1e-13 rad, around the loop)
    model = ModalModel(compute_modes(ARM))
    T, angle, rate = 0.5, math.pi / 2, ARM.sensors.sample_rate_hz
    profile = ocp.bang_coast_bang(model, T, angle, rate_hz=rate).profile
    law = ProfileLaw(profile, KP, KD, None)
    loop = BenchLoop(KP, KD, 0.0, VELOCITY_CUTOFF_HZ)
    dt = 1.0 / rate
    Ad, Bd = ocp.sampled_loop(model, dt, loop, factor)
    m = 2 * model.n + 2
    K = int(round((T + 0.2) * rate))
    u = np.zeros(K)
    u[: len(profile.torque)] = profile.torque
    z = np.zeros(2 * m + 2)
    xs = np.empty((K, m))
    for k in range(K):
        xs[k] = z[m : 2 * m]
        z = Ad @ z + Bd * u[k]
    bench = Bench(ARM, model.n, friction=False, torque_max=math.inf, effects=(frequency_factor(factor),), **QUIET)
    run = simulate(bench, LawController(law, rate), K / rate)
    np.testing.assert_allclose(xs, run.x, rtol=0, atol=1e-10)
    assert np.max(np.abs(run.x[:, 0])) > 1.0  # the move was made


def test_the_stages_are_the_kernels_functions_in_python_too() -> None:
    # the command stages and hub torques a Python caller runs (the diagnosis, the compensation) are the functions
    # the compiled loop runs: a bench with them equals the Python stages applied to its command
    dt = 1.0 / ARM.sensors.sample_rate_hz
    effects = tuple(parse_effect(e) for e in ("torque_gain:factor=0.8", "input_delay:delay=5e-4",
                                              "dead_zone:width=0.01", "actuator_saturation:limit=0.15"))
    bench = Bench(ARM, 3, friction=False, effects=effects, **QUIET)
    run = simulate(bench, OpenLoop(0.3 * np.sin(np.arange(800) / 9.0)), 0.2)
    stages = bench.applied.commands(dt)
    expected = []
    for u in run.tau:
        for s in stages:
            u = s(u)
        expected.append(u)
    assert np.array_equal(run.tau_motor, expected)
    assert kernel.reading(0.1, 0.26) == pytest.approx(0.3) and kernel.reading(0.0, 0.26) == 0.26
