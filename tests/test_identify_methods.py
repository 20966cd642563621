"""Identification of records flexsym did not make (issue 11): periodic FRF, subspace, method choice, anchor.

The records come from tests/foreign_arm.py, a lumped-chain arm with its own RK4 integrator, written
apart from flexsym.bench.plant and flexsym.model.modes: 1024 samples at a nominal 100 Hz, tip accelerometer with
2 % white noise, modal damping 0.005-0.03, the first three modes at 5-35 % of Nyquist, periodic
multisines and sweeps (1, 2, 4, 8 periods, recorded after settling or from rest) and one-shot noise,
open loop and under a weak joint PD on the quantised encoder. The issue's tolerances: every
frequency within 1 %, every damping ratio within 30 %, with method="auto".
"""

from __future__ import annotations

import warnings

import foreign_arm as fa
import numpy as np
import pytest
from scipy import signal

from flexsym.errors import InputError
from flexsym.files.record import FORMAT, Record
from flexsym.studies.identify import identify
from flexsym.studies.identify.discrete import fit_frequency
from flexsym.studies.identify.periodic import detect_period
from flexsym.studies.identify.subspace import modal_to_poles, poles_to_modal

# (excitation, periods in the record, periods run before recording, joint PD): the method auto should take
CASES = [
    ("multisine", 4, 30, False, "periodic"),
    ("multisine", 8, 30, True, "periodic"),
    ("sweep", 4, 30, True, "periodic"),
    # settled, but two periods cannot bound the transient of a zeta = 0.006 mode: either method is right
    ("sweep", 2, 30, False, None),
    ("sweep", 1, 0, False, "subspace"),  # the issue's record: a sweep "described as periodic", one period
    ("sweep", 1, 0, True, "subspace"),
    ("random", 1, 0, False, "subspace"),
    ("random", 1, 0, True, "subspace"),
    ("sweep", 2, 0, True, None),  # from rest: periodic if the transient dies within a period, else subspace
    ("multisine", 4, 0, False, None),
    ("sweep", 4, 0, True, None),
]
SEEDS = (0, 1)


def _record(case, seed: int) -> tuple[fa.ChainArm, Record]:
    exc, periods, settle, pd, _ = case
    arm = fa.random_arm(100 * seed + CASES.index(case))
    rec = fa.record(arm, exc, periods, settle=settle, pd=fa.pd_gains(arm) if pd else None,
                    seed=100 * seed + CASES.index(case))
    return arm, rec


# ---------------------------------------------------------------------------------------------
# the generator itself


