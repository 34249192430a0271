"""Integrated DOBC and fault detection (thesis ch. 4.3-4.5, Figs. 4.3, 4.4, 4.10, 4.11) on the
truth plant: sinusoidal or band-limited noise disturbances enter the input channels; the GTDF bank of ``detect.h5``
decides (beta_i = [||r_i|| >= eps_i], alpha_i = T(z) beta_i, eq. 4.21) which channels to
compensate, and the DOBC of ``invert.h5`` adds u = u_LQGi - diag(alpha) d_hat.  Each scenario
runs twice, LQGi alone and LQGi + DOBC, with the same noise.

Everything is in the loop (one compiled diagram): the decision is the comparison r_i^2 >= eps_i^2
realised as a saturated high gain (exact except within 1e-12 of the threshold), the moving
average as a shift register.  The bank reads the total command u (minus the operating point u0)
and y, as the real-time target would.

The measured reduction is checked against the design's own prediction, eq. 4.17 on the identified
model (:func:`predicted_reductions`): within 20 log10(1 + e / a) dB, a the predicted residual
ratio and e the plant-model error the scenario accepts (``model_error``).
"""

from __future__ import annotations

import numpy as np

from dataclasses import dataclass

from ..bench import experiments as ex
from ..sim.engine import Diagram
from .linear import add_plant
from .registry import DesignUnavailable
from .result import Gate, ScenarioResult


@dataclass(frozen=True)
class DOBCSchedule:
    """The DOBC of ``invert.h5`` with its speed schedule (rule ``dobc_schedule_rule``,
    :data:`ambdesign.stages.invert.SCHEDULE_RULE`): the filter (Q, R_u, R_y) and the speeds it is
    declared valid at, ``speed_min_hz`` to ``speed_max_hz`` (an artefact written before the
    schedule: every speed, as its stage claimed)."""

    systems: tuple
    speed_min_hz: float = 0.0
    speed_max_hz: float = float("inf")
    rule: str = ""

    @classmethod
    def of(cls, iv) -> "DOBCSchedule":
        """From an :class:`ambdesign.artefacts.InvertArtefact` (its ``dobc_systems`` and its
        ``dobc_speed_min_hz`` / ``dobc_speed_max_hz`` / ``dobc_schedule_rule`` metrics)."""
        m = iv.metrics
        return cls(iv.dobc_systems(), float(m.get("dobc_speed_min_hz", 0.0)),
                   float(m.get("dobc_speed_max_hz", float("inf"))), str(m.get("dobc_schedule_rule", "")))

    def at(self, speed_hz: float) -> tuple:
        """(Q, R_u, R_y) of the filter for ``speed_hz``; :class:`DesignUnavailable` where the
        schedule declares the DOBC unavailable."""
        if not self.speed_min_hz <= speed_hz <= self.speed_max_hz:
            raise DesignUnavailable(f"dobc: the invert stage's speed schedule ({self.rule}) declares the DOBC "
                                    f"valid at {self.speed_min_hz:g}-{self.speed_max_hz:g} Hz only, not at {speed_hz:g} Hz")
        return self.systems


def _split(sys_, m):
    """[u, y] -> r as a strictly proper u part and a y part (no algebraic loop through u)."""
    import control as ct

    A, B, C, D = (np.asarray(x, float) for x in (sys_.A, sys_.B, sys_.C, sys_.D))
    if np.any(D[:, :m]):
        raise ValueError("the residual generator has a direct feedthrough from u")
    return ct.ss(A, B[:, :m], C, np.zeros((C.shape[0], m)), sys_.dt), ct.ss(A, B[:, m:], C, D[:, m:], sys_.dt)


def _moving_average_bank(k: int, n: int, dt: float):
    """T(z) of eq. 4.21 on each of n channels (:func:`ambdesign.detect.decision.moving_average`)."""
    import control as ct

    from ..detect.decision import moving_average

    return ct.append(*([moving_average(k, dt)] * n))


