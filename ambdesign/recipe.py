"""Recipes: one YAML file per design, validated by pydantic models (units in the field names).

The defaults reproduce the bench spindle of thesis ch. 2; ``recipes/ambs.yaml`` spells them out.
Every field carries a ``description``; :func:`explain` prints it for a dotted key (``amb check
--explain KEY``).  Rules that relate several keys of the recipe live here as model validators,
so a bad combination is rejected when the recipe is loaded, before any stage runs.
"""

from __future__ import annotations

import difflib
import hashlib
import json
import re
import types
import typing
from pathlib import Path
from typing import Annotated, Literal, Union

import annotated_types as at
import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Discriminator, Field, Tag, ValidationError, model_validator
from pydantic.fields import FieldInfo

from .errors import RecipeError

Pos = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNeg = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Real = Annotated[float, Field(allow_inf_nan=False)]
# a random seed (numpy's generators reject negative seeds)
Seed = Annotated[int, Field(ge=0, le=2**32 - 1)]
# simulated time spans: 600 s is 6 million samples at 10 kHz; longer records only allocate and wait
MAX_SPAN_S = 600.0
Span = Annotated[float, Field(gt=0, le=MAX_SPAN_S, allow_inf_nan=False)]
NonNegSpan = Annotated[float, Field(ge=0, le=MAX_SPAN_S, allow_inf_nan=False)]
# what one recipe may ask to simulate and allocate (estimated before anything runs: Recipe._resources)
MAX_RECORD_SAMPLES = 1e7
MAX_TOTAL_SAMPLES = 5e7
MAX_ARX_BYTES = 2e9
MAX_MESH_NODES = 1500


def _D(text: str, default=..., **kw) -> FieldInfo:
    """``Field`` with a description (keeps the call sites short)."""
    return Field(default, description=text, **kw)


def _F(text: str) -> FieldInfo:
    """A field naming a user's input file: its *contents* enter the key of the stage that reads
    it (:func:`canonical`), so editing the file re-runs that stage."""
    return Field(..., description=text, json_schema_extra={"input_file": True})


def _is_file_field(fi: FieldInfo) -> bool:
    return isinstance(fi.json_schema_extra, dict) and bool(fi.json_schema_extra.get("input_file"))


def input_files(value, prefix: str = "") -> list[tuple[str, str]]:
    """(dotted key, path) of every input-file field below a recipe value."""
    out = []
    if isinstance(value, BaseModel):
        for name, fi in type(value).model_fields.items():
            v = getattr(value, name)
            if _is_file_field(fi) and isinstance(v, str):
                out.append((f"{prefix}{name}", v))
            else:
                out += input_files(v, f"{prefix}{name}.")
    elif isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            out += input_files(v, f"{prefix}[{i}].")
    return out


def canonical(value, digest):
    """The JSON form of a recipe value with each input-file path replaced by ``{"sha256":
    digest(path)}``: the key follows the file's contents, not its name or place."""
    if isinstance(value, BaseModel):
        out = value.model_dump(mode="json")
        for name, fi in type(value).model_fields.items():
            v = getattr(value, name)
            if _is_file_field(fi) and isinstance(v, str):
                out[name] = {"sha256": digest(v)}
            elif isinstance(v, BaseModel) or (isinstance(v, (list, tuple)) and any(isinstance(x, BaseModel) for x in v)):
                out[name] = canonical(v, digest)
        return out
    if isinstance(value, (list, tuple)):
        return [canonical(v, digest) for v in value]
    return value


def _band(key: str, lo: float, hi: float, strict: bool = True):
    if (hi <= lo) if strict else (hi < lo):
        rel = "above" if strict else "at least"
        raise ValueError(f"{key}: upper end {hi:g} must be {rel} the lower end {lo:g} (expected (low, high))")


def _bool_ok(tp) -> bool:
    """Whether a field annotated ``tp`` may hold a YAML ``true``/``false``."""
    o, a = typing.get_origin(tp), typing.get_args(tp)
    if tp is bool or tp is typing.Any:
        return True
    if o is Annotated:
        return _bool_ok(a[0])
    if o is Literal:
        return any(isinstance(x, bool) for x in a)
    if o in (Union, types.UnionType):
        return any(_bool_ok(x) for x in a)
    return False


def _bare(tp):
    """``tp`` without its ``Annotated`` metadata."""
    return typing.get_args(tp)[0] if typing.get_origin(tp) is Annotated else tp


def _bool_for_number(tp, v) -> bool:
    """Whether ``v`` (or an item of it) is a bool where ``tp`` expects a number.  Pydantic's lax
    mode takes ``true`` as 1 for int and float fields; a recipe that writes ``substeps: true`` means
    something else, so it is refused (strict mode would also refuse the YAML lists of tuple
    fields, hence this check instead)."""
    tp = _bare(tp)
    o, a = typing.get_origin(tp), typing.get_args(tp)
    if isinstance(v, bool):
        return not _bool_ok(tp)
    if not isinstance(v, (list, tuple)):
        return False
    if o in (Union, types.UnionType):  # refused only if every list-like member would read the bool as a number
        seqs = [x for x in a if typing.get_origin(_bare(x)) in (list, tuple)]
        return bool(seqs) and all(_bool_for_number(x, v) for x in seqs)
    if o is list:
        return any(_bool_for_number(a[0], x) for x in v)
    if o is tuple:
        items = [a[0]] * len(v) if len(a) == 2 and a[1] is Ellipsis else list(a)
        return any(_bool_for_number(t, x) for t, x in zip(items, v))
    return False


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    @model_validator(mode="before")
    @classmethod
    def _no_bool_numbers(cls, data):
        if isinstance(data, dict):
            for k, v in data.items():
                fi = cls.model_fields.get(k) if isinstance(k, str) else None
                if fi is not None and _bool_for_number(fi.annotation, v):
                    raise ValueError(f"{k}: expected a number, got {v!r} (YAML true/false is not a number here; "
                                     "write the value, e.g. 1 or 0.5)")
        return data


# ---------------------------------------------------------------- plant ----------------------
class SegmentSpec(Strict):
    """One cylindrical shaft segment of the bench rotor (thesis ch. 2), from the tool end."""

    length_m: Pos = _D("Axial length of the segment (m); the segments laid end to end give the shaft length.")
    diameter_m: Pos = _D("Outer diameter of the segment (m); sets its mass, inertia and bending stiffness.")


class DiskSpec(Strict):
    """A rigid disk (tool holder, bearing or motor laminations) lumped onto the shaft."""

    name: str = _D("Name of the disk; plant.unbalance.disk refers to it.")
    position_m: NonNeg = _D("Axial position of the disk centre from the tool end (m); must lie on the shaft.")
    mass_kg: Pos = _D("Mass of the disk (kg); lowers the bending frequencies near it.")
    ip_kgm2: NonNeg = _D("Polar moment of inertia (kg m^2); scales the gyroscopic coupling with spin speed.")
    id_kgm2: NonNeg = _D("Diametral (transverse) moment of inertia (kg m^2); sets the tilt-mode frequencies.")


class RotorSpec(Strict):
    """Timoshenko beam model of the bench rotor (thesis ch. 2), reduced to its lowest modes."""

    segments: list[SegmentSpec] = Field(
        default_factory=lambda: [
            SegmentSpec(length_m=0.052, diameter_m=0.031),
            SegmentSpec(length_m=0.0875, diameter_m=0.051),
            SegmentSpec(length_m=0.187, diameter_m=0.0665),
            SegmentSpec(length_m=0.0875, diameter_m=0.051),
            SegmentSpec(length_m=0.0416, diameter_m=0.031),
        ],
        min_length=1,
        description="Shaft segments from the tool end to the rear end; their lengths add up to the shaft length "
                    "that every axial position must lie within.",
    )
    disks: list[DiskSpec] = Field(
        default_factory=lambda: [
            DiskSpec(name="tool_holder", position_m=0.0, mass_kg=0.88, ip_kgm2=1.76e-3, id_kgm2=1.32e-3),
            DiskSpec(name="front_bearing_rotor", position_m=0.09575, mass_kg=0.6, ip_kgm2=6e-4, id_kgm2=4e-4),
            DiskSpec(name="motor_rotor", position_m=0.233, mass_kg=2.38, ip_kgm2=2.38e-3, id_kgm2=2.86e-3),
            DiskSpec(name="rear_bearing_rotor", position_m=0.37025, mass_kg=0.5, ip_kgm2=5e-4, id_kgm2=3.5e-4),
        ],
        description="Rigid disks mounted on the shaft (tool holder, bearing rotors, motor rotor).",
    )
    youngs_modulus_pa: Pos = _D("Young's modulus of the shaft material (Pa); stiffer raises the bending modes.", 210e9)
    density_kgm3: Pos = _D("Density of the shaft material (kg/m^3).", 7850.0)
    max_element_m: Pos = _D("Longest beam element of the FE mesh (m); smaller is more accurate and slower.", 0.02)
    modal_damping: Annotated[float, Field(ge=0, lt=1)] = _D(
        "Modal damping ratio of every flexible mode (dimensionless); lower gives sharper resonances.", 0.005)
    n_modes_per_plane: Annotated[int, Field(ge=2, le=60)] = _D(
        "Modes kept per bending plane in the truth plant (2 rigid-body plus flexible); more is a higher-order plant.", 22)


class BearingSpec(Strict):
    """One radial magnetic bearing (thesis ch. 2: front 1400 N, rear 600 N), linearised at the bias."""

    position_m: NonNeg = _D("Axial position of the bearing centre from the tool end (m); must lie on the shaft.")
    capacity_n: Pos = _D("Load capacity of the bearing (N) at full current; sets the force constant.")
    air_gap_m: Pos = _D("Nominal air gap (m); a smaller gap gives a larger negative stiffness (more unstable plant).", 5e-4)
    bias_current_a: Pos = _D("Bias current of the coils (A); the operating point of the linearisation.", 2.5)


class AmplifierSpec(Strict):
    """The current-mode PWM power amplifiers (thesis ch. 2)."""

    bandwidth_hz: Pos = _D("Closed-loop bandwidth of the current amplifier (Hz); lower adds phase lag.", 1500.0)
    gain_a_per_v: Pos = _D("Transconductance from command voltage to coil current (A/V).", 0.5)
    command_limit_v: Pos = _D("Saturation of the command voltage (V); the experiments fail if it is reached.", 10.0)
    current_limit_a: Pos | None = _D(
        "Largest control current deviation (A); None: the bias current (coil current never negative).", None)


class SensorSpec(Strict):
    """The four eddy-current position sensors at the two rotor ends (thesis ch. 2)."""

    positions_m: tuple[NonNeg, NonNeg] = _D(
        "Axial positions of the front and rear sensor planes (m); sensor/actuator non-collocation sets the modes' signs.",
        (0.0, 0.4556))
    noise_std_um: NonNeg = _D("Standard deviation of the white sensor noise (um), per sample.", 0.05)
    lowpass_hz: Pos = _D("Corner of the sensor's anti-alias low-pass (Hz).", 5000.0)


class TouchdownSpec(Strict):
    """The touchdown (backup) bearings that catch the rotor when it is not levitated."""

    clearance_um: Pos = _D("Radial clearance of the touchdown bearings (um); any gap beyond it is a touchdown.", 200.0)
    positions_m: tuple[NonNeg, NonNeg] = _D("Axial positions of the front and rear touchdown bearings (m).",
                                            (0.09575, 0.37025))
    contact_stiffness_n_per_m: Pos = _D("Contact stiffness when the rotor touches down (N/m).", 1e8)
    contact_damping_ns_per_m: NonNeg = _D(
        "Contact damping (N s/m); elastomer-mounted ball bearing, contact damping ratio about 0.4.", 2e4)


class UnbalanceSpec(Strict):
    """Mass unbalance and sensor runout, the synchronous disturbances of thesis ch. 6."""

    disk: str = _D("Name of the rotor disk that carries the unbalance (one of plant.rotor.disks).", "motor_rotor")
    eccentricity_um: NonNeg = _D("Mass eccentricity of that disk (um); the unbalance force grows with speed squared.", 2.0)
    phase_deg: Real = _D("Angular position of the unbalance (deg).", 30.0)
    second_harmonic_ratio: NonNeg = _D("Amplitude of the twice-per-revolution unbalance relative to the first.", 0.1)
    runout_um: NonNeg = _D("Sensor runout amplitude (um): a synchronous error in the measured position.", 1.0)
    runout_phase_deg: Real = _D("Angular position of the runout (deg).", -60.0)
    runout_second_harmonic_ratio: NonNeg = _D("Twice-per-revolution runout relative to the first harmonic.", 0.3)


class HousingSpec(Strict):
    """The spindle housing on elastic mounts, and the accelerometer on it (thesis Fig. 6.18:
    "the housing vibration was attenuated 35 dB at the spin frequency").

    A rigid body per bending plane (translation and tilt) on two mounts, driven one way by the
    reaction of the bearing and touchdown forces: the rotor's dynamics are those without a
    housing (valid while the housing is much heavier than the rotor and its mounts much softer
    than the bearings), so every other result is unchanged.  The accelerometer reads the mean
    housing acceleration over each sample (an averaging ADC) in x and y (m/s^2)."""

    mass_kg: Pos | None = _D(
        "Housing mass (kg); null (the default): 10 times the rotor's mass (stator, bearings and cooling jacket of a "
        "machine-tool spindle; the one-way coupling is then within about 10 %).", None)
    length_m: Pos | None = _D(
        "Housing length (m), centred on the shaft; its tilt inertia is mass * length^2 / 12 (a uniform tube); "
        "null: the shaft's length.", None)
    mount_positions_m: tuple[NonNeg, NonNeg] | None = _D(
        "Axial positions of the two elastic mounts (m); null: the two ends of the housing.", None)
    mount_frequency_hz: Pos = _D(
        "Natural frequency of the housing's translation on its mounts (Hz); 20 Hz is the static sag of 0.6 mm "
        "of elastomer machine mounts (f = sqrt(g / sag) / 2 pi), far below the bearings' rigid-body modes.", 20.0)
    mount_damping_ratio: Annotated[float, Field(ge=0, lt=1)] = _D(
        "Damping ratio of that translation (dimensionless); 0.05 is an elastomer's loss factor of 0.1 halved.", 0.05)
    accelerometer_position_m: NonNeg | None = _D(
        "Axial position of the accelerometer on the housing (m); null: at the front bearing (the tool end).", None)


class SpindlePhysics(Strict):
    """Everything around the rotor: bearings, amplifiers, sensors, touchdown, disturbances."""

    front_bearing: BearingSpec = _D("The front radial bearing (tool end).",
                                    BearingSpec(position_m=0.09575, capacity_n=1400.0))
    rear_bearing: BearingSpec = _D("The rear radial bearing.", BearingSpec(position_m=0.37025, capacity_n=600.0))
    amplifier: AmplifierSpec = _D("The power amplifiers (same for all four axes).", AmplifierSpec())
    sensors: SensorSpec = _D("The position sensors.", SensorSpec())
    touchdown: TouchdownSpec = _D("The touchdown bearings.", TouchdownSpec())
    unbalance: UnbalanceSpec = _D("Unbalance and runout.", UnbalanceSpec())
    gravity_m_per_s2: NonNeg = _D("Gravity along the sensor y axis (m/s^2); 0 for a vertical spindle.", 9.81)
    speeds_hz: list[NonNeg] = Field(
        default_factory=lambda: [0.0, 100.0, 250.0, 500.0], min_length=1,
        description="Spin speeds (Hz) at which the truth plant is linearised (gyroscopics); the largest one is the "
                    "at-speed PRBS speed and the default afc.speed_max_hz.")
    substeps: Annotated[int, Field(ge=1, le=32)] = _D(
        "Integration substeps of the nonlinear truth simulation per control sample; more is accurate and slower.", 4)
    housing: HousingSpec | None = _D(
        "The housing on elastic mounts and its accelerometer (housing vibration, thesis Fig. 6.18); null: none "
        "(the default of an FE rotor, whose housing the file does not describe).", None)


class BenchPlant(SpindlePhysics):
    """``source: bench``: the built-in bench spindle model (thesis ch. 2), rotor from ``rotor``."""

    source: Literal["bench"] = _D("Plant model: bench (the built-in spindle; the default when omitted).", "bench")
    rotor: RotorSpec = _D("The rotor geometry and material.", RotorSpec())
    housing: HousingSpec | None = _D(
        "The bench's housing on elastic mounts and its accelerometer (thesis Fig. 6.18); null: none.", HousingSpec())

    @model_validator(mode="after")
    def _disk_names(self):
        names = [d.name for d in self.rotor.disks]
        if self.unbalance.disk not in names:
            raise ValueError(f"unbalance.disk '{self.unbalance.disk}' is not one of the rotor disks {names}")
        return self

    @model_validator(mode="after")
    def _positions_on_shaft(self):
        length = sum(s.length_m for s in self.rotor.segments)
        places = [(f"plant.rotor.disks[{d.name}].position_m", d.position_m) for d in self.rotor.disks]
        places += [("plant.front_bearing.position_m", self.front_bearing.position_m),
                   ("plant.rear_bearing.position_m", self.rear_bearing.position_m)]
        places += [(f"plant.sensors.positions_m[{i}]", p) for i, p in enumerate(self.sensors.positions_m)]
        places += [(f"plant.touchdown.positions_m[{i}]", p) for i, p in enumerate(self.touchdown.positions_m)]
        bad = [f"{k} = {p:g}" for k, p in places if p > length + 1e-9]
        if bad:
            raise ValueError(f"{', '.join(bad)} lies beyond the end of the shaft: expected positions within "
                             f"[0, {length:g}] m (the sum of plant.rotor.segments lengths)")
        return self

    @model_validator(mode="after")
    def _mesh_size(self):
        r = self.rotor
        length = sum(sg.length_m for sg in r.segments)
        pts = sorted({0.0, length, *np.cumsum([sg.length_m for sg in r.segments]).round(9),
                      *[round(d.position_m, 9) for d in r.disks], self.front_bearing.position_m,
                      self.rear_bearing.position_m, *self.sensors.positions_m, *self.touchdown.positions_m})
        nodes = 1 + sum(max(1, int(np.ceil((b - a) / r.max_element_m - 1e-9))) for a, b in zip(pts[:-1], pts[1:]) if b > a)
        if nodes > MAX_MESH_NODES:
            raise ValueError(f"plant.rotor.max_element_m = {r.max_element_m:g} m meshes the {length:g} m shaft with "
                             f"{nodes} nodes (dense matrices of {2 * nodes} DOFs per plane, about "
                             f"{(2 * nodes) ** 2 * 8 * 6 / 1e9:.2g} GB): above {MAX_MESH_NODES} nodes; use a larger element")
        if r.n_modes_per_plane > 2 * nodes:
            raise ValueError(f"plant.rotor.n_modes_per_plane = {r.n_modes_per_plane} but the mesh has only {nodes} nodes "
                             f"({2 * nodes} modes per plane); lower it or plant.rotor.max_element_m")
        return self


