"""The expert's route planner: the shortest collision-free route for the body's turning circle plus a margin.

The robot turns in place, so wherever it may turn it sweeps a disc of the body's circumradius (0.191 m for
the paper's 280 x 260 mm body). A route is safe when that disc stays `margin_m` (default 0.10 m, the
paper's boundary) away from every obstacle and wall, i.e. when the centre stays in the free space: the field
shrunk by `circumradius + margin`, minus every obstacle inflated by the same distance. The shortest route
through a polygonal free space is a polyline whose corners are convex vertices of the inflated obstacles,
which a visibility graph finds exactly.

Which library does what:

- shapely builds the free space on the real obstacle geometry: it unions overlapping inflated obstacles,
  merges obstacles that reach a wall into the boundary, and splits the result into connected components;
  the route is planned in the component that holds the start.
- The default search ("visibility-graph") is a visibility graph on that polygon: every pair of its
  vertices whose segment shapely's `covers` predicate (GEOS, robust) says lies in the free space is an
  edge, and scipy's Dijkstra finds the shortest route. It is exact by construction (a shortest route in a
  polygonal domain bends only at its vertices) and has no geometric special cases: touching rings, slivers
  and merged obstacles are just polygon vertices. Only pairs whose line is tangent at both vertices (both
  ring neighbours of each on one side) are tested, since a route that bends at a vertex it is not tangent
  to cuts the corner and is not shortest: the same routes, bit for bit (tested), with a fraction of the
  segment tests. Three points of each segment are tested first (point queries, far cheaper), which
  rejects most pairs before the whole segment is tested. The vertex graph is built once per component and
  margin (about 4 ms for a nine-obstacle field, with the free space; 9 ms without the tangency test); a
  replan only adds the edges of the start and the goal.
- extremitypathfinder (the `extremity` extra) is the alternative (`search="extremitypathfinder"`): a reduced visibility graph on
  the extremities and A*. It finds the same routes (the tests check both agree to 1e-9 m), but in pure
  Python (numba is not a dependency) its graph takes about 0.4 s per layout and each query about 10 ms,
  40x and 5x the shapely graph. That decides it: a dataset rolls the expert over hundreds of fields and
  DAgger replans at every state it labels, inside the 3-minute train-fnn budget. When extremitypathfinder
  raises, finds nothing where shapely says start and goal are connected, or returns a route that leaves
  the free space (it is not written for touching rings or slivers), the planner falls back to the shapely
  graph; `Plan.method` says which search produced a route.

Inflation is an outer approximation. Circles and polygon corners become polygons circumscribed about the
true rounded shape (the Minkowski sum with a regular `circle_segments`-gon whose edges touch the circle),
so every point of the polygonal free space keeps at least the margin; the cost is at most
`(circumradius + margin + radius) * (1 / cos(pi / circle_segments) - 1)` of extra clearance, at the
polygon's corners only (15 mm for the largest random circle, r = 0.45 m, with the default 16 segments;
its edges touch the true shape). `scenarios.free_space` is not reused for this reason: its
buffered circles are inscribed (chords cut inside the disc by a few millimetres), which is fine for a
feasibility test but would let a route that hugs a chord come closer than the margin.

Replanning from any pose (DAgger labels the states another controller visits):

- A start inside the inflated region (closer than the margin, or even overlapping an obstacle) is first
  moved to the nearest free point; the route then runs start -> that point -> goal and `Plan.free_start`
  records the point.
- When the margin leaves the goal unreachable (a narrow gap, a goal near a wall), the margin is lowered
  step by step down to 0 (the bare turning circle); `Plan.margin_m` records the margin used. Only when no
  margin works does `plan` raise `PlanningError`.
- Optionally (`min_margin_m < 0`) one last try goes below the turning circle, e.g. to
  `body_straight_margin_m(body)`: inflation by half the body width, where the body still fits driving
  straight. A controller that squeezed its body through a gap narrower than the turning circle can be in a
  pocket from which no turning-circle route leaves; labelling such states needs this, planning the
  expert's own runs does not.

All lengths in metres, world frame (origin lower-left, x right, y up).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import shapely
from shapely.geometry.polygon import orient
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from ugv_common.config import check_choice, check_positive, check_range
from ugv_common.optional import require
from ugv_gym.geometry import Body, Obstacle, RobotBody, core_and_radius
from ugv_gym.layout import Layout

DEFAULT_MARGIN_M = 0.10  # the paper's boundary, also the route margin of the random fields
DEFAULT_MARGIN_STEP_M = 0.02
DEFAULT_CIRCLE_SEGMENTS = 16
# A start projected onto the free space is placed this far inside it, so the search never starts exactly
# on a boundary (where "inside" is a matter of rounding).
_INTERIOR_NUDGE_M = 1e-6
# Segments are tested against the free space grown by this much: an edge along the boundary, or one that
# grazes a vertex, must not be rejected for a rounding error.
_COVER_TOLERANCE_M = 1e-7

# Points of a segment tested before the segment itself (fractions along it; `_Component._visible`).
_VISIBILITY_SAMPLES = (0.5, 0.25, 0.75)

METHOD_EXTREMITY = "extremitypathfinder"
METHOD_VISIBILITY_GRAPH = "visibility-graph"
SEARCHES = (METHOD_VISIBILITY_GRAPH, METHOD_EXTREMITY)


class PlanningError(ValueError):
    """No collision-free route exists for the body, even with the smallest margin allowed."""


@dataclass(frozen=True)
class Plan:
    """A planned route.

    Attributes:
        waypoints: (n, 2) route corners [m], from the query position to the goal (n >= 2).
        length_m: length of the polyline [m].
        margin_m: clearance [m] the route keeps beyond the circumradius (lower than asked when the asked
            margin left the goal unreachable; negative only with `RoutePlanner(min_margin_m < 0)`).
        free_start: the nearest free point [m] the route went through first when the query position lay
            inside the inflated region, else None.
        method: the search that produced the route, "visibility-graph" or "extremitypathfinder".
    """

    waypoints: np.ndarray
    length_m: float
    margin_m: float
    free_start: tuple[float, float] | None
    method: str

    def length_to_goal_disc_m(self, goal_radius_m: float) -> float:
        """Length [m] of the route up to where it first comes within `goal_radius_m` of the goal.

        When the goal disc lies in the free space this is exactly the shortest distance to the disc (any
        point of the disc is at most the radius from the goal, in a straight free line), i.e. what a run
        that ends on entering the disc has to travel at least.
        """
        if goal_radius_m < 0:
            raise ValueError(f"goal_radius_m: must be >= 0, got {goal_radius_m!r}")
        goal = self.waypoints[-1]
        travelled = 0.0
        for a, b in zip(self.waypoints[:-1], self.waypoints[1:]):
            # Smallest t in [0, 1] with |a + t (b - a) - goal| <= r: the lower root of a quadratic.
            direction, offset = b - a, a - goal
            qa, qb, qc = direction @ direction, 2.0 * direction @ offset, offset @ offset - goal_radius_m**2
            segment = math.sqrt(qa)
            if qc <= 0.0:
                return travelled
            discriminant = qb * qb - 4.0 * qa * qc
            if qa > 0.0 and discriminant >= 0.0:
                t = (-qb - math.sqrt(discriminant)) / (2.0 * qa)
                if 0.0 <= t <= 1.0:
                    return travelled + t * segment
            travelled += segment
        return travelled


def inflate_obstacle(obstacle: Obstacle, inflation_m: float, circle_segments: int = DEFAULT_CIRCLE_SEGMENTS) -> shapely.Polygon:
    """A convex polygon that contains every point within `inflation_m` [m] of the obstacle.

    The obstacle is its core grown by a radius (`geometry.core_and_radius`: a circle's centre, a polygon
    itself with 0), so the exact inflated shape is the core grown by `radius + inflation_m`. That shape is
    replaced by the Minkowski sum of the (convex) core with a regular polygon circumscribed about a circle
    of that radius: its edges touch the circle, so the result is never smaller than the exact shape.
    """
    check_positive("inflation_m", inflation_m, allow_zero=True)
    check_circle_segments(circle_segments)
    core, radius = core_and_radius(obstacle)
    grow = radius + inflation_m
    if grow == 0:
        return core  # a polygon that is not inflated at all
    angles = (np.arange(circle_segments) + 0.5) * (2 * math.pi / circle_segments)
    offsets = np.column_stack([np.cos(angles), np.sin(angles)]) * (grow / math.cos(math.pi / circle_segments))
    corners = (shapely.get_coordinates(core)[:, None, :] + offsets[None, :, :]).reshape(-1, 2)
    return shapely.convex_hull(shapely.multipoints(corners))


def check_circle_segments(circle_segments: int) -> None:
    """Raise ValueError unless `circle_segments` is an integer >= 3."""
    if isinstance(circle_segments, bool) or not isinstance(circle_segments, (int, np.integer)) or circle_segments < 3:
        raise ValueError(f"circle_segments: must be an integer >= 3, got {circle_segments!r}")


def outer_free_space(layout: Layout, inflation_m: float, circle_segments: int = DEFAULT_CIRCLE_SEGMENTS) -> shapely.Geometry:
    """Centre positions [m] where a disc of radius `inflation_m` is clear of every obstacle and wall,
    with the obstacles inflated by `inflate_obstacle` (so the polygon errs on the safe side).

    Returns an empty geometry when the shrunk field vanishes.
    """
    if 2 * inflation_m >= min(layout.width, layout.height):
        return shapely.Polygon()
    inner = shapely.box(inflation_m, inflation_m, layout.width - inflation_m, layout.height - inflation_m)
    if not layout.obstacles:
        return inner
    inflated = [inflate_obstacle(o, inflation_m, circle_segments) for o in layout.obstacles]
    return inner.difference(shapely.union_all(inflated))


def body_straight_margin_m(body: Body) -> float:
    """The (negative) margin [m] at which the inflation is half the body width: the narrowest gap the body
    passes driving straight, though it cannot turn there."""
    return body.width_m / 2.0 - body.circumradius_m


class _Component:
    """One connected piece of the free space, with its searches built lazily and kept."""

    def __init__(self, polygon: shapely.Polygon):
        # extremitypathfinder wants the boundary counter-clockwise and the holes clockwise, without
        # repeated vertices.
        self.polygon = orient(shapely.remove_repeated_points(polygon, 1e-12), sign=1.0)
        self.cover = self.polygon.buffer(_COVER_TOLERANCE_M, quad_segs=1)
        shapely.prepare(self.polygon)
        shapely.prepare(self.cover)
        self._interior: shapely.Geometry | None = None
        self._extremity_env = None  # an extremitypathfinder.PolygonEnvironment, built on first use
        self._extremity_error: str | None = None
        self._visibility: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None

    def rings(self) -> list[np.ndarray]:
        """Exterior then hole coordinates, each (k, 2) without the closing point."""
        return [shapely.get_coordinates(r)[:-1] for r in (self.polygon.exterior, *self.polygon.interiors)]

    def nearest_interior_point(self, point: shapely.Point) -> tuple[float, float]:
        """The free point nearest to `point`, strictly inside the component."""
        if self._interior is None:
            shrunk = self.polygon.buffer(-_INTERIOR_NUDGE_M, quad_segs=1)
            self._interior = shrunk if not shrunk.is_empty else self.polygon
        # shortest_line runs from its first argument, so its first point lies in the component.
        x, y = shapely.get_coordinates(shapely.shortest_line(self._interior, point))[0]
        return float(x), float(y)

    def covers_route(self, waypoints: np.ndarray) -> bool:
        return bool(self.cover.covers(shapely.LineString(waypoints)))

    # -- extremitypathfinder ------------------------------------------------------------------------
    def extremity_route(self, start: tuple[float, float], goal: tuple[float, float]) -> np.ndarray | None:
        """Route from extremitypathfinder, or None when it fails or returns something unusable."""
        if self._extremity_error is None and self._extremity_env is None:
            try:
                rings = self.rings()
                environment = require("extremitypathfinder", "extremity", 'search="extremitypathfinder"').PolygonEnvironment()
                environment.store(rings[0], rings[1:], validate=False)
                self._extremity_env = environment
            # A third-party numeric library may fail in ways it does not document (index errors,
            # singular matrices, assertion errors on degenerate rings); any failure means "use the fallback".
            except Exception as err:  # noqa: BLE001
                self._extremity_error = f"{type(err).__name__}: {err}"
        if self._extremity_env is None:
            return None
        try:
            path, _ = self._extremity_env.find_shortest_path(start, goal, verify=False)
        except Exception:  # noqa: BLE001  (same reason as above)
            return None
        if len(path) < 2:
            return None
        waypoints = np.asarray(path, dtype=float)
        if not (np.allclose(waypoints[0], start) and np.allclose(waypoints[-1], goal) and self.covers_route(waypoints)):
            return None
        return waypoints

    # -- the default search: full visibility graph ---------------------------------------------------
    def visibility_route(self, start: tuple[float, float], goal: tuple[float, float]) -> np.ndarray | None:
        """Shortest route on the full visibility graph of the component's vertices (shapely + Dijkstra),
        or None when the goal is not reachable. The vertex-to-vertex edges are computed on first use and
        kept; each query adds only the start's and the goal's edges."""
        if self._visibility is None:
            rings = self.rings()
            vertices = np.vstack(rings)
            # Each vertex's neighbours along its ring, for the tangency test.
            before = np.vstack([np.roll(ring, 1, axis=0) for ring in rings])
            after = np.vstack([np.roll(ring, -1, axis=0) for ring in rings])
            i, j = np.triu_indices(len(vertices), 1)
            tangent = _tangent(vertices[i], vertices[j], before[i], after[i]) & _tangent(vertices[j], vertices[i], before[j], after[j])
            i, j = i[tangent], j[tangent]
            visible = self._visible(vertices[i], vertices[j])
            self._visibility = (vertices, before, after, i[visible], j[visible],
                                np.linalg.norm(vertices[i[visible]] - vertices[j[visible]], axis=1))
        vertices, before, after, edge_i, edge_j, edge_w = self._visibility
        count = len(vertices)
        ends = np.array([start, goal], dtype=float)
        nodes = np.vstack([vertices, ends])
        # Edges from the start and the goal to every vertex they are tangent at, and between the two.
        to_vertex = [np.flatnonzero(_tangent(vertices, np.broadcast_to(end, vertices.shape), before, after)) for end in ends]
        src = np.concatenate([np.full(len(to_vertex[0]), count), np.full(len(to_vertex[1]), count + 1), [count]])
        dst = np.concatenate([*to_vertex, [count + 1]])
        visible = self._visible(nodes[src], nodes[dst])
        src, dst = src[visible], dst[visible]
        rows = np.concatenate([edge_i, src])
        cols = np.concatenate([edge_j, dst])
        weights = np.concatenate([edge_w, np.linalg.norm(nodes[src] - nodes[dst], axis=1)])
        # Zero-length edges (a query point on a vertex) would vanish from a sparse matrix; keep them tiny.
        weights = np.maximum(weights, 1e-15)
        graph = coo_matrix((weights, (rows, cols)), shape=(count + 2, count + 2)).tocsr()
        distances, predecessors = dijkstra(graph, directed=False, indices=count, return_predecessors=True)
        if not math.isfinite(distances[count + 1]):
            return None
        order = [count + 1]
        while order[-1] != count:
            order.append(int(predecessors[order[-1]]))
        return nodes[order[::-1]]

    def _visible(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(k,) whether each segment a -> b lies in the free space. A segment with a point outside it does
        not, so a few of its points are tested first (cheap point queries on the prepared polygon), and only the segments whose
        points all lie inside are tested whole: the same answer as testing every segment whole, faster."""
        inside = np.ones(len(a), dtype=bool)
        for t in _VISIBILITY_SAMPLES:  # a point intersects a polygon exactly where the polygon covers it
            candidates = np.flatnonzero(inside)
            xy = a[candidates] + t * (b[candidates] - a[candidates])
            inside[candidates] = shapely.intersects_xy(self.cover, xy[:, 0], xy[:, 1])
        candidates = np.flatnonzero(inside)
        inside[candidates] = shapely.covers(self.cover, shapely.linestrings(np.stack([a[candidates], b[candidates]], axis=1)))
        return inside


