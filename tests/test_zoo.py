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
