"""The bench in batches: many plant variants, each with its own tracking law, stepped together tick by tick.

`simulate_batch(benches, controllers, duration)` is `flexsym.bench.plant.simulate` run for every (bench, controller)
pair at once, with a batch axis over the pairs. It is the same scheme as the plant's (module docstring of
`flexsym.bench.plant`), in the same order of operations, in one loop over the ticks and the variants compiled by numba
(`_ticks`):

* the tick matrices: each variant has its own exact ZOH steps (`Bench.stepper`: the plant's own `_Stepper`,
  so `hub_dynamics` and `model.zoh` are computed once, in one place); the batch stacks the matrices of each
  stepper once (variants that share a bench under several laws share them) and applies the one of the mode
  each variant is in (sliding or stuck) to its row;
* the stick-slip logic: breakaway at the tick start, the held input (the Coulomb level while sliding, the
  held theta_c while stuck), and the plant's test for a tick that may hold an event (v crossed zero or came
  within reach of it; the load left or neared the static band), per variant;
* event location: a tick that may hold an event is `_Stepper.tick_with_events` compiled, on the stepper's
  dyadic sub-step matrices: the same scan in 2^SCAN_LEVELS sub-steps, the same binary lifting on the same
  dt / 2^EVENT_LEVELS grid, the same handling of a stop or a breakaway. (As Python, per variant, each event
  costs some 20 small numpy products, a large share of a batch; masked array expressions over the variants are
  slower still, since in any one tick only a few variants of a batch hold an event.)

The controllers are `LawController`s on tracking laws (`PlanLaw`, `RigidLaw`, the comparison's shaped and
OCP laws): the per-tick arithmetic of `LawController.step` (filtered encoder differences, the PD on the
references the controller samples on the tick grid, the law's clip, then the bench's saturation).

The states go, a block of ticks at a time, to what the caller keeps: `iter_batch` makes each run's `Run`
(outputs, noise and record: the plant's `_outputs`); `residual_peaks` keeps only the residual tip deflection
peaks of a robustness map and never stores a run's states.

Equal to one-at-a-time runs up to the summation order of the matrix products (about 1e-16 relative per
tick; tests/test_batch.py checks 1e-12 rad on runs with stick-slip). What is not batched is refused
(InputError): a computation delay, command and external effects (per-tick Python stages), friction levels
that depend on the position or the speed, initial states other than rest.
"""

from __future__ import annotations

import functools
import math
import threading
from collections.abc import Callable, Iterator, Sequence
from typing import Protocol, TypeVar

import numpy as np

from flexsym.bench.controllers import LawController, TrackingLaw
from flexsym.bench.effects import of_kind
from flexsym.bench.plant import _MAX_EVENTS_PER_TICK, EVENT_LEVELS, SCAN_LEVELS, Bench, Run, _outputs
from flexsym.errors import InputError

_BLOCK = 64  #: ticks whose states are gathered before they are handed on
STORE_KEEP_BYTES = 1 << 30  #: a state store up to this size is kept for the thread's next batch
_store = threading.local()


def _state_store(shape: tuple[int, ...]) -> np.ndarray:
    """An uninitialised array for the states of a batch, from the memory of the thread's last batch if it is large
    enough. Fresh memory costs a page fault per page at the first write, and on a sandboxed kernel those faults
    can take most of the time of a batch."""
    size = math.prod(shape)
    buf = _store.__dict__.pop("buf", None)  # taken: a batch running meanwhile in this thread gets its own
    if buf is None or buf.size < size:
        buf = np.empty(size)
    return buf[:size].reshape(shape)


def _keep_store(X: np.ndarray) -> None:
    base = X.base if X.base is not None else X
    if base.nbytes <= STORE_KEEP_BYTES:
        _store.buf = base


