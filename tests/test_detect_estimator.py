"""The H2 fixed-lag estimator on a GTDF residual (ambdesign.detect.estimator), against
independent references: the H2 norm of the error system built from transfer functions
(python-control / SLICOT), a brute-force simulation with white noise, and optimality (every
perturbation of the filter increases the error)."""

import control as ct
import numpy as np
import pytest

from ambdesign.detect.bank import parallel
from ambdesign.detect.closedloop import apply
from ambdesign.detect.estimator import design_estimator, error_variance, fixed_lag_estimator
from ambdesign.detect.gtdf import design_gtdf


@pytest.fixture(scope="module")
def setup():
    rng = np.random.default_rng(4)
    n, m, p = 6, 3, 3
    A = np.diag([0.95, 0.8, 0.6, -0.4, 0.3, 1.05])
    B = rng.standard_normal((n, m))
    C = rng.standard_normal((p, n))
    g = design_gtdf(A, B, C, 0, gamma=1e-5, Q=1e-6, V=0.7, N=1e-6)
    Ab = A - g.L @ C
    assert np.max(np.abs(np.linalg.eigvals(Ab))) < 1
    kw = dict(delay=5, bandwidth_hz=0.05, rho_n=1.0, rho_w=0.3)
    F, U, err = fixed_lag_estimator(Ab, B[:, [0]], B[:, 1:], g.L, g.H, C, 1.0, **kw)
    return g, Ab, F, U, err, kw


def error_system(g, Ab, F, U, kw):
    """v = [nu, d, w] -> f(t - d) - f_hat(t), from transfer functions."""
    B, C, L = g.B, g.C, g.L
    a = np.exp(-2 * np.pi * kw["bandwidth_hz"])
    s_nu = np.sqrt((1 - a * a) / (1 - a) ** 2)
    Wf = ct.ss([[a]], [[(1 - a) * s_nu]], [[1.0]], [[0.0]], 1.0)  # nu -> f, unit variance
    p, nn = C.shape[0], B.shape[1] - 1
    # e-dynamics: inputs [f, d, w] -> r~ = U^T (H C e + H w)
    E = ct.ss(Ab, np.hstack([B[:, [0]], B[:, 1:], -L]), U.T @ C,
              np.hstack([np.zeros((U.shape[1], 1 + nn)), U.T]), 1.0)
    fhat = F * E  # [f, d, w] -> f_hat
    d = kw["delay"]
    delay = ct.ss(np.eye(d, k=-1), np.eye(d, 1), np.eye(1, d, d - 1), [[0.0]], 1.0)
    target = ct.ss(delay.A, np.hstack([delay.B, np.zeros((d, nn + p))]), delay.C, np.zeros((1, 1 + nn + p)), 1.0)
    err = target - fhat  # [f, d, w] -> f(t - d) - f_hat
    weights = np.diag(np.concatenate([[1.0], kw["rho_n"] * np.ones(nn), kw["rho_w"] * np.ones(p)]))
    shaping = ct.append(Wf, ct.ss([], [], [], np.eye(nn + p), 1.0)) * ct.ss([], [], [], weights, 1.0)
    return err * shaping


def h2sq(sys) -> float:
    A, B, C, D = (np.asarray(x) for x in (sys.A, sys.B, sys.C, sys.D))
    import scipy.linalg as sla

    X = sla.solve_discrete_lyapunov(A, B @ B.T)
    return float(np.trace(C @ X @ C.T + D @ D.T))


def test_error_variance_is_the_h2_norm_of_the_error_system(setup):
    g, Ab, F, U, err, kw = setup
    es = error_system(g, Ab, F, U, kw)
    assert h2sq(es) == pytest.approx(err, rel=1e-8)
    # and python-control's H2 norm (SLICOT AB13BD) agrees
    assert ct.norm(ct.minreal(es, verbose=False), 2) ** 2 == pytest.approx(err, rel=1e-5)


def test_error_variance_of_any_estimator_is_the_h2_norm_of_its_error_system(setup):
    """ambdesign's error_variance (one Lyapunov equation on its own state space) against the
    transfer-function error system above, for the smoother and for a perturbed estimator."""
    g, Ab, F, U, err, kw = setup
    args = (Ab, g.B[:, [0]], g.B[:, 1:], g.L, U, g.C, 1.0)
    assert error_variance(F, *args, **kw) == pytest.approx(err, rel=1e-8)
    Fp = ct.ss(F.A, F.B, 1.05 * F.C, F.D, 1.0)
    assert error_variance(Fp, *args, **kw) == pytest.approx(h2sq(error_system(g, Ab, Fp, U, kw)), rel=1e-8)
    assert error_variance(Fp, *args, **kw) > err


def test_filter_is_h2_optimal_against_perturbations(setup):
    g, Ab, F, U, err, kw = setup
    rng = np.random.default_rng(0)
    for _ in range(5):
        dC = 1e-2 * rng.standard_normal(np.shape(F.C)) * np.abs(F.C).max()
        dD = 1e-2 * rng.standard_normal(np.shape(F.D)) * max(np.abs(F.D).max(), 1e-3)
        Fp = ct.ss(F.A, F.B, F.C + dC, F.D + dD, 1.0)
        assert h2sq(error_system(g, Ab, Fp, U, kw)) > err


def test_brute_force_simulation_matches_the_predicted_variance(setup):
    g, Ab, F, U, err, kw = setup
    es = error_system(g, Ab, F, U, kw)
    rng = np.random.default_rng(1)
    N = 200_000
    v = rng.standard_normal((es.ninputs, N))
    e = apply(ct.ss(es.A, es.B, es.C, es.D, 1.0), v.T)[2000:, 0]
    assert np.var(e) == pytest.approx(err, rel=0.05)


def test_design_estimator_series_and_reduction(setup):
    g = setup[0]
    est = design_estimator(g, 1.0, delay=5, bandwidth_hz=0.05, rho_n=1.0, rho_w=0.3, reduce_tol=1e-6)
    # [u, y] -> f_hat: the model's fault path gives f_hat ~ f(t - 5) at low frequency
    P = ct.ss(g.A, g.B, g.C, np.zeros((3, 3)), 1.0)
    z = np.exp(1j * 0.002)
    Hf = est.sys(z)[:, 3:] @ P(z)
    assert abs(Hf[0, 0] * z ** 5 - 1) < 0.05
    assert abs(Hf[0, 1]) < 1e-3 and abs(Hf[0, 2]) < 1e-3  # nuisance blocked
    assert np.max(np.abs(np.linalg.eigvals(est.sys.A))) < 1


def test_parallel_stacks_outputs():
    a = ct.drss(3, 2, 2)
    b = ct.drss(2, 1, 2)
    a.dt = b.dt = 1.0
    s = parallel([a, b])
    z = np.exp(0.3j)
    np.testing.assert_allclose(s(z), np.vstack([a(z), b(z)]), rtol=1e-10, atol=1e-12)
