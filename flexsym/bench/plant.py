"""The simulated bench: the arm on its 4 kHz controller, with what the planning model leaves out.

The plant is the modal model of eqs. (3), (5), (6) (`flexsym.model.modal.ModalModel`) with more modes than the
planner (default 8), driven through a zero-order hold at the arm's sample rate by a `Controller` that
sees only the encoder. Around it: actuator saturation, joint friction with stick-slip, encoder
quantisation, noise on the analogue sensors (tip angle, tip acceleration, strain gauges), and the
effects of `flexsym.bench.effects`. The tip accelerometer reads `ModalModel.tip_accelerometer`: theta_t'' without the
instantaneous jump that truncating the modes puts into it. Optionally the controller's computation takes a
tick (`Bench.delay_ticks`).

Friction and stick-slip. Friction acts at the joint like the motor torque (paper, Sect. 4), so the hub
torque is u = tau + tau_ext - tau_F. With v = dtheta_c = Cv x (Cv = Cc A, Cc the theta_c row of eq. 6):

* sliding (v != 0, sign s): tau_F = s Fc(theta_c) + Fv v. The viscous part is linear in the state and
  goes into the matrix, A_v = A - Fv B Cv; the Coulomb part s Fc is a constant input over a sub-step.
* stuck (v = 0): the joint is held while the torque friction must supply to keep it still is within
  the static level. Holding theta_c'' = Cc A^2 x + b u = 0, b = Cc A B = 1/J + sum phi_i'(0)^2, needs the
  net hub torque u = -g x, g = Cc A^2 / b, i.e. a friction torque tau_F = tau + tau_ext + g x. The joint
  sticks while |tau + tau_ext + g x| <= Fst(theta_c). The stuck dynamics x' = (A - B g) x are those of
  the beam clamped at the hub (theta_c fixed, theta and the modes coupled through
  theta_c = theta + sum phi_i'(0) delta_i): the modes keep ringing, at the clamped frequencies
  (3.70 Hz, 23.2 Hz, ... for the DMA arm, where the pinned hub gives 14.2 Hz, 34.4 Hz, ...). After
  each stuck step theta and theta' are re-set from the modes so that theta_c stays exactly at the
  value it stuck at and v is exactly zero.
* an elastic joint (`flexsym.model.modes.JointModes`) changes nothing here: phi_i'(0) in these rows is the rotor's
  Theta_i, so theta_c is the motor angle, friction acts where the torque does (on the rotor) and a stuck
  joint holds the motor while the link rings on the spring (tests/test_joint_bench_fe.py checks both against
  an FE model).

Scheme and accuracy. Each tick is one exact ZOH step (`expm` of the augmented matrix, computed once)
in the mode the tick starts in: sliding with the Coulomb level held over the tick, or stuck. The same
product gives the event function at the tick end (v when sliding, the friction load when stuck) and
its rate (the hub acceleration, the load rate). The tick is redone on a finer grid if the event
function crossed (v changed sign, the load left the static band), or if it has an extremum inside the
tick (its rate changed sign) that comes within 2 dt |rate| of the threshold, which catches a velocity
that touches zero and recovers within the tick. That slow path scans the tick in 64 exact sub-steps
and refines the first crossing by binary lifting with precomputed exact steps of dt / 2^j, one
matrix-vector product per level, down to dt / 2^20 (0.24 ns at 4 kHz). Between events the solution
is exact for the held torques, and the event time is exact to that grid. At a zero crossing of v the
velocity is set to exactly zero (a change of at most |theta_c''| dt / 2^20) and the joint sticks if
the load is within the static level, else it slides the other way; at a breakaway it slides in the
direction of the load; the rest of the tick goes the same way. A 4 kHz and an 8 kHz run of the same
held torque agree to 1e-10 rad (tests/test_plant.py). Approximations: friction levels that depend on
theta_c or on the sliding speed (a Stribeck curve) and external torques are held over a
tick (the position-dependent change within 250 us is below 1e-3 of the level at joint speeds
below 4 rad/s); events that come and go within one 64th of a tick are
not seen.

Speed: one tick without an event is one product of an (N+3) x (N+4) matrix with a row of the
preallocated state array (N = 2 n + 2 = 18 for 8 modes) plus float arithmetic; the outputs, noise and
the record are computed from the stored states afterwards, vectorised.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Any

import numpy as np

from flexsym.bench.controllers import Controller
from flexsym.bench.effects import AppliedEffects, EffectSetting, JointFriction, apply_effects
from flexsym.errors import InputError, param_error
from flexsym.files.record import FORMAT, Record, write_record
from flexsym.model.arm import Arm, check_mode_count
from flexsym.model.modal import ModalModel, zoh
from flexsym.model.modes import compute_modes

#: Strain-gauge positions of the DMA arm as in the example record, m.
KAPPA_POSITIONS_M = (0.05, 0.14, 0.23, 0.32, 0.41, 0.5, 0.59)
DMA_LENGTH_M = 0.655
PLANT_MODES = 8
PLANT_MAX_MODES = 80  #: the bench may carry more modes than an arm file declares (convergence studies)


def default_gauges(arm: Arm) -> tuple[float, ...]:
    """The DMA's gauge positions, m; on a link too short to carry them, the same layout scaled to its length."""
    length = arm.beam.length
    if length >= max(KAPPA_POSITIONS_M):
        return KAPPA_POSITIONS_M
    return tuple(x * length / DMA_LENGTH_M for x in KAPPA_POSITIONS_M)


