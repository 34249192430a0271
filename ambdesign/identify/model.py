"""The identification of ch. 2.1 as the identify stage runs it: ARX fit, realisation and
reduction of a record; the synchronous content of a spinning record removed first; and the
checks of the model against the validation record, the sine sweep and (labelled) the truth."""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np

from ..lti import freqresp
from . import order as order_rule
from . import validate as val
from .arx import fit_arx, realise
from .reduce import DelayChoice, truncate_keeping_delay


def identify_model(u: np.ndarray, y: np.ndarray, na: int, nb: int, nk: int, order: int | None):
    """MIMO ARX least squares, block observer-form realisation and optional reduction.

    Parameters
    ----------
    u, y : (N, 4) arrays
        Closed-loop record: total command (V) and measured output (um).
    na, nb, nk : int
        ARX orders and input delay (samples).
    order : int or None
        States kept by balanced truncation of the stable part (unstable part kept exactly; the
        computation delay kept by :func:`ambdesign.identify.reduce.truncate_keeping_delay`);
        None or >= the realisation's order keeps the full realisation.

    Returns
    -------
    (arx, full, model, hsv)
        The ARXModel, the full realisation (A, B, C, D), the model used downstream (A, B, C, D)
        and the Hankel singular values of the stable part (empty when not reduced).
    """
    arx = fit_arx(u, y, na, nb, nk)
    full = realise(arx)
    return (arx, full, *reduced(full, order))


def reduced(full, order: int | None, mode_filter=None):
    """(model, hsv): ``full`` (A, B, C, D) reduced to ``order`` states as :func:`identify_model`
    does (None or >= its order: ``full`` itself and no Hankel singular values), then, with
    ``mode_filter`` (:class:`ambdesign.identify.order.ModeFilter`, step 3 of the order rule), its
    modes above the band the sweep checks dropped."""
    return reduced_with_choice(full, order, mode_filter)[:2]


def reduced_with_choice(full, order: int | None, mode_filter=None):
    """(model, hsv, choice): :func:`reduced` and the
    :class:`~ambdesign.identify.reduce.DelayChoice` of the reduction
    (:func:`~ambdesign.identify.reduce.truncate_keeping_delay`: plain balanced truncation, or
    the one-sample computation delay of an nk >= 2 realisation kept where plain truncation
    leaves only a residue of C B = 0)."""
    if order is None or order >= full[0].shape[0]:
        model, hsv, choice = full, np.zeros(0), DelayChoice(int(not np.any(full[2] @ full[1])), float("nan"),
                                                            "not_reduced")
    else:
        *model, hsv, choice = truncate_keeping_delay(*full, order)
        model = tuple(model)
    return (model if mode_filter is None else mode_filter.apply(model)[0]), hsv, choice


def _reduce_selection(sel):
    """(sel, model, hsv): the model the selection ``sel`` chooses (:func:`reduced_with_choice`),
    its reduction's choice recorded in ``sel.delay_choice``."""
    model, hsv, sel.delay_choice = reduced_with_choice(sel.full, sel.order, sel.mode_filter)
    return sel, model, hsv


def select_and_identify(u, y, spec, d):
    """The identify stage's ARX orders and reduced order by :func:`ambdesign.identify.order.select_orders`
    under the recipe's ``identify`` section ``spec`` (``auto`` or explicit values), on the
    identification record (u, y) and the rig-visible data ``d`` (:class:`order.Data`).

    Returns (selection, model, hsv)."""
    sel = order_rule.select_orders(u, y, spec.nk, spec.na_tried, spec.nb, spec.order, d,
                                   spec.fit_tolerance_percent, spec.frd_tolerance_db, spec.hsv_gap_ratio,
                                   spec.fit_error_ratio, spec.frd_error_ratio, unchecked_zeta_max(spec))
    return _reduce_selection(sel)


def unchecked_zeta_max(spec) -> float | None:
    """The damping below which step 3 of the order rule drops a mode above the band the sweep
    checks: the recipe's ``identify.unchecked_mode_zeta_max`` (default
    :data:`ambdesign.identify.order.UNCHECKED_ZETA_MAX`, 0.05; None: step 3 off); a spec object
    without the key (a test's stand-in) gets the default."""
    return getattr(spec, "unchecked_mode_zeta_max", order_rule.UNCHECKED_ZETA_MAX)


def model_at_speed(angle_rad, u, y, detrend: str, na: int, nb: int, nk: int, order: int | None, name: str,
                   with_full: bool = False):
    """The model (A, B, C, D) of a spinning PRBS record with the given orders: the synchronous
    unbalance and runout (and their second harmonics) regressed out along the encoder angle
    ``angle_rad`` with the record rule ``detrend`` (:func:`remove_synchronous`), the record
    checked (:func:`~ambdesign.identify.arx.check_record`, ``name`` in its message), then
    :func:`identify_model`.  With ``with_full``: (that model, the full ARX realisation it was
    reduced from), the second for the check of :mod:`ambdesign.identify.speed` (the order was
    chosen at standstill; at speed it may cut a mode next to the spin tone)."""
    from .arx import check_record

    ua, ya = remove_synchronous(angle_rad, u, y, detrend=detrend)
    check_record(ua, ya, na, nb, nk, name=name)
    _, full, model, _ = identify_model(ua, ya, na, nb, nk, order)
    return (model, full) if with_full else model


