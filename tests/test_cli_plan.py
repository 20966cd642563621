"""`flexsym modes`, `flexsym plan`, `flexsym arm show`: the JSON keys others rely on, the 4 kHz CSV, and bad
input (exit status 2, one stderr line naming the flag or key, no traceback, nothing written)."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flexsym.bench.laws import Move, PlannerTask, planner_law
from flexsym.cli import main
from flexsym.files.armfile import arm_to_toml, preset
from flexsym.model.arm import Arm, Beam, ModesSpec, Payload, Sensors
from flexsym.model.modal import ModalModel
from flexsym.model.modes import compute_modes
from flexsym.planning.plan import make_plan
from flexsym.studies.compare import MIN_TIME_TOL, nominal_peaks

CSV_COLUMNS = ["t", "tau_d", "theta", "theta_c_ref", "theta_c_dot_ref", "theta_t_ref", "y_d"]
PLAN = ["plan", "--preset", "dma", "--angle", "180", "--time", "2.2", "--degree", "19", "--json",
        "--out", "plan.csv", "--plot", "plan.png"]


def _run(capsys, argv: list[str]) -> tuple[int, str, str]:
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_modes_json(capsys):
    code, out, err = _run(capsys, ["modes", "--preset", "dma", "--modes", "3", "--json"])
    assert code == 0 and err == ""
    data = json.loads(out)
    assert {"frequencies_hz", "beta", "dphi0", "phi_tip", "J"} <= set(data)
    m = compute_modes(preset("dma"))
    for key, ref in (("frequencies_hz", m.frequencies_hz), ("beta", m.beta), ("dphi0", m.dphi0),
                     ("phi_tip", m.phi_tip)):
        assert len(data[key]) == 3
        np.testing.assert_allclose(data[key], ref, rtol=1e-15)
    assert data["J"] == pytest.approx(m.J, rel=1e-15)


def test_modes_from_an_arm_file(capsys, tmp_path):
    path = tmp_path / "mine.toml"
    assert main(["arm", "show", "--preset", "dma-identified"]) == 0
    path.write_text(capsys.readouterr().out, encoding="utf-8")
    code, out, _ = _run(capsys, ["modes", "--arm", str(path), "--json"])
    assert code == 0
    np.testing.assert_allclose(json.loads(out)["frequencies_hz"], [14.4, 34.2, 69.3], rtol=1e-15)


def test_plan_json_csv_and_plot(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, err = _run(capsys, PLAN)
    assert code == 0 and err == ""
    data = json.loads(out)
    assert {"peak_torque", "degree", "modes", "output", "torque_boundary"} <= set(data)
    assert set(data["output"]) >= {"K", "gamma", "c", "d"}
    assert data["degree"] == 19 and data["modes"] == 3
    assert len(data["output"]["c"]) == 3 and len(data["output"]["d"]) == 3
    assert data["torque_boundary"] == [0.0, 0.0]
    plan = make_plan(ModalModel(compute_modes(preset("dma"))), 2.2, math.pi, 0.0, 19)
    assert data["peak_torque"] == pytest.approx(plan.peak_torque, rel=1e-12)
    # the CSV: the columns of the issue, at 4 kHz from 0 to T inclusive, the plan's values (17 digits)
    lines = (tmp_path / "plan.csv").read_text(encoding="utf-8").splitlines()
    assert lines[0].split(",") == CSV_COLUMNS
    table = np.array([[float(v) for v in row.split(",")] for row in lines[1:]])
    t = table[:, 0]
    assert table.shape == (8801, 7)
    np.testing.assert_allclose(np.diff(t), 1 / 4000, rtol=1e-9)
    assert t[0] == 0.0 and t[-1] == pytest.approx(2.2, rel=1e-15)
    p = plan.evaluate(t)
    for j, ref in enumerate([p.tau_d, p.x[:, 0], p.theta_c, p.dtheta_c, p.theta_t, p.y_d], start=1):
        np.testing.assert_array_equal(table[:, j], ref)
    assert table[-1, 2] == pytest.approx(math.pi, abs=1e-12) and table[0, 1] == table[-1, 1] == 0.0
    assert (tmp_path / "plan.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


BAD_PLAN = [
    (["--degree", "20"], "--degree"),  # even
    (["--degree", "13"], "--degree"),  # below 4 n_e + 3 = 15
    (["--degree", "x"], "--degree"),
    (["--time", "0"], "--time"),
    (["--time", "-1"], "--time"),
    (["--time", "nan"], "--time"),
    (["--modes", "0"], "--modes"),
    (["--modes", "13"], "--modes"),  # the planner supports 1..12
    (["--preset", "dma-identified", "--modes", "4"], "--modes"),  # identified values for 3 only
    (["--angle", "nan"], "--angle"),
    (["--angle", "inf"], "--angle"),
    (["--from", "-inf"], "--from"),
    (["--preset", "dmx"], "--preset"),
    (["--angle", "1e300"], "--angle"),  # 1.7e298 rad: beyond plan.REPRESENTABLE
    (["--angle", "1e150"], "--angle"),  # 1.7e148 rad in 2.2 s: y_d^(9) ~ 1e155
    (["--from", "1e300"], "--from"),
    (["--time", "1e-20"], "--time"),  # y_d^(9) ~ 1e190 for 1 rad
    (["--time", "1e-300"], "--time"),
]


def _assert_refused(code: int, out: str, err: str, named: str, folder: Path) -> None:
    assert code == 2
    assert out == ""
    assert err.count("\n") == 1 and err.startswith("error: ") and named in err, err
    assert "Traceback" not in err
    assert not (folder / "plan.csv").exists() and not (folder / "plan.png").exists()


@pytest.mark.filterwarnings("error")  # no numpy overflow warning on the way to the refusal
@pytest.mark.parametrize(("extra", "named"), BAD_PLAN, ids=[" ".join(e) for e, _ in BAD_PLAN])
def test_plan_bad_input(capsys, tmp_path, monkeypatch, extra, named):
    monkeypatch.chdir(tmp_path)
    _assert_refused(*_run(capsys, PLAN + extra), named, tmp_path)  # the last occurrence of a flag wins


@pytest.mark.parametrize(("content", "named"), [(None, "missing.toml"), ("unknown key", "beam.lenght"),
                                                ("bad toml", "not valid TOML")])
@pytest.mark.parametrize("command", ["plan", "modes", "arm show"])
def test_bad_arm_file(capsys, tmp_path, monkeypatch, command, content, named):
    """A missing arm file, an unknown (misspelt) key, broken TOML: refused by every command that takes --arm."""
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "missing.toml"
    if content is not None:
        assert main(["arm", "show", "--preset", "dma"]) == 0
        text = capsys.readouterr().out
        path = tmp_path / "arm.toml"
        edit = ("[beam]", "[beam]\nlenght = 0.655") if content == "unknown key" else ("[beam]", "[beam")
        path.write_text(text.replace(*edit), encoding="utf-8")
    argv = command.split() + ["--arm", str(path)]
    if command == "plan":
        argv += ["--out", "plan.csv", "--plot", "plan.png"]
    _assert_refused(*_run(capsys, argv), named, tmp_path)


def test_modes_bad_count(capsys, tmp_path):
    _assert_refused(*_run(capsys, ["modes", "--modes", "31"]), "--modes", tmp_path)


def test_console_script():
    """The installed entry point: one good call and one refused call, in a subprocess."""
    exe = Path(sys.executable).with_name("flexsym")
    good = subprocess.run([exe, "modes", "--preset", "dma", "--modes", "3", "--json"], capture_output=True,
                          text=True, timeout=120)
    assert good.returncode == 0, good.stderr
    assert len(json.loads(good.stdout)["frequencies_hz"]) == 3
    bad = subprocess.run([exe, "plan", "--time", "0"], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and bad.stdout == "" and bad.stderr.count("\n") == 1 and "--time" in bad.stderr


def _torque_keys(capsys, argv: list[str]) -> tuple[dict, str]:
    code, out, err = _run(capsys, argv + ["--json"])
    assert code == 0
    return json.loads(out), err


def test_plan_within_torque_max_says_nothing(capsys):
    data, err = _torque_keys(capsys, ["plan", "--preset", "dma", "--time", "2.2", "--degree", "19"])
    assert err == ""
    assert data["torque_max"] == 1.0 and data["exceeds_torque_max"] is False
    assert data["shortest_T_for_torque_max"] is None and data["feasible_T_for_torque_max"] is None


@pytest.mark.filterwarnings("error")
def test_plan_beyond_torque_max_says_so(capsys):
    """--time 1e-9: a plan of 8.6e65 N m for a 1 N m actuator. Exit 0 (a plan is information), one stderr line,
    the JSON keys; the shortest T is feasible on the control ticks and MIN_TIME_TOL shorter is not (a check on
    the tick grid the search uses, rebuilt here through compare's planner law)."""
    data, err = _torque_keys(capsys, ["plan", "--preset", "dma", "--time", "1e-9", "--degree", "19"])
    assert data["peak_torque"] > 1e65 and data["exceeds_torque_max"] is True
    assert err.count("\n") == 1 and err.startswith("warning: ") and "torque_max" in err and "--time" in err
    shortest = data["shortest_T_for_torque_max"]
    assert f"{shortest:.4g} s" in err
    model = ModalModel(compute_modes(preset("dma")))

    def peak(T: float) -> float:
        task = PlannerTask(model, Move(theta_f=math.pi, T=T, degree=19))
        return nominal_peaks(planner_law("polynomial", task), 4000.0)[0]

    assert peak(shortest) <= 1.0 < peak(shortest - 2 * MIN_TIME_TOL)
    assert shortest <= data["feasible_T_for_torque_max"] <= 5 * shortest


def test_plan_far_beyond_torque_max_gives_a_feasible_time(capsys):
    """1e140 deg: representable, but the move that fits 1 N m lasts ~1e69 s, too long to search on 4 kHz ticks:
    no shortest T (null), a feasible one, and the stderr line says which."""
    data, err = _torque_keys(capsys, ["plan", "--preset", "dma", "--angle", "1e140"])
    assert data["exceeds_torque_max"] is True and data["shortest_T_for_torque_max"] is None
    feasible = data["feasible_T_for_torque_max"]
    assert err.count("\n") == 1 and f"--time {feasible:.4g} s fits" in err
    model = ModalModel(compute_modes(preset("dma")))
    assert make_plan(model, feasible, math.radians(1e140), 0.0).peak_torque <= 1.0


def test_heavy_tip_has_no_x_star(capsys, tmp_path):
    """The arm of issue 10: a heavy tip keeps theta(x) minimum phase up to the tip, so there is no x*: the plan
    says null and why instead of a traceback."""
    arm = Arm("heavy tip", Beam(0.32, 30.4, 1.58), 0.0127, ModesSpec(1, (0.01,)), Payload(0.564, 0.00569),
              sensors=Sensors(encoder_counts_per_rev=16000))
    path = tmp_path / "heavy.toml"
    path.write_text(arm_to_toml(arm), encoding="utf-8")
    data, err = _torque_keys(capsys, ["plan", "--arm", str(path), "--angle", "90", "--time", "1", "--degree", "9"])
    assert err == ""
    assert data["x_star"] is None and data["x_star_coefficients"] is None
    assert "keeps its sign" in data["x_star_note"]
    code, out, _ = _run(capsys, ["plan", "--arm", str(path), "--angle", "90", "--time", "1", "--degree", "9"])
    assert code == 0 and "x_star: None" in out


def test_a_reader_that_stops_early_gets_no_traceback():
    # `flexsym ... --json | head -c 1`: the pipe is closed before the result is written
    p = subprocess.Popen([sys.executable, "-c", "import sys; from flexsym.cli import main; sys.exit(main())",
                          "modes", "--preset", "dma", "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.close()
    err = p.stderr.read().decode()
    assert p.wait() == 1 and "Traceback" not in err and err == ""
