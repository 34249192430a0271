"""The ARX order and the reduced order chosen by a rule on rig-visible data (thesis ch. 2.1;
issue 14: no identification setting may stand because it suited the truth plant).

Two scores are taken for every candidate model, both on data a rig gives and neither on the data
the candidate was fitted to:

- ``fit``: the closed-loop simulation fit on the *validation* record (the second PRBS), the worst
  of the four outputs (percent, :func:`ambdesign.identify.validate.closed_loop_fit`); the record
  was taken in closed loop with the initial controller, so the model is simulated in that loop;
- ``frd``: the median of the per-element magnitude error against the sine-sweep FRD in the band
  (dB, :func:`ambdesign.identify.validate.frd_error_db`);
- ``worst``: the largest, over the sweep frequencies in the band, of the relative matrix error
  ||P_model - P_sweep||_F / ||P_sweep||_F (:func:`ambdesign.identify.validate.frd_relative_error`).
  The median cannot see a bending mode: a lightly damped mode occupies two to four of the
  sweep's log-spaced points, so a model that drops or misplaces it keeps the median of the
  other eighty.  On zoo-s0-003 the 18-state cut of ARX(20, 20, 2) misses the 2378 Hz mode and
  is wrong by 0.58 at 900 Hz and 2.3 at 1900 Hz with a median of 0.64 dB, and its 24-state cut
  (0.20 at 2000 Hz) has a median of 0.043 dB against the best 0.021.

Rule ``validation_fit_frd_hsv``:

1. ARX order na (nb = na unless given): among the candidates whose unstable poles all lie at or
   above the lowest frequency the model was checked at (``frd_band_hz[0]``; an unstable pole
   below it is a least-squares fit of drift no record confirms, the classic closed-loop ARX
   artefact; all candidates are kept if none qualifies), take the best worst-channel fit F*.
   Admissible are the candidates with fit >= F* - ``fit_tolerance_percent`` whose validation
   error 100 - fit is at most ``fit_error_ratio`` times the best's, 100 - F* (extra states are
   kept only where the validation record supports them: the best's error is the record's noise
   floor plus its own misfit, and a model that leaves several times more of the output
   unexplained is not "as good" however few points it loses); among them, with the best median
   FRD error E*, those with frd <= E* + ``frd_tolerance_db`` and frd <= ``frd_error_ratio`` E*
   (the same argument on the sweep) and, with the smallest worst-frequency error W* among the
   fit-admissible, worst <= ``frd_error_ratio`` W* (the same argument at the frequency where the
   model is furthest from the sweep, which is where a mode is missed); the smallest na wins.
2. Reduced order: the stable part of the chosen realisation is balanced (SLICOT AB09MD) and cut
   only at a gap of its Hankel singular values, sigma_k / sigma_(k+1) >= ``hsv_gap_ratio`` (a
   lightly damped mode gives a near-equal pair; cutting inside it keeps half a mode); the
   smallest cut whose truncated model still meets the admissibility bounds of step 1 (the fit
   bound, the median and the worst-frequency FRD bounds) wins; none: the full realisation.
3. Modes the sweep cannot check (rule ``sweep_checked_modes``, applied to every cut step 2
   scores, before its bounds): a lightly damped mode (zeta < ``UNCHECKED_ZETA_MAX``, the
   definition of :func:`ambdesign.identify.validate.flexible_modes_hz`) above the top of what
   the sweep checks (f_top, the sweep's highest frequency, :attr:`Data.checked_top_hz`) is a
   mode no rig measurement confirms.  Those on the negative real axis (real poles z < 0, at the
   Nyquist frequency: :func:`nyquist_poles`; no mode of a sampled continuous plant gives one)
   are removed from the cut (modal truncation, :func:`drop_modes`) unless the rig-visible
   scores need them, i.e. unless the cut without them misses one of the bounds of step 1
   (validation fit, median or worst-frequency FRD error) that the cut with them meets.  The
   others (complex pairs, which the PRBS may have excited above the sweep) are kept and stated
   in the artefact as unchecked (``unchecked_modes_hz``).  Step 3 never rejects a cut step 2
   admits: it chooses step 2's cut or a smaller one, with fewer or as many states.  On
   zoo-s0-002 every cut from 22 states up and the full ARX(15) realisation carry two real
   poles near -0.89 (5003 Hz, zeta 0.035-0.039, above the 3 kHz sweep); the 24-state cut
   without them loses 0.000 % of validation fit and its worst FRD error moves from 0.212 to
   0.221 (bound 0.330): 22 states.  The first version dropped every unchecked mode; on
   own_spindle_fe under 'auto' it dropped a complex pair at 3991/3999 Hz that the labelled
   truth check shows is a real mode (3993 Hz), and the LQGi then failed its truth check at
   3886 Hz.  Where step 3 dropped poles from the standstill cut, the model at speed is cut to
   the same order and loses its own poles of that kind (nothing at speed checks them either;
   no bound is re-checked there).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import control as ct
import numpy as np

from . import validate as val
from .arx import ARXModel, fit_arx, realise
from .reduce import balanced_truncation_unstable

RULE = "validation_fit_frd_hsv"
#: step 3 of the rule (module docstring): poles at the Nyquist frequency above what the sweep checks are dropped
#: unless the bounds need them; the other modes above it are listed as unchecked
MODE_RULE = "sweep_checked_modes"
#: damping ratio below which a pole above the checked band is a mode the rule drops (the definition of a flexible
#: mode in :func:`ambdesign.identify.validate.flexible_modes_hz` and :mod:`ambdesign.stabilise.drift`)
UNCHECKED_ZETA_MAX = 0.05
#: columns of the score tables (IdentifyArtefact reduction/na_scores and reduction/order_scores)
SCORE_COLUMNS = ("na", "nb", "n_states", "fit_worst_percent", "frd_error_db_median", "lowest_unstable_pole_hz",
                 "admissible", "frd_worst_relative", "states_dropped")  # the last two appended after "admissible"
# (readers index it 6); states_dropped: the states of unchecked modes step 3 removed from the cut (0 in the na table)


@dataclass
class Score:
    """One candidate's rig-visible scores."""

    na: int
    nb: int
    n_states: int
    fit_percent: np.ndarray  # validation fit per output (percent)
    frd_median_db: float
    lowest_unstable_hz: float  # inf when the model has no unstable pole
    frd_worst_rel: float = np.inf  # largest relative matrix error against the sweep over the band
    states_dropped: int = 0  # states of unchecked modes removed by step 3 of the rule before scoring

    @property
    def fit_worst(self) -> float:
        w = float(np.min(self.fit_percent))
        return w if np.isfinite(w) else -np.inf  # a diverging simulation is the worst fit

    def row(self, admissible: bool) -> list[float]:
        """The table row (finite: a fit below -999 %, a diverging simulation, is written as -999;
        no unstable pole as -1)."""
        return [self.na, self.nb, self.n_states, max(self.fit_worst, -999.0), self.frd_median_db,
                self.lowest_unstable_hz if np.isfinite(self.lowest_unstable_hz) else -1.0, float(admissible),
                min(self.frd_worst_rel, 1e300), self.states_dropped]


