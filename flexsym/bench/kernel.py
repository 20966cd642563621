"""The bench's 4 kHz tick, once: the plant's exact steps with stick-slip, the controller's arithmetic, the effects
as data, the sensors' reading, and the compiled loop that runs them for one variant or for many side by side.

Every consumer of the tick takes it from here: single runs (`flexsym.bench.plant.simulate`), batched runs and the
robustness maps (`flexsym.bench.batch`), the diagnosis' linear tick matrices (`flexsym.studies.diagnose.predict`:
`TickSteps.tick` and `TickSteps.stuck_tick`) and the OCP's sampled loop (`BenchLoop`, what
`flexsym.planning.ocp.SampledLoop` asks for: the plant's `TickSteps.tick` and the controller's `velocity_filter` and
PD law as a linear map). tests/test_kernel.py holds each to the kernel's runs at 1e-10.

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
below 4 rad/s); events that come and go within one 64th of a tick are not seen.

The tick, in order (`_ticks`): the encoder reading of theta_c(t_k) (`reading`); the controller: for a tracking
law or an open loop its references on the tick grid and the PD of `flexsym.bench.controllers.LawController`
(`filtered_velocity`, `pd_torque`), for any other controller the torque it returned (computed in Python before
the tick); the bench's saturation; a computation delay (the torque computed at the previous tick); the command
stages (`command_stage`: torque gain, input delay, saturation, dead zone, the discovered torque terms); the
external hub torques (`hub_torque`: gravity, the discovered motion terms); the friction levels (`friction_levels`)
and the plant's step. Effects are arrays the loop reads; an effect of the user's whose builder is a Python
function (outside the catalogue) is evaluated in Python between ticks, the run then stepped one tick at a time.

Speed: one tick without an event is one product of an (N+3) x (N+4) matrix with the state row (N = 2 n + 2 = 18
for 8 modes) plus float arithmetic, compiled by numba; the outputs, noise and the record are computed from the
stored states afterwards, vectorised (`flexsym.bench.plant`).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from typing import Protocol

import numpy as np

from flexsym.model.modal import ModalModel, zoh

EVENT_LEVELS = 20  #: events are located on the grid dt / 2^EVENT_LEVELS
SCAN_LEVELS = 6  #: a tick with a possible event is scanned in dt / 2^SCAN_LEVELS sub-steps
MAX_EVENTS_PER_TICK = 10_000
BLOCK = 64  #: ticks whose states are gathered before they are handed on

# ---------------------------------------------------------------------------------------------
# The plant's two friction modes and their exact steps


@dataclass(frozen=True)
class HubDynamics:
    """The modal model in the joint's two friction modes (module docstring).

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


