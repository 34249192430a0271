"""Experiments on the bench (thesis ch. 2.1): closed-loop PRBS records for identification and a
closed-loop stepped-sine sweep giving the open-loop frequency response P(e^{jw}) = Y U^-1 (Fig. 2.3).

All records come from the nonlinear truth simulation with sensor noise, levitated by the initial
PID, exactly as a rig would give them: the total command u (PID output plus excitation) and the
measured y, at the sample rate.
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np

from ..recipe import ContactPRBSSpec, PRBSSpec, SweepSpec
from ..runtime import run_independent
from ..sim.engine import Diagram
from .spindle import Spindle

# Feedback taps (1-based) of maximum-length Fibonacci LFSRs (Xilinx XAPP052, table 3).
_TAPS = {
    3: (3, 2), 4: (4, 3), 5: (5, 3), 6: (6, 5), 7: (7, 6), 8: (8, 6, 5, 4), 9: (9, 5), 10: (10, 7),
    11: (11, 9), 12: (12, 6, 4, 1), 13: (13, 4, 3, 1), 14: (14, 5, 3, 1), 15: (15, 14), 16: (16, 15, 13, 4),
    17: (17, 14), 18: (18, 11), 19: (19, 6, 2, 1), 20: (20, 17), 21: (21, 19), 22: (22, 21), 23: (23, 18),
    24: (24, 23, 22, 17), 25: (25, 22), 26: (26, 6, 2, 1), 27: (27, 5, 2, 1), 28: (28, 25), 29: (29, 27),
    30: (30, 6, 4, 1), 31: (31, 28),
}


def mls(bits: int) -> np.ndarray:
    """One period (2^bits - 1) of the maximum-length sequence, as +-1."""
    taps = _TAPS[bits]
    n = 2**bits - 1
    reg = np.ones(bits, dtype=np.int8)
    out = np.empty(n, dtype=np.int8)
    for k in range(n):
        out[k] = reg[-1]
        fb = 0
        for t in taps:
            fb ^= reg[t - 1]
        reg[1:] = reg[:-1]
        reg[0] = fb
    return 2.0 * out - 1.0


def prbs(n_samples: int, spec: PRBSSpec, seed: int, channels: int = 4) -> np.ndarray:
    """Multichannel PRBS: the same m-sequence, each channel shifted by a quarter period plus a
    seed-dependent offset (mutually uncorrelated channels), held for ``clock_divider`` samples."""
    seq = mls(spec.register_bits)
    L = len(seq)
    off = np.random.default_rng(seed).integers(L)
    n_chips = int(np.ceil(n_samples / spec.clock_divider))
    out = np.empty((n_samples, channels))
    for c in range(channels):
        idx = (off + c * (L // channels) + np.arange(n_chips)) % L
        out[:, c] = np.repeat(seq[idx], spec.clock_divider)[:n_samples]
    return spec.amplitude_v * out


@dataclass
class LoopRecord:
    u: np.ndarray  # total command (V), N x 4
    y: np.ndarray  # measured output (um), N x 4
    i: np.ndarray  # coil control currents (A), N x 4
    gap: np.ndarray  # radial displacement at the touchdown bearings (um), N x 2
    final: dict


def truth_loop(
    sp,
    K: ct.StateSpace,
    dt: float,
    substeps: int,
    n: int,
    *,
    u_extra: np.ndarray | None = None,
    ref: np.ndarray | None = None,
    f_ext: np.ndarray | None = None,
    noise_std_um: float = 0.0,
    speed_hz: np.ndarray | float = 0.0,
    seed: int = 0,
    x0: dict | None = None,
) -> LoopRecord:
    """The plant in closed loop with u = K (r - y) + u_extra.

    ``sp`` is the bench :class:`Spindle` (nonlinear truth) or a linear plant (A, B, C, D) whose
    inputs are u (4) or [u, f_ext] (8); for a linear plant, noise is added to y and the
    currents and touchdown gaps are not modelled (logged as zeros)."""
    rng = np.random.default_rng(seed)
    d = Diagram(dt)
    z4 = np.zeros((n, 4))
    d.exogenous("u_extra", z4 if u_extra is None else u_extra)
    d.exogenous("r", z4 if ref is None else ref)
    d.exogenous("f_ext", z4 if f_ext is None else f_ext)
    d.exogenous("noise", noise_std_um * rng.standard_normal((n, 4)))
    x0 = x0 or {}
    if isinstance(sp, Spindle):
        spd = np.broadcast_to(np.asarray(speed_hz, float), (n,)).copy()
        ang = 2 * np.pi * np.concatenate([[0.0], np.cumsum(spd[:-1])]) * dt
        d.exogenous("speed", spd)
        d.exogenous("angle", ang)
        d.spindle("plant", sp, substeps, dict(u="u", f="f_ext", noise="noise", speed_hz="speed", angle="angle"),
                  dict(y="y", i="i", gap="gap"), x0=x0.get("plant"))
    else:
        A, B, C, D = sp
        ins = ["u", "f_ext"] if B.shape[1] == 8 else ["u"]
        d.lti("plant", (A, B, C, D), ins, ["y_clean"], x0=x0.get("plant"))
        d.gain("meas", np.hstack([np.eye(4), np.eye(4)]), ["y_clean", "noise"], ["y"])
        d.constant("i", np.zeros(4))
        d.constant("gap", np.zeros(2))
    d.gain("err", np.hstack([np.eye(4), -np.eye(4)]), ["r", "y"], ["e"])
    d.lti("K", K, ["e"], ["u_fb"], x0=x0.get("K"))
    d.gain("sum_u", np.hstack([np.eye(4), np.eye(4)]), ["u_fb", "u_extra"], ["u"])
    res = d.run(n, log=["u", "y", "i", "gap"])
    return LoopRecord(res["u"], res["y"], res["i"], res["gap"], res.final_states)


def levitated_state(sp: Spindle, K: ct.StateSpace, dt: float, substeps: int, settle_s: float) -> dict:
    """States of plant and controller after the PID has held the rotor at the centre (gravity
    on, no noise) for ``settle_s``: the starting point of every experiment.

    On the bench spindle the run is made once per (dt, substeps, samples, controller) and kept
    on the spindle (copies returned): it is deterministic, so a second run would give the same
    bits (verify asks for the LQGi's 0.5 s levitation in ten of its runs)."""
    n = max(1, int(round(settle_s / dt)))
    if not isinstance(sp, Spindle):
        return truth_loop(sp, K, dt, substeps, n).final
    # the same levitation is asked for by most verify scenarios (the LQGi for 0.5 s): a noise-free,
    # deterministic run, kept on the spindle (like its propagator tables) by the controller's bits
    key = (float(dt), int(substeps), n, _digest(K))
    cache = sp.__dict__.setdefault("_levitated_states", {})
    if key not in cache:
        cache[key] = truth_loop(sp, K, dt, substeps, n).final
    return {k: np.array(v, copy=True) for k, v in cache[key].items()}


def _digest(K) -> tuple:
    """The key of a discrete controller (a control.StateSpace or an (A, B, C, D) tuple): its dt and
    the :func:`ambdesign.artefact.value_digest` of each matrix."""
    from ..artefact import value_digest

    mats = (K.A, K.B, K.C, K.D) if isinstance(K, ct.StateSpace) else K
    return (repr(getattr(K, "dt", None)),) + tuple(value_digest(np.asarray(m, float)) for m in mats)


def prbs_record(sp, K, dt, substeps, spec: PRBSSpec, duration_s: float, seed: int, noise_std_um: float, x0: dict):
    n = int(round(duration_s / dt))
    exc = prbs(n, spec, seed)
    rec = truth_loop(sp, K, dt, substeps, n, u_extra=exc, noise_std_um=noise_std_um, seed=seed + 1000, x0=x0)
    return rec, exc


def sweep_frequencies(spec: SweepSpec, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Log-spaced sweep frequencies snapped so that each measurement window holds an integer
    number of periods; returns (f_hz, window length in samples)."""
    f = np.geomspace(spec.f_min_hz, spec.f_max_hz, spec.n_freq)
    n_win = np.maximum(int(round(spec.measure_s / dt)), np.ceil(4.0 / (f * dt))).astype(int)
    cycles = np.maximum(1, np.round(f * n_win * dt))
    f = cycles / (n_win * dt)
    f, keep = np.unique(f, return_index=True)  # snapping can merge neighbours at the low end
    return f, n_win[keep]


def _sweep_plan(spec: SweepSpec, dt: float) -> tuple:
    """(f_hz, window samples, settle samples, segment lengths, segment starts, record length) of
    the stepped-sine sweep: each frequency holds ``settle_s`` then its measurement window."""
    f, n_win = sweep_frequencies(spec, dt)
    n_set = int(round(spec.settle_s / dt))
    seg = n_set + n_win
    starts = np.concatenate([[0], np.cumsum(seg)[:-1]])
    return f, n_win, n_set, seg, starts, int(seg.sum())


def sweep_channel(sp, K, dt, substeps, spec: SweepSpec, noise_std_um: float, x0: dict, j: int
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Input channel ``j`` of :func:`sine_sweep`: the closed-loop run exciting u_j with each
    frequency in turn, reduced to the one-bin DFTs of u and y over each window (columns j of U
    and Y, both (F, 4) complex).  The channels are independent runs from ``x0`` (noise seed
    ``spec.seed + j``), so they may run in any order or in parallel."""
    f, n_win, n_set, seg, starts, n = _sweep_plan(spec, dt)
    exc = np.zeros((n, 4))
    for k, fk in enumerate(f):
        t = np.arange(seg[k]) * dt
        exc[starts[k] : starts[k] + seg[k], j] = spec.amplitude_v * np.sin(2 * np.pi * fk * t)
    rec = truth_loop(sp, K, dt, substeps, n, u_extra=exc, noise_std_um=noise_std_um, seed=spec.seed + j, x0=x0)
    Uj = np.zeros((len(f), 4), complex)
    Yj = np.zeros((len(f), 4), complex)
    for k, fk in enumerate(f):
        a = starts[k] + n_set
        b = a + n_win[k]
        ph = np.exp(-2j * np.pi * fk * np.arange(n_win[k]) * dt)
        Uj[k] = 2.0 / n_win[k] * (ph @ rec.u[a:b])
        Yj[k] = 2.0 / n_win[k] * (ph @ rec.y[a:b])
    return Uj, Yj


def sweep_frd(spec: SweepSpec, dt: float, columns) -> tuple:
    """(f_hz, P, U, Y) of :func:`sine_sweep` from the four channels' (U_j, Y_j) of
    :func:`sweep_channel`: P = Y U^-1 at each frequency (F, 4, 4)."""
    f = sweep_frequencies(spec, dt)[0]
    U = np.zeros((len(f), 4, 4), complex)
    Y = np.zeros((len(f), 4, 4), complex)
    for j, (Uj, Yj) in enumerate(columns):
        U[:, :, j], Y[:, :, j] = Uj, Yj
    P = np.einsum("kij,kjl->kil", Y, np.linalg.inv(U))
    return f, P, U, Y


def sine_sweep(sp, K, dt, substeps, spec: SweepSpec, noise_std_um: float, x0: dict):
    """Stepped-sine sweep on each input channel in turn (closed loop with the PID).

    For each frequency, after ``settle_s`` the one-bin DFT of u and y over the window gives
    column j of U and Y (:func:`sweep_channel`); then P = Y U^-1 (4x4 at each frequency)."""
    return sweep_frd(spec, dt, [sweep_channel(sp, K, dt, substeps, spec, noise_std_um, x0, j) for j in range(4)])


def contact_record(sp: Spindle, dt: float, substeps: int, spec: ContactPRBSSpec, noise_std_um: float
                   ) -> tuple[LoopRecord, np.ndarray]:
    """PRBS on the commands with the rotor resting on its touchdown bearings (issue 14, zoo
    s0-003's lift-off): the experiment a rig can always run before the first lift, giving the
    contact FRD P_td (:func:`ambdesign.identify.contact.contact_frd`).

    No controller: u = u_p + PRBS (``spec.amplitude_v`` along each bearing's y force direction,
    two uncorrelated channels; x is not excited: with x forces as large the rotor rolls 86-138 um
    rms on the clearance circle and y is no longer linear, zoo s0-003 and the bench).  The coils' bias flux
    (its negative stiffness) and gravity press the rotor onto the touchdown bearings (the truth's
    radial spring-damper contact beyond the clearance, the contact verify's lift-off scenarios
    start from); the static press command u_p (``spec.press_v`` along each bearing's -y force
    direction, gravity's side) adds a downward force F_p, which gives the rotor, rolling on the
    clearance circle of radius c, the tangential (x) stiffness (m_b g + F_p) / c: without it a
    PRBS force above the rotor's weight rolls it around the circle and neither direction is linear.
    The rotor starts at rest at -clearance along y (:func:`ambdesign.bench.truth.initial_state`),
    is left ``spec.settle_s`` on its bearings under u_p (discarded), then excited for
    ``spec.duration_s``; the sensors carry their noise (seed ``spec.seed + 1000``).  The truth is
    integrated with at least ``spec.substeps`` sub-steps per sample: the stiff contact held for
    the whole record is not stable in the explicit integrator at the levitated records' 4 (the
    bench rotor chatters +-15 um at 1 kHz with a 0.001 V PRBS; steady from 10 up, the same to 0.01 um
    at 40 and 160).

    Returns
    -------
    (LoopRecord, ndarray)
        The record (u = u_p + excitation (V), y (um), coil currents, radial gap at the touchdown
        bearings (um), N x 4 / N x 2) and the excitation (N, 4) V.
    """
    from . import truth
    from .spindle import rot45

    K0 = ct.ss(np.zeros((0, 0)), np.zeros((0, 4)), np.zeros((4, 0)), np.zeros((4, 4)), dt)
    u_p = np.tile(-spec.press_v * rot45()[:, 1], 2)  # [v, w] of a -y force at each bearing
    substeps = max(substeps, spec.substeps)
    n_set = max(1, int(round(spec.settle_s / dt)))
    x1 = truth_loop(sp, K0, dt, substeps, n_set, u_extra=np.tile(u_p, (n_set, 1)),
                    x0={"plant": truth.initial_state(sp, -sp.clearance_m)}).final
    n = int(round(spec.duration_s / dt))
    exc = np.kron(prbs(n, spec, spec.seed, channels=2), rot45()[:, 1])  # along each bearing's y force direction
    rec = truth_loop(sp, K0, dt, substeps, n, u_extra=exc + u_p, noise_std_um=noise_std_um, seed=spec.seed + 1000,
                     x0={"plant": x1["plant"]})
    return rec, exc


@dataclass
class ExperimentSet:
    """Every record of the plant stage: ``records`` name -> LoopRecord and ``excitation`` name ->
    (N, 4) V for ``prbs``, ``validation`` and, when run, ``prbs_at_speed`` (at ``speed_hz``, with
    the encoder angle ``angle_rad`` of each sample), and ``contact`` (:func:`contact_record`)
    when run; the sweep FRD ``P`` (F, 4, 4) um/V at ``f_hz``."""

    records: dict
    excitation: dict
    f_hz: np.ndarray
    P: np.ndarray
    speed_hz: float | None = None
    angle_rad: np.ndarray | None = None


def prbs_at_speed_record(sp: Spindle, K, dt, substeps, spec: PRBSSpec, noise_std_um: float, x0: dict, speed_hz: float):
    """Closed-loop PRBS record at constant spin ``speed_hz`` (Hz): spun up for 0.5 s from ``x0``,
    then excited for ``spec.duration_s``; returns (record, excitation, encoder angle (rad), which
    starts at 0 at the first sample)."""
    n = int(round(spec.duration_s / dt))
    x1 = truth_loop(sp, K, dt, substeps, int(round(0.5 / dt)), speed_hz=speed_hz, x0=x0).final
    exc = prbs(n, spec, spec.seed + 7)
    rec = truth_loop(sp, K, dt, substeps, n, u_extra=exc, noise_std_um=noise_std_um, seed=spec.seed + 1007,
                     x0=x1, speed_hz=speed_hz)
    return rec, exc, 2 * np.pi * speed_hz * dt * np.arange(n)


def run_experiments(plant, K, dt: float, substeps: int, spec, noise_std_um: float, at_speed_hz: float | None = None,
                    log=lambda s: None, workers: int | None = None, contact: bool = False) -> ExperimentSet:
    """The experiments of the plant stage on ``plant`` (a :class:`Spindle` or (A, B, C, D))
    levitated by the initial controller ``K``: the PRBS and validation records, a PRBS record at
    ``at_speed_hz`` when given (Spindle only), the stepped-sine sweep and, with ``contact``
    (Spindle only), the PRBS record on the touchdown bearings (:func:`contact_record`); ``spec``
    is the recipe's ExperimentSpec, ``noise_std_um`` the sensor noise (um).

    Every experiment starts from the same levitated state with its own seed, so after the
    levitation they are independent: they run on ``workers`` processes
    (:func:`ambdesign.runtime.run_independent`,
    the longest first: the spinning record, the four sweep channels, the two PRBS records), with
    the same records as one after the other."""
    # plain copies: a recipe view (contracts.RecordingRecipe) records the section as read here
    # and does not pickle
    pe, sw = spec.prbs.model_copy(), spec.sweep.model_copy()
    log("levitating with the initial controller")
    x0 = levitated_state(plant, K, dt, substeps, max(pe.settle_s, 0.05))
    log(f"closed-loop PRBS experiment ({pe.duration_s:g} s) and validation record ({pe.validation_duration_s:g} s)")
    if at_speed_hz is not None:
        log(f"closed-loop PRBS experiment at {at_speed_hz:g} Hz spin ({pe.duration_s:g} s)")
    log(f"stepped-sine sweep ({sw.n_freq} frequencies x 4 channels)")
    tasks = [] if at_speed_hz is None else [(prbs_at_speed_record, (plant, K, dt, substeps, pe, noise_std_um, x0, at_speed_hz))]
    tasks += [(sweep_channel, (plant, K, dt, substeps, sw, noise_std_um, x0, j)) for j in range(4)]
    names = [("prbs", pe.duration_s, pe.seed), ("validation", pe.validation_duration_s, pe.validation_seed)]
    tasks += [(prbs_record, (plant, K, dt, substeps, pe, dur, seed, noise_std_um, x0)) for _, dur, seed in names]
    if contact:  # from rest on the touchdown bearings: independent of the levitated state
        cp = spec.contact.model_copy()
        log(f"PRBS on the touchdown bearings, rotor resting ({cp.duration_s:g} s, no controller)")
        tasks.append((contact_record, (plant, dt, substeps, cp, noise_std_um)))
    out = run_independent(tasks, workers)  # the simulator holds the GIL: processes, not threads
    recs, excs, angle = {}, {}, None
    if contact:
        recs["contact"], excs["contact"] = out.pop()
    for (name, _, _), res in zip(names, out[-2:]):
        recs[name], excs[name] = res
    if at_speed_hz is not None:
        recs["prbs_at_speed"], excs["prbs_at_speed"], angle = out[0]
    f, P, _, _ = sweep_frd(sw, dt, out[len(out) - 6:len(out) - 2])
    return ExperimentSet(recs, excs, f, P, at_speed_hz, angle)
