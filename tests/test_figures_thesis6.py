"""Thesis Figs. 6.3, 6.8, 6.12, 6.16/6.17 and 6.22 (issue 18): the numerics behind each figure
against independent references (closed forms, polynomial roots, state-space realisations, direct
numpy and brute-force loops), and each figure function writes a labelled file from small data."""

import matplotlib

matplotlib.use("Agg")
import control as ct
import matplotlib.pyplot as plt
import numpy as np
import pytest

from ambdesign.afc.ideal import delay_loop, ideal_dominant_pole, ideal_loci
from ambdesign.figures import afc as fafc
from ambdesign.figures import invert as finv
from ambdesign.figures import verify as fverify
from ambdesign.invert.design import InversionOptions
from ambdesign.invert.frequency import config_errors, error_response, split
from ambdesign.invert.matching import dc_blocker_ref, error_system, hinf_norm
from ambdesign.lti import freqresp
from ambdesign.verify.afc_scenarios import trace_envelopes

DT = 1e-4


def _texts(fig) -> str:
    out = [t.get_text() for t in fig.texts]
    for ax in fig.axes:
        out += [ax.get_title(), ax.get_xlabel(), ax.get_ylabel()] + [t.get_text() for t in ax.texts]
        if ax.get_legend():
            out += [t.get_text() for t in ax.get_legend().get_texts()]
    return " | ".join(out)


# ------------------------------------------------------------------ Fig. 6.3 (Corollary 3) ----
def _char_poly(mu, omegas, d):
    """z^d prod p_k + mu sum_k q_k prod_{j != k} p_j: the characteristic polynomial of
    1 - z^-d K(z) = 0, K the forward IAFC (6.19), written out independently of the state space."""
    p = [np.array([1.0, -2 * np.cos(w), 1.0]) for w in omegas]
    q = [np.array([np.cos(w * (d + 1)), -np.cos(w * d)]) for w in omegas]
    P = np.array([1.0])
    for pk in p:
        P = np.polymul(P, pk)
    out = np.polymul(P, np.r_[1.0, np.zeros(d)])
    for k in range(len(omegas)):
        term = q[k]
        for j, pj in enumerate(p):
            if j != k:
                term = np.polymul(term, pj)
        out = np.polyadd(out, mu * term)
    return out


@pytest.mark.parametrize("w", [np.pi / 100, np.pi / 50, np.pi / 10, np.pi / 3])
def test_single_tone_ideal_pole_is_sqrt_one_minus_mu_and_falls_at_rate_one_half(w):
    """d = 0, one real tone: while the pair is complex (mu^2 cos^2 w < 4 (1 - mu) sin^2 w) the
    constant term of z^2 - (2 - mu) cos(w) z + (1 - mu) gives |z| = sqrt(1 - mu) exactly, so
    d|z|/dmu = -1/2 at mu = 0 (Corollary 3 with sigma = 1, thesis p. 6.2.3)."""
    c, s = np.cos(w), np.sin(w)
    for mu in (1e-6, 1e-4, 1e-3, 0.3 * np.tan(w)):
        assert mu ** 2 * c ** 2 < 4 * (1 - mu) * s ** 2  # the complex branch
        assert ideal_dominant_pole(mu, [w]) == pytest.approx(np.sqrt(1 - mu), abs=1e-12)
    mu = 1e-6
    assert (ideal_dominant_pole(mu, [w]) - 1) / mu == pytest.approx(-0.5, abs=1e-6)


@pytest.mark.parametrize("omegas", [[0.05, 0.1], [0.03, 0.06, 0.09], [0.2, 0.7, 1.3, 2.1]])
def test_multi_tone_ideal_pole_falls_at_rate_one_half_whatever_the_tones(omegas):
    """Corollary 3: the rate -1/2 does not depend on the number of tones nor their frequencies,
    for mu small against the tone spacing."""
    mu = 1e-6
    assert (ideal_dominant_pole(mu, omegas) - 1) / mu == pytest.approx(-0.5, rel=2e-3)


