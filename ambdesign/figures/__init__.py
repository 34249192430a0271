"""Figures the thesis shows for each stage (matplotlib, Agg backend, PNG).

Every figure's title says what is shown; the thesis figure it reproduces is its subtitle
(:func:`suptitle` moves a trailing "(Fig. x.y)" there)."""

from __future__ import annotations

import contextlib
import os
import pickle
import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

#: line styles of overlaid traces, so that one drawn on top of another never hides it
STYLES = ("-", "--", "-.", ":")

_THESIS = re.compile(r"\s*\(((?:thesis )?(?:Figs?\.|Table|ch\.|eqs?\.)[^()]*)\)\s*$")


def suptitle(fig, title: str, thesis: str | None = None) -> float:
    """The figure's title, and the thesis figure it reproduces as a smaller grey subtitle (given,
    or taken from a trailing "(Fig. ...)" of ``title``).  Returns the top of the free area (a
    figure fraction) for ``tight_layout(rect=(0, 0, 1, top))``."""
    m = _THESIS.search(title)
    if thesis is None and m:
        title, thesis = title[: m.start()], m.group(1)
    h = fig.get_figheight()
    # out of tight_layout's reckoning: the rect returned already leaves its room (counted twice, it
    # opened a gap of a title's height above the axes)
    fig.suptitle(title, fontsize=12, y=1 - 0.08 / h, va="top").set_in_layout(False)
    if not thesis:
        return 1 - 0.42 / h
    fig.text(0.5, 1 - 0.36 / h, thesis if thesis.startswith("thesis") else f"thesis {thesis}", ha="center",
             va="top", fontsize=9, color="0.35")
    return 1 - 0.62 / h


def overlay_style(k: int, n: int) -> dict:
    """Style of trace ``k`` of ``n`` overlaid ones: distinct dashes, the first drawn widest and
    lowest so that later, thinner ones stay visible on top of it."""
    return dict(ls=STYLES[k % len(STYLES)], lw=max(1.8 - 0.35 * k, 0.7), zorder=2 + k)


def _wrap_deg(H: np.ndarray) -> np.ndarray:
    return np.degrees(np.angle(H))


def _break_jumps(ph: np.ndarray) -> np.ndarray:
    """Phase in (-180, 180] with NaN at the wraps, so a line does not draw a vertical jump."""
    out = ph.astype(float).copy()
    jump = np.abs(np.diff(out, axis=0)) > 180
    out[1:][jump] = np.nan
    return out


def bode_grid(path: Path, curves: list[dict], title: str, f_max_hz: float | None = None) -> Path:
    """Bode grid (Fig. 2.3): 4x4 magnitudes, then the phase of the four diagonal channels
    (y_i / u_i).  Each curve: dict(f=Hz array, H=(F, 4, 4) complex, label=str, style=dict)."""
    fig, axes = plt.subplots(5, 4, figsize=(13, 12.5), sharex=True,
                             gridspec_kw=dict(height_ratios=[1, 1, 1, 1, 0.9]))
    for c in curves:
        mag = 20 * np.log10(np.maximum(np.abs(c["H"]), 1e-12))
        dots = c.get("style", {}).get("ls") == "none"
        for i in range(4):
            for j in range(4):
                axes[i, j].semilogx(c["f"], mag[:, i, j], label=c["label"], **c.get("style", {}))
            ph = _wrap_deg(c["H"][:, i, i])
            axes[4, i].semilogx(c["f"], ph if dots else _break_jumps(ph), label=c["label"], **c.get("style", {}))
    for i in range(5):
        for j in range(4):
            ax = axes[i, j]
            ax.grid(True, which="both", lw=0.3)
            if i == 0:
                ax.set_title(f"from u{j + 1}", fontsize=9)
            if j == 0 and i < 4:
                ax.set_ylabel(f"to y{i + 1}: |G| (dB um/V)", fontsize=8)
            if i == 4:
                ax.set_xlabel("frequency (Hz)", fontsize=8)
                ax.set_ylabel(f"phase y{j + 1}/u{j + 1} (deg)", fontsize=8)
                ax.set_ylim(-185, 185)
                ax.set_yticks([-180, -90, 0, 90, 180])
            ax.tick_params(labelsize=7)
            if f_max_hz:
                ax.set_xlim(right=f_max_hz)
    axes[0, 0].legend(fontsize=7, loc="lower left")
    tight_layout(fig, rect=(0, 0, 1, suptitle(fig, title)))
    return _save(fig, path)


