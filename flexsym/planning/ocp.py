"""Optimal-control problems on the modal model: the bang-coast-bang planner and the check of the polynomial method.

Both problems use the model of eqs. (3), (5) as it is (`ModalModel`); nothing is re-derived.

Minimum peak torque (the variant the paper's conclusion announces). The torque is piecewise constant on the
control grid t_k = k dt, dt = T/N, and the model is discretised exactly (zero-order hold, `ModalModel.zoh`):
x_{k+1} = Ad x_k + Bd u_k. A rest state stays put (Ad x_0 = x_0), so rest-to-rest theta_i -> theta_f is the
2n+2 equations of the condensed form

    G u = b,   G = [Ad^(N-1) Bd, ..., Ad Bd, Bd],   b = x_f - x_0 = (theta_f - theta_i, 0, ..., 0).

min max_k |u_k| subject to G u = b is an LP. The torque is a linear family u = E z (`torque_shape`: every
sample free, or constant bangs joined by polynomial interpolating phases), and the LP is solved homogenised:
with u = u_ref E z / t (u_ref the rigid-body bound, so that z and t are of order one),

    max t   subject to   (G u_ref) E z = t b,   |z_j| <= 1 (levels),   |E_k z| <= 1 (phase samples),
                         [ |(D E z)_k| <= (r dt / u_ref) t ],

and the peak is u_ref / t. The 2n+2 dense equality rows are the only coupling; the bounds are a box on each
variable (or a row per phase sample, over the few phase coefficients), never the epigraph rows -s <= u_k <= s that
tie every sample to the peak variable. A simplex basis then holds little more than those 2n+2 rows: HiGHS (shipped
with casadi, called through casadi's `conic` interface with the sparse matrix as it is) solves 8800 steps in
hundredths of a second, where the epigraph form takes seconds, and the vertex it returns has exact equalities and
a clean bang-bang. Opti is not used: its symbolic layer takes longer than the solve itself, for matrices that are
numbers anyway. The torque-rate limit |u_{k+1} - u_k| <= r dt (D the difference operator, zero torque before and
after the move) keeps it an LP. Rows of G are scaled by their largest entry so that HiGHS's small_matrix_value
(1e-9) drops nothing that matters; the variables are scaled by u_ref.

Minimum norm. min int_0^T (y^(k))^2 dt on the design output y of eq. (7) with y(0) = theta_i, y(T) = theta_f
and y^(1..k-1) zero at both ends has the rest-to-rest polynomial of degree 2k - 1 as its exact solution; with
k >= 2 n_e + 2 the ends are rest states of the arm (eq. 10). Discretised with y^(k) piecewise constant on N
steps (y an exact integrator chain of length k) it is an equality-constrained least-norm problem with k
constraints, solved in closed form (the minimum-norm solution of the k x N system by SVD; no iterative QP
tolerance enters the comparison). The torque follows from the discrete y through the model's operator of
eq. (11), and its distance to `Plan.tau_d` is the check of the OCP against the polynomial method.

Robust variant. Run in the joint PD loop, a profile leaves the plant ringing when the frequencies are off. The loop
is modelled as the controller runs it (`SampledLoop`: PD held over each tick, velocity from filtered encoder
differences), since a profile that cancels the ringing exactly is sensitive enough for the continuous-time PD's
difference to matter (10 mrad against 1e-8 at 180 deg in 0.8 s, f x 0.9). For each model of a grid of frequency
factors, the tip deflection each loop mode leaves after T (`residual_rows`, linear in u) is bounded by inequality
rows rather than zeroed: equalities at neighbouring factors are nearly dependent and cost tens of N m.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from functools import cached_property
from typing import Protocol

import casadi as ca
import numpy as np
import scipy.sparse as sp

from flexsym.errors import InputError, SolverError
from flexsym.model.modal import ModalModel
from flexsym.planning.output import design_output
from flexsym.planning.plan import Plan, PlanSamples, make_plan

# Dual simplex: on this formulation it is faster than interior point, by far with a rate limit (interior point
# suits the epigraph and multiple-shooting forms, where simplex stalls). A vertex also means exact equalities and a
# clean bang-bang, without crossover.
HIGHS_OPTIONS = {"solver": "simplex", "output_flag": False}


class InfeasibleError(InputError):
    """The requested limits admit no rest-to-rest torque; .status is the solver's own word."""

    def __init__(self, message: str, status: str) -> None:
        super().__init__(message)
        self.status = status


def rigid_bound(J: float, T: float, theta_i: float, theta_f: float) -> float:
    """Smallest peak torque of any rest-to-rest move of the rigid body J in time T: 4 J |dtheta| / T^2, N m."""
    return 4.0 * J * abs(theta_f - theta_i) / T**2


