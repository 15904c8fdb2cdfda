"""Closed-form geometry over padded arrays of obstacles, for many robots at once: rays, overlap, clearance.

The vector env (`ugv_gym.vector_env`) needs what pymunk answers for the single env (ray casts with hit
normals, "does the body overlap anything") for N robots per call, and both envs need the exact clearance of
the body. Everything here is compiled with numba: the loops are short and branchy (a ray meets a handful of
obstacles, a contact test stops at the first overlap), which numpy can only express by computing every
pair and masking, several times the work (see `scripts/bench_env.py --kernels`).

Shapes, one robot's scene (`ObstacleArrays`): every obstacle is a convex polygon or a circle.

- `polygons` (P, V, 2) [m]: vertices counter-clockwise, padded by repeating the last vertex; `sizes` (P,)
  the vertex count (0: an unused slot). The four field walls come first, as two-vertex polygons (a
  segment is a degenerate convex polygon: its two "edges" face both ways), so rays, contacts and clearance
  treat walls and obstacles alike.
- `circles` (C, 3): centre x, y and radius [m]; radius < 0 marks an unused slot.
- `bounds` (P + C, 3): a bounding circle per obstacle (centre, radius), polygons first, for culling.

A batch stacks N scenes along a leading axis (`stack_scenes`), padded to the largest counts.

The body is a convex polygon in its own frame (`body_vertices` (B, 2), counter-clockwise; the paper's
280 x 260 mm rectangle) or, with `body_radius_m` > 0, a circle of that radius (B = 0).

Conventions follow pymunk where the single env relies on it: a ray starting inside an obstacle hits it at
distance 0; touching counts as overlapping (pymunk reports a contact at distance <= 0); the hit normal
points out of the surface, toward the ray's origin for a wall.
"""

from __future__ import annotations

import functools
import math
from collections import OrderedDict
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from numba import njit

from ugv_gym.geometry import Body, Circle
from ugv_gym.layout import Layout

_CACHE = True  # compiled kernels are cached next to this file (numba's on-disk cache)
_SLOT0 = np.zeros(1, dtype=np.int64)


