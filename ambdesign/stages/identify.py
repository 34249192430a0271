"""Stage ``identify`` (thesis ch. 2.1): closed-loop PRBS -> MIMO ARX -> state space (-> reduced
order), checked against the validation record and the sine-sweep FRD.

Reads from ``plant.h5`` only what a rig gives (``experiments/*`` and the initial controller
``systems/initial``).  The truth models are read afterwards for the metrics prefixed ``truth_``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..artefact import System, read_artefact, write_artefact
from ..bench.spindle import INPUT_NAMES, INPUT_UNITS, OUTPUT_NAMES, OUTPUT_UNITS
from ..errors import DataError
from ..figures import bode_grid
from ..identify import validate as val
from ..identify.arx import check_record, fit_arx, realise
from ..identify.reduce import balanced_truncation_unstable
from ..lti import freqresp
from ..recipe import Recipe, section_sha256
from .context import StageContext

SCHEMA = "ambdesign.identify"
EXPERIMENTS = ["experiments/prbs/u", "experiments/prbs/y", "experiments/validation/y",
               "experiments/validation/excitation", "experiments/sweep/freq_hz", "experiments/sweep/P_re",
               "experiments/sweep/P_im", "experiments/dt_s"]


def recipe_hash(r: Recipe) -> str:
    return section_sha256(r.identify)


def identify_model(u: np.ndarray, y: np.ndarray, na: int, nb: int, nk: int, order: int | None):
    """ARX fit, observer-form realisation and optional reduction; returns (arx, full, model, hsv)."""
    arx = fit_arx(u, y, na, nb, nk)
    full = realise(arx)
    if order is None or order >= full[0].shape[0]:
        return arx, full, full, np.zeros(0)
    Ar, Br, Cr, Dr, hsv = balanced_truncation_unstable(*full, order)
    return arx, full, (Ar, Br, Cr, Dr), hsv


def run(ctx: StageContext) -> Path:
    spec = ctx.recipe.identify
    src = ctx.input_files["plant"]
    plant = read_artefact(src, "ambdesign.plant", required=EXPERIMENTS, required_systems=["initial"])
    d = plant.data
    dt = float(d["experiments/dt_s"])
    if abs(dt - ctx.recipe.dt_s) > 1e-12 * dt:
        raise DataError(f"{src}: experiments were recorded at dt = {dt} s, the recipe's dt_s is {ctx.recipe.dt_s} s")
    u, y = d["experiments/prbs/u"], d["experiments/prbs/y"]
    check_record(u, y, spec.na, spec.nb, spec.nk, name=f"{src}: experiments/prbs")
    ctx.log(f"ARX(na={spec.na}, nb={spec.nb}, nk={spec.nk}) on {len(u)} samples")
    arx, full, model, hsv = identify_model(u, y, spec.na, spec.nb, spec.nk, spec.order)
    A, B, C, D = model
    ctx.log(f"realised {full[0].shape[0]} states" + (f", reduced to {A.shape[0]}" if A.shape[0] < full[0].shape[0] else ""))
    K = plant.systems["initial"].to_control()
    fit = val.closed_loop_fit(model, K, d["experiments/validation/excitation"], d["experiments/validation/y"], dt)
    f = d["experiments/sweep/freq_hz"]
    P = d["experiments/sweep/P_re"] + 1j * d["experiments/sweep/P_im"]
    med, mx, _ = val.frd_error_db(model, f, P, dt, spec.frd_band_hz)
    uns = val.unstable_poles_hz(A, dt)
    metrics = {
        "n_states": int(A.shape[0]),
        "arx_states": int(full[0].shape[0]),
        "validation_fit_percent": fit.tolist(),
        "validation_method": "closed-loop simulation of the model with the initial controller, driven by the recorded excitation",
        "frd_error_db": [med, mx],
        "frd_error_db_median": med,
        "frd_error_db_max": mx,
        "unstable_poles_hz": uns.tolist(),
        "flexible_modes_hz": np.round(val.flexible_modes_hz(A, dt), 1).tolist(),
        "arx_residual_std_um": arx.residual_std.tolist(),
    }
    # labelled truth check (the bench's or the user's plant file): metrics only, no design use
    truth = plant.systems.get("truth_0hz")
    fd = np.geomspace(spec.frd_band_hz[0], spec.frd_band_hz[1], 400)
    curves = [dict(f=fd, H=freqresp(model, fd, dt), label=f"identified ({A.shape[0]} states)", style=dict(lw=1.0)),
              dict(f=f, H=P, label="sine-sweep FRD", style=dict(ls="none", marker=".", ms=3))]
    if truth is not None:
        Tm = (truth.A, truth.B, truth.C, truth.D)
        tu = val.unstable_poles_hz(truth.A, dt)
        Pt = freqresp(Tm, fd, dt)
        e = np.abs(20 * np.log10(np.abs(freqresp(model, fd, dt)) / np.abs(Pt)))
        metrics.update(
            truth_unstable_poles_hz=tu.tolist(),
            truth_unstable_pole_error_percent=val.pole_error_percent(uns, tu),
            truth_frd_error_db=[float(np.median(e)), float(np.max(e))],
        )
        curves.append(dict(f=fd, H=Pt, label="high-order plant (truth)", style=dict(lw=0.7, ls="--", color="k")))
        ctx.log(f"truth check: unstable poles {np.round(uns, 1)} Hz vs {np.round(tu, 1)} Hz "
                f"({metrics['truth_unstable_pole_error_percent']:.1f} %)")
    bode_grid(ctx.figures / "identify_bode.png", curves,
              f"{ctx.recipe.name}: identified model vs sine-sweep FRD and truth (Fig. 2.3)")
    systems = {
        "model": System.from_matrices(A, B, C, D, dt, INPUT_NAMES, OUTPUT_NAMES, INPUT_UNITS, OUTPUT_UNITS),
        "arx_realisation": System.from_matrices(*full, dt, INPUT_NAMES, OUTPUT_NAMES, INPUT_UNITS, OUTPUT_UNITS),
    }
    if "experiments/prbs_at_speed/u" in d:
        # a model at speed from the spinning record: the synchronous unbalance and runout (and their
        # second harmonics) are regressed out along the encoder angle first; they are no response
        # to the excitation, and left in they bias the ARX fit
        ua, ya = d["experiments/prbs_at_speed/u"], d["experiments/prbs_at_speed/y"]
        ang = d["experiments/prbs_at_speed/angle_rad"]
        X = np.column_stack([np.sin(ang), np.cos(ang), np.sin(2 * ang), np.cos(2 * ang), np.ones_like(ang)])
        ua = ua - X @ np.linalg.lstsq(X, ua, rcond=None)[0]
        ya = ya - X @ np.linalg.lstsq(X, ya, rcond=None)[0]
        check_record(ua, ya, spec.na, spec.nb, spec.nk, name=f"{src}: experiments/prbs_at_speed")
        _, _, ms, _ = identify_model(ua, ya, spec.na, spec.nb, spec.nk, spec.order)
        v = float(d["experiments/prbs_at_speed/speed_hz"])
        systems["model_at_speed"] = System.from_matrices(*ms, dt, INPUT_NAMES, OUTPUT_NAMES, INPUT_UNITS, OUTPUT_UNITS)
        metrics["speed_model_hz"] = v
        metrics["speed_model_unstable_poles_hz"] = val.unstable_poles_hz(ms[0], dt).tolist()
        ctx.log(f"model at {v:g} Hz spin from the spinning PRBS record ({ms[0].shape[0]} states, harmonics 1 and 2 of "
                "the encoder angle removed)")
    data = {"arx/A": np.array(arx.A), "arx/B": np.array(arx.B), "arx/nk": np.array(arx.nk),
            "reduction/hankel_singular_values": hsv, "frd/freq_hz": f, "frd/P_re": P.real, "frd/P_im": P.imag}
    return write_artefact(ctx.out_dir / "identify.h5", SCHEMA, recipe_sha256=ctx.recipe_hash, inputs=ctx.input_files,
                          metrics=metrics, systems=systems, data=data)
