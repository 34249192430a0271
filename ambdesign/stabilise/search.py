"""Choosing LQGi weights from what a rig gives: the identified model, the measured FRD and the
known drift of the bending modes with speed (see :mod:`ambdesign.stabilise.robust`).

A candidate is feasible when its closed loop is stable with the model and with the mode-shifted
models, and the loop on the measured FRD follows the model's (Nyquist consistency).  Its score is
the worst per-axis output-sensitivity peak over the FRD (at the sweep frequencies) and over the
three models (dense grid), plus a penalty per Hz of sensitivity bandwidth below the goal.  Random
search over the log-weights, then Nelder-Mead from the best few (scipy.optimize); when the best
design score is still above the target, a fixed-structure tuning of its gains on the same score
(:mod:`ambdesign.stabilise.tune`, :func:`tune`).

Cost (issue 19): a candidate is decided as early as its data allow (Riccati failure, an unstable
loop with a design model, then the Nyquist consistency on the FRD's few points, before the dense
grid); one eigen-decomposition of each closed loop gives its stability and its per-axis
sensitivity on the dense grid (:func:`ambdesign.stabilise.robust.loop_modes`), one of the controller its
response on the FRD's frequencies (:func:`ambdesign.lti.freqresp_modal`); the plants' responses
are computed once per design set; only the two figures the score needs are computed per
candidate, the full sensitivity figures once for the chosen one.  The searches of several goals
are independent and run as Dask tasks (:func:`search_goals`), each search whole in one task, so
the result does not depend on the number of workers.  The contact-constrained lift-off search
(:func:`search_contact`) takes the lift-off search's own random draws (its first round: the same
seed, box and score) instead of scoring them again, and runs its polishes as tasks on the same
workers.  The Nelder-Mead polishes' simplex steps (three quarters of the evaluations) design
their LQGi by the doubling Riccati solver (:func:`ambdesign.stabilise.lqgi.solve_dare_doubling`)
and, in the constrained search, take the modal contact loop gain: both only steer the simplex,
and every candidate kept or returned is evaluated by the Schur solver and python-control's
evaluation, so the designs are those of the steps on the Schur solver, bit for bit (bench and
own_spindle_fe: every controller matrix and metric of stabilise.h5 unchanged)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import control as ct
import numpy as np
from scipy.optimize import minimize

from ..lti import freqresp, freqresp_modal
from ..numerics import closed_loop_radius
from ..recipe import LQGiSearch
# the worker processes are ambdesign.runtime's (run_independent: verify's scenarios use them too); these names
# stay, for search_goals's choice between one process and the workers, and the tests that patch them
from .. import runtime
from ..runtime import can_fork as _can_fork, default_workers, worker_init as _worker_init  # noqa: F401
from .initial import FitResult, fit_initial
from .lqgi import LQGi, design_lqgi
from . import tune as tune_mod
from .tune import TuneResult, tune_gains
from .robust import (axis_peak, axis_peak_modal, loop_modes, nyquist_consistency_deg, resonance_grid,
                     sensitivity_figures, shift_modes, sv_peak)

INFEASIBLE = 100.0
PARAMS = ["q_i", "r_u", "w_u", "v_y", "w_state", "rear_q_y", "rear_r_u", "q_dy"]


def weights(lg: np.ndarray) -> dict:
    """Map the 8 log10 parameters to design_lqgi keyword arguments (front/rear ratios)."""
    q_i, r_u, w_u, v_y, w_state, rq, rr, q_dy = 10.0 ** np.asarray(lg, float)
    return dict(q_y=[1.0, 1.0, rq, rq], q_i=q_i, r_u=[r_u, r_u, r_u * rr, r_u * rr], w_u=w_u, v_y=v_y,
                w_state=w_state, q_dy=q_dy)


@dataclass
class DesignSet:
    model: tuple
    dt: float
    f_frd: np.ndarray
    P_frd: np.ndarray
    shift: float
    nyquist_max_deg: float
    f_dense: np.ndarray = field(default_factory=lambda: np.zeros(0))
    extra: tuple = ()  # further design models as they are (the per-mode drift models, the model identified at speed)

    def __post_init__(self):
        A, B, C, D = self.model
        self.models = [self.model] + ([shift_modes(A, B, C, D, self.dt, s) for s in (-self.shift, self.shift)] if self.shift else [])
        self.models += [tuple(m) for m in self.extra]
        if not len(self.f_dense):
            # dense log grid, refined across every lightly damped mode of the design models
            f = np.geomspace(1.0, 0.499 / self.dt, 700)
            for m in self.models:
                f = resonance_grid(f, np.linalg.eigvals(m[0]), self.dt)
            self.f_dense = f
        self.P_dense = [freqresp(m, self.f_dense, self.dt) for m in self.models]
        self.P_model_at_frd = freqresp(self.model, self.f_frd, self.dt)
        self.ss = [ct.ss(*m, self.dt) for m in self.models]
        self.f_all = np.concatenate([self.f_frd, self.f_dense])  # one controller response for both grids


@dataclass
class Candidate:
    """One weight set: log10 weights ``lg``, score (dB, lower is better), feasibility and why not,
    the design, and its figures on the FRD (``frd``) and on the design models (``model``, one dict
    per model): the full :func:`sensitivity_figures` for the chosen candidate of a search, only
    the ranked figures of :func:`axis_peak` for the others (None when decided before the sweep)."""

    lg: np.ndarray
    score: float
    feasible: bool
    why: str = ""
    lqgi: LQGi | None = None
    frd: dict | None = None
    model: list | None = None
    nyquist_deg: float = np.nan
    rounds: int = 0  # search rounds run before this candidate was chosen (see :func:`search`)
    # what made the gains: "weights" (the weight search), "gain_tuning" (the tuning from the weight
    # search's best), "initial_fit" (the LQGi fitted to the initial controller's loop) or
    # "initial_fit_tuning" (the tuning from that fit): see :func:`search`
    rule: str = "weights"
    tuning: TuneResult | None = None  # the record of the gain tuning, when it ran (see :func:`tune`)
    fit: FitResult | None = None  # the record of the fit to the initial controller, when it ran
    initial_frd_db: float | None = None  # the initial controller's FRD per-axis peak, when given
    initial_bandwidth_hz: float | None = None  # its bandwidth (the smaller of the FRD's and the model's)
    weight_search_frd_db: float | None = None  # the weight search's best's FRD per-axis peak
    bandwidth_goal_hz: float | None = None  # the bandwidth goal the design was scored with
    start_why: str = ""  # which start the gain tuning took and why (see :func:`search`)
    # which requirement gave way: "" none, "bandwidth" (the goal lowered to the initial
    # controller's), "initial" (the design is worse on the FRD than the initial controller),
    # "mimo" (its worst-direction FRD peak is above the MIMO rule's limit: see :func:`search`)
    relaxed: str = ""
    # the MIMO rule (issue 14, zoo-s0-002; :func:`search`'s ``mimo``): the largest singular value of
    # S_o on the FRD, its peak (dB) and frequency (Hz) for this design (computed when needed,
    # :func:`frd_sv_db`), the initial controller's peak, the limit and which rule set it
    frd_sv_db: float | None = None
    frd_sv_hz: float | None = None
    initial_frd_sv_db: float | None = None
    frd_sv_cap_db: float | None = None
    frd_sv_rule: str = ""  # "initial_peak" (the initial controller's peak) or "target" (sensitivity_target_db)
    # the index of a random candidate in the search's random stream (round-major: round r's k-th
    # draw is (r - 1) n_random + k), -1 for the polish's and the tuning's: lets the
    # contact-constrained search take the first round's draws instead of drawing them again
    # (:func:`search_contact`)
    draw: int = -1


def evaluate(lg, ds: DesignSet, bw_min: float, full: bool = False, legacy: bool = False,
             riccati: str = "schur") -> Candidate:
    """Design the LQGi of log10 weights ``lg`` and score it on ``ds`` (see the module docstring).

    Parameters
    ----------
    lg : (8,) array_like
        log10 weights in the order of :data:`PARAMS`.
    ds : DesignSet
        Model, mode-shifted models, FRD and grids.
    bw_min : float
        Bandwidth goal (Hz); each Hz below it costs 2 dB of score.
    full : bool
        Compute every sensitivity figure (for the chosen candidate), not only the ranked two.
    legacy : bool
        The evaluation before issue 19 (python-control's closed loops, one LU solve per
        frequency, every figure, the FRD and the dense grid before the Nyquist test), kept for
        ``benchmarks/bench_stabilise.py``; the same scores to rounding (1e-11 relative), so the
        same ranking and the same design.
    riccati : {"schur", "doubling"}
        The Riccati solver of :func:`ambdesign.stabilise.lqgi.design_lqgi`: "doubling" (the same
        gains to about 1e-10 relative, 3 times cheaper) for the evaluations inside the Nelder-Mead
        polishes, which only steer the simplex; every candidate a search keeps, ranks against
        the others or returns (the random draws, each polish's end point, the chosen design) is
        evaluated with "schur", so the designs are those of the Schur solver, bit for bit, unless
        two of the polish's scores came within that 1e-10 of each other (issue 19: the bench,
        own_spindle_fe and the tests' plants give the same designs bit for bit).

    Returns
    -------
    Candidate
    """
    lg = np.asarray(lg)
    try:
        L = design_lqgi(*ds.model[:3], ds.dt, **weights(lg), riccati=riccati)
    except (np.linalg.LinAlgError, ValueError) as exc:
        return Candidate(lg, INFEASIBLE + 20, False, f"Riccati: {exc}")
    if legacy:
        return _evaluate_legacy(lg, L, L.controller, ds, bw_min)
    return score_lqgi(L, lg, ds, bw_min, full)


def score_lqgi(L: LQGi, lg, ds: DesignSet, bw_min: float, full: bool = False, refine: bool = False) -> Candidate:
    """Score the LQGi ``L`` (whatever made its gains; ``lg`` the log10 weights it is labelled
    with) on ``ds``: the figures of :func:`evaluate` after the Riccati design.  ``refine``
    evaluates each design model's loop on the dense grid refined across that loop's own lightly
    damped poles (:func:`ambdesign.stabilise.robust.resonance_grid`, as the stage's gate does),
    so that a sharp closed-loop peak between grid points counts: the score of the gain tuning,
    whose many gains could otherwise place peaks between the points of a fixed grid."""
    K = L.controller
    loops = []
    for i, P in enumerate(ds.models):  # decided at the first design model the loop is unstable with
        loops.append(loop_modes(P, K))
        if loops[-1].radius >= 1.0:
            rho = loops[-1].radius
            return Candidate(lg, INFEASIBLE + 10 * rho, False, f"unstable on design model {i} (rho {rho:.4f})", L)
    on_grid = full or any(lp.W is None for lp in loops)
    # the chosen candidate's figures (the stage's metrics) by the LU solve, as before issue 19
    Kall = (freqresp if full else freqresp_modal)(K, ds.f_all if on_grid else ds.f_frd, ds.dt)
    Kf, Kd = Kall[: len(ds.f_frd)], Kall[len(ds.f_frd):]
    ny = nyquist_consistency_deg(ds.P_frd, ds.P_model_at_frd, Kf)
    if ny > ds.nyquist_max_deg:  # decided: the dense figures cannot make it feasible
        return _ranked(lg, L, None, None, ny, ds.nyquist_max_deg, bw_min)
    if full:
        frd = sensitivity_figures(ds.P_frd, Kf, ds.f_frd)
        mods = [sensitivity_figures(P, Kd, ds.f_dense) for P in ds.P_dense]
    else:
        frd = axis_peak(ds.P_frd, Kf, ds.f_frd)
        mods = [axis_peak(P, Kd, ds.f_dense) if lp.W is None else axis_peak_modal(lp, ds.f_dense, ds.dt)
                for P, lp in zip(ds.P_dense, loops)]
    if refine:
        for j, (m, lp) in enumerate(zip(ds.models, loops)):
            fg = resonance_grid(ds.f_dense, lp.lam, ds.dt)
            mods[j] = (axis_peak(freqresp(m, fg, ds.dt), freqresp(K, fg, ds.dt), fg) if lp.W is None
                       else axis_peak_modal(lp, fg, ds.dt))
    return _ranked(lg, L, frd, mods, ny, ds.nyquist_max_deg, bw_min)


def _evaluate_legacy(lg, L: LQGi, K, ds: DesignSet, bw_min: float) -> Candidate:
    """The evaluation before issue 19: python-control's closed loops, one LU solve per frequency
    on both grids and every figure of every candidate."""
    for i, P in enumerate(ds.ss):
        rho = closed_loop_radius(P, K)
        if rho >= 1.0:
            return Candidate(lg, INFEASIBLE + 10 * rho, False, f"unstable on design model {i} (rho {rho:.4f})", L)
    Kf = freqresp(K, ds.f_frd, ds.dt)
    frd = sensitivity_figures(ds.P_frd, Kf, ds.f_frd)
    ny = nyquist_consistency_deg(ds.P_frd, ds.P_model_at_frd, Kf)
    Kd = freqresp(K, ds.f_dense, ds.dt)
    mods = [sensitivity_figures(P, Kd, ds.f_dense) for P in ds.P_dense]
    return _ranked(lg, L, frd, mods, ny, ds.nyquist_max_deg, bw_min)


def _ranked(lg, L: LQGi, frd, mods, ny: float, ny_max: float, bw_min: float) -> Candidate:
    """The candidate's score: INFEASIBLE + ny / 90 when the FRD loop departs from the model by
    more than ``ny_max`` degrees, else the worst per-axis peak plus 2 dB per Hz of bandwidth
    below ``bw_min``."""
    if ny > ny_max:
        return Candidate(lg, INFEASIBLE + ny / 90, False, f"FRD loop departs from the model by {ny:.0f} deg",
                         L, frd, mods, ny)
    peak = max([frd["peak_axis_db"]] + [m["peak_axis_db"] for m in mods])
    bw = min(frd["bandwidth_hz"], mods[0]["bandwidth_hz"])
    return Candidate(lg, peak + 2.0 * max(0.0, bw_min - bw), True, "", L, frd, mods, ny)


def search(ds: DesignSet, spec: LQGiSearch, bw_min: float, log=lambda s: None, legacy: bool = False,
           target_db: float | None = None, initial=None, conflict: str = "relax_bandwidth",
           fit_above_db: float | None = None, mimo: bool = False) -> tuple[Candidate, list[Candidate]]:
    """Random search, then Nelder-Mead polish of the best ``n_polish`` feasible candidates, in
    rounds: the first round is the recipe's (``n_random`` candidates); while the best design score
    (the worst per-axis peak over the FRD and the design models, rig-visible) is above
    ``target_db`` and fewer than ``spec.max_rounds`` rounds ran, a further ``n_random`` candidates
    are drawn from the same random stream and the best ``n_polish`` feasible ones of that round
    polished.  A design that meets the target in the first round is the one-round search's, bit
    for bit; ``target_db`` None (or ``max_rounds`` 1) is the one-round search.

    The initial controller (``initial``, (A, B, C, D) of the controller that levitated the rotor
    in the experiments, e -> u; issue 14 §1): its per-axis peak on the FRD is the most the search's
    design may have there (``init_db``, the quantity and the limit of the stage's gate
    ``lqgi_frd_not_worse_than_initial``).  The rule:

    1. the weight search's best is within ``init_db`` (1e-9 dB): it stands, and the gain tuning
       runs from it (with ``init_db`` as a cap) only when its score is above ``target_db``; a
       design that meets both is the weight search's, bit for bit (the bench);
    2. else the LQGi closest to the initial controller's loop is fitted
       (:func:`ambdesign.stabilise.initial.fit_initial`, from the weight search's best gains, with
       the cap pass that holds its FRD peak below ``init_db``: the LQGi structure represents
       K_init's loop only to the fit's accuracy, a few thousandths of a dB either side), and the
       start of the gain tuning is whichever of the fit and the weight search's best has the
       lower design score plus :data:`CAP_PENALTY` dB per dB of FRD peak above ``init_db``
       (:func:`capped_score`), the cap a constraint of the tuning's local problems from the fit
       (from the weight search's best, above the cap, the tuning runs on the plain design score:
       a cap at 100 dB per dB it cannot reach would rank the FRD before the design models'
       robustness, which the safety gate checks); a fit that wins and whose capped score meets
       ``target_db`` stands untuned (as the weight search's best does under rule 1);
    3. the bandwidth conflict: when the initial controller's own bandwidth (the smaller of the
       FRD's and the model's, as a candidate's is ranked) is below ``bw_min``, no LQGi that
       follows its loop reaches ``bw_min``.  ``conflict`` "relax_bandwidth" (the default: the rig
       already runs the initial controller, and its replacement may not be worse on the rig's own
       measurement) scores the fit and the tuning from it at the initial controller's bandwidth
       (``bandwidth_goal_hz``; ``relaxed`` "bandwidth"); "keep_bandwidth" and "refuse" score them
       at ``bw_min`` and rank the two starts by the plain design score, so the design may stay
       worse on the FRD (``relaxed`` "initial"; the stage refuses it under "refuse").

    Without the gain tuning (``spec`` 0 steps, the lift-off LQGi's default), none of this runs,
    unless ``fit_above_db`` is given (the stage gives the lift-off LQGi its gate,
    ``stabilise.sensitivity_gate_db``): then, when the weight search's best has a design score
    above it (it misses ISO 14839-3 zone A on the rig's own data) and is worse on the FRD than the
    initial controller, which lifted the rotor in the rig's experiments, the fit to the initial
    controller's loop replaces it if it ranks better (rule 2's ranking, the fit not tuned).

    The MIMO rule (``mimo``, with an initial controller; issue 14, zoo-s0-002): the per-axis
    peak alone lets a design buy its score with cross-coupled robustness (zoo-s0-002: the gain
    tuning took the per-axis FRD peak from 7.76 to 6.65 dB and the largest singular value of
    S_o = (I + P K)^-1 on the FRD from 8.49 dB at 260 Hz to 18.47 dB at 30 Hz; the compliance
    (I + P K)^-1 P below 300 Hz rose 4.3 times and verify's LQGi-alone run touched down).  So the
    design's worst-direction FRD peak max_k sigma_1(S_o(z_k)) may not exceed

        sv_cap = max(that of the initial controller, ``target_db``)    (dB)

    (rule "initial_peak" where the initial controller's peak sets it, "target" where the recipe's
    per-axis target does: a design within the target in every direction costs the rig nothing,
    while "not above the initial's" alone would refuse zoo-s0-000's and -001's fits, 0.03-0.05 dB
    above their initial controllers' 4.45 and 2.90 dB peaks, which are the per-axis fits' own
    accuracy).  It is a constraint of the design, as the per-axis cap is: a weight search's best
    above ``sv_cap`` counts as worse than the initial controller (the fit runs, rule 2), the ranking
    of the two starts and the untuned fit's standing add :data:`CAP_PENALTY` dB per dB above it
    (:func:`capped_score`), and the gain tuning holds it as a constraint of its local problems
    (:func:`ambdesign.stabilise.tune.tune_gains`'s ``sv_cap_db``) and of its exact score.  The fit
    follows the initial loop only to its accuracy (zoo-s0-002's fit 8.59 dB against the initial's
    8.49 dB), so its cap pass holds ``sv_cap`` too (:func:`ambdesign.stabilise.initial.fit_initial`'s
    ``sv_cap_db``), and a fit start is tuned against ``sv_cap`` itself: until s43 the tuning's cap
    was the start's own peak, and zoo-s0-002's and -005's LQGi came out 0.085 and 0.011 dB above the
    initial controller's, worse on the rig's own measurement.  Where a weight-search start is above
    ``sv_cap`` (the fit lost), the tuning's cap is that start's own peak, so the tuning never raises
    it; where the rule is missed the record says by how much (``relaxed`` "mimo").
    Under the rule the tuning also stops at the first step within ``target_db`` (zoo-s0-002: held in
    the worst direction, 20 steps pushed the per-axis score to 5.53 dB, past the 8 dB target), for
    every tuned start, so a tuned design moves even where the cap does not bind; a design that is
    not tuned (every CI recipe: the bench's weight search meets the target, 6.63 against 12.17 dB
    in the worst direction) is the same, bit for bit.

    The returned candidate records ``initial_frd_db``, ``initial_bandwidth_hz``,
    ``weight_search_frd_db``, ``bandwidth_goal_hz``, ``start_why`` (which start won and why) and
    ``relaxed`` (which requirement gave way, "" none), and the MIMO rule's ``frd_sv_db``,
    ``frd_sv_hz``, ``initial_frd_sv_db``, ``frd_sv_cap_db`` and ``frd_sv_rule`` (with ``mimo``).

    Returns the best candidate (with its full figures), the ranked list of every random
    candidate, and records the rounds run in ``best.rounds``.  ``legacy`` selects the evaluation
    before issue 19 (see :func:`evaluate`)."""
    bounds = np.array([spec.log10_q_i, spec.log10_r_u, spec.log10_w_u, spec.log10_v_y, spec.log10_w_state,
                       spec.log10_rear_q_y, spec.log10_rear_r_u, spec.log10_q_dy], float)
    rng = np.random.default_rng(spec.seed)
    cands: list[Candidate] = []
    best, rounds = None, 0
    max_rounds = 1 if target_db is None else spec.max_rounds
    while rounds < max_rounds and (best is None or best.score > target_db):
        rounds += 1
        batch = [evaluate(rng.uniform(bounds[:, 0], bounds[:, 1]), ds, bw_min, legacy=legacy)
                 for _ in range(spec.n_random)]
        for k, c in enumerate(batch):
            c.draw = (rounds - 1) * spec.n_random + k
        batch.sort(key=lambda c: c.score)
        feas = [c for c in batch if c.feasible]
        log(f"round {rounds}: {len(feas)} of {len(batch)} random candidates feasible; best score {batch[0].score:.2f}"
            if rounds > 1 else f"{len(feas)} of {len(batch)} random candidates feasible; best score {batch[0].score:.2f}")
        if best is None or batch[0].score < best.score:
            best = batch[0]
        cands = sorted(cands + batch, key=lambda c: c.score)
        for c in feas[: spec.n_polish]:
            if spec.polish_evals == 0:
                break
            res = minimize(lambda x: evaluate(np.clip(x, bounds[:, 0], bounds[:, 1]), ds, bw_min, legacy=legacy,
                                              riccati="schur" if legacy else "doubling").score,
                           c.lg, method="Nelder-Mead", options=dict(maxfev=spec.polish_evals, xatol=0.01, fatol=0.005))
            p = evaluate(np.clip(res.x, bounds[:, 0], bounds[:, 1]), ds, bw_min, legacy=legacy)
            log(f"polished {c.score:.2f} -> {p.score:.2f}")
            if p.score < best.score:
                best = p
    tuning, fit, init_db, init_bw = None, None, None, None
    if initial is not None and not legacy:
        K_init = freqresp(initial, ds.f_frd, ds.dt)  # the initial controller on the sweep frequencies
        init_fig = axis_peak(ds.P_frd, K_init, ds.f_frd)
        init_db = float(init_fig["peak_axis_db"])
        # its bandwidth as a candidate's is ranked (the smaller of the FRD's and the model's)
        init_bw = float(min(init_fig["bandwidth_hz"],
                            axis_peak(ds.P_dense[0], freqresp(initial, ds.f_dense, ds.dt), ds.f_dense)["bandwidth_hz"]))
    sv_cap, sv_rule, init_sv = None, "", None  # the MIMO rule (see the docstring)
    if mimo and init_db is not None:
        init_sv = sv_peak(ds.P_frd, K_init, ds.f_frd)[0]
        sv_cap, sv_rule = ((init_sv, "initial_peak") if target_db is None or init_sv >= target_db
                           else (float(target_db), "target"))
    # (1e-9 dB: the modal and the LU-solved FRD figures agree to 1e-11 relative)
    above_init = init_db is not None and (not best.feasible or best.frd["peak_axis_db"] > init_db + 1e-9
                                          or (sv_cap is not None and frd_sv_db(best, ds) > sv_cap + SV_TOL_DB))
    ws_frd = best.frd["peak_axis_db"] if best.feasible else None
    steps = spec.tuning_steps("lqgi")
    bw_goal, why = bw_min, ("the weight search's best is not worse on the FRD than the initial controller"
                            if init_db is not None and not above_init else "no initial controller given")
    fit_only = (steps == 0 and fit_above_db is not None and above_init
                and (not best.feasible or best.score > fit_above_db))
    if (not legacy and target_db is not None and (steps > 0 or fit_only) and best.lqgi is not None
            and (above_init or (best.feasible and best.score > target_db))):
        start = best
        if above_init:  # start from the initial controller's loop (the weight search's gains do not beat it)
            # the bandwidth conflict (the initial controller below the goal): see the docstring
            short = init_bw < bw_min
            bw_fit = min(bw_min, init_bw) if conflict == "relax_bandwidth" else bw_min
            # the ranking of the two starts: with the FRD cap, unless the bandwidth goal the initial
            # controller misses is to be kept (then the plain score at bw_min)
            rank_cap = None if short and conflict != "relax_bandwidth" else init_db
            rank_sv = None if rank_cap is None else sv_cap

            def ranked(c):
                return capped_score(c, rank_cap, rank_sv, ds)
            t0 = time.process_time()
            fit = fit_initial(best.lqgi, initial, ds, cap_db=init_db, all_models=True, sv_cap_db=sv_cap)
            cf = score_lqgi(fit.lqgi, best.lg, ds, bw_fit)
            ref = best if bw_fit == bw_min or not best.feasible else score_lqgi(best.lqgi, best.lg, ds, bw_fit)
            log(f"initial controller: FRD per-axis peak {init_db:.3f} dB, bandwidth {init_bw:.1f} Hz; the weight "
                "search's best " + (f"{ws_frd:.3f} dB" if best.feasible else "is infeasible")
                + f"; LQGi fitted to the initial loop (relative residual {fit.rel_residual:.4f}, {fit.nfev} evaluations"
                + (f", FRD peak {fit.frd_peak_before_cap_db:.4f} dB before the cap pass ({fit.cap_nfev} evaluations)"
                   if fit.cap_nfev else "")
                + (f", FRD sigma_1 peak {fit.frd_sv_before_cap_db:.4f} -> {fit.frd_sv_db:.4f} dB (MIMO limit "
                   f"{fit.sv_cap_db:.4f} dB)" if fit.cap_nfev and fit.frd_sv_db is not None else "")
                + f", {time.process_time() - t0:.1f} s CPU): "
                + (f"score {cf.score:.2f} dB (bandwidth goal {bw_fit:g} Hz), FRD peak {cf.frd['peak_axis_db']:.4f} dB"
                   if cf.feasible else cf.why))
            how = (f"the design score at {bw_fit:.3g} Hz plus 100 dB per dB above the initial's FRD peak"
                   + (f" and above the MIMO limit {sv_cap:.2f} dB" if rank_sv is not None else "")
                   if rank_cap is not None else f"the design score at {bw_min:g} Hz (initial_conflict '{conflict}')")
            if cf.feasible and (not ref.feasible or ranked(cf) < ranked(ref)):
                start, cf.rule, bw_goal = cf, "initial_fit", bw_fit
                why = ("the weight search's best is worse on the FRD than the initial controller; the fit to its loop "
                       f"ranks better ({how}: {ranked(cf):.2f} against "
                       + (f"{ranked(ref):.2f} dB)" if ref.feasible else "an infeasible one)"))
            else:
                why = ("the weight search's best is worse on the FRD than the initial controller, but the fit to its "
                       f"loop ranks no better ({how}): " + (cf.why if not cf.feasible else
                                                           f"{ranked(cf):.2f} against "
                                                           f"{ranked(ref):.2f} dB"))
        if fit_only or (start.rule == "initial_fit" and capped_score(start, init_db, sv_cap, ds) <= target_db):
            best = start  # the fit already meets the target (not worse on the FRD): no tuning, as in rule 1
        elif start.feasible:
            rule, ws_score = start.rule, best.score
            # the cap where the start is the fit or within it; a weight-search start above it (the fit
            # lost) is tuned on the plain design score: 100 dB per dB would put a cap the tuning cannot
            # reach before the design models' robustness, which the safety gate checks
            cap = init_db if init_db is not None and (rule == "initial_fit" or not above_init) else None
            # the MIMO cap of the tuning: the rule's limit where the start is the fit to the initial loop (the fit
            # follows that loop only to its accuracy, so its worst-direction peak lands a few hundredths of a dB either
            # side of the initial controller's: on zoo-s0-002 and -005 (s43) 0.085 and 0.011 dB above, which the
            # returned LQGi kept, worse on the rig's own measurement than the controller it replaces; the capped
            # score's 100 dB per dB makes removing that excess the tuning's first job, as the per-axis cap does);
            # for a weight-search start the MIMO limit alone rejected, its own peak (the tuning never raises it; 100
            # dB per dB from far above would trade the design models' robustness for the cap)
            sv_tune = (None if sv_cap is None else sv_cap if rule == "initial_fit"
                       else max(sv_cap, frd_sv_db(start, ds)))
            # under the MIMO rule the tuning stops at the target: on zoo-s0-002, held in the worst direction, the
            # 20 steps pushed the per-axis score on (design score 5.53 dB, FRD 5.43 dB) past the target 8 dB
            best = tune(start, ds, bw_goal, steps, log, frd_cap_db=cap, admissible=keeps_controller_stable(start.lqgi),
                        sv_cap_db=sv_tune, stop_db=None if sv_tune is None else target_db)
            tuning = best.tuning
            tuning.weight_search_score = ws_score
            if tuning.accepted:
                best.rule = "gain_tuning" if rule == "weights" else "initial_fit_tuning"
            else:
                best.rule = rule
    if best.feasible and not legacy:  # the same score, every figure
        rule = best.rule
        best = (evaluate(best.lg, ds, bw_min, full=True) if rule == "weights"
                else score_lqgi(best.lqgi, best.lg, ds, bw_goal, full=True))
        best.rule = rule
    best.rounds, best.tuning, best.fit, best.initial_frd_db = rounds, tuning, fit, init_db
    best.initial_bandwidth_hz, best.bandwidth_goal_hz, best.weight_search_frd_db = init_bw, bw_goal, ws_frd
    best.start_why = why
    if sv_cap is not None and best.feasible:  # the MIMO rule's record (the same bits as frd["peak_sv_db"])
        best.frd_sv_db, best.frd_sv_hz = sv_peak(ds.P_frd, freqresp(best.lqgi.controller, ds.f_frd, ds.dt), ds.f_frd)
        best.initial_frd_sv_db, best.frd_sv_cap_db, best.frd_sv_rule = init_sv, sv_cap, sv_rule
    if init_db is not None and best.feasible:
        if best.frd["peak_axis_db"] > init_db + 1e-9:
            best.relaxed = "initial"  # the never-worse rule is missed (by how much: the stage's gate)
        elif sv_cap is not None and best.frd_sv_db > sv_cap + SV_TOL_DB:
            best.relaxed = "mimo"  # the MIMO rule is missed (the stage's gate says by how much)
        elif bw_goal < bw_min:
            best.relaxed = "bandwidth"
    return best, cands


#: dB of score per dB of the design's FRD per-axis peak above the initial controller's: the
#: tuning's exact score when it is given the cap (a design above it is worse on the rig's own
#: measurement than the controller the rig already had; see ambdesign.stabilise.tune.CAP_PENALTY)
CAP_PENALTY = tune_mod.CAP_PENALTY
#: the MIMO rule's tolerance (dB) in the search, the metric and the gate alike: the modal and the LU-solved
#: FRD figures agree to 1e-11 relative
SV_TOL_DB = 1e-9


def capped_score(c: Candidate, cap_db: float | None, sv_cap_db: float | None = None,
                 ds: DesignSet | None = None) -> float:
    """The design score of the feasible ``c`` plus :data:`CAP_PENALTY` per dB of its FRD per-axis
    peak above ``cap_db`` (nothing when ``cap_db`` is None) and per dB of its worst-direction FRD
    peak (:func:`frd_sv_db` on ``ds``) above ``sv_cap_db`` (the MIMO rule of :func:`search`;
    nothing when None)."""
    out = c.score if cap_db is None else c.score + CAP_PENALTY * max(0.0, c.frd["peak_axis_db"] - cap_db)
    return out if sv_cap_db is None else out + CAP_PENALTY * max(0.0, frd_sv_db(c, ds) - sv_cap_db)


def frd_sv_db(c: Candidate, ds: DesignSet) -> float:
    """The worst-direction sensitivity peak of the feasible ``c`` on the FRD,
    max_k 20 log10 sigma_1((I + P_FRD K)^-1 (z_k)) (dB, :func:`ambdesign.stabilise.robust.sv_peak`),
    computed once and kept in ``c.frd_sv_db``."""
    if c.frd_sv_db is None:
        c.frd_sv_db = sv_peak(ds.P_frd, freqresp(c.lqgi.controller, ds.f_frd, ds.dt), ds.f_frd)[0]
    return c.frd_sv_db


def tune(c: Candidate, ds: DesignSet, bw_min: float, steps: int, log=lambda s: None,
         frd_cap_db: float | None = None, admissible=None, sv_cap_db: float | None = None,
         stop_db: float | None = None) -> Candidate:
    """The fixed-structure tuning of the gains (K_0, K_i, L_0) of the feasible candidate ``c``
    (:func:`ambdesign.stabilise.tune.tune_gains`) on the score of :func:`score_lqgi` (with
    ``frd_cap_db``, the initial controller's FRD peak, on :func:`capped_score`, and the cap a
    constraint of the local problems): the returned candidate is ``c`` itself when no step
    improved its score, else the tuned design, with the record in ``tuning`` (and ``rule``
    "gain_tuning").  ``admissible`` (LQGi -> bool, optional) is a further condition every
    accepted step must meet (the lift-off LQGi's contact loop gain below 1,
    :func:`tune_to_gate`); a step that breaks it is rejected like one that does not improve.
    ``sv_cap_db`` (the MIMO rule of :func:`search`) caps the worst-direction FRD peak the same way:
    in :func:`capped_score` and in the local problems; ``stop_db`` stops the tuning at the first
    accepted step within it (:func:`ambdesign.stabilise.tune.tune_gains`)."""

    s_start = capped_score(c, frd_cap_db, sv_cap_db, ds)
    t0 = time.process_time()

    def score(L):  # on the grids refined at each loop's resonances, and never above the start's score
        r = score_lqgi(L, c.lg, ds, bw_min, refine=True)
        if not r.feasible:
            return False, r.score
        exact = score_lqgi(L, c.lg, ds, bw_min)
        if sv_cap_db is not None and exact.feasible:  # one controller, one FRD: the same worst-direction peak
            exact.frd_sv_db = r.frd_sv_db = frd_sv_db(r, ds)
        return (exact.feasible and capped_score(exact, frd_cap_db, sv_cap_db, ds) <= s_start + 1e-9  # (modal vs LU: 1e-11)
                and (admissible is None or bool(admissible(L))), capped_score(r, frd_cap_db, sv_cap_db, ds))

    tr = tune_gains(c.lqgi, ds, bw_min, score, steps, log, frd_cap_db=frd_cap_db, sv_cap_db=sv_cap_db,
                    stop_db=stop_db)
    tr.weight_search_score = s_start
    log(f"gain tuning: {tr.score_start:.2f} -> {tr.score:.2f} dB in {tr.steps} step(s) ({tr.accepted} accepted), "
        f"{tr.evals} score evaluations, {tr.sqp_evals} SLSQP evaluations, {time.process_time() - t0:.1f} s CPU")
    if not tr.accepted:
        c.tuning = tr
        return c
    out = score_lqgi(tr.lqgi, c.lg, ds, bw_min)
    out.rule, out.tuning = "gain_tuning", tr
    return out


def controller_radius(L: LQGi) -> float:
    """The LQGi controller's own spectral radius besides its integrators (which sit at z = 1 by
    construction, :attr:`ambdesign.stabilise.lqgi.LQGi.controller`): max |eig(A - B K_0 - L_0 C)|."""
    return float(np.abs(np.linalg.eigvals(L.A - L.B @ L.K0 - L.L0 @ L.C)).max())


def keeps_controller_stable(start: LQGi):
    """The gain tuning's condition on the controller itself (LQGi -> bool): a start whose own poles
    (:func:`controller_radius`) are inside the unit circle stays so; an unstable start gets no worse.

    Why: the hand-over runs the LQGi unapplied while the lift-off LQGi lifts the rotor (both on the
    same error, verify's ``liftoff_lqgi`` and deploy), so the LQGi's states then evolve in open loop,
    and an unstable controller pole grows from the sensor noise until the blend applies it.  The
    closed-loop score cannot see that.  On zoo-s0-003 (identify order auto) the tuned LQGi had a
    pole pair at |z| = 1.0077, 1425 Hz, where the weight search's design had none above 1: every
    lift-off controller then failed the truth's hand-over at its start (0.6 s), the command at 1e80 V."""
    r0 = controller_radius(start)
    return (lambda L: controller_radius(L) < 1.0) if r0 < 1.0 else (lambda L: controller_radius(L) <= r0)


#: trust-region steps of the lift-off LQGi's zone-A tuning (:func:`tune_to_gate`) when
#: stabilise.liftoff.search.gain_tuning_steps is unset: the LQGi's default (20)
ZONE_A_STEPS = 20


def design_db(c: Candidate) -> float:
    """The design score without the bandwidth penalty: the worst per-axis sensitivity peak (dB)
    over the FRD and every design model of the feasible ``c`` (what the stage compares with
    stabilise.sensitivity_gate_db, rig-visible)."""
    return float(max([c.frd["peak_axis_db"]] + [m["peak_axis_db"] for m in c.model]))


def tune_to_gate(c: Candidate, ds: DesignSet, bw_min: float, gate_db: float, steps: int, log=lambda s: None,
                 admissible=None) -> Candidate:
    """The lift-off LQGi's zone-A rule (issue 14, zoo-s0-003): where the design that is to lift
    has a design score (:func:`design_db`: the worst per-axis output-sensitivity peak, ISO 14839-3,
    over the sweep FRD and every design model -- the model, its per-mode drifted copies and the
    model identified at speed) above ``gate_db`` (stabilise.sensitivity_gate_db, zone A), its gains
    are tuned by :func:`tune` (the fixed-structure tuning of the LQGi's K_0, K_i, L_0 on the same
    design score, thesis ch. 2.1 structure kept), with ``admissible`` (e.g. the contact loop gain
    below 1) and :func:`keeps_controller_stable` conditions of every accepted step.

    The weight search alone leaves the lift-off LQGi untuned (stabilise.liftoff.search
    gain_tuning_steps defaults to 0: the lift saturates, which the small-signal score does not
    see); this rule tunes it only where the untuned design misses the gate on the rig's own data,
    i.e. where the stage would otherwise have to refuse it.  On zoo-s0-003 (identify order auto)
    the weight search's lift-off LQGi scores 10.69 dB (its drifted models; 9.64 dB on the model
    identified at 395 Hz, 9.46 dB on the sweep), with contact loop gain 2.05 (rule 2), and the
    contact-constrained search's design (12.71 dB, contact loop gain 0.999) is tuned to 9.10 dB
    with contact loop gain 0.818, so it lifts (rule 3; the truth check, labelled: 9.16 dB).

    A start that is the fit to the initial controller's loop (:func:`search`'s ``fit_above_db``
    rule) is tuned as :func:`search` tunes one: at its bandwidth goal, with the initial
    controller's FRD peak as the cap (``rule`` "initial_fit_tuning").

    Returns ``c`` itself (same object) when it is within the gate, ``steps`` is 0, it does not meet
    ``admissible`` itself, or no step improved it (then with the tuning's record in ``tuning``); else the tuned candidate with every
    figure (``rule`` "gain_tuning", record in ``tuning``, ``rounds`` and the start's records kept)."""
    if not c.feasible or c.lqgi is None or steps <= 0 or design_db(c) <= gate_db:
        return c
    if admissible is not None and not admissible(c.lqgi):
        log(f"design score {design_db(c):.2f} dB above the gate {gate_db:g} dB, but the start does not meet the "
            "tuning's condition: not tuned")
        return c
    log(f"design score {design_db(c):.2f} dB above the gate {gate_db:g} dB (ISO 14839-3 zone A on the sweep and the "
        f"design models): tuning its gains ({steps} steps)")
    fitted = c.rule in ("initial_fit", "initial_fit_tuning")
    bw = c.bandwidth_goal_hz if fitted and c.bandwidth_goal_hz is not None else bw_min
    own = keeps_controller_stable(c.lqgi)  # (its states run unapplied after the hand-over)
    cond = own if admissible is None else (lambda L: own(L) and admissible(L))
    out = tune(c, ds, bw, steps, log, frd_cap_db=c.initial_frd_db if fitted else None, admissible=cond)
    if out is c:
        return c
    full = score_lqgi(out.lqgi, c.lg, ds, bw, full=True)
    full.rule, full.tuning, full.rounds = "initial_fit_tuning" if fitted else "gain_tuning", out.tuning, c.rounds
    full.fit, full.relaxed = c.fit, c.relaxed
    full.initial_frd_db, full.initial_bandwidth_hz, full.bandwidth_goal_hz = (c.initial_frd_db, c.initial_bandwidth_hz,
                                                                              c.bandwidth_goal_hz)
    full.weight_search_frd_db, full.start_why = c.weight_search_frd_db, c.start_why
    return full


def _search_task(ds: DesignSet, spec: LQGiSearch, bw_min: float, legacy: bool, target_db: float | None = None,
                 initial=None, conflict: str = "relax_bandwidth", fit_above_db: float | None = None,
                 mimo: bool = False) -> tuple:
    """One goal's whole search in a worker process (set up by :func:`_worker_init`); its log
    lines are returned, not printed, so the stage's log stays in order."""
    lines: list[str] = []
    best, cands = search(ds, spec, bw_min, log=lines.append, legacy=legacy, target_db=target_db, initial=initial,
                         conflict=conflict, fit_above_db=fit_above_db, mimo=mimo)
    return best, cands, lines


def search_goals(ds: DesignSet, goals: dict, workers: int | None = None, log=lambda s: None,
                 legacy: bool = False) -> dict:
    """:func:`search` for every goal, as independent tasks on ``workers`` forked processes
    (:func:`ambdesign.runtime.run_independent`; :func:`default_workers` when None).  With one
    worker, or where forking is unsafe (see :func:`_can_fork`), the searches run one after the
    other in this process, logging as they go.  Each search is one task, so the designs are the
    same for any number of workers.

    Parameters
    ----------
    ds : DesignSet
    goals : dict
        name -> (LQGiSearch, bandwidth goal in Hz) or (LQGiSearch, bandwidth goal, design-score
        target in dB): with a target, :func:`search` runs further rounds while above it; a
        fourth element, the initial controller (A, B, C, D) or None, is :func:`search`'s
        ``initial``; a fifth, :func:`search`'s ``conflict`` (default "relax_bandwidth"); a sixth,
        its ``fit_above_db`` (default None); a seventh, its ``mimo`` (default False).
    workers : int, optional
    log : callable
        Receives each search's progress lines prefixed by its name (as they happen in this
        process, after the search from a worker).
    legacy : bool
        The evaluation before issue 19 (see :func:`evaluate`).

    Returns
    -------
    dict
        name -> (best Candidate, ranked random candidates), in the order of ``goals``.
    """
    # plain copies: a recipe view (contracts.RecordingRecipe) records the section as read here
    # and does not pickle
    goals = {name: (g[0].model_copy(), float(g[1]), None if len(g) < 3 or g[2] is None else float(g[2]),
                    None if len(g) < 4 or g[3] is None else tuple(np.asarray(M, float) for M in g[3]),
                    "relax_bandwidth" if len(g) < 5 else str(g[4]),
                    None if len(g) < 6 or g[5] is None else float(g[5]), len(g) >= 7 and bool(g[6]))
             for name, g in goals.items()}
    n = min(default_workers() if workers is None else workers, len(goals))
    if n <= 1 or not _can_fork():
        return {name: search(ds, spec, bw, log=lambda s, name=name: log(f"{name}: {s}"), legacy=legacy, target_db=t,
                             initial=k, conflict=cf, fit_above_db=fa, mimo=mi)
                for name, (spec, bw, t, k, cf, fa, mi) in goals.items()}
    log(f"searching {', '.join(goals)} on {n} worker processes")
    out = runtime.run_independent([(_search_task, (ds, spec, bw, legacy, t, k, cf, fa, mi))
                                   for spec, bw, t, k, cf, fa, mi in goals.values()], n)
    res = {}
    for name, (best, cands, lines) in zip(goals, out):
        for line in lines:
            log(f"{name}: {line}")
        res[name] = (best, cands)
    return res


# ------------------------------------------------ the lift-off LQGi under the contact constraint ---
#: dB of the constrained lift-off search's score per unit of contact loop gain above its limit (the
#: same exchange rate as the FRD cap, :data:`CAP_PENALTY`: large against the few dB a design score
#: spans, so the polish is steered back below the limit; the design returned is the best one evaluated
#: that is below it, so this weight only steers, never admits)
CONTACT_PENALTY = CAP_PENALTY


@dataclass
class ContactSearch:
    """The record of :func:`search_contact`: the best admissible design (None when no feasible
    candidate evaluated had kappa below the limit), its contact loop gain and where it peaks, and
    the search's counts."""

    best: Candidate | None
    kappa: float | None
    peak_hz: float | None
    kappa_max: float
    evals: int  # candidates evaluated (random draws and the polish's)
    admissible_random: int  # random candidates feasible and below the limit
    feasible_random: int
    cpu_s: float
    tuned: bool = False  # its design's gains tuned to the gate afterwards (:func:`contact_to_gate`)


def search_contact(ds: DesignSet, spec: LQGiSearch, bw_min: float, kappa_of, kappa_max: float = 1.0,
                   log=lambda s: None, drawn: list | None = None, workers: int | None = None) -> ContactSearch:
    """The lift-off LQGi's weight search with the touchdown contact loop gain as a constraint
    (issue 14, zoo-s0-005): kappa(K) < ``kappa_max``, the small-gain condition on the contact loop
    of :mod:`ambdesign.stabilise.touchdown` (its module docstring), beside the search's own
    feasibility (stability on every design model, Nyquist consistency on the FRD).

    The same draws as :func:`search`'s first round (``spec.seed``, ``spec.n_random`` candidates in
    the same box, the same design score of :func:`evaluate`), ranked by the penalised score

        J(lg) = score(lg) + CONTACT_PENALTY max(0, kappa(K(lg)) - kappa_max),

    and the best ``spec.n_polish`` feasible ones polished by Nelder-Mead on J (``spec.polish_evals``
    evaluations each, :func:`search`'s tolerances).  Returned is the best design score among every
    evaluated design that is feasible and has kappa < ``kappa_max`` (the admissible set), with its
    full figures; the penalty only steers the polish.

    Cost (issue 19): the draws are :func:`search`'s first round, so ``drawn`` (the ranked
    candidates :func:`search` returned for the same ``spec``, ``bw_min`` and design set) gives them
    already scored, and kappa is computed only for their feasible ones; the polishes are
    independent (each from its own start, on its own evaluations) and run as tasks on ``workers``
    forked processes (:func:`ambdesign.runtime.run_independent`).  The admissible best is then the
    first strict minimum over the random draws in draw order, then each polish's evaluations in
    the polishes' order: the design the serial search returns, bit for bit, for any number of
    workers.

    Parameters
    ----------
    ds : DesignSet
    spec : LQGiSearch
        The lift-off LQGi's search settings (``stabilise.liftoff.search``).
    bw_min : float
        Its bandwidth goal (Hz).
    kappa_of : callable
        control.StateSpace -> (kappa, peak frequency in Hz): the contact loop gain,
        :meth:`ambdesign.stabilise.touchdown.LiftoffChoice.kappa_of` (picklable, for the workers).
        One with a ``modal`` method (:class:`ambdesign.stabilise.touchdown.ContactGain`) gives the
        polishes' simplex steps that cheaper kappa (the same to rounding); with it, and the steps'
        LQGi gains from the doubling Riccati solver (:func:`evaluate`'s ``riccati``), the steps
        only steer the simplex: each polish's end point and the design returned are measured by
        ``kappa_of`` itself and the Schur solver.
    kappa_max : float
        The limit (1: the small-gain condition itself).
    log : callable
    drawn : list of Candidate, optional
        :func:`search`'s candidates for this ``spec`` and ``bw_min`` on ``ds``; its first round
        (``draw`` 0 .. n_random - 1) is taken instead of drawing and scoring again.  None draws.
    workers : int, optional
        Processes for the polishes (:func:`default_workers` when None; 1: in this process).

    Returns
    -------
    ContactSearch
        ``evals`` counts the random draws (scored here or by the search ``drawn`` came from) and
        every evaluation of the polishes; ``cpu_s`` this process's CPU and the workers'.
    """
    t0 = time.process_time()
    bounds = _bounds(spec)
    if drawn is not None:
        first = sorted((c for c in drawn if 0 <= c.draw < spec.n_random), key=lambda c: c.draw)
        if [c.draw for c in first] != list(range(spec.n_random)):
            raise ValueError(f"search_contact: drawn holds {len(first)} of the first round's {spec.n_random} "
                             "draws; pass the candidates of search() for the same spec, or None")
    else:
        rng = np.random.default_rng(spec.seed)
        first = [evaluate(rng.uniform(bounds[:, 0], bounds[:, 1]), ds, bw_min) for _ in range(spec.n_random)]
    # the random draws in draw order: (J, candidate, (kappa, peak Hz) or None)
    rows = []
    best = None  # the best admissible design evaluated (feasible, kappa < kappa_max): (candidate, kappa, peak Hz)
    for c in first:
        kap = kappa_of(c.lqgi.controller) if c.feasible else None
        rows.append((_penalised_score(c, kap, kappa_max), c, kap))
        if kap is not None and kap[0] < kappa_max and (best is None or c.score < best[0].score):
            best = (c, *kap)
    batch = sorted(rows, key=lambda r: r[0])
    feas = [r for r in batch if r[1].feasible]
    n_adm = sum(1 for r in feas if r[2][0] < kappa_max)
    log(f"contact-constrained search: {len(feas)} of {len(batch)} random candidates feasible, {n_adm} of them with "
        f"contact loop gain below {kappa_max:g}; best penalised score {batch[0][0]:.2f}"
        + (" (the weight search's draws)" if drawn is not None else ""))
    starts = [(j, c) for j, c, _ in feas[: spec.n_polish]] if spec.polish_evals > 0 else []
    tasks = [(_contact_polish, (ds, spec, bw_min, kappa_of, kappa_max, c.lg)) for _, c in starts]
    evals, cpu = spec.n_random, 0.0
    for (j, _), r in zip(starts, runtime.run_independent(tasks, workers)):
        evals, cpu = evals + r["evals"], cpu + r["cpu_s"]
        if r["best"] is not None and (best is None or r["best"][0].score < best[0].score):
            best = r["best"]
        log(f"polished {j:.2f} -> {r['j']:.2f} (score {r['score']:.2f}"
            + (f", contact loop gain {r['kappa']:.3f})" if r["kappa"] is not None else ")"))
    if best is None:
        return ContactSearch(None, None, None, kappa_max, evals, n_adm, len(feas), time.process_time() - t0 + cpu)
    out = evaluate(best[0].lg, ds, bw_min, full=True)  # the same score, every figure (the Schur solver's)
    kappa, f_pk = kappa_of(out.lqgi.controller)  # of that design (a polish's steps use the doubling solver)
    out.rounds = 1
    cpu_s = time.process_time() - t0 + cpu
    log(f"contact-constrained search: best admissible score {out.score:.2f} dB, contact loop gain {kappa:.3f} at "
        f"{f_pk:.0f} Hz ({evals} evaluations, {cpu_s:.1f} s CPU)")
    return ContactSearch(out, kappa, f_pk, kappa_max, evals, n_adm, len(feas), cpu_s)


def contact_to_gate(cs: ContactSearch, ds: DesignSet, bw_min: float, gate_db: float, steps: int, kappa_of,
                    log=lambda s: None) -> ContactSearch:
    """:func:`tune_to_gate` of the contact-constrained search's best design, with its contact loop
    gain below ``cs.kappa_max`` a condition of every accepted step (``kappa_of`` as for
    :func:`search_contact`): ``cs`` itself when it found no design, or its design is within
    ``gate_db``, or no step improved it; else the record with the tuned design, its contact loop
    gain and where it peaks (``tuned`` True)."""
    if cs.best is None:
        return cs
    out = tune_to_gate(cs.best, ds, bw_min, gate_db, steps, log, admissible=lambda L: kappa_of(L.controller)[0] < cs.kappa_max)
    if out is cs.best:
        return cs
    kappa, f_pk = kappa_of(out.lqgi.controller)
    return replace(cs, best=out, kappa=kappa, peak_hz=f_pk, tuned=True)


def _bounds(spec: LQGiSearch) -> np.ndarray:
    """The search box, (8, 2) log10 bounds in the order of :data:`PARAMS`."""
    return np.array([spec.log10_q_i, spec.log10_r_u, spec.log10_w_u, spec.log10_v_y, spec.log10_w_state,
                     spec.log10_rear_q_y, spec.log10_rear_r_u, spec.log10_q_dy], float)


def _penalised_score(c: Candidate, kap: tuple | None, kappa_max: float) -> float:
    """J of :func:`search_contact`: the design score, plus :data:`CONTACT_PENALTY` per unit of
    contact loop gain above ``kappa_max`` for a feasible candidate (its kappa ``kap``)."""
    return c.score if kap is None else c.score + CONTACT_PENALTY * max(0.0, kap[0] - kappa_max)


def _contact_polish(ds: DesignSet, spec: LQGiSearch, bw_min: float, kappa_of, kappa_max: float, lg0) -> dict:
    """One Nelder-Mead polish of :func:`search_contact` on J from ``lg0`` (a task: everything it
    needs is its arguments); returns its evaluations' count, their first strict admissible
    minimum ("best": (candidate, kappa, peak Hz) or None), J, the score and kappa at the polish's
    end, and its CPU time.  The simplex's steps use the doubling Riccati solver and
    ``kappa_of.modal`` where it has one, its end point the Schur solver and ``kappa_of``."""
    t0 = time.process_time()
    bounds = _bounds(spec)
    seen = {"evals": 0, "best": None}

    def penalised(lg, riccati="doubling", kof=getattr(kappa_of, "modal", kappa_of)):
        c = evaluate(np.clip(lg, bounds[:, 0], bounds[:, 1]), ds, bw_min, riccati=riccati)
        seen["evals"] += 1
        kap = kof(c.lqgi.controller) if c.feasible else None
        if kap is not None and kap[0] < kappa_max and (seen["best"] is None or c.score < seen["best"][0].score):
            seen["best"] = (c, *kap)
        return _penalised_score(c, kap, kappa_max), c, kap

    res = minimize(lambda x: penalised(x)[0], lg0, method="Nelder-Mead",
                   options=dict(maxfev=spec.polish_evals, xatol=0.01, fatol=0.005))
    jp, p, kap = penalised(res.x, "schur", kappa_of)
    return {"evals": seen["evals"], "best": seen["best"], "j": jp, "score": p.score,
            "kappa": None if kap is None else kap[0], "cpu_s": time.process_time() - t0}
