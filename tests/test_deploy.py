"""amb deploy (issue 17): the generated C compiles strictly, and the compiled controller in closed
loop with the truth plant reproduces verify's Python controller to 1e-12 (LQGi, lift-off and
hand-over, bank + decision, DOBC, IAFC); single precision; bad artefacts."""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

from ambdesign.deploy import compare as cmp
from ambdesign.deploy.binding import Controller, compile_library, mode
from ambdesign.deploy.cli import deploy_command
from ambdesign.deploy.codegen import generate
from ambdesign.deploy.spec import build_spec
from ambdesign.errors import ArtefactError, GateError
from ambdesign.recipe import (DOBCScenario, FaultScenario, LiftoffLQGiScenario, SpinScenario, StepForceScenario,
                              load_recipe)

TOL = 1e-12


@pytest.fixture(scope="module")
def chain(stage_chain):
    rp, d = stage_chain("afc")
    return rp, d


@pytest.fixture(scope="module")
def built(chain, tmp_path_factory):
    rp, d = chain
    spec = build_spec(d)
    root = tmp_path_factory.mktemp("deploy")
    out = {}
    for prec in ("double", "single"):
        src = deploy_command(d, root / prec, prec)
        out[prec] = compile_library(src, root / f"build_{prec}")
    env = cmp.Env(load_recipe(rp))
    return spec, out, env, cmp.designs(d, env.recipe), root


def test_output_compiles_with_strict_flags_and_runs(built):
    root = built[4]
    for prec in ("double", "single"):
        src = root / prec
        for f in ("amb_controller.h", "amb_controller.c", "README.md", "Makefile"):
            assert (src / f).exists()
        text = (src / "amb_controller.c").read_text()
        includes = {ln.split()[1] for ln in text.splitlines() if ln.startswith("#include")}
        assert includes == {"<math.h>", "<stdint.h>", "<string.h>", '"amb_controller.h"'}
        assert "malloc" not in text
        p = subprocess.run(["cc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-c", "amb_controller.c",
                            "-o", "/dev/null"], cwd=src, capture_output=True, text=True)
        assert p.returncode == 0, p.stderr
        p = subprocess.run(["make", "-s", "test"], cwd=src, capture_output=True, text=True)
        assert p.returncode == 0 and "OK:" in p.stdout, p.stdout + p.stderr


def test_generation_is_reproducible_to_the_bit(chain, built, tmp_path):
    spec, root = built[0], built[4]
    generate(spec, tmp_path / "again", "double")
    for f in ("amb_controller.c", "amb_controller.h"):
        assert (tmp_path / "again" / f).read_text() == (root / "double" / f).read_text()
    # every coefficient read back from its %.17g literal is the realisation's double
    text = (root / "double" / "amb_controller.c").read_text()
    body = text.split("lqgi_av[", 1)[1].split("{", 1)[1].split("}", 1)[0]
    vals = np.array([float(v) for v in body.replace("\n", " ").split(",") if v.strip()])
    A = spec.blocks["lqgi"].A
    assert np.array_equal(vals, A[A != 0])


def test_lqgi_step_force_matches(built):
    spec, so, env, D, _ = built
    sc = StepForceScenario(duration_s=0.4, step_at_s=0.1)
    r = cmp.step_force(env, spec, so["double"], sc, D["lqgi"])
    assert r["u"] <= TOL and r["y"] <= TOL, r


def test_liftoff_and_handover_match(built):
    spec, so, env, D, _ = built
    sc = LiftoffLQGiScenario(lift_s=0.15, settle_s=0.1, hold_s=0.15)
    r = cmp.liftoff(env, spec, so["double"], sc, D["liftoff"], D["lqgi"], D["handover_s"])
    assert r["u"] <= TOL and r["y"] <= TOL, r
    ho = r["_log"].status["handover"]
    assert ho[0] == 0.0 and ho[-1] == 1.0


def test_fault_bank_and_decision_match(built):
    spec, so, env, D, _ = built
    sc = FaultScenario(plant="truth", onset_s=0.2, duration_s=0.6, score_after_s=0.1)
    r = cmp.fault(env, spec, so["double"], sc, D["bank"], D["lqgi"])
    assert r["u"] <= TOL and r["y"] <= TOL, r
    assert r["f_hat"] <= 1e-9 and r["alpha_samples_differing"] == 0, r


def test_dobc_matches(built):
    spec, so, env, D, _ = built
    assert D["dobc"] is not None, "the small chain's invert stage refused the DOBC: nothing to compare"
    sc = DOBCScenario(duration_s=0.8, onset_s=0.2, score_window_s=0.3, transient_s=0.2)
    r = cmp.dobc(env, spec, so["double"], sc, D["dobc"], D["bank"], D["lqgi"])
    assert r["u"] <= TOL and r["y"] <= TOL and r["alpha"] <= TOL, r
    assert r["_log"].status["alpha"].max() > 0  # the decision switched the DOBC on


