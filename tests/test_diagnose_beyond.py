"""The diagnosis beyond the catalogue (issue 12): physical parameters as effects, never a worse model, a
residual the catalogue cannot explain reported as such, with its evidence, and terms discovered for it."""

import math

import numpy as np
import pytest

from flexsym.bench.effects import EFFECTS, Effect, EffectSetting, Param, parse_effect
from flexsym.bench.experiment import simulated_record
from flexsym.bench.laws import Move
from flexsym.errors import InputError
from flexsym.files.armfile import arm_from_toml, arm_to_toml, preset
from flexsym.studies.diagnose import as_dict, diagnose
from flexsym.studies.diagnose.discover import discover_terms
from flexsym.studies.diagnose.evidence import library_stats

ARM = preset("dma")
MOVES = (Move(theta_i=0.0, theta_f=math.pi, T=2.2), Move(theta_i=math.pi, theta_f=math.pi / 3, T=1.8))


def records(effects, seed=0):
    return [simulated_record(ARM, m, tuple(effects), seed=seed + i) for i, m in enumerate(MOVES)]


def test_a_stiffer_beam_is_beam_stiffness() -> None:
    # every frequency 3 % up, shapes unchanged: one physical factor explains it, not a mode's frequency
    d = diagnose(records([parse_effect("beam_stiffness:factor=1.06")]), ARM, experiment=False)
    assert d.effect == "beam_stiffness", [(f.candidate.name, f.gain) for f in d.ranking.singles[:4]]
    assert abs(d.settings[0].values["factor"] - 1.06) <= 0.02 * 1.06
    assert d.error_after < 0.5 * d.error_before and not d.rejected
    assert as_dict(d)["parameters"] == {"factor": d.settings[0].values["factor"]}


def test_a_candidate_that_makes_the_replay_worse_is_rejected() -> None:
    # The stiffer beam again, with only the torque gain to try: the windows' best fit (a gain of ~0.95 soaks up
    # the faster ringing) lowers the held-out error of the windows but replays the records far worse. It must
    # be rejected with its numbers, and the declared arm handed back.
    recs = records([parse_effect("beam_stiffness:factor=1.06")])
    d = diagnose(recs, ARM, effects=["torque_gain"], experiment=False)
    assert d.ranking.chosen is not None and d.ranking.chosen.candidate.name == "torque_gain"
    (rej,) = d.rejected
    assert rej["effect"] == "torque_gain" and "replay error rises" in rej["reason"]
    assert rej["replay_error_after"] > rej["replay_error_before"] and rej["held_out_after"] < rej["held_out_before"]
    assert d.settings == () and d.augmented == ARM and d.error_after == d.error_before
    # the residual stays far above the records' floor: the user is told the model lacks something
    assert d.effect == "unexplained" and d.evidence["significant"] and d.evidence["rms_over_floor"] > 1.1
    assert as_dict(d)["rejected"][0]["reason"] == rej["reason"]


COGGING = Effect("cogging", "external", "a periodic position-dependent torque no catalogue entry describes",
                 (Param("amplitude", "N m", 0.005, "amplitude"), Param("k", "-", 8.0, "cycles per revolution")),
                 lambda amplitude, k: (lambda t, theta_c: amplitude * math.sin(k * theta_c)))
CATALOGUE = [name for name in EFFECTS if name != "discovered"]


def test_a_disturbance_outside_the_catalogue_is_unexplained_with_its_evidence() -> None:
    # the catalogue alone (discovery not among the candidates) cannot name it
    d = diagnose(records([EffectSetting(COGGING, {"amplitude": 0.005, "k": 8.0})]), ARM, effects=CATALOGUE,
                 experiment=False)
    assert d.effect == "unexplained" and d.settings == () and d.discovery is None
    ev = as_dict(d)["evidence"]
    assert ev["significant"] and ev["z"] > 5 and ev["rms_over_floor"] > 1.1
    # the residual is explained by the 8th position harmonic, and by no other one nearly as well
    top, second = ev["position_harmonics"][:2]
    assert top["cycles_per_rev"] == 8 and top["share"] > 0.5 and second["share"] < 0.5 * top["share"]
    assert abs(ev["velocity_sign"]) < 0.3 and abs(ev["acceleration"]) < 0.3
    assert set(ev["by_phase"]) <= {"accelerating", "coasting", "decelerating"}
    # significant and material: what is left is larger, in rad of joint or tip angle, than the tolerance (default
    # a third of the encoder's quantisation error RMS); a user who names a larger tolerance gets none, with the
    # same evidence
    assert d.materiality.material and d.materiality.size > d.materiality.tolerance
    assert as_dict(d)["materiality"]["left"] == d.materiality.excess
    loose = diagnose([m.record for m in d.problem.meas], ARM, effects=CATALOGUE,
                     experiment=False, materiality=2 * d.materiality.size)
    assert loose.effect == "none" and loose.floor.significant and not loose.materiality.material
    with pytest.raises(InputError, match=r"materiality=-1.0: must be a positive number of rad"):
        diagnose([m.record for m in d.problem.meas], ARM, materiality=-1.0)


