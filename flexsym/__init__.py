"""flexsym: rest-to-rest motion of a one-link flexible arm without residual vibration.

The Python API, in SI units (rad, s, N m, kg):

    import math
    import flexsym as fx

    arm = fx.preset("dma")                                    # or fx.load_arm(path); fx.save_arm(arm, path)
    m = fx.modes(arm, 5)                                      # .frequencies_hz, .dphi0, .phi_tip, .J
    plan = fx.plan(arm, theta_f=math.pi, T=2.2, degree=19)    # .tau_d(t), .theta_c_ref(t), .peak_torque
    robust = fx.plan(arm, math.pi, 0.8, planner="polynomial_robust")   # any planner of fx.PLANNERS
    family = fx.plan_family(arm, math.pi, 2.2, payload=(0.0, 0.1))     # .at(mp) -> a Plan for that payload
    run = fx.simulate(arm, plan, controller="ff+fc+pd", duration=3.2, seed=0)   # .run, .metrics
    rec = run.to_record(); fx.write_record(rec, path); rec = fx.read_record(path)
    fit = fx.identify(sweep_record, output="theta_c", modes=3)   # method="auto": periodic, subspace or H1
    d = fx.diagnose([rec], arm)                               # .effect, .error_before, .error_after
    ss = fx.statespace(arm, n_modes=3)                        # a python-control StateSpace
    fx.generate_c(arm, out_dir, degree=19)                    # the C torque evaluator
    ds = fx.robustness(arm, T=1.2, theta_f=math.pi, freq_factors=[0.9, 1.0, 1.1])    # an xarray Dataset
    cal = fx.calibrate([rec], arm, angle=math.pi / 2)        # .planner, .T, the worst case; a recommendation

Bad input raises `fx.InputError`, whose message names the parameter. The file formats are described in
docs/arm-format.md and docs/record-format.md.

The package is laid out as its pipeline (each subpackage's docstring says what it owns and what it may import):
`flexsym.model` (arm, modes, modal/LTI models, symbolic derivation), `flexsym.planning` (design output, plans,
OCP, shapers, robust plans), `flexsym.bench` (effects, the tick kernel, controllers, the law table,
experiments, metrics), `flexsym.studies` (identification, diagnosis, comparison, robustness maps),
`flexsym.files` (arm files, records, presets), `flexsym.codegen` (C99), `flexsym.plots`, `flexsym.cli`.

Names are loaded on first use (PEP 562): `import flexsym` imports none of casadi, sympy, matplotlib, xarray,
dask, scikit-learn or python-control; the function that needs one imports it.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from flexsym.errors import InputError, SolverError
from flexsym.version import __version__

# public name -> (module, attribute in it)
_LAZY: dict[str, tuple[str, str]] = {
    "Arm": ("flexsym.model.arm", "Arm"),
    "Modes": ("flexsym.model.modes", "Modes"),
    "Plan": ("flexsym.planning.plan", "Plan"),
    "Record": ("flexsym.files.record", "Record"),
    "Move": ("flexsym.bench.laws", "Move"),
    "PlannedMove": ("flexsym.bench.laws", "PlannedMove"),
    "Slew": ("flexsym.bench.experiment", "Slew"),
    "Identification": ("flexsym.studies.identify.methods", "Identification"),
    "Diagnosis": ("flexsym.studies.diagnose", "Diagnosis"),
    "Comparison": ("flexsym.studies.compare", "Comparison"),
    "PlannerResult": ("flexsym.studies.compare", "PlannerResult"),
    "load_arm": ("flexsym.files.armfile", "load_arm"),
    "save_arm": ("flexsym.files.armfile", "save_arm"),
    "preset": ("flexsym.files.armfile", "preset"),
    "read_record": ("flexsym.files.record", "read_record"),
    "write_record": ("flexsym.files.record", "write_record"),
    "modes": ("flexsym.model.modes", "compute_modes"),
    "statespace": ("flexsym.model.lti", "statespace"),
    "plan": ("flexsym.api", "plan"),
    "PLANNERS": ("flexsym.bench.laws", "PLANNERS"),
    "plan_family": ("flexsym.planning.family", "plan_family"),
    "PlanFamily": ("flexsym.planning.family", "PlanFamily"),
    "simulate": ("flexsym.bench.experiment", "simulate_plan"),
    "identify": ("flexsym.studies.identify.methods", "identify"),
    "diagnose": ("flexsym.studies.diagnose", "diagnose"),
    "compare": ("flexsym.studies.compare", "compare"),
    "robustness": ("flexsym.studies.robustness", "robustness"),
    "generate_c": ("flexsym.api", "generate_c"),
    "calibrate": ("flexsym.studies.calibrate", "calibrate"),
    "Calibration": ("flexsym.studies.calibrate", "Calibration"),
    "check_record": ("flexsym.studies.dataquality", "check_record"),
    "DataQuality": ("flexsym.studies.dataquality", "DataQuality"),
}

__all__ = ["__version__", "Arm", "calibrate", "Calibration", "check_record", "compare", "Comparison", "DataQuality",
           "diagnose", "Diagnosis", "generate_c", "Identification", "identify", "InputError", "load_arm", "Modes",
           "modes", "Move", "Plan", "plan", "plan_family", "PlanFamily", "PlannedMove", "PlannerResult", "PLANNERS",
           "preset", "read_record", "Record", "robustness", "save_arm", "simulate", "Slew", "SolverError",
           "statespace", "write_record"]


def __getattr__(name: str) -> Any:
    """PEP 562: the public names of `_LAZY`, imported from their module on first use and kept."""
    try:
        module, attribute = _LAZY[name]
    except KeyError:
        raise AttributeError(f"module 'flexsym' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), attribute)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


if TYPE_CHECKING:  # what the names are, for type checkers and IDEs (never run)
    from flexsym.api import generate_c, plan
    from flexsym.bench.experiment import Slew
    from flexsym.bench.experiment import simulate_plan as simulate
    from flexsym.bench.laws import PLANNERS, Move, PlannedMove
    from flexsym.files.armfile import load_arm, preset, save_arm
    from flexsym.files.record import Record, read_record, write_record
    from flexsym.model.arm import Arm
    from flexsym.model.lti import statespace
    from flexsym.model.modes import Modes
    from flexsym.model.modes import compute_modes as modes
    from flexsym.planning.family import PlanFamily, plan_family
    from flexsym.planning.plan import Plan
    from flexsym.studies.calibrate import Calibration, calibrate
    from flexsym.studies.compare import Comparison, PlannerResult, compare
    from flexsym.studies.dataquality import DataQuality, check_record
    from flexsym.studies.diagnose import Diagnosis, diagnose
    from flexsym.studies.identify.methods import Identification, identify
    from flexsym.studies.robustness import robustness
