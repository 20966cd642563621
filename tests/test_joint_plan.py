"""Plans for an arm with an elastic joint: the zero-free output, the operators, rest-to-rest by simulation.

The simulations integrate the modal model (with the joint damper's coupling) independently of the planner's
operators: DOP853 on x' = A x + B tau_d and the exact ZOH at 4 kHz.
"""

import dataclasses
import math
import sys

import numpy as np
import pytest
from numpy.polynomial import Chebyshev
from scipy.integrate import solve_ivp

import flexsym.planning.plan  # noqa: F401  (the module: flexsym.planning.plan is also the API function)
from flexsym.errors import InputError
from flexsym.model import coupling
from flexsym.model.arm import Arm, Beam, Joint, ModesSpec, Payload
from flexsym.model.modal import ModalModel
from flexsym.planning import joint as fj
from flexsym.planning.output import design_output

planning = sys.modules["flexsym.planning.plan"]


def _arm(Mp=2.0, c=0.0, zeta=0.0, k=100.0, Jm=1.0, J0=0.0) -> Arm:
    """The published case (rotor 1 kg m^2, k = 100 N m/rad, l = 0.7 m, rho = 4 kg/m, EI = 0.6 N m^2, no hub)."""
    return Arm("published", Beam(0.7, 0.6, 4.0), J0, ModesSpec(3, (zeta,) * 3), Payload(Mp, 0.0),
               joint=Joint(k, Jm, c))


def test_coupled_operators_reduce_to_the_uncoupled_ones():
    """With no joint damper the general formula of flexsym.model.coupling is plan.operator_coefficients (1e-13)."""
    for zeta in (0.0, 0.02):
        model = fj.joint_model(_arm(zeta=zeta), 4)
        assert not coupling.is_coupled(model)
        general, uncoupled = coupling.coupled_operators(model), planning.operator_coefficients(model)
        assert general.keys() == uncoupled.keys()
        for key in uncoupled:
            assert general[key].shape == uncoupled[key].shape
            scale = np.max(np.abs(uncoupled[key]))
            np.testing.assert_allclose(general[key], uncoupled[key], rtol=0, atol=1e-13 * scale)
        out, ref = coupling.output_coefficients(model), design_output(model)
        np.testing.assert_allclose(out[2], ref.c, rtol=1e-10)
        np.testing.assert_allclose(out[3], ref.d, rtol=1e-10, atol=1e-14)
        assert out[1] == pytest.approx(ref.gamma, rel=1e-12, abs=1e-15)


@pytest.mark.parametrize("c", [0.0, 0.7])
def test_design_output_has_no_zeros(c):
    """h (sI - A)^-1 B = 1/(J s^2 P(s)) at random complex s: the motor torque sees no zeros (1e-9)."""
    model = fj.joint_model(_arm(c=c, zeta=0.01), 3)
    out = design_output(model)
    P = planning.operator_coefficients(model)["theta"]
    rng = np.random.default_rng(5)
    for s in rng.uniform(-5, 5, 10) + 1j * rng.uniform(0.5, 60, 10):
        got = out.h @ np.linalg.solve(s * np.eye(2 * model.n + 2) - model.A, model.B)
        want = 1.0 / (model.J * s**2 * np.polyval(P[::-1], s))
        assert abs(got - want) <= 1e-9 * abs(want)
    assert model.transfer("theta_c", np.array([2j]))[0] == pytest.approx(
        (model.output("theta_c")[0] @ np.linalg.solve(2j * np.eye(2 * model.n + 2) - model.A, model.B)), rel=1e-12)


def _ivp(model: ModalModel, plan) -> np.ndarray:
    tau = Chebyshev.interpolate(plan.tau_d, plan.degree - 2, domain=[0, plan.T])
    t = np.linspace(0, plan.T, 1501)
    sol = solve_ivp(lambda _, x: model.A @ x + model.B * tau(_), (0, plan.T), np.zeros(model.A.shape[0]),
                    method="DOP853", rtol=1e-12, atol=1e-15, t_eval=t)
    assert sol.success
    return sol.y.T


def _zoh(model: ModalModel, plan, rate_hz: float = 4000.0) -> np.ndarray:
    dt = 1.0 / rate_hz
    steps = round(plan.T / dt)
    Ad, Bd = model.zoh(dt)
    tau = plan.tau_d((np.arange(steps) + 0.5) * dt)
    X = np.zeros((steps + 1, Ad.shape[0]))
    for i in range(steps):
        X[i + 1] = Ad @ X[i] + Bd * tau[i]
    return X


