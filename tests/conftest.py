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
    # the small chain tests the plumbing on the bench's former identification, not the rules: recipes/ambs.yaml held
    # identify.detrend: none until s36 (with 'linear' the bench chain then failed AFC-decay and DOBC checks) and
    # ARX(20, 20, 2) reduced to 18 (the recipe defaults until s37, now 'auto'); this small chain was not re-tuned
    "identify": {"na": 20, "nb": 20, "order": 18, "detrend": "none"},
    # the DOBC's weights as they were by default until s37 (invert.dobc.weights fixed; 'auto' is the default now and
    # searches 54 syntheses, tested in tests/test_dobc_weights*.py and CI's full recipes)
    "invert": {"dobc": {"weights": "fixed"}},
    "stabilise": {"lqgi": {"bandwidth_min_hz": 16.0, "search": FAST_SEARCH},
                  "liftoff": {"bandwidth_min_hz": 5.0, "search": dict(FAST_SEARCH, seed=1)}},
    # the small chain tests the plumbing: its lift (0.2 s, the bench's 0.3 s) overshoots 12 %, outside the bench's
    # 10 % gate (tests/test_verify_gates.py tests the gate on constructed cases)
    "verify": {"scenarios": [{"kind": "levitate", "lift_s": 0.2, "hold_s": 0.4, "overshoot_fraction": 0.2},
                             {"kind": "liftoff_lqgi", "lift_s": 0.2, "settle_s": 0.2, "hold_s": 0.6},
                             {"kind": "step_force", "duration_s": 0.6}]},
}


def pytest_collection_modifyitems(config, items):
    """Order the modules by what of the small chain they need: none first, then some stages
    (``stage_chain``), then all of it (``small_chain``); the order is otherwise kept.

    Under ``make test`` (xdist, two workers) the first worker builds the whole chain (one minute
    of CPU, :func:`_small_chain_first`) while the other runs the modules that need none of it,
    then those that wait only for the stage being built, instead of both workers waiting on the
    chain's lock.  A module stays in one piece (its module-scoped fixtures are built once)."""
    _group_modules_with_module_fixtures(items)
    need = {}
    for it in items:
        names = getattr(it, "fixturenames", ())
        k = 2 if "small_chain" in names else 1 if "stage_chain" in names else 0
        mod = getattr(getattr(it, "module", None), "__name__", "")
        need[mod] = max(need.get(mod, 0), k)
    cost = _module_costs()
    items.sort(key=lambda it: (need[_module_of(it)], -cost.get(it.nodeid.split("::")[0], 0.0)))


def _module_of(item) -> str:
    return getattr(getattr(item, "module", None), "__name__", "")


def _module_costs() -> dict:
    """CPU seconds per test module (``tests/test_x.py``: setup, call and teardown of its tests, the
    small chain's build left out) of a measured ``make test``, from tests/costs.json (written by
    ``--cost-report``).  Within each of the three need levels the dearest modules go first, so that
    the last tests on each xdist worker are short ones and neither worker idles at the end while
    the other finishes a 10-second test.  A module not in the file costs 0 (last in its level, in
    collection order).  The file is read, never written, at collection: every xdist worker sorts
    the same items the same way (xdist requires the same collection on each)."""
    import json

    f = ROOT / "tests" / "costs.json"
    if not f.is_file():
        return {}
    return {k: float(v["cpu_s"]) for k, v in json.loads(f.read_text())["modules"].items()}


def _group_modules_with_module_fixtures(items):
    """Under ``--dist loadgroup`` (pyproject.toml) a test without an ``xdist_group`` is sent to
    whichever worker asks, one at a time, so a module's tests land on both workers and its
    module-scoped fixtures are built twice (the zoo, the compiled deploy code, the notch bank: 2-4
    CPU-s each on the second worker).  Each test that uses a module-scoped fixture joins its
    module's group, so one worker runs them and builds the fixture once."""
    for it in items:
        info = getattr(it, "_fixtureinfo", None)
        if info is None or it.get_closest_marker("xdist_group"):
            continue
        if any(defs and defs[-1].scope == "module" for defs in info.name2fixturedefs.values()):
            it.add_marker(pytest.mark.xdist_group(getattr(getattr(it, "module", None), "__name__", "")))


