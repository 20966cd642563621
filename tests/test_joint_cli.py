"""The command line on arms with a [joint] table: modes --json, plan --arm, joint published."""

import json
import math

import pytest

from flexsym.cli import main
from flexsym.files.armfile import arm_to_toml
from flexsym.model.modes import compute_modes
from flexsym.planning.joint import published_arm, published_case


@pytest.fixture
def joint_arm_file(tmp_path):
    path = tmp_path / "joint.toml"
    path.write_text(arm_to_toml(published_arm(2.0)), encoding="utf-8")
    return path


def _json(capsys, argv):
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_modes_json_has_the_joint(joint_arm_file, capsys, tmp_path):
    out = _json(capsys, ["modes", "--arm", str(joint_arm_file), "--json"])
    assert out["joint"]["stiffness"] == 100.0 and out["joint"]["rotor_inertia"] == 1.0
    assert out["joint"]["theta_m"] == out["dphi0"]  # the input gain is the rotor's angle
    assert out["J"] == pytest.approx(1.0 + 4.0 * 0.7**3 / 3 + 2.0 * 0.7**2, rel=1e-14)
    rigid = tmp_path / "rigid.toml"
    rigid.write_text(arm_to_toml(published_arm(2.0)).split("[joint]")[0], encoding="utf-8")
    assert "joint" not in _json(capsys, ["modes", "--arm", str(rigid), "--json"])


def test_plan_takes_a_joint_arm(joint_arm_file, capsys, tmp_path):
    csv = tmp_path / "plan.csv"
    out = _json(capsys, ["plan", "--arm", str(joint_arm_file), "--angle", "90", "--time", "1", "--degree", "15",
                         "--out", str(csv), "--json"])
    assert out["x_star"] is None
    assert out["joint"]["theta_m_end"] == pytest.approx(math.pi / 2, rel=1e-12)
    assert out["peak_torque"] == pytest.approx(published_case(2001)[0]["peak_torque"], rel=1e-3)
    assert csv.read_text().startswith("t,tau_d,")


def test_plan_refusal_on_a_joint_arm(joint_arm_file, capsys):
    assert main(["plan", "--arm", str(joint_arm_file), "--degree", "14"]) == 2
    assert capsys.readouterr().err.startswith("error: --degree")


def test_joint_published_writes_table_and_figure(tmp_path, capsys):
    out = _json(capsys, ["joint", "published", "--out", str(tmp_path), "--json"])
    assert len(out["cases"]) == 4
    assert (tmp_path / "joint_case.png").stat().st_size > 10_000
    table = (tmp_path / "table.md").read_text()
    f1 = compute_modes(published_arm(2.0)).frequencies_hz[0]  # FE-checked in test_joint_modes
    assert table.count("\n") == 6 and f"| 2 | 1 | {f1:.4f}, " in table
