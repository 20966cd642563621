"""Symbolic derivation with sympy: the characteristic equation, mode shapes, eqs. (8)-(9).

This module is the independent reference the numeric modules are tested against; nothing in
the planning path imports it.

Finding (see README): the determinant of the boundary conditions (1) with the mode form (2),
divided by -2 beta^7, differs from the characteristic equation printed in the paper in two
terms, and the print's "(1 + ch)" and "(1 - ch)" must be read as 1 + c ch and 1 - c ch:

    printed  -(2 Mp/rho) beta s ch        derived  -(2 Mp/rho) beta s sh
    printed  -(2 Jp/rho) beta^3 ch        derived  -(2 Jp/rho) beta^3 c ch

`compare_with_paper()` returns the term-by-term table. For the paper's own arm (Mp = Jp = 0)
neither misprint matters once 1 + c ch is read.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import sympy as sp

beta, ell, rho, EI, J0, Mp, Jp, x = sp.symbols("beta ell rho EI J_0 M_p J_p x", positive=True)
A, B, C, D = sp.symbols("A B C D")
s_, c_, sh_, ch_ = sp.symbols("s c sh ch")  # sin, cos, sinh, cosh of beta*ell
s = sp.Symbol("s")  # Laplace variable


def mode_form() -> sp.Expr:
    """Eq. (2): phi(x) = A sin(beta x) + B cos(beta x) + C sinh(beta x) + D cosh(beta x)."""
    return A * sp.sin(beta * x) + B * sp.cos(beta * x) + C * sp.sinh(beta * x) + D * sp.cosh(beta * x)


@cache
def bc_matrix() -> sp.Matrix:
    """4x4 matrix of the boundary conditions (1) on (A, B, C, D) for a free vibration.

    Each mode moves as phi(x) e^{j omega t}, so second time derivatives are -omega^2 with
    omega^2 = EI beta^4/rho; theta and tau drop out of a mode (J theta'' = tau = 0), and
    every condition is divided by EI.
    """
    phi = mode_form()
    d = [sp.diff(phi, x, k) for k in range(4)]
    w2 = beta**4 / rho  # omega^2 / EI
    conds = [
        d[0].subs(x, 0),  # w(0) = 0
        d[2].subs(x, 0) + J0 * w2 * d[1].subs(x, 0),  # EI w''(0) = J0 w''_t'(0)
        d[2].subs(x, ell) - Jp * w2 * d[1].subs(x, ell),  # EI w''(l) = -Jp w''_t'(l)
        d[3].subs(x, ell) + Mp * w2 * d[0].subs(x, ell),  # EI w'''(l) = Mp w''_t(l)
    ]
    return sp.Matrix([[sp.expand(e).coeff(v) for v in (A, B, C, D)] for e in conds])


def _in_scsh(expr: sp.Expr) -> sp.Expr:
    """Rewrite in s, c, sh, ch with s^2 = 1 - c^2 and sh^2 = ch^2 - 1 (a canonical form)."""
    e = sp.expand(expr.subs({sp.sin(beta * ell): s_, sp.cos(beta * ell): c_,
                             sp.sinh(beta * ell): sh_, sp.cosh(beta * ell): ch_}))
    e = sp.expand(e.subs(sh_**2, ch_**2 - 1))
    e = sp.expand(e.subs(s_**2, 1 - c_**2))
    return e


@cache
def characteristic_derived() -> sp.Expr:
    """The determinant of `bc_matrix`, normalised as the paper's equation (divided by -2 beta^7)."""
    return _in_scsh(bc_matrix().det() / (-2 * beta**7))


def characteristic_printed(literal: bool = True) -> sp.Expr:
    """The characteristic equation as printed in the paper (Sect. 2).

    literal=True reads "(1 + ch)" and "(1 - ch)" as printed (cosh alone); literal=False
    reads them as 1 + c ch and 1 - c ch, the evident intent.
    """
    one_p = 1 + (ch_ if literal else c_ * ch_)
    one_m = 1 - (ch_ if literal else c_ * ch_)
    return _in_scsh(
        (c_ * sh_ - s_ * ch_) - 2 * Mp / rho * beta * s_ * ch_
        - Mp / rho**2 * beta**4 * (J0 + Jp) * (c_ * sh_ - s_ * ch_) - 2 * Jp / rho * beta**3 * ch_
        - J0 / rho * beta**3 * one_p + J0 * Jp / rho**2 * beta**6 * (c_ * sh_ + s_ * ch_)
        - J0 * Jp * Mp / rho**3 * beta**7 * one_m
    )


@dataclass(frozen=True)
class TermComparison:
    factor: sp.Expr  #: monomial in J0, Mp, Jp
    derived: sp.Expr
    printed: sp.Expr

    @property
    def agrees(self) -> bool:
        return sp.expand(self.derived - self.printed) == 0


