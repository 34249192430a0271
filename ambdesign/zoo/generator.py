"""A seeded parametric generator of AMB spindles as finite-element rotors.

Each spindle is a five-segment steel shaft (tool stub, front journal, centre, rear journal, rear
stub) with rigid disks (tool holder at the front end, front and rear bearing rotors, a motor
rotor, optionally a thrust collar), written as free-free FE matrices ``M, K, G, z`` (layout
``xy_theta``) with :func:`ambdesign.bench.fe_import.full_matrices`, and a recipe that uses them
through ``plant: {source: fe}`` with the bench's AMB, amplifier, sensor, touchdown and delay
models.  Everything else in the recipe is the default, except the speed-dependent verify
scenarios, which spin to the spindle's own top speed.

Drawing one spindle (``rng = default_rng([seed, index])``, so spindle ``i`` does not depend on
``n``), by these rules; a draw that breaks one is redrawn from the same stream, and the rule is
recorded in the sidecar JSON under ``rejected``:

1. Targets: shaft length L ~ U(0.25, 0.8) m, rotor mass m ~ logU(3, 30) kg, the first
   free-free bending mode f1 at a log-position ~ U(0, 1) within the part of [0.6, 2.5] kHz that
   this L and m can reach (a long light rotor cannot be stiff); shape fractions (segment lengths and diameter ratios,
   disk masses as fractions of m, disk positions) uniform in stated boxes.
2. Shaft diameter and motor mass: for a centre diameter d the motor mass is what is left of m
   after shaft and other disks; d is the root of f1(d) = target (Brent, on the FE).  Rule
   ``geometry``: f1 over d in [0.015, 0.2] m (motor mass at least 5 % of m) does not reach
   [0.6, 2.5] kHz, or the motor mass leaves 5-75 % of m.
3. Bearings at fractions 0.1-0.32 (front) and 0.68-0.9 (rear) of L; sensors at each bearing
   either collocated (same node), outboard (toward the shaft end) or inboard, 0.03-0.12 L away.
4. Capacities follow the static load share (at least 20 % each) times a common scale chosen so
   that the lowest or the highest open-loop unstable pole (drawn which) sits at a target
   ~ logU(30, 220) Hz; air gap ~ U(0.25, 0.8) mm, bias current ~ U(1.5, 4) A.  Rule ``poles``:
   an unstable pole of the linear plant outside [30, 220] Hz, or other than the four rigid-body
   ones (translation and tilt in each plane).  Rule ``capacity``: a bearing with less than three times
   its static load.
5. Plant checks on the linear plant (:func:`ambdesign.bench.spindle.build_spindle` and
   :func:`ambdesign.stages.plant.pole_summary`, as the plant stage computes them): rule
   ``bending``: first lightly damped flexible mode at standstill outside [600, 2500] Hz.
6. Top speed: the first forward whirl (the upper branch of the first bending mode) rises with
   spin; the top speed is where it leaves the band f1(0) (1 +- b), b ~ U(0.05, 0.3) (recorded as
   ``whirl_band_fraction``; the chain reads the drift off the model identified at speed), capped at 60 %
   of the first forward whirl (subcritical) and at 1500 Hz; recipe speeds [0, top/2, top].  Rule
   ``speed``: a top speed below 100 Hz.

Recorded per spindle (``<name>.params.json``): every drawn number, the derived geometry, the
checks (unstable poles, flexible modes at standstill and at top speed, the first mode's
visibility at each bearing |phi(bearing)| / max |phi|, whether a mode node lies between sensor
and bearing) and the rejected draws.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.optimize as so
import yaml

from ..bench.fe_import import full_matrices
from ..bench.rotor import Disk, RotorFE, Segment, assemble, free_modes
from ..errors import DataError

E_STEEL, RHO_STEEL = 210e9, 7850.0
POLE_BAND_HZ = (30.0, 220.0)
BENDING_BAND_HZ = (600.0, 2500.0)
MASS_BAND_KG = (3.0, 30.0)
LENGTH_BAND_M = (0.25, 0.8)
SPEED_CAP_HZ = 1500.0
SUBCRITICAL = 0.6
MAX_TRIES = 60
N_MODES = 16
DT = 1e-4


class Reject(Exception):
    def __init__(self, rule: str, why: str):
        super().__init__(f"{rule}: {why}")
        self.rule, self.why = rule, why


@dataclass
class Generated:
    name: str
    recipe: Path
    params: dict


def _u(rng, lo, hi):
    return float(rng.uniform(lo, hi))


def _logu(rng, lo, hi):
    return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))


def draw(rng) -> dict:
    """The raw drawn numbers of one spindle (rule 1, 3, 4 boxes)."""
    p = dict(
        length_m=_u(rng, *LENGTH_BAND_M),
        mass_target_kg=_logu(rng, *MASS_BAND_KG),
        bending_target_hz=1000.0,  # placeholder, set by solve_geometry from bending_position
        bending_position=_u(rng, 0.0, 1.0),  # log-position of f1 in its feasible part of the band
        seg_fractions=rng.dirichlet([3, 4, 9, 4, 3]).tolist(),  # stub, journal, centre, journal, stub
        journal_ratio=_u(rng, 0.7, 0.95),  # journal / centre diameter
        stub_ratio=_u(rng, 0.45, 0.75),  # stubs / centre diameter
        tool_fraction=_u(rng, 0.03, 0.12),
        bearing_rotor_fraction=_u(rng, 0.03, 0.08),
        thrust_collar=bool(rng.uniform() < 0.6),
        collar_fraction=_u(rng, 0.02, 0.06),
        collar_side=str(rng.choice(["front", "rear"])),
        motor_position=_u(rng, 0.4, 0.6),
        motor_length=_u(rng, 0.15, 0.35),
        disk_radius_ratio=_u(rng, 1.3, 2.2),  # disk outer radius / centre shaft radius
        front_bearing=_u(rng, 0.10, 0.32),
        rear_bearing=_u(rng, 0.68, 0.90),
        sensor_front=str(rng.choice(["collocated", "outboard", "inboard"])),
        sensor_rear=str(rng.choice(["collocated", "outboard", "inboard"])),
        sensor_offset_front=_u(rng, 0.03, 0.12),
        sensor_offset_rear=_u(rng, 0.03, 0.12),
        pole_target_hz=_logu(rng, *POLE_BAND_HZ),
        pole_target_is=str(rng.choice(["lowest", "highest"])),
        air_gap_m=_u(rng, 0.25e-3, 0.8e-3),
        bias_current_a=_u(rng, 1.5, 4.0),
        whirl_band_fraction=_u(rng, 0.05, 0.3),
    )
    return p


def _positions(p: dict, L: float) -> dict:
    fb, rb = p["front_bearing"] * L, p["rear_bearing"] * L

    def sensor(b, style, off, outward):
        if style == "collocated":
            return b
        d = off * L * (outward if style == "outboard" else -outward)
        return float(np.clip(b + d, 0.0, L))

    return dict(front_bearing_m=fb, rear_bearing_m=rb,
                sensor_front_m=sensor(fb, p["sensor_front"], p["sensor_offset_front"], -1.0),
                sensor_rear_m=sensor(rb, p["sensor_rear"], p["sensor_offset_rear"], +1.0),
                motor_m=p["motor_position"] * L,
                collar_m=(0.5 * fb if p["collar_side"] == "front" else 0.5 * (rb + L)))


def rotor(p: dict, d_centre: float, motor_kg: float) -> tuple[RotorFE, list[Disk], list[Segment], dict]:
    """Assemble the rotor of draw ``p`` with centre diameter ``d_centre`` and motor mass."""
    L, m = p["length_m"], p["mass_target_kg"]
    ratios = [p["stub_ratio"], p["journal_ratio"], 1.0, p["journal_ratio"], p["stub_ratio"]]
    segs = [Segment(f * L, r * d_centre) for f, r in zip(p["seg_fractions"], ratios)]
    pos = _positions(p, L)
    R = p["disk_radius_ratio"] * d_centre / 2
    r_in = d_centre / 2

    def disk(name, z, mass, length):
        ip = mass * (R**2 + r_in**2) / 2
        return Disk(name, z, mass, ip, ip / 2 + mass * length**2 / 12)

    disks = [disk("tool_holder", 0.0, p["tool_fraction"] * m, 0.05 * L),
             disk("front_bearing_rotor", pos["front_bearing_m"], p["bearing_rotor_fraction"] * m, 0.05 * L),
             disk("motor_rotor", pos["motor_m"], motor_kg, p["motor_length"] * L),
             disk("rear_bearing_rotor", pos["rear_bearing_m"], p["bearing_rotor_fraction"] * m, 0.05 * L)]
    if p["thrust_collar"]:
        disks.append(Disk("thrust_collar", pos["collar_m"], p["collar_fraction"] * m,
                          p["collar_fraction"] * m * (1.3 * R) ** 2 / 2, p["collar_fraction"] * m * (1.3 * R) ** 2 / 4))
    specials = [pos["front_bearing_m"], pos["rear_bearing_m"], pos["sensor_front_m"], pos["sensor_rear_m"]]
    fe = assemble(segs, disks, specials, E_STEEL, RHO_STEEL, L / 30)
    return fe, disks, segs, pos


def _mass(fe: RotorFE) -> float:
    t = np.zeros(fe.Mp.shape[0])
    t[0::2] = 1.0
    return float(t @ fe.Mp @ t)


def _first_bending_hz(fe: RotorFE) -> float:
    w, _ = free_modes(fe, 3)
    return float(w[2] / (2 * np.pi))


def solve_geometry(p: dict):
    """Rule 2: the centre diameter whose FE first bending mode is the target, the motor carrying
    the rest of the mass."""
    m = p["mass_target_kg"]
    fixed = (p["tool_fraction"] + 2 * p["bearing_rotor_fraction"] + p["collar_fraction"] * p["thrust_collar"]) * m

    def motor_for(d):
        fe, *_ = rotor(p, d, 1e-6)
        return m - (_mass(fe) - 1e-6)

    def f(logd):
        d = np.exp(logd)
        return np.log(_first_bending_hz(rotor(p, d, max(motor_for(d), 1e-3))[0]) / p["bending_target_hz"])

    lo, hi = np.log(0.015), np.log(0.2)
    # the motor mass must stay positive: the largest diameter is where it reaches 5 % of m
    dmax = np.exp(hi)
    if motor_for(dmax) < 0.05 * m:
        dmax = float(np.exp(so.brentq(lambda x: motor_for(np.exp(x)) - 0.05 * m, lo, hi, xtol=1e-4)))
    # f1 spans [f(d_min), f(d_max)]; the target is drawn inside its intersection with the band
    fa = p["bending_target_hz"] * np.exp(f(lo))
    fb = p["bending_target_hz"] * np.exp(f(np.log(dmax)))
    a, b = max(fa, BENDING_BAND_HZ[0]), min(fb, BENDING_BAND_HZ[1])
    if a >= b:
        raise Reject("geometry", f"no centre diameter in [15, {1e3 * dmax:.0f}] mm puts f1 in [600, 2500] Hz "
                     f"with L = {p['length_m']:.3f} m and m = {m:.1f} kg (f1 spans {fa:.0f}-{fb:.0f} Hz)")
    if p.get("bending_fixed_hz"):  # a hand-picked case (tests)
        if not a <= p["bending_fixed_hz"] <= b:
            raise Reject("geometry", f"f1 = {p['bending_fixed_hz']:.0f} Hz is outside the reachable {a:.0f}-{b:.0f} Hz")
        p["bending_position"] = float(np.log(p["bending_fixed_hz"] / a) / np.log(b / a))
    p["bending_target_hz"] = float(np.exp(np.log(a) + p["bending_position"] * (np.log(b) - np.log(a))))
    d = float(np.exp(so.brentq(f, lo, np.log(dmax), xtol=1e-4)))
    motor = motor_for(d)
    if not (0.05 * m <= motor <= 0.75 * m):
        raise Reject("geometry", f"motor mass {motor:.2f} kg is outside 5-75 % of the rotor mass {m:.1f} kg")
    return d, motor, fixed


#: the touchdown clearance as a share of the magnetic air gap at most: the rotor must meet its touchdown bearings
#: well before its pole faces, since the magnets' pull grows as 1 / gap^2 and no contact stiffness holds a rotor
#: pulled onto them (the common design rule: the clearance about half the air gap).  With the recipe default's
#: 200 um on drawn gaps of 0.25-0.8 mm the clearance reached 0.8 of the gap, and zoo-s1-019's lift (gap 0.281 mm)
#: was pulled onto the front poles (the contact 67 um deep, the simulated position 1e12 um a millisecond later)
CLEARANCE_GAP_FRACTION = 0.5


def touchdown_clearance_um(air_gap_m: float) -> float:
    """The zoo spindle's touchdown clearance (um): the recipe default (200 um, the bench's, 0.4 of its 0.5 mm gap)
    or :data:`CLEARANCE_GAP_FRACTION` of the drawn air gap where that is smaller."""
    from ..recipe import TouchdownSpec

    return round(min(TouchdownSpec().clearance_um, CLEARANCE_GAP_FRACTION * air_gap_m * 1e6), 3)


def _recipe_dict(name: str, npz_name: str, p: dict, pos: dict, caps: tuple[float, float], speeds: list[float],
                 unb: tuple[float, float]) -> dict:
    top = speeds[-1]
    half = speeds[len(speeds) // 2]
    b = dict(air_gap_m=float(p["air_gap_m"]), bias_current_a=float(p["bias_current_a"]))
    return {
        "name": name,
        "dt_s": DT,
        "plant": {
            "source": "fe",
            "fe": {"path": npz_name, "dof_layout": "xy_theta", "n_modes_per_plane": N_MODES, "modal_damping": 0.005,
                   "unbalance_position_m": round(unb[0], 9), "unbalance_mass_kg": round(unb[1], 6)},
            "front_bearing": {"position_m": round(pos["front_bearing_m"], 9), "capacity_n": round(caps[0], 3), **b},
            "rear_bearing": {"position_m": round(pos["rear_bearing_m"], 9), "capacity_n": round(caps[1], 3), **b},
            "sensors": {"positions_m": [round(pos["sensor_front_m"], 9), round(pos["sensor_rear_m"], 9)]},
            "touchdown": {"positions_m": [round(pos["front_bearing_m"], 9), round(pos["rear_bearing_m"], 9)],
                          "clearance_um": touchdown_clearance_um(p["air_gap_m"])},
            "speeds_hz": speeds,
        },
        # the DOBC's weights by the rule on rig-visible data, as recipes/ambs.yaml sets them: the recipe default
        # 'fixed' is the bench's hand-set peak 40 / second-order W_u at 150 Hz, which the zoo ran until now
        # (DOBC refused on zoo-s0-001 and -005, where the rule finds a design; issue 14)
        "invert": {"dobc": {"weights": "auto"}},
        "verify": {"scenarios": default_scenarios(top, half)},
    }


def default_scenarios(top_hz: float, half_hz: float) -> list[dict]:
    """The bench recipe's full scenario list (recipes/ambs.yaml) with the spin scenarios at the
    spindle's own top speed and half of it (the bench spins to 500 and 250 Hz)."""
    return [
        {"kind": "levitate", "name": "levitate", "lift_s": 0.3, "hold_s": 2.0, "centre_tolerance_um": 5.0},
        {"kind": "liftoff_lqgi", "name": "liftoff_lqgi", "lift_s": 0.3, "settle_s": 0.3, "hold_s": 1.5,
         "steady_error_um": 1.0},
        {"kind": "step_force", "name": "step_force", "axis": 1, "force_n": 50.0, "step_at_s": 0.2, "duration_s": 1.5,
         "settle_band_um": 1.0, "steady_error_um": 0.5, "settling_time_max_s": 0.5},
        {"kind": "fault", "name": "fault_case1_ideal", "plant": "model", "onset_s": 0.5, "duration_s": 2.0,
         "direct_uio_nrmse_max": 0.01, "direct_uio_expected": "exists"},
        {"kind": "fault", "name": "fault_case1_robust", "plant": "truth", "onset_s": 0.5, "duration_s": 2.0,
         "gtdf_nrmse_max": 0.2, "gtdf_better_than_direct": True},
        {"kind": "fault", "name": "fault_case2", "plant": "truth", "onset_s": 0.5, "duration_s": 2.0,
         "gtdf_nrmse_max": 0.3, "direct_uio_expected": "absent",
         "faults": [{"channel": 1, "tones_hz": [4.0, 13.0], "amplitude_v": [0.2, 0.1]},
                    {"channel": 2, "tones_hz": [7.0, 23.0], "amplitude_v": [0.15, 0.1]},
                    {"channel": 3, "tones_hz": [5.0, 17.0], "amplitude_v": [0.1, 0.05]},
                    {"channel": 4, "tones_hz": [9.0, 29.0], "amplitude_v": [0.1, 0.05]}]},
        {"kind": "healthy", "name": "healthy", "duration_s": 10.0},
        {"kind": "spin", "name": "spin_top", "profile": "ramp", "speed_hz": top_hz, "ramp_s": 5.0, "hold_s": 6.0,
         "runs": ["gafc_mm", "gafc_fx", "iafc"], "hold_reduction_min_db": 40.0, "ramp_reduction_min_db": 10.0},
        {"kind": "spin", "name": "spin_half_tones", "profile": "ramp", "speed_hz": half_hz, "ramp_s": 2.5,
         "hold_s": 3.0, "runs": ["iafc", "iafc_double"], "hold_reduction_min_db": None,
         "ramp_reduction_min_db": None, "harmonic2_reduction_min_db": 20.0, "decay_check": False},
        {"kind": "spin", "name": "gafc_realisations", "profile": "constant", "speed_hz": top_hz, "hold_s": 2.0,
         "afc_on_s": 0.1, "runs": ["gafc_mm_normalised", "gafc_fx_normalised"], "hold_reduction_min_db": None,
         "ramp_reduction_min_db": None, "all_runs_reduction_min_db": 20.0, "decay_check": False},
        {"kind": "dobc", "name": "dobc_20hz",
         "disturbances": [{"channel": 1, "freq_hz": 20.0, "amplitude_v": 0.2},
                          {"channel": 2, "freq_hz": 20.0, "amplitude_v": 0.2}]},
        {"kind": "dobc", "name": "dobc_80_40hz",
         "disturbances": [{"channel": 1, "freq_hz": 80.0, "amplitude_v": 0.2},
                          {"channel": 2, "freq_hz": 80.0, "amplitude_v": 0.2},
                          {"channel": 3, "freq_hz": 40.0, "amplitude_v": 0.1},
                          {"channel": 4, "freq_hz": 40.0, "amplitude_v": 0.1}]},
    ]


