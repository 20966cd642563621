"""The diagnosis on records of the second bench (tests/bench2.py, written apart from flexsym.bench.plant): its own
finite-element link, integrator, stick-slip, one tick of computation delay and a flooring encoder."""

import ast
import math
from pathlib import Path

import numpy as np
import pytest
from bench2 import Truth, _matrices, record

from flexsym.bench.experiment import simulated_record
from flexsym.bench.laws import Move
from flexsym.files.armfile import preset
from flexsym.model.modes import compute_modes
from flexsym.studies.diagnose import as_dict, diagnose
from flexsym.studies.diagnose.fit import prepare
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
}
#: a mode's damping hardly shows in the replay of PD slews (the loop damps the hub, the gauges see the ringing
#: in the windows): for those rows the replay must not get worse instead of halving
REPLAY_HALVES = {label for label, (name, _) in CATALOGUE.items() if name != "modal_damping"}
#: the issue's bar: at least 90 % of the catalogue rows on the diagonal (name, parameters, replay); a row off it
#: may add a second, small effect to the right one, never name another instead
DIAGONAL = 0.9
SIZE_TOL, PHASE_TOL, DAMPING_TOL = 0.05, 0.05, 0.1
#: disturbances no catalogue entry describes: the answer must be `unexplained` or `discovered`
OUTSIDE = {
    "cogging 0.005 N m, 8 cycles/rev": {"cogging": {"amplitude": 0.005, "k": 8}},
    "tip signals low-passed at 30 Hz": {"sensor_lowpass": {"hz": 30.0}},
    "base (5 J0) on a 20 Hz torsional spring": {"base_resonance": {"hz": 20.0, "ratio": 5.0, "zeta": 0.02}},
    "torque dead zone 0.01 N m": {"dead_zone": {"width": 0.01}},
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


@pytest.mark.slow
def test_the_second_bench_confusion_table(capsys) -> None:
    """Every row of the README's second-bench table: the catalogue's effects named with their parameters, the
    disturbances outside it `unexplained` or `discovered` (never a confident wrong name), clean records of five
    motions `none`. 22 diagnoses (`make test-slow`)."""
    rows, wrong, off_diagonal = [], {}, {}
    for label, (name, truth) in CATALOGUE.items():
        d = diagnose(records({name: truth}), ARM, experiment=False)
        rows.append(_row(label, d))
        found = {s.name: s.values for s in d.settings}
        if name not in found:
            wrong[label] = d.effect
        elif bad := _parameter_errors(name, truth, found[name]):
            wrong[label] = bad
        elif not d.error_after < (0.5 if label in REPLAY_HALVES else 1.0) * d.error_before:
            wrong[label] = (d.error_before, d.error_after)
        elif d.effect != name:
            off_diagonal[label] = d.effect
    for label, truth in OUTSIDE.items():
        d = diagnose(records(truth), ARM, experiment=False)
        rows.append(_row(label, d))
        if d.effect not in ("unexplained", "discovered"):
            wrong[label] = d.effect
        elif "cogging" in truth and d.effect == "discovered":  # then the harmonic must be the one found
            if abs(d.discovery.values.get("sin(8 theta)", 0.0) - 0.005) > 0.02 * 0.005:
                wrong[label] = d.discovery.values
    for label, moves in CLEAN.items():
        d = diagnose(records({}, seed=10, moves=moves), ARM, experiment=False)
        rows.append(_row(f"clean: {label}", d))
        if d.effect != "none":
            wrong[label] = (d.effect, d.floor.ratio)
    with capsys.disabled():
        print("\n  the second bench's confusion table (README):\n  " + "\n  ".join(rows))
    assert not wrong, wrong
    assert len(off_diagonal) <= (1 - DIAGONAL) * len(CATALOGUE), off_diagonal


def test_the_encoders_zero_is_fitted_per_record() -> None:
    # the second bench's encoder floors: it reads q/2 low on average, which the diagnosis fits as the encoder's
    # zero against theta_t (measured -1.97e-4 and -1.98e-4 rad for q/2 = 1.96e-4); the main bench rounds (about 1e-6)
    q = 2 * math.pi / ARM.sensors.encoder_counts_per_rev
    floored = prepare(records({}), Predictor(ARM)).encoder_offset
    assert np.allclose(floored, -q / 2, rtol=0.03), floored
    rounded = prepare([simulated_record(ARM, m, (), seed=i) for i, m in enumerate(MOVES)], Predictor(ARM))
    assert np.all(np.abs(rounded.encoder_offset) < 0.02 * q), rounded.encoder_offset
