"""The bench in batches: many plant variants, each with its own controller, stepped together tick by tick.

`simulate_batch(benches, controllers, duration)` is `flexsym.bench.plant.simulate` run for every (bench, controller)
pair at once, with a batch axis over the pairs: the same compiled tick (`flexsym.bench.kernel`), its arrays set up
by `flexsym.bench.plant.loop_setup` for all the variants (the tick matrices of each bench stacked once: variants
that share a bench under several laws share them). A variant is a bench: its effects (`flexsym.bench.effects`:
parameter factors, friction changes, payload, delays, ...) are settings of the bench, read by the kernel as data.

The states go, a block of ticks at a time, to what the caller keeps: `iter_batch` makes each run's `Run`
(outputs, noise and record: the plant's `_outputs`); `residual_peaks` keeps only the residual tip deflection
peaks of a robustness map and never stores a run's states.

Equal to one-at-a-time runs (the same loop, one variant or many; tests/test_batch.py checks 1e-12 rad on runs
with stick-slip). Controllers or effects that are Python functions (outside the loop's tables) are called
between ticks, and the batch then steps one tick at a time.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence

import numpy as np

from flexsym.bench import kernel
from flexsym.bench.controllers import LawController, TrackingLaw
from flexsym.bench.plant import Bench, Run, RunSink, keep_store, loop_setup, outputs
from flexsym.errors import InputError


def _check(benches: Sequence[Bench], controllers: Sequence[object], duration: float, seed: int) -> int:
    """The batch's number of ticks, after its checks (InputError)."""
    B = len(benches)
    if B == 0 or len(controllers) != B:
        raise InputError(f"batch: need one controller per bench, got {B} benches and {len(controllers)} controllers")
    if not (math.isfinite(duration) and duration > 0):
        raise InputError(f"duration must be a finite time > 0 s, got {duration!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError(f"seed must be an integer >= 0, got {seed!r}")
    fs = benches[0].sample_rate_hz
    N = benches[0].stepper.N
    if any(b.sample_rate_hz != fs for b in benches) or any(b.stepper.N != N for b in benches):
        raise InputError("batch: the benches must share the sample rate and the plant's number of modes")
    return max(1, int(round(duration * fs)))


def sample_references(controllers: Sequence[LawController]) -> None:
    """Sample the controllers' references on the tick grid now (each `LawController` keeps them): done before
    controllers are sent to other processes, every batch that gets them skips the sampling."""
    for c in controllers:
        if isinstance(c, LawController) and isinstance(c.law, TrackingLaw):
            c._grid  # noqa: B018 (a cached property)


def simulate_batch(benches: Sequence[Bench], controllers: Sequence[object], duration: float, *,
                   theta0: float = 0.0, seed: int = 0) -> list[Run]:
    """Run controllers[i] on benches[i] for `duration` s from rest at joint angle theta0 (rad), for all i at once;
    the runs are those of `flexsym.bench.plant.simulate(benches[i], controllers[i], duration, theta0=theta0,
    seed=seed)` (module docstring). All benches share the sample rate and the plant's number of modes."""
    return list(iter_batch(benches, controllers, duration, theta0=theta0, seed=seed))


def iter_batch(benches: Sequence[Bench], controllers: Sequence[object], duration: float, *,
               theta0: float = 0.0, seed: int = 0) -> Iterator[Run]:
    """`simulate_batch`, the runs made one at a time from the batch's states (a caller that keeps only figures
    of merit holds one `Run` at a time)."""
    K = _check(benches, controllers, duration, seed)
    loop = loop_setup(benches, controllers, theta0)
    sink = RunSink(len(benches), K, loop.W.shape[1] - 4)
    kernel.step(loop, K, sink, lambda i: f"controller {i}")
    try:
        for i, (b, c) in enumerate(zip(benches, controllers, strict=True)):
            yield outputs(b, sink.X[i], sink.mode_end[:, i].copy(), sink.w_end[:, i].copy(), sink.tau[:, i].copy(),
                          sink.motor[:, i].copy(), int(loop.events[i]), seed, c)
    finally:  # every Run holds copies of its rows
        keep_store(sink.X)


class _PeakSink:
    """Keeps only the residual tip deflection peaks after each run's T (`residual_peaks`), block by block."""

    def __init__(self, benches: Sequence[Bench], controllers: Sequence[LawController], K: int, N: int,
                 window: float, seed: int):
        fs = benches[0].sample_rate_hz
        t = np.arange(K) / fs
        dt = t[1] - t[0] if K > 1 else 0.0
        B = len(benches)
        self.first, self.last_measured = np.empty(B, dtype=int), np.empty(B, dtype=int)
        for i, (b, c) in enumerate(zip(benches, controllers, strict=True)):
            if any(b.applied.channel_offsets().values()):
                raise InputError(f"batch: bench {i} has channel timing (a sensor trait), which the residual peaks "
                                 "do not read; run it with simulate_batch")
            T = c.law.T
            if t[-1] + dt < T + window - 1e-9:  # as `flexsym.bench.metrics.slew_metrics`
                raise InputError(f"window: the data end at t = {t[-1]:g} s, before T + window = {T + window:g} s",
                                 param="window")
            after = np.flatnonzero(t >= T - 1e-9 * max(T, 1.0))  # the window of `slew_metrics`
            self.first[i] = after[0]
            self.last_measured[i] = np.flatnonzero(t <= T + window + 1e-9)[-1]
        self.K, self.N = K, N
        self.Ct = np.stack([b.model.output("theta_t")[0] for b in benches])
        self.q = np.array([b.resolution for b in benches])
        self.sigma = np.array([b.noise.theta_t if b.noise is not None else 0.0 for b in benches])
        # the plant's noise on theta_t: the first K draws of the seed's generator (`flexsym.bench.plant.outputs`)
        self.z = np.random.default_rng(seed).standard_normal(K)
        self.true = np.zeros(B)
        self.measured = np.zeros(B)

    def _take(self, k: np.ndarray, x: np.ndarray, theta_c_true: np.ndarray) -> None:
        """Samples k (n,) with the true states x (n, B, N) and theta_c there (n, B)."""
        k = k[:, None]
        theta_t = np.einsum("kbn,bn->kb", x, self.Ct)
        after = k >= self.first
        self.true = np.maximum(self.true, np.max(np.where(after, np.abs(theta_t - theta_c_true), 0.0), axis=0))
        q = self.q
        # `kernel.reading`, over the variants at once (a call per variant and block is slower)
        theta_c = np.where(q > 0, q * np.floor(theta_c_true / np.where(q > 0, q, 1.0) + 0.5), theta_c_true)
        measured = np.abs(theta_t + self.sigma * self.z[k] - theta_c)
        inside = after & (k <= self.last_measured)
        self.measured = np.maximum(self.measured, np.max(np.where(inside, measured, 0.0), axis=0))

    def start(self, W: np.ndarray, modes: np.ndarray) -> None:
        if self.first.min() == 0:
            self._take(np.array([0]), W[None, :, : self.N], W[None, :, self.N])

    def rows(self, k0: int, states: np.ndarray, modes: np.ndarray, w_end: np.ndarray, tau: np.ndarray,
             motor: np.ndarray) -> None:
        n = min(len(states), self.K - 1 - k0)  # the state after the last tick is not a sample
        if n > 0 and k0 + n >= self.first.min():  # views, not copies, of the block: it is read once
            self._take(np.arange(k0 + 1, k0 + 1 + n), states[:n, :, : self.N], states[:n, :, self.N])


def residual_peaks(benches: Sequence[Bench], controllers: Sequence[LawController], duration: float, *,
                   window: float, theta0: float = 0.0, seed: int = 0) -> np.ndarray:
    """The runs of `simulate_batch` reduced to what a robustness map keeps, (len(benches), 2): max |theta_t -
    theta_c| of the true state over each run after its law's T (`experiment.true_residual_tip_deflection`), and
    the same from the measured signals over [T, T + window] (`Metrics.residual_tip_deflection_peak`: encoder
    reading, tip sensor noise of the seed), rad. No run's states are stored."""
    if not (math.isfinite(window) and window > 0):
        raise InputError(f"window: must be a finite time > 0 s, got {window!r}")
    K = _check(benches, controllers, duration, seed)
    loop = loop_setup(benches, controllers, theta0)
    sink = _PeakSink(benches, controllers, K, loop.W.shape[1] - 4, window, seed)
    kernel.step(loop, K, sink, lambda i: f"controller {i}")
    return np.stack([sink.true, sink.measured], axis=1)
