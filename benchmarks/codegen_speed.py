"""ns per call of the generated torque law (issue 4), against hand-written Horner C and numpy, in one run.

    .venv/bin/python benchmarks/codegen_speed.py [--calls N] [--runs R]

Generates the evaluator for the dma arm (n_e = 3, degree 19), compiles it with the firmware flags
(-std=c99 -O2) together with codegen_speed.c, and times in a tight C loop (inputs cycle through a table of
4096 random samples, every output feeds a checksum; median of R runs of N calls):
  - flexsym_torque_eval: the checked entry point an embedder calls;
  - casadi_raw: casadi's generated function alone;
  - hand_horner: the same law written by hand, P^(m) by Horner in (s - 1/2)^2 with monomial coefficients.
The Python reference is PlanLaw.evaluate of flexsym.bench.controllers on one sample (median of repeated timeit runs).
Goal: < 100 ns per call and within 3x of the hand-written Horner; the budget is the 250 us tick at 4 kHz.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import timeit
from fractions import Fraction
from pathlib import Path

import numpy as np

from flexsym.bench.controllers import PlanLaw
from flexsym.codegen import build, generate, spec_from_arm
from flexsym.codegen.loader import compiler
from flexsym.files.armfile import preset
from flexsym.planning.plan import make_plan
from flexsym.planning.trajectory import _derivative, _shift_half

HERE = Path(__file__).resolve().parent
TICK_NS = 250_000.0


def _c_array(values) -> str:
    return "{" + ", ".join(repr(float(v)) for v in values) + "}"


def horner_data(spec) -> str:
    """horner_data.h: monomial coefficients of P^(m) in w = (s - 1/2)^2, operator rows and the law's constants."""
    plan = spec.template
    M, c = plan._state_ops, plan.tau_coefficients
    Cc, _ = plan.model.output("theta_c")
    rows = {"row_theta_c": Cc @ M, "row_dtheta_c": plan.model.velocity(Cc) @ M, "row_tau": np.pad(c, (0, 1))}
    orders = max(k for k in range(M.shape[1]) if any(abs(r[k]) > 0 for r in rows.values())) + 1
    poly = [_shift_half([Fraction(k) for k in plan.poly.monomial()])]
    for _ in range(1, orders):
        poly.append(_derivative(poly[-1]))  # d/du = d/ds
    poly[0][0] -= Fraction(1, 2)  # P - 1/2 is odd in u
    coeffs, lens, odd = [], [], []
    for p in poly:
        is_odd = not any(p[0::2])
        w = p[1::2] if is_odd else p[0::2]
        while len(w) > 1 and w[-1] == 0:
            w.pop()
        coeffs.append(w)
        lens.append(len(w))
        odd.append(int(is_odd))
    width = max(lens)
    fr = spec.friction
    lines = [f"#define HORNER_ORDERS {orders}", f"#define HORNER_LEN {width}",
             f"static const int horner_len[{orders}] = {{{', '.join(map(str, lens))}}};",
             f"static const int horner_odd[{orders}] = {{{', '.join(map(str, odd))}}};",
             f"static const double horner_coeffs[{orders}][{width}] = {{"
             + ", ".join(_c_array(list(w) + [0] * (width - len(w))) for w in coeffs) + "};"]
    lines += [f"static const double {k}[{orders}] = {_c_array(v[:orders])};" for k, v in rows.items()]
    lines += [f"#define FRICTION_FS {fr.Fs!r}", f"#define FRICTION_FV {fr.Fv!r}", f"#define GAIN_KP {spec.kp!r}",
              f"#define GAIN_KD {spec.kd!r}", f"#define TORQUE_MAX {spec.torque_max!r}"]
    return "\n".join(lines) + "\n"


def python_ns(spec, repeats: int = 7, number: int = 200) -> float:
    plan = make_plan(spec.model, 2.2, math.pi, 0.0, spec.degree)
    law = PlanLaw(plan, spec.kp, spec.kd, spec.friction, spec.torque_max)
    t, theta, dtheta = np.array([1.1]), np.array([1.5]), np.array([0.1])
    times = timeit.repeat(lambda: law.evaluate(t, theta, dtheta), repeat=repeats, number=number)
    return float(np.median(times)) / number * 1e9


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=2_000_000)
    ap.add_argument("--runs", type=int, default=9)
    args = ap.parse_args(argv)
    spec = spec_from_arm(preset("dma").with_modes(3), degree=19)
    with tempfile.TemporaryDirectory() as tmp:
        gen = Path(tmp, "gen")
        print(f"codegen_speed: generating and compiling the dma evaluator (n_e = 3, degree 19) in {tmp}", flush=True)
        generate(spec, gen)
        build(gen)  # the strict flags of the firmware build must pass
        Path(tmp, "horner_data.h").write_text(horner_data(spec))
        exe = Path(tmp, "bench")
        subprocess.run([compiler(), "-std=c99", "-O2", "-Wall", "-Wextra", "-I", str(gen), "-I", tmp, "-o", str(exe),
                        str(HERE / "codegen_speed.c"), str(gen / "flexsym_torque.c"),
                        str(gen / "flexsym_torque_casadi.c"), "-lm"], check=True)
        print(f"  timing {args.runs} runs of {args.calls} calls per method ...", flush=True)
        out = subprocess.run([str(exe), str(args.calls), str(args.runs)], check=True, capture_output=True, text=True)
    c = {r["method"]: r for r in map(json.loads, out.stdout.splitlines())}
    py = python_ns(spec)
    gen_ns, raw_ns, hand_ns = (c[k]["ns_median"] for k in ("flexsym_torque_eval", "casadi_raw", "hand_horner"))
    print(f"  {'flexsym_torque_eval (generated, checked)':44s} {gen_ns:9.1f} ns/call"
          f"  (runs {c['flexsym_torque_eval']['ns_min']:.1f} .. {c['flexsym_torque_eval']['ns_max']:.1f})")
    print(f"  {'casadi function alone':44s} {raw_ns:9.1f} ns/call")
    a = c["agreement"]
    print(f"  {'hand-written Horner in C':44s} {hand_ns:9.1f} ns/call")
    print(f"    (same law: tau_ff within {a['tau_ff']:.1e} N m and theta_c_ref within {a['theta_c_ref']:.1e} rad of "
          f"the generated code, except {a['sign_flips']} of {a['samples']} samples where its rounding near s = 0, 1 "
          "flips sgn(dtheta_c_ref))")
    print(f"  {'Python PlanLaw.evaluate, one sample':44s} {py:9.0f} ns/call")
    print(f"  ratio generated / hand Horner = {gen_ns / hand_ns:.2f} (goal <= 3), "
          f"Python / generated = {py / gen_ns:.0f}")
    print(f"  goal < 100 ns: {'met' if gen_ns < 100 else 'NOT met'}; the 250 us tick keeps "
          f"{TICK_NS - gen_ns:.0f} ns ({100 * (1 - gen_ns / TICK_NS):.3f} %) for everything else")
    return 0 if gen_ns < 100 and gen_ns / hand_ns <= 3 else 1


if __name__ == "__main__":
    sys.exit(main())
