"""Tests for the payload-scheduled C evaluator (`flexsym codegen --payload-range`) and the timing report of both
evaluators: C against the Python law on the family's plans, payload status bits, sanitizers, no mutable state, the
operation count, the closed loop, the command. Everything is compiled with gcc in tmp_path."""

from __future__ import annotations

import json
import math
import shutil
import subprocess

import numpy as np
import pytest

from flexsym.bench.controllers import LawController, PlanLaw
from flexsym.bench.laws import make_controller
from flexsym.bench.plant import Bench, simulate
from flexsym.cli import main
from flexsym.codegen import build, generate, load, scheduled_spec, spec_from_arm, torque_function
from flexsym.codegen.expressions import SCHEDULED_INPUTS
from flexsym.codegen.generate import CASADI_NAME, HEADER
from flexsym.codegen.timing import measure, operation_count, stack_report
from flexsym.errors import InputError
from flexsym.files.armfile import preset

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None, reason="needs a C compiler")

ARM = preset("dma").with_modes(3)
DEGREE = 19
RANGE = (0.0, 0.1)
BAD_PAYLOAD, CLAMPED = 0x200, 0x400
SANITIZE = ["-std=c99", "-O1", "-g", "-fno-omit-frame-pointer", "-fsanitize=address,undefined",
            "-fno-sanitize-recover=all", "-Wall", "-Wextra", "-Werror", "-pedantic"]
BAD_INPUT_C = r"""
#include <math.h>
#include <stdio.h>
#include "flexsym_torque.h"
/* Every bad argument alone, then payloads out of range; prints status and outputs per line. */
int main(void) {
  double good[7] = {1.1, 0.0, 3.14, 2.2, 0.05, 1.5, 0.3}, out[4], bad[3] = {NAN, INFINITY, -INFINITY};
  double far[4] = {-1.0, -1e-300, 0.1000001, 1e300};
  int i, j, k;
  for (i = 0; i < 7; ++i)
    for (j = 0; j < 3; ++j) {
      double a[7];
      for (k = 0; k < 7; ++k) a[k] = good[k];
      a[i] = bad[j];
      k = flexsym_torque_eval(a[0], a[1], a[2], a[3], a[4], a[5], a[6], out);
      printf("%d %g %g %g %g\n", k, out[0], out[1], out[2], out[3]);
    }
  for (j = 0; j < 4; ++j) {
    k = flexsym_torque_eval(good[0], good[1], good[2], good[3], far[j], good[5], good[6], out);
    printf("%d %.17g\n", k, out[1]);
  }
  return 0;
}
"""


@pytest.fixture(scope="module")
def spec():
    return scheduled_spec(ARM, RANGE, DEGREE)


@pytest.fixture(scope="module")
def folder(spec, tmp_path_factory):
    out = tmp_path_factory.mktemp("codegen_scheduled") / "torque"
    generate(spec, out)
    return out


@pytest.fixture(scope="module")
def compiled(folder):
    return load(build(folder))


def test_scheduled_c_matches_the_python_law_on_the_family(spec, compiled):
    # 60 motions x 400 samples, each at a random payload of the range (and its ends): the C against PlanLaw on the
    # family's Plan at that payload. The tolerance is 1e-12 of each output's scale in the motion + 1e-15, as for the
    # fixed evaluator (tests/test_codegen.py): both sum the same interpolants (Chebyshev sums, then the operators)
    # in another order, and the outputs are sums of terms up to their scale.
    rng = np.random.default_rng(21)
    fr = spec.friction
    for k in range(60):
        theta_i = rng.uniform(-math.pi, math.pi)
        theta_f = theta_i + rng.uniform(-math.pi, math.pi)
        T = rng.uniform(1.0, 4.0)
        mp = (0.0, 0.1)[k] if k < 2 else rng.uniform(*RANGE)
        plan = spec.plan(T, theta_f, theta_i, mp)
        t = T * rng.uniform(-0.3, 1.3, 400)
        t[:4] = T * np.array([0.0, 1.0, 1e-9, 1 - 1e-9])
        p = plan.evaluate(t)
        theta_c, dtheta_c = p.theta_c + rng.normal(0, 2e-3, t.size), p.dtheta_c + rng.normal(0, 0.05, t.size)
        c = compiled.law(plan).evaluate(t, theta_c, dtheta_c)
        ref = PlanLaw(plan, spec.kp, spec.kd, fr, spec.torque_max).evaluate(t, theta_c, dtheta_c)
        grid = plan.evaluate(np.linspace(0, T, 2001))
        s_ref, s_dref = abs(theta_i) + abs(theta_f), np.max(np.abs(grid.dtheta_c))
        s_ff = np.max(np.abs(grid.tau_d)) + fr.Fs + fr.Fv * s_dref
        scales = (s_ff + spec.kp * s_ref + spec.kd * s_dref, s_ff, s_ref, s_dref)
        for a, b, scale in zip(c, ref, scales, strict=True):
            assert np.max(np.abs(a - b)) <= 1e-12 * scale + 1e-15, (k, mp, np.max(np.abs(a - b)) / scale)