def _spindle(recipe_dict: dict, folder: Path):
    """The spindle exactly as the plant stage builds it (recipe validation + FE import)."""
    from ..bench.spindle import build_spindle
    from ..recipe import Recipe

    d = json.loads(json.dumps(recipe_dict))
    d["plant"]["fe"]["path"] = str(folder / d["plant"]["fe"]["path"])
    d["verify"] = {"scenarios": []}
    r = Recipe.model_validate(d)
    return build_spindle(r.plant)


def plant_checks(sp, speed_hz: float = 0.0) -> dict:
    from ..bench.summary import pole_summary

    s = pole_summary(sp.continuous(speed_hz)[0], DT, continuous=True)
    return s


def first_whirls_hz(sp, speed_hz: float, f1_hz: float) -> tuple[float, float]:
    """(backward, forward) whirl of the first bending mode at ``speed_hz``: the two lightly
    damped modes of the rotor on its bearings nearest f1 (from the plant's continuous A)."""
    from ..bench.summary import pole_summary

    modes = np.asarray(pole_summary(sp.continuous(speed_hz)[0], DT, continuous=True)["flexible_modes_hz"])
    near = modes[np.argsort(np.abs(modes - f1_hz))[:2]]
    return float(near.min()), float(near.max())


def _scale_poles(recipe: dict, folder: Path, p: dict) -> tuple[object, dict]:
    """Rule 4: capacities scaled so the lowest/highest unstable pole is at the target."""
    for _ in range(4):
        sp = _spindle(recipe, folder)
        uns = plant_checks(sp)["unstable_poles_hz"]
        if not uns:
            raise Reject("poles", "the plant has no unstable pole")
        ref = min(uns) if p["pole_target_is"] == "lowest" else max(uns)
        s = (p["pole_target_hz"] / ref) ** 2
        if abs(s - 1) < 2e-3:
            break
        for b in ("front_bearing", "rear_bearing"):
            recipe["plant"][b]["capacity_n"] = round(recipe["plant"][b]["capacity_n"] * s, 3)
    sp = _spindle(recipe, folder)
    return sp, plant_checks(sp)