def compare_with_paper(literal: bool = True) -> list[TermComparison]:
    """Term-by-term comparison of the derived and printed equations, grouped by J0^a Mp^b Jp^c."""
    der = sp.Poly(characteristic_derived(), J0, Mp, Jp)
    pri = sp.Poly(characteristic_printed(literal), J0, Mp, Jp)
    monos = sorted(set(der.monoms()) | set(pri.monoms()))
    out = []
    for mono in monos:
        factor = J0 ** mono[0] * Mp ** mono[1] * Jp ** mono[2]
        out.append(TermComparison(factor, sp.factor(der.coeff_monomial(mono)), sp.factor(pri.coeff_monomial(mono))))
    return out


def mode_shape() -> sp.Expr:
    """phi(x) of eq. (2) with (A, B, C, D) the cofactors of the first three conditions (unnormalised).

    At a root beta_i the fourth condition holds too, and this is the mode shape up to scale.
    """
    M = bc_matrix()
    cof = [M[:3, [j for j in range(4) if j != k]].det() * (-1) ** k for k in range(4)]
    return mode_form().subs(dict(zip((A, B, C, D), cof, strict=True)))


def normalisation(phi: sp.Expr) -> sp.Expr:
    """int_0^l rho phi^2 dx + J0 phi'(0)^2 + Mp phi(l)^2 + Jp phi'(l)^2 (docs/arm-format.md)."""
    dphi = sp.diff(phi, x)
    return (rho * sp.integrate(sp.expand(phi**2), (x, 0, ell)) + J0 * dphi.subs(x, 0) ** 2
            + Mp * phi.subs(x, ell) ** 2 + Jp * dphi.subs(x, ell) ** 2)


# ---------------------------------------------------------------------------------------------
# Eqs. (8)-(9)


def quad(omega: sp.Expr, zeta: sp.Expr) -> sp.Expr:
    return s**2 + 2 * zeta * omega * s + omega**2


def transfer_y(omega, zeta, dphi0, J, gamma, c, d) -> sp.Expr:
    """Left side of eq. (8): (gamma s + 1)/(J s^2) + sum (d_i s + c_i) phi_i'(0) / p_i(s), p_i = `quad`.

    Arguments are sympy expressions (symbols or exact numbers).
    """
    return (gamma * s + 1) / (J * s**2) + sum(
        (di * s + ci) * p / quad(w, z) for w, z, p, ci, di in zip(omega, zeta, dphi0, c, d, strict=True))


def transfer_theta_c(omega, zeta, dphi0, J) -> sp.Expr:
    """tau -> theta_c from eqs. (3), (5), (6): 1/(J s^2) + sum phi_i'(0)^2/(s^2 + 2 zeta_i omega_i s + omega_i^2)."""
    return 1 / (J * s**2) + sum(p**2 / quad(w, z) for w, z, p in zip(omega, zeta, dphi0, strict=True))


@dataclass(frozen=True)
class SymbolicOutput:
    K: sp.Expr
    gamma: sp.Expr
    c: tuple[sp.Expr, ...]
    d: tuple[sp.Expr, ...]


def design_output_partial_fractions(omega, zeta, dphi0, J) -> SymbolicOutput:
    """Eq. (9) by partial fractions, as the paper derives it.

    K is fixed by the double pole at s = 0 (its coefficient must be 1/J); expanding
    K/(s^2 prod p_i) into partial fractions and matching it with the left side of eq. (8)
    term by term gives gamma (from the 1/s term) and c_i, d_i (from each quadratic).
    Arguments may be symbols or exact numbers; with exact rationals this is fast for n_e <= 3.
    """
    n = len(omega)
    prod_w2 = sp.Mul(*[w**2 for w in omega])
    K = prod_w2 / J
    rhs = K / (s**2 * sp.Mul(*[quad(w, z) for w, z in zip(omega, zeta, strict=True)]))
    terms = sp.Add.make_args(sp.apart(sp.together(rhs), s))
    by_den: dict[int, sp.Expr] = {}
    inv_s = inv_s2 = sp.Integer(0)
    for t in terms:
        num, den = sp.fraction(sp.factor(t))
        den_poly = sp.Poly(den, s)
        if den_poly.degree() == 2 and sp.Poly(den_poly.monic(), s).all_coeffs()[1:] == [0, 0]:
            inv_s2 += num / den_poly.LC()
            continue
        if den_poly.degree() == 1:
            inv_s += num / den_poly.LC()
            continue
        monic = den_poly.monic()
        for i, (w, z) in enumerate(zip(omega, zeta, strict=True)):
            if sp.simplify(monic.as_expr() - quad(w, z)) == 0:
                by_den[i] = sp.Poly(sp.expand(num / den_poly.LC()), s)
                break
        else:
            raise ValueError(f"unexpected partial fraction term {t}")
    if sp.simplify(inv_s2 - 1 / J) != 0:
        raise ValueError("the double pole at s = 0 does not match 1/(J s^2)")
    gamma = sp.simplify(inv_s * J)
    c = tuple(sp.simplify(by_den[i].coeff_monomial(1) / dphi0[i]) for i in range(n))
    d = tuple(sp.simplify(by_den[i].coeff_monomial(s) / dphi0[i]) for i in range(n))
    return SymbolicOutput(sp.simplify(K), gamma, c, d)


