"""Order reduction of an unstable discrete model: balanced truncation of its stable part, the
unstable part kept exactly (SLICOT AB09MD, square-root balance & truncate on the
ALPHA-stable part; Varga 1981).  python-control's ``balanced_reduction`` cannot serve: it
passes DICO = 'C' whatever the system, so it treats a discrete model as continuous."""

from __future__ import annotations

import numpy as np
from slycot import ab09md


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
