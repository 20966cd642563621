"""Arm files (docs/arm-format.md): every refusal names its key, round trips, the paper's presets."""

import copy
import json
import math
import tomllib
from pathlib import Path

import pytest

from flexsym.cli import main
from flexsym.errors import InputError
from flexsym.files.armfile import arm_from_toml, arm_to_toml, load_arm, preset, preset_toml, save_arm
from flexsym.model.arm import Actuator, Arm, Beam, Friction, ModesSpec, Payload, Sensors

BASE = tomllib.loads(preset_toml("dma-identified"))  # a complete, valid file with every table


def _value(v) -> str:
    """TOML for one value; dicts become inline tables, so a whole file is one `key = value` per line."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else "-inf" if v == -math.inf else repr(v))
    if isinstance(v, int):
        return str(v)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    return "{" + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + "}"


def _write(path: Path, data: dict) -> Path:
    path.write_text("".join(f"{k} = {_value(v)}\n" for k, v in data.items()), encoding="utf-8")
    return path


_DELETE = object()


def _edited(keypath: str, value) -> dict:
    data = copy.deepcopy(BASE)
    *parents, last = keypath.split(".")
    table = data
    for p in parents:
        table = table.setdefault(p, {})
    if value is _DELETE:
        del table[last]
    else:
        table[last] = value
    return data


def _refused(tmp_path: Path, data: dict) -> str:
    path = _write(tmp_path / "arm.toml", data)
    with pytest.raises(InputError) as info:
        load_arm(path)
    msg = str(info.value)
    assert "\n" not in msg and str(path) in msg, msg
    return msg


NUMBERS = ["beam.length", "beam.EI", "beam.rho", "hub.J0", "payload.Mp", "payload.Jp", "friction.Fs", "friction.Fv",
           "actuator.torque_max", "actuator.current_gain", "sensors.sample_rate_hz"]
LISTS = ["modes.damping", "modes.frequencies_hz", "modes.dphi0"]
TABLES = ["beam", "hub", "payload", "modes", "friction", "actuator", "sensors", "effects"]

REFUSALS = (
    # missing required values (tables and keys)
    [(k, _DELETE, k) for k in ["beam", "beam.length", "beam.EI", "beam.rho", "hub", "hub.J0", "modes", "modes.count",
                               "modes.damping"]]
    # wrong types
    + [(k, bad, k) for k in NUMBERS for bad in ("1.0", True, [1.0], {"a": 1.0})]
    + [(k, bad, k) for k in LISTS for bad in (0.5, "0.1", [0.1, "x", 0.1], [0.1, True, 0.1], {"a": 1.0})]
    + [(k, bad, k) for k in TABLES for bad in (3, "x", [1.0])]
    + [("name", 3, "name"), ("effects.extra_inertia", 1.0, "effects.extra_inertia"),
       ("effects.extra_inertia", {"J": "big"}, "effects.extra_inertia.J"),
       ("effects.extra_inertia", {"J": True}, "effects.extra_inertia.J")]
    + [("modes.count", bad, "modes.count") for bad in (2.5, "3", True, [3])]
    + [("sensors.encoder_counts_per_rev", bad, "sensors.encoder_counts_per_rev") for bad in (1.5, "16000", True, -1)]
    # non-finite numbers (torque_max = inf means "no saturation" and is allowed, see below)
    + [(k, bad, k) for k in NUMBERS for bad in (math.nan, math.inf, -math.inf) if (k, bad) != ("actuator.torque_max",
                                                                                              math.inf)]
    + [("modes.damping", [1e-4, math.nan, 8e-3], "modes.damping"),
       ("modes.frequencies_hz", [14.4, math.inf, 69.3], "modes.frequencies_hz"),
       ("modes.dphi0", [11.7, math.nan, 8.7], "modes.dphi0"),
       ("modes.dphi0", [11.7, -math.inf, 8.7], "modes.dphi0"),
       ("effects.extra_inertia", {"J": math.nan}, "effects.extra_inertia.J")]
    # out of range
    + [(k, bad, k) for k in ["beam.length", "beam.EI", "beam.rho"] for bad in (0.0, -1.0, 0)]
    + [(k, -1e-9, k) for k in ["hub.J0", "payload.Mp", "payload.Jp", "friction.Fs", "friction.Fv"]]
    + [(k, bad, k) for k in ["actuator.torque_max", "actuator.current_gain", "sensors.sample_rate_hz"]
       for bad in (0.0, -1.0)]
    + [("modes.damping", bad, "modes.damping") for bad in ([1e-4, -1e-3, 8e-3], [1e-4, 1.0, 8e-3], [1e-4, 1e-3, 2.0])]
    + [("modes.frequencies_hz", bad, "modes.frequencies_hz") for bad in ([0.0, 34.2, 69.3], [-14.4, 34.2, 69.3],
                                                                          [14.4, 69.3, 34.2], [14.4, 14.4, 69.3])]
    + [("modes.count", bad, "modes.count") for bad in (0, -1, 31)]
    # list length != count
    + [("modes.damping", [1e-4, 1e-3], "modes.damping"), ("modes.frequencies_hz", [14.4, 34.2, 69.3, 90.0],
                                                           "modes.frequencies_hz"),
       ("modes.dphi0", [11.7699, 16.4439], "modes.dphi0"), ("modes.count", 4, "modes.damping")]
    # a dphi0 without the identified frequencies it belongs to
    + [("modes.frequencies_hz", _DELETE, "modes.dphi0")]
    # unknown keys at every level
    + [(k, 1.0, k) for k in ["colour", "beam.lenght", "hub.J1", "payload.M", "modes.counts", "friction.Fc",
                              "actuator.gain", "sensors.rate"]]
)


@pytest.mark.parametrize(("keypath", "value", "named"), REFUSALS,
                         ids=[f"{k}={'<deleted>' if v is _DELETE else v!r}" for k, v, _ in REFUSALS])
def test_refusal_names_the_key(tmp_path, keypath, value, named):
    msg = _refused(tmp_path, _edited(keypath, value))
    assert f"'{named}'" in msg, msg


def test_every_kind_of_key_is_covered():
    """The refusal table exercises every key a valid file has, so a new key cannot slip in untested."""
    keys = {f"{t}.{k}" for t, body in BASE.items() if isinstance(body, dict) for k in body} | {"name"}
    tested = {named for _, _, named in REFUSALS}
    assert keys <= tested, keys - tested


@pytest.mark.parametrize("text", ["beam = [", "name = 'a'\nname = 'b'\n", "[beam\nlength = 1", "x = = 1"])
def test_bad_toml(tmp_path, text):
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(InputError, match="not valid TOML") as info:
        load_arm(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="arm file not found") as info:
        load_arm(tmp_path / "nowhere.toml")
    assert "nowhere.toml" in str(info.value)


def test_unknown_preset():
    with pytest.raises(InputError, match="^preset: unknown arm 'dmx'"):
        preset("dmx")


def test_accepted_edges(tmp_path):
    """What the format allows: J0 = 0 (a pinned link), no payload table, no saturation, zero damping, effects."""
    data = _edited("hub.J0", 0.0)
    del data["payload"]
    data["actuator"]["torque_max"] = math.inf
    data["modes"]["damping"] = [0.0, 0.0, 0.0]
    data["effects"] = {"gravity": {"g": 9.81, "tilt": 0}}
    arm = load_arm(_write(tmp_path / "arm.toml", data))
    assert arm.J0 == 0.0 and arm.payload == Payload(0.0, 0.0) and arm.actuator.torque_max == math.inf
    assert arm.modes.damping == (0.0, 0.0, 0.0) and arm.effects == {"gravity": {"g": 9.81, "tilt": 0.0}}


ODD = Arm(
    name='odd "quoted" arm \\ with a backslash',
    beam=Beam(1.25, 3.5e1, 0.1 + 0.2),  # 0.30000000000000004: repr must round-trip the last bit
    J0=1e-3 / 3,
    modes=ModesSpec(2, (0.0, 0.999), (1.0 / 3, 7.25), (-2.5, 1e-300)),
    payload=Payload(0.5, 2e-4),
    friction=Friction(0.0, 1.0 / 7),
    actuator=Actuator(math.inf, 0.3),
    sensors=Sensors(0, 1234.5),
    effects={"position_dependent_friction": {"amplitude": 0.7, "phase": -0.9}, "delay": {"seconds": 2.5e-4}},
)


@pytest.mark.parametrize("arm", [preset("dma"), preset("dma-identified"), ODD], ids=["dma", "dma-identified", "odd"])
def test_save_load_round_trip(tmp_path, arm):
    path = tmp_path / "sub" / "arm.toml"
    save_arm(arm, path)
    assert load_arm(path) == arm
    assert arm_to_toml(load_arm(path)) == path.read_text(encoding="utf-8")
    assert list(path.parent.iterdir()) == [path]  # the atomic write leaves no temporary file behind


def test_preset_dma_is_the_paper_arm():
    """Sect. 4 of the paper: every value of the experimental arm."""
    a = preset("dma")
    assert (a.beam.length, a.beam.EI, a.beam.rho, a.J0) == (0.655, 6.22, 0.7733, 1.888e-3)
    assert a.payload == Payload(0.0, 0.0)
    assert a.modes == ModesSpec(3, (1e-4, 1e-3, 8e-3), None, None)
    assert a.friction == Friction(0.0504, 0.0282)
    assert a.actuator == Actuator(1.0, 0.2966)
    assert a.sensors == Sensors(16000, 4000.0)  # 4000 pulses/turn x 4, 4 kHz
    assert a.effects == {}
    # J = J0 + rho l^3/3 (no payload), to rounding
    assert a.J == pytest.approx(1.888e-3 + 0.7733 * 0.655**3 / 3, rel=1e-15)


def test_preset_dma_identified():
    a, b = preset("dma-identified"), preset("dma")
    assert a.modes == ModesSpec(3, (1e-4, 1e-3, 8e-3), (14.4, 34.2, 69.3), (11.7699, 16.4439, 8.6898))
    assert (a.beam, a.J0, a.payload, a.friction, a.actuator, a.sensors) == (b.beam, b.J0, b.payload, b.friction,
                                                                             b.actuator, b.sensors)


def test_with_modes():
    dma = preset("dma")
    assert dma.with_modes(5).modes.damping == (1e-4, 1e-3, 8e-3, 8e-3, 8e-3)  # the last value repeats
    ident = preset("dma-identified").with_modes(2)
    assert ident.modes == ModesSpec(2, (1e-4, 1e-3), (14.4, 34.2), (11.7699, 16.4439))
    for bad in (0, 31):
        with pytest.raises(InputError, match="^n_modes"):
            dma.with_modes(bad)
    with pytest.raises(InputError, match="^n_modes 4: .*identified values for only 3 modes"):
        preset("dma-identified").with_modes(4)


@pytest.mark.parametrize("name", ["dma", "dma-identified"])
def test_arm_show_prints_a_loadable_file(capsys, name):
    assert main(["arm", "show", "--preset", name]) == 0
    out = capsys.readouterr().out
    assert arm_from_toml(out) == preset(name)
