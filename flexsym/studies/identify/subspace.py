"""Poles from input-output samples: PO-MOESP subspace identification, stabilisation diagram, pole selection.

PO-MOESP (Verhaegen 1994; Katayama, *Subspace Methods for System Identification*, Sect. 9.6):
block Hankel matrices of i past and i future samples of u and y, the LQ factorisation of
[U_f; U_p; Y_p; Y_f], and the SVD of the part of Y_f that the past (U_p, Y_p, the instrument)
explains once U_f is projected out. Its left singular vectors span the extended observability
matrix Gamma = [C; CA; ...; CA^(i-1)], so for each order n, A = Gamma_up^+ Gamma_down (shift
invariance) and its eigenvalues are the discrete poles z = exp(s dt). The past-output instrument
makes the estimate consistent with coloured output noise; an initial transient is part of the
state sequence, so records that start from rest need no special care. One LQ and one SVD serve
every order of the stabilisation diagram.

Written out rather than taken from `nfoursid` (the same PO-MOESP): that package reads a pandas
DataFrame and per order re-estimates the state sequence and a full (A, B, C, D, K) model; the
diagram wants only the eigenvalues of A at a dozen orders from one factorisation, twenty lines of numpy.

Selection (the issue's rules): a pole is *stable* at order n when order n - 2 has one within
STABLE_FREQ in frequency and STABLE_DAMPING (relative) in damping. Stable poles are grouped by
frequency; a group is a physical mode when it is stable over at least MIN_STABLE_ORDERS orders,
its damping is below MAX_DAMPING, it lies inside the excited band, and it is not a pole of the
input (an undamped line of the input's own AR model, which a sum of sines would put into any
model of u -> y).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

STABLE_FREQ = 0.01
"""Relative frequency change allowed between consecutive orders for a stable pole."""
STABLE_DAMPING = 0.25
"""Relative damping change allowed between consecutive orders for a stable pole."""
MAX_DAMPING = 0.2
MIN_STABLE_ORDERS = 5
"""Of the 11 orders of the default diagram: a noise pole that lines up over 3 consecutive orders is not rare."""
INPUT_POLE_DAMPING = 0.002
"""An AR pole of the input this lightly damped is a sinusoid of the input, not of the arm."""


def poles_to_modal(z: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(f_hz, zeta) of discrete poles z = exp(s dt): s = ln(z) / dt, omega = |s|, zeta = -Re s / |s|."""
    s = np.log(np.asarray(z, dtype=complex)) / dt
    w = np.abs(s)
    with np.errstate(invalid="ignore", divide="ignore"):
        return w / (2 * np.pi), np.where(w > 0, -s.real / w, 1.0)


def modal_to_poles(f_hz: np.ndarray, zeta: np.ndarray, dt: float) -> np.ndarray:
    """Upper-half-plane discrete poles of modes (f_hz, zeta): exp(omega (-zeta + j sqrt(1 - zeta^2)) dt)."""
    w = 2 * np.pi * np.asarray(f_hz)
    z = np.asarray(zeta)
    return np.exp(w * (-z + 1j * np.sqrt(np.maximum(1 - z**2, 0.0))) * dt)


def _hankel(x: np.ndarray, start: int, rows: int, cols: int) -> np.ndarray:
    return np.lib.stride_tricks.sliding_window_view(x[start : start + rows + cols - 1], cols)[:rows]


def moesp_poles(u: np.ndarray, y: np.ndarray, orders: list[int], block_rows: int) -> dict[int, np.ndarray]:
    """Discrete poles of the PO-MOESP model of u -> y at each order (see the module notes)."""
    i = block_rows
    j = len(u) - 2 * i + 1
    Z = np.vstack([_hankel(u, i, i, j), _hankel(u, 0, i, j), _hankel(y, 0, i, j), _hankel(y, i, i, j)])
    L = scipy.linalg.qr(Z.T / math.sqrt(j), mode="r")[0][: 4 * i].T
    U, s, _ = np.linalg.svd(L[3 * i : 4 * i, i : 3 * i])
    out = {}
    for n in orders:
        gamma = U[:, :n] * np.sqrt(s[:n])
        A = np.linalg.lstsq(gamma[:-1], gamma[1:], rcond=None)[0]
        out[n] = np.linalg.eigvals(A)
    return out


