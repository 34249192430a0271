"""The standstill kernel (truth._update_still, issue 19) bit for bit against the per-mode path it
replaced (kept here verbatim as the reference, compiled the same way): from rest on the touchdown
bearings (contact, lift-off) and levitated, with the housing and without, with external force
and a command that saturates; and the scratch buffer: the engine's per-run buffer and the
allocating call give the same samples, the spinning paths included."""

import numpy as np
import pytest
from numba import njit

from ambdesign.bench import truth
from ambdesign.bench.spindle import build_spindle
from ambdesign.bench.truth import _amplifier, _housing_substep, _housing_velocity
from ambdesign.recipe import BenchPlant

DT = 1e-4
# one xdist worker runs the module: the reference below is compiled (numba) once per process that calls it,
# about 3.5 CPU-s, so once and not on both workers; cached on disk (tests/__pycache__, keyed on this file's time
# stamp as numba does, so an edit here recompiles it): the same machine code, loaded on the next run
pytestmark = pytest.mark.xdist_group("test_truth_standstill")


@njit(cache=True, fastmath=False)
def _reference_update(f, hdr, x, u_cmd, f_ext, speed_hz, angle):
    """spindle_update before issue 19's standstill kernel (the commit before it), its modal branch
    dropped: the per-mode path at standstill and the spinning per-mode path without a table."""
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


def _run(update, sp, n, x0, speed=0.0, n_sub=4, max_speed=0.0, seed=0, buf=False):
    f, hdr = truth.pack(sp, DT, n_sub, max_speed_hz=max_speed)
    rng = np.random.default_rng(seed)
    x = x0.copy()
    out = np.empty((n, x.size))
    sb = np.empty(truth.scratch_size(f))
    for k in range(n):
        u = rng.uniform(-12.0, 12.0, 4) if k % 50 < 25 else np.zeros(4)  # beyond u_lim at times
        fe = rng.normal(0.0, 20.0, 4)
        ang = 2 * np.pi * speed * k * DT
        if buf:
            update(f, hdr, x, u, fe, speed, ang, sb)
        else:
            update(f, hdr, x, u, fe, speed, ang)
        out[k] = x
    return out


@pytest.mark.parametrize("housing", [True, False])
def test_standstill_bit_for_bit(housing):
    sp = build_spindle(BenchPlant() if housing else BenchPlant(housing=None))
    for x0 in (truth.initial_state(sp, -sp.clearance_m), truth.initial_state(sp)):
        ref = _run(_reference_update, sp, 400, x0)
        new = _run(truth.spindle_update, sp, 400, x0)
        assert np.abs(ref).max() > 0 and np.isfinite(ref).all()
        assert ref.tobytes() == new.tobytes()
        # also with the caller's scratch, and at other substep counts
        assert _run(truth.spindle_update, sp, 400, x0, buf=True).tobytes() == ref.tobytes()
        assert _run(truth.spindle_update, sp, 100, x0, n_sub=3).tobytes() == _run(_reference_update, sp, 100, x0,
                                                                                 n_sub=3).tobytes()


def test_contact_happens():
    """The runs above reach the touchdown contact (else they would not test it)."""
    sp = build_spindle(BenchPlant())
    f, hdr = truth.pack(sp, DT, 4)
    x0 = truth.initial_state(sp, -sp.clearance_m)
    out = _run(truth.spindle_update, sp, 400, x0)
    gap = np.zeros(2)
    hit = 0
    for x in out:
        truth.spindle_output(f, hdr, x, np.zeros(4), 0.0, np.zeros(4), np.zeros(4), gap)
        hit += gap.max() > 1e6 * sp.clearance_m
    assert hit > 0


@pytest.mark.parametrize("speed,max_speed", [(30.0, 0.0), (30.0, 40.0)])
def test_scratch_buffer_spinning(speed, max_speed):
    """The spinning paths (per-mode without a table, the modal table) read their scratch from the
    buffer: a reused buffer gives the samples of a fresh one per call."""
    sp = build_spindle(BenchPlant())
    x0 = truth.initial_state(sp)
    a = _run(truth.spindle_update, sp, 200, x0, speed=speed, max_speed=max_speed)
    b = _run(truth.spindle_update, sp, 200, x0, speed=speed, max_speed=max_speed, buf=True)
    assert a.tobytes() == b.tobytes()
    if max_speed == 0.0:  # the per-mode spinning path is the reference's
        assert _run(_reference_update, sp, 200, x0, speed=speed).tobytes() == a.tobytes()
