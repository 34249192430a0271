"""The contact FRD and the lift-off check on it (issue 14, zoo s0-003's violent lift-off):
ambdesign.identify.contact, ambdesign.bench.experiments.contact_record and
ambdesign.stabilise.touchdown.MeasuredContact."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest

from ambdesign.bench import experiments as ex
from ambdesign.bench.spindle import rot45
from ambdesign.identify.contact import contact_frd
from ambdesign.recipe import BenchPlant, ContactPRBSSpec
from ambdesign.stabilise import touchdown as td

DT = 1e-4


def _contact_plant(m_b, k_c, c_c, gain):
    """The linear contact model of each bearing (touchdown.py's rigid model, decoupled): its y force
    command (V) -> y (um), gain (N/V) / (k_c - m_b w^2 + j c_c w), continuous, 2 x 2 diagonal."""
    sys = [ct.tf([gain[b] * 1e6], [m_b[b], c_c, k_c]) for b in range(2)]
    return ct.append(*(ct.tf2ss(s) for s in sys))


def test_contact_frd_against_closed_form():
    """H1 from a synthetic open-loop record (PRBS through the ZOH-sampled linear contact model, sensor noise)
    against the model's closed form: the exact ZOH response (python-control's c2d) within 3 % of its peak over
    100-2000 Hz, and the continuous closed form gain / (k_c - m_b w^2 + j c_c w) in magnitude where the hold's
    lag is small (below 500 Hz, 2 %); coherence near 1 to 1 kHz (above it the mass line falls towards the noise); no cross-coupling where the model has none."""
    m_b, k_c, c_c, gain = np.array([8.0, 5.0]), 1e8, 2e4, np.array([400.0, 300.0])
    G = _contact_plant(m_b, k_c, c_c, gain)
    Gd = ct.c2d(G, DT, "zoh")
    n = 40000
    u = ex.prbs(n, ContactPRBSSpec(amplitude_v=0.3, clock_divider=1), seed=3, channels=2)
    y = ct.forced_response(Gd, U=u.T).outputs.T
    y = y + 0.05 * np.random.default_rng(0).standard_normal(y.shape)
    c = contact_frd(u + 2.0, y - 200.0, DT)  # the press command and the resting offset removed per segment
    band = (c.f_hz >= 100) & (c.f_hz <= 2000)
    ref = np.moveaxis(np.asarray(Gd(np.exp(2j * np.pi * c.f_hz * DT))), -1, 0)  # (F, 2, 2)
    err = np.abs(c.P - ref)[band].max(axis=0)
    peak = np.abs(ref[band]).max(axis=0)
    assert np.all(err[[0, 1], [0, 1]] < 0.03 * peak[[0, 1], [0, 1]])
    assert np.all(err[[0, 1], [1, 0]] < 0.03 * peak[[0, 1], [0, 1]])  # no coupling estimated where none is
    lo = (c.f_hz >= 100) & (c.f_hz <= 500)
    w = 2 * np.pi * c.f_hz[lo]
    for b in range(2):
        closed = gain[b] * 1e6 / (k_c - m_b[b] * w**2 + 1j * c_c * w)
        np.testing.assert_allclose(np.abs(c.P[lo, b, b]), np.abs(closed), rtol=0.02)
    assert c.coherence[(c.f_hz >= 100) & (c.f_hz <= 1000)].min() > 0.95  # noise-free the record's own bound


def test_contact_record_bench_stays_on_bearings():
    """The bench rotor resting on its touchdown bearings under the default experiment.contact: it stays on them
    (radial gap beyond the clearance at every sample), does not roll (x readings at the noise level), and the y
    FRD's coherence is high over the contact band; with the levitated records' 4 sub-steps (spec.substeps 1)
    the explicit integrator's stiff contact chatters and the rotor leaves its bearings (the reason for the
    experiment's sub-step floor)."""
    from ambdesign.bench.spindle import build_spindle

    plant = BenchPlant()
    sp = build_spindle(plant)
    spec = ContactPRBSSpec(duration_s=0.5)
    rec, exc = ex.contact_record(sp, DT, plant.substeps, spec, plant.sensors.noise_std_um)
    clearance = plant.touchdown.clearance_um
    assert rec.gap.min() > clearance
    assert np.std(rec.y[:, [0, 2]], axis=0).max() < 3 * plant.sensors.noise_std_um
    np.testing.assert_allclose(exc[:, :2] @ rot45()[:, 0], 0.0, atol=1e-12)  # no x excitation
    mc = td.measured_contact(rec.u, rec.y, DT)
    lo = mc.band_hz(DT)[0]
    assert np.median(mc.coherence[(mc.f_hz >= lo) & (mc.f_hz <= 2 * mc.resonance_hz.max())]) > 0.9
    coarse, _ = ex.contact_record(sp, DT, plant.substeps, spec.model_copy(update={"substeps": 1}), 0.0)
    assert coarse.gap.min() < clearance


