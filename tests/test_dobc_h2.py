"""The H2 variant of eqs. 4.9/4.13 (issue 18) against independent references on a small plant:
the best FIR estimator by linear least squares on the truncated impulse responses (an upper
bound that tends to the H2 optimum as the FIR grows), and the closed loop's H2 norm summed from its
simulated impulse response."""

import control as ct
import numpy as np
import pytest

from ambdesign.invert import dobc as db
from ambdesign.invert.h2 import h2_norm

DT = 1e-3


def _small():
    """A stable SISO virtual plant E with a non-minimum-phase zero (no exact inverse) and the
    broadband weight pair (low-pass on the error, high-pass on the estimate)."""
    E = ct.ss(ct.c2d(ct.tf([-0.002, 1.0], [1 / (2 * np.pi * 30) ** 2, 2 * 0.3 / (2 * np.pi * 30), 1.0]), DT, "zoh"))
    rule = db.BroadbandRule(40.0, 2, 80.0, 300.0, 2)
    W, Wu = db.broadband_weights(rule, 10.0, 0.5, DT)
    return E, W, Wu


def _impulse(sys_, n):
    """(n, outputs, inputs) Markov parameters D, CB, CAB, ..."""
    A, B, C, D = (np.asarray(x, float) for x in (sys_.A, sys_.B, sys_.C, sys_.D))
    h = np.zeros((n, C.shape[0], B.shape[1]))
    h[0] = D
    X = B
    for k in range(1, n):
        h[k] = C @ X
        X = A @ X
    return h


def _fir_least_squares(E, W, Wu, rho, taps, n):
    """min over FIR F = sum_j f_j z^-j of ||T_zw||_2^2 (truncated to n samples) by lstsq."""
    A, B, C, D = db.matching_plant(E, W, Wu, rho)
    P = ct.ss(A, B, C, D, DT)
    h = _impulse(P, n)  # outputs [z1, z2, y], inputs [d, n, u]
    h11, h12, h21 = h[:, :2, :2], h[:, :2, 2], h[:, 2, :2]
    # T = h11 + sum_j f_j (h12 * h21)[k - j]: the convolution of h12 and h21 once, then shifted
    conv = np.array([[np.convolve(h12[:, a], h21[:, b])[:n] for b in range(2)] for a in range(2)])  # (2, 2, n)
    cols = []
    for j in range(taps):
        c = np.zeros((2, 2, n))
        c[:, :, j:] = conv[:, :, :n - j]
        cols.append(c.ravel())
    M = np.array(cols).T
    f, *_ = np.linalg.lstsq(M, -np.moveaxis(h11, 0, -1).ravel(), rcond=None)
    return float(np.sqrt(np.sum((np.moveaxis(h11, 0, -1).ravel() + M @ f) ** 2)))


def test_h2_estimator_is_optimal_against_fir_least_squares():
    E, W, Wu = _small()
    F, cost, _ = db.h2_estimator(E, W, Wu, 0.1, DT)
    assert np.max(np.abs(F.poles())) < 1
    fir = _fir_least_squares(E, W, Wu, 0.1, taps=400, n=3000)
    # the FIR optimum bounds the H2 optimum from above and reaches it once the FIR outlasts the
    # optimal filter's impulse response (400 taps = 0.4 s here)
    assert cost == pytest.approx(fir, rel=1e-6)
    # the reference discriminates: a static gain, and no estimator at all, are clearly worse
    assert _fir_least_squares(E, W, Wu, 0.1, taps=1, n=3000) > 1.1 * cost
    A, B, C, D = db.matching_plant(E, W, Wu, 0.1)
    assert h2_norm(db.lft_cost(A, B, C, D, ct.ss([], [], [], [[0.0]], DT), 2, 2)) > 1.1 * cost


def test_h2_cost_is_the_closed_loop_impulse_energy():
    E, W, Wu = _small()
    F, cost, _ = db.h2_estimator(E, W, Wu, 0.1, DT)
    A, B, C, D = db.matching_plant(E, W, Wu, 0.1)
    T = db.lft_cost(A, B, C, D, F, 2, 2)
    h = _impulse(T, 20000)
    assert cost == pytest.approx(np.sqrt(np.sum(h ** 2)), rel=1e-6)
    # and the H-infinity design is no better in H2 (the H2 design is the H2 optimum)
    Fh, _, _ = db.hinf_estimator(E, W, Wu, 0.1, DT)
    assert h2_norm(db.lft_cost(A, B, C, D, Fh, 2, 2)) >= cost * (1 - 1e-9)


def test_bank_target_path_is_the_residual_u_part(small_chain):
    """The H2 bank realises E_i = R_y P e_i as -R_u e_i: the same map on the model (the residual
    vanishes there), checked against the product at a few frequencies."""
    from ambdesign.artefact import read_artefact
    from ambdesign.lti import freqresp

    m = read_artefact(small_chain[1] / "identify.h5", "ambdesign.identify").systems["model"]
    det = read_artefact(small_chain[1] / "detect.h5", "ambdesign.detect")
    f = np.array([5.0, 20.0, 100.0, 700.0])
    P = freqresp((m.A, m.B, m.C, np.zeros((4, 4))), f, m.dt)
    for name, R in det.systems.items():
        if name.startswith("residual_"):
            H = freqresp(R.to_control(), f, m.dt)
            assert np.allclose(-H[:, :, :4], H[:, :, 4:] @ P, atol=1e-9 * np.abs(H[:, :, :4]).max())
