"""Eqs. (8)-(11) for a modal model whose damping couples the modes (the elastic joint's damper).

With a damper c across the joint spring the modal equations read

    delta'' + (diag(2 zeta omega) + c g g^T) delta' + diag(omega^2) delta = Theta tau,   J theta'' = tau,

(g_i the spring's twist in mode i, `flexsym.model.modes.JointModes`), and the flexible block has complex modes
lambda_r = omega_r (-zeta_r +- j sqrt(1 - zeta_r^2)) that are no longer those of single modes. Everything in
`flexsym.planning.plan` still holds with P(D) = prod_r (1 - D/lambda_r): the output y with y/tau = 1/(J s^2 P(s)) has
no zeros (it is eq. 8 with these omega_r, zeta_r), tau_d = J D^2 P(D) y_d and theta = P(D) y_d. Only the
modal coordinates change: from the partial fractions G_i(s) = sum_r R_ir/(s - lambda_r) of tau -> delta_i,

    delta_i = J D^2 P(D) G_i(D) y_d = -J D^2 sum_r (R_ir/lambda_r) prod_{q != r} (1 - D/lambda_q) y_d,

the same normalised factors as the uncoupled operators; with c = 0 each delta_i keeps only its own pair
and this is `flexsym.planning.plan.operator_coefficients` (tests/test_joint_plan.py). The design output's row is
y = theta + gamma theta' + Re sum_r (rho_r / w_r) z_r, with z = V^-1 (delta, delta') the complex modal
coordinates, w = V^-1 B their input gains and rho_r = 1/(J lambda_r^2 P'(lambda_r)) the residues of eq. (8).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexsym.errors import param_error
from flexsym.model.modal import ModalModel


def is_coupled(model: ModalModel) -> bool:
    """Whether the model's damping couples its modes (an elastic joint with a damper)."""
    joint = model.modes.arm.joint
    return joint is not None and joint.damping > 0


@dataclass(frozen=True)
class FlexiblePoles:
    """Eigen-decomposition of the flexible block (delta, delta') of a modal model."""

    lam: np.ndarray  #: 2n complex poles, upper-half-plane member first in each pair
    V: np.ndarray  #: eigenvectors (columns)
    w: np.ndarray  #: V^-1 B_f, input gains of the complex modal coordinates

    @property
    def omega(self) -> np.ndarray:
        """omega_r of each pair, rad/s (ascending)."""
        return np.abs(self.lam[0::2])

    @property
    def zeta(self) -> np.ndarray:
        return -self.lam[0::2].real / self.omega


def flexible_poles(model: ModalModel) -> FlexiblePoles:
    n = model.n
    Af = np.block([[np.zeros((n, n)), np.eye(n)], [model.A[n + 2 :, 1 : n + 1], model.A[n + 2 :, n + 2 :]]])
    lam, V = np.linalg.eig(Af)
    upper = np.argsort(np.abs(lam[lam.imag > 0]))
    if upper.size != n:  # an overdamped pair has no omega_r, zeta_r < 1 to write eq. (8) with
        raise param_error("joint.damping", f"{model.modes.arm.joint.damping!r} N m s/rad overdamps a mode: "
                          "the rest-to-rest plan needs every flexible pair underdamped")
    top = lam[lam.imag > 0][upper]
    Vt = V[:, lam.imag > 0][:, upper]
    lam2 = np.empty(2 * n, dtype=complex)
    lam2[0::2], lam2[1::2] = top, top.conj()
    V2 = np.empty((2 * n, 2 * n), dtype=complex)
    V2[:, 0::2], V2[:, 1::2] = Vt, Vt.conj()
    Bf = model.B[np.r_[1 : n + 1, n + 2 : 2 * n + 2]]
    return FlexiblePoles(lam2, V2, np.linalg.solve(V2, Bf))


def _linear(lam: complex) -> np.ndarray:
    return np.array([1.0, -1.0 / lam])


def _product(lams: np.ndarray) -> np.ndarray:
    P = np.array([1.0 + 0j])
    for x in lams:
        P = np.convolve(P, _linear(x))
    return P


def coupled_operators(model: ModalModel) -> dict[str, np.ndarray]:
    """The operators of `flexsym.planning.plan.operator_coefficients` (same keys and sizes) for a coupled model."""
    n, J = model.n, model.J
    poles = flexible_poles(model)
    P = _product(poles.lam).real
    ops = {"theta": P, "tau": J * np.concatenate([[0.0, 0.0], P])}
    R = poles.V[:n] * poles.w  # R[i, r]: residue of tau -> delta_i at lambda_r
    for i in range(n):
        acc = np.zeros(2 * n, dtype=complex)
        for r, lr in enumerate(poles.lam):
            acc += R[i, r] / lr * _product(np.delete(poles.lam, r))
        # degree 2n - 1 in D before D^2; the top term cancels (relative degree 2 of a position)
        ops[f"delta_{i}"] = -J * np.concatenate([[0.0, 0.0], acc.real[: 2 * n - 1]])
    return ops


def output_coefficients(model: ModalModel) -> tuple[float, float, np.ndarray, np.ndarray, np.ndarray]:
    """(K, gamma, c, d, residues) of the zero-free output y = theta + gamma theta' + c delta + d delta'."""
    n, J = model.n, model.J
    poles = flexible_poles(model)
    P = _product(poles.lam)
    gamma = float(-P[1].real)
    dP = P[1:] * np.arange(1, P.size)
    rho = np.array([1.0 / (J * lr**2 * np.polyval(dP[::-1], lr)) for lr in poles.lam])
    h = ((rho / poles.w) @ np.linalg.inv(poles.V)).real
    K = float(np.prod(poles.omega**2) / J)
    return K, gamma, h[:n], h[n:], rho[0::2]
