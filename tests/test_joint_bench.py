"""Smoke tests of the bench (flexsym.bench.plant) and the C evaluator (flexsym.codegen) on an elastic-joint arm.

The bench runs the arm through the same modal model (torque on the rotor, encoder on the motor); only the
noise-free planning bench is checked. The C evaluator takes the planner's (coupled) operators."""

import dataclasses
import math

import numpy as np

from flexsym.bench.experiment import experiment, true_residual_tip_deflection
from flexsym.bench.plant import planning_bench
from flexsym.codegen import TorqueSpec, build, generate, load, spec_from_arm
from flexsym.model.arm import Joint
from flexsym.planning.joint import joint_plan, published_arm


def test_feedforward_on_the_planning_bench_ends_at_rest():
    """The 4 kHz bench, fed tau_d alone, leaves < 1e-6 of the move's peak tip deflection (from the motor)."""
    arm = dataclasses.replace(published_arm(2.0), joint=Joint(100.0, 1.0, 0.5))
    plan = joint_plan(arm, math.pi / 2, 1.0, degree=19)
    s = experiment(planning_bench(arm), "ff", plan, window=0.5)
    run = s.run
    bend = np.abs(run.true("theta_t") - run.theta_c_true)
    assert true_residual_tip_deflection(run, plan.T) < 1e-6 * bend.max()
    assert abs(run.theta_c_true[-1] - math.pi / 2) < 1e-6


def test_c_evaluator_of_a_joint_arm_gives_the_plan(tmp_path):
    """The generated C torque (codegen) of a joint arm with a damper: tau_ff = tau_d and the motor reference
    theta_c_ref = the plan's theta_m, 1e-12 of their peaks."""
    arm = dataclasses.replace(published_arm(2.0), joint=Joint(100.0, 1.0, 0.5))
    spec = spec_from_arm(arm, 19)
    ff = TorqueSpec(spec.model, 19, 0.0, 0.0, None, math.inf)
    generate(ff, tmp_path / "ff")
    plan = joint_plan(arm, math.pi / 2, 1.0, degree=19)
    law = load(build(tmp_path / "ff")).law(plan)
    t = np.linspace(-0.2, 1.4, 3001)
    tau, tau_ff, ref, _ = law.evaluate(t, 0.0, 0.0)
    tau_d, theta_m = plan.tau_d(t), plan.theta_c_ref(t)
    assert np.max(np.abs(tau_ff - tau_d)) <= 1e-12 * np.max(np.abs(tau_d))
    assert np.max(np.abs(ref - theta_m)) <= 1e-12 * np.max(np.abs(theta_m))
