"""The plan and the joint law of eqs. (10)-(13) as casadi SX expressions, from the planner's own objects.

One casadi Function

    flexsym_torque(t, theta_i, theta_f, T, theta_c, dtheta_c) -> (tau, tau_ff, theta_c_ref, dtheta_c_ref)

evaluates what `flexsym.planning.plan.Plan.evaluate` and the PlanLaw of `flexsym.bench.controllers` compute in Python:
the motion (theta_i, theta_f, T) is an argument, the arm's modal data, the polynomial degree,
the gains, the friction levels and the saturation are constants. Nothing is derived a second
time: the state operator `Plan._state_ops`, the torque operator `Plan.tau_coefficients`, the
output rows of the `ModalModel` and the exact monomial coefficients of the `RestToRest`
polynomial are read from a template plan of the same model and degree.

The polynomial is evaluated in the exactly factored form of `flexsym.planning.trajectory` (the same
factors as the Plan, Horner in u^2), so C and Python agree to a few roundings.

The robust variant (`robust_spec`, `flexsym codegen --planner polynomial_robust`) bakes in the shape coefficients of a
`flexsym.planning.robust.RobustPlan` designed for one motion time: the design output is P_N + (4 q)^(p+1) W(2 s - 1),
P_N in the same factored form, the shape term as `flexsym.planning.robust.shape_derivatives` evaluates it (Leibniz near
the ends, Clenshaw on an exactly computed series in between). The law and its inputs are those of eqs.
(11)-(13): it measures nothing beyond theta_c and its velocity. Any T keeps the motion exactly rest-to-rest; the
robustness is tuned for the design T.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction
from functools import cached_property

import casadi as ca
import numpy as np

from flexsym.errors import InputError
from flexsym.model.arm import Arm, Friction
from flexsym.model.modal import ModalModel
from flexsym.model.modes import compute_modes
from flexsym.paper import KD, KP
from flexsym.planning.family import TOL as FAMILY_TOL
from flexsym.planning.family import PlanFamily, plan_family
from flexsym.planning.plan import Plan, make_plan
from flexsym.planning.robust import END, RobustPlan, q_power_terms, robust_plan, shape_series
from flexsym.planning.trajectory import RestToRest

FUNCTION = "flexsym_torque"
INPUTS = ("t", "theta_i", "theta_f", "T", "theta_c", "dtheta_c")
INPUT_UNITS = ("s", "rad", "rad", "s", "rad", "rad/s")
PAYLOAD = "Mp"
SCHEDULED_INPUTS = INPUTS[:4] + (PAYLOAD,) + INPUTS[4:]
"""The payload-scheduled evaluator's arguments: the payload mass (kg) after the motion, before the measurements."""
SCHEDULED_UNITS = INPUT_UNITS[:4] + ("kg",) + INPUT_UNITS[4:]
OUTPUTS = ("tau", "tau_ff", "theta_c_ref", "dtheta_c_ref")
OUTPUT_UNITS = ("N m", "N m", "rad", "rad/s")



@dataclass(frozen=True)
class TorqueSpec:
    """What the generated evaluator bakes in: model, degree, the law's gains, friction and saturation."""

    model: ModalModel
    degree: int  #: N, odd, >= 4 n_e + 3
    kp: float = KP  #: N m/rad
    kd: float = KD  #: N m s/rad
    friction: Friction | None = None  #: compensated friction of eq. (13); None = no compensation
    torque_max: float = math.inf  #: saturation of the command, N m
    shape: tuple[float, ...] = ()  #: robust shape coefficients (planning.robust.RobustPlan); () = the plain polynomial
    design_T: float | None = None  #: s, the motion time the robust shape was designed for
    family: PlanFamily | None = None  #: payload-scheduled: the plan's operators are its interpolants in Mp

    def __post_init__(self) -> None:
        for flag, v in (("--kp", self.kp), ("--kd", self.kd)):
            if not math.isfinite(v) or v < 0:
                raise InputError(f"{flag} must be a finite gain >= 0, got {v!r}")
        if not self.torque_max > 0:
            raise InputError(f"torque_max must be > 0 N m, got {self.torque_max!r}")
        make_plan(self.model, 1.0, 1.0, 0.0, self.degree)  # refuses a degree too low for the model (--degree)

    @property
    def robust(self) -> bool:
        return bool(self.shape)

    @property
    def scheduled(self) -> bool:
        return self.family is not None

    @property
    def inputs(self) -> tuple[str, ...]:
        return SCHEDULED_INPUTS if self.scheduled else INPUTS

    @property
    def input_units(self) -> tuple[str, ...]:
        return SCHEDULED_UNITS if self.scheduled else INPUT_UNITS

    def plan(self, T: float, theta_f: float, theta_i: float = 0.0, mp: float | None = None) -> Plan:
        """The Python plan of a motion that this evaluator computes (make_plan's checks); for a scheduled
        evaluator, at payload mp (default: the middle of its range) from the family's interpolants."""
        if self.family is not None:
            return self.family.at(self.family.mean if mp is None else mp, T, theta_f, theta_i)
        plan = make_plan(self.model, T, theta_f, theta_i, self.degree)
        if self.robust:
            return RobustPlan(self.model, plan.T, plan.theta_i, plan.theta_f, self.degree, self.shape)
        return plan

    @cached_property
    def template(self) -> Plan:
        """A plan of this model, degree (and shape); only its motion-independent objects are used."""
        return self.plan(1.0, 1.0)


