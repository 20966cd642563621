"""The robust rest-to-rest plan: a design output y_d whose closed-loop residual is insensitive to model errors.

Why the paper's law loses its rest-to-rest property. Under the joint PD of eq. (12) the arm is driven by
u = tau_d + kp theta_c,d + kd' theta_c,d' (kd' = kd + Fv: the compensated viscous friction acts on the
tracking error like more damping) through the closed loop x' = A_cl x + B u, A_cl = A - B (kp C_c + kd' C_c A)
(`flexsym.studies.compare.closed_loop_modes`). All three signals are operators on y_d, so on the nominal model the loop
ends at rest. On a plant whose frequencies are off, the state left at T has a component along each closed-loop
mode lambda_i of size ~ |int_0^T e^{lambda_i (T - t)} u(t) dt - its nominal value|; the lightly damped mode at
2.57 Hz of the DMA arm (the hub on the PD spring swinging with the first link mode) dominates, and the degree-19
polynomial of a 0.8 s move has a lot of energy there (72 mrad of residual tip deflection for -10 % frequencies).

The plan. y_d = theta_i + (theta_f - theta_i) Y(t/T) with

    Y(s) = P_N(s) + (4 q)^(p+1) W(2 s - 1),   q = s (1 - s),   W(x) = sum_{k<K} c_k T_k(x) (Chebyshev),

P_N the rest-to-rest polynomial of `flexsym.planning.trajectory` (degree N, derivatives 1..p zero at both ends).
The added term vanishes with its derivatives 1..p at s = 0 and 1, so any coefficients keep eqs. (10)-(11) and the
exact nominal rest-to-rest property: the coefficients only shape the motion. Its derivatives are evaluated two
ways, each where it is accurate (`shape_derivatives`; both also in the C evaluator):

* near the ends (s < END or s > 1 - END), by Leibniz: (4 q)^j^(i) as a sum of exact powers s^a (1 - s)^b
  (`q_power_terms`) times W^(m-i) by Clenshaw. Relative accuracy where the term and its derivatives go to zero
  (a few eps up to s = END), so the sign of a tiny design velocity near rest is right;
* in between, with x = 2 s - 1 and 4 q = 1 - x^2, the term is the polynomial (1 - x^2)^(p+1) W(x): its
  Chebyshev coefficients and those of its derivatives are computed exactly (rational arithmetic on the binary
  values of c_k), rounded once (`shape_series`) and summed by Clenshaw. The optimal c_k reach 6e3 where
  (1 - x^2)^(p+1) is tiny, so the Leibniz terms cancel there (4e-10 of the scale lost mid-move), while the
  product's own coefficients stay within a few times its size (1e-15 of the scale).

Against a 50-digit reference: at most 1e-13 of each derivative's scale over [0, 1]. (A basis of P_{N+2k} - P_N
and powers of q spans the same polynomials, but its optimal coefficients reach 1e7 and cancel: 1e-5 of the 9th
derivative lost.)

The coefficients minimise, by linear least squares,

    sum_f sum_i |w_i(f) z_i(f)|^2 / (theta_f - theta_i)^2  +  REGULARISATION x mean(tau_d^2) / max(tau_d,0^2)

over a grid of frequency factors f (FACTORS, 0.88 to 1.12: the planning model with every omega scaled by f, as
`flexsym.bench.effects.frequency_factor` scales the arm), where z_i(f) = the amplitude left at T in closed-loop
mode i of the
scaled model (modal coordinates of A_cl(f), exact integral of the mode's response to u by Gauss-Legendre
quadrature) and w_i its weight in the tip deflection theta_t - theta_c. Both terms are quadratic in the
coefficients and independent of the angle, so the coefficients depend only on T, the model and the gains.
This is the polynomial analogue of a robust (ZVD/EI-like) shaper, designed for the loop the plan runs in,
not for the free arm.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from fractions import Fraction
from functools import cache, lru_cache

import numpy as np

from flexsym.errors import InputError
from flexsym.model.arm import Friction
from flexsym.model.lti import joint_pd_loop
from flexsym.model.modal import ModalModel
from flexsym.planning.plan import Plan, make_plan
from flexsym.planning.trajectory import RestToRest

FACTORS = (0.88, 0.92, 0.96, 1.0, 1.04, 1.08, 1.12)  #: frequency factors the residual is minimised over
TERMS = 20  #: K: Chebyshev coefficients of W (degree N + 2 K - 1 in all)
REGULARISATION = 1e-7  #: weight of the normalised torque energy against the normalised residual
END = 0.05  #: s: the Leibniz evaluation of the shape term below it and above 1 - END (module docstring)
_PANELS, _NODES = 64, 16  #: Gauss-Legendre quadrature of the modal integrals over [0, T]


@cache
def _rest_to_rest(degree: int) -> RestToRest:
    """One RestToRest per degree: its exact factors are computed once per process."""
    return RestToRest(degree)


def q_power_terms(j: int, m: int) -> list[tuple[float, int, int]]:
    """d^m/ds^m (4 q)^j = sum c s^a (1 - s)^b over the returned (c, a, b): Leibniz on 4^j s^j (1 - s)^j, each term
    with its exact powers of s and 1 - s (accurate near the ends, module docstring)."""
    out = []
    for i in range(max(0, m - j), min(m, j) + 1):
        c = (4.0**j * math.comb(m, i) * math.perm(j, i) * math.perm(j, m - i)) * (-1) ** (m - i)
        out.append((float(c), j - i, j - m + i))
    return out


def _chebyshev_to_monomial(c: Sequence[Fraction]) -> list[Fraction]:
    """Exact monomial coefficients of sum c_k T_k(x) (T_(k+1) = 2 x T_k - T_(k-1))."""
    out = [Fraction(0)] * len(c)
    prev, cur = [Fraction(1)], [Fraction(0), Fraction(1)]
    for k, ck in enumerate(c):
        Tk = prev if k == 0 else cur
        for i, v in enumerate(Tk):
            out[i] += ck * v
        if k >= 1:
            nxt = [Fraction(0)] + [2 * v for v in cur]
            for i, v in enumerate(prev):
                nxt[i] -= v
            prev, cur = cur, nxt
    return out


def _monomial_to_chebyshev(a: Sequence[Fraction]) -> list[Fraction]:
    """Exact Chebyshev coefficients of sum a_k x^k (Horner with x T_k = (T_(k-1) + T_(k+1)) / 2)."""
    r = [Fraction(0)]
    for ak in reversed(a):
        n = [Fraction(0)] * (len(r) + 1)
        for k, v in enumerate(r):
            if k == 0:
                n[1] += v
            else:
                n[k - 1] += v / 2
                n[k + 1] += v / 2
        n[0] += ak
        r = n
    return r


@lru_cache(maxsize=256)
def shape_series(smoothness: int, shape: tuple[float, ...], order: int) -> tuple[tuple[np.ndarray, ...], ...]:
    """The Chebyshev series (in x = 2 s - 1) of both evaluations of the module docstring, m = 0..order: W^(m)
    (derivatives in s), and d^m/ds^m [(1 - x^2)^(p+1) W(x)] computed exactly and rounded once."""
    W = [np.asarray(shape, dtype=float)]
    for _ in range(order):
        W.append(np.polynomial.chebyshev.chebder(W[-1]) * 2.0 if W[-1].size > 1 else np.zeros(1))
    term = _chebyshev_to_monomial([Fraction(c) for c in shape])
    for _ in range(smoothness + 1):  # times 1 - x^2
        term = [a - (term[k - 2] if k >= 2 else 0) for k, a in enumerate(term + [Fraction(0)] * 2)]
    middle = []
    for _ in range(order + 1):
        middle.append(np.array([float(c) for c in _monomial_to_chebyshev(term)]))
        term = [2 * k * a for k, a in enumerate(term)][1:] or [Fraction(0)]  # d/ds = 2 d/dx
    return tuple(W), tuple(middle)


def shape_derivatives(s: np.ndarray, smoothness: int, shape: tuple[float, ...], order: int) -> np.ndarray:
    """d^m/ds^m [(4 q)^(p+1) W(2 s - 1)], m = 0..order (module docstring), for s in [0, 1]."""
    s = np.asarray(s, dtype=float)
    x, j = 2.0 * s - 1.0, smoothness + 1
    W, middle = shape_series(smoothness, tuple(shape), order)
    cheb = np.polynomial.chebyshev.chebval
    Wv = [cheb(x, c) for c in W]
    Q = [sum((c * s**a * (1.0 - s) ** b for c, a, b in q_power_terms(j, i)), np.zeros_like(s))
         for i in range(order + 1)]
    ends = (s < END) | (s > 1.0 - END)
    leibniz = [sum(math.comb(m, i) * Q[i] * Wv[m - i] for i in range(m + 1)) for m in range(order + 1)]
    return np.array([np.where(ends, leibniz[m], cheb(x, middle[m])) for m in range(order + 1)])


@dataclass(frozen=True)
class RobustPlan(Plan):
    """A `Plan` whose normalised design output is Y of the module docstring (shape: the c_k of W)."""

    shape: tuple[float, ...] = ()

    def normalised(self, s: np.ndarray, order: int) -> np.ndarray:
        """Y^(m)(s), m = 0..order (s clamped to [0, 1])."""
        s = np.clip(np.atleast_1d(np.asarray(s, dtype=float)), 0.0, 1.0)
        Y = _rest_to_rest(self.degree).derivatives(s, order)
        if self.shape:
            Y += shape_derivatives(s, self.poly.smoothness, self.shape, order)
        return Y

    def derivatives(self, t: np.ndarray, order: int) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        s = t / self.T
        Y = self.normalised(s, order)
        Y *= ((self.theta_f - self.theta_i) / self.T ** np.arange(order + 1))[:, None]
        Y[0] += self.theta_i
        Y[1:, (s < 0) | (s > 1)] = 0.0
        return Y


def scaled_model(model: ModalModel, factor: float) -> ModalModel:
    """The model with every omega_i x factor (shapes and phi_i'(0) unchanged)."""
    return ModalModel(replace(model.modes, omega=model.modes.omega * factor))


def closed_loop(model: ModalModel, kp: float, kd: float, friction: Friction | None) -> np.ndarray:
    """A_cl = A - B (kp C_c + (kd + Fv) C_c A): the model under the joint PD with compensated friction (along the
    reference, the plant's viscous friction acts on the tracking error like more damping, kd + Fv), closed by
    python-control (`flexsym.model.lti.joint_pd_loop`)."""
    return joint_pd_loop(model, kp, kd + (friction.Fv if friction else 0.0)).A


def _quadrature(T: float) -> tuple[np.ndarray, np.ndarray]:
    x, w = np.polynomial.legendre.leggauss(_NODES)
    edges = np.linspace(0.0, T, _PANELS + 1)
    half = 0.5 * np.diff(edges)
    mid = 0.5 * (edges[1:] + edges[:-1])
    return (mid[:, None] + half[:, None] * x).ravel(), (half[:, None] * w).ravel()


def modal_maps(model: ModalModel, T: float, kp: float, kd: float, friction: Friction | None, factor: float,
               t: np.ndarray, wq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(E, r): for the model scaled by `factor` under the loop, w_i z_i(T) = E @ u(t) + r theta_f for a move from
    rest at 0 to rest at theta_f (z_i: amplitude left in closed-loop mode i, w_i its weight in theta_t - theta_c,
    one row per oscillatory mode; u = tau_d + kp theta_c,d + (kd + Fv) theta_c,d' at the quadrature nodes t)."""
    m = scaled_model(model, factor)
    lam, V = np.linalg.eig(closed_loop(m, kp, kd, friction))
    b = np.linalg.solve(V, m.B)
    Ct, _ = m.output("theta_t")
    Cc, _ = m.output("theta_c")
    w = (Ct - Cc) @ V
    keep = lam.imag > 0
    lam, b, w = lam[keep], b[keep], w[keep]
    E = (w * b)[:, None] * np.exp(lam[:, None] * (T - t)) * wq
    return E, w * b * kp / lam  # rest at theta: A x + B kp theta = 0, z = -b kp theta / lam


def _loop_input(plan: Plan, t: np.ndarray, kp: float, kd: float, friction: Friction | None) -> np.ndarray:
    p = plan.evaluate(t)
    return p.tau_d + kp * p.theta_c + (kd + (friction.Fv if friction else 0.0)) * p.dtheta_c


def robust_plan(model: ModalModel, T: float, theta_f: float, theta_i: float = 0.0, degree: int | None = None, *,
                kp: float, kd: float, friction: Friction | None, factors: tuple[float, ...] = FACTORS,
                terms: int = TERMS, regularisation: float = REGULARISATION) -> RobustPlan:
    """The robust plan for the move on the model under the joint PD (kp, kd) with friction compensation (module
    docstring). make_plan's checks apply; kp must be > 0 (the loop needs a rest position)."""
    base = make_plan(model, T, theta_f, theta_i, degree)
    if not (math.isfinite(kp) and kp > 0 and math.isfinite(kd) and kd >= 0):
        raise InputError(f"the robust plan needs kp > 0 and kd >= 0 (finite), got kp = {kp!r}, kd = {kd!r}")
    if not all(math.isfinite(f) and f > 0 for f in factors) or not factors:
        raise InputError(f"robust plan: frequency factors must be finite and > 0, got {factors!r}")
    unit = RobustPlan(model, base.T, 0.0, 1.0, base.degree)  # angle-free: everything below is linear in the angle
    cols = [RobustPlan(model, base.T, 0.0, 1.0, base.degree, tuple(e)) for e in np.eye(terms)]
    t, wq = _quadrature(base.T)
    u0 = _loop_input(unit, t, kp, kd, friction)
    U = np.array([_loop_input(c, t, kp, kd, friction) for c in cols]).T - u0[:, None]
    maps = [modal_maps(model, base.T, kp, kd, friction, f, t, wq) for f in factors]
    res0 = np.concatenate([E @ u0 + r for E, r in maps])
    R = np.vstack([E @ U for E, _ in maps])
    tau0 = unit.tau_d(t)
    tau = np.array([c.tau_d(t) for c in cols]).T - tau0[:, None]
    scale = np.sqrt(regularisation / np.sum(wq) * wq)[:, None] / np.max(np.abs(tau0))
    M = np.vstack([R.real, R.imag, scale * tau])
    rhs = -np.concatenate([res0.real, res0.imag, scale[:, 0] * tau0])
    c = np.linalg.lstsq(M, rhs, rcond=None)[0]
    return RobustPlan(model, base.T, base.theta_i, base.theta_f, base.degree, tuple(float(v) for v in c))
