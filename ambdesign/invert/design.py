"""The inversion filters F_R of the ``invert`` stage over the recipe's delays (thesis ch. 5.5, 6.3,
eqs. 5.36-5.38, Figs. 6.8/6.9): for each configuration and each delay, the H-infinity right
inverse (:func:`ambdesign.invert.matching.right_inverse`) with its certificate and the exact H2
inverse (:func:`ambdesign.invert.h2.h2_right_inverse`), one table row per (configuration, d).

Configurations (rows of the closed loop ``G_r1`` / ``G_r2`` of ``stabilise.h5``):

- 1: G_ur1, r1 -> u (the AFC signal at the LQGi integrators);
- 2: G_ur2, r2 -> u (at the plant input);
- 3: G_yr1, r1 -> y (imbalance compensation: configuration 1 with the objective y).

Zeros of G on the unit circle (configuration 2: the integral action makes G_ur2(1) = 0) make
E(z0) = M(z0) z0^-d for every stable F, so with M = 1 ||E||_inf >= 1 and no optimal H-infinity
filter exists (:func:`unit_circle_zero_floor`); ``reference = "highpass"`` matches a DC blocker
M (M(1) = 0) in configuration 2 instead.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import control as ct
import numpy as np

from ..lti import freqresp, freqresp_schur
from ..numerics import REDUCTION_MARGIN, is_schur
from .h2 import h2_norm, h2_right_inverse
from .matching import (dc_blocker_ref, error_system, hinf_norm, pick_bound, right_inverse,
                       zero_phase_lowpass_ref)

#: A zero counts as on the unit circle when ||z| - 1| is below this.
UNIT_CIRCLE_TOL = 1e-6
#: Singular values of G(z0) below this (relative to max(1, sigma_max)) span its left null space.
NULL_SPACE_RTOL = 1e-6
#: The unit-circle floor counts as 1 (no H-infinity optimum with M = 1) above 1 - this.
FLOOR_ONE_TOL = 1e-9
#: Columns of the stored table (``invert.h5:/data/table``), in order: results only.
TABLE_COLUMNS = ["config", "d", "pick_bound", "single_zero_floor", "unit_circle_floor", "hinf_norm",
                 "hinf_gamma_infeasible", "hinf_gap_percent", "hinf_order", "hinf_order_reduced", "hinf_norm_reduced",
                 "hinf_dense_max", "hinf_h2", "hinf_filter_gain", "h2_norm", "h2_hinf", "h2_order"]
#: The wall-clock seconds of each row's syntheses: measurements of the machine, not results, so
#: not in the table (whose digest is content: a re-run with the same results must keep it) but
#: stored as the timing metrics ``fr_table_<name>`` (``*_seconds``, left out of the content digest).
TIMING_COLUMNS = ["hinf_seconds", "h2_seconds"]


def unit_circle_zeros(G: ct.StateSpace, tol: float = UNIT_CIRCLE_TOL) -> np.ndarray:
    """The transmission zeros of G on |z| = 1.

    Parameters
    ----------
    G : StateSpace
        Discrete system (p outputs, m inputs).
    tol : float
        A finite zero z counts when ||z| - 1| < tol.

    Returns
    -------
    (k,) complex array
        The zeros on the circle (possibly empty).
    """
    z = np.asarray(G.zeros())
    z = z[np.isfinite(z)]
    return z[np.abs(np.abs(z) - 1.0) < tol]


def unit_circle_zero_floor(G: ct.StateSpace, ref: ct.StateSpace | None, d: int, tol: float = UNIT_CIRCLE_TOL) -> float:
    """Lower bound on ||E||_inf, E = M z^-d I - G F (5.38), from G's zeros z0 on the unit circle.

    With N an orthonormal basis of the left null space of G(z0), N E(z0) = N M(z0) z0^-d for every
    stable F, so ||E||_inf >= ||N M(z0) z0^-d||: 1 for M = 1, 0 when M(z0) = 0 (the DC blocker at
    z0 = 1).

    Parameters
    ----------
    G : StateSpace
        Discrete plant of the inversion (p outputs), sample time ``G.dt`` (s).
    ref : StateSpace or None
        SISO reference M z^-d; None for M = 1 (the delay z^-d itself).
    d : int
        Delay (samples).
    tol : float
        Unit-circle tolerance of :func:`unit_circle_zeros`.

    Returns
    -------
    float
        The largest bound over the zeros on the circle; 0 when there are none.
    """
    best = 0.0
    for z0 in unit_circle_zeros(G, tol):
        z0 = z0 / abs(z0)
        f = np.angle(z0) / (2 * np.pi * G.dt)
        U, s, _ = np.linalg.svd(freqresp(G, np.array([abs(f)]), G.dt)[0])
        N = U[:, s < NULL_SPACE_RTOL * max(1.0, s[0])].conj().T
        if N.shape[0] == 0:
            continue
        R = np.eye(G.noutputs) * z0 ** (-d) if ref is None else freqresp(ref, np.array([abs(f)]), G.dt)[0] * np.eye(G.noutputs)
        best = max(best, float(np.linalg.norm(N @ R, 2)))
    return best


def dense_max(E: ct.StateSpace, n: int) -> float:
    """Largest singular value of E on a uniform grid of n points over [0, Nyquist].

    Screened with the O(n^2) Schur evaluation, the 16 largest re-evaluated with the
    backward-stable LU solve (the Schur form loses digits next to the poles at z = 1 - 2e-5 of the
    integral action).  An independent recheck of the exact norm (AB13DD).

    Parameters
    ----------
    E : StateSpace
        Stable discrete system, sample time ``E.dt`` (s).
    n : int
        Number of grid points.

    Returns
    -------
    float
        max over the grid of sigma_max(E(e^{j 2 pi f dt})).
    """
    f = np.linspace(0.0, 0.5 / E.dt, n)
    s = np.linalg.svd(freqresp_schur(E, f, E.dt), compute_uv=False)[:, 0]
    top = np.argsort(s)[-16:]
    return float(np.linalg.svd(freqresp(E, f[top], E.dt), compute_uv=False)[:, 0].max())


@dataclass(frozen=True)
class InversionOptions:
    """The settings of the inversion (the recipe's ``invert`` section, see ``InvertSpec``)."""

    reference: str
    hinf_eps: float
    hinf_eps_config2: float
    highpass_corner_hz: float
    lowpass_cutoff_hz: float
    lowpass_taps: int
    bisection_rtol: float
    reduce_tolerance: float
    h2_eps: float
    recheck_points: int

    @classmethod
    def of(cls, settings) -> "InversionOptions":
        """From any object with these attributes (the recipe's ``invert`` section)."""
        return cls(**{k: getattr(settings, k) for k in cls.__dataclass_fields__})


@dataclass
class InversionDesign:
    """Every (configuration, d) of the inversion.

    Attributes
    ----------
    rows : dict
        (config, d) -> table row (keys of :data:`TABLE_COLUMNS` and :data:`TIMING_COLUMNS`, plus
        ``hinf_note`` / ``h2_note`` and ``h2_objective``, ``h2_filter_stable``); norms are inf where no
        solution exists.
    filters : dict
        (config, "hinf" | "h2", d) -> stable F_R (the reduced H-infinity filter; the H2 filter).
    circle_zero : dict
        config -> whether G has zeros on the unit circle.
    """

    rows: dict = field(default_factory=dict)
    filters: dict = field(default_factory=dict)
    circle_zero: dict = field(default_factory=dict)

    def table(self) -> np.ndarray:
        """(rows, len(TABLE_COLUMNS)) array; NaN (not applicable) where a value is missing or infinite."""
        t = np.array([[float(r.get(c, np.nan)) for c in TABLE_COLUMNS] for r in self.rows.values()])
        return np.where(np.isfinite(t), t, np.nan)

    def timings(self) -> dict[str, np.ndarray]:
        """Metric name -> (rows,) wall-clock seconds per table row (:data:`TIMING_COLUMNS`; 0 where
        that synthesis did not run)."""
        return {f"fr_table_{c}": np.array([float(r.get(c, 0.0)) for r in self.rows.values()]) for c in TIMING_COLUMNS}

    def notes(self) -> list[str]:
        return [f"config {r['config']} d {r['d']}: {r.get('hinf_note', '')} {r.get('h2_note', '')}".strip()
                for r in self.rows.values()]

    def log_line(self, cfg: int, d: int) -> str:
        row = self.rows[(cfg, d)]
        return (f"config {'1 (y)' if cfg == 3 else cfg}, d = {d:2d}: H-inf ||E|| {row['hinf_norm']:.5f} (bound {row['pick_bound']:.5f}, "
                f"floor {row['single_zero_floor']:.4f}), H2 ||E||_2 {row.get('h2_norm', np.inf):.4f} "
                f"(its ||E||_inf {row.get('h2_hinf', np.inf):.4f})")


def reference_model(opt: InversionOptions, cfg: int, d: int, dt: float):
    """The reference model M of eq. 5.37 for configuration ``cfg`` and delay ``d``: (M z^-d or None
    for M = 1, H-infinity eps, note when M z^-d is not causal)."""
    if opt.reference == "highpass" and cfg == 2:
        return dc_blocker_ref(d, opt.highpass_corner_hz, dt), opt.hinf_eps_config2, None
    if opt.reference == "lowpass" and cfg == 1:
        if d < opt.lowpass_taps - 1:
            return None, opt.hinf_eps, f"d < lowpass_taps - 1 = {opt.lowpass_taps - 1}: M z^-d not causal"
        return zero_phase_lowpass_ref(d, opt.lowpass_cutoff_hz, opt.lowpass_taps, dt), opt.hinf_eps, None
    return None, opt.hinf_eps, None


def _hinf(G, Gs, d, ref, eps, opt: InversionOptions, row: dict):
    """The H-infinity solution and its certificate into ``row``; the reduced filter or None."""
    t0 = time.perf_counter()
    try:
        if row["unit_circle_floor"] >= 1.0 - FLOOR_ONE_TOL:
            raise ValueError("G has zeros on the unit circle: E(z0) = M(z0) z0^-d there for every stable F, "
                             "||E|| >= 1 (configuration 2: set invert.reference: highpass)")
        r = right_inverse(*G, Gs.dt, d, eps=eps, rtol=opt.bisection_rtol, reduce_tol=opt.reduce_tolerance, ref=ref)
    except ValueError as exc:
        row.update(hinf_norm=np.inf, hinf_note=str(exc), hinf_seconds=time.perf_counter() - t0)
        return None
    Fr, E = r.F_reduced, error_system(Gs, r.F, d, ref)
    row.update(hinf_norm=r.achieved_norm, hinf_gamma_infeasible=r.gamma_infeasible,
               # nan (stored -1) for a minimum-phase G, whose bound is 0 (was a ZeroDivisionError)
               hinf_gap_percent=100 * (r.achieved_norm / row["pick_bound"] - 1) if row["pick_bound"] > 0 else np.nan,
               hinf_order=r.F.nstates, hinf_order_reduced=Fr.nstates, hinf_norm_reduced=r.reduced_norm,
               hinf_dense_max=dense_max(E, opt.recheck_points), hinf_h2=h2_norm(E), hinf_filter_gain=hinf_norm(Fr),
               hinf_seconds=time.perf_counter() - t0)
    return Fr


def _h2(G, Gs, d, opt: InversionOptions, row: dict):
    """The H2 solution into ``row``; the filter when it is stable, else None."""
    t0 = time.perf_counter()
    try:
        # E2 in the filter's error coordinates (order n + p d, half error_system's): the same
        # transfer function, its AB13DD norm 5-8x cheaper (h2_right_inverse ``error``)
        F2, J, E2 = h2_right_inverse(*G, Gs.dt, d, eps=opt.h2_eps, error=True)
        stable = is_schur(F2.A, REDUCTION_MARGIN)
        row.update(h2_objective=J, h2_norm=h2_norm(E2), h2_order=F2.nstates,
                   h2_hinf=hinf_norm(E2) if stable else np.inf, h2_seconds=time.perf_counter() - t0,
                   h2_filter_stable=int(stable))
        return F2 if stable else None
    except (ValueError, np.linalg.LinAlgError) as exc:
        row.update(h2_norm=np.inf, h2_note=str(exc), h2_seconds=time.perf_counter() - t0)
        return None


def _hinf_task(cfg: int, plant: tuple, d: int, opt: InversionOptions, row: dict) -> tuple[dict, object]:
    """One H-infinity synthesis (:func:`_hinf`) as an independent task: (its row, the filter or None)."""
    A, B, C, D, dt = plant
    ref, eps, _ = reference_model(opt, cfg, d, dt)
    row = dict(row)
    return row, _hinf((A, B, C, D), ct.ss(A, B, C, D, dt), d, ref, eps, opt, row)


def _h2_task(cfg: int, plant: tuple, d: int, opt: InversionOptions, row: dict) -> tuple[dict, object]:
    """One H2 solution (:func:`_h2`) as an independent task: (its row, the filter or None)."""
    A, B, C, D, dt = plant
    row = dict(row)
    return row, _h2((A, B, C, D), ct.ss(A, B, C, D, dt), d, opt, row)


def synthesis_cost(meth: str, order: int, hinf_possible: bool = True) -> float:
    """A relative CPU estimate of one synthesis, to share them out (largest first): the
    H-infinity bisection's SB10DD calls and the AB13DD / dense-grid rechecks scale like the cube of
    the generalised plant's ``order`` (n + p d for M = 1; measured on the default recipe: d = 20
    costs 3.1 times d = 10, against 4.4 for the cube), the H2 Riccati solution is a few percent of
    that, and an H-infinity problem refused before its synthesis (zeros on the unit circle) costs
    nothing."""
    scale = float(order) ** 3
    return scale * (1.0 if hinf_possible else 0.001) if meth == "hinf" else 0.05 * scale


def share_out(costs: list[float], bins: int) -> list[list[int]]:
    """The longest-processing-time rule: indices of ``costs``, largest first, each to the bin with
    the least cost so far; ``bins`` non-empty lists (fewer when there are fewer items)."""
    load, out = [0.0] * bins, [[] for _ in range(bins)]
    for i in sorted(range(len(costs)), key=lambda i: (-costs[i], i)):
        b = min(range(bins), key=lambda b: (load[b], b))
        load[b] += costs[i]
        out[b].append(i)
    return [b for b in out if b]


def _run_batch(tasks: list) -> list:
    """The results of ``tasks`` ((function, args) pairs) one after the other: one worker's share."""
    return [fn(*args) for fn, args in tasks]


def run_syntheses(tasks: list, costs: list[float], workers: int | None = None) -> list:
    """The results of the independent ``tasks`` in order, shared out by :func:`share_out` over
    ``workers`` forked processes (:func:`ambdesign.runtime.run_independent`; default
    :func:`ambdesign.runtime.default_workers`), one batch per worker: the Dask scheduler orders
    independent tasks by their random key names, so a batch per worker is what keeps the largest
    first.  Each task computes what it computes alone: the results do not depend on ``workers``."""
    from ..runtime import default_workers, run_independent

    bins = share_out(costs, max(1, default_workers() if workers is None else workers))
    done = run_independent([(_run_batch, ([tasks[i] for i in b],)) for b in bins], len(bins))
    out = [None] * len(tasks)
    for b, res in zip(bins, done):
        for i, r in zip(b, res):
            out[i] = r
    return out


def design_inversions(plants: dict, delays, opt: InversionOptions, log=None,
                      workers: int | None = None) -> InversionDesign:
    """F_R = argmin ||M z^-d I - G F|| (eq. 5.37) for every configuration and delay.

    The H-infinity and H2 syntheses of the (configuration, d) pairs are independent: they run on
    ``workers`` processes (:func:`run_syntheses`), with the same filters and table as one after
    the other; the log follows the configurations and delays in order.

    Parameters
    ----------
    plants : dict
        config -> (A, B, C, D, dt): the map r -> u (or y) of that configuration, n states,
        4 inputs, 4 outputs, sample time dt (s).
    delays : sequence of int
        The delays d (samples), each >= 1.
    opt : InversionOptions
        Reference model, regularisations, bisection and reduction tolerances, recheck grid.
    log : callable, optional
        Called with one progress line per (configuration, d).
    workers : int, optional
        Worker processes (:func:`ambdesign.runtime.default_workers` when None; 1: this process).

    Returns
    -------
    InversionDesign
        The table rows and the stable filters.
    """
    out = InversionDesign()
    tasks, costs, keys = [], [], []
    for cfg, (A, B, C, D, dt) in plants.items():
        Gs = ct.ss(A, B, C, D, dt)
        on_circle = out.circle_zero[cfg] = unit_circle_zeros(Gs).size > 0
        for d in delays:
            ref, eps, not_causal = reference_model(opt, cfg, d, dt)
            # the floor sees the DC blocker only (the lowpass M has M(1) = 1, as M = 1 has)
            circle = unit_circle_zero_floor(Gs, ref if opt.reference == "highpass" else None, d) if on_circle else 0.0
            if not_causal:
                out.rows[(cfg, d)] = dict(config=cfg, d=d, unit_circle_floor=circle, pick_bound=np.nan,
                                          single_zero_floor=np.nan, hinf_norm=np.inf, h2_norm=np.inf, hinf_note=not_causal)
                continue
            bound, floor = pick_bound(A, B, C, D, d, ref)
            row = out.rows[(cfg, d)] = dict(config=cfg, d=d, unit_circle_floor=circle, pick_bound=max(bound, circle),
                                            single_zero_floor=max(floor, circle))
            order = A.shape[0] + C.shape[0] * (d if ref is None else ref.nstates)
            for meth, task in (("hinf", _hinf_task), ("h2", _h2_task)):
                tasks.append((task, (cfg, (A, B, C, D, dt), d, opt, row)))
                costs.append(synthesis_cost(meth, order, circle < 1.0 - FLOOR_ONE_TOL))
                keys.append((cfg, meth, d))
    for (cfg, meth, d), (row, F) in zip(keys, run_syntheses(tasks, costs, workers)):
        out.rows[(cfg, d)].update(row)
        if F is not None:
            out.filters[(cfg, meth, d)] = F
    for cfg, d in dict.fromkeys((cfg, d) for cfg, _, d in keys):  # in order; a non-causal M z^-d was not solved
        if log:
            log(out.log_line(cfg, d))
    return out
