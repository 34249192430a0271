"""The invert stage's safety gates on the small recipe's chain: no stable F_R at any delay (the
stage raises and writes nothing), and an unsafe DOBC (not written, the filters still are)."""

import shutil

import numpy as np
import pytest

from ambdesign import pipeline
from ambdesign.artefact import read_artefact
from ambdesign.errors import GateError
from ambdesign.invert import dobc as db
from ambdesign.numerics import closed_loop_radius
from ambdesign.recipe import load_recipe
from conftest import SMALL, write_recipe


def _ctx(tmp_path, small_chain, extra: dict):
    out = tmp_path / "a"
    shutil.copytree(small_chain[1], out)
    (out / "invert.h5").unlink()
    rp = write_recipe(tmp_path / "r.yaml", dict(SMALL, **extra))
    return pipeline.context(pipeline.BY_NAME["invert"], load_recipe(rp), rp, out, force=True, quiet=True,
                            figures=False), out


def test_no_stable_filter_writes_nothing(tmp_path, small_chain):
    """Configuration 2 with M = 1: G_ur2(1) = 0 puts ||E||_inf >= 1 for every stable F, so no
    H-infinity F_R exists at any delay."""
    ctx, out = _ctx(tmp_path, small_chain, {"invert": {"configuration": 2, "delays": [1], "dobc": {"weights": "fixed"}}, "afc": {"configuration": 2}})
    with pytest.raises(GateError, match="no stable F_R for configuration 2"):
        pipeline.BY_NAME["invert"].run(ctx)
    assert not (out / "invert.h5").exists()


def test_unsafe_dobc_is_not_written(tmp_path, small_chain, monkeypatch):
    """A frozen alpha whose loop is unstable: the DOBC is withheld and says why, F_R is written."""
    monkeypatch.setattr(db, "worst_frozen_radius", lambda plants, K, dobc, alphas: {k: 1.25 for k in plants})
    ctx, out = _ctx(tmp_path, small_chain, {"invert": {"delays": [10], "dobc": {"weights": "fixed"}}})
    pipeline.BY_NAME["invert"].run(ctx)
    art = read_artefact(out / "invert.h5", "ambdesign.invert")
    assert art.metrics["dobc_available"] == 0 and art.metrics["dobc_rho_worst_model"] == 1.25
    assert "dobc_Q" not in art.systems and "F_R_d10" in art.systems
    assert b"spectral radius 1.25" in np.asarray(art.data["dobc_unavailable_reason"]).tobytes()


def test_frozen_alpha_radius(small_chain):
    """alpha = 0 is the LQGi loop alone (checked by the shared closed-loop test); on the design
    model any stable Q keeps the loop stable (the Youla parameterisation, eq. 4.8), even thirty
    times the designed one, while on the high-order truth plant that Q breaks the loop: the gate
    must see it there."""
    inv = read_artefact(small_chain[1] / "invert.h5", "ambdesign.invert")
    stab = read_artefact(small_chain[1] / "stabilise.h5", "ambdesign.stabilise")
    m = read_artefact(small_chain[1] / "identify.h5", "ambdesign.identify").systems["model"]
    T = read_artefact(small_chain[1] / "plant.h5", "ambdesign.plant").systems["truth_0hz"]
    K = stab.systems["lqgi"].to_control()
    Q, Ru, Ry = (inv.systems[k].to_control() for k in ("dobc_Q", "dobc_Ru", "dobc_Ry"))
    plants = {"model": (m.A, m.B, m.C, np.zeros((4, 4))), "truth_0hz": (T.A, T.B, T.C, T.D)}
    dd = db.DOBC("q0", Q, Ru, Ry, 1.0, 0.0, [Q.nstates, Q.nstates])
    assert db.loop_radius(plants["model"], K, dd, np.zeros(4)) == pytest.approx(closed_loop_radius(plants["model"], K), abs=1e-9)
    alphas = db.frozen_alphas([0.5])
    assert len(alphas) == 17
    assert all(v < 1 for v in db.worst_frozen_radius(plants, K, dd, alphas).values())
    loud = db.worst_frozen_radius(plants, K, db.DOBC("q0", Q * 30.0, Ru, Ry, 1.0, 0.0, [Q.nstates, Q.nstates]), alphas)
    assert loud["model"] < 1 and loud["truth_0hz"] >= 1
