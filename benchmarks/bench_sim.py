"""Closed-loop simulator speed: 40 s at 10 kHz (400 000 samples) of the 100-state high-order
plant with a 24-state controller and four 20-state observers, against control.forced_response
of the same LTI interconnection.  Prints one JSON line.

The controller is the initial PID (8 states) in series with a 4th-order Butterworth low-pass per
axis (16 states): 24 dense states that stabilise the plant.  Each observer is a steady-state
Kalman filter (discrete LQE) on a 20-state modal truncation of the plant, driven by u and y and
producing a 4-channel residual, as the detection filters of ch. 3 will.

    python benchmarks/bench_sim.py [--seconds 40] [--no-reference]
"""

from __future__ import annotations

import argparse
import json
import time

import control as ct
import numpy as np
import scipy.linalg as sla
import scipy.signal as sig

from ambdesign.bench.pid import pid_controller
from ambdesign.bench.spindle import build_spindle
from ambdesign.recipe import BenchPlant, PIDSpec
from ambdesign.sim.engine import Diagram

DT = 1e-4


def controller() -> ct.StateSpace:
    K = pid_controller(PIDSpec(), DT)
    b, a = sig.butter(4, 3000.0, fs=1 / DT)
    lp = ct.ss(ct.tf(b, a, DT))
    LP = ct.ss(*[sla.block_diag(*[getattr(lp, m)] * 4) for m in "ABCD"], DT)
    return K * LP  # low-pass on the error, then the PID: 24 states


def truncated_model(A, B, C, n_keep=20):
    """Modal truncation (balanced coordinates) keeping the n_keep slowest modes."""
    Ab, (sc, _) = sla.matrix_balance(A, permute=False, separate=True)
    Bb, Cb = B / sc[:, None], C * sc
    w, V = np.linalg.eig(Ab)
    s = np.abs(np.log(w.astype(complex) + 1e-300))
    order = np.argsort(s)
    keep, seen = [], set()
    for i in order:
        if len(keep) >= n_keep:
            break
        if i in seen:
            continue
        j = int(np.argmin(np.abs(w - np.conj(w[i]))))
        pair = [i] if abs(w[i].imag) < 1e-12 or j == i else [i, j]
        if len(keep) + len(pair) > n_keep:
            continue
        keep += pair
        seen.update(pair)
    Vk = V[:, keep]
    # real basis of the kept invariant subspace
    R = np.linalg.qr(np.hstack([Vk.real, Vk.imag]))[0][:, : len(keep)]
    Ar = np.linalg.lstsq(R, Ab @ R, rcond=None)[0]
    return Ar, R.T @ Bb, Cb @ R


def build(seconds: float):
    sp = build_spindle(BenchPlant())
    A, B, C, D = sp.discrete(0.0, DT)
    B, D = B[:, :4], D[:, :4]
    K = controller()
    P = ct.ss(A, B, C, D, DT)
    rho = float(np.max(np.abs(ct.feedback(P, K).poles())))
    assert rho < 1, f"benchmark loop unstable (spectral radius {rho})"
    Ar, Br, Cr = truncated_model(A, B, C)
    obs = []
    for k in range(4):
        Qn = np.eye(4) * 10.0 ** (k - 1)
        Lk, _, _ = ct.dlqe(Ar, Br, Cr, Qn, np.eye(4))
        Lk = np.asarray(Lk)
        Ao = Ar - Lk @ Cr
        obs.append(ct.ss(Ao, np.hstack([Br, Lk]), -Cr, np.hstack([np.zeros((4, 4)), np.eye(4)]), DT))
    n = int(round(seconds / DT))
    rng = np.random.default_rng(0)
    r = np.zeros((n, 4))
    w = 0.05 * rng.standard_normal((n, 4))
    return P, K, obs, r, w, n


def run_engine(P, K, obs, r, w, n):
    d = Diagram(DT)
    d.exogenous("r", r)
    d.exogenous("w", w)
    d.lti("P", P, ["u"], ["y"])
    d.gain("e", np.hstack([np.eye(4), -np.eye(4)]), ["r", "y"], ["e"])
    d.lti("K", K, ["e"], ["v"])
    d.gain("sum", np.hstack([np.eye(4), np.eye(4)]), ["v", "w"], ["u"])
    for k, o in enumerate(obs):
        d.lti(f"obs{k}", o, ["u", "y"], [f"res{k}"])
    t0 = time.perf_counter()
    res = d.run(n, log=["y", "u"] + [f"res{k}" for k in range(4)])
    return time.perf_counter() - t0, res


def run_reference(P, K, obs, r, w, n):
    names = lambda p, k: [f"{p}[{i}]" for i in range(k)]  # noqa: E731
    sysP = ct.ss(P.A, P.B, P.C, P.D, DT, inputs=names("u", 4), outputs=names("y", 4))
    sysK = ct.ss(K.A, K.B, K.C, K.D, DT, inputs=names("e", 4), outputs=names("v", 4))
    blocks = [sysP, sysK, ct.summing_junction(["r", "-y"], "e", dimension=4, dt=DT),
              ct.summing_junction(["v", "w"], "u", dimension=4, dt=DT)]
    for k, o in enumerate(obs):
        blocks.append(ct.ss(o.A, o.B, o.C, o.D, DT, inputs=names("u", 4) + names("y", 4), outputs=names(f"res{k}", 4)))
    L = ct.interconnect(blocks, inplist=["r", "w"], outlist=["y", "u"] + [f"res{k}" for k in range(4)], dt=DT)
    t0 = time.perf_counter()
    out = ct.forced_response(L, np.arange(n) * DT, np.hstack([r, w]).T)
    return time.perf_counter() - t0, out.outputs.T


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=40.0)
    ap.add_argument("--no-reference", action="store_true")
    a = ap.parse_args()
    P, K, obs, r, w, n = build(a.seconds)
    run_engine(P, K, obs, r[:100], w[:100], 100)  # compile outside the timing
    t_eng, res = run_engine(P, K, obs, r, w, n)
    out = {"samples": n, "plant_states": P.nstates, "controller_states": K.nstates,
           "observer_states": [o.nstates for o in obs], "engine_seconds": round(t_eng, 3),
           "samples_per_s": round(n / t_eng)}
    if not a.no_reference:
        t_ref, yref = run_reference(P, K, obs, r, w, n)
        got = np.hstack([res["y"], res["u"]] + [res[f"res{k}"] for k in range(4)])
        out.update(reference_seconds=round(t_ref, 3), speedup_vs_forced_response=round(t_ref / t_eng, 1),
                   max_rel_error=float(np.max(np.abs(got - yref)) / np.max(np.abs(yref))))
    print(json.dumps(out))


if __name__ == "__main__":
    main()
