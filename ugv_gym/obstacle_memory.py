"""A short-term obstacle memory: d1..d5 as the nearest obstacle per sector, from the current readings and
the recent hits carried along by odometry (`observation="memory"`).

Five beams see only part of the world, and what the robot passed a moment ago leaves their view after a
turn. The classic answer for ultrasonic robots is a histogram grid in the robot's frame that collects
recent readings (VFH, Borenstein and Koren, 1991). This memory is its smallest form that keeps the paper's
six inputs: every hit of the last `max_age_steps` steps (a fused reading placed at its distance along its
beam, `ugv_gym.hits`) is kept as a point in the odometry frame; at each step the points are brought into
the body frame of the current odometry pose, and d_k becomes the smallest distance from sensor k's mount to
a point in sector k (bearings within +/- `sector_half_width_deg` of the sensor's direction, seen from the
body centre), or the current reading if that is nearer. Points farther than `max_distance_m` from the body
centre are left out. So an obstacle seen before stays in its sector after a turn, and one that drops
between two beams is still there for a few steps.

Odometry (`ugv_gym.hits.Odometry`) is the commanded step along the compass heading; the compass's noise and
bias are the env's, drawn from `env.np_random`, so the memory adds no draws of its own and is deterministic
for a seed. It clears on reset.

Batch-native: every array has a leading robot axis (n), and the state is arrays only (a ring buffer of
points and their step stamps), so the single env (n = 1) and a vector env call the same `ObstacleMemory`.
Units: metres and radians inside, centimetres for readings in and out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ugv_common.config import ConfigError, check_positive, check_range
from ugv_gym.geometry import RobotBody
from ugv_gym.hits import BeamGeometry, Odometry, hit_mask, to_world

_NEVER = np.iinfo(np.int64).min // 2  # the stamp of an empty slot: older than any age limit


@dataclass(frozen=True)
class ObstacleMemoryConfig:
    """Settings of `observation="memory"`.

    Attributes:
        max_age_steps: a hit is forgotten after this many control steps.
        max_distance_m: hits farther than this from the body centre are left out [m].
        max_range_cm: readings at or beyond this are no hits [cm] (the paper's 100 cm domain).
        sector_half_width_deg: half width of each sensor's sector, seen from the body centre [deg]
            (22.5: the five sectors tile the front half and reach 22.5 deg behind each side).
    """

    max_age_steps: int = 20
    max_distance_m: float = 1.0
    max_range_cm: float = 100.0
    sector_half_width_deg: float = 22.5

    def __post_init__(self) -> None:
        if isinstance(self.max_age_steps, bool) or not isinstance(self.max_age_steps, int) or not 1 <= self.max_age_steps <= 1000:
            raise ConfigError(f"memory.max_age_steps: must be an integer in [1, 1000], got {self.max_age_steps!r}")
        check_positive("memory.max_distance_m", self.max_distance_m)
        check_positive("memory.max_range_cm", self.max_range_cm)
        check_range("memory.sector_half_width_deg", self.sector_half_width_deg, 1.0, 90.0)


class ObstacleMemory:
    """The memory of `count` robots (see the module docstring).

    Args:
        body: the robot body (beam mounts).
        config: the memory's settings.
        count: robots (rows of every array).

    Attributes:
        points: (count, capacity, 2) remembered hits [m], odometry frame; capacity = 5 * max_age_steps.
        stamps: (count, capacity) the step each was recorded at (a very old stamp: empty).
        steps: (count,) control steps since each robot's reset.
        odometry: the robots' dead-reckoned poses.
    """

    def __init__(self, body: RobotBody, config: ObstacleMemoryConfig | None = None, count: int = 1):
        self.config = config or ObstacleMemoryConfig()
        self.beams = BeamGeometry(body)
        self.count = count
        groups = len(self.beams.angles_rad)
        self.capacity = groups * self.config.max_age_steps
        self.points = np.zeros((count, self.capacity, 2))
        self.stamps = np.full((count, self.capacity), _NEVER, dtype=np.int64)
        self.steps = np.zeros(count, dtype=np.int64)
        self.odometry = Odometry(count)
        self._half_width = math.radians(self.config.sector_half_width_deg)
        # The beams' directions are evenly spaced (-90 .. 90 deg in the paper's sign, 45 deg apart).
        angles = self.beams.angles_rad
        self._first_angle, self._spacing = float(angles[0]), float((angles[-1] - angles[0]) / (len(angles) - 1))
        if not np.allclose(np.diff(angles), self._spacing):
            raise ValueError("ObstacleMemory: the sensor directions must be evenly spaced")
        self._mount_x, self._mount_y = self.beams.mounts[:, 0], self.beams.mounts[:, 1]
        self._slots = np.arange(groups)[None, :]

    def reset(self, rows, start_xy: np.ndarray, compass_rad: np.ndarray) -> None:
        """Clear the memory of `rows` (a bool mask or indices) and start their odometry at the known start
        positions (k, 2) [m] with the heading their compass reads (k,) [rad]."""
        self.stamps[rows] = _NEVER
        self.steps[rows] = 0
        self.odometry.reset(rows, start_xy, compass_rad)

    def observe(self, distance_cm: np.ndarray, no_reading: np.ndarray | None, compass_rad: np.ndarray,
                advanced_m: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        """One control step of the robots `rows` (indices; None: all): move the odometry, store the new hits,
        read the sectors.

        Args:
            distance_cm: (m, 5) fused distances d1..d5 [cm] before the observation's clip.
            no_reading: (m, 5) the fusion's no-reading flags, or None (ideal sensors).
            compass_rad: (m,) the compass heading after the step [rad].
            advanced_m: (m,) commanded advance of the step just taken [m] (0 right after a reset).
            rows: (m,) which robots these are.

        Returns:
            (m, 5) the nearest obstacle per sector [cm]: the smaller of the reading and the memory.
        """
        rows = np.arange(self.count) if rows is None else np.asarray(rows)
        distance_cm = np.asarray(distance_cm, dtype=float)
        advanced_m = np.asarray(advanced_m, dtype=float)
        moved = advanced_m > 0
        steps = self.steps[rows] = self.steps[rows] + moved
        self.odometry.advance(advanced_m, np.where(moved, compass_rad, self.odometry.poses[rows, 2]), rows)
        hits = hit_mask(distance_cm, no_reading, self.config.max_range_cm)
        # Ring buffer: each step writes its five beams' slots, so a slot is overwritten after max_age_steps.
        slots = (steps[:, None] % self.config.max_age_steps) * self._slots.shape[1] + self._slots
        column = rows[:, None]
        self.points[column, slots] = to_world(self.beams.body_points(np.minimum(distance_cm, 1e6)), self.odometry.poses[rows])
        self.stamps[column, slots] = np.where(hits, steps[:, None], _NEVER)
        return np.minimum(distance_cm, self.sector_distances_cm(rows))

    def sector_distances_cm(self, rows: np.ndarray | None = None) -> np.ndarray:
        """(m, 5) the nearest remembered hit per sector of the robots `rows` (None: all), from each sensor's
        mount [cm] (inf: none).

        Written for few numpy calls (a control step runs it once): the sensors' directions are 45 deg apart,
        so a point's sector is its bearing rounded to the nearest sensor direction.
        """
        rows = np.arange(self.count) if rows is None else np.asarray(rows)
        config = self.config
        poses = self.odometry.poses[rows]
        points, stamps = self.points[rows], self.stamps[rows]
        cos, sin = np.cos(poses[:, 2:3]), np.sin(poses[:, 2:3])
        dx, dy = points[..., 0] - poses[:, 0:1], points[..., 1] - poses[:, 1:2]
        along, across = dx * cos + dy * sin, dy * cos - dx * sin  # body frame: x forward, y left
        bearing = np.arctan2(across, along)  # counter-clockwise from the heading
        first, spacing = self._first_angle, self._spacing
        sector = np.rint((bearing - first) / spacing).astype(np.int64)
        usable = (self.steps[rows, None] - stamps <= config.max_age_steps - 1) & (sector >= 0) & (sector < len(self._mount_x))
        usable &= along * along + across * across <= config.max_distance_m**2
        sector = np.clip(sector, 0, len(self._mount_x) - 1)
        usable &= np.abs(bearing - self.beams.angles_rad[sector]) <= self._half_width
        distance = np.hypot(along - self._mount_x[sector], across - self._mount_y[sector]) * 100.0
        nearest = np.full((len(rows), len(self._mount_x)), np.inf)
        local = np.broadcast_to(np.arange(len(rows))[:, None], sector.shape)
        np.minimum.at(nearest, (local[usable], sector[usable]), distance[usable])
        return nearest
