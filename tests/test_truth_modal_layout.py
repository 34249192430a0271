"""The modal table's record in the kernel's layout (issue 19: block coordinates ordered by kind of
row, 2x2 coefficients by kind, the larger blocks dense and transposed, R divided by h) against
the dense whole-rotor propagator of the same speed (an independent matrix exponential, as
truth.gyro_table computes it): T E T^-1, T G T^-1 [0; I] and T R T^-1 [0; I] rebuilt from the
record agree with it to 1e-12 relative, and E, G, R have the block pattern the kernel assumes."""

import numpy as np
import pytest
import scipy.linalg as sla

from ambdesign.bench import truth
from ambdesign.bench.spindle import build_spindle
from ambdesign.recipe import BenchPlant

H = 1e-4 / 4


def _dense(sp, speed_hz, h):
    """[Phi | Gamma0 | Gamma1] of x' = A_m(Omega) x + [0; I] (F0 + F1 t) over h (gyro_table's)."""
    nm = sp.nm
    n2 = 2 * nm
    w, z = np.tile(sp.w, 2), np.tile(sp.zeta, 2)
    M = np.zeros((2 * n2, 2 * n2))
    M[:nm, nm:n2] = np.eye(nm)
    M[nm:n2, :nm] = -np.diag(w**2)
    M[nm:n2, nm:n2] = -np.diag(2 * z * w) - 2 * np.pi * speed_hz * sp.Gm
    M[nm:n2, n2 : n2 + nm] = np.eye(nm)
    M[n2 : n2 + nm, n2 + nm :] = np.eye(nm)
    X = sla.expm(M * h)
    return X[:n2, :n2], X[:n2, n2 : n2 + nm], X[:n2, n2 + nm :]


def _record(table, n2, k):
    """E, G, R (n2 x n2, the table's order of the block coordinates), T, T^-1 and the block counts
    of grid speed k, rebuilt from the record as the kernel reads it."""
    nrmax, per = int(table[2]), int(table[3])
    rec = table[4 + k * per : 4 + (k + 1) * per]
    L = truth._modal_layout(n2, nrmax)
    get = lambda key: rec[L[key][0] : L[key][0] + L[key][1]]  # noqa: E731
    npair, nr = int(get("np")[0]), int(get("nr")[0])
    half = n2 // 2
    PP = get("PP").reshape(12, half)[:, :npair]
    E, G, R = np.zeros((n2, n2)), np.zeros((n2, n2)), np.zeros((n2, n2))
    a, b = np.arange(npair), npair + np.arange(npair)  # first and second rows of the 2x2 blocks
    for M, (c0, c1, c2, c3), scale in ((E, (0, 1, 6, 7), 1.0), (G, (2, 3, 8, 9), 1.0), (R, (4, 5, 10, 11), H)):
        M[a, a], M[a, b], M[b, a], M[b, b] = PP[c0] * scale, PP[c1] * scale, PP[c2] * scale, PP[c3] * scale
    p2 = 2 * npair
    for M, key, scale in ((E, "ER", 1.0), (G, "GR", 1.0), (R, "RR", H)):
        M[p2:, p2:] = get(key).reshape(nrmax, nrmax)[:nr, :nr].T * scale  # stored transposed, R / h
    return E, G, R, get("T").reshape(n2, n2), get("Ti").reshape(n2, n2), npair, nr


@pytest.mark.parametrize("speed_hz", [0.0, 2.0, 252.0, 500.0])
def test_record_is_the_dense_propagator(speed_hz):
    sp = build_spindle(BenchPlant())
    nm, n2 = sp.nm, 2 * sp.nm
    table = truth.modal_table(sp, H, 500.0)
    E, G, R, T, Ti, npair, nr = _record(table, n2, int(round(speed_hz / 2.0)))
    assert 2 * npair + nr == n2 and npair >= 1
    Phi, G0, G1 = _dense(sp, speed_hz, H)
    for got, ref in ((T @ E @ Ti, Phi), (T @ G @ Ti[:, nm:], G0), (T @ R @ Ti[:, nm:], G1)):
        assert np.abs(got - ref).max() <= 1e-12 * np.abs(ref).max()


def test_record_block_pattern():
    """E couples a 2x2 block's first row k only with k and npair + k, the larger blocks only among
    the last nr rows: what the kernel's loops compute and nothing else."""
    sp = build_spindle(BenchPlant())
    n2 = 2 * sp.nm
    table = truth.modal_table(sp, H, 500.0)
    E, G, R, _, _, npair, nr = _record(table, n2, 250)
    mask = np.zeros((n2, n2), bool)
    k = np.arange(npair)
    for i, j in ((k, k), (k, npair + k), (npair + k, k), (npair + k, npair + k)):
        mask[i, j] = True
    mask[2 * npair :, 2 * npair :] = True
    for M in (E, G, R):
        assert np.abs(M[~mask]).max() == 0.0
        assert np.abs(M[mask]).max() > 0.0


def test_kernel_order_is_a_permutation():
    blocks = [(0, 2), (2, 2), (4, 8), (12, 2), (14, 1)]
    perm = truth._kernel_order(blocks)
    assert perm.tolist() == [0, 2, 12, 1, 3, 13, 4, 5, 6, 7, 8, 9, 10, 11, 14]
    assert sorted(perm.tolist()) == list(range(15))