class FEModelSpec(Strict):
    """A user's finite-element rotor: a .npz or .mat file with the free-free (no bearing)
    matrices M, K, G (gyroscopic, multiplied by the spin speed in rad/s), optionally C, and the
    node positions z (m).  DOF layouts: ``xy_theta`` = per node [x, y, theta_x, theta_y] (also
    ROSS's four-DOF elements), ``ross6`` = per node [x, y, z, alpha, beta, gamma] of which the
    lateral four are kept.  Bearings, sensors and touchdown bearings are placed by position (m)
    on FE nodes; the unbalance sits at ``unbalance_position_m`` with ``unbalance_mass_kg``."""

    path: str = _F("The FE model file (.npz or .mat with M, K, G, z, optionally C), relative to the recipe.")
    dof_layout: Literal["xy_theta", "ross6"] = _D(
        "DOF order per node: xy_theta = [x, y, theta_x, theta_y]; ross6 = [x, y, z, alpha, beta, gamma].", "xy_theta")
    n_modes_per_plane: Annotated[int, Field(ge=2, le=60)] = _D(
        "Modes kept per bending plane after modal reduction; more is a higher-order truth plant.", 16)
    modal_damping: Annotated[float, Field(ge=0, lt=1)] = _D(
        "Modal damping ratio used when the file has no C matrix (dimensionless).", 0.005)
    unbalance_position_m: NonNeg = _D("Axial position of the unbalance (m), snapped to an FE node.", 0.0)
    unbalance_mass_kg: Pos = _D("Mass that carries the unbalance eccentricity (kg); force = mass e Omega^2.", 1.0)
    # FE node indices (0-based) instead of positions, as FE codes number them; when given they
    # override front/rear_bearing.position_m, sensors.positions_m, touchdown.positions_m and
    # unbalance_position_m
    bearing_nodes: tuple[Annotated[int, Field(ge=0)], Annotated[int, Field(ge=0)]] | None = _D(
        "0-based FE node indices of the front and rear bearings; override front/rear_bearing.position_m.", None)
    sensor_nodes: tuple[Annotated[int, Field(ge=0)], Annotated[int, Field(ge=0)]] | None = _D(
        "0-based FE node indices of the front and rear sensors; override sensors.positions_m.", None)
    touchdown_nodes: tuple[Annotated[int, Field(ge=0)], Annotated[int, Field(ge=0)]] | None = _D(
        "0-based FE node indices of the touchdown bearings; override touchdown.positions_m.", None)
    unbalance_node: Annotated[int, Field(ge=0)] | None = _D(
        "0-based FE node index of the unbalance; overrides unbalance_position_m.", None)


class FEPlant(SpindlePhysics):
    """``source: fe``: the user's FE rotor with the bench bearings, sensors and amplifiers."""

    source: Literal["fe"] = _D("Plant model: fe (a finite-element rotor from a file).")
    fe: FEModelSpec = _D("The FE rotor file and how to place bearings, sensors and unbalance on it.")


class FilePlant(Strict):
    """A discrete 4x4 state space from a file (.npz, .mat: A, B, C, D, dt; .h5: the same
    datasets at the root or in the group ``system``, e.g. ``truth_0hz`` of a plant.h5)."""

    source: Literal["file"] = _D("Plant model: file (a linear discrete state space; verify runs its linear scenarios on it).")
    path: str = _F("The state-space file (.npz, .mat or .h5), relative to the recipe.")
    system: str | None = _D("Group of an .h5 file that holds A, B, C, D, dt (e.g. truth_0hz); None: the root.", None)
    noise_std_um: NonNeg = _D("Sensor noise added in the simulated experiments (um, standard deviation).", 0.05)


class MeasuredPlant(Strict):
    """Experiment records from a real rig (formats in the README and
    :mod:`ambdesign.bench.measured`), taken with the controller in ``experiment.pid``."""

    source: Literal["measured"] = _D("Plant model: measured (experiment records from a real rig).")
    prbs_path: str = _F("CSV record of the closed-loop PRBS experiment (identification data), relative to the recipe.")
    validation_path: str = _F("CSV record of the second PRBS experiment (validation data), relative to the recipe.")
    sweep_path: str = _F("CSV record of the sine sweep (FRD for validation and the sensitivity gate).")
    contact_path: str | None = _D(
        "CSV record (the prbs_path layout) of a PRBS on the commands with the rotor resting on its touchdown bearings "
        "and no controller (experiment.contact describes the experiment), relative to the recipe; stabilise checks "
        "the lift-off controller on its contact FRD (stabilise.liftoff_contact_model). None: no such record, the "
        "rigid contact model is used.", None, json_schema_extra={"input_file": True})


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

    kp_v_per_um: Pos = _D("Proportional gain (V/um); the main stiffness of the levitation.")
    ki_v_per_um_s: NonNeg = _D("Integral gain (V/(um s)); removes the static offset under gravity.")
    kd_v_s_per_um: NonNeg = _D("Derivative gain (V s/um); the damping of the rigid-body modes.")
    derivative_lowpass_hz: Pos = _D("Corner f_d of the derivative's low-pass (Hz); lower is quieter, more lag.", 800.0)


class PIDSpec(Strict):
    """The decentralised PID that levitates the rotor during the experiments (thesis ch. 2.1)."""

    front: AxisPID = _D("PID of the front sensor axes (x1, y1).",
                        AxisPID(kp_v_per_um=0.015, ki_v_per_um_s=0.3, kd_v_s_per_um=2e-5, derivative_lowpass_hz=500.0))
    rear: AxisPID = _D("PID of the rear sensor axes (x2, y2).",
                       AxisPID(kp_v_per_um=0.015, ki_v_per_um_s=0.3, kd_v_s_per_um=2e-5, derivative_lowpass_hz=500.0))
    sensor_to_actuator_deg: Real = _D("Rotation from the sensor (x, y) to the actuator (v, w) axes (deg).", 45.0)


class PIDStage(AxisPID):
    """``type: pid``: a PID stage of a filter chain (gains as in experiment.pid)."""

    type: Literal["pid"] = _D("Filter stage kind: pid.")


class LeadLagStage(Strict):
    """gain (1 + s/w_z) / (1 + s/w_p)."""

    type: Literal["lead_lag"] = _D("Filter stage kind: lead_lag.")
    f_zero_hz: Pos = _D("Zero frequency (Hz); below the pole gives phase lead, above gives lag.")
    f_pole_hz: Pos = _D("Pole frequency (Hz).")
    gain: Real = _D("DC gain of the stage (dimensionless).", 1.0)


class LowpassStage(Strict):
    """Second-order low-pass w^2 / (s^2 + 2 zeta w s + w^2)."""

    type: Literal["lowpass2"] = _D("Filter stage kind: lowpass2.")
    f_hz: Pos = _D("Natural frequency of the low-pass (Hz).")
    zeta: Pos = _D("Damping ratio of the low-pass; below 0.7 it peaks at f_hz.", 0.7)


class NotchStage(Strict):
    """(s^2 + 2 zeta_zero w s + w^2) / (s^2 + 2 zeta_pole w s + w^2): depth set by the ratio."""

    type: Literal["notch"] = _D("Filter stage kind: notch.")
    f_hz: Pos = _D("Notch frequency (Hz), e.g. a flexible mode to suppress.")
    zeta_zero: NonNeg = _D("Damping of the zeros; 0 is an infinitely deep notch (depth = zeta_zero / zeta_pole).", 0.02)
    zeta_pole: Pos = _D("Damping of the poles; larger is a wider notch.", 0.3)


class GainStage(Strict):
    """``type: gain``: a static gain."""

    type: Literal["gain"] = _D("Filter stage kind: gain.")
    k: Real = _D("The gain (V/um for the first stage of a chain, else dimensionless); negative flips the sign.")


FilterStage = Annotated[Union[PIDStage, LeadLagStage, LowpassStage, NotchStage, GainStage], Field(discriminator="type")]


class ChainController(Strict):
    """Per-axis series chain (front stages for x1, y1; rear for x2, y2), then the rotation from
    sensor (x, y) to actuator (v, w) axes.  Each stage is discretised by Tustin, pre-warped at its
    own corner or notch frequency."""

    kind: Literal["chain"] = _D("Initial controller kind: chain (a series chain of filter stages per axis).")
    front: list[FilterStage] = Field(min_length=1, description="Filter stages of the front axes (x1, y1), in series.")
    rear: list[FilterStage] = Field(min_length=1, description="Filter stages of the rear axes (x2, y2), in series.")
    sensor_to_actuator_deg: Real = _D("Rotation from the sensor (x, y) to the actuator (v, w) axes (deg).", 45.0)


class FileController(Strict):
    """Any discrete 4x4 state space (A, B, C, D, dt) from .npz/.mat/.h5.  ``input`` states its
    sign convention: ``error`` (e = r - y -> u) or ``measurement`` (y -> u, i.e. u = K y);
    an .h5 file may state it in an attribute ``input`` instead."""

    kind: Literal["file"] = _D("Initial controller kind: file (a discrete state space from a file).")
    path: str = _F("The controller file (.npz, .mat or .h5), relative to the recipe; its dt must equal dt_s.")
    system: str | None = _D("Group of an .h5 file that holds the controller; None: the root.", None)
    input: Literal["error", "measurement"] | None = _D(
        "Sign convention: error (e = r - y -> u) or measurement (y -> u); None: the file's own 'input' attribute.", None)


InitialController = Annotated[Union[ChainController, FileController], Field(discriminator="kind")]


class PRBSSpec(Strict):
    """The closed-loop PRBS identification experiment (thesis ch. 2.1): a maximum-length sequence
    added to the four actuator commands."""

    amplitude_v: Pos = _D(
        "Largest PRBS amplitude on each command (V); larger raises the signal-to-noise ratio. The records are run "
        "at it and, where their peak radial sensor reading exceeds excursion_fraction of the touchdown clearance, "
        "run again at the amplitude scaled down to that reading (rule excursion_fraction, ambdesign.bench."
        "experiments.prbs_amplitude; plant.h5 records the rule, the amplitude and both readings).", 0.3)
    excursion_fraction: Annotated[float, Field(gt=0.0, le=1.0, allow_inf_nan=False)] = _D(
        "Share of the touchdown clearance the standstill PRBS records' peak radial sensor reading may reach: the "
        "identification stays in the bearings' near-linear range (the differential pair's negative stiffness, "
        "from the force law's 1 / gap^2, is 1.44 times its centre value at an offset of a quarter of the air gap) "
        "and off the touchdown bearings with a margin for the extreme values of the other records (a specification "
        "of the experiment, not a tuning of the result; the bench's records reach 0.25 of it). 1: only touchdown "
        "is avoided.", 0.5)
    register_bits: Annotated[int, Field(ge=3, le=20)] = _D(
        "Shift-register length of the m-sequence; period 2^bits - 1 chips (at most 20: the sequence is built "
        "chip by chip).", 11)
    clock_divider: Annotated[int, Field(ge=1, le=100)] = _D(
        "Samples per PRBS chip; larger moves the excitation to lower frequencies.", 3)
    duration_s: Span = _D("Length of the identification record (s); longer lowers the ARX variance.", 6.0)
    settle_s: NonNegSpan = _D("Levitated time before the record starts (s), discarded.", 0.3)
    seed: Seed = _D("Seed of the PRBS offsets and the sensor noise of the identification record.", 1)
    validation_duration_s: Span = _D("Length of the validation record (s), a second PRBS with another seed.", 3.0)
    validation_seed: Seed = _D("Seed of the validation record.", 2)


class ContactPRBSSpec(Strict):
    """The PRBS on the touchdown bearings (issue 14, zoo s0-003's lift-off): with no controller and
    the rotor resting on its touchdown bearings (the bias flux, gravity and a press command hold it
    on), a maximum-length sequence along each bearing's y force direction; its record gives
    stabilise the contact FRD on
    which the lift-off controller's contact loop gain is checked
    (``stabilise.liftoff_contact_model: measured``; :func:`ambdesign.bench.experiments.contact_record`,
    :func:`ambdesign.identify.contact.contact_frd`).  Bench and FE plants with touchdown bearings
    and gravity; a measured plant gives it as ``plant.contact_path``."""

    enabled: bool = _D("Run the experiment (bench and fe plants with gravity); false: no contact record, "
                       "stabilise checks the lift-off on the rigid bearing-mass contact model.", True)
    amplitude_v: Pos = _D("PRBS amplitude along each bearing's y force direction (V; x is not excited); small against "
                          "press_v, so that the rotor stays on its bearings (plant.h5 gate contact_stays_on_touchdown).",
                          0.1)
    press_v: NonNeg = _D("Static command pressing each bearing's share of the rotor down (gravity's side) onto its "
                         "touchdown bearing (V along the -y force direction); with gravity it holds the rotor at the "
                         "bottom of the clearance circle against the PRBS's x force.", 2.0)
    register_bits: Annotated[int, Field(ge=3, le=20)] = _D("Shift-register length of the m-sequence.", 11)
    clock_divider: Annotated[int, Field(ge=1, le=100)] = _D(
        "Samples per PRBS chip (2: a flat excitation spectrum to a quarter of the sample rate, the contact band).", 2)
    duration_s: Span = _D("Length of the record (s); longer lowers the FRD's variance (Welch segments).", 2.0)
    settle_s: NonNegSpan = _D("Time on the bearings under the press command before the record starts (s), discarded.",
                              0.1)
    seed: Seed = _D("Seed of the PRBS offsets and the sensor noise of the record.", 5)
    substeps: Annotated[int, Field(ge=1, le=64)] = _D(
        "Least integration substeps of the truth simulation for this record (bench and fe plants): the contact held "
        "for the whole record is stiff (at plant.substeps 4 the bench rotor chatters numerically on its bearings).", 16)


class SweepSpec(Strict):
    """Stepped-sine sweep for the frequency response data (FRD) used by identify and stabilise."""

    f_min_hz: Pos = _D("Lowest sweep frequency (Hz).", 10.0)
    f_max_hz: Pos = _D("Highest sweep frequency (Hz); above f_min_hz and below the Nyquist frequency 1/(2 dt_s).",
                       3000.0)
    n_freq: Annotated[int, Field(ge=3, le=400)] = _D("Number of log-spaced sweep frequencies.", 100)
    extend: Literal["nyquist"] | None = _D(
        "Above f_max_hz the sweep goes on at the log grid's own spacing, (f_max_hz / f_min_hz)^(1 / (n_freq - 1)), "
        "up to the last step below the Nyquist frequency less one bin of the measuring window, 1/(2 dt_s) - "
        "1/measure_s, less the points where a diagonal element is within its noise (rule nyquist; the bench: "
        "8 frequencies from 3178 to 4756 Hz at 10 kHz, 7 kept): a sensor sampled at 1/dt_s measures any sine below Nyquist "
        "whose window holds an integer number of periods (its one-bin DFT is orthogonal to the image at 1/dt_s - f), "
        "a point within its noise measures the noise, and above the "
        "sweep the model's modes and the controller's gain are otherwise checked by nothing the rig measured (zoo "
        "s0-010's LQGi, unstable at a 3932 Hz mode above a 3 kHz sweep; zoo_s0_001's 3.3 kHz modes unchecked).  "
        "None: the sweep stops at f_max_hz.", "nyquist")
    amplitude_v: Pos = _D("Sine amplitude on each command (V).", 0.3)
    settle_s: Annotated[float, Field(ge=0, le=10, allow_inf_nan=False)] = _D(
        "Settling time per frequency before measuring (s).", 0.03)
    measure_s: Annotated[float, Field(gt=0, le=10, allow_inf_nan=False)] = _D(
        "Measuring time per frequency (s); longer averages out the noise.", 0.05)
    seed: Seed = _D("Seed of the sensor noise during the sweep.", 3)
    refine: bool = _D(
        "Adaptive sweep: after the log-spaced pass, bisect each interval where a diagonal element of the measured "
        "FRD moves more than refine_db or refine_deg between neighbours, and repeat on the merged FRD (a lightly damped "
        "mode between two log-spaced points is otherwise missed: zoo s0-011's 1242 Hz mode, 12 Hz wide between 1200 "
        "and 1260 Hz); off (the default) keeps the log-spaced sweep alone.  Off by default since on moves "
        "ambs_variant's LQGi (its FRD score sees the refined peaks) and its IAFC then misses the IAFC-over-best-GAFC "
        "verify gate by 0.14 dB (57.5 against 57.6 dB; s42).  A measured plant's sweep_path is used as recorded.", False)
    refine_db: Annotated[float, Field(gt=0, le=40, allow_inf_nan=False)] = _D(
        "Magnitude change (dB) of a diagonal element between neighbouring sweep points above which the interval is "
        "bisected: the half-power ratio, 3 dB (a smooth 40 dB/decade slope moves 1 dB per 5.9 % step).", 3.0)
    refine_deg: Annotated[float, Field(gt=0, lt=180, allow_inf_nan=False)] = _D(
        "Phase change (deg) of a diagonal element between neighbouring sweep points above which the interval is "
        "bisected: a second-order mode's peak between two points closer than theta in phase is at most "
        "-20 log10 cos(theta/2) dB above them (0.69 dB at 45 deg).", 45.0)
    refine_levels: Annotated[int, Field(ge=1, le=8)] = _D(
        "Most bisection levels (4 halve the 5.9 % log spacing of 100 points over 10-3000 Hz to 0.4 %, 4.5 Hz at "
        "1.2 kHz, below a 0.005-damped mode's half-power width 2 zeta f).", 4)
    refine_settle_s: Annotated[float, Field(ge=0, le=10, allow_inf_nan=False)] = _D(
        "Settling time (s) before each refined point's window: the refined points sit on lightly damped modes, whose "
        "transient from the previous frequency outlasts settle_s (zoo s0-011's 17 points at 1159-1299 Hz measured "
        "again with 0.03/0.1/0.25/0.5 s of settling differ from those with 1 s by at most 2.6/0.86/0.22/0.29 dB in "
        "sigma_max: 0.25 s is the shortest within the sweep's repeatability).", 0.25)
    refine_max_points: Annotated[int, Field(ge=0, le=400)] = _D(
        "Most points the refinement adds over all levels (about 0.08 CPU-s per point and channel on the bench); "
        "the largest phase changes are bisected first.", 60)

    @model_validator(mode="after")
    def _band(self):
        if self.f_max_hz <= self.f_min_hz:
            raise ValueError("f_max_hz must be above f_min_hz")
        return self

    def extension_hz(self, dt: float) -> list[float]:
        """The log grid's steps above ``f_max_hz`` (Hz, before snapping) that ``extend`` adds: the
        ratio (f_max_hz / f_min_hz)^(1 / (n_freq - 1)) up to 1/(2 dt) - 1/measure_s (``extend``'s rule)."""
        top = 0.5 / dt - 1.0 / self.measure_s
        if self.extend != "nyquist" or top <= self.f_max_hz:
            return []
        ratio = (self.f_max_hz / self.f_min_hz) ** (1.0 / (self.n_freq - 1))
        k = int(np.floor(np.log(top / self.f_max_hz) / np.log(ratio) + 1e-12))
        return [float(self.f_max_hz * ratio ** i) for i in range(1, k + 1)]


