"""An artefact written by an older ambdesign (a lower schema_version) is stale: `amb run` re-runs its
stage and a stage reading it refuses it (exit 2) unless --force (ambdesign.pipeline.older_schema).
afc.h5 version 3 added the normalised GAFC's gain limit that verify applies; a version-2 file
silently ran verify without it (the zoo's GAFC divergence on spindle 000, issue 14)."""

import shutil

import h5py
import pytest

from ambdesign import contracts, pipeline
from ambdesign.artefacts import AFCArtefact
from ambdesign.errors import ArtefactError
from ambdesign.recipe import load_recipe


@pytest.fixture
def old_afc(stage_chain, tmp_path, monkeypatch):
    """The small chain's afc.h5 written again, the same content, as ambdesign's version 2 wrote it."""
    rp, out = stage_chain("afc")
    d = tmp_path / "out"
    shutil.copytree(out, d)
    art = AFCArtefact.read(d / "afc.h5")
    assert art.header.schema_version == AFCArtefact.VERSION == 3
    st = contracts.BY_NAME["afc"]
    with monkeypatch.context() as m:
        m.setattr(AFCArtefact, "VERSION", 2)
        art.write(d, recipe_sha256=art.header.recipe_sha256, inputs={k: d / contracts.BY_NAME[k].filename
                                                                     for k in st.inputs})
    with h5py.File(d / "afc.h5", "r") as f:
        assert int(f.attrs["schema_version"]) == 2
    return rp, d


def test_older_afc_is_not_up_to_date(old_afc):
    rp, d = old_afc
    r = load_recipe(rp)
    st = contracts.BY_NAME["afc"]
    ok, why = pipeline.up_to_date(st, pipeline.context(st, r, rp, d, False, quiet=True))
    assert not ok and "older ambdesign (schema_version 2; this one writes 3)" in why


def test_verify_refuses_an_older_afc_unless_forced(old_afc):
    rp, d = old_afc
    r = load_recipe(rp)
    with pytest.raises(ArtefactError, match=r"afc\.h5: stale: written by an older ambdesign .* re-run `amb afc`"):
        pipeline.check_inputs(contracts.BY_NAME["verify"], r, d)
    pipeline.check_inputs(contracts.BY_NAME["verify"], r, d, force=True)  # --force: the user's choice


def test_current_afc_is_accepted(stage_chain):
    rp, out = stage_chain("afc")
    pipeline.check_inputs(contracts.BY_NAME["verify"], load_recipe(rp), out)
