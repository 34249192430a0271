"""The bench spindle of thesis ch. 2: a flexible rotor on two radial AMBs.

Physics (continuous time, modal coordinates eta of the free-free rotor, q = Phi eta):

    eta'' + 2 Z W eta' + W^2 eta + Omega G_m eta' = Phi^T f
    f   = bearing forces + touchdown contact + unbalance + gravity + external forces
    f_a = k_m [(i0 + i)^2 / (g0 - q_a)^2 - (i0 - i)^2 / (g0 + q_a)^2]   (reluctance law, per axis a)
        ~ k_s q_a + k_i i,  k_s = 4 k_m i0^2 / g0^3,  k_i = 4 k_m i0 / g0^2  (k_s > 0: unstable)
    i'  = w_a (k_a sat(u) - i),  |i| <= i_lim                           (current amplifier)
    ys' = w_s (1e6 C_s eta - ys),  y = ys + runout + noise  (um)          (eddy-current sensor)

Actuator axes v, w sit at 45 degrees to the sensor axes x, y (v = (x + y)/sqrt2,
w = (y - x)/sqrt2).  Channels: u = [v_front, w_front, v_rear, w_rear] (V),
y = [x_front, y_front, x_rear, y_rear] (um).  The controller's command reaches the amplifier one
sample later (one-sample computation delay) through a zero-order hold.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla

from .rotor import Disk, RotorFE, Segment, assemble, free_modes

INPUT_NAMES = ["u1", "u2", "u3", "u4"]
OUTPUT_NAMES = ["y1", "y2", "y3", "y4"]
INPUT_UNITS = ["V"] * 4
OUTPUT_UNITS = ["um"] * 4
FORCE_NAMES = ["f_v_front", "f_w_front", "f_v_rear", "f_w_rear"]


def rot45(deg: float = 45.0) -> np.ndarray:
    """2x2 map from (x, y) components to actuator (v, w) components, v at +deg from x."""
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[c, s], [-s, c]])


@dataclass
class Housing:
    """The spindle housing: a rigid body per bending plane on two elastic mounts, coordinates
    q = [translation at ``centre_m``, tilt] (m, rad; the same in the x and y planes), driven one
    way by the reaction of the bearing and touchdown forces (recipe ``plant.housing``):

        M q'' + C q' + K q = sum_i [1; z_i - z_c] (-f_i),   M = diag(m, J),
        K = sum_mounts k [[1, d], [d, d^2]],  C likewise with c,  d = z_mount - z_c.

    The accelerometer at ``accelerometer_m`` reads a = [1, z_a - z_c] q''.  For a force
    F e^{jwt} at z_f the steady state is a = -w^2 [1, z_a - z_c] (K - w^2 M + j w C)^-1 [1, z_f - z_c] F
    (:meth:`accel_frf`; one degree of freedom: |a| = w^2 |F| / |k - m w^2 + j c w|)."""

    mass_kg: float
    inertia_kgm2: float
    centre_m: float
    mount_positions_m: tuple[float, float]
    mount_stiffness_n_per_m: float  # per mount
    mount_damping_ns_per_m: float  # per mount
    accelerometer_m: float

    def matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(M, C, K), 2 x 2, of one plane."""
        M = np.diag([self.mass_kg, self.inertia_kgm2])
        K = np.zeros((2, 2))
        C = np.zeros((2, 2))
        for z in self.mount_positions_m:
            r = self.lever(z)
            K += self.mount_stiffness_n_per_m * np.outer(r, r)
            C += self.mount_damping_ns_per_m * np.outer(r, r)
        return M, C, K

    def lever(self, z_m: float) -> np.ndarray:
        """[1, z - z_c]: a point's displacement from q, and a point force's generalised force."""
        return np.array([1.0, z_m - self.centre_m])

    def state_space(self) -> tuple[np.ndarray, np.ndarray]:
        """(A, B) of one plane, state [q, q'], input the generalised force [F, moment]."""
        M, C, K = self.matrices()
        Mi = np.linalg.inv(M)
        A = np.block([[np.zeros((2, 2)), np.eye(2)], [-Mi @ K, -Mi @ C]])
        return A, np.vstack([np.zeros((2, 2)), Mi])

    def accel_frf(self, f_hz, z_force_m: float) -> np.ndarray:
        """Complex accelerometer reading per unit force (m/s^2 / N) applied to the housing at
        ``z_force_m``, at the frequencies ``f_hz`` (steady state, closed form above)."""
        M, C, K = self.matrices()
        la, lf = self.lever(self.accelerometer_m), self.lever(z_force_m)
        out = []
        for f in np.atleast_1d(np.asarray(f_hz, float)):
            w = 2 * np.pi * f
            out.append(-(w**2) * la @ np.linalg.solve(K - w**2 * M + 1j * w * C, lf))
        return np.array(out)


