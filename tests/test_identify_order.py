"""The identification order rule (ambdesign/identify/order.py): na from the validation fit and the
FRD error, the reduced order at a Hankel-singular-value gap; checked against a known ARX order,
a brute-force scan of every order, and the rule's own tables."""

import control as ct
import numpy as np
import pytest

from ambdesign.artefacts import IdentifyArtefact
from ambdesign.identify import order as rule
from ambdesign.identify.arx import fit_arx, realise
from ambdesign.identify.model import reduced
from ambdesign.identify.reduce import balanced_truncation_unstable
from ambdesign.lti import freqresp
from ambdesign.recipe import IdentifySpec

DT = 1e-4


def _arx_response(A, B, nk, f_hz):
    """A(z)^-1 B(z) z^-nk evaluated directly from the polynomial matrices (no realisation)."""
    out = []
    for f in f_hz:
        q = np.exp(-2j * np.pi * f * DT)  # z^-1
        Az = np.eye(4) + sum(Ai * q ** (i + 1) for i, Ai in enumerate(A))
        Bz = sum(Bj * q ** (nk + j) for j, Bj in enumerate(B))
        out.append(np.linalg.solve(Az, Bz))
    return np.array(out)


def _simulate(A, B, nk, u, e):
    y = np.zeros_like(u)
    for t in range(len(u)):
        acc = e[t].copy()
        for i, Ai in enumerate(A, 1):
            if t >= i:
                acc -= Ai @ y[t - i]
        for j, Bj in enumerate(B):
            if t >= nk + j:
                acc += Bj @ u[t - nk - j]
        y[t] = acc
    return y


@pytest.fixture(scope="module")
def arx3_data():
    """A stable 4x4 ARX(3, 3, 2) with resonant poles, driven open loop (a zero controller), a
    small equation noise; identification and validation records and the exact FRD."""
    rng = np.random.default_rng(7)
    # diagonal third-order dynamics per channel (poles 0.97 e^{+-j 0.3}, 0.5), weak coupling
    a = np.poly([0.97 * np.exp(0.3j), 0.97 * np.exp(-0.3j), 0.5]).real  # [1, a1, a2, a3]
    A = [a[i + 1] * np.eye(4) + 0.01 * rng.standard_normal((4, 4)) * (i == 0) for i in range(3)]
    B = [rng.standard_normal((4, 4)) * 0.1 for _ in range(3)]
    u = rng.standard_normal((6000, 4))
    uv = rng.standard_normal((3000, 4))
    y = _simulate(A, B, 2, u, 1e-3 * rng.standard_normal((6000, 4)))
    yv = _simulate(A, B, 2, uv, 1e-3 * rng.standard_normal((3000, 4)))
    f = np.geomspace(10, 4000, 60)
    K = ct.ss(np.zeros((1, 1)), np.zeros((1, 4)), np.zeros((4, 1)), np.zeros((4, 4)), DT)
    d = rule.Data(K, uv, yv, f, _arx_response(A, B, 2, f), (10.0, 4000.0), DT)
    return u, y, d


def test_na_rule_finds_the_true_order(arx3_data):
    u, y, d = arx3_data
    sel = rule.select_orders(u, y, 2, [1, 2, 3, 4, 6], "auto", None, d, 5.0, 0.5, 1.1)
    assert (sel.na, sel.nb) == (3, 3)
    tab = sel.na_table()
    assert tab[:, 0].tolist() == [1, 2, 3, 4, 6]
    # below the true order the fit is far off; at and above it within a fraction of a percent
    assert tab[1, 3] < 90 and tab[2, 3] > 99 and abs(tab[4, 3] - tab[2, 3]) < 1
    assert tab[:, 6].tolist() == [0, 0, 1, 1, 1]  # the smallest admissible row is the chosen one
    # the chosen model is exactly fit_arx's (no refit, no change)
    ref = fit_arx(u, y, 3, 3, 2)
    np.testing.assert_array_equal(np.array(sel.arx.A), np.array(ref.A))
    assert sel.order is None and sel.rule == rule.RULE


