"""Tests for flexsym.planning.ocp: the minimum-peak-torque LP (bang-coast-bang) and the minimum-norm OCP against the
closed-form polynomial plan.

Independent references: rest-to-rest is checked by simulations written here (a ZOH loop for the LP; for the
minimum-norm torque, which is polynomial within a step, an exact polynomial-hold discretisation built from A and
B alone), the LP optimum against the shared measurement of notes-casadi.md (a different formulation), and
against feasible points built here (the sampled polynomial plan, a corrected rigid bang-bang).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

from flexsym.errors import InputError
from flexsym.files.armfile import preset
from flexsym.model.modal import ModalModel
from flexsym.model.modes import compute_modes
from flexsym.planning import ocp
from flexsym.planning.plan import make_plan

T_PAPER, ANGLE_PAPER = 2.2, math.pi
# the LP's equalities hold to round-off at a vertex (1e-12 measured); 1e-8 is the issue's bound
REST_TOL = 1e-8


@pytest.fixture(scope="module")
def models() -> dict[int, ModalModel]:
    arm = preset("dma-identified")
    return {n: ModalModel(compute_modes(arm.with_modes(n))) for n in (1, 3)}


@pytest.fixture(scope="module")
def paper_lp(models) -> ocp.PeakTorqueResult:
    return ocp.min_peak_torque(models[3], T_PAPER, ANGLE_PAPER, rate_hz=1000)


def zoh_final_error(model: ModalModel, result: ocp.PeakTorqueResult) -> float:
    """Final state error of the torque samples, simulated here with the model's own ZOH at the OCP rate."""
    Ad, Bd = model.zoh(result.profile.dt)
    x = np.zeros(2 * model.n + 2)
    x[0] = result.profile.theta_i
    traj = [x]
    for u in result.torque:
        x = Ad @ x + Bd * u
        traj.append(x)
    xf = np.zeros_like(x)
    xf[0] = result.profile.theta_f
    return ocp.final_state_error(np.array(traj), xf)


# ------------------------------------------------------------------------- minimum peak torque


VARIANTS = {
    "bang-bang": {},
    "smooth phases": {"smooth": 0.22},
    "smooth + coast": {"smooth": 0.22, "coast": 0.3},
    "rate limit": {"rate_limit": 5.0},
    "phases + rate limit": {"smooth": 0.1, "rate_limit": 5.0},
}


@pytest.mark.parametrize("name", VARIANTS)
def test_lp_is_rest_to_rest_in_the_nominal_model(models, name: str) -> None:
    r = ocp.min_peak_torque(models[3], T_PAPER, ANGLE_PAPER, rate_hz=1000, **VARIANTS[name])
    assert r.status == "Optimal"
    assert zoh_final_error(models[3], r) <= REST_TOL
    assert r.final_state_error <= REST_TOL
    assert r.peak == pytest.approx(np.max(np.abs(r.torque)), rel=1e-15)


def test_lp_matches_the_shared_measurement(paper_lp) -> None:
    # notes-casadi.md: 0.19334 N m from the epigraph and multiple-shooting forms, given to 5 decimals
    assert paper_lp.peak == pytest.approx(0.19334, abs=1e-5)
    assert paper_lp.rigid_bound == 4 * preset("dma-identified").J * math.pi / T_PAPER**2


def test_rate_limit_matches_the_shared_measurement_and_holds(models) -> None:
    r = ocp.min_peak_torque(models[3], T_PAPER, ANGLE_PAPER, rate_hz=1000, rate_limit=5.0)
    assert r.peak == pytest.approx(0.2002, abs=5e-5)  # notes-casadi.md, to 4 decimals
    rate = np.abs(np.diff(np.concatenate([[0.0], r.torque, [0.0]]))) / r.profile.dt
    assert rate.max() <= 5.0 * (1 + 1e-9)  # a hard LP constraint: only the solver's round-off on top


