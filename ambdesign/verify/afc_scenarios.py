"""Unbalance scenarios (thesis ch. 6.4, Figs. 6.15-6.22): the truth plant spun through a speed
profile with unbalance and runout (second harmonics included), output noise 0.5 um, LQGi alone
against the AFCs of ``afc.h5``.

Measures.  The synchronous control effort is the amplitude of the h-th encoder harmonic of u,
taken along the measured phase over the hold, fitted jointly with the constant and the other
harmonic (:func:`ambdesign.afc.sim.synchronous_fit`: the PSD line at constant speed, exact for a
steady tone over any number of periods), and its vector norm over the four channels; during
ramps the same in 50 ms windows (the spectrogram ridge), fitted jointly with the window's constant (the static load of u, which a window of a
fractional number of periods would otherwise read as 1x).  Reductions are in dB against LQGi alone with the same noise.  The transmitted force
proxy is the synchronous coil force k_i i.  The decay run switches the IAFC on at constant speed
(noise-free, see ``_decay``) and fits the envelope's exponential rate between 10 % and 0.1 % of
its start (the 1x before the switch-on; the envelope of 8-period windows wholly after it, the
constant and 2x fitted out: :func:`decay_envelope`), per sample, against the decay predicted at that speed: with the model identified at that speed where
there is one, else with the loop's value at the tone from the sweep FRD where the sweep covers the
speed, else with the standstill model (``decay.prediction_source`` 1, 2, 0; :func:`decay_prediction_source`).

Every law, the comparison laws included, adapts on the error through the IAFC's DC blocker
(:func:`_params`, :mod:`ambdesign.afc.sim`), and a constant-speed run continues the encoder angle
of the rotor held at speed before it (:func:`settled_angle`).
"""

from __future__ import annotations

import control as ct
import numpy as np

from ..afc.analysis import (afc_matrices, afc_modes, dominant_poles_by_speed, error_weight, iafc_matrices, law_gain_limit,
                            law_loop_radius, law_poles_by_speed, law_product, loop_matrix, normalised_mu,
                            theorem3_margin_by_speed)
from ..afc.design import frd_loop_at_speed
from ..afc.sim import (DECAY_WINDOW_PERIODS, AFCParams, closed_loop, dc_block, dc_block_corner_hz, profile, run,
                       spinning_state, synchronous_envelope, synchronous_fit, synchronous_track_dc)
from ..artefacts import metric_or_na
from ..lti import freqresp
from .result import Gate, ScenarioResult


class AFCDesign:
    def __init__(self, art):
        """``art``: the :class:`ambdesign.artefacts.AFCArtefact`."""
        self.Kr1 = art.lqgi_r1.to_control()
        self.F_R = art.F_R.to_control()
        self.configuration = int(art.configuration)
        if self.configuration not in art.G_ur:
            raise KeyError(f"{art.path}: no G_ur{self.configuration} for configuration {self.configuration}")
        self.G = art.G_ur[self.configuration].to_control()
        m = art.metrics
        self.d, self.d1, self.d2 = int(m["delay"]), int(m["d1"]), int(m["d2"])
        self.mu, self.mu_double = float(m["mu"]), float(m["mu_double"])
        self.objective = str(art.objective)  # the signal the AFC minimises
        self.speed_model_hz = float(m.get("speed_model_hz", np.nan))  # NaN: no model identified at speed
        self.p_at_speed_model = float(m.get("p_predicted_at_speed_model", np.nan))
        # the loop with the model at speed closest to the spinning record (afc.h5's G_ur_at_speed; None for an
        # older afc.h5, which has the dominant pole of the reduced model's loop only), and how close it is
        G_v = getattr(art, "G_ur_at_speed", None)
        self.G_at_speed = G_v.to_control() if G_v is not None else None
        self.at_speed_loop_model = ("arx_realisation_at_speed" if _number(m.get("at_speed_loop_full_realisation")) == 1
                                    else "model_at_speed")
        self.at_speed_loop_record_error = _number(m.get("at_speed_loop_record_error"))
        self.at_speed_record_noise = _number(m.get("at_speed_record_noise"))
        self.engage_hz = float(m.get("engage_speed_hz", 0.0))
        # the IAFC adapts on the DC-blocked error (the start-up kick, ambdesign.afc.sim.dc_block_corner_hz)
        self.dc_block_hz = design_dc_block_hz(m)
        self.F_L = error_weight_from_metrics(m, self.G.dt)
        # the loop from the sweep FRD (afc.h5 curves frd_hz, G_frd_re/im; None for an older afc.h5)
        cv = art.curves or {}
        self.frd = ((np.asarray(cv["frd_hz"], float), np.asarray(cv["G_frd_re"]) + 1j * np.asarray(cv["G_frd_im"]))
                    if "frd_hz" in cv else None)
        # the normalised GAFC's gain rule (normalised_gain): the stage's gain margin, and the GAFC's gain limit
        # on the whole loop with the model identified at speed_model_hz (NaN: an older afc.h5, or no such model)
        self.gain_margin = float(m.get("gain_margin", 2.0))
        self.gafc_mu_bar_at_speed_model = float(m.get("gafc_normalised_mu_bar_at_speed_model", np.nan))
        self._gains = {}
        self._predictions = {}  # law_switch_on_error's results: the GAFC forms share Gamma Phi, gain and record

    def at_speed_model(self, f_hz: float) -> bool:
        """True when ``f_hz`` is the speed of the model identified at speed."""
        return bool(abs(self.speed_model_hz - f_hz) < 1e-9)


def _number(v) -> float:
    """A metric as a float, NaN where it is absent or not applicable (None)."""
    return np.nan if v is None else float(v)


def design_dc_block_hz(m: dict) -> float:
    """The IAFC's DC-blocker corner (Hz) as the afc stage recorded it (``iafc_dc_block_hz``); for an
    afc.h5 written before it was recorded, the same rule on its ``speed_min_hz``
    (:func:`ambdesign.afc.sim.dc_block_corner_hz`)."""
    if "iafc_dc_block_hz" in m:
        return float(m["iafc_dc_block_hz"])
    return dc_block_corner_hz(float(m["speed_min_hz"]))


def error_weight_from_metrics(m: dict, dt: float):
    """Remark 4's F_L as the afc stage recorded it (``error_weight_gain_1..4``, ``error_weight_lowpass_hz``);
    None (I_n) when absent or the identity."""
    if "error_weight_gain_1" not in m:
        return None
    lp = m.get("error_weight_lowpass_hz")
    lp = None if lp is None or not np.isfinite(float(lp)) else float(lp)
    return error_weight([float(m[f"error_weight_gain_{i}"]) for i in range(1, 5)], lp, dt)


def _params(kind: str, des: AFCDesign, f_hz: float, on_from: int) -> AFCParams:
    if kind == "iafc":
        return AFCParams("iafc", des.mu, (1,), des.d1, des.d2, des.F_R, None, on_from, des.objective, des.configuration,
                         des.engage_hz, dc_block_hz=des.dc_block_hz)
    if kind == "iafc_double":
        return AFCParams("iafc", des.mu_double, (1, 2), des.d1, des.d2, des.F_R, None, on_from, des.objective,
                         des.configuration, des.engage_hz, dc_block_hz=des.dc_block_hz)
    base = kind.replace("_normalised", "")
    mu = des.mu
    F_L = getattr(des, "F_L", None)
    if kind.endswith("_normalised"):
        mu = normalised_gain(kind, des, f_hz)["mu"]
    # on the IAFC's DC-blocked error (ambdesign.afc.sim: at the normalised gain the static load demodulated at the
    # tone put a constant in r, a static offset of the rotor: zoo-s0-001, 157 um of a 200 um clearance)
    return AFCParams(base, mu, (1,), 0, 0, None, des.G, on_from, des.objective, des.configuration, des.engage_hz, F_L,
                     dc_block_hz=des.dc_block_hz)


def normalised_gain(kind: str, des: AFCDesign, f_hz: float) -> dict:
    """The gain of a normalised comparison law at the scenario speed: the normalised gradient
    mu / sigma_max(F_L G_k)^2 (mu the IAFC's); for the GAFC at most mu_bar / gain_margin, mu_bar the smallest
    gain at which the whole loop (every pole, :func:`ambdesign.afc.analysis.law_loop_radius`) with
    the standstill model, and at the speed of the model identified at speed with that model
    (``afc.h5``'s ``gafc_normalised_mu_bar_at_speed_model``), reaches the unit circle; the margin is
    the IAFC's (``gain_margin``).

    The rule and its reason.  The normalisation sets the AFC modes' rates (their poles move as
    1 - (mu / 2) lambda(G_k G_k^H), Theorem 3's proof), but the law also has gain away from the tone,
    mu |G| / |z - e^{jw}|, which can drive a mode of the loop itself unstable.  zoo-s0-000 at 755 Hz:
    at the normalised gain every AFC pole is inside (0.9924 with the standstill model, the model at
    speed and the truth alike), yet the whole loop with the model identified at 755 Hz has a pole at
    53 Hz with |p| = 1.0037 (the truth: 1.0031 at 54 Hz) and the run diverged (touchdown); mu_bar
    there is 0.60 of the normalised gain, so the rule takes 0.30 of it.  On the bench (500 Hz) mu_bar
    is 3.1 times the normalised gain: the rule keeps it.  Only rig-visible loops are used.  The
    pseudo-gradient keeps the normalised gradient: it violates Theorem 3 on the bench (min Re
    lambda(G_k) < 0 at 500 Hz), no gain is stable, and it is run to show that it diverges.

    Returns
    -------
    dict
        ``mu`` (the gain), ``mu_normalised``, ``mu_bar`` (inf: none found up to 20 times the
        normalised gain), ``limited`` (1.0 when the limit set the gain).
    """
    key = (kind, float(f_hz))
    if key in des._gains:
        return des._gains[key]
    F_L = getattr(des, "F_L", None)
    mu_n = normalised_mu(des.G, des.mu, f_hz, F_L)
    if comparison_law(kind) != "gafc":  # the pseudo-gradient keeps the normalised gradient: it is run to show
        out = {"mu": mu_n, "mu_normalised": mu_n, "mu_bar": np.nan, "limited": 0.0}  # Theorem 3 violated (diverges)
        des._gains[key] = out
        return out
    mu_bar = law_gain_limit([des.G], "gafc", mu_n, f_hz, des.G.dt, G_hat=des.G, F_L=F_L)
    if des.at_speed_model(f_hz) and np.isfinite(des.gafc_mu_bar_at_speed_model):
        mu_bar = min(mu_bar, des.gafc_mu_bar_at_speed_model)
    mu = min(mu_n, mu_bar / des.gain_margin)
    out = {"mu": mu, "mu_normalised": mu_n, "mu_bar": mu_bar, "limited": float(mu < mu_n)}
    des._gains[key] = out
    return out


