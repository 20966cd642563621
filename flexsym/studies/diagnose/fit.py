"""Fitting the catalogue's effects to records and choosing among them (diagnosis, step 2).

Everything is measured in the windows of `flexsym.studies.diagnose.predict`, after the re-initialisation there
(a projection), in units of each channel's noise: theta_c by its quantisation q/sqrt(12), the link's signals
by the scatter of the residual's second difference (white noise passes it, the smooth residual an effect
leaves does not). The residual sum of squares in these units is a chi-square-like quantity, RSS.

* Fit. An effect enters through its fit coordinates z (`flexsym.bench.effects.FitSpec`, zero: absent). The
  Jacobian of the projected residual is taken by finite differences of the whole prediction; linear effects
  are solved in one step, the others by Gauss-Newton with step halving. Parameters on a grid (a Stribeck
  velocity, which mode) are profiled: each value is a candidate of its own and the best is kept.
* Criterion: held-out error. The windows are dealt into FOLDS folds; each fold's RSS is that of the fit to
  the other folds. An effect's score is how much held-out RSS it removes compared with no effect; a
  parameter that only fits noise removes less from held-out data than it costs there, so the score pays for
  parameter count. Windows are HORIZON s long and re-initialised, so folds are nearly independent; the
  per-fold gains show whether the gain comes from the data at large or from one stretch of it.
* Significance: the held-out gain must be at least GAIN_MIN; clearly positive in at least MIN_SUPPORT folds
  (an effect seen in one window is an accident) and clearly negative in at most MAX_AGAINST of them (folds
  where the effect does not show, e.g. a Stribeck curve in the fast windows, gain nothing and count neither
  way); and the effect must remove at least MIN_FRACTION of the residual above the noise floor, so that a
  slightly imperfect model (the record of a real arm) is not explained by whichever effect soaks up most.
* Fewer parameters: a significant effect with fewer parameters (fitted and profiled) whose held-out gain is
  within SIMPLER of the best's explains as well and is the answer: a beam stiffer by 6 % moves every mode,
  which `beam_stiffness` says with one factor and `modal_frequency` with a mode and a factor.
* Stuck windows that no candidate and no-effect explain (RSS per degree of freedom above RHO_MAX for all) are
  set aside: a joint that slips by less than a count inside a stuck window changes the link's boundary
  condition there, which no effect of the catalogue describes.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from itertools import product

import numpy as np

from flexsym.bench.effects import EFFECTS, Effect, EffectSetting, setting
from flexsym.errors import InputError
from flexsym.model.arm import Arm
from flexsym.studies.diagnose.predict import Predictor, Scenario
from flexsym.studies.diagnose.schedule import HORIZON, Measured, Window, measured, windows

FOLDS = 8
GAIN_MIN = 25.0  #: smallest held-out gain of a significant effect, noise units
FOLD_CLEAR = GAIN_MIN / 2  #: a fold's gain is clearly positive (or negative) beyond this
MIN_SUPPORT = 2  #: folds whose gain must be clearly positive (an effect seen in one window is an accident)
MAX_AGAINST = 0.25  #: share of the folds whose gain may be clearly negative
MIN_FRACTION = 0.2  #: smallest share of the excess residual (RSS - dof) an effect must remove
RHO_MAX = 1.5  #: RSS per degree of freedom above which a window is unexplained
MAX_UNEXPLAINED = 0.25  #: at most this share of the windows is set aside as unexplained
GN_ITERATIONS = 8
TRUST = 10.0  #: a nonlinear candidate's step is at most this many times its coordinates' scale
REFINE = 4  #: the most promising this many nonlinear candidates are refined
PAIRS_FROM = 4  #: the best single effect is paired with the next ones up to this rank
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


def singles(arm: Arm, names: Sequence[str] | None = None) -> tuple[list[Candidate], dict[str, str]]:
    """The candidates of the catalogue for an arm (one per grid value), and those skipped with the reason:
    effects the arm file already declares, or that cannot apply to it, are not candidates."""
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
        fixed = effect.fit.fixed(arm) if effect.fit.fixed else {}
        grids = [dict(zip(effect.fit.grid, vals, strict=True)) for vals in product(*effect.fit.grid.values())]
        out += [Candidate((Member(effect, {**fixed, **g}),)) for g in grids]
    return out, skipped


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

    @property
    def gain(self) -> float:
        return float(self.fold_gain.sum())



class Problem:
    """Records, their windows and the declared arm's predictor: evaluates projected residuals of scenarios."""

    def __init__(self, predictor: Predictor, meas: Sequence[Measured],
                 progress: Callable[[str], None] | None = None):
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
        self.folds = np.arange(len(self.windows)) % min(FOLDS, len(self.windows))
        self.keep = np.ones(len(self.windows), dtype=bool)
        self.r0 = self.project([()])[0]
        self.encoder_offset = self._encoder_offsets()
        if any(self.encoder_offset):
            self.meas = tuple(replace(m, y=m.y - o * (np.array(m.channels) == "theta_c"))
                              for m, o in zip(self.meas, self.encoder_offset, strict=True))
            self.r0 = self.project([()])[0]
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

    def _encoder_offsets(self) -> tuple[float, ...]:
        """Per record, the encoder's zero against the link's angle sensor (rad), fitted to the sliding windows of
        the declared arm: one constant on theta_c. An encoder that counts whole steps reads q/2 low on average
        (one that rounds, 0), which the state fit in each window cannot take up where theta_t sees the same angle:
        left in, it shows as a residual of 1.4 times the floor in theta_c and 1.2 in theta_t. 0 for records
        without an angle sensor on the link, where the state fit takes it up."""
        out = []
        for m in self.meas:
            num = den = 0.0
            sc = self.predictor.scenario(m, ())
            for j, w in enumerate(self.windows):
                if w.record != m.index or not w.sign:
                    continue
                used = self.used(m, w)
                e = np.zeros((w.stop - w.start, len(used)))
                e[:, used.index(m.channels.index("theta_c"))] = 1.0 / self.sigma["theta_c"]
                e = e.reshape(-1)
                U = self.basis(w, sc)
                pe = e - U @ (U.T @ e)
                num, den = num + pe @ self.r0[j], den + pe @ pe
            scale = sum(w.stop - w.start for w in self.windows if w.record == m.index and w.sign)
            out.append(num / den if den > 1e-9 * scale / self.sigma["theta_c"] ** 2 else 0.0)
        return tuple(out)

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

    def project(self, specs: Sequence[Sequence[EffectSetting]]) -> list[list[np.ndarray]]:
        """For each tuple of extra effects: the projected, weighted residual of every window.

        The projection removes the free responses of the window's model, so what is left of a prediction is its
        response to the window's own torques (`Predictor.window_responses`), and of a stuck window, where the
        torque does not reach the clamped link, nothing: there the residual is the projected measurement."""
        out: list[list[np.ndarray]] = [[] for _ in specs]
        for m in self.meas:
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
                  at: Sequence[list[np.ndarray] | None] | None = None) -> list[Stats]:
        """Normal equations of each candidate linearised at its z, by finite differences of the prediction; all
        in one evaluation, so that runs sharing tick matrices share a pass. `at` may give a candidate's
        projected residual at its z where it is known already (`residuals`); at z = 0 the effect is absent and
        the residual is the declared arm's, r0."""
        specs, steps, known = [], [], []
        for k, (c, z) in enumerate(zip(cands, zs, strict=True)):
            h = c.scale() * (1.0 if c.linear else 0.1)
            r = at[k] if at is not None else None
            known.append(r if r is not None else self.r0 if not np.any(z) else None)
            if known[-1] is None:
                specs.append(c.settings(z))
            for i in range(len(z)):
                try:
                    specs.append(c.settings(z + h[i] * np.eye(len(z))[i]))
                except InputError:  # at the edge of the catalogue's range: the other side
                    h[i] = -h[i]
                    specs.append(c.settings(z + h[i] * np.eye(len(z))[i]))
            steps.append(h)
        res = self.project(specs)
        out, i = [], 0
        for z, h, r in zip(zs, steps, known, strict=True):
            if r is None:
                r, i = res[i], i + 1
            fd = res[i : i + len(z)]
            i += len(z)
            A = [np.column_stack([-(fd[k][j] - r[j]) / h[k] for k in range(len(z))]) for j in range(len(r))]
            out.append(Stats(z, np.array([a.T @ a for a in A]),
                             np.array([a.T @ rj for a, rj in zip(A, r, strict=True)]), np.array([rj @ rj for rj in r])))
        return out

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
                   refined or cand.linear)

    def fold_rss_none(self) -> np.ndarray:
        return np.array([self.s0[self.keep & (self.folds == f)].sum() for f in range(self.folds.max() + 1)])

    def fold_rss(self, fit: Fit) -> np.ndarray:
        """Held-out RSS per fold of a fit scored against no effect."""
        return self.fold_rss_none() - fit.fold_gain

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
    pairs: tuple[Fit, ...]  #: pairs of the best singles, best first (gains over the best single)
    chosen: Fit | None  #: None: no effect is significant
    excess: float  #: RSS - dof without an effect over the kept windows (noise units)
    excluded: int  #: windows set aside as unexplained
    skipped: Mapping[str, str]  #: effects not tried, and why


