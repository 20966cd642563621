"""Fitting the catalogue's effects to records and choosing among them (diagnosis, step 2).

Everything is measured in the windows of `flexsym.studies.diagnose.predict`, after the re-initialisation there
(a projection), in units of each channel's noise: theta_c by its quantisation q/sqrt(12), the link's signals
by the scatter of the residual's second difference (white noise passes it, the smooth residual an effect
leaves does not). The residual sum of squares in these units is a chi-square-like quantity, RSS.

* Fit. An effect enters through its fit coordinates z (`flexsym.bench.effects.FitSpec`, zero: absent). The
  Jacobian of the projected residual is taken by finite differences of the whole prediction; linear effects
  are solved in one step, the others by Gauss-Newton with step halving. Parameters on a grid (a Stribeck
  velocity, which mode) are profiled: each value is a candidate of its own and the best is kept.
* Criterion: held-out error. The windows are grouped into folds, one per move where the records have two moves or
  more (`folds`: neighbouring windows of one move share its friction state and would leak), else FOLDS folds dealt
  in turn; each fold's RSS is that of the fit to the other folds. An effect's score is how much held-out RSS it
  removes compared with no effect; a parameter that only fits noise removes less from held-out data than it costs
  there, so the score pays for parameter count. Windows are HORIZON s long and re-initialised, so folds are nearly
  independent; the per-fold gains show whether the gain comes from the data at large or from one stretch of it.
* Significance: the held-out gain must be at least GAIN_MIN; clearly positive in at least MIN_SUPPORT folds
  (an effect seen in one window is an accident) and clearly negative in at most MAX_AGAINST of them (folds
  where the effect does not show, e.g. a Stribeck curve in the fast windows, gain nothing and count neither
  way); and the effect must remove at least MIN_FRACTION of the residual above the noise floor, so that a
  slightly imperfect model (the record of a real arm) is not explained by whichever effect soaks up most.
* Fewer parameters: a significant effect with fewer parameters (fitted and profiled) whose held-out gain is
  within SIMPLER of the best's explains as well and is the answer: a beam stiffer by 6 % moves every mode,
  which `beam_stiffness` says with one factor and `modal_frequency` with a mode and a factor.
* Combinations (`rank`): where the best single effect leaves a significant and material residual, every pair
  of the PAIR_TOP best singles and of the NAMED effects is screened on the joint normal equations of the
  singles at their absence, the best REFINE_PAIRS refined by Gauss-Newton, then triples the same way; a
  combination is kept only if its gain over its best part is significant and its held-out error is below the
  answer so far by more than HELD_OUT_K standard errors of the folds (parsimony on held-out data).
* Failures: a candidate whose screen or refinement fails, diverges or leaves the catalogue's ranges is left
  out alone, with its reason (`Ranking.failed`).
* Stuck windows that no candidate and no-effect explain (RSS per degree of freedom above RHO_MAX for all) are
  set aside: a joint that slips by less than a count inside a stuck window changes the link's boundary
  condition there, which no effect of the catalogue describes.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from itertools import combinations, product

import numpy as np

from flexsym.bench.effects import EFFECTS, Effect, EffectSetting, Observed, setting
from flexsym.errors import InputError
from flexsym.model.arm import Arm
from flexsym.studies.diagnose.predict import Predictor, Scenario
from flexsym.studies.diagnose.schedule import HORIZON, Measured, Window, measured, moves, read_earlier, windows

FOLDS = 8
GAIN_MIN = 25.0  #: smallest held-out gain of a significant effect, noise units
FOLD_CLEAR = GAIN_MIN / 2  #: a fold's gain is clearly positive (or negative) beyond this
MIN_SUPPORT = 2  #: folds whose gain must be clearly positive (an effect seen in one window is an accident)
MAX_AGAINST = 0.25  #: share of the folds whose gain may be clearly negative
MIN_FRACTION = 0.2  #: smallest share of the excess residual (RSS - dof) an effect must remove
RHO_MAX = 1.5  #: RSS per degree of freedom above which a window is unexplained
TIMING_MAX = 2.0  #: ticks: a link channel's fitted sample timing beyond this is not a latch (`Problem._acquisition`)
TIMING_SE_MAX = 0.1  #: ticks: a channel whose timing the record pins down less well than this is left uncorrected
TIMING_SPREAD = 0.25  #: ticks: a latch delays the link channels alike (`Problem._acquisition`)
TIMING_PASSES = 2  #: the timing is linear in s to about 1 % at one tick (the channel's curvature): one refinement
MAX_UNEXPLAINED = 0.25  #: at most this share of the windows is set aside as unexplained
GN_ITERATIONS = 8
TRUST = 10.0  #: a nonlinear candidate's step is at most this many times its coordinates' scale
REFINE = 4  #: the most promising this many nonlinear candidates are refined
PAIRS_FROM = 4  #: the best single effect is paired with the next ones up to this rank
HELD_OUT_K = 2.0  #: a held-out error lower by less than this many standard errors of the folds is noise
SIMPLER = 0.02  #: a significant effect with fewer parameters whose held-out gain is within this share of the
#: best's explains as well, and is the answer (a stiffer beam rather than one mode's frequency)


# ---------------------------------------------------------------------------------------------
# Candidates


@dataclass(frozen=True)
class Member:
    """One effect of a candidate, with its profiled and fixed parameter values."""

    effect: Effect
    given: Mapping[str, float] = field(default_factory=dict)

    @property
    def label(self) -> str:
        grid = {k: v for k, v in self.given.items() if k in self.effect.fit.grid}
        return self.effect.name + ("" if not grid else "[" + ",".join(f"{k}={v:g}" for k, v in grid.items()) + "]")


@dataclass(frozen=True)
class Candidate:
    """One effect, or a pair, to fit: its coordinates are its members' in order."""

    members: tuple[Member, ...]

    @property
    def name(self) -> str:
        return "+".join(m.effect.name for m in self.members)

    @property
    def label(self) -> str:
        return "+".join(m.label for m in self.members)

    @property
    def size(self) -> int:
        return sum(len(m.effect.fit.coords) for m in self.members)

    @property
    def parameters(self) -> int:
        """Fitted and profiled parameters (a grid value is chosen from the data too)."""
        return self.size + sum(len(m.effect.fit.grid) for m in self.members)

    @property
    def linear(self) -> bool:
        return all(m.effect.fit.linear for m in self.members)

    def _parts(self, z: np.ndarray) -> list[tuple[Member, tuple[float, ...]]]:
        out, i = [], 0
        for m in self.members:
            k = len(m.effect.fit.coords)
            out.append((m, tuple(float(v) for v in z[i : i + k])))
            i += k
        return out

    def values(self, z: np.ndarray) -> list[dict[str, float]]:
        return [m.effect.fit.values(part, m.given) for m, part in self._parts(z)]

    def settings(self, z: np.ndarray) -> tuple[EffectSetting, ...]:
        """InputError if z gives parameters outside the catalogue's ranges."""
        return tuple(setting(m.effect.name, v, f"diagnosis: {m.effect.name}")
                     for m, v in zip(self.members, self.values(z), strict=True))

    def scale(self) -> np.ndarray:
        return np.concatenate([m.effect.fit.scale for m in self.members])

    def lower(self) -> np.ndarray:
        return np.concatenate([m.effect.fit.lower or (-math.inf,) * len(m.effect.fit.coords) for m in self.members])

    def start(self, arm: Arm) -> np.ndarray:
        """Where the refinement starts: each member's `FitSpec.start`, or its absence (z = 0)."""
        return np.concatenate([m.effect.fit.start(arm) if m.effect.fit.start else np.zeros(len(m.effect.fit.coords))
                               for m in self.members])


