"""The diagnosis (flexsym.studies.diagnose): records with an effect the arm file does not declare, simulated on the
bench
(8 modes, stick-slip friction, encoder quantisation, sensor noise, the paper's joint PD), must name that effect,
recover its parameters and halve the error; clean records must come out `none`."""

import dataclasses
import math
from collections import Counter

import numpy as np
import pytest

from flexsym.bench.compensation import CompensatedPlanLaw, compensation, planning_model
from flexsym.bench.controllers import PlanLaw
from flexsym.bench.effects import parse_effect
from flexsym.bench.experiment import fresh_experiment, simulated_record
from flexsym.bench.laws import Move
from flexsym.bench.plant import Bench
from flexsym.errors import InputError
from flexsym.files.armfile import arm_from_toml, arm_to_toml, preset
from flexsym.model.modal import ModalModel
from flexsym.model.modes import compute_modes
from flexsym.planning.plan import make_plan
from flexsym.studies.diagnose import _never_worse, diagnose
from flexsym.studies.diagnose.fit import FOLDS, held_out_noise, prepare
from flexsym.studies.diagnose.loop import Replay, augmented_arm
from flexsym.studies.diagnose.predict import Predictor, tick_matrices
from flexsym.studies.diagnose.schedule import read_earlier

ARM = preset("dma")
# Two slews the opposite ways from different angles: friction that follows the motion (it flips with the
# direction) and gravity (it does not) look alike in a one-way slew.
MOVES = (Move(theta_i=0.0, theta_f=math.pi, T=2.2), Move(theta_i=math.pi, theta_f=math.pi / 3, T=1.8))


def records(effects=(), moves=MOVES, seed=0, controller=None):
    eff = tuple(parse_effect(e) for e in effects)
    return [simulated_record(ARM, dataclasses.replace(m, controller=controller or m.controller), eff, seed=seed + i)
            for i, m in enumerate(moves)]


# Per effect: two sizes (and seeds) with the relative tolerance on its parameters. The estimates we measured
# are within 0.5 % of the truth for the linear effects and the delay, 3.5 % for the damping factor and 18 % for
# the Stribeck pair (it shows only in the slow start and end of a slew, where ratio and velocity trade off);
# the tolerances are 2-3 times that. Angles (phases) within 0.02 rad, the mode exactly.
CASES = {
    "position_dependent_friction": (["a=0.3,phase=1", "a=0.1,phase=-2"], 0.02),
    "coulomb_friction": (["delta=0.01", "delta=-0.005"], 0.02),
    "viscous_friction": (["delta=0.01", "delta=-0.005"], 0.02),
    "stribeck_friction": (["ratio=1.5,velocity=0.3", "ratio=2,velocity=0.15"], 0.4),
    "torque_gain": (["factor=0.9", "factor=1.05"], 0.02),
    "input_delay": (["delay=0.002", "delay=0.0005"], 0.05),
    "gravity": (["tilt=0.005,phase=1", "tilt=0.002,phase=-2.5"], 0.02),
    "tip_payload": (["Mp=0.01", "Mp=0.003"], 0.02),
    "modal_damping": (["mode=1,factor=30", "mode=2,factor=5"], 0.1),
    "modal_frequency": (["mode=1,factor=0.97", "mode=2,factor=1.03"], 0.02),
}


def _check_parameters(name, truth, found, tol):
    for key, value in truth.values.items():
        got = found[key]
        if key in ("phase",):
            assert abs(math.remainder(got - value, 2 * math.pi)) < 0.02, (key, got, value)
        elif key == "mode":
            assert got == value
        elif name in ("coulomb_friction", "viscous_friction", "torque_gain"):
            # these change a level, factor - 1 or delta is the size of the effect
            ref = value - 1.0 if key == "factor" else value
            fit = got - 1.0 if key == "factor" else got
            assert abs(fit - ref) <= tol * abs(ref), (key, got, value)
        elif name == "stribeck_friction" and key == "ratio":
            assert abs((got - 1) - (value - 1)) <= tol * (value - 1), (key, got, value)
        else:
            assert abs(got - value) <= tol * abs(value), (key, got, value)


