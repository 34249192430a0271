"""The zoo generator: reproducible per seed, spans the issue's ranges (checked on the linear
plant the plant stage builds), and the benchmark's summary on fabricated per-spindle results."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from ambdesign.bench.spindle import build_spindle
from ambdesign.recipe import load_recipe
from ambdesign.bench.summary import pole_summary
from ambdesign.zoo.generator import generate, generate_one

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def zoo30(tmp_path_factory):
    out = tmp_path_factory.mktemp("zoo30")
    return [generate_one(3, i, out) for i in range(30)]


def test_reproducible_per_seed(tmp_path):
    a = generate(2, 5, tmp_path / "a")
    b = generate(2, 5, tmp_path / "b")
    for pa, pb in zip(a, b):
        assert pa.read_text() == pb.read_text()
        ja, jb = (json.loads(p.with_suffix(".params.json").read_text()) for p in (pa, pb))
        assert ja["drawn"] == jb["drawn"]
        with np.load(pa.with_suffix(".npz")) as za, np.load(pb.with_suffix(".npz")) as zb:
            assert np.array_equal(za["K"], zb["K"])
    c = generate_one(6, 0, tmp_path / "c")
    assert c.params["drawn"] != json.loads(a[0].with_suffix(".params.json").read_text())["drawn"]


def test_spans_the_ranges(zoo30):
    mass = [g.params["derived"]["rotor_mass_kg"] for g in zoo30]
    length = [g.params["drawn"]["length_m"] for g in zoo30]
    assert 3.0 <= min(mass) and max(mass) <= 31.0 and min(mass) < 6 and max(mass) > 20
    assert 0.25 <= min(length) and max(length) <= 0.8 and min(length) < 0.32 and max(length) > 0.6
    uns = [u for g in zoo30 for u in g.params["checks"]["unstable_poles_hz"]]
    assert 30 <= min(uns) < 50 and 150 < max(uns) <= 220
    f1 = [g.params["checks"]["first_bending_hz"] for g in zoo30]
    assert 600 <= min(f1) < 750 and 1700 < max(f1) <= 2500
    styles = {s for g in zoo30 for s in g.params["checks"]["sensor_style"]}
    assert styles == {"collocated", "inboard", "outboard"}
    assert any(any(g.params["checks"]["mode_node_between_sensor_and_bearing"]) for g in zoo30)
    assert any(max(g.params["checks"]["first_mode_visibility_at_bearings"]) > 0.4 for g in zoo30)
    assert any(g.params["drawn"]["thrust_collar"] for g in zoo30)
    tops = [g.params["checks"]["top_speed_hz"] for g in zoo30]
    assert min(tops) >= 100
    # the touchdown clearance at most half the air gap (the rotor meets its touchdown bearings before its poles)
    # and the recipe default where that is smaller: both occur in the draw
    cl = [(load_recipe(g.recipe).plant.touchdown.clearance_um, g.params["drawn"]["air_gap_m"] * 1e6) for g in zoo30]
    assert all(c <= 0.5 * gap + 1e-3 and c <= 200.0 for c, gap in cl)
    assert any(c == 200.0 for c, _ in cl) and any(c < 200.0 for c, _ in cl)


def test_physics_from_the_linear_plant(zoo30):
    """The recorded checks are the plant stage's own: rebuild three spindles from their recipes."""
    for g in zoo30[:3]:
        r = load_recipe(g.recipe)
        sp = build_spindle(r.plant)
        s = pole_summary(sp.continuous(0.0)[0], r.dt_s, continuous=True)
        assert s["unstable_pole_count"] == 4
        assert all(30 <= u <= 220 for u in s["unstable_poles_hz"])
        assert 600 <= s["flexible_modes_hz"][0] <= 2500
        assert s["unstable_poles_hz"] == g.params["checks"]["unstable_poles_hz"]
        # the forward whirl at top speed is still subcritical
        top = r.plant.speeds_hz[-1]
        fw = g.params["checks"]["first_whirls_hz_top_speed"][1]
        assert top <= 0.6 * fw + 5


