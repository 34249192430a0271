"""The identify stage's core steps (ambdesign.identify.model): the synchronous content of a
spinning record removed along the encoder angle, and the labelled truth check."""

import numpy as np
import pytest

from ambdesign.identify.model import check_truth, identify_model, remove_synchronous
from ambdesign.lti import freqresp

DT = 1e-4


def test_remove_synchronous_takes_out_harmonics_1_and_2_and_the_offset_only():
    n = 4000
    ang = 2 * np.pi * 125.0 * DT * np.arange(n)  # 50 whole turns: the harmonics are orthogonal
    rng = np.random.default_rng(0)
    w = rng.standard_normal((n, 2))
    sync = np.column_stack([3 * np.sin(ang) + 0.5, 2 * np.cos(2 * ang) - np.sin(2 * ang)])
    third = np.column_stack([np.sin(3 * ang), np.zeros(n)])
    u, = remove_synchronous(ang, sync)
    np.testing.assert_allclose(u, 0, atol=1e-10)
    u, y = remove_synchronous(ang, sync + w, third)
    # what is left is the noise less its (small) projection on the five regressors
    assert np.linalg.norm(u - w) / np.linalg.norm(w) < 0.06
    np.testing.assert_allclose(y, third, atol=1e-10)  # the third harmonic is no regressor


def test_truth_check_of_the_truth_itself_is_exact():
    A = np.diag([1.01, 0.9, 0.5, 0.2])
    T = (A, 1.0 + np.arange(16.0).reshape(4, 4), np.eye(4), np.zeros((4, 4)))  # every entry coupled
    f = np.geomspace(10, 1000, 20)
    from ambdesign.identify.validate import unstable_poles_hz

    tc = check_truth(freqresp(T, f, DT), unstable_poles_hz(A, DT), T, f, DT)
    assert tc.unstable_poles_hz == pytest.approx([np.log(1.01) / DT / (2 * np.pi)])
    assert tc.pole_error_percent == 0 and tc.frd_error_db == pytest.approx([0, 0], abs=1e-9)
    tc = check_truth(2 * freqresp(T, f, DT), np.array([]), T, f, DT)
    assert tc.pole_error_percent == 100.0 and tc.frd_error_db[1] == pytest.approx(20 * np.log10(2))


def test_identify_model_recovers_a_first_order_arx():
    # y_k = 0.8 y_{k-1} + 0.5 u_{k-1} per channel (no noise): the fit and realisation reproduce it
    rng = np.random.default_rng(1)
    u = rng.standard_normal((600, 4))
    y = np.zeros((600, 4))
    for k in range(1, 600):
        y[k] = 0.8 * y[k - 1] + 0.5 * u[k - 1]
    arx, full, model, hsv = identify_model(u, y, 1, 1, 1, None)
    assert model is full and hsv.size == 0
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(model[0]).real), 0.8, atol=1e-8)


def test_pole_error_percent_counts_and_stable_plants():
    """The unstable-pole check of the truth comparison: equal sets 0 %, a 10 % shift 10 %, a count
    mismatch 100 %, and a stable plant with a stable model (no unstable pole in either) 0 %, not a
    crash on an empty maximum."""
    from ambdesign.identify.validate import pole_error_percent

    assert pole_error_percent(np.array([20.0, 40.0]), np.array([40.0, 20.0])) == 0.0
    assert pole_error_percent(np.array([22.0, 40.0]), np.array([20.0, 40.0])) == pytest.approx(10.0)
    assert pole_error_percent(np.array([20.0]), np.array([20.0, 40.0])) == 100.0
    assert pole_error_percent(np.array([]), np.array([])) == 0.0
