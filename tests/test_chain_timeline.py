"""benchmarks/chain_timeline.py's accounting (issue 19): on a constructed timeline whose answer is
known, each section's CPU of the main process and of its descendants, the idle core-seconds, the
serial seconds and the lone seconds (at most one runnable process); and the /proc reader on this
process."""

import os
import sys
from pathlib import Path


sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import chain_timeline as tl  # noqa: E402


def _timeline():
    """0-1 s the main process alone (1 core), 1-3 s two workers (2 cores, main waiting), 3-4 s one
    worker alone, sampled every 0.5 s: (time, main CPU, descendants' CPU, runnable)."""
    out, m, c = [], 0.0, 0.0
    for i in range(9):
        t = 0.5 * i
        if i:
            prev = t - 0.5
            m += 0.5 if prev < 1 else 0.0
            c += 1.0 if 1 <= prev < 3 else 0.5 if prev >= 3 else 0.0
        run = 1 if t <= 1 else 2 if t <= 3 else 1
        out.append((t, m, c, run))
    return out


def test_sections_split_cpu_idle_serial_and_lone():
    s = tl.summarise(_timeline(), [("start", 0.0), ("a", 1.0), ("b", 3.0), ("c", 4.0)])
    assert s["a"] == {"wall_s": 1.0, "main_cpu_s": 1.0, "workers_cpu_s": 0.0, "idle_core_s": 1.0, "serial_s": 1.0,
                      "lone_s": 1.0, "lone_share": 1.0}
    assert s["b"] == {"wall_s": 2.0, "main_cpu_s": 0.0, "workers_cpu_s": 4.0, "idle_core_s": 0.0, "serial_s": 0.0,
                      "lone_s": 0.0, "lone_share": 0.0}
    # one worker alone: a core idles (lone), but the main process is not the one running (not serial)
    assert s["c"]["lone_s"] == 1.0 and s["c"]["serial_s"] == 0.0 and s["c"]["idle_core_s"] == 1.0
    assert s["total"]["lone_s"] == 2.0 and s["total"]["lone_share"] == 0.5 and s["total"]["wall_s"] == 4.0


def test_sample_reads_this_process():
    """The /proc reader: this process's own CPU grows with work it does, and it is runnable while
    it samples itself."""
    t0, m0, _, r0 = tl.sample(os.getpid())
    x = 0
    for i in range(2_000_000):
        x += i
    t1, m1, _, r1 = tl.sample(os.getpid())
    assert t1 > t0 and m1 >= m0 and r0 >= 1 and r1 >= 1
    assert tl.sample(2 ** 22 + 12345) is None  # above Linux's PID_MAX_LIMIT (2^22): no such process can exist


def test_sample_counts_runnable_threads():
    """A process whose main thread waits while two threads compute in numpy's LAPACK (the GIL
    released), as afc's threaded tasks do: two runnable threads (counted by the process's own
    state, its main thread's, it read as none, and a threaded stage looked as if a core idled).
    The process is a child, so that this sampler does not wait for its GIL."""
    import subprocess
    import time

    code = ("import threading, numpy as np\n"
            "a = np.random.default_rng(0).standard_normal((400, 400))\n"
            "def busy():\n"
            "    for _ in range(40): np.linalg.eigvals(a)\n"
            "ts = [threading.Thread(target=busy) for _ in range(2)]\n"
            "[t.start() for t in ts]; [t.join() for t in ts]\n")
    child = subprocess.Popen([sys.executable, "-c", code], env={**os.environ, "OMP_NUM_THREADS": "1",
                                                                  "OPENBLAS_NUM_THREADS": "1"})
    try:
        counts = []
        while child.poll() is None and max(counts, default=0) < 2:
            s = tl.sample(child.pid)
            counts.append(0 if s is None else s[3])
            time.sleep(0.02)
    finally:
        child.kill()
        child.wait()
    assert max(counts) >= 2
