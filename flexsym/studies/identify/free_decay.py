"""Free decay: the modes of ordinary rest-to-rest records, from the ringing after each move.

A rest-to-rest slew puts next to no torque at the resonances (that is its purpose), so H1 and the
sweep methods see nothing there. What it leaves after T is a free decay: once the joint has come to
rest and stick-slip friction holds it (the encoder count stays the same), the link rings as a beam
clamped at the hub, untouched by the torque (a held joint passes none of it to the link) and by the
controller. Those windows are pure free responses of one linear system, the *stuck* dynamics of the
bench (`flexsym.bench.kernel.hub_dynamics`: x' = As x), and every link signal of the record (tip angle
theta_t, tip acceleration, curvatures kappa_k) sees the same poles.

Method, per record:

* `held_windows`: the stretches where theta_c keeps one encoder count for at least MIN_HELD_S, after
  the joint first moved (the rest before the first move has nothing ringing);
* the link signals of each window, each divided by its noise (the RMS of its second difference over
  sqrt 6: white noise; the ringing's own second difference is far below it at the bench's rate),
  decimated to a rate that keeps the band;
* the eigensystem realisation algorithm (Juang & Pappa 1985) on the multi-channel free response: the
  SVD of the block Hankel matrix of the samples, A from the shift invariance of its leading singular
  vectors at each order, and the stabilisation diagram and selection of `subspace.stabilisation`
  (the same rules as the subspace method);
* the selected modes refined by one output-error fit over all windows of all records together,
  y_c[k] = sum_i Re(a_wci lambda_i^k) + offset (variable projection: the amplitudes of each window
  and channel are the linear least-squares solution for each trial (omega_i, zeta_i)), standard
  deviations from its Jacobian scaled by the residual variance (white residuals assumed);
* a bootstrap over segments: each window's halves are fitted alone (the modes that window showed), and
  for a mode that two halves or more resolve (SEGMENT_RESOLVES) the spread of their estimates over the
  square root of their number stands in for the Jacobian's value when it is larger (the Jacobian ignores
  coloured residuals and stick-slip events within a count).

The frequencies found are those of the held joint (clamped hub), not the arm file's modes (pinned,
with the hub's inertia). `held_model(arm).carry_over` takes them over through the bench model of an arm: the ratio
of each identified clamped frequency to the model's clamped frequency is applied to the model's
matching arm mode. For an error of the bending stiffness EI (or the link's density) the ratio is the
same for both systems, exactly: every frequency of the beam scales with sqrt(EI / rho).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import signal
from scipy.optimize import least_squares
from threadpoolctl import threadpool_limits

from flexsym.bench.kernel import hub_dynamics
from flexsym.bench.plant import PLANT_MODES, Bench
from flexsym.errors import InputError
from flexsym.files.record import Record
from flexsym.model.arm import Arm
from flexsym.model.modes import compute_modes
from flexsym.studies.identify.subspace import MAX_DAMPING, Stabilisation, modal_to_poles, stabilisation

MIN_HELD_S = 0.4
"""A held window shorter than this is not used: 1.5 periods of the DMA arm's first clamped mode (3.8 Hz)."""
MOVED_COUNTS = 10
"""The joint has moved once theta_c is this many encoder counts from where the record starts."""
LINK_CHANNELS = ("theta_t", "tip_acc")
OVERSAMPLING = 4.0
"""Decimated rate / band top: the Hankel matrix then spans the slowest mode's period with a few dozen rows."""
MAX_ORDER = 24
"""Orders 2 .. 24 in the stabilisation diagram: up to 12 modes with room for noise."""
HANKEL_ROWS = 48
EDGE = 16
"""Decimated samples dropped at each end of a window: the decimation filter's (30 taps) start and end."""
SEGMENT_RESOLVES = 0.01
"""A half window's estimate of a mode counts in the bootstrap when its own standard deviation is below this share
of the frequency (a lightly damped mode that has rung down by the second half leaves the fit at its bounds)."""
MATCH = 0.25
"""An identified clamped mode is the model's clamped mode within this relative frequency distance."""


@dataclass(frozen=True)
class HeldWindow:
    """One window of a record where the joint is held (samples [start, stop))."""

    source: str
    start: int
    stop: int
    channels: tuple[str, ...]
    modes_hz: np.ndarray  #: selected by this window's stabilisation diagram


