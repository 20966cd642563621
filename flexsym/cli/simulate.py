"""`flexsym simulate` and `flexsym figures`: the paper's experiment (Sect. 4) on the simulated bench.

The library functions behind both are `flexsym.bench.experiment.experiment` and `paper_slews`.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from flexsym.bench.effects import EffectSetting, friction_factor, parse_effect, setting
from flexsym.bench.experiment import PAPER, experiment, paper_slews
from flexsym.bench.laws import CONTROLLERS, PLANNERS, canonical
from flexsym.bench.metrics import BAND, WINDOW
from flexsym.bench.plant import PLANT_MODES, Bench
from flexsym.cli.common import CliError, add_json, arm_from_args, check_run_size, finite
from flexsym.cli.plan import add_plan_options, plan_from_args
from flexsym.files.record import write_record
from flexsym.model.arm import Arm
from flexsym.paper import KD, KP


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="a slew on the simulated bench (friction, encoder, more modes): metrics")
    add_plan_options(p)
    p.add_argument("--controller", default="ff+fc+pd", metavar="NAME",
                   help="a feedback level on the plan: ff (eq. 11), ff+fc (+ eq. 13), ff+fc+pd (+ eq. 12, default); "
                        f"or a planner of the law table run with ff+fc+pd: {', '.join(PLANNERS)}")
    add_bench_options(p)
    p.add_argument("--delay-ticks", type=int, default=0, metavar="0|1",
                   help="computation delay: the torque computed from the reading at t_k acts from t_(k+1) (1), "
                        "or at once (0, default)")
    p.add_argument("--kp", type=float, help=f"joint PD gain, N m/rad (default {KP}; on an elastic joint the PD on "
                                            "the motor angle of flexsym.planning.joint.motor_pd_gains)")
    p.add_argument("--kd", type=float, help=f"joint PD gain, N m s/rad (default {KD}; elastic joint: as --kp)")
    p.add_argument("--window", type=float, default=WINDOW, help="residual window after T, s (default 1)")
    p.add_argument("--band", type=float, default=math.degrees(BAND), help="settling band of the tip, deg (default 0.1)")
    p.add_argument("--deadband", type=float, default=0.0, metavar="COUNTS",
                   help="zero the position error within +-COUNTS encoder counts once the reference is at rest")
    p.add_argument("--effect", action="append", default=[], metavar="NAME:key=value,...",
                   help="extra physical effect on the bench (flexsym.bench.effects), repeatable")
    p.add_argument("--out", metavar="CSV", help="write the run as a flexsym-record/1 file")
    add_json(p)
    p.set_defaults(handler=simulate_cmd)

    p = sub.add_parser("figures", help="the paper's Figs. 4-9 (ff+fc, ff+fc+pd, rigid_pd on the simulated bench)")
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
    p.add_argument("--friction-error", type=float, default=1.0, metavar="FACTOR",
                   help="the bench's Fs, Fv are FACTOR x the arm file's, which the compensation uses (default 1)")


def bench_from_args(args: argparse.Namespace, arm: Arm, effects: tuple[EffectSetting, ...] = ()) -> Bench:
    if args.torque_max is not None:
        finite("--torque-max", args.torque_max, positive=True)
    if args.seed < 0:
        raise CliError(f"--seed must be >= 0, got {args.seed}")
    finite("--friction-error", args.friction_error)
    delay = getattr(args, "delay_ticks", 0)
    if delay not in (0, 1):
        raise CliError(f"--delay-ticks must be 0 or 1 (ticks of computation delay), got {delay!r}")
    if not args.friction_error >= 0:
        raise CliError(f"--friction-error must be a factor >= 0, got {args.friction_error!r}")
    # both are effects of the bench (flexsym.bench.effects): a friction mismatch and a late controller
    extra = ((friction_factor(args.friction_error, "--friction-error"),) if args.friction_error != 1.0 else ()) + \
        ((setting("computation_delay", {"ticks": delay}, "--delay-ticks"),) if delay else ())
    return Bench(arm, args.modes_plant, torque_max=args.torque_max, effects=extra + effects)


def simulate_cmd(args: argparse.Namespace) -> dict:
    for flag in ("kp", "kd", "window", "band", "deadband"):
        value = getattr(args, flag)
        if value is not None and not finite(f"--{flag}", value) >= 0:
            raise CliError(f"--{flag} must be >= 0, got {value!r}")
    effects = tuple(parse_effect(e) for e in args.effect)
    plan = plan_from_args(args)
    check_run_size("--window" if args.window > plan.T else "--time", plan.T + args.window,
                   plan.model.modes.arm.sensors.sample_rate_hz, states=2 * max(args.modes_plant, 1) + 2)
    bench = bench_from_args(args, arm_from_args(args), effects)
    kind = canonical(args.controller, "--controller", CONTROLLERS, "controller")
    s = experiment(bench, kind, plan, kp=args.kp, kd=args.kd, deadband_counts=args.deadband,
                   window=args.window, band=math.radians(args.band), seed=args.seed)
    if args.out:
        write_record(args.out, s.to_record())
    return s.metrics.as_dict()


def figures_cmd(args: argparse.Namespace) -> dict:
    from flexsym.plots.experiment import paper_figures

    plan = plan_from_args(args)
    check_run_size("--time", plan.T + WINDOW, plan.model.modes.arm.sensors.sample_rate_hz,
                   states=2 * max(args.modes_plant, 1) + 2, runs=3)
    bench = bench_from_args(args, plan.model.modes.arm)

    def progress(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    slews = paper_slews(plan, bench, seed=args.seed, progress=progress)
    progress(f"  drawing Figs. 4-9 -> {args.out}/")
    files = paper_figures(slews, Path(args.out))
    return {"files": [str(f) for f in files], "metrics": {k: s.metrics.as_dict() for k, s in slews.items()}}
