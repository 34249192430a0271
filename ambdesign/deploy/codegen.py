"""The runtime controller as a self-contained C99 library (issue 17).

:func:`generate` writes ``amb_controller.h``, ``amb_controller.c``, ``README.md``, ``Makefile`` and
``amb_test.c`` from a :class:`~ambdesign.deploy.spec.ControllerSpec`.  No heap, no recursion,
fixed-size arrays, only ``<math.h>``, ``<stdint.h>``, ``<string.h>``.  Coefficients are written
with ``%.17g`` (double) or ``%.9g`` of the float32 value (single), so the output is reproducible
to the bit and reads back to the same numbers.

One call of ``amb_step`` per sample does, in this order (the order of the verify diagrams, see
:mod:`ambdesign.verify`): the error e = r - y; the LQGi output (and the lift-off LQGi's, blended
by the raised-cosine hand-over); the bank's residuals, their windowed norms, beta (the saturated
high-gain comparison verify uses) and alpha (moving average), the residuals read through the
speed-tracking notches and the DC tracker while the measured speed is above 0
(:mod:`ambdesign.detect.notch`, eq. 4.21 as verify evaluates it at speed); the DOBC command
u -= diag(alpha) d_hat; the IAFC output through F_R (to r1 in configuration 1, added to u in
configuration 2); saturation and anti-windup; then every state advanced with this sample's
signals.  The command returned is for the next sample (the truth plant holds it one sample).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import GateError
from .spec import Block, ControllerSpec

FLT_SAFE = 1e30  # largest coefficient accepted in single precision (FLT_MAX 3.4e38, margin for sums)

BLOCK_IDS = ["lqgi", "liftoff", "bank", "est", "dobc_r", "dobc_q", "f_r", "dcb"]
MODE_BITS = {
    "LQGI": (0, "the LQGi: it always runs (it is the feedback); the bit documents the mode"),
    "LIFTOFF": (1, "the lift-off LQGi, blended into the LQGi by amb_start_handover()"),
    "BANK": (2, "the GTDF bank and the decision logic (beta, alpha)"),
    "DOBC": (3, "the DOBC: u -= diag(alpha) d_hat"),
    "IAFC": (4, "the IAFC (adapts while the speed is at least the engage speed)"),
    "EST": (5, "the target-fault estimators (f_hat in amb_status; not in the loop)"),
    "SAT": (6, "clamp the command to +-u_lim_v"),
    "AW": (7, "anti-windup of the LQGi integrators by back-calculation (needs SAT)"),
}
MODE_VERIFY = ["LQGI", "BANK", "SAT"]  # what a verify run of the LQGi alone corresponds to


def _fmt(v: float, single: bool) -> str:
    if single:
        f = np.float32(v)
        s = f"{float(f):.9g}"
        if not any(c in s for c in ".eEn"):
            s += ".0"
        return s + "f"
    s = f"{float(v):.17g}"
    if not any(c in s for c in ".eEn"):
        s += ".0"
    return s


def _csr(M: np.ndarray):
    ptr, idx, val = [0], [], []
    for r in range(M.shape[0]):
        nz = np.nonzero(M[r])[0]
        idx.extend(int(i) for i in nz)
        val.extend(float(v) for v in M[r, nz])
        ptr.append(len(idx))
    return ptr, idx, val


def _arr(ctype: str, name: str, vals: list, fmt) -> str:
    if not vals:
        vals_s = ["0"]
    else:
        vals_s = [fmt(v) for v in vals]
    lines = []
    for i in range(0, len(vals_s), 6):
        lines.append("    " + ", ".join(vals_s[i:i + 6]) + ",")
    return f"static const {ctype} {name}[{max(len(vals), 1)}] = {{\n" + "\n".join(lines) + "\n};\n"


def check_single(spec: ControllerSpec):
    """Refuse a realisation that would overflow single precision (with the block and the value)."""
    for b in spec.blocks.values():
        for nm, M in (("A", b.A), ("B", b.B), ("C", b.C), ("D", b.D)):
            if M.size and np.max(np.abs(M)) > FLT_SAFE:
                raise GateError(
                    f"{b.source}: single precision refused: block {b.name} has a coefficient {nm} of magnitude "
                    f"{np.max(np.abs(M)):.3g} > {FLT_SAFE:g} in its realisation (float overflows at 3.4e38); use "
                    "--precision double")
    for nm, v in (("mu", spec.mu), ("u0", np.max(np.abs(spec.u0))), ("eps^2", np.max(spec.eps) ** 2 * 1e12)):
        if abs(v) > FLT_SAFE:
            raise GateError(f"single precision refused: {nm} = {v:.3g} overflows float")


def _block_tables(b: Block, single: bool) -> str:
    fmt = (lambda v: _fmt(v, single))
    ifmt = (lambda v: str(int(v)))
    out = [f"/* block {b.name}: {b.nx} states, {b.nu} inputs, {b.ny} outputs; from {b.source};\n"
           f"   realisation: {'block-diagonal Schur form of the balanced A (as the simulator)' if b.T is not None else 'as stored'} */\n"]
    for nm, M in (("a", b.A), ("b", b.B), ("c", b.C), ("d", b.D)):
        p, i, v = _csr(M if M.size else np.zeros((M.shape[0], 0)))
        out.append(_arr("int32_t", f"{b.name}_{nm}p", p, ifmt))
        out.append(_arr("int32_t", f"{b.name}_{nm}i", i, ifmt))
        out.append(_arr("amb_real", f"{b.name}_{nm}v", v, fmt))
    n = b.name
    out.append(f"static const amb_lti LTI_{n.upper()} = {{{b.nx}, {b.nu}, {b.ny}, {n}_ap, {n}_ai, {n}_av, {n}_bp, "
               f"{n}_bi, {n}_bv, {n}_cp, {n}_ci, {n}_cv, {n}_dp, {n}_di, {n}_dv}};\n\n")
    return "".join(out)


def _header(spec: ControllerSpec, single: bool) -> str:
    b = spec.blocks
    nx = {k: (b[k].nx if k in b else 0) for k in BLOCK_IDS}
    nxmax = max([1] + list(nx.values()))
    real = "float" if single else "double"
    mode_defs = "\n".join(f"#define AMB_MODE_{k:<8s} (1u << {v[0]})  /* {v[1]} */" for k, v in MODE_BITS.items())
    ids = "\n".join(f"#define AMB_BLOCK_{k.upper():<8s} {i}" for i, k in enumerate(BLOCK_IDS))
    dims = "\n".join(f"#define AMB_NX_{k.upper():<8s} {max(nx[k], 1)}  /* {nx[k]} states */" for k in BLOCK_IDS)
    return f"""/* amb_controller.h: the runtime AMB controller generated by `amb deploy` (ambdesign).
 * Do not edit: regenerate from the artefacts.  See README.md. */
