"""The planner comparison: every planner of the law table on the same move and the same simulated bench.

Each planner of `flexsym.bench.laws.PLANNERS` runs as a tracking law with the same joint PD and the friction
compensation of eq. (13) on its own reference, on the bench (8 modes, stick-slip friction, encoder, noise); the
law table's docstring says what each planner is.

Figures of merit (`PlannerResult`): the applied torque (peak, RMS over the move), the metrics of
`flexsym simulate` over [T, T + window], the peak tip deflection |theta_t - theta_c| during the move, the
shortest move time whose nominal peak torque fits the actuator, the residual vibration when the plant's
frequencies are off (robustness), and the planner's compute time.

Nominal peak torque. A planner's *model torque* is what it plans for the model (tau_d; the OCP's samples;
J y_d''); the *feedforward* adds the friction compensation of eq. (13) (the PD term is zero on the nominal
path). The actuator must deliver the feedforward, and a saturated feedforward spoils the rest-to-rest property,
so the limit of the bench is lifted to LIFT x the largest feedforward peak whenever a planner's feedforward does
not fit (`torque_limit`), for all planners alike, and the result says so.

Minimum time. The shortest T (for a shaper: the total, rigid move + D) whose nominal peak fits the limit, by
bisection on T (to MIN_TIME_TOL) of the planner itself rebuilt at each T: `min_time` on the model torque,
`min_time_with_friction` on the feedforward. The bracket starts from the rigid-body scaling peak ~ 1/T^2,
T_0 = T sqrt(peak(T) / limit), which is exact for rigid_pd's model torque J y_d'' (a fixed shape); each step
then re-plans at the trial T: for the OCP a fresh LP (its optimum has no closed form in T, the flexible modes
make it depart from 1/T^2), for the polynomial eq. (11) with its 1/T^(k+2) terms, for a shaper the rigid move
T - D under the same impulses, and the friction compensation adds Fs + Fv theta'. The robust planners are not
searched: each step would re-design them.

Robustness. The planners keep the nominal model; the bench's true frequencies are scaled by a factor f (all
modes, mode shapes unchanged: `effects.frequency_factor` multiplies EI by f^2, which scales every eigenfrequency of the
Euler-Bernoulli arm by f, and identified frequencies by f): 1 -+ FREQ_ERROR and the sensitivity curves over
SENSITIVITY_FACTORS. Friction mismatch: the bench's Fs, Fv x (1 -+ FRICTION_ERROR) (`effects.friction_factor`)
while eq. (13) compensates the arm file's values.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from flexsym.bench.controllers import TrackingLaw, friction_compensation, pd_gains
from flexsym.bench.effects import frequency_factor, friction_factor
from flexsym.bench.experiment import Outcome, experiment
from flexsym.bench.laws import (
    PLANNERS,
    ROBUST,
    SHAPED,
    SHAPER_MODES,
    Move,
    PlannerTask,
    ProfileLaw,
    canonical,
    closed_loop_modes,
    planner_law,
    planning_shaper,
    tick_grid,
)
from flexsym.bench.metrics import WINDOW, Metrics
from flexsym.bench.plant import PLANT_MODES, Bench, Run
from flexsym.errors import InputError, SolverError
from flexsym.model.arm import Arm
from flexsym.model.modal import ModalModel
from flexsym.model.modes import compute_modes
from flexsym.paper import DEGREE
from flexsym.planning.plan import Plan, feasible_time
from flexsym.planning.shapers import shaper_duration

FREQ_ERROR = 0.1  #: relative frequency error of the robustness keys (the "10" in ..._freq_minus10)
FRICTION_ERROR = 0.25  #: relative error of the bench's Fs, Fv in the friction keys (the "25" in ..._friction_minus25)
SENSITIVITY_FACTORS = tuple(round(0.7 + 0.05 * k, 2) for k in range(13))  #: 0.7 ... 1.3, the sensitivity curves
LIFT = 1.2  #: lifted limit = LIFT x the largest nominal feedforward peak
MIN_TIME_TOL = 1e-4  #: s, width of the final bisection bracket
_BRACKET_STEP = 1.05
_MAX_BRACKET_STEPS = 80  # 1.05^80 = 50: far beyond any sensible start from the 1/T^2 scaling


def nominal_peaks(law: TrackingLaw, rate_hz: float) -> tuple[float, float]:
    """(model torque peak, feedforward peak = model torque + eq. 13) on the control ticks of [0, T], N m: the
    torques the controller asks for on the nominal path (where its PD term is zero). An OCP profile is taken on
    its own grid (its samples exactly; the ticks coincide with it when T rate_hz is an integer); for a smooth
    plan the continuous peak is higher by ~ (pi f dt)^2 / 2, below 1e-5 at 4 kHz."""
    r = law.reference(law.plan.t if isinstance(law, ProfileLaw) else tick_grid(law, rate_hz))
    ff = r.tau_model + friction_compensation(r.dtheta_c, law.friction)
    return float(np.max(np.abs(r.tau_model))), float(np.max(np.abs(ff)))


def min_time(name: str, move: PlannerTask, torque_max: float, *, with_friction: bool = False) -> float:
    """Shortest T (to MIN_TIME_TOL, the feasible end of the last bracket) whose nominal peak fits torque_max:
    the model torque, or with `with_friction` the feedforward (module docstring: bisection on the re-planned
    move, bracket started from the 1/T^2 scaling)."""
    rate = move.model.modes.arm.sensors.sample_rate_hz
    D = shaper_duration(planning_shaper(name, move)) if name in SHAPED else 0.0

    def peak(T: float) -> float:
        if T <= D:
            return math.inf
        return nominal_peaks(planner_law(name, move.at(T)), rate)[1 if with_friction else 0]

    def fits(T: float) -> bool:
        return peak(T) <= torque_max

    T0 = move.T * math.sqrt(peak(move.T) / torque_max)
    lo = hi = T0
    up = not fits(T0)  # T0 too short: widen upwards until it fits, else downwards until it does not
    for _ in range(_MAX_BRACKET_STEPS):
        if up:
            lo, hi = hi, hi * _BRACKET_STEP
            if fits(hi):
                break
        else:
            lo, hi = lo / _BRACKET_STEP, lo
            if not fits(lo):
                break
    else:
        raise RuntimeError(f"min_time: no bracket for {name} within {_BRACKET_STEP ** _MAX_BRACKET_STEPS:g}x of "
                           f"{T0:g} s")
    while hi - lo > MIN_TIME_TOL:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if fits(mid) else (mid, hi)
    return hi


MAX_SEARCH_TICKS = 10**7
"""Longest move (in control ticks) whose shortest feasible time is searched: min_time samples every trial move on
the ticks."""


def shortest_time(plan: Plan, limit: float) -> dict[str, float | None]:
    """The shortest T whose peak model torque (eq. 11) fits `limit` for the plan's move and degree (`min_time` of
    "polynomial", on the control ticks, started from `flexsym.planning.plan.feasible_time`), or None with the feasible
    time if that search would be too long: keys shortest_T_for_torque_max, feasible_T_for_torque_max (s)."""
    feasible = feasible_time(plan, limit)
    if feasible * plan.model.modes.arm.sensors.sample_rate_hz > MAX_SEARCH_TICKS:
        return {"shortest_T_for_torque_max": None, "feasible_T_for_torque_max": feasible}
    start = PlannerTask(plan.model, Move(theta_f=plan.theta_f, T=feasible, theta_i=plan.theta_i, degree=plan.degree))
    return {"shortest_T_for_torque_max": min_time("polynomial", start, limit), "feasible_T_for_torque_max": feasible}


@dataclass(frozen=True)
class PlannerResult:
    """One planner on the comparison's move (module docstring for the quantities)."""

    name: str
    law: TrackingLaw  #: as planned, torque_max = inf (the bench's limit applies in the runs)
    compute_s: float  #: s, planner + its references on the control ticks (median of 3 calls)
    model_peak: float  #: peak of the planned model torque, N m
    feedforward_peak: float  #: peak of model torque + eq. (13), N m
    min_time: float | None  #: s, model torque within the limit (None: not computed)
    min_time_with_friction: float | None  #: s, feedforward within the limit
    run: Run  #: on the nominal bench
    sensitivity: Mapping[float, Outcome]  #: frequency factor of the bench -> outcome (1.0: the nominal bench)
    friction_variants: Mapping[float, Outcome] = field(default_factory=dict)  #: bench Fs, Fv factor -> outcome

    @property
    def metrics(self) -> Metrics:
        """The metrics of `run`."""
        return self.at_factor(1.0).metrics

    @cached_property
    def _move(self) -> np.ndarray:
        return self.run.t < self.law.T

    @property
    def rms_torque(self) -> float:
        """RMS of the applied torque over the move [0, T), N m."""
        return float(np.sqrt(np.mean(self.run.tau[self._move] ** 2)))

    @property
    def peak_tip_deflection(self) -> float:
        """max |theta_t - theta_c| over the move (measured signals, as the residual metric), rad."""
        r = self.run
        return float(np.max(np.abs(r.theta_t - r.theta_c)[self._move]))

    def at_factor(self, factor: float) -> Outcome:
        return next(o for f, o in self.sensitivity.items() if math.isclose(f, factor))

    def variants(self) -> dict[str, Outcome]:
        """The outcomes of the JSON's variant keys: '' (nominal), '_freq_minus10', ..., '_friction_plus25'."""
        pf, pr = round(100 * FREQ_ERROR), round(100 * FRICTION_ERROR)
        out = {"": self.at_factor(1.0), f"_freq_minus{pf}": self.at_factor(1 - FREQ_ERROR),
               f"_freq_plus{pf}": self.at_factor(1 + FREQ_ERROR)}
        for f, o in self.friction_variants.items():
            out[f"_friction_{'minus' if f < 1 else 'plus'}{pr}"] = o
        return out

    def variant_keys(self) -> dict[str, float]:
        """true_residual_tip_deflection_peak and final_joint_error (rad) of every variant."""
        d = {}
        for suffix, o in self.variants().items():
            d[f"true_residual_tip_deflection_peak{suffix}"] = o.true_residual_tip_deflection_peak
            d[f"final_joint_error{suffix}"] = o.metrics.final_joint_error
        return d

    def as_dict(self) -> dict[str, Any]:
        m, lo, hi = self.metrics, self.at_factor(1 - FREQ_ERROR).metrics, self.at_factor(1 + FREQ_ERROR).metrics
        pct = round(100 * FREQ_ERROR)
        factors = sorted(self.sensitivity)
        sens = [self.sensitivity[f] for f in factors]
        return {
            "peak_torque": m.peak_torque,
            "rms_torque": self.rms_torque,
            "residual_tip_acc_rms": m.residual_tip_acc_rms,
            "residual_tip_deflection_peak": m.residual_tip_deflection_peak,
            "peak_tip_deflection": self.peak_tip_deflection,
            "min_time": self.min_time,
            f"residual_tip_deflection_peak_freq_minus{pct}": lo.residual_tip_deflection_peak,
            f"residual_tip_deflection_peak_freq_plus{pct}": hi.residual_tip_deflection_peak,
            "compute_s": self.compute_s,
            # extras
            "nominal_peak_torque": self.model_peak,
            "nominal_feedforward_peak": self.feedforward_peak,
            "min_time_with_friction": self.min_time_with_friction,
            f"residual_tip_acc_rms_freq_minus{pct}": lo.residual_tip_acc_rms,
            f"residual_tip_acc_rms_freq_plus{pct}": hi.residual_tip_acc_rms,
            "residual_tip_acc_peak": m.residual_tip_acc_peak,
            "peak_joint_error": m.peak_joint_error,
            "hunting_counts": m.hunting_counts,
            "settling_time": m.settling_time,
            **self.variant_keys(),
            "sensitivity": {"frequency_factor": factors,
                            "residual_tip_deflection_peak": [o.metrics.residual_tip_deflection_peak for o in sens],
                            "true_residual_tip_deflection_peak": [o.true_residual_tip_deflection_peak for o in sens],
                            "residual_tip_acc_rms": [o.metrics.residual_tip_acc_rms for o in sens]},
            "law": self.law.describe(),
        }