def singles(arm: Arm, names: Sequence[str] | None = None, observed: Observed | None = None
            ) -> tuple[list[Candidate], dict[str, str]]:
    """The candidates of the catalogue for an arm (one per grid value), and those skipped with the reason:
    effects the arm file already declares, or that cannot apply to it, are not candidates. `observed`: what the
    records say before any fit (`observe`; default: a peak torque at the arm's torque_max)."""
    observed = observed or Observed(arm.actuator.torque_max)
    skipped: dict[str, str] = {}
    out: list[Candidate] = []
    for name in names if names is not None else list(EFFECTS):
        effect = EFFECTS[name]
        if name in arm.effects:
            skipped[name] = "declared in the arm file already"
            continue
        if effect.fit is None:
            skipped[name] = "not fitted"
            continue
        if effect.fit.skip and (why := effect.fit.skip(arm)):
            skipped[name] = why
            continue
        fixed = effect.fit.fixed(arm, observed) if effect.fit.fixed else {}
        grids = [dict(zip(effect.fit.grid, vals, strict=True)) for vals in product(*effect.fit.grid.values())]
        out += [Candidate((Member(effect, {**fixed, **g}),)) for g in grids]
    return out, skipped


def observe(records: Sequence) -> Observed:
    """What the records say before any fit: the largest commanded torque |tau| (`flexsym.bench.effects.Observed`)."""
    return Observed(max(float(np.max(np.abs(r.tau))) for r in records))


# ---------------------------------------------------------------------------------------------
# The problem: windows, weights, projections


@dataclass(frozen=True)
class Stats:
    """Per-window normal equations of a candidate linearised at z: G_j, g_j, s_j (noise units)."""

    z: np.ndarray
    G: np.ndarray  #: (windows, p, p)
    g: np.ndarray  #: (windows, p)
    s: np.ndarray  #: (windows,) RSS at z


@dataclass(frozen=True)
class Fit:
    """A candidate fitted to the records."""

    candidate: Candidate
    z: np.ndarray  #: fit coordinates
    parameters: tuple[dict[str, float], ...]  #: per member
    rss: float  #: in-sample RSS (noise units)
    cv: float  #: held-out RSS
    fold_gain: np.ndarray  #: per fold: held-out RSS of the reference minus this one's
    stats: Stats = field(repr=False)
    exact: bool = True  #: parameters from an exact fit (linear, or refined), not a one-step screen estimate
    fold_cv: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)  #: per fold: held-out RSS

    @property
    def gain(self) -> float:
        return float(self.fold_gain.sum())



