"""The catalogue of effects (flexsym.bench.effects): each effect's parameters, how it acts on the bench, what its fit
coordinates mean, and the refusals."""

import dataclasses
import math

import numpy as np
import pytest
from fe_beam import fe_lambdas_with_error
from scipy.integrate import quad

from flexsym.bench.controllers import OpenLoop
from flexsym.bench.effects import EFFECTS, JointFriction, Observed, mass_moment, parse_effect, setting
from flexsym.bench.plant import Bench, simulate
from flexsym.errors import InputError
from flexsym.files.armfile import preset
from flexsym.model.arm import Payload
from flexsym.model.modes import compute_modes

ARM = preset("dma")
FS, FV = ARM.friction.Fs, ARM.friction.Fv
QUIET = {"encoder": False, "noise": None}
NAMES = ("position_dependent_friction", "coulomb_friction", "viscous_friction", "stribeck_friction", "torque_gain",
         "input_delay", "actuator_saturation", "dead_zone", "gravity", "tip_payload", "beam_stiffness", "link_mass",
         "hub_inertia", "modal_damping", "modal_frequency", "joint_stiffness")
UNFITTED = ("channel_timing", "friction_factor", "computation_delay")  # made by the bench; the first fitted by the
# diagnosis in its own way (a nuisance of the acquisition), the last two perturbations of the bench (robustness,
# sensitivity) that coulomb_friction, viscous_friction, input_delay fit


def test_the_catalogue_has_every_effect_with_units_ranges_and_a_fit() -> None:
    # and `discovered`, whose parameters are the terms the diagnosis found (tests/test_discovered.py)
    assert tuple(EFFECTS) == NAMES + ("discovered",) + UNFITTED
    assert EFFECTS["discovered"].terms and EFFECTS["discovered"].fit is None
    for e in (EFFECTS[name] for name in UNFITTED):
        assert e.doc and e.params and e.fit is None
        for p in e.params:
            assert p.unit and p.doc and p.lo <= p.default <= p.hi, (e.name, p.name)
        parse_effect(e.name)
    for e in (EFFECTS[name] for name in NAMES):
        assert e.doc and e.params and e.fit is not None and e.fit.regressor
        for p in e.params:
            assert p.unit and p.doc and p.lo <= p.default <= p.hi, (e.name, p.name)
        assert len(e.fit.scale) == len(e.fit.coords) and all(s > 0 for s in e.fit.scale)
        assert e.fit.lower is None or len(e.fit.lower) == len(e.fit.coords)
        parse_effect(e.name)  # the defaults are valid


@pytest.mark.parametrize("name", NAMES)
def test_the_fit_coordinates_at_zero_mean_the_effect_is_absent(name) -> None:
    # the diagnosis linearises every effect at z = 0; there the bench must be the arm file's own
    fit = EFFECTS[name].fit
    torque = 0.3 * np.sin(np.arange(800) / 40.0) + 0.08
    observed = Observed(float(np.max(np.abs(torque))))  # a saturation absent: its limit at the peak command
    given = {k: v[0] for k, v in fit.grid.items()} | (fit.fixed(ARM, observed) if fit.fixed else {})
    s = setting(name, fit.values((0.0,) * len(fit.coords), given), "test")
    plain, with_null = Bench(ARM, 3, **QUIET), Bench(ARM, 3, effects=(s,), **QUIET)
    drive = OpenLoop(torque)
    a, b = simulate(plain, drive, 0.2, theta0=0.4), simulate(with_null, drive, 0.2, theta0=0.4)
    # the re-computed payload modes and the gravity torque sin(0) come out exact to rounding
    assert np.max(np.abs(a.x - b.x)) < 1e-12


