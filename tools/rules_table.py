"""Which rule chose each former hand-set default of the design stages, and the value it chose, read
from the artefacts of one or more runs (issue 14: "the note lists, per stage, the rule that now chooses
each former hand-set default and the values it chose on the bench and on three zoo spindles").

    python tools/rules_table.py NAME=DIR [NAME=DIR ...] [--markdown]

Each DIR holds a run's ``<stage>.h5`` artefacts (a stage that is absent or refused its write shows
"-").  Every row is one design choice: the metric that names its rule and the metrics holding the
value it chose, both exactly as the stage wrote them (integer rule codes are decoded with the
stage's own code table).  Values still set by the recipe are listed too, marked ``recipe``, so the
table says what is still hand-set as plainly as what is not; a choice the stage makes by one fixed
rule that writes no rule metric (afc's dominant pole) is named by that rule.

The list :data:`CHOICES` must cover every ``*_rule`` metric the stages write: ``tests/test_rules_table.py``
fails when a stage writes a rule metric that is not listed here, so the table cannot silently miss one.
"""

from __future__ import annotations

import argparse
import math
import numbers
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def _codes(table: dict):
    return lambda v: table.get(int(v), f"code {v}") if isinstance(v, numbers.Real) and v == v else v


def _gains_rules() -> dict:
    from ambdesign.stages.stabilise import GAINS_RULES
    return dict(enumerate(GAINS_RULES))


#: integer rule codes, as the stages define them (ambdesign/stages/stabilise.py GAINS_RULES, stabilise/handover.py,
#: stabilise/touchdown.py RULES)
_GAINS = _codes(_gains_rules())
_HANDOVER = _codes({0: "recipe", 1: "predicted"})
_START = _codes({0: "weight_search", 1: "initial_fit"})
_CONTACT = _codes({-1: "no contact check", 0: "lift-off LQGi lifts (kappa<1)", 1: "LQGi lifts",
                   2: "lift-off LQGi kept (may chatter)", 3: "contact-constrained search"})

