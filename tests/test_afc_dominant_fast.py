"""The dominant AFC pole without the whole eigen-decomposition (issue 19): ``dominant_afc_pole``
(eigenvalues without vectors, the AFC participation of the largest modes by inverse iteration)
against ``dominant_afc_pole_eig`` (every mode's participation from numpy's eigenvectors, the
computation before it), on loops where the AFC mode is the largest, where larger loop modes come
first, where no mode is an AFC mode, and on the fall-back path."""

import control as ct
import numpy as np
import pytest

from ambdesign.afc import analysis as an

DT = 1e-4


def _loop(d: int, a: float, n: int = 4, seed: int = 0) -> ct.StateSpace:
    """z^-d (1 - a) / (1 - a z^-1) I_n mixed by a fixed random well-conditioned matrix (coupled channels)."""
    lag = ct.ss(ct.tf([1 - a, 0.0], [1.0, -a], DT))
    z = ct.ss(ct.tf([1.0], [1.0] + [0.0] * d, DT))
    L = ct.append(*([lag * z] * n))
    M = np.eye(n) + 0.2 * np.random.default_rng(seed).standard_normal((n, n))
    return ct.ss(L.A, L.B, M @ L.C, M @ L.D, DT)


def _with_slow_modes(GF: ct.StateSpace, poles) -> ct.StateSpace:
    """GF beside lightly coupled modes at ``poles`` (each a complex pole pair r e^{+-j th}), which the
    AFC modes do not dominate in |p|: the loop's largest modes are not AFC modes."""
    A, B, C, D = (np.asarray(x) for x in (GF.A, GF.B, GF.C, GF.D))
    blocks, Bs, Cs = [A], [B], [C]
    rng = np.random.default_rng(1)
    for r, th in poles:
        blocks.append(r * np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]]))
        Bs.append(1e-2 * rng.standard_normal((2, B.shape[1])))
        Cs.append(1e-2 * rng.standard_normal((C.shape[0], 2)))
    from scipy.linalg import block_diag

    return ct.ss(block_diag(*blocks), np.vstack(Bs), np.hstack(Cs), D, DT)


@pytest.mark.parametrize("d", [1, 3, 6])
@pytest.mark.parametrize("harm", [[1], [1, 2]])
def test_the_same_pole_as_the_eigen_decomposition(d, harm):
    GF = _loop(d, 0.3)
    worst = 0.0
    for mu in np.geomspace(1e-3, 2.0, 15):
        for s in (5.0, 120.0, 800.0, 3000.0):
            K = an.iafc_matrices(mu, [2 * np.pi * h * s * DT for h in harm], d, 4)
            a, b = an.dominant_afc_pole_eig(GF, K), an.dominant_afc_pole(GF, K)
            worst = max(worst, abs(a - b) / a)
    assert worst < 1e-11


def test_larger_loop_modes_come_first(monkeypatch):
    """Modes at |p| = 0.9995 and 0.999 (outside the AFC's at these gains) are tested and passed over."""
    GF = _with_slow_modes(_loop(2, 0.4), [(0.9995, 0.3), (0.999, 1.1)])
    tested = []
    orig = an._afc_participation
    monkeypatch.setattr(an, "_afc_participation", lambda A, lam, ng: tested.append(lam) or orig(A, lam, ng))
    for mu in (0.005, 0.02, 0.08):
        for s in (50.0, 400.0):
            K = an.iafc_matrices(mu, [2 * np.pi * s * DT], 2, 4)
            lam = np.linalg.eigvals(an.loop_matrix(an._abcd(GF), K))
            assert np.sort(np.abs(lam))[-1] > an.dominant_afc_pole_eig(GF, K)  # a larger mode that is not the AFC's
            # inverse iteration's eigenvalue vs LAPACK's with vectors: rounding times the modes' condition
            assert an.dominant_afc_pole(GF, K) == pytest.approx(an.dominant_afc_pole_eig(GF, K), rel=1e-11)
    assert max(abs(x) for x in tested) > 0.9989  # the slow modes were among those tested


def test_falls_back_to_the_eigen_decomposition(monkeypatch):
    """More than DOMINANT_CANDIDATES larger non-AFC modes: the eigenvectors of every mode decide."""
    GF = _with_slow_modes(_loop(1, 0.3), [(0.99999, 0.05 + 0.1 * k) for k in range(an.DOMINANT_CANDIDATES + 2)])
    K = an.iafc_matrices(0.01, [2 * np.pi * 200 * DT], 1, 4)
    calls = []
    orig = an._afc_poles_of
    monkeypatch.setattr(an, "_afc_poles_of", lambda A, ng: calls.append(1) or orig(A, ng))
    p = an.dominant_afc_pole(GF, K)
    assert calls == [1]
    assert p == an.dominant_afc_pole_eig(GF, K)


