"""LQGi (ch. 2.1, Fig. 6.1, eqs. 6.3/6.4) against python-control, closed-loop maps against the
interconnection, robustness figures against closed forms, and the safety gate."""

import control as ct
import numpy as np
import pytest
import scipy.linalg as sla

from ambdesign import pipeline
from ambdesign.artefact import read_artefact
from ambdesign.errors import GateError
from ambdesign.lti import freqresp
from ambdesign.recipe import load_recipe
from ambdesign.stabilise.lqgi import design_lqgi
from ambdesign.stabilise.robust import nyquist_consistency_deg, sensitivity_figures, shift_modes
from conftest import SMALL, write_recipe

DT = 1e-4


@pytest.fixture(scope="module")
def model(small_chain):
    _, out = small_chain
    m = read_artefact(out / "identify.h5").systems["model"]
    return m.A, m.B, m.C, m.D


W = dict(q_y=[1, 1, 2, 2], q_i=1e-3, r_u=[1e4, 1e4, 3e3, 3e3], w_u=0.5, v_y=2.0, w_state=1e-6, q_dy=10.0)


def test_gains_against_python_control(model):
    A, B, C, D = model
    L = design_lqgi(A, B, C, DT, **W)
    n, p = A.shape[0], C.shape[0]
    Aa = np.block([[A, np.zeros((n, p))], [-C, np.eye(p)]])
    Ba = np.vstack([B, np.zeros((p, 4))])
    Cv = C @ (A - np.eye(n))
    Q = sla.block_diag(C.T @ np.diag(W["q_y"]) @ C + W["q_dy"] * Cv.T @ Cv + 2e-9 * np.eye(n), W["q_i"] * np.eye(p))
    K, _, _ = ct.dlqr(Aa, Ba, (Q + Q.T) / 2, np.diag(W["r_u"]))
    np.testing.assert_allclose(np.hstack([L.K0, L.Ki]), K, rtol=1e-6, atol=1e-9 * np.abs(K).max())
    Wn = W["w_u"] * B @ B.T + W["w_state"] * np.eye(n)
    Lk, _, _ = ct.dlqe(A, np.eye(n), C, (Wn + Wn.T) / 2, W["v_y"] * np.eye(p))
    np.testing.assert_allclose(L.L0, Lk, rtol=1e-6, atol=1e-9 * np.abs(Lk).max())


def test_closed_loop_maps_against_interconnection(model):
    A, B, C, D = model
    L = design_lqgi(A, B, C, DT, **W)
    n, p = A.shape[0], C.shape[0]
    f = np.array([3.0, 30.0, 300.0, 1500.0])
    # eq. 6.4: r2 at the plant input, controller on e = -y
    P = ct.ss(A, B, C, D, DT)
    K = L.controller
    Gyr2 = ct.feedback(P, K)  # y = P (r2 + K(-y))
    Gur2 = ct.feedback(ct.ss([], [], [], np.eye(4), DT), K * P)  # u_total = r2 + K(-y)
    G2 = L.maps_r2()
    np.testing.assert_allclose(freqresp(G2, f, DT)[:, 4:], freqresp(Gyr2, f, DT), rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(freqresp(G2, f, DT)[:, :4], freqresp(Gur2, f, DT), rtol=1e-7, atol=1e-12)
    # eq. 6.3: r1 enters the integrators only; the full observer-based loop gives the same maps
    Ac, Bc, Cc = K.A, K.B, K.C
    Br1 = np.vstack([np.zeros((n, p)), np.eye(p)])
    Acl = np.block([[A, B @ Cc], [-Bc @ C, Ac]])  # controller input e = -y
    Bcl = np.vstack([np.zeros((n, p)), Br1])
    Ccl = np.vstack([np.hstack([np.zeros((4, n)), Cc]), np.hstack([C, np.zeros((p, n + p))])])
    full = ct.ss(Acl, Bcl, Ccl, np.zeros((8, p)), DT)
    np.testing.assert_allclose(freqresp(L.maps_r1(), f, DT), freqresp(full, f, DT), rtol=1e-7, atol=1e-12)


def test_sensitivity_figures_siso_closed_forms():
    # SISO loop L = k z^-1 / (1 - 0.5 z^-1): S = 1/(1+L), disk margin vs python-control
    P = ct.ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], DT)
    K = ct.ss([], [], [], [[0.4]], DT)
    f = np.linspace(1, 4999, 4000)
    fig = sensitivity_figures(freqresp(P, f, DT), freqresp(K, f, DT), f)
    z = np.exp(2j * np.pi * f * DT)
    S = 1 / (1 + 0.4 / (z - 0.5))
    assert fig["peak_axis_db"] == pytest.approx(20 * np.log10(np.abs(S).max()), abs=1e-9)
    dm = ct.disk_margins(P * K, 2 * np.pi * f * DT / DT, skew=0.0)
    assert fig["disk_alpha"][0] == pytest.approx(float(np.min(dm[0])), rel=1e-6)


