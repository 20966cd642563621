"""The rest of the pipeline on elastic-joint arms: the PD on the motor angle, the bench runs, the comparison,
the C evaluator and the command line.

Main case: `flexsym.planning.joint.harmonic_drive_arm` (the dma arm behind a 300 N m/rad joint with a 2.5e-3 kg m^2
rotor,
four planning modes), 180 deg in 1.2 s; beside it the published case (2 kg tip mass, 90 deg in 1 s).
"""

import contextlib
import dataclasses
import io
import json
import math
import shutil
import subprocess
import sys

import numpy as np
import pytest
from test_codegen import errors_against_python, random_samples

from flexsym.bench.controllers import LawController, pd_gains
from flexsym.bench.experiment import experiment, true_residual_tip_deflection
from flexsym.bench.laws import make_controller
from flexsym.bench.plant import Bench, simulate
from flexsym.cli import main
from flexsym.codegen import build, generate, load, spec_from_arm
from flexsym.files.armfile import arm_to_toml, preset
from flexsym.model.arm import Joint
from flexsym.model.lti import first_mode
from flexsym.model.modal import ModalModel
from flexsym.model.modes import compute_modes
from flexsym.paper import KD, KP
from flexsym.planning.joint import (
    PD_BANDWIDTH_RATIO,
    harmonic_drive_arm,
    joint_model,
    joint_plan,
    motor_pd_gains,
    published_arm,
)
from flexsym.planning.plan import make_plan
from flexsym.planning.robust import closed_loop
from flexsym.studies.compare import compare

HD = harmonic_drive_arm()
HD5 = dataclasses.replace(HD, actuator=dataclasses.replace(HD.actuator, torque_max=5.0))  #: the plan needs 3.3 N m
HAS_CC = shutil.which("gcc") is not None or shutil.which("cc") is not None


def _smallest_damping(model, kp, kd, friction) -> float:
    ev = np.linalg.eigvals(closed_loop(model, kp, kd, friction))
    ev = ev[ev.imag > 0]
    return float(np.min(-ev.real / np.abs(ev)))


def _cap(arm) -> float:
    fs = arm.sensors.sample_rate_hz
    return 1.0 / (fs * (1.0 - math.exp(-2 * math.pi * 300.0 / fs)))  # kd / kp at the encoder bound


# --- the gains ---------------------------------------------------------------------------------


def test_the_rule_gives_the_papers_gains_on_the_papers_arm():
    """On the rigid DMA arm the rule's kp is the paper's to 0.2 %, and the paper's kd is 0.8-0.9 of the encoder
    bound that caps the rule's kd (the unbounded optimum is 26x larger)."""
    arm = preset("dma")
    model = ModalModel(compute_modes(arm))
    kp, kd = motor_pd_gains(model, arm.friction, encoder_counts=16000)
    assert kp == pytest.approx(KP, rel=2e-3)
    assert math.sqrt(KP / model.J) / model.modes.omega[0] == pytest.approx(PD_BANDWIDTH_RATIO, rel=2e-3)
    assert kd == pytest.approx(kp * _cap(arm), rel=1e-12) and 0.8 < KD / kd < 0.9
    assert motor_pd_gains(model, arm.friction)[1] > 20 * kd


def test_rigid_arms_keep_the_papers_gains_bit_for_bit():
    arm = preset("dma")
    assert pd_gains(arm) == (KP, KD)
    plan = make_plan(ModalModel(compute_modes(arm)), 2.2, math.pi, 0.0, 19)
    law = make_controller("ff+fc+pd", plan, arm).law
    assert (law.kp, law.kd) == (KP, KD)


def test_the_joint_preset_is_the_dma_arm_behind_the_joint():
    dma, hd = preset("dma"), preset("dma-joint")
    assert hd == harmonic_drive_arm()
    assert dataclasses.replace(hd, name=dma.name, joint=None, modes=dma.modes) == dma
    assert hd.joint == Joint(300.0, 2.5e-3) and hd.modes.count == 4 and hd.modes.damping[3] == dma.modes.damping[2]


