"""`flexsym calibrate` (issue 22): the free decay of rest-to-rest records, the folded diagnosis, the box and its grid,
the certification and its check off the grid, the files and the refusals of the command line."""

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from flexsym.bench.effects import parse_effect
from flexsym.bench.experiment import Move, experiment, simulated_record
from flexsym.bench.laws import PLANNERS, planner_law
from flexsym.bench.plant import Bench
from flexsym.cli import main
from flexsym.errors import InputError
from flexsym.files.armfile import load_arm, preset, preset_toml
from flexsym.files.record import Record, write_record
from flexsym.model.arm import stiffer
from flexsym.studies.calibrate import Box, ModeEstimate, calibrate, fold_effects, law_table, uncertainty_box
from flexsym.studies.compare import planner_task
from flexsym.studies.identify.free_decay import free_decay, held_model, held_windows
from flexsym.studies.robustness import variant_effects

STIFF = 1.1  #: the bench's beam is 10 % stiffer than the arm file says
MOVES = (Move(theta_i=0.0, theta_f=math.pi, T=2.2), Move(theta_i=math.pi, theta_f=math.pi / 3, T=1.8),
         Move(theta_i=math.pi / 3, theta_f=-math.pi / 3, T=1.5))


@pytest.fixture(scope="module")
def arm():
    return preset("dma")


@pytest.fixture(scope="module")
def truth(arm):
    return stiffer(arm, STIFF)


@pytest.fixture(scope="module")
def slew(arm):
    """180 deg in 2.2 s planned with the arm file, run on the bench of the stiffer beam, 1 s of rest after."""
    return simulated_record(arm, MOVES[0], (parse_effect(f"beam_stiffness:factor={STIFF}"),), seed=0, window=1.0)


def test_free_decay_finds_the_clamped_modes_of_the_true_beam(arm, truth, slew):
    decay = free_decay([slew], (1.5, 100.0))
    assert decay.windows and decay.windows[0].source == slew.source
    true_hz = held_model(truth).clamped_hz
    declared_hz = held_model(arm).clamped_hz
    for f, s in zip(decay.frequencies_hz, decay.frequencies_std, strict=True):
        j = int(np.argmin(np.abs(true_hz / f - 1)))
        # 1 %: a fifth of the 4.9 % the 10 % stiffness moves every frequency by, so the declared beam fails it
        # (the stick-slip within one encoder count biases the first clamped mode by a few tenths of a percent)
        assert abs(f / true_hz[j] - 1) < 0.01
        assert abs(f / declared_hz[j] - 1) > 0.03
        assert 0 < s < 0.01 * f
    carried = held_model(arm).carry_over(decay)
    ratios = [c[0] for c in carried if c is not None]
    assert ratios  # the declared arm's modes, as the decay sees them: all sqrt(1.1) higher, to the 1 % above
    assert all(abs(r / math.sqrt(STIFF) - 1) < 0.01 for r in ratios)


def test_a_record_that_never_holds_still_reveals_nothing(arm):
    short = simulated_record(arm, MOVES[2], seed=3, window=0.2)
    assert held_windows(short) == []
    with pytest.raises(InputError, match="no record reveals a mode.*never held"):
        free_decay([short])


@pytest.mark.parametrize("effect", ["beam_stiffness:factor=1.1", "tip_payload:Mp=0.05", "hub_inertia:factor=0.9",
                                    "link_mass:factor=1.05"])
def test_folded_effects_give_the_modes_the_effect_gives(arm, effect):
    s = parse_effect(effect)
    with_table = replace(arm, effects={s.name: dict(s.values)})
    folded = fold_effects(with_table)
    assert folded.effects == {}
    bench = Bench(arm, 3, effects=(s,)).model.modes  # the bench's modes with the effect applied
    mine = Bench(folded, 3).model.modes
    # both re-compute the same beam model: equal to its root finder's tolerance
    assert np.allclose(mine.frequencies_hz, bench.frequencies_hz, rtol=1e-9)
    assert math.isclose(mine.J, bench.J, rel_tol=1e-12)


def test_the_grid_holds_the_box_and_none_of_its_corners():
    box = Box((0.95, 1.04), (0.0, 0.05), (0.75, 1.25))
    grid = np.array(box.grid())
    corners = np.array(box.corners())
    assert len(corners) == 8
    for axis in range(3):  # the grid reaches past the box on every side (the payload not below 0)
        assert grid[:, axis].min() <= corners[:, axis].min() and grid[:, axis].max() > corners[:, axis].max()
    assert not any(np.all(np.isclose(grid, c), axis=1).any() for c in corners)
    inside = np.array(box.random(20, seed=1))
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    assert np.all((inside >= lo) & (inside <= hi))


