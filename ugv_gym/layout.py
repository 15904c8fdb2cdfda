"""Layout files: the field, the start pose, the goal and the obstacles, validated with errors that name the field.

Format (YAML or JSON; metres; origin lower-left, x right, y up; headings counter-clockwise from +x)::

    field: {width: 5.0, height: 5.0}
    start: {x: 0.4, y: 0.4, heading_deg: 45}
    goal: {x: 4.6, y: 4.6}
    obstacles:
      - {type: circle, center: [2.0, 1.5], radius: 0.3}
      - {type: rectangle, center: [3.2, 3.0], size: [0.8, 0.4], angle_deg: 30}
      - {type: polygon, vertices: [[1.0, 3.0], [1.6, 3.2], [1.2, 3.8]]}

Polygons must be convex and simple (pymunk would silently take the convex hull of anything else);
their vertices may come in either order, each once (an open ring). A layout file is only ever read, never
written. Every number is bounded (`LIMITS`): a field from 0.3 to 100 m a side, coordinates within 1 km,
obstacle sizes from 1 mm, angles within 10^6 deg, at most 10,000 obstacles of at most 1,000 vertices; the
file is read within `ugv_common.config.parse_yaml`'s bounds (size, depth, alias expansion).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import shapely

from ugv_common.config import ConfigError, parse_json, parse_yaml, read_text_file, shown, suggest
from ugv_gym.geometry import (Body, Circle, ConvexPolygon, Obstacle, Rectangle, RobotBody,
                              core_and_radius, polygon_is_convex)


class LayoutError(ValueError):
    """A layout is malformed or impossible; the message names the file (if any), the field and the value."""


# (floor, ceiling) of each kind of number in a layout [m, deg]; a value outside is an error, not a hang.
LIMITS = {
    "field": (0.3, 100.0),  # a side of the field: at least the body, at most what the planners grid well
    "coordinate": (-1000.0, 1000.0),
    "size": (0.001, 200.0),  # radius, rectangle sides
    "angle": (-1e6, 1e6),
}
MAX_OBSTACLES = 10_000
MAX_POLYGON_VERTICES = 1_000


@dataclass(frozen=True)
class StartPose:
    """Start pose: centre [m] and heading [deg], counter-clockwise from +x."""

    x: float
    y: float
    heading_deg: float = 0.0


@dataclass(frozen=True)
class Layout:
    """A complete scenario: field size [m], start pose, goal point [m] and static obstacles."""

    width: float
    height: float
    start: StartPose
    goal: tuple[float, float]
    obstacles: tuple[Obstacle, ...] = field(default_factory=tuple)
    name: str = "layout"

    def to_dict(self) -> dict[str, Any]:
        """The layout in the file format (plain data, round-trips through `Layout.from_dict`)."""
        return {
            "field": {"width": self.width, "height": self.height},
            "start": {"x": self.start.x, "y": self.start.y, "heading_deg": self.start.heading_deg},
            "goal": {"x": self.goal[0], "y": self.goal[1]},
            "obstacles": [o.to_dict() for o in self.obstacles],
        }

    def obstacle_geometries(self) -> list[shapely.Geometry]:
        """shapely geometry of each obstacle, in order."""
        return [o.to_shapely() for o in self.obstacles]

    @classmethod
    def from_dict(cls, data: Any, source: str = "layout", body: Body | None = None) -> "Layout":
        """Parse and validate layout data.

        Args:
            data: the mapping read from a layout file (or built in code).
            source: the name used at the start of error messages (the file path, or "layout").
            body: the robot body, for the start-pose overlap check (default: the paper's UGV).

        Raises:
            LayoutError: naming the field and value of the first problem found.
        """
        return _LayoutParser(source, body or RobotBody()).parse(data)


def load_layout(path: str | Path, body: Body | None = None) -> Layout:
    """Read and validate a `.yaml`/`.yml`/`.json` layout file; the layout's name is the file's stem."""
    path = Path(path)
    if path.suffix.lower() not in (".yaml", ".yml", ".json"):
        raise LayoutError(f"{path}: layout files must end in .yaml, .yml or .json")
    try:
        text = read_text_file(path, "layout file")
        data = parse_json(text, str(path)) if path.suffix.lower() == ".json" else parse_yaml(text, str(path))
    except ConfigError as err:
        raise LayoutError(str(err)) from None
    layout = Layout.from_dict(data, source=str(path), body=body)
    return Layout(layout.width, layout.height, layout.start, layout.goal, layout.obstacles, name=path.stem)


_TOP_KEYS = {"field", "start", "goal", "obstacles", "name"}
_OBSTACLE_KEYS = {"circle": {"type", "center", "radius"}, "rectangle": {"type", "center", "size", "angle_deg"}, "polygon": {"type", "vertices"}}


class _LayoutParser:
    def __init__(self, source: str, body: Body):
        self.source = source
        self.body = body

    def fail(self, where: str, message: str) -> LayoutError:
        return LayoutError(f"{self.source}: {where}: {message}")

    def mapping(self, value: Any, where: str, allowed: set[str], required: Sequence[str]) -> Mapping[str, Any]:
        if not isinstance(value, Mapping):
            raise self.fail(where, f"expected a mapping, got {shown(value)}")
        for key in value:
            if key not in allowed:
                name = shown(key) if not isinstance(key, str) or len(key) > 40 else key
                raise self.fail(f"{where}.{name}" if where else name, f"unknown key{suggest(str(key)[:40], allowed)}")
        for key in required:
            if key not in value:
                raise self.fail(f"{where}.{key}" if where else key, "missing")
        return value

    def number(self, value: Any, where: str, kind: str = "coordinate") -> float:
        """A finite number within `LIMITS[kind]`."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(where, f"expected a number, got {shown(value)}")
        try:
            value = float(value)
        except OverflowError:
            raise self.fail(where, f"{shown(value)} is too large for a number") from None
        if not math.isfinite(value):
            raise self.fail(where, f"must be finite, got {value!r}")
        low, high = LIMITS[kind]
        if not low <= value <= high:
            unit = "deg" if kind == "angle" else "m"
            raise self.fail(where, f"must be in [{low:g}, {high:g}] {unit}, got {value!r}")
        return value

    def point(self, value: Any, where: str, kind: str = "coordinate") -> tuple[float, float]:
        if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or len(value) != 2:
            raise self.fail(where, f"expected [x, y], got {shown(value)}")
        return self.number(value[0], f"{where}[0]", kind), self.number(value[1], f"{where}[1]", kind)

    def parse(self, data: Any) -> Layout:
        top = self.mapping(data, "", _TOP_KEYS, ["field", "start", "goal"])
        field_data = self.mapping(top["field"], "field", {"width", "height"}, ["width", "height"])
        width = self.number(field_data["width"], "field.width", "field")
        height = self.number(field_data["height"], "field.height", "field")
        start_data = self.mapping(top["start"], "start", {"x", "y", "heading_deg"}, ["x", "y"])
        start = StartPose(
            self.number(start_data["x"], "start.x"),
            self.number(start_data["y"], "start.y"),
            self.number(start_data.get("heading_deg", 0.0), "start.heading_deg", "angle"),
        )
        goal_data = self.mapping(top["goal"], "goal", {"x", "y"}, ["x", "y"])
        goal = (self.number(goal_data["x"], "goal.x"), self.number(goal_data["y"], "goal.y"))
        raw_obstacles = top.get("obstacles") or []
        if not isinstance(raw_obstacles, Sequence) or isinstance(raw_obstacles, (str, bytes)):
            raise self.fail("obstacles", f"expected a list, got {shown(raw_obstacles)}")
        if len(raw_obstacles) > MAX_OBSTACLES:
            raise self.fail("obstacles", f"{len(raw_obstacles):,} obstacles, more than {MAX_OBSTACLES:,}")
        obstacles = tuple(self.obstacle(o, f"obstacles[{i}]") for i, o in enumerate(raw_obstacles))
        name = top.get("name", "layout")
        if not isinstance(name, str):
            raise self.fail("name", f"expected a string, got {shown(name)}")
        layout = Layout(width, height, start, goal, obstacles, name=name)
        self.check_placement(layout)
        return layout

    def obstacle(self, value: Any, where: str) -> Obstacle:
        if not isinstance(value, Mapping):
            raise self.fail(where, f"expected a mapping, got {shown(value)}")
        if "type" not in value:
            raise self.fail(f"{where}.type", "missing")
        kind = value["type"]
        if kind not in _OBSTACLE_KEYS:
            hint = suggest(kind, _OBSTACLE_KEYS) if isinstance(kind, str) else ""
            raise self.fail(f"{where}.type", f"unknown type {shown(kind)}{hint}; choose from {sorted(_OBSTACLE_KEYS)}")
        required = sorted(_OBSTACLE_KEYS[kind] - {"angle_deg"})
        self.mapping(value, where, _OBSTACLE_KEYS[kind], required)
        if kind == "circle":
            return Circle(self.point(value["center"], f"{where}.center"), self.number(value["radius"], f"{where}.radius", "size"))
        if kind == "rectangle":
            size = self.point(value["size"], f"{where}.size", "size")
            return Rectangle(self.point(value["center"], f"{where}.center"), size,
                             self.number(value.get("angle_deg", 0.0), f"{where}.angle_deg", "angle"))
        raw = value["vertices"]
        if isinstance(raw, (str, bytes)) or not isinstance(raw, Sequence):
            raise self.fail(f"{where}.vertices", f"expected a list of [x, y], got {shown(raw)}")
        if len(raw) > MAX_POLYGON_VERTICES:
            raise self.fail(f"{where}.vertices", f"{len(raw):,} vertices, more than {MAX_POLYGON_VERTICES:,}")
        vertices = np.array([self.point(v, f"{where}.vertices[{i}]") for i, v in enumerate(raw)])
        if len(vertices) < 3:
            raise self.fail(f"{where}.vertices", f"a polygon needs at least 3 vertices, got {len(vertices)}")
        self.distinct_vertices(vertices, f"{where}.vertices")
        polygon = shapely.Polygon(vertices)
        if not polygon.is_valid or polygon.area <= 1e-12:
            raise self.fail(f"{where}.vertices", f"polygon is self-intersecting or degenerate: {shown(raw)}")
        if not polygon_is_convex(vertices):
            raise self.fail(f"{where}.vertices", f"polygon is not convex (split it into convex pieces): {shown(raw)}")
        if not shapely.Polygon(vertices).exterior.is_ccw:
            vertices = vertices[::-1]
        return ConvexPolygon(tuple((float(x), float(y)) for x, y in vertices))

    def distinct_vertices(self, vertices: np.ndarray, where: str) -> None:
        """Each vertex once: a closed ring (last = first) or a repeated vertex is named as such, not as "not convex"."""
        if np.array_equal(vertices[0], vertices[-1]):
            raise self.fail(f"{where}[{len(vertices) - 1}]", "repeats vertex 0: list each vertex once (the ring closes "
                                                             "by itself)")
        for i in range(1, len(vertices)):
            same = np.flatnonzero(np.all(vertices[:i] == vertices[i], axis=1))
            if len(same):
                raise self.fail(f"{where}[{i}]", f"repeats vertex {same[0]} ({vertices[i][0]:g}, {vertices[i][1]:g})")

    def check_placement(self, layout: Layout) -> None:
        field_box = shapely.box(0.0, 0.0, layout.width, layout.height)
        core, radius = self.body.footprint(layout.start.x, layout.start.y, math.radians(layout.start.heading_deg))
        if not field_box.contains(core) or core.distance(field_box.exterior) < radius:
            raise self.fail("start", f"the body at ({layout.start.x}, {layout.start.y}) does not fit inside the {layout.width} x {layout.height} m field")
        if not (0.0 < layout.goal[0] < layout.width and 0.0 < layout.goal[1] < layout.height):
            raise self.fail("goal", f"({layout.goal[0]}, {layout.goal[1]}) is outside the {layout.width} x {layout.height} m field")
        goal_point = shapely.Point(layout.goal)
        for i, obstacle in enumerate(layout.obstacles):
            obstacle_core, obstacle_radius = core_and_radius(obstacle)
            if core.distance(obstacle_core) <= radius + obstacle_radius:
                raise self.fail("start", f"the body at ({layout.start.x}, {layout.start.y}) overlaps obstacles[{i}]")
            if obstacle.to_shapely().intersects(goal_point):
                raise self.fail("goal", f"({layout.goal[0]}, {layout.goal[1]}) lies inside obstacles[{i}]")
