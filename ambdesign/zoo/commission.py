"""Commissioning: the first controller that levitates a spindle, from its FE model alone.

The plant is the linear high-order plant the plant stage builds at every recipe speed
(:meth:`ambdesign.bench.spindle.Spindle.discrete`: the FE rotor with the AMB, amplifier, sensor,
hold and computation-delay models) -- that is the FE model, nothing a rig would not know from it.
The controller is the recipe's decentralised per-axis chain (``experiment.controller: {kind:
chain}``): one chain for the front sensor axes x1, y1, one for the rear x2, y2, each a ``pid``
followed by optional ``lead_lag``, ``notch`` and ``lowpass2`` stages, then the 45 deg
sensor-to-actuator rotation.  Each stage is discretised exactly as
:func:`ambdesign.bench.initial.axis_chain` does it (Tustin, pre-warped at the stage's own
frequency).

**Margin.** The figure maximised is the worst per-axis output-sensitivity peak
max_speeds max_f max_i |S_o,ii(e^{j w dt})| (dB; the ISO 14839-3 figure the stabilise stage gates
on), subject to a closed-loop spectral radius below 1 at every speed.  The loop-at-a-time disk
margins (from the input sensitivity) at the design are reported beside it.

**Search.**

1. Physics of each bearing: negative stiffness k_s and force-current gain k_i (the AMB model), the
   amplifier's A/V, the sensor's um/m; the highest open-loop unstable pole f_u; the first
   flexible mode f_1 at standstill.  The PID is parametrised by the static stiffness ratio
   kappa = k_p k_amp k_i 10^6 / k_s (> 1 levitates), the PD zero f_z = k_p / (2 pi k_d) and the
   derivative low-pass f_d; the integrator corner is fixed at f_u / 10 (k_i = 2 pi f_u / 10 k_p).
   Rule start: kappa = 2, f_z = f_u, f_d = 6 f_u put the crossover near 2 f_u with about 45 deg
   of lead there.
2. Structures, each with rule starts: ``pid``; ``pid + lowpass2`` (a low-pass near 0.6 f_1 that
   phase-stabilises or attenuates the bending mode); ``pid + notch`` (gain stabilisation: a notch
   at f_1 wide enough for the whirl split, plus a low-pass well above); ``pid + lead_lag +
   lowpass2`` (phase stabilisation of a collocated mode: the lead restores the phase the delays
   take at f_1, the low-pass rolls off above); ``pid + notch + notch + lowpass2`` (gain
   stabilisation of the first two flexible modes f_1, f_2 of the FE model at standstill: a notch
   at each, the low-pass at 2 f_2; for a rotor whose second bending mode is within the loop's
   reach, as zoo-s0-003's at 1370 Hz, 2.15 f_1, with unstable poles up to 216 Hz).  Every start
   is a small grid around the rule values (kappa, f_z, and the filter frequency).
3. Every start is scored; the best start of each structure is polished by Nelder-Mead (scipy) on
   the log-parameters (front and rear separately), then the two best results are restarted
   twice from a fresh simplex (the two-notch structure is searched on its own in the same way and
   replaces the four's best only when strictly better), minimising the worst per-axis sensitivity
   peak over speeds, with an unstable speed scored as 100 dB + 1000 (rho - 1).  Frequencies are
   a log grid plus the half-power points of every lightly damped open-loop pole at each speed and
   of every lightly damped closed-loop pole of the candidate (the plant evaluated there from its
   eigendecomposition).
4. The winner is rebuilt through the recipe's own chain code (:func:`chain_controller`), checked
   with ``control.feedback(P, K).poles()`` at every speed as the plant stage does, and its
   sensitivity re-evaluated on a grid refined at its own closed-loop resonances.  Where nothing
   stabilises every speed, :class:`GateError` names the best spectral radius found.

**Cost (issue 19).** The search is about 3336-4536 evaluations (36 starts, 11-15 polishes of 300; 2432 of them
the four structures'), nearly all of them stable candidates (2385 of the four's 2432 on zoo-s0-000).  Each stage's Tustin polynomials are built
once per candidate and the chain's response on the plant set's grid once for all speeds
(:func:`evaluate`; the former :func:`evaluate_legacy` gives the same bits).  What remains is the
closed loop's eigenvalues at each speed (a dense real ~100 x 100 matrix: about 3 ms each, 45 % of
an evaluation), which both decide stability and place the refined grid at the closed loop's
lightly damped poles, and the per-axis sensitivity on ~700 grid points per speed.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import control as ct
import numpy as np
import scipy.linalg as sla
import scipy.optimize as so
import yaml

from ..errors import GateError, RecipeError
from ..lti import freqresp
from ..stabilise.robust import resonance_grid, sensitivity_figures

DEG = 45.0
FMIN = 0.05  # lowest filter frequency, as a fraction of nothing: Hz floor below


# ------------------------------------------------------------------ stages as polynomials ----
def _tustin(num_s, den_s, c):
    """Tustin s = c (z - 1)/(z + 1) of num(s)/den(s) (highest power first); (num_z, den_z)."""
    n = max(len(num_s), len(den_s)) - 1
    num_s = np.concatenate([np.zeros(n + 1 - len(num_s)), num_s])
    den_s = np.concatenate([np.zeros(n + 1 - len(den_s)), den_s])
    zm, zp = np.array([1.0, -1.0]), np.array([1.0, 1.0])
    out = []
    for poly in (num_s, den_s):
        acc = np.zeros(n + 1)
        for k in range(n + 1):  # coefficient of s^k is poly[n - k]
            term = np.array([poly[n - k] * c**k])
            for _ in range(k):
                term = np.convolve(term, zm)
            for _ in range(n - k):
                term = np.convolve(term, zp)
            acc = acc + term
        out.append(acc)
    num, den = out
    return num / den[0], den / den[0]


def stage_tf(st: dict, dt: float):
    """Discrete (num, den) of one chain stage (dict as in the recipe), as axis_chain builds it."""
    t = st["type"]
    c = 2.0 / dt
    if t == "pid":
        wd = 2 * np.pi * st["derivative_lowpass_hz"]
        kp, ki, kd = st["kp_v_per_um"], st["ki_v_per_um_s"], st["kd_v_s_per_um"]
        # kp + kd s/(1 + s/wd) + ki/s = [kp s (1 + s/wd) + kd s^2 + ki (1 + s/wd)] / [s (1 + s/wd)]
        num = np.array([kp / wd + kd, kp + ki / wd, ki])
        den = np.array([1 / wd, 1.0, 0.0])
        return _tustin(num, den, c)
    if t == "lead_lag":
        wz, wp = 2 * np.pi * st["f_zero_hz"], 2 * np.pi * st["f_pole_hz"]
        return _tustin(st.get("gain", 1.0) * np.array([1 / wz, 1.0]), np.array([1 / wp, 1.0]), c)
    if t == "gain":
        return np.array([st["k"]]), np.array([1.0])
    w = 2 * np.pi * st["f_hz"]
    c = w / np.tan(w * dt / 2)
    if t == "lowpass2":
        return _tustin(np.array([w**2]), np.array([1.0, 2 * st.get("zeta", 0.7) * w, w**2]), c)
    if t == "notch":
        return _tustin(np.array([1.0, 2 * st["zeta_zero"] * w, w**2]), np.array([1.0, 2 * st["zeta_pole"] * w, w**2]), c)
    raise ValueError(t)


def chain_ss(stages: list[dict], dt: float):
    """(A, B, C, D) of the series chain (SISO): :func:`_series_ss` of the stages' Tustin polynomials."""
    return _series_ss([stage_tf(st, dt) for st in stages])


