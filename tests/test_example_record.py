"""The example records of another simulator (the paper's 180 deg / 2.2 s slew with ff+fc+pd on the dma arm, and
an out-and-back pair of them with the link's channels latched a tick late), where they exist (example_record.py):
the first reads, its metrics are those the README reports, identification refuses it with the reason; the
diagnosis names no effect in either, and finds the latch. Without them these tests skip with that reason."""

import math

import pytest
from example_record import EXAMPLE_RECORD, LATCHED_RECORD, needs_example_record, needs_latched_record

from flexsym.bench.laws import make_controller
from flexsym.bench.metrics import tracking_metrics
from flexsym.errors import InputError
from flexsym.files.armfile import preset
from flexsym.files.record import read_record
from flexsym.model.modal import ModalModel
from flexsym.model.modes import compute_modes
from flexsym.planning.plan import make_plan
from flexsym.studies.diagnose import as_dict, diagnose
from flexsym.studies.identify import identify_modes


@pytest.fixture(scope="module")
def example():
    return read_record(EXAMPLE_RECORD)


@needs_example_record
def test_it_reads(example) -> None:
    assert example.n_samples == 12800 and example.sample_rate_hz == 4000.0
    assert list(example.columns) == ["t", "tau", "theta_c", "theta_t", "tip_acc"] + [f"kappa_{k}" for k in range(1, 8)]
    assert example.metadata["controller"]["kp"] == 36.25


@needs_example_record
def test_its_metrics(example) -> None:
    # a regression on the numbers in the README: its friction compensation stays on after T and walks the joint
    # (44 count changes in [T, T + 1 s])
    arm = preset("dma")
    law = make_controller("ff+fc+pd", make_plan(ModalModel(compute_modes(arm)), 2.2, math.pi, 0.0, 19), arm).law
    m = tracking_metrics(example.columns, law, resolution=2 * math.pi / 16000)
    assert m.peak_torque == 1.0
    assert m.hunting_counts == 44
    assert abs(m.final_joint_error) < 1e-8
    assert m.residual_tip_acc_rms == pytest.approx(1.882, rel=1e-3)


@needs_example_record
def test_identification_refuses_it(example) -> None:
    for output in ("theta_c", "tip_acc"):
        with pytest.raises(InputError, match=r"dma_slew_180deg.csv: .* 0 resonance\(s\) .*slew cannot serve"):
            identify_modes(example, output, 3)


@needs_example_record
def test_the_diagnosis_names_no_effect_and_finds_nothing_material(example) -> None:
    # Made by another simulator with no effect beyond the arm file, but with 8 modes whose higher modes' static
    # bending is truncated, so its link signals are not those of a converged beam: the declared arm predicts it
    # 1.2 times the record's noise floor away once its link channels' one-tick latch is taken out (the tip
    # accelerometer and the root gauge stand out, 1.9 and 1.7 times their floor). That is significant, but
    # the angles the user cares about, the joint's and the tip's, sit on their floor (less than a third of the
    # encoder's quantisation error RMS above it): nothing material is left, so the verdict is `none` (the
    # materiality rule), and no catalogued candidate or library term accounts for much of the gap.
    d = diagnose([example], preset("dma"), experiment=False)
    assert d.effect == "none" and d.settings == () and d.error_after == d.error_before
    assert d.floor.significant and not d.materiality.material
    assert d.ranking.excess > 0 and d.ranking.singles[0].gain < 0.2 * d.ranking.excess
    ev = d.evidence
    assert 1.1 < ev["rms_over_floor"] < 3.0
    assert ev["position_harmonics"][0]["share"] < 0.2
    assert max(abs(ev["velocity_sign"]), abs(ev["acceleration"])) < 0.3
    timing = as_dict(d)["channel_timing"]["values"][0]
    assert abs(timing["theta_t"] - 1.0) <= 0.1, timing


@pytest.fixture(scope="module")
def latched():
    return read_record(LATCHED_RECORD)


@needs_latched_record
def test_the_latched_record_is_none_with_its_skew(latched) -> None:
    # two slews out and back with 20 modes and the link's channels latched one tick after the encoder, no
    # effect: the skew is fitted as a trait of the acquisition (each channel the record times, standard error
    # below 0.05 tick, within 0.1 tick of one), and the verdict is none (1.87 times the floor without the timing,
    # 1.10 with it, nothing material in the angles)
    d = diagnose([latched], preset("dma"), experiment=False)
    assert d.effect == "none" and d.settings == (), (d.effect, d.floor.ratio)
    out = as_dict(d)
    values, errors = out["channel_timing"]["values"][0], out["channel_timing"]["standard_error"][0]
    timed = {c: v for c, v in values.items() if errors[c] is not None and errors[c] < 0.05}
    assert {"theta_t", "tip_acc", "kappa_1"} <= set(timed), errors
    assert all(abs(v - 1.0) <= 0.1 for v in timed.values()), timed
    assert d.floor.ratio < 1.2 and not d.materiality.material
    assert out["detection_limits"]["input_delay"]["size"] < 1e-4  # a delay of 0.1 ms would have shown, in s
