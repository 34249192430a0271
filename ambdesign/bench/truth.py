"""Nonlinear truth simulation of the bench spindle (one sample = ``substeps`` sub-intervals).

Within a sample the command held by the zero-order hold is the one computed a sample earlier
(computation delay).  Over each sub-interval h every mode of the rotor is propagated exactly (2x2
exponential per mode) under a modal force that varies linearly in time, extrapolated from its
values at the start of this and the previous sub-interval (second-order exponential
Adams-Bashforth, ETD-AB2; Cox & Matthews 2002).  The force holds the nonlinear reluctance force
(module docstring of :mod:`ambdesign.bench.spindle`), touchdown contact, unbalance, gravity,
external force and the gyroscopic term Omega G_m eta'.  The amplifier lag is propagated exactly
under its held command; the sensor low-pass exactly under its input interpolated linearly across
the sub-interval (first-order hold).  The error falls as h^2 towards the continuous physics, whose
exact ZOH linearisation is :meth:`Spindle.discrete`.

While the rotor spins, the gyroscopic term couples the modes and is propagated exactly with them
(the velocity-coupled force cannot be extrapolated across a fast mode): by default in the real
block-diagonal coordinates of A_m(Omega) at the nearest speed of a 2 Hz grid
(:func:`modal_table`: 2x2 blocks per whirl mode, one small block for the rigid-body cluster, a
nearly orthogonal basis), which costs O(n) per sub-interval like the standstill path, with the
physical rows the forces need formed from the block coordinates, every per-row loop vectorised
(:func:`_update_modal`); the former whole-rotor dense
propagators (:func:`gyro_table`, O(n^2)) stay selectable (``pack(gyro="dense")`` or
:data:`GYRO_PATH`) and agree with it to rounding (about 1e-13 relative over closed-loop runs).

Written by hand with numba because no library on the design card integrates a modal rotor with
contact and reluctance forces at 10 kHz closed loop.
"""

from __future__ import annotations

import os

import numpy as np
import scipy.linalg as sla
from numba import njit

from .spindle import Spindle

# layout of the float parameter vector: scalars first, then arrays (offsets in the int header)
_SCALARS = [
    "h", "n_sub", "amp_a", "amp_k", "u_lim", "i_lim", "sens_a", "clearance", "kc", "dc",
    "unb_me", "unb_phase", "unb_h2", "runout", "runout_phase", "runout_h2", "nm", "sens_g", "sens_r",
    "gyro_path",
]

# which propagator serves the spinning rotor: "modal" (block-diagonal coordinates, modal_table; the
# default) or "dense" (the whole-rotor propagator of gyro_table, the path before issue 19, kept for
# the side-by-side benchmark and the agreement tests).  pack() reads it when not told.
GYRO_PATH = "modal"
_GYRO_CODES = {"dense": 1.0, "modal": 2.0}


def _mode_coeffs(Am: np.ndarray, h: float, b: np.ndarray | None = None) -> np.ndarray:
    """For x' = Am x + b (F0 + F1 t) over [0, h]: x(h) = Phi x0 + g F0 + r F1, via the matrix
    exponential of the system augmented with the force and its slope.  Returns
    [Phi (row-major), g, r] flattened."""
    n = Am.shape[0]
    b = np.eye(n)[:, -1] if b is None else b
    M = np.zeros((n + 2, n + 2))
    M[:n, :n] = Am
    M[:n, n] = b
    M[n, n + 1] = 1.0
    E = sla.expm(M * h)
    return np.concatenate([E[:n, :n].ravel(), E[:n, n], E[:n, n + 1]])


def gyro_table(sp: Spindle, h: float, max_speed_hz: float, step_hz: float = 2.0) -> np.ndarray:
    """Exact sub-interval propagators of the whole modal rotor *with* the gyroscopic term, on a
    speed grid 0, step, ..., >= max_speed: for each speed the 2nm x 4nm block [Phi | g | r] of
    x' = A_m(Omega) x + [0; I] (F0 + F1 t) over h, A_m = [[0, I], [-W^2, -D - Omega G_m]].

    The per-mode 2x2 propagation with the gyroscopic force extrapolated (ETD-AB2) is unstable
    once a mode's period is shorter than the sub-interval and the rotor spins (the truth loop
    diverged at 200 Hz spin with four substeps and at 500 Hz with sixteen): the velocity-coupled
    gyroscopic force cannot be extrapolated across a fast mode.  Propagating it exactly removes
    that.  The kernel takes the nearest grid speed (+-1 Hz: 0.2 % of the gyroscopic term at
    500 Hz).  Cached on the spindle; a table for a higher speed serves every lower one."""
    ng = int(np.ceil(max_speed_hz / step_hz)) + 1
    cache = sp.__dict__.setdefault("_gyro_tables", {})
    for (hh, st, n), tab in cache.items():
        if hh == round(h, 15) and st == float(step_hz) and n >= ng:
            return tab
    key = (round(h, 15), float(step_hz), ng)
    nm = sp.nm
    w = np.tile(sp.w, 2)
    z = np.tile(sp.zeta, 2)
    n2 = 2 * nm
    out = np.empty((key[2], n2, 2 * n2))
    M = np.zeros((2 * n2, 2 * n2))
    M[:nm, nm:n2] = np.eye(nm)
    M[nm:n2, :nm] = -np.diag(w ** 2)
    M[nm:n2, n2:n2 + nm] = np.eye(nm)
    M[n2:n2 + nm, n2 + nm:] = np.eye(nm)
    for k in range(key[2]):
        om = 2 * np.pi * step_hz * k
        M[nm:n2, nm:n2] = -np.diag(2 * z * w) - om * sp.Gm
        E = sla.expm(M * h)
        out[k] = E[:n2, :]
    table = np.concatenate([[step_hz, key[2]], out.ravel()])
    cache[key] = table
    return table


