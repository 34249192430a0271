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