class ExperimentSpec(Strict):
    """The controller that levitates the rotor during the experiments: ``controller`` (a filter
    chain or a file) when given, else the decentralised ``pid``."""

    pid: PIDSpec = _D("The decentralised PID used when no controller is given.", PIDSpec())
    controller: InitialController | None = _D(
        "An initial controller instead of the PID: kind chain (filter stages) or file; None: use pid.", None)
    prbs: PRBSSpec = _D("The PRBS identification and validation experiments.", PRBSSpec())
    sweep: SweepSpec = _D("The sine sweep for the FRD.", SweepSpec())
    contact: ContactPRBSSpec = _D("The PRBS with the rotor resting on its touchdown bearings (the contact FRD of the "
                                  "lift-off check).", ContactPRBSSpec())
    # a second PRBS record with the rotor spinning at the largest plant speed (bench and FE plants),
    # for a model at speed (the AFC's convergence prediction there; the standstill model has no
    # gyroscopics)
    prbs_at_speed: bool = _D(
        "Also record a PRBS at the largest plant.speeds_hz (bench and fe plants) for a model at speed, used by "
        "the AFC convergence prediction.", True)


# ---------------------------------------------------------------- identify -------------------
class IdentifySpec(Strict):
    """MIMO ARX on the closed-loop PRBS record, realised in observer form, reduced by balanced
    truncation of the stable part (unstable part exact). The ARX order and the reduced order are
    chosen by default by a rule on rig-visible data (``auto``, ambdesign/identify/order.py:
    validation fit, FRD error against the sweep, Hankel singular value gaps) or given explicitly."""

    na: Annotated[int, Field(ge=1, le=60)] | Literal["auto"] = _D(
        "ARX output lag order (samples of past y); thesis ch. 2.1. 'auto' (the default, issue 14): the smallest of "
        "na_candidates whose worst-channel validation fit and median FRD error against the sweep are within the "
        "tolerances of the best (ambdesign/identify/order.py; identify.h5 metrics order_rule, na_source). A number "
        "fixes it: 20 was the default until s37, chosen with order 18 on the bench truth's unstable poles "
        "(benchmarks/compare_identify.py), not a rule.", "auto")
    nb: Annotated[int, Field(ge=1, le=60)] | Literal["auto"] = _D(
        "ARX input lag order (samples of past u); 'auto' (the default): equal to na (20 until s37).", "auto")
    nk: Annotated[int, Field(ge=1, le=10)] = _D(
        "Input delay of the ARX model (samples); at least 1 (the computation delay makes D = 0).", 2)
    order: Annotated[int, Field(ge=4, le=400)] | Literal["auto"] | None = _D(
        "States of the reduced design model (balanced truncation); 'auto' (the default, issue 14): the smallest cut "
        "at a Hankel singular value gap (ratio >= hsv_gap_ratio) whose model still meets the fit and FRD bounds of "
        "the na rule; None: keep the full ARX realisation; a number fixes it (18 until s37, chosen on the bench "
        "truth's unstable poles). Must not be below the number of unstable poles.", "auto")
    na_candidates: Annotated[list[Annotated[int, Field(ge=1, le=60)]], Field(min_length=1, max_length=12)] = _D(
        "ARX orders na the 'auto' rule scores (each costs one least-squares fit of the PRBS record).",
        [5, 10, 15, 20, 25, 30])
    fit_tolerance_percent: Annotated[float, Field(ge=0.0, le=100.0, allow_inf_nan=False)] = _D(
        "Percentage points of worst-channel validation fit a smaller order may lose against the best candidate "
        "(5: a 5 % larger normalised simulation error, below what the closed-loop designs are sensitive to).", 5.0)
    fit_error_ratio: Annotated[float, Field(ge=1.0, le=100.0, allow_inf_nan=False)] | None = _D(
        "The 'auto' rules admit a smaller na or reduced order only if its validation error (100 - worst-channel fit) "
        "is at most this multiple of the best candidate's (2: at most twice as much of the validation output left "
        "unexplained; extra states stay where the record supports them). None: only fit_tolerance_percent bounds "
        "the fit (the rule before issue 14, which on the bench took na 10 at 94.7 % against 99.4 %).", 2.0)
    frd_tolerance_db: Annotated[float, Field(ge=0.0, le=20.0, allow_inf_nan=False)] = _D(
        "dB of median FRD error (against the sweep, in frd_band_hz) a smaller order may add to the best "
        "(0.5 dB: 6 % in magnitude, about the repeatability of a sine sweep).", 0.5)
    frd_error_ratio: Annotated[float, Field(ge=1.0, le=100.0, allow_inf_nan=False)] | None = _D(
        "The 'auto' rules admit a smaller na or reduced order only if its median FRD error is also at most this "
        "multiple of the best candidate's (2: on a clean sweep the best is a few hundredths of a dB, and 0.5 dB "
        "more would admit a model 20 times worse). None: only frd_tolerance_db bounds it.", 2.0)
    hsv_gap_ratio: Annotated[float, Field(ge=1.0, le=100.0, allow_inf_nan=False)] = _D(
        "The 'auto' reduced order cuts only where sigma_k / sigma_(k+1) >= this (1.1: never inside a near-equal "
        "pair, which is one lightly damped mode).", 1.1)
    unchecked_mode_zeta_max: Annotated[float, Field(gt=0.0, lt=1.0, allow_inf_nan=False)] | None = _D(
        "Step 3 of the 'auto' reduced order (rule sweep_checked_modes, ambdesign/identify/order.py): a pole on the "
        "negative real axis (at the Nyquist frequency, which no mode of a sampled continuous plant gives) above the "
        "sweep's top frequency and damped below this is dropped from the cut unless the fit and FRD bounds need it; "
        "complex modes above the sweep are kept and listed as unchecked_modes_hz. None: step 3 off.", 0.05)
    frd_band_hz: tuple[Pos, Pos] = _D(
        "Band (low, high) in Hz where the model is compared with the sweep FRD; high below Nyquist.", (10.0, 2500.0))
    speed_check_band_fraction: Annotated[float, Field(gt=0.0, le=0.5, allow_inf_nan=False)] = _D(
        "Half-width, as a fraction of the spin speed, of the band around it where the models identified from the "
        "PRBS record at speed (the reduced model at speed and the full ARX realisation it was cut from) are "
        "compared with that record's own empirical transfer function estimate (ambdesign/identify/speed.py); the "
        "afc stage predicts the convergence at speed with the one closer to the record. 0.15: the AFC modes of "
        "the default designs decay at up to 0.03 per sample, a half-bandwidth of 0.03 / (2 pi dt) = 48 Hz at "
        "dt 1e-4 s, 6 % of a 755 Hz tone; 0.15 holds it with room on each side.", 0.15)
    detrend: Literal["linear", "constant", "none"] = _D(
        "What is removed from each channel of the PRBS records (u and y, at standstill and at speed) before the ARX "
        "fit: 'linear' its least-squares line (the operating point, i.e. the command holding the rotor against "
        "gravity, and a slow drift), 'constant' its mean, 'none' nothing at standstill (the fit before issue 14, whose "
        "operating point bent the model below the first unstable pole: 30-99 % FRD error below 70 Hz on soft "
        "spindles; the record at speed keeps its offset removed with the synchronous content).",
        "linear")

    @model_validator(mode="after")
    def _frd_band(self):
        _band("identify.frd_band_hz", *self.frd_band_hz)
        return self

    @property
    def na_tried(self) -> list[int]:
        """The na values the stage fits: the candidates under 'auto', else na."""
        return sorted(set(self.na_candidates)) if self.na == "auto" else [self.na]

    @property
    def largest_na_nb(self) -> tuple[int, int]:
        """(na, nb) of the largest ARX the stage fits (the regressor's size)."""
        na = max(self.na_tried)
        return na, (na if self.nb == "auto" else self.nb)


# ---------------------------------------------------------------- stabilise ------------------
_LOG10 = "log10 search range (low, high) of the "


class LQGiSearch(Strict):
    """Candidate LQGi tunings: log10 bounds of the weights, searched at random and polished by
    Nelder-Mead; candidates are ranked by FRD- and model-based sensitivity, never by the truth."""

    log10_q_i: tuple[Real, Real] = _D(_LOG10 + "integrator state weight; larger is faster offset rejection.",
                                      (-6.0, -1.0))
    log10_r_u: tuple[Real, Real] = _D(_LOG10 + "control effort weight; larger is a softer, lower-bandwidth loop.",
                                      (2.0, 6.0))
    log10_w_u: tuple[Real, Real] = _D(_LOG10 + "Kalman filter process (input) noise intensity.", (-3.0, 2.0))
    log10_v_y: tuple[Real, Real] = _D(_LOG10 + "Kalman filter measurement noise intensity.", (-2.0, 2.0))
    log10_w_state: tuple[Real, Real] = _D(_LOG10 + "Kalman filter noise on all model states.", (-9.0, -3.0))
    log10_rear_q_y: tuple[Real, Real] = _D(_LOG10 + "rear-axis output weight relative to the front.", (-1.5, 1.5))
    log10_rear_r_u: tuple[Real, Real] = _D(_LOG10 + "rear-axis effort weight relative to the front.", (-1.5, 1.5))
    log10_q_dy: tuple[Real, Real] = _D(_LOG10 + "output-derivative (damping) weight.", (-2.0, 3.0))
    n_random: Annotated[int, Field(ge=1, le=5000)] = _D("Random candidates drawn in the box; more is slower, better.",
                                                        200)
    n_polish: Annotated[int, Field(ge=0, le=10)] = _D("Best candidates polished by Nelder-Mead.", 2)
    polish_evals: Annotated[int, Field(ge=0, le=5000)] = _D("Function evaluations per Nelder-Mead polish.", 250)
    max_rounds: Annotated[int, Field(ge=1, le=20)] = _D(
        "Rounds of the search (each n_random candidates and n_polish polishes): a further round runs while the best "
        "design score (worst per-axis peak on the FRD and the design models) is above stabilise.sensitivity_target_db; "
        "1 (the default) is the one-round search; more rounds can trade robustness at the bending modes at speed for "
        "a better design score (not yet guarded, so not the default).", 1)
    gain_tuning_steps: Union[Annotated[int, Field(ge=0, le=200)], None] = _D(
        "Trust-region steps of the fixed-structure tuning of the LQGi gains (K_0, K_i, L_0; the structure kept) on "
        "the design score, run after the weight search only when its best design score (worst per-axis peak on the "
        "FRD and the design models) is above stabilise.sensitivity_target_db; a step is kept only when the score "
        "improves and the controller's own poles stay inside the unit circle (an unstable start may not get worse), "
        "so the result is never worse than the weight search's; 0 switches the tuning off.  Unset (the default): 20 "
        "for stabilise.lqgi; for stabilise.liftoff no tuning after the weight search (the lift-off LQGi lifts the "
        "rotor off the touchdown bearings through saturation, which the small-signal score does not see), but the "
        "zone-A rule: the design that is to lift gets 20 steps (stabilise.search.ZONE_A_STEPS) only where its design "
        "score is above stabilise.sensitivity_gate_db, with the contact loop gain kept below 1 where the touchdown "
        "data give one; a number N sets both to N steps, 0 switches both off.", None)
    seed: Seed = _D("Seed of the random candidates.", 0)

    def tuning_steps(self, goal: str) -> int:
        """``gain_tuning_steps``, or when unset its default for the goal (20 for "lqgi", else 0)."""
        return self.gain_tuning_steps if self.gain_tuning_steps is not None else (20 if goal == "lqgi" else 0)

    @model_validator(mode="after")
    def _ranges(self):
        for k in type(self).model_fields:
            if k.startswith("log10_"):
                _band(k, *getattr(self, k), strict=False)
        return self


class ControllerGoal(Strict):
    """One LQGi design (thesis ch. 2.1 / 6.3): the bandwidth it must reach and its weight search."""

    bandwidth_min_hz: Pos = _D(
        "Closed-loop bandwidth goal (Hz): each Hz a candidate falls short costs 2 dB of its design score; for the "
        "LQGi, when the initial controller's own bandwidth is below it, see stabilise.initial_conflict.")
    search: LQGiSearch = _D("The weight search.", LQGiSearch())


