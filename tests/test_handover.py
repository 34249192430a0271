"""The hand-over transient predicted on the identified model (ambdesign.stabilise.handover)
against independent references: python-control's simulation of the LQGi loop, the controller's
own steady state, and the rule's choice on the ladder."""

import control as ct
import numpy as np
import pytest

from ambdesign.stabilise import handover as ho
from ambdesign.stabilise.lqgi import design_lqgi

DT = 1e-4


@pytest.fixture(scope="module")
def loop():
    """Four coupled unstable rigid-body axes (negative stiffness, one sample computation delay
    left out), a stiff and a soft LQGi on them, and a standstill command u_g."""
    w2 = (2 * np.pi * 60.0) ** 2
    Ac = np.zeros((8, 8))
    for i in range(4):
        Ac[2 * i, 2 * i + 1] = 1.0
        Ac[2 * i + 1, 2 * i] = w2
    Ac[1, 4] = Ac[5, 0] = 0.1 * w2  # front/rear coupling
    Bc = np.zeros((8, 4))
    Bc[1::2, :] = np.eye(4) * 2.0e5 + 2.0e4
    Cc = np.zeros((4, 8))
    Cc[:, 0::2] = np.eye(4)
    P = ct.c2d(ct.ss(Ac, Bc, Cc, np.zeros((4, 4))), DT)
    A, B, C = (np.asarray(x) for x in (P.A, P.B, P.C))
    stiff = design_lqgi(A, B, C, DT, q_y=1.0, q_i=1e-3, r_u=1e3, w_u=1.0, v_y=1.0)
    soft = design_lqgi(A, B, C, DT, q_y=1.0, q_i=1e-5, r_u=1e5, w_u=1.0, v_y=1.0)
    return (A, B, C, np.zeros((4, 4))), soft.controller, stiff.controller, np.array([0.2, 0.18, 0.35, 0.33])


def test_steady_state_is_a_fixed_point(loop):
    _, K_lift, K_lqgi, _ = loop
    z = np.array([1.0, -2.0, 0.5, 3.0])
    for K in (K_lift, K_lqgi):
        x = ho.steady_state(K, z)
        np.testing.assert_allclose(np.asarray(K.A) @ x, x, atol=1e-9 * np.abs(x).max())
        np.testing.assert_allclose(ho.dc_integral_gain(K) @ z, np.asarray(K.C) @ x, rtol=1e-10)


def test_identical_controllers_hand_over_without_transient(loop):
    model, K_lift, _, u_g = loop
    peak, y, bump = ho.predict(model, K_lift, K_lift, u_g, 0.05, DT, full=True)
    assert np.abs(bump).max() < 1e-12
    assert peak < 1e-9


def test_instant_switch_matches_python_control(loop):
    """handover_s of one sample: s = 0 at the first sample, then the LQGi alone; from the second
    sample on that is the closed loop (P, K_lqgi) from [0, x_lqgi(z)] with the bump as a constant
    input disturbance -u_g, simulated by python-control."""
    model, K_lift, K_lqgi, u_g = loop
    A, B, C, _ = model
    peak, y, _ = ho.predict(model, K_lift, K_lqgi, u_g, DT, DT, tail_s=0.05, full=True)
    z = np.linalg.solve(ho.dc_integral_gain(K_lift), u_g)
    xq = ho.steady_state(K_lqgi, z)
    Aq, Bq, Cq = (np.asarray(x) for x in (K_lqgi.A, K_lqgi.B, K_lqgi.C))
    Acl = np.block([[A, B @ Cq], [-Bq @ C, Aq]])
    cl = ct.ss(Acl, np.vstack([B, np.zeros((Aq.shape[0], 4))]), np.hstack([C, np.zeros((4, Aq.shape[0]))]),
               np.zeros((4, 4)), DT)
    n = len(y) - 1
    ref = ct.forced_response(cl, T=np.arange(n) * DT, U=np.repeat(-u_g[:, None], n, axis=1),
                             X0=np.concatenate([np.zeros(A.shape[0]), xq])).outputs.T
    np.testing.assert_allclose(y[1:], ref, atol=1e-9 * np.abs(ref).max())
    assert peak == pytest.approx(np.abs(ref).max(), rel=1e-9)
    assert peak > 0.1  # the two designs differ: a real bump


