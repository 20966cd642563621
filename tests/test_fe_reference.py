"""Which characteristic equation is right: the finite-element beam of fe_beam.py decides.

The paper's printed equation and the determinant of the boundary conditions (1) differ in the Mp and
Jp terms (and the print's '(1 + ch)' must be read 1 + c ch). An independent FE model of hub + link +
payload shows that the derived equation has the right roots for any J0, Mp, Jp and the printed one
does not when a payload is present; the limits J0 -> infinity (clamped link with tip mass) and J0 = 0
(pinned link) agree with their classical closed forms. flexsym.model.modes.roots solves the derived one.
"""

import math

import numpy as np
import pytest
import sympy as sp
from fe_beam import fe_lambdas, fe_lambdas_with_error
from scipy.optimize import brentq

from flexsym.model import symbolic as S
from flexsym.model.modes import BeamRatios, roots

L, EI, RHO, J0_DMA = 0.655, 6.22, 0.7733, 1.888e-3  # the paper's arm (Sect. 4)
COUNT = 8  # modes compared (lambda up to ~27)
TRIG = {S.s_: sp.sin(S.beta * S.ell), S.c_: sp.cos(S.beta * S.ell),
        S.sh_: sp.sinh(S.beta * S.ell), S.ch_: sp.cosh(S.beta * S.ell)}


def _numeric(expr: sp.Expr):
    """expr(beta, ell, rho, J0, Mp, Jp) as f(lambda, J0, Mp, Jp) on the dma link, scaled by exp(-lambda) (bounded)."""
    f = sp.lambdify((S.beta, S.ell, S.rho, S.J0, S.Mp, S.Jp), expr.subs(TRIG), "numpy")
    return lambda lam, J0, Mp, Jp: f(lam / L, L, RHO, J0, Mp, Jp) * np.exp(-lam)


DERIVED = _numeric(S.characteristic_derived())
PRINTED = _numeric(S.characteristic_printed(literal=False))  # the print, read with 1 + c ch / 1 - c ch
PRINTED_LITERAL = _numeric(S.characteristic_printed(literal=True))


def equation_roots(f, count: int, lam_max: float = 30.0, step: float = 1e-3) -> np.ndarray:
    """The first `count` sign changes of f(lambda) on (0.2, lam_max], polished by Brent (as many as there are).

    The step is far below the smallest root spacing of these cases (> 0.5), so no pair is missed.
    """
    grid = np.arange(0.2, lam_max, step)
    v = f(grid)
    idx = np.nonzero(np.sign(v[:-1]) * np.sign(v[1:]) < 0)[0][:count]
    return np.array([brentq(f, grid[i], grid[i + 1], xtol=1e-14, rtol=1e-15) for i in idx])


def _fe(J0: float, Mp: float, Jp: float, clamped: bool = False):
    return fe_lambdas_with_error(L, EI, RHO, J0, Mp, Jp, elements=80, count=COUNT, clamped=clamped)


def _assert_within_fe(lam: np.ndarray, fe) -> None:
    """A true eigenvalue lies in [fe - discretisation - rounding, fe + rounding] (Rayleigh-Ritz bounds from above)."""
    fine, disc, rnd = fe
    assert lam.size == fine.size
    assert np.all(lam >= fine - disc - rnd) and np.all(lam <= fine + rnd), np.column_stack([lam, fine, disc, rnd])


def _cases() -> list[tuple[float, float, float]]:
    """(J0, Mp, Jp) in SI: the dma arm, each payload term alone, and seeded random combinations."""
    rng = np.random.default_rng(20240611)
    m_link, j_link = RHO * L, RHO * L**3  # 0.51 kg, 0.22 kg m^2
    out = [(J0_DMA, 0.0, 0.0), (J0_DMA, 0.5 * m_link, 0.0), (J0_DMA, 0.0, 0.05 * j_link), (0.0, 0.3, 0.01)]
    for _ in range(6):
        out.append((10 ** rng.uniform(-3, 1) * j_link, rng.uniform(0, 3) * m_link, 10 ** rng.uniform(-3, 0) * j_link))
    return out


CASES = _cases()
IDS = [f"J0={a:.3g},Mp={b:.3g},Jp={c:.3g}" for a, b, c in CASES]


def test_fe_converges_like_h4():
    """The error bound rests on the h^4 rate of cubic elements: successive differences shrink 16 times."""
    args = (L, EI, RHO, J0_DMA, 0.3, 2e-3)
    lam = [fe_lambdas(*args, elements=n)[:COUNT] for n in (20, 40, 80)]
    ratio = (lam[0] - lam[1]) / (lam[1] - lam[2])
    # modes 3.. (the lowest two are at the rounding level on 80 elements); 16 up to higher-order terms
    assert np.all((ratio[2:] > 14.5) & (ratio[2:] < 17.5)), ratio
    assert np.all(lam[0] >= lam[1]) and np.all(lam[1] >= lam[2])  # monotone from above


