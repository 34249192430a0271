"""The decision weighting R_i of eq. 4.21 as a recipe key (issue 18):
beta_i(t) = [ ||r_i(t)||_{R_i} >= eps_i ], ||r||_R = sqrt(r^T R r).  The bank folds R_i into
its residual generators (so verify and the deployed code, which take the Euclidean norm of what
detect.h5 holds, take the weighted one); checked on constructed residuals against the formula."""

import numpy as np
import pytest
from pydantic import ValidationError

from ambdesign.detect import bank as bk
from ambdesign.detect.closedloop import decisions
from ambdesign.detect.decision import weight_factor, weight_matrix
from ambdesign.recipe import DecisionSpec, DetectSpec

R_DIAG = [9.0, 1.0, 0.25, 4.0]


def _system(seed=0, n=6, m=3, p=4):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    A *= 0.9 / np.max(np.abs(np.linalg.eigvals(A)))
    return A, rng.standard_normal((n, m)), rng.standard_normal((p, n))


@pytest.fixture(scope="module")
def banks():
    """The same bank with R_i = I and with R_i = diag(R_DIAG) (filter 2: a full matrix); m = 3
    actuators, p = 4 sensors: each projector H_i has rank 2, so R_i weighs directions."""
    A, B, C = _system()
    full = np.array([[2.0, 0.5, 0, 0], [0.5, 1.0, 0, 0], [0, 0, 3.0, -1.0], [0, 0, -1.0, 1.0]])
    plain = bk.design_bank(A, B, C, 1.0, DetectSpec())
    spec = DetectSpec.model_validate({"decision": {"residual_weight": R_DIAG,
                                                   "residual_weight_by_filter": {2: full.tolist()}}})
    return plain, bk.design_bank(A, B, C, 1.0, spec), full


def test_weight_factor_gives_the_weighted_norm():
    rng = np.random.default_rng(1)
    U = np.linalg.qr(rng.standard_normal((4, 2)))[0]
    R = weight_matrix(R_DIAG, 4)
    S = weight_factor(U, R)
    for _ in range(5):
        r = U @ rng.standard_normal(2)  # a residual in Im H = Im U
        assert np.linalg.norm(S @ U.T @ r) == pytest.approx(np.sqrt(r @ R @ r), rel=1e-12)
    assert weight_factor(U, None) is None and weight_matrix(None, 4) is None


def test_the_bank_weights_its_residual_generators(banks):
    plain, weighted, full = banks
    assert [np.linalg.matrix_rank(f.H, 1e-8) for f in plain.filters] == [2, 2, 2]
    np.testing.assert_array_equal(weighted.weights[0], np.diag(R_DIAG))
    np.testing.assert_array_equal(weighted.weights[1], full)
    z = np.exp(0.3j)
    for i in range(3):
        U = plain.estimators[i].U
        r_full = plain.filters[i].residual_filter(1.0)(z)  # [u, y] -> r_i (p outputs), unweighted
        rw = weighted.residual_generator(i)(z)
        R = weighted.weights[i]
        # ||rw v||^2 = (r v)^H R (r v) for any input direction v
        v = np.arange(1, 8) + 0.5j
        assert np.linalg.norm(rw @ v) ** 2 == pytest.approx(np.real(np.conj(r_full @ v) @ R @ (r_full @ v)), rel=1e-9)
        np.testing.assert_allclose(plain.residual_generator(i)(z), U.T @ r_full, rtol=1e-10, atol=1e-12)


def test_a_non_default_R_changes_the_decision_as_eq_4_21_says(banks):
    """Constructed residuals of filter 1: two directions in Im H_1 of the same Euclidean norm,
    one mostly along y1 (weight 9), one mostly along y3 (weight 0.25); eps between their weighted
    norms.  With R_1 = I both are the same to the decision; with R_1 the first fires and the
    second does not, exactly as [sqrt(r^T R r) >= eps]."""
    plain, weighted, _ = banks
    U = plain.estimators[0].U
    P = U @ U.T
    a, b = P @ np.array([1.0, 0, 0, 0]), P @ np.array([0, 0, 1.0, 0])
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    R = weighted.weights[0]
    na, nb = np.sqrt(a @ R @ a), np.sqrt(b @ R @ b)
    assert na > nb
    eps = 0.5 * (na + nb)
    r = np.array([a] * 30 + [b] * 30)  # (N x p): residual in output coordinates
    expect = (np.sqrt(np.einsum("ti,ij,tj->t", r, R, r)) >= eps).astype(float)
    assert expect[:30].all() and not expect[30:].any()
    S = weighted.factors[0]
    _, beta_w, alpha_w = decisions(r @ U @ S.T, [U.shape[1]], np.array([eps]), 10, 1.0)
    np.testing.assert_array_equal(beta_w[:, 0], expect)
    _, beta_i, _ = decisions(r @ U, [U.shape[1]], np.array([0.99]), 10, 1.0)  # R = I: unit norms, both fire
    assert beta_i.all()
    # alpha = T(z) beta (eq. 4.21): the moving average of beta over k = 10 samples
    np.testing.assert_allclose(alpha_w[29, 0], 1.0)
    np.testing.assert_allclose(alpha_w[35, 0], 4 / 10)


@pytest.mark.parametrize("bad, msg", [
    ([1.0, 2.0, 3.0], "4 diagonal entries"),
    ([1.0, -2.0, 3.0, 4.0], "positive definite"),
    ([[1.0, 2.0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0]], "symmetric positive definite"),
])
def test_bad_weights_are_refused_naming_the_key(bad, msg):
    with pytest.raises(ValidationError, match=msg) as exc:
        DecisionSpec.model_validate({"residual_weight": bad})
    assert "detect.decision.residual_weight" in str(exc.value)
    with pytest.raises(ValidationError, match="residual_weight_by_filter.3"):
        DecisionSpec.model_validate({"residual_weight_by_filter": {3: bad}})
