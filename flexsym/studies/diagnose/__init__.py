"""Diagnosis: from records to the effect the arm file lacks, the augmented arm file, and the error before and
after (the loop the paper closed by hand when it traced the residual joint error of its Fig. 5a to friction
that varies along a turn).

The stages, one module each, data flowing one way:

* `schedule`: each record's stick-slip schedule, read from the encoder, and the windows where it is certain;
* `predict`: the declared arm predicts each record from its recorded torque on that schedule, re-initialised
  in every window of 0.2 s (why: its docstring);
* `analysis`: the residual, its spectrum and its correlations by motion phase;
* `fit`: first the acquisition (each record's encoder zero and link channels' sample timing, fitted and taken
  out: traits of the data acquisition, not of the arm); then every effect of the catalogue
  (`flexsym.bench.effects`) fitted alone and scored on held-out data (leave one move out where there are two
  moves or more), then, where the best leaves a significant and material residual, pairs and triples, each
  kept only where it beats its parts beyond their noise; of effects that explain the windows alike the one
  with fewer parameters (a stiffer beam, not one mode's frequency); a candidate whose fit fails is dropped
  alone, into `rejected` with its reason; and the detection limits (what the records could have revealed);
* `loop`: the augmented arm file, the compensated feedforward, the record replayed and a fresh simulated
  experiment, before and after;
* never worse: the answer is kept only if it does not raise the held-out error of the windows beyond its noise
  (the spread of the folds) nor the replay error beyond the replay's own noise band (`_Band`: an open-loop
  replay of a closed-loop record drifts with the friction); otherwise it is reported under `rejected`, with its
  numbers and the reason, and the declared arm is handed back;
* no partial answers: an answer (catalogued or discovered) that leaves a significant and material residual must have
  removed most of the residual above the floor (EXPLAINED_MIN); otherwise it is rejected the same way, since an
  effect that only accounts for part of what is wrong (a torque dead zone as a torque gain) is a confident wrong
  name;
* `evidence`: when no effect is kept, the residual against the noise and quantisation floor of the records
  themselves, and its materiality (rad of joint and tip angle above the floor, against a tolerance):
  `unexplained` if it is significant *and* material (with what it looks like), `none` if not;
* `discover`: when it is significant and material and no effect of the catalogue is kept, a sparse regression of the
  residual torque on the library of terms; a few terms that explain most of it, kept by the same never-worse rule,
  are the answer `discovered` (an [effects.discovered] table of the terms and their coefficients).

`diagnose(records, arm)` strings them together; `as_dict` is what `flexsym diagnose --json` prints, `report`
the Markdown report.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

from threadpoolctl import threadpool_limits

from flexsym.bench.effects import EffectSetting, setting
from flexsym.bench.experiment import Experiment, fresh_experiment
from flexsym.bench.laws import Move
from flexsym.errors import InputError
from flexsym.files.armfile import DISCOVERED
from flexsym.files.record import Record
from flexsym.model.arm import Arm
from flexsym.studies.dataquality import DataQuality
from flexsym.studies.dataquality import check_records as check_quality
from flexsym.studies.diagnose.analysis import Residual, residual
from flexsym.studies.diagnose.discover import Discovery, discover_terms
from flexsym.studies.diagnose.evidence import FloorTest, Materiality, evidence, floor_test, library_stats, materiality
from flexsym.studies.diagnose.fit import (
    Fit,
    Problem,
    Ranking,
    held_out_noise,
    observe,
    prepare,
    rank,
    refit,
    significant,
    singles,
    support,
)
from flexsym.studies.diagnose.loop import Replay, augmented_arm, default_move, replay_check
from flexsym.studies.diagnose.predict import PREDICTION_MODES, Predictor
from flexsym.studies.diagnose.schedule import HORIZON, check_records, unit

__all__ = ["Diagnosis", "Move", "as_dict", "diagnose", "report"]

TIE = 1e-3  #: held-out gains this close (relative) explain the windows alike
TIE_REPLAY = 0.2  #: replay errors this close (relative) do not tell the effects apart either
TIMING_ROUNDS = 4  #: searches again at most, as the channels' timing and the answer settle together
TIMING_MOVED = 0.01  #: ticks: a re-fit of the channels' timing that moves less (and within two standard errors) leaves
#: the search as it is: a mode's damping trades against a few hundredths of a tick, so a timing left where it took up
#: a missing damping biases the damping found
TIMING_SEARCH = 0.1  #: ticks: a timing that moves by less re-fits the answer's parameters with it (the effects the
#: search compares change by less than that moves them); a larger move searches again
REPLAY_BAND_FALLBACK = 0.01  #: without a detection limit for coulomb_friction, the band's move of the Coulomb
#: level as a share of the arm file's
EXPLAINED_MIN = 0.8  #: an answer that leaves a significant residual must have removed this share of the residual
#: sum of squares above the floor (fitted to all windows): in the 66-cell grid the catalogue's effects remove 0.87
#: or more of it (0.99 typically; 0.87 is a Stribeck curve of ratio 2.5, the fit leaving 5.5x the floor), on
#: the second bench torque_gain for a torque dead zone removes 0.69


@dataclass(frozen=True)
class Diagnosis:
    """What `diagnose` found, and the error before and after."""

    arm: Arm  #: as declared
    augmented: Arm  #: with the effect's [effects.NAME] table (the declared arm for `none`)
    ranking: Ranking
    settings: tuple[EffectSetting, ...]  #: the effect(s) found; empty for none
    problem: Problem
    before: Residual  #: residual of the declared arm
    after: Residual  #: residual with the effect (= before for none)
    replays: tuple[Replay, ...]
    experiment: Experiment | None
    ties: tuple[tuple[str, float], ...] = ()  #: effects the windows could not tell apart from the answer, with
    #: their replay error (rad); the answer is the one whose replay fits best
    ambiguous: bool = False  #: the replay could not tell them apart either
    rejected: tuple[dict[str, Any], ...] = ()  #: answers that would have made the model worse (module docstring)
    floor: FloorTest | None = None  #: the final model's residual against the floor
    evidence: dict[str, Any] | None = None  #: what the residual looks like, when no effect of the catalogue is kept
    held_out: tuple[float, float] = (math.nan, math.nan)  #: held-out RSS of the windows (noise units), before
    #: and after
    discovery: Discovery | None = None  #: the sparse fit of the library, when it was tried (kept or not)
    materiality: Materiality | None = None  #: what the final model leaves, in rad, against the tolerance
    replay_band: float | None = None  #: rad, the replay's own noise band, when it was needed (`_Band`)
    data_quality: tuple[DataQuality, ...] = ()  #: each record's (flexsym.studies.dataquality)

    @property
    def effect(self) -> str:
        if self.settings:
            return "+".join(s.name for s in self.settings)
        material = self.materiality is None or self.materiality.material
        return "unexplained" if self.floor is not None and self.floor.significant and material else "none"

    metric = ("RMS of theta_c(model) - theta_c(record) when each record's torque is replayed open loop on the bench "
              "of the arm (stick-slip, encoder; before: the declared arm, after: the augmented one), all records, rad")

    @property
    def error_before(self) -> float:
        return _replay_error(self.replays, "rms_before")

    @property
    def error_after(self) -> float:
        return _replay_error(self.replays, "rms_after")


def diagnose(records: Sequence[Record], arm: Arm, *, effects: Sequence[str] | None = None,
             move: Move | None = None, experiment: bool = True, materiality: float | None = None,
             progress: Callable[[str], None] | None = None) -> Diagnosis:
    """Diagnose records of one arm against its arm file (module docstring).

    `effects` limits the candidates (default: the whole catalogue, less what the arm declares; `discovered`
    among them: the sparse fit of the library); `move` is the fresh experiment's slew (default:
    `loop.default_move` of the first record); `experiment=False` leaves it out; `materiality` (rad) is the
    smallest residual that matters (default: `evidence.default_materiality`). InputError for records that
    cannot be diagnosed together (mixed rates or arms, too short, no motion) or when no candidate is left.

    BLAS runs on one thread meanwhile: the matrices are small (about 20 columns), and threads that spin for
    them on a busy machine cost more than they save (benchmarks/diagnose_speed.py times it).
    """
    if materiality is not None and not (math.isfinite(materiality) and materiality > 0):
        raise InputError(f"materiality={materiality!r}: must be a positive number of rad")
    with threadpool_limits(limits=1, user_api="blas"):
        return _diagnose(records, arm, effects, move, experiment, materiality, progress)


def _diagnose(records: Sequence[Record], arm: Arm, effects: Sequence[str] | None, move: Move | None,
              experiment: bool, tolerance: float | None, progress: Callable[[str], None] | None) -> Diagnosis:
    say = progress or (lambda line: None)
    check_records(records, arm)
    quality = check_quality(records, arm, required=("tau", "theta_c"), warn=say)  # broken channels out, or refused
    records = [q.record for q in quality]
    cands, skipped = singles(arm, None if effects is None else [n for n in effects if n != DISCOVERED],
                             observe(records))
    skipped.pop(DISCOVERED, None)  # not a catalogue fit: tried below
    discovering = (effects is None or DISCOVERED in effects) and DISCOVERED not in arm.effects
    if DISCOVERED in arm.effects:
        skipped[DISCOVERED] = "declared in the arm file already"
    if not cands and not discovering:
        why = "; ".join(f"{k}: {v}" for k, v in skipped.items())
        raise InputError(f"arm '{arm.name}': no candidate effect left to try ({why})")
    say(f"diagnosing {len(records)} record(s) against '{arm.name}' ({PREDICTION_MODES}-mode prediction) ...")
    problem = prepare(records, Predictor(arm), say)

    def leaves(fit: Fit | None) -> bool:
        """Whether a fit (None: the declared arm) leaves a significant and material residual."""
        if not floor_test(problem, None if fit is None else fit.rss).significant:
            return False
        res = residual(problem, fit.candidate.settings(fit.z) if fit else (), correlations=False)
        return materiality(problem, res.pieces, res.used, tolerance).material

    ranking = rank(problem, cands, skipped, leaves) if cands else Ranking((), (), None, problem.excess, 0, skipped)
    # the link channels' timing, fitted at the declared arm, re-fitted at the answer (next to its coordinates):
    # while it moves, the answer is sought again with it (a missing effect leaves a residual the timing absorbs,
    # and an effect fitted without the timing absorbs some of it: `Problem._acquisition`), TIMING_ROUNDS at most
    for _ in range(TIMING_ROUNDS):
        answer = ranking.chosen.candidate.settings(ranking.chosen.z) if ranking.chosen else ()
        timing, errors = problem.timing_at(answer, ranking.chosen)
        if not _moved(timing, problem.channel_timing, errors):
            break
        small = ranking.chosen is not None and not _moved(timing, problem.channel_timing, errors, TIMING_SEARCH)
        say("  the link channels' timing, re-fitted with the answer, moved: "
            + ("the answer re-fitted with it ..." if small else "the search again with it ..."))
        old, problem = problem, prepare(records, Predictor(arm), say, timing)
        problem.timing_error = errors
        if small:  # the same windows: those set aside stay aside
            problem.keep = old.keep.copy()
            ranking = refit(problem, ranking)
        else:
            ranking = (rank(problem, cands, skipped, leaves) if cands
                       else Ranking((), (), None, problem.excess, 0, skipped))
    before = residual(problem)
    mat_before = materiality(problem, before.pieces, before.used, tolerance)
    tol = mat_before.tolerance
    failed = tuple({"effect": k, "reason": v, "stage": "fit"} for k, v in ranking.failed.items())
    chosen, ties, ambiguous = _break_tie(records, arm, ranking, say)
    settings = chosen.candidate.settings(chosen.z) if chosen else ()
    say("  residual analysis ...")
    after = residual(problem, settings, correlations=False) if settings else before
    augmented = augmented_arm(arm, settings)
    say("  replaying the recorded torque on the declared and on the augmented arm ...")
    reps = tuple(replay_check(r, arm, augmented, PREDICTION_MODES) for r in records)
    held = (float(problem.fold_rss_none().sum()), chosen.cv if settings else math.nan)
    band = _Band(records, arm, ranking.limits)
    rejected = (_never_worse(chosen.candidate.name, settings, held, reps, band,
                             held_out_noise(problem.fold_rss_none() - chosen.fold_cv))
                if chosen and settings else ())
    if chosen and settings and not rejected:
        rejected = _partial(chosen.candidate.name, settings, held, reps, problem.excess,
                            floor_test(problem, chosen.rss), materiality(problem, after.pieces, after.used, tol))
    if rejected:
        say(f"  {rejected[0]['effect']} rejected: {rejected[0]['reason']}")
        settings, augmented, after = (), arm, before
        reps = _unchanged(reps)
    if not settings:
        held = (held[0], held[0])
    test = floor_test(problem, chosen.rss if settings else None)
    mat = materiality(problem, after.pieces, after.used, tol) if settings else mat_before
    ev, found = None, None
    if not settings:
        say("  the residual against the records' noise floor, and what it looks like ...")
        lib = library_stats(problem)
        ev = evidence(problem, lib, test, before.pieces, before.used, arm.J)
        if discovering and test.significant and mat.material:
            say("  no effect of the catalogue explains it: sparse regression on the library of terms ...")
            found = discover_terms(problem, lib)
        if found is not None and found.significant:
            disc = (setting(DISCOVERED, found.values, "diagnosis: discovered"),)
            say(f"  {len(found.terms)} term(s): {', '.join(found.terms)}; replaying the records with them ...")
            aug = augmented_arm(arm, disc)
            reps_d = tuple(replay_check(r, arm, aug, PREDICTION_MODES) for r in records)
            held_d = (held[0], held[0] - found.gain)
            left = floor_test(problem, test.rss - (found.rss_before - found.rss))
            after_d = residual(problem, disc, correlations=False)
            mat_d = materiality(problem, after_d.pieces, after_d.used, tol)
            worse = (_never_worse(DISCOVERED, disc, held_d, reps_d, band, held_out_noise(found.fold_gain))
                     or _partial(DISCOVERED, disc, held_d, reps_d, problem.excess, left, mat_d))
            if worse:
                say(f"  discovered rejected: {worse[0]['reason']}")
                rejected += worse
            else:
                settings, augmented, reps, held, after, mat = disc, aug, reps_d, held_d, after_d, mat_d
                test = left
    exp = None
    if experiment and settings:
        mv = move or default_move(records[0])
        say(f"  fresh experiment: {math.degrees(mv.theta_f - mv.theta_i):g} deg in {mv.T:g} s, {mv.controller}, "
            "planned with the declared and with the augmented arm ...")
        exp = fresh_experiment(arm, augmented, mv)
    return Diagnosis(arm, augmented, ranking, tuple(settings), problem, before, after, reps, exp, ties, ambiguous,
                     failed + rejected, test, ev, held, found, mat, band.value, quality)


def _moved(a: Sequence[Mapping[str, float]], b: Sequence[Mapping[str, float]],
           errors: Sequence[Mapping[str, float]], ticks: float = TIMING_MOVED) -> bool:
    """Whether two fits of the channels' timing differ in a channel by more than `ticks` and two standard errors
    of the fit (`errors`)."""
    return any(abs(x.get(c, 0.0) - y.get(c, 0.0)) > max(ticks, 2 * e.get(c, 0.0))
               for x, y, e in zip(a, b, errors, strict=True) for c in {*x, *y})


def _unchanged(reps: Sequence[Replay]) -> tuple[Replay, ...]:
    """The replays with the declared arm as the model after, too."""
    return tuple(replace(r, rms_after=r.rms_before, final_after=r.final_before, theta_after=r.theta_before)
                 for r in reps)


def _replay_error(reps: Sequence[Replay], attr: str) -> float:
    return math.sqrt(sum(getattr(r, attr) ** 2 * r.samples for r in reps) / sum(r.samples for r in reps))


class _Band:
    """The open-loop replay's own noise band (rad), made when first asked for: how much the replay error of the
    declared arm moves when its Coulomb level is moved by what the windows cannot see (the record's detection
    limit for coulomb_friction, both ways). An open-loop replay of a closed-loop record drifts with the friction,
    so a change of the replay error inside this band says nothing about an answer."""

    def __init__(self, records: Sequence[Record], arm: Arm, limits: Mapping[str, dict]):
        self.records, self.arm, self.limits = records, arm, limits
        self.value: float | None = None

    def __call__(self, reps: Sequence[Replay]) -> float:
        if self.value is None:
            limit = self.limits.get("coulomb_friction")
            delta = limit["size"] if limit else REPLAY_BAND_FALLBACK * self.arm.friction.Fs
            base = _replay_error(reps, "rms_before")
            spread = 0.0
            for sign in (1.0, -1.0):
                arm = augmented_arm(self.arm, (setting("coulomb_friction", {"delta": sign * delta}, "replay band"),))
                moved = [replay_check(r, self.arm, arm, PREDICTION_MODES) for r in self.records]
                spread = max(spread, abs(_replay_error(moved, "rms_after") - base))
            self.value = spread
        return self.value


def _never_worse(name: str, settings: Sequence[EffectSetting], held: tuple[float, float],
                 reps: Sequence[Replay], band: Callable[[Sequence[Replay]], float], held_noise: float
                 ) -> tuple[dict[str, Any], ...]:
    """The answer as a rejection if it raises the held-out error of the windows beyond its noise (the spread of
    the folds) or the replay error beyond the replay's own noise band (module docstring); () if not."""
    before, after = _replay_error(reps, "rms_before"), _replay_error(reps, "rms_after")
    reasons = []
    if not held[1] < held[0] + held_noise:
        reasons.append(f"the held-out error of the windows rises from {held[0]:.6g} to {held[1]:.6g} (noise units; "
                       f"its noise {held_noise:.3g})")
    if not after < before or not math.isfinite(after):
        width = band(reps) if math.isfinite(after) else 0.0
        if not after <= before + width:
            reasons.append(f"the replay error rises from {before:.4g} to {after:.4g} rad, beyond the replay's own "
                           f"noise band ({width:.3g} rad)")
    if not reasons:
        return ()
    return (_rejection(name, settings, held, reps, "; ".join(reasons)),)


