"""Housing vibration at the spin frequency (thesis Fig. 6.18, bottom: "the housing vibration was
attenuated 35 dB at the spin frequency"): the accelerometer on the housing
(:class:`ambdesign.bench.spindle.Housing`, the ``acc`` output of the spindle block) in runs of
the same speed profile, LQGi alone against the AFCs."""

from __future__ import annotations

import numpy as np
import scipy.signal as sig

from ..afc.sim import synchronous


def housing_vibration(acc: dict[str, np.ndarray], angle: np.ndarray, hold: slice, dt: float, speed_hz: float,
                      reference: str = "lqgi", diverged=()) -> tuple[dict, dict]:
    """The accelerometer's line at 1x per run and its reduction against ``reference``.

    Parameters
    ----------
    acc : dict of str to ndarray
        Per run, the accelerometer signal (n x 2: x, y; m/s^2).
    angle : ndarray
        Encoder angle (rad) per sample.
    hold : slice
        The constant-speed samples the line is measured on.
    dt : float
        Sample time (s).
    speed_hz : float
        The spin speed of the hold (Hz): the 1x line.
    reference : str
        The run the reductions are taken against (LQGi alone).
    diverged : collection of str
        Runs that diverged (an unstable comparison law: their signals are clipped at 1e30, whose
        PSD after the mean is removed is 0): their housing metrics are not applicable (None).

    Returns
    -------
    metrics : dict
        ``{run}.housing_psd_1x`` (Welch PSD of the x accelerometer at the 1x bin, (m/s^2)^2/Hz,
        Hann window of up to 16384 samples, as the PSD of u), ``{run}.housing_sync_1x_ms2``
        (amplitude of the first encoder harmonic, vector norm of x and y, m/s^2: exact for a
        steady tone, independent of the bin), and for every other run
        ``{run}.housing_reduction_db`` = 10 log10 of the PSD ratio at 1x and
        ``{run}.housing_sync_reduction_db`` = 20 log10 of the amplitude ratio.
    series : dict
        ``housing_psd_f`` (Hz, to 2.5x) and ``{run}_acc_psd``.
    """
    metrics, series = {}, {}
    nper = min(16384, hold.stop - hold.start)
    amp, line = {}, {}
    for k in diverged:
        metrics.update({m: None for m in not_applicable([k]) if m.startswith(f"{k}.")})
    acc = {k: a for k, a in acc.items() if k not in diverged}
    for k, a in acc.items():
        fw, pw = sig.welch(a[hold, 0], fs=1.0 / dt, nperseg=nper)
        j = int(np.argmin(np.abs(fw - speed_hz)))
        line[k] = float(pw[j])
        amp[k] = float(np.linalg.norm(synchronous(a, angle, 1, hold)))
        keep = fw <= 2.5 * speed_hz
        series["housing_psd_f"], series[f"{k}_acc_psd"] = fw[keep], pw[keep]
        metrics[f"{k}.housing_psd_1x"] = line[k]
        metrics[f"{k}.housing_sync_1x_ms2"] = amp[k]
    for k in acc:
        if k != reference and reference in acc:
            metrics[f"{k}.housing_reduction_db"] = float(10 * np.log10(line[reference] / line[k]))
            metrics[f"{k}.housing_sync_reduction_db"] = float(20 * np.log10(amp[reference] / amp[k]))
    return metrics, series


def not_applicable(runs) -> dict:
    """The same metrics as :func:`housing_vibration`, all not applicable (None): a plant without a
    housing (an FE rotor whose file does not describe one)."""
    out = {}
    for k in runs:
        out[f"{k}.housing_psd_1x"] = None
        out[f"{k}.housing_sync_1x_ms2"] = None
        if k != "lqgi":
            out[f"{k}.housing_reduction_db"] = None
            out[f"{k}.housing_sync_reduction_db"] = None
    return out
