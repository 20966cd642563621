"""The arm: the parameter dataclasses an arm file declares (read and written by `flexsym.files.armfile`).

The format is `docs/arm-format.md`. Everything is validated at the border: a file
that loads is complete and physically meaningful, so nothing downstream re-checks it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

from flexsym.errors import InputError

MAX_MODES = 30
"""Most flexible modes a file may declare (planning itself is limited in `plan.py`)."""


@dataclass(frozen=True)
class Beam:
    """Euler-Bernoulli link."""

    length: float  #: l, m
    EI: float  #: bending stiffness, N m^2
    rho: float  #: linear mass density, kg/m


@dataclass(frozen=True)
class Payload:
    """Tip payload (zero for none)."""

    Mp: float = 0.0  #: mass, kg
    Jp: float = 0.0  #: inertia about the tip, kg m^2


@dataclass(frozen=True)
class ModesSpec:
    """Which modes the planner uses, their damping, and optional identified values."""

    count: int  #: n_e, flexible modes used for planning
    damping: tuple[float, ...]  #: zeta_i, one per mode, in [0, 1)
    frequencies_hz: tuple[float, ...] | None = None  #: identified f_i, Hz (replace the beam model's)
    dphi0: tuple[float, ...] | None = None  #: identified phi_i'(0), 1/(m sqrt(kg))


@dataclass(frozen=True)
class Friction:
    """Joint friction tau_F = Fs sign(dtheta_c) + Fv dtheta_c (paper, Sect. 4)."""

    Fs: float = 0.0  #: Coulomb (static) level, N m
    Fv: float = 0.0  #: viscous coefficient, N m s/rad


@dataclass(frozen=True)
class Actuator:
    torque_max: float = math.inf  #: saturation, N m
    current_gain: float = 1.0  #: current-to-torque gain, N m / A


@dataclass(frozen=True)
class Sensors:
    encoder_counts_per_rev: int = 0  #: counts per revolution after interpolation; 0 = ideal encoder
    sample_rate_hz: float = 4000.0  #: control and sampling rate, Hz


@dataclass(frozen=True)
class Joint:
    """An elastic joint between motor and hub: the motor torque acts on a rotor of inertia `rotor_inertia`,
    which drives the hub through a torsion spring (and damper) tau_k = k (theta_m - theta_hub) + c (dtheta_m -
    dtheta_hub). Absent (`Arm.joint is None`): the rigid joint of the paper."""

    stiffness: float  #: k, N m/rad
    rotor_inertia: float  #: J_m, motor side, kg m^2
    damping: float = 0.0  #: c, N m s/rad


@dataclass(frozen=True)
class Arm:
    """One flexible arm: everything an arm file declares.

    Examples
    --------
    An arm is frozen: `dataclasses.replace` makes a changed copy (`fx.save_arm` writes one as an arm file).

    >>> import dataclasses
    >>> import flexsym as fx
    >>> arm = fx.preset("dma")
    >>> arm.J0  # hub inertia, kg m^2
    0.001888
    >>> heavier = dataclasses.replace(arm, J0=2 * arm.J0)
    >>> bool(fx.modes(heavier, 1).frequencies_hz[0] < fx.modes(arm, 1).frequencies_hz[0])
    True
    """

    name: str
    beam: Beam
    J0: float  #: motor + hub inertia, kg m^2
    modes: ModesSpec
    payload: Payload = Payload()
    friction: Friction = Friction()
    actuator: Actuator = Actuator()
    sensors: Sensors = Sensors()
    effects: dict[str, dict[str, Any]] = field(default_factory=dict)  #: [effects.<name>] tables
    joint: Joint | None = None  #: elastic joint; None = rigid (the paper)

    @property
    def J(self) -> float:
        """Total inertia about the joint, J = J0 + rho l^3/3 + Jp + Mp l^2 (paper, Sect. 2), kg m^2;
        with an elastic joint the rotor's inertia is added (the rigid motion turns rotor and arm together)."""
        b, p = self.beam, self.payload
        J = self.J0 + b.rho * b.length**3 / 3 + p.Jp + p.Mp * b.length**2
        return J if self.joint is None else J + self.joint.rotor_inertia

    def with_modes(self, count: int) -> Arm:
        """The same arm planned with `count` modes (damping extended with the last value)."""
        check_mode_count(count, "n_modes")
        m = self.modes
        damping = tuple(m.damping[i] if i < len(m.damping) else m.damping[-1] for i in range(count))
        freqs = m.frequencies_hz[:count] if m.frequencies_hz and count <= len(m.frequencies_hz) else None
        dphi0 = m.dphi0[:count] if m.dphi0 and count <= len(m.dphi0) else None
        if m.frequencies_hz and freqs is None:
            raise InputError(
                f"n_modes {count}: the arm '{self.name}' has identified values for only "
                f"{len(m.frequencies_hz)} modes", param="n_modes"
            )
        return replace(self, modes=ModesSpec(count, damping, freqs, dphi0))


def check_mode_count(count: object, where: str, limit: int = MAX_MODES) -> int:
    if isinstance(count, bool) or not isinstance(count, int) or not 1 <= count <= limit:
        raise InputError(f"{where}: the number of modes must be an integer from 1 to {limit}, got {count!r}",
                         param=where if where.isidentifier() else None)
    return count


def stiffer(arm: Arm, factor: float) -> Arm:
    """The arm with EI x factor and its identified frequencies (if any) x sqrt(factor): the beam's roots and shapes
    do not depend on EI, every frequency goes with sqrt(EI). An edit of the arm file (a calibrated stiffness); on
    the bench the same change is the effect `beam_stiffness` (`flexsym.bench.effects.frequency_factor`)."""
    if not (math.isfinite(factor) and factor > 0):
        raise InputError(f"stiffness factor must be finite and > 0, got {factor!r}")
    m = arm.modes
    freqs = None if m.frequencies_hz is None else tuple(f * math.sqrt(factor) for f in m.frequencies_hz)
    return replace(arm, beam=replace(arm.beam, EI=arm.beam.EI * factor), modes=replace(m, frequencies_hz=freqs))
