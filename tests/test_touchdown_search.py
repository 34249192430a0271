"""The lift-off LQGi under the touchdown contact constraint (issue 14, zoo-s0-005): the refined
contact loop gain against a brute-force frequency grid and a closed form (a controller with a
sharp resonance in the contact band, which the plain grid misses), the constrained weight search
against a brute-force rerun of its random draws and, with the constraint not binding, against the
plain weight search, and the rule that makes the constrained design lift (rule 3)."""

from types import SimpleNamespace

import control as ct
import numpy as np
import pytest
import scipy.signal as sig

from ambdesign.recipe import LQGiSearch
from ambdesign.stabilise import search as S
from ambdesign.stabilise import touchdown as td
from test_touchdown import U_G, _closed_form, _plant, _static  # the contact loop of test_touchdown.py

DT = 1e-4
SPEC = LQGiSearch(n_random=16, n_polish=1, polish_evals=20, seed=1)


def _resonant(f0, zeta, gain):
    """Per axis the discrete resonance gain * (1 - 2 r cos + r^2) / (z^2 - 2 r cos z + r^2) (unit DC
    gain times ``gain``): poles at f0 with damping ratio ``zeta``; (b, a) for scipy and the 4x4 system."""
    r = np.exp(-zeta * 2 * np.pi * f0 * DT)
    th = 2 * np.pi * f0 * DT * np.sqrt(1 - zeta**2)
    a = [1.0, -2 * r * np.cos(th), r**2]
    b = [gain * sum(a)]
    A, B, C, D = sig.tf2ss(b, a)
    K = ct.ss(np.kron(np.eye(4), A), np.kron(np.eye(4), B), np.kron(np.eye(4), C), np.kron(np.eye(4), D), DT)
    return (b, a), K


def test_refined_contact_gain_finds_a_sharp_resonance_against_brute_force():
    """A resonance of damping ratio 5e-4 between the 600 points of the band: the refined kappa
    equals the brute-force maximum (2 million points, scipy's freqz) to 1e-5, the plain grid's
    misses it by more than a factor 2 (the refinement matters: an optimiser could hide such a
    peak between the points)."""
    cm = td.contact_model(_plant(), U_G)
    lo, hi = cm.band_hz(DT)
    f_plain = np.linspace(lo, hi, td.N_FREQ)
    f0 = 0.5 * (f_plain[300] + f_plain[301])  # half-way between two of the plain grid's points
    (b, a), K = _resonant(f0, 5e-4, 2e-4)
    f = np.linspace(lo, hi, 2_000_001)
    _, h = sig.freqz(b, a, worN=f, fs=1 / DT)
    ref = _closed_form(cm, f, np.abs(h))
    k_ref = ref.max()
    k_refined, f_pk = td.contact_loop_gain(K, cm, DT, refine=True)
    k_plain, _ = td.contact_loop_gain(K, cm, DT)
    assert k_refined == pytest.approx(k_ref, rel=1e-5)
    assert f_pk == pytest.approx(f[ref.argmax()], abs=0.05)
    assert k_plain < 0.5 * k_ref
    # a well-damped controller: the refinement adds nothing (the rule's figure is unchanged)
    _, K2 = _resonant(f0, 0.3, 2e-4)
    assert td.contact_loop_gain(K2, cm, DT, refine=True) == td.contact_loop_gain(K2, cm, DT)


@pytest.fixture(scope="module")
def bench(stage_chain):
    """The small recipe's design set (identified model, sweep FRD) and its contact loop gain."""
    from ambdesign.artefacts import IdentifyArtefact, PlantArtefact, sweep_frd
    from ambdesign.recipe import load_recipe

    path, out = stage_chain("identify")
    ident = IdentifyArtefact.read(out / "identify.h5")
    m = ident.model
    ds = S.DesignSet((m.A, m.B, m.C, m.D), m.dt, *sweep_frd(ident.frd), 0.1, 45.0)
    u_g = np.asarray(PlantArtefact.read(out / "plant.h5").prbs["u"], float).mean(axis=0)
    cm = td.contact_model(load_recipe(path).plant, u_g)
    return ds, cm


def _kappa_brute(K, cm, dt):
    """kappa on a 20001-point grid of the band (independent of the rule's grid)."""
    return td.contact_loop_gain(K, cm, dt, n_freq=20001)[0]


