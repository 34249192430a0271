"""What a rig (and physics) tells a design besides the model: the measured FRD and the known
drift of the flexible modes with spin speed.

- Sensitivity figures on the measured sine-sweep FRD (at its frequencies) and on the model (on a
  dense grid, since a sweep's sparse points miss sharp peaks at lightly damped modes).
- A Nyquist-type consistency check of the loop on the FRD against the model: the phase of
  det(I + P K) on the FRD must follow the model's within a bound at every sweep frequency, so
  the encirclement count (and with it closed-loop stability) the model predicts carries over.
- Mode-shifted models: gyroscopic coupling splits each bending mode into forward and backward
  whirls that move apart with speed; the identified model's lightly damped poles shifted by +-
  a fraction of their frequency (one for all modes, or one per mode and whirl direction,
  :mod:`ambdesign.stabilise.drift`) stand in for the spinning rotor.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..lti import matrices, modal_inverse, modal_kernel

#: largest cond(V) of a closed loop's eigenvectors for which :func:`loop_modes` gives the
#: sensitivity residues.  The loops of the search have cond(V) from 1e2 to 1e5 (the integrators
#: and the lightly damped modes near the unit circle); on 300 of them the modal per-axis peak
#: agrees with the LU-solved one to 1e-10 dB (2e-11 relative) whatever cond(V) was, and the
#: error bound eps * cond(V) stays at 2e-10 relative at 1e6 (1-norm condition number, as
#: :func:`ambdesign.lti.modal_inverse`).
LOOP_COND_MAX = 1e6


def _bandwidth(worst: np.ndarray, f_hz: np.ndarray) -> float:
    """The sensitivity bandwidth: the first frequency where the worst axis reaches -3 dB (the
    last frequency when it never does)."""
    above = np.nonzero(worst > 1 / np.sqrt(2))[0]
    return float(f_hz[above[0]]) if len(above) else float(f_hz[-1])


def _output_axes(Pf: np.ndarray, Kf: np.ndarray, f_hz: np.ndarray):
    """S_o = (I + P K)^-1 at each frequency, |diag S_o| (F, p), the worst axis per frequency and
    the sensitivity bandwidth."""
    So = np.linalg.inv(np.eye(Pf.shape[1]) + Pf @ Kf)
    d = np.abs(np.diagonal(So, axis1=1, axis2=2))
    worst = d.max(axis=1)
    return So, d, worst, _bandwidth(worst, f_hz)


@dataclass
class LoopModes:
    """The closed loop of a plant P and a controller K (u = K e, e = -y) as a realisation of
    S_o = (I + P K)^-1 in its eigen-coordinates (see :func:`loop_modes`): the closed-loop poles
    ``lam`` (N,) and, when the modal form is accurate, the residues ``W`` (N, p) of diag S_o,
    S_o,ii(z) = 1 + sum_k W[k, i] / (z - lam_k); None otherwise."""

    lam: np.ndarray
    W: np.ndarray | None

    @property
    def radius(self) -> float:
        """Closed-loop spectral radius (1/sample)."""
        return float(np.max(np.abs(self.lam)))


def loop_modes(P, K, cond_max: float = LOOP_COND_MAX) -> LoopModes:
    """Closed-loop poles and per-axis sensitivity residues of plant ``P`` with controller ``K``.

    With x = [x_P, x_K], u = C_K x_K and e = -(C_P x_P + d), the output sensitivity (y = S_o d)
    is realised by A_cl = [[A_P, B_P C_K], [-B_K C_P, A_K]], B_cl = [0; -B_K], C_cl = [C_P, 0],
    D_cl = I (strictly proper P and K).  One eigen-decomposition A_cl = V diag(lam) V^-1 gives
    the poles (the stability test) and the residues of the diagonal of S_o,
    W[k, i] = (C_cl V)[i, k] (V^-1 B_cl)[k, i], so S_o's diagonal on any grid costs O(F N p).

    Parameters
    ----------
    P, K : (A, B, C, D) tuples or StateSpace
        Plant (p outputs, m inputs) and controller (p inputs, m outputs), same sample time.
    cond_max : float
        Largest cond(V) for the residues (:func:`ambdesign.lti.modal_inverse`); above it, or with a
        feedthrough in P or K, ``W`` is None and the caller evaluates S_o on the grid.

    Returns
    -------
    LoopModes
    """
    Ap, Bp, Cp, Dp = matrices(P)
    Ak, Bk, Ck, Dk = matrices(K)
    n, nk = Ap.shape[0], Ak.shape[0]
    Acl = np.empty((n + nk, n + nk))
    Acl[:n, :n], Acl[:n, n:], Acl[n:, :n], Acl[n:, n:] = Ap, Bp @ Ck, -Bk @ Cp, Ak
    lam, V = np.linalg.eig(Acl)
    Vi = None if np.any(Dp) or np.any(Dk) else modal_inverse(V, cond_max)
    if Vi is None:
        return LoopModes(lam, None)
    CV = Cp @ V[:n]
    VB = -(Vi[:, n:] @ Bk)  # V^-1 [0; -B_K]
    return LoopModes(lam, CV.T * VB)


def axis_peak_modal(modes: LoopModes, f_hz: np.ndarray, dt: float) -> dict:
    """:func:`axis_peak` from the closed loop's modes (``modes.W`` not None) instead of the
    plant's and controller's frequency responses: the same figures to rounding (about 1e-12
    relative on the bench model), at O(F N p) per grid."""
    d = np.abs(1.0 + modal_kernel(modes.lam, f_hz, dt) @ modes.W)
    worst = d.max(axis=1)
    return {"peak_axis_db": float(20 * np.log10(worst.max())), "bandwidth_hz": _bandwidth(worst, f_hz)}


def axis_peak(Pf: np.ndarray, Kf: np.ndarray, f_hz: np.ndarray) -> dict:
    """The two figures of :func:`sensitivity_figures` a weight search ranks by, and nothing else
    (no singular values, no input sensitivity): the per-axis output-sensitivity peak
    ``peak_axis_db`` (dB; the diagonal of S_o = (I + P K)^-1, ISO 14839-3 style) and the
    sensitivity bandwidth ``bandwidth_hz`` (Hz).  The same arithmetic as
    :func:`sensitivity_figures`, so both give the same bits.

    Parameters
    ----------
    Pf, Kf : (F, p, m), (F, m, p) complex arrays
        Plant and controller frequency responses (K maps e = -y to u).
    f_hz : (F,) array
        Their frequencies (Hz).
    """
    _, _, worst, bw = _output_axes(Pf, Kf, f_hz)
    return {"peak_axis_db": float(20 * np.log10(worst.max())), "bandwidth_hz": bw}


def sv_curve(Pf: np.ndarray, Kf: np.ndarray) -> np.ndarray:
    """The largest singular value of S_o = (I + P K)^-1 at each frequency, (F,), for plant and
    controller responses ``Pf``, ``Kf`` as in :func:`axis_peak`; the arithmetic of
    :func:`sensitivity_figures`'s ``peak_sv_db``, so both give the same bits."""
    So = np.linalg.inv(np.eye(Pf.shape[1]) + Pf @ Kf)
    return np.linalg.svd(So, compute_uv=False)[:, 0]