@pytest.mark.parametrize("name", CASES)
def test_each_effect_is_named_recovered_and_halves_the_error(name, capsys) -> None:
    sizes, tol = CASES[name]
    row = []
    for i, text in enumerate(sizes):
        truth = parse_effect(f"{name}:{text}")
        d = diagnose(records([str(truth)], seed=10 * i), ARM, experiment=False)
        row.append(d.effect)
        assert d.effect == name, (text, [(f.candidate.name, f.gain) for f in d.ranking.singles[:3]])
        _check_parameters(name, truth, d.settings[0].values, tol)
        assert d.error_after <= 0.5 * d.error_before, (d.error_before, d.error_after)
    with capsys.disabled():
        print(f"\n  confusion row  {name:28s} -> " + ", ".join(row))


def test_clean_records_come_out_none() -> None:
    for seed, controller in ((0, None), (7, "ff+fc")):
        d = diagnose(records(seed=seed, controller=controller), ARM, experiment=False)
        assert d.effect == "none" and d.settings == () and d.augmented == ARM
        # the best candidate gains what fitting noise gains: a few noise units, far below the threshold (25)
        assert d.ranking.singles[0].gain < 10
        assert d.error_after == d.error_before


def test_the_clean_prediction_sits_at_the_noise_floor() -> None:
    # the bench's own model on the measured schedule: what is left in a sliding window is the encoder's
    # quantisation and the sensors' noise, RSS per degree of freedom 1 within its scatter (1 +- 0.05 for the
    # ~8000 samples of a window); a stuck window may hold an unseen sub-count slip of the joint
    problem = prepare(records(), Predictor(ARM))
    rho = problem.s0 / problem.dof
    sliding = np.array([w.sign != 0 for w in problem.windows])
    assert np.all(np.abs(rho[sliding] - 1) < 0.05), rho[sliding]
    assert np.sum(rho[~sliding] > 1.2) <= 1


def test_the_predictor_steps_as_the_plant() -> None:
    # one source of truth: the tick matrices of the diagnosis are the kernel's (flexsym.bench.kernel.TickSteps, the
    # bench's stepper); tests/test_kernel.py holds the diagnosis' stepping of them to the bench's runs
    bench = Bench(ARM)
    tm = tick_matrices(bench.model, ARM.friction.Fv, 1 / ARM.sensors.sample_rate_hz)
    st = bench.stepper
    for a, b in ((tm.Phi, st.tick[0]), (tm.Gam, st.tick[1]), (tm.Phis, st.stuck_tick)):  # the 1e-10
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-10 * np.max(np.abs(b)))


def test_the_papers_case() -> None:
    # Feedforward only (eq. 11 + eq. 13), friction 50 % higher at one angle than the arm file says: the slews
    # end off target. The diagnosis must find it, and a slew re-planned with its compensation must end at least
    # 3 times closer (on the bench with the true friction).
    truth = parse_effect("position_dependent_friction:a=0.5,phase=1.57")
    moves = (Move(theta_i=math.pi / 2, theta_f=3 * math.pi / 2, T=2.5, controller="ff+fc"),
             Move(theta_i=3 * math.pi / 2, theta_f=5 * math.pi / 6, T=2.0, controller="ff+fc"))
    recs = records([str(truth)], moves=moves)
    assert abs(recs[0].columns["theta_c"][-1] - moves[0].theta_f) > 0.05  # the paper's residual joint error
    d = diagnose(recs, ARM, experiment=False)
    assert d.effect == "position_dependent_friction"
    e = fresh_experiment(ARM, d.augmented, moves[0], truth=augmented_arm(ARM, [truth]))
    assert abs(e.final_before) > 0.05 and abs(e.final_after) <= abs(e.final_before) / 3, (e.final_before,
                                                                                           e.final_after)