def test_explicit_values_bypass_the_rule(arx3_data):
    u, y, d = arx3_data
    sel = rule.select_orders(u, y, 2, [4], 4, 10, d, 5.0, 0.5, 1.1)
    assert (sel.na, sel.nb, sel.order, sel.rule) == (4, 4, 10, "recipe")
    assert sel.na_choice is None and sel.order_choice is None and sel.na_table().shape == (0, len(rule.SCORE_COLUMNS))


def test_choose_na_against_hand_computed_cases():
    def s(na, fit, frd, low=np.inf):
        return rule.Score(na, na, 4 * na, np.full(4, fit), frd, low)

    # best fit 99 (na 30); 20 within 5 points; 10 not; FRD of 20 within 0.5 dB of the best among by-fit
    c = rule.choose_na([s(10, 90, 0.2), s(20, 95, 0.3), s(30, 99, 0.1)], 10.0, 5.0, 0.5)
    assert c.index == 1 and c.bounds.fit_min == 94 and c.bounds.frd_max == pytest.approx(0.6)
    # the FRD bound bites: na 20 fits but is 1 dB worse than na 30
    assert rule.choose_na([s(20, 95, 1.2), s(30, 99, 0.1)], 10.0, 5.0, 0.5).index == 1
    # an unstable pole below the band (drift) disqualifies; best fit then comes from the rest
    c = rule.choose_na([s(20, 93, 0.1, 80.0), s(30, 99, 0.1, 0.04)], 10.0, 5.0, 0.5)
    assert c.index == 0 and c.bounds.fit_min == 88 and c.pole_filter_applied
    assert not c.admissible[1]
    # every candidate drifts: all kept (a plant may have a slow unstable pole)
    c = rule.choose_na([s(20, 93, 0.1, 1.0), s(30, 99, 0.1, 0.04)], 10.0, 5.0, 0.5)
    assert c.index == 1 and not c.pole_filter_applied
    # a diverging candidate (fit -inf) is never the best
    assert rule.choose_na([s(5, -np.inf, 9.0), s(10, 97, 0.2)], 10.0, 5.0, 0.5).index == 1


def test_error_ratios_against_hand_computed_cases():
    """fit_error_ratio bounds the validation error 100 - fit by a multiple of the best's, and
    frd_error_ratio the median FRD error by a multiple of the best's (issue 14: on the bench the
    point tolerance alone admitted na 10 at 94.7 % against 99.4 %, nine times the error)."""
    def s(na, fit, frd):
        return rule.Score(na, na, 4 * na, np.full(4, fit), frd, np.inf)

    bench = [s(10, 94.7, 0.127), s(15, 99.37, 0.0245), s(20, 99.40, 0.0255)]
    assert rule.choose_na(bench, 10.0, 5.0, 0.5).index == 0  # the point tolerance alone: na 10
    c = rule.choose_na(bench, 10.0, 5.0, 0.5, fit_ratio=2.0)
    assert c.index == 1 and c.bounds.fit_min == pytest.approx(100 - 2 * 0.6)  # 98.8 %: na 15
    # the point tolerance still bounds when it is the tighter one (a poor best: 80 % -> 60 % allowed)
    assert rule.fit_bound(80.0, 5.0, 2.0) == 75.0 and rule.fit_bound(99.0, 5.0, 2.0) == pytest.approx(98.0)
    assert rule.fit_bound(99.0, 5.0, None) == 94.0
    # the FRD ratio: 0.42 dB is within 0.5 dB of the best 0.14 dB but three times it
    zoo = [s(10, 96.35, 0.42), s(15, 96.76, 0.186), s(20, 96.80, 0.144)]
    assert rule.choose_na(zoo, 10.0, 5.0, 0.5, fit_ratio=2.0).index == 0
    c = rule.choose_na(zoo, 10.0, 5.0, 0.5, fit_ratio=2.0, frd_ratio=2.0)
    assert c.index == 1 and c.bounds.frd_max == pytest.approx(0.288)
    assert rule.frd_bound(1.0, 0.5, 2.0) == 1.5 and rule.frd_bound(0.1, 0.5, None) == pytest.approx(0.6)


