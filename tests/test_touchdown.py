"""The lift-off controller on the touchdown bearings (ambdesign.stabilise.touchdown): the contact
model's data against the force law (finite differences), the contact loop gain against closed forms
(a static and a first-order controller, evaluated independently with scipy) and, for a static
controller, the small-gain claim against the eigenvalues of the discretised contact loop."""

from pathlib import Path
from types import SimpleNamespace

import control as ct
import numpy as np
import pytest
import scipy.linalg as sla
import scipy.signal as sig

from ambdesign.stabilise import touchdown as td

DT = 1e-4
REPO = Path(__file__).resolve().parents[1]


def _plant(gravity=9.81, clearance_um=200.0, **over):
    b = dict(capacity_n=(1400.0, 600.0), air_gap_m=5e-4, bias_current_a=2.5)
    b.update(over)
    bearings = [SimpleNamespace(capacity_n=b["capacity_n"][k], air_gap_m=b["air_gap_m"], bias_current_a=b["bias_current_a"])
                for k in range(2)]
    return SimpleNamespace(front_bearing=bearings[0], rear_bearing=bearings[1],
                           amplifier=SimpleNamespace(gain_a_per_v=0.5, bandwidth_hz=1500.0),
                           touchdown=SimpleNamespace(clearance_um=clearance_um, contact_stiffness_n_per_m=1e8,
                                                     contact_damping_ns_per_m=2e4),
                           gravity_m_per_s2=gravity)


U_G = np.array([0.12, 0.11, 0.25, 0.24])


def _force(F, g0, i0, i, q):
    """Thesis ch. 2 law per actuator axis, k_m from the capacity F = k_m (2 i0)^2 / g0^2; q > 0 towards the
    coil that pulls with i0 + i."""
    km = F * g0**2 / (4 * i0**2)
    return km * ((i0 + i) ** 2 / (g0 - q) ** 2 - (i0 - i) ** 2 / (g0 + q) ** 2)


def test_contact_model_against_the_force_law():
    p = _plant()
    cm = td.contact_model(p, U_G)
    q = -200e-6 / np.sqrt(2)  # resting on the gravity side, along each 45-degree axis
    h = 1e-6
    for k, F in enumerate((1400.0, 600.0)):
        ki_fd = (_force(F, 5e-4, 2.5, h, q) - _force(F, 5e-4, 2.5, -h, q)) / (2 * h)
        assert cm.ki_td_n_per_a[k] == pytest.approx(ki_fd, rel=1e-8)
        # the hold force at the centre: the law is linear in i at q = 0, f = (F / i0) i
        u = U_G[2 * k: 2 * k + 2]
        f_vw = _force(F, 5e-4, 2.5, 0.5 * u, 0.0)
        f_y = (f_vw[0] + f_vw[1]) / np.sqrt(2)  # y component of forces along v = (x + y)/sqrt2, w = (y - x)/sqrt2
        assert cm.mass_kg[k] == pytest.approx(f_y / 9.81, rel=1e-12)
    assert cm.resonance_hz == pytest.approx(np.sqrt(1e8 / cm.mass_kg) / (2 * np.pi))


@pytest.mark.parametrize("p, u_g", [(_plant(gravity=0.0), U_G), (_plant(clearance_um=800.0), U_G), (_plant(), None),
                                    (SimpleNamespace(path="plant.npz"), U_G)])
def test_contact_model_not_applicable(p, u_g):
    """A vertical spindle, a clearance beyond the air gap, no standstill command, a plant file: None."""
    assert td.contact_model(p, u_g) is None
    assert td.choose_liftoff(p, u_g, ct.ss([], [], [], np.eye(4), DT), ct.ss([], [], [], np.eye(4), DT), DT).rule == -1


def _static(gain_v_per_um):
    return ct.ss([], [], [], gain_v_per_um * np.eye(4), DT)


def _closed_form(cm, f, k_of_f):
    """max_b |ki_b k_a |H_a| k(f) 1e6 cos45 / (kc - m_b w^2 + j c w)| (diagonal controller k(f) V/um)."""
    w = 2 * np.pi * f
    amp = np.abs(1 / (1 + 1j * f / 1500.0)) * np.abs(np.sinc(f * DT))
    out = np.zeros_like(f)
    for b in range(2):
        out = np.maximum(out, np.abs(cm.ki_td_n_per_a[b] * 0.5 * amp * k_of_f * 1e6 * np.cos(np.pi / 4)
                                     / (1e8 - cm.mass_kg[b] * w**2 + 2e4j * w)))
    return out


def test_contact_loop_gain_static_controller_closed_form():
    cm = td.contact_model(_plant(), U_G)
    kappa, f_pk = td.contact_loop_gain(_static(0.2), cm, DT)
    lo, hi = cm.band_hz(DT)
    f = np.linspace(lo, hi, 200001)
    ref = _closed_form(cm, f, 0.2)
    assert kappa == pytest.approx(ref.max(), rel=2e-4)
    assert f_pk == pytest.approx(f[ref.argmax()], abs=(hi - lo) / 500)


