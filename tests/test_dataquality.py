"""Data quality (flexsym.studies.dataquality, issue 20): clean records give no finding, each broken channel is found
where it is broken, and the studies exclude it or refuse the record."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import bench2
import numpy as np
import pytest

from flexsym.bench.experiment import Move
from flexsym.cli import main
from flexsym.errors import InputError
from flexsym.files.armfile import preset
from flexsym.files.record import Record, read_record, write_record
from flexsym.studies.dataquality import SCALE_FACTOR, STUCK_TIME, check_record

ARM = preset("dma")
Q = 2 * math.pi / ARM.sensors.encoder_counts_per_rev


@pytest.fixture(scope="module")
def clean(slew_record_path) -> Record:
    return read_record(slew_record_path)


def _with(record: Record, name: str, values: np.ndarray) -> Record:
    cols = dict(record.columns)
    cols[name] = values
    return Record(record.metadata, cols, "<mutated>")


def _moving(record: Record) -> int:
    """A sample in the middle of the slew (the joint at full speed)."""
    return int(np.argmax(np.abs(np.gradient(record.columns["theta_c"]))))


# ---------------------------------------------------------------------------------------------
# clean records: no finding (a check that flags clean data is wrong)


def test_clean_records_of_the_own_bench_give_no_finding(clean) -> None:
    quality = check_record(clean, ARM, required=("tau", "theta_c"))
    assert quality.ok, quality.findings
    assert quality.record is clean
    assert set(quality.checked) == {c for c in clean.columns if c != "t"}


def test_clean_records_of_the_second_bench_give_no_finding() -> None:
    for move, seed in ((Move(theta_f=math.pi, T=2.2), 0), (Move(theta_i=1.0, theta_f=-1.0, T=1.5,
                                                                     controller="ff+fc"), 3)):
        quality = check_record(bench2.record(ARM, move, seed=seed), ARM)
        assert quality.ok, quality.findings


def _example_records() -> list[Path]:
    folder = os.environ.get("FLEXSYM_EXAMPLE_RECORDS")
    one = os.environ.get("FLEXSYM_EXAMPLE_RECORD")
    paths = sorted(Path(folder).glob("*.csv")) if folder and Path(folder).is_dir() else []
    return paths + ([Path(one)] if one and Path(one).is_file() and Path(one) not in paths else [])


@pytest.mark.skipif(not _example_records(), reason="no example records of another simulator: set "
                    "FLEXSYM_EXAMPLE_RECORDS to their folder (or FLEXSYM_EXAMPLE_RECORD to one)")
def test_example_records_of_another_simulator_give_no_finding() -> None:
    for path in _example_records():
        quality = check_record(read_record(path), ARM)
        assert quality.ok, (path, quality.findings)


def test_without_an_arm_file_only_the_arm_free_checks_run(clean) -> None:
    quality = check_record(clean, None)
    assert quality.ok
    assert "absurd" in quality.not_judged and "scale" in quality.not_judged
    tip = clean.columns["tip_acc"].copy()
    tip[7] = 1e30  # beyond any arm's, in SI units
    (found,) = check_record(_with(clean, "tip_acc", tip), None).findings
    assert (found.channel, found.check, found.rows) == ("tip_acc", "absurd", (8, 8))


# ---------------------------------------------------------------------------------------------
# each check finds its fault, names the channel and the rows


def test_an_absurd_torque_cell_refuses_the_record_naming_row_and_column(clean) -> None:
    tau = clean.tau.copy()
    tau[1234] = 1e30
    with pytest.raises(InputError, match=r"column 'tau', row 1235: 1 value\(s\) beyond 2 x the arm file's torque_max"):
        check_record(_with(clean, "tau", tau), ARM)


def test_an_absurd_gauge_is_excluded_and_the_rest_renumbered(clean) -> None:
    kappa = clean.columns["kappa_2"].copy()
    kappa[100:103] = -1e308
    quality = check_record(_with(clean, "kappa_2", kappa), ARM, required=("tau", "theta_c"))
    (found,) = quality.findings
    assert (found.channel, found.check, found.rows, found.samples) == ("kappa_2", "absurd", (101, 103), 3)
    assert quality.excluded == ("kappa_2",)
    kept = quality.record
    positions = clean.kappa_positions_m
    assert kept.kappa_positions_m == positions[:1] + positions[2:]
    np.testing.assert_array_equal(kept.columns["kappa_2"], clean.columns["kappa_3"])
    assert "kappa_7" not in kept.columns
    assert quality.as_dict()["channels"]["kappa_2"]["usable"] is False
    assert "(channel excluded)" in quality.warnings()[0]


def test_angles_in_degrees_are_beyond_the_reach_of_the_torque(clean) -> None:
    with pytest.raises(InputError, match=r"column 'theta_c'.*the torque limit can turn the arm"):
        check_record(_with(clean, "theta_c", np.degrees(clean.columns["theta_c"])), ARM, required=("theta_c",))


def test_a_record_at_another_rate_than_the_arm_file_is_refused(clean) -> None:
    metadata = {**clean.metadata, "sample_rate_hz": 4 * clean.sample_rate_hz}
    faster = Record(metadata, {**clean.columns, "t": clean.t / 4}, "<mutated>")
    with pytest.raises(InputError, match=r"column 't', rows 1-12800: the record is sampled at 16000 Hz, the arm"):
        check_record(faster, ARM)


def test_a_stuck_tip_sensor_is_found_where_it_sticks(clean) -> None:
    k = _moving(clean)
    theta_t = clean.columns["theta_t"].copy()
    theta_t[k:k + 2000] = theta_t[k]
    quality = check_record(_with(clean, "theta_t", theta_t), ARM, required=("tau", "theta_c"))
    (found,) = quality.findings
    assert (found.channel, found.check, found.rows) == ("theta_t", "stuck", (k + 1, k + 2000))
    assert quality.excluded == ("theta_t",)


def test_a_short_hold_of_a_sensor_is_no_finding(clean) -> None:
    # held for less than STUCK_TIME: the check's stated time
    k = _moving(clean)
    n = int(0.5 * STUCK_TIME * clean.sample_rate_hz)
    kappa = clean.columns["kappa_1"].copy()
    kappa[k:k + n] = kappa[k]
    assert check_record(_with(clean, "kappa_1", kappa), ARM).ok


def test_an_encoder_stuck_during_the_slew_refuses_the_record(clean) -> None:
    k = _moving(clean)
    theta_c = clean.columns["theta_c"].copy()
    theta_c[k:k + 2000] = theta_c[k]
    with pytest.raises(InputError, match=rf"column 'theta_c', rows {k + 1}-{k + 2000}: the encoder holds"):
        check_record(_with(clean, "theta_c", theta_c), ARM, required=("tau", "theta_c"))


def test_the_encoder_holding_while_the_joint_sticks_is_no_finding(clean) -> None:
    # the clean slew ends with the joint stuck for about a second: the encoder holds its count, rightly
    runs = np.diff(np.flatnonzero(np.diff(clean.columns["theta_c"]) != 0))
    assert runs.max() / clean.sample_rate_hz > 2 * STUCK_TIME
    assert not [f for f in check_record(clean, ARM).findings if f.channel == "theta_c"]


def test_a_torque_log_zeroed_during_the_slew_refuses_the_record(clean) -> None:
    k = int(np.argmax(clean.tau))  # accelerating
    tau = clean.tau.copy()
    tau[k - 1000:k + 1000] = 0.0
    with pytest.raises(InputError, match=r"column 'tau', rows .*holds 0 N m .* as no constant torque can move it"):
        check_record(_with(clean, "tau", tau), ARM)


def test_spikes_are_found_at_their_rows(clean) -> None:
    kappa = clean.columns["kappa_3"].copy()
    kappa[5000] += 0.05  # a glitch of a few times the channel's range
    kappa[8000:8002] -= 0.05
    quality = check_record(_with(clean, "kappa_3", kappa), ARM)
    (found,) = quality.findings
    assert (found.channel, found.check, found.rows, found.samples) == ("kappa_3", "spike", (5001, 8002), 3)
    assert "5001, 8001-8002" in found.what


@pytest.mark.parametrize(("name", "factor"), [("theta_t", -1.0), ("tip_acc", 1 / 9.81), ("tau", 0.2),
                                              ("kappa_2", 10.0), ("theta_c", 1e-12), ("kappa_5", -1.0)])
def test_a_mis_scaled_channel_is_named(clean, name: str, factor: float) -> None:
    mutated = _with(clean, name, clean.columns[name] * factor)
    if name == "tau":  # the record cannot do without it (its saturated stretch, now at 0.2 N m, is found first)
        with pytest.raises(InputError, match=r"column 'tau', rows \d+-\d+: "):
            check_record(mutated, ARM)
        return
    quality = check_record(mutated, ARM, required=())
    scaled = [f for f in quality.findings if f.check == "scale"]
    assert [f.channel for f in scaled] == [name], quality.findings
    assert name in quality.excluded


def test_a_calibration_error_of_a_few_percent_is_not_a_data_fault(clean) -> None:
    # a gain error well inside SCALE_FACTOR is the diagnosis's business (its sensor model), not a fault
    assert SCALE_FACTOR >= 2
    for name in ("theta_t", "tip_acc", "kappa_1", "tau"):
        assert check_record(_with(clean, name, 1.08 * clean.columns[name]), ARM).ok


def test_an_encoder_of_another_resolution_is_a_warning(clean) -> None:
    theta_c = clean.columns["theta_c"] * 1.25  # whole counts of an encoder of 12800 counts, not 16000
    quality = check_record(_with(clean, "theta_c", theta_c), ARM, required=("tau", "theta_c"))
    (found,) = [f for f in quality.findings if f.check == "quantisation"]
    assert found.usable and found.channel == "theta_c" and "encoder_counts_per_rev" in found.action
    assert "theta_c" not in quality.excluded


# ---------------------------------------------------------------------------------------------
# the studies: the JSON carries data_quality; refusals are one line, exit 2


def test_diagnose_refuses_a_broken_encoder_on_one_line(clean, tmp_path, capsys) -> None:
    theta_c = clean.columns["theta_c"].copy()
    theta_c[3000] = 1e30
    path = tmp_path / "broken.csv"
    write_record(path, _with(clean, "theta_c", theta_c))
    assert main(["diagnose", str(path), "--no-experiment", "--json"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: {path}: column 'theta_c', row 3001: ")


def test_identify_json_carries_data_quality_and_excludes_a_broken_gauge(tmp_path, capsys) -> None:
    from flexsym.bench.plant import Bench
    from flexsym.studies.identify.experiments import SweepDesign, run_profile, sweep_gains

    design = SweepDesign(2.0, 80.0, 6.0, 0.15, 5.0)
    profile = design.profile(ARM)
    record = run_profile(Bench(ARM, 8), profile, sweep_gains(design), 0).to_record()
    kappa = record.columns["kappa_4"].copy()
    kappa[10000:10600] = kappa[10000]
    path = tmp_path / "sweep.csv"
    write_record(path, _with(record, "kappa_4", kappa))
    assert main(["identify", str(path), "--modes", "2", "--json"]) == 0
    out = capsys.readouterr()
    quality = json.loads(out.out)["data_quality"]
    assert quality["excluded"] == ["kappa_4"]
    assert quality["channels"]["kappa_4"]["findings"][0]["rows"] == [10001, 10600]
    assert quality["channels"]["theta_c"] == {"usable": True, "findings": []}
    assert "warning:" in out.err and "'kappa_4'" in out.err


def test_the_manual_page_states_the_thresholds_of_the_code() -> None:
    from flexsym.studies import dataquality as dq

    page = (Path(__file__).resolve().parent.parent / "docs" / "data-quality.md").read_text(encoding="utf-8")
    stated = [f"`TORQUE_FACTOR` = {dq.TORQUE_FACTOR:g}", f"beyond {dq.SI_LIMIT:g}, which no arm",
              f"{dq.TORQUE_FACTOR:g} x `torque_max`",
              f"{dq.TIP_FACTOR:g} x what the torque bound gives the hub alone",
              f"{dq.KAPPA_FACTOR:g} x the curvature", f"plus {dq.REACH_MARGIN:g} rad",
              f"{dq.STUCK_TIME:g} s (and at least {dq.STUCK_SAMPLES} samples)", f"{dq.STUCK_MOVE:g} rad",
              f"{dq.SPIKE_Z:g} times the local scale",
              f"running median over {dq.SPIKE_WINDOW} samples", f"{dq.SPIKE_COUNTS} counts",
              f"more than {dq.SCALE_FACTOR:g}x",
              "one to three samples" if dq.MAX_SPIKE == 3 else f"{dq.MAX_SPIKE} samples",
              "a third of its frequency" if abs(dq.LOWPASS_SHARE - 1 / 3) < 1e-12 else "LOWPASS_SHARE"]
    assert [s for s in stated if s not in page] == []
    assert "half of `torque_max`" in page and dq.SPIKE_TORQUE == 0.5
