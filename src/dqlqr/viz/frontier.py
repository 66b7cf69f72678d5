r"""The error-versus-effort frontier of a sweep (matplotlib, Agg, no pyplot state).

Each grid point of a sweep is drawn at ``(Vel., Err.)`` = ``(integral ||u|| dt, integral ||e||
dt)`` (Table I's rows, :mod:`dqlqr.metrics`), the medians over its starts. The points of one
controller family (LQR over ``r``, K and K+FF over ``k``; one curve per value of any other
swept key) are joined in the order of their gain and labelled with it at a readable density;
the points no other point beats on both axes (non-dominated) are ringed. With random starts,
the band around each curve spans the 10 % to 90 % percentiles over the starts, on both axes.
For the paper's scenario, the five points of the paper's Table I are drawn as well.

A sweep of the LQR family's keys (``weights.rate``, ``controller.feedforward``), or any with
``smoothness`` given, adds a second panel: Err. against the command's smoothness
(``peak_command_rate`` by default, or ``command_variation``), and the points non-dominated on the
three objectives (Err., Vel., peak command rate) together are ringed on both panels.
"""

from __future__ import annotations

import io
import itertools
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dqlqr.files import atomic_write_bytes
from dqlqr.studies.results import FrontierPoint, SweepTable, frontier_points
from dqlqr.viz.figures import figure_format

FAMILY_NAMES = {"lqr": "LQR", "k": "K", "kff": "K+FF"}
FAMILY_COLORS = {"lqr": "C0", "k": "C3", "kff": "C2"}
GAIN_SYMBOLS = {"lqr": "r", "k": "k", "kff": "k"}
#: The line styles of a family's curves, in turn (a sweep over another key: one curve a value).
LINE_STYLES = ("-", "--", ":", "-.")
#: The least distance between two gain labels' points, in axes fractions: a readable density.
LABEL_GAP = 0.09


#: The swept keys that add the smoothness panel (module docstring).
FAMILY_AXES = frozenset({"weights.rate", "controller.feedforward"})


#: The keys Table I varies: a sweep of the paper's scenario over these only is of its runs.
PAPER_AXES = frozenset({"weights.r", "controller.kind", "controller.k"})


def runs_are_the_papers(table: SweepTable) -> bool:
    """Whether ``table``'s runs are the paper's (Table I's points belong beside them): the
    built-in ``"paper"`` scenario, from ``theta0`` only, sweeping only :data:`PAPER_AXES`."""
    return (
        table.meta.get("scenario") == "paper"
        and table.meta.get("starts", 0) == 0
        and set(table.swept) <= PAPER_AXES
    )


