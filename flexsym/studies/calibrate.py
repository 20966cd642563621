"""`calibrate`: from records of an arm to a certified recommendation (which planner, how fast).

Klipper's SHAPER_CALIBRATE reads accelerometer data, scores every input shaper and prints the one to use; this
does the same for a flexible arm, with the physical model in between and numbers a control engineer can check:

1. **Identify** the modes with their uncertainty. A sweep or periodic record goes to `identify` (its method
   chosen as `flexsym identify` chooses: h1, periodic or subspace), which gives the arm's modes directly; an
   ordinary rest-to-rest record goes to the free decay after each move (`studies.identify.free_decay`: the link rings
   with the joint held), whose clamped-hub modes are carried over to the arm's modes through the bench model
   (`free_decay.held_model`). A mode no record reveals keeps the calibrated arm's value with the prior standard
   deviation PRIOR_FREQ_STD (relative; 3 of them are the floor of the box).
2. **Diagnose** the declared arm against the records (`diagnose.diagnose`, its never-worse rule included) and
   take its augmented arm when it finds an effect; the physical ones (beam stiffness, link mass, hub inertia,
   tip payload) are folded into the arm's own parameters (`fold_effects`), the rest stay [effects] tables. When
   the diagnosis keeps nothing and the identified modes all sit off the model by more than their uncertainty
   and STIFFNESS_MIN, the identified value stands: EI is scaled to match them (the frequencies go with sqrt EI).
3. **Certify** every planner of the law table (`law_table`) over the uncertainty box (`Box`): every frequency
   x a common factor within the identified ratios +- SIGMAS standard deviations, at least +- FREQ_FLOOR;
   friction Fs, Fv x (1 +- FRICTION_BOX) on the bench while eq. (13) compensates the calibrated values; the tip
   payload over the given range (the plan is made for its lightest end: the robustness engine adds mass). A
   planner's time T is certified when, on every point of the certification grid (`Box.grid`: a little wider than
   the box, so that no corner of the box is on it), the true residual tip deflection after T
   (`batch.residual_peaks`) stays under the target, and its nominal feedforward (model torque + eq. 13) never
   exceeds the actuator's limit (the bench runs at that limit: a saturated command shows as residual too).
   The shortest such T: a coarse geometric scan of T up from the rigid body's bang-bang time (no plan can be
   faster with the actuator's torque: it fails unrun), then bisection inside the first bracket where the
   verdict changes from fail to pass, to BISECT_REL; no monotonicity is assumed beyond that bracket. Every
   (planner, T) is one task on the Dask engine of `flexsym.studies.robustness` (local process pool by default,
   a dask.distributed scheduler when given), planning included: the robust planners re-design at every T.
4. **Check** every certificate off its grid: CHECK_RANDOM random interior points of the box (seeded) on the
   engine, and full runs at the box's corners, which also give the applied torque; a planner whose command
   saturates there, or whose check fails, is tried at its next longer passing T (MAX_RETRIES times). The
   recommendation is the checked planner with the shortest T, the runner-up the next; every other planner says
   why it lost (slower, over the torque limit, not robust enough at any T scanned, failed its check, saturates).
   The recommended plan's robustness map (`robustness.robustness`) spans the box and half its width beyond.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from flexsym.bench.laws import LAWS, LawEntry, planner_law
from flexsym.bench.metrics import WINDOW
from flexsym.bench.plant import PLANT_MODES
from flexsym.errors import InputError, SolverError
from flexsym.files.record import Record
from flexsym.model.arm import Arm, Payload, stiffer
from flexsym.model.modal import ModalModel
from flexsym.model.modes import compute_modes
from flexsym.studies.compare import nominal_peaks, planner_task
from flexsym.studies.dataquality import check_records

TARGET_MRAD = 0.5  #: default worst-case true residual tip deflection after T, mrad
SIGMAS = 3.0  #: the box spans the identified values +- this many standard deviations ...
FREQ_FLOOR = 0.03  #: ... and at least +- this relative frequency error
PRIOR_FREQ_STD = 0.01  #: relative standard deviation stated for a mode no record reveals (SIGMAS x it = the floor)
FRICTION_BOX = 0.25  #: friction Fs, Fv x (1 +- this) on the bench
STIFFNESS_MIN = 0.005  #: identified frequencies off by less than this (relative) leave EI as it is
GRID = (5, 3, 2)  #: certification grid: points per axis (frequency, payload, friction) ...
GRID_BEYOND = 0.1  #: ... from this share of the axis' width beyond each edge of the box (`Box.grid`)
SCAN_POINTS = 6  #: coarse scan of T: this many values ...
SCAN_SPAN = 3.5  #: ... geometric from the rigid bang-bang time (excluded) to this many times it
BISECT_REL = 0.02  #: bisection stops when the bracket is this narrow relative to its upper end
CHECK_RANDOM = 8  #: random interior points of the check (besides the corners)
MAX_RETRIES = 2  #: a certificate that fails its check is tried at this many longer passing trials
MAP_GRID = (9, 5)  #: the recommended plan's robustness map: frequency factors x payloads


def law_table() -> tuple[LawEntry, ...]:
    """The planners to certify: every entry of the law table (`flexsym.bench.laws.LAWS`), in its order."""
    return tuple(LAWS.values())


# ---------------------------------------------------------------------------------------------------------------
# results


@dataclass(frozen=True)
class ModeEstimate:
    """One planning mode of the calibrated arm, with the uncertainty the box is made from."""

    index: int  #: 1-based
    frequency_hz: float  #: the calibrated arm's (beam model or its [modes] table)
    ratio: float  #: identified / calibrated frequency (1 where no record reveals the mode)
    ratio_std: float  #: its standard deviation (PRIOR_FREQ_STD where no record reveals it)
    damping: float  #: identified (the calibrated arm's where none)
    damping_std: float | None  #: None where no record reveals it
    source: str  #: what revealed it, or "prior: ..." with the reason

    @property
    def revealed(self) -> bool:
        """A record revealed the mode (else the prior stands)."""
        return self.damping_std is not None

    def as_dict(self) -> dict[str, Any]:
        lo, hi = self.ratio - SIGMAS * self.ratio_std, self.ratio + SIGMAS * self.ratio_std
        return {"mode": self.index, "frequency_hz": self.frequency_hz, "identified_hz": self.ratio * self.frequency_hz,
                "frequency_std_hz": self.ratio_std * self.frequency_hz,
                "frequency_ci_hz": [lo * self.frequency_hz, hi * self.frequency_hz], "ratio": self.ratio,
                "damping": self.damping, "damping_std": self.damping_std,
                "damping_ci": None if self.damping_std is None else
                [self.damping - SIGMAS * self.damping_std, self.damping + SIGMAS * self.damping_std],
                "source": self.source}


@dataclass(frozen=True)
class Box:
    """The uncertainty box the certificate holds over (module notes)."""

    freq: tuple[float, float]  #: common frequency factor, plant / calibrated model
    payload: tuple[float, float]  #: tip mass added to the planning arm's, kg
    friction: tuple[float, float]  #: factor on the bench's Fs, Fv

    def axes(self) -> tuple[tuple[float, float], ...]:
        return self.freq, self.payload, self.friction

    def grid(self, points: Sequence[int] = GRID) -> list[tuple[float, float, float]]:
        """The certification grid as (payload, freq, friction) variants: `points` values per axis spread evenly
        from GRID_BEYOND of the axis' width below its lower edge to as much above its upper edge (the payload not
        below 0; a zero-width axis: its one value), so that the box lies inside the grid and no corner of the
        box is a grid point."""
        axes = [_spread(lo, hi, n, floor) for (lo, hi), n, floor in
                zip(self.axes(), points, (0.0, 0.0, 0.0), strict=True)]
        return [(p, f, k) for f in axes[0] for p in axes[1] for k in axes[2]]

    def corners(self) -> list[tuple[float, float, float]]:
        axes = [sorted({lo, hi}) for lo, hi in self.axes()]
        return [(p, f, k) for f in axes[0] for p in axes[1] for k in axes[2]]

    def random(self, count: int, seed: int) -> list[tuple[float, float, float]]:
        rng = np.random.default_rng(seed)
        u = rng.uniform(size=(count, 3))
        (f0, f1), (p0, p1), (k0, k1) = self.axes()
        return [(p0 + b * (p1 - p0), f0 + a * (f1 - f0), k0 + c * (k1 - k0)) for a, b, c in u]

    def as_dict(self) -> dict[str, Any]:
        return {"frequency_factor": list(self.freq), "payload_added_kg": list(self.payload),
                "friction_factor": list(self.friction)}


def _spread(lo: float, hi: float, n: int, floor: float) -> list[float]:
    if hi <= lo:
        return [lo]
    pad = GRID_BEYOND * (hi - lo)
    return np.linspace(max(lo - pad, floor), hi + pad, n).tolist()


@dataclass(frozen=True)
class Trial:
    """One (planner, T) of the search: its worst case over the grid, or why it was not run."""

    T: float  #: s
    stage: str  #: scan | bisect
    worst: float | None  #: max true residual tip deflection over the grid, rad (None: not run)
    feedforward_peak: float | None  #: nominal model torque + eq. (13), N m (None: no plan)
    note: str = ""  #: why not run: over the torque limit, no plan at this T

    def passed(self, target: float) -> bool:
        return self.worst is not None and self.worst <= target


@dataclass(frozen=True)
class Certificate:
    """A planner's search and its result."""

    planner: str
    T: float | None  #: shortest certified T, s (None: none found)
    worst: float | None  #: worst case over the grid at T, rad
    feedforward_peak: float | None  #: at T, N m
    trials: tuple[Trial, ...]
    check_worst: float | None = None  #: worst case over the off-grid points at T, rad (None: not checked)
    check_points: int = 0
    peak_torque: float | None = None  #: max |applied torque| of the full runs at the box's corners, N m
    note: str = ""  #: what the check changed (a T lengthened because the command saturated at T)
    law: Any = field(default=None, repr=False)  #: the tracking law at T, once checked

    def as_dict(self, torque_max: float) -> dict[str, Any]:
        return {"T": self.T, "worst_case_residual": self.worst, "feedforward_peak": self.feedforward_peak,
                "torque_margin": None if self.feedforward_peak is None or self.T is None
                else torque_max - self.feedforward_peak,
                "check_worst_case_residual": self.check_worst, "check_points": self.check_points,
                "peak_torque_corners": self.peak_torque, "note": self.note,
                "trials": [{"T": t.T, "stage": t.stage, "worst_case_residual": t.worst,
                            "feedforward_peak": t.feedforward_peak, "note": t.note} for t in self.trials]}