def test_phases_have_the_shape_asked_for(models) -> None:
    smooth, coast = 0.22, 0.3
    r = ocp.min_peak_torque(models[3], T_PAPER, ANGLE_PAPER, rate_hz=1000, smooth=smooth, coast=coast)
    tm = (np.arange(r.torque.size) + 0.5) * r.profile.dt
    u, mid = r.torque, T_PAPER / 2
    assert np.all(u[np.abs(tm - mid) < coast / 2] == 0.0)
    levels = []
    for bang in ((tm > smooth) & (tm < mid - coast / 2 - smooth / 2),
                 (tm > mid + coast / 2 + smooth / 2) & (tm < T_PAPER - smooth)):
        assert np.ptp(u[bang]) <= 1e-12 * r.peak  # a bang is one level
        levels.append(abs(u[bang][0]))
    assert max(levels) == pytest.approx(r.peak, rel=1e-9)  # one bang sits at the peak (damping tilts the other)
    # C1 joins, zero with zero slope at the ends: the first sample (dt/2 into a degree-9 phase of 0.22 s) is
    # 36 (dt/2 / smooth)^2 = 2e-4 times a Bernstein coefficient of order one; no step between samples is a jump
    assert abs(u[0]) < 1e-2 * r.peak and abs(u[-1]) < 1e-2 * r.peak
    # measured 0.042; a jump would not fit (the free-sample LP notches reach the full peak in one step)
    assert np.max(np.abs(np.diff(u))) < 0.1 * r.peak
    # smoother shapes cost peak torque: the free-sample LP optimum is the floor
    plain = ocp.min_peak_torque(models[3], T_PAPER, ANGLE_PAPER, rate_hz=1000)
    assert r.peak > plain.peak


MOVES = [(1, 2.2, math.pi), (3, 2.2, math.pi), (1, 0.8, -math.pi / 3), (3, 1.2, math.pi / 2), (3, 0.6, 0.3)]


@pytest.mark.parametrize(("n", "T", "angle"), MOVES)
def test_lp_peak_between_rigid_bound_and_feasible_points(models, n: int, T: float, angle: float) -> None:
    model = models[n]
    r = ocp.min_peak_torque(model, T, angle, theta_i=0.1, rate_hz=1000)
    # below: any rest-to-rest torque, piecewise constant or not, moves the rigid body; round-off only
    assert r.peak >= r.rigid_bound * (1 - 1e-9)
    N, dt = ocp.grid(T, 1000)
    G = ocp.condensed(*model.zoh(dt), N)
    b = np.zeros(2 * model.n + 2)
    b[0] = angle

    def feasible(u: np.ndarray) -> np.ndarray:
        """u plus the least-norm correction that makes it exactly rest-to-rest in the ZOH model."""
        return u + np.linalg.lstsq(G, b - G @ u, rcond=None)[0]

    # above: the polynomial plans sampled at step midpoints miss rest only by O(dt^2); corrected, they are
    # feasible points of the LP, so the optimum cannot exceed them (nor, the correction being tiny, the plan)
    tm = (np.arange(N) + 0.5) * dt
    for degree in (None, 19):
        plan = make_plan(model, T, 0.1 + angle, 0.1, degree)
        u = feasible(plan.tau_d(tm))
        assert np.max(np.abs(u)) == pytest.approx(plan.peak_torque, rel=1e-3)
        assert r.peak <= np.max(np.abs(u)) * (1 + 1e-9)
    # a much sharper feasible point: the rigid bang-bang, corrected for the modes
    bang = feasible(np.where(tm < T / 2, 1.0, -1.0) * math.copysign(r.rigid_bound, angle))
    assert r.peak <= np.max(np.abs(bang)) * (1 + 1e-9)


def test_bang_coast_bang_peak_reduction_on_the_paper_move(models, paper_lp) -> None:
    poly19 = make_plan(models[3], T_PAPER, ANGLE_PAPER, degree=19).peak_torque
    bcb = ocp.bang_coast_bang(models[3], T_PAPER, ANGLE_PAPER, rate_hz=1000)
    reduction_bcb, reduction_lp = 1 - bcb.peak / poly19, 1 - paper_lp.peak / poly19
    print(f"degree 19: {poly19:.5f} N m; bang-coast-bang {bcb.peak:.5f} N m ({100 * reduction_bcb:.1f} %), "
          f"bang-bang LP {paper_lp.peak:.5f} N m ({100 * reduction_lp:.1f} %)")
    # measured 76.7 % and 78.7 %; the paper reports "about 70 %" for its (unpublished) interpolating phases
    assert 0.70 < reduction_bcb < reduction_lp < 0.80
    assert bcb.final_state_error <= REST_TOL