def test_friction_levels() -> None:
    law = JointFriction(FS, FV)
    pdf = parse_effect("position_dependent_friction:a=0.3,phase=1").build(law)
    assert pdf.levels(1.0) == pytest.approx((1.3 * FS, 1.3 * FS))
    assert pdf.levels(np.array([1.0, 1.0 + math.pi]))[0] == pytest.approx([1.3 * FS, 0.7 * FS])
    assert parse_effect("coulomb_friction:delta=0.01").build(law).levels(0.0) == pytest.approx((FS + 0.01,) * 2)
    assert parse_effect("viscous_friction:delta=0.01").build(law).Fv == pytest.approx(FV + 0.01)
    st = parse_effect("stribeck_friction:ratio=2,velocity=0.1").build(law)
    assert st.levels(0.0, 0.0) == pytest.approx((2 * FS, 2 * FS))  # the curve joins the static level at rest
    assert st.levels(0.0, 0.1)[0] == pytest.approx(FS * (1 + math.exp(-1)))
    assert st.levels(0.0, 1.0)[0] == pytest.approx(FS, rel=1e-40)  # exp(-100)
    assert st.levels(0.0) == pytest.approx((FS, 2 * FS))  # speed unknown: Coulomb while sliding
    # the effects compose: a position-dependent factor scales a changed Coulomb level
    both = parse_effect("position_dependent_friction:a=0.5,phase=0").build(
        parse_effect("coulomb_friction:delta=0.01").build(law))
    assert both.levels(0.0)[0] == pytest.approx(1.5 * (FS + 0.01))


def test_stribeck_breakaway_on_the_bench() -> None:
    # the static level is ratio x Fc: 1.8 Fs holds the joint with ratio 2 and moves it with ratio 1.5
    drive = OpenLoop(np.full(800, 1.8 * FS))
    held = simulate(Bench(ARM, 3, effects=(parse_effect("stribeck_friction:ratio=2"),), **QUIET), drive, 0.2)
    moved = simulate(Bench(ARM, 3, effects=(parse_effect("stribeck_friction:ratio=1.5"),), **QUIET), drive, 0.2)
    assert held.stuck.all() and not moved.stuck[-1]


def test_stribeck_curve_on_the_bench() -> None:
    # A joint sliding at 0.05 rad/s under a steady 1.5 Fs meets 1.78 Fs on the Stribeck curve (ratio 2,
    # 0.1 rad/s): it slows and sticks. With the level held at the Coulomb value it would speed up.
    bench = Bench(ARM, 1, effects=(parse_effect("stribeck_friction:ratio=2,velocity=0.1"),), **QUIET)
    x0 = np.zeros(4)
    x0[2] = 0.05
    run = simulate(bench, OpenLoop(np.full(800, 1.5 * FS)), 0.2, x0=x0)
    assert run.stuck[-1] and run.x[-1, 0] < 0.05 * 0.2


def test_command_effects() -> None:
    drive = OpenLoop(np.sin(np.arange(400) / 7.0))
    gain = simulate(Bench(ARM, 3, friction=False, effects=(parse_effect("torque_gain:factor=0.8"),), **QUIET),
                    drive, 0.1)
    assert np.allclose(gain.tau_motor, 0.8 * gain.tau)
    # a delay of m + f ticks gives the tick-average of the delayed staircase: (1 - f) u[k-m] + f u[k-m-1]
    dt = 1 / ARM.sensors.sample_rate_hz
    for ticks in (0.0, 1.0, 2.5, 3.25):
        run = simulate(Bench(ARM, 3, friction=False, effects=(parse_effect(f"input_delay:delay={ticks * dt}"),),
                             **QUIET), drive, 0.1)
        u = np.concatenate([np.zeros(8), run.tau])
        k = np.arange(len(run.tau)) + 8
        m, f = int(ticks), ticks - int(ticks)
        expected = (1 - f) * u[k - m] + f * u[k - m - 1]
        assert np.allclose(run.tau_motor, expected, atol=1e-12), ticks


