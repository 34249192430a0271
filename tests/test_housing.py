"""The housing on elastic mounts and its accelerometer (issue 18, thesis Fig. 6.18): the kernel's
housing against closed forms, the coupling's sign against the rotor's weight, and the rotor's
results unchanged by it (one-way coupling)."""

import numpy as np
import pytest
import scipy.signal as sig

from ambdesign.bench import experiments as ex
from ambdesign.bench import truth
from ambdesign.bench.pid import pid_controller
from ambdesign.bench.spindle import Housing, build_spindle
from ambdesign.recipe import BenchPlant, PIDSpec

DT = 1e-4


@pytest.fixture(scope="module")
def bench():
    sp = build_spindle(BenchPlant())
    return sp, pid_controller(PIDSpec(), DT)


def test_defaults_follow_their_rules(bench):
    sp = bench[0]
    hs = sp.housing
    assert hs.mass_kg == pytest.approx(10 * sp.mass_kg)
    length = sp.fe.z.max() - sp.fe.z.min()
    assert hs.inertia_kgm2 == pytest.approx(hs.mass_kg * length**2 / 12)
    M, C, K = hs.matrices()
    # mounts at the ends, symmetric about the centre: translation decoupled, at 20 Hz, 5 % damping
    assert abs(K[0, 1]) < 1e-9 * K[0, 0]
    assert np.sqrt(K[0, 0] / M[0, 0]) / (2 * np.pi) == pytest.approx(20.0)
    assert C[0, 0] / (2 * np.sqrt(K[0, 0] * M[0, 0])) == pytest.approx(0.05)
    assert hs.accelerometer_m == pytest.approx(BenchPlant().front_bearing.position_m)
    assert BenchPlant(housing=None) and build_spindle(BenchPlant(housing=None)).housing is None


def _drive(sp, force, n, n_sub=4):
    """The kernel's housing substep driven by a prescribed bearing force ``force(t)`` (4, on the
    rotor along v/w) for ``n`` samples, through the packed record; returns the accelerometer per
    sample (n x 2: the mean acceleration over the sample, as the kernel's)."""
    f, hdr = truth.pack(sp, DT, n_sub)
    x = np.zeros(truth.n_state(sp))
    hb, ho, h = hdr[15], truth.housing_offset(sp), DT / n_sub
    out = np.zeros((n, 2))
    fb = np.zeros(4)
    t = np.arange(n) * DT
    for k in range(n):
        v0 = [x[ho + 2] + f[hb + 1] * x[ho + 3], x[ho + 6] + f[hb + 1] * x[ho + 7]]
        for s in range(n_sub):
            fb[:] = force(t[k] + s * h)
            truth._housing_substep.py_func(f, hb, x, ho, fb, np.zeros(4), np.zeros(4), h, k + s > 0)
        out[k] = [(x[ho + 2] + f[hb + 1] * x[ho + 3] - v0[0]) / DT, (x[ho + 6] + f[hb + 1] * x[ho + 7] - v0[1]) / DT]
    return out


def test_one_dof_steady_state_against_the_closed_form():
    """A housing whose tilt is decoupled (mounts symmetric about the centre), the force and the
    accelerometer at the centre: |a| = w^2 |F| / |k - m w^2 + j c w| (times the averaging ADC's
    sinc over one sample), for a force along v at the front bearing placed at the centre."""
    spec = BenchPlant()
    sp = build_spindle(spec)
    m, k, c = 100.0, 4e6, 2e3  # per mount k/2, c/2: 31.8 Hz, 1.6 % damping
    zc = float(sp.fe.z[sp.bearing_nodes[0]])
    sp.housing = Housing(mass_kg=m, inertia_kgm2=3.0, centre_m=zc, mount_positions_m=(zc - 0.2, zc + 0.2),
                         mount_stiffness_n_per_m=k / 2, mount_damping_ns_per_m=c / 2, accelerometer_m=zc)
    f0, F = 180.0, 50.0
    w = 2 * np.pi * f0
    n = 4000  # 0.4 s; the mount transient (time constant 2 m / c = 0.1 s) is fitted out below
    a = _drive(sp, lambda t: np.array([F * np.sin(w * t), 0.0, 0.0, 0.0]), n, n_sub=4)
    # the reaction of a force F along v (45 deg between x and y) on the housing: -F/sqrt2 in x and in y
    expect = w**2 * (F / np.sqrt(2)) / abs(k - m * w**2 + 1j * c * w) * abs(np.sinc(f0 * DT))
    tail = slice(n - 2000, n)
    tt = np.arange(n)[tail] * DT
    for p in range(2):
        # least-squares amplitude of the 1x line over the tail (the mount transient decays as exp(-t c / 2m))
        X = np.column_stack([np.sin(w * tt), np.cos(w * tt), np.exp(-c / (2 * m) * tt) * np.sin(np.sqrt(k / m) * tt),
                             np.exp(-c / (2 * m) * tt) * np.cos(np.sqrt(k / m) * tt)])
        coef = np.linalg.lstsq(X, a[tail, p], rcond=None)[0]
        assert np.hypot(*coef[:2]) == pytest.approx(expect, rel=2e-3)
    # the sign: a force on the rotor along +v pushes the housing along -v (reaction)
    # (sample k is the mean over [t_k, t_k + dt]: centred half a sample later)
    phase = np.angle(np.mean(a[tail, 0] * np.exp(-1j * w * tt)) * 2j)  # of a = A sin(w t + phase)
    frf = sp.housing.accel_frf([f0], zc)[0] * (-F / np.sqrt(2)) * np.exp(0.5j * w * DT)
    assert np.angle(frf) == pytest.approx(phase, abs=0.01)


