"""Issue 18: the broadband DOBC (low-pass m(z) / high-pass w(z), thesis ch. 4.4.1), the predicted
disturbance map of eqs. 4.15-4.17, and the dobc scenarios with band-limited noise, checked against
independent references: the analog weights' closed forms, python-control's own closed loop of the
model with the LQGi and the DOBC, and the spectrum of the generated noise."""

import json
import shutil

import control as ct
import numpy as np
import pytest
from typer.testing import CliRunner

from ambdesign import pipeline
from ambdesign.artefact import read_artefact
from ambdesign.cli import app
from ambdesign.errors import RecipeError
from ambdesign.invert import dobc as db
from ambdesign.lti import freqresp
from ambdesign.recipe import load_recipe
from ambdesign.verify.dobc_scenarios import band_noise
from conftest import SMALL, write_recipe

runner = CliRunner()
DT = 1e-4


def test_broadband_rule_places_the_corners():
    r = db.broadband_rule((10.0, 100.0), 1.0, 4, 2.0, 4, 1100.0)
    W, Wu = db.broadband_weights(r, 80.0, 0.5, DT)
    # |m| droops by exactly 1 dB at the band's upper edge (Butterworth: |B(j w)|^2 = 1 / (1 + (w/wc)^2n)),
    # checked on the Tustin weight at the prewarped-equivalent frequency (within 0.05 dB at 100 Hz / 10 kHz)
    m100 = abs(freqresp(W, np.array([100.0]), DT)[0, 0, 0])
    assert 20 * np.log10(m100 / 80.0) == pytest.approx(-1.0, abs=0.05)
    assert r.lowpass_corner_hz == pytest.approx(100.0 / (10 ** 0.1 - 1) ** (1 / 8))
    # w(z): wu well below the start, wu (top/start)^k well above the top corner (analog closed form)
    assert r.highpass_ratio == pytest.approx((1100.0 / 200.0) ** 4)
    lo, hi = (abs(freqresp(Wu, np.array([f]), DT)[0, 0, 0]) for f in (5.0, 4900.0))
    assert lo == pytest.approx(0.5, rel=0.01)
    s = 1j * 2 * np.pi * 4900.0
    analog = 0.5 * abs((s / (2 * np.pi * 200) + 1) / (s / (2 * np.pi * 1100) + 1)) ** 4
    assert hi == pytest.approx(analog, rel=0.35)  # Tustin warps near Nyquist; the level is the point
    assert hi > 100 * lo
    with pytest.raises(RecipeError, match="first flexible mode"):
        db.broadband_rule((10.0, 100.0), 1.0, 4, 2.0, 4, 150.0)


def _loop(small_chain):
    inv = read_artefact(small_chain[1] / "invert.h5", "ambdesign.invert")
    stab = read_artefact(small_chain[1] / "stabilise.h5", "ambdesign.stabilise")
    m = read_artefact(small_chain[1] / "identify.h5", "ambdesign.identify").systems["model"]
    Q, Ru, Ry = (inv.systems[k].to_control() for k in ("dobc_Q", "dobc_Ru", "dobc_Ry"))
    return (m.A, m.B, m.C, np.zeros((4, 4))), stab.systems["lqgi"].to_control(), db.DOBC("q0", Q, Ru, Ry, 1.0, 0.0, [])


def test_predicted_map_is_the_closed_loop(small_chain):
    """Eq. 4.17 against the closed loop python-control builds from the blocks (plant, LQGi, DOBC
    on the total command and the output), frozen alpha, and against the point-by-point solve of
    the same loop (:func:`loop_map`), which keeps the residual's u part 4.17 cancels."""
    model, K, dd = _loop(small_chain)
    alpha = np.array([1.0, 1.0, 0.0, 1.0])
    f = np.array([7.0, 20.0, 55.0, 130.0, 900.0])
    G0, G = db.disturbance_maps(dd, model, K, f, alpha)
    P = ct.ss(*model, K.dt)
    al = np.diag(alpha)
    est = dd.estimator()  # [u, y] -> d_hat
    # u = -K y - al d_hat([u, y]);  y = P (u + d): solve with feedback of the augmented controller
    Ku = ct.ss(est.A, est.B[:, :4], al @ est.C, al @ est.D[:, :4], K.dt)
    Ky = ct.ss(est.A, est.B[:, 4:], al @ est.C, al @ est.D[:, 4:], K.dt)
    ctrl = ct.feedback(ct.ss([], [], [], np.eye(4), K.dt), Ku) * (K + Ky)  # y -> -u
    T = ct.feedback(P, ctrl)  # d -> y
    Gref = np.moveaxis(T.frequency_response(2 * np.pi * f).fresp, -1, 0)
    T0 = np.moveaxis(ct.feedback(P, K).frequency_response(2 * np.pi * f).fresp, -1, 0)
    assert np.allclose(G, Gref, rtol=1e-6, atol=1e-9 * np.abs(Gref).max())
    assert np.allclose(G0, T0, rtol=1e-6, atol=1e-9 * np.abs(T0).max())
    Pf = freqresp(model, f, K.dt)
    QRu, QRy = (freqresp(dd.Q * R, f, K.dt) for R in (dd.Ru, dd.Ry))
    assert np.allclose(db.loop_map(Pf, freqresp(K, f, K.dt), QRu, QRy, alpha), Gref, rtol=1e-6,
                       atol=1e-9 * np.abs(Gref).max())
    # the DOBC does something here: at 20 Hz (a design tone of the small chain) the output falls
    assert db.tone_reduction_db(G0[1:2], G[1:2], np.array([1.0, 1.0, 0.0, 0.0]))[0] > 15


