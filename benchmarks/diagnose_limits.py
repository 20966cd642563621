"""What the diagnosis can see (issue 24 item 2): the detection limits it reports, per effect class, on records like
the paper's, and what each leaves of the residual (materiality).

    .venv/bin/python benchmarks/diagnose_limits.py [--example PATH] [--latched PATH]

Records: the paper's slew (180 deg in 2.2 s, ff+fc+pd, dma arm) on flexsym's bench with no effect; the same out
and back (two moves, so the folds are by move); and, where given, the example records of another simulator
(dma_slew_180deg.csv, dma_out_and_back_latched.csv). A detection limit is the size of an effect whose held-out
gain on that record would reach the significance threshold (`flexsym.studies.diagnose.fit.detection_limits`):
smaller is invisible there. No timing: this is a table, not a speed.
Writes benchmarks/results/diagnose_limits.json (docs/diagnosis.md quotes it).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from flexsym.bench.experiment import simulated_record
from flexsym.bench.laws import Move
from flexsym.files.armfile import preset
from flexsym.files.record import read_record
from flexsym.studies.diagnose import as_dict, diagnose

ARM = preset("dma")
OUT = Path(__file__).parent / "results" / "diagnose_limits.json"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--example", type=Path, help="dma_slew_180deg.csv of another simulator")
    ap.add_argument("--latched", type=Path, help="dma_out_and_back_latched.csv of another simulator")
    args = ap.parse_args()
    out_and_back = (Move(theta_i=0.0, theta_f=math.pi, T=2.2), Move(theta_i=math.pi, theta_f=0.0, T=2.2))
    cases = {"bench: 180 deg in 2.2 s": [simulated_record(ARM, out_and_back[0], seed=1)],
             "bench: 180 deg in 2.2 s, out and back": [simulated_record(ARM, m, seed=i)
                                                      for i, m in enumerate(out_and_back)]}
    if args.example:
        cases["another simulator: dma_slew_180deg.csv"] = [read_record(args.example)]
    if args.latched:
        cases["another simulator: dma_out_and_back_latched.csv"] = [read_record(args.latched)]
    table = {}
    for label, records in cases.items():
        d = as_dict(diagnose(records, ARM, experiment=False))
        table[label] = {k: d[k] for k in ("effect", "materiality", "detection_limits", "folds")}
        table[label]["rms_over_floor"] = d["residual_floor"]["rms_over_floor"]
        print(f"{label}: {d['effect']}, {d['residual_floor']['rms_over_floor']:.3f} x floor, left "
              + ", ".join(f"{c} {v:.2g} rad" for c, v in d["materiality"]["left"].items())
              + f" (tolerance {d['materiality']['tolerance']:.2g} rad)")
        for name, lim in d["detection_limits"].items():
            at = "".join(f" at {k} {v:g}" for k, v in lim.get("at", {}).items())
            print(f"  {name:28s} {lim['parameter']:>9s} {lim['size']:.3g} {lim['unit']}{at}")
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(table, indent=1) + "\n")


if __name__ == "__main__":
    main()
