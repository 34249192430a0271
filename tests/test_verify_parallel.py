"""verify's scenarios as Dask process tasks (issue 19): the same verify.h5 and verify.json for any
number of workers, the log in recipe order, the dearest scenario dispatched first, a design that
cannot load still a failed scenario, an internal error in a worker still exit 3 with the worker's
traceback, and no worker left behind when the command is ended by SIGTERM."""

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time

import h5py
import numpy as np
import pytest

from ambdesign import artefact, contracts, pipeline, runtime
from ambdesign import recipe as rc
from ambdesign.recipe import load_recipe
from ambdesign.verify import runner as V
from ambdesign.stages.context import StageContext
from ambdesign.verify import registry
from ambdesign.verify.registry import ScenarioContext
from ambdesign.verify.result import Gate, ScenarioResult
from conftest import ROOT, SMALL, write_recipe

# the small chain's three scenarios and four short ones that load the other designs (detect bank, AFC design,
# DOBC) in the workers: 9 s of verify on one worker
SCENARIOS = SMALL["verify"]["scenarios"] + [
    {"kind": "healthy", "name": "healthy_short", "duration_s": 0.5},
    {"kind": "fault", "name": "fault_short", "plant": "truth", "onset_s": 0.2, "duration_s": 0.6},
    {"kind": "spin", "name": "spin_short", "profile": "constant", "speed_hz": 200.0, "hold_s": 0.3, "runs": ["iafc"],
     "hold_reduction_min_db": None, "ramp_reduction_min_db": None, "decay_check": False},
    {"kind": "dobc", "name": "dobc_short", "duration_s": 1.2, "onset_s": 0.2, "score_window_s": 0.5,
     "disturbances": [{"channel": 1, "freq_hz": 20.0, "amplitude_v": 0.2}]},
]


# five of the kinds above, which between them read every design and plant.h5, in a fraction of the time (0.2 s
# to 0.5 s runs): the fast version of the equivalence in `make test`; the seven above run in `make test-slow`
TINY = [
    {"kind": "step_force", "duration_s": 0.2, "step_at_s": 0.1},
    {"kind": "levitate", "name": "levitate_tiny", "lift_s": 0.1, "hold_s": 0.1, "overshoot_fraction": 0.2},
    {"kind": "fault", "name": "fault_tiny", "plant": "truth", "onset_s": 0.1, "score_after_s": 0.1, "duration_s": 0.3},
    {"kind": "spin", "name": "spin_tiny", "profile": "constant", "speed_hz": 200.0, "hold_s": 0.1, "runs": ["iafc"],
     "hold_reduction_min_db": None, "ramp_reduction_min_db": None, "decay_check": False},
    {"kind": "dobc", "name": "dobc_tiny", "duration_s": 0.5, "onset_s": 0.1, "score_window_s": 0.2,
     "disturbances": [{"channel": 1, "freq_hz": 20.0, "amplitude_v": 0.2}]},
]


def _verify(src, d, workers, monkeypatch, scenarios=SCENARIOS):
    """verify of the small chain's artefacts (copied from ``src`` into ``d``) with ``workers``
    worker processes and the recipe's ``scenarios``; (verify.h5 path, verify.json, the log lines
    without their times)."""
    shutil.copytree(src, d)
    rp = write_recipe(d / "r.yaml", dict(SMALL, verify={"scenarios": scenarios}))
    monkeypatch.setenv("AMB_WORKERS", str(workers))
    monkeypatch.setattr(V, "can_fork", lambda: True)  # under pytest-xdist the worker has execnet's threads
    lines = []
    monkeypatch.setattr(StageContext, "log", lambda self, msg: lines.append(msg))
    pipeline.run_stage(contracts.BY_NAME["verify"], load_recipe(rp), rp, d, force=True)
    return d / "verify.h5", json.loads((d / "verify.json").read_text()), lines