# -- scenes as arrays --------------------------------------------------------------------------------------
def _outward_normals(vertices: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """Outward unit normal of each edge v_i -> v_i+1 of a counter-clockwise polygon (both faces of a segment)."""
    normals = []
    for (ax, ay), (bx, by) in zip(vertices, vertices[1:] + vertices[:1]):
        length = math.hypot(bx - ax, by - ay)
        normals.append(((by - ay) / length, -(bx - ax) / length) if length > 0.0 else (0.0, 0.0))
    return normals


@dataclass
class ObstacleArrays:
    """One scene's walls and obstacles as arrays (see the module docstring for the layout); a `SceneBatch`
    holds the same arrays for N scenes, with a leading robot axis.

    Attributes:
        polygons: (P, V, 2) vertices [m].
        normals: (P, V, 2) outward unit normal of each edge (vertex i to i + 1).
        sizes: (P,) vertex counts.
        circles: (C, 3) centre and radius [m].
        bounds: (P + C, 3) bounding circles [m].
    """

    polygons: np.ndarray
    normals: np.ndarray
    sizes: np.ndarray
    circles: np.ndarray
    bounds: np.ndarray

    @classmethod
    def from_layout(cls, layout: Layout) -> "ObstacleArrays":
        """The arrays of a layout (cached per layout: fixed scenarios are converted once; read-only)."""
        # By identity first: hashing a frozen layout walks all its obstacles, at every reset of a robot.
        kept = _SCENES_BY_ID.get(id(layout))
        if kept is not None and kept[0] is layout:
            return kept[1]
        arrays = _scene_arrays(layout)
        _SCENES_BY_ID[id(layout)] = (layout, arrays)  # the layout is kept, so its id is not reused meanwhile
        while len(_SCENES_BY_ID) > _SCENE_CACHE_SIZE:
            _SCENES_BY_ID.popitem(last=False)
        return arrays

    @property
    def arrays(self) -> tuple[np.ndarray, ...]:
        """(polygons, normals, sizes, circles, bounds), the order the kernels take them in."""
        return self.polygons, self.normals, self.sizes, self.circles, self.bounds


_SCENE_CACHE_SIZE = 1024
_SCENES_BY_ID: OrderedDict[int, tuple[Layout, ObstacleArrays]] = OrderedDict()


@functools.lru_cache(maxsize=_SCENE_CACHE_SIZE)
def _scene_arrays(layout: Layout) -> ObstacleArrays:
    w, h = float(layout.width), float(layout.height)
    # The walls as segments, like the pymunk world's; a segment's vertex order does not matter.
    shapes = [[(0.0, 0.0), (w, 0.0)], [(w, 0.0), (w, h)], [(w, h), (0.0, h)], [(0.0, h), (0.0, 0.0)]]
    circles = []
    for i, obstacle in enumerate(layout.obstacles):
        if isinstance(obstacle, Circle):
            circles.append((float(obstacle.center[0]), float(obstacle.center[1]), float(obstacle.radius)))
        elif hasattr(obstacle, "vertices"):
            shapes.append([(float(x), float(y)) for x, y in obstacle.vertices])
        else:
            raise ValueError(f"{layout.name}: obstacles[{i}]: the closed-form geometry takes circles and convex polygons, "
                             f"not {type(obstacle).__name__}")
    width = max(len(shape) for shape in shapes)
    polygons, normals, bounds = [], [], []
    for shape in shapes:
        padding = width - len(shape)
        polygons.append(shape + [shape[-1]] * padding)
        normals.append(_outward_normals(shape) + [(0.0, 0.0)] * padding)
        cx = sum(x for x, _ in shape) / len(shape)
        cy = sum(y for _, y in shape) / len(shape)
        bounds.append((cx, cy, max(math.hypot(x - cx, y - cy) for x, y in shape)))
    arrays = ObstacleArrays(np.array(polygons), np.array(normals), np.array([len(s) for s in shapes], dtype=np.int64),
                            np.array(circles, dtype=float).reshape(-1, 3), np.array(bounds + circles, dtype=float).reshape(-1, 3))
    for array in (arrays.polygons, arrays.normals, arrays.sizes, arrays.circles, arrays.bounds):
        array.flags.writeable = False
    return arrays


class SceneBatch(ObstacleArrays):
    """N scenes padded to common sizes, the `ObstacleArrays` with a leading robot axis: `polygons` and
    `normals` (N, P, V, 2), `sizes` (N, P), `circles` (N, C, 3), `bounds` (N, P + C, 3). Slots are replaced
    in place with `set`; the arrays grow when a scene needs more room."""

    @classmethod
    def empty(cls, count: int) -> "SceneBatch":
        return cls(np.zeros((count, 4, 2, 2)), np.zeros((count, 4, 2, 2)), np.zeros((count, 4), dtype=np.int64),
                   np.zeros((count, 0, 3)), np.zeros((count, 4, 3)))

    def set(self, index: int, scene: ObstacleArrays) -> None:
        """Put `scene` in slot `index` (growing the padding if needed)."""
        p, v = scene.polygons.shape[:2]
        c = len(scene.circles)
        self._grow(p, v, c)
        self.polygons[index, :p, :v] = scene.polygons
        self.polygons[index, :p, v:] = scene.polygons[:, -1:]
        self.normals[index, :p, :v] = scene.normals
        self.normals[index, :p, v:] = 0.0
        self.sizes[index] = 0
        self.sizes[index, :p] = scene.sizes
        self.circles[index] = (0.0, 0.0, -1.0)
        self.circles[index, :c] = scene.circles
        self.bounds[index] = (0.0, 0.0, -1.0)
        self.bounds[index, :p] = scene.bounds[:p]
        self.bounds[index, self.polygons.shape[1]:self.polygons.shape[1] + c] = scene.bounds[p:]

    def _grow(self, p: int, v: int, c: int) -> None:
        n, old_p, old_v = self.polygons.shape[:3]
        old_c = self.circles.shape[1]
        if p <= old_p and v <= old_v and c <= old_c:
            return
        new_p, new_v, new_c = max(p, old_p), max(v, old_v), max(c, old_c)
        polygons = np.zeros((n, new_p, new_v, 2))
        polygons[:, :old_p, :old_v] = self.polygons
        polygons[:, :old_p, old_v:] = self.polygons[:, :, -1:]
        normals = np.zeros((n, new_p, new_v, 2))
        normals[:, :old_p, :old_v] = self.normals
        sizes = np.zeros((n, new_p), dtype=np.int64)
        sizes[:, :old_p] = self.sizes
        circles = np.zeros((n, new_c, 3))
        circles[:, :, 2] = -1.0
        circles[:, :old_c] = self.circles
        bounds = np.zeros((n, new_p + new_c, 3))
        bounds[:, :, 2] = -1.0
        bounds[:, :old_p] = self.bounds[:, :old_p]
        bounds[:, new_p:new_p + old_c] = self.bounds[:, old_p:]
        self.polygons, self.normals, self.sizes, self.circles, self.bounds = polygons, normals, sizes, circles, bounds


def stack_scenes(scenes: Sequence[ObstacleArrays]) -> SceneBatch:
    """A SceneBatch holding `scenes` in order."""
    batch = SceneBatch.empty(len(scenes))
    for i, scene in enumerate(scenes):
        batch.set(i, scene)
    return batch


def body_arrays(body: Body) -> tuple[np.ndarray, float]:
    """The body for the kernels: (vertices (B, 2) [m] counter-clockwise in the body frame, radius [m]).

    The rectangle is its four corners, the length along the heading (x), and radius 0; the disc
    (`CircleBody`) is no vertices, (0, 2), and its radius."""
    if body.shape == "circle":
        return np.zeros((0, 2)), float(body.radius_m)
    half_l, half_w = body.length_m / 2.0, body.width_m / 2.0
    return np.array([[half_l, -half_w], [half_l, half_w], [-half_l, half_w], [-half_l, -half_w]]), 0.0


def body_normals(body_vertices: np.ndarray) -> np.ndarray:
    """Outward unit edge normals (B, 2) of the body polygon in its own frame ((0, 2) for a circle)."""
    return np.array(_outward_normals([tuple(v) for v in body_vertices.tolist()]), dtype=float).reshape(-1, 2)


class ClearanceField:
    """Exact distance from the body to one scene's obstacles and walls (the single env's `info["clearance_m"]`;
    the vector env calls `body_clearance` on all its robots at once). All lengths in metres.

    Args:
        layout: the scene.
        body: the robot body.
    """

    def __init__(self, layout: Layout, body: Body):
        self.scene = stack_scenes([ObstacleArrays.from_layout(layout)])
        self.body_vertices, self.body_radius = body_arrays(body)
        self.body_normals = body_normals(self.body_vertices)
        self._pose = np.empty((1, 3))
        self._out = np.empty(1)

    def distance(self, x: float, y: float, heading: float) -> float:
        """Minimum distance [m] from the body contour at the pose to any obstacle or wall (see `body_clearance`)."""
        self._pose[0] = x, y, heading
        scene = self.scene
        body_clearance(_SLOT0, self._pose, self.body_vertices, self.body_normals, self.body_radius, *scene.arrays, self._out)
        return float(self._out[0])


# -- primitives --------------------------------------------------------------------------------------------
@njit(cache=_CACHE)
def _point_segment_distance_sq(px, py, ax, ay, bx, by):
    """Squared distance [m^2] from a point to a segment (squares: one square root per query, not per edge)."""
    dx, dy = bx - ax, by - ay
    rx, ry = px - ax, py - ay
    length_sq = dx * dx + dy * dy
    t = (rx * dx + ry * dy) / length_sq if length_sq > 0.0 else 0.0
    t = min(max(t, 0.0), 1.0)
    ex, ey = rx - t * dx, ry - t * dy
    return ex * ex + ey * ey


@njit(cache=_CACHE)
def _point_polygon_distance_sq(px, py, vertices, normals, size):
    """Squared distance [m^2] from a point to a convex polygon (counter-clockwise, outward edge normals); 0
    inside or on it."""
    inside = size >= 3
    best = np.inf
    for i in range(size):
        ax, ay = vertices[i, 0], vertices[i, 1]
        following = i + 1 if i + 1 < size else 0
        if (px - ax) * normals[i, 0] + (py - ay) * normals[i, 1] > 0.0:
            inside = False
        best = min(best, _point_segment_distance_sq(px, py, ax, ay, vertices[following, 0], vertices[following, 1]))
    return 0.0 if inside else best


@njit(cache=_CACHE)
def _point_polygon_distance(px, py, vertices, normals, size):
    """Distance [m] from a point to a convex polygon; 0 inside or on it."""
    return math.sqrt(_point_polygon_distance_sq(px, py, vertices, normals, size))


@njit(cache=_CACHE)
def _axis_gap(a, a_normals, a_size, b, b_size):
    """The largest gap between convex polygons a and b along a's edge normals (> 0: an edge of a separates
    them by that much; it is a lower bound on their distance)."""
    best = -np.inf
    for i in range(a_size):
        nx, ny = a_normals[i, 0], a_normals[i, 1]
        if nx == 0.0 and ny == 0.0:
            continue
        ax, ay = a[i, 0], a[i, 1]
        gap = np.inf
        for k in range(b_size):
            gap = min(gap, (b[k, 0] - ax) * nx + (b[k, 1] - ay) * ny)
        best = max(best, gap)
    return best


@njit(cache=_CACHE)
def _transform(body_vertices, body_normals, x, y, heading, out, out_normals):
    """Body-frame vertices and edge normals -> world frame at the pose (pymunk's rigid transform)."""
    c, s = math.cos(heading), math.sin(heading)
    for i in range(body_vertices.shape[0]):
        vx, vy = body_vertices[i, 0], body_vertices[i, 1]
        out[i, 0] = c * vx - s * vy + x
        out[i, 1] = s * vx + c * vy + y
        nx, ny = body_normals[i, 0], body_normals[i, 1]
        out_normals[i, 0] = c * nx - s * ny
        out_normals[i, 1] = s * nx + c * ny


@njit(cache=_CACHE)
def _gap(world_body, world_normals, body_radius, x, y, polygons, normals, sizes, circles, index):
    """A lower bound on the distance [m] from the body (world-frame vertices and normals, or a circle at
    (x, y)) to obstacle `index` (polygons first, then circles); <= 0 exactly when they overlap or touch.
    Separating axes for two polygons (the gap along the best edge normal), the exact distance otherwise."""
    n_polygons = polygons.shape[0]
    if index < n_polygons:
        size = sizes[index]
        if body_radius > 0.0:
            return _point_polygon_distance(x, y, polygons[index], normals[index], size) - body_radius
        b_size = world_body.shape[0]
        return max(_axis_gap(world_body, world_normals, b_size, polygons[index], size),
                   _axis_gap(polygons[index], normals[index], size, world_body, b_size))
    cx, cy, r = circles[index - n_polygons, 0], circles[index - n_polygons, 1], circles[index - n_polygons, 2]
    if body_radius > 0.0:
        return math.sqrt((cx - x) ** 2 + (cy - y) ** 2) - r - body_radius
    return _point_polygon_distance(cx, cy, world_body, world_normals, world_body.shape[0]) - r


@njit(cache=_CACHE)
def _candidates(bounds, n_polygons, sizes, circles, x, y, reach, out):
    """Indices of the obstacles whose bounding circle comes within `reach` of (x, y); returns the count."""
    count = 0
    for i in range(bounds.shape[0]):
        r = bounds[i, 2]
        if i < n_polygons:
            if sizes[i] == 0:
                continue
        elif circles[i - n_polygons, 2] < 0.0:
            continue
        dx, dy = bounds[i, 0] - x, bounds[i, 1] - y
        if math.sqrt(dx * dx + dy * dy) - r <= reach:
            out[count] = i
            count += 1
    return count


@njit(cache=_CACHE)
def _scratch(body_vertices, bounds):
    """A kernel's work arrays: the body's world-frame vertices and normals, and room for candidate obstacles."""
    size = max(body_vertices.shape[0], 1)
    return np.empty((size, 2)), np.empty((size, 2)), np.empty(bounds.shape[1], dtype=np.int64)


@njit(cache=_CACHE)
def _circumradius(body_vertices, body_radius):
    radius = body_radius
    for i in range(body_vertices.shape[0]):
        radius = max(radius, math.hypot(body_vertices[i, 0], body_vertices[i, 1]))
    return radius


# -- kernels -----------------------------------------------------------------------------------------------
@njit(cache=_CACHE)
def cast_rays(robots, origins, directions, max_range_m, polygons, normals, sizes, circles, bounds, distances, hit_normals):
    """First hit of every ray, like pymunk's `segment_query_first` on the same shapes.

    Args:
        robots: (M,) the scenes (slots of the batch) the rays are cast in.
        origins, directions: (M, R, 2) ray starts [m] and unit directions, world frame.
        max_range_m: ray length [m].
        polygons, normals, sizes, circles, bounds: the scenes (`SceneBatch.arrays`).
        distances: (M, R) out: distance to the first hit [m], `max_range_m` where nothing is hit.
        hit_normals: (M, R, 2) out: surface normal at the hit (zeros where nothing is hit).
    """
    n_rays = origins.shape[1]
    n_polygons = polygons.shape[1]
    for j in range(robots.shape[0]):
        n = robots[j]
        for r in range(n_rays):
            ox, oy = origins[j, r, 0], origins[j, r, 1]
            dx, dy = directions[j, r, 0], directions[j, r, 1]
            best, best_nx, best_ny = 1.0, 0.0, 0.0
            hit = False
            for p in range(n_polygons):
                size = sizes[n, p]
                if size == 0:
                    continue
                # Cull: the ray (within its current best length) must pass within the bounding circle.
                bx, by, br = bounds[n, p, 0] - ox, bounds[n, p, 1] - oy, bounds[n, p, 2]
                along = bx * dx + by * dy
                reach = best * max_range_m
                if along < -br or along > reach + br or abs(bx * dy - by * dx) > br:
                    if bx * bx + by * by > br * br:
                        continue
                vertices = polygons[n, p]
                inside = size >= 3
                for i in range(size):
                    ax, ay = vertices[i, 0], vertices[i, 1]
                    nx, ny = normals[n, p, i, 0], normals[n, p, i, 1]
                    # Chipmunk's rule: a ray enters a convex shape through a face its origin lies in front of.
                    ahead = (ox - ax) * nx + (oy - ay) * ny
                    if ahead > 0.0:
                        inside = False
                    if ahead < 0.0:
                        continue
                    closing = -(dx * nx + dy * ny) * max_range_m
                    if closing <= 0.0:
                        continue
                    t = ahead / closing
                    if t < 0.0 or t > 1.0 or (hit and t >= best):
                        continue
                    following = i + 1 if i + 1 < size else 0
                    ex, ey = vertices[following, 0] - ax, vertices[following, 1] - ay
                    hx, hy = ox + dx * max_range_m * t, oy + dy * max_range_m * t
                    position = (hx - ax) * ex + (hy - ay) * ey
                    if position < 0.0 or position > ex * ex + ey * ey:
                        continue
                    best, best_nx, best_ny, hit = t, nx, ny, True
                if inside:
                    best, best_nx, best_ny, hit = 0.0, -dx, -dy, True
            for c in range(circles.shape[1]):
                radius = circles[n, c, 2]
                if radius < 0.0:
                    continue
                # Chipmunk's CircleSegmentQuery, the segment a -> b relative to the centre.
                ax, ay = ox - circles[n, c, 0], oy - circles[n, c, 1]
                if ax * ax + ay * ay <= radius * radius:
                    best, best_nx, best_ny, hit = 0.0, -dx, -dy, True
                    continue
                bx, by = ax + dx * max_range_m, ay + dy * max_range_m
                qa = (ax * ax + ay * ay) - 2.0 * (ax * bx + ay * by) + (bx * bx + by * by)
                qb = (ax * bx + ay * by) - (ax * ax + ay * ay)
                det = qb * qb - qa * ((ax * ax + ay * ay) - radius * radius)
                if det < 0.0:
                    continue
                t = (-qb - math.sqrt(det)) / qa
                if t < 0.0 or t > 1.0 or (hit and t >= best):
                    continue
                px, py = ax + (bx - ax) * t, ay + (by - ay) * t
                length = math.sqrt(px * px + py * py)
                best, best_nx, best_ny, hit = t, px / length, py / length, True
            distances[j, r] = best * max_range_m if hit else max_range_m
            hit_normals[j, r, 0] = best_nx
            hit_normals[j, r, 1] = best_ny


@njit(cache=_CACHE)
def body_clearance(robots, poses, body_vertices, body_normals, body_radius, polygons, normals, sizes, circles, bounds, out):
    """Exact distance [m] from the body at each pose to the nearest wall or obstacle (0 when touching).

    Exact for a body that overlaps nothing (for disjoint convex shapes the distance is the smallest
    vertex-to-edge distance in either direction; a circle's is its centre's distance minus its radius);
    an overlapping pose gives 0 or a small positive number, so callers report 0 after a contact.

    Args:
        robots: (M,) the scenes (slots of the batch).
        poses: (M, 3) x [m], y [m], heading [rad].
        out: (M,) the clearances.
    """
    b_size = body_vertices.shape[0]
    world_body, world_normals, _ = _scratch(body_vertices, bounds)
    n_polygons = polygons.shape[1]
    reach = _circumradius(body_vertices, body_radius)
    for j in range(robots.shape[0]):
        n = robots[j]
        x, y, heading = poses[j, 0], poses[j, 1], poses[j, 2]
        _transform(body_vertices, body_normals, x, y, heading, world_body, world_normals)
        best = np.inf
        for o in range(bounds.shape[1]):
            # Bounding circles give a lower bound: skip obstacles that cannot beat the best so far.
            radius = bounds[n, o, 2]
            if radius < 0.0 or (o < n_polygons and sizes[n, o] == 0):
                continue
            dx, dy = bounds[n, o, 0] - x, bounds[n, o, 1] - y
            if math.sqrt(dx * dx + dy * dy) - radius - reach >= best:
                continue
            if o < n_polygons:
                size = sizes[n, o]
                vertices = polygons[n, o]
                if body_radius > 0.0:
                    d = _point_polygon_distance(x, y, vertices, normals[n, o], size) - body_radius
                else:
                    d2 = np.inf
                    for k in range(size):
                        d2 = min(d2, _point_polygon_distance_sq(vertices[k, 0], vertices[k, 1], world_body, world_normals, b_size))
                    for k in range(b_size):
                        d2 = min(d2, _point_polygon_distance_sq(world_body[k, 0], world_body[k, 1], vertices, normals[n, o], size))
                    d = math.sqrt(d2)
            else:
                cx, cy, r = circles[n, o - n_polygons, 0], circles[n, o - n_polygons, 1], circles[n, o - n_polygons, 2]
                if body_radius > 0.0:
                    d = math.hypot(cx - x, cy - y) - r - body_radius
                else:
                    d = _point_polygon_distance(cx, cy, world_body, world_normals, b_size) - r
            best = min(best, d)
        out[j] = max(best, 0.0)


@njit(cache=_CACHE)
def body_overlaps(robots, poses, body_vertices, body_normals, body_radius, polygons, normals, sizes, circles, bounds, out):
    """Whether the body at each pose (M, 3) overlaps or touches a wall or an obstacle of its scene (slot
    `robots[j]`), into `out` (M,)."""
    b_size = body_vertices.shape[0]
    world_body, world_normals, candidates = _scratch(body_vertices, bounds)
    reach = _circumradius(body_vertices, body_radius)
    for j in range(robots.shape[0]):
        n = robots[j]
        x, y = poses[j, 0], poses[j, 1]
        _transform(body_vertices, body_normals, x, y, poses[j, 2], world_body, world_normals)
        count = _candidates(bounds[n], polygons.shape[1], sizes[n], circles[n], x, y, reach, candidates)
        touching = False
        for c in range(count):
            if _gap(world_body[:b_size], world_normals[:b_size], body_radius, x, y, polygons[n], normals[n], sizes[n], circles[n],
                    candidates[c]) <= 0.0:
                touching = True
                break
        out[j] = touching


@njit(cache=_CACHE)
def turn_then_advance(robots, poses, turns_rad, advances_m, turn_rate_rad_s, speed_m_s, max_substep_m, stop_before_contact,
                      clearances, body_vertices, body_normals, body_radius, polygons, normals, sizes, circles, bounds,
                      collided, elapsed_s, distances_m, substeps):
    """The single env's motion (`ugv_gym.world.World.move`) for M robots, with the same sub-step schedule.

    Each robot turns in place by `turns_rad[j]` (counter-clockwise positive) at `turn_rate_rad_s`, then
    advances `advances_m[j]` at `speed_m_s`; the pose is integrated like pymunk integrates a kinematic body
    (p += v dt, angle += omega dt per sub-step) and the body is tested for contact after every sub-step.
    Sub-steps move no body point more than `max_substep_m`, unless the robot's clearance exceeds the
    whole sweep (the turn's arc at the circumradius plus the advance): then each phase is one step.

    A contact test is skipped where it cannot succeed: the motion so far is bounded (the arc at the
    circumradius plus the advance: no body point moved farther), and an obstacle cannot be touched before that
    bound has grown by its distance at its last test (the clearance, at the start of the step; after a test,
    the separating-axis gap, a lower bound on the distance). pymunk's test would find no contact there either.

    Args:
        robots: (M,) the scenes (slots of the batch) the robots move in.
        poses: (M, 3) in/out: x [m], y [m], heading [rad] (not wrapped, like pymunk's angle).
        turns_rad, advances_m: (M,) the commands.
        clearances: (M,) clearance at the current pose [m] (0 if unknown).
        stop_before_contact: on contact, restore the last contact-free sub-step ("continue" mode).
        collided, elapsed_s, distances_m, substeps: (M,) out: contact, time taken [s], distance the centre
            moved [m], sub-steps taken.
    """
    b_size = body_vertices.shape[0]
    world_body, world_normals, candidates = _scratch(body_vertices, bounds)
    safe_until = np.empty(candidates.shape[0])
    circumradius = _circumradius(body_vertices, body_radius)
    for j in range(robots.shape[0]):
        n = robots[j]
        turn, advance = turns_rad[j], advances_m[j]
        x0, y0, heading0 = poses[j, 0], poses[j, 1], poses[j, 2]
        clearance = clearances[j]
        sweep = abs(turn) * circumradius + abs(advance)
        step_length = max_substep_m if clearance <= sweep else np.inf
        # Only obstacles within reach of the whole sweep can be touched.
        count = _candidates(bounds[n], polygons.shape[1], sizes[n], circles[n], x0, y0, sweep + circumradius, candidates)
        x, y, heading = x0, y0, heading0
        elapsed = 0.0
        taken = 0
        hit = False
        turned = 0.0  # bound on the turn's motion of any body point so far [m]
        # Each candidate is safe until the motion bound reaches what its last test left (the clearance at first).
        for c in range(count):
            safe_until[c] = clearance * (1.0 - 1e-9)
        for phase in range(2):
            if phase == 0:
                if turn == 0.0:
                    continue
                steps = max(1, int(math.ceil(abs(turn) * circumradius / step_length)))
                vx, vy, omega = 0.0, 0.0, math.copysign(turn_rate_rad_s, turn)
                dt = (abs(turn) / turn_rate_rad_s) / steps
            else:
                if advance == 0.0:
                    continue
                turned = abs(heading - heading0) * circumradius
                direction = heading0 + turn
                steps = max(1, int(math.ceil(advance / step_length)))
                vx, vy, omega = math.cos(direction) * speed_m_s, math.sin(direction) * speed_m_s, 0.0
                dt = (advance / speed_m_s) / steps
            for _ in range(steps):
                bx, by, bh = x, y, heading
                x = x + vx * dt
                y = y + vy * dt
                heading = heading + omega * dt
                elapsed += dt
                taken += 1
                if count == 0:
                    continue
                moved = (abs(heading - heading0) * circumradius if phase == 0 else turned + math.sqrt((x - x0) ** 2 + (y - y0) ** 2))
                transformed = False
                for c in range(count):
                    if moved < safe_until[c]:
                        continue
                    if not transformed:
                        _transform(body_vertices, body_normals, x, y, heading, world_body, world_normals)
                        transformed = True
                    gap = _gap(world_body[:b_size], world_normals[:b_size], body_radius, x, y, polygons[n], normals[n], sizes[n],
                               circles[n], candidates[c])
                    if gap <= 0.0:
                        hit = True
                        break
                    safe_until[c] = moved + gap * (1.0 - 1e-9)
                if hit:
                    if stop_before_contact:
                        x, y, heading = bx, by, bh
                    break
            if hit:
                break
        poses[j, 0], poses[j, 1], poses[j, 2] = x, y, heading
        collided[j] = hit
        elapsed_s[j] = elapsed
        distances_m[j] = math.sqrt((x - x0) ** 2 + (y - y0) ** 2)
        substeps[j] = taken
