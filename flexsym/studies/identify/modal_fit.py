"""Modal fit of an FRF: eqs. (3)-(6) in the frequency domain, by weighted nonlinear least squares.

The joint (clamped) angle, from eqs. (3), (5), (6) with theta_c = theta + sum phi_i'(0) delta_i:

    G(s) = theta_c(s)/tau(s) = 1/(J s^2) + sum_i phi_i'(0)^2 / (s^2 + 2 zeta_i omega_i s + omega_i^2)

The joint friction tau_F = Fs sgn(dtheta_c) + Fv dtheta_c (Sect. 4) acts where tau does. On a
sweep whose joint speed keeps one sign (the default experiment) its Coulomb part is a constant,
invisible at f > 0, and its viscous part closes a velocity loop around G:

    H(s) = G(s) / (1 + Fv s G(s)),

which damps the modes by about Fv phi_i'(0)^2 / (2 omega_i) (0.022 for mode 1 of dma, 200 times
its structural 1e-4). The fit models H with Fv given (the arm's [friction], identified first
from constant-speed runs as in the paper), so the damping it returns is the structural zeta_i
of eq. (5), the one an arm file holds. The sampled FRF carries the zero-order hold of the
loop, a delay of dt/2, which the model includes too (the 4.5 deg it adds at 100 Hz would
otherwise be read as damping).

Outputs whose modal gains are not phi_i'(0) (theta_t, tip_acc, kappa_k, an accelerometer of
unknown location) get the generic partial-fraction model

    H(s) = s^p [g_0 / s^2 + sum_i (g_i + h_i s) / (s^2 + 2 zeta_i omega_i s + omega_i^2) + upper],

p = 2 for an acceleration, 0 otherwise; (g_i, h_i) is any complex residue pair, so the viscous
joint friction is absorbed, and zeta_i is then the damping the FRF shows (friction included).

Modes above the band: one undamped pseudo-mode r_u / (s^2 + omega_u^2), omega_u above the band,
stands in for all of them (the next mode of dma, 129 Hz, sits just above a 120 Hz sweep; a
constant residual compliance could not follow its rise).

Cost: the complex log error ln(H_model / H) per bin, real part (log-magnitude error) and
imaginary part (phase error, in rad) as two residuals. The FRF spans 60 dB between resonance
peaks and antiresonance dips; the log weighs both alike (an absolute complex error would see
only the peaks), over- and under-estimates alike, and only the phase of the ratio enters, so no
unwrapping is needed. Each bin is weighted by the inverse standard deviation of ln H1 from
the coherence, sqrt(2 n_d gamma^2 / (1 - gamma^2)) (n_d averages; Bendat & Piersol), so
antiresonances with little coherent signal count little. Frequencies, damping, gains and J are
log-parameters (positive), and their standard deviations come from the Jacobian at the
optimum, cov = s^2 (J^T J)^-1 with s^2 the residual variance. Adjacent Welch bins are
correlated (Hann window), so these are somewhat optimistic; they hold no bias (leakage).

Initial values: peak picking for omega_i and the half-power damping, then the gains by linear
least squares with the poles fixed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from flexsym.errors import InputError
from flexsym.studies.identify.frf import Frf, Peak

MAX_WEIGHT_COHERENCE = 0.9999
"""gamma^2 is capped here for the weights: a noise-free simulation would otherwise weigh one bin infinitely."""


@dataclass(frozen=True)
class ModalFit:
    """Identified modes of one output (all fitted resonances; the first `requested` are reported)."""

    output: str  #: record column the FRF is of
    collocated: bool  #: True for theta_c: gains are phi_i'(0)^2 and J is identified
    frequencies_hz: np.ndarray  #: undamped natural frequencies f_i = omega_i / 2 pi, Hz
    frequencies_std: np.ndarray  #: their standard deviations, Hz
    damping: np.ndarray  #: zeta_i of eq. (5) (theta_c: structural; otherwise as the FRF shows it)
    damping_std: np.ndarray
    dphi0: np.ndarray | None  #: phi_i'(0), 1/(m sqrt(kg)) (theta_c only)
    dphi0_std: np.ndarray | None
    J: float | None  #: total inertia, kg m^2 (theta_c only)
    J_std: float | None
    gains: np.ndarray  #: modal numerators: phi_i'(0)^2 (theta_c) or g_i (generic), SI units
    Fv: float  #: joint viscous friction held fixed in the model, N m s/rad (theta_c only, else 0)
    band_hz: tuple[float, float]  #: fitted band, Hz
    fit_rmse: float  #: coherence-weighted RMS of |ln(H_model/H)| over the band (~ relative error)
    coherence_at_modes: np.ndarray  #: gamma^2 at each identified resonance
    chi2: float  #: reduced chi-square of the weighted fit (1 if the coherence explains the scatter)
    frf: Frf  #: the data fitted
    params: np.ndarray  #: optimal parameter vector of all fitted modes (layout: see `_unpack`)
    n_fitted: int  #: resonances in the model (>= the number reported)

    @property
    def n_reported(self) -> int:
        return len(self.frequencies_hz)

    @property
    def source(self) -> str:
        return self.frf.source

    @property
    def coherence_min(self) -> float:
        return float(np.min(self.coherence_at_modes))

    def response(self, f: np.ndarray) -> np.ndarray:
        """The fitted model's FRF of the output at f (Hz), sampled-data delay included."""
        s = 2j * np.pi * np.asarray(f, dtype=float)
        return _model(self.params, s, self.n_fitted, self.collocated, self.frf.order, self.Fv,
                      1.0 / self.frf.sample_rate_hz)


