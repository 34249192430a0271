"""The recipe defaults that tune a design are the rules on rig-visible data (issue 14, part 1: no
default may stand because it passed on the bench's truth); the former hand-set values stay
selectable, and the CI recipes run on the rules."""

import pytest
import yaml

from ambdesign.recipe import DOBCSpec, IdentifySpec, Recipe, StabiliseSpec, load_recipe
from conftest import ROOT

#: (section path, key, the rule's value): the schema default of each former hand-set tuning
RULES = [(("identify",), "na", "auto"), (("identify",), "nb", "auto"), (("identify",), "order", "auto"),
         (("identify",), "detrend", "linear"), (("stabilise",), "mode_shift_fraction", "auto"),
         (("detect", "gtdf"), "weights_rule", "model_decoupling"),
         (("detect", "decision"), "threshold_rule", "false_alarm_rate"),
         (("detect", "decision"), "threshold_floor", "frd_leak"),
         (("detect", "estimator"), "delay_rule", "converged"), (("invert", "dobc"), "weights", "auto"),
         (("stabilise",), "handover_rule", "predicted"),
         (("detect", "decision"), "notch_bandwidth_hz", "auto"), (("detect", "decision"), "arm_s", "auto")]

#: the recipes CI runs end to end (.ci/run)
CI = ["ambs", "ambs_variant", "ambs_config2", "own_spindle_file", "own_spindle_fe", "zoo_s0_001", "zoo_s0_000"]

#: held values, each with its reason in the recipe, for CI's time: the variant's orders and drift (its 26-state
#: rule model passes every gate, but its invert costs 143 s against 26; s38).  zoo_s0_001's order, held at 18 in
#: s38-s40 (for CI's time since s39: its 30-state model's stabilise, 240 s against 47), runs on the rule since s40
#: (the LQGi fit to the initial loop on the least-squares problem's QR reduction: stabilise 47.7 CPU-s on 30 states)
HELD: dict = {"ambs_variant": {"identify.na": 20, "identify.nb": 20, "identify.order": 18,
                               "stabilise.mode_shift_fraction": 0.1}}


def _get(obj, path, key):
    for p in path:
        obj = getattr(obj, p) if not isinstance(obj, dict) else obj.get(p, {})
    return getattr(obj, key) if not isinstance(obj, dict) else obj.get(key, None)


@pytest.mark.parametrize("path, key, rule", RULES, ids=[".".join(p + (k,)) for p, k, _ in RULES])
def test_the_default_is_the_rule(path, key, rule):
    assert _get(Recipe(), path, key) == rule


def test_the_former_hand_set_values_stay_selectable():
    s = IdentifySpec(na=20, nb=20, order=18, detrend="none")
    assert (s.na, s.nb, s.order, s.na_tried, s.largest_na_nb) == (20, 20, 18, [20], (20, 20))
    assert DOBCSpec(weights="fixed").weights == "fixed"
    assert StabiliseSpec(mode_shift_fraction=0.1).mode_shift_fraction == 0.1
    with pytest.raises(Exception, match="weights"):
        DOBCSpec(weights="tuned")


@pytest.mark.parametrize("name", CI)
def test_ci_recipes_run_on_the_rules(name):
    """Every CI recipe resolves each rule key to the rule (a held value would need a reason in
    the recipe and a line here), and writes none of them out (the default is the rule)."""
    r = load_recipe(ROOT / "recipes" / f"{name}.yaml")
    held = HELD.get(name, {})
    assert {".".join(p + (k,)): _get(r, p, k) for p, k, v in RULES if _get(r, p, k) != v} == held
    raw = yaml.safe_load((ROOT / "recipes" / f"{name}.yaml").read_text())
    written = [".".join(p + (k,)) for p, k, _ in RULES if _get(raw, p, k) is not None]
    assert written == list(held)


def test_ci_runs_these_recipes():
    """CI (.ci/run) runs the default recipe (`make run`) and the Makefile's CI_PLANTS (`make ci-plants`),
    each with its metrics table: the same recipes as :data:`CI`."""
    from conftest import ROOT

    line = next(s for s in (ROOT / "Makefile").read_text().splitlines() if s.startswith("CI_PLANTS :="))
    plants = line.split(":=", 1)[1].split()
    assert sorted(["ambs"] + plants) == sorted(CI) and len(plants) == len(set(plants))
    assert all((ROOT / "tests" / "metric_tables" / f"{r}.json").is_file() for r in CI)
    run = (ROOT / ".ci" / "run").read_text()
    assert "\nmake -k -j2 --output-sync=target ci-plants OUT=artefacts\n" in run and "metric_tables/ambs.json" in run
    # what make would run (-n: print only; the install stamp taken as made): each plant's chain, then its table check
    import subprocess

    dry = subprocess.run(["make", "-n", "-o", ".venv/.installed", "ci-plants", "OUT=artefacts"], cwd=ROOT,
                         capture_output=True, text=True, check=True).stdout
    for r in plants:
        assert f"amb run recipes/{r}.yaml --out artefacts/ci/{r}" in dry, (r, dry)
        assert f"metric_table.py check artefacts/ci/{r} tests/metric_tables/{r}.json" in dry, (r, dry)
