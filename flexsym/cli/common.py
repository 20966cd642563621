"""Options and output shared by the subcommands."""

from __future__ import annotations

import argparse
import json
import math
import os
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


#: bytes a simulated sample costs per state of the plant, beyond the state itself: the outputs (theta_c, theta_t,
#: tip_acc, 7 curvatures), torques, friction modes, the law's references, the metrics' and the record's copies, and a
#: factor 2 for the temporaries of numpy
SAMPLE_OVERHEAD = 60


def memory_limit() -> float:
    """Bytes a run may ask for: half the machine's physical memory (8 GiB where the system does not say)."""
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")) / 2
    except (ValueError, OSError, AttributeError):
        return 8.0 * 2**30


def check_run_size(flag: str, seconds: float, rate_hz: float, *, states: int = 18, runs: int = 1) -> None:
    """Refuse, before anything is allocated, a simulation of `seconds` at `rate_hz` whose arrays (`states` plant
    states per sample, `runs` at once) would not fit in `memory_limit()`; `flag` is the option to blame."""
    samples = seconds * rate_hz
    need = samples * (states + 4 + SAMPLE_OVERHEAD) * 8 * 2 * runs
    limit = memory_limit()
    if not math.isfinite(need) or need > limit:
        raise CliError(f"{flag}: {seconds:g} s at {rate_hz:g} Hz are {samples:.3g} samples"
                       + (f" x {runs} runs" if runs > 1 else "") + f", about {need / 2**30:.3g} GiB of memory, more "
                       f"than the {limit / 2**30:.3g} GiB a run may take (half of this machine's): ask for less")


def checked_move_args(args: argparse.Namespace, arm: Arm | None = None, runs: int = 1) -> tuple[float, float]:
    """(start, angle) in rad of a command that runs a move on the bench (compare, robustness), after the checks
    of --from, --angle, --time, --window, --torque-max and --seed, and with `arm`, of the run's size against memory
    (`runs` simulated at once)."""
    start, angle = math.radians(finite("--from", args.start)), math.radians(finite("--angle", args.angle))
    finite("--time", args.time, positive=True)
    finite("--window", args.window, positive=True)
    if args.torque_max is not None:
        finite("--torque-max", args.torque_max, positive=True)
    if args.seed < 0:
        raise CliError(f"--seed must be >= 0, got {args.seed}")
    if arm is not None:
        check_run_size("--window" if args.window > args.time else "--time", args.time + args.window,
                       arm.sensors.sample_rate_hz, states=2 * max(args.modes_plant, 1) + 2, runs=runs)
    return start, angle


def checked_names(flag: str, text: str, known: tuple[str, ...]) -> tuple[str, ...]:
    """A comma-separated list of names, each one of `known` (refused before any work starts, naming the flag)."""
    from flexsym.bench.laws import canonical  # the law table's spelling rules (old spellings warned)

    names = tuple(canonical(n.strip(), flag, known, "name") for n in text.split(",") if n.strip())
    if not names:
        raise CliError(f"{flag}: no name in '{text}' (known: {', '.join(known)})")
    return names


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