def tight_layout(fig, rect=None) -> None:
    """``tight_layout(fig, rect=rect)`` with each axes' tight bounding box measured once, not twice.

    Given a ``rect``, matplotlib's tight layout (``matplotlib._tight_layout.get_tight_layout_figure``)
    searches the margins twice, the second time inside the ``rect`` shrunk by the first margins;
    nothing moves between the two searches (the subplot parameters are set after both), so both
    measure the same bounding boxes, and measuring them (every tick, tick label and axis label of
    every axes) is most of a layout's cost.  Here the second search reuses the first's boxes: the
    same subplot parameters, the same picture, in about half the time.  Every figure but the
    suptitle is laid out by it (:func:`suptitle` leaves its room in the ``rect``).

    The figure is first made what its PNG shows (:func:`_for_png`: the minor grids of its log axes
    as lines, its resolution the PNG's), so that the layout measures what is drawn.  Inside
    :func:`deferred` the layout is only noted on the figure and made by :func:`_save`, on the
    process that draws the PNG (every figure here is laid out just before it is saved)."""
    if _deferring():
        fig._amb_tight_layout = rect
        return
    _for_png(fig)
    _tight_layout_now(fig, rect)


def _for_png(fig) -> None:
    """The last changes to ``fig`` before its layout and its PNG (by :func:`tight_layout` or
    :func:`_render`; a second call changes nothing):

    - the minor grid of each log axis drawn as lines, its minor ticks off (:func:`minor_log_grids`);
    - the figure's resolution set to the PNG's (:data:`DPI`), so that the layout measures every text
      at the resolution it is drawn at.  matplotlib caches a text's layout (and parses a mathtext
      label such as the log axes' "10^2") per resolution: laid out at the default 100 dpi and drawn
      at 110, every label was measured twice, once for nothing.  The margins now fit the text as
      drawn (glyph extents do not scale exactly with the resolution): the axes' edges sit up to
      1.6 px from where the 100-dpi layout put them, on the default chain's figures."""
    minor_log_grids(fig)
    if fig.dpi != DPI:
        fig.set_dpi(DPI)


def _tight_layout_now(fig, rect=None) -> None:
    """:func:`tight_layout` made here and now."""
    boxes = {}

    def measured(ax):
        orig = ax.get_tightbbox

        def get_tightbbox(renderer=None, *args, **kwargs):
            key = (id(renderer), args, tuple(sorted(kwargs.items())))
            if key not in boxes.setdefault(id(ax), {}):
                bb = orig(renderer, *args, **kwargs)
                boxes[id(ax)][key] = bb
            bb = boxes[id(ax)][key]
            return None if bb is None else bb.frozen()

        return get_tightbbox

    for ax in fig.axes:
        ax.get_tightbbox = measured(ax)  # an instance attribute over the method, removed below
    try:
        fig.tight_layout(rect=rect)
    finally:
        for ax in fig.axes:
            ax.__dict__.pop("get_tightbbox", None)


