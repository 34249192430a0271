"""The model-error part of the detection thresholds: the fault cross-leak of the bank measured
on the sweep FRD (thesis ch. 3.4, eq. 4.21; issue 14).

The bank decouples the faults on the identified model: there |f_j -> r_i|, j != i, is at the
level of the reduction error (1e-3 thresholds per volt on the bench).  On the real plant the
model error leaks the other channels' faults into r_i, and a false-alarm threshold, set by the
noise alone, flags them: the bench's case-1 faults raise r3 and r4 to 1.8 and 1.9 false-alarm
thresholds.  The rig measures that leak: the stepped-sine sweep of the plant stage is the
plant's frequency response P_frd(e^{jw}) (u -> y, the plant input where an actuator fault
enters), so the bank's closed-loop fault response on it,

    T_i(w) = R_i^u(w) U_f(w) + R_i^y(w) Y_f(w),    Y_f = (I + P_frd K)^-1 P_frd,   U_f = -K Y_f

(the interconnection of :func:`ambdesign.detect.bank.closed_loop_maps`, K the LQGi, R_i the
residual generator [u - u0, y] -> r_i), is the residual's response to an actuator fault as the
rig would show it, at the sweep's frequencies.

Floor.  A sinusoidal fault of amplitude a_j on channel j drives r_i to the complex amplitude
T_i(w) e_j a_j, whose instantaneous norm is at most ||T_i(w) e_j|| a_j (and so is its windowed
RMS norm, the decision's).  Faults of peak amplitude up to ``a`` on any set of the other channels,
at any frequencies of the fault band and any phases, therefore keep ||r_i|| below

    eps_i^model = a * max_{w in band} sum_{j != i} ||T_i(w) e_j||           (triangle inequality)

and eps_i = max(eps_i^false-alarm, eps_i^model): the threshold that keeps the stated false-alarm
rate and isolates those faults in the FRD's linear response.  ``a`` is the recipe's
``detect.decision.isolation_fault_v`` (default: the sweep's own amplitude, the level at which the
rig measured the leak).  The band is ``detect.band_hz`` intersected with the sweep's frequencies:
the sweep does not see below its f_min (10 Hz on the bench), and the floor does not extrapolate
(what the truth shows there is reported by the stage's labelled truth checks, not used).

The price is detectability: the smallest fault on channel i the threshold still flags in the
linear response is eps_i / min_{w in band} ||T_i(w) e_i|| (reported, per residual).  For a rank-one
(or real) residual vector that is the fault whose residual *peak* reaches eps_i; for a complex
residual vector of higher rank the components peak at different phases, and the peak of its
norm lies between this size's ||.|| / sqrt(2) and ||.|| (sqrt((|v|^2 + |v^T v|) / 2) for the
residual Re(v e^{jwt})).  The decision reads the windowed RMS norm (eq. 4.21 over
``norm_window_samples``, :func:`ambdesign.detect.closedloop.decisions`), and a tone's windowed RMS is
below its peak: at least 1 / sqrt(2) of it only where the window holds whole half-periods, and
falling towards 0 at the low end of the band (:func:`tone_window_factor`).  So the smallest *tone*
the decision flags at every sample is also reported, eps_i / min_w (||T_i(w) e_i|| c(w))
(``threshold_detectable_tone_v``).  On zoo-s0-005 with the ``decoupling`` weights criterion
(eps_1 3.08) the peak-based figure is 0.206 V but the tone figure 0.33 V over the band (0.27 V at
80 Hz): above the 0.2 V tones of its dobc_80_40hz scenario, whose channel-1 detector never fired;
with ``smallest_detectable_fault`` (eps_1 0.48) they are 0.0062 and 0.0088 V.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import bank as bk


def fault_leak(bank: bk.Bank, P: np.ndarray, Kd: np.ndarray | None, f_hz: np.ndarray) -> np.ndarray:
    """|f_j -> r_i|(w): (F, m, m) array, [k, i, j] = ||T_i(w_k) e_j|| (the residual's 2-norm per
    volt of actuator fault j), on the plant response ``P`` (F, p, m) closed with the controller
    response ``Kd`` (F, m, p) (u = -K y); ``Kd`` None: open loop on ``P`` (the design model, where
    the residual does not depend on u)."""
    # the interconnection of bank.closed_loop_maps, residuals only (no estimator maps)
    res = bk.residual_maps(bank, np.asarray(f_hz, float), np.asarray(P), Kd)
    return np.stack([np.linalg.norm(R, axis=1) for R in res], axis=1)


@dataclass
class ModelErrorFloor:
    """The model-error part of the thresholds (module docstring).

    ``eps`` (m,): a * the largest summed cross-leak over the band; ``leak_per_v`` (m,): that
    summed leak (residual norm per volt), ``leak_hz`` (m,): where it peaks; ``leak_model_per_v``:
    the same on the design model (what the bank was designed to); ``target_min_per_v`` (m,): min
    over the band of ||T_i e_i||; ``band_hz``: the sweep frequencies used (lowest, highest, count);
    ``fault_v``: a; ``target_tone_min_per_v`` (m,): min over the band of ||T_i e_i|| c(w)
    (:func:`tone_window_factor` at the decision's norm window: the smallest windowed RMS a 1 V tone
    gives; NaN where the floor was built without the window)."""

    eps: np.ndarray
    leak_per_v: np.ndarray
    leak_hz: np.ndarray
    leak_model_per_v: np.ndarray
    target_min_per_v: np.ndarray
    band_hz: tuple
    fault_v: float
    target_tone_min_per_v: np.ndarray | None = None


def tone_window_factor(f_hz, norm_window: int, dt: float) -> np.ndarray:
    """c(f): the smallest, over the phase, windowed RMS of a unit-peak sinusoid at ``f_hz`` (the
    decision's norm of eq. 4.21 over the last W = ``norm_window`` samples).

    With r(s) = sin(w s + phi), w = 2 pi f dt, the mean of r^2 over W consecutive samples is
    (1 - Re(e^{j psi} D)) / 2, D = sin(W w) / (W sin w) (a Dirichlet kernel at 2 w), so its
    minimum over the phase is

        c(f)^2 = (1 - |sin(W w) / (W sin w)|) / 2.

    c = 1 / sqrt(2) where W holds whole half-periods; c -> 0 as f -> 0 (and for W = 1: the
    instantaneous norm of a scalar tone passes through zero).  For a residual of rank > 1,
    r(s) = Re(v e^{j w s}), the windowed mean square is (|v|^2 - Re(e^{j psi} v^T v D)) / 2 >=
    |v|^2 c^2: c is a lower bound there (exact for the rank-one projectors of the zoo and the
    bench)."""
    w = 2.0 * np.pi * np.asarray(f_hz, float) * dt
    W = int(norm_window)
    s = np.sin(w)
    safe = np.abs(s) > 1e-15
    D = np.where(safe, np.sin(W * w) / (W * np.where(safe, s, 1.0)), 1.0)
    return np.sqrt(np.maximum(1.0 - np.abs(D), 0.0) / 2.0)


def summed_cross_leak(L: np.ndarray) -> np.ndarray:
    """(F, m): sum over j != i of L[:, i, j] (L from :func:`fault_leak`)."""
    m = L.shape[1]
    return L.sum(axis=2) - L[:, np.arange(m), np.arange(m)]


def model_error_floor(bank: bk.Bank, K, f_frd: np.ndarray, P_frd: np.ndarray, band_hz, fault_v: float,
                      norm_window: int | None = None) -> ModelErrorFloor:
    """:class:`ModelErrorFloor` of the bank on the sweep FRD (``f_frd`` (F,) Hz, ``P_frd`` (F, p, m)
    um/V) in closed loop with the controller ``K`` (control.StateSpace, u = -K y), over the sweep
    frequencies inside ``band_hz``; ``fault_v`` the peak fault amplitude to isolate (V);
    ``norm_window`` the decision's norm window (samples) for the tone detectability (None: not
    computed).  A band without sweep frequencies is a ValueError naming both."""
    f = np.asarray(f_frd, float)
    sel = (f >= band_hz[0]) & (f <= band_hz[1])
    if not sel.any():
        raise ValueError(f"no sweep frequency ({f.min():g}-{f.max():g} Hz) lies in the band {band_hz[0]:g}-{band_hz[1]:g} Hz")
    fb = f[sel]
    Kd = bk.freqresp(K, fb, bank.dt)
    L = fault_leak(bank, np.asarray(P_frd)[sel], Kd, fb)
    p = bank.C.shape[0]
    Pm = bk.freqresp((bank.A, bank.B, bank.C, np.zeros((p, bank.B.shape[1]))), fb, bank.dt)
    Lm = fault_leak(bank, Pm, None, fb)
    s, sm = summed_cross_leak(L), summed_cross_leak(Lm)
    k = s.argmax(axis=0)
    m = L.shape[1]
    leak = s[k, np.arange(m)]
    own = L[:, np.arange(m), np.arange(m)]
    tone = np.full(m, np.nan) if norm_window is None else \
        (own * tone_window_factor(fb, norm_window, bank.dt)[:, None]).min(axis=0)
    return ModelErrorFloor(float(fault_v) * leak, leak, fb[k], sm.max(axis=0), own.min(axis=0),
                           (float(fb.min()), float(fb.max()), int(len(fb))), float(fault_v), tone)


def largest_summed_leak(bank: bk.Bank, plant, K, f_hz: np.ndarray) -> np.ndarray:
    """(m,): max over ``f_hz`` of sum_{j != i} |f_j -> r_i| of the bank closed with ``K`` on the
    state-space ``plant`` (A, B, C, D): the labelled truth check of the floor (the same number the
    FRD gives, on the truth plant), never a design input."""
    f = np.asarray(f_hz, float)
    L = fault_leak(bank, bk.freqresp(plant, f, bank.dt), bk.freqresp(K, f, bank.dt), f)
    return summed_cross_leak(L).max(axis=0)


def floor_truth_checks(bank: bk.Bank, truth, K, f_frd: np.ndarray, floor: ModelErrorFloor, band_hz) -> dict:
    """The floor's labelled truth checks (metric name -> (m,)): :func:`largest_summed_leak` on the
    ``truth`` plant at standstill at the sweep frequencies the floor used
    (``threshold_cross_leak_per_v_truth_0hz``: how well the FRD measured it) and over the whole
    detect band on the stage's frequency grid (``threshold_cross_leak_band_per_v_truth_0hz``: the
    frequencies below the sweep included, which the FRD cannot see)."""
    from .report import frequency_grid, in_band

    f = np.asarray(f_frd, float)
    lo, hi, _ = floor.band_hz
    grid = frequency_grid(bank.dt)
    return {"threshold_cross_leak_per_v_truth_0hz": largest_summed_leak(bank, truth, K, f[(f >= lo) & (f <= hi)]),
            "threshold_cross_leak_band_per_v_truth_0hz": largest_summed_leak(bank, truth, K, grid[in_band(grid, *band_hz)])}


def decoupling_sources(K, model, model_at_speed, f_frd, P_frd, band_hz, dt: float) -> list:
    """The rig-visible plants the GTDF weights are scored on (:func:`ambdesign.detect.gtdf.choose_weights`),
    each closed with the controller ``K`` (u = -K y, the loop of :func:`ambdesign.detect.bank.closed_loop_maps`):
    the identified ``model`` and ``model_at_speed`` ((A, B, C, D); None: left out) on the stage's
    frequency grid inside ``band_hz``, and the sweep FRD (``f_frd`` (F,), ``P_frd`` (F, p, m)) at its
    frequencies inside ``band_hz`` (left out when none lies there).  No truth plant."""
    from .gtdf import DecouplingSource
    from .report import frequency_grid, in_band

    grid = frequency_grid(dt)
    fg = grid[in_band(grid, *band_hz)]
    out = []

    def add(name, P, f):
        Kd = bk.freqresp(K, f, dt)
        Uf, Yf, _, _ = bk._loop(P, Kd, len(f), P.shape[2], P.shape[1])
        out.append(DecouplingSource(name, np.asarray(f, float), Uf, Yf))

    for name, M in (("model", model), ("model_at_speed", model_at_speed)):
        if M is not None:
            A, B, C, _ = (np.asarray(x, float) for x in M)
            add(name, bk.freqresp((A, B, C, np.zeros((C.shape[0], B.shape[1]))), fg, dt), fg)
    f = np.asarray(f_frd, float)
    sel = (f >= band_hz[0]) & (f <= band_hz[1])
    if sel.any():
        add("frd", np.asarray(P_frd)[sel], f[sel])
    return out


def noise_loop(K, model, V: float, norm_window: int, p_window: float, weight=None):
    """The sensor-noise path of the closed loop on the identified ``model`` (A, B, C, D; D = 0 is
    assumed, as for the identified models) with the controller ``K`` (control.StateSpace,
    u = -K y_meas), y_meas = C x + w: the state space w -> [u, y_meas] (the filter inputs, the loop
    of :func:`ambdesign.detect.bank.closed_loop_maps` for sensor noise), wrapped with V and the
    decision's window as a :class:`~ambdesign.detect.gtdf.NoiseLoop` (rig-visible: the model,
    the LQGi and the measured V; no truth plant)."""
    from .gtdf import NoiseLoop

    A, B, C, _ = (np.asarray(x, float) for x in model)
    Ak, Bk, Ck, Dk = (np.asarray(x, float) for x in (K.A, K.B, K.C, K.D))
    n, nk, p = A.shape[0], Ak.shape[0], C.shape[0]
    # u = -Ck xk - Dk (C x + w); x+ = A x + B u; xk+ = Ak xk + Bk (C x + w)
    Acl = np.block([[A - B @ Dk @ C, -B @ Ck], [Bk @ C, Ak]])
    Bcl = np.vstack([-B @ Dk, Bk])
    Ccl = np.vstack([np.hstack([-Dk @ C, -Ck]), np.hstack([C, np.zeros((p, nk))])])
    Dcl = np.vstack([-Dk, np.eye(p)])
    return NoiseLoop(Acl, Bcl, Ccl, Dcl, float(V), int(norm_window), float(p_window),
                     None if weight is None else np.asarray(weight, float))
