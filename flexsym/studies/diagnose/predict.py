"""Prediction of a record's measured outputs from its recorded torque with the declared arm (diagnosis, step 1).

The method: multi-step prediction over windows, re-initialised in each window, on the measured stick-slip
schedule.

* The model is the bench's (`flexsym.bench.plant`): the arm file's beam with PREDICTION_MODES flexible modes (more
  than the planner's, as a real link has), joint friction with the sliding joint's viscous term inside the
  dynamics, the effects the arm file declares, and one exact zero-order-hold step per tick of the recorded
  torque (`tau`, the torque the controller applied).
* Whether the joint slides (and which way) or sticks is read from the encoder, not predicted: a joint the
  model stops a little early or late would shift everything after it. While stuck the joint is clamped
  (the beam rings at its clamped frequencies) and friction is whatever holds it, so no friction law can be
  fitted there; while sliding, friction is a function of the measured angle and speed, and the prediction
  is linear in the hub torque.
* The prediction runs once through each record from rest at its first reading. In each window (HORIZON s,
  where the schedule is certain: sliding faster than MIN_SPEED one way, or the count held for STUCK_TIME on
  both sides) it is then re-initialised: the state at the window start (joint angle and speed, and the
  modal coordinates) is fitted to the window's data by least squares, together with the effect. The free
  responses of the state enter linearly, so this is a projection. Without it the rigid mode integrates
  any torque error twice (a 1 % error drifts by radians over a record) and the lightly damped modes carry
  every earlier error for minutes; with it, what is left is what the model gets wrong within HORIZON s.
  This is the equation error of the torque balance integrated over the window, without the noisy second
  derivative of a quantised encoder, and with the link's dynamics in it. It also absorbs what the encoder
  cannot show: a stuck joint that slips by less than a count re-starts the link's ringing.
* In stuck windows only the link's signals (tip angle, tip acceleration, curvatures) are used; theta_c
  does not move there. The schedule and the windows are `flexsym.studies.diagnose.schedule`'s.
* Since the re-initialisation removes whatever state the record's history leaves at a window's start, the
  fit needs of a prediction only its response to the window's own torques: `Predictor.window_responses`
  steps every sliding window from rest, all windows and scenarios of one model side by side (a stuck window
  gets no torque through the clamp). `Predictor.predict`, the run through the whole record, gives the
  unprojected residual (the noise floor) and the correlations.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.signal import lfilter

from flexsym.bench.effects import CommandStage, EffectSetting, apply_effects, with_model_effects
from flexsym.bench.kernel import TickSteps
from flexsym.bench.plant import PLANT_MODES
from flexsym.model.arm import Arm
from flexsym.model.modal import ModalModel
from flexsym.model.modes import Modes, compute_modes
from flexsym.studies.diagnose.schedule import Measured, Window, window_length

PREDICTION_MODES = PLANT_MODES
_MAX_CONDITION = 1e8  #: eigenvector matrices worse than this are stepped tick by tick instead
_COLUMNS = 256  #: windows x scenarios stepped together (memory: eigenvalues x window length x columns)


@dataclass(frozen=True)
class _Modal:
    """M = V diag(lam) V^-1, for stepping x+ = M x + G u through first-order recursions.

    M is real, so its complex eigenvalues come in conjugate pairs whose recursions are conjugate: only the one
    with positive imaginary part is kept, its column of V doubled, and x = Re(V z) over the kept ones."""

    V: np.ndarray
    lam: np.ndarray
    Vinv: np.ndarray

    @classmethod
    def of(cls, M: np.ndarray) -> _Modal | None:
        """None if M is (nearly) defective, e.g. a sliding joint without viscous friction."""
        lam, V = np.linalg.eig(M)
        if not np.linalg.cond(V) < _MAX_CONDITION:
            return None
        keep = lam.imag >= 0
        return cls(V[:, keep] * np.where(lam.imag[keep] > 0, 2.0, 1.0), lam[keep], np.linalg.inv(V)[keep])

    def powers(self, L: int, rows: np.ndarray | None = None) -> np.ndarray:
        """M^k, or rows @ M^k, for k = 0..L-1: (L, n or len(rows), n)."""
        RV = self.V if rows is None else rows @ self.V
        lam_k = np.exp(np.arange(L)[:, None] * np.log(self.lam)[None, :])  # (L, n)
        terms = (RV.T[:, :, None] * self.Vinv[:, None, :]).reshape(len(self.lam), -1)  # rank one per eigenvalue
        return _real_product(lam_k, terms).reshape(L, len(RV), -1)


def _real_product(M: np.ndarray, Z: np.ndarray) -> np.ndarray:
    """Re(M @ Z) of complex arrays, without forming the complex product."""
    return np.matmul(M.real, Z.real) - np.matmul(M.imag, Z.imag)


@dataclass(frozen=True)
class TickMatrices:
    """Exact ZOH steps of one tick in the bench's two friction modes: the kernel's (`flexsym.bench.kernel.TickSteps`),
    in the form the diagnosis steps them.

    Sliding: x+ = Phi x + Gam w, w the hub torque before viscous friction (which is in Phi). Stuck:
    x+ = Phis x + e0 theta_hold, Phis including the re-set of theta, theta' from the modes that keeps theta_c
    at the held value. A joint that stops is held by x -> P x + e0 (Cc x). While stuck the modal coordinates
    q = x[modal_index] evolve alone, q+ = S q, and x = H q + e0 theta_hold."""

    model: ModalModel
    fv: float  #: N m s/rad
    Phi: np.ndarray
    Gam: np.ndarray
    Phis: np.ndarray
    P: np.ndarray
    Cc: np.ndarray
    Cv: np.ndarray
    g: np.ndarray  #: stuck: the net hub torque is -g x
    modal_index: np.ndarray
    H: np.ndarray
    slide: _Modal | None
    stuck: _Modal


def tick_matrices(model: ModalModel, fv: float, dt: float) -> TickMatrices:
    """The kernel's tick (`TickSteps.tick`, `TickSteps.stuck_tick` and its rows) with the eigen-decompositions the
    diagnosis steps runs of ticks by."""
    n, N = model.n, 2 * model.n + 2
    h = TickSteps(model, dt, fv)
    Phi, Gam = h.tick
    Phis = h.stuck_tick
    idx = np.r_[1 : n + 1, n + 2 : N]
    H = np.zeros((N, 2 * n))
    H[idx, np.arange(2 * n)] = 1.0
    H[0, :n] = H[n + 1, n:] = -model.modes.dphi0
    stuck = _Modal.of((Phis @ H)[idx])
    if stuck is None:
        raise RuntimeError("the clamped modal dynamics are defective (repeated clamped frequencies)")
    return TickMatrices(model, fv, Phi, Gam, Phis, h.P, h.Cc, h.Cv, h.g, idx, H, _Modal.of(Phi), stuck)


def _combine(M: np.ndarray, Z: np.ndarray) -> np.ndarray:
    """Re(sum_i M[r, i] Z[i, k, c]) as (k, r, c): one matrix product over the eigenvalue index."""
    n, K, c = Z.shape
    return _real_product(M, Z.reshape(n, K * c)).reshape(len(M), K, c).transpose(1, 0, 2)


def _slide_run(tm: TickMatrices, x0: np.ndarray, w: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """rows @ x (L+1, R, c) over L sliding ticks from x0 (N, c) under hub torques w (L, c), and the last state."""
    L = len(w)
    e = tm.slide
    if e is None:
        X = np.empty((L + 1,) + x0.shape)
        X[0] = x0
        for k in range(L):
            X[k + 1] = tm.Phi @ X[k] + np.outer(tm.Gam, w[k])
        return np.matmul(rows, X), X[-1]
    z0 = e.Vinv @ x0
    beta = e.Vinv @ tm.Gam
    Z = np.empty((len(e.lam), L + 1, x0.shape[1]), dtype=complex)
    for i in range(len(e.lam)):  # one first-order recursion per eigenvalue, in C
        Z[i, :L], zf = lfilter([0.0, beta[i]], [1.0, -e.lam[i]], w, axis=0, zi=z0[i][None, :])
        Z[i, L] = zf[0]
    return _combine(rows @ e.V, Z), _real_product(e.V, Z[:, L])


def _stuck_run(tm: TickMatrices, x0: np.ndarray, hold: np.ndarray, L: int, rows: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """rows @ x (L+1, R, c) over L stuck ticks from the held state x0, and the last state."""
    e = tm.stuck
    z0 = e.Vinv @ x0[tm.modal_index]  # (2n, c)
    powers = np.exp(np.arange(L + 1)[:, None] * np.log(e.lam)[None, :])  # (L+1, 2n)
    M = rows @ tm.H @ e.V  # (R, 2n)
    B = (M.T[:, :, None] * z0[:, None, :]).reshape(len(z0), -1)  # (2n, R c)
    O = _real_product(powers, B).reshape(L + 1, len(M), -1) + np.outer(rows[:, 0], hold)  # held theta_c in theta
    x = tm.H @ _real_product(e.V, powers[-1][:, None] * z0)
    x[0] += hold
    return O, x


def propagate(tm: TickMatrices, m: Measured, W: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Outputs rows @ x (K, R, c) at the samples and the net hub torque (K, c) just before each, for c columns
    of hub torque W (K, c) on the measured schedule, from rest at the first reading.

    Runs of ticks with one friction mode are stepped at once through the eigenvectors of the tick matrix
    (sliding) or of the clamped modal dynamics (stuck); a stopping joint is held as the plant holds it."""
    K, c = W.shape
    N = tm.Phi.shape[0]
    rows = np.vstack([rows, tm.g, tm.Cv])
    O = np.empty((K + 1, len(rows), c))
    x = np.zeros((N, c))
    x[0] = m.theta_c[0]
    mode = m.mode
    bounds = np.r_[0, np.flatnonzero(np.diff(mode) != 0) + 1, K]
    before_hold: dict[int, np.ndarray] = {}
    for a, b in zip(bounds, bounds[1:], strict=False):
        if mode[a] == 0:
            if a > 0:  # the joint stops: zero speed, theta_c held where it is
                before_hold[a] = rows[-2:] @ x
            hold = tm.Cc @ x
            x = tm.P @ x
            x[0] += hold
            O[a : b + 1], x = _stuck_run(tm, x, hold, b - a, rows)
        else:
            O[a : b + 1], x = _slide_run(tm, x, W[a:b], rows)
    # net hub torque at the end of each tick (sliding: w - Fv v; stuck: -g x), from the state before a hold
    g_end, v_end = O[1:, -2].copy(), O[1:, -1].copy()
    for k, (gk, vk) in before_hold.items():
        g_end[k - 1], v_end[k - 1] = gk, vk
    u_end = np.where((mode == 0)[:, None], -g_end, W - tm.fv * v_end)
    return O[:K, :-2], np.vstack([np.zeros((1, c)), u_end[:-1]])


