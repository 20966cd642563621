"""Bench realism (issue 12, item 6): a computation delay of one tick, the tip accelerometer without the modal
truncation's instantaneous feedthrough, and the damping of the first closed-loop mode next to the metrics."""

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from flexsym.bench.controllers import OpenLoop
from flexsym.bench.effects import parse_effect, setting
from flexsym.bench.experiment import paper_plan, simulate_plan
from flexsym.bench.laws import make_controller
from flexsym.bench.plant import Bench, simulate
from flexsym.cli import main
from flexsym.errors import InputError
from flexsym.files.armfile import preset
from flexsym.files.record import read_record
from flexsym.model.arm import Joint, Payload
from flexsym.model.modal import ModalModel
from flexsym.model.modes import compute_modes

ARM = preset("dma")
LATE = (setting("computation_delay", {"ticks": 1}, "test"),)  # the controller's computation takes a tick


# --- 1. computation delay ------------------------------------------------------------------------------------

def test_a_delayed_open_loop_run_is_the_undelayed_run_of_the_shifted_torque() -> None:
    # With friction and stick-slip on: the delayed bench applies at tick k what was computed at k - 1 (zero at
    # k = 0), so it must be, bit for bit, the plain bench driven by the sequence shifted by one tick.
    rng = np.random.default_rng(1)
    u = np.repeat(rng.uniform(-0.3, 0.3, 40), 100)
    delayed = simulate(Bench(ARM, effects=LATE), OpenLoop(u), 1.0)
    shifted = simulate(Bench(ARM), OpenLoop(np.r_[0.0, u[:-1]]), 1.0)
    assert delayed.events > 0  # the joint stops and starts: the slow path is exercised too
    assert np.array_equal(delayed.tau, shifted.tau) and np.array_equal(delayed.x, shifted.x)
    assert np.array_equal(delayed.tip_acc, shifted.tip_acc)


def test_the_delayed_record_holds_the_applied_torque(tmp_path) -> None:
    # Under the joint PD: tau[k] of the record is what acted over [t_k, t_k+1): the torque the controller computed
    # from the reading at t_(k-1). Replaying the recorded readings through a fresh controller gives it.
    plan = paper_plan(ARM, T=1.0)
    s = simulate_plan(ARM, plan, "ff+fc+pd", torque_max=5.0, delay_ticks=1)
    run = s.run
    c = make_controller("ff+fc+pd", plan, ARM, torque_max=5.0)
    c.reset()
    computed = np.array([c.step(k, k / 4000, th) for k, th in enumerate(run.theta_c)])
    assert run.tau[0] == 0.0
    assert np.array_equal(run.tau[1:], computed[:-1])
    undelayed = simulate_plan(ARM, plan, "ff+fc+pd", torque_max=5.0)
    assert not np.array_equal(undelayed.run.tau, run.tau)
    record = run.write(tmp_path / "delayed.csv")
    assert record.metadata["plant"]["delay_ticks"] == 1
    assert "delay_ticks" not in undelayed.run.to_record().metadata["plant"]  # the default record is unchanged


