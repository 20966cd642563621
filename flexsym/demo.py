"""`make demo`: the paper's experiment of Sect. 4 end to end, written to one folder."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from flexsym.files.armfile import preset
from flexsym.files.atomic import write_text_atomic
from flexsym.files.serialize import jsonable
from flexsym.model.modal import ModalModel
from flexsym.model.modes import compute_modes
from flexsym.planning.plan import Plan, make_plan
from flexsym.planning.plan import summary as plan_summary
from flexsym.plots.plan import plan_figure

PAPER_TORQUE_MAX = 1.2
"""N m. The degree-19 plan with friction compensation needs 1.044 N m; the paper's arm delivered it
("maximum torque of about 1 Nm"), the preset's 1.0 N m would clip it for 0.15 s."""


def _experiment(plan: Plan, folder: Path) -> tuple[dict, list[str]]:
    """Sect. 4 on the simulated bench: ff+fc, ff+fc+pd and the comparison law (14); Figs. 4-9 and metrics."""
    from flexsym.bench.experiment import experiment, paper_slews
    from flexsym.bench.plant import Bench
    from flexsym.plots.experiment import paper_figures

    arm = plan.model.modes.arm
    bench = Bench(arm, torque_max=PAPER_TORQUE_MAX)
    print(f"flexsym demo: the experiment on the simulated bench ({bench.modes} modes, stick-slip friction, encoder, "
          f"noise, actuator limit lifted from {arm.actuator.torque_max:g} to {bench.saturation:g} N m)", flush=True)
    slews = paper_slews(plan, bench, progress=lambda line: print(line, flush=True))
    clipped = experiment(Bench(arm), "ff+fc+pd", plan)
    print(f"  (at the file's {arm.actuator.torque_max:g} N m the ff+fc+pd torque clips for "
          f"{np.count_nonzero(np.abs(clipped.run.tau) >= arm.actuator.torque_max) / bench.sample_rate_hz:.3f} s and "
          f"leaves {clipped.metrics.residual_tip_deflection_peak:.1e} rad of residual tip deflection)", flush=True)
    print("  drawing Figs. 4-9", flush=True)
    files = [p.name for p in paper_figures(slews, folder)]
    metrics = {kind: s.metrics.as_dict() for kind, s in slews.items()}
    metrics["ff+fc+pd at the arm file's torque_max"] = clipped.metrics.as_dict()
    r, c = metrics["ff+fc+pd"], metrics["rigid_pd"]
    print(f"  residual after T (1 s): tip acc rms {r['residual_tip_acc_rms']:.3f} vs {c['residual_tip_acc_rms']:.3f} "
          f"rad/s^2, tip deflection peak {r['residual_tip_deflection_peak']:.1e} vs "
          f"{c['residual_tip_deflection_peak']:.1e} rad (rest-to-rest vs comparison law); peak torque "
          f"{r['peak_torque']:.3f} vs {c['peak_torque']:.3f} N m", flush=True)
    return metrics, files


def run_demo(out: str) -> dict:
    """Plan 180 deg in 2.2 s with the 19th-degree output on `dma-identified`, run it on the simulated bench with
    the paper's controllers; write figures (plan, Figs. 4-9) and a summary with the metrics."""
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    print(f"flexsym demo: planning 180 deg in 2.2 s (dma-identified, n_e = 3, degree 19) -> {folder}/", flush=True)
    plan = make_plan(ModalModel(compute_modes(preset("dma-identified"))), 2.2, math.pi, 0.0, 19)
    summary = plan_summary(plan)
    plan_figure(plan, folder / "plan.png")
    print(f"  peak torque {summary['peak_torque']:.4f} N m, tau(0) = {summary['torque_boundary'][0]:.1e}, "
          f"tau(T) = {summary['torque_boundary'][1]:.1e} N m", flush=True)
    files = ["plan.png"]
    summary["experiment"], figures = _experiment(plan, folder)
    files += figures
    summary["files"] = files + ["summary.json"]
    write_text_atomic(folder / "summary.json", json.dumps(jsonable(summary), indent=2) + "\n")
    print(f"  wrote {', '.join(summary['files'])}", flush=True)
    return summary
