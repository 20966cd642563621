"""Options and output shared by the subcommands."""

from __future__ import annotations

import argparse
import json
import math
import re
from typing import Any

from flexsym.errors import InputError
from flexsym.files.armfile import PRESETS, load_arm, preset
from flexsym.files.serialize import jsonable
from flexsym.model.arm import Arm

#: The flag that sets each library parameter (`InputError.param`, or the name a library message starts with);
#: values the flag takes in other units (--angle in deg for theta_f in rad) keep the library's value in the message,
#: with its unit.
FLAGS = {
    "T": "--time", "theta_f": "--angle", "theta_i": "--from", "degree": "--degree", "n_modes": "--modes",
    "modes": "--modes", "plant_modes": "--modes-plant", "torque_max": "--torque-max", "seed": "--seed",
    "window": "--window", "band": "--band", "deadband_counts": "--deadband", "controller": "--controller",
    "kp": "--kp", "kd": "--kd", "effects": "--effect", "preset": "--preset", "out": "--out", "out_dir": "--out",
    "plot": "--plot", "build": "--build", "payload": "--payload-range", "shaper_modes": "--shaper-modes",
    "planners": "--planners",
    "friction_error": "--friction-error", "scheduler": "--scheduler", "output": "--output",
    "output_order": "--output-order", "period": "--period", "method": "--method", "bias_speed": "--bias-speed",
    "f0": "--f0", "f1": "--f1", "duration": "--duration", "amplitude": "--amplitude", "dwell": "--dwell",
    "ramp": "--ramp", "speeds": "--speeds", "torque_only": "--torque-only",
    "delay_ticks": "--delay-ticks",
}


class CliError(Exception):
    """A bad command line (argparse-level); reported like InputError."""


def add_arm_options(p: argparse.ArgumentParser, modes: bool = True) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--arm", metavar="FILE", help="arm file (TOML, docs/arm-format.md)")
    g.add_argument("--preset", metavar="NAME", help=f"built-in arm: {', '.join(PRESETS)} (default dma)")
    if modes:
        p.add_argument("--modes", type=int, metavar="N", help="flexible modes n_e (default: the arm file's count)")


def add_json(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")


def arm_from_args(args: argparse.Namespace) -> Arm:
    arm = load_arm(args.arm) if getattr(args, "arm", None) else preset(getattr(args, "preset", None) or "dma")
    n = getattr(args, "modes", None)
    return arm if n is None else arm.with_modes(n)


def finite(flag: str, value: float, *, positive: bool = False) -> float:
    if not math.isfinite(value) or (positive and value <= 0):
        raise CliError(f"{flag} must be {'a finite number > 0' if positive else 'finite'}, got {value!r}")
    return value


def checked_move_args(args: argparse.Namespace) -> tuple[float, float]:
    """(start, angle) in rad of a command that runs a move on the bench (compare, robustness), after the checks
    of --from, --angle, --time, --window, --torque-max and --seed."""
    start, angle = math.radians(finite("--from", args.start)), math.radians(finite("--angle", args.angle))
    finite("--time", args.time, positive=True)
    finite("--window", args.window, positive=True)
    if args.torque_max is not None:
        finite("--torque-max", args.torque_max, positive=True)
    if args.seed < 0:
        raise CliError(f"--seed must be >= 0, got {args.seed}")
    return start, angle


def flag_message(exc: InputError) -> str:
    """The error's message as the command line says it: the library parameter it names replaced by its flag."""
    text = str(exc)
    lead = re.match(r"[A-Za-z_]\w*", text)
    param = exc.param or (lead.group(0) if lead else None)
    if param in FLAGS and text.startswith(param) and text[len(param):len(param) + 1] in (" ", ":"):
        return FLAGS[param] + text[len(param):]
    return text


def _human(v: Any, indent: str = "") -> list[str]:
    lines = []
    for k, x in v.items():
        if isinstance(x, dict):
            lines.append(f"{indent}{k}:")
            lines += _human(x, indent + "  ")
        elif isinstance(x, list) and x and isinstance(x[0], float):
            lines.append(f"{indent}{k}: " + ", ".join(f"{e:.6g}" for e in x))
        elif isinstance(x, float):
            lines.append(f"{indent}{k}: {x:.6g}")
        else:
            lines.append(f"{indent}{k}: {x}")
    return lines


def emit(result: Any, args: argparse.Namespace) -> None:
    """Print a handler's result: JSON with --json, else readable lines; a str is printed as is."""
    if isinstance(result, str):
        print(result, end="" if result.endswith("\n") else "\n")
    elif getattr(args, "json", False):
        print(json.dumps(jsonable(result)))
    elif result:
        print("\n".join(_human(jsonable(result))))
