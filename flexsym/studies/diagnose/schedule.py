"""The records as the diagnosis reads them: the stick-slip schedule from the encoder, and the windows.

Whether the joint slides, and which way, or sticks is read from the encoder (`flexsym.studies.diagnose.predict` says
why): stuck where the count has not changed for STUCK_TIME on both sides of a sample, sliding where the speed
(a Savitzky-Golay derivative of the counts over 2 SPEED_HALF_WIDTH) is above MIN_SPEED, uncertain in between
(a joint starting, stopping, creeping, or hunting by a count). Windows of HORIZON s are laid where the schedule
is certain, centred in each certain stretch.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.signal import savgol_filter

from flexsym.errors import InputError
from flexsym.files.record import Record
from flexsym.model.arm import Arm

HORIZON = 0.2  #: s, length of a prediction window
MIN_SPEED = 0.02  #: rad/s, slower motion is not classified as sliding
STUCK_TIME = 0.04  #: s, a count held this long before and after a sample: the joint is stuck there
SPEED_HALF_WIDTH = 0.01  #: s, half-width of the Savitzky-Golay speed estimate
UNITS = {"theta_c": "rad", "theta_t": "rad", "tip_acc": "rad/s^2", "kappa": "1/m"}


def unit(channel: str) -> str:
    return UNITS["kappa" if channel.startswith("kappa") else channel]


@dataclass(frozen=True)
class Window:
    """HORIZON s of one record with a certain schedule: sliding in direction `sign`, or stuck (sign 0)."""

    record: int  #: index of the record
    start: int  #: first sample
    stop: int  #: one past the last sample
    sign: int  #: +1, -1 sliding; 0 stuck


@dataclass(frozen=True)
class Measured:
    """One record prepared for prediction: its outputs and the stick-slip schedule read from the encoder."""

    record: Record
    index: int  #: position in the list of records
    dt: float  #: s
    theta_c: np.ndarray  #: rad (encoder)
    speed: np.ndarray  #: rad/s, Savitzky-Golay estimate from the encoder
    mode: np.ndarray  #: int8 per tick: +1/-1 sliding that way, 0 stuck (as propagated)
    certain: np.ndarray  #: bool: the schedule is certain at this sample
    channels: tuple[str, ...]  #: measured outputs used
    y: np.ndarray  #: (K, C) measured outputs
    kappa_positions: tuple[float, ...]  #: m

    @property
    def n(self) -> int:
        return len(self.theta_c)

    @property
    def t(self) -> np.ndarray:
        return self.record.t

    @property
    def tau(self) -> np.ndarray:
        return self.record.tau

    @property
    def source(self) -> str:
        return self.record.source


def _schedule(theta_c: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(speed estimate, propagated mode, certain) from the encoder (module docstring)."""
    half = max(2, int(round(SPEED_HALF_WIDTH / dt)))
    speed = savgol_filter(theta_c, 2 * half + 1, 2, deriv=1, delta=dt, mode="interp")
    k = np.arange(len(theta_c))
    changes = np.flatnonzero(np.diff(theta_c) != 0) + 1  # samples whose reading differs from the one before
    hold = int(round(STUCK_TIME / dt))
    far = np.iinfo(np.int64).max
    if changes.size:
        i = np.searchsorted(changes, k, side="right")
        before = np.where(i > 0, k - changes[np.maximum(i - 1, 0)], far)
        after = np.where(i < changes.size, changes[np.minimum(i, changes.size - 1)] - k, far)
        stuck = (before >= hold) & (after > hold)
    else:
        stuck = np.ones(len(theta_c), dtype=bool)
    sliding = ~stuck & (np.abs(speed) >= MIN_SPEED)
    mode = np.where(stuck, 0, np.sign(speed)).astype(np.int8)
    return speed, mode, stuck | sliding


def measured(record: Record, index: int = 0) -> Measured:
    """Prepare a record (needs t, tau, theta_c; theta_t, tip_acc, kappa_k are used when present)."""
    theta_c = np.asarray(record.column("theta_c", needed_by="the diagnosis"), dtype=float)
    dt = 1.0 / record.sample_rate_hz
    speed, mode, certain = _schedule(theta_c, dt)
    names = ["theta_c"] + [c for c in ("theta_t", "tip_acc") if record.has(c)]
    positions = record.kappa_positions_m or ()
    names += [f"kappa_{i + 1}" for i in range(len(positions))]
    y = np.column_stack([np.asarray(record.columns[c], dtype=float) for c in names])
    return Measured(record, index, dt, theta_c, speed, mode, certain, tuple(names), y, tuple(positions))


def window_length(dt: float) -> int:
    return int(round(HORIZON / dt))


