"""The sampled modal model and its refinement: modes as discrete poles, residues by variable projection.

A continuous mode G_i(s) = R_i / (s - p_i) + conj, driven through a zero-order hold, is exactly

    H_i(z) = rho_i / (z - lambda_i) + conj,   lambda_i = exp(p_i dt),   rho_i = R_i (lambda_i - 1) / p_i

(the hold integrates e^(p t) over one sample). So the record's sampled FRF is, without any
approximation of the hold,

    H(z) = sum_i [rho_i / (z - lambda_i) + conj] + c_0 + c_1 z^-1 + c_2 z^-2,

the short FIR tail standing for the rigid body of an acceleration (tau / J one sample later) and
for modes above the band. Position outputs are differenced twice first (as in `frf`), which turns
their rigid double integrator into (1 + z^-1) / (2 J), also a FIR tail, and multiplies each modal
term by (z - 1)^2 / (z dt^2); :func:`continuous_residues` undoes both exactly.

Refinement by variable projection (Golub & Pereyra): the nonlinear parameters are ln omega_i and
ln zeta_i; for each trial the residues, the FIR tail and (in the time domain) the free response
of each mode from the unknown initial state are the weighted linear least-squares solution, so
the optimiser sees only 2 parameters per mode. In the frequency domain the residual is the
complex FRF error at each line over its standard deviation (maximum likelihood for Gaussian
line noise); in the time domain it is the output error (the modal model's simulated output
against the measured one, the prediction error of an output-error model). Parameter standard
deviations come from the Jacobian of the projected residual, cov = s^2 (J^T J)^-1 with s^2 the
residual variance (white residuals assumed: optimistic where they are not).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal
from scipy.optimize import least_squares

from flexsym.studies.identify.subspace import MAX_DAMPING, modal_to_poles, poles_to_modal

FIR_TAPS = 3


@dataclass(frozen=True)
class DiscreteModal:
    """A fitted sampled modal model (all modes in it; `frequencies_hz` ascending)."""

    frequencies_hz: np.ndarray
    damping: np.ndarray
    frequencies_std: np.ndarray
    damping_std: np.ndarray
    residues: np.ndarray  #: rho_i, complex, of the (differenced, for order 0) output
    fir: np.ndarray  #: c_0 .. c_{FIR_TAPS - 1}
    dt: float
    differenced: bool  #: True when the model is of the twice-differenced position output
    free: np.ndarray  #: complex amplitude a_i of each mode's free response Re(a_i lambda_i^k) (time fits; else 0)
    rmse: float  #: relative error (frequency: SNR-weighted RMS |H_model / H - 1|; time: RMS residual / RMS output)
    chi2: float  #: reduced chi-square of the weighted fit

    @property
    def poles(self) -> np.ndarray:
        return modal_to_poles(self.frequencies_hz, self.damping, self.dt)

    def response(self, f: np.ndarray) -> np.ndarray:
        """The model's FRF of the output as recorded (position, or acceleration) at f, Hz."""
        z = np.exp(2j * np.pi * np.asarray(f, dtype=float) * self.dt)
        H = _regressors_freq(z, self.poles) @ _real_coefficients(self.residues, self.fir)
        if self.differenced:
            with np.errstate(divide="ignore", invalid="ignore"):
                H = H * z * self.dt**2 / (z - 1) ** 2
        return H

    def continuous_residues(self) -> np.ndarray:
        """r_i of G_i(s) = r_i / (s^2 + 2 zeta omega s + omega^2) for the output as recorded (module notes).

        For a position output r_i is the modal gain (phi_i'(0)^2 for theta_c)."""
        lam = self.poles
        rho = self.residues
        if self.differenced:
            rho = rho * lam * self.dt**2 / (lam - 1) ** 2
        p = np.log(lam) / self.dt
        R = rho * p / (lam - 1)
        return (2j * p.imag * R).real

    def dc_gain_differenced(self) -> float:
        """H(z = 1) of the twice-differenced model: 1/J for theta_c (the modes vanish there, the rigid part is 1/J)."""
        one = _regressors_freq(np.array([1.0 + 0j]), self.poles) @ _real_coefficients(self.residues, self.fir)
        return float(one[0].real)


def _real_coefficients(residues: np.ndarray, fir: np.ndarray) -> np.ndarray:
    """Coefficient vector for the regressors: (Re rho_i, Im rho_i) per mode, then the FIR taps."""
    return np.concatenate([np.column_stack([residues.real, residues.imag]).ravel(), fir])