EVENT_LEVELS = 20  #: events are located on the grid dt / 2^EVENT_LEVELS
SCAN_LEVELS = 6  #: a tick with a possible event is scanned in dt / 2^SCAN_LEVELS sub-steps
_MAX_EVENTS_PER_TICK = 10_000


@dataclass(frozen=True)
class SensorNoise:
    """White noise on the analogue sensors (standard deviations); defaults: the example record's noise floor."""

    theta_t: float = 1e-4  #: rad
    tip_acc: float = 0.05  #: rad/s^2
    kappa: float = 1e-4  #: 1/m


@dataclass(frozen=True)
class Bench:
    """The simulated test bench of an arm: what the plant has beyond the planning model.

    `friction`, `encoder` and `noise` switch joint friction (Fs, Fv of the arm file, with stick-slip),
    encoder quantisation (the arm's counts per revolution) and sensor noise; `effects` are applied on top
    of those the arm file declares. `torque_max` overrides the arm's actuator limit. `delay_ticks` = 1 is a
    controller whose computation takes a tick: the torque computed from the reading at t_k is applied over
    [t_(k+1), t_(k+2)) (zero over the first tick); 0 (the default) applies it at once.
    """

    arm: Arm
    modes: int = PLANT_MODES
    friction: bool = True
    encoder: bool = True
    noise: SensorNoise | None = SensorNoise()
    torque_max: float | None = None  #: N m
    effects: tuple[EffectSetting, ...] = ()
    kappa_positions_m: tuple[float, ...] | None = None  #: m; None: `default_gauges(arm)`
    friction_error: float = 1.0  #: the joint's Fs, Fv are the arm file's x this (its compensation keeps the file's)
    delay_ticks: int = 0  #: computation delay: the torque computed from the reading at t_k acts from t_(k + delay)

    def __post_init__(self) -> None:
        check_mode_count(self.modes, "plant_modes", PLANT_MAX_MODES)
        applied = self.applied  # the arm file's effects are checked here, at the border
        if self.torque_max is not None and not self.torque_max > 0:
            raise param_error("torque_max", f"must be > 0 N m, got {self.torque_max!r}")
        if self.kappa_positions_m is None:
            object.__setattr__(self, "kappa_positions_m", default_gauges(self.arm))
        length = self.arm.beam.length
        if not all(0.0 <= x <= length for x in self.kappa_positions_m):
            raise InputError(f"kappa_positions_m: gauge positions must lie on the link [0, {length:g}] m")
        if not self.friction and applied.of_kind("friction"):
            raise param_error("effects", "a friction effect needs the bench's joint friction on")
        if not (math.isfinite(self.friction_error) and self.friction_error >= 0):
            raise param_error("friction_error", f"must be a finite factor >= 0, got {self.friction_error!r}")
        if isinstance(self.delay_ticks, bool) or self.delay_ticks not in (0, 1):
            raise param_error("delay_ticks", f"must be 0 or 1 (ticks of computation delay), got {self.delay_ticks!r}")

    @cached_property
    def applied(self) -> AppliedEffects:
        """All effects: the arm file's, then the bench's own, on the joint friction the bench has (the arm file's
        Fs, Fv x friction_error)."""
        f = self.arm.friction
        joint = replace(f, Fs=self.friction_error * f.Fs, Fv=self.friction_error * f.Fv)
        return apply_effects(replace(self.arm, friction=joint), self.effects)

    @property
    def settings(self) -> tuple[EffectSetting, ...]:
        return self.applied.settings

    @cached_property
    def model(self) -> ModalModel:
        return ModalModel(self.applied.modes(compute_modes(self.arm, self.modes)))

    @cached_property
    def joint_friction(self) -> JointFriction | None:
        if not self.friction:
            return None
        law = self.applied.friction
        return None if law.Fs == 0 and law.Fv == 0 else law  # a frictionless joint never sticks

    @property
    def sample_rate_hz(self) -> float:
        return self.arm.sensors.sample_rate_hz

    @property
    def resolution(self) -> float:
        """Encoder step, rad (0: ideal encoder)."""
        counts = self.arm.sensors.encoder_counts_per_rev
        return 2 * math.pi / counts if self.encoder and counts else 0.0

    @property
    def saturation(self) -> float:
        return self.arm.actuator.torque_max if self.torque_max is None else self.torque_max

    @cached_property
    def stepper(self) -> _Stepper:
        fv = self.joint_friction.Fv if self.joint_friction else 0.0
        return _Stepper(self.model, 1.0 / self.sample_rate_hz, fv)

    def describe(self) -> dict[str, Any]:
        return {"modes": self.modes, "friction": self.friction, "encoder_resolution_rad": self.resolution,
                "noise": None if self.noise is None else vars(self.noise),
                "torque_max": self.saturation if math.isfinite(self.saturation) else None,
                "effects": [str(s) for s in self.settings], "friction_error": self.friction_error,
                **({"delay_ticks": self.delay_ticks} if self.delay_ticks else {})}


