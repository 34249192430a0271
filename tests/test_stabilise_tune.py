"""The fixed-structure tuning of the LQGi gains (issue 14 §1) against independent references:
its gradients against central finite differences, its optimum on a small SISO plant against a
brute-force grid over the same three gains, the stability of the returned gains with
python-control's closed loop, and never a worse score than its start."""

import control as ct
import numpy as np
import pytest

from ambdesign.lti import freqresp
from ambdesign.recipe import LQGiSearch
from ambdesign.stabilise import search as S
from ambdesign.stabilise import tune as T
from ambdesign.stabilise.lqgi import LQGi, design_lqgi

DT = 1e-4


def _small_mimo(seed=0):
    rng = np.random.default_rng(seed)
    n, m, p = 4, 2, 2
    A = np.diag([1.002, 0.99, 0.95, 0.9]) + 0.01 * rng.standard_normal((n, n))
    B = 0.1 * rng.standard_normal((n, m))
    C = rng.standard_normal((p, n))
    return rng, A, B, C


def _flat(L):
    return np.r_[L.K0.ravel(), L.Ki.ravel(), L.L0.ravel()]


def _unflat(x, L):
    a, b = L.K0.size, L.K0.size + L.Ki.size
    return LQGi(x[:a].reshape(L.K0.shape), x[a:b].reshape(L.Ki.shape), x[b:].reshape(L.L0.shape), L.A, L.B, L.C, DT)


def test_gradients_against_finite_differences():
    """Per-axis sensitivity (dB), Nyquist phase (deg), closed-loop eigenvalue moduli, the
    controller's largest singular value (dB) and the largest singular value of S (dB, the MIMO
    rule's cap): the analytic gradients in (K_0, K_i, L_0) against central differences."""
    rng, A, B, C = _small_mimo()
    L = design_lqgi(A, B, C, DT, q_y=1, q_i=1e-3, r_u=10, w_u=1, v_y=1)
    Pm = (A + 1e-3 * rng.standard_normal(A.shape), B, C, np.zeros((2, 2)))
    f = np.array([3.0, 50.0, 400.0])
    z = np.exp(2j * np.pi * f * DT)
    P1, P2 = freqresp(Pm, f, DT), freqresp((A, B, C, np.zeros((2, 2))), f, DT)
    axis = np.array([0, 1, 0])

    def figs(Lx, grad):
        M = T.controller_matrices(Lx)
        return [T.axis_db_points(*M, P1, z, axis, grad), T.nyquist_points(*M, P1, P2, z, grad),
                T.eig_moduli(*M, Pm, 3, grad), T.gain_db_points(*M, z, grad), T.sv_db_points(*M, P1, z, grad)]

    G = np.vstack([np.hstack([b.reshape(b.shape[0], -1) for b in T.chain_rule(L, *g)]) for _, g in figs(L, True)])
    x0, h = _flat(L), 1e-6
    val = lambda x: np.concatenate([v for v, _ in figs(_unflat(x, L), False)])  # noqa: E731
    F = np.array([(val(x0 + h * e) - val(x0 - h * e)) / (2 * h) for e in np.eye(len(x0))]).T
    scale = np.abs(F).max(axis=1, keepdims=True)
    assert np.all(np.abs(F - G) <= 1e-6 * scale)


@pytest.fixture(scope="module")
def siso():
    """P(z) = b / (z - a) with an unstable pole at 30 Hz (a negative-stiffness bearing axis); the
    FRD is the model (Nyquist consistency 0); one design model; bandwidth goal 20 Hz."""
    a = np.exp(2 * np.pi * 30 * DT)
    A, B, C, D = np.array([[a]]), np.array([[0.05]]), np.array([[1.0]]), np.zeros((1, 1))
    f_frd = np.geomspace(5, 0.499 / DT, 60)  # to the top of the dense grid: no unconfirmed band
    ds = S.DesignSet((A, B, C, D), DT, f_frd, freqresp((A, B, C, D), f_frd, DT), 0.0, 45.0)
    L = design_lqgi(A, B, C, DT, q_y=1.0, q_i=1e-3, r_u=1e2, w_u=1.0, v_y=1.0, w_state=1e-6)
    return ds, L, 20.0


