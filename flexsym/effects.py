"""The catalogue of physical effects the planning model leaves out.

An effect is a small definition: a name, named parameters with units and defaults, and a
builder saying how it acts on the simulated bench. There are four ways to act, one per kind:

* ``friction``: ``build(friction: JointFriction, **values) -> JointFriction`` changes the joint
  friction law (levels that depend on the position, a breakaway level above Coulomb, ...);
* ``command``: ``build(dt: float, **values) -> Callable[[float], float]`` returns a fresh, possibly
  stateful, stage the commanded torque passes through once per control tick after the
  saturation, before it reaches the arm (torque gain, delay, ...);
* ``external``: ``build(**values) -> Callable[[float, float], float]`` returns an extra hub torque
  ``torque(t, theta_c)`` in N m, held over each tick like the motor torque (gravity, cogging, ...);
* ``model``: ``build(modes: Modes, **values) -> Modes`` changes the modal model of the plant
  (payload, modal damping or frequencies, ...).

The plant (``flexsym.plant``) applies them in that way; the diagnosis uses the same table, so an
effect found in data is the effect the simulator has. Effects are chosen by strings
``NAME:key=value,...`` on the command line, or by ``[effects.NAME]`` tables in an arm file.
Adding one is a builder function, an ``Effect(...)`` describing it, and an entry in ``EFFECTS``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any, Literal

from flexsym.arm import Arm
from flexsym.errors import InputError

Kind = Literal["friction", "command", "external", "model"]
KINDS: tuple[Kind, ...] = ("friction", "command", "external", "model")


@dataclass(frozen=True)
class JointFriction:
    """Joint friction of the bench (paper, Sect. 4): tau_F = Fc(theta_c) sgn(dtheta_c) + Fv dtheta_c while the
    joint slides; while it is at rest the joint sticks as long as the torque friction must resist stays
    within the static level Fst(theta_c) = static_ratio Fc(theta_c)."""

    Fs: float  #: Coulomb level Fs of the paper, N m
    Fv: float  #: viscous coefficient, N m s/rad
    static_ratio: float = 1.0  #: static (breakaway) level / Coulomb level, >= 1
    factors: tuple[Callable[[float], float], ...] = field(default=(), compare=False)  #: position-dependent
    #: multipliers of both levels, functions of theta_c (rad)

    @property
    def position_dependent(self) -> bool:
        return bool(self.factors)

    def levels(self, theta_c: float) -> tuple[float, float]:
        """(Coulomb level, static level) at joint angle theta_c, N m."""
        level = self.Fs
        for f in self.factors:
            level *= f(theta_c)
        return level, level * self.static_ratio


@dataclass(frozen=True)
class Param:
    name: str
    unit: str  #: SI unit, "-" for none
    default: float
    doc: str
    lo: float = -math.inf  #: smallest allowed value (inclusive)
    hi: float = math.inf  #: largest allowed value (inclusive)


@dataclass(frozen=True)
class Effect:
    """One physical effect: what it is, its parameters, and how it acts (see the module docstring)."""

    name: str
    kind: Kind
    doc: str
    params: tuple[Param, ...]
    build: Callable[..., Any]

    def param(self, key: str) -> Param | None:
        return next((p for p in self.params if p.name == key), None)

    def signature(self) -> str:
        """'a [-] = 0.2, phase [rad] = 0', for messages and listings."""
        return ", ".join(f"{p.name} [{p.unit}] = {p.default:g}" for p in self.params)


@dataclass(frozen=True)
class EffectSetting:
    """An effect with every parameter given a value (defaults filled in)."""

    effect: Effect
    values: Mapping[str, float]

    @property
    def name(self) -> str:
        return self.effect.name

    @property
    def kind(self) -> Kind:
        return self.effect.kind

    def build(self, *context: Any) -> Any:
        """The effect's builder with this setting's values (context as its kind asks, module docstring)."""
        return self.effect.build(*context, **self.values)

    def __str__(self) -> str:
        return self.name + ":" + ",".join(f"{k}={v:g}" for k, v in self.values.items())


# ---------------------------------------------------------------------------------------------
# The catalogue


def _position_dependent_friction(friction: JointFriction, a: float, phase: float) -> JointFriction:
    def factor(theta_c: float) -> float:
        return 1.0 + a * math.cos(theta_c - phase)

    return replace(friction, factors=friction.factors + (factor,))


POSITION_DEPENDENT_FRICTION = Effect(
    "position_dependent_friction", "friction",
    "Static friction that varies along a turn, Fs(theta_c) = Fs (1 + a cos(theta_c - phase)) (the non-uniform "
    "friction the paper blames for the residual joint error of Fig. 5a); the breakaway level follows it.",
    (Param("a", "-", 0.2, "relative amplitude of the variation", 0.0, 1.0),
     Param("phase", "rad", 0.0, "joint angle of the largest friction")),
    _position_dependent_friction,
)

EFFECTS: dict[str, Effect] = {e.name: e for e in (POSITION_DEPENDENT_FRICTION,)}


# ---------------------------------------------------------------------------------------------
# Choosing effects: 'NAME:key=value,...' strings and [effects.NAME] tables


def lookup(name: str, where: str) -> Effect:
    if name not in EFFECTS:
        raise InputError(f"{where}: unknown effect '{name}' (known: {', '.join(sorted(EFFECTS))})")
    return EFFECTS[name]


def setting(name: str, values: Mapping[str, Any], where: str) -> EffectSetting:
    """Validate the values of an effect (unknown keys, non-numbers, out of range) and fill in defaults."""
    effect = lookup(name, where)
    out: dict[str, float] = {}
    for key, value in values.items():
        p = effect.param(key)
        if p is None:
            raise InputError(f"{where}: '{name}' has no parameter '{key}' (parameters: {effect.signature()})")
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise InputError(f"{where}: {key}={value!r} is not a finite number")
        if not p.lo <= value <= p.hi:
            raise InputError(f"{where}: {key}={value:g} is outside [{p.lo:g}, {p.hi:g}] {p.unit}")
        out[key] = float(value)
    return EffectSetting(effect, {p.name: out.get(p.name, p.default) for p in effect.params})


def parse_effect(text: str, where: str = "--effect") -> EffectSetting:
    """'NAME' or 'NAME:key=value,key=value'; InputError naming the bad part."""
    where = f"{where} '{text}'"
    name, colon, body = text.partition(":")
    name = name.strip()
    if not name:
        raise InputError(f"{where}: missing the effect name before ':'")
    lookup(name, where)
    if colon and not body.strip():
        raise InputError(f"{where}: nothing after ':' (write just '{name}' for the defaults)")
    values: dict[str, float] = {}
    for item in (s.strip() for s in body.split(",")) if colon else ():
        key, eq, raw = item.partition("=")
        key = key.strip()
        if not eq or not key:
            raise InputError(f"{where}: '{item}' is not key=value")
        if key in values:
            raise InputError(f"{where}: '{key}' is given twice")
        try:
            values[key] = float(raw)
        except ValueError:
            raise InputError(f"{where}: {key}='{raw.strip()}' is not a number") from None
    return setting(name, values, where)


def arm_effects(arm: Arm) -> tuple[EffectSetting, ...]:
    """The effects an arm file declares in its [effects.NAME] tables."""
    return tuple(setting(name, values, f"arm '{arm.name}': [effects.{name}]") for name, values in arm.effects.items())


def of_kind(settings: tuple[EffectSetting, ...], kind: Kind) -> tuple[EffectSetting, ...]:
    return tuple(s for s in settings if s.kind == kind)
