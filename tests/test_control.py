"""Controllers: the laws of eqs. (11)-(14), the per-tick fast path, velocity estimate, deadband, refusals."""

import math

import numpy as np
import pytest

from flexsym.bench.controllers import LawController, OpenLoop, PlanLaw, RigidLaw, friction_compensation, sgn
from flexsym.bench.laws import CONTROLLERS, make_controller
from flexsym.errors import InputError
from flexsym.files.armfile import preset
from flexsym.model.arm import Friction
from flexsym.model.modal import ModalModel
from flexsym.model.modes import compute_modes
from flexsym.paper import KD, KP
from flexsym.planning.plan import make_plan

ARM = preset("dma")
FRICTION = ARM.friction
FS_HZ = ARM.sensors.sample_rate_hz


@pytest.fixture(scope="module")
def plan():
    return make_plan(ModalModel(compute_modes(ARM)), 2.2, math.pi, 0.0, 19)


def test_plan_law_is_eqs_11_to_13(plan) -> None:
    law = PlanLaw(plan, KP, KD, FRICTION, 1.0)
    t = np.array([-0.1, 0.0, 0.3, 1.1, 1.9, 2.2, 2.5])
    theta = np.array([0.0, 0.0, 0.01, 1.5, 3.1, 3.14, 3.145])
    omega = np.array([0.0, 0.0, 0.1, 2.0, 0.5, 0.0, -0.1])
    tau, tau_ff, ref, dref = law.evaluate(t, theta, omega)
    p = plan.evaluate(t)
    expected_ff = p.tau_d + FRICTION.Fs * np.sign(p.dtheta_c) + FRICTION.Fv * p.dtheta_c
    expected = np.clip(expected_ff + KP * (p.theta_c - theta) + KD * (p.dtheta_c - omega), -1.0, 1.0)
    np.testing.assert_allclose(tau_ff, expected_ff, rtol=0, atol=1e-15)
    np.testing.assert_allclose(tau, expected, rtol=0, atol=1e-15)
    # rest values outside [0, T]: no feedforward, no compensation, references at theta_i and theta_f
    assert tau_ff[0] == 0.0 and tau_ff[-1] == 0.0 and ref[0] == 0.0 and ref[-1] == math.pi and dref[-1] == 0.0
    assert tau[-1] == pytest.approx(KP * (math.pi - 3.145) + KD * 0.1)
    assert law(1.1, 1.5, 2.0) == tau[3]
    # kp = kd = 0 and no friction model: pure eq. (11)
    np.testing.assert_array_equal(PlanLaw(plan, 0.0, 0.0).evaluate(t, theta, omega)[0], p.tau_d)


def test_sign_and_friction_compensation() -> None:
    np.testing.assert_array_equal(sgn(np.array([-2.0, -0.0, 0.0, 1e-300])), [-1.0, 0.0, 0.0, 1.0])
    np.testing.assert_array_equal(friction_compensation(np.array([0.0, -1.0]), Friction(0.05, 0.03)), [0.0, -0.08])
    np.testing.assert_array_equal(friction_compensation(np.array([2.0]), None), [0.0])


def test_rigid_law_is_eq_14() -> None:
    law = RigidLaw(ARM.J, 2.0, 0.5, 2.5, KP, KD, None)
    t = np.linspace(0, 2, 2001)
    r = law.reference(t)
    assert r.theta_c[0] == 0.5 and r.theta_c[-1] == pytest.approx(2.5, abs=1e-15)
    # velocity, acceleration, jerk zero at both ends (7th degree), and a rest-to-rest shape in between
    d = law.poly.derivatives(np.array([0.0, 1.0]), 3)
    np.testing.assert_allclose(d[1:], 0.0, atol=1e-12)
    np.testing.assert_allclose(np.gradient(r.theta_c, t)[1:-1], r.dtheta_c[1:-1], rtol=0, atol=2e-5)
    np.testing.assert_allclose(r.tau_model, ARM.J * np.gradient(r.dtheta_c, t), rtol=0, atol=3e-6)
    tau = law.evaluate(t, r.theta_c, r.dtheta_c)[0]
    np.testing.assert_array_equal(tau, r.tau_model)  # on the reference the PD is silent
    assert law.reference(np.array([2.5])).theta_t[0] == 2.5