def comparison_law(kind: str) -> str | None:
    """The law of Theorem 3 a run kind realises: "gafc" (every GAFC form: Gamma Phi = G^H),
    "pseudo_gradient", or None for the IAFC (its own decay check)."""
    if kind.startswith("gafc"):
        return "gafc"
    if kind.startswith("pseudo_gradient"):
        return "pseudo_gradient"
    return None


def predicted(kind: str, des: AFCDesign, sc, f_hz: float, on_from: int) -> dict:
    """Theorem 3's prediction for a comparison-law run, with the loop the design model gives
    (G_ur of afc.h5, F_L G with Remark 4's weighting): the exact dominant and fastest AFC poles
    of (6.9) at the scenario speed (profile constant) or the worst over the engaged ramp speeds
    (frozen time, ``engage_hz`` or 1 Hz up to speed_hz), and the Theorem 3 margin (5.25) there.

    The law adapts on H e, H the DC blocker of its error (:func:`_params`).  The whole loop's
    radius is that of H G (Gamma Phi = G^H): the blocker's pole rho = exp(-2 pi f_c dt) is one of
    its poles.  The AFC modes and the margin are those of G: at the tone H is 1 within
    (f_c / f)^2 / 2 in gain and atan(f_c / f) in phase (6e-6 and 0.2 deg at 200 Hz with the zoo's
    1 Hz corner), and on H G the real pole rho, near the AFC modes of a small gain, was read as
    one of them (the IAFC-gain GAFC's fastest 0.99937 = rho at 755 Hz)."""
    prm = _params(kind, des, f_hz, on_from)
    law = comparison_law(kind)
    speeds = [f_hz] if sc.profile == "constant" else np.geomspace(max(des.engage_hz, 1.0), f_hz, 16)
    F_L = getattr(des, "F_L", None)
    HG = dc_block(prm.dc_block_hz, des.G.dt) * des.G if prm.dc_block_hz > 0 else des.G
    p = law_poles_by_speed(des.G, law, prm.mu, speeds, des.G.dt, F_L=F_L, fastest=True)
    margin = theorem3_margin_by_speed(des.G, law, speeds, des.G.dt, F_L=F_L)
    # every pole of the loop, not only the AFC modes (normalised_gain); at the speed of the model identified at
    # speed, the GAFC's limit on that model's loop too
    p_loop = max(law_loop_radius(HG, law, prm.mu, s, des.G.dt, G_hat=des.G, F_L=F_L) for s in speeds)
    at_speed_ok = not (law == "gafc" and sc.profile == "constant" and des.at_speed_model(f_hz)
                       and prm.mu >= getattr(des, "gafc_mu_bar_at_speed_model", np.nan))
    return {"p_dominant": float(p[:, 0].max()), "p_fastest": float(p[:, 1].min()), "theorem3_margin": float(margin.min()),
            "p_loop": float(p_loop), "stable": bool(p[:, 0].max() < 1.0 and p_loop < 1.0 and at_speed_ok)}


