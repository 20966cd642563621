"""The sympy derivation (flexsym.model.symbolic) against the paper's print and against the numeric modules.

What is compared: the characteristic equation term by term with the print; its limits; its zeros at
flexsym.model.modes' roots; the normalised mode shapes; eqs. (8)-(9) by partial fractions against the closed
form of flexsym.planning.output, with modal damping, for n_e = 1, 2, 3 (and symbolically for n_e = 1).
"""

import dataclasses

import mpmath as mp
import numpy as np
import pytest
import sympy as sp

from flexsym.files.armfile import preset
from flexsym.model import symbolic as S
from flexsym.model.arm import Payload
from flexsym.model.modal import ModalModel
from flexsym.model.modes import BeamRatios, compute_modes, roots
from flexsym.planning.output import design_output, undamped_c

beta, rho, J0, Mp, Jp = S.beta, S.rho, S.J0, S.Mp, S.Jp
s, c, sh, ch = S.s_, S.c_, S.sh_, S.ch_


def _differences(literal: bool) -> dict:
    return {t.factor: (t.derived, t.printed) for t in S.compare_with_paper(literal) if not t.agrees}


def _same(a: sp.Expr, b: sp.Expr) -> bool:
    return sp.expand(a - b) == 0


def test_printed_equation_as_printed_differs_in_four_terms():
    diff = _differences(literal=True)
    assert set(diff) == {Mp, Jp, J0, J0 * Jp * Mp}
    # the Mp term: the print has s*ch, the determinant s*sh
    assert _same(diff[Mp][0], -2 * beta * s * sh / rho) and _same(diff[Mp][1], -2 * beta * s * ch / rho)
    # the Jp term: the print has ch, the determinant c*ch
    assert _same(diff[Jp][0], -2 * beta**3 * c * ch / rho) and _same(diff[Jp][1], -2 * beta**3 * ch / rho)
    # '(1 + ch)' and '(1 - ch)' as printed, where the determinant has 1 + c ch and 1 - c ch
    assert _same(diff[J0][0], -beta**3 * (1 + c * ch) / rho) and _same(diff[J0][1], -beta**3 * (1 + ch) / rho)
    assert _same(diff[J0 * Jp * Mp][0], -beta**7 * (1 - c * ch) / rho**3)
    assert _same(diff[J0 * Jp * Mp][1], -beta**7 * (1 - ch) / rho**3)


def test_printed_equation_read_with_c_ch_still_differs_in_the_payload_terms():
    assert set(_differences(literal=False)) == {Mp, Jp}
    agreeing = {t.factor for t in S.compare_with_paper(literal=False) if t.agrees}
    assert agreeing == {sp.Integer(1), J0, J0 * Jp, J0 * Mp, Jp * Mp, J0 * Jp * Mp}


def test_determinant_limits():
    """J0 -> infinity (the J0 coefficient, Jp = 0): clamped beam with tip mass, mu lambda = Mp beta/rho.
    J0 = Mp = Jp = 0: c sh - s ch, i.e. tan = tanh (pinned beam)."""
    d = S.characteristic_derived()
    clamped = 1 + c * ch + Mp * beta / rho * (c * sh - s * ch)
    assert _same(sp.Poly(d, J0).coeff_monomial(J0).subs(Jp, 0), -beta**3 / rho * clamped)
    assert sp.Poly(d, J0).degree() == 1  # so d / J0 -> that coefficient as J0 -> infinity
    assert _same(d.subs({J0: 0, Mp: 0, Jp: 0}), c * sh - s * ch)


def test_bc_matrix_is_the_boundary_conditions():
    """Row by row, conditions (1) for phi e^{j omega t}, divided by EI (omega^2 = EI beta^4/rho)."""
    M = S.bc_matrix()
    x, ell = S.x, S.ell
    phi = S.mode_form()
    coeffs = sp.Matrix([S.A, S.B, S.C, S.D])
    w2 = beta**4 / rho
    expected = [phi.subs(x, 0),
                sp.diff(phi, x, 2).subs(x, 0) + J0 * w2 * sp.diff(phi, x).subs(x, 0),
                sp.diff(phi, x, 2).subs(x, ell) - Jp * w2 * sp.diff(phi, x).subs(x, ell),
                sp.diff(phi, x, 3).subs(x, ell) + Mp * w2 * phi.subs(x, ell)]
    for row, e in zip((M * coeffs), expected, strict=True):
        assert sp.simplify(row - e) == 0