#ifndef AMB_CONTROLLER_H
#define AMB_CONTROLLER_H

#include <stdint.h>

typedef {real} amb_real;  /* {'single' if single else 'double'} precision build */

#define AMB_PRECISION_SINGLE {int(single)}
#define AMB_DT {_fmt(spec.dt, False)}  /* sample period (s) */
#define AMB_CONFIGURATION {spec.configuration}  /* IAFC: 1 at the LQGi integrators (r1), 2 at the plant input */
#define AMB_HAVE_DOBC {int(spec.have_dobc)}
#define AMB_DOBC_SPEED_MAX_HZ {_speed_limit(spec.dobc_speed_max_hz)}  /* the DOBC acts up to this speed (invert's speed schedule) */
#define AMB_HAVE_DCB {int("dcb" in spec.blocks)}  /* the IAFC adapts on the DC-blocked error */
#define AMB_N_HARM {len(spec.harmonics)}
#define AMB_N_NOTCH {len(spec.notch_h)}  /* residual canceller lines (DC tracker h = 0 included), 0: none */
#define AMB_NR {b['bank'].ny}  /* residual components */
#define AMB_D2 {spec.d2}
#define AMB_NORM_WINDOW {spec.norm_window}
#define AMB_ALPHA_WINDOW {spec.window}
#define AMB_HANDOVER_SAMPLES {spec.handover_samples}
#define AMB_TOTAL_STATES {spec.total_states}
{dims}
#define AMB_NX_MAX {nxmax}

{mode_defs}
/* the mode of a verify run: LQGi + bank (+ SAT, never reached in a passing run); AW is OFF */
#define AMB_MODE_DEFAULT (AMB_MODE_LQGI | AMB_MODE_BANK | AMB_MODE_SAT)

{ids}

typedef struct {{
    uint32_t mode;                 /* AMB_MODE_* bits, may be changed between steps */
    amb_real r_um[4];              /* position reference (um), 0 = bearing centre */
    amb_real u_lim_v;              /* command limit (V) for AMB_MODE_SAT */
    amb_real x_lqgi[AMB_NX_LQGI];
    amb_real x_liftoff[AMB_NX_LIFTOFF];
    amb_real x_bank[AMB_NX_BANK];
    amb_real x_est[AMB_NX_EST];
    amb_real x_dobc_r[AMB_NX_DOBC_R];
    amb_real x_dobc_q[AMB_NX_DOBC_Q];
    amb_real x_f_r[AMB_NX_F_R];
    amb_real x_dcb[AMB_NX_DCB];  /* the IAFC error's DC blocker (runs in every mode) */
    amb_real n2_hist[4][AMB_NORM_WINDOW > 1 ? AMB_NORM_WINDOW - 1 : 1];  /* ||r_i||^2 history */
    amb_real beta_hist[4][AMB_ALPHA_WINDOW > 1 ? AMB_ALPHA_WINDOW - 1 : 1];
    int32_t n2_head, beta_head;
    amb_real iafc_a[AMB_N_HARM][4], iafc_b[AMB_N_HARM][4];  /* IAFC weights */
    amb_real notch_a[AMB_N_NOTCH > 0 ? AMB_N_NOTCH : 1][AMB_NR];  /* residual canceller weights (sin, cos) */
    amb_real notch_b[AMB_N_NOTCH > 0 ? AMB_N_NOTCH : 1][AMB_NR];  /* held at 0 at standstill */
    double angle_hist[AMB_D2 + 1];  /* encoder angle history for the delayed-phase regressors (double in both builds) */
    int32_t angle_head, angle_primed;
    int32_t handover_on, handover_k;
    uint32_t steps;
    amb_real scratch[AMB_NX_MAX];
}} amb_state;

typedef struct {{
    double beta[4];      /* decision beta_i (eq. 4.21) */
    double alpha[4];     /* activation alpha_i = T(z) beta_i */
    double d_hat[4];     /* DOBC disturbance estimate (V) */
    double f_hat[4];     /* target-fault estimates (V), AMB_MODE_EST */
    double handover;     /* hand-over weight s of the LQGi (0: lift-off LQGi only, 1: LQGi only) */
    double u_unsat[4];   /* command before saturation (V) */
    uint32_t mode;       /* the mode this step ran with */
    uint32_t saturated;  /* bit i: channel i was clamped this step */
    int32_t iafc_engaged;/* 1 while the IAFC adapts (speed >= engage speed) */
    uint32_t steps;
}} amb_status;

