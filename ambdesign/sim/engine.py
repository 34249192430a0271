"""Discrete-time closed-loop simulator: a block diagram compiled to one numba loop.

Blocks: discrete LTI systems (any order, any input/output signals), static gains, saturations,
element-wise products (gain scheduling, switching by blending, regressors times weights) and the
nonlinear bench spindle.  Exogenous signals (noise, faults, references, speed, encoder angle) are
arrays fed in sample by sample; constants are written once.  Each sample: exogenous values in,
block outputs in dependency order (blocks without feedthrough first, algebraic loops refused),
then every state advanced, then the logged signals recorded.

LTI blocks with more than a handful of states are realised in block-diagonal Schur form
(python-control ``bdschur``, SLICOT MB03RD) and their A matrix stored sparse, so a 100-state plant
costs O(n) per sample instead of O(n^2).  Hand-written because no maintained library runs a
mixed LTI/nonlinear/scheduled diagram at 10 kHz for minutes of simulated time at this speed.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import control as ct
import numpy as np
from numba import njit

from ..bench import truth

OP_LTI, OP_SAT, OP_MUL, OP_SPINDLE = 0, 1, 2, 3


def _kernel_py(n_steps, sig, exo, exo_idx, ops, blk, idx, fpar, ipar, x, spf, sph, spx, log_idx, logs):
    """The diagram loop: n_steps samples of every block (the source :func:`kernel` compiles)."""
    nops = ops.shape[0]
    nexo = exo_idx.shape[0]
    nlog = log_idx.shape[0]
    # scratch vectors, allocated once per run rather than once per sample and block
    nxmax = 1
    numax = 1
    for b in range(blk.shape[0]):
        if blk[b, 0] > nxmax:
            nxmax = blk[b, 0]
        if blk[b, 1] > numax:
            numax = blk[b, 1]
    xn = np.empty(nxmax)
    uv = np.empty(numax)  # a block's inputs, gathered once per sample (not once per row of B or D)
    yv = np.empty(4)
    cv = np.empty(4)
    gv = np.empty(2)
    nz = np.empty(4)
    uc = np.empty(4)
    fe = np.empty(4)
    av = np.empty(2)
    sb = np.empty(truth.scratch_size(spf))  # the spindle's scratch (truth.spindle_update's buf)
    for k in range(n_steps):
        for e in range(nexo):
            sig[exo_idx[e]] = exo[k, e]
        # outputs, in dependency order
        for o in range(nops):
            t = ops[o, 0]
            if t == OP_LTI:
                b = ops[o, 1]
                nx = blk[b, 0]
                nu = blk[b, 1]
                ny = blk[b, 2]
                xo = blk[b, 3]
                io = blk[b, 4]
                oo = blk[b, 5]
                co = blk[b, 9]
                do = blk[b, 10]
                hasd = blk[b, 11]
                if hasd:
                    for c in range(nu):
                        uv[c] = sig[idx[io + c]]
                for r in range(ny):
                    acc = 0.0
                    for c in range(nx):
                        acc += fpar[co + r * nx + c] * x[xo + c]
                    if hasd:
                        for c in range(nu):
                            acc += fpar[do + r * nu + c] * uv[c]
                    sig[idx[oo + r]] = acc
            elif t == OP_SAT:
                n = ops[o, 1]
                io = ops[o, 2]
                oo = ops[o, 3]
                lo = ops[o, 4]
                for r in range(n):
                    v = sig[idx[io + r]]
                    if v < fpar[lo + r]:
                        v = fpar[lo + r]
                    elif v > fpar[lo + n + r]:
                        v = fpar[lo + n + r]
                    sig[idx[oo + r]] = v
            elif t == OP_MUL:
                n = ops[o, 1]
                ao = ops[o, 2]
                bo = ops[o, 3]
                oo = ops[o, 4]
                for r in range(n):
                    sig[idx[oo + r]] = sig[idx[ao + r]] * sig[idx[bo + r]]
            elif t == OP_SPINDLE:
                io = ops[o, 1]  # u(4) f(4) noise(4) speed angle
                oo = ops[o, 2]  # y(4) i(4) gap(2) acc(2)
                for r in range(4):
                    nz[r] = sig[idx[io + 8 + r]]
                truth.spindle_output(spf, sph, spx, nz, sig[idx[io + 13]], yv, cv, gv)
                truth.housing_output(spf, sph, spx, av)
                for r in range(4):
                    sig[idx[oo + r]] = yv[r]
                    sig[idx[oo + 4 + r]] = cv[r]
                for r in range(2):
                    sig[idx[oo + 8 + r]] = gv[r]
                    sig[idx[oo + 10 + r]] = av[r]
        # state updates
        for o in range(nops):
            t = ops[o, 0]
            if t == OP_LTI:
                b = ops[o, 1]
                nx = blk[b, 0]
                if nx == 0:
                    continue
                nu = blk[b, 1]
                xo = blk[b, 3]
                io = blk[b, 4]
                ap = blk[b, 6]
                ai = blk[b, 7]
                bo = blk[b, 8]
                for c in range(nu):
                    uv[c] = sig[idx[io + c]]
                for r in range(nx):
                    acc = 0.0
                    for p in range(ipar[ap + r], ipar[ap + r + 1]):
                        acc += fpar[ai + p] * x[xo + ipar[ap + nx + 1 + p]]
                    for c in range(nu):
                        acc += fpar[bo + r * nu + c] * uv[c]
                    xn[r] = acc
                for r in range(nx):
                    x[xo + r] = xn[r]
            elif t == OP_SPINDLE:
                io = ops[o, 1]
                for r in range(4):
                    uc[r] = sig[idx[io + r]]
                    fe[r] = sig[idx[io + 4 + r]]
                truth._spindle_update(spf, sph, spx, uc, fe, sig[idx[io + 12]], sig[idx[io + 13]], sb)
        for r in range(nlog):
            logs[k, r] = sig[log_idx[r]]


_KERNEL = None


def kernel():
    """The compiled diagram loop, from numba's on-disk cache when it is current.

    numba keys a cache on the defining file's time stamp only, so a kernel cached here would keep
    stale inlined copies of the spindle functions after ``bench/truth.py`` changes.  The kernel is
    therefore compiled from a generated module named by the sha256 of its own source and of
    ``bench/truth.py`` (whose functions it inlines), in ``$AMB_CACHE_DIR`` (default
    ``~/.cache/ambdesign``): an edit of either is a new module and a fresh compile, an unchanged
    source loads in milliseconds instead of compiling for seconds in every process.  Without a
    writable cache folder it is compiled in memory, as before.
    """
    global _KERNEL
    if _KERNEL is None:
        try:
            _KERNEL = _cached_kernel()
        except OSError:
            _KERNEL = njit(cache=False)(_kernel_py)
    return _KERNEL


def kernel_source(truth_source: bytes) -> tuple[str, str]:
    """(the generated module's source, its key): the kernel's own source with its constants and
    imports, and the sha256 over it and ``truth_source`` (the bytes of ``bench/truth.py``)."""
    import hashlib
    import inspect

    body = inspect.getsource(_kernel_py).replace("def _kernel_py(", "def _kernel(", 1)
    src = ("# generated by ambdesign.sim.engine.kernel(): do not edit (the name is the hash of what it inlines)\n"
           "import numpy as np\nfrom numba import njit\n\nfrom ambdesign.bench import truth\n\n"
           f"OP_LTI, OP_SAT, OP_MUL, OP_SPINDLE = {OP_LTI}, {OP_SAT}, {OP_MUL}, {OP_SPINDLE}\n\n\n"
           "@njit(cache=True)\n" + body)
    return src, hashlib.sha256(src.encode() + truth_source).hexdigest()[:20]


def _cached_kernel():
    import importlib.util
    import os
    import sys
    from pathlib import Path

    src, h = kernel_source(Path(truth.__file__).read_bytes())
    folder = Path(os.environ.get("AMB_CACHE_DIR") or Path.home() / ".cache" / "ambdesign") / "kernels"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"engine_kernel_{h}.py"
    if not path.is_file() or path.read_text() != src:
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(src)
        os.replace(tmp, path)
    name = f"_ambdesign_engine_kernel_{h}"
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod._kernel


def _as_ssd(sys) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    if isinstance(sys, ct.StateSpace):
        return (np.asarray(sys.A, float), np.asarray(sys.B, float), np.asarray(sys.C, float), np.asarray(sys.D, float))
    A, B, C, D = (np.atleast_2d(np.asarray(m, float)) for m in sys)
    return A, B, C, D


@dataclass
class _Block:
    kind: int
    name: str
    inputs: list[str]
    outputs: list[str]
    feedthrough: bool
    data: dict = field(default_factory=dict)


@dataclass
class SimResult:
    t: np.ndarray
    signals: dict[str, np.ndarray]
    final_states: dict[str, np.ndarray]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]


class Diagram:
    """Build a closed loop by named signals, then :meth:`run` it.

    >>> d = Diagram(dt=1e-4)
    >>> d.lti("plant", P, inputs=["u"], outputs=["y"])        # doctest: +SKIP
    >>> d.lti("ctrl", K, inputs=["y"], outputs=["u"])         # doctest: +SKIP
    >>> d.run(1000, log=["y", "u"])                            # doctest: +SKIP
    """

    def __init__(self, dt: float):
        self.dt = float(dt)
        self.sizes: dict[str, int] = {}
        self.blocks: list[_Block] = []
        self.exo: dict[str, np.ndarray] = {}
        self.const: dict[str, np.ndarray] = {}
        self._producer: dict[str, str] = {}

    # ---- signals ----------------------------------------------------------------------------
    def _declare(self, name: str, size: int, producer: str):
        if name in self._producer:
            raise ValueError(f"signal '{name}' is produced twice ({self._producer[name]}, {producer})")
        if name in self.sizes and self.sizes[name] != size:
            raise ValueError(f"signal '{name}' has size {self.sizes[name]}, block '{producer}' gives {size}")
        self.sizes[name] = size
        self._producer[name] = producer

    def _width(self, names: list[str]) -> int:
        missing = [n for n in names if n not in self.sizes]
        if missing:
            raise ValueError(f"unknown signals {missing}; declare them before use")
        return sum(self.sizes[n] for n in names)

    def exogenous(self, name: str, values: np.ndarray):
        """A signal read from ``values`` (n_steps x size) sample by sample."""
        v = np.asarray(values, float)
        v = v.reshape(len(v), -1)
        self._declare(name, v.shape[1], "exogenous")
        self.exo[name] = v

    def constant(self, name: str, value):
        v = np.atleast_1d(np.asarray(value, float)).ravel()
        self._declare(name, v.size, "constant")
        self.const[name] = v

    # ---- blocks -----------------------------------------------------------------------------
    def lti(self, name: str, sys, inputs: list[str], outputs: list[str], x0=None, realise: str = "auto"):
        """Discrete LTI block x+ = A x + B u, y = C x + D u, u = concat(inputs)."""
        A, B, C, D = _as_ssd(sys)
        if isinstance(sys, ct.StateSpace) and sys.isctime():
            raise ValueError(f"block '{name}': continuous-time system given, discretise it first")
        nx = A.shape[0]
        if nx and B.shape[1] != D.shape[1]:
            raise ValueError(f"block '{name}': B and D differ in their number of inputs")
        T = None
        if realise != "as_is" and nx > 8:
            bd = _block_diagonal_basis(A)
            if bd is not None:
                A, T = bd
                B, C = np.linalg.solve(T, B), C @ T
        x0v = np.zeros(nx) if x0 is None else np.asarray(x0, float).ravel()
        if T is not None:
            x0v = np.linalg.solve(T, x0v)
        ny = C.shape[0]
        blk = _Block(OP_LTI, name, list(inputs), list(outputs), bool(np.any(D != 0)),
                     dict(A=A, B=B, C=C, D=D, x0=x0v, T=T))
        self._add_outputs(blk, [ny])
        self.blocks.append(blk)

    def gain(self, name: str, K, inputs: list[str], outputs: list[str]):
        """Static map outputs = K @ concat(inputs)."""
        K = np.atleast_2d(np.asarray(K, float))
        self.lti(name, (np.zeros((0, 0)), np.zeros((0, K.shape[1])), np.zeros((K.shape[0], 0)), K), inputs, outputs)

    def saturation(self, name: str, inp: str, out: str, lo, hi):
        n = self._width([inp])
        lo = np.broadcast_to(np.asarray(lo, float), (n,)).copy()
        hi = np.broadcast_to(np.asarray(hi, float), (n,)).copy()
        blk = _Block(OP_SAT, name, [inp], [out], True, dict(lo=lo, hi=hi))
        self._add_outputs(blk, [n])
        self.blocks.append(blk)

    def product(self, name: str, a: str, b: str, out: str):
        """Element-wise out = a * b (equal sizes)."""
        n = self._width([a])
        if self._width([b]) != n:
            raise ValueError(f"block '{name}': '{a}' and '{b}' differ in size")
        blk = _Block(OP_MUL, name, [a, b], [out], True)
        self._add_outputs(blk, [n])
        self.blocks.append(blk)

    def spindle(self, name: str, sp, substeps: int, inputs: dict[str, str], outputs: dict[str, str], x0=None):
        """The nonlinear bench spindle. inputs: u, f (4 each, V and N), noise (4, um), speed_hz,
        angle (rad); outputs: y (um), i (A), gap (um at the touchdown bearings) and acc, the
        accelerometer on the housing (x, y in m/s^2; zero when the spindle has no housing), named
        ``outputs["acc"]`` or, when not given, ``"<name>.acc"``."""
        ins = [inputs["u"], inputs["f"], inputs["noise"], inputs["speed_hz"], inputs["angle"]]
        if any(b.kind == OP_SPINDLE for b in self.blocks):
            raise ValueError("one spindle per diagram")
        x0v = truth.initial_state(sp) if x0 is None else np.asarray(x0, float).copy()
        outs = [outputs["y"], outputs["i"], outputs["gap"], outputs.get("acc", f"{name}.acc")]
        blk = _Block(OP_SPINDLE, name, ins, outs, False, dict(sp=sp, substeps=substeps, x0=x0v))
        self._add_outputs(blk, [4, 4, 2, 2])
        self.blocks.append(blk)

    def _add_outputs(self, blk: _Block, sizes: list[int]):
        if len(blk.outputs) == 1 and len(sizes) == 1:
            self._declare(blk.outputs[0], sizes[0], blk.name)
            return
        if len(blk.outputs) != len(sizes):
            raise ValueError(f"block '{blk.name}': {len(blk.outputs)} output names for {len(sizes)} outputs")
        for o, s in zip(blk.outputs, sizes):
            self._declare(o, s, blk.name)

    # ---- compile and run ---------------------------------------------------------------------
    def _order(self) -> list[_Block]:
        by_name = {b.name: b for b in self.blocks}
        state = {}
        order: list[_Block] = []

        def visit(b: _Block, path: list[str]):
            s = state.get(b.name)
            if s == 2:
                return
            if s == 1:
                raise ValueError(f"algebraic loop through blocks {' -> '.join(path + [b.name])}")
            state[b.name] = 1
            if b.feedthrough:
                for i in b.inputs:
                    p = self._producer.get(i)
                    if p in by_name:
                        visit(by_name[p], path + [b.name])
            state[b.name] = 2
            order.append(b)

        for b in self.blocks:
            visit(b, [])
        return order

    def run(self, n_steps: int, log: list[str], progress=None) -> SimResult:
        for n, v in self.exo.items():
            if len(v) < n_steps:
                raise ValueError(f"exogenous '{n}' has {len(v)} samples, {n_steps} needed")
        undriven = [n for b in self.blocks for n in b.inputs if n not in self._producer]
        if undriven:
            raise ValueError(f"signals {sorted(set(undriven))} are used but never produced")
        for b in self.blocks:
            if b.kind == OP_SPINDLE:
                for nme, want in zip(b.inputs, [4, 4, 4, 1, 1]):
                    if self._width([nme]) != want:
                        raise ValueError(f"spindle input '{nme}' must have size {want}")
            if b.kind == OP_LTI and self._width(b.inputs) != b.data["D"].shape[1]:
                raise ValueError(
                    f"block '{b.name}': inputs {b.inputs} have {self._width(b.inputs)} channels, "
                    f"the system takes {b.data['D'].shape[1]}")
        names = list(self.sizes)
        off = {}
        o = 0
        for n in names:
            off[n] = o
            o += self.sizes[n]
        sig = np.zeros(o)
        for n, v in self.const.items():
            sig[off[n] : off[n] + v.size] = v

        def rng(ns: list[str]) -> list[int]:
            return [off[n] + j for n in ns for j in range(self.sizes[n])]

        idx: list[int] = []
        fpar: list[np.ndarray] = []
        ipar: list[np.ndarray] = []
        fo = [0]
        io_ = [0]

        def addf(a):
            fpar.append(np.asarray(a, float).ravel())
            s = fo[0]
            fo[0] += fpar[-1].size
            return s

        def addi(a):
            ipar.append(np.asarray(a, np.int64).ravel())
            s = io_[0]
            io_[0] += ipar[-1].size
            return s

        def addidx(lst):
            s = len(idx)
            idx.extend(lst)
            return s

        ops, blk_rows, xs = [], [], []
        xoff = 0
        spf = np.zeros(1)
        sph = np.zeros(1, np.int64)
        spx = np.zeros(1)
        spname = None
        lti_names = []
        for b in self._order():
            if b.kind == OP_LTI:
                A, B, C, D = b.data["A"], b.data["B"], b.data["C"], b.data["D"]
                nx, ny = A.shape[0], C.shape[0]
                nu = D.shape[1]
                indptr, indices, vals = _csr(A)
                ap = addi(np.concatenate([indptr, indices]))
                ai = addf(vals)
                row = [nx, nu, ny, xoff, addidx(rng(b.inputs)), addidx(rng(b.outputs)), ap, ai,
                       addf(B if nx else np.zeros(0)), addf(C if nx else np.zeros(0)), addf(D), int(b.feedthrough)]
                ops.append([OP_LTI, len(blk_rows), 0, 0, 0])
                blk_rows.append(row)
                xs.append(b.data["x0"])
                lti_names.append((b.name, xoff, nx, b.data["T"]))
                xoff += nx
            elif b.kind == OP_SAT:
                n = self.sizes[b.inputs[0]]
                ops.append([OP_SAT, n, addidx(rng(b.inputs)), addidx(rng(b.outputs)), addf(np.concatenate([b.data["lo"], b.data["hi"]]))])
            elif b.kind == OP_MUL:
                n = self.sizes[b.inputs[0]]
                ops.append([OP_MUL, n, addidx(rng([b.inputs[0]])), addidx(rng([b.inputs[1]])), addidx(rng(b.outputs))])
            elif b.kind == OP_SPINDLE:
                ops.append([OP_SPINDLE, addidx(rng(b.inputs)), addidx(rng(b.outputs)), 0, 0])
                spd = b.inputs[3]  # packed now that the speed profile is known (gyroscopic table)
                sv = self.exo[spd][:n_steps] if spd in self.exo else self.const[spd][:1]
                if np.min(sv) < 0:
                    raise ValueError(f"block '{b.name}': negative spin speeds are not supported (the gyroscopic "
                                     "propagator table is built for speeds >= 0)")
                vmax = float(np.max(sv))
                spf, sph = packed(b.data["sp"], self.dt, b.data["substeps"], vmax)
                spx = b.data["x0"].copy()
                spname = b.name
        exo_names = list(self.exo)
        exo = np.hstack([self.exo[n][:n_steps] for n in exo_names]) if exo_names else np.zeros((n_steps, 0))
        exo_idx = np.array(rng(exo_names), np.int64)
        log_idx = np.array(rng(log), np.int64)
        logs = np.zeros((n_steps, len(log_idx)))
        x = np.concatenate(xs) if xs else np.zeros(0)
        kernel()(
            int(n_steps), sig, np.ascontiguousarray(exo), exo_idx,
            np.array(ops, np.int64).reshape(-1, 5), np.array(blk_rows, np.int64).reshape(-1, 12),
            np.array(idx, np.int64), np.concatenate(fpar) if fpar else np.zeros(1),
            np.concatenate(ipar) if ipar else np.zeros(1, np.int64), x, spf, sph, spx, log_idx, logs,
        )
        out, c = {}, 0
        for n in log:
            out[n] = logs[:, c : c + self.sizes[n]]
            c += self.sizes[n]
        finals = {}
        for name, xo, nx, T in lti_names:
            xf = x[xo : xo + nx]
            finals[name] = T @ xf if T is not None else xf.copy()
        if spname:
            finals[spname] = spx
        return SimResult(t=np.arange(n_steps) * self.dt, signals=out, final_states=finals)


def packed(sp, dt: float, substeps: int, max_speed_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`ambdesign.bench.truth.pack` of the spindle, computed once per (dt, substeps, top
    speed, gyroscopic path) and kept on the spindle, as truth keeps its propagator tables there
    (the spindle is not changed after it is built).  The kernel only reads the packed arrays, so
    every run gets exactly the arrays a fresh pack gives: about 45 matrix exponentials
    (14 ms CPU) saved per run after the first (a verify run builds 39 diagrams on one spindle)."""
    key = (float(dt), int(substeps), float(max_speed_hz), truth.GYRO_PATH)
    cache = sp.__dict__.setdefault("_engine_packs", {})
    if key not in cache:
        cache[key] = truth.pack(sp, dt, substeps, max_speed_hz=max_speed_hz)
    return cache[key]


def _csr(A: np.ndarray):
    nx = A.shape[0]
    indptr = np.zeros(nx + 1, np.int64)
    indices, vals = [], []
    for r in range(nx):
        nz = np.nonzero(A[r])[0]
        indices.extend(nz)
        vals.extend(A[r, nz])
        indptr[r + 1] = len(indices)
    return indptr, np.array(indices, np.int64), np.array(vals, float)


#: :func:`_block_diagonal_basis` of the last matrices realised, by the digest of A's bytes: a
#: verify run realises the same LQGi (and plant and bank filters) in every scenario's diagram, and
#: the block-diagonal Schur form is a pure function of A (the same bits in, the same bits out)
_BDSCHUR_CACHE: dict = {}
_BDSCHUR_CACHE_SIZE = 64


def _block_diagonal_basis(A: np.ndarray, condmax: float = 1e4):
    """:func:`_block_diagonal_basis_of` ``A``, remembered for the last
    :data:`_BDSCHUR_CACHE_SIZE` matrices (copies returned: callers own their arrays)."""
    from ..artefact import value_digest

    # the memory layout is part of the key and is kept in the copies: the products with T that
    # follow (B, C, x0) round differently for a C- and a Fortran-ordered operand
    key = (A.flags.f_contiguous, value_digest(A), float(condmax))  # the digest holds dtype and shape
    if key not in _BDSCHUR_CACHE:
        if len(_BDSCHUR_CACHE) >= _BDSCHUR_CACHE_SIZE:
            _BDSCHUR_CACHE.pop(next(iter(_BDSCHUR_CACHE)))
        _BDSCHUR_CACHE[key] = _block_diagonal_basis_of(A, condmax)
    bd = _BDSCHUR_CACHE[key]
    return None if bd is None else (bd[0].copy(order="K"), bd[1].copy(order="K"))


def _block_diagonal_basis_of(A: np.ndarray, condmax: float = 1e4):
    """(T^-1 A T, T) with T^-1 A T block diagonal in small blocks (exact zeros outside them),
    or None when that does not pay (few blocks) or T is ill-conditioned.

    The states of a physical plant differ in scale by orders of magnitude (modal coordinates,
    currents, micrometres), which makes its eigenvector basis look ill-conditioned (1e7 on the
    bench plant).  Diagonal balancing first (LAPACK gebal) brings that to about 20, and the
    block-diagonal Schur form (SLICOT MB03RD) of the balanced matrix then splits into 1x1 and
    2x2 blocks."""
    import scipy.linalg as sla

    try:
        Ab, (sc, _) = sla.matrix_balance(A, permute=False, separate=True)
        Abd, Tb, blk = ct.bdschur(Ab, condmax=condmax)
    except Exception:  # slycot missing or MB03RD failure: keep the dense realisation
        return None
    Tb = np.asarray(Tb, float)
    if len(blk) < 3 or np.linalg.cond(Tb) > condmax:
        return None
    Abd = np.asarray(Abd, float)
    mask = np.zeros_like(Abd, bool)
    o = 0
    for n in np.asarray(blk, int):
        mask[o : o + n, o : o + n] = True
        o += n
    return np.where(mask, Abd, 0.0), sc[:, None] * Tb
