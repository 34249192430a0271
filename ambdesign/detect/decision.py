"""Decision logic of the integrated detection (thesis ch. 4.3, eq. 4.21).

    beta_i(t)  = 1 if ||r_i(t)||_{R_i} >= eps_i else 0
    alpha_i    = T(z) beta_i,   T(z) = (1/k) (1 - z^-k) / (1 - z^-1)   (moving average, window k)

Thresholds come from a noise-only (healthy) record: eps_i = safety * max_t ||r_i(t)||_{R_i}.
"""

from __future__ import annotations

import control as ct
import numpy as np


def weighted_norm(r: np.ndarray, R: np.ndarray | None = None) -> np.ndarray:
    """||r(t)||_R = sqrt(r^T R r) for each row of r (N x p); R = I when None."""
    r = np.atleast_2d(r)
    if R is None:
        return np.sqrt(np.einsum("ti,ti->t", r, r))
    return np.sqrt(np.maximum(np.einsum("ti,ij,tj->t", r, R, r), 0.0))


def decide(r: np.ndarray, eps: float, R: np.ndarray | None = None) -> np.ndarray:
    """beta(t) of eq. 4.21 (the Decision block), as 0/1 floats."""
    return (weighted_norm(r, R) - eps >= 0).astype(float)


def moving_average(k: int, dt: float) -> ct.StateSpace:
    """T(z) = (1/k) sum_{j=0}^{k-1} z^-j as a discrete state space (a k-1 sample shift register)."""
    if k < 1:
        raise ValueError("moving-average window k must be at least 1")
    n = k - 1
    if n == 0:
        return ct.ss(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[1.0]], dt)
    A = np.eye(n, k=-1)
    B = np.zeros((n, 1))
    B[0, 0] = 1.0
    C = np.full((1, n), 1.0 / k)
    return ct.ss(A, B, C, [[1.0 / k]], dt)


def threshold(r_healthy: np.ndarray, safety: float, R: np.ndarray | None = None, skip: int = 0) -> float:
    """eps = safety * max ||r||_R over a healthy, noise-only record (after ``skip`` samples of
    start-up transient), so that the same record raises no alarm."""
    return float(safety * weighted_norm(r_healthy[skip:], R).max())