def sv_peak(Pf: np.ndarray, Kf: np.ndarray, f_hz: np.ndarray) -> tuple[float, float]:
    """The worst-direction output-sensitivity peak: max over ``f_hz`` (Hz) of :func:`sv_curve`
    (dB) and its frequency (Hz), the quantity of the MIMO rule of
    :func:`ambdesign.stabilise.search.search`."""
    sv = sv_curve(Pf, Kf)
    return float(20 * np.log10(sv.max())), float(f_hz[int(np.argmax(sv))])


def sensitivity_figures(Pf: np.ndarray, Kf: np.ndarray, f_hz: np.ndarray) -> dict:
    """Output sensitivity S_o = (I + P K)^-1 and input sensitivity S_i = (I + K P)^-1 (K maps
    e = -y to u) at each frequency: per-axis (diagonal, ISO 14839-3 style) and singular-value
    peaks in dB, the sensitivity bandwidth (first frequency where the worst axis reaches -3 dB)
    and the per-loop disk margins from the diagonal of S_i (loop-at-a-time, skew 0)."""
    So, d, worst, bw = _output_axes(Pf, Kf, f_hz)
    Si = np.linalg.inv(np.eye(Kf.shape[1]) + Kf @ Pf)
    sv = np.linalg.svd(So, compute_uv=False)[:, 0]
    si = np.diagonal(Si, axis1=1, axis2=2)
    si_sv = np.linalg.svd(Si, compute_uv=False)[:, 0]
    alpha = 1.0 / np.max(np.abs(si - 0.5), axis=0)  # disk margin per input loop (Seiler et al. 2020)
    a = np.minimum(alpha, 1.999)
    gm_db = 20 * np.log10((1 + a / 2) / (1 - a / 2))
    pm_deg = np.degrees(2 * np.arctan(a / 2))
    return {
        "peak_axis_db": float(20 * np.log10(worst.max())),
        "peak_axis_hz": float(f_hz[np.argmax(worst)]),
        "peak_axis_db_each": (20 * np.log10(d.max(axis=0))).tolist(),
        "peak_sv_db": float(20 * np.log10(sv.max())),
        "input_peak_axis_db": float(20 * np.log10(np.abs(si).max())),
        "input_peak_sv_db": float(20 * np.log10(si_sv.max())),
        "bandwidth_hz": bw,
        "disk_alpha": alpha.tolist(),
        "disk_gain_margin_db": gm_db.tolist(),
        "disk_phase_margin_deg": pm_deg.tolist(),
        "So": So,
    }


