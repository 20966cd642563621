"""The entry points of the Python API that take an arm: `import flexsym as fx; fx.plan(arm, ...)`.

Each is a thin function over a stage's module, in SI units (rad, s, N m); `flexsym/__init__.py` exports them with
the rest of the public names. Errors are `flexsym.InputError`, naming the parameter (``T``, ``theta_f``) that is
wrong.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

from flexsym.bench.controllers import gains_or_default
from flexsym.bench.laws import LAWS, Move, PlannedMove, PlannerTask, canonical
from flexsym.model.arm import Arm
from flexsym.model.modal import ModalModel
from flexsym.model.modes import compute_modes
from flexsym.planning.plan import Plan, make_plan

if TYPE_CHECKING:
    from flexsym.codegen.generate import Generated

__all__ = ["generate_c", "plan"]


def plan(arm: Arm, theta_f: float, T: float, *, theta_i: float = 0.0, degree: int | None = None,
         n_modes: int | None = None, planner: str = "polynomial") -> Plan | PlannedMove:
    """Plan the rest-to-rest move theta_i -> theta_f in T with one planner of the law table.

    Parameters
    ----------
    arm : Arm
        The arm (`fx.preset`, `fx.load_arm`).
    theta_f, T : float
        Final angle (rad) and motion time (s).
    theta_i : float, optional
        Initial angle, rad (default 0).
    degree : int, optional
        Odd degree of the design output's polynomial, eq. (10) (default: the smallest, 4 n_e + 3, for
        ``polynomial``; the paper's 19 for the other planners that use one).
    n_modes : int, optional
        Flexible modes planned for (default: the arm file's count).
    planner : str, optional
        A name of `fx.PLANNERS` (default ``"polynomial"``, the paper's method).

    Returns
    -------
    Plan or PlannedMove
        A `Plan` for the planners of eq. (11)'s family (``polynomial``, ``polynomial_min_degree``,
        ``polynomial_robust``): ``tau_d(t)`` is eq. (11), ``theta_c_ref(t)`` the joint reference of eq. (12).
        For the others (OCP profiles, the rigid law, shapers) a `PlannedMove` with ``tau_d``, ``theta_c_ref``,
        ``theta_c_dot_ref`` and the tracking law it runs.

    Raises
    ------
    InputError
        An unknown planner, or a move the planner cannot make (named in the message).

    Examples
    --------
    >>> import math, flexsym as fx
    >>> p = fx.plan(fx.preset("dma"), math.pi, 2.2, degree=19)
    >>> round(p.peak_torque, 3), float(p.tau_d(0.0)[0])
    (0.91, 0.0)
    """
    name = canonical(planner)
    arm = arm if n_modes is None else arm.with_modes(n_modes)
    model = ModalModel(compute_modes(arm))
    if name == "polynomial":
        return make_plan(model, T, theta_f, theta_i, degree)
    move = Move(theta_f=theta_f, T=T, theta_i=theta_i, **({} if degree is None else {"degree": degree}))
    task = PlannerTask(model, move, arm.friction, gains=gains_or_default(arm, model, None, None))
    law = LAWS[name].build(task)
    return law.plan if LAWS[name].makes_plan else PlannedMove(name, law)


def generate_c(arm: Arm, out_dir: str | os.PathLike, degree: int | None = None, *, n_modes: int | None = None,
               kp: float | None = None, kd: float | None = None, compile: bool = False) -> Generated:
    """Write the C torque evaluator of eqs. (11)-(13) for the arm into `out_dir` (`flexsym.codegen`).

    Parameters
    ----------
    arm : Arm
        The arm; `n_modes` overrides its mode count.
    out_dir : path
        Folder to write (created if needed).
    degree : int, optional
        Odd polynomial degree (default the smallest, 4 n_e + 3).
    kp, kd : float, optional
        Joint PD gains (default: the arm's, `bench.controllers.pd_gains`).
    compile : bool
        Also build the shared library there (gcc).

    Returns
    -------
    Generated
        The files written and the evaluator's description.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> import flexsym as fx
    >>> out = pathlib.Path(tempfile.mkdtemp()) / "gen"
    >>> gen = fx.generate_c(fx.preset("dma"), out, degree=19)
    >>> gen.inputs, gen.outputs
    (('t', 'theta_i', 'theta_f', 'T', 'theta_c', 'dtheta_c'), ('tau', 'tau_ff', 'theta_c_ref', 'dtheta_c_ref'))
    >>> (out / "flexsym_torque.h").is_file()  # with the C source, a Makefile, main.c and a README on embedding
    True
    """
    from flexsym.codegen.expressions import spec_from_arm
    from flexsym.codegen.generate import generate
    from flexsym.codegen.loader import build

    arm = arm if n_modes is None else arm.with_modes(n_modes)
    kp, kd = gains_or_default(arm, None, kp, kd)
    out = generate(spec_from_arm(arm, degree, kp, kd), out_dir)
    if compile:
        build(Path(out_dir))
    return out

