"""Feasibility study for the decoupled DOBC of thesis ch. 4.2 (issue 5, not yet a stage).

For each GTDF of the detect bank, a SISO H-infinity inversion filter F_i of the target path
E_i: d_i -> U_i^T r_i (eq. 4.13 with m = 1), by SLICOT SB10DD with gamma bisection on

    z1 = W (d - F y),   z2 = W_u F y,   y = E_i d + rho n,

W a sum of resonant peaks at the disturbance frequencies (recipe-style weights), W_u a
second-order high-pass penalising F above f_u (robustness to the unmodelled bending modes).
Prints, per design: gamma, |1 - G_ii| at the disturbance frequencies on the design model and, as
a labelled truth check, with the filters running on the 100-state plant in closed loop with the
LQGi, and the spectral radius of the integrated loop (LQGi + DOBC, alpha = 1) on the truth plant at
standstill and 500 Hz spin, with the frequency of any unstable pole.

    python benchmarks/dobc_feasibility.py [artefacts]      (after `make run`)

``--family RECIPE`` (issue 14, the zoo's DOBC availability): every candidate of the recipe's
``invert.dobc`` weight family (``weights: auto`` forced; ``--peaks`` / ``--tones`` override
``auto_peaks`` / ``tones_hz``) synthesised as the stage does, with per candidate its predicted
reduction (eq. 4.17 on the model), the worst frozen-alpha radius on the model, the model at speed
and (labelled truth check) the truth plants, the alpha and the pole frequency where it is worst
(:func:`ambdesign.invert.dobc.worst_frozen_pole`), the small-gain indices of the FRD-residual sets,
and the verdict of the rule's rig-visible checks; first the model at speed's relative error at the
tones (:func:`ambdesign.invert.weights.speed_error_at_tones`).  Writes ``family.json`` beside the
artefacts when ``--json`` is given.

    python benchmarks/dobc_feasibility.py DIR --family DIR/zoo-s0-000.yaml [--peaks 2.5 1.25] [--json]

Defaults are the invert stage's (ambdesign.invert.dobc): peak 40, W_u = 0.5 (1 + s/w_u)^2 /
(1 + s/(31.6 w_u))^2 at 150 Hz.  A first-order W_u destabilises the 3.5 kHz bending mode, which
the 18-state identified model does not contain.
"""

import sys
import warnings

import control as ct
import numpy as np
from ambdesign.artefacts import IdentifyArtefact, PlantArtefact, StabiliseArtefact, truth_label
from ambdesign.detect import bank as bk
from ambdesign.invert.dobc import hinf_estimator, weights
from ambdesign.recipe import DetectSpec

warnings.simplefilter("ignore")


def synth(E, W, Wu, rho, dt):
    F, g, _ = hinf_estimator(E, W, Wu, rho, dt)
    return F, g


