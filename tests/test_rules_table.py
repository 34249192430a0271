"""tools/rules_table.py, the per-stage table of which rule chose each former hand-set default (issue 14):
it must list every rule metric the stages write, and decode the stages' integer rule codes as they do."""

import importlib.util
from pathlib import Path

import numpy as np

from ambdesign.artefact import read_artefact
from ambdesign.stabilise import touchdown

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("rules_table", ROOT / "tools" / "rules_table.py")
rt = importlib.util.module_from_spec(spec)
spec.loader.exec_module(rt)

#: metrics named like a rule that are not one: a code legend and a fixed-point trace
NOT_RULES = {"mode_shift_mode_rule_codes", "mode_shift_mode_rules", "notch_rule_trace_hz"}


def test_every_rule_metric_is_in_the_table(stage_chain):
    """A stage that writes a new ``*_rule*`` metric without a row here fails: the table in the note
    would silently miss that choice."""
    _, out = stage_chain("afc")
    listed = {c[2] for c in rt.CHOICES}
    written = set()
    for st in sorted({c[0] for c in rt.CHOICES}):
        written |= {k for k in read_artefact(out / f"{st}.h5").metrics if "_rule" in k and k not in NOT_RULES}
    assert written, "the small chain wrote no rule metric"
    assert written <= listed, f"rule metrics without a row in tools/rules_table.py: {sorted(written - listed)}"


def test_table_of_the_small_chain(stage_chain, capsys):
    _, out = stage_chain("afc")
    assert rt.main([f"small={out}"]) == 0
    text = capsys.readouterr().out.splitlines()
    assert len(text) == 2 + len(rt.CHOICES)
    m = read_artefact(out / "stabilise.h5").metrics
    row = next(r for r in text if "| liftoff_contact_rule |" in r)
    assert rt._CONTACT(m["liftoff_contact_rule"]) in row and f"liftoff_contact_gain={m['liftoff_contact_gain']:.4g}" in row
    row = next(r for r in text if "| handover_rule |" in r)
    assert ("predicted" if m["handover_rule"] == 1 else "recipe") in row


def test_contact_codes_follow_the_stage():
    """The table's decoding of liftoff_contact_rule has exactly the stage's codes (touchdown.RULES)."""
    assert {k: rt._CONTACT(k) for k in touchdown.RULES} and all(
        not rt._CONTACT(k).startswith("code") for k in touchdown.RULES)
    assert rt._CONTACT(99) == "code 99"
    assert rt._CONTACT(np.int64(3)) == rt._CONTACT(3) != 3  # numpy integers, as artefacts return them, decoded too


def test_bad_argument_is_a_user_error(tmp_path, capsys):
    assert rt.main([str(tmp_path)]) == 2
    assert rt.main([f"x={tmp_path / 'missing'}"]) == 2
    assert "expected NAME=DIR" in capsys.readouterr().err
