"""`flexsym joint published`: the published elastic-joint case, its table and figure."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from flexsym.cli.common import add_json
from flexsym.files.atomic import write_text_atomic
from flexsym.files.serialize import jsonable
from flexsym.planning.joint import PUBLISHED_CASES, joint_plan, published_arm, published_case


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("joint", help="elastic joint (arm files with a [joint] table)")
    joint_sub = p.add_subparsers(dest="joint_command", required=True, parser_class=type(p))
    pub = joint_sub.add_parser("published", help="the published case: 90 deg in 1 s and 0.5 s, 3 modes, degree 15")
    pub.add_argument("--out", metavar="DIR", help="write table.md, table.json and joint_case.png there")
    add_json(pub)
    pub.set_defaults(handler=published_cmd)


def _markdown(rows: list[dict]) -> str:
    lines = ["| tip mass [kg] | T [s] | f1, f2, f3 [Hz] | peak torque [N m] | peak tip deflection [m] "
             "| peak joint twist [deg] |", "|---:|---:|---|---:|---:|---:|"]
    for r in rows:
        f = ", ".join(f"{x:.4f}" for x in r["frequencies_hz"])
        lines.append(f"| {r['tip_mass']:g} | {r['T']:g} | {f} | {r['peak_torque']:.1f} | "
                     f"{r['peak_tip_deflection_m']:.3f} | {r['peak_twist_deg']:.1f} |")
    return "\n".join(lines) + "\n"


def published_cmd(args: argparse.Namespace) -> dict | str:
    rows = published_case()
    result: dict = {"cases": rows}
    if args.out:
        from flexsym.plots.joint import joint_figure

        out = Path(args.out)
        write_text_atomic(out / "table.md", _markdown(rows))
        write_text_atomic(out / "table.json", json.dumps(jsonable(rows), indent=1) + "\n")
        plans = [joint_plan(published_arm(Mp), math.pi / 2, T, degree=15) for Mp, T in PUBLISHED_CASES]
        joint_figure(plans, out / "joint_case.png", "elastic joint: 0 -> 90 deg, 3 modes, degree 15")
        result["out"] = str(out)
    return result if args.json else _markdown(rows)
