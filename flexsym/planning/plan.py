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
from functools import cache, cached_property

import numpy as np

from flexsym.errors import param_error
from flexsym.model.coupling import coupled_operators, is_coupled
from flexsym.model.modal import ModalModel
from flexsym.planning.output import NO_X_STAR, DesignOutput, design_output, x_star
from flexsym.planning.trajectory import RestToRest

MAX_PLAN_MODES = 12
REPRESENTABLE = 1e150
"""Largest magnitude a plan may need in any term of its signals (y_d^(k) and each term of the operators on it):
their squares (energies, RMS) and sums stay finite in double precision. Requests beyond it are refused."""


@cache
def _rest_to_rest(degree: int) -> RestToRest:
    """One polynomial per degree: its exact factors take ~50 ms at degree 27, and a search on T re-plans."""
    return RestToRest(degree)


def min_degree(n_modes: int) -> int:
    """Smallest degree with y_d^(1..2n+1) zero at both ends: 4 n_e + 3 (Sect. 3)."""
    return 4 * n_modes + 3


def _factor(omega: float, zeta: float) -> np.ndarray:
    return np.array([1.0, 2 * zeta / omega, 1 / omega**2])


def operator_coefficients(model: ModalModel) -> dict[str, np.ndarray]:
    """Ascending-power coefficients in D = d/dt of the operators above (SI units)."""
    if is_coupled(model):
        return coupled_operators(model)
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
        return _rest_to_rest(self.degree)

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
    def _poly_peaks(self) -> np.ndarray:
        """max over [0, 1] of |P^(k)|, k = 0..2n+4, on a 257-point grid: for judging magnitudes, not to print."""
        return np.abs(self.poly.derivatives(np.linspace(0.0, 1.0, 257), 2 * self.model.n + 4)).max(axis=1)

    @cached_property
    def tau_coefficients(self) -> np.ndarray:
        return operator_coefficients(self.model)["tau"]

    def derivatives(self, t: np.ndarray, order: int) -> np.ndarray:
        """y_d^(m)(t), m = 0..order, shape (order+1, len(t)); rest values outside [0, T]."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        s = t / self.T
        Y = self.poly.derivatives(s, order)
        scale = (self.theta_f - self.theta_i) * (1.0 / self.T) ** np.arange(order + 1)  # no overflow at long T
        Y *= scale[:, None]
        Y[0] += self.theta_i
        Y[1:, (s < 0) | (s > 1)] = 0.0
        return Y

    def tau_d(self, t: np.ndarray) -> np.ndarray:
        """Nominal torque of eq. (11), N m; zero outside [0, T].

        Examples
        --------
        >>> import math
        >>> import numpy as np
        >>> import flexsym as fx
        >>> plan = fx.plan(fx.preset("dma-identified"), theta_f=math.pi, T=2.2, degree=19)
        >>> tau = plan.tau_d(np.linspace(0.0, 2.2, 2201))
        >>> bool(abs(tau[0]) < 1e-9 * plan.peak_torque and abs(tau[-1]) < 1e-9 * plan.peak_torque)
        True
        >>> plan.tau_d([-1.0, 3.0])  # before and after the move
        array([0., 0.])
        """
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

    def theta_c_ref(self, t: np.ndarray) -> np.ndarray:
        """theta_c,d(t), rad: the joint angle of the planned motion, the reference of the PD of eq. (12)."""
        return self.evaluate(t).theta_c

    @cached_property
    def peak_torque(self) -> float:
        """max |tau_d| over [0, T] on 20001 samples, N m (the continuous peak is higher by less than 1e-7)."""
        return float(np.max(np.abs(self.tau_d(np.linspace(0, self.T, 20001)))))


def _log_term_peaks(plan: Plan, coefficients: np.ndarray) -> np.ndarray:
    """log10 of max_t |c_k y_d^(k)(t)| for each term k of each operator row c of `coefficients`, for a 1-rad slew
    (-inf for a zero term). In logarithms, so that it can judge requests whose signals would overflow."""
    C = np.atleast_2d(coefficients)
    k = np.arange(C.shape[1])
    out = np.full(C.shape, -np.inf)
    live = (C != 0) & (plan._poly_peaks[k] > 0)
    out[live] = (np.log10(np.abs(C[live])) + np.log10(np.broadcast_to(plan._poly_peaks[k], C.shape)[live])
                 - np.broadcast_to(k, C.shape)[live] * math.log10(plan.T))
    return out


def _check_representable(plan: Plan) -> None:
    ops = np.vstack([plan._state_ops, np.eye(plan._state_ops.shape[1])])  # state rows and y_d^(k) themselves
    unit = float(np.max(_log_term_peaks(plan, ops)))
    if unit > math.log10(REPRESENTABLE):
        raise param_error("T", f"= {plan.T!r} s is too short to plan in double precision (a 1 rad slew needs "
                               f"signals ~1e{unit:.0f}, more than {REPRESENTABLE:g})")
    slew = abs(plan.theta_f - plan.theta_i)
    if slew > 0 and unit + math.log10(slew) > math.log10(REPRESENTABLE):
        raise param_error("theta_f", f"= {plan.theta_f!r} rad: a slew of {slew:g} rad in {plan.T:g} s needs "
                                     f"signals ~1e{unit + math.log10(slew):.0f}, more than {REPRESENTABLE:g}")


def make_plan(model: ModalModel, T: float, theta_f: float, theta_i: float = 0.0, degree: int | None = None) -> Plan:
    """Validate a motion request and build its Plan (errors name the parameter: InputError.param)."""
    n = model.n
    if not 1 <= n <= MAX_PLAN_MODES:
        raise param_error("n_modes", f"must be 1 to {MAX_PLAN_MODES} for planning, got {n}")
    degree = min_degree(n) if degree is None else degree
    if isinstance(degree, bool) or not isinstance(degree, int | np.integer):
        raise param_error("degree", f"must be an integer, got {degree!r}")
    if degree % 2 == 0 or degree < min_degree(n):
        raise param_error("degree", f"must be odd and >= 4 n_e + 3 = {min_degree(n)} for {n} modes, got {degree}")
    if not math.isfinite(T) or T <= 0:
        raise param_error("T", f"must be a finite duration > 0 s, got {T!r}")
    for name, v in (("theta_i", theta_i), ("theta_f", theta_f)):
        if not (math.isfinite(v) and abs(v) <= REPRESENTABLE):
            raise param_error(name, f"must be a finite angle of at most {REPRESENTABLE:g} rad, got {v!r}")
    plan = Plan(model, float(T), float(theta_i), float(theta_f), int(degree))
    _check_representable(plan)
    return plan


def feasible_time(plan: Plan, torque_max: float) -> float:
    """A motion time (s) at which the same move's peak |tau_d| is at most torque_max: each of the m terms of
    eq. (11), c_k y_d^(k) ~ T^-k, is at most torque_max / m there. An upper bound on the shortest such T (a start
    for a search, e.g. `flexsym.studies.compare.min_time`), within a few times it. torque_max: finite, > 0 N m."""
    slew = abs(plan.theta_f - plan.theta_i)
    if slew == 0:
        return plan.T  # no torque at all
    logs = _log_term_peaks(plan, plan.tau_coefficients)[0]
    k = np.nonzero(np.isfinite(logs))[0]
    budget = math.log10(torque_max / (k.size * slew))
    return plan.T * float(np.max(10.0 ** ((logs[k] - budget) / k)))


def summary(plan: Plan) -> dict:
    """The numbers of `flexsym plan --json` (SI units)."""
    o = plan.output
    ends = np.array([0.0, plan.T])
    t = np.linspace(0, plan.T, 20001)
    p = plan.evaluate(t)
    xs = x_star(plan.model) if plan.model.modes.arm.joint is None else None  # no x* behind a joint spring
    peak = float(np.max(np.abs(p.tau_d)))
    torque_max = plan.model.modes.arm.actuator.torque_max
    return {
        "peak_torque": peak,
        "torque_max": torque_max,  # the arm's actuator limit (inf: none)
        "exceeds_torque_max": peak > torque_max,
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
        "x_star": xs,  # None (JSON null) where the link has no such point, and x_star_note says why
        "x_star_coefficients": None if xs is None else plan.model.modes.shape(xs)[:, 0] / xs,
        "x_star_note": NO_X_STAR if xs is None else None,
    }
