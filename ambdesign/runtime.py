"""Process-wide settings of the ``amb`` command: BLAS threads, the internal-error net, SIGTERM, and
the worker processes of the stages' Dask tasks (:func:`default_workers`, :func:`can_fork`,
:func:`worker_init`: stabilise's goal searches and verify's scenarios)."""

from __future__ import annotations

import contextlib
import datetime
import functools
import multiprocessing
import os
import signal
import sys
import tempfile
import threading
import traceback
from pathlib import Path

_PINNED = None


def pin_blas_threads(n: int = 1):
    """Limit BLAS/OpenMP to ``n`` threads (threadpoolctl) for the rest of the process.

    The linear algebra here is small (matrices of 4 to 200 states): a second BLAS thread only
    adds contention (measured: the d = 10 H-infinity inverse takes 0.34 s with one thread and
    9.9 s with two while another process runs).  ``AMB_BLAS_THREADS`` overrides ``n``."""
    global _PINNED
    from threadpoolctl import threadpool_limits

    n = int(os.environ.get("AMB_BLAS_THREADS", n))
    _PINNED = threadpool_limits(limits=n)
    return _PINNED


def ensure_blas_pinned(n: int = 1):
    """:func:`pin_blas_threads` once per process, for the stages' in-process entry points called
    outside ``cli.main`` (:func:`ambdesign.pipeline.run_stage`, :func:`run_independent` and
    verify's scenarios one after the other in this process: tests, benchmarks, notebooks); a
    no-op where the process is pinned already (``cli.main``, a forked worker inherits its limits).

    threadpoolctl limits only the libraries loaded when it is called, and scipy's linear algebra
    may bring its own OpenBLAS (scipy-openblas) beside numpy's, so both are imported first: the
    note of issue 19 found ``tests/test_verify_parallel.py``'s one-worker run in the last bits
    off the two-worker one (``fault_short.gtdf_nrmse_ch1``) without ``OMP_NUM_THREADS=1``, the
    in-process path on multi-threaded BLAS, the workers on one thread each."""
    if _PINNED is not None:
        return _PINNED
    import numpy  # noqa: F401 - loads numpy's BLAS
    import scipy.linalg  # noqa: F401 - loads scipy's, where it has its own

    try:
        import slycot  # noqa: F401 - and slycot's (SLICOT is linked to a third OpenBLAS in this environment)
    except ImportError:
        pass
    return pin_blas_threads(n)


def log_dir() -> Path:
    d = Path(os.environ.get("AMB_LOG_DIR", Path(tempfile.gettempdir()) / "ambdesign-logs"))
    d.mkdir(parents=True, exist_ok=True)
    return d


@contextlib.contextmanager
def safety_net():
    """Run the command; an exception that is not a clean exit becomes one paragraph on stderr
    naming a log file with the traceback, and exit code 3 (an internal error: a bug to report,
    not a user error)."""
    try:
        yield
    except (SystemExit, KeyboardInterrupt):
        raise
    except BaseException as exc:  # noqa: BLE001 - this is the net
        stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
        path = log_dir() / f"amb-{stamp}-{os.getpid()}.log"
        with open(path, "w") as f:
            f.write(f"amb {' '.join(sys.argv[1:])}\n\n")
            traceback.print_exception(exc, file=f)
        print(f"amb: internal error: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''} "
              f"(this is a bug in ambdesign, not in your input; the traceback is in {path})", file=sys.stderr)
        raise SystemExit(3) from None


def handle_termination(signals=(signal.SIGTERM, signal.SIGHUP)):
    """SIGTERM (what ``timeout`` and job schedulers send) and SIGHUP end the command at once:
    this process's temporaries (half-written artefacts, staged figures) are removed, the
    artefacts already in place stay as they were (a rename is the only way one changes), and the
    exit code is 128 + the signal."""

    def handler(signum, frame):
        from .artefact import remove_live_temporaries

        remove_live_temporaries()
        try:
            print(f"amb: terminated by {signal.Signals(signum).name}; no partial file left, earlier artefacts "
                  "unchanged", file=sys.stderr, flush=True)
            sys.stdout.flush()
        finally:
            # not an exception: one raised inside a finaliser or weakref callback would be ignored
            # and the write would go on without its temporary
            os._exit(128 + signum)

    for s in signals:
        try:
            signal.signal(s, handler)
        except (ValueError, OSError):  # not the main thread
            pass


def default_workers() -> int:
    """Worker processes for a stage's independent tasks: ``AMB_WORKERS`` (default 2, the cores of
    the bench PC); 1 runs everything in this process."""
    return max(1, int(os.environ.get("AMB_WORKERS", 2)))