class StabiliseSpec(Strict):
    """The LQGi controllers (the levitation controller and the softer lift-off one) and their gates."""

    lqgi: ControllerGoal = _D("The main LQGi (levitated operation, the loop of detect, invert and afc).",
                              ControllerGoal(bandwidth_min_hz=16.0))
    liftoff: ControllerGoal = _D(
        "The lift-off LQGi (lifts the rotor from the touchdown bearings, then hands over).  Where its contact loop "
        "gain on the touchdown bearings (rig-visible: the recipe's bearing, amplifier and touchdown data and the "
        "standstill command; ambdesign.stabilise.touchdown) is 1 or more, its weight search is run again with that "
        "gain below 1 as a constraint (the same draws and polish settings), and the design found lifts when its "
        "design score is within stabilise.sensitivity_gate_db (stabilise.h5 metric liftoff_contact_rule 3); else, "
        "where the LQGi's gain is smaller, the LQGi lifts (rule 1), or the lift-off LQGi is kept with a warning "
        "(rule 2).",
        ControllerGoal(bandwidth_min_hz=5.0, search=LQGiSearch(seed=1)))
    liftoff_contact_model: Literal["measured", "rigid"] = _D(
        "The contact plant the lift-off's contact loop gain is checked on (issue 14, zoo s0-003): 'measured' (the "
        "default), the contact FRD from the PRBS record with the rotor resting on its touchdown bearings "
        "(experiment.contact, or plant.contact_path for a measured plant; ambdesign.identify.contact) where plant.h5 "
        "has that record, else the rigid model; 'rigid', each bearing's share of the rotor as a rigid mass on the data "
        "sheet's contact spring (ambdesign.stabilise.touchdown; not conservative above the first bending mode; with it "
        "liftoff_contact_criterion defaults to 'small_gain'). stabilise.h5 metric liftoff_contact_model says which "
        "was used, and liftoff_contact_gain_{rigid,measured}_model the other's figure of the same controller.",
        "measured")
    liftoff_contact_criterion: Literal["small_gain", "nyquist"] = _D(
        "The figure the lift-off's contact loop is checked with, limit 1 (issue 14): 'nyquist' (the default; needs "
        "liftoff_contact_model: measured), nu = the largest magnitude at which an eigenvalue locus of "
        "L = P_td,yy K_yy crosses the negative real axis over the contact FRD's band, the generalised Nyquist "
        "condition for the contact loop with its gain lowered by any factor (ambdesign.stabilise.touchdown."
        "MeasuredContactNyquist; weaker than the small gain: it asks nothing of the loop's phase away from -180 "
        "degrees); 'small_gain', kappa = max sigma_max(L) over the contact band. Measurement error (s43, zoo_s0_000: "
        "the rotor rolls on its bearings, y coherence 0.03-0.09 below 200 Hz, and a crossing at a 62 Hz bin refused "
        "every controller with nu 3.1-3.3): a crossing counts only between bins whose H1 random error (the y block's "
        "relative standard deviation from the coherence and the record's n_d averages, Bendat & Piersol) is at most "
        "0.1; on the other bins the record bounds the plant's gain by its output power, and the loop's small gain on "
        "that bound must be below 1 too (the figure is the larger of the two). Where that bound lets the weight "
        "search's lift-off LQGi reach 1, the record cannot judge the stage's design and the rule falls back to "
        "'small_gain' on the rigid model. stabilise.h5 metrics: liftoff_contact_criterion (the one used), "
        "liftoff_contact_fallback (1: fallen back), liftoff_contact_unmeasured_bins of liftoff_contact_bins and their "
        "band liftoff_contact_unmeasured_hz_min/max, liftoff_contact_error_max (0.1), "
        "liftoff_contact_unmeasured_gain_liftoff_lqgi (the bound's loop of the weight search's lift-off LQGi, before "
        "any tuning to the gate: the controller the fallback is decided on), "
        "liftoff_contact_error_at_peak, liftoff_contact_gain (nu where the Nyquist rule is used) and "
        "liftoff_contact_nyquist_unstable the exact count of the lifting controller's closed-loop contact poles "
        "outside the unit circle (ambdesign.stabilise.touchdown.contact_nyquist; over every bin, measured or not, so a "
        "count through unmeasured bins may be noise: reported, never gated). s43 on main's CI recipes: zoo "
        "s0-003 lifts cleanly on it (the rigid small gain's design chatters); the bench and zoo_s0_000 fall back "
        "(their records' unmeasured bins: sensor noise above 2.2 kHz, the rolling below 200 Hz).", "nyquist")
    mode_shift_fraction: Union[Literal["auto"], Annotated[float, Field(ge=0, lt=0.5)]] = _D(
        "Relative shift of the flexible-mode frequencies the LQGi must tolerate: 'auto' reads it off the models "
        "identified at standstill and at speed, per mode and whirl direction (each mode's backward and forward whirl "
        "drift, scaled to the top speed and widened by how far the sweep FRD puts the standstill mode from the "
        "model's; ambdesign/stabilise/drift.py; the model at speed is then a design model too); a number shifts "
        "every mode by it, both ways.", "auto")
    initial_conflict: Literal["relax_bandwidth", "keep_bandwidth", "refuse"] = _D(
        "What gives way when the LQGi's two requirements conflict: never worse on the measured FRD than the initial "
        "(levitating) controller (gate lqgi_frd_not_worse_than_initial), and stabilise.lqgi.bandwidth_min_hz, when the "
        "initial controller's own bandwidth is below that goal and the weight search's best (which reaches it) is "
        "worse on the FRD.  'relax_bandwidth' (the default, as a demanding user decides: the rig already runs the "
        "initial controller, and its replacement may not be worse on the rig's own measurement; a bandwidth goal "
        "the initial controller itself misses is a wish, not a measured capability) lowers the goal to the initial "
        "controller's bandwidth for the LQGi fitted to its loop; 'keep_bandwidth' keeps the goal and lets the LQGi be "
        "worse on the FRD (the gate then fails, by the margin it reports); 'refuse' writes nothing and says what to "
        "change.  stabilise.h5 records which one gave way (metric lqgi_relaxed: 0 none, 1 the bandwidth goal, 2 the "
        "FRD rule, 3 the MIMO rule: the LQGi's largest singular value of S on the FRD above the larger of the initial "
        "controller's and stabilise.sensitivity_target_db, gate lqgi_frd_sv_within_limit).", "relax_bandwidth")
    nyquist_phase_max_deg: Annotated[float, Field(gt=0, le=90)] = _D(
        "Largest phase lag (deg) the loop may add at the flexible modes (phase-stabilisation margin).", 45.0)
    sensitivity_target_db: Pos = _D("Sensitivity peak (dB) the search aims for; candidates are ranked by it.", 8.0)
    sensitivity_gate_db: Pos = _D(
        "Largest accepted per-axis output-sensitivity peak (dB) of the LQGi and the lift-off LQGi with the high-order plant at every recipe speed (with the identified model and the FRD when there is no truth plant); above it the stage writes nothing. "
        "ISO 14839-3 zone A/B boundary is 9.5 dB.", 9.5)
    handover_s: Span = _D(
        "Time over which the lift-off LQGi is blended into the LQGi (s): with handover_rule 'predicted' the shortest "
        "duration tried (the first rung of handover_ladder), with 'recipe' the duration used.", 0.2)
    handover_rule: Literal["predicted", "recipe"] = _D(
        "How the hand-over duration is chosen: 'predicted' (the default) takes the shortest of handover_s x "
        "handover_ladder whose hand-over transient, predicted on the identified model (both controllers in their "
        "steady state after the lift, the records' standstill command, noise-free), is within "
        "handover_transient_target_um (the longest rung when none is); 'recipe' uses handover_s as given.",
        "predicted")
    handover_ladder: tuple[Pos, ...] = _D(
        "Factors on handover_s tried in order by handover_rule 'predicted' (the first should be 1).",
        (1.0, 1.5, 2.0, 3.0, 4.0, 6.0))
    handover_transient_target_um: Pos = _D(
        "Largest predicted hand-over transient (um) the 'predicted' rule accepts: half the 5 um the bench's verify gate "
        "accepts (liftoff_lqgi.handover_transient_max_fraction 0.025 of 200 um), a factor 2 for the model's error, the "
        "nonlinear force law and the sensor noise.", 2.5)

    @model_validator(mode="before")
    @classmethod
    def _criterion_default(cls, data):
        """The rigid contact model has no FRD for the Nyquist figure: with it the criterion defaults to the small gain."""
        if isinstance(data, dict) and data.get("liftoff_contact_model") == "rigid":
            data = {"liftoff_contact_criterion": "small_gain", **data}
        return data

    @model_validator(mode="after")
    def _criterion(self):
        if self.liftoff_contact_criterion == "nyquist" and self.liftoff_contact_model != "measured":
            raise ValueError("liftoff_contact_criterion: 'nyquist' needs the measured contact FRD, expected "
                             f"liftoff_contact_model: measured, got {self.liftoff_contact_model!r}")
        return self

    @model_validator(mode="after")
    def _ladder(self):
        f = self.handover_ladder
        if not f or any(b <= a for a, b in zip(f, f[1:])):
            raise ValueError(f"handover_ladder: expected increasing factors on handover_s, like (1, 1.5, 2, 3), "
                             f"got {list(f)}")
        return self


# ---------------------------------------------------------------- detect (ch. 3, 4.3) --------
class GTDFSpec(Strict):
    """Weights of the game (3.24); only N V and Q V / gamma set the gain (scaling gamma and Q
    together, or N^-1 and V, leaves L unchanged).  Thesis defaults are gamma = Q = 1e-5, V = 0.7,
    N = 1.  By default (``weights_rule`` model_decoupling) the stage chooses V, N and Q per filter
    on rig-visible data and gamma, q, v, n below serve only ``weights_rule`` fixed (gamma also
    fixes the scale of the rule's Q)."""

    gamma: Pos = _D("Disturbance-attenuation level gamma of the GTDF game (3.24); only q / gamma matters.", 1.0e-5)
    q: Pos = _D("Weight Q on the projected nuisance (3.24); larger rejects nuisance harder. Must satisfy the "
                "convergence condition of (3.25): q < gamma / v.", 1.0e-6)
    v: Pos = _D("Weight V on the measurement noise (3.24).", 0.7)
    n: Pos = _D("Weight N on the initial-state uncertainty / process noise of the game Riccati recursion (3.24).",
                1.0e-6)
    gain_form: Literal["predictor", "printed"] = _D(
        "Observer gain form: predictor (A - L C stable by construction) or printed (the thesis's printed form).",
        "predictor")
    algorithm1_threshold: Pos = _D("Singular-value threshold of Algorithm 1 (residual projector rank decisions).",
                                   1.0e-6)
    q_rule: Literal["fixed", "largest_stable"] = _D(
        "How each filter's Q is chosen on the design model (ambdesign/detect/gtdf.py, design_gtdf). 'fixed': q as "
        "given; where the gain (3.26) then leaves A - L C unstable the stage writes nothing (exit 1). "
        "'largest_stable': q itself wherever its A - L C is stable (the bench); else the largest q * 2^-k (k = 1..20) "
        "whose A - L C is stable and slower than the Q = 0 limit (the Kalman gain of (3.25)) by at most half that "
        "limit's margin to the unit circle (models where the game gain over-corrects: identified models above ~18 "
        "states, soft zoo spindles). detect.h5 records per filter the q used (metrics gtdf_q, gtdf_q_halvings).",
        "largest_stable")
    weights_rule: Literal["fixed", "model_decoupling"] = _D(
        "How each filter's V, N and Q / gamma are chosen (ambdesign/detect/gtdf.py, choose_weights; issue 14). "
        "'model_decoupling': from rig-visible data only. V is the sensor-noise variance measured by the identification "
        "(the ARX residual with its moving-average gain 1 + sum_k ||A_k row||^2 divided out; the recipe's v where "
        "identify.h5 holds no ARX); N is N_phys 10^-k (k = 0..n_decades, N_phys = 2 / a^2 for nuisance faults of the "
        "isolation size a = detect.decision.isolation_fault_v, default the sweep amplitude) at Q = 0, then "
        "rho = Q V / gamma is rho_max 2^-k (k = 0..rho_halvings) or 0 at that N; in each step the admissible "
        "candidates (a stabilising Riccati solution of (3.25); A - L C Schur, and for Q within the largest_stable test) "
        "of least regret in the score of weights_criterion (default the smallest detectable fault, noise included; "
        "'decoupling': the weakest target-fault response over the strongest summed leak of the "
        "other channels into the residual, in detect.band_hz; regret: the best any candidate reaches on a source minus "
        "the candidate's own) over the identified model, the model identified at speed and the sweep FRD, each closed "
        "with the LQGi, each model's decoupling capped at the best the FRD measured over the candidates, ties within "
        "decoupling_tolerance_db broken by the next largest regret, then by the largest N "
        "(closest to the physical weight) and the largest rho (the strongest nuisance rejection). gamma fixes only the "
        "scale (only N V and Q V / gamma set the gain). detect.h5 records per filter the values chosen and every "
        "candidate's criterion. 'fixed': gamma, q, v, n as given, with q_rule.",
        "model_decoupling")
    weights_criterion: Literal["smallest_detectable_fault", "decoupling"] = _D(
        "weights_rule model_decoupling: the score of each candidate on each source (ambdesign/detect/gtdf.py, "
        "choose_weights). 'smallest_detectable_fault': the smallest fault on the filter's own channel the threshold "
        "flags, max(noise part, a x summed cross-leak) / weakest target response, the noise part predicted from V "
        "through the residual filter in closed loop with the LQGi on the identified model and the decision's norm "
        "window and false-alarm rate (predicted_noise_threshold); 'decoupling': the weakest target response over the "
        "summed cross-leak alone (no noise; the rule of s36).", "smallest_detectable_fault")
    n_decades: Annotated[int, Field(ge=0, le=12)] = _D(
        "weights_rule model_decoupling: the N candidates are N_phys 10^-k, k = 0..n_decades.", 6)
    rho_max: Annotated[float, Field(gt=0, lt=1, allow_inf_nan=False)] = _D(
        "weights_rule model_decoupling: the largest Q V / gamma tried (the convergence condition of (3.25) is "
        "Q V / gamma < 1).", 0.5)
    rho_halvings: Annotated[int, Field(ge=0, le=30)] = _D(
        "weights_rule model_decoupling: the Q V / gamma candidates are rho_max 2^-k, k = 0..rho_halvings, and 0.", 7)
    decoupling_tolerance_db: Annotated[float, Field(ge=0, le=20, allow_inf_nan=False)] = _D(
        "weights_rule model_decoupling: candidates whose decoupling is within this of the best (dB) tie.", 0.5)

    @model_validator(mode="after")
    def _convergence(self):
        # lambda_min(gamma V^-1 - H Q H) = gamma / v - q for a projector H != 0
        if self.q >= self.gamma / self.v:
            raise ValueError(f"detect.gtdf.q = {self.q:g} violates the convergence condition of (3.25), "
                             f"C^T (gamma V^-1 - H Q H) C > 0: expected q < gamma / v = {self.gamma / self.v:g}")
        return self


class UIOSpec(Strict):
    """Direct UIO (3.2-3.14): K_1 by a discrete LQR on (A_1^T, C^T) with these weights."""

    lqr_q: Pos = _D("State weight of the LQR that places the UIO poles (3.2-3.14); larger is a faster observer.", 1.0)
    lqr_r: Pos = _D("Input weight of that LQR; smaller is a faster, noisier observer.", 1.0e-3)
    case1_channels: list[Annotated[int, Field(ge=1, le=4)]] = _D(
        "Actuator channels (1..4) of the direct UIO of case 1 (faults in two actuators, ch. 3.4.1).", [1, 2])
    existence_tolerance: Pos = _D("Rank tolerance of the UIO existence conditions.", 1.0e-6)
    shift_tolerance: Annotated[float, Field(ge=0.0, lt=1.0, allow_inf_nan=False)] = _D(
        "Relative rule of the direct UIO's relative-degree shift (ambdesign/detect/uio.py, ce_negligible): the fault "
        "input E is shifted to A E (the estimate one sample later) while ||C E||_2 <= this times ||C A E||_2, as well "
        "as while rank(C E) = 0 at existence_tolerance (0: that absolute rule alone). A balanced truncation of a plant "
        "with C B = 0 (the computation delay) leaves a residue of C B that the absolute rule takes for a direct path "
        "(zoo s0-003's model: ||C E|| / ||C A E|| = 1.8e-3; the UIO of (3.10) on it fails (3.9)(ii), modes at |z| "
        "78). The shifted observer neglects C E f(t-1); the shift stands only if the estimate error that causes on "
        "the model, max over frequency of sigma_max(H_y C E) (neglected_error), is at most this share of the fault, "
        "else it is refused (rule relative_refused). 1e-2 is the 1 % the ideal-case direct UIO is asked to estimate "
        "to (verify direct_uio_nrmse_max 0.01); the identified bench and s0-002 models (ratios 0.30, 0.21) take no "
        "shift; s0-003's is refused (error 14 of the fault). detect.h5 records the ratio, the error, the rule and "
        "the shift (metrics direct_uio_ce_ratio_*, direct_uio_neglect_error_*, direct_uio_shift_rule_*, "
        "direct_uio_shift_*).", 1.0e-2)


class EstimatorSpec(Strict):
    """The target-fault estimator on each residual: the virtual-plant UIO (3.27-3.34) or the H2
    model-matching estimator (eq. 4.13 form, fixed-lag smoother)."""

    kind: Literal["auto", "virtual_uio", "h2_fixed_lag"] = _D(
        "Which target-fault estimator each GTDF gets (ambdesign/detect/estimator.py). 'virtual_uio': the thesis's "
        "UIO on the virtual plant (A - L_i C, E_i, H_i C) with the DC normalisation lambda_i (eqs. 3.27-3.34), an "
        "exact inverse of the target path delayed to delay_samples; it needs condition (3.30) (no undetectable "
        "mode of the virtual plant: a minimum-phase target path) on every filter, else the stage refuses (exit 2). "
        "'h2_fixed_lag': the H2 fixed-lag smoother on the residual (eq. 4.13 form), which exists whenever the "
        "GTDF is stable. 'auto': per filter, the virtual-plant UIO where (3.30) holds, else the H2 estimator; "
        "detect.h5 records per filter the choice and its reason (metrics estimator_kind, estimator_reason_i).",
        "auto")
    delay_samples: Annotated[int, Field(ge=0, le=400)] = _D(
        "Smoothing lag of the fault estimate (samples); more lag gives a more accurate estimate (ch. 3.3). With "
        "delay_rule converged, the lag the rule starts from.", 20)
    delay_rule: Literal["fixed", "converged"] = _D(
        "How the lag is chosen (ambdesign/detect/bank.py, choose_delay). 'fixed': delay_samples. 'converged': from "
        "delay_samples, doubled until every estimator's normalised H2 error on the design model at the lag is within "
        "delay_tolerance of its value at twice the lag (at most 400 samples); detect.h5 records the lag and the "
        "lags tried (metrics estimator_delay_samples, estimator_delay_trace).", "converged")
    delay_tolerance: Annotated[float, Field(gt=0.0, lt=1.0, allow_inf_nan=False)] = _D(
        "Relative H2-error gain of doubling the lag below which the converged rule stops.", 0.05)
    bandwidth_hz: Pos = _D("Corner of the fault weight W_f, a first-order low-pass (Hz): the fault band.", 100.0)
    fault_rms_v: Pos = _D("Fault level the H2 weights are scaled to (V rms).", 0.1)
    nuisance_ratio: Pos = _D("Nuisance (other faults) level relative to the target fault.", 1.0)
    noise_weight_um: Pos = _D(
        "Noise level the H2 weights assume (um): sensor noise 0.05 um plus model mismatch; larger is smoother.", 0.5)
    reduce_tolerance: Pos = _D(
        "Relative H-infinity error allowed when reducing each estimator. 1e-4: at the lag the converged rule picks "
        "on the bench (40 samples) a 1e-3 reduction breaks the cancellation of the estimator's u and y paths on the "
        "model (closed-loop consistency 0.084 dB, estimate decoupling 42 dB; 1e-4: 0.000 dB, 103 dB, 49 states "
        "instead of 47).", 1.0e-4)


#: a residual weighting R_i (eq. 4.21): diagonal entries or a full matrix (sizes checked by DecisionSpec)
_Weight = Union[list[Annotated[float, Field(allow_inf_nan=False)]],
                list[list[Annotated[float, Field(allow_inf_nan=False)]]]]


