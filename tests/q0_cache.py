"""One q0 synthesis per distinct input in a test run: :func:`design_q0` is
:func:`ambdesign.invert.dobc.design_q0` (Q_0 of eq. 4.9 on E_0, eqs. 4.6/4.7) through a cache on
disk that both xdist workers read, so that the DOBC weight-rule modules (test_dobc_weights*,
test_dobc_robust_rules, test_dobc_schedule, test_dobc_checks_fast, test_dobc_refusal_where...),
which synthesise the same (plant, weights) on the same four-channel test plant
(tests/dobc_plant.py), synthesise each once per run (issue 19: 30 of their 63 syntheses were
repeats, s42).

Why a result cannot be stale:

- the key is the SHA-256 of every argument, exactly: each matrix's dtype, shape and bytes (W and
  W_u by their A, B, C, D and sample time), each float by its ``repr`` (which round-trips), each
  string and flag; an argument of another type is a TypeError, not a guess;
- the folder is the run's own (under pytest's base temporary folder, set by the session fixture
  of tests/conftest.py): a new run, with its code, starts empty;
- a call while a test has replaced any function or constant of ``ambdesign``, ``control`` or
  ``slycot`` (monkeypatch: tests/test_dobc_weights_search.py's realisation with copies,
  test_invert_gamma_replay.py's counting SB10DD, ...) is synthesised directly, neither read from
  nor written to the cache: the modules' attributes are compared, by identity, with the ones they
  had when this module was imported (at collection, before any test ran);
- the synthesis is deterministic (the same inputs give the same design, bit for bit), and the
  design is stored by ``cloudpickle`` (python-control's systems hold a lambda, which ``pickle``
  refuses; the matrices are stored as their bytes), so a cached design is the design; each call
  returns its own copy (a test changing it changes no other test's).

Without the session fixture (the folder None) every call synthesises."""

from __future__ import annotations

import fcntl
import hashlib
import os
import pickle
import sys
from pathlib import Path

import cloudpickle
import control as ct
import numpy as np
import slycot

import ambdesign.identify.validate  # noqa: F401  (imported by the synthesis' helpers on first use: watched from the start)
import ambdesign.invert.h2  # noqa: F401
import ambdesign.invert.matching  # noqa: F401
import ambdesign.invert.weights  # noqa: F401
import ambdesign.lti  # noqa: F401
from ambdesign.invert import dobc as db

#: the run's cache folder, set by tests/conftest.py's ``_shared_q0_cache`` (None: no cache)
FOLDER: Path | None = None
#: this process's counts: syntheses run and stored, read from the cache, run directly (a module patched)
COUNTS = {"made": 0, "read": 0, "direct": 0}


def _watched() -> dict:
    """Every attribute of the modules a synthesis runs through (all of ``ambdesign`` imported,
    ``control``, ``slycot``), by module and name."""
    mods = [m for k, m in sorted(sys.modules.items()) if m is not None and (k == "ambdesign" or k.startswith("ambdesign."))]
    return {m.__name__: dict(vars(m)) for m in mods + [ct, slycot]}


_PRISTINE = _watched()
#: the module globals ambdesign's own code rebinds while it runs (its only ``global`` statements:
#: the console's verbosity, the BLAS pin, the simulator's compiled kernel); not a patch, so not watched
#: (watched, the first simulation in a worker turned every later call into a direct synthesis).
#: tests/test_q0_cache.py checks this list against the source.
REBOUND = {("ambdesign.console", "VERBOSITY"), ("ambdesign.runtime", "_PINNED"), ("ambdesign.sim.engine", "_KERNEL")}


def _pristine() -> bool:
    """Whether every watched module still has the attributes it had at import (the same objects),
    but for :data:`REBOUND`."""
    for name, attrs in _PRISTINE.items():
        now = vars(sys.modules[name])
        if any(now.get(k, _PRISTINE) is not v for k, v in attrs.items() if (name, k) not in REBOUND):
            return False
    return True


def _feed(h, x) -> None:
    """``x`` into the hash ``h``, exactly and with its type (numpy arrays, state-space systems,
    floats, ints, bools, strings, None, tuples and lists of them)."""
    if isinstance(x, ct.StateSpace):
        h.update(b"ss")
        for m in (x.A, x.B, x.C, x.D):
            _feed(h, np.asarray(m))
        _feed(h, x.dt)
    elif isinstance(x, np.ndarray):
        h.update(f"nd{x.dtype.str}{x.shape}".encode())
        h.update(np.ascontiguousarray(x).tobytes())
    elif isinstance(x, (list, tuple)):
        h.update(f"seq{type(x).__name__}{len(x)}".encode())
        for v in x:
            _feed(h, v)
    elif x is None or isinstance(x, (bool, int, float, str, np.floating, np.integer)):
        h.update(f"{type(x).__name__}:{x!r};".encode())
    else:
        raise TypeError(f"q0_cache: no exact key for an argument of type {type(x).__name__}")


def key(*args, **kwargs) -> str:
    """The cache key of a :func:`ambdesign.invert.dobc.design_q0` call (hex SHA-256)."""
    h = hashlib.sha256()
    _feed(h, args)
    _feed(h, tuple(sorted(kwargs.items())))
    return h.hexdigest()


def design_q0(*args, **kwargs):
    """:func:`ambdesign.invert.dobc.design_q0` ``(*args, **kwargs)``, synthesised once per run and
    input (see the module's docstring); a failed synthesis (its ValueError) is raised and not
    stored."""
    if FOLDER is None or not _pristine():
        COUNTS["direct"] += 1
        return db.design_q0(*args, **kwargs)
    k = key(*args, **kwargs)
    f = FOLDER / f"{k}.pkl"
    with open(FOLDER / f"{k}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # the other worker, synthesising the same input, finishes first
        if f.exists():
            COUNTS["read"] += 1
            out = pickle.loads(f.read_bytes())
        else:
            COUNTS["made"] += 1
            out = db.design_q0(*args, **kwargs)  # a failed synthesis (ValueError) is not stored: made again
            tmp = f.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_bytes(cloudpickle.dumps(out))
            os.replace(tmp, f)
            out = pickle.loads(f.read_bytes())  # the caller's own copy, as a later read gives
    return out


def memo(design):
    """``design`` (W, W_u) -> design with each (W, W_u), keyed by their matrices, synthesised
    once and returned to every later call: for a test that runs the rule again with some of its
    checks (not the synthesis) replaced, which :func:`design_q0` would synthesise again."""
    made = {}

    def get(W, Wu):
        k = key(W, Wu)
        if k not in made:
            made[k] = design(W, Wu)
        return made[k]

    return get
