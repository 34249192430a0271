"""Choosing LQGi weights from what a rig gives: the identified model, the measured FRD and the
known drift of the bending modes with speed (see :mod:`ambdesign.stabilise.robust`).

A candidate is feasible when its closed loop is stable with the model and with the mode-shifted
models, and the loop on the measured FRD follows the model's (Nyquist consistency).  Its score is
the worst per-axis output-sensitivity peak over the FRD (at the sweep frequencies) and over the
three models (dense grid), plus a penalty per Hz of sensitivity bandwidth below the goal.  Random
search over the log-weights, then Nelder-Mead from the best few (scipy.optimize)."""

from __future__ import annotations

from dataclasses import dataclass, field

import control as ct
import numpy as np
from scipy.optimize import minimize

from ..lti import freqresp
from ..numerics import closed_loop_radius
from ..recipe import LQGiSearch
from .lqgi import LQGi, design_lqgi
from .robust import nyquist_consistency_deg, resonance_grid, sensitivity_figures, shift_modes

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

    def __post_init__(self):
        A, B, C, D = self.model
        self.models = [self.model] + ([shift_modes(A, B, C, D, self.dt, s) for s in (-self.shift, self.shift)] if self.shift else [])
        if not len(self.f_dense):
            # dense log grid, refined across every lightly damped mode of the design models
            f = np.geomspace(1.0, 0.499 / self.dt, 700)
            for m in self.models:
                f = resonance_grid(f, np.linalg.eigvals(m[0]), self.dt)
            self.f_dense = f
        self.P_dense = [freqresp(m, self.f_dense, self.dt) for m in self.models]
        self.P_model_at_frd = freqresp(self.model, self.f_frd, self.dt)
        self.ss = [ct.ss(*m, self.dt) for m in self.models]


@dataclass
class Candidate:
    lg: np.ndarray
    score: float
    feasible: bool
    why: str = ""
    lqgi: LQGi | None = None
    frd: dict | None = None
    model: list | None = None
    nyquist_deg: float = np.nan


def evaluate(lg, ds: DesignSet, bw_min: float) -> Candidate:
    try:
        L = design_lqgi(*ds.model[:3], ds.dt, **weights(lg))
    except (np.linalg.LinAlgError, ValueError) as exc:
        return Candidate(np.asarray(lg), INFEASIBLE + 20, False, f"Riccati: {exc}")
    K = L.controller
    for i, P in enumerate(ds.ss):
        rho = closed_loop_radius(P, K)
        if rho >= 1.0:
            return Candidate(np.asarray(lg), INFEASIBLE + 10 * rho, False, f"unstable on design model {i} (rho {rho:.4f})", L)
    Kf = freqresp(K, ds.f_frd, ds.dt)
    frd = sensitivity_figures(ds.P_frd, Kf, ds.f_frd)
    ny = nyquist_consistency_deg(ds.P_frd, ds.P_model_at_frd, Kf)
    Kd = freqresp(K, ds.f_dense, ds.dt)
    mods = [sensitivity_figures(P, Kd, ds.f_dense) for P in ds.P_dense]
    peak = max([frd["peak_axis_db"]] + [m["peak_axis_db"] for m in mods])
    bw = min(frd["bandwidth_hz"], mods[0]["bandwidth_hz"])
    score = peak + 2.0 * max(0.0, bw_min - bw)
    if ny > ds.nyquist_max_deg:
        return Candidate(np.asarray(lg), INFEASIBLE + ny / 90, False, f"FRD loop departs from the model by {ny:.0f} deg",
                         L, frd, mods, ny)
    return Candidate(np.asarray(lg), score, True, "", L, frd, mods, ny)


def search(ds: DesignSet, spec: LQGiSearch, bw_min: float, log=lambda s: None) -> tuple[Candidate, list[Candidate]]:
    """Random search, then Nelder-Mead polish of the best ``n_polish`` feasible candidates.
    Returns the best candidate and the ranked list of the random stage."""
    bounds = np.array([spec.log10_q_i, spec.log10_r_u, spec.log10_w_u, spec.log10_v_y, spec.log10_w_state,
                       spec.log10_rear_q_y, spec.log10_rear_r_u, spec.log10_q_dy], float)
    rng = np.random.default_rng(spec.seed)
    cands = [evaluate(rng.uniform(bounds[:, 0], bounds[:, 1]), ds, bw_min) for _ in range(spec.n_random)]
    cands.sort(key=lambda c: c.score)
    feas = [c for c in cands if c.feasible]
    log(f"{len(feas)} of {len(cands)} random candidates feasible; best score {cands[0].score:.2f}")
    best = cands[0]
    for c in feas[: spec.n_polish]:
        if spec.polish_evals == 0:
            break
        res = minimize(lambda x: evaluate(np.clip(x, bounds[:, 0], bounds[:, 1]), ds, bw_min).score, c.lg,
                       method="Nelder-Mead", options=dict(maxfev=spec.polish_evals, xatol=0.01, fatol=0.005))
        p = evaluate(np.clip(res.x, bounds[:, 0], bounds[:, 1]), ds, bw_min)
        log(f"polished {c.score:.2f} -> {p.score:.2f}")
        if p.score < best.score:
            best = p
    return best, cands
