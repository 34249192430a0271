"""The measured drift of the flexible modes (issue 14: stabilise's mode shift from the model at
speed), against models built with known mode frequencies."""

import numpy as np
import pytest
from scipy.linalg import block_diag, expm

from ambdesign.stabilise.drift import Drift, flexible_modes_hz, measured_drift, pair_modes

DT = 1e-4


def modal(freqs_hz, zeta=0.01, extra=()):
    """A discrete model (ZOH, DT) with a lightly damped mode at each frequency, plus real poles."""
    blocks = []
    for f in freqs_hz:
        w = 2 * np.pi * f
        blocks.append(np.array([[0.0, 1.0], [-w * w, -2 * zeta * w]]))
    for p in extra:
        blocks.append(np.array([[p]]))
    Ac = block_diag(*blocks)
    n = Ac.shape[0]
    return expm(Ac * DT), np.ones((n, 1)), np.ones((1, n)), np.zeros((1, 1))


def test_flexible_modes_are_the_lightly_damped_poles_above_the_floor():
    A = modal([150.0, 1000.0, 2000.0], extra=(2 * np.pi * 60.0, -300.0))[0]
    # 150 Hz is below the 300 Hz floor, the real poles are not modes; damped natural frequency
    # |s| equals the undamped one for a second-order pole
    np.testing.assert_allclose(flexible_modes_hz(A, DT), [1000.0, 2000.0], rtol=1e-9)
    heavy = modal([1000.0], zeta=0.2)[0]
    assert flexible_modes_hz(heavy, DT).size == 0


def test_degenerate_pairs_merge():
    np.testing.assert_allclose(pair_modes([1000.0, 1001.0, 2000.0, 2003.0]), [1000.5, 2001.5])
    np.testing.assert_allclose(pair_modes([1000.0, 1100.0]), [1000.0, 1100.0])


def test_drift_is_the_largest_whirl_split_over_the_cells():
    m0 = modal([1000.0, 1000.5, 2000.0, 2001.0])
    ms = modal([920.0, 1090.0, 1850.0, 2170.0])
    d = measured_drift(m0, ms, DT, 500.0, 500.0)
    f0 = np.array([1000.25, 2000.5])
    expect = max(abs(920 - f0[0]) / f0[0], abs(1090 - f0[0]) / f0[0], abs(1850 - f0[1]) / f0[1],
                 abs(2170 - f0[1]) / f0[1])
    assert d.rule == "model_at_speed"
    assert d.fraction == pytest.approx(expect, rel=1e-9)
    np.testing.assert_allclose(d.low_hz, [920.0, 1850.0], rtol=1e-9)
    np.testing.assert_allclose(d.high_hz, [1090.0, 2170.0], rtol=1e-9)
    assert d.metrics()["mode_shift_fraction"] == pytest.approx(expect, rel=1e-9)


def test_a_mode_beyond_the_last_cell_is_not_a_whirl_of_it():
    """An at-speed model of the same order may show a higher mode the standstill one misses:
    2 x 2000 Hz lies outside the last cell (1000..2000 Hz: half-width a factor sqrt(2))."""
    m0 = modal([1000.0, 2000.0])
    ms = modal([960.0, 1040.0, 1950.0, 2060.0, 4000.0])
    d = measured_drift(m0, ms, DT, 500.0, 500.0)
    assert d.fraction == pytest.approx(0.04, rel=1e-9)


def test_drift_scales_to_the_top_speed_and_is_zero_without_modes():
    m0, ms = modal([1000.0]), modal([950.0, 1050.0])
    assert measured_drift(m0, ms, DT, 250.0, 500.0).fraction == pytest.approx(0.10, rel=1e-9)
    assert measured_drift(m0, ms, DT, 500.0, 400.0).fraction == pytest.approx(0.05, rel=1e-9)
    no_modes = measured_drift(modal([100.0]), ms, DT, 500.0, 500.0)
    assert (no_modes.rule, no_modes.fraction) == ("no_flexible_mode", 0.0)


