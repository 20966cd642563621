"""`flexsym compare`: every planner on the same move and the same simulated bench (flexsym.studies.compare)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from flexsym.bench.laws import PLANNERS, SHAPER_MODES
from flexsym.bench.metrics import WINDOW
from flexsym.cli.common import CliError, add_json, arm_from_args, checked_move_args, checked_names
from flexsym.cli.plan import add_plan_options
from flexsym.cli.simulate import add_bench_options
from flexsym.errors import InputError
from flexsym.paper import DEGREE
from flexsym.studies.compare import LIFT, compare, markdown_table


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "compare", help="all planners on one move on the simulated bench: torque, residual vibration, minimum "
                        "time, robustness to frequency error, compute time",
        description="Runs the polynomial method (--degree, default 19, and 4 n_e + 3), the bang-coast-bang OCP, "
                    "the rigid polynomial with PD (eq. 14) and ZV/ZVD/EI shaping of it on the same bench. "
                    f"Without --torque-max the arm's limit is lifted to {LIFT:g} x the largest nominal feedforward "
                    "peak when a planner's does not fit (the JSON says so).")
    add_plan_options(p)
    p.set_defaults(degree=DEGREE)
    add_bench_options(p)
    p.add_argument("--window", type=float, default=WINDOW, help="residual window after T, s (default 1)")
    p.add_argument("--shaper-modes", default="closed_loop", choices=SHAPER_MODES,
                   help="modes the shapers are designed for: the planning model under the joint PD (default) or "
                        "its open-loop frequencies")
    p.add_argument("--planners", default=",".join(PLANNERS), metavar="LIST",
                   help="comma-separated planners to run (default: all of them; leave out one that cannot plan the "
                        "move, e.g. a shaper longer than the move)")
    p.add_argument("--plot", metavar="DIR", help="write compare_torque.png, compare_tip_deflection.png, "
                                                 "compare_sensitivity.png to this folder")
    add_json(p)
    p.set_defaults(handler=compare_cmd)


def compare_cmd(args: argparse.Namespace) -> dict | str:
    arm = arm_from_args(args)
    start, angle = checked_move_args(args, arm)
    planners = checked_names("--planners", args.planners, PLANNERS)
    if args.plot and Path(args.plot).exists() and not Path(args.plot).is_dir():
        raise CliError(f"--plot: '{args.plot}' exists and is not a folder")

    def progress(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    c = compare(arm, args.time, start + angle, start, degree=args.degree, planners=planners,
                plant_modes=args.modes_plant,
                torque_max=args.torque_max, window=args.window, seed=args.seed, shaper_modes=args.shaper_modes,
                progress=progress)
    result = c.as_dict()
    if args.plot:
        from flexsym.plots.compare import comparison_figures

        progress(f"  drawing the figures -> {args.plot}/")
        try:
            result["plots"] = [str(f) for f in comparison_figures(c, args.plot)]
        except OSError as exc:
            raise InputError(f"--plot: cannot write to '{args.plot}': {exc.strerror}") from None
    if args.json:
        return result
    return markdown_table(c) + "".join(f"figure: {f}\n" for f in result.get("plots", []))