def chain_frd(stages: list[dict], f_hz: np.ndarray, dt: float) -> np.ndarray:
    z = np.exp(2j * np.pi * f_hz * dt)
    out = np.ones_like(z)
    for st in stages:
        num, den = stage_tf(st, dt)
        out = out * np.polyval(num, z) / np.polyval(den, z)
    return out


def _rot(deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    R = np.array([[c, s], [-s, c]])
    return sla.block_diag(R, R)


def decentralised_ss(front, rear, dt: float, deg: float = DEG):
    ax = [chain_ss(front, dt)] * 2 + [chain_ss(rear, dt)] * 2
    A = sla.block_diag(*[a[0] for a in ax])
    B = sla.block_diag(*[a[1] for a in ax])
    C = sla.block_diag(*[a[2] for a in ax])
    D = sla.block_diag(*[a[3] for a in ax])
    T = _rot(deg)
    return A, B, T @ C, T @ D


# ------------------------------------------------------------------ the plant ---------------
@dataclass
class PlantSet:
    speeds: list[float]
    systems: list[tuple]  # (A, B, C, D), inputs u only
    dt: float
    f_hz: np.ndarray
    frd: list[np.ndarray]  # (F, 4, 4) per speed
    modal: list[tuple]  # (eigenvalues, C V, V^-1 B) per speed: P at any frequency, cheaply
    ks: np.ndarray  # (2,) front, rear negative stiffness N/m
    ki: np.ndarray  # (2,) N/A
    amp_k: float
    f_unstable_hz: float
    f_unstable_low_hz: float
    f_bending_hz: float
    info: dict = field(default_factory=dict)
    f_bending2_hz: float = 0.0  # the second flexible mode at standstill (0: none below Nyquist)


def plant_set(recipe, n_grid: int = 360) -> PlantSet:
    """The linear plant at every recipe speed, as the plant stage builds it, and its FRD."""
    from ..bench.spindle import build_spindle
    from ..bench.summary import pole_summary

    spec = recipe.plant
    if spec.source not in ("fe", "bench"):
        raise RecipeError(f"commission: plant.source = {spec.source}: commissioning needs a model of the rotor "
                          "(plant.source fe or bench)")
    dt = recipe.dt_s
    sp = build_spindle(spec)
    speeds = sorted(set(spec.speeds_hz))
    systems = []
    for v in speeds:
        A, B, C, D = sp.discrete(v, dt)
        systems.append((A, B[:, :4], C, D[:, :4]))
    s0 = pole_summary(sp.continuous(speeds[0])[0], dt, continuous=True)
    uns = s0["unstable_poles_hz"] or [50.0]
    flex = s0["flexible_modes_hz"] or [0.4 / dt]
    f = np.geomspace(2.0, 0.4999 / dt, n_grid)
    grids = [f]
    for A, *_ in systems:
        grids.append(resonance_grid(np.array([]), np.linalg.eigvals(A), dt))
    f = np.unique(np.concatenate(grids))
    frd = [freqresp(S, f, dt) for S in systems]
    modal = []
    for A, B, C, D in systems:
        lam, V = np.linalg.eig(A)
        modal.append((lam, C @ V, np.linalg.solve(V, B)))
    return PlantSet(modal=modal, speeds=speeds, systems=systems, dt=dt, f_hz=f, frd=frd, ks=sp.ks[[0, 2]], ki=sp.ki[[0, 2]],
                    amp_k=sp.amp_k, f_unstable_hz=max(uns), f_unstable_low_hz=min(uns), f_bending_hz=flex[0],
                    f_bending2_hz=second_mode_hz(flex), info={"unstable_poles_hz": uns, "flexible_modes_hz": flex[:4]})


def second_mode_hz(flex: list[float]) -> float:
    """The second distinct flexible mode of a list (modes come in pairs, one per plane, and split
    with spin): the first one above 1.2 times the first; 0 where there is none."""
    up = [f for f in flex if f > 1.2 * flex[0]]
    return float(up[0]) if up else 0.0


# ------------------------------------------------------------------ parametrisation ---------
STRUCTURES = {
    "pid": [],
    "pid+lowpass2": ["lowpass2"],
    "pid+notch": ["notch", "lowpass2"],
    "pid+lead_lag+lowpass2": ["lead_lag", "lowpass2"],
}
# searched beside STRUCTURES, with its own polish and restarts (so that it can only add a better
# design, never displace one of the four from the restarts): a notch on each of the first two
# flexible modes of the FE model, the low-pass above the second (see :func:`starts`)
TWO_NOTCH = "pid+notch+notch+lowpass2"
ALL_STRUCTURES = {**STRUCTURES, TWO_NOTCH: ["notch", "notch", "lowpass2"]}
NPAR = {"lowpass2": 2, "notch": 3, "lead_lag": 2}


def _clipf(f, dt):
    return float(np.clip(f, 5.0, 0.45 / dt))


def decode(x: np.ndarray, structure: str, ps: PlantSet) -> tuple[list[dict], list[dict]]:
    """Log-parameters -> (front, rear) stage lists."""
    dt = ps.dt
    extra = ALL_STRUCTURES[structure]
    per = 3 + sum(NPAR[e] for e in extra)
    sides = []
    for s in range(2):
        v = x[s * per:(s + 1) * per]
        kappa, fz, fd = np.exp(v[:3])
        kappa = float(np.clip(kappa, 1.02, 50.0))
        kp = kappa * ps.ks[s] / (ps.amp_k * ps.ki[s] * 1e6)
        fz, fd = _clipf(fz, dt), _clipf(fd, dt)
        st = [{"type": "pid", "kp_v_per_um": float(kp), "ki_v_per_um_s": float(kp * 2 * np.pi * ps.f_unstable_low_hz / 10),
               "kd_v_s_per_um": float(kp / (2 * np.pi * fz)), "derivative_lowpass_hz": fd}]
        i = 3
        for e in extra:
            w = np.exp(v[i:i + NPAR[e]])
            i += NPAR[e]
            if e == "lowpass2":
                st.append({"type": "lowpass2", "f_hz": _clipf(w[0], dt), "zeta": float(np.clip(w[1], 0.2, 2.0))})
            elif e == "notch":
                zp = float(np.clip(w[1], 0.02, 1.0))
                st.append({"type": "notch", "f_hz": _clipf(w[0], dt), "zeta_zero": float(zp * np.clip(w[2], 0.005, 1.0)),
                           "zeta_pole": zp})
            else:
                fzl = _clipf(w[0], dt)
                st.append({"type": "lead_lag", "f_zero_hz": fzl, "f_pole_hz": _clipf(fzl * np.clip(w[1], 0.2, 30.0), dt),
                           "gain": 1.0})
        sides.append(st)
    return sides[0], sides[1]


def starts(structure: str, ps: PlantSet) -> list[np.ndarray]:
    """Rule starts (step 1 and 2 of the search) around the physics."""
    fu, f1 = ps.f_unstable_hz, ps.f_bending_hz
    out = []
    for kappa in (1.6, 2.5):
        for fz_ratio in (0.7, 1.2):
            base = [np.log(kappa), np.log(fz_ratio * fu), np.log(6 * fu)]
            if structure == TWO_NOTCH:
                # gain stabilisation of both of the first two flexible modes: a notch at each
                # (as wide as the single-notch start), the low-pass at twice the second
                f2 = ps.f_bending2_hz if ps.f_bending2_hz > 0 else 2.0 * f1
                side = base + [np.log(f1), np.log(0.25), np.log(0.1), np.log(f2), np.log(0.25), np.log(0.1),
                               np.log(min(2.0 * f2, 0.4 / ps.dt)), np.log(0.7)]
                out.append(np.array(side + side))
                continue
            fill = {"lowpass2": [[np.log(0.6 * f1), np.log(0.5)], [np.log(0.35 * f1), np.log(0.7)]],
                    "notch": [[np.log(f1), np.log(0.25), np.log(0.1)]],
                    "lead_lag": [[np.log(0.5 * f1), np.log(3.0)], [np.log(2.0 * fu), np.log(3.0)]]}
            extra = STRUCTURES[structure]
            combos = [[]]
            for e in extra:
                opts = fill[e] if e != "lowpass2" or "notch" not in extra else [[np.log(min(2.0 * f1, 0.4 / ps.dt)), np.log(0.7)]]
                combos = [c + o for c in combos for o in opts]
            for c in combos:
                side = base + c
                out.append(np.array(side + side))
    return out


@dataclass
class Score:
    value: float
    rho: float
    peak_db: float
    rho_speed: float


def _peak(Pf, f, front, rear, dt) -> float:
    """Worst per-axis output-sensitivity peak (dB) of the decentralised chain on an FRD."""
    kf, kr = chain_frd(front, f, dt), chain_frd(rear, f, dt)
    Kd = np.zeros((len(f), 4, 4), complex)
    for i, k in enumerate((kf, kf, kr, kr)):
        Kd[:, i, i] = k
    So = np.linalg.inv(np.eye(4) + Pf @ (_rot(DEG)[None] @ Kd))
    return float(20 * np.log10(np.abs(np.diagonal(So, axis1=1, axis2=2)).max()))


def _series_ss(tfs):
    """(A, B, C, D) of the series chain of discrete stages given as (num, den), each stage after
    the chain so far (the realisation :func:`chain_ss` and the scoring share)."""
    import scipy.signal as sig

    A = np.zeros((0, 0)); B = np.zeros((0, 1)); C = np.zeros((1, 0)); D = np.eye(1)
    for num, den in tfs:
        if len(den) == 1:
            a, b, cc, d = np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[num[0] / den[0]]])
        else:
            a, b, cc, d = sig.tf2ss(num, den)
        n1, n2 = A.shape[0], a.shape[0]
        A = np.block([[A, np.zeros((n1, n2))], [b @ C, a]])
        B = np.vstack([B, b @ D])
        C = np.hstack([d @ C, cc])
        D = d @ D
    return A, B, C, D


