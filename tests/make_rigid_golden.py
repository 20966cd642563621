"""Writes tests/data/rigid_golden.npz: modes and plan arrays of rigid-joint arms, from the code it is run on.

Made from main without the elastic joint (5653662, `PYTHONPATH=<that tree> python
tests/make_rigid_golden.py`); test_joint_arm.py checks that today's code gives the same arrays to 1e-12 of scale.
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from flexsym.files.armfile import preset
from flexsym.model.arm import Payload
from flexsym.model.modal import ModalModel
from flexsym.model.modes import compute_modes
from flexsym.planning.plan import make_plan, operator_coefficients


def golden_arms():
    base = preset("dma")
    return {"dma": base, "dma-identified": preset("dma-identified"),
            "payload": replace(base, J0=0.0, payload=Payload(0.3, 2e-3))}


def arrays() -> dict[str, np.ndarray]:
    out = {}
    for name, arm in golden_arms().items():
        m = compute_modes(arm, 12)
        out.update({f"{name}/lam": m.lam, f"{name}/coeffs": m.coeffs, f"{name}/omega": m.omega,
                    f"{name}/dphi0": m.dphi0, f"{name}/phi_tip": m.phi_tip})
        model = ModalModel(compute_modes(arm, 3))
        plan = make_plan(model, 1.2, np.pi, 0.0, 19)
        t = np.linspace(-0.1, 1.3, 301)
        p = plan.evaluate(t)
        out.update({f"{name}/tau_d": p.tau_d, f"{name}/x": p.x, f"{name}/theta_c": p.theta_c,
                    f"{name}/op_tau": operator_coefficients(model)["tau"], f"{name}/A": model.A, f"{name}/B": model.B})
    return out


if __name__ == "__main__":
    target = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).parent / "data" / "rigid_golden.npz"
    np.savez_compressed(target, **arrays())
