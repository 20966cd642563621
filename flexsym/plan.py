"""The rest-to-rest plan: the nominal torque of eq. (11) and the references of eq. (10).

Every planned signal is a linear differential operator applied to y_d. Since tau -> y has
no zeros (eq. 8), dividing the transfer functions of eqs. (3), (5) by eq. (8) gives, with
the normalised factors P_k(D) = 1 + 2 zeta_k D/omega_k + D^2/omega_k^2 and P = prod P_k,

    tau_d   = J D^2 P(D) y_d                                    (eq. 11)
    theta   = P(D) y_d
    delta_i = (J phi_i'(0)/omega_i^2) D^2 prod_{k != i} P_k(D) y_d

This is eq. (10) inverted without forming Q (whose entries grow like omega^(2n+1)); the
operator coefficients are convolutions of the quadratic factors' coefficients, and each
multiplies a derivative of the Bernstein polynomial in normalised time s = t/T.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from flexsym.errors import InputError
from flexsym.model import ModalModel
from flexsym.output import DesignOutput, design_output, x_star
from flexsym.trajectory import RestToRest

MAX_PLAN_MODES = 12


def min_degree(n_modes: int) -> int:
    """Smallest degree with y_d^(1..2n+1) zero at both ends: 4 n_e + 3 (Sect. 3)."""
    return 4 * n_modes + 3


def _factor(omega: float, zeta: float) -> np.ndarray:
    return np.array([1.0, 2 * zeta / omega, 1 / omega**2])


def operator_coefficients(model: ModalModel) -> dict[str, np.ndarray]:
    """Ascending-power coefficients in D = d/dt of the operators above (SI units)."""
    m = model.modes
    factors = [_factor(w, z) for w, z in zip(m.omega, m.zeta, strict=True)]
    P = np.array([1.0])
    for f in factors:
        P = np.convolve(P, f)
    ops = {"theta": P, "tau": model.J * np.concatenate([[0.0, 0.0], P])}
    for i in range(model.n):
        Pi = np.array([1.0])
        for k, f in enumerate(factors):
            if k != i:
                Pi = np.convolve(Pi, f)
        ops[f"delta_{i}"] = model.J * m.dphi0[i] / m.omega[i] ** 2 * np.concatenate([[0.0, 0.0], Pi])
    return ops


def alpha(model: ModalModel) -> np.ndarray:
    """alpha_i of eq. (11), i = 0..2n-1: tau_d = J/prod(w^2) [y^(2n+2) + sum alpha_i y^(i+2)]."""
    P = operator_coefficients(model)["theta"]
    return P[:-1] / P[-1]


@dataclass(frozen=True)
class PlanSamples:
    """A plan evaluated at times t (all arrays of len(t)); SI units, angles in rad."""

    t: np.ndarray
    y_d: np.ndarray
    tau_d: np.ndarray  #: eq. (11), N m
    x: np.ndarray  #: state (theta, delta, theta', delta'), shape (len(t), 2n+2)
    theta_c: np.ndarray  #: theta_c,d of eq. (12)
    dtheta_c: np.ndarray  #: its derivative, rad/s
    theta_t: np.ndarray  #: tip angle, eq. (6)


@dataclass(frozen=True)
class Plan:
    """A rest-to-rest motion theta_i -> theta_f in time T for the model's n_e modes (Sect. 3)."""

    model: ModalModel
    T: float  #: s
    theta_i: float  #: rad
    theta_f: float  #: rad
    degree: int  #: odd, >= 4 n_e + 3

    @cached_property
    def output(self) -> DesignOutput:
        return design_output(self.model)

    @cached_property
    def poly(self) -> RestToRest:
        return RestToRest(self.degree)

    @cached_property
    def _state_ops(self) -> np.ndarray:
        """(2n+2, order+1) operator matrix from [y, y', ...] to the state; order = 2n + 3."""
        n = self.model.n
        ops = operator_coefficients(self.model)
        order = 2 * n + 3
        M = np.zeros((2 * n + 2, order + 1))
        pos = [ops["theta"]] + [ops[f"delta_{i}"] for i in range(n)]
        for r, c in enumerate(pos):
            M[r, : c.size] = c
            M[n + 1 + r, 1 : c.size + 1] = c  # velocities: one more D
        return M

    @cached_property
    def tau_coefficients(self) -> np.ndarray:
        return operator_coefficients(self.model)["tau"]

    def derivatives(self, t: np.ndarray, order: int) -> np.ndarray:
        """y_d^(m)(t), m = 0..order, shape (order+1, len(t)); rest values outside [0, T]."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        s = t / self.T
        Y = self.poly.derivatives(s, order)
        scale = (self.theta_f - self.theta_i) / self.T ** np.arange(order + 1)
        Y *= scale[:, None]
        Y[0] += self.theta_i
        Y[1:, (s < 0) | (s > 1)] = 0.0
        return Y

    def tau_d(self, t: np.ndarray) -> np.ndarray:
        """Nominal torque of eq. (11), N m; zero outside [0, T]."""
        c = self.tau_coefficients
        return c @ self.derivatives(t, c.size - 1)

    def tau_rate(self, t: np.ndarray) -> np.ndarray:
        """Time derivative of eq. (11), N m/s (the same operator one derivative higher)."""
        c = self.tau_coefficients
        return c @ self.derivatives(t, c.size)[1:]

    def evaluate(self, t: np.ndarray) -> PlanSamples:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        M = self._state_ops
        Y = self.derivatives(t, M.shape[1] - 1)
        x = (M @ Y).T
        c = self.tau_coefficients
        Cc, _ = self.model.output("theta_c")
        Ct, _ = self.model.output("theta_t")
        return PlanSamples(t, Y[0], c @ Y[: c.size], x, x @ Cc, x @ self.model.velocity(Cc), x @ Ct)

    def peak_torque(self, samples: int = 20001) -> float:
        return float(np.max(np.abs(self.tau_d(np.linspace(0, self.T, samples)))))


def make_plan(model: ModalModel, T: float, theta_f: float, theta_i: float = 0.0, degree: int | None = None) -> Plan:
    """Validate a motion request and build its Plan (errors name the flag a user would set)."""
    n = model.n
    if not 1 <= n <= MAX_PLAN_MODES:
        raise InputError(f"--modes: planning supports 1 to {MAX_PLAN_MODES} modes, got {n}")
    degree = min_degree(n) if degree is None else degree
    if isinstance(degree, bool) or not isinstance(degree, int | np.integer):
        raise InputError(f"--degree must be an integer, got {degree!r}")
    if degree % 2 == 0 or degree < min_degree(n):
        raise InputError(f"--degree must be odd and >= 4 n_e + 3 = {min_degree(n)} for {n} modes, got {degree}")
    if not math.isfinite(T) or T <= 0:
        raise InputError(f"--time must be a finite duration > 0 s, got {T!r}")
    for flag, v in (("--from", theta_i), ("--angle", theta_f - theta_i)):
        if not math.isfinite(v):
            raise InputError(f"{flag} must be finite, got {v!r}")
    return Plan(model, float(T), float(theta_i), float(theta_f), int(degree))


def summary(plan: Plan) -> dict:
    """The numbers of `flexsym plan --json` (SI units)."""
    o = plan.output
    ends = np.array([0.0, plan.T])
    t = np.linspace(0, plan.T, 20001)
    p = plan.evaluate(t)
    xs = x_star(plan.model)
    return {
        "peak_torque": float(np.max(np.abs(p.tau_d))),
        "degree": plan.degree,
        "modes": plan.model.n,
        "T": plan.T,
        "theta_i": plan.theta_i,
        "theta_f": plan.theta_f,
        "J": plan.model.J,
        "frequencies_hz": plan.model.modes.frequencies_hz,
        "output": {"K": o.K, "gamma": o.gamma, "c": o.c, "d": o.d},
        "alpha": alpha(plan.model),
        "torque_boundary": plan.tau_d(ends),
        "torque_rate_boundary": plan.tau_rate(ends),
        "peak_tip_bending_deg": float(np.degrees(np.max(np.abs(p.theta_t - p.theta_c)))),  # the paper's 1.5 deg
        "peak_tip_deflection_from_rigid_deg": float(np.degrees(np.max(np.abs(p.theta_t - p.x[:, 0])))),
        "x_star": xs,
        "x_star_coefficients": plan.model.modes.shape(xs)[:, 0] / xs,
    }