def test_choose_by_the_recipe_setting():
    from ambdesign.errors import DataError
    from ambdesign.stabilise.drift import choose

    m0, ms = modal([1000.0]), modal([950.0, 1050.0])
    assert (choose(0.2, m0, ms, DT, 500.0, 500.0).rule, choose(0.2, m0, ms, DT, 500.0, 500.0).fraction) == ("recipe", 0.2)
    assert choose("auto", m0, ms, DT, 500.0, 500.0).fraction == pytest.approx(0.05, rel=1e-9)
    assert (choose("auto", m0, None, DT, float("nan"), 0.0).rule) == "no_spin"
    with pytest.raises(DataError, match="mode_shift_fraction"):
        choose("auto", m0, None, DT, float("nan"), 500.0)


def test_metrics_of_an_unmatched_mode_are_finite():
    """A standstill mode whose cell holds no at-speed mode (NaN low/high) is counted, not written as
    NaN: the artefact refuses NaN metrics, which refused the whole stabilise write (zoo s0-014)."""
    import numpy as np

    from ambdesign.stabilise.drift import Drift

    d = Drift(0.05, "model_at_speed", 500.0, 1.0, np.array([1100.0, 2000.0]), np.array([1050.0, np.nan]),
              np.array([1150.0, np.nan]))
    m = d.metrics()
    assert m["mode_shift_modes_hz"] == [1100.0] and m["mode_shift_low_hz"] == [1050.0]
    assert m["mode_shift_high_hz"] == [1150.0] and m["mode_shift_unmatched_modes"] == 1
    assert all(np.all(np.isfinite(v)) for v in m.values() if not isinstance(v, str))


# ---- per mode and whirl direction (issue 14, zoo-s0-002: the second mode drifts half as far as the first)

def gyro_rotor(f0_hz, ratios, speed_hz, zeta=0.0):
    """Continuous-time modal model of tilting disks on a massless shaft, one per mode: for each
    mode, I_d th_x'' + I_p W th_y' + k th_x = 0, I_d th_y'' - I_p W th_x' + k th_y = 0 (ratio
    I_p / I_d, natural frequency f0 at standstill), with damping ratio ``zeta``.  Returns the
    discrete (ZOH, DT) model with unit input/output on every tilt, and the closed-form whirls
    f_b,f = sqrt(f0^2 + a^2) -+ a, a = (I_p / I_d) f_spin / 2 (undamped)."""
    blocks, whirls = [], []
    W = 2 * np.pi * speed_hz
    for f0, r in zip(f0_hz, ratios):
        w0 = 2 * np.pi * f0
        G = r * W * np.array([[0.0, 1.0], [-1.0, 0.0]])  # gyroscopic (skew), per unit I_d
        K = w0 ** 2 * np.eye(2)
        Cd = 2 * zeta * w0 * np.eye(2)
        blocks.append(np.block([[np.zeros((2, 2)), np.eye(2)], [-K, -(Cd + G)]]))
        a = r * speed_hz / 2
        whirls.append((np.sqrt(f0 ** 2 + a ** 2) - a, np.sqrt(f0 ** 2 + a ** 2) + a))
    Ac = block_diag(*blocks)
    n = Ac.shape[0]
    B = np.zeros((n, 2 * len(f0_hz)))
    C = np.zeros((2 * len(f0_hz), n))
    for k in range(len(f0_hz)):
        B[4 * k + 2: 4 * k + 4, 2 * k: 2 * k + 2] = np.eye(2)
        C[2 * k: 2 * k + 2, 4 * k: 4 * k + 2] = np.eye(2)
    return (expm(Ac * DT), np.linalg.solve(Ac, (expm(Ac * DT) - np.eye(n)) @ B), C, np.zeros((C.shape[0], B.shape[1]))), whirls


