"""tools/metric_table.py, the guard that a refactoring changes no result: it must see a changed,
a missing and a new metric, and accept an explained one."""

import importlib.util
import json
import shutil
from pathlib import Path

import h5py

from ambdesign.artefact import _tree_digest

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("metric_table", ROOT / "tools" / "metric_table.py")
mt = importlib.util.module_from_spec(spec)
spec.loader.exec_module(mt)


def test_metric_table_sees_every_change(stage_chain, tmp_path, capsys):
    _, out = stage_chain("stabilise")
    d = tmp_path / "run"
    shutil.copytree(out, d)
    table = tmp_path / "table.json"
    assert mt.main(["write", str(d), str(table)]) == 0
    assert mt.main(["check", str(d), str(table)]) == 0
    with h5py.File(d / "stabilise.h5", "r+") as f:
        v = f["metrics/sensitivity_peak_db"][()]
        del f["metrics/sensitivity_peak_db"]
        f["metrics/sensitivity_peak_db"] = v * (1 + 1e-5)  # beyond rtol 1e-6
        f["metrics/brand_new"] = 1.0
        f.attrs["content_sha256"] = _tree_digest(f)  # re-signed, as a stage writing these values would
    capsys.readouterr()
    assert mt.main(["check", str(d), str(table)]) == 1
    text = capsys.readouterr().out
    assert "changed  stabilise.sensitivity_peak_db" in text and "new      stabilise.brand_new" in text
    ref = json.loads(table.read_text())
    assert ref["environment"]["numpy"] == __import__("numpy").__version__  # where the table was written
    ref["explained"] = {"stabilise.sensitivity_peak_db": "test", "stabilise.brand_new": "test"}
    ref["environment"]["scipy"] = "0.0-elsewhere"  # a table written on another numerical environment
    table.write_text(json.dumps(ref))
    capsys.readouterr()
    assert mt.main(["check", str(d), str(table)]) == 0  # said, but the metrics decide
    assert '"scipy": "0.0-elsewhere -> ' in capsys.readouterr().out
    assert mt.main(["write", str(d), str(table), "--why", "test rebase"]) == 0
    ref = json.loads(table.read_text())  # the explanations are history now, and excuse nothing later
    assert ref["explained"] == {} and ref["rebased"][-1]["explained_before"]["stabilise.brand_new"] == "test"
    (d / "identify.h5").unlink()
    assert mt.main(["check", str(d), str(table)]) == 1
    assert "missing  identify." in capsys.readouterr().out