def spec_from_arm(arm: Arm, degree: int | None = None, kp: float = KP, kd: float = KD,
                  friction_compensation: bool = True) -> TorqueSpec:
    """The evaluator for an arm file: its modes, friction (eq. 13) and torque limit."""
    model = ModalModel(compute_modes(arm))
    degree = make_plan(model, 1.0, 1.0, 0.0, degree).degree  # the planner's default and checks
    return TorqueSpec(model, degree, kp, kd, arm.friction if friction_compensation else None,
                      arm.actuator.torque_max)


def scheduled_spec(arm: Arm, payload: tuple[float, float], degree: int | None = None, kp: float = KP,
                   kd: float = KD, friction_compensation: bool = True, *,
                   motion: tuple[float, float, float] = (0.0, math.pi, 2.2), jp: tuple[float, float] | None = None,
                   chebyshev_degree: int | None = None, tol: float = FAMILY_TOL) -> TorqueSpec:
    """The payload-scheduled evaluator: the law of `spec_from_arm` on the `flexsym.planning.family.plan_family` of
    the arm over payload = (lo, hi) kg; its bound is for motion = (theta_i rad, theta_f rad, T s) (the example's)."""
    theta_i, theta_f, T = motion
    family = plan_family(arm, theta_f, T, payload, theta_i=theta_i, degree=degree, jp=jp,
                         chebyshev_degree=chebyshev_degree, tol=tol)
    model = family.at(family.mean).model
    fr = arm.friction if friction_compensation else None
    return TorqueSpec(model, family.degree, kp, kd, fr, arm.actuator.torque_max, family=family)


def robust_spec(arm: Arm, T: float, degree: int | None = None, kp: float = KP, kd: float = KD,
                friction_compensation: bool = True) -> TorqueSpec:
    """The robust evaluator: `spec_from_arm` with the shape of `flexsym.planning.robust.robust_plan` for motions of T s
    (the shape does not depend on the angle) under this loop."""
    spec = spec_from_arm(arm, degree, kp, kd, friction_compensation)
    plan = robust_plan(spec.model, T, 1.0, 0.0, spec.degree, kp=kp, kd=kd, friction=spec.friction)
    return TorqueSpec(spec.model, spec.degree, kp, kd, spec.friction, spec.torque_max, plan.shape, plan.T)


# --- SX building blocks --------------------------------------------------------------------------


def _horner(coeffs: tuple[Fraction, ...], x: ca.SX) -> ca.SX:
    y = ca.SX(float(coeffs[-1]))
    for ck in reversed(coeffs[:-1]):
        y = y * x + float(ck)
    return y


def _horner_parity(coeffs: tuple[Fraction, ...], u: ca.SX, u2: ca.SX) -> ca.SX:
    """Horner in u^2 for an even or odd polynomial (R_m has the parity of m - 1: P' is even in u)."""
    if not any(coeffs[1::2]):
        return _horner(coeffs[0::2], u2)
    if any(coeffs[0::2]):
        raise ArithmeticError("R_m is neither even nor odd")
    return u * _horner(coeffs[1::2], u2)