def nyquist_consistency_deg(Pf_meas: np.ndarray, Pf_model: np.ndarray, Kf: np.ndarray) -> float:
    """Largest phase difference (degrees) between det(I + P K) on the measured FRD and on the
    model at the same frequencies.  Below 90 degrees everywhere, the two curves cannot wind
    differently about the origin between neighbouring points of a dense enough sweep."""
    I = np.eye(Pf_meas.shape[1])
    dm = np.linalg.det(I + Pf_meas @ Kf)
    dn = np.linalg.det(I + Pf_model @ Kf)
    return float(np.degrees(np.max(np.abs(np.angle(dm / dn)))))


def shift_modes(A, B, C, D, dt: float, fraction, f_min_hz: float = 300.0, zeta_max: float = 0.05,
                modes_hz=None):
    """The model with every lightly damped pole above ``f_min_hz`` moved to (1 + fraction) times
    its frequency at the same damping (residues kept), returned as a real state space.

    Parameters
    ----------
    A, B, C, D : arrays
        The discrete model (sample time ``dt``, s).
    fraction : float or (k,) array
        The relative shift: one for every pole, or, with ``modes_hz``, one per mode.
    modes_hz : (k,) array, optional
        The modes the fractions belong to (Hz): each moved pole takes the fraction of the mode
        nearest to it in log-frequency (the cells of :func:`ambdesign.stabilise.drift.measured_drift`).
    """
    z, V = np.linalg.eig(np.asarray(A, float))
    s = np.log(z.astype(complex)) / dt
    f = np.abs(s) / (2 * np.pi)
    zeta = -s.real / np.maximum(np.abs(s), 1e-300)
    sel = (f > f_min_hz) & (zeta < zeta_max) & (np.abs(s.imag) > 0)
    s2 = s.copy()
    if modes_hz is None:
        s2[sel] = s[sel] * (1.0 + fraction)
    elif np.any(sel):
        lm = np.log(np.asarray(modes_hz, float))
        k = np.argmin(np.abs(np.log(f[sel])[:, None] - lm[None, :]), axis=1)
        s2[sel] = s[sel] * (1.0 + np.asarray(fraction, float)[k])
    z2 = np.where(sel, np.exp(s2 * dt), z)
    Vi = np.linalg.inv(V)
    A2 = (V * z2) @ Vi
    return A2.real, np.asarray(B, float), np.asarray(C, float), np.asarray(D, float)


def resonance_grid(f_hz: np.ndarray, poles_z: np.ndarray, dt: float, zeta_max: float = 0.05) -> np.ndarray:
    """The grid plus, for every lightly damped pole, frequencies across its half-power width
    (f (1 + k zeta), k = -2..2), so that a sharp peak is sampled at its top."""
    z = poles_z[np.abs(poles_z) > 1e-9]
    s = np.log(z.astype(complex)) / dt
    f = np.abs(s) / (2 * np.pi)
    zeta = -s.real / np.maximum(np.abs(s), 1e-300)
    sel = (s.imag > 0) & (zeta < zeta_max) & (f < 0.5 / dt)
    extra = (f[sel][:, None] * (1 + np.outer(zeta[sel], [-2, -1, -0.5, 0, 0.5, 1, 2]))).ravel()
    out = np.unique(np.concatenate([f_hz, extra]))
    return out[(out > 0) & (out < 0.5 / dt)]