TRIG = {s: sp.sin(beta * S.ell), c: sp.cos(beta * S.ell), sh: sp.sinh(beta * S.ell), ch: sp.cosh(beta * S.ell)}
RATIOS = [BeamRatios(1.888e-3 / (0.7733 * 0.655**3), 0.0, 0.0), BeamRatios(0.3, 2.0, 0.1),
          BeamRatios(1e-4, 50.0, 3.0), BeamRatios(30.0, 0.01, 1e-3)]


@pytest.mark.parametrize("r", RATIOS, ids=["dma", "moderate", "heavy-payload", "heavy-hub"])
def test_derived_equation_vanishes_at_numeric_roots(r):
    """At flexsym.model.modes.roots (20 modes) the sympy determinant, in 40-digit arithmetic, is zero to within one
    Newton step of relative size <= 1e-14 (measured <= 3e-16: the roots are correct to a few ulps)."""
    f = sp.lambdify((beta, S.ell, rho, J0, Mp, Jp), S.characteristic_derived().subs(TRIG), "mpmath")
    with mp.workdps(40):
        def g(lam):
            return f(lam, 1, 1, r.mu0, r.mup, r.etap)  # l = rho = 1: the non-dimensional form

        for lam in roots(r, 20):
            x = mp.mpf(lam)
            assert abs(g(x) / mp.diff(g, x)) <= 1e-14 * lam


@pytest.mark.parametrize(("Mp_", "Jp_"), [(0.0, 0.0), (0.2, 3e-3)])
def test_symbolic_mode_shapes_are_the_numeric_ones(Mp_, Jp_):
    """Cofactor mode shape, normalised by sympy (30-digit numbers substituted before integrating), against
    Modes.shape at five points, first three modes: 1e-9 of the shape's peak (measured <= 3e-15)."""
    arm = dataclasses.replace(preset("dma"), payload=Payload(Mp_, Jp_))
    modes = compute_modes(arm, 3)
    b = arm.beam
    xs = np.linspace(0, b.length, 5)
    phi = S.mode_shape()
    for i in range(3):
        num = {beta: sp.Float(modes.beta[i], 30), S.ell: sp.Float(b.length, 30), rho: sp.Float(b.rho, 30),
               J0: sp.Float(arm.J0, 30), Mp: sp.Float(Mp_, 30), Jp: sp.Float(Jp_, 30)}
        p = sp.expand(phi.subs(num))
        p = p / sp.sqrt(S.normalisation(p).subs(num))
        if sp.diff(p, S.x).subs(S.x, 0) < 0:  # the sign convention phi'(0) > 0
            p = -p
        sym = np.array([float(p.subs(S.x, v)) for v in xs])
        ref = modes.shape(xs)[i]
        assert np.max(np.abs(sym - ref)) <= 1e-9 * np.max(np.abs(ref)), np.max(np.abs(sym - ref))


# ---------------------------------------------------------------------------------------------
# Eqs. (8)-(9)

ZETA = [sp.Rational(1, 10000), sp.Rational(1, 1000), sp.Rational(8, 1000)]  # the paper's damping


def _exact_case(n: int, damped: bool = True):
    """Exact rationals close to the dma-identified values, and the ModalModel with the same numbers."""
    arm = preset("dma-identified")
    modes = compute_modes(arm, n)
    omega = [sp.nsimplify(round(float(w), 2)) for w in modes.omega]
    zeta = ZETA[:n] if damped else [sp.Integer(0)] * n
    dphi0 = [sp.nsimplify(round(float(v), 4)) for v in modes.dphi0]
    J = sp.Rational(arm.J)  # the exact binary value of the model's J
    model = ModalModel(dataclasses.replace(modes, omega=np.array([float(v) for v in omega]),
                                           zeta=np.array([float(v) for v in zeta]),
                                           dphi0=np.array([float(v) for v in dphi0])))
    return omega, zeta, dphi0, J, model


