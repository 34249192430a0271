"""Direct UIO (eqs. 3.2-3.14): error dynamics e(t+1) = F e(t) by simulation, exact delayed
fault estimates, existence conditions, and the relative-degree shift."""

import control as ct
import numpy as np
import pytest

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


def _invariant_zeros(A, E, C):
    """Finite invariant zeros of the square (A, E, C, 0): the Rosenbrock pencil's generalised
    eigenvalues (scipy), an independent reference for the undetectable modes of (C, A_1)."""
    n, m = E.shape
    M = np.block([[A, E], [C, np.zeros((C.shape[0], m))]])
    N = np.block([[np.eye(n), np.zeros((n, m))], [np.zeros((C.shape[0], n + m))]])
    import scipy.linalg as sla

    z = sla.eigvals(M, N)
    return z[np.isfinite(z)]


def test_relative_shift_on_a_near_zero_ce():
    """A model with C B = 0 up to a residue 1e-4 of C A B (what balanced truncation leaves of the
    computation delay, zoo s0-003): the absolute rule takes no shift, and (3.10) on the near-zero
    C E leaves unstable undetectable modes of (C, A_1) (the invariant zeros near 1 / residue);
    the relative rule ||C E|| <= 1e-2 ||C A E|| shifts once and builds a stable UIO whose
    estimate is within 1e-3 of the fault."""
    rng = np.random.default_rng(5)
    A, B, C = _plant(rng, n=6, m=3, p=2, rel2=True)
    E = B[:, :2]
    dC = rng.standard_normal(C.shape)
    C = C + dC * (1e-4 * np.linalg.norm(C @ A @ E, 2) / np.linalg.norm(dC @ E, 2))
    ratio = np.linalg.norm(C @ E, 2) / np.linalg.norm(C @ A @ E, 2)
    assert 0.5e-4 < ratio < 2e-4  # ~1e-4 relative (dC E's norm, within the perturbation of C A E)

    absolute, ex0 = design_uio(A, B, C, E, shift_tol=0.0)
    assert ex0.shift == 0 and ex0.rank_ok and not ex0.exists and absolute is None
    bad = np.sort([abs(z) for z in ex0.undetectable])
    zeros = np.abs(_invariant_zeros(A, E, C))
    zeros = np.sort(zeros[(zeros >= 1) & (zeros < 1e7)])  # the pencil's infinite ones come out near 1e8
    assert bad.min() > 100 and len(bad) == len(zeros)
    np.testing.assert_allclose(bad, zeros, rtol=1e-3)  # both ill-conditioned at |z| ~ 1e4: 1e-3 agreement

    uio, ex = design_uio(A, B, C, E, shift_tol=1e-2)
    assert ex.exists and ex.shift == 1 and ex.shift_rule == "relative" and np.isclose(ex.ce_ratio, ratio)
    assert np.max(np.abs(np.linalg.eigvals(uio.F))) < 1 and not ex.shift_refused
    err = _shifted_error(uio, A, B, C, E, rng)
    assert err < ex.neglect_error <= 1e-2  # the bound holds and admits the shift


def _shifted_error(uio, A, B, C, E, rng, N=400):
    """RMS of the shifted UIO's estimate error over the fault's RMS, by simulation of the model
    (the fault white: the error gain's RMS over frequency, below its maximum)."""
    u = rng.standard_normal((N, B.shape[1]))
    f = rng.standard_normal((N, E.shape[1]))
    X, Y = _simulate(A, B, C, E, u, f, np.zeros(A.shape[0]))
    est = ct.forced_response(uio.estimator(), np.arange(N), np.hstack([u, Y]).T).outputs.T
    err = est[200:] - f[198:-2]  # two samples late
    return float(np.sqrt(np.mean(err ** 2)) / np.sqrt(np.mean(f[198:-2] ** 2)))


