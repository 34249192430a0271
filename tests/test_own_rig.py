"""Bring your own rig: a finite-element rotor in the two common DOF layouts, an initial
controller as a filter chain or a file, and the hard non-collocated case where only a filtered
controller levitates."""

import numpy as np
import pytest
from typer.testing import CliRunner

from ambdesign import pipeline
from ambdesign.artefact import read_artefact
from ambdesign.bench.fe_import import full_matrices
from ambdesign.bench.initial import chain_controller, initial_controller
from ambdesign.bench.rotor import Disk, Segment, assemble
from ambdesign.bench.spindle import build_spindle
from ambdesign.cli import app
from ambdesign.errors import DataError, GateError
from ambdesign.recipe import BenchPlant, ChainController, ExperimentSpec, FileController, load_recipe
from conftest import SMALL, write_recipe

DT = 1e-4
runner = CliRunner()


def _fe_recipe(path, **plant):
    bench = BenchPlant()
    base = dict(source="fe", fe=dict(path=str(path), n_modes_per_plane=22, modal_damping=0.005,
                                     unbalance_position_m=0.233, unbalance_mass_kg=2.38))
    base.update(plant)
    return base, bench


def test_fe_import_reproduces_the_bench(tmp_path, spindle):
    """The bench's own beam matrices handed over as a user's FE file (x, y, theta_x, theta_y per
    node) give the same high-order plant."""
    np.savez(tmp_path / "fe.npz", **full_matrices(spindle.fe))
    rec, _ = _fe_recipe(tmp_path / "fe.npz")
    rp = write_recipe(tmp_path / "r.yaml", {"plant": rec})
    sp = build_spindle(load_recipe(rp).plant)
    A0, A1 = spindle.discrete(500.0, DT)[0], sp.discrete(500.0, DT)[0]
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(A1)), np.sort_complex(np.linalg.eigvals(A0)),
                               rtol=1e-7, atol=1e-9)


def test_ross_six_dof_layout(tmp_path, spindle):
    f4 = full_matrices(spindle.fe)
    n = spindle.fe.n_nodes
    idx = np.ravel(np.column_stack([6 * np.arange(n) + k for k in (0, 1, 3, 4)]))
    out = {}
    for k in ("M", "K", "G"):
        X = np.zeros((6 * n, 6 * n))
        X[np.ix_(idx, idx)] = f4[k]
        if k in ("M", "K"):  # axial and torsional DOFs, decoupled
            for j in (2, 5):
                X[6 * np.arange(n) + j, 6 * np.arange(n) + j] = 1.0
        out[k] = X
    out["z"] = f4["z"]
    np.savez(tmp_path / "ross.npz", **out)
    rec, _ = _fe_recipe(tmp_path / "ross.npz", fe=dict(path=str(tmp_path / "ross.npz"), dof_layout="ross6",
                                                        unbalance_position_m=0.233))
    sp = build_spindle(load_recipe(write_recipe(tmp_path / "r.yaml", {"plant": rec})).plant)
    np.testing.assert_allclose(sp.w[:6], spindle.w[:6], rtol=1e-8, atol=1e-6)


@pytest.mark.parametrize("mutate, msg", [
    (lambda d: {**d, "M": d["M"][:-1, :-1], "K": d["K"][:-1, :-1], "G": d["G"][:-1, :-1]}, "not a multiple of 4"),
    (lambda d: {**d, "K": d["K"] * np.where(np.arange(len(d["K"])) % 4 == 0, 1.01, 1.0)[:, None]},
     "differs between the x and y"),
    (lambda d: {k: v for k, v in d.items() if k != "z"}, "lacks \\['z'\\]"),
    (lambda d: {**d, "K": d["K"] + 1e5 * np.eye(len(d["K"]))}, "no rigid-body modes"),
])
def test_fe_layout_errors(tmp_path, spindle, mutate, msg):
    np.savez(tmp_path / "bad.npz", **mutate(full_matrices(spindle.fe)))
    rec, _ = _fe_recipe(tmp_path / "bad.npz")
    with pytest.raises(DataError, match=msg):
        build_spindle(load_recipe(write_recipe(tmp_path / "r.yaml", {"plant": rec})).plant)


def test_file_controller_conventions(tmp_path):
    st = [dict(type="pid", kp_v_per_um=0.015, ki_v_per_um_s=0.3, kd_v_s_per_um=2e-5, derivative_lowpass_hz=800.0),
          dict(type="notch", f_hz=850.0, zeta_zero=0.02, zeta_pole=0.3)]
    Ke = chain_controller(ChainController(kind="chain", front=st, rear=st), DT)
    # a vendor file in the measurement convention u = K y
    np.savez(tmp_path / "k.npz", A=Ke.A, B=-Ke.B, C=Ke.C, D=-Ke.D, dt=DT)
    K = initial_controller(ExperimentSpec(controller=FileController(kind="file", path=str(tmp_path / "k.npz"),
                                                                     input="measurement")), DT)
    f = np.array([5.0, 100.0, 850.0])
    z = np.exp(2j * np.pi * f * DT)
    np.testing.assert_allclose(K(z), Ke(z), rtol=1e-12)
    with pytest.raises(DataError, match="sign convention is not stated"):
        initial_controller(ExperimentSpec(controller=FileController(kind="file", path=str(tmp_path / "k.npz"))), DT)
    # the notch sits where it was asked for despite Tustin (pre-warped)
    notch = chain_controller(ChainController(kind="chain", front=[st[1]], rear=[st[1]]), DT)
    fg = np.linspace(800, 900, 2001)
    mag = np.abs(notch(np.exp(2j * np.pi * fg * DT))[0, 0] / np.cos(np.pi / 4))
    assert abs(fg[np.argmin(mag)] - 850.0) < 0.2


