"""The model-matching error E over frequency (thesis eq. 5.38, Figs. 6.8, 6.9, 6.12), from the
identified closed loop G and the inversion filters F_R of the ``invert`` stage.

E(z) = R(z) I - G(z) F_R(z), R = z^-d (M = 1) or the reference M z^-d the H-infinity filter was
designed for (``invert.reference``: the H2 filter always matches z^-d, as
:func:`ambdesign.invert.design.design_inversions` designs it).  For Corollary 5's SISO reading
(Fig. 6.12) E is split into its diagonal, diag(E_11, ..., E_nn), whose largest singular value is
max_i |E_ii|, and the rest, E - diag(E): the coupling a channel-by-channel analysis leaves out.
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np

from ..lti import freqresp
from .design import InversionOptions, reference_model

#: Points of the log-spaced frequency grid, 1 Hz to 0.999 Nyquist (the grid of Fig. 6.9).
N_FREQ = 400


def error_response(G: ct.StateSpace, F: ct.StateSpace, d: int, f_hz, ref: ct.StateSpace | None = None,
                   G_f: np.ndarray | None = None) -> np.ndarray:
    """E(e^{jw}) = R I - G F (eq. 5.38) at the frequencies ``f_hz``.

    Parameters
    ----------
    G : StateSpace
        The closed loop r -> u (n x n, sample time dt).
    F : StateSpace
        The inversion filter F_R (n x n).
    d : int
        The delay (samples); R = z^-d when ``ref`` is None.
    f_hz : (K,) array
        Frequencies (Hz).
    ref : StateSpace, optional
        The SISO reference M z^-d (it already holds the delay).
    G_f : (K, n, n) complex array, optional
        G on ``f_hz`` (computed when not given; share it over filters).

    Returns
    -------
    (K, n, n) complex array
    """
    f = np.asarray(f_hz, float)
    Gz = freqresp(G, f, G.dt) if G_f is None else G_f
    R = np.exp(-2j * np.pi * f * d * G.dt) if ref is None else freqresp(ref, f, G.dt)[:, 0, 0]
    return R[:, None, None] * np.eye(G.noutputs)[None] - Gz @ freqresp(F, f, G.dt)


@dataclass
class ErrorSplit:
    """sigma_max of E and of its two parts at each frequency (Fig. 6.12, Corollary 5).

    Attributes
    ----------
    full : (K,) array
        sigma_max(E).
    diagonal : (K,) array
        sigma_max(diag E) = max_i |E_ii|: what the channel-by-channel (SISO) analysis sees.
    off_diagonal : (K,) array
        sigma_max(E - diag E): the coupling between channels.
    """

    full: np.ndarray
    diagonal: np.ndarray
    off_diagonal: np.ndarray


def split(E: np.ndarray) -> ErrorSplit:
    """The :class:`ErrorSplit` of E, (K, n, n) complex.  By the triangle inequality
    ``full <= diagonal + off_diagonal`` at every frequency."""
    dg = np.einsum("kii->ki", E)
    off = E - dg[:, :, None] * np.eye(E.shape[1])[None]
    return ErrorSplit(np.linalg.svd(E, compute_uv=False)[:, 0], np.abs(dg).max(axis=1),
                      np.linalg.svd(off, compute_uv=False)[:, 0])


@dataclass
class ConfigErrors:
    """E over frequency for every filter of one configuration.

    Attributes
    ----------
    f_hz : (K,) array
        The grid.
    splits : dict
        method ("hinf" | "h2") -> [(d, ErrorSplit)], for each delay with a filter.
    references : dict
        method -> (R, note): the reference R of E = R I - G F_R as text ("z^-d" or "M z^-d") and
        what M is ("" for M = 1).
    """

    f_hz: np.ndarray
    splits: dict
    references: dict

    def sv(self, part: str = "full") -> dict:
        """method -> [(d, (K,) array)] of one part (``full``, ``diagonal``, ``off_diagonal``)."""
        return {m: [(d, getattr(s, part)) for d, s in rows] for m, rows in self.splits.items()}


def config_errors(G: ct.StateSpace, filters: dict, delays, cfg: int, opt: InversionOptions,
                  n_freq: int = N_FREQ) -> ConfigErrors:
    """sigma_max of E and its split over ``n_freq`` log-spaced frequencies (1 Hz to 0.999 Nyquist)
    for every filter of configuration ``cfg`` (Fig. 6.8 for cfg 2, Fig. 6.12 for the recipe's).

    Parameters
    ----------
    G : StateSpace
        The closed loop of configuration ``cfg`` (G_ur1 or G_ur2 of the identified model).
    filters : dict
        (config, "hinf" | "h2", d) -> F_R (``InversionDesign.filters``).
    delays : sequence of int
        The delays of the recipe.
    cfg : int
        The configuration.
    opt : InversionOptions
        The inversion's settings: the reference model of the H-infinity filters.

    Returns
    -------
    ConfigErrors
    """
    f = np.geomspace(1.0, 0.5 / G.dt * 0.999, n_freq)
    Gz = freqresp(G, f, G.dt)
    splits = {}
    for meth in ("hinf", "h2"):
        splits[meth] = [(d, split(error_response(G, filters[(cfg, meth, d)], d, f,
                                                 reference_model(opt, cfg, d, G.dt)[0] if meth == "hinf" else None, Gz)))
                        for d in delays if (cfg, meth, d) in filters]
    hinf_ref = {"highpass": ("M z^-d", "M: DC blocker"), "lowpass": ("M z^-d", "M: zero-phase low-pass")}
    with_ref = reference_model(opt, cfg, max(delays), G.dt)[0] is not None
    refs = {"hinf": hinf_ref.get(opt.reference, ("z^-d", "")) if with_ref else ("z^-d", ""), "h2": ("z^-d", "")}
    return ConfigErrors(f, splits, refs)