def test_per_mode_drift_of_a_gyroscopic_rotor_matches_the_closed_form_whirls():
    """Two bending modes with different polar/diametral inertia ratios split by different
    fractions; the drift read off the two models equals the closed-form whirls per mode and
    direction (and scipy's eigenvalues of the continuous model), and the largest is the old
    single fraction."""
    from scipy.linalg import eigvals

    f0, ratios, spin = [1000.0, 2000.0], [1.2, 0.4], 500.0
    m0, _ = gyro_rotor(f0, ratios, 0.0)
    ms, whirls = gyro_rotor(f0, ratios, spin)
    d = measured_drift(m0, ms, DT, spin, spin)
    low = np.array([(f - b) / f for f, (b, _) in zip(f0, whirls)])
    high = np.array([(fw - f) / f for f, (_, fw) in zip(f0, whirls)])
    np.testing.assert_allclose(d.modes_hz, f0, rtol=1e-9)
    np.testing.assert_allclose(d.low_fraction, low, rtol=1e-7)
    np.testing.assert_allclose(d.high_fraction, high, rtol=1e-7)
    assert list(d.mode_rules) == [0, 0]
    assert d.fraction == pytest.approx(max(low.max(), high.max()), rel=1e-9)
    assert high[1] < 0.5 * high[0]  # the second mode drifts far less: one fraction would over-shift it
    # the closed form agrees with scipy's eigenvalues of the continuous-time model (independent check)
    W = 2 * np.pi * spin
    Ac = np.block([[np.zeros((2, 2)), np.eye(2)], [-(2 * np.pi * 1000.0) ** 2 * np.eye(2),
                                                  -1.2 * W * np.array([[0.0, 1.0], [-1.0, 0.0]])]])
    fe = np.sort(np.abs(eigvals(Ac).imag))[::2] / (2 * np.pi)
    np.testing.assert_allclose(fe, whirls[0], rtol=1e-9)


def test_shifted_models_put_each_mode_on_its_own_whirls():
    """The two design models carry every mode at f0_k (1 - low_k) and f0_k (1 + high_k) at its own
    damping, the other poles (a real pole, an unstable one) untouched."""
    f0, ratios, spin = [1000.0, 2000.0], [1.2, 0.4], 500.0
    m0, _ = gyro_rotor(f0, ratios, 0.0, zeta=0.004)
    ms, whirls = gyro_rotor(f0, ratios, spin, zeta=0.004)
    d = measured_drift(m0, ms, DT, spin, spin)
    lo, hi = d.shifted_models(m0, DT)

    def poles(A):
        s = np.log(np.linalg.eigvals(A).astype(complex)) / DT
        s = s[s.imag > 0]
        return np.sort(np.abs(s)) / (2 * np.pi), -s.real / np.abs(s)

    f_lo, z_lo = poles(lo[0])
    f_hi, z_hi = poles(hi[0])
    np.testing.assert_allclose(f_lo, np.repeat(np.array(f0) * (1 - d.low_fraction), 2), rtol=1e-8)
    np.testing.assert_allclose(f_hi, np.repeat(np.array(f0) * (1 + d.high_fraction), 2), rtol=1e-8)
    np.testing.assert_allclose(z_lo, 0.004, rtol=1e-6)
    np.testing.assert_allclose(z_hi, 0.004, rtol=1e-6)
    # the measured whirls of the damped rotor are within 1e-4 of the undamped closed form
    np.testing.assert_allclose(d.low_hz, [b for b, _ in whirls], rtol=1e-4)
    # one fraction for all modes (rule recipe): no per-mode models, DesignSet shifts by it
    assert not Drift(0.1, "recipe").per_mode and Drift(0.1, "recipe").shifted_models(m0, DT) == []


