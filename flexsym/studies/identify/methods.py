"""`identify`: the modes of any record, by whichever of the three methods the record supports.

* **h1** (`frf`, `modal_fit`): Welch-averaged H1 and the continuous modal fit of eqs. (3)-(6); the
  method for long sweeps (the bench's 30 s at 4 kHz). It needs averaged segments long enough to
  resolve a lightly damped peak: at least H1_MIN_SEGMENT samples each, MIN_AVERAGES of them.
* **periodic** (`periodic`, `discrete.fit_frequency`): whole-period FRF at the excited lines, no
  leakage, noise per line from the period-to-period scatter; the sampled modal model fitted to the
  lines with those weights.
* **subspace** (`subspace`, `discrete.fit_time`): PO-MOESP poles over a range of orders, the
  stabilisation diagram and its automatic selection, then the output-error fit of the sampled
  modal model to the samples (transient included); for short and non-periodic records.

`method="auto"` takes periodic when the input is periodic (detected, or `period` given) and at
least two periods remain once the transient has decayed, else H1 when it can average enough, else
subspace; the result says which ran and why the others did not. The subspace step always runs
first on periodic records: its poles start the periodic fit, and, with them, the differences between
the periods say how many leading periods are transient (`_transient_periods`).

Outputs: theta_c, theta_t, tip_acc, kappa_K, or any column with `output_order` 0 (position-like)
or 2 (acceleration-like). Position-like outputs are differenced twice (the rigid drift goes).
`dphi0` and `J` are phi_i'(0) and the total inertia only for theta_c, the joint angle, whose
modal gains are phi_i'(0)^2 (eq. 6); for other outputs they are None with the reason.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import signal

from flexsym.errors import InputError
from flexsym.files.record import Record
from flexsym.model.arm import Arm
from flexsym.studies.dataquality import DataQuality, check_record
from flexsym.studies.identify.discrete import DiscreteModal, fit_frequency, fit_time
from flexsym.studies.identify.frf import (
    MIN_AVERAGES,
    estimate_frf,
    excited_band,
    find_resonances,
    output_order,
    segment_length,
)
from flexsym.studies.identify.modal_fit import ModalFit, fit_modes
from flexsym.studies.identify.periodic import PeriodicFrf, count_periods, detect_period, periodic_frf
from flexsym.studies.identify.subspace import Stabilisation, input_poles, moesp_poles, stabilisation

METHODS = ("auto", "h1", "periodic", "subspace")
H1_MIN_SEGMENT = 4096
"""Samples per Welch segment below which H1 is not used by auto: a mode at 5 % of Nyquist with zeta = 0.005
has a half-power width of 2.5e-4 fs, one bin of a 4000-sample segment; shorter segments smear it."""
EXCITED_DB = -30.0
"""The excited band: where the torque's (smoothed) spectrum is within 30 dB of its peak."""
OVERSAMPLING = 2.5
"""The subspace method decimates a record whose Nyquist frequency is more than this many times the band's top."""
MAX_MODEL_MODES_EXTRA = 8
"""The subspace diagram runs to order 2 (modes + 8): room for modes above the band and for noise, and enough
orders above the true one for MIN_STABLE_ORDERS."""