@dataclass
class Data:
    """The rig-visible data the scores are taken on: the initial controller ``K``, the validation
    record (``excitation`` (N, 4) V, ``y`` (N, 4) um), the sweep FRD ``P`` (F, 4, 4) at ``f_hz``,
    the band of the FRD comparison, the sample period (s) and which sweep points are the
    log-spaced pass's (``log_spaced`` (F,) bool, None: all; the medians are over them,
    :func:`ambdesign.identify.validate.frd_error_db`)."""

    K: ct.StateSpace
    excitation: np.ndarray
    y: np.ndarray
    f_hz: np.ndarray
    P: np.ndarray
    band_hz: tuple
    dt: float
    log_spaced: np.ndarray | None = None

    @property
    def checked_top_hz(self) -> float:
        """The top of what the sweep checks (Hz): its highest frequency.  Above it no rig
        measurement constrains the model (stabilise ranks its designs on the whole sweep; the
        scores here use ``band_hz`` inside it).  At speed the bending modes move (on zoo-s0-002
        the 2201 Hz mode splits to 1972 and 2515 Hz at 695 Hz spin), so the band's top (2500 Hz)
        would cut a mode the sweep holds at standstill."""
        return float(np.max(self.f_hz))


def score(model, na: int, nb: int, d: Data) -> Score:
    """The scores of ``model`` (A, B, C, D) on the validation record and the sweep."""
    with np.errstate(all="ignore"):
        fit = val.closed_loop_fit(model, d.K, d.excitation, d.y, d.dt)
    med, _, _, rel = val.frd_errors(model, d.f_hz, d.P, d.dt, d.band_hz, d.log_spaced)
    uns = val.unstable_poles_hz(model[0], d.dt)
    worst = float(np.max(rel)) if len(rel) else 0.0
    return Score(na, nb, int(model[0].shape[0]), np.nan_to_num(fit, nan=-np.inf), med,
                 float(uns.min()) if len(uns) else np.inf, worst if np.isfinite(worst) else np.inf)