def _check(bench: Bench, i: int) -> None:
    if bench.delay_ticks:
        raise InputError(f"batch: bench {i} has a computation delay (delay_ticks), which is not batched; "
                         "run it with flexsym.bench.plant.simulate")
    for kind in ("command", "external"):
        if of_kind(bench.settings, kind):
            names = ", ".join(s.name for s in of_kind(bench.settings, kind))
            raise InputError(f"batch: bench {i} has {kind} effects ({names}), which are not batched; "
                             "run it with flexsym.bench.plant.simulate")
    fr = bench.joint_friction
    if fr is not None and (fr.position_dependent or fr.speed_dependent):
        raise InputError(f"batch: bench {i} has friction levels that depend on the position or speed, which are "
                         "not batched; run it with flexsym.bench.plant.simulate")


def _references(controllers: Sequence[LawController]) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """The controllers' references on the tick grid, as each `LawController` samples and keeps them: the index of
    each controller's table, the rest values (ff, theta_c ref, its rate) after the end of each table, and the
    tables, (ticks of the move, 3) each; a law shared by many controllers is converted once."""
    columns: dict[tuple[int, float], int] = {}
    index = np.empty(len(controllers), dtype=int)
    tables: list[np.ndarray] = []
    rest = []
    for i, c in enumerate(controllers):
        law = getattr(c, "law", None)
        if not (isinstance(c, LawController) and isinstance(law, TrackingLaw)):
            raise InputError(f"batch: controller {i} is not a LawController on a tracking law (references on the "
                             "tick grid)")
        key = (id(law), c.sample_rate_hz)
        if key not in columns:
            ff, r, vr, at_rest = c._grid
            columns[key] = len(tables)
            tables.append(np.array([ff, r, vr]).T)
            rest.append(at_rest)
        index[i] = columns[key]
    return index, np.array(rest), tables


def sample_references(controllers: Sequence[LawController]) -> None:
    """Sample the controllers' references on the tick grid now (each `LawController` keeps them): done before
    controllers are sent to other processes, every batch that gets them skips the sampling."""
    _references(controllers)


# the columns of `_run`'s per-variant constants: encoder resolution, the velocity filter's a, 1 - a and rate, the
# deadband, the PD gains, the law's clip, the bench's saturation, the Coulomb and static levels, the hub's b, the
# reference at rest
_Q, _A, _ONE_MINUS_A, _FS, _DEADBAND, _KP, _KD, _LAW_MAX, _TMAX, _FC, _FST, _B_HUB, _REST_REF = range(13)
_NPAR = 13