/* zero every state, set the mode; the reference is 0, u_lim_v the recipe default */
void amb_init(amb_state *s, uint32_t mode);
/* one sample: y_um measured positions (um), encoder angle (rad, unwrapped or not), measured
 * speed (Hz); u_v the command (V) to write to the amplifiers at the next sample instant.
 * The angle and speed drive the IAFC and, with AMB_MODE_BANK, the residuals' speed-tracking
 * notches and DC tracker (on while speed_hz > 0; pass 0 at standstill) */
void amb_step(amb_state *s, const double y_um[4], double encoder_angle_rad, double speed_hz,
              double u_v[4], amb_status *st);
/* the decision's speed-tracking notches and DC tracker alone (amb_step runs it on the bank's
 * residuals with AMB_MODE_BANK): r (AMB_NR components) replaced in place by the canceller's error;
 * on while speed_hz > 0, at standstill r unchanged and the weights reset to 0 */
void amb_residual_notch(amb_state *s, amb_real r[AMB_NR], double encoder_angle_rad, double speed_hz);
/* start blending the lift-off LQGi into the LQGi over AMB_HANDOVER_SAMPLES (raised cosine) */
void amb_start_handover(amb_state *s);
void amb_set_reference(amb_state *s, const double r_um[4]);
/* a block's state vector (runtime realisation, see README) and its length */
amb_real *amb_block_state(amb_state *s, int32_t block, int32_t *n);
/* the generated realisation's metadata as JSON (static string) */
const char *amb_info(void);
/* sizeof(amb_state), for bindings that allocate it themselves */
uint32_t amb_sizeof_state(void);
void amb_set_mode(amb_state *s, uint32_t mode);

#endif
"""


def _source(spec: ControllerSpec, single: bool) -> str:
    fmt = (lambda v: _fmt(v, single))
    R = (lambda v: _fmt(v, single))
    b = spec.blocks
    tables = "".join(_block_tables(b[k], single) for k in BLOCK_IDS if k in b)
    grp = []
    o = 0
    for sz in spec.residual_sizes:
        grp.append((o, o + sz))
        o += sz
    eps2 = spec.eps ** 2
    aw = -spec.aw_gain * np.linalg.pinv(spec.Ki)
    harm = ", ".join(str(int(h)) for h in spec.harmonics)
    nh = ", ".join(_fmt(h, False) for h in spec.notch_h) or "0.0"
    nmu = ", ".join(fmt(m) for m in spec.notch_mu) or fmt(0.0)
    n2 = "\n".join(f"        n2[{i}] = 0.0; for (j = {a}; j < {e}; ++j) n2[{i}] = n2[{i}] + r[j] * r[j];"
                   for i, (a, e) in enumerate(grp))
    info = json.dumps(_info(spec, single)).replace("\\", "\\\\").replace('"', '\\"')
    have_d = int(spec.have_dobc)
    return f"""/* amb_controller.c: generated by `amb deploy` (ambdesign).  Do not edit.  See README.md. */
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "amb_controller.h"

typedef struct {{
    int32_t nx, nu, ny;
    const int32_t *ap, *ai; const amb_real *av;
    const int32_t *bp, *bi; const amb_real *bv;
    const int32_t *cp, *ci; const amb_real *cv;
    const int32_t *dp, *di; const amb_real *dv;
}} amb_lti;

{tables}
static const amb_real U0[4] = {{{", ".join(R(v) for v in spec.u0)}}};
static const amb_real EPS2[4] = {{{", ".join(R(v) for v in eps2)}}};
static const amb_real AW[4][4] = {{{", ".join("{" + ", ".join(R(v) for v in row) + "}" for row in aw)}}};
static const int32_t HARM[AMB_N_HARM] = {{{harm}}};
/* the decision's residual canceller (ambdesign.detect.notch): harmonic h (0: DC tracker) and step mu */
#if AMB_N_NOTCH > 0
static const double NOTCH_H[AMB_N_NOTCH] = {{{nh}}};
static const amb_real NOTCH_MU[AMB_N_NOTCH] = {{{nmu}}};
#endif
#define AMB_PI {_fmt(np.pi, False)}
#define AMB_MINUS_MU {fmt(-spec.mu)}
#define AMB_ENGAGE_HZ {_fmt(spec.engage_hz, False)}
#define AMB_D1 {spec.d1}
#define AMB_GAIN_BETA {fmt(1e12)}
#define AMB_MINUS_GAIN_BETA {fmt(-1e12)}
#define AMB_INV_NW {fmt(1.0 / spec.norm_window)}
#define AMB_INV_NA {fmt(1.0 / spec.window)}
#define AMB_U_LIM_DEFAULT {fmt(spec.u_lim_v)}

/* y = C x + D u, row by row in the simulator's order (C x, then D u) */
static void lti_output(const amb_lti *m, const amb_real *x, const amb_real *u, amb_real *y)
{{
    int32_t r, p;
    for (r = 0; r < m->ny; ++r) {{
        amb_real acc = 0.0;
        for (p = m->cp[r]; p < m->cp[r + 1]; ++p) acc = acc + m->cv[p] * x[m->ci[p]];
        for (p = m->dp[r]; p < m->dp[r + 1]; ++p) acc = acc + m->dv[p] * u[m->di[p]];
        y[r] = acc;
    }}
}}

/* x <- A x + B u (A over the nonzeros of each row, then B u) */
static void lti_update(const amb_lti *m, amb_real *x, const amb_real *u, amb_real *scratch)
{{
    int32_t r, p;
    for (r = 0; r < m->nx; ++r) {{
        amb_real acc = 0.0;
        for (p = m->ap[r]; p < m->ap[r + 1]; ++p) acc = acc + m->av[p] * x[m->ai[p]];
        for (p = m->bp[r]; p < m->bp[r + 1]; ++p) acc = acc + m->bv[p] * u[m->bi[p]];
        scratch[r] = acc;
    }}
    if (m->nx > 0) memcpy(x, scratch, (size_t)m->nx * sizeof(amb_real));
}}

