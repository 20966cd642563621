"""The sympy derivation of the elastic joint (flexsym.model.symbolic) against its limits and the numeric modes."""

import math

import numpy as np
import sympy as sp
from scipy.optimize import brentq

from flexsym.model import symbolic as S
from flexsym.model.arm import Arm, Beam, Joint, ModesSpec, Payload
from flexsym.model.modes import compute_modes

L, EI, RHO, K, JM, MP = 0.7, 0.6, 4.0, 100.0, 1.0, 2.0  # the published case
TRIG = {S.s_: sp.sin(S.beta * S.ell), S.c_: sp.cos(S.beta * S.ell),
        S.sh_: sp.sinh(S.beta * S.ell), S.ch_: sp.cosh(S.beta * S.ell)}


def test_stiff_limit_is_the_rigid_joint_with_the_rotor_on_the_hub():
    rigid = S.characteristic_derived().subs(S.J0, S.J0 + S.Jm)
    assert sp.expand(S.joint_limit_stiff() - rigid) == 0


def test_soft_limit_is_a_free_rotor_beside_the_arm_with_its_hub():
    assert sp.expand(S.joint_limit_soft() - S.characteristic_derived()) == 0


def test_closed_form_through_the_rigid_equation():
    assert sp.expand(S.joint_characteristic() - S.joint_characteristic_closed()) == 0


def _roots_of_symbolic(count: int) -> np.ndarray:
    expr = S.joint_characteristic().subs(TRIG)
    f = sp.lambdify(S.beta, expr.subs({S.ell: L, S.rho: RHO, S.EI: EI, S.J0: 0, S.Mp: MP, S.Jp: 0,
                                       S.k_j: K, S.Jm: JM}), "numpy")

    def g(lam):
        return f(lam / L) * np.exp(-lam) / (1 + lam**4)

    grid = np.arange(0.05, 12.0, 1e-3)
    v = g(grid)
    idx = np.nonzero(np.sign(v[:-1]) * np.sign(v[1:]) < 0)[0][:count]
    return np.array([brentq(g, grid[i], grid[i + 1], xtol=1e-14, rtol=1e-15) for i in idx])


def _arm() -> Arm:
    return Arm("published", Beam(L, EI, RHO), 0.0, ModesSpec(3, (0.0,) * 3), Payload(MP, 0.0), joint=Joint(K, JM))


def test_symbolic_roots_are_the_numeric_modes():
    m = compute_modes(_arm(), 4)
    np.testing.assert_allclose(_roots_of_symbolic(4), m.lam, rtol=1e-11)


def test_symbolic_shape_and_normalisation_give_the_numeric_mode_data():
    """Cofactor shape at each numeric root, normalised by `joint_normalisation`: Theta, phi'(0), phi(l) as flexsym's."""
    m = compute_modes(_arm(), 3)
    phi, theta = S.joint_mode_shape()
    values = {S.ell: L, S.rho: RHO, S.EI: EI, S.J0: 0, S.Mp: MP, S.Jp: 0, S.k_j: K, S.Jm: JM}
    for i in range(3):
        at = {**values, S.beta: sp.Float(m.lam[i] / L, 30)}
        phi_i, theta_i = phi.subs(at), theta.subs(at)
        norm = float(S.joint_normalisation(phi_i, theta_i).subs(values))
        scale = math.copysign(1 / math.sqrt(norm), float(theta_i))
        assert math.isclose(float(theta_i) * scale, m.dphi0[i], rel_tol=1e-8)
        assert math.isclose(float(sp.diff(phi_i, S.x).subs(S.x, 0)) * scale, m.hub_slope[i], rel_tol=1e-8)
        assert math.isclose(float(phi_i.subs(S.x, L)) * scale, m.phi_tip[i], rel_tol=1e-8)
