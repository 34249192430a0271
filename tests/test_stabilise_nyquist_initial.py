"""The Nyquist consistency against the rig's own closed loop (issue 14 §1; zoo-s0-009/-010): the
LQGi fitted to the initial controller's loop is feasible where its loop on the sweep FRD follows
the loop the initial controller closed on the rig, even where the identified model lacks a mode
the sweep measured (its loop then departs from the model's by more than the bound, as K_init's
own does).  On a constructed rig -- the small plant of ``test_stabilise_initial`` plus a
lightly damped 2.2 kHz mode the design model does not have -- against independent references:
python-control's closed-loop poles with the rig plant (the Nyquist criterion's claim), and the
search without the rule (the fit refused, the design worse on the FRD than K_init)."""

import control as ct
import numpy as np
import pytest
import scipy.linalg as sla

from ambdesign.lti import freqresp
from ambdesign.numerics import closed_loop_radius
from ambdesign.recipe import LQGiSearch
from ambdesign.stabilise import search as S
from ambdesign.stabilise.robust import loop_reference, nyquist_consistency_deg, nyquist_initial_deg
from ambdesign.stabilise.tune import nyquist_points

from test_stabilise_initial import DT, SMALL, _plant

#: the unmodelled mode's input gain and the seed of its input and output vectors: K_init's own loop on
#: the rig departs from the model's by 58 deg (more than the 45 deg bound) while the rig's closed loop
#: with K_init is stable (|z| 0.9977); chosen so, on this constructed rig, from a scan of 3 frequencies,
#: 6 seeds and 3 gains (most such rigs K_init does not levitate, which is no case for the rule)
GAIN, SEED = 1e4, 6


def _rig():
    """(model, rig): the 4 x 4 plant and the same plant with a further mode (2.2 kHz, zeta 0.01)."""
    A, B, C, D = _plant(k=4)
    rng = np.random.default_rng(SEED)
    w, zeta = 2 * np.pi * 2200.0, 0.01
    Am = sla.expm(np.array([[0.0, 1.0], [-w * w, -2 * zeta * w]]) * DT)
    B2 = np.vstack([B, np.zeros((1, 4)), GAIN * rng.standard_normal((1, 4))])
    C2 = np.hstack([C, rng.standard_normal((4, 1)), np.zeros((4, 1))])
    return (A, B, C, D), (sla.block_diag(A, Am), B2, C2, D)


def _rho(P, K) -> float:
    """The closed loop's spectral radius by python-control (u = K e, e = -y)."""
    return float(np.abs(ct.feedback(ct.ss(*P, DT), K).poles()).max())


@pytest.fixture(scope="module")
def rig():
    """The design set on the model with the rig's sweep FRD, and K_init: the best design of a
    larger weight search on the model (as ``test_stabilise_initial``'s ``four``), which levitates
    the rig too."""
    model, P = _rig()
    f = np.geomspace(2.0, 0.499 / DT, 80)
    big, _ = S.search(S.DesignSet(model, DT, f, freqresp(model, f, DT), 0.0, 45.0),
                      LQGiSearch(n_random=150, n_polish=1, polish_evals=60, gain_tuning_steps=0, seed=7), 5.0,
                      target_db=1e3)
    K = big.lqgi.controller
    ds = S.DesignSet(model, DT, f, freqresp(P, f, DT), 0.0, 45.0)
    assert closed_loop_radius(P, K) < 1 and closed_loop_radius(model, K) < 1  # K_init levitates the rig
    assert nyquist_consistency_deg(ds.P_frd, ds.P_model_at_frd, freqresp(K, f, DT)) > 45  # the model's loop departs
    return ds, P, K