def plot_frontier(
    table: SweepTable,
    path: str | Path | None = None,
    *,
    paper_points: bool | None = None,
    title: str | None = None,
    figsize: tuple[float, float] | None = None,
    dpi: int = 110,
    smoothness: str | None = None,
) -> Any:
    """Draw the frontier of ``table`` (module docstring); write it to ``path`` if given.

    ``paper_points``: draw Table I's five points (default: when the runs are the paper's, the
    built-in ``"paper"`` scenario from its own start, sweeping only what Table I varies:
    :data:`PAPER_AXES`). Returns the matplotlib ``Figure``. The format follows the suffix
    (``.png``, ``.pdf``, ``.svg``); the file is written atomically. ``smoothness``:
    ``"peak_command_rate"`` or ``"command_variation"`` for the second panel (default: the
    first, when a key of :data:`FAMILY_AXES` is swept; else no second panel).
    """
    if smoothness is None and FAMILY_AXES & set(table.swept) and "peak_command_rate" in table:
        smoothness = "peak_command_rate"
    if smoothness not in (None, "peak_command_rate", "command_variation"):
        from dqlqr.errors import InputError

        raise InputError.about(
            "smoothness", f"expected 'peak_command_rate' or 'command_variation', got {smoothness!r}"
        )
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fmt = figure_format(Path(path), example="frontier.png") if path is not None else "png"
    if figsize is None:
        figsize = (8.0, 6.0) if smoothness is None else (14.0, 6.0)
    fig = Figure(figsize=figsize, dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1 if smoothness is None else 2, 1)
    points = frontier_points(table)
    families = _families(points, table.swept)
    styles = _styles(families)
    for (kind, others), curve in families.items():
        label = curve_label(kind, others, table.meta)
        _draw_curve(ax, kind, label, curve, table.meta.get("starts", 0) > 0,
                    styles[kind, others])  # fmt: skip
    best = [p for p in points if p.nondominated]
    if best:
        ax.scatter(
            [p.velocity for p in best],
            [p.error for p in best],
            s=55,
            facecolors="none",
            edgecolors="black",
            linewidths=0.8,
            zorder=5,
            label="non-dominated",
        )
    if paper_points or (paper_points is None and runs_are_the_papers(table)):
        _draw_paper(ax)
    if points and all(p.velocity > 0 and p.error > 0 for p in points):
        ax.set_xscale("log")
        ax.set_yscale("log")
    ax.set_xlabel(r"effort: Vel. = $\int \|u\|\,dt$")
    ax.set_ylabel(r"tracking error: Err. = $\int \|e\|\,dt$")
    starts = table.meta.get("starts", 0)
    what = f", median and 10-90 % over {starts + 1} starts" if starts else ""
    ax.set_title(title or f"Error against effort: {table.meta.get('scenario', '')}{what}")
    ax.grid(True, which="both", alpha=0.3)
    if smoothness is not None:
        _smoothness_panel(fig.add_subplot(1, 2, 2), table, smoothness, families)
        ringed = [p for p in points if p.nondominated_3d]
        ax.scatter([p.velocity for p in ringed], [p.error for p in ringed], s=110, marker="s",
                   facecolors="none", edgecolors="C4", linewidths=0.9, zorder=5,
                   label="non-dominated in (Err., Vel., peak command rate)")  # fmt: skip
    legend = ax.legend(fontsize="small", loc="best")
    paper = (
        _paper_labels()
        if paper_points or (paper_points is None and runs_are_the_papers(table))
        else []
    )
    # last: the labels' boxes are final only once everything else is drawn
    _place_labels(ax, legend, paper, [(kind, curve) for (kind, _), curve in families.items()])
    if path is not None:
        buf = io.BytesIO()
        fig.savefig(buf, format=fmt, dpi=dpi)
        atomic_write_bytes(path, buf.getvalue())
    return fig


def _smoothness_panel(
    ax: Any,
    table: SweepTable,
    key: str,
    families: Mapping[tuple[str, tuple[tuple[str, str], ...]], list[FrontierPoint]],
) -> None:
    """Err. against the command's smoothness ``key``, the medians over each point's starts."""
    styles = _styles(families)
    value = {
        id(p): p.command_rate if key == "peak_command_rate" else p.command_variation
        for curve in families.values()
        for p in curve
    }
    for (kind, others), curve in families.items():
        color = FAMILY_COLORS.get(kind, "C7")
        label = curve_label(kind, others, table.meta)
        xs, ys = [value[id(p)] for p in curve], [p.error for p in curve]
        ax.plot(xs, ys, "o", linestyle=styles[kind, others], color=color, markersize=3.5,
                linewidth=1.3, label=label)  # fmt: skip
    ringed = [p for curve in families.values() for p in curve if p.nondominated_3d]
    ax.scatter([value[id(p)] for p in ringed], [p.error for p in ringed], s=110, marker="s",
               facecolors="none", edgecolors="C4", linewidths=0.9, zorder=5,
               label="non-dominated in (Err., Vel., peak command rate)")  # fmt: skip
    vals = [v for v in value.values() if v > 0]
    if vals and all(p.error > 0 for c in families.values() for p in c):
        ax.set_xscale("log")
        ax.set_yscale("log")
    ax.set_xlabel(
        r"smoothness: peak command rate $\max_k \|u_k - u_{k-1}\| / \tau$ (1/s)"
        if key == "peak_command_rate"
        else r"smoothness: command variation $\sum_k \|u_k - u_{k-1}\|$"
    )
    ax.set_ylabel(r"tracking error: Err. = $\int \|e\|\,dt$")
    ax.set_title("Error against the command's smoothness")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small", loc="best")


def _styles(families: Mapping[tuple[str, Any], Any]) -> dict[tuple[str, Any], str]:
    """Each curve's line style: a family's curves take :data:`LINE_STYLES` in turn."""
    seen: dict[str, int] = {}
    out = {}
    for kind, others in families:
        n = seen.get(kind, 0)
        seen[kind] = n + 1
        out[kind, others] = LINE_STYLES[n % len(LINE_STYLES)]
    return out


