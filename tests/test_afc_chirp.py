"""Thesis ch. 5.7 (Theorem 5): the chirp IAFC, its LTI approximation and the simulated law."""

import numpy as np
import pytest

from ambdesign.afc import chirp as C
from ambdesign.afc.theory import dominant_pole

FS, D, MU = 1e4, 10, 0.0426
ETA_RAMP = (2 * np.pi * 500 / FS) / (2 * 5.0 * FS)  # 0 -> 500 Hz in 5 s: w(t) = 2 eta t


def test_kernel_is_the_printed_law():
    """(5.67)'s kernel against the recursion (5.61)-(5.62) driven by a unit impulse of e at s."""
    mu, d, eta, s0, n = 0.07, 4, C.eta_for_period(40), 7, 60
    q, r = 0.0 + 0.0j, np.zeros(n, complex)
    for t in range(n):
        r[t] = q * np.exp(1j * eta * t ** 2)
        e = 1.0 if t == s0 else 0.0
        q = q - mu * np.exp(-1j * eta * t * (t - d)) * e
    np.testing.assert_allclose(r, C.kernel(mu, d, eta, np.arange(n), s0), atol=1e-14)


@pytest.mark.parametrize("T,d", [(64, 4), (100, 6), (128, 10)])
def test_565_is_the_hilbert_schmidt_optimum(T, d):
    """(5.65) with all T poles equals the diagonal average of the kernel (Definition 3, (5.64));
    the symmetric sum l = -L..L as printed misses or doubles the pole at z = -1 (error mu eta / pi)."""
    mu, eta = 0.05, C.eta_for_period(T)
    h = C.hs_optimal_impulse(mu, d, eta, 3 * T)
    nz = np.nonzero(np.abs(h) > 1e-9)[0] + 1
    np.testing.assert_array_equal(nz, np.arange(1, 4) * T - d // 2)  # spikes at lags nT - d/2
    p, r = C.theorem5_filter(mu, d, eta)
    assert p.size == T and np.abs(h - C.filter_impulse(p, r, 3 * T)).max() < 1e-12
    for L in (T // 2, T // 2 - 1):
        p, r = C.theorem5_filter(mu, d, eta, L)
        assert np.abs(h - C.filter_impulse(p, r, 3 * T)).max() == pytest.approx(mu * eta / np.pi, rel=1e-9)


def test_full_comb_closed_form_and_loop_poles():
    """The full comb is -mu sigma e^{j eta d^2/4} z^{d/2} / (z^T - sigma); the loop poles are the
    roots of z^{T+d/2} - sigma z^{d/2} + mu sigma e^{j eta d^2/4}, within (1 -/+ mu)^(1/T)."""
    mu, d, T = 0.05, 4, 64
    eta, sigma = C.eta_for_period(T), 1.0
    p, r = C.theorem5_filter(mu, d, eta)
    z = np.array([1.01 * np.exp(0.3j), 0.98 * np.exp(2.0j), 1.03 * np.exp(-1.1j)])
    K = (r[None, :] / (z[:, None] - p[None, :])).sum(axis=1)
    np.testing.assert_allclose(K, -mu * sigma * np.exp(1j * eta * d ** 2 / 4) * z ** (d // 2) / (z ** T - sigma), rtol=1e-10)
    c = np.zeros(T + d // 2 + 1, complex)
    c[0], c[T], c[-1] = 1.0, -sigma, mu * sigma * np.exp(1j * eta * d ** 2 / 4)
    roots = np.roots(c)
    poles = C.theorem5_loop_poles(mu, d, eta)
    near = lambda x: np.sort_complex(x[np.abs(x) > 0.5])  # noqa: E731  (the rest are at |z| = mu^(2/d) or 0)
    np.testing.assert_allclose(near(poles), near(roots), atol=1e-9)
    lo, hi = C.theorem5_rate_bounds(mu, eta, d)
    m = np.abs(near(poles))
    assert m.size == T and lo * (1 - 1e-5) <= m.min() and m.max() <= hi * (1 + 1e-5) and m.max() > 1.0


def test_floquet_multiplier_against_the_simulated_free_response():
    """The monodromy's spectral radius against the free recursion run over twenty periods."""
    mu, d, T = 0.05, 4, 64
    eta = C.eta_for_period(T)
    rate = C.floquet_rate(mu, d, eta)
    q = np.zeros(21 * T + d + 1, complex)
    q[d] = 1.0
    for k in range(21 * T):
        q[k + d + 1] = q[k + d] - mu * np.exp(-1j * eta * d * (k - d)) * q[k]
    per_period = np.abs(q[d + 20 * T]) / np.abs(q[d + 10 * T])
    assert per_period ** (1 / (10 * T)) == pytest.approx(rate, abs=1e-6)
    assert rate == pytest.approx(1.0, abs=1e-9)  # no net convergence over a wrap of the chirp


@pytest.mark.parametrize("f_hz", [50.0, 200.0, 300.0, 400.0])
def test_frozen_prediction_against_the_simulated_law(f_hz):
    """On the 0 -> 500 Hz ramp in 5 s (d = 10, mu = 0.0426): the measured free-response rate of the
    printed law matches the frozen pole with theta = -w d / 2 to 0.3 %; the exact-phase law gives
    Theorem 4's pole at every speed; Theorem 5's prediction lies within 1 -/+ 5e-8 of the circle."""
    t0 = int(f_hz / 500.0 * 5.0 * FS)
    w = ETA_RAMP * (2 * t0 + 1)
    measured = C.homogeneous_rate(MU, D, ETA_RAMP, t0, 600)
    assert measured == pytest.approx(C.frozen_pole(MU, D, C.printed_phase_error(w, D)), rel=3e-3)
    assert C.homogeneous_rate(MU, D, ETA_RAMP, t0, 600, "exact") == pytest.approx(dominant_pole(MU, D), rel=2e-4)
    lo, hi = C.theorem5_rate_bounds(MU, ETA_RAMP, D)
    assert 1 - 5e-8 < lo < 1 < hi < 1 + 5e-8 and not lo <= measured <= hi


def test_printed_law_diverges_above_its_frozen_limit():
    """The simulated ramp: the printed law tracks while frozen-stable and diverges past the limit
    (about 357 Hz here); the exact-phase law keeps the Theorem-4 residual to 500 Hz."""
    n = int(5.0 * FS)
    limit = C.frozen_speed_limit(MU, D, 1 / FS, 500.0)
    assert 340.0 < limit < 370.0
    e, _ = C.simulate(MU, D, ETA_RAMP, n)
    ex, _ = C.simulate(MU, D, ETA_RAMP, n, law="exact")
    at = lambda f: slice(int(f / 500 * n) - 200, int(f / 500 * n))  # noqa: E731
    assert np.abs(e[at(300)]).max() < 1e-2 and np.abs(e[at(480)]).max() > 10.0
    tail = np.abs(ex[at(500)])
    np.testing.assert_allclose(tail, C.chirp_residual(MU, D, 2 * ETA_RAMP), rtol=1e-3)


def test_floquet_rate_of_a_slow_chirp_is_the_frozen_average():
    """At the AMB ramp (T = 1e6 samples) the loop is quasi-static: the Floquet rate over the full
    period approaches exp(mean over theta of log frozen_pole(theta)), 1.00245 here, above 1 (the
    product of 1e6 step matrices needs the renormalisation in floquet_rate)."""
    th = np.linspace(0.0, 2 * np.pi, 721)[:-1]
    quasi = np.exp(np.mean([np.log(C.frozen_pole(MU, D, t)) for t in th]))
    rate = C.floquet_rate(MU, D, ETA_RAMP)
    assert quasi > 1.002 and abs(rate - quasi) < 2e-4


@pytest.mark.parametrize("mu, d", [(0.04, 10), (0.02, 10), (0.2, 3), (0.5, 1)])
def test_frozen_poles_stacked_is_one_by_one(mu, d):
    """frozen_poles (one stacked eigenvalue solve, issue 19) gives frozen_pole's bits at every phase
    error, and the speed limit is the reference's; each pole is a root of Theorem 4's polynomial
    (an independent check: |z^{d+1} - z^d + mu e^{j theta}| at np.roots' largest root, to rounding), and
    frozen_pole's modulus is the largest root's by the argument principle (winding numbers)."""
    th = C.printed_phase_error(2 * np.pi * np.linspace(0.0, 500.0, 2001) / FS, d)
    got = C.frozen_poles(mu, d, th)
    assert np.array_equal(got, np.array([C.frozen_pole(mu, d, t) for t in th]))
    assert C.frozen_speed_limit(mu, d, 1 / FS, 500.0) == C.frozen_speed_limit_reference(mu, d, 1 / FS, 500.0)
    for t in th[::200]:
        r = np.roots(np.r_[1.0, -1.0, np.zeros(d - 1), mu * np.exp(1j * t)])
        z = r[np.argmax(np.abs(r))]
        assert abs(z ** (d + 1) - z ** d + mu * np.exp(1j * t)) < 1e-12
        # frozen_pole is the largest root's modulus, by the argument principle on the polynomial
        # itself (no root-finder): d + 1 roots inside 1.001 x it, fewer than d + 1 inside 0.999 x it
        rho = C.frozen_pole(mu, d, t)
        for k, want in ((1.001, lambda n: n == d + 1), (0.999, lambda n: n <= d)):
            w = k * rho * np.exp(2j * np.pi * np.arange(1 << 15) / (1 << 15))
            p = w ** (d + 1) - w ** d + mu * np.exp(1j * t)
            assert want(round(np.sum(np.angle(np.roll(p, -1) / p)) / (2 * np.pi)))
