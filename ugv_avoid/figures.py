"""The benchmark's figures as PNG bytes: the paper's Figs. 7-10 for every controller, and success under faults.

Every function takes plain data (layouts, per-step traces, counts) and returns the PNG's bytes, so the caller
decides where (and how atomically) they are written. Figures are drawn on `matplotlib.figure.Figure`
objects with the Agg canvas, never through pyplot: no global figure state, no display needed, nothing left
open between calls.

Trace arrays are those of `ugv_avoid.evaluation.EpisodeResult.trace`: pose (n+1, 3) [x m, y m, heading deg],
sensed (n+1, 5) [cm], action (n,) [deg], clearance (n+1,) [m].
"""

from __future__ import annotations

import io
import math
import zlib
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from ugv_gym.geometry import Body, Circle, RobotBody
from ugv_gym.layout import Layout

# Fig. 10 counts the minimum sensed distance in ranges; 10 cm bins over the observation's 0..100 cm domain
# (the last bin includes 100, where every reading saturates in open space).
DISTANCE_BIN_EDGES_CM = np.arange(0.0, 101.0, 10.0)
# A collision is marked where the body stopped: a black cross in a white halo, unlike any path colour (the
# paper's red circle of Fig. 7 is kept as the legend's word, not its colour, since red is also the goal).
COLLISION_MARKER = {"marker": "X", "markersize": 11, "markerfacecolor": "black", "markeredgecolor": "white",
                    "markeredgewidth": 1.2, "linestyle": "none"}
_DPI = 110
_PAD_IN = 0.1  # the margin kept round what a figure draws [in]
_LEGEND_BESIDE_IN = 3.4  # the canvas added for a legend right of one column of panels: its longest entry [in]


@dataclass(frozen=True)
class Run:
    """One controller's episode to draw: its per-step trace and how it ended."""

    trace: Mapping[str, np.ndarray]
    outcome: str


@dataclass(frozen=True)
class Style:
    """How one controller is drawn in every figure."""

    color: str
    linestyle: str | tuple
    marker: str


# The built-in controllers keep these in every figure, whatever order --controllers gives. Red is left to
# the goal marker; two controllers that often drive the same path (fnn-table2, fnn-paper) differ in dash.
KNOWN_STYLES = {
    "fuzzy": Style("tab:orange", "-", "o"),
    "fnn-table2": Style("tab:purple", "-", "s"),
    "fnn-paper": Style("tab:pink", (0, (4, 3)), "D"),
    "fnn-table3": Style("tab:brown", (0, (1, 2)), "v"),
    "fnn": Style("tab:blue", "-", "^"),
    "fnn-design": Style("tab:cyan", (0, (6, 2, 1, 2)), "P"),
    "ppo": Style("tab:green", "-", "*"),
    "expert": Style("0.15", (0, (2, 2)), "h"),
    "expert-sensed": Style("0.45", (0, (1, 1)), "H"),
}
# Any other label (sb3:PATH, module:attr, LABEL=...) gets a style from its name alone, so it too keeps it.
_OTHER_COLORS = ("tab:olive", "tab:gray", "#1b9e77", "#7570b3", "#e6ab02", "#66a61e", "#a6761d", "#386cb0", "#f0027f", "#bf5b17")
_OTHER_DASHES = ("-", (0, (5, 2)), (0, (1, 1.5)), (0, (6, 2, 1, 2)), (0, (3, 1, 1, 1, 1, 1)))
_OTHER_MARKERS = ("o", "s", "D", "v", "^", "<", ">", "p")