def test_two_dof_against_the_frf(bench):
    """The bench's default housing (translation and tilt coupled through the offset accelerometer),
    driven at the rear bearing along w: the steady 1x line against :meth:`Housing.accel_frf`."""
    sp = bench[0]
    f0, F = 90.0, 20.0
    w = 2 * np.pi * f0
    n = 30000  # 3 s: the 20 Hz mount mode at 5 % damping decays as exp(-6.3 t)
    a = _drive(sp, lambda t: np.array([0.0, 0.0, 0.0, F * np.cos(w * t)]), n, n_sub=1)
    tail = slice(n - 10000, n)
    tt = np.arange(n)[tail] * DT
    zr = float(sp.fe.z[sp.bearing_nodes[1]])
    H = sp.housing.accel_frf([f0], zr)[0] * np.sinc(f0 * DT) * np.exp(0.5j * w * DT)  # ADC: mean over the sample
    R = sp.T[:2, :2]  # f_xy = R^T f_vw: a force along w has x component R[1, 0], y component R[1, 1]
    for p in range(2):
        z = 2 * np.mean(a[tail, p] * np.exp(-1j * w * tt))  # complex amplitude of a = Re(z e^{jwt})
        want = H * (-F * R[1, p])
        assert abs(z - want) < 3e-3 * abs(want)


def test_static_sag_carries_the_rotor_weight(bench):
    """Levitated at rest with gravity: the bearings carry the rotor's weight, whose reaction sags
    the housing by m_r g / k_mounts (downwards, -y) and tilts it by the moment about its centre."""
    sp, K = bench
    rec = ex.truth_loop(sp, K, DT, 4, int(3.0 / DT))
    x = rec.final["plant"]
    ho = truth.housing_offset(sp)
    M, C, Km = sp.housing.matrices()
    # the static generalised force: the rotor weight at its centre of mass, reacted through the bearings
    t = np.zeros(sp.fe.Mp.shape[0])
    t[0::2] = 1.0
    load = sp.fe.Mp @ t  # consistent gravity load per unit g: node forces (even DOFs)
    zg = float(load[0::2] @ sp.fe.z / load[0::2].sum())
    g = np.array([-sp.mass_kg * sp.gravity, -sp.mass_kg * sp.gravity * (zg - sp.housing.centre_m)])
    q = np.linalg.solve(Km, g)
    assert K is not None and abs(Km[0, 1]) < 1e-9 * Km[0, 0]  # symmetric mounts: the translation alone carries the weight
    assert x[ho + 4] == pytest.approx(q[0], rel=2e-3)  # y-plane translation: -m_r g / k_mounts
    assert x[ho + 5] == pytest.approx(q[1], rel=5e-2)  # tilt: the weight's moment about the centre
    assert abs(x[ho]) < 1e-3 * abs(q[0])  # nothing in x
    assert np.abs(rec.gap).max() < sp.clearance_m * 1e6


def test_one_way_the_rotor_is_unchanged(bench):
    """With and without the housing, at speed with unbalance and noise: the rotor's signals bit for
    bit equal (one-way coupling), the accelerometer zero without a housing and alive with one."""
    sp, K = bench
    sp0 = build_spindle(BenchPlant(housing=None))
    x0 = ex.levitated_state(sp, K, DT, 4, 0.1)
    x00 = ex.levitated_state(sp0, K, DT, 4, 0.1)
    a = ex.truth_loop(sp, K, DT, 4, 2000, speed_hz=500.0, noise_std_um=sp.noise_std_um, seed=3, x0=x0)
    b = ex.truth_loop(sp0, K, DT, 4, 2000, speed_hz=500.0, noise_std_um=sp.noise_std_um, seed=3, x0=x00)
    for k in ("u", "y", "i", "gap"):
        assert np.array_equal(getattr(a, k), getattr(b, k))
    ho = truth.housing_offset(sp)
    assert np.all(b.final["plant"][ho:] == 0.0)
    assert np.abs(a.final["plant"][ho + 12 : ho + 14]).max() > 0


