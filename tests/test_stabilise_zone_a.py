"""The lift-off LQGi's zone-A rule (issue 14, zoo-s0-003): a design that is to lift and whose
rig-visible design score is above stabilise.sensitivity_gate_db has its gains tuned
(ambdesign.stabilise.search.tune_to_gate), with a further condition (the contact loop gain below 1)
on every accepted step; within the gate, or with 0 steps, nothing changes (the same object).
Checked against independent references: python-control's closed loops and K(z), the design score
recomputed from scratch, and the contact loop gain's closed form for static controllers
(tests/test_touchdown.py)."""

from types import SimpleNamespace

import control as ct
import numpy as np
import pytest

from ambdesign.lti import freqresp
from ambdesign.stabilise import search as S
from ambdesign.stabilise import touchdown as td
from ambdesign.stabilise.lqgi import design_lqgi

DT = 1e-4


@pytest.fixture(scope="module")
def siso():
    """P(z) = b / (z - a), an unstable pole at 30 Hz; the FRD is the model; a start far from the
    best gains (tests/test_stabilise_tune.py: more than 10 dB to gain)."""
    a = np.exp(2 * np.pi * 30 * DT)
    A, B, C, D = np.array([[a]]), np.array([[0.05]]), np.array([[1.0]]), np.zeros((1, 1))
    f_frd = np.geomspace(5, 0.499 / DT, 60)
    ds = S.DesignSet((A, B, C, D), DT, f_frd, freqresp((A, B, C, D), f_frd, DT), 0.0, 45.0)
    L = design_lqgi(A, B, C, DT, q_y=1.0, q_i=1e-3, r_u=1e2, w_u=1.0, v_y=1.0, w_state=1e-6)
    c = S.score_lqgi(L, np.zeros(8), ds, 20.0, full=True)
    assert c.feasible
    return ds, c, 20.0


def _peak_db(K, ds):
    """The design score without penalty from scratch: python-control's K(z) and P(z) on the FRD
    and dense grids, |1 / (1 + P K)| at its largest (SISO: the per-axis peak)."""
    out = []
    for f in (ds.f_frd, ds.f_dense):
        z = np.exp(2j * np.pi * f * DT)
        P = ct.ss(*ds.model, DT)
        S_ = 1.0 / (1.0 + np.squeeze(P(z)) * np.squeeze(K(z)))
        out.append(20 * np.log10(np.abs(S_).max()))
    return max(out)


def test_within_the_gate_or_no_steps_is_the_start_itself(siso):
    ds, c, bw = siso
    d = S.design_db(c)
    assert d == pytest.approx(_peak_db(c.lqgi.controller, ds), abs=1e-9)
    assert S.tune_to_gate(c, ds, bw, d, 20) is c  # at the gate: within it
    assert S.tune_to_gate(c, ds, bw, d + 5.0, 20) is c
    assert S.tune_to_gate(c, ds, bw, d - 5.0, 0) is c  # 0 steps: the rule is off
    assert c.tuning is None  # and nothing ran


def test_above_the_gate_tunes_and_is_never_worse(siso):
    ds, c, bw = siso
    d0 = S.design_db(c)
    lines = []
    out = S.tune_to_gate(c, ds, bw, d0 - 1.0, 6, log=lines.append)
    assert out is not c and out.rule == "gain_tuning" and out.tuning.accepted >= 1
    assert "above the gate" in lines[0]
    d1 = S.design_db(out)
    assert d1 < d0 - 1.0  # this start has far better gains near it (> 10 dB)
    assert d1 == pytest.approx(_peak_db(out.lqgi.controller, ds), abs=1e-6)  # independent evaluation
    assert np.abs(ct.feedback(ct.ss(*ds.model, DT), out.lqgi.controller).poles()).max() < 1
    assert out.frd is not None and "peak_axis_hz" in out.frd  # every figure, as the stage's metrics need


