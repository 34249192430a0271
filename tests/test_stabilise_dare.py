"""The LQGi's Riccati solver (:func:`ambdesign.stabilise.lqgi.solve_dare`, SLICOT SB02OD, issue
19) against scipy's ``solve_discrete_are`` and the equation itself: the same stabilising solution
to 1e-10 on random systems with lightly damped poles and an integrator (the LQGi's augmented
plant), the residual of the equation at rounding level, the closed loop inside the unit circle; and
scipy's own solution (and error) where SB02OD reports a failure."""

import numpy as np
import pytest
import scipy.linalg as sla
import slycot
from slycot.exceptions import SlycotArithmeticError

from ambdesign.stabilise.lqgi import solve_dare


def _system(seed, n=12, m=3):
    """A discrete plant with poles at radius 0.999 and 0.95, plus two integrators (eigenvalue 1; stabilisable:
    fewer than the m inputs)."""
    rng = np.random.default_rng(seed)
    lam = np.concatenate([0.999 * np.exp(1j * rng.uniform(0.05, 2.5, 3)), 0.95 * np.exp(1j * rng.uniform(0.05, 2.5, 2))])
    blocks = [np.array([[z.real, z.imag], [-z.imag, z.real]]) for z in lam] + [np.eye(n - 2 * len(lam))]
    T = np.linalg.qr(rng.standard_normal((n, n)))[0] @ np.diag(rng.uniform(0.5, 2.0, n))  # cond(T) <= 4
    A = T @ sla.block_diag(*blocks) @ np.linalg.inv(T)
    B = rng.standard_normal((n, m))
    Q = rng.standard_normal((n, n))
    Q = Q @ Q.T + 1e-3 * np.eye(n)
    R = np.diag(rng.uniform(0.1, 10.0, m))
    return A, B, Q, R


@pytest.mark.parametrize("seed", range(5))
def test_solve_dare_is_scipys_stabilising_solution(seed):
    A, B, Q, R = _system(seed)
    X = solve_dare(A, B, Q, R)
    ref = sla.solve_discrete_are(A, B, Q, R)
    np.testing.assert_allclose(X, ref, rtol=0, atol=1e-10 * np.abs(ref).max())
    res = A.T @ X @ A - X - A.T @ X @ B @ np.linalg.solve(R + B.T @ X @ B, B.T @ X @ A) + Q
    assert np.abs(res).max() <= 1e-10 * np.abs(A.T @ X @ A).max()  # rounding of the equation's terms
    K = np.linalg.solve(R + B.T @ X @ B, B.T @ X @ A)
    assert np.max(np.abs(np.linalg.eigvals(A - B @ K))) < 1.0


def test_solve_dare_falls_back_to_scipy(monkeypatch):
    """SB02OD failing: scipy's solution bit for bit; both failing (no stabilising solution: an
    unstable mode B cannot reach): scipy's error."""
    A, B, Q, R = _system(0)

    def fails(*a, **k):
        raise SlycotArithmeticError("the QZ algorithm failed", 2)

    monkeypatch.setattr(slycot, "sb02od", fails)
    np.testing.assert_array_equal(solve_dare(A, B, Q, R), sla.solve_discrete_are(A, B, Q, R))
    with pytest.raises((np.linalg.LinAlgError, ValueError)):
        solve_dare(np.diag([2.0, 0.5]), np.array([[0.0], [1.0]]), np.eye(2), np.eye(1))
