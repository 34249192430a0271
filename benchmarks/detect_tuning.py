"""GTDF weights against the truth figures (issue 4: "tune gamma, Q, V, N for the best truth
figures").  Reads the default pipeline's artefacts (run `make run` first); for each weight set it
designs the bank on the identified model and prints the design-model decoupling and the labelled
truth figures (filters on the 100-state plant in closed loop with the LQGi, standstill and
500 Hz spin), in the 1-100 Hz band.

    python benchmarks/detect_tuning.py [artefacts]
"""

import sys
import time
import warnings

import numpy as np

from ambdesign.artefacts import IdentifyArtefact, PlantArtefact, StabiliseArtefact, truth_label
from ambdesign.detect import bank as bk
from ambdesign.recipe import DetectSpec

warnings.simplefilter("ignore")


def main(folder="artefacts"):
    m = IdentifyArtefact.read(f"{folder}/identify.h5").model
    K = StabiliseArtefact.read(f"{folder}/stabilise.h5").lqgi.to_control()
    plant = PlantArtefact.read(f"{folder}/plant.h5")
    truths = {truth_label(v): plant.truth[v] for v in (0.0, 500.0) if v in plant.truth}
    f = np.geomspace(1.0, 100.0, 120)
    print("| gain | Q/gamma | N | V | rho(A-LC) | decoupling model (dB) | truth 0 Hz | truth 500 Hz | estimate decoupling truth 0 / 500 Hz (dB) | s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    grid = [("printed", r, N) for r in (1.0, 0.5) for N in (1.0, 1e-6)]
    grid += [("predictor", r, N) for r in (1.0, 0.5, 0.1, 0.01) for N in (1.0, 1e-3, 1e-6)]
    for form, ratio, N in grid:
            for V in (0.7,):
                spec = DetectSpec(gtdf=dict(gamma=1e-5, q=1e-5 * ratio, v=V, n=N, gain_form=form))
                t0 = time.perf_counter()
                try:
                    b = bk.design_bank(m.A, m.B, m.C, m.dt, spec)
                except ValueError as exc:
                    print(f"| {form} | {ratio:g} | {N:g} | {V:g} | unstable: {str(exc).split('(')[1].split(',')[0]} | | | | | |")
                    continue
                rho = max(float(np.max(np.abs(np.linalg.eigvals(g.A - g.L @ g.C)))) for g in b.filters)
                mm = bk.open_loop_maps(b, f)
                row = [bk.residual_separation_db(mm).min()]
                est = []
                for T in truths.values():
                    tm = bk.closed_loop_maps(b, (T.A, T.B, T.C, T.D), K, f)
                    row.append(bk.residual_separation_db(tm).min())
                    est.append(bk.estimate_separation_db(tm).min())
                print(f"| {form} | {ratio:g} | {N:g} | {V:g} | {rho:.5f} | " + " | ".join(f"{x:.1f}" for x in row)
                      + f" | {' / '.join(f'{x:.1f}' for x in est)} | {time.perf_counter() - t0:.1f} |")


if __name__ == "__main__":
    main(*sys.argv[1:])
