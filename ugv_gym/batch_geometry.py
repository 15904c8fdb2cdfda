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

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from numba import njit

from ugv_gym.geometry import Circle, RobotBody
from ugv_gym.layout import Layout

_CACHE = True  # compiled kernels are cached next to this file (numba's on-disk cache)
_SLOT0 = np.zeros(1, dtype=np.int64)


# -- scenes as arrays --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ObstacleArrays:
    """One scene's walls and obstacles as arrays (see the module docstring for the layout).

    Attributes:
        polygons: (P, V, 2) vertices [m].
        sizes: (P,) vertex counts.
        circles: (C, 3) centre and radius [m].
        bounds: (P + C, 3) bounding circles [m].
    """

    polygons: np.ndarray
    sizes: np.ndarray
    circles: np.ndarray
    bounds: np.ndarray

    @classmethod
    def from_layout(cls, layout: Layout) -> "ObstacleArrays":
        w, h = float(layout.width), float(layout.height)
        # The walls as segments, like the pymunk world's; a segment's vertex order does not matter.
        shapes = [((0.0, 0.0), (w, 0.0)), ((w, 0.0), (w, h)), ((w, h), (0.0, h)), ((0.0, h), (0.0, 0.0))]
        circles = []
        for obstacle in layout.obstacles:
            if isinstance(obstacle, Circle):
                circles.append((float(obstacle.center[0]), float(obstacle.center[1]), float(obstacle.radius)))
            else:
                shapes.append(tuple((float(x), float(y)) for x, y in obstacle.vertices))
        width = max(len(s) for s in shapes)
        polygons = np.empty((len(shapes), width, 2))
        sizes = np.empty(len(shapes), dtype=np.int64)
        bounds = []
        for i, shape in enumerate(shapes):
            vertices = np.asarray(shape, dtype=float)
            polygons[i, :len(shape)] = vertices
            polygons[i, len(shape):] = vertices[-1]
            sizes[i] = len(shape)
            centre = vertices.mean(axis=0)
            bounds.append((centre[0], centre[1], float(np.sqrt(((vertices - centre) ** 2).sum(axis=1)).max())))
        bounds += circles
        return cls(polygons, sizes, np.asarray(circles, dtype=float).reshape(-1, 3), np.asarray(bounds, dtype=float).reshape(-1, 3))


@dataclass
class SceneBatch:
    """N scenes padded to common sizes (the leading axis is the robot): `polygons` (N, P, V, 2), `sizes`
    (N, P), `circles` (N, C, 3), `bounds` (N, P + C, 3); see `ObstacleArrays`. Slots are replaced in place
    with `set`; the arrays grow when a scene needs more room."""

    polygons: np.ndarray
    sizes: np.ndarray
    circles: np.ndarray
    bounds: np.ndarray

    @classmethod
    def empty(cls, count: int) -> "SceneBatch":
        return cls(np.zeros((count, 4, 2, 2)), np.zeros((count, 4), dtype=np.int64), np.zeros((count, 0, 3)),
                   np.zeros((count, 4, 3)))

    def set(self, index: int, scene: ObstacleArrays) -> None:
        """Put `scene` in slot `index` (growing the padding if needed)."""
        p, v = scene.polygons.shape[:2]
        c = len(scene.circles)
        self._grow(p, v, c)
        self.polygons[index] = 0.0
        self.polygons[index, :p, :v] = scene.polygons
        self.polygons[index, :p, v:] = scene.polygons[:, -1:]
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
        sizes = np.zeros((n, new_p), dtype=np.int64)
        sizes[:, :old_p] = self.sizes
        circles = np.zeros((n, new_c, 3))
        circles[:, :, 2] = -1.0
        circles[:, :old_c] = self.circles
        bounds = np.zeros((n, new_p + new_c, 3))
        bounds[:, :, 2] = -1.0
        bounds[:, :old_p] = self.bounds[:, :old_p]
        bounds[:, new_p:new_p + old_c] = self.bounds[:, old_p:]
        self.polygons, self.sizes, self.circles, self.bounds = polygons, sizes, circles, bounds


def stack_scenes(scenes: Sequence[ObstacleArrays]) -> SceneBatch:
    """A SceneBatch holding `scenes` in order."""
    batch = SceneBatch.empty(len(scenes))
    for i, scene in enumerate(scenes):
        batch.set(i, scene)
    return batch


