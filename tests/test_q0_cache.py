"""tests/q0_cache.py, the q0 syntheses shared by the DOBC modules in a run: a cached design is
the direct synthesis bit for bit, another input is another synthesis, and a call while a test
has replaced part of the synthesis synthesises directly (neither reads nor writes the cache); every
argument enters the key."""

import numpy as np
from ambdesign.invert import dobc as db
from ambdesign.recipe import DOBCSpec

import q0_cache
from dobc_plant import DT, lqg, plant

SPEC = DOBCSpec()


def _args(rho=SPEC.rho):
    A, B, C, _ = plant()
    _, L0 = lqg(A, B, C)
    W, Wu = db.weights(SPEC.tones_hz, 640.0, SPEC.zeta, SPEC.wu, 250.0, SPEC.wu_ratio, DT, 2)
    return (A, B, C, L0, DT, W, Wu, rho, SPEC.reduce_tolerance, "hinf")


def _matrices(dd):
    return [np.asarray(getattr(S, m)) for S in (dd.Q, dd.Ru, dd.Ry) for m in "ABCD"] + [dd.gamma, dd.gamma_infeasible]


def _same(a, b):
    return all(np.array_equal(x, y) for x, y in zip(_matrices(a), _matrices(b))) and a.orders == b.orders


def test_cached_design_is_the_synthesis_and_its_own_copy(tmp_path, monkeypatch):
    monkeypatch.setattr(q0_cache, "FOLDER", tmp_path)
    direct = db.design_q0(*_args())
    first, again = q0_cache.design_q0(*_args()), q0_cache.design_q0(*_args())
    assert len(list(tmp_path.glob("*.pkl"))) == 1  # synthesised once, read once
    assert _same(first, direct) and _same(again, direct) and again is not first
    other = q0_cache.design_q0(*_args(rho=2 * SPEC.rho))  # another input: another key, another synthesis
    assert len(list(tmp_path.glob("*.pkl"))) == 2 and not _same(other, direct)
    assert q0_cache.key(*_args()) != q0_cache.key(*_args(rho=np.nextafter(SPEC.rho, 1.0)))


def test_a_patched_synthesis_is_not_cached(tmp_path, monkeypatch):
    monkeypatch.setattr(q0_cache, "FOLDER", tmp_path)
    q0_cache.design_q0(*_args())
    calls = []
    real = db.matching_plant
    monkeypatch.setattr(db, "matching_plant", lambda *a, **k: calls.append(1) or real(*a, **k))
    q0_cache.design_q0(*_args())
    assert calls and len(list(tmp_path.glob("*.pkl"))) == 1  # synthesised with the patch, not read, not stored


def _nudged(x):
    """``x`` changed by the least amount its type allows: one element of a matrix (or of a
    system's A) to the next float, a float to the next float, another norm."""
    if isinstance(x, np.ndarray):
        y = x.copy()
        y.flat[0] = np.nextafter(y.flat[0], np.inf)
        return y
    if isinstance(x, float):
        return np.nextafter(x, np.inf).item()
    if isinstance(x, str):
        return "h2"
    return type(x)(_nudged(np.asarray(x.A)), x.B, x.C, x.D, x.dt)


def test_every_argument_enters_the_key():
    """Each argument of design_q0 (the model's A, B, C, L_0, dt, W, W_u, rho, the reduction
    tolerance, the norm), and each keyword, changed by the least amount: another key."""
    args = _args()
    keys = {q0_cache.key(*args)}
    for i in range(len(args)):
        keys.add(q0_cache.key(*args[:i], _nudged(args[i]), *args[i + 1:]))
    keys |= {q0_cache.key(*args, predict=True), q0_cache.key(*args, noise="observer")}
    assert len(keys) == len(args) + 3


def test_the_runtime_state_ambdesign_rebinds_leaves_the_cache_on(tmp_path, monkeypatch):
    """The globals ambdesign rebinds as it runs (q0_cache.REBOUND: every ``global`` statement in its
    source) do not count as a patch: after a simulation compiled its kernel, a call still reads the
    cache.  Fails with REBOUND empty (the cache then turned every call after a simulation direct)."""
    import re
    import sys
    from pathlib import Path

    src = Path(db.__file__).resolve().parents[1]
    found = set()
    for f in src.rglob("*.py"):
        mod = ".".join(("ambdesign",) + f.relative_to(src).with_suffix("").parts)
        found |= {(mod, n) for n in re.findall(r"^\s*global\s+(\w+)\s*$", f.read_text(), re.M)}
    assert found == q0_cache.REBOUND
    monkeypatch.setattr(q0_cache, "FOLDER", tmp_path)
    q0_cache.design_q0(*_args())
    read = q0_cache.COUNTS["read"]
    for mod, name in sorted(q0_cache.REBOUND):
        __import__(mod)
        monkeypatch.setattr(sys.modules[mod], name, object())
    q0_cache.design_q0(*_args())
    assert q0_cache.COUNTS["read"] == read + 1
