"""Start-up time: `import flexsym`, the first plan, and `flexsym --help`, each in a fresh interpreter.

Each is the median of repeated runs of a new `python -c ...` process (what a user waits for), next to the
baseline of an interpreter that imports numpy and scipy.linalg only (what the light path cannot avoid), in the
same run; the ratio is printed. The heavy libraries (casadi, sympy, matplotlib, xarray, dask, scikit-learn,
python-control, numba) are loaded by the functions that need them, so none of these should pay for them.

    .venv/bin/python benchmarks/import_speed.py [--repeat N]      -> benchmarks/results/import_speed.json
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

CASES = {
    "baseline: numpy + scipy.linalg": "import numpy, scipy.linalg",
    "import flexsym": "import flexsym",
    "import flexsym; the first plan": "import math, flexsym as fx; fx.plan(fx.preset('dma'), math.pi, 2.2).tau_d(0.1)",
    "flexsym --help": "import sys; sys.argv = ['flexsym', '--help']\nfrom flexsym.cli import main\ntry:\n main()\n"
                      "except SystemExit:\n pass",
}


def wall(code: str, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()
    results = {name: wall(code, args.repeat) for name, code in CASES.items()}
    base = results["baseline: numpy + scipy.linalg"]
    for name, seconds in results.items():
        print(f"{name:36s} {seconds * 1e3:8.1f} ms   {seconds / base:5.2f}x the baseline")
    out = Path(__file__).resolve().parent / "results" / "import_speed.json"
    out.write_text(json.dumps({"repeat": args.repeat, "median_s": results,
                               "ratio_to_baseline": {k: v / base for k, v in results.items()}}, indent=2) + "\n")
    print(f"-> {out}")


if __name__ == "__main__":
    main()
