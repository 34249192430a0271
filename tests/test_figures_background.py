"""Figures drawn on a forked worker while a stage computes (issue 19): the same PNG as drawn in
the stage's process, the error of a failed drawing raised by wait(), a worker that dies reported,
a failed stage ending its drawing unseen, no thread kept in the stage's process, and the
in-process path with one worker."""

import os
import threading
import time

import numpy as np
import pytest

from ambdesign import figures
from ambdesign.figures import bode_grid, in_background, magnitude_panels


def _curves():
    f = np.geomspace(5.0, 5000.0, 60)
    H = (1.0 / (1.0 + 1j * f[:, None, None] / 300.0)) * np.arange(1, 17).reshape(1, 4, 4)
    return [dict(f=f, H=H, label="model", style=dict(lw=0.8))]


def _one_panel(path):
    """A one-axes figure of the module (a 20th of the Bode grid's drawing: its 20 axes' ticks are
    what costs), for the tests of where and when a figure is drawn rather than of what it shows."""
    f = np.geomspace(5.0, 5000.0, 60)
    return magnitude_panels(path, f, [dict(title="t", curves=[("model", 1.0 / (1.0 + 1j * f / 300.0), None)])], "t")


def test_background_png_is_the_foreground_png(tmp_path):
    """(On a one-axes figure: the same bytes do not depend on the figure's size; a Bode grid drawn
    on a forked process is compared with the one drawn in place by the deferred test below.)"""
    ref = _one_panel(tmp_path / "ref.png")
    job = in_background(_one_panel, tmp_path / "bg.png")
    assert job._process is not None  # drawn on the worker process (pytest's process may fork)
    assert threading.active_count() == 1  # no manager thread: the stage's own forks stay allowed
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
    job = in_background(_one_panel, tmp_path / "fg.png")
    assert job._process is None and job.wait() == tmp_path / "fg.png" and (tmp_path / "fg.png").is_file()
    assert figures.plt.get_fignums() == []  # closed after saving


def _dies(path):
    os._exit(7)


def test_worker_that_dies_is_reported(tmp_path):
    job = in_background(_dies, tmp_path / "x.png")
    with pytest.raises(RuntimeError, match="exit code 7"):
        job.wait()


def _slow(path):
    time.sleep(30)
    path.write_bytes(b"late")
    return path


def test_failed_stage_ends_its_drawing_unseen(tmp_path):
    """An exception inside ``with in_background(...)`` ends the drawing at once (no figure written
    after the stage's staging folder is gone) and propagates as itself."""
    t0 = time.perf_counter()
    with pytest.raises(KeyError, match="stage failed"):
        with in_background(_slow, tmp_path / "late.png") as job:
            raise KeyError("stage failed")
    assert time.perf_counter() - t0 < 10 and job._process is None
    assert not (tmp_path / "late.png").exists()


def test_with_waits_on_normal_exit(tmp_path):
    with in_background(_one_panel, tmp_path / "w.png") as job:
        pass
    assert job._process is None and (tmp_path / "w.png").is_file()


def test_deferred_figures_are_the_in_place_pngs_drawn_on_forked_processes(tmp_path, monkeypatch):
    """Inside figures.deferred() the layout and the drawing happen on forked processes, at most
    AMB_WORKERS at a time, and the PNG's pixels and bytes equal those drawn in place; on leaving
    the block every drawing has finished and no figure is left open here.  One Bode grid (the
    20 axes whose deferred layout is the costly one) and two one-axes figures: three drawings, for
    the limit of two at a time, at a third of three grids' cost."""
    from multiprocessing import active_children

    draws = [lambda p: bode_grid(p, _curves(), "grid 0 (Fig. 2.3)"), _one_panel, _one_panel]
    ref = [d(tmp_path / f"ref{k}.png") for k, d in enumerate(draws)]
    started, orig = [], figures.in_background

    def counting(draw, *a, **k):
        job = orig(draw, *a, **k)
        started.append(job)
        assert sum(j._process is not None for j in started) <= 2  # AMB_WORKERS (default 2) at a time
        return job

    monkeypatch.setattr(figures, "in_background", counting)
    with figures.deferred():
        outs = [d(tmp_path / f"d{k}.png") for k, d in enumerate(draws)]
        assert figures.plt.get_fignums() == []  # built here, closed here: the child draws its copy
    assert len(started) == 3 and all(j._process is None for j in started)
    assert not [p for p in active_children() if p.name == "ambdesign-figure"]
    for r, o in zip(ref, outs):
        assert o.read_bytes() == r.read_bytes()


def _bad_figure(path):
    fig = figures.plt.figure()
    fig.text(0.5, 0.5, "$\\frac{$")  # a mathtext error, raised when the text is laid out
    figures.tight_layout(fig)
    return figures._save(fig, path)


def test_deferred_figure_error_is_raised_on_leaving_the_block(tmp_path):
    with pytest.raises(ValueError):
        with figures.deferred():
            _bad_figure(tmp_path / "bad.png")
    assert not (tmp_path / "bad.png").exists() and not figures._deferring()


def test_deferred_block_that_raises_ends_its_drawings(tmp_path):
    with pytest.raises(KeyError, match="stage failed"):
        with figures.deferred():
            bode_grid(tmp_path / "late.png", _curves(), "t")
            raise KeyError("stage failed")
    assert not figures._deferring()


def test_deferred_with_one_worker_draws_in_place(tmp_path, monkeypatch):
    monkeypatch.setenv("AMB_WORKERS", "1")
    with figures.deferred():
        _one_panel(tmp_path / "fg.png")
        assert (tmp_path / "fg.png").is_file()  # drawn before the block ends
