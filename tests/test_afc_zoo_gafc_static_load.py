"""The comparison laws on the DC-blocked error, and the constant-speed runs' encoder angle
(issue 14, the afc item: gafc_realisations on the zoo).

zoo-s0-001 at 445 Hz: both normalised GAFCs held the rotor 84 and 157 um off centre (max gap
161 um of a 200 um clearance; the LQGi alone 7 um): the law demodulated the static load of u
(1.37 V a channel) at the tone and put a constant in r, which the LQGi's integrators turned into a
static offset.  They now adapt on the IAFC's DC blocker H.  And a constant-speed run started at
angle 0 from a rotor settled 377.5 revolutions (755 Hz, 0.5 s) reversed the unbalance force in one
sample (zoo-s0-000: a 23.5 um transient of the LQGi alone); the angle now continues.
"""

import control as ct
import numpy as np
import pytest
from scipy.signal import dlsim

from ambdesign.afc.analysis import afc_matrices, law_poles_by_speed, law_product
from ambdesign.afc.sim import AFCParams, add_afc, dc_block, dc_block_state, profile
from ambdesign.lti import freqresp
from ambdesign.sim.engine import Diagram
from ambdesign.verify.afc_scenarios import settled_angle

DT, F, N = 1e-4, 500.0, 8000
W = 2 * np.pi * F * DT
M = np.array([[1.0, 0.2, 0.0, 0.1], [0.1, 0.9, 0.2, 0.0], [0.0, 0.1, 1.1, 0.2], [0.2, 0.0, 0.1, 0.8]])


def _plant():
    z2 = ct.ss(np.eye(2, k=-1), np.eye(2, 1), np.eye(1, 2, 1), [[0.0]], DT)
    return ct.append(z2, z2, z2, z2) * ct.ss([], [], [], M, DT)


def _diagram(kind, G, mu, dist, dc_block_hz, u0):
    """u = dist + G r with the comparison law of afc/sim.py (add_afc) adapting on u; its blocker
    (corner ``dc_block_hz``, 0: none) started at the steady state of the static load ``u0``."""
    speed = np.full(N, F)
    angle = W * np.arange(N)
    d = Diagram(DT)
    d.exogenous("dist", dist)
    d.lti("G", G, ["r1"], ["g_out"])
    d.gain("sum", np.hstack([np.eye(4), np.eye(4)]), ["g_out", "dist"], ["u"])
    prm = AFCParams(kind, mu, (1,), 0, 0, None, G, 0, "u", 1, 0.0, None, dc_block_hz=dc_block_hz)
    add_afc(d, prm, speed, angle, DT, np.ones(N), np.ones(N), "r1", u0)
    out = d.run(N, log=["u", "r1"])
    return out["u"], out["r1"]