def _datasets(path):
    out = {}
    with h5py.File(path) as f:
        f.visititems(lambda k, v: out.__setitem__(k, v[()]) if isinstance(v, h5py.Dataset) else None)
        attrs = {k: f.attrs[k] for k in f.attrs if k not in ("created_utc", "files_read", "input_paths")}
    return out, attrs


def _same_on_one_and_two_workers(src, tmp_path, monkeypatch, scenarios, n_datasets):
    h1, j1, log1 = _verify(src, tmp_path / "one", 1, monkeypatch, scenarios)
    h2, j2, log2 = _verify(src, tmp_path / "two", 2, monkeypatch, scenarios)
    assert any(f"{len(scenarios)} scenarios on 2 worker processes, longest first" in s for s in log2)
    assert not any("worker processes" in s for s in log1)
    d1, a1 = _datasets(h1)
    d2, a2 = _datasets(h2)
    assert sorted(d1) == sorted(d2) and len(d1) > n_datasets
    for k in d1:  # every metric, gate and series, bit for bit
        assert np.array_equal(np.asarray(d1[k]), np.asarray(d2[k]), equal_nan=np.asarray(d1[k]).dtype.kind in "fc"), k
    assert all(np.array_equal(a1[k], a2[k]) for k in a1) and a1.keys() == a2.keys()  # content digest included
    j1.pop("recipe"), j2.pop("recipe")
    assert j1 == j2
    # the gate lines in recipe order, as the serial run logs them
    body2 = [s for s in log2 if "worker processes" not in s and "CPU in the workers" not in s]
    assert body2 == log1
    assert [s.split()[1] for s in log1 if s.startswith("scenario ")] == [sc.get("name", sc["kind"]) for sc in scenarios]
    # every design was read in a worker, and the files' digests still reach verify.h5 as read
    with h5py.File(h1) as f1, h5py.File(h2) as f2:
        r1, r2 = json.loads(f1.attrs["files_read"]), json.loads(f2.attrs["files_read"])
    assert sorted(os.path.basename(p) for p in r2) == sorted(os.path.basename(p) for p in r1)
    assert sorted(r1.values()) == sorted(r2.values()) and len(r2) == 6
    assert sorted(p.name for p in (tmp_path / "one" / "figures").iterdir()) == \
        sorted(p.name for p in (tmp_path / "two" / "figures").iterdir())


@pytest.mark.slow
def test_the_same_results_on_one_and_two_workers(stage_chain, tmp_path, monkeypatch):
    """The small chain's three scenarios and four that load the other designs, on one worker and
    on two: the same verify.h5 bit for bit, the same verify.json, the log in recipe order
    (``make test`` runs :func:`test_tiny_scenarios_same_on_one_and_two_workers`)."""
    _same_on_one_and_two_workers(stage_chain("afc")[1], tmp_path, monkeypatch, SCENARIOS, 50)


def test_tiny_scenarios_same_on_one_and_two_workers(stage_chain, tmp_path, monkeypatch):
    """The same property on five short scenarios that between them read every design (the
    detect bank, the AFC design, the DOBC, plant.h5's initial controller) in the workers."""
    _same_on_one_and_two_workers(stage_chain("afc")[1], tmp_path, monkeypatch, TINY, 20)


# ----------------------------------------------------------- the runner on stand-in scenarios --
def _stand_in(tmp_path, monkeypatch, durations, run):
    """run_scenarios on step_force scenarios of the given durations, registry.run_scenario
    replaced by ``run`` (forked workers inherit the patch)."""
    monkeypatch.setattr(V, "can_fork", lambda: True)
    monkeypatch.setattr(registry, "run_scenario", run)
    lines = []
    ctx = StageContext(recipe=None, recipe_path=tmp_path / "r.yaml", out_dir=tmp_path, recipe_hash="", quiet=True)
    monkeypatch.setattr(StageContext, "log", lambda self, msg: lines.append(msg))
    scs = [rc.StepForceScenario(name=f"s{i}", duration_s=d, step_at_s=0.1) for i, d in enumerate(durations)]
    c = ScenarioContext(dt=1e-4, substeps=1, noise_std_um=0.0, command_limit_v=10.0, clearance_um=200.0,
                        spindle=None, alarm_level=0.5)
    return ctx, scs, c, lines