@dataclass
class Bounds:
    """The admissibility bounds of step 1: worst-channel fit >= ``fit_min`` (percent), median
    FRD error <= ``frd_max`` (dB) and (``worst_max`` not None) worst-frequency relative FRD
    error <= ``worst_max``."""

    fit_min: float
    frd_max: float
    worst_max: float | None = None

    def admits(self, s: Score) -> bool:
        return (s.fit_worst >= self.fit_min and s.frd_median_db <= self.frd_max
                and (self.worst_max is None or s.frd_worst_rel <= self.worst_max))


@dataclass
class NaChoice:
    index: int  # into scores
    scores: list
    bounds: Bounds
    admissible: list
    pole_filter_applied: bool


def fit_bound(f_best: float, fit_tol: float, fit_ratio: float | None) -> float:
    """The smallest admissible worst-channel fit (percent) given the best ``f_best``: at most
    ``fit_tol`` points below it and (``fit_ratio`` not None) a validation error 100 - fit at most
    ``fit_ratio`` times the best's."""
    lo = f_best - fit_tol
    return lo if fit_ratio is None else max(lo, 100.0 - fit_ratio * (100.0 - f_best))


def frd_bound(e_best: float, frd_tol: float, frd_ratio: float | None) -> float:
    """The largest admissible median FRD error (dB) given the best ``e_best``: at most ``frd_tol``
    dB above it and (``frd_ratio`` not None) at most ``frd_ratio`` times it."""
    return e_best + frd_tol if frd_ratio is None else min(e_best + frd_tol, frd_ratio * e_best)


def worst_bound(w_best: float, frd_ratio: float | None) -> float | None:
    """The largest admissible worst-frequency relative FRD error given the best ``w_best``:
    ``frd_ratio`` times it (None: no such bound, the rule before the bound was added)."""
    return None if frd_ratio is None or not np.isfinite(w_best) else frd_ratio * w_best


def choose_na(scores: list[Score], f_low_hz: float, fit_tol: float, frd_tol: float,
              fit_ratio: float | None = None, frd_ratio: float | None = None) -> NaChoice:
    """Step 1 of the rule (module docstring) on the candidates' ``scores``."""
    ok_poles = [s.lowest_unstable_hz >= f_low_hz for s in scores]
    pool = [i for i, ok in enumerate(ok_poles) if ok] or list(range(len(scores)))
    f_best = max(scores[i].fit_worst for i in pool)
    f_min = fit_bound(f_best, fit_tol, fit_ratio)
    by_fit = [i for i in pool if scores[i].fit_worst >= f_min]
    e_best = min(scores[i].frd_median_db for i in by_fit)
    w_best = min(scores[i].frd_worst_rel for i in by_fit)
    bounds = Bounds(f_min, frd_bound(e_best, frd_tol, frd_ratio), worst_bound(w_best, frd_ratio))
    adm = [i in pool and bounds.admits(s) for i, s in enumerate(scores)]
    best = min((i for i in range(len(scores)) if adm[i]), key=lambda i: (scores[i].na, scores[i].nb))
    return NaChoice(best, scores, bounds, adm, len(pool) < len(scores))


