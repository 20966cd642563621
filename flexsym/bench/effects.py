"""The catalogue of physical effects the planning model leaves out.

An effect is a small definition: a name, named parameters with units and defaults, and a
builder saying how it acts on the simulated bench. There are five ways to act, one per kind:

* ``friction``: ``build(friction: JointFriction, **values) -> JointFriction`` changes the joint
  friction law (levels that depend on the position, a breakaway level above Coulomb, ...);
* ``command``: ``build(dt: float, **values) -> CommandStage`` describes a stage the commanded torque passes
  through once per control tick after the saturation, before it reaches the arm (torque gain, delay, saturation,
  dead zone, ...): a FIR filter over the last commands, a clip or a dead zone (`flexsym.bench.kernel.command_stage`);
* ``external``: ``build(**values) -> HubTorque`` describes an extra hub torque ``torque(t, theta_c)`` in N m, held
  over each tick like the motor torque (gravity, the discovered terms): a sum of terms of the joint angle, speed
  and acceleration (`flexsym.bench.kernel.hub_torque`);
* ``model``: ``build(modes: Modes, **values) -> Modes`` changes the modal model of the plant
  (payload, modal damping or frequencies, ...);
* ``sensor``: ``build(**values) -> dict[str, float]`` a trait of the acquisition, not of the arm: the sample time
  of each link channel against the encoder's, in ticks (``channel_timing``; `AppliedEffects.channel_offsets`);
* ``controller``: ``build(**values) -> int`` ticks of computation delay of the controller: the torque computed
  from the reading at t_k acts from t_(k + ticks); the record holds what acted (``computation_delay``).

Every perturbation of the bench is one of these: the robustness map's variants (frequencies, payload, friction
levels) and the comparison's sensitivity benches are effect settings (`frequency_factor`, `friction_factor`).

Effects are data: the bench's compiled tick (``flexsym.bench.kernel``) reads them, and the same functions evaluate
them in Python. A builder of the user's that returns a Python function instead (``command``: ``u -> u``,
``external``: ``(t, theta_c) -> torque``) works too: the bench then calls it between ticks, its command stages
after the catalogue's. The plant (``flexsym.bench.plant``) applies them in that way; the diagnosis uses the same
table, so an
effect found in data is the effect the simulator has. Effects are chosen by strings
``NAME:key=value,...`` on the command line, or by ``[effects.NAME]`` tables in an arm file.
Adding one is a builder function, an ``Effect(...)`` describing it, and an entry in ``EFFECTS``.

Each effect also says how ``flexsym.studies.diagnose`` fits it (``FitSpec``): coordinates that vanish where the
effect is absent, their typical size, and whether the prediction is linear in them; the Jacobian is
taken by finite differences of the same builder, so nothing is derived twice. The catalogue:

=============================  ==========  ===============================================================
position_dependent_friction    friction    Fs (1 + a cos(k theta_c - phase)), k cycles a turn; fit: (a cos phase,
                                           a sin phase) at the given k (default 1)
coulomb_friction               friction    Fs + delta; fit: delta
friction_factor                friction    Fs, Fv x factor (the bench's friction off the arm file's); not fitted
viscous_friction               friction    Fv + delta; fit: delta (inside the dynamics, Gauss-Newton)
stribeck_friction              friction    breakaway ratio Fc, falling to Fc as exp(-(v/velocity)^2)
torque_gain                    command     factor x commanded torque; fit: factor - 1
input_delay                    command     tau(t - delay), fractions of a tick averaged; Gauss-Newton
actuator_saturation            command     clip(tau, +-limit), a limit below the declared torque_max; Gauss-Newton in
                                           log(peak |tau| / limit), the records' peak command the absence
dead_zone                      command     sgn(tau) max(|tau| - width, 0); Gauss-Newton in the width
gravity                        external    S g sin(tilt) sin(phase - theta_c), S = rho l^2/2 + Mp l
tip_payload                    model       Mp, Jp added at the tip, modes re-computed; Gauss-Newton in Mp
beam_stiffness                 model       EI x factor, modes re-computed; Gauss-Newton in log(factor)
link_mass                      model       rho x factor, modes re-computed; Gauss-Newton in log(factor)
hub_inertia                    model       J0 x factor, modes re-computed; Gauss-Newton in log(factor)
modal_damping                  model       zeta_mode x factor; Gauss-Newton in log(factor), mode profiled
modal_frequency                model       omega_mode x factor; Gauss-Newton in log(factor), mode profiled
joint_stiffness                model       a spring k behind rotor_share of J0; Gauss-Newton in 10/k, share profiled
discovered                     external    sum of terms c_i f_i (a library term each); fitted by the sparse
                                           regression of flexsym.studies.diagnose.discover, not here
channel_timing                 sensor      theta_t, tip_acc, kappa sampled offset ticks after the encoder; not
                                           fitted here
computation_delay              controller  the torque acts `ticks` (0 or 1) ticks after its reading; not fitted
=============================  ==========  ===============================================================

A Stribeck curve needs the joint speed: ``JointFriction.levels(theta_c, v)``; called without v it gives
the Coulomb level while sliding (the breakaway level still holds a stuck joint).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np

from flexsym.bench import kernel
from flexsym.errors import InputError
from flexsym.files.armfile import DISCOVERED, discovered_term
from flexsym.model.arm import Arm, Joint, Payload
from flexsym.model.modes import Modes, compute_modes

Kind = Literal["friction", "command", "external", "model", "sensor", "controller"]
KINDS: tuple[Kind, ...] = ("friction", "command", "external", "model", "sensor", "controller")
LINK_CHANNELS = ("theta_t", "tip_acc", "kappa")  #: the channels a sensor trait may time against the encoder


@dataclass(frozen=True)
class JointFriction:
    """Joint friction of the bench (paper, Sect. 4): tau_F = Fc(theta_c) sgn(dtheta_c) + Fv dtheta_c while the
    joint slides; while it is at rest the joint sticks as long as the torque friction must resist stays
    within the static level Fst(theta_c) = static_ratio Fc(theta_c)."""

    Fs: float  #: Coulomb level Fs of the paper, N m
    Fv: float  #: viscous coefficient, N m s/rad
    static_ratio: float = 1.0  #: static (breakaway) level / Coulomb level, >= 1
    harmonics: tuple[tuple[float, float, float], ...] = ()  #: position-dependent multipliers of both levels,
    #: 1 + a cos(k theta_c - phase) for each (a, k, phase): a relative, k cycles a turn, phase rad
    stribeck_velocity: float = 0.0  #: v_s, rad/s: the sliding level falls from the static to the Coulomb level
    #: as exp(-(v/v_s)^2) (0: at once, the classical stiction model)

    @property
    def position_dependent(self) -> bool:
        return bool(self.harmonics)

    @property
    def speed_dependent(self) -> bool:
        """The sliding level depends on the joint speed (a Stribeck curve): `levels` needs v."""
        return self.stribeck_velocity > 0.0 and self.static_ratio != 1.0

    def levels(self, theta_c: float, v: float | None = None) -> tuple[float, float]:
        """(sliding level, static level) at joint angle theta_c, N m (theta_c and v may be arrays).

        The sliding level is the Coulomb level, or with a Stribeck velocity and the joint speed v (rad/s)
        given, Fc (1 + (static_ratio - 1) exp(-(v/v_s)^2)), which joins the static level at v = 0."""
        level = self.Fs
        for a, k, phase in self.harmonics:  # numpy: the diagnosis evaluates it on arrays of theta_c
            level = level * (1.0 + a * np.cos(k * theta_c - phase))
        sliding = level
        if v is not None and self.speed_dependent:
            sliding = level * (1.0 + (self.static_ratio - 1.0) * np.exp(-((v / self.stribeck_velocity) ** 2)))
        return sliding, level * self.static_ratio


@dataclass(frozen=True)
class Param:
    name: str
    unit: str  #: SI unit, "-" for none
    default: float
    doc: str
    lo: float = -math.inf  #: smallest allowed value (inclusive)
    hi: float = math.inf  #: largest allowed value (inclusive)


@dataclass(frozen=True)
class Observed:
    """What the diagnosis reads off the records before it fits (`FitSpec.fixed`)."""

    peak_torque: float  #: the largest |tau| the records hold, N m


@dataclass(frozen=True)
class FitSpec:
    """How `flexsym.studies.diagnose` fits an effect to a record.

    The fit works in coordinates z, zero where the effect is absent, chosen so that the predicted outputs are
    linear in z (`linear`: one finite difference of the builder with steps `scale` gives the exact Jacobian)
    or nearly so (Gauss-Newton on finite-difference Jacobians, i.e. fitted by simulation of the model).
    `values(z, given)` maps z, with the profiled and fixed parameters in `given`, to all the effect's
    parameters. Parameters in `grid` are profiled: one fit per listed value, the best kept. `fixed(arm, observed)`
    gives parameters that follow from the declared arm or from the records (`Observed`: a saturation's limit is
    sought below the largest torque the records command); `skip(arm)` says why the effect cannot apply to it.
    `lower` bounds each coordinate (physics: no negative delay or mass). `regressor` says what the effect adds
    to the prediction, for people. `start(arm)`: where the refinement starts when z = 0 is a poor start (an
    effect that brings a new mode down from infinity).
    """

    coords: tuple[str, ...]
    values: Callable[[tuple[float, ...], Mapping[str, float]], dict[str, float]]
    scale: tuple[float, ...]
    linear: bool
    regressor: str
    lower: tuple[float, ...] | None = None
    grid: Mapping[str, tuple[float, ...]] = field(default_factory=dict)
    fixed: Callable[[Arm, Observed], dict[str, float]] | None = None
    skip: Callable[[Arm], str | None] | None = None  #: why the effect is no candidate for this arm (None: it is)
    start: Callable[[Arm], tuple[float, ...]] | None = None  #: where Gauss-Newton starts (None: z = 0)
    reveals: Callable[[Arm, int, Mapping[str, float]], str | None] | None = None  #: why records predicted with n
    #: modes cannot reveal the effect at these values (None: they can); such a fit is rejected with the reason


@dataclass(frozen=True)
class CommandStage:
    """A command stage as data (`flexsym.bench.kernel.command_stage`): kind STAGE_FIR, the output sum_j taps[j]
    u[k - j]; STAGE_CLIP, u clipped to +-level; STAGE_DEAD_ZONE, sgn(u) max(|u| - level, 0)."""

    kind: int
    level: float = 0.0
    taps: tuple[float, ...] = ()

    def runner(self) -> Callable[[float], float]:
        """A fresh stage u -> output, holding its own past commands."""
        taps = self._taps()
        past = np.zeros(len(taps))
        return lambda u: kernel.command_stage(self.kind, self.level, taps, past, u)

    def run(self, u: np.ndarray) -> np.ndarray:
        """The stage over a whole sequence of commands from rest (`runner` applied to each in turn)."""
        return kernel.command_run(self.kind, self.level, self._taps(), u)

    def _taps(self) -> np.ndarray:
        """The taps as the kernel reads them (one zero tap for a clip or a dead zone, which have none)."""
        return np.array(self.taps if self.taps else (0.0,))


@dataclass(frozen=True)
class HubTorque:
    """An extra hub torque as data (`flexsym.bench.kernel.hub_torque`): rows (family, p, phase, c), family one of
    kernel.TERM_*."""

    rows: tuple[tuple[float, float, float, float], ...]

    def runner(self) -> Callable[[float, float], float]:
        """A fresh torque(t, theta_c), N m: called once per tick with the true joint angle at the tick's start, the
        speed and acceleration are the backward differences between calls (a tick late and half a tick averaged:
        what a torque held over the tick can know), zero on the first call; a call with t not after the previous
        one starts a new run."""
        terms = np.array(self.rows, dtype=float).reshape(-1, 4)
        state = np.zeros(3)
        last = [-math.inf]

        def torque(t: float, theta_c: float) -> float:
            if not t > last[0]:
                state[:] = 0.0
            h, last[0] = t - last[0], t
            return kernel.hub_torque(terms, state, theta_c, h)

        return torque


@dataclass(frozen=True)
class Effect:
    """One physical effect: what it is, its parameters, and how it acts (see the module docstring)."""

    name: str
    kind: Kind
    doc: str
    params: tuple[Param, ...]
    build: Callable[..., Any]
    fit: FitSpec | None = None  #: how the diagnosis fits it (None: not fitted)
    terms: bool = False  #: its parameters are terms of its own naming (`armfile.discovered_term`), any number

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


def _polar(z: tuple[float, ...]) -> tuple[float, float]:
    """(r, angle) of the fit coordinates (r cos angle, r sin angle)."""
    return math.hypot(z[0], z[1]), math.atan2(z[1], z[0])


def _position_dependent_friction(friction: JointFriction, a: float, phase: float, k: float) -> JointFriction:
    if k != int(k):
        raise InputError(f"position_dependent_friction: k={k:g} must be a whole number of cycles a turn")
    return replace(friction, harmonics=friction.harmonics + ((a, k, phase),))


FRICTION_HARMONICS = (1.0, 2.0, 3.0, 4.0)  #: cycles a turn the diagnosis profiles friction along the turn at


def _pdf_values(z: tuple[float, ...], given: Mapping[str, float]) -> dict[str, float]:
    a, phase = _polar(z)
    return {"a": a, "phase": phase, "k": given.get("k", 1.0)}


POSITION_DEPENDENT_FRICTION = Effect(
    "position_dependent_friction", "friction",
    "Static friction that varies along a turn, Fs(theta_c) = Fs (1 + a cos(k theta_c - phase)), k cycles a turn "
    "(the non-uniform friction the paper blames for the residual joint error of Fig. 5a; k = 2 for a bearing that "
    "is tight twice a turn); the breakaway level follows it.",
    (Param("a", "-", 0.2, "relative amplitude of the variation", 0.0, 1.0),
     Param("phase", "rad", 0.0, "angle k theta_c of the largest friction"),
     Param("k", "1/turn", 1.0, "harmonic: cycles of the variation a turn (a whole number)", 1.0, 64.0)),
    _position_dependent_friction,
    FitSpec(("a_cos", "a_sin"), _pdf_values, (0.1, 0.1), True,
            "hub torque -sgn(dtheta_c) Fc(theta_c) [cos k theta_c, sin k theta_c] . (a cos phase, a sin phase): "
            "linear, the harmonic k profiled", grid={"k": FRICTION_HARMONICS}),
)


def _friction_factor(friction: JointFriction, factor: float) -> JointFriction:
    return replace(friction, Fs=factor * friction.Fs, Fv=factor * friction.Fv)


FRICTION_FACTOR = Effect(
    "friction_factor", "friction",
    "The joint's friction is not the arm file's: Fs, Fv -> factor Fs, factor Fv (a friction mismatch: the "
    "compensation keeps the arm file's levels).",
    (Param("factor", "-", 1.2, "actual / declared Coulomb and viscous levels", 0.0, 100.0),),
    _friction_factor,
)


def _level_shift(name: str, level: str, unit: str) -> Callable[[JointFriction, float], JointFriction]:
    """Builder of a friction effect that shifts one level of the law: level -> level + delta (>= 0)."""

    def build(friction: JointFriction, delta: float) -> JointFriction:
        value = getattr(friction, level) + delta
        if value < 0:
            raise InputError(f"{name}: {level} + delta = {value:g} {unit} is negative")
        return replace(friction, **{level: value})

    return build


COULOMB_FRICTION = Effect(
    "coulomb_friction", "friction",
    "The Coulomb level is not the arm file's Fs: Fs -> Fs + delta (the static level follows it).",
    (Param("delta", "N m", 0.01, "change of the Coulomb level", -1.0, 1.0),),
    _level_shift("coulomb_friction", "Fs", "N m"),
    FitSpec(("delta",), lambda z, given: {"delta": z[0]}, (0.005,), True,
            "hub torque -sgn(dtheta_c) delta: linear"),
)


VISCOUS_FRICTION = Effect(
    "viscous_friction", "friction",
    "The viscous coefficient is not the arm file's Fv: Fv -> Fv + delta.",
    (Param("delta", "N m s/rad", 0.01, "change of the viscous coefficient", -1.0, 1.0),),
    _level_shift("viscous_friction", "Fv", "N m s/rad"),
    FitSpec(("delta",), lambda z, given: {"delta": z[0]}, (0.005,), False,
            "hub torque -delta dtheta_c, inside the dynamics (the damping of the sliding joint): Jacobian by "
            "finite differences, nearly linear"),
)


def _stribeck_friction(friction: JointFriction, ratio: float, velocity: float) -> JointFriction:
    return replace(friction, static_ratio=ratio, stribeck_velocity=velocity)


STRIBECK_FRICTION = Effect(
    "stribeck_friction", "friction",
    "Static friction above the Coulomb level at low speed: the joint breaks loose at ratio Fc, and while it "
    "slides the level falls to Fc as Fc (1 + (ratio - 1) exp(-(v/velocity)^2)) (Stribeck curve).",
    (Param("ratio", "-", 1.5, "breakaway level / Coulomb level", 1.0, 10.0),
     Param("velocity", "rad/s", 0.1, "Stribeck velocity (above 1 rad/s the curve is a change of the Coulomb level "
           "over any slew's speeds)", 1e-4, 1.0)),
    _stribeck_friction,
    FitSpec(("excess", "log_velocity"),
            lambda z, given: {"ratio": 1.0 + z[0], "velocity": given["velocity"] * math.exp(z[1])}, (0.2, 0.3), False,
            "hub torque -sgn(dtheta_c) Fc (ratio - 1) exp(-(dtheta_c/velocity)^2): linear in ratio - 1; the velocity "
            "started from a grid, then Gauss-Newton in log(velocity)", lower=(0.0, -math.inf),
            grid={"velocity": (0.03, 0.1, 0.3, 0.8)}),
)


def _torque_gain(dt: float, factor: float) -> CommandStage:
    return CommandStage(kernel.STAGE_FIR, 0.0, (factor,))


TORQUE_GAIN = Effect(
    "torque_gain", "command",
    "The torque constant (current gain) differs from the arm file's: the arm gets factor times the commanded "
    "torque.",
    (Param("factor", "-", 0.9, "actual / declared torque per commanded torque", 0.1, 10.0),),
    _torque_gain,
    FitSpec(("excess",), lambda z, given: {"factor": 1.0 + z[0]}, (0.05,), True,
            "hub torque (factor - 1) tau: linear"),
)


def _input_delay(dt: float, delay: float) -> CommandStage:
    # A delay of m + f ticks: the torque the arm gets over a tick is the average of the delayed command over
    # it, (1 - f) u[k - m] + f u[k - m - 1]; continuous in the delay, exact for whole ticks.
    m, f = divmod(delay / dt, 1.0)
    taps = [0.0] * (int(m) + 2)
    taps[int(m)], taps[int(m) + 1] = 1.0 - f, f
    return CommandStage(kernel.STAGE_FIR, 0.0, tuple(taps))


INPUT_DELAY = Effect(
    "input_delay", "command",
    "The torque reaches the arm late (current loop, communication): tau_arm(t) = tau(t - delay); fractions of a "
    "tick average the two commands the delayed tick overlaps.",
    (Param("delay", "s", 1e-3, "actuation delay", 0.0, 0.05),),
    _input_delay,
    FitSpec(("delay",), lambda z, given: {"delay": z[0]}, (2.5e-4,), False,
            "hub torque tau(t - delay) - tau(t) ~ -delay dtau/dt: Gauss-Newton on the exact delayed torque",
            lower=(0.0,)),
)

def _actuator_saturation(dt: float, limit: float) -> CommandStage:
    return CommandStage(kernel.STAGE_CLIP, limit)


ACTUATOR_SATURATION = Effect(
    "actuator_saturation", "command",
    "The amplifier saturates below the arm file's torque_max: the arm gets the command clipped to +-limit (the "
    "record keeps the command; the bench's own limit, torque_max, clips before it).",
    (Param("limit", "N m", 0.5, "largest torque the amplifier delivers", 1e-6, 1e4),),
    _actuator_saturation,
    # absent at z = 0: the limit at the records' largest command, where the clip does nothing; below it the clip
    # grows from a point, so its derivative there is zero and the screen's secant (a step of 0.1 scale, the limit
    # 3 % down) is what sees it
    FitSpec(("log_ratio",), lambda z, given: {"limit": given["peak"] * math.exp(-z[0])}, (0.3,), False,
            "hub torque clip(tau, +-limit) - tau: nonzero where the command exceeds the limit; Gauss-Newton in "
            "log(peak |tau| / limit)", lower=(0.0,),
            fixed=lambda arm, observed: {"peak": observed.peak_torque}),
)


def _dead_zone(dt: float, width: float) -> CommandStage:
    return CommandStage(kernel.STAGE_DEAD_ZONE, width)


DEAD_ZONE = Effect(
    "dead_zone", "command",
    "A dead zone of the amplifier (or a drive's backlash in torque): commands within +-width give no torque, larger "
    "ones lose width, sgn(tau) max(|tau| - width, 0).",
    (Param("width", "N m", 0.02, "half-width of the dead zone", 0.0, 100.0),),
    _dead_zone,
    FitSpec(("width",), lambda z, given: {"width": z[0]}, (0.005,), False,
            "hub torque -width sgn(tau) where |tau| > width, -tau within: Gauss-Newton (nearly linear for a width "
            "below the slew's torques)", lower=(0.0,)),
)


STANDARD_GRAVITY = 9.80665  #: m/s^2
DMA_MASS_MOMENT = 0.7733 * 0.655**2 / 2  #: rho l^2 / 2 of the DMA link, kg m


def mass_moment(arm: Arm) -> float:
    """First mass moment of link and payload about the joint, S = rho l^2/2 + Mp l, kg m."""
    return arm.beam.rho * arm.beam.length**2 / 2 + arm.payload.Mp * arm.beam.length


def _gravity(tilt: float, phase: float, mass_moment: float) -> HubTorque:
    amplitude = mass_moment * STANDARD_GRAVITY * math.sin(tilt)
    return HubTorque(((kernel.TERM_SIN, -1.0, phase, amplitude),))  # amplitude sin(phase - theta_c)


def _gravity_values(z: tuple[float, ...], given: Mapping[str, float]) -> dict[str, float]:
    s, phase = _polar(z)
    return {"tilt": math.asin(min(s, 1.0)), "phase": phase, "mass_moment": given["mass_moment"]}


GRAVITY = Effect(
    "gravity", "external",
    "The base is tilted out of the horizontal plane: gravity pulls the link and payload towards the downhill "
    "direction with the hub torque S g sin(tilt) sin(phase - theta_c), S = rho l^2/2 + Mp l (the rigid angle "
    "points at the centre of mass; the bending the load causes is left out, it is applied at the hub).",
    (Param("tilt", "rad", 0.01, "tilt of the base plane", 0.0, math.pi / 2),
     Param("phase", "rad", 0.0, "joint angle pointing downhill (where the arm comes to rest)"),
     Param("mass_moment", "kg m", DMA_MASS_MOMENT, "S of link + payload (default: the DMA link; the diagnosis "
           "writes the declared arm's)", 0.0, 100.0)),
    _gravity,
    FitSpec(("s_cos", "s_sin"), _gravity_values, (0.01, 0.01), True,
            "hub torque S g [cos theta_c, -sin theta_c] . (sin(tilt) sin phase, sin(tilt) cos phase): linear",
            fixed=lambda arm, observed: {"mass_moment": mass_moment(arm)}),
)


_MODES: dict[tuple[str, int], Modes] = {}
_MODES_KEPT = 256


def arm_modes(arm: Arm, n: int | None = None) -> Modes:
    """`flexsym.model.modes.compute_modes(arm, n)`, kept for the arms met last (a robustness map's variants share a
    payload's modes, a diagnosis' candidates the declared arm's); the arm's repr is the key (an Arm holds a dict,
    and is not hashable). Nothing changes a Modes in place."""
    key = (repr(arm), arm.modes.count if n is None else n)
    if key not in _MODES:
        if len(_MODES) >= _MODES_KEPT:
            del _MODES[next(iter(_MODES))]
        _MODES[key] = compute_modes(arm, n)
    return _MODES[key]


def _rebuilt(modes: Modes, arm: Arm) -> Modes:
    """The modes of `arm` (a physical change of the modes' arm) by the beam model: J, the shapes, and how much
    the change moves each frequency and phi_i'(0); identified values (arm file) are scaled by the same ratios,
    the damping ratios kept."""
    new = arm_modes(arm, modes.n)
    omega = modes.omega * new.omega_model / modes.omega_model
    dphi0 = modes.dphi0 * new.shape(0.0, 1)[:, 0] / modes.shape(0.0, 1)[:, 0]
    return replace(new, omega=omega, dphi0=dphi0, zeta=modes.zeta)


def _tip_payload(modes: Modes, Mp: float, Jp: float) -> Modes:
    arm = modes.arm
    return _rebuilt(modes, replace(arm, payload=Payload(arm.payload.Mp + Mp, arm.payload.Jp + Jp)))


TIP_PAYLOAD = Effect(
    "tip_payload", "model",
    "A tip mass the arm file does not declare: J, the frequencies, phi_i'(0) and the mode shapes are those of "
    "the beam with Mp, Jp added at the tip (flexsym.model.modes.compute_modes).",
    (Param("Mp", "kg", 0.05, "added tip mass", 0.0, 10.0),
     Param("Jp", "kg m^2", 0.0, "added tip inertia", 0.0, 1.0)),
    _tip_payload,
    FitSpec(("Mp",), lambda z, given: {"Mp": z[0], "Jp": 0.0}, (0.01,), False,
            "changes J and the modes: Jacobian by finite differences of the re-computed model (fitted by "
            "simulation); a point mass (Jp = 0: a tip inertia moves J and the modes too little to tell apart)",
            lower=(0.0,)),
)


def _physical_factor(name: str) -> Callable[[Modes, float], Modes]:
    """Builder of a model effect that multiplies one physical parameter of the beam model ('EI', 'rho' or 'J0')."""

    def build(modes: Modes, factor: float) -> Modes:
        arm = modes.arm
        if name == "J0":
            return _rebuilt(modes, replace(arm, J0=arm.J0 * factor))
        if name == "EI" and arm.joint is None:
            # the beam's roots beta_i l and its normalised shapes do not depend on EI (the ratios of the inertias
            # fix them): every frequency x sqrt(factor), as the re-computed model gives it to rounding
            stiff = replace(arm, beam=replace(arm.beam, EI=arm.beam.EI * factor))
            return replace(modes, arm=stiff, omega=modes.omega * math.sqrt(factor))
        return _rebuilt(modes, replace(arm, beam=replace(arm.beam, **{name: getattr(arm.beam, name) * factor})))

    return build


def _factor_spec(what: str) -> FitSpec:
    return FitSpec(("log_factor",), lambda z, given: {"factor": math.exp(z[0])}, (0.02,), False,
                   f"changes {what}: all frequencies and shapes together; Jacobian by finite differences in "
                   "log(factor) of the re-computed model (fitted by simulation)")


BEAM_STIFFNESS = Effect(
    "beam_stiffness", "model",
    "The link is stiffer (or softer) than the arm file says: EI -> factor EI; every frequency of the beam model "
    "moves by sqrt(factor), the shapes stay (flexsym.model.modes.compute_modes).",
    (Param("factor", "-", 1.05, "actual / declared bending stiffness EI", 0.2, 5.0),),
    _physical_factor("EI"), _factor_spec("the frequencies"),
)

LINK_MASS = Effect(
    "link_mass", "model",
    "The link is heavier (or lighter) than the arm file says: rho -> factor rho; J, the frequencies, phi_i'(0) "
    "and the shapes are the beam model's with it.",
    (Param("factor", "-", 1.05, "actual / declared linear mass density rho", 0.2, 5.0),),
    _physical_factor("rho"), _factor_spec("J and the modes"),
)

HUB_INERTIA = Effect(
    "hub_inertia", "model",
    "The motor and hub inertia is not the arm file's: J0 -> factor J0; J, the frequencies, phi_i'(0) and the "
    "shapes are the beam model's with it.",
    (Param("factor", "-", 1.05, "actual / declared hub inertia J0", 0.2, 5.0),),
    _physical_factor("J0"), _factor_spec("J and the modes"),
)


JOINT_SHARES = (0.2, 0.4, 0.6, 0.8)  #: rotor_share values the diagnosis profiles
JOINT_STIFFNESS_UNIT = 10.0  #: N m/rad: the fit's coordinate is this / stiffness (0 = the rigid joint)
JOINT_STIFFNESS_MAX = 1e9  #: N m/rad
JOINT_FIT_START = 10.0  #: the fit starts at k = this x EI / l: from the rigid joint (z = 0) the joint's mode comes down
#: from infinity and Gauss-Newton stalls on a far stiffer spring (measured: 7900 for 150 N m/rad)


def _joint_stiffness(modes: Modes, stiffness: float, rotor_share: float) -> Modes:
    """The rigid-joint arm with an elastic joint: `rotor_share` of J0 on the motor side of a spring of `stiffness`,
    the rest on the hub. The modes are those of the combined system (flexsym.model.modes, elastic joint); identified
    frequencies and input gains of the arm file are scaled by the ratios the joint gives the beam model."""
    arm = modes.arm
    if arm.joint is not None:
        raise InputError("joint_stiffness: the arm file has a [joint] already; its stiffness is set there")
    if stiffness >= JOINT_STIFFNESS_MAX:  # the fit's z = 0: the rigid joint (the joint modes' search is for k < 1e9)
        return modes
    rigid, new = _rigid_and_jointed(arm, stiffness, rotor_share, modes.n)
    return replace(new, omega=modes.omega * new.omega / rigid.omega, dphi0=modes.dphi0 * new.dphi0 / rigid.dphi0,
                   zeta=modes.zeta)


def _joint_values(z: tuple[float, ...], given: Mapping[str, float]) -> dict[str, float]:
    """z = 10 / k; z = 0 (no joint) is the stiffest spring the parameter allows, which the builder takes as rigid."""
    stiffness = JOINT_STIFFNESS_UNIT / max(z[0], JOINT_STIFFNESS_UNIT / JOINT_STIFFNESS_MAX)
    return {"stiffness": stiffness, "rotor_share": given["rotor_share"]}


def _joint_start(arm: Arm) -> tuple[float, ...]:
    return (JOINT_STIFFNESS_UNIT * arm.beam.length / (JOINT_FIT_START * arm.beam.EI),)


def _rigid_and_jointed(arm: Arm, stiffness: float, rotor_share: float, n: int) -> tuple[Modes, Modes]:
    """The n beam-model modes (identified data left out) of the arm with its rigid joint, and with `rotor_share` of
    J0 behind a spring of `stiffness`."""
    model = replace(arm, modes=replace(arm.modes, frequencies_hz=None, dphi0=None))
    jointed = replace(model, J0=arm.J0 * (1.0 - rotor_share), joint=Joint(stiffness, arm.J0 * rotor_share))
    return arm_modes(model, n), arm_modes(jointed, n)


def _joint_reveals(arm: Arm, n: int, values: Mapping[str, float]) -> str | None:
    """Why a prediction with n modes cannot reveal this joint: its own mode lies above the n modes kept. An elastic
    joint is seen by its resonance; one stiffer than that only lowers the link's modes a little, more the higher
    they are (by 1e-4 at k = 1e4 N m/rad on the DMA arm), which is what another beam discretisation does too. The
    joint's mode is among the n when the combined system's n-th frequency has come down past the geometric mean of
    the rigid-joint arm's last two."""
    rigid, joint = _rigid_and_jointed(arm, values["stiffness"], values["rotor_share"], n)
    if joint.omega[-1] < math.sqrt(rigid.omega[-1] * rigid.omega[-2]):
        return None
    return (f"a joint of {values['stiffness']:.3g} N m/rad resonates above the {n} modes of the prediction "
            f"({rigid.frequencies_hz[-1]:.0f} Hz and below)")


JOINT_STIFFNESS = Effect(
    "joint_stiffness", "model",
    "The joint is elastic (a harmonic drive, a belt) where the arm file has it rigid: rotor_share of J0 turns with "
    "the motor, behind a torsion spring of the given stiffness to the hub and the link; the encoder reads the "
    "motor. J and the modes are those of the combined system.",
    (Param("stiffness", "N m/rad", 50.0, "joint spring k", 1e-3, JOINT_STIFFNESS_MAX),
     Param("rotor_share", "-", 0.5, "share of the arm file's J0 on the motor side", 0.01, 0.99)),
    _joint_stiffness,
    FitSpec(("compliance",), _joint_values, (0.05,), False,
            "adds the joint's spring: all modes and the encoder's view of them change; Jacobian by finite "
            "differences in the compliance 10/k (N m/rad) of the re-computed model (fitted by simulation), the "
            "rotor's share of J0 profiled", lower=(0.0,), grid={"rotor_share": JOINT_SHARES},
            skip=lambda arm: "the arm file has a [joint] already" if arm.joint is not None else None,
            start=_joint_start, reveals=_joint_reveals),
)


def _mode_index(modes: Modes, mode: float, name: str) -> int:
    if mode != int(mode) or not 1 <= mode <= modes.n:
        raise InputError(f"{name}: mode={mode:g} must be a whole number from 1 to the model's {modes.n} modes")
    return int(mode) - 1


def _modal_damping(modes: Modes, mode: float, factor: float) -> Modes:
    i = _mode_index(modes, mode, "modal_damping")
    zeta = modes.zeta.copy()
    zeta[i] *= factor
    if not zeta[i] < 1.0:
        raise InputError(f"modal_damping: factor={factor:g} gives zeta_{i + 1} = {zeta[i]:g} >= 1")
    return replace(modes, zeta=zeta)


def _modal_frequency(modes: Modes, mode: float, factor: float) -> Modes:
    i = _mode_index(modes, mode, "modal_frequency")
    omega = modes.omega.copy()
    omega[i] *= factor
    return replace(modes, omega=omega)


MODES_FITTED = (1.0, 2.0, 3.0)  #: modes the diagnosis tries for the modal effects

MODAL_DAMPING = Effect(
    "modal_damping", "model",
    "A mode is damped more (or less) than the arm file says: zeta_mode -> factor zeta_mode.",
    (Param("mode", "-", 1.0, "which flexible mode (1 = the first)", 1.0, 30.0),
     Param("factor", "-", 10.0, "actual / declared damping ratio", 0.0, 1e4)),
    _modal_damping,
    FitSpec(("log_factor",), lambda z, given: {"mode": given["mode"], "factor": math.exp(z[0])}, (0.5,), False,
            "changes the ringing of one mode (tip signals): Jacobian by finite differences in log(factor) "
            "(fitted by simulation), the mode profiled", grid={"mode": MODES_FITTED}),
)

MODAL_FREQUENCY = Effect(
    "modal_frequency", "model",
    "A mode's frequency is off: omega_mode -> factor omega_mode (phi_i'(0) and the shape kept).",
    (Param("mode", "-", 1.0, "which flexible mode (1 = the first)", 1.0, 30.0),
     Param("factor", "-", 0.95, "actual / declared frequency", 0.2, 5.0)),
    _modal_frequency,
    FitSpec(("log_factor",), lambda z, given: {"mode": given["mode"], "factor": math.exp(z[0])}, (0.02,), False,
            "changes one mode's dynamics: Jacobian by finite differences in log(factor) (fitted by simulation), "
            "the mode profiled", grid={"mode": MODES_FITTED}),
)

TORQUE_TERMS = ("tau", "delayed")  #: term families of the command, not of the motion


_FAMILIES = {"sin": kernel.TERM_SIN, "cos": kernel.TERM_COS, "sgn": kernel.TERM_SGN, "sgn_sin": kernel.TERM_SGN_SIN,
             "sgn_cos": kernel.TERM_SGN_COS, "speed": kernel.TERM_SPEED,
             "speed2": kernel.TERM_SPEED2, "stribeck": kernel.TERM_STRIBECK}


def discovered_torque(terms: Mapping[str, float]) -> HubTorque:
    """The hub torque sum_i c_i f_i(theta_c, theta_c', theta_c'') of the discovered terms that are functions of the
    motion (`flexsym.files.armfile.discovered_term`: harmonics, sgn, speed, |speed| speed, Stribeck, acceleration);
    `flexsym.studies.diagnose.evidence.signals` evaluates the same terms on a record (speed and its sign from the
    stick-slip schedule there)."""
    rows = []
    for key, c in terms.items():
        family, par = discovered_term(key)
        if family not in TORQUE_TERMS:
            rows.append((float(_FAMILIES.get(family, kernel.TERM_ACCELERATION)), float(par), 0.0, float(c)))
    return HubTorque(tuple(rows))


class DiscoveredTorque:
    """`discovered_torque(terms)` as one stateful torque(t, theta_c) (`HubTorque.runner`)."""

    def __init__(self, terms: Mapping[str, float]):
        self._torque = discovered_torque(terms).runner()

    def __call__(self, t: float, theta_c: float) -> float:
        return self._torque(t, theta_c)


def _discovered(**terms: float) -> HubTorque:
    return discovered_torque(terms)


def discovered_stage(dt: float, terms: Mapping[str, float]) -> CommandStage | None:
    """The command stage of the discovered torque terms, u -> u + c_0 u[k] + sum_d c_d u[k - d] (u the torque the
    other command stages deliver, the saturated command when there are none); None without torque terms."""
    gains: dict[int, float] = {}
    for key, c in terms.items():
        family, d = discovered_term(key)
        if family in TORQUE_TERMS:
            gains[int(d)] = gains.get(int(d), 0.0) + float(c)
    if not gains:
        return None
    taps = [0.0] * (max(gains) + 1)
    taps[0] = 1.0
    for d, c in gains.items():
        taps[d] += c
    return CommandStage(kernel.STAGE_FIR, 0.0, tuple(taps))


def discovered_command(dt: float, terms: Mapping[str, float]) -> Callable[[float], float]:
    """`discovered_stage` as a fresh stage u -> output (the identity without torque terms)."""
    stage = discovered_stage(dt, terms)
    return stage.runner() if stage is not None else (lambda u: u)


def torque_terms_gain(terms: Mapping[str, float]) -> float:
    """1 + the sum of the torque terms' coefficients: what the discovered terms do to a slowly varying command."""
    return 1.0 + sum(float(c) for k, c in terms.items() if discovered_term(k)[0] in TORQUE_TERMS)


DISCOVERED_EFFECT = Effect(
    DISCOVERED, "external",
    "Terms found by sparse regression of the residual torque (flexsym.studies.diagnose.discover), one parameter per "
    "term: "
    "its name (flexsym.files.armfile.discovered_term) and coefficient. The motion terms are an extra hub torque of the "
    "joint angle, speed and acceleration (DiscoveredTorque); the torque terms, c tau(t - d dt), a command stage "
    "added after the others (discovered_command).",
    (), _discovered, terms=True,
)

def _channel_timing(theta_t: float, tip_acc: float, kappa: float) -> dict[str, float]:
    return {"theta_t": theta_t, "tip_acc": tip_acc, "kappa": kappa}


CHANNEL_TIMING = Effect(
    "channel_timing", "sensor",
    "The link's channels are sampled later (or earlier) than the encoder, in ticks (fractions allowed): row k holds "
    "theta_t, tip_acc and the curvatures at t_k + offset / f_s, as a data-acquisition system that reads the encoder "
    "first. A trait of the acquisition, not of the arm.",
    (Param("theta_t", "tick", 1.0, "sample time of the tip angle after the encoder's", -2.0, 2.0),
     Param("tip_acc", "tick", 1.0, "sample time of the tip accelerometer after the encoder's", -2.0, 2.0),
     Param("kappa", "tick", 1.0, "sample time of the strain gauges after the encoder's", -2.0, 2.0)),
    _channel_timing,
)

def _computation_delay(ticks: float) -> int:
    if ticks != int(ticks):
        raise InputError(f"computation_delay: ticks={ticks:g} must be 0 or 1")
    return int(ticks)


COMPUTATION_DELAY = Effect(
    "computation_delay", "controller",
    "The controller's computation takes a tick: the torque computed from the reading at t_k is applied over "
    "[t_(k+1), t_(k+2)) (zero over the first tick); the record holds the torque that acted.",
    (Param("ticks", "tick", 1.0, "ticks between the reading and the torque it gives (0 or 1)", 0.0, 1.0),),
    _computation_delay,
)


def frequency_factor(factor: float, where: str = "frequency factor") -> EffectSetting:
    """Every eigenfrequency x factor, the mode shapes unchanged: `beam_stiffness` with EI x factor^2 (the beam
    equation balances EI against inertia x d^2/dt^2, so omega ~ sqrt(EI)); identified frequencies x factor."""
    if not (math.isfinite(factor) and factor > 0):
        raise InputError(f"{where}: must be finite and > 0, got {factor!r}")
    return setting("beam_stiffness", {"factor": factor**2}, where)


def friction_factor(factor: float, where: str = "friction factor") -> EffectSetting:
    """The bench's Coulomb and viscous levels x factor (`friction_factor`)."""
    return setting("friction_factor", {"factor": factor}, where)


EFFECTS: dict[str, Effect] = {e.name: e for e in (
    POSITION_DEPENDENT_FRICTION, COULOMB_FRICTION, VISCOUS_FRICTION, STRIBECK_FRICTION, TORQUE_GAIN, INPUT_DELAY,
    ACTUATOR_SATURATION, DEAD_ZONE, GRAVITY, TIP_PAYLOAD, BEAM_STIFFNESS, LINK_MASS, HUB_INERTIA, MODAL_DAMPING,
    MODAL_FREQUENCY, JOINT_STIFFNESS, DISCOVERED_EFFECT, CHANNEL_TIMING, FRICTION_FACTOR, COMPUTATION_DELAY)}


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
        if p is None and effect.terms:
            try:
                discovered_term(key)
            except ValueError as exc:
                raise InputError(f"{where}: {exc}") from None
        elif p is None:
            raise InputError(f"{where}: '{name}' has no parameter '{key}' (parameters: {effect.signature()})")
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise InputError(f"{where}: {key}={value!r} is not a finite number")
        if p is not None and not p.lo <= value <= p.hi:
            raise InputError(f"{where}: {key}={value:g} is outside [{p.lo:g}, {p.hi:g}] {p.unit}")
        out[key] = float(value)
    if effect.terms:
        if not out:
            raise InputError(f"{where}: '{name}' needs at least one term")
        return EffectSetting(effect, out)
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


def with_model_effects(modes: Modes, settings: tuple[EffectSetting, ...]) -> Modes:
    """The modes with the model effects among `settings` applied in order."""
    for s in of_kind(settings, "model"):
        modes = s.build(modes)
    return modes


@dataclass(frozen=True)
class AppliedEffects:
    """An arm's effects (its [effects] tables, then any extra settings) sorted by how they act: the one place
    where an arm file's effects meet the modes, the friction law, the command and the hub (module docstring).
    The bench, the diagnosis' predictor and the compensated feedforward all take them from here."""

    settings: tuple[EffectSetting, ...]
    friction: JointFriction  #: the arm's Fs, Fv with the friction effects applied in order

    def of_kind(self, kind: Kind) -> tuple[EffectSetting, ...]:
        return of_kind(self.settings, kind)

    def modes(self, modes: Modes) -> Modes:
        """The modes with the model effects applied in order."""
        return with_model_effects(modes, self.settings)

    def stages(self, dt: float) -> list[CommandStage | Callable[[float], float]]:
        """The command stages in the order applied, tick dt s: data (`CommandStage`), or a fresh Python stage for
        an effect of the user's whose builder makes one."""
        found = [discovered_stage(dt, s.values) for s in self.settings if s.name == DISCOVERED]
        return [s.build(dt) for s in self.of_kind("command")] + [f for f in found if f is not None]

    def commands(self, dt: float) -> list[Callable[[float], float]]:
        """Fresh command stages u -> output (they may hold state, e.g. a delay line), in the order applied."""
        return [s.runner() if isinstance(s, CommandStage) else s for s in self.stages(dt)]

    def hub_torques(self) -> list[HubTorque | Callable[[float, float], float]]:
        """The extra hub torques: data (`HubTorque`), or a fresh Python torque(t, theta_c) for an effect of the
        user's whose builder makes one."""
        return [s.build() for s in self.of_kind("external")]

    def externals(self) -> list[Callable[[float, float], float]]:
        """Fresh extra hub torques torque(t, theta_c), N m."""
        return [e.runner() if isinstance(e, HubTorque) else e for e in self.hub_torques()]

    def delay_ticks(self) -> int:
        """Ticks of computation delay of the controller (`computation_delay`; 0 without)."""
        return sum(s.build() for s in self.of_kind("controller"))

    def channel_offsets(self) -> dict[str, float]:
        """The sample time of each link channel (LINK_CHANNELS) after the encoder's, ticks (the sensor traits
        added; 0 without one)."""
        out = dict.fromkeys(LINK_CHANNELS, 0.0)
        for s in self.of_kind("sensor"):
            for channel, ticks in s.build().items():
                out[channel] += ticks
        return out


def apply_effects(arm: Arm, extra: tuple[EffectSetting, ...] = ()) -> AppliedEffects:
    """The arm file's effects and `extra` on top (InputError names the arm's table that is wrong)."""
    settings = arm_effects(arm) + tuple(extra)
    law = JointFriction(arm.friction.Fs, arm.friction.Fv)
    for s in of_kind(settings, "friction"):
        law = s.build(law)
    return AppliedEffects(settings, law)
