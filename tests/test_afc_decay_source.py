"""The decay check's prediction (verify, ``_decay``): which loop predicts it, and that the predicted
envelope is the one a brute-force simulation of that loop with the IAFC law gives.

References: the IAFC law simulated sample by sample as ambdesign.afc.sim runs it (6.17, 6.18:
coefficients a, b adapted with the lagged regressors, the output on the advanced ones), written out
here by hand; the dominant closed-loop pole from the eigenvalues of the loop in a basis built here."""

import control as ct
import numpy as np
import pytest

from ambdesign.afc.analysis import AT_SPEED_MODELS, at_speed_loop_model, dominant_poles_by_speed
from ambdesign.verify import afc_scenarios as A


def test_the_model_at_speed_comes_before_the_standstill_sweep():
    assert A.decay_prediction_source(True, True) == 1  # a model at this speed: it, even where the sweep covers
    assert A.decay_prediction_source(True, False) == 1
    assert A.decay_prediction_source(False, True) == 2  # no model at this speed: the sweep's tone correction
    assert A.decay_prediction_source(False, False) == 0  # neither: the standstill model
    assert set(A.DECAY_SOURCES) == {0, 1, 2}


def test_the_at_speed_loop_is_the_model_closer_to_the_spinning_record():
    assert at_speed_loop_model({"model_at_speed": 0.535, "arx_realisation_at_speed": 0.054}) == (
        "arx_realisation_at_speed", "closest_to_speed_record")
    assert at_speed_loop_model({"model_at_speed": 0.02, "arx_realisation_at_speed": 0.05})[0] == "model_at_speed"
    # a tie keeps the reduced model; NaN (not checked) is no candidate; nothing checked: the reduced model
    assert at_speed_loop_model({"model_at_speed": 0.1, "arx_realisation_at_speed": 0.1})[0] == "model_at_speed"
    assert at_speed_loop_model({"model_at_speed": np.nan, "arx_realisation_at_speed": 0.3})[0] == AT_SPEED_MODELS[1]
    assert at_speed_loop_model({}) == ("model_at_speed", "no_speed_record_check")


def _loop(dt):
    """A 2-channel loop G F_R: a lightly damped pair at 520 Hz (near the tones) beside a first-order lag,
    coupled by a smaller lag; [[s11, s12], [s12, s11]] realised by stacking the four SISO systems."""
    w0, z0 = 2 * np.pi * 520.0, 0.05
    res = ct.c2d(ct.tf([w0**2], [1, 2 * z0 * w0, w0**2]), dt, "zoh")
    lag = ct.c2d(ct.tf([1.0], [1 / (2 * np.pi * 150.0), 1]), dt, "zoh")
    s11, s12 = ct.ss(0.8 * lag + 0.3 * res), ct.ss(0.15 * lag)
    G4 = ct.append(s11, s12, s12, s11)  # inputs (u1, u2, u1, u2), outputs summed to (y1, y1, y2, y2)
    Bm = np.array([[1.0, 0], [0, 1], [1, 0], [0, 1]])
    Cm = np.array([[1.0, 1, 0, 0], [0, 0, 1, 1]])
    return ct.ss(G4.A, G4.B @ Bm, Cm @ G4.C, Cm @ G4.D @ Bm, dt)


def _brute_force(L, mu, d1, d2, f, dt, n, on, D):
    """e = L r + e_d, e_d = Re(D e^{j theta}), with the IAFC law of ambdesign.afc.sim sample by sample:
    a+ = a - mu e sin(theta(k - d2)), b+ = b - mu e cos(theta(k - d2)),
    r = a sin(theta + w d1) + b cos(theta + w d1), adaptation and output on from sample ``on``."""
    Ad, Bd, Cd, Dd = (np.asarray(m, float) for m in (L.A, L.B, L.C, L.D))
    th = 2 * np.pi * f * dt * np.arange(n)
    w = 2 * np.pi * f * dt
    x = np.zeros(Ad.shape[0])
    a, b = np.zeros(Cd.shape[0]), np.zeros(Cd.shape[0])
    e_out = np.zeros((n, Cd.shape[0]))
    for k in range(n):
        r = (a * np.sin(th[k] + w * d1) + b * np.cos(th[k] + w * d1)) if k >= on else np.zeros_like(a)
        e = Cd @ x + Dd @ r + (D * np.exp(1j * th[k])).real
        e_out[k] = e
        if k >= on:
            lag = 2 * np.pi * f * dt * (k - d2)
            a, b = a - mu * e * np.sin(lag), b - mu * e * np.cos(lag)
        x = Ad @ x + Bd @ r
    return e_out, th