@pytest.mark.parametrize("d", [0, 1, 3])
@pytest.mark.parametrize("omegas", [[0.1], [0.05, 0.1], [0.2, 0.4, 0.6]])
def test_ideal_pole_against_the_roots_of_the_characteristic_polynomial(d, omegas):
    for mu in (0.01, 0.05, 0.2):
        roots = np.abs(np.roots(_char_poly(mu, omegas, d)))
        p = ideal_dominant_pole(mu, omegas, d)
        assert np.min(np.abs(roots - p)) < 1e-8  # one of the closed-loop poles
        if d == 0:  # no other states: the dominant pole is the largest root
            assert p == pytest.approx(roots.max(), abs=1e-10)


def test_delay_loop_is_z_to_the_minus_d():
    for d in (0, 1, 4):
        A, B, C, D = delay_loop(d)
        z = np.exp(0.7j)
        H = (C @ np.linalg.solve(z * np.eye(d) - A, B) + D)[0, 0] if d else D[0, 0]
        assert H == pytest.approx(z ** -d, abs=1e-12)


def test_ideal_loci_keep_tone_sets_below_nyquist_and_refuse_a_bad_range():
    L = ideal_loci(20.0, 1800.0, DT, {"single": (1,), "double": (1, 2), "triple": (1, 2, 3)}, n_speeds=3,
                   mus=[1e-3, 1e-2])
    assert list(L.poles) == ["single", "double"]  # 3 x 1800 Hz is above Nyquist (5 kHz)
    assert L.poles["single"].shape == (3, 2) and L.speeds_hz == pytest.approx([20.0, (20.0 * 1800.0) ** 0.5, 1800.0], rel=1e-12)
    assert L.corollary3 == pytest.approx([1 - 5e-4, 1 - 5e-3])
    with pytest.raises(ValueError):
        ideal_loci(0.0, 500.0, DT, {"single": (1,)})
    L = ideal_loci(20.0, 6000.0, DT, {"single": (1,), "double": (1, 2)}, n_speeds=2, mus=[1e-3])
    assert L.speeds_hz[-1] == pytest.approx(4500.0) and list(L.poles) == ["single"]  # capped at 0.9 Nyquist
    with pytest.raises(ValueError):
        ideal_loci(4600.0, 6000.0, DT, {"single": (1,)})


def test_ideal_inverse_figure(tmp_path, kept):
    L = ideal_loci(20.0, 500.0, DT, {"single tone": (1,), "double tone": (1, 2)}, n_speeds=2, mus=np.geomspace(1e-4, 1, 12))
    fafc.ideal_inverse(tmp_path / "f.png", L, "x")
    assert (tmp_path / "f.png").stat().st_size > 1000
    fig = kept()[0]
    txt = _texts(fig)
    assert "thesis Fig. 6.3, Corollary 3 (eq. 5.35)" in txt and "G F_R = 1 (E = 0, d = 0)" in fig._suptitle.get_text()
    assert "dominant closed-loop pole |z|" in txt and "adaptation gain mu" in txt and "1 - mu/2" in txt
    assert len(fig.axes) == 4


# ------------------------------------------------------------- Figs. 6.8, 6.12 (eq. 5.38) ----
def _plant(seed=0, n=6, p=4):
    rng = np.random.default_rng(seed)
    G = ct.drss(n, p, p, strictly_proper=False)
    G = ct.ss(G.A * 0.9, G.B, G.C, G.D + 0.5 * np.eye(p), DT)  # well inside the circle
    F = ct.ss(np.diag(rng.uniform(-0.5, 0.5, 3)), rng.standard_normal((3, p)), rng.standard_normal((p, 3)),
              rng.standard_normal((p, p)) * 0.3, DT)
    return G, F


@pytest.mark.parametrize("ref", [False, True])
def test_error_response_against_the_state_space_error_system(ref):
    """E = R I - G F on the grid, from the factors' responses, against the frequency response of
    the series/parallel realisation of E (matching.error_system), with R = z^-d and the DC blocker."""
    np.random.seed(1)
    G, F = _plant()
    d = 3
    M = dc_blocker_ref(d, 2.0, DT) if ref else None
    f = np.geomspace(1.0, 4900.0, 50)
    E = error_response(G, F, d, f, M)
    E_ss = freqresp(error_system(G, F, d, M), f, DT)
    assert np.max(np.abs(E - E_ss)) < 1e-10 * max(1.0, np.abs(E_ss).max())