def planning_bench(arm: Arm) -> Bench:
    """The bench reduced to the planning model: the arm file's modes, no friction, ideal sensors, no limit."""
    return Bench(arm, arm.modes.count, friction=False, encoder=False, noise=None, torque_max=math.inf)


@dataclass(frozen=True)
class HubDynamics:
    """The modal model in the joint's two friction modes (module docstring); the diagnosis steps the same.

    Sliding: x' = Av x + B w with the viscous friction inside Av and w the other hub torques. Stuck:
    x' = As x, where keeping the hub still takes the friction load -g x (minus the applied torques), and
    P re-sets theta, theta' from the modes so that theta_c stays at its held value."""

    Cc: np.ndarray  #: row of theta_c
    Cv: np.ndarray  #: row of its rate
    b: float  #: hub acceleration per unit hub torque, 1/(kg m^2)
    g: np.ndarray  #: stuck: the net hub torque is -g x
    Av: np.ndarray
    As: np.ndarray
    P: np.ndarray


def hub_dynamics(model: ModalModel, fv: float) -> HubDynamics:
    n, N = model.n, 2 * model.n + 2
    A, B = model.A, model.B
    Cc, _ = model.output("theta_c")
    Cv = model.velocity(Cc)
    b = float(Cv @ B)
    g = Cv @ A / b
    P = np.eye(N)
    P[0, :], P[n + 1, :] = 0.0, 0.0
    P[0, 1 : n + 1] = P[n + 1, n + 2 :] = -model.modes.dphi0
    return HubDynamics(Cc, Cv, b, g, A - fv * np.outer(B, Cv), A - np.outer(B, g), P)


