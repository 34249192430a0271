"""H2 right inverse (eq. 5.37 in H2) against independent references: the optimal value equals the
Gramian-computed ||E||_2^2 + eps^2 ||F||_2^2; a long FIR least-squares solution of the same
problem (exact H2 for FIR filters) approaches it from above; perturbations only increase it."""

import control as ct
import numpy as np
import pytest

from ambdesign.invert.h2 import h2_norm, h2_right_inverse
from ambdesign.invert.matching import error_system


@pytest.fixture(scope="module")
def plant():
    # stable SISO plant with a zero outside the unit circle (non-minimum phase) and one sample delay
    G = ct.ss(ct.tf([1.0, -1.6], [1.0, -1.1, 0.3], 1.0)) * ct.ss(ct.tf([1.0], [1.0, 0.0], 1.0))
    return ct.ss(G.A, G.B, G.C, G.D, 1.0)


def objective(G, F, d, eps):
    return h2_norm(error_system(G, F, d)) ** 2 + eps ** 2 * h2_norm(F) ** 2


@pytest.mark.parametrize("d", [2, 5])
def test_value_and_fir_reference(plant, d):
    eps = 1e-2
    F, J = h2_right_inverse(plant.A, plant.B, plant.C, plant.D, 1.0, d, eps=eps)
    assert objective(plant, F, d, eps) == pytest.approx(J, rel=1e-8)
    # FIR least squares: impulse response of G, Toeplitz T, min ||e_d - T h||^2 + eps^2 ||h||^2
    N, L = 400, 120
    g = ct.impulse_response(plant, np.arange(N)).outputs.ravel()
    T = np.zeros((N, L))
    for k in range(L):
        T[k:, k] = g[: N - k]
    e = np.zeros(N)
    e[d] = 1.0
    h = np.linalg.solve(T.T @ T + eps ** 2 * np.eye(L), T.T @ e)
    J_fir = np.sum((e - T @ h) ** 2) + eps ** 2 * np.sum(h ** 2)
    assert J <= J_fir * (1 + 1e-9)
    assert J_fir == pytest.approx(J, rel=1e-3)


def test_perturbations_increase_the_objective(plant):
    eps, d = 1e-2, 3
    F, J = h2_right_inverse(plant.A, plant.B, plant.C, plant.D, 1.0, d, eps=eps)
    rng = np.random.default_rng(2)
    for _ in range(5):
        Fp = ct.ss(F.A, F.B, F.C + 1e-2 * rng.standard_normal(F.C.shape), F.D, 1.0)
        assert objective(plant, Fp, d, eps) > J


def _mimo_plant():
    """A stable 2x2 plant with a feedthrough and a non-minimum-phase zero (random, seeded)."""
    rng = np.random.default_rng(4)
    A = np.diag([0.9, 0.5, -0.3, 0.7]) + 0.05 * rng.standard_normal((4, 4))
    return ct.ss(A, rng.standard_normal((4, 2)), rng.standard_normal((2, 4)), 0.1 * rng.standard_normal((2, 2)), 1.0)


@pytest.mark.parametrize("which", ["siso", "mimo"])
@pytest.mark.parametrize("d", [1, 4])
def test_error_system_in_filter_coordinates_is_the_series_error(plant, which, d):
    """``h2_right_inverse(error=True)``'s E (order n + p d) is the transfer function of
    z^-d I - G F_R realised in series (:func:`ambdesign.invert.matching.error_system`, order
    2 (n + p d)) on a grid, with the same H2 norm (Gramian) and H-infinity norm (AB13DD)."""
    from ambdesign.invert.matching import hinf_norm
    from ambdesign.lti import freqresp

    G = plant if which == "siso" else _mimo_plant()
    F, J, E = h2_right_inverse(G.A, G.B, G.C, G.D, 1.0, d, eps=1e-2, error=True)
    F0, J0 = h2_right_inverse(G.A, G.B, G.C, G.D, 1.0, d, eps=1e-2)
    assert J == J0 and np.array_equal(F.A, F0.A) and np.array_equal(F.B, F0.B) and np.array_equal(F.D, F0.D)
    E0 = error_system(G, F, d)
    assert E.nstates == G.nstates + G.noutputs * d and E0.nstates == 2 * E.nstates
    f = np.linspace(0.0, 0.5, 301)
    R, R0 = freqresp(E, f, 1.0), freqresp(E0, f, 1.0)
    # E = z^-d I - G F is a difference of terms of size 1 (the delay): rounding is absolute there
    assert np.abs(R - R0).max() <= 1e-12 * max(1.0, np.abs(R0).max())
    # ||E||_2^2 = mean of ||E(e^{j theta})||_F^2 over a uniform grid of the circle (the periodic
    # trapezoid rule: exact to rounding for these fast-decaying impulse responses); the series
    # realisation's Gramian sums terms of size 1 to E's size (1e-4 for the MIMO plant): it loses
    # digits there that the error coordinates keep
    th = np.linspace(0.0, 1.0, 4096, endpoint=False)
    ref = np.sqrt(np.mean(np.sum(np.abs(freqresp(E0, th, 1.0)) ** 2, axis=(1, 2))))
    assert h2_norm(E) == pytest.approx(ref, rel=1e-7)  # measured up to 3.6e-8 (d = 4, MIMO) (the series realisation: 3.2e-7)
    assert abs(h2_norm(E) - ref) <= abs(h2_norm(E0) - ref) + 1e-12 * ref
    assert hinf_norm(E) == pytest.approx(hinf_norm(E0), rel=1e-9)
    assert J == pytest.approx(h2_norm(E) ** 2 + 1e-4 * h2_norm(F) ** 2, rel=1e-8)
