"""What the plant stage reports about a plant and its experiments (thesis ch. 2): the unstable
poles and flexible modes, the initial controller's closed loop over the recipe speeds, the peaks
of an experiment record and the labelled truth check of the sine-sweep FRD."""

from __future__ import annotations

import control as ct
import numpy as np

from ..numerics import closed_loop_radius
from .fe_import import reduction_error_percent

#: Flexible modes closer than this (Hz) are reported once (the two planes of one bending mode).
MODE_DEDUPE_HZ = 1.0
#: Upper end (Hz) of the band over which the sweep FRD is compared with the truth model.
SWEEP_TRUTH_BAND_HZ = 1000.0


def pole_summary(A: np.ndarray, dt: float, continuous: bool = False) -> dict:
    """Unstable poles and lightly damped modes (Hz) below the Nyquist frequency.

    Parameters
    ----------
    A : (n, n) array
        State matrix of a discrete plant (poles mapped by s = ln z / dt; modes above Nyquist
        alias) or, with ``continuous``, the continuous-time A of the physics (1/s).
    dt : float
        Sample time (s); 0.5 / dt bounds the modes reported.
    continuous : bool
        Whether ``A`` is continuous-time.

    Returns
    -------
    dict
        ``unstable_pole_count``, ``unstable_poles_hz`` (|s| / 2 pi of Re s > 0, sorted),
        ``flexible_modes_hz`` and ``flexible_damping`` (modes with zeta < 0.1 between 200 Hz
        and Nyquist, sorted by frequency).
    """
    if continuous:
        s = np.linalg.eigvals(A)
    else:
        z = np.linalg.eigvals(A)
        z = z[np.abs(z) > 1e-9]
        s = np.log(z.astype(complex)) / dt
    uns = s[s.real > 1e-9]
    f = np.abs(s) / (2 * np.pi)
    zeta = -s.real / np.maximum(np.abs(s), 1e-12)
    sel = (s.imag > 0) & (zeta < 0.1) & (f > 200) & (f < 0.5 / dt)
    order = np.argsort(f[sel])
    return {
        "unstable_pole_count": int(len(uns)),
        "unstable_poles_hz": sorted(np.round(np.abs(uns) / (2 * np.pi), 2).tolist()),
        "flexible_modes_hz": np.round(f[sel][order], 1).tolist(),
        "flexible_damping": np.round(zeta[sel][order], 5).tolist(),
    }


def dedupe(freqs: list[float], tol_hz: float = MODE_DEDUPE_HZ) -> list[float]:
    """The sorted frequencies (Hz) with each run closer than ``tol_hz`` kept once (its lowest)."""
    out: list[float] = []
    for f in sorted(freqs):
        if not out or f - out[-1] > tol_hz:
            out.append(f)
    return out


def bench_metrics(sp, speeds: list[float], n_states: int, dt: float) -> dict:
    """Pole, mode and physics figures of the bench spindle ``sp`` (a :class:`Spindle`).

    ``speeds`` (Hz, sorted): the poles at the lowest speed and the modes at the highest are
    reported; ``n_states`` is the order of the discrete truth model; ``dt`` (s) the sample time.
    Keys are the plant stage's metric names.
    """
    summ = pole_summary(sp.continuous(speeds[0])[0], dt, continuous=True)
    summ_max = pole_summary(sp.continuous(speeds[-1])[0], dt, continuous=True)
    modes = dedupe(summ["flexible_modes_hz"])
    return dict(
        n_states=int(n_states),
        unstable_pole_count=summ["unstable_pole_count"],
        unstable_poles_hz=summ["unstable_poles_hz"],
        flexible_modes_hz=modes,
        flexible_modes_damping=[summ["flexible_damping"][summ["flexible_modes_hz"].index(m)] for m in modes],
        flexible_modes_hz_max_speed=dedupe(summ_max["flexible_modes_hz"]),
        rotor_mass_kg=sp.mass_kg,
        modal_reduction_error_percent=reduction_error_percent(
            sp.fe, sp.n_modes, sp.sensor_nodes, sp.bearing_nodes, np.geomspace(10, 0.5 / dt, 300)),
        negative_stiffness_n_per_um=(sp.ks * 1e-6).tolist(),
        force_current_gain_n_per_a=sp.ki.tolist(),
        speeds_hz=speeds,
    )


def file_metrics(A: np.ndarray, dt: float) -> dict:
    """Pole and mode figures of a discrete plant file's state matrix ``A`` (sample time ``dt``, s)."""
    summ = pole_summary(A, dt)
    return dict(n_states=int(A.shape[0]), unstable_pole_count=summ["unstable_pole_count"],
                unstable_poles_hz=summ["unstable_poles_hz"], flexible_modes_hz=dedupe(summ["flexible_modes_hz"]))


def initial_loop_radius(truths: dict, K: ct.StateSpace, dt: float) -> tuple[float, float]:
    """Worst closed-loop spectral radius of the initial controller over the truth models.

    Parameters
    ----------
    truths : dict
        speed (Hz) -> (A, B, C, D) discrete truth model; the first four inputs are the commands.
    K : StateSpace
        The initial controller, u = K (r - y).
    dt : float
        Sample time (s) of the truth models and K.

    Returns
    -------
    (speed_hz, radius)
        The speed at which the radius is largest (the first of equals) and that radius.
    """
    radii = {v: closed_loop_radius(ct.ss(A, B[:, :4], C, D[:, :4], dt), K) for v, (A, B, C, D) in truths.items()}
    worst = max(radii, key=radii.get)
    return worst, radii[worst]


def record_peaks(rec) -> tuple[float, float]:
    """(max radial touchdown-bearing displacement (um), max |u| (V)) of an experiment record."""
    return float(rec.gap.max()), float(np.abs(rec.u).max())


def rms(y: np.ndarray) -> list[float]:
    """Per-column RMS of an (N, k) record."""
    return np.sqrt(np.mean(y ** 2, axis=0)).tolist()


def truth_frd(truth, f_hz: np.ndarray, dt: float) -> np.ndarray:
    """(F, 4, 4) response of the truth model (A, B, C, D) from the four commands to the four
    sensors at ``f_hz`` (Hz), evaluated at z = exp(j 2 pi f dt)."""
    return ct.ss(*truth, dt)(np.exp(2j * np.pi * f_hz * dt))[:4, :4].transpose(2, 0, 1)


def truth_bode(truth, dt: float, n: int = 600) -> tuple[np.ndarray, np.ndarray]:
    """(f_hz (n,), H (n, 4, 4)): the truth model's response on a log grid from 5 Hz to the
    Nyquist frequency (the high-order curve of Fig. 2.3)."""
    f = np.geomspace(5, 0.5 / dt, n)
    return f, truth_frd(truth, f, dt)


def sweep_truth_error_db(f_hz: np.ndarray, P: np.ndarray, truth, dt: float,
                         f_max_hz: float = SWEEP_TRUTH_BAND_HZ) -> tuple[float, float]:
    """Labelled truth check: |20 log10 |P_sweep| / |P_truth|| (dB) over the entries of the
    (F, 4, 4) sweep FRD ``P`` at ``f_hz`` <= ``f_max_hz``; returns (median, max)."""
    err = np.abs(20 * np.log10(np.abs(P) / np.abs(truth_frd(truth, f_hz, dt))))
    band = f_hz <= f_max_hz
    return float(np.median(err[band])), float(np.max(err[band]))