def build(p: dict, name: str, out: Path) -> tuple:
    """One drawn parameter set -> (fe, disks, segs, pos, mass, motor, d, f1_free, share_f, caps, chk, sp,
    f1, speeds, recipe); raises :class:`Reject` (with the rule) when the draw breaks a rule."""
    npz = out / f"{name}.npz"
    d, motor, _ = solve_geometry(p)
    fe, disks, segs, pos = rotor(p, d, motor)
    mass = _mass(fe)
    f1_free = _first_bending_hz(fe)
    np.savez_compressed(npz, **full_matrices(fe))
    # static load share of each bearing (centre of mass between them), at least 20 %
    t = np.zeros(fe.Mp.shape[0])
    t[0::2] = 1.0
    zcg = float((fe.Mp @ t)[0::2] @ fe.z / mass)
    share_f = float(np.clip((pos["rear_bearing_m"] - zcg) / (pos["rear_bearing_m"] - pos["front_bearing_m"]), 0.2, 0.8))
    weight = mass * 9.81
    caps = (20 * share_f * weight, 20 * (1 - share_f) * weight)
    recipe = _recipe_dict(name, npz.name, p, pos, caps, [0.0], (pos["motor_m"], motor))
    sp, chk = _scale_poles(recipe, out, p)
    uns = chk["unstable_poles_hz"]
    if chk["unstable_pole_count"] != 4:  # translation and tilt, per plane
        raise Reject("poles", f"{chk['unstable_pole_count']} unstable poles (expected the 4 rigid-body ones)")
    if min(uns) < POLE_BAND_HZ[0] or max(uns) > POLE_BAND_HZ[1]:
        raise Reject("poles", f"unstable poles {min(uns):.1f}-{max(uns):.1f} Hz leave [30, 220] Hz")
    caps = (recipe["plant"]["front_bearing"]["capacity_n"], recipe["plant"]["rear_bearing"]["capacity_n"])
    loads = (share_f * weight, (1 - share_f) * weight)
    if min(c / ld for c, ld in zip(caps, loads)) < 3.0:
        raise Reject("capacity", f"capacities {caps[0]:.0f}/{caps[1]:.0f} N against static loads "
                     f"{loads[0]:.0f}/{loads[1]:.0f} N: below three times the load")
    modes = chk["flexible_modes_hz"]
    if not modes or not (BENDING_BAND_HZ[0] <= modes[0] <= BENDING_BAND_HZ[1]):
        raise Reject("bending", f"first flexible mode {modes[0] if modes else float('nan'):.0f} Hz outside [600, 2500] Hz")
    f1 = modes[0]
    # rule 6: the top speed
    band = p["whirl_band_fraction"]

    def leaves(v):
        bw, fw = first_whirls_hz(sp, v, f1)
        return max(fw - f1 * (1 + band), f1 * (1 - band) - bw, v - SUBCRITICAL * fw)

    cap = SPEED_CAP_HZ
    if leaves(cap) < 0:
        top = cap
    else:
        top = so.brentq(leaves, 1.0, cap, xtol=1.0)
    top = float(np.floor(top / 5.0) * 5.0)
    if top < 100.0:
        raise Reject("speed", f"the first whirl leaves the +-{100 * band:.0f} % band at {top:.0f} Hz (< 100 Hz)")
    speeds = [0.0, float(np.floor(top / 10.0) * 5.0), top]
    recipe["plant"]["speeds_hz"] = speeds
    recipe["verify"] = {"scenarios": default_scenarios(top, speeds[1])}
    return fe, disks, segs, pos, mass, motor, d, f1_free, share_f, caps, chk, sp, f1, speeds, recipe


