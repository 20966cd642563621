"""The law table: everything that turns a move into a torque, in one registry with one spelling.

Every entry is a *planner* (how the move's reference and nominal torque are made) run as a tracking law with the
joint PD of eq. (12) and the friction compensation of eq. (13) on its own reference:

* ``polynomial``, ``polynomial_min_degree``: the paper's method, tau_d of eq. (11) + eqs. (12)-(13), at the
  move's degree (default the paper's 19) and at the smallest degree 4 n_e + 3;
* ``polynomial_robust``: eqs. (11)-(13) on the robust plan of `flexsym.planning.robust` (same degree, same gains),
  whose design output makes the closed loop's residual insensitive to frequency errors;
* ``bang_coast_bang``: the minimum-peak-torque OCP (`flexsym.planning.ocp.bang_coast_bang`, on the control grid,
  smooth phases of 0.1 T) in place of tau_d, its nominal joint motion as the PD reference;
* ``bang_coast_bang_robust``: the same OCP with the tip deflection that the sampled PD loop leaves ringing bounded
  (ROBUST_RESIDUAL rad per rad of move) on the models with frequencies x ROBUST_OCP_FACTORS
  (`flexsym.planning.ocp.residual_rows`), smooth phases of ROBUST_SMOOTH T of degree ROBUST_PHASE_DEGREE; on moves
  too short for that bound, ROBUST_SLACK x the smallest bound the shape can meet
  (`flexsym.planning.ocp.min_residual_bound`);
* ``rigid_pd``: the comparison law of eq. (14) on the rigid polynomial of degree 7;
* ``zv``, ``zvd``, ``ei``: that rigid polynomial convolved with a multi-mode shaper (`flexsym.planning.shapers`)
  and run like eq. (14); the rigid move lasts T - D so that every planner ends at the same T.

A shaper shapes the reference of a joint PD loop, so the vibration it must not excite is the loop's:
`PlannerTask.shaper_modes` = "closed_loop" (default) designs it for the n_e + 1 oscillatory modes of the
planning model under the PD (`closed_loop_modes`), "open_loop" for the free arm's n_e modes.

Each entry (`LawEntry`) says what it can do: whether `fx.plan` returns a `Plan` for it (eq. 11's family), whether
`flexsym codegen` emits its C evaluator, and whether the comparison searches its shortest time. The feedback levels
of the paper's figures ("ff": eq. 11 alone, "ff+fc": + eq. 13, "ff+fc+pd": + eq. 12) apply to a plan; a planner
always runs with ff+fc+pd. `make_controller` turns either into the controller the bench runs.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from flexsym.bench.controllers import (
    LawController,
    PlanLaw,
    ReferenceSamples,
    RigidLaw,
    TrackingLaw,
    friction_compensation,
    gains_or_default,
)
from flexsym.bench.kernel import BenchLoop
from flexsym.errors import InputError
from flexsym.model.arm import Arm, Friction
from flexsym.model.modal import ModalModel
from flexsym.paper import DEGREE, KD, KP, VELOCITY_CUTOFF_HZ
from flexsym.planning.plan import Plan, make_plan, min_degree
from flexsym.planning.robust import closed_loop, robust_plan
from flexsym.planning.shapers import Shaper, multi_mode, shaper_duration

FEEDBACK = ("ff", "ff+fc", "ff+fc+pd")  #: eq. (11) alone, + eq. (13), + eq. (12): the levels of the paper's figures
SHAPER_MODES = ("closed_loop", "open_loop")
ROBUST_SMOOTH = 0.3  #: bang_coast_bang_robust: interpolating phases of 0.3 T ...
ROBUST_PHASE_DEGREE = 13  #: ... of degree 13 (smoother than 19: fewer hub reversals) ...
ROBUST_OCP_FACTORS = tuple(round(0.88 + 0.02 * k, 2) for k in range(13))  #: ... on omega x 0.88-1.12 ...
ROBUST_RESIDUAL = 7e-5  #: ... |Re|, |Im| of each loop mode's tip deflection <= this x the move's angle (rad/rad),
ROBUST_SLACK = 2.0  #: or <= this x the smallest bound the shape can meet, on moves too short for ROBUST_RESIDUAL


@dataclass(frozen=True, kw_only=True)
class Move:
    """A rest-to-rest slew: theta_i -> theta_f (rad) in T (s), the design output a polynomial of `degree`
    (None: the smallest, 4 n_e + 3), run under `controller` (a feedback level or a planner: CONTROLLERS), given by
    keyword so that no two call sites can mix up the order of the angles."""

    theta_f: float  #: rad
    T: float  #: s
    theta_i: float = 0.0  #: rad
    degree: int | None = DEGREE
    controller: str = "ff+fc+pd"

    def at(self, T: float) -> Move:
        return replace(self, T=T)

    def plan(self, model: ModalModel) -> Plan:
        """The plan of eqs. (10)-(11) for this move on a planning model."""
        return make_plan(model, self.T, self.theta_f, self.theta_i, self.degree)

    def describe(self) -> str:
        return f"{math.degrees(self.theta_f - self.theta_i):g} deg slew in {self.T:g} s, controller {self.controller}"


@dataclass(frozen=True)
class ProfileLaw(PlanLaw):
    """`PlanLaw` (eqs. 12-13) with an OCP torque profile (`ocp.TorqueProfile`) in place of tau_d of eq. (11)."""

    def describe(self) -> dict[str, Any]:
        return {"law": "OCP torque profile + eqs. (12)-(13)", "modes": self.plan.model.n,
                "rate_hz": 1.0 / self.plan.dt, **TrackingLaw.describe(self)}


@dataclass(frozen=True)
class ShapedLaw(TrackingLaw):
    """Eq. (14) on a shaped rigid reference: tau = J y_s'' + kp (y_s - theta_c) + kd (y_s' - dtheta_c) + eq. (13)
    on y_s', y_s(t) = sum_i A_i y_d(t - t_i), y_d the rigid polynomial of `rigid` (Singer & Seering 1990).

    The superposition is exact at any t (no impulse rounded to the tick grid); the move lasts rigid.T + D.
    """

    rigid: RigidLaw
    shaper: Shaper
    kp: float = KP
    kd: float = KD
    friction: Friction | None = None
    torque_max: float = math.inf

    @property
    def T(self) -> float:
        return self.rigid.T + shaper_duration(self.shaper)

    @property
    def theta_f(self) -> float:
        return self.rigid.theta_f

    def reference(self, t: np.ndarray) -> ReferenceSamples:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        tau = np.zeros_like(t)
        y = np.zeros_like(t)
        dy = np.zeros_like(t)
        for a, ti in zip(self.shaper.amplitudes, self.shaper.times, strict=True):
            r = self.rigid.reference(t - ti)
            tau += a * r.tau_model
            y += a * r.theta_c
            dy += a * r.dtheta_c
        return ReferenceSamples(t, tau, y, dy, y)

    def describe(self) -> dict[str, Any]:
        return {"law": f"eq. (14) on a {self.shaper.name}-shaped rigid reference", "degree": self.rigid.degree,
                "rigid_T": self.rigid.T, "shaper_duration": shaper_duration(self.shaper),
                "impulses": len(self.shaper.times), **super().describe()}


@dataclass(frozen=True)
class PlannerTask:
    """What every planner is asked for: the move (`flexsym.bench.experiment.Move`) on the planning model, with the
    friction eq. (13) compensates and the modes the shapers are designed for."""

    model: ModalModel
    move: Move
    friction: Friction | None = None  #: compensated by eq. (13); None: no compensation
    shaper_modes: str = "closed_loop"  #: one of SHAPER_MODES
    gains: tuple[float, float] = (KP, KD)  #: (kp, kd) of every planner's joint PD (`bench.controllers.pd_gains`)

    @property
    def T(self) -> float:
        return self.move.T

    @property
    def theta_f(self) -> float:
        return self.move.theta_f

    @property
    def theta_i(self) -> float:
        return self.move.theta_i

    @property
    def degree(self) -> int:
        """The degree of "polynomial" (the move's, default the paper's)."""
        return DEGREE if self.move.degree is None else self.move.degree

    def at(self, T: float) -> PlannerTask:
        return replace(self, move=self.move.at(T))


def closed_loop_modes(model: ModalModel, kp: float = KP, kd: float = KD, friction: Friction | None = None,
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Undamped frequencies (Hz, ascending) and damping ratios of the oscillatory modes of the model under the
    joint PD tau = kp (r - theta_c) + kd (r' - theta_c') + feedforward: the poles of
    `flexsym.planning.robust.closed_loop` (with the friction compensated along the reference, kd + Fv)."""
    ev = np.linalg.eigvals(closed_loop(model, kp, kd, friction))
    ev = ev[ev.imag > 0]
    order = np.argsort(np.abs(ev))
    return np.abs(ev[order]) / (2 * math.pi), -ev[order].real / np.abs(ev[order])


def planning_shaper(kind: str, move: PlannerTask) -> Shaper:
    """The multi-mode shaper of `kind` for the move's planning model (modes chosen by move.shaper_modes)."""
    m = move.model
    if move.shaper_modes == "closed_loop":
        return multi_mode(kind, *closed_loop_modes(m, *move.gains, move.friction))
    if move.shaper_modes == "open_loop":
        return multi_mode(kind, m.modes.frequencies_hz, m.modes.zeta)
    raise InputError(f"shaper_modes: unknown '{move.shaper_modes}' (known: {', '.join(SHAPER_MODES)})")


def _polynomial(task: PlannerTask) -> TrackingLaw:
    m, (kp, kd) = task.model, task.gains
    return PlanLaw(make_plan(m, task.T, task.theta_f, task.theta_i, task.degree), kp, kd, task.friction)


def _polynomial_min_degree(task: PlannerTask) -> TrackingLaw:
    m, (kp, kd) = task.model, task.gains
    return PlanLaw(make_plan(m, task.T, task.theta_f, task.theta_i, min_degree(m.n)), kp, kd, task.friction)


def _polynomial_robust(task: PlannerTask) -> TrackingLaw:
    m, (kp, kd), fr = task.model, task.gains, task.friction
    return PlanLaw(robust_plan(m, task.T, task.theta_f, task.theta_i, task.degree, kp=kp, kd=kd, friction=fr),
                   kp, kd, fr)


def _bang_coast_bang(task: PlannerTask) -> TrackingLaw:
    from flexsym.planning import ocp  # casadi: loaded when an OCP planner is asked for

    m, (kp, kd) = task.model, task.gains
    profile = ocp.bang_coast_bang(m, task.T, task.theta_f, task.theta_i,
                                  rate_hz=m.modes.arm.sensors.sample_rate_hz).profile
    return ProfileLaw(profile, kp, kd, task.friction)


def _bang_coast_bang_robust(task: PlannerTask) -> TrackingLaw:
    from flexsym.planning import ocp

    m, (kp, kd), fr, T = task.model, task.gains, task.friction, task.T
    shape = {"rate_hz": m.modes.arm.sensors.sample_rate_hz, "smooth": ROBUST_SMOOTH * T,
             "phase_degree": ROBUST_PHASE_DEGREE,
             "loop": BenchLoop(kp, kd, fr.Fv if fr else 0.0, VELOCITY_CUTOFF_HZ),
             "factors": ROBUST_OCP_FACTORS}
    bound = max(ROBUST_RESIDUAL, ROBUST_SLACK * ocp.min_residual_bound(m, T, task.theta_f, task.theta_i, **shape))
    profile = ocp.min_peak_torque(m, T, task.theta_f, task.theta_i, residual_bound=bound, **shape).profile
    return ProfileLaw(profile, kp, kd, fr)


def _rigid_pd(task: PlannerTask) -> TrackingLaw:
    m, (kp, kd) = task.model, task.gains
    make_plan(m, task.T, task.theta_f, task.theta_i, task.degree)  # the move's validation, as for every planner
    return RigidLaw(m.J, task.T, task.theta_i, task.theta_f, kp, kd, task.friction)


def _shaped(kind: str) -> Callable[[PlannerTask], TrackingLaw]:
    def build(task: PlannerTask) -> TrackingLaw:
        m, (kp, kd), fr, T = task.model, task.gains, task.friction, task.T
        make_plan(m, T, task.theta_f, task.theta_i, task.degree)
        shaper = planning_shaper(kind, task)
        D = shaper_duration(shaper)
        if not T > D:
            raise InputError(f"T: the {kind} shaper of the planning modes lasts {D:.4g} s, longer than the "
                             f"move ({T:g} s)")
        return ShapedLaw(RigidLaw(m.J, T - D, task.theta_i, task.theta_f, kp, kd, fr), shaper, kp, kd, fr)

    return build


@dataclass(frozen=True)
class LawEntry:
    """One row of the law table: a planner and what it can do."""

    name: str  #: the one spelling (command line, API, JSON keys)
    summary: str
    build: Callable[[PlannerTask], TrackingLaw]  #: the tracking law for a task, no torque limit (set later)
    makes_plan: bool = False  #: its law holds a `Plan` (eq. 11's family): `fx.plan` returns it
    c_evaluator: bool = False  #: `flexsym codegen` emits its C torque evaluator
    min_time: bool = True  #: the comparison searches its shortest time (not where each step re-designs for minutes)
    shaper: bool = False  #: a shaper: the move lasts the rigid move + the shaper's duration

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "summary": self.summary, "plan": self.makes_plan, "closed_loop": True,
                "c_evaluator": self.c_evaluator}


