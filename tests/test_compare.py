"""`flexsym compare` and flexsym.studies.compare: the JSON of every planner, the claims at T = 1.2 s, the minimum time
against the 1/T^2 scaling, the shaped reference, the scaled plant, and the refusals."""

import contextlib
import io
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from flexsym.bench.controllers import RigidLaw
from flexsym.bench.effects import frequency_factor
from flexsym.bench.experiment import experiment
from flexsym.bench.laws import PLANNERS, ROBUST, Move, PlannerTask, ShapedLaw, closed_loop_modes, planner_law
from flexsym.bench.plant import Bench
from flexsym.cli import main
from flexsym.errors import InputError
from flexsym.files.armfile import preset
from flexsym.model.modal import ModalModel
from flexsym.model.modes import compute_modes
from flexsym.paper import KD, KP
from flexsym.planning.ocp import rigid_bound
from flexsym.planning.shapers import multi_mode, shape, shaper_duration, zv
from flexsym.studies.compare import MIN_TIME_TOL, compare, markdown_table, min_time, nominal_peaks

ISSUE_KEYS = {"peak_torque", "rms_torque", "residual_tip_acc_rms", "residual_tip_deflection_peak",
              "peak_tip_deflection", "min_time", "residual_tip_deflection_peak_freq_minus10",
              "residual_tip_deflection_peak_freq_plus10", "compute_s"}
RATE = 4000.0


@pytest.fixture(scope="module")
def fast(tmp_path_factory) -> tuple[dict, str, object]:
    """`flexsym compare --time 1.2 --json --plot DIR` on the dma arm (one run of the whole command, ~10 s)."""
    plots = tmp_path_factory.mktemp("compare") / "plots"
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["compare", "--preset", "dma", "--angle", "180", "--time", "1.2", "--json", "--plot", str(plots)])
    assert code == 0, err.getvalue()
    return json.loads(out.getvalue()), err.getvalue(), plots


@pytest.fixture(scope="module")
def dma_move() -> PlannerTask:
    arm = preset("dma")
    return PlannerTask(ModalModel(compute_modes(arm)), Move(theta_f=math.pi, T=2.2, degree=19), arm.friction)


def test_json_has_every_planner_with_the_issue_keys(fast) -> None:
    d, err, plots = fast
    assert set(d["planners"]) == set(PLANNERS)
    for name, p in d["planners"].items():
        assert ISSUE_KEYS <= set(p), name
        keys = ISSUE_KEYS - {"min_time"} if name in ROBUST else ISSUE_KEYS  # re-designed per bisection step: skipped
        assert all(isinstance(p[k], float) and math.isfinite(p[k]) and p[k] >= 0 for k in keys), name
    assert d["planners"]["polynomial"]["law"]["degree"] == 19
    assert d["planners"]["polynomial_min_degree"]["law"]["degree"] == 15  # 4 n_e + 3, n_e = 3
    # every planner finishes at the same T: a shaper's rigid move is shortened by the shaper's duration
    for name in ("zv", "zvd", "ei"):
        law = d["planners"][name]["law"]
        assert law["rigid_T"] + law["shaper_duration"] == pytest.approx(1.2, abs=1e-12)
    # the limit: 180 deg in 1.2 s needs more than the arm's 1 N m; lifted to 1.2 x the largest nominal feedforward
    largest = max(p["nominal_feedforward_peak"] for p in d["planners"].values())
    assert d["torque_max_lifted"] and d["torque_max_used"] == pytest.approx(1.2 * largest, rel=1e-12)
    assert all(p["peak_torque"] <= d["torque_max_used"] for p in d["planners"].values())
    assert "lifted" in d["torque_max_note"]
    assert sorted(p.name for p in plots.iterdir()) == sorted(d["plots"][i].rsplit("/", 1)[1] for i in range(3))
    assert all(f.stat().st_size > 10_000 for f in plots.iterdir())
    assert err.count("\n") >= len(PLANNERS)  # a progress line per planner, on stderr


def test_polynomial_and_bang_coast_bang_leave_far_less_vibration_than_rigid_pd(fast) -> None:
    # 180 deg in 1.2 s, 8-mode plant with friction, encoder and noise, same PD. The measured residual tip deflection
    # has a floor of ~0.5 mrad (half an encoder count, 0.2 mrad, plus 4 sigma of the tip sensor's 0.1 mrad noise);
    # measured: polynomial 0.63, bang-coast-bang 0.42, rigid_pd 6.1 mrad. Factor 5 at the measured level, factor
    # 20 on the true state (0.14, 0.07 against 6.2 mrad), 3 on the tip acceleration (noise floor 0.05 rad/s^2;
    # 0.41, 0.20 against 1.67).
    p = fast[0]["planners"]
    rigid = p["rigid_pd"]
    for name in ("polynomial", "bang_coast_bang"):
        assert 5 * p[name]["residual_tip_deflection_peak"] <= rigid["residual_tip_deflection_peak"], name
        assert 20 * p[name]["true_residual_tip_deflection_peak"] <= rigid["true_residual_tip_deflection_peak"], name
        assert 3 * p[name]["residual_tip_acc_rms"] <= rigid["residual_tip_acc_rms"], name


