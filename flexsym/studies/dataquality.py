"""Data quality: every record is checked, channel by channel, before anything is fitted to it (issue 20).

`check_record(record, arm)` returns a `DataQuality`: per channel what was found and where (rows counted from 1,
as the record reader counts them), each finding with a reason a user can act on. The studies (identification,
diagnosis, calibration) call it at their entry with the channels they cannot do without: a finding that makes a
channel unusable excludes that channel (with a warning, `DataQuality.record` is the record without it) when the
rest suffices, or refuses the record with one `InputError` naming the column and the rows (exit 2).

The checks, each against a physical bound derived from the arm file or against the record's own other channels:

* **absurd** values: anything beyond SI_LIMIT in any channel (with or without an arm file); a torque beyond
  TORQUE_FACTOR x `torque_max` (the record's `tau` is the command after the
  saturation at `torque_max`); a joint or tip angle that leaves the range the torque limit can reach in the
  record's duration from rest; a rigid-body (low-passed) acceleration of the joint or the tip beyond what the
  torque limit gives the whole arm, (TORQUE_FACTOR torque_max + Fs) / J; a tip acceleration beyond TIP_FACTOR x
  what it gives the hub alone (TORQUE_FACTOR torque_max / J0); a curvature beyond KAPPA_FACTOR x the hub's bending
  under the torque limit (TORQUE_FACTOR torque_max / EI);
* **stuck** channels: an analogue channel (theta_t, tip_acc, kappa_k) that holds exactly one value for STUCK_TIME
  or longer while the torque changes or the other link channels move (a sensor always shows its noise); the
  encoder holding a count for STUCK_TIME while the tip angle, low-passed below the first mode, moves by more than
  STUCK_MOVE (a joint that sticks does not carry the link along); a torque that holds one value (not the
  saturation) while the joint's kinetic energy changes by more than that torque's work and the friction can
  account for (work-energy: friction only takes energy out);
* **spikes**: one to MAX_SPIKE samples that jump away and back, both jumps SPIKE_Z times the local scale of the
  sample-to-sample changes (a running median) and above a floor (SPIKE_COUNTS encoder counts for theta_c, a
  fraction of the torque limit for tau: a PD on the encoder count and a switching friction compensation make
  genuine one-sample torque spikes below it);
* **scale**: every channel that sees the rigid motion (theta_c, theta_t, tip_acc, tau / J, and each kappa_k
  through the quasi-static bending of the link under the rigid acceleration, `_bending`) is low-passed below the
  first mode and compared with the others: a channel whose gain differs from the consensus by more than
  SCALE_FACTOR, or whose sign is the opposite, is a unit mistake or a swapped wire, not a calibration matter (a
  few percent is the diagnosis's business);
* **sample rate**: the record's must be the arm file's control rate (within RATE_TOLERANCE);
* **quantisation**: theta_c must move in whole counts of the declared encoder (a warning if not: the values are
  scaled or the arm file's `encoder_counts_per_rev` is not this encoder's).

Non-finite cells never get here: the record reader refuses them (`flexsym.files.record`).
Thresholds were calibrated on clean records: flexsym's bench, the second bench of the tests (tests/bench2.py) and
the example records of another simulator, none of which gives a finding (tests/test_dataquality.py).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from flexsym.errors import InputError
from flexsym.files.record import Record
from flexsym.model.arm import Arm

__all__ = ["DataQuality", "Finding", "check_record", "check_records"]

TORQUE_FACTOR = 2.0  #: a recorded torque beyond this multiple of torque_max is absurd ("far past" the saturation)
TIP_FACTOR = 10.0  #: tip acceleration bound, multiples of the torque limit over the hub inertia J0
KAPPA_FACTOR = 10.0  #: curvature bound, multiples of the torque limit over EI
SI_LIMIT = 1e9  #: a value beyond it is absurd in any channel, with or without an arm file (its square overflows
#: the fits' sums of squares soon after)
REACH_MARGIN = 1.0  #: rad added to the reach of the torque limit (an angle offset, a tip deflection)
STUCK_TIME = 0.1  #: s, a constant channel this long is stuck (when the rest moves)
STUCK_SAMPLES = 20  #: ... and at least this many samples (slowly sampled records)
STUCK_MOVE = 0.02  #: rad, low-passed tip motion that a stuck joint cannot have
SPIKE_Z = 25.0  #: jumps away and back this many local scales of the sample-to-sample change are a spike
SPIKE_COUNTS = 10  #: theta_c: floor of a spike, encoder counts
SPIKE_TORQUE = 0.5  #: tau: floor of a spike, fraction of torque_max
SPIKE_WINDOW = 51  #: samples of the running median that gives the local scale of the sample-to-sample change
MAX_SPIKE = 3  #: samples: a longer excursion is not a spike (it may be a stuck or absurd stretch)
SCALE_FACTOR = 3.0  #: a channel whose scale disagrees with the others by more than this is mis-scaled
MIN_CORRELATION = 0.7  #: the scale of a channel is judged only where it follows the rigid motion this well
LOWPASS_SHARE = 1 / 3  #: the scale check low-passes at this share of the first mode's frequency
LINK = ("theta_t", "tip_acc")
RATE_TOLERANCE = 0.01  #: the record's sample rate may differ from the arm file's by this share (the format's 1 %)


@dataclass(frozen=True)
class Finding:
    """One thing wrong with one channel of a record."""

    channel: str  #: the column
    check: str  #: absurd | stuck | spike | scale | quantisation
    rows: tuple[int, int]  #: first and last data row affected, counted from 1 (the whole record for scale)
    samples: int  #: how many samples are affected
    what: str  #: what was found, with the numbers and the bound
    action: str  #: what the user can do about it
    usable: bool = False  #: whether the channel can still be used (a warning)

    def message(self, source: str) -> str:
        a, b = self.rows
        where = f"row {a}" if a == b else f"rows {a}-{b}"
        return f"{source}: column {self.channel!r}, {where}: {self.what}; {self.action}"

    def as_dict(self) -> dict[str, Any]:
        return {"check": self.check, "rows": list(self.rows), "samples": self.samples, "what": self.what,
                "action": self.action, "usable": self.usable}


@dataclass(frozen=True)
class DataQuality:
    """The data-quality report of one record (module docstring) and the record the study may use."""

    source: str
    checked: tuple[str, ...]  #: the channels that were checked
    findings: tuple[Finding, ...]
    excluded: tuple[str, ...]  #: channels left out of `record`
    not_judged: dict[str, str] = field(default_factory=dict)  #: check -> why it could not be made
    record: Record | None = field(default=None, repr=False, compare=False)  #: the record without `excluded`

    @property
    def ok(self) -> bool:
        return not self.findings

    def warnings(self) -> list[str]:
        """One line per finding that did not refuse the record (what the studies print)."""
        out = []
        for f in self.findings:
            verb = "excluded" if f.channel in self.excluded else "kept"
            out.append(f"warning: {f.message(self.source)} (channel {verb})")
        return out

    def as_dict(self) -> dict[str, Any]:
        """`data_quality` of the studies' JSON: per channel what was found, and where."""
        channels = {c: {"usable": c not in self.excluded and all(f.usable for f in self.findings if f.channel == c),
                        "findings": [f.as_dict() for f in self.findings if f.channel == c]} for c in self.checked}
        return {"record": self.source, "ok": self.ok, "channels": channels, "excluded": list(self.excluded),
                "not_judged": dict(self.not_judged)}


