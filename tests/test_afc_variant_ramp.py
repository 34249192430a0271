"""The ramp measure of the spin scenarios (issue 18: spin_250hz_tones' 1x ramp reduction on the
bench variant): the 1x ridge fitted jointly with the window's constant (ambdesign.afc.sim.
synchronous_track_dc), against the single-bin DFT's closed-form leakage and a brute-force
least-squares fit."""

import numpy as np
import pytest

from ambdesign.afc.sim import synchronous_track, synchronous_track_dc


@pytest.mark.parametrize("f_hz", [27.5, 61.3, 137.0, 250.0])
def test_constant_is_not_read_as_1x(f_hz):
    """A constant c in a 50 ms window of P = 0.05 f periods: the DFT reads 2|c| |sin(pi P) / (N sin(pi P / N))|
    (the Dirichlet kernel, N = 500), the joint fit reads 0; a tone under the constant is read exactly by the fit."""
    dt, win, n = 1e-4, 500, 5000
    ang = 2 * np.pi * f_hz * dt * np.arange(n)
    c, a = 0.33, 0.012
    x = np.c_[np.full(n, c), c + a * np.sin(ang + 0.7)]
    old, new = synchronous_track(x, ang, 1, win), synchronous_track_dc(x, ang, 1, win)
    P = f_hz * win * dt
    leak = 2 * c * abs(np.sin(np.pi * P) / (win * np.sin(np.pi * P / win)))
    assert np.allclose(old[:, 0], leak, rtol=1e-9)
    assert np.abs(new[:, 0]).max() < 1e-12
    assert np.allclose(new[:, 1], a, rtol=1e-9)


def test_joint_fit_against_lstsq():
    """The vectorised fit equals numpy's lstsq window by window on a chirp with noise, a constant and a 2x tone."""
    rng = np.random.default_rng(3)
    dt, win = 1e-4, 500
    t = np.arange(20 * win) * dt
    ang = 2 * np.pi * (20 * t + 40 * t ** 2)
    x = 0.2 + 0.05 * np.cos(ang - 0.3) + 0.02 * np.sin(2 * ang) + 0.01 * rng.standard_normal(len(t))
    x = np.c_[x, -x]
    for h in (1, 2):
        got = synchronous_track_dc(x, ang, h, win)
        for k in range(len(got)):
            sl = slice(k * win, (k + 1) * win)
            R = np.c_[np.ones(win), np.cos(h * ang[sl]), np.sin(h * ang[sl])]
            coef = np.linalg.lstsq(R, x[sl], rcond=None)[0]
            assert np.allclose(got[k], np.hypot(coef[1], coef[2]), rtol=1e-9, atol=1e-14)
