"""`flexsym robustness`: residual vibration of planners over a grid of plant variants, on Dask
(flexsym.studies.robustness)."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from flexsym.bench.laws import PLANNERS, SHAPER_MODES
from flexsym.bench.metrics import WINDOW
from flexsym.cli.common import CliError, add_json, arm_from_args, checked_move_args, checked_names
from flexsym.cli.plan import add_plan_options
from flexsym.cli.simulate import add_bench_options
from flexsym.errors import InputError
from flexsym.paper import DEGREE
from flexsym.studies.robustness import METRICS, RUNS_PER_TASK, as_dict, robustness, write_netcdf


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "robustness", help="residual vibration of planners over frequency error x payload (x friction), on Dask",
        description="Runs each planner on every plant variant of the grid (frequencies x factor, a tip payload "
                    "added, friction levels x factor) on the batched bench, as Dask tasks: Dask's local process "
                    "pool by default, a dask.distributed cluster with --scheduler. Ranges are start:stop:count "
                    "(count values from start to stop) or one value.")
    add_plan_options(p)
    p.set_defaults(degree=DEGREE)
    add_bench_options(p)
    p.add_argument("--planners", default="polynomial,zvd",
                   help=f"comma-separated, of {', '.join(PLANNERS)} (default polynomial,zvd)")
    p.add_argument("--freq", default="1", metavar="RANGE", help="frequency factors, plant / model (default 1)")
    p.add_argument("--payload", default="0", metavar="RANGE", help="tip payload added to the arm's, kg (default 0)")
    p.add_argument("--friction", metavar="RANGE", help="factors on the bench's friction Fs, Fv (default 1)")
    p.add_argument("--window", type=float, default=WINDOW, help="residual window after T, s (default 1)")
    p.add_argument("--shaper-modes", default="closed_loop", choices=SHAPER_MODES,
                   help="modes the shapers are designed for (as flexsym compare)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="dask.distributed scheduler, e.g. tcp://10.0.0.5:8786 (default: Dask's local process pool)")
    p.add_argument("--runs-per-task", type=int, default=RUNS_PER_TASK,
                   help=f"runs (variants x planners) per Dask task (default {RUNS_PER_TASK})")
    p.add_argument("--plot", metavar="PNG", help="write the map, one heatmap per planner")
    p.add_argument("--out", metavar="NC", help="write the map as netCDF (xarray Dataset)")
    add_json(p)
    p.set_defaults(handler=robustness_cmd)


MAX_GRID = 10_000  #: values on one axis of the grid (10^4 x 10^4 variants would run for days)


def parse_range(flag: str, text: str) -> tuple[float, ...]:
    """'start:stop:count' -> count values from start to stop (count 1: start), or one number."""
    parts = text.split(":")
    try:
        if len(parts) == 1:
            return (float(parts[0]),)
        if len(parts) != 3:
            raise ValueError
        start, stop, count = float(parts[0]), float(parts[1]), parts[2]
    except ValueError:
        raise CliError(f"{flag}: '{text}' is not start:stop:count or a number") from None
    if not (count.strip().lstrip("+-").isdigit()) or not 1 <= int(count) <= MAX_GRID:
        raise CliError(f"{flag}: the count in '{text}' must be an integer from 1 to {MAX_GRID}")
    if not (math.isfinite(start) and math.isfinite(stop)):
        raise CliError(f"{flag}: '{text}' must have finite start and stop")
    if stop < start:
        raise CliError(f"{flag}: stop {stop:g} is below start {start:g} in '{text}'")
    return tuple(np.linspace(start, stop, int(count)).tolist())


def _summary(result: dict) -> str:
    lines = [f"{result['runs']} runs in {result['elapsed_s']:.1f} s ({result['runs_per_s']:.0f} runs/s, "
             f"{result['engine']}), torque limit {result['torque_max_used']:.3g} N m",
             "residual tip deflection peak, true state [mrad] over the grid:",
             f"  {'planner':22s} {'min':>8s} {'median':>8s} {'max':>8s}  {'<= 1 mrad':>9s}"]
    for name, grid in result[METRICS[0]].items():
        v = 1e3 * np.asarray(grid, dtype=float)
        lines.append(f"  {name:22s} {v.min():8.3f} {np.median(v):8.3f} {v.max():8.3f}  {np.mean(v <= 1.0):9.0%}")
    lines += [f"figure: {result['plot']}"] if "plot" in result else []
    lines += [f"netCDF: {result['out']}"] if "out" in result else []
    return "\n".join(lines) + "\n"


def robustness_cmd(args: argparse.Namespace) -> dict | str:
    if args.runs_per_task < 1:
        raise CliError(f"--runs-per-task must be an integer >= 1, got {args.runs_per_task}")
    arm = arm_from_args(args)
    start, angle = checked_move_args(args, arm, runs=args.runs_per_task)
    planners = checked_names("--planners", args.planners, PLANNERS)
    freqs, pays = parse_range("--freq", args.freq), parse_range("--payload", args.payload)
    fricts = parse_range("--friction", args.friction) if args.friction is not None else (1.0,)
    for flag, path in (("--plot", args.plot), ("--out", args.out)):
        if path and Path(path).is_dir():
            raise CliError(f"{flag}: '{path}' is a folder")
    from tqdm import tqdm

    bar: list[tqdm] = []

    def progress(done: int, total: int) -> None:
        if not bar:
            bar.append(tqdm(total=total, unit="task", desc="robustness", file=sys.stderr, leave=True))
        bar[0].update(done - bar[0].n)

    print(f"robustness: {len(planners)} planners x {len(freqs)} x {len(pays)} x {len(fricts)} plant variants = "
          f"{len(planners) * len(freqs) * len(pays) * len(fricts)} runs on "
          f"{'Dask local processes' if args.scheduler is None else args.scheduler}", file=sys.stderr, flush=True)
    try:
        ds = robustness(arm, args.time, start + angle, start, planners=planners, freq_factors=freqs,
                        payloads=pays, friction_factors=fricts, degree=args.degree, plant_modes=args.modes_plant,
                        torque_max=args.torque_max, window=args.window, seed=args.seed,
                        shaper_modes=args.shaper_modes, scheduler=args.scheduler, runs_per_task=args.runs_per_task,
                        progress=progress)
    finally:
        if bar:
            bar[0].close()
    result = as_dict(ds, with_friction=args.friction is not None)
    if args.out:
        write_netcdf(ds, args.out)
        result["out"] = args.out
    if args.plot:
        from flexsym.plots.robustness import map_figure

        try:
            map_figure(ds, args.plot)
        except OSError as exc:
            raise InputError(f"--plot: cannot write '{args.plot}': {exc.strerror}") from None
        result["plot"] = args.plot
    return result if args.json else _summary(result)