def test_split_against_a_direct_numpy_computation():
    rng = np.random.default_rng(3)
    E = rng.standard_normal((20, 4, 4)) + 1j * rng.standard_normal((20, 4, 4))
    s = split(E)
    for k in range(20):
        D = np.diag(np.diag(E[k]))
        assert s.full[k] == pytest.approx(np.linalg.norm(E[k], 2), rel=1e-12)
        assert s.diagonal[k] == pytest.approx(np.linalg.norm(D, 2), rel=1e-12)
        assert s.off_diagonal[k] == pytest.approx(np.linalg.norm(E[k] - D, 2), rel=1e-12)
    assert np.all(s.full <= s.diagonal + s.off_diagonal + 1e-12)  # triangle inequality
    Ed = np.zeros_like(E)
    Ed[:, range(4), range(4)] = E[:, range(4), range(4)]
    assert np.all(split(Ed).off_diagonal < 1e-14) and split(Ed).full == pytest.approx(split(Ed).diagonal)


def _options(reference):
    return InversionOptions(reference=reference, hinf_eps=1e-6, hinf_eps_config2=1e-6, highpass_corner_hz=2.0,
                            lowpass_cutoff_hz=1500.0, lowpass_taps=9, bisection_rtol=1e-4, reduce_tolerance=0.01,
                            h2_eps=1e-6, recheck_points=100)


def test_config_errors_use_each_filters_reference_and_peak_at_its_hinf_norm():
    """Configuration 2 with the DC blocker: the H-infinity curve is E = M z^-d I - G F, the H2
    one E = z^-d I - G F (as the design matches them); the grid peak is at most ||E||_inf (AB13DD)
    and within 2 % of it for this smooth E."""
    np.random.seed(2)
    G, F = _plant(seed=2)
    filters = {(2, "hinf", 3): F, (2, "h2", 3): F, (2, "h2", 5): F}
    ce = config_errors(G, filters, [3, 5], 2, _options("highpass"))
    assert [d for d, _ in ce.splits["hinf"]] == [3] and [d for d, _ in ce.splits["h2"]] == [3, 5]
    assert ce.references == {"hinf": ("M z^-d", "M: DC blocker"), "h2": ("z^-d", "")}
    M = dc_blocker_ref(3, 2.0, DT)
    for meth, ref in (("hinf", M), ("h2", None)):
        sv = ce.sv()[meth][0][1]
        assert sv == pytest.approx(np.linalg.svd(error_response(G, F, 3, ce.f_hz, ref), compute_uv=False)[:, 0], rel=1e-12)
        norm = hinf_norm(error_system(G, F, 3, ref))
        assert sv.max() <= norm * (1 + 1e-9) and sv.max() >= 0.98 * norm
    assert config_errors(G, filters, [3, 5], 2, _options("one")).references["hinf"] == ("z^-d", "")


def _errs(f, with_hinf=True):
    from ambdesign.invert.frequency import ConfigErrors, ErrorSplit

    s = lambda a: ErrorSplit(a * np.ones_like(f), 0.8 * a * np.ones_like(f), 0.1 * a * f / f[-1])  # noqa: E731
    return ConfigErrors(f, {"hinf": [(3, s(0.9)), (10, s(0.6))] if with_hinf else [], "h2": [(10, s(1.2))]},
                        {"hinf": ("M z^-d", "M: DC blocker"), "h2": ("z^-d", "")})


