"""The figures' cost cut without changing what a reviewer sees (issue 19): the tight layout that
measures each axes once gives matplotlib's own subplot parameters and the same pixels, with half
the measuring; the PNG encoder setting keeps the pixels.  Synthetic figures, each well under a
second."""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.axes import Axes
from PIL import Image

from ambdesign import figures
from ambdesign.figures import suptitle, tight_layout


def _bode_like():
    f = np.geomspace(5.0, 5000.0, 200)
    fig, axes = plt.subplots(3, 3, figsize=(9, 8), sharex=True)
    for k, ax in enumerate(axes.flat):
        ax.semilogx(f, 20 * np.log10(np.abs(1 / (1 + 1j * f / (100 * (k + 1))))), label="model")
        ax.grid(True, which="both", lw=0.3)
        ax.set_ylabel(f"to y{k % 3 + 1} (dB)", fontsize=8)
    axes[0, 0].legend(fontsize=7)
    return fig, suptitle(fig, "a grid (Fig. 2.3)")


def _colourbar_like():
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    t, fr = np.linspace(0, 4, 60), np.linspace(0, 500, 40)
    for ax in axes:
        pcm = ax.pcolormesh(t, fr, np.random.default_rng(1).normal(size=(40, 60)), shading="auto")
        fig.colorbar(pcm, ax=ax, label="PSD (dB)")
        ax.set_ylabel("frequency (Hz)")
    ax2 = axes[0].twinx()
    ax2.plot(t, t * 100, "k:")
    ax2.set_ylabel("speed (Hz)")
    return fig, suptitle(fig, "spectrograms", "thesis Fig. 6.19")


@pytest.mark.parametrize("build", [_bode_like, _colourbar_like])
def test_tight_layout_is_matplotlibs_with_half_the_measuring(tmp_path, monkeypatch, build):
    calls = []
    orig = Axes.get_tightbbox

    def counting(self, *a, **k):
        calls.append(1)
        return orig(self, *a, **k)

    monkeypatch.setattr(Axes, "get_tightbbox", counting)
    pngs, pars, n = [], [], []
    for lay in (lambda fig, top: fig.tight_layout(rect=(0, 0, 1, top)), lambda fig, top: tight_layout(fig, rect=(0, 0, 1, top))):
        fig, top = build()
        figures._for_png(fig)  # what tight_layout does first (minor log grids as lines, the PNG's dpi): both alike
        calls.clear()
        lay(fig, top)
        n.append(len(calls))
        sp = fig.subplotpars
        pars.append((sp.left, sp.right, sp.bottom, sp.top, sp.wspace, sp.hspace))
        assert not any("get_tightbbox" in vars(ax) for ax in fig.axes)  # the method is the class's again
        p = tmp_path / f"{len(pngs)}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        pngs.append(np.asarray(Image.open(p)))
    assert pars[1] == pars[0]  # exactly matplotlib's subplot parameters
    assert np.array_equal(pngs[1], pngs[0])
    assert n[1] <= n[0] / 2 + 1  # each axes measured once, not once per margin search


def test_png_setting_keeps_the_pixels(tmp_path):
    fig, top = _bode_like()
    tight_layout(fig, rect=(0, 0, 1, top))
    fig.savefig(tmp_path / "pillow_default.png", dpi=figures.DPI)
    fig.savefig(tmp_path / "ours.png", dpi=figures.DPI, pil_kwargs=figures.PNG)
    plt.close(fig)
    a, b = (np.asarray(Image.open(tmp_path / n)) for n in ("pillow_default.png", "ours.png"))
    assert np.array_equal(a, b)


def _minor_grid_lines(ax, which="x"):
    """The positions of the minor grid lines :func:`figures.minor_log_grids` drew on ``ax``."""
    (grid,) = [c for c in ax.collections if c.get_gid() == f"minor_grid_{which}"]
    k = 0 if which == "x" else 1
    return np.array(sorted(seg[0, k] for seg in grid.get_segments()))


def test_bode_minor_grid_lines_sit_at_2_to_9_times_each_decade_inside_the_limits(tmp_path, kept):
    """The decision of issue 19: a Bode grid keeps its minor grid lines (values between decades
    are read off them), drawn as one line collection per axes, without minor tick objects."""
    from matplotlib.ticker import NullLocator

    f = np.geomspace(7.0, 2600.0, 120)
    H = np.ones((120, 4, 4)) / (1 + 1j * f[:, None, None] / 100)
    figures.bode_grid(tmp_path / "b.png", [dict(f=f, H=H, label="model")], "plant (Fig. 2.3)")
    (fig,) = kept()
    assert len(fig.axes) == 20
    for ax in fig.axes:  # every one of the shared-x axes, not only the first (they share one locator)
        lo, hi = ax.get_xlim()
        want = np.array(sorted(m * 10.0 ** k for k in range(-1, 5) for m in range(2, 10) if lo <= m * 10.0 ** k <= hi))
        assert 15 <= len(want) <= 30
        np.testing.assert_allclose(_minor_grid_lines(ax), want, rtol=1e-12)
        assert isinstance(ax.xaxis.get_minor_locator(), NullLocator)  # no minor Tick objects any more
        assert len(ax.xaxis.get_majorticklocs()) >= 3  # the decades' major ticks stay
        assert all(t.gridline.get_visible() for t in ax.xaxis.get_major_ticks())  # and their grid lines
        grid = next(c for c in ax.collections if c.get_gid() == "minor_grid_x")
        assert grid.get_linewidth()[0] == pytest.approx(0.3)  # the style ax.grid(lw=0.3) asked for
        assert grid.get_zorder() == ax.xaxis.get_zorder()  # under the data, as the tick grid lines
    assert not [c for ax in fig.axes for c in ax.collections if c.get_gid() == "minor_grid_y"]  # linear y: untouched


