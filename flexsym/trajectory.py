"""Rest-to-rest polynomials in normalised time s = t/T, in the Bernstein basis.

The interpolant of odd degree N = 2p + 1 with y(0) = 0, y(1) = 1 and derivatives 1..p zero
at both ends is P(s) = sum_{k > p} C(N, k) s^k (1 - s)^(N - k) (a regularised incomplete beta
function). In the Bernstein basis its coefficients are 0 (k <= p) and 1 (k > p); the m-th
derivative has the m-th forward differences of them as coefficients, times N!/(N - m)!.
Evaluation is by de Casteljau's algorithm, which is stable for all degrees used here
(monomial coefficients of P reach 1e11 at N = 43 and cancel badly).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np


def _de_casteljau(coeffs: np.ndarray, s: np.ndarray) -> np.ndarray:
    b = np.repeat(coeffs[:, None], s.size, axis=1)
    for _ in range(len(coeffs) - 1):
        b = b[:-1] * (1.0 - s) + b[1:] * s
    return b[0]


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

    @cached_property
    def _diff_coeffs(self) -> list[np.ndarray]:
        N = self.degree
        c = (np.arange(N + 1) > self.smoothness).astype(float)
        out = []
        for m in range(N + 1):
            out.append(c * (math.factorial(N) / math.factorial(N - m)))
            c = np.diff(c)
        return out

    def derivatives(self, s: np.ndarray, order: int) -> np.ndarray:
        """P^(m)(s) for m = 0..order, shape (order + 1, len(s)); s is clamped to [0, 1]."""
        s = np.clip(np.atleast_1d(np.asarray(s, dtype=float)), 0.0, 1.0)
        out = np.zeros((order + 1, s.size))
        for m in range(min(order, self.degree) + 1):
            out[m] = _de_casteljau(self._diff_coeffs[m], s)
        return out

    def monomial(self) -> list[int]:
        """Exact integer monomial coefficients of P (ascending powers), for high-precision references."""
        N, p = self.degree, self.smoothness
        coeffs = [0] * (N + 1)
        for k in range(p + 1, N + 1):
            for j in range(N - k + 1):  # s^k (1 - s)^(N-k) expanded
                coeffs[k + j] += math.comb(N, k) * math.comb(N - k, j) * (-1) ** j
        return coeffs