# ---------------------------------------------------------------------------------------------
# helpers


def _constant_runs(x: np.ndarray, length: int) -> list[tuple[int, int]]:
    """(start, stop) of the stretches where x holds exactly one value for at least `length` samples."""
    change = np.flatnonzero(np.diff(x) != 0) + 1
    starts = np.concatenate([[0], change])
    stops = np.concatenate([change, [len(x)]])
    keep = stops - starts >= length
    return list(zip(starts[keep].tolist(), stops[keep].tolist(), strict=True))


def _rows(a: int, b: int) -> tuple[int, int]:
    """0-based samples [a, b) as 1-based rows (first, last)."""
    return a + 1, b


@functools.lru_cache(maxsize=8)
def _lowpass(fs: float, f_cut: float) -> Callable[[np.ndarray], np.ndarray]:
    """A zero-phase 4th-order Butterworth low-pass at f_cut (filtered forward and back: no delay)."""
    from scipy.signal import butter, sosfiltfilt

    sos = butter(4, f_cut, fs=fs, output="sos")
    return lambda x: sosfiltfilt(sos, x - x[0]) + x[0]


def _bending(arm: Arm, x: float) -> float:
    """c(x) [s^2/m]: the quasi-static curvature of the link at x from the hub under a rigid angular acceleration
    alpha is kappa(x) = -c(x) alpha: the bending moment of the inertial load rho s alpha of the link beyond x and of
    the payload (Mp, Jp at the tip), over EI (Euler-Bernoulli, the beam of eqs. (1)-(2) of the paper)."""
    b, p = arm.beam, arm.payload
    l = b.length
    x = min(max(x, 0.0), l)
    moment = b.rho * ((l**3 - x**3) / 3 - x * (l**2 - x**2) / 2) + p.Mp * l * (l - x) + p.Jp
    return moment / b.EI