def minor_log_grids(fig) -> int:
    """The minor grid of every log axis of ``fig`` as ONE line collection per axis, its minor
    ticks turned off (``NullLocator``); returns how many axes' axis were changed.

    The decision (issue 19): the minor grid lines stay, engineers read values between the decades
    off them (2..9 x 10^k on a Bode plot's frequency axis); the minor tick *marks* go.  Drawn as
    ticks, every minor grid line is a matplotlib ``Tick`` (a grid line, two tick marks and two
    labels, created, positioned, formatted and measured for the layout and again for the picture):
    a 4x4 Bode grid with its phase row holds some 700 of them, about half the figure's CPU.  Here
    the lines sit exactly where matplotlib's own minor locator puts them (``get_minorticklocs``:
    the locator's positions, those on a major tick removed; kept inside the final view limits with
    the tolerance of ``Axis._update_ticks``), in the style of the axis' minor grid line (taken from
    one minor tick) at the axis' z-order, clipped to the axes like a grid line, and outside the
    layout.  So the pixels are those of the tick grid lines but for the tick marks.

    Run just before the layout (:func:`_for_png`), when the figure is complete and its view limits
    final (they are read, autoscaling if pending; nothing after this changes them but an aspect
    ratio, so axes with a fixed aspect are left alone).  Left alone as well: linear axes, axes
    without a minor grid (matplotlib keeps ``grid(which="minor")`` in ``Axis._minor_tick_kw``;
    ``tests/test_figures_cost.py`` fails should that change), and a log axis whose minor ticks
    carry labels (one spanning about a decade or less, where the minor labels are the axis'
    numbers).  Measured on the default chain's captured figures (issue 19, same process,
    alternating): ``identify_bode.png`` 3.04 -> 1.73 s CPU, ``plant_bode.png`` 3.22 -> 1.37, the
    chain's 42 PNGs 30.7 -> 21.6 s."""
    from matplotlib.collections import LineCollection
    from matplotlib.ticker import NullLocator

    grids = []  # every axis measured first: shared axes share their locators, turned off below
    for ax in fig.axes:
        if ax.get_aspect() != "auto":
            continue
        for axis, trans, vertical in ((ax.xaxis, ax.get_xaxis_transform(which="grid"), True),
                                      (ax.yaxis, ax.get_yaxis_transform(which="grid"), False)):
            if (axis.get_scale() != "log" or not axis.get_visible() or not axis._minor_tick_kw.get("gridOn", False)
                    or isinstance(axis.get_minor_locator(), NullLocator)):
                continue
            locs = np.asarray(axis.get_minorticklocs(), float)
            lo, hi = np.log10(sorted(axis.get_view_interval()))
            tol = (hi - lo) * 1e-10  # matplotlib's inclusive test (transforms._interval_contains_close)
            with np.errstate(divide="ignore", invalid="ignore"):
                lg = np.log10(locs)
            locs = locs[(lg >= lo - tol) & (lg <= hi + tol)]
            if any(axis.get_minor_formatter().format_ticks(locs)):
                continue  # labelled minor ticks: the axis' numbers, kept as ticks
            line = axis.get_minor_ticks(1)[0].gridline  # the style of a minor grid line
            segs = [((v, 0.0), (v, 1.0)) if vertical else ((0.0, v), (1.0, v)) for v in locs]
            grid = LineCollection(segs, transform=trans, colors=[line.get_color()], linewidths=[line.get_linewidth()],
                                  linestyles=[line.get_linestyle()], alpha=line.get_alpha(),
                                  capstyle=line.get_solid_capstyle(), antialiaseds=[line.get_antialiased()],
                                  zorder=axis.get_zorder(), label="_minor grid")
            grid.set_in_layout(False)
            grid.set_gid("minor_grid_" + ("x" if vertical else "y"))
            grids.append((ax, axis, grid))
    for ax, axis, grid in grids:
        ax.add_collection(grid, autolim=False)
        axis.set_minor_locator(NullLocator())
    return len(grids)


#: the PNG resolution of every figure (dots per inch)
DPI = 110
#: PNG encoder settings: zlib level 3, not Pillow's 6, the same pixels (lossless) encoded in about
#: 60 % of the CPU for files about 10 % larger (measured on the default chain's figures)
PNG = {"compress_level": 3}