# --- the parametric models -------------------------------------------------------------------


def _unpack(p: np.ndarray, n: int, collocated: bool) -> dict:
    """Parameter layout. Collocated: [ln J, (ln w, ln z, ln r)_i, ln r_u, ln w_u].
    Generic: [g0, (ln w, ln z, g, h)_i, g_u, ln w_u]."""
    if collocated:
        modal = p[1 : 1 + 3 * n].reshape(n, 3)
        return {"J": math.exp(p[0]), "w": np.exp(modal[:, 0]), "z": np.exp(modal[:, 1]),
                "g": np.exp(modal[:, 2]), "h": np.zeros(n), "g_u": math.exp(p[-2]), "w_u": math.exp(p[-1])}
    modal = p[1 : 1 + 4 * n].reshape(n, 4)
    return {"g0": p[0], "w": np.exp(modal[:, 0]), "z": np.exp(modal[:, 1]), "g": modal[:, 2],
            "h": modal[:, 3], "g_u": p[-2], "w_u": math.exp(p[-1])}


def _model(p: np.ndarray, s: np.ndarray, n: int, collocated: bool, order: int, fv: float, dt: float) -> np.ndarray:
    q = _unpack(p, n, collocated)
    modal = sum((q["g"][i] + q["h"][i] * s) / (s**2 + 2 * q["z"][i] * q["w"][i] * s + q["w"][i] ** 2)
                for i in range(n))
    upper = q["g_u"] / (s**2 + q["w_u"] ** 2)
    delay = np.exp(-0.5 * s * dt)  # zero-order hold of the sampled torque
    if collocated:
        G = 1.0 / (q["J"] * s**2) + modal + upper
        return delay * G / (1.0 + fv * s * G)
    return delay * s**order * (q["g0"] / s**2 + modal + upper)


def _initial(frf: Frf, sel: np.ndarray, peaks: list[Peak], collocated: bool, fv: float, w_u: float,
             weights: np.ndarray) -> np.ndarray:
    """Gains by linear least squares with the poles at the picked peaks (apparent damping)."""
    s = 2j * np.pi * frf.f[sel]
    H = frf.H[sel] * np.exp(0.5 * s / frf.sample_rate_hz) / s**frf.order
    w = np.array([2 * np.pi * pk.f_hz for pk in peaks])
    z = np.array([pk.zeta for pk in peaks])
    den = [s**2 + 2 * zi * wi * s + wi**2 for wi, zi in zip(w, z, strict=True)]
    cols = [1 / s**2] + [1 / d for d in den] + ([] if collocated else [s / d for d in den]) + [1 / (s**2 + w_u**2)]
    A = np.array(cols).T * (weights / np.abs(H))[:, None]
    b = H * weights / np.abs(H)
    x, *_ = np.linalg.lstsq(np.vstack([A.real, A.imag]), np.concatenate([b.real, b.imag]), rcond=None)
    n = len(peaks)
    if collocated:
        inv_J = x[0] if x[0] > 0 else 1.0 / np.median(np.abs(H * s**2))
        r = np.maximum(x[1 : 1 + n], 1e-6 * inv_J * w**2)
        # the FRF shows friction-loaded damping; eq. (5)'s zeta_i is what remains after Fv r / (2 w)
        z_struct = np.clip(z - fv * r / (2 * w), 0.05 * z, None)
        g_u = max(x[-1], 1e-6 * inv_J * w_u**2)
        modal = np.column_stack([np.log(w), np.log(z_struct), np.log(r)]).ravel()
        return np.concatenate([[-math.log(inv_J)], modal, [math.log(g_u), math.log(w_u)]])
    g, h = x[1 : 1 + n], x[1 + n : 1 + 2 * n]
    modal = np.column_stack([np.log(w), np.log(z), g, h]).ravel()
    return np.concatenate([[x[0]], modal, [x[-1], math.log(w_u)]])


