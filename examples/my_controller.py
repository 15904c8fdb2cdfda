"""A user's own controller for ugv-benchmark: any object with the stable-baselines3 `predict()` call.

    ugv-benchmark --controllers mine=my_controller:GapFollower,fnn --scenarios paper,random:20

(run from this folder, or put it on PYTHONPATH). `GapFollower` is a class taking the env, so the benchmark
builds one per env (a factory); `controller` below is a ready object, used as `my_controller:controller`.
"""
import numpy as np

BEARINGS_DEG = np.array([-90.0, -45.0, 0.0, 45.0, 90.0])  # d1..d5, negative = left (the env's convention)


class GapFollower:
    """Head for the goal; when something is near ahead, turn toward the most open of the five directions."""

    def __init__(self, env=None, near_cm: float = 45.0):
        self.max_turn_deg = env.unwrapped.config.max_turn_deg if env is not None else 80.0
        self.near_cm = near_cm

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        distances_cm, goal_bearing_deg = observation[:5], float(observation[5])
        turn_deg = goal_bearing_deg
        if distances_cm[1:4].min() < self.near_cm:
            # Prefer open directions close to the goal's bearing.
            score = distances_cm - 0.2 * np.abs(BEARINGS_DEG - goal_bearing_deg)
            turn_deg = BEARINGS_DEG[int(np.argmax(score))]
        return np.array([np.clip(turn_deg / self.max_turn_deg, -1.0, 1.0)], dtype=np.float32), state


controller = GapFollower()
