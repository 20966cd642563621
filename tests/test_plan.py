"""The design output and the planner: eq. (8) with the eq. (9) output, eq. (10), the nominal torque of
eq. (11) against a 50-digit reference, the simulated proof that the arm ends at rest, and the paper's
Sect. 4 plan."""

import dataclasses
import math

import mpmath as mp
import numpy as np
import pytest
from numpy.polynomial import Chebyshev
from scipy.integrate import solve_ivp
from scipy.optimize import minimize_scalar

from flexsym.errors import InputError
from flexsym.files.armfile import preset
from flexsym.model.arm import Beam, Payload
from flexsym.model.modal import OUTPUTS, ModalModel
from flexsym.model.modes import compute_modes
from flexsym.planning.output import design_output, q_matrix, undamped_c, x_star
from flexsym.planning.plan import feasible_time, make_plan, min_degree


def _model(name: str = "dma-identified", n: int | None = None, damped: bool = True) -> ModalModel:
    modes = compute_modes(preset(name), n)
    return ModalModel(modes if damped else dataclasses.replace(modes, zeta=np.zeros(modes.n)))


def _sect4(degree: int = 19, damped: bool = True):
    """The plan of Sect. 4: dma-identified, n_e = 3, 180 deg in 2.2 s."""
    return make_plan(_model(damped=damped), 2.2, math.pi, 0.0, degree)


# ---------------------------------------------------------------------------------------------
# Design output (eqs. 7-10)


def _resolvent(model: ModalModel, C: np.ndarray, s: complex) -> complex:
    """C (sI - A)^-1 B: the transfer function straight from the state space."""
    return complex(C @ np.linalg.solve(s * np.eye(model.A.shape[0]) - model.A, model.B))


S_RANDOM = (lambda rng: rng.uniform(-20, 20, 12) + 1j * rng.uniform(1, 800, 12))(np.random.default_rng(3))


@pytest.mark.parametrize("n", [1, 2, 3])
def test_design_output_has_no_zeros(n):
    """h (sI - A)^-1 B and ModalModel.transfer with C = h equal K / (s^2 prod(s^2 + 2 zeta w s + w^2)) at random
    complex s (eq. 8), 1e-9 relative.

    Both sides of eq. (8) cancel: for |s| up to 800 rad/s the terms of the sum are up to ~1e4 times the result
    K/s^(2n+2), so digits go: measured 1e-12 (transfer) and 4e-11 (resolvent, a solve on a matrix with
    entries from 1 to w_3^2 ~ 2e5) for n_e = 3."""
    model = _model(n=n)
    out = design_output(model)
    m = model.modes

    class WithY(ModalModel):
        """The same model with y = h x as one more named output, for ModalModel.transfer."""

        def output(self, name):
            return (out.h, 0.0) if name == "y" else super().output(name)

    via_transfer = WithY(m).transfer("y", S_RANDOM)
    for s, tr in zip(S_RANDOM, via_transfer, strict=True):
        ref = out.K / (s**2 * np.prod(s**2 + 2 * m.zeta * m.omega * s + m.omega**2))
        assert abs(_resolvent(model, out.h, s) - ref) <= 1e-9 * abs(ref)
        assert abs(tr - ref) <= 1e-9 * abs(ref)


def test_named_transfer_functions():
    """ModalModel.transfer (partial fractions) equals the state-space resolvent for every named output."""
    model = _model()
    for name in OUTPUTS:
        C, D = model.output(name)
        got = model.transfer(name, S_RANDOM)
        ref = np.array([_resolvent(model, C, s) + D for s in S_RANDOM])
        np.testing.assert_allclose(got, ref, rtol=1e-10)


def test_q_matrix_eq10():
    """[y, y', ..., y^(2n+1)] = x^T Q: rest states map to (theta, 0, ..., 0); Q is invertible and its inverse
    takes the plan's output derivatives back to the plan's state."""
    model = _model()
    n = model.n
    Q = q_matrix(model, design_output(model))
    for theta in (0.0, 0.7, -2.0):
        rest = np.zeros(2 * n + 2)
        rest[0] = theta
        np.testing.assert_array_equal(rest @ Q, np.r_[theta, np.zeros(2 * n + 1)])
    # invertible: with y^(k) scaled by w_max^-k (Q's columns grow like w^k) it is well conditioned
    scaled = Q @ np.diag(model.modes.omega.max() ** -np.arange(2 * n + 2.0))
    assert np.linalg.cond(scaled) < 1e8  # measured 2e5
    plan = _sect4()
    t = np.linspace(0.1, 2.1, 9)
    Y = plan.derivatives(t, 2 * n + 1)
    X = plan.evaluate(t).x
    # x^T Q reproduces each derivative, relative to its own size: measured 1e-16 for y .. y''', rising to 2e-10
    # for y^(7), whose column of Q cancels terms w^7 times the state
    assert np.all(np.abs(X @ Q - Y.T) <= 1e-8 * np.max(np.abs(Y), axis=1))
    assert np.all(np.abs(np.linalg.solve(Q.T, Y).T - X) <= 1e-12 * np.max(np.abs(X), axis=0))  # measured 4e-15