def main(folder="artefacts", peak=40.0, wu=0.5, fu=150.0, ratio=1000.0, zeta=0.05, rho=0.1, tones=(20.0, 40.0, 80.0)):
    ident = IdentifyArtefact.read(f"{folder}/identify.h5").model
    stab = StabiliseArtefact.read(f"{folder}/stabilise.h5")
    K = stab.lqgi.to_control()
    plant = PlantArtefact.read(f"{folder}/plant.h5")
    dt = ident.dt
    b = bk.design_bank(ident.A, ident.B, ident.C, dt, DetectSpec())
    W, Wu = weights(tones, peak, zeta, wu, fu, ratio, dt)
    Fs, gammas = [], []
    for i in range(4):
        R = b.residual_generator(i)
        Pm = ct.ss(ident.A, ident.B[:, [i]], ident.C, np.zeros((4, 1)), dt)
        Ei = ct.minreal(ct.ss(R.A, R.B[:, 4:], R.C, R.D[:, 4:], dt) * Pm, verbose=False)
        F, g = synth(Ei, W, Wu, rho, dt)
        Fs.append(F)
        gammas.append(g)
        b.estimators[i].sys = F * R
    f = np.array(list(tones))
    print(f"gamma per channel {np.round(gammas, 3).tolist()}, filter orders {[F.nstates for F in Fs]}")
    T0 = plant.truth[0.0]
    for lab, M in (("model", bk.open_loop_maps(b, f)), ("truth 0 Hz", bk.closed_loop_maps(b, (T0.A, T0.B, T0.C, T0.D), K, f))):
        S = np.array([[abs(1 - M.estimate[k, i, i]) for i in range(4)] for k in range(len(f))])
        print(f"{lab}: |1 - G_ii| (dB) at {tones} Hz: {np.round(20 * np.log10(S), 1).tolist()}")
    # the full MIMO Q_0 of eq. 4.9 on the LQGi observer's residual r_0 (E_0: d -> r_0), same weights
    L0 = stab.lqgi_gains["L0"]
    E0 = ct.ss(ident.A - L0 @ ident.C, ident.B, ident.C, np.zeros((4, 4)), dt)
    Q0, g0 = synth(E0, W, Wu, rho, dt)
    from ambdesign.detect.estimator import reduce_stable

    Q0r = reduce_stable(Q0, 1e-3)
    Fr = [reduce_stable(F, 1e-3) for F in Fs]
    bank_states = sum(F.nstates for F in Fr) + sum(b.residual_generator(i).nstates for i in range(4))
    S0 = [np.linalg.svd(np.eye(4) - Q0(np.exp(2j * np.pi * fk * dt)) @ E0(np.exp(2j * np.pi * fk * dt)),
                        compute_uv=False)[0] for fk in tones]
    print(f"Q_0 on the model: max singular value of I - Q_0 E_0 at {tones} Hz: {np.round(20 * np.log10(S0), 1).tolist()} dB")
    print(f"Q_0 (4x4, eq. 4.9): gamma {g0:.3f}, order {Q0.nstates}, {Q0r.nstates} after balanced truncation "
          f"(Hankel tail 1e-3); decoupled bank: filters {[F.nstates for F in Fr]} (same reduction) + four {ident.A.shape[0]}-state "
          f"GTDF observers = {bank_states} states")
    Q = bk.parallel([F * b.residual_generator(i) for i, F in enumerate(Fs)])
    Qu = ct.ss(Q.A, Q.B[:, :4], Q.C, Q.D[:, :4], dt)
    Qy = ct.ss(Q.A, Q.B[:, 4:], Q.C, Q.D[:, 4:], dt)
    inner = ct.feedback(ct.ss([], [], [], np.eye(4), dt), Qu)  # u = -(I + Q_u)^-1 (K + Q_y) y
    for v in (0.0, 500.0):
        if v not in plant.truth:
            continue
        key, T = truth_label(v), plant.truth[v]
        p = ct.feedback(ct.ss(T.A, T.B, T.C, T.D, dt), inner * (K + Qy)).poles()
        bad = p[np.abs(p) >= 1]
        hz = sorted({round(abs(np.angle(z)) / (2 * np.pi * dt), 1) for z in bad})
        print(f"{key} (truth check): LQGi + DOBC (alpha = 1) spectral radius {np.max(np.abs(p)):.6f}"
              + (f", unstable at {hz} Hz" if len(bad) else ""))