def _exact_tip_acc_chain(arm: fa.ChainArm) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The chain's exact zero-order-hold model at the generator's rate, tip acceleration as output:
    (Ad, Bd, C), C acting on the state before the step (the output of a ZOH-driven chain at the sample)."""
    M, K = arm.matrices()
    n = M.shape[0]
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ K, -Minv @ arm.damping_matrix()]])
    B = np.concatenate([np.zeros(n), Minv[:, 0]])[:, None]
    C = (np.concatenate([np.zeros(n), arm.tip_row()]) @ A)[None, :]
    Ad, Bd, *_ = signal.cont2discrete((A, B, C, np.zeros((1, 1))), 1 / fa.FS, method="zoh")
    return Ad, Bd, C


def test_generator_integrates_its_chain_accurately() -> None:
    """RK4 (16 steps per sample) against the exact zero-order-hold discretisation of the same chain."""
    arm = fa.random_arm(3)
    tau = fa.sweep(1024)
    rec = fa.simulate(arm, tau, noise=0.0)
    Ad, Bd, C = _exact_tip_acc_chain(arm)
    x = np.zeros(Ad.shape[0])
    exact = np.empty(len(tau))
    for k, t in enumerate(tau):
        exact[k] = (C @ x)[0]
        x = Ad @ x + Bd[:, 0] * t
    assert np.max(np.abs(rec["tip_acc"] - exact)) < 1e-6 * np.max(np.abs(exact))


def test_generator_modes_are_in_the_issue_ranges() -> None:
    for seed in range(2 * len(CASES)):
        arm = fa.random_arm(seed)
        f = arm.frequencies_hz[:3] / (fa.FS / 2)
        assert np.all((f >= 0.05) & (f <= 0.35))
        assert np.all((np.array(arm.damping) >= 0.005) & (np.array(arm.damping) <= 0.03))
        # the collocated truth: theta_c/tau = sum phi_0,i^2 / (s^2 + ...) + 1/(J s^2); at high frequency
        # (above every mode) the rigid and modal gains add up to the hub's own 1/J0
        assert 1 / arm.J + np.sum(arm.dphi0**2) == pytest.approx(1 / arm.J0, rel=1e-9)


# ---------------------------------------------------------------------------------------------
# the issue's acceptance: every generated short record with method auto


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("case", CASES, ids=[c[0] + f"-{c[1]}p-{c[2]}s-{'pd' if c[3] else 'open'}" for c in CASES])
def test_auto_identifies_every_generated_record(case, seed) -> None:
    arm, rec = _record(case, seed)
    result = identify(rec, "tip_acc", 3)
    expected = case[4]
    if expected is not None:
        assert result.method == expected, result.not_run
    np.testing.assert_allclose(result.frequencies_hz, arm.frequencies_hz[:3], rtol=0.01)
    np.testing.assert_allclose(result.damping, arm.damping[:3], rtol=0.30)
    # the reported uncertainty is finite and says something at the tolerance's scale
    assert np.all(np.isfinite(result.frequencies_std)) and np.all(result.frequencies_std < 0.01 * result.frequencies_hz)
    assert result.snr_min > 10
    d = result.as_dict()
    assert d["method"] == result.method and set(d["methods_not_run"]) == {"h1", "periodic", "subspace"} - {
        result.method}
    assert d["dphi0"] is None and d["J"] is None and "theta_c" in d["null_reasons"]["dphi0"]


def test_periodic_frf_of_a_settled_record_is_the_chain_frf() -> None:
    """At the excited lines, no leakage: the periodic H of a settled noise-free record is the chain's own FRF."""
    arm = fa.random_arm(5)
    rec = fa.record(arm, "multisine", 4, settle=60, noise=0.0)
    result = identify(rec, "tip_acc", 3, method="periodic")
    p = result.periodic
    s = 2j * np.pi * p.f
    # the sampled FRF of a ZOH-driven chain: exact discrete model at z = exp(s dt)
    Ad, Bd, C = _exact_tip_acc_chain(arm)
    z = np.exp(s / fa.FS)
    ref = np.array([(C @ np.linalg.solve(zk * np.eye(len(Ad)) - Ad, Bd))[0, 0] for zk in z])
    # 60 settling periods leave the slowest transient at exp(-zeta omega 154 s) of its start
    np.testing.assert_allclose(p.H, ref, rtol=2e-3)


@pytest.mark.parametrize("seed", [0, 5, 6, 7])
def test_theta_c_gives_dphi0_and_J(seed) -> None:
    """The joint angle (the quantised encoder, differenced twice) is collocated: phi_i'(0) and J come out.

    The encoder's 2^14 counts per revolution are the noise here, and at 100 Hz they bury mode 3 of some
    arms (seeds 1-4: refused, "the stabilisation diagram shows 2 mode(s)"). Measured on these seeds:
    frequencies within 0.8 %, phi_i'(0) within 4.4 %, J within 4.1 % (extrapolated to 0 Hz from lines
    that start at a third of mode 1); the tolerances are 1 %, 5 %, 5 %."""
    arm = fa.random_arm(seed)
    rec = fa.record(arm, "multisine", 4, settle=30, seed=seed)
    result = identify(rec, "theta_c", 3)
    assert result.method == "periodic"
    np.testing.assert_allclose(result.frequencies_hz, arm.frequencies_hz[:3], rtol=0.01)
    np.testing.assert_allclose(result.dphi0, arm.dphi0[:3], rtol=0.05)
    assert result.J == pytest.approx(arm.J, rel=0.05)


def test_any_column_with_an_output_order() -> None:
    arm, rec = _record(CASES[0], 0)
    renamed = Record({"format": FORMAT, "sample_rate_hz": fa.FS},
                     {"t": rec.t, "tau": rec.tau, "theta_c": rec.columns["theta_c"],
                      "accel_ch3": rec.columns["tip_acc"]})
    with pytest.raises(InputError, match="^output: 'accel_ch3' is not a known output .* give --output-order"):
        identify(renamed, "accel_ch3", 3)
    result = identify(renamed, "accel_ch3", 3, output_order=2)
    np.testing.assert_allclose(result.frequencies_hz, arm.frequencies_hz[:3], rtol=0.01)
    assert result.dphi0 is None and "accel_ch3" in result.null_reasons["dphi0"]


