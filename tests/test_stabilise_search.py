"""The fast weight search of issue 19 against independent references: the closed-loop modes and
the modal per-axis sensitivity against python-control's feedback and the inverse of I + P K,
each candidate's score against the evaluation before issue 19 (kept as ``legacy``), and the
search's result independent of the number of workers."""

import os

import control as ct
import numpy as np
import pytest

from ambdesign import runtime
from ambdesign.lti import freqresp
from ambdesign.recipe import LQGiSearch
from ambdesign.stabilise import search as S
from ambdesign.stabilise.lqgi import design_lqgi
from ambdesign.stabilise.robust import axis_peak, axis_peak_modal, loop_modes, sensitivity_figures

DT = 1e-4
SPEC = LQGiSearch(n_random=24, n_polish=1, polish_evals=30)


@pytest.fixture(scope="module")
def ds(stage_chain):
    from ambdesign.artefacts import IdentifyArtefact, sweep_frd

    ident = IdentifyArtefact.read(stage_chain("identify")[1] / "identify.h5")
    m = ident.model
    return S.DesignSet((m.A, m.B, m.C, m.D), m.dt, *sweep_frd(ident.frd), 0.1, 45.0)


def _draws(n, seed=3):
    rng = np.random.default_rng(seed)
    b = np.array([SPEC.log10_q_i, SPEC.log10_r_u, SPEC.log10_w_u, SPEC.log10_v_y, SPEC.log10_w_state,
                  SPEC.log10_rear_q_y, SPEC.log10_rear_r_u, SPEC.log10_q_dy], float)
    return [rng.uniform(b[:, 0], b[:, 1]) for _ in range(n)]


def test_loop_modes_are_python_controls_closed_loop_and_give_S_o(ds):
    K = design_lqgi(*ds.model[:3], DT, **S.weights(_draws(1)[0])).controller
    for P, Pd in zip(ds.models, ds.P_dense):
        lp = loop_modes(P, K)
        ref = ct.feedback(ct.ss(*P, DT), K).poles()
        np.testing.assert_allclose(np.sort_complex(lp.lam), np.sort_complex(ref), rtol=0, atol=1e-10)
        if lp.radius < 1:
            assert lp.W is not None
            # diag S_o from the residues against the inverse of I + P K on the grid
            Kd = freqresp(K, ds.f_dense, DT)
            So = np.linalg.inv(np.eye(4) + Pd @ Kd)
            d = np.abs(1 + (1 / (np.exp(2j * np.pi * ds.f_dense * DT)[:, None] - lp.lam)) @ lp.W)
            np.testing.assert_allclose(d, np.abs(np.diagonal(So, axis1=1, axis2=2)), rtol=1e-9)
            a, b = axis_peak(Pd, Kd, ds.f_dense), axis_peak_modal(lp, ds.f_dense, DT)
            assert b["peak_axis_db"] == pytest.approx(a["peak_axis_db"], abs=1e-9)
            assert b["bandwidth_hz"] == a["bandwidth_hz"]


def test_loop_modes_siso_closed_form():
    """y = b / (z - a) u, u = k e: closed-loop pole a - b k, S = (z - a) / (z - a + b k)."""
    a, b, k = 0.9, 0.1, 2.0
    P = (np.array([[a]]), np.array([[b]]), np.array([[1.0]]), np.zeros((1, 1)))
    K = (np.array([[0.0]]), np.array([[1.0]]), np.array([[k]]), np.zeros((1, 1)))  # u = k e delayed: k / z
    lp = loop_modes(P, K)
    f = np.geomspace(1, 4990, 300)
    z = np.exp(2j * np.pi * f * DT)
    S = 1 / (1 + b / (z - a) * k / z)
    np.testing.assert_allclose(np.abs(1 + (1 / (z[:, None] - lp.lam)) @ lp.W)[:, 0], np.abs(S), rtol=1e-12)
    np.testing.assert_allclose(np.sort_complex(lp.lam), np.sort_complex(np.roots([1, -a, b * k])), rtol=1e-12)


def test_loop_modes_refuse_feedthrough():
    P = (np.array([[0.5]]), np.array([[1.0]]), np.array([[1.0]]), np.array([[0.1]]))
    K = (np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[0.4]]))
    lp = loop_modes(P, K)
    assert lp.W is None  # the caller evaluates S_o on the grid


def test_axis_peak_is_the_same_bits_as_sensitivity_figures(ds):
    K = design_lqgi(*ds.model[:3], DT, **S.weights(_draws(1)[0])).controller
    Kd = freqresp(K, ds.f_dense, DT)
    a, full = axis_peak(ds.P_dense[0], Kd, ds.f_dense), sensitivity_figures(ds.P_dense[0], Kd, ds.f_dense)
    assert a["peak_axis_db"] == full["peak_axis_db"] and a["bandwidth_hz"] == full["bandwidth_hz"]


def test_each_candidate_scores_as_before_issue_19(ds):
    for lg in _draws(30):
        new, old = S.evaluate(lg, ds, 16.0), S.evaluate(lg, ds, 16.0, legacy=True)
        assert new.feasible == old.feasible and new.why.split(" (")[0] == old.why.split(" (")[0]
        assert new.score == pytest.approx(old.score, rel=1e-9)
        if new.feasible:
            full = S.evaluate(lg, ds, 16.0, full=True)
            assert full.score == pytest.approx(new.score, rel=1e-9)
            assert full.frd["peak_sv_db"] == pytest.approx(old.frd["peak_sv_db"], rel=1e-9)
            assert full.model[0]["disk_gain_margin_db"] == pytest.approx(old.model[0]["disk_gain_margin_db"], rel=1e-9)


