"""Tests for flexsym.planning.family: payload-scheduled plans against exact plans, the bound, no mode computation in
`at`, refusals, and `flexsym plan --payload-range`."""

from __future__ import annotations

import importlib
import json
import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from flexsym.bench.laws import make_controller
from flexsym.cli import main
from flexsym.errors import InputError
from flexsym.files.armfile import preset
from flexsym.model.arm import Payload
from flexsym.model.modal import ModalModel
from flexsym.model.modes import compute_modes
from flexsym.planning.family import BOUNDED, DEGREES, TOL, check_family, plan_family
from flexsym.planning.plan import Plan, make_plan, summary

ARM = preset("dma").with_modes(3)
RANGE = (0.0, 0.1)


@pytest.fixture(scope="module")
def family():
    return plan_family(ARM, math.pi, 2.2, RANGE, check=0)


def test_family_matches_exact_plans_within_its_bound_at_100_random_payloads(family):
    # The done-when of issue 21: the bound (estimated against the interpolant of twice the degree) holds at 100
    # payloads drawn independently of the interpolation points, and it is within the default 1e-6 of the peak torque
    # and of the move.
    check = check_family(family, np.random.default_rng(21).uniform(*RANGE, 100))
    for name in BOUNDED:
        assert check.errors[name] <= family.bound[name], (name, check.errors[name], family.bound[name])
        assert family.bound[name] <= TOL
    assert family.chebyshev_degree in DEGREES


def test_the_degree_is_the_one_needed(family):
    # The next lower degree tried misses the tolerance: the family is not larger than it has to be.
    lower = DEGREES[DEGREES.index(family.chebyshev_degree) - 1]
    coarse = plan_family(ARM, math.pi, 2.2, RANGE, chebyshev_degree=lower, check=0)
    assert max(coarse.bound.values()) > TOL


def test_bound_is_tight_where_the_interpolation_error_is_well_above_rounding():
    # At degree 4 the errors (1e-7 .. 1e-5) are far above rounding: the bound holds at random payloads and is not
    # vacuous (within 10x of the worst error met).
    coarse = plan_family(ARM, math.pi, 2.2, RANGE, chebyshev_degree=4, check=30, seed=4)
    for name in BOUNDED:
        assert coarse.check.errors[name] <= coarse.bound[name] <= 10 * coarse.check.errors[name], name


def test_at_an_interpolation_node_is_the_exact_plan(family):
    # At a Chebyshev-Lobatto point the interpolant reproduces the data: the plan there is the exact plan to rounding,
    # which checks that every array lands in its place (modes, design output, operators).
    d = family.chebyshev_degree
    x = math.cos(math.pi * 3 / d)
    mp = RANGE[0] + 0.5 * (x + 1) * (RANGE[1] - RANGE[0])
    got = family.at(mp)
    exact = make_plan(ModalModel(compute_modes(replace(ARM, payload=Payload(mp, 0.0)))), 2.2, math.pi, 0.0)
    t = np.linspace(0, 2.2, 501)
    # rounding of the Chebyshev sums: a few eps of each coefficient's size (the coefficients decay fast)
    np.testing.assert_allclose(got.tau_d(t), exact.tau_d(t), rtol=0, atol=1e-13 * exact.peak_torque)
    np.testing.assert_allclose(got.model.modes.omega, exact.model.modes.omega, rtol=1e-13)
    np.testing.assert_allclose(got.model.modes.coeffs, exact.model.modes.coeffs, rtol=0,
                               atol=1e-13 * np.max(np.abs(exact.model.modes.coeffs)))
    np.testing.assert_allclose(got.output.c, exact.output.c, rtol=1e-12)
    assert got.model.modes.arm.payload == Payload(mp, 0.0) and got.model.J == pytest.approx(exact.model.J, rel=1e-15)


