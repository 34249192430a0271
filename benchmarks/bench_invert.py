"""Speed and optimality of the H-infinity right inverse (eq. 5.37, M = 1): the 4x4 F_R of the
closed loop G_ur1 (identified model with the LQGi, eq. 6.3) with d = 10.  Needs
artefacts/stabilise.h5 (``make run``).  Prints one JSON line; norms as plain gains.

    python benchmarks/bench_invert.py [--delay 10] [--artefacts artefacts]
"""

import argparse
import json
import time
from pathlib import Path

import control as ct

from ambdesign.artefacts import StabiliseArtefact
from ambdesign.invert.matching import right_inverse


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--delay", type=int, default=10)
    ap.add_argument("--artefacts", type=Path, default=Path("artefacts"))
    a = ap.parse_args()
    s = StabiliseArtefact.read(a.artefacts / "stabilise.h5").G_r1
    G = (s.A, s.B, s.C[:4], s.D[:4])  # r1 -> u
    t0 = time.perf_counter()
    r = right_inverse(*G, s.dt, a.delay, reduce_tol=None)
    secs = time.perf_counter() - t0
    print(json.dumps({"delay": a.delay, "seconds": round(secs, 3), "achieved_norm": r.achieved_norm,
                      "bound": r.pick_bound, "gap_percent": r.gap_percent, "single_zero_floor": r.floor,
                      "filter_states": r.F.nstates, "filter_hinf_gain": float(ct.norm(r.F, p="inf")),
                      "gamma_infeasible": r.gamma_infeasible}))


if __name__ == "__main__":
    main()
