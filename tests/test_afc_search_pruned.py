"""The delay search with its rows' eigenvalues kept (issue 19): ``_search_delay`` completes only the
grid rows that can be the choice, and gives what ``_search_delay_reference`` (every row's dominant
pole at every speed, the code before) gives, bit for bit, with and without the at-speed guard, for
the single and the double tone; and it needs fewer participation solves."""

import control as ct
import numpy as np
import pytest

from ambdesign.afc import analysis as an

DT = 1e-4


def loop(d: int, a: float = 0.3, n: int = 4, seed: int = 0) -> ct.StateSpace:
    """z^-d (1 - a) / (1 - a z^-1) I_n mixed by a fixed random matrix (coupled channels), beside a
    lightly damped pair at 0.9995 e^{+-0.3j} weakly coupled to it (a loop mode larger than the AFC's)."""
    lag = ct.ss(ct.tf([1 - a, 0.0], [1.0, -a], DT))
    z = ct.ss(ct.tf([1.0], [1.0] + [0.0] * d, DT))
    L = ct.append(*([lag * z] * n))
    rng = np.random.default_rng(seed)
    M = np.eye(n) + 0.2 * rng.standard_normal((n, n))
    from scipy.linalg import block_diag

    r, th = 0.9995, 0.3
    A = block_diag(L.A, r * np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]]))
    B = np.vstack([L.B, 1e-2 * rng.standard_normal((2, n))])
    C = np.hstack([M @ L.C, 1e-2 * rng.standard_normal((n, 2))])
    return ct.ss(A, B, C, M @ L.D, DT)


def _same(a, b):
    assert a[0] == b[0] and a[1] == b[1] and a[3] == b[3]
    if a[2] is None or b[2] is None:
        assert a[2] is None and b[2] is None
        return
    assert a[2][0] == b[2][0] and a[2][1] == b[2][1] and np.array_equal(a[2][2], b[2][2])


@pytest.mark.parametrize("d, harm", [(1, [1]), (3, [1]), (5, [1]), (3, [1, 2])])
@pytest.mark.parametrize("margin", [1.5, 2.0, 4.0])
def test_the_reference_search_bit_for_bit(d, harm, margin):
    speeds = np.linspace(10.0, 600.0, 7)
    rel = np.geomspace(0.1, 12.0, 24)
    GF = loop(d)
    got = an._search_delay(GF, d, speeds, harm, DT, margin, rel)
    want = an._search_delay_reference(GF, d, speeds, harm, DT, margin, rel)
    _same(got, want)
    assert got[1] and got[2] is not None  # bracketed, a choice: the case this test is about


def test_with_the_guard_bit_for_bit():
    """The guard (the whole loop with another model at one speed) marks gains unstable below the AFC's limit."""
    speeds, rel = np.linspace(10.0, 600.0, 5), np.geomspace(0.1, 12.0, 24)
    GF, other = loop(3), loop(3, a=0.6, seed=3)
    guard = an.loop_unstable_at_speed({3: other}, 300.0, DT)[3]
    free = an._search_delay(GF, 3, speeds, [1], DT, 2.0, rel)
    got = an._search_delay(GF, 3, speeds, [1], DT, 2.0, rel, guard)
    want = an._search_delay_reference(GF, 3, speeds, [1], DT, 2.0, rel, guard)
    _same(got, want)
    assert got[0] < free[0]  # the guard moved mu_bar: the case this test is about


def test_no_bracket_bit_for_bit():
    """A grid that ends below the limit: every row admissible, mu_bar the grid's end."""
    speeds, rel = np.linspace(10.0, 600.0, 5), np.geomspace(0.01, 0.2, 6)
    got = an._search_delay(loop(2), 2, speeds, [1], DT, 2.0, rel)
    _same(got, an._search_delay_reference(loop(2), 2, speeds, [1], DT, 2.0, rel))
    assert not got[1]


def test_fewer_participation_solves(monkeypatch):
    calls = {"n": 0}
    orig = an._dominant_of

    def counted(Acl, ng, lam=None):
        calls["n"] += 1
        return orig(Acl, ng, lam)

    monkeypatch.setattr(an, "_dominant_of", counted)
    speeds, rel = np.linspace(10.0, 600.0, 7), np.geomspace(0.1, 12.0, 24)
    an._search_delay_reference(loop(3), 3, speeds, [1], DT, 2.0, rel)
    old, calls["n"] = calls["n"], 0
    an._search_delay(loop(3), 3, speeds, [1], DT, 2.0, rel)
    assert calls["n"] < 0.6 * old


def test_choose_delay_and_gain_either_way(monkeypatch):
    GF = {2: loop(2), 4: loop(4)}
    speeds = np.linspace(20.0, 500.0, 4)
    a = an.choose_delay_and_gain(GF, speeds, [1], DT, gain_margin=2.0)
    monkeypatch.setattr(an, "SEARCH_PRUNED", False)
    b = an.choose_delay_and_gain(GF, speeds, [1], DT, gain_margin=2.0)
    assert (a.d, a.mu, a.p_worst) == (b.d, b.mu, b.p_worst) and a.table == b.table
    assert np.array_equal(a.p_by_speed, b.p_by_speed)
    assert all(np.array_equal(a.p_by_delay[d], b.p_by_delay[d]) for d in b.p_by_delay)


@pytest.mark.parametrize("law", ["gafc", "pseudo_gradient"])
@pytest.mark.parametrize("weighted", [False, True])
def test_choose_gain_the_reference_bit_for_bit(law, weighted):
    """The comparison laws' gain search (choose_gain) against choose_gain_reference, with and without
    Remark 4's weighting."""
    G = loop(2)
    F_L = an.error_weight([1.0, 2.0, 1.0, 0.5], 300.0, DT) if weighted else None
    speeds = np.linspace(20.0, 500.0, 5)
    for margin in (1.5, 3.0):
        a = an.choose_gain(G, law, speeds, [1], DT, gain_margin=margin, mu_ref=0.5, F_L=F_L)
        b = an.choose_gain_reference(G, law, speeds, [1], DT, gain_margin=margin, mu_ref=0.5, F_L=F_L)
        assert (a.mu, a.p_worst, a.table) == (b.mu, b.p_worst, b.table)
        assert np.array_equal(a.p_by_speed, b.p_by_speed)
        assert b.table[0][3] < 12.0 * 0.5  # the grid found the limit: the case this test is about


def test_choose_gain_no_stable_gain_either_way():
    """Where no gain of the grid keeps the margin, both raise the same error."""
    G = loop(2)
    speeds = np.linspace(20.0, 500.0, 3)
    msgs = []
    for f in (an.choose_gain, an.choose_gain_reference):
        with pytest.raises(ValueError) as e:
            f(G, "gafc", speeds, [1], DT, gain_margin=2.0, mu_ref=50.0, mu_grid_rel=[10.0, 20.0])
        msgs.append(str(e.value))
    assert msgs[0] == msgs[1]
