"""Stage ``invert`` (thesis ch. 5.5, 6.3, eqs. 5.36-5.38, Figs. 6.8/6.9): plant-inversion
filters F_R with a delay for the closed loops of ``stabilise.h5``, configuration 1 (G_ur1, the
AFC signal at the LQGi integrators) and configuration 2 (G_ur2, at the plant input), in H-infinity
and in H2, for every delay of the recipe.

Every H-infinity solution carries its certificate: the largest gamma the synthesis proved
infeasible, the Nevanlinna-Pick lower bound (independent of the synthesis), the exact norm
(AB13DD) and a dense-grid recheck.  The H2 solution is the exact optimum of its (regularised)
problem.  Zeros of G on the unit circle (configuration 2: the integral action makes
G_ur2(1) = 0) make E(1) = M(1) for every stable F, so with M = 1 ||E||_inf >= 1 and no optimal
H-infinity filter exists; the stage reports this floor instead of a filter.  With
``invert.reference: highpass`` configuration 2 matches a DC blocker M (M(1) = 0) instead, and
its filters are designed and written.

Design sees the identified model only (G_ur1/G_ur2 are built from it).  Written: the F_R of the
recipe's configuration and method for every delay (the AFC stage chooses among them).
"""

from __future__ import annotations

import time
from pathlib import Path

import control as ct
import numpy as np

from ..artefact import System, read_artefact, write_artefact
from ..errors import GateError
from ..figures import magnitude_panels
from ..invert.h2 import h2_norm, h2_right_inverse
from ..invert.matching import dc_blocker_ref, error_system, hinf_norm, pick_bound, right_inverse, zero_phase_lowpass_ref
from ..lti import freqresp, freqresp_schur
from ..recipe import Recipe, section_sha256
from .context import StageContext
from .plant import speed_key

SCHEMA = "ambdesign.invert"


def recipe_hash(r: Recipe) -> str:
    return section_sha256(r.invert, r.afc.objective)  # the DOBC settings are inside r.invert


def unit_circle_zeros(G: ct.StateSpace, tol: float = 1e-6) -> np.ndarray:
    """The transmission zeros of G on |z| = 1."""
    z = np.asarray(G.zeros())
    z = z[np.isfinite(z)]
    return z[np.abs(np.abs(z) - 1.0) < tol]


def unit_circle_zero_floor(G: ct.StateSpace, ref: ct.StateSpace | None, d: int, tol: float = 1e-6) -> float:
    """Lower bound on ||E||_inf from G's zeros z0 on the unit circle: with N an orthonormal basis of
    the left null space of G(z0), N E(z0) = N M(z0) z0^-d for every stable F, so
    ||E||_inf >= ||N M(z0) z0^-d||; 1 for M = 1, 0 when M(z0) = 0 (the DC blocker at z0 = 1)."""
    best = 0.0
    for z0 in unit_circle_zeros(G, tol):
        z0 = z0 / abs(z0)
        f = np.angle(z0) / (2 * np.pi * G.dt)
        U, s, _ = np.linalg.svd(freqresp(G, np.array([abs(f)]), G.dt)[0])
        N = U[:, s < 1e-6 * max(1.0, s[0])].conj().T
        if N.shape[0] == 0:
            continue
        R = np.eye(G.noutputs) * z0 ** (-d) if ref is None else freqresp(ref, np.array([abs(f)]), G.dt)[0] * np.eye(G.noutputs)
        best = max(best, float(np.linalg.norm(N @ R, 2)))
    return best


def _dense_max(E: ct.StateSpace, n: int) -> float:
    """Largest singular value of E on a uniform grid of n points: screened with the O(n^2) Schur
    evaluation, the 16 largest re-evaluated with the backward-stable LU solve (the Schur form loses
    digits next to the poles at z = 1 - 2e-5 of the integral action)."""
    f = np.linspace(0.0, 0.5 / E.dt, n)
    s = np.linalg.svd(freqresp_schur(E, f, E.dt), compute_uv=False)[:, 0]
    top = np.argsort(s)[-16:]
    return float(np.linalg.svd(freqresp(E, f[top], E.dt), compute_uv=False)[:, 0].max())