# ---------------------------------------------------------------------------------------------
# eq. (11) against an independent 50-digit reference


def reference_tau(plan, t: np.ndarray, rate: bool = False) -> np.ndarray:
    """tau_d (or its rate) in 50-digit arithmetic, from scratch: the exact integer monomial coefficients of
    the rest-to-rest polynomial, exact derivatives, and the product J/prod w^2 D^2 prod(D^2 + 2 zeta w D + w^2)
    multiplied out in mpmath. Nothing of the planner's operator code is used."""
    m = plan.model.modes
    a = plan.poly.monomial()
    N = len(a) - 1
    with mp.workdps(50):
        op = [mp.mpf(1)]  # ascending powers of D
        for w, z in zip(m.omega.tolist(), m.zeta.tolist(), strict=True):
            q = [mp.mpf(w) ** 2, 2 * mp.mpf(z) * mp.mpf(w), mp.mpf(1)]
            op = [mp.fsum(op[j] * q[k - j] for j in range(len(op)) if 0 <= k - j <= 2) for k in range(len(op) + 2)]
        gain = mp.mpf(plan.model.J) / mp.fprod(mp.mpf(w) ** 2 for w in m.omega.tolist())
        T, dth = mp.mpf(plan.T), mp.mpf(plan.theta_f) - mp.mpf(plan.theta_i)

        def y(k: int, s):
            if k > N:
                return mp.mpf(0)
            c = [a[j] * math.perm(j, k) for j in range(k, N + 1)]  # exact integers, ascending in s
            return dth / T**k * mp.polyval(c[::-1], s)

        shift = 3 if rate else 2
        out = [gain * mp.fsum(ci * y(i + shift, mp.mpf(float(ti)) / T) for i, ci in enumerate(op)) for ti in t]
        return np.array([float(v) for v in out])


@pytest.mark.parametrize("n", [1, 3, 6, 10])
def test_tau_d_against_50_digit_reference(n):
    """Max error / peak torque <= 1e-9 for n_e = 1, 3, 6, 10 (minimum degree 4 n_e + 3 = 7 .. 43, the dma beam
    model, damping extended); measured <= 3e-15."""
    plan = make_plan(_model("dma", n), 2.2, math.pi, 0.0, min_degree(n))
    t = np.r_[np.linspace(0, plan.T, 81), np.random.default_rng(n).uniform(0, plan.T, 20)]
    ref = reference_tau(plan, t)
    assert np.max(np.abs(plan.tau_d(t) - ref)) <= 1e-9 * np.max(np.abs(ref))


def test_tau_d_general_motion():
    """Another start, a negative slew, another time and a higher degree: the same agreement."""
    plan = make_plan(_model(), 1.3, -1.2, 0.3, 23)
    t = np.linspace(0, plan.T, 61)
    ref = reference_tau(plan, t)
    assert np.max(np.abs(plan.tau_d(t) - ref)) <= 1e-9 * np.max(np.abs(ref))
    rate = plan.tau_rate(t)  # and the torque rate
    ref_rate = reference_tau(plan, t, rate=True)
    assert np.max(np.abs(rate - ref_rate)) <= 1e-9 * np.max(np.abs(ref_rate))


def _ends(plan) -> tuple[np.ndarray, np.ndarray]:
    t = np.array([0.0, plan.T])
    return plan.tau_d(t), plan.tau_rate(t)


def test_degree_19_torque_and_rate_vanish_at_the_ends():
    """Degree 19 with n_e = 3: y^(1..9) vanish at the ends, so tau (y^(2..8)) and its rate (y^(3..9)) do:
    exactly (each derivative of order <= 9 carries an exact power of s (1 - s) in the planner's polynomial)."""
    tau, rate = _ends(_sect4(19))
    np.testing.assert_array_equal(tau, 0.0)
    np.testing.assert_array_equal(rate, 0.0)