def test_a_condition_no_step_meets_returns_the_start(siso):
    ds, c, bw = siso
    c2 = S.score_lqgi(c.lqgi, c.lg, ds, bw, full=True)
    start = (c2.lqgi.K0.copy(), c2.lqgi.Ki.copy(), c2.lqgi.L0.copy())
    only_start = lambda L: all(np.array_equal(a, b) for a, b in zip((L.K0, L.Ki, L.L0), start))  # noqa: E731
    out = S.tune_to_gate(c2, ds, bw, S.design_db(c2) - 1.0, 4, admissible=only_start)
    assert out is c2 and out.tuning is not None and out.tuning.accepted == 0
    c3 = S.score_lqgi(c.lqgi, c.lg, ds, bw, full=True)
    lines = []
    assert S.tune_to_gate(c3, ds, bw, S.design_db(c3) - 1.0, 4, log=lines.append, admissible=lambda L: False) is c3
    assert c3.tuning is None and "does not meet" in lines[0]  # a start outside the condition: not tuned


def test_every_accepted_step_meets_the_condition(siso):
    """A condition that binds: the controller's gain at 2 kHz at most 3 times the start's (the
    tuning alone raises it 7 times in 6 steps); the tuned design meets it by python-control's
    K(z), and still improves on the start."""
    ds, c, bw = siso
    z = np.exp(2j * np.pi * 2000.0 * DT)
    gain = lambda L: abs(complex(np.squeeze(L.controller(z))))  # noqa: E731
    g0 = gain(c.lqgi)
    free = S.tune_to_gate(S.score_lqgi(c.lqgi, c.lg, ds, bw, full=True), ds, bw, S.design_db(c) - 1.0, 6)
    assert gain(free.lqgi) > 3 * g0  # the condition is not vacuous here
    held = S.tune_to_gate(S.score_lqgi(c.lqgi, c.lg, ds, bw, full=True), ds, bw, S.design_db(c) - 1.0, 6,
                          admissible=lambda L: gain(L) <= 3 * g0)
    assert held.tuning.accepted >= 1 and gain(held.lqgi) <= 3 * g0
    assert S.design_db(free) < S.design_db(held) < S.design_db(c)


def _plant():
    b = SimpleNamespace(capacity_n=1000.0, air_gap_m=5e-4, bias_current_a=2.5)
    return SimpleNamespace(front_bearing=b, rear_bearing=b, amplifier=SimpleNamespace(gain_a_per_v=0.5, bandwidth_hz=1500.0),
                           touchdown=SimpleNamespace(clearance_um=200.0, contact_stiffness_n_per_m=1e8,
                                                     contact_damping_ns_per_m=2e4), gravity_m_per_s2=9.81)


U_G = np.array([0.12, 0.11, 0.25, 0.24])


def _static(g):
    return ct.ss(np.zeros((0, 0)), np.zeros((0, 4)), np.zeros((4, 0)), g * np.eye(4), DT)


def test_with_liftoff_decides_the_rule_again():
    p = _plant()
    k1, _ = td.contact_loop_gain(_static(1.0), td.contact_model(p, U_G), DT)
    soft, mid, hard = _static(0.5 / k1), _static(0.8 / k1), _static(1.5 / k1)
    c = td.choose_liftoff(p, U_G, hard, mid, DT)
    assert c.rule == 1
    s = c.with_liftoff(soft)  # the lift-off LQGi's tuned gains below 1: it lifts
    assert (s.rule, s.use_lqgi, s.kappa) == (0, False, pytest.approx(0.5))
    h = td.choose_liftoff(p, U_G, soft, _static(2.0 / k1), DT).with_liftoff(hard)
    assert (h.rule, h.use_lqgi, h.kappa) == (2, False, pytest.approx(1.5))  # neither below 1, the lift-off LQGi smaller
    from dataclasses import replace

    r3 = replace(c, rule=3, use_lqgi=False, search=SimpleNamespace(kappa=0.7, peak_hz=500.0))
    k = r3.with_liftoff(soft)  # rule 3 stands (the search's design lifts); the lift-off LQGi's figure updated
    assert (k.rule, k.kappa, k.kappa_liftoff) == (3, 0.7, pytest.approx(0.5))


