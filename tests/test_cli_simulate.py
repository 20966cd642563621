"""`flexsym simulate` and `flexsym figures`: metrics JSON, the paper's Fig. 9 claim, hunting, records, refusals."""

import json
import math
import subprocess
import sys

import pytest

from flexsym.cli import main
from flexsym.files.record import read_record

ISSUE_KEYS = {"peak_torque", "final_joint_error", "peak_joint_error", "peak_tip_error", "residual_tip_acc_rms",
              "residual_tip_deflection_peak", "hunting_counts", "settling_time"}
PAPER = ["--preset", "dma", "--angle", "180", "--time", "2.2", "--degree", "19"]


def _metrics(capsys, *argv: str) -> dict:
    assert main(["simulate", *argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_simulate_prints_the_metrics(capsys, tmp_path) -> None:
    out = tmp_path / "run.csv"
    m = _metrics(capsys, *PAPER, "--controller", "ff+fc+pd", "--out", str(out), "--seed", "3")
    assert ISSUE_KEYS <= set(m) and set(m) - ISSUE_KEYS == {"residual_tip_acc_peak", "first_mode"}
    assert all(isinstance(m[k], int | float) for k in ISSUE_KEYS)
    record = read_record(out)
    assert record.sample_rate_hz == 4000.0 and record.n_samples == 12800
    assert record.metadata["controller"]["controller"] == "ff+fc+pd"
    assert record.metadata["seed"] == 3 and "180 deg" in record.metadata["description"]
    assert max(abs(record.tau)) == m["peak_torque"]
    assert main(["simulate", *PAPER, "--json"]) == 0 and json.loads(capsys.readouterr().out)["peak_torque"] == 1.0


def test_fig9_claim_for_a_fast_move(capsys) -> None:
    # 180 deg in 1.2 s with the actuator limit lifted to 5 N m, 8-mode plant with friction, encoder, noise and
    # the same PD for both laws: the rest-to-rest method must leave at least 5x less tip deflection after T.
    # (measured: 6.3e-4 rad, most of it the sensor noise and encoder floor, against 6.1e-3 rad: 9.7x)
    fast = ["--time", "1.2", "--torque-max", "5", "--degree", "19"]
    rest = _metrics(capsys, *fast, "--controller", "ff+fc+pd")
    rigid = _metrics(capsys, *fast, "--controller", "rigid_pd")
    assert rest["residual_tip_deflection_peak"] * 5 <= rigid["residual_tip_deflection_peak"]
    assert rest["residual_tip_acc_rms"] * 3 <= rigid["residual_tip_acc_rms"]


def test_fig9_claim_for_the_paper_move(capsys) -> None:
    # 180 deg in 2.2 s. The 19th-degree torque plus friction compensation needs 1.06 N m: on the 1 N m
    # actuator of the arm file it saturates for 0.15 s and the residual vibration of the rest-to-rest method
    # is then no better than the comparison law's (0.53 vs 0.41 rad/s^2 rms): the paper's observation is
    # not reproduced there. With 1.2 N m nothing saturates and it is (0.083 vs 0.41 rad/s^2, noise 0.05).
    rest = _metrics(capsys, *PAPER, "--controller", "ff+fc+pd")
    rigid = _metrics(capsys, *PAPER, "--controller", "rigid_pd")
    assert rest["peak_torque"] == 1.0 and rigid["peak_torque"] < 0.5
    assert rest["residual_tip_acc_rms"] > rigid["residual_tip_acc_rms"]
    rest = _metrics(capsys, *PAPER, "--controller", "ff+fc+pd", "--torque-max", "1.2")
    rigid = _metrics(capsys, *PAPER, "--controller", "rigid_pd", "--torque-max", "1.2")
    assert rest["peak_torque"] < 1.1
    assert rest["residual_tip_acc_rms"] * 2 <= rigid["residual_tip_acc_rms"]


def test_hunting_and_the_deadband(capsys) -> None:
    # kp q > Fs (kp = 400: 0.157 N m per count against Fs = 0.0504 N m) with the target on a count edge
    # (180 deg + half a count): the PD kicks the joint across the edge and back after T. A deadband of one
    # count (no position error within +-1 count once the reference is at rest) stops it.
    edge = ["--angle", str(180 + 0.5 * 360 / 16000), "--kp", "400", "--degree", "19", "--torque-max", "2"]
    hunting = _metrics(capsys, *edge)
    assert hunting["hunting_counts"] > 100
    quiet = _metrics(capsys, *edge, "--deadband", "1")
    assert quiet["hunting_counts"] == 0
    assert abs(quiet["final_joint_error"]) <= 1.5 * 2 * math.pi / 16000
    # with the paper's gain the joint rests within its friction band: no hunting
    assert _metrics(capsys, "--angle", edge[1], "--degree", "19", "--torque-max", "2")["hunting_counts"] == 0


def test_effects_from_the_command_line(capsys) -> None:
    base = _metrics(capsys, "--controller", "ff+fc")
    strong = _metrics(capsys, "--controller", "ff+fc", "--effect", "position_dependent_friction:a=0.5,phase=1.5")
    assert strong["final_joint_error"] != base["final_joint_error"]


@pytest.mark.parametrize(("argv", "message"), [
    (["--controller", "pid"], "--controller: unknown controller 'pid' (known: ff, ff+fc, ff+fc+pd, polynomial,"),
    (["--effect", "nonsense:a=1"], "--effect 'nonsense:a=1': unknown effect 'nonsense'"),
    (["--effect", "position_dependent_friction:a"], "'a' is not key=value"),
    (["--effect", "position_dependent_friction:b=1"], "has no parameter 'b'"),
    (["--effect", "position_dependent_friction:a=x"], "a='x' is not a number"),
    (["--effect", "position_dependent_friction:a=2"], "a=2 is outside [0, 1]"),
    (["--effect", "position_dependent_friction:a=0.1,a=0.2"], "'a' is given twice"),
    (["--effect", "position_dependent_friction:"], "nothing after ':'"),
    (["--effect", ":a=1"], "missing the effect name"),
    (["--modes-plant", "2"], "--modes-plant 2 must be >= the planner's modes (3)"),
    (["--modes-plant", "0"], "--modes-plant: the number of modes"),
    (["--torque-max", "-1"], "--torque-max must be a finite number > 0"),
    (["--torque-max", "nan"], "--torque-max must be a finite number > 0"),
    (["--seed", "-1"], "--seed must be >= 0"),
    (["--window", "0"], "--window must be a finite time > 0"),
    (["--deadband", "-1"], "--deadband must be >= 0"),
    (["--kp", "inf"], "--kp must be finite"),
    (["--band", "0"], "--band must be > 0"),
])
def test_simulate_refusals(capsys, tmp_path, argv, message) -> None:
    out = tmp_path / "run.csv"
    assert main(["simulate", *argv, "--out", str(out)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.splitlines()
    assert len(lines) == 1 and message in lines[0], captured.err
    assert not out.exists()


def test_refusal_is_one_line_without_traceback(tmp_path) -> None:
    out = tmp_path / "run.csv"
    p = subprocess.run([sys.executable, "-m", "flexsym.cli", "simulate", "--effect", "bogus", "--out", str(out)],
                       capture_output=True, text=True)
    if "No module named flexsym.cli.__main__" in p.stderr:  # no __main__: use the console entry point
        p = subprocess.run([sys.executable, "-c", "import sys; from flexsym.cli import main; sys.exit(main())",
                            "simulate", "--effect", "bogus", "--out", str(out)], capture_output=True, text=True)
    assert p.returncode == 2 and p.stdout == ""
    assert p.stderr.count("\n") == 1 and "unknown effect 'bogus'" in p.stderr and "Traceback" not in p.stderr
    assert not out.exists()


def test_figures_writes_figs_4_to_9(capsys, tmp_path) -> None:
    assert main(["figures", "--out", str(tmp_path / "figs"), "--json"]) == 0
    captured = capsys.readouterr()
    result = json.loads(captured.out)
    names = sorted(p.rsplit("/", 1)[1] for p in result["files"])
    assert [n[:4] for n in names] == ["fig4", "fig5", "fig6", "fig7", "fig8", "fig9"]
    assert all((tmp_path / "figs" / n).stat().st_size > 10_000 for n in names)
    assert set(result["metrics"]) == {"ff+fc", "ff+fc+pd", "rigid_pd"}
    assert "simulating rigid_pd" in captured.err
    assert main(["figures", "--out", str(tmp_path / "no"), "--torque-max", "0"]) == 2
    assert not (tmp_path / "no").exists()