def time_series(path: Path, t: np.ndarray, panels: list[dict], title: str) -> Path:
    """Stacked time series; each panel: dict(y=(N, k) array, labels=[...], ylabel=str,
    hlines=[values] (or [(value, label)]), ylim=(lo, hi) or None)."""
    fig, axes = plt.subplots(len(panels), 1, figsize=(11, 2.4 * len(panels) + 0.4), sharex=True, squeeze=False)
    for ax, p in zip(axes[:, 0], panels):
        y = np.atleast_2d(p["y"].T).T
        for k in range(y.shape[1]):
            ax.plot(t, y[:, k], lw=0.7, label=p.get("labels", [None] * y.shape[1])[k])
        for h in p.get("hlines", []):
            v, lab = h if isinstance(h, tuple) else (h, None)
            ax.axhline(v, color="k", ls="--", lw=0.6, label=lab)
        ax.set_ylabel(p.get("ylabel", ""))
        if p.get("ylim") is not None:
            ax.set_ylim(*p["ylim"])
        ax.grid(True, lw=0.3)
        if p.get("labels"):
            ax.legend(fontsize=7, ncol=len(p["labels"]) + 1, loc="upper right")
    axes[-1, 0].set_xlabel("time (s)")
    tight_layout(fig, rect=(0, 0, 1, suptitle(fig, title)))
    return _save(fig, path)


def sv_plot(path: Path, f_hz: np.ndarray, curves: list[tuple[str, np.ndarray, np.ndarray]], title: str,
            gate_db: float | None = None, target_db: float | None = None, points: list | None = None,
            sv_limit: tuple | None = None) -> Path:
    """Output sensitivity S and complementary sensitivity T for each (label, S, T), (F, 4, 4).

    Left: the per-axis magnitude max_i |S_ii| (what the ISO 14839-3 gate bounds, solid, its
    peak marked) and the largest singular value of S (dotted, not gated: it includes the
    cross-coupling), with the recipe's gate and target labelled when given; ``points``, a list
    of (label, f (F',), sigma_1(S) in dB (F',)), adds the largest singular value of S at other
    frequencies as markers (the sweep FRD's points), and ``sv_limit`` (label, dB) a limit on it.
    Right: the largest singular value of T."""
    fig, axes = plt.subplots(1, 2, figsize=(13, 5), sharex=True)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, (label, S, T) in enumerate(curves):
        c = colours[k % len(colours)]
        axis = 20 * np.log10(np.abs(np.diagonal(S, axis1=1, axis2=2)).max(axis=1))
        svS = 20 * np.log10(np.linalg.svd(S, compute_uv=False)[:, 0])
        svT = 20 * np.log10(np.linalg.svd(T, compute_uv=False)[:, 0])
        i = int(np.argmax(axis))
        axes[0].semilogx(f_hz, axis, color=c, lw=1.2, zorder=3,
                         label=f"{label}: per-axis max_i |S_ii| (peak {axis[i]:.2f} dB at {f_hz[i]:.0f} Hz)")
        axes[0].plot(f_hz[i], axis[i], "o", color=c, ms=5, mfc="none", zorder=4)
        axes[0].semilogx(f_hz, svS, color=c, lw=0.8, ls=":", zorder=2,
                         label=f"{label}: max singular value of S, not gated (peak {svS.max():.2f} dB)")
        axes[1].semilogx(f_hz, svT, color=c, lw=1.0, label=f"{label}: max singular value of T")
    for k, (label, fp, svp) in enumerate(points or []):
        axes[0].semilogx(fp, svp, ".", color=colours[(len(curves) + k) % len(colours)], ms=3.5, zorder=3,
                         label=f"{label} (peak {np.max(svp):.2f} dB at {fp[int(np.argmax(svp))]:.0f} Hz)")
    if sv_limit is not None:
        axes[0].axhline(sv_limit[1], color="m", lw=0.9, ls=(0, (4, 2, 1, 2)), label=sv_limit[0])
    if gate_db is not None:
        axes[0].axhline(gate_db, color="r", lw=0.9, ls="--", label=f"gate {gate_db:g} dB (stabilise.sensitivity_gate_db)")
    if target_db is not None:
        axes[0].axhline(target_db, color="orange", lw=0.9, ls="-.",
                        label=f"target {target_db:g} dB (stabilise.sensitivity_target_db)")
    for ax, name in zip(axes, ("output sensitivity S", "complementary sensitivity T")):
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("frequency (Hz)")
        ax.set_ylabel("magnitude (dB)")
        ax.grid(True, which="both", lw=0.3)
        ax.legend(fontsize=7, loc="lower right" if ax is axes[0] else "lower left")
    tight_layout(fig, rect=(0, 0, 1, suptitle(fig, title)))
    return _save(fig, path)


