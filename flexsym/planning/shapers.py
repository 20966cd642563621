"""Input shapers: the classical competitors to a flat-output rest-to-rest planner.

An input shaper is a short train of impulses ``sum_i A_i delta(t - t_i)``; convolving any
reference command with it cancels (or bounds) the residual vibration of a lightly damped
mode.  In the style of Klipper's ``klippy/extras/shaper_defs.py`` each shaper is one small
pure function of ``(f_hz, zeta)`` returning a :class:`Shaper`, and :data:`SHAPERS` lists them.

Conventions (used throughout):

* ``f_hz`` is the *undamped* natural frequency in Hz, ``omega = 2 pi f_hz``;
  ``zeta`` in [0, 1) the damping ratio; ``omega_d = omega sqrt(1 - zeta^2)``.
* ``Td = 2 pi / omega_d`` is the damped period; ``K = exp(-zeta pi / sqrt(1 - zeta^2))``
  is the decay of the mode over half a damped period.
* Shaper times are in seconds, the first impulse is at 0 and the amplitudes sum to 1, so
  a shaped command reaches the same final value as the reference.

References:

* N. C. Singer and W. P. Seering, "Preshaping command inputs to reduce system vibration",
  ASME J. Dyn. Sys., Meas., Control 112(1):76-82, 1990 (ZV, ZVD, the V(omega, zeta) formula).
* T. Singh and S. R. Vadali, "Robust time-delay control", ASME J. Dyn. Sys., Meas.,
  Control 115(2A):303-306, 1993 (ZVD^n as ZV convolved n+1 times, hence ZVDD).
* W. Singhose, W. Seering and N. Singer, "Residual vibration reduction using vector diagrams
  to generate shaping inputs", ASME J. Mech. Design 116(2):654-659, 1994 (EI shaper).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import brentq, root

from flexsym.errors import InputError

__all__ = [
    "SHAPERS",
    "Shaper",
    "convolve",
    "ei",
    "insensitivity",
    "multi_mode",
    "residual_vibration",
    "sensitivity_curve",
    "shape",
    "shaper_duration",
    "zv",
    "zvd",
    "zvdd",
]

# Relative tolerance under which two impulse times count as the same instant (convolution
# of equal-frequency shapers produces coincident times that differ only by rounding).
_TIME_MERGE_RTOL = 1e-9
# A shaper's amplitudes must sum to 1 to this tolerance (final value preserved).
_SUM_TOL = 1e-9


@dataclass(frozen=True, eq=False)
class Shaper:
    """An impulse train ``sum_i amplitudes[i] * delta(t - times[i])``.

    ``times`` in seconds, strictly increasing, ``times[0] == 0``; ``amplitudes`` sum to 1.
    Both arrays are stored as read-only float copies so the dataclass is frozen in fact,
    not only in name.  (``eq=False``: element-wise array comparison has no single truth
    value; compare ``amplitudes`` and ``times`` with ``np.allclose`` instead.)
    """

    amplitudes: np.ndarray
    times: np.ndarray
    name: str

    def __post_init__(self) -> None:
        a = np.array(self.amplitudes, dtype=float)
        t = np.array(self.times, dtype=float)
        if a.ndim != 1 or a.size == 0:
            raise InputError("Shaper amplitudes must be a non-empty 1-D array")
        if t.shape != a.shape:
            raise InputError(f"Shaper times has shape {t.shape}, amplitudes has shape {a.shape}")
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(t))):
            raise InputError("Shaper amplitudes and times must be finite")
        if t[0] != 0.0:
            raise InputError(f"Shaper times must start at 0, got times[0] = {t[0]!r}")
        if np.any(np.diff(t) <= 0.0):
            raise InputError("Shaper times must be strictly increasing")
        if abs(a.sum() - 1.0) > _SUM_TOL:
            raise InputError(f"Shaper amplitudes must sum to 1, got {a.sum()!r}")
        a.setflags(write=False)
        t.setflags(write=False)
        object.__setattr__(self, "amplitudes", a)
        object.__setattr__(self, "times", t)


# ----------------------------------------------------------------------------- validation


def _check_freq(f_hz: float, name: str = "f_hz") -> float:
    f = float(f_hz)
    if not (math.isfinite(f) and f > 0.0):
        raise InputError(f"{name} must be finite and > 0, got {f_hz!r}")
    return f


def _check_freqs(f_hz: ArrayLike, name: str = "f_hz") -> np.ndarray:
    f = np.asarray(f_hz, dtype=float)
    if f.size == 0 or not np.all(np.isfinite(f)) or np.any(f <= 0.0):
        raise InputError(f"{name} must be finite and > 0 (every element), got {f_hz!r}")
    return f


def _check_zeta(zeta: float, name: str = "zeta") -> float:
    z = float(zeta)
    # `not (0 <= z < 1)` also rejects NaN.
    if not (0.0 <= z < 1.0):
        raise InputError(f"{name} must be in [0, 1), got {zeta!r}")
    return z


def _check_vtol(v_tol: float, name: str = "v_tol") -> float:
    v = float(v_tol)
    if not (0.0 < v < 1.0):
        raise InputError(f"{name} must be in (0, 1), got {v_tol!r}")
    return v


def _check_shaper(shaper: object) -> Shaper:
    if not isinstance(shaper, Shaper):
        raise InputError(f"shaper must be a flexsym.planning.shapers.Shaper, got {type(shaper).__name__}")
    return shaper


def _damped(f_hz: float, zeta: float) -> tuple[float, float]:
    """(K, Td): decay over half a damped period and the damped period, for the ZV family."""
    f = _check_freq(f_hz)
    z = _check_zeta(zeta)
    s = math.sqrt(1.0 - z * z)
    return math.exp(-z * math.pi / s), 1.0 / (f * s)


# -------------------------------------------------------------------------- the shapers


def _binomial_zv(f_hz: float, zeta: float, n: int, name: str) -> Shaper:
    # ZV^n: amplitudes C(n, i) K^i / (1 + K)^n at i * Td / 2.  n = 1, 2, 3 are ZV, ZVD, ZVDD.
    K, Td = _damped(f_hz, zeta)
    i = np.arange(n + 1)
    binom = np.array([math.comb(n, k) for k in i], dtype=float)
    amps = binom * K**i / (1.0 + K) ** n
    return Shaper(amps, 0.5 * Td * i, name)


def zv(f_hz: float, zeta: float) -> Shaper:
    """Zero-vibration shaper (Singer & Seering 1990).

    ``A = [1, K] / (1 + K)`` at ``t = [0, Td/2]``: V(omega_design, zeta) = 0.
    """
    return _binomial_zv(f_hz, zeta, 1, "zv")


def zvd(f_hz: float, zeta: float) -> Shaper:
    """Zero-vibration-and-derivative shaper (Singer & Seering 1990).

    ``A = [1, 2K, K^2] / (1 + K)^2`` at ``t = [0, Td/2, Td]``: V and dV/domega vanish at the
    design frequency.
    """
    return _binomial_zv(f_hz, zeta, 2, "zvd")


def zvdd(f_hz: float, zeta: float) -> Shaper:
    """Zero-vibration, first and second derivative shaper (Singer & Seering 1990; Singh &
    Vadali 1993 for the closed form as ZV convolved with itself three times).

    ``A = [1, 3K, 3K^2, K^3] / (1 + K)^3`` at ``t = [0, Td/2, Td, 3Td/2]``.
    """
    return _binomial_zv(f_hz, zeta, 3, "zvdd")


def _ei_residuals(x: np.ndarray, zeta: float, v_tol: float) -> list[float]:
    # Non-dimensional EI equations: times as tau = t / Td, frequencies as r = omega / omega_m,
    # so omega_d t = 2 pi r tau and zeta omega t = 2 pi r tau zeta / sqrt(1 - zeta^2).
    a1, a3, tau2, tau3, r_lo, r_hi = x
    amps = np.array([a1, 1.0 - a1 - a3, a3])
    tau = np.array([0.0, tau2, tau3])
    # d/dr of the exponent below; the sum's magnitude is V(r).
    rate = 2.0 * np.pi * (zeta / math.sqrt(1.0 - zeta * zeta) * (tau - tau3) + 1j * tau)

    def terms(r: float) -> np.ndarray:
        # A_i e^{-zeta omega (t_N - t_i)} e^{i omega_d t_i}
        return amps * np.exp(r * rate)

    at_design = terms(1.0)
    vec = complex(at_design.sum())
    # dV/dr = Re(conj(S) S') / |S|; the numerator alone is zero at the hump's peak.
    slope = float((np.conj(vec) * (at_design * rate).sum()).real)
    lo, hi = complex(terms(r_lo).sum()), complex(terms(r_hi).sum())
    return [abs(vec) - v_tol, slope, lo.real, lo.imag, hi.real, hi.imag]


@functools.lru_cache(maxsize=256)
def _ei_nondimensional(zeta: float, v_tol: float) -> tuple[float, float, float, float, float]:
    """(a1, a2, a3, tau2, tau3) of the EI shaper, times in units of Td, from its equations.

    Continuation in zeta from the exact undamped solution: each MINPACK hybrd solve starts
    at the previous one, which keeps it on the EI branch.  The branch ends (no positive
    3-impulse EI with two zeros) near zeta ~ 0.3-0.6 depending on v_tol.
    """
    # Undamped closed form: A = [(1+V)/4, (1-V)/2, (1+V)/4] at [0, T/2, T]; V(r) is
    # |A2 + 2 A1 cos(pi r)|, zero where cos(pi r) = -(1-V)/(1+V).
    c0 = math.acos(-(1.0 - v_tol) / (1.0 + v_tol)) / math.pi
    x = np.array([(1.0 + v_tol) / 4.0, (1.0 + v_tol) / 4.0, 0.5, 1.0, c0, 2.0 - c0])
    no_ei = InputError(
        f"no extra-insensitive shaper exists for zeta={zeta!r} with v_tol={v_tol!r} "
        "(the 3-impulse EI solution branch ends; use a smaller zeta or v_tol)"
    )
    n_steps = math.ceil(zeta / 0.025)
    for z in np.linspace(0.0, zeta, n_steps + 1)[1:]:
        sol = root(_ei_residuals, x, args=(float(z), v_tol), method="hybr", options={"xtol": 1e-13})
        # Judge by the residual, not sol.success: hybrd reports "xtol too small" when it has
        # already converged to machine precision.
        if max(abs(e) for e in _ei_residuals(sol.x, float(z), v_tol)) > 1e-11:
            raise no_ei
        x = sol.x
    a1, a3, tau2, tau3, r_lo, r_hi = (float(v) for v in x)
    a2 = 1.0 - a1 - a3
    # Reject a solution that left the EI branch (non-positive impulse, zeros not bracketing
    # the design frequency): it would satisfy the equations but not be an EI shaper.
    if min(a1, a2, a3) <= 0.0 or not (0.0 < tau2 < tau3) or not (0.0 < r_lo < 1.0 < r_hi < 2.0):
        raise no_ei
    return a1, a2, a3, tau2, tau3


def ei(f_hz: float, zeta: float, v_tol: float = 0.05) -> Shaper:
    """Extra-insensitive (EI) shaper (Singhose, Seering & Singer 1994).

    Defining equations (ibid.): three impulses with amplitudes summing to 1;
    ``V(omega_m) = v_tol`` and ``dV/domega(omega_m) = 0`` at the design frequency omega_m
    (the middle hump of the sensitivity curve peaks there, at exactly v_tol); ``V = 0``
    (cosine and sine sums both zero) at one frequency below and one above omega_m.  Then
    V <= v_tol over the whole band between the two outer crossings.

    Undamped, the closed form (ibid.) is ``A = [(1+V)/4, (1-V)/2, (1+V)/4]`` at
    ``[0, Td/2, Td]`` with ``V = v_tol``; the zeros lie where ``cos(pi omega/omega_m) =
    -(1-V)/(1+V)`` (0.860 and 1.140 of design at 5 %).

    Damped, the same equations are solved numerically (continuation in zeta from the closed
    form).  The amplitudes agree to ~1e-3 (zeta <= 0.3) with Singhose's published damped-EI
    curve fits, as used in Klipper's ``shaper_defs.py`` ``get_ei_shaper``; those fits fix
    ``t3 = Td`` instead of placing the hump's peak on omega_m, so their peak sits slightly
    below the design frequency (0.996 omega_m at zeta = 0.1) and their V(omega_m) is off
    v_tol by the fit error.  Here ``t3`` comes out slightly shorter than Td (0.996 Td at
    zeta = 0.1, 0.977 Td at 0.3).  Not used: the shortcut ``[a1, a2 K, a1 K^2]`` normalised,
    which gives V(omega_m) = 0.036 instead of 0.05 at zeta = 0.1 and has no zeros.

    Raises InputError if no positive 3-impulse EI exists (zeta above about 0.5 at
    v_tol = 0.05, 0.4 at 0.1, 0.25 at 0.25).
    """
    _, Td = _damped(f_hz, zeta)
    v = _check_vtol(v_tol)
    a1, a2, a3, tau2, tau3 = _ei_nondimensional(float(zeta), v)
    return Shaper(np.array([a1, a2, a3]), np.array([0.0, tau2 * Td, tau3 * Td]), "ei")


SHAPERS: dict[str, Callable[..., Shaper]] = {"zv": zv, "zvd": zvd, "zvdd": zvdd, "ei": ei}
"""Name -> shaper function ``(f_hz, zeta, **kw) -> Shaper``."""


# ---------------------------------------------------------------- combining shapers


def shaper_duration(shaper: Shaper) -> float:
    """Time of the last impulse, t_N (s): the delay a shaper adds to any move."""
    return float(_check_shaper(shaper).times[-1])


def convolve(*shapers: Shaper) -> Shaper:
    """Multi-mode shaper as the convolution of shapers (Singer & Seering 1990).

    ``(sum_i A_i delta(t - t_i)) * (sum_j B_j delta(t - s_j)) = sum_ij A_i B_j delta(t - t_i - s_j)``:
    times add, amplitudes multiply; impulses at coincident times (relative 1e-9 of the
    duration) are merged.  The result zeroes every mode any factor zeroes, because V of a
    convolution is the product of the factors' V.  With no argument: the identity (one
    unit impulse at 0).
    """
    if not shapers:
        return Shaper(np.array([1.0]), np.array([0.0]), "none")
    for s in shapers:
        _check_shaper(s)
    amps = np.array([1.0])
    times = np.array([0.0])
    for s in shapers:
        amps = np.outer(amps, s.amplitudes).ravel()
        times = np.add.outer(times, s.times).ravel()
    order = np.argsort(times, kind="stable")
    amps, times = amps[order], times[order]
    tol = _TIME_MERGE_RTOL * max(float(times[-1]), 1e-300)
    # Start a new group wherever the gap to the previous time exceeds the tolerance.
    group = np.concatenate([[0], np.cumsum(np.diff(times) > tol)])
    merged_amps = np.bincount(group, weights=amps)
    # Earliest time of each group keeps the first impulse exactly at 0.
    first = np.concatenate([[True], np.diff(group) > 0])
    merged_times = times[first]
    merged_amps = merged_amps / merged_amps.sum()  # remove rounding drift of the products
    return Shaper(merged_amps, merged_times, "*".join(s.name for s in shapers))


def multi_mode(kind: str, freqs_hz: Sequence[float], zetas: float | Sequence[float], **kw: float) -> Shaper:
    """Convolution of one ``SHAPERS[kind]`` shaper per mode (Singer & Seering 1990).

    ``zetas`` is one damping ratio for all modes or one per mode; ``kw`` (e.g. ``v_tol`` for
    ``"ei"``) is passed to every factor.
    """
    if kind not in SHAPERS:
        raise InputError(f"kind must be one of {sorted(SHAPERS)}, got {kind!r}")
    freqs = [float(f) for f in np.atleast_1d(np.asarray(freqs_hz, dtype=float))]
    if not freqs:
        raise InputError("freqs_hz must list at least one frequency")
    z = np.atleast_1d(np.asarray(zetas, dtype=float))
    if z.size == 1:
        z = np.full(len(freqs), z[0])
    if z.size != len(freqs):
        raise InputError(f"zetas has {z.size} entries but freqs_hz has {len(freqs)}")
    return convolve(*(SHAPERS[kind](f, float(zi), **kw) for f, zi in zip(freqs, z, strict=True)))


# ---------------------------------------------------------------- vibration measures


def residual_vibration(shaper: Shaper, f_hz: ArrayLike, zeta: float) -> float | np.ndarray:
    """Residual vibration V(omega, zeta) as a fraction (1.0 = unshaped; 0.05 = 5 %).

    Singer & Seering (1990): ``V = exp(-zeta omega t_N) sqrt(C^2 + S^2)`` with
    ``C = sum_i A_i exp(zeta omega t_i) cos(omega_d t_i)``, ``S`` likewise with ``sin``.
    V is the ratio of the vibration amplitude left by the shaped step to that of the
    unshaped step, each measured the same time after its command has finished (i.e. against
    a single impulse at t_N).  Computed as ``|sum_i A_i exp(-zeta omega (t_N - t_i))
    exp(i omega_d t_i)|`` so large ``zeta omega t`` cannot overflow.

    ``f_hz`` may be an array (any shape): the result has its shape; a scalar gives a float.
    """
    s = _check_shaper(shaper)
    f = _check_freqs(f_hz)
    z = _check_zeta(zeta)
    w = 2.0 * np.pi * f[..., None]
    t, a = s.times, s.amplitudes
    terms = a * np.exp(-z * w * (t[-1] - t) + 1j * w * math.sqrt(1.0 - z * z) * t)
    v = np.abs(terms.sum(axis=-1))
    return float(v) if v.ndim == 0 else v


def sensitivity_curve(
    shaper: Shaper, f_design_hz: float, zeta: float, ratios: ArrayLike | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Sensitivity curve (Singer & Seering 1990): V at ``ratios * f_design_hz``.

    Returns ``(ratios, V)``; default ratios ``np.linspace(0.5, 1.5, 201)``.
    """
    f0 = _check_freq(f_design_hz, "f_design_hz")
    r = np.linspace(0.5, 1.5, 201) if ratios is None else np.asarray(ratios, dtype=float)
    if r.size == 0 or not np.all(np.isfinite(r)) or np.any(r <= 0.0):
        raise InputError(f"ratios must be finite and > 0, got {ratios!r}")
    return r, np.asarray(residual_vibration(shaper, r * f0, zeta))