@dataclass(frozen=True)
class Calibration:
    """What `calibrate` found and recommends (module notes); `as_dict` is `flexsym calibrate --json`."""

    declared: Arm
    arm: Arm  #: the calibrated arm (diagnosed effects folded in)
    planning_arm: Arm  #: the calibrated arm at the payload range's lightest end (what the plans are made for)
    diagnosis: dict[str, Any]
    modes: tuple[ModeEstimate, ...]
    identification: dict[str, Any]
    box: Box
    theta_i: float
    theta_f: float
    target: float  #: rad
    torque_max: float  #: N m
    certificates: dict[str, Certificate]
    recommended: str | None
    runner_up: str | None
    reasons: dict[str, str]  #: planner -> why it lost
    corner_peak_torque: float | None  #: max |applied torque| of the recommended plan at the box's corners, N m
    robustness_map: Any = field(default=None, repr=False)  #: xarray Dataset of the recommended plan
    laws: dict[str, Any] = field(default_factory=dict, repr=False)  #: planner -> its TrackingLaw at its T
    elapsed_s: float = 0.0
    stages_s: dict[str, float] = field(default_factory=dict)

    @property
    def law(self) -> Any:
        """The recommended planner's tracking law at its certified T (None if nothing is certified)."""
        return self.laws.get(self.recommended) if self.recommended else None

    def as_dict(self) -> dict[str, Any]:
        rec = self.certificates.get(self.recommended) if self.recommended else None
        run = self.certificates.get(self.runner_up) if self.runner_up else None
        return {
            "planner": self.recommended, "T": rec.T if rec else None,
            "worst_case_residual": rec.worst if rec else None,
            "check_worst_case_residual": rec.check_worst if rec else None,
            "target": self.target, "angle_deg": math.degrees(self.theta_f - self.theta_i),
            "theta_i": self.theta_i, "theta_f": self.theta_f,
            "feedforward_peak": rec.feedforward_peak if rec else None,
            "peak_torque_corners": self.corner_peak_torque, "torque_max": self.torque_max,
            "torque_margin": None if self.corner_peak_torque is None else self.torque_max - self.corner_peak_torque,
            "runner_up": None if run is None else {"planner": self.runner_up, "T": run.T,
                                                   "worst_case_residual": run.worst},
            "why_not": dict(self.reasons),
            "box": self.box.as_dict(), "modes": [m.as_dict() for m in self.modes],
            "identification": self.identification, "diagnosis": self.diagnosis,
            "calibrated_arm": {"name": self.arm.name, "EI": self.arm.beam.EI, "rho": self.arm.beam.rho,
                               "J0": self.arm.J0, "payload_kg": self.arm.payload.Mp,
                               "EI_over_declared": self.arm.beam.EI / self.declared.beam.EI,
                               "effects": dict(self.arm.effects)},
            "planners": {n: c.as_dict(self.torque_max) for n, c in self.certificates.items()},
            "elapsed_s": self.elapsed_s, "stages_s": dict(self.stages_s),
        }


