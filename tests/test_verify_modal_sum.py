"""verify.afc_scenarios.modal_sum (issue 19): the free response sum_i W_i lam_i^k by blocks of
powers, against the direct powers and against a long-double reference."""

import numpy as np
import pytest

from ambdesign.verify.afc_scenarios import modal_sum


def _modes(m, rng):
    # a closed loop's modes: conjugate pairs inside the unit circle near it, one real, one exactly zero
    # (a pure delay), one slightly outside (an unstable prediction, which verify still fits)
    half = (m - 3) // 2
    z = rng.uniform(0.95, 0.9999, half) * np.exp(1j * rng.uniform(0.01, 3.1, half))
    return np.concatenate([z, z.conj(), [0.97, 0.0, 1.0005]])


def _reference(W, lam, n):
    """sum_i W_i lam_i^k in long double, the powers by repeated multiplication (no pow)."""
    Wl, ll = W.astype(np.clongdouble), lam.astype(np.clongdouble)
    p = np.ones_like(ll)
    out = np.empty((n, W.shape[0]), np.longdouble)
    for k in range(n):
        out[k] = (Wl @ p).real
        p = p * ll
    return out


@pytest.mark.parametrize("n", [0, 1, 2, 7, 100, 1001, 9000])
def test_modal_sum_matches_the_direct_powers(n):
    rng = np.random.default_rng(n)
    lam = _modes(41, rng)
    V = rng.normal(size=(4, lam.size)) + 1j * rng.normal(size=(4, lam.size))
    direct = (V @ (lam[:, None] ** np.arange(n)[None, :])).real.T
    got = modal_sum(V, lam, n)
    assert got.shape == (n, 4)
    if n == 0:
        return
    scale = np.abs(V).sum(axis=1).max() * 1.0005 ** max(n, 1)
    # measured: 1.1e-16 of the scale at n = 9000 (the two round the powers differently)
    assert np.abs(got - direct).max() <= 1e-14 * scale


def test_modal_sum_against_a_long_double_reference():
    rng = np.random.default_rng(1)
    n = 3000
    lam = _modes(61, rng)
    V = rng.normal(size=(4, lam.size)) + 1j * rng.normal(size=(4, lam.size))
    ref = _reference(V, lam, n)
    scale = float(np.abs(ref).max())
    err_blocks = float(np.abs(modal_sum(V, lam, n) - ref).max()) / scale
    err_direct = float(np.abs((V @ (lam[:, None] ** np.arange(n)[None, :])).real.T - ref).max()) / scale
    # both at rounding level; the blocks no worse than a few times the direct powers
    # (measured 5.1e-15 and 7.0e-15: the blocks are the closer here)
    assert err_blocks < 2e-14  # measured 5.1e-15
    assert err_blocks <= 4 * max(err_direct, 1e-16)
