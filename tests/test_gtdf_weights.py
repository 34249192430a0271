"""The GTDF weights from rig-visible data (``detect.gtdf.weights_rule`` model_decoupling, issue 14):
V from the identification's ARX residual, N and Q / gamma by the filter's decoupling on the model,
the model at speed and the FRD.  Each part against an independent reference: the moving-average
variance by simulation, an ARX fitted to a record with known sensor noise, the decoupling by
python-control's interconnection of the loop, the maximin choice on hand-made candidates."""

import control as ct
import numpy as np
import pytest

from ambdesign.detect import gtdf as gt
from ambdesign.detect import robust
from ambdesign.detect.bank import WeightData, design_bank
from ambdesign.identify.arx import fit_arx
from ambdesign.numerics import spectral_radius
from ambdesign.recipe import DetectSpec

DT = 1e-4


def test_noise_variance_of_the_moving_average_by_simulation():
    # e = w + sum_k A_k w(t-k): the variance of e_c is sigma^2 (1 + sum_k ||A_k[c, :]||^2); simulate it
    rng = np.random.default_rng(0)
    A = 0.4 * rng.standard_normal((3, 2, 2))
    sigma = 0.05
    w = sigma * rng.standard_normal((400_000, 2))
    e = w[3:].copy()
    for k in range(3):
        e += w[2 - k : len(w) - 1 - k] @ A[k].T
    V, s = gt.sensor_noise_variance(A, e.std(axis=0))
    # 4e5 samples: the sample variance's relative standard error is sqrt(2 / 4e5) = 0.2 %
    np.testing.assert_allclose(s, sigma, rtol=0.01)
    assert V == pytest.approx(sigma**2, rel=0.02)


def test_noise_variance_from_an_arx_fitted_to_a_noisy_record():
    # a known 2-output ARX plant (stable, order 2, poles |z| = 0.92 and 0.89, slow enough that the fit needs
    # its A terms) driven by white inputs, white sensor noise of 0.05 on the outputs: the fit's residual, divided
    # by its moving-average gain, gives back the sensor noise
    rng = np.random.default_rng(1)
    A1, A2 = np.array([[-1.8, 0.1], [0.0, -1.7]]), np.array([[0.85, 0.0], [0.05, 0.8]])
    B1 = np.array([[1.0, 0.3], [0.2, 0.8]])
    n, sigma = 60_000, 0.05
    u = 0.1 * rng.standard_normal((n, 2))
    y0 = np.zeros((n, 2))
    for t in range(2, n):
        y0[t] = -A1 @ y0[t - 1] - A2 @ y0[t - 2] + B1 @ u[t - 1]
    y = y0 + sigma * rng.standard_normal((n, 2))
    for na, hi in ((2, 1.12), (8, 1.03)):
        arx = fit_arx(u, y, na=na, nb=na, nk=1)
        V, s = gt.sensor_noise_variance(np.array(arx.A), arx.residual_std)
        # the LS fit of an output-error record is not exact (the ARX absorbs part of the coloured error), so the
        # estimate is an upper bound that tightens with the order: 8 % above at na = 2, 0.2 % at na = 8 (the
        # 0.97 below allows the sample variance's 0.6 % standard error)
        assert np.all(s >= 0.97 * sigma) and np.all(s <= hi * sigma)
        # the bare residual overstates the noise by its moving-average gain
        assert np.all(arx.residual_std > 1.05 * sigma)


def _plant(seed=3, n=6, m=3, p=4):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    A *= 0.97 / np.max(np.abs(np.linalg.eigvals(A)))
    return A, rng.standard_normal((n, m)), rng.standard_normal((p, n))


def _controller(p=4, m=3):
    return ct.ss(np.zeros((1, 1)), np.zeros((1, p)), np.zeros((m, 1)), 0.05 * np.ones((m, p)), DT)