def _terms(d) -> dict[str, float]:
    return {t["term"]: t["coefficient"] for t in as_dict(d)["terms"]}


def test_a_disturbance_outside_the_catalogue_is_discovered() -> None:
    # the same cogging torque, 0.005 N m sin(8 theta), with discovery: the term and its amplitude, the bench of
    # the augmented arm replays the records far better, and the fresh experiment runs with the compensation
    d = diagnose(records([EffectSetting(COGGING, {"amplitude": 0.005, "k": 8.0})]), ARM)
    assert d.effect == "discovered" and not d.rejected, as_dict(d)["discovery"]
    terms = _terms(d)
    assert set(terms) <= {"sin(8 theta)", "cos(8 theta)"}
    assert terms["sin(8 theta)"] == pytest.approx(0.005, rel=0.03) and abs(terms.get("cos(8 theta)", 0)) < 2e-4
    assert [t["unit"] for t in as_dict(d)["terms"]] == ["N m"] * len(terms)
    assert d.error_after < 0.1 * d.error_before
    assert d.held_out[1] < d.held_out[0] and not d.floor.significant  # the residual is back on its floor
    assert d.augmented.effects == {"discovered": terms}
    assert arm_from_toml(arm_to_toml(d.augmented)) == d.augmented
    e = d.experiment
    assert e is not None and e.rms_after < e.rms_before


def test_two_terms_are_discovered() -> None:
    # two harmonics the catalogue has no name for: both terms, each coefficient within a few per cent
    two = Effect("two_harmonics", "external", "two position harmonics", (),
                 lambda: (lambda t, theta_c: 0.004 * math.sin(8 * theta_c) + 0.003 * math.cos(3 * theta_c)))
    d = diagnose(records([EffectSetting(two, {})]), ARM, experiment=False)
    assert d.effect == "discovered", as_dict(d)["discovery"]
    terms = _terms(d)
    assert set(terms) == {"sin(8 theta)", "cos(3 theta)"}
    assert terms["sin(8 theta)"] == pytest.approx(0.004, rel=0.03)
    assert terms["cos(3 theta)"] == pytest.approx(0.003, rel=0.03)
    assert d.error_after < 0.1 * d.error_before


def test_discovered_terms_that_make_the_replay_worse_are_rejected() -> None:
    # A stiffer beam, with only discovery to try: a few speed, acceleration and torque terms explain most of the
    # windows' residual (held-out error down), but no hub torque is a stiffer beam, and the records replayed
    # with them drift far off. The terms are rejected with their numbers, and the declared arm is handed back.
    d = diagnose(records([parse_effect("beam_stiffness:factor=1.06")]), ARM, effects=["discovered"],
                 experiment=False)
    assert d.discovery is not None and d.discovery.significant and len(d.discovery.terms) <= 6
    (rej,) = d.rejected
    assert rej["effect"] == "discovered" and "replay error rises" in rej["reason"]
    assert rej["replay_error_after"] > rej["replay_error_before"] and rej["held_out_after"] < rej["held_out_before"]
    assert rej["parameters"] == d.discovery.values
    assert d.effect == "unexplained" and d.settings == () and d.augmented == ARM and d.error_after == d.error_before
    assert as_dict(d)["terms"] == [] and not as_dict(d)["discovery"]["kept"]


def test_clean_records_sit_on_their_floor() -> None:
    d = diagnose(records([], seed=3), ARM, experiment=False)
    assert d.effect == "none" and not d.floor.significant and abs(d.floor.ratio - 1) < 0.05
    assert not np.isnan(d.evidence["rms_over_floor"])
    assert d.discovery is None  # nothing significant to discover
    # and the sparse fit itself, run on the noise anyway, selects no term: held out, every term costs more than
    # it explains
    assert discover_terms(d.problem, library_stats(d.problem)) is None