def grid(T: float, rate_hz: float) -> tuple[int, float]:
    """(N, dt): N = round(T rate) steps of dt = T/N, so that the grid ends exactly at T."""
    if not math.isfinite(rate_hz) or rate_hz <= 0:
        raise InputError(f"rate_hz must be a finite rate > 0 Hz, got {rate_hz!r}")
    if not math.isfinite(T) or T <= 0:
        raise InputError(f"T must be a finite duration > 0 s, got {T!r}")
    N = max(1, round(T * rate_hz))
    return N, T / N


def condensed(Ad: np.ndarray, Bd: np.ndarray, N: int) -> np.ndarray:
    """G = [Ad^(N-1) Bd, ..., Bd]: x_N = Ad^N x_0 + G u (columns in time order)."""
    G = np.empty((Bd.size, N))
    g = Bd.copy()
    for j in range(N - 1, -1, -1):
        G[:, j] = g
        g = Ad @ g
    return G


def simulate(Ad: np.ndarray, Bd: np.ndarray, x0: np.ndarray, u: np.ndarray) -> np.ndarray:
    """States x_0..x_N of the exact discretisation driven by the samples u, shape (N+1, 2n+2)."""
    x = np.empty((u.size + 1, x0.size))
    x[0] = x0
    for k, uk in enumerate(u):
        x[k + 1] = Ad @ x[k] + Bd * uk
    return x


def rest_state(model: ModalModel, theta: float) -> np.ndarray:
    x = np.zeros(2 * model.n + 2)
    x[0] = theta
    return x


def final_state_error(x: np.ndarray, x_f: np.ndarray) -> float:
    """max_i |x_i(T) - x_f,i| / max_t |x_i(t) - x_f,i|: each coordinate against its own excursion in the move.

    Angles, modal deflections and their rates have different units and sizes (in the paper's move theta travels
    pi, the third modal coordinate 1e-5); measured against its own travel, 1e-8 means the same for each.
    """
    dev = np.abs(x - x_f)
    scale = dev.max(axis=0)
    return float(np.max(dev[-1] / np.where(scale > 0, scale, 1.0)))


@dataclass(frozen=True)
class TorqueProfile:
    """A piecewise-constant torque on the control grid and the nominal motion it gives in the model.

    It answers like a `Plan` (.T, .theta_i, .theta_f, .model, .tau_d(t), .evaluate(t), .peak_torque), so a
    law or a figure built for plans takes it as it is. Between grid points the state is propagated exactly.
    """

    model: ModalModel
    T: float  #: s
    theta_i: float  #: rad
    theta_f: float  #: rad
    torque: np.ndarray  #: u_k on [k dt, (k+1) dt), k = 0..N-1, N m

    @property
    def dt(self) -> float:
        return self.T / self.torque.size

    @property
    def t(self) -> np.ndarray:
        """Grid times t_k = k dt, k = 0..N (s); the torque sample k acts from t_k on."""
        return np.arange(self.torque.size + 1) * self.dt

    @cached_property
    def states(self) -> np.ndarray:
        """x(t_k) on the grid, shape (N+1, 2n+2)."""
        Ad, Bd = self.model.zoh(self.dt)
        return simulate(Ad, Bd, rest_state(self.model, self.theta_i), self.torque)

    @property
    def theta_c(self) -> np.ndarray:
        """theta_c,d(t_k) of eq. (12): the joint reference for a PD loop, rad."""
        return self.states @ self._rows[1]

    @property
    def dtheta_c(self) -> np.ndarray:
        """d theta_c,d / dt at t_k, rad/s."""
        return self.states @ self._rows[2]

    def _step(self, t: np.ndarray) -> np.ndarray:
        # a time within 1e-9 step of a grid point is that grid point: k / rate_hz computed by a loop lands a few
        # ulps on either side, and must get sample k, not k - 1
        return np.clip(np.floor(t / self.dt + 1e-9).astype(int), 0, self.torque.size - 1)

    def tau_d(self, t: np.ndarray) -> np.ndarray:
        """Torque at times t, N m; zero outside [0, T)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        return np.where((t >= 0) & (t < self.T), self.torque[self._step(t)], 0.0)

    @cached_property
    def _partial_steps(self) -> dict[float, tuple[np.ndarray, np.ndarray]]:
        return {}  # ZOH matrices per offset in the step, filled as asked (a 4 kHz loop on 1 kHz needs three)

    def state(self, t: np.ndarray) -> np.ndarray:
        """x(t), shape (len(t), 2n+2): exact ZOH propagation from the last grid point; rest outside [0, T]."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        k = self._step(t)
        frac = np.round(np.clip(t / self.dt - k, 0.0, 1.0), 12)
        frac[frac < 1e-9] = 0.0
        x = self.states[k]
        for f in np.unique(frac[frac > 0]):
            if f not in self._partial_steps:
                self._partial_steps[f] = self.model.zoh(f * self.dt)
            Ad, Bd = self._partial_steps[f]
            sel = frac == f
            x[sel] = x[sel] @ Ad.T + np.outer(self.torque[k[sel]], Bd)
        x[t < 0] = rest_state(self.model, self.theta_i)
        x[t > self.T] = rest_state(self.model, self.theta_f)
        return x

    @cached_property
    def _rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Rows over the state of y (eq. 7), theta_c, its rate and theta_t, built once for per-tick calls."""
        Cc, _ = self.model.output("theta_c")
        Ct, _ = self.model.output("theta_t")
        return design_output(self.model).h, Cc, self.model.velocity(Cc), Ct

    def evaluate(self, t: np.ndarray) -> PlanSamples:
        """The motion at times t, as `Plan.evaluate` gives it (y_d is the design output of eq. 7 along it)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        x = self.state(t)
        h, Cc, dCc, Ct = self._rows
        return PlanSamples(t, x @ h, self.tau_d(t), x, x @ Cc, x @ dCc, x @ Ct)

    @property
    def peak_torque(self) -> float:
        return float(np.max(np.abs(self.torque)))