def run_dobc(sp, K, dobc_sys, bank, dist, dt, substeps, noise_std_um, seed, x0, with_dobc: bool):
    n = len(dist)
    rng = np.random.default_rng(seed)
    d = Diagram(dt)
    d.exogenous("dist", dist)
    d.exogenous("noise", noise_std_um * rng.standard_normal((n, 4)))
    d.constant("f_ext", np.zeros(4))
    d.constant("speed", [0.0])
    d.constant("angle", [0.0])
    d.gain("plant_in", np.hstack([np.eye(4), np.eye(4)]), ["u", "dist"], ["u_plant"])
    add_plant(d, sp, substeps, "u_plant", "f_ext", "noise", "speed", "angle", "y", "i", "gap", x0=x0.get("plant"))
    d.gain("err", -np.eye(4), ["y"], ["e"])
    d.lti("K", K, ["e"], ["u_lqgi"], x0=x0.get("K"))
    log = ["y", "u", "gap"]
    if with_dobc:
        Q, Ru, Ry = dobc_sys
        nr = Ru.noutputs
        # both observers run on the deviation from the levitation operating point u0 (gravity):
        # the integral action holds the static load, the DOBC targets what varies
        d.constant("u0", bank.u0)
        d.gain("u_dev", np.hstack([np.eye(4), -np.eye(4)]), ["u", "u0"], ["u_dev_o"])
        d.lti("dobc_Ru", Ru, ["u_dev_o"], ["dobc_ru"])
        d.lti("dobc_Ry", Ry, ["y"], ["dobc_ry"])
        d.gain("dobc_r", np.hstack([np.eye(nr), np.eye(nr)]), ["dobc_ru", "dobc_ry"], ["dobc_r0"])
        d.lti("dobc_Q", Q, ["dobc_r0"], ["d_hat"])
        # decision on the GTDF residuals (eq. 4.21)
        Rb_u, Rb_y = bank.split
        d.lti("bank_Ru", Rb_u, ["u_dev_o"], ["bank_ru"])
        d.lti("bank_Ry", Rb_y, ["y"], ["bank_ry"])
        nb = Rb_u.noutputs
        d.gain("bank_r", np.hstack([np.eye(nb), np.eye(nb)]), ["bank_ru", "bank_ry"], ["bank_r_o"])
        d.product("bank_r2", "bank_r_o", "bank_r_o", "bank_r2_o")
        # ||r_i||^2 per filter (sizes from detect.h5), minus eps_i^2, times a huge gain, into [0, 1]
        S = np.zeros((4, nb))
        off = 0
        for i, sz in enumerate(bank.sizes):
            S[i, off:off + sz] = 1.0
            off += sz
        d.gain("bank_n2", S, ["bank_r2_o"], ["bank_n2_o"])  # ||r_i||^2
        if bank.norm_window > 1:  # the norm over the last norm_window samples (detect.closedloop.decisions)
            d.lti("bank_nw", _moving_average_bank(bank.norm_window, 4, dt), ["bank_n2_o"], ["bank_n2w_o"], realise="as_is")
            n2 = "bank_n2w_o"
        else:
            n2 = "bank_n2_o"
        d.constant("eps2", bank.eps ** 2)
        d.gain("beta_pre", np.hstack([1e12 * np.eye(4), -1e12 * np.eye(4)]), [n2, "eps2"], ["beta_pre_o"])
        d.saturation("beta", "beta_pre_o", "beta_o", 0.0, 1.0)
        d.lti("alpha", _moving_average_bank(bank.window, 4, dt), ["beta_o"], ["alpha_o"], realise="as_is")
        d.product("s", "alpha_o", "d_hat", "s_o")
        d.gain("u_sum", np.hstack([np.eye(4), -np.eye(4)]), ["u_lqgi", "s_o"], ["u"])
        log += ["alpha_o", "s_o", "d_hat"]
    else:
        d.gain("u_sum", np.eye(4), ["u_lqgi"], ["u"])
    return d.run(n, log=log)


def _tone_amplitudes(y, f_hz, dt, sl):
    t = np.arange(y.shape[0])[sl] * dt
    return np.array([2 * np.abs((y[sl] * np.exp(-2j * np.pi * f * t)[:, None]).mean(axis=0)) for f in f_hz])


def alarms_before_onset(alpha: np.ndarray, arm: int, onset: int, alarm: float) -> int:
    """Samples in [arm, onset) at which any detector's activation alpha_i reaches ``alarm``
    (0: the DOBC compensates nothing before a disturbance exists).  The test that stays
    meaningful when every channel is disturbed, where "the undisturbed detectors stay off" has
    no channel to test."""
    return int((alpha[arm:onset] >= alarm).any(axis=1).sum())


def band_noise(n: int, band_hz, rms: float, dt: float, rng) -> np.ndarray:
    """(n,) Gaussian noise flat over ``band_hz`` (Hz) and zero outside it (white noise with its
    DFT bins outside the band removed), scaled to the rms ``rms``."""
    X = np.fft.rfft(rng.standard_normal(n))
    f = np.fft.rfftfreq(n, dt)
    X[(f < band_hz[0]) | (f > band_hz[1])] = 0.0
    x = np.fft.irfft(X, n)
    return rms * x / np.sqrt(np.mean(x ** 2))