def test_infeasible_rate_limit_is_a_clear_error(models) -> None:
    # |tau| <= r min(t, T - t) bounds what a rate r can do; r = 0.1 N m/s cannot move J = 0.074 kg m^2 by pi in 2.2 s
    with pytest.raises(ocp.InfeasibleError) as exc:
        ocp.min_peak_torque(models[3], T_PAPER, ANGLE_PAPER, rate_hz=500, rate_limit=0.1)
    assert exc.value.status == "Infeasible"
    msg = str(exc.value)
    assert msg.startswith("rate_limit: ") and "\n" not in msg and "Infeasible" in msg
    assert isinstance(exc.value, InputError)  # the CLI reports it as one line, exit status 2


def test_torque_limit_below_the_optimum_is_infeasible(models, paper_lp) -> None:
    with pytest.raises(ocp.InfeasibleError, match=r"^torque_max: .*HiGHS: Infeasible"):
        ocp.min_peak_torque(models[3], T_PAPER, ANGLE_PAPER, rate_hz=1000, torque_max=0.99 * paper_lp.peak)
    ok = ocp.min_peak_torque(models[3], T_PAPER, ANGLE_PAPER, rate_hz=1000, torque_max=1.01 * paper_lp.peak)
    assert ok.peak == pytest.approx(paper_lp.peak, rel=1e-9)


@pytest.mark.parametrize(("kwargs", "culprit"), [
    ({"rate_hz": 0.0}, "rate_hz"), ({"rate_hz": 2.0}, "rate_hz: 4 free"), ({"smooth": 0.8}, "smooth/coast"),
    ({"coast": -1.0}, "coast"), ({"rate_limit": 0.0}, "rate_limit"), ({"torque_max": math.inf}, "torque_max"),
    ({"smooth": 0.002}, "smooth"), ({"smooth": 0.2, "phase_degree": 2}, "phase_degree"),
    ({"smooth": 0.2, "phase_degree": 3}, "rate_hz/smooth/phase_degree"),
    ({"theta_f": 0.0}, "theta_f"), ({"T": -1.0}, "T "),
])
def test_bad_requests_are_refused(models, kwargs: dict, culprit: str) -> None:
    args = {"T": T_PAPER, "theta_f": ANGLE_PAPER} | kwargs
    with pytest.raises(InputError, match=rf"^{culprit}"):
        ocp.min_peak_torque(models[3], args.pop("T"), args.pop("theta_f"), **args)


# ------------------------------------------------------------------------- the profile for a PD loop


def test_profile_between_grid_points_is_the_exact_motion(models) -> None:
    model = models[3]
    r = ocp.bang_coast_bang(model, T_PAPER, ANGLE_PAPER, rate_hz=1000)
    p = r.profile
    t4 = np.arange(4 * r.torque.size + 1) / 4 * p.dt  # a 4 kHz loop on the 1 kHz profile
    fine = ocp.simulate(*model.zoh(p.dt / 4), ocp.rest_state(model, 0.0), np.repeat(r.torque, 4))
    s = p.evaluate(t4)
    assert np.max(np.abs(s.x - fine)) <= 1e-12 * np.max(np.abs(fine))  # both exact: round-off apart
    Cc, _ = model.output("theta_c")
    assert np.allclose(s.theta_c[::4], p.theta_c, rtol=0, atol=1e-13)
    assert np.allclose(s.dtheta_c, fine @ model.velocity(Cc), rtol=0, atol=1e-12)
    assert np.array_equal(s.tau_d[:-1], np.repeat(r.torque, 4))
    outside = p.evaluate(np.array([-0.1, T_PAPER + 0.1]))
    assert outside.tau_d.tolist() == [0.0, 0.0]
    assert outside.theta_c.tolist() == [0.0, ANGLE_PAPER] and outside.dtheta_c.tolist() == [0.0, 0.0]


