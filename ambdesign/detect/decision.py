"""Decision logic of the integrated detection (thesis ch. 4.3, eq. 4.21).

    beta_i(t)  = 1 if ||r_i(t)||_{R_i} >= eps_i else 0
    alpha_i    = T(z) beta_i,   T(z) = (1/k) (1 - z^-k) / (1 - z^-1)   (moving average, window k)

Thresholds come from a noise-only (healthy) record, by one of two rules:

- ``safety_factor``: eps_i = safety * max_t ||r_i(t)||_{R_i} (the factor is a tuning);
- ``false_alarm_rate``: eps_i such that the healthy norm exceeds it at a stated rate per hour.
  The record (after the arming time) is cut into independent blocks of the decision's memory
  (norm window + moving-average window, samples); the block maxima M_b^2 of the squared windowed
  norm (a mean square: chi-square-like, exponential tail, so its maxima approach the Gumbel law
  quickly, where those of the norm itself do not) are fitted by a Gumbel law (extreme-value type
  I; maximum likelihood, ``scipy.stats.gumbel_r``), and eps_i^2 = G^-1(1 - p) with
  p = lambda_i / (blocks per hour): the expected number of blocks per
  hour whose maximum reaches eps_i, an upper bound of the alarms (an alarm needs alpha_i >=
  alarm_level, i.e. beta_i = 1 on many samples), is lambda_i.  lambda_i = lambda / (number of
  residuals) (Bonferroni: the bank's rate is at most lambda).
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np
from scipy import stats


def weighted_norm(r: np.ndarray, R: np.ndarray | None = None) -> np.ndarray:
    """||r(t)||_R = sqrt(r^T R r) for each row of r (N x p); R = I when None."""
    r = np.atleast_2d(r)
    if R is None:
        return np.sqrt(np.einsum("ti,ti->t", r, r))
    return np.sqrt(np.maximum(np.einsum("ti,ij,tj->t", r, R, r), 0.0))


def weight_matrix(value, p: int) -> np.ndarray | None:
    """R_i of eq. 4.21 from a recipe value: ``None`` (the identity, the unweighted norm), p
    diagonal entries, or a p x p symmetric positive definite matrix."""
    if value is None:
        return None
    R = np.asarray(value, float)
    R = np.diag(R) if R.ndim == 1 else R
    if R.shape != (p, p):
        raise ValueError(f"the residual weighting R_i must be {p} diagonal entries or {p} x {p}, not {R.shape}")
    return R


def weight_factor(U: np.ndarray, R: np.ndarray | None) -> np.ndarray | None:
    """S (k x k) with ||S U^T r|| = ||r||_{R} = sqrt(r^T R r) for every r in Im U (U: p x k,
    orthonormal, the range of the projector H_i): S = chol(U^T R U)^T.  The bank folds S into
    the output of residual generator i, so the Euclidean norm every reader of ``detect.h5``
    takes (verify, the deployed C code) is the weighted norm of eq. 4.21.  ``None`` for R = I."""
    if R is None:
        return None
    Rt = U.T @ R @ U
    return np.linalg.cholesky((Rt + Rt.T) / 2).T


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


def block_maxima(x: np.ndarray, block: int) -> np.ndarray:
    """Maxima of ``x`` (N,) over consecutive blocks of ``block`` samples (a partial last block is
    dropped)."""
    nb = len(x) // int(block)
    return np.asarray(x[: nb * block], float).reshape(nb, block).max(axis=1)


@dataclass
class GumbelThreshold:
    """A false-alarm-rate threshold: the Gumbel fit of the squared block maxima (``loc``,
    ``scale``, in norm units squared), the
    threshold ``eps``, the blocks (count, length in samples), the per-block exceedance
    probability ``p_block`` and blocks per hour, and ``factor_over_max`` = eps / the record's max."""

    loc: float
    scale: float
    eps: float
    n_blocks: int
    block_samples: int
    p_block: float
    blocks_per_hour: float
    factor_over_max: float

    def rate_per_hour(self, eps: float) -> float:
        """Exceedances per hour the fit predicts for a threshold ``eps``."""
        return float(self.blocks_per_hour * stats.gumbel_r.sf(eps**2, self.loc, self.scale))


def gumbel_threshold(norm: np.ndarray, block: int, dt: float, rate_per_hour: float) -> GumbelThreshold:
    """eps with ``rate_per_hour`` expected exceedances per hour of the healthy norm ``norm`` (N,)
    (module docstring); needs at least 10 blocks."""
    m = block_maxima(norm, block)
    if len(m) < 10:
        raise ValueError(f"{len(norm)} healthy samples give {len(m)} blocks of {block}; the Gumbel fit needs at least 10")
    loc, scale = stats.gumbel_r.fit(m**2)
    per_hour = 3600.0 / (block * dt)
    p = rate_per_hour / per_hour
    if not 0.0 < p < 1.0:
        raise ValueError(f"{rate_per_hour:g} false alarms per hour is not below the {per_hour:.3g} blocks per hour")
    eps = float(np.sqrt(stats.gumbel_r.isf(p, loc, scale)))
    return GumbelThreshold(float(loc), float(scale), eps, len(m), int(block), float(p), per_hour,
                           eps / float(np.max(norm)))
