"""The steady state of the game Riccati equation (3.25) on ill-conditioned models (issue 14,
detect): the doubling solver against scipy's Schur method, python-control's ``dlqe`` and the
brute-force recursion; the fallback from a failed Schur reordering; the checks every solution
passes (residual, stabilising)."""

import control as ct
import numpy as np
import pytest
import scipy.linalg as sla

from ambdesign.detect import gtdf as gt
from ambdesign.detect.gtdf import (GTDFDesignError, dare_doubling, design_gtdf, detection_space, projector,
                                   riccati, riccati_residual, solve_game_riccati)
from ambdesign.numerics import spectral_radius


def _system(seed, n=6, m=3, p=4, radius=1.05):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    A *= radius / np.max(np.abs(np.linalg.eigvals(A)))
    return A, rng.standard_normal((n, m)), rng.standard_normal((p, n))


def _game(seed, q=1e-6, gamma=1e-5, v=0.7, nw=1e-6, **kw):
    """The GTDF 1 game of a random unstable system with the bench's weights (or others)."""
    A, B, C = _system(seed, **kw)
    Eb = B[:, 1:]
    H = projector(C, detection_space(A, C, Eb).W)
    p = C.shape[0]
    return A, C, Eb, H, q * np.eye(p), v * np.eye(p), nw * np.eye(Eb.shape[1]), gamma


@pytest.mark.parametrize("seed", range(4))
def test_doubling_equals_scipy_and_dlqe(seed):
    # a well-conditioned filter DARE: three independent solvers agree
    A, B, C = _system(seed)
    W, Rn = B @ B.T + 0.1 * np.eye(6), 0.3 * np.eye(4)
    X, k = dare_doubling(A, C, W, Rn)
    X_sp = sla.solve_discrete_are(A.T, C.T, W, Rn)
    L_ct, X_ct, _ = ct.dlqe(A, np.eye(6), C, W, Rn)
    np.testing.assert_allclose(X, X_sp, rtol=1e-9, atol=1e-10 * np.abs(X_sp).max())
    np.testing.assert_allclose(X, X_ct, rtol=1e-9, atol=1e-10 * np.abs(X_sp).max())
    L = A @ X @ C.T @ np.linalg.inv(C @ X @ C.T + Rn)
    np.testing.assert_allclose(L, L_ct, rtol=1e-8, atol=1e-10)
    assert spectral_radius(A - L @ C) < 1 and k < 30


@pytest.mark.parametrize("seed", range(3))
def test_game_riccati_by_doubling_equals_schur_and_recursion(seed):
    # the game's weights (N^-1 / (2 gamma) = 5e10 against R^-1 ~ 4e4): P spans twelve decades
    args = _game(seed)
    schur = solve_game_riccati(*args)
    assert schur.solver == "schur" and schur.residual < 1e-7 and schur.kalman_radius < 1
    R, Wn, Rinv = gt._filter_dare_terms(*args, 0.0)
    s = 1 / np.linalg.norm(Rinv, 2)
    X, _ = dare_doubling(args[0], args[1], Wn * s, Rinv * s)
    P = gt._posterior(X / s, args[1], Rinv)
    assert riccati_residual(P, args[0], args[1], Wn, Rinv) < 1e-7
    np.testing.assert_allclose(P @ args[1].T, schur.P @ args[1].T, rtol=1e-6, atol=1e-7 * np.abs(schur.P @ args[1].T).max())
    # the brute-force recursion (3.25), inverse-free form, from P = I (it settles at a relative step
    # of 1e-9; the roundoff floor of a P spanning twelve decades is about 1e-10)
    P_it, _ = riccati(*args, tol=1e-9, max_iter=20000)
    np.testing.assert_allclose(P @ args[1].T, P_it @ args[1].T, rtol=1e-6, atol=1e-6 * np.abs(P @ args[1].T).max())


def test_failed_schur_reordering_falls_back_to_doubling(monkeypatch):
    args = _game(1)
    ref = solve_game_riccati(*args)

    def refuse(*a, **k):
        raise np.linalg.LinAlgError("Reordering of (A, B) failed because the transformed matrix pair (A, B) would be "
                                    "too far from generalized Schur form")

    monkeypatch.setattr(gt, "_schur_dare", refuse)
    sol = solve_game_riccati(*args)
    assert sol.solver == "doubling" and "Reordering" in sol.note and sol.residual < 1e-7
    C = args[1]
    np.testing.assert_allclose(sol.P @ C.T, ref.P @ C.T, rtol=1e-6, atol=1e-7 * np.abs(ref.P @ C.T).max())
    # the whole filter: same gain, same error dynamics
    A, B, C = _system(1)
    g = design_gtdf(A, B, C, 0, gamma=1e-5, Q=1e-6, V=0.7, N=1e-6)
    assert g.riccati.solver == "doubling"
    monkeypatch.undo()
    g0 = design_gtdf(A, B, C, 0, gamma=1e-5, Q=1e-6, V=0.7, N=1e-6)
    assert g0.riccati.solver == "schur"
    np.testing.assert_allclose(np.sort(np.abs(np.linalg.eigvals(g.A - g.L @ g.C))),
                               np.sort(np.abs(np.linalg.eigvals(g0.A - g0.L @ g0.C))), atol=1e-7)


def test_non_stabilising_schur_solution_rejected(monkeypatch):
    # a Schur answer that is not the stabilising solution (here: zero) is not taken
    args = _game(2)
    monkeypatch.setattr(gt, "_schur_dare", lambda A, C, Wn, Rinv: np.zeros_like(Wn))
    sol = solve_game_riccati(*args)
    assert sol.solver == "doubling" and "rejected" in sol.note and sol.kalman_radius < 1


def test_no_stabilising_solution_is_a_design_error():
    # an undetectable unstable mode: (C, A) not detectable, so no stabilising solution exists
    A = np.diag([1.2, 0.5, 0.3])
    B = np.array([[0.0, 1.0], [1.0, 0.0], [0.0, 1.0]])
    C = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    Eb = B[:, 1:]
    H = projector(C, detection_space(A, C, Eb).W)
    with pytest.raises(GTDFDesignError, match="no stabilising solution"):
        solve_game_riccati(A, C, Eb, H, 1e-6 * np.eye(2), 0.7 * np.eye(2), 1e-6 * np.eye(1), 1e-5)
