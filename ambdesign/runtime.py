"""Process-wide settings of the ``amb`` command: BLAS threads and the internal-error net."""

from __future__ import annotations

import contextlib
import datetime
import os
import signal
import sys
import tempfile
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
