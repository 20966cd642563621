"""Options and output shared by the subcommands."""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

import numpy as np

from flexsym.arm import PRESETS, Arm, load_arm, preset


class CliError(Exception):
    """A bad command line (argparse-level); reported like InputError."""


def add_arm_options(p: argparse.ArgumentParser, modes: bool = True) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--arm", metavar="FILE", help="arm file (TOML, arm-format.md)")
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


def jsonable(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return jsonable(v.tolist())
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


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
