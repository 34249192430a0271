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

Written by hand with numba because no library on the design card integrates a modal rotor with
contact and reluctance forces at 10 kHz closed loop.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
from numba import njit

from .spindle import Spindle

# layout of the float parameter vector: scalars first, then arrays (offsets in the int header)
_SCALARS = [
    "h", "n_sub", "amp_a", "amp_k", "u_lim", "i_lim", "sens_a", "clearance", "kc", "dc",
    "unb_me", "unb_phase", "unb_h2", "runout", "runout_phase", "runout_h2", "nm", "sens_g", "sens_r",
]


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


def pack(sp: Spindle, dt: float, substeps: int, max_speed_hz: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Pack the spindle into (float params, int header) for :func:`spindle_output` and
    :func:`spindle_update`.  With ``max_speed_hz`` > 0 the gyroscopic propagator table of
    :func:`gyro_table` is packed too and used whenever the rotor spins."""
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
        "GT": gyro_table(sp, h, max_speed_hz) if max_speed_hz > 0 else np.zeros(2),
    }
    scal = dict(
        h=h, n_sub=substeps, amp_a=np.exp(-sp.amp_w * h), amp_k=sp.amp_k, u_lim=sp.u_lim,
        i_lim=sp.i_lim, sens_a=sens[0], sens_g=sens[1], sens_r=sens[2], clearance=sp.clearance_m, kc=sp.kc, dc=sp.dc,
        unb_me=sp.unb_me, unb_phase=sp.unb_phase, unb_h2=sp.unb_h2, runout=sp.runout_m,
        runout_phase=sp.runout_phase, runout_h2=sp.runout_h2, nm=nm,
    )
    f = [np.array([scal[k] for k in _SCALARS], dtype=float)]
    hdr = [len(_SCALARS)]
    off = len(_SCALARS)
    for k in ["P", "Qvw", "Bvw", "Ctd", "Btd", "Cs", "Bu", "Gm", "fg", "km", "i0", "g0", "GT"]:
        hdr.append(off)
        f.append(np.asarray(arrays[k], dtype=float))
        off += arrays[k].size
    return np.concatenate(f), np.array(hdr, dtype=np.int64)


def n_state(sp: Spindle) -> int:
    """State: [eta (nm), eta' (nm), i (4), ys (4), u_prev (4)] (the physical state, ordered as
    the linear plant's), then the integrator's memory [modal force of the last sub-interval
    (nm), valid flag]."""
    return 3 * sp.nm + 13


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
    for e in range(2):
        px = 0.0
        py = 0.0
        for j in range(nm):
            px += Ctd[(2 * e) * nm + j] * x[j]
            py += Ctd[(2 * e + 1) * nm + j] * x[j]
        gap[e] = 1e6 * np.sqrt(px * px + py * py)


@njit(cache=True, fastmath=False)
def spindle_update(f, hdr, x, u_cmd, f_ext, speed_hz, angle):
    """Advance the state by one sample under the held command x[u_prev]; store u_cmd for the next."""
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
    xn = np.empty(2 * nm)
    slopes = np.empty(nm)
    io = 2 * nm
    so = 2 * nm + 4
    uo = 2 * nm + 8
    fb = np.empty(4)
    ftd = np.empty(4)
    fm = np.empty(nm)
    qs = np.empty(4)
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
            uc = x[uo + a]
            if uc > u_lim:
                uc = u_lim
            elif uc < -u_lim:
                uc = -u_lim
            ia = amp_a * x[io + a] + (1.0 - amp_a) * amp_k * uc
            if ia > i_lim:
                ia = i_lim
            elif ia < -i_lim:
                ia = -i_lim
            x[io + a] = ia
            q1 = 0.0
            for j in range(nm):
                q1 += Cs[a * nm + j] * x[j]
            x[so + a] = sens_a * x[so + a] + sens_g * qs[a] + sens_r * (q1 - qs[a]) / h
    for a in range(4):
        x[uo + a] = u_cmd[a]