def _series_frd(tfs, f_hz: np.ndarray, dt: float) -> np.ndarray:
    """:func:`chain_frd` from the stages' (num, den) (the same arithmetic)."""
    z = np.exp(2j * np.pi * f_hz * dt)
    out = np.ones_like(z)
    for num, den in tfs:
        out = out * np.polyval(num, z) / np.polyval(den, z)
    return out


_ROT = _rot(DEG)


def _loop_gain(kf: np.ndarray, kr: np.ndarray) -> np.ndarray:
    """T diag(k_f, k_f, k_r, k_r) (F, 4, 4): the decentralised chain with the sensor-to-actuator
    rotation, as :func:`_peak` forms it (the same matmul, so the same bits)."""
    Kd = np.zeros((len(kf), 4, 4), complex)
    for i, k in enumerate((kf, kf, kr, kr)):
        Kd[:, i, i] = k
    return _ROT[None] @ Kd


def _axis_peak_db(Pf: np.ndarray, TK: np.ndarray) -> float:
    So = np.linalg.inv(np.eye(4) + Pf @ TK)
    return float(20 * np.log10(np.abs(np.diagonal(So, axis1=1, axis2=2)).max()))


def _closed_loop_eigs(ps: PlantSet, Ak, Bk, Ck, Dk):
    """(eigenvalues per speed, worst spectral radius, the speed where it is) of the closed loop
    [[A - B D_k C, B C_k], [-B_k C, A_k]] of each plant of ``ps`` with the controller (A_k .. D_k)."""
    rho_all, eig_all = [], []
    for (A, B, C, D) in ps.systems:
        Acl = np.block([[A - B @ Dk @ C, B @ Ck], [-Bk @ C, Ak]])
        ev = np.linalg.eigvals(Acl)
        eig_all.append(ev)
        rho_all.append(float(np.max(np.abs(ev))))
    return eig_all, max(rho_all), ps.speeds[int(np.argmax(rho_all))]