def build_housing(spec, fe: RotorFE, rotor_mass_kg: float, front_bearing_m: float) -> Housing | None:
    """The housing of recipe ``plant.housing`` (None when absent), defaults as documented there:
    10 times the rotor's mass, the shaft's length, mounts at its ends, accelerometer at the front
    bearing; per mount half the stiffness and damping of the translation's frequency and ratio."""
    if spec is None:
        return None
    z0, z1 = float(fe.z.min()), float(fe.z.max())
    length = float(spec.length_m or (z1 - z0))
    centre = 0.5 * (z0 + z1)
    m = float(spec.mass_kg or 10.0 * rotor_mass_kg)
    mounts = tuple(spec.mount_positions_m or (centre - 0.5 * length, centre + 0.5 * length))
    k_tot = m * (2 * np.pi * spec.mount_frequency_hz) ** 2
    c_tot = 2 * spec.mount_damping_ratio * np.sqrt(k_tot * m)
    za = front_bearing_m if spec.accelerometer_position_m is None else float(spec.accelerometer_position_m)
    return Housing(mass_kg=m, inertia_kgm2=m * length**2 / 12.0, centre_m=centre, mount_positions_m=mounts,
                   mount_stiffness_n_per_m=0.5 * k_tot, mount_damping_ns_per_m=0.5 * c_tot, accelerometer_m=za)


