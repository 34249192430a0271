"""BLAS pinned to one thread for the stages' in-process entry points outside ``cli.main``
(:func:`ambdesign.runtime.ensure_blas_pinned`; issue 19's note: the one-worker verify path ran on
multi-threaded BLAS)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_PROBE = """
import json, threadpoolctl
from ambdesign import runtime
before = [d["num_threads"] for d in threadpoolctl.threadpool_info()]
out = runtime.run_independent([(len, ([1, 2],))], workers=1)
after = [(d["filepath"].rsplit("/", 1)[-1], d["num_threads"]) for d in threadpoolctl.threadpool_info()]
again = runtime.ensure_blas_pinned() is runtime._PINNED
print(json.dumps({"out": out, "after": after, "again": again}))
"""


def _probe(env_extra: dict) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}
    env.update(PYTHONPATH=str(ROOT), **env_extra)
    p = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, check=True)
    return json.loads(p.stdout.strip().splitlines()[-1])


def test_the_serial_path_pins_every_blas_loaded():
    """Without OMP_NUM_THREADS, the serial path of run_independent leaves every BLAS library that
    numpy, scipy and slycot loaded on one thread (the machine has two cores, so unpinned they run
    two), and a second call is a no-op returning the same limiter."""
    got = _probe({})
    assert got["out"] == [2] and got["again"]
    assert got["after"] and all(n == 1 for _, n in got["after"]), got["after"]


def test_amb_blas_threads_overrides_the_count():
    got = _probe({"AMB_BLAS_THREADS": "2"})
    assert all(n == 2 for _, n in got["after"]), got["after"]