def _resonance_points(zc: np.ndarray, modal, dt: float):
    """The frequencies f (1 + k zeta / 2), k = -2..2, of the closed loop's lightly damped poles
    ``zc`` (zeta < 0.1; their sensitivity peaks fall between grid points) and the plant's response
    there from its eigendecomposition ``modal`` = (lambda, C V, V^-1 B): (fx (F,), P (F, 4, 4)), or
    (None, None) when there is no such pole."""
    zc = zc[np.abs(zc) > 1e-9]
    sc = np.log(zc.astype(complex)) / dt
    fc = np.abs(sc) / (2 * np.pi)
    zeta = -sc.real / np.maximum(np.abs(sc), 1e-300)
    sel = (sc.imag > 0) & (zeta < 0.1) & (fc < 0.5 / dt) & (fc > 1.0)
    if not np.any(sel):
        return None, None
    fx = np.unique((fc[sel][:, None] * (1 + np.outer(zeta[sel], [-1.0, -0.5, 0.0, 0.5, 1.0]))).ravel())
    fx = fx[(fx > 0) & (fx < 0.5 / dt)]
    lam, CV, VB = modal
    zz = np.exp(2j * np.pi * fx * dt)
    return fx, np.einsum("on,fn,ni->foi", CV, 1.0 / (zz[:, None] - lam[None, :]), VB)


