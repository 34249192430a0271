"""A small 4 x 4 plant on which the thesis's virtual-plant UIO exists (issue 18): four coupled
masses (8 states) with force actuators through a mixing matrix T and collocated sensors reading
position + tau * velocity through T^T (um).  Force -> (x + tau v) has relative degree one and
its zeros at s = -1/tau (LHP): after the zero-order hold (relative degree one: no sampling
zeros) every fault path f_i -> y is minimum phase.  ``tau < 0`` puts the zeros in the RHP, the
non-minimum-phase twin, where condition (3.30) fails."""

import numpy as np
import scipy.signal as sig

DT = 1e-4


STIFFNESS = (4e5, 5e5, 3e5, 4.5e5)
#: negative stiffness of an AMB-like unstable twin (the zeros, at s = -1/tau, do not move)
UNSTABLE_STIFFNESS = (-2e5, -2.5e5, -1.5e5, -2e5)


def plant(tau: float = 2e-3, seed: int = 3, dt: float = DT, stiffness=STIFFNESS):
    """(A, B, C) discrete (ZOH, ``dt``), u in N (V to a unit-gain actuator), y in um."""
    rng = np.random.default_rng(seed)
    n = 4
    Mi = np.diag(1 / np.array([1.0, 1.3, 0.8, 1.1]))
    Kc = 2e4 * (np.ones((n, n)) - np.eye(n))
    K = np.diag(stiffness) + np.diag(Kc.sum(1)) - Kc
    Kd = K - np.diag(np.diag(K)) + np.diag(np.abs(np.diag(K)))  # damping from |stiffness|
    D = 2e-3 * Kd + np.diag([50.0, 60.0, 40.0, 55.0])
    Ac = np.block([[np.zeros((n, n)), np.eye(n)], [-Mi @ K, -Mi @ D]])
    T = np.eye(n) + 0.3 * rng.standard_normal((n, n))
    Bc = np.vstack([np.zeros((n, n)), Mi @ T])
    Cc = 1e6 * np.hstack([T.T, tau * T.T])
    A, B, C, _, _ = sig.cont2discrete((Ac, Bc, Cc, np.zeros((n, n))), dt)
    return A, B, C


def write_files(folder) -> None:
    """The unstable twin (negative stiffness, like an AMB) as a plant file (A, B, C, D, dt) and
    the collocated static feedback u = -1 N/um y that levitates it (closed-loop spectral radius
    0.972) as the controller file, for ``recipes/minphase_file.yaml``."""
    from pathlib import Path

    folder = Path(folder)
    A, B, C = plant(stiffness=UNSTABLE_STIFFNESS)
    np.savez_compressed(folder / "minphase_plant.npz", A=A, B=B, C=C, D=np.zeros((4, 4)), dt=DT)
    np.savez_compressed(folder / "minphase_controller.npz", A=np.zeros((1, 1)), B=np.zeros((1, 4)),
                        C=np.zeros((4, 1)), D=-1.0 * np.eye(4), dt=DT)


if __name__ == "__main__":  # python tests/minphase_plant.py: writes the files of recipes/minphase_file.yaml
    from pathlib import Path

    write_files(Path(__file__).resolve().parents[1] / "recipes" / "examples")
