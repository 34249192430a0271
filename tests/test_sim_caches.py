"""The simulator's caches (issue 19): the block-diagonal realisation of an LTI block, the packed
spindle and the levitated state are computed once and reused, and every reuse gives exactly the
bits a fresh computation gives (the caller owns what it gets: copies)."""

import numpy as np
import pytest

from ambdesign.bench import experiments as ex
from ambdesign.bench import truth
from ambdesign.bench.initial import initial_controller
from ambdesign.recipe import ExperimentSpec
from ambdesign.sim import engine

DT = 1e-4


def _stable(n, seed, order="C"):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    A *= 0.9 / np.max(np.abs(np.linalg.eigvals(A)))
    return np.array(A, order=order)


@pytest.mark.parametrize("order", ["C", "F"])
def test_block_diagonal_basis_reuse_is_the_fresh_computation(order, monkeypatch):
    monkeypatch.setattr(engine, "_BDSCHUR_CACHE", {})
    A = _stable(24, 1, order)
    fresh = engine._block_diagonal_basis_of(A)
    first = engine._block_diagonal_basis(A)
    calls = []
    monkeypatch.setattr(engine, "_block_diagonal_basis_of", lambda *a: calls.append(1))
    again = engine._block_diagonal_basis(np.array(A, order=order))  # equal bits, another array
    assert not calls  # served from the cache
    for x, y, z in zip(fresh, first, again):
        assert np.array_equal(x, y) and np.array_equal(x, z)
        assert x.flags.f_contiguous == z.flags.f_contiguous  # the layout, on which later products round
    again[0][0, 0] += 1.0  # the caller's copy: the cache keeps its own
    assert np.array_equal(engine._block_diagonal_basis(A)[0], fresh[0])
    # another matrix, and the same values in the other layout, are other entries
    engine._block_diagonal_basis(_stable(24, 2, order))
    engine._block_diagonal_basis(np.array(A, order="F" if order == "C" else "C"))
    assert len(engine._BDSCHUR_CACHE) == 3


def test_block_diagonal_cache_is_bounded(monkeypatch):
    monkeypatch.setattr(engine, "_BDSCHUR_CACHE", {})
    monkeypatch.setattr(engine, "_BDSCHUR_CACHE_SIZE", 3)
    for s in range(5):
        engine._block_diagonal_basis(_stable(10, s))
    assert len(engine._BDSCHUR_CACHE) == 3


def test_lti_runs_are_the_same_with_the_realisation_cached(monkeypatch):
    """A 24-state block driven by noise: the second diagram (realisation from the cache) logs
    exactly what the first (fresh) and an uncached one log, and matches a dense reference to rounding."""
    rng = np.random.default_rng(3)
    A = _stable(24, 4)
    B, C = rng.standard_normal((24, 2)), rng.standard_normal((3, 24))
    D = np.zeros((3, 2))
    u = rng.standard_normal((400, 2))

    def run():
        d = engine.Diagram(DT)
        d.exogenous("u", u)
        d.lti("G", (A, B, C, D), ["u"], ["y"])
        return d.run(400, log=["y"])["y"]

    monkeypatch.setattr(engine, "_BDSCHUR_CACHE", {})
    y1, y2 = run(), run()
    monkeypatch.setattr(engine, "_block_diagonal_basis", engine._block_diagonal_basis_of)
    y3 = run()
    assert np.array_equal(y1, y2) and np.array_equal(y1, y3)
    x, ref = np.zeros(24), np.zeros((400, 3))
    for k in range(400):
        ref[k] = C @ x
        x = A @ x + B @ u[k]
    assert np.allclose(y1, ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())


def test_packed_is_the_fresh_pack_per_key(spindle, monkeypatch):
    spindle.__dict__.pop("_engine_packs", None)
    a = engine.packed(spindle, DT, 4, 0.0)
    f, h = truth.pack(spindle, DT, 4, max_speed_hz=0.0)
    assert np.array_equal(a[0], f) and np.array_equal(a[1], h)
    assert engine.packed(spindle, DT, 4, 0.0) is a  # reused (the kernel only reads it)
    assert engine.packed(spindle, DT, 2, 0.0) is not a  # another substep count: another pack
    monkeypatch.setattr(truth, "GYRO_PATH", "dense")
    b = engine.packed(spindle, DT, 4, 20.0)
    assert np.array_equal(b[0], truth.pack(spindle, DT, 4, max_speed_hz=20.0, gyro="dense")[0])
    monkeypatch.setattr(truth, "GYRO_PATH", "modal")
    assert not np.array_equal(engine.packed(spindle, DT, 4, 20.0)[0], b[0])  # the path is part of the key


def test_levitated_state_is_made_once_and_is_the_fresh_run(spindle):
    K = initial_controller(ExperimentSpec(), DT)
    spindle.__dict__.pop("_levitated_states", None)
    x1 = ex.levitated_state(spindle, K, DT, 4, 0.02)
    fresh = ex.truth_loop(spindle, K, DT, 4, 200).final
    assert sorted(x1) == sorted(fresh)
    assert all(np.array_equal(x1[k], fresh[k]) for k in fresh)
    x1["plant"][:] = 0.0  # the caller's copy
    x2 = ex.levitated_state(spindle, K, DT, 4, 0.02)
    assert all(np.array_equal(x2[k], fresh[k]) for k in fresh)
    assert len(spindle.__dict__["_levitated_states"]) == 1
    ex.levitated_state(spindle, K * 1.01, DT, 4, 0.02)  # another controller
    ex.levitated_state(spindle, K, DT, 4, 0.03)  # another duration
    assert len(spindle.__dict__["_levitated_states"]) == 3
    # a linear plant is simulated each time (nothing kept), as before
    rng = np.random.default_rng(5)
    P = (_stable(6, 6), rng.standard_normal((6, 4)), rng.standard_normal((4, 6)), np.zeros((4, 4)))
    xl = ex.levitated_state(P, K, DT, 1, 0.01)
    ref = ex.truth_loop(P, K, DT, 1, 100).final
    assert all(np.array_equal(xl[k], ref[k]) for k in ref)