def test_contact_to_gate_keeps_the_search_without_a_design_or_within_the_gate(siso):
    ds, c, bw = siso
    none = S.ContactSearch(None, None, None, 1.0, 0, 0, 0, 0.0)
    assert S.contact_to_gate(none, ds, bw, 0.0, 10, kappa_of=lambda K: (0.5, 1.0)) is none
    within = S.ContactSearch(c, 0.5, 100.0, 1.0, 1, 1, 1, 0.0)
    assert S.contact_to_gate(within, ds, bw, S.design_db(c) + 1.0, 10, kappa_of=lambda K: (0.5, 1.0)) is within


def test_contact_to_gate_tunes_with_the_limit_kept(siso):
    """The contact loop gain stood in for by the controller's gain at 2 kHz over 3 times the
    start's (1/3 at the start): its limit 1 binds (see above); the record carries the tuned
    design and its value, and qualifies for rule 3."""
    ds, c0, bw = siso
    c = S.score_lqgi(c0.lqgi, c0.lg, ds, bw, full=True)
    z = np.exp(2j * np.pi * 2000.0 * DT)
    g0 = abs(complex(np.squeeze(c.lqgi.controller(z))))
    kappa_of = lambda K: (abs(complex(np.squeeze(K(z)))) / (3 * g0), 2000.0)  # noqa: E731
    cs = S.ContactSearch(c, 1 / 3, 2000.0, 1.0, 1, 1, 1, 0.0)
    out = S.contact_to_gate(cs, ds, bw, S.design_db(c) - 1.0, 6, kappa_of)
    assert out is not cs and out.tuned and out.best.rule == "gain_tuning" and not cs.tuned
    assert 1 / 3 < out.kappa < 1.0 and out.kappa == pytest.approx(kappa_of(out.best.lqgi.controller)[0], rel=1e-12)
    assert S.design_db(out.best) < S.design_db(c)
    lift = td.LiftoffChoice(False, 2, 2.0, 3.0, 1.0, 1.0, (600.0, 600.0)).with_search(out, S.design_db(out.best))
    assert lift.rule == 3 and lift.metrics()["liftoff_contact_search_tuned"] == 1 and "its gains tuned" in lift.message()
    assert "liftoff_contact_search_tuned" not in lift.with_search(cs, 1e3).metrics()


def test_controller_radius_and_its_condition(siso):
    """The LQGi controller's own poles besides its integrators against python-control's poles of
    the whole controller; the condition keeps a stable controller stable and an unstable one no
    worse (the zone-A tuning's use of it: the nmp fixture's tests below)."""
    from dataclasses import replace

    c = siso[1]
    L = c.lqgi
    poles = np.abs(ct.ss(L.controller).poles())
    r = S.controller_radius(L)
    assert r < 1.0 and r == pytest.approx(np.sort(poles)[-2], abs=1e-12)  # the other pole is the integrator at 1
    ok = S.keeps_controller_stable(L)
    a = L.A[0, 0]
    # K0 such that a - b K0 - L0 c = 1.01: an unstable controller pole (the loop itself may still close)
    bad = replace(L, K0=np.array([[(a - L.L0[0, 0] * L.C[0, 0] - 1.01) / L.B[0, 0]]]))
    assert S.controller_radius(bad) == pytest.approx(1.01, abs=1e-12) and not ok(bad) and ok(L)
    worse = replace(L, K0=np.array([[(a - L.L0[0, 0] * L.C[0, 0] - 1.02) / L.B[0, 0]]]))
    assert S.keeps_controller_stable(bad)(bad) and not S.keeps_controller_stable(bad)(worse)