@dataclass(frozen=True)
class Comparison:
    """All planners on one move and bench."""

    move: PlannerTask
    bench: Bench  #: the nominal bench, with the limit used
    torque_max_arm: float  #: the arm file's actuator limit, N m
    torque_max_used: float  #: the bench's limit in the runs, N m
    torque_max_lifted: bool  #: the arm's limit was lifted (a feedforward did not fit)
    min_time_torque_max: float  #: the limit min_time is measured against, N m (the arm's, or --torque-max)
    window: float  #: residual window after T, s
    planners: Mapping[str, PlannerResult]

    @property
    def with_min_time(self) -> bool:
        return any(p.min_time is not None for p in self.planners.values())

    def shaper_design(self) -> dict[str, Any]:
        """The modes the shapers are designed for."""
        mv = self.move
        if mv.shaper_modes == "closed_loop":
            f, z = closed_loop_modes(mv.model, *mv.gains, mv.friction)
        else:
            f, z = mv.model.modes.frequencies_hz, mv.model.modes.zeta
        return {"modes": mv.shaper_modes, "frequencies_hz": f, "damping": z}

    def as_dict(self) -> dict[str, Any]:
        mv = self.move
        over = [n for n, p in self.planners.items() if p.feedforward_peak > self.torque_max_arm]
        if self.torque_max_lifted:
            note = (f"lifted from the arm's {self.torque_max_arm:g} N m to {LIFT:g} x the largest nominal "
                    f"feedforward peak (model torque + friction compensation), which exceeds the arm's for "
                    f"{', '.join(over)}")
        elif self.torque_max_used != self.torque_max_arm:
            note = f"set by --torque-max (torque_max); the arm's is {self.torque_max_arm:g} N m"
        else:
            note = "the arm's; every nominal feedforward fits"
        return {
            "T": mv.T, "angle_deg": math.degrees(mv.theta_f - mv.theta_i), "theta_i": mv.theta_i,
            "theta_f": mv.theta_f, "planning_modes": mv.model.n,
            "torque_max_arm": self.torque_max_arm, "torque_max_used": self.torque_max_used,
            "torque_max_lifted": self.torque_max_lifted, "torque_max_note": note,
            "min_time_torque_max": self.min_time_torque_max, "min_time_tolerance_s": MIN_TIME_TOL,
            "window": self.window,
            "gains": {"kp": mv.gains[0], "kd": mv.gains[1]},
            "plant": self.bench.describe(), "shaper_design": self.shaper_design(),
            "planners": {n: p.as_dict() for n, p in self.planners.items()},
        }