def hsv_cuts(hsv: np.ndarray, gap_ratio: float) -> list[int]:
    """Numbers k of kept stable states at which sigma_k / sigma_(k+1) >= ``gap_ratio`` (k < len)."""
    hsv = np.asarray(hsv, float)
    with np.errstate(divide="ignore"):
        r = hsv[:-1] / hsv[1:]
    return [k + 1 for k in range(len(r)) if r[k] >= gap_ratio]


def unchecked_modes(A: np.ndarray, dt: float, f_top_hz: float, zeta_max: float = UNCHECKED_ZETA_MAX) -> np.ndarray:
    """Mask of the eigenvalues z of the discrete ``A`` that are modes the sweep cannot check
    (step 3 of the rule): stable (|z| < 1), oscillatory (not on the positive real axis, so a
    negative real z, a mode at the Nyquist frequency, counts), with s = ln(z) / dt above the
    checked band (|s| / 2 pi > ``f_top_hz``) and damping ratio -Re(s) / |s| < ``zeta_max``.  The
    mask is closed under conjugation."""
    z = np.linalg.eigvals(np.asarray(A, float))
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.log(z.astype(complex)) / dt
        zeta = -s.real / np.abs(s)
    osc = ~((np.abs(z.imag) <= 1e-12 * np.maximum(np.abs(z), 1e-300)) & (z.real > 0))
    return (np.abs(z) < 1.0) & osc & (np.abs(s) / (2 * np.pi) > f_top_hz) & (zeta < zeta_max)


def nyquist_poles(A: np.ndarray, dt: float, f_top_hz: float, zeta_max: float = UNCHECKED_ZETA_MAX) -> np.ndarray:
    """Mask of the unchecked modes (:func:`unchecked_modes`) that lie on the negative real axis:
    a real discrete pole z < 0, s = (ln|z| + j pi) / dt, at the Nyquist frequency.  No mode of a
    continuous plant sampled at ``dt`` gives one (exp(lambda dt) is never negative for a real
    lambda, and a complex lambda gives a conjugate pair, a double pole on the axis only exactly
    at Nyquist), so it is a feature of the fit, not of the rotor: these are the poles step 3
    drops.  The complex unchecked modes may be real modes the PRBS excited above the sweep (on
    own_spindle_fe under 'auto', a pair at 3991/3999 Hz that the labelled truth check shows at
    3993 Hz; dropped, the LQGi failed its truth check at 3886 Hz): they are kept and listed."""
    z = np.linalg.eigvals(np.asarray(A, float))
    on_axis = (np.abs(z.imag) <= 1e-12 * np.maximum(np.abs(z), 1e-300)) & (z.real < 0)
    return unchecked_modes(A, dt, f_top_hz, zeta_max) & on_axis


