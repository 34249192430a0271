"""Game-theoretic detection filters (eqs. 3.18-3.34): the inverse-free Riccati against the
thesis's A^-1 form, Algorithm 1, the projector, G_i(z) against its closed form (3.33) and a
simulation, and the DC normalisation lambda_i."""

import control as ct
import numpy as np
import pytest

from ambdesign.lti import freqresp
from ambdesign.detect.gtdf import (G_i_closed_form, design_gtdf, detection_space, projector, riccati,
                                   riccati_thesis_form, steady_state)


def _system(seed, n=6, m=3, p=4):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    A *= 0.95 / np.max(np.abs(np.linalg.eigvals(A)))
    return A, rng.standard_normal((n, m)), rng.standard_normal((p, n))


def test_inverse_free_riccati_equals_thesis_form():
    A, B, C = _system(0)
    Eb = B[:, 1:]
    H = projector(C, detection_space(A, C, Eb).W)
    Q, V, N, gam = 0.5 * np.eye(4), 0.7 * np.eye(4), np.eye(2), 1.0
    P, it = riccati(A, C, Eb, H, Q, V, N, gam)
    M = riccati_thesis_form(A, C, Eb, H, Q, V, N, gam, steps=it + 50)
    np.testing.assert_allclose(np.linalg.inv(M), P, rtol=1e-8, atol=1e-10 * np.abs(P).max())
    np.testing.assert_allclose(steady_state(A, C, Eb, H, Q, V, N, gam), P, rtol=1e-7, atol=1e-9 * np.abs(P).max())
    # the gain of (3.26) from either form
    L1 = 2 * gam * np.linalg.solve(M, C.T) @ np.linalg.inv(V)
    L2 = 2 * gam * P @ C.T @ np.linalg.inv(V)
    np.testing.assert_allclose(L1, L2, rtol=1e-7, atol=1e-10)


def test_projector_annihilates_detection_space():
    A, B, C = _system(1)
    W = detection_space(A, C, B[:, 1:]).W
    H = projector(C, W)
    assert np.abs(H @ C @ W).max() < 1e-12
    np.testing.assert_allclose(H @ H, H, atol=1e-12)
    np.testing.assert_allclose(H, H.T, atol=1e-12)
    assert np.linalg.matrix_rank(H, tol=1e-9) == 4 - 2


def test_algorithm_1_grows_past_ker_c():
    # nuisance inputs with C E_bar = 0: W* must become A E_bar (eq. 3.23) after one iteration
    A, B, C = _system(2)
    Eb = B[:, 1:]
    C = C - (C @ Eb) @ np.linalg.pinv(Eb)  # C E_bar = 0
    sp = detection_space(A, C, Eb)
    assert sp.sigma_min_before < 1e-9 and sp.sigma_min_after > 1e-3 and sp.iterations == 1
    U = np.linalg.svd(A @ Eb, full_matrices=False)[0]
    np.testing.assert_allclose(sp.W @ sp.W.T, U @ U.T, atol=1e-10)


@pytest.fixture(scope="module")
def filt():
    # a minimum-phase example where the virtual-plant UIO exists
    rng = np.random.default_rng(9)
    n, m, p = 5, 2, 3
    A = np.diag([0.9, 0.7, 0.5, -0.3, 1.02])
    B = rng.standard_normal((n, m))
    C = rng.standard_normal((p, n))
    g = design_gtdf(A, B, C, 0, gamma=1e-3, Q=1e-3, V=0.7, N=1.0)
    assert g.existence.exists, g.existence.reason()
    return g


def test_G_i_closed_form_and_lambda(filt):
    g = filt
    assert np.max(np.abs(np.linalg.eigvals(g.A - g.L @ g.C))) < 1  # A - L C stable
    assert g.convergence_margin >= 0
    z = np.exp(1j * np.array([0.01, 0.3, 1.2, 2.5]))
    series = freqresp(g.G_i(), np.angle(z) / (2 * np.pi), 1.0)[:, 0, 0]
    # two evaluations through (C_bar E_i)^+ of a nearly blocked filter agree to ~5e-9
    np.testing.assert_allclose(G_i_closed_form(g, z), series, rtol=1e-7)
    assert abs(g.lam * G_i_closed_form(g, np.array([1.0 + 0j]))[0]) == pytest.approx(1.0, rel=1e-7)  # as above
    # with a small gamma the nuisance is nearly blocked and G_i is close to a pure delay at DC
    assert abs(g.lam - 1.0) < 1e-3


def test_estimator_target_path_is_lambda_G_i(filt):
    """Brute force on the target path: simulate the plant with the target fault only, run the
    [u, y] -> f_hat estimator, and compare with lambda G_i applied to the fault."""
    g = filt
    rng = np.random.default_rng(0)
    N = 300
    t = np.arange(N)
    f = np.sin(0.05 * t)
    u = 0.1 * rng.standard_normal((N, 2))
    P = ct.ss(g.A, np.hstack([g.B, g.B[:, :1]]), g.C, np.zeros((3, 3)), 1)
    y = ct.forced_response(P, t, np.vstack([u.T, f])).outputs.T
    fh = ct.forced_response(g.estimator(1), t, np.hstack([u, y]).T).outputs
    ref = ct.forced_response(g.lam * g.G_i(), t, f).outputs
    # y grows with the plant's unstable mode (to ~4e3 here) and the filters cancel it: the two
    # paths agree to ~5e-10 of max |y|
    np.testing.assert_allclose(np.ravel(fh), np.ravel(ref), atol=1e-8 * np.abs(y).max())
