"""Step 3 of the identification order rule (ambdesign/identify/order.py, ``sweep_checked_modes``):
a lightly damped pole above the sweep's highest frequency on the negative real axis (at the
Nyquist frequency) is dropped from the cut unless the bounds need it; other modes above the
sweep are listed as unchecked.  The modal truncation is checked against an eigendecomposition's
partial fractions, the mode tests against hand-computed poles, the rule against open-loop
records in which the pole is or is not visible."""

import control as ct
import numpy as np
import pytest

from ambdesign.identify import order as rule
from ambdesign.identify.model import reduced
from ambdesign.lti import freqresp

DT = 1e-4


def _pair(f_hz, zeta):
    """The discrete poles exp(s dt) of a continuous pair at f_hz with damping zeta, as a real 2x2 block."""
    w = 2 * np.pi * f_hz
    z = np.exp((-zeta * w + 1j * w * np.sqrt(1 - zeta ** 2)) * DT)
    return np.array([[z.real, z.imag], [-z.imag, z.real]])


def _modal_model(blocks, scales, seed=0):
    """A stable 4x4 model: block-diagonal A of ``blocks`` in a random basis, each block's input
    and output matrices scaled by ``scales`` (its residue scale)."""
    rng = np.random.default_rng(seed)
    n = sum(b.shape[0] for b in blocks)
    A = np.zeros((n, n))
    B = np.zeros((n, 4))
    C = np.zeros((4, n))
    i = 0
    for b, s in zip(blocks, scales):
        k = b.shape[0]
        A[i:i + k, i:i + k] = b
        B[i:i + k] = np.sqrt(s) * rng.standard_normal((k, 4))
        C[:, i:i + k] = np.sqrt(s) * rng.standard_normal((4, k))
        i += k
    T = rng.standard_normal((n, n)) + 3 * np.eye(n)
    Ti = np.linalg.inv(T)
    return Ti @ A @ T, Ti @ B, C @ T, np.zeros((4, 4))


def _partial_fractions(model, f_hz, keep):
    """sum over the eigenvalues lambda_i marked by ``keep`` of c_i b_i^T / (z - lambda_i) + D,
    from the eigendecomposition A = V diag(lambda) V^-1 (no Schur form, no Sylvester equation)."""
    A, B, C, D = model
    lam, V = np.linalg.eig(A)
    Cv, Bv = C @ V, np.linalg.solve(V, B)
    z = np.exp(2j * np.pi * np.asarray(f_hz) * DT)
    out = np.zeros((len(z), 4, 4), complex) + D
    for i in np.flatnonzero(keep(lam)):
        out += np.outer(Cv[:, i], Bv[i])[None] / (z - lam[i])[:, None, None]
    return out


def _kept(lam):
    """The eigenvalues drop_modes keeps, by the rule written out: not (stable, real and negative,
    |ln z| / (2 pi dt) > 3000 Hz and damping < 0.05)."""
    s = np.log(lam.astype(complex)) / DT
    nyq = (np.abs(lam.imag) <= 1e-12) & (lam.real < 0)
    return ~((np.abs(lam) < 1) & nyq & (np.abs(s) / (2 * np.pi) > 3000.0) & (-s.real / np.abs(s) < 0.05))


def test_unchecked_modes_against_hand_computed_poles():
    """Marked: a light pair above f_top and a negative real pole (a mode at Nyquist, zeta 0.034);
    not marked: a light pair below f_top, a well damped pair above it, a fast positive real pole,
    an unstable pair above it."""
    z_nyq = -0.9  # s = (ln 0.9 + j pi) / dt: |s| / 2 pi = 5002.8 Hz, zeta = 0.1054 / |ln 0.9 + j pi| = 0.0335
    blocks = [_pair(4000.0, 0.01), _pair(2000.0, 0.01), _pair(4000.0, 0.2), np.array([[0.1]]), np.array([[z_nyq]]),
              1.02 * _pair(3500.0, 0.0)]
    A = np.zeros((10, 10))
    i = 0
    for b in blocks:
        A[i:i + b.shape[0], i:i + b.shape[0]] = b
        i += b.shape[0]
    mark = rule.unchecked_modes(A, DT, 3000.0)
    lam = np.linalg.eigvals(A)
    marked = np.sort_complex(lam[mark])
    expect = np.sort_complex(np.concatenate([np.linalg.eigvals(_pair(4000.0, 0.01)), [z_nyq]]))
    np.testing.assert_allclose(marked, expect, atol=1e-12)
    # of those, only the negative real pole is a Nyquist pole (the one step 3 drops)
    np.testing.assert_allclose(lam[rule.nyquist_poles(A, DT, 3000.0)], [z_nyq], atol=1e-12)
    # the damping bound is strict at zeta_max: the negative real pole's 0.0335 is in at 0.034, out at 0.033
    assert rule.unchecked_modes(np.array([[z_nyq]]), DT, 3000.0, zeta_max=0.034)[0]
    assert not rule.unchecked_modes(np.array([[z_nyq]]), DT, 3000.0, zeta_max=0.033)[0]