# ---------------------------------------------------------------------------------------------------------------
# 1-2: identification and diagnosis


_FOLDED = {"beam_stiffness", "link_mass", "hub_inertia", "tip_payload"}


def fold_effects(arm: Arm) -> Arm:
    """The arm with its physical [effects] (beam_stiffness, link_mass, hub_inertia, tip_payload) folded into its
    own parameters (EI, rho, J0, the payload), the others left as tables; the beam model then gives the modes
    the effects describe (`effects._rebuilt`: identified frequencies scale with them)."""
    out = arm
    effects = dict(arm.effects)
    for name in [n for n in effects if n in _FOLDED]:
        v = effects.pop(name)
        if name == "beam_stiffness":
            out = stiffer(out, v["factor"])
        elif name == "link_mass":
            # rho x f: the frequencies go as 1/sqrt(rho); identified ones are scaled as the beam model's move
            moved = replace(out, beam=replace(out.beam, rho=out.beam.rho * v["factor"]))
            out = _rescaled(out, moved)
        elif name == "hub_inertia":
            out = _rescaled(out, replace(out, J0=out.J0 * v["factor"]))
        else:
            p = out.payload
            out = _rescaled(out, replace(out, payload=Payload(p.Mp + v["Mp"], p.Jp + v.get("Jp", 0.0))))
    return replace(out, effects=effects)


def _rescaled(before: Arm, after: Arm) -> Arm:
    """`after` with the identified frequencies of `before` (if any) moved as the beam model's move."""
    m = before.modes
    if m.frequencies_hz is None:
        return after
    plain = replace(m, frequencies_hz=None, dphi0=None)
    f0 = compute_modes(replace(before, modes=plain)).frequencies_hz
    f1 = compute_modes(replace(after, modes=plain)).frequencies_hz
    k = len(m.frequencies_hz)
    return replace(after, modes=replace(m, frequencies_hz=tuple(float(f * b / a) for f, a, b in
                                                                zip(m.frequencies_hz, f0[:k], f1[:k], strict=True))))


