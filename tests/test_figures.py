"""The figures tell the truth (issue 16, item 4): labelled gate and target lines from the
recipe, per-axis peaks beside the singular value, phase in the Bode grid, axis labels and a
zoom in the pole map, the decay prediction clipped to the fitted window, colour bars, subtitles
with the thesis figure, and a Campbell diagram.  Synthetic data: each test takes well under a second."""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pytest

from ambdesign import figures
from ambdesign.figures import plant as fplant
from ambdesign.figures import stabilise as fstab
from ambdesign.figures import verify as fverify


def _texts(fig) -> list[str]:
    out = [t.get_text() for t in fig.texts]
    for ax in fig.axes:
        out += [ax.get_title(), ax.get_xlabel(), ax.get_ylabel()]
        leg = ax.get_legend()
        if leg:
            out += [t.get_text() for t in leg.get_texts()]
    return out


def _S(f):
    """A 4x4 sensitivity with a per-axis peak of 2 (6 dB) and coupling that lifts sigma-max above it."""
    s = 1j * f / 300
    d = s / (s + 1) * 2 / np.abs(s / (s + 1)).max()
    S = np.zeros((len(f), 4, 4), complex)
    for i in range(4):
        S[:, i, i] = d
    S[:, 0, 1] = S[:, 1, 0] = 0.8 * d
    return S


def test_sensitivity_labels_recipe_gate_target_and_per_axis_peak(tmp_path, kept):
    f = np.logspace(0, 3.5, 300)
    S = _S(f)
    fstab.sensitivity(tmp_path / "s.png", "x", f, [("model", S, np.eye(4) - S)], gate_db=11.25, target_db=7.5)
    assert (tmp_path / "s.png").stat().st_size > 1000
    txt = " | ".join(_texts(kept()[0]))
    assert "gate 11.25 dB (stabilise.sensitivity_gate_db)" in txt
    assert "target 7.5 dB (stabilise.sensitivity_target_db)" in txt
    peak_axis = 20 * np.log10(np.abs(S[:, 0, 0]).max())
    assert f"per-axis max_i |S_ii| (peak {peak_axis:.2f} dB" in txt
    assert "max singular value of S, not gated" in txt
    assert "9.5" not in txt and " 8 dB" not in txt  # nothing hard-coded any more


def test_sensitivity_without_gate_draws_no_gate_line(tmp_path, kept):
    f = np.logspace(0, 3, 50)
    S = _S(f)
    fstab.sensitivity(tmp_path / "s.png", "x", f, [("model", S, np.eye(4) - S)])
    txt = " | ".join(_texts(kept()[0]))
    assert "gate" not in txt.replace("not gated", "").replace("gated)", "")


def test_bode_grid_has_phase_row_and_thesis_subtitle(tmp_path, kept):
    f = np.logspace(1, 3, 80)
    H = np.ones((80, 4, 4)) / (1 + 1j * f[:, None, None] / 100)
    figures.bode_grid(tmp_path / "b.png", [dict(f=f, H=H, label="m")], "plant vs sweep (Fig. 2.3)")
    fig = kept()[0]
    assert len(fig.axes) == 20
    txt = _texts(fig)
    assert "phase y1/u1 (deg)" in txt and "thesis Fig. 2.3" in txt
    assert fig._suptitle.get_text() == "plant vs sweep"


def test_pole_map_axis_labels_damping_grid_and_zoom_on_1(tmp_path, kept):
    p = np.array([0.999, 0.995 + 0.01j, 0.995 - 0.01j, 0.5 + 0.5j, 0.5 - 0.5j, -0.2])
    fstab.poles(tmp_path / "p.png", {"model + LQGi": p}, dt=1e-4, name="x")
    fig = kept()[0]
    full, zoom = fig.axes[:2]
    assert full.get_xlabel() == "Re z" and full.get_ylabel() == "Im z"
    assert any(t.get_text().startswith("ζ=") for t in full.texts)
    lo, hi = zoom.get_xlim()
    assert lo > 0.9 and lo < 0.995 and hi >= 1.0
    assert "zoom on z = 1" in zoom.get_title()


def test_decay_prediction_clipped_to_fitted_window(tmp_path, kept):
    n, win = 400, 5
    k = np.arange(n)
    env = np.maximum(np.exp(-0.05 * k), 1e-6)  # measured: down to a noise floor at 1e-6
    pred = env[0] * 0.99 ** ((k + 0.5) * win)  # the prediction falls to ~1e-9 if extended
    s = {"decay_t": (k + 0.5) * win * 1e-4, "decay_env": env, "decay_pred": pred}
    fig, ax = plt.subplots()
    fverify._decay_axes(ax, s)
    pred_line = next(ln for ln in ax.get_lines() if "predicted" in ln.get_label())
    y = pred_line.get_ydata()
    k1, k2 = fverify._fit_window(env)
    assert len(y) == k2 - k1 + 1 and y[0] == pytest.approx(env[k1])
    assert ax.get_ylim()[0] >= env.min() / 3 - 1e-18  # not stretched down to the extrapolation


