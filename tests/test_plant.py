"""The simulated bench: rest-to-rest on the planning model, stick-slip, sensors, effects, records."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from flexsym.bench.controllers import OpenLoop
from flexsym.bench.effects import Effect, EffectSetting, Param, parse_effect
from flexsym.bench.laws import make_controller
from flexsym.bench.plant import Bench, planning_bench, simulate
from flexsym.errors import InputError
from flexsym.files.armfile import preset
from flexsym.files.record import read_record
from flexsym.model.arm import Friction, Sensors
from flexsym.model.modal import ModalModel
from flexsym.model.modes import compute_modes
from flexsym.planning.plan import make_plan

ARM = preset("dma")
FS = ARM.friction.Fs
QUIET = {"encoder": False, "noise": None}  # true angles, no noise: the mechanics alone


@pytest.fixture(scope="module")
def plan():
    return make_plan(ModalModel(compute_modes(ARM)), 2.2, math.pi, 0.0, 19)


def _hub_velocity(bench: Bench, x: np.ndarray) -> np.ndarray:
    n = bench.model.n
    return x[:, n + 1] + x[:, n + 2 :] @ bench.model.modes.dphi0


def test_plan_ends_at_rest_on_the_planning_model(plan, tmp_path) -> None:
    # Same modes as the planner, no friction, ideal sensors: the ZOH-held eq. (11) must leave the arm at
    # theta_f with no motion. The ZOH error is a half-sample delay of a torque that is flat to 19 derivatives
    # at both ends, so everything after T + dt sits at rest to rounding (~1e-12 measured); 1e-9 is the spec.
    bench = planning_bench(ARM)
    run = simulate(bench, make_controller("ff", plan, ARM, torque_max=math.inf), 2.5)
    after = run.t >= plan.T + 1 / bench.sample_rate_hz
    assert np.max(np.abs(run.x[after, 0] - math.pi)) < 1e-9
    assert np.max(np.abs(run.x[after, 1:])) < 1e-9
    # and the planned references are what the model did during the motion
    # the ZOH lags the continuous plan by half a sample: theta_c within dt/2 x its peak speed (+10 %)
    p = plan.evaluate(run.t)
    lag = 0.5 / bench.sample_rate_hz * np.max(np.abs(p.dtheta_c))
    assert np.max(np.abs(run.theta_c - p.theta_c)) < 1.1 * lag
    record = run.write(tmp_path / "ideal.csv")  # no actuator limit: written as null
    assert record.metadata["plant"]["torque_max"] is None and record.metadata["plant"]["friction"] is False


def test_joint_stays_stuck_below_the_static_level() -> None:
    bench = Bench(ARM, **QUIET)
    run = simulate(bench, OpenLoop(np.full(4000, 0.8 * FS)), 1.0)
    assert run.stuck.all()
    assert np.all(run.theta_c_true == 0.0)
    assert run.events == 0


def test_stuck_hub_holds_while_the_link_rings_at_the_clamped_frequency() -> None:
    # Hub at rest, no torque, the link released in its first hub-clamped mode with a hub load below Fs: the
    # joint must hold exactly still while the link rings as a cantilever clamped at the hub. Reference: the
    # Euler-Bernoulli cantilever, f1 = 1.8751^2 / (2 pi l^2) sqrt(EI/rho), which knows nothing of the modal
    # model; the 8 pinned-hub modes under the hub constraint give it to 1e-5 (Rayleigh-Ritz from above),
    # and the frequency from 7 periods of interpolated zero crossings is good to 1e-4.
    bench = Bench(ARM, **QUIET)
    st = bench.stepper
    lam, vec = np.linalg.eig(bench.model.A - np.outer(bench.model.B, st.g))
    mode1 = vec[:, np.argmin(np.where(lam.imag > 1, lam.imag, np.inf))]
    x0 = mode1.real * (0.03 / abs(st.g @ mode1))  # the hub load swings +-0.03 N m
    n = bench.model.n
    x0[n + 1] = -bench.model.modes.dphi0 @ x0[n + 2 :]  # hub velocity exactly zero (it is, to rounding)
    run = simulate(bench, OpenLoop([]), 2.0, x0=x0)
    assert run.stuck.all()
    assert np.all(run.theta_c_true == run.theta_c_true[0])
    assert np.max(np.abs(_hub_velocity(bench, run.x))) < 1e-15
    d = run.true("tip_deflection")
    z = np.flatnonzero(np.diff(np.sign(d)) != 0)
    tz = run.t[z] - d[z] * (run.t[z + 1] - run.t[z]) / (d[z + 1] - d[z])
    f = (len(tz) - 1) / (2 * (tz[-1] - tz[0]))
    b = ARM.beam
    f_cantilever = 1.8751040687**2 / (2 * math.pi * b.length**2) * math.sqrt(b.EI / b.rho)
    assert f == pytest.approx(f_cantilever, rel=2e-4)
    # twice the deflection loads the hub beyond Fs: it must break loose
    assert not simulate(bench, OpenLoop([]), 0.5, x0=2 * x0).stuck.all()


def test_above_the_static_level_the_joint_accelerates_at_the_model_rate() -> None:
    tau = 1.2 * FS
    # Coulomb only (Fv = 0): while sliding, J theta'' = tau - Fs exactly (eq. 3), so the rigid velocity
    # grows at (tau - Fs)/J to rounding of the exact ZOH steps.
    arm = dataclasses.replace(ARM, friction=Friction(FS, 0.0))
    bench = Bench(arm, **QUIET)
    run = simulate(bench, OpenLoop(np.full(4000, tau)), 1.0)
    n = bench.model.n
    sl = run.t >= 0.1
    assert not run.stuck[sl].any()
    dtheta = run.x[sl, n + 1]
    rate = np.diff(dtheta) * bench.sample_rate_hz
    assert np.max(np.abs(rate / ((tau - FS) / arm.J) - 1)) < 1e-9
    # Coulomb + viscous: the hub angle against an independent solution of the linear model driven by the
    # constant torque tau - Fs (solve_ivp, not the ZOH). They differ by the stick-slip transient of the
    # first 65 ms (the hub velocity rings through zero and the joint sticks twice), which shifts the modal
    # ripple; the quadratic fit over [0.5, 1] s carries that ripple at the 1 % level (0.6 % measured).
    bench = Bench(ARM, **QUIET)
    run = simulate(bench, OpenLoop(np.full(4000, tau)), 1.0)
    model, fv = bench.model, ARM.friction.Fv
    Cc, _ = model.output("theta_c")
    Cv = model.velocity(Cc)
    Av = model.A - fv * np.outer(model.B, Cv)
    ref = solve_ivp(lambda t, x: Av @ x + model.B * (tau - FS), (0, 1), np.zeros(2 * n + 2), t_eval=run.t,
                    rtol=1e-10, atol=1e-13, method="DOP853")
    w = run.t > 0.5
    acc_sim = 2 * np.polyfit(run.t[w], run.theta_c_true[w], 2)[0]
    acc_ref = 2 * np.polyfit(run.t[w], Cc @ ref.y[:, w], 2)[0]
    assert acc_sim == pytest.approx(acc_ref, rel=0.015)
    assert not run.stuck[run.t > 0.1].any()


def test_a_slew_ends_and_stays_stopped(plan) -> None:
    # feedforward + friction compensation on the 1 N m actuator (which clips the 19th-degree plan): the joint
    # comes to rest 1 ms after T and, with no torque left, must never move again however the link rings
    bench = Bench(ARM, **QUIET)
    run = simulate(bench, make_controller("ff+fc", plan, ARM), 3.2)
    after = run.t >= plan.T + 0.01
    assert not run.stuck[run.t < plan.T].all()
    assert run.stuck[after].all()
    assert np.ptp(run.theta_c_true[after]) == 0.0
    assert np.max(np.abs(_hub_velocity(bench, run.x[after]))) < 1e-15


def test_event_location_does_not_depend_on_the_tick() -> None:
    # The same piecewise-constant torque (it stops, sticks and reverses the joint 11 times) simulated at
    # 4 kHz and at 8 kHz: with exact steps between events and events located to dt / 2^20, the two must
    # agree to the rounding of the event location (6e-11 rad measured); a missed or misplaced stop
    # would show at the 1e-8 rad level (a touch of zero velocity lost inside a tick does).
    t = np.arange(8000) / 4000
    tau = 2 * FS * np.sin(2 * np.pi * 1.5 * t) + 0.3 * FS * np.sin(2 * np.pi * 23 * t)
    runs = []
    for rate, rep in ((4000, 1), (8000, 2)):
        arm = dataclasses.replace(ARM, sensors=Sensors(16000, rate))
        runs.append(simulate(Bench(arm, **QUIET), OpenLoop(np.repeat(tau, rep)), 2.0))
    a, b = runs
    assert a.events == b.events >= 8
    assert np.array_equal(a.stuck, b.stuck[::2])
    assert np.max(np.abs(a.theta_c_true - b.theta_c_true[::2])) < 1e-9


def test_saturation_quantisation_and_seeded_noise(plan, tmp_path) -> None:
    bench = Bench(ARM, torque_max=0.5)
    run = simulate(bench, OpenLoop(np.full(400, 2.0)), 0.1)
    assert np.all(run.tau == 0.5) and np.all(run.tau_motor == 0.5)
    q = 2 * math.pi / ARM.sensors.encoder_counts_per_rev
    run = simulate(Bench(ARM), make_controller("ff+fc+pd", plan, ARM), 3.0, seed=7)
    counts = run.theta_c / q
    assert np.max(np.abs(counts - np.round(counts))) < 1e-9
    assert np.max(np.abs(run.theta_c - run.theta_c_true)) <= q / 2
    paths = [tmp_path / f"{i}.csv" for i in range(3)]
    for path, seed in zip(paths, (7, 7, 8), strict=True):
        simulate(Bench(ARM), make_controller("ff+fc+pd", plan, ARM), 3.0, seed=seed).write(path)
    assert paths[0].read_bytes() == paths[1].read_bytes()
    a, c = read_record(paths[0]), read_record(paths[2])
    assert np.array_equal(a.columns["theta_c"], c.columns["theta_c"])  # noise never reaches the encoder
    assert not np.array_equal(a.columns["tip_acc"], c.columns["tip_acc"])
    assert a.metadata["kappa_positions_m"] == [0.05, 0.14, 0.23, 0.32, 0.41, 0.5, 0.59]
    assert a.metadata["controller"]["kp"] == 36.25 and a.metadata["arm"] == ARM.name
    # the noise floor is the requested one: tip_acc at rest before the joint breaks loose
    rest = run.t < 0.2
    assert np.std(run.tip_acc[rest] - np.mean(run.tip_acc[rest])) == pytest.approx(0.05, rel=0.1)


def test_position_dependent_friction_changes_the_breakaway_level() -> None:
    # Fs(theta) = Fs (1 + a cos(theta - phase)): at the phase the level is 1.3 Fs and 1.1 Fs cannot move the
    # joint; half a turn away it is 0.7 Fs and the same torque does.
    effect = parse_effect("position_dependent_friction:a=0.3,phase=1.0")
    bench = Bench(ARM, effects=(effect,), **QUIET)
    assert bench.joint_friction.levels(1.0) == pytest.approx((1.3 * FS, 1.3 * FS))
    held = simulate(bench, OpenLoop(np.full(800, 1.1 * FS)), 0.2, theta0=1.0)
    moved = simulate(bench, OpenLoop(np.full(800, 1.1 * FS)), 0.2, theta0=1.0 + math.pi)
    assert held.stuck.all() and not moved.stuck[1:].all()


def _custom(kind, build, *params):
    return EffectSetting(Effect(f"test_{kind}", kind, "test", tuple(Param(p, "-", 0.0, "") for p in params), build),
                         {p: 0.5 for p in params})


def test_each_kind_of_effect_acts_where_it_should() -> None:
    base = Bench(ARM, friction=False, **QUIET)
    drive = OpenLoop(np.full(400, 0.2))
    plain = simulate(base, drive, 0.1)
    gain = _custom("command", lambda dt, g: (lambda tau: g * tau), "g")
    run = simulate(dataclasses.replace(base, effects=(gain,)), drive, 0.1)
    assert np.all(run.tau == 0.2) and np.all(run.tau_motor == 0.1)  # the record keeps the command
    ext = _custom("external", lambda c: (lambda t, theta_c: -c * 0.2), "c")
    run = simulate(dataclasses.replace(base, effects=(ext,)), drive, 0.1)
    assert run.x[-1, 0] == pytest.approx(0.5 * plain.x[-1, 0], rel=1e-12)  # J theta'' = 0.2 - 0.1
    soft = _custom("model", lambda modes, s: dataclasses.replace(modes, omega=modes.omega * s), "s")
    assert simulate(dataclasses.replace(base, effects=(soft,)), drive, 0.01).bench.model.modes.omega[0] == \
        pytest.approx(0.5 * base.model.modes.omega[0])


def test_bench_refusals() -> None:
    with pytest.raises(InputError, match="^plant_modes"):
        Bench(ARM, 0)
    with pytest.raises(InputError, match="^torque_max"):
        Bench(ARM, torque_max=-1.0)
    with pytest.raises(InputError, match="needs the bench's joint friction"):
        Bench(ARM, friction=False, effects=(parse_effect("position_dependent_friction"),))
    with pytest.raises(InputError, match="^seed"):
        simulate(Bench(ARM), OpenLoop([]), 0.1, seed=-1)
    with pytest.raises(InputError, match="duration"):
        simulate(Bench(ARM), OpenLoop([]), float("nan"))
    arm = dataclasses.replace(ARM, effects={"no_such_effect": {}})
    with pytest.raises(InputError, match=r"\[effects.no_such_effect\].*unknown effect"):
        Bench(arm)
