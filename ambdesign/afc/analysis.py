"""AFC analysis (thesis ch. 5.3-5.6, 6.2): exact LTI equivalents of the real-sine AFC laws, the
closed-loop dominant pole with the actual inversion error, and the choice of d and mu.

Real-sine laws with regressors sin/cos of the tone phase (frequency w in rad/sample), the error
e (the signal the AFC minimises) and the AFC output r (per channel):

- pseudo-gradient (6.9-6.11), LTI form (6.12):
      K_fwd = -mu sum_k ((cos w_k) z - 1) / (z^2 - 2 cos w_k z + 1) I
- GAFC with G_k = G(e^{j w_k}) (6.13-6.15):
      K_fwd = -mu sum_k ((Re G_k cos w_k + Im G_k sin w_k) z - Re G_k) / (z^2 - 2 cos w_k z + 1)
  (the thesis prints G_k; the gradient of |e|^2 needs its transpose G_k^T, which this code uses:
  for the symmetric G_ur1 of this plant the two nearly agree)
- IAFC (6.17-6.19), d = d1 + d2:
      K_fwd = -mu sum_k (cos(w_k (d+1)) z - cos(w_k d)) / (z^2 - 2 cos w_k z + 1) I

Closed loop (5.24): e = e_dist + G F_R r, r = K e, so the poles are the roots of
det(I - G F_R K) = 0; the dominant AFC pole is the largest-magnitude closed-loop pole whose
participation in the AFC states exceeds one half (participation factors |v_i w_i|).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import control as ct
import numpy as np

from ..lti import freqresp
from ..numerics import bisect_limit


def _siso(num, den, dt):
    return ct.ss(ct.tf(num, den, dt))


def iafc_matrices(mu: float, omegas, d: float, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C) of the IAFC (6.19) forward form, n channels, tones ``omegas`` (rad/sample), built
    directly (no transfer-function conversion): per channel and tone the state pair
    [s(t), s(t-1)] with s = z / (z^2 - 2 cos w z + 1) e, so that the output
    -mu (cos(w (d+1)) s(t) - cos(w d) s(t-1)) is -mu (cos(w (d+1)) z - cos(w d)) / (z^2 - 2 cos w z + 1) e.
    States are channel-major (the tones of channel 1, then channel 2, ...), as ``ct.append`` of
    the per-channel parallel sum orders them; D = 0.

    Returns
    -------
    A : (2 m n, 2 m n) array, B : (2 m n, n) array, C : (n, 2 m n) array
        m = len(omegas).
    """
    w = np.atleast_1d(np.asarray(omegas, float))
    m = len(w)
    a = np.zeros((2 * m, 2 * m))
    c = np.zeros(2 * m)
    for k, wk in enumerate(w):
        a[2 * k, 2 * k], a[2 * k, 2 * k + 1], a[2 * k + 1, 2 * k] = 2 * np.cos(wk), -1.0, 1.0
        c[2 * k], c[2 * k + 1] = -mu * np.cos(wk * (d + 1)), mu * np.cos(wk * d)
    b = np.zeros(2 * m)
    b[0::2] = 1.0
    # block-diagonal over the channels, written directly (the kron with I_n, without its overhead:
    # the same entries, issue 19)
    k = 2 * m
    A, B, C = np.zeros((n * k, n * k)), np.zeros((n * k, n)), np.zeros((n, n * k))
    for i in range(n):
        A[i * k:(i + 1) * k, i * k:(i + 1) * k] = a
        B[i * k:(i + 1) * k, i] = b
        C[i, i * k:(i + 1) * k] = c
    return A, B, C


def iafc_lti(mu: float, omegas, d: int, n: int, dt: float) -> ct.StateSpace:
    """(6.19) forward form, n channels, tones ``omegas`` (rad/sample): the realisation of
    :func:`iafc_matrices` as a StateSpace with sample time dt (s)."""
    A, B, C = iafc_matrices(mu, omegas, d, n)
    return ct.ss(A, B, C, np.zeros((n, n)), dt)


def iafc_lti_tf(mu: float, omegas, d: int, n: int, dt: float) -> ct.StateSpace:
    """The same IAFC through python-control's transfer-function conversion (SLICOT TD04AD),
    as the code before issue 19 built it; kept for the before/after benchmark and as an
    independent reference in the tests."""
    blocks = []
    for w in np.atleast_1d(omegas):
        blocks.append(_siso([-mu * np.cos(w * (d + 1)), mu * np.cos(w * d)], [1.0, -2 * np.cos(w), 1.0], dt))
    k = blocks[0]
    for b in blocks[1:]:
        k = ct.parallel(k, b)
    return ct.append(*([k] * n))


def pseudo_gradient_lti(mu: float, omegas, n: int, dt: float) -> ct.StateSpace:
    """(6.12) forward form."""
    return iafc_lti(mu, omegas, 0, n, dt)


def gafc_lti(mu: float, omegas, Gk: list[np.ndarray], dt: float) -> ct.StateSpace:
    """(6.15) forward form with the transposed G_k (see the module docstring)."""
    n = Gk[0].shape[0]
    Ks = None
    for w, G in zip(np.atleast_1d(omegas), Gk):
        Gt = G.T
        R, I = Gt.real, Gt.imag
        # each entry: -mu ((R cos w + I sin w) z - R) / (z^2 - 2 cos w z + 1)
        A = np.kron(np.eye(n), np.array([[2 * np.cos(w), -1.0], [1.0, 0.0]]))
        B = np.kron(np.eye(n), np.array([[1.0], [0.0]]))
        # state pair per input channel j: [s_j(t), s_j(t-1)] with s = 1/(z^2 - 2cz + 1) e_j z
        # output i: sum_j -mu (N1_ij s_j(t) - N0_ij s_j(t-1)), N1 = R cos w + I sin w, N0 = R
        N1 = R * np.cos(w) + I * np.sin(w)
        C = np.zeros((n, 2 * n))
        for j in range(n):
            C[:, 2 * j] = -mu * N1[:, j]
            C[:, 2 * j + 1] = mu * R[:, j]
        # s_j(t+1) = 2c s_j(t) - s_j(t-1) + e_j(t): transfer e -> s(t) is z^-1/(1 - 2c z^-1 + z^-2)
        # = z / (z^2 - 2cz + 1); output uses s(t) (numerator z) and s(t-1) (numerator 1)
        K = ct.ss(A, B, C, np.zeros((n, n)), dt)
        Ks = K if Ks is None else ct.parallel(Ks, K)
    return Ks


def theorem3_stable(Gk: np.ndarray, Gamma: np.ndarray, Phi: np.ndarray) -> bool:
    """Theorem 3 (small-gain AFC stability): Re lambda(G_k Gamma Phi) > 0 (sufficiently small mu)."""
    return bool(theorem3_margin(Gk, Gamma @ Phi) > 0)


def theorem3_margin(Gk: np.ndarray, GP: np.ndarray) -> float:
    """min_l Re lambda_l(G_k Gamma_k Phi_k), eq. (5.25): positive iff Theorem 3 holds at this tone.

    Parameters
    ----------
    Gk : (n, n) complex array
        The plant the AFC sees at the tone, G(e^{j w_k}) (with Remark 4's weighting: F_L G).
    GP : (n, n) complex array
        The law's Gamma_k Phi_k (:func:`law_product`).
    """
    return float(np.min(np.real(np.linalg.eigvals(np.asarray(Gk) @ np.asarray(GP)))))


