"""Discovery: the residual torque as a sparse sum of library terms, when the catalogue names nothing (diagnosis,
after the evidence).

The library (`flexsym.studies.diagnose.evidence`: position harmonics, speed and acceleration terms, the commanded torque
and delayed copies) enters through its normal equations per sliding window, G_j = A_j'A_j, g_j = A_j'r_j,
s_j = r_j'r_j of the projected responses A_j and the residual r_j in noise units. Summed over windows,
(G, g) is a least-squares problem in the coefficients c: RSS(c) = s - 2 c'g + c'G c.

* Lasso. The columns are scaled to unit norm (G_ii = 1), and the lasso's whole path is computed by least
  angle regression on the Gram matrix (scikit-learn's `lars_path_gram`, method "lasso"): the normal equations
  are sufficient statistics for it, so the stacked projected responses are never formed. LARS is exact where
  the terms are nearly collinear (the torque and its copies one tick late); coordinate descent on the
  Cholesky factor of G did not converge there (duality gaps 2-20 times its tolerance).
* Penalty by held-out windows: the folds of `flexsym.studies.diagnose.fit.Problem`. For each penalty on a path from
  the largest useful one down, each fold's lasso (on the other folds, the penalty scaled by their share of the
  windows) selects terms, the selected terms are refitted by least squares there, and the fold's RSS is
  scored; supports larger than MAX_TERMS count as no fit. The penalty with the least held-out RSS is taken,
  the lasso at that penalty on all windows selects the terms, and they are refitted by least squares. A term
  whose removal lowers the held-out gain by less than GAIN_MIN (the catalogue's smallest significant gain)
  is dropped, the weakest first: the lasso at the held-out optimum keeps a few terms that only fit noise.
* The answer is a `Discovery` only if, like an effect of the catalogue, it is significant
  (`flexsym.studies.diagnose.fit.significant`: held-out gain, support across folds) and removes at least MIN_SHARE of
  the residual above its floor ("a few terms explain most of it"). Whether it is kept is the diagnosis'
  never-worse rule: the held-out error of the windows and the replay error must both fall.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from flexsym.bench.effects import FRICTION_HARMONICS
from flexsym.files.armfile import TERM_UNITS, discovered_term
from flexsym.studies.diagnose.evidence import LibraryStats
from flexsym.studies.diagnose.fit import GAIN_MIN, Problem, significant

MAX_TERMS = 6  #: most terms a discovery may have
FRICTION_FAMILIES = ("sgn_sin", "sgn_cos")  #: the library's friction along the turn (`evidence.terms`)
MIN_SHARE = 0.5  #: smallest share of the residual above the floor (RSS - dof) the terms must remove
PENALTIES = 30  #: points on the lasso path
PATH_DEPTH = 1e-4  #: smallest penalty of the path over the largest
RIDGE = 1e-9  #: relative ridge of the least-squares refit (nearly collinear terms: the torque and its copies)
MAX_STEPS = 8 * MAX_TERMS  #: LARS steps at most (terms enter and leave the path)


@dataclass(frozen=True)
class Discovery:
    """Terms of the library found to explain the residual torque, with their least-squares coefficients."""

    terms: tuple[str, ...]
    coefficients: tuple[float, ...]  #: each term's, in its unit (`units`)
    rss: float  #: in-sample RSS of the sliding windows with the terms (noise units)
    rss_before: float  #: without them
    fold_gain: np.ndarray  #: per fold: held-out RSS without the terms minus with them
    share: float  #: of the residual above the floor (RSS - dof of all kept windows) the terms remove
    penalty: float  #: the lasso's, relative to the largest useful one
    significant: bool = False  #: by the rule of `flexsym.studies.diagnose.fit.significant`, and share >= MIN_SHARE

    @property
    def gain(self) -> float:
        """Held-out gain over no effect, noise units."""
        return float(self.fold_gain.sum())

    @property
    def units(self) -> tuple[str, ...]:
        return tuple(TERM_UNITS[discovered_term(t)[0]] for t in self.terms)

    @property
    def values(self) -> dict[str, float]:
        """The [effects.discovered] table: term -> coefficient."""
        return dict(zip(self.terms, self.coefficients, strict=True))

    def friction_along_the_turn(self, Fs: float) -> list[dict[str, float]]:
        """The friction harmonics found, in the catalogue's form (position_dependent_friction: a, phase, k): the
        pair c_cos sgn(theta') cos(k theta) + c_sin sgn(theta') sin(k theta) is the friction change
        -Fs a sgn(theta') cos(k theta - phase) of a Coulomb level Fs (N m; a is None without one)."""
        pairs: dict[float, list[float]] = {}
        for t, c in self.values.items():
            family, k = discovered_term(t)
            if family in FRICTION_FAMILIES:
                pairs.setdefault(k, [0.0, 0.0])[family == "sgn_sin"] = c
        return [{"k": k, "amplitude": math.hypot(cc, cs), "a": math.hypot(cc, cs) / Fs if Fs > 0 else None,
                 "phase": math.atan2(-cs, -cc)} for k, (cc, cs) in sorted(pairs.items())]


def _rss(G: np.ndarray, g: np.ndarray, s: float, c: np.ndarray) -> float:
    return float(s - 2 * c @ g + c @ G @ c)


def _refit(G: np.ndarray, g: np.ndarray, support: np.ndarray) -> np.ndarray:
    """Least squares on the columns in `support`, zero elsewhere."""
    c = np.zeros(len(g))
    if support.any():
        Gs = G[np.ix_(support, support)]
        c[support] = np.linalg.lstsq(Gs + RIDGE * np.trace(Gs) / len(Gs) * np.eye(len(Gs)), g[support],
                                     rcond=None)[0]
    return c


def _supports(G: np.ndarray, g: np.ndarray, n: int, penalties: np.ndarray) -> np.ndarray:
    """The lasso's supports (penalties, p) on normal equations of n windows: the exact path by LARS on the Gram
    matrix (module docstring), its coefficients interpolated at the penalties (linear between the path's knots);
    below the end of a path cut at MAX_STEPS every term counts as selected."""
    from sklearn.linear_model import lars_path_gram  # only when discovery runs: `import flexsym` stays light

    alphas, _, coefs = lars_path_gram(g, G, n_samples=n, method="lasso", alpha_min=float(penalties.min()),
                                      max_iter=MAX_STEPS)
    out = np.ones((len(penalties), len(g)), dtype=bool)
    for i, a in enumerate(penalties):
        if a < alphas[-1]:
            continue
        k = min(int(np.searchsorted(-alphas, -a, side="right")) - 1, len(alphas) - 2)
        if k < 0:
            out[i] = coefs[:, 0] != 0
            continue
        w = (alphas[k] - a) / (alphas[k] - alphas[k + 1]) if alphas[k] > alphas[k + 1] else 1.0
        out[i] = np.abs((1 - w) * coefs[:, k] + w * coefs[:, k + 1]) > 0
    return out


def _held_out_path(Gw: np.ndarray, gw: np.ndarray, sw: np.ndarray, folds: np.ndarray, on: np.ndarray,
                   penalties: np.ndarray) -> np.ndarray:
    """Per penalty, the held-out RSS summed over folds of the lasso on the columns `on` (each fold's supports on the
    other folds, refitted there by least squares); inf from the first penalty whose support exceeds MAX_TERMS."""
    cv = np.zeros(len(penalties))
    for f in np.unique(folds):
        held = folds == f
        Gt, gt = Gw[~held].sum(0), gw[~held].sum(0)
        Go, go, so = Gw[held].sum(0), gw[held].sum(0), float(sw[held].sum())
        paths = np.zeros((len(penalties), len(on)), dtype=bool)
        paths[:, on] = _supports(Gt[np.ix_(on, on)], gt[on], int((~held).sum()), penalties)
        for i, sup in enumerate(paths):
            if sup.sum() > MAX_TERMS:
                cv[i:] = np.inf  # deeper penalties select more
                break
            cv[i] += _rss(Go, go, so, _refit(Gt, gt, sup))
    return cv


def discover_terms(problem: Problem, lib: LibraryStats) -> Discovery | None:
    """The sparse fit of the library to the residual (module docstring); None if no column has a response."""
    scale = np.sqrt(np.einsum("jii->i", lib.G).clip(min=0.0))
    cols = scale > 1e-12 * scale.max() if scale.size and scale.max() > 0 else np.zeros(len(scale), dtype=bool)
    parsed = [discovered_term(n) for n in lib.names]
    friction = np.array([f in FRICTION_FAMILIES for f, _ in parsed])
    twins = np.array([f in ("sin", "cos") and k in FRICTION_HARMONICS for f, k in parsed])
    if len({problem.windows[j].sign for j in lib.index}) < 2:
        # every window slides one way: there friction along the turn, sgn(theta') sin(k theta), is the position
        # harmonic sin(k theta) itself, which is the simpler name of it (slews both ways tell them apart)
        cols &= ~friction
    if not cols.any():
        return None
    d = scale[cols]
    Gw = lib.G[:, cols][:, :, cols] / np.outer(d, d)[None]
    gw = lib.g[:, cols] / d[None]
    folds = problem.folds[lib.index]
    G, g, s = Gw.sum(0), gw.sum(0), float(lib.s.sum())
    top = float(np.max(np.abs(g))) / len(folds)  # the smallest penalty that selects nothing (sklearn's scaling)
    rel = np.geomspace(1.0, PATH_DEPTH, PENALTIES)
    # The position dependence at the catalogue's harmonics in one form or the other: a torque of the angle
    # (cogging, gravity) or friction along the turn. Held out by move, a fold that trains on one direction cannot
    # tell the two apart, and the lasso would split the torque between them; which form predicts the other
    # direction is what the held-out error decides.
    forms = [~friction[cols]] + ([~twins[cols]] if friction[cols].any() else [])
    cvs = [_held_out_path(Gw, gw, lib.s, folds, on, top * rel) for on in forms]
    form, best = np.unravel_index(int(np.argmin(np.array(cvs))), (len(forms), PENALTIES))
    on = forms[form]
    sup = np.zeros(len(on), dtype=bool)
    sup[on] = _supports(G[np.ix_(on, on)], g[on], len(folds), top * rel)[best]
    if not sup.any() or sup.sum() > MAX_TERMS:
        return None

    def fold_gains(support: np.ndarray) -> np.ndarray:
        """Per fold: held-out RSS without the terms minus with them refitted on the other folds."""
        out = []
        for f in range(int(problem.folds.max()) + 1):
            held = folds == f
            so = float(lib.s[held].sum())
            ct = _refit(Gw[~held].sum(0), gw[~held].sum(0), support)
            out.append(so - _rss(Gw[held].sum(0), gw[held].sum(0), so, ct))
        return np.array(out)

    gains = fold_gains(sup)
    while sup.sum() > 1:  # a term that adds less than GAIN_MIN to the held-out gain is noise fitted
        drops = []
        for i in np.flatnonzero(sup):
            fewer = sup.copy()
            fewer[i] = False
            drops.append((gains.sum() - (fg := fold_gains(fewer)).sum(), i, fg))
        loss, i, fg = min(drops, key=lambda x: x[0])
        if loss >= GAIN_MIN:
            break
        sup[i], gains = False, fg
    c = _refit(G, g, sup)
    rss = _rss(G, g, s, c)
    excess = problem.excess
    names = [n for n, k in zip(lib.names, cols, strict=True) if k]
    chosen = np.flatnonzero(sup)
    found = Discovery(tuple(names[i] for i in chosen), tuple(float(c[i] / d[i]) for i in chosen), rss, s,
                      gains, (s - rss) / excess if excess > 0 else 0.0, float(rel[best]))
    # the catalogue's significance rule reads only gain and fold_gain, which a Discovery has too
    return replace(found, significant=significant(found, excess) and found.share >= MIN_SHARE)  # type: ignore[arg-type]