def _damping_grid(ax, dt: float | None, zetas=(0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 0.9), n_wn: int = 10):
    """Lines of constant damping ratio and of constant natural frequency in the z-plane
    (z = exp(s dt)); natural frequencies labelled in Hz when ``dt`` is given."""
    th = np.linspace(0, np.pi, 300)
    for z in zetas:
        r = np.exp(-z / np.sqrt(1 - z * z) * th)
        for sgn in (1, -1):
            ax.plot(r * np.cos(th), sgn * r * np.sin(th), color="0.6", lw=0.4, zorder=1)
        k = 60
        ax.text(r[k] * np.cos(th[k]), r[k] * np.sin(th[k]), f"ζ={z:g}", fontsize=6, color="0.45")
    zz = np.linspace(0, 1, 100)
    for m in range(1, n_wn + 1):
        wn = m * np.pi / n_wn
        s = wn * (-zz + 1j * np.sqrt(1 - zz ** 2))
        zc = np.exp(s)
        for sgn in (1, -1):
            ax.plot(zc.real, sgn * zc.imag, color="0.75", lw=0.4, ls=":", zorder=1)
        if dt and m < n_wn:
            ax.text(zc[0].real, zc[0].imag * 1.04, f"{wn / (2 * np.pi * dt):.0f} Hz", fontsize=5.5, color="0.5",
                    ha="center")


def pole_map(path: Path, poles: dict[str, np.ndarray], title: str, dt: float | None = None) -> Path:
    """z-plane poles of each (label -> poles) with the unit circle, a damping-ratio and
    natural-frequency grid, and a zoom on z = 1 (where the slow and integrator poles sit)."""
    fig, axes = plt.subplots(1, 2, figsize=(13, 6.2))
    th = np.linspace(0, 2 * np.pi, 600)
    allp = np.concatenate([np.atleast_1d(p) for p in poles.values()]) if poles else np.array([1.0])
    near = allp[np.abs(allp - 1) < 0.05]  # the slow and integrator poles
    span = max(float(np.max(np.abs(near - 1))) * 1.15 if near.size else 0.05, 0.01)
    for ax in axes:
        ax.plot(np.cos(th), np.sin(th), "k-", lw=0.8, zorder=2, label="unit circle |z| = 1")
        _damping_grid(ax, dt)
        for k, ((name, p), m) in enumerate(zip(poles.items(), "x+o.^sdv")):
            p = np.atleast_1d(p)
            ax.plot(np.real(p), np.imag(p), m, label=f"{name} (max |z| {np.max(np.abs(p)):.5f})", ms=6 - k,
                    mfc="none", zorder=3 + k)
        ax.set_aspect("equal")
        ax.set_xlabel("Re z")
        ax.set_ylabel("Im z")
    axes[0].set_xlim(-1.1, 1.1)
    axes[0].set_ylim(-1.1, 1.1)
    axes[0].set_title("whole unit disc (damping ratio ζ and natural frequency grid)", fontsize=9)
    axes[1].set_xlim(1 - span, 1 + 0.3 * span)
    axes[1].set_ylim(-0.65 * span, 0.65 * span)
    axes[1].set_title(f"zoom on z = 1 (±{span:.3g})", fontsize=9)
    axes[0].legend(fontsize=7, loc="lower left")
    tight_layout(fig, rect=(0, 0, 1, suptitle(fig, title)))
    return _save(fig, path)