class Problem:
    """Records, their windows and the declared arm's predictor: evaluates projected residuals of scenarios."""

    def __init__(self, predictor: Predictor, meas: Sequence[Measured],
                 progress: Callable[[str], None] | None = None, timing: Sequence[Mapping[str, float]] | None = None):
        self.predictor = predictor
        self.meas = tuple(meas)
        self.windows = tuple(w for m in self.meas for w in windows(m))
        if not self.windows:
            raise InputError(f"{self.meas[0].source}: no stretch of {HORIZON:g} s where the joint clearly slides or "
                             "sticks: nothing to diagnose")
        self.progress = progress or (lambda line: None)
        self._bases: dict[tuple, np.ndarray] = {}
        base = [predictor.predict(m, [predictor.scenario(m, ())])[0] for m in self.meas]
        self.sigma = self._noise(base)
        self.folds, self.by_move = folds(self.meas, self.windows)
        self.keep = np.ones(len(self.windows), dtype=bool)
        self._original = self.meas
        self.encoder_offset, self.channel_timing = self._acquisition(timing)
        self.s0 = np.array([r @ r for r in self.r0])
        self.dof = np.array([len(r) - self.basis(w, predictor.scenario(self.meas[w.record], ())).shape[1]
                             for w, r in zip(self.windows, self.r0, strict=True)])

    def _noise(self, base: Sequence[np.ndarray]) -> dict[str, float]:
        """Noise level per channel (module docstring)."""
        counts = self.predictor.arm.sensors.encoder_counts_per_rev
        out: dict[str, float] = {}
        for ch in dict.fromkeys(c for m in self.meas for c in m.channels):
            if ch == "theta_c" and counts:
                out[ch] = 2 * math.pi / counts / math.sqrt(12)
                continue
            d2 = []
            for m, y in zip(self.meas, base, strict=True):
                if ch in m.channels:
                    c = m.channels.index(ch)
                    r = m.y[:, c] - y[:, c]
                    d2 += [np.diff(r[w.start : w.stop], 2) for w in self.windows if w.record == m.index]
            d = np.concatenate(d2) if d2 else np.zeros(1)
            out[ch] = max(1.4826 * float(np.median(np.abs(d - np.median(d)))) / math.sqrt(6), 1e-12)
        return out

    def _acquisition(self, timing: Sequence[Mapping[str, float]] | None
                     ) -> tuple[tuple[float, ...], tuple[dict[str, float], ...]]:
        """Per record, two traits of the acquisition fitted together and taken out of the data (the residual r0 is
        that of the corrected records); neither is a property of the arm.

        * The encoder's zero against the link's angle sensor (rad): one constant on theta_c in the sliding
          windows. An encoder that counts whole steps reads q/2 low on average (one that rounds, 0), which the
          state fit in each window cannot take up where theta_t sees the same angle: left in, it shows as a
          residual of 1.4 times the floor in theta_c and 1.2 in theta_t.
        * Each link channel's sample timing against the encoder (ticks; positive: latched late, the sample k
          reads the link at t_k + s dt, as a data-acquisition system that reads the encoder first): `timing`
          where given (`acquisition_at` a model), else fitted at the declared arm (`acquisition_at`) and kept
          only if the channels agree within TIMING_SPREAD, as a latch makes them, and then fitted as one offset
          of all the link channels (`timing_at`): a missing effect leaves a
          residual that the timing of each channel absorbs differently (friction along the turn fitted as -2 to
          +0.4 ticks), so the diagnosis re-fits it at its answer (`flexsym.studies.diagnose.diagnose`). Left in,
          one tick of skew showed as 1.9 times the floor on another simulator's record (1.1 aligned).

        The two are fitted jointly: alone, the encoder zero absorbs part of a skew (the state fit trades them)."""
        self.timing_error: tuple[dict[str, float], ...] = tuple({} for _ in self.meas)
        if timing is None:
            timing, self.timing_error = self.timing_at(())
        offsets, _, _ = self.acquisition_at((), timing)
        self.meas = tuple(_corrected(m, o, t) for m, o, t in zip(self._original, offsets, timing, strict=True))
        self.r0 = self.project([()])[0]
        return offsets, tuple(dict(t) for t in timing)

    def acquisition_at(self, extra: Sequence[EffectSetting], timing: Sequence[Mapping[str, float]] | None = None,
                       columns: Sequence[np.ndarray] | None = None, latched: Sequence[bool] | None = None
                       ) -> tuple[tuple[float, ...], tuple[dict[str, float], ...], tuple[dict[str, float], ...]]:
        """The encoder zeros, the link channels' timing (`timing`, if given, is kept) and its standard errors
        (ticks), fitted to the records as recorded with the model of the declared arm and `extra`
        (`_acquisition`): linear in s for small s (the rate of each window's fitted prediction), refined once
        at the corrected data; a channel the record cannot time (standard error above TIMING_SE_MAX: a gauge near
        the free tip bends little) or whose fit leaves +-TIMING_MAX ticks (a filter, not a latch) is left as
        it is. `columns`: per window, further projected regressors fitted alongside (`timing_at`). `latched`: per
        record, whether its link channels share one offset (a latch), fitted as one parameter."""
        offsets = [0.0] * len(self._original)
        fixed = timing is not None
        times = [dict(t) for t in timing] if fixed else [{} for _ in self._original]
        errors: list[dict[str, float]] = [{} for _ in self._original]
        meas = self._original
        for _ in range(TIMING_PASSES if not fixed or any(any(t.values()) for t in times) else 1):
            res = self.project([tuple(extra)], meas)[0]
            for m in meas:
                o, st, se = self._acquisition_step(m, res, extra, fixed, columns,
                                                   bool(latched is not None and latched[m.index]))
                errors[m.index] = se
                offsets[m.index] += o
                if not fixed:
                    times[m.index] = {c: times[m.index].get(c, 0.0) + st.get(c, 0.0) for c in st}
                    for c, v in times[m.index].items():
                        if abs(v) > TIMING_MAX or se[c] > TIMING_SE_MAX:
                            times[m.index][c] = 0.0
            meas = tuple(_corrected(m, o, t) for m, o, t in zip(self._original, offsets, times, strict=True))
        return tuple(offsets), tuple(times), tuple(errors)

    def timing_at(self, extra: Sequence[EffectSetting], fit: Fit | None = None
                  ) -> tuple[tuple[dict[str, float], ...], tuple[dict[str, float], ...]]:
        """The link channels' timing fitted at the model with `extra` (`acquisition_at`), and its standard errors;
        with `fit` (the answer whose settings `extra` are), next to that fit's coordinates, so that the effect and
        the timing share out what is left between them (a delay fitted without the latch takes a tick of it).

        Each channel is timed alone first. A record whose channels agree as a latch makes them (`_latch_like`) is
        timed again with one offset for all its link channels, which is what a latch is: alone, the gauges (which
        see the torque almost at once) trade their timing against a delay, where the tip angle pins it. A record
        whose channels do not agree keeps them as recorded (zero)."""
        columns = self.jacobian(fit) if fit is not None else None
        _, timing, errors = self.acquisition_at(extra, columns=columns)
        latched = [_latch_like(t, e) and any(t.values()) for t, e in zip(timing, errors, strict=True)]
        if any(latched):
            _, common, common_errors = self.acquisition_at(extra, columns=columns, latched=latched)
            timing = tuple(c if k else t for c, t, k in zip(common, timing, latched, strict=True))
            errors = tuple(c if k else e for c, e, k in zip(common_errors, errors, latched, strict=True))
        return tuple(t if k else dict.fromkeys(t, 0.0) for t, k in zip(timing, latched, strict=True)), errors

    def _acquisition_step(self, m: Measured, res: Sequence[np.ndarray], extra: Sequence[EffectSetting],
                          fixed: bool, columns: Sequence[np.ndarray] | None = None, latched: bool = False
                          ) -> tuple[float, dict[str, float], dict[str, float]]:
        """One least-squares step of `acquisition_at` for record m at its current correction (`res`, the
        projected residual of every window): the encoder zero's increment, each link channel's timing increment
        (none if `fixed`; one for all of them if `latched`), and its standard error (ticks, from the noise
        units)."""
        sc = self.predictor.scenario(m, tuple(extra))
        theta = m.channels.index("theta_c")
        link = [] if fixed else [i for i, c in enumerate(m.channels) if c != "theta_c"]
        column = {i: 1 if latched else k for k, i in enumerate(link, start=1)}  # each channel's timing column
        p = 1 + (min(len(link), 1) if latched else len(link))
        extra_cols = 0 if columns is None else columns[0].shape[1]
        N, b = np.zeros((p + extra_cols, p + extra_cols)), np.zeros(p + extra_cols)
        for j, w in enumerate(self.windows):
            if w.record != m.index:
                continue
            used = self.used(m, w)
            weights = np.array([1.0 / self.sigma[m.channels[i]] for i in used])
            # the rate of the window's fitted prediction (data less residual: noise-free, unlike the data's own)
            fitted = (m.y[w.start : w.stop, used] * weights).reshape(-1) - res[j]
            rates = np.gradient(fitted.reshape(w.stop - w.start, len(used)), axis=0)
            E = np.zeros((w.stop - w.start, len(used), p))
            if w.sign:
                E[:, used.index(theta), 0] = 1.0 / self.sigma["theta_c"]
            for i in link:
                E[:, used.index(i), column[i]] = rates[:, used.index(i)]
            E = E.reshape(-1, p)
            U = self.basis(w, sc)
            PE = E - U @ (U.T @ E)
            if columns is not None:
                PE = np.hstack([PE, columns[j]])
            N += PE.T @ PE
            b += PE.T @ res[j]
        scale = np.diag(N).copy()
        on = scale > 1e-9 * max(scale.max(), 1e-300)
        x, se = np.zeros(p + extra_cols), np.full(p + extra_cols, math.inf)
        if on.any():
            Ns = N[np.ix_(on, on)]
            inv = np.linalg.pinv(Ns + 1e-12 * np.trace(Ns) * np.eye(on.sum()))
            x[on], se[on] = inv @ b[on], np.sqrt(np.clip(np.diag(inv), 0.0, None))
        return (float(x[0]), {m.channels[i]: float(x[column[i]]) for i in link},
                {m.channels[i]: float(se[column[i]]) for i in link})

    def used(self, m: Measured, w: Window) -> list[int]:
        """Indices of the channels of record m a window uses (theta_c does not move in a stuck one)."""
        return [i for i, c in enumerate(m.channels) if w.sign or c != "theta_c"]

    def basis(self, w: Window, sc: Scenario) -> np.ndarray:
        """Orthonormal basis of the weighted free responses of the scenario's model over a window (what the
        re-initialisation projects out)."""
        m = self.meas[w.record]
        key = (sc.key, m.channels, m.kappa_positions, w.sign != 0)
        if key not in self._bases:
            free = self.predictor.free(sc, m)
            F = free.slide if w.sign else free.stuck
            used = self.used(m, w)
            weights = np.array([1.0 / self.sigma[m.channels[i]] for i in used])
            Fw = (F[:, used, :] * weights[None, :, None]).reshape(-1, F.shape[2])
            Q, R = np.linalg.qr(Fw)  # the SVD of the small triangle: the same singular values, less work
            U, S, _ = np.linalg.svd(R)
            self._bases[key] = Q @ U[:, S > 1e-10 * S[0]]
        return self._bases[key]

    def project(self, specs: Sequence[Sequence[EffectSetting]], meas: Sequence[Measured] | None = None
                ) -> list[list[np.ndarray]]:
        """For each tuple of extra effects: the projected, weighted residual of every window.

        The projection removes the free responses of the window's model, so what is left of a prediction is its
        response to the window's own torques (`Predictor.window_responses`), and of a stuck window, where the
        torque does not reach the clamped link, nothing: there the residual is the projected measurement."""
        out: list[list[np.ndarray]] = [[] for _ in specs]
        for m in self.meas if meas is None else meas:
            scs = [self.predictor.scenario(m, spec) for spec in specs]
            wins = [w for w in self.windows if w.record == m.index]
            forced = self.predictor.window_responses(m, scs, [w for w in wins if w.sign])
            groups = [[i for i, sc in enumerate(scs) if sc.key == key] for key in dict.fromkeys(sc.key for sc in scs)]
            k = 0
            for w in wins:
                used = self.used(m, w)
                weights = np.array([1.0 / self.sigma[m.channels[i]] for i in used])
                y = m.y[w.start : w.stop, used]
                res: list = [None] * len(scs)
                for idx in groups:  # scenarios of one model share the basis: projected together
                    if w.sign:
                        R = np.stack([((y - forced[i][k][:, used]) * weights).reshape(-1) for i in idx], axis=1)
                    else:
                        R = (y * weights).reshape(-1, 1)
                    U = self.basis(w, scs[idx[0]])
                    P = R - U @ (U.T @ R)
                    for j, i in enumerate(idx):
                        res[i] = P[:, j if w.sign else 0]
                for i, r in enumerate(res):
                    out[i].append(r)
                k += bool(w.sign)
        return out

    # --- fitting ---------------------------------------------------------------------------------

    def linearise(self, cands: Sequence[Candidate], zs: Sequence[np.ndarray],
                  at: Sequence[list[np.ndarray] | None] | None = None, joint: bool = False) -> list[Stats]:
        """Normal equations of each candidate linearised at its z, by finite differences of the prediction; all
        in one evaluation, so that runs sharing tick matrices share a pass. `at` may give a candidate's
        projected residual at its z where it is known already (`residuals`); at z = 0 the effect is absent and
        the residual is the declared arm's, r0. `joint` (all z = 0): also the normal equations of all the
        candidates' columns together, `self.joint` (what screens pairs and triples without another pass)."""
        specs, steps, known = [], [], []
        for k, (c, z) in enumerate(zip(cands, zs, strict=True)):
            h = c.scale() * (1.0 if c.linear else 0.1)
            r = at[k] if at is not None else None
            known.append(r if r is not None else self.r0 if not np.any(z) else None)
            if known[-1] is None:
                specs.append(c.settings(z))
            specs += _perturbed(c, z, h)
            steps.append(h)
        res = self.project(specs)
        out, i, jac = [], 0, []
        for z, h, r in zip(zs, steps, known, strict=True):
            if r is None:
                r, i = res[i], i + 1
            fd = res[i : i + len(z)]
            i += len(z)
            A = [np.column_stack([-(fd[k][j] - r[j]) / h[k] for k in range(len(z))]) for j in range(len(r))]
            out.append(Stats(z, np.array([a.T @ a for a in A]),
                             np.array([a.T @ rj for a, rj in zip(A, r, strict=True)]), np.array([rj @ rj for rj in r])))
            if joint:
                jac.append(A)
        if joint:
            cols = [np.hstack([A[j] for A in jac]) for j in range(len(self.windows))]
            self.joint = Stats(np.zeros(cols[0].shape[1]), np.array([a.T @ a for a in cols]),
                               np.array([a.T @ r for a, r in zip(cols, self.r0, strict=True)]), self.s0.copy())
            self.joint_columns = {id(c): slice(a, a + c.size) for c, a in
                                  zip(cands, np.cumsum([0] + [c.size for c in cands])[:-1], strict=True)}
        return out

    def jacobian(self, fit: Fit) -> list[np.ndarray]:
        """Per window, the projected, weighted Jacobian of a fit's residual at its parameters (finite differences,
        as `linearise`; independent of the data, so it serves any correction of them)."""
        cand, z = fit.candidate, fit.z
        h = cand.scale() * (1.0 if cand.linear else 0.1)
        specs = [cand.settings(z)]
        specs += _perturbed(cand, z, h)
        res = self.project(specs)
        return [np.column_stack([-(res[k + 1][j] - res[0][j]) / h[k] for k in range(len(z))])
                for j in range(len(self.windows))]

    def screen_joint(self, cand: Candidate, parts: Sequence[Candidate], reference: np.ndarray | None = None) -> Fit:
        """A combination of screened candidates (`parts`, whose members `cand` has in order) fitted on the joint
        normal equations at the effects' absence (`linearise(..., joint=True)`): the linear screen of a pair or a
        triple, exact for linear effects."""
        idx = np.concatenate([np.arange(self.joint_columns[id(c)].start, self.joint_columns[id(c)].stop)
                              for c in parts])
        st = Stats(np.zeros(len(idx)), self.joint.G[:, idx][:, :, idx], self.joint.g[:, idx], self.joint.s)
        return self.score(cand, st, reference)

    def _solve(self, st: Stats, mask: np.ndarray, lower: np.ndarray, trust: np.ndarray | None = None) -> np.ndarray:
        """The bounded least-squares step over the windows in mask (z + step >= lower), each coordinate's step
        at most `trust` (a linearisation is not believed further)."""
        d = self._bounded(st, mask, lower)
        return d if trust is None else np.clip(d, -trust, trust)

    def _bounded(self, st: Stats, mask: np.ndarray, lower: np.ndarray) -> np.ndarray:
        G, g = st.G[mask].sum(0), st.g[mask].sum(0)
        free = np.ones(len(g), dtype=bool)
        while True:
            d = np.zeros(len(g))
            if free.any():
                Gf = G[np.ix_(free, free)]
                d[free] = np.linalg.lstsq(Gf + 1e-12 * np.trace(Gf) * np.eye(free.sum()), g[free], rcond=None)[0]
            low = free & (st.z + d < lower)
            if not low.any():
                fixed = ~free
                d[fixed] = lower[fixed] - st.z[fixed]
                return d
            free &= ~low
            g = g - G[:, low] @ (lower[low] - st.z[low])

    @staticmethod
    def _rss(st: Stats, d: np.ndarray, mask: np.ndarray) -> float:
        return float(st.s[mask].sum() - 2 * d @ st.g[mask].sum(0) + d @ st.G[mask].sum(0) @ d)

    def score(self, cand: Candidate, st: Stats, reference: np.ndarray | None = None, refined: bool = False) -> Fit:
        """In-sample and held-out RSS of the candidate at its linearisation; per-fold gains over `reference`
        (per-fold held-out RSS; default: no effect). A linear (or screened) candidate is taken at the least-
        squares point of the linearisation, a refined one at the Gauss-Newton iterate itself."""
        keep, lower, trust = self.keep, cand.lower(), _trust(cand)
        d = np.zeros(cand.size) if refined else self._solve(st, keep, lower, trust)
        cv = []
        for f in range(self.folds.max() + 1):
            out = keep & (self.folds == f)
            df = self._solve(st, keep & ~out, lower, trust)
            cv.append(self._rss(st, df, out))
        cv = np.array(cv)
        ref = self.fold_rss_none() if reference is None else reference
        z = st.z + d
        return Fit(cand, z, tuple(cand.values(z)), self._rss(st, d, keep), float(cv.sum()), ref - cv, st,
                   refined or cand.linear, cv)

    def fold_rss_none(self) -> np.ndarray:
        return np.array([self.s0[self.keep & (self.folds == f)].sum() for f in range(self.folds.max() + 1)])

    @staticmethod
    def fold_rss(fit: Fit) -> np.ndarray:
        """Held-out RSS per fold of a fit."""
        return fit.fold_cv

    def refine(self, cand: Candidate, start: np.ndarray | None = None, reference: np.ndarray | None = None,
               stats: Stats | None = None) -> Fit:
        """Gauss-Newton on the exact prediction from `start` (default: the effect absent), or from `stats`, a
        linearisation at the start point made already (the screen's). A trial step costs one prediction; the
        finite differences are taken only at the steps accepted."""
        lower = cand.lower()
        z = np.zeros(cand.size) if start is None else np.maximum(np.asarray(start, dtype=float), lower)
        st = stats if stats is not None else self.linearise([cand], [z])[0]
        for _ in range(GN_ITERATIONS if not cand.linear else 1):
            d = self._solve(st, self.keep, lower, _trust(cand))
            if np.all(np.abs(d) <= 1e-4 * cand.scale()):
                break
            rss = st.s[self.keep].sum()
            for _ in range(6):  # step halving until the exact RSS falls
                try:
                    r = self.project([cand.settings(st.z + d)])[0]
                except InputError:  # outside the catalogue's range: shorter step
                    d = d / 2
                    continue
                if sum(float(rj @ rj) for rj, k in zip(r, self.keep, strict=True) if k) < rss:
                    break
                d = d / 2
            else:
                break
            st = self.linearise([cand], [st.z + d], [r])[0]
        return self.score(cand, st, reference, refined=True)

    def exclude_unexplained(self, fits: Sequence[Fit]) -> int:
        """Set aside windows that no fit (nor no effect) explains (module docstring), unless they are more than
        MAX_UNEXPLAINED of all (then something broad is missing and they stay); returns how many."""
        rho = [self.s0 / self.dof]
        for f in fits:
            d = f.z - f.stats.z
            rho.append((f.stats.s - 2 * f.stats.g @ d + np.einsum("jab,a,b->j", f.stats.G, d, d)) / self.dof)
        bad = (np.min(np.array(rho), axis=0) > RHO_MAX) & np.array([w.sign == 0 for w in self.windows])
        if bad.sum() > MAX_UNEXPLAINED * len(bad):
            bad[:] = False
        self.keep = ~bad
        return int(bad.sum())

    @property
    def excess(self) -> float:
        """RSS above its degrees of freedom without any effect, over the kept windows (noise units)."""
        return float(self.s0[self.keep].sum() - self.dof[self.keep].sum())


