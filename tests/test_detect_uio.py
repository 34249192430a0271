"""Direct UIO (eqs. 3.2-3.14): error dynamics e(t+1) = F e(t) by simulation, exact delayed
fault estimates, existence conditions, and the relative-degree shift."""

import control as ct
import numpy as np

from ambdesign.detect.uio import check_existence, design_uio


def _plant(rng, n=6, m=3, p=4, rel2=False):
    A = rng.standard_normal((n, n))
    A *= 1.05 / np.max(np.abs(np.linalg.eigvals(A)))  # one unstable pole
    B = rng.standard_normal((n, m))
    C = rng.standard_normal((p, n))
    if rel2:  # C B = 0: the fault shows one sample late
        C = C - (C @ B) @ np.linalg.pinv(B)
    return A, B, C


def _simulate(A, B, C, E, u, f, x0):
    x = x0.copy()
    X, Y = [], []
    for k in range(len(u)):
        X.append(x.copy())
        Y.append(C @ x)
        x = A @ x + B @ u[k] + E @ f[k]
    return np.array(X), np.array(Y)


def test_error_dynamics_and_exact_estimate():
    rng = np.random.default_rng(2)
    A, B, C = _plant(rng)
    E = B[:, :2]
    uio, ex = design_uio(A, B, C, E)
    assert ex.exists and ex.shift == 0 and uio is not None
    assert np.max(np.abs(np.linalg.eigvals(uio.F))) < 1
    N = 200
    u = rng.standard_normal((N, 3))
    f = rng.standard_normal((N, 2))
    X, Y = _simulate(A, B, C, E, u, f, rng.standard_normal(6))
    z = rng.standard_normal(6)
    e_prev = None
    for k in range(N - 1):
        xh = z + uio.G @ Y[k]
        e = X[k] - xh
        if e_prev is not None:  # (3.4): e(t+1) = F e(t), whatever the fault does
            np.testing.assert_allclose(e, uio.F @ e_prev, atol=1e-9 * max(1, np.abs(e_prev).max()))
        e_prev = e
        z = uio.F @ z + uio.T @ B @ u[k] + uio.K @ Y[k]
    # the estimator block of (3.14): f_hat(t-1) -> f(t-1) once e has decayed
    est = ct.forced_response(uio.estimator(), np.arange(N), np.hstack([u, Y]).T).outputs.T
    np.testing.assert_allclose(est[100:], f[99:-1], atol=1e-8)


def test_rank_condition_fails_for_too_many_faults():
    rng = np.random.default_rng(3)
    A, B, C = _plant(rng, n=6, m=3, p=2)
    ex, _ = check_existence(A, C, B)  # three faults, two outputs
    assert not ex.exists and "rank(CE) = 2 < rank(E) = 3" in ex.reason()


def test_detectability_failure_names_the_modes():
    # f -> y = (z - 1.5) / ((z - 0.5)(z - 0.6)): the unstable transmission zero becomes an
    # undetectable mode of (C, A_1) once the fault is decoupled
    A = np.array([[1.1, -0.3], [1.0, 0.0]])
    E = np.array([[1.0], [0.0]])
    C = np.array([[1.0, -1.5]])
    ex, _ = check_existence(A, C, E)
    assert ex.rank_ok and not ex.exists
    assert "not detectable" in ex.reason() and "|z|=1.5000" in ex.reason()


def test_relative_degree_two_shift():
    rng = np.random.default_rng(4)
    A, B, C = _plant(rng, rel2=True)
    assert np.abs(C @ B).max() < 1e-12
    E = B[:, :1]
    uio, ex = design_uio(A, B, C, E)
    assert ex.exists and ex.shift == 1
    N = 150
    u = rng.standard_normal((N, 3))
    f = rng.standard_normal((N, 1))
    X, Y = _simulate(A, B, C, E, u, f, np.zeros(6))
    est = ct.forced_response(uio.estimator(), np.arange(N), np.hstack([u, Y]).T).outputs.T
    np.testing.assert_allclose(est[80:, 0], f[78:-2, 0], atol=1e-8)  # two samples late