def evaluate(front, rear, ps: PlantSet) -> Score:
    """Score of the decentralised chain (``front``, ``rear``) on the plant set: the worst per-axis
    output-sensitivity peak max_speeds max_f max_i |S_o,ii| (dB) on the plant set's grid and across
    the closed loop's own lightly damped poles (zeta < 0.1, f (1 + k zeta), k = -1..1), or
    100 dB + 1000 (rho - 1) where the closed loop (the recipe's ZOH plant with the chain,
    state matrix [[A - B D_k C, B C_k], [-B_k C, A_k]]) has a spectral radius rho >= 1 at a speed.

    The same figures, bit for bit, as :func:`evaluate_legacy` (tested): each stage's Tustin
    polynomials are built once per candidate (not once for the state space and again for each
    speed's frequency response), the chain's response on the plant set's grid once for all speeds.
    """
    dt = ps.dt
    tf_f = [stage_tf(st, dt) for st in front]
    tf_r = [stage_tf(st, dt) for st in rear]
    sf, sr = _series_ss(tf_f), _series_ss(tf_r)
    ax = [sf, sf, sr, sr]
    Ak = sla.block_diag(*[a[0] for a in ax])
    Bk = sla.block_diag(*[a[1] for a in ax])
    Ck = _ROT @ sla.block_diag(*[a[2] for a in ax])
    Dk = _ROT @ sla.block_diag(*[a[3] for a in ax])
    eig_all, rho, rs = _closed_loop_eigs(ps, Ak, Bk, Ck, Dk)
    if not np.isfinite(rho) or rho >= 1.0:
        return Score(100.0 + 1000.0 * (rho - 1.0) if np.isfinite(rho) else 1e6, rho, np.inf, rs)
    TK = _loop_gain(_series_frd(tf_f, ps.f_hz, dt), _series_frd(tf_r, ps.f_hz, dt))
    peak = -np.inf
    for k, Pf in enumerate(ps.frd):
        peak = max(peak, _axis_peak_db(Pf, TK))
        fx, Px = _resonance_points(eig_all[k], ps.modal[k], dt)
        if fx is not None:
            peak = max(peak, _axis_peak_db(Px, _loop_gain(_series_frd(tf_f, fx, dt), _series_frd(tf_r, fx, dt))))
    return Score(peak, rho, peak, rs)


