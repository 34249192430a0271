"""The afc stage on the small recipe's chain."""

import numpy as np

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