@dataclass(frozen=True)
class PeakTorqueResult:
    """Solution of the minimum-peak-torque LP."""

    profile: TorqueProfile
    peak: float  #: max |u_k|, N m
    rigid_bound: float  #: 4 J |dtheta| / T^2, N m
    status: str  #: HiGHS's return status
    solve_s: float  #: wall time inside the solver (casadi's t_wall_total), s
    wall_s: float  #: wall time of the whole call: matrices, LP, nominal motion, s
    final_state_error: float  #: see `final_state_error`, in the ZOH model at the OCP rate
    rate_limit: float | None  #: N m/s
    smooth: float  #: duration of each interpolating phase, s
    coast: float  #: duration of the zero-torque phase at mid-move, s
    phase_degree: int  #: polynomial degree of the interpolating phases (unused when smooth = 0)

    @property
    def t(self) -> np.ndarray:
        return self.profile.t

    @property
    def torque(self) -> np.ndarray:
        return self.profile.torque


@dataclass(frozen=True)
class TorqueShape:
    """The torque family of the LP on the grid: u = E z, with the box |z_j| <= 1 on the `boxed` z and rows
    |u_k| <= 1 for the `checked` samples (those a box on z does not bound)."""

    E: sp.csr_matrix  #: (N, n_z)
    boxed: np.ndarray  #: bool (n_z,)
    checked: np.ndarray  #: bool (N,)


def _phases(T: float, smooth: float, coast: float) -> list[tuple[float, float, int | None, int | None]]:
    """(start s, end s, level before, level after) of each interpolating phase; level 0/1: the bangs, None: zero."""
    w, c, m = smooth, coast, T / 2
    if c > 0:
        return [(0.0, w, None, 0), (m - c / 2 - w / 2, m - c / 2, 0, None), (m + c / 2, m + c / 2 + w / 2, None, 1),
                (T - w, T, 1, None)]
    return [(0.0, w, None, 0), (m - w / 2, m + w / 2, 0, 1), (T - w, T, 1, None)]


def torque_shape(N: int, dt: float, smooth: float, coast: float, degree: int) -> TorqueShape:
    """The torque family, sampled at step midpoints (so that it is symmetric in time).

    smooth = 0: every sample free (zero in a coast): the LP's floor, a bang-bang with a few isolated correction
    samples where the vertex needs them. smooth > 0: bang-coast-bang: one constant level per bang, zero in the
    coast, and in each interpolating phase (start, mid-move, end; half of it on each side of a coast) a polynomial
    of `degree` in Bernstein form. Its two end coefficients on each side are the adjacent level, so value and slope
    join it (torque C1, zero with zero slope at 0 and T); the degree - 3 inner ones are free for the LP to shape.
    """
    T, tm = N * dt, (np.arange(N) + 0.5) * dt
    coasting = np.abs(tm - T / 2) < coast / 2
    if smooth == 0:
        free = np.nonzero(~coasting)[0]
        E = sp.csr_matrix((np.ones(free.size), (free, np.arange(free.size))), shape=(N, free.size))
        return TorqueShape(E, np.ones(free.size, dtype=bool), np.zeros(N, dtype=bool))
    phases = _phases(T, smooth, coast)
    inner = degree - 3
    E = np.zeros((N, 2 + inner * len(phases)))
    E[:, 0] = tm < T / 2
    E[:, 1] = tm >= T / 2
    E[coasting] = 0.0
    checked = np.zeros(N, dtype=bool)
    for p, (a, b, before, after) in enumerate(phases):
        ks = (tm >= a) & (tm < b)
        s = (tm[ks] - a) / (b - a)
        B = np.array([math.comb(degree, i) * s**i * (1 - s) ** (degree - i) for i in range(degree + 1)])
        E[ks] = 0.0
        if before is not None:
            E[ks, before] = B[0] + B[1]
        if after is not None:
            E[ks, after] = B[-2] + B[-1]
        E[ks, 2 + p * inner: 2 + (p + 1) * inner] = B[2:-2].T
        checked |= ks
    boxed = np.arange(E.shape[1]) < 2
    return TorqueShape(sp.csr_matrix(E), boxed, checked)


