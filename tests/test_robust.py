"""The robust closed loop (issue 13) on a smaller case: 90 deg in 1.2 s, 4-mode plant, 0.5 s window."""

from __future__ import annotations

import math

import mpmath as mp
import numpy as np
import pytest

from flexsym.bench.effects import frequency_factor, friction_factor
from flexsym.bench.experiment import experiment
from flexsym.bench.kernel import BenchLoop
from flexsym.bench.laws import (
    ROBUST_OCP_FACTORS,
    ROBUST_RESIDUAL,
    Move,
    PlannerTask,
    ProfileLaw,
    make_controller,
    planner_law,
)
from flexsym.bench.plant import Bench
from flexsym.cli import main
from flexsym.errors import InputError
from flexsym.files.armfile import preset
from flexsym.model.modal import ModalModel
from flexsym.model.modes import compute_modes
from flexsym.paper import KD, KP, VELOCITY_CUTOFF_HZ
from flexsym.planning import ocp
from flexsym.planning.plan import make_plan
from flexsym.planning.robust import RobustPlan, robust_plan, shape_derivatives
from flexsym.studies.compare import FREQ_ERROR, FRICTION_ERROR, compare

ANGLE, T, PLANT_MODES, WINDOW = math.pi / 2, 1.2, 4, 0.5
VARIANTS = ("", "_freq_minus10", "_freq_plus10", "_friction_minus25", "_friction_plus25")


@pytest.fixture(scope="module")
def arm():
    return preset("dma")


@pytest.fixture(scope="module")
def model(arm) -> ModalModel:
    return ModalModel(compute_modes(arm))


@pytest.fixture(scope="module")
def small(arm):
    """compare() with the polynomial and both robust planners on the smaller case (no min time)."""
    c = compare(arm, T, ANGLE, planners=("polynomial", "polynomial_robust", "bang_coast_bang_robust"),
                plant_modes=PLANT_MODES, window=WINDOW, freq_factors=(), with_min_time=False)
    return c.as_dict()


def test_robust_plan_is_rest_to_rest_for_any_shape_coefficients(model) -> None:
    # Every added term vanishes with derivatives 1..p at both ends: arbitrary coefficients keep the ends at rest.
    rng = np.random.default_rng(1)
    p = RobustPlan(model, 0.9, 0.2, 1.4, 19, tuple(rng.normal(size=8)))
    ends = p.evaluate(np.array([0.0, 0.9]))
    rest_i, rest_f = np.zeros(2 * model.n + 2), np.zeros(2 * model.n + 2)
    rest_i[0], rest_f[0] = 0.2, 1.4
    np.testing.assert_allclose(ends.x[0], rest_i, atol=1e-12)
    np.testing.assert_allclose(ends.x[1], rest_f, atol=1e-12)
    assert np.max(np.abs(ends.tau_d)) < 1e-9
    # and between the ends the state obeys the model (x' = A x + B tau_d), checked by finite differences
    t = np.linspace(0.1, 0.8, 5)
    h = 1e-5
    dx = (p.evaluate(t + h).x - p.evaluate(t - h).x) / (2 * h)
    s = p.evaluate(t)
    np.testing.assert_allclose(dx, s.x @ model.A.T + np.outer(s.tau_d, model.B), rtol=1e-5, atol=1e-6)


def _shape_reference(s: float, j: int, shape, m: int) -> float:
    """d^m/ds^m [(4 s (1 - s))^j W(2 s - 1)] at 50 digits by another route than shape_series: Leibniz over the
    exact derivatives of s^j (1 - s)^j and mpmath's Chebyshev polynomials' derivatives."""
    mp.mp.dps = 50
    S = mp.mpf(s)
    def q_der(i):  # d^i/ds^i 4^j s^j (1 - s)^j
        return 4**j * sum(mp.binomial(i, a) * mp.ff(j, a) * S ** (j - a) * mp.ff(j, i - a) * (-1) ** (i - a)
                          * (1 - S) ** (j - i + a) for a in range(max(0, i - j), min(i, j) + 1))
    def w_der(k):  # d^k/ds^k W(2 s - 1)
        return 2**k * mp.diff(lambda x: sum(mp.mpf(c) * mp.chebyt(n, x) for n, c in enumerate(shape)), 2 * S - 1, k)
    return float(sum(mp.binomial(m, i) * q_der(i) * w_der(m - i) for i in range(m + 1)))


