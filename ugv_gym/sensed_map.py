"""A map of what the robot's own readings have returned so far: hit points and an occupancy grid.

The teacher that knows only what the robot could know (`ugv_gym.sensed_expert`) plans on this map. It holds
nothing but the robot's readings, placed by a pose (the true pose, or odometry): unknown space is free, and
the field's walls are known (the robot knows the field it was put in, as it knows its goal).

Three ways a reading marks more than its one point, because five beams see only part of a surface and a
planner threads between sparse point hits:

- **Surfaces** (`join_m`): consecutive hits of the same beam, and the hits of neighbouring beams at the
  same step, that lie within `join_m` of each other are joined by a segment. A gap narrower than the body
  cannot be driven through anyway, so joining across it loses nothing.
- **Beam arcs** (`arc_half_angle_deg`, sonar occupancy mapping after Moravec and Elfes): an ultrasonic
  cone reports the nearest echo anywhere within its width, so the obstacle lies somewhere on the arc of
  that radius across the cone; the arc is marked (its points and the grid cells it crosses).
- **Seen space** (`seen`): every cell a beam crossed before its hit, up to its range, is marked seen, so a
  planner can tell swept space from never-seen space.

And one guess, kept apart from the map: **surface extensions** (`extend_m`). A surface one beam has followed
over two steps (consecutive hits within `join_m`) most likely goes on past the newest hit, where no beam
looks yet: on an edge that converges with the robot's path, the front corner meets it there. The line
through the two hits is continued `extend_m` beyond the newest one. These points are not in `points` or the
grid (a route planned around guesses would be longer); only the teacher's body-sweep check reads them
(`points_near(..., extensions=True)`).

Points are kept exactly (for the teacher's body-sweep safety check); the grid (`cell_m`) is for the
global cost-to-go. Units: metres, radians counter-clockwise from +x; readings in centimetres.

A reading's work (placing five beams, joining, the wall band, the grid cells) is two small numba kernels,
since numpy's per-call cost on these few points came to ~0.3 ms a step; they compute the same float
expressions as numpy would (the heading's cosine and sine still come from numpy), which the test suite checks.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ugv_common.config import check_positive, check_range
from ugv_gym.hits import BeamGeometry, hit_mask
from ugv_gym.geometry import RobotBody

# Points along a joined segment or an arc are placed this far apart [m]: finer than any body margin.
POINT_SPACING_M = 0.02
# Hits this close to the field boundary are the walls, which the map knows already [m].
WALL_BAND_M = 0.03
# Two hits of one beam closer than this give no direction to extend a surface along (reading noise is ~1 cm) [m].
MIN_EXTENSION_BASE_M = 0.01
_NO_POINTS = np.zeros((0, 2))
COUNT, VERSION = 0, 1  # `SensedMap.tally`'s fields


@njit(cache=True)
def points_near(points: np.ndarray, extensions: np.ndarray, x: float, y: float, radius: float) -> np.ndarray:
    """(k, 2) the rows of `points`, then of `extensions`, within `radius` of (x, y) in each axis
    (`SensedMap.points_near`, compiled)."""
    near = np.empty((len(points) + len(extensions), 2))
    count = _copy_near(points, near, 0, x, y, radius)
    return near[:_copy_near(extensions, near, count, x, y, radius)]


@njit(cache=True)
def _copy_near(source: np.ndarray, near: np.ndarray, count: int, x: float, y: float, radius: float) -> int:
    """Append to `near` (after its first `count` rows) the rows of `source` within `radius` of (x, y) in each
    axis; returns the rows `near` then holds."""
    for k in range(len(source)):
        if abs(source[k, 0] - x) <= radius and abs(source[k, 1] - y) <= radius:
            near[count, 0], near[count, 1] = source[k, 0], source[k, 1]
            count += 1
    return count


@njit(cache=True)
def store_with_room(store: np.ndarray, count: int, join_m: float, arc_points: int) -> np.ndarray:
    """`store` (k, 2), whose first `count` rows are points, or a copy grown by doubling, with room for one more
    update's points: at most the five hits, the arc points and the nine joins' interior points (`_add_points`)."""
    joined = max(0, math.ceil(join_m / POINT_SPACING_M) - 1)  # a join's interior points, length <= join_m
    needed = count + 5 + arc_points + 9 * joined
    if needed <= len(store):
        return store
    grown = np.zeros((2 * max(len(store), needed), 2))
    grown[:count] = store[:count]
    return grown


class SensedMap:
    """Hits of one robot's readings on a field of `width_m` x `height_m` [m].

    Args:
        width_m, height_m: the field [m].
        body: the robot body (for its beam mounts).
        cell_m: grid spacing [m].
        max_range_cm: readings at or beyond this are not hits [cm] (`ugv_gym.hits.hit_mask`).
        join_m: hits closer than this are joined into a surface [m] (0: off).
        arc_half_angle_deg: half width of the arc marked for a reading [deg] (0: a point on the axis).
        seen_range_m: a beam that returns nothing marks its cells seen up to this distance [m] (0: `seen` stays empty).
        extend_m: how far a surface followed by one beam is continued past its newest hit [m] (0: off; needs
            `join_m` > 0, which says which consecutive hits are one surface).

    Attributes:
        points: (k, 2) every hit, joined-surface and arc point [m], world frame.
        extensions: (e, 2) the surface extensions' points [m] (not in `points` or `occupied`).
        occupied: (rows, cols) bool grid, row = y, column = x; True where a point lies.
        seen: (rows, cols) bool grid; True where a beam has passed.
        version: incremented whenever `occupied` changes (a planner replans its cost-to-go then).
        tally: (2,) int64 [points in the store, version]: an array, so that a compiled step
            (`ugv_gym.sensed_route.step_route`) updates them in place.
    """

    def __init__(self, width_m: float, height_m: float, body: RobotBody | None = None, cell_m: float = 0.05,
                 max_range_cm: float = 150.0, join_m: float = 0.2, arc_half_angle_deg: float = 0.0,
                 seen_range_m: float = 1.0, extend_m: float = 0.0):
        check_positive("width_m", width_m)
        check_positive("height_m", height_m)
        check_positive("cell_m", cell_m)
        check_positive("max_range_cm", max_range_cm)
        check_positive("join_m", join_m, allow_zero=True)
        check_range("arc_half_angle_deg", arc_half_angle_deg, 0.0, 45.0)
        check_positive("seen_range_m", seen_range_m, allow_zero=True)
        check_positive("extend_m", extend_m, allow_zero=True)
        self.width_m, self.height_m, self.cell_m = float(width_m), float(height_m), float(cell_m)
        self.beams = BeamGeometry(body or RobotBody())
        self.max_range_cm = float(max_range_cm)
        self.join_m = float(join_m)
        self.arc_half_angle_rad = math.radians(arc_half_angle_deg)
        self.seen_range_m = float(seen_range_m)
        self.extend_m = float(extend_m)
        self.shape = (max(1, math.ceil(height_m / cell_m)), max(1, math.ceil(width_m / cell_m)))
        self.occupied = np.zeros(self.shape, dtype=bool)
        self.seen = np.zeros(self.shape, dtype=bool)
        self._buffer = np.zeros((256, 2))  # the points, grown by doubling; `points` is its filled part
        self.tally = np.zeros(2, dtype=np.int64)
        self._extension_chunks: list[np.ndarray] = []
        self._extensions: np.ndarray | None = np.zeros((0, 2))
        self._last_hits: np.ndarray = np.full((5, 2), np.nan)  # each beam's hit of the previous update

    @property
    def version(self) -> int:
        return int(self.tally[VERSION])

    @version.setter
    def version(self, value: int) -> None:
        self.tally[VERSION] = value

    @property
    def _count(self) -> int:
        return int(self.tally[COUNT])

    def clear(self) -> None:
        """Forget every reading: the state of a new map of the same field, in the same arrays."""
        self.occupied.fill(False)
        self.seen.fill(False)
        self.tally[:] = 0
        self._last_hits.fill(np.nan)
        self._extension_chunks = []
        self._extensions = np.zeros((0, 2))

    # -- reading the map ------------------------------------------------------------------------------
    @property
    def points(self) -> np.ndarray:
        points = self._buffer[:self._count]
        points.flags.writeable = False  # a view of the map's own store
        return points

    @property
    def extensions(self) -> np.ndarray:
        if self._extensions is None:
            self._extensions = np.concatenate(self._extension_chunks)
        return self._extensions

    def cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(k, 2) world points [m] -> (rows, cols) grid indices, clipped to the grid."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        # maximum/minimum, not np.clip: the same integers without np.clip's wrapper, which cost more than the
        # arithmetic on these few points (the teacher asks several times a step).
        cols = np.minimum(np.maximum((xy[:, 0] / self.cell_m).astype(int), 0), self.shape[1] - 1)
        rows = np.minimum(np.maximum((xy[:, 1] / self.cell_m).astype(int), 0), self.shape[0] - 1)
        return rows, cols

    def cell_index(self, x: float, y: float) -> int:
        """The grid index (row * cols + col) of the cell of one point (x, y) [m]: `cells` without the arrays
        (the same truncation and clipping)."""
        rows, cols = self.shape
        return min(max(int(y / self.cell_m), 0), rows - 1) * cols + min(max(int(x / self.cell_m), 0), cols - 1)

    def cell_centres(self) -> tuple[np.ndarray, np.ndarray]:
        """x (cols,) and y (rows,) of the cell centres [m]."""
        return (np.arange(self.shape[1]) + 0.5) * self.cell_m, (np.arange(self.shape[0]) + 0.5) * self.cell_m

    def points_near(self, x: float, y: float, radius_m: float, extensions: bool = False) -> np.ndarray:
        """(k, 2) map points within `radius_m` of (x, y) [m] (in each axis), and with `extensions` the surface
        extensions' points too."""
        return points_near(self.points, self.extensions if extensions else _NO_POINTS, x, y, radius_m)

    # -- adding readings ------------------------------------------------------------------------------
    def add_readings(self, pose: tuple[float, float, float], distance_cm: np.ndarray, no_reading: np.ndarray | None = None) -> int:
        """Place one control step's five fused readings by `pose` [x m, y m, heading rad].

        Returns:
            The number of new hit points (0 when every reading was far).
        """
        distance_cm = np.asarray(distance_cm, dtype=float).reshape(5)
        hits = hit_mask(distance_cm, None if no_reading is None else np.asarray(no_reading).reshape(5), self.max_range_cm)
        heading = np.array([pose[2]], dtype=float)
        cos, sin = float(np.cos(heading)[0]), float(np.sin(heading)[0])  # numpy's, as `hits.rotate`
        return self.add_hits(float(pose[0]), float(pose[1]), cos, sin, distance_cm, hits)

    def add_hits(self, x: float, y: float, cos: float, sin: float, distance_cm: np.ndarray, hits: np.ndarray) -> int:
        """`add_readings` given the readings' hits (`ugv_gym.hits.hit_mask`) and numpy's cosine and sine of the
        heading, which a caller with many robots computes in one call for all of them."""
        origins, directions, distance_m, hit_points = _place_beams(
            x, y, cos, sin, self.beams.mounts, self.beams.directions, distance_cm, hits, self.seen_range_m)
        if self.seen_range_m > 0:  # 0: `seen` is not recorded (a planner that never reads it saves the work)
            self._mark_seen(origins, directions, np.minimum(distance_m, self.seen_range_m) - np.where(hits, self.cell_m, 0.0))
        if self.extend_m > 0 and self.join_m > 0 and hits.any():  # before `_add_points` moves the last hits on
            extended = self._inside_walls(self._surface_extensions(hit_points, hits))
            if len(extended):
                self._extension_chunks.append(extended)
                self._extensions = None
        arcs = _NO_POINTS
        if self.arc_half_angle_rad > 0 and hits.any():
            arcs = self._arcs(origins[hits], directions[hits], distance_m[hits])
        self.reserve(len(arcs))
        # The walls are known: hits on them (or beyond, by noise) add nothing.
        count, fresh = _add_points(hit_points, hits, arcs, self._last_hits, self.join_m, POINT_SPACING_M, self.width_m,
                                   self.height_m, WALL_BAND_M, self.cell_m, self.occupied, self._buffer, self._count)
        return self.commit(count, len(fresh) > 0)

    def point_store(self) -> tuple[np.ndarray, int, np.ndarray]:
        """(the point store, its filled rows, the last hits): what `_add_points` writes to, for a caller that
        runs it inside its own kernel (`SensedRoute.step_bearing_deg`) and then `commit`s."""
        return self._buffer, self._count, self._last_hits

    def commit(self, count: int, changed: bool) -> int:
        """Take an update's result: the store now holds `count` points, and cells became occupied if `changed`
        (the map's version rises). Returns the points added."""
        added = count - self._count
        self.tally[COUNT] = count
        self.tally[VERSION] += bool(changed)
        return added

    def replace_store(self, store: np.ndarray) -> None:
        """Take a point store grown outside (`ugv_gym.route_batch`); its first rows are this map's points."""
        self._buffer = store

    def reserve(self, arc_points: int = 0) -> None:
        """Grow the point store (by doubling) to hold one more update's points (`store_with_room`)."""
        self._buffer = store_with_room(self._buffer, self._count, self.join_m, arc_points)

    def _inside_walls(self, points: np.ndarray) -> np.ndarray:
        """The points off the walls' band: the walls are known, so hits on them (or beyond, by noise) add nothing
        (for the extensions; `_add_points` keeps the map's own points to the same band)."""
        w = WALL_BAND_M
        return points[(points[:, 0] >= w) & (points[:, 0] <= self.width_m - w) & (points[:, 1] >= w) & (points[:, 1] <= self.height_m - w)]

    def _arcs(self, origins: np.ndarray, directions: np.ndarray, distance_m: np.ndarray) -> np.ndarray:
        """Points on each beam's arc of radius `distance_m` around its origin, across +/- the half angle."""
        points = []
        for origin, direction, radius in zip(origins, directions, distance_m):
            count = max(2, math.ceil(2 * self.arc_half_angle_rad * radius / POINT_SPACING_M) + 1)
            angles = math.atan2(direction[1], direction[0]) + np.linspace(-self.arc_half_angle_rad, self.arc_half_angle_rad, count)
            points.append(origin + radius * np.column_stack([np.cos(angles), np.sin(angles)]))
        return np.concatenate(points)

    def _surface_extensions(self, hit_points: np.ndarray, hits: np.ndarray) -> np.ndarray:
        """(e, 2) points every `POINT_SPACING_M` up to `extend_m` past each beam's newest hit, on the line from
        its previous hit when the two are one surface (within `join_m`) and far enough apart to give a direction."""
        along = np.arange(1, math.ceil(self.extend_m / POINT_SPACING_M - 1e-9) + 1)[:, None] * POINT_SPACING_M
        extensions = [np.zeros((0, 2))]
        for g in range(5):
            if hits[g] and not np.isnan(self._last_hits[g, 0]):
                step = hit_points[g] - self._last_hits[g]
                length = float(np.hypot(*step))
                if MIN_EXTENSION_BASE_M < length <= self.join_m:
                    extensions.append(hit_points[g] + along * (step / length))
        return np.concatenate(extensions)

    def _mark_seen(self, origins: np.ndarray, directions: np.ndarray, lengths_m: np.ndarray) -> None:
        steps = np.arange(0.0, self.seen_range_m + 1e-9, self.cell_m / 2)
        along = np.minimum(steps[None, :], np.maximum(lengths_m, 0.0)[:, None])  # (5, s)
        points = origins[:, None, :] + along[..., None] * directions[:, None, :]
        rows, cols = self.cells(points.reshape(-1, 2))
        self.seen[rows, cols] = True