def _partial(name: str, settings: Sequence[EffectSetting], held: tuple[float, float], reps: Sequence[Replay],
             excess: float, left: FloorTest, mat: Materiality) -> tuple[dict[str, Any], ...]:
    """The answer as a rejection if it leaves a significant and material residual (`left`, its floor test;
    `mat`, its materiality) and has removed less than EXPLAINED_MIN of the residual above the floor without it
    (`excess`, on the same windows): a partial explanation is not the cause, and naming it would be a confident
    wrong name; () otherwise."""
    share = 1.0 - (left.rss - left.dof) / excess if excess > 0 else 1.0
    if not (left.significant and mat.material) or share >= EXPLAINED_MIN:
        return ()
    why = (f"it removes only {share:.0%} of the residual above the floor (a cause removes at least "
           f"{EXPLAINED_MIN:.0%}), leaving {left.ratio:.3g} times the floor ({mat.size:.3g} rad)")
    return ({**_rejection(name, settings, held, reps, why), "explained_share": share,
             "rms_over_floor_after": left.ratio},)


def _rejection(name: str, settings: Sequence[EffectSetting], held: tuple[float, float], reps: Sequence[Replay],
               reason: str) -> dict[str, Any]:
    values = [dict(s.values) for s in settings]
    return {"effect": name,
            "parameters": values[0] if len(values) == 1 else {s.name: v for s, v in zip(settings, values, strict=True)},
            "held_out_before": held[0], "held_out_after": held[1],
            "replay_error_before": _replay_error(reps, "rms_before"),
            "replay_error_after": _replay_error(reps, "rms_after"), "reason": reason}