def run(ctx: StageContext) -> Path:
    t_all = time.perf_counter()
    spec = ctx.recipe.invert
    stab = read_artefact(ctx.input_files["stabilise"], "ambdesign.stabilise", required_systems=["G_r1", "G_r2"])
    rows, filters, circle_zero = {}, {}, {}
    cases = [(1, "G_r1", slice(0, 4)), (2, "G_r2", slice(0, 4))]
    if ctx.recipe.afc.objective == "y":  # imbalance compensation: configuration 1, r1 -> y (called 3 here)
        cases.append((3, "G_r1", slice(4, 8)))
    for cfg, key, out in cases:
        S = stab.systems[key]
        dt = S.dt
        G = (S.A, S.B, S.C[out], S.D[out])  # r -> u (or y)
        Gs = ct.ss(*G, dt)
        on_circle = circle_zero[cfg] = unit_circle_zeros(Gs).size > 0
        for d in spec.delays:
            ref, eps = None, spec.hinf_eps
            if spec.reference == "highpass" and cfg == 2:
                ref, eps = dc_blocker_ref(d, spec.highpass_corner_hz, dt), spec.hinf_eps_config2
            circle = unit_circle_zero_floor(Gs, ref, d) if on_circle else 0.0
            row = dict(config=cfg, d=d, unit_circle_floor=circle)
            if spec.reference == "lowpass" and cfg == 1:
                if d < spec.lowpass_taps - 1:
                    rows[(cfg, d)] = dict(config=cfg, d=d, unit_circle_floor=circle, pick_bound=np.nan, single_zero_floor=np.nan,
                                          hinf_norm=np.inf, h2_norm=np.inf,
                                          hinf_note=f"d < lowpass_taps - 1 = {spec.lowpass_taps - 1}: M z^-d not causal")
                    continue
                ref = zero_phase_lowpass_ref(d, spec.lowpass_cutoff_hz, spec.lowpass_taps, dt)
            bound, floor = pick_bound(*G, d, ref)
            row.update(pick_bound=max(bound, circle), single_zero_floor=max(floor, circle))
            t0 = time.perf_counter()
            try:
                if circle >= 1.0 - 1e-9:
                    raise ValueError("G has zeros on the unit circle: E(z0) = M(z0) z0^-d there for every stable F, "
                                     "||E|| >= 1 (configuration 2: set invert.reference: highpass)")
                r = right_inverse(*G, dt, d, eps=eps, rtol=spec.bisection_rtol,
                                  reduce_tol=spec.reduce_tolerance, ref=ref)
                Fr = r.F_reduced
                row.update(hinf_norm=r.achieved_norm, hinf_gamma_infeasible=r.gamma_infeasible,
                           hinf_gap_percent=100 * (r.achieved_norm / row["pick_bound"] - 1),
                           hinf_order=r.F.nstates, hinf_order_reduced=Fr.nstates, hinf_norm_reduced=r.reduced_norm,
                           hinf_dense_max=_dense_max(error_system(Gs, r.F, d, ref), spec.recheck_points),
                           hinf_h2=h2_norm(error_system(Gs, r.F, d, ref)), hinf_filter_gain=hinf_norm(Fr),
                           hinf_seconds=time.perf_counter() - t0)
                filters[(cfg, "hinf", d)] = Fr
            except ValueError as exc:
                row.update(hinf_norm=np.inf, hinf_note=str(exc), hinf_seconds=time.perf_counter() - t0)
            t0 = time.perf_counter()
            try:
                F2, J = h2_right_inverse(*G, dt, d, eps=spec.h2_eps)
                E2 = error_system(Gs, F2, d)
                stable = np.max(np.abs(np.linalg.eigvals(F2.A))) < 1 - 1e-7
                row.update(h2_objective=J, h2_norm=h2_norm(E2), h2_order=F2.nstates,
                           h2_hinf=hinf_norm(E2) if stable else np.inf, h2_seconds=time.perf_counter() - t0,
                           h2_filter_stable=int(stable))
                if stable:
                    filters[(cfg, "h2", d)] = F2
            except (ValueError, np.linalg.LinAlgError) as exc:
                row.update(h2_norm=np.inf, h2_note=str(exc), h2_seconds=time.perf_counter() - t0)
            rows[(cfg, d)] = row
            ctx.log(f"config {'1 (y)' if cfg == 3 else cfg}, d = {d:2d}: H-inf ||E|| {row['hinf_norm']:.5f} (bound {row['pick_bound']:.5f}, "
                    f"floor {row['single_zero_floor']:.4f}), H2 ||E||_2 {row.get('h2_norm', np.inf):.4f} "
                    f"(its ||E||_inf {row.get('h2_hinf', np.inf):.4f})")
    cfg, meth = spec.configuration, spec.method
    chosen = {d: filters.get((cfg, meth, d)) for d in spec.delays}
    missing = [d for d, F in chosen.items() if F is None]
    if len(missing) == len(chosen):
        raise GateError(f"invert: no stable F_R for configuration {cfg} with {meth} at any delay {spec.delays} "
                        f"({rows[(cfg, spec.delays[0])].get('hinf_note', '')}); nothing written")
    systems, data = {}, {}
    for d in spec.delays:
        Fy = filters.get((3, meth, d))
        if Fy is not None:
            systems[f"F_R_y_d{d}"] = System.from_matrices(Fy.A, Fy.B, Fy.C, Fy.D, Fy.dt, [f"afc{i}" for i in range(1, 5)],
                                                          [f"r1_{i}" for i in range(1, 5)])
    for d, F in chosen.items():
        if F is None:
            continue
        if np.max(np.abs(np.linalg.eigvals(F.A))) >= 1:
            raise GateError(f"invert: F_R for d = {d} is unstable; nothing written")
        systems[f"F_R_d{d}"] = System.from_matrices(F.A, F.B, F.C, F.D, F.dt, [f"afc{i}" for i in range(1, 5)],
                                                    [f"r{cfg}_{i}" for i in range(1, 5)])
    cols = ["config", "d", "pick_bound", "single_zero_floor", "unit_circle_floor", "hinf_norm", "hinf_gamma_infeasible",
            "hinf_gap_percent", "hinf_order", "hinf_order_reduced", "hinf_norm_reduced", "hinf_dense_max", "hinf_h2",
            "hinf_seconds", "hinf_filter_gain", "h2_norm", "h2_hinf", "h2_order", "h2_seconds"]
    table = np.array([[float(r.get(c, np.nan)) for c in cols] for r in rows.values()])
    data["table"] = np.where(np.isfinite(table), table, -1.0)  # -1: no solution (see the notes)
    data["table_columns"] = np.array(cols, dtype="S")
    data["notes"] = np.array([f"config {r['config']} d {r['d']}: {r.get('hinf_note', '')} {r.get('h2_note', '')}".strip()
                              for r in rows.values()], dtype="S")
    data["delays"] = np.array([d for d in spec.delays if chosen[d] is not None])
    data["delays_y"] = np.array([d for d in spec.delays if (3, meth, d) in filters] or [-1])
    r1 = {d: rows[(1, d)] for d in spec.delays}
    metrics = {
        "configuration": cfg,
        "method_hinf": int(meth == "hinf"),
        "design_seconds": time.perf_counter() - t_all,
    }
    for d in spec.delays:
        rr = rows[(cfg, d)]
        nm = rr["hinf_norm"] if meth == "hinf" else rr.get("h2_hinf", np.inf)
        metrics[f"fr_hinf_error_d{d}"] = float(nm) if np.isfinite(nm) else -1.0
        metrics[f"fr_hinf_error_db_d{d}"] = float(20 * np.log10(nm)) if np.isfinite(nm) else -1.0
        metrics[f"fr_bound_d{d}"] = float(rr["pick_bound"]) if np.isfinite(rr["pick_bound"]) else -1.0
        metrics[f"fr_floor_d{d}"] = float(rr["single_zero_floor"]) if np.isfinite(rr["single_zero_floor"]) else -1.0
        if "hinf_filter_gain" in rr:
            metrics[f"fr_filter_hinf_gain_d{d}"] = float(rr["hinf_filter_gain"])
    if 10 in spec.delays:
        metrics["fr_hinf_error_db"] = metrics["fr_hinf_error_db_d10"]
        metrics["fr_gap_percent_d10"] = float(r1[10].get("hinf_gap_percent", -1.0))
    metrics["config2_unit_circle_zero"] = int(circle_zero[2])
    if cfg == 2 and spec.reference == "highpass":
        metrics["fr_highpass_corner_hz"] = spec.highpass_corner_hz
    for d in spec.delays:  # imbalance compensation (r1 -> y), when the afc objective asks for it
        if (3, d) in rows:
            metrics[f"fr_y_hinf_error_d{d}"] = float(rows[(3, d)]["hinf_norm"]) if np.isfinite(rows[(3, d)]["hinf_norm"]) else -1.0
            metrics[f"fr_y_bound_d{d}"] = float(rows[(3, d)]["pick_bound"])
    _figures(ctx, rows, filters, stab, spec)
    dm, dsys, ddata = _dobc(ctx, stab)
    metrics.update(dm)
    systems.update(dsys)
    data.update(ddata)
    metrics["design_seconds"] = time.perf_counter() - t_all
    return write_artefact(ctx.out_dir / "invert.h5", SCHEMA, recipe_sha256=ctx.recipe_hash, inputs=ctx.input_files,
                          metrics=metrics, systems=systems, data=data,
                          attrs={"problem": f"F_R = argmin ||M z^-d I - G F|| (eq. 5.37), M = {spec.reference}",
                                 "configuration": cfg, "method": meth})


