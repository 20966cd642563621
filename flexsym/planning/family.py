"""Payload-scheduled plans: one rest-to-rest move planned for every tip payload of a range (issue 21).

The exact plan for a payload Mp needs the arm's modes (a root search, `compute_modes`); every coefficient of the
plan is then an analytic function of Mp on a range that crosses no pole (the modes stay simple, the mass stays
positive). A `PlanFamily` holds, as Chebyshev interpolants in x = (2 Mp - lo - hi)/(hi - lo) on [-1, 1], each
number the plan is made of:

* the modes (omega_i, phi_i'(0), the scaled shape coefficients, ...; every array of `Modes`), from which the
  plan's model, outputs and state space are built (eqs. 3, 5, 6);
* the design output of eqs. (7)-(9): K, gamma, c_i, d_i and the residues R_i;
* the eq. (11) torque operator c_k (tau_d = sum_k c_k y_d^(k)) and the eq. (10) state operator M
  (x = M [y_d, y_d', ...]): the plan's signals are linear in these, with the payload-free P^(k)(t/T).

`family.at(mp)` evaluates the interpolants (sum_j C_j T_j(x)) and returns an ordinary `Plan` whose operators are those
values: no mode computation. The signals being linear in the coefficients, an error e_k in c_k moves tau_d by at
most |theta_f - theta_i| sum_k e_k T^-k max|P^(k)|, and the same for each reference row (theta_c: C_c M,
theta_t: C_t M). That bound is estimated a posteriori: the interpolant of degree d on the Chebyshev-Lobatto
points is compared with the one of degree 2 d on the refined (nested) points over a fine grid of the range; the
degree is the smallest of DEGREES whose bound is within `tol` of the peak torque and of the move. It is checked
independently against exact plans at random payloads (`check_family`).

The payload's rotary inertia Jp is the arm's, or, with jp=(Jp_lo, Jp_hi), linear in Mp between the two (a
payload of one shape and varying mass): the family is a one-parameter family in Mp.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from fractions import Fraction
from functools import cache, cached_property

import numpy as np
from numpy.polynomial import chebyshev

from flexsym.errors import InputError, param_error
from flexsym.model.arm import Arm, Payload
from flexsym.model.modal import ModalModel
from flexsym.model.modes import compute_modes
from flexsym.planning.output import DesignOutput
from flexsym.planning.plan import Plan, make_plan
from flexsym.planning.trajectory import RestToRest

TOL = 1e-6
"""Default target of the bound: of the peak torque (tau_d) and of the move |theta_f - theta_i| (references)."""
DEGREES = (4, 8, 16, 32, 64)
"""Chebyshev degrees tried in turn (nested Lobatto points: each reuses the previous one's payloads)."""
MAX_DEGREE = 128
CHECK_PAYLOADS = 20
"""Random payloads at which `plan_family` compares the family with exact plans (the test uses 100)."""
_GRID = 1001  #: payloads of the fine grid on which the two interpolants are compared
_T_SAMPLES = 2001  #: times of a move at which `check_family` compares signals
BOUNDED = ("tau_d", "theta_c_ref", "theta_t_ref", "dtheta_c_ref")
"""The signals whose error is bounded: tau_d relative to the smallest peak torque over the range, the angles
relative to the move |theta_f - theta_i|, dtheta_c_ref relative to |theta_f - theta_i| / T."""


@dataclass(frozen=True)
class Layout:
    """Where each interpolated array sits in the flat coefficient vector."""

    modes: tuple[tuple[str, slice, tuple[int, ...]], ...]  #: the ndarray fields of the Modes (sub)class
    output: tuple[tuple[str, slice, tuple[int, ...]], ...]  #: DesignOutput fields (residues: re, im)
    tau: slice  #: eq. (11) operator c_k
    state: tuple[slice, tuple[int, int]]  #: eq. (10) operator M
    size: int


def _layout(plan: Plan) -> Layout:
    pos = 0

    def take(shape: tuple[int, ...]) -> slice:
        nonlocal pos
        sl = slice(pos, pos + int(np.prod(shape, dtype=int)))
        pos = sl.stop
        return sl

    modes = tuple((f.name, take(getattr(plan.model.modes, f.name).shape), getattr(plan.model.modes, f.name).shape)
                  for f in fields(plan.model.modes) if isinstance(getattr(plan.model.modes, f.name), np.ndarray))
    n = plan.model.n
    output = (("K", take(()), ()), ("gamma", take(()), ()), ("c", take((n,)), (n,)), ("d", take((n,)), (n,)),
              ("residues", take((2, n)), (2, n)))
    tau = take(plan.tau_coefficients.shape)
    M = plan._state_ops.shape
    return Layout(modes, output, tau, (take(M), M), pos)


def _flatten(plan: Plan, layout: Layout) -> np.ndarray:
    v = np.empty(layout.size)
    for name, sl, _ in layout.modes:
        v[sl] = np.ravel(getattr(plan.model.modes, name))
    o = plan.output
    parts = {"K": o.K, "gamma": o.gamma, "c": o.c, "d": o.d, "residues": np.stack([o.residues.real,
                                                                                     o.residues.imag])}
    for name, sl, _ in layout.output:
        v[sl] = np.ravel(parts[name])
    v[layout.tau] = plan.tau_coefficients
    v[layout.state[0]] = plan._state_ops.ravel()
    return v


@dataclass(frozen=True)
class FamilyCheck:
    """Largest error of the family against exact plans at `payloads`, relative as in BOUNDED."""

    payloads: tuple[float, ...]  #: kg
    errors: dict[str, float]  #: per signal of BOUNDED


@dataclass(frozen=True)
class PlanFamily:
    """A rest-to-rest move for every payload Mp in [lo, hi] (module docstring); `at(mp)` is its Plan."""

    arm: Arm  #: the arm with its nominal payload (replaced at each Mp)
    T: float  #: s
    theta_i: float  #: rad
    theta_f: float  #: rad
    degree: int  #: the rest-to-rest polynomial's (the same for every payload)
    payload: tuple[float, float]  #: Mp range, kg
    jp: tuple[float, float] | None  #: Jp at lo and hi (linear in Mp between), kg m^2; None = the arm's Jp
    chebyshev_degree: int  #: d of the interpolants (d + 1 Chebyshev-Lobatto payloads)
    coefficients: np.ndarray = field(repr=False)  #: (d + 1, layout.size) Chebyshev coefficients
    template: Plan = field(repr=False)  #: the exact plan at lo (its Modes type and shapes)
    layout: Layout = field(repr=False)
    bound: dict[str, float] = field(default_factory=dict)  #: estimated error bound per signal of BOUNDED
    peak_torque_range: tuple[float, float] = (math.nan, math.nan)  #: min, max of the peak |tau_d| over the nodes
    check: FamilyCheck | None = None  #: against exact plans at random payloads

    def payload_at(self, mp: float) -> Payload:
        """The payload of the family at mass mp (Jp as in the module docstring)."""
        return _payload(self.arm, self.payload, self.jp, mp)

    def x(self, mp: float) -> float:
        """The Chebyshev variable of payload mp; refuses one outside the range (param 'mp')."""
        lo, hi = self.payload
        if isinstance(mp, bool) or not (isinstance(mp, int | float | np.floating) and lo <= mp <= hi):
            raise param_error("mp", f"must be a payload mass in the family's range [{lo:g}, {hi:g}] kg, got {mp!r}")
        return (2.0 * mp - lo - hi) / (hi - lo)

    def values(self, mp: float) -> np.ndarray:
        """The interpolated coefficient vector at mp: sum_j C_j T_j(x), with T_j(x) by the three-term recurrence
        (stable on [-1, 1]) and one product for all columns; the generated C evaluates the same sum."""
        return chebyshev_basis(self.x(mp), self.chebyshev_degree) @ self.coefficients

    @cached_property
    def _constructors(self) -> tuple[dict, dict, tuple, tuple[int, int, int, int, int, tuple[int, int]]]:
        """What `at` needs besides the interpolated vector: the fields of the arm and of the Modes that no payload
        changes (building the dataclasses from them is cheaper than dataclasses.replace) and where each array sits."""
        arm = {f.name: getattr(self.arm, f.name) for f in fields(self.arm) if f.name != "payload"}
        L = self.layout
        m = self.template.model.modes
        arrays = tuple((name, sl.start, sl.stop, shape if len(shape) > 1 else None) for name, sl, shape in L.modes)
        modes = {f.name: getattr(m, f.name) for f in fields(m) if f.name not in {a[0] for a in arrays} | {"arm"}}
        o = {name: sl for name, sl, _ in L.output}
        n = self.template.model.n
        places = (o["K"].start, o["gamma"].start, o["c"].start, o["d"].start, o["residues"].start, L.tau.start,
                  L.tau.stop, L.state[0].start, L.state[0].stop, L.state[1], n)
        return arm, modes, arrays, places

    def at(self, mp: float, T: float | None = None, theta_f: float | None = None,
           theta_i: float | None = None) -> Plan:
        """The Plan at payload mp from the interpolants: no mode computation. By default the family's move; another
        (T, theta_f, theta_i) goes through make_plan's checks (the bound is the family's move's)."""
        v = self.values(mp)
        arm_fields, mode_fields, arrays, (k, g, c, d, r, t0, t1, s0, s1, shape, n) = self._constructors
        arm = Arm(payload=self.payload_at(mp), **arm_fields)
        interpolated = {name: v[a:b] if sh is None else v[a:b].reshape(sh) for name, a, b, sh in arrays}
        modes = type(self.template.model.modes)(arm=arm, **mode_fields, **interpolated)
        residues = v[r : r + n] + 1j * v[r + n : r + 2 * n]
        output = DesignOutput(float(v[k]), float(v[g]), v[c : c + n], v[d : d + n], residues)
        model = ModalModel(modes)
        if T is None and theta_f is None and theta_i is None:
            plan = Plan(model, self.T, self.theta_i, self.theta_f, self.degree)  # make_plan checked it in plan_family
        else:
            plan = make_plan(model, self.T if T is None else T, self.theta_f if theta_f is None else theta_f,
                             self.theta_i if theta_i is None else theta_i, self.degree)
        return _with_operators(plan, output, v[t0:t1], v[s0:s1].reshape(shape))

    @cached_property
    def mean(self) -> float:
        """The middle of the payload range, kg."""
        return 0.5 * (self.payload[0] + self.payload[1])

    def summary(self) -> dict:
        """The numbers of `flexsym plan --payload-range --json` (SI units)."""
        lo, hi = self.payload
        ends = {f"{k}": [float(f) for f in self.at(mp).model.modes.frequencies_hz] for k, mp in
                (("lo", lo), ("mean", self.mean), ("hi", hi))}
        return {
            "payload_range": [lo, hi], "jp_range": None if self.jp is None else list(self.jp),
            "chebyshev_degree": self.chebyshev_degree, "bound": dict(self.bound),
            "check": None if self.check is None else {"payloads": len(self.check.payloads),
                                                      "errors": self.check.errors},
            "peak_torque_range": list(self.peak_torque_range), "torque_max": self.arm.actuator.torque_max,
            "exceeds_torque_max": self.peak_torque_range[1] > self.arm.actuator.torque_max, "frequencies_hz": ends,
            "modes": self.template.model.n, "degree": self.degree, "T": self.T, "theta_i": self.theta_i,
            "theta_f": self.theta_f,
        }


def chebyshev_basis(x: float, degree: int) -> np.ndarray:
    """T_0(x) .. T_degree(x) by T_j+1 = 2 x T_j - T_j-1."""
    out = [1.0, x]
    for _ in range(degree - 1):
        out.append(2.0 * x * out[-1] - out[-2])
    return np.array(out[: degree + 1])


def _with_operators(plan: Plan, output: DesignOutput, tau: np.ndarray, state: np.ndarray) -> Plan:
    """The plan with its design output and operators set to the interpolated values. They are cached properties of
    Plan, which keep their value in the instance's __dict__ (functools.cached_property): setting them there first is
    how the plan evaluates the interpolants instead of deriving them from its model."""
    vars(plan).update(output=output, tau_coefficients=tau, _state_ops=state)
    return plan


def _payload(arm: Arm, payload: tuple[float, float], jp: tuple[float, float] | None, mp: float) -> Payload:
    if jp is None:
        return Payload(float(mp), arm.payload.Jp)
    lo, hi = payload
    return Payload(float(mp), jp[0] + (jp[1] - jp[0]) * (mp - lo) / (hi - lo))


def _exact(arm: Arm, payload: Payload, T: float, theta_f: float, theta_i: float, degree: int | None) -> Plan:
    model = ModalModel(compute_modes(replace(arm, payload=payload)))
    return make_plan(model, T, theta_f, theta_i, degree)


def operator_rows(plan: Plan) -> dict[str, np.ndarray]:
    """Each signal of BOUNDED as a row over [y_d, y_d', ...] (eqs. 10, 11): tau_d = c, theta_c = C_c M, theta_t = C_t M,
    dtheta_c = C_c' M, with the plan's own operators and output rows (as Plan.evaluate combines them)."""
    M = plan._state_ops
    c = plan.tau_coefficients
    Cc, _ = plan.model.output("theta_c")
    Ct, _ = plan.model.output("theta_t")
    return {"tau_d": np.pad(c, (0, M.shape[1] - c.size)), "theta_c_ref": Cc @ M, "theta_t_ref": Ct @ M,
            "dtheta_c_ref": plan.model.velocity(Cc) @ M}


def parse_payload_range(text: str, flag: str = "--payload-range") -> tuple[float, float]:
    """LO:HI (kg) of the command line as (lo, hi), 0 <= lo < hi; refusals name the flag."""
    parts = text.split(":")
    try:
        lo, hi = (float(v) for v in parts) if len(parts) == 2 else (math.nan, math.nan)
    except ValueError:
        lo = hi = math.nan
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo < hi):
        raise InputError(f"{flag} must be LO:HI, payload masses in kg with 0 <= LO < HI (e.g. 0:0.1), got {text!r}")
    return lo, hi


