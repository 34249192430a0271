"""The check of the models identified at speed against the spinning record's own estimate
(ambdesign.identify.speed): the indirect closed-loop estimate against the plant's frequency
response by python-control, and the ranking of a model that lacks the mode next to the tone."""

import control as ct
import numpy as np
import pytest

from ambdesign.identify.speed import BAND_BINS, check_models_at_speed, record_frd


def _plant(dt, with_pair=True):
    """2 x 2: a first-order lag on the diagonal, a light coupling, and a lightly damped pair at 740 Hz
    (the mode the reduced model at speed lost on zoo-s0-000) in channel 1."""
    lag = ct.c2d(ct.tf([1.0], [1 / (2 * np.pi * 200.0), 1]), dt, "zoh")
    w0 = 2 * np.pi * 740.0
    pair = ct.c2d(ct.tf([0.4 * w0**2], [1, 2 * 0.03 * w0, w0**2]), dt, "zoh")
    s11 = ct.ss(lag + pair) if with_pair else ct.ss(lag)
    s22, s12 = ct.ss(lag), ct.ss(0.2 * lag)
    G4 = ct.append(s11, s12, s12, s22)
    Bm = np.array([[1.0, 0], [0, 1], [1, 0], [0, 1]])
    Cm = np.array([[1.0, 1, 0, 0], [0, 0, 1, 1]])
    return ct.ss(G4.A, G4.B @ Bm, Cm @ G4.C, Cm @ G4.D @ Bm, dt)


def _record(P, dt, n, seed=0):
    """The closed loop u = -k y + r with a PRBS-like r on each input and white noise on y."""
    rng = np.random.default_rng(seed)
    r = np.sign(rng.standard_normal((n, 2))) * 0.3
    v = 0.02 * rng.standard_normal((n, 2))
    A, B, C = (np.asarray(m, float) for m in (P.A, P.B, P.C))
    k = 0.5
    x = np.zeros(A.shape[0])
    u, y = np.zeros((n, 2)), np.zeros((n, 2))
    for i in range(n):
        y[i] = C @ x + v[i]  # D = 0 (zoh of strictly proper systems)
        u[i] = -k * y[i] + r[i]
        x = A @ x + B @ u[i]
    return r, u, y


def test_the_record_estimate_is_the_plant_response():
    dt, n = 1e-4, 60000
    P = _plant(dt)
    r, u, y = _record(P, dt, n)
    f, Pe = record_frd(r, u, y, dt, 2000)
    band = (f > 600) & (f < 900)
    Pt = np.moveaxis(ct.frequency_response(P, 2 * np.pi * f[band]).complex, -1, 0)  # python-control: (F, 2, 2)
    err = np.linalg.norm(Pe[band] - Pt, axis=(1, 2)) / np.linalg.norm(Pt, axis=(1, 2))
    assert np.median(err) < 0.03


def test_a_model_without_the_mode_near_the_tone_scores_worse_than_the_plant():
    dt, n, f0 = 1e-4, 60000, 755.0
    P, P_cut = _plant(dt), _plant(dt, with_pair=False)
    r, u, y = _record(P, dt, n, seed=3)
    as_tuple = lambda S: (S.A, S.B, S.C, S.D)  # noqa: E731
    chk = check_models_at_speed({"cut": as_tuple(P_cut), "plant": as_tuple(P)}, r, u, y, f0, dt, 0.15)
    assert chk.best() == "plant"
    assert chk.errors["plant"] < 2 * chk.noise + 0.01  # the true plant: at the estimate's own scatter
    assert chk.errors["cut"] > 10 * chk.errors["plant"]
    assert chk.band_hz == pytest.approx((0.85 * f0, 1.15 * f0))
    assert len(chk.f_hz) == pytest.approx(BAND_BINS, abs=3)  # the resolution rule: BAND_BINS bins in the band
    assert not np.any(np.abs(chk.f_hz - f0) <= chk.resolution_hz)  # the tone's own bin is left out
