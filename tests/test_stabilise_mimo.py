"""The MIMO rule of the LQGi search (issue 14, zoo-s0-002): the per-axis score may not be bought
with worst-direction robustness.  On a 4 x 4 plant with cross-coupled inputs and outputs the gain
tuning, scored per axis, lowers the per-axis FRD sensitivity peak (8.80 -> 6.16 dB) while the
largest singular value of S_o = (I + P K)^-1 on the FRD rises (12.45 -> 19.11 dB), as on
zoo-s0-002 (7.76 -> 6.65 and 8.49 -> 18.47 dB); with the rule's cap the tuning returns no design
above it.  The limit is the larger of the initial
controller's peak and the recipe's target, and the search records which one set it.  The
worst-direction peak is checked against numpy's SVD of S_o computed here, independently of
:func:`ambdesign.stabilise.robust.sv_peak`."""

import numpy as np
import pytest

from ambdesign.lti import freqresp
from ambdesign.recipe import LQGiSearch
from ambdesign.stabilise import search as S

from test_stabilise_initial import DT, _plant

SPEC = LQGiSearch(n_random=8, n_polish=0, polish_evals=0, gain_tuning_steps=12, seed=3)


def _sv_db(ds, K) -> float:
    """max_k 20 log10 sigma_1((I + P_FRD K)^-1) on the FRD, by numpy's SVD (the reference)."""
    Kf = freqresp(K, ds.f_frd, DT)
    So = np.linalg.inv(np.eye(4) + ds.P_frd @ Kf)
    return float(20 * np.log10(np.linalg.svd(So, compute_uv=False).max()))


@pytest.fixture(scope="module")
def coupled():
    """The plant of test_stabilise_initial (k = 4: random cross-coupled B and C) and the weight
    search's best design (per-axis FRD peak 8.80 dB, sigma_1(S_o) 12.45 dB)."""
    A, B, C, D = _plant(seed=0, k=4)
    f = np.geomspace(2.0, 0.499 / DT, 80)
    ds = S.DesignSet((A, B, C, D), DT, f, freqresp((A, B, C, D), f, DT), 0.0, 45.0)
    start, _ = S.search(ds, SPEC, 5.0, target_db=1e3)
    assert start.feasible and start.rule == "weights"
    return ds, start


@pytest.fixture(scope="module")
def free(coupled):
    """The gain tuning of the start without a cap or a stop, and its log lines (the log only
    reports: the tuning is the same with or without it), made once for the two tests that read it."""
    ds, start = coupled
    lines = []
    return S.tune(start, ds, 5.0, SPEC.gain_tuning_steps, log=lines.append), lines


def test_per_axis_tuning_trades_the_worst_direction_and_the_cap_holds_it(coupled, free):
    ds, start = coupled
    sv0 = _sv_db(ds, start.lqgi.controller)
    free, _ = free
    # the fixture: without the rule the per-axis peak falls and the worst direction rises (by > 5 dB)
    assert free.frd["peak_axis_db"] < start.frd["peak_axis_db"] - 1.0
    assert _sv_db(ds, free.lqgi.controller) > sv0 + 5.0
    # with the rule's cap at the start's own peak the tuning returns no design above it (on this fixture
    # it accepts no step: every local step that lowers the per-axis peak raises sigma_1(S_o) beyond it)
    for cap in (sv0, sv0 + 3.0):
        held = S.tune(start, ds, 5.0, SPEC.gain_tuning_steps, sv_cap_db=cap)
        assert _sv_db(ds, held.lqgi.controller) <= cap + 1e-9
        assert S.frd_sv_db(held, ds) == pytest.approx(_sv_db(ds, held.lqgi.controller), abs=1e-9)
        assert held.score <= start.score + 1e-9


@pytest.mark.parametrize("target_db, rule", [(8.0, "initial_peak"), (15.0, "target")])
def test_the_limit_is_the_larger_of_the_initial_peak_and_the_target(coupled, target_db, rule):
    """The initial controller is the weight search's own design (12.45 dB in the worst direction):
    below a target of 15 dB the target sets the limit, above 8 dB the initial controller's peak;
    the design returned is within the limit and records both values."""
    ds, start = coupled
    sv0 = _sv_db(ds, start.lqgi.controller)
    best, _ = S.search(ds, SPEC, 5.0, target_db=target_db, initial=start.lqgi.controller, mimo=True)
    assert best.frd_sv_rule == rule and best.initial_frd_sv_db == pytest.approx(sv0, abs=1e-9)
    assert best.frd_sv_cap_db == pytest.approx(max(sv0, target_db), abs=1e-9)
    assert best.frd_sv_db == pytest.approx(_sv_db(ds, best.lqgi.controller), abs=1e-9)
    assert best.frd_sv_db <= best.frd_sv_cap_db + 1e-9 and best.relaxed != "mimo"
    plain, _ = S.search(ds, SPEC, 5.0, target_db=target_db, initial=start.lqgi.controller)
    assert plain.frd_sv_cap_db is None and plain.frd_sv_db is None  # without mimo: no rule, no record


def test_the_tuning_stops_at_the_target(coupled, free):
    """``stop_db``: the tuning ends at its first accepted step whose score meets the target (on
    this fixture the free tuning accepts a further step after it)."""
    ds, start = coupled
    free, lines = free
    scores = [float(ln.split("-> ")[1].split(" dB")[0]) for ln in lines if ln.startswith("gain tuning step")]
    assert free.tuning.accepted >= 2 and len(scores) == free.tuning.accepted
    first_step = int(lines[0].split("step ")[1].split(":")[0])
    stopped = S.tune(start, ds, 5.0, SPEC.gain_tuning_steps, stop_db=scores[0] + 0.005)
    assert stopped.tuning.accepted == 1 and stopped.tuning.steps == first_step
    assert stopped.score == pytest.approx(scores[0], abs=0.006) and stopped.score > free.score