/* T(z) = (1/k) sum_(j<k) z^-j on the shift register hist (k-1 past inputs, newest at head):
   the simulator's realisation (sum of the past, newest first, then the present) */
static amb_real moving_average(const amb_real *hist, int32_t head, int32_t nh, amb_real inv_k, amb_real now)
{{
    int32_t c, i = head;
    amb_real acc = 0.0;
    for (c = 0; c < nh; ++c) {{
        acc = acc + inv_k * hist[i];
        i = (i == 0) ? nh - 1 : i - 1;
    }}
    return acc + inv_k * now;
}}

void amb_init(amb_state *s, uint32_t mode)
{{
    memset(s, 0, sizeof(*s));
    s->mode = mode;
    s->u_lim_v = AMB_U_LIM_DEFAULT;
}}

void amb_start_handover(amb_state *s)
{{
    s->handover_on = 1;
    s->handover_k = 0;
}}

void amb_set_reference(amb_state *s, const double r_um[4])
{{
    int i;
    for (i = 0; i < 4; ++i) s->r_um[i] = (amb_real)r_um[i];
}}

amb_real *amb_block_state(amb_state *s, int32_t block, int32_t *n)
{{
    switch (block) {{
    case AMB_BLOCK_LQGI: *n = {b['lqgi'].nx}; return s->x_lqgi;
    case AMB_BLOCK_LIFTOFF: *n = {b['liftoff'].nx}; return s->x_liftoff;
    case AMB_BLOCK_BANK: *n = {b['bank'].nx}; return s->x_bank;
    case AMB_BLOCK_EST: *n = {b['est'].nx}; return s->x_est;
    case AMB_BLOCK_DOBC_R: *n = {b['dobc_r'].nx if have_d else 0}; return s->x_dobc_r;
    case AMB_BLOCK_DOBC_Q: *n = {b['dobc_q'].nx if have_d else 0}; return s->x_dobc_q;
    case AMB_BLOCK_F_R: *n = {b['f_r'].nx}; return s->x_f_r;
    case AMB_BLOCK_DCB: *n = {b['dcb'].nx if 'dcb' in b else 0}; return s->x_dcb;
    default: *n = 0; return 0;
    }}
}}

uint32_t amb_sizeof_state(void)
{{
    return (uint32_t)sizeof(amb_state);
}}

void amb_set_mode(amb_state *s, uint32_t mode)
{{
    s->mode = mode;
}}

const char *amb_info(void)
{{
    return "{info}";
}}

void amb_residual_notch(amb_state *s, amb_real r[AMB_NR], double encoder_angle_rad, double speed_hz)
{{
#if AMB_N_NOTCH > 0
    /* speed-tracking notches + DC tracker on the residuals (adaptive noise canceller on the
       encoder angle, ambdesign.detect.notch.synchronous_notch, in its order of operations):
       e = r - sum_h (a_h sin(h theta) + b_h cos(h theta)), a_h += 2 e mu_h sin(h theta), likewise b_h;
       at standstill r passes unchanged and the weights are held at 0 */
    int32_t j, k;
    if (speed_hz > 0.0) {{
        amb_real sn[AMB_N_NOTCH], cs[AMB_N_NOTCH];
        for (k = 0; k < AMB_N_NOTCH; ++k) {{
            const double ph = encoder_angle_rad * NOTCH_H[k];
            sn[k] = (amb_real)sin(ph);
            cs[k] = (amb_real)cos(ph);
        }}
        for (j = 0; j < AMB_NR; ++j) {{
            amb_real est = 0.0, en, g;
            for (k = 0; k < AMB_N_NOTCH; ++k) {{
                amb_real pa = s->notch_a[k][j] * sn[k], pb = s->notch_b[k][j] * cs[k];
                est = est + (pa + pb);
            }}
            en = r[j] - est;
            g = (amb_real)2.0 * en;
            for (k = 0; k < AMB_N_NOTCH; ++k) {{
                amb_real gm = g * NOTCH_MU[k];
                s->notch_a[k][j] = s->notch_a[k][j] + gm * sn[k];
                s->notch_b[k][j] = s->notch_b[k][j] + gm * cs[k];
            }}
            r[j] = en;
        }}
    }} else {{
        memset(s->notch_a, 0, sizeof(s->notch_a));
        memset(s->notch_b, 0, sizeof(s->notch_b));
    }}
#else
    (void)s; (void)r; (void)encoder_angle_rad; (void)speed_hz;
#endif
}}