LAWS: dict[str, LawEntry] = {e.name: e for e in (
    LawEntry("polynomial", "eq. (11) on the zero-free output's polynomial + eqs. (12)-(13)", _polynomial,
             makes_plan=True, c_evaluator=True),
    LawEntry("polynomial_min_degree", "the same at the smallest degree 4 n_e + 3", _polynomial_min_degree,
             makes_plan=True, c_evaluator=True),
    LawEntry("polynomial_robust", "eq. (11) on an output shaped for frequency errors + eqs. (12)-(13)",
             _polynomial_robust, makes_plan=True, c_evaluator=True, min_time=False),
    LawEntry("bang_coast_bang", "minimum-peak-torque OCP (LP) + eqs. (12)-(13)", _bang_coast_bang),
    LawEntry("bang_coast_bang_robust", "minimum-peak-torque OCP with the loop's residual bounded over "
             "frequency errors + eqs. (12)-(13)", _bang_coast_bang_robust, min_time=False),
    LawEntry("rigid_pd", "the comparison law, eq. (14), rigid polynomial of degree 7 + eq. (13)", _rigid_pd),
    *(LawEntry(k, f"the rigid polynomial through a multi-mode {k.upper()} shaper, run as eq. (14)", _shaped(k),
               shaper=True) for k in ("zv", "zvd", "ei")),
)}
PLANNERS = tuple(LAWS)  #: the planners, in the table's order
SHAPED = tuple(n for n, e in LAWS.items() if e.shaper)
ROBUST = tuple(n for n, e in LAWS.items() if not e.min_time)
CONTROLLERS = FEEDBACK + PLANNERS  #: what `make_controller` (and `flexsym simulate --controller`) accepts
_OLD_SPELLINGS = {"rigid-pd": "rigid_pd", "robust": "polynomial_robust"}  #: accepted until the next release