def _ticks(k: int, stop: int, n_ref: int, ref: np.ndarray, index: np.ndarray, ref_end: np.ndarray,
           has_fr: np.ndarray, par: np.ndarray, si: np.ndarray, fast: np.ndarray, phi: np.ndarray, gam: np.ndarray,
           stk: np.ndarray, P: np.ndarray, vec: np.ndarray, units: int, scan: int, max_events: int, dt2: float,
           W: np.ndarray, sg: np.ndarray, hold: np.ndarray, filt: np.ndarray, events: np.ndarray, block: np.ndarray,
           b_mode: np.ndarray, b_w: np.ndarray, b_tau: np.ndarray) -> tuple[int, int, int]:
    """Ticks k .. stop - 1 of the batch (`_run`), compiled by numba (`compiled_ticks`). Per variant i, on the
    arrays of its stepper si[i]: `LawController.step` on the encoder reading, the bench's saturation, the breakaway
    at the tick start, the tick matrix of the mode (fast[si, 0] sliding, fast[si, 1] stuck, transposed) applied to
    the row W[i] into block[k % _BLOCK, i], and the plant's test for a tick that may hold an event; a tick that
    may is `_Stepper.tick_with_events`, the same steps in the same order: the scan in sub-steps of `scan` units,
    binary lifting on the unit grid, each sub-step of 2^j units the plant's ZOH step phi[si, j], gam[si, j]
    (sliding) or stk[si, j] then P[si] (stuck); vec[si] holds the rows g, g', Cv, acc, Cc and dphi0(0).

    Returns (stop, 0, -1); (k, 1, i) when controller i returned a torque that is not finite (in b_tau); (k, 2, i)
    when a tick of variant i has more than max_events friction events."""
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
        """out = the state one sub-step of 2^j units after z (`_Stepper._sub`)."""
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
        """`_Stepper.tick_with_events` from the state x (left in x): (end mode, held theta_c, events; -1 events
        when there were too many)."""
        left, count = units, 0
        while left:
            load = u + dot(vec[st, 0], x)
            if mode == 0 and abs(load) > fst:
                mode = 1 if load > 0 else -1  # breakaway, in the direction of the load
            w = u - mode * fc
            pos, h, hit = 0, 0, False
            while pos < left:  # `_Stepper.scan`: a sub-step of at most `scan` units is one ZOH step per set bit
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
                    matvec(P[st], x, t1)  # `_Stepper.hold`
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
            meas = p[_Q] * math.floor(theta_c / p[_Q] + 0.5) if p[_Q] > 0.0 else theta_c
            raw = (meas - filt[i, 0]) * p[_FS] if k else 0.0
            v = p[_A] * filt[i, 1] + p[_ONE_MINUS_A] * raw
            filt[i, 0], filt[i, 1] = meas, v
            if k < n_ref:
                j = index[i]
                f, e, ref_v, at_rest = ref[k, 0, j], ref[k, 1, j] - meas, ref[k, 2, j], k >= ref_end[i]
            else:
                f, e, ref_v, at_rest = 0.0, p[_REST_REF] - meas, 0.0, True
            if at_rest and -p[_DEADBAND] <= e <= p[_DEADBAND]:
                e = 0.0
            u = f + p[_KP] * e + p[_KD] * (ref_v - v)
            if u == u:  # a NaN stays one, as through the controller's min(max(...))
                u = min(max(u, -p[_LAW_MAX]), p[_LAW_MAX])
            b_tau[r, i] = u
            if not math.isfinite(u):
                return k, 1, i
            u = min(max(u, -p[_TMAX]), p[_TMAX])
            b_tau[r, i] = u
            s, ev, dev = sg[i], row[N + 1], row[N + 2]
            load0 = u + ev
            if s == 0.0 and abs(load0) > p[_FST]:  # breakaway at the tick start, in the direction of the load
                s = 1.0 if load0 > 0 else -1.0
                ev = 0.0
                dev = dot(vec[st, 3], row[:N])
            w = u - s * p[_FC]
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
            # the plant's tests for a tick that may hold an event (flexsym.bench.plant.simulate), in the variant's mode
            if not has_fr[i]:
                event = False
            elif s == 0.0:
                load1 = u + e1
                event = abs(load1) > p[_FST] or (dev * d1 < 0 and p[_FST] - max(abs(load0), abs(load1))
                                                 < dt2 * max(abs(dev), abs(d1)))
            else:
                bw = p[_B_HUB] * w
                sv1, a0, a1 = s * e1, s * (dev + bw), s * (d1 + bw)
                event = sv1 <= 0.0 or (a0 < 0.0 < a1 and min(s * ev, sv1) < dt2 * max(-a0, a1))
            if event:
                copy(x, row)
                mode, hold[i], count = tick_with_events(st, int(s), hold[i], u, p[_FC], p[_FST])
                if count < 0:
                    return k, 2, i
                events[i] += count
                s = float(mode)
                copy(nxt, x)
                if mode == 0:
                    nxt[N], nxt[N + 1], nxt[N + 2] = hold[i], dot(vec[st, 0], x), dot(vec[st, 1], x)
                else:
                    nxt[N], nxt[N + 1], nxt[N + 2] = dot(vec[st, 4], x), dot(vec[st, 2], x), dot(vec[st, 3], x)
                b_w[r, i] = u - s * p[_FC]
            sg[i] = s
            copy(row, nxt)
            b_mode[r, i] = int(s)
        k += 1
    return k, 0, -1


