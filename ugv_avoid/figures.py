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
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from ugv_gym.geometry import Body, Circle, RobotBody
from ugv_gym.layout import Layout

# Fig. 10 counts the minimum sensed distance in ranges; 10 cm bins over the observation's 0..100 cm domain
# (the last bin includes 100, where every reading saturates in open space).
DISTANCE_BIN_EDGES_CM = np.arange(0.0, 101.0, 10.0)
# The paper marks a collision with a red circle around the robot (Fig. 7).
COLLISION_MARK_RADIUS_M = 0.25
_DPI = 110


@dataclass(frozen=True)
class Run:
    """One controller's episode to draw: its per-step trace and how it ended."""

    trace: Mapping[str, np.ndarray]
    outcome: str


def controller_colors(controllers: Sequence[str]) -> dict[str, tuple]:
    """A fixed colour per controller, in the order given (the same colour in every figure); up to ten from
    tab10, up to twenty from tab20 (beyond, colours repeat)."""
    from matplotlib import colormaps

    palette, size = (colormaps["tab10"], 10) if len(controllers) <= 10 else (colormaps["tab20"], 20)
    return {name: palette(i % size) for i, name in enumerate(controllers)}


def _new_figure(width_in: float, height_in: float):
    from matplotlib.figure import Figure

    return Figure(figsize=(width_in, height_in), dpi=_DPI, layout="constrained")


def _png(figure) -> bytes:
    buffer = io.BytesIO()
    # A tight box: equal-aspect panels otherwise leave titles clipped or the canvas half empty.
    figure.savefig(buffer, format="png", bbox_inches="tight", pad_inches=0.1)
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

    A collision is marked by the body outline at its last pose and a red circle around it.

    Args:
        panels: (title, layout, {controller: Run}) per field, drawn in order.
        controllers: every controller name, fixing colours and the legend order.
        body: the robot body drawn at a collision (default: the paper's UGV).
        columns: panels per row.
    """
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle as CirclePatch
    from matplotlib.patches import Polygon

    body = body or RobotBody()
    colors = controller_colors(controllers)
    columns = max(1, min(columns, len(panels)))
    rows = math.ceil(len(panels) / columns)
    size = 4.2 if len(panels) > 1 else 6.0
    figure = _new_figure(size * columns, size * rows + 0.6)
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
        for name in controllers:
            if name not in runs:
                continue
            run = runs[name]
            pose = np.asarray(run.trace["pose"])
            axes.plot(pose[:, 0], pose[:, 1], color=colors[name], linewidth=1.6)
            if run.outcome == "collision":
                x, y, heading_deg = pose[-1]
                axes.add_patch(Polygon(body.outline(x, y, math.radians(heading_deg)), closed=True, fill=False,
                                       edgecolor=colors[name], linewidth=1.2))
                axes.add_patch(CirclePatch((x, y), COLLISION_MARK_RADIUS_M, fill=False, edgecolor="red", linewidth=2.0, zorder=6))
        axes.set_title(title)
    handles = [Line2D([], [], color=colors[name], linewidth=2, label=name) for name in controllers]
    handles.append(Line2D([], [], marker="o", markersize=10, markerfacecolor="none", markeredgecolor="red",
                          linestyle="none", markeredgewidth=2, label="collision"))
    figure.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 7), frameon=False)
    return _png(figure)


def min_sensed_distance_cm(trace: Mapping[str, np.ndarray]) -> np.ndarray:
    """Smallest of the five sensed distances at every step, (n+1,) [cm] (the quantity of Figs. 9-10)."""
    return np.asarray(trace["sensed"]).min(axis=1)


def min_distance_figure(title: str, runs: Mapping[str, Run], controllers: Sequence[str]) -> bytes:
    """Minimum sensed distance vs step (Fig. 9), one curve per controller; a collision ends in a red circle."""
    colors = controller_colors(controllers)
    figure = _new_figure(8.0, 4.2)
    axes = figure.subplots()
    for name in controllers:
        if name not in runs:
            continue
        distance = min_sensed_distance_cm(runs[name].trace)
        axes.plot(np.arange(len(distance)), distance, color=colors[name], linewidth=1.4, label=f"{name} ({runs[name].outcome})")
        if runs[name].outcome == "collision":
            axes.plot(len(distance) - 1, distance[-1], "o", markersize=10, markerfacecolor="none", markeredgecolor="red",
                      markeredgewidth=2)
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
    colors = controller_colors(controllers)
    figure = _new_figure(7.0, 4.2)
    axes = figure.subplots()
    x = np.arange(len(fault_labels))
    for k, name in enumerate(controllers):
        if name not in success:
            continue
        rate, low, high = (np.array(v, dtype=float) * 100.0 for v in zip(*success[name]))
        # A small horizontal offset keeps overlapping intervals readable.
        offset = (k - (len(controllers) - 1) / 2) * 0.04
        axes.errorbar(x + offset, rate, yerr=[rate - low, high - rate], color=colors[name], marker="o", capsize=3, label=name)
    axes.set_xticks(x, list(fault_labels))
    axes.set_xlabel("sensor faults (increasing severity)")
    axes.set_ylabel("success rate [%] (95% CI)")
    axes.set_ylim(-2.0, 102.0)
    axes.legend(loc="best", fontsize="small")
    return _png(figure)
