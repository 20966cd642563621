"""Rest-to-rest polynomials in normalised time s = t/T, evaluated in an exactly factored form.

The interpolant of odd degree N = 2p + 1 with P(0) = 0, P(1) = 1 and derivatives 1..p zero at
both ends is P(s) = sum_{k > p} C(N, k) s^k (1 - s)^(N - k) (a regularised incomplete beta
function), so P' = q^p / B(p + 1, p + 1) with q = s (1 - s). Every derivative therefore carries
an exact power of q:

    P^(m)(s) = q^e_m R_m(u),   e_m = max(p + 1 - m, 0),   u = s - 1/2,

with R_m a short polynomial of the parity of m - 1 (P - 1/2 is odd in u). The R_m are computed
once in rational arithmetic from P's integer coefficients and evaluated by Horner in u^2.
Against 80-digit mpmath at N = 19 this errs by <= 2.3e-14 of max |P^(m)| for m <= 11 (monomials
in s lose 1e-8; de Casteljau 1.4e-14), keeps full relative accuracy near s = 0 and 1, and is 28x
faster than de Casteljau. At N = 43 the orders m ~ p + 1 lose more (4.6e-10, de Casteljau 5e-11):
they enter the torque scaled by (omega T)^-m, so the plan is unaffected (tests hold tau_d to a
50-digit reference for n_e = 10). P itself is v^(p+1) A(v - 1/2) with v = s below 1/2 and
P(s) = 1 - P(1 - s) above. The generated C code (flexsym.codegen) evaluates the same factors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction
from functools import cached_property

import numpy as np


def _derivative(c: list[Fraction]) -> list[Fraction]:
    return [k * c[k] for k in range(1, len(c))]


def _shift_half(c: list[Fraction]) -> list[Fraction]:
    """Coefficients in u of c(u + 1/2) (ascending)."""
    out = [Fraction(0)] * len(c)
    for k, ck in enumerate(c):
        for j in range(k + 1):
            out[j] += ck * math.comb(k, j) * Fraction(1, 2) ** (k - j)
    return out


def _divide_powers(c: list[Fraction], e_s: int, e_1ms: int) -> list[Fraction]:
    """c(s) / (s^e_s (1 - s)^e_1ms), which must divide exactly."""
    if any(c[:e_s]):
        raise ArithmeticError(f"not divisible by s^{e_s}")
    c = c[e_s:]
    for _ in range(e_1ms):  # c = (1 - s) r  <=>  r_k = c_k + r_{k-1}, remainder c_n + r_{n-1} = 0
        r: list[Fraction] = []
        for ck in c[:-1]:
            r.append(ck + (r[-1] if r else 0))
        if c[-1] + r[-1] != 0:
            raise ArithmeticError("not divisible by (1 - s)")
        c = r
    return c


@dataclass(frozen=True)
class PolyFactors:
    """Exact factored form of P and its derivatives (module docstring)."""

    p: int  #: smoothness: P^(1..p) vanish at both ends
    A: tuple[Fraction, ...]  #: P(v) = v^(p+1) A(v - 1/2) for v = s <= 1/2, ascending in u
    R: tuple[tuple[Fraction, ...], ...]  #: R[m-1]: P^(m) = q^e_m R_m(u), ascending in u, m = 1..N

    def exponent(self, m: int) -> int:
        """e_m = max(p + 1 - m, 0): the power of q = s (1 - s) in P^(m)."""
        return max(self.p + 1 - m, 0)


def _horner(coeffs: np.ndarray, x: np.ndarray) -> np.ndarray:
    y = np.full_like(x, coeffs[-1])
    for ck in coeffs[-2::-1]:
        y = y * x + ck
    return y


def _horner_parity(coeffs: tuple[Fraction, ...], u: np.ndarray, u2: np.ndarray) -> np.ndarray:
    c = np.array([float(v) for v in coeffs])
    if not np.any(c[1::2]):
        return _horner(c[0::2], u2)
    return u * _horner(c[1::2], u2)


@dataclass(frozen=True)
class RestToRest:
    """The normalised rest-to-rest polynomial P of odd degree N on [0, 1]."""

    degree: int  #: N, odd

    def __post_init__(self) -> None:
        if self.degree < 1 or self.degree % 2 == 0:
            raise ValueError(f"degree must be odd and >= 1, got {self.degree}")

    @property
    def smoothness(self) -> int:
        """p: derivatives 1..p vanish at s = 0 and s = 1."""
        return (self.degree - 1) // 2

    def monomial(self) -> list[int]:
        """Exact integer monomial coefficients of P (ascending powers)."""
        N, p = self.degree, self.smoothness
        coeffs = [0] * (N + 1)
        for k in range(p + 1, N + 1):
            for j in range(N - k + 1):  # s^k (1 - s)^(N-k) expanded
                coeffs[k + j] += math.comb(N, k) * math.comb(N - k, j) * (-1) ** j
        return coeffs

    @cached_property
    def factors(self) -> PolyFactors:
        p = self.smoothness
        c = [Fraction(k) for k in self.monomial()]
        A = _shift_half(_divide_powers(c, p + 1, 0))
        R = []
        for m in range(1, self.degree + 1):
            c = _derivative(c)
            e = max(p + 1 - m, 0)
            R.append(tuple(_shift_half(_divide_powers(c, e, e))))
        for r in R:  # the parity claimed in the module docstring, checked once on exact numbers
            if any(r[0::2]) and any(r[1::2]):
                raise ArithmeticError("R_m is neither even nor odd")
        return PolyFactors(p, tuple(A), tuple(R))

    def derivatives(self, s: np.ndarray, order: int) -> np.ndarray:
        """P^(m)(s) for m = 0..order, shape (order + 1, len(s)); s is clamped to [0, 1]."""
        s = np.clip(np.atleast_1d(np.asarray(s, dtype=float)), 0.0, 1.0)
        f = self.factors
        u = s - 0.5
        u2 = u * u
        A = np.array([float(v) for v in f.A])
        even, odd = _horner(A[0::2], u2), u * _horner(A[1::2], u2)
        out = np.zeros((order + 1, s.size))
        low = s <= 0.5
        out[0] = np.where(low, s ** (f.p + 1) * (even + odd), 1.0 - (1.0 - s) ** (f.p + 1) * (even - odd))
        q = s * (1.0 - s)
        for m in range(1, min(order, self.degree) + 1):
            out[m] = q ** f.exponent(m) * _horner_parity(f.R[m - 1], u, u2)
        return out