def test_spin_figure_colour_bars_and_distinct_styles(tmp_path, kept):
    class Sc:
        name, profile, speed_hz, noise_std_um = "spin_x", "ramp", 500.0, 0.1

    t = np.linspace(0, 1, 50)
    spec = np.full((20, 30), 1e-8)
    s = {"t": t, "speed": 500 * t, "t_win": t, "psd_f": np.linspace(1, 1000, 40), "spec_t": np.linspace(0, 1, 30),
         "spec_f": np.linspace(0, 1000, 20), "lqgi_spec": spec, "iafc_spec": spec}
    for k in ("lqgi", "gafc_mm", "iafc"):
        s[f"{k}_sync"] = np.full(50, 0.1)  # identical traces: the later ones must not hide the first
        s[f"{k}_psd"] = np.full(40, 1e-6)
    fverify.spin(tmp_path, s, Sc)
    fig = kept()[0]
    labels = [a.get_ylabel() for a in fig.axes]
    assert labels.count("PSD of u1 (dB re 1 V^2/Hz)") == 2  # one colour bar per spectrogram
    lines = [ln for ln in fig.axes[0].get_lines() if ln.get_label() in ("lqgi", "gafc_mm", "iafc")]
    assert len({ln.get_linestyle() for ln in lines}) == 3
    assert lines[0].get_linewidth() > lines[-1].get_linewidth()
    assert "thesis Figs. 6.16-6.19" in _texts(fig)


def test_spin_figure_without_spectrograms_has_no_blank_row(tmp_path, kept):
    # a constant-speed scenario (gafc_realisations) records no spectrogram and no decay: one row of two drawn
    # panels, not a 2x2 figure whose lower half is empty
    class Sc:
        name, profile, speed_hz, noise_std_um = "gafc_x", "constant", 500.0, 0.5

    t = np.linspace(0, 1, 50)
    s = {"t": t, "speed": np.full(50, 500.0), "t_win": t, "psd_f": np.linspace(1, 1000, 40)}
    for k in ("lqgi", "gafc_mm"):
        s[f"{k}_sync"], s[f"{k}_psd"] = np.full(50, 0.1), np.full(40, 1e-6)
    fverify.spin(tmp_path, s, Sc)
    fig = kept()[0]
    plots = [a for a in fig.axes if a.get_visible() and a.get_ylabel() != "speed (Hz)"]
    assert len(plots) == 2 and all(a.get_lines() for a in plots)
    assert fig.get_size_inches()[1] < 6


def test_campbell_modes_split_with_speed_and_figure_is_labelled_truth(tmp_path, kept):
    # a gyroscopic pair: x'' + G(Om) x' + w^2 x = 0 splits into forward and backward whirl
    w = 2 * np.pi * 800.0

    def model(v):
        Om = 2 * np.pi * v
        A = np.zeros((4, 4))
        A[:2, 2:] = np.eye(2)
        A[2:, :2] = -w ** 2 * np.eye(2)
        A[2:, 2:] = -Om * 0.5 * np.array([[0, 1], [-1, 0]]) - 2 * 0.01 * w * np.eye(2)
        return (A,)

    m = fplant.campbell_modes(model, np.linspace(0, 600, 7), f_max_hz=5000)
    assert m["freq_hz"][0] == pytest.approx([800, 800], rel=1e-3)
    lo, hi = m["freq_hz"][-1]
    assert lo < 800 < hi
    fplant.campbell(tmp_path / "c.png", "x", m, [0, 300, 600], "TRUTH: test rotor")
    txt = " | ".join(_texts(kept()[0]))
    assert "TRUTH" in txt and "1x (synchronous: unbalance)" in txt and "spin speed (Hz)" in txt


def test_invert_and_detect_titles_say_what_with_thesis_subtitle(tmp_path, kept):
    """Issue 16: the invert and detect figures name what they show in the title and carry the
    thesis figure as the subtitle (not "(Fig. x)" in a title), with no gap above the axes."""
    from ambdesign.figures import detect as fdet
    from ambdesign.figures import invert as finv

    f = np.logspace(0, 3, 60)
    rows = {(c, d): {"hinf_norm": 0.5 / d if c == 1 else np.inf, "h2_hinf": 0.8 / d, "pick_bound": 0.4 / d}
            for c in (1, 2) for d in (1, 3)}
    cur = [("a", 1 / f, None)]
    finv.error_vs_delay(tmp_path / "1.png", rows, [1, 3], "x")
    finv.error_frequency(tmp_path / "2.png", f, {"hinf": [(1, 1 / f)], "h2": [(1, 2 / f)]}, "x")
    finv.dobc_estimation_error(tmp_path / "3.png", f, {"q0": (np.ones((60, 4)) / f[:, None], np.ones((60, 4)) * 1e-3)},
                               [20.0], "x")
    finv.dobc_orders(tmp_path / "4.png", (74, 44), [18, 18, 19, 19], 18, "x")
    fdet.algorithm1(tmp_path / "5.png", "x", f, cur, cur, 0)
    fdet.gamma(tmp_path / "6.png", "x", f, cur)
    fdet.estimators(tmp_path / "7.png", "x", f, cur, cur, {})
    want = ["Figs. 6.8, 6.9", "Fig. 6.9", "Fig. 4.9", "eqs. 4.9, 4.13", "Fig. 4.6", "Fig. 4.7", "Fig. 4.8"]
    figs = kept()
    assert len(figs) == len(want)
    for fig, w in zip(figs, want):
        title = fig._suptitle.get_text()
        assert title.startswith("x: ") and "Fig" not in title and f"thesis {w}" in _texts(fig), title
        assert all("Fig" not in ax.get_title() for ax in fig.axes)
        fig.canvas.draw()  # the axes start right below the subtitle, not a title's height lower
        sub = next(t for t in fig.texts if t.get_text().startswith("thesis"))
        gap = sub.get_window_extent().y0 - max(ax.get_tightbbox().y1 for ax in fig.axes)
        assert 0 <= gap < 0.3 * fig.dpi, (title, gap)
        box = fig._suptitle.get_window_extent()  # the title fits, with a name as long as "bench-spindle"
        assert box.x0 - 6 * 12 >= 0 and box.x1 + 6 * 12 <= fig.bbox.width, title
