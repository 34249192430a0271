"""Decision logic of the integrated detection (thesis ch. 4.3, eq. 4.21).

    beta_i(t)  = 1 if ||r_i(t)||_{R_i} >= eps_i else 0
    alpha_i    = T(z) beta_i,   T(z) = (1/k) (1 - z^-k) / (1 - z^-1)   (moving average, window k)

Thresholds come from a noise-only (healthy) record, by one of two rules:

- ``safety_factor``: eps_i = safety * max_t ||r_i(t)||_{R_i} (the factor is a tuning);
- ``false_alarm_rate``: eps_i such that the healthy norm exceeds it at a stated rate per hour,
  with a stated confidence.  The statistics, in order:

  1. *Blocks.*  The record (after the arming time) is cut into consecutive blocks of the
     decision's memory, B = norm window + moving-average window samples: an alarm needs
     alpha_i >= alarm_level, i.e. beta_i = 1 on many samples of one window of the decision, and
     the windowed norm forgets a sample after the norm window, so only maxima near a block's
     boundary are shared with its neighbour: the lag-1 correlation rho of the maxima is measured
     (about 0.3 on the bench's and the zoo's records) and the fit's sample counts as
     n_eff = n (1 - rho) / (1 + rho) maxima in step 4 (the variance inflation of an AR(1)
     sequence's mean; rho <= 0 counts n).
  2. *Fit.*  The block maxima M_b^2 of the squared windowed norm (a mean square: chi-square-like,
     exponential tail, so its maxima approach the Gumbel law quickly, where those of the norm
     itself do not) are fitted by a Gumbel law G (extreme-value type I; maximum likelihood,
     ``scipy.stats.gumbel_r``); the Kolmogorov-Smirnov p-value of the fit is recorded (a check,
     not a gate: with estimated parameters it is optimistic).
  3. *Extrapolation.*  The per-block exceedance probability is p = lambda_i / (blocks per hour),
     lambda_i = lambda / (number of residuals) (Bonferroni: the bank's rate is at most lambda);
     the ML threshold is z_p = G^-1(1 - p) = mu + sigma y_p, y_p = -ln(-ln(1 - p)).  A record of
     n blocks observes return periods up to about n blocks; 1 / p (2.4e7 blocks on the bench's
     0.035 s blocks at 1e-2 per hour) is reached only through the fitted tail.
  4. *Confidence.*  The ML estimate (mu, sigma) has the asymptotic covariance I^-1 / n, I the
     Gumbel Fisher information per maximum, sigma^-2 [[1, gamma_E - 1], [gamma_E - 1,
     pi^2 / 6 + (1 - gamma_E)^2]]; by the delta method Var z_p = [1, y_p] I^-1 [1, y_p]^T / n_eff
     (Kimball's sigma^2 (1.109 + 0.514 y_p + 0.608 y_p^2) / n), and eps_i^2 = z_p + z_c sqrt(Var
     z_p) is the one-sided upper bound at confidence c (z_c the standard normal quantile): the
     false-alarm rate is at most lambda_i with confidence c.  The bound widens with y_p^2 / n,
     so a short record gives a higher, conservative threshold.
  5. *Record length.*  Fewer than ``min_blocks`` maxima is an error naming the record length the
     rule needs (the asymptotic normal bound is not trusted on fewer).

  ``GumbelThreshold.rate_per_hour`` is the ML fit's prediction for any eps (under either rule).
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np
from scipy import stats


def as_designed(dec, art):
    """The recipe's decision section ``dec`` with the settings ``detect.h5`` (``art``, a
    :class:`~ambdesign.artefacts.DetectArtefact`) was designed with: the residual canceller
    (:meth:`~ambdesign.artefacts.DetectArtefact.notch_settings`) and the arming time ``arm_s``.
    With ``notch_bandwidth_hz`` or ``arm_s`` auto the recipe names a rule and the artefact holds
    the value it chose, which every reader of the decision (verify, deploy's comparison) must use.
    A setting the artefact does not record stays the recipe's."""
    upd = {} if getattr(art, "notch_bandwidth_hz", None) is None else dict(art.notch_settings())
    if getattr(art, "arm_s", None) is not None:
        upd["arm_s"] = float(art.arm_s)
    return dec.model_copy(update=upd) if upd else dec


class TransientNotSettled(ValueError):
    """The bank's start-up transient does not fall within the arming rule's share of the thresholds
    on the records read."""


def arm_samples(transient_norms: np.ndarray, eps: np.ndarray, fraction: float, window: int) -> tuple[int, int]:
    """The arming time of the start_transient rule (:func:`ambdesign.detect.report.resolve_arm`).

    Parameters
    ----------
    transient_norms : ndarray, shape (starts, n, residuals)
        The windowed norm (eq. 4.21's ||.||, over the decision's norm window) of the bank's
        start-up transient d(k) = r(t0 + k) - r_{t0}(k) at each start t0: the running bank's
        residual minus that of the bank started from zero at t0, i.e. C A^k x(t0).
    eps : ndarray, shape (residuals,)
        The thresholds' false-alarm part.
    fraction : float
        kappa: the share of eps_i the transient may take once armed.
    window : int
        The moving average's window k (alpha's memory of beta).

    Returns
    -------
    (n_t, n_arm) : tuple of int
        n_t, the first sample from which every start's transient stays within kappa eps_i (so no
        beta_i the transient raises is later than n_t - 1), and n_arm = n_t + k, when alpha no
        longer remembers such a beta.  :class:`TransientNotSettled` when the transient is still
        above kappa eps at the end of the records (n_t = n).
    """
    over = (np.asarray(transient_norms) > fraction * np.asarray(eps, float)).any(axis=(0, 2))
    bad = np.flatnonzero(over)
    n_t = 0 if bad.size == 0 else int(bad[-1]) + 1
    if n_t >= over.size:
        raise TransientNotSettled(f"the bank's start-up transient is still above {fraction:g} of a threshold after "
                                  f"{over.size} samples")
    return n_t, n_t + int(window)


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


#: Euler-Mascheroni constant (the Gumbel law's mean is mu + gamma_E sigma).
EULER_GAMMA = 0.5772156649015329


class RecordTooShort(ValueError):
    """The healthy record holds fewer block maxima than the false-alarm rule needs."""


def gumbel_quantile_variance(scale: float, y: float, n: float) -> float:
    """Asymptotic variance of the ML Gumbel quantile mu + sigma y from n maxima (delta method on
    the inverse Fisher information; module docstring, step 4)."""
    g = EULER_GAMMA
    I = np.array([[1.0, g - 1.0], [g - 1.0, np.pi**2 / 6 + (1.0 - g) ** 2]]) / scale**2
    d = np.array([1.0, y])
    return float(d @ np.linalg.solve(I, d) / n)


@dataclass
class GumbelThreshold:
    """A false-alarm-rate threshold (module docstring): the Gumbel fit of the squared block maxima
    (``loc``, ``scale``, in norm units squared), the threshold ``eps`` (the upper bound at
    ``confidence``) and ``eps_ml`` (the ML point), the blocks (count, length in samples), the
    per-block exceedance probability ``p_block`` and blocks per hour, the standard error of the
    squared threshold ``quantile_se_sq``, the fit's Kolmogorov-Smirnov p-value ``ks_pvalue``, the
    lag-1 correlation of the block maxima ``lag1_corr`` and the effective count ``n_effective``,
    and ``factor_over_max`` = eps / the record's max."""

    loc: float
    scale: float
    eps: float
    n_blocks: int
    block_samples: int
    p_block: float
    blocks_per_hour: float
    factor_over_max: float
    eps_ml: float = float("nan")
    confidence: float = 0.5
    quantile_se_sq: float = 0.0
    ks_pvalue: float = float("nan")
    lag1_corr: float = float("nan")
    n_effective: float = float("nan")

    def rate_per_hour(self, eps: float) -> float:
        """Exceedances per hour the ML fit predicts for a threshold ``eps``."""
        return float(self.blocks_per_hour * stats.gumbel_r.sf(eps**2, self.loc, self.scale))


def gumbel_threshold(norm: np.ndarray, block: int, dt: float, rate_per_hour: float, confidence: float = 0.5,
                     min_blocks: int = 10) -> GumbelThreshold:
    """eps with ``rate_per_hour`` expected exceedances per hour of the healthy norm ``norm`` (N,),
    at the one-sided ``confidence`` (0.5: the ML point) (module docstring, steps 1-5); fewer than
    ``min_blocks`` blocks raise :class:`RecordTooShort`."""
    m = block_maxima(norm, block)
    per_hour = 3600.0 / (block * dt)
    if len(m) < max(int(min_blocks), 3):
        raise RecordTooShort(f"{len(norm)} healthy samples give {len(m)} blocks of {block}; the Gumbel fit needs at least "
                             f"{min_blocks} ({min_blocks * block * dt:.3g} s after the arming time)")
    p = rate_per_hour / per_hour
    if not 0.0 < p < 1.0:
        raise ValueError(f"{rate_per_hour:g} false alarms per hour is not below the {per_hour:.3g} blocks per hour")
    x = m**2
    loc, scale = stats.gumbel_r.fit(x)
    y = -np.log(-np.log1p(-p))
    lag1 = float(np.corrcoef(x[:-1], x[1:])[0, 1]) if np.std(x) > 0 else 0.0
    n_eff = len(m) * (1.0 - lag1) / (1.0 + lag1) if lag1 > 0 else float(len(m))
    se = np.sqrt(gumbel_quantile_variance(scale, y, n_eff))
    z_ml = loc + scale * y
    z = z_ml + stats.norm.ppf(confidence) * se
    ks = float(stats.kstest(x, "gumbel_r", args=(loc, scale)).pvalue)
    eps = float(np.sqrt(max(z, 0.0)))
    return GumbelThreshold(float(loc), float(scale), eps, len(m), int(block), float(p), per_hour,
                           eps / float(np.max(norm)), float(np.sqrt(max(z_ml, 0.0))), float(confidence), float(se), ks, lag1,
                           float(n_eff))
