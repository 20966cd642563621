"""The diagnosis on records of the second bench (tests/bench2.py, written apart from flexsym.bench.plant): its own
finite-element link, integrator, stick-slip, one tick of computation delay and a flooring encoder."""

import ast
import math
from itertools import combinations
from pathlib import Path

import numpy as np
import pytest
from bench2 import Truth, _matrices, record

from flexsym.bench.effects import EFFECTS
from flexsym.bench.experiment import simulated_record
from flexsym.bench.laws import Move
from flexsym.files.armfile import preset
from flexsym.model.modes import compute_modes
from flexsym.studies.diagnose import as_dict, diagnose
from flexsym.studies.diagnose.fit import NAMED, prepare
from flexsym.studies.diagnose.predict import Predictor

ARM = preset("dma")
MOVES = (Move(theta_i=0.0, theta_f=math.pi, T=2.2), Move(theta_i=math.pi, theta_f=math.pi / 3, T=1.8))


def records(truth, seed=0, moves=MOVES):
    return [record(ARM, m, Truth(truth), seed=seed + i) for i, m in enumerate(moves)]


def test_the_second_bench_is_written_apart() -> None:
    tree = ast.parse(Path(__file__).with_name("bench2.py").read_text())
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)} | {
        a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    assert not imported & {"flexsym.bench.plant", "flexsym.bench.effects", "flexsym.studies.diagnose"}
    assert "fe_beam" in imported


def test_its_link_has_the_arms_frequencies() -> None:
    # 32 Hermite elements: the first eight frequencies within 0.03 % of the beam model's (measured 0.02 % for the
    # eighth; the FE lies above)
    M, K, _, _ = _matrices(ARM, Truth())
    w = np.sqrt(np.abs(np.linalg.eigvals(np.linalg.solve(M, K)).real))
    fe = np.sort(w)[1:9] / (2 * math.pi)
    exact = compute_modes(ARM, 8).frequencies_hz
    assert np.all(fe >= exact * (1 - 1e-9)) and np.all(fe <= exact * 1.0003), fe / exact - 1


def test_its_slew_ends_on_target_and_floors_the_encoder() -> None:
    (rec,) = records({}, moves=MOVES[:1])
    q = 2 * math.pi / ARM.sensors.encoder_counts_per_rev
    theta = rec.column("theta_c")
    assert np.allclose(theta / q, np.round(theta / q), atol=1e-6)
    assert abs(theta[-1] - math.pi) < 5 * q
    # the logged torque acts one tick after it was computed: the first tick carries none
    assert rec.column("tau")[0] == 0.0


def test_a_stiffer_beam_on_the_second_bench() -> None:
    d = diagnose(records({"beam_stiffness": {"factor": 1.06}}), ARM, experiment=False)
    assert d.effect == "beam_stiffness", [(f.candidate.name, f.gain) for f in d.ranking.singles[:4]]
    assert abs(d.settings[0].values["factor"] - 1.06) <= 0.02 * 1.06
    assert d.error_after < d.error_before
    q = 2 * math.pi / ARM.sensors.encoder_counts_per_rev
    assert as_dict(d)["encoder_offset"]["values"] == pytest.approx([-q / 2] * 2, rel=0.03)  # the JSON reports it


P = math.pi
#: the catalogue's effects on the second bench: the truth, and the parameters' tolerance (relative, on the size:
#: factor - 1, delta, tilt, a; phases in rad)
CATALOGUE = {
    "EI x 1.06": ("beam_stiffness", {"factor": 1.06}),
    "torque gain 0.95": ("torque_gain", {"factor": 0.95}),
    "Coulomb level + 0.01 N m": ("coulomb_friction", {"delta": 0.01}),
    "rho x 1.05": ("link_mass", {"factor": 1.05}),
    "base tilted 0.005 rad, downhill at 1 rad": ("gravity", {"tilt": 0.005, "phase": 1.0}),
    "friction 1 + 0.3 cos(theta - 1)": ("position_dependent_friction", {"a": 0.3, "phase": 1.0}),
    "viscous + 0.01 N m s/rad": ("viscous_friction", {"delta": 0.01}),
    "Stribeck ratio 1.5 at 0.3 rad/s": ("stribeck_friction", {"ratio": 1.5, "velocity": 0.3}),
    "input delay 2 ms": ("input_delay", {"delay": 0.002}),
    "tip payload 10 g": ("tip_payload", {"Mp": 0.01}),
    "J0 x 1.1": ("hub_inertia", {"factor": 1.1}),
    "mode 1 damping x 30": ("modal_damping", {"mode": 1, "factor": 30.0}),
    "mode 2 damping x 5": ("modal_damping", {"mode": 2, "factor": 5.0}),
    "mode 1 frequency x 0.97": ("modal_frequency", {"mode": 1, "factor": 0.97}),
}
#: a mode's damping hardly shows in the replay of PD slews (the loop damps the hub, the gauges see the ringing
#: in the windows): for those rows the replay must not get worse instead of halving
REPLAY_HALVES = {label for label, (name, _) in CATALOGUE.items() if name != "modal_damping"}
SIZE_TOL, PHASE_TOL, DAMPING_TOL = 0.05, 0.05, 0.1
#: disturbances no catalogue entry describes: the answer must be `unexplained` or `discovered`
OUTSIDE = {
    "cogging 0.005 N m, 8 cycles/rev": {"cogging": {"amplitude": 0.005, "k": 8}},
    "tip signals low-passed at 30 Hz": {"sensor_lowpass": {"hz": 30.0}},
    "base (5 J0) on a 20 Hz torsional spring": {"base_resonance": {"hz": 20.0, "ratio": 5.0, "zeta": 0.02}},
}
#: clean records of different motions: the answer must be `none`
CLEAN = {
    "two PD slews (180, -120 deg)": MOVES,
    "90 deg in 1 s, and back": (Move(theta_i=0.0, theta_f=P / 2, T=1.0), Move(theta_i=P / 2, theta_f=0.0, T=1.0)),
    "270 deg in 3 s": (Move(theta_i=0.0, theta_f=1.5 * P, T=3.0),),
    "-100 deg from 1 rad in 1.5 s": (Move(theta_i=1.0, theta_f=1.0 - math.radians(100), T=1.5),),
    "45 deg in 0.8 s": (Move(theta_i=-0.5, theta_f=-0.5 + P / 4, T=0.8),),
}


def _size(key, value):
    return value - 1.0 if key == "factor" else value


def _parameter_errors(name, truth, found):
    bad = {}
    for key, value in truth.items():
        got = found[key]
        if key == "phase":
            off = abs(math.remainder(got - value, 2 * math.pi))
            ok = off <= PHASE_TOL
        elif key == "mode":
            ok = got == value
        elif name == "modal_damping":  # the main grid's tolerance: 10 % of the factor (a damping is seen only in
            ok = abs(got - value) <= DAMPING_TOL * value  # the ringing of the windows)
        else:
            ok = abs(_size(key, got) - _size(key, value)) <= SIZE_TOL * abs(_size(key, value))
        if not ok:
            bad[key] = (got, value)
    return bad


def _row(label, d):
    params = ", ".join(f"{k} {v:.5g}" for s in d.settings if s.name != "discovered" for k, v in s.values.items())
    if d.effect == "discovered":
        params = " + ".join(f"{c:.5g} {t}" for t, c in d.discovery.values.items())
    kept = d.error_after == d.error_before
    replay = f"{d.error_before:.2g} (kept)" if kept else f"{d.error_before:.2g} -> {d.error_after:.2g}"
    return f"| {label} | `{d.effect}` | {params or '-'} | {replay} | {d.floor.ratio:.3g} |"


#: every pair of the six effects a real arm most often has two of (issue 24 item 3), at the sizes above
PAIR_SIZES = {"torque_gain": {"factor": 0.95}, "input_delay": {"delay": 0.001}, "tip_payload": {"Mp": 0.01},
              "coulomb_friction": {"delta": 0.01}, "viscous_friction": {"delta": 0.01},
              "beam_stiffness": {"factor": 1.06}}
PAIR_TOL = 0.1  #: relative, on each member's size: two effects trade a little of each other's share
#: the new rows: a sensor trait alone (the verdict stays none) and with an effect, friction twice a turn, and the
#: catalogue's input effects (all fitted by the catalogue: `test_the_new_rows_are_the_catalogues`)
NEW = {"link channels latched a tick late": ({"channel_timing": {"ticks": 1.0}}, ()),
       "input delay 1 ms, link channels latched a tick late": (
           {"channel_timing": {"ticks": 1.0}, "input_delay": {"delay": 0.001}}, ("input_delay",)),
       "friction 1 + 0.3 cos(2 theta - 1)": (
           {"position_dependent_friction": {"a": 0.3, "phase": 1.0, "k": 2.0}}, ("position_dependent_friction",)),
       "amplifier saturating at 0.8 N m": ({"actuator_saturation": {"limit": 0.8}}, ("actuator_saturation",)),
       "torque dead zone 0.01 N m": ({"dead_zone": {"width": 0.01}}, ("dead_zone",))}
ROWS_RIGHT = 0.95  #: the issue's bar: the share of the table's rows on its diagonal (the test asks all of them)


def _fitted(name, truth) -> bool:
    """Whether the catalogue fits the effect, at the truth's grid values (a harmonic k of friction along the turn)."""
    effect = EFFECTS.get(name)
    if effect is None or effect.fit is None:
        return False
    return all(truth.get(k, v[0]) in v for k, v in effect.fit.grid.items()) and all(
        effect.param(k) is not None for k in truth)


def test_the_new_rows_are_the_catalogues() -> None:
    # each named effect of the new rows is one the catalogue fits, at the truth's grid values
    assert all(_fitted(n, truth[n]) for truth, names in NEW.values() for n in names)
    assert not _fitted("channel_timing", {"theta_t": 1.0})  # a trait of the acquisition: a nuisance, not a candidate


def _below_limit(d, name, truth) -> bool:
    """Whether the truth lies below what the record could reveal (the row counts as right when it is `none`)."""
    lim = as_dict(d)["detection_limits"].get(name)
    return lim is not None and abs(truth.get(lim["parameter"], 0.0) - lim["absent"]) < lim["size"]


@pytest.mark.slow
def test_the_second_bench_confusion_table(capsys) -> None:
    """The README's second-bench table: every catalogue effect the second bench makes (joint_stiffness it does
    not) named with its parameters, every pair of the six named in PAIR_SIZES, the new rows (a latch alone, a
    latch with an effect, friction twice a turn, the catalogue's input effects), the
    disturbances outside the catalogue `unexplained` or `discovered` (never a confident wrong name), clean
    records of five motions `none`. No row wrong, none crashed (`make test-slow`)."""
    rows, right, crashed = [], {}, {}

    def run(label, truth, moves=MOVES, seed=0):
        try:
            d = diagnose(records(truth, seed=seed, moves=moves), ARM, experiment=False)
        except Exception as exc:  # a crash is a row of its own, counted apart
            crashed[label] = repr(exc)
            return None
        rows.append(_row(label, d))
        return d

    for label, (name, truth) in CATALOGUE.items():
        if (d := run(label, {name: truth})) is None:
            continue
        found = {s.name: s.values for s in d.settings}
        right[label] = ((d.effect == name and not _parameter_errors(name, truth, found[name])
                         and d.error_after < (0.5 if label in REPLAY_HALVES else 1.0) * d.error_before)
                        or (d.effect == "none" and _below_limit(d, name, truth)))
    for a, b in combinations(PAIR_SIZES, 2):
        label = f"pair: {a} + {b}"
        if (d := run(label, {a: PAIR_SIZES[a], b: PAIR_SIZES[b]})) is None:
            continue
        found = {s.name: s.values for s in d.settings}
        right[label] = set(found) == {a, b} and all(
            abs(_size(k, found[n][k]) - _size(k, v)) <= PAIR_TOL * abs(_size(k, v))
            for n in (a, b) for k, v in PAIR_SIZES[n].items())
    for label, (truth, names) in NEW.items():
        if (d := run(label, truth)) is None:
            continue
        found = {s.name: s.values for s in d.settings}
        right[label] = d.effect == ("+".join(names) or "none") and not any(
            _parameter_errors(n, truth[n], found[n]) for n in names)
    for label, truth in OUTSIDE.items():
        if (d := run(label, truth)) is None:
            continue
        right[label] = d.effect in ("unexplained", "discovered")
        if "cogging" in truth and d.effect == "discovered":  # then the harmonic must be the one found
            right[label] = abs(d.discovery.values.get("sin(8 theta)", 0.0) - 0.005) <= 0.02 * 0.005
    for label, moves in CLEAN.items():
        if (d := run(f"clean: {label}", {}, moves, seed=10)) is not None:
            right[f"clean: {label}"] = d.effect == "none"
    with capsys.disabled():
        print("\n  the second bench's confusion table (README):\n  " + "\n  ".join(rows))
    assert not crashed, crashed
    wrong = [label for label, ok in right.items() if not ok]
    with capsys.disabled():
        print(f"  {len(right) - len(wrong)} of {len(right)} rows right (the issue's bar: {ROWS_RIGHT:.0%})")
    assert len(wrong) <= (1 - ROWS_RIGHT) * len(right), wrong
    assert not wrong, wrong


def test_the_encoders_zero_is_fitted_per_record() -> None:
    # the second bench's encoder floors: it reads q/2 low on average, which the diagnosis fits as the encoder's
    # zero against theta_t (measured -1.97e-4 and -1.98e-4 rad for q/2 = 1.96e-4); the main bench rounds (about 1e-6)
    q = 2 * math.pi / ARM.sensors.encoder_counts_per_rev
    floored = prepare(records({}), Predictor(ARM)).encoder_offset
    assert np.allclose(floored, -q / 2, rtol=0.03), floored
    rounded = prepare([simulated_record(ARM, m, (), seed=i) for i, m in enumerate(MOVES)], Predictor(ARM))
    assert np.all(np.abs(rounded.encoder_offset) < 0.02 * q), rounded.encoder_offset


# ---------------------------------------------------------------------------------------------
# The fast suite (issue 24 item 7): one diagnosis per row on short slews of the second bench, the verdict and the
# parameter each within its stated tolerance. Short slews (and 0.6 s after them) keep the whole suite under a
# minute; the full table above is `make test-slow`.

SHORT = (Move(theta_i=0.0, theta_f=P / 2, T=1.2), Move(theta_i=P / 2, theta_f=0.0, T=1.0))


def short_records(truth, moves=SHORT, seed=20):
    return [record(ARM, m, Truth(truth), seed=seed + i, window=0.6) for i, m in enumerate(moves)]


#: clean records of two different motions (neither saturates the actuator: a slew whose torque sits on the
#: limit excites what eight modes do not predict, see the report)
FAST_CLEAN = {
    "90 deg in 1 s": (Move(theta_i=0.0, theta_f=P / 2, T=1.0),),
    "-100 deg from 1 rad in 1.2 s": (Move(theta_i=1.0, theta_f=1.0 - math.radians(100), T=1.2),),
}


@pytest.mark.parametrize("label", FAST_CLEAN)
def test_fast_clean_records_are_none(label) -> None:
    d = diagnose(short_records({}, FAST_CLEAN[label]), ARM, experiment=False)
    assert d.effect == "none" and d.settings == (), (d.effect, d.floor.ratio)
    assert not d.materiality.material and d.materiality.size <= d.materiality.tolerance
    out = as_dict(d)
    # the JSON always says what this record could have revealed, per effect class, in the effect's own units
    assert set(NAMED) <= set(out["detection_limits"]), sorted(out["detection_limits"])
    assert all(lim["size"] > 0 for lim in out["detection_limits"].values())


def test_fast_a_pair_is_found() -> None:
    # a 10 g payload with an input delay of 1 ms (the pair): both named, each within its tolerance --
    # the payload 3 % (its frequencies move 1 % per 3 g), the delay 5 % (50 us: the second bench's command is
    # held per quarter tick)
    d = diagnose(short_records({"tip_payload": {"Mp": 0.01}, "input_delay": {"delay": 0.001}}), ARM,
                 experiment=False)
    assert {s.name for s in d.settings} == {"tip_payload", "input_delay"}, d.effect
    found = {s.name: s.values for s in d.settings}
    assert found["tip_payload"]["Mp"] == pytest.approx(0.01, rel=0.03)
    assert found["input_delay"]["delay"] == pytest.approx(0.001, rel=0.05)
    assert d.error_after < 0.5 * d.error_before
    # the ranking lists each entry's held-out error; the pair's is below its best part's
    rows = as_dict(d)["ranking"]
    pair = next(r for r in rows if set(r["effect"].split("+")) == {"tip_payload", "input_delay"})
    assert pair["held_out"] < min(r["held_out"] for r in rows if "+" not in r["effect"])


def test_fast_a_channel_skew_alone_is_none() -> None:
    # the link's channels latched one tick after the encoder (a sensor trait of the acquisition, not of the arm):
    # fitted as a nuisance next to the encoder zero, reported within 0.1 tick, and the verdict stays none
    d = diagnose(short_records({"channel_timing": {"ticks": 1.0}}), ARM, experiment=False)
    assert d.effect == "none", (d.effect, d.floor.ratio)
    timing = as_dict(d)["channel_timing"]
    for values, errors in zip(timing["values"], timing["standard_error"], strict=True):
        timed = {c: v for c, v in values.items() if errors[c] is not None and errors[c] < 0.05}
        assert {"theta_t", "kappa_1"} <= set(timed), errors
        assert all(abs(v - 1.0) <= 0.1 for v in timed.values()), timed
    q = 2 * math.pi / ARM.sensors.encoder_counts_per_rev
    # and the encoder's zero does not absorb the skew: it is the flooring encoder's half step
    assert as_dict(d)["encoder_offset"]["values"] == pytest.approx([-q / 2] * 2, rel=0.05)


def test_fast_a_physical_factor() -> None:
    # EI 6 % stiffer: beam_stiffness, the factor within 1 % (the FE link's frequencies lie 0.02 % above the
    # beam model's)
    d = diagnose(short_records({"beam_stiffness": {"factor": 1.06}}), ARM, experiment=False)
    assert d.effect == "beam_stiffness", [(f.candidate.name, f.gain) for f in d.ranking.singles[:3]]
    assert d.settings[0].values["factor"] == pytest.approx(1.06, rel=0.01)


def test_fast_a_saturation() -> None:
    # an amplifier that saturates at 0.7 N m where the arm file declares 1 N m: named, the limit within 3 %
    moves = (Move(theta_i=0.0, theta_f=P, T=1.6),)
    d = diagnose(short_records({"actuator_saturation": {"limit": 0.7}}, moves), ARM, experiment=False)
    assert d.effect == "actuator_saturation", d.effect
    assert d.settings[0].values["limit"] == pytest.approx(0.7, rel=0.03)


def test_fast_friction_twice_a_turn_is_discovered_as_its_harmonic() -> None:
    # discovery alone (the catalogue's entry left out): friction 1 + 0.3 cos(2 theta - 1) comes out as the library's
    # friction harmonic k = 2, not as speed terms, and the report gives it in the catalogue's form (a, phase). The
    # terms act outside the stick-slip (their sign from the schedule, where the second bench's friction acts inside
    # it): the coefficients within 5 % of the amplitude Fs a
    truth = {"a": 0.3, "phase": 1.0, "k": 2.0}
    d = diagnose(short_records({"position_dependent_friction": truth}), ARM, effects=["discovered"], experiment=False)
    assert d.effect == "discovered", d.effect
    terms = d.discovery.values
    assert set(terms) == {"sgn(theta') cos(2 theta)", "sgn(theta') sin(2 theta)"}, terms
    fs = ARM.friction.Fs
    assert terms["sgn(theta') cos(2 theta)"] == pytest.approx(-fs * 0.3 * math.cos(1.0), abs=0.05 * fs * 0.3)
    assert terms["sgn(theta') sin(2 theta)"] == pytest.approx(-fs * 0.3 * math.sin(1.0), abs=0.05 * fs * 0.3)
    (found,) = as_dict(d)["discovery"]["friction_along_the_turn"]
    assert found["k"] == 2 and found["a"] == pytest.approx(0.3, rel=0.05)
    assert found["phase"] == pytest.approx(1.0, abs=0.05)


def test_one_candidate_that_leaves_its_bounds_fails_alone() -> None:
    # quadratic drag c |v| v, which no catalogue entry describes: friction along the turn fits it with a
    # variation a above 1 (a friction level that turns negative), outside the catalogue's [0, 1]. That candidate
    # is rejected with its reason; the diagnosis goes on and answers (the candidates limited to friction, to keep
    # it short: the point is the failure's isolation)
    friction = ["position_dependent_friction", "coulomb_friction", "viscous_friction"]
    recs = [record(ARM, MOVES[0], Truth({"quadratic_drag": {"c": 0.005}}), seed=30, window=0.6)]
    d = diagnose(recs, ARM, effects=friction, experiment=False)
    bad = [r for r in as_dict(d)["rejected"] if r["effect"].startswith("position_dependent_friction")]
    assert bad and all("is outside [0, 1]" in r["reason"] and r["stage"] == "fit" for r in bad), bad
    assert "position_dependent_friction" not in d.effect
    # the grid values whose fit failed are out of the ranking; the others (another harmonic) stay in it
    assert not {f.candidate.label for f in d.ranking.singles} & {r["effect"] for r in bad}