def _families(
    points: Sequence[FrontierPoint], swept: Sequence[str]
) -> dict[tuple[str, tuple[tuple[str, str], ...]], list[FrontierPoint]]:
    out: dict[tuple[str, tuple[tuple[str, str], ...]], list[FrontierPoint]] = {}
    for p in points:
        out.setdefault(p.family(swept), []).append(p)
    for curve in out.values():
        curve.sort(key=lambda p: (math.isnan(p.gain), p.gain))
    return out


def curve_label(kind: str, others: tuple[tuple[str, str], ...], meta: Mapping[str, Any]) -> str:
    """The legend of a curve: its family (``LQR``, ``K``, ``K+FF``), and the values of the other
    swept keys that make it (``others``, :meth:`FrontierPoint.family`) in parentheses.

    An LQR curve of a receding horizon (``[controller] window``: the scenario's, the table's
    ``meta["window"]``, or swept) is not the LQR of the whole horizon: its legend names its
    window and how often it replans (``replan``, by default every step), each unless swept
    (then it is among ``others``).
    """
    label = FAMILY_NAMES.get(kind, kind)
    swept = {key for key, _ in others}
    window, replan = meta.get("window"), meta.get("replan")
    receding = kind == "lqr" and (window is not None or "controller.window" in swept)
    if receding and "controller.window" not in swept:
        label += f", window {window:g} s"
    if receding and "controller.replan" not in swept:
        label += ", replanned every " + ("step" if replan is None else f"{replan:g} s")
    if others:
        label += " (" + ", ".join(f"{k}={v}" for k, v in others) + ")"
    return label


def _draw_curve(
    ax: Any,
    kind: str,
    label: str,
    curve: list[FrontierPoint],
    band: bool,
    style: str = "-",
) -> None:
    color = FAMILY_COLORS.get(kind, "C7")
    x = np.array([p.velocity for p in curve])
    y = np.array([p.error for p in curve])
    ax.plot(x, y, "o", linestyle=style, color=color, markersize=3.5, linewidth=1.3, label=label)
    if band and len(curve) > 1:
        lo = [(p.velocity_band[0], p.error_band[0]) for p in curve]
        hi = [(p.velocity_band[1], p.error_band[1]) for p in curve]
        ax.fill(*zip(*(lo + hi[::-1]), strict=True), color=color, alpha=0.18, linewidth=0)
    elif band:
        p = curve[0]
        ax.errorbar(
            p.velocity,
            p.error,
            xerr=[[p.velocity - p.velocity_band[0]], [p.velocity_band[1] - p.velocity]],
            yerr=[[p.error - p.error_band[0]], [p.error_band[1] - p.error]],
            color=color,
            alpha=0.5,
        )


#: Where a label may stand beside its point, in points, nearest first (right and up first, as
#: labels usually stand; a label left of its point ends there, one below hangs from it).
LABEL_OFFSETS: tuple[tuple[float, float], ...] = (
    (5, 3), (5, -3), (-5, 3), (-5, -3), (0, 7), (0, -7),
    (12, 9), (12, -9), (-12, 9), (-12, -9), (0, 16), (0, -16),
)  # fmt: skip