def controller_style(name: str) -> Style:
    """The controller's colour, dash and marker: fixed for the built-in names, else derived from the name."""
    if name in KNOWN_STYLES:
        return KNOWN_STYLES[name]
    code = zlib.crc32(name.encode("utf-8"))
    return Style(_OTHER_COLORS[code % len(_OTHER_COLORS)], _OTHER_DASHES[(code // 10) % len(_OTHER_DASHES)],
                 _OTHER_MARKERS[(code // 50) % len(_OTHER_MARKERS)])


def controller_colors(controllers: Sequence[str]) -> dict[str, str]:
    """Each controller's colour (`controller_style`): the same in every figure, whatever the order."""
    return {name: controller_style(name).color for name in controllers}


def path_widths(controllers: Sequence[str], thinnest: float = 1.2, step: float = 1.5, widest: float = 9.0) -> dict[str, float]:
    """Line widths [pt] that shrink by `step` in drawing order, so a path drawn over an identical one leaves a
    rim of the one below visible on either side."""
    count = len(controllers)
    step = min(step, (widest - thinnest) / max(count - 1, 1))
    return {name: thinnest + step * (count - 1 - k) for k, name in enumerate(controllers)}


def _new_figure(width_in: float, height_in: float):
    from matplotlib.figure import Figure

    return Figure(figsize=(width_in, height_in), dpi=_DPI, layout="constrained")


def _png(figure) -> bytes:
    """The figure drawn once and cropped to what it drew plus `_PAD_IN` (equal-aspect panels leave the canvas
    partly empty): the picture of `savefig(bbox_inches="tight")`, which passes over every artist three times
    (a layout draw, the tight box's extents, the final draw). Where the drawing reaches the canvas's edge
    (a legend wider than the panels), it may go on past it: then the tight box, which takes it in."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from PIL import Image

    canvas = FigureCanvasAgg(figure)
    canvas.draw()  # the layout engine runs first, as in savefig
    pixels = np.asarray(canvas.buffer_rgba())
    drawn = np.any(pixels != pixels[0, 0], axis=2)  # not the background
    buffer = io.BytesIO()
    if drawn[[0, -1]].any() or drawn[:, [0, -1]].any():
        figure.savefig(buffer, format="png", bbox_inches="tight", pad_inches=_PAD_IN)
        return buffer.getvalue()
    rows, cols = np.flatnonzero(drawn.any(axis=1)), np.flatnonzero(drawn.any(axis=0))
    if rows.size:
        pad = round(_PAD_IN * figure.dpi)
        pixels = pixels[max(rows[0] - pad, 0):rows[-1] + 1 + pad, max(cols[0] - pad, 0):cols[-1] + 1 + pad]
    Image.fromarray(pixels).save(buffer, format="png", dpi=(figure.dpi, figure.dpi))
    return buffer.getvalue()


def draw_field(axes, layout: Layout) -> None:
    """Field walls, obstacles (grey), start (blue circle) and goal (red cross), as in the paper's Fig. 7."""
    from matplotlib.patches import Circle as CirclePatch
    from matplotlib.patches import Polygon, Rectangle

    axes.add_patch(Rectangle((0.0, 0.0), layout.width, layout.height, fill=False, edgecolor="0.15", linewidth=1.5))
    for obstacle in layout.obstacles:
        if isinstance(obstacle, Circle):
            patch = CirclePatch(obstacle.center, obstacle.radius)
        else:
            patch = Polygon(np.asarray(obstacle.vertices), closed=True)
        patch.set(facecolor="0.6", edgecolor="0.35", linewidth=0.8)
        axes.add_patch(patch)
    axes.plot(layout.start.x, layout.start.y, "o", markersize=9, markerfacecolor="none", markeredgecolor="tab:blue",
              markeredgewidth=2, zorder=5)
    axes.plot(*layout.goal, "x", markersize=10, color="tab:red", markeredgewidth=2.5, zorder=5)
    axes.set_xlim(-0.1, layout.width + 0.1)
    axes.set_ylim(-0.1, layout.height + 0.1)
    axes.set_aspect("equal")
    axes.set_xlabel("x [m]")
    axes.set_ylabel("y [m]")


def trajectory_figure(panels: Sequence[tuple[str, Layout, Mapping[str, Run]]], controllers: Sequence[str],
                      body: Body | None = None, columns: int = 3) -> bytes:
    """Trajectory overlays (Figs. 7-8): per panel one field, every controller's path on it.

    Each controller keeps its `controller_style`; paths are drawn with widths shrinking in drawing order, so
    identical paths stay visible as nested lines. A collision is marked by the body outline at its last pose
    (in the controller's colour) and `COLLISION_MARKER` at its centre.

    Args:
        panels: (title, layout, {controller: Run}) per field, drawn in order.
        controllers: every controller name, fixing colours and the legend order.
        body: the robot body drawn at a collision (default: the paper's UGV).
        columns: panels per row.
    """
    from matplotlib.lines import Line2D
    from matplotlib.patches import Polygon

    body = body or RobotBody()
    widths = path_widths(controllers)
    columns = max(1, min(columns, len(panels)))
    rows = math.ceil(len(panels) / columns)
    size = 4.2 if len(panels) > 1 else 6.0
    # One column of panels is narrower than a legend row of every controller: its legend goes to the right, one
    # entry per line, on a canvas widened for it (else the legend overran the canvas and the PNG took savefig's
    # tight box, three draws instead of one).
    beside = columns == 1
    figure = _new_figure(size * columns + (_LEGEND_BESIDE_IN if beside else 0.0), size * rows + (0.0 if beside else 0.6))
    grid = figure.subplots(rows, columns, squeeze=False)
    for axes in grid.flat[len(panels):]:
        axes.set_visible(False)
    for k, (axes, (title, layout, runs)) in enumerate(zip(grid.flat, panels)):
        draw_field(axes, layout)
        # Axis labels on the outer panels only; inner ones would run into the next row's titles.
        if k < len(panels) - columns:
            axes.set_xlabel("")
        if k % columns:
            axes.set_ylabel("")
        for k, name in enumerate(controllers):
            if name not in runs:
                continue
            run, style = runs[name], controller_style(name)
            pose = np.asarray(run.trace["pose"])
            axes.plot(pose[:, 0], pose[:, 1], color=style.color, linestyle=style.linestyle, linewidth=widths[name],
                      zorder=2 + k * 0.01, solid_capstyle="round", dash_capstyle="round")
            if run.outcome == "collision":
                x, y, heading_deg = pose[-1]
                axes.add_patch(Polygon(body.outline(x, y, math.radians(heading_deg)), closed=True, fill=False,
                                       edgecolor=style.color, linewidth=1.2, zorder=5))
                axes.plot(x, y, zorder=6, **COLLISION_MARKER)
        axes.set_title(title)
    handles = [Line2D([], [], color=controller_style(name).color, linestyle=controller_style(name).linestyle,
                      linewidth=2.2, label=name) for name in controllers]
    handles.append(Line2D([], [], label="collision (body outline at the stop)", **COLLISION_MARKER))
    if beside:
        figure.legend(handles=handles, loc="outside right upper", ncols=1, frameon=False)
    else:
        figure.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 7), frameon=False)
    return _png(figure)


def min_sensed_distance_cm(trace: Mapping[str, np.ndarray]) -> np.ndarray:
    """Smallest of the five sensed distances at every step, (n+1,) [cm] (the quantity of Figs. 9-10)."""
    return np.asarray(trace["sensed"]).min(axis=1)


def min_distance_figure(title: str, runs: Mapping[str, Run], controllers: Sequence[str]) -> bytes:
    """Minimum sensed distance vs step (Fig. 9), one curve per controller; a collision ends in `COLLISION_MARKER`."""
    widths = path_widths(controllers, thinnest=1.0, step=0.5)
    figure = _new_figure(8.0, 4.2)
    axes = figure.subplots()
    for name in controllers:
        if name not in runs:
            continue
        style = controller_style(name)
        distance = min_sensed_distance_cm(runs[name].trace)
        axes.plot(np.arange(len(distance)), distance, color=style.color, linestyle=style.linestyle, linewidth=widths[name],
                  label=f"{name} ({runs[name].outcome})")
        if runs[name].outcome == "collision":
            axes.plot(len(distance) - 1, distance[-1], zorder=6, **COLLISION_MARKER)
    # The paper's boundary: "all distances greater than 10 cm".
    axes.axhline(10.0, color="0.4", linestyle="--", linewidth=1.0)
    axes.set_xlabel("step")
    axes.set_ylabel("minimum sensed distance [cm]")
    axes.set_ylim(0.0, 105.0)
    axes.set_title(title)
    axes.legend(loc="best", fontsize="small")
    return _png(figure)


def distance_histogram_figure(groups: Mapping[str, Mapping[str, np.ndarray]], controllers: Sequence[str],
                              bin_edges_cm: np.ndarray = DISTANCE_BIN_EDGES_CM) -> bytes:
    """The distribution of minimum sensed distances in range bins per controller (Fig. 10).

    Bars are the share of steps [%] in each bin rather than the paper's raw counts, since controllers run
    for different numbers of steps; one panel per scenario group.

    Args:
        groups: {group title: {controller: all its per-step minimum sensed distances [cm]}}.
        controllers: every controller name (colours, bar order).
        bin_edges_cm: bin edges [cm]; the last bin is closed on the right.
    """
    colors = controller_colors(controllers)
    figure = _new_figure(8.0, 3.6 * len(groups) + 0.4)
    grid = figure.subplots(len(groups), 1, squeeze=False)
    centres = np.arange(len(bin_edges_cm) - 1)
    width = 0.8 / max(1, len(controllers))
    for axes, (title, distances) in zip(grid[:, 0], groups.items()):
        for k, name in enumerate(controllers):
            values = np.asarray(distances.get(name, ()), dtype=float)
            if values.size == 0:
                continue
            counts, _ = np.histogram(values, bins=bin_edges_cm)
            axes.bar(centres + (k - (len(controllers) - 1) / 2) * width, 100.0 * counts / values.size, width,
                     color=colors[name], label=name)
        axes.set_xticks(centres, [f"{lo:g}-{hi:g}" for lo, hi in zip(bin_edges_cm[:-1], bin_edges_cm[1:])])
        axes.set_xlabel("minimum sensed distance [cm]")
        axes.set_ylabel("share of steps [%]")
        axes.set_title(title)
        axes.legend(loc="upper left", fontsize="small")
    return _png(figure)


def fault_figure(fault_labels: Sequence[str], success: Mapping[str, Sequence[tuple[float, float, float]]],
                 controllers: Sequence[str]) -> bytes:
    """Success rate vs fault severity, one line per controller with its 95% Wilson interval.

    Args:
        fault_labels: the fault settings in order of severity (x axis).
        success: {controller: [(rate, ci_low, ci_high) per fault setting]}, rates in [0, 1].
        controllers: every controller name (colours, legend order).
    """
    figure = _new_figure(7.0, 4.2)
    axes = figure.subplots()
    x = np.arange(len(fault_labels))
    for k, name in enumerate(controllers):
        if name not in success:
            continue
        rate, low, high = (np.array(v, dtype=float) * 100.0 for v in zip(*success[name]))
        # A small horizontal offset keeps overlapping intervals readable.
        offset = (k - (len(controllers) - 1) / 2) * 0.04
        style = controller_style(name)
        axes.errorbar(x + offset, rate, yerr=[rate - low, high - rate], color=style.color, linestyle=style.linestyle,
                      marker=style.marker, capsize=3, label=name)
    axes.set_xticks(x, list(fault_labels))
    axes.set_xlabel("sensor faults (increasing severity)")
    axes.set_ylabel("success rate [%] (95% CI)")
    axes.set_ylim(-2.0, 102.0)
    axes.legend(loc="best", fontsize="small")
    return _png(figure)