def disturbance(sc, dt: float) -> np.ndarray:
    """(N, 4) input disturbance (V) of a dobc scenario, switched on at ``onset_s``: each tone, and
    each band-limited noise (:func:`band_noise`, its own stream of the scenario's seed)."""
    n = int(round(sc.duration_s / dt))
    k0 = int(round(sc.onset_s / dt))
    t = np.arange(n) * dt
    dist = np.zeros((n, 4))
    for j, ds in enumerate(sc.disturbances):
        if ds.kind == "tone":
            dist[k0:, ds.channel - 1] += ds.amplitude_v * np.sin(2 * np.pi * ds.freq_hz * (t[k0:] - sc.onset_s))
        else:
            dist[k0:, ds.channel - 1] += band_noise(n - k0, ds.band_hz, ds.amplitude_v, dt,
                                                    np.random.default_rng([sc.seed, 1000 + j]))
    return dist


def predicted_reductions(sc, dist, sl, dobc_sys, model, K, dt) -> dict:
    """The design's prediction (eq. 4.17 on the identified ``model``, the DOBC on the disturbed
    channels, alpha_i = 1 there and 0 elsewhere) of what :func:`dobc` measures: per tone frequency
    (Hz) the reduction of the output tone, or under ``"band"`` the reduction of the output power
    for the disturbance's own spectrum over the score window ``sl``.  ``dobc_sys`` = (Q, Ru, Ry)."""
    from ..invert import dobc as db

    Q, Ru, Ry = dobc_sys
    est = db.DOBC("verify", Q, Ru, Ry, np.nan, np.nan, [])
    alpha = np.zeros(4)
    alpha[sorted({ds.channel - 1 for ds in sc.disturbances})] = 1.0
    if sc.disturbances[0].kind == "tone":
        out = {}
        for f in sorted({ds.freq_hz for ds in sc.disturbances}):
            d = np.zeros(4)
            for ds in sc.disturbances:
                d[ds.channel - 1] += ds.amplitude_v if ds.freq_hz == f else 0.0
            G0, G = db.disturbance_maps(est, model, K, [f], alpha)
            out[f] = float(db.tone_reduction_db(G0, G, d)[0])
        return out
    x = dist[sl] - dist[sl].mean(axis=0)
    D = np.fft.rfft(x, axis=0)
    f = np.fft.rfftfreq(len(x), dt)
    lo = min(ds.band_hz[0] for ds in sc.disturbances)
    hi = max(ds.band_hz[1] for ds in sc.disturbances)
    keep = (f >= 0.5 * lo) & (f <= min(2 * hi, 0.5 / dt * 0.99)) & (f > 0)
    G0, G = db.disturbance_maps(est, model, K, f[keep], alpha)
    return {"band": db.band_reduction_db(G0, G, D[keep])}


def _measured(sc, base_y, comp_y, dt, sl) -> dict:
    """What the scenario measures: per tone frequency the reduction of the output tone amplitude
    (all four outputs), or under ``"band"`` the reduction of the output rms over the window."""
    if sc.disturbances[0].kind == "tone":
        freqs = sorted({ds.freq_hz for ds in sc.disturbances})
        A0, A1 = _tone_amplitudes(base_y, freqs, dt, sl), _tone_amplitudes(comp_y, freqs, dt, sl)
        return {f: float(-20 * np.log10(np.linalg.norm(a1) / np.linalg.norm(a0))) for f, a0, a1 in zip(freqs, A0, A1)}
    y0, y1 = base_y[sl] - base_y[sl].mean(axis=0), comp_y[sl] - comp_y[sl].mean(axis=0)
    return {"band": float(20 * np.log10(np.sqrt(np.mean(y0 ** 2)) / np.sqrt(np.mean(y1 ** 2))))}


def _prediction_gates(sc, measured: dict, predicted: dict) -> tuple[dict, dict]:
    """(gates, metrics) of the measured reduction against the prediction: within
    :func:`ambdesign.invert.dobc.prediction_tolerance_db` of it for the scenario's ``model_error``."""
    from ..invert.dobc import prediction_tolerance_db

    gates, metrics = {}, {}
    for k, pred in predicted.items():
        tag = "band" if k == "band" else f"{k:g}hz"
        metrics[f"predicted_reduction_db_{tag}"] = pred
        metrics[f"reduction_minus_predicted_db_{tag}"] = measured[k] - pred
        if sc.model_error is not None:
            tol = float(prediction_tolerance_db(pred, sc.model_error))
            metrics[f"prediction_tolerance_db_{tag}"] = tol
            gates[f"reduction_vs_prediction_{tag}"] = Gate(abs(measured[k] - pred), tol, "<=", "dB")
    return gates, metrics


