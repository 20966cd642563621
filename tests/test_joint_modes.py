"""Modes of the elastic joint (flexsym.model.modes, 'Elastic joint') against an independent FE model and the limits.

The FE model (tests/fe_beam.py: Hermite cubic beam, consistent mass, a rotor dof tied to the hub rotation by
a spring) converges from above like h^4; each mode is taken from a mesh on which it is within 2e-6 of the
converged value (`fe_joint_lambdas`), so the 1e-5 agreement asked for is a real check.
"""

import dataclasses
import math

import numpy as np
import pytest
from fe_beam import fe_joint_lambdas, fe_joint_modes

from flexsym.errors import InputError
from flexsym.model.arm import Arm, Beam, Joint, ModesSpec, Payload
from flexsym.model.modes import (
    BeamRatios,
    JointModes,
    JointRatios,
    compute_modes,
    joint_eigen_count,
    joint_roots,
    roots,
)

L, EI, RHO = 0.7, 0.6, 4.0  # the published case's link


def _arm(k, Jm, J0=0.0, Mp=0.0, Jp=0.0, damping=0.0) -> Arm:
    return Arm("joint", Beam(L, EI, RHO), J0, ModesSpec(3, (0.0,)), Payload(Mp, Jp), joint=Joint(k, Jm, damping))


def _random_cases(count: int, seed: int) -> list[tuple[float, ...]]:
    """(k, Jm, J0, Mp, Jp): stiffness over 5 decades, rotor 4 decades, J0 zero or not, payload 0..3 kg."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(count):
        out.append((10 ** rng.uniform(-1, 4), 10 ** rng.uniform(-3, 1), (i % 2) * 10 ** rng.uniform(-4, -1),
                    rng.uniform(0, 3), (i % 3 == 0) * 10 ** rng.uniform(-4, -1)))
    return out


CASES = [(100.0, 1.0, 0.0, 2.0, 0.0), (100.0, 1.0, 0.0, 0.0, 0.0)] + _random_cases(6, 20261216)
IDS = [f"k={c[0]:.3g},Jm={c[1]:.3g},J0={c[2]:.2g},Mp={c[3]:.2g},Jp={c[4]:.2g}" for c in CASES]


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_frequencies_and_rotor_angles_match_fe(case):
    k, Jm, J0, Mp, Jp = case
    m = compute_modes(_arm(*case), 12)
    omega_fe = (fe_joint_lambdas(L, EI, RHO, J0, Mp, Jp, k, Jm, 12) / L) ** 2 * math.sqrt(EI / RHO)
    np.testing.assert_allclose(m.omega, omega_fe, rtol=1e-5, atol=0)
    # Rayleigh-Ritz bounds from above: the FE frequency is never below the exact one (beyond rounding)
    assert np.all(omega_fe >= m.omega * (1 - 1e-7))
    _, vec = fe_joint_modes(L, EI, RHO, J0, Mp, Jp, k, Jm, elements=60, count=6)
    # mode data: rotor angle and hub slope of the normalised shapes (FE vectors are M-normalised the same way)
    sign = np.sign(vec[-1])
    np.testing.assert_allclose(m.dphi0[:6], (vec[-1] * sign)[:6], rtol=1e-4)
    hub_fe = (vec[0] * sign)[:6]
    assert np.all(np.abs(m.hub_slope[:6] - hub_fe) <= 1e-4 * (np.abs(hub_fe) + np.abs(m.dphi0[:6]))), hub_fe


def test_twenty_modes_match_fe():
    case = (100.0, 1.0, 0.0, 2.0, 0.0)
    m = compute_modes(_arm(*case), 20)
    lam_fe = fe_joint_lambdas(L, EI, RHO, *case[2:], case[0], case[1], 20)
    np.testing.assert_allclose(m.lam, lam_fe, rtol=1e-5 / 2)  # lambda^2 ~ omega: half the frequency tolerance
    assert np.max(np.abs(m.mass_matrix() - np.eye(20))) < 1e-12


@pytest.mark.parametrize("case", CASES[:4], ids=IDS[:4])
def test_count_is_exact_against_fe(case):
    """The extended Wittrick-Williams count equals the number of FE eigenvalues below lambda (away from roots)."""
    k, Jm, J0, Mp, Jp = case
    r = JointRatios.of(_arm(*case))
    lam_fe, _ = fe_joint_modes(L, EI, RHO, J0, Mp, Jp, k, Jm, elements=200, count=20)
    rng = np.random.default_rng(3)
    grid = rng.uniform(0.02, lam_fe[-1], 300)
    grid = grid[np.min(np.abs(grid[:, None] - lam_fe[None, :]), axis=1) > 1e-4 * grid]
    counts = np.array([joint_eigen_count(x, r) for x in grid])
    np.testing.assert_array_equal(counts, 1 + np.sum(lam_fe[None, :] < grid[:, None], axis=1))


def test_orthonormal_and_rotor_positive():
    m = compute_modes(_arm(30.0, 0.2, 1e-3, 0.5, 1e-3), 10)
    assert isinstance(m, JointModes)
    assert np.max(np.abs(m.mass_matrix() - np.eye(10))) < 1e-12
    assert np.all(m.dphi0 > 0)


def test_stiff_joint_is_the_rigid_joint_with_the_rotor_on_the_hub():
    """k -> infinity: the modes of the rigid joint with J0 + Jm (and Theta_i -> phi_i'(0))."""
    Jm, J0, Mp = 0.05, 0.01, 0.3
    rigid = BeamRatios((J0 + Jm) / (RHO * L**3), Mp / (RHO * L), 0.0)
    want = roots(rigid, 6)
    for k, tol in ((1e5, 1e-2), (1e7, 1e-4), (1e9, 1e-6)):
        m = compute_modes(_arm(k, Jm, J0, Mp), 6)
        np.testing.assert_allclose(m.lam, want, rtol=tol)
        np.testing.assert_allclose(m.dphi0[:3], m.hub_slope[:3], rtol=10 * tol)


def test_soft_joint_separates_rotor_and_arm():
    """k -> 0: one low mode (rotor against arm, omega^2 -> k (1/Jm + 1/J_arm)), the rest the arm's with its hub."""
    Jm, J0, Mp = 0.05, 0.01, 0.3
    arm_alone = roots(BeamRatios(J0 / (RHO * L**3), Mp / (RHO * L), 0.0), 5)
    for k in (1e-2, 1e-4):
        a = _arm(k, Jm, J0, Mp)
        m = compute_modes(a, 6)
        J_arm = a.J - Jm
        assert m.omega[0] == pytest.approx(math.sqrt(k * (1 / Jm + 1 / J_arm)), rel=50 * k)
        np.testing.assert_allclose(m.lam[1:], arm_alone, rtol=50 * k)


def test_too_soft_a_joint_is_refused():
    with pytest.raises(InputError, match=r"^joint.stiffness is too small"):
        joint_roots(JointRatios.of(_arm(1e-10, 1.0)), 3)


def test_identified_values_replace_frequency_and_rotor_angle():
    arm = _arm(100.0, 1.0, 0.0, 2.0)
    model = compute_modes(arm, 3)
    ident = dataclasses.replace(arm, modes=ModesSpec(3, (0.0,) * 3, (0.35, 2.1, 6.4), (0.7, 0.14, 0.05)))
    m = compute_modes(ident)
    np.testing.assert_array_equal(m.frequencies_hz, [0.35, 2.1, 6.4])
    np.testing.assert_array_equal(m.dphi0, [0.7, 0.14, 0.05])
    np.testing.assert_array_equal(m.hub_slope, model.hub_slope)  # the shapes stay the model's
