"""`make demo`: the paper's experiment of Sect. 4 end to end, written to one folder."""

from __future__ import annotations

import json
import math
from pathlib import Path

from flexsym import plan as planning
from flexsym.arm import preset, write_text_atomic
from flexsym.cli.common import jsonable
from flexsym.model import ModalModel
from flexsym.modes import compute_modes
from flexsym.plots.plan import plan_figure


def run_demo(out: str) -> dict:
    """Plan 180 deg in 2.2 s with the 19th-degree output on `dma-identified`; write figures and a summary."""
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    print(f"flexsym demo: planning 180 deg in 2.2 s (dma-identified, n_e = 3, degree 19) -> {folder}/", flush=True)
    plan = planning.make_plan(ModalModel(compute_modes(preset("dma-identified"))), 2.2, math.pi, 0.0, 19)
    summary = planning.summary(plan)
    plan_figure(plan, folder / "plan.png")
    files = ["plan.png"]
    summary["files"] = files + ["summary.json"]
    write_text_atomic(folder / "summary.json", json.dumps(jsonable(summary), indent=2) + "\n")
    print(f"  peak torque {summary['peak_torque']:.4f} N m, tau(0) = {summary['torque_boundary'][0]:.1e}, "
          f"tau(T) = {summary['torque_boundary'][1]:.1e} N m; wrote {', '.join(summary['files'])}", flush=True)
    return summary