def test_an_arm_that_declares_the_effect() -> None:
    truth = parse_effect("position_dependent_friction:a=0.3,phase=1")
    recs = records([str(truth)])
    declared = augmented_arm(ARM, [truth])
    d = diagnose(recs, declared, experiment=False)
    assert d.effect == "none" and "position_dependent_friction" in d.ranking.skipped
    with pytest.raises(InputError, match="no candidate effect left to try.*declared in the arm file"):
        diagnose(recs, declared, effects=["position_dependent_friction"])
    with pytest.raises(InputError, match=r"\[effects.position_dependent_friction\] is declared already"):
        augmented_arm(declared, [truth])


def test_the_augmented_arm_file_closes_the_loop() -> None:
    truth = parse_effect("torque_gain:factor=0.9")
    d = diagnose(records([str(truth)]), ARM, move=Move(theta_f=math.pi, T=2.5))
    text = arm_to_toml(d.augmented)
    assert "[effects.torque_gain]" in text
    back = arm_from_toml(text)
    assert back == d.augmented and back.effects["torque_gain"]["factor"] == pytest.approx(0.9, rel=1e-3)
    # the bench reads the effect from the file: the replay with the augmented arm reproduces the records
    assert all(r.rms_after < 0.01 * r.rms_before for r in d.replays)
    # and a slew planned with it, the gain divided out of the command, tracks better than one planned without
    e = d.experiment
    assert e.rms_after < 0.5 * e.rms_before


def test_compensated_feedforward() -> None:
    plan = make_plan(planning_model(ARM), 2.0, 1.0, 0.0, 19)
    t = np.linspace(-0.1, 2.1, 501)
    plain = PlanLaw(plan, 0.0, 0.0, ARM.friction)
    same = CompensatedPlanLaw(plan, 0.0, 0.0, None, math.inf, compensation(ARM))
    zero = np.zeros_like(t)
    assert np.allclose(plain.evaluate(t, zero, zero)[1], same.evaluate(t, zero, zero)[1], atol=1e-15)
    arm = augmented_arm(ARM, [parse_effect("torque_gain:factor=0.8"), parse_effect("input_delay:delay=0.002"),
                              parse_effect("coulomb_friction:delta=0.01")])
    law = CompensatedPlanLaw(plan, 0.0, 0.0, None, math.inf, compensation(arm))
    ff = law.evaluate(t, zero, zero)[1]
    ahead = plan.evaluate(t + 0.002)
    inside = (t + 0.002 >= 0) & (t + 0.002 <= plan.T)
    expected = (ahead.tau_d + inside * ((ARM.friction.Fs + 0.01) * np.sign(ahead.dtheta_c)
                                        + ARM.friction.Fv * ahead.dtheta_c)) / 0.8
    assert np.allclose(ff, expected, atol=1e-12)
    # the payload goes into the planning model: J and the frequencies of the plan
    heavy = augmented_arm(ARM, [parse_effect("tip_payload:Mp=0.02")])
    assert planning_model(heavy).J == pytest.approx(ARM.J + 0.02 * ARM.beam.length**2)
    assert planning_model(heavy).modes.omega[0] < ModalModel(compute_modes(ARM)).modes.omega[0]


