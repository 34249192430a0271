"""Order reduction of an unstable discrete model: balanced truncation of its stable part, the
unstable part kept exactly (SLICOT AB09MD, square-root balance & truncate on the
ALPHA-stable part; Varga 1981).  python-control's ``balanced_reduction`` cannot serve: it
passes DICO = 'C' whatever the system, so it treats a discrete model as continuous."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from slycot import ab09md

from ..numerics import markov_ratio


def balanced_truncation_unstable(A, B, C, D, order: int, alpha: float = 1.0):
    """Reduce (A, B, C, D) (discrete) to ``order`` states: the poles with |z| >= alpha are kept
    exactly, the stable part is balanced and truncated.  Returns (Ar, Br, Cr, D, hsv) where hsv
    are the Hankel singular values of the stable part."""
    A, B, C = (np.asarray(m, float) for m in (A, B, C))
    n, m = B.shape
    p = C.shape[0]
    n_uns = int(np.sum(np.abs(np.linalg.eigvals(A)) >= alpha))
    if order < n_uns:
        raise ValueError(f"order {order} is below the number of unstable poles ({n_uns})")
    if order >= n:
        return A, B, C, np.asarray(D, float), np.zeros(0)
    nr, Ar, Br, Cr, ns, hsv = ab09md("D", "B", "S", n, m, p, A.copy(), B.copy(), C.copy(),
                                     alpha=alpha, nr=order, tol=0.0)
    return Ar[:nr, :nr], Br[:nr], Cr[:, :nr], np.asarray(D, float), np.asarray(hsv[:ns])


#: the rule of :func:`truncate_keeping_delay` (identify's metric ``reduction_delay_rule``)
DELAY_RULE = "keep_computation_delay"
#: ||C B|| <= DELAY_TOL ||C A B|| on the plain truncation reads as a residue of a structural
#: C B = 0: the value is detect's ``detect.uio.shift_tolerance`` default (1e-2), the bound below
#: which detect takes a model's C E for a near-zero residue and shifts E -> A E (thesis (3.9)-(3.10)),
#: so that a model this rule leaves alone is one detect reads at face value.  Measured on the plain
#: truncations (spectral norms): zoo s0-003 3.1e-3 (fires); bench ambs 0.30, ambs_variant 1.42, the
#: CI zoo_s0_000/001 0.99/1.11, own_spindle_file/fe 0.37/0.24, the seed-0 zoo's s0-002 0.28, s0-004
#: 0.30, s0-005/006/009 1.62/0.108/0.46 (do not: the nearest, s0-006, is 11x above).
DELAY_TOL = 1e-2


@dataclass(frozen=True)
class DelayChoice:
    """Which reduction :func:`truncate_keeping_delay` took: ``structural`` is 1 when the
    realisation has C B = 0 exactly (ARX nk >= 2: the one-sample computation delay), ``ratio``
    ||C B||_2 / ||C A B||_2 of the plain truncation (:func:`ambdesign.numerics.markov_ratio`;
    nan when not reduced, inf when C A B = 0), ``taken``
    ``"plain"``, ``"delay_kept"`` or ``"not_reduced"``."""

    structural: int
    ratio: float
    taken: str

    def metrics(self) -> dict:
        """identify's metrics of the rule: its name and tolerance, the ratio (None, i.e. not
        applicable, where nan: metrics hold no NaN), the reduction taken."""
        ratio = self.ratio if np.isfinite(self.ratio) else None
        return {"reduction_delay_rule": DELAY_RULE, "reduction_delay_tol": DELAY_TOL,
                "reduction_cb_structural_zero": self.structural, "reduction_cb_cab_ratio": ratio,
                "reduction_taken": self.taken}


def truncate_keeping_delay(A, B, C, D, order: int, alpha: float = 1.0, tol: float = DELAY_TOL):
    """Reduce the discrete model G(z) = C (zI - A)^-1 B + D to ``order`` states keeping its
    one-sample computation delay where plain balanced truncation loses it.

    Rule (:data:`DELAY_RULE`, rig-visible data only): where the realisation has C B = 0 exactly
    and D = 0 (the ARX model of eq. (2.1) with nk >= 2 realised by
    :func:`ambdesign.identify.arx.realise`) and its plain truncation
    (:func:`balanced_truncation_unstable`) has ||C_r B_r|| <= ``tol`` ||C_r A_r B_r||, the
    advanced model z G(z) = C A (zI - A)^-1 B + C B, realised (A, B, C A, C B = 0), is truncated
    to ``order - p`` states (H_r = (A_r, B_r, C_r, 0)) and the delay re-appended on the output,
    G_r(z) = z^-1 H_r(z):

        [x; w](t+1) = [[A_r, 0], [C_r, 0]] [x; w](t) + [B_r; 0] u(t),   y(t) = w(t),

    so that C B = 0 exactly (the first Markov parameter: detect's direct UIO, thesis
    (3.9)-(3.10) with E columns of B, then shifts E -> A E on an exact zero instead of building
    G = E (C E)^+ on a residue) and the order is ``order`` still.  Otherwise the plain
    truncation, returned as :func:`balanced_truncation_unstable` gives it.

    Parameters
    ----------
    A, B, C, D : (n, n), (n, m), (p, n), (p, m) arrays
        The discrete realisation (u in V, y in um).
    order : int
        States of the reduced model.
    alpha : float
        Poles with |z| >= alpha are kept exactly (:func:`balanced_truncation_unstable`).
    tol : float
        The ratio below which the plain truncation's C B reads as a residue.

    Returns
    -------
    (Ar, Br, Cr, Dr, hsv, choice)
        The reduced model, the Hankel singular values of G's stable part (the order rule's)
        and the :class:`DelayChoice`.
    """
    A, B, C, D = (np.asarray(m, float) for m in (A, B, C, D))
    p = C.shape[0]
    structural = int(not np.any(C @ B) and not np.any(D))
    Ar, Br, Cr, Dr, hsv = balanced_truncation_unstable(A, B, C, D, order, alpha)
    if order >= A.shape[0]:
        return Ar, Br, Cr, Dr, hsv, DelayChoice(structural, float("nan"), "not_reduced")
    ratio = markov_ratio(Ar, Cr, Br)
    n_uns = int(np.sum(np.abs(np.linalg.eigvals(A)) >= alpha))
    if not (structural and ratio <= tol and order - p >= max(n_uns, 1)):
        return Ar, Br, Cr, Dr, hsv, DelayChoice(structural, ratio, "plain")
    Ah, Bh, Ch, _, _ = balanced_truncation_unstable(A, B, C @ A, C @ B, order - p, alpha)
    nh = Ah.shape[0]
    Ad = np.block([[Ah, np.zeros((nh, p))], [Ch, np.zeros((p, p))]])
    Bd = np.vstack([Bh, np.zeros((p, B.shape[1]))])
    Cd = np.hstack([np.zeros((p, nh)), np.eye(p)])
    return Ad, Bd, Cd, D, hsv, DelayChoice(structural, ratio, "delay_kept")
