"""The observation every controller sees, built in one place for the single env, the vector env and the replay
of sensor logs: [d1..d5, theta] as float32.

- d1..d5: the distance each sensor group reports [cm] (fused, or exact with ideal sensors), clipped to the
  paper's 0..100 domain (section 3.2.1), read in cm (docs/design.md 5.1); farther readings are treated as 100;
- theta: the bearing of the goal relative to the heading [deg], negative = left (the paper's sign), in
  [-180, 180).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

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
