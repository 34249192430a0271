"""The thesis figures of issue 18 on the small recipe's chain: the afc and invert stages draw
Figs. 6.3, 6.8 and 6.12, a ramp spin scenario with the single and the double tone draws the traces
of Figs. 6.16/6.17 and the u3 spectrograms of Fig. 6.22, from series verify.h5 keeps."""

import shutil

import numpy as np
from conftest import SMALL, write_recipe
from typer.testing import CliRunner

from ambdesign.artefacts import VerifyArtefact
from ambdesign.cli import app

runner = CliRunner()


def test_stage_figures_of_issue_18(tmp_path, small_chain):
    figs = small_chain[1] / "figures"
    for name in ("afc_ideal_inverse", "invert_error_frequency_config2", "invert_error_split"):
        assert (figs / f"{name}.png").stat().st_size > 1000, name
    sc = [{"kind": "spin", "name": "r100", "profile": "ramp", "speed_hz": 100.0, "ramp_s": 0.4, "hold_s": 1.2,
           "runs": ["iafc", "iafc_double"], "hold_reduction_min_db": None, "ramp_reduction_min_db": None,
           "decay_check": False}]
    rp = write_recipe(tmp_path / "s.yaml", dict(SMALL, verify={"scenarios": sc}))
    out = tmp_path / "a"
    shutil.copytree(small_chain[1], out)
    r = runner.invoke(app, ["verify", str(rp), "--out", str(out)])
    assert r.exit_code == 0, r.output[-2000:]
    for name in ("verify_r100", "verify_r100_traces", "verify_r100_spectrogram_u3"):
        assert (out / "figures" / f"{name}.png").stat().st_size > 1000, name
    s = VerifyArtefact.read(out / "verify.h5").series["r100"]
    n_win = int(round(2.0 / 0.02))  # ramp + hold + ramp in 20 ms windows
    assert s["t_env"].shape == (n_win,) and s["iafc_y_lo"].shape == (n_win, 4)
    assert "iafc_double_y_lo" not in s  # the traces are LQGi alone against the single tone (Figs. 6.16, 6.17)
    assert np.all(s["lqgi_u_lo"] <= s["lqgi_u_hi"])
    assert s["iafc_double_spec_u3"].shape == s["iafc_spec_u3"].shape == (len(s["spec_f"]), len(s["spec_t"]))
