"""Identification (issue 5): experiment designs, H1/coherence, the modal fit of eqs. (3)-(6), friction
regression, the identified arm file, and the loop closed through the planner and the simulated plant.

The main records are simulated on the `dma` bench as the issue asks: 8-mode plant, joint friction with
stick-slip, encoder quantisation (16000 counts/rev) and sensor noise. The sweep is the default one of
`flexsym experiment sweep` (1-120 Hz, 30 s, 0.15 N m on a 5 rad/s bias speed): the plant runs it in
about 1 s, so no shortened sweep is needed here.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy import signal

from flexsym.bench.experiment import experiment, paper_plan
from flexsym.bench.plant import Bench, simulate
from flexsym.errors import InputError
from flexsym.files.armfile import arm_from_toml, arm_to_toml, preset
from flexsym.files.record import FORMAT, Record, read_record
from flexsym.model.arm import ModesSpec
from flexsym.model.modal import ModalModel
from flexsym.model.modes import compute_modes
from flexsym.planning.plan import make_plan
from flexsym.studies.identify import identified_arm, identify_friction, identify_modes, with_friction
from flexsym.studies.identify.experiments import (
    LADDER_GAINS,
    FrictionLadder,
    JointLoop,
    LoopGains,
    SweepDesign,
    run_profile,
    sweep_gains,
)
from flexsym.studies.identify.frf import Frf, estimate_frf, segment_length
from flexsym.studies.identify.modal_fit import Peak, fit_modes

FS = 4000.0


def _record(columns: dict, **metadata) -> Record:
    return Record({"format": FORMAT, "sample_rate_hz": FS, **metadata}, columns)


# ---------------------------------------------------------------------------------------------
# shared simulated experiments (module scope: each is simulated once)


@pytest.fixture(scope="module")
def arm():
    return preset("dma")


@pytest.fixture(scope="module")
def bench(arm):
    return Bench(arm)  # 8 modes, friction with stick-slip, encoder, noise


@pytest.fixture(scope="module")
def sweep_record(arm, bench):
    design = SweepDesign()
    return run_profile(bench, design.profile(arm), sweep_gains(design), seed=1).to_record()


@pytest.fixture(scope="module")
def truth(bench, arm):
    """The plant's modal data, and the damping its FRF shows with the joint's viscous friction
    (eigenvalues of A - Fv B C_v: an independent reference for the generic-residue fits)."""
    model = bench.model
    C, _ = model.output("theta_c")
    ev = np.linalg.eigvals(model.A - arm.friction.Fv * np.outer(model.B, model.velocity(C)))
    ev = ev[ev.imag > 1.0]
    ev = ev[np.argsort(ev.imag)]
    return {"f": model.modes.frequencies_hz, "dphi0": model.modes.dphi0, "zeta": model.modes.zeta,
            "f_loaded": np.abs(ev) / (2 * np.pi), "zeta_loaded": -ev.real / np.abs(ev), "J": model.J}


@pytest.fixture(scope="module")
def theta_c_fit(sweep_record, arm):
    return identify_modes(sweep_record, "theta_c", 3, fv=arm.friction.Fv)


# ---------------------------------------------------------------------------------------------
# experiment designs (pure functions)


def test_sweep_is_a_constant_amplitude_linear_chirp() -> None:
    d = SweepDesign(f0=2.0, f1=50.0, duration=10.0, amplitude=0.2)
    t = np.arange(0, 10.0, 1 / FS)
    tau = d.sweep(t)
    assert tau[0] == 0.0  # zero phase: no torque step at the start
    assert np.max(np.abs(tau)) <= 0.2 + 1e-15
    assert np.max(np.abs(tau[t < 9.5])) == pytest.approx(0.2, rel=1e-3)
    assert np.all(d.sweep(np.array([-0.1, 10.1])) == 0.0)
    # instantaneous frequency from the zero crossings: f0 + (f1 - f0) t / D (eq. of the sweep)
    z = np.flatnonzero(np.diff(np.sign(tau[t < 9.5])) != 0)
    tz = t[z] - tau[z] / (tau[z + 1] - tau[z]) / FS  # crossings interpolated between samples
    f_est = 0.5 / np.diff(tz)
    f_lin = 2.0 + 48.0 * (0.5 * (tz[1:] + tz[:-1])) / 10.0
    # 0.1 %: the interpolation error of a sine sampled 80 times per period and the chirp's
    # frequency change within half a period are both below that
    np.testing.assert_allclose(f_est, f_lin, rtol=1e-3)


def test_sweep_profile_rides_on_the_bias_speed(arm) -> None:
    d = SweepDesign(f0=1.0, f1=20.0, duration=6.0, amplitude=0.1, bias_speed=3.0)
    p = d.profile(arm)
    start = p.design["start"]
    during = (p.t > start) & (p.t < start + d.duration)
    np.testing.assert_allclose(p.v_ref[during], 3.0)
    assert p.v_ref[0] == 0.0 and p.v_ref[-1] == pytest.approx(0.0, abs=1e-12)
    # the feedforward holds the bias speed against the base arm's friction: mean of the sweep part ~ 0
    bias = arm.friction.Fs + arm.friction.Fv * 3.0
    assert np.mean(p.tau_ff[during]) == pytest.approx(bias, abs=0.01)
    np.testing.assert_allclose(np.diff(p.theta_ref) * FS, p.v_ref[:-1], atol=1e-9)


def test_friction_ladder_visits_every_speed_both_ways(arm) -> None:
    ladder = FrictionLadder((0.5, 6.0, 2.0), dwell=1.0, ramp=0.2)
    np.testing.assert_array_equal(ladder.levels(), [0.5, 2.0, 6.0, -0.5, -2.0, -6.0])
    p = ladder.profile(arm)
    for v in ladder.levels():
        assert np.count_nonzero(np.abs(p.v_ref - v) < 1e-12) >= 1.0 * FS  # a whole dwell at each speed
    assert p.v_ref[0] == 0.0 and p.v_ref[-1] == pytest.approx(0.0, abs=1e-12)
    # the steps (6 -> -0.5 rad/s is the largest) are stretched so that J dv/dt stays within half the actuator
    assert np.max(np.abs(arm.J * np.gradient(p.v_ref, 1 / FS))) <= 0.5 * arm.actuator.torque_max * (1 + 1e-3)
    open_loop = ladder.torque_ladder(arm)  # the torque that holds each speed, for a bench without a loop
    assert np.max(open_loop.tau_ff) == pytest.approx(arm.friction.Fs + 6.0 * arm.friction.Fv)


@pytest.mark.parametrize("kw, flag", [({"f0": 10.0, "f1": 5.0}, "^f1"), ({"amplitude": -0.1}, "^amplitude"),
                                      ({"bias_speed": -1.0}, "^bias_speed"), ({"duration": math.inf}, "^duration")])
def test_sweep_design_refusals(kw, flag) -> None:
    with pytest.raises(InputError, match=flag):
        SweepDesign(**kw)


def test_ladder_refusals() -> None:
    with pytest.raises(InputError, match="^speeds"):
        FrictionLadder((1.0, 2.0))
    with pytest.raises(InputError, match="^speeds"):
        FrictionLadder((1.0, -2.0, 3.0))


def test_joint_loop_holds_a_speed_on_the_bench(arm, bench) -> None:
    """The speed PI from encoder differences reaches its reference (the loop the ladder relies on)."""
    ladder = FrictionLadder((1.5, 3.0, 4.0), dwell=2.0)
    loop = JointLoop(ladder.profile(arm), LADDER_GAINS, FS, arm.actuator.torque_max)
    run = simulate(bench, loop, 2.5, seed=0)
    v = (run.theta_c[-1] - run.theta_c[-2001]) / 0.5
    assert v == pytest.approx(1.5, rel=0.01)  # within 1 %: 0.5 s of encoder is 480 counts


# ---------------------------------------------------------------------------------------------
# H1 and coherence


def _lti_record(order: int) -> tuple[Record, np.ndarray, np.ndarray]:
    """Random torque through a known discrete resonance (scipy.signal reference), as theta_c or tip_acc."""
    rng = np.random.default_rng(7)
    u = rng.standard_normal(240000)
    w0, z = 2 * np.pi * 40.0 / FS, 0.05
    b, a = [0.0, 1e-3, 0.5e-3], [1.0, -2 * math.exp(-z * w0) * math.cos(w0), math.exp(-2 * z * w0)]
    y = signal.lfilter(b, a, u)
    name = "theta_c" if order == 0 else "tip_acc"
    return _record({"t": np.arange(len(u)) / FS, "tau": u, name: y}), b, a


@pytest.mark.parametrize("order", [0, 2])
def test_h1_matches_the_known_system_and_not_its_conjugate(order: int) -> None:
    rec, b, a = _lti_record(order)
    frf = estimate_frf(rec, "theta_c" if order == 0 else "tip_acc")
    band = (frf.f > 5) & (frf.f < 200)
    _, ref = signal.freqz(b, a, worN=frf.f[band], fs=FS)
    # noise-free LTI data, random input: the error left comes from the segments cutting the response to
    # inputs before them (leakage), largest at the resonance (zeta = 0.05 at 40 Hz). Measured with 7
    # averages of 15 s: median 4e-5 (order 0) / 2.5e-4 (order 2), worst 1.2 % at the peak, where the
    # coherence (0.999) gives the same scale, sqrt((1 - g2) / (2 n_d g2)) = 0.85 %
    err = np.abs(frf.H[band] / ref - 1)
    assert np.median(err) < 1e-3
    assert np.max(err) < 0.03
    # conj(H) would be off by twice the phase (up to 180 deg here)
    assert np.max(np.abs(np.angle(frf.H[band] / np.conj(ref)))) > 1.0
    assert np.min(frf.coherence[band]) > 0.99


def test_second_difference_removes_a_rigid_drift() -> None:
    rec, _, _ = _lti_record(0)
    drift = dict(rec.columns)
    drift["theta_c"] = drift["theta_c"] + 7.0 * drift["t"] + 3.0  # a constant-speed rotation and an offset
    a = estimate_frf(rec, "theta_c")
    b = estimate_frf(_record(drift), "theta_c")
    band = (a.f > 1) & (a.f < 1000)
    # a ramp has zero second difference; what is left is rounding of the 1e4-times larger angles
    np.testing.assert_allclose(b.H[band], a.H[band], rtol=1e-6)


# ---------------------------------------------------------------------------------------------
# the modal fit on exact data (its own machinery, no estimation error)


def test_fit_recovers_exact_collocated_parameters_with_friction_and_hold() -> None:
    """An FRF computed from eqs. (3)-(6) with joint viscous friction and the dt/2 hold: the fit must
    return the parameters it was made from (its model is exact, so only the optimiser's tolerance is left)."""
    J, w, z, r, fv = 0.074, 2 * np.pi * np.array([14.2, 34.4]), np.array([1e-3, 8e-3]), np.array([138.5, 270.4]), 0.03
    f = np.arange(0.1, 80.0, 0.1)
    s = 2j * np.pi * f
    G = 1 / (J * s**2) + sum(r[i] / (s**2 + 2 * z[i] * w[i] * s + w[i] ** 2) for i in range(2))
    H = np.exp(-s / (2 * FS)) * G / (1 + fv * s * G)
    frf = Frf(f, H, np.ones_like(f), np.ones_like(f), "theta_c", 0, 7, FS, "<exact>")
    peaks = [Peak(14.3, 0.03, 1.0), Peak(34.2, 0.03, 1.0)]
    fit = fit_modes(frf, peaks, (0.5, 80.0), 2, fv=fv)
    np.testing.assert_allclose(fit.frequencies_hz, w / (2 * np.pi), rtol=1e-6)
    np.testing.assert_allclose(fit.damping, z, rtol=1e-3)
    np.testing.assert_allclose(fit.dphi0, np.sqrt(r), rtol=1e-5)
    assert fit.J == pytest.approx(J, rel=1e-6)
    assert fit.fit_rmse < 1e-5


# ---------------------------------------------------------------------------------------------
# the checks on the simulated dma bench


def test_theta_c_modes_from_the_sweep(theta_c_fit, truth) -> None:
    fit = theta_c_fit
    # the issue's tolerances: frequencies 0.5 %, phi_i'(0) 3 %, damping of modes with zeta >= 0.005 30 %
    np.testing.assert_allclose(fit.frequencies_hz, truth["f"][:3], rtol=0.005)
    np.testing.assert_allclose(fit.dphi0, truth["dphi0"][:3], rtol=0.03)
    damped = truth["zeta"][:3] >= 0.005
    assert damped.any()
    np.testing.assert_allclose(fit.damping[damped], truth["zeta"][:3][damped], rtol=0.30)
    assert fit.J == pytest.approx(truth["J"], rel=0.02)  # J from the low-frequency rigid part
    # the uncertainties are finite and finer than the tolerances (else the tolerance test says little)
    assert np.all(np.isfinite(fit.frequencies_std)) and np.all(fit.frequencies_std < 0.005 * fit.frequencies_hz)
    assert np.all(fit.dphi0_std < 0.03 * fit.dphi0)
    assert fit.coherence_min > 0.9
    assert fit.fit_rmse < 0.2


@pytest.mark.parametrize("output", ["tip_acc", "theta_t", "kappa_3"])
def test_generic_residue_outputs(sweep_record, truth, output: str) -> None:
    fit = identify_modes(sweep_record, output, 3)
    assert fit.dphi0 is None and fit.J is None and not fit.collocated
    np.testing.assert_allclose(fit.frequencies_hz, truth["f_loaded"][:3], rtol=0.005)
    # the generic model returns the damping the FRF shows: structural + joint viscous friction
    np.testing.assert_allclose(fit.damping, truth["zeta_loaded"][:3], rtol=0.30)


def test_friction_regression(arm, bench) -> None:
    ladder = FrictionLadder((0.5, 1.0, 2.0, 4.0), dwell=2.5)
    record = run_profile(bench, ladder.profile(arm), LADDER_GAINS, seed=2).to_record()
    fit = identify_friction(record)
    assert len(fit.runs) >= 8
    assert fit.Fs == pytest.approx(arm.friction.Fs, rel=0.05)  # the 5 %
    assert fit.Fv == pytest.approx(arm.friction.Fv, rel=0.05)
    # the plant's friction is exactly this model and the settling tail is in the regression (J a), so the
    # 95 % intervals should hold the truth; they are also narrow (0.5 % of the value) to mean something
    assert fit.Fs_ci[0] <= arm.friction.Fs <= fit.Fs_ci[1]
    assert fit.Fv_ci[0] <= arm.friction.Fv <= fit.Fv_ci[1]
    assert fit.Fs_ci[1] - fit.Fs_ci[0] < 0.01 * fit.Fs and fit.Fv_ci[1] - fit.Fv_ci[0] < 0.01 * fit.Fv
    assert fit.positive.coef[0] == pytest.approx(arm.friction.Fs, rel=0.05)
    assert fit.negative.coef[0] == pytest.approx(-arm.friction.Fs, rel=0.05)
    out = with_friction(preset("dma-identified"), fit)
    assert out.friction.Fs == fit.Fs and out.modes == preset("dma-identified").modes


def test_identified_arm_file_plans(theta_c_fit, arm) -> None:
    ident = identified_arm(arm, theta_c_fit)
    again = arm_from_toml(arm_to_toml(ident))
    assert again == ident
    modes = compute_modes(again)
    np.testing.assert_allclose(modes.frequencies_hz, theta_c_fit.frequencies_hz)
    np.testing.assert_allclose(modes.dphi0, theta_c_fit.dphi0)
    plan = make_plan(ModalModel(modes), 2.2, math.pi)
    assert plan.peak_torque > 0


def test_the_loop_closes(theta_c_fit, arm) -> None:
    """Plan on the identified arm, run on the plant; residual vibration within 2x of planning on the truth.

    Two benches. The full one (the issue's words): the paper's move with ff+fc+pd; there the residual
    after T is mostly the PD answering encoder counts, so the check is loose. And the bench without
    quantisation and noise (friction kept), on a faster move (180 deg in 1.2 s, 5 N m), where the
    residual is made by the plan: there a 0.5 % error of the frequencies (the issue's tolerance)
    already costs more than 2x, so the check can fail.
    """
    ident = identified_arm(arm, theta_c_fit)

    def residual(planning_arm, bench, T):
        return experiment(bench, "ff+fc+pd", paper_plan(planning_arm, T=T)).metrics.residual_tip_acc_rms

    full = Bench(arm)
    assert residual(ident, full, 2.2) <= 2 * residual(arm, full, 2.2)
    clean = Bench(arm, encoder=False, noise=None, torque_max=5.0)
    reference = residual(arm, clean, 1.2)
    assert residual(ident, clean, 1.2) <= 2 * reference
    m = compute_modes(arm)
    off = replace(arm, modes=ModesSpec(3, arm.modes.damping, tuple(m.frequencies_hz * 0.995), tuple(m.dphi0)))
    assert residual(off, clean, 1.2) > 2 * reference


# ---------------------------------------------------------------------------------------------
# refusals: each an InputError naming the record and the reason


def test_refuses_a_record_without_the_output(sweep_record) -> None:
    accel_only = _record({k: sweep_record.columns[k] for k in ("t", "tau", "tip_acc")})
    with pytest.raises(InputError, match=r"<memory>: column 'theta_c' is required by identify --output theta_c"):
        identify_modes(accel_only, "theta_c")
    identify_modes(accel_only, "tip_acc", 2)  # what it has works (a record of an accelerometer only)


def test_refuses_a_record_too_short_for_the_lowest_frequency(sweep_record) -> None:
    n = int(5.0 * FS)
    short = Record(sweep_record.metadata, {k: v[:n] for k, v in sweep_record.columns.items()})
    # the metadata says the sweep starts at 1 Hz: 5 s cannot resolve it with 3 averages (8 s needed)
    with pytest.raises(InputError, match=r"5 s is too short for the lowest requested frequency 1 Hz"):
        identify_modes(short, "theta_c")
    # the 34 s record resolves 0.25 Hz (32 s needed) but not 0.2 Hz (40 s)
    identify_modes(sweep_record, "theta_c", band=(0.25, 120.0))
    with pytest.raises(InputError, match=r"34.1 s is too short for the lowest requested frequency 0.2 Hz"):
        identify_modes(sweep_record, "theta_c", band=(0.2, 120.0))
    assert segment_length(short, 2.0) >= 2 * FS  # 2 Hz is fine: 4 bins of 0.5 Hz


def test_refuses_a_sweep_that_never_reaches_a_mode(arm, bench) -> None:
    design = SweepDesign(f0=2.0, f1=25.0, duration=8.0)  # passes mode 1 (14 Hz), stops before mode 2 (34 Hz)
    record = run_profile(bench, design.profile(arm), sweep_gains(design), seed=4).to_record()
    with pytest.raises(InputError, match=r"shows 1 resonance\(s\) with coherent energy .* 3 requested"):
        identify_modes(record, "theta_c", 3, fv=arm.friction.Fv)
    one = identify_modes(record, "theta_c", 1, fv=arm.friction.Fv)
    assert one.frequencies_hz[0] == pytest.approx(compute_modes(arm).frequencies_hz[0], rel=0.005)


def test_refuses_a_slew(slew_record_path) -> None:
    """A rest-to-rest slew excites no resonance on its own (by design); the torque its PD adds at the modes
    is closed-loop. Identification from it is refused with that reason."""
    record = read_record(slew_record_path)
    for output in ("theta_c", "tip_acc"):
        with pytest.raises(InputError, match=r"dma_slew_180deg.csv: .* 0 resonance\(s\) .*slew cannot serve"):
            identify_modes(record, output, 3)


def test_friction_refuses_a_record_without_runs(sweep_record) -> None:
    with pytest.raises(InputError, match=r"<memory>: found \d+ constant-speed run\(s\) with positive and 0"):
        identify_friction(sweep_record)


def test_zero_gain_loop_plays_the_feedforward() -> None:
    # a zero-gain loop is an open-loop player of the feedforward (used by --torque-only ladders)
    p = FrictionLadder((1.0, 2.0, 3.0), dwell=0.5).profile(preset("dma"))
    loop = JointLoop(p, LoopGains(0.0, 0.0), FS, 1.0)
    assert loop.step(10, 10 / FS, 0.0) == pytest.approx(p.tau_ff[10])


def test_subspace_on_the_bench_sweep(sweep_record, truth) -> None:
    """--method subspace on the 30 s, 4 kHz sweep (decimated by 6 for the Hankel matrices to span the modes):
    the friction-loaded modes the FRF shows, as the generic-residue fits get them."""
    from flexsym.studies.identify import identify

    result = identify(sweep_record, "theta_c", 3, method="subspace")
    assert result.method == "subspace"
    np.testing.assert_allclose(result.frequencies_hz, truth["f_loaded"][:3], rtol=0.005)
    np.testing.assert_allclose(result.damping, truth["zeta_loaded"][:3], rtol=0.30)
    np.testing.assert_allclose(result.dphi0, truth["dphi0"][:3], rtol=0.03)
    assert result.J == pytest.approx(truth["J"], rel=0.02)


def test_auto_keeps_h1_on_the_bench_sweep(sweep_record, theta_c_fit) -> None:
    from flexsym.studies.identify import identify

    result = identify(sweep_record, "theta_c", 3, fv=preset("dma").friction.Fv)
    assert result.method == "h1" and "not periodic" in result.not_run["periodic"]
    np.testing.assert_array_equal(result.frequencies_hz, theta_c_fit.frequencies_hz)  # the same path, same numbers