def numerator_degree(expr: sp.Expr) -> int:
    """Degree in s of the numerator of a rational function (0 = no zeros)."""
    num, _ = sp.fraction(sp.cancel(sp.together(expr)))
    return sp.Poly(num, s).degree()


# ---------------------------------------------------------------------------------------------
# Elastic joint: rotor J_m on a torsion spring k between motor and hub (flexsym.model.modes, "Elastic joint")

k_j, Jm = sp.symbols("k J_m", positive=True)
Theta = sp.Symbol("Theta")  #: the rotor's angle in a mode


@cache
def joint_bc_matrix() -> sp.Matrix:
    """5x5 matrix of the conditions on (A, B, C, D, Theta) for a free vibration of rotor + spring + arm.

    The rotor J_m theta_m'' = tau - k (theta_m - w'(0)) and the hub J0 w''_t'(0) = EI w''(0) + k (theta_m - w'(0))
    with tau = 0 and e^{j omega t}: the hub condition of `bc_matrix` gains the spring's torque, and the rotor
    adds a fifth row; every condition divided by EI, omega^2/EI = beta^4/rho.
    """
    phi = mode_form()
    d = [sp.diff(phi, x, k) for k in range(4)]
    w2 = beta**4 / rho
    twist = Theta - d[1].subs(x, 0)
    conds = [
        d[0].subs(x, 0),
        d[2].subs(x, 0) + J0 * w2 * d[1].subs(x, 0) + k_j / EI * twist,  # hub, with the spring
        d[2].subs(x, ell) - Jp * w2 * d[1].subs(x, ell),
        d[3].subs(x, ell) + Mp * w2 * d[0].subs(x, ell),
        Jm * w2 * Theta - k_j / EI * twist,  # rotor: J_m omega^2 Theta = k (Theta - w'(0))
    ]
    return sp.Matrix([[sp.expand(e).coeff(v) for v in (A, B, C, D, Theta)] for e in conds])


@cache
def joint_characteristic() -> sp.Expr:
    """The determinant of `joint_bc_matrix` in s, c, sh, ch, normalised as `characteristic_derived` (/ -2 beta^7)."""
    return _in_scsh(joint_bc_matrix().det(method="berkowitz") / (-2 * beta**7))


def joint_limit_stiff() -> sp.Expr:
    """lim_{k -> oo} of the joint equation divided by k / EI: the rigid joint's, with J0 + J_m on the hub (tests)."""
    e = sp.expand(joint_characteristic())
    return sp.expand(-sp.Poly(e, k_j).coeff_monomial(k_j) * EI)


def joint_limit_soft() -> sp.Expr:
    """The joint equation at k = 0, divided by the free rotor's factor J_m beta^4/rho: the arm with its hub alone."""
    return sp.expand(sp.cancel(joint_characteristic().subs(k_j, 0) / (Jm * beta**4 / rho)))


def joint_mode_shape() -> tuple[sp.Expr, sp.Expr]:
    """(phi(x), Theta) from the cofactors of the first four conditions (unnormalised): at a root the fifth
    holds too. Cofactors of the rows u(0), hub, tip, tip leave the rotor row as the one checked."""
    M = joint_bc_matrix()
    rows = [0, 1, 2, 3]
    cof = [M[rows, [j for j in range(5) if j != k]].det(method="berkowitz") * (-1) ** k for k in range(5)]
    phi = mode_form().subs(dict(zip((A, B, C, D), cof[:4], strict=True)))
    return phi, cof[4]


def joint_normalisation(phi: sp.Expr, theta: sp.Expr) -> sp.Expr:
    """`normalisation` with the rotor's share J_m Theta^2 added (flexsym.model.modes, 'Elastic joint')."""
    return normalisation(phi) + Jm * theta**2


def joint_characteristic_closed() -> sp.Expr:
    """The joint equation through the rigid one, Delta(beta; J0) of `characteristic_derived`:

        Delta_joint = (J_m beta^4 / rho) Delta(beta; J0) - (k / EI) Delta(beta; J0 + J_m)

    (the determinant is linear in k: adding the rotor row to the hub row removes k from it). Its roots lie
    between the soft limit's (k -> 0, the first term) and the stiff limit's (k -> oo, the second)."""
    F = characteristic_derived()
    return Jm * beta**4 / rho * F - k_j / EI * F.subs(J0, J0 + Jm)