@dataclass(frozen=True)
class FreeDecay:
    """The modes of the held joint's free decay over all windows (module notes)."""

    frequencies_hz: np.ndarray  #: ascending
    damping: np.ndarray
    frequencies_std: np.ndarray
    damping_std: np.ndarray
    windows: tuple[HeldWindow, ...]
    not_revealed: dict[str, str]  #: record -> why none of its windows served
    rmse: float  #: RMS residual / RMS signal of the joint fit
    uncertainty_basis: str
    band_hz: tuple[float, float]
    diagrams: tuple[Stabilisation, ...] = field(default=(), repr=False)

    @property
    def n_modes(self) -> int:
        return len(self.frequencies_hz)

    def as_dict(self) -> dict:
        return {"method": "free_decay", "system": "the link with the joint held (clamped hub)",
                "frequencies_hz": self.frequencies_hz.tolist(), "damping": self.damping.tolist(),
                "uncertainty": {"frequencies_hz": self.frequencies_std.tolist(),
                                "damping": self.damping_std.tolist(), "basis": self.uncertainty_basis},
                "windows": [{"record": w.source, "start": w.start, "stop": w.stop, "channels": list(w.channels),
                             "modes_hz": w.modes_hz.tolist()} for w in self.windows],
                "not_revealed": dict(self.not_revealed), "fit_rmse": self.rmse,
                "band_hz": list(self.band_hz)}


def held_windows(record: Record, min_s: float = MIN_HELD_S) -> list[tuple[int, int]]:
    """[start, stop) of each stretch where theta_c keeps one value for at least min_s, after the joint moved."""
    th = record.column("theta_c", needed_by="the free decay (held windows)")
    n = len(th)
    steps = np.abs(np.diff(th))
    steps = steps[steps > 0]
    count = float(steps.min()) if steps.size else 0.0
    moved = np.flatnonzero(np.abs(th - th[0]) > MOVED_COUNTS * count) if count else np.array([], int)
    if not moved.size:
        return []
    edges = np.concatenate([[0], np.flatnonzero(np.diff(th) != 0) + 1, [n]])
    need = min_s * record.sample_rate_hz
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:], strict=True) if a > moved[0] and b - a >= need]


def _link(record: Record, start: int, stop: int) -> tuple[tuple[str, ...], np.ndarray]:
    """The link signals of a window, means removed, each in units of its noise."""
    names, rows = [], []
    for name in record.columns:
        if not (name in LINK_CHANNELS or name.startswith("kappa_")):
            continue
        y = np.asarray(record.column(name)[start:stop], dtype=float)
        if name == "theta_t":  # theta_c is constant in the window: theta_t is the tip's deflection, plus a constant
            y = y - record.column("theta_c")[start:stop]
        noise = float(np.std(np.diff(y, 2))) / math.sqrt(6)
        if noise > 0:
            names.append(name)
            rows.append((y - y.mean()) / noise)
    return tuple(names), np.array(rows)


def era_poles(Y: np.ndarray, orders: Sequence[int], rows: int) -> dict[int, np.ndarray]:
    """Discrete poles at each order of the free response Y (channels x samples), by ERA (module notes)."""
    p, n = Y.shape
    cols = n - rows + 1
    H = np.vstack([Y[:, k : k + cols] for k in range(rows)])
    U, s, _ = np.linalg.svd(H, full_matrices=False)
    out = {}
    for m in orders:
        G = U[:, :m] * np.sqrt(s[:m])
        A = np.linalg.lstsq(G[:-p], G[p:], rcond=None)[0]
        out[m] = np.linalg.eigvals(A)
    return out


