"""`identify` time on a short record from another bench and on the long bench sweep (issue 11).

Goals: a 1024-sample record in under 2 s; the 30 s, 4 kHz bench sweep in under 5 s. Each time is the
median of repeated runs in this process, of the library call `flexsym.studies.identify.identify` with
method "auto" (which picks periodic, subspace or H1 and reports why). Baselines in the same run:
for the short record, the Welch H1 estimate of the same record (`estimate_frf`, what `identify`
ran before issue 11 up to its refusal); for the long sweep, the H1 path itself (`identify_modes`,
the modal fit included), so the ratio is what the method choice costs on top.

The short records are those of the tests (tests/foreign_arm.py: a lumped-chain arm, its own RK4):
a one-period sweep (subspace) and a four-period multisine (periodic).

    .venv/bin/python benchmarks/identify_speed.py [--repeat N]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import foreign_arm as fa  # noqa: E402

from flexsym.bench.plant import Bench  # noqa: E402
from flexsym.files.armfile import preset  # noqa: E402
from flexsym.studies.identify import identify, identify_modes  # noqa: E402
from flexsym.studies.identify.experiments import SweepDesign, as_record, run_profile, sweep_gains  # noqa: E402
from flexsym.studies.identify.frf import estimate_frf  # noqa: E402

GOAL_SHORT_S = 2.0
GOAL_LONG_S = 5.0


def median_time(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()
    arm = fa.random_arm(3)
    short = {"one-period sweep": fa.record(arm, "sweep", 1, seed=3),
             "4-period multisine": fa.record(arm, "multisine", 4, settle=30, seed=3)}
    print("simulating the 30 s bench sweep at 4 kHz (dma, 8 modes) ...", file=sys.stderr, flush=True)
    dma = preset("dma")
    design = SweepDesign()
    long = as_record(run_profile(Bench(dma), design.profile(dma), sweep_gains(design), seed=1))
    rows = []
    ok = True
    for label, rec in short.items():
        print(f"timing {label} ({args.repeat} runs) ...", file=sys.stderr, flush=True)
        method = identify(rec, "tip_acc", 3).method
        t = median_time(lambda rec=rec: identify(rec, "tip_acc", 3), args.repeat)
        base = median_time(lambda rec=rec: estimate_frf(rec, "tip_acc"), args.repeat)
        rows.append((f"{label}, {rec.n_samples} samples ({method})", t, "Welch H1 estimate", base, GOAL_SHORT_S))
        ok &= t < GOAL_SHORT_S
    print(f"timing the bench sweep ({args.repeat} runs) ...", file=sys.stderr, flush=True)
    fv = dma.friction.Fv
    method = identify(long, "theta_c", 3, fv=fv).method
    t = median_time(lambda: identify(long, "theta_c", 3, fv=fv), args.repeat)
    base = median_time(lambda: identify_modes(long, "theta_c", 3, fv=fv), args.repeat)
    rows.append((f"bench sweep, {long.n_samples} samples ({method})", t, "H1 path (identify_modes)", base,
                 GOAL_LONG_S))
    ok &= t < GOAL_LONG_S
    print(f"\n{'record':52s} {'identify':>10s} {'goal':>6s}   {'baseline':26s} {'time':>8s} {'ratio':>6s}")
    for label, t, base_label, base, goal in rows:
        print(f"{label:52s} {t:9.3f}s {goal:5.1f}s   {base_label:26s} {base:7.3f}s {t / base:6.2f}")
    print("\nall goals met" if ok else "\nGOAL MISSED")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