def output_rows(channels: Sequence[str], kappa_positions: Sequence[float], model: ModalModel
                ) -> tuple[np.ndarray, np.ndarray]:
    """Rows C and feed-through D of the channels; tip_acc and the curvatures as the plant measures them
    (`flexsym.model.modal.ModalModel.tip_accelerometer`, `strain_gauges`; D applied to the torque held before the
    sample)."""
    rows, feed = [], []
    for ch in channels:
        if ch == "tip_acc":
            C, D = model.tip_accelerometer()
            rows.append(C)
            feed.append(D)
        elif ch.startswith("kappa_"):
            rows.append(model.strain_gauges(np.array([kappa_positions[int(ch[6:]) - 1]]))[0])
            feed.append(0.0)
        else:
            rows.append(model.output(ch)[0])
            feed.append(0.0)
    return np.array(rows), np.array(feed)


@dataclass(frozen=True)
class FreeResponses:
    """Outputs (L, C, s) of the unit initial states over one window: `slide`, s = N (theta, the modal
    coordinates, theta'); `stuck`, s = 2n + 1 (the modal coordinates, then the held theta_c)."""

    slide: np.ndarray
    stuck: np.ndarray


def free_responses(tm: TickMatrices, channels: Sequence[str], kappa_positions: Sequence[float], L: int
                   ) -> FreeResponses:
    C, D = output_rows(channels, kappa_positions, tm.model)
    N = tm.Phi.shape[0]
    Cs = C - tm.fv * np.outer(D, tm.Cv)  # free hub torque: the viscous term only
    if tm.slide is not None:
        slide = tm.slide.powers(L, Cs)
    else:
        Xs = np.empty((L, N, N))
        Xs[0] = np.eye(N)
        for k in range(1, L):
            Xs[k] = tm.Phi @ Xs[k - 1]
        slide = np.matmul(Cs, Xs)
    stuck = tm.stuck.powers(L, (C - np.outer(D, tm.g)) @ tm.H)
    hold = np.broadcast_to(C[:, 0][None, :, None], (L, len(C), 1))  # theta_c offset (g e0 = 0)
    return FreeResponses(slide, np.concatenate([stuck, hold], axis=2))


