"""The cheaper kernels of the weight searches' polish steps (issue 19), each against the one it
stands in for (still the design of record): the doubling Riccati solver against scipy's
ordered-QZ ``solve_discrete_are`` (the same stabilising solution on the bench model's weight sets
and a closed form, the same refusal where there is none, the same design from a search whose
polish steps use it) and the modal contact loop gain against python-control's evaluation."""

import numpy as np
import pytest
import scipy.linalg as sla

from ambdesign.stabilise import lqgi as LQ
from ambdesign.stabilise import search as S
from ambdesign.stabilise import touchdown as td
from ambdesign.stabilise.lqgi import design_lqgi, solve_dare_doubling
from test_stabilise_search import DT, SPEC, ds  # noqa: F401  (the bench's design set, a fixture)


def test_doubling_solves_the_scalar_riccati_equation_in_closed_form():
    """x = a^2 x - (a b x)^2 / (r + b^2 x) + q: the positive root of
    b^2 x^2 + (r (1 - a^2) - q b^2) x - q r = 0."""
    a, b, q, r = 1.2, 0.5, 2.0, 0.3  # unstable a: the stabilising root only
    c1, c0 = r * (1 - a * a) - q * b * b, -q * r
    x = (-c1 + np.sqrt(c1 * c1 - 4 * b * b * c0)) / (2 * b * b)
    X = solve_dare_doubling(np.array([[a]]), np.array([[b]]), np.array([[q]]), np.array([[r]]))
    assert X[0, 0] == pytest.approx(x, rel=1e-13)


def test_doubling_gives_scipys_gains_on_the_bench_models_weight_sets(ds):  # noqa: F811
    """Both Riccati equations of design_lqgi (the 24-state control one with the integrators, the
    20-state filter one) on 40 random weight sets of the search's box: the gains agree with the
    Schur solver's to 1e-8 relative (measured: median 4e-13, largest 7e-9 on 400 sets)."""
    A, B, C = ds.model[:3]
    rng = np.random.default_rng(7)
    b = S._bounds(SPEC)
    for _ in range(40):
        w = S.weights(rng.uniform(b[:, 0], b[:, 1]))
        ref, new = design_lqgi(A, B, C, DT, **w), design_lqgi(A, B, C, DT, **w, riccati="doubling")
        for g in ("K0", "Ki", "L0"):
            x, y = getattr(ref, g), getattr(new, g)
            assert np.max(np.abs(y - x)) <= 1e-8 * np.max(np.abs(x)), g


def test_doubling_refuses_where_there_is_no_stabilising_solution():
    """An unstable mode the input cannot reach: scipy refuses, and so does the doubling solver
    (it hands the equation on instead of returning a non-stabilising iterate)."""
    A = np.diag([1.5, 0.5])
    B = np.array([[0.0], [1.0]])
    Q, R = np.eye(2), np.eye(1)
    with pytest.raises(np.linalg.LinAlgError) as ref:
        sla.solve_discrete_are(A, B, Q, R)
    with pytest.raises(type(ref.value)):
        solve_dare_doubling(A, B, Q, R)


def test_doubling_hands_over_when_it_does_not_converge(monkeypatch):
    """Too few doublings: the Schur solver's answer, bit for bit (not the unsettled iterate)."""
    rng = np.random.default_rng(1)
    A = 0.999 * np.linalg.qr(rng.standard_normal((6, 6)))[0]
    B, Q, R = rng.standard_normal((6, 2)), np.eye(6), np.eye(2)
    X = solve_dare_doubling(A, B, Q, R, max_it=2)
    assert np.array_equal(X, sla.solve_discrete_are(A, B, Q, R))


def test_search_with_doubling_polish_steps_is_the_schur_search_bit_for_bit(ds, monkeypatch):  # noqa: F811
    """The polish's steps on the doubling solver and every kept candidate on the Schur solver
    give the design of a search on the Schur solver alone, bit for bit: the same simplex steps
    (the same weights), the same random candidates' scores and the same controller (fails when
    the kept candidates, too, are scored with the doubling solver's gains)."""
    fast = S.search(ds, SPEC, 16.0)
    calls = []

    def schur_only(A, B, Q, R, **k):
        calls.append(1)
        return sla.solve_discrete_are(A, B, Q, R)

    monkeypatch.setattr(LQ, "solve_dare_doubling", schur_only)
    ref = S.search(ds, SPEC, 16.0)
    assert calls  # the polish's steps did go through the doubling solver's place
    assert fast[0].score == ref[0].score and np.array_equal(fast[0].lg, ref[0].lg)
    for M in "ABCD":
        assert np.array_equal(getattr(fast[0].lqgi.controller, M), getattr(ref[0].lqgi.controller, M))
    assert [c.score for c in fast[1]] == [c.score for c in ref[1]]


def test_modal_contact_gain_is_the_hessenberg_one_to_rounding():
    """ContactGain: called, LiftoffChoice.kappa_of bit for bit; ``modal``, the same kappa (1e-10
    relative) and peak on a sharp resonance (damping 5e-4, on the refined grid) and a damped one."""
    from test_touchdown_search import U_G, _plant, _resonant

    p = _plant()
    c = td.choose_liftoff(p, U_G, _resonant(700.0, 1e-3, 1e-4)[1], _resonant(700.0, 1e-3, 1e-4)[1], DT)
    g = c.contact_gain
    for f0, zeta in ((650.0, 5e-4), (800.0, 0.3)):
        _, K = _resonant(f0, zeta, 2e-4)
        assert g(K) == c.kappa_of(K)
        k, f_pk = g.modal(K)
        assert k == pytest.approx(g(K)[0], rel=1e-10) and f_pk == g(K)[1]


def test_contact_search_with_modal_steps_is_the_exact_search_bit_for_bit(ds, monkeypatch):  # noqa: F811
    """search_contact with a ContactGain (the polishes' steps on the modal kappa and the doubling
    solver) returns the record of the search whose steps use python-control's kappa and the
    Schur solver, bit for bit; the limit between the draws' gains, so that it binds."""
    from test_touchdown_search import U_G, _plant

    cm = td.contact_model(_plant(), U_G)
    g = td.ContactGain(cm, DT)
    spec = SPEC.model_copy(update={"n_polish": 2})
    _, cands = S.search(ds, spec, 5.0)
    ks = sorted(g(c.lqgi.controller)[0] for c in cands if c.feasible)
    kmax = 0.5 * (ks[len(ks) // 2 - 1] + ks[len(ks) // 2])
    fast = S.search_contact(ds, spec, 5.0, g, kappa_max=kmax, drawn=cands, workers=1)
    monkeypatch.setattr(LQ, "solve_dare_doubling", lambda A, B, Q, R, **k: sla.solve_discrete_are(A, B, Q, R))
    ref = S.search_contact(ds, spec, 5.0, lambda K: g(K), kappa_max=kmax, drawn=cands, workers=1)
    assert ref.best is not None and ref.evals > spec.n_random
    rec = lambda cs: (cs.kappa, cs.peak_hz, cs.evals, cs.admissible_random, cs.feasible_random, cs.best.score,  # noqa: E731
                      tuple(cs.best.lg), cs.best.lqgi.controller.A.tobytes())
    assert rec(fast) == rec(ref)
