"""Obstacle shapes, the UGV body and the exact clearance between them.

All lengths in metres, angles counter-clockwise from +x. Obstacles are circles or convex polygons
(rectangles are polygons with a centre, a size and a rotation); each knows its shapely geometry (used for
planning and feasibility) and its pymunk shape (used for motion, contacts and ray casts). The closed-form
geometry that runs every step (rays, contacts, the exact clearance) is in `ugv_gym.batch_geometry`.

The body is either the real robot's rectangle (`RobotBody`, the default) or a disc (`CircleBody`): the
paper's simulation (section 4) "assumed [the UGV] to be a circle", since a robot that turns in place sweeps
one. Both offer the same interface: `circumradius_m` (the disc swept when turning in place, which the
planner and the feasibility checks inflate by), `width_m` / `length_m`, `footprint` (exact shapely
description), `outline` (for drawing), `contour_point` (where a sensor mounted in a direction sits).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence, Union

import numpy as np
import shapely

# Polygons of circles for shapely-side planning; 32 segments per quarter keep the chord error of a 0.5 m
# circle below 0.1 mm, far under any safety margin used.
CIRCLE_QUAD_SEGMENTS = 32


@dataclass(frozen=True)
class Circle:
    """A disc obstacle: centre [m] and radius [m]."""

    center: tuple[float, float]
    radius: float

    kind = "circle"

    def to_shapely(self) -> shapely.Geometry:
        return shapely.Point(self.center).buffer(self.radius, quad_segs=CIRCLE_QUAD_SEGMENTS)

    def to_dict(self) -> dict:
        return {"type": "circle", "center": list(self.center), "radius": self.radius}


@dataclass(frozen=True)
class ConvexPolygon:
    """A convex polygon obstacle; `vertices` [m] are stored counter-clockwise."""

    vertices: tuple[tuple[float, float], ...]

    kind = "polygon"

    def to_shapely(self) -> shapely.Geometry:
        return shapely.Polygon(self.vertices)

    def to_dict(self) -> dict:
        return {"type": "polygon", "vertices": [list(v) for v in self.vertices]}


@dataclass(frozen=True)
class Rectangle:
    """A rotated rectangle obstacle: centre [m], size (length along its axis, width) [m], angle [deg]."""

    center: tuple[float, float]
    size: tuple[float, float]
    angle_deg: float = 0.0

    kind = "rectangle"

    @property
    def vertices(self) -> tuple[tuple[float, float], ...]:
        return tuple(map(tuple, rectangle_corners(self.center, self.size, math.radians(self.angle_deg))))

    def to_shapely(self) -> shapely.Geometry:
        return shapely.Polygon(self.vertices)

    def to_dict(self) -> dict:
        return {"type": "rectangle", "center": list(self.center), "size": list(self.size), "angle_deg": self.angle_deg}


Obstacle = Union[Circle, ConvexPolygon, Rectangle]


def core_and_radius(obstacle: Obstacle) -> tuple[shapely.Geometry, float]:
    """An exact shapely description of an obstacle as (core, radius): the obstacle is every point within
    `radius` of `core` (a circle is its centre point and radius, a polygon itself and 0). Distances
    between obstacles, or to an obstacle, are then exact without approximating circles by polygons."""
    if isinstance(obstacle, Circle):
        return shapely.Point(obstacle.center), obstacle.radius
    return shapely.Polygon(obstacle.vertices), 0.0


def rectangle_corners(center: Sequence[float], size: Sequence[float], angle_rad: float) -> np.ndarray:
    """Corners (4, 2) of a rectangle of `size` (length along the rotated x axis, width), counter-clockwise."""
    half_l, half_w = size[0] / 2.0, size[1] / 2.0
    local = np.array([[half_l, half_w], [-half_l, half_w], [-half_l, -half_w], [half_l, -half_w]])
    cos, sin = math.cos(angle_rad), math.sin(angle_rad)
    rotation = np.array([[cos, -sin], [sin, cos]])
    return local @ rotation.T + np.asarray(center, dtype=float)


def polygon_is_convex(vertices: np.ndarray) -> bool:
    """True when the closed polygon turns the same way at every vertex (no collinear-only degenerate)."""
    edges = np.roll(vertices, -1, axis=0) - vertices
    turns = np.cross(edges, np.roll(edges, -1, axis=0))
    return bool(np.all(turns > 1e-12) or np.all(turns < -1e-12))


@dataclass(frozen=True)
class RobotBody:
    """The paper's UGV body: a 280 mm x 260 mm rectangle, the 280 mm side along the heading.

    Attributes:
        length_m: body length along the heading [m].
        width_m: body width across the heading [m].
    """

    length_m: float = 0.28
    width_m: float = 0.26

    shape = "rectangle"

    @property
    def circumradius_m(self) -> float:
        """Radius of the circle the body sweeps when turning in place [m]."""
        return math.hypot(self.length_m, self.width_m) / 2.0

    def corners(self, x: float, y: float, heading: float) -> np.ndarray:
        """Body corners (4, 2) in the world frame at pose (x [m], y [m], heading [rad])."""
        return rectangle_corners((x, y), (self.length_m, self.width_m), heading)

    def outline(self, x: float, y: float, heading: float) -> np.ndarray:
        """The body contour as a polygon (k, 2) in the world frame at pose (x [m], y [m], heading [rad])."""
        return self.corners(x, y, heading)

    def footprint(self, x: float, y: float, heading: float) -> tuple[shapely.Geometry, float]:
        """The body at a pose as (core, radius), like `core_and_radius`: the rectangle itself and 0."""
        return shapely.Polygon(self.corners(x, y, heading)), 0.0

    def contour_point(self, angle_rad: float) -> tuple[float, float]:
        """Body-frame point [m] where a ray from the centre at `angle_rad` (CCW from the heading) leaves the body."""
        cos, sin = math.cos(angle_rad), math.sin(angle_rad)
        half_l, half_w = self.length_m / 2.0, self.width_m / 2.0
        scale = min(half_l / abs(cos) if abs(cos) > 1e-12 else math.inf, half_w / abs(sin) if abs(sin) > 1e-12 else math.inf)
        return cos * scale, sin * scale


#: The radius of the disc the paper's 280 x 260 mm rectangle sweeps turning in place [m] (0.191 m).
PAPER_BODY_CIRCUMRADIUS_M = RobotBody().circumradius_m


@dataclass(frozen=True)
class CircleBody:
    """A disc body: the paper's simulated UGV ("the UGV was assumed to be a circle", section 4).

    Attributes:
        radius_m: the disc's radius [m]; by default the circumradius of the 280 x 260 mm rectangle, the disc
            the real body sweeps turning in place, so a route safe for this disc is safe for the rectangle.
    """

    radius_m: float = PAPER_BODY_CIRCUMRADIUS_M

    shape = "circle"

    @property
    def circumradius_m(self) -> float:
        """The disc's radius [m]: turning in place sweeps nothing beyond it."""
        return self.radius_m

    @property
    def length_m(self) -> float:
        """Extent along the heading [m]: the diameter."""
        return 2.0 * self.radius_m

    @property
    def width_m(self) -> float:
        """Extent across the heading [m]: the diameter."""
        return 2.0 * self.radius_m

    def outline(self, x: float, y: float, heading: float, segments: int = 64) -> np.ndarray:
        """The contour as a regular polygon (segments, 2) inscribed in the disc, for drawing [m]."""
        angles = heading + np.arange(segments) * (2.0 * math.pi / segments)
        return np.column_stack([x + self.radius_m * np.cos(angles), y + self.radius_m * np.sin(angles)])

    def footprint(self, x: float, y: float, heading: float) -> tuple[shapely.Geometry, float]:
        """The body at a pose as (core, radius), like `core_and_radius`: its centre and its radius."""
        return shapely.Point(x, y), self.radius_m

    def contour_point(self, angle_rad: float) -> tuple[float, float]:
        """Body-frame point [m] on the circle in the direction `angle_rad` (CCW from the heading)."""
        return self.radius_m * math.cos(angle_rad), self.radius_m * math.sin(angle_rad)


Body = Union[RobotBody, CircleBody]
BODY_SHAPES = ("rectangle", "circle")