def _timed(sc, c, fig_dir):
    t = time.monotonic()
    c.design("shared")  # loaded once in each worker that needs it
    c.design(f"own {sc.name}")
    time.sleep(0.2)  # long enough that both workers take tasks
    artefact.note_read(f"/nonexistent/{sc.name}.h5", f"digest-{sc.name}")
    return ScenarioResult(sc.name, {"g": Gate(1.0, 0.5, ">=")}, {"start": t, "pid": float(os.getpid())})


def test_dearest_first_results_and_log_in_recipe_order(tmp_path, monkeypatch):
    durations = [0.5, 3.0, 0.2, 2.0, 1.0, 0.3]
    ctx, scs, c, lines = _stand_in(tmp_path, monkeypatch, durations, _timed)
    loads = tmp_path / "loads"

    def loader(name):
        def load():
            with open(loads, "a") as f:
                f.write(f"{name}|{os.getpid()}\n")
            return name
        return load

    c.loaders = {"shared": loader("shared")} | {f"own {sc.name}": loader(f"own {sc.name}") for sc in scs}
    with artefact.read_session():
        res = V.run_scenarios(ctx, scs, c, workers=2)
        read = artefact.files_read()
    assert [r.name for r in res] == [sc.name for sc in scs]
    start = {r.name: r.metrics["start"] for r in res}
    by_cost = [sc.name for sc in sorted(scs, key=lambda sc: -registry.cost(sc, c.dt))]
    assert by_cost == ["s1", "s3", "s4", "s0", "s5", "s2"]
    # the two dearest first, one per worker, then each worker in falling cost as it frees up: checked on
    # the order each worker ran its tasks in, not on start-time windows, which a loaded machine stretches
    pids = {r.metrics["pid"] for r in res}
    assert len(pids) == 2 and float(os.getpid()) not in pids
    ran = {p: sorted((r for r in res if r.metrics["pid"] == p), key=lambda r: start[r.name]) for p in pids}
    assert {rs[0].name for rs in ran.values()} == {"s1", "s3"}
    assert all([r.name for r in rs] == [a for a in by_cost if a in {r.name for r in rs}] for rs in ran.values())
    assert [s for s in lines if s.startswith("scenario ")] == [f"scenario {sc.name} (step_force)" for sc in scs]
    assert "longest first: s1, s3, s4, s0, s5, s2" in lines[0]
    assert {k.split("/")[-1]: v for k, v in read.items()} == {f"{sc.name}.h5": f"digest-{sc.name}" for sc in scs}
    # each design loaded only where a scenario asked for it: once per worker, never in this process
    done = [line.split("|") for line in loads.read_text().splitlines()]
    pid_of = {r.name: str(int(r.metrics["pid"])) for r in res}
    assert sorted(done) == sorted([["shared", p] for p in set(pid_of.values())]
                                  + [[f"own {n}", p] for n, p in pid_of.items()])


def test_cost_is_samples_times_runs():
    dt = 1e-4
    assert registry.cost(rc.StepForceScenario(duration_s=1.5), dt) == pytest.approx(1.5e4)
    assert registry.cost(rc.LevitateScenario(lift_s=0.3, hold_s=2.0), dt) == pytest.approx(2.3e4)
    spin = rc.SpinScenario(profile="ramp", speed_hz=500.0, ramp_s=5.0, hold_s=6.0, runs=["iafc", "iafc_double"])
    # (2 ramps + hold) x (LQGi alone + 2 AFC runs + the decay run) x the weight of a sample at speed
    assert registry.cost(spin, dt) == pytest.approx(16.0 / dt * 4 * registry.SPIN_WEIGHT)