def test_decoupling_against_the_interconnection_of_python_control():
    A, B, C = _plant()
    K = _controller()
    f = np.geomspace(5.0, 500.0, 30)
    g = gt.design_gtdf(A, B, C, 1, gamma=1e-5, Q=0.0, V=0.7, N=1e-3)
    # another plant (the model perturbed) in closed loop: u = -K y + f, y = P u; residual R [u, y]
    Ap = A + 0.02 * np.random.default_rng(9).standard_normal(A.shape)
    P = ct.ss(Ap, B, C, np.zeros((4, 3)), DT)
    src = robust.decoupling_sources(K, (Ap, B, C, np.zeros((4, 3))), None, f, np.zeros((len(f), 4, 3)), (5.0, 500.0),
                                    DT)[0]
    R = g.residual_filter(DT)
    # the loop by python-control: y = (I + P K)^-1 P f, u = f - K y enters the plant; the residual reads the
    # commanded u (= -K y) and y
    S = ct.feedback(P, K, sign=-1)  # f -> y
    U = -K * S  # f -> commanded u
    T = R * ct.append(U, S) * ct.ss([], [], [], np.vstack([np.eye(3), np.eye(3)]), DT)
    fr = T.frequency_response(2 * np.pi * src.f_hz)
    Tw = np.moveaxis(np.asarray(fr.complex), -1, 0)  # (F, p, m)
    nrm = np.linalg.norm(Tw, axis=1)
    ref = 20 * np.log10(nrm[:, 1].min() / (nrm.sum(axis=1) - nrm[:, 1]).max())
    assert gt.residual_decoupling_db(g, DT, src) == pytest.approx(ref, abs=1e-6)


def test_on_its_own_model_the_filter_blocks_the_nuisance_as_n_falls():
    # the game (3.24): the smaller N, the larger the nuisance the filter assumes and the harder it blocks it; in
    # the limit the nuisance is blocked exactly on the design model (thesis ch. 3.2), while on a perturbed plant
    # the leak of the model error stays (here 2.8 dB whatever N)
    A, B, C = _plant()
    K = _controller()
    f = np.geomspace(5.0, 500.0, 30)
    Ap = A + 0.02 * np.random.default_rng(9).standard_normal(A.shape)
    srcs = robust.decoupling_sources(K, (A, B, C, 0), (Ap, B, C, 0), f, np.zeros((len(f), 4, 3)), (5.0, 500.0), DT)
    assert [s.name for s in srcs] == ["model", "model_at_speed", "frd"]
    d = []
    for N in (10.0, 1.0, 1e-3, 1e-6):
        g = gt.design_gtdf(A, B, C, 0, gamma=1e-5, Q=0.0, V=0.7, N=N)
        d.append([gt.residual_decoupling_db(g, DT, s) for s in srcs[:2]])
    d = np.array(d)
    assert np.all(np.diff(d[:, 0]) > 10) and d[-1, 0] > 120
    assert np.all(d[:, 1] < 5)


def _cand(N, rho, **d):
    return gt.WeightCandidate("n", N, rho, 0.9, True, "", d)


def test_least_regret_with_the_frd_cap_and_tolerance():
    names = ["model", "model_at_speed", "frd"]
    c = [_cand(10.0, 0, model=40.0, model_at_speed=18.0, frd=26.0),
         _cand(1.0, 0, model=55.0, model_at_speed=18.3, frd=29.0),
         _cand(0.1, 0, model=90.0, model_at_speed=18.1, frd=29.3),
         _cand(0.01, 0, model=100.0, model_at_speed=12.0, frd=31.0)]
    best = gt.best_by_decoupling(c, names, 0.5)
    # the models are capped at the best FRD (31 dB), so all four tie on the model; the largest regrets are
    # 5.0 (FRD), 2.0 (FRD), 1.7 (FRD), 6.3 (speed): 1.0 and 0.1 within 0.5 dB of the least; next regrets 0 and 0.2
    # tie too, and the rule's tie-break (the largest N) then picks 1.0
    assert [x.N for x in best] == [1.0, 0.1]
    # without the cap the (unverifiable) model decoupling outweighs the speed model: 100 against 90 dB
    no_cap = gt.best_by_decoupling(c, ["model", "model_at_speed"], 0.5)
    assert [x.N for x in no_cap] == [0.01]
    # candidates the rule did not admit never survive, nor set the best a source allows
    c[1].admissible = c[2].admissible = False
    assert [x.N for x in gt.best_by_decoupling(c, names, 0.5)] == [10.0]


