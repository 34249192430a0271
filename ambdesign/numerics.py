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


def markov_ratio(A, C, E) -> float:
    """||C E||_2 / ||C A E||_2: the first Markov parameter of the path E -> y of (A, E, C), (p, m),
    against the second (spectral norms; inf where C A E = 0).  Read by identify's
    keep_computation_delay rule (E = B) and detect's UIO shift rule (thesis (3.9)-(3.10))."""
    top = np.linalg.norm(C @ A @ E, 2)
    return float(np.linalg.norm(C @ E, 2) / top) if top > 0 else float("inf")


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


def gamma_iteration_legacy(attempt: Callable[[float], T | None], rtol: float, *, start: float = 1.0,
                           cap: float = 1e6, what: str = "H-infinity synthesis",
                           infeasible_below: float = 0.0) -> tuple[T, float, float]:
    """Smallest admissible gamma of a synthesis, by doubling from ``start`` until ``attempt``
    succeeds, then bisection to the relative width ``rtol``: one ``attempt`` per gamma visited.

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


class _Unknown(Exception):
    """Raised by the replayed bisection at a gamma whose outcome is not known yet."""

    def __init__(self, gamma: float):
        super().__init__(gamma)
        self.gamma = gamma


def _visits(feasible: Callable[[float], bool], rtol: float, start: float, cap: float, what: str) -> tuple[float, float]:
    """The doubling and bisection of :func:`gamma_iteration_legacy` on an outcome oracle
    ``feasible(gamma) -> bool``: its final (hi, lo), the same arithmetic on the same gammas."""
    lo, hi = 0.0, float(start)
    while not feasible(hi):
        lo, hi = hi, 2 * hi
        if hi > cap:
            raise ValueError(f"{what}: no admissible gamma below {cap:g}")
    lo, hi = bisect_bracket(feasible, lo, hi, rtol)
    return hi, lo


def fractional_root(g, s) -> float:
    """The zero-indicator gamma of the linear-fractional curve gamma = (p + q s) / (1 + r s)
    through three points (g_i, s_i): p, from the 3 x 3 system p + q s_i - r s_i g_i = g_i
    (NaN where it is singular).  Steers :func:`gamma_iteration` (``fit="fractional"``); not a
    thesis equation."""
    M = np.array([[1.0, si, -si * gi] for gi, si in zip(g, s)])
    try:
        return float(np.linalg.solve(M, np.asarray(g, float))[0])
    except np.linalg.LinAlgError:
        return float("nan")


def gamma_iteration(attempt: Callable[[float], T | None], rtol: float, *, start: float = 1.0,
                    cap: float = 1e6, what: str = "H-infinity synthesis", infeasible_below: float = 0.0,
                    indicator: Callable[[T], float] | None = None, guesses: int = 3,
                    band: float = 0.0, stats: dict | None = None, fit: str = "iqi") -> tuple[T, float, float]:
    """Smallest admissible gamma of a synthesis: :func:`gamma_iteration_legacy` (``indicator``
    None, the default), or its search replayed on inferred outcomes with fewer attempts.

    The legacy doubling and bisection is a search for the feasibility threshold on a fixed grid:
    its answer is the controller at the smallest feasible gamma of that grid, next to a largest
    infeasible one.  In exact arithmetic feasibility is monotone in gamma (a filter achieving
    gamma achieves every larger gamma), so every gamma above one found feasible is feasible and
    every gamma below one found infeasible is infeasible.  With ``indicator``, this function
    replays the legacy search on those inferred outcomes and pays an ``attempt`` only where the
    outcome is not known; there it first spends attempts where the threshold is predicted:
    ``indicator(r)`` of a feasible result r is a positive number that vanishes at the threshold
    (e.g. 1 / rho(X Z) of SB10DD's Riccati solutions, :func:`ambdesign.invert.dobc.synthesis_indicator`),
    inverse quadratic interpolation through the three smallest feasible gammas (the secant
    through two) predicts where, and the final bracket the legacy search would reach with the
    threshold there is attempted (its upper end, then its lower end).  A wrong prediction costs
    those two attempts; at most ``guesses`` predictions per call.

    The answer is the legacy one when ``attempt`` is monotone on the gammas the legacy search
    visits.  A synthesis's numerics need not be: SB10DD fails at some gammas above feasible ones
    (next to the optimum, and on a small test plant at gamma 1000), and there the replay, which
    infers the gammas it does not attempt, can end at another bracket (bench: 1 of 58 DOBC
    estimator problems; ``tests/test_invert_gamma_replay.py``).  That answer is still
    admissible: the controller is ``attempt`` at the returned gamma, the lower end failed or lies
    below ``infeasible_below``, the bracket is as narrow as asked.  Where the attempts made
    contradict monotonicity, or the final upper end, inferred feasible, fails when attempted,
    the legacy search runs on the attempts made (reused).  Not a thesis equation.

    Parameters
    ----------
    attempt, rtol, start, cap, what, infeasible_below
        As in :func:`gamma_iteration_legacy`; ``attempt`` must be deterministic (the same gamma,
        the same result), as a synthesis on fixed data is.
    indicator : callable or None
        None: :func:`gamma_iteration_legacy` itself.
    guesses : int
        Predictions allowed per call.
    band : float
        No outcome is inferred within this relative distance of an attempt with the other
        outcome: there the legacy search's own attempts are made (next to the optimum SB10DD's
        outcomes need not be monotone).
    fit : {"iqi", "fractional"}
        How the prediction extrapolates the indicator to zero.  ``"iqi"``: inverse quadratic
        interpolation through the three smallest feasible gammas (the secant through two).
        ``"fractional"`` (:func:`fractional_root`): the linear-fractional curve
        gamma = (p + q s) / (1 + r s) through the three, which is exact for an indicator
        s = c (gamma - gamma*) / (gamma - g_p) (a linear distance over a pole, as 1 / rho(X Z)
        bends: it falls steeply near the optimum and flattens far above it), and the secant
        through two, where three are not known or the curve's root falls outside the bracket.
        Only where the search attempts first changes; the outcomes come from ``attempt``.
    stats : dict or None
        When given, receives ``attempts`` (the attempts made), ``legacy_visits`` (the gammas the
        legacy search visits above ``infeasible_below`` on monotone outcomes with the returned
        bracket) and ``fallback`` (bool: the legacy search ran).

    Returns
    -------
    (result, gamma_feasible, gamma_infeasible)
        As :func:`gamma_iteration_legacy`.
    """
    if indicator is None:
        return gamma_iteration_legacy(attempt, rtol, start=start, cap=cap, what=what, infeasible_below=infeasible_below)
    made: dict[float, object] = {}
    seen_ind: dict[float, float] = {}  # indicator(made[g]) once per feasible gamma (an eigenvalue problem each)

    def real(g):
        if g not in made:
            made[g] = None if g < infeasible_below else attempt(g)
        return made[g]

    def known(g):
        if g < infeasible_below:
            return False
        if g in made:
            return made[g] is not None
        ok = [h for h, r in made.items() if r is not None]
        bad = [h for h, r in made.items() if r is None and h >= infeasible_below]
        # monotone inference, but not within ``band`` of an attempt with the other outcome: next to
        # the optimum SB10DD's outcomes are not monotone (bench: a failure at 1.2109 between
        # successes at 1.2090 and 1.2129), and there the legacy search's own attempts decide
        if any(h <= g for h in ok) and all(g >= h * (1 + band) for h in bad):
            return True
        if any(h >= g for h in bad) and all(g <= h * (1 - band) for h in ok):
            return False
        return None

    def consistent():
        ok = [h for h, r in made.items() if r is not None]
        bad = [h for h, r in made.items() if r is None]
        return not ok or not bad or min(ok) > max(bad)

    def ask(g):
        k = known(g)
        if k is None:
            raise _Unknown(g)
        return k

    def guess():
        ok = sorted(h for h, r in made.items() if r is not None)[:3]
        floor = max([infeasible_below] + [h for h, r in made.items() if r is None])
        pts = [(h, seen_ind[h] if h in seen_ind else seen_ind.setdefault(h, float(indicator(made[h])))) for h in ok]
        for k in (3, 2):  # through three (inverse quadratic or linear fractional), else the secant through two
            if len(pts) < k:
                continue
            g, s = zip(*pts[:k])
            if not (all(np.isfinite(s)) and all(0 < a < b for a, b in zip(s, s[1:]))):
                continue
            if fit == "fractional" and k == 3:
                t = fractional_root(g, s)
            else:
                t = sum(g[i] * np.prod([-s[j] / (s[i] - s[j]) for j in range(k) if j != i]) for i in range(k))
            if floor < t < ok[0]:
                return float(t)
        return None

    def legacy():
        if stats is not None:
            stats["fallback"] = True
        return gamma_iteration_legacy(real, rtol, start=start, cap=cap, what=what, infeasible_below=infeasible_below)

    used = 0
    while True:
        if not consistent():
            out = legacy()
            break
        try:
            hi, lo = _visits(ask, rtol, start, cap, what)
        except _Unknown as u:
            t = guess() if used < guesses else None
            targets = [u.gamma]
            if t is not None:  # the legacy search's visits just outside the band around the predicted optimum
                used += 1
                seen = []
                _visits(lambda g: (seen.append(g), known(g) if known(g) is not None else g > t)[1], rtol, start, cap, what)
                above = [g for g in seen if g >= t * (1 + band) and known(g) is None]
                below = [g for g in seen if g <= t * (1 - band) and known(g) is None]
                targets = [g for g in (min(above, default=None), max(below, default=None)) if g is not None] or targets
            for g in targets:
                if known(g) is None:
                    real(g)
            continue
        best = real(hi)
        out = (best, hi, lo) if best is not None and consistent() else legacy()
        break
    if stats is not None:
        seen = []
        _visits(lambda g: (seen.append(g), bool(g >= out[1]))[1], rtol, start, cap, what)
        stats.update(attempts=sum(g >= infeasible_below for g in made), fallback=stats.get("fallback", False),
                     legacy_visits=sum(g >= infeasible_below for g in seen))
    return out


def bisect_bracket(upper: Callable[[float], bool], lo: float, hi: float, rtol: float) -> tuple[float, float]:
    """A bracket (lo, hi) with ``upper(hi)`` true and ``upper(lo)`` false halved, at the midpoint,
    until its relative width is at most ``rtol``; returns the final (lo, hi)."""
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        if upper(mid):
            hi = mid
        else:
            lo = mid
    return lo, hi


def bisect_limit(fails: Callable[[float], bool], lo: float, hi: float, rtol: float) -> float:
    """The boundary of a stability limit bracketed by ``fails(lo) = False`` and ``fails(hi) = True``,
    bisected to the relative width ``rtol``; returns the upper end of the final bracket (a value
    at which ``fails`` holds), so a gain chosen below it by a margin is never optimistic."""
    return bisect_bracket(fails, lo, hi, rtol)[1]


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