def _is_excitation(record: Record) -> bool:
    """A sweep (its metadata says) or a periodic torque: the records `identify` reads the arm's modes from."""
    from flexsym.studies.identify.methods import _sweep_band
    from flexsym.studies.identify.periodic import detect_period

    return _sweep_band(record) != (None, None) or detect_period(record.tau) is not None


def _identify(records: Sequence[Record], arm: Arm, say: Callable[[str], None]
              ) -> tuple[list[list[tuple[float, float, float, float, str]]], dict[str, Any]]:
    """Per planning mode, the estimates (ratio, ratio_std, damping, damping_std, source) the records give."""
    from flexsym.studies.identify import identify
    from flexsym.studies.identify.free_decay import free_decay, held_model

    n = arm.modes.count
    per: list[list[tuple[float, float, float, float, str]]] = [[] for _ in range(n)]
    report: dict[str, Any] = {"records": {}}
    f_cal = compute_modes(arm).frequencies_hz
    slews = []
    for rec in records:
        if not _is_excitation(rec):
            slews.append(rec)
            continue
        try:
            ident = identify(rec, "theta_c", n, fv=arm.friction.Fv, progress=say)
        except InputError as exc:  # then its rests may still ring: the free decay tries it
            report["records"][rec.source] = {"method": "identify", "revealed": [], "why_not": str(exc)}
            slews.append(rec)
            continue
        for i in range(min(n, ident.n_reported)):
            per[i].append((float(ident.frequencies_hz[i] / f_cal[i]), float(ident.frequencies_std[i] / f_cal[i]),
                           float(ident.damping[i]), float(ident.damping_std[i]), f"{rec.source} ({ident.method})"))
        report["records"][rec.source] = {"method": ident.method, "revealed": list(range(1, ident.n_reported + 1))}
    if slews:
        stuck = held_model(arm)
        band = (0.5 * stuck.clamped_hz[0], 1.3 * stuck.clamped_hz[n])
        try:
            decay = free_decay(slews, band, progress=say)
        except InputError as exc:
            for rec in slews:
                report["records"].setdefault(rec.source, {"method": "free_decay", "revealed": [], "why_not": str(exc)})
            decay = None
        if decay is not None:
            mapped = stuck.carry_over(decay)
            for i, est in enumerate(mapped[:n]):
                if est is not None:
                    per[i].append((*est, "free decay after the moves"))
            report["free_decay"] = decay.as_dict()
            revealed = [i + 1 for i, e in enumerate(mapped[:n]) if e is not None]
            for rec in slews:
                used = any(w.source == rec.source for w in decay.windows)
                if used or rec.source not in report["records"]:
                    report["records"][rec.source] = {
                        "method": "free_decay", "revealed": revealed if used else [],
                        **({} if used else {"why_not": decay.not_revealed.get(rec.source)})}
    return per, report


def _combine(arm: Arm, per: list[list[tuple[float, float, float, float, str]]], prior: str) -> tuple[ModeEstimate, ...]:
    """Inverse-variance means of each mode's estimates; a mode without any keeps the prior (module notes)."""
    f = compute_modes(arm).frequencies_hz
    zeta = compute_modes(arm).zeta
    out = []
    for i, ests in enumerate(per):
        if not ests:
            out.append(ModeEstimate(i + 1, float(f[i]), 1.0, PRIOR_FREQ_STD, float(zeta[i]), None,
                                    f"prior: {prior}, no record reveals it (relative std {PRIOR_FREQ_STD:g} stated)"))
            continue
        r = np.array([e[0] for e in ests])
        s = np.maximum(np.array([e[1] for e in ests]), 1e-12)
        w = 1 / s**2
        z = np.array([e[2] for e in ests])
        zs = np.maximum(np.array([e[3] for e in ests]), 1e-12)
        wz = 1 / zs**2
        out.append(ModeEstimate(i + 1, float(f[i]), float(np.sum(w * r) / np.sum(w)), float(1 / math.sqrt(np.sum(w))),
                                float(np.sum(wz * z) / np.sum(wz)), float(1 / math.sqrt(np.sum(wz))),
                                "; ".join(e[4] for e in ests)))
    return tuple(out)


def _stiffness_from_modes(modes: Sequence[ModeEstimate]) -> float | None:
    """EI factor the identified modes ask for (mean ratio squared), if they all agree it is off (module notes)."""
    revealed = [m for m in modes if m.revealed]
    if not revealed:
        return None
    r = np.array([m.ratio for m in revealed])
    w = 1 / np.array([m.ratio_std for m in revealed]) ** 2
    mean, std = float(np.sum(w * r) / np.sum(w)), float(1 / math.sqrt(np.sum(w)))
    same_side = bool(np.all(r > 1) or np.all(r < 1))
    if same_side and abs(mean - 1) > max(SIGMAS * std, STIFFNESS_MIN):
        return mean**2
    return None


