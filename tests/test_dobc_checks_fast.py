"""The weight rule's cheaper checks give the same numbers (issue 19, the invert stage's cost).

The frozen-alpha radius (:func:`ambdesign.invert.dobc.worst_frozen_radius`) now comes from the
loop's state matrix assembled directly for every alpha and one batched ``eigvals``
(:func:`ambdesign.invert.dobc.frozen_loop_matrices`), the small-gain index
(:func:`ambdesign.invert.weights.small_gain_index`) from every alpha at once in the push-through
form (X + Y P)^-1 Y with the estimator's response as the product of its factors' responses and
sigma_max from the Gram matrix's largest eigenvalue.  Checked against the references kept
callable (python-control's ``feedback`` interconnection and ``poles``, the loop over alpha with
``np.linalg.norm(ord=2)``), against an independent brute-force simulation of the loop, and on the
rule's whole record."""

import control as ct
import numpy as np
import pytest

from ambdesign.invert import dobc as db
from ambdesign.invert import weights as wt
from ambdesign.recipe import DOBCSpec

from dobc_plant import DT, problem, problem_with_design

SPEC = DOBCSpec(weights="auto", auto_peaks=[640.0, 10.0], auto_wu_orders=[2, 4], auto_fu_fractions=[0.25, 0.0625])


@pytest.fixture(scope="module")
def case():
    return problem_with_design(SPEC, f_speed=950.0)


def _with_feedthrough(P, scale=1e-3):
    """The plant with a small D (the loop's algebraic path through D, as a truth plant's)."""
    A, B, C, _ = P
    return A, B, C, scale * np.arange(1.0, 17.0).reshape(4, 4) / 16


@pytest.mark.parametrize("name", ["model", "at_speed", "feedthrough"])
def test_frozen_radii_are_the_feedback_loop_poles(case, name):
    """Per alpha, the spectral radius of the directly assembled loop equals python-control's
    (its realisation has a second, hidden copy of the estimator's states, whose eigenvalues are
    those of A_e: they are in the alpha = 0 radius of both, so the worst radius is the same).
    Tolerance 1e-7: in python-control's realisation each eigenvalue of A_e is double (the hidden
    copy beside the loop's own), a cluster that eigvals resolves only to about sqrt(eps) times
    its spread (here 1e-9 to 1e-6 apart); the exact one-step map is checked below to 1e-12."""
    P = _with_feedthrough(case["model"]) if name == "feedthrough" else case[name]
    K, dd, alphas = case["K"], case["dd"], case["alphas"]
    new = db.frozen_radii(P, K, dd, alphas)
    est_rho = np.abs(np.linalg.eigvals(dd.estimator().A)).max()
    for a, r in zip(alphas, new):
        old = np.abs(db.closed_loop_poles(P, K, dd, a)).max()
        assert max(r, est_rho) == pytest.approx(old, abs=1e-7)
    assert db.worst_frozen_radius({"p": P}, K, dd, alphas)["p"] == pytest.approx(
        db.worst_frozen_radius_feedback({"p": P}, K, dd, alphas)["p"], abs=1e-7)


