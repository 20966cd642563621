"""`flexsym arm show`, `flexsym modes`, `flexsym plan`, `flexsym demo`."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

import flexsym.planning.joint as joint
from flexsym.api import plan as fx_plan
from flexsym.bench.laws import PLANNERS, canonical
from flexsym.cli.common import CliError, add_arm_options, add_json, arm_from_args, check_run_size
from flexsym.files.armfile import load_arm, preset_toml
from flexsym.files.atomic import write_text_atomic
from flexsym.model.modal import ModalModel
from flexsym.model.modes import compute_modes
from flexsym.planning.plan import Plan, make_plan, summary
from flexsym.studies.compare import shortest_time


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("arm", help="arm files")
    arm_sub = p.add_subparsers(dest="arm_command", required=True, parser_class=type(p))
    show = arm_sub.add_parser("show", help="print an arm file (a preset's, to start one of your own)")
    add_arm_options(show, modes=False)
    show.set_defaults(handler=arm_show)

    p = sub.add_parser("modes", help="eigenfrequencies and mode-shape data of an arm")
    add_arm_options(p)
    add_json(p)
    p.set_defaults(handler=modes_cmd)

    p = sub.add_parser("plan", help="rest-to-rest plan: nominal torque (eq. 11) and references (eq. 10)")
    add_plan_options(p)
    p.add_argument("--planner", default="polynomial", metavar="NAME",
                   help=f"a planner of the law table: {', '.join(PLANNERS)} (default polynomial, the paper's)")
    p.add_argument("--out", metavar="CSV", help="write the plan sampled at the arm's sample rate")
    p.add_argument("--plot", metavar="PNG", help="write a figure of the plan")
    p.add_argument("--payload-range", metavar="LO:HI",
                   help="plan the move for every tip payload mass in LO:HI kg (e.g. 0:0.1): a plan family, "
                        "Chebyshev interpolants in Mp with their error bound (flexsym.planning.family)")
    add_json(p)
    p.set_defaults(handler=plan_cmd)

    p = sub.add_parser("demo", help="the paper's 180 deg / 2.2 s plan for the dma arm: figures and a summary")
    p.add_argument("--out", default="out/demo", metavar="DIR")
    add_json(p)
    p.set_defaults(handler=demo_cmd)


def add_plan_options(p: argparse.ArgumentParser) -> None:
    add_arm_options(p)
    p.add_argument("--angle", type=float, default=180.0, help="slew angle, deg (default 180)")
    p.add_argument("--from", dest="start", type=float, default=0.0, help="start angle, deg (default 0)")
    p.add_argument("--time", type=float, default=2.2, help="motion time T, s (default 2.2)")
    p.add_argument("--degree", type=int, help="odd polynomial degree >= 4 n_e + 3 (default 4 n_e + 3)")


MAX_DEGREE = 201  #: --degree: 4 n_e + 3 for the most modes planning takes is 51; past 201 the torque search alone
#: takes minutes and the polynomial adds nothing


def plan_from_args(args: argparse.Namespace) -> Plan:
    if args.degree is not None and args.degree > MAX_DEGREE:
        raise CliError(f"--degree must be at most {MAX_DEGREE}, got {args.degree}")
    arm = arm_from_args(args)
    start, angle = math.radians(args.start), math.radians(args.angle)  # make_plan names a non-finite one
    model = ModalModel(compute_modes(arm))
    return make_plan(model, args.time, start + angle, start, args.degree)


def arm_show(args: argparse.Namespace) -> str:
    if args.arm:
        load_arm(args.arm)  # validate first: a missing or bad file is one error line, exit 2
        return Path(args.arm).read_text(encoding="utf-8")
    return preset_toml(args.preset or "dma")


def modes_cmd(args: argparse.Namespace) -> dict:
    arm = arm_from_args(args)
    m = compute_modes(arm)
    out = {"frequencies_hz": m.frequencies_hz, "beta": m.beta, "dphi0": m.dphi0, "phi_tip": m.phi_tip,
           "J": arm.J, "damping": m.zeta, "frequencies_model_hz": m.omega_model / (2 * math.pi)}
    if arm.joint is not None:
        out["joint"] = joint.modes_summary(arm)
    return out


def plan_table(plan: Plan, rate_hz: float) -> tuple[list[str], np.ndarray]:
    t = np.arange(0.0, plan.T + 0.5 / rate_hz, 1.0 / rate_hz)
    p = plan.evaluate(t)
    cols = ["t", "tau_d", "theta", "theta_c_ref", "theta_c_dot_ref", "theta_t_ref", "y_d"]
    return cols, np.column_stack([t, p.tau_d, p.x[:, 0], p.theta_c, p.dtheta_c, p.theta_t, p.y_d])


def write_csv(path: str, cols: list[str], data: np.ndarray) -> None:
    lines = [",".join(cols)] + [",".join(f"{v:.17g}" for v in row) for row in data]
    write_text_atomic(path, "\n".join(lines) + "\n")


def family_cmd(args: argparse.Namespace) -> dict:
    """`flexsym plan --payload-range LO:HI`: the plan family's summary (and --plot its figure)."""
    from flexsym.planning.family import parse_payload_range, plan_family

    payload = parse_payload_range(args.payload_range, "--payload-range")
    if args.out:
        raise CliError("--out: not with --payload-range (the CSV is one plan's: drop --payload-range and set the "
                       "payload in the arm file)")
    arm = arm_from_args(args)
    start, angle = math.radians(args.start), math.radians(args.angle)
    family = plan_family(arm, start + angle, args.time, payload, theta_i=start, degree=args.degree)
    result = family.summary()
    if result["exceeds_torque_max"]:
        print(f"warning: peak torque up to {result['peak_torque_range'][1]:.4g} N m over the payload range exceeds the "
              f"arm's torque_max {result['torque_max']:g} N m", file=sys.stderr)
    if args.plot:
        from flexsym.plots.family import family_figure

        family_figure(family, args.plot)
        result["plot"] = args.plot
    return result


