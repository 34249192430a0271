"""IAFC on a linear chirp (thesis ch. 5.7: eqs. 5.61-5.79, Definition 3, Theorem 5).

The disturbance is D e^{j eta t^2} (eq. 5.62's phase: instantaneous frequency
w(t) = eta (2t + 1) rad/sample), the loop is the ideal inversion G F_R = z^-d (E = 0, as Theorem 5
assumes), e(t) = D e^{j eta t^2} + r(t - d), and the law as printed is

    q(t+1) = q(t) - mu e^{-j eta t (t - d)} e(t)          (5.61)
    r(t)   = q(t) e^{j eta t^2}                           (5.62)

so e -> r is the LPTV map (5.67) with kernel h(t, s) = -mu e^{j eta (t^2 - s^2 + s d)}, t > s,
periodic with T = pi / eta (d even) when T is an integer.

What is here, each checked in ``tests/test_afc_chirp.py`` against an independent computation:

- ``theorem5_filter``: the poles and residues of (5.65), and ``hs_optimal_impulse``: the
  Hilbert-Schmidt-optimal LTI approximation (5.64) computed directly from Definition 3, i.e. the
  kernel averaged along its diagonals over one period.  For even d and T they agree when the comb
  holds all T poles e^{j 2 eta l}, l = -T/2 + 1 .. T/2; the symmetric sum l = -L .. L printed in
  (5.65) cannot (it counts the pole at z = -1 twice or not at all, an error of mu / T).
- ``theorem5_loop_poles``: the closed-loop poles the LTI approximation predicts, roots of
  1 - z^-d K(z) = 0; with the full comb K(z) = -mu sigma e^{j eta d^2/4} z^{d/2} / (z^T - sigma),
  sigma = (-1)^T, this is z^{T + d/2} - sigma z^{d/2} + mu sigma e^{j eta d^2/4} = 0, whose roots
  satisfy |z|^T in [1 - mu, 1 + mu]: a convergence (or growth) of at most mu per period T.
- ``floquet_rate``: the exact LPTV answer, the monodromy matrix of the homogeneous loop
  q(t+1) = q(t) - mu e^{-j eta d (t - d)} q(t - d) over its period.  Measured
  (``benchmarks/chirp_theorem5.py``): exactly 1 for fast chirps (T <= 2e4 samples), rising to the
  quasi-static average of the frozen pole (1.00245 at d = 10, mu = 0.0426) for slow ones; over a
  full wrap of the chirp the printed law never converges.
- ``frozen_pole``: the quasi-static answer, Theorem 4's polynomial with the local phase error of the
  printed regressor: z^{d+1} - z^d + mu e^{j theta} = 0, theta(t) = -eta d (t - d) ~ -w(t) d / 2.
  The regressor of (5.61) leads the phase by eta t d = w d / 2, half of the delay z^-d's lag.
- ``simulate`` and ``homogeneous_rate``: the adaptive law itself, as printed or with the exact
  delayed phase e^{-j eta (t - d)^2} (what :mod:`ambdesign.afc.sim` does with the encoder angle,
  whose demodulated loop is Theorem 4's LTI one at every speed).
"""

from __future__ import annotations

import numpy as np


def period(eta: float, d: int) -> int:
    """T = pi / eta for even d, 2 pi / eta for odd d (proof of Theorem 5 (a)); eta must make it an
    integer."""
    T = np.pi / eta * (1 if d % 2 == 0 else 2)
    n = int(round(T))
    if n < 2 or abs(T - n) > 1e-6 * T:
        raise ValueError(f"eta = {eta!r} gives a period of {T!r} samples; Theorem 5 needs pi / eta to be an integer")
    return n


def eta_for_period(T: int) -> float:
    return float(np.pi / T)


def kernel(mu: float, d: int, eta: float, t, s):
    """h(t, s) of the LPTV map e -> r (5.67): -mu e^{j eta (t^2 - s^2 + s d)} for t > s."""
    t, s = np.asarray(t, float), np.asarray(s, float)
    return np.where(t > s, -mu * np.exp(1j * eta * (t ** 2 - s ** 2 + s * d)), 0.0)