class TickSteps:
    """Exact ZOH steps of the plant in its two friction modes (module docstring), for a whole tick and for the
    dyadic sub-steps dt / 2^j that locate events.

    A state row is [x (N), theta_c, e, e', input] (length N + 4); one fast step (`slide`, `stuck`) maps a row to
    the first N + 3 entries of the next. Sliding: input = the constant hub torque w = tau + tau_ext - s Fc, event
    value e = v, e' = the state part Cv A_v x of the hub acceleration (which is e' + b w). Stuck: input = the held
    theta_c, e = g x (the friction load minus the applied torques), e' its rate g A_s x.
    """

    def __init__(self, model: ModalModel, dt: float, fv: float):
        n, N = model.n, 2 * model.n + 2
        self.model, self.n, self.N, self.dt, self.fv = model, n, N, dt, fv
        self.B = model.B
        h = self.hub = hub_dynamics(model, fv)
        self.b, self.Cc, self.Cv, self.g, self.P = h.b, h.Cc, h.Cv, h.g, h.P
        self.dphi0 = model.modes.dphi0
        self.acc = h.Cv @ h.Av  # sliding: hub acceleration = acc x + b w
        self.gdot = self.g @ h.As  # stuck: rate of the load
        self.units = 1 << EVENT_LEVELS

    @cached_property
    def tick(self) -> tuple[np.ndarray, np.ndarray]:
        """(Phi, Gam) of one sliding tick: x+ = Phi x + Gam w."""
        return zoh(self.hub.Av, self.B, self.dt)

    @cached_property
    def stuck_tick(self) -> np.ndarray:
        """Phis of one stuck tick, the re-set of theta, theta' included: x+ = Phis x + e0 theta_hold."""
        return self.P @ zoh(self.hub.As, self.B, self.dt)[0]

    def _sub_steps(self, j: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        h = self.dt * (1 << j) / self.units
        return (*zoh(self.hub.Av, self.B, h), zoh(self.hub.As, self.B, h)[0])

    @cached_property
    def sub_steps(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Phi_j, Gam_j, Stuck_j) stacked over j = 0 .. EVENT_LEVELS - SCAN_LEVELS: the exact steps of dt / 2^(
        EVENT_LEVELS - j), those an event scan and its binary lifting take (Stuck_j before the re-set P)."""
        steps = [self._sub_steps(j) for j in range(EVENT_LEVELS - SCAN_LEVELS + 1)]
        return tuple(np.array([s[i] for s in steps]) for i in range(3))

    def _fast(self, Phi: np.ndarray, Gam: np.ndarray, *rows: np.ndarray) -> np.ndarray:
        N = self.N
        M = np.zeros((N + 3, N + 4))
        M[:N, :N], M[:N, N + 3] = Phi, Gam
        for i, row in enumerate((self.Cc, *rows)):
            M[N + i, :N], M[N + i, N + 3] = row @ Phi, row @ Gam
        return M

    @cached_property
    def slide(self) -> np.ndarray:
        return self._fast(*self.tick, self.Cv, self.acc)

    @cached_property
    def stuck(self) -> np.ndarray:
        N = self.N
        e0 = np.zeros(N)
        e0[0] = 1.0
        M = self._fast(self.stuck_tick, e0, self.g, self.gdot)
        M[N, :N] = 0.0  # theta_c = the held value, bit for bit
        M[N, N + 3] = 1.0
        return M

    def partial(self, f: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Phi, Gam, Stuck) of a step of f dt (0 < f < 1) from a tick's start, Stuck with the re-set P."""
        Phi, Gam = zoh(self.hub.Av, self.B, f * self.dt)
        return Phi, Gam, self.P @ zoh(self.hub.As, self.B, f * self.dt)[0]

    def values(self, x: np.ndarray, mode: int) -> tuple[float, float]:
        """(e, e') of a state in a mode (class docstring)."""
        if mode == 0:
            return float(self.g @ x), float(self.gdot @ x)
        return float(self.Cv @ x), float(self.acc @ x)

    def hold(self, x: np.ndarray, theta_hold: float) -> np.ndarray:
        """x with theta, theta' re-set from the modes: theta_c = theta_hold, v = 0."""
        x = self.P @ x
        x[0] += theta_hold
        return x


# ---------------------------------------------------------------------------------------------
# The tick's arithmetic: plain functions numba compiles into the loop (`compiled_ticks` registers them) and Python
# calls as they are


def reading(q: float, theta: float) -> float:
    """The encoder's reading of theta (rad) with step q (rounding to the nearest count; q = 0: ideal)."""
    return q * np.floor(theta / q + 0.5) if q > 0.0 else theta


def velocity_filter(cutoff_hz: float, rate_hz: float) -> float:
    """a of the controller's velocity estimate v_k = a v_(k-1) + (1 - a) (theta_k - theta_(k-1)) f_s."""
    return math.exp(-2 * math.pi * cutoff_hz / rate_hz)


def filtered_velocity(a: float, v: float, meas: float, prev: float, rate_hz: float, first: bool) -> float:
    """The controller's velocity estimate after reading meas (prev the last reading; the first difference is 0)."""
    raw = 0.0 if first else (meas - prev) * rate_hz
    return a * v + (1.0 - a) * raw


def pd_torque(ff: float, e: float, ref_v: float, v: float, kp: float, kd: float, limit: float) -> float:
    """The tracking law's torque ff + kp e + kd (ref_v - v), clipped to +-limit (a NaN stays one)."""
    u = ff + kp * e + kd * (ref_v - v)
    if u == u:
        u = min(max(u, -limit), limit)
    return u


STAGE_FIR, STAGE_CLIP, STAGE_DEAD_ZONE = 0, 1, 2  #: kinds of command stage


def command_stage(kind: int, level: float, taps: np.ndarray, past: np.ndarray, u: float) -> float:
    """One command stage on the torque u: FIR sum_j taps[j] u[k - j] (past holds u[k - j], shifted here), a clip
    to +-level, or a dead zone sgn(u) max(|u| - level, 0)."""
    if kind == STAGE_CLIP:
        return min(max(u, -level), level)
    if kind == STAGE_DEAD_ZONE:
        if u > level:
            return u - level
        if u < -level:
            return u + level
        return 0.0
    for j in range(len(past) - 1, 0, -1):
        past[j] = past[j - 1]
    past[0] = u
    out = 0.0
    for j in range(len(taps)):
        if taps[j] != 0.0:
            out += taps[j] * past[j]
    return out


TERM_SIN, TERM_COS, TERM_SGN, TERM_SPEED, TERM_SPEED2, TERM_STRIBECK, TERM_ACCELERATION, TERM_SGN_SIN, TERM_SGN_COS = (
    range(9))


def hub_torque(terms: np.ndarray, state: np.ndarray, theta: float, h: float) -> float:
    """Extra hub torque sum_i c_i f_i of rows (family, p, phase, c) at joint angle theta: sin(p theta + phase),
    cos(p theta), sgn(theta'), theta', |theta'| theta', exp(-(theta'/p)^2) sgn(theta'), theta'', sgn(theta')
    sin(p theta), sgn(theta') cos(p theta) (friction along the turn). The speed and
    acceleration are backward differences over h s between calls (zero on the first: state = [calls, theta,
    speed], updated here)."""
    v = a = 0.0
    if state[0] > 0.0:
        v = (theta - state[1]) / h
        a = (v - state[2]) / h
    state[0], state[1], state[2] = 1.0, theta, v
    s = 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)
    out = 0.0
    for i in range(terms.shape[0]):
        family, p, phase, c = int(terms[i, 0]), terms[i, 1], terms[i, 2], terms[i, 3]
        if family == TERM_SIN:
            f = math.sin(p * theta + phase)
        elif family == TERM_COS:
            f = math.cos(p * theta)
        elif family == TERM_SGN:
            f = s
        elif family == TERM_SPEED:
            f = v
        elif family == TERM_SPEED2:
            f = abs(v) * v
        elif family == TERM_STRIBECK:
            f = math.exp(-((v / p) ** 2)) * s
        elif family == TERM_SGN_SIN:
            f = s * math.sin(p * theta)
        elif family == TERM_SGN_COS:
            f = s * math.cos(p * theta)
        else:
            f = a
        out += c * f
    return out