def _regressors_freq(z: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """Columns whose real-coefficient combination is sum [rho/(z-lambda) + conj] + FIR (complex rows)."""
    cols = []
    for lm in lam:
        a, b = 1 / (z - lm), 1 / (z - np.conj(lm))
        cols += [a + b, 1j * (a - b)]
    cols += [z ** (-k) for k in range(FIR_TAPS)]
    return np.column_stack(cols)


def _regressors_time(u: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """Real columns for y = sum 2 Re(rho x_i) + FIR * u + free responses Re/Im lambda^k + offset."""
    n = len(u)
    cols = []
    k = np.arange(n)
    for lm in lam:
        x = signal.lfilter([0.0, 1.0], [1.0, -lm], u)  # 1 / (z - lambda)
        cols += [2 * x.real, -2 * x.imag]
    for tap in range(FIR_TAPS):
        cols.append(np.concatenate([np.zeros(tap), u[: n - tap]]))
    for lm in lam:
        free = lm**k
        cols += [free.real, free.imag]
    cols.append(np.ones(n))
    return np.column_stack(cols)


def _pack(f: np.ndarray, zeta: np.ndarray) -> np.ndarray:
    return np.concatenate([np.log(2 * np.pi * np.asarray(f)), np.log(np.asarray(zeta))])


def _unpack(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    m = len(p) // 2
    return np.exp(p[:m]) / (2 * np.pi), np.exp(p[m:])


def _bounds(f0: np.ndarray, nyquist: float) -> tuple[np.ndarray, np.ndarray]:
    """Each frequency between the geometric midpoints to its neighbours (modes cannot swap), damping in
    [1e-5, MAX_DAMPING]."""
    edges = np.concatenate([[f0[0] / 1.5], np.sqrt(f0[:-1] * f0[1:]), [min(f0[-1] * 1.5, 0.999 * nyquist)]])
    m = len(f0)
    lo = np.concatenate([np.log(2 * np.pi * edges[:-1]), np.full(m, math.log(1e-5))])
    hi = np.concatenate([np.log(2 * np.pi * edges[1:]), np.full(m, math.log(MAX_DAMPING))])
    return lo, hi


def _solve(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    x = np.linalg.lstsq(A, b, rcond=None)[0]
    return x, b - A @ x


def _finish(sol, f0: np.ndarray, theta: np.ndarray, dt: float, differenced: bool, rmse: float, dof: int,
            free: np.ndarray | None = None) -> DiscreteModal:
    f, zeta = _unpack(sol.x)
    m = len(f0)
    chi2 = 2 * sol.cost / max(dof, 1)
    cov = np.linalg.pinv(sol.jac.T @ sol.jac) * chi2
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    coef = theta[: 2 * m].reshape(m, 2)
    residues = coef[:, 0] + 1j * coef[:, 1]
    free = np.zeros(m, complex) if free is None else free
    return DiscreteModal(f, zeta, f * std[:m], zeta * std[m:], residues, theta[2 * m : 2 * m + FIR_TAPS], dt,
                         differenced, free, rmse, chi2)


def fit_frequency(f_lines: np.ndarray, H: np.ndarray, sigma: np.ndarray, f0: np.ndarray, zeta0: np.ndarray,
                  dt: float, differenced: bool) -> DiscreteModal:
    """Refine modes (f0, zeta0) on FRF lines H (of the differenced output if `differenced`) with std sigma."""
    z = np.exp(2j * np.pi * f_lines * dt)
    w = 1 / sigma

    def project(p):
        lam = modal_to_poles(*_unpack(p), dt)
        A = _regressors_freq(z, lam) * w[:, None]
        b = H * w
        theta, r = _solve(np.vstack([A.real, A.imag]), np.concatenate([b.real, b.imag]))
        return theta, r

    lo, hi = _bounds(f0, 0.5 / dt)
    p0 = np.clip(_pack(f0, zeta0), lo + 1e-9, hi - 1e-9)
    sol = least_squares(lambda p: project(p)[1], p0, bounds=(lo, hi), x_scale="jac", xtol=1e-10, ftol=1e-10)
    theta, _ = project(sol.x)
    model = _regressors_freq(z, modal_to_poles(*_unpack(sol.x), dt)) @ theta
    # weighted like H1's coherence weighting: snr / (1 + snr), so lines of pure noise do not dominate
    snr = np.abs(H) ** 2 / sigma**2
    weight = snr / (1 + snr)
    rmse = float(np.sqrt(np.sum(weight * np.abs(model / H - 1) ** 2) / np.sum(weight)))
    return _finish(sol, f0, theta, dt, differenced, rmse, 2 * len(H) - len(theta) - len(p0))


def fit_time(u: np.ndarray, y: np.ndarray, f0: np.ndarray, zeta0: np.ndarray, dt: float,
             differenced: bool) -> DiscreteModal:
    """Refine modes (f0, zeta0) by the output error of the sampled modal model on the samples u -> y."""

    def project(p):
        lam = modal_to_poles(*_unpack(p), dt)
        return _solve(_regressors_time(u, lam), y)

    lo, hi = _bounds(f0, 0.5 / dt)
    p0 = np.clip(_pack(f0, zeta0), lo + 1e-9, hi - 1e-9)
    sol = least_squares(lambda p: project(p)[1], p0, bounds=(lo, hi), x_scale="jac", xtol=1e-10, ftol=1e-10)
    theta, r = project(sol.x)
    rmse = float(np.sqrt(np.mean(r**2) / np.mean((y - y.mean()) ** 2)))
    m = len(f0)
    c = theta[2 * m + FIR_TAPS : 4 * m + FIR_TAPS].reshape(m, 2)
    return _finish(sol, f0, theta, dt, differenced, rmse, len(y) - len(theta) - len(p0), c[:, 0] - 1j * c[:, 1])


__all__ = ["DiscreteModal", "fit_frequency", "fit_time", "poles_to_modal"]