#: (stage, what it sets, rule metric, decoder, [metrics holding the value chosen]); a rule written
#: "=label" is not a metric: the stage has one fixed rule (a text label), or "=recipe" the recipe sets it
CHOICES: list[tuple[str, str, str, object, list[str]]] = [
    ("plant", "PRBS amplitude", "prbs_amplitude_rule", None, ["prbs_amplitude_v", "prbs_pilot_peak_um", "prbs_peak_um"]),
    ("plant", "sweep refinement", "sweep_refine_rule", None, ["sweep_refined_points", "sweep_refine_levels_run"]),
    ("plant", "sweep top", "sweep_extend_rule", None, ["sweep_top_hz", "sweep_extension_points", "sweep_extension_dropped"]),
    ("identify", "model order", "order_rule", None, ["order_chosen", "na_chosen", "nb_chosen"]),
    ("identify", "modes kept / dropped", "order_mode_rule", None, ["order_modes_dropped_hz", "unchecked_modes_hz"]),
    ("identify", "computation delay in the reduced model", "reduction_delay_rule", None, ["reduction_taken"]),
    ("stabilise", "LQGi start", "lqgi_start_rule", _START, []),
    ("stabilise", "LQGi gains", "lqgi_gains_rule", _GAINS, ["lqgi_design_score_db", "design_bandwidth_hz"]),
    ("stabilise", "LQGi sigma_max(S) limit on the FRD", "lqgi_frd_sv_rule", None, ["lqgi_frd_sv_limit_db", "lqgi_frd_sv_peak_db"]),
    ("stabilise", "bending-mode uncertainty", "mode_shift_rule", None, ["mode_shift_fraction", "mode_shift_mode_rules"]),
    ("stabilise", "lift-off gains", "liftoff_gains_rule", _GAINS, ["liftoff_design_score_db", "liftoff_bandwidth_hz"]),
    ("stabilise", "lift-off controller (contact)", "liftoff_contact_rule", _CONTACT,
     ["liftoff_contact_model", "liftoff_contact_criterion", "liftoff_contact_fallback", "liftoff_contact_gain"]),
    ("stabilise", "handover time", "handover_rule", _HANDOVER, ["handover_s"]),
    ("stabilise", "design target", "=recipe", None, ["sensitivity_target_db"]),
    ("detect", "thresholds", "threshold_rule", None, ["threshold_false_alarms_per_hour", "detection_threshold"]),
    ("detect", "GTDF weights", "gtdf_weights_rule", None, ["gtdf_weights_criterion", "gtdf_n_phys", "gtdf_rho"]),
    ("detect", "GTDF Q", "gtdf_q_rule", None, ["gtdf_q"]),
    ("detect", "UIO shift (case 1)", "direct_uio_shift_rule_case1", None, ["direct_uio_shift_case1"]),
    ("detect", "UIO shift (case 2)", "direct_uio_shift_rule_case2", None, ["direct_uio_shift_case2"]),
    ("detect", "estimator", "estimator_rule", None, ["estimator_kind"]),
    ("detect", "estimator delay", "estimator_delay_rule", None, ["estimator_delay_samples"]),
    ("detect", "notch bandwidth", "notch_bandwidth_rule", None, ["notch_bandwidth_hz", "notch_rule_trace_hz"]),
    ("detect", "notch DC tracker corner", "notch_dc_bandwidth_rule", None,
     ["notch_dc_bandwidth_hz", "notch_dc_memory_s", "notch_dc_bandwidth_min_hz"]),
    ("detect", "decision arming", "decision_arm_rule", None, ["decision_arm_s"]),
    ("invert", "DOBC weights", "dobc_weights_rule", None,
     ["dobc_weights_peak", "dobc_weights_order", "dobc_weights_fu_hz", "dobc_weights_candidates_tried"]),
    ("invert", "DOBC robustness reading", "dobc_weights_robust_rule", None, ["dobc_weights_small_gain"]),
    ("invert", "DOBC uncertainty at an unresolved resonance", "dobc_weights_uncertainty_resonance_rule", None,
     ["dobc_weights_uncertainty_resonance_hz"]),
    ("invert", "DOBC schedule", "dobc_schedule_rule", None, ["dobc_speed_max_hz"]),
    ("afc", "IAFC delay d and gain mu", "=dominant_pole_actual_FR", None,
     ["delay", "mu", "mu_max_numeric", "p_worst_predicted", "thesis_delay", "thesis_mu_single"]),
    ("afc", "IAFC gain margin (mu <= mu_bar / margin)", "=recipe", None, ["gain_margin"]),
]


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return "n/a" if math.isnan(v) else f"{v:.4g}"
    if isinstance(v, (list, tuple)):
        if not v:
            return "[]"
        head = ", ".join(_fmt(x) for x in v[:4])
        return f"[{head}{', ...' if len(v) > 4 else ''}]"
    return str(v)


def read_runs(runs: dict[str, Path]) -> dict[str, dict[str, dict]]:
    """``{run: {stage: metrics}}`` of each run's artefacts (absent stage: not in the dict)."""
    from ambdesign.artefact import read_artefact

    out = {}
    for name, d in runs.items():
        out[name] = {}
        for st in sorted({c[0] for c in CHOICES}):
            p = Path(d) / f"{st}.h5"
            if p.is_file():
                out[name][st] = read_artefact(p).metrics
    return out


def rows(metrics: dict[str, dict[str, dict]]) -> list[list[str]]:
    """One row per choice: stage, what it sets, rule metric, then per run "rule; value; ...";
    a metric the run did not write is left out of its cell."""
    out = []
    for stage, what, rule, dec, chosen in CHOICES:
        cells = []
        for run in metrics:
            m = metrics[run].get(stage)
            if m is None:
                cells.append("-")
                continue
            head = rule[1:] if rule.startswith("=") else (dec(m[rule]) if dec and rule in m else m.get(rule, "-"))
            vals = [f"{k}={_fmt(m[k])}" for k in chosen if k in m]
            cells.append("; ".join([str(head)] + vals))
        out.append([stage, what, "(fixed)" if rule.startswith("=") else rule] + cells)
    return out


def markdown(metrics: dict[str, dict[str, dict]]) -> str:
    head = ["stage", "choice", "rule metric"] + list(metrics)
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(c.replace("|", "/") for c in r) + " |" for r in rows(metrics)]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="NAME=DIR: a run's artefact folder")
    a = ap.parse_args(argv)
    runs = {}
    for r in a.runs:
        name, sep, d = r.partition("=")
        if not sep or not Path(d).is_dir():
            print(f"rules_table: {r!r}: expected NAME=DIR with DIR an artefact folder", file=sys.stderr)
            return 2
        runs[name] = Path(d)
    print(markdown(read_runs(runs)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