def _power(x: ca.SX, k: int) -> ca.SX:
    """x^k by squaring (relative error ~ log2(k) roundings; no pow() call in the C code)."""
    result, base = None, x
    while k:
        if k & 1:
            result = base if result is None else result * base
        k >>= 1
        if k:
            base = base * base
    return ca.SX(1.0) if result is None else result


def poly_sx(poly: RestToRest, s: ca.SX, order: int) -> list[ca.SX]:
    """P^(m)(s), m = 0..order, for s in [0, 1]; outside, P is 0 or 1 and P^(m >= 1) is not to be used.

    s is not clamped: a clamp made of if_else multiplies into every product of s in casadi's
    simplification; the branches are instead selected on the results (a C ternary, so a value that
    overflows for a huge |s| is never used).
    """
    f = poly.factors
    u = s - 0.5
    u2 = u * u
    even, odd = _horner(f.A[0::2], u2), u * _horner(f.A[1::2], u2)  # A(+-u) = even +- odd
    low = _power(s, f.p + 1) * (even + odd)  # v = s
    high = _power(1 - s, f.p + 1) * (even - odd)  # v = 1 - s, u -> -u
    P = ca.if_else(s <= 0, 0.0, ca.if_else(s >= 1, 1.0, ca.if_else(s <= 0.5, low, 1 - high)))
    q = s * (1 - s)
    qk = [ca.SX(1.0)]
    for _ in range(f.p):
        qk.append(qk[-1] * q)
    return [P] + [qk[f.exponent(m)] * _horner_parity(f.R[m - 1], u, u2) for m in range(1, order + 1)]


def _clenshaw(c: np.ndarray, x: ca.SX) -> ca.SX:
    """sum c_k T_k(x) by Clenshaw's recurrence (as numpy's chebval)."""
    if c.size == 1:
        return ca.SX(float(c[0]))
    b1, b2 = ca.SX(0.0), ca.SX(0.0)
    for ck in c[:0:-1]:
        b1, b2 = 2 * x * b1 - b2 + float(ck), b1
    return x * b1 - b2 + float(c[0])


def design_sx(plan: Plan, s: ca.SX, order: int) -> list[ca.SX]:
    """The normalised design output and its derivatives: P (poly_sx), plus for a RobustPlan its shape term,
    as `flexsym.planning.robust.shape_derivatives` computes it (Leibniz over exact powers near the ends, Clenshaw on the
    exact series of the product in between)."""
    P = poly_sx(plan.poly, s, order)
    if not isinstance(plan, RobustPlan) or not plan.shape:
        return P
    j = plan.poly.smoothness + 1
    x = 2 * s - 1
    W, middle = shape_series(plan.poly.smoothness, plan.shape, order)
    Wv = [_clenshaw(c, x) for c in W]
    Q = []
    for i in range(order + 1):
        acc = ca.SX(0.0)
        for c, a, b in q_power_terms(j, i):
            acc = acc + c * (_power(s, a) * _power(1 - s, b))
        Q.append(acc)
    inside = ca.logic_and(s > 0, s < 1)
    ends = ca.logic_or(s < END, s > 1 - END)
    out = []
    for m in range(order + 1):
        leibniz = ca.SX(0.0)
        for i in range(m + 1):
            leibniz = leibniz + math.comb(m, i) * Q[i] * Wv[m - i]
        term = ca.if_else(ends, leibniz, _clenshaw(middle[m], x))
        out.append(P[m] + (ca.if_else(inside, term, 0.0) if m == 0 else term))  # zero outside, as the plan's
    return out


def _dot(coeffs, terms: list[ca.SX]) -> ca.SX:
    """sum_k coeffs_k terms_k over the coefficients that are not the number 0 (a coefficient may be an SX)."""
    acc = ca.SX(0.0)
    for ck, y in zip(coeffs, terms, strict=False):
        if isinstance(ck, ca.SX):
            acc = acc + ck * y
        elif ck != 0.0:
            acc = acc + float(ck) * y
    return acc


def _live(v) -> bool:
    return isinstance(v, ca.SX) or v != 0.0


