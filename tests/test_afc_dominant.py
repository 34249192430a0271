"""The dominant AFC pole's fast path (issue 19): eigenvalues without eigenvectors, then the
participation of the largest poles only, from the Schur complement of the loop
(:func:`ambdesign.afc.analysis._participation`), must pick the pole the full eigen-decomposition
picks (:func:`ambdesign.afc.analysis.afc_poles`: participation |v_i w_i| of every pole, V^-1)."""

import control as ct
import numpy as np
import pytest

import ambdesign.afc.analysis as A
from ambdesign.afc.analysis import afc_matrices, afc_poles, dominant_afc_pole, iafc_matrices, law_poles_by_speed

DT = 1e-4


def coupled_loop(d: int, seed: int = 3) -> ct.StateSpace:
    """A 4 x 4 loop G F_R ~ z^-d I with a first-order inversion error per channel, cross-coupling,
    and two lightly damped modes (poles at |z| = 0.9998 and 0.9995, above the AFC poles of a
    well-tuned gain: the fast path has to walk past them)."""
    rng = np.random.default_rng(seed)
    lag = ct.ss(ct.tf([0.7, 0.0], [1.0, -0.3], DT))
    z = ct.ss(ct.tf([1.0], [1.0] + [0.0] * d, DT))
    base = ct.append(*([lag * z] * 4))
    modes = []
    for r, f in ((0.9998, 800.0), (0.9995, 1900.0)):
        th = 2 * np.pi * f * DT
        Am = r * np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
        modes.append(ct.ss(Am, 1e-3 * rng.standard_normal((2, 4)), rng.standard_normal((4, 2)), np.zeros((4, 4)), DT))
    mix = ct.ss(np.zeros((0, 0)), np.zeros((0, 4)), np.zeros((4, 0)), np.eye(4) + 0.05 * rng.standard_normal((4, 4)), DT)
    return mix * base + modes[0] + modes[1]


def full(GF, K) -> float:
    return float(np.max(np.abs(afc_poles(GF, K))))


@pytest.mark.parametrize("d", [2, 5])
def test_fast_path_picks_the_full_decompositions_pole(d, monkeypatch):
    GF = coupled_loop(d)
    calls = []
    monkeypatch.setattr(A, "afc_poles", lambda *a: calls.append(1) or afc_poles(*a))
    walked = 0
    cases = [(mu, s, h) for mu in np.geomspace(0.002, 2.0, 9) for s in (20.0, 150.0, 480.0) for h in ((1,), (1, 2))]
    for mu, s, h in cases:
        K = iafc_matrices(mu, [2 * np.pi * k * s * DT for k in h], d, 4)
        p = dominant_afc_pole(GF, K)
        Acl_poles = np.abs(np.linalg.eigvals(np.block([[GF.A, GF.B @ K[2]], [K[1] @ GF.C, K[0] + K[1] @ GF.D @ K[2]]])))
        walked += p < Acl_poles.max() - 1e-12  # a larger non-AFC pole was passed over
        n0 = len(calls)
        assert p == pytest.approx(full(GF, K), rel=1e-12, abs=0)
        del calls[n0:]  # the reference's own call
    assert walked > len(cases) // 3  # the lightly damped modes do lie above the AFC poles
    assert len(calls) <= len(cases) // 10  # the fast path decided (the full decomposition a rare fallback)


def test_identical_channels_fall_back_to_the_full_decomposition(monkeypatch):
    """Four identical decoupled channels: every AFC pole is fourfold, its eigenvectors are not
    unique, and the fast path leaves the decision to afc_poles."""
    lag = ct.ss(ct.tf([0.7, 0.0], [1.0, -0.3], DT))
    GF = ct.append(*([lag * ct.ss(ct.tf([1.0], [1.0, 0.0, 0.0, 0.0], DT))] * 4))
    calls = []
    monkeypatch.setattr(A, "afc_poles", lambda *a: calls.append(1) or afc_poles(*a))
    K = iafc_matrices(0.05, [2 * np.pi * 100 * DT], 3, 4)
    p = dominant_afc_pole(GF, K)
    assert calls, "the fourfold pole must be decided by the full eigen-decomposition"
    assert p == full(GF, K)


def test_participation_matches_the_eigenvectors():
    """The Schur-complement participation of each of the largest poles against |v_i w_i| from
    numpy's eigenvectors and V^-1 (the definition in afc_poles)."""
    GF = coupled_loop(3)
    Ag, Bg, Cg, Dg = (np.asarray(x) for x in (GF.A, GF.B, GF.C, GF.D))
    Ak, Bk, Ck = iafc_matrices(0.05, [2 * np.pi * 300 * DT], 3, 4)
    ng = Ag.shape[0]
    Acl = np.block([[Ag, Bg @ Ck], [Bk @ Cg, Ak + Bk @ Dg @ Ck]])
    lam, V = np.linalg.eig(Acl)
    part = np.abs(V * np.linalg.inv(V).T)
    ratio = part[ng:].sum(axis=0) / part.sum(axis=0)
    schur = A._schur_of(Ag, Bg, Cg)
    top = [i for i in np.argsort(-np.abs(lam)) if lam[i].imag >= 0][:12]
    got = [A._participation(schur, Dg, Ak, Bk, Ck, lam[i]) for i in top]
    assert all(g is not None for g in got)
    assert np.allclose(got, ratio[top], atol=1e-6)
    assert max(ratio[top]) > 0.5 > min(ratio[top])  # both kinds of pole are among them


def test_law_poles_use_the_same_dominant_pole():
    """law_poles_by_speed (the comparison laws) through the fast path gives the full decomposition's
    pole; ``fastest`` (which needs every AFC pole) still uses afc_poles."""
    GF = coupled_loop(2)
    speeds = [30.0, 250.0]
    p = law_poles_by_speed(GF, "gafc", 0.02, speeds, DT)
    pf = law_poles_by_speed(GF, "gafc", 0.02, speeds, DT, fastest=True)
    assert np.array_equal(p, pf[:, 0])
    from ambdesign.lti import freqresp
    for s, ps in zip(speeds, p):
        Gk = freqresp(GF, [s], DT)[0]
        K = afc_matrices(0.02, [2 * np.pi * s * DT], [Gk.conj().T])
        assert ps == pytest.approx(full(GF, K), rel=1e-12, abs=0)