class _Stepper:
    """Exact ZOH steps of the bench in its two friction modes (module docstring), for a whole tick and
    for the dyadic sub-steps dt / 2^j used to locate events.

    A state row is [x (N), theta_c, e, e', input] (length N + 4); one fast step maps a row to the first
    N + 3 entries of the next. Sliding: input = the constant hub torque w = tau + tau_ext - s Fc, event
    value e = v, e' = the state part Cv A_v x of the hub acceleration (which is e' + b w). Stuck: input =
    the held theta_c, e = g x (the friction load minus the applied torques), e' its rate g A_s x.
    """

    def __init__(self, model: ModalModel, dt: float, fv: float):
        n, N = model.n, 2 * model.n + 2
        self.model, self.n, self.N, self.dt = model, n, N, dt
        B = model.B
        h = hub_dynamics(model, fv)
        Cv = h.Cv
        self.b, self.Cc, self.Cv, self.fv, self.g, self.P = h.b, h.Cc, Cv, fv, h.g, h.P
        self.dphi0 = model.modes.dphi0
        self.acc = Cv @ h.Av  # sliding: hub acceleration = acc x + b w
        self.gdot = self.g @ h.As  # stuck: rate of the load
        units = 1 << EVENT_LEVELS
        self.units = units
        self.slide_steps = [zoh(h.Av, B, dt * (1 << j) / units) for j in range(EVENT_LEVELS + 1)]
        self.stuck_steps = [zoh(h.As, B, dt * (1 << j) / units)[0] for j in range(EVENT_LEVELS + 1)]
        P = self.P
        Phi, Gam = self.slide_steps[-1]
        self.slide = self._fast(Phi, Gam, Cv, self.acc)
        e0 = np.zeros(N)
        e0[0] = 1.0
        self.stuck = self._fast(P @ self.stuck_steps[-1], e0, self.g, self.gdot)
        self.stuck[N, :N] = 0.0  # theta_c = the held value, bit for bit
        self.stuck[N, N + 3] = 1.0

    def _fast(self, Phi: np.ndarray, Gam: np.ndarray, *rows: np.ndarray) -> np.ndarray:
        N = self.N
        M = np.zeros((N + 3, N + 4))
        M[:N, :N], M[:N, N + 3] = Phi, Gam
        for i, row in enumerate((self.Cc, *rows)):
            M[N + i, :N], M[N + i, N + 3] = row @ Phi, row @ Gam
        return M

    def partial(self, f: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Phi, Gam, Stuck) of an exact step of f dt (0 < f < 1) from a tick's start, Stuck with the re-set P."""
        h = hub_dynamics(self.model, self.fv)
        Phi, Gam = zoh(h.Av, self.model.B, f * self.dt)
        return Phi, Gam, self.P @ zoh(h.As, self.model.B, f * self.dt)[0]

    def values(self, x: np.ndarray, mode: int) -> tuple[float, float]:
        """(e, e') of a state in a mode (class docstring)."""
        if mode == 0:
            return float(self.g @ x), float(self.gdot @ x)
        return float(self.Cv @ x), float(self.acc @ x)

    # --- the slow path: a tick with events -------------------------------------------------

    def hold(self, x: np.ndarray, theta_hold: float) -> np.ndarray:
        """x with theta, theta' re-set from the modes: theta_c = theta_hold, v = 0."""
        x = self.P @ x
        x[0] += theta_hold
        return x

    def _sub(self, x: np.ndarray, j: int, mode: int, w: float, theta_hold: float) -> np.ndarray:
        if mode == 0:
            return self.hold(self.stuck_steps[j] @ x, theta_hold)
        Phi, Gam = self.slide_steps[j]
        return Phi @ x + Gam * w

    def _advance(self, x: np.ndarray, units: int, mode: int, w: float, theta_hold: float) -> np.ndarray:
        for j in range(units.bit_length() - 1, -1, -1):
            if units >> j & 1:
                x = self._sub(x, j, mode, w, theta_hold)
        return x

    def scan(self, x: np.ndarray, left: int, mode: int, w: float, theta_hold: float,
             crossed: Callable[[np.ndarray], bool]) -> tuple[int, np.ndarray, tuple[int, np.ndarray] | None]:
        """Step x over `left` units in sub-steps of dt / 2^SCAN_LEVELS (the last one shorter) up to the first
        whose end has crossed: (units before it, the state there, (its length, its end state)), or
        (left, end state, None)."""
        scan = 1 << (EVENT_LEVELS - SCAN_LEVELS)
        pos = 0
        while pos < left:
            h = min(scan, left - pos)
            y = self._advance(x, h, mode, w, theta_hold)
            if crossed(y):
                return pos, x, (h, y)
            pos, x = pos + h, y
        return pos, x, None

    def tick_with_events(self, x: np.ndarray, mode: int, theta_hold: float, u: float, fc: float, fst: float,
                         scan: Callable[..., tuple[int, np.ndarray, tuple[int, np.ndarray] | None]] | None = None,
                         ) -> tuple[np.ndarray, int, float, int]:
        """One tick from state x (mode -1/+1 sliding, 0 stuck) under hub torque u (motor + external) with
        Coulomb and static levels fc, fst: returns (end state, end mode, held theta_c, events).

        The tick is scanned in 2^SCAN_LEVELS sub-steps (an event that comes and goes within one of them
        changes the event function by less than 1e-4 of its amplitude for modes up to 600 Hz), and the
        first sub-step where the event function crosses is refined by binary lifting on the unit grid.
        `scan` replaces `self.scan` (same signature; `flexsym.bench.batch` scans in closed form).
        """
        left, events = self.units, 0
        while left:
            load = u + self.g @ x
            if mode == 0 and abs(load) > fst:
                mode = 1 if load > 0 else -1  # breakaway, in the direction of the load
            w = u - mode * fc

            def crossed(y: np.ndarray, mode: int = mode) -> bool:
                if mode == 0:
                    return abs(u + self.g @ y) > fst
                return mode * (self.Cv @ y) <= 0.0

            pos, x, hit = (scan or self.scan)(x, left, mode, w, theta_hold, crossed)
            if hit is None:
                return x, mode, theta_hold, events
            h, x_hi = hit
            lo, hi, x_lo = 0, h, x  # binary lifting: crossed(x_lo) false, crossed(x_hi) true
            for j in range(h.bit_length() - 1, -1, -1):
                mid = lo + (1 << j)
                if mid >= hi:
                    continue
                y = self._sub(x_lo, j, mode, w, theta_hold)
                if crossed(y):
                    hi, x_hi = mid, y
                else:
                    lo, x_lo = mid, y
            x, left = x_hi.copy(), left - pos - hi
            events += 1
            if events > _MAX_EVENTS_PER_TICK:
                raise RuntimeError("stick-slip: too many friction events in one tick")
            if mode != 0:  # the joint velocity reached zero: stick, or slide the other way
                x[self.n + 1] = -self.dphi0 @ x[self.n + 2 :]
                load = u + self.g @ x
                if abs(load) <= fst:
                    mode, theta_hold = 0, float(self.Cc @ x)
                    x = self.hold(x, theta_hold)
                else:
                    mode = 1 if load > 0 else -1
            # (a breakaway is handled at the top of the loop)
        return x, mode, theta_hold, events


