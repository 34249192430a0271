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
from .reduce import balanced_truncation_unstable


def identify_model(u: np.ndarray, y: np.ndarray, na: int, nb: int, nk: int, order: int | None):
    """MIMO ARX least squares, block observer-form realisation and optional reduction.

    Parameters
    ----------
    u, y : (N, 4) arrays
        Closed-loop record: total command (V) and measured output (um).
    na, nb, nk : int
        ARX orders and input delay (samples).
    order : int or None
        States kept by balanced truncation of the stable part (unstable part kept exactly);
        None or >= the realisation's order keeps the full realisation.

    Returns
    -------
    (arx, full, model, hsv)
        The ARXModel, the full realisation (A, B, C, D), the model used downstream (A, B, C, D)
        and the Hankel singular values of the stable part (empty when not reduced).
    """
    arx = fit_arx(u, y, na, nb, nk)
    full = realise(arx)
    if order is None or order >= full[0].shape[0]:
        return arx, full, full, np.zeros(0)
    Ar, Br, Cr, Dr, hsv = balanced_truncation_unstable(*full, order)
    return arx, full, (Ar, Br, Cr, Dr), hsv


def reduced(full, order: int | None):
    """(model, hsv): ``full`` (A, B, C, D) reduced to ``order`` states as :func:`identify_model`
    does (None or >= its order: ``full`` itself and no Hankel singular values)."""
    if order is None or order >= full[0].shape[0]:
        return full, np.zeros(0)
    Ar, Br, Cr, Dr, hsv = balanced_truncation_unstable(*full, order)
    return (Ar, Br, Cr, Dr), hsv


def select_and_identify(u, y, spec, d):
    """The identify stage's ARX orders and reduced order by :func:`ambdesign.identify.order.select_orders`
    under the recipe's ``identify`` section ``spec`` (``auto`` or explicit values), on the
    identification record (u, y) and the rig-visible data ``d`` (:class:`order.Data`).

    Returns (selection, model, hsv)."""
    sel = order_rule.select_orders(u, y, spec.nk, spec.na_tried, spec.nb, spec.order, d,
                                   spec.fit_tolerance_percent, spec.frd_tolerance_db, spec.hsv_gap_ratio)
    model, hsv = reduced(sel.full, sel.order)
    return sel, model, hsv


def remove_synchronous(angle_rad: np.ndarray, *signals: np.ndarray) -> list[np.ndarray]:
    """Each (N, k) signal with its least-squares fit on sin/cos of the encoder angle and of twice
    it, and a constant, removed: the unbalance and runout (and their second harmonics) of a
    spinning record are no response to the excitation and would bias the ARX fit."""
    X = np.column_stack([np.sin(angle_rad), np.cos(angle_rad), np.sin(2 * angle_rad), np.cos(2 * angle_rad),
                         np.ones_like(angle_rad)])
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
                P: np.ndarray, dt: float, band_hz) -> ModelCheck:
    """The checks of :class:`ModelCheck` for ``model`` (A, B, C, D) with the initial controller
    ``K``, the validation record (excitation (N, 4) V, y (N, 4) um) and the sweep FRD ``P``
    (F, 4, 4) at ``f_hz`` compared inside ``band_hz``."""
    fit = val.closed_loop_fit(model, K, excitation, y_val, dt)
    med, mx, _ = val.frd_error_db(model, f_hz, P, dt, band_hz)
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