def _break_tie(records: Sequence[Record], arm: Arm, ranking: Ranking, say: Callable[[str], None]
               ) -> tuple[Fit | None, tuple[tuple[str, float], ...], bool]:
    """The answer among single effects that explain the windows alike (held-out gains within TIE of the
    best's): the one whose replay of the records (stick-slip included, which the windows leave out) fits best.
    A one-way slew cannot tell friction that varies along the turn from gravity, say; slews both ways can."""
    chosen = ranking.chosen
    if chosen is None or len(chosen.candidate.members) > 1:
        return chosen, (), False
    rivals = [f for f in ranking.singles[1:] if significant(f, ranking.excess)
              and chosen.gain - f.gain <= TIE * chosen.gain]
    if not rivals:
        return chosen, (), False
    say(f"  {chosen.candidate.name} and {', '.join(f.candidate.name for f in rivals)} explain the windows alike: "
        "replaying the records with each ...")
    errors = []
    for f in (chosen, *rivals):
        aug = augmented_arm(arm, f.candidate.settings(f.z))
        reps = [replay_check(r, arm, aug, PREDICTION_MODES) for r in records]
        errors.append(_replay_error(reps, "rms_after"))
    order = sorted(range(len(errors)), key=errors.__getitem__)
    fits = [chosen, *rivals]
    best = fits[order[0]]
    ties = tuple((fits[i].candidate.name, errors[i]) for i in order[1:])
    return best, ties, errors[order[1]] <= (1 + TIE_REPLAY) * errors[order[0]]