def evaluate_legacy(front, rear, ps: PlantSet) -> Score:
    """:func:`evaluate` as it was before issue 19 (every stage's Tustin polynomials rebuilt for the
    state space and again for each speed's frequency response), kept for the same-process
    comparison and the bit-for-bit test (``tests/test_commission.py``)."""
    dt = ps.dt
    Ak, Bk, Ck, Dk = decentralised_ss(front, rear, dt)
    eig_all, rho, rs = _closed_loop_eigs(ps, Ak, Bk, Ck, Dk)
    if not np.isfinite(rho) or rho >= 1.0:
        return Score(100.0 + 1000.0 * (rho - 1.0) if np.isfinite(rho) else 1e6, rho, np.inf, rs)
    peak = -np.inf
    for k, Pf in enumerate(ps.frd):
        peak = max(peak, _peak(Pf, ps.f_hz, front, rear, dt))
        # the closed loop's own lightly damped poles: their peaks fall between grid points
        fx, Px = _resonance_points(eig_all[k], ps.modal[k], dt)
        if fx is not None:
            peak = max(peak, _peak(Px, fx, front, rear, dt))
    return Score(peak, rho, peak, rs)


@dataclass
class Design:
    structure: str
    front: list[dict]
    rear: list[dict]
    score: Score
    evaluations: int
    tried: list[dict]


def _polish(name, x0, ps, evals):
    def f(x):
        return evaluate(*decode(x, name, ps), ps).value

    res = so.minimize(f, x0, method="Nelder-Mead",
                      options={"maxfev": evals, "xatol": 1e-3, "fatol": 1e-3, "adaptive": True,
                               "initial_simplex": x0 + np.vstack([np.zeros_like(x0), 0.25 * np.eye(len(x0))])})
    return res.x, evaluate(*decode(res.x, name, ps), ps), res.nfev


def _search(names, ps: PlantSet, polish_evals: int, restarts: int, log, more_while_db: float = 0.0,
            more_max: int = 0):
    """Rule starts of the structures ``names``, Nelder-Mead on the best start of each, then
    ``restarts`` rounds of a fresh simplex on the two best, then up to ``more_max`` further rounds
    while the last round improved the best score by at least ``more_while_db``; (sorted polished,
    evaluations, tried)."""
    n_eval = 0
    tried = []
    cands = []
    for name in names:
        for x0 in starts(name, ps):
            s = evaluate(*decode(x0, name, ps), ps)
            n_eval += 1
            cands.append((s.value, name, x0, s))
    # the best start of each structure, best structures first
    by = {}
    for c in sorted(cands, key=lambda c: c[0]):
        by.setdefault(c[1], c)
    order = sorted(by.values(), key=lambda c: c[0])
    polished = []
    for v0, name, x0, s0 in order:
        x, s, nf = _polish(name, x0, ps, polish_evals)
        n_eval += nf
        polished.append((s.value, name, x, s))
        tried.append({"structure": name, "start_score": float(v0), "score": float(s.value), "spectral_radius": s.rho,
                      "sensitivity_peak_db": s.peak_db, "round": 1})
        log(f"  {name}: start {v0:.2f} -> {s.value:.2f} (rho {s.rho:.5f}, {nf} evaluations)")
    # restarts (a fresh simplex escapes Nelder-Mead's collapse) on the two best structures
    polished.sort(key=lambda c: c[0])
    k, gain = 0, np.inf
    while k < restarts or (k < restarts + more_max and gain >= more_while_db):
        k += 1
        before = polished[0][0]
        again = []
        for v0, name, x0, s0 in polished[:2]:
            x, s, nf = _polish(name, x0, ps, polish_evals)
            n_eval += nf
            again.append((s.value, name, x, s) if s.value < v0 else (v0, name, x0, s0))
            tried.append({"structure": name, "start_score": float(v0), "score": float(s.value), "spectral_radius": s.rho,
                          "sensitivity_peak_db": s.peak_db, "round": 2})
            log(f"  {name} (restart): {v0:.2f} -> {s.value:.2f} (rho {s.rho:.5f})")
        polished = sorted(again + polished[2:], key=lambda c: c[0])
        gain = before - polished[0][0]
    return polished, n_eval, tried


