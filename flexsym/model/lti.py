"""The modal model (eqs. 3, 5, 6) as python-control LTI objects, with named input, states and outputs.

`statespace` is the planning model tau -> (theta_c, theta_t, tip_deflection, theta, tip_acc) as a
`control.StateSpace`; `joint_pd_loop` closes the joint PD of eq. (12) around it, and `first_mode` reads the
damping of its lowest oscillatory mode. Users get poles, zeros, Bode
plots and the rest of python-control on the same matrices the planner uses (`flexsym.model.modal.ModalModel`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from flexsym.errors import param_error
from flexsym.model.arm import Arm
from flexsym.model.modal import OUTPUTS, LoopMode, ModalModel
from flexsym.model.modes import compute_modes

if TYPE_CHECKING:
    import control as ct

STATESPACE_OUTPUTS = ("theta_c", "theta_t", "tip_deflection", "theta", "tip_acc")


def state_names(n: int) -> list[str]:
    """theta, delta_1..n, then their rates (the state of eq. 5)."""
    pos = ["theta"] + [f"delta_{i + 1}" for i in range(n)]
    return pos + [f"d{name}" for name in pos]


def model_statespace(model: ModalModel, outputs: Sequence[str] = STATESPACE_OUTPUTS) -> ct.StateSpace:
    """tau [N m] -> outputs (rad, or rad/s^2 for tip_acc) of the modal model, eqs. (3), (5), (6)."""
    import control as ct

    unknown = [o for o in outputs if o not in OUTPUTS]
    if unknown or not outputs:
        raise param_error("outputs", f"must name outputs among {', '.join(OUTPUTS)}, got {list(outputs)!r}")
    rows = [model.output(o) for o in outputs]
    C = np.vstack([c for c, _ in rows])
    D = np.array([[d] for _, d in rows])
    return ct.ss(model.A, model.B[:, None], C, D, inputs=["tau"], outputs=list(outputs),
                 states=state_names(model.n), name="flexsym arm")


def statespace(arm: Arm, n_modes: int | None = None, outputs: Sequence[str] = STATESPACE_OUTPUTS) -> ct.StateSpace:
    """The arm's planning model with `n_modes` flexible modes (default: the arm file's count) as a
    python-control StateSpace: input "tau", the named outputs, states theta, delta_i and their rates.

    Examples
    --------
    >>> import flexsym as fx
    >>> ss = fx.statespace(fx.preset("dma"), n_modes=3)
    >>> ss.input_labels, ss.nstates  # theta, delta_1..3 and their rates
    (['tau'], 8)
    >>> ss.output_labels
    ['theta_c', 'theta_t', 'tip_deflection', 'theta', 'tip_acc']
    """
    return model_statespace(ModalModel(compute_modes(arm, n_modes)), outputs)


def joint_pd_loop(model: ModalModel, kp: float, kd: float) -> ct.StateSpace:
    """The model under the joint PD of eq. (12) with a zero reference: tau = -kp theta_c - kd theta_c' + w,
    input w (N m), output theta_c. Its poles are the closed-loop modes a reference shaper must not excite."""
    import control as ct

    Cc, _ = model.output("theta_c")
    sensors = ct.ss(model.A, model.B[:, None], np.vstack([Cc, model.velocity(Cc)]), np.zeros((2, 1)),
                    inputs=["tau"], outputs=["theta_c", "dtheta_c"], states=state_names(model.n))
    pd = ct.ss([], [], [], [[kp, kd]], inputs=["theta_c", "dtheta_c"], outputs=["tau"])
    return ct.feedback(sensors, pd)[0, 0]


def first_mode(model: ModalModel, kp: float, kd: float, fv: float = 0.0) -> LoopMode:
    """The lowest-frequency oscillatory pole pair of the model under the joint PD of eq. (12), linearised: the poles
    of `joint_pd_loop(model, kp, kd + fv)`. fv is the joint's viscous friction (N m s/rad), which while the joint
    slides damps the hub like the D term (the friction compensation of eq. 13 is feedforward and does not change
    the loop). kp = kd = 0 is the open arm (feedforward only). The encoder's quantisation, the velocity filter,
    the sample-and-hold, a computation delay and stick-slip are not in this linear loop."""
    poles = joint_pd_loop(model, kp, kd + fv).poles()
    pair = min((p for p in poles if p.imag > 0), key=abs)
    closed = kp != 0 or kd != 0
    loop = (f"closed loop: joint PD kp = {kp:g} N m/rad, kd = {kd:g} N m s/rad" if closed
            else "open loop (feedforward only)") + f", joint viscous friction {fv:g} N m s/rad"
    return LoopMode(float(-pair.real / abs(pair)), float(abs(pair) / (2 * np.pi)), loop)
