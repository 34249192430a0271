"""H-infinity plant inversion with a delay (eqs. 5.36-5.38): the synthesised error norm against
the Nevanlinna-Pick certificate, the certificate against random stable filters, and the exact
norm against a dense grid."""

import control as ct
import numpy as np
import pytest

from ambdesign.invert.matching import error_system, hinf_norm, pick_bound, right_inverse
from ambdesign.lti import freqresp


@pytest.fixture(scope="module")
def plant():
    """A stable 2x2 plant with one zero outside the unit circle (at 1.5), strictly proper."""
    s1 = ct.tf([1, -1.5], [1, -0.5, 0.06], 1.0)  # zero 1.5, poles 0.2 and 0.3
    s2 = ct.tf([1, 0.2], [1, -0.4, 0.0], 1.0)
    G = ct.ss(ct.append(ct.ss(s1), ct.ss(s2)))
    T = np.array([[1.0, 0.4], [-0.3, 1.0]])  # mix the channels: a truly MIMO plant
    G = ct.ss(G.A, G.B @ T, T @ G.C, T @ G.D @ T, 1.0)
    A, B, C, D = (np.asarray(m, float) for m in (G.A, G.B, G.C, G.D))
    z = np.asarray(G.zeros())
    assert np.any(np.isclose(np.abs(z), 1.5))
    return A, B, C, D


@pytest.mark.parametrize("d", [2, 4, 8])
def test_synthesis_reaches_the_certified_bound(plant, d):
    A, B, C, D = plant
    r = right_inverse(A, B, C, D, 1.0, d, reduce_tol=0.01)
    assert np.max(np.abs(np.linalg.eigvals(r.F.A))) < 1  # a stable filter
    assert r.pick_bound <= r.achieved_norm * (1 + 1e-6)
    assert r.gap_percent < 1.0  # within 1 % of the certificate
    assert r.floor <= r.pick_bound * (1 + 1e-9)
    assert r.F_reduced.nstates <= r.F.nstates and r.reduced_norm <= 1.01 * r.achieved_norm * (1 + 1e-9)


def test_certificate_bounds_any_stable_filter(plant):
    """No stable F does better than the Pick bound: random stable filters, and the optimum."""
    A, B, C, D = plant
    d = 4
    bound, _ = pick_bound(A, B, C, D, d)
    G = ct.ss(A, B, C, D, 1.0)
    for _ in range(20):
        F = ct.drss(5, 2, 2)
        F = ct.ss(F.A * 0.95, F.B, F.C, F.D, 1.0)
        assert hinf_norm(error_system(G, F, d)) >= bound * (1 - 1e-9)


def test_exact_norm_against_dense_grid(plant):
    A, B, C, D = plant
    r = right_inverse(A, B, C, D, 1.0, 4, reduce_tol=None)
    f = np.linspace(0, 0.5, 20001)
    E = freqresp(error_system(ct.ss(A, B, C, D, 1.0), r.F, 4), f, 1.0)
    grid = np.linalg.norm(E, ord=2, axis=(1, 2)).max()
    assert grid <= r.achieved_norm * (1 + 1e-9) and grid >= r.achieved_norm * (1 - 1e-3)


def test_minimum_phase_plant_inverts_exactly():
    # all zeros inside the unit circle: the bound is 0 and the error can be made small
    A = np.diag([0.5, -0.3])
    B = np.eye(2)
    C = np.eye(2)
    r = right_inverse(A, B, C, np.zeros((2, 2)), 1.0, 2, reduce_tol=None)
    assert r.pick_bound == 0.0 and r.achieved_norm < 1e-2


def test_zero_phase_reference_reaches_its_bound(plant):
    """Remark 5: M z^-d with the zero-phase FIR low-pass M = N(z) N(z^-1): M is real and
    non-negative on the unit circle (zero phase), M(1) = 1, and the synthesis reaches the Pick
    bound built from R(z0) = M(z0) z0^-d."""
    from ambdesign.invert.matching import zero_phase_lowpass_ref

    A, B, C, D = plant
    d, taps = 6, 5
    ref = zero_phase_lowpass_ref(d, 0.3, taps, 1.0)
    w = np.linspace(0.0, np.pi, 50)
    Mw = np.array([complex(np.squeeze(ref(np.exp(1j * x)))) for x in w]) * np.exp(1j * w * d)
    assert np.allclose(Mw.imag, 0.0, atol=1e-12) and abs(Mw[0] - 1.0) < 1e-12
    r = right_inverse(A, B, C, D, 1.0, d, reduce_tol=None, ref=ref)
    assert r.pick_bound <= r.achieved_norm * (1 + 1e-6) and r.gap_percent < 1.0
    assert hinf_norm(error_system(ct.ss(A, B, C, D, 1.0), r.F, d, ref)) == pytest.approx(r.achieved_norm, rel=1e-9)
    with pytest.raises(ValueError):
        zero_phase_lowpass_ref(3, 0.3, taps, 1.0)  # d < taps - 1: not causal


def test_freqresp_schur_lapack_is_scipy_bit_for_bit_and_close_to_the_lu_solve():
    """The Schur-form evaluation with LAPACK ZTRTRS called directly returns exactly the array of
    scipy's solve_triangular path, and agrees with the LU solve of lti.freqresp; a static
    system returns D."""
    from ambdesign.lti import freqresp_schur as schur_response

    rng = np.random.default_rng(7)
    A = rng.standard_normal((30, 30))
    A *= 0.95 / np.max(np.abs(np.linalg.eigvals(A)))
    sys = (A, rng.standard_normal((30, 3)), rng.standard_normal((2, 30)), rng.standard_normal((2, 3)))
    f = np.linspace(0.0, 0.5, 257)
    got = schur_response(sys, f, 1.0)
    np.testing.assert_array_equal(got, schur_response(sys, f, 1.0, solver="scipy"))
    np.testing.assert_allclose(got, freqresp(sys, f, 1.0), rtol=1e-9, atol=1e-12)
    D = np.eye(2)
    np.testing.assert_array_equal(schur_response(ct.ss([], [], [], D, 1.0), f[:3], 1.0), np.broadcast_to(D, (3, 2, 2)))