void amb_step(amb_state *s, const double y_um[4], double encoder_angle_rad, double speed_hz,
              double u_v[4], amb_status *st)
{{
    const uint32_t mode = s->mode;
    amb_real y[4], e[4], in_k[8], uk[4], u[4], uo[4], in_uy[8], r[AMB_NX_BANK > 0 ? {b['bank'].ny} : 1];
    amb_real n2[4], beta[4], alpha[4], dhat[4], r0[4], raf[4], rf[4], fh[4], ea[4], eb[4];
    const double ang = encoder_angle_rad, spd = speed_hz;  /* phases in double in both builds */
    amb_real sh = 0.0;
    int32_t i, j, k;
    int32_t engaged = 0;
    uint32_t sat = 0;
    (void)r0;

    for (i = 0; i < 4; ++i) {{
        y[i] = (amb_real)y_um[i];
        e[i] = s->r_um[i] - y[i];
        in_k[i] = e[i];
        in_k[4 + i] = 0.0;
        in_uy[i] = 0.0;  /* the bank and the DOBC residual are strictly proper in u */
        in_uy[4 + i] = y[i];
        beta[i] = 0.0; alpha[i] = 0.0; dhat[i] = 0.0; raf[i] = 0.0; rf[i] = 0.0; fh[i] = 0.0;
    }}
    /* encoder angle history (primed with the first angle) */
    if (!s->angle_primed) {{
        for (k = 0; k <= AMB_D2; ++k) s->angle_hist[k] = ang;
        s->angle_primed = 1;
        s->angle_head = 0;
    }} else {{
        s->angle_head = (s->angle_head + 1) % (AMB_D2 + 1);
        s->angle_hist[s->angle_head] = ang;
    }}

    /* feedback: LQGi, optionally blended with the lift-off LQGi */
    lti_output(&LTI_LQGI, s->x_lqgi, in_k, uk);
    if (mode & AMB_MODE_LIFTOFF) {{
        amb_real ul[4];
        lti_output(&LTI_LIFTOFF, s->x_liftoff, e, ul);
        if (s->handover_on) {{
            if (s->handover_k < AMB_HANDOVER_SAMPLES) {{
                sh = (amb_real)(0.5 - 0.5 * cos(AMB_PI * (double)s->handover_k / (double)AMB_HANDOVER_SAMPLES));
            }} else {{
                sh = 1.0;
            }}
        }}
        for (i = 0; i < 4; ++i) {{
            amb_real oms = (amb_real)1.0 - sh;
            amb_real wl = ul[i] * oms;
            amb_real wk = uk[i] * sh;
            u[i] = wl + wk;
        }}
    }} else {{
        sh = 1.0;
        for (i = 0; i < 4; ++i) u[i] = uk[i];
    }}

    /* detection bank and decision (eq. 4.21 as verify runs it in the loop) */
    if (mode & AMB_MODE_BANK) {{
        lti_output(&LTI_BANK, s->x_bank, in_uy, r);
        amb_residual_notch(s, r, ang, spd);
{n2}
        for (i = 0; i < 4; ++i) {{
            amb_real n2w = n2[i], pre;
            if (AMB_NORM_WINDOW > 1)
                n2w = moving_average(s->n2_hist[i], s->n2_head, AMB_NORM_WINDOW - 1, AMB_INV_NW, n2[i]);
            pre = (amb_real)0.0 + AMB_GAIN_BETA * n2w;
            pre = pre + AMB_MINUS_GAIN_BETA * EPS2[i];
            beta[i] = pre < 0.0 ? (amb_real)0.0 : (pre > 1.0 ? (amb_real)1.0 : pre);
            alpha[i] = (AMB_ALPHA_WINDOW > 1)
                ? moving_average(s->beta_hist[i], s->beta_head, AMB_ALPHA_WINDOW - 1, AMB_INV_NA, beta[i])
                : beta[i];
        }}
    }}
#if AMB_HAVE_DOBC
    if (mode & AMB_MODE_DOBC) {{
        /* the speed schedule: above the speeds the filter is valid at, its observer and estimator
           run on (their states stay current) and the command is not applied */
        const amb_real on = (spd <= AMB_DOBC_SPEED_MAX_HZ) ? (amb_real)1.0 : (amb_real)0.0;
        lti_output(&LTI_DOBC_R, s->x_dobc_r, in_uy, r0);
        lti_output(&LTI_DOBC_Q, s->x_dobc_q, r0, dhat);
        for (i = 0; i < 4; ++i) {{
            amb_real so = alpha[i] * dhat[i];
            so = so * on;
            u[i] = u[i] - so;
        }}
    }}
#endif

    /* IAFC: regressors from the encoder angle, advanced by d1 samples at the measured speed */
    if (mode & AMB_MODE_IAFC) {{
        const double eng = (spd >= AMB_ENGAGE_HZ) ? 1.0 : 0.0;
        engaged = spd >= AMB_ENGAGE_HZ;
        for (k = 0; k < AMB_N_HARM; ++k) {{
            const double ph = (double)HARM[k] * ang;
            const double adv = ph + (double)(2 * HARM[k]) * AMB_PI * spd * (double)AMB_D1 * AMB_DT;
            const amb_real ra = (amb_real)(sin(adv) * eng), rb = (amb_real)(cos(adv) * eng);
            for (i = 0; i < 4; ++i) {{
                amb_real qa = s->iafc_a[k][i] * ra;
                amb_real qb = s->iafc_b[k][i] * rb;
                raf[i] = raf[i] + qa;
                raf[i] = raf[i] + qb;
            }}
        }}
        lti_output(&LTI_F_R, s->x_f_r, raf, rf);
        for (i = 0; i < 4; ++i) {{
            if (AMB_CONFIGURATION == 1) in_k[4 + i] = rf[i];
            else u[i] = u[i] + rf[i];
        }}
    }}

    /* saturation and anti-windup (back-calculation into the integrators through the r1 port) */
    for (i = 0; i < 4; ++i) {{
        uo[i] = u[i];
        if (mode & AMB_MODE_SAT) {{
            if (u[i] < -s->u_lim_v) {{ uo[i] = -s->u_lim_v; sat |= 1u << i; }}
            else if (u[i] > s->u_lim_v) {{ uo[i] = s->u_lim_v; sat |= 1u << i; }}
        }}
    }}
    if ((mode & AMB_MODE_AW) && sat) {{
        for (i = 0; i < 4; ++i) {{
            amb_real acc = 0.0;
            for (j = 0; j < 4; ++j) acc = acc + AW[i][j] * (uo[j] - u[j]);
            in_k[4 + i] = in_k[4 + i] + acc;
        }}
    }}
    for (i = 0; i < 4; ++i) {{
        u_v[i] = (double)uo[i];
        in_uy[i] = uo[i] - U0[i];
    }}

    /* state updates with this sample's signals */
    lti_update(&LTI_LQGI, s->x_lqgi, in_k, s->scratch);
    if (mode & AMB_MODE_LIFTOFF) lti_update(&LTI_LIFTOFF, s->x_liftoff, e, s->scratch);
    if (mode & AMB_MODE_BANK) {{
        lti_update(&LTI_BANK, s->x_bank, in_uy, s->scratch);
        if (AMB_NORM_WINDOW > 1) {{
            s->n2_head = (s->n2_head + 1) % (AMB_NORM_WINDOW > 1 ? AMB_NORM_WINDOW - 1 : 1);
            for (i = 0; i < 4; ++i) s->n2_hist[i][s->n2_head] = n2[i];
        }}
        if (AMB_ALPHA_WINDOW > 1) {{
            s->beta_head = (s->beta_head + 1) % (AMB_ALPHA_WINDOW > 1 ? AMB_ALPHA_WINDOW - 1 : 1);
            for (i = 0; i < 4; ++i) s->beta_hist[i][s->beta_head] = beta[i];
        }}
    }}
    if (mode & AMB_MODE_EST) {{
        lti_output(&LTI_EST, s->x_est, in_uy, fh);
        lti_update(&LTI_EST, s->x_est, in_uy, s->scratch);
    }}
#if AMB_HAVE_DOBC
    if (mode & AMB_MODE_DOBC) {{
        lti_update(&LTI_DOBC_R, s->x_dobc_r, in_uy, s->scratch);
        lti_update(&LTI_DOBC_Q, s->x_dobc_q, r0, s->scratch);
    }}
#endif
    /* the IAFC's error, DC-blocked (H(z) = (1 - z^-1) / (1 - rho z^-1)); the blocker runs in every
       mode, so it holds the static load when the IAFC is switched on */
    for (i = 0; i < 4; ++i) ea[i] = {"uo[i]" if spec.objective == "u" else "y[i]"};
#if AMB_HAVE_DCB
    lti_output(&LTI_DCB, s->x_dcb, ea, eb);
    lti_update(&LTI_DCB, s->x_dcb, ea, s->scratch);
#else
    for (i = 0; i < 4; ++i) eb[i] = ea[i];
#endif
    if (mode & AMB_MODE_IAFC) {{
        int32_t lag = s->angle_head - AMB_D2;
        const double on = engaged ? 1.0 : 0.0;
        if (lag < 0) lag += AMB_D2 + 1;
        lti_update(&LTI_F_R, s->x_f_r, raf, s->scratch);
        for (k = 0; k < AMB_N_HARM; ++k) {{
            const double phl = (double)HARM[k] * s->angle_hist[lag];
            const amb_real sa = (amb_real)(sin(phl) * on), ca = (amb_real)(cos(phl) * on);
            for (i = 0; i < 4; ++i) {{
                amb_real pa = eb[i] * sa, pb = eb[i] * ca;
                s->iafc_a[k][i] = s->iafc_a[k][i] + AMB_MINUS_MU * pa;
                s->iafc_b[k][i] = s->iafc_b[k][i] + AMB_MINUS_MU * pb;
            }}
        }}
    }}
    if (s->handover_on && s->handover_k < AMB_HANDOVER_SAMPLES) s->handover_k++;
    s->steps++;

    if (st) {{
        for (i = 0; i < 4; ++i) {{
            st->beta[i] = beta[i]; st->alpha[i] = alpha[i]; st->d_hat[i] = dhat[i]; st->f_hat[i] = fh[i];
            st->u_unsat[i] = u[i];
        }}
        st->handover = sh;
        st->mode = mode;
        st->saturated = sat;
        st->iafc_engaged = engaged;
        st->steps = s->steps;
    }}
}}
"""


def _speed_limit(v: float) -> str:
    """The DOBC's speed limit as a C literal (1e300: valid at every speed, an artefact without a
    schedule)."""
    return "1e300" if not np.isfinite(v) else repr(float(v))


def _info(spec: ControllerSpec, single: bool) -> dict:
    return {
        "precision": "single" if single else "double",
        "dt_s": spec.dt,
        "total_states": spec.total_states,
        "flops_per_step": flops(spec),
        "blocks": {k: {"states": b.nx, "inputs": b.nu, "outputs": b.ny, "schur": b.T is not None, "source": b.source}
                   for k, b in spec.blocks.items()},
        "configuration": spec.configuration, "objective": spec.objective, "mu": spec.mu,
        "harmonics": list(spec.harmonics), "d1": spec.d1, "d2": spec.d2, "engage_hz": spec.engage_hz,
        "dc_block_hz": spec.dc_block_hz, "dobc_speed_max_hz": _speed_limit(spec.dobc_speed_max_hz),
        "residual_notch": {"harmonics": list(spec.notch_h), "mu": list(spec.notch_mu), "on": "speed_hz > 0",
                           "source": spec.notch_source},
        "norm_window": spec.norm_window, "alpha_window": spec.window, "handover_samples": spec.handover_samples,
        "artefacts": {k: {"file": str(p), **spec.headers.get(k, {})} for k, p in spec.files.items()},
    }


def flops(spec: ControllerSpec, blocks: list[str] | None = None) -> dict:
    """Floating-point operations per step, per runtime block (multiply-adds count two)."""
    b = spec.blocks
    out = {}
    for k, blk in b.items():
        out[k] = blk.flops()
    out["decision"] = 4 * (2 * (spec.norm_window - 1) + 2 * (spec.window - 1) + 8) + 2 * b["bank"].ny
    out["iafc_law"] = len(spec.harmonics) * (4 * 8 + 10) + 4 * 4  # products, sums, phase; 4 sin/cos counted as 1 each
    if spec.notch_h:  # per line: phase, sin, cos (1 each); per line and residual: 4 (estimate) + 5 (g mu, two
        # products and sums of the update); per residual: e = r - est, g = 2 e
        k = len(spec.notch_h)
        out["residual_notch"] = 3 * k + b["bank"].ny * (9 * k + 2)
    out["total"] = int(sum(out.values()))
    return out


def _readme(spec: ControllerSpec, single: bool) -> str:
    b = spec.blocks
    rows = "\n".join(f"| `{k}` | {x.nx} | {x.nu} | {x.ny} | {'Schur block-diagonal' if x.T is not None else 'as stored'} "
                     f"| {x.source} |" for k, x in b.items())
    modes = "\n".join(f"| `AMB_MODE_{k}` | {1 << v[0]:#x} | {v[1]} |" for k, v in MODE_BITS.items())
    return f"""# amb_controller: the runtime AMB controller