def test_prediction_tolerance_closed_form():
    # predicted 20 dB: a = 0.1; a 5 % model error moves the residual to 0.15 at worst: 3.52 dB
    assert db.prediction_tolerance_db(20.0, 0.05) == pytest.approx(20 * np.log10(0.15 / 0.1))
    assert db.prediction_tolerance_db(0.0, 0.05) == pytest.approx(20 * np.log10(1.05))


def test_band_noise_is_flat_inside_and_zero_outside():
    x = band_noise(20000, (10.0, 100.0), 0.1, DT, np.random.default_rng(3))
    assert np.sqrt(np.mean(x ** 2)) == pytest.approx(0.1)
    X = np.abs(np.fft.rfft(x)) ** 2
    f = np.fft.rfftfreq(len(x), DT)
    inside = (f >= 10.0) & (f <= 100.0)
    assert X[~inside].max() < 1e-20 * X[inside].max()
    # flat: the power in each half of the band within 20 % of each other (180 bins each)
    lo, hi = X[inside & (f < 55)].mean(), X[inside & (f >= 55)].mean()
    assert lo == pytest.approx(hi, rel=0.2)


@pytest.mark.parametrize("dist, msg", [
    ({"channel": 1, "amplitude_v": 0.1}, "needs freq_hz"),
    ({"channel": 1, "kind": "band_noise", "amplitude_v": 0.1}, "needs band_hz"),
    ({"channel": 1, "kind": "band_noise", "band_hz": [100.0, 10.0], "amplitude_v": 0.1}, "upper end"),
    ({"channel": 1, "kind": "band_noise", "band_hz": [10.0, 8000.0], "amplitude_v": 0.1}, "band_hz\\[1\\]"),
])
def test_bad_disturbances_are_refused(tmp_path, dist, msg):
    rp = write_recipe(tmp_path / "r.yaml", dict(SMALL, verify={"scenarios": [{"kind": "dobc", "disturbances": [dist]}]}))
    r = runner.invoke(app, ["check", str(rp)])
    assert r.exit_code == 2 and pytest.importorskip("re").search(msg, r.output), r.output


def test_mixed_kinds_are_refused(tmp_path):
    ds = [{"channel": 1, "freq_hz": 20.0, "amplitude_v": 0.1},
          {"channel": 2, "kind": "band_noise", "band_hz": [10.0, 100.0], "amplitude_v": 0.1}]
    rp = write_recipe(tmp_path / "r.yaml", dict(SMALL, verify={"scenarios": [{"kind": "dobc", "disturbances": ds}]}))
    r = runner.invoke(app, ["check", str(rp)])
    assert r.exit_code == 2 and "use two scenarios" in r.output


BROADBAND = {"delays": [10], "dobc": {"weighting": "broadband", "peak": 80.0, "weights": "fixed"}}
SCENARIOS = [
    {"kind": "dobc", "name": "d55", "duration_s": 2.0, "reduction_min_db": 10.0,
     "disturbances": [{"channel": 1, "freq_hz": 55.0, "amplitude_v": 0.2}, {"channel": 2, "freq_hz": 55.0, "amplitude_v": 0.2}]},
    {"kind": "dobc", "name": "dnoise", "duration_s": 2.5, "score_window_s": 1.5, "reduction_min_db": 10.0,
     "disturbances": [{"channel": 1, "kind": "band_noise", "band_hz": [10.0, 100.0], "amplitude_v": 0.1}]},
]


