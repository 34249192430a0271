"""The afc stage's parallel structure (issue 19), on the small recipe's chain: after the single-tone
choice one batch holds every task that needs only the chosen d and mu, with figures on the
convergence figures' curves too; nothing is computed for the figures after it, and no figure process
is waited for but Fig. 6.3's (drawn from the start).  With figures off the batch has no curve tasks
and afc.h5 is the same, bit for bit."""

import shutil

import numpy as np

from ambdesign.contracts import STAGES


def _run_afc(tmp_path, stage_chain, monkeypatch, figures: bool, tag: str):
    """The afc stage forced on a copy of the chain, recording design.run_parallel's batches (task
    counts, and whether design_iafc had returned) and the functions given to in_background."""
    import ambdesign.afc.design as design
    import ambdesign.stages.afc as stage
    from ambdesign.pipeline import run_stage
    from ambdesign.recipe import load_recipe

    recipe, src = stage_chain("afc")
    out = tmp_path / tag
    shutil.copytree(src, out)
    batches, background, state = [], [], {"designed": False}
    real_batch, real_design, real_bg = design.run_parallel, stage.design_iafc, stage.in_background

    def batch(tasks):
        batches.append((len(tasks), state["designed"]))
        return real_batch(tasks)

    def designed(*a, **k):
        des = real_design(*a, **k)
        state["designed"] = True
        return des

    def bg(draw, *a, **k):
        background.append(draw.__name__)
        return real_bg(draw, *a, **k)

    monkeypatch.setenv("AMB_THREADS", "2")
    monkeypatch.setattr(design, "run_parallel", batch)
    monkeypatch.setattr(stage, "design_iafc", designed)
    monkeypatch.setattr(stage, "in_background", bg)
    run_stage(next(s for s in STAGES if s.name == "afc"), load_recipe(recipe), recipe, out, force=True, quiet=True,
              figures=figures)
    monkeypatch.undo()  # the next run wraps the real functions again
    return out, batches, background


def test_one_batch_after_the_choice_holds_the_figures_curves(tmp_path, stage_chain, monkeypatch):
    import h5py

    from ambdesign.artefact import read_artefact

    on, b_on, bg_on = _run_afc(tmp_path, stage_chain, monkeypatch, True, "on")
    off, b_off, bg_off = _run_afc(tmp_path, stage_chain, monkeypatch, False, "off")
    art = read_artefact(on / "afc.h5", "ambdesign.afc")
    n_speeds = len(np.asarray(art.data["speeds_hz"]))
    n_delays = len(np.asarray(art.data["table"]))  # every delay tried, one row each
    # design_iafc's one batch: the double tone, 5 comparison-law tasks, the chirp analysis, 5 range checks,
    # (figures on) the curves: 3 loci and a diagonal per delay (every delay's curve at its gain is the search's); the
    # speeds' gain limits.  No batch after the design returned (the curves are not computed again for the figures).
    plain = 1 + 5 + 1 + 5 + n_speeds
    assert [n for n, after in b_off] == [plain] and not any(after for _, after in b_off)
    assert len(b_on) == 1 and not b_on[0][1]
    assert b_on[0][0] - plain == 3 + n_delays
    # no figure process is waited for in the stage's tail: only Fig. 6.3's runs in the background
    assert bg_on == ["_ideal_inverse_figure"] and bg_off == []
    for name in ("dominant_pole", "inverse_diagonal", "iafc_gafc", "chirp", "ideal_inverse"):
        assert (on / "figures" / f"afc_{name}.png").stat().st_size > 0
    # figures on or off, the same artefact
    def items(path):
        got = {}
        with h5py.File(path, "r") as f:
            f.visititems(lambda k, o: got.__setitem__(k, np.asarray(o[()])) if isinstance(o, h5py.Dataset) else None)
        return got

    a, b = items(on / "afc.h5"), items(off / "afc.h5")
    assert set(a) == set(b)
    for k in a:
        if not k.endswith("seconds"):
            assert np.array_equal(a[k], b[k], equal_nan=a[k].dtype.kind in "fc"), k