def test_iafc_spin_matches(built):
    spec, so, env, D, _ = built
    sc = SpinScenario(profile="constant", speed_hz=300.0, hold_s=0.5, afc_on_s=0.1, runs=["iafc"],
                      hold_reduction_min_db=None, ramp_reduction_min_db=None)
    r = cmp.spin(env, spec, so["double"], sc, D["afc"], D["lqgi"])
    assert r["u"] <= TOL and r["y"] <= TOL, r


def test_single_precision_stays_close(built):
    spec, so, env, D, _ = built
    sc = StepForceScenario(duration_s=0.4, step_at_s=0.1)
    r = cmp.step_force(env, spec, so["single"], sc, D["lqgi"])
    assert r["u"] < 1e-3 and r["y"] < 1e-3, r


def test_antiwindup_limits_integrator_windup(built):
    """Open loop, a constant error: the integrators drive the command into saturation.  Without
    anti-windup the unsaturated command keeps growing; with back-calculation it stays near the
    limit; with the AW bit off the command is the same as without SAT until the limit is hit."""
    spec, so, _, _, _ = built

    def unsat(*bits):
        c = Controller(so["double"], spec, mode("LQGI", *bits))
        out = []
        for _ in range(6000):
            u = c.step([-40.0] * 4, 0.0, 0.0)
            out.append((u.copy(), np.array(c.st.u_unsat[:]), c.st.saturated))
        return out

    free, sat, aw = unsat(), unsat("SAT"), unsat("SAT", "AW")
    lim = spec.u_lim_v
    assert any(s for _, _, s in sat), "the test error does not saturate the command"
    first = next(k for k, (_, _, s) in enumerate(sat) if s)
    assert all(np.array_equal(free[k][0], sat[k][0]) for k in range(first))  # identical before the limit
    assert all(np.abs(u).max() <= lim for u, _, _ in sat)
    w_no = max(np.abs(x).max() for _, x, _ in sat)
    w_aw = max(np.abs(x).max() for _, x, _ in aw[first + 50:])
    assert w_aw < 0.5 * w_no and w_aw < 3 * lim, (w_aw, w_no, lim)


def test_missing_and_stale_artefacts_are_named(chain, tmp_path):
    _, d = chain
    for name in ("stabilise.h5", "afc.h5"):
        dd = tmp_path / f"missing_{name}"
        shutil.copytree(d, dd)
        (dd / name).unlink()
        with pytest.raises(ArtefactError, match=name):
            deploy_command(dd, tmp_path / "o", "double")
    # stale / other recipe: stabilise.h5 is not the one the later stages were made from
    import h5py

    from ambdesign.artefact import _tree_digest

    dd = tmp_path / "stale"
    shutil.copytree(d, dd)
    with h5py.File(dd / "stabilise.h5", "a") as f:  # other content (the creation time alone is no change)
        f.attrs["controller_convention"] = "edited"
        f.attrs["content_sha256"] = _tree_digest(f)  # re-signed: a rewrite, not a damaged file
    with pytest.raises(ArtefactError, match="stale or from another recipe"):
        deploy_command(dd, tmp_path / "o", "double")


def test_single_precision_overflow_is_refused(built, tmp_path):
    spec = built[0]
    spec.blocks["f_r"].B = spec.blocks["f_r"].B.copy()
    old = spec.blocks["f_r"].B[0, 0]
    spec.blocks["f_r"].B[0, 0] = 1e35
    try:
        with pytest.raises(GateError, match="single precision refused"):
            generate(spec, tmp_path / "s", "single")
    finally:
        spec.blocks["f_r"].B[0, 0] = old


def test_iafc_two_harmonics_matches(chain, built, tmp_path):
    """iafc_double (1x and 2x tones, mu_double): a library generated with harmonics (1, 2)."""
    _, d = chain
    _, _, env, D, _ = built
    spec2 = build_spec(d, harmonics=(1, 2))
    so = compile_library(generate(spec2, tmp_path / "src", "double"), tmp_path / "b")
    sc = SpinScenario(profile="constant", speed_hz=250.0, hold_s=0.4, afc_on_s=0.1, runs=["iafc_double"],
                      hold_reduction_min_db=None, ramp_reduction_min_db=None)
    r = cmp.spin(env, spec2, so, sc, D["afc"], D["lqgi"], kind="iafc_double")
    assert r["u"] <= TOL and r["y"] <= TOL, r


def _strict_compile(src):
    p = subprocess.run(["cc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-c", "amb_controller.c", "-o", "/dev/null"],
                       cwd=src, capture_output=True, text=True)
    assert p.returncode == 0, p.stderr


def test_variants_compile_strictly(built, tmp_path):
    """No DOBC (the invert stage refused it), instantaneous norm and no moving average, two tones."""
    import copy

    spec = copy.deepcopy(built[0])
    spec.have_dobc = False
    spec.blocks.pop("dobc_r")
    spec.blocks.pop("dobc_q")
    spec.norm_window, spec.window, spec.harmonics = 1, 1, (1, 2)
    for prec in ("double", "single"):
        _strict_compile(generate(spec, tmp_path / prec, prec))


