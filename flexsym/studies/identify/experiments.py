"""Identification experiments: the excitation profiles and the joint loop that plays them.

Two designs, both pure functions of their parameters that return a :class:`Profile` (torque
feedforward and joint references sampled at the control rate):

* :class:`SweepDesign`, the frequency sweep of Sect. 4 (constant amplitude, frequency rising
  linearly with time), for the FRF and the modal fit (eqs. 3-6);
* :class:`FrictionLadder`, constant-speed runs in both directions, for the friction regression
  tau_F = Fs sgn(dtheta_c) + Fv dtheta_c of Sect. 4.

Why the sweep rides on a constant joint speed by default: with the joint reversing every half
period, Coulomb friction is a +-Fs square wave locked to the velocity. Its fundamental,
4 Fs / pi = 0.064 N m on the dma arm, is 40 % of a 0.15 N m sweep and stands at 90 deg to the
torque, so an H1 estimate of the joint FRF comes out about 10 % low and 25 deg off, and the
resonances look damped by an amplitude-dependent amount. If instead the joint turns at a
mean speed well above the velocity the sweep itself causes (0.32 rad/s at 1 Hz on dma, a
few rad/s while crossing a resonance), dtheta_c never changes sign: Coulomb friction is the
constant Fs and only the linear viscous part Fv dtheta_c remains, which the modal fit models
exactly. The arm turns continuously (about 170 rad for the default 30 s sweep). ``bias_speed =
0`` gives the alternative, a weak joint PD that keeps the arm near its start, at the price of
the friction bias above: on the dma bench, the default 0.15 N m sweep held that way gives J
10 % low, phi_3'(0) 14 % high and damping 4 to 5 times too high (0.5 N m: J 1.5 % high,
damping still 2 to 15 times too high), where the bias speed gives 0.01 %, 0.1 % and 4 %.

The :class:`JointLoop` controller implements the per-tick ``Controller`` interface of
``flexsym.bench.controllers`` (reset(), step(k, t, theta_c_meas) -> torque): feedforward plus a PI loop on
the joint speed estimated from encoder differences, plus an optional joint position term.

On a real arm: ``flexsym experiment sweep --torque-only`` writes the feedforward ``t,tau``
(sweep + the torque that holds the bias speed against the base arm's friction, + J times the
reference acceleration). Played open loop, the viscous friction alone holds the mean speed at
(tau_bias - Fs)/Fv; a real controller that closes the velocity loop of :class:`JointLoop` around
it is better. The friction ladder exported with ``--torque-only`` is a staircase of constant
torques instead (an open-loop ladder whose steady speeds the same regression reads).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flexsym.bench.controllers import friction_compensation
from flexsym.bench.plant import Bench, Run, simulate
from flexsym.errors import InputError
from flexsym.model.arm import Arm


@dataclass(frozen=True)
class Profile:
    """What an experiment asks of the joint, sampled at the control rate (k = 0 .. len(t) - 1)."""

    t: np.ndarray  #: s
    tau_ff: np.ndarray  #: torque feedforward, N m
    v_ref: np.ndarray  #: joint speed reference, rad/s
    theta_ref: np.ndarray  #: joint angle reference (integral of v_ref), rad
    description: str  #: one line for the record's metadata
    design: dict  #: the design's parameters (for the record's metadata)


def _smoothstep(s: np.ndarray) -> np.ndarray:
    """0 -> 1 on s in [0, 1] with zero slope at both ends (raised cosine)."""
    s = np.clip(s, 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * s)


def _positive(name: str, value: float) -> float:
    if not math.isfinite(value) or value <= 0:
        raise InputError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


def _ramp_time(dv: float, arm: Arm, shortest: float) -> float:
    """Duration of a raised-cosine speed step dv that needs at most half the actuator for J dv/dt, s.

    The raised cosine peaks at pi/2 dv/T; the other half of torque_max is left for friction and the loop.
    """
    limit = arm.actuator.torque_max
    return max(shortest, math.pi * abs(dv) * arm.J / limit) if math.isfinite(limit) else shortest


def _profile(t: np.ndarray, v_ref: np.ndarray, tau_ff: np.ndarray, dt: float, description: str,
             design: dict) -> Profile:
    theta_ref = np.concatenate([[0.0], np.cumsum(v_ref[:-1]) * dt])
    return Profile(t, tau_ff, v_ref, theta_ref, description, design)


@dataclass(frozen=True)
class SweepDesign:
    """Constant-amplitude linear sweep tau_s = A sin(2 pi (f0 t + (f1 - f0) t^2 / (2 D))) (Sect. 4)."""

    f0: float = 1.0  #: start frequency, Hz
    f1: float = 120.0  #: stop frequency, Hz
    duration: float = 30.0  #: D, s (the sweep itself; lead-in and run-out come on top)
    amplitude: float = 0.15  #: A, N m
    bias_speed: float = 5.0  #: mean joint speed under the sweep, rad/s; 0 = hold the arm with a weak PD
    lead_in: float = 2.0  #: s to reach the bias speed (half ramp, half settling) before the sweep
    run_out: float = 1.5  #: s after the sweep (half ramp back to rest, half at rest)
    fade_cycles: float = 5.0  #: raised-cosine fade-out over this many periods of f1 (no torque step at the end)

    def __post_init__(self) -> None:
        for name in ("f0", "f1", "duration", "amplitude", "lead_in", "run_out", "fade_cycles"):
            _positive(name, getattr(self, name))
        if not math.isfinite(self.bias_speed) or self.bias_speed < 0:
            raise InputError(f"bias_speed must be a finite number >= 0 rad/s, got {self.bias_speed!r}")
        if self.f1 <= self.f0:
            raise InputError(f"f1 ({self.f1:g} Hz) must be above f0 ({self.f0:g} Hz)")
        if self.fade_cycles / self.f1 >= 0.5 * self.duration:
            raise InputError(f"duration {self.duration:g} s is too short for a sweep to {self.f1:g} Hz")

    def sweep(self, t: np.ndarray) -> np.ndarray:
        """The sweep torque at sweep time t (0 at the start of the sweep), zero outside [0, D], N m.

        It starts at zero phase (no torque step) without a fade-in: at the usual rate of a few
        Hz/s, any fade-in would spend the low end of the band; it fades out over a few periods of f1.
        """
        t = np.asarray(t, dtype=float)
        D = self.duration
        phase = 2 * np.pi * (self.f0 * t + (self.f1 - self.f0) * t**2 / (2 * D))
        fade = _smoothstep((D - t) * self.f1 / self.fade_cycles)
        return np.where((t >= 0) & (t <= D), self.amplitude * fade * np.sin(phase), 0.0)

    def profile(self, arm: Arm) -> Profile:
        """Feedforward and references at the arm's sample rate: ramp to the bias speed, sweep, ramp down.

        The feedforward adds J dv_ref/dt and the base arm's friction at v_ref (eq. 13 on the speed
        reference), so the loop only corrects what the base arm got wrong.
        """
        dt = 1.0 / arm.sensors.sample_rate_hz
        up_time = _ramp_time(self.bias_speed, arm, 0.5 * self.lead_in)
        down_time = _ramp_time(self.bias_speed, arm, 0.5 * self.run_out)
        start = up_time + 0.5 * self.lead_in if self.bias_speed > 0 else 0.5
        stop = start + self.duration
        total = stop + (down_time + 0.5 * self.run_out if self.bias_speed > 0 else 0.5)
        t = np.arange(round(total / dt)) * dt
        up = _smoothstep(t / up_time)
        down = 1.0 - _smoothstep((t - stop) / down_time)
        v_ref = self.bias_speed * up * down
        acc = np.gradient(v_ref, dt)
        tau_ff = self.sweep(t - start) + arm.J * acc + friction_compensation(v_ref, arm.friction)
        design = {"kind": "sweep", "f0": self.f0, "f1": self.f1, "duration": self.duration,
                  "amplitude": self.amplitude, "bias_speed": self.bias_speed, "start": start}
        text = (f"linear sweep {self.f0:g}-{self.f1:g} Hz in {self.duration:g} s, {self.amplitude:g} N m, "
                + (f"on a mean joint speed of {self.bias_speed:g} rad/s" if self.bias_speed > 0
                   else "arm held by a weak joint PD"))
        return _profile(t, v_ref, tau_ff, dt, text, design)


@dataclass(frozen=True)
class FrictionLadder:
    """Constant-speed runs at each speed in both directions, for tau_ss = Fs sgn(v) + Fv v (Sect. 4)."""

    speeds: tuple[float, ...] = (0.5, 1.0, 2.0, 3.0, 4.0, 6.0)  #: rad/s, each run in both directions
    dwell: float = 3.0  #: s at each speed (the loop settles in about 1 s, the rest is a steady run)
    ramp: float = 0.5  #: s between two speeds (raised cosine; longer where J dv/dt would need > torque_max / 2)

    def __post_init__(self) -> None:
        if len(self.speeds) < 3:
            raise InputError(f"speeds: the regression needs at least 3 speeds per direction, got {len(self.speeds)}")
        for v in self.speeds:
            _positive("speeds", v)
        _positive("dwell", self.dwell)
        _positive("ramp", self.ramp)

    def levels(self) -> np.ndarray:
        """The speed sequence: up through the positive speeds, then the negative ones, rad/s."""
        v = np.sort(np.asarray(self.speeds, dtype=float))
        return np.concatenate([v, -v])

    def profile(self, arm: Arm) -> Profile:
        """Speed staircase with smooth steps, starting and ending at rest.

        Feedforward J dv_ref/dt plus the base arm's friction at v_ref (it shortens the settling;
        the measurement is the whole torque once the speed is steady, whatever the feedforward).
        """
        dt = 1.0 / arm.sensors.sample_rate_hz
        levels = np.concatenate([[0.0], self.levels(), [0.0]])
        ramps = [_ramp_time(b - a, arm, self.ramp) for a, b in zip(levels, levels[1:], strict=False)]
        starts = np.concatenate([[0.0], np.cumsum(np.array(ramps) + self.dwell)])
        t = np.arange(round(starts[-1] / dt)) * dt
        v_ref = np.zeros_like(t)
        for a, b, t0, ramp in zip(levels, levels[1:], starts, ramps, strict=False):
            v_ref += (b - a) * _smoothstep((t - t0) / ramp) * (t >= t0)
        tau_ff = arm.J * np.gradient(v_ref, dt) + friction_compensation(v_ref, arm.friction)
        design = {"kind": "friction", "speeds": list(self.speeds), "dwell": self.dwell, "ramp": self.ramp}
        text = (f"constant-speed runs at +-{', '.join(f'{v:g}' for v in sorted(self.speeds))} rad/s, "
                f"{self.dwell:g} s each")
        return _profile(t, v_ref, tau_ff, dt, text, design)

    def torque_ladder(self, arm: Arm) -> Profile:
        """Open-loop version for a bench without a velocity loop: the torque that holds each speed on `arm`.

        Each level is held 5 mechanical time constants J/Fv (the viscous friction settles the
        speed), so the same plateau detection and regression apply.
        """
        if arm.friction.Fv <= 0:
            raise InputError("torque_only: an open-loop torque ladder needs Fv > 0 in the arm's [friction]")
        dt = 1.0 / arm.sensors.sample_rate_hz
        hold = max(self.dwell, 5 * arm.J / arm.friction.Fv)
        levels = np.concatenate([[0.0], friction_compensation(self.levels(), arm.friction), [0.0]])
        step = self.ramp + hold
        t = np.arange(round((len(levels) - 1) * step / dt)) * dt
        tau = np.zeros_like(t)
        for i, (a, b) in enumerate(zip(levels, levels[1:], strict=False)):
            tau += (b - a) * _smoothstep((t - i * step) / self.ramp) * (t >= i * step)
        design = {"kind": "friction-torque", "speeds": list(self.speeds), "hold": hold, "ramp": self.ramp}
        return _profile(t, np.zeros_like(t), tau, dt, "open-loop torque ladder", design)


@dataclass(frozen=True)
class LoopGains:
    """Gains of :class:`JointLoop`."""

    kv: float  #: speed gain, N m s/rad
    ki: float  #: integral gain on the speed error, N m/rad
    kp: float = 0.0  #: joint angle gain, N m/rad (the weak PD that holds a sweep without bias speed)
    velocity_cutoff_hz: float = 2.0  #: first-order low-pass on the encoder differences, Hz


SWEEP_GAINS = LoopGains(kv=0.05, ki=0.01, velocity_cutoff_hz=2.0)
"""Weak: crossover kv/J ~ 0.1 Hz on dma, below the sweep's f0, so the loop hardly answers the sweep
and feeds little encoder noise back into tau (noise fed back would bias H1)."""

HOLD_GAINS = LoopGains(kv=0.02, ki=0.0, kp=0.12, velocity_cutoff_hz=5.0)
"""Weak joint PD for a sweep without bias speed: sqrt(kp/J) ~ 0.2 Hz on dma, below f0."""

LADDER_GAINS = LoopGains(kv=0.5, ki=1.0, velocity_cutoff_hz=10.0)
"""Crossover kv/J ~ 1 Hz on dma, PI zero at 2 rad/s: settles a speed step in about 1 s."""


class JointLoop:
    """tau = tau_ff + kp (theta_ref - theta_c) + kv (v_ref - v) + ki int (v_ref - v) dt, per tick.

    v is the encoder difference (theta_c[k] - theta_c[k-1]) / dt through a first-order low-pass:
    one count per tick is 1.6 rad/s on dma, so raw differences are useless for a loop. The angle
    reference is taken relative to the first measurement. The integrator is clamped to
    +-torque_max (no wind-up under saturation). Implements the ``Controller`` interface.
    """

    def __init__(self, profile: Profile, gains: LoopGains, sample_rate_hz: float, torque_max: float):
        self.profile, self.gains = profile, gains
        self.dt = 1.0 / sample_rate_hz
        self.alpha = 1.0 - math.exp(-2 * math.pi * gains.velocity_cutoff_hz * self.dt)
        self.limit = torque_max if math.isfinite(torque_max) else 1e9
        # plain lists: a per-tick loop indexes Python floats much faster than numpy scalars
        self._ff = profile.tau_ff.tolist()
        self._v = profile.v_ref.tolist()
        self._th = profile.theta_ref.tolist()
        self.reset()

    def reset(self) -> None:
        self._prev: float | None = None
        self._theta0 = 0.0
        self._vel = 0.0
        self._int = 0.0

    def step(self, k: int, t: float, theta_c_meas: float) -> float:
        g = self.gains
        if self._prev is None:
            self._prev, self._theta0 = theta_c_meas, theta_c_meas
        raw = (theta_c_meas - self._prev) / self.dt
        self._prev = theta_c_meas
        self._vel += self.alpha * (raw - self._vel)
        k = min(k, len(self._ff) - 1)
        err = self._v[k] - self._vel
        self._int = min(max(self._int + g.ki * err * self.dt, -self.limit), self.limit)
        return self._ff[k] + g.kp * (self._th[k] + self._theta0 - theta_c_meas) + g.kv * err + self._int

    def describe(self) -> dict:
        g = self.gains
        return {"controller": "joint loop: feedforward + speed PI (+ angle P)", "kv": g.kv, "ki": g.ki, "kp": g.kp,
                "feedback": bool(g.kv or g.ki or g.kp), "friction_compensation": bool(np.any(self.profile.v_ref)),
                "velocity_filter": f"first-order low-pass {g.velocity_cutoff_hz:g} Hz on encoder differences",
                "experiment": self.profile.design}


def run_profile(bench: Bench, profile: Profile, gains: LoopGains, seed: int = 0) -> Run:
    """Play a profile through :class:`JointLoop` on the simulated bench (`flexsym.bench.plant`)."""
    loop = JointLoop(profile, gains, bench.sample_rate_hz, bench.saturation)
    return simulate(bench, loop, len(profile.t) / bench.sample_rate_hz, seed=seed)


def sweep_gains(design: SweepDesign) -> LoopGains:
    """The loop a sweep runs under: the weak speed PI on the bias speed, or the weak PD hold."""
    return SWEEP_GAINS if design.bias_speed > 0 else HOLD_GAINS