def planned_move_cmd(args: argparse.Namespace, name: str) -> dict:
    """`flexsym plan --planner NAME` for a planner whose law holds no `Plan` (OCP, rigid law, shapers)."""
    arm = arm_from_args(args)
    start, angle = math.radians(args.start), math.radians(args.angle)
    move = fx_plan(arm, start + angle, args.time, theta_i=start, degree=args.degree, planner=name)
    if isinstance(move, Plan):
        return plan_result(args, move)
    rate = arm.sensors.sample_rate_hz
    t = np.arange(0.0, move.T + 0.5 / rate, 1.0 / rate)
    peak = move.peak_torque(rate)
    result = {"planner": name, "T": move.T, "theta_f": move.theta_f, "peak_torque": peak,
              "peak_feedforward": float(np.max(np.abs(move.feedforward(t)))), "torque_max": arm.actuator.torque_max,
              "exceeds_torque_max": peak > arm.actuator.torque_max, "law": move.law.describe()}
    if args.out:
        write_csv(args.out, ["t", "tau_d", "theta_c_ref", "theta_c_dot_ref"],
                  np.column_stack([t, move.tau_d(t), move.theta_c_ref(t), move.theta_c_dot_ref(t)]))
        result["csv"] = args.out
    if args.plot:
        raise CliError(f"--plot draws a plan of eq. (11); planner {name} has none (--out writes its samples)")
    return result


def plan_cmd(args: argparse.Namespace) -> dict:
    name = canonical(args.planner, "--planner")
    if args.payload_range is not None:
        if name != "polynomial":
            raise CliError(f"--payload-range schedules the polynomial plan of eqs. (10)-(11), not --planner {name}")
        return family_cmd(args)
    if name != "polynomial":
        return planned_move_cmd(args, name)
    return plan_result(args, plan_from_args(args))


def plan_result(args: argparse.Namespace, plan: Plan) -> dict:
    result = summary(plan)
    result |= {"shortest_T_for_torque_max": None, "feasible_T_for_torque_max": None}
    if result["exceeds_torque_max"]:
        result |= shortest_time(plan, result["torque_max"])
        shortest, limit = result["shortest_T_for_torque_max"], result["torque_max"]
        fix = (f"the shortest --time that fits is {shortest:.4g} s" if shortest is not None else
               f"--time {result['feasible_T_for_torque_max']:.4g} s fits (the shortest was not searched)")
        print(f"warning: peak torque {result['peak_torque']:.4g} N m exceeds the arm's torque_max {limit:g} N m; "
              f"{fix}", file=sys.stderr)
    if plan.model.modes.arm.joint is not None:
        result["joint"] = joint.summary(plan)
    if args.out:
        check_run_size("--time", plan.T, plan.model.modes.arm.sensors.sample_rate_hz, states=0)
        write_csv(args.out, *plan_table(plan, plan.model.modes.arm.sensors.sample_rate_hz))
        result["csv"] = args.out
    if args.plot:
        from flexsym.plots.plan import plan_figure

        plan_figure(plan, args.plot)
        result["plot"] = args.plot
    return result


def demo_cmd(args: argparse.Namespace) -> dict:
    from flexsym.demo import run_demo

    if not args.out:
        raise CliError("--out must name a folder")
    summary = run_demo(args.out)  # prints a progress line per stage
    return summary if args.json else f"flexsym demo: done; figures and summary.json in {args.out}/"
