"""amb deploy: the compiled bank's speed-tracking notches and DC tracker (issue 18's decision at
speed, :mod:`ambdesign.detect.notch`).  The C canceller alone against ``synchronous_notch`` on a
synthetic residual (a 1x tone, a fault tone, an offset; constant speed and a ramp) to 1e-12 in
double; the compiled bank in closed loop with the truth plant at speed against verify's Python
decision (which reads the residual through ``notch.evaluate``) to 1e-12; at standstill the
notch changes nothing, bit for bit."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from ambdesign.deploy import compare as cmp
from ambdesign.deploy.binding import Controller, compile_library, mode
from ambdesign.deploy.codegen import flops, generate
from ambdesign.deploy.spec import build_spec, notch_params
from ambdesign.detect import notch
from ambdesign.recipe import FaultScenario, HealthyScenario, load_recipe

TOL = 1e-12


@pytest.fixture(scope="module")
def nb(stage_chain, tmp_path_factory):
    """spec with the recipe's notches (double and single libraries), the same spec with the
    notches removed (double), the comparison environment and verify's designs."""
    rp, d = stage_chain("afc")
    env = cmp.Env(load_recipe(rp))
    spec = build_spec(d, recipe=env.recipe, recipe_path=rp)  # the notches of detect.h5, checked against the recipe
    root = tmp_path_factory.mktemp("deploy_notch")
    so = {p: compile_library(generate(spec, root / f"src_{p}", p), root / f"b_{p}") for p in ("double", "single")}
    off = copy.deepcopy(spec)
    off.notch_h, off.notch_mu = (), ()
    so["off"] = compile_library(generate(off, root / "src_off", "double"), root / "b_off")
    D = cmp.designs(d, env.recipe)
    env.dec = D["bank"].dec  # the decision as designed, as cmp.compare sets it
    return spec, off, so, env, D


def _synthetic(spec, speed):
    """Residuals (n, AMB_NR): a 1x tone of the rotation, its 2x, a fault tone at 37 Hz, an offset
    and noise; the encoder angle integrated from ``speed`` as the bench does."""
    dt, n, m = spec.dt, len(speed), spec.blocks["bank"].ny
    angle = 2 * np.pi * np.concatenate([[0.0], np.cumsum(speed[:-1])]) * dt
    t = np.arange(n) * dt
    rng = np.random.default_rng(3)
    r = (0.8 * np.sin(angle + 0.3)[:, None] + 0.3 * np.cos(2 * angle)[:, None]
         + 0.2 * np.sin(2 * np.pi * 37.0 * t)[:, None] + 0.05 + 0.01 * rng.standard_normal((n, m)))
    return r * np.linspace(1.0, 2.0, m)[None, :], angle


def _c_notch(so, spec, r, angle, speed):
    c = Controller(so, spec, mode("LQGI", "BANK"))
    return np.array([c.residual_notch(r[k], angle[k], speed[k]) for k in range(len(speed))])


@pytest.mark.parametrize("profile", ["constant", "ramp"])
def test_c_notch_alone_matches_python(nb, profile):
    spec, _, so, env, D = nb
    dt, dec = spec.dt, D["bank"].dec  # the decision as designed (detect.h5's notch bandwidth)
    n0, n = 300, 6000  # a standstill lead (notch off), then spinning
    spin = np.full(n - n0, 300.0) if profile == "constant" else np.linspace(20.0, 400.0, n - n0)
    speed = np.concatenate([np.zeros(n0), spin])
    r, angle = _synthetic(spec, speed)
    ref = notch.synchronous_notch(r, angle, speed, dec.notch_harmonics, dec.notch_bandwidth_hz, dt,
                                  dec.notch_dc_bandwidth_hz)
    e = _c_notch(so["double"], spec, r, angle, speed)
    assert cmp.rel(e, ref) <= TOL, cmp.rel(e, ref)
    assert np.array_equal(e[:n0], r[:n0])  # standstill: the residual passes unchanged
    # the canceller did its job (the test is not vacuous): the 1x line is gone in the last 0.1 s
    tail = slice(n - int(round(0.1 / dt)), n)
    line = lambda x: np.abs(np.mean(x[tail, 0] * np.exp(-1j * angle[tail])))  # noqa: E731
    assert line(e) < 0.05 * line(r), (line(e), line(r))
    es = _c_notch(so["single"], spec, r, angle, speed)  # single precision: the tolerance of the other single tests
    assert cmp.rel(es, ref) < 1e-3, cmp.rel(es, ref)


