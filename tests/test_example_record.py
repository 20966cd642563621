"""The example record of another simulator (the paper's 180 deg / 2.2 s slew with ff+fc+pd on the dma arm), where
it exists (example_record.py): it reads, its metrics are those the README reports, identification refuses it
with the reason, and the diagnosis names no effect (it reports the gap
between the two simulators as unexplained). Without it these tests skip with that reason."""

import math

import pytest
from example_record import EXAMPLE_RECORD, needs_example_record

from flexsym.bench.laws import make_controller
from flexsym.bench.metrics import tracking_metrics
from flexsym.errors import InputError
from flexsym.files.armfile import preset
from flexsym.files.record import read_record
from flexsym.model.modal import ModalModel
from flexsym.model.modes import compute_modes
from flexsym.planning.plan import make_plan
from flexsym.studies.diagnose import diagnose
from flexsym.studies.identify import identify_modes

pytestmark = needs_example_record


@pytest.fixture(scope="module")
def example():
    return read_record(EXAMPLE_RECORD)


def test_it_reads(example) -> None:
    assert example.n_samples == 12800 and example.sample_rate_hz == 4000.0
    assert list(example.columns) == ["t", "tau", "theta_c", "theta_t", "tip_acc"] + [f"kappa_{k}" for k in range(1, 8)]
    assert example.metadata["controller"]["kp"] == 36.25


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


def test_identification_refuses_it(example) -> None:
    for output in ("theta_c", "tip_acc"):
        with pytest.raises(InputError, match=r"dma_slew_180deg.csv: .* 0 resonance\(s\) .*slew cannot serve"):
            identify_modes(example, output, 3)


def test_the_diagnosis_names_no_effect_and_reports_the_simulators_gap(example) -> None:
    # made by another simulator with no effect beyond the arm file: the declared arm predicts it 1.8x the record's
    # noise floor away (its encoder zero, fitted, sits 1.4 counts below the tip sensor's; theta_c and theta_t stand
    # out in the windows of peak speed, where the two simulators' numerics differ by about two encoder counts).
    # No catalogued candidate explains that consistently, so nothing is
    # named and the declared arm is handed back; the gap is significant, so it is reported as unexplained, and no
    # library term (position harmonic, velocity, acceleration) accounts for much of it.
    d = diagnose([example], preset("dma"), experiment=False)
    assert d.effect == "unexplained" and d.settings == () and d.error_after == d.error_before
    assert d.ranking.excess > 0 and d.ranking.singles[0].gain < 0.2 * d.ranking.excess
    ev = d.evidence
    assert 1.1 < ev["rms_over_floor"] < 3.0
    assert ev["position_harmonics"][0]["share"] < 0.2
    assert max(abs(ev["velocity_sign"]), abs(ev["acceleration"])) < 0.3