def test_the_rigs_loop_as_reference_against_closed_loop_poles(rig):
    """For K_init scaled by 0.3 .. 3: each one within the bound against K_init's loop on the rig
    has a stable closed loop with the rig (python-control), though the model's reference refuses
    all of them (the model lacks the mode), and every one unstable with the rig is refused; K_init
    itself is 0 deg from its own loop, and a K with one more unstable pole is refused outright (inf)."""
    ds, P, K = rig
    ref = loop_reference(ds.P_frd, ds.f_frd, ds.P_dense[0], ds.f_dense, K, DT)
    admitted = 0
    for a in (0.3, 0.5, 0.7, 0.8, 0.9, 0.95, 1.0, 1.05, 1.1, 1.2, 1.4, 2.0, 2.5, 3.0):
        Ka = a * K
        ny_i = nyquist_initial_deg(ref, Ka.A, freqresp(Ka, ds.f_frd, DT), freqresp(Ka, ref.f_out, DT), ds.P_frd)
        if a == 1.0:
            assert ny_i < 1e-9
        stable = _rho(P, Ka) < 1
        if ny_i <= 45:
            admitted += 1
            assert stable
            assert nyquist_consistency_deg(ds.P_frd, ds.P_model_at_frd, freqresp(Ka, ds.f_frd, DT)) > 45
        assert stable or ny_i > 45
    assert admitted >= 5  # 0.9 .. 1.2 (1.4: 64 deg)
    Ku = ct.append(K, ct.ss(1.01, 0.0, 0.0, 0.0, DT))  # one more unstable pole (not connected)
    Ku = ct.ss(Ku.A, Ku.B[:, :4], Ku.C[:4], Ku.D[:4, :4], DT)
    assert nyquist_initial_deg(ref, Ku.A, freqresp(Ku, ds.f_frd, DT), freqresp(Ku, ref.f_out, DT), ds.P_frd) == np.inf


def test_nyquist_points_against_the_reference_gradient(rig):
    """The tuning's Nyquist constraint against the rig's loop (``det_ref``): the phase of
    :func:`nyquist_initial_deg` at the sweep points, and its gradient in C_c against central
    finite differences."""
    ds, P, K = rig
    ref = loop_reference(ds.P_frd, ds.f_frd, ds.P_dense[0], ds.f_dense, K, DT)
    Ac, Bc, Cc = np.asarray(K.A), np.asarray(K.B), 1.1 * np.asarray(K.C)
    z = np.exp(2j * np.pi * ds.f_frd * DT)
    phi, (gA, gB, gC) = nyquist_points(Ac, Bc, Cc, ds.P_frd, None, z, det_ref=ref.det_frd)
    Kf = freqresp((Ac, Bc, Cc, np.zeros((4, 4))), ds.f_frd, DT)
    direct = np.degrees(np.angle(np.linalg.det(np.eye(4) + ds.P_frd @ Kf) / ref.det_frd))
    assert np.allclose(phi, direct, atol=1e-9)
    k = int(np.argmax(np.abs(phi)))
    E = np.zeros_like(Cc)
    E[1, 2] = h = 1e-6 * max(abs(Cc[1, 2]), 1e-3)
    fd = (nyquist_points(Ac, Bc, Cc + E, ds.P_frd[k:k + 1], None, z[k:k + 1], grad=False, det_ref=ref.det_frd[k:k + 1])[0]
          - nyquist_points(Ac, Bc, Cc - E, ds.P_frd[k:k + 1], None, z[k:k + 1], grad=False,
                           det_ref=ref.det_frd[k:k + 1])[0]) / (2 * h)
    assert gC[k][1, 2] == pytest.approx(fd[0], rel=1e-4, abs=1e-6 * np.abs(gC[k]).max())


@pytest.fixture(scope="module")
def searched(rig):
    """The small search given K_init, with the rule and without it (DesignSet.with_initial
    returning the model-only design set)."""
    ds, P, K = rig
    best, _ = S.search(ds, SMALL, 5.0, target_db=1e3, initial=K)
    mp = pytest.MonkeyPatch()
    mp.setattr(S.DesignSet, "with_initial", lambda self, K_init: self)
    try:
        without, _ = S.search(ds, SMALL, 5.0, target_db=1e3, initial=K)
    finally:
        mp.undo()
    return best, without


def test_search_fit_admitted_by_the_rigs_loop_is_not_worse_than_the_initial_controller(rig, searched):
    """With the rule the design is the fit (or its tuning), admitted by the rig's loop, no worse on
    the FRD than K_init and stable with the rig (python-control); without it the fit is refused by
    the model's loop and the design is worse on the FRD than K_init."""
    ds, P, K = rig
    best, without = searched
    init_db = S.axis_peak(ds.P_frd, freqresp(K, ds.f_frd, DT), ds.f_frd)["peak_axis_db"]
    assert best.rule in ("initial_fit", "initial_fit_tuning") and best.nyquist_rule == "initial"
    assert best.nyquist_deg > 45 and best.nyquist_initial_deg <= 45
    assert best.frd["peak_axis_db"] <= init_db + 1e-9 and best.relaxed != "initial"
    assert _rho(P, best.lqgi.controller) < 1
    assert without.rule in ("weights", "gain_tuning") and "departs from the model" in without.start_why
    assert without.frd["peak_axis_db"] > init_db + 1e-9 and without.relaxed == "initial"
