"""The bench (flexsym.bench.plant) on elastic-joint arms against an independent finite-element model.

The FE model is tests/fe_beam.py's: Hermite cubic beam (consistent mass) on the total displacement, a rotor dof
tied to the hub rotation by the joint spring, the torque on the rotor dof. It is solved here in its own modes,
each stepped exactly under the bench's zero-order-held torque, so the two differ only by the bench's modal
truncation (8 modes) and the FE's discretisation (60 elements: frequencies within ~1e-6 of converged ones for the
modes that matter, tests/test_joint_modes.py).

Checked: a feedforward and a closed-loop slew's motor, hub and tip angles (the bench against the FE with all its
modes, and against the FE cut to the bench's modes); the encoder reads the motor; friction holds the motor (a
stuck joint leaves the link ringing at the frequencies of the FE model with the rotor held, not with the hub held).
"""

import dataclasses
import math

import numpy as np
import pytest
import scipy.linalg
from fe_beam import assemble, assemble_joint

from flexsym.bench.controllers import OpenLoop, pd_gains
from flexsym.bench.experiment import experiment
from flexsym.bench.laws import make_controller
from flexsym.bench.plant import Bench, simulate
from flexsym.model.arm import Arm, Friction
from flexsym.planning.joint import harmonic_drive_arm, joint_plan, published_arm

ELEMENTS = 60


def _undamped(arm: Arm, friction: Friction | None = None) -> Arm:
    return dataclasses.replace(arm, modes=dataclasses.replace(arm.modes, damping=(0.0,)),
                               friction=friction or Friction())


def _fe_matrices(arm: Arm) -> tuple[np.ndarray, np.ndarray]:
    b, j, p = arm.beam, arm.joint, arm.payload
    return assemble_joint(b.length, b.EI, b.rho, arm.J0, p.Mp, p.Jp, j.stiffness, j.rotor_inertia, ELEMENTS)


def fe_response(arm: Arm, controller, ticks: int, dt: float, flexible: int | None = None) -> dict[str, np.ndarray]:
    """Motor, hub and tip angle of the undamped FE model at t_k = k dt, from rest, under the torque
    controller.step(k, t_k, motor angle) held over [t_k, t_k+1): the rigid mode and the first `flexible` flexible
    modes (all if None), each stepped exactly."""
    K, M = _fe_matrices(arm)
    w2, Phi = scipy.linalg.eigh(K, M)
    w = np.sqrt(np.clip(w2, 0.0, None))
    w[0] = 0.0  # the rigid mode
    if flexible is not None:
        w, Phi = w[: flexible + 1], Phi[:, : flexible + 1]
    g = Phi[-1]  # the torque acts on the rotor dof (the last), which is also what the encoder reads
    c, s = np.cos(w * dt), np.sin(w * dt)
    w_safe = np.where(w > 0, w, 1.0)
    s_w = np.where(w > 0, s / w_safe, dt)
    f_q = np.where(w > 0, (1 - c) / w_safe**2, dt**2 / 2)
    q, v = np.zeros_like(w), np.zeros_like(w)
    out = np.empty((ticks, w.size))
    controller.reset()
    for k in range(ticks):
        out[k] = q
        u = controller.step(k, k * dt, float(g @ q))
        q, v = q * c + v * s_w + g * u * f_q, -q * w * s + v * c + g * u * s_w
    X = out @ Phi.T  # dofs: u'(0), (u, u') at the nodes, ..., u(l), u'(l), rotor angle
    return {"motor": X[:, -1], "hub": X[:, 0], "tip": X[:, -3] / arm.beam.length}


def _bench_signals(run, bench: Bench) -> dict[str, np.ndarray]:
    m = bench.model.modes
    return {"motor": run.theta_c_true, "hub": run.x[:, 0] + run.x[:, 1 : m.n + 1] @ m.hub_slope,
            "tip": run.true("theta_t")}


CASES = {"harmonic drive, 180 deg in 1.2 s": (harmonic_drive_arm(), math.pi, 1.2),
         "published 2 kg, 90 deg in 1 s": (published_arm(2.0), math.pi / 2, 1.0)}


@pytest.mark.parametrize("case", CASES.values(), ids=CASES.keys())
def test_feedforward_slew_matches_the_fe_model(case):
    """The 8-mode bench fed tau_d (planned on the arm file's modes) against the FE model.

    Against the FE cut to the same 8 flexible modes the only difference is the discretisation: within 1e-6 rad
    (measured 4e-8 to 8e-8). Against the FE with all its modes the bench also misses the modes it truncates: its
    error is then within the FE's own share of those modes (the difference of the two FE runs) + 1e-6 rad. That
    share is what the bench leaves out: 1e-8 rad on the harmonic-drive arm, 2.9e-4 rad of hub angle on the
    published arm, whose phi_i'(0) grow with i (its tip deflection peaks at 8.8 rad)."""
    arm, theta_f, T = case
    arm = _undamped(arm)
    plan = joint_plan(arm, theta_f, T, degree=19)
    bench = Bench(arm, 8, friction=False, encoder=False, noise=None, torque_max=math.inf)
    run = experiment(bench, "ff", plan, window=0.5).run
    dt = 1.0 / bench.sample_rate_hz
    ours = _bench_signals(run, bench)
    full, cut = (fe_response(arm, OpenLoop(run.tau), run.t.size, dt, f) for f in (None, 8))
    for name in ("motor", "hub", "tip"):
        assert np.max(np.abs(ours[name] - cut[name])) <= 1e-6, name
        share = np.max(np.abs(full[name] - cut[name]))
        assert np.max(np.abs(ours[name] - full[name])) <= share + 1e-6, name
    assert np.max(np.abs(full["tip"] - full["hub"])) > 1e-2  # the link bends: the check is not of a rigid body
    assert abs(full["motor"][-1] - theta_f) < 1e-5