def theorem3_poles(Gk: np.ndarray, GP: np.ndarray, w: float, mu: float) -> np.ndarray:
    """The small-mu closed-loop poles of Theorem 3's proof for the real-sine law (6.7, 6.8).

    A real sine is two complex tones +-w, each with mu / 2 (the residue of (6.9) at e^{jw} is
    -mu Gamma Phi e^{jw} / 2), so eq. (5.28) reads z = e^{jw} (1 - (mu / 2) lambda_l(G_k Gamma_k Phi_k)).

    Returns
    -------
    (n,) complex array
        The poles near e^{jw} (their conjugates are the poles near e^{-jw}).
    """
    lam = np.linalg.eigvals(np.asarray(Gk) @ np.asarray(GP))
    return np.exp(1j * w) * (1.0 - 0.5 * mu * lam)


#: The comparison laws of ch. 6.2 by their Gamma_k Phi_k: the pseudo-gradient (6.10-6.12, Gamma = Phi = I),
#: the GAFC (6.13-6.16, Gamma Phi = G_hat^H in both realisations) and the IAFC (6.17-6.19, e^{j w d} I).
LAWS = ("pseudo_gradient", "gafc", "iafc")


def law_product(law: str, G_hat_k: np.ndarray | None, w: float, d: float = 0.0,
                FL_k: np.ndarray | None = None, n: int | None = None) -> np.ndarray:
    """Gamma_k Phi_k of a real-sine law at the tone w (rad/sample), with Remark 4's weighting.

    Remark 4 (5.32): minimising |F_L e|, the update becomes -mu G_hat_k^H F_L(e^{jw})^H e^{-jwt} e_f,
    e_f = F_L e, so every law's Gamma_k Phi_k gains the factor F_L(e^{jw})^H on the right and the
    loop the AFC sees is F_L G.

    Parameters
    ----------
    law : {"pseudo_gradient", "gafc", "iafc"}
        Gamma = Phi = I (6.10, 6.11); Gamma Phi = G_hat_k^H (6.13 with Gamma = G_hat^H, Phi = I, or
        6.14/6.16 with Gamma = I, Phi = G_hat^H); Gamma Phi = e^{j w d} I (6.17, 6.18).
    G_hat_k : (n, n) complex array or None
        The model's frequency response at the tone (GAFC only).
    FL_k : (n, n) complex array or None
        F_L(e^{jw}); None: I_n, as the thesis uses (ch. 6.3).

    Returns
    -------
    (n, n) complex array
    """
    if n is None:
        n = (G_hat_k if G_hat_k is not None else FL_k).shape[0]
    FLh = np.eye(n) if FL_k is None else np.asarray(FL_k).conj().T
    if law == "pseudo_gradient":
        return FLh.astype(complex)
    if law == "gafc":
        return np.asarray(G_hat_k).conj().T @ FLh
    if law == "iafc":
        return np.exp(1j * w * d) * FLh
    raise ValueError(f"unknown AFC law {law!r}; one of {LAWS}")


def afc_matrices(mu: float, omegas, GP: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C) of the real-sine AFC (6.5-6.8) for arbitrary Gamma_k Phi_k: the forward form (6.9)

        K_fwd = -mu sum_k ((Re(Gamma_k Phi_k) cos w_k - Im(Gamma_k Phi_k) sin w_k) z - Re(Gamma_k Phi_k))
                / (z^2 - 2 cos w_k z + 1),

    one state pair [s_j(t), s_j(t-1)] per tone and input channel j, s = z / (z^2 - 2 cos w z + 1) e_j;
    D = 0.  Gamma Phi = I is the pseudo-gradient (6.12), G_hat^H the GAFC (6.15), e^{jwd} I the IAFC (6.19).

    Parameters
    ----------
    mu : float
        Adaptation gain.
    omegas : (m,) array
        Tones (rad/sample).
    GP : list of m (n, n) complex arrays
        Gamma_k Phi_k per tone (:func:`law_product`).

    Returns
    -------
    A : (2 m n, 2 m n) array, B : (2 m n, n) array, C : (n, 2 m n) array
    """
    w = np.atleast_1d(np.asarray(omegas, float))
    n = np.asarray(GP[0]).shape[0]
    m = len(w)
    # tone k's block (its 2 n states, channel by channel) written directly: the entries of the block
    # diagonal of kron(I_n, [[2 cos w_k, -1], [1, 0]]) and of kron(I_n, [1, 0]^T) (issue 19)
    A, B, C = np.zeros((2 * m * n, 2 * m * n)), np.zeros((2 * m * n, n)), np.zeros((n, 2 * m * n))
    j = np.arange(n)
    for k, (wk, P) in enumerate(zip(w, GP)):
        P = np.asarray(P, complex)
        N1 = P.real * np.cos(wk) - P.imag * np.sin(wk)
        r = 2 * k * n + 2 * j  # the first state of each pair
        A[r, r], A[r, r + 1], A[r + 1, r] = 2 * np.cos(wk), -1.0, 1.0
        B[r, j] = 1.0
        C[:, r], C[:, r + 1] = -mu * N1, mu * P.real
    return A, B, C


def afc_poles(GF, K) -> np.ndarray:
    """The closed-loop poles of e = G F r + e_d, r = K e that participate mostly in the AFC states
    (participation above one half; all poles when none does): the AFC modes whose slowest one is
    :func:`dominant_afc_pole`.  Arguments as there."""
    return _afc_poles_of(*_afc_loop(GF, K))


def _afc_loop(GF, K) -> tuple[np.ndarray, int]:
    """The :func:`loop_matrix` of G F and the forward-form AFC K, and the plant's state count."""
    Ag, Bg, Cg, Dg = _abcd(GF)
    Ak, Bk, Ck, Dk = _abcd(K)
    if Dk is not None and np.any(Dk):
        raise ValueError("use the forward (strictly proper) AFC form")
    return loop_matrix((Ag, Bg, Cg, Dg), (Ak, Bk, Ck)), Ag.shape[0]


def _afc_poles_of(Acl: np.ndarray, ng: int) -> np.ndarray:
    lam, _, _, sel = afc_modes(Acl, ng)
    return lam[sel] if np.any(sel) else lam


#: How many modes (a conjugate pair counted once), largest |p| first, :func:`_dominant_of` tests for
#: AFC participation by inverse iteration before it falls back to the whole eigen-decomposition.
DOMINANT_CANDIDATES = 16
#: The relative shift of the inverse iteration off the computed eigenvalue (keeps the LU regular).
_SHIFT = 1e-13


def _afc_participation(Acl: np.ndarray, lam: complex, ng: int) -> float | None:
    """The share of the mode ``lam`` of ``Acl`` in the AFC states (the states after ``ng``):
    sum_{j > ng} |v_j w_j| / sum_j |v_j w_j| with v, w its right and left eigenvectors, the
    participation factors of :func:`afc_modes` (invariant to the eigenvectors' scaling), from two
    steps of inverse iteration on one LU of (Acl - lam I) (LAPACK zgetrf/zgetrs; lam shifted by
    :data:`_SHIFT` |lam|, so that the factor is regular); None where the factor is singular or a
    solve is not finite."""
    from scipy.linalg.lapack import zgetrf, zgetrs

    n = Acl.shape[0]
    M = Acl.astype(complex)
    M.flat[::n + 1] -= lam + _SHIFT * max(abs(lam), 1.0) * (1 + 1j)
    lu, piv, info = zgetrf(M, overwrite_a=1)
    if info != 0:
        return None
    v = np.ones(n, complex)
    w = v
    for _ in range(2):  # no normalisation between the steps: the shares do not depend on the scale
        v, i1 = zgetrs(lu, piv, v)
        w, i2 = zgetrs(lu, piv, w, trans=2)  # (Acl - shift I)^H w = b: the left vector, conjugated
        if i1 or i2:
            return None
    v, w = v / np.abs(v).max(), w / np.abs(w).max()
    part = np.abs(v) * np.abs(w)
    total = float(part.sum())
    if not np.isfinite(total) or total == 0:
        return None
    return float(part[ng:].sum() / total)