@dataclass(frozen=True)
class Run:
    """One simulated experiment: measured signals at the sample times t_k = k / f_s, and the truth.

    `tau` is the torque command after saturation (the record's column); `tau_motor` what reached the
    arm after command effects. theta_c is the encoder reading; theta_t, tip_acc and kappa carry sensor
    noise; `x` is the true state (theta, delta_1..n, theta', delta_1..n') at the sample times.
    """

    bench: Bench
    t: np.ndarray  #: s
    tau: np.ndarray  #: N m
    tau_motor: np.ndarray  #: N m
    theta_c: np.ndarray  #: rad (encoder)
    theta_t: np.ndarray  #: rad (measured)
    tip_acc: np.ndarray  #: rad/s^2 (measured), theta_t'' at the sample (`ModalModel.tip_accelerometer`)
    kappa: np.ndarray  #: (len(t), gauges) curvature w''(x_k), 1/m (measured)
    x: np.ndarray  #: true state, (len(t), 2n + 2)
    theta_c_true: np.ndarray  #: rad; exactly the held value while the joint is stuck
    stuck: np.ndarray  #: bool: joint stuck at the sample time
    events: int  #: friction events (stops, breakaways, reversals)
    seed: int
    controller: Mapping[str, Any] = field(default_factory=dict)

    def true(self, name: str) -> np.ndarray:
        """A noise-free position output of the plant model: theta, theta_c, theta_t, tip_deflection."""
        C, _ = self.bench.model.output(name)
        return self.x @ C

    def columns(self) -> dict[str, np.ndarray]:
        cols = {"t": self.t, "tau": self.tau, "theta_c": self.theta_c, "theta_t": self.theta_t,
                "tip_acc": self.tip_acc}
        cols.update({f"kappa_{i + 1}": self.kappa[:, i] for i in range(self.kappa.shape[1])})
        return cols

    def to_record(self, description: str = "simulated experiment (flexsym plant)", source: str = "<memory>",
                  ) -> Record:
        """The run as a flexsym-record/1 record in memory (docs/record-format.md): the measured columns, and as
        metadata the sample rate, gauge positions, controller, arm, description, bench and noise seed."""
        b = self.bench
        return Record({"format": FORMAT, "sample_rate_hz": b.sample_rate_hz,
                       "kappa_positions_m": list(b.kappa_positions_m), "controller": dict(self.controller),
                       "arm": b.arm.name, "description": description, "plant": b.describe(), "seed": self.seed},
                      self.columns(), source)

    def write(self, path: str | os.PathLike, description: str = "simulated experiment (flexsym plant)") -> Record:
        """Write the run as a flexsym-record/1 file (atomic; InputError if the path cannot be written)."""
        return write_record(path, self.to_record(description))


