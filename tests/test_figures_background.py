"""Figures drawn on a forked worker while a stage computes (issue 19): the same PNG as drawn in
the stage's process, the error of a failed drawing raised by wait(), and the in-process path
with one worker."""

import numpy as np
import pytest

from ambdesign import figures
from ambdesign.figures import bode_grid, in_background


def _curves():
    f = np.geomspace(5.0, 5000.0, 60)
    H = (1.0 / (1.0 + 1j * f[:, None, None] / 300.0)) * np.arange(1, 17).reshape(1, 4, 4)
    return [dict(f=f, H=H, label="model", style=dict(lw=0.8))]


def test_background_png_is_the_foreground_png(tmp_path):
    ref = bode_grid(tmp_path / "ref.png", _curves(), "a Bode grid (Fig. 2.3)")
    job = in_background(bode_grid, tmp_path / "bg.png", _curves(), "a Bode grid (Fig. 2.3)")
    assert job._future is not None  # drawn on the worker process (pytest's process may fork)
    out = job.wait()
    assert out == tmp_path / "bg.png" and out.read_bytes() == ref.read_bytes()
    assert job.wait() == out  # a second wait returns the same path, nothing drawn again


def _fails(path):
    raise ValueError("no data to draw")


def test_background_error_is_raised_by_wait(tmp_path):
    job = in_background(_fails, tmp_path / "x.png")
    with pytest.raises(ValueError, match="no data to draw"):
        job.wait()


def test_one_worker_draws_in_process(tmp_path, monkeypatch):
    monkeypatch.setenv("AMB_WORKERS", "1")
    job = in_background(bode_grid, tmp_path / "fg.png", _curves(), "t")
    assert job._future is None and job.wait() == tmp_path / "fg.png" and (tmp_path / "fg.png").is_file()
    assert figures.plt.get_fignums() == []  # closed after saving
