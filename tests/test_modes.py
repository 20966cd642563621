"""Numeric modes (flexsym.model.modes): no root skipped for any payload, orthonormal shapes, identified override,
and the paper's numbers for the dma arm (Sect. 4)."""

import contextlib
import dataclasses
import importlib
import math
import signal

import numpy as np
import pytest
from fe_beam import fe_lambdas, fe_lambdas_with_error

from flexsym.files.armfile import preset
from flexsym.model.arm import Payload

fm = importlib.import_module("flexsym.model.modes")  # the module; `flexsym.model.modes` on the package is fx.modes

PAPER_HZ = np.array([14.4, 34.2, 69.3])  # measured (Sect. 4)
PAPER_DPHI0 = np.array([11.7699, 16.4439, 8.6898])  # phi_i'(0) printed in Sect. 4


@contextlib.contextmanager
def deadline(seconds: float):
    """Fail (instead of hanging the suite) if the block runs longer than `seconds` (the search takes ~0.1 s)."""
    def expired(*_):
        raise TimeoutError(f"did not finish within {seconds} s")

    old = signal.signal(signal.SIGALRM, expired)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def _ratio_cases() -> list[fm.BeamRatios]:
    rng = np.random.default_rng(7)
    fixed = [fm.BeamRatios(*v) for v in [
        (0.0087, 0.0, 0.0),  # the dma arm
        (0.0, 0.0, 0.0), (1e-8, 0.0, 0.0),  # (almost) no hub: pinned
        (1e-8, 100.0, 100.0), (0.0, 1e4, 1e4),  # huge payload on a free hub
        (1.0, 100.0, 0.0), (1.0, 0.0, 100.0),  # huge tip mass / huge tip inertia alone
        (100.0, 0.0, 0.0), (1e4, 0.0, 0.0), (1e12, 0.0, 0.0),  # heavy hub, no payload: nearly clamped-free
        (1e8, 100.0, 100.0),  # nearly clamped-clamped
    ]]
    return fixed + [fm.BeamRatios(*(10 ** rng.uniform([-6, -4, -4], [6, 3, 3]))) for _ in range(4)]


RATIOS = _ratio_cases()
IDS = [f"mu0={r.mu0:.3g},mup={r.mup:.3g},etap={r.etap:.3g}" for r in RATIOS]
N20 = 20


@pytest.mark.parametrize("r", RATIOS, ids=IDS)
def test_no_root_is_skipped(r):
    """Up to 20 modes: the Wittrick-Williams count, a dense sign-change scan of the determinant and an FE
    model (100 elements, non-dimensional: l = rho = EI = 1) all see the same eigenvalues."""
    with deadline(5):
        lam = fm.roots(r, N20)
    assert np.all(np.diff(lam) > 0)
    # count between consecutive roots: i flexible + the rigid mode
    mids = np.concatenate([[lam[0] / 2], 0.5 * (lam[:-1] + lam[1:]), [lam[-1] + 0.5 * (lam[-1] - lam[-2])]])
    assert [fm.eigen_count(x, r) for x in mids] == list(range(1, N20 + 2))
    # dense scan, step 0.05: the smallest root spacing of these cases is 0.21, so no cell holds two roots and
    # every root, a skipped one too, shows as a sign change. (It starts at lambda_1/4: below that the
    # determinant is at its rounding level; the FE count covers that range.)
    grid = np.arange(lam[0] / 4, mids[-1], 0.05)
    v = np.array([fm.characteristic(x, r) for x in grid])
    idx = np.nonzero(np.sign(v[:-1]) != np.sign(v[1:]))[0]
    assert idx.size == N20
    assert np.all((grid[idx] <= lam) & (lam <= grid[idx + 1]))
    # FE: same count below each midpoint (FE bounds from above), and the same values within its error band
    fe, disc, rnd = fe_lambdas_with_error(1.0, 1.0, 1.0, r.mu0, r.mup, r.etap, elements=100, count=N20)
    full = fe_lambdas(1.0, 1.0, 1.0, r.mu0, r.mup, r.etap, elements=100)
    assert [int(np.sum(full < x)) + 1 for x in mids] == list(range(1, N20 + 2))
    assert np.all(np.abs(fe - lam) <= disc + rnd), np.abs(fe - lam) / (disc + rnd)