def windows(m: Measured) -> tuple[Window, ...]:
    """Windows of HORIZON s where the schedule is certain, centred in each certain stretch; stuck ones only if
    the record has the link's signals (theta_c does not move there)."""
    cls = np.where(m.certain, m.mode, 9)  # 9: uncertain
    edges = np.flatnonzero(np.diff(cls) != 0) + 1
    L = window_length(m.dt)
    link = len(m.channels) > 1
    out = []
    for a, b in zip(np.r_[0, edges], np.r_[edges, m.n], strict=True):
        c = int(cls[a])
        count = (b - a) // L
        if c == 9 or count == 0 or (c == 0 and not link):
            continue
        first = a + ((b - a) - count * L) // 2
        out += [Window(m.index, first + i * L, first + (i + 1) * L, c) for i in range(count)]
    return tuple(out)


def check_records(records: Sequence[Record], arm: Arm) -> None:
    """Refuse what cannot be diagnosed together: mixed sample rates or arms, records too short or without
    motion (InputError naming the record)."""
    if not records:
        raise InputError("diagnose: no record given")
    first = records[0]
    named = next((r for r in records if "arm" in r.metadata), None)
    for r in records[1:]:
        if r.sample_rate_hz != first.sample_rate_hz:
            raise InputError(f"{r.source}: sampled at {r.sample_rate_hz:g} Hz, but {first.source} at "
                             f"{first.sample_rate_hz:g} Hz: diagnose records of one sample rate together")
    for r in records:
        if named is not None and r.metadata.get("arm", named.metadata["arm"]) != named.metadata["arm"]:
            raise InputError(f"{r.source}: taken on arm {r.metadata['arm']!r}, but {named.source} on "
                             f"{named.metadata['arm']!r}: diagnose records of one arm together")
    counts = arm.sensors.encoder_counts_per_rev
    q = 2 * math.pi / counts if counts else 0.0
    for r in records:
        theta = r.column("theta_c", needed_by="the diagnosis")
        if r.n_samples / r.sample_rate_hz < 4 * HORIZON:
            raise InputError(f"{r.source}: {r.n_samples / r.sample_rate_hz:.3g} s is too short (the diagnosis needs "
                             f"at least {4 * HORIZON:g} s)")
        if np.ptp(theta) <= 2 * q:
            raise InputError(f"{r.source}: the joint does not move (theta_c spans {np.ptp(theta):.3g} rad): nothing "
                             "to diagnose")


TIMING_HALF_WIDTH = 6  #: samples each side of the local cubic that carries a channel's smooth part across a
#: fraction of a tick (13 samples at 4 kHz pass the link's modes to about 400 Hz; the noise is not moved)
TIMING_ORDER = 3


def _local_poly(x: float, half: int = TIMING_HALF_WIDTH, order: int = TIMING_ORDER) -> np.ndarray:
    """Weights w_j, j = -half..half, of the least-squares polynomial through y[k + j] evaluated at k + x."""
    j = np.arange(-half, half + 1, dtype=float)
    A = np.vander(j, order + 1, increasing=True)
    return np.linalg.pinv(A).T @ (x ** np.arange(order + 1))


def _apply(y: np.ndarray, w: np.ndarray) -> np.ndarray:
    """sum_j w_j y[k + j] along axis 0, the ends held (nearest sample)."""
    half = (len(w) - 1) // 2
    pad = np.concatenate([np.repeat(y[:1], half, axis=0), y, np.repeat(y[-1:], half, axis=0)])
    return sum(wj * pad[i : i + len(y)] for i, wj in enumerate(w))


def read_earlier(y: np.ndarray, s: float) -> np.ndarray:
    """The channel as it would read s ticks earlier, y(k - s): whole ticks by moving the samples (the ends held),
    the fraction (at most half a tick either way) by the local cubic's smooth part, which leaves the sample's noise
    where it is (white noise stays white: the floor of `flexsym.studies.diagnose.fit.Problem` is unchanged). The
    smooth part's weights grow with the fraction, and with them the noise it brings in: a timing of -0.001 tick
    taken as -1 + 0.999 added noise that looked like an effect."""
    m = int(round(s))
    f = s - m
    if m > 0:
        y = np.concatenate([np.repeat(y[:1], m, axis=0), y[:-m]])
    elif m < 0:
        y = np.concatenate([y[-m:], np.repeat(y[-1:], -m, axis=0)])
    if f:
        y = y + _apply(y, _local_poly(-f) - _local_poly(0.0))
    return y


REST_BETWEEN_MOVES = 0.25  #: s: a joint stuck this long between two slides ends one move (a hunting joint that
#: slips by a count now and then stays in its move)


def moves(m: Measured) -> np.ndarray:
    """Per sample, the index of the move it belongs to in record m: a move starts where the joint slides after
    REST_BETWEEN_MOVES s or more at rest (or after the record's start), and keeps the rest after it; the rest
    before the first move is the first move's."""
    sliding = m.mode != 0
    starts = []
    rest = int(round(REST_BETWEEN_MOVES / m.dt))
    last = -rest - 1  # the last sliding sample
    for k in np.flatnonzero(sliding):
        if k - last > rest:
            starts.append(k)
        last = k
    if not starts:
        return np.zeros(m.n, dtype=int)
    return np.maximum(np.searchsorted(np.array(starts), np.arange(m.n), side="right") - 1, 0)
