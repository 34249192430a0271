"""Fig. 4.5 (issue 18): sigma_min of [W_i* N_c] over the iterations of Algorithm 1 and the
singular values of [W N_c] for the direct computation (3.18) against Algorithm 1."""

from types import SimpleNamespace

import numpy as np

from ambdesign.detect.gtdf import design_gtdf, direct_space, stacked_singular_values
from ambdesign.detect.report import detection_space_curves
from ambdesign.figures.detect import detection_space

THR = 1e-6


def _filter():
    # nuisance inputs with C E_bar = 0 (Im E_bar inside Ker C): Algorithm 1 must iterate once
    rng = np.random.default_rng(2)
    n, m, p = 6, 3, 4
    A = rng.standard_normal((n, n))
    A *= 0.9 / np.max(np.abs(np.linalg.eigvals(A)))
    B = rng.standard_normal((n, m))
    C = rng.standard_normal((p, n))
    Eb = B[:, 1:]
    C = C - (C @ Eb) @ np.linalg.pinv(Eb)
    return design_gtdf(A, B, C, 0, gamma=1.0, Q=0.5, V=0.7, N=1.0, thr=THR)


def test_history_and_spectra():
    g = _filter()
    cur = detection_space_curves(SimpleNamespace(filters=[g]), THR)[1]
    h = cur["history"]
    assert len(h) == g.space.iterations + 1 == 2
    assert h[0] < THR < h[-1]
    assert h[0] == g.space.sigma_min_before and h[-1] == g.space.sigma_min_after
    # the last singular value of Algorithm 1's [W* N_c] is its sigma_min; an SVD of the stacked
    # matrix from scratch agrees
    Nc = np.linalg.svd(g.C)[2][g.C.shape[0]:].T
    s = np.linalg.svd(np.hstack([g.space.W, Nc]), compute_uv=False)
    np.testing.assert_allclose(cur["algorithm1"][-1], s[-1] / s[0], rtol=1e-9)
    # the direct computation (3.18) spans the whole reachable space of (A - L C, E_bar): more
    # columns than Ker C leaves room for, so [W N_c] has zero singular values
    Wd = direct_space(g.A - g.L @ g.C, np.delete(g.B, 0, axis=1), THR)
    assert Wd.shape[1] == 6  # (A - L C, E_bar) reachable in R^6 for a random A
    assert cur["direct"].min() < 1e-12 and len(cur["direct"]) == Wd.shape[1] + 2
    np.testing.assert_allclose(stacked_singular_values(Wd, g.C, THR), cur["direct"])


def test_the_figure_is_written(tmp_path):
    g = _filter()
    p = detection_space(tmp_path / "detect_detection_space.png", "t", detection_space_curves(
        SimpleNamespace(filters=[g, g]), THR), THR)
    assert p.is_file() and p.stat().st_size > 10_000