def _check_limits(T: float, dt: float, rate_limit: float | None, smooth: float, coast: float, phase_degree: int,
                  torque_max: float | None) -> None:
    for name, v in (("rate_limit", rate_limit), ("torque_max", torque_max)):
        if v is not None and (not math.isfinite(v) or v <= 0):
            raise InputError(f"{name} must be a finite number > 0 (or None for no limit), got {v!r}")
    for name, v in (("smooth", smooth), ("coast", coast)):
        if not math.isfinite(v) or v < 0:
            raise InputError(f"{name} must be a finite duration >= 0 s, got {v!r}")
    if 0 < smooth < 4 * dt:
        raise InputError(f"smooth: interpolating phases of {smooth:g} s are shorter than 4 steps of {dt:g} s")
    if T / 2 - 1.5 * smooth - coast / 2 < 2 * dt:
        raise InputError(f"smooth/coast: three phases of {smooth:g} s and a coast of {coast:g} s leave no bang "
                         f"phase in T = {T:g} s (need 3 smooth + coast < T)")
    if isinstance(phase_degree, bool) or not isinstance(phase_degree, int | np.integer) or phase_degree < 3:
        raise InputError(f"phase_degree must be an integer >= 3, got {phase_degree!r}")


def _solve_lp(A_eq: np.ndarray, b_eq: np.ndarray, shape: TorqueShape, rate_rows: sp.csr_matrix | None,
              rate_bound: float, t_min: float, bounded: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
              ) -> tuple[np.ndarray | None, float, str, float]:
    """max t s.t. A_eq z = t b_eq, box and rows of `shape`, |rate_rows z| <= rate_bound t, t >= t_min, and for
    bounded = (R, r, w): |R z - t r| <= t w row by row.

    Returns (z, t, status, solver wall time); z is None when HiGHS reports no optimum.
    """
    nz = shape.E.shape[1]
    blocks = [[sp.csr_matrix(A_eq), sp.csr_matrix(-b_eq[:, None])]]
    lba, uba = [np.zeros(b_eq.size)], [np.zeros(b_eq.size)]
    if shape.checked.any():
        Ec = shape.E[shape.checked]
        blocks.append([Ec, None])
        lba.append(-np.ones(Ec.shape[0]))
        uba.append(np.ones(Ec.shape[0]))
    if rate_rows is not None:
        m = rate_rows.shape[0]
        for sign, lo, hi in ((-1.0, -np.inf, 0.0), (1.0, 0.0, np.inf)):  # R z -+ c t <= 0 resp. >= 0
            blocks.append([rate_rows, sp.csr_matrix(np.full((m, 1), sign * rate_bound))])
            lba.append(np.full(m, lo))
            uba.append(np.full(m, hi))
    if bounded is not None:
        R, r, w = bounded
        for sign, lo, hi in ((1.0, -np.inf, 0.0), (-1.0, 0.0, np.inf)):  # R z - (r + w) t <= 0, R z - (r - w) t >= 0
            blocks.append([sp.csr_matrix(R), sp.csr_matrix(-(r + sign * w)[:, None])])
            lba.append(np.full(r.size, lo))
            uba.append(np.full(r.size, hi))
    A = ca.DM(sp.csc_matrix(sp.bmat(blocks)))
    box = np.where(shape.boxed, 1.0, np.inf)
    solver = ca.conic("peak_torque", "highs", {"a": A.sparsity()},
                      {"highs": HIGHS_OPTIONS, "error_on_fail": False, "record_time": True})
    res = solver(g=np.r_[np.zeros(nz), -1.0], a=A, lba=np.concatenate(lba), uba=np.concatenate(uba),
                 lbx=np.r_[-box, t_min], ubx=np.r_[box, np.inf])
    stats = solver.stats()
    status, wall = str(stats["return_status"]), float(stats["t_wall_total"])
    if not stats["success"]:
        return None, 0.0, status, wall
    x = np.asarray(res["x"]).ravel()
    return x[:nz], float(x[nz]), status, wall