@dataclass(frozen=True)
class Scenario:
    """What one model's prediction of a record needs: the key of its tick matrices and the hub torque per tick."""

    key: tuple
    model_effects: tuple[EffectSetting, ...]
    w: np.ndarray  #: N m, tau_arm + tau_ext - sgn Fc (theta_c, speed) (sliding ticks)


class Predictor:
    """The declared arm (with its [effects]) as a predictor of records, with any extra effects.

    Runs that share tick matrices (every effect but viscous friction and the model effects) share one pass.
    """

    def __init__(self, arm: Arm, modes: int = PREDICTION_MODES):
        self.arm = arm
        self.modes = modes
        self._ticks: dict[tuple, TickMatrices] = {}
        self._free: dict[tuple, FreeResponses] = {}
        self._rows: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}

    @cached_property
    def base_modes(self) -> Modes:
        return compute_modes(self.arm, self.modes)

    def scenario(self, m: Measured, extra: Sequence[EffectSetting]) -> Scenario:
        """InputError if a setting does not fit the arm (a negative friction level, a mode it lacks)."""
        applied = apply_effects(self.arm, tuple(extra))
        law = applied.friction
        model_effects = applied.of_kind("model")
        tau = m.tau
        for stage in applied.stages(m.dt):
            tau = stage.run(tau) if isinstance(stage, CommandStage) else np.array([stage(u) for u in tau])
        ext = np.zeros(m.n)
        for e in applied.externals():
            ext += np.array([e(t, th) for t, th in zip(m.t, m.theta_c, strict=True)])
        level = np.broadcast_to(law.levels(m.theta_c, m.speed)[0], (m.n,))
        key = (law.Fv, tuple(str(s) for s in model_effects), m.dt)
        return Scenario(key, model_effects, tau + ext - m.mode * level)

    def ticks(self, sc: Scenario) -> TickMatrices:
        if sc.key not in self._ticks:
            modes = with_model_effects(self.base_modes, sc.model_effects)
            self._ticks[sc.key] = tick_matrices(ModalModel(modes), sc.key[0], sc.key[2])
        return self._ticks[sc.key]

    def free(self, sc: Scenario, m: Measured) -> FreeResponses:
        """The free responses over a window of the scenario's model, for record m's channels."""
        key = sc.key + (m.channels, m.kappa_positions)
        if key not in self._free:
            self._free[key] = free_responses(self.ticks(sc), m.channels, m.kappa_positions, window_length(m.dt))
        return self._free[key]

    def rows(self, sc: Scenario, m: Measured) -> tuple[np.ndarray, np.ndarray]:
        """`output_rows` of record m's channels for the scenario's model (kept per model)."""
        key = sc.key + (m.channels, m.kappa_positions)
        if key not in self._rows:
            self._rows[key] = output_rows(m.channels, m.kappa_positions, self.ticks(sc).model)
        return self._rows[key]

    def window_responses(self, m: Measured, scenarios: Sequence[Scenario], wins: Sequence[Window]
                         ) -> list[list[np.ndarray]]:
        """Outputs (L, C) over each sliding window of record m, from rest at the window's start, under each
        scenario's hub torque: per scenario, one array per window.

        What the diagnosis uses of a prediction is its residual in a window after the re-initialisation, which
        projects out the free responses of the state at the window's start (`FreeResponses.slide`). So the
        state the record's history leaves there does not matter, and the windows are stepped at once, from
        rest, all of a model's windows and scenarios side by side; only the hub torque of the tick before a
        window still shows, through the feed-through of its first sample."""
        out: list[list[np.ndarray]] = [[] for _ in scenarios]
        if not wins:
            return out
        L = wins[0].stop - wins[0].start
        starts = np.array([w.start for w in wins])
        before = np.where((starts > 0) & (m.mode[np.maximum(starts - 1, 0)] != 0), starts - 1, -1)
        for key in dict.fromkeys(sc.key for sc in scenarios):
            idx = [i for i, sc in enumerate(scenarios) if sc.key == key]
            tm = self.ticks(scenarios[idx[0]])
            C, D = self.rows(scenarios[idx[0]], m)
            rows = C - tm.fv * np.outer(D, tm.Cv)  # the sliding joint's viscous term, as in the free responses
            W = np.stack([scenarios[i].w for i in idx], axis=1)  # (K, s)
            seg = W[starts[:, None] + np.arange(L)[None, :]]  # (windows, L, s)
            prev = np.where((before >= 0)[:, None], W[np.maximum(before, 0)], 0.0)  # (windows, s)
            cols = seg.transpose(1, 0, 2).reshape(L, -1)  # (L, windows * s)
            Y = np.empty((L, len(C), cols.shape[1]))
            for a in range(0, cols.shape[1], _COLUMNS):
                b = min(a + _COLUMNS, cols.shape[1])
                Y[:, :, a:b] = _slide_run(tm, np.zeros((tm.Phi.shape[0], b - a)), cols[:, a:b], rows)[0][:L]
            u_before = np.concatenate([prev.reshape(1, -1), cols[:-1]])  # hub torque of the tick before each sample
            Y += D[None, :, None] * u_before[:, None, :]
            Y = Y.reshape(L, len(C), len(wins), len(idx))
            for j, i in enumerate(idx):
                out[i] = [Y[:, :, k, j] for k in range(len(wins))]
        return out

    def predict(self, m: Measured, scenarios: Sequence[Scenario]) -> list[np.ndarray]:
        """Predicted outputs (K, C + 1) of record m for each scenario: the channels, then the load g x (the
        stuck joint's friction load is tau + tau_ext + g x)."""
        out: list = [None] * len(scenarios)
        for key in dict.fromkeys(sc.key for sc in scenarios):
            idx = [i for i, sc in enumerate(scenarios) if sc.key == key]
            tm = self.ticks(scenarios[idx[0]])
            C, D = self.rows(scenarios[idx[0]], m)
            O, u_before = propagate(tm, m, np.column_stack([scenarios[i].w for i in idx]), np.vstack([C, tm.g]))
            O[:, : len(D)] += D[None, :, None] * u_before[:, None, :]
            for j, i in enumerate(idx):
                out[i] = O[:, :, j]
        return out