def test_delay_refusals(capsys, tmp_path) -> None:
    for bad, why in ((2, "ticks=2 is outside"), (-1, "ticks=-1 is outside"), (True, "is not a finite number"),
                     (0.5, "ticks=0.5 must be 0 or 1")):
        with pytest.raises(InputError, match=why):
            Bench(ARM, effects=(setting("computation_delay", {"ticks": bad}, "test"),))
    with pytest.raises(InputError, match="at most 1 is modelled"):
        Bench(ARM, effects=LATE + LATE)
    out = tmp_path / "r.csv"
    for bad in ("2", "x"):
        assert main(["simulate", "--delay-ticks", bad, "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert "--delay-ticks" in err and "Traceback" not in err and err.count("\n") == 1
    assert not out.exists()
    assert main(["simulate", "--delay-ticks", "1", "--time", "1.2", "--torque-max", "5", "--out", str(out),
                 "--json"]) == 0
    json.loads(capsys.readouterr().out)
    assert read_record(out).metadata["plant"]["delay_ticks"] == 1


# --- 3. damping of the first mode of the loop ------------------------------------------------------------------

def _first_pair_by_hand(bench: Bench, kp: float, kd: float) -> complex:
    """The modal equations J theta'' = tau, delta_i'' + 2 zeta_i w_i delta_i' + w_i^2 delta_i = phi_i'(0) tau with
    tau = -kp theta_c - (kd + Fv) theta_c', theta_c = theta + sum phi_i'(0) delta_i, written out as a companion
    matrix from the modes' numbers (not from ModalModel.A or python-control); its lowest oscillatory eigenvalue."""
    m = bench.model.modes
    fv = bench.joint_friction.Fv
    b = np.r_[1.0 / m.J, m.dphi0]  # input gains of (theta, delta)
    c = np.r_[1.0, m.dphi0]  # theta_c = c . q
    K = np.diag(np.r_[0.0, m.omega**2]) + kp * np.outer(b, c)
    C = np.diag(np.r_[0.0, 2 * m.zeta * m.omega]) + (kd + fv) * np.outer(b, c)
    n = len(b)
    companion = np.block([[np.zeros((n, n)), np.eye(n)], [-K, -C]])
    lam = np.linalg.eigvals(companion)
    return min((z for z in lam if z.imag > 0), key=abs)


@pytest.mark.parametrize(("controller", "closed"), [("ff+fc+pd", True), ("rigid_pd", True), ("ff+fc", False)])
def test_first_mode_damping_against_the_modal_equations_closed_by_hand(controller, closed) -> None:
    plan = paper_plan(ARM)
    s = simulate_plan(ARM, plan, controller, torque_max=1.2, plant_modes=8)
    fm = s.metrics.first_mode
    law = s.controller.law
    z = _first_pair_by_hand(s.run.bench, law.kp, law.kd)
    # two eigenvalue computations of the same 18 x 18 matrix in different forms: rounding only (1e-9 relative)
    assert fm.damping_ratio == pytest.approx(-z.real / abs(z), rel=1e-9)
    assert fm.frequency_hz == pytest.approx(abs(z) / (2 * math.pi), rel=1e-9)
    assert fm.loop.startswith("closed loop" if closed else "open loop (feedforward only)")
    if closed:  # the hub on the PD spring with the first link mode (robust.py's 2.57 Hz)
        assert 2.4 < fm.frequency_hz < 2.7
    else:  # the first mode of the free arm (14.2 Hz pinned), damped by the joint's viscous friction
        assert 14.0 < fm.frequency_hz < 14.5


def test_first_mode_in_the_cli_metrics(capsys) -> None:
    assert main(["simulate", "--time", "1.2", "--torque-max", "5", "--json"]) == 0
    fm = json.loads(capsys.readouterr().out)["first_mode"]
    assert set(fm) == {"damping_ratio", "frequency_hz", "loop"} and 0 < fm["damping_ratio"] < 1
    assert main(["simulate", "--time", "1.2", "--torque-max", "5", "--controller", "ff"]) == 0
    text = capsys.readouterr().out
    assert "first_mode:" in text and "open loop (feedforward only)" in text


# --- 2. the tip accelerometer without the truncation's feedthrough ----------------------------------------------

def _model(n: int) -> ModalModel:
    return ModalModel(compute_modes(ARM, n))


def test_the_truncated_feedthrough_and_its_continuum_limit() -> None:
    # theta_t'' of the n-mode model jumps at a torque step by D_n = 1/J + sum_i phi_i(l)/l phi_i'(0) per N m
    # (what the bench's accelerometer did before): measured -11.63, +1.667, +0.268, +0.0671 with 3, 8, 20, 40 modes.
    d = {n: _model(n).output("tip_acc")[1] for n in (3, 8, 20, 40, 80)}
    assert [round(d[n], 2) for n in (3, 8, 20)] == [-11.63, 1.67, 0.27]
    # the partial sums fall as 1/n^2 (n^2 D_n = 107.2, 107.3, 107.3 at 20, 40, 80 modes: constant to 0.2 %), so
    # their limit, the continuum's instantaneous response of the tip to a hub torque, is zero
    scaled = [n * n * d[n] for n in (20, 40, 80)]
    assert max(scaled) - min(scaled) < 0.005 * scaled[0]
    for n in (3, 8, 20, 40):  # the bench's accelerometer: that limit, at any number of modes
        assert _model(n).tip_accelerometer()[1] == 0.0


@pytest.mark.parametrize("n", [3, 8, 40])
def test_the_accelerometer_keeps_the_response_at_rest(n) -> None:
    # A constant torque with the modes at their static deflection delta_i = phi_i'(0) tau / w_i^2 (the rigid
    # acceleration tau / J and nothing else at the tip): the accelerometer reads tau / J, as theta_t'' does.
    m = _model(n)
    C, D = m.tip_accelerometer()
    x = np.zeros(2 * n + 2)
    x[1 : n + 1] = m.modes.dphi0 / m.modes.omega**2
    assert C @ x + D == pytest.approx(1.0 / m.J, rel=1e-12)
    Ct, Dt = m.output("tip_acc")
    assert Ct @ x + Dt == pytest.approx(1.0 / m.J, rel=1e-12)


@pytest.fixture(scope="module")
def step_responses() -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """tip_acc of the bench (no friction, ideal sensors) over 50 ms after a 1 N m step, with 8, 16, 40 and 80
    modes: the accelerometer, and theta_t'' of the same states with the truncated feedthrough (before)."""
    out = {}
    for n in (8, 16, 40, 80):
        run = simulate(Bench(ARM, n, friction=False, encoder=False, noise=None), OpenLoop(np.ones(200)), 0.05)
        C, D = run.bench.model.output("tip_acc")
        out[n] = run.tip_acc, run.x @ C + D * np.r_[0.0, np.ones(len(run.t) - 1)]
    return out


def test_the_accelerometer_step_response_converges_with_the_modes(step_responses) -> None:
    # The truncated modes i > n are what an n-mode bench misses; their amplitudes at the tip fall as 1/i^2, so the
    # RMS of what is missed falls at least as n^-1.5 (faster, since the higher modes also die out sooner). Measured
    # against 80 modes: 1.76, 0.33, 0.026 rad/s^2 per N m with 8, 16, 40 modes (theta_t'' with its feedthrough:
    # 1.63, 0.31, 0.025). The bound asked for is the n^-1.5 rate from the 8-mode difference.
    ref = step_responses[80][0]
    rms = {n: float(np.sqrt(np.mean((step_responses[n][0] - ref) ** 2))) for n in (8, 16, 40)}
    assert rms[16] <= rms[8] * (8 / 16) ** 1.5 and rms[40] <= rms[8] * (8 / 40) ** 1.5
    assert rms[40] < 0.05  # and what is left at 40 modes is the sensor's noise level (0.05 rad/s^2)
    # in the first millisecond the bench no longer shows the jump: the 8-mode readings are closer to the
    # 80-mode ones than theta_t'' with the feedthrough is (RMS over 4 samples: 0.61 against 1.42)
    early = slice(0, 4)
    new = np.sqrt(np.mean((step_responses[8][0][early] - ref[early]) ** 2))
    old = np.sqrt(np.mean((step_responses[8][1][early] - step_responses[80][1][early]) ** 2))
    assert new < 0.5 * old


# --- 2b. the strain gauges with the truncated modes' static curvature ------------------------------------------

@pytest.mark.parametrize("arm", [ARM, replace(ARM, payload=Payload(0.1, 2e-4)),
                                 replace(ARM, joint=Joint(50.0, 0.5 * ARM.J0, 0.5))], ids=["dma", "payload", "joint"])
def test_the_static_curvature_is_the_sum_over_all_modes(arm) -> None:
    # the closed form (the link turning rigidly at tau/J, bent by its inertia outboard of x) against the modal
    # series sum_i phi_i''(x) phi_i'(0)/w_i^2 with 120 modes: they agree to 1.5e-7 of 0.16 1/(N m^2)
    m = ModalModel(compute_modes(arm, 120))
    x = np.array([0.0, 0.05, 0.3, 0.6])
    series = m.modes.shape(x, 2).T @ (m.modes.dphi0 / m.modes.omega**2)
    assert np.allclose(m.static_curvature(x), series, rtol=0, atol=1e-6 * abs(series[0]))


@pytest.mark.parametrize("n", [3, 8, 40])
def test_the_gauges_read_the_continuums_static_curvature(n) -> None:
    # the modes at their static deflection under 1 N m: the gauges read the continuum's bending (every mode's
    # share), the plain curvature rows only the kept modes' (2.3e-4 1/m less at 0.05 m with 8 modes)
    m = _model(n)
    x = np.zeros(2 * n + 2)
    x[1 : n + 1] = m.modes.dphi0 / m.modes.omega**2
    gauges = np.array([0.05, 0.3, 0.6])
    assert np.allclose(m.strain_gauges(gauges) @ x, m.static_curvature(gauges), rtol=1e-12, atol=0)
    missing = m.static_curvature(gauges) - m.curvature(gauges) @ x
    assert abs(missing[0]) == pytest.approx({3: 6.2e-4, 8: 2.34e-4, 40: 4.4e-7}[n], rel=0.1)


@pytest.mark.parametrize("moved", ["modal_frequency:mode=1,factor=0.97", "modal_frequency:mode=2,factor=1.05"])
def test_the_gauges_static_bending_follows_a_kept_mode_moved(moved) -> None:
    # a kept mode's frequency moved (the second bench moves it by its stiffness matrix, K + (f^2 - 1) w^2 M phi
    # phi' M): the link's static bending changes by that mode's share, phi''(x) phi'(0) (1/w'^2 - 1/w^2); the
    # truncated modes are the beam's and do not make up for it. The reference is the modal series over 120 modes
    # with the same mode moved (1.5e-7 of the series from the closed form, the test above)
    effect = parse_effect(moved)
    m8 = ModalModel(effect.build(compute_modes(ARM, 8)))
    ref = effect.build(compute_modes(ARM, 120))
    gauges = np.array([0.05, 0.3, 0.6])
    series = ref.shape(gauges, 2).T @ (ref.dphi0 / ref.omega**2)
    x = np.zeros(2 * 8 + 2)
    x[1:9] = m8.modes.dphi0 / m8.modes.omega**2
    assert np.allclose(m8.strain_gauges(gauges) @ x, series, rtol=0, atol=1e-6 * abs(series[0]))
    # and the change is material: mode 1 moved 3 % bends the link near the hub by 2.7 % more
    base = ModalModel(compute_modes(ARM, 8)).static_curvature(gauges)
    assert abs(series[0] / base[0] - 1) > (0.02 if "mode=1" in moved else 0.0)


def test_the_gauge_step_response_converges_with_the_modes() -> None:
    # 50 ms after a 1 N m step, the gauge at 0.05 m of the 8-mode bench against an 80-mode one: the static part of
    # modes 9..80 closes most of the gap that the plain 8-mode curvature leaves (RMS 1.0e-4 against 2.4e-4 1/m)
    runs = {n: simulate(Bench(ARM, n, friction=False, encoder=False, noise=None), OpenLoop(np.ones(200)), 0.05)
            for n in (8, 80)}
    ref = runs[80].kappa[:, 0]
    new = np.sqrt(np.mean((runs[8].kappa[:, 0] - ref) ** 2))
    plain = runs[8].x @ runs[8].bench.model.curvature(np.array([runs[8].bench.kappa_positions_m[0]]))[0]
    old = np.sqrt(np.mean((plain - ref) ** 2))
    assert new < 0.5 * old, (new, old)
