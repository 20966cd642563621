"""Numeric eigenfrequencies and normalised mode shapes of the arm (paper, eq. 2 and Sect. 2).

Non-dimensional form. With xi = x/l, lambda = beta l, mu0 = J0/(rho l^3), mup = Mp/(rho l),
etap = Jp/(rho l^3), the free motions u = x theta + w of hub + beam + payload satisfy
u'''' = lambda^4 u with

    u(0) = 0,  u''(0) + mu0 lambda^4 u'(0) = 0,  u''(1) - etap lambda^4 u'(1) = 0,
    u'''(1) + mup lambda^4 u(1) = 0,

which are the boundary conditions (1) at tau = 0, and omega = lambda^2/l^2 sqrt(EI/rho).

Two numerical choices make this work for high modes:

* The shapes are written in the basis {sin, cos, exp(-lambda xi), exp(-lambda (1 - xi))}
  instead of {sin, cos, sinh, cosh} of eq. (2): the same space, but no cosh(lambda) ~ 1e27
  to cancel at mode 20.
* Roots are bracketed by the Wittrick-Williams count (Wittrick & Williams 1971): the
  exact number of eigenvalues below a trial lambda is the number of clamped-clamped beam
  eigenvalues below it plus the number of negative eigenvalues of the dynamic stiffness
  matrix. Bisection on that integer isolates each root in an interval holding exactly one,
  so no root is skipped whatever the payload; Brent's method then polishes it on the
  (continuous, bounded) boundary-condition determinant.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.optimize import brentq

from flexsym.arm import Arm

_GAUSS = np.polynomial.legendre.leggauss(160)


@dataclass(frozen=True)
class BeamRatios:
    """Non-dimensional inertia ratios of the arm."""

    mu0: float  #: J0 / (rho l^3)
    mup: float  #: Mp / (rho l)
    etap: float  #: Jp / (rho l^3)

    @classmethod
    def of(cls, arm: Arm) -> BeamRatios:
        b = arm.beam
        return cls(arm.J0 / (b.rho * b.length**3), arm.payload.Mp / (b.rho * b.length),
                   arm.payload.Jp / (b.rho * b.length**3))


def _basis(lam: float, xi: np.ndarray, k: int) -> np.ndarray:
    """k-th xi-derivative of the basis, divided by lambda^k; shape (4, len(xi))."""
    xi = np.asarray(xi, dtype=float)
    trig = [np.sin(lam * xi), np.cos(lam * xi)]
    # d/dxi of (sin, cos) = lambda (cos, -sin): a quarter turn per derivative.
    s, c = [(trig[0], trig[1]), (trig[1], -trig[0]), (-trig[0], -trig[1]), (-trig[1], trig[0])][k % 4]
    e0 = np.exp(-lam * xi) * (-1.0) ** k
    e1 = np.exp(-lam * (1.0 - xi))
    return np.stack([s, c, e0, e1])


def bc_matrix(lam: float, r: BeamRatios) -> np.ndarray:
    """Boundary conditions (1) in the scaled basis, each row divided by a positive weight (bounded)."""
    b = {(k, end): _basis(lam, np.array([end]), k)[:, 0] for k in range(4) for end in (0.0, 1.0)}
    l3 = lam**3
    return np.array([
        b[0, 0.0],
        (b[2, 0.0] + r.mu0 * l3 * b[1, 0.0]) / (1 + r.mu0 * l3),
        (b[2, 1.0] - r.etap * l3 * b[1, 1.0]) / (1 + r.etap * l3),
        (b[3, 1.0] + r.mup * lam * b[0, 1.0]) / (1 + r.mup * lam),
    ])


def characteristic(lam: float, r: BeamRatios) -> float:
    """Determinant of `bc_matrix`: zero exactly at the eigenvalues, continuous and bounded in lambda."""
    return float(np.linalg.det(bc_matrix(lam, r)))


def _cc(z: float) -> float:
    """Zero at the clamped-clamped beam eigenvalues (cos z cosh z = 1), written to stay bounded."""
    return math.cos(z) - 1.0 / math.cosh(z)


def _clamped_count(lam: float) -> int:
    """Number of clamped-clamped beam eigenvalues below lambda.

    There is exactly one in each interval [k pi, (k+1) pi), k >= 1, and none below pi.
    """
    k = int(lam // math.pi)
    if k < 1:
        return 0
    return k - 1 + (1 if (_cc(lam) > 0) != (_cc(k * math.pi) > 0) else 0)


_POLE_GAP = 1e-6
"""Relative half-width of the window around a clamped-clamped eigenvalue (a pole of the dynamic
stiffness) in which the floating-point count is not trusted: there a tiny eigenvalue of K sits next
to a huge one and eigvalsh loses its sign (measured: wrong up to ~1e-9 relative at lambda ~ 60).
A heavy hub (mu0 >= 100) puts the high modes within 1e-8 of these poles."""


def _clamped_pole(k: int) -> float:
    """k-th clamped-clamped eigenvalue, k >= 1; it lies in (k pi, (k+1) pi)."""
    return brentq(_cc, k * math.pi, (k + 1) * math.pi, xtol=1e-15)


def _pole_window(lam: float) -> tuple[float, float] | None:
    """The window around the clamped-clamped eigenvalue near lambda, if lambda is inside it."""
    for k in (int(lam // math.pi), int(lam // math.pi) - 1):
        if k >= 1:
            p = _clamped_pole(k)
            if abs(lam - p) < _POLE_GAP * p:
                return p * (1 - _POLE_GAP), p * (1 + _POLE_GAP)
    return None


def _dynamic_stiffness(lam: float, r: BeamRatios) -> np.ndarray:
    """Dynamic stiffness of hub + beam + payload on the free end dofs (u'(0), u(1), u'(1)).

    From the bilinear form int u'' v'' - lambda^4 (int u v + mu0 u'(0) v'(0) + mup u(1) v(1)
    + etap u'(1) v'(1)), whose boundary terms give the end forces of a solution.
    """
    e = np.array([0.0, 1.0])
    B = [_basis(lam, e, k) * lam**k for k in range(4)]  # true xi-derivatives
    G = np.array([B[0][:, 0], B[1][:, 0], B[0][:, 1], B[1][:, 1]])  # end displacements
    H = np.array([B[3][:, 0], -B[2][:, 0], -B[3][:, 1], B[2][:, 1]])  # end forces
    K = np.linalg.solve(G.T, H.T).T
    K = 0.5 * (K + K.T) - lam**4 * np.diag([0.0, r.mu0, r.mup, r.etap])
    return K[1:, 1:]  # u(0) = 0


def eigen_count(lam: float, r: BeamRatios) -> int:
    """Wittrick-Williams: number of eigenvalues (rigid mode included) strictly below lambda."""
    neg = int(np.sum(np.linalg.eigvalsh(_dynamic_stiffness(lam, r)) < 0))
    return _clamped_count(lam) + neg


def roots(r: BeamRatios, n: int) -> np.ndarray:
    """The first n flexible eigenvalues lambda_i = beta_i l (the rigid mode, lambda = 0, excluded).

    Counts are only taken outside the pole windows; a window whose two ends differ by one in
    count holds exactly one root, which Brent's method finds on the continuous determinant.
    """
    out = np.empty(n)
    lo = 1e-6  # just above the rigid mode, count = 1
    for i in range(1, n + 1):
        w = _pole_window(lo)
        lo = w[1] if w else lo
        hi = max(lo, 1.0) + math.pi
        while True:
            w = _pole_window(hi)
            hi = w[1] if w else hi
            if eigen_count(hi, r) >= i + 1:
                break
            lo, hi = hi, hi + math.pi
        # shrink to an interval holding exactly the i-th flexible eigenvalue
        while eigen_count(lo, r) < i or eigen_count(hi, r) > i + 1:
            mid = 0.5 * (lo + hi)
            w = _pole_window(mid)
            if w is None:
                lo, hi = (mid, hi) if eigen_count(mid, r) <= i else (lo, mid)
            elif eigen_count(w[0], r) > i:
                hi = w[0]
            elif eigen_count(w[1], r) <= i:
                lo = w[1]
            else:
                lo, hi = w
        out[i - 1] = brentq(characteristic, lo, hi, args=(r,), xtol=1e-15, rtol=4 * np.finfo(float).eps,
                            maxiter=200)
        lo = out[i - 1] * (1 + 1e-12)
    return out


@dataclass(frozen=True)
class Modes:
    """Flexible modes of an arm: frequencies and normalised shapes.

    Normalisation (arm-format.md): int rho phi_i phi_j + J0 phi_i'(0) phi_j'(0) + Mp phi_i(l) phi_j(l)
    + Jp phi_i'(l) phi_j'(l) = delta_ij, sign chosen so that phi_i'(0) > 0. With identified data
    in the arm file, `omega` and `dphi0` are the identified values; the shapes (tip and curvature
    quantities) are always the beam model's.
    """

    arm: Arm
    lam: np.ndarray  #: beta_i l of the beam model, -
    coeffs: np.ndarray  #: (n, 4) scaled-basis coefficients of the normalised shapes
    omega: np.ndarray  #: omega_i, rad/s (identified if given)
    dphi0: np.ndarray  #: phi_i'(0), 1/(m sqrt(kg)) (identified if given)
    zeta: np.ndarray  #: modal damping zeta_i

    @property
    def n(self) -> int:
        return len(self.lam)

    @property
    def beta(self) -> np.ndarray:
        """beta_i, 1/m (beam model)."""
        return self.lam / self.arm.beam.length

    @property
    def frequencies_hz(self) -> np.ndarray:
        return self.omega / (2 * math.pi)

    @property
    def omega_model(self) -> np.ndarray:
        """Eigenfrequencies of the beam model, rad/s (beta^4 = rho omega^2 / EI)."""
        b = self.arm.beam
        return self.beta**2 * math.sqrt(b.EI / b.rho)

    @property
    def J(self) -> float:
        return self.arm.J

    def shape(self, x: np.ndarray | float, derivative: int = 0) -> np.ndarray:
        """phi_i^(k)(x) for all modes, shape (n, len(x)); x in m, result in 1/(m^k m sqrt(kg))."""
        xi = np.atleast_1d(np.asarray(x, dtype=float)) / self.arm.beam.length
        length = self.arm.beam.length
        rows = [c @ _basis(lam, xi, derivative) * (lam / length) ** derivative
                for c, lam in zip(self.coeffs, self.lam, strict=True)]
        return np.array(rows)

    @cached_property
    def phi_tip(self) -> np.ndarray:
        """phi_i(l), 1/sqrt(kg)."""
        return self.shape(self.arm.beam.length)[:, 0]

    @cached_property
    def dphi_tip(self) -> np.ndarray:
        """phi_i'(l)."""
        return self.shape(self.arm.beam.length, 1)[:, 0]

    def mass_matrix(self) -> np.ndarray:
        """The normalisation inner products of all mode pairs (the identity, up to rounding)."""
        b, p = self.arm.beam, self.arm.payload
        xq = 0.5 * b.length * (_GAUSS[0] + 1)
        wq = 0.5 * b.length * _GAUSS[1]
        phi = self.shape(xq)
        d0 = self.shape(0.0, 1)[:, 0]
        return (b.rho * (phi * wq) @ phi.T + self.arm.J0 * np.outer(d0, d0)
                + p.Mp * np.outer(self.phi_tip, self.phi_tip) + p.Jp * np.outer(self.dphi_tip, self.dphi_tip))


