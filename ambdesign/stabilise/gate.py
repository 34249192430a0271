"""The stabilise stage's checks of a chosen LQGi (thesis ch. 2.1, eqs. 6.3/6.4): the closed loop
with the identified model and, as labelled truth checks, with the high-order plant at every
recipe speed; the worst case over them; and the data of the S/T and pole figures.

Sensitivity figures per loop are those of :func:`ambdesign.stabilise.robust.sensitivity_figures`
(per-axis and singular-value peaks of S, disk margins, bandwidth, input sensitivity), evaluated
on the design grid refined across the closed loop's lightly damped poles."""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np

from ..lti import freqresp
from .robust import resonance_grid, sensitivity_figures, sv_curve


@dataclass
class LoopCheck:
    """One closed loop u = K (r - y) with a plant: its name, spectral radius and, when stable,
    its sensitivity figures (dict; None for an unstable loop)."""

    case: str
    rho: float
    fig: dict | None


@dataclass
class WorstCase:
    """Worst figures of one controller over the checked loops (dB, Hz, deg); ``case`` names the
    loop of the largest per-axis sensitivity peak."""

    rho_model: float
    rho: float
    peak_db: float
    peak_hz: float
    case: str
    peak_sv_db: float
    disk_margin_db_min: float
    disk_phase_margin_deg_min: float
    bandwidth_hz_min: float
    input_peak_db_max: float
    input_peak_sv_db_max: float


def check_loops(K: ct.StateSpace, plants: dict, dt: float, f_hz: np.ndarray) -> list[LoopCheck]:
    """Spectral radius and sensitivity figures of ``K`` with each plant.

    Parameters
    ----------
    K : StateSpace
        The controller (input e = r - y in um, output u in V), sample time ``dt`` (s).
    plants : dict
        name -> (A, B, C, D), the 4x4 plants (the high-order truth at each speed).
    f_hz : (F,) array
        Base frequency grid (Hz), refined per loop across its lightly damped closed-loop poles.

    Returns
    -------
    list of LoopCheck, in the order of ``plants``.
    """
    out = []
    for key, P in plants.items():
        poles = ct.feedback(ct.ss(*P, dt), K).poles()  # once: the radius (numerics.closed_loop_radius) and the grid
        rho = float(np.max(np.abs(poles)))
        fig = None
        if rho < 1:
            fg = resonance_grid(f_hz, poles, dt)
            fig = sensitivity_figures(freqresp(P, fg, dt), freqresp(K, fg, dt), fg)
        out.append(LoopCheck(key, rho, fig))
    return out


def check_designs(controllers: dict, plants: dict, dt: float, f_hz: np.ndarray) -> dict:
    """:func:`check_loops` of each controller (name -> StateSpace) with every plant: name -> list
    of LoopCheck.  The designs are independent: one task each on the forked workers of
    :func:`ambdesign.runtime.run_independent` (each computes what it computes alone, bit for bit);
    in this process when there is no plant to check (measured data only)."""
    from .. import runtime

    tasks = [(check_loops, (K, plants, dt, f_hz)) for K in controllers.values()]
    out = runtime.run_independent(tasks) if plants else [fn(*a) for fn, a in tasks]
    return dict(zip(controllers, out))


def worst_case(rho_model: float, checks: list[LoopCheck]) -> WorstCase:
    """The worst case over stable loops ``checks`` (at least one): largest radius and peaks,
    smallest margins and bandwidth; the first loop of the largest per-axis peak names it."""
    top = checks[0]
    for c in checks[1:]:
        if c.fig["peak_axis_db"] > top.fig["peak_axis_db"]:
            top = c
    figs = [c.fig for c in checks]
    return WorstCase(
        rho_model=rho_model, rho=max([0.0] + [c.rho for c in checks]), peak_db=top.fig["peak_axis_db"],
        peak_hz=top.fig["peak_axis_hz"], case=top.case, peak_sv_db=max(f["peak_sv_db"] for f in figs),
        disk_margin_db_min=float(min(min(f["disk_gain_margin_db"]) for f in figs)),
        disk_phase_margin_deg_min=float(min(min(f["disk_phase_margin_deg"]) for f in figs)),
        bandwidth_hz_min=float(min(f["bandwidth_hz"] for f in figs)),
        input_peak_db_max=float(max(f["input_peak_axis_db"] for f in figs)),
        input_peak_sv_db_max=float(max(f["input_peak_sv_db"] for f in figs)))