def _dobc(ctx, stab):
    """The DOBC of ch. 4 (see :mod:`ambdesign.invert.dobc`): both estimators designed, the recipe's
    one written.  Safety gate: the LQGi + DOBC loop stable for every frozen alpha in {0, 1}^4 and on
    the alpha grid, with the identified model, the model identified at speed (when the plant stage
    recorded one) and (labelled truth check) the high-order plant at standstill and at the largest
    speed; otherwise the DOBC is not written (the inversion filters,
    independent of it, still are) and ``dobc_available`` = 0 says why."""
    import itertools

    from ..invert import dobc as db

    spec = ctx.recipe.invert.dobc
    ident = read_artefact(ctx.input_files["identify"], "ambdesign.identify", required_systems=["model"])
    det = read_artefact(ctx.input_files["detect"], "ambdesign.detect")
    plant = read_artefact(ctx.input_files["plant"], "ambdesign.plant")
    m = ident.systems["model"]
    A, B, C, dt = m.A, m.B, m.C, m.dt
    K = stab.systems["lqgi"].to_control()
    L0 = stab.data["lqgi/L0"]
    W, Wu = db.weights(spec.tones_hz, spec.peak, spec.zeta, spec.wu, spec.fu_hz, spec.wu_ratio, dt)
    t0 = time.perf_counter()
    designs = {"q0": db.design_q0(A, B, C, L0, dt, W, Wu, spec.rho, spec.reduce_tolerance)}
    gens = [det.systems[f"residual_{i}"].to_control() for i in range(1, 5)]
    designs["bank"] = db.design_bank(A, B, C, dt, gens, W, Wu, spec.rho, spec.reduce_tolerance)
    f = np.geomspace(1.0, 0.5 / dt * 0.99, 300)
    band = (f >= spec.band_hz[0]) & (f <= spec.band_hz[1])
    tones = np.asarray(spec.tones_hz, float)
    plants = {"model": (A, B, C, np.zeros((4, 4)))}
    if "model_at_speed" in ident.systems:  # what the rig gives at speed: the model identified spinning
        ms = ident.systems["model_at_speed"]
        plants["model_at_speed"] = (ms.A, ms.B, ms.C, ms.D)
    speeds = plant.data.get("truth/speeds_hz", None)
    if "truth_0hz" in plant.systems:
        for sk in sorted({"truth_0hz", speed_key(float(np.max(speeds)) if speeds is not None else 0.0)}):
            T = plant.systems[sk]
            plants[sk] = (T.A, T.B, T.C, T.D)
    metrics, maps = {}, {}
    for name, dd in designs.items():
        H = db.estimation_maps(dd, A, B, C, f, dt)
        Ht = db.estimation_maps(dd, A, B, C, tones, dt)
        tgt = np.abs(1 - np.einsum("fii->fi", H))
        nui = np.array([[np.abs(np.delete(H[k, i], i)).max() for i in range(4)] for k in range(len(f))])
        maps[name] = (tgt, nui)
        rho_a1 = {k: float(np.max(np.abs(db.closed_loop_poles(P, K, dd, np.ones(4))))) for k, P in plants.items()}
        metrics.update({
            f"dobc_{name}_gamma": dd.gamma, f"dobc_{name}_gamma_infeasible": dd.gamma_infeasible,
            f"dobc_{name}_estimation_error_db_target": float(20 * np.log10(tgt[band].max())),
            f"dobc_{name}_estimation_error_db_target_at_tones": float(20 * np.log10(np.abs(1 - np.einsum("fii->fi", Ht)).max())),
            f"dobc_{name}_estimation_error_db_nuisance": float(20 * np.log10(nui[band].max())),
        })
        for k, v in rho_a1.items():
            metrics[f"dobc_{name}_rho_alpha1_{k}"] = v
        ctx.log(f"dobc {name}: gamma {dd.gamma:.3f}, |1 - G_ii| at {spec.tones_hz} Hz "
                f"{metrics[f'dobc_{name}_estimation_error_db_target_at_tones']:.1f} dB (worst), nuisance "
                f"{metrics[f'dobc_{name}_estimation_error_db_nuisance']:.1f} dB in band; alpha = 1 loop rho "
                + ", ".join(f"{k} {v:.6f}" for k, v in rho_a1.items()))
    chosen = designs[spec.estimator]
    alphas = [np.array(a, float) for a in itertools.product((0.0, 1.0), repeat=4)] + [np.full(4, a) for a in spec.alpha_grid]
    worst = {}
    for k, P in plants.items():
        r = max(float(np.max(np.abs(db.closed_loop_poles(P, K, chosen, a)))) for a in alphas)
        worst[k] = r
    failed = {k: v for k, v in worst.items() if v >= 1}
    if failed:
        # the DOBC is an add-on: an unsafe one is not written, the inversion filters still are
        why = ", ".join(f"{k} (spectral radius {v:.6f})" for k, v in failed.items())
        ctx.log(f"WARNING invert.dobc: the LQGi + DOBC ({spec.estimator}) loop is unstable for a frozen alpha with {why}; "
                "the DOBC is not written (verify's dobc scenarios will refuse to run)")
        metrics.update({"dobc_available": 0, "q0_order": designs["q0"].orders[0], "dobc_frozen_alpha_cases": len(alphas)})
        for k, v in worst.items():
            metrics[f"dobc_rho_worst_{k}"] = v
        return metrics, {}, {"dobc_tones_hz": tones, "dobc_unavailable_reason": np.array(why, dtype="S")}
    ctx.log(f"dobc {spec.estimator}: stable for all {len(alphas)} frozen alphas on " + ", ".join(
        f"{k} (rho {v:.6f})" for k, v in worst.items()))
    metrics.update({
        "dobc_available": 1,
        "dobc_estimator_q0": int(spec.estimator == "q0"),
        "q0_order": designs["q0"].orders[0], "q0_order_reduced": designs["q0"].orders[1],
        "dobc_filter_orders": designs["bank"].orders,
        "dobc_total_states": int(chosen.Q.nstates + chosen.Ru.nstates),
        "estimation_error_db_target": metrics[f"dobc_{spec.estimator}_estimation_error_db_target"],
        "estimation_error_db_nuisance": metrics[f"dobc_{spec.estimator}_estimation_error_db_nuisance"],
        "dobc_design_seconds": time.perf_counter() - t0,
        "dobc_frozen_alpha_cases": len(alphas),
    })
    for k, v in worst.items():
        metrics[f"dobc_rho_worst_{k}"] = v
    names_u = [f"u{i}" for i in range(1, 5)]
    names_y = [f"y{i}" for i in range(1, 5)]
    nr = chosen.Ru.noutputs
    systems = {
        "dobc_Q": System.from_matrices(chosen.Q.A, chosen.Q.B, chosen.Q.C, chosen.Q.D, dt, [f"r{i}" for i in range(nr)],
                                       [f"d_hat{i}" for i in range(1, 5)]),
        "dobc_Ru": System.from_matrices(chosen.Ru.A, chosen.Ru.B, chosen.Ru.C, chosen.Ru.D, dt, names_u,
                                        [f"r{i}" for i in range(nr)]),
        "dobc_Ry": System.from_matrices(chosen.Ry.A, chosen.Ry.B, chosen.Ry.C, chosen.Ry.D, dt, names_y,
                                        [f"r{i}" for i in range(nr)]),
    }
    import matplotlib.pyplot as plt

    from ..figures import _save

    fig, ax = plt.subplots(figsize=(8, 4.5))
    for name, (tgt, nui) in maps.items():
        for i in range(4):
            ax.semilogx(f, 20 * np.log10(tgt[:, i]), lw=0.8, label=f"{name}: target, ch{i + 1}" if i == 0 else None,
                        color="C0" if name == "q0" else "C1")
            ax.semilogx(f, 20 * np.log10(np.maximum(nui[:, i], 1e-12)), lw=0.6, ls="--",
                        label=f"{name}: nuisance" if i == 0 else None, color="C0" if name == "q0" else "C1")
    for ft in tones:
        ax.axvline(ft, color="k", lw=0.4, ls=":")
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("estimation error (dB)")
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=7)
    ax.set_title(f"{ctx.recipe.name}: |1 - G_dd_ii| and nuisance |G_dd_ij| on the design model (Fig. 4.9)", fontsize=9)
    fig.tight_layout()
    _save(fig, ctx.figures / "invert_dobc_estimation_error.png")
    # Q_0 against the decoupled bank: states of the real-time DOBC (observers + filters)
    fig, ax = plt.subplots(figsize=(6, 4))
    q0, bank = designs["q0"], designs["bank"]
    n_obs = A.shape[0]
    ax.bar(["Q_0 (eq. 4.9)\nunreduced", "Q_0\nreduced", "bank F_i\n(4.13, reduced)"],
           [q0.orders[0] + n_obs, q0.orders[1] + n_obs, sum(bank.orders) + 4 * n_obs], color=["C0", "C0", "C1"])
    ax.set_ylabel("DOBC states (filters + observers)")
    ax.set_title(f"Q_0: {q0.orders[0]} -> {q0.orders[1]} states + one {n_obs}-state observer; bank: {bank.orders} "
                 f"+ four observers", fontsize=8)
    fig.tight_layout()
    _save(fig, ctx.figures / "invert_dobc_orders.png")
    return metrics, systems, {"dobc_tones_hz": tones}


