"""The GTDF weights rule with noise in its criterion (issue 14, s37): the noise part of the threshold
predicted from V through the residual filter in the closed loop, and the smallest detectable fault
the rule scores.  References: a brute-force simulation of the loop (python-control), the sample
autocovariance, the chi-square law of a windowed mean square of white noise, and hand-made candidates."""

import control as ct
import numpy as np
import pytest
from scipy import stats
from scipy.signal import fftconvolve

from ambdesign.detect import gtdf as gt
from ambdesign.detect import robust
from ambdesign.detect.bank import WeightData, design_bank
from ambdesign.recipe import DetectSpec
from test_gtdf_weights import _plant
from test_gtdf_weights import _sources as sources_under

DT = 1e-4


def _controller(p=4, m=3):
    # a dynamic controller (one state) so that the noise path runs through its states too
    # (small gains on the stable test plant: the loop stays stable, checked in the tests that need it)
    return ct.ss([[0.5]], 0.005 * np.ones((1, p)), 0.005 * np.ones((m, 1)), 0.0025 * np.ones((m, p)), DT)


def _simulated_residual(g, K, A, B, C, V, n, seed=0):
    """Brute force: white sensor noise through the loop u = -K y_meas, y_meas = C x + w, x+ = A x + B u, and
    the filter's residual generator on [u, y_meas], by python-control's interconnection and forced_response."""
    p, m = C.shape[0], B.shape[1]
    P = ct.ss(A, B, C, np.zeros((p, m)), DT)
    # w -> y_meas = (I + P K)^-1 w ; w -> u = -K (I + P K)^-1 w
    S = ct.feedback(ct.ss([], [], [], np.eye(p), DT), P * K, sign=-1)
    U = -K * S
    R = g.residual_filter(DT)
    T = R * ct.append(U, S) * ct.ss([], [], [], np.vstack([np.eye(p), np.eye(p)]), DT)
    w = np.sqrt(V) * np.random.default_rng(seed).standard_normal((p, n))
    # the record by convolution with the impulse response of python-control's interconnection (its Markov
    # parameters D, C B, C A B, ...), decayed below 1e-8 of its peak after `taps` samples (the loop's spectral
    # radius is below 0.98); a forced_response of this length would take minutes
    taps = 1500
    At, Bt, Ct, Dt = (np.asarray(x, float) for x in (T.A, T.B, T.C, T.D))
    h = np.empty((Ct.shape[0], p, taps))
    h[:, :, 0], X = Dt, Bt
    for k in range(1, taps):
        h[:, :, k], X = Ct @ X, At @ X
    assert np.abs(h[:, :, -50:]).max() < 1e-8 * np.abs(h).max()
    r = np.zeros((h.shape[0], n))
    for o in range(h.shape[0]):
        for i in range(p):
            r[o] += fftconvolve(w[i], h[o, i])[:n]
    return r.T


def test_the_noise_loop_and_autocovariance_against_a_simulation():
    A, B, C = _plant()
    K = _controller()
    V = 0.0025
    g = gt.design_gtdf(A, B, C, 1, gamma=1e-5, Q=0.0, V=V, N=1e-2)
    loop = robust.noise_loop(K, (A, B, C, 0), V, 50, 1e-6)
    assert np.max(np.abs(np.linalg.eigvals(loop.A))) < 1.0  # the loop is stable (a precondition)
    Rt = gt.residual_autocovariance(*gt.noise_to_residual(g, DT, loop), V, 6)
    r = _simulated_residual(g, K, A, B, C, V, 400_000)[1000:]
    for tau in range(6):
        emp = r[tau:].T @ r[:len(r) - tau] / (len(r) - tau)
        # 4e5 samples: the sample covariance's standard error is about 0.2 % of tr R(0)
        np.testing.assert_allclose(emp, Rt[tau], atol=0.01 * np.trace(Rt[0]))
    assert np.sqrt(np.trace(Rt[0])) == pytest.approx(np.sqrt(np.mean(np.sum(r**2, axis=1))), rel=0.005)