def test_input_nonlinearities_on_the_bench() -> None:
    # the record keeps the command; the arm gets it clipped to the amplifier's limit, or through the dead zone
    drive = OpenLoop(0.8 * np.sin(np.arange(400) / 7.0))
    bench = Bench(ARM, 3, friction=False, **QUIET)
    plain = simulate(bench, drive, 0.1)
    sat = simulate(dataclasses.replace(bench, effects=(parse_effect("actuator_saturation:limit=0.3"),)), drive, 0.1)
    assert np.all(sat.tau == plain.tau) and np.max(np.abs(plain.tau)) > 0.7
    assert np.all(sat.tau_motor == np.clip(plain.tau, -0.3, 0.3))
    dead = simulate(dataclasses.replace(bench, effects=(parse_effect("dead_zone:width=0.1"),)), drive, 0.1)
    expected = np.sign(plain.tau) * np.maximum(np.abs(plain.tau) - 0.1, 0.0)
    assert np.allclose(dead.tau_motor, expected, rtol=0, atol=1e-15) and np.any(dead.tau_motor == 0.0)
    assert np.any(np.abs(dead.x[:, 0] - plain.x[:, 0]) > 1e-4)  # the arm moved less
    # the bench's own limit clips before the amplifier: a limit above it changes nothing
    wide = simulate(Bench(ARM, 3, friction=False, torque_max=0.5,
                          effects=(parse_effect("actuator_saturation:limit=2"),), **QUIET), drive, 0.1)
    assert np.all(wide.tau_motor == np.clip(plain.tau, -0.5, 0.5))


def test_channel_timing_samples_the_link_later_than_the_encoder() -> None:
    # the same held torques at twice the rate give the states half a tick in (exact ZOH steps: 1e-12 of the
    # motion, the rounding of two step chains); a whole tick is the next sample of the aligned run
    rate = ARM.sensors.sample_rate_hz
    u = 0.3 * np.sin(np.arange(800) / 11.0) + 0.05
    bench = Bench(ARM, 3, friction=False, **QUIET)
    fine = Bench(dataclasses.replace(ARM, sensors=dataclasses.replace(ARM.sensors, sample_rate_hz=2 * rate)), 3,
                 friction=False, **QUIET)
    plain = simulate(bench, OpenLoop(u), 0.2)
    half = simulate(fine, OpenLoop(np.repeat(u, 2)), 0.2)
    timed = simulate(dataclasses.replace(bench, effects=(
        parse_effect("channel_timing:theta_t=0.5,tip_acc=1,kappa=-0.5"),)), OpenLoop(u), 0.2)
    scale = np.max(np.abs(plain.theta_t))
    assert np.all(timed.theta_c == plain.theta_c) and np.all(timed.x == plain.x)  # the encoder and the arm
    assert np.max(np.abs(timed.theta_t - half.theta_t[1::2])) < 1e-12 * scale
    assert np.max(np.abs(timed.tip_acc[:-1] - plain.tip_acc[1:])) < 1e-12 * np.max(np.abs(plain.tip_acc))
    assert np.max(np.abs(timed.kappa[1:] - half.kappa[1:-1:2])) < 1e-12 * np.max(np.abs(plain.kappa))
    assert np.max(np.abs(timed.theta_t - plain.theta_t)) > 1e-4 * scale  # it does shift
    # with stick-slip, a whole tick is still the next sample of the aligned run
    drive = OpenLoop(np.r_[np.full(300, 2.0 * FS), np.zeros(500)])
    stuck = Bench(ARM, 3, **QUIET)
    a = simulate(stuck, drive, 0.2)
    b = simulate(dataclasses.replace(stuck, effects=(parse_effect("channel_timing:theta_t=1,tip_acc=0,kappa=0"),)),
                 drive, 0.2)
    assert a.events > 0 and np.max(np.abs(b.theta_t[:-1] - a.theta_t[1:])) < 1e-15


def test_position_friction_harmonic() -> None:
    # k = 2: the level repeats every half turn and is lowest a quarter turn from its largest
    law = parse_effect("position_dependent_friction:a=0.3,phase=2,k=2").build(JointFriction(FS, FV))
    assert law.levels(1.0) == pytest.approx((1.3 * FS, 1.3 * FS))
    assert law.levels(np.array([1.0 + math.pi, 1.0 + math.pi / 2]))[0] == pytest.approx([1.3 * FS, 0.7 * FS])
    # the default k = 1 is the variation once a turn
    once = parse_effect("position_dependent_friction:a=0.3,phase=1").build(JointFriction(FS, FV))
    assert once.levels(1.0 + math.pi)[0] == pytest.approx(0.7 * FS)
    bench = Bench(ARM, 3, effects=(parse_effect("position_dependent_friction:a=0.3,phase=2,k=2"),), **QUIET)
    held = simulate(bench, OpenLoop(np.full(800, 1.1 * FS)), 0.2, theta0=1.0 + math.pi)
    moved = simulate(bench, OpenLoop(np.full(800, 1.1 * FS)), 0.2, theta0=1.0 + math.pi / 2)
    assert held.stuck.all() and not moved.stuck[1:].all()
    with pytest.raises(InputError, match="k=1.5 must be a whole number"):
        parse_effect("position_dependent_friction:k=1.5").build(JointFriction(FS, FV))


