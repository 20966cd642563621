"""`flexsym calibrate`: records -> calibrated arm, every planner certified, the recommended plan (studies.calibrate)."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from flexsym.cli.common import CliError, add_json, finite
from flexsym.cli.plan import write_csv
from flexsym.errors import InputError
from flexsym.files.armfile import load_arm, save_arm
from flexsym.files.atomic import write_text
from flexsym.files.record import read_record
from flexsym.files.serialize import jsonable
from flexsym.studies.calibrate import TARGET_MRAD, law_table, plan_table

OUT_FILES = ("arm.toml", "plan.csv", "calibration.json", "calibration.png", "robustness_map.png")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "calibrate", help="records -> calibrated arm, every planner certified over the uncertainty box, the "
                          "recommended plan (planner and move time)",
        description="Identifies the modes with their uncertainty (sweeps, periodic records, the free decay after "
                    "each move of rest-to-rest records), diagnoses the arm file against the records, certifies "
                    "every planner of the law table over the box (identified frequencies +- 3 sigma, at least "
                    "+- 3 %%, friction +- 25 %%, the payload range) on the Dask engine, checks each certificate off "
                    "its grid, and recommends the fastest.")
    p.add_argument("records", nargs="+", metavar="RECORD", help="flexsym-record/1 files of the arm")
    p.add_argument("--arm", required=True, metavar="FILE", help="the arm file the records are of (TOML)")
    p.add_argument("--angle", required=True, type=float, metavar="DEG", help="the move to plan: slew angle, deg")
    p.add_argument("--from", dest="start", type=float, default=0.0, metavar="DEG", help="start angle, deg (default 0)")
    p.add_argument("--payload-range", metavar="MIN:MAX", help="tip mass the arm may carry, kg, absolute")
    p.add_argument("--target-mrad", type=float, default=TARGET_MRAD,
                   help=f"worst-case true residual tip deflection after T, mrad (default {TARGET_MRAD:g})")
    p.add_argument("--planners", metavar="NAME,...",
                   help=f"planners to certify (default the law table: {', '.join(e.name for e in law_table())})")
    p.add_argument("--out", metavar="DIR", help=f"write {', '.join(OUT_FILES)} (and c/ with --codegen) into DIR")
    p.add_argument("--codegen", action="store_true", help="also write the C evaluator of the recommended law into "
                                                          "DIR/c, where the law table says it has one")
    p.add_argument("--scheduler", metavar="ADDRESS", help="dask.distributed scheduler (default: local processes)")
    p.add_argument("--seed", type=int, default=0, help="noise seed of the bench runs (default 0)")
    add_json(p)
    p.set_defaults(handler=calibrate_cmd)


def payload_range(text: str | None) -> tuple[float, float] | None:
    """'MIN:MAX' in kg -> (min, max); CliError naming the flag for anything else."""
    if text is None:
        return None
    parts = text.split(":")
    try:
        lo, hi = (float(x) for x in parts) if len(parts) == 2 else (None, None)
    except ValueError:
        lo = hi = None
    if lo is None or hi is None or not (math.isfinite(lo) and math.isfinite(hi)):
        raise CliError(f"--payload-range: '{text}' is not MIN:MAX (kg)")
    if not 0 <= lo <= hi:
        raise CliError(f"--payload-range: need 0 <= MIN <= MAX, got '{text}'")
    return lo, hi


def _out_dir(text: str | None, codegen: bool) -> Path | None:
    if codegen and not text:
        raise CliError("--codegen needs --out DIR")
    if not text:
        return None
    out = Path(text)
    if out.exists() and not out.is_dir():
        raise CliError(f"--out: '{text}' exists and is not a folder")
    return out


def calibrate_cmd(args: argparse.Namespace) -> dict | str:
    from flexsym.studies.calibrate import calibrate

    angle = math.radians(finite("--angle", args.angle))
    start = math.radians(finite("--from", args.start))
    if angle == 0:
        raise CliError("--angle must be non-zero")
    target = finite("--target-mrad", args.target_mrad, positive=True)
    if args.seed < 0:
        raise CliError(f"--seed must be >= 0, got {args.seed}")
    payload = payload_range(args.payload_range)
    out = _out_dir(args.out, args.codegen)
    planners = None if args.planners is None else [n.strip() for n in args.planners.split(",") if n.strip()]
    arm = load_arm(args.arm)
    records = [read_record(path) for path in args.records]

    def say(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    cal = calibrate(records, arm, angle, theta_i=start, payload_range=payload, target_mrad=target, planners=planners,
                    seed=args.seed, scheduler=args.scheduler, progress=say)
    result = cal.as_dict()
    if out is not None:
        result["files"] = write_outputs(cal, out, args.codegen, say)
    return result if args.json else summary(result)


def write_outputs(cal, out: Path, codegen: bool, say) -> dict[str, str]:
    """The calibrated arm, the recommended plan (CSV as `flexsym plan --out`), the JSON, the figures and, with
    `codegen`, the C evaluator, into `out` (each file whole or not at all)."""
    out.mkdir(parents=True, exist_ok=True)
    files = {"arm": str(out / "arm.toml"), "json": str(out / "calibration.json")}
    save_arm(cal.arm, files["arm"])
    from flexsym.plots.calibrate import search_figure

    files["figure"] = str(out / "calibration.png")
    search_figure(cal, files["figure"])
    if cal.law is not None:
        files["plan"] = str(out / "plan.csv")
        write_csv(files["plan"], *plan_table(cal.law, cal.planning_arm.sensors.sample_rate_hz))
        from flexsym.plots.robustness import map_figure

        files["robustness_map"] = str(out / "robustness_map.png")
        map_figure(cal.robustness_map, files["robustness_map"])
    if codegen:
        entry = {e.name: e for e in law_table()}.get(cal.recommended) if cal.recommended else None
        if entry is None:
            files["c"] = "not written: no plan is recommended"
        elif not entry.c_evaluator:
            files["c"] = f"not written: the law table has no C evaluator for {cal.recommended}"
        else:
            say(f"  writing the C evaluator of {cal.recommended} into {out / 'c'}/ ...")
            files["c"] = str(_codegen(cal, out / "c"))
    write_text(files["json"], json.dumps(jsonable({**cal.as_dict(), "files": files}), indent=1) + "\n")
    return files


def _codegen(cal, folder: Path) -> Path:
    from flexsym.codegen import generate, robust_spec, spec_from_arm
    from flexsym.codegen.generate import check_out

    check_out(folder)
    law = cal.law
    arm, T = cal.planning_arm, cal.certificates[cal.recommended].T
    degree = law.plan.degree
    if cal.recommended == "polynomial_robust":
        spec = robust_spec(arm, T, degree, law.kp, law.kd, law.friction is not None)
    else:
        spec = spec_from_arm(arm, degree, law.kp, law.kd, law.friction is not None)
    command = (f"flexsym codegen --arm {folder.parent / 'arm.toml'} --degree {degree} --kp {law.kp!r} --kd {law.kd!r}"
               + (f" --controller robust --time {T!r}" if cal.recommended == "polynomial_robust" else "")
               + f" --out {folder}")
    generate(spec, folder, (cal.theta_i, cal.theta_f, T), command)
    return folder


def summary(r: dict) -> str:
    """The recommendation in a few lines, SHAPER_CALIBRATE style (the JSON has everything)."""
    lines = []
    cal = r["calibrated_arm"]
    lines.append(f"calibrated arm: EI x {cal['EI_over_declared']:.4f} of the declared (diagnosis: "
                 f"{r['diagnosis']['effect']})")
    for m in r["modes"]:
        lo, hi = m["frequency_ci_hz"]
        lines.append(f"  mode {m['mode']}: {m['identified_hz']:.4g} Hz [{lo:.4g}, {hi:.4g}] ({m['source']})")
    box = r["box"]
    lines.append(f"uncertainty box: frequency x {box['frequency_factor'][0]:.4f}-{box['frequency_factor'][1]:.4f}, "
                 f"friction x {box['friction_factor'][0]:g}-{box['friction_factor'][1]:g}, payload + "
                 f"{box['payload_added_kg'][0]:g}-{box['payload_added_kg'][1]:g} kg")
    if r["planner"] is None:
        lines.append(f"no planner is certified for {r['angle_deg']:g} deg at {1e3 * r['target']:g} mrad")
    else:
        lines.append(f"recommended planner: {r['planner']} at T = {r['T']:.4g} s for {r['angle_deg']:g} deg: "
                     f"worst case {1e3 * r['worst_case_residual']:.3g} mrad over the grid, "
                     f"{1e3 * r['check_worst_case_residual']:.3g} mrad off it (target {1e3 * r['target']:g}); "
                     f"peak torque {r['peak_torque_corners']:.3g} N m at the box's corners, margin "
                     f"{r['torque_margin']:.3g} N m to {r['torque_max']:g} N m")
        if r["runner_up"]:
            u = r["runner_up"]
            lines.append(f"runner-up: {u['planner']} at T = {u['T']:.4g} s")
    for name, why in r["why_not"].items():
        lines.append(f"  {name}: {why}")
    lines += [f"wrote {k}: {v}" for k, v in r.get("files", {}).items()]
    lines.append(f"({r['elapsed_s']:.0f} s)")
    return "\n".join(lines) + "\n"


__all__ = ["InputError", "OUT_FILES", "calibrate_cmd", "payload_range", "register", "summary"]
