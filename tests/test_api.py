"""The public Python API (flexsym/__init__.py): the calls of the README's "Python API" section, as written, in SI
units; errors that name the library's parameters; the python-control model against the modal transfer functions;
the API reference build."""

import importlib
import math
import pkgutil
import sys

import control as ct
import numpy as np
import pytest

import flexsym as fx
from flexsym.bench.plant import Bench
from flexsym.cli import main
from flexsym.model.lti import joint_pd_loop
from flexsym.model.modal import ModalModel
from flexsym.studies.identify.experiments import SweepDesign, run_profile, sweep_gains


@pytest.fixture(scope="module")
def arm():
    return fx.preset("dma")


@pytest.fixture(scope="module")
def plan(arm):
    return fx.plan(arm, theta_f=math.pi, T=2.2, degree=19)


def test_the_readme_calls_as_written(arm, plan, tmp_path) -> None:
    path = tmp_path / "arm.toml"
    fx.save_arm(arm, path)
    assert fx.load_arm(path) == arm
    m = fx.modes(arm, 5)
    assert len(m.frequencies_hz) == len(m.dphi0) == len(m.phi_tip) == 5 and m.J == pytest.approx(arm.J)
    assert m.frequencies_hz[:3] == pytest.approx([14.220, 34.384, 69.401], abs=5e-4)  # the README's table
    t = np.linspace(0.0, 2.2, 1001)
    assert plan.tau_d(t).shape == plan.theta_c_ref(t).shape == t.shape
    assert plan.theta_c_ref(np.array([0.0, 2.2])) == pytest.approx([0.0, math.pi], abs=1e-12)
    paper = fx.plan(fx.preset("dma-identified"), theta_f=math.pi, T=2.2, degree=19)
    assert paper.peak_torque == pytest.approx(0.9099, abs=5e-5)  # Sect. 4, as in the README
    run = fx.simulate(arm, plan, controller="ff+fc+pd", duration=3.2, seed=0)
    rec = run.to_record()
    assert rec.n_samples == 12800 and rec.metadata["arm"] == arm.name and rec.metadata["seed"] == 0
    fx.write_record(rec, tmp_path / "run.csv")  # either order, like save_arm(arm, path)
    back = fx.read_record(tmp_path / "run.csv")
    assert np.array_equal(back.columns["theta_c"], run.run.theta_c)
    ss = fx.statespace(arm, n_modes=3)
    assert isinstance(ss, ct.StateSpace) and ss.input_labels == ["tau"]
    assert ss.output_labels == ["theta_c", "theta_t", "tip_deflection", "theta", "tip_acc"]
    out = fx.generate_c(arm, tmp_path / "gen", degree=19)
    assert (tmp_path / "gen" / "flexsym_torque.c").is_file() and "flexsym_torque.h" in out.files


def test_identify_and_diagnose(arm, slew_record_path) -> None:
    design = SweepDesign(f0=5.0, f1=80.0, duration=10.0, amplitude=0.15)
    bench = Bench(arm, 8)
    sweep = run_profile(bench, design.profile(arm), sweep_gains(design), seed=3).to_record()
    fit = fx.identify(sweep, output="theta_c", modes=3)
    assert fit.frequencies_hz == pytest.approx(fx.modes(arm, 3).frequencies_hz, rel=2e-3)
    slew = fx.read_record(slew_record_path)
    with pytest.raises(fx.InputError, match="slew cannot serve"):  # a rest-to-rest slew excites no resonance
        fx.identify(slew, output="theta_c", modes=3)
    d = fx.diagnose([slew], arm, experiment=False)
    assert d.effect == "none" and d.error_after == d.error_before


def test_public_names_stay_functions_after_every_module_is_imported() -> None:
    # fx.plan, fx.modes, ... share their names with modules (flexsym/__init__.py says why this holds)
    for info in pkgutil.walk_packages(fx.__path__, "flexsym."):
        if not info.name.startswith("flexsym.cli"):
            importlib.import_module(info.name)
    for name in ("plan", "modes", "identify", "diagnose", "generate_c", "simulate", "statespace", "robustness"):
        assert callable(getattr(fx, name)) and not isinstance(getattr(fx, name), type(sys)), name
    assert set(fx.__all__) <= set(dir(fx))


def test_errors_name_the_parameter_and_the_cli_the_flag(arm, capsys) -> None:
    with pytest.raises(fx.InputError, match=r"^T must be a finite duration > 0 s") as err:
        fx.plan(arm, theta_f=1.0, T=-1.0)
    assert err.value.param == "T"
    assert main(["plan", "--preset", "dma", "--time", "-1"]) == 2
    assert capsys.readouterr().err.startswith("error: --time must be a finite duration > 0 s")
    with pytest.raises(fx.InputError, match=r"^duration must be a finite time longer than the move"):
        fx.simulate(arm, fx.plan(arm, theta_f=1.0, T=1.0), duration=0.5)
    with pytest.raises(fx.InputError, match=r"^plant_modes: the number of modes"):
        fx.simulate(arm, fx.plan(arm, theta_f=1.0, T=1.0), plant_modes=0)


def test_the_statespace_is_the_modal_model(arm) -> None:
    # poles: the double rigid pole at 0 and -zeta w +- j w sqrt(1 - zeta^2) per mode
    m = fx.modes(arm, 3)
    ss = fx.statespace(arm, n_modes=3)
    p = np.sort_complex(ss.poles())
    expect = np.concatenate([[0, 0], -m.zeta * m.omega + 1j * m.omega * np.sqrt(1 - m.zeta**2),
                             -m.zeta * m.omega - 1j * m.omega * np.sqrt(1 - m.zeta**2)])
    assert np.allclose(p, np.sort_complex(expect), atol=1e-9 * m.omega[-1])
    # frequency response against the partial-fraction form of the transfer functions (another code path)
    s = 1j * 2 * np.pi * np.array([1.0, 14.0, 30.0, 90.0])
    model = ModalModel(m)
    for k, name in enumerate(ss.output_labels):
        got = np.array([ss(si)[k, 0] for si in s])
        C, D = model.output(name)
        if name == "tip_acc":  # s^2 theta_t(s) / tau(s)
            ref = s**2 * model.transfer("theta_t", s)
        else:
            ref = model.transfer(name, s)
        assert np.allclose(got, ref, rtol=1e-9), name


def test_the_joint_pd_loop_has_the_roots_of_its_characteristic_equation(arm) -> None:
    # closed-loop poles p solve 1 + (kp + kd p) G_c(p) = 0, G_c = theta_c / tau in partial fractions
    model = ModalModel(fx.modes(arm, 3))
    kp, kd = 36.25, 0.02
    poles = joint_pd_loop(model, kp, kd).poles()
    assert len(poles) == 2 * 3 + 2 and np.all(poles.real < 0)
    g = model.transfer("theta_c", poles)
    assert np.max(np.abs(1 + (kp + kd * poles) * g) / (1 + np.abs((kp + kd * poles) * g))) < 1e-8