# ---------------------------------------------------------------------------------------------
# the checks: each returns findings (and notes what it could not judge)


@dataclass
class _Context:
    record: Record
    arm: Arm | None
    fs: float
    n: int
    channels: tuple[str, ...]
    not_judged: dict[str, str]
    q: float  #: encoder count, rad (0: none declared)
    tau_bound: float  #: N m (inf: no limit declared)
    good: set[str] = field(default_factory=set)  #: channels no finding has made unusable so far
    f_cut: float = 0.0  #: Hz, the low-pass of the rigid motion (0: no arm file)

    @property
    def long_enough(self) -> bool:
        """Whether the record spans 8 periods of the low-pass (else the rigid-motion checks are not made)."""
        return self.f_cut > 0 and self.n > 8 * self.fs / self.f_cut

    def lowpass(self, x: np.ndarray) -> np.ndarray:
        return _lowpass(self.fs, self.f_cut)(x)

    @property
    def duration(self) -> float:
        return self.n / self.fs


def _absurd(ctx: _Context, name: str, x: np.ndarray) -> list[Finding]:
    """Values beyond the arm file's bounds (module docstring), else beyond SI_LIMIT."""
    return _beyond_arm(ctx, name, x) or _beyond(name, x, np.abs(x), SI_LIMIT, f"{SI_LIMIT:g}, which no arm's torque, "
                                                "angle, acceleration or curvature reaches in SI units", "",
                                                f"{name} must be in SI units: check the unit and the cells")


def _beyond_arm(ctx: _Context, name: str, x: np.ndarray) -> list[Finding]:
    arm, bound = ctx.arm, ctx.tau_bound
    if arm is None or not math.isfinite(bound):
        ctx.not_judged.setdefault("absurd", "no arm file, or no torque_max in it: no physical bound to judge by "
                                            f"(only |value| <= {SI_LIMIT:g})")
        return []
    tmax = arm.actuator.torque_max
    if name == "tau":
        return _beyond(name, x, np.abs(x), bound, f"{TORQUE_FACTOR:g} x the arm file's torque_max {tmax:g} N m",
                       "N m", "tau must be the commanded torque in N m, after the saturation at torque_max: check "
                       "the unit and the arm file")
    if name in ("theta_c", "theta_t"):
        reach = 0.5 * bound / arm.J * ctx.duration**2 + REACH_MARGIN
        travel = np.abs(x - x[0])
        return _beyond(name, x, travel, reach, f"the {reach:.4g} rad the torque limit can turn the arm in the "
                       f"record's {ctx.duration:.4g} s", "rad from the first row",
                       f"{name} must be in rad: check the unit (deg?) and the arm file")
    if name == "tip_acc":
        limit = TIP_FACTOR * bound / arm.J0
        return _beyond(name, x, np.abs(x), limit, f"{TIP_FACTOR:g} x the {bound / arm.J0:.4g} rad/s^2 the torque "
                       "limit gives the hub alone", "rad/s^2", "tip_acc must be the tip's angular acceleration in "
                       "rad/s^2 (a linear accelerometer's m/s^2 over the link length)")
    if name.startswith("kappa_"):
        limit = KAPPA_FACTOR * bound / arm.beam.EI
        return _beyond(name, x, np.abs(x), limit, f"{KAPPA_FACTOR:g} x the {bound / arm.beam.EI:.4g} 1/m the torque "
                       "limit bends the link at the hub", "1/m", "kappa_k must be the curvature in 1/m (a strain "
                       "over the distance from the neutral axis, not microstrain)")
    return []


