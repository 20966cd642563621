"""`flexsym codegen`: the C torque evaluator of the joint law for the 4 kHz controller (flexsym.codegen)."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from flexsym.bench.controllers import gains_or_default
from flexsym.bench.laws import LAWS, canonical
from flexsym.cli.common import CliError, add_arm_options, add_json, arm_from_args, finite
from flexsym.paper import KD, KP
from flexsym.planning.family import parse_payload_range
from flexsym.planning.plan import min_degree

C_PLANNERS = tuple(name for name, entry in LAWS.items() if entry.c_evaluator)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("codegen", help="generate the C99 torque evaluator of the joint law (eqs. 11-13)")
    add_arm_options(p)
    p.add_argument("--degree", type=int, help="odd polynomial degree >= 4 n_e + 3 (default 4 n_e + 3)")
    p.add_argument("--kp", type=float, help=f"joint PD gain, N m/rad (default {KP}; on an elastic joint the PD on "
                                            "the motor angle of flexsym.planning.joint.motor_pd_gains)")
    p.add_argument("--kd", type=float, help=f"joint PD gain, N m s/rad (default {KD}; elastic joint: as --kp)")
    p.add_argument("--no-friction", action="store_true", help="leave out the friction compensation of eq. (13)")
    p.add_argument("--planner", default="polynomial", metavar="NAME",
                   help=f"a planner of the law table with a C evaluator: {', '.join(C_PLANNERS)}; the law is "
                        "eqs. (11)-(13) on its plan (default polynomial; polynomial_robust is designed for --time, "
                        "polynomial_min_degree ignores --degree)")
    p.add_argument("--controller", choices=("ff+fc+pd", "robust"), help=argparse.SUPPRESS)  # the old spelling
    p.add_argument("--out", required=True, metavar="DIR", help="folder to write (new, empty, or an earlier output)")
    p.add_argument("--angle", type=float, default=180.0, help="example motion: slew angle, deg (default 180)")
    p.add_argument("--from", dest="start", type=float, default=0.0, help="example motion: start, deg (default 0)")
    p.add_argument("--time", type=float, default=2.2, help="example motion: T, s (default 2.2)")
    p.add_argument("--build", action="store_true", help="also compile the shared library, load it and call it once")
    p.add_argument("--payload-range", metavar="LO:HI",
                   help="payload-scheduled evaluator: the tip payload mass Mp (kg, in LO:HI, e.g. 0:0.1) becomes an "
                        "argument after T; the plan's operators are Chebyshev interpolants in Mp (flexsym plan "
                        "--payload-range); outside the range it is clamped and flagged")
    p.add_argument("--report", action="store_true",
                   help="also build and time the evaluator: operations per call (worst case) and the median, 99.9th "
                        "percentile and max latency of 10^6 calls against the 250 us tick (--json: timing)")
    add_json(p)
    p.set_defaults(handler=codegen_cmd)


def _command(args: argparse.Namespace, degree: int, n: int, kp: float, kd: float) -> str:
    source = f"--arm {args.arm}" if args.arm else f"--preset {args.preset or 'dma'}"
    extra = (" --no-friction" if args.no_friction else "") + (
        f" --planner polynomial_robust --time {args.time!r}" if args.planner == "polynomial_robust" else "") + (
        f" --payload-range {args.payload_range}" if args.payload_range else "")
    return f"flexsym codegen {source} --modes {n} --degree {degree} --kp {kp!r} --kd {kd!r}{extra} --out DIR"


def _planner(args: argparse.Namespace) -> str:
    """--planner, or the old --controller (ff+fc+pd: polynomial, robust: polynomial_robust) with a deprecation
    line; a planner without a C evaluator is refused."""
    if args.controller is not None:
        new = "polynomial_robust" if args.controller == "robust" else "polynomial"
        print(f"flexsym: --controller {args.controller} is deprecated and will be refused in the next release; "
              f"say --planner {new}", file=sys.stderr)
        return new
    name = canonical(args.planner, "--planner")
    if name not in C_PLANNERS:
        raise CliError(f"--planner: {name} has no C evaluator (those that have: {', '.join(C_PLANNERS)})")
    return name


def codegen_cmd(args: argparse.Namespace) -> dict:
    from flexsym.codegen import build, generate, load, robust_spec, scheduled_spec, spec_from_arm  # casadi: when used
    from flexsym.codegen.generate import check_out, info
    from flexsym.codegen.timing import timing_report

    args.planner = _planner(args)
    arm = arm_from_args(args)
    if args.planner == "polynomial_min_degree":
        args.degree = min_degree(arm.modes.count)
    kp, kd = gains_or_default(arm, None, None if args.kp is None else finite("--kp", args.kp),
                              None if args.kd is None else finite("--kd", args.kd))
    theta_i = math.radians(finite("--from", args.start))
    theta_f = theta_i + math.radians(finite("--angle", args.angle))
    motion = (theta_i, theta_f, args.time)
    check_out(Path(args.out))  # refusals before the progress line: one stderr line each
    if args.payload_range is not None:
        payload = parse_payload_range(args.payload_range, "--payload-range")
        if args.planner == "polynomial_robust":
            raise CliError("--payload-range: the scheduled evaluator is the polynomial's law (not with --planner "
                           "polynomial_robust)")
        finite("--time", args.time, positive=True)
        spec = scheduled_spec(arm, payload, args.degree, kp, kd, not args.no_friction, motion=motion)
    elif args.planner == "polynomial_robust":
        finite("--time", args.time, positive=True)
        spec = robust_spec(arm, args.time, args.degree, kp, kd, not args.no_friction)
    else:
        spec = spec_from_arm(arm, args.degree, kp, kd, not args.no_friction)
    spec.plan(args.time, theta_f, theta_i)
    scheduled = "" if spec.family is None else (f", scheduled on Mp in [{spec.family.payload[0]:g}, "
                                                 f"{spec.family.payload[1]:g}] kg (Chebyshev degree "
                                                 f"{spec.family.chebyshev_degree})")
    print(f"flexsym codegen: {arm.name}, n_e = {spec.model.n}, degree {spec.degree}, planner {args.planner}"
          f"{scheduled} -> {args.out}/",
          file=sys.stderr, flush=True)
    gen = generate(spec, args.out, motion, _command(args, spec.degree, spec.model.n, kp, kd))
    result = {"files": list(gen.files), "function": gen.function, "inputs": list(gen.inputs),
              "outputs": list(gen.outputs), "folder": str(gen.folder), "baked": info(spec)}
    if args.build or args.report:
        print("  compiling the shared library (gcc -std=c99 -O2 -Wall -Wextra -Werror -pedantic) ...",
              file=sys.stderr, flush=True)
        library = build(gen.folder)
        result["library"] = str(library)
        result["smoke"] = smoke_call(load(library), spec, motion)
    if args.report:
        print("  timing 10^6 calls (make timing) ...", file=sys.stderr, flush=True)
        result["timing"] = timing_report(gen.folder, len(spec.inputs), len(gen.outputs), spec.scheduled)
        if not args.json:
            return _report_text(result)
    return result


def _report_text(result: dict) -> str:
    """The human form of --report: the timing lines after the generated folder."""
    t = result["timing"]
    tick = t["tick_ns"]
    return "\n".join([
        f"flexsym codegen: {result['function']}({', '.join(result['inputs'])}) in {result['folder']}/",
        f"  operations per call (worst case, fixed bounds): {t['ops']} ({t['ops_casadi']['total']} in the casadi "
        f"function, {t['ops_entry_point']} in the checks); stack at most {t['stack_bytes']} bytes, no recursion: "
        f"{t['recursive'] is False}",
        f"  latency over {t['calls']} calls on this machine: median {t['median_ns']:.0f} ns, 99.9th percentile "
        f"{t['p999_ns']:.0f} ns, max {t['max_ns']:.0f} ns (clock reading {t['timer_ns']:.0f} ns included)",
        f"  against the {tick / 1000:g} us tick: median {100 * t['median_ns'] / tick:.3f} %, 99.9th percentile "
        f"{100 * t['p999_ns'] / tick:.3f} %, max {100 * t['max_ns'] / tick:.1f} % (a shared machine's max is mostly "
        "the OS)",
    ])


def smoke_call(compiled, spec, motion: tuple[float, float, float]) -> dict:
    """One call at mid-motion on the reference (a scheduled evaluator: at mid-range payload), next to casadi's own
    evaluation of the same Function."""
    theta_i, theta_f, T = motion
    t = 0.5 * T
    p = spec.plan(T, theta_f, theta_i).evaluate(np.array([t]))
    payload = () if spec.family is None else (spec.family.mean,)
    args = (t, theta_i, theta_f, T, *payload, float(p.theta_c[0]), float(p.dtheta_c[0]))
    out, status = compiled.eval1(*args)
    from flexsym.codegen import torque_function

    ref = [float(v) for v in torque_function(spec)(*args)]
    return {"inputs": dict(zip(compiled.info["inputs"], args, strict=True)),
            "outputs": dict(zip(compiled.info["outputs"], out, strict=True)), "status": status,
            "max_difference_vs_casadi": max(abs(a - b) for a, b in zip(out, ref, strict=True))}
