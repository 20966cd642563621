"""Rest-to-rest motion of a flexible link behind an elastic joint: the planned signals and their numbers.

An arm file with a `[joint]` table (docs/arm-format.md) goes through the same pipeline as a rigid-joint
arm: `flexsym.model.modes.compute_modes` gives the modes of rotor + spring + hub + link + payload, in which the
torque enters mode i through Theta_i, the rotor's angle in it; `flexsym.model.modal.ModalModel` puts them in
state space (with the joint damper's coupling, `flexsym.model.coupling`), and `flexsym.planning.plan` plans through the
output with no zeros, eq. (8), whose nominal torque is eq. (11) for any odd degree >= 4 n_e + 3. The
encoder is on the motor, so the plan's `theta_c` (eq. 12's reference for the joint PD) is the motor angle
theta_m = theta + sum Theta_i delta_i. This module adds what only a joint has: the link-side angles, the
spring's twist and torque.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

from flexsym.errors import param_error
from flexsym.files.armfile import preset
from flexsym.model.arm import Arm, Beam, Friction, Joint, ModesSpec, Payload
from flexsym.model.modal import ModalModel
from flexsym.model.modes import JointModes, compute_modes
from flexsym.planning.plan import Plan, make_plan
from flexsym.planning.robust import closed_loop


def joint_model(arm: Arm, n_modes: int | None = None) -> ModalModel:
    """The modal model of an arm with an elastic joint (its first `n_modes` modes, default the file's count)."""
    if arm.joint is None:
        raise param_error("arm", f"'{arm.name}' has no [joint] table (a rigid joint)")
    return ModalModel(compute_modes(arm, n_modes))


def joint_plan(arm: Arm, theta_f: float, T: float, *, theta_i: float = 0.0, degree: int | None = None,
               n_modes: int | None = None) -> Plan:
    """The rest-to-rest plan of a joint arm, as `flexsym.api.plan` (the motor torque tau_d, eq. 11)."""
    return make_plan(joint_model(arm, n_modes), T, theta_f, theta_i, degree)


@dataclass(frozen=True)
class JointSignals:
    """A joint arm's plan at times t, SI units, angles in rad."""

    t: np.ndarray
    tau_d: np.ndarray  #: motor torque, N m
    theta_m: np.ndarray  #: motor (rotor) angle: the encoder's reference
    theta_hub: np.ndarray  #: link root angle, theta + sum phi_i'(0) delta_i
    theta_t: np.ndarray  #: tip angle, eq. (6)
    tip_deflection: np.ndarray  #: w(l) = sum phi_i(l) delta_i, m (from the rigid line theta)
    twist: np.ndarray  #: theta_m - theta_hub
    spring_torque: np.ndarray  #: k twist + c twist', N m


def _rows(model: ModalModel) -> tuple[np.ndarray, np.ndarray]:
    m = model.modes
    if not isinstance(m, JointModes):
        raise param_error("plan", "is not planned on an arm with a [joint] table")
    n = model.n
    hub = np.zeros(2 * n + 2)
    hub[0], hub[1 : n + 1] = 1.0, m.hub_slope
    twist = np.zeros(2 * n + 2)
    twist[1 : n + 1] = m.twist
    return hub, twist


def signals(plan: Plan, t: np.ndarray) -> JointSignals:
    """The planned motion of rotor, spring and link at times t (rest values outside [0, T])."""
    model = plan.model
    hub, twist = _rows(model)
    p = plan.evaluate(t)
    j = model.modes.arm.joint
    Cd, _ = model.output("tip_deflection")
    g = p.x @ twist
    return JointSignals(p.t, p.tau_d, p.theta_c, p.x @ hub, p.theta_t, p.x @ Cd, g,
                        j.stiffness * g + j.damping * (p.x @ model.velocity(twist)))


def summary(plan: Plan, samples: int = 20001) -> dict:
    """The joint's numbers for `flexsym plan --json` (key `joint`)."""
    s = signals(plan, np.linspace(0.0, plan.T, samples))
    j = plan.model.modes.arm.joint
    return {
        "stiffness": j.stiffness, "rotor_inertia": j.rotor_inertia, "damping": j.damping,
        "peak_tip_deflection_m": float(np.max(np.abs(s.tip_deflection))),
        "peak_twist_deg": float(np.degrees(np.max(np.abs(s.twist)))),
        "peak_spring_torque": float(np.max(np.abs(s.spring_torque))),
        "theta_m_end": float(s.theta_m[-1]), "theta_hub_end": float(s.theta_hub[-1]),
    }


def modes_summary(arm: Arm, n_modes: int | None = None) -> dict:
    """The joint's entry of `flexsym modes --json`: its parameters and each mode's rotor angle and twist."""
    m = compute_modes(arm, n_modes)
    j = arm.joint
    return {"stiffness": j.stiffness, "rotor_inertia": j.rotor_inertia, "damping": j.damping,
            "theta_m": m.dphi0, "hub_slope": m.hub_slope, "twist": m.twist,
            "rotor_on_clamped_hub_hz": math.sqrt(j.stiffness / j.rotor_inertia) / (2 * math.pi)}


def published_arm(tip_mass: float) -> Arm:
    """The published elastic-joint case: rotor 1 kg m^2, k = 100 N m/rad, l = 0.7 m, rho = 4 kg/m,
    EI = 0.6 N m^2, no hub inertia, tip mass `tip_mass` kg, three undamped modes."""
    return Arm(f"elastic joint, tip mass {tip_mass:g} kg", Beam(0.7, 0.6, 4.0), 0.0, ModesSpec(3, (0.0,) * 3),
               Payload(tip_mass, 0.0), joint=Joint(100.0, 1.0))


PUBLISHED_CASES = tuple((Mp, T) for Mp in (2.0, 0.0) for T in (1.0, 0.5))
"""(tip mass kg, T s) of the published case: 0 -> 90 deg, three modes, degree 15."""


def published_case(samples: int = 20001) -> list[dict]:
    """One row per case of PUBLISHED_CASES: frequencies, peak torque, peak tip deflection, peak twist."""
    rows = []
    for Mp, T in PUBLISHED_CASES:
        plan = joint_plan(published_arm(Mp), math.pi / 2, T, degree=15)
        s = summary(plan, samples)
        rows.append({"tip_mass": Mp, "T": T, "frequencies_hz": plan.model.modes.frequencies_hz,
                     "peak_torque": plan.peak_torque, "peak_tip_deflection_m": s["peak_tip_deflection_m"],
                     "peak_twist_deg": s["peak_twist_deg"], "peak_spring_torque": s["peak_spring_torque"]})
    return rows


PD_BANDWIDTH_RATIO = 0.247
"""The joint PD's rigid-body frequency sqrt(kp / J) over the first mode's omega_1 in the paper's loop: sqrt(36.25 /
0.07432) / (2 pi 14.22 Hz) = 0.247 on the DMA arm (tests/test_joint_pipeline.py)."""
_KD_SPAN = 1e4  #: the search for kd covers J omega_1 x [1 / _KD_SPAN, _KD_SPAN]


def _smallest_damping(model: ModalModel, kp: float, kd: float, friction: Friction | None) -> float:
    ev = np.linalg.eigvals(closed_loop(model, kp, kd, friction))
    ev = ev[ev.imag > 0]
    return float(np.min(-ev.real / np.abs(ev))) if ev.size else 1.0


def motor_pd_gains(model: ModalModel, friction: Friction | None = None, *, sample_rate_hz: float = 4000.0,
                   encoder_counts: int = 0, velocity_cutoff_hz: float = 300.0) -> tuple[float, float]:
    """(kp, kd) of the PD on the motor angle (eq. 12 with the encoder on the motor) for a joint arm's model.

    kp = J (PD_BANDWIDTH_RATIO omega_1)^2 puts the rigid-body loop where the paper's is against its first mode.
    kd maximises the smallest damping ratio of the oscillatory modes of the planning model under that PD (the
    compensated viscous friction acting as more kd, `flexsym.planning.robust.closed_loop`): a log grid over J omega_1 x
    [1e-4, 1e4], refined by a bounded scalar search. With an encoder (counts > 0) kd is capped at
    kp / (f_s (1 - a)), a = exp(-2 pi f_c / f_s): one count in the filtered velocity estimate
    (`flexsym.bench.controllers.LawController`) then moves the D term by no more than one count moves the P term. The
    paper's gains keep that bound on the DMA arm (KD = 0.84 of it). Where the motor hardly moves in the link's
    modes (a heavy rotor on a soft spring) the optimum is a large kd and the rigid-body loop is overdamped: its
    slow pole ~ kp / kd (0.017 1/s for the published case).
    """
    J, w1 = model.J, float(model.modes.omega[0])
    kp = J * (PD_BANDWIDTH_RATIO * w1) ** 2
    scale = J * w1
    grid = np.geomspace(scale / _KD_SPAN, scale * _KD_SPAN, 161)
    zeta = [_smallest_damping(model, kp, kd, friction) for kd in grid]
    k = int(np.argmax(zeta))
    lo, hi = np.log(grid[max(k - 1, 0)]), np.log(grid[min(k + 1, grid.size - 1)])
    best = minimize_scalar(lambda s: -_smallest_damping(model, kp, math.exp(s), friction), bounds=(lo, hi),
                           method="bounded", options={"xatol": 1e-3})
    kd = math.exp(best.x) if -best.fun >= zeta[k] else float(grid[k])
    if encoder_counts:
        a = math.exp(-2 * math.pi * velocity_cutoff_hz / sample_rate_hz)
        kd = min(kd, kp / (sample_rate_hz * (1.0 - a)))
    return kp, kd


def harmonic_drive_arm() -> Arm:
    """The `dma-joint` preset: the `dma` arm behind a harmonic-drive-like joint, k = 300 N m/rad, rotor 2.5e-3
    kg m^2, no damper.

    The stiffness is that of a small harmonic drive with its shafts; the rotor is a 1e-6 kg m^2 motor seen
    through a 50:1 gear (N^2 J), 1.3 times the hub's J0. The joint lowers the first mode from 14.2 to 12.1 Hz
    and adds one (the rotor on the spring, 89 Hz) as the fourth, so four modes are planned; its damping is the
    third's. Friction and encoder are the DMA's, now on the motor."""
    return preset("dma-joint")