def test_gravity_torque_follows_from_the_link_and_payload() -> None:
    # S = integral of rho x over the link + Mp l: the first mass moment, by quadrature
    arm = dataclasses.replace(ARM, payload=Payload(0.2, 0.0))
    b = arm.beam
    S = quad(lambda x: b.rho * x, 0, b.length)[0] + 0.2 * b.length
    assert mass_moment(arm) == pytest.approx(S, rel=1e-12)
    fixed = EFFECTS["gravity"].fit.fixed(arm, Observed(1.0))
    g = parse_effect(f"gravity:tilt=0.1,phase=0.5,mass_moment={fixed['mass_moment']}").build().runner()
    # downhill at theta = phase: no torque there, a restoring one either side of it
    assert g(0.0, 0.5) == pytest.approx(0.0, abs=1e-15)
    assert g(0.0, 0.5 - math.pi / 2) == pytest.approx(S * 9.80665 * math.sin(0.1))
    assert g(0.0, 0.6) < 0 < g(0.0, 0.4)
    assert EFFECTS["gravity"].params[2].default == pytest.approx(mass_moment(ARM))  # the DMA link's


def test_model_effects_change_the_modes() -> None:
    base = compute_modes(ARM, 8)
    heavy = parse_effect("tip_payload:Mp=0.05,Jp=1e-5").build(base)
    b, p = ARM.beam, ARM.payload
    assert heavy.J == pytest.approx(ARM.J0 + b.rho * b.length**3 / 3 + (p.Mp + 0.05) * b.length**2 + p.Jp + 1e-5,
                                    rel=1e-14)
    # the frequencies against an independent model: the 80-element Hermite beam of fe_beam.py with the payload
    # added, within its discretisation and rounding bounds (Rayleigh-Ritz: FE frequencies lie above the true)
    lam, disc, rnd = fe_lambdas_with_error(b.length, b.EI, b.rho, ARM.J0, p.Mp + 0.05, p.Jp + 1e-5, count=8)
    got = heavy.beta * b.length
    assert np.all(got <= lam + rnd) and np.all(got >= lam - disc - rnd), (got - lam) / (disc + rnd)
    assert np.all(heavy.omega < base.omega)  # a heavier tip lowers every frequency
    # identified frequencies are scaled by the beam model's ratio with / without the payload
    ident = preset("dma-identified")
    m0 = compute_modes(ident, 3)
    m1 = parse_effect("tip_payload:Mp=0.05").build(m0)
    model_ratio = compute_modes(dataclasses.replace(ident, payload=Payload(0.05, 0.0),
                                                    modes=dataclasses.replace(ident.modes, frequencies_hz=None,
                                                                              dphi0=None)), 3).omega_model
    assert np.allclose(m1.omega / m0.omega, model_ratio / m0.omega_model, rtol=1e-12)
    damped = parse_effect("modal_damping:mode=2,factor=10").build(base)
    assert damped.zeta[1] == pytest.approx(10 * base.zeta[1]) and np.all(np.delete(damped.zeta, 1) ==
                                                                           np.delete(base.zeta, 1))
    shifted = parse_effect("modal_frequency:mode=1,factor=0.9").build(base)
    assert shifted.omega[0] == pytest.approx(0.9 * base.omega[0]) and np.all(shifted.omega[1:] == base.omega[1:])


