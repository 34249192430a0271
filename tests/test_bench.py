"""Bench physics (thesis ch. 2): instability, flexible modes, 45 degree coupling, reluctance
law linearisation, ZOH plus one-sample delay, nonlinear truth against its linearisation."""

import control as ct
import numpy as np
import pytest

from ambdesign.bench import experiments as ex
from ambdesign.bench import truth
from ambdesign.bench.pid import pid_controller
from ambdesign.bench.rotor import Segment, assemble, free_modes
from ambdesign.lti import freqresp
from ambdesign.recipe import PIDSpec

DT = 1e-4


def test_free_free_beam_against_closed_form():
    # slender uniform steel beam, no disks: first two free-free bending modes
    # (beta L = 4.730, 7.853); rotary inertia lowers them by ~(d/L)^2 only
    L, d, E, rho = 1.0, 0.01, 210e9, 7850.0
    fe = assemble([Segment(L, d)], [], [], E, rho, 0.01)
    w, _ = free_modes(fe, 4)
    A, I = np.pi * d**2 / 4, np.pi * d**4 / 64
    exact = np.array([4.7300, 7.8532]) ** 2 / L**2 * np.sqrt(E * I / (rho * A))
    # Rayleigh beam (rotary inertia) sits slightly below Euler-Bernoulli: within 1.5 %
    assert np.allclose(w[:2], 0, atol=1e-6)
    assert np.all(np.abs(w[2:4] / exact - 1) < 2e-3)
    assert np.all(w[2:4] < exact)


def test_unstable_poles_count_and_sign(spindle):
    A, _, _ = spindle.continuous(0.0)
    s = np.linalg.eigvals(A)
    uns = s[s.real > 1e-6]
    assert len(uns) == 4  # two rigid-body modes per plane, pushed unstable by k_s > 0
    assert np.allclose(uns.imag, 0, atol=1e-6)  # real (divergent), not oscillatory
    f = np.sort(uns.real) / (2 * np.pi)
    assert 30 < f[0] < 200 and 30 < f[-1] < 200
    Ad = spindle.discrete(0.0, DT)[0]
    assert np.sum(np.abs(np.linalg.eigvals(Ad)) > 1 + 1e-9) == 4


def test_flexible_modes_in_band(spindle):
    A, _, _ = spindle.continuous(0.0)
    s = np.linalg.eigvals(A)
    f = np.abs(s[s.imag > 1]) / (2 * np.pi)
    for target in (1100.0, 2000.0):
        assert np.min(np.abs(f - target)) / target < 0.05
    # gyroscopic splitting at 500 Hz spin: forward and backward whirl apart by > 5 %
    s5 = np.linalg.eigvals(spindle.continuous(500.0)[0])
    f5 = np.abs(s5[s5.imag > 1]) / (2 * np.pi)
    near = np.sort(f5[np.abs(f5 - 1100) < 250])
    assert len(near) >= 2 and (near[-1] - near[0]) / 1100 > 0.05


def test_reluctance_law_linearisation(spindle):
    km, i0, g0 = spindle.km[0], spindle.i0[0], spindle.g0[0]

    def force(q, i):
        return km * ((i0 + i) ** 2 / (g0 - q) ** 2 - (i0 - i) ** 2 / (g0 + q) ** 2)

    h = 1e-9
    assert force(0, 0) == 0
    assert (force(h, 0) - force(-h, 0)) / (2 * h) == pytest.approx(spindle.ks[0], rel=1e-6)
    assert (force(0, 1e-6) - force(0, -1e-6)) / 2e-6 == pytest.approx(spindle.ki[0], rel=1e-6)
    assert spindle.ks[0] > 0  # force grows in the direction of displacement
    assert force(0, i0) == pytest.approx(1400.0)  # front capacity


def test_45_degree_coupling(spindle):
    A, B, C, D = spindle.discrete(0.0, DT)
    G = freqresp((A, B[:, :4], C, D[:, :4]), [20.0], DT)[0]  # well below the modes
    # actuator v (u1) sits at +45 deg between x and y: equal push on both front sensor axes
    assert abs(G[0, 0]) == pytest.approx(abs(G[1, 0]), rel=1e-10)  # exact symmetry, accurate freqresp
    # w (u2) at 135 deg: x and y of opposite sign, same magnitude
    assert G[0, 1] == pytest.approx(-G[1, 1], rel=1e-10)
    # truly MIMO: front actuators move the rear sensors strongly too
    assert abs(G[2, 0]) > 0.2 * abs(G[0, 0])