def _too_fast(ctx: _Context, name: str, x: np.ndarray) -> list[Finding]:
    """theta_c, theta_t: a rigid-body acceleration (low-passed below the first mode) beyond what the torque limit
    and the friction can give the whole arm, (TORQUE_FACTOR torque_max + Fs) / J."""
    arm = ctx.arm
    if arm is None or not math.isfinite(ctx.tau_bound) or not ctx.long_enough:
        return []
    acc = np.abs(_acceleration(ctx, x))
    edge = _edge(ctx)
    acc[:edge], acc[-edge:] = 0.0, 0.0
    limit = (ctx.tau_bound + arm.friction.Fs) / arm.J
    found = _beyond(name, x, acc, limit, f"the {limit:.4g} rad/s^2 the torque limit can give the arm",
                    "rad/s^2", f"{name} must be in rad at the record's sample rate: check the unit, "
                    "sample_rate_hz, and the rows for a jump")
    return [replace(f, check="acceleration") for f in found]


def _beyond(name: str, x: np.ndarray, magnitude: np.ndarray, limit: float, bound_text: str, unit: str,
            action: str) -> list[Finding]:
    bad = np.flatnonzero(magnitude > limit)
    if not bad.size:
        return []
    worst = int(bad[np.argmax(magnitude[bad])])
    return [Finding(name, "absurd", _rows(int(bad[0]), int(bad[-1]) + 1), int(bad.size),
                    f"{bad.size} value(s) beyond {bound_text} (worst {float(magnitude[worst]):.4g}"
                    f"{' ' + unit if unit else ''} at row {worst + 1})", action)]


def _cutoff(arm: Arm, fs: float) -> float:
    """Hz: LOWPASS_SHARE of the arm's first mode (its identified frequency if the file gives one)."""
    from flexsym.model.modes import compute_modes

    f1 = float(compute_modes(arm).frequencies_hz[0])
    return min(LOWPASS_SHARE * f1, fs / 8)


def _edge(ctx: _Context) -> int:
    """Samples at each end where the zero-phase low-pass is not to be trusted: two periods of its cut-off (a step
    in the first samples, a sensor filter starting from zero say, rings that long)."""
    return max(int(2 * ctx.fs / ctx.f_cut), 1)


def _acceleration(ctx: _Context, x: np.ndarray) -> np.ndarray:
    dt = 1 / ctx.fs
    return np.gradient(np.gradient(ctx.lowpass(x), dt), dt)


def _stuck(ctx: _Context, name: str, x: np.ndarray) -> list[Finding]:
    length = max(int(round(STUCK_TIME * ctx.fs)), STUCK_SAMPLES)
    runs = _constant_runs(x, length)
    if not runs:
        return []
    if name == "tau":
        return _stuck_torque(ctx, x, runs)
    if name == "theta_c":
        return _stuck_encoder(ctx, x, runs)
    cols = ctx.record.columns
    others = [c for c in ctx.good if c not in ("theta_c", name) and (c in LINK or c == "tau" or c.startswith("kappa"))]
    found = []
    for a, b in runs:
        moving = sorted(c for c in others if np.ptp(cols[c][a:b]) > 0)
        if moving:
            why = "the torque changes" if "tau" in moving else f"{moving[0]} moves"
            found.append(Finding(name, "stuck", _rows(a, b), b - a,
                                 f"holds exactly {float(x[a]):.6g} for {(b - a) / ctx.fs:.3g} s while {why} (a sensor "
                                 "always shows its noise)", "check the sensor and its channel, or cut the rows out"))
    return _merge(found)


def _merge(found: list[Finding]) -> list[Finding]:
    """Several stuck stretches of one channel as one finding: the first and last rows, the samples summed."""
    if len(found) <= 1:
        return found
    first = found[0]
    return [Finding(first.channel, first.check, (first.rows[0], found[-1].rows[1]), sum(f.samples for f in found),
                    f"{len(found)} stretches; the first {first.what}", first.action)]


def _stuck_encoder(ctx: _Context, x: np.ndarray, runs: list[tuple[int, int]]) -> list[Finding]:
    """The encoder holding a count while the tip, low-passed below the first mode, moves: a joint that sticks does
    not carry the link along."""
    if "theta_t" not in ctx.good or not ctx.long_enough:
        ctx.not_judged.setdefault("stuck theta_c", "no usable theta_t (or no arm file) to tell a stuck encoder from "
                                                   "a stuck joint")
        return []
    tip = ctx.lowpass(ctx.record.columns["theta_t"])
    edge, length = _edge(ctx), max(int(round(STUCK_TIME * ctx.fs)), STUCK_SAMPLES)
    found = []
    for a, b in runs:
        # judged away from the record's ends, where the zero-phase low-pass is not to be trusted (and a joint at rest
        # before it breaks away, or after it has stopped, holds its count rightly)
        lo, hi = max(a, edge), min(b, ctx.n - edge)
        moved = float(np.ptp(tip[lo:hi])) if hi - lo >= length else 0.0
        if moved > STUCK_MOVE + 20 * ctx.q:
            found.append(Finding("theta_c", "stuck", _rows(a, b), b - a,
                                 f"the encoder holds {float(x[a]):.6g} rad for {(b - a) / ctx.fs:.3g} s while the tip "
                                 f"angle moves by {moved:.3g} rad (low-passed below the first mode): a joint that "
                                 "sticks does not carry the link along",
                                 "check the encoder's cable and counter, or cut the rows out"))
    return _merge(found)


