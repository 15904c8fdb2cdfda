"""The observation every controller sees, built in one place for the single env, the vector env and the replay
of sensor logs: [d1..d5, theta] as float32.

- d1..d5: the distance each sensor group reports [cm] (fused, or exact with ideal sensors), clipped to the
  paper's 0..100 domain (section 3.2.1), read in cm (docs/design.md 5.1); farther readings are treated as 100;
- theta: the bearing of the goal relative to the heading [deg], negative = left (the paper's sign), in
  [-180, 180).

With `observation="memory"` d1..d5 are instead the nearest obstacle per sector, from the readings and the
recent hits carried along by odometry (`Observer`, `ugv_gym.obstacle_memory`). `observation="route"` keeps
those d1..d5 and makes theta the bearing of the point `lookahead_m` (0.25 m) along the cheapest route to the
goal over the robot's own sensed map (`ugv_gym.sensed_route`: every reading of the episode placed by the
memory's odometry; unknown space free, the field's walls known), with the sensed-map teacher's planner
settings (`ugv_gym.sensed_expert.SensedExpertConfig`). Five beams cannot tell which side of an obstacle the
route passes; this input can.
"""

from __future__ import annotations

from typing import Sequence

import gymnasium as gym
import numpy as np

from ugv_gym.hits import hit_mask
from ugv_gym.obstacle_memory import ObstacleMemory
from ugv_gym.route_batch import RouteBatch
from ugv_gym.sensed_expert import SensedExpertConfig
from ugv_gym.sensed_route import SensedRoute

OBS_DISTANCE_MAX_CM = 100.0  # the paper's 0..100 domain (3.2.1), in cm (docs/design.md 5.1); farther reads 100
OBS_BEARING_MAX_DEG = 180.0
GROUPS = 5


def observation_space() -> gym.spaces.Box:
    """`Box(float32, (6,))`: five distances in 0..100 cm, then the bearing in -180..180 deg."""
    low = np.array([0.0] * GROUPS + [-OBS_BEARING_MAX_DEG], dtype=np.float32)
    high = np.array([OBS_DISTANCE_MAX_CM] * GROUPS + [OBS_BEARING_MAX_DEG], dtype=np.float32)
    return gym.spaces.Box(low, high, dtype=np.float32)


def build_observations(distances_cm: np.ndarray, bearings_deg: np.ndarray) -> np.ndarray:
    """Observations (M, 6) float32 from the distances per group (M, 5) [cm] and the goal bearings (M,) [deg]."""
    distances_cm = np.asarray(distances_cm, dtype=float).reshape(-1, GROUPS)
    observations = np.empty((len(distances_cm), GROUPS + 1), dtype=np.float32)
    observations[:, :GROUPS] = np.clip(distances_cm, 0.0, OBS_DISTANCE_MAX_CM)
    observations[:, GROUPS] = np.asarray(bearings_deg, dtype=float).reshape(-1)
    return observations


class Observer:
    """Builds the observations of `count` robots step after step: the readings as they are
    (`observation="standard"`), or the nearest obstacle per sector from the readings and the obstacle memory
    (`observation="memory"`, `ugv_gym.obstacle_memory`), and with `observation="route"` also the bearing
    of each robot's route (`ugv_gym.sensed_route`) as theta. The single env (count 1) and the vector env both
    observe through it, so their observations agree.

    Args:
        config: the env config (`observation`, `memory`, the body).
        count: robots.
    """

    def __init__(self, config, count: int = 1):
        self.body = config.robot_body
        uses_memory = config.observation in ("memory", "route")
        self.memory = ObstacleMemory(self.body, config.memory, count) if uses_memory else None
        #: The robots' route planners (`observation="route"`; stepped in one call), else None.
        self.route_batch = RouteBatch(count) if config.observation == "route" else None
        self.route_config = SensedExpertConfig()

    @property
    def routes(self) -> list[SensedRoute | None] | None:
        """Each robot's route planner of its current episode (`observation="route"`), else None."""
        return None if self.route_batch is None else self.route_batch.routes

    def observe(self, rows: np.ndarray, distances_cm: np.ndarray, no_reading: np.ndarray | None, compass_rad: np.ndarray,
                bearings_deg: np.ndarray, start_xy: np.ndarray, advanced_m: np.ndarray, fresh: np.ndarray,
                layouts: Sequence | None = None) -> np.ndarray:
        """Observations (M, 6) float32 of robots `rows` (M,) after a reset or a step.

        Args:
            rows: the robots observed (indices).
            distances_cm: (M, 5) fused distances [cm], before the clip.
            no_reading: (M, 5) the fusion's no-reading flags, or None (ideal sensors).
            compass_rad: (M,) the compass heading [rad].
            bearings_deg: (M,) the goal bearing [deg].
            start_xy: (M, 2) each robot's known start position [m] (read where `fresh`).
            advanced_m: (M,) the commanded advance of the step just taken [m] (ignored where `fresh`).
            fresh: (M,) bool: the robot was just reset (its memory clears and its odometry starts).
            layouts: (M,) each robot's field (its size and goal; read where `fresh`), for `observation="route"`.
        """
        readings_cm = distances_cm
        if self.memory is not None:
            rows, fresh = np.asarray(rows), np.asarray(fresh, dtype=bool)
            if fresh.any():
                self.memory.reset(rows[fresh], start_xy[fresh], compass_rad[fresh])
            distances_cm = self.memory.observe(distances_cm, no_reading, compass_rad, np.where(fresh, 0.0, advanced_m), rows)
        if self.route_batch is not None:
            bearings_deg = self._route_bearings(rows, readings_cm, no_reading, compass_rad, fresh, layouts)
        return build_observations(distances_cm, bearings_deg)

    def _route_bearings(self, rows, readings_cm, no_reading, compass_rad, fresh, layouts) -> np.ndarray:
        """(M,) the bearing of each robot's pursuit point [deg], after adding this step's readings to its map at
        its odometry pose (the memory's: the commanded steps along the compass heading from the known start)."""
        if layouts is None:
            raise ValueError("observation 'route': the observer needs each robot's layout (its field and goal)")
        readings_cm = np.asarray(readings_cm, dtype=float).reshape(-1, GROUPS)
        hits = hit_mask(readings_cm, no_reading, self.route_config.max_range_cm)
        compass_rad = np.asarray(compass_rad, dtype=float).reshape(-1)
        rows = np.asarray(rows)
        batch = self.route_batch
        for j, row in enumerate(rows.tolist()):
            if fresh[j] or batch.routes[row] is None:
                layout, route = layouts[j], batch.routes[row]
                if route is not None and route.batchable and route.map.width_m == layout.width and route.map.height_m == layout.height:
                    route.restart(layout.goal)  # a field of the same size: the same arrays, cleared
                else:
                    batch.start(row, SensedRoute(layout.width, layout.height, layout.goal, self.body, self.route_config))
        poses = self.memory.odometry.poses[rows]
        # numpy's cosine and sine, as `SensedMap.add_readings` takes them, in one call for all robots
        return batch.step_bearings(rows, poses[:, 0], poses[:, 1], compass_rad, np.cos(compass_rad), np.sin(compass_rad),
                                   readings_cm, hits)