def test_hsv_cuts_brute_force():
    rng = np.random.default_rng(2)
    for _ in range(20):
        h = np.sort(rng.uniform(0.01, 10, 15))[::-1]
        cuts = rule.hsv_cuts(h, 1.2)
        brute = [k for k in range(1, 15) if h[k - 1] >= 1.2 * h[k]]
        assert cuts == brute
    assert rule.hsv_cuts(np.array([5.0, 5.0, 1.0, 0.999]), 1.1) == [2]  # never inside a pair


def test_order_rule_is_the_smallest_passing_cut_by_brute_force():
    """Two strong and four weak stable modes, driven open loop (a zero controller): the rule's
    order equals the smallest HSV-gap order that a brute-force scan of every order finds within
    the bounds, and it truncates the weak modes."""
    rng = np.random.default_rng(11)
    blocks, gains = [], []
    for r, w, g in [(0.99, 0.02, 1.0), (0.98, 0.05, 1.0), (0.9, 0.3, 0.02), (0.85, 0.5, 0.02), (0.8, 0.8, 0.01),
                    (0.7, 1.1, 0.01)]:
        blocks.append(r * np.array([[np.cos(w), -np.sin(w)], [np.sin(w), np.cos(w)]]))
        gains += [g, g]
    n = 2 * len(blocks)
    A = np.zeros((n, n))
    for i, b in enumerate(blocks):
        A[2 * i:2 * i + 2, 2 * i:2 * i + 2] = b
    gains = np.array(gains)
    B = rng.standard_normal((n, 4)) * gains[:, None]
    C = rng.standard_normal((4, n)) * gains[None, :]
    full = (A, B, C, np.zeros((4, 4)))
    f = np.geomspace(10, 4000, 80)
    K = ct.ss(np.zeros((1, 1)), np.zeros((1, 4)), np.zeros((4, 1)), np.zeros((4, 4)), DT)
    uv = rng.standard_normal((3000, 4))
    yv = ct.forced_response(ct.ss(*full, DT), np.arange(3000) * DT, uv.T).outputs.T
    d = rule.Data(K, uv, yv, f, freqresp(full, f, DT), (10.0, 4000.0), DT)
    assert rule.score(full, 0, 0, d).fit_worst > 99.99  # the full model reproduces its own record
    bounds = rule.Bounds(fit_min=97.0, frd_max=0.5)
    oc = rule.choose_order(full, 0, 0, d, bounds, 1.1)
    assert oc.n_unstable == 0 and len(oc.hsv) == n
    passing = [r for r in range(1, n) if bounds.admits(rule.score(balanced_truncation_unstable(*full, r)[:4], 0, 0, d))]
    expect = min([r for r in passing if r in oc.cuts], default=n)
    assert oc.order == expect and oc.order < n
    assert oc.scores[-1].n_states == oc.order and oc.admissible[-1] and not any(oc.admissible[:-1])
    assert reduced(full, oc.order)[0][0].shape == (oc.order, oc.order)


def test_recipe_keys_auto_and_explicit():
    s = IdentifySpec()  # 'auto' is the default since s37 (issue 14)
    assert (s.na, s.nb, s.order) == ("auto", "auto", "auto")
    assert s.na_tried == [5, 10, 15, 20, 25, 30] and s.largest_na_nb == (30, 30)
    s = IdentifySpec(na=20, nb=20, order=18)  # the former defaults stay selectable
    assert s.na_tried == [20] and s.largest_na_nb == (20, 20)
    s = IdentifySpec(na=12, nb=8, order=18)
    assert s.na_tried == [12] and s.largest_na_nb == (12, 8)
    with pytest.raises(Exception, match="na"):
        IdentifySpec(na="often")
    with pytest.raises(Exception, match="na_candidates"):
        IdentifySpec(na_candidates=[])


def _identify(stage_chain, tmp_path, identify: dict):
    import shutil

    from conftest import SMALL, write_recipe
    from typer.testing import CliRunner

    from ambdesign.cli import app

    shutil.copy(stage_chain("plant")[1] / "plant.h5", tmp_path / "plant.h5")
    rp = write_recipe(tmp_path / "r.yaml", dict(SMALL, identify=identify))
    # figures off: these tests read the artefact (the switch is not a design input, tests/test_figures_switch.py)
    r = CliRunner().invoke(app, ["--quiet", "identify", str(rp), "--out", str(tmp_path), "--force", "--figures", "off"])
    assert r.exit_code == 0, r.output
    return IdentifyArtefact.read(tmp_path / "identify.h5")


