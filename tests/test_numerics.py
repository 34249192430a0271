"""The shared numerics (ambdesign/numerics.py) against closed forms."""

import control as ct
import numpy as np
import pytest

from ambdesign.numerics import bisect_limit, closed_loop_radius, gamma_iteration, is_schur, spectral_radius


def test_spectral_radius_and_margin():
    A = np.diag([0.5, -0.9999999])
    assert spectral_radius(A) == pytest.approx(0.9999999, abs=1e-15)
    assert is_schur(A)
    assert not is_schur(A, margin=1e-6)  # within the margin of the circle
    assert not is_schur(np.array([[1.0]]))  # on the circle is not stable
    assert spectral_radius(np.zeros((0, 0))) == 0.0 and is_schur(np.zeros((0, 0)))


def test_closed_loop_radius_first_order():
    # x+ = a x + b u, u = -k x: the closed-loop pole is a - b k
    a, b, k = 1.2, 0.5, 0.8
    P = ct.ss([[a]], [[b]], [[1.0]], [[0.0]], 1.0)
    K = ct.ss([], [], [], [[k]], 1.0)
    assert closed_loop_radius(P, K) == pytest.approx(abs(a - b * k), rel=1e-12)


def test_gamma_iteration_brackets_the_threshold():
    g_star = 3.7
    calls = []

    def attempt(g):
        calls.append(g)
        return ("K", g) if g >= g_star else None

    K, hi, lo = gamma_iteration(attempt, 1e-4)
    assert lo < g_star <= hi and hi - lo <= 1e-4 * hi
    assert K == ("K", hi)
    with pytest.raises(ValueError, match="no admissible gamma"):
        gamma_iteration(lambda g: None, 1e-3, cap=10.0)


def test_bisect_limit_returns_the_failing_end():
    x = bisect_limit(lambda mu: mu >= np.sqrt(2), 1.0, 2.0, 1e-6)
    assert np.sqrt(2) <= x <= np.sqrt(2) * (1 + 1e-6)