def test_every_entry_point_defaults_to_the_arms_gains(tmp_path):
    """The library's slew and fx.simulate, the compensated controller and fx.generate_c take the motor PD of a joint
    arm when no gains are given (not the paper's, which suit only the paper's rigid arm)."""
    import flexsym as fx
    from flexsym.bench.compensation import compensated_controller

    arm = harmonic_drive_arm()
    plan = make_plan(ModalModel(compute_modes(arm)), 1.2, math.pi, 0.0, 19)
    gains = pd_gains(arm, plan.model)
    assert gains != (KP, KD)
    law = experiment(Bench(arm, 8), "ff+fc+pd", plan, window=0.01).controller.law
    assert (law.kp, law.kd) == gains
    law = fx.simulate(arm, plan, duration=plan.T + 0.01).controller.law
    assert (law.kp, law.kd) == gains
    law = compensated_controller("ff+fc+pd", plan, arm).law
    assert (law.kp, law.kd) == gains  # an arm without effects: gain 1
    fx.generate_c(arm, tmp_path / "c")
    info = load(build(tmp_path / "c")).info
    assert (info["kp"], info["kd"]) == pd_gains(arm)


def test_motor_kd_maximises_the_smallest_closed_loop_damping():
    """Published arm (no encoder, no friction): kd x 1.3 or / 1.3 damps the least damped mode less; the first
    mode of the 8-mode bench's loop is damped 0.025 against 2.8e-5 with the paper's gains."""
    arm = published_arm(2.0)
    model = joint_model(arm)
    kp, kd = pd_gains(arm)
    assert kp == pytest.approx(model.J * (PD_BANDWIDTH_RATIO * model.modes.omega[0]) ** 2)
    best = _smallest_damping(model, kp, kd, None)
    assert best > _smallest_damping(model, kp, 1.3 * kd, None)
    assert best > _smallest_damping(model, kp, kd / 1.3, None)
    bench = ModalModel(compute_modes(arm, 8))
    assert first_mode(bench, kp, kd).damping_ratio > 0.02
    assert first_mode(bench, KP, KD).damping_ratio < 1e-4


def test_the_encoder_caps_kd():
    """Harmonic-drive arm: the optimum (1.4 N m s/rad) would move the torque by 0.8 N m per encoder count; kd is
    held at kp / (f_s (1 - a)), where a count moves the D term as much as the P term."""
    model = joint_model(HD)
    kp, kd = pd_gains(HD)
    assert kd == pytest.approx(kp * _cap(HD), rel=1e-12)
    free = motor_pd_gains(model, HD.friction)[1]
    assert free > 50 * kd and _smallest_damping(model, kp, free, HD.friction) > 5 * _smallest_damping(
        model, kp, kd, HD.friction)


# --- the bench -----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def hd_slews():
    """ff+fc+pd and rigid_pd on the harmonic-drive arm's bench (8 modes, stick-slip on the motor, encoder on the
    motor, noise), 180 deg in 1.2 s, actuator lifted to 5 N m (the plan needs 3.3 N m)."""
    plan = joint_plan(HD, math.pi, 1.2, degree=19)
    bench = Bench(HD, torque_max=5.0)
    kp, kd = pd_gains(HD)
    return {kind: experiment(bench, kind, plan, kp=kp, kd=kd) for kind in ("ff+fc+pd", "rigid_pd")}


def test_harmonic_drive_slew_ends_at_rest_within_a_few_counts(hd_slews):
    """Measured: 1 count of final joint error, 0.68 mrad measured (0.23 true) residual tip deflection, against
    10.7 mrad (true 10.5) and 147 count changes for the rigid comparison law."""
    s, rigid = hd_slews["ff+fc+pd"], hd_slews["rigid_pd"]
    q = s.run.bench.resolution
    assert abs(s.metrics.final_joint_error) <= 3 * q
    assert s.metrics.hunting_counts == 0
    ours, theirs = (true_residual_tip_deflection(x.run, 1.2) for x in (s, rigid))
    assert ours < 5e-4 and theirs > 10 * ours
    assert s.metrics.residual_tip_deflection_peak < 1e-3


def test_published_slew_with_the_motor_gains():
    """The published 2 kg case on its 8-mode bench: the final joint error falls from 5.8 mrad (paper's gains)
    to 0.1 mrad or less; the residual is that of the three unplanned modes the motor cannot damp
    (Theta_4..8 < 0.021 against phi_i'(0) up to 6.2), so it does not settle within 3 s (README)."""
    arm = published_arm(2.0)
    plan = joint_plan(arm, math.pi / 2, 1.0, degree=15)
    bench = Bench(arm)
    ours = experiment(bench, "ff+fc+pd", plan, kp=pd_gains(arm)[0], kd=pd_gains(arm)[1], window=3.0)
    paper = experiment(bench, "ff+fc+pd", plan, kp=KP, kd=KD, window=3.0)
    assert abs(ours.metrics.final_joint_error) < 1e-4 and abs(paper.metrics.final_joint_error) > 1e-3


# --- the comparison ------------------------------------------------------------------------------