@functools.cache
def compiled_ticks() -> Callable[..., tuple[int, int, int]]:
    """`_ticks` compiled by numba for the array types `_run` passes, once a process: numba's cache keeps the
    machine code on disk, so only the first process pays for the compilation (seconds; a later one loads it;
    `benchmarks/robustness_speed.py` measures both). `flexsym.studies.robustness` calls it before Dask forks its
    workers, which inherit it."""
    import numba

    f8, i8 = numba.float64, numba.int64
    f1, f2, f3, f4 = f8[::1], f8[:, ::1], f8[:, :, ::1], f8[:, :, :, ::1]
    sig = numba.types.Tuple((i8, i8, i8))(
        i8, i8, i8, f3, i8[::1], i8[::1], numba.boolean[::1], f2, i8[::1], f4, f4, f3, f4, f3, f3, i8, i8, i8, f8,
        f2, f1, f1, f2, i8[::1], f3, numba.int8[:, ::1], f2, f2)
    return numba.njit(sig, cache=True, error_model="numpy")(_ticks)


class _Sink(Protocol):
    def start(self, W: np.ndarray, modes: np.ndarray) -> None: ...

    def rows(self, k0: int, states: np.ndarray, modes: np.ndarray, w_end: np.ndarray, tau: np.ndarray) -> None: ...


_S = TypeVar("_S", bound=_Sink)