def simulate(bench: Bench, controller: Controller, duration: float, *, theta0: float = 0.0, seed: int = 0,
             x0: np.ndarray | None = None) -> Run:
    """Run `controller` on the bench for `duration` s from rest at joint angle theta0 (rad), or from the true
    state x0 (theta, delta, theta', delta') if given (stuck if its hub velocity is below 1e-12 rad/s).

    Each tick k: encoder reading of theta_c(t_k) -> controller.step(k, t_k, reading) -> saturation ->
    (with bench.delay_ticks = 1: the torque computed at the previous tick instead, zero at k = 0) -> command
    effects -> held over [t_k, t_k+1) with the external torques; noise drawn from `seed`. `Run.tau` is the torque
    applied over each tick, so the record of a delayed bench holds what acted on the arm.
    """
    if not (math.isfinite(duration) and duration > 0):
        raise InputError(f"duration must be a finite time > 0 s, got {duration!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise param_error("seed", f"must be an integer >= 0, got {seed!r}")
    fs = bench.sample_rate_hz
    K = max(1, int(round(duration * fs)))
    st = bench.stepper
    N = st.N
    X = np.zeros((K + 1, N + 4))
    if x0 is None:
        X[0, 0] = X[0, N] = theta0
    else:
        X[0, :N] = x0
        X[0, N] = theta0 = float(st.Cc @ X[0, :N])
    mode_end = np.zeros(K + 1, dtype=np.int8)  # friction mode at each sample time (0 = stuck)
    w_end = np.zeros(K)  # sliding input at the end of each tick (net hub torque before viscous friction)
    tau_cmd = np.empty(K)
    tau_mot = np.empty(K)
    commands = bench.applied.commands(st.dt)
    externals = bench.applied.externals()
    fr = bench.joint_friction
    q = bench.resolution
    tmax = bench.saturation
    slide, stuck, b, dt2 = st.slide, st.stuck, st.b, 2.0 * st.dt
    fc, fst = fr.levels(theta0) if fr else (0.0, 0.0)
    varying = fr is not None and (fr.position_dependent or fr.speed_dependent)
    v0 = float(st.Cv @ X[0, :N])
    mode = (0 if abs(v0) <= 1e-12 else 1 if v0 > 0 else -1) if fr else 1  # without friction: never stuck
    if mode == 0:
        X[0, :N] = st.hold(X[0, :N], theta0)
    hold = theta0
    theta_c = theta0
    ev, dev = st.values(X[0, :N], mode)
    X[0, N + 1], X[0, N + 2] = ev, dev
    mode_end[0] = mode
    events = 0
    computed = 0.0  # with a computation delay: the torque computed at the previous tick
    controller.reset()
    for k in range(K):
        t = k / fs
        meas = q * math.floor(theta_c / q + 0.5) if q else theta_c
        u = controller.step(k, t, meas)
        if not math.isfinite(u):
            raise RuntimeError(f"controller returned torque {u!r} at t = {t:g} s")
        u = min(max(u, -tmax), tmax)
        if bench.delay_ticks:
            u, computed = computed, u
        tau_cmd[k] = u
        for c in commands:
            u = c(u)
        tau_mot[k] = u
        for e in externals:
            u += e(t, theta_c)
        row = X[k]
        if fr is None:
            row[N + 3] = u
            np.dot(slide, row, out=X[k + 1, : N + 3])
            w_end[k] = u
        else:
            if varying:  # held over the tick; while sliding ev is the joint speed at its start
                fc, fst = fr.levels(theta_c, ev if mode else 0.0)
            if mode == 0:
                load0 = u + ev
                if abs(load0) > fst:  # breakaway at the tick start
                    mode = 1 if load0 > 0 else -1
                    ev, dev = 0.0, float(st.acc @ row[:N])
            if mode == 0:
                row[N + 3] = hold
                np.dot(stuck, row, out=X[k + 1, : N + 3])
                load1, dev1 = u + X.item(k + 1, N + 1), X.item(k + 1, N + 2)
                # done unless the load left the static band at the end, or has an extremum inside the tick
                # that comes within reach of the band edge
                done = abs(load1) <= fst and not (
                    dev * dev1 < 0 and fst - max(abs(load0), abs(load1)) < dt2 * max(abs(dev), abs(dev1)))
            else:
                w = u - mode * fc
                row[N + 3] = w
                np.dot(slide, row, out=X[k + 1, : N + 3])
                w_end[k] = w
                sv1, a0, a1 = mode * X.item(k + 1, N + 1), mode * (dev + b * w), mode * (X.item(k + 1, N + 2) + b * w)
                # done unless v crossed zero, or has a minimum inside the tick that may reach zero
                done = sv1 > 0.0 and not (a0 < 0.0 < a1 and min(mode * ev, sv1) < dt2 * max(-a0, a1))
            if not done:
                x, mode, hold, ne = st.tick_with_events(row[:N].copy(), mode, hold, u, fc, fst)
                events += ne
                X[k + 1, :N] = x
                X[k + 1, N] = hold if mode == 0 else float(st.Cc @ x)
                X[k + 1, N + 1], X[k + 1, N + 2] = st.values(x, mode)
                w_end[k] = u - mode * fc
        mode_end[k + 1] = mode
        theta_c, ev, dev = X.item(k + 1, N), X.item(k + 1, N + 1), X.item(k + 1, N + 2)
    return _outputs(bench, X, mode_end, w_end, tau_cmd, tau_mot, events, seed, controller)


def _states_at(bench: Bench, X: np.ndarray, mode_end: np.ndarray, w_end: np.ndarray, offset: float) -> np.ndarray:
    """True states (K, N) at t_k + offset / f_s, k = 0 .. K - 1: the sample times of a link channel `offset` ticks
    after the encoder (`channel_timing`). Inside a tick that stays in one friction mode, the exact step of the
    fraction from the tick's start under its held input; in a tick with a friction event, the states at its ends
    interpolated; before the run the first state, after it the last."""
    st = bench.stepper
    K, N = len(w_end), st.N
    whole = math.floor(offset)
    frac = offset - whole
    j = np.arange(K) + whole  # the tick each sample falls in
    jc = np.clip(j, 0, K - 1)
    if frac == 0.0:
        return X[np.clip(j, 0, K), :N]
    Phi, Gam, Stuck = st.partial(frac)
    x0, x1 = X[jc, :N], X[jc + 1, :N]
    slide = x0 @ Phi.T + np.outer(w_end[jc], Gam)
    stuck = x0 @ Stuck.T
    stuck[:, 0] += X[jc, N]  # the held theta_c
    m0, m1 = mode_end[jc], mode_end[jc + 1]
    out = np.where(((m0 == m1) & (m0 != 0))[:, None], slide,
                   np.where(((m0 == 0) & (m1 == 0))[:, None], stuck, (1.0 - frac) * x0 + frac * x1))
    out[j < 0] = X[0, :N]
    out[j >= K] = X[K, :N]
    return out


def _outputs(bench: Bench, X: np.ndarray, mode_end: np.ndarray, w_end: np.ndarray, tau_cmd: np.ndarray,
             tau_mot: np.ndarray, events: int, seed: int, controller: Controller) -> Run:
    st, model = bench.stepper, bench.model
    K, N = len(tau_cmd), st.N
    x = X[:K, :N]
    fs = bench.sample_rate_hz
    # net hub torque just before each sample (held over the previous tick): sliding w - Fv v, stuck -g x
    x_next = X[1 : K + 1, :N]
    u_end = np.where(mode_end[1:] == 0, -(x_next @ st.g), w_end - st.fv * (x_next @ st.Cv))
    u_before = np.concatenate([[0.0], u_end[:-1]])
    offsets = bench.applied.channel_offsets()  # the link channels' sample times (`channel_timing`)
    at = {ch: x if d == 0.0 else _states_at(bench, X, mode_end, w_end, d) for ch, d in offsets.items()}
    Ct, _ = model.output("theta_t")
    theta_t = at["theta_t"] @ Ct
    Ca, Da = model.tip_accelerometer()  # theta_t'' (its feedthrough Da is zero: the nearest sample's torque)
    tip_acc = at["tip_acc"] @ Ca + Da * u_before[np.clip(np.arange(K) + round(offsets["tip_acc"]), 0, K - 1)]
    kappa = at["kappa"] @ model.strain_gauges(np.asarray(bench.kappa_positions_m)).T  # with the truncated modes'
    # statics
    theta_c_true = X[:K, N].copy()
    q = bench.resolution
    theta_c = q * np.floor(theta_c_true / q + 0.5) if q else theta_c_true.copy()
    noise = bench.noise
    if noise is not None:
        rng = np.random.default_rng(seed)
        theta_t = theta_t + noise.theta_t * rng.standard_normal(K)
        tip_acc = tip_acc + noise.tip_acc * rng.standard_normal(K)
        kappa = kappa + noise.kappa * rng.standard_normal(kappa.shape)
    describe = getattr(controller, "describe", None)
    return Run(bench, np.arange(K) / fs, tau_cmd, tau_mot, theta_c, theta_t, tip_acc, kappa, x.copy(), theta_c_true,
               mode_end[:K] == 0 if bench.joint_friction else np.zeros(K, dtype=bool), events, seed,
               describe() if describe else {})

