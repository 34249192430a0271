"""The spinning truth in block-diagonal coordinates (truth.modal_table, the default) against the
dense whole-rotor propagators it replaced (truth.gyro_table): the basis is well conditioned over
the speed grid, and closed-loop runs agree to rounding (measured 1e-13 relative)."""

import numpy as np
import pytest

from ambdesign.bench import experiments as ex
from ambdesign.bench import truth
from ambdesign.bench.pid import pid_controller
from ambdesign.bench.spindle import build_spindle
from ambdesign.recipe import BenchPlant, PIDSpec

DT = 1e-4
TOL = 1e-10  # largest difference of y, u, i, gap over the run, relative to the largest value


@pytest.fixture(scope="module")
def bench():
    sp = build_spindle(BenchPlant())  # gravity, unbalance (and its 2nd harmonic), runout: all on
    K = pid_controller(PIDSpec(), DT)
    x0 = ex.levitated_state(sp, K, DT, 4, 0.1)
    return sp, K, x0


def _both(sp, K, n, speed, x0, **kw):
    out = {}
    for gyro in ("dense", "modal"):
        old = truth.GYRO_PATH
        truth.GYRO_PATH = gyro
        try:
            out[gyro] = ex.truth_loop(sp, K, DT, 4, n, speed_hz=speed, x0=x0, **kw)
        finally:
            truth.GYRO_PATH = old
    return out["dense"], out["modal"]


def _rel(a, b):
    return max(np.abs(getattr(a, k) - getattr(b, k)).max() / np.abs(getattr(a, k)).max() for k in ("y", "u", "i", "gap"))


def test_basis_is_well_conditioned_over_the_grid(bench):
    sp = bench[0]
    nm = sp.nm
    w, z = np.tile(sp.w, 2), np.tile(sp.zeta, 2)
    for f in np.arange(0.0, 501.0, 2.0):
        Tf, Ti, blocks, Ab, cond = truth.modal_basis(sp, f)
        assert cond < 1.1  # scaled coordinates: nearly orthogonal (measured <= 1.01)
        sizes = sorted(b for _, b in blocks)
        assert sizes[:-1] == [2] * (len(sizes) - 1) and sizes[-1] <= 8  # 2x2 whirl pairs, one rigid-body cluster
        A = np.zeros((2 * nm, 2 * nm))
        A[:nm, nm:] = np.eye(nm)
        A[nm:, :nm] = -np.diag(w**2)
        A[nm:, nm:] = -np.diag(2 * z * w) - 2 * np.pi * f * sp.Gm
        off = Ab.copy()
        for st, b in blocks:
            off[st : st + b, st : st + b] = 0
        assert np.abs(off).max() == 0  # block diagonal
        np.testing.assert_allclose(Tf @ Ab @ Ti, A, rtol=0, atol=1e-11 * np.abs(A).max())


def test_modal_matches_dense_at_500hz_with_unbalance_and_noise(bench):
    """0.3 s closed loop at 500 Hz (grid point) from the levitated state: unbalance, runout,
    gravity and sensor noise on, small PRBS on the commands."""
    sp, K, x0 = bench
    n = 3000
    exc = ex.prbs(n, ex.PRBSSpec(amplitude_v=0.02), 3)
    a, b = _both(sp, K, n, 500.0, x0, u_extra=exc, noise_std_um=sp.noise_std_um, seed=5)
    assert np.abs(a.y).max() > 0.5  # a response worth comparing (um)
    assert _rel(a, b) < TOL
    xf = truth.physical_state(sp, b.final["plant"])  # left in block coordinates: read back
    xd = a.final["plant"]
    assert np.abs(xf[: 2 * sp.nm] - xd[: 2 * sp.nm]).max() < TOL * np.abs(xd[: 2 * sp.nm]).max()


def test_modal_matches_dense_between_grid_points(bench):
    """251.3 Hz: both paths take the 252 Hz propagators (nearest grid speed) and the exact speed
    for the unbalance and the encoder angle."""
    sp, K, x0 = bench
    a, b = _both(sp, K, 2000, 251.3, x0, noise_std_um=sp.noise_std_um, seed=2)
    assert _rel(a, b) < TOL


def test_modal_matches_dense_over_a_speed_ramp_and_back_to_rest(bench):
    """0 -> 300 -> 0 Hz: the block coordinates change at every grid speed and return to eta,
    eta' at rest; the final state is physical again."""
    sp, K, x0 = bench
    n = 3000
    spd = 300.0 * np.sin(np.pi * np.arange(n) / (n - 1))
    spd[-1] = 0.0
    a, b = _both(sp, K, n, spd, x0)
    assert _rel(a, b) < TOL
    assert b.final["plant"][5 * sp.nm + 13] == 0.0
    np.testing.assert_allclose(b.final["plant"], a.final["plant"], rtol=0, atol=TOL * np.abs(a.final["plant"]).max())


def test_modal_matches_dense_through_touchdown_contact():
    """Lift from rest on the touchdown bearings while spinning at 100 Hz: contact forces enter
    through the touchdown columns and the contact velocities through their rows."""
    sp = build_spindle(BenchPlant())
    K = pid_controller(PIDSpec(), DT)
    x0 = {"plant": truth.initial_state(sp, -sp.clearance_m)}
    a, b = _both(sp, K, 1500, 100.0, x0)
    assert (a.gap >= sp.clearance_m * 1e6).sum() >= 3  # it was in contact (the first samples)
    assert _rel(a, b) < TOL


def test_split_run_continues_in_block_coordinates(bench):
    """A spinning run carried on from its final state (tagged block coordinates) equals one run
    (to the rounding of the controller's final state, which the engine maps back from its
    block-diagonal realisation)."""
    sp, K, x0 = bench
    one = ex.truth_loop(sp, K, DT, 4, 1000, speed_hz=400.0, x0=x0)
    h1 = ex.truth_loop(sp, K, DT, 4, 500, speed_hz=400.0, x0=x0)
    assert h1.final["plant"][5 * sp.nm + 13] == 201.0  # grid speed 200 (400 Hz), plus one
    h2 = ex.truth_loop(sp, K, DT, 4, 500, speed_hz=400.0, x0=h1.final)
    np.testing.assert_allclose(np.vstack([h1.y, h2.y]), one.y, rtol=0, atol=TOL * np.abs(one.y).max())


def test_pack_refuses_unknown_path():
    with pytest.raises(ValueError, match="gyro"):
        truth.pack(build_spindle(BenchPlant()), DT, 4, 10.0, gyro="schur")