def _dominant_of(Acl: np.ndarray, ng: int, lam: np.ndarray | None = None) -> float:
    """:func:`dominant_afc_pole` of a :func:`loop_matrix`: the largest |p| among its modes with AFC
    participation above one half (all modes when none has), without the whole eigen-decomposition
    (issue 19).  The eigenvalues come from LAPACK without vectors (``lam``, when the caller has
    them); the modes are tested largest |p| first (a conjugate pair once: the same participation),
    each by :func:`_afc_participation`, and the first AFC mode is the answer.  Where none of the
    first :data:`DOMINANT_CANDIDATES` is an AFC mode (or a solve fails) the participation of every
    mode is taken from the eigen-decomposition (:func:`afc_modes`), the computation before issue 19.
    The same modes and participations as :func:`afc_modes`: the eigenvalues and the shares differ
    by rounding only (measured on the bench's loops: below 1e-12)."""
    lam = np.linalg.eigvals(Acl) if lam is None else lam
    mag = np.abs(lam)
    seen = {}
    for i in np.argsort(-mag, kind="stable"):
        key = (lam[i].real, abs(lam[i].imag))
        if key not in seen:
            if len(seen) >= DOMINANT_CANDIDATES:
                break
            seen[key] = _afc_participation(Acl, complex(lam[i]), ng)
            if seen[key] is None:
                break
        if seen[key] > 0.5:
            return float(mag[i])
    return float(np.max(np.abs(_afc_poles_of(Acl, ng))))


#: Every pole of the loop (LAPACK's eigenvalues without eigenvectors) inside this radius decides
#: that the dominant AFC pole is inside the unit circle (:func:`afc_pole_reaches`).  The margin
#: covers the rounding difference between LAPACK's eigenvalues with and without vectors (each
#: backward stable: a few eps times the eigenvalue's condition number; 1e-7 is 5e8 eps).
FAST_STABLE_RADIUS = 1.0 - 1e-7


def afc_pole_reaches(GF, K) -> bool:
    """``dominant_afc_pole(GF, K) >= 1`` (the stability test of the gain searches: a dominant AFC
    pole on or outside the unit circle), decided without the eigenvectors where it can be.

    The AFC poles are among the poles of the loop, so when every pole lies inside
    :data:`FAST_STABLE_RADIUS` (``numpy.linalg.eigvals``, about half the cost of the
    eigen-decomposition and its inverse that the participation factors need) the answer is False.
    Otherwise it is :func:`dominant_afc_pole`'s own comparison on the same loop matrix, so the
    answer is the same in every case (issue 19: the bisections for mu_bar need only this bit).
    Not a thesis equation; the test of Corollary 4's loop (5.24) as :func:`dominant_afc_pole`.

    Parameters
    ----------
    GF, K
        As :func:`dominant_afc_pole`.

    Returns
    -------
    bool
    """
    Acl, ng = _afc_loop(GF, K)
    lam = np.linalg.eigvals(Acl)
    if float(np.max(np.abs(lam))) < FAST_STABLE_RADIUS:
        return False
    return _dominant_of(Acl, ng, lam) >= 1


def loop_matrix(G, K) -> np.ndarray:
    """The state matrix of the loop e = G r + e_d, r = K e (eq. 6.19's forward form, K strictly
    proper): x_g+ = Ag x_g + Bg r, e = Cg x_g + Dg r; x_k+ = Ak x_k + Bk e, r = Ck x_k.

    Parameters
    ----------
    G : tuple (Ag, Bg, Cg, Dg)
        The loop G F_R (or F_L G), ng states.
    K : tuple (Ak, Bk, Ck)
        The AFC (or comparison law), nk states.

    Returns
    -------
    ndarray, shape (ng + nk, ng + nk)
        [[Ag, Bg Ck], [Bk Cg, Ak + Bk Dg Ck]], the plant's states first.
    """
    Ag, Bg, Cg, Dg = G
    Ak, Bk, Ck = K
    ng, nk = Ag.shape[0], Ak.shape[0]
    out = np.empty((ng + nk, ng + nk), np.result_type(Ag, Bg, Cg, Dg, Ak, Bk, Ck))
    out[:ng, :ng], out[:ng, ng:] = Ag, Bg @ Ck  # np.block's entries, without its checks (issue 19)
    out[ng:, :ng], out[ng:, ng:] = Bk @ Cg, Ak + Bk @ Dg @ Ck
    return out


def afc_modes(Acl: np.ndarray, ng: int):
    """The eigen-decomposition of a :func:`loop_matrix` and which modes are the AFC's: those whose
    participation factors (|v_i w_i|, right and left eigenvectors) lie above one half in the AFC
    states (the states after the first ``ng``).

    Returns
    -------
    lam : (N,) complex array
        The closed-loop poles.
    V, Vinv : (N, N) complex arrays
        Right eigenvectors and their inverse (the left eigenvectors as rows).
    sel : (N,) bool array
        The AFC modes.
    """
    lam, V = np.linalg.eig(Acl)
    Vinv = np.linalg.inv(V)
    part = np.abs(V * Vinv.T)
    sel = part[ng:].sum(axis=0) / np.maximum(part.sum(axis=0), 1e-300) > 0.5
    return lam, V, Vinv, sel


def error_weight(gains, lowpass_hz: float | None, dt: float) -> ct.StateSpace | None:
    """Remark 4's weighting F_L(z) = diag(gains) N(z), N = (1 - a) z / (z - a), a = exp(-2 pi f_c dt)
    (a first-order low pass with unit DC gain; N = 1 without ``lowpass_hz``).  None for F_L = I_n,
    the thesis's choice (ch. 6.3)."""
    g = np.asarray(gains, float)
    if lowpass_hz is None and np.all(g == 1.0):
        return None
    if lowpass_hz is None:
        return ct.ss(np.zeros((0, 0)), np.zeros((0, g.size)), np.zeros((g.size, 0)), np.diag(g), dt)
    a = float(np.exp(-2 * np.pi * lowpass_hz * dt))
    n = g.size
    return ct.ss(a * np.eye(n), np.eye(n), (1 - a) * a * np.diag(g), (1 - a) * np.diag(g), dt)


def dominant_afc_pole(GF, K) -> float:
    """Largest |p| among the closed-loop poles of e = G F r + e_d, r = K e that participate
    mostly in the AFC states of K.

    Parameters
    ----------
    GF : StateSpace or (A, B, C, D) tuple
        The loop G F_R (ng states).
    K : StateSpace or (A, B, C) / (A, B, C, D) tuple
        The AFC in its forward (strictly proper) form, e.g. :func:`iafc_matrices`.

    Computed by :func:`_dominant_of` (eigenvalues without vectors, the participation of the largest
    modes by inverse iteration; issue 19); :func:`dominant_afc_pole_eig` is the eigen-decomposition
    of every mode, the path before it, kept as the reference.
    """
    return _dominant_of(*_afc_loop(GF, K))


def dominant_afc_pole_eig(GF, K) -> float:
    """:func:`dominant_afc_pole` from the whole eigen-decomposition (:func:`afc_modes`): the
    computation before issue 19, kept as the tests' reference (tests/test_afc_dominant_fast.py)."""
    return float(np.max(np.abs(afc_poles(GF, K))))


def _abcd(sys):
    """(A, B, C, D) arrays of a StateSpace or a tuple (D None when the tuple has three)."""
    if isinstance(sys, ct.StateSpace):
        return tuple(np.asarray(x) for x in (sys.A, sys.B, sys.C, sys.D))
    m = tuple(np.asarray(x) for x in sys)
    return m if len(m) == 4 else m + (None,)


@dataclass
class AFCChoice:
    d: int
    mu: float
    p_worst: float
    speeds_hz: np.ndarray
    p_by_speed: np.ndarray
    table: list  # (d, mu, p_worst, mu_bar) for every delay tried
    #: d -> the dominant pole over the speeds at that delay's chosen gain (each delay with one), as the
    #: search computed it: the convergence figure's curves (:func:`ambdesign.afc.design.convergence_curves`)
    p_by_delay: dict = field(default_factory=dict)


