"""`flexsym experiment sweep|friction`, `flexsym identify`, `flexsym identify-friction` (paper, Sect. 4).

The usual chain: `experiment friction` -> `identify-friction --out arm.toml` -> `experiment sweep` ->
`identify --arm arm.toml --out identified.toml` (the base arm's Fv enters the theta_c model) ->
`plan --arm identified.toml`. Progress lines go to stderr, the result to stdout.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from flexsym.bench.effects import parse_effect
from flexsym.bench.plant import Run
from flexsym.cli.common import CliError, add_arm_options, add_json, arm_from_args, check_run_size, finite
from flexsym.cli.plan import write_csv
from flexsym.cli.simulate import add_bench_options, bench_from_args
from flexsym.files.armfile import save_arm
from flexsym.files.record import read_record
from flexsym.model.arm import Arm, check_mode_count
from flexsym.studies.identify import METHODS, identified_arm, identify, identify_friction, with_friction
from flexsym.studies.identify.experiments import (
    LADDER_GAINS,
    FrictionLadder,
    LoopGains,
    Profile,
    SweepDesign,
    run_profile,
    sweep_gains,
)

PLOT_FORMATS = (".png", ".pdf", ".svg")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("experiment", help="identification experiments on the simulated bench")
    exp = p.add_subparsers(dest="experiment_command", required=True, parser_class=type(p))

    s = exp.add_parser("sweep", help="constant-amplitude linear frequency sweep (for the FRF and modal fit)",
                       description="A linear sweep on a constant mean joint speed (Coulomb friction then never "
                                   "switches), simulated on the bench. --torque-only writes the feedforward t,tau "
                                   "instead, to play on a real arm: open loop its viscous friction holds the mean "
                                   "speed, better a speed loop around it.")
    _bench_options(s)
    s.add_argument("--f0", type=float, default=1.0, help="start frequency, Hz (default 1)")
    s.add_argument("--f1", type=float, default=120.0, help="stop frequency, Hz (default 120)")
    s.add_argument("--duration", type=float, default=30.0, help="sweep duration, s (default 30)")
    s.add_argument("--amplitude", type=float, default=0.15, help="torque amplitude, N m (default 0.15)")
    s.add_argument("--bias-speed", type=float, default=5.0,
                   help="mean joint speed under the sweep, rad/s, so that Coulomb friction never switches "
                        "(default 5; 0 holds the arm near its start with a weak PD instead)")
    s.set_defaults(handler=sweep_cmd)

    f = exp.add_parser("friction", help="constant-speed runs in both directions (for the friction regression)")
    _bench_options(f)
    f.add_argument("--speeds", default="0.5,1,2,3,4,6", help="joint speeds, rad/s, comma separated; each is run "
                   "in both directions (default 0.5,1,2,3,4,6)")
    f.add_argument("--dwell", type=float, default=3.0, help="time at each speed, s (default 3)")
    f.set_defaults(handler=friction_cmd)

    i = sub.add_parser("identify", help="modes from a record: H1, periodic FRF or subspace; modal fit; arm file",
                       description="--method auto (default) takes the periodic FRF when the torque is periodic, "
                                   "Welch H1 when the record is long enough to average, the subspace method "
                                   "otherwise; the result says which ran and why the others did not. The base arm "
                                   "(--arm/--preset, default dma) keeps its physical data; its [friction] Fv enters "
                                   "the H1 theta_c model (run identify-friction first).")
    i.add_argument("record", help="flexsym-record/1 file (needs t, tau and the output column)")
    i.add_argument("--output", default="theta_c",
                   help="theta_c (default), tip_acc, theta_t, kappa_K or any column with --output-order")
    i.add_argument("--output-order", type=int, choices=(0, 2), metavar="0|2",
                   help="0 position-like, 2 acceleration-like (needed for a column flexsym does not know)")
    i.add_argument("--method", default="auto", choices=METHODS, help="auto (default), h1, periodic or subspace")
    i.add_argument("--period", metavar="N|Ts",
                   help="period of the excitation, samples (256) or seconds (2.56s); default: detected")
    i.add_argument("--modes", type=int, metavar="N", help="modes to identify (default: the base arm's count)")
    add_arm_options(i, modes=False)
    i.add_argument("--band", type=float, nargs=2, metavar=("LOW", "HIGH"),
                   help="frequency band, Hz (default: the sweep's f0 f1 from the record, else all it resolves)")
    i.add_argument("--out", metavar="TOML", help="write the identified arm file (the base arm with these modes)")
    i.add_argument("--plot", metavar="PNG", help="write the Fig. 3 style FRF figure")
    add_json(i)
    i.set_defaults(handler=identify_cmd)

    r = sub.add_parser("identify-friction", help="Fs, Fv by regression over the constant-speed runs of a record")
    r.add_argument("record", help="flexsym-record/1 file (needs t, tau, theta_c)")
    add_arm_options(r, modes=False)
    r.add_argument("--out", metavar="TOML", help="write the base arm with the identified [friction]")
    r.add_argument("--plot", metavar="PNG", help="write the torque-speed figure")
    add_json(r)
    r.set_defaults(handler=identify_friction_cmd)


def _bench_options(p: argparse.ArgumentParser) -> None:
    add_arm_options(p, modes=False)
    add_bench_options(p)
    p.add_argument("--effect", action="append", default=[], metavar="NAME:k=v,...",
                   help="extra physical effect on the bench (flexsym.bench.effects), repeatable")
    p.add_argument("--out", required=True, metavar="CSV", help="record to write (flexsym-record/1)")
    p.add_argument("--torque-only", action="store_true",
                   help="write only the feedforward torque profile t,tau (to play on a real arm) and do not simulate")
    add_json(p)


def _progress(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def _plot_path(path: str | None) -> None:
    if path and Path(path).suffix.lower() not in PLOT_FORMATS:
        raise CliError(f"--plot: '{path}' must end in {', '.join(PLOT_FORMATS)}")


def _experiment(args: argparse.Namespace, arm: Arm, profile: Profile, gains: LoopGains,
                what: str) -> tuple[dict, Run | None]:
    """Simulate a profile and write the record, or with --torque-only write its feedforward t,tau.

    Returns the JSON result and the simulated run (None for --torque-only)."""
    duration = len(profile.t) / arm.sensors.sample_rate_hz
    if args.torque_only:
        write_csv(args.out, ["t", "tau"], np.column_stack([profile.t, profile.tau_ff]))
        return {"out": args.out, "columns": ["t", "tau"], "duration": duration, "samples": len(profile.t),
                "peak_torque": float(np.max(np.abs(profile.tau_ff)))}, None
    bench = bench_from_args(args, arm, tuple(parse_effect(e) for e in args.effect))
    _progress(f"flexsym experiment {what}: simulating {duration:.1f} s at {bench.sample_rate_hz:g} Hz "
              f"({bench.modes}-mode plant, friction, encoder, noise seed {args.seed}) ...")
    run = run_profile(bench, profile, gains, args.seed)
    run.write(args.out, profile.description)
    return {"out": args.out, "duration": duration, "samples": len(run.t),
            "peak_torque": float(np.max(np.abs(run.tau))),
            "saturated": bool(np.any(np.abs(run.tau) >= bench.saturation)),
            "joint_travel": float(run.theta_c[-1] - run.theta_c[0])}, run


def sweep_cmd(args: argparse.Namespace) -> dict:
    for flag in ("f0", "f1", "duration", "amplitude", "bias_speed"):
        finite(f"--{flag.replace('_', '-')}", getattr(args, flag))
    design = SweepDesign(args.f0, args.f1, args.duration, args.amplitude, args.bias_speed)
    arm = arm_from_args(args)
    check_run_size("--duration", design.lead_in + design.duration + design.run_out, arm.sensors.sample_rate_hz,
                   states=2 * max(args.modes_plant, 1) + 2)
    profile = design.profile(arm)
    result, run = _experiment(args, arm, profile, sweep_gains(design), "sweep")
    if run is not None:
        model = run.bench.model
        v = run.x @ model.velocity(model.output("theta_c")[0])
        start = profile.design["start"]
        inside = (run.t >= start) & (run.t <= start + design.duration)
        result["joint_speed_min"] = float(v[inside].min())
        result["joint_speed_max"] = float(v[inside].max())
        if design.bias_speed > 0 and result["joint_speed_min"] <= 0:
            _progress(f"warning: the joint reversed during the sweep (min speed {result['joint_speed_min']:.3f} "
                      "rad/s), so Coulomb friction switched there: raise --bias-speed or lower --amplitude")
    return result


def friction_cmd(args: argparse.Namespace) -> dict:
    try:
        speeds = tuple(float(x) for x in args.speeds.split(","))
    except ValueError:
        raise CliError(f"--speeds: '{args.speeds}' is not a comma-separated list of numbers") from None
    finite("--dwell", args.dwell, positive=True)
    ladder = FrictionLadder(speeds, args.dwell)
    arm = arm_from_args(args)
    # at least the dwells, and the ramps that keep J dv/dt under half the torque limit (FrictionLadder.ramp)
    levels = ladder.levels()
    ramps = np.abs(np.diff(np.concatenate([[0.0], levels, [0.0]]))) * arm.J / (0.5 * arm.actuator.torque_max)
    check_run_size("--speeds" if ramps.sum() > args.dwell * len(levels) else "--dwell",
                   args.dwell * (len(levels) + 1) + float(ramps.sum()), arm.sensors.sample_rate_hz,
                   states=2 * max(args.modes_plant, 1) + 2)
    profile = ladder.torque_ladder(arm) if args.torque_only else ladder.profile(arm)
    return _experiment(args, arm, profile, LADDER_GAINS, "friction")[0]


def _period(text: str | None, sample_rate_hz: float) -> int | None:
    """--period as samples: an integer, or seconds with an 's' that make a whole number of samples."""
    if text is None:
        return None
    try:
        value = float(text[:-1]) * sample_rate_hz if text.endswith("s") else float(text)
    except ValueError:
        raise CliError(f"--period: '{text}' is neither a number of samples nor seconds like 2.56s") from None
    if not np.isfinite(value) or value <= 0 or abs(value - round(value)) > 1e-6 * max(value, 1.0):
        raise CliError(f"--period: '{text}' is not a positive whole number of samples at {sample_rate_hz:g} Hz")
    return int(round(value))


def identify_cmd(args: argparse.Namespace) -> dict:
    _plot_path(args.plot)
    base = arm_from_args(args)
    n = base.modes.count if args.modes is None else check_mode_count(args.modes, "--modes")
    band = None
    if args.band:
        band = (finite("--band", args.band[0], positive=True), finite("--band", args.band[1], positive=True))
        if band[1] <= band[0]:
            raise CliError(f"--band: HIGH ({band[1]:g}) must be above LOW ({band[0]:g})")
    record = read_record(args.record)
    fv = base.friction.Fv if args.output == "theta_c" else 0.0
    # the data-quality bounds of an arm file only when one was named: the default preset need not be the arm that
    # made the record, whose modes are what is being identified
    named = base if args.arm or args.preset else None
    result = identify(record, args.output, n, method=args.method, output_order=args.output_order,
                      period=_period(args.period, record.sample_rate_hz), band=band, fv=fv, arm=named,
                      progress=_progress)
    out = result.as_dict()
    if args.out:
        save_arm(identified_arm(base, result), args.out)
    if args.plot:
        from flexsym.plots.identify import identification_figure

        identification_figure(result, args.plot)
    if not args.json:  # the JSON keys are fixed; the readable report adds detail
        out.update({"modes_fitted": len(result.model.frequencies_hz) if result.model else result.modal_fit.n_fitted,
                    "written": [p for p in (args.out, args.plot) if p]})
        if result.modal_fit is not None:
            fit = result.modal_fit
            out.update({"frequencies_std_hz": fit.frequencies_std, "damping_std": fit.damping_std,
                        "dphi0_std": fit.dphi0_std, "J_std": fit.J_std, "Fv_in_model": fit.Fv,
                        "averages": fit.frf.averages, "resolution_hz": fit.frf.resolution_hz})
    return out


def identify_friction_cmd(args: argparse.Namespace) -> dict:
    _plot_path(args.plot)
    base = arm_from_args(args)
    fit = identify_friction(read_record(args.record), arm=base if args.arm or args.preset else None)
    for line in fit.data_quality.warnings():
        _progress(line)
    result = {"Fs": fit.Fs, "Fv": fit.Fv, "Fs_ci": list(fit.Fs_ci), "Fv_ci": list(fit.Fv_ci),
              "data_quality": fit.data_quality.as_dict()}
    if args.out:
        save_arm(with_friction(base, fit), args.out)
    if args.plot:
        from flexsym.plots.identify import friction_figure

        friction_figure(fit, args.plot)
    if not args.json:
        result.update({"runs": len(fit.runs), "residual_rms": fit.rms, "J_settling_term": fit.J,
                       "positive": {"F0": float(fit.positive.coef[0]), "Fv": float(fit.positive.coef[1])},
                       "negative": {"F0": float(fit.negative.coef[0]), "Fv": float(fit.negative.coef[1])},
                       "written": [p for p in (args.out, args.plot) if p]})
    return result