def test_drop_modes_is_the_partial_fraction_sum_of_the_kept_modes():
    """The modal truncation's response equals the eigendecomposition's partial fractions over the
    kept eigenvalues to 1e-9 relative (a 13-state model in a random basis), its eigenvalues are
    the kept ones, D is unchanged, and a model without such a mode comes back as it is."""
    m = _modal_model([_pair(300.0, 0.05), _pair(1200.0, 0.01), _pair(4500.0, 0.01), _pair(2800.0, 0.02),
                      np.array([[-0.9]]), np.array([[-0.95]]), np.array([[0.3]]), _pair(4200.0, 0.3)],
                     [1, 1, 1, 1, 1, 1, 1, 1])
    md, f = rule.drop_modes(m, DT, 3000.0)
    np.testing.assert_allclose(f, np.sort(np.abs(np.log(np.array([-0.9, -0.95]) + 0j)) / (2 * np.pi * DT)), rtol=1e-9)
    assert md[0].shape == (11, 11)  # the 4.5 kHz pair is unchecked too, but complex: kept
    np.testing.assert_array_equal(md[3], m[3])
    fg = np.geomspace(10.0, 4990.0, 300)
    ref = _partial_fractions(m, fg, _kept)
    H = freqresp(md, fg, DT)
    assert np.max(np.abs(H - ref)) / np.max(np.abs(ref)) < 1e-9
    lam = np.linalg.eigvals(m[0])
    kept = lam[_kept(lam)]
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(md[0])), np.sort_complex(kept), atol=1e-9)
    m2 = _modal_model([_pair(300.0, 0.05), _pair(1200.0, 0.01)], [1, 1])
    same, f2 = rule.drop_modes(m2, DT, 3000.0)
    assert len(f2) == 0 and all(np.array_equal(a, b) for a, b in zip(same, m2))


def _open_loop_data(true_model, f_top_hz=3000.0, seed=3, lowpass_hz=None):
    """Data for the scores: a zero controller (open loop), a white validation excitation (it
    reaches the Nyquist frequency, the sweep does not; ``lowpass_hz``: through a 6th-order
    Butterworth low-pass, as a PRBS's spectrum falls towards its clock), the validation output
    of ``true_model`` plus a little noise, and the exact FRD of ``true_model`` on a sweep up to
    ``f_top_hz``."""
    from scipy.signal import butter, lfilter

    rng = np.random.default_rng(seed)
    exc = rng.standard_normal((4000, 4))
    if lowpass_hz is not None:
        exc = lfilter(*butter(6, lowpass_hz * 2 * DT), exc, axis=0)
    y = ct.forced_response(ct.ss(*true_model, DT), U=exc.T).outputs.T + 1e-4 * rng.standard_normal((4000, 4))
    f = np.geomspace(10.0, f_top_hz, 60)
    K = ct.ss(np.zeros((1, 1)), np.zeros((1, 4)), np.zeros((4, 1)), np.zeros((4, 4)), DT)
    return rule.Data(K, exc, y, f, freqresp(true_model, f, DT), (10.0, 2500.0), DT)


NYQ = np.array([[-0.95, 0.0], [0.0, -0.93]])  # two real poles at the Nyquist frequency (zeta 0.016 and 0.023)
F_NYQ = np.sort(np.abs(np.log(np.array([-0.95, -0.93]) + 0j)) / (2 * np.pi * DT))


@pytest.mark.parametrize("scale,dropped", [(1e-4, True), (1.0, False)])
def test_the_pole_is_dropped_unless_the_validation_fit_needs_it(scale, dropped):
    """Two real poles at -0.95 and -0.93 (at the Nyquist frequency, above a 3 kHz sweep): with a
    residue 1e-4 of the others' the model without them still meets the bounds (a fit 5 points
    below the model's own) and they are dropped; with an equal residue the white validation
    record needs them (the fit without them falls below the bound) and they are kept and
    reported as unchecked.  Brute force: the fit of the model without them, from drop_modes,
    against the bound."""
    m = _modal_model([_pair(300.0, 0.05), _pair(1200.0, 0.02), NYQ], [1.0, 1.0, scale])
    d = _open_loop_data(m)
    s_full = rule.score(m, 3, 3, d)
    bounds = rule.Bounds(s_full.fit_worst - 5.0, np.inf, None)
    s, f_dropped, f_kept = rule._checked_cut(m, 3, 3, d, bounds, rule.UNCHECKED_ZETA_MAX)
    fit_without = rule.score(rule.drop_modes(m, DT, 3000.0)[0], 3, 3, d).fit_worst
    assert (fit_without >= bounds.fit_min) == dropped
    if dropped:
        np.testing.assert_allclose(f_dropped, F_NYQ, rtol=1e-9)
        assert len(f_kept) == 0 and s.n_states == 4 and s.states_dropped == 2
    else:
        np.testing.assert_allclose(f_kept, F_NYQ, rtol=1e-9)
        assert len(f_dropped) == 0 and s.n_states == 6 and s.states_dropped == 0
        assert s.fit_worst == s_full.fit_worst
    # step 3 off: the cut scored as it is
    s_off, a, b = rule._checked_cut(m, 3, 3, d, bounds, None)
    assert s_off.n_states == 6 and len(a) == len(b) == 0 and s_off.fit_worst == s_full.fit_worst


