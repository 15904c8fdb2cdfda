"""The goal of an episode, for a batch of robots: how far it is, where it lies, whether it is reached; and
the safety cost of a step (`info["cost"]`), which both envs report alike.

Two modes (`EnvConfig.goal_mode`):

- "point": reach the layout's goal point; the distance is the centre's straight-line distance to it [m];
- "heading": the paper's real-robot run: hold `goal_heading_deg` and reach the far side of the field; the
  distance is the one to the field wall ahead along the goal heading [m], and the goal counts as reached
  within `far_side_margin_m` of it.

Positions are arrays (M,) [m] (the single env passes one robot); goal points (M, 2) and field sizes (M, 2)
[m] are per robot, since every robot of the vector env has its own layout.
"""

from __future__ import annotations

import math

import numpy as np

from ugv_gym.kinematics import relative_bearing_deg


def goal_distance_m(x: np.ndarray, y: np.ndarray, goal_xy: np.ndarray, field_size: np.ndarray, mode: str,
                    goal_heading_deg: float) -> np.ndarray:
    """Point mode: centre to goal [m]. Heading mode: distance to the field wall ahead along the goal heading [m]."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if mode == "point":
        return np.hypot(goal_xy[:, 0] - x, goal_xy[:, 1] - y)
    direction = math.radians(goal_heading_deg)
    cos, sin = math.cos(direction), math.sin(direction)
    limit = np.full(x.shape, np.inf)
    if cos > 1e-9:
        limit = np.minimum(limit, (field_size[:, 0] - x) / cos)
    elif cos < -1e-9:
        limit = np.minimum(limit, -x / cos)
    if sin > 1e-9:
        limit = np.minimum(limit, (field_size[:, 1] - y) / sin)
    elif sin < -1e-9:
        limit = np.minimum(limit, -y / sin)
    return np.maximum(0.0, limit)


def goal_reached(distance_m: np.ndarray, mode: str, goal_radius_m: float, far_side_margin_m: float) -> np.ndarray:
    """Whether each robot has reached its goal, from `goal_distance_m`."""
    return np.asarray(distance_m) <= (goal_radius_m if mode == "point" else far_side_margin_m)


def goal_bearing_deg(x: np.ndarray, y: np.ndarray, heading_rad: np.ndarray, goal_xy: np.ndarray, mode: str,
                     goal_heading_deg: float) -> np.ndarray:
    """Bearing of the goal point (or, in heading mode, of the goal heading) relative to each heading [deg],
    negative = left; `heading_rad` is the heading the robot believes (the compass's, with realistic sensors)."""
    if mode == "point":
        direction = np.arctan2(goal_xy[:, 1] - np.asarray(y, dtype=float), goal_xy[:, 0] - np.asarray(x, dtype=float))
    else:
        direction = np.full(np.shape(x), math.radians(goal_heading_deg))
    return relative_bearing_deg(np.asarray(heading_rad, dtype=float), direction)


def step_cost(collided, clearance_m, cost_clearance_m: float = 0.0):
    """The safety cost of one step: 1 with a contact; else, below `cost_clearance_m` > 0 of clearance,
    `(cost_clearance_m - clearance_m) / cost_clearance_m`; else 0. Elementwise over arrays (the vector env)."""
    near = (np.clip((cost_clearance_m - np.asarray(clearance_m, dtype=float)) / cost_clearance_m, 0.0, None)
            if cost_clearance_m > 0.0 else 0.0)
    return np.where(collided, 1.0, near)
