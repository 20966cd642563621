"""Tests for flexsym.codegen: the generated C torque evaluator against the Python planner and law, its
bad-input statuses, sanitizers, the generated folder's own build, the model in casadi against sympy, and the
`flexsym codegen` command. Everything is compiled with gcc in tmp_path."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from flexsym.bench.controllers import LawController, PlanLaw
from flexsym.bench.laws import make_controller
from flexsym.bench.plant import Bench, simulate
from flexsym.cli import main
from flexsym.codegen import (
    FUNCTION,
    INPUTS,
    OUTPUTS,
    TorqueSpec,
    build,
    frequency_response,
    generate,
    load,
    robust_spec,
    spec_from_arm,
)
from flexsym.codegen.expressions import dynamics, plan_sx, poly_sx
from flexsym.codegen.generate import CASADI_NAME, EXAMPLE_RECORD, HEADER
from flexsym.errors import InputError
from flexsym.files.armfile import preset
from flexsym.files.record import read_record, write_record
from flexsym.model.symbolic import s as s_sym
from flexsym.model.symbolic import transfer_theta_c
from flexsym.planning.plan import make_plan

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None, reason="needs a C compiler")

ARM = preset("dma").with_modes(3)
DEGREE = 19
SANITIZE = ["-std=c99", "-O1", "-g", "-fno-omit-frame-pointer", "-fsanitize=address,undefined",
            "-fno-sanitize-recover=all", "-Wall", "-Wextra", "-Werror", "-pedantic"]
BAD_INPUT_C = r"""
#include <math.h>
#include <stdio.h>
#include "flexsym_torque.h"
/* Every bad argument alone, and two at once; eval_n over a mixed batch. Prints one status per line. */
int main(void) {
  double good[6] = {1.1, 0.0, 3.14, 2.2, 1.5, 0.3}, out[4], batch[3][6], outs[3][4];
  double bad[3] = {NAN, INFINITY, -INFINITY};
  int i, j, k, st[3];
  for (i = 0; i < 6; ++i)
    for (j = 0; j < 3; ++j) {
      double a[6];
      for (k = 0; k < 6; ++k) a[k] = good[k];
      a[i] = bad[j];
      k = flexsym_torque_eval(a[0], a[1], a[2], a[3], a[4], a[5], out);
      printf("%d %g %g %g %g\n", k, out[0], out[1], out[2], out[3]);
    }
  printf("%d\n", flexsym_torque_eval(NAN, 0.0, 1.0, -1.0, 0.0, 0.0, out));
  for (k = 0; k < 6; ++k) { batch[0][k] = good[k]; batch[1][k] = good[k]; batch[2][k] = good[k]; }
  batch[1][3] = 0.0;
  k = (int)flexsym_torque_eval_n(3, &batch[0][0], &outs[0][0], st);
  printf("%d %d %d %d %g\n", k, st[0], st[1], st[2], outs[1][0]);
  return 0;
}
"""


@pytest.fixture(scope="module")
def spec():
    return spec_from_arm(ARM, DEGREE)


@pytest.fixture(scope="module")
def folder(spec, tmp_path_factory):
    out = tmp_path_factory.mktemp("codegen") / "torque"
    generate(spec, out)
    return out


@pytest.fixture(scope="module")
def compiled(folder):
    return load(build(folder))


def python_law(plan, spec, t, theta_c, dtheta_c):
    """Eqs. (11)-(13) written out from Plan.evaluate (the brief's formula), a second reference beside PlanLaw."""
    p = plan.evaluate(t)
    v = p.dtheta_c
    tau_ff = p.tau_d + spec.friction.Fs * np.sign(v) + spec.friction.Fv * v
    tau = tau_ff + spec.kp * (p.theta_c - theta_c) + spec.kd * (v - dtheta_c)
    return np.clip(tau, -spec.torque_max, spec.torque_max), tau_ff, p.theta_c, v


def random_samples(spec, rng, motions=200, per_motion=500):
    """10^5 random (t, theta_i, theta_f, T, theta_c, dtheta_c) in groups of one motion (one Plan each).

    t spans [-0.3 T, 1.3 T] plus the exact ends and points 1e-9 T inside and outside them; theta_c is the
    reference plus 2 mrad noise for 85 % (kp e ~ 0.07 N m: mostly unclipped) and plus up to 0.5 rad for the
    rest (mostly clipped at torque_max).
    """
    for _ in range(motions):
        theta_i = rng.uniform(-math.pi, math.pi)
        theta_f = theta_i + rng.uniform(-2 * math.pi, 2 * math.pi)
        T = rng.uniform(0.3, 5.0)
        plan = make_plan(spec.model, T, theta_f, theta_i, DEGREE)
        t = T * rng.uniform(-0.3, 1.3, per_motion)
        t[:6] = T * np.array([0.0, 1.0, 1e-9, -1e-9, 1 - 1e-9, 1 + 1e-9])
        p = plan.evaluate(t)
        far = rng.random(per_motion) < 0.15
        theta_c = p.theta_c + np.where(far, rng.uniform(-0.5, 0.5, per_motion), rng.normal(0, 2e-3, per_motion))
        dtheta_c = p.dtheta_c + rng.normal(0, 0.05, per_motion)
        yield plan, t, theta_c, dtheta_c


def errors_against_python(compiled, spec, plan, t, theta_c, dtheta_c):
    """The compiled law's outputs at the samples, and for each output against `PlanLaw` and against the written-out
    `python_law`: (name, |compiled - reference|, the output's scale in this motion).

    The tolerance is meant as 1e-12 of that scale + 1e-15 absolute. A pointwise relative test cannot hold for any
    two summation orders: theta_c_ref = theta_i + dth P(s) + ... rounds at eps (|theta_i| + |theta_f|) even where it
    crosses zero, and tau carries kp times that rounding."""
    c = compiled.law(plan).evaluate(t, theta_c, dtheta_c)
    refs = (PlanLaw(plan, spec.kp, spec.kd, spec.friction, spec.torque_max).evaluate(t, theta_c, dtheta_c),
            python_law(plan, spec, t, theta_c, dtheta_c))
    grid = plan.evaluate(np.linspace(0, plan.T, 2001))
    s_ref = abs(plan.theta_i) + abs(plan.theta_f)
    s_dref = np.max(np.abs(grid.dtheta_c))
    s_ff = np.max(np.abs(grid.tau_d)) + spec.friction.Fs + spec.friction.Fv * s_dref
    scales = (s_ff + spec.kp * s_ref + spec.kd * s_dref, s_ff, s_ref, s_dref)
    return c, [(name, np.abs(a - b), scale) for ref in refs
               for name, a, b, scale in zip(OUTPUTS, c, ref, scales, strict=True)]


def test_compiled_equals_python_law_at_1e5_random_samples(spec, compiled):
    rng = np.random.default_rng(20240604)
    worst = dict.fromkeys(OUTPUTS, 0.0)
    clipped = inside = n = 0
    for plan, t, theta_c, dtheta_c in random_samples(spec, rng):
        c, errors = errors_against_python(compiled, spec, plan, t, theta_c, dtheta_c)
        for name, err, scale in errors:
            assert np.all(err <= 1e-12 * scale + 1e-15), (name, plan.T, np.max(err / scale))
            worst[name] = max(worst[name], float(np.max(err / scale)))
        clipped += int(np.sum(np.abs(c[0]) == spec.torque_max))
        inside += int(np.sum((t >= 0) & (t <= plan.T)))
        n += t.size
    assert n == 100_000
    assert 0.05 < clipped / n < 0.4 and 0.6 < inside / n < 0.85  # the samples cover what they claim to


def test_pure_feedforward_without_friction_or_limit(spec, tmp_path):
    """kp = kd = 0, no friction compensation, no saturation: tau = tau_ff = tau_d of eq. (11)."""
    ff = TorqueSpec(spec.model, DEGREE, 0.0, 0.0, None, math.inf)
    generate(ff, tmp_path / "ff")
    law = load(build(tmp_path / "ff")).law(make_plan(spec.model, 1.7, -2.0, 0.5, DEGREE))
    t = np.linspace(-0.5, 2.2, 5001)
    tau, tau_ff, _, _ = law.evaluate(t, 100.0, -50.0)  # far from the reference: no feedback, no clip
    tau_d = make_plan(spec.model, 1.7, -2.0, 0.5, DEGREE).tau_d(t)
    assert np.array_equal(tau, tau_ff) and np.any(np.abs(tau) > 1.0)  # beyond the arm's 1 N m: unclipped
    assert np.max(np.abs(tau - tau_d)) <= 1e-14 * np.max(np.abs(tau_d))  # measured 1.1e-15


def test_bad_input_gives_zero_torque_and_a_status(compiled):
    nan, inf = math.nan, math.inf
    good = [1.1, 0.0, math.pi, 2.2, 1.5, 0.3]
    out, status = compiled.eval1(*good)
    assert status == 0 and out[0] != 0.0
    for i in range(6):
        for bad in (nan, inf, -inf):
            args = list(good)
            args[i] = bad
            out, status = compiled.eval1(*args)
            assert status == 1 << i and out == (0.0, 0.0, 0.0, 0.0), (INPUTS[i], bad)
    for T in (0.0, -0.0, -2.2):
        assert compiled.eval1(1.1, 0.0, math.pi, T, 1.5, 0.3) == ((0.0, 0.0, 0.0, 0.0), 0x40)
    assert compiled.eval1(nan, 0.0, math.pi, -1.0, 1.5, 0.3)[1] == 0x01 | 0x40
    # Finite but overflowing: dth / T^8 is inf for T = 1e-300, so the result is refused, not used.
    assert compiled.eval1(0.5e-300, 0.0, math.pi, 1e-300, 0.0, 0.0) == ((0.0, 0.0, 0.0, 0.0), 0x80)
    # Extreme but valid: far before and after the motion (s = -inf, +inf) the rest values, status 0.
    assert compiled.eval1(-1e300, 0.5, 2.0, 1e-300, 0.5, 0.0) == ((0.0, 0.0, 0.5, 0.0), 0)
    assert compiled.eval1(1e300, 0.5, 2.0, 1.0, 1.5, 0.0) == ((1.0, 0.0, 2.0, 0.0), 0)  # kp * 0.5 clipped
    e = compiled.evaluate([1.1, 1.1, nan], 0.0, math.pi, [2.2, 0.0, 2.2], 1.5, 0.3)
    assert list(e.status) == [0, 0x40, 0x01] and e.tau[1] == e.tau[2] == 0.0


def test_generated_code_is_self_contained_without_mutable_state(folder, tmp_path):
    sources = [f"{FUNCTION}.c", f"{CASADI_NAME}.c"]
    for name in sources + [HEADER, f"{CASADI_NAME}.h"]:
        text = (folder / name).read_text()
        includes = {line.split()[1] for line in text.splitlines() if line.startswith("#include")}
        assert includes <= {"<math.h>", "<stddef.h>", f'"{HEADER}"', f'"{CASADI_NAME}.h"'}, name
    objs = []
    for name in sources:
        obj = tmp_path / (name + ".o")
        subprocess.run(["gcc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic", "-c", str(folder / name),
                        "-o", str(obj)], check=True, capture_output=True)
        objs.append(str(obj))
    syms = subprocess.run(["nm", *objs], check=True, capture_output=True, text=True).stdout.split("\n")
    kinds = [line.split()[-2] for line in syms if len(line.split()) >= 2]
    assert not set(kinds) & set("BbDdCcGgSs"), "writable data or bss in the generated code"
    undefined = {line.split()[-1] for line in syms if line.split()[:1] == ["U"]}
    assert undefined <= {FUNCTION}  # no malloc, no libc beyond inlined math


def test_sanitizers_pass_on_the_example_and_bad_inputs(spec, folder, tmp_path):
    plan = make_plan(spec.model, 2.2, math.pi, 0.0, DEGREE)
    t = np.arange(2001) / 4000.0  # 0.5 s
    rec = tmp_path / "short.csv"
    write_record(rec, {"t": t, "tau": plan.tau_d(t), "theta_c": plan.evaluate(t).theta_c}, sample_rate_hz=4000.0)
    run = subprocess.run(["make", "-s", "-C", str(folder), "sanitize", f"RECORD={rec}"], capture_output=True, text=True)
    assert run.returncode == 0 and "runtime error" not in run.stderr, run.stderr
    assert "2001 ticks at 4000 Hz" in run.stderr and "0 with a non-zero status" in run.stderr
    (tmp_path / "bad.c").write_text(BAD_INPUT_C)
    exe = tmp_path / "bad"
    subprocess.run(["gcc", *SANITIZE, "-I", str(folder), "-o", str(exe), str(tmp_path / "bad.c"),
                    str(folder / f"{FUNCTION}.c"), str(folder / f"{CASADI_NAME}.c"), "-lm"], check=True)
    done = subprocess.run([str(exe)], capture_output=True, text=True)
    assert done.returncode == 0 and "runtime error" not in done.stderr, done.stderr
    lines = done.stdout.splitlines()
    assert [int(x.split()[0]) for x in lines[:18]] == [1 << (i // 3) for i in range(18)]
    assert {tuple(x.split()[1:]) for x in lines[:18]} == {("0", "0", "0", "0")}
    assert lines[18:] == [str(0x01 | 0x40), f"1 0 {0x40} 0 0"]


def test_generated_folder_builds_with_make_and_its_example_runs(folder, compiled):
    done = subprocess.run(["make", "-s", "-C", str(folder), "run"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    rows = np.loadtxt(done.stdout.splitlines(), delimiter=",", skiprows=1)
    record = read_record(folder / EXAMPLE_RECORD)
    rec = np.column_stack([record.t, record.column("theta_c")])
    assert rows.shape == (rec.shape[0], 7) and np.array_equal(rows[:, :2], rec)
    # The example's velocity estimate is the raw encoder difference times f_s (0 at the first tick).
    dtheta = np.concatenate([[0.0], (rec[1:, 1] - rec[:-1, 1]) * 4000.0])
    e = compiled.evaluate(rec[:, 0], 0.0, math.pi, 2.2, rec[:, 1], dtheta)
    assert np.array_equal(rows[:, 2:6], np.column_stack([e.tau, e.tau_ff, e.theta_c_ref, e.dtheta_c_ref]))
    assert np.all(rows[:, 6] == 0)
    assert (folder / "flexsym_example").exists() and (folder / "libflexsym_torque.so").exists()


def test_simulator_with_the_compiled_law_reproduces_the_python_run(spec, compiled):
    """The 180 deg / 2.2 s experiment on the full bench (8 modes, stick-slip, encoder, noise, saturation)."""
    plan = make_plan(spec.model, 2.2, math.pi, 0.0, DEGREE)
    bench = Bench(ARM)
    python = simulate(bench, make_controller("ff+fc+pd", plan, ARM), 2.5, seed=3)
    c_law = LawController(compiled.law(plan), ARM.sensors.sample_rate_hz, name="compiled C")
    c_run = simulate(bench, c_law, 2.5, seed=3)
    assert np.max(np.abs(c_run.theta_c - python.theta_c)) <= 1e-9
    assert np.max(np.abs(c_run.theta_c_true - python.theta_c_true)) <= 1e-9
    assert abs(python.theta_c[-1] - math.pi) < 0.01  # the run did slew


def test_compiled_law_refuses_another_model_or_degree(spec, compiled):
    with pytest.raises(InputError, match="degree 19"):
        compiled.law(make_plan(spec.model, 2.2, 1.0, 0.0, 21))
    other = spec_from_arm(ARM.with_modes(2)).model
    with pytest.raises(InputError, match="3 modes"):
        compiled.law(make_plan(other, 2.2, 1.0, 0.0, 19))
    law = compiled.law(make_plan(spec.model, 2.0, 1.0, 0.5, DEGREE))
    assert law(0.7, 0.6, 0.1) == law.evaluate(np.array([0.7]), 0.6, 0.1)[0][0]


def test_sympy_and_casadi_agree_on_the_transfer_to_theta_c(spec):
    """tau -> theta_c: sympy's modal sum (symbolic.transfer_theta_c) vs casadi's C (j w I - A)^-1 B."""
    m = spec.model.modes
    expr = transfer_theta_c(*([sp.Float(float(v), 30) for v in arr] for arr in (m.omega, m.zeta, m.dphi0)),
                            sp.Float(spec.model.J, 30))
    f = sp.lambdify(s_sym, expr, "numpy")
    omega = 2 * np.pi * np.logspace(-1, np.log10(300.0), 20)  # 0.1 Hz .. 300 Hz, through the three resonances
    g_sympy = f(1j * omega)
    g_casadi = frequency_response(spec.model, omega)
    # Both are exact formulas in double precision; near the lightly damped resonances (zeta = 1e-4) the
    # linear solve loses |G| / min |terms| ~ a few digits at most, far inside 1e-10.
    assert np.max(np.abs(g_casadi - g_sympy) / np.abs(g_sympy)) < 1e-10


def test_casadi_plan_is_a_trajectory_of_the_casadi_model(spec):
    """d/dt of the SX plan state (casadi AD) equals A x + B tau_d from `dynamics` (eqs. 3, 5, 10, 11)."""
    import casadi as ca

    plan = make_plan(spec.model, 2.2, math.pi, 0.3, DEGREE)
    t = ca.SX.sym("t")
    p = plan_sx(spec.template, t, ca.SX(plan.theta_i), ca.SX(plan.theta_f), ca.SX(plan.T))
    x = ca.vertcat(*p.x)
    dx, _ = dynamics(spec.model)(x, p.tau_d)
    f = ca.Function("f", [t], [ca.jacobian(x, t), dx, x])
    ts = np.linspace(0.01, 2.19, 50)
    lhs, rhs, xs = (np.asarray(v) for v in f.map(ts.size)(ts))
    np.testing.assert_allclose(xs.T, plan.evaluate(ts).x, rtol=0, atol=1e-13 * np.max(np.abs(xs)))
    scale = np.max(np.abs(rhs), axis=1, keepdims=True)
    assert np.max(np.abs(lhs - rhs) / scale) < 1e-9


def test_polynomial_expressions_against_mpmath(spec):
    """P^(m)(s), m = 0..8, of the SX scheme against 50-digit mpmath on the exact monomial coefficients.

    Bound 1e-14 of max |P^(m)|: measured <= 1.8e-15; Horner in monomials of u = s - 1/2 would fail it
    (3e-13), and so would Horner in s (1e-8).
    """
    import casadi as ca
    import mpmath

    poly = spec.template.poly
    order = 2 * spec.model.n + 2
    mono = [sp.Integer(k) for k in poly.monomial()]
    polys = [sp.Poly(list(reversed(mono)), s_sym)]
    for _ in range(order):
        polys.append(polys[-1].diff(s_sym))
    s = np.concatenate([np.linspace(0.0, 1.0, 101), np.random.default_rng(1).random(100)])
    with mpmath.workdps(50):
        ref = np.array([[float(mpmath.polyval([mpmath.mpf(int(c)) for c in p.all_coeffs()], mpmath.mpf(x)))
                         for x in s] for p in polys])
    x = ca.SX.sym("s")
    got = np.array(ca.Function("p", [x], poly_sx(poly, x, order)).map(s.size)(s)).reshape(order + 1, -1)
    err = np.max(np.abs(got - ref), axis=1) / np.max(np.abs(ref), axis=1)
    assert np.all(err < 1e-14), err
    assert got[0, 0] == 0.0 and got[0, 100] == 1.0


def test_factored_polynomial_is_exact(spec):
    """P^(m) = q^(p+1-m) R_m(u): the division left no remainder and matches P's derivative at u = 0 exactly."""
    poly = spec.template.poly
    f = poly.factors
    assert f.p == 9 and len(f.R) == 19
    assert f.R[0] == (Fraction(math.factorial(19), math.factorial(9) ** 2),)  # P' = q^9 / B(10, 10)
    assert [f.exponent(m) for m in (1, 10, 11, 19)] == [9, 0, 0, 0]
    assert f.R[18] == (Fraction(math.factorial(19) * poly.monomial()[19]),)  # P^(19) = 19! a_19, a constant


# --------------------------------------------------------------------------------------- CLI


def test_cli_codegen_writes_builds_and_reports(tmp_path, capsys):
    out = tmp_path / "gen"
    code = main(["codegen", "--preset", "dma", "--modes", "3", "--degree", "19", "--out", str(out), "--build",
                 "--json"])
    assert code == 0
    res = json.loads(capsys.readouterr().out)
    assert res["function"] == FUNCTION and res["inputs"] == list(INPUTS) and res["outputs"] == list(OUTPUTS)
    assert set(res["files"]) == {p.name for p in out.iterdir()} - {"libflexsym_torque.so"}
    assert Path(res["library"]).is_file() and res["smoke"]["status"] == 0
    assert res["smoke"]["max_difference_vs_casadi"] < 1e-15
    assert res["baked"]["degree"] == 19 and res["baked"]["kp"] == 36.25
    assert main(["codegen", "--preset", "dma", "--modes", "3", "--degree", "19", "--out", str(out)]) == 0  # rewrite


@pytest.mark.parametrize("argv, message", [
    (["--degree", "18"], "--degree"),
    (["--degree", "13"], "--degree"),
    (["--kp", "nan"], "--kp"),
    (["--kd", "-1"], "--kd"),
    (["--time", "0"], "--time"),
    (["--modes", "0"], "modes"),
])
def test_cli_codegen_refusals(tmp_path, capsys, argv, message):
    out = tmp_path / "gen"
    assert main(["codegen", "--preset", "dma", "--modes", "3", "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err and "Traceback" not in err
    assert not out.exists()


def test_cli_codegen_refuses_bad_out_folders(tmp_path, capsys):
    afile = tmp_path / "a_file"
    afile.write_text("x")
    foreign = tmp_path / "src"
    foreign.mkdir()
    (foreign / "keep.c").write_text("int x;")
    for out in (afile, foreign):
        assert main(["codegen", "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: --out") and err.count("\n") == 1
    assert afile.read_text() == "x" and [p.name for p in foreign.iterdir()] == ["keep.c"]
    assert main(["codegen"]) == 2 and "--out" in capsys.readouterr().err


@pytest.fixture(scope="module")
def robust(tmp_path_factory):
    """The robust evaluator (shape designed for 1.2 s), generated and compiled."""
    spec = robust_spec(ARM, 1.2, DEGREE)
    out = tmp_path_factory.mktemp("codegen_robust") / "torque"
    generate(spec, out, (0.0, math.pi, 1.2))
    return spec, out, load(build(out))


def test_robust_compiled_equals_python_law(robust):
    # C against PlanLaw on the RobustPlan of the same shape, over motions of other angles and times too: the shape
    # is baked in, the motion is an argument. The same tolerance as the plain evaluator's, 1e-12 of each output's
    # scale + 1e-15: both sum the shape term by Clenshaw on the same exactly computed Chebyshev series
    # (flexsym.planning.robust.shape_series, 1e-15 of scale against 50 digits in tests/test_robust.py).
    spec, _, compiled = robust
    rng = np.random.default_rng(13)
    for _ in range(40):
        theta_i = rng.uniform(-math.pi, math.pi)
        theta_f = theta_i + rng.uniform(-2 * math.pi, 2 * math.pi)
        T = 1.2 if _ < 10 else rng.uniform(0.5, 3.0)
        plan = spec.plan(T, theta_f, theta_i)
        t = T * rng.uniform(-0.3, 1.3, 500)
        t[:4] = T * np.array([0.0, 1.0, 1e-9, 1 - 1e-9])
        p = plan.evaluate(t)
        theta_c, dtheta_c = p.theta_c + rng.normal(0, 2e-3, t.size), p.dtheta_c + rng.normal(0, 0.05, t.size)
        c = compiled.law(plan).evaluate(t, theta_c, dtheta_c)
        ref = PlanLaw(plan, spec.kp, spec.kd, spec.friction, spec.torque_max).evaluate(t, theta_c, dtheta_c)
        grid = plan.evaluate(np.linspace(0, T, 2001))
        s_ref, s_dref = abs(theta_i) + abs(theta_f), np.max(np.abs(grid.dtheta_c))
        s_ff = np.max(np.abs(grid.tau_d)) + spec.friction.Fs + spec.friction.Fv * s_dref
        for name, a, b, scale in zip(OUTPUTS, c, ref, (s_ff + spec.kp * s_ref + spec.kd * s_dref, s_ff, s_ref,
                                                       s_dref), strict=True):
            err = np.max(np.abs(a - b)) / scale
            assert np.max(np.abs(a - b)) <= 1e-12 * scale + 1e-15, (name, T, err)
    # the robust law is a different law: the plain plan's motion is refused, and the shape is not trivial
    with pytest.raises(InputError, match="not for this plan"):
        compiled.law(make_plan(spec.model, 1.2, math.pi, 0.0, DEGREE))
    assert max(map(abs, spec.shape)) > 1e-3


def test_robust_header_documents_the_shape(robust):
    spec, out, compiled = robust
    header = (out / HEADER).read_text()
    assert "robust shape" in header and "T = 1.2 s" in header and "measures nothing beyond theta_c" in header
    assert compiled.info["controller"] == "robust" and compiled.info["design_T"] == 1.2
    assert compiled.info["shape"] == list(spec.shape)