def test_closed_loop_slew_matches_the_fe_model():
    """ff+fc+pd with the motor PD of `flexsym.bench.controllers.pd_gains` on the harmonic-drive arm (undamped, no
    friction,
    ideal encoder), the same controller object stepping the bench and the FE model on its motor angle: the same
    bounds as the feedforward slew (measured: 3e-8 rad against the FE cut to 8 modes)."""
    arm = _undamped(harmonic_drive_arm())
    plan = joint_plan(arm, math.pi, 1.2, degree=19)
    bench = Bench(arm, 8, friction=False, encoder=False, noise=None, torque_max=math.inf)
    controller = make_controller("ff+fc+pd", plan, arm, torque_max=math.inf)
    assert (controller.law.kp, controller.law.kd) == pd_gains(arm)
    run = simulate(bench, controller, 1.7)
    dt = 1.0 / bench.sample_rate_hz
    ours = _bench_signals(run, bench)
    full, cut = (fe_response(arm, controller, run.t.size, dt, f) for f in (None, 8))
    for name in ("motor", "hub", "tip"):
        assert np.max(np.abs(ours[name] - cut[name])) <= 1e-6, name
        share = np.max(np.abs(full[name] - cut[name]))
        assert np.max(np.abs(ours[name] - full[name])) <= share + 1e-6, name
    assert np.max(np.abs(run.tau)) > 3.0  # the loop did the move


def test_encoder_reads_the_motor_angle():
    """With the encoder on, every reading is the FE rotor angle to half a count; the hub angle is many counts
    away during the move (the spring's twist), so a hub encoder would fail this."""
    arm = _undamped(harmonic_drive_arm())
    plan = joint_plan(arm, math.pi, 1.2, degree=19)
    bench = Bench(arm, 8, friction=False, noise=None, torque_max=math.inf)
    run = experiment(bench, "ff", plan, window=0.3).run
    q = bench.resolution
    fe = fe_response(arm, OpenLoop(run.tau), run.t.size, 1.0 / bench.sample_rate_hz)
    assert np.max(np.abs(run.theta_c - fe["motor"])) <= q / 2 + 1e-6
    assert np.max(np.abs(fe["hub"] - fe["motor"])) > 10 * q


def _held_frequencies(arm: Arm, held: str, count: int) -> np.ndarray:
    """rad/s of the FE model with the rotor held (the joint spring to ground) or with the hub held."""
    if held == "rotor":
        K, M = _fe_matrices(arm)
        K, M = K[:-1, :-1], M[:-1, :-1]
    else:
        b, p = arm.beam, arm.payload
        K, M = assemble(b.length, b.EI, b.rho, arm.J0, p.Mp, p.Jp, ELEMENTS, clamped=True)
    return np.sqrt(scipy.linalg.eigh(K, M, eigvals_only=True, subset_by_index=[0, count - 1]))


def _fit_residual(t: np.ndarray, y: np.ndarray, omega: np.ndarray) -> float:
    """RMS of y minus its least-squares fit by a constant and undamped oscillations at omega, over std(y)."""
    A = np.column_stack([np.ones_like(t)] + [f(w * t) for w in omega for f in (np.cos, np.sin)])
    c, *_ = np.linalg.lstsq(A, y, rcond=None)
    return float(np.sqrt(np.mean((y - A @ c) ** 2)) / np.std(y))


def test_friction_holds_the_motor_and_the_link_rings_on_the_spring():
    """A torque pulse just above Fs on the harmonic-drive arm (undamped modes, the DMA's Fs, Fv on the motor):
    once the joint sticks (from 0.19 s to the end, 3 s), the motor angle is held exactly while the hub keeps
    moving, and after the pulse the hub's motion is a sum of the FE model's oscillations with the rotor held
    (residual < 1e-3 of its spread; measured 8.5e-6), not with the hub held (measured 0.88), which is what friction
    at the hub would give."""
    arm = _undamped(harmonic_drive_arm(), harmonic_drive_arm().friction)
    bench = Bench(arm, 8, noise=None)
    pulse = 400
    run = simulate(bench, OpenLoop(np.r_[np.full(pulse, 0.06), np.full(pulse, -0.06)]), 3.0)
    stuck = np.nonzero(~run.stuck)[0].max() + 1
    assert stuck < 2 * pulse and run.stuck[stuck:].all()
    assert np.ptp(run.theta_c_true[stuck:]) == 0.0
    after = slice(2 * pulse, None)  # torque zero, joint stuck
    hub = _bench_signals(run, bench)["hub"][after]
    assert np.ptp(hub) > 1e-4
    t = run.t[after]
    assert _fit_residual(t, hub, _held_frequencies(arm, "rotor", 8)) < 1e-3
    assert _fit_residual(t, hub, _held_frequencies(arm, "hub", 8)) > 0.3