_Y_SEL = np.array([[0, 1.0, 0, 0], [0, 0, 0, 1.0]])  # (2, 4): the y errors
_Y_OUT = np.kron(np.eye(2), rot45()[:, 1][:, None])  # (4, 2): each bearing's y force command -> [v, w]


def _bench_rigid():
    """The rigid contact model of the bench recipe, for a hold command of 1 V per bearing on its y direction."""
    plant = BenchPlant()
    u_g = np.tile(rot45()[:, 1], 2) * np.array([1.0, 1.0, 0.6, 0.6])
    return plant, u_g, td.contact_model(plant, u_g)


def _measured_like(cm, f, coupling=None):
    """A MeasuredContact whose y block is the rigid model's diag(P_c) (um/V), plus ``coupling`` (F, 2, 2)."""
    Pc = cm.plant(f, DT) * 1e6
    P = np.zeros((len(f), 2, 2), complex)
    P[:, 0, 0], P[:, 1, 1] = Pc[:, 0], Pc[:, 1]
    if coupling is not None:
        P = P + coupling
    return td.MeasuredContact(f, P, np.ones((len(f), 2)))


def test_measured_kappa_equals_rigid_on_the_rigid_plant():
    """On an FRD that is the rigid model itself (10 Hz bins), the measured kappa of a static y controller (its
    peak at the contact resonance, inside both bands) is the rigid one: the same loop, sigma_max(P K_yy), to the
    bins' interpolation error."""
    plant, u_g, cm = _bench_rigid()
    f = np.arange(10.0, 4990.0, 10.0)
    K = ct.ss([], [], [], 0.02 * _Y_OUT @ _Y_SEL, DT)  # 0.02 V/um from each y error to its bearing's y force
    mc = _measured_like(cm, f)
    k_r, f_r = td.contact_loop_gain(K, cm, DT, refine=True)
    k_m, f_m = td.contact_loop_gain(K, mc, DT, refine=True)
    lo, hi = mc.band_hz(DT)
    assert lo < f_r < hi and hi == f[-1]  # the measured band: f_c,min / 2 to the last bin
    assert k_m == pytest.approx(k_r, rel=0.01) and f_m == pytest.approx(f_r, abs=10.0)


def test_rule_refuses_what_the_rigid_kappa_accepts():
    """A case like zoo s0-003's: the rotor's bending in contact puts a coupled front-rear resonance at 1200 Hz,
    between bending modes, where the rigid bearing-mass model is 2.5x too small; a lift-off controller with its
    peak gain there has rigid kappa 0.9 (rule 0: it would lift) but measured kappa above 1, so
    choose_liftoff with the measured contact model refuses it (rule 1 or 2: the contact-constrained search
    runs).  Without the measured model (the rigid rule) it is accepted: this test fails without the rule."""
    plant, u_g, cm = _bench_rigid()
    f = np.arange(10.0, 4990.0, 10.0)
    # a coupled resonance at 1200 Hz (front and rear in opposite phase), 2.5x the rigid line there
    f0, z0 = 1200.0, 0.02
    i0 = int(np.argmin(np.abs(f - f0)))
    rigid_line = np.abs(_measured_like(cm, f).P_yy_um_per_v[i0, 1, 1])
    r = 2.5 * rigid_line * (2j * z0 * f0 * f) / (f0**2 - f**2 + 2j * z0 * f0 * f)
    coupling = np.einsum("f,ij->fij", r, np.array([[1.0, -1.0], [-1.0, 1.0]]))
    mc = _measured_like(cm, f, coupling)
    # a controller whose y gain peaks at 1200 Hz: a band-pass on each y channel
    w0 = 2 * np.pi * f0
    bp = ct.tf2ss(ct.c2d(ct.tf([2 * 0.05 * w0, 0], [1, 2 * 0.05 * w0, w0**2]), DT, "tustin"))
    Kbp = ct.append(bp, bp)
    K0 = ct.ss(Kbp.A, Kbp.B @ _Y_SEL, _Y_OUT @ Kbp.C, _Y_OUT @ Kbp.D @ _Y_SEL, DT)
    k0 = td.contact_loop_gain(K0, cm, DT, refine=True)[0]
    K = K0 * (0.9 / k0)  # rigid kappa 0.9
    K_lqgi = K * 10.0
    rigid = td.choose_liftoff(plant, u_g, K, K_lqgi, DT)
    assert rigid.rule == 0 and rigid.kappa_liftoff == pytest.approx(0.9, rel=1e-6)
    meas = td.choose_liftoff(plant, u_g, K, K_lqgi, DT, models=(mc, cm))
    assert meas.contact.KIND == "measured" and meas.kappa_liftoff > 1.0 and meas.rule in (1, 2)
    assert abs(meas.peak_hz_liftoff - f0) < 30.0
    m = meas.with_other(K).metrics()
    assert m["liftoff_contact_model"] == "measured" and m["liftoff_contact_gain_rigid_model"] == pytest.approx(0.9, rel=1e-6)
    assert rigid.metrics()["liftoff_contact_model"] == "rigid"


