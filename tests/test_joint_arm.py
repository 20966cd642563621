"""The [joint] table of arm files: loading, refusals, round trip, `arm show`; and an arm without it unchanged.

The golden check compares today's modes and plans of rigid-joint arms, to a tolerance set by their
conditioning, with arrays written by the code before the elastic joint existed (tests/data/rigid_golden.npz, made
by tests/make_rigid_golden.py from main at 5653662).
"""

import copy
import dataclasses
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from make_rigid_golden import arrays

from flexsym.cli import main
from flexsym.errors import InputError
from flexsym.files.armfile import arm_from_dict, arm_from_toml, arm_to_toml, load_arm, preset, preset_toml
from flexsym.model.arm import Joint

GOLDEN = Path(__file__).parent / "data" / "rigid_golden.npz"
JOINT = {"stiffness": 100.0, "rotor_inertia": 1.0, "damping": 0.2}


def _data(**joint) -> dict:
    data = tomllib.loads(preset_toml("dma"))
    data["joint"] = {k: v for k, v in (JOINT | joint).items() if v is not None}
    return data


def test_joint_loads_and_round_trips():
    arm = arm_from_dict(_data(), "arm.toml")
    assert arm.joint == Joint(100.0, 1.0, 0.2)
    assert arm_from_toml(arm_to_toml(arm)) == arm
    assert arm.J == pytest.approx(preset("dma").J + 1.0, rel=1e-15)
    assert arm_from_dict(_data(damping=None)).joint.damping == 0.0
    zero_hub = copy.deepcopy(_data())
    zero_hub["hub"]["J0"] = 0.0  # with a joint all the inertia may be on the motor side
    assert arm_from_dict(zero_hub).J0 == 0.0


def test_no_joint_table_is_the_rigid_joint():
    arm = preset("dma")
    assert arm.joint is None
    assert "[joint]" not in arm_to_toml(arm)


BAD = ([(k, v) for k in ("stiffness", "rotor_inertia") for v in (0.0, -1.0, math.nan, math.inf, "1", True, None)]
       + [("damping", v) for v in (-1e-9, math.nan, math.inf, "0", False)])


@pytest.mark.parametrize(("key", "value"), BAD, ids=[f"{k}={v!r}" for k, v in BAD])
def test_joint_refusals_name_file_and_key(key, value):
    data = _data()
    if value is None:
        del data["joint"][key]
    else:
        data["joint"][key] = value
    with pytest.raises(InputError) as err:
        arm_from_dict(data, "arm.toml")
    assert str(err.value).startswith(f"arm.toml: key 'joint.{key}'"), str(err.value)


def test_joint_unknown_key():
    with pytest.raises(InputError, match=r"^arm.toml: unknown key 'joint.backlash'$"):
        arm_from_dict(_data(backlash=0.1), "arm.toml")


def test_joint_not_a_table():
    data = tomllib.loads(preset_toml("dma")) | {"joint": 3.0}
    with pytest.raises(InputError, match=r"^arm.toml: key 'joint' must be a table"):
        arm_from_dict(data, "arm.toml")


def test_arm_show_prints_the_joint(tmp_path, capsys):
    path = tmp_path / "arm.toml"
    path.write_text(arm_to_toml(arm_from_dict(_data())), encoding="utf-8")
    assert main(["arm", "show", "--arm", str(path)]) == 0
    shown = capsys.readouterr().out
    assert "[joint]" in shown and load_arm(path).joint == Joint(100.0, 1.0, 0.2)
    bad = tmp_path / "bad.toml"
    bad.write_text(shown.replace("stiffness = 100.0", "stiffness = -5.0"), encoding="utf-8")
    assert main(["arm", "show", "--arm", str(bad)]) == 2
    assert f"{bad}: key 'joint.stiffness' must be > 0" in capsys.readouterr().err


# The arrays come from a bracketing root search at machine precision and well-conditioned solves (normalised
# time): inputs perturbed by 4 ulp move every array by at most 2e-15 of its largest entry, and another CPU's or
# library's last bits do the same. 1e-12 of scale leaves a 500x margin for that and still catches any change of the
# method, which moves these arrays by 1e-8 or more.
GOLDEN_RTOL = 1e-12


def test_rigid_arms_are_unchanged_by_the_joint():
    golden = np.load(GOLDEN)
    now = arrays()
    assert set(now) == set(golden.files)
    for key in golden.files:
        assert now[key].shape == golden[key].shape, key
        scale = max(float(np.max(np.abs(golden[key]))), np.finfo(float).tiny)
        np.testing.assert_allclose(now[key], golden[key], rtol=0, atol=GOLDEN_RTOL * scale, err_msg=key)


def test_replace_keeps_joint_field_optional():
    assert dataclasses.replace(preset("dma"), joint=None) == preset("dma")