def torque_limit(feedforward_peaks: Mapping[str, float], arm_limit: float, override: float | None,
                 ) -> tuple[float, bool]:
    """(limit of the runs, lifted?): the override if given, else the arm's, lifted to LIFT x the largest
    nominal feedforward peak if one does not fit."""
    if override is not None:
        return override, False
    worst = max(feedforward_peaks.values())
    return (LIFT * worst, True) if worst > arm_limit else (arm_limit, False)


def _timed_law(name: str, move: PlannerTask, rate_hz: float, repeat: int = 3) -> tuple[TrackingLaw, float]:
    """The planner's law and its compute time: planning + references on the control ticks, median of `repeat`
    calls (the first in a process also loads casadi's HiGHS plugin and fills the EI shaper's cache)."""
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        law = planner_law(name, move)
        law.reference(tick_grid(law, rate_hz))
        times.append(time.perf_counter() - start)
    return law, float(np.median(times))


def planner_task(arm: Arm, T: float, theta_f: float, theta_i: float = 0.0, *, degree: int = DEGREE,
                 planners: Sequence[str] = PLANNERS, plant_modes: int = PLANT_MODES, torque_max: float | None = None,
                 window: float = WINDOW, shaper_modes: str = "closed_loop") -> PlannerTask:
    """Check a request to run planners on the bench (the comparison, the robustness maps) and return the task
    every planner gets: the move on the arm's planning modes, the arm's friction compensated."""
    if theta_f == theta_i:
        raise InputError("theta_f: a rest-to-rest move needs a non-zero angle")
    if not (math.isfinite(window) and window > 0):
        raise InputError(f"window must be a finite time > 0 s, got {window!r}")
    if torque_max is not None and not (math.isfinite(torque_max) and torque_max > 0):
        raise InputError(f"torque_max must be a finite number > 0 N m, got {torque_max!r}")
    if shaper_modes not in SHAPER_MODES:
        raise InputError(f"shaper_modes: unknown '{shaper_modes}' (known: {', '.join(SHAPER_MODES)})")
    if not planners:
        raise InputError(f"planners: at least one planner is needed (known: {', '.join(PLANNERS)})")
    planners = tuple(canonical(name, "planners") for name in planners)
    if len(set(planners)) != len(planners):
        raise InputError(f"planners: a planner is named twice in {', '.join(planners)}")
    model = ModalModel(compute_modes(arm))
    if plant_modes < model.n:
        raise InputError(f"plant_modes {plant_modes} must be >= the planner's modes ({model.n})")
    return PlannerTask(model, Move(theta_f=theta_f, T=T, theta_i=theta_i, degree=degree), arm.friction, shaper_modes,
                       pd_gains(arm, model))


