"""The `discovered` effect (issue 12 item 4): terms of the diagnosis' library as an [effects.discovered] table
of the arm file, its refusals, and how the bench and the compensated feedforward apply it."""

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from flexsym.bench.compensation import compensation
from flexsym.bench.controllers import OpenLoop
from flexsym.bench.effects import (
    FRICTION_HARMONICS,
    DiscoveredTorque,
    Effect,
    EffectSetting,
    discovered_command,
    parse_effect,
    setting,
)
from flexsym.bench.experiment import simulated_record
from flexsym.bench.laws import Move
from flexsym.bench.plant import Bench, simulate
from flexsym.cli import main
from flexsym.cli.diagnose import _summary
from flexsym.errors import InputError
from flexsym.files.armfile import arm_from_toml, arm_to_toml, discovered_term, load_arm, preset, preset_toml
from flexsym.files.record import read_record
from flexsym.studies.diagnose.evidence import terms
from flexsym.studies.diagnose.loop import augmented_arm, replay_check

ARM = preset("dma")
QUIET = {"encoder": False, "noise": None}
DRIVE = OpenLoop(0.3 * np.sin(np.arange(2000) / 90.0) + 0.12)


def test_every_library_term_is_a_term_of_the_arm_file() -> None:
    parsed = [discovered_term(t) for t in terms()]
    assert parsed[:4] == [("sin", 1.0), ("cos", 1.0), ("sin", 2.0), ("cos", 2.0)]
    assert ("stribeck", 0.03) in parsed and ("delayed", 4.0) in parsed and ("tau", 0.0) in parsed
    assert len(set(parsed)) == len(parsed)


@pytest.mark.parametrize("term", ["sin(0 theta)", "sin(8theta)", "sin(-1 theta)", "tan(2 theta)", "theta'''",
                                  "exp(-(theta'/0)^2) sgn(theta')", "tau(t + 1 dt)", "tau(t - 0 dt)", ""])
def test_what_is_not_a_term(term) -> None:
    with pytest.raises(ValueError, match="is not a term"):
        discovered_term(term)


def _arm_file(tmp_path: Path, table: str) -> Path:
    path = tmp_path / "arm.toml"
    path.write_text(preset_toml("dma") + "\n[effects.discovered]\n" + table, encoding="utf-8")
    return path


def test_the_table_round_trips_and_loads(tmp_path) -> None:
    path = _arm_file(tmp_path, '"sin(8 theta)" = 0.005\n"tau(t - 2 dt)" = -0.01\n"|theta\'| theta\'" = 1e-4\n')
    arm = load_arm(path)
    assert arm.effects["discovered"] == {"sin(8 theta)": 0.005, "tau(t - 2 dt)": -0.01, "|theta'| theta'": 1e-4}
    assert arm_from_toml(arm_to_toml(arm)) == arm
    assert '"sin(8 theta)" = 0.005' in arm_to_toml(arm)


@pytest.mark.parametrize("table, key, why", [
    ('"sin(x)" = 0.005\n', '"sin(x)"', "is not a term"),
    ('"sin(8 theta)" = nan\n', '"sin(8 theta)"', "must be a finite number"),
    ('"cos(3 theta)" = inf\n', '"cos(3 theta)"', "must be a finite number"),
    ('"tau" = "0.1"\n', "tau", "must be a finite number"),
    ('"tau" = [0.1, 0.2]\n', "tau", "must be a finite number"),
    ("", "effects.discovered", "has no term"),
])
def test_refusals_name_the_file_and_the_key(tmp_path, table, key, why) -> None:
    path = _arm_file(tmp_path, table)
    with pytest.raises(InputError) as info:
        load_arm(path)
    msg = str(info.value)
    assert msg.startswith(f"{path}: key '") and key in msg and why in msg and "\n" not in msg, msg


def test_refusals_on_the_command_line() -> None:
    with pytest.raises(InputError, match="is not a term"):
        parse_effect("discovered:sin(x)=0.1")
    with pytest.raises(InputError, match="needs at least one term"):
        parse_effect("discovered")
    assert dict(parse_effect("discovered:sin(8 theta)=0.005").values) == {"sin(8 theta)": 0.005}


def _run(*effects: EffectSetting, friction: bool = True):
    return simulate(Bench(ARM, 3, friction=friction, effects=effects, **QUIET), DRIVE, 0.5)


def test_a_harmonic_on_the_bench_is_the_external_torque_it_names() -> None:
    cogging = Effect("cogging", "external", "reference", (), lambda: (lambda t, th: 0.005 * math.sin(8 * th)))
    a = _run(parse_effect("discovered:sin(8 theta)=0.005"))
    b = _run(EffectSetting(cogging, {}))
    assert np.max(np.abs(a.x - b.x)) < 1e-12 and np.max(np.abs(a.x - _run().x)) > 1e-4