def pytest_addoption(parser):
    parser.addoption("--cost-report", metavar="PATH", default=None,
                     help="write the CPU seconds (this process and its children: forked workers, subprocesses) and "
                          "the wall seconds of each test module, setup + call + teardown, to PATH as JSON, the small "
                          "chain's build apart; tests/costs.json, which orders the modules, is such a report")


_CHAIN_CPU = [0.0]  # CPU seconds this process spent building the small chain's stages (_built_once)
_CHAIN_STAGES: dict = {}  # the same, by stage (``small_plant``, ...), numba's compilation included
_NUMBA = {"cpu": 0.0, "depth": 0, "t0": 0.0}  # CPU seconds of numba compilations (cache misses), under --cost-report


def pytest_configure(config):
    """Under --cost-report, count the CPU seconds numba spends compiling (its ``numba:compile``
    event, which fires on a cache miss only: a function loaded from its ``cache=True`` file costs
    nothing here), so that a cold run's compilation shows apart in the report.  On an xdist worker,
    one thread per worker (:func:`_one_thread_per_xdist_worker`)."""
    if config.getoption("--cost-report"):
        _count_numba_compilation()
    _one_thread_per_xdist_worker()


def _one_thread_per_xdist_worker():
    """``AMB_THREADS=1`` on an xdist worker unless the caller set it: ``make test`` runs two
    workers on two cores, so the stages' second thread (:func:`ambdesign.afc.analysis.threads`:
    the AFC design's tasks, the initial-controller fit's per-point factors) only contends with the
    other worker for a core.  The threaded results are the one-thread results bit for bit (tested
    with the thread count set by the test: tests/test_afc_analysis.py, test_afc_design_tasks.py,
    test_stabilise_initial.py, which monkeypatch ``AMB_THREADS`` and so still run on two)."""
    if os.environ.get("PYTEST_XDIST_WORKER"):
        os.environ.setdefault("AMB_THREADS", "1")


def _count_numba_compilation():
    import time

    from numba.core import event

    class Compilation(event.Listener):
        def on_start(self, ev):  # nested compilations (a callee compiled for its caller) count once
            if _NUMBA["depth"] == 0:
                _NUMBA["t0"] = time.process_time()
            _NUMBA["depth"] += 1

        def on_end(self, ev):
            _NUMBA["depth"] -= 1
            if _NUMBA["depth"] == 0:
                _NUMBA["cpu"] += time.process_time() - _NUMBA["t0"]

    event.register("numba:compile", Compilation())


def _cpu_now() -> float:
    """CPU seconds (user + system) of this process and of its children waited for."""
    import resource

    s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime


def _cpu_phase(item, when):
    """One phase of a test under --cost-report: its CPU seconds, the small chain's build taken out
    (counted apart), become user properties of its report, which xdist carries to the controller."""
    if not item.config.getoption("--cost-report"):
        yield
        return
    c0, b0, n0, s0 = _cpu_now(), _CHAIN_CPU[0], _NUMBA["cpu"], dict(_CHAIN_STAGES)
    yield
    chain = _CHAIN_CPU[0] - b0
    item.user_properties.append((f"cpu_{when}", _cpu_now() - c0 - chain))
    item.user_properties.append((f"numba_cpu_{when}", _NUMBA["cpu"] - n0))
    if chain:
        item.user_properties.append((f"chain_cpu_{when}", chain))
        item.user_properties.append((f"chain_stages_{when}", {k: v for k, v in _CHAIN_STAGES.items() if k not in s0}))


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_setup(item):
    yield from _cpu_phase(item, "setup")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_call(item):
    yield from _cpu_phase(item, "call")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_teardown(item):
    yield from _cpu_phase(item, "teardown")


