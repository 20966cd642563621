"""Worst-case timing report of both generated evaluators (issue 21): the fixed one and the payload-scheduled one.

    .venv/bin/python benchmarks/codegen_timing.py [--calls N]

For the dma arm (n_e = 3, degree 19; scheduled over 0 to 0.1 kg): the operations per call counted in the
generated code (straight-line, fixed bounds: the worst case, `flexsym.codegen.timing`), the worst stack (gcc's call
graph: no recursion, static frames), and, as information, the
median, 99.9th percentile and maximum latency of N calls (default 10^6) of flexsym_torque_eval measured by the
folder's timing harness (`make timing`, one clock reading per call included), against the 250 us tick of the 4 kHz
loop. This is what `flexsym codegen --report` prints for one evaluator. On a shared machine the maximum is mostly
the OS. Writes benchmarks/results/codegen_timing.{json,md}.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

from flexsym.codegen import build, generate, scheduled_spec, spec_from_arm
from flexsym.codegen.expressions import OUTPUTS
from flexsym.codegen.timing import CALLS, TICK_NS, timing_report
from flexsym.files.armfile import preset

RESULTS = Path(__file__).resolve().parent / "results"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=CALLS)
    args = ap.parse_args(argv)
    arm = preset("dma").with_modes(3)
    specs = {"fixed": spec_from_arm(arm, 19), "scheduled (0 to 0.1 kg)": scheduled_spec(arm, (0.0, 0.1), 19)}
    report = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, spec in specs.items():
            folder = Path(tmp, name.split()[0])
            generate(spec, folder)
            build(folder)
            print(f"codegen_timing: {name}: timing {args.calls} calls ...", flush=True)
            report[name] = timing_report(folder, len(spec.inputs), len(OUTPUTS), spec.scheduled, args.calls)
            if spec.family is not None:
                report[name]["chebyshev_degree"] = spec.family.chebyshev_degree
    lines = ["| evaluator | ops per call (worst case) | stack bytes (worst case) | median ns | 99.9th pct ns | "
             "max ns | clock ns | max / 250 us tick |", "|---|---|---|---|---|---|---|---|"]
    for name, t in report.items():
        lines.append(f"| {name} | {t['ops']} | {t['stack_bytes']} | {t['median_ns']:.0f} | {t['p999_ns']:.0f} | "
                     f"{t['max_ns']:.0f} | {t['timer_ns']:.0f} | {t['max_ns'] / TICK_NS:.3g} |")
    print("\n".join(lines))
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "codegen_timing.json").write_text(json.dumps(report, indent=1) + "\n")
    (RESULTS / "codegen_timing.md").write_text(
        "Timing of flexsym_torque_eval, dma arm, n_e = 3, degree 19 (`python benchmarks/codegen_timing.py`). "
        "ops: counted in the generated code; latencies: measured, on a shared machine.\n\n" + "\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
