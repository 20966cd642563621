"""Arm files: TOML load/validate/save and the built-in presets.

The format is `docs/arm-format.md`. Everything is validated at the border: a file
that loads is complete and physically meaningful, so nothing downstream re-checks it.
"""

from __future__ import annotations

import math
import os
import re
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from flexsym.errors import InputError
from flexsym.files.atomic import write_text_atomic
from flexsym.model.arm import (
    Actuator,
    Arm,
    Beam,
    Friction,
    Joint,
    ModesSpec,
    Payload,
    Sensors,
    check_mode_count,
)

PRESETS = ("dma", "dma-identified", "dma-joint")


# ---------------------------------------------------------------------------------------------
# Reading and validation


class _Table:
    """A TOML table being consumed: every key read is ticked off, the rest are unknown keys."""

    def __init__(self, data: dict[str, Any], where: str, src: str):
        self.data, self.where, self.src, self.seen = data, where, src, set()

    def _key(self, key: str) -> str:
        return f"{self.src}: key '{self.where}{key}'"

    def get(self, key: str, default: Any = ...) -> Any:
        self.seen.add(key)
        if key not in self.data:
            if default is ...:
                raise InputError(f"{self._key(key)} is required but missing")
            return default
        return self.data[key]

    def number(self, key: str, default: Any = ..., *, positive: bool = False, allow_inf: bool = False) -> float:
        value = self.get(key, default)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise InputError(f"{self._key(key)} must be a number, got {value!r}")
        value = float(value)
        if math.isnan(value) or (math.isinf(value) and not allow_inf):
            raise InputError(f"{self._key(key)} must be finite, got {value!r}")
        if positive and value <= 0:
            raise InputError(f"{self._key(key)} must be > 0, got {value!r}")
        if value < 0:
            raise InputError(f"{self._key(key)} must be >= 0, got {value!r}")
        return value

    def numbers(self, key: str, length: int, *, lo: float, hi: float, hi_open: bool, default: Any = ...):
        value = self.get(key, default)
        if value is None:
            return None
        if not isinstance(value, list) or not all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in value
        ):
            raise InputError(f"{self._key(key)} must be a list of numbers, got {value!r}")
        if len(value) != length:
            raise InputError(f"{self._key(key)} has {len(value)} values but modes.count = {length}")
        for v in value:
            if not (math.isfinite(v) and lo <= v and (v < hi if hi_open else v <= hi)):
                bracket = ")" if hi_open else "]"
                raise InputError(f"{self._key(key)}: value {v!r} is outside [{lo:g}, {hi:g}{bracket}")
        return tuple(float(v) for v in value)

    def table(self, key: str, required: bool = False) -> _Table:
        value = self.get(key, ... if required else {})
        if not isinstance(value, dict):
            raise InputError(f"{self._key(key)} must be a table")
        return _Table(value, f"{self.where}{key}.", self.src)

    def done(self) -> None:
        unknown = sorted(set(self.data) - self.seen)
        if unknown:
            raise InputError(f"{self.src}: unknown key '{self.where}{unknown[0]}'")


def arm_from_dict(data: dict[str, Any], src: str = "<arm>") -> Arm:
    """Build and validate an Arm from parsed TOML; every problem names its key (docs/arm-format.md)."""
    top = _Table(data, "", src)
    name = top.get("name", "unnamed arm")
    if not isinstance(name, str):
        raise InputError(f"{src}: key 'name' must be a string")
    beam_t = top.table("beam", required=True)
    beam = Beam(*(beam_t.number(k, positive=True) for k in ("length", "EI", "rho")))
    beam_t.done()
    hub_t = top.table("hub", required=True)
    J0 = hub_t.number("J0")
    hub_t.done()
    pay_t = top.table("payload")
    payload = Payload(pay_t.number("Mp", 0.0), pay_t.number("Jp", 0.0))
    pay_t.done()
    modes_t = top.table("modes", required=True)
    count = check_mode_count(modes_t.get("count"), f"{src}: key 'modes.count'")
    damping = modes_t.numbers("damping", count, lo=0.0, hi=1.0, hi_open=True)
    freqs = modes_t.numbers("frequencies_hz", count, lo=1e-9, hi=math.inf, hi_open=True, default=None)
    dphi0 = modes_t.numbers("dphi0", count, lo=-math.inf, hi=math.inf, hi_open=True, default=None)
    if freqs is not None and any(b <= a for a, b in zip(freqs, freqs[1:], strict=False)):
        raise InputError(f"{src}: key 'modes.frequencies_hz' must be strictly increasing")
    if dphi0 is not None and freqs is None:
        raise InputError(f"{src}: key 'modes.dphi0' needs 'modes.frequencies_hz' beside it")
    modes_t.done()
    fr_t = top.table("friction")
    friction = Friction(fr_t.number("Fs", 0.0), fr_t.number("Fv", 0.0))
    fr_t.done()
    act_t = top.table("actuator")
    actuator = Actuator(
        act_t.number("torque_max", math.inf, positive=True, allow_inf=True),
        act_t.number("current_gain", 1.0, positive=True),
    )
    act_t.done()
    sen_t = top.table("sensors")
    counts = sen_t.get("encoder_counts_per_rev", 0)
    if isinstance(counts, bool) or not isinstance(counts, int) or counts < 0:
        raise InputError(f"{src}: key 'sensors.encoder_counts_per_rev' must be an integer >= 0, got {counts!r}")
    sensors = Sensors(counts, sen_t.number("sample_rate_hz", 4000.0, positive=True))
    sen_t.done()
    effects = _effects(top.table("effects"), src)
    joint = None
    if "joint" in data:
        joint_t = top.table("joint")
        joint = Joint(joint_t.number("stiffness", positive=True), joint_t.number("rotor_inertia", positive=True),
                      joint_t.number("damping", 0.0))
        joint_t.done()
    top.done()
    return Arm(name, beam, J0, ModesSpec(count, damping, freqs, dphi0), payload, friction, actuator, sensors,
               effects, joint)