HARD_SEGS = [Segment(0.07, 0.035), Segment(0.10, 0.055), Segment(0.26, 0.07), Segment(0.10, 0.055), Segment(0.07, 0.035)]
HARD_DISKS = [Disk("tool", 0.0, 0.5, 1e-3, 8e-4), Disk("fb", 0.12, 0.7, 7e-4, 5e-4), Disk("motor", 0.30, 3.5, 4e-3, 5e-3),
              Disk("rb", 0.48, 0.7, 7e-4, 5e-4)]
PID = dict(kp_v_per_um=0.015, ki_v_per_um_s=0.3, kd_v_s_per_um=2e-5, derivative_lowpass_hz=800.0)


def _hard_recipe(tmp_path, controller):
    fe = assemble(HARD_SEGS, HARD_DISKS, [0.0, 0.6, 0.12, 0.48], 210e9, 7850.0, 0.02)
    np.savez(tmp_path / "hard.npz", **full_matrices(fe))
    plant = dict(source="fe", fe=dict(path=str(tmp_path / "hard.npz"), n_modes_per_plane=16, unbalance_position_m=0.30,
                                      unbalance_mass_kg=3.5),
                 front_bearing=dict(position_m=0.12, capacity_n=1600.0), rear_bearing=dict(position_m=0.48, capacity_n=1200.0),
                 sensors=dict(positions_m=[0.0, 0.6]), touchdown=dict(positions_m=[0.12, 0.48]), speeds_hz=[0.0, 500.0])
    exp = dict(SMALL["experiment"], **controller)
    # the default (full) weight search: the fast one of the other tests stops this plant at the
    # 9.5 dB gate (10.6 dB at 159 Hz), the full one passes it
    rec = {k: v for k, v in SMALL.items() if k != "stabilise"}
    return write_recipe(tmp_path / "hard.yaml", dict(rec, plant=plant, experiment=exp, verify={"scenarios": []}))


@pytest.mark.slow  # a whole chain (40-65 s): `make test-slow` and CI
def test_hard_noncollocated_fe_rotor(tmp_path):
    """First bending mode (887 Hz) with its node almost on the bearings, sensors at the ends:
    the plain PID destabilises it (refused before any experiment); PID + notch levitates, and
    identify -> stabilise pass their gates."""
    rp = _hard_recipe(tmp_path, {"pid": {"front": PID, "rear": PID}})
    with pytest.raises(GateError, match=r"initial controller \(experiment.pid\) does not stabilise"):
        pipeline.run_stage(pipeline.BY_NAME["plant"], load_recipe(rp), rp, tmp_path / "a", quiet=True)
    st = [dict(type="pid", **PID), dict(type="notch", f_hz=850.0, zeta_zero=0.02, zeta_pole=0.3)]
    rp = _hard_recipe(tmp_path, {"controller": {"kind": "chain", "front": st, "rear": st}})
    res = runner.invoke(app, ["run", str(rp), "--out", str(tmp_path / "b"), "--figures", "off"])
    assert res.exit_code == 0, res.output
    m = read_artefact(tmp_path / "b" / "stabilise.h5").metrics
    assert m["spectral_radius_truth"] < 1 and m["sensitivity_peak_db"] <= 9.5
    p = read_artefact(tmp_path / "b" / "plant.h5").metrics
    assert p["initial_controller_states"] == 4 * 4  # PID (2) + notch (2) per axis


def test_fe_node_indices_and_reduction_error(tmp_path, spindle):
    """Bearings and sensors given as FE node indices land where the positions put them; the
    modal-reduction error is reported and shrinks with more modes."""
    np.savez(tmp_path / "fe.npz", **full_matrices(spindle.fe))
    fe = dict(path=str(tmp_path / "fe.npz"), n_modes_per_plane=22, bearing_nodes=list(spindle.bearing_nodes),
              sensor_nodes=list(spindle.sensor_nodes), touchdown_nodes=list(spindle.td_nodes), unbalance_node=spindle.unb_node,
              unbalance_mass_kg=2.38)
    sp = build_spindle(load_recipe(write_recipe(tmp_path / "r.yaml", {"plant": {"source": "fe", "fe": fe}})).plant)
    assert (sp.bearing_nodes, sp.sensor_nodes, sp.td_nodes, sp.unb_node) == (
        spindle.bearing_nodes, spindle.sensor_nodes, spindle.td_nodes, spindle.unb_node)
    from ambdesign.bench.fe_import import reduction_error_percent

    f = np.geomspace(10, 5000, 200)
    e6 = reduction_error_percent(sp.fe, 6, sp.sensor_nodes, sp.bearing_nodes, f)
    e22 = reduction_error_percent(sp.fe, 22, sp.sensor_nodes, sp.bearing_nodes, f)
    assert 0 < e22 < e6
    fe["bearing_nodes"] = [1, 999]
    with pytest.raises(DataError, match="bearing_nodes \\[999\\] out of range"):
        build_spindle(load_recipe(write_recipe(tmp_path / "r2.yaml", {"plant": {"source": "fe", "fe": fe}})).plant)