@njit(cache=True)
def _place_beams(x: float, y: float, cos: float, sin: float, mounts: np.ndarray, body_directions: np.ndarray,
                 distance_cm: np.ndarray, hits: np.ndarray, seen_range_m: float):
    """The five beams at pose (x, y) with heading cosine and sine: origins (5, 2) and unit directions (5, 2) in
    the world frame (`hits.to_world` / `hits.rotate`: the same products and sums), each beam's length [m] (its
    reading for a hit, else `seen_range_m`) and its end point (5, 2) [m]."""
    origins, directions = np.empty((5, 2)), np.empty((5, 2))
    distance_m, ends = np.empty(5), np.empty((5, 2))
    for g in range(5):
        mx, my = mounts[g, 0], mounts[g, 1]
        origins[g, 0], origins[g, 1] = (mx * cos - my * sin) + x, (mx * sin + my * cos) + y
        dx, dy = body_directions[g, 0], body_directions[g, 1]
        directions[g, 0], directions[g, 1] = dx * cos - dy * sin, dx * sin + dy * cos
        distance_m[g] = distance_cm[g] / 100.0 if hits[g] else seen_range_m
        ends[g, 0] = origins[g, 0] + distance_m[g] * directions[g, 0]
        ends[g, 1] = origins[g, 1] + distance_m[g] * directions[g, 1]
    return origins, directions, distance_m, ends


