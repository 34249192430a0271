"""The afc stage's design functions (``ambdesign.afc.design``) on the ideal inversion
G F_R = z^-d I (E = 0), where the answers are known independently: Theorem 4's polynomial, the
unit diagonal, and the sign-flipped loop that no gain stabilises."""

import control as ct
import numpy as np
import pytest

from ambdesign.afc.design import chirp_analysis, convergence_curves, design_iafc, gafc_pole_sweep, range_checks
from ambdesign.afc.theory import dominant_pole, mu_max_closed

DT = 1e-4


def delay(d: int, n: int = 4, sign: float = 1.0) -> ct.StateSpace:
    """sign z^-d I_n."""
    p = n
    return ct.ss(np.eye(p * d, k=-p), np.vstack([np.eye(p), np.zeros((p * (d - 1), p))]),
                 sign * np.hstack([np.zeros((p, p * (d - 1))), np.eye(p)]), np.zeros((p, p)), DT)


@pytest.fixture(scope="module")
def ideal():
    GF = {3: delay(3), 6: delay(6)}
    return GF, design_iafc(GF, 5.0, 50.0, 4, DT, gain_margin=2.0, advance_samples=2)


def poly_pole(mu: float, w: float, d: int, advance: float) -> float:
    """Largest root of the IAFC (6.19) loop with G F_R = z^-d, one channel, written out:
    z^d (z^2 - 2 cos w z + 1) + mu (cos(w (a + 1)) z - cos(w a)) = 0, a the phase advance."""
    c = np.zeros(d + 3)
    c[:3] = [1.0, -2 * np.cos(w), 1.0]
    c[-2:] += mu * np.array([np.cos(w * (advance + 1)), -np.cos(w * advance)])
    return float(np.max(np.abs(np.roots(c))))


def test_design_on_the_ideal_inversion(ideal):
    GF, des = ideal
    assert des.d in GF and des.d1 == 2 and des.single.p_worst < 1 and des.double.p_worst < 1
    assert 0 < des.single.mu <= des.mu_bar / 2.0 * (1 + 1e-12)
    w = 2 * np.pi * des.speeds_hz * DT
    # the dominant pole over the range is the characteristic polynomial's largest root
    assert des.single.p_by_speed == pytest.approx([poly_pole(des.single.mu, x, des.d, des.d) for x in w], abs=1e-9)
    # mu_bar is the stability limit over the range: unstable somewhere at it, stable 0.5 % below it
    assert max(poly_pole(des.mu_bar, x, des.d, des.d) for x in w) >= 1.0
    assert max(poly_pole(des.mu_bar * 0.995, x, des.d, des.d) for x in w) < 1.0
    assert np.all(np.isfinite(des.mu_opt_w)) and np.all(des.p_opt_w < 1)


def test_no_gain_stabilises_the_sign_flipped_loop():
    """-z^-d: the root at z = 1 moves outward for every mu > 0 (z^{d+1} - z^d - mu = 0), the
    stage's safety gate (no stable gain with the margin) must refuse it."""
    with pytest.raises(ValueError, match="no delay admits a stable AFC gain"):
        design_iafc({3: delay(3, sign=-1.0)}, 5.0, 50.0, 3, DT, gain_margin=2.0, advance_samples=0)


def test_range_checks_and_curves(ideal):
    GF, des = ideal
    G = delay(1)  # any loop for the GAFC: z^-1 I with G_k = e^{-jw} I is the exact-gradient case
    chk = range_checks(G, delay(des.d - 1), GF[des.d], des, DT)
    assert chk.engage_hz == 0.0 and np.all(chk.p_low < 1)  # E = 0: stable down to DC
    assert chk.corollary4.min() > 0.99 and chk.corollary5_deg < 1e-6  # Corollary 4/5 with E = 0 (G F_R = z^-d)
    assert chk.p_gafc.max() < 1 and np.allclose(chk.p_gafc, gafc_pole_sweep(G, des.single.mu, des.speeds_hz, DT))
    cur = convergence_curves(GF, des, DT)
    for H in cur.diagonal.values():
        assert np.allclose(H, 1.0, atol=1e-9)  # G F_R z^d = I
    assert cur.locus_ideal == pytest.approx([dominant_pole(m, des.d, 1) for m in cur.mus])
    assert {dd for dd, _, _ in cur.by_delay} == set(GF)


def test_chirp_analysis_ideal(ideal):
    GF, des = ideal
    ch = chirp_analysis(GF[des.d], des.single.mu, des.d, des.speeds_hz, 50.0, 0.2, DT)
    T = np.pi / ch.eta * (1 if des.d % 2 == 0 else 2)
    assert ch.period_samples == pytest.approx(T) and ch.p_max - 1 == pytest.approx(np.log1p(des.single.mu) / T, rel=1e-6)
    # the printed law's frozen pole with the loop: the IAFC with the phase advance d / 2
    w = 2 * np.pi * des.speeds_hz * DT
    assert ch.p_model == pytest.approx([poly_pole(des.single.mu, x, des.d, des.d / 2) for x in w], abs=1e-9)
    assert ch.speed_hz.size == 2000 and ch.e_exact.size == 2000
