"""The design output with no transfer-function zeros: eqs. (7)-(10) of the paper.

    y = theta + sum c_i delta_i + gamma theta' + sum d_i delta_i'                      (7)
    y(s)/tau(s) = K / (s^2 prod (s^2 + 2 zeta_i omega_i s + omega_i^2))                (8)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from flexsym.model.coupling import is_coupled, output_coefficients
from flexsym.model.modal import ModalModel


@dataclass(frozen=True)
class DesignOutput:
    """Coefficients of eq. (7): y = h x with h = (1, c, gamma, d)."""

    K: float  #: gain of eq. (8), rad/(N m s^2n... ) = prod omega_i^2 / J
    gamma: float  #: s
    c: np.ndarray  #: sqrt(kg) (per unit delta_i)
    d: np.ndarray  #: sqrt(kg) s
    residues: np.ndarray  #: R_i = a_i + j b_i of eq. (8) at the poles omega_i (-zeta_i + j sqrt(1 - zeta_i^2))

    @property
    def h(self) -> np.ndarray:
        """Row of y over the state (theta, delta, theta', delta')."""
        return np.concatenate([[1.0], self.c, [self.gamma], self.d])


def design_output(model: ModalModel) -> DesignOutput:
    """Eq. (9): K, gamma, c_i, d_i from the residues R_i = Delta_i Gamma_i of the paper."""
    if is_coupled(model):
        return DesignOutput(*output_coefficients(model))
    m = model.modes
    w, z = m.omega, m.zeta
    K = float(np.prod(w**2) / model.J)
    sq = np.sqrt(1 - z**2)
    rho = 4 * w**3 * z * (1 - z**2)
    sigma = 2 * w**3 * (2 * z**2 - 1) * sq
    a = np.empty(model.n)
    b = np.empty(model.n)
    for i in range(model.n):
        k = np.arange(model.n) != i
        v = w[i] ** 2 * (2 * z[i] ** 2 - 1) + w[k] ** 2 - 2 * w[i] * w[k] * z[i] * z[k]
        ww = 2 * w[i] * sq[i] * (w[k] * z[k] - w[i] * z[i])
        delta = K / ((rho[i] ** 2 + sigma[i] ** 2) * np.prod(v**2 + ww**2))
        gam = (rho[i] - 1j * sigma[i]) * np.prod(v - 1j * ww)
        a[i], b[i] = delta * gam.real, delta * gam.imag
    gamma = float(-np.sum(2 * z / w))
    c = 2 * w / m.dphi0 * (a * z - b * sq)
    d = 2 * a / m.dphi0
    return DesignOutput(K, gamma, c, d, a + 1j * b)


def undamped_c(model: ModalModel) -> np.ndarray:
    """c_i of eq. (9) for zeta = 0 (the formula of ref. [9] quoted after eq. 9)."""
    w2 = model.modes.omega**2
    return np.array([
        -1.0 / (model.J * model.modes.dphi0[i]) * np.prod([w2[j] / (w2[j] - w2[i]) for j in range(model.n) if j != i])
        for i in range(model.n)
    ])


def q_matrix(model: ModalModel, out: DesignOutput) -> np.ndarray:
    """Q of eq. (10): [y, y', ..., y^(2n+1)] = x^T Q, columns (h A^k)^T.

    Badly conditioned in SI units beyond a few modes (entries scale like omega^k); the planner
    does not use it but the modal operators of `plan.py`. It is here for eq. (10) and checks.
    """
    rows = [out.h]
    for _ in range(2 * model.n + 1):
        rows.append(rows[-1] @ model.A)
    return np.array(rows).T


NO_X_STAR = ("the leading numerator coefficient 1/J + sum phi_i'(0) phi_i(x)/x of tau -> theta(x) keeps its sign "
             "on (0, l]: no point of the link has its zeros at infinity (a heavy tip keeps theta(x) minimum phase "
             "up to the tip)")
"""Why `x_star` is None."""


def x_star(model: ModalModel) -> float | None:
    """Point x* (m) where the zeros of tau -> theta(x) = theta + sum phi_i(x)/x delta_i vanish (zeta = 0), or None
    if there is none (`NO_X_STAR`).

    The highest numerator coefficient of that transfer function, 1/J + sum phi_i'(0) phi_i(x)/x,
    vanishes at up to n_e points along the link; beyond the outermost one the zeros are real pairs
    (non-minimum phase, like theta_t), so that one is x*. With one mode theta(x*) is exactly
    the design output; with more modes phi_i(x*)/x* differs from c_i (the truncated model has
    no single point with all n_e zeros at infinity), which `flexsym plan --json` reports.
    A heavy payload can keep the coefficient positive all along the link: then there is no x*.
    """
    m = model.modes
    length = m.arm.beam.length

    def lead(x: np.ndarray | float) -> np.ndarray:
        x = np.atleast_1d(np.asarray(x, dtype=float))
        return 1.0 / model.J + m.dphi0 @ m.shape(x) / x

    xs = np.linspace(1e-3 * length, length, 400)
    vals = lead(xs)
    idx = np.nonzero(np.sign(vals[:-1]) != np.sign(vals[1:]))[0]
    if idx.size == 0:
        return None
    return float(brentq(lambda x: float(lead(x)[0]), xs[idx[-1]], xs[idx[-1] + 1], xtol=1e-14))