def test_shift_modes_moves_frequencies(model):
    A, B, C, D = model
    As = shift_modes(A, B, C, D, DT, 0.1)[0]
    def modes(M):
        s = np.log(np.linalg.eigvals(M).astype(complex)) / DT
        f = np.abs(s) / (2 * np.pi)
        return np.sort(f[(s.imag > 0) & (-s.real / np.abs(s) < 0.05) & (f > 300)])
    np.testing.assert_allclose(modes(As), 1.1 * modes(A), rtol=1e-6)
    z0, z1 = np.linalg.eigvals(A), np.linalg.eigvals(As)
    np.testing.assert_allclose(np.sort(np.abs(z0[np.abs(z0) > 1])), np.sort(np.abs(z1[np.abs(z1) > 1])), rtol=1e-9)


def test_nyquist_consistency(model):
    A, B, C, D = model
    K = design_lqgi(A, B, C, DT, **W).controller
    f = np.geomspace(10, 3000, 50)
    Pf, Kf = freqresp(model, f, DT), freqresp(K, f, DT)
    assert nyquist_consistency_deg(Pf, Pf, Kf) == pytest.approx(0.0, abs=1e-9)
    assert nyquist_consistency_deg(-Pf, Pf, Kf) > 90  # a sign error in the loop shows


def test_stabilise_artefact_and_gate(small_chain, tmp_path):
    rp, out = small_chain
    s = read_artefact(out / "stabilise.h5", "ambdesign.stabilise",
                      required_systems=["lqgi", "liftoff", "G_r1", "G_r2"], required=["lqgi/K0", "lqgi/Ki", "lqgi/L0"])
    m = s.metrics
    for k in ["spectral_radius_model", "spectral_radius_truth", "sensitivity_peak_db", "sensitivity_peak_sv_db",
              "disk_margin_db_min", "sensitivity_bandwidth_hz"]:
        assert k in m
    assert m["spectral_radius_truth"] < 1 and m["sensitivity_peak_db"] <= 9.5
    assert m["sensitivity_bandwidth_hz"] >= 15
    assert s.systems["lqgi"].A.shape == (22, 22)  # 18 observer states + 4 integrators
    # the same design with an impossible gate is refused and writes nothing
    strict = dict(SMALL, stabilise=dict(SMALL["stabilise"], sensitivity_gate_db=3.0))
    rp2 = write_recipe(tmp_path / "strict.yaml", strict)
    import shutil

    o2 = tmp_path / "o"
    shutil.copytree(out, o2)
    (o2 / "stabilise.h5").unlink()
    # the refusal names the ISO 14839-3 zone reached and the design score (issue 14)
    with pytest.raises(GateError, match=r"exceeds the gate 3 dB: ISO 14839-3 zone A reached \(design score"):
        pipeline.run_stage(pipeline.BY_NAME["stabilise"], load_recipe(rp2), rp2, o2, quiet=True)
    assert not (o2 / "stabilise.h5").exists()


def test_initial_controller_beside_the_lqgi_on_the_frd(small_chain):
    """Issue 14: stabilise records the initial (levitating) controller's per-axis peak on the
    measured FRD beside the LQGi's.  Reference: python-control's frequency response of the
    initial controller and S_o = (I + P K)^-1 on the FRD, computed here."""
    import control as ct

    from ambdesign.artefacts import IdentifyArtefact, PlantArtefact, StabiliseArtefact, sweep_frd

    _, out = small_chain
    stab = StabiliseArtefact.read(out / "stabilise.h5", force=True)
    f, P = sweep_frd(IdentifyArtefact.read(out / "identify.h5", force=True).frd)
    K0 = PlantArtefact.read(out / "plant.h5", force=True).initial.to_control()
    Kf = np.moveaxis(ct.frequency_response(K0, 2 * np.pi * f).complex, -1, 0)  # (F, 4, 4)
    S = np.linalg.inv(np.eye(4) + P @ Kf)
    ref = 20 * np.log10(np.abs(np.diagonal(S, axis1=1, axis2=2)).max())
    m = stab.metrics
    assert m["initial_controller_frd_peak_db"] == pytest.approx(ref, rel=1e-9)
    assert m["lqgi_frd_not_worse_than_initial"] == int(m["design_sensitivity_peak_frd_db"] <= ref)
    g = stab.gates["lqgi_frd_not_worse_than_initial"]
    assert g.value == pytest.approx(m["design_sensitivity_peak_frd_db"]) and g.limit == pytest.approx(ref)
    # the MIMO rule's record: the initial controller's and the LQGi's largest singular value of S_o on
    # the FRD (numpy's SVD here), the limit the larger of the initial's and the target, and its gate
    sv_ref = 20 * np.log10(np.linalg.svd(S, compute_uv=False).max())
    Kl = np.moveaxis(ct.frequency_response(stab.lqgi.to_control(), 2 * np.pi * f).complex, -1, 0)
    sv_lqgi = 20 * np.log10(np.linalg.svd(np.linalg.inv(np.eye(4) + P @ Kl), compute_uv=False).max())
    assert m["initial_controller_frd_sv_peak_db"] == pytest.approx(sv_ref, rel=1e-9)
    assert m["lqgi_frd_sv_peak_db"] == pytest.approx(sv_lqgi, rel=1e-9)
    target = m["sensitivity_target_db"]
    assert m["lqgi_frd_sv_limit_db"] == pytest.approx(max(sv_ref, target), rel=1e-9)
    assert m["lqgi_frd_sv_rule"] == ("initial_peak" if sv_ref >= target else "target")
    assert m["lqgi_frd_sv_not_above_limit"] == int(sv_lqgi <= max(sv_ref, target) + 1e-9)
    gs = stab.gates["lqgi_frd_sv_within_limit"]
    assert gs.value == pytest.approx(sv_lqgi, rel=1e-9) and gs.limit == pytest.approx(max(sv_ref, target), rel=1e-9)
    # the default search is one round; the design score is the worst of FRD and design models
    assert m["lqgi_search_rounds"] == 1 and m["liftoff_search_rounds"] == 1
    assert m["lqgi_design_score_db"] >= m["design_sensitivity_peak_frd_db"]
    assert m["lqgi_design_score_db"] >= m["design_sensitivity_peak_model_db"]
    assert m["lqgi_design_zone"] == "ABCD".index(next(z for z, lim in (("A", 9.5), ("B", 12), ("C", 14), ("D", 1e9))
                                                    if m["lqgi_design_score_db"] <= lim))