@pytest.mark.parametrize(("J0", "Mp", "Jp"), CASES, ids=IDS)
def test_derived_equation_has_the_fe_roots(J0, Mp, Jp):
    lam = equation_roots(lambda x: DERIVED(x, J0, Mp, Jp), COUNT)
    _assert_within_fe(lam, _fe(J0, Mp, Jp))
    # and the numeric module finds the same roots (both are double-precision Brent on a smooth function)
    r = BeamRatios(J0 / (RHO * L**3), Mp / (RHO * L), Jp / (RHO * L**3))
    np.testing.assert_allclose(roots(r, COUNT), lam, rtol=1e-12)


def _mismatch(lam: np.ndarray, fe) -> float:
    """How far outside the FE error band the roots are, in units of the band (inf if roots are missing)."""
    fine, disc, rnd = fe
    if lam.size < fine.size:
        return math.inf
    return float(np.max(np.abs(lam - fine) / (disc + rnd)))


@pytest.mark.parametrize(("J0", "Mp", "Jp"), [c for c in CASES if c[1] or c[2]],
                         ids=[i for i, c in zip(IDS, CASES, strict=True) if c[1] or c[2]])
def test_printed_equation_misses_with_a_payload(J0, Mp, Jp):
    """With Mp or Jp non-zero the print (even read with 1 + c ch) has roots outside the FE error band.

    'Outside' means by more than 10 band widths: the smallest miss here is the Mp-only case, mode 1 off by
    5e-5 relative against a band of 5e-7 (the rounding part of the bound dominates for the lowest mode).
    """
    lam = equation_roots(lambda x: PRINTED(x, J0, Mp, Jp), COUNT)
    assert _mismatch(lam, _fe(J0, Mp, Jp)) > 10


def test_printed_equation_without_payload():
    """No payload: read as 1 + c ch the print is right (the dma arm); read literally, (1 + ch), it is not."""
    fe = _fe(J0_DMA, 0.0, 0.0)
    _assert_within_fe(equation_roots(lambda x: PRINTED(x, J0_DMA, 0.0, 0.0), COUNT), fe)
    assert _mismatch(equation_roots(lambda x: PRINTED_LITERAL(x, J0_DMA, 0.0, 0.0), COUNT), fe) > 10


@pytest.mark.parametrize("mu", [0.0, 0.2, 1.0, 5.0])
def test_limit_infinite_hub_is_clamped_beam_with_tip_mass(mu):
    """J0 -> infinity: 1 + cos cosh + mu lambda (cos sinh - sin cosh) = 0 with mu = Mp/(rho l).

    FE with the hub rotation fixed, the classical equation and flexsym.model.modes at mu0 = 1e12 agree.
    The finite mu0 shifts the roots by O(1/(mu0 lambda^3)) ~ 1e-15: 1e-10 is rounding of the bisection.
    """
    def clamped(lam):
        return (1 + np.cos(lam) * np.cosh(lam) + mu * lam * (np.cos(lam) * np.sinh(lam) - np.sin(lam) * np.cosh(lam))
                ) * np.exp(-lam)

    lam = equation_roots(clamped, 6, lam_max=25.0)
    _assert_within_fe(lam, fe_lambdas_with_error(L, EI, RHO, 0.0, mu * RHO * L, 0.0, elements=80, count=6,
                                                 clamped=True))
    np.testing.assert_allclose(roots(BeamRatios(1e12, mu, 0.0), 6), lam, rtol=1e-10)
    if mu == 0.0:  # the textbook clamped-free values
        np.testing.assert_allclose(lam[:3], [1.875104068711961, 4.694091132974175, 7.854757438237613], rtol=1e-12)


def test_limit_no_hub_inertia_is_pinned_beam():
    """J0 = 0, no payload: tan lambda = tanh lambda (pinned-free beam), roots ~ (k + 1/4) pi."""
    lam = equation_roots(lambda x: (np.sin(x) * np.cosh(x) - np.cos(x) * np.sinh(x)) * np.exp(-x), COUNT)
    np.testing.assert_allclose(lam[:2], [3.926602312047919, 7.068582745628732], rtol=1e-12)
    _assert_within_fe(lam, _fe(0.0, 0.0, 0.0))
    np.testing.assert_allclose(roots(BeamRatios(0.0, 0.0, 0.0), COUNT), lam, rtol=1e-12)