def fixed_orders(spec) -> tuple[int, int, int | None] | None:
    """(na, nb, order) when the recipe's ``identify`` section ``spec`` fixes them all (one na,
    an explicit order), so that :func:`select_and_identify` can only return them; None when a
    rule chooses (``na: auto`` with several candidates, or ``order: auto``)."""
    if len(spec.na_tried) != 1 or spec.order == "auto":
        return None
    na = int(spec.na_tried[0])
    return na, (na if spec.nb == "auto" else int(spec.nb)), spec.order


def _finish_under_spec(step, u, y, spec, d):
    """(selection, model, hsv): :func:`ambdesign.identify.order.finish_selection` after the na
    step ``step`` under the recipe's ``identify`` section ``spec``, and the model it selects, as
    :func:`select_and_identify` returns them."""
    sel = order_rule.finish_selection(step, u, y, spec.nk, spec.order, d, spec.fit_tolerance_percent,
                                      spec.frd_tolerance_db, spec.hsv_gap_ratio, spec.fit_error_ratio,
                                      spec.frd_error_ratio, unchecked_zeta_max(spec))
    return _reduce_selection(sel)


def full_at_speed(angle_rad, u, y, detrend: str, na: int, nb: int, nk: int, name: str):
    """The full ARX realisation (A, B, C, D) that :func:`model_at_speed` cuts its model from
    (the same steps up to the reduction)."""
    from .arx import check_record

    ua, ya = remove_synchronous(angle_rad, u, y, detrend=detrend)
    check_record(ua, ya, na, nb, nk, name=name)
    return realise(fit_arx(ua, ya, na, nb, nk))


def select_and_identify_with_speed(u, y, spec, d, at_speed: tuple | None, with_full: bool = False):
    """(selection, model, hsv, model at speed or None): :func:`select_and_identify` on the
    identification record and, with ``at_speed`` (the :func:`model_at_speed` arguments after
    the orders: angle, u, y, detrend rule, record name), the model of the spinning record with
    the orders chosen (with ``with_full``: the pair of :func:`model_at_speed`'s ``with_full``).

    The fits that do not depend on each other run as two tasks of
    :func:`ambdesign.runtime.run_independent` (two forked workers, or one after the other here);
    each computes exactly what it computes alone.  Where the recipe fixes the orders
    (:func:`fixed_orders`) they are the whole standstill selection and the model at speed.
    Where a rule chooses them, na is chosen first (the candidates' scores), then the refit of
    the chosen na with the reduced order's choice and the ARX fit of the spinning record with
    that na run beside each other, and the latter is cut to the chosen order here (what
    :func:`model_at_speed` does).  Measured on the default recipe (issue 19): 1.0 s and 1.0 s
    CPU, one after the other before."""
    from ..runtime import run_independent

    fixed = fixed_orders(spec)
    if at_speed is None:
        sel, model, hsv = select_and_identify(u, y, spec, d)
        return sel, model, hsv, None
    ang, ua, ya, rule, name = at_speed
    spec = spec.model_copy()  # a plain copy of the section crosses to the worker (a view of the recipe does not pickle)
    if fixed is None:
        step = order_rule.choose_na_step(u, y, spec.nk, spec.na_tried, spec.nb, spec.order, d,
                                         spec.fit_tolerance_percent, spec.frd_tolerance_db, spec.fit_error_ratio,
                                         spec.frd_error_ratio)
        (sel, model, hsv), full = run_independent([(_finish_under_spec, (step, u, y, spec, d)),
                                                   (full_at_speed, (ang, ua, ya, rule, step.na, step.nb, spec.nk, name))])
        ms = reduced(full, sel.order, sel.mode_filter)[0]  # at speed too: no rig check above the sweep either
        return sel, model, hsv, ((ms, full) if with_full else ms)
    na, nb, order = fixed
    (sel, model, hsv), ms = run_independent([(select_and_identify, (u, y, spec, d)),
                                             (model_at_speed, (ang, ua, ya, rule, na, nb, spec.nk, order, name, with_full))])
    assert (sel.na, sel.nb, sel.order) == (na, nb, order), "fixed_orders disagrees with select_orders"
    return sel, model, hsv, ms


#: the record rules of :func:`detrend_record`: what is removed from each channel before the fit
DETREND_RULES = ("linear", "constant", "none")


def _trend_columns(n: int, kind: str) -> np.ndarray:
    """(n, 0..2) regressors of the record rule ``kind``: [1, t] (t centred, scaled to [-1, 1]),
    [1] or none."""
    if kind not in DETREND_RULES:
        raise ValueError(f"detrend rule {kind!r} is not one of {DETREND_RULES}")
    cols = {"linear": 2, "constant": 1, "none": 0}[kind]
    t = np.linspace(-1.0, 1.0, n)
    return np.column_stack([np.ones(n), t][:cols]) if cols else np.zeros((n, 0))