@dataclass
class Spindle:
    """Everything the linear models and the nonlinear truth simulation need."""

    fe: RotorFE
    w: np.ndarray  # modal frequencies (rad/s), per plane
    phi: np.ndarray  # per-plane mass-normalised mode shapes (2n x m)
    zeta: np.ndarray  # modal damping ratio per mode of one plane (0 for the rigid-body modes)
    ks: np.ndarray  # (4,) negative stiffness per actuator axis (N/m)
    ki: np.ndarray  # (4,) force-current gain (N/A)
    km: np.ndarray  # (4,) reluctance constant (N m^2 / A^2)
    i0: np.ndarray  # (4,) bias current (A)
    g0: np.ndarray  # (4,) nominal air gap (m)
    amp_w: float  # amplifier bandwidth (rad/s)
    amp_k: float  # A/V
    u_lim: float
    i_lim: float
    sens_w: float
    noise_std_um: float
    clearance_m: float
    kc: float
    dc: float
    gravity: float
    unb_me: float  # mass * eccentricity (kg m)
    unb_phase: float
    unb_h2: float
    runout_m: float
    runout_phase: float
    runout_h2: float
    bearing_nodes: tuple[int, int]
    sensor_nodes: tuple[int, int]
    td_nodes: tuple[int, int]
    unb_node: int
    housing: Housing | None = None  # one-way coupled: driven by the bearing and touchdown reactions
    T: np.ndarray = field(init=False)  # 4x4 xy -> vw for both bearings

    def __post_init__(self):
        R = rot45()
        self.T = sla.block_diag(R, R)

    # ---- modal bookkeeping ----------------------------------------------------------------
    @property
    def n_modes(self) -> int:  # per plane
        return self.phi.shape[1]

    @property
    def nm(self) -> int:  # both planes
        return 2 * self.n_modes

    def point_rows(self, nodes: tuple[int, ...]) -> np.ndarray:
        """(2 len(nodes)) x nm map from eta to [x, y] displacements at the nodes (m)."""
        m = self.n_modes
        out = np.zeros((2 * len(nodes), 2 * m))
        for k, i in enumerate(nodes):
            out[2 * k, :m] = self.phi[2 * i]
            out[2 * k + 1, m:] = self.phi[2 * i]
        return out

    @property
    def Cb(self) -> np.ndarray:
        return self.point_rows(self.bearing_nodes)

    @property
    def Cs(self) -> np.ndarray:
        return self.point_rows(self.sensor_nodes)

    @property
    def Ctd(self) -> np.ndarray:
        return self.point_rows(self.td_nodes)

    @property
    def Cu(self) -> np.ndarray:
        return self.point_rows((self.unb_node,))

    @property
    def Gm(self) -> np.ndarray:
        g = self.phi.T @ self.fe.Gp @ self.phi
        Z = np.zeros_like(g)
        return np.block([[Z, g], [-g, Z]])

    @property
    def f_gravity_modal(self) -> np.ndarray:
        """Modal force of gravity (acting in -y), from the consistent mass matrix."""
        t = np.zeros(self.fe.Mp.shape[0])
        t[0::2] = 1.0
        fy = -self.gravity * (self.fe.Mp @ t)
        return np.concatenate([np.zeros(self.n_modes), self.phi.T @ fy])

    @property
    def mass_kg(self) -> float:
        t = np.zeros(self.fe.Mp.shape[0])
        t[0::2] = 1.0
        return float(t @ self.fe.Mp @ t)

    @property
    def n_states(self) -> int:
        return 2 * self.nm + 12

    # ---- linear models --------------------------------------------------------------------
    def continuous(self, speed_hz: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Linearised continuous model at spin speed: x = [eta, eta', i, ys], inputs
        [u (V, at the amplifier), f_ext (N, along v/w at the bearings)], output ys (um)."""
        nm = self.nm
        Om = 2 * np.pi * speed_hz
        W2 = np.diag(np.tile(self.w, 2) ** 2)
        Dm = np.diag(np.tile(2 * self.zeta * self.w, 2))
        Bxy = self.Cb.T  # modal force from [fx, fy] at the bearings
        Bvw = Bxy @ self.T.T  # modal force from bearing forces along v/w
        Qvw = self.T @ self.Cb  # bearing displacement along v/w
        n = 2 * nm + 8
        A = np.zeros((n, n))
        A[:nm, nm : 2 * nm] = np.eye(nm)
        A[nm : 2 * nm, :nm] = -W2 + Bvw @ np.diag(self.ks) @ Qvw
        A[nm : 2 * nm, nm : 2 * nm] = -Dm - Om * self.Gm
        A[nm : 2 * nm, 2 * nm : 2 * nm + 4] = Bvw @ np.diag(self.ki)
        A[2 * nm : 2 * nm + 4, 2 * nm : 2 * nm + 4] = -self.amp_w * np.eye(4)
        A[2 * nm + 4 :, :nm] = self.sens_w * 1e6 * self.Cs
        A[2 * nm + 4 :, 2 * nm + 4 :] = -self.sens_w * np.eye(4)
        B = np.zeros((n, 8))
        B[2 * nm : 2 * nm + 4, :4] = self.amp_w * self.amp_k * np.eye(4)
        B[nm : 2 * nm, 4:] = Bvw
        C = np.zeros((4, n))
        C[:, 2 * nm + 4 :] = np.eye(4)
        return A, B, C

    def discrete(self, speed_hz: float, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Zero-order hold of :meth:`continuous` plus the one-sample computation delay on u.

        State [x_c, u_prev]; inputs [u_cmd (4), f_ext (4)]; output y (4).  This is the
        high-order plant (2 nm + 12 states)."""
        Ac, Bc, Cc = self.continuous(speed_hz)
        n = Ac.shape[0]
        Ad, Bd = zoh(Ac, Bc, dt)
        A = np.zeros((n + 4, n + 4))
        A[:n, :n] = Ad
        A[:n, n:] = Bd[:, :4]
        B = np.zeros((n + 4, 8))
        B[n:, :4] = np.eye(4)
        B[:n, 4:] = Bd[:, 4:]
        C = np.zeros((4, n + 4))
        C[:, :n] = Cc
        return A, B, C, np.zeros((4, 8))


def zoh(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation via the augmented matrix exponential."""
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    E = sla.expm(M * dt)
    return E[:n, :n], E[:n, n:]


def modal_damping(w: np.ndarray, zeta: float) -> np.ndarray:
    z = np.full(len(w), float(zeta))
    z[:2] = 0.0  # rigid-body modes
    return z


def build_spindle(spec) -> Spindle:
    """Assemble the spindle from its recipe section: the bench's own beam model, or a user's
    finite-element matrices (``source: fe``, :mod:`ambdesign.bench.fe_import`)."""
    if spec.source == "fe":
        from .fe_import import load_fe

        fe, w, phi, zeta, unb_pos, unb_mass, positions = load_fe(spec)
        return _spindle(spec, fe, w, phi, zeta, unb_pos, unb_mass, positions)
    r = spec.rotor
    segs = [Segment(s.length_m, s.diameter_m) for s in r.segments]
    disks = [Disk(d.name, d.position_m, d.mass_kg, d.ip_kgm2, d.id_kgm2) for d in r.disks]
    specials = [
        spec.front_bearing.position_m,
        spec.rear_bearing.position_m,
        *spec.sensors.positions_m,
        *spec.touchdown.positions_m,
    ]
    fe = assemble(segs, disks, specials, r.youngs_modulus_pa, r.density_kgm3, r.max_element_m)
    w, phi = free_modes(fe, r.n_modes_per_plane)
    unb_disk = next(d for d in r.disks if d.name == spec.unbalance.disk)
    return _spindle(spec, fe, w, phi, modal_damping(w, r.modal_damping), unb_disk.position_m, unb_disk.mass_kg)


def _spindle(spec, fe: RotorFE, w, phi, zeta, unb_pos: float, unb_mass: float, positions: dict | None = None) -> Spindle:
    """AMBs, amplifiers, sensors, touchdown and disturbances around a modal rotor; ``positions``
    may override the recipe's bearing, sensor and touchdown positions (FE node indices)."""
    positions = positions or {}
    bpos = positions.get("bearings", [spec.front_bearing.position_m, spec.rear_bearing.position_m])
    spos = positions.get("sensors", list(spec.sensors.positions_m))
    tpos = positions.get("touchdown", list(spec.touchdown.positions_m))
    amp = spec.amplifier
    bearings = [spec.front_bearing, spec.rear_bearing]
    i0 = np.repeat([b.bias_current_a for b in bearings], 2).astype(float)
    g0 = np.repeat([b.air_gap_m for b in bearings], 2).astype(float)
    fmax = np.repeat([b.capacity_n for b in bearings], 2).astype(float)
    # capacity = force with one coil at 2 i0 and the other off, at the centre: k_m (2 i0)^2 / g0^2
    km = fmax * g0**2 / (4 * i0**2)
    ks = 4 * km * i0**2 / g0**3
    ki = 4 * km * i0 / g0**2
    sp = Spindle(
        fe=fe,
        w=w,
        phi=phi,
        zeta=np.asarray(zeta, float),
        ks=ks,
        ki=ki,
        km=km,
        i0=i0,
        g0=g0,
        amp_w=2 * np.pi * amp.bandwidth_hz,
        amp_k=amp.gain_a_per_v,
        u_lim=amp.command_limit_v,
        i_lim=float(amp.current_limit_a or min(b.bias_current_a for b in bearings)),
        sens_w=2 * np.pi * spec.sensors.lowpass_hz,
        noise_std_um=spec.sensors.noise_std_um,
        clearance_m=spec.touchdown.clearance_um * 1e-6,
        kc=spec.touchdown.contact_stiffness_n_per_m,
        dc=spec.touchdown.contact_damping_ns_per_m,
        gravity=spec.gravity_m_per_s2,
        unb_me=unb_mass * spec.unbalance.eccentricity_um * 1e-6,
        unb_phase=np.radians(spec.unbalance.phase_deg),
        unb_h2=spec.unbalance.second_harmonic_ratio,
        runout_m=spec.unbalance.runout_um * 1e-6,
        runout_phase=np.radians(spec.unbalance.runout_phase_deg),
        runout_h2=spec.unbalance.runout_second_harmonic_ratio,
        bearing_nodes=tuple(_node(fe, p, "bearing") for p in bpos),
        sensor_nodes=tuple(_node(fe, p, "sensor") for p in spos),
        td_nodes=tuple(_node(fe, p, "touchdown bearing") for p in tpos),
        unb_node=_node(fe, unb_pos, "unbalance"),
    )
    sp.housing = build_housing(getattr(spec, "housing", None), fe, sp.mass_kg, float(fe.z[sp.bearing_nodes[0]]))
    return sp


def _node(fe: RotorFE, position_m: float, what: str) -> int:
    from ..errors import DataError

    try:
        return fe.node(position_m)
    except ValueError as exc:
        raise DataError(f"{what} at z = {position_m} m: {exc}") from None