# ---------------------------------------------------------------------------------------------
# Output


def _parameters(fit: Fit) -> dict[str, Any]:
    try:
        settings = fit.candidate.settings(fit.z)
    except InputError as exc:  # a one-step screen estimate outside the catalogue's ranges
        return {"out_of_range": str(exc)}
    values = [dict(s.values) for s in settings]
    return values[0] if len(values) == 1 else {s.name: v for s, v in zip(settings, values, strict=True)}


def _ranking(d: Diagnosis) -> list[dict[str, Any]]:
    r = d.ranking
    rows = []
    for f in r.singles + r.pairs:
        pro, con = support(f)
        row = {"effect": f.candidate.name, "score": f.gain, "held_out": f.cv, "parameters": _parameters(f),
               "folds_for": pro, "folds_against": con, "refined": f.exact}
        if f in r.pairs:
            row["over"] = r.over[id(f)].candidate.name if id(f) in r.over else None
        else:
            row["significant"] = significant(f, r.excess)
        rows.append(row)
    return rows


def _terms(found: Discovery) -> list[dict[str, Any]]:
    return [{"term": t, "coefficient": c, "unit": u} for t, c, u in zip(found.terms, found.coefficients, found.units,
                                                                        strict=True)]


def as_dict(d: Diagnosis) -> dict[str, Any]:
    """The JSON of `flexsym diagnose --json`."""
    values = [dict(s.values) for s in d.settings]
    params = values[0] if len(values) == 1 else {s.name: v for s, v in zip(d.settings, values, strict=True)}
    out: dict[str, Any] = {
        "effect": d.effect, "parameters": params, "metric": d.metric,
        **({"ambiguous_with": [name for name, _ in d.ties]} if d.ambiguous else {}),
        "error_before": d.error_before, "error_after": d.error_after,
        "held_out": {"before": d.held_out[0], "after": d.held_out[1],
                     "meaning": "residual sum of squares of the windows, each fitted without it (noise units)"},
        "rejected": list(d.rejected),
        "residual_floor": None if d.floor is None else {"rms_over_floor": d.floor.ratio, "z": d.floor.z,
                                                        "significant": d.floor.significant},
        "evidence": d.evidence,
        "terms": _terms(d.discovery) if d.effect == DISCOVERED and d.discovery else [],
        "discovery": None if d.discovery is None else {
            "terms": _terms(d.discovery), "held_out_gain": d.discovery.gain, "share": d.discovery.share,
            "friction_along_the_turn": d.discovery.friction_along_the_turn(d.arm.friction.Fs),
            "significant": d.discovery.significant, "kept": d.effect == DISCOVERED,
            "meaning": "sparse regression of the residual torque on the library of terms (flexsym.studies.diagnose."
                       "discover): held-out gain in noise units; share of the residual above the floor removed"},
        "ranking": _ranking(d),
        "score": "held-out gain: how much the effect lowers the residual sum of squares of held-out windows, in "
                 "units of the sensor noise (chi-square); pairs and triples: over their best part ('over'); "
                 "held_out: that held-out residual sum of squares itself",
        "folds": {"count": int(d.problem.folds.max()) + 1,
                  "by": "move" if d.problem.by_move else "windows dealt in turn",
                  "meaning": "each fold's windows are scored by the fit to the others (leave one move out where "
                             "the records have two moves or more)"},
        "materiality": None if d.materiality is None else {
            "tolerance": d.materiality.tolerance, "left": d.materiality.excess, "material": d.materiality.material,
            "unit": "rad",
            "meaning": "per angle channel (joint tracking theta_c, tip angle theta_t), the RMS of what the final "
                       "model leaves above the noise floor in the windows; unexplained only when it is significant "
                       "and larger than the tolerance (--materiality; default a third of the encoder's quantisation "
                       "error RMS)"},
        "detection_limits": {name: {k: v for k, v in lim.items()} for name, lim in d.ranking.limits.items()},
        "detection_limits_meaning": "per effect class, the smallest size this record could have revealed: where "
                                    "its held-out gain reaches the significance threshold (its least-seen "
                                    "direction; 'limit' the parameter's value there, 'absent' without the effect, "
                                    "'size' the difference; 'at' the grid value it is smallest at)",
        **({"replay_band": d.replay_band} if d.replay_band is not None else {}),
        "errors": {c: {"before": d.before.rms[c], "after": d.after.rms[c], "unit": unit(c)} for c in d.before.channels},
        "errors_meaning": f"RMS prediction error per channel over {HORIZON:g} s windows re-initialised from the "
                          "measured state (what the diagnosis fits)",
        "skipped": dict(d.ranking.skipped),
        "data_quality": [q.as_dict() for q in d.data_quality],
        "ties": [{"effect": name, "replay_error": err} for name, err in d.ties],
        "windows": int(d.problem.keep.sum()), "windows_set_aside": d.ranking.excluded,
        "noise": dict(d.problem.sigma),
        "encoder_offset": {"values": [float(o) for o in d.problem.encoder_offset], "unit": "rad",
                           "meaning": "per record, the encoder's zero against the link's angle sensor, fitted and "
                                      "taken out (an encoder that counts whole steps reads half a step low)"},
        "channel_timing": {"values": [dict(t) for t in d.problem.channel_timing],
                           "standard_error": [{c: v if math.isfinite(v) else None for c, v in t.items()}
                                              for t in d.problem.timing_error], "unit": "ticks",
                           "meaning": "per record and link channel, its sample time against the encoder's, fitted and "
                                      "taken out (positive: latched late, the sample k reads the link at t_k + s dt; "
                                      "one offset for all the link channels where they agree as a latch makes them; 0 "
                                      "where they do not, or where the record cannot show it, standard error above 0.1 "
                                      "tick); a trait of the acquisition, not of the arm"},
    }
    if d.replays:
        out["replay"] = [{"record": r.source, "theta_c_rms_before": r.rms_before, "theta_c_rms_after": r.rms_after,
                          "final_error_before": r.final_before, "final_error_after": r.final_after}
                         for r in d.replays]
    if d.experiment:
        e = d.experiment
        out["experiment"] = {"theta_i": e.move.theta_i, "theta_f": e.move.theta_f, "T": e.move.T,
                             "controller": e.move.controller, "final_error_before": e.final_before,
                             "final_error_after": e.final_after, "rms_error_before": e.rms_before,
                             "rms_error_after": e.rms_after, "unit": "rad"}
    return out