def _run(benches: Sequence[Bench], controllers: Sequence[LawController], duration: float, theta0: float, seed: int,
         sink_for: Callable[[Sequence[Bench], Sequence[LawController], int, int], _S]) -> tuple[int, np.ndarray, _S]:
    """Check the batch, build the sink (`sink_for(benches, controllers, K, N)`) and step the batch into it: (K,
    events per run, the sink). The sink gets the start rows, then each block of ticks: the states at samples
    k0 + 1 .. k0 + len(block), (B, N + 3) each as `flexsym.bench.plant` stores them, the friction modes there, the
    sliding inputs and the torque commands of those ticks."""
    B = len(benches)
    if B == 0 or len(controllers) != B:
        raise InputError(f"batch: need one controller per bench, got {B} benches and {len(controllers)} controllers")
    if not (math.isfinite(duration) and duration > 0):
        raise InputError(f"duration must be a finite time > 0 s, got {duration!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError(f"seed must be an integer >= 0, got {seed!r}")
    for i, b in enumerate(benches):
        _check(b, i)
    fs = benches[0].sample_rate_hz
    steppers = [b.stepper for b in benches]
    N = steppers[0].N
    if any(b.sample_rate_hz != fs for b in benches) or any(s.N != N for s in steppers):
        raise InputError("batch: the benches must share the sample rate and the plant's number of modes")
    K = max(1, int(round(duration * fs)))
    index, rest_values, tables = _references(controllers)
    sink = sink_for(benches, controllers, K, N)
    # the references tick by tick: a (ticks, 3, tables) stack, the rest values after each table's end
    n_ref = min(K, max(len(t) for t in tables))
    ref = np.empty((n_ref, 3, len(tables)))
    for j, t in enumerate(tables):
        m = min(len(t), n_ref)
        ref[:m, :, j] = t[:m]
        ref[m:, :, j] = rest_values[j]
    ref_end = np.array([len(t) for t in tables])[index]

    friction = [b.joint_friction for b in benches]
    has_fr = np.array([f is not None for f in friction])
    fc, fst = np.array([f.levels(theta0) if f else (0.0, 0.0) for f in friction]).reshape(B, 2).T.copy()
    par = np.empty((B, _NPAR))  # each variant's constants, columns _Q .. _REST_REF
    for i, (b, c, s) in enumerate(zip(benches, controllers, steppers, strict=True)):
        law = c.law
        a = math.exp(-2 * math.pi * c.velocity_cutoff_hz / c.sample_rate_hz)
        par[i] = (b.resolution, a, 1.0 - a, c.sample_rate_hz, c.deadband, law.kp, law.kd, law.torque_max,
                  b.saturation, fc[i], fst[i], s.b, rest_values[index[i], 1])
    # the arrays of each stepper, once for the variants that share it (a bench's runs under several laws); the tick
    # matrices transposed: a tick's product is then a sum of columns, done in SIMD lanes over the rows
    unique = list({id(s): s for s in steppers}.values())
    si = np.array([[id(u) for u in unique].index(id(s)) for s in steppers])
    levels = range(EVENT_LEVELS - SCAN_LEVELS + 1)  # the sub-steps of an event scan and of the binary lifting
    fast = np.ascontiguousarray(np.array([(u.slide, u.stuck) for u in unique]).transpose(0, 1, 3, 2))
    phi = np.array([[u.slide_steps[j][0] for j in levels] for u in unique])
    gam = np.array([[u.slide_steps[j][1] for j in levels] for u in unique])
    stk = np.array([[u.stuck_steps[j] for j in levels] for u in unique])
    P = np.array([u.P for u in unique])
    vec = np.zeros((len(unique), 6, N))
    for j, u in enumerate(unique):
        vec[j, :5] = u.g, u.gdot, u.Cv, u.acc, u.Cc
        vec[j, 5, : u.n] = u.dphi0

    W = np.zeros((B, N + 4))  # the rows of the current tick
    W[:, 0] = W[:, N] = theta0
    sg = np.where(has_fr, 0.0, 1.0)  # friction mode -1/+1 sliding, 0 stuck; from rest stuck, or never without friction
    for i in np.flatnonzero(sg == 0):
        W[i, :N] = steppers[i].hold(W[i, :N], theta0)
    for i, s in enumerate(steppers):
        W[i, N + 1], W[i, N + 2] = s.values(W[i, :N], int(sg[i]))
    sink.start(W, sg)
    block = np.empty((_BLOCK, B, N + 3))
    b_mode = np.empty((_BLOCK, B), dtype=np.int8)
    b_w = np.empty((_BLOCK, B))
    b_tau = np.empty((_BLOCK, B))
    events = np.zeros(B, dtype=np.int64)
    hold = np.full(B, float(theta0))
    filt = np.zeros((B, 2))  # the controllers' encoder filters: last reading, velocity estimate
    ticks = compiled_ticks()
    dt2, scan = 2.0 * steppers[0].dt, 1 << (EVENT_LEVELS - SCAN_LEVELS)
    for k0 in range(0, K, _BLOCK):
        stop = min(K, k0 + _BLOCK)
        k, what, i = ticks(k0, stop, n_ref, ref, index, ref_end, has_fr, par, si, fast, phi, gam, stk, P, vec,
                           steppers[0].units, scan, _MAX_EVENTS_PER_TICK, dt2, W, sg, hold, filt, events, block,
                           b_mode, b_w, b_tau)
        if what == 1:
            raise RuntimeError(f"controller {i} returned torque {float(b_tau[k - k0, i])!r} at t = {k / fs:g} s")
        if what == 2:
            raise RuntimeError(f"stick-slip: too many friction events in one tick (bench {i}, t = {k / fs:g} s)")
        n = stop - k0
        sink.rows(k0, block[:n], b_mode[:n], b_w[:n], b_tau[:n])
    return K, events, sink


class _RunSink:
    """Keeps everything a `Run` is made from: the states of every sample (each run's rows contiguous, as the plant
    stores them; column N + 3 unused), the modes, sliding inputs and torque commands."""

    def __init__(self, benches: Sequence[Bench], controllers: Sequence[LawController], K: int, N: int):
        B = len(benches)
        self.X = _state_store((B, K + 1, N + 4))
        self.mode_end = np.zeros((K + 1, B), dtype=np.int8)
        self.w_end, self.tau = np.zeros((K, B)), np.empty((K, B))

    def start(self, W: np.ndarray, modes: np.ndarray) -> None:
        self.X[:, 0] = W
        self.mode_end[0] = modes

    def rows(self, k0: int, states: np.ndarray, modes: np.ndarray, w_end: np.ndarray, tau: np.ndarray) -> None:
        n = len(states)
        self.X[:, k0 + 1 : k0 + n + 1, : states.shape[2]] = states.transpose(1, 0, 2)
        self.mode_end[k0 + 1 : k0 + n + 1] = modes
        self.w_end[k0 : k0 + n], self.tau[k0 : k0 + n] = w_end, tau


def simulate_batch(benches: Sequence[Bench], controllers: Sequence[LawController], duration: float, *,
                   theta0: float = 0.0, seed: int = 0) -> list[Run]:
    """Run controllers[i] on benches[i] for `duration` s from rest at joint angle theta0 (rad), for all i at once;
    the runs are those of `flexsym.bench.plant.simulate(benches[i], controllers[i], duration, theta0=theta0,
    seed=seed)` (module docstring). All benches share the sample rate and the plant's number of modes."""
    return list(iter_batch(benches, controllers, duration, theta0=theta0, seed=seed))


def iter_batch(benches: Sequence[Bench], controllers: Sequence[LawController], duration: float, *,
               theta0: float = 0.0, seed: int = 0) -> Iterator[Run]:
    """`simulate_batch`, the runs made one at a time from the batch's states (a caller that keeps only figures
    of merit holds one `Run` at a time)."""
    _, events, sink = _run(benches, controllers, duration, theta0, seed, _RunSink)
    try:
        for i, (b, c) in enumerate(zip(benches, controllers, strict=True)):
            tau = sink.tau[:, i].copy()
            yield _outputs(b, sink.X[i], sink.mode_end[:, i].copy(), sink.w_end[:, i].copy(), tau, tau.copy(),
                           int(events[i]), seed, c)
    finally:  # every Run holds copies of its rows
        _keep_store(sink.X)


class _PeakSink:
    """Keeps only the residual tip deflection peaks after each run's T (`residual_peaks`), block by block."""

    def __init__(self, benches: Sequence[Bench], controllers: Sequence[LawController], K: int, N: int,
                 window: float, seed: int):
        fs = benches[0].sample_rate_hz
        t = np.arange(K) / fs
        dt = t[1] - t[0] if K > 1 else 0.0
        B = len(benches)
        self.first, self.last_measured = np.empty(B, dtype=int), np.empty(B, dtype=int)
        for i, c in enumerate(controllers):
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
        # the plant's noise on theta_t: the first K draws of the seed's generator (`flexsym.bench.plant._outputs`)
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
        theta_c = np.where(q > 0, q * np.floor(theta_c_true / np.where(q > 0, q, 1.0) + 0.5), theta_c_true)
        measured = np.abs(theta_t + self.sigma * self.z[k] - theta_c)
        inside = after & (k <= self.last_measured)
        self.measured = np.maximum(self.measured, np.max(np.where(inside, measured, 0.0), axis=0))

    def start(self, W: np.ndarray, modes: np.ndarray) -> None:
        if self.first.min() == 0:
            self._take(np.array([0]), W[None, :, : self.N], W[None, :, self.N])

    def rows(self, k0: int, states: np.ndarray, modes: np.ndarray, w_end: np.ndarray, tau: np.ndarray) -> None:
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

    def sink(benches: Sequence[Bench], controllers: Sequence[LawController], K: int, N: int) -> _PeakSink:
        return _PeakSink(benches, controllers, K, N, window, seed)

    _, _, peaks = _run(benches, controllers, duration, theta0, seed, sink)
    return np.stack([peaks.true, peaks.measured], axis=1)