def input_poles(u: np.ndarray, order: int, dt: float) -> np.ndarray:
    """Frequencies (Hz) of the input's own undamped lines: lightly damped poles of its least-squares AR model."""
    X = np.lib.stride_tricks.sliding_window_view(u, order + 1)
    a = np.linalg.lstsq(X[:, :-1][:, ::-1], X[:, -1], rcond=None)[0]
    roots = np.roots(np.concatenate([[1.0], -a]))
    roots = roots[roots.imag > 0]
    f, zeta = poles_to_modal(roots, dt)
    return f[np.abs(zeta) < INPUT_POLE_DAMPING]


@dataclass(frozen=True)
class Stabilisation:
    """The stabilisation diagram: poles (upper half plane) at each model order, and the selection."""

    orders: tuple[int, ...]
    freq_hz: tuple[np.ndarray, ...]  #: per order
    damping: tuple[np.ndarray, ...]  #: per order
    stable: tuple[np.ndarray, ...]  #: per order, bool
    modes_hz: np.ndarray  #: selected physical modes (median over the stable orders), ascending
    modes_zeta: np.ndarray
    modes_orders: np.ndarray  #: number of orders each selected mode is stable over
    band_hz: tuple[float, float]
    input_lines_hz: np.ndarray  #: input poles refused as modes


def stabilisation(poles: dict[int, np.ndarray], dt: float, band: tuple[float, float],
                  input_lines_hz: np.ndarray) -> Stabilisation:
    """Mark the stable poles across orders and select the physical modes (module notes)."""
    orders = tuple(sorted(poles))
    fz = []
    for n in orders:
        p = poles[n][poles[n].imag > 0]
        f, zeta = poles_to_modal(p, dt)
        order = np.argsort(f)
        fz.append((f[order], zeta[order]))
    stable = [np.zeros(len(fz[0][0]), bool)]
    for k in range(1, len(orders)):
        f, zeta = fz[k]
        f_prev, z_prev = fz[k - 1]
        flags = np.zeros(len(f), bool)
        for m in range(len(f)):
            if len(f_prev):
                j = int(np.argmin(np.abs(f_prev - f[m])))
                flags[m] = (abs(f_prev[j] - f[m]) < STABLE_FREQ * f[m]
                            and abs(z_prev[j] - zeta[m]) < STABLE_DAMPING * abs(zeta[m]))
        stable.append(flags)
    # group the stable poles by frequency (each group at most one pole per order)
    members = sorted((f, z, k) for k, ((fs, zs), st) in enumerate(zip(fz, stable, strict=True))
                     for f, z, s in zip(fs, zs, st, strict=True) if s)
    groups: list[list[tuple[float, float, int]]] = []
    for m in members:
        if groups and abs(m[0] - np.median([g[0] for g in groups[-1]])) < STABLE_FREQ * m[0]:
            groups[-1].append(m)
        else:
            groups.append([m])
    picked = []
    for g in groups:
        f_med = float(np.median([x[0] for x in g]))
        z_med = float(np.median([x[1] for x in g]))
        count = len({x[2] for x in g})
        is_input = np.any(np.abs(input_lines_hz - f_med) < STABLE_FREQ * f_med)
        if count >= MIN_STABLE_ORDERS and 0 < z_med < MAX_DAMPING and band[0] <= f_med <= band[1] and not is_input:
            picked.append((f_med, z_med, count))
    picked.sort()
    arr = np.array(picked).reshape(-1, 3)
    return Stabilisation(orders, tuple(f for f, _ in fz), tuple(z for _, z in fz), tuple(stable),
                         arr[:, 0], arr[:, 1], arr[:, 2].astype(int), band, np.asarray(input_lines_hz))
