"""`flexsym experiment sweep|friction`, `flexsym identify`, `flexsym identify-friction` end to end.

The records are simulated by the commands themselves, shortened to keep the file fast: a 10 s sweep
over 2-80 Hz (the first three modes, 14-69 Hz, are inside) and a ladder of 3 speeds with 2 s dwells.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from flexsym.cli import main
from flexsym.files.armfile import load_arm, preset
from flexsym.files.record import read_record, write_record
from flexsym.model.modes import compute_modes

IDENTIFY_KEYS = {"frequencies_hz", "damping", "dphi0", "J", "fit_rmse", "coherence_min", "method", "methods_not_run",
                 "snr_min", "uncertainty", "null_reasons", "output", "output_order", "band_hz", "period_samples",
                 "periods_used", "periods_dropped", "data_quality"}


def _json(capsys, argv: list[str]) -> dict:
    assert main([*argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def _refused(capsys, argv: list[str], *needles: str) -> str:
    assert main(argv) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("error: ") and "Traceback" not in captured.err
    for needle in needles:
        assert needle in lines[0], lines[0]
    assert captured.out == ""
    return lines[0]


@pytest.fixture(scope="module")
def records(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("identify")
    sweep, friction = folder / "sweep.csv", folder / "friction.csv"
    for argv in (["experiment", "sweep", "--preset", "dma", "--f0", "2", "--f1", "80", "--duration", "10",
                  "--out", str(sweep), "--seed", "3"],
                 ["experiment", "friction", "--speeds", "0.5,1,2", "--dwell", "2", "--out", str(friction)]):
        assert main(argv) == 0
    return {"sweep": sweep, "friction": friction, "folder": folder}


def test_experiment_sweep_writes_a_record(records) -> None:
    rec = read_record(records["sweep"])
    assert {"t", "tau", "theta_c", "theta_t", "tip_acc", "kappa_1"} <= set(rec.columns)
    design = rec.metadata["controller"]["experiment"]
    assert design["kind"] == "sweep" and design["f0"] == 2.0 and design["f1"] == 80.0


def test_experiment_sweep_json_reports_the_joint_speed(tmp_path, capsys) -> None:
    out = tmp_path / "s.csv"
    result = _json(capsys, ["experiment", "sweep", "--f0", "5", "--f1", "20", "--duration", "3", "--out", str(out)])
    assert result["out"] == str(out) and result["samples"] == read_record(out).n_samples
    assert result["joint_speed_min"] > 0  # the bias speed keeps Coulomb friction from switching
    assert not result["saturated"]


def test_identify_json_and_files(records, tmp_path, capsys) -> None:
    arm_file, plot = tmp_path / "identified.toml", tmp_path / "fig3.png"
    result = _json(capsys, ["identify", str(records["sweep"]), "--out", str(arm_file), "--plot", str(plot)])
    assert set(result) == IDENTIFY_KEYS
    truth = compute_modes(preset("dma"))
    # a 10 s sweep instead of the 30 s one: same 0.5 % / 3 % tolerances as the issue asks of the long one
    np.testing.assert_allclose(result["frequencies_hz"], truth.frequencies_hz, rtol=0.005)
    np.testing.assert_allclose(result["dphi0"], truth.dphi0, rtol=0.03)
    assert result["J"] == pytest.approx(preset("dma").J, rel=0.02)
    assert 0 < result["fit_rmse"] < 0.3 and 0.5 < result["coherence_min"] <= 1
    arm = load_arm(arm_file)
    assert arm.modes.frequencies_hz == tuple(result["frequencies_hz"]) and arm.modes.dphi0 == tuple(result["dphi0"])
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the identified arm file plans and simulates
    plan = _json(capsys, ["plan", "--arm", str(arm_file), "--angle", "180", "--time", "2.2"])
    np.testing.assert_allclose(plan["frequencies_hz"], result["frequencies_hz"])
    metrics = _json(capsys, ["simulate", "--arm", str(arm_file), "--angle", "90", "--time", "1.5"])
    assert metrics["peak_torque"] > 0


@pytest.mark.parametrize("output", ["tip_acc", "kappa_2"])
def test_identify_a_generic_output(records, tmp_path, capsys, output: str) -> None:
    plot = tmp_path / "frf.svg"
    result = _json(capsys, ["identify", str(records["sweep"]), "--output", output, "--modes", "2", "--plot", str(plot)])
    assert set(result) == IDENTIFY_KEYS and result["dphi0"] is None and result["J"] is None
    assert len(result["frequencies_hz"]) == 2
    assert plot.read_text().lstrip().startswith("<?xml")


def test_identify_readable_report_has_the_uncertainties(records, capsys) -> None:
    assert main(["identify", str(records["sweep"]), "--modes", "1"]) == 0
    out = capsys.readouterr().out
    assert "frequencies_std_hz" in out and "dphi0_std" in out


def test_identify_friction(records, tmp_path, capsys) -> None:
    arm_file, plot = tmp_path / "friction.toml", tmp_path / "friction.png"
    result = _json(capsys, ["identify-friction", str(records["friction"]), "--arm", str(_dma_identified(tmp_path)),
                            "--out", str(arm_file), "--plot", str(plot)])
    assert set(result) == {"Fs", "Fv", "Fs_ci", "Fv_ci", "data_quality"}
    dma = preset("dma")
    assert result["Fs"] == pytest.approx(dma.friction.Fs, rel=0.05)
    assert result["Fv"] == pytest.approx(dma.friction.Fv, rel=0.05)
    assert result["Fs_ci"][0] < result["Fs"] < result["Fs_ci"][1]
    arm = load_arm(arm_file)
    assert arm.friction.Fs == result["Fs"] and arm.modes == preset("dma-identified").modes
    assert plot.exists()


def _dma_identified(folder: Path) -> Path:
    from flexsym.files.armfile import save_arm

    path = folder / "base.toml"
    save_arm(preset("dma-identified"), path)
    return path


@pytest.mark.parametrize("kind", ["sweep", "friction"])
def test_torque_only_exports_the_profile(kind: str, tmp_path, capsys) -> None:
    out = tmp_path / "torque.csv"
    extra = ["--f0", "2", "--f1", "10", "--duration", "2"] if kind == "sweep" else ["--speeds", "1,2,3", "--dwell", "1"]
    result = _json(capsys, ["experiment", kind, *extra, "--torque-only", "--out", str(out)])
    lines = out.read_text().splitlines()
    assert lines[0] == "t,tau" and len(lines) == result["samples"] + 1
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    np.testing.assert_allclose(np.diff(data[:, 0]), 1 / 4000.0, rtol=1e-9)
    assert np.max(np.abs(data[:, 1])) == pytest.approx(result["peak_torque"])


# ---------------------------------------------------------------------------------------------
# refusals: exit status 2, one line on stderr, no traceback, no file written


def test_refuses_a_record_without_the_column(records, tmp_path, capsys) -> None:
    rec = read_record(records["sweep"])
    accel = tmp_path / "accel_only.csv"
    write_record(accel, {k: rec.columns[k] for k in ("t", "tau", "tip_acc")}, sample_rate_hz=rec.sample_rate_hz)
    out = tmp_path / "never.toml"
    _refused(capsys, ["identify", str(accel), "--out", str(out)], str(accel), "column 'theta_c'")
    assert not out.exists()


def test_refuses_a_slew(capsys, tmp_path, slew_record_path) -> None:
    out = tmp_path / "never.toml"
    _refused(capsys, ["identify", str(slew_record_path), "--out", str(out)], "dma_slew_180deg.csv", "0 resonance(s)",
             "slew cannot serve")
    assert not out.exists()


def test_refuses_a_record_too_short_for_the_band(records, capsys) -> None:
    # 13.5 s resolve 0.6 Hz (8 periods) but not 0.5 Hz
    _refused(capsys, ["identify", str(records["sweep"]), "--band", "0.5", "80"], "sweep.csv",
             "too short for the lowest requested frequency 0.5 Hz")


def test_refuses_more_modes_than_the_sweep_reaches(records, tmp_path, capsys) -> None:
    out, plot = tmp_path / "never.toml", tmp_path / "never.png"
    _refused(capsys, ["identify", str(records["sweep"]), "--modes", "4", "--out", str(out), "--plot", str(plot)],
             "sweep.csv", "shows 3 resonance(s)", "4 requested")
    assert not out.exists() and not plot.exists()


def test_refuses_friction_from_a_sweep(records, capsys) -> None:
    _refused(capsys, ["identify-friction", str(records["sweep"])], "sweep.csv", "constant-speed run(s)")


@pytest.mark.parametrize("argv, needle", [
    (["experiment", "sweep", "--f0", "50", "--f1", "10"], "--f1"),
    (["experiment", "sweep", "--amplitude", "nan"], "--amplitude"),
    (["experiment", "friction", "--speeds", "1,x"], "--speeds"),
    (["experiment", "friction", "--speeds", "1,2"], "--speeds"),
    (["experiment", "sweep", "--modes-plant", "0"], "--modes-plant"),
])
def test_refuses_bad_experiment_flags(argv, needle, tmp_path, capsys) -> None:
    out = tmp_path / "never.csv"
    _refused(capsys, [*argv, "--out", str(out)], needle)
    assert not out.exists()


def test_refuses_bad_identify_flags(records, tmp_path, capsys) -> None:
    _refused(capsys, ["identify", str(records["sweep"]), "--plot", str(tmp_path / "x.jpg")], "--plot")
    _refused(capsys, ["identify", str(records["sweep"]), "--band", "80", "2"], "--band")
    _refused(capsys, ["identify", str(records["sweep"]), "--output", "speed"], "--output")
    _refused(capsys, ["identify", str(records["sweep"]), "--modes", "0"], "--modes")
    _refused(capsys, ["identify", str(tmp_path / "missing.csv")], "missing.csv")


# ---------------------------------------------------------------------------------------------
# records from another bench (issue 11): tests/foreign_arm.py, 1024 samples at a nominal 100 Hz


@pytest.fixture(scope="module")
def foreign(tmp_path_factory) -> dict:
    import foreign_arm as fa

    folder = tmp_path_factory.mktemp("foreign")
    arm = fa.random_arm(3)
    paths = {}
    for name, (exc, periods, settle) in {"one_period": ("sweep", 1, 0), "periodic": ("multisine", 4, 30)}.items():
        rec = fa.record(arm, exc, periods, settle=settle, seed=3)
        paths[name] = folder / f"{name}.csv"
        write_record(paths[name], rec.columns, sample_rate_hz=fa.FS)
    return {"arm": arm, **paths}


def test_identify_the_issue_record(foreign, tmp_path, capsys) -> None:
    """`flexsym identify arm.csv --output tip_acc --modes 3 --json` on a one-period 1024-sample sweep (the
    command of the issue, which H1 refused): the subspace method runs and says why the others did not."""
    plot, arm_file = tmp_path / "arm.png", tmp_path / "arm.toml"
    result = _json(capsys, ["identify", str(foreign["one_period"]), "--output", "tip_acc", "--modes", "3",
                            "--plot", str(plot), "--out", str(arm_file)])
    assert set(result) == IDENTIFY_KEYS
    assert result["method"] == "subspace"
    assert "not periodic" in result["methods_not_run"]["periodic"] and "1024 samples" in result["methods_not_run"]["h1"]
    np.testing.assert_allclose(result["frequencies_hz"], foreign["arm"].frequencies_hz[:3], rtol=0.01)
    np.testing.assert_allclose(result["damping"], foreign["arm"].damping[:3], rtol=0.3)
    assert result["dphi0"] is None and result["J"] is None and result["coherence_min"] is None
    assert {"dphi0", "J", "coherence_min"} <= set(result["null_reasons"])
    assert len(result["uncertainty"]["frequencies_hz"]) == 3
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    written = load_arm(arm_file)
    assert written.modes.frequencies_hz == tuple(result["frequencies_hz"])


@pytest.mark.parametrize("period", [None, "256", "2.56s"])
def test_identify_a_periodic_record(foreign, capsys, period) -> None:
    argv = ["identify", str(foreign["periodic"]), "--output", "tip_acc", "--modes", "3"]
    result = _json(capsys, argv + ([] if period is None else ["--period", period]))
    assert result["method"] == "periodic" and result["period_samples"] == 256
    assert 0 < result["coherence_min"] <= 1 and result["snr_min"] > 10
    np.testing.assert_allclose(result["frequencies_hz"], foreign["arm"].frequencies_hz[:3], rtol=0.01)


@pytest.mark.parametrize("argv, needles", [
    (["--period", "300"], ["period of 300 samples does not divide the record of 1024"]),
    (["--period", "1024"], ["1 period of 1024 samples", "at least two"]),
    (["--period", "2.555s"], ["--period", "whole number of samples"]),
    (["--period", "abc"], ["--period"]),
    (["--band", "1", "60"], ["--band", "above the Nyquist frequency 50 Hz"]),
    (["--band", "40", "45"], ["no energy in 40-45 Hz"]),
    (["--output", "accel_ch3"], ["--output", "--output-order"]),
    (["--method", "lscf"], ["--method"]),
])
def test_refuses_bad_input_on_a_foreign_record(foreign, tmp_path, capsys, argv, needles) -> None:
    out = tmp_path / "never.toml"
    _refused(capsys, ["identify", str(foreign["periodic"]), "--output", "tip_acc", "--out", str(out), *argv],
             *needles)
    assert not out.exists()