def test_measured_plant_reads_the_contact_record(small_chain, tmp_path):
    """A rig's CSV record on the touchdown bearings (plant.contact_path) reaches plant.h5 as the bench's does,
    sample for sample, so that stabilise checks the lift-off on its FRD; without it plant.h5 has no contact
    record (stabilise then uses the rigid model)."""
    from ambdesign import pipeline
    from ambdesign.artefacts import PlantArtefact
    from ambdesign.bench.measured import write_record_csv
    from ambdesign.recipe import load_recipe
    from conftest import SMALL, write_recipe
    from typer.testing import CliRunner

    from ambdesign.cli import app

    _, out = small_chain
    bench = PlantArtefact.read(out / "plant.h5", force=True)
    r = CliRunner().invoke(app, ["export-records", str(out / "plant.h5"), "--out", str(tmp_path), "--format", "csv"])
    assert r.exit_code == 0, r.output
    write_record_csv(tmp_path / "contact.csv", bench.contact["u"], bench.contact["y"], bench.contact["excitation"], DT)
    plant = {"source": "measured", **{f"{k}_path": str(tmp_path / f"{k}.csv") for k in ("prbs", "validation", "sweep")}}
    for name, extra in (("with", {"contact_path": str(tmp_path / "contact.csv")}), ("without", {})):
        rp = write_recipe(tmp_path / f"{name}.yaml", dict(SMALL, plant={**plant, **extra}, verify={"scenarios": []}))
        o = tmp_path / name
        pipeline.run_stage(pipeline.BY_NAME["plant"], load_recipe(rp), rp, o, quiet=True, figures=False)
        got = PlantArtefact.read(o / "plant.h5", force=True).contact
        if extra:
            for k in ("u", "y", "excitation"):
                np.testing.assert_array_equal(got[k], bench.contact[k])
        else:
            assert not got


# ---- the generalised Nyquist count and the Nyquist criterion (stabilise.liftoff_contact_criterion: nyquist) ----

def _coupled_contact_plant():
    """A sampled 2 x 2 contact plant P_td,yy (um/V, ZOH at DT): each bearing's share on its contact spring
    (490, 550 Hz, zeta 0.35, 0.45), front-rear coupled (0.3, 0.2); stable, like the rotor pressed on its bearings."""
    G = _contact_plant(np.array([8.0, 5.0]), 1e8, 2e4, np.array([400.0, 300.0]))
    C = np.array([[1.0, 0.3], [0.2, 1.0]])
    return ct.c2d(ct.ss(G.A, G.B, C @ G.C, C @ G.D), DT, "zoh")


def _frd_of(P, f):
    """The MeasuredContact of the sampled plant ``P`` on the bins ``f`` (its exact response, coherence 1)."""
    return td.MeasuredContact(f, np.moveaxis(P(np.exp(2j * np.pi * f * DT)), -1, 0), np.ones((len(f), 2)))


def _zpole(a):
    """a DT z / (z - a): an integrator at a = 1 (an unstable pole for a > 1), sampled at DT."""
    return ct.tf([DT, 0.0], [1.0, -a], DT)