def folds(meas: Sequence[Measured], wins: Sequence[Window]) -> tuple[np.ndarray, bool]:
    """The fold of each window: its move (`schedule.moves`, numbered across the records) where there are two
    moves or more, since neighbouring windows of one move share its friction state and leak into each other's
    held-out error; else FOLDS folds dealt in turn. With whether they are by move."""
    index, first = {}, 0
    for m in meas:
        mv = moves(m)
        index[m.index] = mv + first
        first += int(mv.max()) + 1
    by_move = np.unique(np.array([index[w.record][w.start] for w in wins]), return_inverse=True)[1]
    if by_move.max() >= 1:  # two moves with windows or more (a move without one leaves no empty fold)
        return by_move, True
    return np.arange(len(wins)) % min(FOLDS, len(wins)), False


def _latch_like(timing: Mapping[str, float], errors: Mapping[str, float]) -> bool:
    """Whether the link channels' fitted timing looks like a latch: those the record times agree within
    TIMING_SPREAD ticks and two standard errors of their difference."""
    seen = [(v, errors[c]) for c, v in timing.items() if errors.get(c, math.inf) <= TIMING_SE_MAX and v]
    return all(abs(a - b) <= TIMING_SPREAD + 2 * math.hypot(ea, eb) for a, ea in seen for b, eb in seen)