def test_at_returns_a_plan_without_computing_modes(family, monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("mode computation")

    modes_module = importlib.import_module("flexsym.model.modes")
    family_module = importlib.import_module("flexsym.planning.family")
    for module, name in ((modes_module, "compute_modes"), (modes_module, "roots"), (modes_module, "_beam_roots"),
                         (modes_module, "_normalised_coeffs"), (family_module, "compute_modes")):
        monkeypatch.setattr(module, name, refuse)
    plan = family.at(0.0371)
    assert type(plan) is Plan
    t = np.linspace(-0.1, 2.4, 301)
    p = plan.evaluate(t)
    assert np.array_equal(plan.tau_d(t), p.tau_d) and np.array_equal(plan.theta_c_ref(t), p.theta_c)
    assert plan.tau_rate(t).shape == t.shape and plan.peak_torque > 0
    assert summary(plan)["modes"] == 3
    law = make_controller("ff+fc+pd", plan, plan.model.modes.arm).law
    assert np.all(np.isfinite(law.evaluate(t, p.theta_c, p.dtheta_c)[0]))
    other = family.at(0.09, T=1.7, theta_f=-1.0, theta_i=0.5)
    assert (other.T, other.theta_f, other.theta_i) == (1.7, -1.0, 0.5)
    with pytest.raises(AssertionError, match="mode computation"):
        compute_modes(ARM)  # the patch is live


def test_payload_inertia_range():
    fam = plan_family(ARM, 1.0, 2.0, (0.02, 0.08), jp=(1e-5, 4e-5), check=10)
    assert fam.at(0.05).model.modes.arm.payload == Payload(0.05, pytest.approx(2.5e-5, rel=1e-12))
    for name in BOUNDED:
        assert fam.check.errors[name] <= fam.bound[name] <= TOL


def test_elastic_joint_arm_family():
    # The interpolated Modes are of the arm's own class (here JointModes, with the rotor's data): the same check.
    arm = preset("dma-joint")
    fam = plan_family(arm, 1.0, 2.5, (0.0, 0.05), check=10)
    assert type(fam.at(0.01).model.modes) is type(compute_modes(arm))
    for name in BOUNDED:
        assert fam.check.errors[name] <= fam.bound[name] <= TOL


@pytest.mark.parametrize("kwargs, param", [
    ({"payload": (0.1, 0.0)}, "payload"),
    ({"payload": (-0.1, 0.1)}, "payload"),
    ({"payload": (0.0, math.nan)}, "payload"),
    ({"payload": "0:0.1"}, "payload"),
    ({"jp": (0.0, -1.0)}, "jp"),
    ({"tol": 0.0}, "tol"),
    ({"chebyshev_degree": 0}, "chebyshev_degree"),
    ({"check": -1}, "check"),
    ({"T": 0.0}, "T"),
    ({"theta_f": 0.0}, "theta_f"),
    ({"degree": 18}, "degree"),
])
def test_refusals_name_the_parameter(kwargs, param):
    args = {"payload": RANGE, "T": 2.2, "theta_f": math.pi, "check": 0} | kwargs
    with pytest.raises(InputError) as info:
        plan_family(ARM, args.pop("theta_f"), args.pop("T"), args.pop("payload"), **args)
    assert info.value.param == param


def test_refuses_identified_frequencies_and_payloads_outside_the_range(family):
    identified = preset("dma-identified")
    with pytest.raises(InputError, match="modes.frequencies_hz"):
        plan_family(identified, math.pi, 2.2, RANGE, check=0)
    for mp in (-1e-9, 0.1 + 1e-9, math.nan, "0.05"):
        with pytest.raises(InputError) as info:
            family.at(mp)
        assert info.value.param == "mp"


def test_the_manual_pages_python_example_runs():
    # docs/payload-scheduling.md: the example runs as written, and the degree it states is the one chosen.
    page = (Path(__file__).resolve().parent.parent / "docs" / "payload-scheduling.md").read_text(encoding="utf-8")
    block = re.search(r"^```python\n(.*?)^```", page, re.S | re.M).group(1)
    scope: dict = {}
    exec(compile(block, "docs/payload-scheduling.md", "exec"), scope)
    stated = int(re.search(r"family.chebyshev_degree\s+# (\d+) here", block).group(1))
    assert scope["family"].chebyshev_degree == stated and type(scope["plan"]) is Plan


# --------------------------------------------------------------------------------------- CLI


def test_cli_plan_payload_range(tmp_path, capsys):
    png = tmp_path / "family.png"
    assert main(["plan", "--preset", "dma", "--payload-range", "0:0.1", "--plot", str(png), "--json"]) == 0
    captured = capsys.readouterr()
    res = json.loads(captured.out)
    assert res["payload_range"] == [0.0, 0.1] and res["chebyshev_degree"] in DEGREES
    # 0.1 kg at the tip raises J by 58 %: the paper's move no longer fits the 1 N m actuator there
    assert res["exceeds_torque_max"] and res["peak_torque_range"][1] > 1.0 > res["peak_torque_range"][0]
    assert "exceeds the arm's torque_max" in captured.err
    assert max(res["bound"].values()) <= TOL and res["check"]["payloads"] > 0
    assert all(res["check"]["errors"][k] <= res["bound"][k] for k in BOUNDED)
    assert res["frequencies_hz"]["hi"][0] < res["frequencies_hz"]["lo"][0]  # a heavier tip lowers the first mode
    assert png.stat().st_size > 10_000


@pytest.mark.parametrize("argv", [
    ["--payload-range", "0.1:0"],
    ["--payload-range", "abc"],
    ["--payload-range", "0:nan"],
    ["--payload-range", "-1:1"],
    ["--payload-range", "0:0.1:0.2"],
    ["--payload-range", "0:0.1", "--out", "x.csv"],
    ["--payload-range", "0:0.1", "--planner", "zv"],
])
def test_cli_plan_payload_range_refusals(tmp_path, capsys, monkeypatch, argv):
    monkeypatch.chdir(tmp_path)
    assert main(["plan", "--preset", "dma", *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert ("--payload-range" in err) or ("--out" in err)
    assert not (tmp_path / "x.csv").exists()