def _y_controller(k_yy):
    """(K_yy, K): the SISO controller ``k_yy`` (V/um) with one sample's computation delay on each y channel, and
    the 4 x 4 controller that applies it from each y error to its bearing's y force direction."""
    k = ct.tf2ss(k_yy * ct.tf([1.0], [1.0, 0.0], DT))
    Kyy = ct.append(k, k)
    return Kyy, ct.ss(Kyy.A, Kyy.B @ _Y_SEL, _Y_OUT @ Kyy.C, _Y_OUT @ Kyy.D @ _Y_SEL, DT)


def _pid(kp, ki, kd, f_d=2000.0):
    """kp + ki DT z / (z - 1) + kd s / (1 + s / (2 pi f_d)) (Tustin), V/um."""
    d = ct.c2d(ct.tf([kd, 0.0], [1 / (2 * np.pi * f_d), 1.0]), DT, "tustin")
    return kp + ki * _zpole(1.0) + d


def _unstable_poles(P, Kyy):
    """The reference: closed-loop poles of (I + P K_yy)^-1 outside the unit circle, from python-control's
    feedback interconnection (its state matrix's eigenvalues)."""
    return int(np.sum(np.abs(np.linalg.eigvals(ct.feedback(P * Kyy, np.eye(2)).A)) > 1.0))


@pytest.mark.parametrize("k_yy", [_pid(0.05, 20, 1e-5), _pid(0.3, 20, 1e-5), _pid(0.6, 50, 2e-5), _pid(0.2, 20, 1e-4),
                                  _pid(1.0, 10, 0.0), _pid(0.1, 2000, 1e-5), 0.3 + 20 * _zpole(1.01),
                                  0.05 + 20 * _zpole(1.002)],
                         ids=["pid-low", "pid-mid", "pid-high", "pid-lead", "pi-stiff", "pi-windup", "unstable-k",
                              "unstable-k-slow"])
def test_contact_nyquist_count_against_python_control(k_yy):
    """Z = P + N of contact_nyquist on the plant's FRD (10 Hz bins to 4300 Hz, the contour closed below and
    above them as its docstring says) against the closed loop's poles outside the unit circle from
    python-control: PID loops stable (Z 0) and unstable in contact (Z 4), and controllers with an unstable pole
    (P 2: at z = 1.01, which the loop leaves unstable, Z 2; at z = 1.002, which it stabilises, Z 0)."""
    P = _coupled_contact_plant()
    mc = _frd_of(P, np.arange(10.0, 4300.0, 10.0))
    Kyy, K = _y_controller(k_yy)
    r = td.contact_nyquist(K, mc, DT)
    assert r.unstable == _unstable_poles(P, Kyy)
    assert r.open_loop_unstable == int(np.sum(np.abs(np.linalg.eigvals(Kyy.A)) > 1 + td.INDENT))


def test_contact_nyquist_crossing_is_the_inverse_gain_margin():
    """nu (the largest negative-real crossing of the eigenvalue loci) against brute force: the loop scaled by
    0.97 / nu is stable in contact and by 1.03 / nu is not (python-control's closed-loop poles), for a loop that
    is unstable at its own gain; the Nyquist criterion's nu on its grid is contact_nyquist's dense one."""
    P = _coupled_contact_plant()
    mc = _frd_of(P, np.arange(10.0, 4300.0, 10.0))
    Kyy, K = _y_controller(_pid(0.6, 50, 2e-5))
    nu = td.contact_nyquist(K, mc, DT).crossing
    assert nu > 1.0 and _unstable_poles(P, Kyy) > 0
    assert _unstable_poles(P, Kyy * (0.97 / nu)) == 0 and _unstable_poles(P, Kyy * (1.03 / nu)) > 0
    mn = td.MeasuredContactNyquist(mc.f_hz, mc.P_yy_um_per_v, mc.coherence)
    # the stage's 1500-point grid against contact_nyquist's 20,000 refined points, the crossing interpolated
    # linearly on each: they agree to the grid's resolution (1 %), far inside the 0.97 / 1.03 bracket above
    assert td.contact_loop_gain(K, mn, DT, refine=True)[0] == pytest.approx(nu, rel=0.01)