def test_relative_shift_refused_where_neglecting_ce_moves_the_estimate():
    """The same plant with a residue 5e-3 of C A E: inside the ratio screen (1e-2), but the shifted
    UIO's estimate error on the model (:func:`neglected_error`, H_y C E) is above 1e-2: the shift is
    refused and the UIO of the model without it (unstable invariant zeros) does not exist; the
    simulated error of the refused observer confirms the bound's verdict."""
    from ambdesign.detect.uio import _build

    rng = np.random.default_rng(5)
    A, B, C = _plant(rng, n=6, m=3, p=2, rel2=True)
    E = B[:, :2]
    dC = rng.standard_normal(C.shape)
    C = C + dC * (5e-3 * np.linalg.norm(C @ A @ E, 2) / np.linalg.norm(dC @ E, 2))
    uio, ex = design_uio(A, B, C, E, shift_tol=1e-2)
    assert 1e-3 < ex.ce_ratio < 1e-2 and ex.shift_refused and ex.shift_rule == "relative_refused"
    assert uio is None and not ex.exists and ex.shift == 0 and "relative shift refused" in ex.reason()
    assert ex.neglect_error > 1e-2
    shifted = _build(A, B, C, A @ E, 1, 1.0, 1e-3)  # the observer the rule refused
    sim = _shifted_error(shifted, A, B, C, E, rng)
    assert 1e-2 < sim <= ex.neglect_error


def test_relative_rule_keeps_a_genuine_direct_path():
    """A C E of 0.3 of C A E (the bench's ratio) takes no shift under the relative rule."""
    rng = np.random.default_rng(2)
    A, B, C = _plant(rng)
    E = B[:, :2]
    ex, _ = check_existence(A, C, E, shift_tol=1e-2)
    assert ex.shift == 0 and ex.shift_rule == "none" and ex.ce_ratio > 1e-2


@pytest.mark.parametrize("shift", [1, 2])
def test_neglected_error_is_the_peak_over_every_frequency(shift):
    """:func:`neglected_error` (the H-infinity norm of H_y D by AB13DD, D(z) = sum_{k<s} C A^k E
    z^-(k+1) as a delay line) against brute force: the largest singular value of H_y(z) D(z) on
    20,001 frequencies, each term evaluated directly: no grid point above it, and the grid's
    maximum within 1e-6 of it (the peaks here sit at DC and Nyquist); two shifts exercise the delay
    line's second block."""
    from ambdesign.detect.uio import _build, neglected_error

    rng = np.random.default_rng(5)
    A, B, C = _plant(rng, n=6, m=3, p=2, rel2=True)
    E = B[:, :2]
    dC = rng.standard_normal(C.shape)
    C = C + dC * (1e-4 * np.linalg.norm(C @ A @ E, 2) / np.linalg.norm(dC @ E, 2))
    uio = _build(A, B, C, np.linalg.matrix_power(A, shift) @ E, shift, 1.0, 1e-3)
    est = uio.estimator(1.0)
    m = B.shape[1]
    Ao, By, Cy, Dy = est.A, est.B[:, m:], est.C, est.D[:, m:]
    marks = [C @ np.linalg.matrix_power(A, k) @ E for k in range(shift)]
    z = np.exp(1j * np.linspace(0.0, np.pi, 20_001))[:, None, None]
    Hy = Cy @ np.linalg.solve(z * np.eye(Ao.shape[0]) - Ao, By) + Dy  # (N, m, p), one solve per frequency
    Dz = sum(M * z ** -(k + 1) for k, M in enumerate(marks))
    brute = float(np.linalg.norm(Hy @ Dz, 2, axis=(1, 2)).max())
    bound = neglected_error(uio, E)
    assert brute <= bound * (1 + 1e-9) and bound == pytest.approx(brute, rel=1e-6)


def test_neglected_error_finds_a_resonant_peak_between_grid_points():
    """A lightly damped estimator (poles 0.9995 e^{+-j 0.7}, off any log grid) on a one-shift D:
    :func:`neglected_error` equals brute force on a fine grid around the resonance (1e-6); a
    400-point log grid to Nyquist (the first version) read 0.59 of it."""
    from types import SimpleNamespace

    from ambdesign.detect.uio import neglected_error

    r, th = 0.9995, 0.7
    Ao = np.array([[2 * r * np.cos(th), -r * r], [1.0, 0.0]])
    est = ct.ss(Ao, np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 0.0]]), np.array([[0.0, 1.0]]), np.zeros((1, 3)), 1.0)
    A, C, E = np.eye(2) * 0.5, np.array([[1.0, 0.0]]), np.array([[1.0], [0.0]])
    uio = SimpleNamespace(A=A, C=C, B=np.zeros((2, 2)), shift=1, estimator=lambda dt=1.0: est)
    z = np.exp(1j * np.linspace(th - 0.01, th + 0.01, 200_001))
    brute = np.abs(1.0 / (z * z - 2 * r * np.cos(th) * z + r * r) / z).max()  # H_y (z^-1 y -> state 2) times C E z^-1
    assert neglected_error(uio, E) == pytest.approx(brute, rel=1e-6)