def test_payload_status_bits(compiled):
    good = [1.1, 0.0, math.pi, 2.2, 0.05, 1.5, 0.3]
    out, status = compiled.eval1(*good)
    assert status == 0 and out[0] != 0.0
    bits = [0x01, 0x02, 0x04, 0x08, BAD_PAYLOAD, 0x10, 0x20]  # the fixed evaluator's bits keep their meaning
    for i, bit in enumerate(bits):
        for bad in (math.nan, math.inf, -math.inf):
            args = list(good)
            args[i] = bad
            assert compiled.eval1(*args) == ((0.0, 0.0, 0.0, 0.0), bit), (SCHEDULED_INPUTS[i], bad)
    # Out of range: evaluated at the nearest end, flagged, outputs kept (a warning bit).
    for mp, end in ((-0.5, 0.0), (-1e-300, 0.0), (0.1 + 1e-12, 0.1), (1e300, 0.1)):
        got, st = compiled.eval1(*good[:4], mp, *good[5:])
        assert st == CLAMPED and got == compiled.eval1(*good[:4], end, *good[5:])[0]
    assert compiled.eval1(1.1, 0.0, math.pi, 0.0, 5.0, 1.5, 0.3) == ((0.0, 0.0, 0.0, 0.0), 0x40 | CLAMPED)
    with pytest.raises(InputError, match="scheduled for payloads"):
        compiled.law(scheduled_spec(ARM, (0.0, 0.2), DEGREE).plan(2.2, 1.0, 0.0, 0.15))