def test_a_source_no_weight_decouples_does_not_outvote():
    # on a model at speed where the leak exceeds the target for every weight (zoo-s0-000: about -15 dB) a maximin
    # would follow its 1 dB spread and give up 10 dB on the FRD; the least regret does not
    names = ["model_at_speed", "frd"]
    c = [_cand(22.2, 0, model_at_speed=-14.5, frd=20.3), _cand(0.22, 0, model_at_speed=-15.5, frd=30.9)]
    assert [x.N for x in gt.best_by_decoupling(c, names, 0.5)] == [0.22]


def _sources(A, B, C, K=None):
    """The model, a perturbed "model at speed" and its exact FRD, as decoupling sources under ``K``
    (default: this module's static controller); tests/test_gtdf_noise.py passes its dynamic one."""
    f = np.geomspace(5.0, 500.0, 30)
    Ap = A + 0.02 * np.random.default_rng(9).standard_normal(A.shape)
    Pf = np.stack([C @ np.linalg.solve(np.exp(2j * np.pi * fk * DT) * np.eye(len(A)) - Ap, B) for fk in f])
    return robust.decoupling_sources(_controller() if K is None else K, (A, B, C, 0), (Ap, B, C, 0), f, Pf,
                                     (5.0, 500.0), DT)


def test_choose_weights_picks_the_largest_of_the_best():
    A, B, C = _plant()
    srcs = _sources(A, B, C)
    names = [s.name for s in srcs]
    g, ch = gt.choose_weights(A, B, C, DT, 0, srcs, gamma=1e-5, V=0.0025, N_phys=22.2, n_decades=4, rho_halvings=3)
    assert len(ch.candidates) == 5 + 4 + 1 and ch.sources == names
    n_step = [c for c in ch.candidates if c.step == "n"]
    tied = gt.best_by_decoupling(n_step, names, 0.5)
    assert ch.N == max(c.N for c in tied)
    q_step = [c for c in ch.candidates if c.step == "q"]
    assert ch.rho == max(c.rho for c in gt.best_by_decoupling(q_step, names, 0.5))
    # the filter returned is the one designed at the chosen weights, stable, and meets the convergence condition
    ref = gt.design_gtdf(A, B, C, 0, gamma=1e-5, Q=ch.q, V=0.0025, N=ch.N)
    np.testing.assert_allclose(g.L, ref.L, rtol=1e-12, atol=1e-15)
    assert spectral_radius(g.A - g.L @ g.C) < 1 and g.convergence_margin > 0
    assert ch.q == pytest.approx(ch.rho * 1e-5 / 0.0025)
    # the recorded criterion is the filter's decoupling on each source
    chosen = next(c for c in q_step if c.rho == ch.rho)
    for s in srcs:
        assert chosen.decoupling_db[s.name] == pytest.approx(gt.residual_decoupling_db(g, DT, s), abs=1e-9)


def test_the_bank_uses_the_rule_only_with_rig_data():
    A, B, C = _plant()
    spec = DetectSpec.model_validate({"estimator": {"kind": "h2_fixed_lag", "delay_rule": "fixed", "delay_samples": 4}})
    plain = design_bank(A, B, C, DT, spec)
    assert plain.weight_choices is None and all(f.q == spec.gtdf.q for f in plain.filters)
    rig = WeightData(0.0025, "test", np.full(4, 0.05), 22.2, _sources(A, B, C))
    b = design_bank(A, B, C, DT, spec, rig)
    assert len(b.weight_choices) == 3 and b.weight_data is rig
    m = gt.weight_metrics(b.weight_choices, rig, spec.gtdf)
    assert m["gtdf_weights_rule"] == "model_decoupling" and len(m["gtdf_n"]) == 3
    ncol = len(gt.CANDIDATE_COLUMNS) + 3  # the columns, then one decoupling per source
    assert len(m["gtdf_weight_candidates_1"]) == ncol * len(b.weight_choices[0].candidates)
    assert all(np.isfinite(m["gtdf_weight_candidates_1"]))
    fixed = DetectSpec.model_validate({"gtdf": {"weights_rule": "fixed"}, "estimator": spec.estimator.model_dump()})
    assert design_bank(A, B, C, DT, fixed, rig).weight_choices is None