def test_the_windowed_mean_square_law_against_a_simulation():
    # the Satterthwaite law of z = (1/W) sum ||r||^2: its mean and variance (Isserlis) against the record's
    A, B, C = _plant()
    K = _controller()
    V, W = 0.0025, 40
    g = gt.design_gtdf(A, B, C, 0, gamma=1e-5, Q=0.0, V=V, N=1e-2)
    loop = robust.noise_loop(K, (A, B, C, 0), V, W, 1e-3)
    nt = gt.predicted_noise_threshold(g, DT, loop)
    r = _simulated_residual(g, K, A, B, C, V, 600_000, seed=1)[1000:]
    q = np.sum(r**2, axis=1)
    z = np.convolve(q, np.ones(W) / W, mode="valid")
    assert nt.rms**2 == pytest.approx(z.mean(), rel=0.005)
    # Var z = 2 (E z)^2 / nu; the variance of a strongly correlated windowed series is known to a few per cent
    assert 2 * nt.rms**4 / nt.dof == pytest.approx(z.var(), rel=0.05)
    # the threshold a window exceeds with probability p = 1e-3: the chi-square law's quantile against the record's
    assert nt.eps**2 == pytest.approx(np.quantile(z, 1 - 1e-3), rel=0.08)
    assert nt.kappa == pytest.approx(nt.eps / nt.rms)


def test_white_noise_through_a_static_residual_is_chi_square():
    # a residual r = H w with H a rank-k projector and w white: z W / V is exactly chi^2 with k W degrees of
    # freedom, so nu = k W and eps^2 = V chi2.isf(p, k W) / W
    p, k, W, V = 4, 2, 25, 0.01
    U = np.linalg.qr(np.random.default_rng(0).standard_normal((p, k)))[0]
    H = U @ U.T
    g = gt.design_gtdf(*_plant(), 0, gamma=1e-5, Q=0.0, V=V, N=1.0)
    g.A, g.B, g.C, g.L, g.H = np.zeros((1, 1)), np.zeros((1, 3)), np.zeros((p, 1)), np.zeros((1, p)), H
    loop = gt.NoiseLoop(np.zeros((1, 1)), np.zeros((1, p)), np.zeros((3 + p, 1)), np.vstack([np.zeros((3, p)), np.eye(p)]),
                        V, W, 1e-4)
    nt = gt.predicted_noise_threshold(g, DT, loop)
    assert nt.dof == pytest.approx(k * W, rel=1e-12)
    assert nt.eps**2 == pytest.approx(V * stats.chi2.isf(1e-4, k * W) / W, rel=1e-12)


def test_detectability_is_the_smallest_fault_the_threshold_flags():
    # eps = max(noise, a leak): noise-set and leak-set, and without noise the decoupling less 20 log10 a
    assert gt.detectability_db(10.0, 0.1, 0.3, 0.2) == pytest.approx(-20 * np.log10(0.2 / 10.0))
    assert gt.detectability_db(10.0, 1.0, 0.3, 0.2) == pytest.approx(-20 * np.log10(0.3 / 10.0))
    assert gt.detectability_db(10.0, 1.0, 0.3, 0.0) == pytest.approx(20 * np.log10(10.0 / 1.0) - 20 * np.log10(0.3))


def _cand(N, **d):
    return gt.WeightCandidate("n", N, 0.0, 0.9, True, "", {k: v[0] for k, v in d.items()},
                              {k: v[1] for k, v in d.items()})


