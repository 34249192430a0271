"""``--figures off``: no figure drawn, the same artefact, the same stage key, and the report says
"figures not drawn" (issue 19)."""

import shutil

from ambdesign import contracts, pipeline
from ambdesign.artefact import content_digest
from ambdesign.cli import app
from ambdesign.recipe import load_recipe
from typer.testing import CliRunner

runner = CliRunner()


def test_detect_figures_off_same_artefact_no_figures(tmp_path, stage_chain):
    """detect run by the pipeline with figures off on a copy of the small chain up to stabilise:
    its artefact has the content digest of the small chain's detect.h5 (drawn with figures), no
    detect figure is published and the earlier run's detect figures are removed; the other
    stages' figures stay."""
    recipe, src = stage_chain("stabilise")
    _, drawn = stage_chain("detect")
    out = tmp_path / "out"
    shutil.copytree(src, out)
    stale = sorted((drawn / "figures").glob("detect_*.png"))
    assert len(stale) >= 4  # the fixture draws them (Figs. 4.5-4.8)
    for p in stale:
        shutil.copy(p, out / "figures" / p.name)
    others = sorted(p.name for p in (out / "figures").glob("*.png") if not p.name.startswith("detect_"))
    assert others
    r = load_recipe(recipe)
    st = contracts.BY_NAME["detect"]
    path, ran = pipeline.run_stage(st, r, recipe, out, figures=False, quiet=True)
    assert ran
    assert content_digest(path) == content_digest(drawn / "detect.h5")
    assert not list((out / "figures").glob("detect_*.png"))
    assert sorted(p.name for p in (out / "figures").glob("*.png")) == others
    assert not list(out.glob(".figures.*"))  # no staging folder left
    # the switch is not a design input: the stage is current whichever way it ran
    ctx = pipeline.context(st, r, recipe, out, False, quiet=True, files=st.input_files(r), figures=True)
    assert pipeline.up_to_date(st, ctx) == (True, "up to date")
    # the report renders and says so for detect, and shows the figures of the stages that have them
    res = runner.invoke(app, ["report", str(out)])
    assert res.exit_code == 0, res.output
    html = (out / "report.html").read_text()
    assert "figures not drawn: no <code>figures/detect_*.png</code>" in html
    assert "figures/stabilise_*.png" not in html and 'data-name="stabilise_sensitivity.png"' in html


def test_figures_option_rejects_other_values(tmp_path, small_recipe):
    res = runner.invoke(app, ["plant", str(small_recipe), "--out", str(tmp_path / "o"), "--figures", "maybe"])
    assert res.exit_code == 2
    assert "--figures" in res.output
    assert not (tmp_path / "o" / "plant.h5").exists()
