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
points and their step stamps), so the single env (n = 1) and a vector env call the same `ObstacleMemory`;
a step is two numba kernels over the robots observed (`_remember`, `_nearest_per_sector`). Units: metres and radians inside, centimetres for readings in and out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ugv_common.config import ConfigError, check_positive, check_range
from ugv_gym.geometry import RobotBody
from ugv_gym.hits import BeamGeometry, Odometry, hit_mask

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
        rows = np.arange(self.count) if rows is None else np.asarray(rows, dtype=np.int64)
        distance_cm = np.ascontiguousarray(distance_cm, dtype=float)
        hits = hit_mask(distance_cm, no_reading, self.config.max_range_cm)
        _remember(rows, distance_cm, hits, np.asarray(compass_rad, dtype=float), np.asarray(advanced_m, dtype=float),
                  self.points, self.stamps, self.steps, self.odometry.poses, self.beams.mounts, self.beams.directions,
                  self.config.max_age_steps, _NEVER)
        return np.minimum(distance_cm, self.sector_distances_cm(rows))

    def sector_distances_cm(self, rows: np.ndarray | None = None) -> np.ndarray:
        """(m, 5) the nearest remembered hit per sector of the robots `rows` (None: all), from each sensor's
        mount [cm] (inf: none)."""
        rows = np.arange(self.count) if rows is None else np.asarray(rows, dtype=np.int64)
        config = self.config
        return _nearest_per_sector(rows, self.points, self.stamps, self.steps, self.odometry.poses, self.beams.mounts,
                                   self.beams.angles_rad, config.max_age_steps, config.max_distance_m, self._half_width,
                                   self._first_angle, self._spacing)


# The two kernels of a step, compiled (a step runs each once; in numpy they were about 40 small array calls,
# whose overhead, not their arithmetic on 100 slots, made the memory cost twice the sensors' step).
@njit(cache=True)
def _remember(rows, distance_cm, hits, compass_rad, advanced_m, points, stamps, steps, poses, mounts, directions,
              max_age, never):
    """Advance the odometry of the robots `rows` by their commanded step along the compass heading, and write
    each one's five beam hits (placed by the odometry pose) into its ring buffer's slots of this step."""
    groups = mounts.shape[0]
    for r in range(len(rows)):
        n = rows[r]
        if advanced_m[r] > 0:
            steps[n] += 1
            poses[n, 0] += advanced_m[r] * np.cos(compass_rad[r])
            poses[n, 1] += advanced_m[r] * np.sin(compass_rad[r])
            poses[n, 2] = compass_rad[r]
        cos, sin = np.cos(poses[n, 2]), np.sin(poses[n, 2])
        base = (steps[n] % max_age) * groups
        for g in range(groups):
            reach_m = min(distance_cm[r, g], 1e6) / 100.0
            bx = mounts[g, 0] + reach_m * directions[g, 0]
            by = mounts[g, 1] + reach_m * directions[g, 1]
            points[n, base + g, 0] = bx * cos - by * sin + poses[n, 0]
            points[n, base + g, 1] = bx * sin + by * cos + poses[n, 1]
            stamps[n, base + g] = steps[n] if hits[r, g] else never


@njit(cache=True)
def _nearest_per_sector(rows, points, stamps, steps, poses, mounts, angles, max_age, max_distance_m, half_width,
                        first_angle, spacing):
    """(m, 5) the nearest live remembered point in each sensor's sector of the robots `rows` [cm] (inf: none).

    A point's sector is its bearing from the body centre rounded to the nearest sensor direction (the five are
    evenly spaced); it counts if within `half_width` of that direction and `max_distance_m` of the centre, and
    its distance is taken from that sensor's mount."""
    groups = mounts.shape[0]
    out = np.full((len(rows), groups), np.inf)
    for r in range(len(rows)):
        n = rows[r]
        cos, sin = np.cos(poses[n, 2]), np.sin(poses[n, 2])
        for j in range(points.shape[1]):
            if steps[n] - stamps[n, j] > max_age - 1:
                continue
            dx, dy = points[n, j, 0] - poses[n, 0], points[n, j, 1] - poses[n, 1]
            along, across = dx * cos + dy * sin, dy * cos - dx * sin  # body frame: x forward, y left
            if along * along + across * across > max_distance_m * max_distance_m:
                continue
            bearing = np.arctan2(across, along)  # counter-clockwise from the heading
            sector = int(np.rint((bearing - first_angle) / spacing))
            if sector < 0 or sector >= groups or abs(bearing - angles[sector]) > half_width:
                continue
            distance = np.hypot(along - mounts[sector, 0], across - mounts[sector, 1]) * 100.0
            if distance < out[r, sector]:
                out[r, sector] = distance
    return out