def test_the_rule_follows_the_noise_where_the_threshold_is_noise_set():
    # zoo-s0-001's channel 2 in miniature: the smaller N decouples 10 dB better, but the threshold is set by the
    # noise, and its target response is 3x weaker: its smallest detectable fault is 3x larger.  By decoupling the
    # rule takes it; by the smallest detectable fault it keeps the larger N
    names = ["model", "frd"]
    c = [_cand(22.2, model=(30.0, 30.0), frd=(20.0, 30.0)), _cand(0.22, model=(40.0, 20.5), frd=(30.0, 20.5))]
    assert [x.N for x in gt.best_by_decoupling(c, names, 0.5)] == [0.22]
    assert [x.N for x in gt.best_by_decoupling(c, names, 0.5, key="detectability_db")] == [22.2]


def _sources(A, B, C):
    return sources_under(A, B, C, _controller())


def test_choose_weights_scores_the_smallest_detectable_fault():
    A, B, C = _plant()
    srcs = _sources(A, B, C)
    V = 0.0025
    loop = robust.noise_loop(_controller(), (A, B, C, 0), V, 50, 1e-6)
    g, ch = gt.choose_weights(A, B, C, DT, 0, srcs, gamma=1e-5, V=V, N_phys=22.2, n_decades=4, rho_halvings=3,
                              noise=loop, fault_v=0.3)
    names = ch.sources
    n_step = [c for c in ch.candidates if c.step == "n"]
    assert ch.N == max(c.N for c in gt.best_by_decoupling(n_step, names, 0.5, key="detectability_db"))
    chosen = next(c for c in ch.candidates if c.step == "q" and c.rho == ch.rho)
    # the recorded score is the smallest detectable fault of the filter returned, its noise part predicted on it
    nt = gt.predicted_noise_threshold(g, DT, loop)
    assert chosen.noise.eps == pytest.approx(nt.eps, rel=1e-12)
    for s in srcs:
        t, lk = gt.residual_target_and_leak(g, DT, s)
        assert chosen.detectability_db[s.name] == pytest.approx(gt.detectability_db(t, lk, 0.3, nt.eps), abs=1e-9)
        assert chosen.decoupling_db[s.name] == pytest.approx(gt.residual_decoupling_db(g, DT, s), abs=1e-9)
    # an unstable loop has no stationary noise law: refused
    bad = gt.NoiseLoop(1.01 * np.eye(1), np.zeros((1, 4)), np.zeros((7, 1)), np.vstack([np.zeros((3, 4)), np.eye(4)]),
                       V, 50, 1e-6)
    with pytest.raises(ValueError, match="not stable"):
        gt.predicted_noise_threshold(g, DT, bad)
    with pytest.raises(ValueError, match="fault_v"):
        gt.choose_weights(A, B, C, DT, 0, srcs, gamma=1e-5, V=V, N_phys=22.2, noise=loop)


def test_the_bank_records_the_noise_criterion():
    A, B, C = _plant()
    spec = DetectSpec.model_validate({"estimator": {"kind": "h2_fixed_lag", "delay_rule": "fixed", "delay_samples": 4}})
    assert spec.gtdf.weights_criterion == "smallest_detectable_fault"
    loop = robust.noise_loop(_controller(), (A, B, C, 0), 0.0025, 50, 1e-6)
    rig = WeightData(0.0025, "test", np.full(4, 0.05), 2.0 / 0.3**2, _sources(A, B, C), loop)
    assert rig.fault_v == pytest.approx(0.3)
    b = design_bank(A, B, C, DT, spec, rig)
    m = gt.weight_metrics(b.weight_choices, rig, spec.gtdf)
    assert m["gtdf_weights_criterion"] == "smallest_detectable_fault"
    assert len(m["gtdf_noise_threshold_predicted"]) == 3 and all(x > 0 for x in m["gtdf_noise_threshold_predicted"])
    ncol = len(gt.CANDIDATE_COLUMNS) + 3 + 1 + 3  # the columns, decoupling per source, noise eps, detectability
    assert len(m["gtdf_weight_candidates_1"]) == ncol * len(b.weight_choices[0].candidates)
    # one name per column (the step column's own name holds one ", ")
    assert len(m["gtdf_candidate_columns"].split(", ")) == ncol + 1
