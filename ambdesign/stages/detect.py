"""Stage ``detect`` (thesis ch. 3, 4.3): the detection-filter bank on the identified model.

Design sees the identified model (``identify.h5``) and the LQGi (``stabilise.h5``).  Thresholds
come from a noise-only closed-loop record, as a rig would give it: on the bench that record is
run on the nonlinear truth plant at standstill (the plant a real rig is); with a file or
measured plant there is no rig to run, so it is run on the identified model with the recipe's
sensor noise and the metric ``thresholds_from_model`` says so.  The truth systems of
``plant.h5`` enter only the labelled ``*_truth`` metrics and figures.

Safety gate (nothing written otherwise): every A - L_i C stable, the convergence condition of
(3.25) strictly met, the bank's estimators stable.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ..artefact import System, read_artefact, write_artefact
from ..bench import experiments as ex
from ..bench.spindle import INPUT_NAMES, OUTPUT_NAMES, build_spindle
from ..detect import bank as bk
from ..detect.closedloop import apply, bank_inputs, decisions, run_loop
from ..detect.gtdf import design_gtdf
from ..errors import GateError, RecipeError
from ..figures import magnitude_panels
from ..recipe import BenchPlant, FEPlant, Recipe, section_sha256
from .context import StageContext
from .plant import speed_key

SCHEMA = "ambdesign.detect"
F_NAMES = [f"f_hat{i}" for i in range(1, 5)]


def recipe_hash(r: Recipe) -> str:
    return section_sha256(r.detect, r.plant, r.dt_s)


def _band(f, lo, hi):
    return (f >= lo) & (f <= hi)


def run(ctx: StageContext) -> Path:
    t0 = time.perf_counter()
    r = ctx.recipe
    spec = r.detect
    ident = read_artefact(ctx.input_files["identify"], "ambdesign.identify", required_systems=["model"])
    stab = read_artefact(ctx.input_files["stabilise"], "ambdesign.stabilise", required_systems=["lqgi"])
    plant = read_artefact(ctx.input_files["plant"], "ambdesign.plant")
    m = ident.systems["model"]
    dt = m.dt
    A, B, C, D = m.A, m.B, m.C, m.D
    K = stab.systems["lqgi"].to_control()
    g = spec.gtdf
    ctx.log(f"GTDF bank on the {A.shape[0]}-state identified model (gamma {g.gamma:g}, Q {g.q:g}, V {g.v:g}, "
            f"N {g.n:g}, {g.gain_form} gain)")
    if g.q >= g.gamma / g.v:  # lambda_min(gamma V^-1 - H Q H) = gamma / v - q for a projector H != 0
        raise RecipeError(f"{ctx.recipe_path}: detect.gtdf.q: {g.q:g} violates the convergence condition of (3.25), "
                          f"C^T (gamma V^-1 - H Q H) C > 0; expected q < gamma / v = {g.gamma / g.v:g}")
    try:
        bank = bk.design_bank(A, B, C, dt, spec)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise GateError(f"detect: the bank cannot be designed with these weights: {exc}; nothing written") from exc
    for f in bank.filters:
        i = f.index + 1
        if f.convergence_margin <= 0:
            raise GateError(f"detect.gtdf: filter {i}: convergence condition of (3.25) fails: lambda_min(gamma V^-1 - H Q H) "
                            f"= {f.convergence_margin:.3g} <= 0 (lower detect.gtdf.q below gamma / v); nothing written")
        rho = float(np.max(np.abs(np.linalg.eigvals(f.A - f.L @ f.C))))
        if rho >= 1:
            raise GateError(f"detect.gtdf: filter {i}: A - L C is unstable (spectral radius {rho:.6f}, {f.gain_form} gain); "
                            "nothing written")
    for e in bank.estimators:
        if e.sys.nstates and np.max(np.abs(np.linalg.eigvals(e.sys.A))) >= 1:
            raise GateError("detect.estimator: an estimator is unstable after reduction; nothing written")
    for k, dv in bank.direct.items():
        ctx.log(f"direct UIO {k} (channels {[c + 1 for c in dv.channels]}): "
                f"{'exists' if dv.existence.exists else 'does not exist: ' + dv.existence.reason()}")
    for f in bank.filters:
        ctx.log(f"filter {f.index + 1}: Algorithm 1 {f.space.iterations} iterations, sigma_min [W* N_c] "
                f"{f.space.sigma_min_before:.2e} -> {f.space.sigma_min_after:.2e}; rank H {np.linalg.matrix_rank(f.H, 1e-8)}; "
                f"virtual-plant UIO (3.30): {f.existence.reason()}")

    # ---- frequency metrics: design model, then the labelled truth checks ----------------------
    fg = np.geomspace(0.5, 0.5 / dt * 0.98, 500)
    band = _band(fg, *spec.band_hz)
    mm = bk.open_loop_maps(bank, fg)
    sep_model = bk.residual_separation_db(mm)
    est_sep_model = bk.estimate_separation_db(mm)
    bw = bk.bandwidth_hz(mm)
    nb = bk.noise_blocking_db(mm)
    truths = {}
    if "truth_0hz" in plant.systems:
        speeds = plant.data.get("truth/speeds_hz", np.array([0.0]))
        for s in sorted({0.0, float(np.max(speeds))}):
            T = plant.systems[speed_key(s)]
            truths[speed_key(s)] = bk.closed_loop_maps(bank, (T.A, T.B, T.C, T.D), K, fg)
    mc = bk.closed_loop_maps(bank, (A, B, C, D), K, fg)  # the model in closed loop (same as open loop)
    metrics = {
        "decoupling_db_min": float(sep_model[band].min()),
        "decoupling_db_per_filter": [float(x) for x in sep_model[band].min(axis=0)],
        "estimate_decoupling_db_min": float(est_sep_model[band].min()),
        "estimator_bandwidth_hz_min": float(bw.min()),
        "estimator_bandwidth_hz": [float(x) for x in bw],
        "noise_blocking_db_min": float(nb[band].min()),
        "estimator_delay_samples": spec.estimator.delay_samples,
        "estimator_orders": [int(e.sys.nstates) for e in bank.estimators],
        "estimator_h2_error": [e.h2_error for e in bank.estimators],
        "direct_uio_exists_case1": int(bank.direct["case1"].existence.exists),
        "direct_uio_exists_case2": int(bank.direct["case2"].existence.exists),
        "direct_uio_shift_case1": bank.direct["case1"].existence.shift,
        "direct_uio_undetectable_case2": len(bank.direct["case2"].existence.undetectable),
        "virtual_uio_exists": [int(f.existence.exists) for f in bank.filters],
        "virtual_uio_undetectable_modes": [len(f.existence.undetectable) for f in bank.filters],
        "gtdf_convergence_margin": [f.convergence_margin for f in bank.filters],
        "gtdf_spectral_radius": [float(np.max(np.abs(np.linalg.eigvals(f.A - f.L @ f.C)))) for f in bank.filters],
        "gtdf_printed_rho": [f.rho_printed for f in bank.filters],
        "algorithm1_sigma_min_before": [f.space.sigma_min_before for f in bank.filters],
        "algorithm1_sigma_min_after": [f.space.sigma_min_after for f in bank.filters],
        "algorithm1_iterations": [f.space.iterations for f in bank.filters],
        "residual_rank": [int(e.U.shape[1]) for e in bank.estimators],
        # the same estimates through the closed loop with the model: equal but for the reduction of the estimators
        "model_closed_loop_consistency_db": float(np.abs(20 * np.log10(
            np.abs(np.einsum("fii->fi", mc.estimate[band])) / np.abs(np.einsum("fii->fi", mm.estimate[band])))).max()),
    }
    for key, tm in truths.items():
        sfx = key.replace("truth_", "")
        metrics[f"decoupling_db_min_truth_{sfx}"] = float(bk.residual_separation_db(tm)[band].min())
        metrics[f"estimate_decoupling_db_min_truth_{sfx}"] = float(bk.estimate_separation_db(tm)[band].min())
        metrics[f"noise_blocking_db_min_truth_{sfx}"] = float(bk.noise_blocking_db(tm)[band].min())
    if truths:
        metrics["decoupling_db_min_truth"] = min(v for k, v in metrics.items() if k.startswith("decoupling_db_min_truth_"))
        metrics["estimate_decoupling_db_min_truth"] = min(
            v for k, v in metrics.items() if k.startswith("estimate_decoupling_db_min_truth_"))
    ctx.log(f"decoupling (residual, design model, {spec.band_hz[0]:g}-{spec.band_hz[1]:g} Hz) {metrics['decoupling_db_min']:.1f} dB; "
            f"truth {metrics.get('decoupling_db_min_truth', float('nan')):.1f} dB; estimates: model "
            f"{metrics['estimate_decoupling_db_min']:.1f} dB, truth {metrics.get('estimate_decoupling_db_min_truth', float('nan')):.1f} dB")
    ctx.log(f"estimator bandwidth {bw.round(1).tolist()} Hz, noise blocking {metrics['noise_blocking_db_min']:.1f} dB re 1 um/V, "
            f"orders {metrics['estimator_orders']}")

    # ---- thresholds from a healthy, noise-only closed-loop record -----------------------------
    dec = spec.decision
    n = int(round(dec.healthy_duration_s / dt))
    noise = r.plant.sensors.noise_std_um if isinstance(r.plant, (BenchPlant, FEPlant)) else spec.decision.model_noise_std_um
    if isinstance(r.plant, (BenchPlant, FEPlant)):
        sp = build_spindle(r.plant)
        x0 = ex.levitated_state(sp, K, dt, r.plant.substeps, 0.5)
        log = run_loop(sp, K, n, dt, r.plant.substeps, noise, dec.seed, x0=x0)
        u0 = log.u_cmd.mean(axis=0)
        from_model = 0
    else:
        log = run_loop((A, B, C, D), K, n, dt, 1, noise, dec.seed)
        u0 = np.zeros(B.shape[1])
        from_model = 1
    res = apply(bank.residuals(), bank_inputs(log, u0))
    sizes = [e.U.shape[1] for e in bank.estimators]
    skip = int(round(dec.arm_s / dt))
    norms, _, _ = decisions(res, sizes, np.full(len(sizes), np.inf), dec.window_samples, dt, dec.norm_window_samples)
    eps = dec.safety_factor * norms[skip:].max(axis=0)
    metrics.update({
        "detection_threshold": [float(x) for x in eps],
        "healthy_residual_rms": [float(x) for x in np.sqrt(np.mean(norms[skip:] ** 2, axis=0))],
        "operating_point_u_v": [float(x) for x in u0],
        "thresholds_from_model": from_model,
        "design_seconds": time.perf_counter() - t0,
    })
    ctx.log(f"thresholds {np.round(eps, 4).tolist()} (safety {dec.safety_factor:g} x max over {dec.healthy_duration_s:g} s, "
            f"{'identified model' if from_model else 'truth plant'}); operating point u0 {np.round(u0, 3).tolist()} V")

    # ---- figures: Fig. 4.6 (Algorithm 1), 4.7 (gamma), 4.8 (noise), estimator maps ------------
    _figures(ctx, bank, spec, fg, mm, truths)

    # ---- artefact -------------------------------------------------------------------------------
    systems, data = {}, {}
    for i, e in enumerate(bank.estimators):
        R = bank.residual_generator(i)
        systems[f"residual_{i + 1}"] = System.from_matrices(R.A, R.B, R.C, R.D, dt, INPUT_NAMES + OUTPUT_NAMES,
                                                            [f"r{i + 1}_{k}" for k in range(R.noutputs)])
        Es = e.sys
        systems[f"estimator_{i + 1}"] = System.from_matrices(Es.A, Es.B, Es.C, Es.D, dt, INPUT_NAMES + OUTPUT_NAMES,
                                                             [F_NAMES[i]])
        f = bank.filters[i]
        data[f"gtdf_{i + 1}/H"] = f.H
        data[f"gtdf_{i + 1}/L"] = f.L
        data[f"gtdf_{i + 1}/L_printed"] = f.L_printed
        data[f"gtdf_{i + 1}/W_star"] = f.space.W
        data[f"gtdf_{i + 1}/U"] = e.U
    for k, dv in bank.direct.items():
        if dv.uio is not None:
            Du = dv.estimator(dt)
            systems[f"direct_{k}"] = System.from_matrices(Du.A, Du.B, Du.C, Du.D, dt, INPUT_NAMES + OUTPUT_NAMES,
                                                          [F_NAMES[c] for c in dv.channels])
        data[f"direct_{k}/channels"] = np.array(dv.channels) + 1
        data[f"direct_{k}/shift"] = np.array(dv.existence.shift)
    data["threshold"] = eps
    data["u0"] = u0
    data["window_samples"] = np.array(dec.window_samples)
    data["norm_window_samples"] = np.array(dec.norm_window_samples)
    data["residual_sizes"] = np.array(sizes)
    data["freq_hz"] = fg
    data["separation_model_db"] = sep_model
    data["estimate_model_re"] = mm.estimate.real
    data["estimate_model_im"] = mm.estimate.imag
    return write_artefact(ctx.out_dir / "detect.h5", SCHEMA, recipe_sha256=ctx.recipe_hash, inputs=ctx.input_files,
                          metrics=metrics, systems=systems, data=data,
                          attrs={"bank_inputs": "[u - u0 (V), y (um)]", "estimate_delay_samples": spec.estimator.delay_samples})


def _figures(ctx, bank, spec, fg, mm, truths):
    A, B, C, dt = bank.A, bank.B, bank.C, bank.dt
    g = spec.gtdf

    def r_map(filt):
        R = filt.residual_filter(dt)
        P = bk.freqresp((A, B, C, np.zeros((C.shape[0], B.shape[1]))), fg, dt)
        T = bk.freqresp(R, fg, dt)
        return T[:, :, B.shape[1]:] @ P  # f -> r (u = 0)

    def curves(filt, lab, style=None):
        T = r_map(filt)
        t = np.linalg.norm(T[:, :, 0], axis=1)
        nu = np.linalg.norm(T[:, :, 1:], ord=2, axis=(1, 2))
        return [(f"{lab}: target f1", t, style), (f"{lab}: nuisance f2-f4", nu, dict(ls="--", **(style or {})))]

    f1 = bank.filters[0]
    kw = dict(gamma=g.gamma, Q=g.q, V=g.v, N=g.n, thr=g.algorithm1_threshold, gain_form=g.gain_form)
    before = design_gtdf(A, B, C, 0, max_iter=0, **kw)
    magnitude_panels(ctx.figures / "detect_algorithm1.png", fg, [
        dict(title="W* = Im E_bar (before Algorithm 1)", curves=curves(before, "before"), ylabel="max singular value (dB um/V)"),
        dict(title=f"W* after Algorithm 1 ({f1.space.iterations} iterations)", curves=curves(f1, "after"),
             ylabel="max singular value (dB um/V)")],
        f"{ctx.recipe.name}: fault -> residual r_1 of GTDF 1 (Fig. 4.6)")
    panels = []
    cs = []
    for mult in (1.0, 3.0, 10.0):
        try:
            gi = design_gtdf(A, B, C, 0, **{**kw, "gamma": g.gamma * mult})
        except Exception:  # noqa: BLE001 - a gamma the Riccati cannot take is simply not drawn
            continue
        cs += curves(gi, f"gamma {g.gamma * mult:.1g}")
    panels.append(dict(title="GTDF 1, Q fixed", curves=cs, ylabel="max singular value (dB um/V)"))
    magnitude_panels(ctx.figures / "detect_gamma.png", fg, panels, f"{ctx.recipe.name}: effect of gamma (Fig. 4.7)")
    noise_curves = [(f"w -> f_hat{i + 1}", np.linalg.norm(mm.noise[:, i, :], axis=1), None) for i in range(B.shape[1])]
    est = [(f"f{i + 1} -> f_hat{i + 1}", np.abs(mm.estimate[:, i, i]), None) for i in range(B.shape[1])]
    est += [(f"nuisance -> f_hat{i + 1}", np.abs(np.delete(mm.estimate[:, i, :], i, axis=1)).max(axis=1), dict(ls="--"))
            for i in range(B.shape[1])]
    panels = [dict(title="estimators on the design model", curves=est, ylabel="gain (dB V/V)"),
              dict(title="sensor noise -> estimates (design model)", curves=noise_curves, ylabel="gain (dB V/um)")]
    for key, tm in truths.items():
        cur = [(f"f{i + 1} -> f_hat{i + 1}", np.abs(tm.estimate[:, i, i]), None) for i in range(B.shape[1])]
        cur += [(f"nuisance -> f_hat{i + 1}", np.abs(np.delete(tm.estimate[:, i, :], i, axis=1)).max(axis=1), dict(ls="--"))
                for i in range(B.shape[1])]
        panels.append(dict(title=f"estimators on {key} with LQGi (truth check)", curves=cur, ylabel="gain (dB V/V)"))
    magnitude_panels(ctx.figures / "detect_estimators.png", fg, panels,
                     f"{ctx.recipe.name}: target-fault estimators and their noise sensitivity (Fig. 4.8)")