def test_per_mode_shift_equals_the_single_fraction_shift_when_the_fractions_agree():
    """shift_modes with one fraction per mode, all equal, gives the single-fraction model's bits."""
    from ambdesign.stabilise.robust import shift_modes

    m0 = modal([1000.0, 1000.5, 2000.0, 2001.0], zeta=0.005, extra=(-300.0,))
    one = shift_modes(*m0, DT, 0.08)
    each = shift_modes(*m0, DT, np.array([0.08, 0.08]), modes_hz=np.array([1000.25, 2000.5]))
    for a, b in zip(one, each):
        np.testing.assert_array_equal(a, b)


def test_unresolved_modes_mirror_or_take_the_largest_measured_drift():
    """Only the forward whirl of the first mode found: mirrored (rule 1); no at-speed mode near the
    second: the largest drift measured on any mode (rule 2); the third measured both ways (rule 0)."""
    m0 = modal([1000.0, 2000.0, 4000.0])
    ms = modal([1060.0, 3900.0, 4120.0])
    d = measured_drift(m0, ms, DT, 500.0, 500.0)
    assert list(d.mode_rules) == [1, 2, 0]
    np.testing.assert_allclose(d.low_fraction, [0.06, 0.06, 0.025], rtol=1e-9)
    np.testing.assert_allclose(d.high_fraction, [0.06, 0.06, 0.03], rtol=1e-9)
    m = d.metrics()
    assert m["mode_shift_mode_rules"] == [1, 2, 0] and m["mode_shift_unmatched_modes"] == 1
    assert all(np.all(np.isfinite(v)) for v in m.values() if not isinstance(v, str))
    # scaled to a top speed twice the record's: every drift doubles
    d2 = measured_drift(m0, ms, DT, 250.0, 500.0)
    np.testing.assert_allclose(d2.high_fraction, 2 * d.high_fraction, rtol=1e-12)


def test_the_sweep_check_finds_a_standstill_mode_the_model_misplaces():
    """Sweep FRDs of a rotor whose first mode sits 0.5 % and 2 % above the model's: the check puts
    it there (offset on the 0.1 % grid, the second mode 0).  0.5 % is within the mode's half-power
    width 2 zeta = 1 %: confirmed, the drifts unchanged; 2 % is beyond it: both of the mode's drifts
    widen by 0.02.  A sweep that stops below the second mode's cell leaves it unchecked."""
    from ambdesign.lti import freqresp
    from ambdesign.stabilise.drift import half_power_width
    from ambdesign.stabilise.robust import shift_modes

    f0, ratios, spin = [1000.0, 2000.0], [1.2, 0.4], 500.0
    m0, _ = gyro_rotor(f0, ratios, 0.0, zeta=0.005)
    ms, _ = gyro_rotor(f0, ratios, spin, zeta=0.005)
    np.testing.assert_allclose(half_power_width(m0[0], DT, np.array(f0)), 0.01, rtol=1e-6)
    f = np.geomspace(10.0, 3000.0, 89)  # the chain's sweep spacing, about 5 % at 1 kHz
    plain = measured_drift(m0, ms, DT, spin, spin)
    for off, widened in ((0.005, 0), (0.02, 1)):
        rig = shift_modes(*m0, DT, np.array([off, 0.0]), modes_hz=np.array(f0))
        d = measured_drift(m0, ms, DT, spin, spin, frd=(f, freqresp(rig, f, DT)))
        np.testing.assert_allclose(d.sweep_offset, [off, 0.0], atol=1e-12)
        np.testing.assert_allclose(d.low_fraction, plain.low_fraction + [widened * off, 0.0], rtol=1e-12)
        np.testing.assert_allclose(d.high_fraction, plain.high_fraction + [widened * off, 0.0], rtol=1e-12)
        m = d.metrics()
        assert m["mode_shift_sweep_unchecked_modes"] == 0 and m["mode_shift_sweep_widened"] == [widened, 0]
    short = f[f < 1300.0]
    d = measured_drift(m0, ms, DT, spin, spin, frd=(short, freqresp(rig, short, DT)))
    assert list(d.sweep_checked) == [True, False] and d.metrics()["mode_shift_sweep_unchecked_modes"] == 1