def body_arrays(body: RobotBody) -> tuple[np.ndarray, float]:
    """The body for the kernels: (vertices (B, 2) [m] counter-clockwise in the body frame, radius [m]).

    Today's body is the paper's rectangle, the length along the heading (x); a circular body would be
    (empty (0, 2), radius)."""
    half_l, half_w = body.length_m / 2.0, body.width_m / 2.0
    return np.array([[half_l, -half_w], [half_l, half_w], [-half_l, half_w], [-half_l, -half_w]]), 0.0


class ClearanceField:
    """Exact distance from the body to one scene's obstacles and walls (the single env's `info["clearance_m"]`;
    the vector env calls `body_clearance` on all its robots at once). All lengths in metres.

    Args:
        layout: the scene.
        body: the robot body.
    """

    def __init__(self, layout: Layout, body: RobotBody):
        self.scene = stack_scenes([ObstacleArrays.from_layout(layout)])
        self.body_vertices, self.body_radius = body_arrays(body)
        self._pose = np.empty((1, 3))
        self._out = np.empty(1)

    def distance(self, x: float, y: float, heading: float) -> float:
        """Minimum distance [m] from the body contour at the pose to any obstacle or wall (see `body_clearance`)."""
        self._pose[0] = x, y, heading
        scene = self.scene
        body_clearance(_SLOT0, self._pose, self.body_vertices, self.body_radius, scene.polygons, scene.sizes, scene.circles,
                       scene.bounds, self._out)
        return float(self._out[0])


# -- primitives --------------------------------------------------------------------------------------------
@njit(cache=_CACHE, inline="always")
def _edge_normal(ax, ay, bx, by):
    """Outward unit normal of the edge a -> b of a counter-clockwise polygon."""
    ex, ey = bx - ax, by - ay
    length = math.sqrt(ex * ex + ey * ey)
    if length == 0.0:
        return 0.0, 0.0
    return ey / length, -ex / length


@njit(cache=_CACHE)
def _point_segment_distance(px, py, ax, ay, bx, by):
    dx, dy = bx - ax, by - ay
    rx, ry = px - ax, py - ay
    length_sq = dx * dx + dy * dy
    t = (rx * dx + ry * dy) / length_sq if length_sq > 0.0 else 0.0
    t = min(max(t, 0.0), 1.0)
    return math.hypot(rx - t * dx, ry - t * dy)


@njit(cache=_CACHE)
def _point_polygon_distance(px, py, vertices, size):
    """Distance [m] from a point to a convex polygon (counter-clockwise); 0 inside or on it."""
    inside = size >= 3
    best = np.inf
    for i in range(size):
        ax, ay = vertices[i, 0], vertices[i, 1]
        j = i + 1 if i + 1 < size else 0
        bx, by = vertices[j, 0], vertices[j, 1]
        nx, ny = _edge_normal(ax, ay, bx, by)
        if (px - ax) * nx + (py - ay) * ny > 0.0:
            inside = False
        best = min(best, _point_segment_distance(px, py, ax, ay, bx, by))
    return 0.0 if inside else best


@njit(cache=_CACHE)
def _separated(a, a_size, b, b_size):
    """Whether some edge of convex polygon `a` separates it from `b` (all of b strictly beyond the edge)."""
    for i in range(a_size):
        ax, ay = a[i, 0], a[i, 1]
        j = i + 1 if i + 1 < a_size else 0
        nx, ny = _edge_normal(ax, ay, a[j, 0], a[j, 1])
        if nx == 0.0 and ny == 0.0:
            continue
        gap = np.inf
        for k in range(b_size):
            gap = min(gap, (b[k, 0] - ax) * nx + (b[k, 1] - ay) * ny)
        if gap > 0.0:
            return True
    return False


@njit(cache=_CACHE)
def _transform(body_vertices, x, y, heading, out):
    """Body-frame vertices -> world frame at the pose (pymunk's rigid transform), into `out`."""
    c, s = math.cos(heading), math.sin(heading)
    for i in range(body_vertices.shape[0]):
        vx, vy = body_vertices[i, 0], body_vertices[i, 1]
        out[i, 0] = c * vx - s * vy + x
        out[i, 1] = s * vx + c * vy + y