def dobc(sc, dsys, bank, sp, K, dt, substeps, noise_std_um, clearance_um, alarm, model=None, decimate=10) -> ScenarioResult:
    """``dsys`` = (Q, Ru, Ry) of ``invert.h5`` (python-control systems); ``model`` the identified
    (A, B, C, D), for the prediction gates (:func:`predicted_reductions`; none without it)."""
    dist = disturbance(sc, dt)
    n, k0 = len(dist), int(round(sc.onset_s / dt))
    x0 = ex.levitated_state(sp, K, dt, substeps, 0.5)
    base = run_dobc(sp, K, dsys, bank, dist, dt, substeps, noise_std_um, sc.seed, x0, False)
    comp = run_dobc(sp, K, dsys, bank, dist, dt, substeps, noise_std_um, sc.seed, x0, True)
    # final window: a whole number of periods of every tone (1 s holds integer periods of 20/40/80 Hz)
    w = int(round(sc.score_window_s / dt))
    sl = slice(n - w, n)
    measured = _measured(sc, base["y"], comp["y"], dt, sl)
    red = list(measured.values())
    alpha = comp["alpha_o"]
    ch = sorted({ds.channel - 1 for ds in sc.disturbances})
    after = slice(k0 + int(round(sc.transient_s / dt)), n)
    active = [bool(alpha[after, i].min() >= alarm) if i in ch else False for i in range(4)]
    off = [bool(alpha[after, i].max() < alarm) for i in range(4) if i not in ch]
    arm = int(round(bank.dec.arm_s / dt))
    quiet = alarms_before_onset(alpha, arm, k0, alarm)
    tr = slice(k0, k0 + int(round(sc.transient_s / dt)))
    transient = float(np.abs(comp["y"][tr]).max())
    transient_base = float(np.abs(base["y"][tr]).max())
    gates = {
        "disturbed_detectors_active": Gate(float(all(active[i] for i in ch)), 1.0, ">="),
        # every channel's detector stays below the alarm level between arming and the onset
        # (the compensation must not switch on while nothing is disturbed)
        "detectors_off_before_onset": Gate(quiet, 0.0, "<=", "samples"),
        ("reduction_db_worst_tone" if "band" not in measured else "reduction_db_band"):
            Gate(min(red), sc.reduction_min_db, ">=", "dB"),
        "activation_transient_ratio": Gate(transient / transient_base, sc.transient_max_ratio, "<="),
    }
    pg, pm = _prediction_gates(sc, measured, predicted_reductions(sc, dist, sl, dsys, model, K, dt)) if model is not None \
        else ({}, {})
    gates.update(pg)
    if off:  # a channel left undisturbed must stay off; with all four disturbed there is none to test
        gates["undisturbed_detectors_off"] = Gate(float(all(off)), 1.0, ">=")
    if clearance_um is not None:  # None: a linear plant file, which models no touchdown bearing
        gates["no_touchdown"] = Gate(max(float(base["gap"].max()), float(comp["gap"].max())), clearance_um, "<", "um")
    metrics = {(f"reduction_db_{f:g}hz" if f != "band" else "reduction_db_band"): r for f, r in measured.items()}
    metrics.update(pm)
    metrics.update({"undisturbed_channels": float(4 - len(ch)), "alarm_samples_before_onset": float(quiet)})
    metrics.update({f"alpha_final_{i + 1}": float(alpha[-1, i]) for i in range(4)})
    metrics.update({"activation_transient_um": transient, "lqgi_transient_window_peak_um": transient_base,
                    "lqgi_peak_um": float(np.abs(base["y"][k0:]).max()),
                    "dobc_peak_um_after_transient": float(np.abs(comp["y"][after]).max())})
    first = [float(np.argmax(alpha[k0:, i] >= alarm) * dt) if alpha[k0:, i].max() >= alarm else None for i in range(4)]
    metrics.update({f"activation_delay_s_{i + 1}": first[i] for i in range(4)})
    s = slice(None, None, decimate)
    series = dict(t=(np.arange(n) * dt)[s], y_lqgi=base["y"][s], y_dobc=comp["y"][s], alpha=alpha[s], dist=dist[s], s=comp["s_o"][s],
                  d_hat=comp["d_hat"][s])
    return ScenarioResult(sc.name, gates, metrics, series)


# ------------------------------------------------------------- registration ------------------
#: The speed (Hz) of every dobc scenario: they run at standstill (:func:`run_dobc`, the recipe's
#: DOBCScenario has no speed key), so they use the schedule's filter for standstill.
SCENARIO_SPEED_HZ = 0.0


def _run_dobc(sc, c):
    dsys = c.design("dobc")
    dsys = dsys.at(SCENARIO_SPEED_HZ) if isinstance(dsys, DOBCSchedule) else dsys
    return dobc(sc, dsys, c.design("detect bank"), c.plant, c.design("lqgi"), c.dt, c.substeps,
                c.noise_std_um, c.clearance_um, c.alarm_level, c.design("identified model"))


def _dobc_figure(fig_dir, sc, res, c):
    from ..figures.verify import dobc as figure

    figure(fig_dir / f"verify_{sc.name}.png", res.series, sc, c.plant_label)


def _register():
    from .registry import register

    register("dobc", _run_dobc, _dobc_figure, needs=("dobc", "detect bank", "lqgi", "identified model"), linear_plant=True)


_register()
