"""Flexible rotor: Rayleigh-beam finite elements in two bending planes with gyroscopic coupling.

Thesis ch. 2 describes the spindle (two radial AMBs, non-collocated sensors at the rotor ends,
flexible modes near 1.1 and 2 kHz); the beam model itself is textbook rotordynamics
(Nelson & McVaugh 1976; Friswell et al., *Dynamics of Rotating Machines*, ch. 5), written here
by hand because no maintained Python package on the design card builds rotor FE matrices.

Coordinates: per node and per plane a displacement and a slope, ``(x, dx/dz)`` in the xz-plane
and ``(y, dy/dz)`` in the yz-plane.  The full vector is ``q = [q_x; q_y]`` (all x-plane DOFs,
then all y-plane DOFs) and the equations of motion are

    M q'' + (C + Omega G) q' + K q = f,

with ``M = blkdiag(Mp, Mp)``, ``K = blkdiag(Kp, Kp)`` and the skew gyroscopic matrix
``G = [[0, Gp], [-Gp, 0]]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla


@dataclass(frozen=True)
class Disk:
    name: str
    position_m: float
    mass_kg: float
    ip_kgm2: float  # polar moment of inertia
    id_kgm2: float  # diametral (transverse) moment of inertia


@dataclass(frozen=True)
class Segment:
    length_m: float
    diameter_m: float


@dataclass
class RotorFE:
    """Assembled per-plane matrices and the node grid."""

    z: np.ndarray  # node positions (m)
    Mp: np.ndarray  # per-plane mass (2n x 2n)
    Kp: np.ndarray  # per-plane stiffness
    Gp: np.ndarray  # per-plane gyroscopic coupling block (multiplies Omega)

    @property
    def n_nodes(self) -> int:
        return len(self.z)

    def node(self, position_m: float, tol_m: float = 1e-6) -> int:
        i = int(np.argmin(np.abs(self.z - position_m)))
        if abs(self.z[i] - position_m) > tol_m:
            raise ValueError(f"no FE node at z = {position_m} m (nearest {self.z[i]} m)")
        return i

    def full(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """M, K, G for q = [q_x; q_y]."""
        Z = np.zeros_like(self.Mp)
        M = np.block([[self.Mp, Z], [Z, self.Mp]])
        K = np.block([[self.Kp, Z], [Z, self.Kp]])
        G = np.block([[Z, self.Gp], [-self.Gp, Z]])
        return M, K, G


def beam_element(L: float, d: float, E: float, rho: float) -> tuple[np.ndarray, ...]:
    """Rayleigh beam element (Euler-Bernoulli stiffness, consistent translational and rotary
    inertia) for one plane, DOFs (w1, w1', w2, w2').  Returns (Me, Ke, Ge) where Ge is the
    gyroscopic block: for a circular section the polar area moment is twice the diametral one,
    so Ge = 2 * (rotary inertia matrix)."""
    A = np.pi * d**2 / 4.0
    I = np.pi * d**4 / 64.0
    mt = rho * A * L / 420.0 * np.array(
        [
            [156, 22 * L, 54, -13 * L],
            [22 * L, 4 * L**2, 13 * L, -3 * L**2],
            [54, 13 * L, 156, -22 * L],
            [-13 * L, -3 * L**2, -22 * L, 4 * L**2],
        ]
    )
    mr = rho * I / (30.0 * L) * np.array(
        [
            [36, 3 * L, -36, 3 * L],
            [3 * L, 4 * L**2, -3 * L, -(L**2)],
            [-36, -3 * L, 36, -3 * L],
            [3 * L, -(L**2), -3 * L, 4 * L**2],
        ]
    )
    ke = E * I / L**3 * np.array(
        [
            [12, 6 * L, -12, 6 * L],
            [6 * L, 4 * L**2, -6 * L, 2 * L**2],
            [-12, -6 * L, 12, -6 * L],
            [6 * L, 2 * L**2, -6 * L, 4 * L**2],
        ]
    )
    return mt + mr, ke, 2.0 * mr


def mesh(segments: list[Segment], special_m: list[float], max_element_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Node positions covering the shaft, containing every special position (disks, bearings,
    sensors), with no element longer than ``max_element_m``.  Returns (z, element diameters)."""
    bounds = np.concatenate([[0.0], np.cumsum([s.length_m for s in segments])])
    length = bounds[-1]
    pts = set(np.round(bounds, 9))
    for p in special_m:
        if not (-1e-12 <= p <= length + 1e-12):
            raise ValueError(f"position {p} m lies outside the shaft [0, {length}] m")
        pts.add(round(float(p), 9))
    coarse = np.array(sorted(pts))
    z = [coarse[0]]
    for a, b in zip(coarse[:-1], coarse[1:]):
        n = max(1, int(np.ceil((b - a) / max_element_m - 1e-9)))
        z.extend(a + (b - a) * np.arange(1, n + 1) / n)
    z = np.array(z)
    mids = 0.5 * (z[:-1] + z[1:])
    seg_idx = np.clip(np.searchsorted(bounds, mids, side="right") - 1, 0, len(segments) - 1)
    diam = np.array([segments[i].diameter_m for i in seg_idx])
    return z, diam