Generated by `amb deploy` from the artefacts listed in `amb_info()` ({'single' if single else 'double'}
precision).  Do not edit; regenerate.  C99, no heap, no recursion, fixed-size arrays; only
`<math.h>`, `<stdint.h>`, `<string.h>`.

## Use

```c
#include "amb_controller.h"
static amb_state S;            /* amb_sizeof_state() bytes, keep it static */
amb_init(&S, AMB_MODE_LQGI | AMB_MODE_LIFTOFF | AMB_MODE_BANK | AMB_MODE_SAT);
/* every {spec.dt * 1e6:g} us, at the ADC interrupt: */
amb_step(&S, y_um, encoder_angle_rad, speed_hz, u_v, &status);
/* write u_v to the amplifier DACs at the NEXT sample instant */
```

**Timing.** The design includes one sample of computation delay: the command computed from the
measurement of sample k is applied by the amplifiers from sample k+1 for one sample (zero-order
hold).  Latch `u_v` on the next sample clock, not as soon as `amb_step` returns.

**Units.** y in um (sensor axes, the design's sign), u in V (amplifier commands), angle in rad
(the encoder's; only its sine and cosine are used, so it may wrap), speed in Hz (rev/s).

## Blocks and mode word

`s->mode` may be changed between two calls.  A block that is off keeps its state.

| bit | value | block |
|---|---|---|
{modes}

- **Lift-off**: with `AMB_MODE_LIFTOFF` the lift-off LQGi and the LQGi both run on the error
  e = r - y from the start; `u = (1 - s) u_lift + s u_LQGi`, s = 0 until `amb_start_handover()`,
  then a raised cosine to 1 over {spec.handover_samples} samples ({spec.handover_samples * spec.dt:g} s).
  Ramp the reference `amb_set_reference()` from the resting reading to 0 to lift (verify's
  `liftoff_lqgi`).  Clear `AMB_MODE_LIFTOFF` once `status.handover == 1`.
- **Bank**: residuals r = R [u - u0, y] (u0 = the levitation operating point of the healthy record),
  ||r_i||^2 averaged over {spec.norm_window} samples, beta_i = clamp(1e12 (||r_i||^2 - eps_i^2), 0, 1)
  (verify's in-loop realisation of beta = [||r_i|| >= eps_i]; it differs from the step only within
  1e-12 of the threshold), alpha_i = moving average of beta_i over {spec.window} samples (eq. 4.21).
  A detector fires when alpha_i >= the recipe's alarm level.
  While the measured speed is above 0 the residuals are read through the speed-tracking notches
  and the DC tracker of `detect.decision` (adaptive noise canceller on the encoder angle,
  `ambdesign.detect.notch`): per line h in {list(spec.notch_h)} (0: the DC tracker) and residual
  component, e = r - sum (a_h sin(h theta) + b_h cos(h theta)), a_h += 2 mu_h e sin(h theta), b_h
  likewise, mu = {[float(f"{m:.6g}") for m in spec.notch_mu]} ({spec.notch_source}).  At standstill
  (speed 0) r passes unchanged and the weights are held at 0.  So pass the encoder's speed and angle
  with the bank on, as for the IAFC: a spinning rotor's unbalance and runout are synchronous
  residual content, and without the notches the bank false-alarms at speed.
- **DOBC** (needs BANK; {'present' if spec.have_dobc else 'ABSENT: the invert stage refused it'}):
  u -= diag(alpha) d_hat, d_hat = Q r0, r0 the observer residual of [u - u0, y], while the measured
  speed is at most {_speed_limit(spec.dobc_speed_max_hz)} Hz (AMB_DOBC_SPEED_MAX_HZ, invert's speed schedule: the
  speeds the filter passed its checks at; above them the command is not applied).
- **IAFC** (configuration {spec.configuration}, objective {spec.objective}): per harmonic h in {list(spec.harmonics)},
  a <- a - mu sin(h theta(t - d2)) {spec.objective}, b likewise with cos, mu = {spec.mu:.6g}, d2 = {spec.d2};
  r = sum a sin(h theta + h 2 pi f d1 dt) + b cos(...), d1 = {spec.d1}; r through F_R to
  {'the LQGi integrators (r1)' if spec.configuration == 1 else 'the plant input (r2)'}.  It adapts and acts
  while speed >= {spec.engage_hz:g} Hz.  Turning the bit off freezes the weights and removes its output.
  The error it adapts on is DC-blocked ({f"corner {spec.dc_block_hz:g} Hz, H(z) = (1 - z^-1)/(1 - rho z^-1), block `dcb`, run in every mode so that it holds the static load when the IAFC is switched on" if spec.dc_block_hz > 0 else "no blocker: corner 0"}; `ambdesign.afc.sim.dc_block_corner_hz`).
- **Anti-windup** (`AMB_MODE_AW`, OFF by default, OFF in every verify run: verify has none):
  back-calculation.  When SAT clamps a channel, r1 += -g Ki^-1 (u_sat - u) enters the LQGi's
  integrators (the r1 port of eq. 6.3), g = {spec.aw_gain:g}: the integrators move so that the
  next command of the integral action is pulled by g of the excess toward the limit.  Chosen over
  conditional integration because it needs no access to the integrator states (the realisation
  is modal) and acts proportionally instead of switching.

## What matches verify

The compiled double-precision controller run in closed loop with the truth plant reproduces
verify's Python controller to <= 5e-15 relative in u and y over every verify scenario that uses
it (bit for bit for the LQGi, the lift-off hand-over and the IAFC; the bank and the DOBC
residual are one block with input [u - u0, y] here, two in verify's DOBC diagram).  The
modes of those runs:

| verify scenario | mode word | events |
|---|---|---|
| `step_force`, `healthy`, `fault` | LQGI, BANK (EST for f_hat), SAT | at speed (`speed_hz` > 0): speed, encoder angle |
| `liftoff_lqgi` | LQGI, LIFTOFF, SAT | reference ramp; `amb_start_handover()` after settle_s |
| `dobc` | LQGI, BANK, DOBC, SAT | none |
| `spin` (iafc) | LQGI, SAT, then IAFC from the AFC switch-on sample | speed, encoder angle |

The bank and the DOBC read the command actually sent (after SAT; verify never reaches the
limit).  Build with an ISO C mode (`-std=c99`: no FMA contraction) and without `-ffast-math`.

## Realisation

Every LTI block with more than 8 states is in the block-diagonal Schur form of its diagonally
balanced A (1x1 and 2x2 blocks; the simulator's own realisation), stored sparse; the state
vectors (`amb_block_state`) are in that basis.  The same realisation is used in single
precision: each mode's rounding stays in its 2x2 block.

| block | states | inputs | outputs | realisation | from |
|---|---|---|---|---|---|
{rows}

Total states {spec.total_states} (including the moving-average registers: 4 x {spec.norm_window - 1} for the residual
norms, 4 x {spec.window - 1} for alpha, and the IAFC's weights and angle history).  Flops per step with every
block on: {flops(spec)['total']}.  The windowed norm is summed over its register every step (the simulator's
order of summation, needed for the match); a running sum would take about 1 us off the bank.
Phases (encoder angle, regressors, hand-over ramp) are computed in double in both builds: an
unwrapped angle of 10^5 rad has 1e-2 rad resolution in float.

## Build

`make` builds `libamb_controller.a` and `amb_test` (runs 10^5 steps on a synthetic input and
prints the time per step).  Flags: `-std=c99 -O2 -Wall -Wextra -Werror`.  Do not build with
`-ffast-math` (it reorders the sums that match the design to rounding).
"""


def _makefile() -> str:
    return """CC ?= cc
CFLAGS ?= -std=c99 -O2 -Wall -Wextra -Werror
all: libamb_controller.a amb_test
amb_controller.o: amb_controller.c amb_controller.h
\t$(CC) $(CFLAGS) -c amb_controller.c -o amb_controller.o
libamb_controller.a: amb_controller.o
\tar rcs libamb_controller.a amb_controller.o
amb_test: amb_test.c libamb_controller.a
\t$(CC) $(CFLAGS) amb_test.c libamb_controller.a -lm -o amb_test
test: amb_test
\t./amb_test
clean:
\trm -f amb_controller.o libamb_controller.a amb_test
.PHONY: all test clean
"""


def _test_program() -> str:
    return """/* amb_test.c: smoke test and timing of amb_step (generated by amb deploy). */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <time.h>
#include "amb_controller.h"

static amb_state S;

int main(void)
{
    double y[4], u[4], t0, t1;
    amb_status st;
    struct timespec a, b;
    long k, n = 100000;
    int i;
    amb_init(&S, AMB_MODE_DEFAULT | AMB_MODE_DOBC * AMB_HAVE_DOBC | AMB_MODE_IAFC);
    clock_gettime(CLOCK_MONOTONIC, &a);
    for (k = 0; k < n; ++k) {
        for (i = 0; i < 4; ++i) y[i] = 0.1 * sin(0.001 * (double)k + i);
        amb_step(&S, y, 0.05 * (double)k, 100.0, u, &st);
        for (i = 0; i < 4; ++i)
            if (!(u[i] == u[i])) { printf("FAIL: non-finite command at step %ld\\n", k); return 1; }
    }
    clock_gettime(CLOCK_MONOTONIC, &b);
    t0 = (double)a.tv_sec + 1e-9 * (double)a.tv_nsec;
    t1 = (double)b.tv_sec + 1e-9 * (double)b.tv_nsec;
    printf("OK: %ld steps, %.3f us per step, u = %g %g %g %g\\n", n, 1e6 * (t1 - t0) / (double)n, u[0], u[1], u[2], u[3]);
    return 0;
}
"""


def generate(spec: ControllerSpec, out: Path, precision: str = "double") -> Path:
    if precision not in ("double", "single"):
        raise ValueError(f"precision must be double or single, not {precision!r}")
    single = precision == "single"
    if single:
        check_single(spec)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "amb_controller.h").write_text(_header(spec, single))
    (out / "amb_controller.c").write_text(_source(spec, single))
    (out / "README.md").write_text(_readme(spec, single))
    (out / "Makefile").write_text(_makefile())
    (out / "amb_test.c").write_text(_test_program())
    return out
