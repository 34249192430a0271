"""Recipes: one YAML file per design, validated by pydantic models (units in the field names).

The defaults reproduce the bench spindle of thesis ch. 2; ``recipes/ambs.yaml`` spells them out.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Annotated, Literal, Union

import yaml
from pydantic import BaseModel, ConfigDict, Discriminator, Field, Tag, ValidationError, model_validator

from .errors import RecipeError

Pos = Annotated[float, Field(gt=0)]
NonNeg = Annotated[float, Field(ge=0)]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


# ---------------------------------------------------------------- plant ----------------------
class SegmentSpec(Strict):
    length_m: Pos
    diameter_m: Pos


class DiskSpec(Strict):
    name: str
    position_m: NonNeg
    mass_kg: Pos
    ip_kgm2: NonNeg
    id_kgm2: NonNeg


class RotorSpec(Strict):
    segments: list[SegmentSpec] = Field(
        default_factory=lambda: [
            SegmentSpec(length_m=0.052, diameter_m=0.031),
            SegmentSpec(length_m=0.0875, diameter_m=0.051),
            SegmentSpec(length_m=0.187, diameter_m=0.0665),
            SegmentSpec(length_m=0.0875, diameter_m=0.051),
            SegmentSpec(length_m=0.0416, diameter_m=0.031),
        ],
        min_length=1,
    )
    disks: list[DiskSpec] = Field(
        default_factory=lambda: [
            DiskSpec(name="tool_holder", position_m=0.0, mass_kg=0.88, ip_kgm2=1.76e-3, id_kgm2=1.32e-3),
            DiskSpec(name="front_bearing_rotor", position_m=0.09575, mass_kg=0.6, ip_kgm2=6e-4, id_kgm2=4e-4),
            DiskSpec(name="motor_rotor", position_m=0.233, mass_kg=2.38, ip_kgm2=2.38e-3, id_kgm2=2.86e-3),
            DiskSpec(name="rear_bearing_rotor", position_m=0.37025, mass_kg=0.5, ip_kgm2=5e-4, id_kgm2=3.5e-4),
        ]
    )
    youngs_modulus_pa: Pos = 210e9
    density_kgm3: Pos = 7850.0
    max_element_m: Pos = 0.02
    modal_damping: Annotated[float, Field(ge=0, lt=1)] = 0.005
    n_modes_per_plane: Annotated[int, Field(ge=2, le=60)] = 22


class BearingSpec(Strict):
    position_m: NonNeg
    capacity_n: Pos
    air_gap_m: Pos = 5e-4
    bias_current_a: Pos = 2.5


class AmplifierSpec(Strict):
    bandwidth_hz: Pos = 1500.0
    gain_a_per_v: Pos = 0.5
    command_limit_v: Pos = 10.0
    current_limit_a: Pos | None = None  # default: the bias current (coil current never negative)


class SensorSpec(Strict):
    positions_m: tuple[NonNeg, NonNeg] = (0.0, 0.4556)
    noise_std_um: NonNeg = 0.05
    lowpass_hz: Pos = 5000.0


class TouchdownSpec(Strict):
    clearance_um: Pos = 200.0
    positions_m: tuple[NonNeg, NonNeg] = (0.09575, 0.37025)
    contact_stiffness_n_per_m: Pos = 1e8
    contact_damping_ns_per_m: NonNeg = 2e4  # elastomer-mounted ball bearing, contact damping ratio ~0.4


class UnbalanceSpec(Strict):
    disk: str = "motor_rotor"
    eccentricity_um: NonNeg = 2.0
    phase_deg: float = 30.0
    second_harmonic_ratio: NonNeg = 0.1
    runout_um: NonNeg = 1.0
    runout_phase_deg: float = -60.0
    runout_second_harmonic_ratio: NonNeg = 0.3


class SpindlePhysics(Strict):
    """Everything around the rotor: bearings, amplifiers, sensors, touchdown, disturbances."""

    front_bearing: BearingSpec = BearingSpec(position_m=0.09575, capacity_n=1400.0)
    rear_bearing: BearingSpec = BearingSpec(position_m=0.37025, capacity_n=600.0)
    amplifier: AmplifierSpec = AmplifierSpec()
    sensors: SensorSpec = SensorSpec()
    touchdown: TouchdownSpec = TouchdownSpec()
    unbalance: UnbalanceSpec = UnbalanceSpec()
    gravity_m_per_s2: NonNeg = 9.81
    speeds_hz: list[NonNeg] = Field(default_factory=lambda: [0.0, 100.0, 250.0, 500.0], min_length=1)
    substeps: Annotated[int, Field(ge=1, le=32)] = 4


class BenchPlant(SpindlePhysics):
    source: Literal["bench"] = "bench"
    rotor: RotorSpec = RotorSpec()

    @model_validator(mode="after")
    def _disk_names(self):
        names = [d.name for d in self.rotor.disks]
        if self.unbalance.disk not in names:
            raise ValueError(f"unbalance.disk '{self.unbalance.disk}' is not one of the rotor disks {names}")
        return self


class FEModelSpec(Strict):
    """A user's finite-element rotor: a .npz or .mat file with the free-free (no bearing)
    matrices M, K, G (gyroscopic, multiplied by the spin speed in rad/s), optionally C, and the
    node positions z (m).  DOF layouts: ``xy_theta`` = per node [x, y, theta_x, theta_y] (also
    ROSS's four-DOF elements), ``ross6`` = per node [x, y, z, alpha, beta, gamma] of which the
    lateral four are kept.  Bearings, sensors and touchdown bearings are placed by position (m)
    on FE nodes; the unbalance sits at ``unbalance_position_m`` with ``unbalance_mass_kg``."""

    path: str
    dof_layout: Literal["xy_theta", "ross6"] = "xy_theta"
    n_modes_per_plane: Annotated[int, Field(ge=2, le=60)] = 16
    modal_damping: Annotated[float, Field(ge=0, lt=1)] = 0.005  # when the file has no C
    unbalance_position_m: NonNeg = 0.0
    unbalance_mass_kg: Pos = 1.0
    # FE node indices (0-based) instead of positions, as FE codes number them; when given they
    # override front/rear_bearing.position_m, sensors.positions_m, touchdown.positions_m and
    # unbalance_position_m
    bearing_nodes: tuple[Annotated[int, Field(ge=0)], Annotated[int, Field(ge=0)]] | None = None
    sensor_nodes: tuple[Annotated[int, Field(ge=0)], Annotated[int, Field(ge=0)]] | None = None
    touchdown_nodes: tuple[Annotated[int, Field(ge=0)], Annotated[int, Field(ge=0)]] | None = None
    unbalance_node: Annotated[int, Field(ge=0)] | None = None


class FEPlant(SpindlePhysics):
    source: Literal["fe"]
    fe: FEModelSpec


class FilePlant(Strict):
    """A discrete 4x4 state space from a file (.npz, .mat: A, B, C, D, dt; .h5: the same
    datasets at the root or in the group ``system``, e.g. ``truth_0hz`` of a plant.h5)."""

    source: Literal["file"]
    path: str
    system: str | None = None
    noise_std_um: NonNeg = 0.05


class MeasuredPlant(Strict):
    """Experiment records from a real rig (formats in the README and
    :mod:`ambdesign.bench.measured`), taken with the controller in ``experiment.pid``."""

    source: Literal["measured"]
    prbs_path: str
    validation_path: str
    sweep_path: str


def _plant_tag(v) -> str:
    """``source`` selects the plant model; without it the bench spindle is meant."""
    return (v.get("source", "bench") if isinstance(v, dict) else getattr(v, "source", "bench"))


PlantSpec = Annotated[
    Union[Annotated[BenchPlant, Tag("bench")], Annotated[FEPlant, Tag("fe")], Annotated[FilePlant, Tag("file")],
          Annotated[MeasuredPlant, Tag("measured")]], Discriminator(_plant_tag)
]


# ---------------------------------------------------------------- experiments ----------------
class AxisPID(Strict):
    """PID per sensor axis: u = kp e + ki/s e + kd s/(1 + s/(2 pi f_d)) e, e = r - y (um -> V)."""

    kp_v_per_um: Pos
    ki_v_per_um_s: NonNeg
    kd_v_s_per_um: NonNeg
    derivative_lowpass_hz: Pos = 800.0


class PIDSpec(Strict):
    front: AxisPID = AxisPID(kp_v_per_um=0.015, ki_v_per_um_s=0.3, kd_v_s_per_um=2e-5, derivative_lowpass_hz=500.0)
    rear: AxisPID = AxisPID(kp_v_per_um=0.015, ki_v_per_um_s=0.3, kd_v_s_per_um=2e-5, derivative_lowpass_hz=500.0)
    sensor_to_actuator_deg: float = 45.0


class PIDStage(AxisPID):
    type: Literal["pid"]


class LeadLagStage(Strict):
    """gain (1 + s/w_z) / (1 + s/w_p)."""

    type: Literal["lead_lag"]
    f_zero_hz: Pos
    f_pole_hz: Pos
    gain: float = 1.0


class LowpassStage(Strict):
    """Second-order low-pass w^2 / (s^2 + 2 zeta w s + w^2)."""

    type: Literal["lowpass2"]
    f_hz: Pos
    zeta: Pos = 0.7


class NotchStage(Strict):
    """(s^2 + 2 zeta_zero w s + w^2) / (s^2 + 2 zeta_pole w s + w^2): depth set by the ratio."""

    type: Literal["notch"]
    f_hz: Pos
    zeta_zero: NonNeg = 0.02
    zeta_pole: Pos = 0.3


class GainStage(Strict):
    type: Literal["gain"]
    k: float


FilterStage = Annotated[Union[PIDStage, LeadLagStage, LowpassStage, NotchStage, GainStage], Field(discriminator="type")]


class ChainController(Strict):
    """Per-axis series chain (front stages for x1, y1; rear for x2, y2), then the rotation from
    sensor (x, y) to actuator (v, w) axes.  Each stage is discretised by Tustin, pre-warped at its
    own corner or notch frequency."""

    kind: Literal["chain"]
    front: list[FilterStage] = Field(min_length=1)
    rear: list[FilterStage] = Field(min_length=1)
    sensor_to_actuator_deg: float = 45.0


class FileController(Strict):
    """Any discrete 4x4 state space (A, B, C, D, dt) from .npz/.mat/.h5.  ``input`` states its
    sign convention: ``error`` (e = r - y -> u) or ``measurement`` (y -> u, i.e. u = K y);
    an .h5 file may state it in an attribute ``input`` instead."""

    kind: Literal["file"]
    path: str
    system: str | None = None
    input: Literal["error", "measurement"] | None = None


InitialController = Annotated[Union[ChainController, FileController], Field(discriminator="kind")]


class PRBSSpec(Strict):
    amplitude_v: Pos = 0.3
    register_bits: Annotated[int, Field(ge=3, le=31)] = 11
    clock_divider: Annotated[int, Field(ge=1, le=100)] = 3
    duration_s: Pos = 6.0
    settle_s: NonNeg = 0.3
    seed: int = 1
    validation_duration_s: Pos = 3.0
    validation_seed: int = 2


class SweepSpec(Strict):
    f_min_hz: Pos = 10.0
    f_max_hz: Pos = 3000.0
    n_freq: Annotated[int, Field(ge=3, le=400)] = 100
    amplitude_v: Pos = 0.3
    settle_s: NonNeg = 0.03
    measure_s: Pos = 0.05
    seed: int = 3

    @model_validator(mode="after")
    def _band(self):
        if self.f_max_hz <= self.f_min_hz:
            raise ValueError("f_max_hz must be above f_min_hz")
        return self


class ExperimentSpec(Strict):
    """The controller that levitates the rotor during the experiments: ``controller`` (a filter
    chain or a file) when given, else the decentralised ``pid``."""

    pid: PIDSpec = PIDSpec()
    controller: InitialController | None = None
    prbs: PRBSSpec = PRBSSpec()
    sweep: SweepSpec = SweepSpec()
    # a second PRBS record with the rotor spinning at the largest plant speed (bench and FE plants),
    # for a model at speed (the AFC's convergence prediction there; the standstill model has no
    # gyroscopics)
    prbs_at_speed: bool = True


# ---------------------------------------------------------------- identify -------------------
class IdentifySpec(Strict):
    """MIMO ARX on the closed-loop PRBS record, realised in observer form, optionally reduced to
    ``order`` states (balanced truncation of the stable part, unstable part exact)."""

    na: Annotated[int, Field(ge=1, le=60)] = 20
    nb: Annotated[int, Field(ge=1, le=60)] = 20
    nk: Annotated[int, Field(ge=1, le=10)] = 2
    order: Annotated[int, Field(ge=4, le=400)] | None = 18
    frd_band_hz: tuple[Pos, Pos] = (10.0, 2500.0)


# ---------------------------------------------------------------- stabilise ------------------
class LQGiSearch(Strict):
    """Candidate LQGi tunings: log10 bounds of the weights, searched at random and polished by
    Nelder-Mead; candidates are ranked by FRD- and model-based sensitivity, never by the truth."""

    log10_q_i: tuple[float, float] = (-6.0, -1.0)
    log10_r_u: tuple[float, float] = (2.0, 6.0)
    log10_w_u: tuple[float, float] = (-3.0, 2.0)
    log10_v_y: tuple[float, float] = (-2.0, 2.0)
    log10_w_state: tuple[float, float] = (-9.0, -3.0)
    log10_rear_q_y: tuple[float, float] = (-1.5, 1.5)
    log10_rear_r_u: tuple[float, float] = (-1.5, 1.5)
    log10_q_dy: tuple[float, float] = (-2.0, 3.0)
    n_random: Annotated[int, Field(ge=1, le=5000)] = 200
    n_polish: Annotated[int, Field(ge=0, le=10)] = 2
    polish_evals: Annotated[int, Field(ge=0, le=5000)] = 250
    seed: int = 0


class ControllerGoal(Strict):
    bandwidth_min_hz: Pos
    search: LQGiSearch = LQGiSearch()


class StabiliseSpec(Strict):
    lqgi: ControllerGoal = ControllerGoal(bandwidth_min_hz=16.0)
    liftoff: ControllerGoal = ControllerGoal(bandwidth_min_hz=5.0, search=LQGiSearch(seed=1))
    mode_shift_fraction: Annotated[float, Field(ge=0, lt=0.5)] = 0.1
    nyquist_phase_max_deg: Annotated[float, Field(gt=0, le=90)] = 45.0
    sensitivity_target_db: Pos = 8.0
    sensitivity_gate_db: Pos = 9.5
    handover_s: Pos = 0.2


# ---------------------------------------------------------------- detect (ch. 3, 4.3) --------
class GTDFSpec(Strict):
    """Weights of the game (3.24); only Q / gamma, V and N matter (scaling gamma and Q together
    leaves L unchanged).  Thesis defaults are gamma = Q = 1e-5, V = 0.7, N = 1."""

    gamma: Pos = 1.0e-5
    q: Pos = 1.0e-6
    v: Pos = 0.7
    n: Pos = 1.0e-6
    gain_form: Literal["predictor", "printed"] = "predictor"
    algorithm1_threshold: Pos = 1.0e-6


class UIOSpec(Strict):
    """Direct UIO (3.2-3.14): K_1 by a discrete LQR on (A_1^T, C^T) with these weights."""

    lqr_q: Pos = 1.0
    lqr_r: Pos = 1.0e-3
    case1_channels: list[Annotated[int, Field(ge=1, le=4)]] = [1, 2]
    existence_tolerance: Pos = 1.0e-6


class EstimatorSpec(Strict):
    """H2 model-matching estimator on each residual (eq. 4.13 form, fixed-lag smoother)."""

    delay_samples: Annotated[int, Field(ge=0, le=400)] = 20
    bandwidth_hz: Pos = 100.0  # fault weight W_f: first-order low-pass
    fault_rms_v: Pos = 0.1  # fault level the weights are scaled to
    nuisance_ratio: Pos = 1.0  # nuisance level relative to the target fault
    noise_weight_um: Pos = 0.5  # noise level the H2 weights assume (sensor noise 0.05 um plus model mismatch)
    reduce_tolerance: Pos = 1.0e-3


class DecisionSpec(Strict):
    """eq. 4.21: beta_i = [||r_i|| >= eps_i], alpha_i = moving average (window k) of beta_i."""

    healthy_duration_s: Pos = 2.0
    safety_factor: Annotated[float, Field(ge=1.0)] = 3.5
    window_samples: Annotated[int, Field(ge=1, le=10000)] = 100
    # norm over the last N samples (1: the instantaneous norm of eq. 4.21); 250 = half a period at 20 Hz
    norm_window_samples: Annotated[int, Field(ge=1, le=10000)] = 250
    alarm_level: Annotated[float, Field(gt=0, le=1)] = 0.5  # a detector fires when alpha_i >= this
    arm_s: NonNeg = 0.2  # start-up time ignored by the decision (filter transients)
    seed: int = 21
    model_noise_std_um: Pos = 0.05  # sensor noise of the model-based healthy run (file / measured plants only)


class DetectSpec(Strict):
    gtdf: GTDFSpec = GTDFSpec()
    uio: UIOSpec = UIOSpec()
    estimator: EstimatorSpec = EstimatorSpec()
    decision: DecisionSpec = DecisionSpec()
    band_hz: tuple[Pos, Pos] = (1.0, 100.0)  # where the decoupling metrics are taken


class FaultSignal(Strict):
    """Multi-tone actuator fault on one input channel: sum of amplitude_v[k] sin(2 pi f_k t + phase_k)."""

    channel: Annotated[int, Field(ge=1, le=4)]
    tones_hz: list[Pos]
    amplitude_v: list[Pos]
    phase_deg: list[float] | None = None

    @model_validator(mode="after")
    def _same_length(self):
        if len(self.tones_hz) != len(self.amplitude_v) or (self.phase_deg is not None and len(self.phase_deg) != len(self.tones_hz)):
            raise ValueError("tones_hz, amplitude_v (and phase_deg) must have the same length")
        return self


def _case1_faults():
    return [FaultSignal(channel=1, tones_hz=[4.0, 13.0], amplitude_v=[0.2, 0.1]),
            FaultSignal(channel=2, tones_hz=[7.0, 23.0], amplitude_v=[0.15, 0.1])]


def _case2_faults():
    return _case1_faults() + [FaultSignal(channel=3, tones_hz=[5.0, 17.0], amplitude_v=[0.1, 0.05]),
                              FaultSignal(channel=4, tones_hz=[9.0, 29.0], amplitude_v=[0.1, 0.05])]

# ---------------------------------------------------------------- invert (ch. 5.5, 6.3) -------
class DOBCSpec(Strict):
    """The DOBC of ch. 4 (Youla parameterisation of the LQGi): H-infinity inversion estimators with
    resonant weights at the disturbance frequencies and a second-order high-frequency penalty."""

    estimator: Literal["q0", "bank"] = "q0"  # MIMO Q_0 of eq. 4.9, or the decoupled F_i of eq. 4.13
    tones_hz: list[Pos] = [20.0, 40.0, 80.0]
    peak: Pos = 40.0  # weight W at the tones
    zeta: Pos = 0.05
    wu: Pos = 0.5  # W_u = wu (1 + s/w_u)^2 / (1 + s/(sqrt(ratio) w_u))^2
    fu_hz: Pos = 150.0
    wu_ratio: Annotated[float, Field(gt=1.0)] = 1000.0
    rho: Pos = 0.1  # residual noise weight
    reduce_tolerance: Pos = 1.0e-3
    alpha_grid: list[Annotated[float, Field(ge=0, le=1)]] = [0.25, 0.5, 0.75]
    band_hz: tuple[Pos, Pos] = (10.0, 100.0)


class InvertSpec(Strict):
    """Plant inversion with a delay, eq. 5.37 with M = 1: F_R for each delay, H-infinity (SLICOT
    SB10DD with gamma bisection, certified by a Nevanlinna-Pick bound) and H2 (Riccati, exact)."""

    delays: list[Annotated[int, Field(ge=1, le=60)]] = [1, 3, 5, 10, 20]
    configuration: Literal[1, 2] = 1  # 1: G_ur1 (r at the integrators), 2: G_ur2 (r at the plant input)
    method: Literal["hinf", "h2"] = "hinf"
    hinf_eps: Pos = 1.0e-6  # regularisation of the H-infinity problem (D12 full rank)
    h2_eps: Pos = 1.0e-5  # regularisation of the H2 problem
    bisection_rtol: Pos = 1.0e-4
    reduce_tolerance: Pos = 0.01  # reduced F_R keeps ||E||_inf within (1 + this) of the unreduced
    recheck_points: Annotated[int, Field(ge=100, le=200000)] = 4000  # uniform grid for the recheck of the exact norm
    # the reference model M of eq. 5.37: "one" (M = 1, the thesis's choice for configuration 1);
    # "lowpass", the zero-phase N(z) N(z^-1) of Remark 5 (FIR N of lowpass_taps taps, d >= taps - 1),
    # which lowers F_R's high-frequency gain (H-infinity method, configuration 1); or "highpass",
    # the DC blocker M = (1 + a)/2 (z - 1)/(z - a) with its corner at highpass_corner_hz
    # (H-infinity, configuration 2: G_ur2(1) = 0 leaves no H-infinity optimum with M = 1)
    reference: Literal["one", "lowpass", "highpass"] = "one"
    lowpass_cutoff_hz: Pos = 1500.0
    lowpass_taps: Annotated[int, Field(ge=3, le=61)] = 9
    highpass_corner_hz: Pos = 2.0
    # configuration 2 leaves F(1) free (G_ur2(1) = 0 = M(1)); this eps bounds ||F||_inf <= gamma / eps
    hinf_eps_config2: Pos = 1.0e-2
    dobc: DOBCSpec = DOBCSpec()


# ---------------------------------------------------------------- afc (ch. 5, 6) --------------
class AFCSpec(Strict):
    """IAFC design (configuration 1: the AFC signal at the LQGi integrators, minimising the control
    command): the delay d among the F_R of ``invert.h5`` and the gain mu, from the closed-loop
    dominant pole over the speed range with the actual inversion error."""

    # 1: the AFC signal at the LQGi integrators (G_ur1); 2: at the plant input (G_ur2); the same
    # as invert.configuration, whose F_R it uses
    configuration: Literal[1, 2] = 1
    # "u": minimise the control command (automation balancing, G = G_ur1); "y": minimise the
    # measured position (imbalance compensation, G = G_yr1, its own F_R from invert)
    objective: Literal["u", "y"] = "u"
    speed_min_hz: Pos = 20.0
    speed_max_hz: Pos | None = None  # None: the largest speed of the plant recipe
    n_speeds: Annotated[int, Field(ge=2, le=200)] = 16
    gain_margin: Annotated[float, Field(gt=1.0)] = 2.0  # mu <= mu_bar / gain_margin
    advance_samples: Annotated[int, Field(ge=0)] = 0  # d1; the adaptation delay is d2 = d - d1
    # the chirp analysis of ch. 5.7 (Theorem 5): a linear ramp 0 -> speed_max in this time
    chirp_ramp_s: Pos = 5.0


# ---------------------------------------------------------------- verify ---------------------
class LevitateScenario(Strict):
    kind: Literal["levitate"] = "levitate"
    name: str = "levitate"
    controller: Literal["initial"] = "initial"  # the experiment controller (PID, chain or file)
    lift_s: Pos = 0.3
    hold_s: Pos = 2.0
    centre_tolerance_um: Pos = 5.0
    lift_margin_um: Pos = 20.0  # lifted = both touchdown gaps this far inside the clearance
    seed: int = 11


class LiftoffLQGiScenario(Strict):
    """Lift from the touchdown bearings with the lift-off LQGi, hand over to the LQGi, hold."""

    kind: Literal["liftoff_lqgi"] = "liftoff_lqgi"
    name: str = "liftoff_lqgi"
    lift_s: Pos = 0.3
    settle_s: Pos = 0.3  # after the lift, before the hand-over starts
    hold_s: Pos = 1.5
    steady_error_um: Pos = 1.0  # |mean position| over the last 0.5 s
    lift_margin_um: Pos = 20.0
    seed: int = 12


class StepForceScenario(Strict):
    """A step force at one bearing while levitated with the LQGi; the integrators return the
    rotor to the centre."""

    kind: Literal["step_force"] = "step_force"
    name: str = "step_force"
    axis: Annotated[int, Field(ge=1, le=4)] = 1  # 1..4 = front v, front w, rear v, rear w
    force_n: float = 50.0
    step_at_s: Pos = 0.2
    duration_s: Pos = 1.5
    settle_band_um: Pos = 1.0
    steady_error_um: Pos = 0.5
    settling_time_max_s: Pos = 0.5
    seed: int = 13


class FaultScenario(Strict):
    """Thesis ch. 3.4: faults injected into the actuator channels with the LQGi in the loop.

    ``plant: model`` runs the identified design model (linear, no noise: Fig. 3.1), ``truth`` the
    nonlinear high-order bench plant with sensor noise (Figs. 3.2-3.4)."""

    kind: Literal["fault"] = "fault"
    name: str = "fault_case1_robust"
    plant: Literal["model", "truth"] = "truth"
    faults: list[FaultSignal] = Field(default_factory=_case1_faults)
    onset_s: Pos = 0.5
    duration_s: Pos = 2.0
    score_after_s: NonNeg = 0.3  # NRMSE over [onset + this, end]
    direct_uio_nrmse_max: Pos | None = None  # gate on the direct UIO (fault_case1_ideal)
    gtdf_nrmse_max: Pos | None = None  # gate on the GTDF estimators
    gtdf_better_than_direct: bool = False
    isolation: bool = True  # each detector fires for its own channel only
    detection_delay_max_s: Pos = 0.05  # onset -> beta_i = 1, for every faulty channel
    direct_uio_expected: Literal["exists", "absent", "any"] = "any"
    seed: int = 31


class HealthyScenario(Strict):
    """Noise only, LQGi at standstill on the truth plant: no detector may fire."""

    kind: Literal["healthy"] = "healthy"
    name: str = "healthy"
    duration_s: Pos = 10.0
    seed: int = 32


class SpinScenario(Strict):
    """Thesis ch. 6.4: unbalance and runout through a speed profile, LQGi alone against the AFCs.

    ``profile: ramp`` spins up linearly to ``speed_hz`` in ``ramp_s``, holds ``hold_s`` and spins
    down (Figs. 6.16-6.19); ``constant`` holds ``speed_hz`` from the start (the rotor spun up
    beforehand) and switches the AFC on at ``afc_on_s`` (decay, Fig. 6.15)."""

    kind: Literal["spin"] = "spin"
    name: str = "spin_500hz"
    profile: Literal["ramp", "constant"] = "ramp"
    speed_hz: Pos = 500.0
    ramp_s: Pos = 5.0
    hold_s: Pos = 6.0
    afc_on_s: NonNeg = 0.0
    noise_std_um: NonNeg = 0.5  # ch. 6.4
    runs: list[Literal["iafc", "iafc_double", "gafc_mm", "gafc_fx", "gafc_mm_normalised", "gafc_fx_normalised"]] = [
        "gafc_mm", "gafc_fx", "iafc"]
    hold_reduction_min_db: Pos | None = 40.0  # IAFC, synchronous control effort at constant speed
    ramp_reduction_min_db: Pos | None = 10.0  # IAFC during the ramps, and better than every GAFC
    harmonic2_reduction_min_db: Pos | None = None  # double-tone IAFC on the 2x harmonic
    all_runs_reduction_min_db: Pos | None = None  # every run (gafc_realisations)
    decay_check: bool = True  # a constant-speed IAFC switch-on, decay against the predicted pole (reported)
    decay_gate: bool = True  # gate the decay rate on decay_tolerance
    decay_tolerance: Pos = 0.1
    seed: int = 41


class Disturbance(Strict):
    channel: Annotated[int, Field(ge=1, le=4)]
    freq_hz: Pos
    amplitude_v: Pos


class DOBCScenario(Strict):
    """Thesis ch. 4.5 (Figs. 4.10, 4.11): sinusoidal input disturbances at standstill, LQGi alone
    against LQGi + the integrated DOBC and fault detection."""

    kind: Literal["dobc"] = "dobc"
    name: str = "dobc_20hz"
    disturbances: list[Disturbance] = Field(default_factory=lambda: [Disturbance(channel=1, freq_hz=20.0, amplitude_v=0.2),
                                                                     Disturbance(channel=2, freq_hz=20.0, amplitude_v=0.2)])
    onset_s: Pos = 0.5
    duration_s: Pos = 3.0
    score_window_s: Pos = 1.0  # output tones over the last second
    transient_s: Pos = 0.3  # activation transient: detectors settle and the bound applies here
    reduction_min_db: Pos = 20.0
    # peak |y| while the DOBC switches on, relative to LQGi alone in the same window (<= 1: the
    # activation never makes the response worse than not compensating)
    transient_max_ratio: Pos = 1.0
    seed: int = 51


Scenario = Annotated[Union[LevitateScenario, LiftoffLQGiScenario, StepForceScenario, FaultScenario, HealthyScenario,
                           SpinScenario, DOBCScenario],
                     Field(discriminator="kind")]


class VerifySpec(Strict):
    scenarios: list[Scenario] = Field(default_factory=lambda: [LevitateScenario(), LiftoffLQGiScenario(), StepForceScenario()])


# ---------------------------------------------------------------- recipe ---------------------
class Recipe(Strict):
    name: str = "bench-spindle"
    dt_s: Annotated[float, Field(gt=0, le=1e-2)] = 1e-4
    plant: PlantSpec = BenchPlant()
    experiment: ExperimentSpec = ExperimentSpec()
    identify: IdentifySpec = IdentifySpec()
    stabilise: StabiliseSpec = StabiliseSpec()
    detect: DetectSpec = DetectSpec()
    invert: InvertSpec = InvertSpec()
    afc: AFCSpec = AFCSpec()
    verify: VerifySpec = VerifySpec()

    @model_validator(mode="after")
    def _configurations_agree(self):
        inv, afc = self.invert, self.afc
        if afc.configuration != inv.configuration:
            raise ValueError(f"afc.configuration = {afc.configuration} but invert.configuration = {inv.configuration}: "
                             f"the AFC uses the F_R that invert designs, so the two must be equal")
        if inv.reference == "highpass" and (inv.configuration != 2 or inv.method != "hinf"):
            raise ValueError("invert.reference: highpass is built for invert.configuration: 2 with invert.method: hinf "
                             f"(got configuration {inv.configuration}, method {inv.method})")
        if inv.reference == "lowpass" and inv.configuration != 1:
            raise ValueError("invert.reference: lowpass is built for invert.configuration: 1")
        if afc.configuration == 2 and afc.objective != "u":
            raise ValueError("afc.objective: y (imbalance compensation) is built for configuration 1 only")
        return self

    @model_validator(mode="after")
    def _scenarios_need_a_truth_plant(self):
        if self.verify.scenarios and self.plant.source in ("file", "measured"):
            raise ValueError(
                f"verify.scenarios: the scenarios run on a nonlinear truth plant (plant.source bench or fe); "
                f"with plant.source = {self.plant.source} set verify.scenarios: []")
        return self


def section_sha256(*parts: BaseModel | float | str) -> str:
    """Hash of the recipe sections a stage depends on (canonical JSON)."""
    blob = json.dumps(
        [p.model_dump(mode="json") if isinstance(p, BaseModel) else p for p in parts],
        sort_keys=True,
        separators=(",", ":"),
    )
    return hashlib.sha256(blob.encode()).hexdigest()


def _format_errors(path: Path, err: ValidationError) -> str:
    lines = []
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"]) or "(top level)"
        got = e.get("input")
        got_s = "" if isinstance(got, (dict, list)) else f" (got {got!r})"
        lines.append(f"  {loc}: {e['msg']}{got_s}")
    return f"{path}: invalid recipe:\n" + "\n".join(lines)


def _existing(recipe_path: Path, key: str, value: str) -> str:
    p = Path(value)
    if not p.is_absolute():
        p = recipe_path.parent / p
    if not p.is_file():
        raise RecipeError(f"{recipe_path}: {key}: file not found: {p}")
    return str(p.resolve())


def load_recipe(path: str | Path) -> Recipe:
    """Read and validate a recipe; any problem raises RecipeError naming file and key path."""
    path = Path(path)
    if not path.is_file():
        raise RecipeError(f"{path}: recipe file not found")
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise RecipeError(f"{path}: not valid YAML: {exc}") from None
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise RecipeError(f"{path}: expected a mapping of recipe sections at the top level")
    try:
        recipe = Recipe.model_validate(raw)
    except ValidationError as exc:
        raise RecipeError(_format_errors(path, exc)) from None
    keys = {FilePlant: ["path"], MeasuredPlant: ["prbs_path", "validation_path", "sweep_path"]}.get(type(recipe.plant), [])
    upd = {}
    for k in keys:
        upd[k] = _existing(path, f"plant.{k}", getattr(recipe.plant, k))
    if isinstance(recipe.plant, FEPlant):
        upd["fe"] = recipe.plant.fe.model_copy(update={"path": _existing(path, "plant.fe.path", recipe.plant.fe.path)})
    if upd:
        recipe = recipe.model_copy(update={"plant": recipe.plant.model_copy(update=upd)})
    c = recipe.experiment.controller
    if isinstance(c, FileController):
        p = _existing(path, "experiment.controller.path", c.path)
        exp = recipe.experiment.model_copy(update={"controller": c.model_copy(update={"path": p})})
        recipe = recipe.model_copy(update={"experiment": exp})
    return recipe