def test_rejections_are_recorded(zoo30):
    rules = {r["rule"] for g in zoo30 for r in g.params["rejected"]}
    assert rules <= {"geometry", "poles", "capacity", "bending", "speed"}
    assert rules  # 30 draws always hit some rule


def _bench():
    spec = importlib.util.spec_from_file_location("zoo_bench", ROOT / "benchmarks" / "zoo.py")
    m = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(m)
    return m


def test_benchmark_summary_on_fabricated_results():
    b = _bench()
    ok = {"spindle": "a", "passed": True, "failed_stage": None, "attempts": 1, "times_s": {"total": 100.0, "plant": 5.0},
          "gates": {"commission.spectral_radius": b._gate(0.99, 1.0, "<"),
                    "verify.levitate.centre": b._gate(2.0, 5.0, "<=", "um")}}
    bad = {"spindle": "b", "passed": False, "failed_stage": "stabilise", "attempts": 2,
           "times_s": {"total": 300.0, "plant": 7.0},
           "gates": {"commission.spectral_radius": b._gate(0.995, 1.0, "<"),
                     "stabilise.completed": b._gate(0, 1, ">=", reason="sensitivity 13.6 dB > 9.5 dB")}}
    s = b.summarise([ok, bad], retried=[])
    assert s["overall_pass_rate"] == 0.5
    assert s["gates"]["commission.spectral_radius"]["pass_rate"] == 1.0
    assert s["gates"]["commission.spectral_radius"]["worst_spindle"] == "b"
    assert s["gates"]["stabilise.completed"]["pass_rate"] == 0.0
    assert s["gates"]["verify.levitate.centre"]["n"] == 1
    assert s["median_time_per_spindle_s"] == 200.0
    assert s["retried"] == ["b"]
    assert s["failed_stage"] == {"b": "stabilise"}
    assert "stabilise.completed" in b.table(s)


def _plant_set_stub(f2):
    """A plant set with only the physics the rule starts read (no state space: starts and decode
    never touch it)."""
    from ambdesign.zoo import commission as cm

    return cm.PlantSet(speeds=[0.0], systems=[], dt=1e-4, f_hz=np.array([10.0]), frd=[], modal=[],
                       ks=np.array([5e6, 4e6]), ki=np.array([1000.0, 900.0]), amp_k=0.5, f_unstable_hz=200.0,
                       f_unstable_low_hz=150.0, f_bending_hz=640.0, f_bending2_hz=f2)


def test_second_flexible_mode_rule():
    from ambdesign.zoo.commission import second_mode_hz

    assert second_mode_hz([635.9, 635.9, 1369.7, 1369.7]) == 1369.7
    assert second_mode_hz([611.7, 659.7, 1298.6]) == 1298.6  # a whirl split is not a second mode
    assert second_mode_hz([640.0, 700.0]) == 0.0


@pytest.mark.parametrize("f2, expect_f2", [(1370.0, 1370.0), (0.0, 1280.0)])
def test_two_notch_starts_sit_on_the_fe_modes(f2, expect_f2):
    """The two-notch structure's rule starts: a notch on each of the first two flexible modes of
    the FE model (twice the first where there is no second), the low-pass at twice the second
    (capped at 0.4 / dt), the PID from the bearing physics as for the other structures."""
    from ambdesign.zoo import commission as cm

    ps = _plant_set_stub(f2)
    xs = cm.starts(cm.TWO_NOTCH, ps)
    assert len(xs) == 4
    for x in xs:
        front, rear = cm.decode(x, cm.TWO_NOTCH, ps)
        for side, s in ((front, 0), (rear, 1)):
            assert [st["type"] for st in side] == ["pid", "notch", "notch", "lowpass2"]
            assert side[1]["f_hz"] == pytest.approx(640.0) and side[2]["f_hz"] == pytest.approx(expect_f2)
            assert side[1]["zeta_pole"] == pytest.approx(0.25) and side[1]["zeta_zero"] == pytest.approx(0.025)
            assert side[3]["f_hz"] == pytest.approx(min(2 * expect_f2, 0.4 / ps.dt))
            kappa = side[0]["kp_v_per_um"] * ps.amp_k * ps.ki[s] * 1e6 / ps.ks[s]
            assert kappa == pytest.approx(1.6) or kappa == pytest.approx(2.5)