def test_physical_effects_move_all_modes_together() -> None:
    # EI, rho, J0 multiplied: J and every frequency against the independent 80-element Hermite beam with the
    # changed parameter, within its bounds; a stiffer beam keeps its shapes and scales every frequency by sqrt
    base = compute_modes(ARM, 8)
    b = ARM.beam
    stiff = parse_effect("beam_stiffness:factor=1.06").build(base)
    assert np.allclose(stiff.omega / base.omega, math.sqrt(1.06), rtol=1e-9)
    assert np.allclose(stiff.shape(np.linspace(0, b.length, 7)), base.shape(np.linspace(0, b.length, 7)),
                       atol=1e-9)
    assert stiff.J == base.J
    for name, (EI, rho, J0) in {"beam_stiffness": (1.3 * b.EI, b.rho, ARM.J0),
                                "link_mass": (b.EI, 1.3 * b.rho, ARM.J0),
                                "hub_inertia": (b.EI, b.rho, 1.3 * ARM.J0)}.items():
        m = parse_effect(f"{name}:factor=1.3").build(base)
        assert m.J == pytest.approx(J0 + rho * b.length**3 / 3, rel=1e-14), name
        lam, disc, rnd = fe_lambdas_with_error(b.length, EI, rho, J0, count=8)
        omega = (lam / b.length) ** 2 * math.sqrt(EI / rho)
        lo, hi = ((lam - disc - rnd) / b.length) ** 2 * math.sqrt(EI / rho), ((lam + rnd) / b.length) ** 2 * \
            math.sqrt(EI / rho)
        assert np.all(m.omega <= hi) and np.all(m.omega >= lo), (name, m.omega / omega - 1)
    # identified frequencies are scaled by the beam model's ratio, as for the payload
    ident = compute_modes(preset("dma-identified"), 3)
    soft = parse_effect("beam_stiffness:factor=0.81").build(ident)
    assert np.allclose(soft.omega / ident.omega, 0.9, rtol=1e-9)


@pytest.mark.parametrize("text, build, match", [
    ("coulomb_friction:delta=-0.06", lambda s: s.build(JointFriction(FS, FV)), "Fs \\+ delta = .* is negative"),
    ("viscous_friction:delta=-0.03", lambda s: s.build(JointFriction(FS, FV)), "Fv \\+ delta = .* is negative"),
    ("modal_damping:mode=9", lambda s: s.build(compute_modes(ARM, 8)), "mode=9 must be a whole number from 1"),
    ("modal_frequency:mode=1.5", lambda s: s.build(compute_modes(ARM, 3)), "mode=1.5 must be a whole number"),
    ("modal_damping:mode=3,factor=200", lambda s: s.build(compute_modes(ARM, 3)), "zeta_3 = 1.6 >= 1"),
])
def test_refusals_that_need_the_arm(text, build, match) -> None:
    with pytest.raises(InputError, match=match):
        build(parse_effect(text))


@pytest.mark.parametrize("text, match", [
    ("stribeck_friction:ratio=0.5", "ratio=0.5 is outside \\[1, 10\\]"),
    ("stribeck_friction:velocity=2", "velocity=2 is outside"),
    ("input_delay:delay=-0.001", "delay=-0.001 is outside"),
    ("gravity:tilt=2", "tilt=2 is outside"),
    ("tip_payload:Mp=-1", "Mp=-1 is outside"),
    ("torque_gain:gain=2", "has no parameter 'gain'"),
    ("actuator_saturation:limit=0", "limit=0 is outside"),
    ("dead_zone:width=-1", "width=-1 is outside"),
    ("channel_timing:theta_t=3", "theta_t=3 is outside"),
    ("position_dependent_friction:k=0", "k=0 is outside"),
])
def test_refusals_of_the_values(text, match) -> None:
    with pytest.raises(InputError, match=match):
        parse_effect(text)


@pytest.mark.parametrize("text", ["torque_gain:factor=0.9", "input_delay:delay=0.00113",
                                  "actuator_saturation:limit=0.2", "dead_zone:width=0.05"])
def test_a_command_stage_over_a_record_is_its_runner_sample_by_sample(text) -> None:
    # the compiled run the predictor uses against the stage's runner, one call a sample: the same arithmetic, so
    # equal to rounding (1e-15 of the torque's scale: FMA contraction may differ between the two)
    u = 0.3 * np.random.default_rng(1).normal(size=4000)
    stage = parse_effect(text).build(2.5e-4)
    runner = stage.runner()
    assert np.allclose(stage.run(u), [runner(x) for x in u], rtol=0, atol=1e-15 * np.max(np.abs(u)))