def test_a_complex_mode_above_the_sweep_is_kept_and_listed():
    """A 4.5 kHz pair (zeta 0.01) above a 3 kHz sweep, with a residue the record does not need:
    complex, so possibly a mode the PRBS excited, it stays in the cut and is listed unchecked."""
    m = _modal_model([_pair(300.0, 0.05), _pair(1200.0, 0.02), _pair(4500.0, 0.01)], [1.0, 1.0, 1e-4])
    d = _open_loop_data(m)
    bounds = rule.Bounds(rule.score(m, 3, 3, d).fit_worst - 5.0, np.inf, None)
    s, f_dropped, f_kept = rule._checked_cut(m, 3, 3, d, bounds, rule.UNCHECKED_ZETA_MAX)
    assert len(f_dropped) == 0 and s.n_states == 6 and s.states_dropped == 0
    np.testing.assert_allclose(f_kept, [4500.0, 4500.0], rtol=1e-6)


def test_choose_order_drops_the_poles_and_reduced_reproduces_the_model():
    """choose_order on a model whose two Nyquist poles (-0.9995, -0.999) have the largest Hankel
    singular values, so that every cut holding the modes the record needs holds them too, while
    their residue (a tenth of the others') and the validation excitation, low-passed at 800 Hz,
    leave them unseen by the record: the 6-state cut is chosen with them dropped (4 states,
    within the fit bound) and the mode filter stated, and ``reduced`` with that filter gives
    exactly the model that was scored, with no Nyquist pole left.  With step 3 off the same cut
    keeps them.  A fourth, weak mode at 2 kHz keeps the 6-state cut below the full realisation."""
    nyq = np.array([[-0.9995, 0.0], [0.0, -0.999]])
    m = _modal_model([_pair(300.0, 0.05), _pair(1200.0, 0.02), nyq, _pair(2000.0, 0.05)],
                     [1.0, 1.0, 0.1, 1e-3], seed=5)
    d = _open_loop_data(m, lowpass_hz=800.0)
    s_full = rule.score(m, 3, 3, d)
    bounds = rule.Bounds(s_full.fit_worst - 5.0, np.inf, None)
    oc = rule.choose_order(m, 3, 3, d, bounds, 1.1)
    assert oc.cuts[-1] == 6 and oc.order == 6 and oc.mode_filter is not None
    assert oc.f_top_hz == pytest.approx(3000.0) and len(oc.unchecked_kept_hz) == 0
    np.testing.assert_allclose(oc.dropped_hz, np.sort(np.abs(np.log(np.array([-0.9995, -0.999]) + 0j))) / (2 * np.pi * DT),
                               rtol=1e-6)
    assert [(s.n_states, s.states_dropped) for s in oc.scores][-1] == (4, 2) and oc.admissible[-1]
    assert not any(oc.admissible[:-1])
    model, _ = reduced(m, oc.order, oc.mode_filter)
    assert model[0].shape[0] == 4 and not rule.nyquist_poles(model[0], DT, 3000.0).any()
    assert rule.score(model, 3, 3, d).fit_worst == oc.scores[-1].fit_worst >= bounds.fit_min
    off = rule.choose_order(m, 3, 3, d, bounds, 1.1, zeta_max=None)
    assert off.order == 6 and off.mode_filter is None and len(off.dropped_hz) == 0
    assert rule.nyquist_poles(reduced(m, off.order)[0][0], DT, 3000.0).sum() == 2


def test_the_recipe_key_sets_step_3():
    """identify.unchecked_mode_zeta_max reaches the rule (model.unchecked_zeta_max, which the stage
    passes to select_orders) and the stage's metrics: the default is the rule's 0.05, a number
    replaces it, None switches step 3 off and the artefact says so ("off", no step-3 figures)."""
    from ambdesign.identify.model import unchecked_zeta_max
    from ambdesign.recipe import IdentifySpec
    from ambdesign.stages.identify import _mode_rule_metrics

    assert unchecked_zeta_max(IdentifySpec()) == rule.UNCHECKED_ZETA_MAX == 0.05
    assert unchecked_zeta_max(IdentifySpec(unchecked_mode_zeta_max=0.02)) == 0.02
    assert unchecked_zeta_max(IdentifySpec(unchecked_mode_zeta_max=None)) is None
    assert _mode_rule_metrics(IdentifySpec(unchecked_mode_zeta_max=None), None) == {"order_mode_rule": "off"}
    with pytest.raises(Exception, match="unchecked_mode_zeta_max"):
        IdentifySpec(unchecked_mode_zeta_max=1.5)
