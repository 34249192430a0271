"""How far to trust a model identified at speed near the spin frequency: its frequency response
against the spinning PRBS record's own empirical transfer function estimate (rig records only).

Why.  The model at speed is the ARX fit of the spinning record reduced to the order chosen at
standstill (:func:`ambdesign.identify.model.model_at_speed`), a choice made on standstill data.
At speed a gyroscopic mode can sit next to the spin tone, where the AFC acts: zoo-s0-000 at
755 Hz, the pair the standstill plant has at 830 Hz splits into 738 and 915 Hz, and the
18-state model at speed has neither (its LQGi loop puts a mode at 766 Hz instead), while the
84-state ARX realisation of the same fit keeps a mode at 734 Hz.  The sweep is taken at
standstill and cannot tell.  The spinning record can: it was excited by a PRBS on every command,
so the cross spectra of the excitation r with the plant's input u and output y give the plant at
that speed without a model, P = S_yr S_ur^-1 (the indirect closed-loop estimate: r is
independent of the sensor noise, so the estimate is unbiased by the loop; Ljung, System
Identification, 2nd ed., ch. 13.5; Pintelon & Schoukens ch. 2).

The check compares each candidate model with that estimate over the band around the spin speed
that the AFC's modes occupy, and the estimate's own scatter (the two halves of the record)
says how far the estimate itself can be trusted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.signal as sig

from ..lti import freqresp

#: Welch segments are chosen so that the check band holds this many frequency bins (the
#: resolution 2 band_fraction f / BAND_BINS: 7.6 Hz at 755 Hz with the default 0.15; 60000
#: samples give about 40 segments at 50 % overlap there, a scatter near 5 % of |P|).
BAND_BINS = 40


@dataclass
class SpeedRecordCheck:
    """The models' errors against the spinning record's empirical estimate near the spin speed.

    ``errors`` maps a model's name to the median over the band of ||P_model - P_rec||_F / ||P_rec||_F;
    ``noise`` is the same figure for the estimate itself (half the difference of the estimates of
    the two halves of the record, each with half as many segments: the scatter of the whole
    record's estimate is about that of one half over sqrt 2, so this slightly overstates it);
    ``band_hz`` the band, ``resolution_hz`` the Welch resolution, ``f_hz`` and ``P`` the estimate."""

    errors: dict
    noise: float
    band_hz: tuple
    resolution_hz: float
    f_hz: np.ndarray
    P: np.ndarray

    def best(self) -> str:
        """The name of the model with the smallest error (the first listed on a tie)."""
        return min(self.errors, key=lambda k: self.errors[k])


def record_frd(r: np.ndarray, u: np.ndarray, y: np.ndarray, dt: float, nperseg: int) -> tuple[np.ndarray, np.ndarray]:
    """The indirect closed-loop estimate P = S_yr S_ur^-1 of the plant u -> y at each Welch bin.

    Parameters
    ----------
    r : (N, m) array
        The excitation added to the commands (independent of the noise).
    u, y : (N, m), (N, p) arrays
        The plant's input (V) and output (um), their synchronous content removed.
    dt : float
        Sample period (s).
    nperseg : int
        Welch segment length (Hann window, 50 % overlap, means removed).

    Returns
    -------
    f_hz : (F,) array; P : (F, p, m) complex array
    """
    def cross(a, b):  # S_ab[f][i, j] = E[A_i conj(B_j)] (scipy's csd(x, y) is E[conj(X) Y])
        out = None
        for i in range(a.shape[1]):
            for j in range(b.shape[1]):
                f, s = sig.csd(b[:, j], a[:, i], fs=1.0 / dt, nperseg=nperseg, detrend="constant")
                if out is None:
                    out = np.zeros((len(f), a.shape[1], b.shape[1]), complex)
                out[:, i, j] = s
        return f, out

    f, Syr = cross(y, r)
    _, Sur = cross(u, r)
    return f, Syr @ np.linalg.inv(Sur)


def check_models_at_speed(models: dict, r: np.ndarray, u: np.ndarray, y: np.ndarray, speed_hz: float, dt: float,
                          band_fraction: float) -> SpeedRecordCheck:
    """Each model (name -> (A, B, C, D)) against :func:`record_frd` of the spinning record over
    speed_hz (1 -/+ band_fraction), the bin of the spin tone itself left out (its 1x was regressed out
    of the record).  The segment length gives :data:`BAND_BINS` bins in the band."""
    nper = int(min(len(r) // 4, max(64, round(BAND_BINS / (2 * band_fraction * speed_hz * dt)))))
    lo, hi = speed_hz * (1 - band_fraction), speed_hz * (1 + band_fraction)
    res = 1.0 / (nper * dt)
    f, P = record_frd(r, u, y, dt, nper)
    band = (f >= lo) & (f <= hi) & (np.abs(f - speed_hz) > res)
    fb, Pb = f[band], P[band]
    half = len(r) // 2
    P1 = record_frd(r[:half], u[:half], y[:half], dt, nper)[1][band]
    P2 = record_frd(r[half:], u[half:], y[half:], dt, nper)[1][band]
    norm = np.linalg.norm(Pb, axis=(1, 2))
    noise = float(np.median(np.linalg.norm(P1 - P2, axis=(1, 2)) / (2 * norm)))
    errors = {k: float(np.median(np.linalg.norm(freqresp(m, fb, dt) - Pb, axis=(1, 2)) / norm))
              for k, m in models.items()}
    return SpeedRecordCheck(errors, noise, (float(lo), float(hi)), float(res), fb, Pb)