def drop_modes(model, dt: float, f_top_hz: float, zeta_max: float = UNCHECKED_ZETA_MAX):
    """(model without its unchecked poles on the negative real axis, their frequencies
    |s| / 2 pi (Hz, ascending)): modal truncation of the eigenvalues :func:`nyquist_poles` marks.

    The real Schur form of A is ordered (LAPACK DTRSEN through :func:`scipy.linalg.schur`) with
    the kept eigenvalues first, A = Z [[A11, A12], [0, A22]] Z^T, and decoupled by the solution X
    of the Sylvester equation A11 X - X A22 = -A12 (the kept and the dropped spectra are
    disjoint); the kept part is (A11, B1 - X B2, C1, D) with [B1; B2] = Z^T B, [C1, C2] = C Z,
    whose transfer function is the model's minus exactly the dropped modes' partial fractions
    (C2 + C1 X)(zI - A22)^-1 B2.  D is unchanged (a one-sample delay stays one).  No mode marked:
    the model itself."""
    from scipy.linalg import schur, solve_sylvester

    A, B, C, D = (np.asarray(m, float) for m in model)
    if not nyquist_poles(A, dt, f_top_hz, zeta_max).any():
        return (A, B, C, D), np.zeros(0)

    def keep(re, im):  # the same test on one eigenvalue of the Schur form, as DTRSEN's selection
        return bool(im) or not nyquist_poles(np.array([[re]]), dt, f_top_hz, zeta_max)[0]

    T, Z, k = schur(A, output="real", sort=keep)
    if k == A.shape[0]:
        return (A, B, C, D), np.zeros(0)
    z = np.linalg.eigvals(T[k:, k:])  # the dropped eigenvalues as the Schur form holds them
    f = np.sort(np.abs(np.log(z.astype(complex)) / dt) / (2 * np.pi))
    X = solve_sylvester(T[:k, :k], -T[k:, k:], -T[:k, k:])
    Bs, Cs = Z.T @ B, C @ Z
    return (T[:k, :k], Bs[:k] - X @ Bs[k:], Cs[:, :k], D), f


@dataclass
class ModeFilter:
    """Step 3 of the rule as :func:`ambdesign.identify.model.reduced` applies it to a cut:
    modes above ``f_top_hz`` with damping below ``zeta_max`` are dropped (sample period ``dt``)."""

    f_top_hz: float
    zeta_max: float
    dt: float

    def apply(self, model):
        return drop_modes(model, self.dt, self.f_top_hz, self.zeta_max)


@dataclass
class OrderChoice:
    order: int  # states of the design model (the full realisation's when no cut qualifies)
    hsv: np.ndarray  # Hankel singular values of the stable part of the full realisation
    n_unstable: int
    cuts: list  # the stable states kept at each HSV gap
    scores: list = field(default_factory=list)  # one Score per cut tried, in order
    admissible: list = field(default_factory=list)
    mode_filter: ModeFilter | None = None  # step 3: the chosen cut's unchecked modes dropped (None: none dropped)
    dropped_hz: np.ndarray = field(default_factory=lambda: np.zeros(0))  # the Nyquist poles step 3 dropped from the cut
    unchecked_kept_hz: np.ndarray = field(default_factory=lambda: np.zeros(0))  # unchecked modes left in the model
    f_top_hz: float = np.inf  # the top of the band the sweep checks


def _checked_cut(m, na: int, nb: int, d: Data, bounds: Bounds, zeta_max: float | None):
    """(score, dropped Hz, kept unchecked Hz) of the cut ``m`` under step 3 of the rule: its
    unchecked poles on the negative real axis (:func:`nyquist_poles`) dropped when the cut
    without them still meets ``bounds`` (the validation fit and both FRD bounds), else the cut
    scored as it is; the unchecked modes left in the model are listed as kept (``zeta_max``
    None: step 3 off, the cut scored as it is).  So step 3 never rejects a cut
    that step 2 admits: it chooses the cut step 2 chooses or a smaller one (where dropping the
    modes makes an earlier cut admissible)."""
    if zeta_max is None:
        return score(m, na, nb, d), np.zeros(0), np.zeros(0)
    md, f = drop_modes(m, d.dt, d.checked_top_hz, zeta_max)
    if len(f):
        sd = score(md, na, nb, d)
        sd.states_dropped = int(m[0].shape[0] - md[0].shape[0])
        if bounds.admits(sd):  # neither the validation record nor the sweep inside its band needs them
            return sd, f, _unchecked_hz(md[0], d, zeta_max)
    return score(m, na, nb, d), np.zeros(0), _unchecked_hz(m[0], d, zeta_max)