def friction_levels(Fs: float, ratio: float, stribeck_velocity: float, harmonics: np.ndarray, theta, v,
                    with_speed: bool):
    """(sliding level, static level) of the joint friction at angle theta (and speed v if with_speed): Fs times
    prod (1 + a cos(k theta - phase)) over the rows (a, k, phase) of harmonics, the static level ratio times it;
    with a Stribeck velocity the sliding level is Fc (1 + (ratio - 1) exp(-(v/v_s)^2)). Scalars or arrays."""
    level = Fs
    for i in range(harmonics.shape[0]):
        level = level * (1.0 + harmonics[i, 0] * np.cos(harmonics[i, 1] * theta - harmonics[i, 2]))
    sliding = level
    if with_speed and stribeck_velocity > 0.0 and ratio != 1.0:
        sliding = level * (1.0 + (ratio - 1.0) * np.exp(-((v / stribeck_velocity) ** 2)))
    return sliding, level * ratio


# ---------------------------------------------------------------------------------------------
# The compiled loop over ticks and variants

# columns of each variant's constants `par`: encoder step, the velocity filter's a, 1 - a and rate, the deadband,
# the PD gains, the law's clip, the bench's saturation, the Coulomb and static levels (constant friction), the hub's
# b, the reference at rest; how the controller is given (CONTROL_*), the computation delay (ticks, 0 or 1), whether
# the friction levels vary (position, speed), the friction law's Fs, static ratio and Stribeck velocity, the step of
# the hub torques' differences, whether the joint has friction at all
(_Q, _A, _ONE_MINUS_A, _FS, _DEADBAND, _KP, _KD, _LAW_MAX, _TMAX, _FC, _FST, _B_HUB, _REST_REF, _CONTROL, _DELAY,
 _VARYING, _FR_FS, _FR_RATIO, _FR_VS, _H, _HAS_FR) = range(21)
