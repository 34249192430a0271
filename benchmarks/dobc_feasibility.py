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


if __name__ == "__main__":
    main(*sys.argv[1:2])
