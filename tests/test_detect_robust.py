"""The model-error part of the thresholds (ambdesign.detect.robust): the bank's closed-loop fault
cross-leak on an FRD against python-control's evaluation of the same interconnection and a
brute-force time simulation, the floor's arithmetic, and the thresholds it raises."""

from types import SimpleNamespace

import control as ct
import numpy as np
import pytest

from ambdesign.detect import bank as bk
from ambdesign.detect import report as rp
from ambdesign.detect import robust
from ambdesign.lti import freqresp

DT = 1e-3
M = 4


def _random_ss(rng, n, ny, nu, radius=0.8):
    A = rng.standard_normal((n, n))
    A *= radius / max(abs(np.linalg.eigvals(A)))
    return ct.ss(A, rng.standard_normal((n, nu)), rng.standard_normal((ny, n)), 0.1 * rng.standard_normal((ny, nu)), DT)


@pytest.fixture(scope="module")
def loop():
    """A stable 4 x 4 plant, a static gain K small enough for a stable loop, and a stand-in bank:
    residual generator i: [u, y] (8) -> r_i (2 outputs, so the leak is a vector norm)."""
    rng = np.random.default_rng(7)
    P0 = _random_ss(rng, 6, M, M)
    P = ct.ss(P0.A, P0.B, P0.C, np.zeros((M, M)), DT)  # strictly proper, as the spindle (no algebraic loop)
    K = ct.ss(np.zeros((0, 0)), np.zeros((0, M)), np.zeros((M, 0)), 0.05 * rng.standard_normal((M, M)), DT)
    gens = [_random_ss(rng, 3, 2, 2 * M, 0.6) for _ in range(M)]
    est = bk.parallel([_random_ss(rng, 2, 1, 2 * M, 0.5) for _ in range(M)])
    Pm = _random_ss(rng, 4, M, M)  # the "design model" of the stand-in bank
    bank = SimpleNamespace(A=Pm.A, B=Pm.B, C=Pm.C, dt=DT, filters=[None] * M, residual_generator=lambda i: gens[i],
                           estimates=lambda: est)
    return P, K, gens, bank


def _closed_loop_f_to_r(P, K, R):
    """python-control: f (plant input, u_p = u + f) -> r = R [u; y], u = -K y."""
    Pn = ct.ss(P.A, P.B, P.C, P.D, DT, inputs=[f"up{k}" for k in range(M)], outputs=[f"y{k}" for k in range(M)])
    Kn = ct.ss(K.A, K.B, -K.C, -K.D, DT, inputs=[f"y{k}" for k in range(M)], outputs=[f"u{k}" for k in range(M)])
    Rn = ct.ss(R.A, R.B, R.C, R.D, DT, inputs=[f"u{k}" for k in range(M)] + [f"y{k}" for k in range(M)],
               outputs=[f"r{k}" for k in range(R.noutputs)])
    sums = [ct.summing_junction([f"u{k}", f"f{k}"], f"up{k}", dt=DT) for k in range(M)]
    return ct.interconnect([Pn, Kn, Rn, *sums], inplist=[f"f{k}" for k in range(M)],
                           outlist=[f"r{k}" for k in range(R.noutputs)], dt=DT)


def test_fault_leak_matches_python_control_interconnection(loop):
    P, K, gens, bank = loop
    f = np.array([3.0, 11.0, 47.0, 160.0])
    L = robust.fault_leak(bank, freqresp(P, f, DT), freqresp(K, f, DT), f)
    for i, R in enumerate(gens):
        T = _closed_loop_f_to_r(P, K, R)
        for k, fk in enumerate(f):
            G = np.asarray(T(np.exp(2j * np.pi * fk * DT)))
            assert L[k, i] == pytest.approx(np.linalg.norm(G, axis=0), rel=1e-9)


def test_fault_leak_agrees_with_the_stage_closed_loop_maps(loop):
    P, K, _, bank = loop
    f = np.geomspace(1.0, 400.0, 12)
    L = robust.fault_leak(bank, freqresp(P, f, DT), freqresp(K, f, DT), f)
    maps = bk.closed_loop_maps(bank, P, K, f)
    for i, R in enumerate(maps.residual):
        assert L[:, i] == pytest.approx(np.linalg.norm(R, axis=1), rel=1e-10)