class DecisionSpec(Strict):
    """eq. 4.21: beta_i = [||r_i|| >= eps_i], alpha_i = moving average (window k) of beta_i."""

    healthy_duration_s: Span = _D(
        "Length of each healthy run whose residual norms set the thresholds eps_i (s): one at standstill and, on bench "
        "and fe plants, one at each positive plant.speeds_hz. threshold_rule false_alarm_rate needs at least "
        "threshold_min_blocks blocks of (norm_window_samples + window_samples) samples after the arming time.", 10.0)
    threshold_rule: Literal["safety_factor", "false_alarm_rate"] = _D(
        "How eps_i comes from the healthy runs (ambdesign/detect/decision.py): 'false_alarm_rate' (per residual, the "
        "upper threshold_confidence bound of the Gumbel quantile of the healthy block maxima at false_alarms_per_hour "
        "split over the residuals, the largest over the runs) or 'safety_factor' (safety_factor times the largest "
        "healthy norm: a tuning, kept for comparison). The artefact records the rate each rule's thresholds imply "
        "either way.", "false_alarm_rate")
    threshold_floor: Literal["frd_leak", "none"] = _D(
        "The model-error part of eps_i (ambdesign/detect/robust.py): 'frd_leak' raises each threshold to "
        "isolation_fault_v times the largest, over the sweep frequencies inside detect.band_hz, summed cross-leak "
        "sum_{j != i} |f_j -> r_i| of the bank in closed loop with the LQGi on the sweep FRD (the leak the model error "
        "causes, as the rig measures it; on the identified model it is ~0), so that actuator faults up to that peak "
        "amplitude on any of the other channels do not raise residual i in the FRD's linear response; eps_i is the "
        "larger of the false-alarm part and this part, and detect.h5 records both and which one set eps_i. 'none': "
        "the false-alarm part alone.", "frd_leak")
    isolation_fault_v: Pos | None = _D(
        "Peak amplitude (V) of the actuator faults the threshold floor isolates (threshold_floor frd_leak), on each "
        "of the other channels at once. null (default): experiment.sweep.amplitude_v, the level at which the sweep "
        "measured the leak (0.3 V): the floor extrapolates neither the FRD's frequencies nor its amplitude. A larger "
        "value isolates larger faults and raises the smallest detectable fault alike (detect.h5 metric "
        "threshold_detectable_fault_v).", None)
    threshold_confidence: Annotated[float, Field(ge=0.5, lt=1.0, allow_inf_nan=False)] = _D(
        "One-sided confidence of the false_alarm_rate threshold: eps_i^2 is the upper bound of the fitted Gumbel "
        "quantile at this confidence (delta method on the ML fit); 0.5 is the ML point.", 0.95)
    threshold_min_blocks: Annotated[int, Field(ge=10, le=100000)] = _D(
        "Fewest block maxima the false_alarm_rate rule fits (per healthy run); a shorter run is refused (exit 2).", 100)
    safety_factor: Annotated[float, Field(ge=1.0, allow_inf_nan=False)] = _D(
        "Threshold eps_i = this times the largest healthy residual norm (eq. 4.21), threshold_rule 'safety_factor'; "
        "larger means fewer false alarms.", 3.5)
    false_alarms_per_hour: Annotated[float, Field(gt=0.0, le=100.0, allow_inf_nan=False)] = _D(
        "Target false alarms per hour of the whole bank (split equally over the residuals), threshold_rule "
        "'false_alarm_rate'. 1e-2: one per 100 operating hours, about one per two weeks of two-shift machining, "
        "where a false alarm costs a stop and a restart, not a part or a bearing.", 1e-2)
    window_samples: Annotated[int, Field(ge=1, le=10000)] = _D(
        "Moving-average window k of beta_i (samples), eq. 4.21; longer is slower and steadier. A specification, "
        "not a detection tuning: alpha_i = T(z) beta_i is the gain that schedules the DOBC's compensation in and out "
        "(ch. 4.3: k makes it 'linearly increase to one once the target disturbance is detected', to alleviate the "
        "switching transient), so k dt (10 ms at 100 samples) is the engagement ramp the integrated DOBC is run "
        "with; the thesis names k without a value. The thresholds account for it (their blocks are norm window + "
        "k samples) and the arming rule adds it (alpha's memory).", 100)
    # norm over the last N samples (1: the instantaneous norm of eq. 4.21); 250 = half a period at 20 Hz
    norm_window_samples: Annotated[int, Field(ge=1, le=10000)] = _D(
        "Residual norm over the last N samples (1: the instantaneous norm of eq. 4.21); 250 is half a period "
        "at 20 Hz (afc.speed_min_hz on the bench), where the windowed norm of a steady tone is constant. A "
        "specification of the detection delay (a longer window averages more noise away and lowers the threshold, "
        "but flags later), not chosen by a rule (issue 14; measured s40 on the standstill healthy records of the "
        "bench, ambs_variant and zoo_s0_001): the threshold's false-alarm part falls 7-13 % per doubling of W from "
        "125 to 500 samples on all three, with no knee for a rule to find; the healthy residual is close to white "
        "(relative spread of its windowed mean square at W = 250: 0.09-0.15, white noise sqrt(2 / W) = 0.089), so "
        "a 'settles to relative accuracy a' rule is W ~ 2 / a^2, the accuracy a being the whole choice (a = 0.15: "
        "245 / 117 / 108; a = 0.1: 535 / 283 / 249 samples), and the residual generators' slowest time constants "
        "(116 / 32 / 248 samples) are not the residual's correlation time. W also enters the weights rule's "
        "predicted thresholds (detect.gtdf.weights_criterion), which a rule on the bank's residual would make a "
        "fixed point through the weight search.", 250)
    alarm_level: Annotated[float, Field(gt=0, le=1)] = _D(
        "A detector fires when alpha_i >= this (0..1). A specification of the reported alarm: 0.5 declares a "
        "fault when beta_i = 1 on at least half of the moving average's window (a majority over k dt), the point "
        "of the DOBC's engagement ramp at which the compensation is half in; the thesis (eq. 4.21) uses alpha_i "
        "itself, without an alarm level. The false-alarm rule calibrates the thresholds on the decision's blocks "
        "whatever its value.", 0.5)
    arm_s: NonNegSpan | Literal["auto"] = _D(
        "Start-up time ignored by the decision (s): the bank's filters start from zero state where the running "
        "bank's state is not. 'auto' (default): the rule start_transient (ambdesign.detect.report.resolve_arm): on "
        "the standstill healthy record, the bank started from zero at several times against the bank running "
        "through (their difference is the start-up transient C A^n x(t0) of the designed filters), the first time "
        "after which every start's windowed transient norm stays within arm_transient_fraction of each threshold's "
        "false-alarm part, plus the moving average's window (alpha's memory); detect.h5 records the rule, the time "
        "and the transient's peak (metrics decision_arm_*), and verify arms at it. A number: that time (0.2 s was "
        "hand-set).", "auto")
    arm_transient_fraction: Annotated[float, Field(gt=0.0, lt=1.0, allow_inf_nan=False)] = _D(
        "The share of each threshold (its false-alarm part) the start-up transient may still take once the decision "
        "is armed (arm_s auto); the same allowance as notch_tracking_fraction, a specification of the margin, not a "
        "tuning of the result.", 0.25)
    seed: Seed = _D("Seed of the sensor noise of the healthy run.", 21)
    model_noise_std_um: Pos = _D(
        "Sensor noise of the model-based healthy run (um), used for file and measured plants only.", 0.05)
    residual_weight: _Weight | None = _D(
        "The weighting R_i of the residual norm ||r_i||_{R_i} = sqrt(r_i^T R_i r_i) of eq. 4.21, on the projected "
        "residual r_i in output coordinates (y1..y4): 4 diagonal entries or a 4 x 4 symmetric positive definite "
        "matrix, for every filter. null (default) is R_i = I, the unweighted norm (the thesis names R_i without a "
        "value). With a rank-one projector H_i (as on the bench) R_i only scales the norm and, through the healthy "
        "record, the threshold alike, so the decision does not change; with rank(H_i) > 1 it weighs the "
        "directions of the residual.", None)
    residual_weight_by_filter: dict[Annotated[int, Field(ge=1, le=4)], _Weight] = _D(
        "R_i for single filters (1..4), overriding residual_weight for those filters (same forms).", {})
    notch_harmonics: list[Annotated[int, Field(ge=1, le=8)]] = _D(
        "Harmonics h of the rotation speed removed from each residual before its norm (eq. 4.21), along the encoder "
        "angle (ambdesign/detect/notch.py): the unbalance (1x, 2x) is a synchronous input disturbance and the runout "
        "a synchronous output disturbance, both of which the GTDF bank would flag. [] evaluates the residual as "
        "printed. A fault within about notch_bandwidth_hz / 2 of a notched line is not detected, by design.", [1, 2])
    notch_bandwidth_hz: Pos | Literal["auto"] = _D(
        "-3 dB bandwidth B of each speed-tracking notch (Hz); the notches act while the rotor turns (measured speed "
        "above 0; at standstill the residual is read as printed). Wider follows speed ramps faster (amplitude time "
        "constant 1 / (pi B)) and blinds more of the band around each line (+-B/2). 'auto' (default): the rule "
        "speed_ramp_tracking (ambdesign.detect.notch.bandwidth_rule, resolved by ambdesign.detect.report."
        "resolve_notch): the narrowest B whose lag on the ramp notch_ramp_hz_per_s stays within "
        "notch_tracking_fraction of every threshold's false-alarm part, from the synchronous lines of the healthy "
        "records at the recorded constant speeds (plant.speeds_hz above 0), the thresholds and B solved together; "
        "detect.h5 records the rule, B, the ramp, the line slopes and the iterations (metrics notch_bandwidth_*). "
        "Without two recorded positive speeds (a linear plant file) there are no lines to read and B is the former "
        "hand-set 10 Hz, recorded as rule no_speed_records. A number: that B (10 Hz was hand-set, issue 18).", "auto")
    notch_tracking_fraction: Annotated[float, Field(gt=0.0, lt=1.0, allow_inf_nan=False)] = _D(
        "kappa of the notch rule: the share of each threshold (its false-alarm part) the notches' tracking lag on "
        "the design ramp may take; the rest stays with the noise the false-alarm rule calibrated. A specification "
        "of how much of the false-alarm margin a speed ramp may use, not a tuning of the result.", 0.25)
    notch_ramp_hz_per_s: Pos | None = _D(
        "Speed ramp alpha (Hz/s) the notch rule tracks; null (default): the afc design ramp, afc.speed_max_hz "
        "(null: the largest plant.speeds_hz) / afc.chirp_ramp_s (ch. 5.7): the spindle's run-up specification.", None)
    notch_dc_bandwidth_hz: NonNeg | Literal["auto"] = _D(
        "Corner f_c (Hz) of the residual's DC tracker while the notches act (spinning): the operating point moves when "
        "the rotor spins (at standstill the runout at the stop angle offsets the rotor, at speed it averages out: on "
        "the bench 0.0094 V on u2, 1.45 thresholds on residual 2). f_c sets how long a constant (bias) fault at speed "
        "stays flagged (it is forgotten in about 1 / (2 pi f_c), 0.32 s at 0.5 Hz) against how soon after a start on "
        "a spinning rotor the decision reads (ambdesign.detect.notch.dc_settling_s, 6 / (2 pi f_c), 1.91 s at "
        "0.5 Hz), and it must follow the residual's DC part along the speed ramp: the ramp rule (speed_ramp_tracking, "
        "with the notch bandwidth's) gives the corner at which the tracker's lag on notch_ramp_hz_per_s stays within "
        "notch_tracking_fraction of every threshold (metric notch_dc_bandwidth_min_hz; bench ~0.002 Hz, where the DC "
        "part moves at the spin-up, not along the ramp; 0.62 Hz on zoo spindle s0-023, where it moves along it). "
        "'auto' (default): the narrowest corner that meets both lower bounds, the settling (notch_dc_bandwidth_floor_hz) "
        "and the ramp's, so that a bias fault stays flagged as long as they allow; solved with the thresholds and the "
        "notch bandwidth (ambdesign.detect.report.resolve_notch); where the notch rule reads no records (a number for "
        "notch_bandwidth_hz, no notch_harmonics, fewer than two recorded positive speeds) there is no ramp bound and "
        "auto is the floor; detect.h5 records the rule (notch_dc_bandwidth_rule: "
        "settling_floor or speed_ramp_tracking), f_c and the fault memory 1 / (2 pi f_c) (notch_dc_memory_s). A "
        "number: that f_c (0 none; 0.5 Hz was hand-set); the stage refuses (exit 1) a number below the ramp's bound.",
        "auto")
    notch_dc_bandwidth_floor_hz: Pos = _D(
        "The settling specification of the DC tracker under notch_dc_bandwidth_hz auto, as its corner (Hz): the "
        "decision reads a record started on a spinning rotor at most 6 / (2 pi f) after the start (1.91 s at 0.5 Hz, "
        "ambdesign.detect.notch.dc_settling_s), and a bias fault at speed is remembered at most 1 / (2 pi f) (0.32 s). "
        "An operating requirement no rig record decides (how soon after a start at speed the detection must read), "
        "not a tuning of the result; the ramp rule raises the corner above it where the residual's DC part moves "
        "along the speed ramp.", 0.5)

    @model_validator(mode="after")
    def _weights_spd(self):
        for key, w in [("residual_weight", self.residual_weight),
                       *[(f"residual_weight_by_filter.{i}", v) for i, v in self.residual_weight_by_filter.items()]]:
            if w is None:
                continue
            R = np.diag(np.asarray(w, float)) if np.ndim(w) == 1 else np.asarray(w, float)
            if R.shape != (4, 4):
                raise ValueError(f"detect.decision.{key}: expected 4 diagonal entries or a 4 x 4 matrix, got shape "
                                 f"{np.shape(w)}")
            if not np.allclose(R, R.T, rtol=1e-12, atol=0.0) or np.linalg.eigvalsh((R + R.T) / 2).min() <= 0:
                raise ValueError(f"detect.decision.{key}: R_i must be symmetric positive definite (eq. 4.21's norm)")
        return self


class DetectSpec(Strict):
    """Fault detection, isolation and estimation (thesis ch. 3, 4.3): GTDF bank, direct UIO,
    H2 estimators and the decision logic."""

    gtdf: GTDFSpec = _D("The game-theoretic detection filters (ch. 3.2).", GTDFSpec())
    uio: UIOSpec = _D("The direct unknown input observer (ch. 3.1).", UIOSpec())
    estimator: EstimatorSpec = _D("The target fault estimators (ch. 3.3).", EstimatorSpec())
    decision: DecisionSpec = _D("Thresholds and moving averages (eq. 4.21).", DecisionSpec())
    band_hz: tuple[Pos, Pos] = _D("Band (low, high) in Hz where the decoupling metrics are taken.", (1.0, 100.0))

    @model_validator(mode="after")
    def _band_order(self):
        _band("detect.band_hz", *self.band_hz)
        return self


class FaultSignal(Strict):
    """Multi-tone actuator fault on one input channel: sum of amplitude_v[k] sin(2 pi f_k t + phase_k)."""

    channel: Annotated[int, Field(ge=1, le=4)] = _D("Actuator channel (1..4) the fault enters.")
    tones_hz: list[Pos] = _D("Fault tone frequencies f_k (Hz); below Nyquist.")
    amplitude_v: list[Pos] = _D("Amplitude of each tone (V); same length as tones_hz.")
    phase_deg: list[Real] | None = _D("Phase of each tone (deg); None: all zero.", None)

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
    """The DOBC of ch. 4 (Youla parameterisation of the LQGi): inversion estimators (H-infinity or
    H2) with resonant weights at known disturbance frequencies and a second-order high-frequency
    penalty, or (``weighting: broadband``) the low-pass m(z) / high-pass w(z) pair of ch. 4.4.1
    for disturbances of unknown frequency inside ``band_hz``."""

    estimator: Literal["q0", "bank"] = _D(
        "q0: the MIMO Q_0 of eq. 4.9; bank: the decoupled per-channel F_i of eq. 4.13.", "q0")
    weighting: Literal["tones", "broadband"] = _D(
        "tones: resonant weights at tones_hz (zeta, fu_hz, wu_ratio); broadband: the thesis's low-pass m(z) over "
        "band_hz and high-pass w(z) up to the identified model's first flexible mode (lowpass_*, highpass_*), for "
        "disturbances of unknown frequency.", "tones")
    norm: Literal["hinf", "h2"] = _D(
        "Norm of the matching problems 4.9/4.13: hinf (SB10DD, gamma bisection) or h2 (two discrete Riccati "
        "equations).", "hinf")
    lowpass_order: Annotated[int, Field(ge=1, le=6)] = _D(
        "Broadband: order of the Butterworth low-pass m(z) on the estimation error.", 4)
    lowpass_droop_db: Annotated[float, Field(gt=0, le=3.0, allow_inf_nan=False)] = _D(
        "Broadband: m(z) may fall by this much (dB) at band_hz[1]; its corner is band_hz[1] / "
        "(10^(droop/10) - 1)^(1/(2 order)).", 1.0)
    highpass_order: Annotated[int, Field(ge=1, le=6)] = _D(
        "Broadband: order of the high-pass shelf w(z) on the estimate; its high/low ratio is "
        "(top / start)^order.", 4)
    highpass_start_factor: Annotated[float, Field(gt=1.0, le=20.0, allow_inf_nan=False)] = _D(
        "Broadband: w(z) starts rising at this factor times band_hz[1] (keeps the effort penalty out of the band).",
        2.0)
    highpass_top_hz: Pos | None = _D(
        "Broadband: where w(z) reaches its high level (Hz); null: the identified model's first flexible mode "
        "(lightly damped poles above 300 Hz; 0.4 / dt_s when the model has none).", None)
    tones_hz: list[Pos] = _D("Disturbance frequencies (Hz) that get a resonant weight; below Nyquist.",
                             [20.0, 40.0, 80.0])
    peak: Pos = _D("Peak of the resonant weight W at the tones; larger rejects them harder.", 40.0)
    zeta: Pos = _D("Damping of the resonant weights; larger widens each resonance.", 0.05)
    wu: Pos = _D("Low-frequency level of the effort weight W_u = wu (1 + s/w_u)^2 / (1 + s/(sqrt(ratio) w_u))^2.", 0.5)
    fu_hz: Pos = _D("Corner w_u of W_u (Hz); the effort penalty rises above it.", 150.0)
    wu_ratio: Annotated[float, Field(gt=1.0, allow_inf_nan=False)] = _D(
        "High- to low-frequency gain ratio of W_u (> 1).", 1000.0)
    rho: Pos = _D("Residual (measurement) noise weight.", 0.1)
    reduce_tolerance: Pos = _D("Relative error allowed when reducing the DOBC filters.", 1.0e-3)
    alpha_grid: list[Annotated[float, Field(ge=0, le=1)]] = _D(
        "Blending factors alpha (0..1) tried between the robust and the nominal design.", [0.25, 0.5, 0.75])
    band_hz: tuple[Pos, Pos] = _D("Band (low, high) in Hz where the DOBC metrics are taken; high below Nyquist.",
                                  (10.0, 100.0))
    weights: Literal["fixed", "auto"] = _D(
        "auto (the default, issue 14): the stage picks the strongest of the auto_* family whose frozen-alpha gate "
        "passes on the identified model, the model at speed and the FRD-residual uncertainty set around each and "
        "whose predicted reduction is largest (auto_select; ambdesign/invert/weights.py; invert.h5 dobc_weights_*); "
        "fixed: the estimator weights as set here (tones: peak, fu_hz and a second-order W_u; broadband: peak and "
        "highpass_order), the default until s37: the second-order W_u was picked on the bench's truth (a "
        "first-order one let the 3.5 kHz mode, which neither the model nor the sweep shows, go unstable).", "auto")
    auto_peaks: list[Pos] = _D(
        "weights auto: the peak (tones) or in-band level of m(z) (broadband) tried, from the largest down.",
        [160.0, 80.0, 40.0, 20.0, 10.0, 5.0])
    auto_wu_orders: list[Annotated[int, Field(ge=1, le=4)]] = _D(
        "weights auto, tones: orders of W_u tried for each peak, the lowest (least penalising) first; the high/low "
        "ratio is wu_ratio for every order, so a higher order rises more steeply from the tones to the flexible modes "
        "(order 1, 20 dB/decade, cannot separate them: not tried by default).", [2, 3, 4])
    auto_fu_fractions: list[Annotated[float, Field(gt=0, lt=1, allow_inf_nan=False)]] = _D(
        "weights auto, tones: corners of W_u tried, as fractions of the first flexible mode of the model and the "
        "model at speed (the lower), the highest first.", [0.25, 0.125, 0.0625])
    auto_wu_bumps: list[Annotated[float, Field(gt=1.0, allow_inf_nan=False)]] = _D(
        "weights auto, tones, q0: the extended family's heights of W_u's rise at the first flexible modes of the model "
        "and the model at speed (their geometric mean, damping zeta), with the estimator's noise through the observer "
        "(eqs. 4.6/4.7); searched only when the best passing setting of the family predicts less than required_db ([]: never).",
        [10.0, 31.6])
    required_db: Pos | None = _D(
        "The predicted tone reduction (dB, eq. 4.17 on the model, worst channel and tone) the DOBC is designed for: "
        "with weights auto, a best passing setting below it sends the rule to the extended family (auto_wu_bumps); "
        "a written tones DOBC predicting less fails invert.h5's dobc_predicted_meets_verify; no dobc scenario may ask "
        "more (reduction_min_db); null: neither.", 20.0)
    auto_highpass_orders: list[Annotated[int, Field(ge=1, le=6)]] = _D(
        "weights auto, broadband: orders of the shelf w(z) tried for each level, the lowest first.", [2, 4, 6])
    auto_select: Literal["prediction", "peak"] = _D(
        "weights auto: prediction: of the candidates passing every check, the one with the largest predicted "
        "reduction (eq. 4.17 on the model: the worst channel at the tones, or over band_hz for broadband); peak: the "
        "first passing in the family's order (largest peak first).", "prediction")

    @model_validator(mode="after")
    def _band_order(self):
        _band("invert.dobc.band_hz", *self.band_hz)
        return self

    @model_validator(mode="after")
    def _auto_family(self):
        for k in ("auto_peaks", "auto_wu_orders", "auto_fu_fractions", "auto_highpass_orders"):
            if self.weights == "auto" and not getattr(self, k):
                raise ValueError(f"invert.dobc.{k}: weights auto needs at least one value to try (got [])")
        return self