def uncertainty_box(modes: Sequence[ModeEstimate], payload_range: tuple[float, float] | None) -> Box:
    """The box of the module notes from the mode estimates and the payload range (absolute tip mass, kg)."""
    lo = min([1 - FREQ_FLOOR] + [m.ratio - SIGMAS * m.ratio_std for m in modes])
    hi = max([1 + FREQ_FLOOR] + [m.ratio + SIGMAS * m.ratio_std for m in modes])
    pay = (0.0, 0.0) if payload_range is None else (0.0, payload_range[1] - payload_range[0])
    return Box((lo, hi), pay, (1 - FRICTION_BOX, 1 + FRICTION_BOX))


# ---------------------------------------------------------------------------------------------------------------
# 3: certification on the Dask engine


@dataclass(frozen=True)
class _Setting:
    """What every certification task needs (it plans, then runs its variants)."""

    arm: Arm  #: the planning arm
    theta_i: float
    theta_f: float
    torque_max: float
    plant_modes: int
    window: float
    seed: int


_Point = tuple[float, float, float]  #: (added payload kg, frequency factor, friction factor)


@dataclass(frozen=True)
class _Result:
    """What one task sends back."""

    peak: float | None  #: nominal feedforward peak, N m (None: no plan)
    metrics: np.ndarray | None = None  #: (variants, 2) as `batch.residual_peaks` (None: not run)
    note: str = ""  #: why not run
    corners: tuple[float, float] | None = None  #: (worst true residual, max |applied torque|) at the corners
    law: Any = None  #: the tracking law, when corners were run (the check: the recommendation keeps it)


def _one(setting: _Setting, name: str, T: float, variants: Sequence[_Point], corners: Sequence[_Point] = ()
         ) -> _Result:
    """One task: plan `name` for T on the planning arm and, unless its nominal feedforward exceeds the limit, run
    it on the variants (the robustness engine's batch) and on the corners (full batched runs, which keep the
    applied torque)."""
    from threadpoolctl import threadpool_limits

    from flexsym.bench.controllers import LawController
    from flexsym.studies.robustness import _Job, _outcomes

    s = setting
    rate = s.arm.sensors.sample_rate_hz
    with threadpool_limits(limits=1, user_api="blas"):
        try:
            move = planner_task(s.arm, T, s.theta_f, s.theta_i, planners=(name,), plant_modes=s.plant_modes,
                                torque_max=s.torque_max, window=s.window)
            law = planner_law(name, move)
        except (InputError, SolverError) as exc:  # this planner cannot plan this move
            return _Result(None, note=f"no plan: {exc}")
        peak = nominal_peaks(law, rate)[1]
        if peak > s.torque_max:
            return _Result(peak, note=f"feedforward {peak:.3g} N m over the limit {s.torque_max:g} N m")
        controller = LawController(replace(law, torque_max=s.torque_max), rate, name=name)
        job = _Job(s.arm, (controller,), s.plant_modes, s.torque_max, s.theta_i, s.window, s.seed)
        metrics = _outcomes(job, list(variants))[:, 0, :]
        if not corners:
            return _Result(peak, metrics)
        return _Result(peak, metrics, corners=_corner_runs(s, controller, corners), law=law)


def _corner_runs(s: _Setting, controller: Any, corners: Sequence[_Point]) -> tuple[float, float]:
    """(worst true residual after T, max |applied torque|) of full runs at the corners, in one batch."""
    from flexsym.bench.batch import iter_batch
    from flexsym.bench.experiment import true_residual_tip_deflection
    from flexsym.bench.plant import Bench
    from flexsym.studies.robustness import variant_effects

    benches = [Bench(s.arm, s.plant_modes, torque_max=s.torque_max, effects=variant_effects(p, f, k))
               for p, f, k in corners]
    T = controller.law.T
    worst = peak = 0.0
    for run in iter_batch(benches, [controller] * len(benches), T + s.window, theta0=s.theta_i, seed=s.seed):
        worst = max(worst, true_residual_tip_deflection(run, T))
        peak = max(peak, float(np.max(np.abs(run.tau))))
    return worst, peak


def _run_tasks(setting: _Setting, jobs: Sequence[tuple[str, float, Sequence[_Point]]], scheduler: str | None,
               say: Callable[[str], None], label: str, corners: Sequence[_Point] = ()
               ) -> list[_Result]:
    """The (planner, T, variants) jobs as Dask tasks on the robustness engine's scheduler."""
    import dask

    from flexsym.studies.robustness import _compute

    shared = dask.delayed(setting, traverse=False)
    tasks = [dask.delayed(_one, pure=False)(shared, name, T, list(v), list(corners)) for name, T, v in jobs]
    start = time.perf_counter()
    last = [0.0]

    def progress(done: int, total: int) -> None:
        now = time.perf_counter()
        if done == total or now - last[0] > 5:
            last[0] = now
            say(f"  {label}: {done}/{total} tasks ({now - start:.0f} s)")

    with dask.config.set({"chunksize": 1}):  # tasks of seconds each, of very different lengths: one at a time
        return _compute(tasks, scheduler, progress)