def compare(arm: Arm, T: float, theta_f: float, theta_i: float = 0.0, *, degree: int = DEGREE,
            planners: Sequence[str] = PLANNERS, plant_modes: int = PLANT_MODES, torque_max: float | None = None,
            window: float = WINDOW, seed: int = 0, freq_factors: Iterable[float] = SENSITIVITY_FACTORS,
            with_min_time: bool = True,
            shaper_modes: str = "closed_loop", progress: Callable[[str], None] | None = None) -> Comparison:
    """Run the planners on the move theta_i -> theta_f (rad) in T (s) on the arm's bench (`plant_modes`
    modes, friction, encoder, noise of `seed`), and on benches whose frequencies are off by the factors
    1 -+ FREQ_ERROR and `freq_factors` (the sensitivity curves), and on benches whose Fs, Fv are
    1 -+ FRICTION_ERROR x the arm file's (the compensation keeps the file's). torque_max: the bench's limit
    (default: `torque_limit`); shaper_modes: one of SHAPER_MODES (module docstring)."""
    say = progress or (lambda line: None)
    factors = sorted({round(float(f), 12) for f in (1.0 - FREQ_ERROR, 1.0, 1.0 + FREQ_ERROR, *freq_factors)})
    for f in factors:
        frequency_factor(f)  # refuses a bad factor before anything runs
    move = planner_task(arm, T, theta_f, theta_i, degree=degree, planners=planners, plant_modes=plant_modes,
                        torque_max=torque_max, window=window, shaper_modes=shaper_modes)
    rate = arm.sensors.sample_rate_hz
    laws: dict[str, tuple[TrackingLaw, float]] = {}
    for name in planners:
        try:
            laws[name] = _timed_law(name, move, rate)
        except SolverError as exc:
            raise SolverError(f"{exc} (planner {name})", exc.status) from None
        except InputError as exc:  # this planner cannot plan this move: say which
            raise InputError(f"{exc} (planner {name})", param=exc.param) from None
        say(f"  planned {name}: {laws[name][1]:.3f} s")
    peaks = {n: nominal_peaks(law, rate) for n, (law, _) in laws.items()}
    used, lifted = torque_limit({n: p[1] for n, p in peaks.items()}, arm.actuator.torque_max, torque_max)
    if lifted:
        say(f"  torque limit lifted from {arm.actuator.torque_max:g} to {used:.3g} N m (largest nominal feedforward "
            f"{used / LIFT:.3g} N m)")
    limit_min_time = arm.actuator.torque_max if torque_max is None else torque_max
    benches = {f: Bench(arm, plant_modes, torque_max=used, effects=(frequency_factor(f),) if f != 1.0 else ())
               for f in factors}
    friction_benches = {f: Bench(arm, plant_modes, torque_max=used, effects=(friction_factor(f),))
                        for f in (1 - FRICTION_ERROR, 1 + FRICTION_ERROR)}
    results = {}
    for i, (name, (law, compute_s)) in enumerate(laws.items(), 1):
        start = time.perf_counter()
        run = {"theta_i": theta_i, "window": window, "seed": seed, "name": name}
        sens = {f: experiment(b, law, **run) for f, b in benches.items()}
        fric = {f: experiment(b, law, **run).outcome for f, b in friction_benches.items()}
        times = ((min_time(name, move, limit_min_time), min_time(name, move, limit_min_time, with_friction=True))
                 if with_min_time and name not in ROBUST else (None, None))
        r = results[name] = PlannerResult(name, law, compute_s, *peaks[name], *times, sens[1.0].run,
                                          {f: s.outcome for f, s in sens.items()}, fric)
        true = r.at_factor(1.0).true_residual_tip_deflection_peak
        say(f"[{i}/{len(laws)}] {name:21s} peak {r.metrics.peak_torque:.3f} N m, residual tip deflection "
            f"{1e3 * r.metrics.residual_tip_deflection_peak:.2f} mrad (true {1e3 * true:.2f})"
            + (f", min time {r.min_time:.4f} s" if r.min_time is not None else "")
            + f"  [{len(factors)} runs{' + min time' if r.min_time is not None else ''}: "
              f"{time.perf_counter() - start:.1f} s]")
    return Comparison(move, benches[1.0], arm.actuator.torque_max, used, lifted, limit_min_time, window, results)


