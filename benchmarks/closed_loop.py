"""Wall time of 10 s of the 4 kHz closed loop (issue 3): 8-mode plant, stick-slip friction, encoder, noise,
ff+fc+pd on the paper's plan (dma, 180 deg in 2.2 s, degree 19), against a plain per-tick Python loop.

    .venv/bin/python benchmarks/closed_loop.py [--seconds S] [--runs R] [--baseline-runs B]

flexsym: `flexsym.bench.plant.simulate` with `make_controller("ff+fc+pd", ...)`; the bench's matrices and the
controller's reference grid are built before the clock starts (they are per bench / per plan, not per run).
Baseline, in the same process: the same exact ZOH matrices (no expm per tick either), but the obvious loop:
x = Ad @ x + Bd * u with numpy per tick, the law evaluated per tick (PlanLaw.__call__, i.e. Plan.evaluate
on one sample), the outputs (theta_c, theta_t, tip acceleration, 7 curvatures) as matrix-vector products per
tick, friction as Fs sign(v) + Fv v of the current velocity (no stick detection). Median of R (B) runs.
Goal: flexsym under 1 s for 10 s of loop.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np

from flexsym.bench.controllers import LawController
from flexsym.bench.experiment import paper_plan
from flexsym.bench.laws import make_controller
from flexsym.bench.plant import Bench, simulate
from flexsym.files.armfile import preset


def fast(bench: Bench, controller: LawController, seconds: float) -> float:
    t0 = time.perf_counter()
    simulate(bench, controller, seconds)
    return time.perf_counter() - t0


def baseline(bench: Bench, controller: LawController, seconds: float) -> float:
    """The plain per-tick loop (module docstring)."""
    model, st = bench.model, bench.stepper
    Ad, Bd = model.zoh(1 / bench.sample_rate_hz)
    Cc, _ = model.output("theta_c")
    Ct, _ = model.output("theta_t")
    Cv, Cta = model.velocity(Cc), model.velocity(model.velocity(Ct))
    rows = np.vstack([Cc, Ct, Cta, model.curvature(np.array(bench.kappa_positions_m))])
    fr, q, law = bench.arm.friction, bench.resolution, controller.law
    fs = bench.sample_rate_hz
    K = int(round(seconds * fs))
    x = np.zeros(st.N)
    out = np.empty((K, rows.shape[0]))
    v_est, prev = 0.0, 0.0
    a = math.exp(-2 * math.pi * controller.velocity_cutoff_hz / fs)
    t0 = time.perf_counter()
    for k in range(K):
        y = rows @ x
        out[k] = y
        meas = q * math.floor(y[0] / q + 0.5)
        v_est = a * v_est + (1 - a) * (meas - prev) * fs if k else 0.0
        prev = meas
        u = law(k / fs, meas, v_est)
        v = float(Cv @ x)
        u -= fr.Fs * np.sign(v) + fr.Fv * v
        x = Ad @ x + Bd * u
    return time.perf_counter() - t0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--runs", type=int, default=5)
    p.add_argument("--baseline-runs", type=int, default=3)
    args = p.parse_args()
    arm = preset("dma")
    plan = paper_plan(arm)
    bench = Bench(arm)
    controller = make_controller("ff+fc+pd", plan, arm)
    simulate(bench, controller, 0.01)  # builds the bench matrices and the reference grid
    print(f"closed loop, {args.seconds:g} s at {bench.sample_rate_hz:g} Hz, {bench.modes}-mode plant "
          f"({2 * bench.modes + 2} states), ff+fc+pd", flush=True)
    t_fast = statistics.median(fast(bench, controller, args.seconds) for _ in range(args.runs))
    print(f"  flexsym.bench.plant.simulate     {t_fast:7.3f} s  (median of {args.runs}; goal < 1 s)", flush=True)
    t_base = statistics.median(baseline(bench, controller, args.seconds) for _ in range(args.baseline_runs))
    print(f"  plain per-tick Python loop {t_base:7.3f} s  (median of {args.baseline_runs})")
    print(f"  ratio {t_base / t_fast:.1f}x; {1e6 * t_fast / (args.seconds * bench.sample_rate_hz):.1f} us per tick")


if __name__ == "__main__":
    main()