def insensitivity(shaper: Shaper, f_hz: float, zeta: float, v_tol: float = 0.05, *, max_ratio: float = 10.0) -> float:
    """Insensitivity (Singhose, Seering & Singer 1994): width of the frequency band around
    ``f_hz`` in which V <= v_tol, as a fraction of ``f_hz``.

    The band is the connected interval containing ``f_hz`` (0 if V(f_hz) > v_tol); its
    edges are located on a grid of step 1e-3 f_hz and refined by Brent's method.  V is
    allowed to touch v_tol inside the band (it does at the design point of an EI shaper),
    with an absolute tolerance of 1e-9.  The search stops at ``max_ratio * f_hz``; a band
    reaching it is cut there (the width is then a lower bound).  Below, the band always
    closes, since V -> sum(A) = 1 as f -> 0.

    Known values, zeta = 0, v_tol = 5 %: ZV 0.0637, ZVD 0.287, ZVDD 0.480, EI 0.399.
    """
    f0 = _check_freq(f_hz)
    z = _check_zeta(zeta)
    v = _check_vtol(v_tol)
    if not (math.isfinite(max_ratio) and max_ratio > 1.0):
        raise InputError(f"max_ratio must be finite and > 1, got {max_ratio!r}")
    tol = 1e-9

    def g(r: float) -> float:
        return float(residual_vibration(shaper, r * f0, z)) - v

    if g(1.0) > tol:
        return 0.0
    step = 1e-3

    def edge(grid: np.ndarray, limit: float) -> float:
        # grid runs outward from r = 1; the edge is between the last inside grid point and
        # the first outside one.
        vals = np.asarray(residual_vibration(shaper, grid * f0, z)) - v
        outside = np.flatnonzero(vals > tol)
        if outside.size == 0:
            return limit
        k = int(outside[0])
        inner = 1.0 if k == 0 else float(grid[k - 1])
        g_inner = g(inner)
        if g_inner >= 0.0:  # touching v_tol within tolerance: no sign change to refine
            return inner
        return float(brentq(g, inner, float(grid[k]), xtol=1e-13, rtol=4 * np.finfo(float).eps))

    n_lo = math.ceil(1.0 / step)
    lower_grid = 1.0 - step * np.arange(1, n_lo)  # stops short of f = 0 (V = 1 there)
    upper_grid = 1.0 + step * np.arange(1, math.ceil((max_ratio - 1.0) / step) + 1)
    upper_grid = np.minimum(upper_grid, max_ratio)
    lo = edge(lower_grid, float(lower_grid[-1]))
    hi = edge(upper_grid, max_ratio)
    return hi - lo