_COSTS: dict = {"modules": {}, "small_chain_cpu_s": 0.0, "small_chain_stages_cpu_s": {}, "numba_cpu_s": 0.0,
                "workers": {}}


def pytest_runtest_logreport(report):
    """--cost-report's sums, where the reports arrive (the controller under xdist); by xdist
    worker too (its tests' CPU seconds and the small chain's, and when its last report came, in
    seconds from the first report of the run): how the two workers' shares balance."""
    import time

    m = _COSTS["modules"].setdefault(report.nodeid.split("::")[0], {"cpu_s": 0.0, "wall_s": 0.0, "tests": 0})
    m["wall_s"] += report.duration
    gw = _COSTS["workers"].setdefault(getattr(getattr(getattr(report, "node", None), "gateway", None), "id", "main"),
                                      {"cpu_s": 0.0, "chain_cpu_s": 0.0, "tests": 0, "last_report_s": 0.0})
    t0 = _COSTS.setdefault("t0", time.monotonic())
    gw["last_report_s"] = time.monotonic() - t0
    if report.when == "teardown":
        props = dict(report.user_properties)
        phases = lambda k: sum(props.get(f"{k}_{w}", 0.0) for w in ("setup", "call", "teardown"))  # noqa: E731
        m["cpu_s"] += phases("cpu")
        m["tests"] += 1
        gw["cpu_s"] += phases("cpu")
        gw["tests"] += 1
        gw["chain_cpu_s"] += phases("chain_cpu")
        _COSTS["small_chain_cpu_s"] += phases("chain_cpu")
        # numba's compilations, the small chain's included (where a cold run pays them)
        _COSTS["numba_cpu_s"] += phases("numba_cpu")
        for w in ("setup", "call", "teardown"):
            _COSTS["small_chain_stages_cpu_s"].update(props.get(f"chain_stages_{w}", {}))


def pytest_sessionfinish(session):
    import json

    path = session.config.getoption("--cost-report")
    if not path or os.environ.get("PYTEST_XDIST_WORKER"):
        return
    mods = {k: {"cpu_s": round(v["cpu_s"], 2), "wall_s": round(v["wall_s"], 2), "tests": v["tests"]}
            for k, v in sorted(_COSTS["modules"].items(), key=lambda kv: -kv[1]["cpu_s"])}
    stages = {k: round(v, 2) for k, v in _COSTS["small_chain_stages_cpu_s"].items()}
    Path(path).write_text(json.dumps({"small_chain_cpu_s": round(_COSTS["small_chain_cpu_s"], 2),
                                      "small_chain_stages_cpu_s": stages,
                                      "numba_compile_cpu_s": round(_COSTS["numba_cpu_s"], 2),
                                      "tests_cpu_s": round(sum(v["cpu_s"] for v in mods.values()), 2),
                                      "workers": {k: {a: round(x, 2) for a, x in v.items()}
                                                  for k, v in sorted(_COSTS["workers"].items())},
                                      "modules": mods}, indent=1) + "\n")


@pytest.fixture(scope="session", autouse=True)
def _small_chain_first(request):
    """On xdist's first worker, build the whole small chain before its first test, when any
    selected test needs it (the other worker meanwhile runs the modules that do not)."""
    if os.environ.get("PYTEST_XDIST_WORKER") == "gw0" and any(
            "small_chain" in getattr(it, "fixturenames", ()) for it in request.session.items):
        request.getfixturevalue("small_chain")


@pytest.fixture(scope="session", autouse=True)
def _shared_q0_cache(tmp_path_factory):
    """tests/q0_cache.py's folder: one per test run, shared by the xdist workers (the folder the
    workers' own temporary folders are in, as the small chain's), so that each q0 synthesis of the
    DOBC modules' test plant is made once per run whichever worker needs it first."""
    import q0_cache

    q0_cache.FOLDER = _run_folder(tmp_path_factory) / "q0_cache"
    q0_cache.FOLDER.mkdir(exist_ok=True)
    yield
    q0_cache.FOLDER = None