def test_two_notch_replaces_the_four_only_when_strictly_better(monkeypatch):
    """design(): the two-notch search cannot displace the four structures' best unless it scores
    strictly lower (so spindles the four commission keep their design)."""
    from ambdesign.zoo import commission as cm

    ps = _plant_set_stub(1370.0)
    x4 = cm.starts("pid+lowpass2", ps)[0]
    x2 = cm.starts(cm.TWO_NOTCH, ps)[0]
    for four, two, winner in ((3.0, 3.0, "pid+lowpass2"), (3.0, 2.9, cm.TWO_NOTCH), (100.4, 17.8, cm.TWO_NOTCH)):
        def fake(names, ps_, pe, rs, log, more_while_db=0.0, more_max=0, four=four, two=two):
            assert (pe, rs) == (300, 2)
            if names == [cm.TWO_NOTCH]:
                assert (more_while_db, more_max) == (0.5, 4)  # restarts on while a round gains 0.5 dB
                return [(two, cm.TWO_NOTCH, x2, cm.Score(two, 0.99, two, 0.0))], 900, [{"structure": cm.TWO_NOTCH}]
            assert names == list(cm.STRUCTURES) and more_max == 0  # the four searched as before
            return [(four, "pid+lowpass2", x4, cm.Score(four, 0.99, four, 0.0))], 2432, [{"structure": "pid+lowpass2"}]

        monkeypatch.setattr(cm, "_search", fake)
        d = cm.design(ps)
        assert d.structure == winner and d.evaluations == 3332 and len(d.tried) == 2


#: CI's zoo spindles: the generator's seed 0 at these indices (recipes/zoo_s0_III.yaml)
CI_ZOO = [0, 1]


@pytest.mark.parametrize("index", CI_ZOO)
def test_ci_zoo_spindle_is_the_generators(tmp_path, index):
    """CI's zoo spindles (recipes/zoo_s0_III.yaml, recipes/examples/zoo-s0-III.npz) are what the
    generator draws for seed 0 at their index: the FE matrices (to rounding: the node positions bit
    for bit, M, K, G within 1e-9 of their largest entry), the recipe's plant,
    identify, stabilise and verify sections as generated, and the generator's header comment (the
    drawn parameters).  Only the FE path (moved beside the other example data),
    ``experiment.controller`` (written by ``amb commission``, which takes minutes, so CI runs the
    committed result) and the values a recipe holds against the rule, each with its reason in the
    recipe and listed in tests/test_recipe_defaults.HELD (none for CI's zoo spindles since s40), may differ."""
    from test_recipe_defaults import HELD, RULES

    name = f"zoo_s0_{index:03d}"
    g = generate_one(0, index, tmp_path)
    npz = f"zoo-s0-{index:03d}.npz"
    with np.load(tmp_path / npz) as a, np.load(ROOT / "recipes/examples" / npz) as b:
        assert sorted(a) == sorted(b) and np.array_equal(a["z"], b["z"])
        # the geometry's root (the centre diameter whose FE f1 is the drawn one, through an eigensolve)
        # moves in its 12th digit between machines: zoo-s0-001's 0.07513789141968 m was written as
        # 0.07513789141995 m here (s39), and M, K, G by 1.4e-11 of their largest entry; a draw moves them by percents
        assert all(np.abs(a[k] - b[k]).max() <= 1e-9 * np.abs(b[k]).max() for k in "MKG")
    header = [ln for ln in g.recipe.read_text().splitlines() if ln.startswith("#")]
    assert (ROOT / "recipes" / f"{name}.yaml").read_text().splitlines()[:len(header)] == header
    gen = load_recipe(g.recipe).model_dump()
    ci = load_recipe(ROOT / "recipes" / f"{name}.yaml").model_dump()
    for r in (gen, ci):
        r["plant"]["fe"].pop("path")
        r["experiment"].pop("controller")
    rule = {".".join(path + (key,)): v for path, key, v in RULES}
    for key, value in HELD.get(name, {}).items():
        section, k = key.split(".")
        assert (gen[section].pop(k), ci[section].pop(k)) == (rule[key], value)
    assert ci == gen