def test_identify_artefact_states_the_rule(stage_chain, tmp_path):
    """'auto' on the small recipe's records: the artefact names the rule, the values it chose,
    the bounds, and tables in which the chosen row is the smallest admissible one."""
    art = _identify(stage_chain, tmp_path, {"na": "auto", "nb": "auto", "order": "auto"})
    m = art.metrics
    assert m["order_rule"] == rule.RULE and m["na_source"] == "auto" and m["order_source"] == "auto"
    tab = np.asarray(art.reduction["na_scores"])
    adm = tab[tab[:, 6] == 1]
    assert adm[:, 0].min() == m["na_chosen"] and m["nb_chosen"] == m["na_chosen"]
    assert adm[:, 3].min() >= m["order_fit_min_percent"]
    # the worst-frequency bound is frd_error_ratio x the best fit-admissible candidate's, and holds
    pool = (tab[:, 5] < 0) | (tab[:, 5] >= 10.0)  # the pole filter (no unstable pole, or none below frd_band_hz[0])
    if not pool.any() or m["order_pole_filter_applied"] == 0:
        pool = np.ones(len(tab), bool)
    assert m["order_frd_worst_max_relative"] == pytest.approx(
        2.0 * tab[pool & (tab[:, 3] >= m["order_fit_min_percent"]), 7].min(), rel=1e-12)
    assert (adm[:, 7] <= m["order_frd_worst_max_relative"]).all()
    # step 3 (sweep_checked_modes): the design model is the chosen cut less the unchecked modes it dropped
    assert m["order_mode_rule"] == rule.MODE_RULE and m["order_unchecked_zeta_max"] == rule.UNCHECKED_ZETA_MAX
    assert m["order_checked_top_hz"] == pytest.approx(np.max(np.asarray(art.frd["freq_hz"])))
    assert m["n_states"] == m["order_chosen"] - m["order_states_dropped"]
    assert all(f > m["order_checked_top_hz"] for f in m["order_modes_dropped_hz"] + m["unchecked_modes_hz"])
    otab = np.asarray(art.reduction["order_scores"])
    if m["order_chosen"] < m["arx_states"]:
        assert otab[-1, 2] + otab[-1, 8] == m["order_chosen"] and otab[-1, 6] == 1 and (otab[:-1, 6] == 0).all()
        assert otab[-1, 8] == m["order_states_dropped"]
        assert m["order_chosen"] in m["order_hsv_cuts"]
    A = art.model.to_control().A
    assert A.shape[0] == m["n_states"]
    left = rule.unchecked_modes(A, DT, m["order_checked_top_hz"])
    assert left.sum() == len(m["unchecked_modes_hz"])  # one entry per eigenvalue: only those stated as unchecked stay


def test_explicit_recipe_values_keep_todays_model(stage_chain):
    """The default (explicit 20, 20, 18) is labelled 'recipe' and gives ARX(20, 20, 2) -> 18."""
    m = IdentifyArtefact.read(stage_chain("identify")[1] / "identify.h5").metrics
    assert m["order_rule"] == "recipe" and "na_source" not in m and "order_fit_min_percent" not in m
    assert (m["na_chosen"], m["nb_chosen"], m["order_chosen"], m["n_states"]) == (20, 20, 18, 18)


def test_nested_fits_equal_fit_arx_on_the_same_rows(arx3_data):
    """Each candidate of the one-factor fit equals fit_arx on the same equations (fit_arx on the
    record with the first a_max - a samples' equations dropped, i.e. the same t0); the record is
    well conditioned, so the factor is the Gram matrix's Cholesky factor."""
    u, y, _ = arx3_data
    nested = rule.nested_fits(u, y, 2, [1, 3, 5])
    Z = np.hstack([u[:500], y[:500]])
    assert rule._triangular_factor(Z, 4)[1] == "gram"
    t0 = max(5, 2 + 5 - 1)
    for a in (1, 3, 5):
        drop = t0 - max(a, 2 + a - 1)  # fit_arx's own t0 for ARX(a, a, 2) is max(a, a + 1)
        ref = fit_arx(u[drop:], y[drop:], a, a, 2)
        for x, r in zip(nested[a].A + nested[a].B, ref.A + ref.B):
            np.testing.assert_allclose(x, r, rtol=1e-8, atol=1e-10)