@cache
def _peaks(degree: int, order: int) -> np.ndarray:
    """max over [0, 1] of |P^(k)|, k = 0..order: the weights of `signal_bound`. The maximum on 4097 points, raised by
    1e-3 of itself to cover the continuous one (a smooth maximum between two points of spacing h is higher by
    O(h^2) relative, orders of magnitude less)."""
    return 1.001 * np.abs(RestToRest(degree).derivatives(np.linspace(0.0, 1.0, 4097), order)).max(axis=1)


def signal_bound(plan: Plan, row_error: np.ndarray) -> float:
    """Largest change of a signal over [0, T] that a change row_error of its operator row can make, by the triangle
    inequality: |e_0| max(|theta_i|, |theta_f|) + |theta_f - theta_i| sum_k>0 |e_k| T^-k max|P^(k)|."""
    k = np.arange(row_error.size)
    peaks = _peaks(plan.degree, row_error.size - 1)
    slew = abs(plan.theta_f - plan.theta_i)
    return float(abs(row_error[0]) * max(abs(plan.theta_i), abs(plan.theta_f))
                 + slew * np.sum(np.abs(row_error[1:]) * peaks[1:] * (1.0 / plan.T) ** k[1:]))


def _scales(family: PlanFamily) -> dict[str, float]:
    slew = abs(family.theta_f - family.theta_i)
    return {"tau_d": family.peak_torque_range[0], "theta_c_ref": slew, "theta_t_ref": slew,
            "dtheta_c_ref": slew / family.T}