def _corrected(m: Measured, offset: float, timing: Mapping[str, float]) -> Measured:
    """Record m with its encoder zero and its link channels' sample timing taken out (`Problem._acquisition`)."""
    y = m.y.copy()
    y[:, m.channels.index("theta_c")] -= offset
    for c, s in timing.items():
        if s:
            i = m.channels.index(c)
            y[:, i] = read_earlier(m.y[:, i], s)
    return replace(m, y=y)


def _trust(cand: Candidate) -> np.ndarray | None:
    """Largest step of a nonlinear candidate's linearisation: TRUST times its coordinates' scale."""
    return None if cand.linear else TRUST * cand.scale()


def support(fit: Fit) -> tuple[int, int]:
    """(folds whose held-out gain is clearly positive, folds where it is clearly negative)."""
    return int(np.sum(fit.fold_gain > FOLD_CLEAR)), int(np.sum(fit.fold_gain < -FOLD_CLEAR))


def significant(fit: Fit, excess: float) -> bool:
    """The significance rule of the module docstring; `excess` = RSS - dof of the reference model."""
    support_, against = support(fit)
    return (fit.gain >= GAIN_MIN and support_ >= MIN_SUPPORT and against <= MAX_AGAINST * len(fit.fold_gain)
            and fit.gain >= MIN_FRACTION * max(excess, 0.0))


