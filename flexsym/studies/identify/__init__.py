"""Identification from experiments (paper, Sect. 4): sweep -> FRF -> modes, constant speeds -> friction.

The stages, one module each:

* `experiments`: the sweep and the friction ladder, and the joint loop that plays them on the
  simulated bench (or exports them for a real one);
* `frf`: H1 with Welch averaging and coherence, the excited band, resonance peaks;
* `modal_fit`: eqs. (3)-(6) fitted in the frequency domain (phi_i'(0), J for theta_c; generic
  residues otherwise);
* `friction`: Fs, Fv by linear regression of the steady torque against speed;
* `periodic`: the whole-period FRF of a periodic excitation, noise from the period scatter;
* `subspace`: PO-MOESP poles, the stabilisation diagram and the selection of physical modes;
* `discrete`: the sampled modal model, refined on FRF lines or on the samples;
* `methods`: `identify`, the entry point for any record (auto|h1|periodic|subspace) and its result;
* `free_decay`: the modes of rest-to-rest records, from the ringing of the link while the joint is held after
  each move (ERA and the stabilisation diagram, an output-error fit, a bootstrap over segments), and their
  carry-over to an arm's modes through its bench model (not a method of `identify`: it needs the arm).

This module re-exports them and writes the identified arm file.
"""

from __future__ import annotations

from dataclasses import replace

from flexsym.errors import InputError
from flexsym.model.arm import Arm, Friction, ModesSpec
from flexsym.studies.identify.free_decay import FreeDecay, free_decay, held_model
from flexsym.studies.identify.frf import Frf
from flexsym.studies.identify.friction import FrictionFit, identify_friction
from flexsym.studies.identify.methods import METHODS, Identification, identify, identify_modes
from flexsym.studies.identify.modal_fit import ModalFit

__all__ = ["METHODS", "FreeDecay", "FrictionFit", "Frf", "Identification", "ModalFit", "free_decay", "held_model",
           "identified_arm", "identify", "identify_friction", "identify_modes", "with_friction"]


def identified_arm(base: Arm, fit: ModalFit | Identification, name: str | None = None) -> Arm:
    """`base` with the identified modes: count, damping, frequencies_hz (+ dphi0 from theta_c)."""
    # without phi_i'(0) (an output other than theta_c) the beam model's own stay
    dphi0 = None if fit.dphi0 is None else tuple(float(x) for x in fit.dphi0)
    spec = ModesSpec(fit.n_reported, tuple(float(z) for z in fit.damping),
                     tuple(float(f) for f in fit.frequencies_hz), dphi0)
    label = name or f"{base.name}, modes identified from {fit.source} ({fit.output})"
    return replace(base, name=label, modes=spec)


def with_friction(base: Arm, fit: FrictionFit) -> Arm:
    """`base` with the identified joint friction in its [friction] table (refused if a level is negative)."""
    if fit.Fs < 0 or fit.Fv < 0:
        raise InputError(f"{fit.source}: the regression gives Fs = {fit.Fs:.4g} N m, Fv = {fit.Fv:.4g} N m s/rad; "
                         "a negative level cannot go into an arm file")
    return replace(base, friction=Friction(fit.Fs, fit.Fv))