def test_contact_nyquist_needs_the_band_to_cover_the_crossover():
    """Where the loop's gain may reach 1 above the FRD's last bin (here an FRD to 1 kHz and a controller with
    its gain rising to 2 kHz) the count is not defined by the data: ValueError, not a number."""
    P = _coupled_contact_plant()
    mc = _frd_of(P, np.arange(10.0, 1000.0, 10.0))
    _, K = _y_controller(_pid(0.3, 20, 1e-3))
    with pytest.raises(ValueError, match="last bin"):
        td.contact_nyquist(K, mc, DT)


def test_nyquist_criterion_refuses_a_low_frequency_instability_the_small_gain_accepts():
    """An integral controller behind a 50 Hz low-pass: its loop crosses -180 degrees at 47 Hz with gain 1.6,
    below the small gain's contact band (f_c,min / 2 = 245 Hz), so kappa is 0.03 (rule 0: it would lift) though
    the loop in contact is unstable (python-control: 2 poles outside the unit circle).  The Nyquist criterion's
    nu (over the FRD's whole band) is above 1 and choose_liftoff refuses it (rule 1 or 2), its metrics naming the
    criterion and, after with_count, the exact count 2.  This test fails without the criterion."""
    plant, u_g, cm = _bench_rigid()
    P = _coupled_contact_plant()
    mc = _frd_of(P, np.arange(10.0, 4300.0, 10.0))
    lp = ct.c2d(ct.tf([1.0], [1 / (2 * np.pi * 50.0), 1.0]) ** 2, DT, "tustin")
    Kyy, K = _y_controller(200.0 * _zpole(1.0) * lp)
    assert _unstable_poles(P, Kyy) == 2
    K_lqgi = K * 10.0
    small = td.choose_liftoff(plant, u_g, K, K_lqgi, DT, models=(mc, cm))
    assert small.rule == 0 and small.kappa_liftoff < 0.1
    mn = td.MeasuredContactNyquist(mc.f_hz, mc.P_yy_um_per_v, mc.coherence)
    nyq = td.choose_liftoff(plant, u_g, K, K_lqgi, DT, models=(mn, cm))
    assert nyq.rule in (1, 2) and nyq.kappa_liftoff > 1.0 and abs(nyq.peak_hz_liftoff - 47.0) < 5.0
    m = nyq.with_count(K).metrics()
    assert m["liftoff_contact_criterion"] == "nyquist" and m["liftoff_contact_nyquist_unstable"] == 2
    assert "liftoff_contact_criterion" not in small.with_count(K).metrics()


def test_nyquist_criterion_accepts_a_stable_loop_the_small_gain_refuses():
    """A PID whose loop gain exceeds 1 at the contact resonance with its phase well away from -180 degrees
    (kappa above 1: the small gain refuses it) but stable in contact (python-control: no pole outside) and
    nu below 1: the Nyquist criterion lets it lift (rule 0), like the bench's own lift-off LQGi (kappa 1.59, nu 0.84)."""
    plant, u_g, cm = _bench_rigid()
    P = _coupled_contact_plant()
    mc = _frd_of(P, np.arange(10.0, 4300.0, 10.0))
    Kyy, K = _y_controller(_pid(0.2, 20, 1e-4))
    assert _unstable_poles(P, Kyy) == 0
    small = td.choose_liftoff(plant, u_g, K, K * 10.0, DT, models=(mc, cm))
    mn = td.MeasuredContactNyquist(mc.f_hz, mc.P_yy_um_per_v, mc.coherence)
    nyq = td.choose_liftoff(plant, u_g, K, K * 10.0, DT, models=(mn, cm))
    assert small.kappa_liftoff > 1.0 and small.rule in (1, 2)
    assert nyq.kappa_liftoff < 1.0 and nyq.rule == 0


def test_nyquist_criterion_needs_the_measured_model():
    """stabilise.liftoff_contact_criterion: nyquist with the rigid contact model is a user error naming both keys;
    the defaults are the measured model with the Nyquist criterion (s43), and the rigid model alone defaults the
    criterion to the small gain (not an error)."""
    from pydantic import ValidationError

    from ambdesign.recipe import StabiliseSpec

    with pytest.raises(ValidationError, match="liftoff_contact_model: measured"):
        StabiliseSpec(liftoff_contact_criterion="nyquist", liftoff_contact_model="rigid")
    default = StabiliseSpec()
    assert (default.liftoff_contact_model, default.liftoff_contact_criterion) == ("measured", "nyquist")
    assert StabiliseSpec(liftoff_contact_model="rigid").liftoff_contact_criterion == "small_gain"


