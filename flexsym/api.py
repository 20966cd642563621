"""The entry points of the Python API that take an arm: `import flexsym as fx; fx.plan(arm, ...)`.

Each is a thin function over a stage's module, in SI units (rad, s, N m); `flexsym/__init__.py` re-exports
them with the rest of the public names. Errors are `flexsym.InputError`, naming the parameter (``T``,
``theta_f``) that is wrong.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from flexsym.bench.controllers import gains_or_default
from flexsym.codegen.expressions import spec_from_arm
from flexsym.codegen.generate import Generated, generate
from flexsym.codegen.loader import build
from flexsym.files.record import Record
from flexsym.model.arm import Arm
from flexsym.model.modal import ModalModel
from flexsym.model.modes import compute_modes
from flexsym.planning.plan import Plan, make_plan
from flexsym.studies.diagnose import Diagnosis
from flexsym.studies.diagnose import diagnose as _diagnose


def plan(arm: Arm, theta_f: float, T: float, *, theta_i: float = 0.0, degree: int | None = None,
         n_modes: int | None = None) -> Plan:
    """The rest-to-rest plan theta_i -> theta_f (rad) in T (s) on the arm's first `n_modes` modes (default: the
    arm file's count): the design output a polynomial of odd `degree` (default the smallest, 4 n_e + 3),
    eq. (10); its `tau_d(t)` is eq. (11), `theta_c_ref(t)` the joint reference of eq. (12).

    Examples
    --------
    The paper's move, 180 deg in 2.2 s with three modes and a polynomial of degree 19:

    >>> import math
    >>> import flexsym as fx
    >>> plan = fx.plan(fx.preset("dma-identified"), theta_f=math.pi, T=2.2, degree=19)
    >>> round(plan.peak_torque, 2)  # N m
    0.91
    >>> plan.theta_c_ref([0.0, 2.2])  # the joint reference starts and ends at rest, rad
    array([0.        , 3.14159265])
    """
    return make_plan(ModalModel(compute_modes(arm, n_modes)), T, theta_f, theta_i, degree)


def diagnose(records: Sequence[Record], arm: Arm, **options: Any) -> Diagnosis:
    """Which effect the arm file lacks, from records of the arm (`flexsym.studies.diagnose.diagnose`): the result's
    `.effect`, `.augmented` arm, `.error_before` and `.error_after`."""
    return _diagnose(list(records), arm, **options)


def codegen(arm: Arm, out_dir: str | os.PathLike, degree: int | None = None, *, n_modes: int | None = None,
            kp: float | None = None, kd: float | None = None, compile: bool = False) -> Generated:
    """Write the C torque evaluator of eqs. (11)-(13) for the arm into `out_dir` (`flexsym.codegen`); with
    `compile`, also build its shared library there (gcc). kp, kd None: the arm's `control.pd_gains`."""
    arm = arm if n_modes is None else arm.with_modes(n_modes)
    kp, kd = gains_or_default(arm, None, kp, kd)
    out = generate(spec_from_arm(arm, degree, kp, kd), out_dir)
    if compile:
        build(Path(out_dir))
    return out
