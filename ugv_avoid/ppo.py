"""The PPO baseline: env wrappers for training on the training seeds, and `PPOController` for evaluation.

PPO sees exactly what the fuzzy controllers see (the six inputs d1..d5 [cm], theta [deg]) and acts on the
same one-dimensional action (TG / 80). `observation="extended"` appends the distance to the goal, a
clearly named separate variant.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import gymnasium as gym
import numpy as np

from ugv_avoid import seeds
from ugv_avoid.ppo_files import LEGACY_FILES, META_FILE, OBSERVATION_SIZES, POLICY_FILE, read_model
from ugv_gym.env_config import EnvConfig

OBSERVATIONS = tuple(OBSERVATION_SIZES)
DISTANCE_SCALE_M = 7.1  # the diagonal of the 5 x 5 m field: the extended input stays within [0, 1]


def training_seed(index: int, count: int, offset: int, resets: int) -> int:
    """The seed of the `resets`-th reset of env (or robot) `index` of `count`: TRAIN[offset + index + resets * count]."""
    return seeds.TRAIN[(offset + index + resets * count) % len(seeds.TRAIN)]


class TrainingSeeds(gym.Wrapper):
    """Reset on the training seeds only: env `index` of `count` takes TRAIN[offset + index + k * count] at its
    k-th reset, so every field PPO learns on is a training field and runs are reproducible."""

    def __init__(self, env: gym.Env, index: int, count: int, offset: int = 0):
        super().__init__(env)
        self.index, self.count, self.offset = index, count, offset
        self.resets = 0

    def set_reset_count(self, resets: int) -> None:
        """Continue the seed schedule after `resets` resets (used when resuming a run)."""
        self.resets = int(resets)

    def reset(self, *, seed=None, options=None):
        seed = training_seed(self.index, self.count, self.offset, self.resets)
        self.resets += 1
        return self.env.reset(seed=seed, options=options)


class ExtendedObservation(gym.ObservationWrapper):
    """Append the distance to the goal (scaled to [0, 1] by the field diagonal) to the six standard inputs."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        low = np.append(env.observation_space.low, 0.0).astype(np.float32)
        high = np.append(env.observation_space.high, 1.0).astype(np.float32)
        self.observation_space = gym.spaces.Box(low, high, dtype=np.float32)

    def observation(self, observation):
        distance = min(self.env.unwrapped.goal_distance_m / DISTANCE_SCALE_M, 1.0)
        return np.append(observation, np.float32(distance)).astype(np.float32)


def make_env(env_config: EnvConfig | Mapping[str, Any], observation: str, index: int = 0, count: int = 1,
             seed_offset: int = 0, train_seeds: bool = True):
    """Build one (wrapped) UGVAvoid-v0 for PPO from its env config (or a mapping of EnvConfig fields)."""
    from ugv_avoid.evaluation import make_env as make_base_env

    env = make_base_env(env_config)
    if train_seeds:
        env = TrainingSeeds(env, index, count, seed_offset)
    if observation == "extended":
        env = ExtendedObservation(env)
    return env


class PPOController:
    """A saved PPO policy behind the common `predict()`; normalises observations with the saved statistics.

    Reads the model folder format of :mod:`ugv_avoid.ppo_files`: no file is unpickled, so a folder from
    someone else cannot run code.

    Args:
        path: a run directory (uses its `best/` model, else `final/`) or a model directory holding
            `controller.json`, `policy.pth` and, for a policy trained on normalised observations,
            `vecnormalize.npz`.
        env: the env the controller acts in (needed for the extended observation).

    Raises:
        ValueError: a missing, corrupt or inconsistent file, naming the file and the field.
    """

    def __init__(self, path: str | Path, env: gym.Env | None = None):
        self.directory = self.resolve(Path(path))
        self.meta, self.policy, self.normalizer = read_model(self.directory)
        self.observation = self.meta.observation  # the policy's inputs: standard, or extended by the goal distance
        self.env_observation = self.meta.env.get("observation", "standard")  # the env's (standard or memory)
        # The actions are fractions of the max_turn_deg of the env it was trained in.
        self.max_turn_deg = self.meta.max_turn_deg
        self.env = env

    @staticmethod
    def resolve(path: Path) -> Path:
        for candidate in (path, path / "best", path / "final"):
            if any((candidate / name).exists() for name in (POLICY_FILE, *LEGACY_FILES)):  # a legacy one: told how to convert
                return candidate
        raise ValueError(f"{path}: no PPO model found (expected {POLICY_FILE} and {META_FILE} there or in best/ or final/)")

    def normalize(self, observation: np.ndarray) -> np.ndarray:
        return observation if self.normalizer is None else self.normalizer(observation)

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        observation = np.asarray(observation, dtype=np.float32)
        if observation.shape[-1:] != (6,) or observation.ndim not in (1, 2):
            raise ValueError(f"observation: expected shape (6,) or (n, 6), got {observation.shape}")
        if not np.all(np.isfinite(observation)):
            raise ValueError("observation: must be finite")
        if self.observation == "extended":
            if self.env is None or observation.ndim != 1:
                raise ValueError("the extended-observation PPO needs its env and one observation at a time")
            distance = min(self.env.unwrapped.goal_distance_m / DISTANCE_SCALE_M, 1.0)
            observation = np.append(observation, np.float32(distance)).astype(np.float32)
        action, _ = self.policy.predict(self.normalize(observation), deterministic=deterministic)
        return np.clip(action, -1.0, 1.0).astype(np.float32), state