def _g(x: float) -> str:
    return f"{x:.4g}"


def report(d: Diagnosis) -> str:
    """The diagnosis as a Markdown report."""
    r = d.ranking
    lines = [f"# Diagnosis of {', '.join(m.source for m in d.problem.meas)}", "",
             f"Arm file: **{d.arm.name}**. Answer: **{d.effect}**" +
             ("" if not d.settings else " with " + "; ".join(str(s) for s in d.settings)) + ".", "",
             f"Error ({d.metric}): before {_g(d.error_before)}, after {_g(d.error_after)}.", "",
             *([f"Left above the noise floor (RMS in the windows): "
                f"{', '.join(f'{c} {_g(v)} rad' for c, v in d.materiality.excess.items())}; material above "
                f"{_g(d.materiality.tolerance)} rad: {'yes' if d.materiality.material else 'no'}.", ""]
               if d.materiality else []),
             *(["The link channels' sample timing against the encoder (ticks, taken out): "
                + "; ".join(", ".join(f"{c} {v:+.2f}" for c, v in t.items() if v) or "aligned"
                            for t in d.problem.channel_timing) + ".", ""]
               if any(any(t.values()) for t in d.problem.channel_timing) else []),
             *([f"The windows could not tell it from {', '.join(n for n, _ in d.ties)}; replaying the records "
                f"with each gives {', '.join(f'{n} {_g(e)} rad' for n, e in d.ties)}"
                + (" -- too close to choose: record slews both ways to separate them." if d.ambiguous else ".")
                , ""] if d.ties else []),
             *([f"Rejected: {r_['effect']} -- {r_['reason']}." for r_ in d.rejected] + [""] if d.rejected else []),
             *([f"Unexplained: the residual is {_g(d.evidence['rms_over_floor'])} times the records' noise floor "
                f"(z = {_g(d.evidence['z'])}); it is best explained by the position harmonic of "
                f"{d.evidence['position_harmonics'][0]['cycles_per_rev']} cycles per revolution (share "
                f"{_g(d.evidence['position_harmonics'][0]['share'])}); correlation with sgn(speed) "
                f"{d.evidence['velocity_sign']:+.2f}, with the acceleration {d.evidence['acceleration']:+.2f}; "
                f"residual torque spectrum peaks: {', '.join(_g(f) for f in d.evidence['spectrum_peaks_hz']) or 'none'}"
                " Hz.", ""] if d.effect == "unexplained" and d.evidence else []),
             *([f"Discovered: the residual torque is "
                f"{' + '.join(f'{_g(c)} {t}' for t, c in d.discovery.values.items())}"
                f" (coefficients in {', '.join(d.discovery.units)}); it removes {_g(d.discovery.share)} of the "
                f"residual above the floor, held-out gain {_g(d.discovery.gain)} (noise units).", ""]
               if d.effect == DISCOVERED and d.discovery else []),
             "## Method", "",
             f"The declared arm ({PREDICTION_MODES} modes) predicts every record from its recorded torque, on the "
             f"stick-slip schedule the encoder shows, re-initialised from the data every {HORIZON:g} s (joint angle, "
             "speed and modal state fitted in each window), after each record's encoder zero and link channels' "
             "timing are taken out. Every effect of the catalogue is fitted alone, then in pairs and triples where "
             "the best leaves a significant and material residual; the score is the held-out gain (one fold per "
             "move, or windows dealt into folds for a single move, each fitted without it), in units of the sensor "
             "noise. An effect counts if the gain is large, clearly "
             "positive in two folds or more and negative in few, and a fair share of the residual above the noise.",
             "",
             f"{int(d.problem.keep.sum())} windows used, {r.excluded} stuck window(s) set aside as explained by no "
             f"candidate; residual above the noise without an effect: {_g(r.excess)} (noise units).", "",
             "## Ranking", "", "| effect | held-out gain | significant | folds for / against | parameters |",
             "|---|---|---|---|---|"]
    for row in _ranking(d):
        sig = row.get("significant", "pair")
        lines.append(f"| {row['effect']} | {_g(row['score'])} | {sig} | {row['folds_for']} / {row['folds_against']} | "
                     + ", ".join(f"{k}={_g(v) if isinstance(v, float) else v}" for k, v in row["parameters"].items())
                     + " |")
    if r.skipped:
        lines += ["", "Not tried: " + "; ".join(f"{k} ({v})" for k, v in r.skipped.items()) + "."]
    lines += ["", f"## Prediction errors before and after ({HORIZON:g} s windows, re-initialised)", "",
              "| channel | before | after | unit |", "|---|---|---|---|"]
    lines += [f"| {c} | {_g(d.before.rms[c])} | {_g(d.after.rms[c])} | {unit(c)} |" for c in d.before.channels]
    if d.replays:
        lines += ["", "## The recorded torque replayed (open loop, from the first reading)", "",
                  "| record | RMS theta_c error before | after | final error before | after |", "|---|---|---|---|---|"]
        lines += [f"| {p.source} | {_g(p.rms_before)} | {_g(p.rms_after)} | {_g(p.final_before)} | "
                  f"{_g(p.final_after)} |" for p in d.replays]
        lines += ["", "(rad; the whole record integrates every torque error twice and a stick-slip event placed "
                  "differently shifts everything after it, so this is the check, not the criterion)"]
    if d.experiment:
        e = d.experiment
        lines += ["", "## A fresh simulated experiment", "",
                  f"{math.degrees(e.move.theta_f - e.move.theta_i):g} deg from {math.degrees(e.move.theta_i):.4g} deg "
                  f"in {e.move.T:g} s with {e.move.controller}, on the bench of the augmented arm; planned with the "
                  "declared arm (before) and with the augmented arm and its compensated feedforward (after).", "",
                  "| | before | after |", "|---|---|---|",
                  f"| final joint error, rad | {_g(e.final_before)} | {_g(e.final_after)} |",
                  f"| RMS joint tracking error, rad | {_g(e.rms_before)} | {_g(e.rms_after)} |"]
    lines += ["", "## Residual of the declared arm, by motion phase", "",
              "Correlation of the residual with the response to a hub torque proportional to each signal "
              "(its square: the share that torque would explain).", "",
              "| phase | " + " | ".join(d.before.correlation.get("coasting", {}).keys()) + " |",
              "|---|" + "---|" * len(d.before.correlation.get("coasting", {}))]
    for ph, row in d.before.correlation.items():
        lines.append(f"| {ph} | " + " | ".join("-" if math.isnan(v) else f"{v:+.2f}" for v in row.values()) + " |")
    return "\n".join(lines) + "\n"