def design(ps: PlantSet, polish_evals: int = 300, restarts: int = 2, log=lambda m: None) -> Design:
    """Steps 2-3 of the search: rule starts per structure, Nelder-Mead on the best of each.

    The four structures of :data:`STRUCTURES` are searched together (the two best restarted);
    the two-notch structure (:data:`TWO_NOTCH`, a notch on each of the FE model's first two
    flexible modes) is searched on its own with the same polish and restarts (and up to four more
    while a restart gains at least 0.5 dB: its 16 log-parameters converge more slowly), so that it can only
    replace the four's best by a strictly better score (zoo-s0-003: the four leave the rigid-body
    pair near 80 Hz, the first bending whirls near 625-640 Hz and the second's backward whirl near
    1280 Hz unstable together, best spectral radius 1.00385; one notch cannot gain-stabilise both
    bending modes, and a low-pass below the second takes the phase the rigid-body crossover needs).
    """
    polished, n_eval, tried = _search(list(STRUCTURES), ps, polish_evals, restarts, log)
    # 16 log-parameters converge more slowly: restart on while a round gains 0.5 dB (at most 4 more)
    two, n2, t2 = _search([TWO_NOTCH], ps, polish_evals, restarts, log, more_while_db=0.5, more_max=4)
    if two[0][0] < polished[0][0]:
        polished = two + polished
    n_eval, tried = n_eval + n2, tried + t2
    v, name, x, s = polished[0]
    fr, rr = decode(x, name, ps)
    best = Design(name, fr, rr, s, 0, [])
    best.evaluations, best.tried = n_eval, tried
    return best


# ------------------------------------------------------------------ check and command ------
def check(recipe, front: list[dict], rear: list[dict]) -> dict:
    """Step 4: the chain rebuilt by the recipe's own code, closed-loop poles by control.feedback
    at every speed (as the plant stage's gate), sensitivity refined at the closed-loop resonances."""
    from ..bench.initial import chain_controller
    from ..bench.spindle import build_spindle
    from ..recipe import ChainController

    dt = recipe.dt_s
    spec = ChainController.model_validate({"kind": "chain", "front": front, "rear": rear, "sensor_to_actuator_deg": DEG})
    K = chain_controller(spec, dt)
    sp = build_spindle(recipe.plant)
    out = {"speeds_hz": [], "spectral_radius": [], "sensitivity_peak_db": [], "sensitivity_peak_hz": [],
           "disk_gain_margin_db": [], "disk_phase_margin_deg": []}
    base = np.geomspace(2.0, 0.4999 / dt, 500)
    for v in sorted(set(recipe.plant.speeds_hz)):
        A, B, C, D = sp.discrete(v, dt)
        P = ct.ss(A, B[:, :4], C, D[:, :4], dt)
        poles = ct.feedback(P, K).poles()
        f = resonance_grid(resonance_grid(base, poles, dt), np.linalg.eigvals(A), dt)
        fig = sensitivity_figures(freqresp(P, f, dt), freqresp(K, f, dt), f)
        out["speeds_hz"].append(v)
        out["spectral_radius"].append(float(np.max(np.abs(poles))))
        out["sensitivity_peak_db"].append(fig["peak_axis_db"])
        out["sensitivity_peak_hz"].append(fig["peak_axis_hz"])
        out["disk_gain_margin_db"].append(float(min(fig["disk_gain_margin_db"])))
        out["disk_phase_margin_deg"].append(float(min(fig["disk_phase_margin_deg"])))
    out["worst_spectral_radius"] = max(out["spectral_radius"])
    out["worst_sensitivity_peak_db"] = max(out["sensitivity_peak_db"])
    out["worst_disk_gain_margin_db"] = min(out["disk_gain_margin_db"])
    out["worst_disk_phase_margin_deg"] = min(out["disk_phase_margin_deg"])
    return out