def test_bang_coast_bang_peak_is_below_the_polynomials(fast) -> None:
    p = fast[0]["planners"]
    bcb, poly = p["bang_coast_bang"], p["polynomial"]
    assert bcb["peak_torque"] < poly["peak_torque"]  # applied (with PD and friction compensation)
    assert bcb["nominal_peak_torque"] < poly["nominal_peak_torque"]
    assert bcb["nominal_peak_torque"] < p["polynomial_min_degree"]["nominal_peak_torque"]
    # and no planner beats the rigid-body bound 4 J |dtheta| / T^2 with its model torque
    J = preset("dma").J
    for name, r in p.items():
        assert r["nominal_peak_torque"] >= rigid_bound(J, 1.2, 0.0, math.pi) * (1 - 1e-12), name


def test_min_time_of_the_rigid_move_is_the_closed_form(dma_move) -> None:
    # J y_d'' of the degree-7 rest-to-rest polynomial peaks at s = (5 - sqrt 5)/10 with P'' = 7.5132...; the peak is
    # J dtheta P''max / T^2, so T_min = sqrt(J dtheta P''max / tau_max). The bisection must land within its
    # tolerance of it (plus the 4 kHz sampling of the peak: relative 1e-6 of T).
    s = (5 - math.sqrt(5)) / 10
    p2 = 420 * s**2 - 1680 * s**3 + 2100 * s**4 - 840 * s**5
    exact = math.sqrt(dma_move.model.J * math.pi * p2 / 1.0)
    got = min_time("rigid_pd", dma_move, 1.0)
    assert exact - 1e-5 <= got <= exact + MIN_TIME_TOL + 1e-5


def test_min_time_of_the_polynomial_matches_a_dense_scan(dma_move) -> None:
    # An independent reference: scan T on a grid (0.01 s, then 1e-4 s inside the first feasible cell) for the first
    # T whose nominal model peak fits the limit; the bisection must agree within its tolerance plus the grid step.
    limit = 1.0  # the dma arm's torque_max
    got = min_time("polynomial", dma_move, limit)

    def fits(T: float) -> bool:
        return nominal_peaks(planner_law("polynomial", dma_move.at(T)), RATE)[0] <= limit

    coarse = np.round(np.arange(1.5, 3.0, 0.01), 10)
    hi = next(T for T in coarse if fits(T))
    fine = np.round(np.arange(hi - 0.01, hi + 1e-12, 1e-4), 10)
    scan = next(T for T in fine if fits(T))
    assert scan - 1e-4 - MIN_TIME_TOL <= got <= scan + MIN_TIME_TOL
    assert not fits(scan - 1e-4) and fits(got)


