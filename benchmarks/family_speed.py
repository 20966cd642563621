"""Cost of `PlanFamily.at(mp)` against an exact plan at the same payload (issue 21: under 1/100), in one run.

    .venv/bin/python benchmarks/family_speed.py [--runs R] [--calls N]

The family: the dma arm (n_e = 3, degree 19), 180 deg in 2.2 s, payloads 0 to 0.1 kg (`plan_family`, its default
degree). Exact: `make_plan(ModalModel(compute_modes(arm with Mp)), ...)`, the root search of the modes included
(every payload is new, so its remembered roots never hit). Both build the Plan only (no signal evaluated); then
both again with one `peak_torque` (20001 samples), which costs the same in each. Median over R runs of N random
payloads each (N for `at`, N / 10 for the exact plan, back to back), the ratio the median of the runs' own ratios
(a run on a loaded machine slows both). Writes benchmarks/results/family_speed.json.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from flexsym.files.armfile import preset
from flexsym.model.arm import Payload
from flexsym.model.modal import ModalModel
from flexsym.model.modes import compute_modes
from flexsym.planning.family import plan_family
from flexsym.planning.plan import make_plan

RESULTS = Path(__file__).resolve().parent / "results"
GOAL = 100.0


def exact(arm, mp: float):
    return make_plan(ModalModel(compute_modes(replace(arm, payload=Payload(mp, 0.0)))), 2.2, math.pi, 0.0, 19)


def per_call(fn, payloads) -> float:
    t0 = time.perf_counter()
    for mp in payloads:
        fn(float(mp))
    return (time.perf_counter() - t0) / len(payloads)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=9)
    ap.add_argument("--calls", type=int, default=200)
    args = ap.parse_args(argv)
    arm = preset("dma").with_modes(3)
    t0 = time.perf_counter()
    family = plan_family(arm, math.pi, 2.2, (0.0, 0.1), degree=19)
    build_s = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    rows = {"at": [], "exact": [], "at+peak": [], "exact+peak": []}
    few = max(args.calls // 10, 1)
    for _ in range(args.runs):
        mps = rng.uniform(0.0, 0.1, args.calls)  # fresh payloads each run: no cache of roots can serve the exact plan
        rows["at"].append(per_call(family.at, mps))
        rows["exact"].append(per_call(lambda m: exact(arm, m), mps[:few]))
        mps = rng.uniform(0.0, 0.1, few)
        rows["at+peak"].append(per_call(lambda m: family.at(m).peak_torque, mps))
        rows["exact+peak"].append(per_call(lambda m: exact(arm, m).peak_torque, mps))
    med = {k: float(np.median(v)) for k, v in rows.items()}
    ratio = float(np.median(np.array(rows["exact"]) / np.array(rows["at"])))
    ratio_peak = float(np.median(np.array(rows["exact+peak"]) / np.array(rows["at+peak"])))
    print(f"family_speed: dma n_e = 3, degree 19, 0 to 0.1 kg, Chebyshev degree {family.chebyshev_degree} "
          f"(built in {build_s:.2f} s)")
    print(f"  family.at(mp)           {med['at'] * 1e6:9.1f} us   (runs {min(rows['at']) * 1e6:.1f} .. "
          f"{max(rows['at']) * 1e6:.1f})")
    print(f"  exact plan              {med['exact'] * 1e6:9.1f} us")
    print(f"  ratio exact / at = {ratio:.0f}, median of the runs' ratios (goal >= {GOAL:g}: "
          f"{'met' if ratio >= GOAL else 'NOT met'})")
    print(f"  with one peak_torque each: at {med['at+peak'] * 1e6:.0f} us, exact {med['exact+peak'] * 1e6:.0f} us, "
          f"ratio {ratio_peak:.1f} (the 20001-sample evaluation is the same in both)")
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "family_speed.json").write_text(json.dumps(
        {"median_s": med, "ratio_exact_over_at": ratio, "ratio_with_peak_torque": ratio_peak, "goal": GOAL,
         "chebyshev_degree": family.chebyshev_degree, "build_s": build_s, "runs": args.runs, "calls": args.calls},
        indent=1) + "\n")
    return 0 if ratio >= GOAL else 1


if __name__ == "__main__":
    sys.exit(main())