def test_zoh_and_delay_against_c2d(spindle):
    Ac, Bc, Cc = spindle.continuous(100.0)
    A, B, C, D = spindle.discrete(100.0, DT)
    Pz = ct.c2d(ct.ss(Ac, Bc[:, :4], Cc, np.zeros((4, 4))), DT, "zoh")
    n = Ac.shape[0]
    # x_c+ = Ad x_c + Bd u_prev, u_prev+ = u: the plant in series after a one-sample delay
    np.testing.assert_allclose(A[:n, :n], Pz.A, rtol=0, atol=1e-12 * np.abs(Pz.A).max())
    np.testing.assert_allclose(A[:n, n:], Pz.B, rtol=0, atol=1e-12 * np.abs(Pz.B).max())
    np.testing.assert_array_equal(B[n:, :4], np.eye(4))
    np.testing.assert_array_equal(A[n:], 0)
    f = np.array([10, 300, 1100, 2500.0])
    z = np.exp(2j * np.pi * f * DT)
    Gd = freqresp((A, B[:, :4], C, D[:, :4]), f, DT)
    Gz = freqresp((Pz.A, Pz.B, Pz.C, Pz.D), f, DT) / z[:, None, None]
    np.testing.assert_allclose(Gd, Gz, rtol=1e-8)
    # two samples of delay from command to measurement: CB = 0, C A B != 0
    Bu = B[:, :4]
    assert np.abs(C @ Bu).max() == 0
    # within the first held sample the amplifier, rotor and sensor lags let only a trace through
    assert np.abs(C @ A @ Bu).max() < 0.05 * np.abs(C @ A @ A @ Bu).max()


def test_truth_simulation_matches_linearisation(spindle):
    """Small PRBS in closed loop, no gravity: nonlinear truth vs the linear high-order plant."""
    K = pid_controller(PIDSpec(), DT)
    from ambdesign.recipe import BenchPlant
    from ambdesign.bench.spindle import build_spindle

    from ambdesign.recipe import UnbalanceSpec

    # no gravity and no runout: the linearisation point is the centre, at rest
    sp = build_spindle(BenchPlant(gravity_m_per_s2=0.0, unbalance=UnbalanceSpec(runout_um=0.0)))
    spec = ex.PRBSSpec(amplitude_v=0.02)
    n = 4000
    exc = ex.prbs(n, spec, 1)
    lin = ex.truth_loop(sp.discrete(0.0, DT), K, DT, 1, n, u_extra=exc)
    errs = []
    for sub in (4, 8):
        nl = ex.truth_loop(sp, K, DT, sub, n, u_extra=exc)
        errs.append(np.sqrt(np.mean((nl.y - lin.y) ** 2)) / np.sqrt(np.mean(lin.y**2)))
    # the integrator is second order: halving the sub-step quarters the error (measured 0.32 %, 0.08 %)
    assert errs[0] < 5e-3
    assert 3.0 < errs[0] / errs[1] < 5.0


def test_initial_state_rests_on_touchdown():
    from ambdesign.bench.spindle import build_spindle
    from ambdesign.recipe import BenchPlant, UnbalanceSpec

    spindle = build_spindle(BenchPlant(unbalance=UnbalanceSpec(runout_um=0.0)))
    x0 = truth.initial_state(spindle, -spindle.clearance_m)
    y, c, g = np.zeros(4), np.zeros(4), np.zeros(2)
    truth.spindle_output(*truth.pack(spindle, DT, 4), x0, np.zeros(4), 0.0, y, c, g)
    np.testing.assert_allclose(g, 200.0, rtol=1e-9)
    np.testing.assert_allclose(y[[1, 3]], -200.0, rtol=1e-9)  # rigid drop along y reads at both sensors
    np.testing.assert_allclose(y[[0, 2]], 0.0, atol=1e-9)


def test_spinning_truth_matches_linearisation():
    """At 500 Hz spin (gyroscopic coupling propagated exactly, truth.gyro_table): the nonlinear
    truth against the linear high-order plant at that speed, closed loop, small PRBS, no gravity,
    no unbalance.  (The former extrapolated gyroscopic force diverged here.)"""
    from ambdesign.bench.spindle import build_spindle
    from ambdesign.recipe import BenchPlant, UnbalanceSpec

    K = pid_controller(PIDSpec(), DT)
    sp = build_spindle(BenchPlant(gravity_m_per_s2=0.0, unbalance=UnbalanceSpec(eccentricity_um=0.0, runout_um=0.0)))
    spec = ex.PRBSSpec(amplitude_v=0.02)
    n = 4000
    exc = ex.prbs(n, spec, 1)
    lin = ex.truth_loop(sp.discrete(500.0, DT), K, DT, 1, n, u_extra=exc)
    errs = []
    for sub in (4, 8):
        nl = ex.truth_loop(sp, K, DT, sub, n, u_extra=exc, speed_hz=500.0)
        assert np.all(np.isfinite(nl.y))
        errs.append(np.sqrt(np.mean((nl.y - lin.y) ** 2)) / np.sqrt(np.mean(lin.y**2)))
    assert errs[0] < 5e-3
    assert 3.0 < errs[0] / errs[1] < 5.0