def _brute_force(ds, L, bw_min, rho_cap, n=25):
    """The score of :func:`S.score_lqgi` for every (K_0, K_i, L_0) of a log grid around the start
    (factors 0.1-10, 0.01-100, 0.1-100), written out for the first-order plant: closed loop
    [x, x_hat, x_i], K(z) in closed form; loops with a radius above ``rho_cap`` excluded."""
    a, b, c = L.A[0, 0], L.B[0, 0], L.C[0, 0]
    g = np.meshgrid(L.K0[0, 0] * np.geomspace(0.1, 10, n), L.Ki[0, 0] * np.geomspace(0.01, 100, n),
                    L.L0[0, 0] * np.geomspace(0.1, 100, n), indexing="ij")
    k0, ki, lo = (v.ravel() for v in g)
    Acl = np.zeros((len(k0), 3, 3))
    Acl[:, 0, 0], Acl[:, 0, 1], Acl[:, 0, 2] = a, -b * k0, -b * ki
    Acl[:, 1, 0], Acl[:, 1, 1], Acl[:, 1, 2] = lo * c, a - b * k0 - lo * c, -b * ki
    Acl[:, 2, 0], Acl[:, 2, 2] = -c, 1.0
    ok = np.abs(np.linalg.eigvals(Acl)).max(axis=1) <= rho_cap
    k0, ki, lo = k0[ok], ki[ok], lo[ok]

    def mag(f):
        z = np.exp(2j * np.pi * f * DT)[None]
        x2 = 1 / (z - 1)
        x1 = (-lo[:, None] - b * ki[:, None] * x2) / (z - (a - b * k0[:, None] - lo[:, None] * c))
        K = -k0[:, None] * x1 - ki[:, None] * x2
        return np.abs(1 / (1 + b * c / (z - a) * K))

    def bw(d, f):
        above = d > 1 / np.sqrt(2)
        return np.where(above.any(axis=1), f[np.argmax(above, axis=1)], f[-1])

    d1, d2 = mag(ds.f_dense), mag(ds.f_frd)
    score = 20 * np.log10(np.maximum(d1.max(axis=1), d2.max(axis=1))) + 2 * np.maximum(
        0, bw_min - np.minimum(bw(d1, ds.f_dense), bw(d2, ds.f_frd)))
    i = np.argmin(score)
    return score[i], LQGi(np.array([[k0[i]]]), np.array([[ki[i]]]), np.array([[lo[i]]]), L.A, L.B, L.C, DT)


def test_siso_optimum_against_a_brute_force_grid(siso):
    ds, L, bw = siso

    def score(Lx):
        r = S.score_lqgi(Lx, np.zeros(8), ds, bw)
        return r.feasible, r.score

    tr = T.tune_gains(L, ds, bw, score, 40)
    M = T.controller_matrices(L)
    cap = min(max(T.eig_moduli(*M, ds.model, 1, grad=False)[0][0], 1 - 1e-3), 1 - 1e-6)
    best, Lb = _brute_force(ds, L, bw, cap)
    assert score(Lb)[1] == pytest.approx(best, abs=1e-9)  # the brute force is the stage's score
    assert best < tr.score_start - 10  # the grid holds far better gains than the start ...
    assert tr.score <= best + 0.05  # ... and the tuning finds at least as good ones
    assert score(tr.lqgi) == (True, pytest.approx(tr.score, abs=1e-12))
    # closed-loop stability of the returned gains, by python-control's interconnection
    poles = ct.feedback(ct.ss(*ds.model, DT), tr.lqgi.controller).poles()
    assert np.abs(poles).max() < 1


def test_unconfirmed_band_is_where_the_frd_contradicts_the_model_or_ends(siso):
    """The FRD is the model: no band.  The FRD a third of the model above 1 kHz (relative error 2): the
    dense points whose nearest sweep point (in log frequency) is above 1 kHz.  The sweep cut at
    2 kHz: the dense points above it too."""
    ds, L, bw = siso
    assert len(T.unconfirmed_band(ds)) == 0
    P = ds.P_frd.copy()
    P[ds.f_frd > 1000] /= 3  # the model 3 x the FRD: relative error 2
    ds2 = S.DesignSet(ds.model, DT, ds.f_frd, P, 0.0, 45.0, f_dense=ds.f_dense)
    near = ds.f_frd[np.abs(np.log(ds.f_dense)[:, None] - np.log(ds.f_frd)[None]).argmin(axis=1)]
    np.testing.assert_array_equal(T.unconfirmed_band(ds2), np.nonzero(near > 1000)[0])
    keep = ds.f_frd <= 2000
    ds3 = S.DesignSet(ds.model, DT, ds.f_frd[keep], ds.P_frd[keep], 0.0, 45.0, f_dense=ds.f_dense)
    np.testing.assert_array_equal(T.unconfirmed_band(ds3), np.nonzero(ds.f_dense > ds.f_frd[keep].max())[0])


