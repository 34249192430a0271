"""The plant stage's core figures (ambdesign.bench.summary) against closed forms, and the
plant stage's record gates (touchdown, amplifier saturation): refused, nothing written."""

from types import SimpleNamespace

import control as ct
import numpy as np
import pytest

from ambdesign import pipeline
from ambdesign.bench import summary
from ambdesign.errors import GateError
from ambdesign.recipe import load_recipe
from ambdesign.stages import plant as plant_stage
from conftest import SMALL, write_recipe

DT = 1e-4


def _modal_A(poles_s):
    """Real block-diagonal discrete A with poles exp(s dt) (complex s given once, conjugate added)."""
    blocks = []
    for s in poles_s:
        z = np.exp(s * DT)
        blocks.append(np.array([[z.real, z.imag], [-z.imag, z.real]]) if abs(s.imag) > 0 else np.array([[z.real]]))
    n = sum(b.shape[0] for b in blocks)
    A, k = np.zeros((n, n)), 0
    for b in blocks:
        A[k:k + b.shape[0], k:k + b.shape[0]] = b
        k += b.shape[0]
    return A


def test_pole_summary_reads_unstable_poles_and_modes_from_z():
    w1, w2, zeta = 2 * np.pi * 800.0, 2 * np.pi * 801.5, 0.01
    s_mode = lambda w: -zeta * w + 1j * w * np.sqrt(1 - zeta ** 2)  # noqa: E731
    A = _modal_A([2 * np.pi * 50.0 + 0j, -2 * np.pi * 30.0 + 0j, s_mode(w1), s_mode(w2), -0.5 * 2 * np.pi * 900 + 1j * 2 * np.pi * 900])
    s = summary.pole_summary(A, DT)
    assert s["unstable_pole_count"] == 1 and s["unstable_poles_hz"] == [50.0]
    assert s["flexible_modes_hz"] == [800.0, 801.5]  # the zeta = 0.5 pole is no flexible mode
    assert s["flexible_damping"] == [0.01, 0.01]
    assert summary.dedupe(s["flexible_modes_hz"]) == [800.0, 801.5]
    assert summary.dedupe([800.0, 800.6, 1500.0]) == [800.0, 1500.0]


def test_initial_loop_radius_is_the_closed_form_pole():
    # four decoupled channels y = b / (z - a) u with u = k (r - y): closed-loop pole a - b k
    a, b, k = np.array([0.9, 0.95, 1.02, 0.99]), 0.1, 1.5
    P = (np.diag(a), b * np.eye(4), np.eye(4), np.zeros((4, 4)))
    K = ct.ss(np.zeros((0, 0)), np.zeros((0, 4)), np.zeros((4, 0)), k * np.eye(4), DT)
    v, rho = summary.initial_loop_radius({0.0: P, 250.0: (np.diag(a[::-1] - 0.5), *P[1:])}, K, DT)
    assert v == 0.0 and rho == pytest.approx(np.max(np.abs(a - b * k)), rel=1e-12)


def test_sweep_truth_error_is_zero_on_the_truth_and_6db_on_twice_it():
    a = np.array([0.9, 0.8, 0.7, 0.6])
    Bm = 1.0 + np.arange(16.0).reshape(4, 4)  # every entry coupled
    P = (np.diag(a), Bm, np.eye(4), np.zeros((4, 4)))
    f = np.geomspace(10, 2000, 30)
    H = summary.truth_frd(P, f, DT)
    np.testing.assert_allclose(H[:, 2, 1], Bm[2, 1] / (np.exp(2j * np.pi * f * DT) - a[2]), rtol=1e-10)
    assert summary.sweep_truth_error_db(f, H, P, DT) == pytest.approx((0.0, 0.0), abs=1e-9)
    med, mx = summary.sweep_truth_error_db(f, 2 * H, P, DT)
    assert med == pytest.approx(20 * np.log10(2)) and mx == pytest.approx(20 * np.log10(2))


def test_truth_models_are_named_and_keyed_by_speed(tmp_path):
    """A truth model stored at 12.5 Hz is called truth_12p5hz in the file (no dots in HDF5 and
    MATLAB names) and comes back keyed by the float speed, apart from the force inputs' model."""
    import h5py

    from ambdesign.artefact import System
    from ambdesign.artefacts import PlantArtefact, truth_label

    S = System.from_matrices([[0.5]], [[1.0]], [[1.0]], [[0.0]], DT, ["u1"], ["y1"])
    rec = {"u": np.zeros((3, 4)), "y": np.zeros((3, 4)), "excitation": np.zeros((3, 4))}
    art = PlantArtefact(initial=S, dt_s=np.array(DT), prbs=rec, validation=rec,
                        sweep={"freq_hz": np.ones(2), "P_re": np.zeros((2, 4, 4)), "P_im": np.zeros((2, 4, 4))},
                        truth={0.0: S, 12.5: S}, truth_force={12.5: S})
    p = art.write(tmp_path, recipe_sha256="x")
    with h5py.File(p) as f:
        assert sorted(f["systems"]) == ["initial", "truth_0hz", "truth_12p5hz", "truth_force_12p5hz"]
    back = PlantArtefact.read(p)
    assert sorted(back.truth) == [0.0, 12.5] and sorted(back.truth_force) == [12.5]
    assert truth_label(12.5) == "truth_12p5hz" and set(back.truth_models()) == {"truth_0hz", "truth_12p5hz"}


def _tiny(**plant):
    """A plant stage that runs in seconds: standstill only, short records, three sweep lines."""
    return dict(SMALL, plant=dict({"speeds_hz": [0.0]}, **plant), experiment={
        "prbs": {"duration_s": 0.2, "validation_duration_s": 0.1, "settle_s": 0.05},
        "sweep": {"n_freq": 3, "f_min_hz": 50.0, "f_max_hz": 500.0, "settle_s": 0.01, "measure_s": 0.01}})


def test_touchdown_gate_refuses_and_writes_nothing(tmp_path):
    rp = write_recipe(tmp_path / "r.yaml", _tiny(touchdown={"clearance_um": 0.05}))
    out = tmp_path / "o"
    out.mkdir()
    with pytest.raises(GateError, match="the prbs experiment touched down"):
        pipeline.run_stage(pipeline.BY_NAME["plant"], load_recipe(rp), rp, out, quiet=True)
    assert not (out / "plant.h5").exists()


def test_saturation_gate_names_the_record():
    # the physics clips the command at the limit, so a recipe that saturates first touches down;
    # the saturation gate is reached with records whose gap is clear and whose command is not
    rec = lambda u_peak: SimpleNamespace(gap=np.full((5, 2), 10.0), u=np.r_[0.1, -u_peak, 0.2][:, None] * np.ones(4))  # noqa: E731
    pl = plant_stage._Plant(None, {}, 1, 0.0, clearance_um=200.0, u_lim_v=10.0)
    plant_stage._gate_records({"prbs": rec(9.99), "validation": rec(10.0)}, pl)  # at the limit: accepted
    with pytest.raises(GateError, match=r"the validation experiment saturates .*\|u\| = 10.50 V > 10 V"):
        plant_stage._gate_records({"prbs": rec(9.99), "validation": rec(10.5)}, pl)
    with pytest.raises(GateError, match="the prbs experiment touched down"):
        plant_stage._gate_records({"prbs": SimpleNamespace(gap=np.full((5, 2), 200.0), u=np.zeros((5, 4)))}, pl)