NPAR = 21
CONTROL_TABLE, CONTROL_GIVEN, CONTROL_ACTUATED = 0, 1, 2  #: references in the loop; torque of a Python controller
#: given before the tick; command and recorded torque given (a Python command stage)
# columns of `given`: the Python controller's torque, the recorded command, the torque at the arm, the Python hub
# torques
_G_U, _G_TAU, _G_MOTOR, _G_EXT = range(4)


def _ticks(k: int, stop: int, n_ref: int, ref: np.ndarray, index: np.ndarray, ref_end: np.ndarray,
           par: np.ndarray, si: np.ndarray, fast: np.ndarray, phi: np.ndarray, gam: np.ndarray,
           stk: np.ndarray, P: np.ndarray, vec: np.ndarray, units: int, scan: int, max_events: int, dt2: float,
           harm: np.ndarray, n_harm: np.ndarray, cmd_kind: np.ndarray, cmd_level: np.ndarray, cmd_taps: np.ndarray,
           cmd_past: np.ndarray, n_cmd: np.ndarray, terms: np.ndarray, n_terms: np.ndarray, term_state: np.ndarray,
           given: np.ndarray, computed: np.ndarray,
           W: np.ndarray, sg: np.ndarray, hold: np.ndarray, filt: np.ndarray, events: np.ndarray, block: np.ndarray,
           b_mode: np.ndarray, b_w: np.ndarray, b_tau: np.ndarray, b_motor: np.ndarray) -> tuple[int, int, int]:
    """Ticks k .. stop - 1 (module docstring), compiled by numba (`compiled_ticks`). Per variant i, on the arrays
    of its steps si[i]: the encoder reading, the controller, the saturation, the computation delay, the command
    stages, the hub torques, the friction levels, the breakaway at the tick start, the tick matrix of the mode
    (fast[si, 0] sliding, fast[si, 1] stuck, transposed) applied to the row W[i] into block[k % BLOCK, i], and the
    test for a tick that may hold an event; a tick that may is stepped again in sub-steps of `scan` units with
    binary lifting on the unit grid, each sub-step of 2^j units the exact step phi[si, j], gam[si, j] (sliding) or
    stk[si, j] then P[si] (stuck); vec[si] holds the rows g, g', Cv, acc, Cc and dphi0(0).

    Returns (stop, 0, -1); (k, 1, i) when controller i returned a torque that is not finite (in b_tau); (k, 2, i)
    when a tick of variant i has more than max_events friction events; (k, 3, i) when the state of variant i is not
    finite."""
    B, N = W.shape[0], W.shape[1] - 4
    n = (N - 2) // 2
    x, y, x_lo, x_hi, t1 = np.empty(N), np.empty(N), np.empty(N), np.empty(N), np.empty(N)

    def dot(a: np.ndarray, z: np.ndarray) -> float:
        acc = 0.0
        for c in range(len(a)):
            acc += a[c] * z[c]
        return acc

    def copy(dst: np.ndarray, src: np.ndarray) -> None:
        """The first entries of dst = src, as many as the shorter has (a loop: a slice assignment of a row of W was
        lost in the compiled loop of numba 0.68)."""
        for c in range(min(len(dst), len(src))):
            dst[c] = src[c]

    def matvec(A: np.ndarray, z: np.ndarray, out: np.ndarray) -> None:
        for m in range(A.shape[0]):
            out[m] = dot(A[m], z)

    def sub(st: int, j: int, mode: int, w: float, theta_hold: float, z: np.ndarray, out: np.ndarray) -> None:
        """out = the state one sub-step of 2^j units after z."""
        if mode == 0:
            matvec(stk[st, j], z, t1)
            matvec(P[st], t1, out)
            out[0] += theta_hold
        else:
            matvec(phi[st, j], z, out)
            for m in range(N):
                out[m] += gam[st, j, m] * w

    def crossed(st: int, mode: int, u: float, fst: float, z: np.ndarray) -> bool:
        if mode == 0:
            return abs(u + dot(vec[st, 0], z)) > fst
        return mode * dot(vec[st, 2], z) <= 0.0

    def top_bit(h: int) -> int:
        j = 0
        while h >> (j + 1):
            j += 1
        return j

    def tick_with_events(st: int, mode: int, theta_hold: float, u: float, fc: float, fst: float
                         ) -> tuple[int, float, int]:
        """One tick with events from the state x (left in x): (end mode, held theta_c, events; -1 events when
        there were too many). The tick is scanned in 2^SCAN_LEVELS sub-steps (an event that comes and goes within
        one of them changes the event function by less than 1e-4 of its amplitude for modes up to 600 Hz), and
        the first sub-step where the event function crosses is refined by binary lifting on the unit grid."""
        left, count = units, 0
        while left:
            load = u + dot(vec[st, 0], x)
            if mode == 0 and abs(load) > fst:
                mode = 1 if load > 0 else -1  # breakaway, in the direction of the load
            w = u - mode * fc
            pos, h, hit = 0, 0, False
            while pos < left:  # a sub-step of at most `scan` units is one exact step per set bit
                h = min(scan, left - pos)
                copy(y, x)
                for j in range(top_bit(h), -1, -1):
                    if h >> j & 1:
                        sub(st, j, mode, w, theta_hold, y, x_hi)
                        copy(y, x_hi)
                if crossed(st, mode, u, fst, y):
                    hit = True
                    break
                pos += h
                copy(x, y)
            if not hit:
                return mode, theta_hold, count
            lo, hi = 0, h  # binary lifting: crossed(x_lo) false, crossed(x_hi) true
            copy(x_lo, x)
            copy(x_hi, y)
            for j in range(top_bit(h), -1, -1):
                mid = lo + (1 << j)
                if mid >= hi:
                    continue
                sub(st, j, mode, w, theta_hold, x_lo, y)
                if crossed(st, mode, u, fst, y):
                    hi = mid
                    copy(x_hi, y)
                else:
                    lo = mid
                    copy(x_lo, y)
            copy(x, x_hi)
            left -= pos + hi
            count += 1
            if count > max_events:
                return mode, theta_hold, -1
            if mode != 0:  # the joint velocity reached zero: stick, or slide the other way
                x[n + 1] = -dot(vec[st, 5, :n], x[n + 2 :])
                load = u + dot(vec[st, 0], x)
                if abs(load) <= fst:
                    mode, theta_hold = 0, dot(vec[st, 4], x)
                    matvec(P[st], x, t1)  # the hold: theta, theta' re-set from the modes
                    copy(x, t1)
                    x[0] += theta_hold
                else:
                    mode = 1 if load > 0 else -1
        return mode, theta_hold, count

    while k < stop:
        r = k % block.shape[0]
        for i in range(B):
            p, row, nxt, st = par[i], W[i], block[r, i], si[i]
            theta_c = row[N]
            if not math.isfinite(theta_c):  # the plant blew up (an unstable loop, a diverging replay)
                return k, 3, i
            control = int(p[_CONTROL])
            if control == CONTROL_ACTUATED:
                u, motor = given[i, _G_TAU], given[i, _G_MOTOR]
                b_tau[r, i] = u
            else:
                if control == CONTROL_GIVEN:
                    u = given[i, _G_U]
                else:
                    meas = reading(p[_Q], theta_c)
                    v = filtered_velocity(p[_A], filt[i, 1], meas, filt[i, 0], p[_FS], k == 0)
                    filt[i, 0], filt[i, 1] = meas, v
                    if k < n_ref:
                        j = index[i]
                        f, e, ref_v, at_rest = ref[k, 0, j], ref[k, 1, j] - meas, ref[k, 2, j], k >= ref_end[i]
                    else:
                        f, e, ref_v, at_rest = 0.0, p[_REST_REF] - meas, 0.0, True
                    if at_rest and -p[_DEADBAND] <= e <= p[_DEADBAND]:
                        e = 0.0
                    u = pd_torque(f, e, ref_v, v, p[_KP], p[_KD], p[_LAW_MAX])
                b_tau[r, i] = u
                if not math.isfinite(u):
                    return k, 1, i
                u = min(max(u, -p[_TMAX]), p[_TMAX])
                if p[_DELAY] > 0.0:
                    u, computed[i] = computed[i], u
                b_tau[r, i] = u
                motor = u
                for c in range(n_cmd[i]):
                    motor = command_stage(cmd_kind[i, c], cmd_level[i, c], cmd_taps[i, c], cmd_past[i, c], motor)
            b_motor[r, i] = motor
            u = motor
            if n_terms[i] > 0:
                u += hub_torque(terms[i, : n_terms[i]], term_state[i], theta_c, p[_H])
            u += given[i, _G_EXT]
            s, ev, dev = sg[i], row[N + 1], row[N + 2]
            if p[_VARYING] > 0.0:  # held over the tick; while sliding ev is the joint speed at its start
                fc, fst = friction_levels(p[_FR_FS], p[_FR_RATIO], p[_FR_VS], harm[i, : n_harm[i]], theta_c,
                                          ev if s != 0.0 else 0.0, True)
            else:
                fc, fst = p[_FC], p[_FST]
            has_fr = p[_HAS_FR] > 0.0
            load0 = u + ev
            if has_fr and s == 0.0 and abs(load0) > fst:  # breakaway at the tick start, in the load's direction
                s = 1.0 if load0 > 0 else -1.0
                ev = 0.0
                dev = dot(vec[st, 3], row[:N])
            w = u - s * fc
            row[N + 3] = hold[i] if s == 0.0 else w
            M = fast[st, 1] if s == 0.0 else fast[st, 0]
            xc = row[N + 3]  # the input; the columns of theta_c, e and e' (N .. N + 2) are zero
            for m in range(N + 3):
                nxt[m] = M[N + 3, m] * xc
            for c in range(N):
                xc = row[c]
                for m in range(N + 3):
                    nxt[m] += M[c, m] * xc
            b_w[r, i] = 0.0 if s == 0.0 else w
            e1, d1 = nxt[N + 1], nxt[N + 2]
            # does the tick hold an event? v crossed zero or came within reach of it; the load left or neared the
            # static band
            if not has_fr:
                event = False
            elif s == 0.0:
                load1 = u + e1
                event = abs(load1) > fst or (dev * d1 < 0 and fst - max(abs(load0), abs(load1))
                                             < dt2 * max(abs(dev), abs(d1)))
            else:
                bw = p[_B_HUB] * w
                sv1, a0, a1 = s * e1, s * (dev + bw), s * (d1 + bw)
                event = sv1 <= 0.0 or (a0 < 0.0 < a1 and min(s * ev, sv1) < dt2 * max(-a0, a1))
            if event:
                copy(x, row)
                mode, hold[i], count = tick_with_events(st, int(s), hold[i], u, fc, fst)
                if count < 0:
                    return k, 2, i
                events[i] += count
                s = float(mode)
                copy(nxt, x)
                if mode == 0:
                    nxt[N], nxt[N + 1], nxt[N + 2] = hold[i], dot(vec[st, 0], x), dot(vec[st, 1], x)
                else:
                    nxt[N], nxt[N + 1], nxt[N + 2] = dot(vec[st, 4], x), dot(vec[st, 2], x), dot(vec[st, 3], x)
                b_w[r, i] = u - s * fc
            sg[i] = s
            copy(row, nxt)
            b_mode[r, i] = int(s)
        k += 1
    return k, 0, -1