# ---- the contact FRD's measurement error and the Nyquist criterion on incoherent bins (issue 14, zoo_s0_000) ----

def test_h1_random_error_against_monte_carlo():
    """contact_frd's random error sigma_ij = sqrt(S_nn,ii [S_uu^-1]_jj / (n_d - m)) against a Monte Carlo of the
    H1 estimator: 150 records of one PRBS (two channels, 8000 samples, 14 Welch segments, n_d 13.3) through the
    coupled contact plant (its exact ZOH response known) with fresh sensor noise (y coherence 0.001-0.6): the
    empirical rms error over the realisations against the predicted, median over the excited bins within 5 %
    (s43: 1.005), and 7 % too small without B&P's n_d - m (the m = 2 inputs' degrees of freedom).
    welch_averages against the Monte Carlo variance of a Welch PSD of white noise (1 / n_d, 38 segments:
    n_d 36.0, not 38), and the gain bound above the true row norm in every realisation and bin."""
    from scipy import signal

    from ambdesign.identify.contact import welch_averages

    P = _coupled_contact_plant()
    n = 8000
    u = ex.prbs(n, ContactPRBSSpec(), seed=3, channels=2)
    y0 = ct.forced_response(P, U=u.T).outputs.T
    rng = np.random.default_rng(1)
    runs = [contact_frd(u, y0 + 2.0 * rng.standard_normal(y0.shape), DT) for _ in range(150)]
    c = runs[0]
    ref = np.moveaxis(np.asarray(P(np.exp(2j * np.pi * c.f_hz * DT))), -1, 0)  # (F, 2, 2)
    E = np.array([r.P for r in runs])
    emp = np.sqrt(np.mean(np.abs(E - ref) ** 2, axis=0))
    pred = np.sqrt(np.mean(np.array([r.std for r in runs]) ** 2, axis=0))
    k = c.excited
    ratio = float(np.median(emp[k] / pred[k]))
    assert c.averages == pytest.approx(welch_averages(n, 1024)) and 13.0 < c.averages < 14.0
    assert 0.95 < ratio < 1.05
    assert ratio * np.sqrt((c.averages - 2) / c.averages) < 0.95  # the n_d - m matters at this n_d
    assert np.all(np.array([r.row_bound for r in runs])[:, k] >= np.linalg.norm(ref[k], axis=2)[None])
    # welch_averages: the variance of Welch's PSD estimate of white noise is S^2 / n_d
    noise = rng.standard_normal((300, 20000))
    S = signal.welch(noise, fs=1 / DT, window="hann", nperseg=1024, axis=1)[1][:, 1:-1]
    rel_var = float(np.mean(np.var(S, axis=0) / np.mean(S, axis=0) ** 2))
    n_d = welch_averages(20000, 1024)
    assert n_d == pytest.approx(36.05, abs=0.01)
    assert 1 / rel_var == pytest.approx(n_d, rel=0.03) and abs(1 / rel_var - 38) > 1.0


def _record_with_rolling(P, disturbance_um, seed=2):
    """(u, y) of a contact record (plant.h5's layout, N x 4) through the y contact plant ``P`` (2 x 2, um/V):
    the default PRBS along each bearing's y force direction, sensor noise 0.05 um, and ``disturbance_um`` rms of
    40-120 Hz motion on y not caused by the commands (zoo_s0_000's rotor rolling on its bearings: 99.9 % of its y
    power below 200 Hz, coherence 0.03-0.09 there)."""
    from scipy import signal

    n = 20000
    u = ex.prbs(n, ContactPRBSSpec(), seed=5, channels=2)
    rng = np.random.default_rng(seed)
    sos = signal.butter(4, [40.0, 120.0], btype="band", fs=1 / DT, output="sos")
    d = signal.sosfilt(sos, rng.standard_normal((n, 2)), axis=0)
    y = np.zeros((n, 4))
    y[:, [1, 3]] = (ct.forced_response(P, U=u.T).outputs.T + disturbance_um * d / d.std(axis=0)
                    + 0.05 * rng.standard_normal((n, 2)))
    y[:, [0, 2]] = 0.05 * rng.standard_normal((n, 2))
    U = np.concatenate([np.outer(u[:, 0], rot45()[:, 1]), np.outer(u[:, 1], rot45()[:, 1])], axis=1)
    return U, y