@njit(cache=_CACHE)
def _body_overlaps_scene(world_body, body_radius, x, y, polygons, sizes, circles, candidates, count):
    """Whether the body (world-frame vertices, or a circle at (x, y)) overlaps or touches any candidate
    obstacle (indices into polygons, then circles offset by the polygon count)."""
    b_size = world_body.shape[0]
    n_polygons = polygons.shape[0]
    for c in range(count):
        index = candidates[c]
        if index < n_polygons:
            size = sizes[index]
            if body_radius > 0.0:
                if _point_polygon_distance(x, y, polygons[index], size) <= body_radius:
                    return True
            elif not _separated(world_body, b_size, polygons[index], size) and not _separated(polygons[index], size, world_body, b_size):
                return True
        else:
            cx, cy, r = circles[index - n_polygons, 0], circles[index - n_polygons, 1], circles[index - n_polygons, 2]
            if body_radius > 0.0:
                if math.hypot(cx - x, cy - y) <= r + body_radius:
                    return True
            elif _point_polygon_distance(cx, cy, world_body, b_size) <= r:
                return True
    return False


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
        if math.hypot(bounds[i, 0] - x, bounds[i, 1] - y) - r <= reach:
            out[count] = i
            count += 1
    return count


# -- kernels -----------------------------------------------------------------------------------------------
@njit(cache=_CACHE)
def cast_rays(robots, origins, directions, max_range_m, polygons, sizes, circles, distances, normals):
    """First hit of every ray, like pymunk's `segment_query_first` on the same shapes.

    Args:
        robots: (M,) the scenes (slots of the batch) the rays are cast in.
        origins, directions: (M, R, 2) ray starts [m] and unit directions, world frame.
        max_range_m: ray length [m].
        polygons, sizes, circles: the scenes (`SceneBatch` arrays).
        distances: (M, R) out: distance to the first hit [m], `max_range_m` where nothing is hit.
        normals: (M, R, 2) out: surface normal at the hit (zeros where nothing is hit).
    """
    n_rays = origins.shape[1]
    for j in range(robots.shape[0]):
        n = robots[j]
        for r in range(n_rays):
            ox, oy = origins[j, r, 0], origins[j, r, 1]
            dx, dy = directions[j, r, 0], directions[j, r, 1]
            best, best_nx, best_ny = 1.0, 0.0, 0.0
            hit = False
            for p in range(polygons.shape[1]):
                size = sizes[n, p]
                if size == 0:
                    continue
                vertices = polygons[n, p]
                inside = size >= 3
                for i in range(size):
                    ax, ay = vertices[i, 0], vertices[i, 1]
                    following = i + 1 if i + 1 < size else 0
                    bx, by = vertices[following, 0], vertices[following, 1]
                    nx, ny = _edge_normal(ax, ay, bx, by)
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
                    if t < 0.0 or t > 1.0 or t >= best and hit:
                        continue
                    hx, hy = ox + dx * max_range_m * t, oy + dy * max_range_m * t
                    ex, ey = bx - ax, by - ay
                    along = (hx - ax) * ex + (hy - ay) * ey
                    if along < 0.0 or along > ex * ex + ey * ey:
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
            normals[j, r, 0] = best_nx
            normals[j, r, 1] = best_ny