def test_the_stage_tunes_the_design_that_lifts(monkeypatch):
    """The stage's wiring (ambdesign.stages.stabilise._liftoff), the numerics stubbed (tested
    above): rule 0 tunes the lift-off LQGi with the contact loop gain kept below 1 and re-decides
    the rule on the tuned controller; rules 1/2 tune the contact-constrained search's design
    (contact_to_gate), and a rule 2 left after it tunes the lift-off LQGi kept, without the
    contact condition; gain_tuning_steps 0 is handed on (the rule off)."""
    from ambdesign.recipe import LQGiSearch, StabiliseSpec
    from ambdesign.stages import stabilise as stage

    p = _plant()
    cm = td.contact_model(p, U_G)
    k1, _ = td.contact_loop_gain(_static(1.0), cm, DT)
    ctrl = lambda g: SimpleNamespace(lqgi=SimpleNamespace(controller=_static(g / k1)))  # noqa: E731
    calls = []

    def fake_tune(c, ds, bw, gate, steps, log=None, admissible=None):
        # None: no condition; else whether it admits a controller of kappa 0.9 and refuses one of 1.1
        calls.append(("tune", steps, None if admissible is None else
                      (admissible(SimpleNamespace(controller=_static(0.9 / k1))),
                       admissible(SimpleNamespace(controller=_static(1.1 / k1))))))
        return ctrl(0.6) if steps else c  # a tuned controller (kappa 0.6), or the rule off

    none = S.ContactSearch(None, None, None, 1.0, 0, 0, 0, 0.0)
    monkeypatch.setattr(stage, "tune_to_gate", fake_tune)
    monkeypatch.setattr(stage, "search_contact", lambda *a, **k: none)
    monkeypatch.setattr(stage, "contact_to_gate", lambda cs, *a, **k: calls.append(("contact",)) or cs)
    ctx = SimpleNamespace(recipe=SimpleNamespace(plant=p, stabilise=StabiliseSpec()), log=lambda s: None)
    inp = SimpleNamespace(u_standstill=U_G, dt=DT, initial=None, contact=None)  # no record on the bearings: rigid
    chosen = {"liftoff": ctrl(0.5), "lqgi": ctrl(2.0)}
    lift = stage._liftoff(ctx, inp, chosen, ds=None)
    assert calls == [("tune", S.ZONE_A_STEPS, (True, False))]  # with the contact condition (below 1)
    assert lift.rule == 0 and lift.kappa == pytest.approx(0.6)  # the tuned controller's figure
    calls.clear()
    chosen = {"liftoff": ctrl(1.5), "lqgi": ctrl(2.0)}  # rule 2: the search finds nothing below 1
    lift = stage._liftoff(ctx, inp, chosen, ds=None)
    assert calls == [("contact",), ("tune", S.ZONE_A_STEPS, None)]  # the kept one tuned without the condition
    assert lift.rule == 0 and lift.kappa == pytest.approx(0.6)  # its tuned gains happen to lift below 1
    calls.clear()
    off = StabiliseSpec(liftoff={"bandwidth_min_hz": 5.0, "search": LQGiSearch(seed=1, gain_tuning_steps=0)})
    ctx.recipe.stabilise = off
    chosen = {"liftoff": ctrl(1.5), "lqgi": ctrl(2.0)}
    assert stage._liftoff(ctx, inp, chosen, ds=None).rule == 2 and calls == [("contact",), ("tune", 0, None)]
    calls.clear()
    ctx.recipe.stabilise = StabiliseSpec()
    ctx.recipe.plant = SimpleNamespace(**{**vars(p), "touchdown": None})  # a file plant: no touchdown data
    chosen = {"liftoff": ctrl(1.5), "lqgi": ctrl(2.0)}
    lift = stage._liftoff(ctx, inp, chosen, ds=None)
    assert lift.rule == -1 and calls == [("tune", S.ZONE_A_STEPS, None)]  # tuned, no contact condition
    assert chosen["liftoff"].lqgi.controller.D[0, 0] == pytest.approx(0.6 / k1)  # the tuned design is the one kept


