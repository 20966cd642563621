"""`flexsym simulate` and `flexsym figures`: the paper's experiment (Sect. 4) on the simulated bench.

`slew` is the library function behind both (plan -> bench -> controller -> run -> metrics); `paper_slews`
runs the three controllers the paper's figures need.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from flexsym import plan as planning
from flexsym.arm import Arm
from flexsym.cli.common import CliError, add_json, arm_from_args, finite
from flexsym.cli.plan import add_plan_options, plan_from_args
from flexsym.control import CONTROLLERS, KD, KP, LawController, make_controller
from flexsym.effects import EffectSetting, parse_effect
from flexsym.errors import InputError
from flexsym.metrics import BAND, WINDOW, Metrics, tracking_metrics
from flexsym.model import ModalModel
from flexsym.modes import compute_modes
from flexsym.plant import PLANT_MODES, Bench, Run, simulate

PAPER = {"angle_deg": 180.0, "T": 2.2, "degree": 19}  #: the move of the paper's Sect. 4
FIGURE_CONTROLLERS = ("ff+fc", "ff+fc+pd", "rigid-pd")


@dataclass(frozen=True)
class Slew:
    """One simulated slew: the plan, the controller it ran with, the run, its metrics."""

    kind: str
    plan: planning.Plan
    controller: LawController
    run: Run
    metrics: Metrics


def slew(plan: planning.Plan, bench: Bench, kind: str, *, kp: float = KP, kd: float = KD, deadband_counts: float = 0.0,
         window: float = WINDOW, band: float = BAND, seed: int = 0) -> Slew:
    """Run controller `kind` (control.CONTROLLERS) for plan on the bench for T + window s and measure it."""
    if bench.modes < plan.model.n:
        raise InputError(f"--modes-plant {bench.modes} must be >= the planner's modes ({plan.model.n})")
    if not (math.isfinite(window) and window > 0):
        raise InputError(f"--window must be a finite time > 0 s, got {window!r}")
    controller = make_controller(kind, plan, bench.arm, kp=kp, kd=kd, torque_max=bench.saturation,
                                 deadband_counts=deadband_counts)
    run = simulate(bench, controller, plan.T + window, theta0=plan.theta_i, seed=seed)
    m = tracking_metrics(run.columns(), controller.law, resolution=bench.resolution, window=window, band=band)
    return Slew(kind, plan, controller, run, m)


def paper_plan(arm: Arm, angle_deg: float = PAPER["angle_deg"], T: float = PAPER["T"],
               degree: int | None = PAPER["degree"]) -> planning.Plan:
    """The paper's move (180 deg in 2.2 s, 19th-degree output) on the arm's planning modes."""
    return planning.make_plan(ModalModel(compute_modes(arm)), T, math.radians(angle_deg), 0.0, degree)


def paper_slews(plan: planning.Plan, bench: Bench, *, seed: int = 0, kinds: Sequence[str] = FIGURE_CONTROLLERS,
                progress: Callable[[str], None] | None = None) -> dict[str, Slew]:
    """The plan run with each controller of `kinds` (default: those of Figs. 4-9) on the same bench."""
    out = {}
    for kind in kinds:
        if progress:
            progress(f"  simulating {kind}: {math.degrees(plan.theta_f - plan.theta_i):g} deg in {plan.T:g} s, "
                     f"{bench.modes}-mode plant")
        out[kind] = slew(plan, bench, kind, seed=seed)
    return out


# ---------------------------------------------------------------------------------------------
# Command line


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="a slew on the simulated bench (friction, encoder, more modes): metrics")
    add_plan_options(p)
    p.add_argument("--controller", default="ff+fc+pd", choices=CONTROLLERS,
                   help="ff (eq. 11), ff+fc (+ eq. 13), ff+fc+pd (+ eq. 12), rigid-pd (eq. 14); default ff+fc+pd")
    add_bench_options(p)
    p.add_argument("--kp", type=float, default=KP, help=f"joint PD gain, N m/rad (default {KP})")
    p.add_argument("--kd", type=float, default=KD, help=f"joint PD gain, N m s/rad (default {KD})")
    p.add_argument("--window", type=float, default=WINDOW, help="residual window after T, s (default 1)")
    p.add_argument("--band", type=float, default=math.degrees(BAND), help="settling band of the tip, deg (default 0.1)")
    p.add_argument("--deadband", type=float, default=0.0, metavar="COUNTS",
                   help="zero the position error within +-COUNTS encoder counts once the reference is at rest")
    p.add_argument("--effect", action="append", default=[], metavar="NAME:key=value,...",
                   help="extra physical effect on the bench (flexsym.effects), repeatable")
    p.add_argument("--out", metavar="CSV", help="write the run as a flexsym-record/1 file")
    add_json(p)
    p.set_defaults(handler=simulate_cmd)

    p = sub.add_parser("figures", help="the paper's Figs. 4-9 (ff+fc, ff+fc+pd, rigid-pd on the simulated bench)")
    add_plan_options(p)
    p.set_defaults(angle=PAPER["angle_deg"], time=PAPER["T"], degree=PAPER["degree"])
    add_bench_options(p)
    p.add_argument("--out", required=True, metavar="DIR", help="folder for the PNG files")
    add_json(p)
    p.set_defaults(handler=figures_cmd)


def add_bench_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--modes-plant", type=int, default=PLANT_MODES, metavar="N",
                   help=f"flexible modes of the simulated arm (default {PLANT_MODES})")
    p.add_argument("--seed", type=int, default=0, help="seed of the sensor noise (default 0)")
    p.add_argument("--torque-max", type=float, metavar="NM", help="actuator limit, N m (default: the arm file's)")


def bench_from_args(args: argparse.Namespace, arm: Arm, effects: tuple[EffectSetting, ...] = ()) -> Bench:
    if args.torque_max is not None:
        finite("--torque-max", args.torque_max, positive=True)
    if args.seed < 0:
        raise CliError(f"--seed must be >= 0, got {args.seed}")
    return Bench(arm, args.modes_plant, torque_max=args.torque_max, effects=effects)


def simulate_cmd(args: argparse.Namespace) -> dict:
    for flag in ("kp", "kd", "window", "band", "deadband"):
        if not finite(f"--{flag}", getattr(args, flag)) >= 0:
            raise CliError(f"--{flag} must be >= 0, got {getattr(args, flag)!r}")
    effects = tuple(parse_effect(e) for e in args.effect)
    plan = plan_from_args(args)
    bench = bench_from_args(args, arm_from_args(args), effects)
    s = slew(plan, bench, args.controller, kp=args.kp, kd=args.kd, deadband_counts=args.deadband,
             window=args.window, band=math.radians(args.band), seed=args.seed)
    if args.out:
        s.run.write(args.out, f"{math.degrees(plan.theta_f - plan.theta_i):g} deg slew of {bench.arm.name} in "
                              f"{plan.T:g} s, controller {args.controller}, simulated (flexsym plant)")
    return s.metrics.as_dict()


def figures_cmd(args: argparse.Namespace) -> dict:
    from flexsym.plots.experiment import paper_figures

    plan = plan_from_args(args)
    bench = bench_from_args(args, plan.model.modes.arm)

    def progress(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    slews = paper_slews(plan, bench, seed=args.seed, progress=progress)
    progress(f"  drawing Figs. 4-9 -> {args.out}/")
    files = paper_figures(slews, Path(args.out))
    return {"files": [str(f) for f in files], "metrics": {k: s.metrics.as_dict() for k, s in slews.items()}}