def test_compare_runs_on_the_joint_arm_with_its_gains():
    c = compare(HD, 1.2, math.pi, planners=("polynomial", "bang_coast_bang", "rigid_pd", "zv"),
                with_min_time=False, freq_factors=())
    d = c.as_dict()
    assert (d["gains"]["kp"], d["gains"]["kd"]) == pd_gains(HD)
    for p in c.planners.values():
        assert (p.law.kp, p.law.kd) == pd_gains(HD)
    true = {n: p.at_factor(1.0).true_residual_tip_deflection_peak for n, p in c.planners.items()}
    assert max(true["polynomial"], true["bang_coast_bang"], true["zv"]) < true["rigid_pd"] / 10


def _cli(argv, tmp_path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", "import sys; from flexsym.cli import main; sys.exit(main())", *argv],
                          capture_output=True, text=True, cwd=tmp_path)


@pytest.mark.parametrize(("arm", "planner", "code", "words"), [
    (published_arm(2.0), "zv", 2, "--time: the zv shaper"),  # 2.6 s of shaper in a 1 s move
], ids=["published-zv"])
def test_compare_refuses_a_planner_in_one_line(tmp_path, arm, planner, code, words):
    (tmp_path / "arm.toml").write_text(arm_to_toml(arm))
    p = _cli(["compare", "--arm", "arm.toml", "--angle", "90", "--time", "1", "--planners", planner, "--json"],
             tmp_path)
    errors = [line for line in p.stderr.splitlines() if not line.startswith("  ")]
    assert p.returncode == code and p.stdout == "" and "Traceback" not in p.stderr
    assert len(errors) == 1 and errors[0].startswith("error: ") and words in errors[0]
    assert f"(planner {planner})" in errors[0]


def test_cli_simulate_and_codegen_use_the_arms_gains(tmp_path):
    (tmp_path / "hd.toml").write_text(arm_to_toml(HD))
    kp, kd = pd_gains(HD)
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        assert main(["simulate", "--arm", str(tmp_path / "hd.toml"), "--angle", "180", "--time", "1.2",
                     "--torque-max", "5", "--json"]) == 0
    assert f"kp = {kp:g} N m/rad, kd = {kd:g} N m s/rad" in json.loads(out.getvalue())["first_mode"]["loop"]
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        assert main(["codegen", "--arm", str(tmp_path / "hd.toml"), "--out", str(tmp_path / "gen"), "--json"]) == 0
    baked = json.loads(out.getvalue())["baked"]
    assert (baked["kp"], baked["kd"]) == (kp, kd)


# --- the C evaluator -----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def hd_compiled(tmp_path_factory):
    spec = spec_from_arm(HD5, 19, *pd_gains(HD5))
    folder = tmp_path_factory.mktemp("codegen_joint") / "torque"
    generate(spec, folder)
    return spec, load(build(folder))


@pytest.mark.skipif(not HAS_CC, reason="needs a C compiler")
def test_compiled_joint_law_equals_the_python_law(hd_compiled):
    """tests/test_codegen.py's check on the harmonic-drive arm (four modes, its gains): 10^5 random samples of
    (t, theta_i, theta_f, T, theta_c, dtheta_c), each output within 1e-12 of its scale in the motion."""
    spec, compiled = hd_compiled
    rng = np.random.default_rng(20261216)
    n = 0
    for plan, t, theta_c, dtheta_c in random_samples(spec, rng):
        for name, err, scale in errors_against_python(compiled, spec, plan, t, theta_c, dtheta_c)[1]:
            assert np.all(err <= 1e-12 * scale + 1e-15), (name, plan.T)
        n += t.size
    assert n == 100_000


@pytest.mark.skipif(not HAS_CC, reason="needs a C compiler")
def test_bench_with_the_compiled_joint_law_reproduces_the_python_run(hd_compiled):
    spec, compiled = hd_compiled
    plan = make_plan(spec.model, 1.2, math.pi, 0.0, 19)
    bench = Bench(HD5)
    python = simulate(bench, make_controller("ff+fc+pd", plan, HD5), 2.0, seed=3)
    c_run = simulate(bench, LawController(compiled.law(plan), HD5.sensors.sample_rate_hz), 2.0, seed=3)
    assert np.max(np.abs(c_run.theta_c_true - python.theta_c_true)) <= 1e-9
    assert abs(python.theta_c[-1] - math.pi) < 5 * bench.resolution


def test_compare_refuses_an_unknown_planner(tmp_path):
    p = _cli(["compare", "--planners", "polynomial,bogus", "--time", "1.2"], tmp_path)
    assert p.returncode == 2 and p.stdout == "" and p.stderr.startswith("error: --planners: unknown planner 'bogus'")
    assert p.stderr.count("\n") == 1