def write_recipe(path: Path, data: dict) -> Path:
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.fixture
def kept(monkeypatch):
    """Figures stay open after saving, so a test can read their texts and lines: a callable
    returning the open figures."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.close("all")
    monkeypatch.setattr(plt, "close", lambda *a, **k: None)
    yield lambda: [plt.figure(n) for n in plt.get_fignums()]
    monkeypatch.undo()
    plt.close("all")


@pytest.fixture
def small_recipe(tmp_path) -> Path:
    return write_recipe(tmp_path / "small.yaml", SMALL)


@pytest.fixture(scope="session")
def spindle():
    from ambdesign.bench.spindle import build_spindle
    from ambdesign.recipe import BenchPlant

    return build_spindle(BenchPlant())


def _build_stage(tmp_path_factory, name: str) -> Path:
    """The small recipe's chain up to and including stage ``name``, built once per test run:
    the folder of the stage before it, copied, plus this stage (run on a recipe view that records
    every field the stage reads, kept in ``reads_<stage>.json`` for tests/test_contracts.py).
    A test that needs only the identified model so never waits for (or fails with) verify."""
    import json
    import shutil

    from ambdesign import contracts, pipeline
    from ambdesign.recipe import load_recipe

    names = [s.name for s in contracts.STAGES]
    k = names.index(name)
    prev = _build_stage(tmp_path_factory, names[k - 1]) if k else None

    def build(d):
        if prev is not None:
            shutil.copytree(prev, d, dirs_exist_ok=True)
        rp = write_recipe(d / "small.yaml", SMALL)
        r = load_recipe(rp)
        st = contracts.BY_NAME[name]
        ctx = pipeline.context(st, r, rp, d / "out", False, quiet=True)
        pipeline.check_inputs(st, r, d / "out")
        (d / "out").mkdir(exist_ok=True)
        view = contracts.RecordingRecipe(r)
        ctx.recipe = view
        st.run(ctx)
        (d / f"reads_{name}.json").write_text(json.dumps(sorted(view.reads)))

    return _built_once(tmp_path_factory, f"small_{name}", build)


@pytest.fixture(scope="session")
def stage_chain(tmp_path_factory):
    """``stage_chain("stabilise")`` -> (recipe path, artefact folder) of the small recipe up to
    that stage.  Copy the folder before changing it."""

    def get(name: str):
        d = _build_stage(tmp_path_factory, name)
        return d / "small.yaml", d / "out"

    return get


@pytest.fixture(scope="session")
def small_chain(stage_chain):
    """All artefacts of the small recipe (plant ... verify).  Returns (recipe path, artefact
    folder); copy the folder before changing it."""
    return stage_chain("verify")


@pytest.fixture(scope="session")
def plant_artefact(stage_chain) -> Path:
    """plant.h5 of the small recipe."""
    return stage_chain("plant")[1] / "plant.h5"


def _built_once(tmp_path_factory, name: str, build) -> Path:
    """Build into a folder shared by all xdist workers, under a file lock, once per test run."""
    import fcntl

    root = _run_folder(tmp_path_factory)
    d = root / name
    with open(root / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (d / "done").exists():
            c0 = _cpu_now()
            d.mkdir(exist_ok=True)
            build(d)
            (d / "done").write_text("ok")
            _CHAIN_STAGES[name] = _cpu_now() - c0  # the stages before it were built before this lock
            _CHAIN_CPU[0] += _CHAIN_STAGES[name]
    return d


def _run_folder(tmp_path_factory) -> Path:
    """This test run's temporary folder, the same for all xdist workers (under xdist each worker
    has its own base temporary folder below it)."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