@njit(cache=_CACHE)
def body_clearance(robots, poses, body_vertices, body_radius, polygons, sizes, circles, bounds, out):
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
    world_body = np.empty((max(b_size, 1), 2))
    n_polygons = polygons.shape[1]
    reach = body_radius
    for i in range(b_size):
        reach = max(reach, math.hypot(body_vertices[i, 0], body_vertices[i, 1]))
    for j in range(robots.shape[0]):
        n = robots[j]
        x, y, heading = poses[j, 0], poses[j, 1], poses[j, 2]
        _transform(body_vertices, x, y, heading, world_body)
        best = np.inf
        for o in range(bounds.shape[1]):
            # Bounding circles give a lower bound: skip obstacles that cannot beat the best so far.
            radius = bounds[n, o, 2]
            if radius < 0.0 or (o < n_polygons and sizes[n, o] == 0):
                continue
            if math.hypot(bounds[n, o, 0] - x, bounds[n, o, 1] - y) - radius - reach >= best:
                continue
            if o < n_polygons:
                size = sizes[n, o]
                vertices = polygons[n, o]
                if body_radius > 0.0:
                    d = _point_polygon_distance(x, y, vertices, size) - body_radius
                else:
                    d = np.inf
                    for k in range(size):
                        d = min(d, _point_polygon_distance(vertices[k, 0], vertices[k, 1], world_body, b_size))
                    for k in range(b_size):
                        d = min(d, _point_polygon_distance(world_body[k, 0], world_body[k, 1], vertices, size))
            else:
                cx, cy, r = circles[n, o - n_polygons, 0], circles[n, o - n_polygons, 1], circles[n, o - n_polygons, 2]
                if body_radius > 0.0:
                    d = math.hypot(cx - x, cy - y) - r - body_radius
                else:
                    d = _point_polygon_distance(cx, cy, world_body, b_size) - r
            best = min(best, d)
        out[j] = max(best, 0.0)


@njit(cache=_CACHE)
def body_overlaps(robots, poses, body_vertices, body_radius, polygons, sizes, circles, bounds, out):
    """Whether the body at each pose (M, 3) overlaps or touches a wall or an obstacle of its scene (slot
    `robots[j]`), into `out` (M,)."""
    b_size = body_vertices.shape[0]
    world_body = np.empty((max(b_size, 1), 2))
    candidates = np.empty(bounds.shape[1], dtype=np.int64)
    reach = body_radius
    for i in range(b_size):
        reach = max(reach, math.hypot(body_vertices[i, 0], body_vertices[i, 1]))
    for j in range(robots.shape[0]):
        n = robots[j]
        x, y = poses[j, 0], poses[j, 1]
        _transform(body_vertices, x, y, poses[j, 2], world_body)
        count = _candidates(bounds[n], polygons.shape[1], sizes[n], circles[n], x, y, reach, candidates)
        out[j] = _body_overlaps_scene(world_body[:b_size], body_radius, x, y, polygons[n], sizes[n], circles[n], candidates, count)


@njit(cache=_CACHE)
def turn_then_advance(robots, poses, turns_rad, advances_m, turn_rate_rad_s, speed_m_s, max_substep_m, stop_before_contact,
                      clearances, body_vertices, body_radius, polygons, sizes, circles, bounds,
                      collided, elapsed_s, distances_m, substeps):
    """The single env's motion (`ugv_gym.world.World.move`) for N robots, with the same sub-step schedule.

    Each robot turns in place by `turns_rad[n]` (counter-clockwise positive) at `turn_rate_rad_s`, then
    advances `advances_m[n]` at `speed_m_s`; the pose is integrated like pymunk integrates a kinematic body
    (p += v dt, angle += omega dt per sub-step) and the body is tested for contact after every sub-step.
    Sub-steps move no body point more than `max_substep_m`, unless the robot's clearance exceeds the
    whole sweep (the turn's arc at the circumradius plus the advance): then each phase is one step.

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
    world_body = np.empty((max(b_size, 1), 2))
    candidates = np.empty(bounds.shape[1], dtype=np.int64)
    circumradius = body_radius
    for i in range(b_size):
        circumradius = max(circumradius, math.hypot(body_vertices[i, 0], body_vertices[i, 1]))
    for j in range(robots.shape[0]):
        n = robots[j]
        turn, advance = turns_rad[j], advances_m[j]
        x0, y0, heading0 = poses[j, 0], poses[j, 1], poses[j, 2]
        sweep = abs(turn) * circumradius + abs(advance)
        step_length = max_substep_m if clearances[j] <= sweep else np.inf
        # Only obstacles within reach of the whole sweep can be touched.
        count = _candidates(bounds[n], polygons.shape[1], sizes[n], circles[n], x0, y0, sweep + circumradius, candidates)
        x, y, heading = x0, y0, heading0
        elapsed = 0.0
        taken = 0
        hit = False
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
                _transform(body_vertices, x, y, heading, world_body)
                if count and _body_overlaps_scene(world_body[:b_size], body_radius, x, y, polygons[n], sizes[n], circles[n], candidates, count):
                    hit = True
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