def canonical(name: str, where: str = "planner", known: tuple[str, ...] = PLANNERS, what: str = "planner") -> str:
    """The table's spelling of `name`: itself, or an old spelling ("rigid-pd", "robust", hyphens for underscores)
    with a deprecation line on stderr; InputError naming `where` for anything else."""
    if name in known:
        return name
    new = _OLD_SPELLINGS.get(name, name.replace("-", "_"))
    if new in known:
        print(f"flexsym: {where} '{name}' is deprecated and will be refused in the next release; say '{new}'",
              file=sys.stderr)
        return new
    raise InputError(f"{where}: unknown {what} '{name}' (known: {', '.join(known)})",
                     param=where if where.isidentifier() else None)


def planner_law(name: str, task: PlannerTask) -> TrackingLaw:
    """The tracking law of planner `name` for the task, the task's PD gains, no torque limit (set later)."""
    return LAWS[canonical(name)].build(task)


def make_controller(kind: str, plan: Plan, arm: Arm, *, kp: float | None = None, kd: float | None = None,
                    torque_max: float | None = None, deadband_counts: float = 0.0,
                    velocity_cutoff_hz: float = VELOCITY_CUTOFF_HZ) -> LawController:
    """The controller the bench runs for `plan` on `arm`: `kind` a feedback level of FEEDBACK on the plan itself
    ('ff': eq. 11, 'ff+fc': + eq. 13, 'ff+fc+pd': + eq. 12), or a planner of the table for the plan's move, model
    and degree, with ff+fc+pd. The friction compensation uses the arm file's Fs, Fv; kp, kd None: `pd_gains` of
    the arm for the plan's model (the paper's for a rigid joint)."""
    kp, kd = gains_or_default(arm, plan.model, kp, kd, velocity_cutoff_hz)
    kind = canonical(kind, "controller", CONTROLLERS, "controller")
    tmax = arm.actuator.torque_max if torque_max is None else torque_max
    if not tmax > 0:
        raise InputError(f"torque_max must be > 0 N m, got {tmax!r}")
    if not deadband_counts >= 0 or not math.isfinite(deadband_counts):
        raise InputError(f"deadband_counts must be a finite number of counts >= 0, got {deadband_counts!r}")
    counts = arm.sensors.encoder_counts_per_rev
    deadband = deadband_counts * 2 * math.pi / counts if counts else 0.0
    friction = arm.friction if kind != "ff" else None
    if kind in FEEDBACK:
        gains = (kp, kd) if kind == "ff+fc+pd" else (0.0, 0.0)
        tracking: TrackingLaw = PlanLaw(plan, *gains, friction, tmax)
    else:
        task = PlannerTask(plan.model, Move(theta_f=plan.theta_f, T=plan.T, theta_i=plan.theta_i, degree=plan.degree),
                           friction, gains=(kp, kd))
        tracking = replace(planner_law(kind, task), torque_max=tmax)
    return LawController(tracking, arm.sensors.sample_rate_hz, velocity_cutoff_hz, deadband, kind)


