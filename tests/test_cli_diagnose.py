"""`flexsym diagnose`: records made by `flexsym simulate --effect` in, the effect, the augmented arm file, the report
and the figures out; refusals are one line on stderr, exit status 2, no output file."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from flexsym.bench.effects import parse_effect
from flexsym.bench.experiment import simulated_record
from flexsym.bench.laws import Move
from flexsym.cli import main
from flexsym.files.armfile import load_arm, preset, preset_toml
from flexsym.files.record import read_record, write_record

EFFECT = "position_dependent_friction:a=0.3,phase=1"


@pytest.fixture(scope="module")
def bench_files(tmp_path_factory):
    """Two PD slews of the dma arm with friction that varies along a turn, and the dma arm file."""
    d = tmp_path_factory.mktemp("bench")
    for name, move in (("a.csv", []), ("b.csv", ["--from", "180", "--angle", "-120", "--time", "1.8", "--seed", "1"])):
        assert main(["simulate", "--preset", "dma", "--effect", EFFECT, *move, "--out", str(d / name)]) == 0
    (d / "dma.toml").write_text(preset_toml("dma"))
    return d


def _run(capsys, *argv) -> dict:
    assert main(["diagnose", *argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_diagnose_finds_the_effect_and_writes_the_augmented_arm(bench_files, capsys, tmp_path) -> None:
    d = bench_files
    out, report, figs = tmp_path / "aug.toml", tmp_path / "report.md", tmp_path / "figs"
    res = _run(capsys, str(d / "a.csv"), str(d / "b.csv"), "--arm", str(d / "dma.toml"), "--out", str(out),
               "--report", str(report), "--plot", str(figs))
    assert res["effect"] == "position_dependent_friction"
    assert res["parameters"]["a"] == pytest.approx(0.3, rel=0.02)
    assert abs(math.remainder(res["parameters"]["phase"] - 1.0, 2 * math.pi)) < 0.02
    assert "rad" in res["metric"] and res["error_after"] <= 0.5 * res["error_before"]
    assert [r["effect"] for r in res["ranking"]][0] == "position_dependent_friction"
    assert {"effect", "score", "parameters"} <= set(res["ranking"][0])
    assert res["experiment"]["rms_error_after"] <= res["experiment"]["rms_error_before"]
    arm = load_arm(out)
    assert set(arm.effects) == {"position_dependent_friction"}
    assert "## Ranking" in report.read_text() and "position_dependent_friction" in report.read_text()
    assert sorted(p.name for p in figs.iterdir()) == sorted(f"{n}.png" for n in (
        "replay", "prediction", "spectrum", "ranking", "correlations", "experiment"))
    # the simulator reads the effect from the augmented file: the same slew with it declared and none added
    # ends where the recorded one did
    rec = tmp_path / "again.csv"
    assert main(["simulate", "--arm", str(out), "--out", str(rec)]) == 0
    capsys.readouterr()
    again, first = read_record(rec).columns["theta_c"], read_record(d / "a.csv").columns["theta_c"]
    assert np.max(np.abs(again - first)) <= 2 * 2 * math.pi / 16000  # two counts (the fitted a, phase)


def test_a_clean_record_is_clean(capsys, slew_record_path) -> None:
    res = _run(capsys, str(slew_record_path), "--preset", "dma", "--no-experiment")
    assert res["effect"] == "none" and res["parameters"] == {}
    assert res["error_after"] == res["error_before"] and "experiment" not in res


def _write_variant(path, source, **change):
    r = read_record(source)
    cols = dict(r.columns)
    meta = {k: v for k, v in r.metadata.items() if k not in ("format", "sample_rate_hz")}
    rate = change.pop("rate", r.sample_rate_hz)
    n = change.pop("n", r.n_samples)
    step = int(round(r.sample_rate_hz / rate))
    cols = {k: np.asarray(v)[: n : step] for k, v in cols.items()}
    cols["t"] = np.arange(len(cols["t"])) / rate
    cols.update(change.pop("columns", {}))
    meta.update(change)
    write_record(path, cols, sample_rate_hz=rate, **meta)
    return str(path)


@pytest.mark.parametrize(("variant", "extra", "message"), [
    ({"rate": 2000.0}, ["A"], "sampled at 4000 Hz, but"),
    ({"arm": "another arm"}, ["A"], "diagnose records of one arm together"),
    ({"n": 2000}, [], "0.5 s is too short"),
    ({"columns": {"theta_c": np.zeros(12800)}}, [], "the joint does not move"),
    (None, ["--effects", "nonsense"], "--effects: unknown effect 'nonsense'"),
    (None, ["--time", "-1"], "--time must be a finite number > 0"),
    (None, ["--materiality", "0"], "--materiality must be a finite number > 0"),
    (None, ["--materiality", "nan"], "--materiality must be a finite number > 0"),
    (None, ["--arm", "missing.toml"], "missing.toml: arm file not found"),
    (None, ["missing.csv"], "missing.csv"),
])
def test_refusals(bench_files, capsys, tmp_path, variant, extra, message) -> None:
    a = str(bench_files / "a.csv")
    files = [a] if variant is None else [_write_variant(tmp_path / "v.csv", a, **variant)]
    files += [a if e == "A" else e for e in extra if e == "A" or e.endswith(".csv")]
    flags = [e for e in extra if e != "A" and not e.endswith(".csv")]
    if "--arm" not in flags:
        flags += ["--preset", "dma"]
    out = tmp_path / "aug.toml"
    assert main(["diagnose", *files, *flags, "--out", str(out)]) == 2
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert captured.out == "" and len(lines) == 1 and message in lines[0], captured.err
    assert not out.exists()


def test_an_arm_declaring_the_only_candidate_is_refused_without_traceback(bench_files, tmp_path) -> None:
    arm = tmp_path / "declared.toml"
    arm.write_text(preset_toml("dma") + "\n[effects.position_dependent_friction]\na = 0.3\nphase = 1.0\n")
    out = tmp_path / "aug.toml"
    p = subprocess.run([sys.executable, "-c", "import sys; from flexsym.cli import main; sys.exit(main())",
                        "diagnose", str(bench_files / "a.csv"), "--arm", str(arm), "--effects",
                        "position_dependent_friction", "--out", str(out)], capture_output=True, text=True)
    assert p.returncode == 2 and p.stdout == "" and "Traceback" not in p.stderr
    assert p.stderr.count("\n") == 1 and "no candidate effect left to try" in p.stderr
    assert not out.exists()


def test_a_rejected_answer_and_an_unexplained_residual(tmp_path, capsys) -> None:
    # a 6 % stiffer beam with only the torque gain to try: the gain fits the windows but replays the record
    # worse, so it is rejected with its numbers, and the residual is reported as unexplained
    rec = tmp_path / "stiff.csv"
    write_record(rec, simulated_record(preset("dma"), Move(theta_f=math.pi, T=2.2),
                                       (parse_effect("beam_stiffness:factor=1.06"),)))
    (tmp_path / "dma.toml").write_text(preset_toml("dma"))
    capsys.readouterr()
    res = _run(capsys, str(rec), "--arm", str(tmp_path / "dma.toml"), "--effects", "torque_gain", "--no-experiment")
    assert res["effect"] == "unexplained" and res["parameters"] == {}
    (rej,) = res["rejected"]
    assert rej["effect"] == "torque_gain" and rej["replay_error_after"] > rej["replay_error_before"]
    assert res["error_after"] == res["error_before"] and res["evidence"]["significant"]
    assert main(["diagnose", str(rec), "--arm", str(tmp_path / "dma.toml"), "--effects", "torque_gain",
                 "--no-experiment"]) == 0
    text = capsys.readouterr().out
    assert "effect: unexplained" in text and "rejected: torque_gain (the replay error rises" in text