def test_a_design_that_does_not_load_in_a_worker_is_a_failed_scenario(tmp_path, monkeypatch):
    ctx, scs, c, _ = _stand_in(tmp_path, monkeypatch, [0.5, 0.6, 0.7], registry.run_scenario)

    def no_lqgi():
        raise KeyError("systems/lqgi")

    c.loaders = {"lqgi": no_lqgi}
    res = V.run_scenarios(ctx, scs, c, workers=2)
    assert [r.name for r in res] == ["s0", "s1", "s2"]
    for r in res:
        assert list(r.gates) == ["available"] and not r.passed and "systems/lqgi" in r.gates["available"].reason


class Boom(RuntimeError):
    pass


def _boom(sc, c, fig_dir):
    if sc.name == "s1":
        raise Boom("a bug inside the scenario")
    return ScenarioResult(sc.name, {}, {})


def test_an_internal_error_in_a_worker_is_exit_3_with_its_traceback(tmp_path, monkeypatch):
    ctx, scs, c, _ = _stand_in(tmp_path, monkeypatch, [0.5, 0.6, 0.7], _boom)
    with pytest.raises(Boom, match="a bug inside the scenario") as e:
        V.run_scenarios(ctx, scs, c, workers=2)
    assert "raised in a verify worker process" in e.value.__notes__[0] and "in _boom" in e.value.__notes__[0]
    monkeypatch.setenv("AMB_LOG_DIR", str(tmp_path / "logs"))
    with pytest.raises(SystemExit) as ex:
        with runtime.safety_net():
            V.run_scenarios(ctx, scs, c, workers=2)
    assert ex.value.code == 3
    (log,) = (tmp_path / "logs").iterdir()
    text = log.read_text()
    assert "Boom: a bug inside the scenario" in text and "in _boom" in text and "raise Boom" in text


def test_no_worker_outlives_a_command_ended_by_sigterm(tmp_path):
    """The command's SIGTERM handler ends it with os._exit (no pool shut down); its forked
    workers get SIGTERM from the kernel when it ends (runtime.worker_init)."""
    pids = tmp_path / "pids"
    script = textwrap.dedent(f"""
        import os, time, dask
        from ambdesign import artefact, runtime  # (the command has imported artefact when a signal comes)
        runtime.handle_termination()

        def task(i):
            with open({str(pids)!r}, "a") as f:
                f.write(f"{{os.getpid()}}\\n")
            time.sleep(60)

        with dask.config.set({{"multiprocessing.context": "fork"}}):
            dask.compute(*[dask.delayed(task, pure=False)(i) for i in range(2)], scheduler="processes",
                         num_workers=2, chunksize=1, initializer=runtime.worker_init)
    """)
    p = subprocess.Popen([sys.executable, "-c", script], env=dict(os.environ, PYTHONPATH=str(ROOT)),
                         stderr=subprocess.PIPE, text=True)
    # the script's start (interpreter, dask, ambdesign imports) is not what is tested: at load average 30 on two
    # cores it took more than the 30 s this waited before (FileNotFoundError on pids, s37), so up to 180 s
    t0 = time.monotonic()
    while (not pids.exists() or len(pids.read_text().split()) < 2) and time.monotonic() - t0 < 180:
        time.sleep(0.1)
    if not pids.exists():
        p.kill()
        raise AssertionError(f"the script's workers did not start in 180 s (script exit {p.wait()})")
    workers = [int(x) for x in pids.read_text().split()]
    assert len(workers) == 2 and p.pid not in workers
    p.send_signal(signal.SIGTERM)
    assert p.wait(30) == 128 + signal.SIGTERM
    assert "terminated by SIGTERM" in p.stderr.read()

    def alive(pid):
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        with open(f"/proc/{pid}/stat") as f:  # a zombie (reaped by init shortly) is gone too
            return f.read().split(") ")[1][0] != "Z"

    t0 = time.monotonic()
    while any(alive(w) for w in workers) and time.monotonic() - t0 < 10:
        time.sleep(0.1)
    assert not any(alive(w) for w in workers)
