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
from functools import cached_property, lru_cache

import numpy as np
from scipy.optimize import brentq

from flexsym.errors import InputError, param_error
from flexsym.model.arm import Arm, ModesSpec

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


def _basis_at(lam: float, xi: float) -> np.ndarray:
    """`_basis` at one point for k = 0..3, shape (4 k, 4 basis): the boundary conditions' values, in scalars."""
    s, c = math.sin(lam * xi), math.cos(lam * xi)
    e0, e1 = math.exp(-lam * xi), math.exp(-lam * (1.0 - xi))
    return np.array([[s, c, e0, e1], [c, -s, -e0, e1], [-s, -c, e0, e1], [-c, s, -e0, e1]])


def bc_matrix(lam: float, r: BeamRatios) -> np.ndarray:
    """Boundary conditions (1) in the scaled basis, each row divided by a positive weight (bounded)."""
    b0, b1 = _basis_at(lam, 0.0), _basis_at(lam, 1.0)
    l3 = lam**3
    return np.array([
        b0[0],
        (b0[2] + r.mu0 * l3 * b0[1]) / (1 + r.mu0 * l3),
        (b1[2] - r.etap * l3 * b1[1]) / (1 + r.etap * l3),
        (b1[3] + r.mup * lam * b1[0]) / (1 + r.mup * lam),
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
    scale = lam ** np.arange(4.0)[:, None]
    B0, B1 = _basis_at(lam, 0.0) * scale, _basis_at(lam, 1.0) * scale  # true xi-derivatives, rows k
    G = np.array([B0[0], B0[1], B1[0], B1[1]])  # end displacements
    H = np.array([B0[3], -B0[2], -B1[3], B1[2]])  # end forces
    K = np.linalg.solve(G.T, H.T).T
    K = 0.5 * (K + K.T) - lam**4 * np.diag([0.0, r.mu0, r.mup, r.etap])
    return K[1:, 1:]  # u(0) = 0


def eigen_count(lam: float, r: BeamRatios) -> int:
    """Wittrick-Williams: number of eigenvalues (rigid mode included) strictly below lambda."""
    neg = int(np.sum(np.linalg.eigvalsh(_dynamic_stiffness(lam, r)) < 0))
    return _clamped_count(lam) + neg


def roots(r: BeamRatios, n: int, count=eigen_count, char=characteristic, start: float = 1e-6) -> np.ndarray:
    """The first n flexible eigenvalues lambda_i = beta_i l (the rigid mode, lambda = 0, excluded).

    Counts are only taken outside the pole windows; a window whose two ends differ by one in
    count holds exactly one root, which Brent's method finds on the continuous determinant.
    `count` and `char` (with their ratios `r`) may be another structure's with the same poles
    (the elastic joint below), searched from `start` (count 1 there: the rigid mode only).
    """
    out = np.empty(n)
    lo = start  # just above the rigid mode, count = 1
    for i in range(1, n + 1):
        w = _pole_window(lo)
        lo = w[1] if w else lo
        hi = max(lo, 1.0) + math.pi
        while True:
            w = _pole_window(hi)
            hi = w[1] if w else hi
            if count(hi, r) >= i + 1:
                break
            lo, hi = hi, hi + math.pi
        # shrink to an interval holding exactly the i-th flexible eigenvalue
        while count(lo, r) < i or count(hi, r) > i + 1:
            mid = 0.5 * (lo + hi)
            w = _pole_window(mid)
            if w is None:
                lo, hi = (mid, hi) if count(mid, r) <= i else (lo, mid)
            elif count(w[0], r) > i:
                hi = w[0]
            elif count(w[1], r) <= i:
                lo = w[1]
            else:
                lo, hi = w
        if np.sign(char(lo, r)) == np.sign(char(hi, r)):
            # the count says one root lies here, but the determinant has lost its sign to rounding: inertia
            # ratios many orders of magnitude beyond any arm (a payload of 1e14 kg) leave no digit for the link
            raise InputError(f"modes: the characteristic equation cannot be solved in double precision for mode {i} "
                             f"at these inertia ratios ({r}); a mass or inertia of the arm file is far outside a "
                             "physical arm")
        out[i - 1] = brentq(char, lo, hi, args=(r,), xtol=1e-15, rtol=4 * np.finfo(float).eps,
                            maxiter=200)
        lo = out[i - 1] * (1 + 1e-12)
    return out


@dataclass(frozen=True)
class Modes:
    """Flexible modes of an arm: frequencies and normalised shapes.

    Normalisation (docs/arm-format.md): int rho phi_i phi_j + J0 phi_i'(0) phi_j'(0) + Mp phi_i(l) phi_j(l)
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


def _beam_mass(lam: float, c: np.ndarray, r: BeamRatios) -> tuple[float, float]:
    """(generalised mass in units of rho l, u'(0)) of the mode with scaled-basis coefficients c: the link (Gauss
    quadrature), the hub's J0 u'(0)^2 and the payload's Mp u(l)^2 + Jp u'(l)^2."""
    xq = 0.5 * (_GAUSS[0] + 1)
    wq = 0.5 * _GAUSS[1]
    u = c @ _basis(lam, xq, 0)
    du0 = lam * (c @ _basis(lam, np.array([0.0]), 1))[0]
    u1 = (c @ _basis(lam, np.array([1.0]), 0))[0]
    du1 = lam * (c @ _basis(lam, np.array([1.0]), 1))[0]
    return wq @ (u * u) + r.mu0 * du0**2 + r.mup * u1**2 + r.etap * du1**2, du0


def _normalised_coeffs(lam: float, r: BeamRatios, arm: Arm) -> np.ndarray:
    _, _, vt = np.linalg.svd(bc_matrix(lam, r))
    c = vt[-1]
    m_hat, du0 = _beam_mass(lam, c, r)
    kappa = 1.0 / math.sqrt(arm.beam.rho * arm.beam.length * m_hat)
    return c * kappa * math.copysign(1.0, du0)


@lru_cache(maxsize=64)
def _beam_roots(r: BeamRatios, n: int) -> np.ndarray:
    """`roots` of the beam, remembered: they depend on the ratios alone, which a change of EI (the diagnosis'
    beam_stiffness candidate, evaluated many times) leaves as they are."""
    return roots(r, n)


def compute_modes(arm: Arm, n: int | None = None) -> Modes:
    """The first n flexible modes (default: the arm file's count), identified values applied.

    Examples
    --------
    The roots of the characteristic equation and the shapes of eq. (2) for the paper's arm:

    >>> import numpy as np
    >>> import flexsym as fx
    >>> m = fx.modes(fx.preset("dma"), 3)
    >>> np.round(m.frequencies_hz, 1)  # Hz
    array([14.2, 34.4, 69.4])
    >>> np.round(m.dphi0, 2)  # phi_i'(0), which the torque drives (eq. 4)
    array([11.77, 16.44,  8.69])
    """
    if arm.joint is not None:
        return compute_joint_modes(arm, n)
    n = arm.modes.count if n is None else n
    r = BeamRatios.of(arm)
    lam = _beam_roots(r, n).copy()
    coeffs = np.array([_normalised_coeffs(x, r, arm) for x in lam])
    b = arm.beam
    omega = (lam / b.length) ** 2 * math.sqrt(b.EI / b.rho)
    length = b.length
    dphi0 = np.array([lam_i / length * (c @ _basis(lam_i, np.array([0.0]), 1))[0]
                      for c, lam_i in zip(coeffs, lam, strict=True)])
    zeta = _identified(arm.modes, n, omega, dphi0)
    return Modes(arm, lam, coeffs, omega, dphi0, zeta)


def _identified(spec: ModesSpec, n: int, omega: np.ndarray, dphi0: np.ndarray) -> np.ndarray:
    """Put the arm file's identified frequencies and phi_i'(0) (where given) over the beam model's, in place, and
    return the damping ratios of the n modes (the last one given repeats)."""
    if spec.frequencies_hz is not None:
        k = min(n, len(spec.frequencies_hz))
        omega[:k] = 2 * math.pi * np.asarray(spec.frequencies_hz[:k])
        if spec.dphi0 is not None:
            dphi0[:k] = spec.dphi0[:k]
    return np.array([spec.damping[min(i, len(spec.damping) - 1)] for i in range(n)])


# ---------------------------------------------------------------------------------------------
# Elastic joint
#
# The elastic joint: rotor + torsion spring + hub + Euler-Bernoulli link + payload, modes and model.
#
# The motor torque tau acts on a rotor of inertia J_m; a spring k (and damper c) carries it to the hub:
#
#     J_m theta_m'' = tau - k (theta_m - u_x(0)) - c (theta_m' - u_x'(0))
#     J0 u_xtt(0)   = EI u_xx(0) + k (theta_m - u_x(0)) + c (theta_m' - u_x'(0))
#
# with the link u(x, t) = x theta + w and its tip conditions as in the paper's (1). Non-dimensional, with the
# ratios above and kappa = k l / EI, mum = J_m / (rho l^3), a free vibration (c = 0) has the
# rotor angle Theta as a fifth unknown beside the shape's four coefficients, and the conditions at the root
#
#     u(0) = 0,   u''(0) + mu0 lambda^4 u'(0) + kappa (Theta - u'(0)) = 0,
#     mum lambda^4 Theta - kappa (Theta - u'(0)) = 0.
#
# (Eliminating Theta gives the rigid-joint equation with J0 replaced by the frequency-dependent
# J0 + J_m k / (k - J_m omega^2): k -> infinity is the rigid joint with J0 + J_m, k -> 0 a free rotor
# beside the arm with its hub alone; `flexsym.model.symbolic.joint_characteristic` derives it.)
#
# Roots are bracketed as above by the Wittrick-Williams count, extended by the rotor: the
# spring and the rotor inertia are a two-dof element on (Theta, u'(0)) with dynamic stiffness
# [[kappa - mum lambda^4, -kappa], [-kappa, kappa]] and no internal modes (no mass inside the spring), so the
# number of eigenvalues below lambda is still the number of clamped-clamped beam eigenvalues below it plus
# the number of negative eigenvalues of the assembled 4x4 dynamic stiffness on (Theta, u'(0), u(1), u'(1)).
#
# Modal coordinates: the modes of the undamped system, normalised with the rotor's share added,
#
#     int rho phi_i phi_j + J_m Theta_i Theta_j + J0 phi_i'(0) phi_j'(0) + Mp phi_i(l) phi_j(l)
#     + Jp phi_i'(l) phi_j'(l) = delta_ij,      Theta_i > 0,
#
# so that delta_i'' + omega_i^2 delta_i = Theta_i tau: the torque enters every mode through the rotor's angle
# Theta_i, which is also what the motor encoder reads. `JointModes.dphi0` is therefore Theta_i (the model's
# input gain, the role phi_i'(0) plays for the rigid joint) and `JointModes.hub_slope` is phi_i'(0). The joint
# damping adds c g g^T to the modal damping, g_i = Theta_i - phi_i'(0) (the spring's twist in mode i).


@dataclass(frozen=True)
class JointRatios:
    """Non-dimensional ratios of an arm with an elastic joint."""

    beam: BeamRatios  #: mu0, mup, etap of the link side
    kappa: float  #: k l / EI
    mum: float  #: J_m / (rho l^3)

    @classmethod
    def of(cls, arm: Arm) -> JointRatios:
        b, j = arm.beam, arm.joint
        if j is None:
            raise ValueError(f"the arm '{arm.name}' has a rigid joint")
        return cls(BeamRatios.of(arm), j.stiffness * b.length / b.EI, j.rotor_inertia / (b.rho * b.length**3))


def joint_bc_matrix(lam: float, r: JointRatios) -> np.ndarray:
    """5x5 conditions on (basis coefficients, Theta/lambda), each row divided by a positive weight (bounded):
    u(0) = 0, hub + rotor, the two tip conditions, rotor."""
    b = {(k, end): _basis(lam, np.array([end]), k)[:, 0] for k in range(4) for end in (0.0, 1.0)}
    m = r.beam
    l3 = lam**3
    rows = np.zeros((5, 5))
    rows[0, :4] = b[0, 0.0]
    # hub + rotor balance (the spring's torque cancels): with the hub condition itself, rows 1 and 4 would
    # both tend to Theta - u'(0) for a stiff spring and the determinant would drown in rounding
    rows[1, :4] = (b[2, 0.0] + m.mu0 * l3 * b[1, 0.0]) / (1 + (m.mu0 + r.mum) * l3)
    rows[1, 4] = r.mum * l3 / (1 + (m.mu0 + r.mum) * l3)
    rows[2, :4] = (b[2, 1.0] - m.etap * l3 * b[1, 1.0]) / (1 + m.etap * l3)
    rows[3, :4] = (b[3, 1.0] + m.mup * lam * b[0, 1.0]) / (1 + m.mup * lam)
    w = r.mum * lam**4 + r.kappa
    rows[4, :4] = r.kappa * b[1, 0.0] / w
    rows[4, 4] = (r.mum * lam**4 - r.kappa) / w
    return rows


def joint_characteristic(lam: float, r: JointRatios) -> float:
    """Determinant of `joint_bc_matrix`: zero exactly at the eigenvalues, continuous and bounded in lambda."""
    return float(np.linalg.det(joint_bc_matrix(lam, r)))


def joint_dynamic_stiffness(lam: float, r: JointRatios) -> np.ndarray:
    """Assembled dynamic stiffness on (Theta, u'(0), u(1), u'(1)): the link's plus the rotor on its spring."""
    K = np.zeros((4, 4))
    K[1:, 1:] = _dynamic_stiffness(lam, r.beam)
    K[:2, :2] += r.kappa * np.array([[1.0, -1.0], [-1.0, 1.0]])
    K[0, 0] -= r.mum * lam**4
    return K


def joint_eigen_count(lam: float, r: JointRatios) -> int:
    """Wittrick-Williams: number of eigenvalues (rigid mode included) strictly below lambda."""
    neg = int(np.sum(np.linalg.eigvalsh(joint_dynamic_stiffness(lam, r)) < 0))
    return _clamped_count(lam) + neg


JOINT_START = 1e-2
"""Where the joint's root search starts. Below about 1e-3 the scaled basis degenerates (its four functions
tend to 1, xi, xi^2, xi^3 with 1/lambda^3 cancellation) and neither the count nor the determinant can be
trusted; at 1e-2 the rigid mode's eigenvalue of the dynamic stiffness, about -lambda^4 (J / (rho l^3)),
is 1e-8 against a rounding of 1e-15 (kappa + 20). The count there proves no flexible mode lies below."""


def joint_roots(r: JointRatios, n: int) -> np.ndarray:
    """The first n flexible eigenvalues lambda_i (rigid mode excluded), by the bracketing of `roots`.

    Refuses a joint so soft that a flexible mode lies below lambda = JOINT_START (k l / EI below about 1e-8).
    """
    if joint_eigen_count(JOINT_START, r) != 1:
        raise param_error("joint.stiffness", f"is too small: a mode lies below lambda = {JOINT_START:g} "
                          f"(k l / EI = {r.kappa:.3g}), where the beam functions cannot resolve it")
    return roots(r, n, count=joint_eigen_count, char=joint_characteristic, start=JOINT_START)


@dataclass(frozen=True)
class JointModes(Modes):
    """Modes of an arm with an elastic joint (module docstring): `dphi0` is Theta_i, the rotor's angle."""

    hub_slope: np.ndarray  #: phi_i'(0), 1/(m sqrt(kg))
    rotor_scaled: np.ndarray  #: Theta_i / lambda_i in the non-dimensional units of `coeffs` (for checks)

    @property
    def twist(self) -> np.ndarray:
        """g_i = Theta_i - phi_i'(0): the spring's twist per unit delta_i."""
        return self.dphi0 - self.hub_slope

    def mass_matrix(self) -> np.ndarray:
        theta = self.dphi0
        return super().mass_matrix() + self.arm.joint.rotor_inertia * np.outer(theta, theta)

    def joint_damping_matrix(self) -> np.ndarray:
        """c g g^T: the joint damper in modal coordinates (the rigid mode has no twist), N m s/rad per kg m^2."""
        return self.arm.joint.damping * np.outer(self.twist, self.twist)


def _normalised(lam: float, r: JointRatios, arm: Arm) -> tuple[np.ndarray, float]:
    """Scaled-basis coefficients and Theta/lambda of the normalised mode at lambda (Theta > 0)."""
    _, _, vt = np.linalg.svd(joint_bc_matrix(lam, r))
    v = vt[-1]
    c, th = v[:4], v[4]
    beam, _ = _beam_mass(lam, c, r.beam)
    m_hat = beam + r.mum * (lam * th) ** 2
    scale = math.copysign(1.0, th) / math.sqrt(arm.beam.rho * arm.beam.length * m_hat)
    return c * scale, th * scale


def compute_joint_modes(arm: Arm, n: int | None = None) -> JointModes:
    """The first n flexible modes of an arm with a [joint] (default: the arm file's count), identified values applied.

    Identified `modes.dphi0` replace Theta_i (what the motor encoder sees); the shapes stay the model's.
    """
    n = arm.modes.count if n is None else n
    r = JointRatios.of(arm)
    lam = joint_roots(r, n)
    pairs = [_normalised(x, r, arm) for x in lam]
    coeffs = np.array([p[0] for p in pairs])
    rotor_scaled = np.array([p[1] for p in pairs])
    b = arm.beam
    omega = (lam / b.length) ** 2 * math.sqrt(b.EI / b.rho)
    hub = np.array([x / b.length * (c @ _basis(x, np.array([0.0]), 1))[0] for c, x in zip(coeffs, lam, strict=True)])
    theta = lam * rotor_scaled / b.length
    zeta = _identified(arm.modes, n, omega, theta)
    return JointModes(arm, lam, coeffs, omega, theta, zeta, hub, rotor_scaled)