def tick_grid(law: TrackingLaw, rate_hz: float) -> np.ndarray:
    """The control ticks k / rate_hz in [0, T]: where the controller reads the references."""
    return np.arange(int(math.ceil(law.T * rate_hz)) + 1) / rate_hz


@dataclass(frozen=True)
class PlannedMove:
    """What `fx.plan` returns for a planner that makes no `Plan` (an OCP profile, the rigid law, a shaper): its
    tracking law's nominal torque and references, with the names of `Plan`'s (vectorised in t, SI units)."""

    planner: str
    law: TrackingLaw

    @property
    def T(self) -> float:
        return self.law.T

    @property
    def theta_f(self) -> float:
        return self.law.theta_f

    def tau_d(self, t: np.ndarray) -> np.ndarray:
        """The planned (model) torque, N m: the OCP's samples held, J y'' of the (shaped) rigid polynomial."""
        return self.law.reference(t).tau_model

    def theta_c_ref(self, t: np.ndarray) -> np.ndarray:
        """The joint reference of the PD, rad."""
        return self.law.reference(t).theta_c

    def theta_c_dot_ref(self, t: np.ndarray) -> np.ndarray:
        """Its rate, rad/s."""
        return self.law.reference(t).dtheta_c

    def feedforward(self, t: np.ndarray) -> np.ndarray:
        """tau_d + the friction compensation of eq. (13) along the reference, N m."""
        r = self.law.reference(t)
        return r.tau_model + friction_compensation(r.dtheta_c, self.law.friction)

    def peak_torque(self, rate_hz: float) -> float:
        """max |tau_d| on the control ticks of [0, T] at `rate_hz`, N m."""
        return float(np.max(np.abs(self.tau_d(tick_grid(self.law, rate_hz)))))