@dataclass(frozen=True)
class Operators:
    """The rows the plan's signals are made of (numbers, or SX of the payload): state M (eq. 10), torque c (eq. 11),
    output rows C_c and C_c' (eq. 6)."""

    M: np.ndarray  #: (2n+2, 2n+4), object or float
    c: np.ndarray  #: (2n+3,)
    Cc: np.ndarray  #: (2n+2,)
    Cv: np.ndarray  #: (2n+2,)


def plan_operators(plan: Plan) -> Operators:
    """A plan's own operators, as Plan.evaluate uses them."""
    Cc, _ = plan.model.output("theta_c")
    return Operators(plan._state_ops, plan.tau_coefficients, Cc, plan.model.velocity(Cc))


def chebyshev_sx(x: ca.SX, degree: int) -> list[ca.SX]:
    """T_0(x) .. T_degree(x) by the recurrence of `flexsym.planning.family.chebyshev_basis` (shared by every
    coefficient)."""
    out = [ca.SX(1.0), x]
    for _ in range(degree - 1):
        out.append(2.0 * x * out[-1] - out[-2])
    return out[: degree + 1]


def scheduled_operators(family: PlanFamily, mp: ca.SX) -> Operators:
    """The family's interpolants at the symbolic payload mp (in its range; the C entry point clamps): each operator
    entry sum_j C_j T_j(x) as `PlanFamily.values` sums it; the output rows from the interpolated phi_i'(0) in the
    form `ModalModel.output` gives them (checked on the family's plan at mid-range)."""
    lo, hi = family.payload
    basis = chebyshev_sx((2.0 * mp - lo - hi) / (hi - lo), family.chebyshev_degree)
    C = family.coefficients

    def entry(col: int):
        if not np.any(C[:, col]):
            return 0.0
        return _dot(C[:, col], basis)

    L = family.layout
    c = np.array([entry(k) for k in range(L.tau.start, L.tau.stop)], dtype=object)
    M = np.array([entry(k) for k in range(L.state[0].start, L.state[0].stop)], dtype=object).reshape(L.state[1])
    dphi0 = next(sl for name, sl, _ in L.modes if name == "dphi0")
    n = dphi0.stop - dphi0.start
    Cc = np.array([1.0] + [entry(k) for k in range(dphi0.start, dphi0.stop)] + [0.0] * (n + 1), dtype=object)
    Cv = np.array([0.0] * (n + 1) + [1.0] + list(Cc[1 : n + 1]), dtype=object)
    mid = plan_operators(family.at(family.mean))
    d = mid.Cc[1 : n + 1]
    if not (np.array_equal(mid.Cc, np.concatenate([[1.0], d, np.zeros(n + 1)]))
            and np.array_equal(mid.Cv, np.concatenate([np.zeros(n + 1), [1.0], d]))):
        raise RuntimeError("the model's theta_c rows are not (1, phi'(0), 0) and (0, 1, phi'(0)): update "
                           "scheduled_operators")
    return Operators(M, c, Cc, Cv)


@dataclass(frozen=True)
class PlanSX:
    """Plan.evaluate as expressions of (t, theta_i, theta_f, T)."""

    y: list[ca.SX]  #: y_d^(m)(t), m = 0..2n+3 (rest values outside [0, T])
    x: list[ca.SX]  #: state (theta, delta, theta', delta')
    tau_d: ca.SX  #: eq. (11), N m
    theta_c: ca.SX  #: theta_c,d, rad
    dtheta_c: ca.SX  #: rad/s


def plan_sx(plan: Plan, t: ca.SX, theta_i: ca.SX, theta_f: ca.SX, T: ca.SX, ops: Operators | None = None) -> PlanSX:
    """Plan.derivatives and Plan.evaluate for a symbolic motion (eqs. 10, 11); ops: the operators (default: the
    plan's own numbers; `scheduled_operators` for expressions of the payload)."""
    ops = plan_operators(plan) if ops is None else ops
    M, c = ops.M, ops.c
    used = [k for k in range(M.shape[1]) if any(_live(v) for v in M[:, k]) or (k < c.size and _live(c[k]))]
    order = max(used)
    s = t / T
    inside = ca.logic_and(s >= 0, s <= 1)
    P = design_sx(plan, s, order)
    dth = theta_f - theta_i
    y = [dth * P[0] + theta_i]
    Tm = ca.SX(1.0)
    for m in range(1, order + 1):
        Tm = Tm * T  # independent divisions below: casadi turns x * (1/T) into x/T, a dependent chain
        y.append(ca.if_else(inside, P[m] * (dth / Tm), 0.0))
    y += [ca.SX(0.0)] * (M.shape[1] - 1 - order)
    x = [_dot(row, y) for row in M]
    return PlanSX(y, x, _dot(c, y), _dot(ops.Cc, x), _dot(ops.Cv, x))