def _effects(table: _Table, src: str) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for name, params in table.data.items():
        table.seen.add(name)
        if not isinstance(params, dict):
            raise InputError(f"{src}: key 'effects.{name}' must be a table")
        for key, value in params.items():
            if name == DISCOVERED:
                try:
                    discovered_term(key)
                except ValueError as exc:
                    raise InputError(f"{src}: key 'effects.{name}.{_key(key)}': {exc}") from None
            ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
            if not ok:
                raise InputError(f"{src}: key 'effects.{name}.{_key(key)}' must be a finite number, got {value!r}")
        if name == DISCOVERED and not params:
            raise InputError(f"{src}: key 'effects.{name}' has no term")
        out[name] = {k: float(v) for k, v in params.items()}
    return out


DISCOVERED = "discovered"
"""The effect whose table holds terms found by sparse regression (`flexsym.studies.diagnose.discover`), one key per
term."""

_NUMBER = r"(\d+(?:\.\d*)?(?:e[-+]?\d+)?)"
_TERMS = (("harmonic", re.compile(r"(sin|cos)\(([1-9]\d*) theta\)")), ("sgn", re.compile(r"sgn\(theta'\)")),
          ("friction_harmonic", re.compile(r"sgn\(theta'\) (sin|cos)\(([1-9]\d*) theta\)")),
          ("speed", re.compile(r"theta'")), ("speed2", re.compile(r"\|theta'\| theta'")),
          ("stribeck", re.compile(r"exp\(-\(theta'/" + _NUMBER + r"\)\^2\) sgn\(theta'\)")),
          ("acceleration", re.compile(r"theta''")), ("tau", re.compile(r"tau")),
          ("delayed", re.compile(r"tau\(t - ([1-9]\d*) dt\)")))
TERM_UNITS = {"sin": "N m", "cos": "N m", "sgn": "N m", "sgn_sin": "N m", "sgn_cos": "N m", "speed": "N m s/rad",
              "speed2": "N m s^2/rad^2", "stribeck": "N m", "acceleration": "N m s^2/rad", "tau": "-", "delayed": "-"}
"""Unit of each term family's coefficient (the term times it is a hub torque, N m)."""


def discovered_term(text: str) -> tuple[str, float]:
    """(family, parameter) of a term of [effects.discovered] (docs/arm-format.md): 'sin(8 theta)' -> ('sin', 8),
    'cos(k theta)', "sgn(theta')", "sgn(theta') cos(2 theta)" -> ('sgn_cos', 2) (friction along the turn, as the
    catalogue's position_dependent_friction), "sgn(theta') sin(k theta)", "theta'", "|theta'| theta'",
    "exp(-(theta'/v)^2) sgn(theta')" -> ('stribeck', v), "theta''", 'tau', 'tau(t - d dt)' -> ('delayed', d); the
    parameter is 0 where there is none. ValueError naming the grammar for anything else."""
    for family, pattern in _TERMS:
        m = pattern.fullmatch(text)
        if m is None:
            continue
        if family == "harmonic":
            return m.group(1), float(m.group(2))
        if family == "friction_harmonic":
            return "sgn_" + m.group(1), float(m.group(2))
        value = float(m.group(1)) if m.groups() else 0.0
        if family == "stribeck" and not value > 0:
            break
        return family, value
    raise ValueError(f"'{text}' is not a term (terms: 'sin(k theta)', 'cos(k theta)' for k = 1, 2, ...; "
                     "\"sgn(theta')\", \"sgn(theta') sin(k theta)\", \"sgn(theta') cos(k theta)\", \"theta'\", "
                     "\"|theta'| theta'\", \"exp(-(theta'/v)^2) sgn(theta')\" for v > 0 "
                     "rad/s; \"theta''\"; 'tau', 'tau(t - d dt)' for d = 1, 2, ... ticks)")