def _estimate(coarse: PlanFamily, fine: PlanFamily) -> dict[str, float]:
    """max over a grid of the range of signal_bound(coarse row - fine row) / scale, per signal of BOUNDED: the
    error of the coarse interpolant, the fine one standing in for the exact plan (its own error is smaller by
    about the same factor again: the interpolants of analytic functions converge geometrically)."""
    lo, hi = coarse.payload
    worst = dict.fromkeys(BOUNDED, 0.0)
    for mp in np.linspace(lo, hi, _GRID):
        a, b = coarse.at(float(mp)), fine.at(float(mp))
        ra, rb = operator_rows(a), operator_rows(b)
        for name in BOUNDED:
            worst[name] = max(worst[name], signal_bound(a, ra[name] - rb[name]))
    scale = _scales(coarse)
    return {name: worst[name] / scale[name] for name in BOUNDED}


def check_family(family: PlanFamily, payloads: np.ndarray) -> FamilyCheck:
    """The family against exact plans (compute_modes at each payload) on 2001 times of its move, per signal of
    BOUNDED, relative to the scales of the bound."""
    t = np.linspace(0.0, family.T, _T_SAMPLES)
    scale = _scales(family)
    worst = dict.fromkeys(BOUNDED, 0.0)
    for mp in payloads:
        exact = _exact(family.arm, family.payload_at(float(mp)), family.T, family.theta_f, family.theta_i,
                       family.degree)
        got = family.at(float(mp))
        e, g = exact.evaluate(t), got.evaluate(t)
        for name, a, b in (("tau_d", e.tau_d, g.tau_d), ("theta_c_ref", e.theta_c, g.theta_c),
                           ("theta_t_ref", e.theta_t, g.theta_t), ("dtheta_c_ref", e.dtheta_c, g.dtheta_c)):
            worst[name] = max(worst[name], float(np.max(np.abs(a - b))) / scale[name])
    return FamilyCheck(tuple(float(m) for m in payloads), worst)