def test_refusals() -> None:
    good = records(moves=MOVES[:1])[0]
    cols = {k: v[::2] for k, v in good.columns.items()}
    cols["t"] = np.arange(len(cols["t"])) / 2000.0
    slow = dataclasses.replace(good, metadata={**good.metadata, "sample_rate_hz": 2000.0}, columns=cols,
                               source="slow.csv")
    with pytest.raises(InputError, match="slow.csv: sampled at 2000 Hz, but .* at 4000 Hz"):
        diagnose([good, slow], ARM)
    other = dataclasses.replace(good, metadata={**good.metadata, "arm": "another arm"}, source="other.csv")
    with pytest.raises(InputError, match="other.csv: taken on arm 'another arm'"):
        diagnose([good, other], ARM)
    short = dataclasses.replace(good, columns={k: v[:2000] for k, v in good.columns.items()}, source="short.csv")
    with pytest.raises(InputError, match="short.csv: 0.5 s is too short"):
        diagnose([short], ARM)
    still = dataclasses.replace(good, columns={**good.columns, "theta_c": np.zeros(good.n_samples)},
                                source="still.csv")
    with pytest.raises(InputError, match="still.csv: the joint does not move"):
        diagnose([still], ARM)
    blind = dataclasses.replace(good, columns={k: v for k, v in good.columns.items() if k != "theta_c"},
                                source="blind.csv")
    with pytest.raises(InputError, match="blind.csv: column 'theta_c' is required by the diagnosis"):
        diagnose([blind], ARM)
    with pytest.raises(InputError, match="no record given"):
        diagnose([], ARM)


@pytest.mark.slow
def test_confusion_grid(capsys) -> None:
    """Every effect at three sizes and two seeds, with PD and feedforward only; the table must be diagonal in
    all 66 cells but the known misses (KNOWN_MISSES, each with its reason). About
    10 min: `make test-slow`, run by .ci/run."""
    sizes = {
        "position_dependent_friction": ["a=0.5,phase=0", "a=0.2,phase=2", "a=0.05,phase=-1"],
        "coulomb_friction": ["delta=0.02", "delta=-0.01", "delta=0.003"],
        "viscous_friction": ["delta=0.02", "delta=-0.01", "delta=0.003"],
        "stribeck_friction": ["ratio=1.5,velocity=0.5", "ratio=1.8,velocity=0.3", "ratio=2.5,velocity=0.2"],
        "torque_gain": ["factor=0.95", "factor=1.1", "factor=0.99"],
        "input_delay": ["delay=0.003", "delay=0.001", "delay=0.00025"],
        "gravity": ["tilt=0.01,phase=0", "tilt=0.003,phase=2", "tilt=0.001,phase=-1"],
        "tip_payload": ["Mp=0.02", "Mp=0.005", "Mp=0.002"],
        "modal_damping": ["mode=1,factor=100", "mode=2,factor=10", "mode=3,factor=5"],
        "modal_frequency": ["mode=1,factor=1.05", "mode=2,factor=0.97", "mode=3,factor=1.02"],
        "none": ["", "", ""],
    }
    table: dict[str, Counter] = {}
    misses = set()
    for name, texts in sizes.items():
        table[name] = Counter()
        for i, text in enumerate(texts):
            for seed, controller in ((100 + i, None), (200 + i, "ff+fc")):
                effects = [] if name == "none" else [f"{name}:{text}"]
                d = diagnose(records(effects, seed=seed, controller=controller), ARM, experiment=False)
                table[name][d.effect] += 1
                if d.effect != name:
                    misses.add((name, text, controller or "ff+fc+pd"))
    found = sorted({f for row in table.values() for f in row})
    with capsys.disabled():
        print("\n  confusion table (rows: the effect in the data, columns: the answer)")
        print("  " + " " * 28 + " ".join(f"{f[:10]:>10s}" for f in found))
        for name, row in table.items():
            print(f"  {name:28s}" + " ".join(f"{row.get(f, 0):10d}" for f in found))
    cells = sum(sum(row.values()) for row in table.values())
    assert cells == 66
    assert misses <= set(KNOWN_MISSES), {"new misses": misses - set(KNOWN_MISSES)}