class Drawing:
    """Figures being drawn by :func:`in_background` on a forked process: :meth:`wait` returns what
    the drawing returned (its path) and raises what it raised; as a context manager it waits on a
    normal exit and, when the stage raises, ends the drawing unseen (the stage publishes no
    figure then)."""

    def __init__(self, process=None, conn=None, path=None):
        self._process, self._conn, self._path = process, conn, path

    def wait(self):
        if self._process is None:
            return self._path
        from multiprocessing.connection import wait

        proc, conn = self._process, self._conn
        try:
            wait([conn, proc.sentinel])
            msg = conn.recv() if conn.poll() else ("died",)
        except EOFError:
            msg = ("died",)
        finally:
            proc.join()
            conn.close()
            self._process = self._conn = None
        if msg[0] == "ok":
            self._path = msg[1]
            return self._path
        if msg[0] == "err":
            exc = pickle.loads(msg[1])
            exc.add_note(f"raised drawing a figure on a worker process:\n{msg[2]}")
            raise exc
        raise RuntimeError(f"the figure worker process ended (exit code {proc.exitcode}) before it finished drawing")

    def cancel(self):
        """End the drawing, if it is still going, and forget it (a failed stage publishes no figure)."""
        if self._process is not None:
            self._process.terminate()
            self._process.join()
            self._conn.close()
            self._process = self._conn = None

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.wait()
        else:
            self.cancel()
        return False


def _draw_in_child(conn, draw, args, kwargs):
    """The forked process of :func:`in_background`: one BLAS thread, the command's signal handlers
    reset (:func:`ambdesign.runtime.worker_init`), then ``draw`` and its outcome sent to the parent."""
    import traceback

    from ..runtime import worker_init

    worker_init()
    try:
        conn.send(("ok", draw(*args, **kwargs)))
    except BaseException as exc:  # noqa: BLE001 - raised again in the parent by Drawing.wait
        text = traceback.format_exc()
        try:
            payload = pickle.dumps(exc)
            pickle.loads(payload)
        except Exception:  # noqa: BLE001 - an exception that does not pickle: its text
            payload = pickle.dumps(RuntimeError(f"{type(exc).__name__}: {exc}"))
        conn.send(("err", payload, text))
    finally:
        conn.close()


def in_background(draw, *args, **kwargs) -> Drawing:
    """``draw(*args, **kwargs)`` (figure functions of this package, writing PNGs, with the curves
    they show when those are for the figures only) on a forked process while the stage goes on
    computing: matplotlib holds the GIL, so a thread would not overlap it with the numerics.  The
    stage waits (:meth:`Drawing.wait`, or ``with``) before it returns: its figures are published
    after that.  Drawn here and now when forking is unsafe or the workers are one
    (``AMB_WORKERS=1``): see :func:`ambdesign.runtime.can_fork`.  The PNG is the same either way
    (the same function on the same data).

    A bare fork (``multiprocessing.Process``), neither a pool nor Dask: the child inherits
    ``draw`` and its arguments (closures, designs, control systems: nothing is pickled but the
    outcome), the parent keeps no thread (a pool's manager thread would make
    :func:`~ambdesign.runtime.can_fork` refuse the stage's own parallel work meanwhile), and
    Dask's local schedulers block in ``compute`` where the point is to overlap."""
    from ..runtime import can_fork, default_workers, frozen_heap

    if default_workers() <= 1 or not can_fork():
        return Drawing(path=draw(*args, **kwargs))
    import multiprocessing

    mp = multiprocessing.get_context("fork")
    r, w = mp.Pipe(duplex=False)
    proc = mp.Process(target=_draw_in_child, args=(w, draw, args, kwargs), daemon=True, name="ambdesign-figure")
    with frozen_heap():
        proc.start()
    w.close()
    return Drawing(proc, r)


def _save(fig, path: Path) -> Path:
    """Lay out (a layout :func:`tight_layout` noted) and write ``fig`` as the PNG ``path``
    (atomically: a temporary renamed), then close it; inside :func:`deferred`, on a forked
    process while the caller goes on (:func:`_render` on the same figure: the same pixels)."""
    path = Path(path)
    if _deferring():
        from ..runtime import can_fork, default_workers

        if can_fork():
            jobs = _DEFERRED[os.getpid()]
            _free_slot(jobs, default_workers())
            jobs.append(in_background(_render, fig, path))
            plt.close(fig)  # the child draws its own copy
            return path
    return _render(fig, path)


