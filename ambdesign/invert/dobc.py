"""Disturbance-observer-based control in the Youla parameterisation (thesis ch. 4.1-4.3).

The LQGi is an observer-based (FOSO) controller; any stable Q added on an observer residual keeps
the nominal loop stable (Fig. 4.2, eq. 4.8).  The disturbance estimate d_hat = Q r enters as
u = u_LQGi - diag(alpha) d_hat (Figs. 4.3/4.4), alpha from the detection logic.  Two estimators:

- ``q0``: the full MIMO Q_0 of eq. 4.9 on the observer residual r_0 = y - C x_hat_0 (E_0: d -> r_0,
  eq. 4.6/4.7, with the LQGi's own observer gain L_0);
- ``bank``: the decoupled filters F_i of eq. 4.13 on the GTDF residuals of ``detect.h5``
  (E_i: d_i -> U_i^T r_i; scalar, since rank H_i = 1 here).

Both by model matching with M = 1 on the generalised plant

    z1 = W (d - F y),   z2 = W_u F y,   y = E d + rho n,

in H-infinity (:func:`hinf_estimator`, SLICOT SB10DD with gamma bisection) or in H2
(:func:`h2_estimator`, two discrete Riccati equations), the "(infinity, 2)" of eqs. 4.9/4.13.
Two weightings (``invert.dobc.weighting``):

- ``tones``: W a sum of resonant peaks at the known disturbance frequencies and W_u a second-order
  high-pass shelf penalising F above f_u (robustness to the bending modes the identified model
  lacks: the 3.5 kHz mode destabilised designs with a first-order W_u);
- ``broadband`` (ch. 4.4.1, disturbances of unknown frequency): the thesis's low-pass m(z) and
  high-pass w(z).  The low-pass m(z) weights the estimation error over the whole disturbance band
  (a Butterworth low-pass, its corner placed so that it droops by at most ``lowpass_droop_db`` at
  the band's upper edge), the high-pass w(z) weights the estimate (a shelf of order
  ``highpass_order`` rising from ``highpass_start_factor`` times the band's upper edge to the
  identified model's first flexible mode, where the model is least trusted and the modes split
  with speed).  The reference model stays M = 1 so that d_hat follows d inside the band without
  the phase lag a low-pass M would add (that lag is an estimation error of the same size);
  the low-pass sits on the error, the high-pass on the estimate, as the tones design has them.
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np
import scipy.linalg as sla
import scipy.signal as ss
import slycot

from ..detect.bank import parallel
from ..detect.estimator import reduce_stable
from ..numerics import gamma_iteration, is_schur, spectral_radius


def weights(tones_hz, peak: float, zeta: float, wu: float, fu_hz: float, ratio: float, dt: float, order: int = 2):
    """The ``tones`` weights of eq. 4.9/4.13: W = sum of resonant peaks of height ``peak`` and
    damping ``zeta`` at ``tones_hz`` (Hz), W_u = wu ((s/w_u + 1) / (s/(ratio^(1/k) w_u) + 1))^k at
    w_u = 2 pi fu_hz (k = ``order``: the high/low gain ratio is ``ratio`` for every order; k = 2
    is the recipe's fixed W_u); both by Tustin at the sample time dt (s)."""
    return resonant_weight(tones_hz, peak, zeta, dt), effort_weight(wu, fu_hz, ratio, dt, order)


def resonant_weight(tones_hz, peak: float, zeta: float, dt: float) -> ct.StateSpace:
    """W of :func:`weights` (eq. 4.9/4.13): the sum of resonant peaks of height ``peak`` and damping
    ``zeta`` at ``tones_hz`` (Hz), by Tustin at dt (s).  It does not depend on W_u, so the weight
    rule builds it once per peak (the python-control transfer-function sum is the slow part)."""
    s = ct.tf("s")
    Wc = sum(peak * 2 * zeta * (2 * np.pi * f) * s / (s ** 2 + 2 * zeta * (2 * np.pi * f) * s + (2 * np.pi * f) ** 2)
             for f in tones_hz)
    return ct.c2d(ct.ss(Wc), dt, "tustin")


def effort_weight(wu: float, fu_hz: float, ratio: float, dt: float, order: int = 2) -> ct.StateSpace:
    """W_u of :func:`weights` (eq. 4.9/4.13): wu ((s/w_u + 1) / (s/(ratio^(1/k) w_u) + 1))^k at
    w_u = 2 pi fu_hz, k = ``order``, by Tustin at dt (s)."""
    s = ct.tf("s")
    r = np.sqrt(ratio) if order == 2 else ratio ** (1.0 / order)  # sqrt: bit for bit the fixed W_u
    return ct.c2d(ct.ss(wu * ((s / (2 * np.pi * fu_hz) + 1) / (s / (2 * np.pi * fu_hz * r) + 1)) ** order), dt, "tustin")


@dataclass(frozen=True)
class BroadbandRule:
    """Corners and orders of the broadband weights m(z), w(z), and where they came from.

    Attributes
    ----------
    lowpass_corner_hz : float
        Corner of the Butterworth low-pass m(z): band_hz[1] / (10^(droop/10) - 1)^(1/(2 n)), so
        that |m| falls by ``droop_db`` at the band's upper edge.
    lowpass_order : int
        Its order n.
    highpass_start_hz, highpass_top_hz : float
        Where the shelf w(z) starts rising (``start_factor`` times band_hz[1]) and where it
        reaches its high level (the model's first flexible mode).
    highpass_order : int
        Order of the shelf; its high/low ratio is (top / start)^order.
    """

    lowpass_corner_hz: float
    lowpass_order: int
    highpass_start_hz: float
    highpass_top_hz: float
    highpass_order: int

    @property
    def highpass_ratio(self) -> float:
        return float((self.highpass_top_hz / self.highpass_start_hz) ** self.highpass_order)


def broadband_rule(band_hz, droop_db: float, lowpass_order: int, start_factor: float, highpass_order: int,
                   first_flexible_hz: float) -> BroadbandRule:
    """The corners of the broadband weights from rig-visible data only: the band the disturbance
    is expected in (``band_hz``, Hz) and the identified model's first flexible mode (Hz).

    Raises
    ------
    RecipeError
        When the shelf would not rise (its start at or above the flexible mode): a user error
        (exit 2) naming the keys to change.
    """
    from ..errors import RecipeError

    hi = float(band_hz[1])
    fc = hi / (10 ** (droop_db / 10) - 1) ** (1 / (2 * lowpass_order))
    start = start_factor * hi
    if start >= first_flexible_hz:
        raise RecipeError(f"invert.dobc: the broadband effort weight would start at {start:g} Hz "
                         f"(highpass_start_factor x band_hz[1]), above the model's first flexible mode "
                         f"{first_flexible_hz:g} Hz: lower invert.dobc.band_hz[1] or highpass_start_factor")
    return BroadbandRule(float(fc), int(lowpass_order), float(start), float(first_flexible_hz), int(highpass_order))


def broadband_weights(rule: BroadbandRule, peak: float, wu: float, dt: float):
    """The ``broadband`` weights (thesis ch. 4.4.1): the low-pass m(z) = peak B_n(s / w_c) (B_n the
    Butterworth polynomial of order n, w_c = 2 pi lowpass_corner_hz) on the estimation error and
    the high-pass shelf w(z) = wu ((s/w_s + 1) / (s/w_t + 1))^k (w_s, w_t the start and top corners,
    k the order) on the estimate; both by Tustin at the sample time dt (s).  Returns (m, w) as
    the (W, W_u) of the generalised plant."""
    b, a = ss.butter(rule.lowpass_order, 2 * np.pi * rule.lowpass_corner_hz, analog=True)
    W = ct.c2d(ct.ss(ct.tf(peak * b, a)), dt, "tustin")
    s = ct.tf("s")
    ws, wt = 2 * np.pi * rule.highpass_start_hz, 2 * np.pi * rule.highpass_top_hz
    Wu = ct.c2d(ct.ss(wu * ((s / ws + 1) / (s / wt + 1)) ** rule.highpass_order), dt, "tustin")
    return W, Wu


@dataclass(frozen=True)
class NoisePath:
    """The measurement noise of the estimator problem entering through the observer, as in the
    thesis's virtual model (eqs. 4.6/4.7): e_0+ = (A - L_0 C) e_0 + B d - L_0 w, r_0 = C e_0 + w,
    with the sensor noise w weighted by rho: the noise input n = w / rho enters E's states through
    ``B`` = -rho L_0 and the residual through ``D`` = rho I.  :func:`matching_plant` takes it in
    place of the scalar rho (white noise of weight rho added on the residual, the form before):
    the residual's noise is then the sensor noise through the residual generator's y-part R_y, small
    wherever the observer tracks the output, as the residual's response to d is (E_0 = R_y P on the
    model); the scalar form weighs a fixed rho against E_0, which on a fast observer (zoo-s0-004:
    sigma_min(E_0) = 0.021 at the tones against rho 0.1) caps |1 - F E_0| near 1 whatever the
    resonant peak (:func:`noise_limit_db`)."""

    B: np.ndarray  # (n_E, p): how n enters E's states
    D: np.ndarray  # (p, p): how n enters the residual
    rho: float

    @classmethod
    def observer(cls, L0, rho: float) -> "NoisePath":
        """Eqs. 4.6/4.7 for the observer gain ``L0`` (n, p) and the noise weight ``rho``."""
        L0 = np.asarray(L0, float)
        return cls(-rho * L0, rho * np.eye(L0.shape[1]), float(rho))


def noise_limit_db(E: ct.StateSpace, rho: float, f_hz, dt: float) -> np.ndarray:
    """(F,) at each frequency of ``f_hz`` (Hz): -20 log10 of rho^2 / (sigma_min(E)^2 + rho^2), the
    residual |1 - g sigma| in E's weakest direction of the pointwise least-squares optimum
    G = E^H (E E^H + rho^2 I)^-1 of ||I - G E||^2 + rho^2 ||G||^2 (d and the residual's white
    noise of weight rho alike, :func:`matching_plant` with a scalar rho; I - G E = rho^2 (E^H E +
    rho^2 I)^-1 there).  A diagnostic, not a bound on the H-infinity design (which trades the two
    terms by its own weights): the reduction (dB) a residual-noise estimator reaches at that
    frequency in its weakest direction when it weighs noise and disturbance alike; sigma_min(E)
    below rho caps it near 0 dB (zoo-s0-004: sigma_min(E_0) 0.021 at 20-80 Hz, rho 0.1: 0.38 dB).
    Not a thesis equation (eq. 4.9 has no noise term; rho is the regularisation SB10DD needs)."""
    from ..lti import freqresp

    smin = np.linalg.svd(freqresp(E, np.atleast_1d(np.asarray(f_hz, float)), dt), compute_uv=False)[:, -1]
    return -20 * np.log10(rho ** 2 / (smin ** 2 + rho ** 2))


def matching_plant(E: ct.StateSpace, W, Wu, rho):
    """The generalised plant of the estimator problem, inputs [d (q), n (p), u = d_hat (q)],
    outputs [z1 = W (d - u) (q), z2 = W_u u (q), y = E d + rho n (p)] (the SISO weights on every
    channel): (A, B, C, D).  ``rho`` a :class:`NoisePath`: y = E d + N n with N sharing E's states
    (eqs. 4.6/4.7: the sensor noise through the observer), the same order.

    One copy of W per channel, driven by d - u: the realisation of order q (n_W + n_Wu) + n_E.
    :func:`matching_plant_copies` (the realisation before issue 14's cost work) drives one copy
    of W by d and another by u; its q n_W extra modes (the sum of the two copies' states) are
    stable and seen by neither z nor y, so both realisations have the same transfer function and
    the same H-infinity and H2 optima, and the synthesis of eq. 4.9/4.13 costs (order)^3: about
    a third of the time here (74 -> 50 states for three tones and a second-order W_u).  On a
    well-conditioned problem the bisection visits the same gammas and the filters agree to
    rounding (``tests/test_dobc_weights_search.py``); the unreduced filter's order
    (``q0_order``) drops by q n_W."""
    q, p = E.ninputs, E.noutputs
    Iq, Ip = np.eye(q), np.eye(p)
    Zqp, Zpq, Zqq = np.zeros((q, p)), np.zeros((p, q)), np.zeros((q, q))
    # block inputs [W (q), W_u (q), E (q), the identity (p)] from [d, n, u]
    Min = np.block([[Iq, Zqp, -Iq], [Zqq, Zqp, Iq], [Iq, Zqp, Zqq], [Zpq, Ip, Zpq]])
    if isinstance(rho, NoisePath):  # E's block takes [d, n]: the same Min, y = E's output alone
        En = ct.ss(E.A, np.hstack([E.B, rho.B]), E.C, np.hstack([E.D, rho.D]), E.dt)
        blocks = ct.append(*([W] * q + [Wu] * q), En)
        Mout = np.block([[Iq, Zqq, Zqp], [Zqq, Iq, Zqp], [Zpq, Zpq, Ip]])
        return blocks.A, blocks.B @ Min, Mout @ blocks.C, Mout @ blocks.D @ Min
    blocks = ct.append(*([W] * q + [Wu] * q), E, ct.ss([], [], [], np.eye(p), E.dt))
    Mout = np.block([[Iq, Zqq, Zqp, Zqp], [Zqq, Iq, Zqp, Zqp], [Zpq, Zpq, Ip, rho * Ip]])
    return blocks.A, blocks.B @ Min, Mout @ blocks.C, Mout @ blocks.D @ Min


def matching_plant_copies(E: ct.StateSpace, W, Wu, rho: float):
    """:func:`matching_plant` as it was realised before (one copy of W on d and one on u, z1 =
    W d - W u): the same transfer function with q n_W more (hidden, stable) states.  Kept as the
    reference of the test that the cheaper realisation gives the same designs and the same
    weight choice (``tests/test_dobc_weights_search.py``)."""
    q, p = E.ninputs, E.noutputs
    blocks = ct.append(*([W] * q + [W] * q + [Wu] * q), E, ct.ss([], [], [], np.eye(p), E.dt))
    Iq, Ip = np.eye(q), np.eye(p)
    Zqp, Zpq, Zqq = np.zeros((q, p)), np.zeros((p, q)), np.zeros((q, q))
    Min = np.block([[Iq, Zqp, Zqq], [Zqq, Zqp, Iq], [Zqq, Zqp, Iq], [Iq, Zqp, Zqq], [Zpq, Ip, Zpq]])  # [d,u,u,d,n]
    Mout = np.block([[Iq, -Iq, Zqq, Zqp, Zqp], [Zqq, Zqq, Iq, Zqp, Zqp], [Zpq, Zpq, Zpq, Ip, rho * Ip]])
    return blocks.A, blocks.B @ Min, Mout @ blocks.C, Mout @ blocks.D @ Min


#: How the predicted gamma iteration (``predict=True``) extrapolates :func:`synthesis_indicator`
#: to the optimum (:func:`ambdesign.numerics.gamma_iteration`'s ``fit``).  ``"fractional"``
#: (issue 19, chain60): the linear-fractional curve through the three smallest feasible gammas.
#: Measured on the bench's 54 candidate problems (their first three feasible gammas): median
#: error of the predicted optimum 4.8e-4 relative against 7.1e-3 for the inverse quadratic
#: interpolation (``"iqi"``, before), within the final bracket's 1e-3 for 35 problems against 16.
PREDICT_FIT = "fractional"


def hinf_estimator(E: ct.StateSpace, W, Wu, rho: float, dt: float, rtol: float = 1e-3,
                   predict: bool = False) -> tuple[ct.StateSpace, float, float]:
    """min ||[W (d - F y); W_u F y]||_inf over stable F, y = E d + rho n (E: q inputs, p
    outputs; the SISO weights on every channel), eqs. 4.9/4.13 in H-infinity.  Returns (F, gamma,
    largest infeasible gamma).

    ``predict=True`` (issue 19, not the default): the gamma iteration replays the doubling and
    bisection on the outcomes monotonicity implies and attempts first where
    :func:`synthesis_indicator` predicts the optimum (:func:`ambdesign.numerics.gamma_iteration`).
    On the bench's 58 estimator problems it makes 593 SB10DD calls against 717 with the same
    bracket and filter for 57 of them; the 58th (peak 5, fourth-order W_u from 125.8 Hz, not
    among the candidates the rule checks) ends at gamma 1.2090 against 1.2129, because SB10DD
    fails at 1.2109 between successes at 1.2090 and 1.2129 and the replay inferred that gamma
    feasible.  On the small plant of ``tests/test_invert_gamma_replay.py`` SB10DD also fails far
    above the optimum (gamma 1000), and one problem moves (80.06 against 80.69).  Its outcomes
    are not monotone in gamma, so the replay is not the legacy search: it is this function's
    option, taken by the weight rule's candidates (:data:`ambdesign.invert.weights.PREDICTED_GAMMA`,
    where the bench's and the variant's records and invert.h5 are unchanged); the default attempts
    every gamma of the search (:func:`ambdesign.numerics.gamma_iteration_legacy`)."""
    q, p = E.ninputs, E.noutputs
    A, B, C, D = matching_plant(E, W, Wu, rho)
    n = A.shape[0]

    def attempt(g):
        try:
            out = slycot.sb10dd(n, 2 * q + p, 2 * q + p, q, p, g, A, B, C, D)
        except slycot.exceptions.SlycotError:
            return None
        if not is_schur(out[1]):
            return None  # an unstable F is no Youla parameter
        return out[1:5] + (out[5], out[6])

    Kb, hi, lo = gamma_iteration(attempt, rtol, what="DOBC synthesis", infeasible_below=weight_bound(W, Wu, dt),
                                 indicator=synthesis_indicator if predict else None, fit=PREDICT_FIT)
    return ct.ss(*Kb[:4], dt), hi, lo


def synthesis_indicator(result) -> float:
    """The gamma iteration's predictor (:func:`ambdesign.numerics.gamma_iteration`) of one SB10DD
    result (A_K, B_K, C_K, D_K, X, Z): 1 / rho(X Z), the reciprocal spectral radius of the product
    of its two Riccati solutions, which grows without bound as gamma approaches the optimum
    (Green and Limebeer's coupling condition) and is close to linear in gamma there (on the
    bench's estimator problems its secant through two feasible gammas within 1 % of the optimum
    lands within 0.01 % of it).  It only steers where the iteration attempts first, never an
    outcome (those come from SB10DD itself)."""
    X, Z = np.asarray(result[4]), np.asarray(result[5])
    rho = float(np.max(np.abs(np.linalg.eigvals(X @ Z)))) if X.size else 0.0
    return 1.0 / rho if rho > 0 else float("inf")


def weight_bound(W, Wu, dt: float, n_freq: int = 2000) -> float:
    """A certified lower bound of the optimal cost of :func:`hinf_estimator` from the weights alone:

        gamma_opt >= max_f |W| |W_u| / sqrt(|W|^2 + |W_u|^2)   (at z = e^{j 2 pi f dt}).

    The cost's d -> z block at one frequency is [W (I - X); W_u X] with X = F E (eqs. 4.9/4.13);
    for every unit vector v, ||[W (v - X v); W_u X v]||^2 >= min_w |W|^2 |v - w|^2 + |W_u|^2 |w|^2
    = |W|^2 |W_u|^2 / (|W|^2 + |W_u|^2) (at w = |W|^2 v / (|W|^2 + |W_u|^2)), whatever E and F, and
    the H-infinity norm is at least the largest singular value of any column block at any
    frequency, so the maximum over any grid (here ``n_freq`` log-spaced from 0.1 Hz to 0.4999 /
    dt) bounds it from below.  It is the ``infeasible_below`` of the gamma iteration
    (:func:`ambdesign.numerics.gamma_iteration`): the doubling does not attempt the gammas below
    it.  Not a thesis equation."""
    a = _weight_magnitude(W, dt, n_freq)
    b = _weight_magnitude(Wu, dt, n_freq)
    return float(np.max(a * b / np.sqrt(a * a + b * b)) * (1 - 1e-9))


#: :func:`_weight_magnitude`'s memo: (realisation bytes, dt, n_freq) -> |W| on the grid.  The weight
#: rule's family has 6 W and 9 W_u (bench) for 54 candidates, and every candidate's
#: :func:`weight_bound` evaluated both on 2000 points (zoo-s0-000: 166 calls, 3.8 CPU-s); keyed by the
#: realisation's bytes (not the object: a worker gets its tasks' weights unpickled), so the same
#: matrices give the very array computed the first time.  Bounded (a long-lived process).
_WEIGHT_MAGNITUDES: dict = {}


def _weight_magnitude(S, dt: float, n_freq: int) -> np.ndarray:
    """|S(e^{j 2 pi f dt})| of the SISO weight ``S`` on :func:`weight_bound`'s grid (``n_freq``
    log-spaced from 0.1 Hz to 0.4999 / dt), memoised by the realisation (see :data:`_WEIGHT_MAGNITUDES`)."""
    from ..lti import freqresp

    key = tuple(np.ascontiguousarray(np.asarray(x, float)).tobytes() + str(np.shape(x)).encode()
                for x in (S.A, S.B, S.C, S.D)) + (float(dt), int(n_freq))
    out = _WEIGHT_MAGNITUDES.get(key)
    if out is None:
        if len(_WEIGHT_MAGNITUDES) > 256:
            _WEIGHT_MAGNITUDES.clear()
        out = np.abs(freqresp(S, np.geomspace(0.1, 0.4999 / dt, n_freq), dt)[:, 0, 0])
        out.setflags(write=False)
        _WEIGHT_MAGNITUDES[key] = out
    return out


def h2_synthesis(A, B1, B2, C1, C2, D11, D12, D21, dt: float) -> ct.StateSpace:
    """The discrete H2-optimal output feedback u = K y of the generalised plant

        x(t+1) = A x + B1 w + B2 u,   z = C1 x + D11 w + D12 u,   y = C2 x + D21 w   (D22 = 0),

    min ||T_zw||_2 with w white: the control Riccati equation (``solve_discrete_are`` with the
    cross term C1^T D12) gives the full-information law u = F x + F0 w, the filter Riccati
    equation (cross term B1 D21^T) the one-step predictor x_hat(t|t-1) with innovation
    e = y - C2 x_hat; with current information the optimum is u = F x_hat(t|t) + F0 w_hat(t|t),
    x_hat(t|t) = x_hat(t|t-1) + Y C2^T S^-1 e, w_hat(t|t) = D21^T S^-1 e, S = C2 Y C2^T + D21 D21^T.
    Needs D12 of full column rank and D21 of full row rank.  Returns K (y -> u) at sample time dt."""
    R = D12.T @ D12
    X = sla.solve_discrete_are(A, B2, C1.T @ C1, R, s=C1.T @ D12)
    H = R + B2.T @ X @ B2
    F = -np.linalg.solve(H, B2.T @ X @ A + D12.T @ C1)
    F0 = -np.linalg.solve(H, B2.T @ X @ B1 + D12.T @ D11)
    V = D21 @ D21.T
    Y = sla.solve_discrete_are(A.T, C2.T, B1 @ B1.T, V, s=B1 @ D21.T)
    S = C2 @ Y @ C2.T + V
    Lp = np.linalg.solve(S, (A @ Y @ C2.T + B1 @ D21.T).T).T  # predictor gain
    M = np.linalg.solve(S, (F @ Y @ C2.T + F0 @ D21.T).T).T  # y -> u directly (current information)
    BK = Lp + B2 @ M
    return ct.ss(A + B2 @ F - BK @ C2, BK, F - M @ C2, M, dt)


def h2_estimator(E: ct.StateSpace, W, Wu, rho: float, dt: float) -> tuple[ct.StateSpace, float, float]:
    """min ||[W (d - F y); W_u F y]||_2 over stable F, y = E d + rho n: eqs. 4.9/4.13 in H2 on the
    generalised plant of :func:`matching_plant`, by :func:`h2_synthesis` (exact, no iteration).
    Returns (F, its H2 cost, 0.0) (the last in place of the H-infinity design's infeasible gamma:
    the H2 optimum has no bracket).  ValueError when F is not stable (no Youla parameter)."""
    from .h2 import h2_norm

    q, p = E.ninputs, E.noutputs
    A, B, C, D = matching_plant(E, W, Wu, rho)
    nw = q + p
    try:
        F = h2_synthesis(A, B[:, :nw], B[:, nw:], C[:2 * q], C[2 * q:], D[:2 * q, :nw], D[:2 * q, nw:], D[2 * q:, :nw], dt)
    except np.linalg.LinAlgError as exc:  # no stabilising Riccati solution (an unstable mode u cannot reach)
        raise ValueError(f"invert.dobc: no H2 estimator ({exc}); the virtual plant E must be stable") from None
    if not is_schur(F.A):
        raise ValueError("invert.dobc: the H2 estimator is unstable (no Youla parameter)")
    return F, h2_norm(lft_cost(A, B, C, D, F, nw, 2 * q)), 0.0


def lft_cost(A, B, C, D, K: ct.StateSpace, nw: int, nz: int) -> ct.StateSpace:
    """w -> z of the generalised plant (A, B, C, D) (inputs [w (nw), u], outputs [z (nz), y]) closed
    with u = K y (D22 = 0)."""
    B1, B2, C1, C2 = B[:, :nw], B[:, nw:], C[:nz], C[nz:]
    D11, D12, D21 = D[:nz, :nw], D[:nz, nw:], D[nz:, :nw]
    Ak, Bk, Ck, Dk = (np.asarray(x, float) for x in (K.A, K.B, K.C, K.D))
    Acl = np.block([[A + B2 @ Dk @ C2, B2 @ Ck], [Bk @ C2, Ak]])
    Bcl = np.vstack([B1 + B2 @ Dk @ D21, Bk @ D21])
    Ccl = np.hstack([C1 + D12 @ Dk @ C2, D12 @ Ck])
    return ct.ss(Acl, Bcl, Ccl, D11 + D12 @ Dk @ D21, K.dt)


def estimator(norm: str, E, W, Wu, rho, dt, predict: bool = False):
    """The estimator of eq. 4.9/4.13 in the recipe's norm: ``hinf`` (``predict``: the replayed
    gamma iteration of :func:`hinf_estimator`) or ``h2``."""
    return hinf_estimator(E, W, Wu, rho, dt, predict=predict) if norm == "hinf" else h2_estimator(E, W, Wu, rho, dt)


def observer_residual(A, B, C, L0, dt) -> tuple[ct.StateSpace, ct.StateSpace]:
    """r_0 = y - C x_hat_0 (4.3, 4.4) split in its u part (strictly proper) and its y part, so the
    DOBC loop u -> r_0 -> d_hat -> u has no algebraic loop in the simulator."""
    Ao = A - L0 @ C
    Ru = ct.ss(Ao, B, -C, np.zeros((C.shape[0], B.shape[1])), dt)
    Ry = ct.ss(Ao, L0, -C, np.eye(C.shape[0]), dt)
    return Ru, Ry


@dataclass
class DOBC:
    kind: str
    Q: ct.StateSpace  # r -> d_hat (4 outputs)
    Ru: ct.StateSpace  # u -> r (strictly proper)
    Ry: ct.StateSpace  # y -> r
    gamma: float
    gamma_infeasible: float
    orders: list

    def estimator(self) -> ct.StateSpace:
        """[u, y] -> d_hat as one system (for analysis); R_u and R_y share their state (both
        designs build them from one observer per residual)."""
        return self.Q * ct.ss(self.Ru.A, np.hstack([self.Ru.B, self.Ry.B]), self.Ru.C,
                              np.hstack([self.Ru.D, self.Ry.D]), self.Ru.dt)


def _stable_filter(F: ct.StateSpace, what: str) -> ct.StateSpace:
    """``F`` when it is asymptotically stable; otherwise a ``ValueError`` (a failed synthesis, which
    the stage reports as such) rather than the balanced truncation's arithmetic error: AB09AD
    reduces stable systems only, and an unstable model-matching filter cannot be deployed anyway.

    Parameters
    ----------
    F : control.StateSpace
        The synthesised filter (Q_0 of eq. 4.9 or a bank filter F_i of eq. 4.13), discrete time.
    what : str
        Its name, for the message.
    """
    if F.nstates and not is_schur(F.A):
        raise ValueError(f"{what} synthesised unstable (spectral radius {spectral_radius(F.A):.6f} >= 1), "
                         "so it cannot be reduced or deployed")
    return F


def _reduced(F: ct.StateSpace, what: str, reduce_tol: float) -> ct.StateSpace:
    """:func:`ambdesign.detect.estimator.reduce_stable` of :func:`_stable_filter` ``(F, what)``;
    a filter with a pole so close to the unit circle that AB09AD's own test finds it not
    convergent (``is_schur`` passed it: zoo-s0-001 on 18 states, s39) is the same ValueError, a
    failed synthesis the stage reports, not an internal error."""
    import slycot

    try:
        return reduce_stable(_stable_filter(F, what), reduce_tol)
    except slycot.exceptions.SlycotArithmeticError as exc:
        raise ValueError(f"{what} synthesised with a pole at the unit circle (spectral radius "
                         f"{spectral_radius(F.A):.12f}; balanced truncation: {str(exc).strip()}), so it cannot be "
                         "reduced or deployed") from exc


def design_q0(A, B, C, L0, dt, W, Wu, rho, reduce_tol, norm: str = "hinf", predict: bool = False,
              noise: str = "residual") -> DOBC:
    """Q_0 of eq. 4.9 on E_0: d -> r_0 (4.6/4.7) in ``norm`` (hinf | h2), reduced to ``reduce_tol``
    (``predict``: see :func:`hinf_estimator`); ``noise``: "residual" (white noise of weight rho
    on r_0) or "observer" (the sensor noise of weight rho through the observer, eqs. 4.6/4.7,
    :class:`NoisePath`)."""
    E0 = ct.ss(A - L0 @ C, B, C, np.zeros((C.shape[0], B.shape[1])), dt)
    Q0, g, lo = estimator(norm, E0, W, Wu, NoisePath.observer(L0, rho) if noise == "observer" else rho, dt, predict)
    Q0r = _reduced(Q0, "Q_0", reduce_tol)
    Ru, Ry = observer_residual(A, B, C, L0, dt)
    return DOBC("q0", Q0r, Ru, Ry, g, lo, [Q0.nstates, Q0r.nstates])


def design_bank(A, B, C, dt, residual_generators, W, Wu, rho, reduce_tol, norm: str = "hinf",
                predict: bool = False) -> DOBC:
    """F_i on each GTDF residual (4.13) in ``norm`` (hinf | h2); residual_generators: [u, y] ->
    U_i^T r_i (1 output each); ``predict``: see :func:`hinf_estimator`."""
    Fs, gs, los, orders = [], [], [], []
    for i, R in enumerate(residual_generators):
        Pm = ct.ss(A, B[:, [i]], C, np.zeros((C.shape[0], 1)), dt)
        if norm == "h2":
            # the same map E_i = R_y P e_i = -R_u e_i (the residual vanishes on the model, R_u + R_y P = 0),
            # realised on the residual's own stable states: the product R_y P keeps the plant's unstable
            # poles (minreal leaves them uncancelled), which the H2 Riccati equations cannot stabilise
            Ei = ct.ss(R.A, -R.B[:, [i]], R.C, -R.D[:, [i]], dt)
        else:
            Ei = ct.minreal(ct.ss(R.A, R.B[:, B.shape[1]:], R.C, R.D[:, B.shape[1]:], dt) * Pm, verbose=False)
        F, g, lo = estimator(norm, Ei, W, Wu, rho, dt, predict)
        Fr = _reduced(F, f"the bank's F_{i + 1}", reduce_tol)
        Fs.append(Fr)
        gs.append(g)
        los.append(lo)
        orders.append(Fr.nstates)
    Q = ct.ss(sla.block_diag(*[F.A for F in Fs]), sla.block_diag(*[F.B for F in Fs]), sla.block_diag(*[F.C for F in Fs]),
              sla.block_diag(*[F.D for F in Fs]), dt)
    m = B.shape[1]
    Ru = parallel([ct.ss(R.A, R.B[:, :m], R.C, R.D[:, :m], dt) for R in residual_generators])
    Ry = parallel([ct.ss(R.A, R.B[:, m:], R.C, R.D[:, m:], dt) for R in residual_generators])
    return DOBC("bank", Q, Ru, Ry, float(max(gs)), float(max(los)), orders)


def closed_loop_poles(plant, K: ct.StateSpace, dobc: DOBC, alpha) -> np.ndarray:
    """Poles of the plant (A, B, C, D) with u = K(-y) - diag(alpha) Q (R_u u + R_y y)."""
    A, B, C, D = plant
    dt = K.dt
    est = dobc.estimator()
    al = np.diag(np.asarray(alpha, float))
    Qa = ct.ss(est.A, est.B, al @ est.C, al @ est.D, dt)
    m = B.shape[1]
    Qu = ct.ss(Qa.A, Qa.B[:, :m], Qa.C, Qa.D[:, :m], dt)
    Qy = ct.ss(Qa.A, Qa.B[:, m:], Qa.C, Qa.D[:, m:], dt)
    inner = ct.feedback(ct.ss([], [], [], np.eye(m), dt), Qu)  # (I + Q_u)^-1
    return np.asarray(ct.feedback(ct.ss(A, B, C, D, dt), inner * (K + Qy)).poles())


def estimation_maps(dobc: DOBC, A, B, C, f_hz, dt) -> np.ndarray:
    """d -> d_hat on the design model (the residual does not depend on u there): (F, 4, 4)."""
    from ..lti import freqresp

    est = dobc.estimator()
    P = freqresp((A, B, C, np.zeros((C.shape[0], B.shape[1]))), f_hz, dt)
    H = freqresp(est, f_hz, dt)
    m = B.shape[1]
    return H[:, :, m:] @ P  # u = 0 on the model (the residual does not see u): d_hat = Q R_y P d


def frozen_alphas(alpha_grid) -> list[np.ndarray]:
    """The frozen activations of the safety gate: every alpha in {0, 1}^4, then alpha = a (1, 1, 1, 1)
    for each a of ``alpha_grid`` (between 0 and 1)."""
    import itertools

    return [np.array(a, float) for a in itertools.product((0.0, 1.0), repeat=4)] + [np.full(4, a) for a in alpha_grid]


def frozen_loop_matrices(plant, K: ct.StateSpace, dobc: DOBC, alphas, est: ct.StateSpace | None = None) -> np.ndarray:
    """The state matrices of the loop of :func:`closed_loop_poles` for every frozen activation of
    ``alphas``, stacked: (n_alpha, N, N), N = n_plant + n_K + n_estimator (ch. 4.4's frozen-alpha
    loop, Fig. 4.4: u = K(-y) - diag(alpha) Q (R_u u + R_y y), y = C x + D u).

    The loop is affine in diag(alpha) up to the algebraic loop through D: with the estimator
    [u, y] -> d_hat = (A_e, [B_eu, B_ey], C_e, [0, D_ey]) (R_u strictly proper, so no u -> d_hat
    feedthrough) and M = D_K + diag(alpha) D_ey, S = (I + M D)^-1,

        u = S (-M C x + C_K x_K - diag(alpha) C_e x_e),   y = C x + D u,

        [x; x_K; x_e]+ = blkdiag(A, A_K, A_e) [x; x_K; x_e] + [B; 0; B_eu] u + [0; -B_K; B_ey] y.

    python-control's ``feedback`` interconnection of :func:`closed_loop_poles` realises the same
    loop with a second copy of the estimator's states (one in (I + Q_u)^-1, one in K + Q_y): their
    difference is a hidden mode with the eigenvalues of A_e, so its spectrum is this matrix's plus
    eig(A_e) once more.  Those are in this matrix's spectrum at alpha = 0 (block triangular there),
    which the frozen set always holds, so the worst radius over the set is the same; per alpha the
    radii agree where the loop's own eigenvalue is the largest (``tests/test_dobc_checks_fast.py``:
    against :func:`closed_loop_poles` and one step of the simulated loop).  Built once per (plant,
    estimator) for all alphas and handed to one batched ``eigvals``: the python-control
    interconnection per alpha was most of the weight rule's check time (issue 19).  ``est``:
    ``dobc.estimator()`` when the caller already has it."""
    A, B, C, D = (np.asarray(x, float) for x in plant)
    est = dobc.estimator() if est is None else est
    Ak, Bk, Ck, Dk = (np.asarray(x, float) for x in (K.A, K.B, K.C, K.D))
    Ae, Be, Ce, De = (np.asarray(x, float) for x in (est.A, est.B, est.C, est.D))
    m, p = B.shape[1], C.shape[0]
    Beu, Bey, Deu, Dey = Be[:, :m], Be[:, m:], De[:, :m], De[:, m:]
    if np.any(Deu):
        raise ValueError("frozen_loop_matrices: the estimator has a u -> d_hat feedthrough (R_u must be strictly proper)")
    n, nk, ne = A.shape[0], Ak.shape[0], Ae.shape[0]
    al = np.asarray([np.asarray(a, float) for a in alphas])  # (n_alpha, m)
    M = Dk[None] + al[:, :, None] * Dey[None]  # (n_alpha, m, p)
    rows = np.concatenate([np.broadcast_to(-M @ C, (len(al), m, n)), np.broadcast_to(Ck, (len(al), m, nk)),
                           -al[:, :, None] * Ce[None]], axis=2)  # u before S
    Fu = np.linalg.solve(np.eye(m)[None] + M @ D, rows) if np.any(D) else rows
    Fy = np.concatenate([C, np.zeros((p, nk + ne))], axis=1)[None] + D[None] @ Fu
    A0 = sla.block_diag(A, Ak, Ae)
    Bu = np.vstack([B, np.zeros((nk, m)), Beu])
    By = np.vstack([np.zeros((n, p)), -Bk, Bey])
    return A0[None] + Bu[None] @ Fu + By[None] @ Fy


def frozen_radii(plant, K: ct.StateSpace, dobc: DOBC, alphas, est: ct.StateSpace | None = None) -> np.ndarray:
    """(n_alpha,) spectral radii of the frozen-alpha loops of :func:`frozen_loop_matrices`, by one
    batched ``eigvals`` (LAPACK dgeev on each matrix of the stack, the same call as one by one)."""
    return np.abs(np.linalg.eigvals(frozen_loop_matrices(plant, K, dobc, alphas, est))).max(axis=1)


def loop_radius(plant, K: ct.StateSpace, dobc: DOBC, alpha) -> float:
    """Spectral radius of the LQGi + DOBC loop with the activation frozen at ``alpha`` (see
    :func:`closed_loop_poles`, :func:`frozen_loop_matrices`); below 1 when the loop is stable."""
    return float(frozen_radii(plant, K, dobc, [alpha])[0])


def worst_frozen_radius(plants: dict, K: ct.StateSpace, dobc: DOBC, alphas) -> dict:
    """The safety gate's number: for each plant (name -> (A, B, C, D)) the largest loop spectral
    radius over the frozen activations ``alphas`` (ch. 4.4: the switched DOBC is stable for every
    frozen alpha), by :func:`frozen_radii`."""
    est = dobc.estimator()
    return {k: float(frozen_radii(P, K, dobc, alphas, est).max()) for k, P in plants.items()}


def worst_frozen_pole(plant, K: ct.StateSpace, dobc: DOBC, alphas) -> tuple[float, np.ndarray, float]:
    """Where the frozen-alpha gate of ch. 4.4 fails: (the largest spectral radius over ``alphas``
    of the loop of :func:`frozen_loop_matrices` with ``plant`` (A, B, C, D), the alpha it occurs at,
    the frequency (Hz) of that loop's largest-modulus pole, |arg z| / (2 pi dt)).  The radius is
    :func:`worst_frozen_radius`'s number (the same matrices and ``eigvals``); the alpha and the
    frequency say whether a refused estimator destabilises a flexible mode (its corner too high)
    or the rigid band where it inverts the model at the tones (issue 14's diagnosis)."""
    ev = np.linalg.eigvals(frozen_loop_matrices(plant, K, dobc, alphas))
    r = np.abs(ev)
    j = int(np.argmax(r.max(axis=1)))
    k = int(np.argmax(r[j]))
    return float(r[j, k]), np.asarray(alphas[j], float), float(abs(np.angle(ev[j, k])) / (2 * np.pi * K.dt))


def lqgi_loop_radius(plant, K: ct.StateSpace) -> float:
    """Spectral radius of the LQGi loop u = K(-y) on ``plant`` (A, B, C, 0) alone: the state matrix
    [[A - B D_K C, B C_K], [-B_K C, A_K]] (the loop of :func:`frozen_loop_matrices` without the
    estimator)."""
    A, B, C, D = (np.asarray(x, float) for x in plant)
    if np.any(D):
        raise ValueError("lqgi_loop_radius: the plant has a feedthrough (the model's D is 0)")
    Ak, Bk, Ck, Dk = (np.asarray(x, float) for x in (K.A, K.B, K.C, K.D))
    return spectral_radius(np.block([[A - B @ Dk @ C, B @ Ck], [-Bk @ C, Ak]]))


def q0_model_radius(plant, dobc: DOBC, loop_radius: float) -> float | None:
    """The frozen-alpha radius of :func:`worst_frozen_radius` on the design model for a q0 DOBC,
    from the loop's structure (issue 19): ``max(loop_radius, rho(A_Q), rho(A - L_0 C))``, the same
    for every alpha; None where the structure does not hold (another estimator, a plant other
    than the one the residual is built on).

    Why (eqs. 4.3/4.4 and 4.6): the q0 residual r_0 = y - C x_hat_0 of :func:`observer_residual`
    is built on the model (A, B, C, 0) with the LQGi's observer gain L_0, so on the model the
    estimation error e = x - x_hat_0 obeys e(t+1) = (A - L_0 C) e(t) whatever u is, and r_0 = C e.
    In the states (x, x_K, x_Q, e) the frozen loop u = K(-y) - diag(alpha) Q r_0 is block upper
    triangular: e drives Q, Q drives the LQGi loop, nothing drives e back.  Its eigenvalues are
    those of the LQGi loop (``loop_radius``: :func:`lqgi_loop_radius` on the model), of Q and of
    A - L_0 C, for every alpha (the DOBC cannot destabilise the model it inverts, 4.14).  The
    structure is checked on the matrices themselves (R_u = (A - L_0 C, B, -C, 0) and R_y = (A -
    L_0 C, L_0, -C, I) with the model's A, B, C, bit for bit as :func:`observer_residual` builds
    them).  Against the eigenvalues of the assembled loop (:func:`worst_frozen`) it differs by
    rounding only: 1e-14 on the variant's candidates, whose 19 alphas' radii spread by 1e-14."""
    A, B, C, D = (np.asarray(x, float) for x in plant)
    Ru, Ry = dobc.Ru, dobc.Ry
    Ao, L0 = np.asarray(Ry.A, float), np.asarray(Ry.B, float)
    same = (dobc.kind == "q0" and not np.any(D) and Ao.shape == A.shape and L0.shape == (A.shape[0], C.shape[0])
            and np.array_equal(Ao, A - L0 @ C) and np.array_equal(np.asarray(Ru.A, float), Ao)
            and np.array_equal(np.asarray(Ru.B, float), B) and np.array_equal(np.asarray(Ru.C, float), -C)
            and np.array_equal(np.asarray(Ry.C, float), -C) and not np.any(Ru.D)
            and np.array_equal(np.asarray(Ry.D, float), np.eye(C.shape[0])))
    if not same:
        return None
    return float(max(loop_radius, spectral_radius(np.asarray(dobc.Q.A, float)) if dobc.Q.nstates else 0.0,
                     spectral_radius(Ao)))


def worst_frozen(plant, K: ct.StateSpace, dobc: DOBC, alphas, est: ct.StateSpace | None = None
                 ) -> tuple[float, np.ndarray, float]:
    """(the largest spectral radius over ``alphas``, the alpha it occurs at, the frequency (Hz) of
    that loop's largest-modulus pole) of the frozen-alpha loops of :func:`frozen_loop_matrices`
    with ``plant``: :func:`worst_frozen_radius`'s number and :func:`worst_frozen_pole`'s alpha and
    frequency from one batched ``eigvals`` (the weight rule's check needs the radius of every
    candidate and, for a refused one, where it fails; the two functions called one after the other
    build the same matrices and solve the same eigenvalue problems twice).  The same LAPACK calls
    on the same matrices, so bit for bit their numbers (``tests/test_dobc_checks_fast.py``).
    ``est``: ``dobc.estimator()`` when the caller already has it."""
    ev = np.linalg.eigvals(frozen_loop_matrices(plant, K, dobc, alphas, est))
    r = np.abs(ev)
    rad = r.max(axis=1)
    j = int(np.argmax(rad))
    k = int(np.argmax(r[j]))
    return float(rad[j]), np.asarray(alphas[j], float), float(abs(np.angle(ev[j, k])) / (2 * np.pi * K.dt))


def worst_frozen_radius_feedback(plants: dict, K: ct.StateSpace, dobc: DOBC, alphas) -> dict:
    """:func:`worst_frozen_radius` as it was computed before issue 19 (python-control's ``feedback``
    interconnection and ``poles`` per alpha): the reference of its test and of
    ``benchmarks/bench_invert.py``."""
    return {k: max(float(np.max(np.abs(closed_loop_poles(P, K, dobc, a)))) for a in alphas) for k, P in plants.items()}


@dataclass
class DOBCAssessment:
    """The estimation quality and nominal loop of one DOBC design on the design model (Fig. 4.9).

    Attributes
    ----------
    f_hz : (F,) array
        The frequency grid (Hz).
    target, nuisance : (F, 4) arrays
        |1 - G_dd_ii| and max_j!=i |G_dd_ij| over the frequency grid (d -> d_hat).
    error_db_target, error_db_target_at_tones, error_db_nuisance : float
        Worst target error in the band, at the tones, worst nuisance in the band (dB).
    rho_alpha1 : dict
        plant name -> loop spectral radius with every channel on (alpha = 1).
    """

    f_hz: np.ndarray
    target: np.ndarray
    nuisance: np.ndarray
    error_db_target: float
    error_db_target_at_tones: float
    error_db_nuisance: float
    rho_alpha1: dict


def assess(dobc: DOBC, A, B, C, dt: float, tones_hz, band_hz, plants: dict, K: ct.StateSpace,
           n_freq: int = 300) -> DOBCAssessment:
    """Estimation maps of ``dobc`` on the model (A, B, C; sample time dt, s) over ``n_freq``
    log-spaced frequencies from 1 Hz to 0.99 Nyquist and at ``tones_hz``, their worst values inside
    ``band_hz`` = (lo, hi) (Hz), and the alpha = 1 loop radius with each of ``plants``
    (name -> (A, B, C, D)) under the LQGi ``K``."""
    f = np.geomspace(1.0, 0.5 / dt * 0.99, n_freq)
    band = (f >= band_hz[0]) & (f <= band_hz[1])
    H = estimation_maps(dobc, A, B, C, f, dt)
    Ht = estimation_maps(dobc, A, B, C, np.asarray(tones_hz, float), dt)
    tgt = np.abs(1 - np.einsum("fii->fi", H))
    nui = np.array([[np.abs(np.delete(H[k, i], i)).max() for i in range(4)] for k in range(len(f))])
    return DOBCAssessment(f, tgt, nui, float(20 * np.log10(tgt[band].max())),
                          float(20 * np.log10(np.abs(1 - np.einsum("fii->fi", Ht)).max())),
                          float(20 * np.log10(nui[band].max())),
                          {k: loop_radius(P, K, dobc, np.ones(4)) for k, P in plants.items()})


# ------------------------------------------------ the predicted disturbance map (4.15-4.17) ---
def disturbance_maps(dobc: DOBC, model, K: ct.StateSpace, f_hz, alpha) -> tuple[np.ndarray, np.ndarray]:
    """The model-based prediction of the input-disturbance-to-output map, eq. 4.17:

        G_yd = G_0yd (I - diag(alpha) G_dhat_d),   G_0yd = (I + P K)^-1 P,

    P the identified model (A, B, C, D) (u in V -> y in um), K the LQGi (e = -y -> u), G_dhat_d
    the estimation map of :func:`estimation_maps` (the residual does not see u on the model, so
    the estimate of d does not depend on the loop, 4.14), alpha the frozen activation (4,).

    Returns
    -------
    (G0, G) : (F, 4, 4) complex arrays
        LQGi alone and LQGi + DOBC at the frequencies ``f_hz`` (Hz).
    """
    from ..lti import freqresp

    A, B, C, D = (np.asarray(x, float) for x in model)
    f = np.atleast_1d(np.asarray(f_hz, float))
    P = freqresp((A, B, C, D), f, K.dt)
    G0 = np.linalg.solve(np.eye(4) + P @ freqresp(K, f, K.dt), P)
    Gdd = estimation_maps(dobc, A, B, C, f, K.dt)
    return G0, G0 @ (np.eye(4) - np.diag(np.asarray(alpha, float)) @ Gdd)


def loop_map(P_f: np.ndarray, K_f: np.ndarray, QRu_f: np.ndarray, QRy_f: np.ndarray, alpha) -> np.ndarray:
    """d -> y of the loop y = P (u + d), u = -K y - diag(alpha) Q (R_u u + R_y y) from the
    frequency responses (F, 4, 4) of its blocks, solved point by point: (F, 4, 4).

    On the design model this is eq. 4.17 (R_u + R_y P = 0 there); on another plant (an FRD, the
    truth) it also carries the residual's leakage of u, which 4.17 neglects."""
    I = np.eye(P_f.shape[1])
    Al = np.diag(np.asarray(alpha, float))
    Ceff = np.linalg.solve(I + Al @ QRu_f, K_f + Al @ QRy_f)  # u = -Ceff y
    return np.linalg.solve(I + P_f @ Ceff, P_f)


def tone_reduction_db(G0: np.ndarray, G: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Reduction (dB) of the output tone of the disturbance phasor ``d`` ((F, 4) or (4,), V) by the
    DOBC: 20 log10(||G0 d|| / ||G d||) per frequency."""
    d = np.broadcast_to(d, G0.shape[:2])
    return 20 * np.log10(np.linalg.norm(np.einsum("fij,fj->fi", G0, d), axis=1)
                         / np.linalg.norm(np.einsum("fij,fj->fi", G, d), axis=1))


def worst_channel_reduction_db(G0: np.ndarray, G: np.ndarray) -> np.ndarray:
    """(F,) the smallest :func:`tone_reduction_db` over a disturbance on one channel at a time
    (the per-channel |G_yd| columns of 4.17)."""
    return np.min([tone_reduction_db(G0, G, np.eye(4)[i]) for i in range(4)], axis=0)


def band_reduction_db(G0: np.ndarray, G: np.ndarray, D: np.ndarray) -> float:
    """Reduction (dB) of the output power of a disturbance with spectrum ``D`` ((F, 4) complex
    amplitudes on the frequency grid of G0, G): 10 log10(sum ||G0 D||^2 / sum ||G D||^2)."""
    y0 = np.einsum("fij,fj->fi", G0, D)
    y1 = np.einsum("fij,fj->fi", G, D)
    return float(10 * np.log10(np.sum(np.abs(y0) ** 2) / np.sum(np.abs(y1) ** 2)))


def prediction_tolerance_db(predicted_db, model_error: float):
    """How far a measured reduction may sit from the model's prediction when the plant differs
    from the model by the relative error ``model_error`` (sigma_max of (P_true - P) / P): the
    residual ratio a = 10^(-predicted/20) of 4.17 (the estimation error |1 - G_dhat_d|) moves by
    up to that error, so the measured reduction lies in [-20 log10(a + e), -20 log10(a - e)];
    returned is the nearer side, 20 log10(1 + e / a) dB, applied both ways."""
    a = 10 ** (-np.asarray(predicted_db, float) / 20)
    return 20 * np.log10(1 + model_error / a)


@dataclass
class DisturbanceMap:
    """The predicted map of 4.17 on the design model with alpha = 1 (Fig. of the invert stage).

    Attributes
    ----------
    f_hz : (F,) array
        Frequency grid (Hz).
    sv0, sv : (F,) arrays
        sigma_max of G_0yd (LQGi alone) and of G_yd (LQGi + DOBC) (um/V).
    reduction_db : (F,) array
        :func:`worst_channel_reduction_db` over the grid.
    at_tones_db : dict
        tone (Hz) -> worst-channel predicted reduction there (dB).
    band_min_db, band_mean_db : float
        Smallest worst-channel reduction over ``band_hz``, and the power reduction of independent
        disturbances flat over the band on every channel, 10 log10(sum ||G_0yd||_F^2 / sum
        ||G_yd||_F^2) (dB).
    amplification_db : float
        Largest predicted amplification (minus the smallest worst-channel reduction) over the
        whole grid: the waterbed outside the band (dB).
    model_error_band : float
        Largest relative FRD-vs-model error sigma_max(P_frd - P) / sigma_max(P) over the band
        (rig-visible, what the prediction's tolerance in verify stands on); NaN without an FRD
        point in the band.
    """

    f_hz: np.ndarray
    sv0: np.ndarray
    sv: np.ndarray
    reduction_db: np.ndarray
    at_tones_db: dict
    band_min_db: float
    band_mean_db: float
    amplification_db: float
    model_error_band: float


def predicted_map(dobc: DOBC, model, K: ct.StateSpace, tones_hz, band_hz, frd=None, n_freq: int = 300) -> DisturbanceMap:
    """:class:`DisturbanceMap` of ``dobc`` with the LQGi ``K`` on ``model`` (A, B, C, D), over
    ``n_freq`` log-spaced frequencies from 1 Hz to 0.99 Nyquist; ``frd`` = (freq_hz, P (F, 4, 4))
    the measured FRD (for ``model_error_band``)."""
    from ..lti import freqresp

    f = np.geomspace(1.0, 0.5 / K.dt * 0.99, n_freq)
    G0, G = disturbance_maps(dobc, model, K, f, np.ones(4))
    band = (f >= band_hz[0]) & (f <= band_hz[1])
    red = worst_channel_reduction_db(G0, G)
    Gt0, Gt = disturbance_maps(dobc, model, K, np.asarray(tones_hz, float), np.ones(4))
    tones = dict(zip((float(t) for t in tones_hz), worst_channel_reduction_db(Gt0, Gt).tolist()))
    fb = np.linspace(band_hz[0], band_hz[1], 200)
    Gb0, Gb = disturbance_maps(dobc, model, K, fb, np.ones(4))
    err = np.nan
    if frd is not None:
        ff, Pf = np.asarray(frd[0], float), np.asarray(frd[1])
        inb = (ff >= band_hz[0]) & (ff <= band_hz[1])
        if inb.any():
            Pm = freqresp(tuple(np.asarray(x, float) for x in model), ff[inb], K.dt)
            err = float((np.linalg.norm(Pf[inb] - Pm, ord=2, axis=(1, 2)) / np.linalg.norm(Pm, ord=2, axis=(1, 2))).max())
    return DisturbanceMap(f, np.linalg.svd(G0, compute_uv=False)[:, 0], np.linalg.svd(G, compute_uv=False)[:, 0], red,
                          tones, float(red[band].min()),
                          float(10 * np.log10(np.sum(np.abs(Gb0) ** 2) / np.sum(np.abs(Gb) ** 2))), float(-red.min()), err)


def first_flexible_hz(A, dt: float) -> float:
    """The identified model's first flexible mode (Hz): its lowest lightly damped pole above
    300 Hz (:func:`ambdesign.identify.validate.flexible_modes_hz`); 0.4 / dt when it has none."""
    from ..identify.validate import flexible_modes_hz

    f = flexible_modes_hz(np.asarray(A, float), dt)
    return float(f.min()) if f.size else 0.4 / dt


def dobc_weights(spec, A, dt: float):
    """(W, W_u, rule) of the recipe's ``invert.dobc`` section ``spec`` (any object with its
    attributes): the ``tones`` weights of :func:`weights` (rule None) or the ``broadband`` ones of
    :func:`broadband_weights` with their :class:`BroadbandRule` from ``band_hz`` and the first
    flexible mode of the model's A (or ``highpass_top_hz``)."""
    if spec.weighting == "tones":
        return (*weights(spec.tones_hz, spec.peak, spec.zeta, spec.wu, spec.fu_hz, spec.wu_ratio, dt), None)
    top = spec.highpass_top_hz if spec.highpass_top_hz is not None else first_flexible_hz(A, dt)
    rule = broadband_rule(spec.band_hz, spec.lowpass_droop_db, spec.lowpass_order, spec.highpass_start_factor,
                          spec.highpass_order, top)
    return (*broadband_weights(rule, spec.peak, spec.wu, dt), rule)