def test_liftoff_contact_rule_recorded(small_chain):
    """Issue 14 (zoo-s0-005): stabilise.h5 records the contact loop gain of both controllers on the touchdown
    bearings and which one lifts; the figures are those of ambdesign.stabilise.touchdown on the written systems
    and the rig's data: by default (s43) the Nyquist figure on the measured contact FRD of plant.h5's record, or,
    where the record cannot judge the lift-off LQGi (liftoff_contact_fallback 1: its loop through the FRD's
    unmeasured bins bounded only at 1 or more), the small gain on the rigid model from the recipe's plant data,
    with the other model's figure beside it; and the lift-off system is the LQGi exactly when rule 1 chose it."""
    from ambdesign.artefacts import PlantArtefact, StabiliseArtefact
    from ambdesign.stabilise import touchdown as td

    rp, out = small_chain
    stab = StabiliseArtefact.read(out / "stabilise.h5", force=True)
    plant = PlantArtefact.read(out / "plant.h5", force=True)
    m = stab.metrics
    spec = load_recipe(rp).stabilise
    assert (spec.liftoff_contact_model, spec.liftoff_contact_criterion) == ("measured", "nyquist")  # the defaults
    assert plant.contact
    rigid = td.contact_model(load_recipe(rp).plant, np.asarray(plant.prbs["u"], float).mean(axis=0))
    mc = td.measured_contact(plant.contact["u"], plant.contact["y"], stab.liftoff.dt)
    nyq = td.MeasuredContactNyquist(mc.f_hz, mc.P_yy_um_per_v, mc.coherence, mc.error, mc.gain_bound_um_per_v)
    assert rigid is not None and m["liftoff_contact_rule"] in (0, 1, 2, 3)
    assert m["liftoff_contact_unmeasured_bins"] == int((mc.error > mc.ERROR_MAX).sum())
    fallback = m["liftoff_contact_fallback"] == 1
    assert fallback == (m["liftoff_contact_unmeasured_gain_liftoff_lqgi"] >= 1.0)
    cm, other = (rigid, nyq) if fallback else (nyq, rigid)
    assert m["liftoff_contact_model"] == cm.KIND and m["liftoff_contact_criterion"] == cm.CRITERION
    k_lift = td.contact_loop_gain(stab.liftoff.to_control(), cm, stab.liftoff.dt, refine=True)[0]
    k_lqgi = td.contact_loop_gain(stab.lqgi.to_control(), cm, stab.lqgi.dt, refine=True)[0]
    assert m["liftoff_contact_gain"] == pytest.approx(k_lift, rel=1e-12)
    assert m["liftoff_contact_gain_lqgi"] == pytest.approx(k_lqgi, rel=1e-12)
    k_init = td.contact_loop_gain(plant.initial.to_control(), cm, stab.lqgi.dt, refine=True)[0]
    assert m["liftoff_contact_gain_initial"] == pytest.approx(k_init, rel=1e-12)
    k_other = td.contact_loop_gain(stab.liftoff.to_control(), other, stab.liftoff.dt, refine=True)[0]
    assert m[f"liftoff_contact_gain_{other.KIND}_model"] == pytest.approx(k_other, rel=1e-12)
    same = np.array_equal(stab.liftoff.A, stab.lqgi.A) and np.array_equal(stab.liftoff.C, stab.lqgi.C)
    assert same == (m["liftoff_contact_rule"] == 1)
    if m["liftoff_contact_rule"] == 0:
        assert m["liftoff_contact_gain_liftoff_lqgi"] < 1.0