def test_longer_blend_smaller_transient_and_rule(loop):
    model, K_lift, K_lqgi, u_g = loop
    peaks = [ho.predict(model, K_lift, K_lqgi, u_g, T, DT) for T in (0.02, 0.05, 0.1)]
    assert peaks[0] > peaks[1] > peaks[2]
    target = 0.5 * (peaks[1] + peaks[2])
    c = ho.choose(model, K_lift, K_lqgi, u_g, DT, 0.02, "predicted", (1.0, 2.5, 5.0, 10.0), target)
    assert c.handover_s == pytest.approx(0.1) and c.predicted_um == pytest.approx(peaks[2])
    assert c.ladder_s == pytest.approx((0.02, 0.05, 0.1)) and c.metrics()["handover_target_met"] == 1
    r = ho.choose(model, K_lift, K_lqgi, u_g, DT, 0.02, "recipe", (1.0, 2.5), target)
    assert r.handover_s == 0.02 and r.predicted_um == pytest.approx(peaks[0]) and r.metrics()["handover_rule"] == 0
    none = ho.choose(model, K_lift, K_lqgi, u_g, DT, 0.02, "predicted", (1.0, 2.5), 1e-9)
    assert none.handover_s == pytest.approx(0.05) and none.metrics()["handover_target_met"] == 0


def test_rejects_a_controller_without_integrators():
    K = ct.ss(np.eye(2) * 0.5, np.eye(2), np.eye(2), np.zeros((2, 2)), DT)
    with pytest.raises(ValueError):
        ho.integrator_split(K)


def test_recipe_ladder_must_increase():
    from pydantic import ValidationError

    from ambdesign.recipe import StabiliseSpec

    assert StabiliseSpec().handover_rule == "predicted" and StabiliseSpec().handover_ladder[0] == 1.0
    for bad in ((), (1.0, 1.0), (2.0, 1.0)):
        with pytest.raises(ValidationError, match="handover_ladder"):
            StabiliseSpec(handover_ladder=bad)


def test_feedthrough_model_and_metrics(loop):
    """A model with D != 0 (y = C x + D du, the controllers strictly proper) against the same
    loop simulated by python-control (instant switch as above)."""
    model, K_lift, K_lqgi, u_g = loop
    A, B, C, _ = model
    D = 1e-3 * np.ones((4, 4))
    peak, y, _ = ho.predict((A, B, C, D), K_lift, K_lqgi, u_g, DT, DT, tail_s=0.02, full=True)
    xq = ho.steady_state(K_lqgi, np.linalg.solve(ho.dc_integral_gain(K_lift), u_g))
    P = ct.ss(A, B, C, D, DT)
    # u = d - K y: K's state there reads y, not e = -y, so it starts at -x_lqgi
    cl = ct.feedback(P, ct.ss(K_lqgi.A, K_lqgi.B, K_lqgi.C, K_lqgi.D, DT))
    n = len(y) - 1
    ref = ct.forced_response(cl, T=np.arange(n) * DT, U=np.repeat(-u_g[:, None], n, axis=1),
                             X0=np.concatenate([np.zeros(A.shape[0]), -xq])).outputs.T
    # y[0] carries D (u_lift - u_g) = 0; from the second sample the LQGi alone
    np.testing.assert_allclose(y[1:], ref, atol=1e-8 * np.abs(ref).max())
    m = ho.HandoverChoice(0.2, float("nan"), 2.5, "recipe", (0.2,), (float("nan"),), np.full(4, np.nan)).metrics()
    assert m["handover_transient_predicted_um"] is None and m["handover_target_met"] is None
