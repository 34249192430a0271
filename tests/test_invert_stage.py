"""The invert stage on the small recipe's chain."""

import numpy as np

from ambdesign.artefact import read_artefact


def test_invert_artefact(small_chain):
    art = read_artefact(small_chain[1] / "invert.h5", "ambdesign.invert")
    m = art.metrics
    # certified: within 1 % of the Nevanlinna-Pick bound at d = 10 (the target)
    assert 0 <= m["fr_gap_percent_d10"] < 1.0
    # the error falls with the delay and stays above the single-zero floor
    e = [m[f"fr_hinf_error_d{d}"] for d in (1, 3, 5, 10, 20)]
    assert all(a > b for a, b in zip(e, e[1:]))
    assert all(m[f"fr_hinf_error_d{d}"] >= m[f"fr_floor_d{d}"] for d in (1, 3, 5, 10, 20))
    # configuration 2: the integral action puts zeros of G_ur2 on the unit circle (no H-inf optimum)
    assert m["config2_unit_circle_zero"] == 1
    for d in (1, 3, 5, 10, 20):
        F = art.systems[f"F_R_d{d}"]
        assert np.max(np.abs(np.linalg.eigvals(F.A))) < 1
    cols = [c.decode() for c in art.data["table_columns"]]
    tab = art.data["table"]
    # the dense-grid recheck never exceeds the exact norm (AB13DD) and stays within 0.5 % of it
    hn, dm = tab[:, cols.index("hinf_norm")], tab[:, cols.index("hinf_dense_max")]
    ok = hn > 0
    assert np.all(dm[ok] <= hn[ok] * (1 + 1e-6)) and np.all(dm[ok] >= hn[ok] * 0.995)