def test_period_detection() -> None:
    assert detect_period(np.tile(fa.multisine(256), 4)) == 256
    assert detect_period(np.tile(fa.sweep(100), 7)) == 100  # a period need not divide anything to be found
    assert detect_period(fa.sweep(1024)) is None
    rng = np.random.default_rng(0)
    assert detect_period(rng.standard_normal(1024)) is None


# ---------------------------------------------------------------------------------------------
# the sampled modal model on exact data


def test_frequency_fit_recovers_an_exact_sampled_model() -> None:
    f_true, z_true = np.array([3.0, 8.0, 14.0]), np.array([0.006, 0.02, 0.012])
    dt = 0.01
    lam = modal_to_poles(f_true, z_true, dt)
    rho = np.array([0.3 - 0.1j, -0.5 + 0.2j, 0.8 + 0.05j])
    lines = np.arange(1, 120) * fa.FS / 256
    zk = np.exp(2j * np.pi * lines * dt)
    H = sum(r / (zk - lm) + np.conj(r) / (zk - np.conj(lm)) for r, lm in zip(rho, lam, strict=True)) + 0.2 / zk
    fit = fit_frequency(lines, H, np.full(len(H), 1e-6), f_true * 1.004, z_true * 1.3, dt, False)
    np.testing.assert_allclose(fit.frequencies_hz, f_true, rtol=1e-8)
    np.testing.assert_allclose(fit.damping, z_true, rtol=1e-6)
    np.testing.assert_allclose(fit.residues, rho, rtol=1e-6)
    f_back, z_back = poles_to_modal(lam, dt)
    np.testing.assert_allclose(f_back, f_true)
    np.testing.assert_allclose(z_back, z_true)


# ---------------------------------------------------------------------------------------------
# the anchor: sdypy-EMA's LSCF on the same FRF


@pytest.mark.parametrize("seed", [0, 2, 3])
def test_modal_fit_agrees_with_sdypy_lscf_on_the_same_frf(seed) -> None:
    """sdypy-EMA's LSCF poles on flexsym's periodic FRF. Its select_closest_poles searches windows of
    f_window // i Hz that would reach 0 Hz (its masked zeros) for modes at a few Hz, so the window is 2 Hz;
    the approximate frequencies it starts from are the generator's, not flexsym's."""
    from sdypy import EMA  # the dev dependency
    arm = fa.random_arm(seed)
    rec = fa.record(arm, "multisine", 4, settle=30, seed=seed)
    result = identify(rec, "tip_acc", 3)
    assert result.method == "periodic"
    p = result.periodic
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # sdypy warns about the band edge it clamps
        model = EMA.Model(frf=p.H[None, :], freq=p.f, lower=p.f[0], upper=p.f[-1], pol_order_high=30,
                          frf_form="accelerance")
        model.get_poles(show_progress=False)
        model.select_closest_poles(list(arm.frequencies_hz[:3]), f_window=2)
    np.testing.assert_allclose(result.frequencies_hz, model.nat_freq, rtol=0.005)
    np.testing.assert_allclose(result.damping, model.nat_xi, rtol=0.25)


# ---------------------------------------------------------------------------------------------
# refusals


def test_refusals() -> None:
    arm, rec = _record(CASES[0], 0)  # 4 periods of 256 samples, multisine to 30 Hz, 100 Hz
    with pytest.raises(InputError, match=r"no energy in 40-45 Hz"):
        identify(rec, "tip_acc", 3, band=(40.0, 45.0))
    with pytest.raises(InputError, match=r"period of 300 samples does not divide the record of 1024"):
        identify(rec, "tip_acc", 3, period=300)
    with pytest.raises(InputError, match=r"holds 1 period of 1024 samples.*at least two"):
        identify(rec, "tip_acc", 3, period=1024)
    with pytest.raises(InputError, match=r"^band: 60 Hz is above the Nyquist frequency 50 Hz"):
        identify(rec, "tip_acc", 3, band=(1.0, 60.0))
    with pytest.raises(InputError, match="^method"):
        identify(rec, "tip_acc", 3, method="lscf")
    with pytest.raises(InputError, match="^output_order: 1 is neither"):
        identify(rec, "tip_acc", 3, output_order=1)
    _, one_shot = _record(CASES[6], 0)
    with pytest.raises(InputError, match=r": --method periodic: the torque is not periodic"):
        identify(one_shot, "tip_acc", 3, method="periodic")
    with pytest.raises(InputError, match=r"stabilisation diagram shows \d mode\(s\) .* 9 requested"):
        identify(one_shot, "tip_acc", 9)