def _same_on_one_and_two_workers(ds, monkeypatch, spec):
    goals = {"a": (spec, 16.0), "b": (spec.model_copy(update={"seed": 1}), 5.0)}
    one = S.search_goals(ds, goals, workers=1)
    monkeypatch.setattr(S, "_can_fork", lambda: True)
    monkeypatch.setattr(runtime, "can_fork", lambda: True)  # the shared runner's own test (pytest may hold threads)
    search = S.search

    def in_process(*a, log, **k):  # forked workers inherit the patch: each search names its process
        log(f"pid {os.getpid()}")
        return search(*a, log=log, **k)

    monkeypatch.setattr(S, "search", in_process)
    lines = []
    two = S.search_goals(ds, goals, workers=2, log=lines.append)
    assert any("on 2 worker processes" in s for s in lines)
    pids = {s.split(": ")[0]: s.split("pid ")[1] for s in lines if "pid " in s}
    assert len(set(pids.values())) == 2 and str(os.getpid()) not in pids.values()  # two workers, not this one
    for k in goals:
        (b1, c1), (b2, c2) = one[k], two[k]
        np.testing.assert_array_equal(b1.lg, b2.lg)
        assert b1.score == b2.score
        np.testing.assert_array_equal(b1.lqgi.controller.A, b2.lqgi.controller.A)
        assert [c.score for c in c1] == [c.score for c in c2]
    # and the same design as the evaluation before issue 19
    old, _ = search(ds, goals["a"][0], 16.0, legacy=True)
    np.testing.assert_allclose(one["a"][0].lg, old.lg, rtol=1e-9)
    np.testing.assert_allclose(one["a"][0].lqgi.controller.A, old.lqgi.controller.A, rtol=1e-6, atol=1e-9)


@pytest.mark.slow
def test_search_is_the_same_on_any_number_of_workers(ds, monkeypatch):
    """Two goals (24 random candidates and a 30-evaluation polish each) on one process and on two
    forked workers: the same designs and candidate scores, and the design of the evaluation
    before issue 19 (``make test`` runs :func:`test_tiny_search_is_the_same_on_any_number_of_workers`)."""
    _same_on_one_and_two_workers(ds, monkeypatch, SPEC)


def test_tiny_search_is_the_same_on_any_number_of_workers(ds, monkeypatch):
    """The same property on 6 random candidates and an 8-evaluation polish per goal."""
    _same_on_one_and_two_workers(ds, monkeypatch, LQGiSearch(n_random=6, n_polish=1, polish_evals=8))


def test_no_forking_from_a_worker_or_a_threaded_process(monkeypatch):
    import threading

    monkeypatch.setattr(threading, "active_count", lambda: 3)
    assert not S._can_fork()


def test_workers_from_the_environment(monkeypatch):
    monkeypatch.setenv("AMB_WORKERS", "1")
    assert S.default_workers() == 1
    monkeypatch.delenv("AMB_WORKERS")
    assert S.default_workers() == 2


def test_search_rounds_continue_only_above_the_target(ds):
    """Issue 14: further rounds are drawn from the same random stream while the design score is
    above the target.  Reference: the one-round search (no target), and a brute-force rerun of
    every round's candidates from the stream by hand."""
    spec = SPEC.model_copy(update={"n_random": 12, "n_polish": 1, "polish_evals": 10, "max_rounds": 3,
                                  "gain_tuning_steps": 0})  # the rounds alone (the tuning: test_stabilise_tune.py)
    one, c_one = S.search(ds, spec, 16.0)
    assert one.rounds == 1 and len(c_one) == 12
    met, c_met = S.search(ds, spec, 16.0, target_db=1e3)  # met in round 1: the one-round search, bit for bit
    assert met.rounds == 1
    np.testing.assert_array_equal(met.lg, one.lg)
    assert met.score == one.score and [c.score for c in c_met] == [c.score for c in c_one]
    hard, c_hard = S.search(ds, spec, 16.0, target_db=-1e3)  # never met: every round runs
    assert hard.rounds == 3 and len(c_hard) == 36
    assert hard.score <= one.score
    rng = np.random.default_rng(spec.seed)
    b = np.array([spec.log10_q_i, spec.log10_r_u, spec.log10_w_u, spec.log10_v_y, spec.log10_w_state,
                  spec.log10_rear_q_y, spec.log10_rear_r_u, spec.log10_q_dy], float)
    ref = sorted(S.evaluate(rng.uniform(b[:, 0], b[:, 1]), ds, 16.0).score for _ in range(36))
    np.testing.assert_allclose([c.score for c in c_hard], ref, rtol=0, atol=0)
    assert hard.score <= ref[0]  # the best random candidate of any round, or a better polish


def test_max_rounds_is_bounded():
    from pydantic import ValidationError

    with pytest.raises(ValidationError, match="max_rounds"):
        LQGiSearch(max_rounds=0)
