"""A second arm simulator for the identification tests, written apart from flexsym.bench.plant and flexsym.model.modes.

The arm is a lumped chain (a Hencky bar chain): a hub of inertia J0 and N rigid bars of length h,
joined by rotational springs k_1 (hub to bar 1) .. k_N, with point masses m_j at the bar ends and
a payload inertia Jp on the last bar. The coordinates are the absolute angles phi_0 (hub, where
the motor torque acts and the encoder reads theta_c) and phi_1 .. phi_N (bars); for small angles
the transverse displacement of mass j is u_j = h (phi_1 + ... + phi_j), so

    T = J0 phi_0'^2 / 2 + sum_j m_j u_j'^2 / 2 + Jp phi_N'^2 / 2,   V = sum_k k_k (phi_k - phi_{k-1})^2 / 2,

and M q'' + C q' + K q = e_0 tau. The damping is modal, C = M Phi diag(2 zeta_i omega_i) Phi^T M with
Phi the mass-normalised modes, so each mode has exactly the zeta_i it is given. The accelerometer
reads the tip's acceleration as an angular one, u_N'' / (N h) (rad/s^2, the record format's tip_acc).

The integrator is classical RK4 on (q, q') with the torque held over each sample (a DAC) and
SUBSTEPS steps per sample. Truth: the frequencies and damping are those of the chain's own
generalized eigenproblem, and phi_0 of the mass-normalised modes is the collocated gain (the
theta_c residue is phi_0,i^2, the rigid part 1/(J s^2) with J = 1^T M 1).

Records are 1024 samples at a nominal 100 Hz: periodic multisines and sweeps with 1, 2, 4 or 8
periods in the record (recorded after `settle` periods, or from rest), and one-shot inputs, open
loop or under a weak joint PD on the quantised encoder; accelerometer noise is white.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from flexsym.files.record import FORMAT, Record

FS = 100.0
SAMPLES = 1024
SUBSTEPS = 16
ENCODER_COUNTS = 2**14


@dataclass(frozen=True)
class ChainArm:
    J0: float  #: hub inertia, kg m^2
    h: float  #: bar length, m
    masses: tuple[float, ...]  #: point mass at the end of each bar, kg
    springs: tuple[float, ...]  #: rotational stiffness of each joint, N m/rad (hub-bar 1 first)
    Jp: float  #: payload inertia on the last bar, kg m^2
    damping: tuple[float, ...]  #: modal damping ratio of each flexible mode

    def matrices(self) -> tuple[np.ndarray, np.ndarray]:
        n = len(self.masses)
        M = np.zeros((n + 1, n + 1))
        M[0, 0] = self.J0
        for j, m in enumerate(self.masses, start=1):
            a = np.zeros(n + 1)
            a[1 : j + 1] = self.h
            M += m * np.outer(a, a)
        M[n, n] += self.Jp
        K = np.zeros((n + 1, n + 1))
        for k, stiffness in enumerate(self.springs, start=1):
            d = np.zeros(n + 1)
            d[k], d[k - 1] = 1.0, -1.0
            K += stiffness * np.outer(d, d)
        return M, K

    def modes(self) -> tuple[np.ndarray, np.ndarray]:
        """(omega_i, Phi) of the flexible modes, Phi mass-normalised (columns), the rigid mode dropped."""
        M, K = self.matrices()
        w2, Phi = scipy.linalg.eigh(K, M)
        return np.sqrt(w2[1:]), Phi[:, 1:]

    @property
    def frequencies_hz(self) -> np.ndarray:
        return self.modes()[0] / (2 * np.pi)

    @property
    def dphi0(self) -> np.ndarray:
        return np.abs(self.modes()[1][0])

    @property
    def J(self) -> float:
        M, _ = self.matrices()
        return float(np.sum(M))

    def damping_matrix(self) -> np.ndarray:
        M, _ = self.matrices()
        w, Phi = self.modes()
        return M @ Phi @ np.diag(2 * np.asarray(self.damping) * w) @ Phi.T @ M

    def tip_row(self) -> np.ndarray:
        """u_N / (N h) as a row on q."""
        n = len(self.masses)
        row = np.full(n + 1, self.h / (n * self.h))
        row[0] = 0.0
        return row


def random_arm(seed: int, bars: int = 4) -> ChainArm:
    """A chain whose first three modes lie at 5-35 % of Nyquist (2.5-17.5 Hz at 100 Hz), damping 0.005-0.03."""
    rng = np.random.default_rng(seed)
    for _ in range(200):
        masses = tuple(rng.uniform(0.2, 1.0, bars) * np.linspace(1.0, 0.6, bars))
        springs = tuple(rng.uniform(0.6, 1.4, bars) * np.linspace(1.0, 0.5, bars))
        arm = ChainArm(rng.uniform(0.05, 0.4), 0.25, masses, springs, rng.uniform(0.0, 0.01),
                       tuple(rng.uniform(0.005, 0.03, bars)))
        f = arm.frequencies_hz
        scale = (rng.uniform(2.7, 5.0) / f[0]) ** 2  # stiffness scales omega^2
        f = f * np.sqrt(scale)
        if f[2] <= 17.0 and np.min(np.diff(f[:4])) / f[1] > 0.15:  # mode 3 inside 35 % and no close pair
            return ChainArm(arm.J0, arm.h, arm.masses, tuple(np.array(springs) * scale), arm.Jp, arm.damping)
    raise RuntimeError("no chain with its first three modes in 2.5-17.5 Hz")


def multisine(period: int, f_lo: float = 0.8, f_hi: float = 30.0, amplitude: float = 1.0,
              seed: int = 0) -> np.ndarray:
    """One period of a flat-amplitude multisine on every DFT line in f_lo..f_hi, random phases."""
    rng = np.random.default_rng(seed)
    lines = np.arange(period // 2 + 1) * FS / period
    spectrum = np.where((lines >= f_lo) & (lines <= f_hi), np.exp(2j * np.pi * rng.random(lines.size)), 0)
    x = np.fft.irfft(spectrum, n=period)
    return amplitude * x / np.max(np.abs(x))


def sweep(period: int, f_lo: float = 0.8, f_hi: float = 30.0, amplitude: float = 1.0) -> np.ndarray:
    """One period of a linear sine sweep f_lo -> f_hi."""
    t = np.arange(period) / FS
    T = period / FS
    return amplitude * np.sin(2 * np.pi * (f_lo * t + 0.5 * (f_hi - f_lo) * t**2 / T))


def simulate(arm: ChainArm, tau_ref: np.ndarray, *, pd: tuple[float, float] | None = None, noise: float = 0.02,
             skip: int = 0, seed: int = 0) -> dict[str, np.ndarray]:
    """Run tau_ref sample by sample (RK4, SUBSTEPS per sample), keep the samples from `skip` on.

    pd = (Kp, Kd) closes a joint PD on the quantised encoder (speed from its difference) around
    tau_ref; the record's tau is the torque applied. `noise` is the accelerometer's white noise
    as a fraction of the clean tip acceleration's RMS."""
    rng = np.random.default_rng(seed)
    M, K = arm.matrices()
    Minv = np.linalg.inv(M)
    n = M.shape[0]
    # x' = A x + B tau on x = (q, q'); RK4 on a linear system with the torque held is the linear map
    # x -> P x + G tau (the Taylor polynomial of degree 4), applied SUBSTEPS times per sample
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ K, -Minv @ arm.damping_matrix()]])
    B = np.concatenate([np.zeros(n), Minv[:, 0]])
    h = 1.0 / FS / SUBSTEPS
    hA = h * A
    P1 = np.eye(2 * n) + hA @ (np.eye(2 * n) + hA / 2 @ (np.eye(2 * n) + hA / 3 @ (np.eye(2 * n) + hA / 4)))
    G1 = h * (np.eye(2 * n) + hA / 2 @ (np.eye(2 * n) + hA / 3 @ (np.eye(2 * n) + hA / 4))) @ B
    P, G = np.eye(2 * n), np.zeros(2 * n)
    for _ in range(SUBSTEPS):
        P, G = P1 @ P, P1 @ G + G1
    tip_acc_row = np.concatenate([np.zeros(n), arm.tip_row()]) @ A  # B has no tip component: no feedthrough
    x = np.zeros(2 * n)
    count = 2 * np.pi / ENCODER_COUNTS
    steps = len(tau_ref)
    tau = np.empty(steps)
    acc = np.empty(steps)
    enc = np.empty(steps)
    for k in range(steps):
        enc[k] = np.round(x[0] / count) * count
        acc[k] = tip_acc_row @ x
        torque = tau_ref[k]
        if pd is not None:
            speed = (enc[k] - enc[k - 1]) * FS if k else 0.0
            torque -= pd[0] * enc[k] + pd[1] * speed
        tau[k] = torque
        x = P @ x + G * torque
    acc = acc[skip:]
    acc_noisy = acc + noise * np.std(acc) * rng.standard_normal(acc.size)
    return {"t": np.arange(acc.size) / FS, "tau": tau[skip:], "tip_acc": acc_noisy, "theta_c": enc[skip:]}