def bang_bang_time(arm: Arm, theta_i: float, theta_f: float, torque_max: float) -> float:
    """2 sqrt(J |angle| / torque_max): the rigid body's shortest move with |tau| <= torque_max (eq. (3), J theta'' =
    tau, bang-bang). No plan within the limit is faster: every planner fails there, unrun."""
    return 2 * math.sqrt(ModalModel(compute_modes(arm)).J * abs(theta_f - theta_i) / torque_max)


def scan_times(arm: Arm, theta_i: float, theta_f: float, torque_max: float) -> list[float]:
    """The coarse scan of T: SCAN_POINTS values geometric from the bang-bang time (excluded) to SCAN_SPAN times it,
    on the control ticks."""
    T0 = bang_bang_time(arm, theta_i, theta_f, torque_max)
    rate = arm.sensors.sample_rate_hz
    return [on_ticks(T0 * SCAN_SPAN ** (k / SCAN_POINTS), rate) for k in range(1, SCAN_POINTS + 1)]


def on_ticks(T: float, rate_hz: float) -> float:
    """T rounded up to the control ticks: the batched bench runs whole ticks, and the OCP's grid then ends at T."""
    return math.ceil(T * rate_hz - 1e-6) / rate_hz


def _trial(T: float, stage: str, result: _Result) -> Trial:
    worst = None if result.metrics is None else float(np.max(result.metrics[:, 0]))
    return Trial(T, stage, worst, result.peak, result.note)


def certify(setting: _Setting, planners: Sequence[str], box: Box, target: float, *, scheduler: str | None = None,
            progress: Callable[[str], None] | None = None) -> dict[str, Certificate]:
    """Each planner's shortest certified T over the box's grid (module notes, step 3)."""
    say = progress or (lambda _text: None)
    grid = box.grid()
    rate = setting.arm.sensors.sample_rate_hz
    times = scan_times(setting.arm, setting.theta_i, setting.theta_f, setting.torque_max)
    say(f"certifying {len(planners)} planners over {len(grid)} grid points: scan of T at "
        f"{', '.join(f'{t:.3g}' for t in times)} s ...")
    # T by T, every planner: the local pool hands tasks out in chunks, and a chunk of one robust planner's
    # re-designs alone would keep one worker busy long after the other is done
    results = _run_tasks(setting, [(n, T, grid) for T in times for n in planners], scheduler, say, "scan")
    trials = {n: [_trial(T, "scan", results[k * len(planners) + i]) for k, T in enumerate(times)]
              for i, n in enumerate(planners)}
    brackets: dict[str, tuple[float, float]] = {}
    for n in planners:
        ok = [t.passed(target) for t in trials[n]]
        if any(ok):
            first = ok.index(True)
            brackets[n] = (times[first - 1] if first else bang_bang_time(setting.arm, setting.theta_i,
                                                                         setting.theta_f, setting.torque_max),
                           times[first])
    while brackets:
        mids = {n: on_ticks(math.sqrt(lo * hi), rate) for n, (lo, hi) in brackets.items()}
        res = _run_tasks(setting, [(n, mids[n], grid) for n in brackets], scheduler, say, "bisection")
        for (n, (lo, hi)), r in zip(list(brackets.items()), res, strict=True):
            t = _trial(mids[n], "bisect", r)
            trials[n].append(t)
            lo, hi = (lo, mids[n]) if t.passed(target) else (mids[n], hi)
            brackets[n] = (lo, hi)
        brackets = {n: b for n, b in brackets.items() if b[1] - b[0] > max(BISECT_REL * b[1], 2 / rate)}
    out = {}
    for n in planners:
        passing = sorted((t for t in trials[n] if t.passed(target)), key=lambda t: t.T)
        best = passing[0] if passing else None
        out[n] = Certificate(n, best.T if best else None, best.worst if best else None,
                             best.feedforward_peak if best else None, tuple(sorted(trials[n], key=lambda t: t.T)))
    return out