def commission(recipe, polish_evals: int = 300, log=lambda m: None) -> dict:
    """Design and check the chain for a loaded recipe; GateError when no chain stabilises every speed."""
    t0 = time.time()
    ps = plant_set(recipe)
    log(f"plant: unstable poles {ps.f_unstable_low_hz:.0f}-{ps.f_unstable_hz:.0f} Hz, first flexible mode "
        f"{ps.f_bending_hz:.0f} Hz, speeds {ps.speeds}")
    d = design(ps, polish_evals, log=log)
    if d.score.rho >= 1.0:
        raise GateError(
            f"commission: no decentralised chain in the search (structures {', '.join(ALL_STRUCTURES)}, "
            f"{d.evaluations} candidates) stabilises the plant at every recipe speed: the best reaches a closed-loop "
            f"spectral radius {d.score.rho:.5f} at {d.score.rho_speed:g} Hz spin (must be < 1; unstable poles "
            f"{ps.f_unstable_low_hz:.0f}-{ps.f_unstable_hz:.0f} Hz, first flexible mode {ps.f_bending_hz:.0f} Hz); "
            "nothing written. Check the bearing air gaps and capacities (the negative stiffness) and the sensor "
            "placement, or bring a controller of your own in experiment.controller")
    chk = check(recipe, d.front, d.rear)
    if chk["worst_spectral_radius"] >= 1.0:
        raise GateError(f"commission: the designed chain is unstable when rebuilt by the recipe's chain code "
                        f"(spectral radius {chk['worst_spectral_radius']:.5f}); nothing written")
    return {"structure": d.structure, "front": d.front, "rear": d.rear, "search_score_db": d.score.value,
            "evaluations": d.evaluations, "tried": d.tried, "check": chk, "plant": ps.info,
            "margin": "worst per-axis output sensitivity peak over recipe speeds (dB)", "seconds": time.time() - t0}


def _round(stages):
    return [{k: (float(f"{v:.6g}") if isinstance(v, float) else v) for k, v in st.items()} for st in stages]


def commission_command(recipe: Path, out: Path | None = None, log=lambda m: None) -> Path:
    """``amb commission RECIPE [--out FILE]``: design the chain and write it as the recipe's
    ``experiment.controller`` (in place when ``out`` is None), with a header comment that states
    the margin reached, and ``<out stem>.commission.json`` beside it (the search and the check)."""
    from ..recipe import load_recipe

    recipe = Path(recipe)
    r = load_recipe(recipe)
    res = commission(r, log=log)
    raw = yaml.safe_load(recipe.read_text()) or {}
    front, rear = _round(res["front"]), _round(res["rear"])
    # the check ran on the unrounded chain; re-check the rounded one actually written
    res["check"] = check(r, front, rear)
    if res["check"]["worst_spectral_radius"] >= 1.0:
        raise GateError("commission: the chain rounded to 6 digits no longer stabilises the plant; nothing written")
    raw.setdefault("experiment", {})
    raw["experiment"]["controller"] = {"kind": "chain", "sensor_to_actuator_deg": DEG, "front": front, "rear": rear}
    dest = recipe if out is None else Path(out)
    if dest.resolve().parent != recipe.resolve().parent:
        fe = raw.get("plant", {}).get("fe")
        if fe and "path" in fe:
            src = Path(r.plant.fe.path)
            fe["path"] = os.path.relpath(src, dest.resolve().parent)
    c = res["check"]
    head = [ln for ln in recipe.read_text().splitlines() if ln.startswith("#") and "commissioned" not in ln]
    head = [ln for ln in head[:8]]
    head.append(f"# experiment.controller commissioned by ambdesign.zoo.commission ({res['structure']}): closed-loop "
                f"spectral radius {c['worst_spectral_radius']:.5f},")
    head.append(f"# worst per-axis sensitivity {c['worst_sensitivity_peak_db']:.2f} dB, worst disk margin "
                f"{c['worst_disk_gain_margin_db']:.2f} dB / {c['worst_disk_phase_margin_deg']:.1f} deg over speeds "
                f"{c['speeds_hz']} Hz")
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.with_suffix(dest.suffix + ".tmp")
    tmp.write_text("\n".join(head) + "\n" + yaml.safe_dump(raw, sort_keys=False, default_flow_style=None, width=110))
    os.replace(tmp, dest)
    res["front"], res["rear"] = front, rear
    dest.with_suffix(".commission.json").write_text(json.dumps(res, indent=1, default=float))
    load_recipe(dest)  # what was written must load
    return dest