def _unchecked_hz(A: np.ndarray, d: Data, zeta_max: float) -> np.ndarray:
    """|s| / 2 pi (Hz, ascending, one per eigenvalue) of the unchecked modes of ``A``."""
    z = np.linalg.eigvals(A)[unchecked_modes(A, d.dt, d.checked_top_hz, zeta_max)]
    return np.sort(np.abs(np.log(z.astype(complex)) / d.dt) / (2 * np.pi))


def choose_order(full, na: int, nb: int, d: Data, bounds: Bounds, gap_ratio: float,
                 zeta_max: float | None = UNCHECKED_ZETA_MAX) -> OrderChoice:
    """Steps 2 and 3 of the rule: the smallest HSV-gap cut of ``full`` (A, B, C, D) whose
    truncated model meets ``bounds``, less the modes above the checked band that it meets them
    without (step 3, :func:`_checked_cut`; ``zeta_max`` None: step 3 off); the cuts are tried in
    increasing order and scoring stops at the first that passes."""
    A = full[0]
    n = A.shape[0]
    n_uns = int(np.sum(np.abs(np.linalg.eigvals(A)) >= 1.0))
    hsv = balanced_truncation_unstable(*full, n - 1)[4] if n - 1 >= n_uns else np.zeros(0)
    cuts = [k for k in hsv_cuts(hsv, gap_ratio) if hsv[k - 1] > 1e-12 * hsv[0]]  # not beyond a minimal order
    oc = OrderChoice(n, hsv, n_uns, cuts, f_top_hz=d.checked_top_hz)
    for k in cuts:
        m = balanced_truncation_unstable(*full, n_uns + k)[:4]
        s, dropped, kept = _checked_cut(m, na, nb, d, bounds, zeta_max)
        oc.scores.append(s)  # n_states: SLICOT stops at a minimal realisation's order (less the states dropped)
        oc.admissible.append(bounds.admits(s))
        if oc.admissible[-1]:
            oc.order = s.n_states + s.states_dropped
            oc.dropped_hz, oc.unchecked_kept_hz = dropped, kept
            break
    else:  # no cut qualifies: the full realisation, under step 3 as well
        if zeta_max is not None and nyquist_poles(A, d.dt, d.checked_top_hz, zeta_max).any():
            s, oc.dropped_hz, oc.unchecked_kept_hz = _checked_cut(full, na, nb, d, bounds, zeta_max)
            oc.scores.append(s)
            oc.admissible.append(bounds.admits(s))
    if len(oc.dropped_hz):
        oc.mode_filter = ModeFilter(d.checked_top_hz, zeta_max, d.dt)
    return oc


#: the largest condition number of the column-scaled regressor at which :func:`nested_fits` solves
#: by the Gram matrix; above it, by a QR of the regressor (the normal equations lose about
#: eps cond^2 in relative accuracy: 2e-6 at 1e5; the bench's record has 1.8e3, 1e-10 measured)
GRAM_COND_MAX = 1e5


def _triangular_factor(Z: np.ndarray, nc: int) -> tuple[np.ndarray, str]:
    """(R, method): an upper-triangular R with R^T R = Z^T Z (the R of a QR of ``Z`` up to the
    signs of its rows), from the Cholesky factor of the Gram matrix Z^T Z (one BLAS-3 product,
    about an eighth of the QR's cost on the bench's 60000 x 244 regressor) when the leading
    ``nc`` columns are conditioned well enough (:data:`GRAM_COND_MAX`), else from the QR."""
    from scipy.linalg import LinAlgError, cholesky

    try:
        R = cholesky(Z.T @ Z, lower=False, check_finite=False)
        if np.all(np.isfinite(R)) and np.linalg.cond(R[:nc, :nc]) <= GRAM_COND_MAX:
            return R, "gram"
    except LinAlgError:  # the Gram matrix is not numerically positive definite (an exact fit)
        pass
    return np.linalg.qr(Z, mode="r"), "qr"