def _stuck_torque(ctx: _Context, x: np.ndarray, runs: list[tuple[int, int]]) -> list[Finding]:
    """A constant torque against the work-energy balance of the rigid motion the encoder shows: over any part of
    the stretch the kinetic energy 1/2 J v^2 cannot grow by more than the torque's work (friction only takes
    energy out), nor fall by more than the work plus what twice the arm file's friction can take."""
    arm = ctx.arm
    if arm is None or "theta_c" not in ctx.good or not ctx.long_enough:
        ctx.not_judged.setdefault("stuck tau", "no usable theta_c (or no arm file) to weigh the torque against")
        return []
    theta = ctx.lowpass(ctx.record.columns["theta_c"])
    v = np.gradient(theta, 1 / ctx.fs)
    slack_energy = 0.05 * 0.5 * arm.J * float(np.max(v**2))
    found = []
    for a, b in runs:
        tau0 = float(x[a])
        if math.isfinite(arm.actuator.torque_max) and abs(tau0) >= 0.999 * arm.actuator.torque_max:
            continue  # the saturation holds the torque constant
        th, vv = theta[a:b], v[a:b]
        energy = 0.5 * arm.J * vv**2 - tau0 * (th - th[0])  # grows only by what friction gives back: never
        dissipation = np.concatenate([[0.0], np.cumsum(2 * (arm.friction.Fs + arm.friction.Fv * np.abs(vv[1:]))
                                                       * np.abs(np.diff(th)))])
        slack = slack_energy + 1e-3 * ctx.tau_bound * max(float(np.ptp(th)), 1e-3)
        gain = float(np.max(energy - np.minimum.accumulate(energy)))
        loss = float(np.max(np.maximum.accumulate(energy + dissipation) - (energy + dissipation)))
        if gain <= slack and loss <= slack:
            continue
        what = (f"its kinetic energy grows by {gain:.3g} J more than the torque's work" if gain > slack else
                f"its kinetic energy falls by {loss:.3g} J more than the torque's work and friction can take")
        found.append(Finding("tau", "stuck", _rows(a, b), b - a,
                             f"holds {tau0:.6g} N m for {(b - a) / ctx.fs:.3g} s while the joint moves as no constant "
                             f"torque can move it: {what}", "check the torque logging, or cut the rows out"))
    return _merge(found)


def _spikes(ctx: _Context, name: str, x: np.ndarray) -> list[Finding]:
    from scipy.ndimage import median_filter

    if ctx.n < 8:
        return []
    d = np.diff(x)
    scale = median_filter(np.abs(d), size=SPIKE_WINDOW, mode="mirror")  # real neighbours at the ends
    floor = 1e-12 * float(np.max(np.abs(x))) + 1e-300
    if name == "theta_c" and ctx.q > 0:
        floor = SPIKE_COUNTS * ctx.q
    elif name == "tau":
        if ctx.arm is None or not math.isfinite(ctx.arm.actuator.torque_max):
            ctx.not_judged.setdefault("spike tau", "no torque_max: a PD on the encoder count makes genuine torque "
                                                   "spikes, and there is no limit to measure them by")
            return []
        floor = SPIKE_TORQUE * ctx.arm.actuator.torque_max
    big = np.abs(d) > np.maximum(SPIKE_Z * scale, floor)
    idx = np.flatnonzero(big)
    spikes: list[tuple[int, int]] = []
    taken = np.zeros(len(d), dtype=bool)
    for k in idx:
        if taken[k]:
            continue
        for m in range(1, MAX_SPIKE + 1):
            j = k + m
            if j >= len(d) or not big[j] or np.sign(d[j]) == np.sign(d[k]):
                continue
            if np.any(big[k + 1:j]) or abs(d[k] + d[j]) > 0.3 * min(abs(d[k]), abs(d[j])):
                continue
            spikes.append((k + 1, j + 1))
            taken[k:j + 1] = True
            break
    if not spikes:
        return []
    a, b = spikes[0][0], spikes[-1][1]
    worst = max(spikes, key=lambda s: abs(d[s[0] - 1]))
    rows = ", ".join(f"{s + 1}" if e - s == 1 else f"{s + 1}-{e}" for s, e in spikes[:5])
    more = f" and {len(spikes) - 5} more" if len(spikes) > 5 else ""
    return [Finding(name, "spike", _rows(a, b), sum(e - s for s, e in spikes),
                    f"{len(spikes)} isolated spike(s) at row(s) {rows}{more} (largest a jump of "
                    f"{abs(float(d[worst[0] - 1])):.4g} away and back, against a local change of "
                    f"{float(scale[worst[0] - 1]):.3g} per sample)",
                    "a data-acquisition glitch: repair or cut the rows")]


