"""Robustness maps (flexsym.studies.robustness, `flexsym robustness`): equal to one-at-a-time runs, on Dask local and
distributed, and the refusals."""

from __future__ import annotations

import json
import math
import socket
import time
from dataclasses import replace

import numpy as np
import pytest
import xarray as xr

from flexsym.bench.experiment import experiment
from flexsym.bench.laws import Move, PlannerTask, planner_law
from flexsym.bench.plant import Bench
from flexsym.cli import main
from flexsym.errors import InputError
from flexsym.files.armfile import preset
from flexsym.model.arm import Friction
from flexsym.model.modal import ModalModel
from flexsym.model.modes import compute_modes
from flexsym.studies.robustness import payload_effect, robustness, variant_effects

T, ANGLE = 1.2, math.pi
GRID = {"planners": ("polynomial", "zvd"), "freq_factors": (0.9, 1.1), "payloads": (0.0, 0.04),
        "friction_factors": (1.0, 1.5)}


@pytest.fixture(scope="module")
def arm():
    return preset("dma")


@pytest.fixture(scope="module")
def local_map(arm):
    return robustness(arm, T, ANGLE, **GRID, runs_per_task=4)


def test_map_equals_one_at_a_time_runs(arm, local_map):
    ds = local_map
    assert ds.sizes == {"freq": 2, "payload": 2, "friction": 2, "planner": 2}
    assert ds.attrs["runs"] == 16 and ds.attrs["engine"] == "dask-local"
    used = ds.attrs["torque_max_used"]
    move = PlannerTask(ModalModel(compute_modes(arm)), Move(theta_f=ANGLE, T=T, degree=19), arm.friction)
    for name in GRID["planners"]:
        law = planner_law(name, move)
        for f in GRID["freq_factors"]:
            for p in GRID["payloads"]:
                for k in GRID["friction_factors"]:
                    # the variant as a user would build it: modes computed from the physically changed arm, not
                    # scaled from the payload's
                    bench = Bench(_physical(arm, f, k), torque_max=used, effects=payload_effect(p))
                    out = experiment(bench, law, theta_i=0.0).outcome
                    cell = ds.sel(freq=f, payload=p, friction=k, planner=name)
                    assert cell.true_residual_tip_deflection_peak.item() == pytest.approx(
                        out.true_residual_tip_deflection_peak, rel=0, abs=1e-12)
                    assert cell.residual_tip_deflection_peak.item() == pytest.approx(
                        out.metrics.residual_tip_deflection_peak, rel=0, abs=1e-12)


def test_the_map_reads_like_the_comparison(local_map):
    v = 1e3 * local_map.true_residual_tip_deflection_peak.sel(payload=0.0, friction=1.0)
    # README (compare, T = 1.2 s): with the plant 10 % slow the polynomial leaves ~20 mrad, ZVD ~1.2 mrad
    assert 15 < v.sel(freq=0.9, planner="polynomial") < 25
    assert v.sel(freq=0.9, planner="zvd") < 2
    assert np.all(local_map.true_residual_tip_deflection_peak.values > 0)


def _physical(arm, f: float, k: float):
    """The arm of a variant: EI x f^2 (every frequency x f), Fs, Fv x k."""
    fr = arm.friction
    return replace(arm, beam=replace(arm.beam, EI=arm.beam.EI * f**2), friction=Friction(fr.Fs * k, fr.Fv * k))


def test_scaled_modes_equal_the_modes_of_the_scaled_arm(arm):
    for p in (0.0, 0.05):
        for f in (0.7, 1.3):
            # the variant's effects scale the payload's modes; the physical arm's are computed anew
            fast = Bench(arm, effects=variant_effects(p, f, 1.0)).model
            slow = Bench(_physical(arm, f, 1.0), effects=payload_effect(p)).model
            np.testing.assert_allclose(fast.modes.omega, slow.modes.omega, rtol=1e-13)
            np.testing.assert_allclose(fast.modes.dphi0, slow.modes.dphi0, rtol=1e-12)
            np.testing.assert_allclose(fast.A, slow.A, rtol=1e-12, atol=1e-9)
            assert fast.J == pytest.approx(slow.J, rel=1e-15)
            assert fast.J > arm.J or p == 0


