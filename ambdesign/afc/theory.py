"""Convergence theory of the inversion-based AFC (thesis ch. 5.6, Theorem 4, Remark 8, Table 5.1).

With ideal inversion (E = 0, M = 1) the single-tone IAFC loop has the characteristic equation
(5.50) 1 + mu zh^-d / (zh - 1) = 0 in zh = z e^{-j w}, i.e. the polynomial
zh^(d+1) - zh^d + mu = 0; with m tones at small frequencies (5.56) mu becomes m mu.

Closed forms: mu_bar = 2 sin(pi / (4d + 2)) / m (5.44, 5.57), mu_o = d^d / (m (d+1)^(d+1))
(5.45, 5.59), p_o = d / (d + 1) (5.46).  The numerical counterparts below find the same numbers
from the roots of (5.50) by brute force, so the two can be checked against each other.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import brentq, minimize_scalar


def mu_max_closed(d: int, m: int = 1) -> float:
    return 2.0 * np.sin(np.pi / (4 * d + 2)) / m


def mu_opt_closed(d: int, m: int = 1) -> float:
    return d**d / (m * (d + 1) ** (d + 1))


def p_opt_closed(d: int) -> float:
    return d / (d + 1)


def dominant_pole(mu: float, d: int, m: int = 1) -> float:
    """Largest root magnitude of zh^(d+1) - zh^d + m mu = 0 (eq. 5.50 / 5.56)."""
    c = np.zeros(d + 2)
    c[0], c[1], c[-1] = 1.0, -1.0, m * mu
    return float(np.max(np.abs(np.roots(c))))


def mu_max_numeric(d: int, m: int = 1) -> float:
    """Smallest mu > 0 at which the dominant pole reaches the unit circle."""
    hi = 4.0 / m
    grid = np.linspace(1e-6, hi, 4000)
    rho = np.array([dominant_pole(x, d, m) for x in grid])
    k = int(np.argmax(rho >= 1.0))
    return float(brentq(lambda x: dominant_pole(x, d, m) - 1.0, grid[k - 1], grid[k], xtol=1e-12))


def mu_opt_numeric(d: int, m: int = 1) -> tuple[float, float]:
    """(mu_o, p_o): the gain minimising the dominant pole magnitude, and that magnitude."""
    ub = mu_max_numeric(d, m)
    grid = np.linspace(ub * 1e-3, ub, 2000)
    rho = np.array([dominant_pole(x, d, m) for x in grid])
    k = int(np.argmin(rho))
    lo, hi = grid[max(k - 2, 0)], grid[min(k + 2, len(grid) - 1)]
    res = minimize_scalar(lambda x: dominant_pole(x, d, m), bounds=(lo, hi), method="bounded",
                          options=dict(xatol=1e-12))
    return float(res.x), float(res.fun)


# Table 5.1 as printed in the thesis (mu_max for d = 20 is printed "0.0.077")
THESIS_TABLE_5_1 = {1: (1.000, 0.250, 0.500), 3: (0.445, 0.101, 0.750), 10: (0.149, 0.035, 0.909), 20: (0.077, 0.018, 0.952)}


def table(delays, tones: int = 1) -> list[dict]:
    rows = []
    for d in delays:
        mo, po = mu_opt_numeric(d, tones)
        row = dict(d=d, tones=tones, mu_max=mu_max_closed(d, tones), mu_max_numeric=mu_max_numeric(d, tones),
                   mu_opt=mu_opt_closed(d, tones), mu_opt_numeric=mo, p_opt=p_opt_closed(d), p_opt_numeric=po)
        if tones == 1 and d in THESIS_TABLE_5_1:
            row["thesis"] = dict(zip(("mu_max", "mu_opt", "p_opt"), THESIS_TABLE_5_1[d]))
        rows.append(row)
    return rows