def design_worst_case(rho_model: float, model_fig: dict, frd_fig: dict) -> WorstCase:
    """Without a truth plant (measured data only) the design-side figures are all there is: the
    model's, with the per-axis peak the larger of the model's and the measured FRD's."""
    f = model_fig
    return WorstCase(
        rho_model=rho_model, rho=rho_model, peak_db=max(f["peak_axis_db"], frd_fig["peak_axis_db"]),
        peak_hz=f["peak_axis_hz"], case="identified model and FRD (no truth plant)", peak_sv_db=f["peak_sv_db"],
        disk_margin_db_min=float(min(f["disk_gain_margin_db"])),
        disk_phase_margin_deg_min=float(min(f["disk_phase_margin_deg"])), bandwidth_hz_min=float(f["bandwidth_hz"]),
        input_peak_db_max=float(f["input_peak_axis_db"]), input_peak_sv_db_max=float(f["input_peak_sv_db"]))


def sensitivity_curves(plants: dict, K: ct.StateSpace, f_hz: np.ndarray, dt: float) -> list[tuple]:
    """(label, S, T) per plant (name -> (A, B, C, D)): output sensitivity S = (I + P K)^-1 and
    T = I - S, each (F, 4, 4) at ``f_hz`` (Hz)."""
    Kd = freqresp(K, f_hz, dt)
    out = []
    for lab, P in plants.items():
        S = np.linalg.inv(np.eye(4) + freqresp(P, f_hz, dt) @ Kd)
        out.append((lab, S, np.eye(4) - S))
    return out


def closed_loop_poles(plants: dict, K: ct.StateSpace, dt: float) -> dict:
    """Closed-loop poles (z-plane) of ``K`` with each plant (name -> (A, B, C, D))."""
    return {lab: ct.feedback(ct.ss(*P, dt), K).poles() for lab, P in plants.items()}


def frd_axis_peak(K, f_hz: np.ndarray, P_frd: np.ndarray, dt: float) -> dict:
    """Per-axis output-sensitivity figures of controller ``K`` on the measured FRD (rig-visible):
    :func:`ambdesign.stabilise.robust.sensitivity_figures` of S_o = (I + P K)^-1 at the sweep
    frequencies, the figure the search ranks designs by (ISO 14839-3 per-axis peak).

    Parameters
    ----------
    K : StateSpace or (A, B, C, D)
        Controller, e = r - y (um) to u (V), sample time ``dt`` (s).
    f_hz : (F,) array
        Sweep frequencies (Hz).
    P_frd : (F, 4, 4) complex array
        The measured FRD.

    Returns
    -------
    dict with ``peak_axis_db`` (dB) and ``peak_axis_hz`` (Hz) among the figures.
    """
    return sensitivity_figures(P_frd, freqresp(K, f_hz, dt), f_hz)


def frd_sv_curve(K, f_hz: np.ndarray, P_frd: np.ndarray, dt: float) -> np.ndarray:
    """20 log10 of the largest singular value of S_o = (I + P K)^-1 (dB, (F,)) of controller ``K``
    on the measured FRD ``P_frd`` (F, 4, 4) at the sweep frequencies ``f_hz`` (Hz): the curve the
    MIMO rule of :func:`ambdesign.stabilise.search.search` bounds."""
    return 20 * np.log10(sv_curve(P_frd, freqresp(K, f_hz, dt)))


def candidate_table(cands: list) -> np.ndarray:
    """(n, 10) table of the search's candidates: the 8 log10 weights, score (dB), feasible (0/1)."""
    return np.array([np.concatenate([c.lg, [c.score, float(c.feasible)]]) for c in cands])