def dominant_poles_by_speed(GF: ct.StateSpace, mu: float, speeds_hz, d: float, dt: float,
                            harmonics=(1,)) -> np.ndarray:
    """The dominant AFC pole of the IAFC (6.19) with gain mu and phase advance d in the loop with
    G F_R, at each speed (tones = harmonics x speed)."""
    P = _abcd(GF)
    n = P[2].shape[0]
    return np.array([dominant_afc_pole(P, iafc_matrices(mu, [2 * np.pi * h * s * dt for h in harmonics], d, n))
                     for s in np.atleast_1d(speeds_hz)])


def dominant_pole_reaches(GF, mu: float, speed_hz: float, d: float, dt: float, harmonics=(1,)) -> bool:
    """``dominant_poles_by_speed(GF, mu, [speed_hz], d, dt, harmonics)[0] >= 1``, the same answer,
    by :func:`afc_pole_reaches` (no eigenvectors where every pole of the loop is well inside)."""
    P = _abcd(GF)
    return afc_pole_reaches(P, iafc_matrices(mu, [2 * np.pi * h * speed_hz * dt for h in harmonics], d, P[2].shape[0]))


def _law_gp(law: str, G_hat, F_L, f, dt: float, d: float, n: int) -> tuple[list, list]:
    """The tones ``f`` (Hz) in rad/sample and the law's Gamma_k Phi_k there (:func:`law_poles_by_speed`)."""
    Gh = freqresp(G_hat, f, dt) if law == "gafc" else [None] * len(f)
    FL = freqresp(F_L, f, dt) if F_L is not None else [None] * len(f)
    w = [2 * np.pi * x * dt for x in f]
    return w, [law_product(law, Gh[k], w[k], d, FL[k], n) for k in range(len(f))]


def law_pole_reaches(G: ct.StateSpace, law: str, mu: float, speed_hz: float, dt: float, harmonics=(1,), *,
                     G_hat: ct.StateSpace | None = None, F_L: ct.StateSpace | None = None, d: float = 0.0) -> bool:
    """``law_poles_by_speed(G, law, mu, [speed_hz], dt, harmonics, ...)[0] >= 1``, the same answer,
    by :func:`afc_pole_reaches` (no eigenvectors where every pole of the loop is well inside).
    Arguments as :func:`law_poles_by_speed`."""
    G_hat = G if G_hat is None else G_hat
    loop = G if F_L is None else F_L * G
    P = _abcd(loop)
    w, GP = _law_gp(law, G_hat, F_L, [h * speed_hz for h in harmonics], dt, d, P[2].shape[0])
    return afc_pole_reaches(P, afc_matrices(mu, w, GP))


def law_poles_by_speed(G: ct.StateSpace, law: str, mu: float, speeds_hz, dt: float, harmonics=(1,), *,
                       G_hat: ct.StateSpace | None = None, F_L: ct.StateSpace | None = None, d: float = 0.0,
                       fastest: bool = False) -> np.ndarray:
    """The dominant closed-loop AFC pole of a real-sine law with arbitrary Gamma_k Phi_k (Theorem 3's
    loop det(I - F_L G K) = 0 solved exactly, K of (6.9)) at each speed, tones = harmonics x speed.

    Parameters
    ----------
    G : StateSpace
        The loop the AFC drives (r -> e, n x n, sample time dt): the truth, or the model.
    law : {"pseudo_gradient", "gafc", "iafc"}
        See :func:`law_product`.
    mu : float
        The gain.
    G_hat : StateSpace, optional
        The model in the GAFC's Gamma Phi = G_hat^H (default: G itself, G = G_hat).
    F_L : StateSpace, optional
        Remark 4's weighting (None: I_n); the loop becomes F_L G, Gamma Phi gains F_L^H.
    d : float
        The IAFC's phase advance (law "iafc").
    fastest : bool
        Return also the fastest AFC mode (the smallest |p| among the AFC poles).

    Returns
    -------
    (S,) array, or (S, 2) array [dominant, fastest] with ``fastest``
    """
    G_hat = G if G_hat is None else G_hat
    loop = G if F_L is None else F_L * G
    P = _abcd(loop)
    n = P[2].shape[0]
    out = []
    for s in np.atleast_1d(speeds_hz):
        w, GP = _law_gp(law, G_hat, F_L, [h * s for h in harmonics], dt, d, n)
        K = afc_matrices(mu, w, GP)
        if fastest:  # every AFC mode: the eigen-decomposition
            lam = np.abs(afc_poles(P, K))
            out.append((lam.max(), lam.min()))
        else:
            out.append(dominant_afc_pole(P, K))
    return np.array(out, float)


def theorem3_margin_by_speed(G: ct.StateSpace, law: str, speeds_hz, dt: float, harmonics=(1,), *,
                             G_hat: ct.StateSpace | None = None, F_L: ct.StateSpace | None = None,
                             d: float = 0.0) -> np.ndarray:
    """Theorem 3 (5.25) at each speed: min over the tones and l of Re lambda_l(G_k Gamma_k Phi_k)
    with the loop F_L G (positive: a small enough mu is stable there).  Arguments as
    :func:`law_poles_by_speed`."""
    G_hat = G if G_hat is None else G_hat
    out = []
    for s in np.atleast_1d(speeds_hz):
        f = [h * s for h in harmonics]
        Gk = freqresp(G if F_L is None else F_L * G, f, dt)
        Gh = freqresp(G_hat, f, dt)
        FL = freqresp(F_L, f, dt) if F_L is not None else [None] * len(f)
        out.append(min(theorem3_margin(Gk[k], law_product(law, Gh[k], 2 * np.pi * f[k] * dt, d, FL[k], Gk.shape[1]))
                       for k in range(len(f))))
    return np.array(out)


def choose_gain(G: ct.StateSpace, law: str, speeds_hz, harmonics, dt: float, *, gain_margin: float, mu_ref: float,
                F_L: ct.StateSpace | None = None, mu_grid_rel=None) -> AFCChoice:
    """The fixed gain of a comparison law (GAFC, pseudo-gradient) chosen as the IAFC's is
    (:func:`choose_delay_and_gain`): mu_bar the smallest gain whose dominant pole reaches the
    unit circle somewhere on the range (bisected to 0.2 %), then mu <= mu_bar / gain_margin minimising
    the worst dominant pole.  The grid is ``mu_ref`` x 1e-3 .. 12, 40 points (e.g. the IAFC's mu over
    the largest sigma_max(G_k)^2 of the range, Corollary 3: a fixed GAFC gain must suit the whole
    range, so the limit may lie far below the normalised gain).  ``d`` of the result is 0.

    The same result as :func:`choose_gain_reference`, bit for bit, with fewer solves (issue 19): each
    speed's tones and Gamma_k Phi_k once (they do not depend on the gain), and the rows as the delay
    search keeps them (:class:`_GridRows`: stability from the eigenvalues where they decide it, the
    admissible rows' dominant poles lazily).

    Raises
    ------
    ValueError
        When no gain of the grid is stable with the margin (e.g. Theorem 3 fails somewhere).
    """
    if not SEARCH_PRUNED:
        return choose_gain_reference(G, law, speeds_hz, harmonics, dt, gain_margin=gain_margin, mu_ref=mu_ref, F_L=F_L,
                                     mu_grid_rel=mu_grid_rel)
    speeds = np.asarray(speeds_hz, float)
    rel = np.geomspace(1e-3, 12.0, 40) if mu_grid_rel is None else np.asarray(mu_grid_rel)
    P = _abcd(G if F_L is None else F_L * G)  # law_poles_by_speed's loop and its Gamma_k Phi_k at each speed
    n = P[2].shape[0]
    gp = [_law_gp(law, G, F_L, [h * s for h in harmonics], dt, 0.0, n) for s in speeds]
    grid, order = _GridRows(lambda mu, i: loop_matrix(P, afc_matrices(mu, *gp[i])), P[0].shape[0], len(speeds)), \
        np.arange(len(speeds))
    unstable_rows = []
    for r in rel:
        hit, order = grid.row(r * mu_ref, order)
        unstable_rows.append(hit is not None)
        if hit is not None:
            break
    # the bisection needs only whether a speed's dominant pole reaches the circle (law_pole_reaches: the same answer)
    mu_bar, _, ok = grid.choose(
        unstable_rows, gain_margin,
        lambda mu: any(law_pole_reaches(G, law, mu, speeds[i], dt, harmonics, F_L=F_L) for i in order),
        lambda mu: law_poles_by_speed(G, law, mu, speeds, dt, harmonics, F_L=F_L))
    if not ok:
        raise ValueError(f"{law}: no stable gain with the margin {gain_margin:g} (mu_bar {mu_bar:.3g})")
    mu, pw, p = min(ok, key=lambda x: x[1])
    return AFCChoice(0, mu, pw, speeds, p, [(0, mu, pw, mu_bar)])


