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
their vertices may come in either order. A layout file is only ever read, never written.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import shapely
import yaml

from ugv_common.config import suggest
from ugv_gym.geometry import (Body, Circle, ConvexPolygon, Obstacle, Rectangle, RobotBody,
                              core_and_radius, polygon_is_convex)


class LayoutError(ValueError):
    """A layout is malformed or impossible; the message names the file (if any), the field and the value."""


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
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise LayoutError(f"{path}: cannot read layout file ({err.strerror or err})") from None
    try:
        data = json.loads(text) if path.suffix.lower() == ".json" else yaml.safe_load(text)
    except (json.JSONDecodeError, yaml.YAMLError) as err:
        raise LayoutError(f"{path}: cannot parse layout file: {err}") from None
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
            raise self.fail(where, f"expected a mapping, got {value!r}")
        for key in value:
            if key not in allowed:
                raise self.fail(f"{where}.{key}" if where else str(key), f"unknown key{suggest(str(key), allowed)}")
        for key in required:
            if key not in value:
                raise self.fail(f"{where}.{key}" if where else key, "missing")
        return value

    def number(self, value: Any, where: str, positive: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(where, f"expected a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise self.fail(where, f"must be finite, got {value!r}")
        if positive and value <= 0:
            raise self.fail(where, f"must be > 0, got {value!r}")
        return value

    def point(self, value: Any, where: str) -> tuple[float, float]:
        if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or len(value) != 2:
            raise self.fail(where, f"expected [x, y], got {value!r}")
        return self.number(value[0], f"{where}[0]"), self.number(value[1], f"{where}[1]")

    def parse(self, data: Any) -> Layout:
        top = self.mapping(data, "", _TOP_KEYS, ["field", "start", "goal"])
        field_data = self.mapping(top["field"], "field", {"width", "height"}, ["width", "height"])
        width = self.number(field_data["width"], "field.width", positive=True)
        height = self.number(field_data["height"], "field.height", positive=True)
        start_data = self.mapping(top["start"], "start", {"x", "y", "heading_deg"}, ["x", "y"])
        start = StartPose(
            self.number(start_data["x"], "start.x"),
            self.number(start_data["y"], "start.y"),
            self.number(start_data.get("heading_deg", 0.0), "start.heading_deg"),
        )
        goal_data = self.mapping(top["goal"], "goal", {"x", "y"}, ["x", "y"])
        goal = (self.number(goal_data["x"], "goal.x"), self.number(goal_data["y"], "goal.y"))
        raw_obstacles = top.get("obstacles") or []
        if not isinstance(raw_obstacles, Sequence) or isinstance(raw_obstacles, (str, bytes)):
            raise self.fail("obstacles", f"expected a list, got {raw_obstacles!r}")
        obstacles = tuple(self.obstacle(o, f"obstacles[{i}]") for i, o in enumerate(raw_obstacles))
        name = top.get("name", "layout")
        if not isinstance(name, str):
            raise self.fail("name", f"expected a string, got {name!r}")
        layout = Layout(width, height, start, goal, obstacles, name=name)
        self.check_placement(layout)
        return layout

    def obstacle(self, value: Any, where: str) -> Obstacle:
        if not isinstance(value, Mapping):
            raise self.fail(where, f"expected a mapping, got {value!r}")
        if "type" not in value:
            raise self.fail(f"{where}.type", "missing")
        kind = value["type"]
        if kind not in _OBSTACLE_KEYS:
            raise self.fail(f"{where}.type", f"unknown type {kind!r}{suggest(str(kind), _OBSTACLE_KEYS)}; choose from {sorted(_OBSTACLE_KEYS)}")
        required = sorted(_OBSTACLE_KEYS[kind] - {"angle_deg"})
        self.mapping(value, where, _OBSTACLE_KEYS[kind], required)
        if kind == "circle":
            return Circle(self.point(value["center"], f"{where}.center"), self.number(value["radius"], f"{where}.radius", positive=True))
        if kind == "rectangle":
            size = self.point(value["size"], f"{where}.size")
            for i, s in enumerate(size):
                if s <= 0:
                    raise self.fail(f"{where}.size[{i}]", f"must be > 0, got {s!r}")
            return Rectangle(self.point(value["center"], f"{where}.center"), size, self.number(value.get("angle_deg", 0.0), f"{where}.angle_deg"))
        raw = value["vertices"]
        if isinstance(raw, (str, bytes)) or not isinstance(raw, Sequence):
            raise self.fail(f"{where}.vertices", f"expected a list of [x, y], got {raw!r}")
        vertices = np.array([self.point(v, f"{where}.vertices[{i}]") for i, v in enumerate(raw)])
        if len(vertices) < 3:
            raise self.fail(f"{where}.vertices", f"a polygon needs at least 3 vertices, got {len(vertices)}")
        polygon = shapely.Polygon(vertices)
        if not polygon.is_valid or polygon.area <= 1e-12:
            raise self.fail(f"{where}.vertices", f"polygon is self-intersecting or degenerate: {raw!r}")
        if not polygon_is_convex(vertices):
            raise self.fail(f"{where}.vertices", f"polygon is not convex (split it into convex pieces): {raw!r}")
        if not shapely.Polygon(vertices).exterior.is_ccw:
            vertices = vertices[::-1]
        return ConvexPolygon(tuple((float(x), float(y)) for x, y in vertices))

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