def record(arm: ChainArm, excitation: str, periods: int, *, settle: int = 0, pd: tuple[float, float] | None = None,
           noise: float = 0.02, seed: int = 0, samples: int = SAMPLES) -> Record:
    """A record of `samples`: `excitation` 'multisine' | 'sweep' repeated `periods` times in the record
    after `settle` periods not recorded, or 'random' (one-shot band-limited noise, not periodic)."""
    period = samples // periods
    if excitation == "random":
        rng = np.random.default_rng(seed + 1000)
        white = rng.standard_normal(samples + settle * period)
        spectrum = np.fft.rfft(white)
        spectrum[np.fft.rfftfreq(white.size, 1 / FS) > 30.0] = 0
        tau_ref = np.fft.irfft(spectrum, n=white.size)
        tau_ref /= np.max(np.abs(tau_ref))
    else:
        one = multisine(period, seed=seed) if excitation == "multisine" else sweep(period)
        tau_ref = np.tile(one, periods + settle)
    columns = simulate(arm, tau_ref, pd=pd, noise=noise, skip=settle * period, seed=seed)
    return Record({"format": FORMAT, "sample_rate_hz": FS, "source": "foreign_arm"}, columns)


def pd_gains(arm: ChainArm) -> tuple[float, float]:
    """A weak joint PD: rigid-body loop at about a tenth of the first mode, critically damped."""
    wc = 0.1 * arm.modes()[0][0]
    return arm.J * wc**2, 2 * arm.J * wc


if __name__ == "__main__":
    # a record for the README's "Identifying your own arm": python tests/foreign_arm.py OUT.csv [sweep|multisine]
    import sys

    from flexsym.files.record import write_record

    kind = sys.argv[2] if len(sys.argv) > 2 else "sweep"
    demo = random_arm(3)
    rec = record(demo, kind, 1, seed=3) if kind == "sweep" else record(demo, kind, 4, settle=30, seed=3)
    write_record(sys.argv[1], rec.columns, sample_rate_hz=FS)
    print(f"{sys.argv[1]}: {kind}, {rec.n_samples} samples at {FS:g} Hz; the chain's modes "
          + ", ".join(f"{f:.4g} Hz ({z:.2%})" for f, z in zip(demo.frequencies_hz, demo.damping, strict=True)))