def test_nyquist_criterion_ignores_a_false_crossing_at_incoherent_bins():
    """zoo_s0_000's case: a stable contact loop (python-control: no pole outside; nu 0.14 on the exact FRD) whose
    record carries 5 um of rolling motion at 40-120 Hz.  Without the error condition the Nyquist figure is a
    crossing at an incoherent bin, nu > 1 (2.9 at 40 Hz), and the rule refuses the controller (rule 1 or 2) for
    the record's noise.  With it that crossing does not count (nu over the measured bins: the exact 0.14, 5 %),
    the bound on the unmeasured bins says the record cannot judge the loop there (beta > 1), and choose_liftoff
    falls back to the small gain on the rigid model (the rule's metrics say so, with the unmeasured bins' count
    and band).  On the record without the rolling the bins to 1.5 kHz are measured, those above (sensor noise on
    the falling mass line) bounded below 1, and the rule stays on the FRD.  This test fails without the error
    condition."""
    plant, u_g, cm = _bench_rigid()
    P = _coupled_contact_plant()
    Kyy, K = _y_controller(_pid(0.05, 20, 1e-5))
    assert _unstable_poles(P, Kyy) == 0
    exact = td.contact_loop_gain(K, td.MeasuredContactNyquist(*vars(_frd_of(P, np.arange(10.0, 4300.0, 10.0))).values()),
                                 DT, refine=True)[0]
    mc = td.measured_contact(*_record_with_rolling(P, 5.0), DT)
    mn = td.MeasuredContactNyquist(mc.f_hz, mc.P_yy_um_per_v, mc.coherence, mc.error, mc.gain_bound_um_per_v)
    blind = td.MeasuredContactNyquist(mc.f_hz, mc.P_yy_um_per_v, mc.coherence)  # no error recorded: every bin counts
    x_blind, f_blind = td.contact_loop_gain(K, blind, DT, refine=True)
    assert exact < 0.2 and x_blind > 1.0 and mc.coherence_at(f_blind) < 0.5 and 40 <= f_blind <= 120
    assert td.choose_liftoff(plant, u_g, K, K * 10.0, DT, models=(blind, cm)).rule in (1, 2)
    nu, at, beta, at_beta = mn.loop_parts(*td._loop_grid(K, mn, DT, refine=True))
    assert nu == pytest.approx(exact, rel=0.05) and beta > 1.0 and 40 <= at_beta <= 120
    choice = td.choose_liftoff(plant, u_g, K, K * 10.0, DT, models=(mn, cm))
    assert isinstance(choice.contact, td.ContactModel) and choice.fallback is mn and choice.rule == 0
    m = choice.with_other(K).metrics()
    assert m["liftoff_contact_fallback"] == 1 and m["liftoff_contact_criterion"] == "small_gain"
    assert m["liftoff_contact_model"] == "rigid" and m["liftoff_contact_unmeasured_gain_liftoff_lqgi"] == pytest.approx(beta)
    assert m["liftoff_contact_unmeasured_bins"] > 0 and m["liftoff_contact_unmeasured_hz_min"] < 40.0
    # without the rolling: the contact band measured, the rule stays on the FRD, nu the exact one
    mc0 = td.measured_contact(*_record_with_rolling(P, 0.0), DT)
    mn0 = td.MeasuredContactNyquist(mc0.f_hz, mc0.P_yy_um_per_v, mc0.coherence, mc0.error, mc0.gain_bound_um_per_v)
    assert mn0.measured[(mn0.f_hz >= 10.0) & (mn0.f_hz <= 1500.0)].all()
    nu0, _, beta0, _ = mn0.loop_parts(*td._loop_grid(K, mn0, DT, refine=True))
    assert nu0 == pytest.approx(exact, rel=0.05) and beta0 < 1.0  # the sensor-noise bins above 2 kHz bounded below 1
    clean = td.choose_liftoff(plant, u_g, K, K * 10.0, DT, models=(mn0, cm))
    assert clean.fallback is None and clean.contact is mn0 and clean.kappa_liftoff == pytest.approx(max(nu0, beta0))
    assert clean.metrics()["liftoff_contact_fallback"] == 0
