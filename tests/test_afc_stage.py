"""The afc stage on the small recipe's chain."""

import numpy as np
import pytest

from ambdesign.artefact import read_artefact


def test_afc_artefact(small_chain):
    art = read_artefact(small_chain[1] / "afc.h5", "ambdesign.afc")
    m = art.metrics
    inv = read_artefact(small_chain[1] / "invert.h5", "ambdesign.invert")
    assert int(m["delay"]) in [int(d) for d in np.atleast_1d(inv.data["delays"])]
    assert 0 < m["mu"] <= m["mu_max_numeric"] / 2.0 + 1e-12  # the recipe's gain margin of 2
    assert m["p_worst_predicted"] < 1 and m["p_worst_predicted_double"] < 1
    assert np.all(np.asarray(art.data["p_by_speed"]) < 1)
    # the design is in the neighbourhood the theory gives for E = 0 (Theorem 4, Table 5.1)
    assert 0.2 < m["mu"] / m["mu_opt_theory"] < 10
    assert m["d1"] + m["d2"] == m["delay"]


def test_afc_chirp_analysis(small_chain):
    """Ch. 5.7 in the artefact: Theorem 5's band hugs the unit circle (T = pi / eta samples), the
    printed law's frozen pole with the actual E matches the encoder-phase design at the lowest
    speed (phase error w d / 2 -> 0) and is worse at the top of the range."""
    art = read_artefact(small_chain[1] / "afc.h5", "ambdesign.afc")
    m = art.metrics
    T = m["chirp_period_samples"]
    assert abs(T - np.pi / m["chirp_eta"] * (1 if int(m["delay"]) % 2 == 0 else 2)) < 1e-6 * T
    assert m["chirp_theorem5_p_max"] - 1 == pytest.approx(np.log1p(m["mu"]) / T, rel=1e-6)
    p_printed = np.asarray(art.data["chirp_p_printed_frozen_model"])
    p_design = np.asarray(art.data["p_by_speed"])
    assert p_printed[0] == pytest.approx(p_design[0], abs=2e-3)
    assert p_printed[-1] > p_design[-1]
    assert m["chirp_printed_speed_limit_model_hz"] <= m["speed_max_hz"]
    # the simulated printed law leaves the frozen-stable range before it diverges (E = 0)
    # (never diverging: the speed does not apply and is absent, issue 16)
    div = m.get("chirp_printed_divergence_hz")
    assert (div is None) == ("chirp_printed_divergence_hz" in art.attrs.get("not_applicable", "[]"))
    assert div is None or div >= m["chirp_printed_speed_limit_hz"]


def test_afc_comparison_laws_against_the_gafc_lti(small_chain):
    """The GAFC curves of Figs. 6.10/6.11 (bottom) in the artefact against an independent build of
    the GAFC's LTI form (gafc_lti, the transposed-G_k realisation of 6.15, with the spectral
    participation test of dominant_afc_pole) at the recorded gain; the gain respects the margin
    on mu_bar and mu_bar is the limit (1 % above it a pole leaves the unit circle somewhere);
    Theorem 3's pseudo-gradient margin is min Re lambda(G_k) computed directly."""
    from ambdesign.afc.analysis import dominant_afc_pole, gafc_lti
    from ambdesign.lti import freqresp

    art = read_artefact(small_chain[1] / "afc.h5", "ambdesign.afc")
    m, c = art.metrics, art.data
    cfg = int(art.attrs["configuration"])
    G = art.systems[f"G_ur{cfg}"].to_control()
    speeds = np.asarray(c["speeds_hz"])
    dt = G.dt

    def gafc_poles(mu, sp):
        return np.array([dominant_afc_pole(G, gafc_lti(mu, [2 * np.pi * s * dt], [freqresp(G, [s], dt)[0]], dt))
                         for s in sp])

    p = gafc_poles(m["gafc_mu"], speeds)
    np.testing.assert_allclose(np.asarray(c["p_gafc_by_speed"]), p, rtol=1e-9)
    assert p.max() == pytest.approx(m["gafc_p_worst"]) and m["gafc_p_worst"] < 1
    assert m["gafc_mu"] <= m["gafc_mu_bar"] / 2.0 * (1 + 1e-12)
    assert gafc_poles(m["gafc_mu_bar"] * 1.01, speeds).max() >= 1.0
    lam = [np.linalg.eigvals(H).real.min() for H in freqresp(G, speeds, dt)]
    np.testing.assert_allclose(np.asarray(c["theorem3_pseudo_gradient_by_speed"]), lam, rtol=1e-9)
    assert m["pseudo_gradient_theorem3_holds"] == int(min(lam) > 0)
    assert m["error_weight_identity"] == 1


@pytest.mark.slow  # a stage run on the small chain (10-20 s): `make test-slow` and CI
def test_error_weight_changes_the_stage_prediction_as_remark4_says(tmp_path, small_chain):
    """afc.error_weight gains 2 (F_L = 2 I): by Remark 4 the GAFC's loop F_L G with Gamma Phi =
    G^H F_L^H is the unweighted one with mu x 4, so its chosen gain and mu_bar drop fourfold with
    the same poles; the pseudo-gradient's Theorem 3 margin (lambda(F_L G F_L^H)) grows fourfold;
    the IAFC (F_L = I_n in the thesis) is unchanged."""
    import shutil

    from ambdesign.cli import app
    from conftest import SMALL, write_recipe
    from typer.testing import CliRunner

    rp = write_recipe(tmp_path / "w.yaml", dict(SMALL, afc={"error_weight": {"gains": [2.0, 2.0, 2.0, 2.0]}}))
    shutil.copytree(small_chain[1], tmp_path / "a")
    r = CliRunner().invoke(app, ["afc", str(rp), "--out", str(tmp_path / "a"), "--force", "--figures", "off"])
    assert r.exit_code == 0, r.output
    a = read_artefact(small_chain[1] / "afc.h5", "ambdesign.afc").metrics
    b = read_artefact(tmp_path / "a" / "afc.h5", "ambdesign.afc").metrics
    assert b["error_weight_identity"] == 0 and b["error_weight_gain_3"] == 2.0
    assert b["gafc_mu"] == pytest.approx(a["gafc_mu"] / 4, rel=1e-9)
    assert b["gafc_mu_bar"] == pytest.approx(a["gafc_mu_bar"] / 4, rel=1e-9)
    assert b["gafc_p_worst"] == pytest.approx(a["gafc_p_worst"], rel=1e-9)
    assert b["pseudo_gradient_theorem3_margin_min"] == pytest.approx(4 * a["pseudo_gradient_theorem3_margin_min"], rel=1e-9)
    assert (b["mu"], b["delay"], b["p_worst_predicted"]) == (a["mu"], a["delay"], a["p_worst_predicted"])
