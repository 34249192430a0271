"""The afc stage's gates on the small recipe's chain: each raises GateError and writes nothing."""

import shutil

import pytest

from ambdesign import pipeline
from ambdesign.artefact import System, read_artefact, write_artefact
from ambdesign.errors import ArtefactError, GateError
from ambdesign.recipe import load_recipe
from conftest import SMALL, write_recipe

AFC = pipeline.BY_NAME["afc"]


def _ctx(tmp_path, small_chain, extra: dict):
    out = tmp_path / "a"
    shutil.copytree(small_chain[1], out)
    (out / "afc.h5").unlink()
    rp = write_recipe(tmp_path / "r.yaml", dict(SMALL, **extra))
    return pipeline.context(AFC, load_recipe(rp), rp, out, force=True, quiet=True, figures=False), out


def test_configuration_mismatch(tmp_path, small_chain):
    ctx, out = _ctx(tmp_path, small_chain, {"invert": {"configuration": 2, "reference": "highpass"}, "afc": {"configuration": 2}})
    with pytest.raises(ArtefactError, match="holds the F_R of configuration 1"):
        AFC.run(ctx)
    assert not (out / "afc.h5").exists()


def test_no_filter_for_the_objective(tmp_path, small_chain):
    ctx, out = _ctx(tmp_path, small_chain, {"afc": {"objective": "y"}})
    with pytest.raises(ArtefactError, match="holds no F_R for objective 'y'"):
        AFC.run(ctx)
    assert not (out / "afc.h5").exists()


def test_no_stable_gain_writes_nothing(tmp_path, small_chain):
    """F_R with its sign flipped: G F_R ~ -z^-d, which no IAFC gain stabilises (the root at z = 1
    moves outward for every mu > 0), so the design gate must refuse every delay."""
    ctx, out = _ctx(tmp_path, small_chain, {})
    p = out / "invert.h5"
    inv = read_artefact(p, "ambdesign.invert")
    systems = {k: (System.from_matrices(s.A, s.B, -s.C, -s.D, s.dt, s.input_names, s.output_names) if k.startswith("F_R_d") else s)
               for k, s in inv.systems.items()}
    write_artefact(p, inv.schema, recipe_sha256=inv.attrs["recipe_sha256"], inputs={}, metrics=inv.metrics, systems=systems,
                   data=inv.data, attrs={k: v for k, v in inv.attrs.items() if k in ("problem", "configuration", "method")},
                   nan_allowed=inv.nan_allowed)  # the table's "not applicable" entries (issue 16)
    with pytest.raises(GateError, match="no delay admits a stable AFC gain"):
        AFC.run(ctx)
    assert not (out / "afc.h5").exists()
