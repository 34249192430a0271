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