@pytest.mark.slow  # a stage run on the small chain (10-20 s): `make test-slow` and CI
def test_broadband_stage_and_verify(tmp_path, small_chain):
    """The broadband design on the small chain: corners by the rule (the band and the model's
    first flexible mode), written (its frozen-alpha gate held), a predicted reduction over the whole
    band; in closed loop with the truth plant a 55 Hz tone and 10-100 Hz noise fall by more than
    10 dB, each within the stated tolerance of the prediction."""
    out = tmp_path / "a"
    shutil.copytree(small_chain[1], out)
    rp = write_recipe(tmp_path / "r.yaml", dict(SMALL, invert=BROADBAND, verify={"scenarios": SCENARIOS}))
    r = load_recipe(rp)
    pipeline.BY_NAME["invert"].run(pipeline.context(pipeline.BY_NAME["invert"], r, rp, out, force=True, quiet=True))
    inv = read_artefact(out / "invert.h5", "ambdesign.invert")
    m = inv.metrics
    ident = read_artefact(out / "identify.h5", "ambdesign.identify").systems["model"]
    assert m["dobc_available"] == 1 and m["dobc_weighting_broadband"] == 1
    assert m["dobc_highpass_top_hz"] == pytest.approx(db.first_flexible_hz(ident.A, ident.dt))
    assert m["dobc_lowpass_corner_hz"] == pytest.approx(100.0 / (10 ** 0.1 - 1) ** (1 / 8))
    assert m["dobc_predicted_reduction_db_band_min"] > 10
    assert (out / "figures" / "invert_dobc_disturbance_map.png").exists()
    res = runner.invoke(app, ["verify", str(rp), "--out", str(out), "--force", "--figures", "off"])
    rep = json.loads((out / "verify.json").read_text())
    assert res.exit_code == 0, json.dumps(rep, indent=1)[:3000]
    for name, tag in (("d55", "55hz"), ("dnoise", "band")):
        sc = rep["scenarios"][name]
        assert sc["gates"][f"reduction_vs_prediction_{tag}"]["passed"]
        assert sc["metrics"][f"reduction_db_{tag}"] > 10


@pytest.mark.slow  # a stage run on the small chain (10-20 s): `make test-slow` and CI
def test_h2_norm_on_the_stage(tmp_path, small_chain):
    """invert.dobc.norm: h2 designs both estimators by the Riccati route and reports their H2 cost."""
    out = tmp_path / "a"
    shutil.copytree(small_chain[1], out)
    rp = write_recipe(tmp_path / "r.yaml", dict(SMALL, invert={"delays": [10], "dobc": {"norm": "h2", "weights": "fixed"}}))
    r = load_recipe(rp)
    pipeline.BY_NAME["invert"].run(pipeline.context(pipeline.BY_NAME["invert"], r, rp, out, force=True, quiet=True,
                                                    figures=False))
    m = read_artefact(out / "invert.h5", "ambdesign.invert").metrics
    assert m["dobc_norm_h2"] == 1
    assert m["dobc_q0_h2_cost"] > 0 and "dobc_q0_gamma" not in m


@pytest.mark.slow  # a whole chain (60-150 s each): `make test-slow` and CI
# the bench variant's broadband recipe was withdrawn: after the variant's identification removed
# the records' operating point (identify.detrend), its LQGi leaves the broadband DOBC unstable on
# the truth plant at 500 Hz for a frozen alpha (spectral radius 1.0055) and the invert stage's gate
# rightly withholds it; with the DOBC weights by rule (issue 14) it passes every gate again
# (recipes/ambs_variant_broadband.yaml, a full chain with the rule's candidates: recorded in
# benchmarks/results, too dear for this test)
@pytest.mark.parametrize("name, short", [("ambs_broadband.yaml", True)])
def test_shipped_broadband_recipes_pass(tmp_path, name, short):
    """The shipped broadband recipes end to end (the bench one with the small chain's shorter
    experiments and search; the variant as shipped: with the shorter search its LQGi leaves the
    broadband DOBC unstable on the truth plant at 500 Hz for a frozen alpha, and the invert stage's
    gate rightly withholds it): every gate passes, the 55 Hz tone and the noise within the
    tolerance of the prediction."""
    import yaml

    from conftest import ROOT

    r = yaml.safe_load((ROOT / "recipes" / name).read_text())
    if short:
        r.update({k: SMALL[k] for k in ("experiment", "stabilise")})
    rp = write_recipe(tmp_path / name, r)
    res = runner.invoke(app, ["run", str(rp), "--out", str(tmp_path / "a"), "--figures", "off"])
    rep = json.loads((tmp_path / "a" / "verify.json").read_text())
    assert res.exit_code == 0 and rep["passed"], json.dumps(rep, indent=1)[:3000]
    assert rep["scenarios"]["dobc_55hz"]["gates"]["reduction_vs_prediction_55hz"]["passed"]
    assert rep["scenarios"]["dobc_band_noise"]["metrics"]["reduction_db_band"] > 10