def test_notch_resets_at_standstill(nb):
    """Stopping resets the weights: a second spin-up gives exactly the first one's output."""
    spec, _, so, _, _ = nb
    speed = np.concatenate([np.full(800, 250.0), np.zeros(5), np.full(800, 250.0)])
    r, _ = _synthetic(spec, speed)
    angle = np.concatenate([np.arange(800), np.zeros(5), np.arange(800)]) * 2 * np.pi * 250.0 * spec.dt
    rr = np.vstack([r[:800], r[:5], r[:800]])
    e = _c_notch(so["double"], spec, rr, angle, speed)
    assert np.array_equal(e[805:], e[:800]) and np.array_equal(e[800:805], rr[800:805])


def test_parameters_info_and_flops(nb):
    spec, off, so, env, D = nb
    dec = D["bank"].dec  # the decision as designed (detect.h5's notch bandwidth)
    h, mu = notch_params(dec, spec.dt)
    assert h == ((0.0,) if dec.notch_dc_bandwidth_hz > 0 else ()) + tuple(float(x) for x in dec.notch_harmonics)
    assert mu[-1] == pytest.approx(np.pi * dec.notch_bandwidth_hz * spec.dt, rel=1e-15)
    c = Controller(so["double"], spec, mode("LQGI"))
    info = json.loads(c.lib.amb_info())
    assert info["residual_notch"]["harmonics"] == list(h) and info["residual_notch"]["mu"] == list(mu)
    m, k = spec.blocks["bank"].ny, len(h)
    assert flops(spec)["residual_notch"] == 3 * k + m * (9 * k + 2) and "residual_notch" not in flops(off)
    assert spec.total_states - off.total_states == 2 * k * m


def test_bank_at_speed_matches_python(nb):
    """Healthy and faulty at 500 Hz with the truth plant's unbalance and runout: the compiled
    bank (notches and DC tracker on the encoder's angle and speed) against verify's decision."""
    spec, off, so, env, D = nb
    dec = D["bank"].dec  # the decision as designed (detect.h5's arming time)
    from ambdesign.detect.notch import dc_settling_s

    onset = dec.arm_s + dc_settling_s(dec) + 0.1  # verify arms later when spinning
    sc = FaultScenario(plant="truth", speed_hz=500.0, onset_s=onset, duration_s=onset + 0.3, score_after_s=0.1)
    r = cmp.fault(env, spec, so["double"], sc, D["bank"], D["lqgi"])
    assert r["u"] <= TOL and r["y"] <= TOL and r["alpha"] <= TOL, r
    assert r["f_hat"] <= 1e-9 and r["alpha_samples_differing"] == 0, r
    assert r["_ref"]["alpha"].max() > 0  # the faults reached the decision
    hs = HealthyScenario(speed_hz=500.0, duration_s=onset + 0.3, seed=dec.seed + 100)  # not a calibration record's seed
    h = cmp.healthy(env, spec, so["double"], hs, D["bank"], D["lqgi"])
    assert h["u"] <= TOL and h["y"] <= TOL and h["alpha"] <= TOL and h["alpha_samples_differing"] == 0, h
    # without the notches the compiled decision would not be verify's at speed
    h0 = cmp.healthy(env, off, so["off"], hs, D["bank"], D["lqgi"])
    assert h0["alpha"] > 1e-3 or h0["alpha_samples_differing"] > 0, h0


def test_standstill_is_bit_for_bit_without_notch(nb):
    """At standstill the notch is off: the same command, measurement and decision, to the bit,
    as the bank compiled without any notch."""
    spec, off, so, env, D = nb
    sc = FaultScenario(plant="truth", onset_s=0.2, duration_s=0.5, score_after_s=0.1)
    a = cmp.fault(env, spec, so["double"], sc, D["bank"], D["lqgi"])["_log"]
    b = cmp.fault(env, off, so["off"], sc, D["bank"], D["lqgi"])["_log"]
    assert np.array_equal(a.u, b.u) and np.array_equal(a.y, b.y)
    for k in ("alpha", "beta", "f_hat"):
        assert np.array_equal(a.status[k], b.status[k]), k