def test_minimum_degree_has_a_torque_step_at_the_ends():
    """Degree 15 = 4 n_e + 3: y^(8) is not zero at the ends, so tau(0), tau(T) != 0. The step is small,
    J/prod w^2 y^(8)(0) = 1.5e-9 N m, because only the highest derivative carries it; it equals the 50-digit
    reference (1e-9 relative), as does the non-zero rate."""
    plan = _sect4(15)
    tau, rate = _ends(plan)
    ref = reference_tau(plan, [0.0, plan.T])
    ref_rate = reference_tau(plan, [0.0, plan.T], rate=True)
    assert np.all(np.abs(ref) > 1e-9) and np.all(np.abs(ref_rate) > 1e-8)
    np.testing.assert_allclose(tau, ref, rtol=1e-9)
    np.testing.assert_allclose(rate, ref_rate, rtol=1e-9)


# ---------------------------------------------------------------------------------------------
# Proof that it works: simulate the modal model under tau_d


def _zoh_run(model: ModalModel, plan, rate_hz: float = 4000.0) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH of the model at rate_hz, torque sampled at mid-interval; states at t_k = k dt, k = 0..T/dt."""
    dt = 1.0 / rate_hz
    steps = round(plan.T / dt)
    assert math.isclose(steps * dt, plan.T)
    Ad, Bd = model.zoh(dt)
    tau = plan.tau_d((np.arange(steps) + 0.5) * dt)
    X = np.zeros((steps + 1, Ad.shape[0]))
    for k in range(steps):
        X[k + 1] = Ad @ X[k] + Bd * tau[k]
    return np.arange(steps + 1) * dt, X


def _ivp_run(model: ModalModel, plan, t: np.ndarray) -> np.ndarray:
    """DOP853 at rtol 1e-12. tau_d is a polynomial of degree N - 2 in t on [0, T], so its Chebyshev interpolant
    on N - 1 nodes is tau_d itself (checked to rounding) and is fast to call."""
    tau = Chebyshev.interpolate(plan.tau_d, plan.degree - 2, domain=[0, plan.T])
    probe = np.random.default_rng(0).uniform(0, plan.T, 200)
    assert np.max(np.abs(tau(probe) - plan.tau_d(probe))) <= 1e-13 * plan.peak_torque
    sol = solve_ivp(lambda _, x: model.A @ x + model.B * tau(_), (0, plan.T), np.zeros(model.A.shape[0]),
                    method="DOP853", rtol=1e-12, atol=1e-15, t_eval=t)
    assert sol.success
    return sol.y.T


MOTIONS = {"sect4": 2.2, "fast": 0.2}
"""180 deg in T s, degree 19, n_e = 3. Sect. 4's motion is so slow for these modes (31 periods of the first) that
even a plan for one mode leaves only 3e-22 of the energy: the fast one (3 periods) is the discriminating case."""


@pytest.mark.parametrize("damped", [True, False], ids=["damped", "undamped"])
@pytest.mark.parametrize("how", ["zoh-4kHz", "continuous"])
@pytest.mark.parametrize("motion", MOTIONS)
def test_arm_ends_at_rest(motion, how, damped):
    """Residual modal energy at T (its maximum after T) <= 1e-12 of its peak during the motion (measured
    <= 4e-21 ZOH, <= 3e-28 continuous); theta(T) = theta_f, theta'(T) = 0; the simulated state is the plan's."""
    model = _model(damped=damped)
    plan = make_plan(model, MOTIONS[motion], math.pi, 0.0, 19)
    if how == "zoh-4kHz":
        t, X = _zoh_run(model, plan)
    else:
        t = np.linspace(0, plan.T, 2201)
        X = _ivp_run(model, plan, t)
    E = model.modal_energy(X)
    n = model.n
    assert E[-1] <= 1e-12 * E.max()
    assert abs(X[-1, n + 1]) <= 1e-12 * np.max(np.abs(X[:, n + 1]))
    # theta(T): 1e-12 rad, except for the hold error of the ZOH on the fast motion, O((dt/T)^4) with the
    # boundary terms up to tau' gone (degree 19): measured 6e-11 rad at 4 kHz, 16 times less at 8 kHz
    tol = 1e-9 if (how, motion) == ("zoh-4kHz", "fast") else 1e-12
    assert abs(X[-1, 0] - plan.theta_f) <= tol
    P = plan.evaluate(t).x
    scale = np.max(np.abs(P), axis=0)
    if how == "continuous":
        # DOP853 controls the error relative to the whole state (theta ~ 3 rad), the smallest components are
        # ~1e-4 of it: measured <= 2e-8 of their own peaks
        assert np.all(np.max(np.abs(X - P), axis=0) <= 1e-7 * scale)
    else:
        # The held input differs from tau_d inside each step; to leading order the state error is
        # e = dt^2/24 (A x' - B tau') (expand tau about the mid-point; x' = A x + B tau). Raw mismatch is
        # ~(w dt)^2/12 of the fastest mode's peak (measured 1e-3); after removing e the remainder is
        # O((w dt)^4) (measured 2e-7; it falls 16 times at 8 kHz), tested at (w_n dt)^4 / 100 = 1.4e-6.
        dt = t[1] - t[0]
        dtau = plan.tau_rate(t)
        xdot = P @ model.A.T + np.outer(plan.tau_d(t), model.B)
        e = dt**2 / 24 * (xdot @ model.A.T - np.outer(dtau, model.B))
        wdt = model.modes.omega.max() * dt
        assert np.all(np.max(np.abs(X - P), axis=0) <= wdt**2 / 6 * scale)
        assert np.all(np.max(np.abs(X - P - e), axis=0) <= wdt**4 / 100 * scale)


@pytest.mark.parametrize("damped", [True, False], ids=["damped", "undamped"])
def test_a_wrong_plan_leaves_vibration(damped):
    """The proof can fail: on the fast motion a plan for n_e = 2 leaves 5e-9 of the peak modal energy of the
    3-mode arm, a plan for frequencies 1 % high leaves 1e-3 (thresholds 1e-10 and 1e-6)."""
    model = _model(damped=damped)
    T = MOTIONS["fast"]
    two = make_plan(_model(n=2, damped=damped), T, math.pi, 0.0, 19)
    high = make_plan(ModalModel(dataclasses.replace(model.modes, omega=1.01 * model.modes.omega)), T, math.pi,
                     0.0, 19)
    for plan, floor in ((two, 1e-10), (high, 1e-6)):
        E = model.modal_energy(_zoh_run(model, plan)[1])
        assert E[-1] > floor * E.max()


# ---------------------------------------------------------------------------------------------
# The plan object


def test_rest_outside_the_motion_and_consistent_references():
    plan = make_plan(_model(), 2.0, 1.0, -0.5, 19)
    n = plan.model.n
    before, after = plan.evaluate(np.array([-1.0, -1e-9])), plan.evaluate(np.array([2.0 + 1e-9, 5.0]))
    for p, theta in ((before, -0.5), (after, 1.0)):
        np.testing.assert_array_equal(p.tau_d, 0.0)
        np.testing.assert_array_equal(p.y_d, theta)
        np.testing.assert_allclose(p.x, np.tile(np.r_[theta, np.zeros(2 * n + 1)], (2, 1)), atol=1e-15)
        np.testing.assert_allclose(p.theta_c, theta, atol=1e-15)
        np.testing.assert_allclose(p.theta_t, theta, atol=1e-15)
        np.testing.assert_array_equal(p.dtheta_c, 0.0)
    t = np.linspace(0.2, 1.8, 9)
    p = plan.evaluate(t)
    m = plan.model.modes
    np.testing.assert_allclose(p.theta_c, p.x[:, 0] + p.x[:, 1:n + 1] @ m.dphi0, rtol=1e-14)  # eq. (6)
    np.testing.assert_allclose(p.theta_t, p.x[:, 0] + p.x[:, 1:n + 1] @ (m.phi_tip / m.arm.beam.length),
                               rtol=1e-14)
    np.testing.assert_allclose(p.tau_d, plan.tau_d(t), rtol=1e-15)
    # derivative of the joint reference: central differences, truncation h^2 theta''' / 6 ~ 1e-9 relative
    h = 1e-5
    fd = (plan.evaluate(t + h).theta_c - plan.evaluate(t - h).theta_c) / (2 * h)
    np.testing.assert_allclose(p.dtheta_c, fd, rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize(("kwargs", "param"), [
    ({"degree": 20}, "degree"), ({"degree": 13}, "degree"), ({"degree": 2.5}, "degree"),
    ({"T": 0.0}, "T"), ({"T": -1.0}, "T"), ({"T": math.nan}, "T"), ({"T": math.inf}, "T"),
    ({"theta_f": math.nan}, "theta_f"), ({"theta_f": math.inf}, "theta_f"), ({"theta_i": math.inf}, "theta_i"),
    ({"theta_f": 1e300}, "theta_f"), ({"theta_i": -1e300}, "theta_i"),
    # representable numbers, but signals beyond REPRESENTABLE = 1e150: for 1 rad in T = 1e-16 s, y_d^(9) reaches
    # max|P^(9)| / T^9 = 4.6e9 / 1e-144; 1e149 rad in 2.2 s needs y_d^(9) ~ 4e155
    ({"T": 1e-16}, "T"), ({"theta_f": 1e149}, "theta_f"),
])
def test_make_plan_refusals(kwargs, param):
    """Each refusal names the parameter (message and InputError.param) before any overflow (np.errstate turns
    numpy's warnings into errors here)."""
    args = {"model": _model(), "T": 2.2, "theta_f": math.pi, "theta_i": 0.0, "degree": 19} | kwargs
    with np.errstate(all="raise"), pytest.raises(InputError, match=f"^{param} ") as exc:
        make_plan(**args)
    assert exc.value.param == param


def test_make_plan_refuses_too_many_modes():
    with pytest.raises(InputError, match="^n_modes ") as exc:
        make_plan(_model("dma", 13), 2.2, math.pi)
    assert exc.value.param == "n_modes"


def test_extreme_but_representable_moves_plan_without_warnings():
    """T = 1e-9 s (a plan of ~1e65 N m: infeasible, not unrepresentable), T = 1e200 s (every derivative of y_d
    underflows to zero: at rest), a slew of 1e100 rad in 2.2 s: finite numbers, no overflow on the way."""
    model = _model()
    with np.errstate(all="raise", under="ignore"):
        for T, theta_f in ((1e-9, math.pi), (1e200, math.pi), (2.2, 1e100)):
            plan = make_plan(model, T, theta_f, 0.0, 19)
            samples = plan.evaluate(np.linspace(0, T, 101))
            assert np.all(np.isfinite(samples.x)) and np.all(np.isfinite(samples.tau_d))
            assert math.isfinite(plan.peak_torque)


def test_feasible_time_is_feasible_and_close():
    """feasible_time(plan, limit): the move at that T fits the limit, and at a fifth of it does not (measured:
    the shortest T that fits, by compare.min_time, is 2.0 to 3.7 times shorter)."""
    model = _model()
    for T, limit in ((2.2, 0.5), (1e-6, 1.0), (0.3, 100.0)):
        Tf = feasible_time(make_plan(model, T, math.pi, 0.0, 19), limit)
        assert make_plan(model, Tf, math.pi, 0.0, 19).peak_torque <= limit
        assert make_plan(model, Tf / 5, math.pi, 0.0, 19).peak_torque > limit
    assert feasible_time(make_plan(model, 2.2, 0.0, 0.0, 19), 1.0) == 2.2  # no slew, no torque


# ---------------------------------------------------------------------------------------------
# The paper's Sect. 4 plan


def test_sect4_plan_numbers():
    """dma-identified, n_e = 3, 180 deg in 2.2 s, degree 19: peak |tau_d| = 0.9099 N m (true maximum by a bounded
    search, 0.90985227; our README number, 4 digits), zero torque and torque rate at both ends (above).
    The paper prints no peak value; its Fig. 4 shows ~0.9 N m plus the friction compensation."""
    plan = _sect4()
    t = np.linspace(0, plan.T, 2001)
    k = int(np.argmax(np.abs(plan.tau_d(t))))
    best = minimize_scalar(lambda x: -abs(plan.tau_d(x)[0]), bounds=(t[k - 1], t[k + 1]), method="bounded",
                           options={"xatol": 1e-10})
    peak = -best.fun
    assert abs(peak - 0.9099) < 5e-5
    assert abs(plan.peak_torque - peak) <= 1e-7 * peak  # 20001 samples: (dt/2)^2 tau''/2 ~ 3e-8 relative
    assert abs(float(reference_tau(plan, [best.x])[0]) - peak) <= 1e-12
    tau, rate = _ends(plan)
    assert np.all(tau == 0.0) and np.all(rate == 0.0)


def test_x_star():
    """One mode: theta(x*) is the design output, phi_1(x*)/x* = c_1 of eq. (9) at zeta = 0 (`undamped_c`), 1e-9.
    A heavy tip (the arm of issue 10) keeps 1/J + phi'(0) phi(x)/x > 0 along the link: no x*, None."""
    model = _model("dma", 1, damped=False)
    xs = x_star(model)
    assert 0 < xs < model.modes.arm.beam.length
    assert model.modes.shape(xs)[0, 0] / xs == pytest.approx(undamped_c(model)[0], rel=1e-9)
    heavy = dataclasses.replace(preset("dma"), beam=Beam(0.32, 30.4, 1.58), J0=0.0127, payload=Payload(0.564, 0.00569))
    assert x_star(ModalModel(compute_modes(heavy, 1))) is None
