"""`flexsym diagnose`: records -> the effect the arm file lacks, the augmented arm file, the error before and after."""

from __future__ import annotations

import argparse
import math
import sys

from flexsym.bench.effects import EFFECTS
from flexsym.bench.laws import Move
from flexsym.cli.common import CliError, add_arm_options, add_json, arm_from_args, check_run_size, finite
from flexsym.files.armfile import save_arm
from flexsym.files.atomic import write_text_atomic
from flexsym.files.record import read_record
from flexsym.studies.diagnose import as_dict, diagnose, report
from flexsym.studies.diagnose.loop import default_move


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("diagnose", help="which catalogued effect the arm file lacks, from records (or terms "
                                        "discovered by sparse regression, or that the residual is unexplained); the "
                                        "augmented arm file and the error before and after")
    p.add_argument("records", nargs="+", metavar="RECORD", help="flexsym-record/1 files of one arm (t, tau, theta_c; "
                   "theta_t, tip_acc, kappa_k used when present)")
    add_arm_options(p, modes=False)
    p.add_argument("--effects", metavar="NAME,...", help="candidate effects (default: the whole catalogue: "
                   f"{', '.join(EFFECTS)})")
    p.add_argument("--out", metavar="TOML", help="write the augmented arm file (the arm file itself if none is found)")
    p.add_argument("--report", metavar="MD", help="write a Markdown report")
    p.add_argument("--plot", metavar="DIR", help="write the figures (PNG) into DIR")
    p.add_argument("--materiality", type=float, metavar="RAD", help="the smallest residual that matters: RMS above "
                   "the noise floor of the joint or tip angle in the windows, rad (default: a third of the "
                   "encoder's quantisation error RMS); less is `none` even where significant")
    g = p.add_argument_group("fresh experiment", "the slew planned with the declared and with the augmented arm "
                             "(default: 180 deg in 2.5 s from the first record's start, its kind of controller)")
    g.add_argument("--angle", type=float, metavar="DEG", help="slew angle, deg")
    g.add_argument("--from", dest="start", type=float, metavar="DEG", help="start angle, deg")
    g.add_argument("--time", type=float, metavar="S", help="motion time T, s")
    g.add_argument("--controller", choices=("ff+fc", "ff+fc+pd"), help="controller (flexsym.bench.controllers)")
    g.add_argument("--no-experiment", action="store_true", help="leave the fresh experiment out")
    add_json(p)
    p.set_defaults(handler=diagnose_cmd)


def _candidates(text: str | None) -> list[str] | None:
    if text is None:
        return None
    names = [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in EFFECTS]
    if unknown or not names:
        raise CliError(f"--effects: unknown effect '{unknown[0] if unknown else text}' (known: {', '.join(EFFECTS)})")
    return names


def _move(args: argparse.Namespace, first) -> Move:
    base = default_move(first)
    start = math.radians(finite("--from", args.start)) if args.start is not None else base.theta_i
    angle = math.radians(finite("--angle", args.angle)) if args.angle is not None else base.theta_f - base.theta_i
    T = finite("--time", args.time, positive=True) if args.time is not None else base.T
    kind = args.controller or base.controller
    return Move(theta_i=start, theta_f=start + angle, T=T, controller=kind)


def diagnose_cmd(args: argparse.Namespace) -> dict:
    names = _candidates(args.effects)
    arm = arm_from_args(args)
    records = [read_record(path) for path in args.records]
    move = _move(args, records[0])
    if not args.no_experiment:  # the fresh slew runs T + 1 s on the bench of the arm
        check_run_size("--time", move.T + 1.0, arm.sensors.sample_rate_hz)

    def progress(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    tol = finite("--materiality", args.materiality, positive=True) if args.materiality is not None else None
    d = diagnose(records, arm, effects=names, move=move, experiment=not args.no_experiment, materiality=tol,
                 progress=progress)
    result = as_dict(d)
    if args.plot:
        from flexsym.plots.diagnose import figures

        result["figures"] = [str(f) for f in figures(d, args.plot)]
    if args.report:
        write_text_atomic(args.report, report(d))
        result["report"] = args.report
    if args.out:
        save_arm(d.augmented, args.out)
        result["out"] = args.out
    return result if args.json else _summary(result)


def _summary(r: dict) -> str:
    """The result in a few lines (the JSON has everything)."""
    params = "" if r["terms"] else ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                                             for k, v in r["parameters"].items())
    lines = [f"effect: {r['effect']}" + (f" ({params})" if params else "")]
    lines += [f"  {t['coefficient']:+.5g} {t['unit']} x {t['term']}" for t in r["terms"]]
    if r["terms"]:
        lines += [f"  = friction along the turn, {f['k']:g} cycles a turn: {f['amplitude']:.3g} N m"
                  + (f" (a = {f['a']:.3g} of Fs)" if f["a"] is not None else "") + f", phase {f['phase']:.3g} rad"
                  for f in r["discovery"]["friction_along_the_turn"]]
    lines.append(f"error before: {r['error_before']:.4g}, after: {r['error_after']:.4g}  ({r['metric']})")
    for rej in r["rejected"]:
        lines.append(f"rejected: {rej['effect']} ({rej['reason']})")
    ev = r.get("evidence")
    if r["effect"] == "unexplained" and ev:
        harm = ev["position_harmonics"][0]
        lines.append(f"unexplained: residual RMS {ev['rms_over_floor']:.3g} x the records' noise floor "
                     f"(z = {ev['z']:.3g}); best position harmonic {harm['cycles_per_rev']} cycles/rev "
                     f"(share {harm['share']:.2f}); "
                     f"correlation with sgn(speed) {ev['velocity_sign']:+.2f}, acceleration {ev['acceleration']:+.2f}"
                     + (f"; spectrum peaks {', '.join(f'{f:.3g}' for f in ev['spectrum_peaks_hz'])} Hz"
                        if ev["spectrum_peaks_hz"] else ""))
    if "ambiguous_with" in r:
        lines.append(f"cannot be told apart from: {', '.join(r['ambiguous_with'])} (slews both ways would)")
    if "experiment" in r:
        e = r["experiment"]
        lines.append(f"fresh slew ({e['controller']}): final joint error {e['final_error_before']:.4g} -> "
                     f"{e['final_error_after']:.4g} rad, RMS tracking error {e['rms_error_before']:.4g} -> "
                     f"{e['rms_error_after']:.4g} rad")
    lines.append("ranking (held-out gain, noise units):")
    lines += [f"  {row['effect']:45s} {row['score']:12.4g}" + ("  significant" if row.get("significant") else "")
              for row in r["ranking"][:6]]
    lines += [f"wrote {r[k]}" for k in ("out", "report") if k in r]
    if "figures" in r:
        lines.append(f"wrote {len(r['figures'])} figures")
    return "\n".join(lines)