def generate_one(seed: int, index: int, out: Path, overrides: dict | None = None) -> Generated:
    """One spindle: draw, build, check, redraw on a broken rule; write .npz, .yaml, .params.json.
    ``overrides`` fixes drawn parameters (tests: a hand-picked hard case)."""
    rng = np.random.default_rng([seed, index])
    name = f"zoo-s{seed}-{index:03d}"
    out.mkdir(parents=True, exist_ok=True)
    rejected = []
    for attempt in range(MAX_TRIES):
        p = draw(rng)
        p.update(overrides or {})
        try:
            fe, disks, segs, pos, mass, motor, d, f1_free, share_f, caps, chk, sp, f1, speeds, recipe = build(p, name, out)
            break
        except Reject as exc:
            rejected.append({"attempt": attempt, "rule": exc.rule, "why": exc.why})
    else:
        raise DataError(f"{name}: no spindle met the zoo's rules in {MAX_TRIES} draws (last: {rejected[-1]['why']})")

    # ---- derived physics, recorded -----------------------------------------------------------
    _, phi = free_modes(fe, 3)
    shape = phi[0::2, 2]
    amp = np.abs(shape).max()
    bn = [fe.node(pos["front_bearing_m"]), fe.node(pos["rear_bearing_m"])]
    sn = [fe.node(pos["sensor_front_m"]), fe.node(pos["sensor_rear_m"])]
    vis = [float(abs(shape[i]) / amp) for i in bn]
    node_between = [bool(shape[s] * shape[b] < 0) for s, b in zip(sn, bn)]
    top_chk = plant_checks(sp, speeds[-1])
    bw, fw = first_whirls_hz(sp, speeds[-1], f1)
    params = {
        "name": name, "seed": seed, "index": index, "drawn": p,
        "derived": {
            "shaft_centre_diameter_m": d, "motor_mass_kg": motor, "rotor_mass_kg": mass,
            "segments": [{"length_m": s.length_m, "diameter_m": s.diameter_m} for s in segs],
            "disks": [{"name": k.name, "position_m": k.position_m, "mass_kg": k.mass_kg, "ip_kgm2": k.ip_kgm2,
                       "id_kgm2": k.id_kgm2} for k in disks],
            "positions_m": pos, "capacity_n": list(caps), "static_load_share_front": share_f,
            "first_bending_free_free_hz": f1_free,
        },
        "checks": {
            "unstable_poles_hz": chk["unstable_poles_hz"], "flexible_modes_hz": chk["flexible_modes_hz"],
            "first_bending_hz": f1, "flexible_modes_hz_top_speed": top_chk["flexible_modes_hz"],
            "first_whirls_hz_top_speed": [bw, fw], "top_speed_hz": speeds[-1],
            "first_mode_visibility_at_bearings": vis,
            "sensor_style": [p["sensor_front"], p["sensor_rear"]],
            "mode_node_between_sensor_and_bearing": node_between,
            "negative_stiffness_n_per_um": (sp.ks[::2] * 1e-6).tolist(),
        },
        "rejected": rejected,
    }
    head = (f"# {name}: generated by ambdesign.zoo.generator (seed {seed}, index {index}); every drawn parameter and\n"
            f"# the plant checks are in {name}.params.json.  {mass:.1f} kg, L = {p['length_m']:.3f} m, unstable poles "
            f"{min(chk['unstable_poles_hz']):.0f}-{max(chk['unstable_poles_hz']):.0f} Hz,\n"
            f"# first bending {f1:.0f} Hz, sensors {p['sensor_front']}/{p['sensor_rear']}, top speed {speeds[-1]:g} Hz.\n")
    path = out / f"{name}.yaml"
    path.write_text(head + yaml.safe_dump(recipe, sort_keys=False, default_flow_style=None, width=110))
    (out / f"{name}.params.json").write_text(json.dumps(params, indent=1, default=float))
    return Generated(name, path, params)


def generate(n: int, seed: int, out: Path) -> list[Path]:
    """N spindles into ``out``; returns the recipe paths."""
    if n < 1:
        from ..errors import RecipeError

        raise RecipeError(f"amb zoo: --n must be at least 1 (got {n})")
    return [generate_one(seed, i, Path(out)).recipe for i in range(n)]