def _command_run(kind: int, level: float, taps: np.ndarray, u: np.ndarray) -> np.ndarray:
    past = np.zeros(max(len(taps), 1))
    out = np.empty_like(u)
    for k in range(len(u)):
        out[k] = command_stage(kind, level, taps, past, u[k])
    return out


@functools.cache
def _compiled_command_run() -> Callable[..., np.ndarray]:
    import numba
    from numba.extending import register_jitable

    register_jitable(command_stage)
    return numba.njit(cache=True)(_command_run)


def command_run(kind: int, level: float, taps: np.ndarray, u: np.ndarray) -> np.ndarray:
    """`command_stage` over a whole sequence of torques u from rest (no past commands), compiled: what the
    diagnosis' predictor passes a record's torque through (a Python call per sample cost most of a diagnosis)."""
    return _compiled_command_run()(int(kind), float(level), np.ascontiguousarray(taps, dtype=float),
                                   np.ascontiguousarray(u, dtype=float))


@functools.cache
def compiled_ticks() -> Callable[..., tuple[int, int, int]]:
    """`_ticks` compiled by numba for the array types `run` passes, once a process: numba's cache keeps the
    machine code on disk, so only the first process pays for the compilation (seconds; a later one loads it;
    `benchmarks/robustness_speed.py` measures both). `flexsym.studies.robustness` calls it before Dask forks its
    workers, which inherit it."""
    import numba
    from numba.extending import register_jitable

    for f in (reading, filtered_velocity, pd_torque, command_stage, hub_torque, friction_levels):
        register_jitable(f)  # callable from the compiled loop; the function itself is unchanged
    f8, i8 = numba.float64, numba.int64
    f1, f2, f3, f4 = f8[::1], f8[:, ::1], f8[:, :, ::1], f8[:, :, :, ::1]
    i1, i2 = i8[::1], i8[:, ::1]
    sig = numba.types.Tuple((i8, i8, i8))(
        i8, i8, i8, f3, i1, i1, f2, i1, f4, f4, f3, f4, f3, f3, i8, i8, i8, f8,
        f3, i1, i2, f2, f3, f3, i1, f3, i1, f2, f2, f1,
        f2, f1, f1, f2, i1, f3, numba.int8[:, ::1], f2, f2, f2)
    return numba.njit(sig, cache=True, error_model="numpy")(_ticks)