def can_fork() -> bool:
    """Forked Dask workers start in 0.1 s (spawned ones import numpy, scipy and control again,
    1.5 s each); forking is safe only from a single-threaded process, and a process that is
    itself a worker (a daemon, or a dask.distributed worker of the zoo) already shares the cores."""
    if not sys.platform.startswith("linux") or threading.active_count() > 1:
        return False
    if multiprocessing.current_process().daemon:
        return False
    if "distributed" in sys.modules:
        try:
            sys.modules["distributed"].get_worker()
            return False
        except ValueError:
            pass
    return True


def worker_init():
    """A forked worker neither runs the command's SIGTERM/SIGHUP handler (which removes the
    parent's temporaries: :func:`handle_termination`) nor more than one BLAS thread, and it
    ends (SIGTERM, default action) when the command's process does, so that a command ended by
    SIGTERM (``os._exit`` in its handler, which shuts no pool down) leaves no worker behind."""
    from threadpoolctl import threadpool_limits

    for s in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(s, signal.SIG_DFL)
    threadpool_limits(limits=1)
    _die_with_parent()


def _die_with_parent():
    """Linux ``prctl(PR_SET_PDEATHSIG, SIGTERM)``: this process gets SIGTERM when the thread that
    forked it ends (the command's main thread: :func:`can_fork` forks only from a single-threaded
    process); if the parent is already gone, end now.  A no-op where prctl is not there."""
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):
        return
    if os.getppid() == 1:  # the parent ended before prctl took effect
        os._exit(128 + int(signal.SIGTERM))


@contextlib.contextmanager
def frozen_heap():
    """Fork inside the block with this process's objects moved out of the garbage collector's
    reach (``gc.freeze``; back in reach, ``gc.unfreeze``, when it ends): a forked child's
    collections then skip what it inherited.  Otherwise the child's first full collection walks
    the parent's whole heap and writes the reference count of every object it visits, which copies
    each of those memory pages (copy-on-write): measured 0.28 s CPU per child with 3e5 inherited
    objects, against 0.03 s frozen.  The objects, the results and the order of everything are
    unchanged; only the collector's bookkeeping differs."""
    import gc

    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


def deferred_figures(on: bool):
    """The figures this process saves drawn on forked processes while it goes on
    (:func:`ambdesign.figures.deferred`, the same PNGs), all waited for when the block ends; the
    block yields the wait (a no-op with ``on`` False: ``--figures off`` draws none and does not
    import matplotlib).  Used around a stage (:func:`ambdesign.pipeline.run_stage`) and around
    each of verify's scenario tasks (:mod:`ambdesign.verify.runner`)."""
    if not on:
        return contextlib.nullcontext(lambda: None)
    from .figures import deferred

    return deferred()


def run_independent(tasks: list, workers: int | None = None) -> list:
    """The results of ``tasks`` (each a (function, args) pair), in order: as Dask tasks on
    ``workers`` forked processes (:func:`default_workers` when None; the processes scheduler, one
    BLAS thread each (:func:`worker_init`), one task per worker at a time), or one after the other
    in this process with one worker or where forking is unsafe (:func:`can_fork`).  For the
    simulator and the design searches, which hold the GIL (threads would not overlap them); every
    task computes exactly what it computes alone, so the results do not depend on the workers."""
    n = min(default_workers() if workers is None else workers, len(tasks))
    if n <= 1 or not can_fork():
        ensure_blas_pinned()  # here as on the workers: one BLAS thread
        return [fn(*args) for fn, args in tasks]
    import dask
    import dask.multiprocessing

    # chunksize 1: one task per dispatch, not a batch; the workers fork with the heap frozen (frozen_heap).
    # The processes scheduler as its function (as verify's runner): by its name "processes" dask imports
    # dask.distributed to look for a client first (0.33 CPU-s once per stage process, measured, issue 19)
    # Each task as one opaque callable (functools.partial, traverse=False): dask.delayed(fn)(*args) walks
    # every argument for dask collections, dataclasses and containers included (detect's bank and
    # models: unpack_collections 0.8 CPU-s, issue 19); the arguments reach the worker as they are
    tasks = [dask.delayed(functools.partial(fn, *args), pure=False, traverse=False)() for fn, args in tasks]
    with dask.config.set({"multiprocessing.context": "fork"}), frozen_heap():
        return list(dask.compute(*tasks,
                                 scheduler=dask.multiprocessing.get,
                                 num_workers=n, chunksize=1, initializer=worker_init))