def _figures(ctx, rows, filters, stab, spec):
    ds = np.array(spec.delays, float)
    curves = []
    for cfg in (1, 2):
        for meth, key, style in (("hinf", "hinf_norm", None), ("h2", "h2_hinf", dict(ls="--"))):
            v = np.array([rows[(cfg, d)].get(key, np.inf) for d in spec.delays])
            v = np.where(np.isfinite(v), v, np.nan)
            curves.append((f"config {cfg}, {meth}: ||E||_inf", v, style))
        curves.append((f"config {cfg}: certified lower bound", np.array([rows[(cfg, d)]["pick_bound"] for d in spec.delays]),
                       dict(ls=":", marker="o")))
    import matplotlib.pyplot as plt

    from ..figures import _save

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for lab, v, st in curves:
        ax.plot(ds, 20 * np.log10(v), marker=(st or {}).get("marker", "s"), ls=(st or {}).get("ls", "-"), label=lab)
    ax.set_xlabel("delay d (samples)")
    ax.set_ylabel("||E||_inf (dB)")
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=7)
    ax.set_title(f"{ctx.recipe.name}: model-matching error of F_R versus delay (Figs. 6.8, 6.9)", fontsize=9)
    fig.tight_layout()
    _save(fig, ctx.figures / "invert_error_vs_delay.png")
    # singular values of E over frequency for each delay, configuration 1, H-inf vs H2
    S = stab.systems["G_r1"]
    Gs = ct.ss(S.A, S.B, S.C[:4], S.D[:4], S.dt)
    f = np.geomspace(1.0, 0.5 / S.dt * 0.999, 400)
    panels = []
    for meth in ("hinf", "h2"):
        cs = []
        for d in spec.delays:
            F = filters.get((1, meth, d))
            if F is None:
                continue
            H = freqresp(error_system(Gs, F, d), f, S.dt)
            cs.append((f"d = {d}", np.linalg.svd(H, compute_uv=False)[:, 0], None))
        panels.append(dict(title=f"configuration 1, {meth}: max singular value of E", curves=cs, ylabel="dB"))
    magnitude_panels(ctx.figures / "invert_error_frequency.png", f, panels,
                     f"{ctx.recipe.name}: E = z^-d I - G_ur1 F_R (Fig. 6.9)")