def test_shape_derivatives_against_a_50_digit_reference(model) -> None:
    # the designed shape (coefficients up to 6e3 where (4q)^10 is tiny). A product of the two factors in doubles
    # cancels 4e-10 of the scale away mid-move; the exact Chebyshev series rounded once keeps 1e-15 there
    # (Clenshaw: a few eps times sum |c| / scale < 4), and Leibniz on exact powers keeps relative accuracy near
    # the ends (measured: 5e-14 of the scale at worst, at the switch s = 0.049; asked: 1e-13)
    p = robust_plan(model, 1.2, math.pi, degree=19, kp=KP, kd=KD, friction=preset("dma").friction)
    assert max(map(abs, p.shape)) > 1e3
    j = p.poly.smoothness + 1
    s = np.array([1e-7, 1e-3, 0.03, 0.049, 0.051, 0.21, 0.5, 0.77, 0.949, 0.951, 0.999, 1 - 1e-7])
    got = shape_derivatives(np.r_[0.0, s, 1.0], p.poly.smoothness, p.shape, 8)
    assert np.all(got[: j, [0, -1]] == 0.0)  # exactly at rest at the ends: no sign noise for the friction law
    for m in (0, 1, 3, 5, 8):
        ref = np.array([_shape_reference(v, j, p.shape, m) for v in s])
        scale = np.max(np.abs(shape_derivatives(np.linspace(0, 1, 401), p.poly.smoothness, p.shape, m)[m]))
        err = np.abs(got[m, 1:-1] - ref)
        assert np.max(err) <= 1e-13 * scale, (m, np.max(err) / scale)
        near = (s < 1e-2) | (s > 1 - 1e-2)
        assert np.all(err[near] <= 1e-13 * np.abs(ref[near])), (m, err[near] / np.abs(ref[near]))


def test_robust_plan_refusals(model) -> None:
    with pytest.raises(InputError, match="kp > 0"):
        robust_plan(model, T, ANGLE, kp=0.0, kd=KD, friction=None)
    with pytest.raises(InputError, match="^degree"):
        robust_plan(model, T, ANGLE, degree=4, kp=KP, kd=KD, friction=None)


def test_robust_plan_cancels_the_linear_loops_vibration_under_frequency_error(arm, model) -> None:
    # The linear closed loop (no friction, ideal sensors, 3 modes) on arms whose frequencies are 0.9 / 1.1 x: the
    # paper's plan leaves tens of mrad at T = 0.8 s; the robust one, designed on the model alone, under 0.5 mrad.
    T08 = 0.8
    base = planner_law("polynomial", PlannerTask(model, Move(theta_f=ANGLE, T=T08, degree=19), None))
    rob = planner_law("polynomial_robust", PlannerTask(model, Move(theta_f=ANGLE, T=T08, degree=19), None))
    for f in (1 - FREQ_ERROR, 1 + FREQ_ERROR):
        bench = Bench(arm, 3, friction=False, encoder=False, noise=None, torque_max=20.0,
                      effects=(frequency_factor(f),))
        before = experiment(bench, base, theta_i=0.0, window=WINDOW).outcome.true_residual_tip_deflection_peak
        after = experiment(bench, rob, theta_i=0.0, window=WINDOW).outcome.true_residual_tip_deflection_peak
        assert before > 5e-3 and after < 0.5e-3, (f, before, after)


def test_a_friction_mismatch_scales_the_joints_friction_only(arm) -> None:
    b = Bench(arm, 3, effects=(friction_factor(1.25),))
    assert b.joint_friction.Fs == pytest.approx(1.25 * arm.friction.Fs)
    assert b.joint_friction.Fv == pytest.approx(1.25 * arm.friction.Fv)
    assert b.describe()["friction_error"] == 1.25 and Bench(arm, 3).describe()["friction_error"] == 1.0
    assert b.model.modes.omega == pytest.approx(Bench(arm, 3).model.modes.omega, rel=0)
    with pytest.raises(InputError, match="factor=-0.5 is outside"):
        friction_factor(-0.5)
    with pytest.raises(InputError, match="is not a finite number"):
        friction_factor(math.nan)


def test_compare_json_has_the_variant_keys(small) -> None:
    for name, p in small["planners"].items():
        for v in VARIANTS:
            assert math.isfinite(p[f"true_residual_tip_deflection_peak{v}"]), (name, v)
            assert math.isfinite(p[f"final_joint_error{v}"]), (name, v)
    assert round(100 * FRICTION_ERROR) == 25


def test_polynomial_robust_meets_the_targets_on_the_smaller_case(arm, small) -> None:
    # Issue 13's targets: true residual <= 0.5 mrad in every variant, final joint error within 2 encoder counts,
    # peak torque <= 1.2 x the polynomial's. The paper's polynomial misses the first (several mrad at f -10 %).
    p = small["planners"]
    count = 2 * math.pi / arm.sensors.encoder_counts_per_rev
    rob, poly = p["polynomial_robust"], p["polynomial"]
    worst = {v: rob[f"true_residual_tip_deflection_peak{v}"] for v in VARIANTS}
    assert max(worst.values()) <= 0.5e-3, worst
    assert all(abs(rob[f"final_joint_error{v}"]) <= 2 * count + 1e-12 for v in VARIANTS)
    assert rob["peak_torque"] <= 1.2 * poly["peak_torque"]
    assert poly["true_residual_tip_deflection_peak_freq_minus10"] > 2e-3


def test_bang_coast_bang_robust_meets_the_targets_on_the_smaller_case(small) -> None:
    # Issue 13: true residual <= 1 mrad in every variant, peak <= 0.6 x the polynomial's. Measured here: 0.12 mrad
    # worst (f -10 %), peak 0.31 x (the earlier design, rows on the continuous loop: 0.67 mrad, 0.42 x).
    p = small["planners"]
    rob, poly = p["bang_coast_bang_robust"], p["polynomial"]
    assert rob["peak_torque"] <= 0.6 * poly["peak_torque"]
    worst = {v: rob[f"true_residual_tip_deflection_peak{v}"] for v in VARIANTS}
    assert max(worst.values()) <= 1e-3, worst


