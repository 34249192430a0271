"""The inversion design loop of ``ambdesign.invert.design`` on small hand-made plants, against
answers computed here independently of the synthesis."""

import control as ct
import numpy as np
import pytest

from ambdesign.invert.design import (TABLE_COLUMNS, InversionOptions, dense_max, design_inversions, unit_circle_zero_floor,
                                     unit_circle_zeros)
from ambdesign.invert.matching import dc_blocker_ref, hinf_norm
from ambdesign.lti import freqresp

DT = 1e-4
OPT = InversionOptions(reference="one", hinf_eps=1e-6, hinf_eps_config2=1e-2, highpass_corner_hz=2.0, lowpass_cutoff_hz=1500.0,
                       lowpass_taps=9, bisection_rtol=1e-4, reduce_tolerance=0.01, h2_eps=1e-5, recheck_points=2000)


def _diag(*siso):
    return ct.append(*[ct.ss(ct.tf(n, d, DT)) for n, d in siso])


def test_unit_circle_floor_bounds_every_stable_filter():
    """G with a zero at z = 1 in one channel: E(1) = I - G(1) F(1) has that channel's row equal to
    e_1^T whatever F is, so sigma_max(E(1)) >= 1 for any F; the DC blocker removes the floor."""
    G = _diag(([1.0, -1.0], [1.0, -0.5]), ([1.0], [1.0, -0.3]))
    assert np.any(np.abs(unit_circle_zeros(G) - 1.0) < 1e-6)
    assert unit_circle_zero_floor(G, None, 3) == pytest.approx(1.0, abs=1e-9)
    assert unit_circle_zero_floor(G, dc_blocker_ref(3, 2.0, DT), 3) < 1e-9
    rng = np.random.default_rng(0)
    for _ in range(5):  # arbitrary stable 2 x 2 filters
        F = ct.ss(np.diag(rng.uniform(-0.9, 0.9, 3)), rng.normal(size=(3, 2)), rng.normal(size=(2, 3)), rng.normal(size=(2, 2)), DT)
        E1 = np.eye(2) - freqresp(G, np.array([0.0]), DT)[0] @ freqresp(F, np.array([0.0]), DT)[0]
        assert np.linalg.norm(E1, 2) >= 1.0 - 1e-9
    # no zero on the circle: no floor
    assert unit_circle_zero_floor(_diag(([1.0], [1.0, -0.5]), ([1.0], [1.0, -0.3])), None, 3) == 0.0


def test_dense_max_agrees_with_the_exact_norm():
    rng = np.random.default_rng(1)
    A = np.diag(rng.uniform(-0.95, 0.95, 6))
    E = ct.ss(A, rng.normal(size=(6, 2)), rng.normal(size=(2, 6)), rng.normal(size=(2, 2)), DT)
    exact = hinf_norm(E)
    assert exact * 0.99 <= dense_max(E, 4000) <= exact * (1 + 1e-9)


def test_design_inversions_table_and_filters():
    """G = 1/(z - 0.5) I (minimum phase, relative degree 1): z^-d I - G F = 0 has the causal stable
    solution F = (1 - 0.5 z^-1) z^-(d-1), so both optima are ~0; G = (z - 2)/(z (z - 0.5)) I has a zero
    outside the circle, whose single-zero floor 2^-d the H-infinity error must respect."""
    A = 0.5 * np.eye(4)
    mp = (A, np.eye(4), np.eye(4), np.zeros((4, 4)), DT)
    nmp = ct.append(*[ct.ss(ct.tf([1.0, -2.0], [1.0, -0.5, 0.0], DT))] * 4)
    lines = []
    des = design_inversions({1: mp, 2: (nmp.A, nmp.B, nmp.C, nmp.D, DT)}, [1, 3], OPT, log=lines.append)
    assert len(lines) == 4 and set(des.rows) == {(1, 1), (1, 3), (2, 1), (2, 3)}
    assert des.circle_zero == {1: False, 2: False}
    for d in (1, 3):
        assert des.rows[(1, d)]["hinf_norm"] < 1e-3 and des.rows[(1, d)]["h2_norm"] < 1e-2
        r = des.rows[(2, d)]
        assert r["single_zero_floor"] == pytest.approx(2.0 ** -d, rel=1e-6)
        assert r["hinf_norm"] >= r["pick_bound"] * (1 - 1e-6) >= r["single_zero_floor"] * (1 - 1e-6)
        for meth in ("hinf", "h2"):
            F = des.filters[(2, meth, d)]
            assert np.max(np.abs(np.linalg.eigvals(F.A))) < 1
    t = des.table()
    # issue 16: an entry that does not apply (no solution, a gap over a zero bound) is NaN, never -1 or inf
    assert t.shape == (4, len(TABLE_COLUMNS)) and not np.any(np.isinf(t)) and not np.any(t == -1.0)
    gap = t[:, TABLE_COLUMNS.index("hinf_gap_percent")]
    bound = np.array([des.rows[k]["pick_bound"] for k in des.rows])
    assert np.array_equal(np.isnan(gap), bound <= 0)  # the gap to a zero bound is not applicable


def test_lowpass_reference_needs_a_long_enough_delay():
    mp = (0.5 * np.eye(4), np.eye(4), np.eye(4), np.zeros((4, 4)), DT)
    opt = InversionOptions(**{**OPT.__dict__, "reference": "lowpass"})
    des = design_inversions({1: mp}, [3], opt)
    row = des.rows[(1, 3)]
    assert "not causal" in row["hinf_note"] and np.isinf(row["hinf_norm"]) and not des.filters
    assert np.isnan(des.table()[0, TABLE_COLUMNS.index("pick_bound")])  # no solution: not applicable (issue 16)