def _quantisation(ctx: _Context, x: np.ndarray) -> list[Finding]:
    if ctx.q <= 0:
        return []
    k = (x - x[0]) / ctx.q
    off = np.abs(k - np.round(k))
    bad = np.flatnonzero(off > 0.05)
    if not bad.size:
        return []
    steps = np.abs(np.diff(x))
    steps = steps[steps > 0]
    step = float(np.min(steps)) if steps.size else 0.0
    return [Finding("theta_c", "quantisation", _rows(int(bad[0]), int(bad[-1]) + 1), int(bad.size),
                    f"{bad.size} value(s) are not whole counts of the declared encoder ({ctx.q:.4g} rad = 2 pi / "
                    f"{round(2 * math.pi / ctx.q)}) from the first; the smallest step is {step:.4g} rad "
                    f"({step / ctx.q:.3g} counts)",
                    "theta_c must be the encoder in rad: check its unit, or the arm file's encoder_counts_per_rev",
                    usable=True)]


def _scale(ctx: _Context, usable: set[str]) -> list[Finding]:
    """The rigid-motion consensus of the channels (module docstring): each channel's gain against theta_c."""
    arm, cols = ctx.arm, ctx.record.columns
    if arm is None:
        ctx.not_judged["scale"] = "no arm file: no first mode to low-pass below, no inertia to weigh the torque by"
        return []
    if not ctx.long_enough:
        ctx.not_judged["scale"] = f"the record is shorter than 8 periods of the {ctx.f_cut:.3g} Hz low-pass"
        return []
    ref_name = next((c for c in ("theta_c", "theta_t") if c in cols and c in usable), None)
    if ref_name is None:
        ctx.not_judged["scale"] = "neither theta_c nor theta_t to read the rigid motion from"
        return []
    lp = ctx.lowpass
    edge = _edge(ctx)
    inner = slice(edge, ctx.n - edge)
    ref = _acceleration(ctx, cols[ref_name])[inner]
    if not np.any(ref):
        ctx.not_judged["scale"] = f"{ref_name} shows no rigid acceleration"
        return []
    witnesses: dict[str, np.ndarray] = {}
    for c in cols:
        if c == ref_name or c not in usable:
            continue
        if c in ("theta_c", "theta_t"):
            witnesses[c] = _acceleration(ctx, cols[c])[inner]
        elif c == "tip_acc":
            witnesses[c] = lp(cols[c])[inner]
        elif c == "tau":
            witnesses[c] = lp(cols[c])[inner] / arm.J
        elif c.startswith("kappa_") and ctx.record.kappa_positions_m:
            x_k = ctx.record.kappa_positions_m[int(c.split("_")[1]) - 1]
            witnesses[c] = -lp(cols[c])[inner] / _bending(arm, x_k)
    gains: dict[str, float] = {}
    for c, w in witnesses.items():
        if c == "tau":
            g, r = _torque_gain(ctx, w, ref, cols[ref_name], inner)
        else:
            g, r = _gain(w, ref)
        if abs(r) >= MIN_CORRELATION:
            gains[c] = g
        else:
            ctx.not_judged[f"scale {c}"] = (f"{c} follows the rigid motion of {ref_name} too little (correlation "
                                            f"{r:.2f} < {MIN_CORRELATION:g}) to judge its scale")
    return _consensus(ref_name, gains, ctx.n)


def _gain(w: np.ndarray, ref: np.ndarray) -> tuple[float, float]:
    """Least-squares gain of w on ref and their correlation."""
    rr, ww = float(ref @ ref), float(w @ w)
    if rr == 0 or ww == 0 or not math.isfinite(rr * ww):
        return 0.0, 0.0
    return float(w @ ref) / rr, float(w @ ref) / math.sqrt(rr * ww)


