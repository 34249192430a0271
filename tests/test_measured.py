"""Measured rig data: the documented CSV and HDF5 formats, a bit-for-bit round trip through
identify, and clear refusals of bad records."""

import h5py
import numpy as np
import pytest

from ambdesign import pipeline
from ambdesign.artefact import read_artefact
from typer.testing import CliRunner

from ambdesign.bench.measured import read_record, write_record_csv, write_record_h5
from ambdesign.cli import app
from ambdesign.errors import DataError
from ambdesign.recipe import load_recipe
from conftest import SMALL, write_recipe

DT = 1e-4


def _export(plant_h5, d, fmt):
    r = CliRunner().invoke(app, ["export-records", str(plant_h5), "--out", str(d), "--format", fmt])
    assert r.exit_code == 0, r.output
    return {k: d / f"{k}.{fmt}" for k in ("prbs", "validation", "sweep")}


@pytest.mark.parametrize("fmt", ["csv", "h5"])
def test_round_trip_identifies_the_same_model(small_chain, tmp_path, fmt):
    _, out = small_chain
    paths = _export(out / "plant.h5", tmp_path, fmt)
    rec = dict(SMALL, plant={"source": "measured", "prbs_path": str(paths["prbs"]),
                             "validation_path": str(paths["validation"]), "sweep_path": str(paths["sweep"])},
               verify={"scenarios": []})
    rp = write_recipe(tmp_path / "m.yaml", rec)
    r = load_recipe(rp)
    o = tmp_path / "o"
    for st in ("plant", "identify"):
        pipeline.run_stage(pipeline.BY_NAME[st], r, rp, o, quiet=True, figures=False)
    a = read_artefact(out / "identify.h5").systems["model"]
    b = read_artefact(o / "identify.h5").systems["model"]
    for m in "ABCD":
        np.testing.assert_allclose(getattr(b, m), getattr(a, m), rtol=0, atol=1e-12 * max(1, np.abs(getattr(a, m)).max()))
    assert "truth_unstable_pole_error_percent" not in read_artefact(o / "identify.h5").metrics


def test_bad_records_are_refused_with_row_or_time(tmp_path):
    rng = np.random.default_rng(0)
    u, y, x = rng.standard_normal((500, 4)), rng.standard_normal((500, 4)), np.sign(rng.standard_normal((500, 4)))
    p = tmp_path / "r.csv"
    write_record_csv(p, u, y, x, 2e-4)
    with pytest.raises(DataError, match="sampled at 5000 Hz"):
        read_record(p, DT)
    write_record_csv(p, u, y, x, DT)
    text = p.read_text().splitlines()
    p2 = tmp_path / "missing.csv"
    p2.write_text("\n".join([",".join(c for c in text[0].split(",") if c != "y3_um")] +
                            [",".join(v for k, v in enumerate(l.split(",")) if k != 7) for l in text[1:]]))
    with pytest.raises(DataError, match=r"missing channel column\(s\) \['y3_um'\]"):
        read_record(p2, DT)
    p3 = tmp_path / "mm.csv"
    p3.write_text("\n".join([text[0].replace("y2_um", "y2_mm")] + text[1:]))
    with pytest.raises(DataError, match=r"'y2_mm' has the wrong unit: expected 'y2_um'"):
        read_record(p3, DT)
    h = tmp_path / "r.h5"
    write_record_h5(h, u, y, x, DT)
    with h5py.File(h, "a") as f:
        f.attrs["y_units"] = "mm"
    with pytest.raises(DataError, match="'y_units' is 'mm', expected 'um'"):
        read_record(h, DT)
    y_nan = y.copy()
    y_nan[120:130, 1] = np.nan
    write_record_csv(p, u, y_nan, x, DT)
    with pytest.raises(DataError, match=r"y2 is NaN/Inf at row 121 \(t = 0.0120 s\)"):
        read_record(p, DT)
    u_clip = u.copy()
    u_clip[300:340, 2] = u.max() + 1.0
    write_record_csv(p, u_clip, y, x, DT)
    with pytest.raises(DataError, match=r"u3 is clipped .* for 40 samples from row 301"):
        read_record(p, DT)
    t_bad = tmp_path / "irregular.csv"
    write_record_csv(t_bad, u, y, x, DT)
    lines = t_bad.read_text().splitlines()
    parts = lines[200].split(",")
    parts[0] = repr(float(parts[0]) + 3e-5)
    lines[200] = ",".join(parts)
    t_bad.write_text("\n".join(lines))
    with pytest.raises(DataError, match="irregular sampling at row 200"):
        read_record(t_bad, DT)
