"""Stage ``verify``: every scenario of the recipe in closed loop against the truth plant
(nonlinear bench spindle with noise).  Writes ``verify.h5`` and ``verify.json`` (each gate with
pass/fail and its measured value) even when a gate fails; the CLI then exits 1."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np

from ..artefact import read_artefact, write_artefact
from ..bench.spindle import build_spindle
from ..errors import GateError, RecipeError
from ..figures import time_series
from ..recipe import BenchPlant, FEPlant, Recipe, section_sha256
from ..verify import afc_scenarios as ascn
from ..verify import detect_scenarios as dscn
from ..verify import dobc_scenarios as bscn
from ..verify import scenarios as scn
from .context import StageContext

SCHEMA = "ambdesign.verify"


def recipe_hash(r: Recipe) -> str:
    return section_sha256(r.verify, r.plant, r.dt_s, r.detect)


def run(ctx: StageContext) -> Path:
    r = ctx.recipe
    if not isinstance(r.plant, (BenchPlant, FEPlant)) and r.verify.scenarios:
        raise RecipeError(
            f"{ctx.recipe_path}: verify.scenarios: the scenarios run on the nonlinear bench truth plant; "
            "with plant.source = file there is none to verify against (set verify.scenarios: [])")
    plant = read_artefact(ctx.input_files["plant"], "ambdesign.plant", required_systems=["initial"])
    stab = read_artefact(ctx.input_files["stabilise"], "ambdesign.stabilise", required_systems=["lqgi", "liftoff"])
    sp = build_spindle(r.plant) if r.verify.scenarios else None
    bank = None
    if any(sc.kind in ("fault", "healthy", "dobc") for sc in r.verify.scenarios):
        det = read_artefact(ctx.input_files["detect"], "ambdesign.detect",
                            required=["threshold", "u0", "window_samples", "residual_sizes"])
        bank = dscn.DetectBank(det, r.detect.decision)
    ident_model = None
    afc_design = None
    if any(sc.kind == "spin" for sc in r.verify.scenarios):
        afc_design = ascn.AFCDesign(read_artefact(ctx.input_files["afc"], "ambdesign.afc",
                                                  required_systems=["lqgi_r1", "F_R", f"G_ur{r.afc.configuration}"]))
    results = []
    for sc in r.verify.scenarios:
        ctx.log(f"scenario {sc.name} ({sc.kind})")
        common = (r.dt_s, r.plant.substeps, r.plant.sensors.noise_std_um, r.plant.amplifier.command_limit_v)
        if sc.kind == "levitate":
            res = scn.levitate(sc, sp, plant.systems["initial"].to_control(), *common)
            title = "lift from the touchdown bearings with the initial controller and hold"
        elif sc.kind == "liftoff_lqgi":
            res = scn.liftoff_lqgi(sc, sp, stab.systems["liftoff"].to_control(), stab.systems["lqgi"].to_control(),
                                   float(stab.metrics["handover_s"]), *common)
            title = "lift with the lift-off LQGi, hand over to the LQGi, hold"
        elif sc.kind == "step_force":
            res = scn.step_force(sc, sp, stab.systems["lqgi"].to_control(), *common)
            title = f"step force {sc.force_n:g} N on actuator axis {sc.axis} with the LQGi"
        elif sc.kind == "dobc":
            inv = read_artefact(ctx.input_files["invert"], "ambdesign.invert")
            if "dobc_Q" not in inv.systems:
                why = inv.data.get("dobc_unavailable_reason", b"not designed")
                raise GateError(f"{ctx.input_files['invert']}: no DOBC to verify in scenario {sc.name}: the invert stage's "
                                f"safety gate refused it ({np.asarray(why).astype(str)})")
            K = stab.systems["lqgi"].to_control()
            res = bscn.dobc(sc, inv, bank, sp, K, r.dt_s, r.plant.substeps, r.plant.sensors.noise_std_um,
                            sp.clearance_m * 1e6, r.detect.decision.alarm_level)
            _dobc_figure(ctx.figures / f"verify_{sc.name}.png", res, sc)
            results.append(res)
            for gname, g in res.gates.items():
                ctx.log(f"  {'PASS' if g.passed else 'FAIL'} {gname}: {g.value:.4g} {g.op} {g.limit:.4g} {g.unit}")
            continue
        elif sc.kind == "spin":
            K = stab.systems["lqgi"].to_control()
            res = ascn.spin(sc, afc_design, sp, K, r.dt_s, r.plant.substeps, sp.clearance_m * 1e6, np.asarray(sp.ki))
            _spin_figures(ctx, sc, res)
            results.append(res)
            for gname, g in res.gates.items():
                ctx.log(f"  {'PASS' if g.passed else 'FAIL'} {gname}: {g.value:.4g} {g.op} {g.limit:.4g} {g.unit}")
            continue
        elif sc.kind in ("fault", "healthy"):
            K = stab.systems["lqgi"].to_control()
            if sc.kind == "fault":
                if sc.plant == "model":
                    if ident_model is None:
                        ident_model = _identified_model(ctx)
                    res = dscn.fault(sc, bank, ident_model, K, r.dt_s, 1, 0.0, None)
                else:
                    res = dscn.fault(sc, bank, sp, K, r.dt_s, r.plant.substeps, r.plant.sensors.noise_std_um,
                                     sp.clearance_m * 1e6)
                title = (f"faults on channels {sorted({f.channel for f in sc.faults})}, "
                         f"{'identified model, no noise' if sc.plant == 'model' else 'truth plant, noise'}")
            else:
                res = dscn.healthy(sc, bank, sp, K, r.dt_s, r.plant.substeps, r.plant.sensors.noise_std_um)
                title = "healthy: noise only, LQGi at standstill (truth plant)"
            _detect_figure(ctx.figures / f"verify_{sc.name}.png", res, f"{sc.name}: {title}")
            results.append(res)
            for gname, g in res.gates.items():
                ctx.log(f"  {'PASS' if g.passed else 'FAIL'} {gname}: {g.value:.4g} {g.op} {g.limit:.4g} {g.unit}")
            continue
        panels = [dict(y=res.series["y"], labels=["y1", "y2", "y3", "y4"], ylabel="position (um)"),
                  dict(y=res.series["gap"], labels=["front", "rear"], ylabel="radial at touchdown (um)",
                       hlines=[sp.clearance_m * 1e6]),
                  dict(y=res.series["u"], labels=["u1", "u2", "u3", "u4"], ylabel="command (V)")]
        time_series(ctx.figures / f"verify_{sc.name}.png", res.series["t"], panels,
                    f"{sc.name}: {title} (truth plant, noise)")
        results.append(res)
        for gname, g in res.gates.items():
            ctx.log(f"  {'PASS' if g.passed else 'FAIL'} {gname}: {g.value:.4g} {g.op} {g.limit:.4g} {g.unit}")
    passed = all(x.passed for x in results)
    report = {
        "recipe": str(ctx.recipe_path),
        "passed": passed,
        "scenarios": {x.name: {"passed": x.passed, "gates": {k: g.as_dict() for k, g in x.gates.items()},
                               "metrics": x.metrics} for x in results},
    }
    metrics = {"passed": float(passed), "gates_total": float(sum(len(x.gates) for x in results)),
               "gates_failed": float(sum(not g.passed for x in results for g in x.gates.values()))}
    data = {}
    for x in results:
        for k, v in x.metrics.items():
            metrics[f"{x.name}.{k}"] = v
        for k, g in x.gates.items():
            metrics[f"{x.name}.gate.{k}"] = g.value if np.isfinite(g.value) else 1e300
        for k, v in x.series.items():
            data[f"scenarios/{x.name}/{k}"] = v
    out = write_artefact(ctx.out_dir / "verify.h5", SCHEMA, recipe_sha256=ctx.recipe_hash, inputs=ctx.input_files,
                         metrics=metrics, data=data, attrs={"passed": passed})
    _write_json(ctx.out_dir / "verify.json", report)
    return out


def _dobc_figure(path, res, sc):
    """Figs. 4.10/4.11: outputs with LQGi alone and with the DOBC, activations, disturbance and
    its gain-scheduled estimate s = alpha d_hat."""
    s = res.series
    tones = ", ".join(f"{d.freq_hz:g} Hz on ch{d.channel}" for d in sc.disturbances)
    panels = [dict(y=s["y_lqgi"], labels=["y1", "y2", "y3", "y4"], ylabel="y, LQGi alone (um)"),
              dict(y=s["y_dobc"], labels=["y1", "y2", "y3", "y4"], ylabel="y, LQGi + DOBC (um)"),
              dict(y=s["alpha"], labels=["alpha1", "alpha2", "alpha3", "alpha4"], ylabel="activation"),
              dict(y=np.column_stack([s["dist"][:, 0], s["s"][:, 0]]), labels=["d1", "s1 = alpha1 d_hat1"], ylabel="channel 1 (V)")]
    time_series(path, s["t"], panels, f"{sc.name}: {tones} (truth plant, noise)")


def _spin_figures(ctx, sc, res):
    """Figs. 6.16-6.19: speed and synchronous control effort over time, PSD at constant speed,
    spectrograms of u1 (LQGi alone and IAFC), and the decay against the prediction."""
    import matplotlib.pyplot as plt

    from ..figures import _save

    s = res.series
    runs = [k[:-5] for k in s if k.endswith("_sync")]
    fig, axes = plt.subplots(2, 2, figsize=(13, 8))
    ax = axes[0, 0]
    for k in runs:
        ax.plot(s["t_win"], 20 * np.log10(np.maximum(s[f"{k}_sync"], 1e-12)), lw=0.8, label=k)
    ax2 = ax.twinx()
    ax2.plot(s["t"], s["speed"], "k:", lw=0.8)
    ax2.set_ylabel("speed (Hz)")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("synchronous |u| (dB V)")
    ax.legend(fontsize=7)
    ax.grid(True, lw=0.3)
    ax.set_title("synchronous control effort (spectrogram ridge, Figs. 6.16, 6.19)", fontsize=9)
    ax = axes[0, 1]
    for k in runs:
        ax.semilogy(s["psd_f"], s[f"{k}_psd"], lw=0.7, label=k)
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("PSD of u1 (V^2/Hz)")
    ax.set_title(f"PSD of u1 at constant speed {sc.speed_hz:g} Hz (Fig. 6.18)", fontsize=9)
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=7)
    for ax, k in ((axes[1, 0], "lqgi"), (axes[1, 1], "iafc")):
        if f"{k}_spec" in s:
            ax.pcolormesh(s["spec_t"], s["spec_f"], 10 * np.log10(np.maximum(s[f"{k}_spec"], 1e-16)), shading="auto",
                          vmin=-120, vmax=-20)
            ax.set_xlabel("time (s)")
            ax.set_ylabel("frequency (Hz)")
            ax.set_title(f"spectrogram of u1, {k} (Fig. 6.19)", fontsize=9)
        elif k == "iafc" and "decay_env" in s:
            ax.semilogy(s["decay_t"], s["decay_env"], label="measured envelope")
            ax.semilogy(s["decay_t"], s["decay_pred"], "k--", label="predicted dominant pole")
            ax.set_xlabel("time after switch-on (s)")
            ax.set_ylabel("synchronous |u| (V)")
            ax.set_title("IAFC decay at constant speed", fontsize=9)
            ax.legend(fontsize=7)
            ax.grid(True, which="both", lw=0.3)
        else:
            ax.axis("off")
    fig.suptitle(f"{sc.name}: unbalance through {sc.profile} to {sc.speed_hz:g} Hz (truth plant, noise {sc.noise_std_um:g} um)")
    fig.tight_layout()
    _save(fig, ctx.figures / f"verify_{sc.name}.png")
    if "decay_env" in s and sc.profile == "ramp":
        fig, ax = plt.subplots(figsize=(6, 4))
        ax.semilogy(s["decay_t"], s["decay_env"], label="measured envelope")
        ax.semilogy(s["decay_t"], s["decay_pred"], "k--", label="predicted dominant pole")
        ax.set_xlabel("time after switch-on (s)")
        ax.set_ylabel("synchronous |u| (V)")
        ax.grid(True, which="both", lw=0.3)
        ax.legend(fontsize=7)
        ax.set_title(f"{sc.name}: IAFC decay at {sc.speed_hz:g} Hz", fontsize=9)
        fig.tight_layout()
        _save(fig, ctx.figures / f"verify_{sc.name}_decay.png")


def _identified_model(ctx: StageContext):
    """The design model, for the scenarios that run on it (fault_case1_ideal)."""
    m = read_artefact(ctx.input_files["identify"], "ambdesign.identify", required_systems=["model"]).systems["model"]
    return (m.A, m.B, m.C, m.D)


def _detect_figure(path: Path, res, title: str):
    """Figs. 3.1-3.4: each faulty channel with its estimates, then the activations."""
    s = res.series
    panels = []
    if "fault" in s:
        for i in range(4):
            if not np.any(s["fault"][:, i]):
                continue
            y = [s["fault_lagged"][:, i], s["f_hat"][:, i]]
            labels = [f"f{i + 1} (t - d)", f"GTDF f_hat{i + 1}"]
            lim = 2.0 * np.abs(s["fault"][:, i]).max()
            if s["direct_mask"][i]:
                y.append(s["f_direct"][:, i])
                peak = np.abs(s["f_direct"][:, i]).max()
                labels.append(f"direct UIO f_hat{i + 1}" + (f" (off scale: peak {peak:.3g} V)" if peak > lim else ""))
            panels.append(dict(y=np.column_stack(y), labels=labels, ylabel=f"fault {i + 1} (V)", ylim=(-lim, lim)))
    panels.append(dict(y=s["residual_norm"], labels=["r1", "r2", "r3", "r4"], ylabel="||r_i|| / eps_i", hlines=[1.0]))
    panels.append(dict(y=s["alpha"], labels=["alpha1", "alpha2", "alpha3", "alpha4"], ylabel="activation"))
    time_series(path, s["t"], panels, title)


def _write_json(path: Path, obj):
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    with os.fdopen(fd, "w") as f:
        json.dump(obj, f, indent=2)
    os.replace(tmp, path)


def passed(path: Path) -> bool:
    art = read_artefact(path, SCHEMA)
    return bool(art.metrics.get("passed", 0.0))