def test_blocks_outside_the_loop_do_not_change_the_command(built):
    """The bank and the estimators only observe: the command is bit for bit the LQGi's."""
    spec, so, _, _, _ = built
    a = Controller(so["double"], spec, mode("LQGI"))
    b = Controller(so["double"], spec, mode("LQGI", "BANK", "EST"))
    rng = np.random.default_rng(0)
    for _ in range(500):
        y = rng.standard_normal(4)
        assert np.array_equal(a.step(y, 0.0, 0.0), b.step(y, 0.0, 0.0))
    assert np.any(np.array(b.st.f_hat[:]) != 0) and a.st.mode != b.st.mode


def test_single_precision_gates_follow_verify():
    """The gates recomputed on the compiled single-precision run follow verify's definitions:
    "undisturbed detectors off" only where a channel is undisturbed (it was 1 by construction
    with all four disturbed), an alarm before the onset fails, and healthy runs are gated on
    alarm events per hour, not on alarm samples."""
    from types import SimpleNamespace

    from ambdesign.recipe import Disturbance, load_recipe
    from conftest import ROOT

    dt, n = 1e-4, 4000
    rec = load_recipe(ROOT / "recipes" / "ambs.yaml")
    # the decision as detect.h5 gives it (arm_s auto resolved to a number by the detect stage)
    env = SimpleNamespace(dt=dt, sp=SimpleNamespace(clearance_m=2e-4), recipe=rec,
                          dec=rec.detect.decision.model_copy(update={"arm_s": 0.2}))
    t = np.arange(n) * dt
    base_y = np.sin(2 * np.pi * 20 * t)[:, None] * np.ones(4)
    alpha = np.zeros((n, 4))
    alpha[int(0.2 / dt) + 10:, :] = 1.0  # all four detectors on after the onset
    log = SimpleNamespace(y=0.1 * base_y, gap=np.full(n, 5.0), status={"alpha": alpha})
    sc = DOBCScenario(duration_s=0.4, onset_s=0.2, score_window_s=0.1, transient_s=0.05,
                      disturbances=[Disturbance(channel=c, freq_hz=20.0, amplitude_v=0.1) for c in (1, 2, 3, 4)])
    g = cmp.gates_dobc(env, sc, log, base_y, np.full(n, 5.0), 0.5, 0.05)
    assert "undisturbed_detectors_off" not in g and g["reduction_db_worst_tone"]["value"] == pytest.approx(20.0)
    assert g["detectors_off_before_onset"]["passed"]
    alpha[int(0.1 / dt), 0] = 1.0  # an alarm between arming and the onset
    assert not cmp.gates_dobc(env, sc, log, base_y, np.full(n, 5.0), 0.5, 0.05)["detectors_off_before_onset"]["passed"]
    quiet = np.zeros((int(40 / dt), 4))
    h = cmp.gates_healthy(env, None, SimpleNamespace(gap=np.zeros(10), status={"alpha": quiet}))
    assert h["false_alarms_per_hour"]["passed"] and h["false_alarms_per_hour"]["value"] == 0
    quiet[int(20 / dt):int(20 / dt) + 50, 2] = 1.0  # one event of 50 samples: 90 per hour on 40 s
    h = cmp.gates_healthy(env, None, SimpleNamespace(gap=np.zeros(10), status={"alpha": quiet}))
    assert not h["false_alarms_per_hour"]["passed"] and h["false_alarms_per_hour"]["value"] == pytest.approx(
        3600 / (40 - env.dec.arm_s), rel=1e-9)


def test_dobc_off_above_its_scheduled_speed(built, tmp_path):
    """invert's speed schedule in the compiled controller: above ``AMB_DOBC_SPEED_MAX_HZ`` the
    command is bit for bit the one without the DOBC, below it the DOBC acts (the same inputs;
    large random outputs so that the detectors fire)."""
    import copy

    spec = copy.deepcopy(built[0])
    assert spec.have_dobc and spec.dobc_speed_max_hz == 500.0  # the small chain's model at speed
    spec.dobc_speed_max_hz = 100.0
    so = compile_library(generate(spec, tmp_path / "src", "double"), tmp_path / "build")
    assert "#define AMB_DOBC_SPEED_MAX_HZ 100.0" in (tmp_path / "src" / "amb_controller.h").read_text()
    for speed, same in ((200.0, True), (50.0, False)):
        a = Controller(so, spec, mode("LQGI", "BANK"))
        b = Controller(so, spec, mode("LQGI", "BANK", "DOBC"))
        rng = np.random.default_rng(1)
        diff = 0.0
        for k in range(2000):
            y = 50.0 * rng.standard_normal(4)
            ua, ub = a.step(y, 0.01 * k, speed), b.step(y, 0.01 * k, speed)
            diff = max(diff, float(np.abs(ua - ub).max()))
        assert (diff == 0.0) if same else (diff > 1e-6), (speed, diff)