def _render(fig, path: Path) -> Path:
    """The figure made what its PNG shows (:func:`_for_png`), the layout :func:`tight_layout` noted
    on ``fig`` (if any), then the PNG.

    After the layout the figure's layout engine is unset: :meth:`~matplotlib.figure.Figure.tight_layout`
    leaves a placeholder engine behind, and with any engine set ``savefig`` first draws the whole
    figure without rendering ("to make sure constrained layout works"), every tick of every axes
    updated once more for nothing; the PNG is the same pixels without that pass."""
    _for_png(fig)
    if "_amb_tight_layout" in vars(fig):
        _tight_layout_now(fig, rect=vars(fig).pop("_amb_tight_layout"))
    fig.set_layout_engine(None)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=DPI, pil_kwargs=PNG)
    plt.close(fig)
    tmp.replace(path)
    return path


#: the drawings of :func:`deferred` still going, by the process id that started them (a forked
#: child inherits the dict, not the deferral: its own figures are drawn in place)
_DEFERRED: dict[int, list] = {}


def _deferring() -> bool:
    return os.getpid() in _DEFERRED


def _free_slot(jobs: list, n: int) -> None:
    """Wait until fewer than ``n`` of ``jobs`` are drawing (one process each, ``n`` the cores),
    collecting each finished one (its error raised here)."""
    from multiprocessing.connection import wait

    while True:
        for j in jobs:
            if j._process is not None and not j._process.is_alive():
                j.wait()
        live = [j for j in jobs if j._process is not None]
        if len(live) < n:
            return
        wait([j._process.sentinel for j in live])


@contextlib.contextmanager
def deferred():
    """Within the block, the figures this process saves (:func:`_save`, with the layout
    :func:`tight_layout` noted) are drawn on forked processes, at most
    :func:`ambdesign.runtime.default_workers` at a time, while the caller goes on computing
    (matplotlib holds the GIL: a thread would not overlap).  The figure is built here; the
    costly part (measuring the text for the layout, rasterising, encoding) is the child's.

    Yields :func:`wait_deferred`, for the caller to call before it publishes the figures; on
    leaving the block every drawing has ended: waited for on a normal exit (an error raised),
    ended unseen when the block raises.  Where forking is unsafe or with one worker
    (:func:`ambdesign.runtime.can_fork`, ``AMB_WORKERS=1``) the figures are drawn in place, as
    before: the PNGs are the same either way (the same figure, laid out and drawn by the same
    calls).  Nested, the outer block does the waiting."""
    pid = os.getpid()
    if pid in _DEFERRED:
        yield wait_deferred
        return
    _DEFERRED[pid] = []
    try:
        yield wait_deferred
        wait_deferred()
    finally:
        for j in _DEFERRED.pop(pid, []):
            j.cancel()


def wait_deferred() -> None:
    """Wait for this process's :func:`deferred` drawings (none outside one); the first error is
    raised, the others are ended unseen when the block is left."""
    jobs = _DEFERRED.get(os.getpid(), [])
    while jobs:
        jobs[0].wait()
        jobs.pop(0)


def magnitude_panels(path: Path, f_hz: np.ndarray, panels: list[dict], title: str, thesis: str | None = None) -> Path:
    """Side-by-side magnitude plots (dB over log frequency); each panel: dict(title=str,
    curves=[(label, |G| array, style dict or None)], ylabel=str); ``thesis``: the subtitle
    (:func:`suptitle`)."""
    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 4.6), squeeze=False, sharex=True)
    for ax, p in zip(axes[0], panels):
        n = len(p["curves"])
        for k, (lab, mag, style) in enumerate(p["curves"]):
            st = dict(overlay_style(k, n), lw=max(1.4 - 0.2 * k, 0.7))
            st.update(style or {})
            ax.semilogx(f_hz, 20 * np.log10(np.maximum(np.abs(mag), 1e-300)), label=lab, **st)
        ax.set_title(p.get("title", ""), fontsize=9)
        ax.set_xlabel("frequency (Hz)")
        ax.set_ylabel(p.get("ylabel", "magnitude (dB)"))
        ax.grid(True, which="both", lw=0.3)
        ax.legend(fontsize=7)
    tight_layout(fig, rect=(0, 0, 1, suptitle(fig, title, thesis)))
    return _save(fig, path)