def test_contact_loop_gain_first_order_controller_closed_form():
    """A first-order low pass per axis (scipy's freqz, not python-control, for the reference)."""
    a = np.exp(-2 * np.pi * 800.0 * DT)
    b_, a_ = [0.3 * (1 - a)], [1.0, -a]
    A, B, C, D = sig.tf2ss(b_, a_)
    K = ct.ss(np.kron(np.eye(4), A), np.kron(np.eye(4), B), np.kron(np.eye(4), C), np.kron(np.eye(4), D), DT)
    cm = td.contact_model(_plant(), U_G)
    lo, hi = cm.band_hz(DT)
    f = np.linspace(lo, hi, 20001)
    _, h = sig.freqz(b_, a_, worN=f, fs=1 / DT)
    ref = _closed_form(cm, f, np.abs(h))
    kappa, _ = td.contact_loop_gain(K, cm, DT)
    assert kappa == pytest.approx(ref.max(), rel=1e-3)


def _contact_loop_radius(cm, gain_v_per_m, b):
    """Spectral radius of bearing b's discretised contact loop: m x'' = -kc x - c x' + ki i,
    i' = wa (ka u_d - i), u_d the command of the previous sample (zero-order hold), u = -gain x."""
    m, ki, ka, wa = cm.mass_kg[b], cm.ki_td_n_per_a[b], 0.5, 2 * np.pi * 1500.0
    Ac = np.array([[0, 1, 0], [-1e8 / m, -2e4 / m, ki / m], [0, 0, -wa]])
    Bc = np.array([[0], [0], [wa * ka]])
    M = sla.expm(np.block([[Ac, Bc], [np.zeros((1, 4))]]) * DT)
    Ad, Bd = M[:3, :3], M[:3, 3:]
    A = np.zeros((4, 4))  # [x, v, i, u_d]
    A[:3, :3], A[:3, 3:] = Ad, Bd
    A[3, 0] = -gain_v_per_m
    return np.abs(np.linalg.eigvals(A)).max()


def test_small_gain_below_one_is_stable_in_contact():
    """A static controller: the band holds the loop's peak (the contact plant's gain falls off either side),
    so kappa < 1 is the small-gain theorem's condition and the discretised contact loop is stable."""
    cm = td.contact_model(_plant(), U_G)
    k1, _ = td.contact_loop_gain(_static(1.0), cm, DT)
    g = 0.97 / k1  # V/um giving kappa = 0.97
    assert td.contact_loop_gain(_static(g), cm, DT)[0] == pytest.approx(0.97, rel=1e-9)
    for b in range(2):
        assert _contact_loop_radius(cm, g * 1e6 * np.cos(np.pi / 4), b) < 1.0
    # and the loop does go unstable for a large enough gain (the check is not vacuous)
    assert max(_contact_loop_radius(cm, 20 * g * 1e6 * np.cos(np.pi / 4), b) for b in range(2)) > 1.0


def test_choose_liftoff_rules():
    p = _plant()
    cm = td.contact_model(p, U_G)
    k1, _ = td.contact_loop_gain(_static(1.0), cm, DT)
    soft, mid, hard = _static(0.5 / k1), _static(0.8 / k1), _static(1.5 / k1)
    c = td.choose_liftoff(p, U_G, soft, mid, DT)
    assert (c.rule, c.use_lqgi, c.kappa) == (0, False, pytest.approx(0.5))
    c = td.choose_liftoff(p, U_G, hard, mid, DT)
    assert (c.rule, c.use_lqgi, c.kappa) == (1, True, pytest.approx(0.8))
    assert "the LQGi lifts" in c.message()
    c = td.choose_liftoff(p, U_G, hard, _static(2.0 / k1), DT)
    assert (c.rule, c.use_lqgi, c.kappa) == (2, False, pytest.approx(1.5))
    m = c.metrics()
    assert m["liftoff_contact_gain_liftoff_lqgi"] == pytest.approx(1.5) and m["liftoff_contact_gain_lqgi"] == pytest.approx(2.0)
    assert m["liftoff_contact_gain_initial"] is None
    # the initial controller's figure is recorded and warned about, never acted on
    c = td.choose_liftoff(p, U_G, soft, mid, DT, K_initial=hard)
    assert (c.rule, c.use_lqgi) == (0, False) and c.metrics()["liftoff_contact_gain_initial"] == pytest.approx(1.5)
    assert "initial controller's is 1.500" in c.message()
    assert "initial" not in td.choose_liftoff(p, U_G, soft, mid, DT, K_initial=soft).message()
    assert m["liftoff_contact_resonance_hz_min"] <= m["liftoff_contact_resonance_hz_max"]


def test_bench_recipe_plant_is_accepted():
    from ambdesign.recipe import load_recipe

    cm = td.contact_model(load_recipe(REPO / "recipes" / "ambs.yaml").plant, U_G)
    assert cm is not None and np.all((cm.resonance_hz > 100) & (cm.resonance_hz < 5000))
