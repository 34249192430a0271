"""Shared numerics: the stability test, the gamma iteration around an H-infinity synthesis and
the bisection for a stability limit.  Written once here; every stage and core module uses these.

Tolerance policy for "stable" (discrete time, Schur stability): a matrix is stable when its
spectral radius is below ``1 - margin``.  ``margin = 0`` (the default) is the plain mathematical
test used by every safety gate; a caller that must keep clear of the unit circle (a synthesis
whose Riccati solutions lose conditioning near the optimum, a filter whose poles the recheck
must see as strictly inside) passes a named margin from this module, so every tolerance in use
is listed below.
"""

from __future__ import annotations

from typing import Callable, TypeVar

import control as ct
import numpy as np

T = TypeVar("T")

#: SB10DD near the optimum can return a filter with poles on the circle (to rounding).
SYNTHESIS_MARGIN = 1e-9
#: A right inverse whose reduced realisation keeps this clear of the circle counts as stable.
REDUCTION_MARGIN = 1e-7


def spectral_radius(A) -> float:
    """max |lambda_i(A)|; 0 for an empty (static) matrix.

    Parameters
    ----------
    A : (n, n) array_like
        State matrix of a discrete system.

    Returns
    -------
    float
        The spectral radius (1/sample).
    """
    A = np.asarray(A, float)
    return float(np.max(np.abs(np.linalg.eigvals(A)))) if A.size else 0.0


def is_schur(A, margin: float = 0.0) -> bool:
    """True when every eigenvalue of ``A`` lies strictly inside the circle of radius ``1 - margin``
    (discrete-time asymptotic stability); see the module's tolerance policy."""
    return spectral_radius(A) < 1.0 - margin


def closed_loop_radius(P, K: ct.StateSpace) -> float:
    """Spectral radius of the negative-feedback loop of plant ``P`` (a StateSpace or an
    (A, B, C, D) tuple sharing K's sample time) with controller ``K``: u = K (r - y)."""
    if not isinstance(P, ct.StateSpace):
        P = ct.ss(*P, K.dt)
    return float(np.max(np.abs(ct.feedback(P, K).poles())))


def gamma_iteration(attempt: Callable[[float], T | None], rtol: float, *, start: float = 1.0,
                    cap: float = 1e6, what: str = "H-infinity synthesis",
                    infeasible_below: float = 0.0) -> tuple[T, float, float]:
    """Smallest admissible gamma of a synthesis, by doubling from ``start`` until ``attempt``
    succeeds, then bisection to the relative width ``rtol``.

    Parameters
    ----------
    attempt : callable
        ``attempt(gamma)`` returns the synthesised controller or None when gamma is infeasible
        (or the result is inadmissible, e.g. an unstable filter).
    rtol : float
        Relative width of the final bracket, (hi - lo) <= rtol * hi.
    start, cap : float
        First gamma tried; the doubling gives up above ``cap`` (ValueError).
    infeasible_below : float
        A certified lower bound of the optimal gamma (e.g. the Nevanlinna-Pick bound of the
        right inverse, :func:`ambdesign.invert.matching.pick_bound`): every gamma below it is
        infeasible in exact arithmetic, so ``attempt`` is not called there and the answer is
        None.  The doubling and the bisection visit the same gammas as without it, so when
        ``attempt`` would indeed have failed there the result is bit for bit the same, with
        fewer syntheses (about half of the bisection's steps when the optimum sits on the
        bound).  0 (the default): every gamma is attempted.

    Returns
    -------
    (result, gamma_feasible, gamma_infeasible)
        The controller at the smallest gamma found feasible and the largest gamma proved
        infeasible, by ``attempt`` or by ``infeasible_below`` (0 when the first attempt succeeded).
    """
    def tried(g):
        return None if g < infeasible_below else attempt(g)

    lo, hi = 0.0, float(start)
    best = tried(hi)
    while best is None:
        lo, hi = hi, 2 * hi
        if hi > cap:
            raise ValueError(f"{what}: no admissible gamma below {cap:g}")
        best = tried(hi)
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        r = tried(mid)
        if r is None:
            lo = mid
        else:
            hi, best = mid, r
    return best, hi, lo


def bisect_limit(fails: Callable[[float], bool], lo: float, hi: float, rtol: float) -> float:
    """The boundary of a stability limit bracketed by ``fails(lo) = False`` and ``fails(hi) = True``,
    bisected to the relative width ``rtol``; returns the upper end of the final bracket (a value
    at which ``fails`` holds), so a gain chosen below it by a margin is never optimistic."""
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        if fails(mid):
            hi = mid
        else:
            lo = mid
    return hi


#: How long after the blend the hand-over transient is measured (s): verify's gate and the stabilise
#: stage's prediction of it (:mod:`ambdesign.stabilise.handover`) use the same window.
HANDOVER_TAIL_S = 0.1


def smooth_ramp(n: int, n_ramp: int) -> np.ndarray:
    """0 -> 1 over n_ramp samples with zero slope at both ends (raised cosine), then 1: the
    lift-off reference and the hand-over blend of verify, the stabilise stage's prediction and
    the deployed code."""
    s = np.ones(n)
    k = np.arange(min(n, n_ramp))
    s[: len(k)] = 0.5 - 0.5 * np.cos(np.pi * k / max(n_ramp, 1))
    return s


def handover_transient(y: np.ndarray, start: int, length: int) -> float:
    """Largest change of any channel of ``y`` (um) from its value at the hand-over ``start``
    over the next ``length`` samples (the blend and :data:`HANDOVER_TAIL_S` after it)."""
    return float(np.abs(y[start:start + length] - y[start]).max())
