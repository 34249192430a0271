"""The modal frequency response (issue 19) against independent references: python-control's
evaluation and the per-frequency LU solve, on a random stable system, the LQGi controller of the
stabilise search, a near-defective A (where it must fall back to the solve) and a static gain."""

import control as ct
import numpy as np
import pytest

from ambdesign.lti import MODAL_COND_MAX, freqresp, freqresp_modal, modal_inverse

DT = 1e-4
F = np.concatenate([[0.0], np.geomspace(1.0, 0.499 / DT, 300)])  # ascending: python-control sorts


W = dict(q_y=[1, 1, 2, 2], q_i=1e-3, r_u=[1e4, 1e4, 3e3, 3e3], w_u=0.5, v_y=2.0, w_state=1e-6, q_dy=10.0)


@pytest.fixture(scope="module")
def model_and_controller(stage_chain):
    """The small recipe's identified model and an LQGi of it (22 states, poles near z = 1)."""
    from ambdesign.artefacts import IdentifyArtefact
    from ambdesign.stabilise.lqgi import design_lqgi

    m = IdentifyArtefact.read(stage_chain("identify")[1] / "identify.h5").model
    return (m.A, m.B, m.C, m.D), design_lqgi(m.A, m.B, m.C, DT, **W).controller


def _control(sys, f, dt):
    """python-control's G(e^{j w dt}) as (F, ny, nu): the independent reference."""
    s = sys if isinstance(sys, ct.StateSpace) else ct.ss(*sys, dt)
    return np.moveaxis(s.frequency_response(2 * np.pi * np.asarray(f), squeeze=False).complex, -1, 0)


def _rel(a, b):
    return np.max(np.abs(a - b)) / np.max(np.abs(b))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_stable_system_against_python_control(seed):
    rng = np.random.default_rng(seed)
    n, m, p = 12, 3, 2
    A = rng.standard_normal((n, n))
    A *= 0.95 / np.max(np.abs(np.linalg.eigvals(A)))
    sys = (A, rng.standard_normal((n, m)), rng.standard_normal((p, n)), rng.standard_normal((p, m)))
    G = freqresp_modal(sys, F, DT)
    assert G.shape == (len(F), p, m)
    assert _rel(G, _control(sys, F, DT)) < 1e-10
    assert _rel(G, freqresp(sys, F, DT)) < 1e-10


def test_continuous_time_against_python_control():
    rng = np.random.default_rng(5)
    A = rng.standard_normal((6, 6)) - 4 * np.eye(6)
    sys = (A, rng.standard_normal((6, 2)), rng.standard_normal((3, 6)), np.zeros((3, 2)))
    f = np.geomspace(0.01, 100, 200)
    ref = np.moveaxis(ct.ss(*sys).frequency_response(2 * np.pi * f).complex, -1, 0)
    assert _rel(freqresp_modal(sys, f, 0.0), ref) < 1e-10


def test_lqgi_controller_of_the_search(model_and_controller):
    _, K = model_and_controller
    G = freqresp_modal(K, F[1:], DT)
    assert modal_inverse(np.linalg.eig(K.A)[1]) is not None  # the modal path, not the fallback, is tested
    assert _rel(G, _control(K, F[1:], DT)) < 1e-10
    assert _rel(G, freqresp(K, F[1:], DT)) < 1e-10


@pytest.mark.parametrize("delta", [1e-14, 0.0])
def test_near_defective_A_falls_back_to_the_solve(delta):
    """A Jordan block perturbed by delta: cond(V) ~ 1/sqrt(delta) (1e7, or infinite for delta = 0),
    above MODAL_COND_MAX, so the result is the LU solve's; the unguarded modal form is off by
    1e-10 (delta = 1e-14) to order one (delta = 0)."""
    A = np.array([[0.9, 1.0, 0.0], [delta, 0.9, 0.0], [0.0, 0.0, 0.5]])
    sys = (A, np.array([[0.0], [1.0], [1.0]]), np.array([[1.0, 0.0, 1.0]]), np.zeros((1, 1)))
    assert modal_inverse(np.linalg.eig(A)[1]) is None
    G = freqresp_modal(sys, F, DT)
    np.testing.assert_array_equal(G, freqresp(sys, F, DT))
    assert _rel(G, _control(sys, F, DT)) < 1e-10
    unguarded = freqresp_modal(sys, F, DT, cond_max=np.inf)
    assert _rel(unguarded, _control(sys, F, DT)) > 1e-11


def test_moderately_conditioned_modes_stay_modal_and_accurate():
    """cond(V) = 1e3 < MODAL_COND_MAX: the modal form is used and still agrees to 1e-10."""
    A = np.array([[0.9, 1.0, 0.0], [1e-6, 0.9, 0.0], [0.0, 0.0, 0.5]])
    sys = (A, np.array([[0.0], [1.0], [1.0]]), np.array([[1.0, 0.0, 1.0]]), np.zeros((1, 1)))
    V = np.linalg.eig(A)[1]
    assert modal_inverse(V) is not None and np.linalg.cond(V, 1) < MODAL_COND_MAX
    assert _rel(freqresp_modal(sys, F, DT), _control(sys, F, DT)) < 1e-10


def test_static_gain():
    D = np.array([[1.0, 2.0], [3.0, 4.0]])
    G = freqresp_modal((np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((2, 0)), D), [1.0, 10.0], DT)
    np.testing.assert_array_equal(G, np.broadcast_to(D, (2, 2, 2)))