def check(setting: _Setting, certs: dict[str, Certificate], box: Box, target: float, *, scheduler: str | None = None,
          progress: Callable[[str], None] | None = None) -> tuple[dict[str, Certificate], list[str]]:
    """Each certificate checked off its grid (module notes, step 4): CHECK_RANDOM random interior points of the box
    on the engine, and full runs at its corners, which also give the applied torque; all certified planners at
    once. A planner whose command saturates at its T, or whose check fails, is tried again at its next longer
    passing trial, up to MAX_RETRIES times. Returns the checked certificates and the planners that hold, fastest
    first."""
    say = progress or (lambda _text: None)
    out = dict(certs)
    points, corners = box.random(CHECK_RANDOM, setting.seed), box.corners()
    pending = {c.planner: (c.T, "") for c in certs.values() if c.T is not None}
    if pending:
        say(f"checking {len(pending)} certificates off the grid: {CHECK_RANDOM} random interior points and full runs "
            f"at the box's {len(corners)} corners each ...")
    for attempt in range(MAX_RETRIES + 1):
        if not pending:
            break
        names = list(pending)
        res = _run_tasks(setting, [(n, pending[n][0], points) for n in names], scheduler, say, "check", corners)
        retry = {}
        for n, r in zip(names, res, strict=True):
            T, note = pending[n]
            trial = next(t for t in out[n].trials if t.T == T)
            if r.metrics is None or r.corners is None:
                out[n] = replace(out[n], check_worst=None, note=note or r.note)
                continue
            worst, peak = max(float(np.max(r.metrics[:, 0])), r.corners[0]), r.corners[1]
            out[n] = replace(out[n], T=T, worst=trial.worst, feedforward_peak=trial.feedforward_peak,
                             check_worst=worst, check_points=len(points) + len(corners), peak_torque=peak, note=note,
                             law=r.law)
            ok = worst <= target and peak < setting.torque_max
            say(f"  {n} at T = {T:.4g} s: worst {1e3 * worst:.3g} mrad off the grid, peak torque {peak:.3g} N m"
                + ("" if ok else " (fails)"))
            longer = sorted(t.T for t in out[n].trials if t.passed(target) and t.T > T)
            if not ok and longer and attempt < MAX_RETRIES:
                why = "command saturates" if peak >= setting.torque_max else "check fails"
                retry[n] = (longer[0], f"lengthened from {certs[n].T:.4g} s: the {why} there")
        pending = retry
    held = sorted((c for c in out.values() if c.check_worst is not None and c.check_worst <= target
                   and c.peak_torque is not None and c.peak_torque < setting.torque_max), key=lambda c: c.T)
    return out, [c.planner for c in held]


def _reasons(certs: dict[str, Certificate], target: float, torque_max: float, recommended: str | None
             ) -> dict[str, str]:
    best = certs[recommended] if recommended else None
    out = {}
    for n, c in certs.items():
        if n == recommended:
            continue
        if c.T is None:
            ran = [t for t in c.trials if t.worst is not None]
            over = [t for t in c.trials if t.note.startswith("feedforward")]
            if not ran and over:
                least = min(t.feedforward_peak for t in over)
                out[n] = (f"over the torque limit at every T scanned (feedforward {least:.3g} N m at best, up to "
                          f"T = {max(t.T for t in over):.3g} s)")
            elif ran:
                b = min(ran, key=lambda t: t.worst)
                out[n] = (f"not robust enough: the worst case over the box stays above {1e3 * target:g} mrad at "
                          f"every T scanned (best {1e3 * b.worst:.3g} mrad at T = {b.T:.3g} s)")
            else:
                out[n] = "no plan at any T scanned: " + (c.trials[0].note if c.trials else "")
        elif c.peak_torque is not None and c.peak_torque >= torque_max:
            out[n] = (f"certified at T = {c.T:.4g} s on the grid, but its command saturates at the box's corners "
                      f"(peak {c.peak_torque:.3g} N m, limit {torque_max:g} N m)")
        elif c.check_worst is not None and c.check_worst > target:
            out[n] = (f"certified at T = {c.T:.4g} s on the grid, but the check off the grid finds "
                      f"{1e3 * c.check_worst:.3g} mrad > {1e3 * target:g} mrad")
        elif best is not None:
            out[n] = f"slower: certified at T = {c.T:.4g} s against {best.T:.4g} s for {recommended}"
    return out


# ---------------------------------------------------------------------------------------------------------------
# the whole


