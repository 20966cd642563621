"""The simulated bench: the arm on its 4 kHz controller, with what the planning model leaves out.

The plant is the modal model of eqs. (3), (5), (6) (`flexsym.model.modal.ModalModel`) with more modes than the
planner (default 8), driven through a zero-order hold at the arm's sample rate by a `Controller` that
sees only the encoder. Around it: actuator saturation, joint friction with stick-slip, encoder
quantisation, noise on the analogue sensors (tip angle, tip acceleration, strain gauges), and the
effects of `flexsym.bench.effects`. The tip accelerometer reads `ModalModel.tip_accelerometer`: theta_t'' without the
instantaneous jump that truncating the modes puts into it. Optionally the controller's computation takes a
tick (the effect `computation_delay`).

The tick itself (the exact steps in the joint's two friction modes, the stick-slip events, the controller's
arithmetic, the effects as data) is `flexsym.bench.kernel`'s, which runs one bench here and many side by side in
`flexsym.bench.batch`; this module says what a bench is (`Bench`), sets the kernel's arrays up from the benches
and controllers (`loop_setup`) and turns the stored states into measured signals (`_outputs`): encoder, noise,
the tip accelerometer, the gauges and the sample timing of the link's channels (the `channel_timing` trait).
"""

from __future__ import annotations

