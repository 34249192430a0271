"""The plant stage's experiments on worker processes (issue 19): the same records, bit for bit, as
one after the other, and the sweep assembled from its channels as the serial sweep is."""

import numpy as np

from ambdesign.bench import experiments as ex
from ambdesign.bench.initial import initial_controller
from ambdesign.recipe import ExperimentSpec, PRBSSpec, SweepSpec

DT = 1e-4


def _spec():
    return ExperimentSpec(prbs=PRBSSpec(duration_s=0.06, settle_s=0.02, validation_duration_s=0.04),
                          sweep=SweepSpec(f_min_hz=50.0, f_max_hz=2000.0, n_freq=4, settle_s=0.005, measure_s=0.01,
                                          refine=True, refine_levels=1, refine_max_points=2, refine_settle_s=0.005))


def test_experiments_on_workers_match_serial(spindle, monkeypatch):
    spec = _spec()
    K = initial_controller(spec, DT)
    monkeypatch.setattr(ex, "prbs_at_speed_record", _short_at_speed(ex.prbs_at_speed_record))
    serial = ex.run_experiments(spindle, K, DT, 4, spec, 0.05, 300.0, workers=1)
    import dask
    import dask.multiprocessing

    calls = []
    compute = dask.compute
    monkeypatch.setattr(dask, "compute", lambda *a, **k: calls.append(k.get("scheduler")) or compute(*a, **k))
    forked = ex.run_experiments(spindle, K, DT, 4, spec, 0.05, 300.0, workers=2)
    # the records below did come from the worker processes: the experiments, then the sweep's refinement level
    assert calls == [dask.multiprocessing.get] * 2
    assert list(serial.records) == list(forked.records) == ["prbs", "validation", "prbs_at_speed"]
    for name in serial.records:
        a, b = serial.records[name], forked.records[name]
        for field in ("u", "y", "i", "gap"):
            assert np.array_equal(getattr(a, field), getattr(b, field)), (name, field)
        assert np.array_equal(serial.excitation[name], forked.excitation[name])
    assert np.array_equal(serial.f_hz, forked.f_hz) and np.array_equal(serial.P, forked.P)
    assert len(serial.refinement.f_hz) == 2 and np.array_equal(serial.log_spaced, forked.log_spaced)
    assert np.array_equal(serial.angle_rad, forked.angle_rad)


def _short_at_speed(fn):
    """The spinning record with a shortened spin-up (the real one holds 0.5 s)."""
    def short(sp, K, dt, substeps, spec, noise_std_um, x0, speed_hz):
        return fn(sp, K, dt, substeps, spec.model_copy(update=dict(duration_s=0.03)), noise_std_um, x0, speed_hz)
    return short


def test_sweep_from_channels_is_the_serial_sweep(spindle):
    """sine_sweep = sweep_frd of the four sweep_channel runs; against an independent serial
    reference written out here (one run per channel, one-bin DFT per window)."""
    spec = _spec()
    K = initial_controller(spec, DT)
    x0 = ex.levitated_state(spindle, K, DT, 4, 0.02)
    f, P, U, Y = ex.sine_sweep(spindle, K, DT, 4, spec.sweep, 0.05, x0)
    fr, nw = ex.sweep_frequencies(spec.sweep, DT)
    ns = int(round(spec.sweep.settle_s / DT))
    Ur = np.zeros_like(U)
    Yr = np.zeros_like(Y)
    for j in range(4):
        exc, t0 = [], 0
        for fk, w in zip(fr, nw):
            e = np.zeros((ns + w, 4))
            e[:, j] = spec.sweep.amplitude_v * np.sin(2 * np.pi * fk * np.arange(ns + w) * DT)
            exc.append(e)
        rec = ex.truth_loop(spindle, K, DT, 4, sum(len(e) for e in exc), u_extra=np.vstack(exc), noise_std_um=0.05,
                            seed=spec.sweep.seed + j, x0=x0)
        for k, (fk, w) in enumerate(zip(fr, nw)):
            a = t0 + ns
            ph = np.exp(-2j * np.pi * fk * np.arange(w) * DT)
            Ur[k, :, j], Yr[k, :, j] = 2.0 / w * (ph @ rec.u[a:a + w]), 2.0 / w * (ph @ rec.y[a:a + w])
            t0 += ns + w
    assert np.array_equal(f, fr)
    np.testing.assert_allclose(U, Ur, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(Y, Yr, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(P, Yr @ np.linalg.inv(Ur), rtol=1e-9)
