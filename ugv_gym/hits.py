"""Where a range reading puts an obstacle, and where the robot thinks it is: shared by the sensed-map
teacher (`ugv_gym.sensed_expert`) and the obstacle memory (`ugv_gym.obstacle_memory`), so that both know
the same things.

Batch-native: every function takes arrays with a leading axis (an env axis, or any number of rows), so the
single env, a vector env and the teacher call the same code.

A group's fused distance d [cm] is a *hit* at d along the group's beam from its mount point when
- d is below `max_range_cm` (a timeout or a far reading is no obstacle), and
- the fusion had a reading, or its out-of-range evidence says "nearer than the infrared's window"
  (`fusion_no_reading` with d <= `near_evidence_cm`): that is still an obstacle, just not a precise one.
  Other no-reading values (the infrared's "beyond 80 cm", a held value) are not hits.

Odometry (`Odometry`): the robot knows its start pose, the commanded step length and its compass, so its
dead-reckoned position advances by the commanded step along the compass heading read after the step (the
robot turns in place first, and samples standing still). The compass's noise and per-episode bias are the
env's; a hit placed by odometry inherits them, a hit placed by the true pose does not.

Units: metres and radians (counter-clockwise from +x) for poses and points, centimetres for readings.
"""

from __future__ import annotations

import numpy as np

from ugv_gym.geometry import RobotBody
from ugv_gym.sensors import SensorMounts

#: A fused value at or below this with `fusion_no_reading` is the infrared's "nearer than 10 cm" evidence.
NEAR_EVIDENCE_CM = 10.0


def hit_mask(distance_cm: np.ndarray, no_reading: np.ndarray | None, max_range_cm: float,
             near_evidence_cm: float = NEAR_EVIDENCE_CM) -> np.ndarray:
    """(..., 5) bool: which fused readings are obstacle hits (see the module docstring).

    Args:
        distance_cm: (..., 5) fused distances [cm], before the observation's clip.
        no_reading: (..., 5) the fusion's `fusion_no_reading` flags, or None (ideal sensors: always a reading).
        max_range_cm: readings at or beyond this are not hits [cm].
        near_evidence_cm: a no-reading value at or below this still is a hit [cm].
    """
    distance_cm = np.asarray(distance_cm, dtype=float)
    hits = distance_cm < max_range_cm
    if no_reading is not None:
        hits &= ~np.asarray(no_reading, dtype=bool) | (distance_cm <= near_evidence_cm)
    return hits


class BeamGeometry:
    """The five beams of the body as arrays: mount points and unit directions in the body frame.

    Args:
        body: the robot body (mount points lie on its contour, `ugv_gym.sensors.SensorMounts`).
    """

    def __init__(self, body: RobotBody):
        mounts = SensorMounts.on_contour(body)
        self.mounts = np.array(mounts.positions, dtype=float)  # (5, 2) [m]
        angles = np.array(mounts.angles_rad, dtype=float)
        self.angles_rad = angles  # (5,) counter-clockwise from the heading
        self.directions = np.column_stack([np.cos(angles), np.sin(angles)])  # (5, 2)

    def body_points(self, distance_cm: np.ndarray) -> np.ndarray:
        """(..., 5) distances [cm] -> (..., 5, 2) hit points [m] in the body frame (x forward, y left)."""
        distance_m = np.asarray(distance_cm, dtype=float)[..., None] / 100.0
        return self.mounts + distance_m * self.directions

    def world_beams(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(n, 3) poses [x m, y m, heading rad] -> origins (n, 5, 2) [m] and unit directions (n, 5, 2)."""
        return to_world(self.mounts[None], poses), rotate(self.directions[None], np.asarray(poses, float)[:, 2])


def rotate(vectors: np.ndarray, angle_rad: np.ndarray) -> np.ndarray:
    """(n, k, 2) vectors rotated counter-clockwise by (n,) angles [rad]."""
    cos, sin = np.cos(angle_rad)[:, None], np.sin(angle_rad)[:, None]
    x, y = vectors[..., 0], vectors[..., 1]
    rotated_x = x * cos - y * sin
    out = np.empty(rotated_x.shape + (2,), dtype=rotated_x.dtype)  # np.stack's result, without its overhead
    out[..., 0] = rotated_x
    out[..., 1] = x * sin + y * cos
    return out


def to_world(points_body: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """(n, k, 2) body-frame points and (n, 3) poses -> (n, k, 2) world points [m]."""
    poses = np.asarray(poses, dtype=float)
    return rotate(np.broadcast_to(points_body, (len(poses), *np.shape(points_body)[1:])), poses[:, 2]) + poses[:, None, :2]


class Odometry:
    """Dead reckoning for n robots: the commanded step along the compass heading (see the module docstring).

    Attributes:
        poses: (n, 3) estimated [x m, y m, heading rad] in the world frame (the start pose is known).
    """

    def __init__(self, count: int = 1):
        self.poses = np.zeros((count, 3))

    def reset(self, rows: np.ndarray, start_poses: np.ndarray, compass_rad: np.ndarray) -> None:
        """Start the episodes of `rows` (bool (n,) or indices) at their known start poses [x, y, -], with the
        heading their compass reads."""
        self.poses[rows, :2] = np.asarray(start_poses, float)[..., :2]
        self.poses[rows, 2] = compass_rad

    def advance(self, step_length_m: np.ndarray, compass_rad: np.ndarray, rows=slice(None)) -> None:
        """One control step of `rows`: the robot turned in place, advanced `step_length_m` [m] and now reads
        `compass_rad` [rad] (the heading it advanced along)."""
        compass_rad = np.asarray(compass_rad, dtype=float)
        step = np.asarray(step_length_m, dtype=float)
        self.poses[rows, 0] += step * np.cos(compass_rad)
        self.poses[rows, 1] += step * np.sin(compass_rad)
        self.poses[rows, 2] = compass_rad
