"""The law table (flexsym.bench.laws): one registry, one spelling, read by fx.plan, `flexsym plan`, simulate,
compare and the robustness maps."""

import json
import math

import numpy as np
import pytest

import flexsym as fx
from flexsym.bench.laws import FEEDBACK, LAWS, PLANNERS, Move, PlannerTask, canonical, make_controller, planner_law
from flexsym.cli import main
from flexsym.model.modal import ModalModel
from flexsym.model.modes import compute_modes
from flexsym.planning.plan import Plan

ARM = fx.preset("dma")


def test_one_table_lists_every_planner_with_what_it_can_do() -> None:
    assert fx.PLANNERS == PLANNERS == tuple(LAWS)
    assert set(PLANNERS) == {"polynomial", "polynomial_min_degree", "polynomial_robust", "bang_coast_bang",
                             "bang_coast_bang_robust", "rigid_pd", "zv", "zvd", "ei"}
    for name, entry in LAWS.items():
        d = entry.describe()
        assert d["name"] == name and d["closed_loop"] and isinstance(d["plan"], bool)
        assert d["c_evaluator"] <= d["plan"]  # the C evaluator is generated from a plan of eq. (11)
    assert {n for n, e in LAWS.items() if e.makes_plan} == {"polynomial", "polynomial_min_degree",
                                                             "polynomial_robust"}


def test_fx_plan_makes_the_robust_plan_of_the_table() -> None:
    robust = fx.plan(ARM, math.pi, 0.8, planner="polynomial_robust")
    assert isinstance(robust, Plan)
    model = ModalModel(compute_modes(ARM))
    task = PlannerTask(model, Move(theta_f=math.pi, T=0.8), ARM.friction)
    same = planner_law("polynomial_robust", task).plan
    t = np.linspace(0.0, 0.8, 101)
    # the same function on the same inputs: any difference would be a second code path
    np.testing.assert_allclose(robust.tau_d(t), same.tau_d(t), rtol=0, atol=1e-12 * robust.peak_torque)
    assert robust.tau_d(np.array([0.0, 0.8])) == pytest.approx([0.0, 0.0], abs=1e-9 * robust.peak_torque)
    # the default is the paper's planner, bit for bit the plan of make_plan (same call)
    plain = fx.plan(ARM, math.pi, 2.2, degree=19)
    assert isinstance(plain, Plan) and plain.degree == 19


@pytest.mark.parametrize("name", ["rigid_pd", "zvd"])
def test_planners_without_a_plan_return_their_references(name: str) -> None:
    move = fx.plan(ARM, math.pi / 2, 1.5, planner=name)
    assert isinstance(move, fx.PlannedMove) and move.planner == name
    t = np.array([0.0, move.T, move.T + 0.5])
    # rest to rest: the reference starts at theta_i, ends at theta_f, at rest, with no torque
    np.testing.assert_allclose(move.theta_c_ref(t), [0.0, math.pi / 2, math.pi / 2], atol=1e-12)
    np.testing.assert_allclose(move.theta_c_dot_ref(t), 0.0, atol=1e-12)
    np.testing.assert_allclose(move.tau_d(t), 0.0, atol=1e-12)
    assert move.peak_torque(4000.0) > 0


def test_unknown_names_are_refused_and_old_spellings_warned(capsys) -> None:
    with pytest.raises(fx.InputError, match=r"planner: unknown planner 'nope' \(known: polynomial,"):
        fx.plan(ARM, math.pi, 2.2, planner="nope")
    assert canonical("polynomial-robust") == "polynomial_robust"
    assert "deprecated" in capsys.readouterr().err
    plan = fx.plan(ARM, math.pi, 2.2, degree=19)
    old = make_controller("rigid-pd", plan, ARM)
    assert old.name == "rigid_pd" and "'rigid-pd' is deprecated" in capsys.readouterr().err
    assert make_controller("robust", plan, ARM).name == "polynomial_robust"
    for level in FEEDBACK:
        assert make_controller(level, plan, ARM).name == level


def test_cli_plan_takes_a_planner(tmp_path, capsys) -> None:
    out = tmp_path / "robust.csv"
    assert main(["plan", "--preset", "dma", "--time", "0.8", "--planner", "polynomial_robust", "--out", str(out),
                 "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["peak_torque"] == pytest.approx(fx.plan(ARM, math.pi, 0.8, planner="polynomial_robust").peak_torque,
                                             rel=1e-9)
    assert out.read_text().splitlines()[0].startswith("t,tau_d,")
    shaped = tmp_path / "zvd.csv"
    assert main(["plan", "--preset", "dma", "--time", "1.5", "--planner", "zvd", "--out", str(shaped),
                 "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["planner"] == "zvd" and d["T"] == pytest.approx(1.5)
    rows = np.loadtxt(shaped, delimiter=",", skiprows=1)
    assert rows.shape[1] == 4 and rows[-1, 2] == pytest.approx(math.pi, abs=1e-12)


def test_cli_refuses_an_unknown_planner_in_one_line(capsys) -> None:
    assert main(["plan", "--preset", "dma", "--planner", "nope"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: --planner: unknown planner 'nope'")
    assert main(["simulate", "--preset", "dma", "--controller", "pid"]) == 2
    assert capsys.readouterr().err.startswith("error: --controller: unknown controller 'pid'")


def test_cli_simulate_accepts_an_old_spelling_with_a_deprecation_line(capsys) -> None:
    args = ["simulate", "--preset", "dma", "--time", "1.5", "--window", "0.2", "--torque-max", "5", "--json"]
    assert main([*args, "--controller", "rigid-pd"]) == 0
    captured = capsys.readouterr()
    assert "deprecated" in captured.err and "rigid_pd" in captured.err
    assert main([*args, "--controller", "rigid_pd"]) == 0
    assert json.loads(capsys.readouterr().out) == json.loads(captured.out)


def test_codegen_takes_planners_with_a_c_evaluator(capsys) -> None:
    import argparse

    from flexsym.cli.codegen import C_PLANNERS, _planner

    assert C_PLANNERS == tuple(n for n, e in LAWS.items() if e.c_evaluator)
    assert _planner(argparse.Namespace(controller="robust", planner="polynomial")) == "polynomial_robust"
    assert "--controller robust is deprecated" in capsys.readouterr().err
    assert main(["codegen", "--preset", "dma", "--planner", "zvd", "--out", "unused"]) == 2
    assert "zvd has no C evaluator" in capsys.readouterr().err
