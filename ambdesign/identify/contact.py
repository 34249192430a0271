"""The contact FRD P_td(e^{jwT}): the plant with the rotor resting on its touchdown bearings
(issue 14, zoo s0-003's lift-off), estimated from the PRBS record on the bearings
(:func:`ambdesign.bench.experiments.contact_record`, or a rig's CSV record).

The record is open loop (no controller: u is the excitation about the static press command), so
the H1 estimate of the frequency response is unbiased by sensor noise (Bendat & Piersol,
*Random Data*, 4th ed., eq. 7.36, the multiple-input H1):

    P_td(f) = S_yu(f) S_uu(f)^-1        (F, p, m) um/V,

with S_uu (m x m) and S_yu (p x m) the Welch cross-spectral densities of the commands and the sensor
readings (:func:`scipy.signal.csd`, Hann window, half overlap, each segment's mean removed: the
rotor's resting offset).  The multiple coherence of output i (eq. 7.35),

    gamma_i^2(f) = S_yu,i S_uu^-1 S_uy,i / S_yy,ii    (0..1),

says how much of y_i's power at f is linear in the commands: near 1 where the contact is a
linear spring-damper for the record's amplitude, lower where sensor noise or a nonlinearity
(rolling on the clearance circle, lifting off) dominates.

What the record says about its own error, per bin (issue 14, zoo_s0_000: the rotor rolls on its
bearings and its y power below 200 Hz is the rolling's, not the PRBS's):

- the random error of the H1 estimate (Bendat & Piersol sec. 9.2.4 and 9.3; Pintelon &
  Schoukens, *System Identification*, 2nd ed., sec. 2.6): each element's complex standard deviation

      sigma_ij(f) = sqrt( S_nn,ii(f) [S_uu(f)^-1]_jj / (n_d - m) ),     S_nn,ii = (1 - gamma_i^2) S_yy,ii,

  with S_nn,ii the part of y_i's power not linear in the commands, n_d the effective number of
  independent averages (:func:`welch_averages`: Welch's segments, less for their overlap) and m
  the inputs (B&P's n_d - q of the multiple-input case: the m inputs' spectral matrix takes m of
  the averages' degrees of freedom).  With one input, for large n_d, it is B&P's normalised random
  error of the gain factor, eps = sigma / (sqrt(2) |H|) = sqrt(1 - gamma^2) / (|gamma| sqrt(2 n_d))
  (the magnitude error is the complex error's component along H);
- a bound on the gain that holds whatever the coherence: H S_uu H^* = S_yy - S_nn <= S_yy, so
  ||H_i,:||^2 <= S_yy,ii / lambda_min(S_uu) (all of y_i's power taken as the commands' response).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

#: samples per Welch segment: 10 Hz resolution at 10 kHz (the contact resonances are wide, zeta ~ 0.4)
NPERSEG = 1024


@dataclass(frozen=True)
class ContactFRD:
    """The contact FRD of :func:`contact_frd`: ``P`` (F, p, m) um/V at ``f_hz`` (F,) from the m
    commands (V) to the p sensor readings (um); ``coherence`` (F, p) the multiple coherence of
    each output; ``segments`` the Welch averages."""

    f_hz: np.ndarray
    P: np.ndarray
    coherence: np.ndarray
    segments: int
    #: (F,) bins where every command's power spectral density is within EXCITED_DB of its median: the
    #: FRD is measured there (a PRBS held for c samples has its first null at 1 / (c dt))
    excited: np.ndarray | None = None
    #: (F, p, m) um/V: each element's random error, the complex standard deviation sigma_ij (module docstring)
    std: np.ndarray | None = None
    #: (F, p) um/V: the bound sqrt(S_yy,ii / lambda_min(S_uu)) on each output's row norm ||P_i,:|| (module docstring)
    row_bound: np.ndarray | None = None
    #: the effective number of independent averages n_d of sigma (:func:`welch_averages`)
    averages: float | None = None


#: an FRD bin is excited where each command's PSD is at most this far (dB) below its median
EXCITED_DB = 10.0


def welch_averages(n_samples: int, nperseg: int) -> float:
    """The effective number of independent averages of a Welch estimate with a Hann window and half
    overlap (Welch 1967, eq. 10; Harris 1978, sec. V): K segments, with K / (1 + 2 sum_l (1 - l / K)
    rho(l)^2) their equivalent independent count, rho(l) the window's overlap correlation
    sum_n w[n] w[n + l D] / sum_n w[n]^2 at segment shift l D (Hann at half overlap: rho(1) = 0.167,
    so 38 segments count as 36.0).

    Parameters
    ----------
    n_samples : int
        Record length N (samples).
    nperseg : int
        Samples per segment (at most N).

    Returns
    -------
    float
        n_d (dimensionless), at most the segment count K.
    """
    nper = int(min(nperseg, n_samples))
    step = nper - nper // 2
    k = 1 + (n_samples - nper) // step
    w = signal.get_window("hann", nper)
    rho = [float(w[: nper - lag * step] @ w[lag * step:] / (w @ w)) for lag in range(1, k) if lag * step < nper]
    return float(k / (1.0 + 2.0 * sum((1.0 - (lag + 1) / k) * r ** 2 for lag, r in enumerate(rho))))


def contact_frd(u: np.ndarray, y: np.ndarray, dt: float, nperseg: int = NPERSEG) -> ContactFRD:
    """H1 estimate of the contact FRD from an open-loop record (module docstring).

    Parameters
    ----------
    u : ndarray, shape (N, m)
        Commands (V): the PRBS plus a constant press command (removed with each segment's mean).
    y : ndarray, shape (N, p)
        Sensor readings (um).
    dt : float
        Sample time (s).
    nperseg : int
        Samples per Welch segment (at most N).

    Returns
    -------
    ContactFRD
        Bins 1 .. nperseg / 2 - 1 (DC and the Nyquist bin left out), with the excited ones marked,
        each element's random error and each output's gain bound (module docstring).
    """
    u, y = np.asarray(u, float), np.asarray(y, float)
    nper = int(min(nperseg, len(u)))
    kw = dict(fs=1.0 / dt, window="hann", nperseg=nper, noverlap=nper // 2, detrend="constant")
    f, _ = signal.csd(u[:, 0], u[:, 0], **kw)
    m, p = u.shape[1], y.shape[1]
    Suu = np.empty((len(f), m, m), complex)
    Syu = np.empty((len(f), p, m), complex)
    Syy = np.empty((len(f), p))
    # scipy's csd(a, b) is conj(A) B (the first argument conjugated): S_yu,ij = E[Y_i conj(U_j)] = csd(u_j, y_i)
    for j in range(m):
        for i in range(m):
            Suu[:, i, j] = signal.csd(u[:, j], u[:, i], **kw)[1]
        for i in range(p):
            Syu[:, i, j] = signal.csd(u[:, j], y[:, i], **kw)[1]
    for i in range(p):
        Syy[:, i] = signal.csd(y[:, i], y[:, i], **kw)[1].real
    keep = slice(1, len(f) - 1)
    f, Suu, Syu, Syy = f[keep], Suu[keep], Syu[keep], Syy[keep]
    P = np.linalg.solve(np.swapaxes(Suu, 1, 2), np.swapaxes(Syu, 1, 2)).swapaxes(1, 2)  # Syu Suu^-1
    coh = np.einsum("fij,fij->fi", P, Syu.conj()).real / np.maximum(Syy, np.finfo(float).tiny)
    segments = 1 + (len(u) - nper) // (nper - nper // 2)
    coh = np.clip(coh, 0.0, 1.0)
    psd = np.einsum("fii->fi", Suu).real
    excited = np.all(psd >= np.median(psd, axis=0) * 10 ** (-EXCITED_DB / 10), axis=1)
    n_d = welch_averages(len(u), nper)
    Snn = (1.0 - coh) * Syy  # (F, p): y's power not linear in the commands
    Suu_inv = np.einsum("fjj->fj", np.linalg.inv(Suu)).real  # (F, m)
    # fewer averages than inputs leave the error undefined (inf), and a singular S_uu bounds nothing (inf):
    # never a NaN, which every comparison downstream would silently read as "within the bound"
    std = (np.sqrt(np.maximum(Snn[:, :, None] * Suu_inv[:, None, :], 0.0) / (n_d - m)) if n_d > m
           else np.full(P.shape, np.inf))
    lam = np.linalg.eigvalsh(Suu)[:, :1]
    row_bound = np.sqrt(np.divide(Syy, lam, out=np.full(Syy.shape, np.inf), where=lam > 0))
    return ContactFRD(f, P, coh, int(segments), excited, std, row_bound, n_d)
