"""Which UIOs of thesis ch. 3 exist on the bench spindle (a finding for the detect stage).

For the truth plant and identified models of several orders: the direct UIO of eq. 3.9 for
fault case 1 (channels 1, 2) and case 2 (all four), the GTDF bank with the thesis defaults
(gamma = Q = 1e-5, V = 0.7 I, N = I), whether the UIO on each virtual plant exists (3.30) and how
many undetectable modes block it, the residual separation of target to nuisance (dB, 1 Hz and
100 Hz) on the design model, and the largest non-minimum-phase zeros of the channel-1 path.

    python benchmarks/detect_existence.py
"""

import warnings

import numpy as np
import scipy.linalg as sla

from ambdesign.bench.experiments import levitated_state, prbs_record
from ambdesign.bench.pid import pid_controller
from ambdesign.bench.spindle import build_spindle
from ambdesign.detect.gtdf import design_gtdf
from ambdesign.detect.uio import check_existence
from ambdesign.lti import freqresp
from ambdesign.recipe import Recipe
from ambdesign.stages.identify import identify_model

warnings.simplefilter("ignore")
DT = 1e-4


def nmp_zeros(A, B, C, k=4):
    n, m, p = A.shape[0], B.shape[1], C.shape[0]
    M = np.block([[A, B], [C, np.zeros((p, m))]])
    N = sla.block_diag(np.eye(n), np.zeros((p, m)))
    z = sla.eigvals(M, N)
    z = z[np.isfinite(z) & (np.abs(z) > 1)]
    return np.round(np.sort(np.abs(z))[::-1][:k], 2).tolist()


def main():
    r = Recipe()
    sp = build_spindle(r.plant)
    K = pid_controller(r.experiment.pid, DT)
    x0 = levitated_state(sp, K, DT, 4, 0.3)
    rec, _ = prbs_record(sp, K, DT, 4, r.experiment.prbs, 6.0, 1, 0.05, x0)
    A, B, C, D = sp.discrete(0.0, DT)
    models = {"truth (100 states)": (A, B[:, :4], C, D[:, :4])}
    for order in (18, 20, 24, None):
        models[f"identified, {order or 84} states"] = identify_model(rec.u, rec.y, 20, 20, 2, order)[2]
    print("| model | direct UIO case 1 | case 2 | virtual-plant UIOs exist (undetectable modes) | "
          "residual separation ch1, 1 / 100 Hz (dB) | largest NMP zeros ch1 |")
    print("|---|---|---|---|---|---|")
    for name, (A, B, C, D) in models.items():
        e1, _ = check_existence(A, C, B[:, :2])
        e2, _ = check_existence(A, C, B)
        cells, sep = [], None
        for i in range(4):
            g = design_gtdf(A, B, C, i, gamma=1e-5, Q=1e-5, V=0.7, N=1.0)
            cells.append(f"{'yes' if g.existence.exists else 'no'} ({len(g.existence.undetectable)})")
            if i == 0:
                T = freqresp((A - g.L @ C, B, g.H @ C, np.zeros((4, 4))), [1.0, 100.0], DT)
                sep = 20 * np.log10(np.linalg.norm(T[:, :, 0], axis=1) / np.linalg.norm(T[:, :, 1:], ord=2, axis=(1, 2)))
        print(f"| {name} | {'exists' if e1.exists else e1.reason()} | {'exists' if e2.exists else 'no: ' + e2.reason()[:40]} | "
              f"{', '.join(cells)} | {sep[0]:.1f} / {sep[1]:.1f} | {nmp_zeros(A, B[:, :1], C[:1])} |")


if __name__ == "__main__":
    main()