def _normalised_coeffs(lam: float, r: BeamRatios, arm: Arm) -> np.ndarray:
    _, _, vt = np.linalg.svd(bc_matrix(lam, r))
    c = vt[-1]
    xq = 0.5 * (_GAUSS[0] + 1)
    wq = 0.5 * _GAUSS[1]
    u = c @ _basis(lam, xq, 0)
    du0 = lam * (c @ _basis(lam, np.array([0.0]), 1))[0]
    u1 = (c @ _basis(lam, np.array([1.0]), 0))[0]
    du1 = lam * (c @ _basis(lam, np.array([1.0]), 1))[0]
    m_hat = wq @ (u * u) + r.mu0 * du0**2 + r.mup * u1**2 + r.etap * du1**2
    kappa = 1.0 / math.sqrt(arm.beam.rho * arm.beam.length * m_hat)
    return c * kappa * math.copysign(1.0, du0)


def compute_modes(arm: Arm, n: int | None = None) -> Modes:
    """The first n flexible modes (default: the arm file's count), identified values applied."""
    n = arm.modes.count if n is None else n
    r = BeamRatios.of(arm)
    lam = roots(r, n)
    coeffs = np.array([_normalised_coeffs(x, r, arm) for x in lam])
    b = arm.beam
    omega = (lam / b.length) ** 2 * math.sqrt(b.EI / b.rho)
    length = b.length
    dphi0 = np.array([lam_i / length * (c @ _basis(lam_i, np.array([0.0]), 1))[0]
                      for c, lam_i in zip(coeffs, lam, strict=True)])
    spec = arm.modes
    if spec.frequencies_hz is not None:
        k = min(n, len(spec.frequencies_hz))
        omega[:k] = 2 * math.pi * np.asarray(spec.frequencies_hz[:k])
        if spec.dphi0 is not None:
            dphi0[:k] = spec.dphi0[:k]
    zeta = np.array([spec.damping[min(i, len(spec.damping) - 1)] for i in range(n)])
    return Modes(arm, lam, coeffs, omega, dphi0, zeta)