@dataclass(frozen=True)
class Identification:
    """The identified modes of one output of one record, and how they were obtained."""

    source: str
    output: str
    output_order: int  #: 0 position-like, 2 acceleration-like
    method: str  #: h1 | periodic | subspace
    not_run: dict[str, str]  #: why each other method did not run (or what it ran for)
    frequencies_hz: np.ndarray
    damping: np.ndarray  #: as the FRF shows it (theta_c with h1: structural, the base arm's Fv removed)
    frequencies_std: np.ndarray
    damping_std: np.ndarray
    dphi0: np.ndarray | None
    J: float | None
    dphi0_std: np.ndarray | None
    J_std: float | None
    null_reasons: dict[str, str]  #: key -> why it is None
    fit_rmse: float
    coherence_min: float | None
    snr_min: float  #: dB
    uncertainty_basis: str
    band_hz: tuple[float, float]
    sample_rate_hz: float
    modal_fit: ModalFit | None = None  #: h1
    model: DiscreteModal | None = None  #: periodic, subspace
    periodic: PeriodicFrf | None = None
    diagram: Stabilisation | None = None
    signals: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)  #: (u, y) as fitted
    data_quality: DataQuality | None = field(default=None, repr=False)  #: the record's (flexsym.studies.dataquality)

    @property
    def n_reported(self) -> int:
        return len(self.frequencies_hz)

    def response(self, f: np.ndarray) -> np.ndarray:
        """The identified model's FRF of the output as recorded, at f (Hz)."""
        return self.modal_fit.response(f) if self.modal_fit is not None else self.model.response(f)

    def as_dict(self) -> dict:
        """The JSON of `flexsym identify --json` (arrays as lists, None as null)."""

        def lst(x):
            return None if x is None else [float(v) for v in x]

        return {
            "method": self.method, "methods_not_run": dict(self.not_run), "output": self.output,
            "output_order": self.output_order,
            "frequencies_hz": lst(self.frequencies_hz), "damping": lst(self.damping), "dphi0": lst(self.dphi0),
            "J": None if self.J is None else float(self.J), "fit_rmse": float(self.fit_rmse),
            "coherence_min": None if self.coherence_min is None else float(self.coherence_min),
            "snr_min": float(self.snr_min),
            "uncertainty": {"frequencies_hz": lst(self.frequencies_std), "damping": lst(self.damping_std),
                            "dphi0": lst(self.dphi0_std), "J": None if self.J_std is None else float(self.J_std),
                            "basis": self.uncertainty_basis},
            "null_reasons": dict(self.null_reasons), "band_hz": [float(b) for b in self.band_hz],
            "period_samples": None if self.periodic is None else self.periodic.period,
            "periods_used": None if self.periodic is None else self.periodic.periods,
            "periods_dropped": None if self.periodic is None else self.periodic.dropped,
            "data_quality": None if self.data_quality is None else self.data_quality.as_dict(),
        }


def _sweep_band(record: Record) -> tuple[float | None, float | None]:
    """(f0, f1) of the sweep that made the record, if its metadata says (flexsym experiment sweep)."""
    controller = record.metadata.get("controller")
    design = controller.get("experiment") if isinstance(controller, dict) else None
    if isinstance(design, dict) and design.get("kind") == "sweep":
        f0, f1 = design.get("f0"), design.get("f1")
        if isinstance(f0, int | float) and isinstance(f1, int | float) and 0 < f0 < f1:
            return float(f0), float(f1)
    return None, None


def _order(record: Record, output: str, given: int | None) -> int:
    if given is not None:
        if given not in (0, 2):
            raise InputError(f"output_order: {given} is neither 0 (position-like) nor 2 (acceleration-like)")
        return given
    try:
        return output_order(record, output)
    except InputError:
        raise InputError(f"output: {output!r} is not a known output (theta_c, theta_t, tip_acc, kappa_K): "
                         "give --output-order 0 (position-like) or 2 (acceleration-like)") from None


def _signals(record: Record, output: str, order: int) -> tuple[np.ndarray, np.ndarray]:
    """(u, y) as fitted, means removed: a position differenced twice (frf notes), one sample shorter at each
    end, with the torque aligned to it."""
    y = record.column(output, needed_by=f"identify --output {output}")
    u = record.tau
    if order == 0:
        fs = record.sample_rate_hz
        y = (y[2:] - 2 * y[1:-1] + y[:-2]) * fs**2
        u = u[1:-1]
    return u - u.mean(), y - y.mean()