@njit(cache=True)
def _add_points(hit_points: np.ndarray, hits: np.ndarray, arcs: np.ndarray, last_hits: np.ndarray, join_m: float,
                spacing: float, width: float, height: float, band: float, cell_m: float, occupied: np.ndarray,
                store: np.ndarray, count: int):
    """One update's new points [m], in order: the hits, the arc points, then the joined surfaces (a beam's
    previous and current hit, then neighbouring beams' current hits, each pair within `join_m` joined by the
    interior points of `np.linspace(0, 1, n)` at `spacing`), less those within `band` of the walls, written to
    `store` after its first `count` rows (`SensedMap.reserve` made room). Marks their cells in `occupied` and
    keeps the hits in `last_hits` (NaN: no hit).

    Returns:
        The store's new count of points, and the cells that became occupied (grid indices, row * cols + col).
    """
    joins = 0
    pairs = np.empty((9, 2, 2))
    counts = np.zeros(9, dtype=np.int64)
    for g in range(9):  # beam g's previous and current hit, then beams g - 5 and g - 4 (neighbours)
        if g < 5:
            if not hits[g] or np.isnan(last_hits[g, 0]):
                continue
            a0, a1, b0, b1 = last_hits[g, 0], last_hits[g, 1], hit_points[g, 0], hit_points[g, 1]
        else:
            if not (hits[g - 5] and hits[g - 4]):
                continue
            a0, a1, b0, b1 = hit_points[g - 5, 0], hit_points[g - 5, 1], hit_points[g - 4, 0], hit_points[g - 4, 1]
        dx, dy = b0 - a0, b1 - a1
        length = np.hypot(dx, dy)
        if 0 < length <= join_m:
            counts[g] = max(2, math.ceil(length / spacing) + 1)
            pairs[g, 0, 0], pairs[g, 0, 1], pairs[g, 1, 0], pairs[g, 1, 1] = a0, a1, dx, dy
            joins += counts[g] - 2
    points = np.empty((hits.sum() + len(arcs) + joins, 2))
    k = 0
    for g in range(5):
        if hits[g]:
            points[k] = hit_points[g]
            k += 1
    for i in range(len(arcs)):
        points[k] = arcs[i]
        k += 1
    for g in range(9):
        step = 1.0 / (counts[g] - 1) if counts[g] else 0.0
        for i in range(1, counts[g] - 1):  # np.linspace(0, 1, n)[i] is i * (1 / (n - 1))
            t = i * step
            points[k, 0] = pairs[g, 0, 0] + t * pairs[g, 1, 0]
            points[k, 1] = pairs[g, 0, 1] + t * pairs[g, 1, 1]
            k += 1
    for g in range(5):
        if hits[g]:
            last_hits[g] = hit_points[g]
        else:
            last_hits[g] = np.nan
    kept = 0
    for i in range(len(points)):
        x, y = points[i, 0], points[i, 1]
        if x >= band and x <= width - band and y >= band and y <= height - band:
            points[kept] = points[i]
            kept += 1
    rows, cols = occupied.shape
    fresh = np.empty(kept, dtype=np.int64)
    changed = 0
    for i in range(kept):  # `SensedMap.cells`: truncated, then clipped to the grid
        col = min(max(int(points[i, 0] / cell_m), 0), cols - 1)
        row = min(max(int(points[i, 1] / cell_m), 0), rows - 1)
        if not occupied[row, col]:
            occupied[row, col] = True
            fresh[changed] = row * cols + col
            changed += 1
        store[count + i] = points[i]
    return count + kept, fresh[:changed]
