"""Stage ``stabilise`` (thesis ch. 2.1, eqs. 6.3/6.4): the LQGi and the gentler lift-off LQGi.

Design sees the identified model and the measured FRD (both from ``identify.h5``).  The safety
gate then checks, before anything is written, the closed loop with the identified model and, as a
labelled truth check, with the high-order plant at every recipe speed (from ``plant.h5``).
"""

from __future__ import annotations

from pathlib import Path

import control as ct
import numpy as np

from ..artefact import System, read_artefact, write_artefact
from ..bench.spindle import INPUT_NAMES, INPUT_UNITS, OUTPUT_NAMES, OUTPUT_UNITS
from ..errors import GateError
from ..figures import pole_map, sv_plot
from ..lti import freqresp
from ..recipe import Recipe, section_sha256
from ..stabilise.robust import resonance_grid, sensitivity_figures
from ..stabilise.search import PARAMS, DesignSet, search, weights
from .context import StageContext
from .plant import speed_key

SCHEMA = "ambdesign.stabilise"
E_NAMES = [f"e{i}" for i in range(1, 5)]


def recipe_hash(r: Recipe) -> str:
    return section_sha256(r.stabilise)


def _rho(P, K) -> float:
    return float(np.max(np.abs(ct.feedback(P, K).poles())))