import functools
import math
import os
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from flexsym.bench import kernel
from flexsym.bench.controllers import Controller, LawController, OpenLoop, TrackingLaw
from flexsym.bench.effects import (
    AppliedEffects,
    CommandStage,
    EffectSetting,
    HubTorque,
    JointFriction,
    apply_effects,
    arm_modes,
)
from flexsym.errors import InputError, param_error
from flexsym.files.record import FORMAT, Record, write_record
from flexsym.model.arm import Arm, check_mode_count
from flexsym.model.modal import ModalModel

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
    of those the arm file declares: every perturbation of the bench is one (`flexsym.bench.effects`: a friction
    mismatch `friction_factor`, a computation delay `computation_delay`, frequencies off `frequency_factor`, ...).
    `torque_max` overrides the arm's actuator limit.
    """

    arm: Arm
    modes: int = PLANT_MODES
    friction: bool = True
    encoder: bool = True
    noise: SensorNoise | None = SensorNoise()
    torque_max: float | None = None  #: N m
    effects: tuple[EffectSetting, ...] = ()
    kappa_positions_m: tuple[float, ...] | None = None  #: m; None: `default_gauges(arm)`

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
        if self.delay_ticks > 1:
            raise param_error("effects", f"computation_delay: {self.delay_ticks} ticks in all, at most 1 is modelled")

    @cached_property
    def applied(self) -> AppliedEffects:
        """All effects: the arm file's, then the bench's own."""
        return apply_effects(self.arm, self.effects)

    @property
    def delay_ticks(self) -> int:
        """Ticks of computation delay (`computation_delay`): the torque computed at t_k acts from t_(k + this)."""
        return self.applied.delay_ticks()

    @property
    def friction_error(self) -> float:
        """The joint's Fs, Fv over the arm file's from `friction_factor` settings (1 without; for records)."""
        return math.prod(s.values["factor"] for s in self.settings if s.name == "friction_factor")

    @property
    def settings(self) -> tuple[EffectSetting, ...]:
        return self.applied.settings

    @cached_property
    def model(self) -> ModalModel:
        return ModalModel(self.applied.modes(arm_modes(self.arm, self.modes)))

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
    def stepper(self) -> kernel.TickSteps:
        """The kernel's exact steps of this bench's plant (`flexsym.bench.kernel.TickSteps`)."""
        fv = self.joint_friction.Fv if self.joint_friction else 0.0
        return kernel.TickSteps(self.model, 1.0 / self.sample_rate_hz, fv)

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


def _as_table(c: Any) -> tuple[Callable[[], np.ndarray], tuple[float, float, float], tuple[float, ...]] | None:
    """A controller the loop runs itself: its references on the tick grid (a function making them, (ticks, 3):
    feedforward, theta_c ref and its rate; called once for the controllers that share a law), the values after
    them and its constants (the filter's a, rate, deadband, kp, kd, the law's clip); None for one it calls from
    Python each tick."""
    if isinstance(c, LawController) and isinstance(c.law, TrackingLaw):
        ff, r, vr, rest = c._grid
        law = c.law
        return (lambda: np.array([ff, r, vr]).T), rest, (c._a, c.sample_rate_hz, c.deadband, law.kp, law.kd,
                                                          law.torque_max)
    if isinstance(c, OpenLoop):  # the feedforward alone: kp = kd = 0, no clip

        def table() -> np.ndarray:
            out = np.zeros((len(c._tau), 3))
            out[:, 0] = c._tau
            return out

        return table, (0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0, 0.0, math.inf)
    return None


def _stack(rows: Sequence[Sequence[Any]], shape: tuple[int, ...], dtype: Any = float) -> np.ndarray:
    out = np.zeros((len(rows), *shape), dtype=dtype)
    for i, r in enumerate(rows):
        if len(r):
            out[i, : len(r)] = r
    return out


@dataclass
class _Python:
    """The parts of variant i the loop cannot read, called from Python before each tick."""

    i: int
    controller: Any  #: a Controller called each tick (None: the loop's own)
    stages: list[Callable[[float], float]] | None  #: all command stages, when one is a Python function
    externals: list[Callable[[float, float], float]]  #: hub torques that are Python functions
    q: float
    tmax: float
    delay: int
    computed: float = 0.0


def loop_setup(benches: Sequence[Bench], controllers: Sequence[Any], theta0: float,
               x0: np.ndarray | None = None) -> kernel.Loop:
    """The arrays of the compiled tick (`flexsym.bench.kernel.Loop`) for controllers[i] on benches[i] from rest at
    joint angle theta0, or from the true state x0 (theta, delta, theta', delta'; stuck if its hub velocity is below
    1e-12 rad/s) for every variant."""
    B = len(benches)
    steps = [b.stepper for b in benches]
    N = steps[0].N
    dt = steps[0].dt
    tables: list[np.ndarray] = []
    rests: list[tuple[float, float, float]] = []
    columns: dict[tuple[int, float], int] = {}
    index = np.zeros(B, dtype=np.int64)
    par = np.zeros((B, kernel.NPAR))
    python: list[_Python] = []
    harm, cmds, terms = [], [], []
    for i, (b, c, s) in enumerate(zip(benches, controllers, steps, strict=True)):
        p = par[i]
        table = _as_table(c)
        stages = b.applied.stages(dt)
        data_stages = all(isinstance(st, CommandStage) for st in stages)
        ext = b.applied.hub_torques()
        py_ext = [e for e in ext if not isinstance(e, HubTorque)]
        if table is not None:
            ref, rest, (a, rate, deadband, kp, kd, clip) = table
            key = (id(getattr(c, "law", c)), rate)
            if key not in columns:
                columns[key] = len(tables)
                tables.append(ref())
                rests.append(rest)
            index[i] = columns[key]
            p[kernel._A], p[kernel._ONE_MINUS_A], p[kernel._FS], p[kernel._DEADBAND] = a, 1.0 - a, rate, deadband
            p[kernel._KP], p[kernel._KD], p[kernel._LAW_MAX] = kp, kd, clip
            p[kernel._REST_REF] = rest[1]
        control = (kernel.CONTROL_ACTUATED if not data_stages else
                   kernel.CONTROL_TABLE if table is not None else kernel.CONTROL_GIVEN)
        p[kernel._CONTROL] = control
        p[kernel._Q], p[kernel._TMAX], p[kernel._DELAY], p[kernel._H] = b.resolution, b.saturation, b.delay_ticks, dt
        fr = b.joint_friction
        if fr is not None:
            p[kernel._HAS_FR] = 1.0
            p[kernel._FC], p[kernel._FST] = fr.levels(theta0 if x0 is None else float(s.Cc @ x0))
            p[kernel._VARYING] = float(fr.position_dependent or fr.speed_dependent)
            p[kernel._FR_FS], p[kernel._FR_RATIO], p[kernel._FR_VS] = fr.Fs, fr.static_ratio, fr.stribeck_velocity
            harm.append(fr.harmonics)
        else:
            harm.append(())
        p[kernel._B_HUB] = s.b
        cmds.append(stages if data_stages else [])
        terms.append([row for e in ext if isinstance(e, HubTorque) for row in e.rows])
        if control != kernel.CONTROL_TABLE or py_ext:
            python.append(_Python(i, c if control != kernel.CONTROL_TABLE else None,
                                  stages if not data_stages else None, py_ext, b.resolution, b.saturation,
                                  b.delay_ticks))
    if not tables:
        tables, rests = [np.zeros((0, 3))], [(0.0, 0.0, 0.0)]
    n_ref = max(len(t) for t in tables)
    ref = np.empty((n_ref, 3, len(tables)))
    for j, t in enumerate(tables):
        ref[: len(t), :, j] = t
        ref[len(t) :, :, j] = rests[j]
    ref_end = np.array([len(tables[j]) for j in index], dtype=np.int64)

    # the arrays of each bench's steps, once for the variants that share them (a bench's runs under several laws);
    # the tick matrices transposed: a tick's product is then a sum of columns, done in SIMD lanes over the rows
    unique = list({id(s): s for s in steps}.values())
    si = np.array([[id(u) for u in unique].index(id(s)) for s in steps], dtype=np.int64)
    fast = np.ascontiguousarray(np.array([(u.slide, u.stuck) for u in unique]).transpose(0, 1, 3, 2))
    phi, gam, stk = (np.ascontiguousarray(np.array([u.sub_steps[j] for u in unique])) for j in range(3))
    P = np.array([u.P for u in unique])
    vec = np.zeros((len(unique), 6, N))
    for j, u in enumerate(unique):
        vec[j, :5] = u.g, u.gdot, u.Cv, u.acc, u.Cc
        vec[j, 5, : u.n] = u.dphi0

    S = max([len(c) for c in cmds] + [1])
    L = max([len(st.taps) for c in cmds for st in c] + [1])
    cmd_kind = _stack([[st.kind for st in c] for c in cmds], (S,), np.int64)
    cmd_level = _stack([[st.level for st in c] for c in cmds], (S,))
    cmd_taps = np.zeros((B, S, L))
    for i, c in enumerate(cmds):
        for j, st in enumerate(c):
            cmd_taps[i, j, : len(st.taps)] = st.taps
    T = max([len(t) for t in terms] + [1])
    H = max([len(h) for h in harm] + [1])

    W = np.zeros((B, N + 4))  # the rows of the current tick
    sg = np.zeros(B)
    hold = np.zeros(B)
    for i, (b, s) in enumerate(zip(benches, steps, strict=True)):
        if x0 is None:
            W[i, 0] = W[i, N] = theta0
        else:
            W[i, :N] = x0
            W[i, N] = float(s.Cc @ x0)
        v0 = float(s.Cv @ W[i, :N])
        # friction mode -1/+1 sliding, 0 stuck; from rest stuck, or never without friction
        sg[i] = (0 if abs(v0) <= 1e-12 else 1 if v0 > 0 else -1) if b.joint_friction else 1
        hold[i] = W[i, N]
        if sg[i] == 0:
            W[i, :N] = s.hold(W[i, :N], hold[i])
        W[i, N + 1], W[i, N + 2] = s.values(W[i, :N], int(sg[i]))
    loop = kernel.Loop(n_ref, ref, index, ref_end, par, si, fast, phi, gam, stk, P, vec, dt,
                       _stack(harm, (H, 3)), np.array([len(h) for h in harm], dtype=np.int64), cmd_kind, cmd_level,
                       cmd_taps, np.zeros((B, S, L)), np.array([len(c) for c in cmds], dtype=np.int64),
                       _stack(terms, (T, 4)), np.array([len(t) for t in terms], dtype=np.int64), np.zeros((B, 3)),
                       np.zeros((B, 4)), np.zeros(B), W, sg, hold, np.zeros((B, 2)), np.zeros(B, dtype=np.int64))
    if python:
        for h in python:
            if h.controller is not None:
                h.controller.reset()
        loop.before_tick = functools.partial(_before_tick, python)
    return loop


def _before_tick(python: Sequence[_Python], k: int, loop: kernel.Loop) -> None:
    """What the Python parts of the variants give the loop for tick k (`kernel.Loop.given`): the controller's
    torque on the encoder reading, or, with a Python command stage, the command after the saturation and the
    computation delay and the torque the stages make of it; the hub torques of Python functions."""
    N = loop.W.shape[1] - 4
    t = k * loop.dt
    for h in python:
        theta_c = float(loop.W[h.i, N])
        if not math.isfinite(theta_c):
            raise OverflowError(f"the plant's state is not finite at t = {t:g} s (variant {h.i})")
        g = loop.given[h.i]
        if h.controller is not None:
            u = h.controller.step(k, t, kernel.reading(h.q, theta_c))
            if not math.isfinite(u):
                raise RuntimeError(f"controller returned torque {u!r} at t = {t:g} s")
            g[kernel._G_U] = u
            if h.stages is not None:  # the loop's order: saturation, computation delay, the stages
                u = min(max(u, -h.tmax), h.tmax)
                if h.delay:
                    u, h.computed = h.computed, u
                g[kernel._G_TAU] = u
                for stage in h.stages:
                    u = stage(u)
                g[kernel._G_MOTOR] = u
        g[kernel._G_EXT] = sum(e(t, theta_c) for e in h.externals) if h.externals else 0.0


class RunSink:
    """Keeps everything a `Run` is made from: the states of every sample (each run's rows contiguous; column N + 3
    unused), the modes, sliding inputs, recorded commands and torques at the arm."""

    def __init__(self, B: int, K: int, N: int):
        self.X = state_store((B, K + 1, N + 4))
        self.mode_end = np.zeros((K + 1, B), dtype=np.int8)
        self.w_end, self.tau, self.motor = np.zeros((K, B)), np.empty((K, B)), np.empty((K, B))

    def start(self, W: np.ndarray, modes: np.ndarray) -> None:
        self.X[:, 0] = W
        self.mode_end[0] = modes

    def rows(self, k0: int, states: np.ndarray, modes: np.ndarray, w_end: np.ndarray, tau: np.ndarray,
             motor: np.ndarray) -> None:
        n = len(states)
        self.X[:, k0 + 1 : k0 + n + 1, : states.shape[2]] = states.transpose(1, 0, 2)
        self.mode_end[k0 + 1 : k0 + n + 1] = modes
        self.w_end[k0 : k0 + n], self.tau[k0 : k0 + n], self.motor[k0 : k0 + n] = w_end, tau, motor


STORE_KEEP_BYTES = 1 << 30  #: a state store up to this size is kept for the thread's next run
_store = threading.local()


def state_store(shape: tuple[int, ...]) -> np.ndarray:
    """An uninitialised array for the states of a run, from the memory of the thread's last run if it is large
    enough. Fresh memory costs a page fault per page at the first write, and on a sandboxed kernel those faults
    can take most of the time of a batch."""
    size = math.prod(shape)
    buf = _store.__dict__.pop("buf", None)  # taken: a run meanwhile in this thread gets its own
    if buf is None or buf.size < size:
        buf = np.empty(size)
    return buf[:size].reshape(shape)


def keep_store(X: np.ndarray) -> None:
    base = X.base if X.base is not None else X
    if base.nbytes <= STORE_KEEP_BYTES:
        _store.buf = base


def simulate(bench: Bench, controller: Controller, duration: float, *, theta0: float = 0.0, seed: int = 0,
             x0: np.ndarray | None = None) -> Run:
    """Run `controller` on the bench for `duration` s from rest at joint angle theta0 (rad), or from the true
    state x0 (theta, delta, theta', delta') if given (stuck if its hub velocity is below 1e-12 rad/s).

    Each tick k (`flexsym.bench.kernel`): encoder reading of theta_c(t_k) -> controller.step(k, t_k, reading) ->
    saturation -> (with a computation delay: the torque computed at the previous tick instead, zero at k = 0) ->
    command effects -> held over [t_k, t_k+1) with the external torques; noise drawn from `seed`. `Run.tau` is the
    torque applied over each tick, so the record of a delayed bench holds what acted on the arm.
    """
    if not (math.isfinite(duration) and duration > 0):
        raise InputError(f"duration must be a finite time > 0 s, got {duration!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise param_error("seed", f"must be an integer >= 0, got {seed!r}")
    K = max(1, int(round(duration * bench.sample_rate_hz)))
    loop = loop_setup([bench], [controller], theta0, x0)
    sink = RunSink(1, K, bench.stepper.N)
    kernel.step(loop, K, sink, lambda i: "controller")
    try:
        return outputs(bench, sink.X[0], sink.mode_end[:, 0].copy(), sink.w_end[:, 0].copy(), sink.tau[:, 0].copy(),
                       sink.motor[:, 0].copy(), int(loop.events[0]), seed, controller)
    finally:  # the Run holds copies of its rows
        keep_store(sink.X)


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


def outputs(bench: Bench, X: np.ndarray, mode_end: np.ndarray, w_end: np.ndarray, tau_cmd: np.ndarray,
            tau_mot: np.ndarray, events: int, seed: int, controller: Controller) -> Run:
    """The run's measured signals from its stored states (rows [x, theta_c, ...] at the K + 1 sample times, the
    friction modes there, the sliding inputs): encoder, tip angle, accelerometer and gauges (each link channel at
    its sample time, `channel_timing`), noise from `seed`."""
    st, model = bench.stepper, bench.model
    K, N = len(tau_cmd), st.N
    x = X[:K, :N]
    fs = bench.sample_rate_hz
    # net hub torque just before each sample (held over the previous tick): sliding w - Fv v, stuck -g x
    x_next = X[1 : K + 1, :N]
    u_end = np.where(mode_end[1:] == 0, -(x_next @ st.g), w_end - st.fv * (x_next @ st.Cv))
    u_before = np.concatenate([[0.0], u_end[:-1]])
    offsets = bench.applied.channel_offsets()
    at = {ch: x if d == 0.0 else _states_at(bench, X, mode_end, w_end, d) for ch, d in offsets.items()}
    Ct, _ = model.output("theta_t")
    theta_t = at["theta_t"] @ Ct
    Ca, Da = model.tip_accelerometer()  # theta_t'' (its feedthrough Da is zero: the nearest sample's torque)
    shift = np.clip(np.arange(K) + round(offsets["tip_acc"]), 0, K - 1)
    tip_acc = at["tip_acc"] @ Ca + Da * u_before[shift]
    kappa = at["kappa"] @ model.strain_gauges(np.asarray(bench.kappa_positions_m)).T  # with the truncated modes'
    # statics
    theta_c_true = X[:K, N].copy()
    theta_c = kernel.reading(bench.resolution, theta_c_true.copy())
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