@pytest.fixture(scope="module")
def nmp():
    """A plant whose good loops want an unstable controller: an unstable pole at 30 Hz, a
    right-half-plane zero at 33 Hz just above it (strongly stabilisable, but only just) and a
    stable pole at 300 Hz, zero-order hold at DT.  From the LQGi of q_y 1, r_u 1e-2 (controller
    radius 0.967, design score 33.6 dB) the tuning alone takes the controller's own poles out of
    the unit circle: measured radius 1.0136 after 12 steps (30.6 dB)."""
    p, z, a = 2 * np.pi * 30, 2 * np.pi * 33, 2 * np.pi * 300
    Pd = ct.c2d(ct.ss(ct.tf([-1.0, z], [1.0, a - p, -a * p]) * (a / z)), DT, "zoh")
    A, B, C, D = (np.asarray(m) for m in (Pd.A, Pd.B, Pd.C, Pd.D))
    f_frd = np.geomspace(5, 0.499 / DT, 60)
    ds = S.DesignSet((A, B, C, D), DT, f_frd, freqresp((A, B, C, D), f_frd, DT), 0.0, 45.0)
    L = design_lqgi(A, B, C, DT, q_y=1.0, q_i=1e-3, r_u=1e-2, w_u=1.0, v_y=1.0, w_state=1e-6)
    fresh = lambda: S.score_lqgi(L, np.zeros(8), ds, 20.0, full=True)  # noqa: E731
    c = fresh()
    assert c.feasible and S.controller_radius(c.lqgi) < 1.0
    return ds, fresh, 20.0


def _own_poles_max(L):
    """The largest |pole| of the LQGi controller besides its integrator at z = 1 (python-control)."""
    poles = ct.ss(L.controller).poles()
    return float(np.abs(poles[np.abs(poles - 1.0) > 1e-9]).max())


def test_the_controller_condition_binds_in_tune_to_gate(nmp):
    """Without :func:`keeps_controller_stable` the tuning makes the controller unstable on this
    plant (the check that the condition is not vacuous); tune_to_gate keeps it inside the unit
    circle, by python-control's poles of K(z), and still improves on the start."""
    ds, fresh, bw = nmp
    c = fresh()
    free = S.tune(fresh(), ds, bw, 12)
    assert free.tuning.accepted >= 1 and _own_poles_max(free.lqgi) >= 1.0  # measured 1.0136
    held = S.tune_to_gate(fresh(), ds, bw, S.design_db(c) - 1.0, 12)
    assert held.rule == "gain_tuning" and held.tuning.accepted >= 1
    assert _own_poles_max(held.lqgi) < 1.0  # measured 0.99971
    assert S.design_db(free) < S.design_db(held) < S.design_db(c)
    # and with a further condition, both hold
    both = S.tune_to_gate(fresh(), ds, bw, S.design_db(c) - 1.0, 12, admissible=lambda L: True)
    assert _own_poles_max(both.lqgi) < 1.0


def test_the_controller_condition_binds_in_search(nmp, monkeypatch):
    """The weight search's tuning (:func:`search`, its best above target_db): the weight search is
    stood in for by the start above (every draw scores it; the box finds nothing feasible on this
    plant), the tuning is the real one: its result keeps the controller's own poles inside the unit
    circle where the free tuning (previous test) leaves them."""
    from ambdesign.recipe import LQGiSearch

    ds, fresh, bw = nmp
    monkeypatch.setattr(S, "evaluate", lambda lg, ds_, bw_, legacy=False, **k: fresh())
    spec = LQGiSearch(n_random=2, n_polish=0, gain_tuning_steps=12, seed=0, max_rounds=1)
    best, _ = S.search(ds, spec, bw, target_db=0.0)
    assert best.rule == "gain_tuning" and best.tuning.accepted >= 1
    assert _own_poles_max(best.lqgi) < 1.0
    assert S.design_db(best) < S.design_db(fresh())