def test_fault_leak_is_the_steady_residual_amplitude_of_a_simulated_fault(loop):
    # brute force: a sine of 1 V on channel j, simulated through the closed loop; the steady
    # residual's peak 2-norm is at most ||T_i e_j|| and within a few per cent of it over a period
    P, K, gens, bank = loop
    f0, j, i = 25.0, 2, 0
    L = robust.fault_leak(bank, freqresp(P, [f0], DT), freqresp(K, [f0], DT), [f0])
    T = _closed_loop_f_to_r(P, K, gens[i])
    n = 4000
    t = np.arange(n) * DT
    u = np.zeros((M, n))
    u[j] = np.sin(2 * np.pi * f0 * t)
    r = ct.forced_response(T, T=t, U=u).outputs
    peak = np.linalg.norm(r[:, n // 2:], axis=0).max()
    assert peak <= L[0, i, j] * (1 + 1e-6)
    assert peak >= 0.7 * L[0, i, j]  # a 2-vector's norm over a period reaches at least 1/sqrt(2) of ||c||


def test_floor_is_fault_size_times_the_largest_summed_cross_leak(loop):
    P, K, _, bank = loop
    f = np.geomspace(1.0, 400.0, 30)
    Pf = freqresp(P, f, DT)
    fl = robust.model_error_floor(bank, K, f, Pf, (5.0, 100.0), 0.3)
    sel = (f >= 5.0) & (f <= 100.0)
    L = robust.fault_leak(bank, Pf[sel], freqresp(K, f[sel], DT), f[sel])
    for i in range(M):
        s = np.array([sum(L[k, i, jj] for jj in range(M) if jj != i) for k in range(sel.sum())])  # brute-force sum
        assert fl.leak_per_v[i] == pytest.approx(s.max(), rel=1e-12)
        assert fl.eps[i] == pytest.approx(0.3 * s.max(), rel=1e-12)
        assert fl.leak_hz[i] == f[sel][s.argmax()]
        assert fl.target_min_per_v[i] == pytest.approx(L[:, i, i].min(), rel=1e-12)
    assert fl.band_hz == (f[sel].min(), f[sel].max(), int(sel.sum()))
    with pytest.raises(ValueError, match="no sweep frequency"):
        robust.model_error_floor(bank, K, f, Pf, (500.0, 900.0), 0.3)


def test_floor_raises_only_the_thresholds_below_it():
    g = SimpleNamespace(rate_per_hour=lambda e: 1.0 / e)
    th = rp.Thresholds(np.array([1.0, 5.0]), np.ones(2), np.zeros(2), [1, 1], "false_alarm_rate", np.ones(2), [g, g],
                       np.array([1.0, 0.2]))
    fl = robust.ModelErrorFloor(np.array([3.0, 2.0]), np.array([10.0, 20.0 / 3]), np.array([10.0, 20.0]),
                                np.array([1e-3, 1e-3]), np.array([300.0, 100.0]), (10.0, 100.0, 39), 0.3)
    out = rp.with_model_error_floor(th, fl)
    assert out.eps.tolist() == [3.0, 5.0]
    assert out.rate_per_hour.tolist() == pytest.approx([1 / 3.0, 0.2])
    m = out.floor_metrics()
    assert m["threshold_set_by"] == "frd_leak,false_alarm_rate"
    assert m["threshold_healthy_part"] == [1.0, 5.0] and m["threshold_model_error_part"] == [3.0, 2.0]
    assert m["threshold_detectable_fault_v"] == pytest.approx([3.0 / 300.0, 5.0 / 100.0])
    assert rp.with_model_error_floor(th, None) is th
    assert th.floor_metrics()["threshold_floor"] == "none" and th.floor_metrics()["threshold_set_by"] == "false_alarm_rate,false_alarm_rate"


def test_recipe_defaults_and_a_band_without_sweep_frequencies_is_a_user_error():
    from ambdesign.errors import RecipeError
    from ambdesign.recipe import DecisionSpec
    from ambdesign.stages import detect as st

    d = DecisionSpec()
    assert d.threshold_rule == "false_alarm_rate" and d.threshold_floor == "frd_leak" and d.isolation_fault_v is None
    ctx = SimpleNamespace(recipe_path="r.yaml", recipe=SimpleNamespace(
        detect=SimpleNamespace(decision=d, band_hz=(1.0, 5.0)), experiment=SimpleNamespace(sweep=SimpleNamespace(amplitude_v=0.3))))
    inp = SimpleNamespace(K=None, frd=(np.array([10.0, 20.0]), np.zeros((2, 4, 4))), truths={})
    with pytest.raises(RecipeError, match=r"detect.band_hz \[1.0, 5.0\].*no sweep frequency \(10-20 Hz\)"):
        st._model_error_floor(ctx, None, inp, None)
    ctx.recipe.detect.decision = DecisionSpec(threshold_floor="none")
    assert st._model_error_floor(ctx, None, inp, "unchanged") == "unchanged"