_COLUMNS = (  # header, key of PlannerResult.as_dict, scale, format
    ("peak torque [N m]", "peak_torque", 1.0, ".3f"),
    ("RMS torque [N m]", "rms_torque", 1.0, ".3f"),
    ("residual tip acc RMS [rad/s^2]", "residual_tip_acc_rms", 1.0, ".3f"),
    ("residual tip defl. peak [mrad]", "residual_tip_deflection_peak", 1e3, ".2f"),
    ("same, true state [mrad]", "true_residual_tip_deflection_peak", 1e3, ".2f"),
    ("peak tip defl. in move [mrad]", "peak_tip_deflection", 1e3, ".1f"),
    ("min time [s]", "min_time", 1.0, ".4f"),
    ("min time + friction [s]", "min_time_with_friction", 1.0, ".4f"),
    ("residual defl. f -10 % [mrad]", f"residual_tip_deflection_peak_freq_minus{round(100 * FREQ_ERROR)}", 1e3, ".2f"),
    ("residual defl. f +10 % [mrad]", f"residual_tip_deflection_peak_freq_plus{round(100 * FREQ_ERROR)}", 1e3, ".2f"),
    ("true defl. f -10 % [mrad]", f"true_residual_tip_deflection_peak_freq_minus{round(100 * FREQ_ERROR)}", 1e3, ".2f"),
    ("true defl. f +10 % [mrad]", f"true_residual_tip_deflection_peak_freq_plus{round(100 * FREQ_ERROR)}", 1e3, ".2f"),
    ("true defl. Fs, Fv -25 % [mrad]", f"true_residual_tip_deflection_peak_friction_minus{round(100 * FRICTION_ERROR)}",
     1e3, ".2f"),
    ("true defl. Fs, Fv +25 % [mrad]", f"true_residual_tip_deflection_peak_friction_plus{round(100 * FRICTION_ERROR)}",
     1e3, ".2f"),
    ("compute [ms]", "compute_s", 1e3, ".2f"),
)


def markdown_table(comparison: Comparison) -> str:
    """The comparison as a markdown table, one row per planner, with a line on the move and the torque limit."""
    d = comparison.as_dict()
    head = (f"{d['angle_deg']:g} deg in {d['T']:g} s, {d['planning_modes']} planning modes, "
            f"{d['plant']['modes']}-mode plant with friction, encoder and noise, joint PD kp = {d['gains']['kp']:g} "
            f"N m/rad, kd = {d['gains']['kd']:g} N m s/rad. Torque limit of the runs {d['torque_max_used']:.3g} N m "
            f"({d['torque_max_note']})"
            + (f"; min time against {d['min_time_torque_max']:g} N m" if comparison.with_min_time else "")
            + ". Shapers designed for "
            f"the {d['shaper_design']['modes'].replace('_', '-')} modes "
            f"({', '.join(f'{f:.2f}' for f in d['shaper_design']['frequencies_hz'])} Hz).")
    lines = [head, "", "| planner | " + " | ".join(c[0] for c in _COLUMNS) + " |",
             "|---|" + "---:|" * len(_COLUMNS)]
    for name, p in d["planners"].items():
        cells = ["-" if p[key] is None else format(scale * p[key], fmt) for _, key, scale, fmt in _COLUMNS]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