def test_frozen_loop_matrix_is_the_simulated_loop(case):
    """Independent of both realisations: the assembled matrix propagates the loop exactly as a
    step-by-step simulation of plant, LQGi and estimator with u = K(-y) - diag(alpha) d_hat."""
    P, K, dd = _with_feedthrough(case["at_speed"]), case["K"], case["dd"]
    alpha = np.array([1.0, 0.0, 0.5, 1.0])
    Acl = db.frozen_loop_matrices(P, K, dd, [alpha])[0]
    A, B, C, D = P
    est = dd.estimator()
    n, nk = A.shape[0], K.nstates
    rng = np.random.default_rng(3)
    z = rng.standard_normal(Acl.shape[0])
    x, xk, xe = z[:n], z[n:n + nk], z[n + nk:]
    # u solves u = Ck xk - Dk y - alpha (Ce xe + Dey y), y = C x + D u (a linear system in u)
    Dey = est.D[:, 4:]
    Mi = np.eye(4) + (K.D + np.diag(alpha) @ Dey) @ D
    u = np.linalg.solve(Mi, K.C @ xk - (K.D + np.diag(alpha) @ Dey) @ C @ x - np.diag(alpha) @ est.C @ xe)
    y = C @ x + D @ u
    step = np.concatenate([A @ x + B @ u, K.A @ xk - K.B @ y, est.A @ xe + est.B @ np.concatenate([u, y])])
    assert np.allclose(Acl @ z, step, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("which", ["model", "at_speed"])
def test_small_gain_index_is_the_loop_over_alpha(case, which):
    """The batched push-through form and the Gram sigma_max give the reference's index (the
    alpha loop, the estimator's product realisation, the SVD) to rounding, at the same frequency;
    the LQGi alone too."""
    P, K, dd, alphas = case[which], case["K"], case["dd"], case["alphas"]
    unc = wt.uncertainty_set(case["model"], *case["frd"], DT)
    new, f_new = wt.small_gain_index(P, K, dd, alphas, unc)
    old, f_old = wt.small_gain_index_loop(P, K, dd, alphas, unc)
    assert new == pytest.approx(old, rel=1e-10) and f_new == f_old
    assert wt.small_gain_index(P, K, None, alphas, unc)[0] == pytest.approx(
        wt.small_gain_index_loop(P, K, None, alphas, unc)[0], rel=1e-12)


def test_estimator_response_is_the_series_realisation(case):
    dd = case["dd"]
    f = np.geomspace(1.0, 4000.0, 300)
    from ambdesign.lti import freqresp

    H = freqresp(dd.estimator(), f, DT)
    assert np.allclose(wt.estimator_response(dd, f, DT), H, rtol=1e-10, atol=1e-12 * np.abs(H).max())


def test_sigma_max_is_the_svd():
    rng = np.random.default_rng(0)
    M = rng.standard_normal((7, 50, 4, 4)) + 1j * rng.standard_normal((7, 50, 4, 4))
    M[0, 0] *= 1e-8  # a small matrix: the relative accuracy holds per matrix
    ref = np.linalg.svd(M, compute_uv=False)[..., 0]
    assert np.allclose(wt.sigma_max(M), ref, rtol=1e-13, atol=0)
    assert wt.sigma_max(np.zeros((2, 3, 3)))[0] == 0.0


@pytest.mark.slow
def test_rule_record_same_with_the_reference_checks(monkeypatch):
    """The rule's whole record (every trial's verdict and numbers, the choice and its filter) with
    the fast checks equals the record with the reference checks (SPEC's 8 candidates; ``make
    test`` runs :func:`test_rule_record_same_with_the_reference_checks_on_two_candidates`)."""
    _same_record_with_the_reference_checks(SPEC, monkeypatch)


def test_rule_record_same_with_the_reference_checks_on_two_candidates(monkeypatch):
    """The same on 2 candidates (640 Hz and 10 Hz at order 2 and 0.0625 f1)."""
    spec = DOBCSpec(weights="auto", auto_peaks=[640.0, 10.0], auto_wu_orders=[2], auto_fu_fractions=[0.0625])
    _same_record_with_the_reference_checks(spec, monkeypatch)


def _same_record_with_the_reference_checks(spec, monkeypatch):
    pb = problem(spec, f_speed=950.0, once=True)  # both runs check the same syntheses
    args = (spec, pb["plants"], pb["K"], pb["frd"], DT, pb["design"], pb["alphas"])
    fast = wt.choose(*args, workers=1)
    monkeypatch.setattr(db, "worst_frozen_radius", db.worst_frozen_radius_feedback)
    # the rule's check takes the radius, the alpha and the pole from one solve (db.worst_frozen): the
    # reference takes the radius from the feedback interconnection, the alpha and pole from worst_frozen_pole
    monkeypatch.setattr(db, "worst_frozen", lambda P, K, dd, alphas, est=None: (
        db.worst_frozen_radius_feedback({"p": P}, K, dd, alphas)["p"], *db.worst_frozen_pole(P, K, dd, alphas)[1:]))
    # the index one alpha at a time, the verdict by frequency on every point (the references)
    monkeypatch.setattr(wt, "robust_indices", lambda *a, by_frequency=False: wt.small_gain_index_loop(*a[:6]) + (
        wt.no_worse_by_frequency_full(*a) if by_frequency else ()))
    ref = wt.choose(*args, workers=1)
    assert [t.reason for t in fast.trials] == [t.reason for t in ref.trials] and fast.chosen == ref.chosen
    for a, b in zip(fast.trials, ref.trials):
        assert a.check == b.check and a.predicted_db == b.predicted_db
        assert a.small_gain == pytest.approx(b.small_gain, rel=1e-10, nan_ok=True)
        for k in b.rho:
            assert a.rho[k] == pytest.approx(b.rho[k], abs=1e-7)
    fm, rm = fast.metrics(), ref.metrics()
    assert fm["dobc_weights_refused"] == rm["dobc_weights_refused"]
    assert {k: v for k, v in fm.items() if isinstance(v, str)} == {k: v for k, v in rm.items() if isinstance(v, str)}


def test_largest_scaled_sigma_is_the_full_argmax():
    """The Frobenius-bracket pruning returns the full evaluation's maximum and its first maximiser,
    on a stack with one dominant peak, on a flat one (nothing pruned) and with exact ties."""
    rng = np.random.default_rng(1)
    M = rng.standard_normal((5, 400, 4, 4)) + 1j * rng.standard_normal((5, 400, 4, 4))
    bound = np.geomspace(1e-3, 1.0, 400)
    M[3, 120] *= 1e3
    flat = np.ones((2, 30, 4, 4), complex)
    for S, b in ((M, bound), (M, np.ones(400)), (flat, np.ones(30))):
        full = wt.sigma_max(S) * b[None]
        j, k, v = wt._largest_scaled_sigma(S, b)
        jj, kk = np.unravel_index(int(np.argmax(full)), full.shape)
        assert (j, k) == (jj, kk) and v == full[jj, kk]


def _no_worse_full(sv: np.ndarray, zero: int) -> tuple[bool, float, int]:
    """:func:`ambdesign.invert.weights.no_worse_by_frequency_full`'s verdict on the full (n_alpha, F) values."""
    s0, s = sv[zero], sv.max(axis=0)
    bad = np.where(s0 < 1, s >= 1, s > s0 * (1 + wt._BRACKET_SLACK))
    k = int(np.flatnonzero(bad)[np.argmax(s[bad])]) if bad.any() else int(np.argmax(s))
    return bool(bad.any()), float(s[k]), k


def test_scaled_sigma_no_worse_is_the_full_verdict():
    """The pruned verdict by frequency (:meth:`ambdesign.invert.weights.ScaledSigma.no_worse`) and
    the index from the same stack equal the full evaluation's, bit for bit: the LQGi's s_0 above 1
    in a band and the DOBC worse there, the DOBC worse where s_0 < 1 only, and nothing worse (the
    rows a copy of s_0, or below it), with the largest s then returned."""
    rng = np.random.default_rng(7)
    F = 500
    base = rng.standard_normal((F, 4, 4)) + 1j * rng.standard_normal((F, 4, 4))
    bound = np.geomspace(1e-3, 0.3, F)
    bound[200:220] *= 40  # s_0 above 1 there
    for case in ("worse_where_lqgi_fails", "worse_where_lqgi_passes", "none_worse"):
        M = np.repeat(base[None], 6, axis=0)
        if case == "worse_where_lqgi_fails":
            M[3, 205:210] *= 1.5
        elif case == "worse_where_lqgi_passes":
            M[2, 400] *= 4 / (wt.sigma_max(base[400]) * bound[400])
        else:
            M[1:] *= 0.5
        sv = wt.sigma_max(M) * bound[None]
        sig = wt.ScaledSigma(M, bound)
        got = sig.no_worse(0)
        assert got == _no_worse_full(sv, 0), case
        assert got[0] == (case != "none_worse")
        assert not sig.done.all()  # pruned: some points never evaluated
        j, k, v = sig.largest()
        jj, kk = np.unravel_index(int(np.argmax(sv)), sv.shape)
        assert (j, k, v) == (jj, kk, sv[jj, kk])


def test_q0_model_radius_is_the_assembled_loops(case):
    """On the model its q0 residual is built on, the frozen-alpha loop is block triangular in the
    states (x, x_K, x_Q, e = x - x_hat_0): its eigenvalues are the LQGi loop's, Q's and A - L_0 C's
    for every alpha.  The structural radius (:func:`ambdesign.invert.dobc.q0_model_radius`) is
    the assembled loop's (:func:`ambdesign.invert.dobc.frozen_radii`, every alpha) to rounding,
    each eigenvalue of the assembled loop at alpha = 1 is one of the three blocks' (python-control's
    feedback poles for the LQGi loop); on the model at speed and on a plant with D it is None."""
    P, K, dd, alphas = case["model"], case["K"], case["dd"], case["alphas"]
    lqgi_poles = ct.feedback(ct.ss(*P, DT), K).poles()
    loop = db.lqgi_loop_radius(P, K)
    assert loop == pytest.approx(np.abs(lqgi_poles).max(), rel=1e-12)
    radii = db.frozen_radii(P, K, dd, alphas)
    assert db.q0_model_radius(P, dd, loop) == pytest.approx(radii.max(), abs=1e-12)
    assert radii.max() - radii.min() < 1e-12  # the same for every alpha
    blocks = np.concatenate([lqgi_poles, np.linalg.eigvals(dd.Q.A), np.linalg.eigvals(P[0] - case["L0"] @ P[2])])
    ev = np.linalg.eigvals(db.frozen_loop_matrices(P, K, dd, [np.ones(4)])[0])
    assert len(ev) == len(blocks) and np.abs(ev[:, None] - blocks[None]).min(axis=1).max() < 1e-6
    assert db.q0_model_radius(case["at_speed"], dd, loop) is None
    assert db.q0_model_radius(_with_feedthrough(P), dd, loop) is None
