"""Wall time of `flexsym.studies.diagnose.diagnose` on three slews (issue 12): three PD slews of the dma arm on the
bench
with a 6 % stiffer beam (the arm file says otherwise), 12 channels (t, tau, theta_c, theta_t, tip_acc, 7
curvatures), 28 000 samples in all, the whole catalogue, no fresh experiment.

    .venv/bin/python benchmarks/diagnose_speed.py [--runs R]

Baseline, in the same process: one prediction of the records by the declared arm (`Problem` set up: the
schedule, the windows, the noise floor, one pass of the predictor), which every diagnosis starts with, with
BLAS on one thread as in the diagnosis; the ratio says how many such passes the diagnosis costs. Median of R
runs, wall and CPU time of this process (the machine may be shared: CPU time is what the diagnosis itself used).
Goal: the diagnosis under 10 s on 2 cores.

A second case, a record the project did not make: three slews of the second bench (tests/bench2.py, its own FE
link, integrator and stick-slip) with a 10 g payload and a 1 ms input delay, which the diagnosis must find as a
pair (its search runs twice there: the channels' timing fitted at the declared arm takes up part of the delay).
Writes benchmarks/results/diagnose_speed.json.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import time
from pathlib import Path

from threadpoolctl import threadpool_limits

from flexsym.bench.effects import parse_effect
from flexsym.bench.experiment import simulated_record
from flexsym.bench.laws import Move
from flexsym.files.armfile import preset
from flexsym.studies.diagnose import diagnose
from flexsym.studies.diagnose.fit import prepare
from flexsym.studies.diagnose.predict import Predictor

ARM = preset("dma")
MOVES = (Move(theta_i=0.0, theta_f=math.pi, T=2.2), Move(theta_i=math.pi, theta_f=math.pi / 3, T=1.8),
         Move(theta_i=math.pi / 3, theta_f=-math.pi / 3, T=1.5))
OUT = Path(__file__).parent / "results" / "diagnose_speed.json"


def _timed(fn) -> tuple[float, float, object]:
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return time.perf_counter() - t0, time.process_time() - c0, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    args = ap.parse_args()
    stiff = (parse_effect("beam_stiffness:factor=1.06"),)
    records = [simulated_record(ARM, m, stiff, seed=i, window=0.5) for i, m in enumerate(MOVES)]
    samples = sum(r.n_samples for r in records)
    channels = len(records[0].columns)
    base, base_cpu, full, full_cpu, answer = [], [], [], [], None
    for _ in range(args.runs):
        with threadpool_limits(limits=1, user_api="blas"):  # as diagnose runs it
            wall, cpu, _ = _timed(lambda: prepare(records, Predictor(ARM)))
        base.append(wall)
        base_cpu.append(cpu)
        wall, cpu, answer = _timed(lambda: diagnose(records, ARM, experiment=False))
        full.append(wall)
        full_cpu.append(cpu)
    second = _second_bench(args.runs)
    b, f = statistics.median(base), statistics.median(full)
    bc, fc = statistics.median(base_cpu), statistics.median(full_cpu)
    factor = answer.settings[0].values["factor"] if answer.settings else math.nan
    print(f"{len(records)} slews, {samples} samples, {channels} channels; answer {answer.effect} (factor {factor:.5f})")
    print(f"diagnose: {f:.2f} s wall, {fc:.2f} s CPU (median of {args.runs}; goal < 10 s)")
    print(f"baseline, one prediction pass: {b:.3f} s wall, {bc:.3f} s CPU; ratio {f / b:.1f}x wall, {fc / bc:.1f}x CPU")
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps({
        "records": len(records), "samples": samples, "channels": channels, "cores": os.cpu_count(),
        "answer": answer.effect, "factor": factor, "runs": args.runs,
        "diagnose_wall_s": full, "diagnose_cpu_s": full_cpu, "prediction_pass_wall_s": base,
        "prediction_pass_cpu_s": base_cpu, "median_diagnose_wall_s": f, "median_diagnose_cpu_s": fc,
        "median_prediction_pass_wall_s": b, "ratio_wall": f / b, "ratio_cpu": fc / bc,
        "second_bench": second, "load_average_1min_at_end": os.getloadavg()[0],
    }, indent=1) + "\n")


def _second_bench(runs: int) -> dict:
    """The second case of the module docstring: wall and CPU times of `runs` diagnoses, and the answer."""
    sys.path.insert(0, str(Path(__file__).parents[1] / "tests"))
    from bench2 import Truth, record  # the second bench lives with the tests it serves

    truth = Truth({"tip_payload": {"Mp": 0.01}, "input_delay": {"delay": 0.001}})
    moves = (Move(theta_i=0.0, theta_f=math.pi, T=2.2), Move(theta_i=math.pi, theta_f=math.pi / 3, T=1.8),
             Move(theta_i=math.pi / 3, theta_f=math.pi, T=2.2))
    records = [record(ARM, m, truth, seed=i) for i, m in enumerate(moves)]
    wall, cpu, answer = [], [], None
    for _ in range(runs):
        w, c, answer = _timed(lambda: diagnose(records, ARM, experiment=False))
        wall.append(w)
        cpu.append(c)
    found = {s.name: dict(s.values) for s in answer.settings}
    median = statistics.median(wall)
    print(f"second bench, {len(records)} slews, payload 10 g + delay 1 ms: {answer.effect} {found}; "
          f"{median:.2f} s wall, {statistics.median(cpu):.2f} s CPU (median of {runs}; goal < 10 s)")
    return {"records": len(records), "samples": sum(r.n_samples for r in records), "answer": answer.effect,
            "parameters": found, "diagnose_wall_s": wall, "diagnose_cpu_s": cpu, "median_diagnose_wall_s": median,
            "median_diagnose_cpu_s": statistics.median(cpu)}


if __name__ == "__main__":
    main()
