"""What a reviewer must be able to read on a figure, checked on its pixels' geometry (issue 19).

A figure's layout (tight or fixed margins) is legible when every text it draws (the figure's
titles, each axes' title, axis labels, offset texts, the tick labels actually drawn, legend texts
and annotations) lies inside the canvas and does not overlap a text of another axes (or a
figure-level text) or the plot area of another axes.  An annotation placed (in data coordinates) wholly outside the canvas is not
drawn and not counted.  Texts of one axes may touch each other (a legend over a curve label is the
axes' own business); clipped texts count only where their clip box shows them."""

from __future__ import annotations

from matplotlib.text import Text
from matplotlib.transforms import Bbox


def drawn_texts(fig) -> list[tuple[str, Text, Bbox]]:
    """Every visible, non-empty text ``fig`` draws, as (owner, text, window extent in pixels):
    owner ``"figure"`` or ``"axes <k>"`` (its index in ``fig.axes``).  Draws the figure first (the
    Agg canvas), so that ticks, label positions and the layout are those of the picture."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    out = []

    W, H = fig.canvas.get_width_height()

    def add(owner, t, annotation=False):
        if not isinstance(t, Text) or not t.get_visible() or not t.get_text().strip():
            return
        bb = t.get_window_extent(renderer)
        if annotation and (bb.x1 < 0 or bb.y1 < 0 or bb.x0 > W or bb.y0 > H):
            return  # placed in data coordinates outside the canvas: not drawn (e.g. a grid label off a zoom)
        clip = t.get_clip_box() if t.get_clip_on() else None
        if clip is not None:
            bb = Bbox.intersection(bb, clip)
            if bb is None or bb.width <= 0 or bb.height <= 0:
                return
        out.append((owner, t, bb))

    for t in fig.texts:
        add("figure", t)
    if fig._suptitle is not None:
        add("figure", fig._suptitle)
    for k, ax in enumerate(fig.axes):
        if not ax.get_visible():
            continue
        owner = f"axes {k}"
        for t in (ax.title, ax._left_title, ax._right_title):
            add(owner, t)
        for t in ax.texts:
            add(owner, t, annotation=True)
        for axis in ax._axis_map.values():
            if not ax.axison or not axis.get_visible():  # ax.axis("off") draws no axis
                continue
            add(owner, axis.label)
            add(owner, axis.offsetText)
            for tick in axis._update_ticks():  # the ticks drawn (inside the view limits)
                add(owner, tick.label1)
                add(owner, tick.label2)
        leg = ax.get_legend()
        if leg is not None and leg.get_visible():
            add(owner, leg.get_title())
            for t in leg.get_texts():
                add(owner, t)
    for leg in fig.legends:
        for t in leg.get_texts():
            add("figure", t)
    return out


def legibility_faults(fig, tol_px: float = 1.0) -> list[str]:
    """Why ``fig`` is not legible (empty when it is): a text whose extent leaves the canvas by more
    than ``tol_px`` pixels, two texts of different owners (:func:`drawn_texts`) whose extents
    overlap by more than ``tol_px`` in both directions, or a text over the plot area of another axes
    (one whose area does not meet its own axes': twins and overlays share theirs)."""
    texts = drawn_texts(fig)
    W, H = fig.canvas.get_width_height()
    faults = []
    for owner, t, bb in texts:
        if bb.x0 < -tol_px or bb.y0 < -tol_px or bb.x1 > W + tol_px or bb.y1 > H + tol_px:
            faults.append(f"{owner} text {t.get_text()!r} leaves the {W}x{H} px canvas: {_box(bb)}")
    for i, (oa, ta, ba) in enumerate(texts):
        for ob, tb, bb in texts[i + 1:]:
            if oa == ob:
                continue
            dx = min(ba.x1, bb.x1) - max(ba.x0, bb.x0)
            dy = min(ba.y1, bb.y1) - max(ba.y0, bb.y0)
            if dx > tol_px and dy > tol_px:
                faults.append(f"{oa} text {ta.get_text()!r} {_box(ba)} overlaps {ob} text {tb.get_text()!r} "
                              f"{_box(bb)} by {dx:.0f} x {dy:.0f} px")
    areas = [(f"axes {k}", ax.get_window_extent(fig.canvas.get_renderer())) for k, ax in enumerate(fig.axes)
             if ax.get_visible() and ax.axison]
    own = dict(areas)
    for owner, t, bb in texts:
        for other, area in areas:
            mine = own.get(owner)
            if other == owner or (mine is not None and _overlap(mine, area) > (0, 0)):
                continue  # a twin or overlay shares its axes' area
            dx, dy = _overlap(bb, area)
            if dx > tol_px and dy > tol_px:
                faults.append(f"{owner} text {t.get_text()!r} {_box(bb)} lies over the plot area of {other} "
                              f"{_box(area)} by {dx:.0f} x {dy:.0f} px")
    return faults


def _overlap(a, b) -> tuple[float, float]:
    return min(a.x1, b.x1) - max(a.x0, b.x0), min(a.y1, b.y1) - max(a.y0, b.y0)


def _box(bb) -> str:
    return f"[{bb.x0:.0f}, {bb.y0:.0f}, {bb.x1:.0f}, {bb.y1:.0f}]"
