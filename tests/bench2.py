"""A second simulated test bench, written apart from flexsym.bench.plant, to test the diagnosis on records it did not
make.

What differs from the main bench, on purpose:

* the link: Hermite cubic finite elements (`fe_beam.assemble`, 32 elements: with 16, the curvature at a gauge
  inside an element was 1-2 % off in a fast slew, above the gauges' noise) on the total displacement
  u(x) = x theta + w(x), every element mode kept, modal damping zeta_i of the arm file on the FE's free modes
  (the last value for the modes it does not list), instead of 8 analytical modes;
* the integrator: Newmark's average-acceleration rule, SUBSTEPS per tick, instead of exact zero-order-hold steps;
  the hub torque is held over each sub-step, and the acceleration at a sliding sub-step's start is re-set from
  it, so that a torque step acts from its tick on (the plain rule ramps it in over the first sub-step: a lag of
  half a sub-step, which the diagnosis finds as an input delay of 31 us);
* the stick-slip: the joint sticks when the joint speed changes sign within a sub-step and breaks away when the
  friction a held joint needs leaves the static band, checked at the end of each sub-step (no event location);
* the controller's torque, computed from the reading at t_k, acts from t_{k+1} (one tick of computation), and
  the record logs the torque that acted over each tick (the drive's current, the `tau` of the record format);
* the encoder floors the angle to the count below (the main bench rounds).

The catalogue's effects are implemented here again from their definitions (docs/arm-format.md), not through
flexsym.bench.effects (friction along the turn with k cycles per turn, an amplifier saturating below the declared
limit, the link's channels latched late); so are the disturbances outside the catalogue: a cogging torque, a
torque dead zone, a sensor low-pass on the link's signals, a base on a torsional spring (the joint's reaction
twists the base, which the encoder and the tip sensor measure from), and quadratic drag c |v| v.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
from fe_beam import assemble
from scipy.signal import lfilter

from flexsym.bench.laws import Move, make_controller
from flexsym.files.record import FORMAT, Record
from flexsym.model.arm import Arm
from flexsym.model.modal import ModalModel
from flexsym.model.modes import compute_modes

ELEMENTS = 32
SUBSTEPS = 4
GAUGES = (0.05, 0.14, 0.23, 0.32, 0.41, 0.5, 0.59)  #: m
NOISE = {"theta_t": 1e-4, "kappa": 1e-4}
G = 9.80665


@dataclass(frozen=True)
class Truth:
    """What the second bench's arm has beyond its arm file: catalogue names or the disturbances of the module
    docstring (`cogging`: amplitude, k; `dead_zone`: width; `sensor_lowpass`: hz; `base_resonance`: hz, ratio
    (base inertia / J0), zeta; `quadratic_drag`: c, N m s^2/rad^2; `actuator_saturation`: limit, N m;
    `channel_timing`: ticks, the link's channels sampled that long after the encoder, in quarter ticks)."""

    effects: Mapping[str, Mapping[str, float]] = field(default_factory=dict)

    def get(self, name: str) -> Mapping[str, float] | None:
        return self.effects.get(name)


def _matrices(arm: Arm, truth: Truth) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """M, K, C on the dofs (joint angle relative to the base, u(x_1), u'(x_1), ..., u(l), u'(l)[, base angle]),
    and the count of beam dofs."""
    b, p = arm.beam, arm.payload
    EI, rho, J0 = b.EI, b.rho, arm.J0
    Mp = p.Mp + (truth.get("tip_payload") or {}).get("Mp", 0.0)
    Jp = p.Jp + (truth.get("tip_payload") or {}).get("Jp", 0.0)
    EI *= (truth.get("beam_stiffness") or {}).get("factor", 1.0)
    rho *= (truth.get("link_mass") or {}).get("factor", 1.0)
    J0 *= (truth.get("hub_inertia") or {}).get("factor", 1.0)
    K, M = assemble(b.length, EI, rho, J0, Mp, Jp, ELEMENTS)
    w2, Phi = scipy.linalg.eigh(K, M)
    Phi = Phi[:, 1:]  # the flexible modes (mass-normalised), the rigid one dropped
    omega = np.sqrt(np.abs(w2[1:]))
    spec = arm.modes.damping
    zeta = np.array([spec[min(i, len(spec) - 1)] for i in range(len(omega))])
    if (md := truth.get("modal_damping")) is not None:
        zeta[int(md["mode"]) - 1] *= md["factor"]
    if (mf := truth.get("modal_frequency")) is not None:
        i = int(mf["mode"]) - 1
        MPhi = M @ Phi[:, i]
        K = K + (mf["factor"] ** 2 - 1) * omega[i] ** 2 * np.outer(MPhi, MPhi)
        omega[i] *= mf["factor"]
    MP = M @ Phi
    C = MP @ np.diag(2 * zeta * omega) @ MP.T
    n = len(K)
    if (base := truth.get("base_resonance")) is not None:
        # the base angle beta joins: the hub's absolute angle is theta_rel + beta, every beam dof absolute
        T = np.zeros((n, n + 1))
        T[:n, :n] = np.eye(n)
        T[0, n] = 1.0
        Jb = base["ratio"] * arm.J0
        wb = 2 * math.pi * base["hz"]
        M, K, C = (T.T @ X @ T for X in (M, K, C))
        M[n, n] += Jb
        K[n, n] += Jb * wb**2
        C[n, n] += 2 * base["zeta"] * Jb * wb
    return M, K, C, n


def _hermite_dd(xi: float, h: float) -> np.ndarray:
    """Second derivatives of the four Hermite shape functions at xi in [0, 1] of an element of length h."""
    return np.array([(-6 + 12 * xi) / h**2, (-4 + 6 * xi) / h, (6 - 12 * xi) / h**2, (-2 + 6 * xi) / h])


def _gauge_rows(length: float, n: int, size: int) -> np.ndarray:
    h = length / ELEMENTS
    rows = np.zeros((len(GAUGES), size))
    for r, x in enumerate(GAUGES):
        e = min(int(x / h), ELEMENTS - 1)
        dd = _hermite_dd(x / h - e, h)
        for j, dof in enumerate((2 * e - 1, 2 * e, 2 * e + 1, 2 * e + 2)):  # u(x_e), u'(x_e), u(x_e+1), u'(x_e+1)
            if dof == -1:
                continue  # u(0) = 0
            rows[r, dof] += dd[j]
    return rows


class _Friction:
    """The joint's friction law with the catalogue's friction effects, from their definitions."""

    def __init__(self, arm: Arm, truth: Truth):
        self.Fs = arm.friction.Fs + (truth.get("coulomb_friction") or {}).get("delta", 0.0)
        self.Fv = arm.friction.Fv + (truth.get("viscous_friction") or {}).get("delta", 0.0)
        pdf = truth.get("position_dependent_friction") or {"a": 0.0, "phase": 0.0}
        self.a, self.phase, self.k = pdf["a"], pdf["phase"], pdf.get("k", 1.0)
        st = truth.get("stribeck_friction") or {"ratio": 1.0, "velocity": 1.0}
        self.ratio, self.vs = st["ratio"], st["velocity"]

    def coulomb(self, theta: float) -> float:
        return self.Fs * (1 + self.a * math.cos(self.k * theta - self.phase))

    def sliding(self, theta: float, v: float) -> float:
        return self.coulomb(theta) * (1 + (self.ratio - 1) * math.exp(-((v / self.vs) ** 2)))

    def static(self, theta: float) -> float:
        return self.ratio * self.coulomb(theta)


def record(arm: Arm, move: Move, truth: Truth = Truth(), *, seed: int = 0, window: float = 1.0) -> Record:
    """The slew `move` under its controller (planned with the arm file) on the second bench, as a record."""
    M, K, C, nb = _matrices(arm, truth)
    size = len(M)
    fr = _Friction(arm, truth)
    dt = 1.0 / arm.sensors.sample_rate_hz
    h = dt / SUBSTEPS
    steps = int(round((move.T + window) / dt))
    plan = move.plan(ModalModel(compute_modes(arm)))
    ctrl = make_controller(move.controller, plan, arm)
    ctrl.reset()
    q_enc = 2 * math.pi / arm.sensors.encoder_counts_per_rev
    tmax = arm.actuator.torque_max
    gain = (truth.get("torque_gain") or {}).get("factor", 1.0)
    delay = (truth.get("input_delay") or {}).get("delay", 0.0)
    grav = truth.get("gravity")
    S = arm.beam.rho * arm.beam.length**2 / 2 + arm.payload.Mp * arm.beam.length
    cog = truth.get("cogging")
    dead = (truth.get("dead_zone") or {}).get("width", 0.0)
    tip_row = np.zeros(size)
    tip_row[nb - 2] = 1.0 / arm.beam.length  # u(l) / l
    base = nb if size > nb else None
    gauges = _gauge_rows(arm.beam.length, nb, size)
    free = np.arange(1, size)  # the dofs while the joint sticks

    def eff(Cm: np.ndarray, idx: np.ndarray) -> np.ndarray:
        return np.linalg.inv(M[np.ix_(idx, idx)] + h / 2 * Cm[np.ix_(idx, idx)] + h**2 / 4 * K[np.ix_(idx, idx)])

    Cs = C.copy()
    Cs[0, 0] += fr.Fv  # viscous friction acts while sliding
    inv_slide, inv_stuck = eff(Cs, np.arange(size)), eff(C, free)
    inv_mass = np.linalg.inv(M)

    q = np.zeros(size)
    q[0] = move.theta_i
    if base is not None:
        pass  # the base starts at rest in its own frame; the beam's dofs are absolute
    q[1:nb:2] = move.theta_i * (np.arange(1, ELEMENTS + 1) * arm.beam.length / ELEMENTS)  # u = x theta, rigid
    q[2:nb:2] = move.theta_i
    v, a = np.zeros(size), np.zeros(size)
    mode = 0
    hold = q[0]
    applied_log = np.zeros(steps)
    commands = np.zeros(steps)
    out_c, out_t, out_a = np.zeros(steps), np.zeros(steps), np.zeros(steps)
    out_k = np.zeros((steps, len(GAUGES)))
    # the link's channels at every sub-step, for a data-acquisition system that latches them late
    latch = (truth.get("channel_timing") or {}).get("ticks", 0.0)
    late = int(round(latch * SUBSTEPS))
    if abs(late - latch * SUBSTEPS) > 1e-9 or late < 0:
        raise ValueError(f"channel_timing: ticks={latch:g} must be a whole number of {SUBSTEPS}ths of a tick, >= 0")
    fine = np.zeros((steps * SUBSTEPS, 2 + len(GAUGES))) if late else None
    sat = (truth.get("actuator_saturation") or {}).get("limit", math.inf)
    drag = (truth.get("quadratic_drag") or {}).get("c", 0.0)
    pending = 0.0  # the torque computed at the previous sample, acting over this tick
    for k in range(steps):
        theta = q[0]
        out_c[k] = q_enc * math.floor(theta / q_enc)
        out_t[k] = tip_row @ q - (q[base] if base is not None else 0.0)
        out_a[k] = tip_row @ a
        out_k[k] = gauges @ q
        u = ctrl.step(k, k * dt, out_c[k])
        applied = pending
        pending = min(max(u, -tmax), tmax)
        applied_log[k] = applied
        commands[k] = applied
        for j in range(SUBSTEPS):
            if fine is not None:
                fine[k * SUBSTEPS + j] = (tip_row @ q - (q[base] if base is not None else 0.0), tip_row @ a,
                                          *(gauges @ q))
            t_mid = k * dt + (j + 0.5) * h  # the sub-step's middle: the delayed command it carries
            if delay:
                i = int(math.floor((t_mid - delay) / dt + 1e-9))
                drive = commands[i] if 0 <= i <= k else 0.0
            else:
                drive = applied
            drive *= gain
            drive = min(max(drive, -sat), sat)  # an amplifier that saturates below the declared limit
            if dead:
                drive = math.copysign(max(abs(drive) - dead, 0.0), drive)
            th = q[0]
            ext = 0.0
            if grav is not None:
                ext += S * G * math.sin(grav["tilt"]) * math.sin(grav["phase"] - th)
            if cog is not None:
                ext += cog["amplitude"] * math.sin(cog["k"] * th)
            f = np.zeros(size)
            hub = drive + ext
            if mode == 0:
                # held: the reduced system; the friction the hold needs decides whether it breaks away
                qp = q + h * v + h**2 / 4 * a
                vp = v + h / 2 * a
                rhs = -(C @ vp + K @ qp)[free]
                a_new = np.zeros(size)
                a_new[free] = inv_stuck @ rhs
                q_new, v_new = qp + h**2 / 4 * a_new, vp + h / 2 * a_new
                q_new[0], v_new[0] = hold, 0.0
                need = M[0] @ a_new + C[0] @ v_new + K[0] @ q_new - hub  # the friction torque holding the joint
                q, v, a = q_new, v_new, a_new
                if abs(need) > fr.static(th):
                    mode = -1 if need > 0 else 1
                    f[0] = hub - mode * fr.sliding(th, 0.0)
                    a = np.linalg.solve(M, f - Cs @ v - K @ q)
            else:
                f[0] = hub - mode * fr.sliding(th, v[0]) - drag * abs(v[0]) * v[0]
                if base is not None:
                    f[base] = 0.0
                a = inv_mass @ (f - Cs @ v - K @ q)  # the torque held over this sub-step acts from its start
                qp = q + h * v + h**2 / 4 * a
                vp = v + h / 2 * a
                a_new = inv_slide @ (f - Cs @ vp - K @ qp)
                q, v, a = qp + h**2 / 4 * a_new, vp + h / 2 * a_new, a_new
                if v[0] * mode <= 0:  # the joint speed changed sign: it sticks
                    mode, hold = 0, q[0]
                    v[0] = 0.0
                    a[0] = 0.0
                    a[free] = np.linalg.solve(M[np.ix_(free, free)], -(C @ v + K @ q)[free])
    if fine is not None:  # sample k of the link's channels taken `late` sub-steps after the encoder's
        idx = np.minimum(np.arange(steps) * SUBSTEPS + late, len(fine) - 1)
        out_t, out_a, out_k = fine[idx, 0], fine[idx, 1], fine[idx, 2:]
    rng = np.random.default_rng(seed)
    theta_t = out_t + NOISE["theta_t"] * rng.standard_normal(steps)
    kappa = out_k + NOISE["kappa"] * rng.standard_normal(out_k.shape)
    if (lp := truth.get("sensor_lowpass")) is not None:
        alpha = math.exp(-2 * math.pi * lp["hz"] * dt)
        theta_t, kappa = (lfilter([1 - alpha], [1, -alpha], x, axis=0) for x in (theta_t, kappa))
    cols = {"t": np.arange(steps) * dt, "tau": applied_log, "theta_c": out_c, "theta_t": theta_t}
    cols.update({f"kappa_{i + 1}": kappa[:, i] for i in range(len(GAUGES))})
    meta = {"format": FORMAT, "sample_rate_hz": arm.sensors.sample_rate_hz, "kappa_positions_m": list(GAUGES),
            "controller": {"feedback": move.controller.endswith("pd")}, "arm": arm.name,
            "description": f"second bench: {move.describe()}, {dict(truth.effects)}", "seed": seed}
    return Record(meta, cols, f"<bench2 {move.describe()}, {dict(truth.effects)}, seed {seed}>")