@pytest.mark.slow  # a stage run on the small chain (10-20 s): `make test-slow` and CI
def test_stage_records_the_record_rule(stage_chain, tmp_path):
    """identify.detrend on the small chain's records: 'linear' records the operating point it
    removed (the mean of the PRBS command and output, what the LS line's mean is) and fits a
    different model from 'none', which records no offset."""
    from ambdesign.artefacts import PlantArtefact

    pl = PlantArtefact.read(stage_chain("plant")[1] / "plant.h5")
    for sub in ("lin", "none"):
        (tmp_path / sub).mkdir()
    fixed = {"na": 20, "nb": 20, "order": 18}  # the same orders both ways (the defaults are the rules since s37)
    lin = _identify(stage_chain, tmp_path / "lin", dict(fixed, detrend="linear"))
    m = lin.metrics
    assert m["record_detrend"] == "linear"
    np.testing.assert_allclose(m["record_offset_u_v"], pl.prbs["u"].mean(axis=0), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(m["record_offset_y_um"], pl.prbs["y"].mean(axis=0), rtol=1e-9, atol=1e-12)
    assert abs(np.mean(m["record_offset_u_v"])) > 0.1  # the command holding the rotor against gravity
    none = _identify(stage_chain, tmp_path / "none", dict(fixed, detrend="none"))
    assert none.metrics["record_detrend"] == "none" and "record_offset_u_v" not in none.metrics
    assert not np.allclose(lin.model.A, none.model.A)


def _score(na, fit, med, worst):
    return rule.Score(na, na, 4 * na, np.full(4, fit), med, np.inf, worst)


def test_worst_frequency_bound_refuses_what_the_median_admits():
    """Two candidates alike in fit and median FRD error; the smaller is five times further from
    the sweep at its worst frequency (a dropped mode): the worst-frequency bound (frd_error_ratio
    x the best's) refuses it, and without a ratio (the rule before the bound) it is chosen."""
    scores = [_score(10, 99.0, 0.030, 0.50), _score(20, 99.2, 0.025, 0.10)]
    c = rule.choose_na(scores, 10.0, 5.0, 0.5, fit_ratio=2.0, frd_ratio=2.0)
    assert c.bounds.worst_max == pytest.approx(0.2) and c.admissible == [False, True] and c.index == 1
    c0 = rule.choose_na(scores, 10.0, 5.0, 0.5, fit_ratio=2.0, frd_ratio=None)
    assert c0.bounds.worst_max is None and c0.index == 0
    # at exactly the bound the candidate is admitted (<=), just above it is not
    assert rule.Bounds(0.0, 1.0, 0.2).admits(_score(5, 99.0, 0.03, 0.2))
    assert not rule.Bounds(0.0, 1.0, 0.2).admits(_score(5, 99.0, 0.03, 0.2 + 1e-12))


def test_frd_relative_error_against_python_control():
    """frd_relative_error equals ||P_model - P||_F / ||P||_F computed from python-control's
    frequency response of the same discrete system, and frd_errors' dB figures equal
    frd_error_db's bit for bit."""
    from ambdesign.identify import validate as val

    rng = np.random.default_rng(3)
    sys_ = ct.drss(8, 4, 4)
    sys_ = ct.ss(sys_.A * 0.95, sys_.B, sys_.C, sys_.D, DT)
    m = (sys_.A, sys_.B, sys_.C, sys_.D)
    f = np.geomspace(10, 3000, 40)
    P = freqresp(m, f, DT) * (1 + 0.05 * rng.standard_normal((40, 4, 4)))
    band = (20.0, 2500.0)
    rel = val.frd_relative_error(m, f, P, DT, band)
    s = (f >= band[0]) & (f <= band[1])
    H = np.moveaxis(ct.frequency_response(sys_, 2 * np.pi * f[s]).complex, -1, 0)  # (F, 4, 4)
    ref = np.linalg.norm(H - P[s], axis=(1, 2)) / np.linalg.norm(P[s], axis=(1, 2))
    np.testing.assert_allclose(rel, ref, rtol=1e-9)
    med, mx, e, _ = val.frd_errors(m, f, P, DT, band)
    med0, mx0, e0 = val.frd_error_db(m, f, P, DT, band)
    assert (med, mx) == (med0, mx0) and np.array_equal(e, e0)


def test_order_step_keeps_a_weak_mode_the_median_does_not_see():
    """A strong 100 Hz mode and a weak, lightly damped 2 kHz mode: the Hankel cut that drops the
    weak mode is within 0.1 dB of the sweep at the median (the mode spans a few of the 60
    log-spaced points) but wrong by about its resonant peak at 2 kHz; with the worst-frequency
    bound the cut is refused and the order keeps the mode."""
    def mode(f0, zeta, g):
        w = 2 * np.pi * f0
        return ct.ss([[0, 1], [-w * w, -2 * zeta * w]], [[0], [g * w * w]], [[1, 0]], [[0]])

    siso = ct.c2d(ct.parallel(mode(100.0, 0.3, 1.0), mode(2000.0, 0.003, 0.002)), DT, "zoh")
    diag = ct.append(siso, siso, siso, siso)
    M = np.eye(4) + 0.3 * np.random.default_rng(2).standard_normal((4, 4))  # every element nonzero
    full_sys = ct.ss(diag.A, diag.B @ M, diag.C, diag.D @ M, DT)
    full = (full_sys.A, full_sys.B, full_sys.C, full_sys.D)
    f = np.geomspace(10, 4000, 60)
    P = freqresp(full, f, DT)
    K = ct.ss(np.zeros((1, 1)), np.zeros((1, 4)), np.zeros((4, 1)), np.zeros((4, 4)), DT)
    rng = np.random.default_rng(1)
    exc = rng.standard_normal((2000, 4))
    yv = ct.forced_response(full_sys, U=exc.T).outputs.T
    d = rule.Data(K, exc, yv, f, P, (10.0, 4000.0), DT)
    loose = rule.Bounds(-np.inf, 0.1, None)
    oc = rule.choose_order(full, 2, 2, d, loose, 1.1)
    assert oc.order == 8  # the median admits the cut that keeps only the 100 Hz modes
    assert oc.scores[-1].frd_median_db < 0.1 and oc.scores[-1].frd_worst_rel > 1.0
    strict = rule.Bounds(-np.inf, 0.1, 0.1)
    oc2 = rule.choose_order(full, 2, 2, d, strict, 1.1)
    # every cut below the full 16 states misses part of the 2 kHz mode (worst 1.9-58): none admitted
    assert not any(oc2.admissible) and min(s.frd_worst_rel for s in oc2.scores) > 1.0 and oc2.order == 16


def test_triangular_factor_gram_equals_qr_and_falls_back_when_ill_conditioned():
    """The Gram-Cholesky factor solves the least squares as the QR does (to 1e-10 on a
    condition number of 1e2), and a regressor conditioned beyond GRAM_COND_MAX (two columns
    equal to 1e-7) or rank-deficient is factored by the QR."""
    from scipy.linalg import solve_triangular

    rng = np.random.default_rng(5)
    X = rng.standard_normal((4000, 12)) @ np.diag(np.geomspace(1, 1e-2, 12))
    Z = np.hstack([X, X @ rng.standard_normal((12, 2)) + 0.1 * rng.standard_normal((4000, 2))])
    R, how = rule._triangular_factor(Z, 12)
    assert how == "gram"
    th = solve_triangular(R[:12, :12], R[:12, 12:])
    ref = np.linalg.lstsq(X, Z[:, 12:], rcond=None)[0]
    np.testing.assert_allclose(th, ref, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(np.abs(R), np.abs(np.linalg.qr(Z, mode="r")), rtol=1e-8, atol=1e-10)
    bad = Z.copy()
    bad[:, 1] = bad[:, 0] + 1e-7 * rng.standard_normal(4000)
    assert rule._triangular_factor(bad, 12)[1] == "qr"
    dead = Z.copy()
    dead[:, 3] = dead[:, 2]
    assert rule._triangular_factor(dead, 12)[1] == "qr"
