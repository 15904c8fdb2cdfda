"""stable-baselines3 on the native vector env: `SB3VecEnv` is an SB3 `VecEnv` over `UGVAvoidVectorEnv`.

Any SB3 algorithm trains on it directly (wrap it in `VecMonitor` for episode statistics and `VecNormalize` as
usual). It runs the vector env in Gymnasium's SAME_STEP auto-reset mode, which is SB3's convention: the
observation returned for a robot whose episode just ended is its next episode's first, and the last one is
in that robot's info as `terminal_observation`, with `TimeLimit.truncated` set when the time limit (not a
collision or the goal) ended it. The per-robot infos carry only those keys plus `reached_goal`, `collision`
and `distance_to_goal_m` (building all of the vector info's keys per robot would cost more than the step).

`training_vec_env` builds the env `train-ppo` uses by default: robot i of n walks the same disjoint schedule
of training fields as `ugv_avoid.ppo.TrainingSeeds` gives env i of n.
"""

from __future__ import annotations

from functools import partial
from typing import Any, Mapping, Sequence

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from ugv_avoid import seeds
from ugv_avoid.ppo import DISTANCE_SCALE_M, training_seed
from ugv_gym.env_config import EnvConfig
from ugv_gym.vector_env import UGVAvoidVectorEnv

INFO_KEYS = ("reached_goal", "collision", "distance_to_goal_m")


class SB3VecEnv(VecEnv):
    """An SB3 VecEnv over the native vector env.

    Args:
        env: a `UGVAvoidVectorEnv` built with `autoreset_mode="SameStep"`.
        extended_observation: append the distance to the goal, scaled to [0, 1] by the field diagonal (the
            `observation: extended` variant of `ugv_avoid.ppo.ExtendedObservation`).
    """

    def __init__(self, env: UGVAvoidVectorEnv, extended_observation: bool = False):
        if env.autoreset_mode != AutoresetMode.SAME_STEP:
            raise ValueError(f"SB3VecEnv needs the vector env in SAME_STEP auto-reset mode (SB3's convention), got {env.autoreset_mode}")
        self.env = env
        self.extended_observation = extended_observation
        space = env.single_observation_space
        if extended_observation:
            space = gym.spaces.Box(np.append(space.low, 0.0).astype(np.float32), np.append(space.high, 1.0).astype(np.float32),
                                   dtype=np.float32)
        super().__init__(env.num_envs, space, env.single_action_space)
        self._actions: np.ndarray | None = None

    def _observations(self, observations: np.ndarray, goal_distance_m: np.ndarray) -> np.ndarray:
        if not self.extended_observation:
            return observations
        scaled = np.minimum(goal_distance_m / DISTANCE_SCALE_M, 1.0).astype(np.float32)
        return np.concatenate([observations, scaled[:, None]], axis=1)

    def reset(self) -> np.ndarray:
        seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        observations, info = self.env.reset(seed=seeds)
        self._reset_seeds()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return self._observations(observations, info["distance_to_goal_m"])

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=np.float32).reshape(self.num_envs, -1)

    def step_wait(self):
        observations, rewards, terminated, truncated, info = self.env.step(self._actions)
        dones = terminated | truncated
        # INFO_KEYS as dict literals of plain Python values: three times cheaper than a comprehension over
        # the keys picking numpy scalars (about 0.3 ms a step at 256 robots).
        reached, collision, distance = (info[key].tolist() for key in INFO_KEYS)
        infos: list[dict[str, Any]] = [{"reached_goal": r, "collision": c, "distance_to_goal_m": d}
                                       for r, c, d in zip(reached, collision, distance)]
        if dones.any():
            final = info["final_info"]
            final_obs = self._observations(info["final_obs"], final["distance_to_goal_m"])
            for i in np.flatnonzero(dones):
                infos[i] = {key: final[key][i] for key in INFO_KEYS}
                infos[i]["terminal_observation"] = final_obs[i]
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        return self._observations(observations, info["distance_to_goal_m"]), rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        self.env.close()

    # -- attributes: the vector env's per-robot state, as SB3 asks for it per env ---------------------------
    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        value = getattr(self.env, attr_name)
        if isinstance(value, np.ndarray) and value.shape[:1] == (self.num_envs,):
            return [value[i].item() if value.ndim == 1 else value[i] for i in self._get_indices(indices)]
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        current = getattr(self.env, attr_name)
        if isinstance(current, np.ndarray) and current.shape[:1] == (self.num_envs,):
            for i in self._get_indices(indices):
                current[i] = value
        else:
            setattr(self.env, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        if method_name == "set_reset_count":  # ugv_avoid.ppo.TrainingSeeds' resume hook, per robot
            self.set_attr("resets", int(method_args[0]), indices)
            return [None for _ in self._get_indices(indices)]
        method = getattr(self.env, method_name)
        return [method(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        raise NotImplementedError("the vector env does not render; render one robot with gym.make('UGVAvoid-v0', render_mode=...)")


def training_vec_env(env: EnvConfig | Mapping[str, Any], observation: str, count: int, seed_offset: int = 0,
                     fields: int = len(seeds.TRAIN), robots: range | None = None, workers: int = 1) -> VecEnv:
    """The vector env `train-ppo` trains on: `count` robots on the training fields' disjoint schedules.

    Args:
        env: the env config, or a mapping of `EnvConfig` settings.
        fields: the schedules cycle through the first `fields` training fields (`training_seed`).
        robots: only these of the `count` robots, each on its own schedule (a shard of `ShardedVecEnv`;
            default: all).
        workers: > 1: the robots split over this process and `workers - 1` worker processes, stepped at once
            (`ShardedVecEnv`, the same rollouts bit for bit); 1: an `SB3VecEnv` in this process.
    """
    if workers > 1:
        from ugv_avoid.sharded_vec_env import ShardedVecEnv, robot_shards

        robots = range(count) if robots is None else robots
        return ShardedVecEnv([partial(training_vec_env, env, observation, count, seed_offset, fields,
                                      robots[shard.start:shard.stop]) for shard in robot_shards(len(robots), workers)])
    settings = {"config": env} if isinstance(env, EnvConfig) else dict(env)
    robots = range(count) if robots is None else robots
    vector = UGVAvoidVectorEnv(len(robots), autoreset_mode=AutoresetMode.SAME_STEP,
                               seed_schedule=lambda robot, resets: training_seed(robots[robot], count, seed_offset, resets, fields),
                               **settings)
    return SB3VecEnv(vector, extended_observation=observation == "extended")
