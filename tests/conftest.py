import os
from pathlib import Path

import pytest
import yaml

os.environ.setdefault("MPLBACKEND", "Agg")

ROOT = Path(__file__).resolve().parents[1]

SMALL = {
    "name": "test-spindle",
    "experiment": {
        "prbs": {"duration_s": 0.6, "validation_duration_s": 0.3, "settle_s": 0.1},
        "sweep": {"n_freq": 6, "f_min_hz": 20.0, "f_max_hz": 800.0, "settle_s": 0.02, "measure_s": 0.03},
    },
    "verify": {"scenarios": [{"kind": "levitate", "lift_s": 0.2, "hold_s": 0.4}]},
}


def write_recipe(path: Path, data: dict) -> Path:
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.fixture
def small_recipe(tmp_path) -> Path:
    return write_recipe(tmp_path / "small.yaml", SMALL)


@pytest.fixture(scope="session")
def spindle():
    from ambdesign.bench.spindle import build_spindle
    from ambdesign.recipe import BenchPlant

    return build_spindle(BenchPlant())


@pytest.fixture(scope="session")
def plant_artefact(tmp_path_factory) -> Path:
    """plant.h5 from the small recipe, built once per session."""
    from ambdesign import pipeline
    from ambdesign.recipe import load_recipe

    d = tmp_path_factory.mktemp("plant")
    rp = write_recipe(d / "small.yaml", SMALL)
    path, _ = pipeline.run_stage(pipeline.BY_NAME["plant"], load_recipe(rp), rp, d / "out", quiet=True)
    return path