def _linear_residual(arm, law, f: float) -> float:
    """True residual tip deflection of the law on the linear bench (3 modes as the model, no friction, ideal
    sensors) whose frequencies are f x: flexsym.bench.plant with the LawController, apart from the LP's loop
    matrices."""
    bench = Bench(arm, 3, friction=False, encoder=False, noise=None, torque_max=50.0, effects=(frequency_factor(f),))
    return experiment(bench, law, theta_i=0.0, window=WINDOW).outcome.true_residual_tip_deflection_peak


def test_sampled_loop_rows_bring_the_benchs_controller_to_rest(arm, model) -> None:
    # residual_bound 0 at f = 0.9, 1.1: the controller as the bench runs it (4 kHz ticks, filtered encoder
    # differences, torque held over the tick) on the plant with those frequencies ends at rest. The same rows on
    # the continuous PD loop (the earlier design) left 10 mrad at 180 deg in 0.8 s on this bench; the plain OCP
    # profile leaves mrad here.
    rate = arm.sensors.sample_rate_hz
    loop = BenchLoop(KP, KD, 0.0, VELOCITY_CUTOFF_HZ)
    robust = ocp.bang_coast_bang(model, T, ANGLE, rate_hz=rate, smooth=0.3 * T, phase_degree=19, loop=loop,
                                 factors=(0.9, 1.1)).profile
    plain = ocp.bang_coast_bang(model, T, ANGLE, rate_hz=rate).profile
    for f in (0.9, 1.1):
        after = _linear_residual(arm, ProfileLaw(robust, KP, KD, None), f)
        before = _linear_residual(arm, ProfileLaw(plain, KP, KD, None), f)
        assert after < 1e-7 and before > 1e-3, (f, after, before)


def test_robust_profile_bounds_the_residual_on_every_design_model(arm, model) -> None:
    # The property bang_coast_bang_robust is built on: on each model of ROBUST_OCP_FACTORS (within the +-10 % the
    # variants ask) every loop mode leaves at most sqrt(2) ROBUST_RESIDUAL x angle of tip deflection, so the sum
    # over the 4 oscillatory loop modes bounds the residual; the plain profile exceeds that bound.
    task = PlannerTask(model, Move(theta_f=ANGLE, T=T, degree=19), None)
    robust, plain = planner_law("bang_coast_bang_robust", task), planner_law("bang_coast_bang", task)
    bound = 4 * math.sqrt(2) * ROBUST_RESIDUAL * ANGLE
    for f in (f for f in ROBUST_OCP_FACTORS if 0.9 <= f <= 1.1):
        assert _linear_residual(arm, robust, f) <= bound, f
    assert _linear_residual(arm, plain, 0.9) > 3 * bound


def test_min_residual_bound_is_the_feasibility_edge(model) -> None:
    # A move too short for ROBUST_RESIDUAL: just above the floor a torque exists, just below none does.
    kw = {"rate_hz": 1000.0, "smooth": 0.3 * 0.5, "phase_degree": 13, "loop": BenchLoop(KP, KD),
          "factors": ROBUST_OCP_FACTORS}
    floor = ocp.min_residual_bound(model, 0.5, ANGLE, **kw)
    assert floor > ROBUST_RESIDUAL
    ocp.min_peak_torque(model, 0.5, ANGLE, residual_bound=1.02 * floor, **kw)
    with pytest.raises(InputError, match="^residual_bound"):
        ocp.min_peak_torque(model, 0.5, ANGLE, residual_bound=0.98 * floor, **kw)


def test_robust_profile_refusals(model) -> None:
    loop = BenchLoop(KP, KD)
    with pytest.raises(InputError, match="^factors"):
        ocp.bang_coast_bang(model, T, ANGLE, loop=loop, factors=())
    with pytest.raises(InputError, match="^residual_bound"):
        ocp.bang_coast_bang(model, T, ANGLE, loop=loop, factors=(0.9,), residual_bound=-1.0)


def test_simulate_robust_controller_and_friction_error_flag(capsys) -> None:
    argv = ["simulate", "--preset", "dma", "--angle", "90", "--time", "1.2", "--modes-plant", "4",
            "--torque-max", "5", "--window", "0.5", "--controller", "polynomial_robust", "--friction-error", "1.25",
            "--json"]
    assert main(argv) == 0
    capsys.readouterr()
    assert main(argv[:-5] + ["--friction-error", "-1"]) == 2
    assert "--friction-error" in capsys.readouterr().err


def test_robust_controller_is_the_robust_plan(arm, model) -> None:
    plan = make_plan(model, T, ANGLE, 0.0, 19)
    c = make_controller("polynomial_robust", plan, arm)
    ref = robust_plan(model, T, ANGLE, 0.0, 19, kp=KP, kd=KD, friction=arm.friction)
    assert isinstance(c.law.plan, RobustPlan) and c.law.plan == ref
