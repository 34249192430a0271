"""Where the DOBC weight rule's candidates fail (issue 14's zoo diagnosis): the alpha and the pole
frequency of a frozen-alpha refusal, the model at speed's relative error at the tones, and the
refusal text that carries both.  Checked against python-control's interconnection of the loop and
against closed forms."""

import numpy as np
import pytest

from ambdesign.invert import dobc as db
from ambdesign.invert import weights as wt
from ambdesign.recipe import DOBCSpec

from dobc_plant import DT, plant, problem_with_design

SPEC = DOBCSpec(weights="auto", auto_peaks=[640.0, 10.0], auto_wu_orders=[2], auto_fu_fractions=[0.25])


@pytest.fixture(scope="module")
def case():
    return problem_with_design(SPEC, f_speed=700.0)


@pytest.mark.parametrize("name", ["model", "at_speed"])
def test_worst_frozen_pole_is_the_feedback_loop_pole(case, name):
    """The radius is the gate's number; at the alpha returned, python-control's loop (its own
    realisation, :func:`ambdesign.invert.dobc.closed_loop_poles`) has a pole of that modulus at that
    frequency, and no alpha of the set has a larger radius."""
    P, K, dd, alphas = case[name], case["K"], case["dd"], case["alphas"]
    rho, alpha, f_hz = db.worst_frozen_pole(P, K, dd, alphas)
    assert rho == db.worst_frozen_radius({"p": P}, K, dd, alphas)["p"]
    assert any(np.array_equal(alpha, a) for a in alphas)
    poles = db.closed_loop_poles(P, K, dd, alpha)
    k = int(np.argmin(np.abs(np.abs(poles) - rho)))
    assert abs(poles[k]) == pytest.approx(rho, abs=1e-7)
    assert abs(np.angle(poles[k])) / (2 * np.pi * DT) == pytest.approx(f_hz, abs=1e-2)
    assert max(np.abs(db.closed_loop_poles(P, K, dd, a)).max() for a in alphas) <= rho + 1e-7


@pytest.mark.parametrize("name", ["model", "at_speed"])
def test_worst_frozen_is_the_radius_and_the_pole_bit_for_bit(case, name):
    """:func:`ambdesign.invert.dobc.worst_frozen` (one eigenvalue solve, the weight rule's check)
    returns exactly :func:`worst_frozen_radius`'s number and :func:`worst_frozen_pole`'s alpha and
    frequency (the same matrices and LAPACK calls), with and without the estimator handed in."""
    P, K, dd, alphas = case[name], case["K"], case["dd"], case["alphas"]
    rho, alpha, f_hz = db.worst_frozen_pole(P, K, dd, alphas)
    for got in (db.worst_frozen(P, K, dd, alphas), db.worst_frozen(P, K, dd, alphas, dd.estimator())):
        assert got[0] == db.worst_frozen_radius({"p": P}, K, dd, alphas)["p"] == rho
        assert np.array_equal(got[1], alpha) and got[2] == f_hz


def test_speed_error_at_tones_closed_form():
    """P_s = T P with a constant T: (P_s - P) P^-1 = T - I at every frequency, so the error is
    sigma_max(T - I) (numpy's SVD) at each tone; P_s = P gives 0."""
    P = plant()
    T = np.eye(4) + np.random.default_rng(3).normal(scale=0.4, size=(4, 4))
    Ps = (P[0], P[1], T @ P[2], T @ P[3])
    err = wt.speed_error_at_tones(P, Ps, [20.0, 40.0, 80.0], DT)
    assert list(err) == [20.0, 40.0, 80.0]
    assert err[40.0] == pytest.approx(np.linalg.norm(T - np.eye(4), 2), rel=1e-9)
    assert max(err.values()) - min(err.values()) < 1e-9 * err[20.0]
    assert max(wt.speed_error_at_tones(P, P, [20.0, 80.0], DT).values()) == 0.0


def test_rule_records_where_each_frozen_alpha_refusal_fails(case):
    """On the test plant whose flexible mode moves 1000 -> 700 Hz at speed the strong candidate is
    refused on the model at speed; its trial carries the alpha and the pole frequency of
    :func:`worst_frozen_pole`, the log line says them, the refusal text counts them, and the printed
    reason (a metric of invert.h5) is the one before (no alpha in it)."""
    lines = []
    ch = wt.choose(SPEC, case["plants"], case["K"], case["frd"], DT, case["design"], case["alphas"], log=lines.append,
                   workers=1)
    speed = [t for t in ch.trials if t.check == "model_at_speed"]
    assert speed, [t.reason for t in ch.trials]
    for t in speed:
        assert t.alpha is not None and np.isfinite(t.pole_hz)
        assert t.reason == f"frozen-alpha loop unstable on the model at speed (spectral radius {t.value:.6f})"
    assert set(ch.speed_error) == set(SPEC.tones_hz)
    assert any("its largest pole at" in s for s in lines)
    summary = ch.refusal_summary()
    assert f"{len(speed)} on model at speed" in summary and "sigma_max((P_speed - P) P^-1)" in summary
    assert all(t.alpha is None for t in ch.trials if t.check not in ("model", "model_at_speed"))