def test_config2_and_split_figures(tmp_path, kept):
    f = np.geomspace(1.0, 4990.0, 40)
    rows = {(2, 3): {"h2_filter_stable": 0}, (2, 10): {}, (2, 1): {"hinf_note": "G has zeros on the unit circle"}}
    finv.error_frequency_config2(tmp_path / "c2.png", _errs(f), rows, [1, 3, 10], "x")
    finv.error_frequency_config2(tmp_path / "c2e.png", _errs(f, with_hinf=False), rows, [1, 3, 10], "x")
    finv.error_split(tmp_path / "s.png", _errs(f), "hinf", 1, "x")
    figs = kept()
    assert all((tmp_path / n).stat().st_size > 1000 for n in ("c2.png", "c2e.png", "s.png"))
    t = _texts(figs[0])
    assert "thesis Fig. 6.8" in t and "configuration 2" in figs[0]._suptitle.get_text() and "identified model" in t
    assert "E = M z^-d I - G_ur2 F_R (M: DC blocker)" in t and "max singular value of E (dB)" in t
    assert "d = 1: G has zeros on the unit circle" in t and "d = 3: the H2 optimum F_R is unstable" in t
    t = _texts(figs[1])  # no H-infinity filter at any delay: each delay said so, grouped by reason
    assert "d = 1: G has zeros on the unit circle" in t and "d = 3, 10: no filter" in t
    t = _texts(figs[2])
    assert "thesis Fig. 6.12, Corollary 5" in t and "diagonal: max_i |E_ii|" in t and "off-diagonal" in t
    assert "configuration 1, H-infinity, identified model" in figs[2]._suptitle.get_text()


# ------------------------------------------------------------ Figs. 6.16/6.17 and 6.22 ----
def test_trace_envelopes_against_a_loop():
    rng = np.random.default_rng(5)
    o = {"y": rng.standard_normal((1003, 4)), "u": rng.standard_normal((1003, 4))}
    env = trace_envelopes("iafc", o, 100, DT)
    assert env["t_env"] == pytest.approx((np.arange(10) + 0.5) * 100 * DT)
    for sig in ("y", "u"):
        for w in range(10):
            for i in range(4):
                seg = o[sig][100 * w:100 * (w + 1), i]
                assert env[f"iafc_{sig}_lo"][w, i] == seg.min() and env[f"iafc_{sig}_hi"][w, i] == seg.max()


class _Sc:
    name, profile, speed_hz, noise_std_um = "spin_x", "ramp", 250.0, 0.5


def test_spin_traces_and_u3_spectrogram_figures(tmp_path, kept):
    t = np.linspace(0, 2, 80)
    s = {"t": t, "speed": 250 * np.minimum(t, 1.0)}
    rng = np.random.default_rng(0)
    for k, a in (("lqgi", 1.0), ("iafc", 0.1)):
        s.update(trace_envelopes(k, {"y": a * rng.standard_normal((2000, 4)), "u": a * rng.standard_normal((2000, 4))},
                                 25, 1e-3))
    fverify.spin_traces(tmp_path / "tr.png", s, _Sc)
    s.update(spec_t=np.linspace(0, 2, 30), spec_f=np.linspace(0, 625, 20))
    for k in ("iafc", "iafc_double"):
        s[f"{k}_spec_u3"] = np.full((20, 30), 1e-8)
    fverify.spin_spectrogram_u3(tmp_path / "sp.png", s, _Sc, ("iafc", "iafc_double"))
    tr, sp = kept()
    assert (tmp_path / "tr.png").stat().st_size > 1000 and (tmp_path / "sp.png").stat().st_size > 1000
    txt = _texts(tr)
    for lab in ("y1 (um)", "y4 (um)", "u1 (V)", "u4 (V)", "speed (Hz)", "time (s)", "LQGi alone",
                "LQGi + single-tone IAFC", "truth plant", "thesis Figs. 6.16, 6.17"):
        assert lab in txt, lab
    assert len(tr.axes) == 9
    txt = _texts(sp)
    assert "thesis Fig. 6.22" in txt and "truth plant" in txt
    assert [a.get_title() for a in sp.axes if a.get_title()] == [
        "channel 3 control command u3, LQGi + single-tone IAFC", "channel 3 control command u3, LQGi + double-tone IAFC"]
    assert [a.get_ylabel() for a in sp.axes].count("PSD of u3 (dB re 1 V^2/Hz)") == 2