def test_never_worse_than_the_start(siso):
    """An exact score that rejects every move: the start is returned, bit for bit."""
    ds, L, bw = siso
    s0 = S.score_lqgi(L, np.zeros(8), ds, bw).score

    def score(Lx):
        same = all(np.array_equal(a, b) for a, b in zip((Lx.K0, Lx.Ki, Lx.L0), (L.K0, L.Ki, L.L0)))
        return True, s0 if same else s0 + 1.0

    tr = T.tune_gains(L, ds, bw, score, 10)
    assert tr.accepted == 0 and tr.score == s0
    assert all(np.array_equal(a, b) for a, b in zip((tr.lqgi.K0, tr.lqgi.Ki, tr.lqgi.L0), (L.K0, L.Ki, L.L0)))


@pytest.fixture(scope="module")
def ds(stage_chain):
    from ambdesign.artefacts import IdentifyArtefact, sweep_frd

    ident = IdentifyArtefact.read(stage_chain("identify")[1] / "identify.h5")
    m = ident.model
    return S.DesignSet((m.A, m.B, m.C, m.D), m.dt, *sweep_frd(ident.frd), 0.1, 45.0)


def test_search_tunes_only_above_the_target_and_never_worse(ds):
    """On the small chain's model: a target the weight search meets leaves its design as it was
    (bit for bit); an unreachable target runs the tuning, whose design is stable on every design
    model (python-control) and scores no worse than the weight search's."""
    spec = LQGiSearch(n_random=12, n_polish=1, polish_evals=10, gain_tuning_steps=4)
    plain, _ = S.search(ds, spec.model_copy(update={"gain_tuning_steps": 0}), 16.0, target_db=-1e3)
    met, _ = S.search(ds, spec, 16.0, target_db=1e3)
    assert met.rule == "weights" and met.tuning is None
    np.testing.assert_array_equal(met.lqgi.K0, plain.lqgi.K0)
    assert met.score == plain.score
    tuned, _ = S.search(ds, spec, 16.0, target_db=-1e3)
    assert tuned.tuning is not None and tuned.tuning.weight_search_score == pytest.approx(plain.score, abs=1e-9)
    assert tuned.score <= plain.score + 1e-9  # (the modal and the LU-solved figures agree to 1e-11)
    assert tuned.rule == ("gain_tuning" if tuned.tuning.accepted else "weights")
    for P in ds.models:
        assert np.abs(ct.feedback(ct.ss(*P, ds.dt), tuned.lqgi.controller).poles()).max() < 1
    again = S.score_lqgi(tuned.lqgi, tuned.lg, ds, 16.0)
    assert again.score == pytest.approx(tuned.score, abs=1e-9)


def test_gain_tuning_steps_is_bounded():
    from pydantic import ValidationError

    with pytest.raises(ValidationError, match="gain_tuning_steps"):
        LQGiSearch(gain_tuning_steps=-1)


def test_union_resolvents_give_each_group_its_own_bits(ds):
    """The local problem solves the controller's resolvents once on the union of its constraint
    points; each group's values and gradients are those of its own solve, bit for bit (so the
    SLSQP steps, the tuned gains and the design are unchanged)."""
    best, _ = S.search(ds, LQGiSearch(n_random=12, n_polish=0, gain_tuning_steps=0), 16.0)
    assert best.feasible
    L = best.lqgi
    prob = T._Local(L, ds, 16.0, rho_cap=1 - 1e-6)
    prob.select(L, best.score)
    assert len(prob.z_union) < sum(len(g[2]) for g in prob.groups)  # the groups share points
    x = np.random.default_rng(3).standard_normal(prob.d) * 0.01
    M = T.controller_matrices(prob.gains(x))
    Rb, cR = T.resolvents(*M, prob.z_union)
    for (kind, P, z, ax, _), r in zip(prob.groups, prob.rows):
        np.testing.assert_array_equal(prob.z_union[r], z)
        if kind == "gain":
            own, union = T.gain_db_points(*M, z), T.gain_db_points(*M, z, res=(Rb[r], cR[r]))
        else:
            own, union = T.axis_db_points(*M, P, z, ax), T.axis_db_points(*M, P, z, ax, res=(Rb[r], cR[r]))
        np.testing.assert_array_equal(own[0], union[0])
        for a, b in zip(own[1], union[1]):
            np.testing.assert_array_equal(a, b)
