"""The afc design's independent evaluations as tasks (issue 19): the gain limits one task per
speed and the convergence curves one task per curve give what the serial loops give, for one
thread and for two, on a loop with a non-ideal inversion (a lag added to z^-d)."""

import control as ct
import numpy as np

from ambdesign.afc.analysis import dominant_afc_pole, dominant_poles_by_speed, gain_limits_by_speed, iafc_matrices
from ambdesign.afc.design import convergence_curves, design_iafc

DT = 1e-4


def loop(d: int, a: float = 0.3, n: int = 4) -> ct.StateSpace:
    """z^-d (1 - a) / (1 - a z^-1) I_n: an inversion error that the ideal-inverse tests do not have."""
    lag = ct.ss(ct.tf([1 - a, 0.0], [1.0, -a], DT))
    z = ct.ss(ct.tf([1.0], [1.0] + [0.0] * d, DT))
    return ct.append(*([lag * z] * n))


def test_tasks_match_the_serial_loops(monkeypatch):
    GF = {2: loop(2), 4: loop(4)}
    out = {}
    for threads in ("1", "2"):
        monkeypatch.setenv("AMB_THREADS", threads)
        des = design_iafc(GF, 10.0, 200.0, 5, DT, gain_margin=2.0, advance_samples=1)
        out[threads] = (des, convergence_curves(GF, des, DT))
    (d1, c1), (d2, c2) = out["1"], out["2"]
    for a, b in ((d1.mu_bar_w, d2.mu_bar_w), (d1.mu_opt_w, d2.mu_opt_w), (d1.p_opt_w, d2.p_opt_w),
                 (d1.single.p_by_speed, d2.single.p_by_speed), (d1.double.p_by_speed, d2.double.p_by_speed)):
        assert np.array_equal(a, b, equal_nan=True)
    # the serial references, written as the loops were before the tasks
    mb, mo, po = gain_limits_by_speed(GF[d1.d], d1.speeds_hz, [1], d1.d, DT, d1.single.mu)
    assert np.array_equal(mb, d1.mu_bar_w, equal_nan=True) and np.array_equal(mo, d1.mu_opt_w)
    assert np.array_equal(po, d1.p_opt_w)
    for c in (c1, c2):
        for dd, mu_d, p in c.by_delay:
            assert np.array_equal(p, dominant_poles_by_speed(GF[dd], mu_d, d1.speeds_hz, dd, DT))
        assert list(c.locus) == [d1.speeds_hz[0], d1.speeds_hz[len(d1.speeds_hz) // 2], d1.speeds_hz[-1]]
        for s, p in c.locus.items():
            assert p == [dominant_afc_pole(GF[d1.d], iafc_matrices(m, [2 * np.pi * s * DT], d1.d, 4)) for m in c.mus]