# ---- no bending mode to shift: the model at speed is still a design model (issue 14, zoo-s0-014)

def rigid_tilt(speed_hz, ratio=0.8, w0_hz=31.8):
    """Discrete (ZOH, DT) model of a rigid rotor's tilt on bearings of negative stiffness, per unit
    I_d: th'' = w0^2 th - (I_p / I_d) W J th' + u, th = [th_x, th_y], J = [[0, 1], [-1, 0]]
    (the complex tilt's I_d th'' - j I_p W th' + k th = 0 with k = -I_d w0^2); at speed its
    whirls are the nutation and the precession of
    :attr:`ambdesign.stabilise.drift.Drift.takes_model_at_speed`, and no bending mode."""
    W, w0 = 2 * np.pi * speed_hz, 2 * np.pi * w0_hz
    G = ratio * W * np.array([[0.0, 1.0], [-1.0, 0.0]])
    Ac = np.block([[np.zeros((2, 2)), np.eye(2)], [w0 ** 2 * np.eye(2), -G]])
    Bc, Cc = np.vstack([np.zeros((2, 2)), np.eye(2)]), np.hstack([np.eye(2), np.zeros((2, 2))])
    M = expm(np.block([[Ac, Bc], [np.zeros((2, 6))]]) * DT)
    return M[:4, :4], M[:4, 4:], Cc, np.zeros((2, 2))


def delayed_pd(kp, f_d_hz, tau_s):
    """Decentralised PD u = kp (e + (1 / w_d) s / (tau s + 1) e) (e = -y), the derivative's filter
    discretised exactly, its output held one sample (the computation delay): a strictly proper
    controller, as the LQGi is."""
    a, kd = np.exp(-DT / tau_s), kp / (2 * np.pi * f_d_hz)
    A, B, C, D = a * np.eye(2), (1 - a) * np.eye(2), -(kd / tau_s) * np.eye(2), (kp + kd / tau_s) * np.eye(2)
    Ad = np.block([[A, np.zeros((2, 2))], [C, np.zeros((2, 2))]])
    return Ad, np.vstack([B, D]), np.hstack([np.zeros((2, 2)), np.eye(2)]), np.zeros((2, 2))


def test_without_bending_modes_the_model_at_speed_is_a_design_model():
    """zoo-s0-014: the identified models have no flexible mode (rule no_flexible_mode), the LQGi
    was designed on the standstill model alone and the truth at 1500 Hz destabilised its gyroscopic
    precession, which the model at speed shows.  Here a controller stable with the standstill rigid
    rotor is unstable with it at 1000 Hz spin: the design set the stage builds must hold the model
    at speed, so that the search counts that loop (infeasible on its design model 1)."""
    from ambdesign.lti import freqresp
    from ambdesign.stabilise.robust import loop_modes
    from ambdesign.stabilise.search import DesignSet

    m0, ms = rigid_tilt(0.0), rigid_tilt(1000.0)
    K = delayed_pd(4e5, 200.0, 3e-4)
    assert loop_modes(m0, K).radius < 1.0 < loop_modes(ms, K).radius  # the premise: spin destabilises this loop
    d = measured_drift(m0, ms, DT, 1000.0, 1000.0)
    assert d.rule == "no_flexible_mode" and d.takes_model_at_speed
    f = np.geomspace(10.0, 3000.0, 40)
    ds = DesignSet(m0, DT, f, freqresp(m0, f, DT), 0.0 if d.per_mode else d.fraction, 45.0,
                   extra=tuple(d.design_models(m0, ms, DT)))
    assert len(ds.models) == 2
    assert [loop_modes(P, K).radius >= 1.0 for P in ds.models] == [False, True]
    assert d.metrics()["mode_shift_model_at_speed_design"] == 1
    # under a recipe fraction the recipe's design set, as before: no model at speed
    assert Drift(0.1, "recipe").design_models(m0, ms, DT) == []