class InvertSpec(Strict):
    """Plant inversion with a delay, eq. 5.37 with M = 1: F_R for each delay, H-infinity (SLICOT
    SB10DD with gamma bisection, certified by a Nevanlinna-Pick bound) and H2 (Riccati, exact)."""

    delays: list[Annotated[int, Field(ge=1, le=60)]] = _D(
        "Delays d (samples) of the inversion G F_R ~ M z^-d (eq. 5.37), one F_R each; longer delays invert "
        "better, the AFC picks among them.", [1, 3, 5, 10, 20])
    configuration: Literal[1, 2] = _D(
        "1: G_ur1 (AFC signal at the LQGi integrators); 2: G_ur2 (at the plant input). Must equal "
        "afc.configuration.", 1)
    method: Literal["hinf", "h2"] = _D("Inversion method: hinf (min ||E||_inf) or h2 (min ||E||_2).", "hinf")
    hinf_eps: Pos = _D("Regularisation of the H-infinity problem (D12 full rank); smaller is closer to exact.", 1.0e-6)
    h2_eps: Pos = _D("Regularisation of the H2 problem.", 1.0e-5)
    bisection_rtol: Pos = _D("Relative tolerance of the gamma bisection.", 1.0e-4)
    reduce_tolerance: Pos = _D("Reduced F_R keeps ||E||_inf within (1 + this) of the unreduced.", 0.01)
    recheck_points: Annotated[int, Field(ge=100, le=200000)] = _D(
        "Uniform frequency grid for the recheck of the exact norm.", 4000)
    # the reference model M of eq. 5.37: "one" (M = 1, the thesis's choice for configuration 1);
    # "lowpass", the zero-phase N(z) N(z^-1) of Remark 5 (FIR N of lowpass_taps taps, d >= taps - 1),
    # which lowers F_R's high-frequency gain (H-infinity method, configuration 1); or "highpass",
    # the DC blocker M = (1 + a)/2 (z - 1)/(z - a) with its corner at highpass_corner_hz
    # (H-infinity, configuration 2: G_ur2(1) = 0 leaves no H-infinity optimum with M = 1)
    reference: Literal["one", "lowpass", "highpass"] = _D(
        "Reference model M of eq. 5.37: one (M = 1); lowpass (zero-phase FIR of Remark 5, configuration 1, needs a "
        "delay >= lowpass_taps - 1); highpass (DC blocker, configuration 2 with hinf).", "one")
    lowpass_cutoff_hz: Pos = _D("Cutoff of the lowpass reference's FIR (Hz); below Nyquist.", 1500.0)
    lowpass_taps: Annotated[int, Field(ge=3, le=61)] = _D(
        "Taps of the lowpass reference's FIR N; delays below taps - 1 are skipped (M z^-d not causal).", 9)
    highpass_corner_hz: Pos = _D("Corner of the highpass (DC blocker) reference (Hz); below Nyquist.", 2.0)
    # configuration 2 leaves F(1) free (G_ur2(1) = 0 = M(1)); this eps bounds ||F||_inf <= gamma / eps
    hinf_eps_config2: Pos = _D(
        "Configuration 2 regularisation: bounds ||F||_inf <= gamma / eps (G_ur2(1) = 0 leaves F(1) free).", 1.0e-2)
    dobc: DOBCSpec = _D("The disturbance-observer-based control of ch. 4.", DOBCSpec())

    @model_validator(mode="after")
    def _lowpass_delays(self):
        if self.reference == "lowpass" and max(self.delays) < self.lowpass_taps - 1:
            raise ValueError(f"invert.reference: lowpass needs a delay d >= lowpass_taps - 1 = {self.lowpass_taps - 1} "
                             f"(M z^-d causal), but invert.delays = {self.delays}: raise a delay or lower lowpass_taps")
        return self


# ---------------------------------------------------------------- afc (ch. 5, 6) --------------
class ErrorWeightSpec(Strict):
    """Remark 4's frequency weighting F_L of the error the comparison laws (GAFC, pseudo-gradient)
    minimise: F_L(z) = diag(gains) N(z), N a first-order low pass of unit DC gain (none: N = 1).
    The default is I_n, as the thesis uses (ch. 6.3); the IAFC minimises the unweighted error."""

    gains: Annotated[list[Pos], Field(min_length=4, max_length=4)] = _D(
        "Per-channel weights of F_L (the diagonal; 1: unweighted).", [1.0, 1.0, 1.0, 1.0])
    lowpass_hz: Pos | None = _D("Corner of the first-order low pass N(z) in F_L (Hz); None: F_L is static.", None)

    @property
    def identity(self) -> bool:
        return self.lowpass_hz is None and all(g == 1.0 for g in self.gains)


class AFCSpec(Strict):
    """IAFC design (configuration 1: the AFC signal at the LQGi integrators, minimising the control
    command): the delay d among the F_R of ``invert.h5`` and the gain mu, from the closed-loop
    dominant pole over the speed range with the actual inversion error."""

    # 1: the AFC signal at the LQGi integrators (G_ur1); 2: at the plant input (G_ur2); the same
    # as invert.configuration, whose F_R it uses
    configuration: Literal[1, 2] = _D(
        "1: AFC signal at the LQGi integrators (G_ur1); 2: at the plant input (G_ur2). Must equal "
        "invert.configuration, whose F_R it uses.", 1)
    # "u": minimise the control command (automation balancing, G = G_ur1); "y": minimise the
    # measured position (imbalance compensation, G = G_yr1, its own F_R from invert)
    objective: Literal["u", "y"] = _D(
        "u: minimise the control command (automation balancing, ch. 6); y: minimise the measured position "
        "(imbalance compensation, configuration 1 only).", "u")
    speed_min_hz: Pos = _D("Lowest speed of the design range (Hz); the AFC engages from here.", 20.0)
    speed_max_hz: Pos | None = _D(
        "Highest speed of the design range (Hz), above speed_min_hz; None: the largest plant.speeds_hz.", None)
    n_speeds: Annotated[int, Field(ge=2, le=200)] = _D("Speeds in the design grid; the pole is checked at each.", 16)
    gain_margin: Annotated[float, Field(gt=1.0, allow_inf_nan=False)] = _D(
        "Gain margin of the adaptation gain: mu <= mu_bar / gain_margin (> 1).", 2.0)
    advance_samples: Annotated[int, Field(ge=0)] = _D(
        "Phase advance d1 (samples); the adaptation delay is d2 = d - d1.", 0)
    # the chirp analysis of ch. 5.7 (Theorem 5): a linear ramp 0 -> speed_max in this time
    chirp_ramp_s: Span = _D("Ramp time of the chirp analysis of ch. 5.7 (Theorem 5): 0 -> speed_max (s).", 5.0)
    error_weight: ErrorWeightSpec = _D(
        "Remark 4's weighting F_L of the comparison laws' error (GAFC, pseudo-gradient): gains and an optional "
        "low pass; default I_n (the thesis's choice).", ErrorWeightSpec())

    @model_validator(mode="after")
    def _speed_range(self):
        if self.speed_max_hz is not None and self.speed_max_hz <= self.speed_min_hz:
            raise ValueError(f"afc.speed_max_hz = {self.speed_max_hz:g} must be above afc.speed_min_hz = "
                             f"{self.speed_min_hz:g} (the design speed range)")
        return self


# ---------------------------------------------------------------- verify ---------------------
_SEED = "Seed of the sensor noise of this scenario."
_NAME = "Name of the scenario (its figure verify_NAME.png and its metrics); unique within verify.scenarios."


_LIFT_SUBSTEPS = (
    "Least integration substeps of the truth simulation for the run (bench and fe plants; the larger of this and "
    "plant.substeps): the rotor resting on its touchdown bearings is a stiff contact, as in experiment.contact (issue 14, "
    "zoo-s0-022: at 4 substeps the 3.8 kg rotor chatters numerically on its bearings with no controller at all, gap "
    "190-203 um, and both lifts saturate the current with 417 / 453 contact samples after the lift; at 16 and 64 it "
    "rests 3.6 um in the contact and both lift cleanly, 0.30 of the current limit).")
LiftSubsteps = Annotated[int, Field(ge=1, le=64)]


class LevitateScenario(Strict):
    """Lift the rotor from the touchdown bearings with the experiment controller and hold it."""

    kind: Literal["levitate"] = _D("Scenario kind: levitate.", "levitate")
    name: str = _D(_NAME, "levitate")
    controller: Literal["initial"] = _D("Controller of the scenario: initial (experiment.pid, chain or file).",
                                        "initial")
    lift_s: Span = _D("Time of the lift from the touchdown bearings (s).", 0.3)
    hold_s: Span = _D("Levitated hold after the lift (s).", 2.0)
    centre_tolerance_um: Pos = _D("Gate: largest |mean position| during the hold (um).", 5.0)
    lift_margin_um: Pos = _D("Lifted = both touchdown gaps this far inside the clearance (um).", 20.0)
    overshoot_fraction: Pos = _D(
        "Gate: overshoot past the centre after the lift, as a fraction of the travel (the resting reading); 0.1 is a "
        "well-damped servo's (zeta ~ 0.6).", 0.1)
    substeps: LiftSubsteps = _D(_LIFT_SUBSTEPS, 16)
    seed: Seed = _D(_SEED, 11)


class LiftoffLQGiScenario(Strict):
    """Lift from the touchdown bearings with the lift-off LQGi, hand over to the LQGi, hold."""

    kind: Literal["liftoff_lqgi"] = _D("Scenario kind: liftoff_lqgi.", "liftoff_lqgi")
    name: str = _D(_NAME, "liftoff_lqgi")
    lift_s: Span = _D("Time of the lift with the lift-off LQGi (s).", 0.3)
    settle_s: Span = _D("Time after the lift, before the hand-over starts (s).", 0.3)
    hold_s: Span = _D("Hold with the LQGi after the hand-over (s); the steady error is taken over its last 0.5 s.", 1.5)
    steady_error_um: Pos = _D("Gate: largest |mean position| over the last 0.5 s (um).", 1.0)
    lift_margin_um: Pos = _D("Lifted = both touchdown gaps this far inside the clearance (um).", 20.0)
    # None by default: on the bench variant the hand-over moves the rotor 141 um (ambs_variant.yaml, issue 18), a
    # design defect the lift-off/LQGi pair has there; the bench recipe gates both (0.1, 0.025)
    overshoot_fraction: Pos | None = _D(
        "Gate: overshoot past the centre after the lift (the hand-over included), as a fraction of the travel (the "
        "resting reading); 0.1 is a well-damped servo's (zeta ~ 0.6); None: reported only.", None)
    handover_transient_max_fraction: Pos | None = _D(
        "Gate: largest position change from the hand-over start until 0.1 s after it, as a fraction of the touchdown "
        "clearance; 0.025 is 5 um on the bench's 200 um, a quarter of the lift margin: a planned controller switch must "
        "not move the rotor more than a small disturbance would; None: reported only.", None)
    substeps: LiftSubsteps = _D(_LIFT_SUBSTEPS, 16)
    seed: Seed = _D(_SEED, 12)


class StepForceScenario(Strict):
    """A step force at one bearing while levitated with the LQGi; the integrators return the
    rotor to the centre."""

    kind: Literal["step_force"] = _D("Scenario kind: step_force.", "step_force")
    name: str = _D(_NAME, "step_force")
    axis: Annotated[int, Field(ge=1, le=4)] = _D("Actuator axis of the force: 1..4 = front v, front w, rear v, rear w.",
                                                 1)
    force_n: Real = _D("Step force (N); its sign sets the direction.", 50.0)
    step_at_s: Span = _D("Time of the step (s), before duration_s.", 0.2)
    duration_s: Span = _D("Length of the run (s).", 1.5)
    settle_band_um: Pos = _D("Settled = the deviation stays within this band after the step (um).", 1.0)
    steady_error_um: Pos = _D("Gate: largest steady error over the last 0.3 s (um); the integrators remove it.", 0.5)
    settling_time_max_s: Pos = _D("Gate: longest settling time into settle_band_um (s).", 0.5)
    peak_factor_max: Annotated[float, Field(gt=1.0, allow_inf_nan=False)] = _D(
        "Gate: the peak deviation within this factor (either way) of the design's prediction, the identified model in "
        "closed loop with the LQGi under the force's input-equivalent command (F / (k_i k_a)); 1.25 leaves room for the "
        "amplifier lag and the force-law nonlinearity the prediction neglects, not for a wrong model.", 1.25)
    seed: Seed = _D(_SEED, 13)

    @model_validator(mode="after")
    def _step_in_run(self):
        if self.step_at_s >= self.duration_s:
            raise ValueError(f"verify.scenarios[{self.name}].step_at_s = {self.step_at_s:g} must be below duration_s = {self.duration_s:g} "
                             "(the step happens within the run)")
        return self


class FaultScenario(Strict):
    """Thesis ch. 3.4: faults injected into the actuator channels with the LQGi in the loop.

    ``plant: model`` runs the identified design model (linear, no noise: Fig. 3.1), ``truth`` the
    nonlinear high-order bench plant with sensor noise (Figs. 3.2-3.4)."""

    kind: Literal["fault"] = _D("Scenario kind: fault.", "fault")
    name: str = _D(_NAME, "fault_case1_robust")
    plant: Literal["model", "truth"] = _D(
        "model: the identified design model, linear and noise-free (Fig. 3.1); truth: the nonlinear bench plant "
        "with noise (Figs. 3.2-3.4), or on a plant file the file's linear model with its noise.", "truth")
    faults: list[FaultSignal] = Field(default_factory=_case1_faults,
                                      description="The injected actuator faults (default: case 1, channels 1 and 2).")
    onset_s: Span = _D("Fault onset time (s), before duration_s.", 0.5)
    duration_s: Span = _D("Length of the run (s), from the start (not from the onset).", 2.0)
    score_after_s: NonNegSpan = _D("NRMSE scored over [onset_s + this, duration_s] (s).", 0.3)
    direct_uio_nrmse_max: Pos | None = _D("Gate on the direct UIO's NRMSE (fault_case1_ideal); None: no gate.", None)
    gtdf_nrmse_max: Pos | None = _D("Gate on the GTDF estimators' NRMSE; None: no gate.", None)
    gtdf_better_than_direct: bool = _D(
        "Gate: the GTDF estimates beat the direct UIO's; applied only where the direct UIO exists and did not diverge "
        "(direct_uio_diverged_nrmse), else its divergence is reported as the metric direct_uio_diverged.", False)
    direct_uio_diverged_nrmse: Pos = _D(
        "The direct UIO has diverged when its worst NRMSE exceeds this (1: worse than estimating zero).", 1.0)
    isolation: bool = _D("Gate: each detector fires for its own channel only.", True)
    detection_delay_max_s: Pos = _D("Gate: longest onset -> beta_i = 1 delay, for every faulty channel (s).", 0.05)
    direct_uio_expected: Literal["exists", "absent", "any"] = _D(
        "Gate on the existence of the direct UIO for these channels (ch. 3.1): exists, absent or any.", "any")
    speed_hz: NonNeg = _D(
        "Rotation speed (Hz), plant truth on a bench plant only: 0 at standstill; above 0 the rotor is spun up "
        "beforehand and held there with the plant's unbalance and runout, and the decision reads the residual through "
        "detect.decision's notches (a fault at other tones than the notched lines must still be isolated in time).",
        0.0)
    seed: Seed = _D(_SEED, 31)

    @model_validator(mode="after")
    def _scored_window(self):
        if self.onset_s + self.score_after_s >= self.duration_s:
            raise ValueError(f"verify.scenarios[{self.name}].onset_s + score_after_s = {self.onset_s + self.score_after_s:g} must be below "
                             f"duration_s = {self.duration_s:g} (the NRMSE window [onset + score_after, end] is empty)")
        if self.speed_hz > 0 and self.plant != "truth":
            raise ValueError(f"verify.scenarios[{self.name}].speed_hz = {self.speed_hz:g} needs plant: truth (the identified "
                             "model has no rotation)")
        return self


