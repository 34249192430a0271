"""The IAFC's start-up kick (issue 18) and its DC blocker (ambdesign.afc.sim.dc_block_corner_hz).

The bench's IAFC started from rest kicked y4 by +51 um (spin_500hz max gap 43.7 um against 4.0
for the LQGi alone): its law demodulates the static load of u (gravity) into a spurious tone of
amplitude mu |u_0| / (2 sin(w / 2)).  The closed form is checked on the law alone, the blocker
against scipy, and the kick on the truth plant with the bench's own afc design model.
"""

import dataclasses

import control as ct
import numpy as np
import pytest
import scipy.signal as sig

from ambdesign.afc import sim
from ambdesign.sim.engine import Diagram


def _law_alone(prm, n, w, e_const, e_dc=None):
    """The IAFC's law with a constant error e_const (no plant, F_R = I): its output r over n samples."""
    dt = 1e-4
    angle = w * np.arange(n)
    speed = np.full(n, w / (2 * np.pi * dt))
    d = Diagram(dt)
    d.constant("e", np.asarray(e_const, float))
    on = np.ones(n)
    sim.add_afc(d, dataclasses.replace(prm, error="e"), speed, angle, dt, on, on, "r", e_dc)
    return d.run(n, log=["r"])["r"]


@pytest.mark.parametrize("w", [0.0126, 0.05, 0.314])  # 20, 80, 500 Hz at 10 kHz
def test_constant_error_leaks_as_a_tone_of_the_closed_form_amplitude(w):
    """Without the blocker a constant error u_0 gives r = -mu u_0 (sin(w t + w/2) - sin(w/2)) / (2 sin(w/2))
    (the derivation in dc_block_corner_hz, d = 0); with it the constant is never adapted on."""
    mu, n = 0.04, 4000
    F_R = ct.ss([], [], [], np.eye(4), 1e-4)
    prm = sim.AFCParams("iafc", mu, (1,), 0, 0, F_R)
    u0 = np.array([0.18, 0.17, 0.33, 0.32])
    r = _law_alone(prm, n, w, u0)
    t = np.arange(n)
    # r(t) = a(t) sin(w t) + b(t) cos(w t), a and b summed over samples 0 .. t-1
    expect = -mu * u0[None, :] * (np.sin(w * t + w / 2) - np.sin(w / 2))[:, None] / (2 * np.sin(w / 2))
    assert np.allclose(r, expect, atol=1e-9 * mu / w)
    amp = mu * np.abs(u0) / (2 * np.sin(w / 2))
    assert np.allclose(np.abs(r).max(axis=0), amp + mu * np.abs(u0) / 2, rtol=2e-2)
    blocked = _law_alone(dataclasses.replace(prm, dc_block_hz=1.0), n, w, u0, e_dc=u0)
    assert np.abs(blocked).max() < 1e-9 * amp.max()


def test_dc_block_against_scipy():
    """H(z) = (1 - z^-1) / (1 - rho z^-1): the state space against scipy.signal.freqz; zero at DC,
    at the bench's corner (speed_min 20 Hz / 20 = 1 Hz) 2.9 deg of lead and -0.008 dB at 20 Hz."""
    dt, fc = 1e-4, sim.dc_block_corner_hz(20.0)
    assert fc == pytest.approx(1.0)
    H = sim.dc_block(fc, dt, n=1)
    rho = np.exp(-2 * np.pi * fc * dt)
    f = np.array([0.0, 0.3, 1.0, 20.0, 100.0, 500.0])
    _, h = sig.freqz([1.0, -1.0], [1.0, -rho], worN=2 * np.pi * f * dt)
    mine = np.array([complex(np.squeeze(H(np.exp(2j * np.pi * x * dt)))) for x in f])
    assert np.allclose(mine, h, atol=1e-12)
    assert abs(mine[0]) < 1e-12
    # against s / (s + w_c): the discrete phase differs by O((2 pi f dt)^2) (measured 1.3e-5 relative); the gain
    # by the unnormalised matched pole's exact factor e^{pi fc dt} (+0.0027 dB), which leaves 2e-7 dB
    assert np.degrees(np.angle(mine[3])) == pytest.approx(np.degrees(np.arctan(fc / 20.0)), rel=1e-4)
    assert 20 * np.log10(abs(mine[3])) == pytest.approx(
        -10 * np.log10(1 + (fc / 20.0) ** 2) + 20 * np.log10(np.e) * np.pi * fc * dt, abs=1e-5)  # -0.008 dB
    # started at the steady state of a constant input, its output stays at zero
    x = sim.dc_block_state(sim.dc_block(fc, dt), np.array([0.2, -0.1, 0.3, 0.0]))
    assert np.allclose(x, -np.array([0.2, -0.1, 0.3, 0.0]))


def _bench_design(stage_chain):
    from ambdesign.artefacts import AFCArtefact, StabiliseArtefact
    from ambdesign.verify.afc_scenarios import AFCDesign

    _, out = stage_chain("afc")
    return AFCDesign(AFCArtefact.read(out / "afc.h5")), StabiliseArtefact.read(out / "stabilise.h5").lqgi.to_control()


def test_startup_kick_on_the_truth(spindle, stage_chain):
    """Spin-up from rest (0 -> 500 Hz in 5 s, first 0.4 s, no noise) on the bench truth with the
    small chain's IAFC: with its DC blocker the largest gap stays within 1.5 times the LQGi
    alone's; adapting on u itself (the former law) the rotor is pulled > 10 times as far."""
    from ambdesign.verify.afc_scenarios import _params

    des, K = _bench_design(stage_chain)
    dt, sub = des.G.dt, 4
    speed, angle = sim.profile([(5.0, 0.0, 500.0)], dt)
    n = int(0.4 / dt)
    speed, angle = speed[:n], angle[:n]
    x0 = sim.spinning_state(spindle, K, dt, sub, 0.0, 0.0)
    assert np.abs(x0["u_dc"]).max() > 0.1  # the static load the LQGi holds (V)
    lq = sim.run(spindle, des.Kr1, speed, angle, dt, sub, 0.0, 1, x0, sim.AFCParams("none"))
    prm = _params("iafc", des, 500.0, 0)
    assert prm.dc_block_hz == pytest.approx(sim.dc_block_corner_hz(20.0))
    new = sim.run(spindle, des.Kr1, speed, angle, dt, sub, 0.0, 1, x0, prm)
    old = sim.run(spindle, des.Kr1, speed, angle, dt, sub, 0.0, 1, x0, dataclasses.replace(prm, dc_block_hz=0.0))
    g_lq, g_new, g_old = (float(o["gap"].max()) for o in (lq, new, old))
    assert g_new < 1.5 * g_lq, (g_lq, g_new, g_old)
    assert g_old > 10 * g_lq, (g_lq, g_new, g_old)