def law_sx(spec: TorqueSpec, plan: PlanSX, theta_c: ca.SX, dtheta_c: ca.SX) -> tuple[ca.SX, ...]:
    """Eqs. (12)-(13) with saturation: (tau, tau_ff, theta_c_ref, dtheta_c_ref)."""
    v = plan.dtheta_c
    tau_ff = plan.tau_d
    if spec.friction is not None:
        sgn = (v > 0) - (v < 0)  # sgn(0) = 0: no compensation at rest
        tau_ff = tau_ff + (spec.friction.Fs * sgn + spec.friction.Fv * v)
    tau = tau_ff + spec.kp * (plan.theta_c - theta_c) + spec.kd * (v - dtheta_c)
    if math.isfinite(spec.torque_max):
        tm = spec.torque_max
        tau = ca.if_else(tau > tm, tm, ca.if_else(tau < -tm, -tm, tau))
    return tau, tau_ff, plan.theta_c, v


def torque_function(spec: TorqueSpec) -> ca.Function:
    """The casadi Function flexsym_torque(t, theta_i, theta_f, T, theta_c, dtheta_c) of eqs. (10)-(13); scheduled:
    flexsym_torque(t, theta_i, theta_f, T, Mp, theta_c, dtheta_c), Mp in the family's range."""
    args = {name: ca.SX.sym(name) for name in spec.inputs}
    ops = scheduled_operators(spec.family, args[PAYLOAD]) if spec.family is not None else None
    p = plan_sx(spec.template, args["t"], args["theta_i"], args["theta_f"], args["T"], ops)
    outs = law_sx(spec, p, args["theta_c"], args["dtheta_c"])
    return ca.Function(FUNCTION, list(args.values()), list(outs), list(spec.inputs), list(OUTPUTS))


# --- the modal model in casadi -------------------------------------------------------------------


def dynamics(model: ModalModel, output: str = "theta_c") -> ca.Function:
    """x' = A x + B tau and y = C x + D tau of eqs. (3), (5), (6) as a casadi Function (x, tau) -> (dx, y)."""
    x = ca.SX.sym("x", 2 * model.n + 2)
    tau = ca.SX.sym("tau")
    C, D = model.output(output)
    dx = ca.mtimes(ca.DM(model.A), x) + ca.DM(model.B) * tau
    return ca.Function("flexsym_dynamics", [x, tau], [dx, ca.mtimes(ca.DM(C).T, x) + D * tau],
                       ["x", "tau"], ["dx", output])


def frequency_response(model: ModalModel, omega: np.ndarray, output: str = "theta_c") -> np.ndarray:
    """Transfer tau -> output at s = j omega from the casadi state space: C (j w I - A)^-1 B + D.

    casadi is real, so (j w I - A) z = B is solved as [[-A, -w I], [w I, -A]] [Re z; Im z] = [B; 0].
    A, B, C, D are the Jacobians of `dynamics`.
    """
    f = dynamics(model, output)
    x, tau = f.sx_in()
    dx, y = f(x, tau)
    A, B = ca.jacobian(dx, x), ca.jacobian(dx, tau)
    C, D = ca.jacobian(y, x), ca.jacobian(y, tau)
    w = ca.SX.sym("w")
    k = x.numel()
    I = ca.SX.eye(k)
    z = ca.solve(ca.blockcat([[-A, -w * I], [w * I, -A]]), ca.vertcat(B, ca.SX.zeros(k, 1)))
    g = ca.Function("g", [w], [ca.mtimes(C, z[:k]) + D, ca.mtimes(C, z[k:])])
    re, im = g.map(len(omega))(ca.DM(np.asarray(omega, dtype=float)).T)
    return np.asarray(re).ravel() + 1j * np.asarray(im).ravel()