def test_constrained_search_returns_the_best_admissible_design(bench):
    """The limit set between the random draws' contact gains, so that it binds: the design returned
    is admissible (brute-force kappa below the limit, feasible), its score is evaluate's for its
    weights, and it is no worse than the best admissible random draw (brute-force rerun of the
    draws from the same stream)."""
    ds, cm = bench
    kof = lambda K: td.contact_loop_gain(K, cm, ds.dt, refine=True)  # noqa: E731
    rng = np.random.default_rng(SPEC.seed)
    b = np.array([SPEC.log10_q_i, SPEC.log10_r_u, SPEC.log10_w_u, SPEC.log10_v_y, SPEC.log10_w_state,
                  SPEC.log10_rear_q_y, SPEC.log10_rear_r_u, SPEC.log10_q_dy], float)
    draws = [S.evaluate(rng.uniform(b[:, 0], b[:, 1]), ds, 5.0) for _ in range(SPEC.n_random)]
    feas = [(c.score, _kappa_brute(c.lqgi.controller, cm, ds.dt)) for c in draws if c.feasible]
    assert len(feas) >= 3
    ks = sorted(k for _, k in feas)
    kmax = 0.5 * (ks[len(ks) // 2 - 1] + ks[len(ks) // 2])  # between two draws' gains: it excludes some
    cs = S.search_contact(ds, SPEC, 5.0, kof, kappa_max=kmax)
    assert cs.best is not None and cs.best.feasible
    assert cs.kappa < kmax and _kappa_brute(cs.best.lqgi.controller, cm, ds.dt) < kmax * (1 + 1e-4)
    assert cs.kappa == pytest.approx(kof(cs.best.lqgi.controller)[0], rel=1e-12)
    assert cs.best.score == pytest.approx(S.evaluate(cs.best.lg, ds, 5.0).score, abs=1e-9)
    adm = [s for s, k in feas if k < kmax]
    assert cs.admissible_random == len(adm) and cs.feasible_random == len(feas)
    assert cs.best.score <= min(adm) + 1e-9
    assert cs.evals > SPEC.n_random  # the polish ran
    # nothing admissible: no design (a limit below every feasible design's gain)
    none = S.search_contact(ds, SPEC.model_copy(update={"polish_evals": 0}), 5.0, kof, kappa_max=1e-9)
    assert none.best is None and none.kappa is None and none.admissible_random == 0


def test_constrained_search_without_a_binding_limit_is_the_weight_search(bench):
    """kappa_max infinite: the penalty is zero, so the draws, the polishes and the design are the
    plain weight search's (its first round, no tuning, no initial controller)."""
    ds, cm = bench
    kof = lambda K: td.contact_loop_gain(K, cm, ds.dt, refine=True)  # noqa: E731
    plain, _ = S.search(ds, SPEC, 5.0)
    cs = S.search_contact(ds, SPEC, 5.0, kof, kappa_max=np.inf)
    np.testing.assert_array_equal(cs.best.lg, plain.lg)
    assert cs.best.score == plain.score


def _scaled(*kappas):
    """The test plant, and static controllers with these contact loop gains."""
    p = _plant()
    k1, _ = td.contact_loop_gain(_static(1.0), td.contact_model(p, U_G), DT)
    return p, [_static(k / k1) for k in kappas]


def _search_record(best, kappa, design_db):
    c = None if best is None else SimpleNamespace(frd={"peak_axis_db": design_db - 1.0},
                                                   model=[{"peak_axis_db": design_db}, {"peak_axis_db": 0.0}])
    return S.ContactSearch(c, kappa, None if kappa is None else 700.0, 1.0, 50, 3, 10, 0.1)


def test_rule_3_the_constrained_design_lifts_within_the_gate():
    p, (hard, mid, harder) = _scaled(1.5, 0.8, 2.0)
    c = td.choose_liftoff(p, U_G, hard, mid, DT)
    assert c.rule == 1
    # the constrained search's design within the gate: it lifts (rule 3), not the LQGi
    c3 = c.with_search(_search_record(object(), 0.9, 8.0), 9.5)
    assert (c3.rule, c3.use_lqgi, c3.kappa, c3.peak_hz) == (3, False, 0.9, 700.0)
    m = c3.metrics()
    assert m["liftoff_contact_rule"] == 3 and m["liftoff_contact_gain"] == 0.9
    assert m["liftoff_contact_gain_liftoff_lqgi"] == pytest.approx(1.5)  # the weight search's, recorded
    assert m["liftoff_contact_search_design_score_db"] == 8.0 and m["liftoff_contact_search_gain"] == 0.9
    assert "searched again with the contact loop gain as a constraint lifts (0.900" in c3.message()
    # above the gate: rule 1 stands (the LQGi lifts), the search recorded
    c1 = c.with_search(_search_record(object(), 0.9, 10.0), 9.5)
    assert (c1.rule, c1.use_lqgi) == (1, True)
    assert c1.metrics()["liftoff_contact_search_design_score_db"] == 10.0 and "above the gate 9.5 dB" in c1.message()
    # within the gate, but its exact contact loop gain (the final Schur-solver design's) at the limit 1.0,
    # where a polish step's modal kappa had read it below: rule 3 is not claimed, rule 1 stands
    assert c.with_search(_search_record(object(), 1.0, 8.0), 9.5).rule == 1
    # no admissible design, neither below 1: rule 2 stands
    c2 = td.choose_liftoff(p, U_G, hard, harder, DT).with_search(_search_record(None, None, 0.0), 9.5)
    assert (c2.rule, c2.use_lqgi, c2.kappa) == (2, False, pytest.approx(1.5))
    assert c2.metrics()["liftoff_contact_search_gain"] is None and "found no feasible design below 1" in c2.message()
    # rule 0 records no search (the bench's metrics unchanged)
    c0 = td.choose_liftoff(p, U_G, mid, hard, DT)
    assert c0.rule == 0 and not any(k.startswith("liftoff_contact_search") for k in c0.metrics())


def test_kappa_of_is_the_refined_contact_gain():
    p = _plant()
    cm = td.contact_model(p, U_G)
    c = td.choose_liftoff(p, U_G, _static(1e-3), _static(1e-3), DT)
    _, K = _resonant(700.0, 1e-3, 1e-4)
    assert c.kappa_of(K) == td.contact_loop_gain(K, cm, DT, refine=True)


def test_the_stage_lifts_with_the_constrained_design(monkeypatch):
    """The stage's wiring (ambdesign.stages.stabilise._liftoff): the weight search's lift-off LQGi
    would chatter, the constrained search's design (stubbed here: its numerics are tested above)
    replaces it in what is written; where rule 0 holds the search does not run."""
    from ambdesign.recipe import StabiliseSpec
    from ambdesign.stages import stabilise as stage

    p = _plant()
    cm = td.contact_model(p, U_G)
    k1, _ = td.contact_loop_gain(_static(1.0), cm, DT)
    design = SimpleNamespace(frd={"peak_axis_db": 7.0}, model=[{"peak_axis_db": 7.5}])
    calls = []

    def fake(ds, spec, bw, kappa_of, log=None, drawn=None):
        calls.append((spec.seed, bw, kappa_of(_static(0.5 / k1))[0], drawn))
        return S.ContactSearch(design, 0.7, 650.0, 1.0, 10, 2, 5, 0.0)

    monkeypatch.setattr(stage, "search_contact", fake)
    # the zone-A tuning's wiring is tests/test_stabilise_zone_a.py's (these stubs are within the gate)
    monkeypatch.setattr(stage, "tune_to_gate", lambda c, *a, **k: c)
    monkeypatch.setattr(stage, "contact_to_gate", lambda cs, *a, **k: cs)
    ctx = SimpleNamespace(recipe=SimpleNamespace(plant=p, stabilise=StabiliseSpec()), log=lambda s: None)
    inp = SimpleNamespace(u_standstill=U_G, dt=DT, initial=None, contact=None)  # no record on the bearings: rigid
    ctrl = lambda g: SimpleNamespace(lqgi=SimpleNamespace(controller=_static(g / k1)))  # noqa: E731
    chosen = {"liftoff": ctrl(1.5), "lqgi": ctrl(0.8)}
    drawn = ["the lift-off weight search's candidates"]  # handed on (issue 19: its draws are reused)
    lift = stage._liftoff(ctx, inp, chosen, ds=None, drawn=drawn)
    assert lift.rule == 3 and chosen["liftoff"] is design and lift.metrics()["liftoff_contact_gain"] == 0.7
    spec = StabiliseSpec()
    assert calls == [(spec.liftoff.search.seed, spec.liftoff.bandwidth_min_hz, pytest.approx(0.5), drawn)]
    chosen = {"liftoff": ctrl(0.5), "lqgi": ctrl(0.8)}
    keep = chosen["liftoff"]
    assert stage._liftoff(ctx, inp, chosen, ds=None).rule == 0 and chosen["liftoff"] is keep and len(calls) == 1