@pytest.mark.parametrize("n", [1, 2, 3])
def test_partial_fractions_equal_closed_form_eq9(n):
    """eq. (9) in double precision against exact partial fractions: 1e-12 relative (measured <= 4e-16; the
    closed form is a product of O(n) well-scaled factors, so a few ulps per factor)."""
    omega, zeta, dphi0, J, model = _exact_case(n)
    sym = S.design_output_partial_fractions(omega, zeta, dphi0, J)
    out = design_output(model)
    np.testing.assert_allclose(out.K, float(sym.K), rtol=1e-12)
    np.testing.assert_allclose(out.gamma, float(sym.gamma), rtol=1e-12)
    np.testing.assert_allclose(out.c, [float(v) for v in sym.c], rtol=1e-12)
    np.testing.assert_allclose(out.d, [float(v) for v in sym.d], rtol=1e-12)
    # eq. (8) with these coefficients has a constant numerator: tau -> y has no zeros
    tf = S.transfer_y(omega, zeta, dphi0, J, sym.gamma, sym.c, sym.d)
    assert S.numerator_degree(tf) == 0
    assert sp.simplify(tf - sym.K / (S.s**2 * sp.Mul(*[S.quad(w, z) for w, z in zip(omega, zeta, strict=True)]))) == 0


@pytest.mark.parametrize("n", [1, 3])
def test_a_wrong_coefficient_brings_zeros_back(n):
    """The numerator test can fail: perturbing one c_i or d_i makes the numerator of eq. (8) non-constant."""
    omega, zeta, dphi0, J, _ = _exact_case(n)
    sym = S.design_output_partial_fractions(omega, zeta, dphi0, J)
    c_bad = (sym.c[0] * sp.Rational(101, 100),) + sym.c[1:]
    assert S.numerator_degree(S.transfer_y(omega, zeta, dphi0, J, sym.gamma, c_bad, sym.d)) > 0
    d_bad = sym.d[:-1] + (sym.d[-1] + sp.Rational(1, 10**6),)
    assert S.numerator_degree(S.transfer_y(omega, zeta, dphi0, J, sym.gamma, sym.c, d_bad)) > 0


@pytest.mark.parametrize("n", [1, 2, 3])
def test_undamped_case_reduces_to_ref9(n):
    """zeta = 0: gamma = d_i = 0 and c_i = -1/(J phi_i'(0)) prod w_j^2/(w_j^2 - w_i^2), exactly and numerically."""
    omega, zeta, dphi0, J, model = _exact_case(n, damped=False)
    sym = S.design_output_partial_fractions(omega, zeta, dphi0, J)
    assert sym.gamma == 0 and all(d == 0 for d in sym.d)
    ref9 = [-1 / (J * dphi0[i]) * sp.Mul(*[omega[j]**2 / (omega[j]**2 - omega[i]**2) for j in range(n) if j != i])
            for i in range(n)]
    assert all(sp.simplify(a - b) == 0 for a, b in zip(sym.c, ref9, strict=True))
    out = design_output(model)
    assert out.gamma == 0 and np.all(out.d == 0)
    np.testing.assert_allclose(out.c, [float(v) for v in ref9], rtol=1e-12)
    np.testing.assert_allclose(undamped_c(model), out.c, rtol=1e-12)


def test_one_mode_fully_symbolic():
    """n_e = 1 with symbols: partial fractions give the closed form of eq. (9) identically."""
    w, z, p, J = sp.symbols("omega_1 zeta_1 phi_1 J", positive=True)
    sym = S.design_output_partial_fractions([w], [z], [p], J)
    sq = sp.sqrt(1 - z**2)
    rho1, sigma1 = 4 * w**3 * z * (1 - z**2), 2 * w**3 * (2 * z**2 - 1) * sq
    delta = w**2 / J / (rho1**2 + sigma1**2)  # Delta_1 (no k != i factors)
    a, b = delta * rho1, -delta * sigma1  # Gamma_1 = rho_1 - j sigma_1
    assert sp.simplify(sym.K - w**2 / J) == 0
    assert sp.simplify(sym.gamma + 2 * z / w) == 0
    assert sp.simplify(sym.c[0] - 2 * w / p * (a * z - b * sq)) == 0
    assert sp.simplify(sym.d[0] - 2 * a / p) == 0
    assert sp.simplify(sym.c[0] - (4 * z**2 - 1) / (J * p)) == 0  # the compact form
    assert S.numerator_degree(S.transfer_y([w], [z], [p], J, sym.gamma, sym.c, sym.d)) == 0