def choose_gain_reference(G: ct.StateSpace, law: str, speeds_hz, harmonics, dt: float, *, gain_margin: float, mu_ref: float,
                F_L: ct.StateSpace | None = None, mu_grid_rel=None) -> AFCChoice:
    """:func:`choose_gain` as written before its rows kept their eigenvalues (every speed of every row's
    dominant pole, :func:`law_poles_by_speed`): the tests' reference and the benchmark's "old".
    The fixed gain of a comparison law (GAFC, pseudo-gradient) chosen as the IAFC's is
    (:func:`choose_delay_and_gain`): mu_bar the smallest gain whose dominant pole reaches the
    unit circle somewhere on the range (bisected to 0.2 %), then mu <= mu_bar / gain_margin minimising
    the worst dominant pole.  The grid is ``mu_ref`` x 1e-3 .. 12, 40 points (e.g. the IAFC's mu over
    the largest sigma_max(G_k)^2 of the range, Corollary 3: a fixed GAFC gain must suit the whole
    range, so the limit may lie far below the normalised gain).  ``d`` of the result is 0.

    Raises
    ------
    ValueError
        When no gain of the grid is stable with the margin (e.g. Theorem 3 fails somewhere).
    """
    speeds = np.asarray(speeds_hz, float)
    rel = np.geomspace(1e-3, 12.0, 40) if mu_grid_rel is None else np.asarray(mu_grid_rel)
    poles = lambda mu, sp=speeds: law_poles_by_speed(G, law, mu, sp, dt, harmonics, F_L=F_L)  # noqa: E731
    rows = []
    for r in rel:
        p = poles(r * mu_ref)
        rows.append((r * mu_ref, float(p.max()), p))
        if p.max() >= 1:
            break
    unstable = [x[0] for x in rows if x[1] >= 1]
    mu_bar = unstable[0] if unstable else rows[-1][0]
    if unstable and len(rows) > 1:
        order = np.argsort(-rows[-1][2])
        # the bisection needs only whether a speed's dominant pole reaches the circle (law_pole_reaches: the same answer)
        mu_bar = bisect_limit(lambda mu: any(law_pole_reaches(G, law, mu, speeds[i], dt, harmonics, F_L=F_L) for i in order),
                              rows[-2][0], rows[-1][0], 2e-3)
    ok = [x for x in rows if x[0] <= mu_bar / gain_margin and x[1] < 1]
    if unstable:
        pm = poles(mu_bar / gain_margin)
        if pm.max() < 1:
            ok.append((mu_bar / gain_margin, float(pm.max()), pm))
    if not ok:
        raise ValueError(f"{law}: no stable gain with the margin {gain_margin:g} (mu_bar {mu_bar:.3g})")
    mu, pw, p = min(ok, key=lambda x: x[1])
    return AFCChoice(0, mu, pw, speeds, p, [(0, mu, pw, mu_bar)])


