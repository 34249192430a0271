"""A small 4 x 4 plant on which the thesis's virtual-plant UIO exists (issue 18): four coupled
masses (8 states) with force actuators through a mixing matrix T and collocated sensors reading
position + tau * velocity through T^T (um).  Force -> (x + tau v) has relative degree one and
its zeros at s = -1/tau (LHP): after the zero-order hold (relative degree one: no sampling
zeros) every fault path f_i -> y is minimum phase.  ``tau < 0`` puts the zeros in the RHP, the
non-minimum-phase twin, where condition (3.30) fails."""

import numpy as np
import scipy.signal as sig

DT = 1e-4


def plant(tau: float = 2e-3, seed: int = 3, dt: float = DT):
    """(A, B, C) discrete (ZOH, ``dt``), u in N (V to a unit-gain actuator), y in um."""
    rng = np.random.default_rng(seed)
    n = 4
    Mi = np.diag(1 / np.array([1.0, 1.3, 0.8, 1.1]))
    Kc = 2e4 * (np.ones((n, n)) - np.eye(n))
    K = np.diag([4e5, 5e5, 3e5, 4.5e5]) + np.diag(Kc.sum(1)) - Kc
    D = 2e-3 * K + np.diag([50.0, 60.0, 40.0, 55.0])
    Ac = np.block([[np.zeros((n, n)), np.eye(n)], [-Mi @ K, -Mi @ D]])
    T = np.eye(n) + 0.3 * rng.standard_normal((n, n))
    Bc = np.vstack([np.zeros((n, n)), Mi @ T])
    Cc = 1e6 * np.hstack([T.T, tau * T.T])
    A, B, C, _, _ = sig.cont2discrete((Ac, Bc, Cc, np.zeros((n, n))), dt)
    return A, B, C