def test_shaped_reference_is_the_convolution_of_the_rigid_one() -> None:
    # Independent reference: flexsym.planning.shapers.shape on the sampled rigid reference, exact when the impulse times
    # are on the grid: a ZV shaper at 10 Hz, zeta = 0 has impulses at 0 and 50 ms, on a 1 ms grid.
    J, Tr, dt = 0.07, 0.6, 1e-3
    rigid = RigidLaw(J, Tr, 0.2, 1.5, KP, KD, None)
    shaper = zv(10.0, 0.0)
    law = ShapedLaw(rigid, shaper, KP, KD, None)
    assert law.T == pytest.approx(0.65, abs=1e-15) and law.theta_f == 1.5
    t = np.arange(round(0.8 / dt) + 1) * dt
    r = rigid.reference(t)
    want = shape(np.column_stack([r.theta_c, r.dtheta_c, r.tau_model]), dt, shaper)[: t.size]
    got = law.reference(t)
    np.testing.assert_allclose(got.theta_c, want[:, 0], rtol=0, atol=1e-13)
    np.testing.assert_allclose(got.dtheta_c, want[:, 1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.tau_model, want[:, 2], rtol=0, atol=1e-12)
    assert got.theta_c[-1] == pytest.approx(1.5, abs=1e-15) and got.dtheta_c[-1] == 0.0


def test_shaping_the_closed_loop_modes_cancels_the_linear_loops_vibration() -> None:
    # On a linear bench (the planning modes only, no friction, ideal sensors) the shaped reference drives the PD
    # loop whose modes `closed_loop_modes` computes: a ZV shaper on them must leave (almost) nothing, where the
    # rigid reference rings. The loop in the simulation differs from the model's only by the 300 Hz velocity
    # filter (2.7 deg of lag at the first mode) and the ZOH: a factor 100 is what that allows (measured: 530).
    arm = preset("dma")
    model = ModalModel(compute_modes(arm))
    f, z = closed_loop_modes(model, KP, KD, None)
    assert f.size == model.n + 1 and np.all(np.diff(f) > 0) and np.all((0 < z) & (z < 0.05))
    bench = Bench(arm, arm.modes.count, friction=False, encoder=False, noise=None, torque_max=math.inf)
    T = 1.2
    shaper = multi_mode("zv", f, z)
    rigid = RigidLaw(model.J, T, 0.0, math.pi, KP, KD, None)
    shaped = ShapedLaw(RigidLaw(model.J, T - shaper_duration(shaper), 0.0, math.pi, KP, KD, None), shaper)
    plain = experiment(bench, rigid, theta_i=0.0).outcome
    good = experiment(bench, shaped, theta_i=0.0).outcome
    assert plain.true_residual_tip_deflection_peak > 1e-3
    assert 100 * good.true_residual_tip_deflection_peak <= plain.true_residual_tip_deflection_peak


@pytest.mark.parametrize("name", ["dma", "dma-identified"])
def test_frequency_factor_scales_every_frequency_and_keeps_the_shapes(name: str) -> None:
    arm = preset(name)
    nominal = compute_modes(arm, 8)
    for factor in (0.9, 1.1):
        m = Bench(arm, 8, effects=(frequency_factor(factor),)).model.modes
        np.testing.assert_allclose(m.omega, factor * nominal.omega, rtol=1e-9)
        np.testing.assert_allclose(m.dphi0, nominal.dphi0, rtol=1e-9)
        np.testing.assert_allclose(m.phi_tip, nominal.phi_tip, rtol=1e-9)
        assert m.J == nominal.J


def test_markdown_table_of_a_single_planner() -> None:
    c = compare(preset("dma"), 2.2, math.pi, planners=("rigid_pd",), with_min_time=False)
    lines = markdown_table(c).splitlines()
    assert lines[0].startswith("180 deg in 2.2 s") and "min time" not in lines[0]
    assert lines[2].startswith("| planner | peak torque [N m] |") and lines[4].startswith("| rigid_pd | 0.4")
    header, row = ([c.strip() for c in line.split("|")] for line in (lines[2], lines[4]))
    assert len(row) == len(header) and row[header.index("min time [s]")] == "-"
    assert not c.torque_max_lifted and c.torque_max_used == 1.0  # 0.48 N m fits the arm's 1 N m


def test_library_refusals(dma_move) -> None:
    arm = preset("dma")
    with pytest.raises(InputError, match="planner"):
        planner_law("bogus", dma_move)
    with pytest.raises(InputError, match="^shaper_modes"):
        compare(arm, 1.2, math.pi, shaper_modes="free")
    with pytest.raises(InputError, match="frequency factor"):
        compare(arm, 1.2, math.pi, freq_factors=[0.0])
    with pytest.raises(InputError, match="^plant_modes"):
        compare(arm, 1.2, math.pi, plant_modes=2)


@pytest.mark.parametrize(("argv", "words"), [
    (["--time", "0"], "--time"),
    (["--time", "nan"], "--time"),
    (["--angle", "0"], "--angle"),
    (["--degree", "18"], "--degree"),
    (["--torque-max", "-1"], "--torque-max"),
    (["--window", "0"], "--window"),
    (["--time", "0.3"], "zvd shaper"),  # the closed-loop ZVD lasts 0.49 s
    (["--shaper-modes", "free"], "--shaper-modes"),
])
def test_cli_refusals(capsys, tmp_path, argv: list[str], words: str) -> None:
    plots = tmp_path / "plots"
    assert main(["compare", *argv, "--plot", str(plots), "--json"]) == 2
    captured = capsys.readouterr()
    errors = [line for line in captured.err.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and words in errors[0] and captured.out == ""
    assert not plots.exists()


def test_cli_refuses_a_plot_path_that_is_a_file(tmp_path) -> None:
    target = tmp_path / "taken"
    target.write_text("x")
    argv = ["compare", "--time", "1.2", "--plot", str(target)]
    p = subprocess.run([sys.executable, "-c", "import sys; from flexsym.cli import main; sys.exit(main())", *argv],
                       capture_output=True, text=True)
    assert p.returncode == 2 and p.stdout == ""
    assert p.stderr.count("\n") == 1 and "--plot" in p.stderr and "Traceback" not in p.stderr
    assert target.read_text() == "x"

