"""detect's independent pieces on the worker processes (issue 19): the healthy records of the
thresholds, one task per speed beside the frequency maps, give the thresholds the records made one
after the other give, bit for bit; the GTDF weight choices, one task per filter, give the bank the
loop over the filters gives, and the first filter's error (in filter order) is the one raised."""

import time
from types import SimpleNamespace

import control as ct
import numpy as np
import pytest

from ambdesign import runtime
from ambdesign.bench.initial import initial_controller
from ambdesign.detect import bank as bk
from ambdesign.detect import report as rp
from ambdesign.detect.bank import WeightData, design_bank
from ambdesign.detect.gtdf import GTDFDesignError
from ambdesign.recipe import DetectSpec, ExperimentSpec
from test_gtdf_weights import _plant, _sources

DT = 1e-4


def _spy(monkeypatch, workers: int) -> list:
    """AMB_WORKERS = ``workers``, forking allowed (a pytest-xdist worker holds threads), and the
    schedulers dask.compute was called with."""
    import dask

    monkeypatch.setenv("AMB_WORKERS", str(workers))
    monkeypatch.setattr(runtime, "can_fork", lambda: True)
    calls, compute = [], dask.compute
    monkeypatch.setattr(dask, "compute", lambda *a, **k: calls.append(k.get("scheduler")) or compute(*a, **k))
    return calls


def _bank_and_dec():
    """A bank of four static residuals r_i = y_i (four rank-one estimators) and a decision section
    read with the notches at speed."""
    I4 = np.eye(4)
    res = ct.ss(np.zeros((0, 0)), np.zeros((0, 8)), np.zeros((4, 0)), np.hstack([0 * I4, I4]), DT)
    bank = SimpleNamespace(dt=DT, estimators=[SimpleNamespace(U=I4[:, [i]]) for i in range(4)], residuals=lambda: res)
    dec = SimpleNamespace(healthy_duration_s=0.03, seed=5, arm_s=0.005, window_samples=2, norm_window_samples=4,
                          safety_factor=3.0, threshold_rule="safety_factor", false_alarms_per_hour=1e-2,
                          notch_bandwidth_hz=10.0, notch_harmonics=[1, 2], notch_dc_bandwidth_hz=0.0,
                          model_copy=lambda: dec)
    return bank, dec


def test_records_on_the_workers_give_the_serial_thresholds(spindle, monkeypatch):
    bank, dec = _bank_and_dec()
    K = initial_controller(ExperimentSpec(), DT)
    monkeypatch.setattr(rp, "frequency_report", lambda *a: "maps")
    serial = rp.healthy_thresholds(bank, spindle, K, 4, 0.05, dec, speeds_hz=[0.0, 150.0, 300.0])
    spindle.__dict__.pop("_levitated_states", None)  # the levitation made anew by report_and_thresholds
    calls = _spy(monkeypatch, 2)
    rep, th = rp.report_and_thresholds(bank, None, K, {}, (1.0, 100.0), spindle, 4, 0.05, dec, [0.0, 150.0, 300.0])
    import dask.multiprocessing

    assert rep == "maps" and calls == [dask.multiprocessing.get] * 2  # the loops, then the spinning records' residuals
    assert th.speeds_hz == serial.speeds_hz == [0.0, 150.0, 300.0]
    for a in ("eps", "healthy_rms", "u0", "healthy_max", "eps_by_speed"):
        assert np.array_equal(getattr(th, a), getattr(serial, a)), a
    assert th.governing_speed_hz == serial.governing_speed_hz
    # the spinning records are read about the standstill record's operating point, as healthy_thresholds reads them
    assert np.array_equal(th.u0, rp.healthy_record(bank, spindle, K, 4, 0.05, dec, 0.0, dec.seed).u0)


def test_weight_choices_on_the_workers_are_the_serial_bank(monkeypatch):
    A, B, C = _plant()
    spec = DetectSpec.model_validate({"estimator": {"kind": "h2_fixed_lag", "delay_rule": "fixed", "delay_samples": 4}})
    rig = WeightData(0.0025, "test", np.full(4, 0.05), 22.2, _sources(A, B, C))
    one = design_bank(A, B, C, DT, spec, rig)
    calls = _spy(monkeypatch, 2)
    two = design_bank(A, B, C, DT, spec, rig)
    import dask.multiprocessing

    assert calls == [dask.multiprocessing.get]
    assert two.weight_data is rig and len(two.weight_choices) == len(one.weight_choices) == 3
    for f1, f2 in zip(one.filters, two.filters):
        assert np.array_equal(f1.L, f2.L) and np.array_equal(f1.H, f2.H) and f1.q == f2.q
    for c1, c2 in zip(one.weight_choices, two.weight_choices):
        assert (c1.N, c1.q, c1.rho) == (c2.N, c2.q, c2.rho)
        assert [c.row(c1.sources) for c in c1.candidates] == [c.row(c2.sources) for c in c2.candidates]


def test_the_first_filters_error_is_raised(monkeypatch):
    """Filters 1 and 2 both fail, filter 1 after filter 2 (it sleeps first): the error raised is
    filter 1's, as the loop over the filters raised it."""
    A, B, C = _plant()
    spec = DetectSpec.model_validate({"estimator": {"kind": "h2_fixed_lag", "delay_rule": "fixed", "delay_samples": 4}})
    rig = WeightData(0.0025, "test", np.full(4, 0.05), 22.2, _sources(A, B, C))
    choose = bk.choose_weights

    def failing(A, B, C, dt, i, *a, **k):
        if i == 0:
            time.sleep(1.0)
        if i in (0, 1):
            raise GTDFDesignError(f"filter {i + 1} fails")
        return choose(A, B, C, dt, i, *a, **k)

    monkeypatch.setattr(bk, "choose_weights", failing)
    _spy(monkeypatch, 2)
    with pytest.raises(GTDFDesignError, match="filter 1 fails"):
        design_bank(A, B, C, DT, spec, rig)
