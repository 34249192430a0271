"""The thesis's target-fault estimator, the UIO on each virtual plant with the lambda
normalisation (eqs. 3.27-3.34), as a recipe choice (issue 18): on a plant built so that it
exists (tests/minphase_plant.py) its G_i (3.33) and lambda_i are checked against independent
computations, a brute-force simulation of the faults gives the faults back with the nuisance
blocked, and ``auto`` / ``virtual_uio`` / ``h2_fixed_lag`` choose as documented; on the
non-minimum-phase twin ``virtual_uio`` is refused."""

import control as ct
import numpy as np
import pytest
import scipy.signal as sig

from ambdesign.detect import bank as bk
from ambdesign.detect.estimator import EstimatorUnavailable, error_variance, fixed_lag_estimator
from ambdesign.detect.gtdf import G_i_closed_form, design_gtdf
from ambdesign.recipe import DetectSpec
from minphase_plant import DT, plant

GTDF = dict(gamma=1e-5, Q=1e-6, V=0.7, N=1e-6)  # the recipe defaults


def spec(**estimator):
    return DetectSpec.model_validate({"estimator": estimator})


@pytest.fixture(scope="module")
def mp():
    return plant()


@pytest.fixture(scope="module")
def bank_auto(mp):
    return bk.design_bank(*mp, DT, spec())


def test_target_paths_are_minimum_phase_and_the_uio_exists(mp):
    A, B, C = mp
    for i in range(4):
        zeros = ct.ss(A, B[:, [i]], C, np.zeros((4, 1)), DT).zeros()  # the SIMO path f_i -> y: no common zero
        assert len(zeros) == 0 or np.abs(zeros).max() < 1
        g = design_gtdf(A, B, C, i, **GTDF)
        assert g.existence.exists and g.existence.shift == 0, g.existence.reason()
        # the virtual plant's own zeros (those of f_i -> r_i = H_i C e) are the undetectable-mode
        # candidates of (3.30): all inside the unit circle here
        vz = ct.ss(g.A - g.L @ g.C, g.B[:, [i]], g.H @ g.C, np.zeros((4, 1)), DT).zeros()
        assert len(vz) == 0 or np.abs(vz).max() < 1


def test_G_i_and_lambda_against_independent_computations(mp):
    """G_i of (3.33), three ways: the closed form, python-control's frequency response of the
    series (virtual plant -> UIO) state space, and the exact-inverse property of a UIO:
    f_hat(t - 1) = f for any f, so G_i(z) = z^-1 at every z.  lambda_i (3.34) = 1 / G_i(1)."""
    A, B, C = mp
    w = np.array([1e-4, 0.01, 0.3, 1.2, 2.5])  # rad/sample
    z = np.exp(1j * w)
    for i in range(4):
        g = design_gtdf(A, B, C, i, **GTDF)
        G = g.G_i(DT)
        h = ct.frequency_response(G, w / DT).complex
        closed = G_i_closed_form(g, z)
        np.testing.assert_allclose(closed, np.ravel(h), rtol=1e-6)
        np.testing.assert_allclose(closed, 1 / z, rtol=1e-6)
        # the series realisation has gains ~1e6 that cancel: its DC gain agrees to ~5e-9
        assert g.lam == pytest.approx(1 / float(np.real(ct.dcgain(G))), rel=1e-7)
        assert g.lam == pytest.approx(1.0, abs=1e-6)


def test_auto_chooses_the_virtual_uio_and_records_why(bank_auto):
    for e in bank_auto.estimators:
        assert e.kind == "virtual_uio" and "(3.30) holds" in e.reason and e.reason.startswith("auto")
        assert np.max(np.abs(np.linalg.eigvals(e.sys.A))) < 1


def _simulate(A, B, C, F):
    _, y, _ = sig.dlsim((A, B, C, np.zeros((4, 4)), DT), F)
    return y


