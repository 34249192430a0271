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