def detrend_record(kind: str, *signals: np.ndarray) -> list[np.ndarray]:
    """Each (N, k) record with its operating point removed before the ARX fit (thesis ch. 2.1:
    the ARX model of eq. (2.1) relates *deviations* from the operating point).

    The closed loop holds the rotor against gravity (and the sensor offsets) with a constant
    command that is no response to the excitation: on a 20 kg rotor it is 0.9 V on each coil
    against a 0.35 V PRBS spread.  Left in, the least squares reads it as a static pair
    (u = 0.9 V, y = 0) the plant must reproduce, which its rigid-body (unstable) poles cannot,
    and bends the fit below the first unstable pole (issue 14: 30-99 % FRD error below 70 Hz on
    the soft zoo spindles, fake unstable poles at every na).

    Parameters
    ----------
    kind : {"linear", "constant", "none"}
        ``linear``: each channel's least-squares line (the operating point and a slow drift);
        ``constant``: each channel's mean; ``none``: the record as recorded.
    *signals : (N, k) arrays
        The record's channels (u in V, y in um), all of one length N.

    Returns
    -------
    list of (N, k) arrays
        The signals less their least-squares fit on the rule's regressors.
    """
    out = []
    for s in signals:
        X = _trend_columns(len(s), kind)
        out.append(s - X @ np.linalg.lstsq(X, s, rcond=None)[0] if X.shape[1] else np.array(s, float))
    return out


def remove_synchronous(angle_rad: np.ndarray, *signals: np.ndarray, detrend: str = "constant") -> list[np.ndarray]:
    """Each (N, k) signal with its least-squares fit on sin/cos of the encoder angle and of twice
    it, and the regressors of the record rule ``detrend`` (:func:`detrend_record`; "constant":
    the offset only), removed in one least-squares fit: the unbalance and runout (and their second
    harmonics) of a spinning record are no response to the excitation and would bias the ARX
    fit, as would its operating point."""
    X = np.column_stack([np.sin(angle_rad), np.cos(angle_rad), np.sin(2 * angle_rad), np.cos(2 * angle_rad),
                         _trend_columns(len(angle_rad), detrend)])
    return [s - X @ np.linalg.lstsq(X, s, rcond=None)[0] for s in signals]


@dataclass
class ModelCheck:
    """Rig-visible checks of an identified model: closed-loop validation fit (percent, per
    output), FRD error against the sweep (dB: median, max in the band), unstable poles and
    flexible modes (Hz, the modes rounded to 0.1 Hz)."""

    fit_percent: np.ndarray
    frd_error_db_median: float
    frd_error_db_max: float
    unstable_poles_hz: np.ndarray
    flexible_modes_hz: list


def check_model(model, K: ct.StateSpace, excitation: np.ndarray, y_val: np.ndarray, f_hz: np.ndarray,
                P: np.ndarray, dt: float, band_hz, log_spaced: np.ndarray | None = None) -> ModelCheck:
    """The checks of :class:`ModelCheck` for ``model`` (A, B, C, D) with the initial controller
    ``K``, the validation record (excitation (N, 4) V, y (N, 4) um) and the sweep FRD ``P``
    (F, 4, 4) at ``f_hz`` compared inside ``band_hz`` (the median over the ``log_spaced`` points,
    :func:`ambdesign.identify.validate.frd_error_db`)."""
    fit = val.closed_loop_fit(model, K, excitation, y_val, dt)
    med, mx, _ = val.frd_error_db(model, f_hz, P, dt, band_hz, log_spaced)
    A = model[0]
    return ModelCheck(fit, med, mx, val.unstable_poles_hz(A, dt), np.round(val.flexible_modes_hz(A, dt), 1).tolist())


def model_response(model, band_hz, dt: float, n: int = 400) -> tuple[np.ndarray, np.ndarray]:
    """(f_hz (n,), H (n, 4, 4)): the model's frequency response on a log grid over ``band_hz``
    (the grid of the truth check and of the identify figure)."""
    f = np.geomspace(band_hz[0], band_hz[1], n)
    return f, freqresp(model, f, dt)


@dataclass
class TruthCheck:
    """Labelled truth check: the truth's unstable poles (Hz), the worst relative error of the
    model's (percent), the magnitude error against the truth (dB: median, max) and the truth's
    response ``P_truth`` (F, 4, 4) on the check grid."""

    unstable_poles_hz: np.ndarray
    pole_error_percent: float
    frd_error_db: list
    P_truth: np.ndarray


def check_truth(H_model: np.ndarray, model_unstable_hz: np.ndarray, truth, f_hz: np.ndarray, dt: float) -> TruthCheck:
    """Compare the model's response ``H_model`` (F, 4, 4) at ``f_hz`` and its unstable poles
    with the truth model (A, B, C, D)."""
    tu = val.unstable_poles_hz(truth[0], dt)
    Pt = freqresp(truth, f_hz, dt)
    e = np.abs(20 * np.log10(np.abs(H_model) / np.abs(Pt)))
    return TruthCheck(tu, val.pole_error_percent(model_unstable_hz, tu), [float(np.median(e)), float(np.max(e))], Pt)