def _tangent(vertex: np.ndarray, other: np.ndarray, before: np.ndarray, after: np.ndarray) -> np.ndarray:
    """(k,) whether the line from each `vertex` to `other` leaves the vertex's two ring neighbours `before` and
    `after` on one side (or on the line). A shortest route bends only around a vertex it is tangent to (it
    would cut the corner otherwise), so only such edges can be on one; the others need no visibility test."""
    direction = other - vertex
    side_before = direction[:, 0] * (before[:, 1] - vertex[:, 1]) - direction[:, 1] * (before[:, 0] - vertex[:, 0])
    side_after = direction[:, 0] * (after[:, 1] - vertex[:, 1]) - direction[:, 1] * (after[:, 0] - vertex[:, 0])
    return side_before * side_after >= 0.0


# Fields whose free space (and graph, some 40 kB each) is kept: more than `ugv-benchmark --full`'s 200 random
# fields, whose SPL references are all planned (at the first controller's job) before the expert's job plans
# on the same fields; with fewer kept, the expert rebuilt every graph.
FREE_SPACE_CACHE_SIZE = 512


@functools.lru_cache(maxsize=FREE_SPACE_CACHE_SIZE)
def _free_components(layout: Layout, inflation_m: float, circle_segments: int) -> list[_Component]:
    """The free space's connected components (with their searches, built on first use), shared by every planner
    of the same layout and inflation in this process: the benchmark's SPL reference and the expert plan on the
    same field."""
    space = outer_free_space(layout, inflation_m, circle_segments)
    return [_Component(p) for p in shapely.get_parts(space) if p.area > 0]


