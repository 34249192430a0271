"""A labelled TRUTH CHECK of the GTDF weights the detect stage chose (issue 14): never the source of
a default.

The weights are chosen by ``detect.gtdf.weights_rule`` (model_decoupling, the default) on
rig-visible data only: V from the identification's ARX residual, N and Q / gamma by the filter's
decoupling on the identified model, the model identified at speed and the sweep FRD
(:func:`ambdesign.detect.gtdf.choose_weights`); detect.h5 records every candidate the rule scored.
This script re-designs each admissible candidate of that record, scores it by the same criterion
(``detect.gtdf.weights_criterion``: smallest_detectable_fault, :func:`~ambdesign.detect.gtdf.detectability_db`
with the candidate's recorded noise threshold, predicted from V on the identified model; or decoupling,
:func:`~ambdesign.detect.gtdf.residual_decoupling_db`: the weakest target response over the
strongest summed leak of the other channels, in ``detect.band_hz``) on the truth plants of
plant.h5 (standstill and the top speed, in closed loop with the LQGi), and prints, per filter and
step of the rule, where the rule's choice ranks among the candidates by the truth's worst case.
Nothing here feeds back into a recipe default: before issue 14 the defaults were ranked by this
script's truth figures, which is what the issue forbids.

    python benchmarks/detect_tuning.py ARTEFACTS [RECIPE]

ARTEFACTS holds plant.h5, identify.h5, stabilise.h5 and detect.h5 (written by the rule); RECIPE
(default recipes/ambs.yaml) gives detect.band_hz and the filter design keys.
"""

import sys
import warnings

import numpy as np

from ambdesign.artefacts import DetectArtefact, IdentifyArtefact, PlantArtefact, StabiliseArtefact, truth_label
from ambdesign.detect import robust
from ambdesign.detect.gtdf import (CANDIDATE_COLUMNS, design_gtdf, detectability_db, residual_decoupling_db,
                                   residual_target_and_leak)
from ambdesign.recipe import load_recipe

warnings.simplefilter("ignore")


def main(folder="artefacts", recipe="recipes/ambs.yaml"):
    spec = load_recipe(recipe).detect
    g, band = spec.gtdf, spec.band_hz
    m = IdentifyArtefact.read(f"{folder}/identify.h5").model
    K = StabiliseArtefact.read(f"{folder}/stabilise.h5").lqgi.to_control()
    plant = PlantArtefact.read(f"{folder}/plant.h5")
    met = DetectArtefact.read(f"{folder}/detect.h5").metrics
    if met.get("gtdf_weights_rule") != "model_decoupling":
        sys.exit(f"{folder}/detect.h5 was not designed by weights_rule model_decoupling: nothing to check")
    every = plant.truth_models()
    speeds = sorted({0.0, plant.max_speed_hz})
    truths = [T for T in (every.get(truth_label(s)) for s in speeds) if T is not None]
    srcs = []
    for s, T in zip(speeds, truths):
        src = robust.decoupling_sources(K, T, None, [], np.zeros((0, 4, 4)), band, m.dt)[0]
        src.name = f"truth_{s:g}hz"
        srcs.append(src)
    V = float(met["gtdf_v"])
    ns = len(met["gtdf_decoupling_sources"].split(","))
    noisy = met.get("gtdf_weights_criterion", "decoupling") == "smallest_detectable_fault"
    ncol = len(CANDIDATE_COLUMNS) + ns + (1 + ns if noisy else 0)
    a = float(np.sqrt(2.0 / met["gtdf_n_phys"]))
    what = (f"-20 log10 smallest detectable fault (max(noise part, {a:g} V x summed leak) / min target)" if noisy
            else "min target / max summed leak")
    print(f"# labelled truth check of the rule's GTDF weights ({folder}; V {V:.4g} um^2 from {met['gtdf_v_source']}; "
          f"criterion: worst over {[s.name for s in srcs]} of {what}, {band[0]:g}-{band[1]:g} Hz)")
    print("| filter | step | candidates scored | rule's choice (N, rho) | its truth worst (dB) | truth's best (dB) "
          "| rank of the choice by the truth |")
    print("|---|---|---|---|---|---|---|")
    for i in range(1, len(met["gtdf_n"]) + 1):
        rows = np.asarray(met[f"gtdf_weight_candidates_{i}"], float).reshape(-1, ncol)
        chosen = (met["gtdf_n"][i - 1], met["gtdf_rho"][i - 1])
        for step, label in ((0.0, "N at Q = 0"), (1.0, "Q / gamma")):
            sel = rows[(rows[:, 0] == step) & (rows[:, 4] == 1.0)]
            scores = []
            for row in sel:
                N, rho = row[1:3]
                f = design_gtdf(m.A, m.B, m.C, i - 1, gamma=g.gamma, Q=rho * g.gamma / V, V=V, N=N,
                                thr=g.algorithm1_threshold, gain_form=g.gain_form)
                if noisy:  # the noise part as the rule predicted it (column after the decouplings)
                    eps = row[len(CANDIDATE_COLUMNS) + ns]
                    scores.append(min(detectability_db(*residual_target_and_leak(f, m.dt, s), a, eps) for s in srcs))
                else:
                    scores.append(min(residual_decoupling_db(f, m.dt, s) for s in srcs))
            scores = np.array(scores)
            pick = (np.isclose(sel[:, 1], chosen[0], rtol=1e-9) &
                    (np.isclose(sel[:, 2], chosen[1], rtol=1e-9) if step else sel[:, 2] == 0.0))
            k = int(np.flatnonzero(pick)[0])
            rank = 1 + int(np.sum(scores > scores[k] + 1e-9))
            print(f"| {i} | {label} | {len(sel)} | ({sel[k, 1]:.3g}, {sel[k, 2]:.3g}) | {scores[k]:.2f} | "
                  f"{scores.max():.2f} | {rank} of {len(sel)} |")


if __name__ == "__main__":
    main(*sys.argv[1:])