def test_distributed_local_cluster_equals_the_local_run(arm, local_map):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(host="127.0.0.1", protocol="tcp", n_workers=2, threads_per_worker=1,
                                  processes=False, dashboard_address=None) as cluster:
        seen = []
        ds = robustness(arm, T, ANGLE, **GRID, runs_per_task=4, scheduler=cluster.scheduler_address,
                        progress=lambda done, total: seen.append((done, total)))
    assert ds.attrs["engine"] == "dask-distributed"
    assert seen[0] == (0, 4) and seen[-1] == (4, 4)
    for name in ("true_residual_tip_deflection_peak", "residual_tip_deflection_peak"):
        np.testing.assert_array_equal(ds[name].values, local_map[name].values)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_unreachable_scheduler_is_a_clear_error_within_10_s(arm):
    start = time.monotonic()
    with pytest.raises(InputError, match="^scheduler: no Dask scheduler answers at 'tcp://127.0.0.1:"):
        robustness(arm, T, ANGLE, planners=("rigid_pd",), scheduler=f"tcp://127.0.0.1:{_free_port()}")
    assert time.monotonic() - start < 10


@pytest.mark.parametrize("kw, message", [
    ({"planners": ("polynomial", "nope")}, "unknown planner 'nope'"),
    ({"planners": ()}, "at least one planner"),
    ({"freq_factors": (1.0, 0.0)}, "--freq: 0.0 must be a finite number > 0"),
    ({"friction_factors": (-1.0,)}, "--friction: -1.0 must be"),
    ({"payloads": (0.0, -0.01)}, "--payload: -0.01 must be a finite number >= 0"),
    ({"freq_factors": ()}, "--freq: at least one value"),
])
def test_library_refusals(arm, kw, message):
    with pytest.raises(InputError, match=message):
        robustness(arm, T, ANGLE, **kw)


@pytest.mark.parametrize("flags, message", [
    (["--freq", "0.8:1.2:0"], "--freq: the count in '0.8:1.2:0' must be an integer from 1 to 10000"),
    (["--freq", "1.2:0.8:5"], "--freq: stop 0.8 is below start 1.2"),
    (["--payload", "0:0.1:2.5"], "--payload: the count in '0:0.1:2.5'"),
    (["--payload=-0.02:0.05:3"], "--payload: -0.02 must be a finite number >= 0"),
    (["--freq", "0:1:3"], "--freq: 0.0 must be a finite number > 0"),
    (["--friction", "abc"], "--friction: 'abc' is not start:stop:count"),
    (["--planners", "polynomial,bogus"], "unknown planner 'bogus'"),
])
def test_cli_refusals(flags, message, capsys):
    assert main(["robustness", "--time", "1.2", *flags]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_cli_unreachable_scheduler(capsys):
    start = time.monotonic()
    assert main(["robustness", "--time", "1.2", "--planners", "rigid_pd",
                 "--scheduler", f"tcp://127.0.0.1:{_free_port()}"]) == 2
    assert "no Dask scheduler answers" in capsys.readouterr().err
    assert time.monotonic() - start < 10


def test_cli_json_netcdf_and_plot(tmp_path, capsys):
    nc, png = tmp_path / "map.nc", tmp_path / "map.png"
    assert main(["robustness", "--time", "1.2", "--planners", "rigid_pd,zv", "--freq", "0.9:1.1:3",
                 "--payload", "0:0.02:2", "--json", "--out", str(nc), "--plot", str(png)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["planners"] == ["rigid_pd", "zv"] and out["freq_factors"] == [0.9, 1.0, 1.1]
    assert out["payloads_kg"] == [0.0, 0.02] and "friction_factors" not in out
    assert out["runs"] == 12 and out["engine"] == "dask-local" and out["runs_per_s"] > 0
    for name in ("true_residual_tip_deflection_peak", "residual_tip_deflection_peak"):
        assert np.shape(out[name]["zv"]) == (3, 2)
    ds = xr.open_dataset(nc, engine="scipy")
    np.testing.assert_array_equal(ds.true_residual_tip_deflection_peak.sel(planner="zv").values[:, :, 0],
                                  out["true_residual_tip_deflection_peak"]["zv"])
    assert ds.payload.attrs["units"] == "kg"
    assert png.stat().st_size > 10_000


def test_cli_json_with_friction_axis(capsys):
    assert main(["robustness", "--time", "1.2", "--planners", "rigid_pd", "--friction", "0.5:1:2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["friction_factors"] == [0.5, 1.0]
    assert np.shape(out["residual_tip_deflection_peak"]["rigid_pd"]) == (1, 1, 2)
