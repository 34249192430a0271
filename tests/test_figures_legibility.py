"""Every text of the package's figure templates is inside the canvas and clear of the other axes'
texts (issue 19: a cheaper layout must keep what a reviewer reads); the check itself fails on a
deliberately broken layout."""

from types import SimpleNamespace

import matplotlib

matplotlib.use("Agg")
import numpy as np
import pytest

from ambdesign import figures
from ambdesign.figures import verify as fverify
from ambdesign.figures.legibility import drawn_texts, legibility_faults

F = np.geomspace(1.0, 3000.0, 300)


def _G(f):
    s = 2j * np.pi * f
    H = np.zeros((len(f), 4, 4), complex)
    for i in range(4):
        for j in range(4):
            H[:, i, j] = (1.0 if i == j else 0.2) * 1e4 / (s ** 2 / 4e5 + s / 900 + 1) / (1 + s / 2e4)
    return H


def _S(f):
    s = 1j * f / 300
    S = np.zeros((len(f), 4, 4), complex)
    for i in range(4):
        S[:, i, i] = 2 * s / (s + 1)
    return S


def _bode(tmp_path):
    return figures.bode_grid(tmp_path / "bode.png", [dict(f=F, H=_G(F), label="identified model"),
                                                     dict(f=F[::7], H=_G(F[::7]) * 1.05, label="sweep FRD",
                                                          style=dict(ls="none", marker=".", ms=2))],
                             "spindle: plant model against the sweep (Fig. 2.3)")


def _series(tmp_path):
    t = np.linspace(0, 2, 4000)
    y = np.c_[np.sin(40 * t), np.cos(40 * t)] * 1e-4
    return figures.time_series(tmp_path / "ts.png", t, [
        dict(y=y * 1e6, labels=["x1", "y1"], ylabel="displacement (um)", hlines=[(150.0, "clearance")]),
        dict(y=y * 3e3, labels=["u1", "u2"], ylabel="control current (A)"),
        dict(y=y[:, 0] * 1e9, ylabel="force (mN)")], "levitate: lift-off, truth plant (Fig. 6.3)")


def _sv(tmp_path):
    S = _S(F)
    return figures.sv_plot(tmp_path / "sv.png", F, [("LQGi", S, np.eye(4) - S)], "sensitivity (Fig. 6.1)",
                           gate_db=9.5, target_db=8.0, points=[("sweep FRD", F[::9], 6 + np.sin(F[::9] / 300))])


def _poles(tmp_path):
    p = np.r_[np.exp((-30 + 2j * np.pi * np.r_[80, 350, 900]) * 1e-4), 0.9995, 0.99]
    return figures.pole_map(tmp_path / "poles.png", {"closed loop": np.r_[p, p.conj()], "observer": 0.5 * p},
                            "closed-loop poles (Fig. 6.2)", dt=1e-4)


def _panels(tmp_path):
    mag = np.abs(_G(F)[:, 0, 0])
    return figures.magnitude_panels(tmp_path / "mag.png", F, [
        dict(title="diagonal", curves=[("G_11", mag, None), ("G_22", mag * 1.1, None)]),
        dict(title="off-diagonal", curves=[("G_12", mag * 0.2, None)], ylabel="|G| (dB um/V)")],
        "model-matching error", "thesis eq. 4.9")


def _housing(tmp_path):
    f = np.linspace(0, 625, 2000)
    psd = 1e-6 * (1 + 1e4 * np.exp(-((f - 250) / 2) ** 2))
    psd[:4] = 3e-18  # the dynamic range of the recorded PSD: tick labels to 10^-18 widen the left margin
    s = {"housing_psd_f": f, "lqgi_acc_psd": psd, "iafc_acc_psd": psd / 800, "iafc_double_acc_psd": psd / 700}
    # the longest scenario name of the default recipes: on one line its title ran 2 px off the canvas
    fverify.housing_psd(tmp_path, s, SimpleNamespace(name="spin_250hz_tones", speed_hz=250.0))


BUILDS = [_bode, _series, _sv, _poles, _panels, _housing]


@pytest.mark.parametrize("build", BUILDS, ids=lambda b: b.__name__.strip("_"))
def test_template_texts_inside_canvas_and_clear_of_other_axes(tmp_path, kept, build):
    build(tmp_path)
    (fig,) = kept()
    owners = {o for o, _, _ in drawn_texts(fig)}
    assert "figure" in owners or len(fig.axes) == 1  # the titles are counted
    assert sum(o.startswith("axes") for o in owners) == sum(ax.axison for ax in fig.axes)  # every drawn axes
    assert legibility_faults(fig) == []


def test_check_fails_on_broken_layouts(tmp_path, kept):
    """No gap between columns: a column's tick and y labels over its neighbour's plot area; no
    margins: tick and axis labels off the canvas."""
    _bode(tmp_path)
    (fig,) = kept()
    assert legibility_faults(fig) == []
    fig.subplots_adjust(wspace=0.02)
    faults = legibility_faults(fig)
    assert any("lies over the plot area" in f for f in faults), faults
    assert not any("leaves" in f for f in faults)
    fig.subplots_adjust(left=0, right=1, bottom=0, top=1)
    assert any("leaves" in f and "frequency (Hz)" in f for f in legibility_faults(fig))


def test_check_counts_titles_and_skips_what_is_not_drawn(tmp_path, kept):
    _poles(tmp_path)  # the zoom's damping-grid labels sit far off the canvas: not drawn, not faults
    (fig,) = kept()
    assert legibility_faults(fig) == []
    fig.axes[0].set_title("a title much wider than the figure " * 6)
    assert any("leaves" in f and "a title much wider" in f for f in legibility_faults(fig))
    fig.axes[0].axis("off")
    fig.axes[0].set_title("")
    texts = drawn_texts(fig)
    assert not any(o == "axes 0" and t.get_text() == "Re z" for o, t, _ in texts)