def test_accelerometer_output_of_the_diagram(bench):
    """The spindle block's ``acc`` output is the kernel's accelerometer; its 1x line at speed
    follows the housing FRF of the synchronous bearing forces within the linearisation."""
    from ambdesign.sim.engine import Diagram

    sp, K = bench
    x0 = ex.levitated_state(sp, K, DT, 4, 0.5)
    n = 4000
    d = Diagram(DT)
    d.exogenous("speed", np.full((n, 1), 300.0))
    d.exogenous("angle", (2 * np.pi * 300.0 * DT * np.arange(n))[:, None])
    d.exogenous("noise", np.zeros((n, 4)))
    d.constant("f_ext", np.zeros(4))
    d.spindle("plant", sp, 4, dict(u="u", f="f_ext", noise="noise", speed_hz="speed", angle="angle"),
              dict(y="y", i="i", gap="gap", acc="acc"), x0=x0["plant"])
    d.gain("err", -np.eye(4), ["y"], ["e"])
    d.lti("K", K, ["e"], ["u"], x0=x0["K"])
    res = d.run(n, log=["acc", "y"])
    acc = res["acc"]
    assert acc.shape == (n, 2) and np.all(np.isfinite(acc))
    fw, pw = sig.welch(acc[2000:, 0], fs=1 / DT, nperseg=2000)
    assert abs(fw[np.argmax(pw[fw > 50]) + np.sum(fw <= 50)] - 300.0) <= 5.0  # the 1x line dominates


def test_line_metrics_against_a_known_tone():
    """housing_vibration on synthetic accelerometer signals: two tones at 1x of known amplitudes
    (40 dB apart) in the same white noise give the amplitudes and a 40 dB reduction."""
    from ambdesign.sim.housing import housing_vibration

    f0, n = 500.0, 40000
    t = np.arange(n) * DT
    angle = 2 * np.pi * f0 * t
    rng = np.random.default_rng(0)
    noise = 1e-4 * rng.standard_normal((n, 2))
    acc = {"lqgi": np.column_stack([np.cos(angle + 0.3), 0.5 * np.sin(angle)]) + noise,
           "iafc": 0.01 * np.column_stack([np.cos(angle + 0.3), 0.5 * np.sin(angle)]) + noise}
    m, s = housing_vibration(acc, angle, slice(n // 2, n), DT, f0)
    assert m["lqgi.housing_sync_1x_ms2"] == pytest.approx(np.hypot(1.0, 0.5), rel=1e-3)
    assert m["iafc.housing_sync_reduction_db"] == pytest.approx(40.0, abs=0.05)
    assert m["iafc.housing_reduction_db"] == pytest.approx(40.0, abs=0.3)
    assert s["housing_psd_f"].max() <= 2.5 * f0 and "iafc_acc_psd" in s
    # a diverged run (clipped at 1e30: a PSD of 0 once its mean is removed) is not applicable, not
    # a division by zero; the other runs keep their figures
    acc["pseudo_gradient"] = np.full((n, 2), 1e30)
    m2, s2 = housing_vibration(acc, angle, slice(n // 2, n), DT, f0, diverged={"pseudo_gradient"})
    assert m2["pseudo_gradient.housing_reduction_db"] is None and m2["pseudo_gradient.housing_psd_1x"] is None
    assert m2["iafc.housing_reduction_db"] == m["iafc.housing_reduction_db"] and "pseudo_gradient_acc_psd" not in s2


def test_fe_rotor_has_no_housing_and_reports_not_applicable():
    """An FE rotor's file does not describe a housing: none by default, and the spin metrics of
    the housing are all not applicable (None: listed as n/a, never a number)."""
    from pathlib import Path

    from ambdesign.recipe import load_recipe
    from ambdesign.sim.housing import not_applicable

    r = load_recipe(Path(__file__).resolve().parents[1] / "recipes" / "own_spindle_fe.yaml")
    assert r.plant.source == "fe" and r.plant.housing is None
    na = not_applicable(["lqgi", "iafc"])
    assert set(na) == {"lqgi.housing_psd_1x", "lqgi.housing_sync_1x_ms2", "iafc.housing_psd_1x",
                       "iafc.housing_sync_1x_ms2", "iafc.housing_reduction_db", "iafc.housing_sync_reduction_db"}
    assert all(v is None for v in na.values())
