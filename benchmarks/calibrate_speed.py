"""Wall time of the whole calibration of three moves (issue 22): `flexsym.studies.calibrate.calibrate` on three PD
slews of the dma arm run on a bench whose beam is 10 % stiffer than the arm file says (1 s of rest after each),
every planner of the law table certified for 90 deg over the box with a payload range of 0-0.02 kg.

    .venv/bin/python benchmarks/calibrate_speed.py [--runs R]

Baseline, in the same process: the diagnosis of the same records alone (`diagnose.diagnose`, no fresh experiment),
the first stage of every calibration; the ratio says how much the identification, the certification on the Dask
engine, the check and the recommendation add to it. Median of R runs: wall time, and the CPU time of this
process and of the worker processes of Dask's local pool (`resource.getrusage` of the children, which the pool
waits for when a computation ends): on a shared machine the wall time grows with the load, the CPU time does not,
and CPU / cores is what the wall time would be on idle cores if the work spread perfectly (the load average at the
end is written too). Goal: the calibration under 2 minutes on 2 cores.
Writes benchmarks/results/calibrate_speed.json and the figures of the manual page docs/calibration.md:
benchmarks/results/calibration.png (worst case against T per planner) and benchmarks/results/calibration_map.png
(the recommended plan's robustness map).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import statistics
import time
from pathlib import Path

from flexsym.bench.effects import parse_effect
from flexsym.bench.experiment import simulated_record
from flexsym.bench.laws import Move
from flexsym.files.armfile import preset
from flexsym.plots.calibrate import search_figure
from flexsym.plots.robustness import map_figure
from flexsym.studies.calibrate import calibrate
from flexsym.studies.diagnose import diagnose

ARM = preset("dma")
MOVES = (Move(theta_i=0.0, theta_f=math.pi, T=2.2), Move(theta_i=math.pi, theta_f=math.pi / 3, T=1.8),
         Move(theta_i=math.pi / 3, theta_f=-math.pi / 3, T=1.5))
ANGLE_DEG = 90.0
PAYLOAD = (0.0, 0.02)
RESULTS = Path(__file__).parent / "results"


def _cpu() -> float:
    """CPU seconds of this process and of its children that have ended (Dask's local pool's workers)."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    stiff = (parse_effect("beam_stiffness:factor=1.1"),)
    records = [simulated_record(ARM, m, stiff, seed=i, window=1.0) for i, m in enumerate(MOVES)]
    base, full, cpu, cal = [], [], [], None
    for _ in range(args.runs):
        t0 = time.perf_counter()
        diagnose(records, ARM, experiment=False)
        base.append(time.perf_counter() - t0)
        t0, c0 = time.perf_counter(), _cpu()
        cal = calibrate(records, ARM, math.radians(ANGLE_DEG), payload_range=PAYLOAD,
                        progress=lambda line: print(line, flush=True))
        full.append(time.perf_counter() - t0)
        cpu.append(_cpu() - c0)
    b, f, c = statistics.median(base), statistics.median(full), statistics.median(cpu)
    r = cal.as_dict()
    print(f"{len(records)} slews; calibrated EI x {r['calibrated_arm']['EI_over_declared']:.5f} (truth 1.1); "
          f"recommended {r['planner']} at T = {r['T']} s, worst case {r['worst_case_residual']} rad, checked "
          f"{r['check_worst_case_residual']} rad")
    print(f"calibrate: {f:.1f} s wall (median of {args.runs}; goal < 120 s on 2 cores)")
    print(f"CPU time, this process and the pool's workers: {c:.1f} s, {c / (os.cpu_count() or 1):.1f} s per core")
    print(f"baseline, the diagnosis alone: {b:.2f} s wall; ratio {f / b:.1f}x")
    RESULTS.mkdir(parents=True, exist_ok=True)
    search_figure(cal, RESULTS / "calibration.png")
    if cal.robustness_map is not None:
        map_figure(cal.robustness_map, RESULTS / "calibration_map.png")
    (RESULTS / "calibrate_speed.json").write_text(json.dumps({
        "records": len(records), "angle_deg": ANGLE_DEG, "payload_range_kg": list(PAYLOAD), "cores": os.cpu_count(),
        "runs": args.runs, "calibrate_wall_s": full, "diagnose_wall_s": base, "median_calibrate_wall_s": f,
        "median_diagnose_wall_s": b, "ratio": f / b, "calibrate_cpu_s": cpu, "median_calibrate_cpu_s": c,
        "stages_s_last_run": r["stages_s"],
        "EI_over_declared": r["calibrated_arm"]["EI_over_declared"], "planner": r["planner"], "T": r["T"],
        "worst_case_residual": r["worst_case_residual"], "check_worst_case_residual": r["check_worst_case_residual"],
        "runner_up": r["runner_up"], "why_not": r["why_not"],
        "load_average_1min_at_end": os.getloadavg()[0],
    }, indent=1) + "\n")


if __name__ == "__main__":
    main()
