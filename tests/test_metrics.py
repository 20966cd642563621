"""Metrics of a slew on signals whose answers are known by construction, and on the example record."""

import math

import numpy as np
import pytest

from flexsym.bench.laws import make_controller
from flexsym.bench.metrics import slew_metrics, tracking_metrics
from flexsym.errors import InputError
from flexsym.files.armfile import preset
from flexsym.files.record import read_record
from flexsym.model.modal import ModalModel
from flexsym.model.modes import compute_modes
from flexsym.planning.plan import make_plan

RATE = 1000.0
T = 1.0
Q = 0.01  # encoder step of the synthetic signals, rad


def _signals():
    t = np.arange(3001) / RATE
    tau = np.where(t < 0.5, 1.5, -2.0) * (t < T)
    theta_f = 1.0
    ref = np.clip(t / T, 0, 1) * theta_f
    theta_c = Q * np.round(ref / Q)
    # hunting: +1 count at 1.2 s, back at 1.3 s, +1 at 1.5 s, back at 1.6 s, -1 at 1.9 s (5 changes)
    for a, b, d in ((1.2, 1.3, 1), (1.5, 1.6, 1), (1.9, 2.5, -1)):
        theta_c[(t >= a) & (t < b)] += d * Q
    bend = 0.002 * np.sin(2 * np.pi * 10 * t) * (t >= T) * np.exp(-(t - T))
    theta_t = theta_c + bend + 0.05 * (t > 0.4) * (t < 0.45)  # a 0.05 rad tip error during the motion
    tip_acc = 3.0 * np.sin(2 * np.pi * 10 * t) * (t >= T)
    return t, tau, theta_c, theta_t, tip_acc, ref, theta_f


def test_metrics_of_known_signals() -> None:
    t, tau, theta_c, theta_t, tip_acc, ref, theta_f = _signals()
    m = slew_metrics(t, tau, theta_c, theta_t, tip_acc, T=T, theta_f=theta_f, theta_c_ref=ref, theta_t_ref=ref,
                     resolution=Q, window=1.0, band=0.005)
    assert m.peak_torque == 2.0
    assert m.final_joint_error == pytest.approx(0.0, abs=1e-12)
    assert m.peak_joint_error == pytest.approx(Q, rel=1e-9)  # the hunting counts; rounding is within Q/2
    assert m.peak_tip_error == pytest.approx(0.05 + Q / 2, abs=Q / 2)
    # window [1, 2] s: 1001 samples, 10 whole periods of 3 sin and zeros at both ends
    assert m.residual_tip_acc_rms == pytest.approx(3.0 * math.sqrt(500 / 1001), rel=1e-12)
    assert m.residual_tip_acc_peak == pytest.approx(3.0, rel=1e-6)
    # the bending 0.002 sin(20 pi t) e^-(t - 1) peaks on the 1 kHz grid at its first crest, t = 1.025 s
    assert m.residual_tip_deflection_peak == pytest.approx(0.002 * math.exp(-0.025), rel=1e-12)
    assert m.hunting_counts == 5
    # |theta_t - 1| > 0.005 until the -1 count ends at 2.5 s; after it only 5e-4 of bending is left
    assert m.settling_time == pytest.approx(2.5)
    # a band the tip never reaches: not settled
    m = slew_metrics(t, tau, theta_c, theta_t - 1.0, tip_acc, T=T, theta_f=theta_f, theta_c_ref=ref,
                     theta_t_ref=ref, resolution=Q)
    assert m.settling_time is None
    # an ideal encoder counts every change of theta_c
    m = slew_metrics(t, tau, theta_c + 1e-9 * t, theta_t, tip_acc, T=T, theta_f=theta_f, theta_c_ref=ref,
                     theta_t_ref=ref, resolution=0.0)
    assert m.hunting_counts == 1000
    assert set(m.as_dict()) == {"peak_torque", "final_joint_error", "peak_joint_error", "peak_tip_error",
                                "residual_tip_acc_rms", "residual_tip_acc_peak", "residual_tip_deflection_peak",
                                "hunting_counts", "settling_time"}


@pytest.mark.parametrize(("window", "band", "match"), [
    (2.5, 0.01, "^window: the data end at t = 3 s, before T \\+ window = 3.5 s"),
    (0.0, 0.01, "^window must be a finite time > 0"),
    (float("nan"), 0.01, "^window"),
    (1.0, -1.0, "^band must be > 0"),
])
def test_metrics_refusals(window, band, match) -> None:
    t, tau, theta_c, theta_t, tip_acc, ref, theta_f = _signals()
    with pytest.raises(InputError, match=match):
        slew_metrics(t, tau, theta_c, theta_t, tip_acc, T=T, theta_f=theta_f, theta_c_ref=ref, theta_t_ref=ref,
                     resolution=Q, window=window, band=band)


def test_metrics_need_the_tip_columns(slew_record_path) -> None:
    record = read_record(slew_record_path)
    arm = preset("dma")
    law = make_controller("ff+fc+pd", make_plan(ModalModel(compute_modes(arm)), 2.2, math.pi, 0.0, 19), arm).law
    m = tracking_metrics(record.columns, law, resolution=2 * math.pi / 16000)
    # the bench's own run of the paper's move within the arm's 1 N m: clipped (the plan needs 1.044 N m)
    assert m.peak_torque == 1.0 and abs(m.final_joint_error) < 4 * 2 * math.pi / 16000
    columns = dict(record.columns)
    del columns["tip_acc"]
    with pytest.raises(InputError, match="rec: column 'tip_acc' is required by the metrics"):
        tracking_metrics(columns, law, resolution=0.0, source="rec")