def _bounds(p0: np.ndarray, peaks: list[Peak], collocated: bool,
            w_hi: float) -> tuple[tuple[np.ndarray, np.ndarray], np.ndarray]:
    """(lower, upper) bounds and p0 moved strictly inside them.

    Each omega_i stays between the geometric midpoints to its neighbours' peaks (modes cannot
    swap or merge), zeta_i in [1e-6, 0.5], the pseudo-mode above the band's edge w_hi."""
    n = len(peaks)
    lo, hi = np.full(p0.size, -np.inf), np.full(p0.size, np.inf)
    f = np.array([pk.f_hz for pk in peaks])
    edges = np.concatenate([[f[0] / 1.5], np.sqrt(f[:-1] * f[1:]), [min(f[-1] * 1.5, w_hi / (2 * np.pi))]])
    stride = 3 if collocated else 4
    for i in range(n):
        k = 1 + stride * i
        lo[k], hi[k] = math.log(2 * np.pi * edges[i]), math.log(2 * np.pi * edges[i + 1])
        lo[k + 1], hi[k + 1] = math.log(1e-6), math.log(0.5)
    lo[-1], hi[-1] = math.log(w_hi), math.log(50 * w_hi)
    p0 = np.clip(p0, lo + 1e-9, hi - 1e-9)  # strictly inside (the bounded entries are logs)
    return (lo, hi), p0


def fit_modes(frf: Frf, peaks: list[Peak], band: tuple[float, float], requested: int, fv: float = 0.0) -> ModalFit:
    """Fit every resonance in `peaks` over `band`; report the first `requested` (eqs. 3-6, see module).

    theta_c gets the physical model (phi_i'(0), J, joint viscous friction `fv` fixed); any other
    output the generic residues. InputError if fewer than `requested` resonances were found.
    """
    if len(peaks) < requested:
        found = f" (at {', '.join(f'{p.f_hz:.4g}' for p in peaks)} Hz)" if peaks else ""
        raise InputError(
            f"{frf.source}: the FRF of {frf.output} shows {len(peaks)} resonance(s) with coherent energy in the "
            f"excited band {band[0]:.3g}-{band[1]:.3g} Hz{found}, {requested} requested: the torque never excites "
            "the missing mode(s) on its own. Record a sweep past them (flexsym experiment sweep); a rest-to-rest "
            "slew cannot serve, it puts next to no torque at the resonances by design, and what its joint PD adds "
            "there answers the vibration (closed loop), which H1 cannot tell from the arm"
        )
    collocated = frf.output == "theta_c"
    sel = (frf.f >= band[0]) & (frf.f <= band[1]) & (np.abs(frf.H) > 0)
    gamma2 = np.minimum(frf.coherence[sel], MAX_WEIGHT_COHERENCE)
    weights = np.sqrt(2 * frf.averages * gamma2 / (1 - gamma2))
    s = 2j * np.pi * frf.f[sel]
    H = frf.H[sel]
    n = len(peaks)
    dt = 1.0 / frf.sample_rate_hz
    w_hi = 2 * np.pi * band[1] * 1.02
    p0 = _initial(frf, sel, peaks, collocated, fv, 1.5 * w_hi, weights)
    bounds, p0 = _bounds(p0, peaks, collocated, w_hi)

    def residuals(p: np.ndarray) -> np.ndarray:
        e = np.log(_model(p, s, n, collocated, frf.order, fv, dt) / H) * weights
        return np.concatenate([e.real, e.imag])

    sol = least_squares(residuals, p0, bounds=bounds, x_scale="jac", method="trf", xtol=1e-12, ftol=1e-12,
                        max_nfev=2000)
    m, k = 2 * sel.sum(), p0.size
    chi2 = 2 * sol.cost / max(m - k, 1)
    cov = np.linalg.pinv(sol.jac.T @ sol.jac) * chi2
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    q = _unpack(sol.x, n, collocated)
    stride = 3 if collocated else 4
    idx = 1 + stride * np.arange(requested)
    err = np.log(_model(sol.x, s, n, collocated, frf.order, fv, dt) / H)
    rmse = float(np.sqrt(np.sum(gamma2 * np.abs(err) ** 2) / np.sum(gamma2)))
    at_modes = np.array([p.coherence for p in peaks[:requested]])
    f_hz = q["w"][:requested] / (2 * np.pi)
    zeta = q["z"][:requested]
    if collocated:
        dphi0 = np.sqrt(q["g"][:requested])
        return ModalFit(frf.output, True, f_hz, f_hz * std[idx], zeta, zeta * std[idx + 1], dphi0,
                        0.5 * dphi0 * std[idx + 2], q["J"], q["J"] * std[0], q["g"][:requested], fv,
                        band, rmse, at_modes, chi2, frf, sol.x, n)
    return ModalFit(frf.output, False, f_hz, f_hz * std[idx], zeta, zeta * std[idx + 1], None, None, None, None,
                    q["g"][:requested], 0.0, band, rmse, at_modes, chi2, frf, sol.x, n)
