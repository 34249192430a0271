"""The closed-loop simulator against python-control and against plain numpy loops."""

import control as ct
import numpy as np
import pytest

from ambdesign.bench.pid import pid_controller
from ambdesign.recipe import PIDSpec
from ambdesign.sim.engine import Diagram

DT = 1e-4


def test_lti_loop_matches_forced_response(spindle):
    """High-order plant (block-diagonal realisation inside the engine) with the PID, driven by
    a reference and an input disturbance: equal to control.forced_response to 1e-9 relative."""
    A, B, C, D = spindle.discrete(0.0, DT)
    P = ct.ss(A, B[:, :4], C, D[:, :4], DT)
    K = pid_controller(PIDSpec(), DT)
    n = 3000
    rng = np.random.default_rng(4)
    r = rng.standard_normal((n, 4))
    w = 0.1 * rng.standard_normal((n, 4))
    d = Diagram(DT)
    d.exogenous("r", r)
    d.exogenous("w", w)
    d.lti("P", P, ["u"], ["y"])
    d.gain("e", np.hstack([np.eye(4), -np.eye(4)]), ["r", "y"], ["e"])
    d.lti("K", K, ["e"], ["v"])
    d.gain("u", np.hstack([np.eye(4), np.eye(4)]), ["v", "w"], ["u"])
    assert d.blocks[0].data["T"] is not None  # the plant was block-diagonalised
    res = d.run(n, log=["y", "u"])
    # the same loop assembled by python-control: inputs [r, w], outputs [y, u]
    sysP = ct.ss(A, B[:, :4], C, D[:, :4], DT, inputs=[f"u[{i}]" for i in range(4)], outputs=[f"y[{i}]" for i in range(4)])
    sysK = ct.ss(K.A, K.B, K.C, K.D, DT, inputs=[f"e[{i}]" for i in range(4)], outputs=[f"v[{i}]" for i in range(4)])
    e = ct.summing_junction(inputs=["r", "-y"], output="e", dimension=4, dt=DT)
    u = ct.summing_junction(inputs=["v", "w"], output="u", dimension=4, dt=DT)
    L = ct.interconnect([sysP, sysK, e, u], inplist=["r", "w"], outlist=["y", "u"], dt=DT)
    ref = ct.forced_response(L, np.arange(n) * DT, np.hstack([r, w]).T)
    yref = ref.outputs.T
    got = np.hstack([res["y"], res["u"]])
    scale = np.abs(yref).max(axis=0)
    assert np.max(np.abs(got - yref) / scale) < 1e-9
    assert np.max(np.abs(yref)) > 1  # a response worth comparing


