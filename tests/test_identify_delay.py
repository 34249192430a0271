"""identify keeps the one-sample computation delay (C B = 0) of an nk >= 2 realisation through the
reduction where balanced truncation leaves only a residue of it (rule
:data:`ambdesign.identify.reduce.DELAY_RULE`; zoo s0-003: |C B| 1.8e-3 of |C A B|)."""

import control as ct
import numpy as np
from scipy.linalg import block_diag

from ambdesign.identify.model import reduced, reduced_with_choice
from ambdesign.identify.reduce import DELAY_TOL, balanced_truncation_unstable, truncate_keeping_delay
from ambdesign.numerics import markov_ratio

DT = 1e-4


def _delayed_plant(weak_gain: float = 0.2):
    """G(z) = z^-1 H(z), realised as the ARX realisation does (y = the delay state, C B = 0
    exactly): H an unstable real pole at 150 Hz and modes at 50, 300, 1200 and 3000 Hz, the last
    with input gain ``weak_gain`` (its Hankel singular values are the ones truncation cuts)."""
    blocks, bs = [np.array([[np.exp(2 * np.pi * 150 * DT)]])], [np.array([[1.0]])]
    for f, zeta, g in [(50, 0.05, (1, 0.5)), (300, 0.02, (0.5, 1)), (1200, 0.01, (0.2, 0.1)),
                       (3000, 0.3, (weak_gain, weak_gain))]:
        w = 2 * np.pi * f
        p = np.exp((-zeta * w + 1j * w * np.sqrt(1 - zeta ** 2)) * DT)
        blocks.append(np.array([[p.real, -p.imag], [p.imag, p.real]]))
        bs.append(np.array([[g[0]], [g[1]]]))
    Ah, Bh = block_diag(*blocks), np.vstack(bs)
    Ch = np.hstack([[[1.0]]] + [np.array([[1.0, 0.0]])] * 4)
    n = Ah.shape[0]
    A = np.block([[Ah, np.zeros((n, 1))], [Ch, np.zeros((1, 1))]])
    return A, np.vstack([Bh, [[0.0]]]), np.hstack([np.zeros((1, n)), [[1.0]]]), np.zeros((1, 1))


def _hinf_error(G, Gr) -> float:
    w = np.linspace(1e-3, np.pi / DT, 4001)
    a, b = (ct.ss(*m, DT) for m in (G, Gr))
    return float(np.abs(a.frequency_response(w).frdata - b.frequency_response(w).frdata).max())


def test_truncation_leaves_a_residue_the_rule_restores_exactly():
    full = _delayed_plant()
    A, B, C, D = full
    assert not np.any(C @ B)  # the structural zero
    plain = balanced_truncation_unstable(*full, 8)
    ratio = markov_ratio(plain[0], plain[2], plain[1])
    assert 1e-5 < ratio < 1e-3  # what plain truncation leaves: a residue, not zero
    (Ar, Br, Cr, Dr), hsv, choice = reduced_with_choice(full, 8)
    assert (choice.structural, choice.taken) == (1, "delay_kept")
    assert choice.ratio == ratio
    assert Ar.shape == (8, 8)
    assert np.all(Cr @ Br == 0.0) and np.all(Dr == 0.0)  # C B = 0 exactly
    assert np.linalg.norm(Cr @ Ar @ Br) > 0.1 * np.linalg.norm(C @ A @ B)
    # the unstable pole is kept exactly
    np.testing.assert_allclose(np.abs(np.linalg.eigvals(Ar)).max(), np.exp(2 * np.pi * 150 * DT), rtol=1e-9)
    np.testing.assert_array_equal(hsv, plain[4])  # the order rule's Hankel singular values
    # independent reference: balanced truncation's bound on z G (|z| = 1: the same error on G)
    hsv_adv = balanced_truncation_unstable(A, B, C @ A, C @ B, 8 - 1)[4]
    err = _hinf_error(full, (Ar, Br, Cr, Dr))
    assert 0 < err <= 2 * np.sum(hsv_adv[6:]) * (1 + 1e-6)
    np.testing.assert_array_equal(reduced(full, 8)[0][0], Ar)


def test_plain_truncation_where_the_residue_is_not_small_or_cb_is_not_structural():
    full = _delayed_plant()
    for order in (5, 7):  # the truncation's C B is of the order of C A B: the rule does not fire
        plain = balanced_truncation_unstable(*full, order)
        assert markov_ratio(plain[0], plain[2], plain[1]) > DELAY_TOL
        *model, hsv, choice = truncate_keeping_delay(*full, order)
        assert choice.taken == "plain"
        for a, b in zip(model, plain[:4]):
            np.testing.assert_array_equal(a, b)
    A, B, C, D = full
    B2 = B.copy()
    B2[-1] = 1e-9  # C B = 1e-9: not structurally zero, plain truncation kept whatever the ratio
    *model, hsv, choice = truncate_keeping_delay(A, B2, C, D, 8)
    assert (choice.structural, choice.taken) == (0, "plain")
    unreduced = reduced_with_choice(full, None)[2]
    assert unreduced.taken == "not_reduced" and unreduced.metrics()["reduction_cb_cab_ratio"] is None
