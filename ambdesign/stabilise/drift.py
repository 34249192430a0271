"""How far the flexible modes drift with speed, measured on what a rig gives (issue 14).

The LQGi must tolerate the gyroscopic drift of the bending modes (thesis ch. 2.1, 6.1: the
forward and backward whirls of each bending mode move apart with spin speed).  The rig gives two
identified models: one at standstill and one identified from the PRBS record at speed
(``identify.h5``: ``model`` and ``model_at_speed``).  The drift fraction the design tolerates is
read off them: every lightly damped standstill mode f0_k owns the at-speed modes of its cell in
log-frequency (bounded by the geometric midpoints to its neighbours), and the drift is the largest
relative distance |f - f0_k| / f0_k over all cells, scaled linearly to the recipe's top speed when
the record at speed was taken below it (the whirls split about linearly with speed for a
symmetric rotor).

Rules recorded in the artefact (``mode_shift_rule``): ``"model_at_speed"`` (measured, the default
``stabilise.mode_shift_fraction: auto``), ``"no_flexible_mode"`` (neither model has a lightly damped
mode in the band: nothing to shift), ``"no_spin"`` (the recipe never spins: 0), ``"recipe"`` (a
number in the recipe).  ``auto`` with speeds but no record at speed cannot be decided: the stage
says so (exit 2).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: lightly damped poles above this frequency are flexible modes (the rigid-body ones lie well below)
F_MIN_HZ = 300.0
#: damping ratio below which a pole counts as a lightly damped mode
ZETA_MAX = 0.05
#: standstill modes closer than this (relative) are one degenerate x/y pair
PAIR_TOL = 0.02


def flexible_modes_hz(A: np.ndarray, dt: float, f_min_hz: float = F_MIN_HZ, zeta_max: float = ZETA_MAX) -> np.ndarray:
    """Frequencies (Hz, ascending) of the lightly damped poles of a discrete model.

    Parameters
    ----------
    A : (n, n) array
        State matrix of the discrete model (sample time ``dt``, s).
    f_min_hz, zeta_max : float
        A pole z = exp(s dt) is a flexible mode when |s| / 2 pi > f_min_hz, its damping ratio
        -Re(s) / |s| < zeta_max and Im(s) > 0 (one per complex pair), below Nyquist.

    Returns
    -------
    (m,) array of |s| / 2 pi (Hz).
    """
    z = np.linalg.eigvals(np.asarray(A, float))
    z = z[np.abs(z) > 1e-12]
    s = np.log(z.astype(complex)) / dt
    f = np.abs(s) / (2 * np.pi)
    zeta = -s.real / np.maximum(np.abs(s), 1e-300)
    sel = (f > f_min_hz) & (zeta < zeta_max) & (s.imag > 0) & (f < 0.5 / dt)
    return np.sort(f[sel])


@dataclass
class Drift:
    """The measured drift and how it was found.

    Attributes
    ----------
    fraction : float
        Relative shift of the flexible modes the design must tolerate (0.087 = 8.7 %).
    rule : str
        ``"model_at_speed"`` (measured), or ``"recipe"`` (no model at speed: the recipe's value).
    speed_hz : float
        Speed of the model at speed (Hz; NaN without one).
    scale : float
        Factor from that speed to the recipe's top speed (1 when they agree).
    modes_hz : (k,) array
        The standstill flexible modes (one per degenerate pair).
    low_hz, high_hz : (k,) arrays
        Lowest and highest at-speed mode of each standstill mode's cell (NaN when the cell is empty).
    """

    fraction: float
    rule: str
    speed_hz: float = float("nan")
    scale: float = 1.0
    modes_hz: np.ndarray = field(default_factory=lambda: np.zeros(0))
    low_hz: np.ndarray = field(default_factory=lambda: np.zeros(0))
    high_hz: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def metrics(self) -> dict:
        """The rule, the value it chose and what it was read from, for the artefact's metrics."""
        out = {"mode_shift_rule": self.rule, "mode_shift_fraction": float(self.fraction)}
        if self.rule == "model_at_speed":
            # a standstill mode whose cell holds no at-speed mode has no drift to report (NaN in
            # low/high): the metrics list the matched modes and count the others
            hit = np.isfinite(self.low_hz) & np.isfinite(self.high_hz)
            out.update({"mode_shift_speed_hz": float(self.speed_hz), "mode_shift_speed_scale": float(self.scale),
                        "mode_shift_modes_hz": self.modes_hz[hit].tolist(),
                        "mode_shift_low_hz": self.low_hz[hit].tolist(), "mode_shift_high_hz": self.high_hz[hit].tolist(),
                        "mode_shift_unmatched_modes": int(np.sum(~hit))})
        return out


def pair_modes(f_hz: np.ndarray, tol: float = PAIR_TOL) -> np.ndarray:
    """Merge frequencies within ``tol`` (relative) of the previous one: a degenerate x/y pair of
    an axisymmetric rotor at standstill is one mode.  Returns the cluster means (ascending)."""
    out: list[list[float]] = []
    for f in np.sort(np.asarray(f_hz, float)):
        if out and f <= out[-1][0] * (1 + tol):
            out[-1].append(f)
        else:
            out.append([f])
    return np.array([np.mean(c) for c in out])


def measured_drift(model: tuple, model_at_speed: tuple, dt: float, speed_hz: float, top_speed_hz: float) -> Drift:
    """The drift fraction of the flexible modes between standstill and the top speed.

    Parameters
    ----------
    model, model_at_speed : tuple (A, B, C, D)
        The identified discrete models at standstill and at ``speed_hz`` > 0 (sample time ``dt``, s).
    speed_hz : float
        Speed of the record the model at speed came from (Hz).
    top_speed_hz : float
        The recipe's top speed (Hz); the drift is scaled by ``top_speed_hz / speed_hz`` when larger.
    Returns
    -------
    Drift
        ``fraction = scale * max_k max_{f in cell k} |f - f0_k| / f0_k``, with the cell of f0_k
        the log-frequency interval between the geometric midpoints to its neighbours (the outer
        cells as wide, on their open side, as their inner half-width); 0 (rule
        ``"no_flexible_mode"``) when either model has no flexible mode in the band.
    """
    f0 = pair_modes(flexible_modes_hz(model[0], dt))
    fs = flexible_modes_hz(model_at_speed[0], dt)
    if not len(f0) or not len(fs):
        return Drift(0.0, "no_flexible_mode", float(speed_hz))
    lf = np.log(f0)
    half = np.diff(lf) / 2 if len(f0) > 1 else np.array([np.log(1.5)])
    lo = np.concatenate([[lf[0] - half[0]], lf[1:] - half])
    hi = np.concatenate([lf[:-1] + half, [lf[-1] + half[-1]]])
    low = np.full(len(f0), np.nan)
    high = np.full(len(f0), np.nan)
    worst = 0.0
    for k in range(len(f0)):
        cell = fs[(np.log(fs) >= lo[k]) & (np.log(fs) < hi[k])]
        if len(cell):
            low[k], high[k] = cell.min(), cell.max()
            worst = max(worst, float(np.max(np.abs(cell - f0[k]) / f0[k])))
    scale = max(1.0, float(top_speed_hz) / float(speed_hz))
    return Drift(worst * scale, "model_at_speed", float(speed_hz), scale, f0, low, high)


def choose(setting, model: tuple, model_at_speed: tuple | None, dt: float, speed_hz: float,
           top_speed_hz: float) -> Drift:
    """The drift the LQGi design tolerates, by the recipe's ``stabilise.mode_shift_fraction``.

    Parameters
    ----------
    setting : "auto" or float
        ``"auto"``: :func:`measured_drift` from the two identified models; a number: that fraction.
    model, model_at_speed, dt, speed_hz, top_speed_hz
        As :func:`measured_drift`.

    Raises
    ------
    DataError
        ``auto`` on a recipe that spins (``top_speed_hz > 0``) without a model at speed.
    """
    from ..errors import DataError

    if setting != "auto":
        return Drift(float(setting), "recipe")
    if model_at_speed is None:
        if top_speed_hz > 0:
            raise DataError(
                f"stabilise.mode_shift_fraction: 'auto' reads the bending-mode drift off the model identified at "
                f"speed, but identify.h5 has none while the recipe spins to {top_speed_hz:g} Hz; record a PRBS at "
                "speed (plant.prbs_at_speed) or set stabilise.mode_shift_fraction to a number (e.g. 0.1)")
        return Drift(0.0, "no_spin")
    return measured_drift(model, model_at_speed, dt, speed_hz, top_speed_hz)