def nested_fits(u: np.ndarray, y: np.ndarray, nk: int, cands) -> dict[int, ARXModel]:
    """ARX(a, a, nk) least-squares fits for every a in ``cands`` from one triangular factor.

    The regressor of the largest candidate is built with its columns interleaved by lag,
    [-y(t-1), u(t-nk), -y(t-2), u(t-nk-1), ...], so the regressor of ARX(a, a, nk) is its leading
    (p + m) a columns and its least-squares solution is the triangular solve of the leading block
    of R, R^T R = [Phi | Y]^T [Phi | Y] (order-recursive least squares; R from the Cholesky
    factor of that Gram matrix or from a QR, :func:`_triangular_factor`).  All candidates use the
    rows of the largest (t0 = max(a_max, nk + a_max - 1)): a_max - a fewer equations than
    :func:`ambdesign.identify.arx.fit_arx` uses for ARX(a, a, nk), which the selection refits.
    ``residual_std`` is the RMS of each output's residual."""
    from scipy.linalg import solve_triangular

    N, p = y.shape
    m = u.shape[1]
    L = max(cands)
    t0 = max(L, nk + L - 1)
    nc = (p + m) * L
    Z = np.empty((N - t0, nc + p))  # [Phi | Y], Phi's columns scaled to unit RMS in place
    for j in range(L):
        c = (p + m) * j
        Z[:, c:c + p] = -y[t0 - 1 - j: N - 1 - j]
        Z[:, c + p:c + p + m] = u[t0 - nk - j: N - nk - j]
    Z[:, nc:] = y[t0:]
    sc = np.maximum(np.sqrt(np.mean(Z[:, :nc] ** 2, axis=0)), 1e-300)
    Z[:, :nc] /= sc
    R, _ = _triangular_factor(Z, nc)
    out = {}
    for a in cands:
        k = (p + m) * a
        th = solve_triangular(R[:k, :k], R[:k, nc:]) / sc[:k, None]
        A = [th[(p + m) * j:(p + m) * j + p].T for j in range(a)]
        B = [th[(p + m) * j + p:(p + m) * (j + 1)].T for j in range(a)]
        res = np.sqrt(np.sum(R[k:, nc:] ** 2, axis=0) / (N - t0))
        out[a] = ARXModel(A=A, B=B, nk=nk, residual_std=res)
    return out


@dataclass
class Selection:
    """What the rule chose, and every candidate's scores (the tables of the identify artefact)."""

    rule: str
    na: int
    nb: int
    order: int | None  # None: the full realisation
    arx: ARXModel
    full: tuple
    na_choice: NaChoice | None
    order_choice: OrderChoice | None
    bounds: Bounds | None = None  # the admissibility bounds the rule applied (None: explicit values)
    delay_choice: object = None  # reduce.DelayChoice of the model's reduction (ambdesign.identify.model.reduced_with_choice)

    @property
    def mode_filter(self) -> ModeFilter | None:
        """Step 3's filter on the cut (None: no mode dropped; :func:`ambdesign.identify.model.reduced`)."""
        return None if self.order_choice is None else self.order_choice.mode_filter

    def na_table(self) -> np.ndarray:
        c = self.na_choice
        return np.array([s.row(a) for s, a in zip(c.scores, c.admissible)]) if c else np.zeros((0, len(SCORE_COLUMNS)))

    def order_table(self) -> np.ndarray:
        c = self.order_choice
        return np.array([s.row(a) for s, a in zip(c.scores, c.admissible)]) if c else np.zeros((0, len(SCORE_COLUMNS)))


@dataclass
class NaStep:
    """Step 1's outcome (:func:`choose_na_step`): the chosen (na, nb), the choice record (None:
    one candidate), the candidates' scores, and the candidate's fit and realisation (from
    :func:`nested_fits` when ``nested``: :func:`finish_selection` refits it)."""

    na: int
    nb: int
    na_choice: NaChoice | None
    scores: list
    arx: ARXModel
    full: tuple
    nested: bool