def _torque_gain(ctx: _Context, w: np.ndarray, ref: np.ndarray, theta: np.ndarray, inner: slice
                 ) -> tuple[float, float]:
    """Gain of tau / J on the rigid acceleration, the friction (Coulomb, viscous on the low-passed speed) fitted
    alongside; the correlation of the fit."""
    v = np.gradient(ctx.lowpass(theta), 1 / ctx.fs)
    A = np.column_stack([ref, ctx.lowpass(np.sign(v))[inner], v[inner]])
    norms = np.linalg.norm(A, axis=0)
    if not np.all(np.isfinite(norms)) or norms[0] == 0:
        return 0.0, 0.0
    norms[norms == 0] = 1.0  # a record without motion both ways: that column is zero
    try:  # columns scaled to unit norm: a channel off by 1e-12 must not look rank-deficient
        coef, *_ = np.linalg.lstsq(A / norms, w, rcond=None)
    except np.linalg.LinAlgError:
        return 0.0, 0.0
    fit = (A / norms) @ coef
    coef = coef / norms
    num, den = float(w @ fit), math.sqrt(float(w @ w) * float(fit @ fit))
    return float(coef[0]), (num / den if den > 0 else 0.0)


def _consensus(ref: str, gains: dict[str, float], n: int) -> list[Finding]:
    """Channels whose gain disagrees with the others' by more than SCALE_FACTOR (or in sign); kappa_k judged as
    one witness for the rigid motion, then each against the other gauges."""
    kappas = {c: g for c, g in gains.items() if c.startswith("kappa_")}
    rigid = {c: g for c, g in gains.items() if not c.startswith("kappa_")}
    found: list[Finding] = []
    if len(kappas) >= 3:
        mid = float(np.median(list(kappas.values())))
        for c, g in kappas.items():
            if mid > 0 and (g <= 0 or abs(math.log(g / mid)) > math.log(SCALE_FACTOR)):
                found.append(_scale_finding(c, g / mid, "the other strain gauges", n))
        kappas = {c: g for c, g in kappas.items() if c not in {f.channel for f in found}}
    if kappas:
        rigid["kappa"] = float(np.median(list(kappas.values())))
    witnesses = {ref: 1.0, **rigid}
    if len(witnesses) < 2:
        return found
    positive = [c for c, g in witnesses.items() if g > 0]
    logs = {c: math.log(abs(g)) if g != 0 else -math.inf for c, g in witnesses.items()}
    if len(witnesses) == 2:
        (a, ga), (b, gb) = witnesses.items()
        if gb <= 0 or abs(logs[b]) > math.log(SCALE_FACTOR):
            for c in _expand(b, gains) + [a]:
                found.append(_scale_finding(c, gb if c != a else 1 / gb, f"{a if c != a else b} (cannot tell "
                                            "which of the two is wrong)", n))
        return found
    majority_positive = len(positive) * 2 >= len(witnesses)
    mid = float(np.median([logs[c] for c in witnesses if (witnesses[c] > 0) == majority_positive]))
    for c, g in witnesses.items():
        if (g > 0) != majority_positive or abs(logs[c] - mid) > math.log(SCALE_FACTOR):
            for name in _expand(c, gains):
                found.append(_scale_finding(name, math.copysign(math.exp(logs[c] - mid), g), "the other channels", n))
    return found


def _expand(c: str, gains: dict[str, float]) -> list[str]:
    return [k for k in gains if k.startswith("kappa_")] if c == "kappa" else [c]


def _scale_finding(c: str, ratio: float, against: str, n: int) -> Finding:
    sign = "the opposite sign" if ratio < 0 else f"{abs(ratio):.3g} times the scale"
    return Finding(c, "scale", (1, n), n,
                   f"low-passed below the first mode, it follows the rigid motion with {sign} of {against} (more "
                   f"than {SCALE_FACTOR:g}x off: a unit or sign mistake, not a calibration error of a few percent)",
                   f"check {c}'s unit, sign and gain (and the arm file's inertia and beam)")


# ---------------------------------------------------------------------------------------------
# the entry point

KNOWN = ("tau", "theta_c", "theta_t", "tip_acc")


def _known(name: str) -> bool:
    return name in KNOWN or name.startswith("kappa_")