def test_sanitizers_and_bad_inputs_in_c(folder, tmp_path):
    (tmp_path / "bad.c").write_text(BAD_INPUT_C)
    exe = tmp_path / "bad"
    subprocess.run(["gcc", *SANITIZE, "-I", str(folder), "-o", str(exe), str(tmp_path / "bad.c"),
                    str(folder / "flexsym_torque.c"), str(folder / f"{CASADI_NAME}.c"), "-lm"], check=True)
    done = subprocess.run([str(exe)], capture_output=True, text=True)
    assert done.returncode == 0 and "runtime error" not in done.stderr, done.stderr
    lines = done.stdout.splitlines()
    bits = [0x01, 0x02, 0x04, 0x08, BAD_PAYLOAD, 0x10, 0x20]
    assert [int(x.split()[0]) for x in lines[:21]] == [bits[i // 3] for i in range(21)]
    assert {tuple(x.split()[1:]) for x in lines[:21]} == {("0", "0", "0", "0")}
    assert [int(x.split()[0]) for x in lines[21:]] == [CLAMPED] * 4
    assert lines[21].split()[1] == lines[22].split()[1] and lines[23].split()[1] == lines[24].split()[1]
    run = subprocess.run(["make", "-s", "-C", str(folder), "sanitize"], capture_output=True, text=True)
    assert run.returncode == 0 and "runtime error" not in run.stderr, run.stderr
    assert "0 with a non-zero status" in run.stderr


def test_scheduled_code_is_self_contained_without_mutable_state(folder, tmp_path):
    objs = []
    for name in ("flexsym_torque.c", f"{CASADI_NAME}.c"):
        text = (folder / name).read_text()
        assert "malloc" not in text and not any(w in text for w in ("static double", "static casadi_real"))
        obj = tmp_path / (name + ".o")
        subprocess.run(["gcc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic", "-c", str(folder / name),
                        "-o", str(obj)], check=True, capture_output=True)
        objs.append(str(obj))
    syms = subprocess.run(["nm", *objs], check=True, capture_output=True, text=True).stdout.split("\n")
    kinds = [line.split()[-2] for line in syms if len(line.split()) >= 2]
    assert not set(kinds) & set("BbDdCcGgSs"), "writable data or bss in the generated code"
    assert {line.split()[-1] for line in syms if line.split()[:1] == ["U"]} <= {"flexsym_torque"}
    header = (folder / HEADER).read_text()
    assert "double T, double Mp, double theta_c" in header and "#define FLEXSYM_TORQUE_PAYLOAD_MAX 0.1" in header


def test_closed_loop_with_the_scheduled_c_reproduces_the_python_run(spec, compiled):
    # The bench carrying the true payload; the law given that payload: C and Python run the same loop.
    mp = 0.083
    plan = spec.plan(1.2, math.radians(30), 0.0, mp)
    bench = Bench(plan.model.modes.arm)
    python = simulate(bench, make_controller("ff+fc+pd", plan, bench.arm), 1.6, seed=5)
    c_run = simulate(bench, LawController(compiled.law(plan), 4000.0, name="C"), 1.6, seed=5)
    assert np.max(np.abs(c_run.theta_c_true - python.theta_c_true)) <= 1e-9
    assert abs(python.theta_c_true[-1] - math.radians(30)) < 0.01


@pytest.mark.parametrize("scheduled", [False, True])
def test_operation_count_is_the_straight_line_code(spec, folder, tmp_path, scheduled):
    # Every statement of casadi's function is one instruction of the Function: operations + constants + argument loads
    # + result stores = its instruction count, and there is no loop.
    if scheduled:
        s, where = spec, folder
    else:
        s, where = spec_from_arm(ARM, DEGREE), tmp_path / "fixed"
        generate(s, where)
    ops = operation_count((where / f"{CASADI_NAME}.c").read_text())
    f = torque_function(s)
    assert ops["total"] + ops["constants"] + ops["loads"] + ops["stores"] == f.n_instructions()
    assert ops["loads"] == len(s.inputs) and ops["stores"] == 4
    assert ops["by_kind"]["multiply"] > 100 and ops["by_kind"].get("other", 0) == 0
    with pytest.raises(ValueError, match="loop"):
        operation_count("static int casadi_f0(int x) {\n  for (;;) {}\n}")


@pytest.mark.parametrize("scheduled", [False, True])
def test_no_recursion_and_a_bounded_stack(spec, folder, tmp_path, scheduled):
    if not scheduled:
        folder = tmp_path / "fixed"
        generate(spec_from_arm(ARM, DEGREE), folder)
    s = stack_report(folder)
    assert not s["recursive"] and s["all_static"]
    assert s["worst_stack_bytes"] == s["frames"]["flexsym_torque_eval"] + s["frames"]["flexsym_torque"] < 4096
    # the same report on a recursive function (two calls: -O2 cannot turn it into a loop)
    fake = tmp_path / "fake"
    fake.mkdir()
    (fake / "flexsym_torque.c").write_text("int flexsym_torque_eval(int n);\nint flexsym_torque_eval(int n) "
                                           "{ return n < 2 ? n : flexsym_torque_eval(n - 1) "
                                           "+ flexsym_torque_eval(n - 2); }\n")
    (fake / f"{CASADI_NAME}.c").write_text("int flexsym_torque_unused(void);\nint flexsym_torque_unused(void) "
                                           "{ return 0; }\n")
    assert stack_report(fake)["recursive"]


def test_measured_latency(folder):
    m = measure(folder, calls=20_000)
    assert m["calls"] == 20_000 and 0 < m["median_ns"] <= m["p999_ns"] <= m["max_ns"] and m["timer_ns"] >= 0


# --------------------------------------------------------------------------------------- CLI


def test_cli_codegen_payload_range_report(tmp_path, capsys):
    out = tmp_path / "gen"
    assert main(["codegen", "--preset", "dma", "--modes", "3", "--degree", "19", "--payload-range", "0:0.1",
                 "--out", str(out), "--report", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["inputs"] == list(SCHEDULED_INPUTS) and res["baked"]["payload"]["range"] == [0.0, 0.1]
    assert res["smoke"]["status"] == 0 and res["smoke"]["max_difference_vs_casadi"] < 1e-15
    t = res["timing"]
    assert t["ops"] > t["ops_casadi"]["total"] > 0 and 0 < t["p999_ns"] <= t["max_ns"] and t["calls"] == 10**6
    assert t["stack_bytes"] > 0 and t["recursive"] is False
    assert "--payload-range 0:0.1" in (out / HEADER).read_text()
    assert main(["codegen", "--preset", "dma", "--modes", "3", "--out", str(tmp_path / "fixed"), "--report"]) == 0
    text = capsys.readouterr().out
    assert "operations per call" in text and "99.9th percentile" in text and "250 us tick" in text


@pytest.mark.parametrize("argv, message", [
    (["--payload-range", "0.1:0"], "--payload-range"),
    (["--payload-range", "x"], "--payload-range"),
    (["--payload-range", "0:0.1", "--planner", "polynomial_robust"], "--payload-range"),
    (["--payload-range", "0:0.1", "--time", "0"], "--time"),
])
def test_cli_codegen_payload_range_refusals(tmp_path, capsys, argv, message):
    out = tmp_path / "gen"
    assert main(["codegen", "--preset", "dma", "--modes", "3", "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err and "Traceback" not in err
    assert not out.exists()
