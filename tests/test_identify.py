"""Identification (ch. 2.1): ARX least squares, its realisation, unstable balanced truncation,
bad-data refusals, and the identified bench model against the truth."""

import control as ct
import numpy as np
import pytest

from ambdesign.artefact import read_artefact
from ambdesign.errors import DataError
from ambdesign.identify.arx import ARXModel, fit_arx, realise
from ambdesign.identify.reduce import balanced_truncation_unstable
from ambdesign.lti import freqresp


def _simulate_arx(model: ARXModel, u, e):
    N, p = len(u), model.A[0].shape[0]
    y = np.zeros((N, p))
    for t in range(N):
        acc = e[t].copy()
        for i, Ai in enumerate(model.A, 1):
            if t - i >= 0:
                acc -= Ai @ y[t - i]
        for j, Bj in enumerate(model.B):
            lag = model.nk + j
            if t - lag >= 0:
                acc += Bj @ u[t - lag]
        y[t] = acc
    return y


@pytest.fixture
def true_arx():
    rng = np.random.default_rng(3)
    # a stable 2x2 ARX(2, 2, 2): poles inside 0.9
    A = [np.array([[-0.9, 0.1], [0.05, -0.7]]), np.array([[0.2, 0.0], [0.0, 0.1]])]
    B = [rng.standard_normal((2, 2)), rng.standard_normal((2, 2))]
    return ARXModel(A=A, B=B, nk=2, residual_std=np.zeros(2))


def test_arx_recovers_exact_coefficients(true_arx):
    rng = np.random.default_rng(0)
    u = rng.standard_normal((3000, 2))
    y = _simulate_arx(true_arx, u, np.zeros((3000, 2)))
    est = fit_arx(u, y, 2, 2, 2)
    for a, b in zip(est.A + est.B, true_arx.A + true_arx.B):
        np.testing.assert_allclose(a, b, atol=1e-10)


def test_realisation_reproduces_difference_equation(true_arx):
    rng = np.random.default_rng(1)
    u = rng.standard_normal((400, 2))
    y = _simulate_arx(true_arx, u, np.zeros((400, 2)))
    A, B, C, D = realise(true_arx)
    assert A.shape == (2 * 3, 2 * 3)  # p * max(na, nk + nb - 1)
    ys = ct.forced_response(ct.ss(A, B, C, D, 1), np.arange(400), u.T).outputs.T
    np.testing.assert_allclose(ys, y, atol=1e-10)
    assert np.all(C @ B == 0)  # nk = 2: two samples of delay


def test_balanced_truncation_keeps_unstable_part_and_bound():
    rng = np.random.default_rng(5)
    # unstable pair + 30 stable states
    Au = np.array([[1.05, 0.0], [0.0, 1.02]])
    As = np.diag(rng.uniform(-0.9, 0.9, 30))
    A = np.block([[Au, np.zeros((2, 30))], [np.zeros((30, 2)), As]])
    T = rng.standard_normal((32, 32))
    A = T @ A @ np.linalg.inv(T)
    B = rng.standard_normal((32, 2))
    C = rng.standard_normal((2, 32))
    D = np.zeros((2, 2))
    Ar, Br, Cr, Dr, hsv = balanced_truncation_unstable(A, B, C, D, 10)
    assert Ar.shape == (10, 10)
    z = np.linalg.eigvals(Ar)
    np.testing.assert_allclose(np.sort(np.abs(z[np.abs(z) > 1])), [1.02, 1.05], rtol=1e-9)
    # error bound of balanced truncation on the stable part: ||G - Gr||_inf <= 2 sum(discarded hsv)
    f = np.linspace(0, 0.5, 2001)
    err = np.linalg.norm(freqresp((A, B, C, D), f, 1.0) - freqresp((Ar, Br, Cr, Dr), f, 1.0), ord=2, axis=(1, 2)).max()
    assert err <= 2 * np.sum(hsv[8:]) * (1 + 1e-6)
    assert err > 0
    with pytest.raises(ValueError, match="unstable poles"):
        balanced_truncation_unstable(A, B, C, D, 1)


@pytest.mark.parametrize("mutate, msg", [
    (lambda u, y: (u, y[:-1]), "samples"),
    (lambda u, y: (u[:100], y[:100]), "too short"),
    (lambda u, y: (u.copy(), np.where(np.arange(len(y))[:, None] == 50, np.nan, y)), "NaN/Inf"),
    (lambda u, y: (np.column_stack([u[:, :3], np.ones(len(u))]), y), "no excitation on input channel"),
    (lambda u, y: (u[:, 0], y), "2-D"),
])
def test_bad_data_is_refused(mutate, msg):
    rng = np.random.default_rng(0)
    u, y = rng.standard_normal((4000, 4)), rng.standard_normal((4000, 4))
    u2, y2 = mutate(u, y)
    with pytest.raises(DataError, match=msg):
        fit_arx(u2, y2, 5, 5, 2)


def test_identified_bench_model_meets_the_bar(small_chain):
    """ARX(20, 20, 2) -> 18 states on the small recipe's 2 s record: unstable poles within
    10 % of the truth (measured 0.4 %), both flexible modes in both planes, FRD close to the sweep."""
    out = small_chain[1]
    m = read_artefact(out / "identify.h5", "ambdesign.identify", required_systems=["model"]).metrics
    assert m["n_states"] == 18
    assert m["truth_unstable_pole_error_percent"] < 10
    fl = np.array(m["flexible_modes_hz"])
    assert np.sum(np.abs(fl - 1100) < 55) == 2 and np.sum(np.abs(fl - 2000) < 100) == 2
    assert m["frd_error_db_median"] < 1.0
    assert min(m["validation_fit_percent"]) > 80