def _log_figure(minor_ticks_as_lines: bool):
    fig, axes = plt.subplots(1, 2, figsize=(8, 3.5), dpi=figures.DPI)
    f = np.geomspace(3.0, 4000.0, 300)
    axes[0].semilogx(f, 20 * np.log10(np.abs(1 / (1 + 1j * f / 150))), label="first order")
    axes[0].legend(fontsize=7)
    axes[1].semilogy(np.linspace(0, 1, 200), np.exp(-8 * np.linspace(0, 1, 200)) * 3e-2)
    for ax in axes:
        ax.grid(True, which="both", lw=0.3)
        if not minor_ticks_as_lines:
            ax.tick_params(which="minor", length=0)  # matplotlib's minor ticks without their marks
    if minor_ticks_as_lines:
        assert figures.minor_log_grids(fig) == 2
    fig.tight_layout()
    return fig


def test_minor_grid_lines_are_the_pixels_of_matplotlibs_minor_grid(tmp_path):
    """The lines are drawn where and as matplotlib draws its minor tick grid lines (x and y log
    axes): the same PNG as matplotlib's minor ticks with zero-length marks."""
    pngs = []
    for as_lines in (False, True):
        fig = _log_figure(as_lines)
        p = tmp_path / f"{as_lines}.png"
        fig.savefig(p, dpi=figures.DPI)
        plt.close(fig)
        pngs.append(np.asarray(Image.open(p)))
    assert np.array_equal(pngs[0], pngs[1])


def test_labelled_minor_ticks_and_linear_axes_are_left_alone(tmp_path):
    """A log axis spanning less than a decade carries its numbers on the minor ticks: kept as
    ticks; linear axes and axes without a minor grid are not touched."""
    from matplotlib.ticker import NullLocator

    fig, axes = plt.subplots(1, 3, figsize=(9, 3))
    axes[0].semilogx([200.0, 700.0], [0, 1])  # half a decade: labelled minor ticks
    axes[1].semilogx([1.0, 1e3], [0, 1])  # no minor grid asked for
    axes[2].plot([0, 1], [0, 1])
    for ax in (axes[0], axes[2]):
        ax.grid(True, which="both")
    fig.canvas.draw()
    labels = [t.get_text() for t in axes[0].xaxis.get_minorticklabels() if t.get_text()]
    assert labels  # matplotlib labels them here
    assert figures.minor_log_grids(fig) == 0
    for ax in axes:
        assert not ax.collections
    assert not isinstance(axes[0].xaxis.get_minor_locator(), NullLocator)
    plt.close(fig)


def test_render_draws_the_figure_once(tmp_path, monkeypatch):
    """``savefig`` after matplotlib's tight layout drew the whole figure twice (once without
    rendering, for a layout engine left behind); :func:`figures._render` draws it once, the same pixels."""
    from matplotlib.figure import Figure

    draws = []
    orig = Figure.draw

    def counting(self, renderer):
        draws.append(1)
        return orig(self, renderer)

    monkeypatch.setattr(Figure, "draw", counting)
    pngs = []
    for engine_left in (True, False):
        fig, top = _bode_like()
        tight_layout(fig, rect=(0, 0, 1, top))
        draws.clear()
        p = tmp_path / f"{engine_left}.png"
        if engine_left:
            assert fig.get_layout_engine() is not None  # the placeholder matplotlib leaves
            fig.savefig(p, dpi=figures.DPI, pil_kwargs=figures.PNG)
            plt.close(fig)
            assert len(draws) == 2
        else:
            figures._render(fig, p)
            assert len(draws) == 1
        pngs.append(np.asarray(Image.open(p)))
    assert np.array_equal(pngs[0], pngs[1])


def test_texts_are_measured_at_the_pngs_resolution_only(tmp_path, monkeypatch):
    """The layout measures every text at the resolution the PNG draws it at (matplotlib caches a
    text's layout per resolution): laid out at the default 100 dpi and drawn at 110, each was
    measured at both."""
    from matplotlib.text import Text

    seen = []
    orig = Text._get_layout

    def recording(self, renderer):
        seen.append(renderer.dpi)
        return orig(self, renderer)

    monkeypatch.setattr(Text, "_get_layout", recording)
    fig, top = _bode_like()
    assert fig.dpi == 100  # matplotlib's default, as the figure functions create them
    fig.tight_layout(rect=(0, 0, 1, top))
    fig.savefig(tmp_path / "mpl.png", dpi=figures.DPI)
    plt.close(fig)
    assert set(seen) == {100, figures.DPI}
    seen.clear()
    fig, top = _bode_like()
    tight_layout(fig, rect=(0, 0, 1, top))
    figures._render(fig, tmp_path / "ours.png")
    assert set(seen) == {figures.DPI}
    assert Image.open(tmp_path / "ours.png").size == Image.open(tmp_path / "mpl.png").size
