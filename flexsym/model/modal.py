"""The modal model of the arm: eqs. (3), (5), (6) of the paper as a state space.

State x = (theta, delta_1..n, dtheta, ddelta_1..n), input tau (N m):

    J theta'' = tau                                                   (3)
    delta_i'' + 2 zeta_i omega_i delta_i' + omega_i^2 delta_i = phi_i'(0) tau    (5)

Outputs are rows C (and feed-through D) over that state: theta_c and theta_t of eq. (6),
the tip deflection w(l), the curvature w''(x) at any x, and tip_acc = theta_t'' of this n-mode model. The
bench's tip accelerometer is `ModalModel.tip_accelerometer`: theta_t'' without the truncation's feedthrough; its
strain gauges are `ModalModel.strain_gauges`: w''(x) with the truncated modes' static curvature.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.linalg

from flexsym.model.modes import Modes

OUTPUTS = ("theta", "theta_c", "theta_t", "tip_deflection", "tip_acc")


def zoh(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation (Ad, Bd) of x' = A x + B u at step dt, by one matrix exponential."""
    k = A.shape[0]
    M = np.zeros((k + 1, k + 1))
    M[:k, :k], M[:k, k] = A * dt, B * dt
    E = scipy.linalg.expm(M)
    return E[:k, :k], E[:k, k]