@pytest.mark.parametrize("kind", ["gafc_regressor", "gafc_mm"])
def test_the_blocked_comparison_law_leaves_the_static_load_and_is_the_lti_loop_with_h(kind):
    """With a static load u0 beside the tone: on the blocked error the law's u equals u0 plus the
    closed loop (I - G K H)^-1 tone of its LTI equivalent (6.9) with the blocker H in series
    (python-control feedback, scipy dlsim), r has no constant part, and the envelope decays between
    the slowest and fastest AFC modes law_poles_by_speed predicts for the loop H G (Gamma Phi = G^H);
    on the error itself r carries a constant (the static offset zoo-s0-001 showed)."""
    G = _plant()
    mu = 0.01
    rng = np.random.default_rng(3)
    ph = rng.uniform(0, 2 * np.pi, 4)
    tone = np.cos(W * np.arange(N)[:, None] + ph[None, :])
    u0 = np.array([1.37, 1.36, 1.38, 1.37])  # zoo-s0-001's levitated command (V), four times its 1x
    u, r = _diagram(kind, G, mu, tone + u0, 1.0, u0)
    H = dc_block(1.0, DT)
    Gk = freqresp(G, [F], DT)[0]
    A, B, C = afc_matrices(mu, [W], [law_product("gafc", Gk, W, 0.0, None, 4)])
    K = ct.ss(A, B, C, np.zeros((4, 4)), DT)
    eye = ct.ss(np.zeros((0, 0)), np.zeros((0, 4)), np.zeros((4, 0)), np.eye(4), DT)
    cl = ct.feedback(eye, G * K * H, sign=1)
    _, v, _ = dlsim((cl.A, cl.B, cl.C, cl.D, 1.0), tone)
    tol = 1e-6 if kind == "gafc_regressor" else 2e-3  # the matrix multiplication's look-up table
    assert np.max(np.abs(u - u0 - v)) <= tol
    last = slice(N - 20 * 40, N)  # 40 whole periods
    assert np.max(np.abs(r[last].mean(axis=0))) < 1e-6 * np.max(np.abs(u0))
    p_slow, p_fast = law_poles_by_speed(H * G, "gafc", mu, [F], DT, G_hat=G, fastest=True)[0]
    e = (u - u0)[: (N // 20) * 20] * np.exp(-1j * W * np.arange((N // 20) * 20))[:, None]
    env = np.linalg.norm(2 * np.abs(e.reshape(-1, 20, 4).mean(axis=1)), axis=1)
    k1, k2 = int(np.argmax(env < 0.3 * env[0])), int(np.argmax(env < 0.01 * env[0]))
    assert 0 < k1 < k2
    rate = -np.polyfit(np.arange(k1, k2) * 20.0, np.log(env[k1:k2]), 1)[0]
    assert -np.log(p_slow) / 1.05 <= rate <= -np.log(p_fast) * 1.05
    _, r_raw = _diagram(kind, G, mu, tone + u0, 0.0, u0)
    assert np.max(np.abs(r_raw[last].mean(axis=0))) > 1e-3 * np.max(np.abs(u0))


def test_the_blocker_state_holds_the_static_load():
    """dc_block_state of a constant is the blocker's fixed point: H passes nothing of it."""
    H = dc_block(1.0, DT)
    u0 = np.array([0.7, -0.2, 1.4, 0.3])
    x = dc_block_state(H, u0)
    assert np.allclose(H.A @ x + H.B @ u0, x, atol=1e-12)
    assert np.allclose(H.C @ x + H.D @ u0, 0.0, atol=1e-12)


@pytest.mark.parametrize("f, expected", [(500.0, 0.0), (755.0, np.pi), (445.0, np.pi), (395.0, np.pi), (460.0, 0.0),
                                         (123.4, 2 * np.pi * 0.7)])
def test_settled_angle_closed_form(f, expected):
    """0.5 s at 10 kHz: 250, 377.5, 222.5, 197.5, 230 and 61.7 revolutions."""
    assert settled_angle(f, 0.5, DT) == pytest.approx(expected, abs=1e-9)


@pytest.mark.parametrize("f", [755.0, 123.4, 500.0])
def test_the_continued_angle_is_the_settle_run_continued(f):
    """The angle of a run continued from the settled state is, modulo 2 pi, the angle one run of
    settle + hold would have there (the encoder's profile of spinning_state's truth_loop: 2 pi f k dt)."""
    n_settle = int(round(0.5 / DT))
    _, whole = profile([(0.5 + 0.01, f, f)], DT)
    _, hold = profile([(0.01, f, f)], DT)
    cont = hold + settled_angle(f, 0.5, DT)
    d = np.angle(np.exp(1j * (whole[n_settle:] - cont)))
    assert np.max(np.abs(d)) < 1e-9


@pytest.mark.parametrize("periods", [422.75, 222.5, 475.0])
def test_synchronous_fit_reads_the_tone_and_not_the_static_load(periods):
    """A constant 1.37 V, a 2x of 0.05 V and a 1x of 1e-3 V over a fractional number of periods
    (zoo-s0-001's gafc_realisations hold at 445 Hz: 422.75; its last 0.5 s: 222.5): synchronous_fit
    returns the 1x and the 2x to rounding, where the DFT (synchronous) reads the constant as 1x
    (2 |c| |sin(pi P)| / (pi P), its closed form); over whole periods (475) both are the tone."""
    from ambdesign.afc.sim import synchronous, synchronous_fit

    n = int(round(periods * 20))
    th = 2 * np.pi * np.arange(n) / 20 + 0.3
    amp1 = np.array([1e-3, 2e-3, 0.5e-3, 1.5e-3])
    x = 1.37 + amp1[None, :] * np.cos(th[:, None] + 0.7) + 0.05 * np.sin(2 * th[:, None])
    sl = slice(0, n)
    assert np.allclose(synchronous_fit(x, th, 1, sl), amp1, rtol=1e-9, atol=1e-12)
    assert np.allclose(synchronous_fit(x, th, 2, sl), 0.05, rtol=1e-9)
    leak = 2 * 1.37 * abs(np.sin(np.pi * periods)) / (np.pi * periods)
    dft = synchronous(x, th, 1, sl)
    if leak > 0.1 * amp1.max():
        assert np.all(np.abs(dft - amp1) > 0.2 * leak)  # the DFT's floor, near its closed form
    else:
        assert np.allclose(dft, amp1, rtol=1e-6, atol=1e-9)