@dataclass(frozen=True)
class Ranking:
    """The fits of a diagnosis, and the answer."""

    singles: tuple[Fit, ...]  #: the best grid value of each effect, best first (gains over no effect)
    pairs: tuple[Fit, ...]  #: pairs (and triples) refined, best held-out error first (gains over `over`)
    chosen: Fit | None  #: None: no effect is significant
    excess: float  #: RSS - dof without an effect over the kept windows (noise units)
    excluded: int  #: windows set aside as unexplained
    skipped: Mapping[str, str]  #: effects not tried, and why
    failed: Mapping[str, str] = field(default_factory=dict)  #: candidates whose fit failed, diverged or left the
    #: catalogue's ranges, and why (each fails alone: the diagnosis goes on without it)
    over: Mapping[int, Fit] = field(default_factory=dict)  #: id of a pair's fit -> the fit its gains are over
    limits: Mapping[str, dict] = field(default_factory=dict)  #: detection limits (`detection_limits`)


#: the effects whose every pair is tried, whatever their single ranks (the common pairs of a real arm)
NAMED = ("torque_gain", "input_delay", "tip_payload", "coulomb_friction", "viscous_friction", "beam_stiffness")
PAIR_TOP = 8  #: every pair among this many best single effects is screened
REFINE_PAIRS = 4  #: the best screened combinations refined by Gauss-Newton (a linear one's screen is exact)
FIT_ERRORS = (InputError, ArithmeticError, np.linalg.LinAlgError, ValueError, RuntimeError)  #: how one fit fails


def _reason(exc: Exception) -> str:
    return str(exc) or type(exc).__name__


def _screen(problem: Problem, candidates: Sequence[Candidate], failed: dict[str, str]
            ) -> tuple[list[Candidate], list[Stats]]:
    """The screen of every candidate at its absence, with the joint normal equations; a candidate whose
    linearisation fails (a setting the model refuses) is set aside alone, with its reason."""
    try:
        return list(candidates), problem.linearise(candidates, [np.zeros(c.size) for c in candidates], joint=True)
    except FIT_ERRORS:
        ok = []
        for c in candidates:
            try:
                problem.linearise([c], [np.zeros(c.size)])
                ok.append(c)
            except FIT_ERRORS as exc:
                failed[c.label] = f"the screen failed: {_reason(exc)}"
        return ok, problem.linearise(ok, [np.zeros(c.size) for c in ok], joint=True) if ok else []


def _valid(problem: Problem, fit: Fit, failed: dict[str, str]) -> bool:
    """An exact fit (linear, or refined) whose parameters leave the catalogue's ranges, or that the records cannot
    reveal at its values (`FitSpec.reveals`), fails, with the reason."""
    if not fit.exact:
        return True
    try:
        fit.candidate.settings(fit.z)
    except InputError as exc:
        failed[fit.candidate.label] = f"the fit leaves the catalogue's range: {_reason(exc)}"
        return False
    pred = problem.predictor
    for m, values in zip(fit.candidate.members, fit.candidate.values(fit.z), strict=True):
        if m.effect.fit.reveals and (why := m.effect.fit.reveals(pred.arm, pred.modes, values)):
            failed[fit.candidate.label] = f"the records cannot reveal it: {why}"
            return False
    return True


def _refine(problem: Problem, failed: dict[str, str], cand: Candidate, start: np.ndarray | None = None,
            reference: np.ndarray | None = None, stats: Stats | None = None) -> Fit | None:
    """`Problem.refine`, or None with the reason in `failed` if it fails or diverges."""
    try:
        fit = problem.refine(cand, start, reference, stats)
    except FIT_ERRORS as exc:
        failed[cand.label] = f"the Gauss-Newton fit failed: {_reason(exc)}"
        return None
    if not (math.isfinite(fit.rss) and math.isfinite(fit.cv)):
        failed[cand.label] = "the Gauss-Newton fit diverged"
        return None
    return fit if _valid(problem, fit, failed) else None