@dataclass(frozen=True)
class ModalModel:
    """Eqs. (3), (5), (6) for the modes given; J in kg m^2, omega in rad/s."""

    modes: Modes

    @property
    def n(self) -> int:
        return self.modes.n

    @property
    def J(self) -> float:
        return self.modes.J

    @cached_property
    def A(self) -> np.ndarray:
        n, m = self.n, self.modes
        A = np.zeros((2 * n + 2, 2 * n + 2))
        A[: n + 1, n + 1 :] = np.eye(n + 1)
        A[n + 2 :, 1 : n + 1] = -np.diag(m.omega**2)
        A[n + 2 :, n + 2 :] = -np.diag(2 * m.zeta * m.omega)
        if m.arm.joint is not None:  # the joint's damper couples the modes (flexsym.model.modes.JointModes)
            A[n + 2 :, n + 2 :] -= m.joint_damping_matrix()
        return A

    @cached_property
    def B(self) -> np.ndarray:
        n = self.n
        B = np.zeros(2 * n + 2)
        B[n + 1] = 1.0 / self.J
        B[n + 2 :] = self.modes.dphi0
        return B

    def _position_row(self, weights: np.ndarray, theta_weight: float = 1.0) -> np.ndarray:
        row = np.zeros(2 * self.n + 2)
        row[0] = theta_weight
        row[1 : self.n + 1] = weights
        return row

    def output(self, name: str) -> tuple[np.ndarray, float]:
        """(C, D) of an output: y = C x + D tau. Names: see OUTPUTS."""
        m = self.modes
        if name == "theta":
            return self._position_row(np.zeros(self.n)), 0.0
        if name == "theta_c":  # eq. (6)
            return self._position_row(m.dphi0), 0.0
        if name == "theta_t":  # eq. (6)
            return self._position_row(m.phi_tip / m.arm.beam.length), 0.0
        if name == "tip_deflection":
            return self._position_row(m.phi_tip, 0.0), 0.0
        if name == "tip_acc":  # theta_t'' = C A^2 x + C A B tau, since C B = 0 for a position output
            C, _ = self.output("theta_t")
            CA = C @ self.A
            return CA @ self.A, float(CA @ self.B)
        raise KeyError(name)

    def tip_accelerometer(self) -> tuple[np.ndarray, float]:
        """(C, D) of the bench's tip accelerometer (theta_t'', rad/s^2): the continuum's zero feedthrough, with the
        truncated modes' static correction carried by the highest mode kept.

        With all modes, theta_t'' = [1/J + sum_i c_i phi_i'(0)] tau - sum_i c_i (w_i^2 delta_i + 2 zeta_i w_i
        delta_i'), c_i = phi_i(l)/l. The bracket is zero in the continuum: the mass-normalised modes with the rigid
        one are complete, and a hub torque accelerates nothing away from the hub at once. (Its n-mode partial sum
        D_n, the feedthrough of `output("tip_acc")`, is -11.6, +1.67, +0.27 rad/s^2 per N m with 3, 8, 20 modes
        of the DMA arm and falls as 107/n^2.) Keeping modes 1..n exactly and the truncated ones i > n by their
        static correction (delta_i = phi_i'(0) tau_r / w_i^2, delta_i' = 0) leaves the elastic force
        -sum_{i>n} c_i phi_i'(0) tau_r = D_n tau_r. Here tau_r, the torque the truncated modes have settled to,
        is taken as the one the fastest kept mode has settled to, w_n^2 delta_n / phi_n'(0): the truncated modes
        are faster, and it holds tau at rest. So a torque step moves the output by zero at once (the continuum
        value), the static and low-frequency response is that of `output("tip_acc")` (the same D_n tau at
        rest), and as n grows D_n -> 0 and the two agree. (tau_r = tau, the textbook quasi-static
        correction, gives back the jump D_n.)"""
        C, D = self.output("tip_acc")
        return C + D * self._settled_torque(), 0.0

    def _settled_torque(self) -> np.ndarray:
        """Row of tau_r = w_n^2 delta_n / phi_n'(0), the hub torque the fastest kept mode has settled to: what
        carries the truncated modes' static part in `tip_accelerometer` and `strain_gauges`."""
        row = np.zeros(2 * self.n + 2)
        row[self.n] = self.modes.omega[-1] ** 2 / self.modes.dphi0[-1]
        return row

    def static_curvature(self, x: np.ndarray | float) -> np.ndarray:
        """w''(x) per N m of hub torque, 1/(N m^2), once every mode has settled (the continuum): the link turns as a
        rigid body at tau/J and bends under the inertia outboard of x, EI w''(x) = -(tau/J) [rho (l^3/3 - l^2 x/2
        + x^3/6) + Mp l (l - x) + Jp]. It is the sum over all modes of phi_i''(x) phi_i'(0)/w_i^2."""
        b, p = self.modes.arm.beam, self.modes.arm.payload
        x, length = np.atleast_1d(np.asarray(x, dtype=float)), b.length
        moment = b.rho * (length**3 / 3 - length**2 * x / 2 + x**3 / 6) + p.Mp * length * (length - x) + p.Jp
        return -moment / (self.J * b.EI)

    def strain_gauges(self, x: np.ndarray | float) -> np.ndarray:
        """Rows of the bench's strain gauges at x_k (w''(x_k), 1/m), shape (len(x), 2n+2): `curvature` with the
        truncated modes' static curvature, carried as in `tip_accelerometer` by the torque tau_r the fastest kept
        mode has settled to. The truncated modes i > n bend the link by sum_{i>n} phi_i''(x) phi_i'(0)/w_i^2 tau
        once settled: `static_curvature` less the kept modes' share. With 8 modes of the DMA arm that is
        2.3e-4 1/m per N m at 0.05 m from the hub (the gauges' noise is 1e-4 1/m), -1.0e-5 with 20 modes; near the
        tip it is smaller. No feedthrough: a torque step bends the link only as the modes respond.

        The truncated modes are the beam model's, whatever the kept ones are (identified, or moved by an effect):
        their share is the beam model's static curvature less its own kept modes' (phi_i'(0) and w_i of the beam
        model). Taken against the kept modes' actual values instead, a kept mode's frequency moved by 3 % would
        leave the link's static bending as it was, as if the truncated modes made up for it."""
        m = self.modes
        rows = self.curvature(x)
        kept = m.shape(x, 2).T @ (m.shape(0.0, 1)[:, 0] / m.omega_model**2)
        return rows + np.outer(self.static_curvature(x) - kept, self._settled_torque())

    def curvature(self, x: np.ndarray | float) -> np.ndarray:
        """Rows of w''(x_k) = sum phi_i''(x_k) delta_i, shape (len(x), 2n+2), 1/m."""
        rows = np.zeros((np.atleast_1d(x).size, 2 * self.n + 2))
        rows[:, 1 : self.n + 1] = self.modes.shape(x, 2).T
        return rows

    def velocity(self, C: np.ndarray) -> np.ndarray:
        """Row of the time derivative of a position output C x."""
        return C @ self.A

    def zoh(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Exact zero-order-hold discretisation (Ad, Bd) of the model at step dt."""
        return zoh(self.A, self.B, dt)

    def transfer(self, name: str, s: np.ndarray) -> np.ndarray:
        """Transfer function tau -> output at complex s, in modal (partial fraction) form."""
        C, D = self.output(name)
        n, m = self.n, self.modes
        s = np.asarray(s, dtype=complex)
        if m.arm.joint is not None and m.arm.joint.damping > 0:  # coupled modes: no partial fraction form
            eye = np.eye(2 * n + 2)
            return np.array([C @ np.linalg.solve(z * eye - self.A, self.B) for z in s.ravel()]).reshape(s.shape) + D
        # position part: c0/(J s^2) for theta plus c_i phi_i'(0)/(s^2 + 2 zeta w s + w^2)
        pos = C[0] / (self.J * s**2) + C[n + 1] / (self.J * s)
        for i in range(n):
            pos = pos + (C[1 + i] + C[n + 2 + i] * s) * m.dphi0[i] / (
                s**2 + 2 * m.zeta[i] * m.omega[i] * s + m.omega[i] ** 2)
        return pos + D

    def modal_energy(self, x: np.ndarray) -> np.ndarray:
        """Energy of the flexible modes, sum (delta_i'^2 + omega_i^2 delta_i^2)/2, for states x (..., 2n+2)."""
        n, w = self.n, self.modes.omega
        x = np.asarray(x)
        return 0.5 * np.sum(x[..., n + 2 :] ** 2 + (w * x[..., 1 : n + 1]) ** 2, axis=-1)


@dataclass(frozen=True)
class LoopMode:
    """One oscillatory pole pair lambda of a linear loop: damping ratio -Re(lambda)/|lambda|, natural frequency
    |lambda|/(2 pi), and the loop it belongs to (in words)."""

    damping_ratio: float
    frequency_hz: float  #: Hz
    loop: str
