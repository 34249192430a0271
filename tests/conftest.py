import os
from pathlib import Path

import pytest
import yaml

os.environ.setdefault("MPLBACKEND", "Agg")

ROOT = Path(__file__).resolve().parents[1]

FAST_SEARCH = {"n_random": 40, "n_polish": 1, "polish_evals": 60}
SMALL = {
    "name": "test-spindle",
    "experiment": {
        "prbs": {"duration_s": 2.0, "validation_duration_s": 0.5, "settle_s": 0.1},
        "sweep": {"n_freq": 40, "f_min_hz": 10.0, "f_max_hz": 3000.0, "settle_s": 0.02, "measure_s": 0.03},
    },
    "stabilise": {"lqgi": {"bandwidth_min_hz": 16.0, "search": FAST_SEARCH},
                  "liftoff": {"bandwidth_min_hz": 5.0, "search": dict(FAST_SEARCH, seed=1)}},
    "verify": {"scenarios": [{"kind": "levitate", "lift_s": 0.2, "hold_s": 0.4},
                             {"kind": "liftoff_lqgi", "lift_s": 0.2, "settle_s": 0.2, "hold_s": 0.6},
                             {"kind": "step_force", "duration_s": 0.6}]},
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
def plant_artefact(small_chain) -> Path:
    """plant.h5 of the small recipe."""
    return small_chain[1] / "plant.h5"


def _built_once(tmp_path_factory, name: str, build) -> Path:
    """Build into a folder shared by all xdist workers, under a file lock, once per test run."""
    import fcntl

    base = tmp_path_factory.getbasetemp()
    # under xdist each worker has its own basetemp below the run's folder; share that folder
    root = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
    d = root / name
    with open(root / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (d / "done").exists():
            d.mkdir(exist_ok=True)
            build(d)
            (d / "done").write_text("ok")
    return d


@pytest.fixture(scope="session")
def small_chain(tmp_path_factory):
    """All artefacts of the small recipe (plant, identify, stabilise, verify), built once per
    test run.  Returns (recipe path, artefact folder); copy the folder before changing it."""
    from ambdesign import pipeline
    from ambdesign.recipe import load_recipe

    def build(d):
        rp = write_recipe(d / "small.yaml", SMALL)
        r = load_recipe(rp)
        for st in pipeline.STAGES:
            pipeline.run_stage(st, r, rp, d / "out", quiet=True)

    d = _built_once(tmp_path_factory, "small_chain", build)
    return d / "small.yaml", d / "out"
