"""The IAFC with ideal inversion, G F_R = z^-d I (E = 0), for real sines (thesis ch. 6.2.3, Fig. 6.3).

With E = 0 the channels decouple and are identical, so one channel carries the whole loop: the
closed-loop poles are the roots of 1 - z^-d K(z) = 0 with K the forward form of (6.19),

    z^d prod_k p_k(z) + mu sum_k q_k(z) prod_{j != k} p_j(z) = 0,
    p_k(z) = z^2 - 2 cos(w_k) z + 1,   q_k(z) = cos(w_k (d + 1)) z - cos(w_k d).

Corollary 3 (5.34, 5.35) with sigma = 1 and a real sine split into the complex tones +-w_k, each
with gain mu / 2: for small mu every pole emerging from e^{+-j w_k} moves towards the origin at
d|z|/dmu = -1/2, whatever the number of tones and their frequencies.  For d = 0 and one tone the
pair stays complex while mu^2 cos^2 w < 4 (1 - mu) sin^2 w, and then |z| = sqrt(1 - mu) exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .analysis import dominant_afc_pole, iafc_matrices

#: The highest fundamental of :func:`ideal_loci`, as a fraction of Nyquist.
NYQUIST_FRACTION = 0.9


def delay_loop(d: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C, D) of z^-d, one channel: the ideal loop G F_R (d = 0: the static gain 1)."""
    if d == 0:
        return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.ones((1, 1))
    return np.eye(d, k=-1), np.eye(d, 1), np.eye(1, d, d - 1), np.zeros((1, 1))


def ideal_dominant_pole(mu: float, omegas, d: int = 0) -> float:
    """The dominant closed-loop pole |z| of the real-sine IAFC (6.19) with gain ``mu`` and advance
    ``d`` in the ideal loop G F_R = z^-d (Fig. 6.3 for d = 0).

    Parameters
    ----------
    mu : float
        The adaptation gain.
    omegas : sequence of float
        The tones (rad/sample), in (0, pi).
    d : int
        The delay of the ideal loop and the advance of the law (samples), >= 0.

    Returns
    -------
    float
        The largest |z| among the poles that participate mostly in the AFC states
        (:func:`ambdesign.afc.analysis.dominant_afc_pole`).
    """
    return dominant_afc_pole(delay_loop(d), iafc_matrices(mu, omegas, d, 1))


@dataclass
class IdealLoci:
    """Fig. 6.3: the dominant pole against the gain with G = 1 (E = 0, d = 0).

    Attributes
    ----------
    mus : (M,) array
        The gains, from ``mus[0] > 0``.
    speeds_hz : (S,) array
        The fundamental tones (Hz); at the sample time ``dt`` they are w = 2 pi f dt rad/sample.
    harmonics : dict
        Panel name -> tuple of harmonics of the fundamental (``(1,)``: single tone).
    poles : dict
        Panel name -> (S, M) array of the dominant |z|.
    d : int
        The delay (0 in Fig. 6.3).
    dt : float
        The sample time (s).
    """

    mus: np.ndarray
    speeds_hz: np.ndarray
    harmonics: dict
    poles: dict
    d: int
    dt: float

    @property
    def corollary3(self) -> np.ndarray:
        """The first-order prediction |z| = 1 - mu / 2 of Corollary 3 (5.35) over ``mus``."""
        return 1.0 - self.mus / 2.0


def ideal_loci(speed_min_hz: float, speed_max_hz: float, dt: float, harmonics: dict, n_speeds: int = 5, mus=None,
               d: int = 0) -> IdealLoci:
    """The dominant pole of the ideal-inverse IAFC over the gain, for ``n_speeds`` fundamentals
    geometrically spaced over the speed range and each tone set of ``harmonics`` (Fig. 6.3;
    Corollary 3, 5.35).

    Parameters
    ----------
    speed_min_hz, speed_max_hz : float
        The range of the fundamental (Hz), 0 < speed_min_hz; the top is capped at
        :data:`NYQUIST_FRACTION` of Nyquist, and a tone set with a harmonic of the top at or above
        Nyquist is left out.
    dt : float
        Sample time (s).
    harmonics : dict
        Panel name -> harmonics of the fundamental, e.g. ``{"single tone": (1,), "double tone": (1, 2)}``.
    n_speeds : int
        Fundamentals per panel.
    mus : sequence of float, optional
        The gains (default 100 log-spaced from 1e-4 to 1).
    d : int
        The ideal loop's delay (Fig. 6.3: 0).

    Returns
    -------
    IdealLoci
    """
    mus = np.geomspace(1e-4, 1.0, 100) if mus is None else np.asarray(mus, float)
    top = min(speed_max_hz, NYQUIST_FRACTION * 0.5 / dt)
    if not 0 < speed_min_hz < top:
        raise ValueError(f"the speed range {speed_min_hz:g}-{speed_max_hz:g} Hz must start above 0 and below "
                         f"{top:g} Hz ({NYQUIST_FRACTION:g} Nyquist)")
    sp = np.geomspace(speed_min_hz, top, n_speeds)
    kept = {name: hs for name, hs in harmonics.items() if max(hs) * top * dt < 0.5}  # tones below Nyquist
    poles = {name: np.array([[ideal_dominant_pole(m, [2 * np.pi * h * s * dt for h in hs], d) for m in mus] for s in sp])
             for name, hs in kept.items()}
    return IdealLoci(mus, sp, kept, poles, d, dt)