def choose_na_step(u: np.ndarray, y: np.ndarray, nk: int, na_candidates, nb, order, d: Data, fit_tol: float,
                   frd_tol: float, fit_ratio: float | None = None, frd_ratio: float | None = None) -> NaStep:
    """Step 1 of the rule for :func:`select_orders` (same arguments): every candidate fitted and
    scored, and na chosen (one candidate: that na)."""
    cands = sorted(set(int(a) for a in na_candidates))
    fits, scores = [], []
    nested = nested_fits(u, y, nk, cands) if nb == "auto" and len(cands) > 1 else None
    for na in cands:
        nb_ = na if nb == "auto" else int(nb)
        arx = nested[na] if nested else fit_arx(u, y, na, nb_, nk)
        full = realise(arx)
        fits.append((arx, full))
        scores.append(score(full, na, nb_, d) if len(cands) > 1 or order == "auto" else None)
    if len(cands) > 1:
        nc = choose_na(scores, d.band_hz[0], fit_tol, frd_tol, fit_ratio, frd_ratio)
        i = nc.index
    else:
        nc, i = None, 0
    arx, full = fits[i]
    return NaStep(arx.na, arx.nb, nc, scores, arx, full, nested is not None)


def finish_selection(step: NaStep, u: np.ndarray, y: np.ndarray, nk: int, order, d: Data, fit_tol: float,
                     frd_tol: float, gap_ratio: float, fit_ratio: float | None = None,
                     frd_ratio: float | None = None, zeta_max: float | None = UNCHECKED_ZETA_MAX) -> Selection:
    """Steps 2 and 3 of the rule for :func:`select_orders` after :func:`choose_na_step`: the
    chosen na refitted on its own rows where it came from the nested fits (exactly the model an
    explicit na gives), and the reduced order chosen (``zeta_max``: :func:`choose_order`)."""
    nc, scores, arx, full = step.na_choice, step.scores, step.arx, step.full
    na_, nb_ = step.na, step.nb
    if step.nested:  # the chosen na refitted on its own rows: exactly the model an explicit na gives
        arx = fit_arx(u, y, na_, nb_, nk)
        full = realise(arx)
    if order != "auto":
        return Selection(RULE if nc else "recipe", na_, nb_, order, arx, full, nc, None, nc.bounds if nc else None)
    bounds = nc.bounds if nc else Bounds(fit_bound(scores[0].fit_worst, fit_tol, fit_ratio),
                                         frd_bound(scores[0].frd_median_db, frd_tol, frd_ratio),
                                         worst_bound(scores[0].frd_worst_rel, frd_ratio))
    oc = choose_order(full, na_, nb_, d, bounds, gap_ratio, zeta_max)
    return Selection(RULE, na_, nb_, oc.order if oc.order < full[0].shape[0] else None, arx, full, nc, oc, bounds)


def select_orders(u: np.ndarray, y: np.ndarray, nk: int, na_candidates, nb, order, d: Data,
                  fit_tol: float, frd_tol: float, gap_ratio: float, fit_ratio: float | None = None,
                  frd_ratio: float | None = None, zeta_max: float | None = UNCHECKED_ZETA_MAX) -> Selection:
    """Choose na (from ``na_candidates``; one candidate: that na) and the reduced order
    (``order`` "auto", an int, or None for the full realisation) by the rule of the module
    docstring, on the identification record ``u`` (N, 4) V, ``y`` (N, 4) um and the data ``d``.

    ``nb`` is an int or "auto" (nb = na; the candidates are then scored on :func:`nested_fits`).
    The model returned is :func:`fit_arx`'s for the chosen orders, exactly what an explicit na
    gives.  ``fit_ratio`` and ``frd_ratio`` (None: no such bound) are the error ratios of step 1;
    ``zeta_max`` the damping below which step 3 drops a mode above the checked band (None: step 3
    off).  The steps are :func:`choose_na_step` and :func:`finish_selection`.
    """
    step = choose_na_step(u, y, nk, na_candidates, nb, order, d, fit_tol, frd_tol, fit_ratio, frd_ratio)
    return finish_selection(step, u, y, nk, order, d, fit_tol, frd_tol, gap_ratio, fit_ratio, frd_ratio, zeta_max)