class HealthyScenario(Strict):
    """Noise only, LQGi alone on the truth plant, at standstill or spinning with the plant's
    unbalance and runout: no detector may fire, on a record independent of the thresholds'
    calibration run (another seed than detect.decision.seed)."""

    kind: Literal["healthy"] = _D("Scenario kind: healthy.", "healthy")
    name: str = _D(_NAME, "healthy")
    duration_s: Span = _D("Length of the run (s); longer is a stricter false-alarm test (one alarm in T s is "
                          "3600/T per hour).", 10.0)
    speed_hz: NonNeg = _D("Rotation speed (Hz): 0 at standstill; above 0 the plant's unbalance and runout act "
                          "(bench plants only).", 0.0)
    profile: Literal["constant", "ramp"] = _D(
        "constant: spun up beforehand, speed_hz from the start; ramp: levitated at rest for 1 s, up to speed_hz in "
        "ramp_s, held, and down to rest in ramp_s at the end of duration_s.", "constant")
    ramp_s: Span = _D("Duration of each ramp (s), profile ramp; 2 ramp_s below duration_s.", 5.0)
    seed: Seed = _D(_SEED + " Must differ from detect.decision.seed (the thresholds' calibration record).", 32)

    @model_validator(mode="after")
    def _ramps_fit(self):
        if self.profile == "ramp" and (self.speed_hz <= 0 or 1.0 + 2 * self.ramp_s >= self.duration_s):
            raise ValueError(f"verify.scenarios[{self.name}]: profile ramp needs speed_hz > 0 and 1 s + 2 ramp_s = "
                             f"{1.0 + 2 * self.ramp_s:g} below duration_s = {self.duration_s:g}")
        return self


_REDUCTION = "; None: no gate."


class SpinScenario(Strict):
    """Thesis ch. 6.4: unbalance and runout through a speed profile, LQGi alone against the AFCs.

    ``profile: ramp`` spins up linearly to ``speed_hz`` in ``ramp_s``, holds ``hold_s`` and spins
    down (Figs. 6.16-6.19); ``constant`` holds ``speed_hz`` from the start (the rotor spun up
    beforehand) and switches the AFC on at ``afc_on_s`` (decay, Fig. 6.15)."""

    kind: Literal["spin"] = _D("Scenario kind: spin.", "spin")
    name: str = _D(_NAME, "spin_500hz")
    profile: Literal["ramp", "constant"] = _D(
        "ramp: up in ramp_s, hold hold_s, down (Figs. 6.16-6.19); constant: hold speed_hz, AFC on at afc_on_s "
        "(Fig. 6.15).", "ramp")
    speed_hz: Pos = _D("Spin speed of the hold (Hz).", 500.0)
    ramp_s: Span = _D("Duration of each ramp (s), profile ramp.", 5.0)
    hold_s: Span = _D("Duration of the constant-speed hold (s); ramp: the hold is scored from 1 s after the "
                      "ramp, so above 1 s.", 6.0)
    afc_on_s: NonNegSpan = _D("AFC switch-on time (s), profile constant; below hold_s.", 0.0)
    noise_std_um: NonNeg = _D("Sensor noise of this scenario (um, standard deviation), ch. 6.4.", 0.5)
    runs: list[Literal["iafc", "iafc_double", "gafc_mm", "gafc_fx", "gafc_regressor", "pseudo_gradient",
                       "gafc_mm_normalised", "gafc_fx_normalised", "gafc_regressor_normalised",
                       "pseudo_gradient_normalised"]] = _D(
        "AFC variants run against the LQGi alone: iafc (ch. 5), iafc_double (1x and 2x), the GAFC realisations "
        "(gafc_mm: Gamma = I, Phi = G^H, matrix multiplication (6.14); gafc_fx: filtered-X (6.16); gafc_regressor: "
        "Gamma = G^H, Phi = I (6.13)) and the pseudo-gradient (6.10, 6.11); *_normalised: the gain mu / "
        "sigma_max(G_k)^2 at speed_hz.",
        ["gafc_mm", "gafc_fx", "iafc"])
    hold_reduction_min_db: Pos | None = _D(
        "Gate: IAFC reduction of the synchronous control effort at constant speed (dB)" + _REDUCTION, 40.0)
    ramp_reduction_min_db: Pos | None = _D(
        "Gate: IAFC reduction during the ramps (dB)" + _REDUCTION, 10.0)
    gafc_comparison: bool = _D(
        "Gate: the IAFC reduces more than the best normalised GAFC run (gafc_*_normalised), at the hold and, "
        "where one runs on a ramp, during the ramps; a GAFC at the IAFC's gain barely adapts and is never compared.",
        True)
    harmonic2_reduction_min_db: Pos | None = _D(
        "Gate: double-tone IAFC reduction of the 2x harmonic (dB)" + _REDUCTION, None)
    all_runs_reduction_min_db: Pos | None = _D("Gate: reduction of every run (dB, gafc_realisations)" + _REDUCTION, None)
    decay_check: bool = _D("Also run a constant-speed IAFC switch-on and compare its decay with the predicted pole.",
                           True)
    decay_gate: bool = _D("Gate the decay rate on decay_tolerance (else only reported).", True)
    decay_tolerance: Pos = _D("Relative tolerance of the measured against the predicted decay rate.", 0.1)
    prediction_factor: Annotated[float, Field(gt=1.0, allow_inf_nan=False)] = _D(
        "Gate of the comparison-law runs (GAFC, pseudo-gradient) against Theorem 3's loop: a run predicted stable "
        "decays (profile constant: a noise-free switch-on, its envelope's rate from 10 % to 0.1 %) at a rate within "
        "[slowest AFC mode / factor, fastest AFC mode x factor] of the prediction; a run predicted unstable is "
        "reported as expected to diverge, and measured and predicted must agree (the filtered-X run's decay is "
        "reported only: Lemma 1 needs its regressor filters in steady state, Fig. 6.15 starts them at the "
        "switch-on).", 1.25)
    seed: Seed = _D(_SEED, 41)

    @model_validator(mode="after")
    def _profile_times(self):
        if self.profile == "constant" and self.afc_on_s >= self.hold_s:
            raise ValueError(f"verify.scenarios[{self.name}].afc_on_s = {self.afc_on_s:g} must be below hold_s = {self.hold_s:g} "
                             "(profile constant: the AFC switches on during the hold)")
        if self.profile == "ramp" and self.hold_s <= 1.0:
            raise ValueError(f"verify.scenarios[{self.name}].hold_s = {self.hold_s:g} must be above 1 s with profile ramp "
                             "(the hold is scored from 1 s after the ramp)")
        return self


class Disturbance(Strict):
    """An input disturbance on one actuator channel: a sinusoid (``kind: tone``) or band-limited
    Gaussian noise (``kind: band_noise``, flat inside ``band_hz``, the scenario's seed)."""

    channel: Annotated[int, Field(ge=1, le=4)] = _D("Actuator channel (1..4) of the disturbance.")
    kind: Literal["tone", "band_noise"] = _D("tone: a sinusoid at freq_hz; band_noise: noise flat over band_hz.",
                                             "tone")
    freq_hz: Pos | None = _D("Tone frequency (Hz); below Nyquist (kind tone).", None)
    band_hz: tuple[Pos, Pos] | None = _D("Band (low, high) of the noise (Hz), high below Nyquist (kind band_noise).",
                                         None)
    amplitude_v: Pos = _D("Tone amplitude, or rms of the noise (V).")

    @model_validator(mode="after")
    def _kind_fields(self):
        if self.kind == "tone" and (self.freq_hz is None or self.band_hz is not None):
            raise ValueError("a tone disturbance needs freq_hz (and no band_hz)")
        if self.kind == "band_noise":
            if self.band_hz is None or self.freq_hz is not None:
                raise ValueError("a band_noise disturbance needs band_hz (and no freq_hz)")
            _band("band_hz", *self.band_hz)
        return self

    @property
    def top_hz(self) -> float:
        """Its highest frequency (Hz): the tone, or the band's upper edge."""
        return float(self.freq_hz if self.kind == "tone" else self.band_hz[1])


class DOBCScenario(Strict):
    """Thesis ch. 4.5 (Figs. 4.10, 4.11): sinusoidal input disturbances at standstill, LQGi alone
    against LQGi + the integrated DOBC and fault detection."""

    kind: Literal["dobc"] = _D("Scenario kind: dobc.", "dobc")
    name: str = _D(_NAME, "dobc_20hz")
    disturbances: list[Disturbance] = Field(
        default_factory=lambda: [Disturbance(channel=1, freq_hz=20.0, amplitude_v=0.2),
                                 Disturbance(channel=2, freq_hz=20.0, amplitude_v=0.2)],
        description="The input disturbances (default: 20 Hz, 0.2 V on channels 1 and 2).")
    onset_s: Span = _D("Disturbance onset (s).", 0.5)
    duration_s: Span = _D("Length of the run (s), from the start.", 3.0)
    score_window_s: Span = _D("Output tones are scored over this final window (s); a whole number of periods.", 1.0)
    transient_s: Span = _D("Activation transient after the onset (s): detectors settle, then the bound applies.", 0.3)
    reduction_min_db: Pos = _D("Gate: reduction of the output tones by the DOBC (dB).", 20.0)
    # peak |y| while the DOBC switches on, relative to LQGi alone in the same window (<= 1: the
    # activation never makes the response worse than not compensating)
    transient_max_ratio: Pos = _D(
        "Gate: peak |y| while the DOBC switches on relative to the LQGi alone (<= 1: never worse).", 1.0)
    # the design's own prediction (eq. 4.17 on the identified model) against what verify measures
    model_error: Annotated[float, Field(gt=0, lt=1, allow_inf_nan=False)] | None = _D(
        "Gate: the measured reduction within 20 log10(1 + e / a) dB of the prediction of eq. 4.17 on the identified "
        "model (a = 10^(-predicted/20), the predicted residual ratio), e the relative plant-model error a rig engineer "
        "accepts in the disturbance band (0.05: the bench's FRD sits within 1-5 % of its model over 10-100 Hz, "
        "invert.h5 dobc_model_error_band); null: prediction reported, not gated.", 0.05)
    seed: Seed = _D(_SEED, 51)

    @model_validator(mode="after")
    def _one_kind(self):
        if len({ds.kind for ds in self.disturbances}) > 1:
            raise ValueError(f"verify.scenarios[{self.name}].disturbances: tones and band_noise in one scenario; the "
                             "tones are scored per frequency and the noise over its band: use two scenarios")
        return self

    @model_validator(mode="after")
    def _windows(self):
        after = self.duration_s - self.onset_s
        if self.onset_s + self.transient_s >= self.duration_s:
            raise ValueError(f"verify.scenarios[{self.name}].onset_s + transient_s = {self.onset_s + self.transient_s:g} must be below "
                             f"duration_s = {self.duration_s:g}")
        if self.score_window_s > after + 1e-12:
            raise ValueError(f"verify.scenarios[{self.name}].score_window_s = {self.score_window_s:g} must fit after the onset: expected at most "
                             f"duration_s - onset_s = {after:g}")
        return self


Scenario = Annotated[Union[LevitateScenario, LiftoffLQGiScenario, StepForceScenario, FaultScenario, HealthyScenario,
                           SpinScenario, DOBCScenario],
                     Field(discriminator="kind")]


class VerifySpec(Strict):
    """Closed-loop scenarios on the nonlinear truth plant (a plant file: on its linear model), each with its own gates."""

    scenarios: list[Scenario] = Field(
        default_factory=lambda: [LevitateScenario(), LiftoffLQGiScenario(), StepForceScenario()],
        description="The scenarios, each selected by its kind: levitate, liftoff_lqgi, step_force, fault, healthy, "
                    "spin, dobc. On a plant file the linear ones (fault, healthy, dobc) run on the file's model and "
                    "the others are reported not applicable; empty for measured plants (no plant model).")


# ---------------------------------------------------------------- recipe ---------------------


class Recipe(Strict):
    """One design: the plant and every stage's settings."""

    name: str = _D("Name of the design, written into every artefact.", "bench-spindle")
    dt_s: Annotated[float, Field(gt=0, le=1e-2)] = _D(
        "Control sample period (s); thesis ch. 2: 10 kHz. Every frequency key must stay below 1/(2 dt_s).", 1e-4)
    plant: PlantSpec = _D("The plant: source bench (default), fe, file or measured.", BenchPlant())
    experiment: ExperimentSpec = _D("Identification experiments and the controller that runs them (ch. 2.1).",
                                    ExperimentSpec())
    identify: IdentifySpec = _D("ARX identification of the design model (ch. 2.1).", IdentifySpec())
    stabilise: StabiliseSpec = _D("The LQGi controllers and their gates (ch. 2.1, 6.3).", StabiliseSpec())
    detect: DetectSpec = _D("Fault detection, isolation and estimation (ch. 3, 4.3).", DetectSpec())
    invert: InvertSpec = _D("Plant inversion F_R (ch. 5.5, 6.3) and the DOBC (ch. 4).", InvertSpec())
    afc: AFCSpec = _D("Adaptive feedforward cancellation design (ch. 5, 6).", AFCSpec())
    verify: VerifySpec = _D("Closed-loop verification scenarios.", VerifySpec())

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
    def _resources(self):
        """Estimate the samples the experiments, the healthy run and the scenarios simulate and the
        ARX regressor's memory, and refuse what would run for hours or allocate beyond the limits."""
        dt, ex = self.dt_s, self.experiment
        recs = []
        if not isinstance(self.plant, MeasuredPlant):
            p = ex.prbs
            recs += [("experiment.prbs.duration_s", p.settle_s + p.duration_s),
                     ("experiment.prbs.validation_duration_s", p.settle_s + p.validation_duration_s)]
            if ex.prbs_at_speed and isinstance(self.plant, (BenchPlant, FEPlant)):
                recs.append(("experiment.prbs.duration_s (at speed)", p.settle_s + p.duration_s))
            sw = ex.sweep
            recs.append(("experiment.sweep ((n_freq + its extension) x (settle_s + measure_s))",
                         (sw.n_freq + len(sw.extension_hz(dt))) * (sw.settle_s + sw.measure_s)))
        recs.append(("detect.decision.healthy_duration_s", self.detect.decision.healthy_duration_s))
        for sc in self.verify.scenarios:
            if hasattr(sc, "duration_s"):
                span = sc.duration_s
            elif isinstance(sc, SpinScenario):
                span = (2 * sc.ramp_s + sc.hold_s) * (len(sc.runs) + 1) + (sc.hold_s if sc.decay_check else 0.0)
            else:
                span = sum(getattr(sc, k, 0.0) for k in ("lift_s", "settle_s", "hold_s"))
            recs.append((f"verify.scenarios[{sc.name}]", span))
        samples = [(k, t / dt) for k, t in recs]
        big = [(k, n) for k, n in samples if n > MAX_RECORD_SAMPLES]
        if big:
            k, n = big[0]
            raise ValueError(f"{k} with dt_s = {dt:g} s simulates {n:.3g} samples (about {n * 4 * 8 * 3 / 1e9:.3g} GB of "
                             f"records): above the limit of {MAX_RECORD_SAMPLES:.0e} samples per run; shorten it or "
                             "raise dt_s")
        total = sum(n for _, n in samples)
        if total > MAX_TOTAL_SAMPLES:
            raise ValueError(f"the experiments and scenarios simulate {total:.3g} samples in all (dt_s = {dt:g} s; "
                             f"at roughly 1e5 samples/s about {total / 1e5 / 3600:.2g} h): above the limit of "
                             f"{MAX_TOTAL_SAMPLES:.0e}; shorten experiment.sweep, the records or verify.scenarios")
        if not isinstance(self.plant, MeasuredPlant):
            na, nb = self.identify.largest_na_nb
            n = (ex.prbs.duration_s / dt) * 4 * (na + nb) * 8
            if n > MAX_ARX_BYTES:
                raise ValueError(f"identify.na = {na}, nb = {nb} on a {ex.prbs.duration_s:g} s "
                                 f"PRBS record at dt_s = {dt:g} s need a {n / 1e9:.3g} GB ARX regressor: above "
                                 f"{MAX_ARX_BYTES / 1e9:g} GB; shorten experiment.prbs.duration_s or lower na, nb")
        return self

    @model_validator(mode="after")
    def _dobc_asks_what_it_is_designed_for(self):
        req = self.invert.dobc.required_db
        for sc in self.verify.scenarios:
            if isinstance(sc, DOBCScenario) and req is not None and sc.reduction_min_db > req:
                raise ValueError(f"verify.scenarios[{sc.name}].reduction_min_db = {sc.reduction_min_db:g} dB: above "
                                 f"invert.dobc.required_db = {req:g} dB, the reduction the DOBC is designed for; expected "
                                 "at most required_db (raise invert.dobc.required_db or lower the scenario's gate)")
        return self

    @model_validator(mode="after")
    def _scenarios_need_a_plant_model(self):
        if self.verify.scenarios and self.plant.source == "measured":
            raise ValueError(
                "verify.scenarios: the scenarios run on a plant model (the nonlinear truth of plant.source bench or "
                "fe, or the linear model of plant.source file); measured records have none: set verify.scenarios: []")
        return self

    @model_validator(mode="after")
    def _below_nyquist(self):
        nyq = 0.5 / self.dt_s
        freqs = [("experiment.sweep.f_max_hz", self.experiment.sweep.f_max_hz),
                 ("identify.frd_band_hz[1]", self.identify.frd_band_hz[1]),
                 ("detect.band_hz[1]", self.detect.band_hz[1]),
                 ("invert.dobc.band_hz[1]", self.invert.dobc.band_hz[1])]
        freqs += [(f"invert.dobc.tones_hz[{i}]", f) for i, f in enumerate(self.invert.dobc.tones_hz)]
        if self.invert.dobc.highpass_top_hz is not None:
            freqs.append(("invert.dobc.highpass_top_hz", self.invert.dobc.highpass_top_hz))
        if self.invert.reference == "lowpass":
            freqs.append(("invert.lowpass_cutoff_hz", self.invert.lowpass_cutoff_hz))
        if self.invert.reference == "highpass":
            freqs.append(("invert.highpass_corner_hz", self.invert.highpass_corner_hz))
        c = self.experiment.controller
        if isinstance(c, ChainController):
            for side in ("front", "rear"):
                for i, st in enumerate(getattr(c, side)):
                    for k in ("f_zero_hz", "f_pole_hz", "f_hz"):
                        if hasattr(st, k):
                            freqs.append((f"experiment.controller.{side}[{i}].{k}", getattr(st, k)))
        for sc in self.verify.scenarios:
            if isinstance(sc, FaultScenario):
                freqs += [(f"verify.scenarios[{sc.name}].faults[{j}].tones_hz", max(fs.tones_hz, default=0.0))
                          for j, fs in enumerate(sc.faults)]
            if isinstance(sc, DOBCScenario):
                freqs += [(f"verify.scenarios[{sc.name}].disturbances[{j}]." + ("freq_hz" if d.kind == "tone" else "band_hz[1]"),
                           d.top_hz) for j, d in enumerate(sc.disturbances)]
        bad = [f"{k} = {f:g}" for k, f in freqs if f >= nyq]
        if bad:
            raise ValueError(f"{', '.join(bad)}: expected below the Nyquist frequency 1/(2 dt_s) = {nyq:g} Hz")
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


