"""Tests for flexsym.planning.shapers: closed forms, vibration measures, shaping, and an independent
check against an exactly discretised damped oscillator."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal
from scipy.optimize import minimize_scalar

from flexsym.errors import InputError
from flexsym.planning.shapers import (
    SHAPERS,
    Shaper,
    convolve,
    ei,
    insensitivity,
    multi_mode,
    residual_vibration,
    sensitivity_curve,
    shape,
    shaper_duration,
    zv,
    zvd,
    zvdd,
)

ZV_FAMILY = [zv, zvd, zvdd]


def _damped_period(f_hz: float, zeta: float) -> float:
    return 1.0 / (f_hz * math.sqrt(1.0 - zeta * zeta))


# ------------------------------------------------------------------------- the shapers


@pytest.mark.parametrize("name", sorted(SHAPERS))
@pytest.mark.parametrize("zeta", [0.0, 0.05, 0.2])
@pytest.mark.parametrize("f_hz", [0.7, 13.0])
def test_amplitudes_positive_sum_to_one_times_start_at_zero(name: str, zeta: float, f_hz: float) -> None:
    s = SHAPERS[name](f_hz, zeta)
    assert s.name == name
    assert np.all(s.amplitudes > 0.0)
    assert s.amplitudes.sum() == pytest.approx(1.0, abs=1e-14)
    assert s.times[0] == 0.0
    assert np.all(np.diff(s.times) > 0.0)
    assert shaper_duration(s) == s.times[-1]


@pytest.mark.parametrize("fn", ZV_FAMILY)
@pytest.mark.parametrize("zeta", [0.0, 0.05])
def test_zero_vibration_at_design_frequency(fn, zeta: float) -> None:
    assert residual_vibration(fn(3.2, zeta), 3.2, zeta) < 1e-12


def test_zv_family_closed_forms() -> None:
    zeta, f = 0.08, 2.5
    K = math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta**2))
    Td = _damped_period(f, zeta)
    s = zv(f, zeta)
    np.testing.assert_allclose(s.amplitudes, np.array([1.0, K]) / (1.0 + K), rtol=1e-14)
    np.testing.assert_allclose(s.times, [0.0, Td / 2], rtol=1e-14)
    np.testing.assert_allclose(zvd(f, 0.0).amplitudes, [0.25, 0.5, 0.25], rtol=1e-14)
    np.testing.assert_allclose(zvd(f, 0.0).times, [0.0, 0.2, 0.4], rtol=1e-14)
    np.testing.assert_allclose(zvdd(f, 0.0).amplitudes, [0.125, 0.375, 0.375, 0.125], rtol=1e-14)
    np.testing.assert_allclose(zvdd(f, zeta).times, np.arange(4) * Td / 2, rtol=1e-14)


def test_zv_undamped_sensitivity_is_cosine() -> None:
    # Undamped ZV: V(r) = |cos(pi r / 2)|, r = f / f_design.
    r = np.linspace(0.1, 2.9, 57)
    np.testing.assert_allclose(residual_vibration(zv(1.0, 0.0), r, 0.0), np.abs(np.cos(np.pi * r / 2)), atol=1e-14)


@pytest.mark.parametrize("zeta", [0.0, 0.05])
def test_zvd_has_zero_derivative_at_design_zv_does_not(zeta: float) -> None:
    # One-sided differences: V of ZV has a corner (slope ~ pi/2 per unit ratio) at the design
    # point, so a central difference would cancel for it too; ZVD's V is ~ (r - 1)^2 there.
    f, h = 4.0, 1e-5
    for side in (+1, -1):
        dq_zvd = abs(residual_vibration(zvd(f, zeta), f * (1 + side * h), zeta)) / h
        dq_zv = abs(residual_vibration(zv(f, zeta), f * (1 + side * h), zeta)) / h
        assert dq_zvd < 1e-3
        assert dq_zv > 1.0


def test_ei_undamped_closed_form_and_v_tol_at_design() -> None:
    v = 0.05
    s = ei(2.0, 0.0, v)
    np.testing.assert_allclose(s.amplitudes, [(1 + v) / 4, (1 - v) / 2, (1 + v) / 4], rtol=1e-14)
    np.testing.assert_allclose(s.times, [0.0, 0.25, 0.5], rtol=1e-14)
    # Classical EI: the vector sum at design is A1 - A2 + A3 = v_tol exactly.
    assert residual_vibration(s, 2.0, 0.0) == pytest.approx(v, abs=1e-12)


@pytest.mark.parametrize("zeta", [0.0, 0.05, 0.1, 0.3])
@pytest.mark.parametrize("v_tol", [0.02, 0.05, 0.1])
def test_ei_defining_properties(zeta: float, v_tol: float) -> None:
    f = 1.5
    s = ei(f, zeta, v_tol)
    v_of = lambda r: float(residual_vibration(s, r * f, zeta))  # noqa: E731
    # V = v_tol at design, and design is the middle hump's peak (zero slope).
    assert v_of(1.0) == pytest.approx(v_tol, abs=1e-10)
    h = 1e-5
    assert abs(v_of(1 + h) - v_of(1 - h)) / (2 * h) < 1e-6
    # Two exact zeros, one on each side.
    for lo, hi in ((0.5, 1.0), (1.0, 1.6)):
        res = minimize_scalar(v_of, bounds=(lo, hi), method="bounded", options={"xatol": 1e-12})
        assert res.fun < 1e-6
    # V <= v_tol all the way across the band between the zeros.
    r = np.linspace(0.75, 1.25, 5001)
    inner = np.asarray(residual_vibration(s, r * f, zeta))
    assert np.all(inner[(r > 0.9) & (r < 1.1)] <= v_tol + 1e-12)


def test_ei_damped_matches_singhose_curve_fits() -> None:
    # Amplitudes from Singhose's damped-EI curve fits (as in Klipper's shaper_defs.py
    # get_ei_shaper), v_tol = 0.05: zeta -> (a1, a2, a3).
    fits = {
        0.1: (0.35488, 0.45300, 0.19212),
        0.2: (0.46070, 0.40516, 0.13415),
    }
    for zeta, amps in fits.items():
        np.testing.assert_allclose(ei(1.0, zeta).amplitudes, amps, atol=2e-3)
    # Duration: the fits fix t3 = Td; here the peak sits on the design, t3 slightly shorter.
    Td = _damped_period(1.0, 0.1)
    assert 0.99 * Td < shaper_duration(ei(1.0, 0.1)) < Td


def test_ei_raises_where_no_ei_exists() -> None:
    with pytest.raises(InputError, match="zeta"):
        ei(1.0, 0.7, 0.05)


# ---------------------------------------------------------------------- insensitivity


def test_insensitivity_closed_forms_undamped() -> None:
    v = 0.05
    # ZV: |cos(pi r/2)| <= v; ZVD: cos^2 <= v; ZVDD: |cos|^3 <= v.
    assert insensitivity(zv(1.0, 0.0), 1.0, 0.0, v) == pytest.approx(4 * math.asin(v) / math.pi, abs=1e-9)
    assert insensitivity(zvd(1.0, 0.0), 1.0, 0.0, v) == pytest.approx(4 * math.asin(math.sqrt(v)) / math.pi, abs=1e-9)
    assert insensitivity(zvdd(1.0, 0.0), 1.0, 0.0, v) == pytest.approx(4 * math.asin(v ** (1 / 3)) / math.pi, abs=1e-9)
    # EI: |(1-V)/2 + (1+V)/2 cos(pi r)| <= V  <=>  cos(pi r) <= (3V - 1)/(1 + V).
    r_lo = math.acos((3 * v - 1) / (1 + v)) / math.pi
    assert insensitivity(ei(1.0, 0.0, v), 1.0, 0.0, v) == pytest.approx(2 * (1 - r_lo), abs=1e-9)


@pytest.mark.parametrize("zeta", [0.0, 0.05, 0.1])
def test_insensitivity_ordering(zeta: float) -> None:
    f = 7.0
    w = {name: insensitivity(SHAPERS[name](f, zeta), f, zeta, 0.05) for name in ("zv", "zvd", "ei")}
    assert w["ei"] > w["zvd"] > w["zv"] > 0.0


def test_insensitivity_zero_when_off_design() -> None:
    assert insensitivity(zv(1.0, 0.0), 1.3, 0.0, 0.05) == 0.0


def test_sensitivity_curve_default_grid() -> None:
    r, v = sensitivity_curve(zvd(2.0, 0.0), 2.0, 0.0)
    assert r.shape == v.shape == (201,)
    assert r[0] == 0.5 and r[-1] == 1.5
    assert v[100] < 1e-12
    np.testing.assert_allclose(v, np.cos(np.pi * r / 2) ** 2, atol=1e-14)


def test_residual_vibration_shapes_and_identity() -> None:
    s = zvd(1.0, 0.1)
    f = np.linspace(0.5, 2.0, 12).reshape(3, 4)
    out = residual_vibration(s, f, 0.1)
    assert isinstance(out, np.ndarray) and out.shape == (3, 4)
    assert isinstance(residual_vibration(s, 1.0, 0.1), float)
    np.testing.assert_allclose(residual_vibration(convolve(), f, 0.3), 1.0)


# ------------------------------------------------------------------------ multi-mode


def test_convolve_zv_with_itself_is_zvd() -> None:
    c = convolve(zv(2.0, 0.05), zv(2.0, 0.05))
    ref = zvd(2.0, 0.05)
    assert c.times.size == 3  # the two impulses at Td/2 were merged
    np.testing.assert_allclose(c.amplitudes, ref.amplitudes, rtol=1e-13)
    np.testing.assert_allclose(c.times, ref.times, rtol=1e-13)
    assert c.name == "zv*zv"


def test_convolve_identity() -> None:
    s = ei(3.0, 0.02)
    c = convolve(s, convolve())
    np.testing.assert_array_equal(c.amplitudes, s.amplitudes)
    np.testing.assert_array_equal(c.times, s.times)


@pytest.mark.parametrize("kind", ["zv", "zvd", "zvdd"])
def test_multi_mode_zero_vibration_at_each_mode(kind: str) -> None:
    freqs, zetas = [1.3, 4.1, 9.7], [0.02, 0.05, 0.01]
    s = multi_mode(kind, freqs, zetas)
    assert s.amplitudes.sum() == pytest.approx(1.0, abs=1e-14)
    factors = [SHAPERS[kind](f, z) for f, z in zip(freqs, zetas, strict=True)]
    assert shaper_duration(s) == pytest.approx(sum(shaper_duration(x) for x in factors))
    for f, z in zip(freqs, zetas, strict=True):
        assert residual_vibration(s, f, z) < 1e-12


def test_multi_mode_v_is_product_and_ei_kw() -> None:
    s = multi_mode("ei", [2.0, 5.0], 0.03, v_tol=0.1)
    f = np.linspace(0.5, 8.0, 50)
    expected = residual_vibration(ei(2.0, 0.03, 0.1), f, 0.03) * residual_vibration(ei(5.0, 0.03, 0.1), f, 0.03)
    np.testing.assert_allclose(residual_vibration(s, f, 0.03), expected, atol=1e-14)
    assert residual_vibration(s, 2.0, 0.03) <= 0.1 + 1e-12


def test_multi_mode_bad_arguments() -> None:
    with pytest.raises(InputError, match="kind"):
        multi_mode("zvx", [1.0], 0.0)
    with pytest.raises(InputError, match="zetas"):
        multi_mode("zv", [1.0, 2.0], [0.0, 0.1, 0.2])
    with pytest.raises(InputError, match="freqs_hz"):
        multi_mode("zv", [], 0.0)


# ------------------------------------------------------------------------------ shape


def test_shape_step_gives_staircase() -> None:
    dt, n0 = 0.01, 5
    ref = np.r_[np.zeros(n0), np.ones(100)]
    s = zvd(1.0, 0.0)  # impulses at 0, 0.5 s, 1 s: 0, 50, 100 samples
    y = shape(ref, dt, s)
    assert y.size == ref.size + 100
    np.testing.assert_allclose(y[:n0], 0.0)
    np.testing.assert_allclose(y[n0 : n0 + 50], 0.25, rtol=1e-14)
    np.testing.assert_allclose(y[n0 + 50 : n0 + 100], 0.75, rtol=1e-14)
    np.testing.assert_allclose(y[n0 + 100 :], 1.0, rtol=1e-14)


def test_shape_splits_off_grid_impulse_linearly() -> None:
    dt = 0.1
    s = Shaper(np.array([0.5, 0.5]), np.array([0.0, 0.23]), "test")  # 2.3 samples
    y = shape(np.r_[0.0, np.ones(10)], dt, s)
    assert y.size == 11 + 3
    # The second half-step arrives 70 % at sample 1 + 2 and 30 % at sample 1 + 3.
    np.testing.assert_allclose(y[:6], [0.0, 0.5, 0.5, 0.5 + 0.5 * 0.7, 1.0, 1.0], rtol=1e-14)


def test_shape_rest_to_rest_angle_keeps_end_values() -> None:
    dt = 1e-3
    t = np.arange(0.0, 1.0 + dt / 2, dt)
    angle = 0.3 + 1.2 * (10 * t**3 - 15 * t**4 + 6 * t**5)  # quintic rest-to-rest
    s = ei(2.7, 0.04)
    y = shape(angle, dt, s)
    assert y.size == angle.size + math.ceil(shaper_duration(s) / dt)
    assert y[0] == pytest.approx(angle[0], rel=1e-14)
    assert y[-1] == pytest.approx(angle[-1], rel=1e-14)


def test_shape_preserves_integral_and_shifts_centroid_by_mean_delay() -> None:
    dt = 1e-3
    t = np.linspace(0.0, 0.8, 801)
    velocity = np.sin(np.pi * t / 0.8) ** 2 * (1.0 + t)  # a pulse, at rest at both ends
    velocity[[0, -1]] = 0.0
    s = multi_mode("zvd", [3.1, 7.3], 0.02)
    y = shape(velocity, dt, s)
    n_x, n_y = np.arange(velocity.size), np.arange(y.size)
    assert y.sum() == pytest.approx(velocity.sum(), rel=1e-12)
    # Linear splitting keeps each impulse's centroid: the centroid moves by sum(A_i t_i).
    shift = ((n_y * y).sum() - (n_x * velocity).sum()) / velocity.sum() * dt
    assert shift == pytest.approx(float(np.dot(s.amplitudes, s.times)), rel=1e-10)


def test_shape_multichannel_equals_per_channel() -> None:
    rng = np.random.default_rng(1)
    ref = np.cumsum(rng.standard_normal((200, 3)), axis=0)
    s = zvd(5.3, 0.07)
    y = shape(ref, 2e-3, s)
    for j in range(3):
        np.testing.assert_allclose(y[:, j], shape(ref[:, j], 2e-3, s), rtol=1e-14)


# ----------------------------------------------- independent check: damped oscillator


def _oscillator_residual_envelope(u: np.ndarray, dt: float, f_hz: float, zeta: float, t_quiet: float):
    """Drive x'' + 2 zeta w x' + w^2 x = w^2 u (exact zero-order-hold discretisation), fit
    x - u_end = exp(-zeta w t)(a cos w_d t + b sin w_d t) for t >= t_quiet, and return the
    envelope function t -> hypot(a, b) exp(-zeta w t)."""
    w = 2 * np.pi * f_hz
    wd = w * math.sqrt(1 - zeta**2)
    A = np.array([[0.0, 1.0], [-(w**2), -2 * zeta * w]])
    B = np.array([[0.0], [w**2]])
    C, D = np.array([[1.0, 0.0]]), np.array([[0.0]])
    Ad, Bd, Cd, Dd, _ = signal.cont2discrete((A, B, C, D), dt, method="zoh")
    _, x, _ = signal.dlsim((Ad, Bd, Cd, Dd, dt), u)
    x = x[:, 0]
    t = np.arange(u.size) * dt
    m = t >= t_quiet
    env = np.exp(-zeta * w * t[m])
    basis = np.column_stack([env * np.cos(wd * t[m]), env * np.sin(wd * t[m])])
    (a, b), *_ = np.linalg.lstsq(basis, x[m] - u[-1], rcond=None)
    amp0 = math.hypot(a, b)
    return lambda tt: amp0 * math.exp(-zeta * w * tt)


@pytest.mark.parametrize(
    ("shaper", "f_plant", "zeta"),
    [
        (zv(2.0, 0.05), 2.3, 0.05),
        (zvd(2.0, 0.02), 1.63, 0.02),
        (zvdd(1.5, 0.1), 2.2, 0.1),
        (ei(2.0, 0.1), 2.45, 0.1),
        (multi_mode("zv", [1.2, 3.3], 0.03), 2.0, 0.03),
    ],
    ids=["zv", "zvd", "zvdd", "ei", "zv*zv"],
)
def test_residual_vibration_matches_simulated_oscillator(shaper: Shaper, f_plant: float, zeta: float) -> None:
    dt, n0 = 1e-3, 100
    t0 = n0 * dt
    step = np.r_[np.zeros(n0), np.ones(3000)]
    shaped = shape(step, dt, shaper)
    step = np.r_[step, np.ones(shaped.size - step.size)]
    t_end = t0 + shaper_duration(shaper)
    env_u = _oscillator_residual_envelope(step, dt, f_plant, zeta, t0 + dt)
    env_s = _oscillator_residual_envelope(shaped, dt, f_plant, zeta, t_end + 2 * dt)
    # V: shaped residual when the shaped command ends / unshaped residual when its step ends.
    v_sim = env_s(t_end) / env_u(t0)
    v_formula = residual_vibration(shaper, f_plant, zeta)
    assert v_formula > 0.01  # an off-design point, so the relative check means something
    assert v_sim == pytest.approx(v_formula, rel=1e-3)


def test_shape_at_design_beats_rounding_impulse_times() -> None:
    dt, n0, f, zeta = 1e-3, 100, 2.0, 0.05
    s = zv(f, zeta)  # Td/2 = 250.31 samples: off the grid
    step = np.r_[np.zeros(n0), np.ones(3000)]
    shaped = shape(step, dt, s)
    step = np.r_[step, np.ones(shaped.size - step.size)]
    t0, t_end = n0 * dt, n0 * dt + shaper_duration(s)
    v_sim = _oscillator_residual_envelope(shaped, dt, f, zeta, t_end + 2 * dt)(t_end) / (
        _oscillator_residual_envelope(step, dt, f, zeta, t0 + dt)(t0)
    )
    rounded = Shaper(s.amplitudes, np.round(s.times / dt) * dt, "rounded")
    assert v_sim < 1e-4
    assert v_sim < 0.1 * residual_vibration(rounded, f, zeta)


# ------------------------------------------------------------------------- properties


@settings(max_examples=60, deadline=None)
@given(
    f=st.floats(min_value=0.05, max_value=500.0),
    zeta=st.floats(min_value=0.0, max_value=0.95),
    idx=st.integers(min_value=0, max_value=2),
)
def test_property_zv_family_zero_at_design(f: float, zeta: float, idx: int) -> None:
    s = ZV_FAMILY[idx](f, zeta)
    assert s.amplitudes.sum() == pytest.approx(1.0, abs=1e-14)
    assert residual_vibration(s, f, zeta) < 1e-12


@settings(max_examples=25, deadline=None)
@given(zeta=st.floats(min_value=0.0, max_value=0.25), v_tol=st.floats(min_value=0.01, max_value=0.2))
def test_property_ei_v_tol_at_design(zeta: float, v_tol: float) -> None:
    s = ei(3.0, zeta, v_tol)
    assert np.all(s.amplitudes > 0)
    assert residual_vibration(s, 3.0, zeta) == pytest.approx(v_tol, abs=1e-10)


# ------------------------------------------------------------------------- bad inputs


@pytest.mark.parametrize("fn", [zv, zvd, zvdd, ei])
@pytest.mark.parametrize("f_hz", [0.0, -1.0, math.nan, math.inf])
def test_bad_frequency(fn, f_hz: float) -> None:
    with pytest.raises(InputError, match="f_hz"):
        fn(f_hz, 0.05)


@pytest.mark.parametrize("fn", [zv, zvd, zvdd, ei])
@pytest.mark.parametrize("zeta", [-0.01, 1.0, 1.5, math.nan])
def test_bad_zeta(fn, zeta: float) -> None:
    with pytest.raises(InputError, match="zeta"):
        fn(1.0, zeta)


@pytest.mark.parametrize("v_tol", [0.0, 1.0, -0.1, math.nan])
def test_bad_v_tol(v_tol: float) -> None:
    with pytest.raises(InputError, match="v_tol"):
        ei(1.0, 0.0, v_tol)
    with pytest.raises(InputError, match="v_tol"):
        insensitivity(zv(1.0, 0.0), 1.0, 0.0, v_tol)


def test_bad_arguments_elsewhere() -> None:
    s = zv(1.0, 0.0)
    with pytest.raises(InputError, match="f_hz"):
        residual_vibration(s, np.array([1.0, 0.0]), 0.0)
    with pytest.raises(InputError, match="zeta"):
        residual_vibration(s, 1.0, 1.0)
    with pytest.raises(InputError, match="f_design_hz"):
        sensitivity_curve(s, -2.0, 0.0)
    with pytest.raises(InputError, match="ratios"):
        sensitivity_curve(s, 2.0, 0.0, ratios=[0.0, 1.0])
    with pytest.raises(InputError, match="dt"):
        shape(np.ones(10), 0.0, s)
    with pytest.raises(InputError, match="reference"):
        shape(np.array([]), 0.01, s)
    with pytest.raises(InputError, match="reference"):
        shape(np.array([0.0, math.nan]), 0.01, s)
    with pytest.raises(InputError, match="shaper"):
        shape(np.ones(3), 0.01, "zv")  # type: ignore[arg-type]


def test_shaper_is_frozen_and_validated() -> None:
    s = zvd(1.0, 0.1)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.name = "other"  # type: ignore[misc]
    with pytest.raises(ValueError):
        s.amplitudes[0] = 0.0  # read-only array
    with pytest.raises(InputError, match="sum to 1"):
        Shaper(np.array([0.5, 0.4]), np.array([0.0, 1.0]), "bad")
    with pytest.raises(InputError, match="start at 0"):
        Shaper(np.array([0.5, 0.5]), np.array([0.1, 1.0]), "bad")
    with pytest.raises(InputError, match="increasing"):
        Shaper(np.array([0.5, 0.5]), np.array([0.0, 0.0]), "bad")
    with pytest.raises(InputError, match="shape"):
        Shaper(np.array([0.5, 0.5]), np.array([0.0]), "bad")
