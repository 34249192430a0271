"""Theorem 5 (thesis ch. 5.7) against the chirp IAFC it approximates, at the AMB ramp and at a
fast chirp whose period T = pi / eta is short enough for every quantity to be computed exactly.

For each case: the LTI approximation's largest closed-loop pole (5.65, full comb: eigenvalues
for small T, the closed-form band (1 +- mu)^(1/T) otherwise), the exact Floquet rate of the LPTV
loop, and the printed law's simulated free-response rate next to the frozen-time pole, at a few
instantaneous frequencies.  Also the timing of the pieces.

    python benchmarks/chirp_theorem5.py
"""

from __future__ import annotations

import time

import numpy as np

from ambdesign.afc import chirp as C
from ambdesign.afc.theory import dominant_pole


def main():
    fs = 1e4
    print("fast chirps (exact LTI-approximation poles and Floquet multipliers):")
    print(f"{'T':>6} {'d':>3} {'mu':>6} | {'5.65 max|p|':>12} {'band hi':>12} | {'Floquet':>10} | {'Thm 4 (exact phase)':>19}")
    for T, d, mu in ((64, 4, 0.05), (256, 4, 0.05), (512, 10, 0.0426)):
        eta = C.eta_for_period(T)
        t0 = time.perf_counter()
        p = np.abs(C.theorem5_loop_poles(mu, d, eta)).max()
        t1 = time.perf_counter()
        fl = C.floquet_rate(mu, d, eta)
        t2 = time.perf_counter()
        print(f"{T:6d} {d:3d} {mu:6.4f} | {p:12.8f} {C.theorem5_rate_bounds(mu, eta, d)[1]:12.8f} | {fl:10.7f} | "
              f"{dominant_pole(mu, d):19.5f}   ({t1 - t0:.2f} s, {t2 - t1:.2f} s)")
    d, mu = 10, 0.0426
    n = int(5.0 * fs)
    eta = (2 * np.pi * 500 / fs) / (2 * n)
    lo, hi = C.theorem5_rate_bounds(mu, eta, d)
    print(f"\nthe AMB ramp 0 -> 500 Hz in 5 s, d = {d}, mu = {mu}: eta = {eta:.4g}, T = {np.pi / eta:.4g} samples")
    print(f"  Theorem 5 (5.65): every closed-loop pole within [{lo:.9f}, {hi:.9f}]")
    t0 = time.perf_counter()
    fl = C.floquet_rate(mu, d, eta)
    th = np.linspace(0.0, 2 * np.pi, 2001)[:-1]
    quasi = np.exp(np.mean([np.log(C.frozen_pole(mu, d, x)) for x in th]))
    print(f"  exact Floquet rate over the full period: {fl:.9f} ({time.perf_counter() - t0:.1f} s); "
          f"quasi-static average of the frozen pole {quasi:.6f}")
    print(f"  {'f (Hz)':>7} | {'printed: simulated':>18} {'frozen':>8} | {'exact phase: simulated':>22} {'Thm 4':>8}")
    for f in (50, 100, 200, 300, 350, 400, 450):
        t = int(f / 500 * n)
        w = eta * (2 * t + 1)
        print(f"  {f:7.0f} | {C.homogeneous_rate(mu, d, eta, t, 600):18.5f} {C.frozen_pole(mu, d, C.printed_phase_error(w, d)):8.5f} | "
              f"{C.homogeneous_rate(mu, d, eta, t, 600, 'exact'):22.5f} {dominant_pole(mu, d):8.5f}")
    t0 = time.perf_counter()
    e, _ = C.simulate(mu, d, eta, n)
    ex, _ = C.simulate(mu, d, eta, n, law="exact")
    dt_sim = time.perf_counter() - t0
    k = np.argmax(np.abs(e[d + 1:]) > 1.0) + d + 1
    print(f"  printed law: |e| first exceeds the disturbance at {k / n * 500:.0f} Hz; frozen limit "
          f"{C.frozen_speed_limit(mu, d, 1 / fs, 500.0):.1f} Hz; exact-phase residual at 500 Hz {np.abs(ex[-1]):.3e} "
          f"(|S(e^(j 2 eta d))| = {C.chirp_residual(mu, d, 2 * eta):.3e}); two 5 s simulations {dt_sim:.2f} s")


if __name__ == "__main__":
    main()