def test_no_afc_mode_gives_the_largest_pole():
    """Where no mode has AFC participation above one half, both give the largest |p| of the loop."""
    # a huge gain at a tone near Nyquist on a slow lag: the modes mix (largest AFC share 0.42, found by a
    # scan of delay, lag, gain and tone; the earlier d = 0, a = 0.3, mu = 50, 100 Hz case had an AFC mode)
    GF = _loop(1, 0.9, n=1)
    K = an.iafc_matrices(20.0, [2 * np.pi * 3000 * DT], 1, 1)
    A = an.loop_matrix(an._abcd(GF), K)
    lam, _, _, sel = an.afc_modes(A, GF.nstates)
    assert not np.any(sel)  # the case this test is about
    # eigenvalues with and without vectors: LAPACK rounding only (a few eps)
    assert an.dominant_afc_pole(GF, K) == pytest.approx(an.dominant_afc_pole_eig(GF, K), rel=1e-12)
    assert an.dominant_afc_pole(GF, K) == pytest.approx(np.abs(lam).max(), rel=1e-12)


def test_participation_is_that_of_the_eigenvectors():
    GF = _loop(3, 0.5)
    K = an.iafc_matrices(0.05, [2 * np.pi * 300 * DT], 3, 4)
    A = an.loop_matrix(an._abcd(GF), K)
    lam, V, Vinv, _ = an.afc_modes(A, GF.nstates)
    part = np.abs(V * Vinv.T)
    want = part[GF.nstates:].sum(axis=0) / part.sum(axis=0)
    got = np.array([an._afc_participation(A, complex(x), GF.nstates) for x in lam])
    assert np.max(np.abs(got - want)) < 1e-9


@pytest.mark.parametrize("n", [1, 4])
@pytest.mark.parametrize("ws", [[0.1], [0.2, 0.4], [0.1, 0.2, 0.3]])
def test_the_builders_are_the_kron_forms(n, ws):
    """iafc_matrices and afc_matrices, written without kron / block_diag (issue 19), give the entries of
    the kron forms (equal arrays), and loop_matrix those of np.block."""
    from scipy.linalg import block_diag

    mu, d, m, e = 0.037, 7, len(ws), np.eye(n)
    a, c, b = np.zeros((2 * m, 2 * m)), np.zeros(2 * m), np.zeros(2 * m)
    for k, wk in enumerate(ws):
        a[2 * k, 2 * k], a[2 * k, 2 * k + 1], a[2 * k + 1, 2 * k] = 2 * np.cos(wk), -1.0, 1.0
        c[2 * k], c[2 * k + 1] = -mu * np.cos(wk * (d + 1)), mu * np.cos(wk * d)
    b[0::2] = 1.0
    A, B, C = an.iafc_matrices(mu, ws, d, n)
    assert np.array_equal(A, np.kron(e, a)) and np.array_equal(B, np.kron(e, b[:, None]))
    assert np.array_equal(C, np.kron(e, c[None, :]))
    rng = np.random.default_rng(0)
    GP = [rng.standard_normal((n, n)) + 1j * rng.standard_normal((n, n)) for _ in ws]
    As, Bs, Cs = [], [], []
    for wk, P in zip(ws, GP):
        N1 = P.real * np.cos(wk) - P.imag * np.sin(wk)
        As.append(np.kron(e, np.array([[2 * np.cos(wk), -1.0], [1.0, 0.0]])))
        Bs.append(np.kron(e, np.array([[1.0], [0.0]])))
        Ck = np.zeros((n, 2 * n))
        Ck[:, 0::2], Ck[:, 1::2] = -mu * N1, mu * P.real
        Cs.append(Ck)
    A2, B2, C2 = an.afc_matrices(mu, ws, GP)
    assert np.array_equal(A2, block_diag(*As)) and np.array_equal(B2, np.vstack(Bs)) and np.array_equal(C2, np.hstack(Cs))
    G = _loop(2, 0.3, n=n)
    P = an._abcd(G)
    want = np.block([[P[0], P[1] @ C], [B @ P[2], A + B @ P[3] @ C]])
    assert np.array_equal(an.loop_matrix(P, (A, B, C)), want)
