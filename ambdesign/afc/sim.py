"""AFC in closed loop with the truth plant (thesis ch. 6.2-6.4).

Configuration 1: the LQGi takes the AFC signal r1 at its integrators (eq. 6.3, Fig. 6.1).
Configuration 2: the AFC signal r2 adds to the plant input, unseen by the LQGi's observer
(eq. 6.4).  The AFC minimises the control command u (the total plant input) or, in
configuration 1, the measured position y.  Laws, per tone k with phase phi_k = h_k theta (theta the encoder angle):

- IAFC (6.17, 6.18, 6.20): a_k(t+1) = a_k(t) - mu sin(phi_k(t - d2)) u(t), likewise b_k with cos;
  r = sum_k a_k sin(phi_k(t) + h_k 2 pi f(t) d1 dt) + b_k cos(...), then r1 = F_R r.  The delayed
  phase comes from the stored angle history (exact under speed ramps); the advance d1 from the
  angle and the measured speed.
- GAFC (Gamma = I, Phi = G^H), r1 = r:
  matrix multiplication (6.14): a_k(t+1) = a_k(t) - mu X_a(t)^T u(t) with
  X_a = Re G_k sin phi_k + Im G_k cos phi_k (X_b = Re G_k cos phi_k - Im G_k sin phi_k), G_k the
  identified model's G_ur1 (G_ur2 in configuration 2) at the current tone frequency (a table interpolated in speed);
  filtered-X (6.16): X_a = G[sin phi_k], X_b = G[cos phi_k], the model G_ur1 applied to the
  regressors sample by sample.
- GAFC (Gamma = G^H, Phi = I), the regressor form (6.13): a_k(t+1) = a_k(t) - mu sin(phi_k) u(t)
  (likewise b_k with cos), r = a_bar sin phi_k + b_bar cos phi_k with a_bar = Re(G_k^T) a + Im(G_k^T) b,
  b_bar = Re(G_k^T) b - Im(G_k^T) a (G_k from the same table as the matrix multiplication).
- pseudo-gradient (6.10, 6.11): a_k(t+1) = a_k(t) - mu sin(phi_k) u(t), r = a_k sin phi_k + b_k cos phi_k
  (Gamma = Phi = I: the IAFC with d = 0 and no F_R).
Remark 4's weighting F_L (``AFCParams.F_L``): the comparison laws minimise e_f = F_L e, with the
model F_L G in their gains (Gamma Phi = G^H F_L^H).
Every law adapts on the DC-blocked error when ``AFCParams.dc_block_hz`` > 0 (:func:`dc_block`): the
levitated rotor's command u holds the static load (gravity: 0.18-0.33 V on the bench), which the
LQGi's integrators already set; demodulated at a tone near DC it is a large spurious tone (the
IAFC's start-up kick, :func:`dc_block_corner_hz`).  A comparison law at the normalised gain
mu / sigma_max(G_k)^2 demodulates the static load at the tone too: its accumulators carry a tone
of amplitude mu |G_k^T u_0| / (2 sin(w / 2)) whose product with the regressors puts a constant in
r, which the LQGi's integrators (configuration 1) turn into a static offset of the rotor
(zoo-s0-001 at 445 Hz, static load 1.37 V a channel: y2, y4 +84, +157 um, max gap 161 um of a
200 um clearance, against 7 um for the LQGi alone; the bench at 500 Hz: +16, +18 um).  The
synchronous disturbance has no DC part, so verify runs them on the IAFC's blocker
(:func:`ambdesign.verify.afc_scenarios._params`).
The gradient needs X^T (the thesis prints X); see :mod:`ambdesign.afc.analysis`.

Everything runs in one compiled diagram (:mod:`ambdesign.sim.engine`); regressors are exogenous
signals computed from the angle profile, as the real-time target computes them from the encoder.
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np

from ..bench import experiments as ex
from ..detect.closedloop import apply
from ..lti import freqresp
from ..sim.engine import Diagram


def lqgi_with_r1(K0, Ki, L0, A, B, C, dt) -> ct.StateSpace:
    """Inputs [e = r - y, r1] -> u: the LQGi of eq. 6.3 with r1 entering the integrators."""
    n, p = A.shape[0], C.shape[0]
    Ac = np.block([[A - B @ K0 - L0 @ C, -B @ Ki], [np.zeros((p, n)), np.eye(p)]])
    Bc = np.block([[-L0, np.zeros((n, p))], [np.eye(p), np.eye(p)]])
    Cc = np.hstack([-K0, -Ki])
    return ct.ss(Ac, Bc, Cc, np.zeros((B.shape[1], 2 * p)), dt)


def closed_loop_r1(Kr1: ct.StateSpace, plant, rows: slice) -> ct.StateSpace:
    """r1 -> u (rows 0:4) or y (rows 4:8) of the plant (A, B, C, D) in closed loop with the LQGi
    that takes r1 at its integrators (eq. 6.3 with another plant than the observer's)."""
    A, B, C, D = (np.asarray(x, float) for x in plant)
    n = A.shape[0]
    Acl = np.block([[Kr1.A, -Kr1.B[:, :4] @ C], [B @ Kr1.C, A]])
    Bcl = np.vstack([Kr1.B[:, 4:], np.zeros((n, 4))])
    Ccl = np.vstack([np.hstack([Kr1.C, np.zeros((4, n))]), np.hstack([np.zeros((4, Kr1.nstates)), C])])[rows]
    return ct.ss(Acl, Bcl, Ccl, np.zeros((4, 4)), Kr1.dt)


def closed_loop_r2(Kr1: ct.StateSpace, plant, rows: slice) -> ct.StateSpace:
    """r2 -> u (the total plant input u_K + r2, rows 0:4) or y (rows 4:8) of the plant (A, B, C, D)
    in closed loop with the LQGi (its r1 input unused): eq. 6.4 with another plant than the observer's."""
    A, B, C, D = (np.asarray(x, float) for x in plant)
    n, m = A.shape[0], B.shape[1]
    Acl = np.block([[Kr1.A, -Kr1.B[:, :4] @ C], [B @ Kr1.C, A]])
    Bcl = np.vstack([np.zeros((Kr1.nstates, m)), B])
    Ccl = np.vstack([np.hstack([Kr1.C, np.zeros((4, n))]), np.hstack([np.zeros((4, Kr1.nstates)), C])])[rows]
    Dcl = np.vstack([np.eye(m), np.zeros((C.shape[0], m))])[rows]
    return ct.ss(Acl, Bcl, Ccl, Dcl, Kr1.dt)


def closed_loop(configuration: int, Kr1: ct.StateSpace, plant, rows: slice) -> ct.StateSpace:
    """G_ur1/G_yr1 (configuration 1) or G_ur2/G_yr2 (configuration 2) of ``plant`` with the LQGi."""
    return (closed_loop_r1 if configuration == 1 else closed_loop_r2)(Kr1, plant, rows)


def profile(segments: list[tuple[float, float, float]], dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Speed (Hz) and encoder angle (rad) from segments (duration_s, f_start_hz, f_end_hz), linear in each."""
    sp = []
    for dur, f0, f1 in segments:
        k = int(round(dur / dt))
        sp.append(np.linspace(f0, f1, k, endpoint=False))
    speed = np.concatenate(sp)
    angle = 2 * np.pi * np.concatenate([[0.0], np.cumsum(speed[:-1])]) * dt
    return speed, angle


@dataclass
class AFCParams:
    kind: str  # "none", "iafc", "pseudo_gradient", "gafc_mm", "gafc_fx", "gafc_regressor"
    mu: float = 0.0
    harmonics: tuple = (1,)
    d1: int = 0
    d2: int = 0
    F_R: ct.StateSpace | None = None
    G_model: ct.StateSpace | None = None  # G_ur1 of the identified model (GAFC)
    on_from: int = 0  # sample at which adaptation starts
    error: str = "u"  # the signal the AFC minimises: "u" (automation balancing) or "y" (imbalance compensation)
    configuration: int = 1  # 1: r1 at the LQGi integrators; 2: r2 at the plant input
    engage_hz: float = 0.0  # the AFC adapts and acts only while the measured speed is at least this
    F_L: ct.StateSpace | None = None  # Remark 4's error weighting of the comparison laws (None: I_n)
    dc_block_hz: float = 0.0  # the law adapts on H(z) e, H the DC blocker of this corner (0: on e itself)


#: The DC blocker's corner as a fraction of the lowest design speed (:func:`dc_block_corner_hz`).
DC_BLOCK_FRACTION = 0.05


def dc_block_corner_hz(speed_min_hz: float) -> float:
    """Corner of the IAFC's DC blocker: 1/20 of the design range's lowest speed (1 Hz on the bench).

    The rule and its reason.  The IAFC's law (6.17) demodulates its error at the tone phi; a
    constant part u_0 of the error (the static load the LQGi holds: gravity) accumulates in
    (a, b) as -mu u_0 (1 - e^{-j w t}) / (1 - e^{-j w}), i.e. a spurious tone in r of amplitude
    mu |u_0| / (2 sin(w / 2)) ~ mu |u_0| / w from the switch-on (w in rad/sample).  At w -> 0 it
    is unbounded: at standstill the IAFC is a second integrator at DC, and its objective (u -> 0)
    contradicts the LQGi's (y -> 0) under a static load, so the rotor is pulled to where the
    magnets' negative stiffness carries the load (bench: y4 +51 um at 2 Hz).  Engaging later only
    shrinks it as 1 / w (bench, adaptation from 20 Hz: 26 um).  The synchronous disturbance has no
    DC part, so the IAFC adapts on H(z) e with H = (1 - z^-1) / (1 - rho z^-1) (:func:`dc_block`):
    at the corner speed_min / 20 its phase lead at the lowest design speed is atan(1/20) = 2.9 deg
    and its gain -0.008 dB, far inside the IAFC's phase tolerance (Corollary 5: 90 deg), and the
    static load is forgotten in 1 / (2 pi f_c) = 0.16 s."""
    return DC_BLOCK_FRACTION * float(speed_min_hz)


def dc_block(corner_hz: float, dt: float, n: int = 4) -> ct.StateSpace:
    """The DC blocker H(z) = (1 - z^-1) / (1 - rho z^-1) I_n, rho = exp(-2 pi f_c dt): a zero at
    z = 1, unit gain at Nyquist; realised as s(t+1) = rho s(t) + (rho - 1) e(t), H e = s + e."""
    rho = float(np.exp(-2 * np.pi * corner_hz * dt))
    return ct.ss(rho * np.eye(n), (rho - 1) * np.eye(n), np.eye(n), np.eye(n), dt)


def dc_block_state(H: ct.StateSpace, e_dc: np.ndarray, history: np.ndarray | None = None) -> np.ndarray:
    """The blocker's state after a long constant input ``e_dc`` (it runs from the levitation on:
    H e_dc = 0), then, when given, the input ``history`` ((N, n), oldest first: the spin-up before
    a constant-speed run)."""
    x = np.linalg.solve(np.eye(H.nstates) - H.A, H.B @ np.asarray(e_dc, float))
    if history is not None and len(history):
        for e in np.asarray(history, float):
            x = H.A @ x + H.B @ e
    return x


def _lagged(x: np.ndarray, k: int) -> np.ndarray:
    if k <= 0:
        return x
    out = np.empty_like(x)
    out[:k] = x[0]
    out[k:] = x[:-k]
    return out


def run(sp, Kr1: ct.StateSpace, speed, angle, dt, substeps, noise_std_um, seed, x0, prm: AFCParams,
        log=("u", "y", "gap", "i")) -> dict:
    """The truth plant ``sp`` with the LQGi ``Kr1`` and the AFC of ``prm`` through the speed
    profile; ``x0`` from :func:`spinning_state` (its ``"u_dc"``, the levitated command, starts the
    IAFC's DC blocker in its steady state)."""
    n = len(speed)
    rng = np.random.default_rng(seed)
    d = Diagram(dt)
    d.exogenous("speed", speed)
    d.exogenous("angle", angle)
    d.exogenous("noise", noise_std_um * rng.standard_normal((n, 4)))
    d.constant("f_ext", np.zeros(4))
    d.spindle("plant", sp, substeps, dict(u="u", f="f_ext", noise="noise", speed_hz="speed", angle="angle"),
              dict(y="y", i="i", gap="gap"), x0=x0.get("plant"))
    d.gain("err", -np.eye(4), ["y"], ["e"])
    at_input = prm.kind != "none" and prm.configuration == 2
    if at_input:  # configuration 2: u = u_K + r2, the observer sees u_K only
        d.constant("r1", np.zeros(4))
        d.lti("K", Kr1, ["e", "r1"], ["u_K"], x0=x0.get("K"))
        d.gain("u_sum", np.hstack([np.eye(4), np.eye(4)]), ["u_K", "r2"], ["u"])
    else:
        d.lti("K", Kr1, ["e", "r1"], ["u"], x0=x0.get("K"))
    r_out = "r2" if at_input else "r1"
    on = (np.arange(n) >= prm.on_from).astype(float)
    engaged = (np.asarray(speed) >= prm.engage_hz).astype(float)
    on = on * engaged
    if prm.kind == "none":
        d.constant("r1", np.zeros(4))
    else:
        # the blocker's input before the run: the levitated command (objective u; y is held at 0 by the LQGi), then u
        # while the rotor was brought to speed
        e_dc = (x0.get("u_dc"), x0.get("u_settle")) if prm.error == "u" else (None, None)
        add_afc(d, prm, speed, angle, dt, on, engaged, r_out, *e_dc)
    res = d.run(n, log=list(log))
    out = {k: res[k] for k in log}
    # a diverged run (an unstable AFC) is recorded, not crashed on: flagged, and clipped finite
    out["diverged"] = not all(np.all(np.isfinite(v)) and np.abs(v).max(initial=0.0) < 1e30 for v in out.values())
    for k in log:
        out[k] = np.clip(np.nan_to_num(out[k], nan=1e30, posinf=1e30, neginf=-1e30), -1e30, 1e30)
    return out


def add_afc(d: Diagram, prm: AFCParams, speed: np.ndarray, angle: np.ndarray, dt: float, on: np.ndarray,
            engaged: np.ndarray, r_out: str, e_dc: np.ndarray | None = None,
            e_history: np.ndarray | None = None) -> None:
    """The AFC of ``prm`` as blocks of the diagram ``d``: it reads the signal ``prm.error`` (4) and
    writes ``r_out`` (4); ``on`` (n,) gates the adaptation, ``engaged`` (n,) the output.  The laws
    as the thesis prints them (module docstring); with Remark 4's weighting ``prm.F_L`` the
    comparison laws read e_f = F_L e and use the model F_L G_hat (the pseudo-gradient then is the
    matrix-multiplication form with G_hat = I, Phi = F_L^H).  With ``prm.dc_block_hz`` > 0 a law
    adapts on the DC-blocked error (:func:`dc_block_corner_hz`; a comparison law's weighting F_L
    after the blocker), its blocker started at the steady state of the constant error ``e_dc``
    (zeros when None) followed by ``e_history`` (:func:`dc_block_state`)."""
    n = len(speed)
    kind, G_model, err = prm.kind, prm.G_model, prm.error
    if prm.dc_block_hz > 0:
        H = dc_block(prm.dc_block_hz, dt)
        d.lti("dc_block", H, [err], ["e_dcb"], x0=dc_block_state(H, np.zeros(4) if e_dc is None else e_dc, e_history),
              realise="as_is")
        err = "e_dcb"
    if prm.F_L is not None and kind != "iafc":
        d.lti("F_L", prm.F_L, [err], ["e_f"])
        err = "e_f"
        if kind == "pseudo_gradient":
            kind, G_model = "gafc_mm", prm.F_L
        else:
            G_model = prm.F_L * G_model
    outs = []
    for k, h in enumerate(prm.harmonics):
        ph = h * angle
        if kind in ("iafc", "pseudo_gradient", "gafc_regressor"):
            # (6.17) with d2; the pseudo-gradient (6.10) and the GAFC of (6.13) adapt with d2 = 0
            ph_lag = h * _lagged(angle, prm.d2 if kind == "iafc" else 0)
            sa, ca = np.sin(ph_lag) * on, np.cos(ph_lag) * on
            d.exogenous(f"sa{k}", np.repeat(sa[:, None], 4, axis=1))
            d.exogenous(f"ca{k}", np.repeat(ca[:, None], 4, axis=1))
            d.product(f"pa{k}", err, f"sa{k}", f"pa{k}_o")
            d.product(f"pb{k}", err, f"ca{k}", f"pb{k}_o")
            for nm in ("a", "b"):
                d.lti(f"acc_{nm}{k}", (np.eye(4), -prm.mu * np.eye(4), np.eye(4), np.zeros((4, 4))),
                      [f"p{nm}{k}_o"], [f"{nm}{k}"], realise="as_is")
            ph_adv = ph + h * 2 * np.pi * speed * prm.d1 * dt if kind == "iafc" else ph
        else:
            Xa, Xb = _gafc_regressor_matrices(kind, G_model, ph, h * speed, dt, on)
            # xa[4i + j] = Xa[j, i]: (X^T u)_i = sum_j X[j, i] u_j
            d.exogenous(f"xa{k}", Xa.transpose(0, 2, 1).reshape(n, 16))
            d.exogenous(f"xb{k}", Xb.transpose(0, 2, 1).reshape(n, 16))
            rep = np.kron(np.ones((4, 1)), np.eye(4))  # u_rep[4i + j] = u_j
            d.gain(f"urep{k}", rep, [err], [f"urep{k}_o"])
            summ = np.kron(np.eye(4), np.ones((1, 4)))
            for nm in ("a", "b"):
                d.product(f"p{nm}{k}", f"urep{k}_o", f"x{nm}{k}", f"p{nm}{k}_o")
                d.lti(f"acc_{nm}{k}", (np.eye(4), -prm.mu * summ, np.eye(4), np.zeros((4, 16))),
                      [f"p{nm}{k}_o"], [f"{nm}{k}"], realise="as_is")
            ph_adv = ph
        if kind == "gafc_regressor":
            # (6.13): r = a_bar sin + b_bar cos, a_bar = Re(G^T) a + Im(G^T) b, b_bar = Re(G^T) b - Im(G^T) a,
            # i.e. r = (Re G^T sin - Im G^T cos) a + (Im G^T sin + Re G^T cos) b
            Re, Im = _tone_response(G_model, h * speed, dt)
            ReT, ImT = Re.transpose(0, 2, 1), Im.transpose(0, 2, 1)
            s_, c_ = (np.sin(ph) * engaged)[:, None, None], (np.cos(ph) * engaged)[:, None, None]
            rep = np.kron(np.ones((4, 1)), np.eye(4))  # a_rep[4i + j] = a_j
            summ = np.kron(np.eye(4), np.ones((1, 4)))
            for nm, Y in (("a", ReT * s_ - ImT * c_), ("b", ImT * s_ + ReT * c_)):
                d.exogenous(f"y{nm}{k}", Y.reshape(n, 16))  # y[4i + j] = Y[i, j]
                d.gain(f"{nm}rep{k}", rep, [f"{nm}{k}"], [f"{nm}rep{k}_o"])
                d.product(f"q{nm}{k}", f"{nm}rep{k}_o", f"y{nm}{k}", f"q{nm}{k}_p")
                d.gain(f"q{nm}s{k}", summ, [f"q{nm}{k}_p"], [f"q{nm}{k}_o"])
        else:
            d.exogenous(f"ra{k}", np.repeat((np.sin(ph_adv) * engaged)[:, None], 4, axis=1))
            d.exogenous(f"rb{k}", np.repeat((np.cos(ph_adv) * engaged)[:, None], 4, axis=1))
            d.product(f"qa{k}", f"a{k}", f"ra{k}", f"qa{k}_o")
            d.product(f"qb{k}", f"b{k}", f"rb{k}", f"qb{k}_o")
        outs += [f"qa{k}_o", f"qb{k}_o"]
    d.gain("rsum", np.hstack([np.eye(4)] * len(outs)), outs, ["r_afc"])
    if kind == "iafc":
        d.lti("F_R", prm.F_R, ["r_afc"], [r_out])
    else:
        d.gain("r_id", np.eye(4), ["r_afc"], [r_out])


def _tone_response(G: ct.StateSpace, f_tone_hz: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Re and Im of G(e^{j 2 pi f dt}) at each sample's tone frequency: the look-up table (801
    frequencies up to just above the largest) interpolated linearly, as a real-time target would."""
    n = len(f_tone_hz)
    grid = np.linspace(0.0, max(float(f_tone_hz.max()), 1.0) * 1.001 + 1.0, 801)
    Gg = freqresp(G, grid, dt)  # (801, 4, 4)
    Re = np.empty((n, 4, 4))
    Im = np.empty((n, 4, 4))
    for i in range(4):
        for j in range(4):
            Re[:, i, j] = np.interp(f_tone_hz, grid, Gg[:, i, j].real)
            Im[:, i, j] = np.interp(f_tone_hz, grid, Gg[:, i, j].imag)
    return Re, Im


def _gafc_regressor_matrices(kind: str, G: ct.StateSpace, ph: np.ndarray, f_tone_hz: np.ndarray, dt: float,
                             on: np.ndarray):
    """X_a, X_b of the module docstring, zero before activation; the filtered-X form filters the
    regressors from the activation on (its start-up transient is part of Fig. 6.15)."""
    n = len(ph)
    if kind == "gafc_mm":
        Re, Im = _tone_response(G, f_tone_hz, dt)
        s, c = np.sin(ph)[:, None, None], np.cos(ph)[:, None, None]
        g = on[:, None, None]
        return (Re * s + Im * c) * g, (Re * c - Im * s) * g
    if kind == "gafc_fx":
        Xa = np.empty((n, 4, 4))
        Xb = np.empty((n, 4, 4))
        for j in range(4):
            inp = np.zeros((n, 4))
            inp[:, j] = np.sin(ph) * on
            Xa[:, :, j] = apply(G, inp)
            inp[:, j] = np.cos(ph) * on
            Xb[:, :, j] = apply(G, inp)
        return Xa, Xb
    raise ValueError(f"unknown AFC kind {kind!r}")


def spinning_state(sp, K: ct.StateSpace, dt, substeps, speed_hz: float, settle_s: float) -> dict:
    """Levitated with the LQGi at standstill, then held at ``speed_hz`` for ``settle_s``; with
    ``"u_dc"``, the levitated command at standstill (the static load the LQGi holds; the IAFC's DC
    blocker has run on it since the lift-off) and, spinning, ``"u_settle"``, the command while the
    rotor was held at speed (the blocker's input since)."""
    x0 = ex.levitated_state(sp, K, dt, substeps, 0.5)
    u_dc = np.asarray(K.C @ x0["K"], float).ravel()  # K has no feedthrough (a strictly proper LQGi)
    if speed_hz == 0:
        return dict(x0, u_dc=u_dc)
    n = int(round(settle_s / dt))
    rec = ex.truth_loop(sp, K, dt, substeps, n, speed_hz=speed_hz, x0=x0)
    return dict(rec.final, u_dc=u_dc, u_settle=rec.u)


def synchronous(x: np.ndarray, angle: np.ndarray, h: int, sl: slice) -> np.ndarray:
    """Amplitude of the h-th harmonic of the encoder angle in each column over ``sl``
    (single-bin DFT along the measured phase, exact for a steady tone)."""
    ph = np.exp(-1j * h * angle[sl])
    return 2 * np.abs((x[sl] * ph[:, None]).mean(axis=0))


def synchronous_fit(x: np.ndarray, angle: np.ndarray, h: int, sl: slice, harmonics: int = 2) -> np.ndarray:
    """Amplitude of the h-th harmonic of the encoder angle in each column over ``sl`` by a
    least-squares fit of [1, cos k theta, sin k theta], k = 1 .. ``harmonics``, along the measured
    phase: :func:`synchronous` with the constant and the other harmonics fitted, not leaked.

    Why.  The single-bin DFT of :func:`synchronous` is exact only over whole periods; a constant c
    over P periods reads as 2 |c| |sin(pi P)| / (pi P) of 1x.  The gafc_realisations hold (1.05 to
    2 s) is 422.75 periods at 445 Hz: zoo-s0-001's static load (1.37 V a channel) read as 1.5e-3 V
    of 1x, 47 dB under the LQGi's 0.32 V, and the GAFC's measured hold reduction was that floor
    (41.0 dB; 32.7 dB over 1.5 to 2 s, 222.5 periods).  Over whole periods (the bench's 500 Hz) the
    regressors are orthogonal and the fit is the DFT.

    Returns
    -------
    (m,) array
    """
    if not 1 <= h <= harmonics:
        raise ValueError(f"harmonic {h} must be among the fitted 1..{harmonics}")
    ph = np.asarray(angle[sl], float)
    cols = [np.ones_like(ph)]
    for k in range(1, harmonics + 1):
        cols += [np.cos(k * ph), np.sin(k * ph)]
    coef = np.linalg.lstsq(np.stack(cols, axis=1), np.asarray(x[sl], float), rcond=None)[0]
    return np.hypot(coef[2 * h - 1], coef[2 * h])


def synchronous_track(x: np.ndarray, angle: np.ndarray, h: int, win: int) -> np.ndarray:
    """Sliding (window ``win``) amplitude of the h-th harmonic: the spectrogram ridge along the
    measured speed, one value per window (non-overlapping), per column."""
    n = (len(x) // win) * win
    z = x[:n] * np.exp(-1j * h * angle[:n])[:, None]
    return 2 * np.abs(z.reshape(-1, win, x.shape[1]).mean(axis=1))


def synchronous_track_dc(x: np.ndarray, angle: np.ndarray, h: int, win: int) -> np.ndarray:
    """Like :func:`synchronous_track`, but the amplitude of the h-th harmonic from a least-squares
    fit of [1, cos(h theta), sin(h theta)] in each window: the constant part of x (the static load
    of u) is fitted, not leaked into the harmonic.

    The single-bin DFT of :func:`synchronous_track` is exact only over whole periods: a constant
    c over a window of P periods reads as 2 |c| |sin(pi P)| / (pi P) (for P >> 1 / win), e.g.
    0.43 |c| at P = 1.4 (27.5 Hz in 50 ms): on the bench's ramps the levitated command's 0.52 V
    (norm of the four channels) then dominates the 1x track below ~150 Hz.  Windows where the
    three regressors are not independent (the rotor at rest) give the minimum-norm fit."""
    n = (len(x) // win) * win
    ph = h * np.asarray(angle[:n], float).reshape(-1, win)
    R = np.stack([np.ones_like(ph), np.cos(ph), np.sin(ph)], axis=2)  # (W, win, 3)
    X = np.asarray(x[:n], float).reshape(-1, win, x.shape[1])  # (W, win, m)
    coef = np.linalg.pinv(R) @ X  # (W, 3, m)
    return np.hypot(coef[:, 1, :], coef[:, 2, :])


#: Length of the decay runs' envelope window in periods of the tone (:func:`synchronous_envelope`).
DECAY_WINDOW_PERIODS = 8


def synchronous_envelope(x: np.ndarray, angle: np.ndarray, h: int, win: int, stride: int,
                         harmonics: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """The h-th encoder harmonic's amplitude of ``x`` (n, m) in windows of ``win`` samples started
    every ``stride`` samples: a Blackman-weighted least-squares fit of [1, cos k theta, sin k theta],
    k = 1 .. ``harmonics``, along the measured angle.

    Why not :func:`synchronous_track`.  Its one-period window is exact only when a period is a whole
    number of samples (the bench: 500 Hz at 10 kHz, 20 samples).  At 755 Hz (13.25 samples) the
    13-sample DFT reads the static load of u (1.47 V, the norm of the four channels) as 0.056 V of 1x,
    13 % of the IAFC's starting error, and the decay never reaches 10 % (zoo-s0-000); fitting the
    constant and the 2x (runout) removes that floor, but a window of one period passes anything within
    about one speed of the tone: a lightly damped loop mode of the model at speed (zoo-s0-000: 1017 Hz,
    |p| = 0.9967, 0.4 % AFC participation) excited by the switch-on then reads as 1x below 0.3 % of
    the start and halves the fitted rate.  The Blackman taper over ``win`` samples passes the tone's
    neighbourhood (main lobe +-3 / win cycles per sample: +-3/8 of the speed for 8 periods) and
    attenuates the rest by at least 58 dB; the constant and the harmonics are fitted, not leaked.

    A finite window does not bias a decay rate: a mode c p^t e^{j phi t} in x gives, in every window
    that lies wholly after the switch-on, c' p^t with the same p (the window's sum is a fixed factor),
    so the envelope of windows wholly after the switch-on has the loop's rates exactly.

    Returns
    -------
    centres : (W,) array
        Centre of each window (samples from the start of ``x``, fractional).
    amplitude : (W, m) array
    """
    if not 1 <= h <= harmonics:
        raise ValueError(f"harmonic {h} must be among the fitted 1..{harmonics}")
    x = np.asarray(x, float)
    starts = np.arange(0, len(x) - win + 1, stride)
    idx = starts[:, None] + np.arange(win)[None, :]
    ph = np.asarray(angle, float)[idx]  # (W, win)
    cols = [np.ones_like(ph)]
    for k in range(1, harmonics + 1):
        cols += [np.cos(k * ph), np.sin(k * ph)]
    sw = np.sqrt(np.blackman(win + 2)[1:-1])[None, :, None]  # the taper without its zero end points
    R = np.stack(cols, axis=2) * sw  # (W, win, 2H + 1)
    coef = np.linalg.pinv(R) @ (x[idx] * sw)  # (W, 2H + 1, m)
    return starts + 0.5 * (win - 1), np.hypot(coef[:, 2 * h - 1, :], coef[:, 2 * h, :])
