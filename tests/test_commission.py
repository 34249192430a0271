"""Commissioning: the designed chain stabilises generated spindles at every recipe speed
(checked independently with python-control on the plant the plant stage builds), including the
issue's hard case (6 kg, unstable poles up to 170 Hz, first bending mode near 1 kHz collocated
and strongly visible at the rear bearing), and fails with the best spectral radius otherwise."""

from __future__ import annotations

import json

import control as ct
import numpy as np
import pytest
import yaml

from ambdesign.bench.initial import initial_controller
from ambdesign.bench.spindle import build_spindle
from ambdesign.errors import GateError
from ambdesign.recipe import load_recipe
from ambdesign.zoo.commission import commission, commission_command
from ambdesign.zoo.generator import generate_one

pytestmark = pytest.mark.slow  # each search takes 10-40 s alone: `make test-slow` and CI run them

HARD = dict(mass_target_kg=6.0, length_m=0.36, bending_fixed_hz=1000.0, sensor_front="collocated",
            sensor_rear="collocated", rear_bearing=0.9, front_bearing=0.2, pole_target_hz=170.0,
            pole_target_is="highest", whirl_band_fraction=0.1)


def _radii(path):
    r = load_recipe(path)
    K = initial_controller(r.experiment, r.dt_s)
    sp = build_spindle(r.plant)
    out = []
    for v in r.plant.speeds_hz:
        A, B, C, D = sp.discrete(v, r.dt_s)
        out.append(float(np.max(np.abs(ct.feedback(ct.ss(A, B[:, :4], C, D[:, :4], r.dt_s), K).poles()))))
    return out


def test_hard_collocated_case(tmp_path):
    g = generate_one(7, 0, tmp_path, HARD)
    c = g.params["checks"]
    assert max(c["unstable_poles_hz"]) > 160 and 900 < c["first_bending_hz"] < 1100
    assert max(c["first_mode_visibility_at_bearings"]) > 0.5  # strongly visible at the rear bearing
    out = commission_command(g.recipe, tmp_path / "hard_commissioned.yaml")
    radii = _radii(out)
    assert len(radii) == 3 and max(radii) < 1.0
    res = json.loads(out.with_suffix(".commission.json").read_text())
    assert res["check"]["worst_spectral_radius"] == pytest.approx(max(radii), abs=1e-9)
    assert res["check"]["worst_sensitivity_peak_db"] < 12.0
    raw = yaml.safe_load(out.read_text())
    assert raw["experiment"]["controller"]["kind"] == "chain"
    assert {s["type"] for s in raw["experiment"]["controller"]["front"]} <= {"pid", "lead_lag", "lowpass2", "notch", "gain"}


@pytest.mark.parametrize("index", [0, 1])
def test_generated_spindles(tmp_path, index):
    g = generate_one(0, index, tmp_path)
    out = commission_command(g.recipe, None)  # in place
    assert out == g.recipe
    assert max(_radii(out)) < 1.0


def test_impossible_case_reports_best_radius(tmp_path):
    g = generate_one(0, 0, tmp_path)
    raw = yaml.safe_load(g.recipe.read_text())
    for b in ("front_bearing", "rear_bearing"):  # 900x the negative stiffness: poles near 1.5-2 kHz
        raw["plant"][b]["capacity_n"] *= 900.0
    p = tmp_path / "impossible.yaml"
    p.write_text(yaml.safe_dump(raw))
    with pytest.raises(GateError, match=r"best reaches a closed-loop spectral radius [1-9]\.\d+"):
        commission(load_recipe(p), polish_evals=40)


@pytest.mark.parametrize("structure", ["pid+lead_lag+lowpass2", "pid+notch"])
def test_evaluate_bit_for_bit_with_the_former_evaluation(tmp_path, structure):
    """The score with each stage's polynomials built once per candidate and the chain's response
    on the grid once for all speeds is the former evaluation's, bit for bit (so the same search
    and the same design), at the rule starts and along a short Nelder-Mead polish (stable and
    unstable candidates, the refined grid at the closed loop's poles included)."""
    import scipy.optimize as so

    from ambdesign.zoo import commission as cm

    g = generate_one(0, 0, tmp_path)
    ps = cm.plant_set(load_recipe(g.recipe))
    xs = list(cm.starts(structure, ps))
    so.minimize(lambda x: (xs.append(x.copy()), cm.evaluate(*cm.decode(x, structure, ps), ps).value)[1], xs[0],
                method="Nelder-Mead", options={"maxfev": 25, "adaptive": True})
    scores = [(cm.evaluate(*cm.decode(x, structure, ps), ps), cm.evaluate_legacy(*cm.decode(x, structure, ps), ps))
              for x in xs]
    assert all(a == b for a, b in scores)
    assert any(a.rho < 1 for a, _ in scores)  # the sensitivity and the refined grid were compared too


def test_two_bending_modes_in_reach(tmp_path):
    """zoo-s0-003 (12 kg, unstable poles up to 216 Hz, first bending 636 Hz with a 612-660 Hz whirl
    split at top speed, second bending 1370 Hz, rear sensor outboard): none of the four structures
    stabilises every speed (the 80 Hz rigid-body pair and both bending modes trade off, best
    spectral radius 1.00385); the notch on each of the FE model's first two flexible modes does."""
    g = generate_one(0, 3, tmp_path)
    out = commission_command(g.recipe, tmp_path / "s003.yaml")
    assert max(_radii(out)) < 1.0
    res = json.loads(out.with_suffix(".commission.json").read_text())
    assert res["structure"] == "pid+notch+notch+lowpass2"
    assert all(t["spectral_radius"] >= 1.0 for t in res["tried"] if t["structure"] != res["structure"])
