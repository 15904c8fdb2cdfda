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
"""

from __future__ import annotations

import functools
import math

import numpy as np

from ugv_common.config import check_positive, check_range
from ugv_gym.hits import BeamGeometry, hit_mask
from ugv_gym.geometry import RobotBody

# Points along a joined segment or an arc are placed this far apart [m]: finer than any body margin.
POINT_SPACING_M = 0.02
# Hits this close to the field boundary are the walls, which the map knows already [m].
WALL_BAND_M = 0.03
# Two hits of one beam closer than this give no direction to extend a surface along (reading noise is ~1 cm) [m].
MIN_EXTENSION_BASE_M = 0.01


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
        self._chunks: list[np.ndarray] = []
        self._points: np.ndarray | None = np.zeros((0, 2))
        self._extension_chunks: list[np.ndarray] = []
        self._extensions: np.ndarray | None = np.zeros((0, 2))
        self._last_hits: np.ndarray = np.full((5, 2), np.nan)  # each beam's hit of the previous update
        self.version = 0

    # -- reading the map ------------------------------------------------------------------------------
    @property
    def points(self) -> np.ndarray:
        if self._points is None:
            self._points = np.concatenate(self._chunks) if self._chunks else np.zeros((0, 2))
        return self._points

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

    def cell_centres(self) -> tuple[np.ndarray, np.ndarray]:
        """x (cols,) and y (rows,) of the cell centres [m]."""
        return (np.arange(self.shape[1]) + 0.5) * self.cell_m, (np.arange(self.shape[0]) + 0.5) * self.cell_m

    def points_near(self, x: float, y: float, radius_m: float, extensions: bool = False) -> np.ndarray:
        """(k, 2) map points within `radius_m` of (x, y) [m] (in each axis), and with `extensions` the surface
        extensions' points too."""
        points = self.points
        if extensions and self._extension_chunks:
            points = np.concatenate([points, self.extensions])
        near = np.abs(points[:, 0] - x) <= radius_m
        near &= np.abs(points[:, 1] - y) <= radius_m
        return points[near]

    # -- adding readings ------------------------------------------------------------------------------
    def add_readings(self, pose: tuple[float, float, float], distance_cm: np.ndarray, no_reading: np.ndarray | None = None) -> int:
        """Place one control step's five fused readings by `pose` [x m, y m, heading rad].

        Returns:
            The number of new hit points (0 when every reading was far).
        """
        distance_cm = np.asarray(distance_cm, dtype=float).reshape(5)
        hits = hit_mask(distance_cm, None if no_reading is None else np.asarray(no_reading).reshape(5), self.max_range_cm)
        poses = np.asarray(pose, dtype=float).reshape(1, 3)
        origins, directions = self.beams.world_beams(poses)
        origins, directions = origins[0], directions[0]
        distance_m = np.where(hits, distance_cm / 100.0, self.seen_range_m)
        if self.seen_range_m > 0:  # 0: `seen` is not recorded (a planner that never reads it saves the work)
            self._mark_seen(origins, directions, np.minimum(distance_m, self.seen_range_m) - np.where(hits, self.cell_m, 0.0))
        hit_points = origins + distance_m[:, None] * directions
        new = []
        if hits.any():
            new.append(hit_points[hits])
            if self.arc_half_angle_rad > 0:
                new.append(self._arcs(origins[hits], directions[hits], distance_m[hits]))
            if self.join_m > 0:
                new.extend(self._joins(hit_points, hits))
            if self.extend_m > 0 and self.join_m > 0:
                extended = self._inside_walls(self._surface_extensions(hit_points, hits))
                if len(extended):
                    self._extension_chunks.append(extended)
                    self._extensions = None
        self._last_hits = np.where(hits[:, None], hit_points, np.nan)
        if not new:
            return 0
        points = self._inside_walls(np.concatenate(new))
        if not len(points):
            return 0
        self._chunks.append(points)
        self._points = None
        rows, cols = self.cells(points)
        if not self.occupied[rows, cols].all():
            self.occupied[rows, cols] = True
            self.version += 1
        return len(points)

    def _inside_walls(self, points: np.ndarray) -> np.ndarray:
        """The points off the walls' band: the walls are known, so hits on them (or beyond, by noise) add nothing."""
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

    def _joins(self, hit_points: np.ndarray, hits: np.ndarray) -> list[np.ndarray]:
        """Segments between hits that belong to one surface: a beam's previous and current hit, and the
        current hits of neighbouring beams."""
        pairs = [(self._last_hits[g], hit_points[g]) for g in range(5) if hits[g] and not np.isnan(self._last_hits[g, 0])]
        pairs += [(hit_points[g], hit_points[g + 1]) for g in range(4) if hits[g] and hits[g + 1]]
        segments = []
        for a, b in pairs:
            length = float(np.hypot(*(b - a)))
            if 0 < length <= self.join_m:
                t = _interior_fractions(max(2, math.ceil(length / POINT_SPACING_M) + 1))
                segments.append(a + t * (b - a))
        return segments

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


@functools.lru_cache(maxsize=64)
def _interior_fractions(count: int) -> np.ndarray:
    """(count - 2, 1) the interior points of `np.linspace(0, 1, count)`, read-only (a join asks for the same few
    counts at every step)."""
    fractions = np.linspace(0.0, 1.0, count)[1:-1, None]
    fractions.flags.writeable = False
    return fractions