# per-grid-speed record of modal_table (offsets inside one record; n2 = 2 nm rotor states).  The
# block coordinates are ordered for the kernel (:func:`_kernel_order`): the first coordinate of
# every 2x2 block, then the second of every 2x2 block, then the larger blocks (the rigid-body
# cluster, any merged whirl pairs) together, so that every loop of a sub-step runs over contiguous
# rows.  Fields: the number of 2x2 blocks and of the remaining rows; per 2x2 block its 12
# coefficients by kind [E00 E01 G00 G01 R00/h R01/h E10 E11 G10 G11 R10/h R11/h] (12 rows of n2 / 2,
# each contiguous across the blocks; R divided by the sub-interval, so that the kernel multiplies
# the force's increment instead of dividing it); the remaining rows' E, G, R / h as dense nr x nr,
# transposed (column c of the block is row c: contiguous over the rows it updates; block
# diagonal, nr at most ``nrmax``); rows of the physical outputs the forces need, the force map in (column by
# column), the gravity's modal force, and the basis both ways (a change of grid speed, a return to
# standstill).
def _modal_layout(n2: int, nrmax: int) -> dict[str, tuple[int, int]]:
    sizes = [("np", 1), ("nr", 1), ("PP", 12 * (n2 // 2)), ("ER", nrmax * nrmax), ("GR", nrmax * nrmax),
             ("RR", nrmax * nrmax), ("Y", 12 * n2), ("V", 4 * n2), ("W", n2 * 10), ("c", n2), ("T", n2 * n2),
             ("Ti", n2 * n2)]
    out, off = {}, 0
    for k, n in sizes:
        out[k] = (off, n)
        off += n
    out["_size"] = (off, 0)
    return out


def _kernel_order(blocks: list[tuple[int, int]]) -> np.ndarray:
    """The permutation of :func:`modal_basis`'s block coordinates that :func:`modal_table` stores
    them in (``w_table = w_basis[perm]``): first coordinates of the 2x2 blocks, their second
    coordinates, then the rows of the larger blocks in their order."""
    pairs = [st for st, b in blocks if b == 2]
    rest = [i for st, b in blocks if b != 2 for i in range(st, st + b)]
    return np.array(pairs + [st + 1 for st in pairs] + rest, dtype=int)


def modal_basis(sp: Spindle, speed_hz: float, pmax: float = 3.0):
    """Real block-diagonal form of the spinning modal rotor: A_m(Omega) = T blkdiag(A_k) T^-1.

    The rotor is first scaled to [w_j eta_j, eta_j'] per flexible mode (rigid-body modes by a
    100 Hz reference), which makes A_m nearly normal (skew 2x2 blocks plus small damping and
    gyroscopic terms); its real Schur form is then split into blocks by SLICOT MB03RD (the
    routine under python-control's ``bdschur``) with the elements of every elementary
    transformation bounded by ``pmax``: eigenvalues that cannot be separated within that bound
    (close whirl frequencies at a crossing speed; the rigid-body cluster at zero, whose
    translations are Jordan blocks at every speed and whose tilt whirls approach it at low
    speed) stay in one block instead of an ill-conditioned split.  On the bench spindle: 40
    blocks of 2 and one of 8 at every speed to 500 Hz, cond(T) <= 1.01 in the scaled
    coordinates.  (bdschur's own search for the largest pmax under a condition bound gives the
    same blocks at 50 times the cost, because the defective cluster never lets it stop early.)
    Returns (T, T^-1, blocks (start, size) list, block-diagonal matrix, cond of the scaled T)."""
    from slycot import mb03rd

    nm = sp.nm
    w = np.tile(sp.w, 2)
    z = np.tile(sp.zeta, 2)
    A = np.zeros((2 * nm, 2 * nm))
    A[:nm, nm:] = np.eye(nm)
    A[nm:, :nm] = -np.diag(w**2)
    A[nm:, nm:] = -np.diag(2 * z * w) - 2 * np.pi * speed_hz * sp.Gm
    s = np.where(w > 0, 1.0 / np.where(w > 0, w, 1.0), 1.0 / (2 * np.pi * 100.0))
    S = np.concatenate([s, np.ones(nm)])
    As = A * (S[None, :] / S[:, None])  # S^-1 A S
    aS, tS = sla.schur(As, output="real")
    Ab, T, bsz, _ = mb03rd(As.shape[0], aS, tS, pmax=pmax)
    starts = np.concatenate([[0], np.cumsum(bsz)[:-1]]).astype(int)
    # the 2x2 blocks first (the kernel propagates them unrolled), then the larger ones
    order = sorted(zip(starts, bsz), key=lambda sb: (sb[1] != 2, sb[0]))
    perm = np.concatenate([np.arange(st, st + b) for st, b in order])
    T, Ab = T[:, perm], Ab[np.ix_(perm, perm)]
    blocks, st = [], 0
    for _, b in order:
        blocks.append((st, int(b)))
        st += int(b)
    Tf = S[:, None] * T
    Ti = np.linalg.solve(T, np.diag(1.0 / S))
    return Tf, Ti, blocks, Ab, float(np.linalg.cond(T))


def modal_table(sp: Spindle, h: float, max_speed_hz: float, step_hz: float = 2.0, pmax: float = 3.0) -> np.ndarray:
    """The spinning rotor in block-diagonal coordinates w = T^-1 [eta; eta'] of A_m(Omega) at each
    speed of the grid of :func:`gyro_table` (:func:`modal_basis`), with the exact ETD
    coefficients per block for a force that varies linearly across the sub-interval:
    w(h) = E w + G u + R u', u = T^-1 [0; I] (modal force), stored for the kernel as R / h and in
    the order of :func:`_kernel_order` (:func:`_modal_layout`).  Exact in exact arithmetic like the
    dense table; per sub-step it costs the block-diagonal products plus the rows of the physical
    displacements the forces need (bearing, touchdown, sensor) and the force map in (bearing,
    touchdown and unbalance forces): O(n) instead of O(n^2).  Cached on the spindle; a table for
    a higher speed serves every lower one, and a new table covers at least the speeds of every
    earlier one (a state left in the coordinates of such a speed stays readable).

    Also kept on disk (:func:`_table_path`, keyed by everything it is computed from): the 251
    eigen-decompositions of the 500 Hz table cost about 2 s CPU in every process that spins, a
    stored table loads in milliseconds, bit for bit the one computed."""
    cache = sp.__dict__.setdefault("_modal_tables", {})
    ng = int(np.ceil(max_speed_hz / step_hz)) + 1
    ng = max([ng] + [n for (_, st, n, _) in cache if st == float(step_hz)])
    for (hh, st, n, cm), tab in cache.items():
        if hh == round(h, 15) and st == float(step_hz) and cm == pmax and n >= ng:
            return tab
    path = _table_path(sp, h, step_hz, ng, pmax)
    if path is not None and path.is_file():
        try:
            with np.load(path) as z:
                table = z["table"]
                sp.__dict__["_modal_cond_max"] = float(z["cond_max"])
            os.utime(path)  # recently used: kept by _prune_tables
            cache[(round(h, 15), float(step_hz), ng, pmax)] = table
            return table
        except (OSError, ValueError, KeyError):  # unreadable (e.g. a torn file): build it again
            pass
    table = _build_modal_table(sp, h, step_hz, ng, pmax)
    cache[(round(h, 15), float(step_hz), ng, pmax)] = table
    if path is not None:
        try:
            tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
            np.savez(tmp, table=table, cond_max=sp.__dict__["_modal_cond_max"])
            os.replace(tmp, path)
            _prune_tables(path.parent)
        except OSError:
            pass
    return table


#: tables kept on disk (~40 MB each at 500 Hz): a zoo of spindles, or edits of this module, would
#: otherwise fill the cache folder without bound
TABLES_KEPT = 8


def _prune_tables(folder) -> None:
    """Delete all but the :data:`TABLES_KEPT` most recently used tables of ``folder`` (a read
    touches its file); a table deleted under a reader is rebuilt by it."""
    files = sorted(folder.glob("modal_table_*.npz"), key=lambda p: p.stat().st_mtime, reverse=True)
    for old in files[TABLES_KEPT:]:
        try:
            old.unlink()
        except OSError:
            pass


def _table_path(sp: Spindle, h: float, step_hz: float, ng: int, pmax: float):
    """Where :func:`modal_table` keeps a table on disk, or None (no writable cache folder).

    The name is the sha256 of everything the table is computed from: the spindle's matrices that
    :func:`modal_basis` and :func:`_build_modal_table` read, the sub-interval, grid and pmax, the
    source of this module and the versions of numpy, scipy and slycot (whose LAPACK and SLICOT
    give the eigen-decompositions): a change of any is a new table, computed afresh.  The folder
    is ``$AMB_CACHE_DIR/modal_tables`` (default ``~/.cache/ambdesign``), as the engine's kernel."""
    import hashlib
    from pathlib import Path

    import scipy
    import slycot

    try:
        folder = Path(os.environ.get("AMB_CACHE_DIR") or Path.home() / ".cache" / "ambdesign") / "modal_tables"
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    hs = hashlib.sha256()
    hs.update(Path(__file__).read_bytes())
    hs.update(repr((np.__version__, scipy.__version__, getattr(slycot, "__version__", "?"), int(sp.nm),
                    float(round(h, 15)).hex(), float(step_hz).hex(), int(ng), float(pmax).hex())).encode())
    for a in (sp.w, sp.zeta, sp.Gm, sp.T, sp.Cb, sp.Cs, sp.Ctd, sp.Cu, sp.f_gravity_modal):
        a = np.ascontiguousarray(np.asarray(a, dtype=float))
        hs.update(repr(a.shape).encode())
        hs.update(a.tobytes())
    return folder / f"modal_table_{hs.hexdigest()[:24]}.npz"


def _build_modal_table(sp: Spindle, h: float, step_hz: float, ng: int, pmax: float) -> np.ndarray:
    """:func:`modal_table`'s computation (one :func:`modal_basis` and batched expm per grid speed),
    in the kernel's order of the block coordinates (:func:`_kernel_order`)."""
    bcache = sp.__dict__.setdefault("_modal_bases", {})
    nm = sp.nm
    n2 = 2 * nm
    bases = []
    for k in range(ng):
        key = (float(step_hz), k, pmax)
        if key not in bcache:
            bcache[key] = modal_basis(sp, step_hz * k, pmax)
        bases.append(bcache[key])
    nrmax = max(sum(b for _, b in B[2] if b != 2) for B in bases)
    sp.__dict__["_modal_cond_max"] = max(B[4] for B in bases)  # reported by the benchmark
    L = _modal_layout(n2, nrmax)
    per = L["_size"][0]
    half = n2 // 2
    out = np.zeros((ng, per))
    Qvw = sp.T @ sp.Cb
    Cs = 1e6 * sp.Cs
    Ctd = sp.Ctd
    Bin = np.hstack([sp.Cb.T @ sp.T.T, Ctd.T, sp.Cu.T])  # nm x 10: bearing v/w, touchdown x/y, unbalance x/y
    for k, (Tf0, Ti0, blocks, Ab, _) in enumerate(bases):
        rec = {key: np.zeros(n) for key, (_, n) in L.items() if key != "_size"}
        pairs = [st for st, b in blocks if b == 2]
        npair = len(pairs)
        rest = [(st, b) for st, b in blocks if b != 2]
        nr = sum(b for _, b in rest)
        rec["np"][0] = npair
        rec["nr"][0] = nr
        PP = rec["PP"].reshape(12, half)
        ER = rec["ER"].reshape(nrmax, nrmax)
        GR = rec["GR"].reshape(nrmax, nrmax)
        RR = rec["RR"].reshape(nrmax, nrmax)
        Xb = {}  # the larger blocks' exponentials by first row
        for b in sorted({b for _, b in blocks}):  # one batched expm per block size
            sts = [st for st, bb in blocks if bb == b]
            M = np.zeros((len(sts), 3 * b, 3 * b))
            for q, st in enumerate(sts):
                M[q, :b, :b] = Ab[st : st + b, st : st + b]
            M[:, :b, b : 2 * b] = np.eye(b)
            M[:, b : 2 * b, 2 * b :] = np.eye(b)
            X = sla.expm(M * h)
            for q, st in enumerate(sts):
                if b == 2:  # [E, G, R / h] of the block, both rows, by kind
                    PP[:, pairs.index(st)] = np.hstack([X[q, :2, :2], X[q, :2, 2:4], X[q, :2, 4:6] / h]).ravel()
                else:
                    Xb[st] = X[q]
        ro = 0  # the larger blocks in their order, dense among the remaining rows, transposed
        for st, b in rest:
            ER[ro : ro + b, ro : ro + b] = Xb[st][:b, :b].T
            GR[ro : ro + b, ro : ro + b] = Xb[st][:b, b : 2 * b].T
            RR[ro : ro + b, ro : ro + b] = Xb[st][:b, 2 * b :].T / h
            ro += b
        perm = _kernel_order(blocks)
        Tf, Ti = Tf0[:, perm], Ti0[perm, :]
        rec["Y"][:] = np.vstack([Qvw @ Tf[:nm], Ctd @ Tf[:nm], Cs @ Tf[:nm]]).ravel()
        rec["V"][:] = (Ctd @ Tf[nm:]).ravel()
        rec["W"][:] = (Ti[:, nm:] @ Bin).T.ravel()
        rec["c"][:] = Ti[:, nm:] @ sp.f_gravity_modal
        rec["T"][:] = Tf.ravel()
        rec["Ti"][:] = Ti.ravel()
        for key, (o, n) in L.items():
            if key != "_size":
                out[k, o : o + n] = rec[key]
    return np.concatenate([[step_hz, ng, nrmax, per], out.ravel()])


def physical_state(sp: Spindle, x: np.ndarray, step_hz: float = 2.0, pmax: float = 3.0) -> np.ndarray:
    """The state with the rotor in modal coordinates [eta, eta'] and the force memory as modal
    force, whatever coordinates the modal path left it in (a run that ends spinning leaves the
    rotor in the block coordinates of its last grid speed; :func:`n_state`)."""
    x = np.asarray(x, float).copy()
    nm = sp.nm
    tg = 5 * nm + 13
    tag = int(round(x[tg]))
    if tag == 0:
        return x
    key = (float(step_hz), tag - 1, pmax)
    bases = sp.__dict__.get("_modal_bases", {})
    B = bases[key] if key in bases else modal_basis(sp, step_hz * (tag - 1), pmax)
    Tf = B[0][:, _kernel_order(B[2])]  # the table's order of the block coordinates
    ez = 3 * nm + 13
    x[: 2 * nm] = Tf @ x[: 2 * nm]
    x[2 * nm + 12 : 3 * nm + 12] = (Tf @ x[ez : ez + 2 * nm])[nm:]
    x[ez : ez + 2 * nm] = 0.0
    x[tg] = 0.0
    return x


def pack(sp: Spindle, dt: float, substeps: int, max_speed_hz: float = 0.0,
         gyro: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Pack the spindle into (float params, int header) for :func:`spindle_output` and
    :func:`spindle_update`.  With ``max_speed_hz`` > 0 the spinning rotor's propagators are
    packed too and used whenever it spins: ``gyro`` "modal" (:func:`modal_table`) or "dense"
    (:func:`gyro_table`, the former path); default :data:`GYRO_PATH`."""
    gyro = GYRO_PATH if gyro is None else gyro
    if gyro not in _GYRO_CODES:
        raise ValueError(f"gyro must be one of {sorted(_GYRO_CODES)}, not {gyro!r}")
    h = dt / substeps
    nm = sp.nm
    w = np.tile(sp.w, 2)
    z = np.tile(sp.zeta, 2)  # per mode, both planes (rigid-body modes carry zero)
    P = np.zeros((nm, 8))  # a11 a12 a21 a22, constant-force g1 g2, force-slope r1 r2 per mode
    for j in range(nm):
        Am = np.array([[0.0, 1.0], [-w[j] ** 2, -2 * z[j] * w[j]]])
        P[j] = _mode_coeffs(Am, h)
    sens = _mode_coeffs(np.array([[-sp.sens_w]]), h, b=np.array([sp.sens_w]))
    arrays = {
        "P": P.ravel(),
        "Qvw": (sp.T @ sp.Cb).ravel(),  # 4 x nm: bearing displacement along v/w
        "Bvw": (sp.Cb.T @ sp.T.T).ravel(),  # nm x 4: modal force of v/w bearing forces
        "Ctd": sp.Ctd.ravel(),  # 4 x nm  (x1 y1 x2 y2 at the touchdown bearings)
        "Btd": sp.Ctd.T.ravel(),  # nm x 4
        "Cs": (1e6 * sp.Cs).ravel(),  # 4 x nm, um
        "Bu": sp.Cu.T.ravel(),  # nm x 2
        "Gm": sp.Gm.ravel(),  # nm x nm
        "fg": sp.f_gravity_modal,
        "km": sp.km,
        "i0": sp.i0,
        "g0": sp.g0,
        "GT": gyro_table(sp, h, max_speed_hz) if max_speed_hz > 0 and gyro == "dense" else np.zeros(2),
        "MT": modal_table(sp, h, max_speed_hz) if max_speed_hz > 0 and gyro == "modal" else np.zeros(4),
        "H": housing_coeffs(sp, h),
        # the standstill kernel's layouts (_update_still): per mode the 12 row coefficients its one
        # pass over the modes needs (bearing v/w, touchdown x1 y1 x2 y2, sensor), contiguous; the
        # force map and the per-mode propagators column by column (contiguous across modes)
        "SS": np.hstack([(sp.T @ sp.Cb).T, sp.Ctd.T, (1e6 * sp.Cs).T]).ravel(),
        "FT": np.concatenate([sp.f_gravity_modal, sp.Cu.ravel(), (sp.Cb.T @ sp.T.T).T.ravel(), sp.Ctd.ravel()]),
        "PT": P.T.ravel(),
    }
    scal = dict(
        h=h, n_sub=substeps, amp_a=np.exp(-sp.amp_w * h), amp_k=sp.amp_k, u_lim=sp.u_lim,
        i_lim=sp.i_lim, sens_a=sens[0], sens_g=sens[1], sens_r=sens[2], clearance=sp.clearance_m, kc=sp.kc, dc=sp.dc,
        unb_me=sp.unb_me, unb_phase=sp.unb_phase, unb_h2=sp.unb_h2, runout=sp.runout_m,
        runout_phase=sp.runout_phase, runout_h2=sp.runout_h2, nm=nm, gyro_path=_GYRO_CODES[gyro],
    )
    f = [np.array([scal[k] for k in _SCALARS], dtype=float)]
    hdr = [len(_SCALARS)]
    off = len(_SCALARS)
    for k in ["P", "Qvw", "Bvw", "Ctd", "Btd", "Cs", "Bu", "Gm", "fg", "km", "i0", "g0", "GT", "MT", "H", "SS", "FT",
              "PT"]:
        hdr.append(off)
        f.append(np.asarray(arrays[k], dtype=float))
        off += arrays[k].size
    return np.concatenate(f), np.array(hdr, dtype=np.int64)


def n_state(sp: Spindle) -> int:
    """State: [eta (nm), eta' (nm), i (4), ys (4), u_prev (4)] (the physical state, ordered as
    the linear plant's), then the integrator's memory [modal force of the last sub-interval
    (nm), valid flag], then the modal path's [force memory in block coordinates (2 nm), tag].
    Tag 0: the rotor entries are eta, eta'.  Tag k + 1: they (and the force memory) are in the
    block coordinates of grid speed k of :func:`modal_table` (a run that ends spinning leaves
    them so; the next run converts them when its speed differs, :func:`physical_state` on
    request).  Last the housing (:func:`housing_offset`; zeros when the spindle has none):
    [q, q'] of the x plane and of the y plane (4 each), its generalised force of the last
    sub-interval (x: force, moment; y: force, moment), the accelerometer (x, y; m/s^2)."""
    return 5 * sp.nm + 28


def housing_offset(sp: Spindle) -> int:
    """Index of the housing's first entry in the state (:func:`n_state`)."""
    return 5 * sp.nm + 14


def housing_coeffs(sp: Spindle, h: float) -> np.ndarray:
    """The housing's record for the kernel: [present, z_a - z_c, Phi (4x4), Gamma0 (4x2),
    Gamma1 (4x2), force map (4x8)], or [0] without a housing.

    Per plane, over a sub-interval h under a generalised force varying linearly in time
    (g0 + g1 t, the rotor's ETD-AB2 extrapolation): [q, q'](h) = Phi [q, q'] + Gamma0 g0 +
    Gamma1 g1, exact (:func:`_mode_coeffs`' augmented exponential of
    :meth:`Housing.state_space`).  The force map takes [bearing forces on the rotor along v/w
    (4), touchdown forces on the rotor x1 y1 x2 y2 (4)] to the housing's generalised forces
    [F_x, M_x, F_y, M_y]: the reactions (opposite sign) at the bearings and touchdown bearings."""
    hs = sp.housing
    if hs is None:
        return np.zeros(1)
    A, B = hs.state_space()
    M = np.zeros((8, 8))
    M[:4, :4] = A
    M[:4, 4:6] = B
    M[4:6, 6:8] = np.eye(2)
    E = sla.expm(M * h)
    R = sp.T[:2, :2]  # v/w components from x/y: f_xy = R^T f_vw
    Hin = np.zeros((4, 8))
    for b, node in enumerate(sp.bearing_nodes):
        lev = hs.lever(float(sp.fe.z[node]))
        for p in range(2):  # plane x (p = 0) and y (p = 1)
            Hin[2 * p : 2 * p + 2, 2 * b] = -lev * R[0, p]  # f_p from f_v
            Hin[2 * p : 2 * p + 2, 2 * b + 1] = -lev * R[1, p]  # f_p from f_w
    for e, node in enumerate(sp.td_nodes):
        lev = hs.lever(float(sp.fe.z[node]))
        for p in range(2):
            Hin[2 * p : 2 * p + 2, 4 + 2 * e + p] = -lev
    return np.concatenate([[1.0, hs.accelerometer_m - hs.centre_m], E[:4, :4].ravel(), E[:4, 4:6].ravel(),
                           E[:4, 6:8].ravel(), Hin.ravel()])


def initial_state(sp: Spindle, y_offset_m: float = 0.0) -> np.ndarray:
    """Rotor translated rigidly by ``y_offset_m`` along y (e.g. -clearance: resting on the
    touchdown bearings), at rest, amplifiers off."""
    x = np.zeros(n_state(sp))
    if y_offset_m:
        m = sp.n_modes
        # rigid translation along y in modal coordinates: least squares on all translational DOFs
        t = np.zeros(sp.fe.Mp.shape[0])
        t[0::2] = y_offset_m
        eta_y = sp.phi.T @ sp.fe.Mp @ t  # M-orthonormal modes: eta = Phi^T M q
        x[m : 2 * m] = eta_y
    nm = sp.nm
    x[2 * nm + 4 : 2 * nm + 8] = 1e6 * sp.Cs @ x[:nm]  # sensor low-pass at rest reads the position
    return x


@njit(cache=True, inline="always")
def _amplifier(i_prev, u_cmd, amp_a, amp_k, u_lim, i_lim):
    """One sample of a coil's current amplifier: the held command saturated at +-u_lim (V), the
    first-order current loop i+ = a i + (1 - a) k u, saturated at +-i_lim (A)."""
    uc = u_cmd
    if uc > u_lim:
        uc = u_lim
    elif uc < -u_lim:
        uc = -u_lim
    ia = amp_a * i_prev + (1.0 - amp_a) * amp_k * uc
    if ia > i_lim:
        ia = i_lim
    elif ia < -i_lim:
        ia = -i_lim
    return ia


@njit(cache=True)
def _mt(f, hdr):
    """Modal table header: (grid step, grid count, most rows outside the 2x2 blocks, record size,
    first record)."""
    mt0 = hdr[14]
    return f[mt0], int(f[mt0 + 1]), int(f[mt0 + 2]), int(f[mt0 + 3]), mt0 + 4


@njit(cache=True)
def _mt_offsets(n2, nrmax):
    """Offsets inside one modal_table record (:func:`_modal_layout`): PP, ER, GR, RR, Y, V, W, c,
    T, Ti (the block counts are the record's first two entries)."""
    oPP = 2
    oER = oPP + 12 * (n2 // 2)
    oGR = oER + nrmax * nrmax
    oRR = oGR + nrmax * nrmax
    oY = oRR + nrmax * nrmax
    oV = oY + 12 * n2
    oW = oV + 4 * n2
    oc = oW + 10 * n2
    oT = oc + n2
    oTi = oT + n2 * n2
    return oPP, oER, oGR, oRR, oY, oV, oW, oc, oT, oTi


@njit(cache=True, fastmath=False)
def _convert(f, hdr, x, gi_new):
    """Bring the rotor entries and the force memory of ``x`` into the block coordinates of grid
    speed ``gi_new`` of the modal table (-1: physical eta, eta' and modal force).  Dense, but
    only when the grid speed changes or the rotor stops.  A state in the coordinates of a speed
    this table does not hold cannot be read: its rotor entries become NaN."""
    nm = int(f[16])
    n2 = 2 * nm
    fo = 2 * nm + 12
    ez = 3 * nm + 13
    tg = 5 * nm + 13
    tag = int(x[tg] + 0.5)
    if tag == gi_new + 1:
        return
    _, ng, nrmax, per, r0 = _mt(f, hdr)
    oT, oTi = _mt_offsets(n2, nrmax)[8:]
    tmp = np.empty(n2)
    fz = np.empty(n2)
    if tag > 0:
        if tag - 1 >= ng:
            for r in range(n2):
                x[r] = np.nan
            x[tg] = 0.0
            return
        b = r0 + (tag - 1) * per + oT
        for r in range(n2):
            a1 = 0.0
            a2 = 0.0
            for c in range(n2):
                a1 += f[b + r * n2 + c] * x[c]
                a2 += f[b + r * n2 + c] * x[ez + c]
            tmp[r] = a1
            fz[r] = a2
        for r in range(n2):
            x[r] = tmp[r]
            x[ez + r] = 0.0
        for j in range(nm):
            x[fo + j] = fz[nm + j]
        x[tg] = 0.0
    if gi_new >= 0:
        b = r0 + gi_new * per + oTi
        for r in range(n2):
            a1 = 0.0
            a2 = 0.0
            for c in range(n2):
                a1 += f[b + r * n2 + c] * x[c]
            for c in range(nm):
                a2 += f[b + r * n2 + nm + c] * x[fo + c]
            tmp[r] = a1
            fz[r] = a2
        for r in range(n2):
            x[r] = tmp[r]
            x[ez + r] = fz[r]
        x[tg] = gi_new + 1.0


@njit(cache=True, inline="always")
def _housing_substep(f, hb, x, ho, fb, f_ext, ftd, h, have_prev):
    """One sub-interval of the housing (record at ``hb`` of :func:`housing_coeffs`, state at
    ``ho``) under the reactions of the bearing forces ``fb`` (less the external force
    ``f_ext``, which does not come from the housing) and the touchdown forces ``ftd`` at its
    start, extrapolated linearly from the last sub-interval's (ETD-AB2, as the rotor).  Reads
    the rotor's forces only: the rotor is not touched (one-way coupling)."""
    for p in range(2):
        r0 = hb + 34 + 16 * p  # rows F, M of this plane in the force map (8 columns each)
        gF = 0.0
        gM = 0.0
        for c in range(4):
            fm = fb[c] - f_ext[c]
            gF += f[r0 + c] * fm
            gM += f[r0 + 8 + c] * fm
        for c in range(4):
            gF += f[r0 + 4 + c] * ftd[c]
            gM += f[r0 + 12 + c] * ftd[c]
        o = ho + 4 * p
        m = ho + 8 + 2 * p
        sF = (gF - x[m]) / h if have_prev else 0.0
        sM = (gM - x[m + 1]) / h if have_prev else 0.0
        q0 = x[o]
        q1 = x[o + 1]
        v0 = x[o + 2]
        v1 = x[o + 3]
        for i in range(4):
            pr = hb + 2 + 4 * i
            gr = hb + 18 + 2 * i
            rr = hb + 26 + 2 * i
            x[o + i] = (f[pr] * q0 + f[pr + 1] * q1 + f[pr + 2] * v0 + f[pr + 3] * v1 + f[gr] * gF + f[gr + 1] * gM
                        + f[rr] * sF + f[rr + 1] * sM)
        x[m] = gF
        x[m + 1] = gM


@njit(cache=True, inline="always")
def _housing_velocity(f, hb, x, ho, p):
    """Housing velocity at the accelerometer in plane ``p`` (0: x, 1: y), m/s."""
    return x[ho + 4 * p + 2] + f[hb + 1] * x[ho + 4 * p + 3]


@njit(cache=True)
def housing_output(f, hdr, x, acc):
    """The accelerometer on the housing (x, y; m/s^2): the mean acceleration over the last
    sample (an averaging ADC), zero without a housing."""
    nm = int(f[16])
    if f[hdr[15]] > 0.5:
        acc[0] = x[5 * nm + 26]
        acc[1] = x[5 * nm + 27]
    else:
        acc[0] = 0.0
        acc[1] = 0.0


@njit(cache=True, fastmath=False)
def spindle_output(f, hdr, x, noise, angle, y, cur, gap):
    """y(k) = ys + runout(angle) + noise (um); also coil control currents and the radial
    displacement at the two touchdown bearings (um)."""
    nm = int(f[16])
    Ctd = f[hdr[4] : hdr[4] + 4 * nm]
    ro = f[13] * 1e6
    ph = f[14]
    h2 = f[15]
    for k in range(4):
        y[k] = x[2 * nm + 4 + k] + noise[k]
        cur[k] = x[2 * nm + k]
    for e in range(2):  # runout at the two sensor planes; the rear a quarter turn later
        a1 = angle + ph + e * 0.5 * np.pi
        a2 = 2.0 * (angle + ph) + e * 0.5 * np.pi
        y[2 * e] += ro * (np.cos(a1) + h2 * np.cos(a2))
        y[2 * e + 1] += ro * (np.sin(a1) + h2 * np.sin(a2))
    tag = int(x[5 * nm + 13] + 0.5)
    if tag > 0:  # rotor in block coordinates (modal path): the touchdown rows of its record
        n2 = 2 * nm
        _, ng, nrmax, per, r0 = _mt(f, hdr)
        if tag - 1 >= ng:
            gap[0] = np.nan
            gap[1] = np.nan
            return
        oY = _mt_offsets(n2, nrmax)[4]
        b = r0 + (tag - 1) * per + oY
        Yx1 = f[b + 4 * n2 : b + 5 * n2]
        Yy1 = f[b + 5 * n2 : b + 6 * n2]
        Yx2 = f[b + 6 * n2 : b + 7 * n2]
        Yy2 = f[b + 7 * n2 : b + 8 * n2]
        px1 = 0.0
        py1 = 0.0
        px2 = 0.0
        py2 = 0.0
        for j in range(n2):  # both bearings in one pass: four independent sums, each in row order
            xj = x[j]
            px1 += Yx1[j] * xj
            py1 += Yy1[j] * xj
            px2 += Yx2[j] * xj
            py2 += Yy2[j] * xj
        gap[0] = 1e6 * np.sqrt(px1 * px1 + py1 * py1)
        gap[1] = 1e6 * np.sqrt(px2 * px2 + py2 * py2)
        return
    for e in range(2):
        px = 0.0
        py = 0.0
        for j in range(nm):
            px += Ctd[(2 * e) * nm + j] * x[j]
            py += Ctd[(2 * e + 1) * nm + j] * x[j]
        gap[e] = 1e6 * np.sqrt(px * px + py * py)


@njit(cache=True, fastmath=False, error_model="numpy")
def _update_modal(f, hdr, x, f_ext, om, angle, gi, buf):
    """One sample of the spinning rotor in the block coordinates of grid speed ``gi`` (x already
    converted): the same forces and ETD-AB2 as the dense path, with the rotor propagated block
    by block and only the rows and columns the forces need formed.

    Arranged so that LLVM vectorises every per-row loop (issue 19): the block coordinates are
    stored first coordinates of the 2x2 blocks, then their second coordinates, then the larger
    blocks (:func:`_kernel_order`), and every loop indexes contiguous slices by its own loop
    variable only (numba emits a negative-index fix-up, which stops vectorisation, for any
    computed index such as ``2 * k + 1``); the 2x2 coefficients are stored by kind, contiguous
    across the blocks, the larger blocks as one small dense matrix stored by column, and R
    divided by h (the table's), so the slope term is R/h times the force's increment instead of
    R times the increment divided by h.  ``error_model="numpy"`` drops numba's division-by-zero
    branches (every divisor here is positive).  Each row is summed in the order of the layout
    before (adc2b6b) except that the slope's division moved into the table and the dgemv of the
    physical rows sums its (permuted) columns in another order: results move by rounding only
    (7.8e-15 relative over a 1 s closed loop at 500 Hz).  No fastmath: no reassociation or
    contraction of any sum the code writes.  Per sub-step (ETD-AB2, thesis sec. 2.2's plant
    with the gyroscopic term): w(h) = E w + G u + (R / h) (u - u_prev), u the modal force in
    block coordinates."""
    h = f[0]
    n_sub = int(f[1])
    amp_a = f[2]
    amp_k = f[3]
    u_lim = f[4]
    i_lim = f[5]
    sens_a = f[6]
    clr = f[7]
    kc = f[8]
    dc = f[9]
    me = f[10]
    uph = f[11]
    uh2 = f[12]
    nm = int(f[16])
    sens_g = f[17]
    sens_r = f[18]
    n2 = 2 * nm
    half = n2 // 2
    km = f[hdr[10] : hdr[10] + 4]
    i0 = f[hdr[11] : hdr[11] + 4]
    g0 = f[hdr[12] : hdr[12] + 4]
    _, ng, nrmax, per, r0 = _mt(f, hdr)
    oPP, oER, oGR, oRR, oY, oV, oW, oc, oT, oTi = _mt_offsets(n2, nrmax)
    base = r0 + gi * per
    npair = int(f[base])
    nr = int(f[base + 1])
    p2 = 2 * npair
    PP = f[base + oPP : base + oPP + 12 * half]
    # the 2x2 blocks' coefficients by kind: E, G, R of the first rows, then of the second rows
    Ea0 = PP[0:npair]
    Ea1 = PP[half : half + npair]
    Ga0 = PP[2 * half : 2 * half + npair]
    Ga1 = PP[3 * half : 3 * half + npair]
    Ra0 = PP[4 * half : 4 * half + npair]
    Ra1 = PP[5 * half : 5 * half + npair]
    Eb0 = PP[6 * half : 6 * half + npair]
    Eb1 = PP[7 * half : 7 * half + npair]
    Gb0 = PP[8 * half : 8 * half + npair]
    Gb1 = PP[9 * half : 9 * half + npair]
    Rb0 = PP[10 * half : 10 * half + npair]
    Rb1 = PP[11 * half : 11 * half + npair]
    ER = f[base + oER : base + oER + nrmax * nrmax].reshape((nrmax, nrmax))
    GR = f[base + oGR : base + oGR + nrmax * nrmax].reshape((nrmax, nrmax))
    RR = f[base + oRR : base + oRR + nrmax * nrmax].reshape((nrmax, nrmax))
    Y = f[base + oY : base + oY + 12 * n2]
    Y2 = Y.reshape((12, n2))
    Ys = Y[8 * n2 : 12 * n2].reshape((4, n2))  # the sensor rows (contiguous: BLAS without a copy)
    V = f[base + oV : base + oV + 4 * n2].reshape((4, n2))
    W = f[base + oW : base + oW + 10 * n2]
    # the force map in, one contiguous column per force (bearing v/w, touchdown x/y, unbalance x/y)
    W0 = W[0:n2]
    W1 = W[n2 : 2 * n2]
    W2 = W[2 * n2 : 3 * n2]
    W3 = W[3 * n2 : 4 * n2]
    W4 = W[4 * n2 : 5 * n2]
    W5 = W[5 * n2 : 6 * n2]
    W6 = W[6 * n2 : 7 * n2]
    W7 = W[7 * n2 : 8 * n2]
    W8 = W[8 * n2 : 9 * n2]
    W9 = W[9 * n2 : 10 * n2]
    cz = f[base + oc : base + oc + n2]
    fo = 2 * nm + 12
    ez = 3 * nm + 13
    io = 2 * nm
    so = 2 * nm + 4
    uo = 2 * nm + 8
    have_prev = x[fo + nm] > 0.5
    # every scratch vector in the caller's buffer (scratch_size): no allocation per sample
    uz = buf[:n2]
    sl = buf[n2 : 2 * n2]
    wn = buf[2 * n2 : 3 * n2]
    fb = buf[3 * n2 : 3 * n2 + 4]
    ftd = buf[3 * n2 + 4 : 3 * n2 + 8]
    qs = buf[3 * n2 + 8 : 3 * n2 + 12]
    yr = buf[3 * n2 + 12 : 3 * n2 + 24]  # bearing v/w (4), touchdown x/y (4), sensor (4) displacements
    ys = yr[8:12]
    xr = x[:n2]  # the rotor in block coordinates
    xz = x[ez : ez + n2]  # the modal force of the last sub-interval, in block coordinates
    # the same vectors split by kind of row: first and second rows of the 2x2 blocks, the rest
    xa = xr[0:npair]
    xb = xr[npair:p2]
    xc = xr[p2:n2]
    za = xz[0:npair]
    zb = xz[npair:p2]
    zc = xz[p2:n2]
    ua = uz[0:npair]
    ub = uz[npair:p2]
    uc = uz[p2:n2]
    dn = sl[0:nr]  # the larger blocks' force increments
    for s in range(n_sub + 1):
        # every row the forces and the sensor need: one small BLAS dgemv (vectorised; numba leaves
        # the plain dot-product loops scalar without fastmath)
        if s < n_sub:
            np.dot(Y2, xr, yr)
        else:  # after the last sub-interval only the sensor rows
            np.dot(Ys, xr, ys)
        if s > 0:  # the sensor low-pass of the sub-interval just done (input: first-order hold)
            for a in range(4):
                x[so + a] = sens_a * x[so + a] + sens_g * qs[a] + sens_r * (yr[8 + a] - qs[a]) / h
        if s == n_sub:
            break
        for a in range(4):
            qs[a] = yr[8 + a]
        th = angle + om * h * s
        for a in range(4):
            q = yr[a]
            ia = x[io + a]
            gp = g0[a] - q
            gm = g0[a] + q
            if gp < 1e-6 * g0[a]:
                gp = 1e-6 * g0[a]
            if gm < 1e-6 * g0[a]:
                gm = 1e-6 * g0[a]
            ip = i0[a] + ia
            imn = i0[a] - ia
            fb[a] = km[a] * (ip * ip / (gp * gp) - imn * imn / (gm * gm)) + f_ext[a]
        contact = False
        for e in range(2):
            px = yr[4 + 2 * e]
            py = yr[5 + 2 * e]
            r = np.sqrt(px * px + py * py)
            ftd[2 * e] = 0.0
            ftd[2 * e + 1] = 0.0
            if r > clr:
                vx = 0.0
                vy = 0.0
                Vx = V[2 * e]
                Vy = V[2 * e + 1]
                for j in range(n2):  # velocities only in contact
                    vx += Vx[j] * xr[j]
                    vy += Vy[j] * xr[j]
                rd = (px * vx + py * vy) / r
                fr = kc * (r - clr) + (dc * rd if rd > 0.0 else 0.1 * dc * rd)
                if fr < 0.0:
                    fr = 0.0
                ftd[2 * e] = -fr * px / r
                ftd[2 * e + 1] = -fr * py / r
                contact = True
        if f[hdr[15]] > 0.5:  # the housing, driven by the reactions (one way)
            _housing_substep(f, hdr[15], x, 5 * nm + 14, fb, f_ext, ftd, h, have_prev)
        fu0 = me * om * om
        c1 = np.cos(th + uph)
        s1 = np.sin(th + uph)
        c2 = c1 * c1 - s1 * s1  # double angle: two fewer transcendental calls per sub-step
        s2 = 2.0 * s1 * c1
        fux = fu0 * (c1 + uh2 * c2)
        fuy = fu0 * (s1 + uh2 * s2)
        # the modal force in block coordinates (ETD-AB2 as the other paths: its slope is the
        # increment over the last sub-interval, divided by h in the table's R)
        fb0 = fb[0]
        fb1 = fb[1]
        fb2 = fb[2]
        fb3 = fb[3]
        for r in range(n2):
            uz[r] = cz[r] + W0[r] * fb0 + W1[r] * fb1 + W2[r] * fb2 + W3[r] * fb3 + W8[r] * fux + W9[r] * fuy
        if contact:
            t0 = ftd[0]
            t1 = ftd[1]
            t2 = ftd[2]
            t3 = ftd[3]
            for r in range(n2):
                uz[r] += W4[r] * t0 + W5[r] * t1 + W6[r] * t2 + W7[r] * t3
        if not have_prev:  # the first sub-interval of a run: no slope (an increment of exactly 0)
            for r in range(n2):
                xz[r] = uz[r]
        # the 2x2 blocks, in place: row one and row two of every block, contiguous across blocks
        for k in range(npair):
            w0 = xa[k]
            w1 = xb[k]
            u0 = ua[k]
            u1 = ub[k]
            d0 = u0 - za[k]
            d1 = u1 - zb[k]
            xa[k] = Ea0[k] * w0 + Ea1[k] * w1 + Ga0[k] * u0 + Ga1[k] * u1 + Ra0[k] * d0 + Ra1[k] * d1
            xb[k] = Eb0[k] * w0 + Eb1[k] * w1 + Gb0[k] * u0 + Gb1[k] * u1 + Rb0[k] * d0 + Rb1[k] * d1
        # the larger blocks: one small dense (block-diagonal) product, column by column, each row
        # summed over the columns in order (the zeros of the other blocks change no sum)
        for i in range(nr):
            wn[i] = 0.0
            dn[i] = uc[i] - zc[i]
        for c in range(nr):
            xcc = xc[c]
            ucc = uc[c]
            dcc = dn[c]
            Ec = ER[c]
            Gc = GR[c]
            Rc = RR[c]
            for i in range(nr):
                wn[i] += Ec[i] * xcc + Gc[i] * ucc + Rc[i] * dcc
        for i in range(nr):
            xc[i] = wn[i]
        for r in range(n2):  # the memory becomes this sub-interval's force
            xz[r] = uz[r]
        have_prev = True
        x[fo + nm] = 1.0
        for a in range(4):
            x[io + a] = _amplifier(x[io + a], x[uo + a], amp_a, amp_k, u_lim, i_lim)


@njit(cache=True)
def scratch_size(f):
    """Length of the scratch buffer :func:`spindle_update` takes (``buf``): the largest the
    standstill, modal and per-mode paths need for the packed spindle ``f`` (1 for an empty pack)."""
    if f.shape[0] <= 16:
        return 1
    nm = int(f[16])
    return 12 * nm + 32


@njit(cache=True, fastmath=False)
def _update_still(f, hdr, x, f_ext, om, angle, buf):
    """One sample of the rotor at standstill (``om`` == 0, no gyroscopic term): the same forces,
    ETD-AB2 and rounding as the per-mode path of :func:`spindle_update`, arranged for speed.

    Every physical displacement a sub-step needs (bearing v/w 4, touchdown positions and
    velocities 8, sensor 4) is formed in one pass over the modes with sixteen independent sums,
    each in mode order as before (so bit for bit), from coefficients contiguous per mode; the
    sensor rows after a sub-interval are those before the next (the rotor does not change in
    between), so they are formed once, not twice; the unbalance angle is constant at standstill,
    so its sines and cosines are taken once per sample; the force map and the propagators are
    read column by column (contiguous across modes).  Scratch in ``buf`` (no allocation)."""
    h = f[0]
    n_sub = int(f[1])
    amp_a = f[2]
    amp_k = f[3]
    u_lim = f[4]
    i_lim = f[5]
    sens_a = f[6]
    clr = f[7]
    kc = f[8]
    dc = f[9]
    me = f[10]
    uph = f[11]
    uh2 = f[12]
    nm = int(f[16])
    sens_g = f[17]
    sens_r = f[18]
    fo = 2 * nm + 12
    io = 2 * nm
    so = 2 * nm + 4
    uo = 2 * nm + 8
    have_prev = x[fo + nm] > 0.5
    km = f[hdr[10] : hdr[10] + 4]
    i0 = f[hdr[11] : hdr[11] + 4]
    g0 = f[hdr[12] : hdr[12] + 4]
    hb = hdr[15]
    has_h = f[hb] > 0.5
    ho = 5 * nm + 14
    SS = f[hdr[16] : hdr[16] + 12 * nm]
    ft = hdr[17]
    fg = f[ft : ft + nm]
    Bu0 = f[ft + nm : ft + 2 * nm]
    Bu1 = f[ft + 2 * nm : ft + 3 * nm]
    Bv0 = f[ft + 3 * nm : ft + 4 * nm]
    Bv1 = f[ft + 4 * nm : ft + 5 * nm]
    Bv2 = f[ft + 5 * nm : ft + 6 * nm]
    Bv3 = f[ft + 6 * nm : ft + 7 * nm]
    Bt0 = f[ft + 7 * nm : ft + 8 * nm]
    Bt1 = f[ft + 8 * nm : ft + 9 * nm]
    Bt2 = f[ft + 9 * nm : ft + 10 * nm]
    Bt3 = f[ft + 10 * nm : ft + 11 * nm]
    pt = hdr[18]
    P0 = f[pt : pt + nm]
    P1 = f[pt + nm : pt + 2 * nm]
    P2 = f[pt + 2 * nm : pt + 3 * nm]
    P3 = f[pt + 3 * nm : pt + 4 * nm]
    P4 = f[pt + 4 * nm : pt + 5 * nm]
    P5 = f[pt + 5 * nm : pt + 6 * nm]
    P6 = f[pt + 6 * nm : pt + 7 * nm]
    P7 = f[pt + 7 * nm : pt + 8 * nm]
    fm = buf[:nm]
    sl = buf[nm : 2 * nm]
    fb = buf[2 * nm : 2 * nm + 4]
    ftd = buf[2 * nm + 4 : 2 * nm + 8]
    qs = buf[2 * nm + 8 : 2 * nm + 12]
    xe = x[:nm]
    xv = x[nm : 2 * nm]
    xf = x[fo : fo + nm]
    # unbalance: the angle does not advance at standstill (om h s is a zero of om's sign)
    th = angle + om * h * 0
    fu0 = me * om * om
    c1 = np.cos(th + uph)
    s1 = np.sin(th + uph)
    c2 = np.cos(2.0 * (th + uph))
    s2 = np.sin(2.0 * (th + uph))
    fux = fu0 * (c1 + uh2 * c2)
    fuy = fu0 * (s1 + uh2 * s2)
    for s in range(n_sub + 1):
        q0 = 0.0
        q1 = 0.0
        q2 = 0.0
        q3 = 0.0
        p0 = 0.0
        p1 = 0.0
        p2 = 0.0
        p3 = 0.0
        v0 = 0.0
        v1 = 0.0
        v2 = 0.0
        v3 = 0.0
        y0 = 0.0
        y1 = 0.0
        y2 = 0.0
        y3 = 0.0
        if s < n_sub:
            for j in range(nm):  # sixteen independent sums, each in mode order
                c = 12 * j
                xj = xe[j]
                vj = xv[j]
                q0 += SS[c] * xj
                q1 += SS[c + 1] * xj
                q2 += SS[c + 2] * xj
                q3 += SS[c + 3] * xj
                p0 += SS[c + 4] * xj
                p1 += SS[c + 5] * xj
                p2 += SS[c + 6] * xj
                p3 += SS[c + 7] * xj
                v0 += SS[c + 4] * vj
                v1 += SS[c + 5] * vj
                v2 += SS[c + 6] * vj
                v3 += SS[c + 7] * vj
                y0 += SS[c + 8] * xj
                y1 += SS[c + 9] * xj
                y2 += SS[c + 10] * xj
                y3 += SS[c + 11] * xj
        else:  # after the last sub-interval only the sensor rows
            for j in range(nm):
                c = 12 * j
                xj = xe[j]
                y0 += SS[c + 8] * xj
                y1 += SS[c + 9] * xj
                y2 += SS[c + 10] * xj
                y3 += SS[c + 11] * xj
        if s > 0:  # the sensor low-pass of the sub-interval just done (input: first-order hold)
            x[so] = sens_a * x[so] + sens_g * qs[0] + sens_r * (y0 - qs[0]) / h
            x[so + 1] = sens_a * x[so + 1] + sens_g * qs[1] + sens_r * (y1 - qs[1]) / h
            x[so + 2] = sens_a * x[so + 2] + sens_g * qs[2] + sens_r * (y2 - qs[2]) / h
            x[so + 3] = sens_a * x[so + 3] + sens_g * qs[3] + sens_r * (y3 - qs[3]) / h
        if s == n_sub:
            break
        qs[0] = y0
        qs[1] = y1
        qs[2] = y2
        qs[3] = y3
        # reluctance force along each actuator axis, plus the external force
        for a in range(4):
            q = q0 if a == 0 else (q1 if a == 1 else (q2 if a == 2 else q3))
            ia = x[io + a]
            gp = g0[a] - q
            gm = g0[a] + q
            if gp < 1e-6 * g0[a]:
                gp = 1e-6 * g0[a]
            if gm < 1e-6 * g0[a]:
                gm = 1e-6 * g0[a]
            ip = i0[a] + ia
            imn = i0[a] - ia
            fb[a] = km[a] * (ip * ip / (gp * gp) - imn * imn / (gm * gm)) + f_ext[a]
        # touchdown contact (radial spring-damper beyond the clearance)
        for e in range(2):
            px = p0 if e == 0 else p2
            py = p1 if e == 0 else p3
            vx = v0 if e == 0 else v2
            vy = v1 if e == 0 else v3
            r = np.sqrt(px * px + py * py)
            ftd[2 * e] = 0.0
            ftd[2 * e + 1] = 0.0
            if r > clr:
                rd = (px * vx + py * vy) / r
                fr = kc * (r - clr) + (dc * rd if rd > 0.0 else 0.1 * dc * rd)
                if fr < 0.0:
                    fr = 0.0
                ftd[2 * e] = -fr * px / r
                ftd[2 * e + 1] = -fr * py / r
        # modal forces (each row summed as the per-mode path: gravity, unbalance, then per axis)
        fb0 = fb[0]
        fb1 = fb[1]
        fb2 = fb[2]
        fb3 = fb[3]
        t0 = ftd[0]
        t1 = ftd[1]
        t2 = ftd[2]
        t3 = ftd[3]
        for j in range(nm):
            acc = fg[j] + Bu0[j] * fux + Bu1[j] * fuy
            acc += Bv0[j] * fb0 + Bt0[j] * t0
            acc += Bv1[j] * fb1 + Bt1[j] * t1
            acc += Bv2[j] * fb2 + Bt2[j] * t2
            acc += Bv3[j] * fb3 + Bt3[j] * t3
            fm[j] = acc
        if has_h:  # the housing, driven by the reactions (one way)
            _housing_substep(f, hb, x, ho, fb, f_ext, ftd, h, have_prev)
        # exact propagation of each mode under the linearly extrapolated force (ETD-AB2)
        if have_prev:
            for j in range(nm):
                sl[j] = (fm[j] - xf[j]) / h
        else:
            for j in range(nm):
                sl[j] = 0.0
        for j in range(nm):
            e0 = xe[j]
            e1 = xv[j]
            xe[j] = P0[j] * e0 + P1[j] * e1 + P4[j] * fm[j] + P6[j] * sl[j]
            xv[j] = P2[j] * e0 + P3[j] * e1 + P5[j] * fm[j] + P7[j] * sl[j]
            xf[j] = fm[j]
        have_prev = True
        x[fo + nm] = 1.0
        for a in range(4):  # amplifiers (held command, saturations)
            x[io + a] = _amplifier(x[io + a], x[uo + a], amp_a, amp_k, u_lim, i_lim)


@njit(cache=True, fastmath=False)
def spindle_update(f, hdr, x, u_cmd, f_ext, speed_hz, angle, buf=None):
    """Advance the state by one sample under the held command x[u_prev]; store u_cmd for the next.

    ``buf``: scratch of at least :func:`scratch_size` entries, reused across samples (the
    engine's diagram loop passes one per run); without it one is allocated per call."""
    if buf is None:
        _spindle_update(f, hdr, x, u_cmd, f_ext, speed_hz, angle, np.empty(scratch_size(f)))
    else:
        _spindle_update(f, hdr, x, u_cmd, f_ext, speed_hz, angle, buf)


@njit(cache=True, fastmath=False)
def _spindle_update(f, hdr, x, u_cmd, f_ext, speed_hz, angle, buf):
    """:func:`spindle_update` with its scratch."""
    h = f[0]
    n_sub = int(f[1])
    amp_a = f[2]
    amp_k = f[3]
    u_lim = f[4]
    i_lim = f[5]
    sens_a = f[6]
    clr = f[7]
    kc = f[8]
    dc = f[9]
    me = f[10]
    uph = f[11]
    uh2 = f[12]
    nm = int(f[16])
    P = f[hdr[1] : hdr[1] + 8 * nm]
    sens_g = f[17]
    sens_r = f[18]
    fo = 2 * nm + 12  # memory: previous modal force, then its valid flag
    have_prev = x[fo + nm] > 0.5
    Qvw = f[hdr[2] : hdr[2] + 4 * nm]
    Bvw = f[hdr[3] : hdr[3] + 4 * nm]
    Ctd = f[hdr[4] : hdr[4] + 4 * nm]
    Btd = f[hdr[5] : hdr[5] + 4 * nm]
    Cs = f[hdr[6] : hdr[6] + 4 * nm]
    Bu = f[hdr[7] : hdr[7] + 2 * nm]
    Gm = f[hdr[8] : hdr[8] + nm * nm]
    fg = f[hdr[9] : hdr[9] + nm]
    km = f[hdr[10] : hdr[10] + 4]
    i0 = f[hdr[11] : hdr[11] + 4]
    g0 = f[hdr[12] : hdr[12] + 4]
    gt0 = hdr[13]
    gstep = f[gt0]
    ngrid = int(f[gt0 + 1])
    om = 2.0 * np.pi * speed_hz
    use_tab = ngrid > 0 and om != 0.0
    tbase = 0
    if use_tab:
        gi = int(speed_hz / gstep + 0.5)
        if gi > ngrid - 1 or speed_hz < 0.0:  # outside the table: the per-mode path (the engine sizes it)
            use_tab = False
        tbase = gt0 + 2 + gi * (2 * nm) * (4 * nm)
    hb = hdr[15]
    has_h = f[hb] > 0.5
    ho = 5 * nm + 14
    vax = 0.0
    vay = 0.0
    if has_h:
        vax = _housing_velocity(f, hb, x, ho, 0)
        vay = _housing_velocity(f, hb, x, ho, 1)
    _, mng, _, _, _ = _mt(f, hdr)
    if mng > 0 and om != 0.0 and speed_hz >= 0.0 and int(speed_hz / f[hdr[14]] + 0.5) <= mng - 1:
        mgi = int(speed_hz / f[hdr[14]] + 0.5)
        _convert(f, hdr, x, mgi)
        _update_modal(f, hdr, x, f_ext, om, angle, mgi, buf)
        for a in range(4):
            x[2 * nm + 8 + a] = u_cmd[a]
        if has_h:  # the accelerometer: mean acceleration over the sample
            x[ho + 12] = (_housing_velocity(f, hb, x, ho, 0) - vax) / (n_sub * h)
            x[ho + 13] = (_housing_velocity(f, hb, x, ho, 1) - vay) / (n_sub * h)
        return
    if x[5 * nm + 13] > 0.5:  # left in block coordinates by the modal path: back to eta, eta'
        _convert(f, hdr, x, np.int64(-1))  # int64, not Literal[int](-1): one specialisation of _convert
    io = 2 * nm
    so = 2 * nm + 4
    uo = 2 * nm + 8
    if om == 0.0:  # standstill: no gyroscopic term, the arranged per-mode path
        _update_still(f, hdr, x, f_ext, om, angle, buf)
        for a in range(4):
            x[uo + a] = u_cmd[a]
        if has_h:  # the accelerometer: mean acceleration over the sample
            x[ho + 12] = (_housing_velocity(f, hb, x, ho, 0) - vax) / (n_sub * h)
            x[ho + 13] = (_housing_velocity(f, hb, x, ho, 1) - vay) / (n_sub * h)
        return
    xn = buf[:2 * nm]  # the spinning rotor without a modal table: scratch from the buffer
    slopes = buf[2 * nm : 3 * nm]
    fm = buf[3 * nm : 4 * nm]
    fb = buf[4 * nm : 4 * nm + 4]
    ftd = buf[4 * nm + 4 : 4 * nm + 8]
    qs = buf[4 * nm + 8 : 4 * nm + 12]
    for s in range(n_sub):
        th = angle + om * h * s
        # reluctance force along each actuator axis, plus the external force
        for a in range(4):
            q = 0.0
            for j in range(nm):
                q += Qvw[a * nm + j] * x[j]
            ia = x[io + a]
            gp = g0[a] - q
            gm = g0[a] + q
            if gp < 1e-6 * g0[a]:
                gp = 1e-6 * g0[a]
            if gm < 1e-6 * g0[a]:
                gm = 1e-6 * g0[a]
            ip = i0[a] + ia
            imn = i0[a] - ia
            fb[a] = km[a] * (ip * ip / (gp * gp) - imn * imn / (gm * gm)) + f_ext[a]
        # touchdown contact (radial spring-damper beyond the clearance)
        for e in range(2):
            px = 0.0
            py = 0.0
            vx = 0.0
            vy = 0.0
            for j in range(nm):
                cx = Ctd[(2 * e) * nm + j]
                cy = Ctd[(2 * e + 1) * nm + j]
                px += cx * x[j]
                py += cy * x[j]
                vx += cx * x[nm + j]
                vy += cy * x[nm + j]
            r = np.sqrt(px * px + py * py)
            ftd[2 * e] = 0.0
            ftd[2 * e + 1] = 0.0
            if r > clr:
                rd = (px * vx + py * vy) / r
                fr = kc * (r - clr) + (dc * rd if rd > 0.0 else 0.1 * dc * rd)
                if fr < 0.0:
                    fr = 0.0
                ftd[2 * e] = -fr * px / r
                ftd[2 * e + 1] = -fr * py / r
        # unbalance (and its second harmonic) at the unbalance disk
        fu0 = me * om * om
        c1 = np.cos(th + uph)
        s1 = np.sin(th + uph)
        c2 = np.cos(2.0 * (th + uph))
        s2 = np.sin(2.0 * (th + uph))
        fux = fu0 * (c1 + uh2 * c2)
        fuy = fu0 * (s1 + uh2 * s2)
        # modal forces
        for j in range(nm):
            acc = fg[j] + Bu[j * 2] * fux + Bu[j * 2 + 1] * fuy
            for a in range(4):
                acc += Bvw[j * 4 + a] * fb[a] + Btd[j * 4 + a] * ftd[a]
            if om != 0.0 and not use_tab:
                g = 0.0
                for k in range(nm):
                    g += Gm[j * nm + k] * x[nm + k]
                acc -= om * g
            fm[j] = acc
        if has_h:  # the housing, driven by the reactions (one way)
            _housing_substep(f, hb, x, ho, fb, f_ext, ftd, h, have_prev)
        # sensor input at the start of the sub-interval
        for k in range(4):
            acc = 0.0
            for j in range(nm):
                acc += Cs[k * nm + j] * x[j]
            qs[k] = acc
        # exact propagation of each mode under the linearly extrapolated force (ETD-AB2)
        if use_tab:  # the whole rotor with its gyroscopic coupling at once (gyro_table)
            for j in range(nm):
                slopes[j] = (fm[j] - x[fo + j]) / h if have_prev else 0.0
            n2 = 2 * nm
            for r in range(n2):
                row = tbase + r * 2 * n2
                acc = 0.0
                for c in range(n2):
                    acc += f[row + c] * x[c]
                for c in range(nm):
                    acc += f[row + n2 + c] * fm[c] + f[row + n2 + nm + c] * slopes[c]
                xn[r] = acc
            for r in range(n2):
                x[r] = xn[r]
            for j in range(nm):
                x[fo + j] = fm[j]
        else:
            for j in range(nm):
                slope = (fm[j] - x[fo + j]) / h if have_prev else 0.0
                e0 = x[j]
                e1 = x[nm + j]
                p = 8 * j
                x[j] = P[p] * e0 + P[p + 1] * e1 + P[p + 4] * fm[j] + P[p + 6] * slope
                x[nm + j] = P[p + 2] * e0 + P[p + 3] * e1 + P[p + 5] * fm[j] + P[p + 7] * slope
                x[fo + j] = fm[j]
        have_prev = True
        x[fo + nm] = 1.0
        # amplifiers (held command, saturations) and sensor low-pass
        for a in range(4):
            x[io + a] = _amplifier(x[io + a], x[uo + a], amp_a, amp_k, u_lim, i_lim)
            q1 = 0.0
            for j in range(nm):
                q1 += Cs[a * nm + j] * x[j]
            x[so + a] = sens_a * x[so + a] + sens_g * qs[a] + sens_r * (q1 - qs[a]) / h
    for a in range(4):
        x[uo + a] = u_cmd[a]
    if has_h:  # the accelerometer: mean acceleration over the sample
        x[ho + 12] = (_housing_velocity(f, hb, x, ho, 0) - vax) / (n_sub * h)
        x[ho + 13] = (_housing_velocity(f, hb, x, ho, 1) - vay) / (n_sub * h)