def hs_optimal_impulse(mu: float, d: int, eta: float, n_lags: int) -> np.ndarray:
    """Impulse response h_LTI(tau), tau = 1 .. n_lags, of the LTI operator nearest to the LPTV one
    in the Hilbert-Schmidt norm of Definition 3 (5.63, 5.64): the period average of the kernel
    along each diagonal, h_LTI(tau) = (1/T) sum_{s=0}^{T-1} h(s + tau, s).  Independent of (5.65)."""
    T = period(eta, d)
    s = np.arange(T, dtype=float)
    tau = np.arange(1, n_lags + 1, dtype=float)
    return np.array([np.mean(kernel(mu, d, eta, s + k, s)) for k in tau])  # brute force, from (5.67)


def theorem5_filter(mu: float, d: int, eta: float, L: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Poles and residues of (5.65): K(z) = -(mu eta / pi) e^{j eta (d/2)^2} sum_l e^{j eta l (d+2)} / (z - e^{j 2 eta l}).

    ``L`` an integer: l = -L .. L, as printed.  ``L`` None: the full comb l = -T/2 + 1 .. T/2 of
    the T distinct poles, the exact minimiser of (5.64) for even d and T."""
    if d % 2:
        raise ValueError("(5.79) and hence (5.65) hold for even d only")
    T = period(eta, d)
    ls = np.arange(-T // 2 + 1, T // 2 + 1) if L is None else np.arange(-L, L + 1)
    poles = np.exp(2j * eta * ls)
    res = -(mu * eta / np.pi) * np.exp(1j * eta * (d / 2) ** 2) * np.exp(1j * eta * ls * (d + 2))
    return poles, res


def filter_impulse(poles: np.ndarray, res: np.ndarray, n_lags: int) -> np.ndarray:
    """h(tau) = sum_l res_l p_l^(tau - 1), tau = 1 .. n_lags (inverse z-transform of sum res / (z - p))."""
    tau = np.arange(n_lags)
    return (res[None, :] * poles[None, :] ** tau[:, None]).sum(axis=1)


def theorem5_loop_poles(mu: float, d: int, eta: float, L: int | None = None) -> np.ndarray:
    """Closed-loop poles predicted by the LTI approximation in e = D + z^-d K(z) e: the eigenvalues
    of the loop of the diagonal realisation x_l(t+1) = p_l x_l(t) + e(t), r = sum_l res_l x_l with
    a d-sample delay line (the roots of 1 - z^-d K(z) = 0, computed without the ill-conditioned
    polynomial).  With the full comb (L None) they are the roots of
    z^{T + d/2} - sigma z^{d/2} + mu sigma e^{j eta d^2 / 4} (sigma = (-1)^T), see the tests."""
    poles, res = theorem5_filter(mu, d, eta, L)
    m = poles.size
    n = m + d
    A = np.zeros((n, n), complex)
    A[:m, :m] = np.diag(poles)
    # delay line w_1(t) = r(t-1) .. w_d(t) = r(t-d); w_1(t+1) = r(t) = res . x(t); e(t) = w_d(t)
    A[m, :m] = res
    A[m + 1:, m:n - 1] = np.eye(d - 1)
    A[:m, n - 1] = 1.0
    return np.linalg.eigvals(A)


def theorem5_rate_bounds(mu: float, eta: float, d: int) -> tuple[float, float]:
    """Per-sample bounds on the LTI approximation's closed-loop pole magnitudes with the full comb,
    for T >> d: |z|^T = |sigma - mu sigma e^{j eta d^2/4} z^{-d/2}|, so |z| lies between
    (1 - mu)^(1/T) and (1 + mu)^(1/T) to first order in 1/T."""
    T = np.pi / eta * (1 if d % 2 == 0 else 2)  # no integer period needed for the bound
    return float((1 - mu) ** (1 / T)), float((1 + mu) ** (1 / T))


def floquet_rate(mu: float, d: int, eta: float) -> float:
    """Exact per-sample convergence of the printed LPTV loop: rho(Phi)^(1/P), Phi the monodromy of
    q(t+1) = q(t) - mu e^{-j eta d (t - d)} q(t - d) over its period P (T = pi / eta, doubled for
    odd d; the coefficient itself repeats after 2 pi / (eta d))."""
    P = period(eta, d)
    n = d + 1
    Phi = np.eye(n, dtype=complex)
    A = np.zeros((n, n), complex)
    A[0, 0] = 1.0
    A[1:, :-1] = np.eye(d)
    log_scale = 0.0  # the product is renormalised as it goes: over long periods it under/overflows
    for t in range(P):
        A[0, d] = -mu * np.exp(-1j * eta * d * (t - d))
        Phi = A @ Phi
        if t % 32 == 31:
            s = np.linalg.norm(Phi)
            Phi /= s
            log_scale += np.log(s)
    return float(np.exp((log_scale + np.log(np.max(np.abs(np.linalg.eigvals(Phi))))) / P))


def printed_phase_error(omega, d: int):
    """theta = -w d / 2 (rad): the printed regressor's local phase error at instantaneous frequency w."""
    return -np.asarray(omega, float) * d / 2.0


def frozen_pole(mu: float, d: int, theta: float = 0.0) -> float:
    """Largest root magnitude of z^{d+1} - z^d + mu e^{j theta} = 0 (Theorem 4's (5.50) with a
    phase error theta; theta = 0 is the exact-phase IAFC)."""
    c = np.zeros(d + 2, complex)
    c[0], c[1], c[-1] = 1.0, -1.0, mu * np.exp(1j * theta)
    return float(np.max(np.abs(np.roots(c))))


def frozen_poles(mu: float, d: int, thetas) -> np.ndarray:
    """:func:`frozen_pole` at each phase error of ``thetas``, bit for bit: the same companion matrix
    as ``numpy.roots`` builds for each polynomial, their eigenvalues in one stacked
    ``numpy.linalg.eigvals`` call (LAPACK zgeev on each matrix, as ``roots`` calls it; issue 19: the
    chirp analysis solved 2001 polynomials one call each)."""
    th = np.atleast_1d(np.asarray(thetas, float))
    c = np.zeros((th.size, d + 2), complex)
    c[:, 0], c[:, 1], c[:, -1] = 1.0, -1.0, mu * np.exp(1j * th)
    A = np.zeros((th.size, d + 1, d + 1), complex)
    A[:, np.arange(1, d + 1), np.arange(d)] = 1.0  # numpy.roots: diag(ones(N - 2), -1), first row -p[1:] / p[0]
    A[:, 0, :] = -c[:, 1:] / c[:, :1]
    return np.max(np.abs(np.linalg.eigvals(A)), axis=1)


def frozen_speed_limit(mu: float, d: int, dt: float, f_max: float) -> float:
    """Highest frequency (Hz, up to ``f_max``) below which the printed chirp law is locally stable
    (frozen_pole(theta(w)) < 1, Theorem 4's (5.50) with the printed law's phase error); ``f_max`` if it
    is stable over the whole range.  The 2001 poles by :func:`frozen_poles` (one stacked solve; the
    same bits as :func:`frozen_pole` one by one, :func:`frozen_speed_limit_reference`)."""
    f = np.linspace(0.0, f_max, 2001)
    p = frozen_poles(mu, d, printed_phase_error(2 * np.pi * f * dt, d))
    bad = np.nonzero(p >= 1.0)[0]
    return float(f_max if bad.size == 0 else f[max(bad[0] - 1, 0)])


def frozen_speed_limit_reference(mu: float, d: int, dt: float, f_max: float) -> float:
    """:func:`frozen_speed_limit` with one :func:`frozen_pole` call per frequency, as before issue 19
    (the tests' reference)."""
    f = np.linspace(0.0, f_max, 2001)
    p = np.array([frozen_pole(mu, d, th) for th in printed_phase_error(2 * np.pi * f * dt, d)])
    bad = np.nonzero(p >= 1.0)[0]
    return float(f_max if bad.size == 0 else f[max(bad[0] - 1, 0)])


def regressor_phase(eta: float, t, d: int, law: str):
    t = np.asarray(t, float)
    if law == "printed":
        return eta * t * (t - d)  # (5.61)
    if law == "exact":
        return eta * (t - d) ** 2  # the phase of the disturbance d samples back
    raise ValueError(f"law must be 'printed' or 'exact', not {law!r}")


def simulate(mu: float, d: int, eta: float, n: int, amplitude: complex = 1.0, law: str = "printed",
             t0: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The adaptive law itself (5.61, 5.62) in the loop e(t) = D e^{j eta t^2} + r(t - d), from
    t = t0 with q = 0; returns (e, q) over n samples.  Hand-written loop: a scalar recursion."""
    t = t0 + np.arange(n)
    rot = np.exp(1j * eta * t.astype(float) ** 2)  # e^{j eta t^2}: the disturbance's phase and (5.62)'s
    dist = amplitude * rot
    demod = np.exp(-1j * regressor_phase(eta, t, d, law))
    q = np.zeros(n + 1, complex)
    r = np.zeros(n, complex)
    e = np.zeros(n, complex)
    for k in range(n):
        r[k] = q[k] * rot[k]
        e[k] = dist[k] + (r[k - d] if k >= d else 0.0)
        q[k + 1] = q[k] - mu * demod[k] * e[k]
    return e, q[:-1]


def homogeneous_rate(mu: float, d: int, eta: float, t0: int, window: int, law: str = "printed") -> float:
    """Measured per-sample convergence of the loop's free response from time t0: the disturbance-free
    recursion started from q(t0) = 1, fitted over the second half of ``window`` samples (by
    linearity the difference of two runs of :func:`simulate` obeys the same recursion)."""
    q = np.zeros(window + d + 1, complex)
    q[d] = 1.0
    t = t0 + np.arange(window)
    # e(t) = r(t - d) = q(t - d) e^{j eta (t-d)^2}; demodulated by the regressor: the coefficient of
    # q(t - d) in q(t+1) - q(t) is -mu e^{j (eta (t-d)^2 - phase(t))}
    coef = np.exp(1j * (eta * (t - d).astype(float) ** 2 - regressor_phase(eta, t, d, law)))
    for k in range(window):
        q[k + d + 1] = q[k + d] - mu * coef[k] * q[k]
    a = np.abs(q[d + window // 2:])
    slope = np.polyfit(np.arange(a.size), np.log(np.maximum(a, 1e-300)), 1)[0]
    return float(np.exp(slope))


def chirp_residual(mu: float, d: int, eta: float) -> float:
    """Steady residual |e| / |disturbance| of the single-tone complex IAFC on a linear chirp,
    omega(t) = omega_0 + eta t (rad/sample; eta, the frequency step per sample, in rad/sample^2: twice this module's eta), with G F_R = z^-d (E = 0).

    With the adaptation regressor taken from the stored phase history, e^{-j phi(t-d)} (as
    :mod:`ambdesign.afc.sim` does from the encoder angle), the demodulated error
    eps = e^{-j phi(t-d)} e obeys the LTI loop eps = S D, S(z) = (z - 1) z^d / (z^{d+1} - z^d + mu):
    the characteristic polynomial of Theorem 4 (5.50), at any speed profile.  The demodulated
    disturbance D = A e^{j(phi(t) - phi(t-d))} rotates at eta d per sample on a linear chirp, so
    the residual is |S(e^{j eta d})|; at constant speed S(1) = 0.  (Theorem 5's regressors
    e^{-j eta t (t-d)} approximate that phase and make the loop periodically time-varying, hence
    its LTI approximation (5.65); with the exact phase none is needed.)"""
    z = np.exp(1j * eta * d)
    return float(abs((z - 1) * z ** d / (z ** (d + 1) - z ** d + mu)))