def test_the_box_takes_the_floor_or_three_sigma_whichever_is_wider():
    tight = ModeEstimate(1, 10.0, 1.001, 0.001, 0.01, 0.001, "free decay")
    wide = ModeEstimate(2, 30.0, 0.99, 0.02, 0.01, 0.001, "free decay")
    assert uncertainty_box([tight], None).freq == pytest.approx((0.97, 1.03))
    box = uncertainty_box([tight, wide], (0.1, 0.3))
    assert box.freq == pytest.approx((0.99 - 0.06, 0.99 + 0.06))
    assert box.payload == pytest.approx((0.0, 0.2))


def test_identified_modes_that_all_sit_off_the_model_set_the_stiffness():
    from flexsym.studies.calibrate import _stiffness_from_modes

    off = [ModeEstimate(i, f, 1.04, 0.002, 0.01, 0.001, "free decay") for i, f in ((2, 36.0), (3, 72.0))]
    prior = ModeEstimate(1, 14.0, 1.0, 0.01, 1e-4, None, "prior: the declared arm")
    assert _stiffness_from_modes([prior, *off]) == pytest.approx(1.04**2)
    split = [off[0], replace(off[1], ratio=0.97)]  # one up, one down: no single stiffness explains them
    assert _stiffness_from_modes(split) is None
    close = [replace(m, ratio=1.003) for m in off]  # within 3 sigma and STIFFNESS_MIN: EI stays
    assert _stiffness_from_modes(close) is None


def test_every_planner_of_the_law_table_is_certified_by_default():
    assert [e.name for e in law_table()] == list(PLANNERS)


@pytest.fixture(scope="module")
def cli_run(arm, slew, tmp_path_factory):
    d = tmp_path_factory.mktemp("calibrate")
    write_record(slew, d / "slew.csv")
    (d / "dma.toml").write_text(preset_toml("dma"))
    out = d / "out"
    argv = ["calibrate", str(d / "slew.csv"), "--arm", str(d / "dma.toml"), "--angle", "90", "--planners",
            "polynomial,rigid_pd", "--out", str(out), "--codegen", "--json"]
    return d, out, argv


def test_calibrate_one_slew_certifies_and_writes_the_plan(cli_run, capsys, truth):
    d, out, argv = cli_run
    assert main(argv) == 0
    r = json.loads(capsys.readouterr().out)
    # the diagnosis' beam stiffness, folded into EI: within 1 % of the truth
    assert r["diagnosis"]["effect"] == "beam_stiffness"
    assert abs(r["calibrated_arm"]["EI_over_declared"] / STIFF - 1) < 0.01
    cal = load_arm(out / "arm.toml")
    assert math.isclose(cal.beam.EI, r["calibrated_arm"]["EI"], rel_tol=1e-12)
    assert r["planner"] in ("polynomial", "rigid_pd")
    target = r["target"]
    assert r["worst_case_residual"] <= target and r["check_worst_case_residual"] <= target
    assert r["peak_torque_corners"] < r["torque_max"]
    header = (out / "plan.csv").read_text().splitlines()[0]
    assert header == "t,tau_d,theta_c_ref,theta_c_dot_ref"
    plan = np.loadtxt(out / "plan.csv", delimiter=",", skiprows=1)
    assert math.isclose(plan[-1, 0], r["T"], abs_tol=1e-9) and math.isclose(plan[-1, 2], math.pi / 2, abs_tol=1e-9)
    assert (out / "calibration.png").stat().st_size > 0 and (out / "robustness_map.png").stat().st_size > 0
    assert (out / "c").is_dir() if r["planner"] == "polynomial" else "not written" in r["files"]["c"]
    # the certificate, checked once more: the recommended law from the written arm file on a bench of the true
    # beam at a point of the box that neither the grid nor the check ran, full single run
    move = planner_task(cal, r["T"], math.pi / 2, planners=(r["planner"],))
    law = planner_law(r["planner"], move)
    lo, hi = r["box"]["frequency_factor"]
    bench = Bench(cal, torque_max=cal.actuator.torque_max, effects=variant_effects(0.0, lo + 0.37 * (hi - lo), 1.13))
    outcome = experiment(bench, law, theta_i=0.0, seed=5).outcome
    assert outcome.true_residual_tip_deflection_peak <= target