def family_report(folder, recipe, peaks=None, tones=None, write_json=False):
    """The ``--family`` report of the module docstring (rig-visible checks decide the verdict; the
    truth columns are the labelled truth check)."""
    import json
    from pathlib import Path

    from ambdesign.invert import dobc as db
    from ambdesign.invert import weights as wt
    from ambdesign.recipe import load_recipe
    from ambdesign.stages.invert import Inputs, _dobc_plants, _estimator_makers
    from ambdesign.artefacts import DetectArtefact

    d = Path(folder)
    upd = {"weights": "auto", **({"auto_peaks": peaks} if peaks else {}), **({"tones_hz": tones} if tones else {})}
    spec = load_recipe(recipe).invert.dobc.model_copy(update=upd)
    inp = Inputs(stab=StabiliseArtefact.read(d / "stabilise.h5"), ident=IdentifyArtefact.read(d / "identify.h5"),
                 det=DetectArtefact.read(d / "detect.h5"), plant=PlantArtefact.read(d / "plant.h5"))
    K, dt, plants = inp.stab.lqgi.to_control(), inp.ident.model.dt, _dobc_plants(inp)
    synth, _ = _estimator_makers(inp, spec, plants, K)
    alphas = db.frozen_alphas(spec.alpha_grid)
    rig = {k: plants[k] for k in ("model", "model_at_speed") if k in plants}
    frd = (inp.ident.frd["freq_hz"], inp.ident.frd["P_re"] + 1j * inp.ident.frd["P_im"])
    f1 = wt.first_flexible_hz(list(rig.values()), dt)
    unc = wt.uncertainty_set(rig["model"], frd[0], frd[1], dt)
    sets = {k: (P, wt.loop_on_grid(P, K, unc)) for k, P in rig.items()}
    if "model_at_speed" in rig:
        print("model at speed vs model, sigma_max((P_speed - P) P^-1):",
              {f: round(v, 3) for f, v in wt.speed_error_at_tones(rig["model"], rig["model_at_speed"], spec.tones_hz, dt).items()})
    print("LQGi alone, small-gain index:", {k: round(wt.small_gain_index(P, K, None, alphas, unc, lp)[0], 3)
                                            for k, (P, lp) in sets.items()})
    rows, memo = [], {}
    for c in wt._family_below_nyquist(spec, f1, dt):
        W, Wu, _ = wt.candidate_weights(spec, c, dt, f1, memo)
        dd = synth[spec.estimator](W, Wu, predict=wt.PREDICTED_GAMMA)
        row = {"peak": c.peak, "order": c.order, "fu_hz": c.fu_hz, "gamma": dd.gamma,
               "predicted_db": wt.predicted_reduction_db(spec, dd, rig["model"], K, dt)}
        for k, P in plants.items():
            r, a, fz = db.worst_frozen_pole(P, K, dd, alphas)
            row[k] = {"rho": r, "alpha": a.tolist(), "pole_hz": fz}
        H = wt.estimator_response(dd, unc.f_hz, dt)
        row["small_gain"] = {k: wt.small_gain_index(P, K, dd, alphas, unc, lp, H)[0] for k, (P, lp) in sets.items()}
        lim = {k: max(1.0, wt.small_gain_index(P, K, None, alphas, unc, lp)[0]) for k, (P, lp) in sets.items()}
        row["passes_rig_checks"] = all(row[k]["rho"] < 1 for k in rig) and all(row["small_gain"][k] < lim[k] for k in sets)
        rows.append(row)
        print(f"{c.label()}: predicted {row['predicted_db']:.1f} dB; " + "; ".join(
            f"{k} rho {row[k]['rho']:.6f} (alpha {row[k]['alpha']}, pole {row[k]['pole_hz']:.1f} Hz)" for k in plants)
            + "; small-gain " + ", ".join(f"{k} {v:.3f}" for k, v in row["small_gain"].items())
            + ("; PASSES" if row["passes_rig_checks"] else ""), flush=True)
    ok = [r for r in rows if r["passes_rig_checks"]]
    print(f"{len(ok)} of {len(rows)} pass the rig-visible checks" + (
        f"; largest predicted {max(r['predicted_db'] for r in ok):.1f} dB" if ok else ""))
    if write_json:
        (d / "family.json").write_text(json.dumps(rows, indent=1))
    return rows


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", nargs="?", default="artefacts")
    ap.add_argument("--family", metavar="RECIPE", help="report the recipe's DOBC weight family (issue 14)")
    ap.add_argument("--peaks", type=float, nargs="+", help="override invert.dobc.auto_peaks")
    ap.add_argument("--tones", type=float, nargs="+", help="override invert.dobc.tones_hz")
    ap.add_argument("--json", action="store_true", help="write FOLDER/family.json")
    args = ap.parse_args()
    if args.family:
        family_report(args.folder, args.family, args.peaks, args.tones, args.json)
    else:
        main(args.folder)
