"""Identification from experiments (paper, Sect. 4): sweep -> FRF -> modes, constant speeds -> friction.

The stages, one module each:

* `experiments`: the sweep and the friction ladder, and the joint loop that plays them on the
  simulated bench (or exports them for a real one);
* `frf`: H1 with Welch averaging and coherence, the excited band, resonance peaks;
* `modal_fit`: eqs. (3)-(6) fitted in the frequency domain (phi_i'(0), J for theta_c; generic
  residues otherwise);
* `friction`: Fs, Fv by linear regression of the steady torque against speed.

This module strings them together for a record and writes the identified arm file.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

from flexsym.arm import Arm, Friction, ModesSpec
from flexsym.errors import InputError
from flexsym.identify.frf import Frf, estimate_frf, excited_band, find_resonances, segment_length
from flexsym.identify.friction import FrictionFit, identify_friction
from flexsym.identify.modal_fit import ModalFit, fit_modes
from flexsym.record import Record

__all__ = ["FrictionFit", "Frf", "ModalFit", "identified_arm", "identify_friction", "identify_modes",
           "with_friction"]


def _sweep_band(record: Record) -> tuple[float | None, float | None]:
    """(f0, f1) of the sweep that made the record, if its metadata says (flexsym experiment sweep)."""
    controller = record.metadata.get("controller")
    design = controller.get("experiment") if isinstance(controller, dict) else None
    if isinstance(design, dict) and design.get("kind") == "sweep":
        f0, f1 = design.get("f0"), design.get("f1")
        if isinstance(f0, int | float) and isinstance(f1, int | float) and 0 < f0 < f1:
            return float(f0), float(f1)
    return None, None


def identify_modes(record: Record, output: str = "theta_c", modes: int = 3, *, fv: float = 0.0,
                   band: tuple[float, float] | None = None,
                   progress: Callable[[str], None] | None = None) -> ModalFit:
    """The first `modes` modes of the arm from the FRF torque -> `output` of a record.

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
        raise InputError(f"--band: need 0 < low < high, got {lo:g} {hi:g} Hz")
    record.column(output, needed_by=f"identify --output {output}")
    frf = estimate_frf(record, output, segment_length(record, lo))
    excited = excited_band(frf, lo, hi)
    peaks = find_resonances(frf, excited)
    if progress and len(peaks) >= modes:
        progress(f"  FRF of {output}: {frf.averages} averages, {frf.resolution_hz:.3g} Hz bins, band "
                 f"{excited[0]:.3g}-{excited[1]:.3g} Hz; fitting resonances at "
                 f"{', '.join(f'{p.f_hz:.4g}' for p in peaks)} Hz ...")
    return fit_modes(frf, peaks, excited, modes, fv)


def identified_arm(base: Arm, fit: ModalFit, name: str | None = None) -> Arm:
    """`base` with the identified modes: count, damping, frequencies_hz (+ dphi0 from theta_c)."""
    if fit.collocated:
        dphi0 = tuple(float(x) for x in fit.dphi0)
    else:
        dphi0 = None  # the beam model's phi_i'(0) stay; the generic gains are not phi_i'(0)
    spec = ModesSpec(fit.n_reported, tuple(float(z) for z in fit.damping),
                     tuple(float(f) for f in fit.frequencies_hz), dphi0)
    label = name or f"{base.name}, modes identified from {fit.frf.source} ({fit.output})"
    return replace(base, name=label, modes=spec)


def with_friction(base: Arm, fit: FrictionFit) -> Arm:
    """`base` with the identified joint friction in its [friction] table (refused if a level is negative)."""
    if fit.Fs < 0 or fit.Fv < 0:
        raise InputError(f"{fit.source}: the regression gives Fs = {fit.Fs:.4g} N m, Fv = {fit.Fv:.4g} N m s/rad; "
                         "a negative level cannot go into an arm file")
    return replace(base, friction=Friction(fit.Fs, fit.Fv))