# ------------------------------------------------------------------------- minimum norm vs the polynomial


def polynomial_hold_final_error(res: ocp.MinNormResult) -> float:
    """Exact simulation of the model under the OCP torque, polynomial on each step, from A and B only.

    On step j the torque is tau(t_j + s) = sum_p tau^(p)(t_j+) s^p / p!; the input generator w' = shift(w),
    tau = w_0, appended to (A, B) and exponentiated once gives the exact step map. Nothing of the chain-to-
    state operator of eq. (10) enters.
    """
    model, c = res.plan.model, res.plan.tau_coefficients
    k, N, dt = res.k, res.v.size, res.dt
    scale = (res.plan.theta_f - res.plan.theta_i) / res.plan.T ** np.arange(k + 1)
    Y = np.hstack([res.z[:-1], res.v[:, None]]) * scale  # y^(0..k)(t_j+) per step, SI
    Y = np.hstack([Y, np.zeros((N, c.size))])  # y^(q) = 0 for q > k within a step
    orders = k - 1  # tau = sum_(m >= 2) c_m y^(m) is a polynomial of degree k - 2 on each step
    W = np.array([Y[:, p: p + c.size] @ c for p in range(orders)]).T  # tau^(p)(t_j+)
    m = 2 * model.n + 2
    M = np.zeros((m + orders, m + orders))
    M[:m, :m] = model.A
    M[:m, m] = model.B
    M[m:-1, m + 1:] = np.eye(orders - 1)
    E = scipy.linalg.expm(M * dt)
    x = ocp.rest_state(model, res.plan.theta_i)
    traj = [x]
    for j in range(N):
        x = E[:m, :m] @ x + E[:m, m:] @ W[j]
        traj.append(x)
    return ocp.final_state_error(np.array(traj), ocp.rest_state(model, res.plan.theta_f))


@pytest.mark.parametrize("n", [1, 3])
@pytest.mark.parametrize("k_kind", ["minimum", "degree 19"])
def test_min_norm_reproduces_the_polynomial_plan(models, n: int, k_kind: str) -> None:
    k = 2 * n + 2 if k_kind == "minimum" else 10
    rates = (250, 500, 1000)
    errors = []
    for rate in rates:
        res = ocp.min_norm(models[n], T_PAPER, ANGLE_PAPER, k=k, rate_hz=rate)
        assert res.plan.degree == 2 * k - 1
        errors.append(res.torque_error())
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    print(f"n_e = {n}, k = {k}: torque error / peak {errors}, observed orders {orders}")
    # measured: order 1.0 for n_e = 1, k = 4 (the jump of y^(4) at each step shows in tau), 2.0 otherwise;
    # 0.9 leaves room for the pre-asymptotic first halving, not for a method that stops converging
    assert np.all(orders >= 0.9)
    assert errors[-1] < 1e-3  # at 1 kHz: measured 4e-6 to 8e-6


@pytest.mark.parametrize(("n", "k"), [(1, 4), (3, 8), (3, 10)])
def test_min_norm_is_rest_to_rest_in_the_nominal_model(models, n: int, k: int) -> None:
    res = ocp.min_norm(models[n], T_PAPER, ANGLE_PAPER, theta_i=-0.2, k=k, rate_hz=1000)
    assert polynomial_hold_final_error(res) <= REST_TOL
    assert res.final_state_error <= REST_TOL


def test_min_norm_refuses_k_below_the_relative_degree(models) -> None:
    with pytest.raises(InputError, match=r"^k must be an integer >= 2 n_e \+ 2 = 8"):
        ocp.min_norm(models[3], T_PAPER, ANGLE_PAPER, k=7)
    with pytest.raises(InputError, match=r"^rate_hz"):
        ocp.min_norm(models[3], T_PAPER, ANGLE_PAPER, k=10, rate_hz=3.0)
