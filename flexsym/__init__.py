"""flexsym: rest-to-rest motion of a one-link flexible arm without residual vibration.

The Python API, in SI units (rad, s, N m, kg):

    import math
    import flexsym as fx

    arm = fx.preset("dma")                                    # or fx.load_arm(path); fx.save_arm(arm, path)
    m = fx.modes(arm, 5)                                      # .frequencies_hz, .dphi0, .phi_tip, .J
    plan = fx.plan(arm, theta_f=math.pi, T=2.2, degree=19)    # .tau_d(t), .theta_c_ref(t), .peak_torque
    run = fx.simulate(arm, plan, controller="ff+fc+pd", duration=3.2, seed=0)   # .run, .metrics
    rec = run.to_record(); fx.write_record(path, rec); rec = fx.read_record(path)
    fit = fx.identify(sweep_record, output="theta_c", modes=3)   # method="auto": periodic, subspace or H1
    d = fx.diagnose([rec], arm)                               # .effect, .error_before, .error_after
    ss = fx.statespace(arm, n_modes=3)                        # a python-control StateSpace
    fx.codegen(arm, out_dir, degree=19)                       # the C torque evaluator
    ds = fx.robustness(arm, T=1.2, theta_f=math.pi, freq_factors=[0.9, 1.0, 1.1])    # an xarray Dataset

Bad input raises `fx.InputError`, whose message names the parameter. The file formats are described in
docs/arm-format.md and docs/record-format.md; the stages, one module each, in the README.
"""

# Several public functions share their name with the module of their stage (flexsym.planning.plan, flexsym.model.modes,
# flexsym.studies.identify, flexsym.studies.diagnose, flexsym.codegen, flexsym.studies.robustness). Importing those
# modules here, before
# the functions are bound, keeps a later `import flexsym.<module>` from replacing the function on the package: a
# module already imported is not set on its parent again. Inside the package, modules are imported by their full
# name (`from flexsym.planning.plan import make_plan`), never as `from flexsym import plan`; a notebook that wants the
# module itself takes it with `importlib.import_module("flexsym.model.modes")`.
import flexsym.codegen.generate
import flexsym.model.modes
import flexsym.planning.plan
import flexsym.studies.diagnose
import flexsym.studies.identify
import flexsym.studies.robustness  # noqa: F401
from flexsym.api import codegen, diagnose, plan
from flexsym.bench.experiment import Move, Slew
from flexsym.bench.experiment import simulate_plan as simulate
from flexsym.errors import InputError
from flexsym.files.armfile import load_arm, preset, save_arm
from flexsym.files.record import Record, read_record, write_record
from flexsym.model.arm import Arm
from flexsym.model.lti import statespace
from flexsym.model.modes import Modes
from flexsym.model.modes import compute_modes as modes
from flexsym.planning.plan import Plan
from flexsym.studies.identify.methods import identify
from flexsym.studies.robustness import robustness
from flexsym.version import __version__

__all__ = ["Arm", "InputError", "Modes", "Move", "Plan", "Record", "Slew", "codegen", "diagnose", "identify",
           "load_arm", "modes", "plan", "preset", "read_record", "robustness", "save_arm", "simulate", "statespace",
           "write_record", "__version__"]
