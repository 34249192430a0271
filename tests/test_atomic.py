"""Writes that survive kills: a SIGTERM or SIGKILL in the middle of writing a large artefact
leaves the previous artefact intact and (at once for SIGTERM, at the next run for SIGKILL) no
temporary file; temporaries are fsync'ed with their folder before the rename, follow the umask,
and figures are published only with their artefact."""

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from ambdesign import artefact as h5layer
from ambdesign import contracts, pipeline
from ambdesign.artefacts import PlantArtefact
from ambdesign.errors import GateError
from ambdesign.recipe import load_recipe
from bad_inputs import recipe_file
from conftest import ROOT, SMALL

WRITER = textwrap.dedent("""
    import sys, numpy as np
    from ambdesign.runtime import handle_termination
    from ambdesign.artefact import write_artefact
    handle_termination()
    rng = np.random.default_rng(0)  # many datasets: the handler runs between two (not inside gzip)
    data = {f"records/r{i}": rng.random(int(sys.argv[2])) for i in range(60)}
    write_artefact(sys.argv[1], "ambdesign.plant", recipe_sha256="new", data=data)
""")


def _old(path):
    return h5layer.write_artefact(path, "ambdesign.plant", recipe_sha256="old", metrics={"n": 1},
                                  data={"x": np.arange(10.0)})


def _temporaries(folder):
    return sorted(p.name for p in Path(folder).iterdir() if p.name.startswith("."))


def _kill_mid_write(tmp_path, sig):
    target = _old(tmp_path / "plant.h5")
    before = h5layer.content_digest(target)
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    p = subprocess.Popen([sys.executable, "-c", WRITER, str(target), str(500_000)], env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t0 = time.time()
    while not any(n.endswith(".tmp") for n in _temporaries(tmp_path)):  # the write has begun
        assert p.poll() is None, p.communicate()
        assert time.time() - t0 < 60
        time.sleep(0.02)
    time.sleep(0.2)
    p.send_signal(sig)
    out, err = p.communicate(timeout=60)
    # the previous artefact is intact and readable
    a = h5layer.read_artefact(target)
    assert a.attrs["recipe_sha256"] == "old" and h5layer.content_digest(target) == before
    return p.returncode, err, target


def test_sigterm_mid_write_leaves_no_temporary(tmp_path):
    code, err, _ = _kill_mid_write(tmp_path, signal.SIGTERM)
    assert code == 128 + signal.SIGTERM, err
    assert "Traceback" not in err and "terminated by SIGTERM" in err
    assert _temporaries(tmp_path) == []


def test_sigkill_mid_write_temporary_removed_by_next_run(tmp_path):
    code, _, target = _kill_mid_write(tmp_path, signal.SIGKILL)
    assert code == -signal.SIGKILL
    left = _temporaries(tmp_path)
    assert left and all(n.startswith(".plant.h5.") and n.endswith(".tmp") for n in left)
    _old(tmp_path / "other.h5")  # the next write into the folder cleans what a dead process left
    assert _temporaries(tmp_path) == []
    assert h5layer.read_artefact(target).attrs["recipe_sha256"] == "old"


def test_stale_temporaries_of_live_processes_are_kept(tmp_path):
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        dead = subprocess.Popen([sys.executable, "-c", "pass"])
        dead.wait()
        names = {f".plant.h5.{dead.pid}.0123abcd.tmp": False, f".plant.h5.{sleeper.pid}.0123abcd.tmp": True,
                 ".plant.h5.k2j4_x9q.tmp": False, ".identify.h5.abcdefgh.tmp": True, ".hidden": True,
                 ".my.settings.json": True}
        for n in names:
            (tmp_path / n).write_bytes(b"partial")
        old = time.time() - 2 * h5layer.STALE_LEGACY_S
        os.utime(tmp_path / ".plant.h5.k2j4_x9q.tmp", (old, old))  # an old mkstemp name: stale
        os.utime(tmp_path / ".my.settings.json", (old, old))  # a user's old hidden file: not ours
        (tmp_path / f".figures.{dead.pid}.00ff00ff.tmp").mkdir()
        h5layer.clean_stale_temporaries(tmp_path)
        assert _temporaries(tmp_path) == sorted(n for n, keep in names.items() if keep)
    finally:
        sleeper.kill()
        sleeper.wait()


@pytest.mark.parametrize("umask", [0o022, 0o002, 0o077])
def test_artefacts_follow_the_umask(tmp_path, umask):
    old = os.umask(umask)
    try:
        p = _old(tmp_path / "plant.h5")
    finally:
        os.umask(old)
    assert p.stat().st_mode & 0o777 == 0o666 & ~umask


def test_fsync_file_and_folder_before_replace(tmp_path, monkeypatch):
    events = []
    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd):
        events.append(("fsync", os.path.isdir(f"/proc/self/fd/{fd}")))
        return real_fsync(fd)

    def replace(a, b):
        events.append(("replace", None))
        return real_replace(a, b)

    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setattr(os, "replace", replace)
    _old(tmp_path / "plant.h5")
    assert events == [("fsync", False), ("replace", None), ("fsync", True)]


def _figure_then_fail(ctx):
    ctx.figures.mkdir(parents=True, exist_ok=True)
    (ctx.figures / "plant_bode.png").write_bytes(b"new figure")
    raise GateError("the test gate failed")


def _figure_then_write(ctx):
    ctx.figures.mkdir(parents=True, exist_ok=True)
    (ctx.figures / "plant_bode.png").write_bytes(b"new figure")
    assert not (ctx.out_dir / "figures" / "plant_bode.png").read_bytes() == b"new figure"
    return _old(ctx.out_dir / "plant.h5")


@pytest.mark.parametrize("runner, published", [("_figure_then_fail", False), ("_figure_then_write", True)])
def test_figures_move_with_the_artefact(tmp_path, runner, published):
    rp = recipe_file(tmp_path, SMALL)
    out = tmp_path / "o"
    (out / "figures").mkdir(parents=True)
    (out / "figures" / "plant_bode.png").write_bytes(b"old figure")
    st = contracts.Stage("plant", (), ("plant",), PlantArtefact, f"test_atomic:{runner}", "test")
    if published:
        pipeline.run_stage(st, load_recipe(rp), rp, out, quiet=True)
    else:
        with pytest.raises(GateError):
            pipeline.run_stage(st, load_recipe(rp), rp, out, quiet=True)
    assert (out / "figures" / "plant_bode.png").read_bytes() == (b"new figure" if published else b"old figure")
    assert (out / "plant.h5").exists() == published
    assert _temporaries(out) == []
