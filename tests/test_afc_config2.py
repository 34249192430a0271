"""Configuration 2 (thesis ch. 6.3): the AFC signal at the plant input.  G_ur2(1) = 0, so invert
matches a DC blocker M instead of M = 1, the AFC engages above the unstable low speeds, and at
constant speed the synchronous control command falls."""

import json
import shutil

import control as ct
import numpy as np
import pytest

from ambdesign.cli import app
from conftest import SMALL, write_recipe
from typer.testing import CliRunner

runner = CliRunner()


def _model_and_lqgi(small_chain):
    from ambdesign.artefact import read_artefact

    out = small_chain[1]
    st = read_artefact(out / "stabilise.h5", "ambdesign.stabilise")
    m = read_artefact(out / "identify.h5", "ambdesign.identify").systems["model"]
    return st, m


def test_closed_loop_r2_is_the_stage_map(small_chain):
    """afc.sim.closed_loop_r2 (the verify wiring) on the identified model equals stabilise's G_ur2 (eq. 6.4)."""
    from ambdesign.afc.sim import closed_loop_r2, lqgi_with_r1
    from ambdesign.lti import freqresp

    st, m = _model_and_lqgi(small_chain)
    Kr1 = lqgi_with_r1(st.data["lqgi/K0"], st.data["lqgi/Ki"], st.data["lqgi/L0"], m.A, m.B, m.C, m.dt)
    G = closed_loop_r2(Kr1, (m.A, m.B, m.C, m.D), slice(0, 8))
    S = st.systems["G_r2"].to_control()
    f = np.array([0.0, 3.0, 50.0, 400.0, 2000.0])
    np.testing.assert_allclose(freqresp(G, f, m.dt), freqresp(S, f, m.dt), atol=1e-8)


def test_dc_blocker_removes_the_unit_circle_floor(small_chain):
    """With M = 1 the zeros of G_ur2 at z = 1 force ||E|| >= 1; with the DC blocker the floor is 0
    and the H-infinity synthesis reaches the Nevanlinna-Pick bound."""
    from ambdesign.invert.matching import dc_blocker_ref, error_system, right_inverse
    from ambdesign.invert.design import unit_circle_zero_floor, unit_circle_zeros

    st, _ = _model_and_lqgi(small_chain)
    S = st.systems["G_r2"]
    G = (S.A, S.B, S.C[:4], S.D[:4])
    Gs = ct.ss(*G, S.dt)
    assert np.any(np.abs(unit_circle_zeros(Gs) - 1.0) < 1e-6)
    d = 10
    ref = dc_blocker_ref(d, 2.0, S.dt)
    assert unit_circle_zero_floor(Gs, None, d) == pytest.approx(1.0, abs=1e-9)
    assert unit_circle_zero_floor(Gs, ref, d) < 1e-9
    r = right_inverse(*G, S.dt, d, eps=1e-2, ref=ref, reduce_tol=None)
    assert np.max(np.abs(np.linalg.eigvals(r.F.A))) < 1.0
    assert r.pick_bound <= r.achieved_norm < 1.002 * r.pick_bound < 1.0
    # the exact norm is the grid maximum (AB13DD through linfnorm, not ct.norm's pole heuristic)
    from ambdesign.lti import freqresp

    f = np.linspace(0.0, 0.5 / S.dt, 3000)
    grid = np.linalg.svd(freqresp(error_system(Gs, r.F, d, ref), f, S.dt), compute_uv=False)[:, 0].max()
    assert grid <= r.achieved_norm * (1 + 1e-6) and grid > 0.98 * r.achieved_norm


@pytest.mark.parametrize("data, key", [
    ({"afc": {"configuration": 2}}, "afc.configuration = 2 but invert.configuration = 1"),
    ({"invert": {"reference": "highpass"}}, "invert.reference: highpass"),
    ({"invert": {"configuration": 2, "reference": "lowpass"}, "afc": {"configuration": 2}}, "invert.reference: lowpass"),
    ({"invert": {"configuration": 2, "reference": "highpass"}, "afc": {"configuration": 2, "objective": "y"}},
     "afc.objective: y"),
])
def test_configuration_recipe_errors(tmp_path, data, key):
    rp = write_recipe(tmp_path / "bad.yaml", dict(SMALL, **data))
    r = runner.invoke(app, ["afc", str(rp), "--out", str(tmp_path / "o")])
    assert r.exit_code == 2 and key in r.output and "bad.yaml" in r.output


# invert, afc and verify on the small chain (17 s CPU): `make test-slow` and CI; CI's config-2 chain
# (recipes/ambs_config2.yaml) also gates its spin hold reduction (40 dB) and checks its afc metrics in the table
@pytest.mark.slow
def test_configuration_2_end_to_end(tmp_path, small_chain):
    sc = [{"kind": "spin", "name": "c2", "profile": "constant", "speed_hz": 200.0, "hold_s": 0.8, "afc_on_s": 0.1,
           "runs": ["iafc"], "hold_reduction_min_db": 30.0, "ramp_reduction_min_db": None, "decay_check": False}]
    rec = dict(SMALL, invert={"delays": [10], "configuration": 2, "reference": "highpass", "dobc": {"weights": "fixed"}},
               afc={"configuration": 2, "n_speeds": 6}, verify={"scenarios": sc})
    rp = write_recipe(tmp_path / "c2.yaml", rec)
    shutil.copytree(small_chain[1], tmp_path / "a")
    r = runner.invoke(app, ["run", str(rp), "--out", str(tmp_path / "a"), "--figures", "off"])
    assert r.exit_code == 0, r.output[-3000:]
    from ambdesign.artefact import read_artefact

    afc = read_artefact(tmp_path / "a" / "afc.h5", "ambdesign.afc")
    assert afc.attrs["configuration"] == 2 and "G_ur2" in afc.systems
    assert afc.metrics["p_worst_predicted"] < 1
    # near DC the loop cannot work (G F_R z^d -> M -> 0): the stage finds it and engages above
    assert afc.metrics["p_below_range_max"] >= 1 and afc.metrics["engage_speed_hz"] == afc.metrics["speed_min_hz"]
    m = json.loads((tmp_path / "a" / "verify.json").read_text())["scenarios"]["c2"]["metrics"]
    assert m["iafc.hold_reduction_db"] > 30 and m["iafc.diverged"] == 0