def run(ctx: StageContext) -> Path:
    spec = ctx.recipe.stabilise
    ident = read_artefact(ctx.input_files["identify"], "ambdesign.identify", required_systems=["model"],
                          required=["frd/freq_hz", "frd/P_re", "frd/P_im"])
    m = ident.systems["model"]
    dt = m.dt
    model = (m.A, m.B, m.C, m.D)
    f_frd = ident.data["frd/freq_hz"]
    P_frd = ident.data["frd/P_re"] + 1j * ident.data["frd/P_im"]
    ds = DesignSet(model, dt, f_frd, P_frd, spec.mode_shift_fraction, spec.nyquist_phase_max_deg)
    chosen = {}
    tables = {}
    for name, goal in (("lqgi", spec.lqgi), ("liftoff", spec.liftoff)):
        ctx.log(f"{name}: searching LQGi weights (bandwidth >= {goal.bandwidth_min_hz:g} Hz)")
        best, cands = search(ds, goal.search, goal.bandwidth_min_hz, log=ctx.log)
        if not best.feasible:
            raise GateError(f"stabilise.{name}: no feasible LQGi among the candidates (best: {best.why}); "
                            "widen stabilise.{name}.search bounds or check the identified model")
        chosen[name] = best
        tables[name] = np.array([np.concatenate([c.lg, [c.score, float(c.feasible)]]) for c in cands])
        ctx.log(f"{name}: score {best.score:.2f} dB, FRD per-axis peak {best.frd['peak_axis_db']:.2f} dB, "
                f"bandwidth {best.model[0]['bandwidth_hz']:.1f} Hz")

    # ---- safety gate: identified model and the high-order plant at every speed (truth check) --
    plant = read_artefact(ctx.input_files["plant"], "ambdesign.plant")
    truths = {k: s for k, s in plant.systems.items() if k.startswith("truth_") and not k.startswith("truth_force_")}
    shown = {"truth_0hz", speed_key(float(np.max(plant.data.get("truth/speeds_hz", [0.0]))))}
    f_dense = ds.f_dense
    gate = {}
    for name, c in chosen.items():
        K = c.lqgi.controller
        rho_model = _rho(ct.ss(*model, dt), K)
        if rho_model >= 1:
            raise GateError(f"stabilise.{name}: closed loop with the identified model is unstable (rho {rho_model:.5f})")
        worst = {"rho": 0.0, "peak": -np.inf, "sv": -np.inf, "disk": [], "bw": [], "in_axis": [], "in_sv": [], "pm": []}
        for key, T in truths.items():
            Pt = (T.A, T.B, T.C, T.D)
            rho = _rho(ct.ss(*Pt, dt), K)
            if rho >= 1:
                raise GateError(f"stabilise.{name}: unstable with the high-order plant {key} "
                                f"(spectral radius {rho:.5f}); nothing written")
            fg = resonance_grid(f_dense, ct.feedback(ct.ss(*Pt, dt), K).poles(), dt)
            fig = sensitivity_figures(freqresp(Pt, fg, dt), freqresp(K, fg, dt), fg)
            if fig["peak_axis_db"] > spec.sensitivity_gate_db:
                raise GateError(f"stabilise.{name}: per-axis sensitivity peak {fig['peak_axis_db']:.2f} dB at "
                                f"{fig['peak_axis_hz']:.0f} Hz with the high-order plant {key} exceeds the gate "
                                f"{spec.sensitivity_gate_db:g} dB (ISO 14839-3 zone A/B); nothing written")
            worst["rho"] = max(worst["rho"], rho)
            if fig["peak_axis_db"] > worst["peak"]:
                worst.update(peak=fig["peak_axis_db"], peak_hz=fig["peak_axis_hz"], case=key, fig=fig)
            worst["sv"] = max(worst["sv"], fig["peak_sv_db"])
            worst["disk"].append(min(fig["disk_gain_margin_db"]))
            worst["pm"].append(min(fig["disk_phase_margin_deg"]))
            worst["bw"].append(fig["bandwidth_hz"])
            worst["in_axis"].append(fig["input_peak_axis_db"])
            worst["in_sv"].append(fig["input_peak_sv_db"])
        if not truths:  # measured data only: the design-side figures are all there is
            fig = c.model[0]
            worst.update(rho=rho_model, peak=max(fig["peak_axis_db"], c.frd["peak_axis_db"]), peak_hz=fig["peak_axis_hz"],
                         sv=fig["peak_sv_db"], disk=[min(fig["disk_gain_margin_db"])], bw=[fig["bandwidth_hz"]],
                         pm=[min(fig["disk_phase_margin_deg"])], in_axis=[fig["input_peak_axis_db"]],
                         in_sv=[fig["input_peak_sv_db"]],
                         case="identified model and FRD (no truth plant)")
            if worst["peak"] > spec.sensitivity_gate_db:
                raise GateError(f"stabilise.{name}: per-axis sensitivity peak {worst['peak']:.2f} dB on the model/FRD "
                                f"exceeds the gate {spec.sensitivity_gate_db:g} dB; nothing written")
        gate[name] = dict(rho_model=rho_model, **worst)
        ctx.log(f"{name}: {'truth' if truths else 'model/FRD'} check passed: rho {worst['rho']:.5f}, per-axis peak "
                f"{worst['peak']:.2f} dB ({worst['case']}, {worst['peak_hz']:.0f} Hz)")

    L = chosen["lqgi"]
    g = gate["lqgi"]
    model_fig = L.model[0]
    metrics = {
        "spectral_radius_model": g["rho_model"],
        "spectral_radius_truth": g["rho"],
        "sensitivity_peak_db": g["peak"],
        "sensitivity_peak_hz": g["peak_hz"],
        "sensitivity_peak_sv_db": g["sv"],
        "sensitivity_bandwidth_hz": float(min(g["bw"])),
        "disk_margin_db_min": float(min(g["disk"])),
        "disk_phase_margin_deg_min": float(min(g["pm"])),
        "input_sensitivity_peak_db": float(max(g["in_axis"])),
        "input_sensitivity_peak_sv_db": float(max(g["in_sv"])),
        "sensitivity_target_db": spec.sensitivity_target_db,
        "sensitivity_target_met": int(g["peak"] <= spec.sensitivity_target_db),
        "design_sensitivity_peak_frd_db": L.frd["peak_axis_db"],
        "design_sensitivity_peak_model_db": model_fig["peak_axis_db"],
        "design_sensitivity_peak_sv_model_db": model_fig["peak_sv_db"],
        "design_bandwidth_hz": model_fig["bandwidth_hz"],
        "design_disk_margin_db": model_fig["disk_gain_margin_db"],
        "design_disk_phase_margin_deg": model_fig["disk_phase_margin_deg"],
        "design_nyquist_consistency_deg": L.nyquist_deg,
        "liftoff_sensitivity_peak_db": gate["liftoff"]["peak"],
        "liftoff_spectral_radius_truth": gate["liftoff"]["rho"],
        "liftoff_bandwidth_hz": float(min(gate["liftoff"]["bw"])),
        "liftoff_disk_margin_db_min": float(min(gate["liftoff"]["disk"])),
        "handover_s": spec.handover_s,
        "truth_checked": int(bool(truths)),
    }
    systems, data = {}, {}
    for name, c in chosen.items():
        K = c.lqgi.controller
        systems[name] = System.from_matrices(K.A, K.B, K.C, K.D, dt, E_NAMES, INPUT_NAMES, OUTPUT_UNITS, INPUT_UNITS)
        for k in ("K0", "Ki", "L0"):
            data[f"{name}/{k}"] = getattr(c.lqgi, k)
        data[f"{name}/log10_weights"] = c.lg
        data[f"{name}/candidates"] = tables[name]
    for key, sys_ in (("G_r1", L.lqgi.maps_r1()), ("G_r2", L.lqgi.maps_r2())):
        names = ["r1_" + str(i) for i in range(1, 5)] if key == "G_r1" else ["r2_" + str(i) for i in range(1, 5)]
        systems[key] = System.from_matrices(sys_.A, sys_.B, sys_.C, sys_.D, dt, names, INPUT_NAMES + OUTPUT_NAMES,
                                            ["um"] * 4 if key == "G_r1" else ["V"] * 4, INPUT_UNITS + OUTPUT_UNITS)
    data["candidate_columns"] = np.array(PARAMS + ["score", "feasible"], dtype="S")
    data["lqgi/weights_json"] = np.array(str(weights(L.lg)), dtype="S")

    # ---- figures: singular values of S and T (model and truth), closed-loop poles -----------
    Kd = freqresp(L.lqgi.controller, f_dense, dt)
    curves = []
    for lab, Pm in [("model", freqresp(model, f_dense, dt))] + [
            (k, freqresp((T.A, T.B, T.C, T.D), f_dense, dt)) for k, T in truths.items() if k in shown]:
        S = np.linalg.inv(np.eye(4) + Pm @ Kd)
        curves.append((lab, S, np.eye(4) - S))
    sv_plot(ctx.figures / "stabilise_sensitivity.png", f_dense, curves,
            f"{ctx.recipe.name}: LQGi output sensitivity S and complementary sensitivity T (max singular value)")
    poles = {"model + LQGi": ct.feedback(ct.ss(*model, dt), L.lqgi.controller).poles()}
    for k, T in truths.items():
        if k in shown:
            poles[f"{k} + LQGi"] = ct.feedback(ct.ss(T.A, T.B, T.C, T.D, dt), L.lqgi.controller).poles()
    pole_map(ctx.figures / "stabilise_poles.png", poles, "closed-loop poles (z-plane)")
    return write_artefact(ctx.out_dir / "stabilise.h5", SCHEMA, recipe_sha256=ctx.recipe_hash, inputs=ctx.input_files,
                          metrics=metrics, systems=systems, data=data,
                          attrs={"controller_convention": "input e = r - y (um), output u (V)"})
