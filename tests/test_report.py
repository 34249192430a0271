"""``amb report``: one self-contained HTML page of a run (issue 16, item 2), checked as text
and in a real headless Chromium: it renders, every figure loads, the verdict matches verify.json."""

import html as htmlmod
import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from ambdesign.errors import AmbError
from ambdesign.gates import iso_zone
from ambdesign.report.cli import report_command
from ambdesign.report.run import load_run

# one xdist worker runs the module (``make test`` distributes with --dist loadgroup): its module
# fixtures (the report, about 2 s of CPU, and load_run, 1 s) are built once, not on both workers
pytestmark = pytest.mark.xdist_group("report")

CHROMIUM = next((p for p in (shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome")) if p), None)


@pytest.fixture(scope="module")
def report(small_chain, tmp_path_factory):
    """The report of the small chain, written beside a copy (the shared folder stays untouched)."""
    _, out = small_chain
    path = report_command(out, tmp_path_factory.mktemp("report") / "report.html")
    return out, path, path.read_text()


@pytest.fixture(scope="module")
def run(small_chain):
    """The reference the report is checked against: :func:`load_run` of the same folder, read once
    for the module (about a second of CPU each: every artefact read and its digest checked)."""
    return load_run(small_chain[1])


def test_self_contained_no_network(report):
    _, _, text = report
    assert "<script" not in text.lower()
    for attr in re.findall(r'(?:src|href)="([^"]+)"', text):
        assert attr.startswith(("data:image/png;base64,", "#")), attr
    assert "http://" not in text and "https://" not in text and "@import" not in text


def test_every_figure_of_the_run_is_embedded(report):
    out, _, text = report
    figs = sorted(p.name for p in (out / "figures").glob("*.png"))
    assert figs
    embedded = re.findall(r'<img src="data:image/png;base64,[^"]+" alt="([^"]+)"', text)
    assert sorted(embedded) == figs


def test_verdict_first_and_matches_verify_json(report, run):
    out, _, text = report
    vj = json.loads((out / "verify.json").read_text())
    m = re.search(r'<div id="verdict" class="verdict (ok|bad)" data-passed="(true|false)"\s+data-verify-passed="(\w+)"',
                  text)
    assert m, "no verdict block"
    assert text.index('id="verdict"') < text.index('id="stage-plant"')  # the verdict comes first
    assert m[3] == ("true" if vj["passed"] else "false")
    assert (m[2] == "true") == run.passed == (vj["passed"] and not run.failed_gates)
    n_failed = sum(not g["passed"] for sc in vj["scenarios"].values() for g in sc["gates"].values())
    verify_rows = re.findall(r'data-gate="verify\.[^"]+" data-passed="(true|false)"', text)
    assert len(verify_rows) == sum(len(sc["gates"]) for sc in vj["scenarios"].values()) + n_failed  # + verdict table
    for sc, d in vj["scenarios"].items():
        assert f'data-scenario="{sc}" data-passed="{"true" if d["passed"] else "false"}"' in text


def test_stage_gates_with_margin_and_meaning(report, run):
    out, _, text = report
    st = run.stages["stabilise"]
    assert st.art.gates
    for name, g in st.art.gates.items():
        row = re.search(rf'data-gate="stabilise\.{re.escape(name)}".*?</tr>', text, re.S)[0]
        assert f"{g.margin:+.6g}" in row and htmlmod.escape(g.meaning, quote=False) in row


def test_iso_zone_at_every_speed(report, run):
    out, _, text = report
    rows = run.iso_rows
    speeds = {r["speed_hz"] for r in rows if r["design"] == "lqgi"}
    plant = run.stages["plant"].art
    assert speeds == {float(v) for v in plant.truth_speeds_hz}
    table = re.search(r'<table id="iso-table">.*?</table>', text, re.S)[0]
    for r in rows:
        assert f'zone-{iso_zone(r["peak_db"])}' in table


def test_provenance(report, run):
    out, _, text = report
    prov = text[text.index('id="provenance"'):]
    for lib, vs in run.libraries.items():
        assert f"<th>{lib}</th>" in prov and vs[0] in prov
    for st in run.stages.values():
        assert st.art.header.recipe_sha256[:16] in prov
        for h in st.art.header.inputs.values():
            assert h[:12] in prov
    assert "Recipe as run" in prov


def test_failed_gate_leads_the_verdict(small_chain, tmp_path):
    """A failed verify gate turns the verdict to FAIL, names the gate and says by how much."""
    _, out = small_chain
    d = tmp_path / "run"
    shutil.copytree(out, d)
    vj = json.loads((d / "verify.json").read_text())
    sc = next(iter(vj["scenarios"]))
    g = next(iter(vj["scenarios"][sc]["gates"]))
    vj["scenarios"][sc]["gates"][g].update(passed=False)
    vj["scenarios"][sc]["passed"] = vj["passed"] = False
    (d / "verify.json").write_text(json.dumps(vj))
    text = report_command(d, None).read_text()
    assert 'data-passed="false"' in text[:text.index('id="stage-plant"')]
    assert "<b class=\"fail\">FAIL</b>" in text


def test_not_a_run_folder(tmp_path):
    with pytest.raises(AmbError, match="no ambdesign artefacts"):
        report_command(tmp_path, None)


PROBE = """<script>
window.addEventListener("load", function () {
  var imgs = Array.from(document.images).map(function (i) {
    return {name: i.getAttribute("alt"), w: i.naturalWidth, h: i.naturalHeight, done: i.complete}; });
  var v = document.getElementById("verdict");
  var out = {images: imgs, verdict: v ? v.innerText : null, passed: v ? v.dataset.passed : null,
             verify_passed: v ? v.dataset.verifyPassed : null,
             scenarios: Array.from(document.querySelectorAll("[data-scenario]")).map(function (r) {
               return [r.dataset.scenario, r.dataset.passed]; })};
  var pre = document.createElement("pre"); pre.id = "probe"; pre.textContent = JSON.stringify(out);
  document.body.appendChild(pre);
});
</script>"""


def _chromium(tmp_path: Path, *args: str) -> str:
    cmd = [CHROMIUM, "--headless", "--disable-gpu", "--no-sandbox", "--hide-scrollbars",
           f"--user-data-dir={tmp_path / 'profile'}", "--virtual-time-budget=10000", *args]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    return res.stdout


@pytest.mark.skipif(CHROMIUM is None, reason="no chromium binary on this machine (apt-get install chromium)")
def test_report_in_headless_chromium(report, tmp_path):
    """The page renders in Chromium, every <img> decodes (naturalWidth > 0) and the verdict
    shown is the one verify.json gives; a screenshot is kept beside the report."""
    out, path, text = report
    probe = tmp_path / "probe.html"
    probe.write_text(text.replace("</body>", PROBE + "</body>"))
    dom = _chromium(tmp_path, "--dump-dom", probe.as_uri())
    m = re.search(r'<pre id="probe">(.*?)</pre>', dom, re.S)
    assert m, "the page did not finish loading in Chromium"
    got = json.loads(htmlmod.unescape(m[1]))
    figs = sorted(p.name for p in (out / "figures").glob("*.png"))
    assert sorted(i["name"] for i in got["images"]) == figs
    bad = [i["name"] for i in got["images"] if not (i["done"] and i["w"] > 0 and i["h"] > 0)]
    assert not bad, f"figures that did not load: {bad}"
    vj = json.loads((out / "verify.json").read_text())
    assert got["verify_passed"] == ("true" if vj["passed"] else "false")
    assert got["verdict"].startswith("PASS" if got["passed"] == "true" else "FAIL")
    if not vj["passed"]:
        assert got["passed"] == "false"
    assert dict(got["scenarios"]) == {k: "true" if d["passed"] else "false" for k, d in vj["scenarios"].items()}
    shot = path.with_suffix(".png")
    _chromium(tmp_path, f"--screenshot={shot}", "--window-size=1400,4000", path.as_uri())
    assert shot.stat().st_size > 10_000