def check_record(record: Record, arm: Arm | None = None, *, required: Sequence[str] = ("tau",)) -> DataQuality:
    """The data-quality report of `record` against the arm file `arm` (module docstring for the checks; without
    an arm only those that need none: |value| <= SI_LIMIT, stuck analogue channels, spikes).

    `required`: the channels the caller cannot do without; a finding that makes one of them unusable refuses the
    record (InputError naming the column and the rows); unusable other channels are left out of
    `DataQuality.record` (kappa_k renumbered, their positions kept with them). The absurd values are judged first,
    and the checks that compare channels use only the channels still usable."""
    fs = record.sample_rate_hz
    counts = arm.sensors.encoder_counts_per_rev if arm is not None else 0
    bound = TORQUE_FACTOR * arm.actuator.torque_max if arm is not None else math.inf
    channels = tuple(c for c in record.columns if _known(c))
    ctx = _Context(record, arm, fs, record.n_samples, channels, {}, 2 * math.pi / counts if counts else 0.0, bound,
                   f_cut=_cutoff(arm, fs) if arm is not None else 0.0)
    columns = {c: np.asarray(record.columns[c], dtype=float) for c in channels}
    findings: list[Finding] = _sample_rate(record, arm)
    with np.errstate(all="ignore"):  # absurd values overflow on their way to being reported
        for name in channels:
            findings += _absurd(ctx, name, columns[name])
        ctx.good = {c for c in channels if c not in _unusable(findings)}
        for name in channels:
            if name in ctx.good:
                own = _stuck(ctx, name, columns[name]) + _spikes(ctx, name, columns[name])
                if name in ("theta_c", "theta_t") and not own:
                    own = _too_fast(ctx, name, columns[name])
                if name == "theta_c" and not own:
                    own = _quantisation(ctx, columns[name])
                findings += own
        ctx.good -= _unusable(findings)
        findings += _scale(ctx, ctx.good)
    bad = _unusable(findings)
    needed = [c for c in ("t", "tau", *required) if c in bad]
    if not needed and bad and not [c for c in channels if c != "tau" and c not in bad]:
        needed = [next(c for c in channels if c in bad)]  # the format needs an output: none is left
    if needed:
        raise InputError(next(f for f in findings if f.channel == needed[0] and not f.usable).message(record.source))
    excluded = tuple(c for c in channels if c in bad)
    return DataQuality(record.source, channels, tuple(findings), excluded, ctx.not_judged, _without(record, excluded))


def _sample_rate(record: Record, arm: Arm | None) -> list[Finding]:
    """The record's rate against the arm file's: both are the rate the controller ran at (docs/record-format.md,
    [sensors] sample_rate_hz), and the studies replay the record on the arm's bench at its rate."""
    if arm is None or abs(record.sample_rate_hz / arm.sensors.sample_rate_hz - 1) <= RATE_TOLERANCE:
        return []
    return [Finding("t", "sample_rate", (1, record.n_samples), record.n_samples,
                    f"the record is sampled at {record.sample_rate_hz:g} Hz, the arm file's control rate is "
                    f"{arm.sensors.sample_rate_hz:g} Hz", "correct sample_rate_hz (and t) in the record, or the arm "
                    "file's [sensors] sample_rate_hz")]


def _unusable(findings: Sequence[Finding]) -> set[str]:
    return {f.channel for f in findings if not f.usable}


def check_records(records: Sequence[Record], arm: Arm | None, *, required: Sequence[str] = ("tau",),
                  warn: Callable[[str], None] | None = None) -> tuple[DataQuality, ...]:
    """check_record of each record; the warnings of each (a channel excluded or kept) go to `warn`."""
    out = tuple(check_record(r, arm, required=required) for r in records)
    if warn is not None:
        for q in out:
            for line in q.warnings():
                warn(line)
    return out


def _without(record: Record, excluded: Sequence[str]) -> Record:
    if not excluded:
        return record
    kappas = [c for c in record.columns if c.startswith("kappa_")]
    kept = [c for c in kappas if c not in excluded]
    columns: dict[str, np.ndarray] = {}
    for c, v in record.columns.items():
        if c in excluded:
            continue
        name = f"kappa_{kept.index(c) + 1}" if c in kept else c
        columns[name] = v
    metadata = dict(record.metadata)
    if kappas:
        positions = record.kappa_positions_m or ()
        metadata["kappa_positions_m"] = [positions[kappas.index(c)] for c in kept]
    return Record(metadata, columns, record.source)
