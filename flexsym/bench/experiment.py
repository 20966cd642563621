"""The experiment layer: plan a move, run it on the simulated bench, measure it, make a record.

One entry point, `experiment(bench, law, move)`: a move, a bench, a law -> a run with its outcome and record
(`Slew`). `flexsym simulate` and `figures`, the planner comparison, the robustness check of one variant and the
diagnosis call it; the thin conveniences around it are what a caller needs beyond one run: `simulate_plan` (the
Python API's `flexsym.simulate`: an arm and a plan), `paper_slews` (the figures' three controllers),
`simulated_record` (a move's record on the bench of an arm
with extra effects), `fresh_experiment` (the same move planned with two arms, compared). The bench applies the
arm file's effects (`flexsym.bench.effects.apply_effects`); a run becomes a record through
`flexsym.bench.plant.Run.to_record` alone.

A `Move` is the slew asked for (theta_i -> theta_f in T, rad and s; the output's polynomial degree; the
controller it runs under), given by keyword so that no two call sites can mix up the order of the angles.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from flexsym.bench.compensation import compensated_controller, planning_model
from flexsym.bench.controllers import LawController, PlanLaw, TrackingLaw
from flexsym.bench.effects import EffectSetting, setting
from flexsym.bench.laws import Move, make_controller
from flexsym.bench.metrics import BAND, WINDOW, Metrics, tracking_metrics
from flexsym.bench.plant import PLANT_MODES, Bench, Run, simulate
from flexsym.errors import param_error
from flexsym.files.record import Record
from flexsym.model.arm import Arm
from flexsym.model.lti import first_mode
from flexsym.model.modal import ModalModel
from flexsym.model.modes import compute_modes
from flexsym.paper import ANGLE_DEG, DEGREE
from flexsym.paper import T as T_PAPER
from flexsym.planning.plan import Plan, make_plan

PAPER = {"angle_deg": ANGLE_DEG, "T": T_PAPER, "degree": DEGREE}  #: the move of the paper's Sect. 4
FIGURE_CONTROLLERS = ("ff+fc", "ff+fc+pd", "rigid_pd")


def true_residual_tip_deflection(run: Run, T: float) -> float:
    """max |theta_t - theta_c| of the true state (no noise, no encoder) over the run after T, rad: what the
    measured signals cannot show below their floor (half an encoder count plus the tip sensor's noise)."""
    after = run.t >= T - 1e-9 * max(T, 1.0)  # the window of `flexsym.bench.metrics.slew_metrics`
    return float(np.max(np.abs(run.true("theta_t") - run.theta_c_true)[after]))


@dataclass(frozen=True)
class Outcome:
    """What one run leaves after T: the metrics of `flexsym simulate` (measured signals), and the same tip
    deflection from the true state (`true_residual_tip_deflection`)."""

    metrics: Metrics
    true_residual_tip_deflection_peak: float  #: rad


@dataclass(frozen=True)
class Slew:
    """One simulated slew: the controller it ran with (its law holds the plan), the run, its metrics."""

    kind: str  #: the controller's name
    controller: LawController
    run: Run
    metrics: Metrics

    @property
    def law(self) -> TrackingLaw:
        return self.controller.law

    @property
    def plan(self) -> Plan | None:
        """The plan of eqs. (10)-(11) the law follows (None for a law without one, e.g. eq. 14)."""
        return self.law.plan if isinstance(self.law, PlanLaw) else None

    @property
    def outcome(self) -> Outcome:
        return Outcome(self.metrics, true_residual_tip_deflection(self.run, self.law.T))

    def to_record(self, description: str | None = None, source: str = "<memory>") -> Record:
        """The run as an in-memory flexsym-record/1 (`flexsym.bench.plant.Run.to_record`)."""
        law, start = self.law, float(self.run.theta_c_true[0])
        text = description or (f"{math.degrees(law.theta_f - start):g} deg slew of {self.run.bench.arm.name} "
                               f"in {law.T:g} s, controller {self.kind}, simulated (flexsym plant)")
        return self.run.to_record(text, source)


def experiment(bench: Bench, law: str | TrackingLaw | LawController, move: Move | Plan | None = None, *,
               theta_i: float | None = None, arm: Arm | None = None, compensated: bool = False,
               kp: float | None = None, kd: float | None = None, deadband_counts: float = 0.0,
               window: float = WINDOW, band: float = BAND, seed: int = 0, name: str | None = None) -> Slew:
    """A move, a bench, a law -> a run with its outcome and its record: the one way flexsym runs an experiment
    (the CLI's simulate and figures, the comparison, the robustness check of a single variant, the diagnosis'
    records and fresh experiments, `flexsym.simulate`).

    `law` is a controller name of `flexsym.bench.laws.CONTROLLERS`, planned here for `move` (a `Move`, planned on
    the planning arm `arm`, default the bench's, or a `Plan`; `compensated`: the feedforward with the arm's
    effects compensated, `flexsym.bench.compensation`; kp, kd None: the arm's `pd_gains`; the limit is the
    bench's); a tracking law (its limit set to the bench's; `name` names it); or a `LawController`, run as it is.
    The run starts from rest at theta_i (default: the move's) and lasts the law's T + window s; it is measured
    against the law's references (`flexsym.bench.metrics.tracking_metrics`), with the damping of the first mode of
    the linearised loop of the bench's model under the law's PD (`flexsym.model.lti.first_mode`)."""
    if not (math.isfinite(window) and window > 0):
        raise param_error("window", f"must be a finite time > 0 s, got {window!r}")
    if isinstance(law, str):
        arm = arm or bench.arm
        if move is None:
            raise param_error("move", f"controller '{law}' needs a move to plan")
        plan = move if isinstance(move, Plan) else move.plan(
            planning_model(arm) if compensated else ModalModel(compute_modes(arm)))
        if bench.modes < plan.model.n:
            raise param_error("plant_modes", f"{bench.modes} must be >= the planner's modes ({plan.model.n})")
        controller = (compensated_controller(law, plan, arm, kp=kp, kd=kd) if compensated else
                      make_controller(law, plan, arm, kp=kp, kd=kd, torque_max=bench.saturation,
                                      deadband_counts=deadband_counts))
        start = plan.theta_i
    elif isinstance(law, LawController):
        controller, start = law, None
    else:
        controller = LawController(replace(law, torque_max=bench.saturation), bench.sample_rate_hz,
                                   name=name or "law")
        start = None
    if theta_i is None:
        theta_i = start if start is not None else move.theta_i if move is not None else None
    if theta_i is None:
        raise param_error("theta_i", "a law's run needs its start angle (theta_i, or a move)")
    run = simulate(bench, controller, controller.law.T + window, theta0=theta_i, seed=seed)
    m = tracking_metrics(run.columns(), controller.law, resolution=bench.resolution, window=window, band=band)
    tracking = controller.law
    if isinstance(tracking, TrackingLaw):
        fv = bench.joint_friction.Fv if bench.joint_friction else 0.0
        m = replace(m, first_mode=first_mode(bench.model, tracking.kp, tracking.kd, fv))
    return Slew(controller.name, controller, run, m)


def paper_plan(arm: Arm, angle_deg: float = PAPER["angle_deg"], T: float = PAPER["T"],
               degree: int | None = PAPER["degree"]) -> Plan:
    """The paper's move (180 deg in 2.2 s, 19th-degree output) on the arm's planning modes."""
    return make_plan(ModalModel(compute_modes(arm)), T, math.radians(angle_deg), 0.0, degree)


def paper_slews(plan: Plan, bench: Bench, *, seed: int = 0, kinds: Sequence[str] = FIGURE_CONTROLLERS,
                progress: Callable[[str], None] | None = None) -> dict[str, Slew]:
    """The plan run with each controller of `kinds` (default: those of Figs. 4-9) on the same bench (`experiment`):
    the slews the figures draw."""
    out = {}
    for kind in kinds:
        if progress:
            progress(f"  simulating {kind}: {math.degrees(plan.theta_f - plan.theta_i):g} deg in {plan.T:g} s, "
                     f"{bench.modes}-mode plant")
        out[kind] = experiment(bench, kind, plan, seed=seed)
    return out


def simulate_plan(arm: Arm, plan: Plan, controller: str = "ff+fc+pd", *, duration: float | None = None,
                  seed: int = 0, plant_modes: int = PLANT_MODES, torque_max: float | None = None,
                  effects: Sequence[EffectSetting] = (), kp: float | None = None, kd: float | None = None,
                  deadband_counts: float = 0.0, delay_ticks: int = 0) -> Slew:
    """The plan run with `controller` on the bench of `arm` (`plant_modes` modes, stick-slip friction, encoder,
    noise from `seed`, the arm's effects and `effects`, a computation delay of `delay_ticks` (0 or 1) ticks) for
    `duration` s (default T + 1 s), measured over what follows T. This is `flexsym.simulate`.

    Examples
    --------
    The paper's move under the joint PD of eq. (12), 3.2 s on the simulated 4 kHz bench:

    >>> import math
    >>> import flexsym as fx
    >>> arm = fx.preset("dma")
    >>> plan = fx.plan(arm, theta_f=math.pi, T=2.2, degree=19)
    >>> run = fx.simulate(arm, plan, controller="ff+fc+pd", duration=3.2, seed=0)
    >>> run.to_record().n_samples  # 3.2 s at 4 kHz
    12800
    >>> round(run.metrics.first_mode.frequency_hz, 2)  # the loop's lowest mode, Hz: the hub on the PD spring
    2.57
    """
    duration = plan.T + WINDOW if duration is None else duration
    if not (math.isfinite(duration) and duration > plan.T):
        raise param_error("duration", f"must be a finite time longer than the move (T = {plan.T:g} s), "
                                      f"got {duration!r}")
    delay = (setting("computation_delay", {"ticks": delay_ticks}, "delay_ticks"),) if delay_ticks else ()
    bench = Bench(arm, plant_modes, torque_max=torque_max, effects=tuple(effects) + delay)
    return experiment(bench, controller, plan, kp=kp, kd=kd, deadband_counts=deadband_counts,
                      window=duration - plan.T, seed=seed)


def simulated_record(arm: Arm, move: Move, effects: Sequence[EffectSetting] = (), *, seed: int = 0,
                     modes: int = PLANT_MODES, window: float = WINDOW) -> Record:
    """The slew `move` with its controller (planned with `arm`) on the bench of `arm` with extra effects the arm
    file does not declare, for T + window s, as an in-memory record (what `flexsym simulate --out` writes)."""
    s = experiment(Bench(arm, modes, effects=tuple(effects)), move.controller, move, window=window, seed=seed)
    name = f"<{math.degrees(move.theta_f - move.theta_i):g} deg slew, {move.controller}" + \
        "".join(f", {e}" for e in effects) + f", seed {seed}>"
    return s.to_record(source=name)


@dataclass(frozen=True)
class Experiment:
    """One slew on the bench of the arm as found, planned with the declared arm and with the augmented one
    (compensated feedforward): the joint error before and after."""

    move: Move
    final_before: float  #: theta_c - theta_f at the end, rad
    final_after: float  #: rad
    rms_before: float  #: RMS of theta_c - theta_c,ref over the run, rad
    rms_after: float  #: rad
    runs: tuple[Run, Run]
    laws: tuple[PlanLaw, PlanLaw]


def fresh_experiment(declared: Arm, augmented: Arm, move: Move, truth: Arm | None = None, *, modes: int = PLANT_MODES,
                     window: float = WINDOW, seed: int = 0) -> Experiment:
    """Plan `move` with the declared arm and with the augmented arm (each with its effects compensated: none for
    an arm file without [effects], where this is `flexsym.bench.controllers.make_controller`'s law), run both on the
    bench
    of `truth` (default: the augmented arm) for T + window s, and compare the joint errors."""
    bench = Bench(truth or augmented, modes)
    slews = [experiment(bench, move.controller, move, arm=arm, compensated=True, window=window, seed=seed)
             for arm in (declared, augmented)]
    rms = [float(np.sqrt(np.mean((s.run.theta_c - s.law.reference(s.run.t).theta_c) ** 2))) for s in slews]
    b, a = slews
    return Experiment(move, b.metrics.final_joint_error, a.metrics.final_joint_error, rms[0], rms[1],
                      (b.run, a.run), (b.law, a.law))