def _polyline_length(waypoints: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(waypoints, axis=0), axis=1).sum())


class RoutePlanner:
    """Plans shortest safe routes on one layout; the free space and its searches are built once per margin
    and kept, so replanning from many poses (pure pursuit, DAgger labels) costs one query each.

    Args:
        layout: the field, obstacles and goal.
        body: the robot body (default: the paper's UGV); its circumradius is the base inflation.
        margin_m: clearance [m] a route keeps beyond the circumradius when it can.
        margin_step_m: how much the margin is lowered at a time [m] when the goal is unreachable with it.
        circle_segments: edges of the polygon that stands for a circle (and a polygon's rounded corners).
        min_margin_m: the last margin tried [m]: 0 (the bare turning circle, default) or a negative value
            down to -circumradius, tried once after 0 (see `body_straight_margin_m`).
        search: "visibility-graph" (default: shapely + scipy, see the module docstring) or
            "extremitypathfinder" (falls back to the visibility graph when it fails).

    Raises:
        ValueError: a negative margin, a non-positive step, fewer than 3 circle segments, or a
            `min_margin_m` outside [-circumradius, 0], or an unknown `search`.
    """

    def __init__(self, layout: Layout, body: Body | None = None, margin_m: float = DEFAULT_MARGIN_M,
                 margin_step_m: float = DEFAULT_MARGIN_STEP_M, circle_segments: int = DEFAULT_CIRCLE_SEGMENTS,
                 min_margin_m: float = 0.0, search: str = METHOD_VISIBILITY_GRAPH):
        check_positive("margin_m", margin_m, allow_zero=True)
        check_positive("margin_step_m", margin_step_m)
        check_circle_segments(circle_segments)
        body = body or RobotBody()
        check_range("min_margin_m", min_margin_m, -body.circumradius_m, 0.0)
        check_choice("search", search, SEARCHES)
        if search == METHOD_EXTREMITY:
            require("extremitypathfinder", "extremity", f"search={search!r}")  # now, not at the first route
        self.search = search
        self.layout = layout
        self.body = body
        self.margin_m = float(margin_m)
        self.circle_segments = int(circle_segments)
        # Even steps from the asked margin down to 0 (linspace, so 0 is hit exactly).
        steps = max(1, math.ceil(self.margin_m / margin_step_m - 1e-9)) if self.margin_m > 0 else 0
        # Rounded so that the margins read as typed (0.06, not 0.060000000000000005) in plans and errors.
        margins = [round(float(m), 12) for m in np.linspace(self.margin_m, 0.0, steps + 1)]
        if min_margin_m < 0:
            margins.append(float(min_margin_m))
        self.margins: tuple[float, ...] = tuple(margins)
        self.min_margin_m = float(min_margin_m)
        self._components: dict[float, list[_Component]] = {}

    def __repr__(self) -> str:
        return (f"RoutePlanner(layout={self.layout.name!r}, margins_m={list(self.margins)}, "
                f"circumradius_m={self.body.circumradius_m:.3f}, circle_segments={self.circle_segments}, search={self.search!r})")

    def free_space(self, margin_m: float) -> list[shapely.Polygon]:
        """Connected components of the free space for `margin_m` [m] (built once, then cached)."""
        return [c.polygon for c in self._components_at(margin_m)]

    def _components_at(self, margin_m: float) -> list[_Component]:
        if margin_m not in self._components:
            self._components[margin_m] = _free_components(self.layout, self.body.circumradius_m + margin_m, self.circle_segments)
        return self._components[margin_m]

    def plan(self, start_xy: Sequence[float] | None = None) -> Plan:
        """The shortest safe route from `start_xy` [m] (default: the layout's start) to the goal.

        Tries the margins in `self.margins` from the largest down; at each, the route is planned in the
        free-space component that contains the start (or, for a start inside the inflated region, the
        component nearest to it, entered at its nearest point).

        Raises:
            PlanningError: the goal is unreachable from the start even with the smallest margin.
        """
        if start_xy is None:
            start_xy = (self.layout.start.x, self.layout.start.y)
        start = (float(start_xy[0]), float(start_xy[1]))
        if not all(math.isfinite(v) for v in start):
            raise ValueError(f"start_xy: must be finite, got {start_xy!r}")
        goal = (float(self.layout.goal[0]), float(self.layout.goal[1]))
        start_point, goal_point = shapely.Point(start), shapely.Point(goal)
        for margin in self.margins:
            components = self._components_at(margin)
            if not components:
                continue
            inside = [c for c in components if c.polygon.covers(start_point)]
            if inside:
                component, entry, free_start = inside[0], start, None
            else:
                component = min(components, key=lambda c: c.polygon.distance(start_point))
                entry = free_start = component.nearest_interior_point(start_point)
            if not component.polygon.covers(goal_point):
                continue
            route = component.extremity_route(entry, goal) if self.search == METHOD_EXTREMITY else None
            method = METHOD_EXTREMITY if route is not None else METHOD_VISIBILITY_GRAPH
            if route is None:
                route = component.visibility_route(entry, goal)
            if route is None:
                continue
            if free_start is not None:
                route = np.vstack([np.asarray(start)[None, :], route])
            return Plan(route, _polyline_length(route), margin, free_start, method)
        raise PlanningError(
            f"{self.layout.name}: no route from ({start[0]:.3f}, {start[1]:.3f}) to the goal ({goal[0]:.3f}, {goal[1]:.3f}) "
            f"keeps the body's turning circle (radius {self.body.circumradius_m:.3f} m) clear, with any margin from "
            f"{self.margin_m:.3f} m down to {self.min_margin_m:.3f} m (obstacles or walls close every way)"
        )


def shortest_path_length(layout: Layout, body: Body | None = None, margin_m: float = DEFAULT_MARGIN_M,
                         goal_radius_m: float = 0.0) -> float:
    """Length [m] of the shortest safe route from the layout's start: the reference length of SPL.

    Args:
        layout: the scenario.
        body: the robot body (default: the paper's UGV).
        margin_m: clearance beyond the circumradius [m]; lowered as in `RoutePlanner.plan` if needed.
        goal_radius_m: measure to the disc of this radius around the goal [m] (the env's `goal_radius_m`
            ends a run there), instead of to the goal point (0).

    Raises:
        PlanningError: no route exists.
    """
    return RoutePlanner(layout, body, margin_m).plan().length_to_goal_disc_m(goal_radius_m)
