"""Range sensors on the body contour and the compass.

Five sensor groups look at -90, -45, 0, 45 and 90 degrees from the heading (the paper's sign: negative is
left, so d1 is the left sensor). Each sits where a ray from the body centre in its direction leaves the body
rectangle, so its reading is the gap between the body and the obstacle in that direction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ugv_gym.geometry import RobotBody
from ugv_gym.kinematics import Pose

SENSOR_ANGLES_DEG = (-90.0, -45.0, 0.0, 45.0, 90.0)
SENSOR_NAMES = ("d1_left", "d2_left_front", "d3_front", "d4_right_front", "d5_right")


@dataclass(frozen=True)
class SensorMounts:
    """Body-frame mount points [m] and beam directions [rad, counter-clockwise from the heading]."""

    positions: tuple[tuple[float, float], ...]
    angles_rad: tuple[float, ...]

    @classmethod
    def on_contour(cls, body: RobotBody, angles_deg: tuple[float, ...] = SENSOR_ANGLES_DEG) -> "SensorMounts":
        # Paper angles are clockwise-positive; body-frame angles are counter-clockwise.
        angles = tuple(-math.radians(a) for a in angles_deg)
        return cls(tuple(body.contour_point(a) for a in angles), angles)

    def world_rays(self, pose: Pose) -> tuple[list[tuple[float, float]], list[tuple[float, float]]]:
        """Origins [m] and unit directions of the beams in the world frame, one (x, y) pair per sensor."""
        cos, sin = math.cos(pose.heading), math.sin(pose.heading)
        origins = [(pose.x + px * cos - py * sin, pose.y + px * sin + py * cos) for px, py in self.positions]
        directions = [(math.cos(a + pose.heading), math.sin(a + pose.heading)) for a in self.angles_rad]
        return origins, directions


@dataclass
class Measurement:
    """What the sensor suite reports for one control step.

    Attributes:
        distances_cm: (5,) distance per group [cm], d1..d5, before clipping to the observation range.
        heading_rad: heading as the compass reads it [rad, counter-clockwise from +x].
        true_distances_m: (5,) exact beam distances [m] (for info and metrics, never for controllers).
        details: per-sensor extras for `info` (raw readings, validity, fusion weights, ...).
    """

    distances_cm: np.ndarray
    heading_rad: float
    true_distances_m: np.ndarray
    details: dict[str, Any] = field(default_factory=dict)


class IdealSensors:
    """Exact ray distances from the five mount points and a perfect compass (for ablations and tests).

    Args:
        body: robot body, for the mount points.
        max_range_m: beam length; nothing within it reads as this value [m].
    """

    def __init__(self, body: RobotBody, max_range_m: float):
        self.mounts = SensorMounts.on_contour(body)
        self.max_range_m = max_range_m

    def reset(self, rng: np.random.Generator) -> None:
        """Start an episode (ideal sensors keep no state and draw nothing)."""

    def measure(self, world, pose: Pose, rng: np.random.Generator) -> Measurement:
        origins, directions = self.mounts.world_rays(pose)
        distances_m, _ = world.cast_rays(origins, directions, self.max_range_m)
        return Measurement(distances_m * 100.0, pose.heading, distances_m)