CASES = [(Mp, c, zeta, T, degree) for Mp, T in ((2.0, 1.0), (0.0, 0.5)) for c, zeta in ((0.0, 0.0), (0.0, 0.01),
                                                                                         (0.8, 0.0), (0.8, 0.01))
         for degree in (15, 19)]


@pytest.mark.parametrize(("Mp", "c", "zeta", "T", "degree"), CASES,
                         ids=[f"Mp={a},c={b},zeta={z},T={t},N={d}" for a, b, z, t, d in CASES])
def test_plan_leaves_the_arm_at_rest(Mp, c, zeta, T, degree):
    """Residual modal energy at T <= 1e-12 of its peak (damped and undamped, with and without joint damper),
    the motor and the link at theta_f, by DOP853 and, at degree 19, by the exact ZOH at 4 kHz. (At the
    minimum degree the torque steps at both ends, and the 4 kHz hold of that step alone leaves 2e-11 (T = 1 s)
    to 2.5e-9 (T = 0.5 s) of the energy: a property of the held input, not of the plan.)"""
    model = fj.joint_model(_arm(Mp, c, zeta), 3)
    plan = planning.make_plan(model, T, math.pi / 2, 0.0, degree)
    runs = [(_ivp(model, plan), 1e-9)]
    if degree >= 19:  # the hold error on theta(T) is O((dt/T)^4) of the move: measured 3.3e-8 rad at T = 0.5 s
        runs.append((_zoh(model, plan), 1e-7))
    for X, tol in runs:
        E = model.modal_energy(X)
        assert E[-1] <= 1e-12 * E.max(), E[-1] / E.max()
        assert abs(X[-1, 0] - math.pi / 2) <= tol
    end = fj.signals(plan, np.array([plan.T, plan.T + 0.3]))
    np.testing.assert_allclose(end.theta_m, math.pi / 2, rtol=1e-12)
    np.testing.assert_allclose(end.theta_hub, math.pi / 2, rtol=1e-12)
    np.testing.assert_allclose(end.twist, 0.0, atol=1e-12)


def test_planning_without_the_damper_leaves_vibration():
    """The proof can fail: a plan that ignores the joint damper leaves > 1e-8 of the peak energy."""
    damped = fj.joint_model(_arm(c=0.8), 3)
    plan = planning.make_plan(fj.joint_model(_arm(c=0.0), 3), 1.0, math.pi / 2, 0.0, 15)
    E = damped.modal_energy(_ivp(damped, plan))
    assert E[-1] > 1e-8 * E.max()


@pytest.mark.parametrize("degree", [15, 17, 21, 25])
def test_closed_form_torque_for_any_odd_degree(degree):
    """tau_d = J D^2 P(D) y_d: the state the operators give satisfies x' = A x + B tau_d along the motion."""
    model = fj.joint_model(_arm(c=0.3, zeta=0.005), 3)
    plan = planning.make_plan(model, 1.0, math.pi / 2, 0.0, degree)
    t = np.linspace(0.01, 0.99, 50)
    x = plan.evaluate(t).x
    h = 1e-5
    xdot = (plan.evaluate(t + h).x - plan.evaluate(t - h).x) / (2 * h)
    resid = xdot - x @ model.A.T - np.outer(plan.tau_d(t), model.B)
    assert np.all(np.max(np.abs(resid), axis=0) <= 1e-6 * np.max(np.abs(xdot), axis=0) + 1e-12)
    ends = np.abs(plan.tau_d(np.array([0.0, 1.0])))
    if degree == planning.min_degree(3):
        assert np.all(ends > 0.1 * plan.peak_torque)  # the minimum degree starts with a torque step
    else:
        assert np.all(ends <= 1e-9 * plan.peak_torque)


def test_degree_below_the_minimum_is_refused():
    with pytest.raises(InputError, match="^(--)?degree"):
        fj.joint_plan(_arm(), math.pi / 2, 1.0, degree=13)


def test_rigid_arm_is_refused_by_the_joint_functions():
    arm = dataclasses.replace(_arm(), joint=None)
    with pytest.raises(InputError, match="^arm 'published' has no \\[joint\\]"):
        fj.joint_model(arm)


def test_an_overdamping_joint_damper_is_refused():
    with pytest.raises(InputError, match=r"^joint.damping 1000.0 N m s/rad overdamps a mode"):
        fj.joint_plan(_arm(c=1000.0), math.pi / 2, 1.0).tau_d(np.array([0.5]))
