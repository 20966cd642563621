"""Closed-loop runs per second of a robustness map (issue 14): batched bench on Dask against one run at a time.

    .venv/bin/python benchmarks/robustness_speed.py [--freq 41] [--payload 21] [--repeat 3] [--single 12]

Runs of 3.2 s (dma, 180 deg in T = 2.2 s, residual window 1 s), 8-mode plant with stick-slip friction, encoder
and noise, planners polynomial and zvd, plant variants frequency factor 0.8..1.2 x added tip payload 0..0.09 kg.

* batched: `flexsym.studies.robustness.robustness` on Dask's local process pool (one worker per core), wall clock from
the
  call to the Dataset, planning and the plant variants' modes and matrices included; median of --repeat maps;
* one at a time, in the same process, one core: for each variant the bench built (modes, ZOH matrices) and the
  run (`experiment.experiment`: `flexsym.bench.plant.simulate` and the metrics), and the same with the bench built
  before the clock (the simulation alone); median rate over --single variants.

BLAS is on one thread in both (the maps' tasks set it themselves; the one-at-a-time runs here), so that the
baseline is not slowed by BLAS threads spinning for 20 x 20 matrices. The CPU time of each map (this process and
Dask's worker processes) and the load average (`os.getloadavg`, as `uptime` prints it; the map's own two workers
count in it) are printed beside it: on a machine shared with other jobs the wall clock measures the share of the
cores the map got, and cores x runs / CPU time is the rate on cores of its own. The first map runs in a fresh
process: it includes loading the compiled tick loop from numba's cache (`flexsym.bench.kernel.compiled_ticks`); what
compiling it costs the first time (an empty cache) and loading it after are measured apart, in fresh processes.
Goal: >= 150 runs/s wall clock on 2 cores including planning. Writes benchmarks/results/robustness_speed.json.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from flexsym.bench.experiment import experiment
from flexsym.bench.laws import Move, PlannerTask, planner_law
from flexsym.bench.plant import Bench
from flexsym.files.armfile import preset
from flexsym.model.modal import ModalModel
from flexsym.model.modes import compute_modes
from flexsym.studies.robustness import robustness, variant_effects

T, ANGLE, PLANNERS = 2.2, math.pi, ("polynomial", "zvd")
OUT = Path(__file__).parent / "results" / "robustness_speed.json"


def one_at_a_time(arm, count: int, torque_max: float, clock=time.perf_counter) -> tuple[float, float]:
    """(runs/s with the bench built per run, runs/s of the runs alone) on `clock`, median over `count` variants."""
    move = PlannerTask(ModalModel(compute_modes(arm)), Move(theta_f=ANGLE, T=T, degree=19), arm.friction)
    laws = [planner_law(n, move) for n in PLANNERS]
    rng = np.random.default_rng(0)
    full, alone = [], []
    for i in range(count):
        f, p = rng.uniform(0.8, 1.2), rng.uniform(0.0, 0.09)
        t0 = clock()
        bench = Bench(arm, torque_max=torque_max, effects=variant_effects(p, f, 1.0))
        assert bench.stepper is not None  # modes and ZOH matrices, built here: part of a one-off run
        t1 = clock()
        experiment(bench, laws[i % len(laws)], theta_i=0.0)
        t2 = clock()
        full.append(t2 - t0)
        alone.append(t2 - t1)
    return 1.0 / statistics.median(full), 1.0 / statistics.median(alone)


_COMPILE = """import time
import numba
from flexsym.bench.kernel import compiled_ticks
t1 = time.perf_counter()
compiled_ticks()
print(time.perf_counter() - t1)
"""


def compile_times() -> tuple[float, float]:
    """(s to compile the tick loop into an empty numba cache, s to load it from the cache), each in a fresh
    process (imports not counted)."""
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        cold, warm = (float(subprocess.run([sys.executable, "-c", _COMPILE], env=env, check=True, text=True,
                                           capture_output=True).stdout) for _ in range(2))
    return cold, warm


def _cpu() -> float:
    """CPU seconds of this process and of its finished children (Dask's worker processes), user + system."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--freq", type=int, default=41, help="frequency factors in the map (default 41)")
    p.add_argument("--payload", type=int, default=21, help="payloads in the map (default 21)")
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--single", type=int, default=12, help="one-at-a-time runs (default 12)")
    args = p.parse_args()
    arm = preset("dma")
    grid = {"freq_factors": np.linspace(0.8, 1.2, args.freq), "payloads": np.linspace(0.0, 0.09, args.payload)}
    runs = len(PLANNERS) * args.freq * args.payload
    print(f"robustness map: {runs} closed-loop runs of {T + 1:g} s (2 planners x {args.freq} x {args.payload}), "
          f"{os.cpu_count()} cores", flush=True)
    walls, cpus, loads, used = [], [], [], None
    for i in range(args.repeat):
        before = _cpu()
        ds = robustness(arm, T, ANGLE, planners=PLANNERS, **grid)
        cpus.append(_cpu() - before)
        walls.append(ds.attrs["elapsed_s"])
        used = ds.attrs["torque_max_used"]
        loads.append(os.getloadavg()[0])
        fresh = " (fresh process)" if i == 0 else ""
        print(f"  map {i + 1}/{args.repeat}{fresh}: {walls[-1]:.1f} s, {runs / walls[-1]:.0f} runs/s; "
              f"CPU {cpus[-1]:.1f} s ({1e3 * cpus[-1] / runs:.1f} ms a run); load average {loads[-1]:.1f}", flush=True)
    batched = runs / statistics.median(walls)
    with threadpool_limits(limits=1, user_api="blas"):
        full, alone = one_at_a_time(arm, args.single, used)
        full_cpu, alone_cpu = one_at_a_time(arm, args.single, used, time.process_time)
    cold, warm = compile_times()
    print(f"  batched on Dask (local, {os.cpu_count()} workers), planning included: {batched:7.1f} runs/s "
          f"(median of {args.repeat}; goal >= 150)")
    print(f"  one at a time, one core, bench built per run:          {full:7.1f} runs/s")
    print(f"  one at a time, one core, simulation and metrics only:  {alone:7.1f} runs/s")
    cpu_rate = os.cpu_count() * runs / statistics.median(cpus)
    print(f"  batched, from the CPU time of the map (all processes): {cpu_rate:7.1f} runs/s on {os.cpu_count()} "
          "free cores")
    print(f"  one at a time, CPU time: {full_cpu:.1f} runs/s with the bench, {alone_cpu:.1f} simulation only")
    print(f"  ratio batched / one at a time: {batched / full:.1f} x (bench per run), {batched / alone:.1f} x "
          f"(simulation only); from CPU times {cpu_rate / full_cpu:.1f} x / {cpu_rate / alone_cpu:.1f} x")
    print(f"  the compiled tick loop: {cold:.1f} s to compile it into an empty cache, {warm:.2f} s to load it "
          f"(fresh processes); load average {os.getloadavg()[0]:.1f}")
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps({"runs": runs, "run_length_s": T + 1, "cores": os.cpu_count(), "map_wall_s": walls,
                               "map_cpu_s": cpus, "batched_runs_per_s": batched,
                               "batched_runs_per_s_from_cpu_time": cpu_rate, "single_runs_per_s_with_bench": full,
                               "single_runs_per_s_simulation_only": alone,
                               "single_runs_per_cpu_s_with_bench": full_cpu,
                               "single_runs_per_cpu_s_simulation_only": alone_cpu, "map_load_average": loads,
                               "compile_s_empty_cache": cold, "compile_s_from_cache": warm}, indent=1) + "\n")
    print(f"  -> {OUT}")


if __name__ == "__main__":
    main()