def assemble(
    segments: list[Segment],
    disks: list[Disk],
    special_m: list[float],
    youngs_pa: float,
    density_kgm3: float,
    max_element_m: float,
) -> RotorFE:
    """Assemble the per-plane FE matrices of shaft plus rigid disks."""
    z, diam = mesh(segments, special_m + [d.position_m for d in disks], max_element_m)
    n = len(z)
    Mp = np.zeros((2 * n, 2 * n))
    Kp = np.zeros_like(Mp)
    Gp = np.zeros_like(Mp)
    for e in range(n - 1):
        me, ke, ge = beam_element(z[e + 1] - z[e], diam[e], youngs_pa, density_kgm3)
        sl = slice(2 * e, 2 * e + 4)
        Mp[sl, sl] += me
        Kp[sl, sl] += ke
        Gp[sl, sl] += ge
    fe = RotorFE(z=z, Mp=Mp, Kp=Kp, Gp=Gp)
    for d in disks:
        i = fe.node(d.position_m)
        Mp[2 * i, 2 * i] += d.mass_kg
        Mp[2 * i + 1, 2 * i + 1] += d.id_kgm2
        Gp[2 * i + 1, 2 * i + 1] += d.ip_kgm2
    return fe


def free_modes(fe: RotorFE, n_modes: int) -> tuple[np.ndarray, np.ndarray]:
    """Lowest ``n_modes`` free-free modes of one plane: Kp phi = w^2 Mp phi, mass-normalised
    (phi^T Mp phi = I).  The first two are the rigid-body modes (w = 0, set exactly)."""
    if n_modes > fe.Mp.shape[0]:
        raise ValueError(f"{n_modes} modes per plane requested, the mesh has {fe.Mp.shape[0]} DOFs")
    w2, phi = sla.eigh(fe.Kp, fe.Mp, subset_by_index=[0, n_modes - 1])
    # Rigid-body modes: replace the numerically noisy pair by an exact M-orthonormal basis of
    # translation and rotation so that they carry no spurious stiffness.
    n = fe.n_nodes
    t = np.zeros(2 * n)
    r = np.zeros(2 * n)
    t[0::2] = 1.0
    r[0::2] = fe.z - fe.z.mean()
    r[1::2] = 1.0
    R = np.column_stack([t, r])
    Lc = np.linalg.cholesky(R.T @ fe.Mp @ R)
    R = R @ np.linalg.inv(Lc).T
    flex = phi[:, 2:]
    flex = flex - R @ (R.T @ fe.Mp @ flex)
    phi = np.column_stack([R, flex])
    # re-normalise
    phi /= np.sqrt(np.einsum("ij,ij->j", phi, fe.Mp @ phi))
    w2 = np.concatenate([[0.0, 0.0], np.maximum(w2[2:], 0.0)])
    return np.sqrt(w2), phi
