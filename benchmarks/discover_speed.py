"""What discovery (`flexsym.studies.diagnose.discover`, issue 12 item 4) adds to the wall time of a diagnosis: three PD
slews of the dma arm on the bench with a cogging torque of 0.005 N m at 8 cycles per revolution (no catalogue
entry describes it), 12 channels, about 26 000 samples, no fresh experiment.

    .venv/bin/python benchmarks/discover_speed.py [--runs R]

Baseline, in the same process: the diagnosis with the catalogue alone (`effects` without `discovered`: the answer
is `unexplained`; the library's normal equations are computed for the evidence all the same). Measured apart,
by the same functions the diagnosis calls: what discovery adds, the sparse regression (`discover`), the replay
of the records on the declared arm and on the one with the terms (`replay_check`), and the residual after.
Timing the two whole diagnoses and subtracting would be simpler, but on a machine other jobs share, their
difference scatters by several seconds. Median of R runs. Goal: discovery adds at most about 2 s.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

from flexsym.bench.effects import EFFECTS, Effect, EffectSetting, Param, setting
from flexsym.bench.experiment import simulated_record
from flexsym.bench.laws import Move
from flexsym.files.armfile import DISCOVERED, preset
from flexsym.studies.diagnose import diagnose
from flexsym.studies.diagnose.analysis import residual
from flexsym.studies.diagnose.discover import discover_terms
from flexsym.studies.diagnose.evidence import library_stats
from flexsym.studies.diagnose.fit import prepare
from flexsym.studies.diagnose.loop import augmented_arm, replay_check
from flexsym.studies.diagnose.predict import PREDICTION_MODES, Predictor

ARM = preset("dma")
MOVES = (Move(theta_i=0.0, theta_f=math.pi, T=2.2), Move(theta_i=math.pi, theta_f=math.pi / 3, T=1.8),
         Move(theta_i=math.pi / 3, theta_f=-math.pi / 3, T=1.5))
COGGING = Effect("cogging", "external", "a periodic position-dependent torque outside the catalogue",
                 (Param("amplitude", "N m", 0.005, "amplitude"),),
                 lambda amplitude: (lambda t, theta_c: amplitude * math.sin(8 * theta_c)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    cog = (EffectSetting(COGGING, {"amplitude": 0.005}),)
    records = [simulated_record(ARM, m, cog, seed=i, window=0.5) for i, m in enumerate(MOVES)]
    samples = sum(r.n_samples for r in records)
    catalogue = [n for n in EFFECTS if n != DISCOVERED]
    problem = prepare(records, Predictor(ARM))
    lib = library_stats(problem)
    base, steps, answer, found = [], [], "", None
    for _ in range(args.runs):
        t0 = time.perf_counter()
        answer = diagnose(records, ARM, effects=catalogue, experiment=False).effect
        base.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        found = discover_terms(problem, lib)
        settings = (setting(DISCOVERED, found.values, "benchmark"),)
        augmented = augmented_arm(ARM, settings)
        for r in records:
            replay_check(r, ARM, augmented, PREDICTION_MODES)
        residual(problem, settings, correlations=False)
        steps.append(time.perf_counter() - t0)
    b, f = statistics.median(base), statistics.median(steps)
    print(f"{len(records)} slews, {samples} samples, {len(records[0].columns)} channels")
    print(f"diagnosis with the catalogue alone: {b:.2f} s, answer {answer}")
    print(f"discovery adds {f:.2f} s (median of {args.runs}; goal <= ~2 s), {100 * f / b:.0f} % of the baseline; "
          f"found {found.values if found else None}")


if __name__ == "__main__":
    main()