@pytest.mark.parametrize("kind", CONTROLLERS)
def test_fast_path_equals_the_law(plan, kind) -> None:
    # LawController samples the references once; each tick must give law.evaluate at the same measured
    # angle and velocity estimate, to rounding: BLAS may round the reference products of a long array
    # differently from those of one sample, by an ulp of theta_c,d (4e-16 rad), times kp = 36: 1e-14 N m.
    c = make_controller(kind, plan, ARM)
    rng = np.random.default_rng(1)
    ks = np.arange(0, 13000, 7)
    theta = plan.evaluate(ks / FS_HZ).theta_c + 1e-3 * rng.standard_normal(ks.size)
    c.reset()
    for k, th in zip(ks, theta, strict=True):
        before = c._state
        v = c.velocity(th)
        c._state = before
        tau = c.step(int(k), k / FS_HZ, th)
        assert tau == pytest.approx(c.law(k / FS_HZ, th, v), rel=0, abs=1e-13), (kind, k)


def test_external_law_plugs_in() -> None:
    calls = []

    def law(t: float, theta_c: float, dtheta_c: float) -> float:
        calls.append((t, theta_c, dtheta_c))
        return 0.25

    c = LawController(law, FS_HZ)
    assert [c.step(k, k / FS_HZ, 0.0) for k in range(3)] == [0.25] * 3
    assert [x[0] for x in calls] == [0.0, 1 / FS_HZ, 2 / FS_HZ]
    with pytest.raises(InputError, match="^deadband_counts needs a law"):
        LawController(law, FS_HZ, deadband=1e-3)


def test_velocity_estimate_is_a_first_order_filter_of_encoder_differences() -> None:
    c = LawController(lambda t, a, b: 0.0, FS_HZ, velocity_cutoff_hz=300.0)
    a = math.exp(-2 * math.pi * 300 / FS_HZ)
    q = 2 * math.pi / 16000
    v = [c.velocity(q * k) for k in range(40)]  # one count per tick: 1.57 rad/s
    assert v[0] == 0.0
    np.testing.assert_allclose(v[1:], q * FS_HZ * (1 - a ** np.arange(1, 40)), rtol=1e-12)
    c.reset()
    assert c.velocity(5.0) == 0.0


def test_deadband_acts_only_at_rest(plan) -> None:
    q = 2 * math.pi / ARM.sensors.encoder_counts_per_rev
    c = make_controller("ff+fc+pd", plan, ARM, deadband_counts=2)
    k_end = int(plan.T * FS_HZ) + 10
    c.reset()
    c.step(k_end, k_end / FS_HZ, math.pi + 2 * q)
    assert c.step(k_end + 1, (k_end + 1) / FS_HZ, math.pi + 2 * q) == pytest.approx(0.0, abs=1e-3 * KP * q)
    c.reset()
    c.step(k_end, k_end / FS_HZ, math.pi + 3 * q)
    assert c.step(k_end + 1, (k_end + 1) / FS_HZ, math.pi + 3 * q) < -0.9 * KP * 3 * q
    # during the motion the error is never zeroed
    k = 4000
    ref = plan.evaluate(np.array([k / FS_HZ]))
    with_band, without = (make_controller("ff+fc+pd", plan, ARM, deadband_counts=d) for d in (2, 0))
    th = float(ref.theta_c[0]) + q
    assert with_band.step(k, k / FS_HZ, th) == without.step(k, k / FS_HZ, th)


def test_open_loop_plays_its_samples() -> None:
    c = OpenLoop([0.1, 0.2])
    assert [c.step(k, 0.0, 0.0) for k in range(4)] == [0.1, 0.2, 0.0, 0.0]


def test_make_controller_refusals(plan) -> None:
    with pytest.raises(InputError, match="^controller: unknown controller 'pid'"):
        make_controller("pid", plan, ARM)
    with pytest.raises(InputError, match="^torque_max"):
        make_controller("ff", plan, ARM, torque_max=-1.0)
    with pytest.raises(InputError, match="^deadband_counts"):
        make_controller("ff+fc+pd", plan, ARM, deadband_counts=-1)
    c = make_controller("rigid_pd", plan, ARM, torque_max=2.0)
    assert isinstance(c.law, RigidLaw) and c.law.torque_max == 2.0 and c.law.friction == FRICTION
    assert make_controller("ff", plan, ARM).law.friction is None
    assert make_controller("ff+fc", plan, ARM).law.kp == 0.0