@pytest.mark.parametrize("f", [480.0, 505.0])
def test_the_predicted_envelope_is_the_brute_force_decay_of_its_loop(f):
    """predicted_envelope_rate (every mode: the loop's own pair at 520 Hz is near the tone) against the
    same 10 %-0.1 % fit of the envelope of a sample-by-sample simulation of the same loop and law; and the
    dominant AFC pole (dominant_poles_by_speed) against the eigenvalues of the loop written out here."""
    dt, mu, d = 1e-4, 0.02, 6
    L = _loop(dt)
    n, on = 6000, 600
    D = np.array([1.0 + 0.5j, -0.3 + 0.8j])
    e, th = _brute_force(L, mu, d, 0, f, dt, n, on, D)
    t, env, a0 = A.decay_envelope(e, th, f, dt, on)
    measured = A.measured_rate(env, 1, t=t, a0=a0)
    assert np.isfinite(measured)
    predicted = A.predicted_envelope_rate(L, mu, d, e, th, f, dt, on, n, every_mode=True)
    # the same linear loop and the same fit: agreement to round-off (measured 1.3e-15 at 480 Hz, 1.1e-13 at 505 Hz)
    assert predicted == pytest.approx(measured, rel=1e-11)
    # here no mode lies mostly in the AFC states (the pair at 520 Hz shares them), as on zoo-s0-000's sweep loop
    # at 755 Hz: the AFC modes alone give no envelope to fit
    assert np.isnan(A.predicted_envelope_rate(L, mu, d, e, th, f, dt, on, n))


def test_the_dominant_afc_pole_is_that_of_the_loop_written_out():
    """dominant_poles_by_speed against the eigenvalues of the loop [x_L; x_K] built here from the forward
    form of (6.19) (per channel the pair s(t), s(t-1) of s = z / (z^2 - 2 cos w z + 1) e), on a loop whose
    AFC modes are distinct (the lag alone: no mode of the loop near the tone)."""
    dt, mu, d, f = 1e-4, 0.02, 6, 480.0
    lag = ct.ss(ct.c2d(ct.tf([1.0], [1 / (2 * np.pi * 150.0), 1]), dt, "zoh"))
    L = ct.ss(np.kron(np.eye(2), lag.A), np.kron([[1.0, 0.2], [0.2, 1.0]], lag.B), np.kron(np.eye(2), lag.C),
              np.zeros((2, 2)), dt)
    w = 2 * np.pi * f * dt
    c = np.array([-mu * np.cos(w * (d + 1)), mu * np.cos(w * d)])
    Ak1 = np.array([[2 * np.cos(w), -1.0], [1.0, 0.0]])
    Ak, Bk, Ck = np.kron(np.eye(2), Ak1), np.kron(np.eye(2), [[1.0], [0.0]]), np.kron(np.eye(2), c[None, :])
    Ad, Bd, Cd = (np.asarray(m, float) for m in (L.A, L.B, L.C))
    Acl = np.block([[Ad, Bd @ Ck], [Bk @ Cd, Ak]])
    lam, V = np.linalg.eig(Acl)
    part = np.abs(V * np.linalg.inv(V).T)
    afc = part[Ad.shape[0]:].sum(axis=0) / part.sum(axis=0) > 0.5
    assert afc.sum() == 4  # two channels, one tone: four AFC modes
    assert dominant_poles_by_speed(L, mu, [f], d, dt)[0] == pytest.approx(np.abs(lam[afc]).max(), rel=1e-10)
    assert np.abs(lam[afc]).max() < 1.0