def test_calibrate_refusals_are_one_line(cli_run, capsys, tmp_path):
    d, out, _ = cli_run
    bad = tmp_path / "bad.csv"
    bad.write_text("t,tau\n0,0\n")
    rec, arm_file = str(d / "slew.csv"), str(d / "dma.toml")
    cases = [
        ([rec, "--arm", str(tmp_path / "none.toml"), "--angle", "90"], "none.toml"),
        ([str(bad), "--arm", arm_file, "--angle", "90"], "bad.csv"),
        ([rec, "--arm", arm_file, "--angle", "90", "--payload-range", "0.1:0"], "--payload-range"),
        ([rec, "--arm", arm_file, "--angle", "90", "--payload-range", "heavy"], "--payload-range"),
        ([rec, "--arm", arm_file, "--angle", "0"], "--angle"),
        ([rec, "--arm", arm_file, "--angle", "90", "--target-mrad", "-1"], "--target-mrad"),
        ([rec, "--arm", arm_file, "--angle", "90", "--codegen"], "--codegen"),
        ([rec, "--arm", arm_file, "--angle", "90", "--planners", "fastest"], "fastest"),
        ([rec, "--arm", arm_file, "--angle", "90", "--out", arm_file], "--out"),
    ]
    for argv, named in cases:
        assert main(["calibrate", *argv]) == 2, argv
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and named in err and "Traceback" not in err, (argv, err)


def test_an_elastic_joint_is_refused(slew):
    with pytest.raises(InputError, match=r"\[joint\]"):
        calibrate([slew], preset("dma-joint"), math.radians(90))


@pytest.mark.slow
def test_three_slews_with_a_payload_range_recover_the_stiffness_and_a_checked_plan(arm, truth):
    """The issue's acceptance: three moves on the paper's arm with a 10 % stiffer beam, a payload range."""
    records = [simulated_record(arm, m, (parse_effect(f"beam_stiffness:factor={STIFF}"),), seed=i, window=1.0)
               for i, m in enumerate(MOVES)]
    cal = calibrate(records, arm, math.radians(90), payload_range=(0.0, 0.02))
    assert abs(cal.arm.beam.EI / truth.beam.EI - 1) < 0.01
    assert cal.recommended is not None
    c = cal.certificates[cal.recommended]
    assert c.worst <= cal.target and c.check_worst <= cal.target and c.check_points >= 8
    # full single runs at three further points of the box, on the true beam (the box is relative to the calibrated
    # arm, whose EI is the truth's to the diagnosis' accuracy)
    rng = np.random.default_rng(11)
    for _ in range(3):
        f = rng.uniform(*cal.box.freq)
        p = rng.uniform(*cal.box.payload)
        k = rng.uniform(*cal.box.friction)
        bench = Bench(cal.planning_arm, torque_max=cal.torque_max, effects=variant_effects(p, f, k))
        outcome = experiment(bench, cal.law, theta_i=0.0, seed=7).outcome
        assert outcome.true_residual_tip_deflection_peak <= cal.target


@pytest.mark.slow
def test_a_sweep_record_reveals_every_planning_mode(arm, truth):
    """A sweep goes to `identify` (not the free decay): every planning mode, as a ratio to the calibrated arm's."""
    from flexsym.studies.calibrate import _identify
    from flexsym.studies.identify.experiments import SweepDesign, run_profile, sweep_gains

    design = SweepDesign()
    bench = Bench(arm, effects=(parse_effect(f"beam_stiffness:factor={STIFF}"),))
    sweep = run_profile(bench, design.profile(arm), sweep_gains(design), seed=1).to_record()
    per, report = _identify([sweep], truth, lambda _line: None)
    assert report["records"][sweep.source]["method"] in ("h1", "periodic", "subspace")
    for estimates in per:
        (ratio, std, *_), = estimates
        # H1 on the bench's 30 s sweep: a few tenths of a percent (test_identify), far from the declared 4.9 %
        assert abs(ratio - 1) < 0.01 and 0 < std < 0.01


def test_a_record_with_a_broken_torque_channel_is_refused_before_any_fit(arm, slew):
    """The data-quality checks run at calibrate's entry (flexsym.studies.dataquality): a torque stuck at an absurd
    value is named, with its column, before the diagnosis or the identification start."""
    tau = np.array(slew.columns["tau"])
    tau[100:140] = 1e30
    broken = Record(dict(slew.metadata), {**slew.columns, "tau": tau}, "broken.csv")
    with pytest.raises(InputError, match=r"broken.csv.*tau"):
        calibrate([broken], arm, math.pi / 2)
