"""The gain searches' stability bit without eigenvectors (issue 19): ``afc_pole_reaches`` and its
IAFC / comparison-law forms give the answer of the dominant-pole comparison they replace, on both
of their paths (every pole well inside: eigenvalues only; else the participation factors), and
the searches that use them (mu_bar of the delay search, of each speed, of the GAFC) are bit for
bit the searches written with the dominant pole itself."""

import control as ct
import numpy as np
import pytest

from ambdesign.afc import analysis as an
from ambdesign.numerics import bisect_limit

DT = 1e-4


def loop(d: int, a: float = 0.3, n: int = 4) -> ct.StateSpace:
    """z^-d (1 - a) / (1 - a z^-1) I_n (as tests/test_afc_design_tasks.py)."""
    lag = ct.ss(ct.tf([1 - a, 0.0], [1.0, -a], DT))
    z = ct.ss(ct.tf([1.0], [1.0] + [0.0] * d, DT))
    return ct.append(*([lag * z] * n))


def _counting(monkeypatch):
    """Count the calls of the participation path (:func:`ambdesign.afc.analysis._dominant_of`: the
    modes' AFC participation, which the eigenvalues alone cannot replace)."""
    calls = {"full": 0}
    orig = an._dominant_of

    def wrapped(Acl, ng, lam=None):
        calls["full"] += 1
        return orig(Acl, ng, lam)

    monkeypatch.setattr(an, "_dominant_of", wrapped)
    return calls


@pytest.mark.parametrize("d, harm", [(2, [1]), (4, [1]), (4, [1, 2])])
def test_dominant_pole_reaches_is_the_comparison(monkeypatch, d, harm):
    GF = loop(d)
    calls = _counting(monkeypatch)
    mus = np.geomspace(0.01, 3.0, 60)
    for s in (10.0, 150.0, 400.0):
        got = [an.dominant_pole_reaches(GF, mu, s, d, DT, harm) for mu in mus]
        want = [bool(an.dominant_poles_by_speed(GF, mu, [s], d, DT, harm)[0] >= 1) for mu in mus]
        assert got == want
        assert any(want) and not all(want)  # the grid crosses the limit
    n_cmp = 3 * len(mus)
    # the comparisons themselves called the full path n_cmp times; the fast tests decided some without it
    assert n_cmp < calls["full"] < 2 * n_cmp


@pytest.mark.parametrize("law", ["gafc", "pseudo_gradient", "iafc"])
def test_law_pole_reaches_is_the_comparison(law):
    lag = ct.ss(ct.tf([0.7, 0.0], [1.0, -0.3], DT))
    G = ct.append(*([lag] * 4))
    F_L = an.error_weight([1.0, 2.0, 1.0, 0.5], 300.0, DT)
    for FL in (None, F_L):
        for s in (20.0, 250.0):
            for mu in np.geomspace(0.01, 5.0, 25):
                want = bool(an.law_poles_by_speed(G, law, mu, [s], DT, [1], F_L=FL, d=2.0)[0] >= 1)
                assert an.law_pole_reaches(G, law, mu, s, DT, [1], F_L=FL, d=2.0) == want


def test_afc_pole_reaches_a_loop_unstable_outside_the_afc_states():
    """A loop pole outside the circle that is not an AFC mode: the eigenvalue test cannot decide, the
    participation factors do (False: the dominant AFC pole is inside)."""
    # 0.5 / (z - 0.5) I_4 (about z^-1 at 50 Hz) beside a mode at 1.02 that neither input nor output sees
    A = np.diag([1.02, 0.5, 0.5, 0.5, 0.5])
    B = np.vstack([np.zeros((1, 4)), 0.5 * np.eye(4)])
    C = np.hstack([np.zeros((4, 1)), np.eye(4)])
    GF = ct.ss(A, B, C, np.zeros((4, 4)), DT)
    K = an.iafc_matrices(0.05, [2 * np.pi * 50 * DT], 1, 4)
    assert np.max(np.abs(np.linalg.eigvals(an.loop_matrix(an._abcd(GF), K)))) > 1.01
    assert an.dominant_afc_pole(GF, K) < 1
    assert an.afc_pole_reaches(GF, K) is False


def _gain_limit_reference(GF, speed_hz, harmonics, d, dt, mu_ref, rtol=1e-3):
    """gain_limits_at_speed as written before the bisection used the bit (f(mu) >= 1)."""
    from scipy.optimize import minimize_scalar

    grid = mu_ref * np.geomspace(0.05, 40.0, 40)
    f = lambda mu: float(an.dominant_poles_by_speed(GF, mu, [speed_hz], d, dt, harmonics)[0])  # noqa: E731
    p = []
    for mu in grid:
        p.append(f(mu))
        if p[-1] >= 1:
            break
    p = np.array(p)
    mb = bisect_limit(lambda mu: f(mu) >= 1, grid[len(p) - 2], grid[len(p) - 1], rtol) if p[-1] >= 1 and len(p) > 1 \
        else np.nan
    k = int(np.argmin(p))
    a, b = grid[max(k - 1, 0)], grid[min(k + 1, len(p) - 1)]
    res = minimize_scalar(f, bounds=(a, b), method="bounded", options=dict(xatol=rtol * grid[k]))
    return mb, float(res.x), float(res.fun)


def test_gain_limits_at_speed_unchanged():
    for d in (2, 4):
        for s in (10.0, 200.0, 400.0):
            got = an.gain_limits_at_speed(loop(d), s, [1], d, DT, 0.05)
            want = _gain_limit_reference(loop(d), s, [1], d, DT, 0.05)
            assert np.isfinite(got[0]) and got == want


def test_choose_gain_unchanged(monkeypatch):
    """The GAFC's gain search (choose_gain) with the bit against the same search with the poles."""
    lag = ct.ss(ct.tf([0.7, 0.0], [1.0, -0.3], DT))
    G = ct.append(*([lag] * 4))
    speeds = np.linspace(20.0, 400.0, 5)
    got = an.choose_gain(G, "gafc", speeds, [1], DT, gain_margin=2.0, mu_ref=0.5)
    monkeypatch.setattr(an, "law_pole_reaches", lambda G, law, mu, s, dt, harm, **kw: bool(
        an.law_poles_by_speed(G, law, mu, [s], dt, harm, **kw)[0] >= 1))
    want = an.choose_gain(G, "gafc", speeds, [1], DT, gain_margin=2.0, mu_ref=0.5)
    assert got.table == want.table and got.mu == want.mu and np.array_equal(got.p_by_speed, want.p_by_speed)
    assert got.table[0][3] < 0.5 * 12  # the grid bracketed a limit: the bisection ran