def measured_rate(env: np.ndarray, win: int, hi: float = 0.1, lo: float = 1e-3, *, t: np.ndarray | None = None,
                  a0: float | None = None) -> float:
    """Decay rate (1/sample) of an envelope (one value per window of ``win`` samples) from its
    first fall below ``hi`` to its first fall below ``lo`` of the start (or three times its floor,
    the median of its last quarter, where that is higher), by a least-squares fit of its
    logarithm; NaN when the floor is above hi / 2 or it never gets there.

    With ``t`` (the windows' times, samples) and ``a0`` (the start, measured before the switch-on:
    :func:`decay_envelope`) the fit runs over ``t`` from the first window below ``hi a0``, which
    may be the first."""
    if t is not None:
        return _rate_from_start(np.asarray(t, float), np.asarray(env, float), float(a0), hi, lo)
    a0 = env[0]
    low = max(lo * a0, 3.0 * float(np.median(env[3 * len(env) // 4:])))
    if low >= 0.5 * hi * a0:
        return np.nan
    k1 = int(np.argmax(env < hi * a0))
    k2 = int(np.argmax(env < low))
    if k1 == 0 or k2 < k1:
        return np.nan
    tt = (np.arange(k1 - 1, k2 + 1) + 0.5) * win
    return float(-np.polyfit(tt, np.log(env[k1 - 1:k2 + 1]), 1)[0])


def _rate_from_start(t: np.ndarray, env: np.ndarray, a0: float, hi: float, lo: float) -> float:
    """:func:`measured_rate` on windows at times ``t`` against a start ``a0`` measured before them."""
    low = max(lo * a0, 3.0 * float(np.median(env[3 * len(env) // 4:])))
    if low >= 0.5 * hi * a0 or not np.any(env < hi * a0) or not np.any(env < low):
        return np.nan
    k1 = int(np.argmax(env < hi * a0))
    k2 = int(np.argmax(env < low))
    if k2 < k1 + 2:
        return np.nan
    return float(-np.polyfit(t[k1:k2 + 1], np.log(env[k1:k2 + 1]), 1)[0])


def decay_window(f: float, dt: float) -> tuple[int, int]:
    """(window, stride) in samples of the decay runs' envelope at the speed ``f`` (Hz):
    ``DECAY_WINDOW_PERIODS`` periods, one value per period (:func:`decay_envelope`)."""
    return max(int(round(DECAY_WINDOW_PERIODS / (f * dt))), 3), max(int(round(1.0 / (f * dt))), 1)


def decay_envelope(x: np.ndarray, angle: np.ndarray, f: float, dt: float, on: int) -> tuple[np.ndarray, np.ndarray, float]:
    """The 1x envelope of a switch-on run (:func:`ambdesign.afc.sim.synchronous_envelope`, the norm over
    the channels): (t, env, a0), ``t`` the centres (samples after the switch-on ``on``) of the windows
    that lie wholly after it, ``env`` their values, ``a0`` the value of the last window wholly before
    it (the LQGi's steady 1x error: the start the thresholds 10 % and 0.1 % refer to).

    Raises
    ------
    ValueError
        When no whole window precedes the switch-on.
    """
    win, stride = decay_window(f, dt)
    c, amp = synchronous_envelope(x, angle, 1, win, stride)
    env = np.linalg.norm(amp, axis=1)
    start = c - 0.5 * (win - 1)
    pre, post = start + win <= on, start >= on
    if not np.any(pre):
        raise ValueError(f"decay run: no {win}-sample window before the switch-on at sample {on}")
    return c[post] - on, env[post], float(env[pre][-1])


def switch_on_1x(x: np.ndarray, angle: np.ndarray, on: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The 1x of ``x`` before the switch-on ``on``: a least-squares fit of the constant, 1x and 2x
    over ``x[:on]`` along ``angle``; (e_d (n, 4), its phasor D with e_d = Re(D e^{j theta}))."""
    ph = np.asarray(angle[:on], float)
    R = np.stack([np.ones_like(ph), np.cos(ph), np.sin(ph), np.cos(2 * ph), np.sin(2 * ph)], axis=1)
    coef = np.linalg.lstsq(R, np.asarray(x[:on], float), rcond=None)[0]
    th = np.asarray(angle[:n], float)
    e_d = np.cos(th)[:, None] * coef[1][None, :] + np.sin(th)[:, None] * coef[2][None, :]
    return e_d, coef[1] - 1j * coef[2]


def law_switch_on_error(kind: str, des: AFCDesign, f: float, x: np.ndarray, angle: np.ndarray, on: int, n: int,
                        mu: float | None = None, loop: ct.StateSpace | None = None) -> np.ndarray:
    """Lemma 1's (5.18) prediction of a comparison-law run switched on at constant speed: the error
    e = G r + e_d of the design model's loop (G_ur of afc.h5; with Remark 4's F_L the law adapts on
    F_L e) under the real-sine law of (6.9) with the run's Gamma Phi (:func:`law_product`: G^H for
    every GAFC form), on from sample ``on``, with e_d the 1x of ``x`` fitted over the record before
    the switch-on (the constant and 2x fitted out: the rig's own measurement of the synchronous error
    the law starts from).  Every mode of the loop is kept: these are the modes the switch-on actually
    excites, in the proportions the direction of e_d over the four channels gives them.

    Why the direction matters.  Theorem 3's proof (5.34, 5.35): the GAFC's AFC modes move as
    e^{jw} (1 - (mu / 2) sigma_l^2), one per left singular direction of G_k, so the component of e_d
    along a weak direction decays at mu sigma_min^2 / 2 per sample whatever the law's gain (up to
    its limit mu_bar).  zoo-s0-001 at 445 Hz: sigma(G_k) = 1.7e-3 .. 2.4e-5, at the normalised gain
    the rates are 1.1e-2 .. 2.2e-6 per sample, and 74 % of the 1x error lies along the weakest
    direction: over the hold (0.95 s) it falls by 0.2 dB, and the predicted hold reduction is 2.9 dB
    (the run: 2.84 dB).

    Parameters
    ----------
    kind : str
        The run (a GAFC form or the pseudo-gradient, :func:`comparison_law`).
    x : (N, 4) array
        The run's minimised signal; only ``x[:on]`` is read.
    angle : (N,) array
        The encoder angle (rad).
    on, n : int
        The switch-on sample and the length of the prediction (n <= N).
    mu : float, optional
        The gain (default the run's, :func:`_params`).
    loop : control.StateSpace, optional
        The loop the law drives (default the design model G; the truth's at speed for the labelled
        truth check of :func:`law_decay`); Gamma Phi is always the design model's, as the law runs.

    Returns
    -------
    (n, 4) array
        e_d before ``on``, the predicted error from ``on`` on.
    """
    law = comparison_law(kind)
    if law is None:
        raise ValueError(f"{kind}: not a comparison law")
    mu = _params(kind, des, f, on).mu if mu is None else float(mu)
    # the GAFC forms of a scenario (mm, fx, regressor) share the law, the gain and the record before the switch-on:
    # one prediction for all (bench gafc_realisations: three runs, 0.6 s CPU each with the truth check)
    cache = getattr(des, "_predictions", None)
    key = (law, mu, float(f), int(on), int(n), id(loop), hash(np.asarray(x[:on], float).tobytes()),
           hash(np.asarray(angle[:n], float).tobytes()))
    if cache is not None and key in cache:
        return cache[key][1].copy()
    e = _law_switch_on_error(law, des, f, x, angle, on, n, mu, loop)
    if cache is not None:
        cache[key] = (loop, e)  # the loop kept with its id: the id cannot be reused while it is cached
    return e.copy()


def _law_switch_on_error(law: str, des: AFCDesign, f: float, x: np.ndarray, angle: np.ndarray, on: int, n: int,
                         mu: float, loop: ct.StateSpace | None) -> np.ndarray:
    """:func:`law_switch_on_error` without its cache."""
    dt = des.G.dt
    e_d, D = switch_on_1x(x, angle, on, n)
    th = np.asarray(angle[:n], float)
    L = des.G if loop is None else loop
    Ag, Bg, Cg, Dg = (np.asarray(m_, float) for m_ in (L.A, L.B, L.C, L.D))
    ny, ng = Cg.shape
    F_L = getattr(des, "F_L", None)
    if F_L is None:
        Af, Bf, Cf, Df = np.zeros((0, 0)), np.zeros((0, ny)), np.zeros((ny, 0)), np.eye(ny)
    else:
        Af, Bf, Cf, Df = (np.asarray(m_, float) for m_ in (F_L.A, F_L.B, F_L.C, F_L.D))
    w = 2 * np.pi * f * dt
    Gh = freqresp(des.G, [f], dt)[0] if law == "gafc" else None
    FL = freqresp(F_L, [f], dt)[0] if F_L is not None else None
    Ak, Bk, Ck = afc_matrices(mu, [w], [law_product(law, Gh, w, 0.0, FL, ny)])
    nf, nk = Af.shape[0], Ak.shape[0]
    # z = [x_G; x_F; x_K]: r = Ck x_K, e = Cg x_G + Dg r + e_d, e_f = Cf x_F + Df e, x_K+ = Ak x_K + Bk e_f
    Acl = np.block([[Ag, np.zeros((ng, nf)), Bg @ Ck],
                    [Bf @ Cg, Af, Bf @ Dg @ Ck],
                    [Bk @ Df @ Cg, Bk @ Cf, Ak + Bk @ Df @ Dg @ Ck]])
    Bd = np.vstack([np.zeros((ng, ny)), Bf, Bk @ Df])
    Ccl = np.hstack([Cg, np.zeros((ny, nf)), Dg @ Ck])
    # the tone is rejected in steady state (K's poles at e^{+-jw}): e = Ccl z_tr, the transient from z(on) = 0
    # minus the steady state Re(Z e^{j theta})
    Z = np.linalg.solve(np.exp(1j * w) * np.eye(Acl.shape[0]) - Acl, Bd @ D)
    lam, V = np.linalg.eig(Acl)
    q = np.linalg.solve(V, -(Z * np.exp(1j * th[on])).real)
    e = e_d.copy()
    e[on:] = modal_sum((Ccl @ V) * q[None, :], lam, n - on)
    return e


#: Sub-records of the LQGi-alone hold whose 1x fits give the noise's standard error of the hold's 1x
#: (:func:`fit_standard_error`), and the multiple of it a comparison law's residual 1x may exceed the
#: prediction by (:func:`law_hold_reduction_limit`).
NOISE_SEGMENTS, NOISE_SIGMAS = 8, 3.0


def fit_standard_error(x: np.ndarray, angle: np.ndarray, hold: slice, segments: int = NOISE_SEGMENTS) -> float:
    """The standard error of the norm of the 1x vector fitted over ``hold`` (the regressors of
    :func:`ambdesign.afc.sim.synchronous_fit`: the constant, 1x and 2x) of a steady record: the
    scatter of the cosine and sine coefficients fitted over ``segments`` equal sub-records, its
    variance averaged over the channels and quadratures (the noise's projection on the 1x vector's
    direction, which is what moves its norm) and / segments for the whole hold.  The scatter, not a
    white-noise formula: the sensor noise reaches u through the LQGi and is coloured."""
    edges = np.linspace(hold.start, hold.stop, segments + 1).astype(int)
    fits = []
    for a, b in zip(edges[:-1], edges[1:]):
        ph = np.asarray(angle[a:b], float)
        R = np.stack([np.ones_like(ph), np.cos(ph), np.sin(ph), np.cos(2 * ph), np.sin(2 * ph)], axis=1)
        coef = np.linalg.lstsq(R, np.asarray(x[a:b], float), rcond=None)[0]
        fits.append(np.concatenate([coef[1], coef[2]]))
    return float(np.sqrt(np.mean(np.var(np.array(fits), axis=0, ddof=1)) / segments))


def law_hold_reduction_limit(kind: str, des: AFCDesign, sc, f: float, x: np.ndarray, angle: np.ndarray, on: int,
                             hold: slice, x_ref: np.ndarray | None = None) -> dict:
    """The limit of gate ``{kind}_hold_reduction_db`` for a comparison-law run at constant speed, from
    Theorem 3: the hold reduction Lemma 1's loop predicts (:func:`law_switch_on_error`: the design
    model, the run's Gamma Phi, the 1x measured before the switch-on; the synchronous fit over
    ``hold`` against that 1x, as the run's against the LQGi alone) with every AFC rate
    ``prediction_factor`` times slower (the gain mu / prediction_factor: the rates are mu lambda_l / 2,
    5.34; the tolerance the decay gate grants), its residual 1x allowed ``NOISE_SIGMAS`` standard
    errors of the noise more (:func:`fit_standard_error` of ``x_ref``, the LQGi alone); the
    recipe's ``all_runs_reduction_min_db`` where that is lower.

    Why.  A fixed 20 dB asks the GAFC for what Theorem 3 may exclude: where G_k is ill-conditioned
    the modes along its weak directions (rate mu sigma_l^2 / 2) barely move within the hold at any
    gain below the stability limit mu_bar.  zoo-s0-001 at 445 Hz: sigma(G_k) spans 71:1, 74 % of
    the 1x lies along the weakest direction, whose mode is 0.9999978 per sample at the normalised
    gain; Lemma 1 predicts 2.91 dB over the hold (5.6 dB even at mu_bar, where the loop reaches the
    unit circle; the run: 2.84 dB), so no stable GAFC of this loop reaches 20 dB there.  Where the
    theory predicts more than the recipe asks (the bench at 500 Hz, zoo-s0-000: over 100 dB
    noise-free, the noise floor then limits the run), the recipe's limit stands.  The gate fails a
    run that does not do what the theory says it must: a gain mis-set, a wrong Gamma Phi, a loop
    unlike the model's (tests/test_afc_gafc_hold.py).

    Returns
    -------
    dict
        ``predicted_db`` (at the run's gain, its residual floored at the noise's standard error),
        ``theorem3_db`` (the limit Theorem 3 justifies: at mu / prediction_factor, with the noise
        allowance), ``noise_se`` (the standard error, in the units of x), ``limit_db`` (the lower of
        ``theorem3_db`` and the recipe's), ``source`` (1.0: Theorem 3 set the limit, 0.0: the recipe's).
    """
    mu = _params(kind, des, f, on).mu
    n = hold.stop
    ref = np.linalg.norm(synchronous_fit(switch_on_1x(x, angle, on, n)[0], angle, 1, hold))

    def residual(m):
        return float(np.linalg.norm(synchronous_fit(law_switch_on_error(kind, des, f, x, angle, on, n, m), angle, 1, hold)))

    res_run, res_tol = residual(mu), residual(mu / sc.prediction_factor)
    se = fit_standard_error(x_ref, angle, hold) if x_ref is not None else 0.0
    t_db = float(-20 * np.log10((res_tol + NOISE_SIGMAS * se) / ref))
    floor = float(sc.all_runs_reduction_min_db)
    # the prediction at the run's gain down to the noise's standard error (what the run can measure: the bench's
    # noise-free prediction is a residual of 1e-10 of the start, round-off)
    return {"predicted_db": float(-20 * np.log10(max(res_run, se) / ref)), "theorem3_db": t_db,
            "noise_se": se, "limit_db": min(floor, t_db), "source": float(t_db < floor)}


def hold_reduction_gate(kind: str, des: AFCDesign, sc, f: float, x: np.ndarray, angle: np.ndarray, on: int,
                        hold: slice, measured_db: float, x_ref: np.ndarray | None = None) -> tuple[Gate, dict]:
    """Gate ``{kind}_hold_reduction_db`` (``all_runs_reduction_min_db``): the run's measured hold
    reduction against the recipe's limit, or, for a comparison law at constant speed, against the
    limit Theorem 3 justifies where that is lower (:func:`law_hold_reduction_limit`, its source in
    the gate's meaning and in the metrics ``{kind}.hold_reduction_predicted_db``, ``_limit_db``,
    ``_limit_from_theorem3``).

    Returns
    -------
    (Gate, dict)
        The gate and the metrics to add (none for the recipe's limit alone).
    """
    if comparison_law(kind) is None or sc.profile != "constant":
        return Gate(float(measured_db), sc.all_runs_reduction_min_db, ">=", "dB"), {}
    lim = law_hold_reduction_limit(kind, des, sc, f, x, angle, on, hold, x_ref)
    m = {f"{kind}.hold_reduction_predicted_db": lim["predicted_db"], f"{kind}.hold_reduction_theorem3_db": lim["theorem3_db"],
         f"{kind}.hold_reduction_limit_db": lim["limit_db"], f"{kind}.hold_reduction_limit_from_theorem3": lim["source"]}
    meaning = ""
    if lim["source"]:
        meaning = (f"Theorem 3: Lemma 1's loop with the design model predicts {lim['predicted_db']:.3g} dB over the hold; "
                   f"the limit is its reduction with every rate {sc.prediction_factor:g} times slower and "
                   f"{NOISE_SIGMAS:g} standard errors of the noise more residual 1x (below the recipe's "
                   f"{sc.all_runs_reduction_min_db:g} dB)")
    return Gate(float(measured_db), lim["limit_db"], ">=", "dB", meaning), m


def law_decay(kind: str, des: AFCDesign, sp, dt: float, substeps: int, sc, f: float, x0: dict,
              pred: dict) -> tuple[np.ndarray, np.ndarray, float, float, float]:
    """A comparison-law run switched on at constant speed ``f`` without noise (as the IAFC's decay
    run, ``_decay``: at 0.5 um a one-period envelope's noise floor is a quarter of the bench's
    synchronous effort): the envelope of the minimised signal (:func:`decay_envelope`).  It is
    switched on after 20 ms (at least one envelope window) and lasts three times the predicted time
    to 0.1 % (slowest AFC mode) after it, at most 1 s, at least four windows.

    Returns (t, env, a0) of :func:`decay_envelope`, the rate (1/sample) the same fit
    (:func:`measured_rate`) gives on the envelope Lemma 1's loop predicts for this run
    (:func:`law_switch_on_error`, from the 1x measured before its switch-on): NaN where the
    predicted envelope does not fall from 10 % to 0.1 % of its start within the run (the modes the
    switch-on excites are too slow: zoo-s0-001's weakest direction, 0.9999978 per sample), and the
    same with the truth's loop (:func:`truth_law_rate`, a labelled truth check, reported only)."""
    win, _ = decay_window(f, dt)
    on = max(int(round(0.02 / dt)), win)
    n_dec = np.log(1e-3) / np.log(min(pred["p_dominant"], 1 - 1e-12))
    speed, angle = profile([(max(min(1.0, on * dt + 3 * n_dec * dt), (on + 4 * win) * dt), f, f)], dt)
    angle = angle + settled_angle(f, SETTLE_S, dt)  # x0 is the scenario's (spin_profile)
    o = run(sp, des.Kr1, speed, angle, dt, substeps, 0.0, sc.seed + 2, x0, _params(kind, des, f, on))
    x = o[des.objective]
    t_p, env_p, a0_p = decay_envelope(law_switch_on_error(kind, des, f, x, angle, on, len(angle)), angle, f, dt, on)
    return decay_envelope(x, angle, f, dt, on) + (measured_rate(env_p, 1, t=t_p, a0=a0_p),
                                                  truth_law_rate(kind, des, sp, f, x, angle, on))


def truth_law_rate(kind: str, des: AFCDesign, sp, f: float, x: np.ndarray, angle: np.ndarray, on: int) -> float:
    """A labelled truth check of a comparison-law decay run: the same fit on the envelope Lemma 1's
    loop predicts with the truth plant's G_ur at speed ``f`` (the law's Gamma Phi the design
    model's, as it runs).  zoo-s0-000 at 755 Hz, the normalised GAFC: measured 0.99895 per sample,
    the truth's loop 0.99895, the design model's 0.99862 (slowest AFC mode 0.99864): the truth has a
    mode 17 Hz below the tone (738 Hz with the LQGi) that changes G_k, which the design's models
    lack; the decay gate's failure there is the design model's G_k at speed, not the theory."""
    dt = des.G.dt
    cache = getattr(des, "_predictions", {})
    if ("truth loop", float(f)) not in cache:
        A, B, C, D = sp.discrete(f, dt)
        cache[("truth loop", float(f))] = closed_loop(des.configuration, des.Kr1, (A, B[:, :4], C, D[:, :4]),
                                                      slice(0, 4) if des.objective == "u" else slice(4, 8))
    Gt = cache[("truth loop", float(f))]
    t_p, env_p, a0_p = decay_envelope(law_switch_on_error(kind, des, f, x, angle, on, len(angle), loop=Gt), angle, f,
                                      dt, on)
    return measured_rate(env_p, 1, t=t_p, a0=a0_p)


def prediction_checks(sc, kind: str, pred: dict, o: dict, env, win: int, metrics: dict,
                      clearance_um: float, n_on: int) -> dict:
    """A comparison-law run against its prediction (:func:`predicted`): gate
    ``{kind}_stability_as_predicted`` (a run diverges, touches down or ends 3 dB above the LQGi
    alone exactly when the prediction says unstable; not gated where a predicted growth over the
    ``n_on`` samples the AFC is on stays below 6 dB, too little to tell) and, predicted stable at
    constant speed, gate
    ``{kind}_decay_vs_theorem3``: max(r_slow / r, r / r_fast) <= prediction_factor, r the rate
    measured on a noise-free switch-on (``env()``: :func:`law_decay`, 10 % to 0.1 %), r_slow and
    r_fast those of the slowest (dominant) and fastest AFC modes, predicted with the design model
    on the truth plant (bench, 500 Hz, normalised GAFC on the DC-blocked error: measured 0.99095
    per sample against the predicted 0.99104 .. 0.97670, inside the band).  A run whose fastest
    predicted mode does not halve in 1 s (a GAFC at the IAFC's gain: |p| = 1 - 3e-8) has no measurable decay and no such gate;
    nor has one whose predicted envelope (Lemma 1's loop with the modes the switch-on excites,
    :func:`law_decay`'s fourth value, ``{kind}.p_predicted_envelope``) does not itself fall from 10 %
    to 0.1 % within the run: zoo-s0-001's normalised GAFC, 74 % of its 1x along the weakest direction
    of G_k (0.9999978 per sample), is predicted at 0.71 of its start after 1 s; its hold gate then
    takes the reduction the theory predicts (:func:`hold_reduction_gate`)."""
    m = {f"{kind}.p_predicted": pred["p_dominant"], f"{kind}.p_predicted_fastest": pred["p_fastest"],
         f"{kind}.theorem3_margin": pred["theorem3_margin"], f"{kind}.predicted_stable": float(pred["stable"])}
    if "p_loop" in pred:
        m[f"{kind}.p_predicted_loop"] = pred["p_loop"]
    red = metrics.get(f"{kind}.hold_reduction_db", metrics.get(f"{kind}.ramp_reduction_db", 0.0))
    unstable = bool(o["diverged"]) or float(o["gap"].max()) >= clearance_um or not red > -3.0
    m[f"{kind}.measured_stable"] = float(not unstable)
    decisive = pred["stable"] or n_on * np.log(pred["p_dominant"]) > np.log(2.0)
    gates = {f"{kind}_stability_as_predicted": Gate(float(pred["stable"] != unstable), 1.0, ">=")} if decisive else {}
    if pred["stable"] and env is not None:
        e = env()
        r = measured_rate(e[1], win, t=e[0], a0=e[2]) if isinstance(e, tuple) else measured_rate(e, win)
        m[f"{kind}.p_measured"] = metric_or_na(np.exp(-r))
        r_slow, r_fast = -np.log(pred["p_dominant"]), -np.log(max(pred["p_fastest"], 1e-300))
        excess = max(r_slow / r, r / r_fast) if np.isfinite(r) and r > 0 else np.inf
        m[f"{kind}.decay_excess_factor"] = metric_or_na(excess)
        # the envelope Lemma 1's loop predicts for this run (law_decay): where it does not fall from 10 % to 0.1 %
        # within the run, the theory itself says the fit has nothing to measure, and the run is held to the hold
        # reduction the theory predicts instead (law_hold_reduction_limit)
        fittable = True
        if isinstance(e, tuple) and len(e) > 3:
            m[f"{kind}.p_predicted_envelope"] = metric_or_na(np.exp(-e[3]))
            fittable = bool(np.isfinite(e[3]))
        if isinstance(e, tuple) and len(e) > 4:  # labelled truth check (truth_law_rate)
            m[f"{kind}.p_predicted_truth_envelope"] = metric_or_na(np.exp(-e[4]))
        # the filtered-X form filters its regressors from the activation on (Fig. 6.15): Lemma 1's LTI
        # form holds for it only once the filters are in steady state, so its decay is reported, not gated
        if not kind.startswith("gafc_fx") and fittable:
            gates[f"{kind}_decay_vs_theorem3"] = Gate(float(excess), sc.prediction_factor, "<=")
    metrics.update(m)
    return gates


def comparison_gafcs(runs) -> list[str]:
    """The GAFC runs the IAFC is compared with (gate ``iafc_ramp_over_best_gafc_db``): the
    normalised ones only.

    A GAFC at the IAFC's gain mu barely adapts (0.03 dB of ramp reduction on the bench: mu is
    chosen for the IAFC's loop through F_R G, while the gradient law's loop gain is mu G^H G), so
    beating it says nothing; the normalised gradient law (mu / sigma_max(G_k)^2, :func:`_params`) is
    the GAFC at its own best gain, the one worth beating (thesis Figs. 6.16, 6.19).  Runs at the
    IAFC's gain are still simulated and reported when listed, never compared.

    The normalisation is taken at the scenario speed, so it holds at constant speed (profile
    constant).  On a ramp from rest it does not: sigma_max(G_k) falls tenfold from 1 to 500 Hz on
    the bench, the gain normalised at 500 Hz is a hundred times too large at low speed and the
    run diverges (a per-sample normalisation would be a change of the AFC simulator), so the
    ramp comparison applies only where a recipe lists a normalised GAFC on a ramp anyway."""
    return [k for k in runs if k.startswith("gafc") and k.endswith("_normalised")]


def gafc_comparison(sc, metrics: dict, runs: list[str]) -> dict:
    """IAFC against the best normalised GAFC (:func:`comparison_gafcs`), at the hold and on the
    ramps where both were measured.

    Parameters
    ----------
    sc : SpinScenario
        ``gafc_comparison``: gate the comparisons (else they are only reported).
    metrics : dict
        The scenario's metrics, ``{run}.hold_reduction_db`` and, on a ramp,
        ``{run}.ramp_reduction_db`` (dB against the LQGi alone); the margins
        ``iafc_{hold,ramp}_over_best_gafc_db`` are added to it.
    runs : list of str
        The run names, ``"iafc"`` among them.

    Returns
    -------
    dict
        The gates ``iafc_hold_over_best_gafc_db`` and ``iafc_ramp_over_best_gafc_db`` (> 0 dB).
    """
    gates = {}
    for what in ("hold", "ramp"):
        g = [metrics[f"{k}.{what}_reduction_db"] for k in comparison_gafcs(runs) if f"{k}.{what}_reduction_db" in metrics]
        if g and f"iafc.{what}_reduction_db" in metrics:
            margin = metrics[f"iafc.{what}_reduction_db"] - max(g)
            metrics[f"iafc_{what}_over_best_gafc_db"] = margin
            if sc.gafc_comparison:
                gates[f"iafc_{what}_over_best_gafc_db"] = Gate(margin, 0.0, ">", "dB")
    return gates


#: The time (s) a constant-speed run's rotor is held at speed before it starts (:func:`spinning_state`).
SETTLE_S = 0.5


def settled_angle(f_hz: float, settle_s: float, dt: float) -> float:
    """The encoder angle (rad, in [0, 2 pi)) the rotor has reached after ``settle_s`` at ``f_hz``
    in :func:`ambdesign.afc.sim.spinning_state` (its angle 2 pi f k dt, k = 0 .. n - 1, n =
    round(settle_s / dt)): the angle a run continuing from that state starts at.

    Why.  A run started at angle 0 from the settled state turns the unbalance force and the runout
    by this angle in one sample: zoo-s0-000 at 755 Hz settles 377.5 revolutions, the force reverses
    and the LQGi alone shows a 23.5 um transient at 2.5 ms (1.9 um of 1x in steady state; the
    ramp's LQGi 4.0 um).  Whole revolutions (the bench's 500 Hz: 250) give 0."""
    rev = float(f_hz) * int(round(settle_s / dt)) * dt
    frac = rev - round(rev)
    return 0.0 if abs(frac) < 1e-9 else float(2 * np.pi * (frac % 1.0))


def spin_profile(sc, sp, K: ct.StateSpace, dt: float, substeps: int):
    """(speed (Hz), encoder angle (rad), initial state) of a spin scenario: ramp 0 -> speed_hz,
    hold, ramp back (from rest), or a constant speed (levitated, held at speed for ``SETTLE_S``,
    the angle continued from there: :func:`settled_angle`)."""
    f = sc.speed_hz
    if sc.profile == "ramp":
        speed, angle = profile([(sc.ramp_s, 0.0, f), (sc.hold_s, f, f), (sc.ramp_s, f, 0.0)], dt)
        return speed, angle, spinning_state(sp, K, dt, substeps, 0.0, 0.0)
    speed, angle = profile([(sc.hold_s, f, f)], dt)
    return speed, angle + settled_angle(f, SETTLE_S, dt), spinning_state(sp, K, dt, substeps, f, SETTLE_S)


def ramp_track(x: np.ndarray, angle: np.ndarray, win: int) -> np.ndarray:
    """The 1x ridge of ``x`` (n, 4) per window of ``win`` samples, the norm over the channels, with
    the window's constant fitted out: a 50 ms window holds a whole number of periods only by
    chance, and the single-bin DFT reads the static load of u as 1x
    (:func:`ambdesign.afc.sim.synchronous_track_dc`)."""
    return np.linalg.norm(synchronous_track_dc(x, angle, 1, win), axis=1)


def ramp_windows(sc, speed: np.ndarray, win: int, dt: float) -> np.ndarray:
    """The windows of a ramp profile's run-up and run-down (none for a constant speed), without
    those below a tenth of the top speed: the unbalance force grows as speed^2."""
    if sc.profile != "ramp":
        return np.array([], int)
    n = len(speed)
    sp_win = speed[: (n // win) * win].reshape(-1, win).mean(axis=1)
    nr = int(round(sc.ramp_s / (win * dt)))
    w = np.r_[0:nr, len(sp_win) - nr:len(sp_win)]
    return w[sp_win[w] > 0.1 * sc.speed_hz]


def ramp_reduction_db(track: np.ndarray, track_lqgi: np.ndarray, windows: np.ndarray) -> float:
    """The ramp's 1x reduction against the LQGi alone: the median over ``windows`` of
    -20 log10(track / track_lqgi) (dB)."""
    return float(np.median(-20 * np.log10(track[windows] / track_lqgi[windows])))


def spin(sc, des: AFCDesign, sp, K: ct.StateSpace, dt: float, substeps: int, clearance_um: float,
         ki: np.ndarray, decimate: int = 20) -> ScenarioResult:
    f = sc.speed_hz
    speed, angle, x0 = spin_profile(sc, sp, K, dt, substeps)
    if sc.profile == "ramp":
        hold = slice(int(round((sc.ramp_s + 1.0) / dt)), int(round((sc.ramp_s + sc.hold_s) / dt)))
    else:
        hold = slice(int(round(max(sc.afc_on_s + 0.5 * (sc.hold_s - sc.afc_on_s), 0.0) / dt)), len(speed))
    on_from = int(round(sc.afc_on_s / dt))
    n = len(speed)
    win = int(round(0.05 / dt))
    has_housing = getattr(sp, "housing", None) is not None  # the accelerometer (Fig. 6.18) is logged too
    log = ("u", "y", "gap", "i") + (("plant.acc",) if has_housing else ())
    runs = {"lqgi": run(sp, des.Kr1, speed, angle, dt, substeps, sc.noise_std_um, sc.seed, x0, AFCParams("none"), log=log)}
    for kind in sc.runs:
        runs[kind] = run(sp, des.Kr1, speed, angle, dt, substeps, sc.noise_std_um, sc.seed, x0, _params(kind, des, f, on_from),
                         log=log)
    sig_name = des.objective  # the minimised signal: u (automation balancing) or y (imbalance compensation)
    # the hold's harmonics with the constant fitted out (synchronous_fit: the hold of a constant-speed run is a
    # fractional number of periods at most zoo speeds, and the DFT read the static load of u as 1x)
    sync = {k: synchronous_fit(o[sig_name], angle, 1, hold) for k, o in runs.items()}
    sync2 = {k: synchronous_fit(o[sig_name], angle, 2, hold) for k, o in runs.items()}
    other = "y" if sig_name == "u" else "u"
    sync_other = {k: synchronous_fit(o[other], angle, 1, hold) for k, o in runs.items()}
    force = {k: synchronous_fit(o["i"] * ki[None, :], angle, 1, hold) for k, o in runs.items()}
    tracks = {k: ramp_track(o[sig_name], angle, win) for k, o in runs.items()}
    ramp_w = ramp_windows(sc, speed, win, dt)
    sp_win = speed[: (n // win) * win].reshape(-1, win).mean(axis=1)  # the speed per window (figures)

    def db(a, b):
        return float(20 * np.log10(np.linalg.norm(a) / np.linalg.norm(b)))

    metrics, gates = {}, {}
    for k in runs:
        if k == "lqgi":
            continue
        metrics[f"{k}.hold_reduction_db"] = -db(sync[k], sync["lqgi"])
        metrics[f"{k}.hold_reduction_2x_db"] = -db(sync2[k], sync2["lqgi"])
        metrics[f"{k}.force_reduction_db"] = -db(force[k], force["lqgi"])
        metrics[f"{k}.hold_reduction_{other}_db"] = -db(sync_other[k], sync_other["lqgi"])
        if len(ramp_w):
            metrics[f"{k}.ramp_reduction_db"] = ramp_reduction_db(tracks[k], tracks["lqgi"], ramp_w)
        metrics[f"{k}.max_gap_um"] = float(runs[k]["gap"].max())
        metrics[f"{k}.diverged"] = float(runs[k]["diverged"])
    from ..sim import housing

    # housing vibration at 1x (Fig. 6.18 bottom), reported without a gate: the design's model predicts u and y, not
    # the bearing force k_i i + k_s q the housing feels, so there is no prediction to hold it to
    if has_housing:
        hm, hs = housing.housing_vibration({k: o["plant.acc"] for k, o in runs.items()}, angle, hold, dt, f,
                                           diverged={k for k, o in runs.items() if o["diverged"]})
        series_h = hs | {f"{k}_acc": o["plant.acc"][::decimate] for k, o in runs.items()}
    else:
        hm, series_h = housing.not_applicable(runs), {}
    metrics.update(hm)
    metrics[f"lqgi.sync_{sig_name}"] = float(np.linalg.norm(sync["lqgi"]))
    metrics["objective_y"] = float(sig_name == "y")
    metrics["lqgi.sync_force_n"] = float(np.linalg.norm(force["lqgi"]))
    metrics["lqgi.max_gap_um"] = float(runs["lqgi"]["gap"].max())
    # the comparison laws against Theorem 3's prediction: a run predicted to diverge is expected to (reported, not
    # failed: its gap leaves no_touchdown, its reduction the reduction gates and the comparison)
    expected_unstable, pgates = set(), {}
    pwin = max(int(round(1.0 / (f * dt))), 1)  # one period
    for k in sc.runs:
        if comparison_law(k) is None:
            continue
        pred = predicted(k, des, sc, f, on_from)
        if k.endswith("_normalised"):  # the gain rule's record (normalised_gain)
            ng = normalised_gain(k, des, f)
            metrics.update({f"{k}.mu": ng["mu"], f"{k}.mu_normalised": ng["mu_normalised"],
                            f"{k}.mu_bar": metric_or_na(ng["mu_bar"]), f"{k}.gain_limited": ng["limited"]})
        # measurable: constant speed, and the fastest predicted AFC mode at least halves in the decay run's
        # longest 1 s (a GAFC at the IAFC's gain predicts |p| = 1 - 3e-8 on the bench: nothing to fit)
        measurable = sc.profile == "constant" and pred["p_fastest"] ** (1.0 / dt) < 0.5
        env = (lambda k=k, pred=pred: law_decay(k, des, sp, dt, substeps, sc, f, x0, pred)) if measurable else None
        pgates.update(prediction_checks(sc, k, pred, runs[k], env, pwin, metrics, clearance_um, len(speed) - on_from))
        if not pred["stable"]:
            expected_unstable.add(k)
    gates["no_touchdown"] = Gate(max(float(o["gap"].max()) for k, o in runs.items() if k not in expected_unstable),
                                 clearance_um, "<", "um")
    gates.update(pgates)
    main = "iafc" if "iafc" in runs else None
    if main and sc.hold_reduction_min_db is not None:
        gates["iafc_hold_reduction_db"] = Gate(metrics["iafc.hold_reduction_db"], sc.hold_reduction_min_db, ">=", "dB")
    if main and sc.ramp_reduction_min_db is not None and len(ramp_w):
        gates["iafc_ramp_reduction_db"] = Gate(metrics["iafc.ramp_reduction_db"], sc.ramp_reduction_min_db, ">=", "dB")
    if main:
        gates.update(gafc_comparison(sc, metrics, [k for k in runs if k not in expected_unstable]))
    if sc.harmonic2_reduction_min_db is not None and "iafc_double" in runs:
        gates["double_tone_2x_reduction_db"] = Gate(metrics["iafc_double.hold_reduction_2x_db"], sc.harmonic2_reduction_min_db,
                                                    ">=", "dB")
    if sc.all_runs_reduction_min_db is not None:
        for k in runs:
            if k != "lqgi" and k not in expected_unstable:
                gates[f"{k}_hold_reduction_db"], lm = hold_reduction_gate(k, des, sc, f, runs[k][sig_name], angle, on_from,
                                                                          hold, metrics[f"{k}.hold_reduction_db"],
                                                                          runs["lqgi"][sig_name])
                metrics.update(lm)
    series = dict(t=np.arange(n)[::decimate] * dt, speed=speed[::decimate], t_win=(np.arange(len(sp_win)) + 0.5) * win * dt,
                  speed_win=sp_win)
    import scipy.signal as sig

    for k, o in runs.items():
        series[f"{k}_u"] = o["u"][::decimate]
        series[f"{k}_sync"] = tracks[k]
        fw, pw = sig.welch(o["u"][hold, 0], fs=1 / dt, nperseg=min(16384, hold.stop - hold.start))
        keep = fw <= 2.5 * f
        series["psd_f"], series[f"{k}_psd"] = fw[keep], pw[keep]
        if sc.profile == "ramp" and k in ("lqgi", "iafc"):
            fs_, ts_, Sx = sig.spectrogram(o["u"][:, 0], fs=1 / dt, nperseg=2048, noverlap=1024)
            keep = fs_ <= 2.5 * f
            series["spec_f"], series["spec_t"], series[f"{k}_spec"] = fs_[keep], ts_, Sx[keep]
        if sc.profile == "ramp":  # Figs. 6.16/6.17: the traces as envelopes; Fig. 6.22: u3, single against double tone
            if k in TRACE_RUNS and all(r in runs for r in TRACE_RUNS):
                series.update(trace_envelopes(k, o, int(round(TRACE_WINDOW_S / dt)), dt))
            if k in SPECTROGRAM_U3_RUNS and all(r in runs for r in SPECTROGRAM_U3_RUNS):
                fs_, _, Sx = sig.spectrogram(o["u"][:, 2], fs=1 / dt, nperseg=2048, noverlap=1024)
                series[f"{k}_spec_u3"] = Sx[fs_ <= 2.5 * f]  # on spec_f x spec_t, the grid of the u1 spectrograms
    series.update(series_h)
    for k in expected_unstable:  # drawn clipped at 40 dB above the LQGi alone: the figure keeps its scale
        for key, ref in ((f"{k}_sync", "lqgi_sync"), (f"{k}_psd", "lqgi_psd"), (f"{k}_u", "lqgi_u")):
            top = 100.0 * float(np.abs(series[ref]).max()) * (100.0 if key.endswith("_psd") else 1.0)
            series[key] = np.clip(series[key], -top, top)
    if sc.decay_check and "iafc" in sc.runs:
        dm, dg, dser = _decay(des, sp, K, dt, substeps, sc, f)
        metrics.update(dm)
        gates.update(dg)
        series.update(dser)
    return ScenarioResult(sc.name, gates, metrics, series)


#: Window of the trace envelopes (s): 20 ms, a few pixels of a 16 s time axis, 10 periods at 500 Hz.
TRACE_WINDOW_S = 0.02
#: The runs whose traces are kept as envelopes (Figs. 6.16, 6.17: LQGi alone against LQGi + single-tone IAFC).
TRACE_RUNS = ("lqgi", "iafc")
#: The runs whose channel-3 command is kept as a spectrogram (Fig. 6.22), when a scenario has both.
SPECTROGRAM_U3_RUNS = ("iafc", "iafc_double")


def trace_envelopes(k: str, o: dict, win: int, dt: float) -> dict:
    """The smallest and largest sample of y (um) and u (V) of run ``k`` in each window of ``win``
    samples, per channel: a time trace as a plot of every sample shows it (Figs. 6.16, 6.17), at a
    size verify.h5 can hold (decimating a 500 Hz tone would alias it).

    Returns
    -------
    dict
        ``t_env`` ((W,) window centres, s) and ``{k}_{y,u}_{lo,hi}`` ((W, 4) arrays).
    """
    n = (len(o["y"]) // win) * win
    out = {"t_env": (np.arange(n // win) + 0.5) * win * dt}
    for name in ("y", "u"):
        x = np.asarray(o[name])[:n].reshape(n // win, win, -1)
        out[f"{k}_{name}_lo"], out[f"{k}_{name}_hi"] = x.min(axis=1), x.max(axis=1)
    return out


#: The sources of the decay prediction (``decay.prediction_source``), in the order of :func:`decay_prediction_source`.
DECAY_SOURCES = {1: "the model identified at this speed", 2: "the sweep FRD's value at the tone (standstill)",
                 0: "the standstill model"}


def decay_prediction_source(at_speed_model: bool, frd_covers: bool) -> int:
    """The rule that chooses the decay prediction's loop at the decay run's speed (rig-visible data only):

    1. where the plant stage identified a model at this speed (the spinning PRBS record), that model's loop
       (afc.h5's ``G_ur_at_speed``: of the model at speed and its full ARX realisation, the one closer to the
       spinning record near the tone, :func:`ambdesign.afc.analysis.at_speed_loop_model`): it is what the
       rig measured at this speed, gyroscopics included;
    2. else, where the standstill sweep covers the speed, the design model's loop with the sweep FRD's value
       and slope at the tone (:func:`ambdesign.afc.design.frd_loop_at_speed`);
    3. else the standstill model's loop.

    Why the model at speed before the sweep.  The sweep is taken at standstill: at speed the gyroscopic
    modes move, and the AFC's modes couple with those next to the tone.  zoo-s0-000 at 755 Hz: the
    sweep's tone correction predicts |p| 0.99938 (no mode of that loop lies above one half in the AFC
    states, and the largest pole, the DC blocker's, was taken), the 84-state model at speed 0.96819,
    the run measured 0.96806; the bench at 500 Hz: 0.97431 and 0.97416 against 0.97402.  Both sources
    are recorded (``decay.p_predicted_frd_envelope``, ``decay.p_predicted_at_speed_loop_envelope``) and
    whether they agree within the gate's tolerance (``decay.sources_agree``).

    Returns
    -------
    int
        The ``decay.prediction_source`` code: 1, 2 or 0 (:data:`DECAY_SOURCES`).
    """
    return 1 if at_speed_model else 2 if frd_covers else 0


def _decay(des, sp, K, dt, substeps, sc, f):
    """IAFC switched on at constant speed ``f``: envelope decay against the prediction.

    Gate ``decay_rate_vs_predicted``: |r / r_pred - 1| <= decay_tolerance, r the rate measured from
    10 % to 0.1 % of the start (:func:`decay_envelope`, :func:`measured_rate`), r_pred the same fit of
    the envelope the design predicts (:func:`predicted_envelope_rate`) with the loop of
    :func:`decay_prediction_source` (the model identified at this speed, every mode of its loop kept:
    the rig measured them at this speed; the sweep FRD's loop at the tone, or the standstill model, with
    their AFC modes only) where it can be fitted, else -ln of that loop's dominant pole (an older afc.h5
    has the dominant pole of the model at speed only).  The gate's meaning names the source and, for the
    model at speed, its relative error against the spinning record near the tone and that record's own
    scatter (afc.h5's ``at_speed_loop_record_error``, ``at_speed_record_noise``: how far to trust it).
    The dominant pole's own rate error is reported (``decay.rate_error_vs_dominant_pole``): with two
    groups of AFC modes of similar rates the 10 %-0.1 % fit lies between them (:func:`predicted_envelope_rate`).

    Also the prediction from the truth plant's G_ur1 at that speed (a labelled truth check), which
    separates model mismatch from the dominant-pole summary itself: its dominant AFC pole
    (``decay.p_predicted_truth``) and the same fit on the truth's loop with every mode the switch-on
    excites (``decay.p_predicted_truth_every_mode``, :func:`predicted_envelope_rate`): where it agrees
    with the run and the design's prediction does not, the design's loop is what is off (zoo-s0-000 at
    755 Hz: measured 0.96806, the truth's every-mode envelope 0.96811, its dominant AFC pole 0.97974)."""
    dur = 1.0
    speed, angle = profile([(dur, f, f)], dt)
    angle = angle + settled_angle(f, SETTLE_S, dt)  # continued from the settled state (spin_profile)
    x0 = spinning_state(sp, K, dt, substeps, f, SETTLE_S)
    on = max(int(round(0.1 / dt)), decay_window(f, dt)[0])
    # noise-free: the decay rate is a property of the loop, and at 0.5 um the noise floor of a
    # one-period window hides all but the first two time constants
    o = run(sp, des.Kr1, speed, angle, dt, substeps, 0.0, sc.seed + 1, x0,
            _params("iafc", des, f, on))
    x = o[des.objective]
    # the envelope of the windows wholly after the switch-on against the steady 1x error before it
    # (decay_envelope: a one-period DFT read the static load as 1x at 755 Hz, 13.25 samples a period)
    t_env, env, a0 = decay_envelope(x, angle, f, dt, on)
    # the tail, where the dominant pole has taken over from the faster AFC modes (on the design
    # model's own loop a 50 %-3 % fit is 24 % off the dominant rate, a 10 %-0.1 % fit 6 %)
    below = env < 1e-3 * a0
    # the IAFC's loop with its DC blocker H (it commutes: H is scalar); afc.h5's prediction at the speed model has no H
    H = dc_block(des.dc_block_hz, dt)
    GF = H * des.G * des.F_R
    p_standstill = float(dominant_poles_by_speed(GF, des.mu, [f], des.d, dt)[0])
    p_no_block = float(dominant_poles_by_speed(des.G * des.F_R, des.mu, [f], des.d, dt)[0])
    L_frd = (frd_loop_at_speed(des.G, des.F_R, f, dt, des.frd[0], des.frd[1], H)
             if des.frd is not None and des.frd[0][0] <= f <= des.frd[0][-1] else None)
    p_frd = float(dominant_poles_by_speed(L_frd, des.mu, [f], des.d, dt)[0]) if L_frd is not None else np.nan
    at_speed = des.at_speed_model(f)
    G_v = getattr(des, "G_at_speed", None)
    L_v = H * G_v * des.F_R if at_speed and G_v is not None else None
    p_v = (float(dominant_poles_by_speed(L_v, des.mu, [f], des.d, dt)[0]) if L_v is not None
           else des.p_at_speed_model if at_speed else np.nan)
    source = decay_prediction_source(at_speed, L_frd is not None)
    p_pred = {1: p_v, 2: p_frd, 0: p_standstill}[source]
    rate_meas = measured_rate(env, 1, t=t_env, a0=a0)

    def envelope(L, every_mode=False):  # predicted_envelope_rate of the loop L (NaN: none, or no fit)
        return (predicted_envelope_rate(L, des.mu, des.d, x, angle, f, dt, on, len(angle), every_mode=every_mode)
                if L is not None else np.nan)

    rate_v, rate_frd = envelope(L_v, every_mode=True), envelope(L_frd)
    rate_fit = {1: rate_v, 2: rate_frd, 0: envelope(GF) if source == 0 else np.nan}[source]
    rate_pred = -np.log(p_pred)
    rate_ref = rate_fit if np.isfinite(rate_fit) else rate_pred
    rel = abs(rate_meas / rate_ref - 1.0) if np.isfinite(rate_meas) else np.inf
    rel_dominant = abs(rate_meas / rate_pred - 1.0) if np.isfinite(rate_meas) else np.inf
    t_conv = float(t_env[int(np.argmax(below))]) * dt if np.any(below) else np.inf
    A, B, C, D = sp.discrete(f, dt)  # labelled truth check: the high-order plant at this speed
    Gt = closed_loop(des.configuration, des.Kr1, (A, B[:, :4], C, D[:, :4]), slice(0, 4) if des.objective == "u" else slice(4, 8))
    p_truth = dominant_poles_by_speed(H * Gt * des.F_R, des.mu, [f], des.d, dt)[0]
    # the truth's loop with every mode the switch-on excites, by the same fit (predicted_envelope_rate, every_mode):
    # where it agrees with the run and the design's prediction does not, the design's loop is what is off
    rate_truth_env = predicted_envelope_rate(H * Gt * des.F_R, des.mu, des.d, x, angle, f, dt, on,
                                             len(angle), every_mode=True)
    agree = (abs(rate_frd / rate_v - 1.0) <= sc.decay_tolerance) if np.isfinite(rate_frd) and np.isfinite(rate_v) else None
    m = {"decay.p_predicted": p_pred, "decay.prediction_source": float(source),
         "decay.p_predicted_frd": metric_or_na(p_frd),
         # the reduced model at speed's dominant pole (afc.h5, without the DC blocker), as before; and that of the
         # loop the rule uses at this speed (afc.h5's G_ur_at_speed, with the blocker)
         "decay.p_predicted_model_at_speed": metric_or_na(des.p_at_speed_model if at_speed else np.nan),
         "decay.p_predicted_at_speed_loop": metric_or_na(p_v if L_v is not None else np.nan),
         "decay.p_predicted_standstill_model": p_standstill,
         "decay.p_predicted_standstill_model_without_dc_block": p_no_block,
         "decay.p_predicted_truth": float(p_truth), "decay.p_measured": metric_or_na(np.exp(-rate_meas)),
         "decay.p_predicted_truth_every_mode": metric_or_na(np.exp(-rate_truth_env)),
         "decay.rate_error": metric_or_na(rel), "decay.convergence_time_s": metric_or_na(t_conv),  # None: no fit
         "decay.p_predicted_envelope": metric_or_na(np.exp(-rate_fit)),
         "decay.rate_error_vs_dominant_pole": metric_or_na(rel_dominant),
         # both rig-visible sources, whichever the rule chose, and whether they agree within the gate's tolerance
         "decay.p_predicted_frd_envelope": metric_or_na(np.exp(-rate_frd)),
         "decay.p_predicted_at_speed_loop_envelope": metric_or_na(np.exp(-rate_v)),
         "decay.sources_agree": metric_or_na(np.nan if agree is None else float(agree)),
         # how far the model at speed can be trusted: its error against the spinning record near the tone, and
         # that record's own scatter (afc.h5; NaN: no model at this speed, or an older afc.h5)
         "decay.model_at_speed_record_error": metric_or_na(des.at_speed_loop_record_error if at_speed else np.nan),
         "decay.speed_record_noise": metric_or_na(des.at_speed_record_noise if at_speed else np.nan),
         "decay.at_speed_loop_full_realisation": metric_or_na(
             float(des.at_speed_loop_model == "arx_realisation_at_speed") if L_v is not None else np.nan)}
    g = {"decay_rate_vs_predicted": Gate(float(rel), sc.decay_tolerance, "<=", meaning=_decay_meaning(des, source, f),
                                         reason=_decay_reason(des, source, p_pred, p_v, p_standstill))} if sc.decay_gate else {}
    s = {"decay_env": env, "decay_t": t_env * dt, "decay_pred": predicted_curve(env[0], p_pred, t_env - t_env[0])}
    return m, g, s


def _decay_meaning(des, source: int, f: float) -> str:
    """The decay gate's prediction source in words, with the trust figures of the model at speed."""
    text = f"predicted with {DECAY_SOURCES[source]} ({f:g} Hz)"
    if source == 1:
        text += (f": {getattr(des, 'at_speed_loop_model', 'model_at_speed')}, relative error against the spinning "
                 f"record near the tone {getattr(des, 'at_speed_loop_record_error', np.nan):.3g} (the record's "
                 f"scatter {getattr(des, 'at_speed_record_noise', np.nan):.3g})")
    return text


def _decay_reason(des, source: int, p_pred: float, p_v: float, p_standstill: float) -> str:
    """Why the gate fails where the prediction itself grows (|p| >= 1); empty otherwise."""
    if p_pred < 1:
        return ""
    return (f"the design's prediction (decay.prediction_source {source}: {DECAY_SOURCES[source]}) is a growing "
            f"envelope, |p| = {p_pred:.4g} (model identified at this speed: {p_v:.4g}, standstill model "
            f"{p_standstill:.4g}): that loop does not describe the run")


def modal_sum(W: np.ndarray, lam: np.ndarray, n: int) -> np.ndarray:
    """Re(sum_i W[:, i] lam_i^k) for k = 0 .. n-1, as an (n, rows) array: the free response
    e_k = C A^k z_0 of a loop in its modal form (C V) diag(lam)^k V^-1 z_0, ``W`` = (C V) scaled by
    the modal coordinates V^-1 z_0 (the transient of thesis eq. 6.19's loop after the switch-on).

    The powers are built by blocks, lam^(a B + b) = (lam^B)^a lam^b with B = ceil(sqrt(n)): about
    2 sqrt(n) complex powers per mode and one complex product per sample and mode, in a matrix
    product, instead of n powers (issue 19, measured in one process on the default recipe:
    0.028 against 1.53 CPU-s over the seven calls of spin_500hz, spin_250hz_tones and
    gafc_realisations, the largest the truth's loop with every mode, 188 modes over 9000 samples).  Each power is rounded
    once more than ``lam ** k`` (a relative error of a few units of 1e-16 more: tested against a
    long-double reference in ``tests/test_verify_modal_sum.py``).

    Parameters
    ----------
    W : (rows, m) complex array
    lam : (m,) complex array
        The modes (eigenvalues of the loop).
    n : int
        Samples.

    Returns
    -------
    (n, rows) float array
    """
    W = np.asarray(W, complex)
    lam = np.asarray(lam, complex)
    rows, m = W.shape
    if n <= 0:
        return np.zeros((0, rows))
    B = int(np.ceil(np.sqrt(n)))
    na = -(-n // B)
    LB = lam[:, None] ** np.arange(B)[None, :]  # (m, B): lam^b
    LA = lam[:, None] ** (B * np.arange(na))[None, :]  # (m, na): lam^(a B)
    M = (W[:, :, None] * LA[None, :, :]).transpose(2, 0, 1).reshape(na * rows, m)  # (a, row) x mode
    E = (M @ LB).real.reshape(na, rows, B).transpose(0, 2, 1).reshape(na * B, rows)
    return E[:n]


def predicted_curve(a0: float, p: float, k: np.ndarray, ceiling: float = 1e6) -> np.ndarray:
    """The predicted envelope a0 p^k (k samples after the first window) for the decay figure, a
    growing one (p >= 1, an unstable prediction) drawn up to ``ceiling`` times a0: p^k overflowed
    to inf for |p| 1.57 over 1 s at 460 Hz (zoo-s0-005), which verify.h5 refuses to store."""
    return a0 * np.exp(np.minimum(np.asarray(k, float) * np.log(p), np.log(ceiling)))


def predicted_envelope_rate(loop: ct.StateSpace, mu: float, d: int, x: np.ndarray, angle: np.ndarray, f: float,
                            dt: float, on: int, n: int, every_mode: bool = False) -> float:
    """The decay rate the design predicts for the decay run's fit (:func:`measured_rate` of
    :func:`decay_envelope`): the linear loop e = L r + e_d, r = K_IAFC e (6.19, the forward form of
    :func:`ambdesign.afc.analysis.iafc_matrices`, on from sample ``on``) with e_d the 1x of ``x``
    fitted over the record before the switch-on (the rig's own measurement of the synchronous error
    the AFC starts from), its response in closed form as the sum over the AFC modes (the closed-loop
    eigenvectors, participation in the AFC states above one half as in
    :func:`ambdesign.afc.analysis.afc_poles`), measured by the same envelope and fit.  The loop's own
    modes are left out: the sweep FRD's tone correction (:func:`ambdesign.afc.design.frd_loop_at_speed`)
    is exact at the tone only, and away from it its loop may even have an unstable mode
    (zoo-s0-004 at 1108 Hz) that the truth has not.

    Why not the dominant pole alone.  The fit runs from 10 % to 0.1 % of the start (ln 100 = 4.6
    time constants of the slowest mode, rate r1); a second group of AFC modes of rate r2 keeps the
    weight q exp(-(r2 - r1) t) in the local rate r1 + (r2 - r1) q e / (1 + q e), so over the fit its
    weight falls only by exp(-4.6 (r2 / r1 - 1)).  zoo-s0-001 at 445 Hz: AFC modes 0.9891 and 0.9864
    (standstill model; truth 0.9899 and 0.9862), r2 / r1 - 1 = 0.25: the weight falls by a factor 3
    only, and the measured 10 %-0.1 % rate is 0.98883 per sample against the dominant pole's 0.98986
    (10.3 % off, the truth's own dominant pole 0.98991 as far): the dominant pole does not predict
    that fit.  Which modes the switch-on excites, and how much, depends on the direction of the
    synchronous error over the four channels; the measured 1x before the switch-on gives it.

    With ``every_mode`` every mode of the loop is kept (the truth's loop at speed, ``_decay``'s
    labelled truth check): zoo-s0-000 at 755 Hz, the truth's loop with the LQGi has a mode at 738 Hz
    (|p| 0.971) that neither the standstill model nor the sweep has and the model identified at speed
    places at 766 Hz (|p| 0.961); with the IAFC on it becomes a mode at 758 Hz, 0.98545 per sample,
    half in the AFC states (participation 0.48), slower than every AFC mode (the truth's dominant
    one 0.97533) and inside the envelope's 8-period window of the tone: the run measures 0.98525,
    the truth's loop with every mode 0.98521, with its AFC modes only 0.97051.

    Returns
    -------
    float
        The rate (1/sample); NaN where the predicted envelope cannot be fitted.
    """
    sl = slice(0, on)
    ph = np.asarray(angle[sl], float)
    R = np.stack([np.ones_like(ph), np.cos(ph), np.sin(ph), np.cos(2 * ph), np.sin(2 * ph)], axis=1)
    coef = np.linalg.lstsq(R, np.asarray(x[sl], float), rcond=None)[0]
    th = np.asarray(angle[:n], float)
    e_d = np.cos(th)[:, None] * coef[1][None, :] + np.sin(th)[:, None] * coef[2][None, :]
    Ag, Bg, Cg, Dg = (np.asarray(m_, float) for m_ in (loop.A, loop.B, loop.C, loop.D))
    w = 2 * np.pi * f * dt
    Ak, Bk, Ck = iafc_matrices(mu, [w], d, Cg.shape[0])
    ng = Ag.shape[0]
    # z = [x_L; x_K]: z+ = Acl z + Bd e_d, e = Ccl z + e_d (the poles of afc_poles); e_d = Re(D e^{j theta})
    Acl = loop_matrix((Ag, Bg, Cg, Dg), (Ak, Bk, Ck))
    Bd = np.vstack([np.zeros((ng, Cg.shape[0])), Bk])
    Ccl = np.hstack([Cg, Dg @ Ck])
    D = coef[1] - 1j * coef[2]
    # with the AFC on, the tone is rejected in steady state (K's poles at e^{+-jw}): e = Ccl z_tr, the transient
    # from z(on) = 0 (r = 0 before) minus the steady state Re(Z e^{j theta}); only the AFC modes (participation
    # above one half, afc_poles) are kept: the prediction is theirs, the loop's own modes are the model's
    Z = np.linalg.solve(np.exp(1j * w) * np.eye(Acl.shape[0]) - Acl, Bd @ D)
    lam, V, Winv, sel = afc_modes(Acl, ng)
    if every_mode:  # the truth's loop (a labelled truth check, _decay): its own modes are physical
        sel = np.ones_like(sel)
    q = Winv[sel] @ (-(Z * np.exp(1j * th[on])).real)
    e = e_d.copy()
    e[on:] = modal_sum((Ccl @ V[:, sel]) * q[None, :], lam[sel], n - on)
    tt, env, a0 = decay_envelope(e, angle[:n], f, dt, on)
    return measured_rate(env, 1, t=tt, a0=a0)


# ------------------------------------------------------------- registration ------------------
def _run_spin(sc, c):
    sp = c.spindle
    return spin(sc, c.design("afc design"), sp, c.design("lqgi"), c.dt, c.substeps, c.clearance_um, np.asarray(sp.ki))


def _spin_figure(fig_dir, sc, res, c):
    from ..figures.verify import spin as figure
    from ..figures.verify import spin_spectrogram_u3, spin_traces

    figure(fig_dir, res.series, sc)
    if "t_env" in res.series:
        spin_traces(fig_dir / f"verify_{sc.name}_traces.png", res.series, sc)
    if all(f"{k}_spec_u3" in res.series for k in SPECTROGRAM_U3_RUNS):
        spin_spectrogram_u3(fig_dir / f"verify_{sc.name}_spectrogram_u3.png", res.series, sc, SPECTROGRAM_U3_RUNS)
    if "lqgi_acc_psd" in res.series:
        from ..figures.verify import housing_psd

        housing_psd(fig_dir, res.series, sc)


def _register():
    from .registry import register

    register("spin", _run_spin, _spin_figure, needs=("afc design", "lqgi"),
             linear_plant="the plant file gives one standstill model: no speed dependence (gyroscopics), no unbalance "
                          "force input and no runout model, so there is neither the plant at speed nor the disturbance "
                          "the AFC compensates")


_register()
