"""Experiments of ch. 2.1: PRBS, closed-loop records, sine-sweep FRD, the PID gate."""

import numpy as np
import pytest

from ambdesign import pipeline
from ambdesign.artefact import read_artefact
from ambdesign.bench import experiments as ex
from ambdesign.errors import GateError
from ambdesign.recipe import PRBSSpec, load_recipe
from conftest import SMALL, write_recipe


@pytest.mark.parametrize("bits", [5, 9, 11])
def test_mls_is_maximum_length(bits):
    s = ex.mls(bits)
    L = 2**bits - 1
    assert len(s) == L
    assert s.sum() == 1  # one more +1 than -1
    # two-valued periodic autocorrelation: L at lag 0, -1 elsewhere
    r = np.array([s @ np.roll(s, k) for k in range(L)])
    assert r[0] == L and np.all(r[1:] == -1)


def test_prbs_channels_uncorrelated_and_held():
    spec = PRBSSpec(register_bits=9, clock_divider=3, amplitude_v=0.2)
    u = ex.prbs(3 * 511, spec, seed=5)
    assert set(np.unique(u)) == {-0.2, 0.2}
    assert np.all(u[0::3] == u[1::3])  # held for clock_divider samples
    c = np.corrcoef(u.T)
    assert np.max(np.abs(c - np.eye(4))) < 0.02


def test_plant_artefact_experiments(plant_artefact):
    a = read_artefact(plant_artefact, "ambdesign.plant",
                      required=["experiments/prbs/u", "experiments/prbs/y", "experiments/validation/u",
                                "experiments/sweep/freq_hz", "experiments/sweep/P_re"],
                      required_systems=["initial", "truth_0hz", "truth_500hz"])
    n = int(round(SMALL["experiment"]["prbs"]["duration_s"] / 1e-4))
    assert a.data["experiments/prbs/u"].shape == (n, 4)
    assert a.data["experiments/prbs/y"].shape == (n, 4)
    nf = len(a.data["experiments/sweep/freq_hz"])
    m = a.metrics
    # the log-spaced pass (40 points, fewer where snapping merges neighbours), its extension above 3 kHz at the grid's
    # ratio 1.157 up to Nyquist less one bin of the 0.03 s window (3472, 4019, 4652 Hz: 3 points, 4967 Hz top) and
    # the adaptive sweep's points
    n_log = int(np.sum(a.data["experiments/sweep/log_spaced"]))
    assert m["sweep_extension_points"] + m["sweep_extension_dropped"] == 3 and m["sweep_extend_rule"].startswith("nyquist")
    f = a.data["experiments/sweep/freq_hz"]
    assert int(np.sum(f > 3000.0)) == m["sweep_extension_points"] and m["sweep_top_hz"] == f.max() < 0.5 / 1e-4 - 1 / 0.03
    assert 33 <= n_log <= 43 and nf == n_log + m["sweep_refined_points"] == m["sweep_n_freq"]
    assert np.all(np.diff(a.data["experiments/sweep/freq_hz"]) > 0)
    assert a.data["experiments/sweep/P_re"].shape == (nf, 4, 4)
    assert m["n_states"] == 100 and m["unstable_pole_count"] == 4
    assert m["initial_controller_spectral_radius"] < 1
    assert len(m["unstable_poles_hz"]) == 4
    assert any(abs(f - 1100) < 55 for f in m["flexible_modes_hz"])
    assert any(abs(f - 2000) < 100 for f in m["flexible_modes_hz"])
    # the measured sweep agrees with the high-order model (labelled truth check)
    assert m["truth_sweep_error_db_median"] < 0.2
    # the record holds the PRBS: command = PID output + excitation, so u varies by the excitation
    u, exc = a.data["experiments/prbs/u"], a.data["experiments/prbs/excitation"]
    assert np.corrcoef(u[:, 0], exc[:, 0])[0, 1] > 0.5


def test_experiments_reproducible_with_seed(tmp_path, plant_artefact):
    short = dict(SMALL["experiment"], sweep=dict(SMALL["experiment"]["sweep"], n_freq=4))
    rp = write_recipe(tmp_path / "r.yaml", dict(SMALL, experiment=short))
    p2, _ = pipeline.run_stage(pipeline.BY_NAME["plant"], load_recipe(rp), rp, tmp_path / "o", quiet=True, figures=False)
    a, b = read_artefact(plant_artefact), read_artefact(p2)
    for k in ["experiments/prbs/y", "experiments/validation/u"]:
        np.testing.assert_array_equal(a.data[k], b.data[k])
    other = dict(SMALL, experiment=dict(short, prbs=dict(SMALL["experiment"]["prbs"], seed=7)))
    rp3 = write_recipe(tmp_path / "r3.yaml", other)
    p3, _ = pipeline.run_stage(pipeline.BY_NAME["plant"], load_recipe(rp3), rp3, tmp_path / "o3", quiet=True,
                               figures=False)
    assert not np.array_equal(read_artefact(p3).data["experiments/prbs/y"], a.data["experiments/prbs/y"])


def test_destabilising_pid_is_refused_and_nothing_written(tmp_path):
    bad = dict(SMALL, experiment=dict(SMALL["experiment"], pid={
        "front": {"kp_v_per_um": 0.003, "ki_v_per_um_s": 0.0, "kd_v_s_per_um": 1e-5},
        "rear": {"kp_v_per_um": 0.003, "ki_v_per_um_s": 0.0, "kd_v_s_per_um": 1e-5}}))
    rp = write_recipe(tmp_path / "bad.yaml", bad)
    out = tmp_path / "o"
    out.mkdir()
    (out / "plant.h5").write_bytes(b"previous artefact")
    with pytest.raises(GateError, match="does not stabilise"):
        pipeline.run_stage(pipeline.BY_NAME["plant"], load_recipe(rp), rp, out, quiet=True)
    assert (out / "plant.h5").read_bytes() == b"previous artefact"
