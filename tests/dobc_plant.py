"""The four-channel test plant of the DOBC weight-rule tests (tests/test_dobc_weights*.py), its
observer-based controller and the rule's problem on it: one definition for both test files."""

from __future__ import annotations

import control as ct
import numpy as np
import scipy.linalg as sla

from ambdesign.invert import dobc as db
from ambdesign.lti import freqresp

import q0_cache

DT = 1e-4


def plant(f_flex=1000.0, gain=1.0, coupling=0.1):
    """Four coupled channels: a 60 Hz mode and a lightly damped flexible mode at ``f_flex`` (Hz),
    ZOH at DT: (A, B, C, D)."""
    s = ct.tf("s")
    w0, w1 = 2 * np.pi * 60, 2 * np.pi * f_flex
    g = gain * (w0 ** 2 / (s ** 2 + 2 * 0.3 * w0 * s + w0 ** 2) + 0.3 * w1 ** 2 / (s ** 2 + 2 * 0.01 * w1 * s + w1 ** 2))
    G = ct.c2d(ct.ss(g), DT, "zoh")
    blk = ct.append(*[G] * 4)
    T = np.eye(4) + coupling * (np.ones((4, 4)) - np.eye(4))
    return blk.A, blk.B @ T, blk.C, blk.D @ T


def lqg(A, B, C):
    """An observer-based controller in predictor form (the structure the DOBC's Youla argument
    needs): K (e = -y -> u) and its observer gain L0."""
    n, R = A.shape[0], 0.1 * np.eye(4)
    X = sla.solve_discrete_are(A, B, C.T @ C, R)
    F = np.linalg.solve(R + B.T @ X @ B, B.T @ X @ A)
    V = 1e-3 * np.eye(4)
    Y = sla.solve_discrete_are(A.T, C.T, 1e-2 * np.eye(n), V)
    L0 = A @ Y @ C.T @ np.linalg.inv(C @ Y @ C.T + V)  # predictor gain
    return ct.ss(A - B @ F - L0 @ C, -L0, -F, np.zeros((4, 4)), DT), L0


def problem(spec, f_speed=1000.0, gain=1.5, once=False):
    """The rule's inputs on the test plant: the model, the model at speed (flexible mode at
    ``f_speed``), the LQG, the FRD of a plant ``gain`` times the model, the q0 H-infinity design
    and the frozen activations.  Returns a dict (model, at_speed, plants, K, L0, frd, design, alphas).

    ``design`` synthesises each (W, W_u) once per test run (tests/q0_cache.py: the synthesis is
    deterministic, the same inputs give the same design bit for bit), for the modules whose rule
    runs and brute-force checks on this plant design the same candidates; a call while a test has
    replaced part of the synthesis (tests/test_dobc_weights_search.py's realisation with copies)
    synthesises directly.  ``once``: each (W, W_u) also in this call's own memo
    (:func:`q0_cache.memo`), for the test that runs the rule again with its checks replaced."""
    model, at_speed, truth = plant(), plant(f_flex=f_speed), plant(gain=gain)
    K, L0 = lqg(*model[:3])
    f = np.geomspace(10.0, 3000.0, 80)
    A, B, C, _ = model
    design = lambda W, Wu: q0_cache.design_q0(A, B, C, L0, DT, W, Wu, spec.rho, spec.reduce_tolerance, "hinf")  # noqa: E731
    if once:
        design = q0_cache.memo(design)
    return dict(model=model, at_speed=at_speed, plants={"model": model, "model_at_speed": at_speed}, K=K, L0=L0,
                frd=(f, freqresp(truth, f, DT)), design=design, alphas=db.frozen_alphas(spec.alpha_grid))


def problem_with_design(spec, f_speed, peak=640.0, corner_hz=250.0, wu_order=2):
    """:func:`problem` with one q0 design of it in ``"dd"``: the resonant weight ``peak`` at the
    spec's tones and a ``wu_order`` W_u with its corner at ``corner_hz``."""
    pb = problem(spec, f_speed=f_speed)
    W, Wu = db.weights(spec.tones_hz, peak, spec.zeta, spec.wu, corner_hz, spec.wu_ratio, DT, wu_order)
    pb["dd"] = pb["design"](W, Wu)
    return pb