def calibrate(records: Sequence[Record], arm: Arm, angle: float, *, theta_i: float = 0.0,
              payload_range: tuple[float, float] | None = None, target_mrad: float = TARGET_MRAD,
              planners: Sequence[str] | None = None, diagnose_effects: Sequence[str] | None = None,
              plant_modes: int = PLANT_MODES, window: float = WINDOW, seed: int = 0, scheduler: str | None = None,
              progress: Callable[[str], None] | None = None) -> Calibration:
    """Records of `arm` -> the calibrated arm, every planner certified for the move theta_i -> theta_i + angle
    (rad) over the uncertainty box, and the recommendation (module notes). payload_range: (min, max) tip mass the
    arm may carry, kg, absolute; target_mrad: the worst-case true residual tip deflection after T; planners:
    default the whole law table. InputError for records that cannot be used (the diagnosis' refusals), a bad
    angle, range or target, or an unknown planner."""
    from flexsym.studies.diagnose import as_dict as diagnosis_dict
    from flexsym.studies.diagnose import diagnose

    say = progress or (lambda _text: None)
    start = time.perf_counter()
    stages: dict[str, float] = {}
    if not records:
        raise InputError("records: at least one record is needed")
    if not (math.isfinite(angle) and angle != 0):
        raise InputError(f"theta_f: the move's angle must be finite and non-zero, got {angle!r}")
    if not (math.isfinite(target_mrad) and target_mrad > 0):
        raise InputError(f"target_mrad: must be a finite number > 0, got {target_mrad!r}")
    if payload_range is not None:
        lo, hi = payload_range
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo <= hi):
            raise InputError(f"payload_range: need 0 <= MIN <= MAX kg, got {lo!r}:{hi!r}")
    if arm.joint is not None:
        raise InputError(f"arm '{arm.name}': calibrate takes a rigid joint; this arm file has a [joint] (elastic), "
                         "whose held-joint modes the free decay does not model")
    table = {e.name: e for e in law_table()}
    names = tuple(table) if planners is None else tuple(planners)
    for n in names:
        if n not in table:
            raise InputError(f"planners: unknown planner '{n}' (the law table: {', '.join(table)})")

    # the data-quality checks first (flexsym.studies.dataquality): a broken channel the calibration needs refuses
    # the record, another is left out of every stage with a warning
    records = [q.record for q in check_records(records, arm, required=("tau", "theta_c"), warn=say)]
    say(f"calibrate: {len(records)} record(s) of '{arm.name}'; diagnosing ...")
    t0 = time.perf_counter()
    diag = diagnose(records, arm, effects=diagnose_effects, experiment=False, progress=say)
    stages["diagnose_s"] = time.perf_counter() - t0
    d = diagnosis_dict(diag)
    diagnosis = {"effect": d["effect"], "parameters": d["parameters"], "error_before": d["error_before"],
                 "error_after": d["error_after"], "rejected": d["rejected"]}
    found = diag.augmented.effects != arm.effects  # the diagnosis' answer is in its augmented arm alone
    calibrated = fold_effects(diag.augmented)
    prior = f"the diagnosed arm ({d['effect']})" if found else "the declared arm (the diagnosis keeps none)"

    say("identifying the modes ...")
    t0 = time.perf_counter()
    per, ident = _identify(records, calibrated, say)
    modes = _combine(calibrated, per, prior)
    k = None if found else _stiffness_from_modes(modes)
    if k is not None:
        say(f"  the identified modes ask for EI x {k:.4g}: the identified value stands")
        calibrated = stiffer(calibrated, k)
        modes = tuple(replace(m, frequency_hz=m.frequency_hz * math.sqrt(k), ratio=m.ratio / math.sqrt(k),
                              ratio_std=m.ratio_std / math.sqrt(k)) for m in modes)
        ident["stiffness_from_modes"] = k
    calibrated = replace(calibrated, name=f"{arm.name}, calibrated")
    stages["identify_s"] = time.perf_counter() - t0
    box = uncertainty_box(modes, payload_range)
    planning = calibrated if payload_range is None else replace(
        calibrated, payload=Payload(payload_range[0], calibrated.payload.Jp))
    torque_max = planning.actuator.torque_max
    setting = _Setting(planning, theta_i, theta_i + angle, torque_max, plant_modes, window, seed)
    target = 1e-3 * target_mrad

    from flexsym.bench.kernel import compiled_ticks

    compiled_ticks()  # once, here: the local pool's workers are forked from this process and inherit it
    t0 = time.perf_counter()
    certs = certify(setting, names, box, target, scheduler=scheduler, progress=say)
    stages["certify_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    certs, held = check(setting, certs, box, target, scheduler=scheduler, progress=say)
    stages["check_s"] = time.perf_counter() - t0
    recommended = held[0] if held else None
    runner_up = held[1] if len(held) > 1 else None
    reasons = _reasons(certs, target, torque_max, recommended)
    laws: dict[str, Any] = {}
    ds = None
    t0 = time.perf_counter()
    if recommended:
        c = certs[recommended]
        say(f"recommended: {recommended} at T = {c.T:.4g} s; its robustness map ...")
        laws[recommended] = c.law
        ds = _map(planning, recommended, c.T, theta_i + angle, theta_i, box, plant_modes, window, seed, torque_max,
                  scheduler)
    stages["recommend_s"] = time.perf_counter() - t0
    peak = certs[recommended].peak_torque if recommended else None
    return Calibration(arm, calibrated, planning, diagnosis, modes, ident, box, theta_i, theta_i + angle, target,
                       torque_max, certs, recommended, runner_up, reasons, peak, ds, laws,
                       time.perf_counter() - start, stages)


def _map(arm: Arm, planner: str, T: float, theta_f: float, theta_i: float, box: Box, plant_modes: int, window: float,
         seed: int, torque_max: float, scheduler: str | None) -> Any:
    """The recommended plan's robustness map over the box, widened by half its frequency width on each side."""
    from flexsym.studies.robustness import robustness

    lo, hi = box.freq
    pad = 0.5 * (hi - lo)
    freqs = np.linspace(lo - pad, hi + pad, MAP_GRID[0]).tolist()
    pays = np.linspace(*box.payload, MAP_GRID[1]).tolist() if box.payload[1] > 0 else [0.0]
    return robustness(arm, T, theta_f, theta_i, planners=(planner,), freq_factors=freqs, payloads=pays,
                      plant_modes=plant_modes, torque_max=torque_max, window=window, seed=seed,
                      scheduler=scheduler)


def plan_table(law: Any, rate_hz: float) -> tuple[list[str], np.ndarray]:
    """The law's references on the control ticks of [0, T] as the columns `flexsym plan --out` writes for them:
    t, tau_d (the model feedforward: eq. (11), an OCP's torque, or J y_s'' of a shaped move), theta_c_ref,
    theta_c_dot_ref."""
    t = np.arange(int(math.ceil(law.T * rate_hz - 1e-9)) + 1) / rate_hz
    r = law.reference(t)
    return ["t", "tau_d", "theta_c_ref", "theta_c_dot_ref"], np.column_stack([t, r.tau_model, r.theta_c, r.dtheta_c])
