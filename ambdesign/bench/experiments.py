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
    number of periods; returns (f_hz, window length in samples).

    ``spec.extend`` "nyquist": the log grid goes on above ``f_max_hz`` at its own ratio up to the
    Nyquist frequency less one bin of the window (:meth:`ambdesign.recipe.SweepSpec.extension_hz`;
    a one-bin DFT over an integer number c of periods of N samples, 0 < c < N/2, is orthogonal to
    the sine's negative-frequency image at 1/dt - f; at Nyquist, c = N/2, the two coincide; the
    extension's points within their noise are dropped by :func:`extension_above_noise`)."""
    f = np.concatenate([np.geomspace(spec.f_min_hz, spec.f_max_hz, spec.n_freq), spec.extension_hz(dt)])
    n_win = np.maximum(int(round(spec.measure_s / dt)), np.ceil(4.0 / (f * dt))).astype(int)
    cycles = np.maximum(1, np.round(f * n_win * dt))
    f = cycles / (n_win * dt)
    f, keep = np.unique(f, return_index=True)  # snapping can merge neighbours at the low end
    return f, n_win[keep]


def snapped_window(f_hz: float, spec: SweepSpec, dt: float) -> tuple[float, int]:
    """A refinement frequency near ``f_hz`` (Hz) with its window (samples): the window of at least
    ``measure_s`` and 4 periods (as :func:`sweep_frequencies`), lengthened by up to a quarter so
    that an integer number of periods c fits n samples with c / (n dt) nearest to ``f_hz`` (the
    log-spaced windows' fixed length puts frequencies on a 1/measure_s grid, 20 Hz at 0.05 s,
    too coarse for a 12 Hz wide mode)."""
    n0 = int(max(round(spec.measure_s / dt), np.ceil(4.0 / (f_hz * dt))))
    n = np.arange(n0, n0 + max(1, n0 // 4) + 1)
    c = np.maximum(1, np.round(f_hz * n * dt))
    k = int(np.argmin(np.abs(c / (n * dt) - f_hz)))
    return float(c[k] / (n[k] * dt)), int(n[k])


#: an element counts in :func:`refine_targets` where its noise is at most this fraction of its
#: magnitude at both neighbours (20 dB signal to noise: the noise of a neighbour's change is then
#: 0.87 dB and 5.7 deg rms, a quarter of the 3 dB and an eighth of the 45 deg thresholds); below it
#: the change is the noise's (zoo s0-011's rear diagonal at 2.2-2.5 kHz, 0.005-0.03 um/V against
#: 0.015 um/V of noise)
REFINE_NOISE_RATIO = 0.1


#: an extension point (:func:`extension_above_noise`) is kept where every diagonal element's noise
#: is below this fraction of its magnitude: 1, the noise as large as the element itself, is where a
#: point stops measuring the plant (the refinement's 0.1, :data:`REFINE_NOISE_RATIO`, asks 20 dB to
#: read a 3 dB change; the log-spaced pass itself reads 0.14-0.25 at 2.5-3 kHz on the bench)
EXTENSION_NOISE_RATIO = 1.0


def extension_above_noise(spec: SweepSpec, grid: "SweepGrid", U: np.ndarray, Y: np.ndarray,
                          noise_std_um: float) -> tuple[np.ndarray, tuple[int, int]]:
    """Which points of the log-spaced pass ``grid`` to keep: every point up to ``f_max_hz``, and of
    its extension above (``spec.extend``) those where every diagonal element P_ii is above its
    noise (:func:`sweep_noise` below :data:`EXTENSION_NOISE_RATIO` times |P_ii|).  Why: above the
    first bending modes the plant's response falls towards the sensor noise, and a point within its
    noise measures the noise, not the plant; kept, it would count as checking the model there
    (identify's unchecked modes, the uncertainty sets) when it checks nothing (the bench: at 3780,
    4000 and 4240 Hz the front or rear diagonal's noise is 0.5-1.1 times it, 4000 Hz is dropped;
    4500 Hz, on a mode, 0.06).  Not a thesis equation (the experiment's design, ch. 2's sweep).
    Returns (the (F,) bool mask of points kept, (extension points kept, dropped))."""
    f = grid.f_hz
    ext = f > spec.f_max_hz * (1 + 1e-9)
    if not np.any(ext):
        return np.ones(len(f), bool), (0, 0)
    P = np.einsum("kij,kjl->kil", Y, np.linalg.inv(U))
    clean = np.all(sweep_noise(U, grid.n_win, noise_std_um) < EXTENSION_NOISE_RATIO * np.abs(np.einsum("kii->ki", P)),
                   axis=1)
    keep = ~ext | clean
    return keep, (int(np.sum(ext & clean)), int(np.sum(ext & ~clean)))


def sweep_noise(U: np.ndarray, n_win: np.ndarray, noise_std_um: float) -> np.ndarray:
    """The rms noise (um/V) of each diagonal element of P = Y U^-1 from white sensor noise of
    ``noise_std_um`` (um per sample): the one-bin DFT (2/N) sum y e^{-jwt} over N samples carries
    2 sigma / sqrt(N) rms, and P_ij = sum_k Y_ik (U^-1)_kj adds it over column j of U^-1.

    Parameters
    ----------
    U : (F, 4, 4) complex array
        The measured command DFTs (V).
    n_win : (F,) int array
        The window of each frequency (samples).
    noise_std_um : float
        The sensor noise (um rms per sample), a rig's sensor figure.

    Returns
    -------
    (F, 4) array
        The rms noise of P_ii (um/V).
    """
    Ui = np.linalg.inv(U)
    return 2.0 * noise_std_um / np.sqrt(np.asarray(n_win, float))[:, None] * np.linalg.norm(Ui, axis=1)


def refine_targets(f_hz: np.ndarray, P: np.ndarray, spec: SweepSpec, budget: int,
                   noise: np.ndarray | None = None) -> np.ndarray:
    """The intervals of a measured sweep to bisect: between neighbours f_k < f_k+1 where a
    diagonal element P_ii changes by more than ``spec.refine_db`` in magnitude or
    ``spec.refine_deg`` in phase, the element above its noise (``noise`` at most
    :data:`REFINE_NOISE_RATIO` of |P_ii| at both; None: every element counts); returns their
    log-midpoints sqrt(f_k f_k+1) (Hz), the largest changes (in units of the thresholds) first,
    at most ``budget``.

    The rule reads the measured FRD only (each command's own sensor, the best signal to noise).
    Its thresholds: the phase of a lightly damped mode H = 1 / (1 - (f/f_n)^2 + 2j zeta f/f_n)
    moves by 2 atan(d / (zeta f_n)) between points d either side of f_n, where |H| is
    cos(theta/2) of its peak (theta that phase change), so neighbours closer than theta in phase
    miss a peak between them by at most -20 log10 cos(theta/2) dB (0.69 dB at 45 deg); and a
    magnitude change above the half-power ratio (3 dB) says the response left a mode's
    half-power band between them, which the phase may not show where the mode comes with an
    anti-resonance (zoo s0-011 at 1200 and 1260 Hz: 66 and 62 deg, 0.16 and 0.89 um/V).  A
    smooth response moves far less between neighbours (1 dB per 5.9 % step at 40 dB/decade).

    Parameters
    ----------
    f_hz : (F,) array
        Ascending sweep frequencies (Hz).
    P : (F, 4, 4) complex array
        The measured FRD (um/V) at ``f_hz``.
    spec : SweepSpec
        Its ``refine_db`` (dB) and ``refine_deg`` (deg).
    budget : int
        The most points to return.
    noise : (F, 4) array, optional
        The rms noise of each P_ii (um/V, :func:`sweep_noise`).
    """
    d = np.einsum("kii->ki", P)
    r = d[1:] / d[:-1]  # (F - 1, 4): neighbour ratios
    change = np.maximum(np.abs(20 * np.log10(np.abs(r))) / spec.refine_db, np.degrees(np.abs(np.angle(r))) / spec.refine_deg)
    if noise is not None:
        clean = noise <= REFINE_NOISE_RATIO * np.abs(d)
        change = np.where(clean[1:] & clean[:-1], change, 0.0)
    change = change.max(axis=1)
    hit = np.flatnonzero(change > 1.0)
    hit = hit[np.argsort(-change[hit], kind="stable")][:max(0, budget)]
    return np.sort(np.sqrt(f_hz[hit] * f_hz[hit + 1]))


@dataclass
class SweepGrid:
    """The frequencies (Hz) of one stepped-sine pass with their windows (samples), the noise
    seed of channel 0 (channel j: ``seed + j``) and the settling time before each window (s)."""

    f_hz: np.ndarray
    n_win: np.ndarray
    seed: int
    settle_s: float

    @classmethod
    def log_spaced(cls, spec: SweepSpec, dt: float) -> "SweepGrid":
        return cls(*sweep_frequencies(spec, dt), spec.seed, spec.settle_s)


def _sweep_plan(spec: SweepSpec, dt: float, grid: SweepGrid) -> tuple:
    """(f_hz, window samples, settle samples, segment lengths, segment starts, record length) of
    the stepped-sine pass on ``grid``: each frequency holds ``grid.settle_s`` then its measurement window."""
    f, n_win = grid.f_hz, grid.n_win
    n_set = int(round(grid.settle_s / dt))
    seg = n_set + n_win
    starts = np.concatenate([[0], np.cumsum(seg)[:-1]])
    return f, n_win, n_set, seg, starts, int(seg.sum())


def sweep_channel(sp, K, dt, substeps, spec: SweepSpec, noise_std_um: float, x0: dict, j: int,
                  grid: SweepGrid | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Input channel ``j`` of :func:`sine_sweep`: the closed-loop run exciting u_j with each
    frequency of ``grid`` (None: the log-spaced one) in turn, reduced to the one-bin DFTs of u
    and y over each window (columns j of U and Y, both (F, 4) complex).  The channels are
    independent runs from ``x0`` (noise seed ``grid.seed + j``), so they may run in any order or
    in parallel."""
    grid = SweepGrid.log_spaced(spec, dt) if grid is None else grid
    f, n_win, n_set, seg, starts, n = _sweep_plan(spec, dt, grid)
    exc = np.zeros((n, 4))
    for k, fk in enumerate(f):
        t = np.arange(seg[k]) * dt
        exc[starts[k] : starts[k] + seg[k], j] = spec.amplitude_v * np.sin(2 * np.pi * fk * t)
    rec = truth_loop(sp, K, dt, substeps, n, u_extra=exc, noise_std_um=noise_std_um, seed=grid.seed + j, x0=x0)
    Uj = np.zeros((len(f), 4), complex)
    Yj = np.zeros((len(f), 4), complex)
    for k, fk in enumerate(f):
        a = starts[k] + n_set
        b = a + n_win[k]
        ph = np.exp(-2j * np.pi * fk * np.arange(n_win[k]) * dt)
        Uj[k] = 2.0 / n_win[k] * (ph @ rec.u[a:b])
        Yj[k] = 2.0 / n_win[k] * (ph @ rec.y[a:b])
    return Uj, Yj


def sweep_frd(spec: SweepSpec, dt: float, columns, f_hz: np.ndarray | None = None) -> tuple:
    """(f_hz, P, U, Y) of :func:`sine_sweep` from the four channels' (U_j, Y_j) of
    :func:`sweep_channel` at ``f_hz`` (None: the log-spaced frequencies): P = Y U^-1 at each
    frequency (F, 4, 4)."""
    f = sweep_frequencies(spec, dt)[0] if f_hz is None else f_hz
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


@dataclass
class SweepRefinement:
    """What :func:`refine_sweep` added: the frequencies (Hz) and the level (1, 2, ...) of each
    added point, and how many levels added points (it stops at the first level with nothing to
    bisect, at ``refine_levels`` or when ``refine_max_points`` are added)."""

    f_hz: np.ndarray
    level: np.ndarray
    levels_run: int

    def bands(self, f_sweep: np.ndarray) -> str:
        """The added points grouped by the log-spaced interval they fall in: 'lo-hi Hz: n, ...'."""
        if not len(self.f_hz):
            return "none"
        k = np.searchsorted(f_sweep, self.f_hz)
        out = []
        for i in np.unique(k):
            out.append(f"{f_sweep[i - 1]:.0f}-{f_sweep[i]:.0f} Hz: {int(np.sum(k == i))}")
        return ", ".join(out)


def refine_sweep(run_pass, spec: SweepSpec, dt: float, grid: SweepGrid, U: np.ndarray, Y: np.ndarray,
                 noise_std_um: float = 0.0):
    """The adaptive stepped-sine sweep: bisect the intervals of the measured FRD that
    :func:`refine_targets` names, measure the new points (``run_pass(grid)``: the four channels'
    columns of :func:`sweep_channel` on that :class:`SweepGrid`), and repeat on the merged FRD for
    ``spec.refine_levels`` levels or until ``spec.refine_max_points`` are added (what a
    frequency-response analyser's adaptive sweep does).  Level L's noise seeds are
    ``spec.seed + 100 L + j``.  ``grid`` is the log-spaced pass, (U, Y) its (F, 4, 4) DFTs and
    ``noise_std_um`` the sensor noise (um rms; :func:`sweep_noise`: where an element is within its
    noise it does not count).

    Returns
    -------
    (f_hz, P, U, Y, SweepRefinement)
        The merged sweep (ascending, (F,), (F, 4, 4)) and what was added.
    """
    added, lev, levels = [], [], 0
    f_hz, n_win = grid.f_hz, grid.n_win
    P = np.einsum("kij,kjl->kil", Y, np.linalg.inv(U))
    for level in range(1, spec.refine_levels + 1 if spec.refine else 1):
        targets = refine_targets(f_hz, P, spec, spec.refine_max_points - len(added), sweep_noise(U, n_win, noise_std_um))
        fw = [snapped_window(t, spec, dt) for t in targets]
        fw = sorted({fn: n for fn, n in fw if not np.any(np.isclose(fn, f_hz, rtol=1e-9, atol=0))}.items())
        if not fw:
            break
        levels = level
        grid = SweepGrid(np.array([a for a, _ in fw]), np.array([b for _, b in fw], int), spec.seed + 100 * level,
                         spec.refine_settle_s)
        _, _, Un, Yn = sweep_frd(spec, dt, run_pass(grid), grid.f_hz)
        order = np.argsort(np.concatenate([f_hz, grid.f_hz]), kind="stable")
        f_hz, n_win = np.concatenate([f_hz, grid.f_hz])[order], np.concatenate([n_win, grid.n_win])[order]
        U, Y = np.concatenate([U, Un])[order], np.concatenate([Y, Yn])[order]
        P = np.einsum("kij,kjl->kil", Y, np.linalg.inv(U))
        added += list(grid.f_hz)
        lev += [level] * len(grid.f_hz)
    k = np.argsort(added, kind="stable")
    return f_hz, P, U, Y, SweepRefinement(np.asarray(added, float)[k], np.asarray(lev, int)[k], levels)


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
    when run; the sweep FRD ``P`` (F, 4, 4) um/V at ``f_hz``, with what the adaptive sweep
    added (``refinement``, :func:`refine_sweep`)."""

    records: dict
    excitation: dict
    f_hz: np.ndarray
    P: np.ndarray
    speed_hz: float | None = None
    angle_rad: np.ndarray | None = None
    refinement: SweepRefinement | None = None
    #: the PRBS amplitude the records were run at and how it was chosen (:func:`prbs_amplitude`; metrics)
    amplitude: dict | None = None
    #: the sweep's extension above f_max_hz (:func:`extension_above_noise`): points kept, points dropped
    extension: tuple = (0, 0)

    @property
    def log_spaced(self) -> np.ndarray:
        """(F,) bool: the points of the log-spaced pass (False: added by the refinement)."""
        added = np.zeros(0) if self.refinement is None else self.refinement.f_hz
        return ~np.isin(self.f_hz, added)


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


#: ``prbs_amplitude_rule`` when the records' reading lowered the PRBS amplitude (:func:`prbs_amplitude`)
AMPLITUDE_RULE = "excursion_fraction"
#: the most times the PRBS records are run again at a lower amplitude (:func:`run_experiments`); the reading
#: after the last is recorded (``prbs_peak_um``) and the touchdown gate still checks every record
PRBS_AMPLITUDE_ROUNDS = 3
#: a rerun's reading within this share above kappa c ends the rounds: what does not scale (the levitated offset,
#: the noise) is about 2 % of the reading on the bench (0.5 of 25 um), and half the clearance leaves the margin
PRBS_AMPLITUDE_RTOL = 0.02


def sensor_radial_peak_um(y: np.ndarray) -> float:
    """The largest radial reading of a record's sensors (um): max over samples and the two sensor planes of
    sqrt(y_x^2 + y_y^2), the outputs ordered (x, y) front then rear (y1..y4)."""
    y = np.asarray(y, float)
    return float(max(np.hypot(y[:, 0], y[:, 1]).max(), np.hypot(y[:, 2], y[:, 3]).max()))


def prbs_amplitude(peak_um: float, spec: PRBSSpec, clearance_um: float | None) -> tuple[str, float]:
    """The PRBS amplitude by rule ``excursion_fraction`` (issue 14: the amplitude from the rig's own records,
    not a hand-set number): the standstill records run at ``spec.amplitude_v`` a_0 read a peak radial sensor
    excursion r_0 (``peak_um``, :func:`sensor_radial_peak_um`); the closed loop is linear about the centre, so at
    a = a_0 kappa c / r_0 the excursion is kappa c, kappa ``spec.excursion_fraction``, c the touchdown clearance
    (``clearance_um``, a data-sheet figure).  Returns (rule, a): ``("recipe", a_0)`` where r_0 <= kappa c or no
    clearance is known (a plant file), else ``("excursion_fraction", a)``."""
    if clearance_um is None or not np.isfinite(peak_um) or peak_um <= spec.excursion_fraction * clearance_um:
        return "recipe", float(spec.amplitude_v)
    return AMPLITUDE_RULE, float(spec.amplitude_v * spec.excursion_fraction * clearance_um / peak_um)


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
    the same records as one after the other.  Where the standstill PRBS records read more than
    ``spec.prbs.excursion_fraction`` of the touchdown clearance, the PRBS records (the one at speed
    too) are run again at the amplitude :func:`prbs_amplitude` gives (``ExperimentSet.amplitude``)."""
    # plain copies: a recipe view (contracts.RecordingRecipe) records the section as read here
    # and does not pickle
    pe, sw = spec.prbs.model_copy(), spec.sweep.model_copy()
    log("levitating with the initial controller")
    x0 = levitated_state(plant, K, dt, substeps, max(pe.settle_s, 0.05))
    log(f"closed-loop PRBS experiment ({pe.duration_s:g} s) and validation record ({pe.validation_duration_s:g} s)")
    if at_speed_hz is not None:
        log(f"closed-loop PRBS experiment at {at_speed_hz:g} Hz spin ({pe.duration_s:g} s)")
    log(f"stepped-sine sweep ({sw.n_freq} frequencies x 4 channels" + (
        f", then bisected where a diagonal element moves more than {sw.refine_db:g} dB or {sw.refine_deg:g} deg "
        "between neighbours, "
        f"up to {sw.refine_levels} levels and {sw.refine_max_points} points)" if sw.refine else ")"))
    tasks = [] if at_speed_hz is None else [(prbs_at_speed_record, (plant, K, dt, substeps, pe, noise_std_um, x0, at_speed_hz))]
    tasks += [(sweep_channel, (plant, K, dt, substeps, sw, noise_std_um, x0, j)) for j in range(4)]
    names = [("prbs", pe.duration_s, pe.seed), ("validation", pe.validation_duration_s, pe.validation_seed)]
    tasks += [(prbs_record, (plant, K, dt, substeps, pe, dur, seed, noise_std_um, x0)) for _, dur, seed in names]
    if contact:  # from rest on the touchdown bearings: independent of the levitated state
        cp = spec.contact.model_copy()
        log(f"PRBS on the touchdown bearings, rotor resting ({cp.duration_s:g} s, no controller)")
        tasks.append((contact_record, (plant, dt, substeps, cp, noise_std_um)))
    out = run_independent(tasks, workers)  # the simulator holds the GIL: processes, not threads
    k = len(out) - contact  # out: [at speed], 4 sweep channels, prbs, validation, [contact]
    clearance_um = plant.clearance_m * 1e6 if isinstance(plant, Spindle) else None
    peak0 = peak = max(sensor_radial_peak_um(r.y) for r, _ in out[k - 2:k])
    rule, rounds = "recipe", 0
    # the reading is linear in the amplitude only about the centre (the levitated offset, the noise and the force
    # law do not scale, and a record that touched down was clipped by its contact): scaled again from each round's
    # own reading, at most PRBS_AMPLITUDE_ROUNDS times, until within the fraction (after a rescale: to the tolerance)
    while (clearance_um is not None and rounds < PRBS_AMPLITUDE_ROUNDS
           and peak > (1 + (PRBS_AMPLITUDE_RTOL if rounds else 0.0)) * pe.excursion_fraction * clearance_um):
        rule, a = prbs_amplitude(peak, pe, clearance_um)
        rounds += 1
        log(f"PRBS records peak at {peak:.1f} um (> {pe.excursion_fraction:g} of the {clearance_um:g} um clearance): "
            f"run again at {a:.3g} V instead of {pe.amplitude_v:.3g} V")
        pe = pe.model_copy(update={"amplitude_v": a})
        redo = [] if at_speed_hz is None else [(prbs_at_speed_record, (plant, K, dt, substeps, pe, noise_std_um, x0, at_speed_hz))]
        redo += [(prbs_record, (plant, K, dt, substeps, pe, dur, seed, noise_std_um, x0)) for _, dur, seed in names]
        again = run_independent(redo, workers)
        if at_speed_hz is not None:
            out[0] = again[0]
        out[k - 2:k] = again[-2:]
        peak = max(sensor_radial_peak_um(r.y) for r, _ in out[k - 2:k])
    amplitude = {"prbs_amplitude_rule": rule, "prbs_amplitude_v": float(pe.amplitude_v), "prbs_pilot_peak_um": peak0,
                 "prbs_excursion_fraction": float(spec.prbs.excursion_fraction), "prbs_peak_um": peak,
                 "prbs_amplitude_rounds": rounds}
    recs, excs, angle = {}, {}, None
    if contact:
        recs["contact"], excs["contact"] = out.pop()
    for (name, _, _), res in zip(names, out[-2:]):
        recs[name], excs[name] = res
    if at_speed_hz is not None:
        recs["prbs_at_speed"], excs["prbs_at_speed"], angle = out[0]
    base = SweepGrid.log_spaced(sw, dt)
    _, _, U, Y = sweep_frd(sw, dt, out[len(out) - 6:len(out) - 2])
    keep, ext = extension_above_noise(sw, base, U, Y, noise_std_um)
    base = SweepGrid(base.f_hz[keep], base.n_win[keep], base.seed, base.settle_s)
    U, Y = U[keep], Y[keep]

    def run_pass(grid):
        return run_independent([(sweep_channel, (plant, K, dt, substeps, sw, noise_std_um, x0, j, grid))
                                for j in range(4)], workers)

    f, P, _, _, added = refine_sweep(run_pass, sw, dt, base, U, Y, noise_std_um)
    if sw.refine:
        log(f"sweep refinement: {len(added.f_hz)} points in {added.levels_run} level(s) ({added.bands(base.f_hz)})")
    return ExperimentSet(recs, excs, f, P, at_speed_hz, angle, added, amplitude, ext)