# ---------------------------------------------------------------- applying a shaper


def shape(reference: np.ndarray, dt: float, shaper: Shaper) -> np.ndarray:
    """Convolve a uniformly sampled reference with a shaper (Singer & Seering 1990).

    ``y(t) = sum_i A_i r(t - t_i)``.  The reference may be any signal (rigid-body angle,
    acceleration, torque; time along axis 0).  It is taken to be at rest before its first
    sample (value ``reference[0]``) and after its last (value ``reference[-1]``): a
    rest-to-rest angle ends at a constant, an acceleration or torque at 0.

    Impulse times are not rounded to the grid: an impulse at ``t_i = (k + a) dt`` is split
    as ``A_i (1 - a)`` at sample k and ``A_i a`` at sample k + 1.  The weights keep both the
    area and the centroid of each impulse, so the shaper's times are honoured to first order
    (residual vibration error O((omega dt)^2) instead of O(omega dt) for rounding), and the
    shaped signal keeps the reference's integral and has its first moment shifted by exactly
    ``sum_i A_i t_i``.

    Output length ``len(reference) + ceil(t_N / dt)``: a move of duration T becomes a move
    of duration T + shaper duration.
    """
    s = _check_shaper(shaper)
    x = np.asarray(reference, dtype=float)
    if x.ndim == 0 or x.shape[0] == 0:
        raise InputError("reference must be an array with at least one sample along axis 0")
    if not np.all(np.isfinite(x)):
        raise InputError("reference must be finite")
    h = float(dt)
    if not (math.isfinite(h) and h > 0.0):
        raise InputError(f"dt must be finite and > 0, got {dt!r}")

    pos = s.times / h
    # Times that are grid multiples up to rounding (0.5*Td/dt computed as 49.999999999)
    # snap to the grid, so they do not spill a 1e-12 weight into an extra trailing sample.
    near = np.round(pos)
    pos = np.where(np.abs(pos - near) <= 1e-9 * np.maximum(1.0, pos), near, pos)
    n_extra = math.ceil(pos[-1])
    tail = np.broadcast_to(x[-1], (n_extra,) + x.shape[1:])
    ext = np.concatenate([x, tail], axis=0)  # reference held at its final value
    y = np.zeros_like(ext)

    def add_shifted(k: int, w: float) -> None:
        # y[m] += w * ext[m - k], with ext[m - k] = x[0] for m < k (at rest before start).
        if w == 0.0:
            return
        y[k:] += w * ext[: ext.shape[0] - k]
        y[:k] += w * x[0]

    for a_i, p in zip(s.amplitudes, pos, strict=True):
        k = math.floor(p)
        frac = p - k
        add_shifted(k, a_i * (1.0 - frac))
        if frac > 0.0:
            add_shifted(k + 1, a_i * frac)
    return y