def _key(key: str) -> str:
    """A TOML key as written: bare if it can be, else quoted."""
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else _fmt(key)


def load_arm(path: str | os.PathLike) -> Arm:
    """Read and validate an arm file (TOML, docs/arm-format.md).

    Examples
    --------
    >>> import pathlib, tempfile
    >>> import flexsym as fx
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "my_arm.toml"
    >>> fx.save_arm(fx.preset("dma"), path)
    >>> fx.load_arm(path) == fx.preset("dma")  # the file holds the whole arm
    True
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"{p}: arm file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{p}: cannot read arm file ({exc.__class__.__name__})") from None
    return arm_from_toml(text, str(p))


def arm_from_toml(text: str, src: str = "<arm>") -> Arm:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{src}: not valid TOML ({exc})") from None
    return arm_from_dict(data, src)


def preset_toml(name: str) -> str:
    """The TOML text of a built-in arm."""
    if name not in PRESETS:
        raise InputError(f"preset: unknown arm '{name}' (known: {', '.join(PRESETS)})")
    return resources.files("flexsym.files.presets").joinpath(f"{name}.toml").read_text(encoding="utf-8")


def preset(name: str) -> Arm:
    """A built-in arm: `dma` (paper, Sect. 4, beam-model modes), `dma-identified`, or `dma-joint` (the DMA arm
    behind a harmonic-drive-like elastic joint, `flexsym.planning.joint.harmonic_drive_arm`).

    Examples
    --------
    >>> import flexsym as fx
    >>> arm = fx.preset("dma")
    >>> arm.name
    'DMA one-link flexible arm'
    >>> arm.beam.length, arm.modes.count  # m; flexible modes to plan with
    (0.655, 3)
    """
    return arm_from_toml(preset_toml(name), f"preset '{name}'")


# ---------------------------------------------------------------------------------------------
# Writing


def _fmt(v: Any) -> str:
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "inf" if math.isinf(v) else repr(v)
    return "[" + ", ".join(_fmt(x) for x in v) + "]"


def arm_to_toml(arm: Arm) -> str:
    """TOML text of an arm (docs/arm-format.md); `arm_from_toml(arm_to_toml(a)) == a`."""
    m = arm.modes
    tables: list[tuple[str, dict[str, Any]]] = [
        ("beam", {"length": arm.beam.length, "EI": arm.beam.EI, "rho": arm.beam.rho}),
        ("hub", {"J0": arm.J0}),
        ("payload", {"Mp": arm.payload.Mp, "Jp": arm.payload.Jp}),
        ("modes", {"count": m.count, "damping": m.damping, "frequencies_hz": m.frequencies_hz, "dphi0": m.dphi0}),
        ("friction", {"Fs": arm.friction.Fs, "Fv": arm.friction.Fv}),
        ("actuator", {"torque_max": arm.actuator.torque_max, "current_gain": arm.actuator.current_gain}),
        ("sensors", {"encoder_counts_per_rev": arm.sensors.encoder_counts_per_rev,
                     "sample_rate_hz": arm.sensors.sample_rate_hz}),
    ]
    if arm.joint is not None:
        j = arm.joint
        tables.append(("joint", {"stiffness": j.stiffness, "rotor_inertia": j.rotor_inertia, "damping": j.damping}))
    tables += [(f"effects.{name}", params) for name, params in arm.effects.items()]
    lines = [f"name = {_fmt(arm.name)}"]
    for title, body in tables:
        lines += ["", f"[{title}]"] + [f"{_key(k)} = {_fmt(v)}" for k, v in body.items() if v is not None]
    return "\n".join(lines) + "\n"


def save_arm(arm: Arm, path: str | os.PathLike) -> None:
    """Write the arm as an arm file (TOML, docs/arm-format.md) atomically; `load_arm` reads it back equal
    (example there)."""
    write_text_atomic(path, arm_to_toml(arm))
