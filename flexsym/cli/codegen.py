"""`flexsym codegen`: the C torque evaluator of the joint law for the 4 kHz controller (flexsym.codegen)."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from flexsym.bench.controllers import gains_or_default
from flexsym.cli.common import add_arm_options, add_json, arm_from_args, finite
from flexsym.paper import KD, KP


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("codegen", help="generate the C99 torque evaluator of the joint law (eqs. 11-13)")
    add_arm_options(p)
    p.add_argument("--degree", type=int, help="odd polynomial degree >= 4 n_e + 3 (default 4 n_e + 3)")
    p.add_argument("--kp", type=float, help=f"joint PD gain, N m/rad (default {KP}; on an elastic joint the PD on "
                                            "the motor angle of flexsym.planning.joint.motor_pd_gains)")
    p.add_argument("--kd", type=float, help=f"joint PD gain, N m s/rad (default {KD}; elastic joint: as --kp)")
    p.add_argument("--no-friction", action="store_true", help="leave out the friction compensation of eq. (13)")
    p.add_argument("--controller", default="ff+fc+pd", choices=("ff+fc+pd", "robust"),
                   help="ff+fc+pd: eqs. (11)-(13) on the polynomial (default); robust: the same law on the robust "
                        "shape of flexsym.planning.robust, designed for --time (same arguments: it measures "
                        "nothing more)")
    p.add_argument("--out", required=True, metavar="DIR", help="folder to write (new, empty, or an earlier output)")
    p.add_argument("--angle", type=float, default=180.0, help="example motion: slew angle, deg (default 180)")
    p.add_argument("--from", dest="start", type=float, default=0.0, help="example motion: start, deg (default 0)")
    p.add_argument("--time", type=float, default=2.2, help="example motion: T, s (default 2.2)")
    p.add_argument("--build", action="store_true", help="also compile the shared library, load it and call it once")
    add_json(p)
    p.set_defaults(handler=codegen_cmd)


def _command(args: argparse.Namespace, degree: int, n: int, kp: float, kd: float) -> str:
    source = f"--arm {args.arm}" if args.arm else f"--preset {args.preset or 'dma'}"
    extra = (" --no-friction" if args.no_friction else "") + (
        f" --controller robust --time {args.time!r}" if args.controller == "robust" else "")
    return f"flexsym codegen {source} --modes {n} --degree {degree} --kp {kp!r} --kd {kd!r}{extra} --out DIR"


def codegen_cmd(args: argparse.Namespace) -> dict:
    from flexsym.codegen import build, generate, load, robust_spec, spec_from_arm  # casadi: when used
    from flexsym.codegen.generate import check_out, info

    arm = arm_from_args(args)
    kp, kd = gains_or_default(arm, None, None if args.kp is None else finite("--kp", args.kp),
                              None if args.kd is None else finite("--kd", args.kd))
    if args.controller == "robust":
        finite("--time", args.time, positive=True)
        spec = robust_spec(arm, args.time, args.degree, kp, kd, not args.no_friction)
    else:
        spec = spec_from_arm(arm, args.degree, kp, kd, not args.no_friction)
    theta_i = math.radians(finite("--from", args.start))
    theta_f = theta_i + math.radians(finite("--angle", args.angle))
    motion = (theta_i, theta_f, args.time)
    check_out(Path(args.out))  # refusals before the progress line: one stderr line each
    spec.plan(args.time, theta_f, theta_i)
    print(f"flexsym codegen: {arm.name}, n_e = {spec.model.n}, degree {spec.degree}, controller {args.controller} "
          f"-> {args.out}/",
          file=sys.stderr, flush=True)
    gen = generate(spec, args.out, motion, _command(args, spec.degree, spec.model.n, kp, kd))
    result = {"files": list(gen.files), "function": gen.function, "inputs": list(gen.inputs),
              "outputs": list(gen.outputs), "folder": str(gen.folder), "baked": info(spec)}
    if args.build:
        print("  compiling the shared library (gcc -std=c99 -O2 -Wall -Wextra -Werror -pedantic) ...",
              file=sys.stderr, flush=True)
        library = build(gen.folder)
        result["library"] = str(library)
        result["smoke"] = smoke_call(load(library), spec, motion)
    return result


def smoke_call(compiled, spec, motion: tuple[float, float, float]) -> dict:
    """One call at mid-motion on the reference, next to casadi's own evaluation of the same Function."""
    theta_i, theta_f, T = motion
    t = 0.5 * T
    p = spec.plan(T, theta_f, theta_i).evaluate(np.array([t]))
    args = (t, theta_i, theta_f, T, float(p.theta_c[0]), float(p.dtheta_c[0]))
    out, status = compiled.eval1(*args)
    from flexsym.codegen import torque_function

    ref = [float(v) for v in torque_function(spec)(*args)]
    return {"inputs": dict(zip(compiled.info["inputs"], args, strict=True)),
            "outputs": dict(zip(compiled.info["outputs"], out, strict=True)), "status": status,
            "max_difference_vs_casadi": max(abs(a - b) for a, b in zip(out, ref, strict=True))}