def rank(problem: Problem, candidates: Sequence[Candidate], skipped: Mapping[str, str],
         leaves: Callable[[Fit | None], bool] | None = None) -> Ranking:
    """Fit every candidate alone (the screen, linearised at the effect's absence; the promising nonlinear ones
    then refined on the exact prediction); then, where the best single (or no effect, None) `leaves` a
    significant and material residual, pairs, and where the best pair still does, triples. The answer by
    held-out error and significance, a combination only where it beats each of its parts beyond their noise
    (parsimony on held-out data). A candidate whose fit fails is left out alone (`Ranking.failed`)."""
    say = problem.progress
    leaves = leaves or (lambda fit: False)
    failed: dict[str, str] = {}
    say(f"  screening {len(candidates)} candidates on {int(problem.keep.sum())} windows ...")
    cands, stats = _screen(problem, candidates, failed)
    screened = {id(c): st for c, st in zip(cands, stats, strict=True)}
    fits = [problem.score(c, st) for c, st in zip(cands, stats, strict=True)]
    limits = detection_limits(problem, cands, stats, max(GAIN_MIN, MIN_FRACTION * problem.excess))
    promising, seen = [], set()
    for f in sorted((f for f in fits if not f.candidate.linear and f.gain > 0), key=lambda f: -f.gain):
        restarts = any(m.effect.fit.start for m in f.candidate.members)
        if len(promising) < REFINE and not (restarts and f.candidate.name in seen):  # one grid value first
            promising.append(f)
            seen.add(f.candidate.name)
    # an effect that starts away from z = 0 (FitSpec.start) is screened where it is least like itself, so the
    # screen cannot rank its grid values: all of them are refined, once the one the screen put first has shown
    # a gain worth it (GAIN_MIN: on a clean record the other grid values cost seconds for nothing)
    restart = {f.candidate.name for f in promising if any(m.effect.fit.start for m in f.candidate.members)}
    if promising:
        say(f"  refining {', '.join(f.candidate.label for f in promising)} by Gauss-Newton on the prediction ...")
    arm = problem.predictor.arm

    def refined_fit(f: Fit) -> Fit | None:
        start = f.candidate.start(arm)
        return _refine(problem, failed, f.candidate, start, stats=None if np.any(start) else f.stats)

    refined = {id(f): refined_fit(f) for f in promising}
    rest = [f for f in fits if f.candidate.name in restart and id(f) not in refined
            and any(r is not None and r.candidate.name == f.candidate.name and r.gain >= GAIN_MIN
                    for r in refined.values())]
    if rest:
        say(f"  refining the other grid values: {', '.join(f.candidate.label for f in rest)} ...")
    refined.update({id(f): refined_fit(f) for f in rest})
    fits = [refined.get(id(f), f) for f in fits]
    # the screen of an effect that starts away from z = 0 says nothing of its gain (nor of its detection limit):
    # only its refined grid values stay in the ranking
    fits = [f for f in fits if f is not None and (f.exact or not any(m.effect.fit.start for m in f.candidate.members))
            and _valid(problem, f, failed)]
    if not fits:
        return Ranking((), (), None, problem.excess, 0, skipped, failed, {}, limits)
    excluded = problem.exclude_unexplained(fits)
    if excluded:
        say(f"  {excluded} window(s) explained by no candidate set aside")
        fits = [problem.score(f.candidate, f.stats, refined=f.exact and not f.candidate.linear) for f in fits]
    best: dict[str, Fit] = {}
    for f in sorted(fits, key=lambda f: -f.gain):
        best.setdefault(f.candidate.name, f)
    singles_ = tuple(best.values())
    excess = problem.excess
    top = singles_[0]
    lone = significant(top, excess)
    if lone:
        simpler = [f for f in singles_[1:] if f.candidate.parameters < top.candidate.parameters
                   and f.gain >= (1 - SIMPLER) * top.gain and significant(f, excess)]
        if simpler:
            top = simpler[0]
            singles_ = (top,) + tuple(f for f in singles_ if f is not top)
    chosen = top if lone else None
    base = top if lone else None
    if not leaves(top if lone else None):
        return Ranking(singles_, (), chosen, excess, excluded, skipped, failed, {}, limits)
    # pairs (then triples): screened on the joint normal equations, the best few refined
    pool = [f for f in singles_ if id(f.candidate) in screened]
    top_names = [f.candidate.name for f in pool if f.gain > 0][:PAIR_TOP]
    named = [f.candidate.name for f in pool if f.candidate.name in NAMED]
    by_name = {f.candidate.name: f for f in pool}
    combos = {tuple(sorted(p, key=[f.candidate.name for f in pool].index))
              for group in (top_names, named) for p in combinations(group, 2)}
    pairs, over = _combinations(problem, failed, [[by_name[n] for n in c] for c in combos])
    if pairs:
        say(f"  {len(combos)} pairs screened; refined: {', '.join(f.candidate.label for f in pairs)}")
    best_pair = _accepted(problem, pairs, over, base)
    found = list(pairs)
    if best_pair is not None:
        chosen = best_pair
        if leaves(best_pair):
            names = [m.effect.name for m in best_pair.candidate.members]
            third = [n for n in top_names + named if n not in names]
            combos3 = [[by_name[n] for n in names] + [by_name[t]] for t in dict.fromkeys(third)]
            triples, over3 = _combinations(problem, failed, combos3, best_pair)
            over.update(over3)
            found += triples
            if (best_triple := _accepted(problem, triples, over3, best_pair)) is not None:
                chosen = best_triple
    found.sort(key=lambda f: f.cv)
    return Ranking(singles_, tuple(found), chosen, excess, excluded, skipped, failed, over, limits)


def refit(problem: Problem, ranking: Ranking) -> Ranking:
    """The ranking with its answer refined again on `problem`, the same records with the channels' timing moved a
    little (`flexsym.studies.diagnose.diagnose`), from the answer's parameters; a combination's gains over the same
    part as before. The other entries stay as the search left them. A refit that fails keeps the answer (and says
    why in `failed`)."""
    fit, failed = ranking.chosen, dict(ranking.failed)
    part = ranking.over.get(id(fit))
    new = _refine(problem, failed, fit.candidate, fit.z, None if part is None else problem.fold_rss(part))
    if new is None:
        return replace(ranking, failed=failed)

    def swap(fits: Sequence[Fit]) -> tuple[Fit, ...]:
        return tuple(new if f is fit else f for f in fits)

    over = {id(new) if k == id(fit) else k: v for k, v in ranking.over.items()}
    return replace(ranking, singles=swap(ranking.singles), pairs=swap(ranking.pairs), chosen=new,
                   excess=problem.excess, failed=failed, over=over)