class Sink(Protocol):
    """What a run's states go to, a block of ticks at a time (`step`)."""

    def start(self, W: np.ndarray, modes: np.ndarray) -> None: ...

    def rows(self, k0: int, states: np.ndarray, modes: np.ndarray, w_end: np.ndarray, tau: np.ndarray,
             motor: np.ndarray) -> None: ...


@dataclass
class Loop:
    """The arrays the compiled loop reads and writes for a batch of B variants (`_ticks`), set up by
    `flexsym.bench.plant.loop_setup` from the benches and controllers; `before_tick(k, loop)`, when given, fills
    `given` for the variants a Python function drives (then the loop runs one tick at a time)."""

    n_ref: int
    ref: np.ndarray
    index: np.ndarray
    ref_end: np.ndarray
    par: np.ndarray
    si: np.ndarray
    fast: np.ndarray
    phi: np.ndarray
    gam: np.ndarray
    stk: np.ndarray
    P: np.ndarray
    vec: np.ndarray
    dt: float
    harm: np.ndarray
    n_harm: np.ndarray
    cmd_kind: np.ndarray
    cmd_level: np.ndarray
    cmd_taps: np.ndarray
    cmd_past: np.ndarray
    n_cmd: np.ndarray
    terms: np.ndarray
    n_terms: np.ndarray
    term_state: np.ndarray
    given: np.ndarray
    computed: np.ndarray
    W: np.ndarray
    sg: np.ndarray
    hold: np.ndarray
    filt: np.ndarray
    events: np.ndarray
    before_tick: Callable[[int, Loop], None] | None = None