def _band(record: Record, u: np.ndarray, band: tuple[float | None, float | None]) -> tuple[float, float]:
    """The excited band within the requested one; refusals: above Nyquist, no torque energy in it."""
    fs = record.sample_rate_hz
    lo, hi = band
    if lo is not None and hi is not None and not 0 < lo < hi:
        raise InputError(f"band: need 0 < low < high, got {lo:g} {hi:g} Hz")
    if lo is not None and lo >= fs / 2:
        raise InputError(f"band: {lo:g} Hz is above the Nyquist frequency {fs / 2:g} Hz of {record.source}")
    if hi is not None and hi > fs / 2:
        raise InputError(f"band: {hi:g} Hz is above the Nyquist frequency {fs / 2:g} Hz of {record.source}")
    n = len(u)
    f = np.fft.rfftfreq(n, 1 / fs)
    P = np.abs(np.fft.rfft(u)) ** 2
    width = max(1, n // 256)
    P = np.convolve(P, np.ones(width) / width, mode="same")
    lo = max(lo if lo is not None else 0.0, 2 * fs / n)  # a record resolves nothing below two of its bins
    hi = hi if hi is not None else fs / 2
    inside = (f >= lo) & (f <= hi)
    if not inside.any() or P.max() == 0 or P[inside].max() < 1e-6 * P.max():
        raise InputError(f"{record.source}: the torque has no energy in {lo:.3g}-{hi:.3g} Hz "
                         f"(below -60 dB of its peak at {f[np.argmax(P)]:.3g} Hz): nothing to identify there")
    strong = np.flatnonzero(inside & (P >= P[inside].max() * 10 ** (EXCITED_DB / 10)))
    return float(f[strong[0]]), float(f[strong[-1]])


def _too_few(source: str, output: str, found: np.ndarray, band: tuple[float, float], requested: int,
             why: str) -> InputError:
    at = f" (at {', '.join(f'{x:.4g}' for x in found)} Hz)" if len(found) else ""
    return InputError(f"{source}: {why} {len(found)} mode(s) of {output} in the excited band "
                      f"{band[0]:.3g}-{band[1]:.3g} Hz{at}, {requested} requested: excite the band past the "
                      "missing mode(s), or ask for fewer")


def _subspace(u: np.ndarray, y: np.ndarray, dt: float, band: tuple[float, float], modes: int,
              source: str, output: str, differenced: bool) -> tuple[Stabilisation, DiscreteModal]:
    max_order = 2 * (modes + MAX_MODEL_MODES_EXTRA)
    orders = list(range(2, max_order + 1, 2))
    block_rows = min(max(max_order + 10, 30), len(u) // 8)
    if block_rows <= max_order:
        raise InputError(f"{source}: {len(u)} samples are too few for a subspace model of order {max_order}")
    poles = moesp_poles(u, y, orders, block_rows)
    diagram = stabilisation(poles, dt, band, input_poles(u, 2 * modes + 4, dt))
    if len(diagram.modes_hz) < modes:
        raise _too_few(source, output, diagram.modes_hz, band, modes, "the stabilisation diagram shows")
    return diagram, fit_time(u, y, diagram.modes_hz, diagram.modes_zeta, dt, differenced)


def _transient_periods(model: DiscreteModal, y: np.ndarray, period: int) -> int:
    """Leading periods to drop until every mode's transient is below the noise of one sample.

    In steady state every period is the same; a transient Re(c_i lambda_i^n) (n the sample, lambda_i
    the identified poles) makes the early periods differ from the last one:
    y_p[k] - y_last[k] = sum_i Re(c_i (lambda_i^(pL + k) - lambda_i^((m-1)L + k))), linear in c_i.
    A least-squares fit of those differences gives c_i and their standard errors, and the noise of
    one sample (the residual of a difference of two samples over sqrt 2). Conservatively, |c_i| plus
    two standard errors must have decayed below that noise at the first period kept.
    """
    m = len(y) // period
    blocks = y[: m * period].reshape(m, period)
    D = (blocks[:-1] - blocks[-1]).ravel()
    n = np.arange((m - 1) * period)
    last = (m - 1) * period + n % period
    cols = []
    for lam in model.poles:
        g = lam**n - lam**last
        cols += [g.real, -g.imag]
    A = np.column_stack(cols)
    coef, *_ = np.linalg.lstsq(A, D, rcond=None)
    resid = D - A @ coef
    s2 = float(resid @ resid) / max(len(D) - A.shape[1], 1)
    cov = np.linalg.pinv(A.T @ A) * s2
    noise = math.sqrt(s2 / 2)
    worst = 0
    for i, lam in enumerate(model.poles):
        c = abs(coef[2 * i] + 1j * coef[2 * i + 1]) + 2 * math.sqrt(cov[2 * i, 2 * i] + cov[2 * i + 1, 2 * i + 1])
        if c > noise:
            worst = max(worst, math.ceil(math.log(noise / c) / math.log(abs(lam)) / period))
    return worst


def _nearest(f_lines: np.ndarray, f: np.ndarray) -> np.ndarray:
    return np.array([int(np.argmin(np.abs(f_lines - fi))) for fi in f])


def _collocated(model: DiscreteModal, modes: int) -> tuple[np.ndarray | None, float | None, dict[str, str]]:
    r = model.continuous_residues()[:modes]
    reasons = {}
    dphi0 = np.sqrt(r) if np.all(r > 0) else None
    if dphi0 is None:
        reasons["dphi0"] = ("a modal gain of theta_c came out negative (" + ", ".join(f"{x:.3g}" for x in r)
                            + "): not a collocated output")
    dc = model.dc_gain_differenced()
    J = 1 / dc if dc > 0 else None
    if J is None:
        reasons["J"] = f"the low-frequency gain of the joint acceleration is {dc:.3g}, not 1/J > 0"
    return dphi0, J, reasons


def identify(record: Record, output: str = "theta_c", modes: int = 3, *, method: str = "auto",
             output_order: int | None = None, period: int | None = None,
             band: tuple[float, float] | None = None, fv: float = 0.0, arm: Arm | None = None,
             progress: Callable[[str], None] | None = None) -> Identification:
    """The first `modes` modes of torque -> `output` of a record (module notes for the methods).

    `period` (samples) overrides the detection of a periodic input; `band` (Hz) defaults to the
    sweep's f0..f1 from the record's metadata, else to all the record resolves, and within it to
    what the torque excites; `fv` is the joint viscous friction for the h1 theta_c model.
    Refusals (InputError naming the record or flag): unknown method or output, an output order
    that is not 0 or 2, a band above Nyquist or without torque energy, a period that does not
    divide the record or fewer than two periods (when `period` or `method="periodic"` asks for
    it), fewer resolved modes than requested.

    The record's data quality is checked first (`flexsym.studies.dataquality`, against the physical bounds of
    `arm`, the arm file it was taken on, if given): a broken channel the identification needs refuses it, another
    is left out with a warning; the result carries the report.

    Examples
    --------
    A 10 s frequency sweep on the simulated bench, then the modes it shows in the joint angle:

    >>> import numpy as np
    >>> import flexsym as fx
    >>> from flexsym.bench.plant import Bench
    >>> from flexsym.studies.identify.experiments import SweepDesign, run_profile, sweep_gains
    >>> arm = fx.preset("dma")
    >>> design = SweepDesign(f0=5.0, f1=80.0, duration=10.0, amplitude=0.15)
    >>> sweep = run_profile(Bench(arm, 8), design.profile(arm), sweep_gains(design), seed=3).to_record()
    >>> fit = fx.identify(sweep, output="theta_c", modes=3)
    >>> fit.method
    'h1'
    >>> np.round(fit.frequencies_hz, 1)  # Hz; the bench's arm has 14.2, 34.4, 69.4
    array([14.2, 34.4, 69.4])
    """
    quality = check_record(record, arm, required=("tau", output))
    for line in quality.warnings():
        (progress or (lambda _text: None))(line)
    return replace(_identify(quality.record, output, modes, method=method, output_order=output_order, period=period,
                             band=band, fv=fv, progress=progress), data_quality=quality)


def _identify(record: Record, output: str, modes: int, *, method: str, output_order: int | None,
              period: int | None, band: tuple[float, float] | None, fv: float,
              progress: Callable[[str], None] | None) -> Identification:
    say = progress or (lambda _text: None)
    if method not in METHODS:
        raise InputError(f"method: {method!r} is not one of {', '.join(METHODS)}")
    if not isinstance(modes, int | np.integer) or isinstance(modes, bool) or modes < 1:
        raise InputError(f"modes: need a positive number of modes, got {modes!r}")
    modes = int(modes)
    order = _order(record, output, output_order)
    u, y = _signals(record, output, order)
    differenced = order == 0
    fs = record.sample_rate_hz
    dt = 1 / fs
    requested = band if band is not None else _sweep_band(record)
    excited = _band(record, u, requested)
    not_run: dict[str, str] = {}

    # which methods the record supports
    periodic_reason = None
    if period is not None:
        count_periods(record.n_samples, int(period), record.source)
        L = int(period)
    else:
        L = detect_period(record.tau)
        if L is None:
            periodic_reason = "the torque is not periodic (no lag at which it repeats)"
        elif record.n_samples % L:
            periodic_reason = (f"the torque repeats every {L} samples, which does not divide the record of "
                               f"{record.n_samples}")
        elif record.n_samples // L < 2:
            periodic_reason = f"the record holds a single period of {L} samples"
    if method == "periodic" and periodic_reason:
        raise InputError(f"{record.source}: --method periodic: {periodic_reason}; give --period if it is periodic")
    nperseg = segment_length(record, requested[0]) if record.n_samples >= 8 else 0
    averages = (record.n_samples - 2 - nperseg) // max(nperseg // 2, 1) + 1 if nperseg else 0
    h1_reason = None
    if nperseg < H1_MIN_SEGMENT or averages < MIN_AVERAGES:
        h1_reason = (f"{record.n_samples} samples give Welch segments of {nperseg} samples "
                     f"({fs / max(nperseg, 1):.3g} Hz bins), fewer than {H1_MIN_SEGMENT} needed to resolve a lightly "
                     "damped peak without leakage")

    chosen = method
    if method == "auto":
        chosen = "periodic" if periodic_reason is None else ("h1" if h1_reason is None else "subspace")
    if chosen == "h1":
        return _h1(record, output, order, modes, requested, fv, periodic_reason, method, say)

    q = max(int(fs / 2 // (OVERSAMPLING * excited[1])), 1) if chosen == "subspace" else 1
    if q >= 2:
        # the same zero-phase FIR on u and y leaves u -> y unchanged in the band: a Hankel matrix of a few
        # dozen rows then spans the modes' periods, which at 4 kHz it would not (the poles crowd at z = 1)
        u, y = (signal.decimate(x, q, ftype="fir", zero_phase=True) for x in (u, y))
        say(f"  subspace: decimating {fs:g} Hz by {q} to {fs / q:.4g} Hz (band up to {excited[1]:.3g} Hz) ...")
    diagram, model = _subspace(u, y, q * dt, excited, modes, record.source, output, differenced)
    say(f"  {record.source} ({output}): {record.n_samples} samples at {fs:g} Hz, excited band "
        f"{excited[0]:.3g}-{excited[1]:.3g} Hz; stabilisation diagram: modes at "
        f"{', '.join(f'{x:.4g}' for x in diagram.modes_hz)} Hz; method {chosen}"
        + (" (auto)" if method == "auto" else "") + " ...")
    periodic = None
    if chosen == "periodic":
        m = record.n_samples // L
        # the differenced output is two samples short: continue it by one period at each end (steady state)
        uu, yy = (u, y) if not differenced else (
            np.concatenate([[u[L - 1]], u, [u[-L]]]), np.concatenate([[y[L - 1]], y, [y[-L]]]))
        drop = _transient_periods(model, yy, L)
        if m - drop < 2:
            why = (f"the differences between the {m} periods of {L} samples cannot rule out a transient in the "
                   f"first {drop} (a lightly damped mode rings for long), fewer than two steady periods remain")
            if method == "periodic":
                raise InputError(f"{record.source}: --method periodic: {why}")
            periodic_reason = why
            chosen = "h1" if h1_reason is None else "subspace"
            if chosen == "h1":
                return _h1(record, output, order, modes, requested, fv, periodic_reason, method, say)
        else:
            periodic = periodic_frf(uu, yy, L, drop, excited, fs, record.source)
            say(f"  periodic FRF: {periodic.periods} periods of {L} samples ({drop} dropped as transient), "
                f"{len(periodic.f)} excited lines; fitting {len(model.frequencies_hz)} modes ...")
            model = fit_frequency(periodic.f, periodic.H, periodic.sigma, model.frequencies_hz, model.damping, dt,
                                  differenced)

    if chosen == "subspace":
        not_run["periodic"] = periodic_reason or "not asked for (--method subspace)"
    else:
        not_run["subspace"] = "ran for the initial poles and the transient length; the periodic fit is reported"
    not_run["h1"] = h1_reason or ("the input is periodic: the whole-period FRF has no leakage"
                                  if chosen == "periodic" else "not asked for (--method subspace)")
    if len(model.frequencies_hz) < modes:
        raise _too_few(record.source, output, model.frequencies_hz, excited, modes, "the fit keeps")
    f_hz, zeta = model.frequencies_hz[:modes], model.damping[:modes]
    null_reasons: dict[str, str] = {}
    dphi0 = J = None
    if output == "theta_c":
        dphi0, J, null_reasons = _collocated(model, modes)
    else:
        null_reasons = _not_collocated(output)
    if periodic is not None:
        at = _nearest(periodic.f, f_hz)
        snr = float(10 * np.log10(np.min(periodic.snr[at])))
        coherence: float | None = float(np.min(periodic.coherence[at]))
        basis = "Jacobian of the line-noise-weighted fit (sigma_H from the period scatter)"
    else:
        residual_var = (model.rmse * np.std(y)) ** 2
        snr = float(10 * np.log10(max(np.var(y) - residual_var, 1e-300) / residual_var))
        coherence = None
        null_reasons["coherence_min"] = "the subspace method averages no spectra; snr_min is the whole record's"
        basis = "Jacobian of the output-error fit, white residuals assumed"
    null_reasons.setdefault("dphi0_std", "not propagated for the sampled modal model")
    return Identification(record.source, output, order, chosen, not_run, f_hz, zeta, model.frequencies_std[:modes],
                          model.damping_std[:modes], dphi0, J, None, None, null_reasons, model.rmse, coherence, snr,
                          basis, excited, fs, model=model, periodic=periodic, diagram=diagram, signals=(u, y))


def _not_collocated(output: str) -> dict[str, str]:
    why = (f"{output} is not the joint angle theta_c: its modal gains are products of the mode shapes at the "
           "sensor and at the joint, which one output cannot separate")
    return {"dphi0": why, "J": f"{output} does not carry the joint's rigid-body gain 1/J alone"}


def identify_modes(record: Record, output: str = "theta_c", modes: int = 3, *, fv: float = 0.0,
                   band: tuple[float, float] | None = None, order: int | None = None,
                   progress: Callable[[str], None] | None = None) -> ModalFit:
    """The first `modes` modes from the Welch H1 FRF torque -> `output` and the continuous modal fit (h1).

    `band` (Hz) defaults to the sweep's f0..f1 when the record's metadata names them, else to
    what the record resolves; within it only the frequencies the torque excites are used.
    `fv` is the joint viscous friction (N m s/rad) for the theta_c model (modal_fit notes).
    Refusals (InputError naming the record): the output column is absent; the record is too
    short for the band's lower edge; fewer than `modes` resonances with coherent energy in the
    excited band (a sweep that stops short of a mode, or a rest-to-rest slew, which by design
    puts no torque at the resonances).
    """
    lo, hi = band if band is not None else _sweep_band(record)
    if lo is not None and hi is not None and not 0 < lo < hi:
        raise InputError(f"band: need 0 < low < high, got {lo:g} {hi:g} Hz")
    record.column(output, needed_by=f"identify --output {output}")
    frf = estimate_frf(record, output, segment_length(record, lo), order=order)
    excited = excited_band(frf, lo, hi)
    peaks = find_resonances(frf, excited)
    if progress and len(peaks) >= modes:
        progress(f"  FRF of {output}: {frf.averages} averages, {frf.resolution_hz:.3g} Hz bins, band "
                 f"{excited[0]:.3g}-{excited[1]:.3g} Hz; fitting resonances at "
                 f"{', '.join(f'{p.f_hz:.4g}' for p in peaks)} Hz ...")
    return fit_modes(frf, peaks, excited, modes, fv)


def _h1(record: Record, output: str, order: int, modes: int, band: tuple[float | None, float | None], fv: float,
        periodic_reason: str | None, method: str, say: Callable[[str], None]) -> Identification:
    """Welch H1 and the continuous modal fit (the bench-sweep path), as an Identification."""
    fit = identify_modes(record, output, modes, fv=fv if output == "theta_c" else 0.0,
                         band=None if band == (None, None) else band, order=order, progress=say)
    not_run = {"periodic": periodic_reason or "not asked for (--method h1)",
               "subspace": "the record is long enough for averaged H1" if method == "auto" else
               "not asked for (--method h1)"}
    g2 = np.minimum(fit.coherence_at_modes, 1 - 1e-12)
    snr = float(10 * np.log10(np.min(g2 / (1 - g2))))
    reasons = {} if fit.collocated else _not_collocated(output)
    return Identification(record.source, output, order, "h1", not_run, fit.frequencies_hz, fit.damping,
                          fit.frequencies_std, fit.damping_std, fit.dphi0, fit.J, fit.dphi0_std, fit.J_std, reasons,
                          fit.fit_rmse, fit.coherence_min, snr, "Jacobian of the coherence-weighted fit", fit.band_hz,
                          record.sample_rate_hz, modal_fit=fit)