def test_brute_force_fault_estimates_converge_with_the_nuisance_blocked(mp, bank_auto):
    """Four faults at once on the plant (dlsim), the bank's estimators (as written to detect.h5:
    [u, y] -> f_hat_i(t - d), balanced-truncated) on u = 0 and y: each estimate converges to its
    own fault, delayed by d; with the target fault absent it stays at zero (nuisance blocked)."""
    A, B, C = mp
    n = 6000
    t = np.arange(n) * DT
    F = np.column_stack([np.sin(2 * np.pi * 13 * t), 0.5 * np.sin(2 * np.pi * 7 * t + 1),
                         0.7 * np.sign(np.sin(2 * np.pi * 29 * t)), 0.3 * np.sin(2 * np.pi * 3 * t) ** 3])
    y = _simulate(A, B, C, F)
    d = bank_auto.estimators[0].delay
    tail = slice(n // 2, None)
    for i, e in enumerate(bank_auto.estimators):
        s = e.sys
        _, fh, _ = sig.dlsim((s.A, s.B, s.C, s.D, DT), np.hstack([np.zeros((n, 4)), y]))
        ref = np.r_[np.zeros(d), F[:-d, i]]
        err = fh[tail, 0] - ref[tail]
        assert np.sqrt(np.mean(err**2)) < 2e-3 * np.sqrt(np.mean(ref[tail] ** 2)), i
        F0 = F.copy()
        F0[:, i] = 0.0
        _, fn, _ = sig.dlsim((s.A, s.B, s.C, s.D, DT), np.hstack([np.zeros((n, 4)), _simulate(A, B, C, F0)]))
        assert np.abs(fn[tail, 0]).max() < 2e-3 * np.abs(F0).max(), i


def test_printed_estimator_is_exact_before_reduction(mp):
    """The unreduced printed estimator (3.31)/(3.34) of one filter: lambda f_hat(t - 1) = f(t - 1)
    to round-off on a fault the filter was not designed for (a random sequence)."""
    A, B, C = mp
    g = design_gtdf(A, B, C, 2, **GTDF)
    n = 3000
    F = np.zeros((n, 4))
    F[:, 2] = np.random.default_rng(0).standard_normal(n)
    F[:, 0] = np.random.default_rng(1).standard_normal(n)  # a nuisance fault at the same time
    y = _simulate(A, B, C, F)
    e = g.estimator(DT)
    _, fh, _ = sig.dlsim((e.A, e.B, e.C, e.D, DT), np.hstack([np.zeros((n, 4)), y]))
    np.testing.assert_allclose(fh[10:, 0], F[9:-1, 2], atol=1e-6)


def test_h2_is_optimal_under_its_own_model_and_the_uio_pays_in_noise(mp, bank_auto):
    """error_variance rates any estimator under the H2 model: for the fixed-lag smoother it
    equals the smoother's own Riccati error variance, and the exact inverse (the UIO) is worse
    under noise (H2 optimality)."""
    A, B, C = mp
    h2 = bk.design_bank(A, B, C, DT, spec(kind="h2_fixed_lag"))
    for i, (eu, eh) in enumerate(zip(bank_auto.estimators, h2.estimators)):
        assert eh.kind == "h2_fixed_lag" and eh.reason.startswith("recipe: h2_fixed_lag")
        g = h2.filters[i]
        kw = dict(delay=20, bandwidth_hz=100.0, rho_n=1.0, rho_w=5.0)
        F, U, err = fixed_lag_estimator(g.A - g.L @ g.C, B[:, [i]], np.delete(B, i, axis=1), g.L, g.H, C, DT, **kw)
        ev = error_variance(F, g.A - g.L @ g.C, B[:, [i]], np.delete(B, i, axis=1), g.L, U, C, DT, **kw)
        assert ev == pytest.approx(err, rel=1e-7)
        assert eh.h2_error == pytest.approx(err, rel=1e-9)
        assert eu.h2_error > eh.h2_error


def test_explicit_virtual_uio_and_its_refusal_on_a_non_minimum_phase_plant():
    A, B, C = plant(tau=-2e-3)  # zeros at s = +1/tau: the target paths are non-minimum phase
    with pytest.raises(EstimatorUnavailable, match="not detectable"):
        bk.design_bank(A, B, C, DT, spec(kind="virtual_uio"))
    b = bk.design_bank(A, B, C, DT, spec())
    assert all(e.kind == "h2_fixed_lag" and "undetectable" in e.reason for e in b.estimators)


def test_virtual_uio_lag_must_fit_the_bank_lag(mp):
    b = bk.design_bank(*mp, DT, spec(kind="auto", delay_samples=0))  # the UIO gives f(t - 1) at best
    assert all(e.kind == "h2_fixed_lag" and "later than" in e.reason for e in b.estimators)
    with pytest.raises(EstimatorUnavailable, match="later than"):
        bk.design_bank(*mp, DT, spec(kind="virtual_uio", delay_samples=0))


def test_plant_files_are_current(tmp_path):
    """recipes/examples/minphase_*.npz are what tests/minphase_plant.py writes (to 1e-13 relative:
    the script's matrix exponential and products round differently on another CPU's BLAS kernels,
    measured 4e-16 between two machines; a changed script changes them by far more)."""
    from pathlib import Path

    from minphase_plant import write_files

    write_files(tmp_path)
    shipped = Path(__file__).resolve().parents[1] / "recipes" / "examples"
    for name in ("minphase_plant.npz", "minphase_controller.npz"):
        a, b = np.load(tmp_path / name), np.load(shipped / name)
        assert sorted(a.files) == sorted(b.files)
        for k in a.files:
            np.testing.assert_allclose(a[k], b[k], rtol=1e-13, atol=0)


@pytest.mark.slow  # the whole chain of recipes/minphase_file.yaml (~40 s CPU): `make test-slow` and CI
def test_the_recipe_reaches_the_virtual_uio(tmp_path):
    import json
    from pathlib import Path

    from typer.testing import CliRunner

    from ambdesign.artefacts import DetectArtefact
    from ambdesign.cli import app

    recipe = Path(__file__).resolve().parents[1] / "recipes" / "minphase_file.yaml"
    r = CliRunner().invoke(app, ["--quiet", "run", str(recipe), "--out", str(tmp_path)])
    assert r.exit_code == 0, r.output
    m = DetectArtefact.read(tmp_path / "detect.h5").metrics
    assert m["estimator_kind"] == ", ".join(["virtual_uio"] * 4)
    assert m["virtual_uio_lambda"] == pytest.approx([1.0] * 4, abs=1e-6)
    rep = json.loads((tmp_path / "verify.json").read_text())["scenarios"]
    assert rep["fault_case1_model"]["metrics"]["gtdf_nrmse_ch1"] < 0.05