class SampledLoop(Protocol):
    """The loop a robust profile runs in, as the bench runs its controller at the grid rate: the bench says what
    it is (`flexsym.bench.kernel.BenchLoop`, built from the kernel's own tick and controller), since planning knows
    no bench. `matrices(model, dt, factor)` is (Ad, Bd) of the sampled loop driven by the profile u, state
    [x_nom; x; v_(k-1); theta_(k-1)]: x_nom the nominal model's motion under u (it gives the references), x the
    plant's, the model with every omega x factor, v the controller's velocity estimate."""

    def matrices(self, model: ModalModel, dt: float, factor: float) -> tuple[np.ndarray, np.ndarray]: ...


def sampled_loop(model: ModalModel, dt: float, loop: SampledLoop, factor: float) -> tuple[np.ndarray, np.ndarray]:
    """(Ad, Bd) of the loop on the model with its frequencies x factor (`SampledLoop.matrices`)."""
    return loop.matrices(model, dt, factor)


def residual_rows(model: ModalModel, N: int, dt: float, loop: SampledLoop, factor: float,
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(R, r), complex: R u - r (theta_f - theta_i) is, for each oscillatory mode j of the free sampled loop after
    the move (x_nom at rest, u = 0), the amplitude 2 |c V_j| |W_j e_N| of the tip deflection theta_t - theta_c that
    it leaves ringing, in phase and magnitude: e_N = the loop's state at T minus its rest (x at theta_f, v = 0,
    theta_(k-1) = theta_f), V, W = V^-1 its eigenvectors, c the tip-deflection row. Zero for every j means the loop
    on the model with frequencies x factor ends at rest up to its non-oscillatory poles (the velocity filter's and
    the one-tick delay's, gone in a few ticks)."""
    m = 2 * model.n + 2
    Ad, Bd = sampled_loop(model, dt, loop, factor)
    G = condensed(Ad, Bd, N)[m:]
    lam, V = np.linalg.eig(Ad[m:, m:])
    keep = lam.imag > 0
    W = np.linalg.inv(V)[keep]
    plant = ModalModel(replace(model.modes, omega=model.modes.omega * factor))
    Ct, _ = plant.output("theta_t")
    Cc, _ = plant.output("theta_c")
    c = 2 * (np.r_[Ct - Cc, 0.0, 0.0] @ V[:, keep])
    rest = np.zeros(m + 2)
    rest[0] = rest[m + 1] = 1.0
    return c[:, None] * (W @ G), c * (W @ rest)


def _residual_bounds(model: ModalModel, N: int, dt: float, E: sp.csr_matrix, u_ref: float, loop: SampledLoop,
                     factors: tuple[float, ...], bound: float, dtheta: float,
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The `bounded` rows of `_solve_lp` for the robust variant (`min_peak_torque`), each scaled by its largest."""
    if not factors or not all(math.isfinite(f) and f > 0 for f in factors):
        raise InputError(f"factors: the robust variant needs frequency factors, finite and > 0, got {factors!r}")
    if not (math.isfinite(bound) and bound >= 0):
        raise InputError(f"residual_bound must be a finite number >= 0 (rad per rad of move), got {bound!r}")
    rows, rhs = [], []
    for f in factors:
        R, r = residual_rows(model, N, dt, loop, f)
        rows += [R.real, R.imag]
        rhs += [r.real, r.imag]
    RE = np.asarray((E.T @ (np.vstack(rows) * u_ref).T).T)
    scale = np.abs(RE).max(axis=1)
    return RE / scale[:, None], np.concatenate(rhs) * dtheta / scale, bound * abs(dtheta) / scale


def _rest_problem(model: ModalModel, T: float, theta_f: float, theta_i: float, rate_hz: float, smooth: float,
                  coast: float, phase_degree: int, rate_limit: float | None = None, torque_max: float | None = None,
                  ) -> tuple[int, float, TorqueShape, float, np.ndarray, np.ndarray]:
    """The move checked and its rest rows over the torque shape's parameters z (torque u_ref E z):
    (N, dt, shape, u_ref, A_eq, b_eq), A_eq z = b_eq the model at rest at theta_f after N steps from rest at
    theta_i, each row scaled by its largest entry."""
    make_plan(model, T, theta_f, theta_i)  # the same validation of the move as the polynomial planner
    if theta_f == theta_i:
        raise InputError("theta_f: a rest-to-rest move needs theta_f != theta_i (zero torque otherwise)")
    N, dt = grid(T, rate_hz)
    _check_limits(T, dt, rate_limit, smooth, coast, phase_degree, torque_max)
    u_ref = rigid_bound(model.J, T, theta_i, theta_f)
    shape = torque_shape(N, dt, smooth, coast, phase_degree)
    GE = np.asarray((shape.E.T @ (condensed(*model.zoh(dt), N) * u_ref).T).T)
    scale = np.abs(GE).max(axis=1)
    return N, dt, shape, u_ref, GE / scale[:, None], (rest_state(model, theta_f) - rest_state(model, theta_i)) / scale


def min_peak_torque(model: ModalModel, T: float, theta_f: float, theta_i: float = 0.0, *, rate_hz: float = 1000.0,
                    rate_limit: float | None = None, smooth: float = 0.0, coast: float = 0.0, phase_degree: int = 9,
                    torque_max: float | None = None, loop: SampledLoop | None = None,
                    factors: tuple[float, ...] = (), residual_bound: float = 0.0) -> PeakTorqueResult:
    """Rest-to-rest theta_i -> theta_f in T with the smallest peak torque (the LP of the module docstring).

    rate_hz: control grid (dt = T / round(T rate_hz)); rate_limit: |dtau/dt| bound, N m/s (torque zero before
    and after the move); smooth: duration of each interpolating phase at the start, mid-move and end, s (0: every
    sample free, the bang-bang floor); coast: zero-torque phase at mid-move, s; phase_degree: polynomial degree of
    the interpolating phases (`torque_shape`); torque_max: actuator limit, N m; loop: the sampled PD loop the
    profile will run in (the robust variant): for each of `factors` the tip deflection the loop leaves ringing on
    the model with every omega x factor is bounded, |Re|, |Im| of each mode's `residual_rows` amplitude <=
    residual_bound |theta_f - theta_i| (rad per rad of move; two inequality rows per mode and factor, homogeneous
    in t like the rest). Raises InfeasibleError (with HiGHS's status) when no torque meets the limits.
    """
    start = time.perf_counter()
    N, dt, shape, u_ref, A_eq, b_eq = _rest_problem(model, T, theta_f, theta_i, rate_hz, smooth, coast, phase_degree,
                                                    rate_limit, torque_max)
    E = shape.E
    bounded = None if loop is None else _residual_bounds(model, N, dt, E, u_ref, loop, factors, residual_bound,
                                                         theta_f - theta_i)
    if E.shape[1] < b_eq.size:
        raise InputError(f"{'rate_hz/smooth/phase_degree' if smooth else 'rate_hz'}: {E.shape[1]} free torque "
                         f"parameters cannot bring the {b_eq.size} states of the model to rest")
    caps = [] if torque_max is None else [torque_max]
    rate_rows = None
    if rate_limit is not None:
        D = sp.diags([np.ones(N), -np.ones(N)], [0, -1], shape=(N + 1, N))  # u_k - u_(k-1), zero outside
        rate_rows = sp.csr_matrix(D @ E)
        rate_rows = rate_rows[np.diff(rate_rows.indptr) > 0]  # inside a bang the difference is zero by shape
        # a rate-limited torque starting and ending at zero cannot exceed r dt ceil(N/2): this cap cuts off no
        # solution but turns "only t = 0 fits" (the homogenised LP's way to say infeasible) into HiGHS's status
        caps.append(rate_limit * dt * ((N + 1) // 2))
    z, t_opt, status, solve_s = _solve_lp(A_eq, b_eq, shape, rate_rows, 0.0 if rate_limit is None else
                                          rate_limit * dt / u_ref, u_ref / min(caps) if caps else 0.0, bounded)
    move = f"{math.degrees(theta_f - theta_i):g} deg in {T:g} s"
    if z is None:
        if "nfeasible" in status:  # only the caps can make it so: t = 0, z = 0 is feasible without them
            names = [n for n, v in (("rate_limit", rate_limit), ("torque_max", torque_max)) if v is not None]
            limits = [f"{w} <= {v:g} {unit}" for w, v, unit in (("|dtau/dt|", rate_limit, "N m/s"),
                                                                ("|tau|", torque_max, "N m")) if v is not None]
            raise InfeasibleError(f"{'/'.join(names)}: no rest-to-rest torque for {move} with "
                                  f"{' and '.join(limits)} (HiGHS: {status})", status)
        raise SolverError(f"minimum-peak-torque LP for {move} failed (HiGHS: {status})", status)
    if t_opt <= 0 and loop is not None:
        raise InputError(f"residual_bound: no torque of this shape keeps the loop's residual within "
                         f"{residual_bound:g} rad/rad for {move} (`min_residual_bound` gives the smallest possible)")
    if t_opt <= 0:  # t = 0 is the homogenised LP's "no torque brings it to rest" (grid or phases degenerate)
        raise InputError(f"rate_hz/smooth/phase_degree: no torque of this shape brings the model to rest for {move}")
    profile = TorqueProfile(model, float(T), float(theta_i), float(theta_f), u_ref * (E @ z) / t_opt)
    err = final_state_error(profile.states, rest_state(model, theta_f))
    if err > 1e-6:  # far above what the vertex gives (1e-12); guards against a silently wrong profile
        raise SolverError(f"minimum-peak-torque LP: the solution misses rest by {err:.1e} (HiGHS: {status})", status)
    return PeakTorqueResult(profile, profile.peak_torque, u_ref, status, solve_s, time.perf_counter() - start,
                            err, rate_limit, float(smooth), float(coast), int(phase_degree))


def min_residual_bound(model: ModalModel, T: float, theta_f: float, theta_i: float = 0.0, *, rate_hz: float = 1000.0,
                       smooth: float = 0.0, coast: float = 0.0, phase_degree: int = 9, loop: SampledLoop,
                       factors: tuple[float, ...]) -> float:
    """The smallest residual_bound of `min_peak_torque` that some rest-to-rest torque of the shape meets, whatever
    its peak (rad per rad of move): the LP min e s.t. rest rows, |Re|, |Im| of every mode's residual <= e |dtheta|.
    On a short move the shape may not reach a bound fixed in advance; this says how close it can get."""
    N, dt, shape, u_ref, A_eq, b = _rest_problem(model, T, theta_f, theta_i, rate_hz, smooth, coast, phase_degree)
    E = shape.E
    R, r, w = _residual_bounds(model, N, dt, E, u_ref, loop, factors, 1.0, theta_f - theta_i)
    A = ca.DM(sp.csc_matrix(sp.bmat([[sp.csr_matrix(A_eq), None], [sp.csr_matrix(R), -w[:, None]],
                                      [sp.csr_matrix(R), w[:, None]]])))  # R z - e w <= r <= R z + e w
    solver = ca.conic("residual_bound", "highs", {"a": A.sparsity()}, {"highs": HIGHS_OPTIONS, "error_on_fail": False})
    nz = E.shape[1]
    res = solver(g=np.r_[np.zeros(nz), 1.0], a=A, lba=np.r_[b, np.full(r.size, -np.inf), r],
                 uba=np.r_[b, r, np.full(r.size, np.inf)], lbx=np.r_[np.full(nz, -np.inf), 0.0],
                 ubx=np.full(nz + 1, np.inf))
    stats = solver.stats()
    if not stats["success"]:
        raise SolverError(f"minimum residual bound LP failed (HiGHS: {stats['return_status']})",
                          str(stats["return_status"]))
    return float(np.asarray(res["x"]).ravel()[-1])


SMOOTH_FRACTION = 0.1  #: default duration of each interpolating phase of `bang_coast_bang`, as a fraction of T


def bang_coast_bang(model: ModalModel, T: float, theta_f: float, theta_i: float = 0.0, *, rate_hz: float = 4000.0,
                    smooth: float | None = None, coast: float = 0.0, phase_degree: int = 9,
                    rate_limit: float | None = None, torque_max: float | None = None,
                    loop: SampledLoop | None = None, factors: tuple[float, ...] = (), residual_bound: float = 0.0,
                    ) -> PeakTorqueResult:
    """The bang-coast-bang planner: minimum peak torque with smooth phases at the start, mid-move and end.

    Defaults to the controller's 4 kHz grid and phases of SMOOTH_FRACTION T of degree 9: for the paper's move that
    keeps most of the pure bang-bang LP's reduction of the peak torque while the torque starts and ends smoothly
    (docs/comparison.md gives the reduction). The result's .profile gives the torque samples (.t, .torque) and the
    nominal joint reference (.theta_c, .dtheta_c), and .evaluate(t) in between, for a PD loop as with a Plan.
    """
    return min_peak_torque(model, T, theta_f, theta_i, rate_hz=rate_hz, rate_limit=rate_limit,
                           smooth=SMOOTH_FRACTION * T if smooth is None else smooth, coast=coast,
                           phase_degree=phase_degree, torque_max=torque_max, loop=loop,
                           factors=factors, residual_bound=residual_bound)


def _taylor(z: np.ndarray, v: np.ndarray, sigma: np.ndarray, k: int, order: int) -> np.ndarray:
    """Derivatives 0..order of the integrator chain, from its state z (rows) and input v held for sigma."""
    out = np.zeros((order + 1, sigma.size))
    for a in range(min(order, k) + 1):
        out[a] = v * sigma ** (k - a) / math.factorial(k - a)
        for b in range(a, k):
            out[a] += z[:, b] * sigma ** (b - a) / math.factorial(b - a)
    return out


@dataclass(frozen=True)
class MinNormResult:
    """Discrete solution of min int (y^(k))^2 dt, rest to rest, and its torque through the model."""

    plan: Plan  #: the closed-form solution of the same problem (degree 2k - 1); its operators give the torque
    k: int
    v: np.ndarray  #: y^(k) on each step, in normalised units d^k/ds^k of (y - theta_i)/(theta_f - theta_i)
    z: np.ndarray  #: the chain (y, y', ..., y^(k-1)) at the grid points, same units, shape (N+1, k)
    solve_s: float  #: wall time of the solve (matrix, SVD, chain), s

    @property
    def dt(self) -> float:
        return self.plan.T / self.v.size

    @property
    def t(self) -> np.ndarray:
        return np.arange(self.v.size + 1) * self.dt

    def derivatives(self, t: np.ndarray, order: int) -> np.ndarray:
        """y^(m)(t), m = 0..order, of the discrete solution (rows, SI); rest values outside [0, T] as in Plan."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        N, T = self.v.size, self.plan.T
        s = np.clip(t / T, 0.0, 1.0)
        j = np.clip(np.floor(s * N + 1e-9).astype(int), 0, N - 1)  # a grid point starts its step, as in TorqueProfile
        Y = _taylor(self.z[j], self.v[j], s - j / N, self.k, order)
        Y *= ((self.plan.theta_f - self.plan.theta_i) / T ** np.arange(order + 1))[:, None]
        Y[0] += self.plan.theta_i
        Y[1:, (t < 0) | (t > T)] = 0.0
        return Y

    def tau(self, t: np.ndarray) -> np.ndarray:
        """Torque of eq. (11) applied to the discrete y: tau = J D^2 P(D) y, N m."""
        c = self.plan.tau_coefficients
        return c @ self.derivatives(t, c.size - 1)

    def states(self, t: np.ndarray) -> np.ndarray:
        """Model state along the discrete y (the operators of eq. 10 inverted, as Plan.evaluate), (len(t), 2n+2)."""
        M = self.plan._state_ops
        return (M @ self.derivatives(t, M.shape[1] - 1)).T

    @cached_property
    def final_state_error(self) -> float:
        """`final_state_error` of the state along the grid."""
        return final_state_error(self.states(self.t), rest_state(self.plan.model, self.plan.theta_f))

    def torque_error(self) -> float:
        """max |tau - Plan.tau_d| / peak of tau_d, over both ends and the middle of every step."""
        t = (self.t[:-1, None] + self.dt * np.array([0.0, 0.5, 1 - 1e-9])).ravel()
        return float(np.max(np.abs(self.tau(t) - self.plan.tau_d(t))) / self.plan.peak_torque)


def min_norm(model: ModalModel, T: float, theta_f: float, theta_i: float = 0.0, *, k: int | None = None,
             rate_hz: float = 1000.0) -> MinNormResult:
    """min int_0^T (y^(k))^2 dt on the design output (eq. 7), y^(1..k-1) zero at 0 and T; k >= 2 n_e + 2.

    In normalised time s = t/T (step h = 1/N) and amplitude, y^(k) = v_j on step j gives at s = 1 the chain
    state sum_j v_j [(1 - s_j)^(k-a) - (1 - s_(j+1))^(k-a)] / (k-a)!, a = 0..k-1; rest-to-rest is that equal to
    (1, 0, ..., 0), and the cost is h |v|^2. The least-norm v of these k equations is the KKT solution. Rows are
    scaled by (k-a)! and the system is solved by SVD (numpy lstsq): with k = 10 it is a Hilbert-like system
    (condition 2e6), which normal equations (condition squared) would not survive.
    """
    n = model.n
    k = 2 * n + 2 if k is None else k
    if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 2 * n + 2:
        raise InputError(f"k must be an integer >= 2 n_e + 2 = {2 * n + 2} (rest of y is rest of the arm), got {k!r}")
    plan = make_plan(model, T, theta_f, theta_i, degree=2 * int(k) - 1)
    N, _ = grid(T, rate_hz)
    if N < k:
        raise InputError(f"rate_hz: {N} steps cannot meet the {k} end conditions of y")
    start = time.perf_counter()
    s = np.arange(N + 1) / N
    powers = np.arange(k, 0, -1)[:, None]  # k - a
    H = (1 - s[:-1]) ** powers - (1 - s[1:]) ** powers
    b = np.zeros(k)
    b[0] = math.factorial(k)
    v = np.linalg.lstsq(H, b, rcond=None)[0]
    h = np.array([1.0 / N])
    Phi = np.column_stack([_taylor(row[None], np.zeros(1), h, k, k - 1)[:, 0] for row in np.eye(k)])
    Gam = _taylor(np.zeros((1, k)), np.ones(1), h, k, k - 1)[:, 0]
    z = np.zeros((N + 1, k))
    for j in range(N):
        z[j + 1] = Phi @ z[j] + Gam * v[j]
    return MinNormResult(plan, int(k), v, z, time.perf_counter() - start)
