"""OCP solve time against the polynomial planner, for the paper's move (dma-identified, n_e = 3, 180 deg, 2.2 s).

Goals (issue 6): the OCP under 0.5 s at 1 kHz and under 2 s at the controller's 4 kHz; the polynomial planner
under 5 ms. Each time is the median of repeated runs in this process. "OCP" is the whole call (matrices, LP,
nominal motion on the grid), "solver" the part inside HiGHS (casadi's t_wall_total). The polynomial planner is
timed on the same job on the same grid: make_plan and tau_d (torque only), and make_plan and evaluate (torque
and the joint references a PD loop needs, which the OCP's time includes).

    .venv/bin/python benchmarks/ocp_speed.py [--repeat N]
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time

import numpy as np

from flexsym.files.armfile import preset
from flexsym.model.modal import ModalModel
from flexsym.model.modes import compute_modes
from flexsym.planning import ocp
from flexsym.planning.plan import make_plan

T, ANGLE = 2.2, math.pi
GOALS_S = {1000: 0.5, 4000: 2.0}
POLY_GOAL_S = 5e-3


def polynomial_times(model: ModalModel, rate_hz: float) -> tuple[float, float]:
    """(make_plan + tau_d, make_plan + evaluate) on the grid, s."""
    t = np.arange(round(T * rate_hz) + 1) / rate_hz
    start = time.perf_counter()
    make_plan(model, T, ANGLE, degree=19).tau_d(t)
    mid = time.perf_counter()
    make_plan(model, T, ANGLE, degree=19).evaluate(t)
    return mid - start, time.perf_counter() - mid


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()
    model = ModalModel(compute_modes(preset("dma-identified")))
    ocp.min_peak_torque(model, T, ANGLE, rate_hz=200)  # loads the HiGHS plugin once, outside the timings
    rows = []
    for rate in GOALS_S:
        for label, planner in (("bang-coast-bang", ocp.bang_coast_bang),
                               ("bang-bang (free samples)", ocp.min_peak_torque)):
            print(f"timing {label} at {rate} Hz ({args.repeat} runs) ...", file=sys.stderr, flush=True)
            runs = [planner(model, T, ANGLE, rate_hz=rate) for _ in range(args.repeat)]
            poly = [polynomial_times(model, rate) for _ in range(3 * args.repeat)]
            rows.append((label, rate, runs[0].peak, statistics.median(r.wall_s for r in runs),
                         statistics.median(r.solve_s for r in runs), statistics.median(p[0] for p in poly),
                         statistics.median(p[1] for p in poly)))
    peak19 = make_plan(model, T, ANGLE, degree=19).peak_torque
    print(f"\npaper's move: 180 deg in {T} s, n_e = 3 (dma-identified), degree-19 peak {peak19:.5f} N m; "
          f"median of {args.repeat} runs\n")
    print(f"{'planner':26s} {'rate':>6s} {'peak N m':>9s} {'OCP s':>7s} {'solver s':>9s} {'goal s':>7s} "
          f"{'poly tau ms':>12s} {'poly +refs ms':>14s} {'OCP/poly':>9s}")
    ocp_ok = poly_ok = True
    for label, rate, peak, wall, solver, tau_s, refs_s in rows:
        ocp_ok &= wall < GOALS_S[rate]
        poly_ok &= refs_s < POLY_GOAL_S
        print(f"{label:26s} {rate:6d} {peak:9.5f} {wall:7.3f} {solver:9.3f} {GOALS_S[rate]:7.1f} "
              f"{1e3 * tau_s:12.2f} {1e3 * refs_s:14.2f} {wall / refs_s:9.0f}")
    print(f"\nOCP goals (< 0.5 s at 1 kHz, < 2 s at 4 kHz): {'met' if ocp_ok else 'NOT met'}; "
          f"polynomial planner < {1e3 * POLY_GOAL_S:g} ms with references: {'met' if poly_ok else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
