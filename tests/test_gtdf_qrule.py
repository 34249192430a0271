"""The ``largest_stable`` rule for the GTDF weight Q (issue 14, detect): the gain (3.26) leaves
out the -2 M^-1 C^T H Q H term of the Riccati equation's own gain, so at Q near gamma / V it
over-corrects and A - L C goes unstable (zoo-s0-016: spectral radius 1.30-1.54).  The rule backs
Q off toward the Q = 0 limit, where (3.26) is the Kalman predictor gain of (3.25) (checked
against python-control's ``dlqe``), and keeps Q where it already passes."""

import control as ct
import numpy as np
import pytest

from ambdesign.detect import gtdf as gt
from ambdesign.detect.bank import design_bank
from ambdesign.detect.gtdf import GTDFDesignError, design_gtdf, stable_enough
from ambdesign.numerics import spectral_radius
from ambdesign.recipe import DetectSpec

GAMMA, V, N = 1e-5, 0.7, 1e-6


def _system(seed, n=6, m=3, p=4, radius=1.05):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    A *= radius / np.max(np.abs(np.linalg.eigvals(A)))
    return A, rng.standard_normal((n, m)), rng.standard_normal((p, n))


def _rho(g):
    return spectral_radius(g.A - g.L @ g.C)


def test_q_zero_gain_is_the_kalman_predictor():
    # at Q = 0, R = 2 gamma V^-1 and L = A 2 gamma P C^T V^-1 is the Kalman predictor gain of the filter
    # DARE with process noise E_bar N^-1 E_bar^T / (2 gamma) and measurement noise (2 gamma V^-1)^-1
    # (N = 1e-3 here: at the bench's 1e-6 SLICOT's sb02md warns of poor scaling; the gain is invariant to
    # scaling both noise covariances, so dlqe gets them times 2 gamma / V)
    A, B, C = _system(0)
    n_ = 1e-3
    g = design_gtdf(A, B, C, 0, gamma=GAMMA, Q=0.0, V=V, N=n_)
    Eb = B[:, 1:]
    L_ct, _, _ = ct.dlqe(A, np.eye(6), C, Eb @ Eb.T / (n_ * V), np.eye(4))
    np.testing.assert_allclose(g.L, L_ct, rtol=1e-6, atol=1e-9 * np.abs(L_ct).max())
    assert _rho(g) < 1


def test_fixed_q_over_corrects_and_the_rule_backs_off():
    A, B, C = _system(0)
    q0 = 0.5 * GAMMA / V  # allowed by the convergence condition of (3.25), but the game gain over-corrects
    fixed = design_gtdf(A, B, C, 0, gamma=GAMMA, Q=q0, V=V, N=N)
    assert _rho(fixed) > 1.5  # brute force: the error dynamics diverge
    e = np.ones(6)
    for _ in range(200):
        e = (fixed.A - fixed.L @ fixed.C) @ e
    assert np.linalg.norm(e) > 1e20
    g = design_gtdf(A, B, C, 0, gamma=GAMMA, Q=q0, V=V, N=N, q_rule="largest_stable")
    assert g.q_halvings >= 1 and g.q == pytest.approx(q0 * 0.5**g.q_halvings, rel=1e-12)
    assert _rho(g) < 1 and stable_enough(_rho(g), g.rho_limit)
    # the largest: the q one halving above fails the rule
    above = design_gtdf(A, B, C, 0, gamma=GAMMA, Q=2 * g.q, V=V, N=N)
    assert not stable_enough(_rho(above), g.rho_limit)
    # rho_limit is the Q = 0 design's radius
    assert g.rho_limit == pytest.approx(_rho(design_gtdf(A, B, C, 0, gamma=GAMMA, Q=0.0, V=V, N=N)), rel=1e-9)


@pytest.mark.parametrize("seed", [1, 3, 4])
def test_rule_keeps_a_q_that_passes(seed):
    # where the recipe's q leaves A - L C stable (the stage's gate passes), the rule designs exactly the
    # fixed filter (the bench, and every recipe that passed before the rule)
    A, B, C = _system(seed)
    for q in (1e-7, 0.3 * GAMMA / V):
        for i in range(3):
            f = design_gtdf(A, B, C, i, gamma=GAMMA, Q=q, V=V, N=N)
            g = design_gtdf(A, B, C, i, gamma=GAMMA, Q=q, V=V, N=N, q_rule="largest_stable")
            assert _rho(f) < 1  # the premise: these weights pass the fixed design's gate
            assert g.q_halvings == 0 and g.q == q
            np.testing.assert_array_equal(g.L, f.L)


def test_stable_enough_margin():
    assert stable_enough(0.9, 0.8) and stable_enough(0.95, 0.9)
    assert not stable_enough(0.96, 0.9) and not stable_enough(1.0, 0.9) and not stable_enough(1.2, 1.3)


def test_no_q_passes_is_a_design_error(monkeypatch):
    A, B, C = _system(0)
    monkeypatch.setattr(gt, "stable_enough", lambda rho, lim: False)
    with pytest.raises(GTDFDesignError, match="no Q = .* gives A - L C within half the stability margin"):
        design_gtdf(A, B, C, 0, gamma=GAMMA, Q=0.5 * GAMMA / V, V=V, N=N, q_rule="largest_stable", max_halvings=3)


def test_bank_with_fixed_q_says_what_to_change():
    # 4 actuators, 4 sensors as on the rig; an unstable model where q = 0.5 gamma / v over-corrects
    A, B, C = _system(0, n=8, m=4, p=4)
    spec = DetectSpec.model_validate({"gtdf": {"q": 0.5 * GAMMA / V, "q_rule": "fixed"}})
    rho = [_rho(design_gtdf(A, B, C, i, gamma=GAMMA, Q=0.5 * GAMMA / V, V=V, N=N)) for i in range(4)]
    assert max(rho) > 1
    with pytest.raises(GTDFDesignError, match="set detect.gtdf.q_rule to largest_stable"):
        design_bank(A, B, C, 1e-4, spec)
    spec = DetectSpec.model_validate({"gtdf": {"q": 0.5 * GAMMA / V}})
    assert spec.gtdf.q_rule == "largest_stable"
    bank = design_bank(A, B, C, 1e-4, spec)
    assert all(_rho(f) < 1 for f in bank.filters) and max(f.q_halvings for f in bank.filters) >= 1