MAX_RECIPE_BYTES = 1 << 20  # a recipe is a few kB of text
MAX_RECIPE_NODES = 100_000  # values after expanding YAML aliases (an alias bomb expands to billions)


class _UniqueKeyLoader(getattr(yaml, "CSafeLoader", yaml.SafeLoader)):
    """SafeLoader that refuses a key given twice in one mapping (PyYAML keeps the last one): on
    libyaml's C parser where PyYAML has it (``yaml.CSafeLoader``; the same safe constructors, the
    parse about 5x faster), else the pure-Python ``yaml.SafeLoader``."""


def _construct_mapping(loader, node, deep=False):
    seen: dict = {}
    for k_node, _ in node.value:
        if k_node.tag == "tag:yaml.org,2002:merge":
            continue
        k = loader.construct_object(k_node, deep=True)
        try:
            hash(k)
        except TypeError:
            raise yaml.constructor.ConstructorError(None, None, f"a key must be a name, got {k!r}",
                                                    k_node.start_mark) from None
        if k in seen:
            raise yaml.constructor.ConstructorError(
                f"while reading the mapping at line {node.start_mark.line + 1}", None,
                f"duplicate key {k!r} (first given at line {seen[k]}); YAML would silently keep only the last value",
                k_node.start_mark)
        seen[k] = k_node.start_mark.line + 1
    return yaml.SafeLoader.construct_mapping(loader, node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def _expanded_size(obj, memo: dict | None = None) -> int:
    """Number of values after expanding shared (aliased) parts, computed without expanding them."""
    memo = {} if memo is None else memo
    if id(obj) in memo:
        return memo[id(obj)]
    n = 1
    if isinstance(obj, dict):
        memo[id(obj)] = 1  # a cycle (recursive alias) counts once here and is refused by pydantic
        n += sum(_expanded_size(k, memo) + _expanded_size(v, memo) for k, v in obj.items())
    elif isinstance(obj, list):
        memo[id(obj)] = 1
        n += sum(_expanded_size(v, memo) for v in obj)
    memo[id(obj)] = n
    return n


def read_recipe_text(path: Path) -> str:
    """The recipe's text: a file (not a folder), at most 1 MB, UTF-8 (a byte-order mark is fine),
    not binary; else RecipeError."""
    if path.is_dir():
        raise RecipeError(f"{path}: is a folder; give the recipe's YAML file")
    if not path.is_file():
        raise RecipeError(f"{path}: recipe file not found")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise RecipeError(f"{path}: cannot read the recipe: {exc.strerror or exc}") from None
    if len(data) > MAX_RECIPE_BYTES:
        raise RecipeError(f"{path}: {len(data) / 1e6:.1f} MB is not a recipe (a recipe is a YAML text of a few kB; "
                          f"at most {MAX_RECIPE_BYTES >> 20} MB)")
    if b"\0" in data:
        raise RecipeError(f"{path}: a binary file (it contains NUL bytes), not a YAML recipe")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise RecipeError(f"{path}: not UTF-8 text (byte {exc.start} is {data[exc.start:exc.start + 1]!r}); "
                          "save the recipe as UTF-8") from None


def load_recipe(path: str | Path, deep: bool = False) -> Recipe:
    """Read and validate a recipe; any problem raises RecipeError naming file and key path.
    ``deep`` (``amb check``) also reads the files the recipe points to and builds the plant
    model, so that a recipe that passes does not fail in a stage on them (:func:`check_meaning`)."""
    path = Path(path)
    text = read_recipe_text(path)
    try:
        raw = yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as exc:
        if "maximum nesting depth" in str(exc):  # libyaml's own limit (the pure-Python parser recurses instead)
            raise RecipeError(f"{path}: not valid YAML: nested too deeply ({exc})") from None
        raise RecipeError(f"{path}: not valid YAML: {exc}") from None
    except RecursionError:
        raise RecipeError(f"{path}: not valid YAML: nested too deeply") from None
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise RecipeError(f"{path}: expected a mapping of recipe sections at the top level")
    if _expanded_size(raw) > MAX_RECIPE_NODES:
        raise RecipeError(f"{path}: expands to more than {MAX_RECIPE_NODES} values (YAML aliases repeated within "
                          "each other); write the recipe out without nested aliases")
    try:
        recipe = Recipe.model_validate(raw)
    except ValidationError as exc:
        raise RecipeError(_format_errors(path, exc)) from None
    except RecursionError:
        raise RecipeError(f"{path}: invalid recipe: nested too deeply (a recursive YAML alias?)") from None
    keys = {FilePlant: ["path"], MeasuredPlant: ["prbs_path", "validation_path", "sweep_path"]}.get(type(recipe.plant), [])
    upd = {}
    if isinstance(recipe.plant, MeasuredPlant) and recipe.plant.contact_path is not None:
        keys = keys + ["contact_path"]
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
    if deep:
        check_meaning(recipe, path)
    return recipe


def check_meaning(recipe: Recipe, path: Path) -> None:
    """What only reading the files and building the models finds (``amb check``): the plant file's
    or controller's shapes and dt, the measured records (format, rate, NaN, clipping), the FE
    model (its matrices, node positions, modes), the bench rotor's modes and the initial
    controller.  Raises RecipeError naming the recipe and the key."""
    from .errors import AmbError

    def run(key: str, fn):
        try:
            return fn()
        except AmbError as exc:
            raise RecipeError(f"{path}: {key}: {exc}") from None
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            raise RecipeError(f"{path}: {key}: {exc}") from None

    spec, dt = recipe.plant, recipe.dt_s
    if isinstance(spec, FilePlant):
        from .bench.fileplant import load_state_space

        *_, fdt = run("plant.path", lambda: load_state_space(spec.path, system=spec.system))
        if abs(fdt - dt) > 1e-12 * dt:
            raise RecipeError(f"{path}: plant.path: {spec.path}: dt = {fdt} s but the recipe's dt_s = {dt} s")
    elif isinstance(spec, MeasuredPlant):
        from .bench.measured import read_record, read_sweep

        run("plant.prbs_path", lambda: read_record(spec.prbs_path, dt))
        val = run("plant.validation_path", lambda: read_record(spec.validation_path, dt))
        if val.excitation is None:
            raise RecipeError(f"{path}: plant.validation_path: {spec.validation_path}: the validation record needs "
                              "the excitation columns x1..x4 (the closed-loop validation simulation is driven by them)")
        run("plant.sweep_path", lambda: read_sweep(spec.sweep_path))
        if spec.contact_path is not None:
            run("plant.contact_path", lambda: read_record(spec.contact_path, dt, open_loop=True))
    else:
        from .bench.spindle import build_spindle

        run("plant.fe" if isinstance(spec, FEPlant) else "plant.rotor", lambda: build_spindle(spec))
    from .bench.initial import initial_controller

    run("experiment.controller" if recipe.experiment.controller is not None else "experiment.pid",
        lambda: initial_controller(recipe.experiment, dt))


# ---------------------------------------------------------------- explain --------------------
_UNITS = [  # name suffix -> unit, longest first
    ("_v_per_um_s", "V/(um s)"), ("_v_s_per_um", "V s/um"), ("_v_per_um", "V/um"), ("_ns_per_m", "N s/m"),
    ("_n_per_m", "N/m"), ("_m_per_s2", "m/s^2"), ("_a_per_v", "A/V"), ("_kgm2", "kg m^2"), ("_kgm3", "kg/m^3"),
    ("_samples", "samples"), ("_bits", "bits"), ("_hz", "Hz"), ("_db", "dB"), ("_deg", "deg"), ("_um", "um"),
    ("_pa", "Pa"), ("_kg", "kg"), ("_s", "s"), ("_v", "V"), ("_a", "A"), ("_n", "N"), ("_m", "m"),
]
_TAG_FIELDS = ("source", "kind", "type")
_BOUNDS = [(at.Gt, "gt", ">"), (at.Ge, "ge", ">="), (at.Lt, "lt", "<"), (at.Le, "le", "<="),
           (at.MinLen, "min_length", "min length"), (at.MaxLen, "max_length", "max length")]


def _unit(name: str) -> str | None:
    return next((u for suf, u in _UNITS if name.endswith(suf)), None)


def _constraints(metadata) -> list[str]:
    out = []
    for m in metadata:
        for cls, attr, sym in _BOUNDS:
            if isinstance(m, cls):
                out.append(f"{sym} {getattr(m, attr):g}")
        if getattr(m, "allow_inf_nan", None) is False:
            out.append("finite")
        if isinstance(m, FieldInfo):
            out += _constraints(m.metadata)
    return out


def _models_in(ann) -> list[type[BaseModel]]:
    """The recipe models an annotation refers to (through Annotated, unions, Optional, lists, tuples)."""
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return [ann]
    out = []
    for a in typing.get_args(ann):
        for m in _models_in(a):
            if m not in out:
                out.append(m)
    return out


def _tag(model: type[BaseModel]) -> str | None:
    for k in _TAG_FIELDS:
        f = model.model_fields.get(k)
        if f is not None and typing.get_origin(f.annotation) is Literal:
            return str(typing.get_args(f.annotation)[0])
    return None


def _type_str(ann) -> str:
    origin, args = typing.get_origin(ann), typing.get_args(ann)
    if origin is Annotated:
        inner, c = _type_str(args[0]), _constraints(args[1:])
        models = _models_in(args[0])
        if len(models) > 1:
            return f"one of {' | '.join(f'[{_tag(m)}]' for m in models)}"
        return f"{inner} ({', '.join(c)})" if c else inner
    if origin is Literal:
        return " | ".join(repr(a) for a in args)
    if origin in (Union, types.UnionType):
        models = _models_in(ann)
        if len(models) > 1:
            s = f"one of {' | '.join(f'[{_tag(m)}]' for m in models)}"
            return s + (" or None" if type(None) in args else "")
        return " or ".join("None" if a is type(None) else _type_str(a) for a in args)
    if origin in (list, tuple):
        return f"{origin.__name__}[{', '.join(_type_str(a) for a in args)}]"
    if isinstance(ann, type):
        return ann.__name__ if not issubclass(ann, BaseModel) else f"section {ann.__name__}"
    return str(ann)


def _default_str(fi: FieldInfo) -> str:
    if fi.is_required():
        return "required"
    d = fi.get_default(call_default_factory=True)
    dump = (lambda x: x.model_dump(mode="json") if isinstance(x, BaseModel) else x)
    d = [dump(x) for x in d] if isinstance(d, list) else (list(d) if isinstance(d, tuple) else dump(d))
    s = json.dumps(d, separators=(", ", ": "))
    return s if len(s) <= 160 else s[:157] + "..."


def _model_doc(model: type[BaseModel]) -> str:
    doc = (model.__doc__ or "").strip()
    return " ".join(doc.split()) if doc and model.__doc__ is not Strict.__doc__ else ""


def _variant_map(fi: FieldInfo) -> dict[str, type[BaseModel]]:
    models = _models_in(fi.annotation)
    return {_tag(m): m for m in models} if len(models) > 1 else {}


def _explain_field(key: str, name: str, fi: FieldInfo, variant: str | None = None) -> str:
    lines = [key + (f"    (variant {variant})" if variant else "")]
    lines.append(f"  type:    {_type_str(fi.annotation)}")
    c = _constraints(fi.metadata)
    if c:
        lines.append(f"  bounds:  {', '.join(c)}")
    lines.append(f"  default: {_default_str(fi)}")
    u = _unit(name)
    if u:
        lines.append(f"  unit:    {u}")
    lines.append(f"  {fi.description or ''}")
    variants = _variant_map(fi)
    if variants:
        lines.append(f"  variants ({key}[TAG].FIELD):")
        lines += [f"    [{t}] {', '.join(m.model_fields)}" for t, m in variants.items()]
    else:
        models = _models_in(fi.annotation)
        if models:
            lines.append(f"  fields: {', '.join(models[0].model_fields)}")
    return "\n".join(lines)


def _explain_model(key: str, model: type[BaseModel], variant: str | None = None) -> str:
    head = key + (f"    (variant {variant})" if variant else "")
    lines = [head]
    doc = _model_doc(model)
    if doc:
        lines.append(f"  {doc}")
    for name, fi in model.model_fields.items():
        u = _unit(name)
        desc = re.split(r"(?<=[a-z0-9)])\.\s+(?=[A-Z])", fi.description or "")[0].rstrip(".")
        c = _constraints(fi.metadata)
        lines.append(f"  {name}: {_type_str(fi.annotation)}" + (f" ({', '.join(c)})" if c else "")
                     + (f" [{u}]" if u else "")
                     + ("" if _models_in(fi.annotation) else f" = {_default_str(fi)}") + f"\n      {desc}")
    return "\n".join(lines)


def _all_keys(model: type[BaseModel] = None, prefix: str = "") -> list[str]:
    model = model or Recipe
    out = []
    for name, fi in model.model_fields.items():
        k = f"{prefix}{name}"
        out.append(k)
        variants = _variant_map(fi)
        if variants:
            for t, m in variants.items():
                out.append(f"{k}[{t}]")
                out += _all_keys(m, f"{k}[{t}].")
        else:
            for m in _models_in(fi.annotation):
                out += _all_keys(m, f"{k}.")
    return out


def _split(key: str) -> list[tuple[str, str | None]]:
    parts = []
    for p in key.strip().split("."):
        name, _, rest = p.partition("[")
        parts.append((name, rest.rstrip("]") if rest else None))
    return parts


def _resolve(model: type[BaseModel], parts, done: str, variant: str | None) -> list[tuple[str, str]]:
    """Texts for the remaining ``parts`` below ``model``: a list of (variant label, text)."""
    (name, tag), rest = parts[0], parts[1:]
    fi = model.model_fields.get(name)
    if fi is None:
        return []
    key = f"{done}{name}"
    variants = _variant_map(fi)
    if variants:
        if tag is not None:
            if tag not in variants:
                return []
            chosen = {tag: variants[tag]}
        elif not rest:
            return [(variant, _explain_field(key, name, fi, variant))]
        else:
            chosen = variants
        out = []
        for t, m in chosen.items():
            label = f"{key}[{t}]"
            if not rest:
                out.append((label, _explain_model(f"{key}[{t}]", m)))
            else:
                out += _resolve(m, rest, f"{key}[{t}].", label)
        return out
    if tag is not None:
        return []
    if not rest:
        return [(variant, _explain_field(key, name, fi, variant))]
    models = _models_in(fi.annotation)
    return _resolve(models[0], rest, f"{key}.", variant) if models else []


def explain(key: str) -> str:
    """What a recipe key means: its type, default, bounds, unit (from the name suffix) and description.

    ``key`` is a dotted path from the top of the recipe, e.g. ``stabilise.sensitivity_gate_db`` or
    ``plant.sensors.noise_std_um``; a section (``detect``, ``detect.gtdf``) lists its fields.
    Lists of sections are entered directly (``verify.scenarios.onset_s``, no index).  A field
    that is a discriminated union (``plant`` by ``source``, ``experiment.controller`` by ``kind``,
    ``verify.scenarios`` by ``kind``, chain filter stages by ``type``) selects its variant with the
    tag in brackets: ``plant[fe].fe.path``, ``verify.scenarios[fault].onset_s``,
    ``experiment.controller[chain].front[notch].f_hz``.  Without the brackets every variant that
    has the key is explained (identical texts merged), so ``plant.sensors.noise_std_um`` covers the
    bench and fe plants.  An unknown key raises :class:`RecipeError` naming the closest valid keys.
    """
    parts = _split(key)
    found = [] if not key.strip() else (
        [(None, _explain_model("recipe (top level)", Recipe))] if key.strip() == "recipe" else
        _resolve(Recipe, parts, "", None))
    if len(parts) == 1 and parts[0][1] is None and found:
        fi = Recipe.model_fields[parts[0][0]]
        models = _models_in(fi.annotation)
        if len(models) == 1:  # a plain section: list its fields
            found = [(None, _explain_model(parts[0][0], models[0]))]
    if not found:
        near = difflib.get_close_matches(key.strip(), _all_keys(), n=5, cutoff=0.5)
        hint = f"; did you mean {', '.join(near)}?" if near else "; top-level keys: " + ", ".join(Recipe.model_fields)
        raise RecipeError(f"unknown recipe key {key!r}{hint}")
    merged: dict[str, list[str]] = {}
    for label, text in found:
        body = text.split("\n", 1)
        merged.setdefault(body[1] if len(body) > 1 else "", []).append(label or "")
    out = []
    for body, labels in merged.items():
        labels = [x for x in labels if x and x not in key]
        head = key.strip() + (f"    (in {'; '.join(labels)})" if labels else "")
        out.append(head + ("\n" + body if body else ""))
    return "\n\n".join(out)
