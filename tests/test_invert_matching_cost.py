"""The cheaper gamma search of the H-infinity right inverse (issue 19): the bracket at the
Nevanlinna-Pick bound (:func:`ambdesign.invert.matching._bracket_at_bound`) against the legacy
bisection it shortcuts, and the right inverse's answer with it against the legacy search's."""

import control as ct
import numpy as np
import pytest

from ambdesign import numerics
from ambdesign.invert import matching as mt


@pytest.fixture(scope="module")
def plant():
    """The 2x2 plant of tests/test_invert_matching.py: one zero outside the circle (at 1.5)."""
    s1 = ct.tf([1, -1.5], [1, -0.5, 0.06], 1.0)
    s2 = ct.tf([1, 0.2], [1, -0.4, 0.0], 1.0)
    G = ct.ss(ct.append(ct.ss(s1), ct.ss(s2)))
    T = np.array([[1.0, 0.4], [-0.3, 1.0]])
    return ct.ss(G.A, G.B @ T, T @ G.C, T @ G.D @ T, 1.0)


@pytest.mark.parametrize("d", [2, 4, 12])
def test_bracket_at_the_bound_is_the_legacy_bisections(plant, d):
    """Where the optimum lies within the final bracket (rtol 1e-3) around the Pick bound (this
    plant, one zero outside the circle, d = 2, 4, 12; measured: d = 1 and 8 not), one synthesis
    gives the legacy search's bracket and filter bit for bit; the legacy search makes several."""
    A, B, C, D = (np.asarray(m, float) for m in (plant.A, plant.B, plant.C, plant.D))
    P = mt._generalised_plant(A, B, C, D, d, 1e-6, None)
    below = mt.pick_bound(A, B, C, D, d)[0] * (1 - mt.PICK_SKIP_RTOL)
    short, legacy = [], []

    def attempt(g, seen):
        seen.append(g)
        return mt._synthesise(P, 2, g)
    got = mt._bracket_at_bound(lambda g: attempt(g, short), 1e-3, below)
    ref = numerics.gamma_iteration_legacy(lambda g: attempt(g, legacy), 1e-3, infeasible_below=below)
    assert got is not None and got[1:] == ref[1:]
    assert all(np.array_equal(a, b) for a, b in zip(got[0], ref[0]))
    assert len(short) == 1 < len(legacy)


def test_bracket_at_the_bound_declines_when_the_optimum_is_above_it():
    """An oracle feasible only well above the bound: no shortcut (None), so the search runs."""
    assert mt._bracket_at_bound(lambda g: "K" if g >= 2.0 else None, 1e-4, 1.0) is None
    assert mt._bracket_at_bound(lambda g: "K" if g > 1.0 else None, 1e-4, 1.0)[0] == "K"


@pytest.mark.parametrize("d, rtol", [(4, 1e-3), (8, 1e-3), (4, 1e-4)])
def test_right_inverse_is_the_legacy_searchs(plant, monkeypatch, d, rtol):
    """right_inverse with the shortcut (taken: d = 4 at rtol 1e-3; declined: d = 8, and d = 4 at
    1e-4, where the search runs on the attempt reused) gives the filter, bracket, norm and
    reduction of the legacy search (the shortcut disabled) bit for bit."""
    A, B, C, D = (np.asarray(m, float) for m in (plant.A, plant.B, plant.C, plant.D))
    new = mt.right_inverse(A, B, C, D, 1.0, d, rtol=rtol, reduce_tol=0.01)
    monkeypatch.setattr(mt, "_bracket_at_bound", lambda *a: None)
    old = mt.right_inverse(A, B, C, D, 1.0, d, rtol=rtol, reduce_tol=0.01)
    assert (new.gamma_feasible, new.gamma_infeasible, new.achieved_norm, new.reduced_norm) == (
        old.gamma_feasible, old.gamma_infeasible, old.achieved_norm, old.reduced_norm)
    for a, b in ((new.F, old.F), (new.F_reduced, old.F_reduced)):
        assert all(np.array_equal(x, y) for x, y in zip((a.A, a.B, a.C, a.D), (b.A, b.B, b.C, b.D)))


def test_right_inverse_refuses_a_filter_missing_its_claim(plant, monkeypatch):
    """The right inverse's certificate: SB10DD's filter with D_K and C_K scaled by 1.5 below
    1.002 times the optimum misses its claimed gamma (||E||_inf above gamma (1 + rtol)); those gammas
    count as failed, the answer moves up to a filter that meets its claim, and the refusals are
    counted."""
    A, B, C, D = (np.asarray(m, float) for m in (plant.A, plant.B, plant.C, plant.D))
    good = mt.right_inverse(A, B, C, D, 1.0, 4, reduce_tol=None)
    real = mt._synthesise

    def corrupted(P, p, g):
        out = real(P, p, g)
        if out is None or g >= 1.002 * good.gamma_feasible:
            return out
        return out[0], out[1], 1.5 * out[2], 1.5 * out[3]

    monkeypatch.setattr(mt, "_synthesise", corrupted)
    r = mt.right_inverse(A, B, C, D, 1.0, 4, reduce_tol=None)
    assert r.certificate_rejections > 0 and good.certificate_rejections == 0
    assert r.gamma_feasible >= 1.002 * good.gamma_feasible and r.achieved_norm <= r.gamma_feasible * (1 + 1e-4)