def gain_limits_by_speed(GF: ct.StateSpace, speeds_hz, harmonics, d: int, dt: float, mu_ref: float,
                         rtol: float = 1e-3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """mu_bar(w), mu_o(w) and p(mu_o(w)) at each speed with the actual G F_R: the numerical
    counterparts of (5.57) and (5.59) over the speed range (Figs. 6.6, 6.7).  mu_bar by bracketing
    on a geometric grid around ``mu_ref`` and bisection to ``rtol``; mu_o by bounded minimisation
    (scipy) of the dominant pole between the grid neighbours of the grid minimum.  The speeds are
    independent (:func:`gain_limits_at_speed`, which a caller may run in parallel)."""
    rows = [gain_limits_at_speed(GF, s, harmonics, d, dt, mu_ref, rtol) for s in np.atleast_1d(speeds_hz)]
    return tuple(np.array([r[k] for r in rows]) for k in range(3))


def gain_limits_at_speed(GF: ct.StateSpace, speed_hz: float, harmonics, d: int, dt: float, mu_ref: float,
                         rtol: float = 1e-3) -> tuple[float, float, float]:
    """(mu_bar, mu_o, p(mu_o)) at one speed: see :func:`gain_limits_by_speed` (mu_bar nan where the
    grid found no limit)."""
    from scipy.optimize import minimize_scalar

    grid = mu_ref * np.geomspace(0.05, 40.0, 40)
    f = lambda mu: float(dominant_poles_by_speed(GF, mu, [speed_hz], d, dt, harmonics)[0])  # noqa: E731
    p = []
    for mu in grid:
        p.append(f(mu))
        if p[-1] >= 1:
            break
    p = np.array(p)
    if p[-1] >= 1 and len(p) > 1:
        # f(mu) >= 1 by dominant_pole_reaches (the same answer; no eigenvectors where the loop is well inside)
        mb = bisect_limit(lambda mu: dominant_pole_reaches(GF, mu, speed_hz, d, dt, harmonics), grid[len(p) - 2],
                          grid[len(p) - 1], rtol)
    else:
        mb = np.nan
    k = int(np.argmin(p))
    a, b = grid[max(k - 1, 0)], grid[min(k + 1, len(p) - 1)]
    res = minimize_scalar(f, bounds=(a, b), method="bounded", options=dict(xatol=rtol * grid[k]))
    return mb, float(res.x), float(res.fun)


def threads() -> int:
    """Threads for the independent evaluations of the AFC design (``AMB_THREADS``, default 2,
    at most the CPUs this process may use).  The work is LAPACK's eigenvalue solver, which
    releases the GIL; BLAS itself stays on one thread per call (``runtime.pin_blas_threads``)."""
    import os

    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        cpus = os.cpu_count() or 1
    return max(1, min(int(os.environ.get("AMB_THREADS", 2)), cpus))


def run_parallel(tasks: list) -> list:
    """The results of the zero-argument callables ``tasks``, in order, computed on Dask's
    threaded scheduler with :func:`threads` workers (serially with one), dispatched in list order
    (:func:`_dispatch_keys`: a caller that lists the longest first gets them started first).  Every
    task computes exactly what it computes alone, so the results do not depend on the thread count
    or the order."""
    n = threads()
    if n <= 1 or len(tasks) < 2:
        return [t() for t in tasks]
    from concurrent.futures import ThreadPoolExecutor

    import dask
    import dask.threaded

    keys = _dispatch_keys(len(tasks))
    # a pool of this call's own, shut down after it: dask's default pools keep their threads, and a process with
    # threads alive cannot fork the workers of a later stage (verify's scenarios in `amb run`, runtime.can_fork).
    # The threaded scheduler's function itself, not its name: the name makes dask import dask.distributed to look
    # for a client (0.2-0.5 CPU-s once per process), which a local scheduler does not use (issue 19)
    with ThreadPoolExecutor(n) as pool:
        return list(dask.compute(*[dask.delayed(t, pure=False)(dask_key_name=k) for k, t in zip(keys, tasks)],
                                 scheduler=dask.threaded.get, pool=pool))


def _dispatch_keys(n: int) -> list[str]:
    """``n`` task keys in the order Dask's local scheduler dispatches independent tasks
    (:func:`dask.order.order` breaks ties between equal tasks by the key's name; with the random
    names of ``pure=False`` the dispatch order was arbitrary, so "the longest first" did not hold:
    measured, 12 tasks went 6, 5, 1, 2, 11, ...)."""
    import dask
    from dask.order import order

    names = [f"afc-task-{j:04d}" for j in range(n)]
    graph = {}
    for k in names:
        graph.update(dict(dask.delayed(threads, pure=False)(dask_key_name=k).dask))
    o = order(graph)
    return sorted(names, key=o.__getitem__)


class _GridRows:
    """The rows of a gain search (issue 19): at each grid gain, the loop's eigenvalues at each speed
    (LAPACK without vectors) and whether the row is stable, decided as :func:`afc_pole_reaches` decides
    it (every pole inside :data:`FAST_STABLE_RADIUS`: stable without the participation factors; else
    the dominant pole :func:`_dominant_of` against 1); then, once the caller knows which rows are
    admissible, the one that minimises the worst dominant pole, its poles computed lazily
    (:meth:`complete`).  ``loop_at(mu, i)`` is the loop matrix at gain mu and speed i, the same matrix
    the dominant-pole function of the search builds, so every pole computed here has its bits.

    Parameters
    ----------
    loop_at : callable
        (mu, i) -> the :func:`loop_matrix` at gain mu and speed index i.
    ng : int
        The plant's state count (the AFC states follow).
    n_speeds : int
    """

    def __init__(self, loop_at, ng: int, n_speeds: int):
        self.loop_at, self.ng, self.S = loop_at, ng, n_speeds
        self.rows = []  # (mu, eigenvalues by speed, dominant poles (NaN: not yet), largest |eigenvalue| by speed, hit)

    def row(self, mu: float, order: np.ndarray) -> tuple[int | None, np.ndarray]:
        """Append the row at gain ``mu``, the speeds in ``order``, stopping at the first whose dominant pole
        reaches the unit circle.  Returns that speed (None: the row is stable) and the order for the next
        row: that speed first, else the speeds by their largest |eigenvalue|, largest first."""
        lams, p, top = [None] * self.S, np.full(self.S, np.nan), np.full(self.S, np.nan)
        hit = None
        for i in order:
            Acl = self.loop_at(mu, i)
            lams[i] = np.linalg.eigvals(Acl)
            top[i] = float(np.max(np.abs(lams[i])))
            if top[i] >= FAST_STABLE_RADIUS:
                p[i] = _dominant_of(Acl, self.ng, lams[i])
                if p[i] >= 1:
                    hit = i
                    break
        self.rows.append((mu, lams, p, top, hit))
        nxt = np.concatenate([[hit], order[order != hit]]) if hit is not None else np.argsort(-top, kind="stable")
        return hit, nxt

    def complete(self, admissible) -> list:
        """(mu, worst pole, poles by speed) of the admissible rows (indices into the rows) that can be
        the minimum of the worst pole, in the grid's order: the rows by their largest |eigenvalue| over
        the speeds (an upper bound of their worst dominant pole), each row's speeds by their largest
        |eigenvalue|, and a row dropped as soon as one of its poles exceeds a completed row's worst
        (strictly: a row that ties is completed, so ``min`` in the grid's order picks the row it picked
        from every row)."""
        best, done = np.inf, {}
        for j in sorted(admissible, key=lambda j: (float(np.max(self.rows[j][3])), j)):
            mu, lams, p, top, _ = self.rows[j]
            for i in np.argsort(-top, kind="stable"):
                if np.isnan(p[i]):
                    p[i] = _dominant_of(self.loop_at(mu, i), self.ng, lams[i])
                if p[i] > best:
                    break
            else:
                done[j] = (mu, float(np.max(p)), p)
                best = min(best, done[j][1])
        return [done[j] for j in sorted(done)]

    def choose(self, unstable_rows: list, gain_margin: float, reaches, poles_at, bad=None) -> tuple:
        """The end of both pruned searches (the references' steps, in their order): mu_bar the first
        unstable row's gain (``unstable_rows``, one bool per row; none: the last row's), refined by
        bisection to 0.2 % between the last two rows on ``reaches`` (mu -> bool); the admissible rows
        (mu <= mu_bar / gain_margin, stable) completed (:meth:`complete`); and, where a row was unstable,
        the margin's gain itself a candidate when its poles (``poles_at``: mu -> poles by speed) are
        inside the circle and ``bad`` (mu -> bool, optional) does not refuse it.  Returns (mu_bar,
        bracketed, the candidates (mu, worst pole, poles by speed) in the grid's order, the margin's last)."""
        mus = [x[0] for x in self.rows]
        unstable = [m for m, u in zip(mus, unstable_rows) if u]
        mu_bar = unstable[0] if unstable else mus[-1]
        if unstable and len(mus) > 1:
            mu_bar = bisect_limit(reaches, mus[-2], mus[-1], 2e-3)
        ok = self.complete([j for j, m in enumerate(mus) if m <= mu_bar / gain_margin and not unstable_rows[j]])
        if unstable:  # the margin itself is a candidate: the grid need not land on it
            pm = poles_at(mu_bar / gain_margin)
            if pm.max() < 1 and not (bad is not None and bad(mu_bar / gain_margin)):
                ok.append((mu_bar / gain_margin, float(pm.max()), pm))
        return mu_bar, bool(unstable), ok


#: False: :func:`choose_delay_and_gain` searches each delay by :func:`_search_delay_reference` (the code
#: before the rows kept their eigenvalues; the benchmark's "old").
SEARCH_PRUNED = True


def _search_delay(GF: ct.StateSpace, d: int, speeds: np.ndarray, harmonics, dt: float, gain_margin: float,
                  rel: np.ndarray, guard=None) -> tuple:
    """One delay of :func:`choose_delay_and_gain`: (mu_bar, bracketed (bool), the chosen (mu, worst pole,
    poles by speed) or None, mu_o of the theory).  ``guard(mu)``: True where a further loop (the
    model identified at speed, :func:`loop_unstable_at_speed`) is unstable; such a gain counts as
    unstable too.

    The same result as :func:`_search_delay_reference`, bit for bit, with fewer participation solves
    (issue 19).  A grid row needs the dominant pole p(mu, speed) at every speed only where the row can
    be the choice; elsewhere it needs only whether some speed's pole reaches the unit circle.  So each
    row keeps the loop's eigenvalues at each speed (LAPACK without vectors) and decides stability as
    :func:`afc_pole_reaches` does (every pole inside :data:`FAST_STABLE_RADIUS`: stable without the
    participation factors).  Once mu_bar is known, the admissible rows (mu <= mu_bar / gain_margin,
    stable) are completed lazily: rows by their largest |eigenvalue| over the speeds (an upper bound
    of their worst dominant pole), speeds by their largest |eigenvalue|, and a row is dropped as soon
    as one of its dominant poles exceeds the worst pole of a completed row (it cannot be the minimum).
    Every dominant pole computed is :func:`_dominant_of` on the same matrix and eigenvalues as
    :func:`dominant_poles_by_speed` computes it, and the minimum is taken in the grid's order with the
    margin's candidate last, as before (a tie goes to the same row)."""
    from .theory import mu_opt_closed

    if not SEARCH_PRUNED:
        return _search_delay_reference(GF, d, speeds, harmonics, dt, gain_margin, rel, guard)
    mu0 = mu_opt_closed(d, len(harmonics))
    bad = (lambda mu: False) if guard is None else guard  # noqa: E731
    P = _abcd(GF)
    n, ng = P[2].shape[0], P[0].shape[0]

    def loop_at(mu, i):  # the loop matrix of dominant_poles_by_speed(GF, mu, [speeds[i]], d, dt, harmonics)
        return loop_matrix(P, iafc_matrices(mu, [2 * np.pi * h * speeds[i] * dt for h in harmonics], d, n))

    grid, order, unstable_rows = _GridRows(loop_at, ng, len(speeds)), np.arange(len(speeds)), []
    for r in rel:
        mu = r * mu0
        hit, order = grid.row(mu, order)
        unstable_rows.append(bool(hit is not None or bad(mu)))
        if unstable_rows[-1]:
            break
    mu_bar, bracketed, ok = grid.choose(
        unstable_rows, gain_margin,
        lambda mu: bad(mu) or any(dominant_pole_reaches(GF, mu, speeds[i], d, dt, harmonics) for i in order),
        lambda mu: dominant_poles_by_speed(GF, mu, speeds, d, dt, harmonics), bad)
    return mu_bar, bracketed, (min(ok, key=lambda x: x[1]) if ok else None), mu0


def _search_delay_reference(GF: ct.StateSpace, d: int, speeds: np.ndarray, harmonics, dt: float, gain_margin: float,
                  rel: np.ndarray, guard=None) -> tuple:
    """:func:`_search_delay` as written before its rows kept their eigenvalues (every row's dominant pole at
    every speed it reached): kept as the reference of the tests (tests/test_afc_search_pruned.py) and of
    benchmarks/bench_afc_schedule.py's before/after.  One delay of :func:`choose_delay_and_gain`:
    (mu_bar, bracketed (bool), the chosen (mu, worst pole,
    poles by speed) or None, mu_o of the theory).  ``guard(mu)``: True where a further loop (the
    model identified at speed, :func:`loop_unstable_at_speed`) is unstable; such a gain counts as
    unstable too."""
    from .theory import mu_opt_closed

    mu0 = mu_opt_closed(d, len(harmonics))
    bad = (lambda mu: False) if guard is None else guard  # noqa: E731
    rows, order = [], np.arange(len(speeds))
    for r in rel:
        mu = r * mu0
        p, order = _row_until_unstable(lambda i, mu=mu: dominant_poles_by_speed(GF, mu, [speeds[i]], d, dt, harmonics)[0],
                                       order)
        rows.append((mu, float(np.nanmax(p)), p, bool(np.nanmax(p) >= 1 or bad(mu))))
        if rows[-1][3]:
            break
    unstable = [x[0] for x in rows if x[3]]
    mu_bar = unstable[0] if unstable else rows[-1][0]
    if unstable and len(rows) > 1:  # refine the grid's bracket by bisection (to 0.2 %)
        # the speed that went unstable first is tried first, then the others by their pole one grid point lower
        # (dominant_pole_reaches: the answer of dominant_poles_by_speed(...)[0] >= 1, without eigenvectors where it can)
        mu_bar = bisect_limit(lambda mu: bad(mu) or any(dominant_pole_reaches(GF, mu, speeds[i], d, dt, harmonics)
                                                        for i in order), rows[-2][0], rows[-1][0], 2e-3)
    ok = [x[:3] for x in rows if x[0] <= mu_bar / gain_margin and not x[3]]
    if unstable:  # the margin itself is a candidate: the grid need not land on it
        pm = dominant_poles_by_speed(GF, mu_bar / gain_margin, speeds, d, dt, harmonics)
        if pm.max() < 1 and not bad(mu_bar / gain_margin):
            ok.append((mu_bar / gain_margin, float(pm.max()), pm))
    return mu_bar, bool(unstable), (min(ok, key=lambda x: x[1]) if ok else None), mu0


def _row_until_unstable(pole, order: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One grid row of a gain search: ``pole(i)`` (the dominant pole at speed i) for the speeds in
    ``order``, stopping at the first at or outside the unit circle (issue 19: the rest of an unstable
    row decided nothing; the row's values mattered only while it is stable).

    Returns
    -------
    p : (S,) array
        The poles, NaN where not evaluated (only in an unstable row).
    order : (S,) int array
        The order for the next row or the bisection: the unstable speed first, else the speeds by
        their pole, largest first (the speed nearest the limit is tried first).
    """
    p = np.full(len(order), np.nan)
    for i in order:
        p[i] = pole(i)
        if p[i] >= 1:
            return p, np.concatenate([[i], order[order != i]])
    return p, np.argsort(-p, kind="stable")


def loop_radius_at_speed(GF, mu: float, d: float, speed_hz: float, dt: float, harmonics=(1,)) -> float:
    """Spectral radius of the whole loop e = G F_R r + e_d, r = K_IAFC e at one speed: every closed-loop
    pole, not only those in the AFC states (:func:`dominant_afc_pole`).  Theorem 3's proof has two
    groups of poles, those from K's poles on the unit circle and those from G's; a gain may leave
    the first inside while it drives a lightly damped mode of the second out (the bench variant's
    model identified at 500 Hz: a pair at 992 Hz, 3 % AFC participation, |p| = 1.0010 at mu = 0.093)."""
    Ag, Bg, Cg, Dg = _abcd(GF)
    K = iafc_matrices(mu, [2 * np.pi * h * speed_hz * dt for h in harmonics], d, Cg.shape[0])
    return float(np.max(np.abs(np.linalg.eigvals(loop_matrix((Ag, Bg, Cg, Dg), K)))))


def loop_unstable_at_speed(GF_by_d: dict, speed_hz: float, dt: float, harmonics=(1,)) -> dict:
    """Per delay d, the guard of :func:`choose_delay_and_gain`: mu -> True when the whole loop with
    ``GF_by_d[d]`` (e.g. the model identified at ``speed_hz`` times F_R) is unstable there
    (:func:`loop_radius_at_speed` >= 1)."""
    return {d: (lambda mu, GF=GF, d=d: loop_radius_at_speed(GF, mu, d, speed_hz, dt, harmonics) >= 1.0)
            for d, GF in GF_by_d.items()}


def choose_delay_and_gain(GF_by_d: dict[int, ct.StateSpace], speeds_hz, harmonics, dt: float, *, gain_margin: float,
                          mu_grid_rel=None, log=None, guard: dict | None = None) -> AFCChoice:
    """For each delay d: mu_bar(d), the smallest gain at which a dominant AFC pole reaches the unit
    circle somewhere on the speed range (tones = harmonics x speed, real sines, the actual
    G F_R; bracketed on the grid, then bisected to 0.2 %); then the gain mu <= mu_bar / gain_margin
    (grid points and the margin itself) that minimises the worst dominant pole over the range.
    The delay with the smallest worst pole wins.  Gains are searched on a grid scaled by mu_o of
    (5.59) for m tones: a real sine with gain mu is two complex tones +-w with mu / 2 each, which
    at low frequency is one complex tone with mu (Remark 8).  The delays are independent: they
    are searched in parallel (:func:`run_parallel`), the largest first.  ``guard`` (d -> mu -> bool,
    :func:`loop_unstable_at_speed`) marks further gains unstable: mu_bar is the smallest gain
    unstable on the range or by the guard."""
    speeds = np.asarray(speeds_hz, float)
    rel = np.geomspace(0.1, 12.0, 24) if mu_grid_rel is None else np.asarray(mu_grid_rel)
    delays = sorted(GF_by_d)
    work = sorted(delays, key=lambda d: -GF_by_d[d].nstates)  # the longest tasks first
    found = dict(zip(work, run_parallel([
        (lambda d=d: _search_delay(GF_by_d[d], d, speeds, harmonics, dt, gain_margin, rel,
                                   None if guard is None else guard.get(d))) for d in work])))
    best, table, by_delay = None, [], {}
    for d in delays:
        mu_bar, bracketed, choice, mu0 = found[d]
        if choice is None:
            table.append((d, np.nan, np.inf, mu_bar))
            continue
        mu, pw, p = choice
        table.append((d, mu, pw, mu_bar))
        by_delay[d] = p
        if log:
            log(f"afc: d = {d:2d}: mu_bar {mu_bar:.4g}{'' if bracketed else ' (grid end, lower bound)'}, chosen mu {mu:.4g} "
                f"(mu_o theory {mu0:.4g}), worst dominant pole {pw:.5f} over {speeds.min():g}-{speeds.max():g} Hz")
        if best is None or pw < best.p_worst:
            best = AFCChoice(d, mu, pw, speeds, p, table)
    if best is None:
        raise ValueError("no delay admits a stable AFC gain with the required gain margin: "
                         + ", ".join(f"d={d}: mu_bar {mb:.3g}" for d, _, _, mb in table))
    best.table, best.p_by_delay = table, by_delay
    return best


def corollary4_margin(G: ct.StateSpace, F_R: ct.StateSpace, d: int, freqs_hz, dt: float) -> np.ndarray:
    """Corollary 4 (5.40): the MIMO IAFC is stable for a small enough mu iff
    |lambda_l| cos(w d + angle lambda_l) < 1 for every eigenvalue lambda_l of E(e^{jw}),
    E = z^-d I - G F_R (5.38).  Returns 1 - max_l |lambda_l| cos(w d + angle lambda_l) per frequency
    (positive: the condition holds); a real sine needs it at +-w, which are conjugate."""
    from ..lti import freqresp

    f = np.asarray(freqs_hz, float)
    H = freqresp(G * F_R, f, dt)
    z = np.exp(2j * np.pi * f * dt)
    out = []
    for k in range(len(f)):
        E = z[k] ** (-d) * np.eye(H.shape[1]) - H[k]
        lam = np.linalg.eigvals(E)
        w = 2 * np.pi * f[k] * dt
        out.append(1.0 - float(np.max(np.abs(lam) * np.cos(w * d + np.angle(lam)))))
    return np.array(out)


def corollary5_phase_deg(G: ct.StateSpace, F_R: ct.StateSpace, d: int, freqs_hz, dt: float) -> np.ndarray:
    """Corollary 5 (5.60), channel by channel (the SISO reading of Figs. 6.13/6.14): the phase of
    the diagonal of G F_R(e^{jw}) e^{jwd}, degrees (frequencies x channels); stability needs it
    inside (-90, 90)."""
    from ..lti import freqresp

    f = np.asarray(freqs_hz, float)
    H = freqresp(G * F_R, f, dt) * np.exp(2j * np.pi * f * d * dt)[:, None, None]
    return np.rad2deg(np.angle(np.einsum("fii->fi", H)))


def law_loop_radius(G: ct.StateSpace, law: str, mu: float, speed_hz: float, dt: float, *,
                    G_hat: ct.StateSpace | None = None, F_L: ct.StateSpace | None = None, d: float = 0.0) -> float:
    """Spectral radius of the whole loop of a real-sine law at one speed (single tone): every pole of
    det(I - F_L G K) = 0, K of (6.9) with the law's Gamma Phi (:func:`law_product`), not only those
    in the AFC states (:func:`law_poles_by_speed`).  Theorem 3's proof has two groups of poles, those
    from K's poles on the unit circle and those of the loop F_L G; a gain may leave the first inside
    while it drives a mode of the second out: zoo-s0-000 at 755 Hz, the GAFC at the normalised gain
    mu / sigma_max(G_k)^2 with the model identified at 755 Hz, a loop pole at 53 Hz with |p| = 1.0037
    while every AFC pole is inside (0.9924).  Arguments as :func:`law_poles_by_speed`."""
    G_hat = G if G_hat is None else G_hat
    loop = G if F_L is None else F_L * G
    P = _abcd(loop)
    n = P[2].shape[0]
    w = 2 * np.pi * speed_hz * dt
    Gh = freqresp(G_hat, [speed_hz], dt)[0] if law == "gafc" else None
    FL = freqresp(F_L, [speed_hz], dt)[0] if F_L is not None else None
    K = afc_matrices(mu, [w], [law_product(law, Gh, w, d, FL, n)])
    return float(np.max(np.abs(np.linalg.eigvals(loop_matrix(P, K)))))


def normalised_mu(G: ct.StateSpace, mu: float, speed_hz: float, F_L: ct.StateSpace | None = None) -> float:
    """The normalised-gradient gain of a comparison law at one speed, mu / sigma_max(F_L G_k)^2
    (thesis eq. 6.13 with Gamma = G_k^H normalised so that the AFC modes' rates match the IAFC's
    mu; G_k the model's response at the tone).

    Parameters
    ----------
    G : control.StateSpace
        The model (discrete, 4 x 4).
    mu : float
        The IAFC's gain.
    speed_hz : float
        The tone (Hz).
    F_L : control.StateSpace, optional
        Remark 4's output weighting, applied before the norm.

    Returns
    -------
    float
    """
    Gk = freqresp(G if F_L is None else F_L * G, [speed_hz], G.dt)[0]
    return mu / float(np.linalg.svd(Gk, compute_uv=False)[0] ** 2)


def law_gain_limit(loops: list, law: str, mu_ref: float, speed_hz: float, dt: float, *,
                   G_hat: ct.StateSpace | None = None, F_L: ct.StateSpace | None = None,
                   rtol: float = 2e-3) -> float:
    """mu_bar of a real-sine law at one speed: the smallest gain at which the whole loop
    (:func:`law_loop_radius`) with any of ``loops`` (e.g. the standstill model and the model
    identified at that speed) reaches the unit circle; bracketed on the geometric grid
    mu_ref x [0.05 .. 20] and bisected to ``rtol``; inf where the grid finds no limit.  ``G_hat``:
    the model in the law's Gamma Phi (default: each loop itself)."""
    def fails(mu):
        return any(law_loop_radius(L, law, mu, speed_hz, dt, G_hat=G_hat, F_L=F_L) >= 1.0 for L in loops)

    grid = mu_ref * np.geomspace(0.05, 20.0, 28)
    prev = 0.0
    for mu in grid:
        if fails(mu):
            return bisect_limit(fails, prev, mu, rtol)
        prev = mu
    return np.inf


#: The models identified from the spinning record that the at-speed convergence prediction may use
#: (identify.h5's systems), in the order that breaks a tie: the reduced model at speed first.
AT_SPEED_MODELS = ("model_at_speed", "arx_realisation_at_speed")


def at_speed_loop_model(errors: dict) -> tuple[str, str]:
    """Which model identified at speed the convergence prediction there uses: the one closest to the
    spinning record's own estimate near the spin speed (``errors``: name -> median relative error,
    identify.h5's ``speed_record_error_{name}``, :mod:`ambdesign.identify.speed`), the reduced model at
    speed on a tie or without the check (an identify.h5 written before it).

    Why not always the reduced model.  Its order was chosen at standstill, and at speed it may cut
    the gyroscopic mode next to the tone that the AFC's modes couple with: zoo-s0-000 at 755 Hz,
    relative error 0.53 for the 18-state model at speed, 0.055 for the 84-state ARX realisation (the
    record's own scatter 0.05); the IAFC decay run measured 0.96806 per sample, the two loops predict
    0.97218 and 0.96819.

    Returns
    -------
    (name, rule) : the model's name in :data:`AT_SPEED_MODELS` and the rule that chose it
    ("closest_to_speed_record" or "no_speed_record_check").
    """
    known = {k: float(errors[k]) for k in AT_SPEED_MODELS if k in errors and np.isfinite(errors[k])}
    if not known:
        return AT_SPEED_MODELS[0], "no_speed_record_check"
    return min(known, key=lambda k: (known[k], AT_SPEED_MODELS.index(k))), "closest_to_speed_record"