KNOWN_MISSES = {
    # the prediction takes the Stribeck level at the encoder's smoothed speed, which lags where the joint slows to a
    # stop, and a breakaway of 2.5 times the Coulomb level acts just there: the single Stribeck fit leaves 4.7x the
    # floor under the PD, and the pair search builds on that residual (stribeck_friction+hub_inertia+input_delay)
    ("stribeck_friction", "ratio=2.5,velocity=0.2", "ff+fc+pd"): "named with two extra effects",
}


def test_the_folds_are_the_moves() -> None:
    # two records of one move each: leave one move out (two folds, each move's windows together); one record of
    # one move: eight folds of windows dealt in turn
    two = prepare(records(), Predictor(ARM))
    assert two.by_move and set(two.folds) == {0, 1}
    assert all(two.folds[j] == w.record for j, w in enumerate(two.windows))
    one = prepare(records(moves=MOVES[:1]), Predictor(ARM))
    assert not one.by_move and one.folds.max() == min(FOLDS, len(one.windows)) - 1


def _replays(before: float, after: float) -> tuple[Replay, ...]:
    x = np.zeros(100)
    return (Replay("r.csv", before, after, 0.0, 0.0, x, x),)


def test_the_replay_vetoes_only_beyond_its_noise_band() -> None:
    # the numbers: a stiffness the windows confirm raises the whole-record replay from 0.007395 to
    # 0.007451 rad; inside a band of 1e-4 rad the answer stands, with a band of 1e-5 it is rejected and says why
    s = (parse_effect("beam_stiffness:factor=0.95"),)
    held = (1000.0, 5.0)
    assert _never_worse("beam_stiffness", s, held, _replays(0.007395, 0.007451), lambda reps: 1e-4, 0.0) == ()
    (rej,) = _never_worse("beam_stiffness", s, held, _replays(0.007395, 0.007451), lambda reps: 1e-5, 0.0)
    assert "beyond the replay's own noise band (1e-05 rad)" in rej["reason"]
    # a held-out error that rises by less than its noise (the spread of the folds) does not veto either
    assert _never_worse("beam_stiffness", s, (1000.0, 1003.0), _replays(1.0, 0.5), lambda reps: 0.0, 5.0) == ()
    (rej,) = _never_worse("beam_stiffness", s, (1000.0, 1010.0), _replays(1.0, 0.5), lambda reps: 0.0, 5.0)
    assert "held-out error of the windows rises" in rej["reason"]
    # the noise of a held-out difference: two standard errors of its per-fold spread, none with one fold
    assert held_out_noise(np.array([1.0, 3.0])) == pytest.approx(2.0 * math.sqrt(2.0) * math.sqrt(2.0))
    assert held_out_noise(np.array([4.0])) == 0.0


@pytest.mark.parametrize("s", [-1.7, -0.4, -0.001, 0.001, 0.4, 1.3, 2.5])
def test_a_channel_read_earlier_moves_its_signal_and_keeps_its_noise(s) -> None:
    # a 10 Hz sine sampled at 4 kHz moved by s ticks to the local cubic's error (2e-8 of its amplitude at half a
    # tick), and white noise kept where it is: what the fraction f = s - round(s) adds is its smooth part's weights
    # applied to the noise, RMS 0.19 |f| of it (0.094 at half a tick), bounded here by 0.2 |f| -- a timing of
    # -0.001 tick taken as -1 + 0.999 once added 0.18 of the noise
    k = np.arange(4000.0)
    inner = slice(10, -10)  # the ends are held
    moved = read_earlier(np.sin(2 * np.pi * k / 400), s)
    assert np.max(np.abs(moved[inner] - np.sin(2 * np.pi * (k - s) / 400)[inner])) < 1e-7
    noise = np.random.default_rng(0).normal(size=k.size)
    whole = int(round(s))
    kept = np.roll(noise, whole)[inner]  # the noise moved by the whole ticks only
    assert np.sqrt(np.mean((read_earlier(noise, s)[inner] - kept) ** 2)) <= 0.2 * abs(s - whole) + 1e-12