def _decimation(fs: float, top_hz: float) -> int:
    return max(int(fs // (2 * OVERSAMPLING * top_hz) * 2) // 2, 1)


def _fit(windows: Sequence[np.ndarray], f0: np.ndarray, z0: np.ndarray, dt: float
         ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """(f, zeta, f_std, zeta_std, rmse) of the joint output-error fit of the free responses (module notes)."""
    ks = [np.arange(Y.shape[1]) for Y in windows]
    m = len(f0)

    def residuals(p: np.ndarray) -> np.ndarray:
        lam = modal_to_poles(np.exp(p[:m]) / (2 * np.pi), np.exp(p[m:]), dt)
        out = []
        for Y, k in zip(windows, ks, strict=True):
            powers = np.exp(np.outer(k, np.log(lam)))
            A = np.column_stack([powers.real, powers.imag, np.ones(len(k))])
            coef = np.linalg.lstsq(A, Y.T, rcond=None)[0]
            out.append((Y.T - A @ coef).ravel())
        return np.concatenate(out)

    edges = np.concatenate([[f0[0] / 1.5], np.sqrt(f0[:-1] * f0[1:]), [min(f0[-1] * 1.5, 0.45 / dt)]])
    lo = np.concatenate([np.log(2 * np.pi * edges[:-1]), np.full(m, math.log(1e-5))])
    hi = np.concatenate([np.log(2 * np.pi * edges[1:]), np.full(m, math.log(MAX_DAMPING))])
    p0 = np.clip(np.concatenate([np.log(2 * np.pi * f0), np.log(np.maximum(z0, 2e-5))]), lo + 1e-9, hi - 1e-9)
    sol = least_squares(residuals, p0, bounds=(lo, hi), x_scale="jac", xtol=1e-10, ftol=1e-10)
    r = sol.fun
    n_lin = sum(Y.shape[0] * (2 * m + 1) for Y in windows)
    dof = max(r.size - n_lin - p0.size, 1)
    chi2 = float(r @ r) / dof
    cov = np.linalg.pinv(sol.jac.T @ sol.jac) * chi2
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    f, z = np.exp(sol.x[:m]) / (2 * np.pi), np.exp(sol.x[m:])
    signal_ss = sum(float(np.sum(Y**2)) for Y in windows)
    return f, z, f * std[:m], z * std[m:], math.sqrt(float(r @ r) / signal_ss)


def _merge(found: Sequence[np.ndarray], zetas: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The modes of all windows, those within 2 % of each other taken as one (median)."""
    pairs = sorted((float(f), float(z)) for fs, zs in zip(found, zetas, strict=True)
                   for f, z in zip(fs, zs, strict=True))
    groups: list[list[tuple[float, float]]] = []
    for f, z in pairs:
        if groups and f < 1.02 * groups[-1][0][0]:
            groups[-1].append((f, z))
        else:
            groups.append([(f, z)])
    return (np.array([np.median([g[0] for g in grp]) for grp in groups]),
            np.array([np.median([g[1] for g in grp]) for grp in groups]))


def free_decay(records: Sequence[Record], band: tuple[float, float] = (1.0, 200.0), *,
               progress: Callable[[str], None] | None = None) -> FreeDecay:
    """The clamped-hub modes in `band` (Hz) from the held windows of the records (module notes).

    InputError when no record has a held window in which a mode is stable (a record that never holds
    still after its move, one without link signals, or one that ends as the move does)."""
    with threadpool_limits(limits=1, user_api="blas"):  # small matrices: threads spinning for them cost more
        return _free_decay(records, band, progress or (lambda _text: None))


def _free_decay(records: Sequence[Record], band: tuple[float, float], say: Callable[[str], None]) -> FreeDecay:
    lo, hi = band
    if not 0 < lo < hi:
        raise InputError(f"band: need 0 < low < high, got {lo:g} {hi:g} Hz")
    data, windows, diagrams, not_revealed = [], [], [], {}
    dt = None
    for rec in records:
        fs = rec.sample_rate_hz
        if hi >= fs / 2:
            raise InputError(f"band: {hi:g} Hz is above the Nyquist frequency {fs / 2:g} Hz of {rec.source}")
        q = _decimation(fs, hi)
        if dt is not None and not math.isclose(dt, q / fs):
            raise InputError(f"{rec.source}: its sample rate {fs:g} Hz differs from the other records'")
        dt = q / fs
        spans = held_windows(rec)
        if not spans:
            not_revealed[rec.source] = (f"the joint is never held (one encoder count) for {MIN_HELD_S:g} s after it "
                                        "moved")
            continue
        kept = 0
        for a, b in spans:
            names, Y = _link(rec, a, b)
            if not names:
                not_revealed[rec.source] = "no link signal (theta_t, tip_acc, kappa_k) to see the ringing in"
                break
            Yd = signal.decimate(Y, q, ftype="fir", zero_phase=True, axis=1)[:, EDGE:-EDGE] if q > 1 else Y
            rows = min(HANKEL_ROWS, Yd.shape[1] // 3)
            if rows * len(names) <= MAX_ORDER:
                continue
            diagram = stabilisation(era_poles(Yd, list(range(2, MAX_ORDER + 1, 2)), rows), dt, band, np.array([]))
            if not len(diagram.modes_hz):
                continue
            kept += 1
            data.append(Yd)
            diagrams.append(diagram)
            windows.append(HeldWindow(rec.source, a, b, names, diagram.modes_hz))
            say(f"  {rec.source}: held {(b - a) / fs:.2f} s from {a / fs:.3f} s, clamped modes at "
                f"{', '.join(f'{f:.4g}' for f in diagram.modes_hz)} Hz")
        if not kept and rec.source not in not_revealed:
            not_revealed[rec.source] = "no mode is stable in the stabilisation diagram of its held windows"
    if not windows:
        why = "; ".join(f"{k}: {v}" for k, v in not_revealed.items())
        raise InputError(f"free decay: no record reveals a mode ({why})")
    f0, z0 = _merge([d.modes_hz for d in diagrams], [d.modes_zeta for d in diagrams])
    f, z, fs_, zs, rmse = _fit(data, f0, z0, dt)
    basis = "Jacobian of the output-error fit over all held windows, white residuals assumed"
    seen = [np.flatnonzero(np.min(np.abs(d.modes_hz[:, None] / f[None, :] - 1), axis=0) < 0.02) for d in diagrams]
    per_f: list[list[float]] = [[] for _ in f]
    per_z: list[list[float]] = [[] for _ in f]
    for Y, idx in zip(data, seen, strict=True):
        half = Y.shape[1] // 2
        for seg in (Y[:, :half], Y[:, half:]) if idx.size else ():
            fw, zw, sw = _fit([seg], f[idx], z[idx], dt)[:3]
            for i, a, b, c in zip(idx, fw, zw, sw, strict=True):
                if c < SEGMENT_RESOLVES * a:  # a half where the mode has rung down tells nothing of it
                    per_f[i].append(a)
                    per_z[i].append(b)
    spread = False
    for i in range(len(f)):
        if len(per_f[i]) >= 2:
            sf = float(np.std(per_f[i], ddof=1)) / math.sqrt(len(per_f[i]))
            sz = float(np.std(per_z[i], ddof=1)) / math.sqrt(len(per_z[i]))
            spread |= sf > fs_[i] or sz > zs[i]
            fs_[i], zs[i] = max(fs_[i], sf), max(zs[i], sz)
    if spread:
        basis = ("the larger of the fit's Jacobian and the spread of the half windows fitted alone (those that "
                 "resolve the mode) over the square root of their number (bootstrap over segments)")
    return FreeDecay(f, z, fs_, zs, tuple(windows), not_revealed, rmse, basis, band, tuple(diagrams))


@dataclass(frozen=True)
class HeldModel:
    """An arm's modes and those of its bench model with the joint held (`kernel.hub_dynamics`), side by side."""

    arm_hz: np.ndarray  #: the arm's planning modes (beam model, or its [modes] table), Hz
    arm_zeta: np.ndarray
    clamped_hz: np.ndarray  #: the bench model's modes with the hub held, ascending, Hz
    clamped_zeta: np.ndarray

    def carry_over(self, decay: FreeDecay) -> list[tuple[float, float, float, float] | None]:
        """Per arm mode i, (ratio, ratio_std, damping, damping_std) of the identified clamped mode i: frequency
        ratio identified / model, the arm's damping scaled by the same ratio of the clamped damping; None where
        no identified mode lies within MATCH of the model's clamped mode i (module notes)."""
        out: list[tuple[float, float, float, float] | None] = []
        for i in range(len(self.arm_hz)):
            fc = self.clamped_hz[i]
            rel = np.abs(decay.frequencies_hz / fc - 1) if decay.n_modes else np.array([])
            if not rel.size or rel.min() > MATCH:
                out.append(None)
                continue
            j = int(np.argmin(rel))
            scale = self.arm_zeta[i] / self.clamped_zeta[i]
            out.append((float(decay.frequencies_hz[j] / fc), float(decay.frequencies_std[j] / fc),
                        float(decay.damping[j] * scale), float(decay.damping_std[j] * scale)))
        return out


def held_model(arm: Arm) -> HeldModel:
    """The arm's modes and the clamped modes of its bench (PLANT_MODES modes, the arm's effects applied)."""
    model = Bench(arm, PLANT_MODES).model
    ev = np.linalg.eigvals(hub_dynamics(model, 0.0).As)
    ev = ev[ev.imag > 0]
    order = np.argsort(np.abs(ev))
    w = np.abs(ev[order])
    f, z = w / (2 * np.pi), -ev[order].real / w
    modes = compute_modes(arm)
    return HeldModel(modes.frequencies_hz, modes.zeta, f, z)