def step(loop: Loop, K: int, sink: Sink, what: Callable[[int], str]) -> None:
    """Run K ticks of the loop into the sink (states at samples k0 + 1 .. k0 + len(block), (B, N + 3) each, the
    friction modes there, the sliding inputs, the recorded commands and the torques at the arm of those ticks).
    RuntimeError for a torque that is not finite (`what(i)` names variant i) or a tick with too many events;
    OverflowError for a state that is not finite (the encoder cannot count it)."""
    B, N = loop.W.shape[0], loop.W.shape[1] - 4
    sink.start(loop.W, loop.sg)
    block = np.empty((BLOCK, B, N + 3))
    b_mode = np.empty((BLOCK, B), dtype=np.int8)
    b_w, b_tau, b_motor = np.empty((BLOCK, B)), np.empty((BLOCK, B)), np.empty((BLOCK, B))
    ticks = compiled_ticks()
    dt2, scan, units = 2.0 * loop.dt, 1 << (EVENT_LEVELS - SCAN_LEVELS), 1 << EVENT_LEVELS
    fs = 1.0 / loop.dt
    for k0 in range(0, K, BLOCK):
        stop = min(K, k0 + BLOCK)
        k = k0
        while k < stop:
            if loop.before_tick is None:
                to = stop
            else:
                loop.before_tick(k, loop)
                to = k + 1
            k, code, i = ticks(k, to, loop.n_ref, loop.ref, loop.index, loop.ref_end, loop.par, loop.si, loop.fast,
                               loop.phi, loop.gam, loop.stk, loop.P, loop.vec, units, scan, MAX_EVENTS_PER_TICK, dt2,
                               loop.harm, loop.n_harm, loop.cmd_kind, loop.cmd_level, loop.cmd_taps, loop.cmd_past,
                               loop.n_cmd, loop.terms, loop.n_terms, loop.term_state, loop.given, loop.computed,
                               loop.W, loop.sg, loop.hold, loop.filt, loop.events, block, b_mode, b_w, b_tau, b_motor)
            if code == 1:
                raise RuntimeError(f"{what(i)} returned torque {float(b_tau[k - k0, i])!r} at t = {k / fs:g} s")
            if code == 2:
                raise RuntimeError(f"stick-slip: too many friction events in one tick ({what(i)}, t = {k / fs:g} s)")
            if code == 3:
                raise OverflowError(f"the plant's state is not finite at t = {k / fs:g} s ({what(i)})")
        n = stop - k0
        sink.rows(k0, block[:n], b_mode[:n], b_w[:n], b_tau[:n], b_motor[:n])