def _check_inputs(arm: Arm, payload: tuple[float, float], jp: tuple[float, float] | None, tol: float,
                  theta_f: float, theta_i: float, chebyshev_degree: int | None, check: int) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in payload)
    except (TypeError, ValueError):
        raise param_error("payload", f"must be a pair (lo, hi) of masses in kg, got {payload!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo < hi):
        raise param_error("payload", f"must be masses 0 <= lo < hi (kg, finite), got ({lo!r}, {hi!r})")
    if jp is not None and not (len(jp) == 2 and all(isinstance(v, int | float) and math.isfinite(v) and v >= 0
                                                    for v in jp)):
        raise param_error("jp", f"must be None or a pair of inertias >= 0 kg m^2 (at lo and hi), got {jp!r}")
    if not (math.isfinite(tol) and 0 < tol < 1):
        raise param_error("tol", f"must be a relative error in (0, 1), got {tol!r}")
    if chebyshev_degree is not None and (isinstance(chebyshev_degree, bool) or not isinstance(chebyshev_degree, int)
                                         or not 1 <= chebyshev_degree <= MAX_DEGREE):
        raise param_error("chebyshev_degree", f"must be None or an integer from 1 to {MAX_DEGREE}, got "
                                              f"{chebyshev_degree!r}")
    if isinstance(check, bool) or not isinstance(check, int) or check < 0:
        raise param_error("check", f"must be a number of payloads >= 0, got {check!r}")
    if arm.modes.frequencies_hz is not None:
        raise InputError("modes.frequencies_hz: the arm's identified frequencies hold for its one payload; a payload "
                         "family needs the beam model's modes (leave them out of the arm file)", param="arm")
    if math.isfinite(theta_f) and math.isfinite(theta_i) and theta_f == theta_i:
        raise param_error("theta_f", "must differ from theta_i: a plan family schedules a move, and this one is none")
    return lo, hi


def plan_family(arm: Arm, theta_f: float, T: float, payload: tuple[float, float], *, theta_i: float = 0.0,
                degree: int | None = None, jp: tuple[float, float] | None = None,
                chebyshev_degree: int | None = None, tol: float = TOL, check: int = CHECK_PAYLOADS,
                seed: int = 0) -> PlanFamily:
    """The PlanFamily of a move theta_i -> theta_f (rad) in T (s) over payloads Mp in `payload` = (lo, hi) kg.

    chebyshev_degree None: the smallest of DEGREES whose estimated bound meets `tol` (of the peak torque and of the
    move, module docstring); given: that degree, whatever its bound (reported in `.bound`). check: the number of
    random payloads (generator `seed`) at which the family is compared with exact plans (`.check`).
    Refusals name the parameter (InputError.param); the move's are make_plan's.
    """
    lo, hi = _check_inputs(arm, payload, jp, tol, theta_f, theta_i, chebyshev_degree, check)
    jp = None if jp is None else (float(jp[0]), float(jp[1]))
    template = _exact(arm, _payload(arm, (lo, hi), jp, lo), T, theta_f, theta_i, degree)  # make_plan's refusals
    layout = _layout(template)
    nodes: dict[Fraction, tuple[float, np.ndarray, float]] = {}  # j/d -> x_j, coefficient vector, peak torque

    def node(j: int, d: int) -> tuple[float, np.ndarray, float]:
        """The exact plan at the Lobatto point x = cos(pi j/d), remembered by j/d: the points of degree d are
        among those of 2 d."""
        key = Fraction(j, d)
        if key not in nodes:
            x = math.cos(math.pi * key.numerator / key.denominator)
            exact = _exact(arm, _payload(arm, (lo, hi), jp, lo + 0.5 * (x + 1.0) * (hi - lo)), T, theta_f, theta_i,
                           template.degree)
            nodes[key] = (x, _flatten(exact, layout), exact.peak_torque)
        return nodes[key]

    def family(d: int) -> PlanFamily:
        x, F, peaks = zip(*(node(j, d) for j in range(d + 1)), strict=True)
        return PlanFamily(arm, template.T, template.theta_i, template.theta_f, template.degree, (lo, hi), jp, d,
                          chebyshev.chebfit(np.array(x), np.array(F), d), template, layout,
                          peak_torque_range=(min(peaks), max(peaks)))

    for d in (chebyshev_degree,) if chebyshev_degree is not None else DEGREES:
        fine = family(2 * d)
        result = family(d)
        result = replace(result, peak_torque_range=fine.peak_torque_range, bound=_estimate(result, fine))
        if chebyshev_degree is not None or max(result.bound.values()) <= tol:
            break
    else:
        raise InputError(f"payload: the range [{lo:g}, {hi:g}] kg needs a Chebyshev degree above {DEGREES[-1]} for "
                         f"tol = {tol:g} (bound {max(result.bound.values()):.2g} at {DEGREES[-1]}); narrow the range",
                         param="payload")
    if check:
        result = replace(result, check=check_family(result, np.random.default_rng(seed).uniform(lo, hi, check)))
    return result