def _place_labels(
    ax: Any,
    legend: Any,
    paper: Sequence[tuple[str, float, float, str]],
    curves: Sequence[tuple[str, list[FrontierPoint]]],
) -> None:
    """Label the paper's points (every one) and the curves' points with their gain (no two of
    these within :data:`LABEL_GAP`, a curve's ends first), greedily: each at the first of
    :data:`LABEL_OFFSETS` where its text's box stays in the axes and overlaps no label placed
    before it, no marker, no curve and not the legend. A paper label that fits nowhere takes
    the place that overlaps least; a gain label that fits nowhere is left out."""
    from matplotlib.collections import PathCollection
    from matplotlib.transforms import Bbox

    fig = ax.figure
    fig.canvas.draw()  # fixes the limits, the scales and the legend, so that boxes are final
    renderer = fig.canvas.get_renderer()
    taken = [legend.get_window_extent(renderer)] if legend is not None else []
    px = fig.dpi / 72.0  # pixels a point
    dots: list[tuple[Any, float]] = []  # centre and half-size (pixels) of what labels avoid
    for line in ax.get_lines():  # the curves, sampled every few pixels, and their markers
        r = max(line.get_markersize(), 3.0) / 2 * px
        xy = ax.transData.transform(np.asarray(line.get_xydata(), dtype=np.float64))
        for a, b in itertools.pairwise(xy):
            n = max(1, int(np.hypot(*(b - a)) / r))
            dots += [(a + (b - a) * i / n, r) for i in range(n)]
        dots += [(c, r) for c in xy[-1:]]
    for collection in ax.collections:  # the scatters' markers, their sizes areas (points^2)
        if not isinstance(collection, PathCollection):  # error bars, bands: no markers
            continue
        offsets = np.asarray(collection.get_offsets(), dtype=np.float64)
        sizes = np.broadcast_to(collection.get_sizes(), (len(offsets),))
        centres = ax.transData.transform(offsets)
        dots += [(c, np.sqrt(a) / 2 * px) for c, a in zip(centres, sizes, strict=True)]
    taken += [Bbox([[x - r, y - r], [x + r, y + r]]) for (x, y), r in dots]
    frame = ax.get_window_extent(renderer)

    def place(text: str, xy: tuple[float, float], color: Any, must: bool) -> bool:
        best: tuple[int, tuple[float, float]] | None = None
        for offset in LABEL_OFFSETS:
            label = _annotate(ax, text, xy, offset, color)
            box = label.get_window_extent(renderer)
            inside = frame.contains(box.x0, box.y0) and frame.contains(box.x1, box.y1)
            hits = sum(box.overlaps(other) for other in taken) + (0 if inside else 1000)
            if hits == 0:
                taken.append(box)
                return True
            label.remove()
            if best is None or hits < best[0]:
                best = (hits, offset)
        if must and best is not None:
            taken.append(_annotate(ax, text, xy, best[1], color).get_window_extent(renderer))
        return must

    for text, x, y, color in paper:
        place(text, (x, y), color, must=True)
    to_axes = ax.transData + ax.transAxes.inverted()
    labelled: list[Any] = []
    for kind, curve in curves:
        order = [0, len(curve) - 1, *range(1, len(curve) - 1)] if len(curve) > 1 else [0]
        for i in order:
            p = curve[i]
            where = to_axes.transform((p.velocity, p.error))
            if math.isnan(p.gain) or any(np.hypot(*(where - o)) < LABEL_GAP for o in labelled):
                continue
            text = f"{GAIN_SYMBOLS.get(kind, 'gain')}={p.gain:.3g}"
            if place(text, (p.velocity, p.error), FAMILY_COLORS.get(kind, "C7"), must=False):
                labelled.append(where)


def _annotate(
    ax: Any, text: str, xy: tuple[float, float], offset: tuple[float, float], color: Any
) -> Any:
    """``text`` beside the data point ``xy``, ``offset`` points away, aligned away from it."""
    dx, dy = offset
    return ax.annotate(
        text,
        xy,
        textcoords="offset points",
        xytext=offset,
        fontsize=7,
        color=color,
        ha="left" if dx > 0 else "right" if dx < 0 else "center",
        va="bottom" if dy > 0 else "top" if dy < 0 else "center",
    )


def _paper_labels() -> list[tuple[str, float, float, str]]:
    """The paper's Table I points as labels: text, Vel., Err., colour."""
    from dqlqr.paper import TABLE_I

    return [
        (f"{FAMILY_NAMES[kind]} {GAIN_SYMBOLS[kind]}={gain:g} (paper)", row["velocity"],
         row["error"], "black")
        for (kind, gain), row in TABLE_I.items()
    ]  # fmt: skip


def _draw_paper(ax: Any) -> None:
    from dqlqr.paper import TABLE_I

    for n, ((kind, _), row) in enumerate(TABLE_I.items()):
        ax.scatter(
            row["velocity"],
            row["error"],
            marker="*",
            s=140,
            color=FAMILY_COLORS.get(kind, "C7"),
            edgecolors="black",
            linewidths=0.6,
            zorder=6,
            label="paper, Table I" if n == 0 else None,
        )