def test_friction_harmonics_are_terms_and_the_catalogues_friction_along_the_turn() -> None:
    # the library's friction harmonics are the harmonics the catalogue fits position_dependent_friction at; on the
    # bench, -Fs a (cos phase sgn(theta') cos(k theta) + sin phase sgn(theta') sin(k theta)) is that friction held
    # over a tick outside the stick-slip: while the joint slides one way the two agree to the tick of lag
    assert discovered_term("sgn(theta') cos(2 theta)") == ("sgn_cos", 2.0)
    assert {("sgn_sin", k) for k in FRICTION_HARMONICS} <= {discovered_term(t) for t in terms()}
    a_, phase, fs = 0.3, 1.0, ARM.friction.Fs
    term = parse_effect(f"discovered:sgn(theta') cos(2 theta)={-fs * a_ * math.cos(phase)},"
                        f"sgn(theta') sin(2 theta)={-fs * a_ * math.sin(phase)}")
    drive = OpenLoop(np.full(2000, 0.3))  # 0.3 N m against 0.1 N m of friction: the joint slides all along
    run = lambda *e: simulate(Bench(ARM, 3, effects=e, **QUIET), drive, 0.5)  # noqa: E731
    a, b, none = run(term), run(parse_effect(f"position_dependent_friction:a={a_},phase={phase},k=2")), run()
    assert np.max(np.abs(b.theta_c - none.theta_c)) > 1e-3
    assert np.max(np.abs(a.theta_c - b.theta_c)) < 0.01 * np.max(np.abs(b.theta_c - none.theta_c))


def test_a_speed_term_on_the_bench_is_viscous_friction_held_over_a_tick() -> None:
    # -c theta' from the backward difference of the joint angle against the bench's exact viscous friction: the
    # difference is the tick of lag, small against what the term does
    c = 0.01
    a, b, none = (_run(parse_effect(f"discovered:theta'={-c}")), _run(parse_effect(f"viscous_friction:delta={c}")),
                  _run())
    assert np.max(np.abs(a.theta_c - b.theta_c)) < 0.01 * np.max(np.abs(b.theta_c - none.theta_c))


def test_torque_terms_are_a_command_stage() -> None:
    stage = discovered_command(2.5e-4, {"tau": 0.1, "tau(t - 2 dt)": -0.05, "sin(8 theta)": 1.0})
    u = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    assert [stage(x) for x in u] == pytest.approx(1.1 * u - 0.05 * np.r_[0.0, 0.0, u[:-2]])
    # on the bench: tau = c is a torque gain of 1 + c
    a = _run(parse_effect("discovered:tau=0.05"), friction=False)
    b = _run(parse_effect("torque_gain:factor=1.05"), friction=False)
    assert np.allclose(a.tau_motor, b.tau_motor, rtol=1e-14, atol=0) and np.max(np.abs(a.x - b.x)) < 1e-12


def test_the_motion_terms_restart_with_each_run() -> None:
    e = DiscoveredTorque({"theta'": 1.0, "theta''": 1.0})
    first = [e(k * 0.1, 0.3 * k) for k in range(4)]
    assert first == pytest.approx([0.0, 3.0 + 30.0, 3.0, 3.0])
    assert [e(k * 0.1, 0.3 * k) for k in range(4)] == pytest.approx(first)  # t starts again: a new run


def test_the_compensated_feedforward_cancels_the_terms() -> None:
    arm = dataclasses.replace(ARM, effects={"discovered": {"sin(8 theta)": 0.005, "tau": 0.04}})
    c = compensation(arm)
    assert c.gain == pytest.approx(1.04)
    t = np.linspace(0.0, 1.0, 401)
    theta, speed = 0.5 * t**2, t
    plain = compensation(ARM).torque(t, theta, speed)
    assert c.torque(t, theta, speed) - plain == pytest.approx(-0.005 * np.sin(8 * theta), abs=1e-15)


def test_the_command_line_discovers_writes_and_replays_the_terms(tmp_path, capsys) -> None:
    # two slews with a cogging torque given as a discovered term, diagnosed against the plain arm file: the term
    # comes back, the augmented file carries it, and the bench that reads that file replays the first record
    term = "discovered:sin(8 theta)=0.005"
    for name, move in (("a.csv", []), ("b.csv", ["--from", "180", "--angle", "-120", "--time", "1.8", "--seed", "1"])):
        assert main(["simulate", "--preset", "dma", "--effect", term, *move, "--out", str(tmp_path / name)]) == 0
    capsys.readouterr()
    out = tmp_path / "aug.toml"
    assert main(["diagnose", str(tmp_path / "a.csv"), str(tmp_path / "b.csv"), "--preset", "dma", "--out", str(out),
                 "--no-experiment", "--plot", str(tmp_path / "figs"), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["effect"] == "discovered" and [t["term"] for t in res["terms"]] == ["sin(8 theta)"]
    assert res["terms"][0]["coefficient"] == pytest.approx(0.005, rel=0.03) and res["terms"][0]["unit"] == "N m"
    assert res["error_after"] < 0.1 * res["error_before"] and res["discovery"]["kept"]
    assert set(load_arm(out).effects) == {"discovered"} and "[effects.discovered]" in out.read_text()
    assert "sin(8 theta)" in _summary(res).splitlines()[1] and len(res["figures"]) == 5  # no experiment figure
    again = tmp_path / "again.csv"
    assert main(["simulate", "--arm", str(out), "--out", str(again)]) == 0
    a, b = read_record(again).columns["theta_c"], read_record(tmp_path / "a.csv").columns["theta_c"]
    assert np.max(np.abs(a - b)) <= 2 * 2 * math.pi / 16000  # two counts (the fitted coefficient)


def test_terms_whose_replay_diverges_replay_as_infinitely_bad() -> None:
    # 50 N m s/rad pushing along the speed: the open-loop replay blows up to nan; it must come back as an error of
    # inf (so the never-worse rule rejects the terms), not as a crash of the diagnosis
    arm = preset("dma")
    rec = simulated_record(arm, Move(theta_f=math.pi, T=2.2))
    r = replay_check(rec, arm, augmented_arm(arm, (setting("discovered", {"theta'": 50.0}, "test"),)), 8)
    assert math.isfinite(r.rms_before) and r.rms_after == math.inf
