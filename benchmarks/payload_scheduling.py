"""Closed-loop check of payload scheduling (issue 21): over a payload range, the scheduled evaluator against one
plan for the mean payload and against the robust plan for the mean payload, on the bench.

    .venv/bin/python benchmarks/payload_scheduling.py [--range 0:0.1] [--time 1.2] [--angle 180] [--points 11]

For each tip payload Mp of the grid the bench is the dma arm carrying Mp (8 modes, stick-slip friction, encoder,
noise, saturation: `flexsym.bench.plant.Bench`), every law is eqs. (11)-(13) with the same joint PD and friction
compensation, and each runs T + 1 s:
  - scheduled: the family's plan at the true Mp (`flexsym.planning.family`, n_e = 3, degree 19); at every payload the
    same run with the compiled C of `flexsym codegen --payload-range` in the loop is compared with it;
  - mean payload: the plan for the middle of the range (`ff+fc+pd`);
  - robust: the robust plan of `flexsym.planning.robust` for the middle of the range (`polynomial_robust`).
Reported per law: the worst (over the range) residual tip deflection after T (true state) and the worst peak
torque; per payload in the JSON. Writes benchmarks/results/payload_scheduling_<range>.{json,md,png}.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from flexsym.bench.controllers import LawController
from flexsym.bench.experiment import experiment
from flexsym.bench.laws import make_controller
from flexsym.bench.plant import Bench, simulate
from flexsym.codegen import build, generate, load, scheduled_spec
from flexsym.files.armfile import preset
from flexsym.model.arm import Payload
from flexsym.planning.family import parse_payload_range
from flexsym.plots.family import scheduling_figure

RESULTS = Path(__file__).resolve().parent / "results"
DEGREE = 19
LAWS = ("scheduled", "mean payload", "robust (mean payload)")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--range", default="0:0.1", help="payload range LO:HI, kg (default 0:0.1)")
    ap.add_argument("--time", type=float, default=1.2, help="T, s (default 1.2)")
    ap.add_argument("--angle", type=float, default=180.0, help="slew, deg (default 180)")
    ap.add_argument("--points", type=int, default=11, help="payloads of the grid (default 11)")
    args = ap.parse_args(argv)
    lo, hi = parse_payload_range(args.range, "--range")
    arm = preset("dma").with_modes(3)
    theta_f = math.radians(args.angle)
    t0 = time.perf_counter()
    spec = scheduled_spec(arm, (lo, hi), DEGREE, motion=(0.0, theta_f, args.time))
    family = spec.family
    print(f"payload_scheduling: family over [{lo:g}, {hi:g}] kg, Chebyshev degree {family.chebyshev_degree}, "
          f"bound {max(family.bound.values()):.1e} ({time.perf_counter() - t0:.1f} s); compiling the evaluator",
          flush=True)
    mean_arm = replace(arm, payload=family.payload_at(family.mean))
    with tempfile.TemporaryDirectory() as tmp:
        generate(spec, Path(tmp, "gen"), (0.0, theta_f, args.time))
        compiled = load(build(Path(tmp, "gen")))
        plan_mean = family.at(family.mean)
        fixed = {"mean payload": make_controller("ff+fc+pd", plan_mean, mean_arm),
                 "robust (mean payload)": make_controller("polynomial_robust", plan_mean, mean_arm)}
        rows = []
        for mp in np.linspace(lo, hi, args.points):
            true_arm = replace(arm, payload=Payload(float(mp), arm.payload.Jp))
            bench = Bench(true_arm)
            plan = family.at(float(mp))
            scheduled = make_controller("ff+fc+pd", plan, true_arm)
            row = {"Mp": float(mp), "first_mode_hz": float(bench.model.modes.frequencies_hz[0])}
            for name, ctl in (("scheduled", scheduled), *fixed.items()):
                s = experiment(bench, ctl, theta_i=0.0, seed=0)
                row[name] = {"residual_tip_deflection_true": s.outcome.true_residual_tip_deflection_peak,
                             "residual_tip_deflection_measured": s.metrics.residual_tip_deflection_peak,
                             "peak_torque": s.metrics.peak_torque}
                if name == "scheduled":
                    c_law = LawController(compiled.law(plan), true_arm.sensors.sample_rate_hz, name="scheduled (C)")
                    c_run = simulate(bench, c_law, s.run.t[-1] + 1 / true_arm.sensors.sample_rate_hz, seed=0)
                    row["scheduled_c_vs_python_theta_c_true"] = float(np.max(np.abs(
                        c_run.theta_c_true - s.run.theta_c_true)))
            rows.append(row)
            print(f"  Mp = {mp:.4f} kg (f1 {row['first_mode_hz']:.3f} Hz): residual "
                  + ", ".join(f"{n} {row[n]['residual_tip_deflection_true'] * 1e3:.3f}" for n in LAWS) + " mrad",
                  flush=True)
    c_gap = max(r["scheduled_c_vs_python_theta_c_true"] for r in rows)
    worst = {n: {"residual_tip_deflection_true": max(r[n]["residual_tip_deflection_true"] for r in rows),
                 "peak_torque": max(r[n]["peak_torque"] for r in rows)} for n in LAWS}
    tag = f"{lo:g}-{hi:g}kg_T{args.time:g}"
    out = {"range": [lo, hi], "T": args.time, "angle_deg": args.angle, "degree": DEGREE, "modes": 3,
           "chebyshev_degree": family.chebyshev_degree, "bound": family.bound, "worst": worst,
           "scheduled_c_vs_python_theta_c_true": c_gap, "payloads": rows,
           "command": f"python benchmarks/payload_scheduling.py --range {args.range} --time {args.time:g} "
                      f"--angle {args.angle:g} --points {args.points}"}
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"payload_scheduling_{tag}.json").write_text(json.dumps(out, indent=1) + "\n")
    lines = [f"Closed loop over Mp in [{lo:g}, {hi:g}] kg, {args.angle:g} deg in {args.time:g} s, dma bench "
             f"(`{out['command']}`)", "",
             "| law | worst residual tip deflection (true), mrad | worst peak torque, N m |", "|---|---|---|"]
    lines += [f"| {n} | {worst[n]['residual_tip_deflection_true'] * 1e3:.3f} | {worst[n]['peak_torque']:.3f} |"
              for n in LAWS]
    (RESULTS / f"payload_scheduling_{tag}.md").write_text("\n".join(lines) + "\n")
    mps = np.array([r["Mp"] for r in rows])
    scheduling_figure(mps, {n: np.array([r[n]["residual_tip_deflection_true"] for r in rows]) for n in LAWS},
                      {n: np.array([r[n]["peak_torque"] for r in rows]) for n in LAWS},
                      np.array([r["first_mode_hz"] for r in rows]), RESULTS / f"payload_scheduling_{tag}.png",
                      f"{args.angle:g} deg in {args.time:g} s on the dma bench, payload {lo:g} to {hi:g} kg")
    print("\n".join(lines[2:]))
    print(f"  the compiled C in the loop: joint angle within {c_gap:.1e} rad of the Python scheduled runs")
    print(f"  wrote {RESULTS}/payload_scheduling_{tag}.{{json,md,png}}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