def test_saturation_product_constant_against_numpy():
    n = 500
    rng = np.random.default_rng(0)
    a = rng.standard_normal((n, 2))
    b = rng.standard_normal((n, 2))
    G = (np.array([[0.9, 0.1], [0.0, 0.8]]), np.eye(2), np.eye(2), np.zeros((2, 2)))
    d = Diagram(1.0)
    d.exogenous("a", a)
    d.exogenous("b", b)
    d.constant("c", [0.5, -0.5])
    d.product("m", "a", "b", "ab")
    d.saturation("s", "ab", "abs_", lo=[-0.3, -1.0], hi=[0.3, 0.2])
    d.gain("g", np.hstack([np.eye(2), np.eye(2)]), ["abs_", "c"], ["in"])
    d.lti("G", G, ["in"], ["y"])
    res = d.run(n, log=["y", "abs_"])
    x = np.zeros(2)
    ys, ss = [], []
    for k in range(n):
        s = np.clip(a[k] * b[k], [-0.3, -1.0], [0.3, 0.2])
        ys.append(x.copy())
        ss.append(s)
        x = G[0] @ x + (s + [0.5, -0.5])
    np.testing.assert_allclose(res["y"], ys, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(res["abs_"], ss, rtol=0, atol=0)


def test_algebraic_loop_is_refused():
    d = Diagram(1.0)
    d.gain("g1", [[0.5]], ["b"], ["a"])
    d.gain("g2", [[0.5]], ["a"], ["b"])
    with pytest.raises(ValueError, match="algebraic loop"):
        d.run(3, log=["a"])


def test_bad_wiring_is_refused():
    d = Diagram(1.0)
    d.exogenous("r", np.zeros((5, 1)))
    d.gain("g", [[1.0, 1.0]], ["r", "nothing"], ["y"])
    with pytest.raises(ValueError, match="never produced"):
        d.run(5, log=["y"])
    d = Diagram(1.0)
    d.exogenous("r", np.zeros((5, 2)))
    d.gain("g", [[1.0]], ["r"], ["y"])
    with pytest.raises(ValueError, match="takes 1"):
        d.run(5, log=["y"])
    with pytest.raises(ValueError, match="samples"):
        d.run(6, log=["y"])
    with pytest.raises(ValueError, match="produced twice"):
        d.gain("g2", [[1.0, 0.0]], ["r"], ["y"])


def test_cached_kernel_is_keyed_on_the_spindle_source_it_inlines(tmp_path, monkeypatch):
    """numba keys its cache on the defining file only; the engine's kernel is compiled from a
    generated module named by the hash of its own source and of bench/truth.py, so an edit of
    the spindle functions can never run a stale inlined copy, and the cached module runs the
    same loop as its Python source, interpreted.

    The module is written into a fresh folder (``AMB_CACHE_DIR``) and loaded from it; numba
    compiles lazily, so what is run is the session's kernel (:func:`engine.kernel`), the same
    generated module (the same source, asserted) loaded from the session's cache folder: one
    compile per process for the whole test run, not two more here (issue 19: 9-23 s)."""
    import inspect
    from pathlib import Path

    from ambdesign.bench import truth
    from ambdesign.sim import engine

    src = Path(truth.__file__).read_bytes()
    code, key = engine.kernel_source(src)
    assert engine.kernel_source(src) == (code, key)
    assert engine.kernel_source(src + b"\n# an edit\n")[1] != key
    session = engine.kernel()  # before the folder changes: the session's cache folder
    monkeypatch.setenv("AMB_CACHE_DIR", str(tmp_path))
    fresh = engine._cached_kernel()
    assert (tmp_path / "kernels" / f"engine_kernel_{key}.py").read_text() == code
    # the kernel the session runs is that module: the same generated source, compiled by numba
    assert inspect.getsource(fresh.py_func) == inspect.getsource(session.py_func)
    assert inspect.getsourcefile(session.py_func).endswith(f"engine_kernel_{key}.py")
    # one LTI block x+ = 0.5 x + u, y = x, driven by exo u = 1: both compiles give the same log
    ops = np.array([[engine.OP_LTI, 0, 0, 0, 0]], np.int64)
    blk = np.array([[1, 1, 1, 0, 0, 1, 0, 2, 3, 4, 5, 0]], np.int64)
    idx = np.array([0, 1], np.int64)  # u -> sig[0], y -> sig[1]
    fpar = np.array([0.0, 0.0, 0.5, 1.0, 1.0, 0.0])  # (unused), A values at ai=2, B at 3, C at 4, D at 5
    ipar = np.array([0, 1, 0], np.int64)  # CSR row pointers [0, 1], column 0
    outs = []
    for k in (session, engine._kernel_py):  # compiled, and the Python source it was generated from
        sig, x, logs = np.zeros(2), np.zeros(1), np.zeros((5, 1))
        k(5, sig, np.ones((5, 1)), np.array([0], np.int64), ops, blk, idx, fpar, ipar, x, np.zeros(1),
          np.zeros(1, np.int64), np.zeros(1), np.array([1], np.int64), logs)
        outs.append(logs[:, 0].copy())
    np.testing.assert_array_equal(outs[0], outs[1])
    np.testing.assert_allclose(outs[0], [0.0, 1.0, 1.5, 1.75, 1.875])