# ---------------------------------------------------------------------------------------------
# The tick as a linear map: the OCP's sampled loop


@dataclass(frozen=True)
class BenchLoop:
    """The loop a robust profile runs in, as the kernel runs `flexsym.bench.controllers.LawController` at the grid
    rate (`flexsym.planning.ocp.SampledLoop`): at tick k it reads theta_k = C_c x_k, estimates v_k by
    `filtered_velocity` and holds `pd_torque` tau_k = u_k + Fv r'_k + kp (r_k - theta_k) + kd (r'_k - v_k) over the
    tick, r the nominal joint reference theta_c,d; the plant is stepped by `TickSteps.tick` with the viscous
    friction Fv that eq. (13) compensates (its Coulomb part cancels while the joint slides the reference's way,
    which this linear loop assumes). No encoder quantisation, no clip: the loop is linear."""

    kp: float  #: N m/rad
    kd: float  #: N m s/rad
    Fv: float = 0.0  #: N m s/rad, viscous friction of the plant, compensated along the reference
    velocity_cutoff_hz: float = 300.0  #: f_c of the velocity estimate

    def matrices(self, model: ModalModel, dt: float, factor: float) -> tuple[np.ndarray, np.ndarray]:
        """(Ad, Bd) of the sampled loop driven by the profile u: state [x_nom; x; v_(k-1); theta_(k-1)], x_nom the
        nominal model's motion under u (it gives r, r'), x the plant's, the model with every omega x factor. From
        rest the initial state is zero (theta_(-1) = theta_0: the controller's first difference is 0)."""
        from dataclasses import replace

        m = 2 * model.n + 2
        plant = ModalModel(replace(model.modes, omega=model.modes.omega * factor))
        Cc, _ = model.output("theta_c")
        dCc = model.velocity(Cc)
        Ad0, Bd0 = TickSteps(model, dt, 0.0).tick
        Adp, Bdp = TickSteps(plant, dt, self.Fv).tick
        a = velocity_filter(self.velocity_cutoff_hz, 1.0 / dt)
        v = np.zeros(2 * m + 2)  # v_k over the state: filtered_velocity, linear in the readings
        v[m:2 * m], v[2 * m], v[2 * m + 1] = (1 - a) / dt * Cc, a, -(1 - a) / dt
        tau = -self.kd * v  # tau_k - u_k over the state: pd_torque with ff = u_k + Fv r'_k
        tau[:m] += self.kp * Cc + (self.kd + self.Fv) * dCc
        tau[m:2 * m] -= self.kp * Cc
        Ad = np.zeros((2 * m + 2, 2 * m + 2))
        Ad[:m, :m] = Ad0
        Ad[m:2 * m] = np.outer(Bdp, tau)
        Ad[m:2 * m, m:2 * m] += Adp
        Ad[2 * m] = v
        Ad[2 * m + 1, m:2 * m] = Cc
        return Ad, np.r_[Bd0, Bdp, 0.0, 0.0]
