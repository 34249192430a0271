"""Stage ``identify`` (thesis ch. 2.1): closed-loop PRBS -> MIMO ARX -> state space (-> reduced
order), checked against the validation record and the sine-sweep FRD.  The records' operating
point (the command holding the rotor against gravity, and its drift) is removed before the fit
(``identify.detrend``, :func:`ambdesign.identify.model.detrend_record`).

Reads from ``plant.h5`` only what a rig gives (``experiments/*`` and the initial controller
``systems/initial``).  The truth models are read afterwards for the metrics prefixed ``truth_``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..artefact import System
from ..artefacts import IdentifyArtefact, PlantArtefact, frd_group, sweep_frd, truth_label
from ..bench.spindle import INPUT_NAMES, INPUT_UNITS, OUTPUT_NAMES, OUTPUT_UNITS
from ..errors import DataError
from ..figures import identify as figs
from ..figures import Drawing, in_background
from ..identify import validate as val
from ..identify.arx import check_record
from ..identify.model import (check_model, check_truth, detrend_record, identify_model, model_response,
                              remove_synchronous, select_and_identify_with_speed, unchecked_zeta_max)
from ..identify.speed import check_models_at_speed
from ..identify.order import MODE_RULE, SCORE_COLUMNS
from ..identify.order import Data as OrderData
from .context import StageContext

__all__ = ["identify_model", "run"]  # identify_model: benchmarks use it


@dataclass
class _Inputs:
    src: Path
    dt: float
    plant: PlantArtefact  # what a rig gives: the records, the sweep, the initial controller
    K: object  # the initial controller (control.StateSpace)
    f: np.ndarray  # sweep frequencies (Hz)
    P: np.ndarray  # sweep FRD (F, 4, 4)
    truth: tuple | None  # labelled truth (A, B, C, D) at 0 Hz, for the truth_ metrics only


def _truth_check(ctx: StageContext, inp, H, mc, fd, metrics: dict):
    """Labelled truth check (the bench's or the user's plant file): metrics only, no design use;
    None without a truth."""
    if inp.truth is None:
        return None
    tc = check_truth(H, mc.unstable_poles_hz, inp.truth, fd, inp.dt)
    metrics.update(truth_unstable_poles_hz=tc.unstable_poles_hz.tolist(),
                   truth_unstable_pole_error_percent=tc.pole_error_percent, truth_frd_error_db=tc.frd_error_db)
    ctx.log(f"truth check: unstable poles {np.round(mc.unstable_poles_hz, 1)} Hz vs "
            f"{np.round(tc.unstable_poles_hz, 1)} Hz ({tc.pole_error_percent:.1f} %)")
    return tc


def run(ctx: StageContext) -> Path:
    spec = ctx.recipe.identify
    inp = _read_inputs(ctx)
    pl, dt, f = inp.plant, inp.dt, inp.f
    u, y = pl.prbs["u"], pl.prbs["y"]
    for na in spec.na_tried:
        check_record(u, y, na, na if spec.nb == "auto" else spec.nb, spec.nk, name=f"{inp.src}: experiments/prbs")
    u0, y0 = u, y
    u, y = detrend_record(spec.detrend, u, y)  # the fit is of deviations from the operating point
    d = OrderData(inp.K, pl.validation["excitation"], pl.validation["y"], f, inp.P, tuple(spec.frd_band_hz), dt,
                  pl.sweep.get("log_spaced"))  # the medians' points; absent (a measured sweep): every point
    ctx.log(f"ARX na in {spec.na_tried} (nb {spec.nb}, nk={spec.nk}), order {spec.order}, on {len(u)} samples")
    sel, model, hsv, ms = select_and_identify_with_speed(u, y, spec, d, _speed_record(inp, spec), with_full=True)
    arx, full = sel.arx, sel.full
    n = model[0].shape[0]
    ctx.log(f"{sel.rule}: ARX(na={sel.na}, nb={sel.nb}, nk={spec.nk}) realised {full[0].shape[0]} states"
            + (f", reduced to {n}" if n < full[0].shape[0] else ""))
    _log_mode_rule(ctx, sel)
    mc = check_model(model, inp.K, pl.validation["excitation"], pl.validation["y"], f, inp.P, dt, spec.frd_band_hz,
                     d.log_spaced)
    metrics = {
        "n_states": int(n),
        "arx_states": int(full[0].shape[0]),
        "validation_fit_percent": mc.fit_percent.tolist(),
        "validation_method": "closed-loop simulation of the model with the initial controller, driven by the recorded excitation",
        "frd_error_db": [mc.frd_error_db_median, mc.frd_error_db_max],
        "frd_error_db_median": mc.frd_error_db_median,
        "frd_error_db_max": mc.frd_error_db_max,
        "unstable_poles_hz": mc.unstable_poles_hz.tolist(),
        "flexible_modes_hz": mc.flexible_modes_hz,
        "arx_residual_std_um": arx.residual_std.tolist(),
        **_record_metrics(spec, u0 - u, y0 - y),
        **_order_metrics(spec, sel),
        **sel.delay_choice.metrics(),
    }
    fd, H = model_response(model, spec.frd_band_hz, dt)
    tc = _truth_check(ctx, inp, H, mc, fd, metrics)
    # drawn on a worker process while the model at speed is identified (the figure costs as much)
    bode = in_background(figs.identify_bode, ctx.figures / "identify_bode.png", ctx.recipe.name, fd, H, n, f, inp.P,
                         None if tc is None else tc.P_truth) if ctx.figures_on else Drawing()
    try:
        art = IdentifyArtefact(metrics=metrics, model=_system(model, dt), arx_realisation=_system(full, dt),
                               arx={"A": np.array(arx.A), "B": np.array(arx.B), "nk": np.array(arx.nk)},
                               reduction={"hankel_singular_values": hsv, "na_scores": sel.na_table(),
                                          "order_scores": sel.order_table()}, frd=frd_group(f, inp.P))
        if ms is not None:
            _model_at_speed(ctx, inp, art, ms)
    finally:
        bode.wait()
    return art.write(ctx.out_dir, recipe_sha256=ctx.recipe_hash, inputs=ctx.input_files)


def _log_mode_rule(ctx: StageContext, sel) -> None:
    """The log line of step 3 of the order rule (:data:`MODE_RULE`), where it dropped or kept a
    mode above the top of what the sweep checks."""
    oc = sel.order_choice
    if sel.mode_filter is not None:
        ctx.log(f"{MODE_RULE}: dropped the real poles z < 0 (at the Nyquist frequency) at {np.round(oc.dropped_hz, 0)} Hz "
                f"from the {oc.order}-state cut (above {oc.f_top_hz:g} Hz, the top of what the sweep checks; the fit and "
                "FRD bounds hold without them)")
    if oc is not None and len(oc.unchecked_kept_hz):
        ctx.log(f"{MODE_RULE}: the model keeps modes at {np.round(oc.unchecked_kept_hz, 0)} Hz above {oc.f_top_hz:g} Hz "
                "(the top of what the sweep checks) that no rig measurement confirms (unchecked_modes_hz)")


def _record_metrics(spec, du: np.ndarray, dy: np.ndarray) -> dict:
    """The record rule and what it removed: the mean of the removed part of u (V) and y (um) per
    channel (the operating point) and, under 'linear', its change over the record."""
    m = {"record_detrend": spec.detrend}
    if spec.detrend != "none":
        m.update(record_offset_u_v=du.mean(axis=0).tolist(), record_offset_y_um=dy.mean(axis=0).tolist())
    if spec.detrend == "linear":
        m.update(record_drift_u_v=(du[-1] - du[0]).tolist(), record_drift_y_um=(dy[-1] - dy[0]).tolist())
    return m


def _order_metrics(spec, sel) -> dict:
    """Which rule chose na, nb and the order, the values it chose and its bounds (the candidates'
    scores are the datasets reduction/na_scores and reduction/order_scores, columns
    ``order_score_columns``)."""
    m = {"order_rule": sel.rule, "na_chosen": sel.na, "nb_chosen": sel.nb,
         "order_chosen": sel.full[0].shape[0] if sel.order is None else sel.order}
    if sel.rule != "recipe":
        m.update(na_source="auto" if spec.na == "auto" else "recipe",
                 order_source="auto" if spec.order == "auto" else "recipe", order_score_columns=", ".join(SCORE_COLUMNS))
    if sel.bounds is not None:
        m.update(order_fit_min_percent=sel.bounds.fit_min, order_frd_max_db=sel.bounds.frd_max)
        if sel.bounds.worst_max is not None:
            m.update(order_frd_worst_max_relative=sel.bounds.worst_max)
        m.update({f"order_{k}": getattr(spec, k) for k in ("fit_error_ratio", "frd_error_ratio")
                  if getattr(spec, k) is not None})
    if sel.na_choice is not None:
        m.update(na_candidates=[int(s.na) for s in sel.na_choice.scores],
                 order_pole_filter_applied=int(sel.na_choice.pole_filter_applied))
    if sel.order_choice is not None:
        oc = sel.order_choice
        m.update(order_hsv_cuts=[oc.n_unstable + k for k in oc.cuts], order_hsv_gap_ratio=spec.hsv_gap_ratio)
        m.update(_mode_rule_metrics(spec, oc))
    return m


def _mode_rule_metrics(spec, oc) -> dict:
    """Step 3 of the order rule (:data:`ambdesign.identify.order.MODE_RULE`): the top of the band
    the sweep checks, the damping below which a mode above it is unchecked, the modes dropped
    from the chosen cut (Hz, one entry per eigenvalue) and the states they took, and the
    unchecked modes the design model keeps (``unchecked_modes_hz``: complex pairs above the
    sweep, or Nyquist poles the bounds need; no rig measurement confirms them)."""
    zeta = unchecked_zeta_max(spec)
    if zeta is None:
        return {"order_mode_rule": "off"}
    return {"order_mode_rule": MODE_RULE, "order_checked_top_hz": oc.f_top_hz, "order_unchecked_zeta_max": zeta,
            "order_modes_dropped_hz": np.round(oc.dropped_hz, 1).tolist(),
            "order_states_dropped": int(oc.scores[-1].states_dropped) if oc.scores and len(oc.dropped_hz) else 0,
            "unchecked_modes_hz": np.round(oc.unchecked_kept_hz, 1).tolist()}


def _speed_record(inp: _Inputs, spec) -> tuple | None:
    """The spinning PRBS record as :func:`ambdesign.identify.model.model_at_speed` takes it (its
    synchronous content is removed with the record rule, at least the constant), or None."""
    rec = inp.plant.prbs_at_speed
    if not rec:
        return None
    return (rec["angle_rad"], rec["u"], rec["y"], "constant" if spec.detrend == "none" else spec.detrend,
            f"{inp.src}: the PRBS record at speed")


def _model_at_speed(ctx: StageContext, inp: _Inputs, art: IdentifyArtefact, ms):
    """The model at speed and the full ARX realisation it was cut from, ``ms`` ((A, B, C, D) each),
    identified from the spinning record with the orders chosen at standstill
    (:func:`ambdesign.identify.model.model_at_speed`: the synchronous unbalance and runout and their
    second harmonics regressed out along the encoder angle first; they are no response to the
    excitation, and left in they bias the ARX fit), into the artefact, with both checked against
    that record's own estimate near the spin speed (:mod:`ambdesign.identify.speed`)."""
    rec, (ms, full) = inp.plant.prbs_at_speed, ms
    v = float(rec["speed_hz"])
    art.model_at_speed, art.arx_realisation_at_speed = _system(ms, inp.dt), _system(full, inp.dt)
    metrics = art.metrics
    metrics["speed_model_hz"] = v
    metrics["speed_model_unstable_poles_hz"] = val.unstable_poles_hz(ms[0], inp.dt).tolist()
    spec = ctx.recipe.identify
    ua, ya = remove_synchronous(rec["angle_rad"], rec["u"], rec["y"], detrend=_speed_record(inp, spec)[3])
    chk = check_models_at_speed({"model_at_speed": ms, "arx_realisation_at_speed": full}, rec["excitation"], ua, ya,
                                v, inp.dt, spec.speed_check_band_fraction)
    metrics.update({f"speed_record_error_{k}": e for k, e in chk.errors.items()})
    metrics.update(speed_record_noise=chk.noise, speed_record_band_hz=list(chk.band_hz),
                   speed_record_resolution_hz=chk.resolution_hz, speed_record_closest=chk.best())
    ctx.log(f"model at {v:g} Hz spin from the spinning PRBS record ({ms[0].shape[0]} states, harmonics 1 and 2 of "
            "the encoder angle removed); against that record's own estimate over "
            f"{chk.band_hz[0]:.0f}-{chk.band_hz[1]:.0f} Hz: median relative error {chk.errors['model_at_speed']:.3f}, "
            f"its full ARX realisation ({full[0].shape[0]} states) {chk.errors['arx_realisation_at_speed']:.3f} "
            f"(the estimate's own scatter {chk.noise:.3f})")


def _system(m, dt: float) -> System:
    return System.from_matrices(*m, dt, INPUT_NAMES, OUTPUT_NAMES, INPUT_UNITS, OUTPUT_UNITS)


def _read_inputs(ctx: StageContext) -> _Inputs:
    src = ctx.input_files["plant"]
    plant = PlantArtefact.read(src)
    if plant.dt_s is None:
        raise DataError(f"{src}: holds no experiments (no sample period recorded); re-run `amb plant`")
    dt = float(plant.dt_s)
    if abs(dt - ctx.recipe.dt_s) > 1e-12 * dt:
        raise DataError(f"{src}: experiments were recorded at dt = {dt} s, the recipe's dt_s is {ctx.recipe.dt_s} s")
    truth = plant.truth_models().get(truth_label(0.0))
    f, P = sweep_frd(plant.sweep)
    return _Inputs(src, dt, plant, plant.initial.to_control(), f, P, truth)