def rank(problem: Problem, candidates: Sequence[Candidate], skipped: Mapping[str, str]) -> Ranking:
    """Fit every candidate alone (the screen, linearised at the effect's absence; the promising nonlinear ones
    then refined on the exact prediction), then pairs of the best; choose by held-out gain and significance."""
    say = problem.progress
    say(f"  screening {len(candidates)} candidates on {int(problem.keep.sum())} windows ...")
    stats = problem.linearise(candidates, [np.zeros(c.size) for c in candidates])
    fits = [problem.score(c, st) for c, st in zip(candidates, stats, strict=True)]
    promising = sorted((f for f in fits if not f.candidate.linear and f.gain > 0), key=lambda f: -f.gain)[:REFINE]
    # an effect that starts away from z = 0 (FitSpec.start) is screened where it is least like itself, so the
    # screen cannot rank its grid values: all of them are refined
    restart = {f.candidate.name for f in promising if any(m.effect.fit.start for m in f.candidate.members)}
    chosen_ids = {id(f) for f in promising}
    promising += [f for f in fits if f.candidate.name in restart and id(f) not in chosen_ids]
    if promising:
        say(f"  refining {', '.join(f.candidate.label for f in promising)} by Gauss-Newton on the prediction ...")
    arm = problem.predictor.arm
    refined = {id(f): problem.refine(f.candidate, start, stats=None if np.any(start) else f.stats)
               for f in promising for start in [f.candidate.start(arm)]}
    fits = [refined.get(id(f), f) for f in fits]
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
    if not significant(top, excess):
        return Ranking(singles_, (), None, excess, excluded, skipped)
    simpler = [f for f in singles_[1:] if f.candidate.parameters < top.candidate.parameters
               and f.gain >= (1 - SIMPLER) * top.gain and significant(f, excess)]
    if simpler:
        top = simpler[0]
        singles_ = (top,) + tuple(f for f in singles_ if f is not top)
    reference = problem.fold_rss(top)
    chosen, rest = top, top.rss - float(problem.dof[problem.keep].sum())
    partners = [f for f in singles_[1:PAIRS_FROM] if f.gain > 0]
    if partners:
        say(f"  pairing {top.candidate.label} with {', '.join(f.candidate.label for f in partners)} ...")
    pair_fits = []
    for other in partners:
        cand = Candidate(top.candidate.members + other.candidate.members)
        try:
            pair_fits.append(problem.refine(cand, np.concatenate([top.z, other.z]), reference))
        except InputError:  # the pair leaves the catalogue's ranges
            continue
    pair_fits.sort(key=lambda f: -f.gain)
    if pair_fits and significant(pair_fits[0], rest):
        chosen = pair_fits[0]
    return Ranking(singles_, tuple(pair_fits), chosen, excess, excluded, skipped)


def prepare(records, predictor: Predictor, progress: Callable[[str], None] | None = None) -> Problem:
    return Problem(predictor, [measured(r, i) for i, r in enumerate(records)], progress)