def _composite_gauss(length: float, pieces: int = 40, order: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """Nodes and weights on [0, l], independent of the 160-point rule inside flexsym.model.modes."""
    xg, wg = np.polynomial.legendre.leggauss(order)
    edges = np.linspace(0, length, pieces + 1)
    h = np.diff(edges)[:, None]
    return (edges[:-1, None] + h * (xg + 1) / 2).ravel(), (h * wg / 2).ravel()


@pytest.mark.parametrize(("Mp", "Jp"), [(0.0, 0.0), (0.3, 2e-3), (5.0, 0.05)])
def test_first_ten_modes_are_orthonormal(Mp, Jp):
    """int rho phi_i phi_j + J0 phi_i'(0) phi_j'(0) + Mp phi_i(l) phi_j(l) + Jp phi_i'(l) phi_j'(l) = delta_ij
    to 1e-9 (measured ~1e-14): Modes.mass_matrix and an independent composite Gauss rule (exact for these
    shapes: 640 points on 10 half-waves)."""
    arm = dataclasses.replace(preset("dma"), payload=Payload(Mp, Jp))
    m = fm.compute_modes(arm, 10)
    np.testing.assert_allclose(m.mass_matrix(), np.eye(10), atol=1e-9, rtol=0)
    b = arm.beam
    xq, wq = _composite_gauss(b.length)
    phi = m.shape(xq)
    d0 = m.shape(0.0, 1)[:, 0]
    M = (b.rho * (phi * wq) @ phi.T + arm.J0 * np.outer(d0, d0) + Mp * np.outer(m.phi_tip, m.phi_tip)
         + Jp * np.outer(m.dphi_tip, m.dphi_tip))
    np.testing.assert_allclose(M, np.eye(10), atol=1e-9, rtol=0)
    assert np.all(m.dphi0 > 0)  # sign convention
    np.testing.assert_allclose(m.dphi0, d0, rtol=1e-13)


@pytest.mark.parametrize(("Mp", "Jp"), [(0.0, 0.0), (0.3, 2e-3)])
def test_shapes_satisfy_the_boundary_conditions(Mp, Jp):
    """Eq. (1) for a free vibration, on each normalised shape: w(0) = 0, EI phi''(0) = -J0 omega^2 phi'(0),
    EI phi''(l) = Jp omega^2 phi'(l), EI phi'''(l) = -Mp omega^2 phi(l); residuals <= 1e-9 of the terms.
    Also phi' and phi'' agree with central differences of phi (truncation h^2 phi''''/6 ~ 1e-7 relative)."""
    arm = dataclasses.replace(preset("dma"), payload=Payload(Mp, Jp))
    m = fm.compute_modes(arm, 8)
    b, w2 = arm.beam, m.omega_model**2
    l = b.length
    d = [m.shape(np.array([0.0, l]), k) for k in range(4)]
    scale = [np.max(np.abs(m.shape(np.linspace(0, l, 200), k)), axis=1) for k in range(4)]
    assert np.all(np.abs(d[0][:, 0]) <= 1e-9 * scale[0])
    assert np.all(np.abs(b.EI * d[2][:, 0] + arm.J0 * w2 * d[1][:, 0]) <= 1e-9 * b.EI * scale[2])
    assert np.all(np.abs(b.EI * d[2][:, 1] - Jp * w2 * d[1][:, 1]) <= 1e-9 * b.EI * scale[2])
    assert np.all(np.abs(b.EI * d[3][:, 1] + Mp * w2 * d[0][:, 1]) <= 1e-9 * b.EI * scale[3])
    x, h = np.linspace(0.05, l - 0.05, 7), 1e-5
    for k in (1, 2):
        fd = (m.shape(x + h, k - 1) - m.shape(x - h, k - 1)) / (2 * h)
        assert np.all(np.abs(fd - m.shape(x, k)) <= 1e-6 * scale[k][:, None])


def test_identified_values_override():
    ident, model = preset("dma-identified"), preset("dma")
    mi, mm = fm.compute_modes(ident, 5), fm.compute_modes(model, 5)
    np.testing.assert_array_equal(mi.frequencies_hz[:3], PAPER_HZ)  # exactly 2 pi f / 2 pi
    np.testing.assert_array_equal(mi.dphi0[:3], PAPER_DPHI0)
    np.testing.assert_array_equal(mi.omega[3:], mm.omega[3:])  # beyond the file's list: the beam model
    np.testing.assert_array_equal(mi.dphi0[3:], mm.dphi0[3:])
    np.testing.assert_array_equal(mi.lam, mm.lam)  # shapes and tip values stay the beam model's
    np.testing.assert_array_equal(mi.phi_tip, mm.phi_tip)
    np.testing.assert_array_equal(mi.omega_model, mm.omega)
    np.testing.assert_array_equal(mi.zeta, [1e-4, 1e-3, 8e-3, 8e-3, 8e-3])  # the last damping repeats
    # frequencies without dphi0: only omega is replaced
    spec = dataclasses.replace(model.modes, frequencies_hz=(14.0, 35.0, 70.0))
    mf = fm.compute_modes(dataclasses.replace(model, modes=spec))
    np.testing.assert_array_equal(mf.frequencies_hz, [14.0, 35.0, 70.0])
    np.testing.assert_array_equal(mf.dphi0, mm.dphi0[:3])


# ---------------------------------------------------------------------------------------------
# The paper's numbers (Sect. 4)


def test_dma_model_frequencies_against_measured():
    """The beam model of the dma arm from its physical data: 14.220 / 34.384 / 69.401 Hz against the measured
    14.4 / 34.2 / 69.3 Hz, i.e. -1.25 %, +0.54 %, +0.15 %. The paper's 'below 1 %' is for its identified
    model; from the physical data the first mode is 1.25 % low. Tolerance 1.5 %, just above what we get."""
    m = fm.compute_modes(preset("dma"))
    err = m.frequencies_hz / PAPER_HZ - 1
    assert np.all(np.abs(err) < 0.015), err
    np.testing.assert_allclose(err, [-0.01249, 0.00539, 0.00145], atol=5e-5)  # the numbers of the README
    # the same frequencies from the FE beam (80 elements, error band ~1e-8 relative)
    b = preset("dma").beam
    fe, disc, rnd = fe_lambdas_with_error(b.length, b.EI, b.rho, 1.888e-3, count=3)
    assert np.all(np.abs(fe - m.lam) <= disc + rnd)


def test_dma_dphi0_against_paper():
    """phi_i'(0) of the beam model against the paper's 11.7699 / 16.4439 / 8.6898: agreement to 1.7e-5, 4.9e-6,
    2.3e-5 relative (the paper's 6 digits); tested to 5e-5."""
    m = fm.compute_modes(preset("dma"))
    np.testing.assert_allclose(m.dphi0, PAPER_DPHI0, rtol=5e-5)
    assert math.isclose(m.J, 0.074323365, rel_tol=1e-8)


def test_scalar_boundary_values_match_the_basis():
    """The boundary conditions' scalar evaluation (`_basis_at`) is the vectorised `_basis` at the ends, to
    rounding, for every derivative and a root-search range of lambda."""
    for lam in (0.5, 4.7, 31.0, 120.0):
        for xi in (0.0, 1.0):
            ref = np.array([fm._basis(lam, np.array([xi]), k)[:, 0] for k in range(4)])
            np.testing.assert_allclose(fm._basis_at(lam, xi), ref, rtol=1e-15, atol=1e-300)


def test_a_payload_beyond_any_arm_is_refused_not_crashed() -> None:
    # found by the arm-file fuzz (tests/test_fuzz_borders.py): at Mp / (rho l) ~ 7e14 the determinant keeps no digit
    # of the link, and the root search must say so instead of failing inside Brent's method
    import dataclasses

    from flexsym.errors import InputError
    from flexsym.files.armfile import preset
    from flexsym.model.arm import Payload
    from flexsym.model.modes import compute_modes

    absurd = dataclasses.replace(preset("dma"), payload=Payload(3.5e14, 0.0))
    with pytest.raises(InputError, match="cannot be solved in double precision"):
        compute_modes(absurd, 3)