def _combinations(problem: Problem, failed: dict[str, str], groups: Sequence[Sequence[Fit]],
                  parent: Fit | None = None) -> tuple[list[Fit], dict[int, Fit]]:
    """Combinations of single fits, screened on the joint normal equations and the best REFINE_PAIRS refined
    from their parts' estimates; each scored against its best part (`parent` for triples: the pair), which is in
    the second value (id of the fit -> that part)."""
    screened = []
    for group in groups:
        cand = Candidate(tuple(m for f in group for m in f.candidate.members))
        try:
            screened.append((problem.screen_joint(cand, [f.candidate for f in group]), group))
        except FIT_ERRORS as exc:
            failed[cand.label] = f"the screen failed: {_reason(exc)}"
    screened.sort(key=lambda x: x[0].cv)
    out, over = [], {}
    for fit, group in screened[:REFINE_PAIRS]:
        ref = parent if parent is not None else min(group, key=lambda f: f.cv)
        reference = problem.fold_rss(ref)
        if fit.candidate.linear:
            done = problem.score(fit.candidate, fit.stats, reference)
            done = done if _valid(problem, done, failed) else None
        else:
            done = _refine(problem, failed, fit.candidate, np.concatenate([f.z for f in group]), reference)
        if done is not None:
            out.append(done)
            over[id(done)] = ref
    return out, over


def _accepted(problem: Problem, fits: Sequence[Fit], over: Mapping[int, Fit], base: Fit | None) -> Fit | None:
    """The combination with the least held-out error, if it beats its best part and `base` (the answer so far)
    beyond their noise: its gain over its best part significant (`significant`, against what that part leaves)
    and its held-out error below the base's (`beats`)."""
    dof = float(problem.dof[problem.keep].sum())
    for fit in sorted(fits, key=lambda f: f.cv):
        part = over[id(fit)]
        if not significant(fit, part.rss - dof):
            continue
        if base is not None and not beats(problem, fit, base):
            continue
        return fit
    return None


def beats(problem: Problem, fit: Fit, base: Fit) -> bool:
    """Whether a fit's held-out error is below the base's beyond their noise: lower in every fold by a fair share
    of what the base leaves there (MIN_FRACTION of its excess over the fold's degrees of freedom, and FOLD_CLEAR
    at least: each fold is a test of its own, on data neither was fitted to), or lower in sum by more than the
    spread of the per-fold differences (`held_out_noise`). The spread is the noise where the folds disagree; where
    every move is better by its share it is the moves' different sizes (a short slew shows a delay less than a
    long one), and taken as noise it would veto the answer every fold confirms. A share, not a fixed margin: an
    effect that only soaks up some of what a poorly fitted one leaves is better in every fold too."""
    d = base.fold_cv - fit.fold_cv
    dof = np.array([problem.dof[problem.keep & (problem.folds == f)].sum() for f in range(len(d))])
    every = np.all(d > np.maximum(FOLD_CLEAR, MIN_FRACTION * (base.fold_cv - dof)))
    return bool(every) or fit.cv < base.cv - held_out_noise(d)


def held_out_noise(fold_difference: np.ndarray) -> float:
    """The noise of a difference of held-out errors summed over folds: HELD_OUT_K standard errors of the sum,
    from the spread of the per-fold differences (the record's own noise; zero with one fold)."""
    n = len(fold_difference)
    if n < 2:
        return 0.0
    return HELD_OUT_K * float(np.std(fold_difference, ddof=1)) * math.sqrt(n)


def detection_limits(problem: Problem, cands: Sequence[Candidate], stats: Sequence[Stats], threshold: float
                     ) -> dict[str, dict]:
    """Per effect class, the smallest size this record could have revealed: the size along the effect's
    least-seen direction (at its absence, the linearised normal equations of the screen, G) whose held-out
    gain z'Gz - p reaches `threshold` (GAIN_MIN, or MIN_FRACTION of the residual above the floor where the
    declared arm leaves more: what `significant` asks), in its own parameter's units; over the grid values
    (mode, Stribeck velocity), the smallest, with the value it is at. `limit` is the parameter's value there,
    `absent` its value without the effect. None for an effect whose fit starts away from its absence
    (`FitSpec.start`), where the linearisation says nothing of its size."""
    out: dict[str, dict] = {}
    keep = problem.keep
    for c, st in zip(cands, stats, strict=True):
        (m,) = c.members
        if m.effect.fit.start:  # screened where it is least like itself (a mode from infinity): no linear limit
            continue
        sc = c.scale()
        G = st.G[keep].sum(0) * np.outer(sc, sc)
        # coordinates that do nothing at the effect's absence (a Stribeck velocity without its excess) are no
        # size of it
        on = np.diag(G) > 1e-9 * max(float(np.diag(G).max()), 1e-300)
        if not on.any():
            continue
        lam, V = np.linalg.eigh(G[np.ix_(on, on)])
        if not lam[0] > 0:
            continue
        v = np.zeros(c.size)
        v[on] = V[:, 0] * math.sqrt((threshold + on.sum()) / lam[0])
        v *= sc
        if c.lower()[np.abs(v).argmax()] == 0.0:  # a delay, a mass: the physical side
            v = np.abs(v)
        try:
            z0 = m.effect.fit.values(tuple(np.zeros(c.size)), m.given)
            z1 = m.effect.fit.values(tuple(v), m.given)
        except ArithmeticError:  # far beyond any size the catalogue allows
            continue
        keys = [k for k in z1 if k not in m.effect.fit.grid and k != "phase" and z1[k] != z0.get(k)]
        if not keys:
            continue
        key = keys[0]
        param = m.effect.param(key)
        size = abs(z1[key] - z0[key]) if math.isfinite(z0[key]) else abs(z1[key])
        if param is not None and not param.lo <= z1[key] <= param.hi:
            continue  # the record could not reveal it at any size the catalogue allows
        entry = {"parameter": key, "absent": z0[key], "limit": z1[key], "size": size,
                 "unit": param.unit if param else "-",
                 **({"at": {k: m.given[k] for k in m.effect.fit.grid}} if m.effect.fit.grid else {})}
        if m.effect.name not in out or size < out[m.effect.name]["size"]:
            out[m.effect.name] = entry
    return out


def prepare(records, predictor: Predictor, progress: Callable[[str], None] | None = None,
            timing: Sequence[Mapping[str, float]] | None = None) -> Problem:
    return Problem(predictor, [measured(r, i) for i, r in enumerate(records)], progress, timing)


def _perturbed(cand: Candidate, z: np.ndarray, h: np.ndarray) -> list[tuple[EffectSetting, ...]]:
    """The candidate's settings at z + h_i e_i for each coordinate i, the finite-difference points of its Jacobian;
    where z + h_i e_i leaves the catalogue's range the step goes the other way (h_i is negated in place)."""
    specs = []
    for i in range(len(z)):
        try:
            specs.append(cand.settings(z + h[i] * np.eye(len(z))[i]))
        except InputError:  # at the edge of the catalogue's range: the other side
            h[i] = -h[i]
            specs.append(cand.settings(z + h[i] * np.eye(len(z))[i]))
    return specs
