"""The PPO baseline: env wrappers for training on the training seeds, and `PPOController` for evaluation.

PPO sees exactly what the fuzzy controllers see (the six inputs d1..d5 [cm], theta [deg]) and acts on the
same one-dimensional action (TG / 80). `observation="extended"` appends the distance to the goal, a
clearly named separate variant. Two variants give the policy a memory of what it just passed, which six
inputs do not show: frame stacking (`frame_stack`: the last k normalised observations) and a recurrent
policy (`policy="lstm"`, sb3-contrib's RecurrentPPO). Either keeps its memory in `predict`'s state, one row
per robot, so a batched evaluation runs many episodes at once.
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


def training_seed(index: int, count: int, offset: int, resets: int, fields: int = len(seeds.TRAIN)) -> int:
    """The seed of the `resets`-th reset of env (or robot) `index` of `count`: TRAIN[(offset + index + resets *
    count) mod fields], cycling through the first `fields` training fields."""
    return seeds.TRAIN[(offset + index + resets * count) % fields]


class TrainingSeeds(gym.Wrapper):
    """Reset on the training seeds only: env `index` of `count` takes TRAIN[offset + index + k * count] at its
    k-th reset, so every field PPO learns on is a training field and runs are reproducible."""

    def __init__(self, env: gym.Env, index: int, count: int, offset: int = 0, fields: int = len(seeds.TRAIN)):
        super().__init__(env)
        self.index, self.count, self.offset, self.fields = index, count, offset, fields
        self.resets = 0

    def set_reset_count(self, resets: int) -> None:
        """Continue the seed schedule after `resets` resets (used when resuming a run)."""
        self.resets = int(resets)

    def reset(self, *, seed=None, options=None):
        seed = training_seed(self.index, self.count, self.offset, self.resets, self.fields)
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
             seed_offset: int = 0, train_seeds: bool = True, fields: int = len(seeds.TRAIN)):
    """Build one (wrapped) UGVAvoid-v0 for PPO from its env config (or a mapping of EnvConfig fields)."""
    from ugv_avoid.evaluation import make_env as make_base_env

    env = make_base_env(env_config)
    if train_seeds:
        env = TrainingSeeds(env, index, count, seed_offset, fields)
    if observation == "extended":
        env = ExtendedObservation(env)
    return env


def algorithm(policy: str):
    """The SB3 algorithm class of a policy kind ("mlp": PPO, "lstm": sb3-contrib's RecurrentPPO)."""
    if policy == "lstm":
        from sb3_contrib import RecurrentPPO

        return RecurrentPPO
    from stable_baselines3 import PPO

    return PPO


class DeterministicPolicy:
    """An SB3 policy's deterministic action, each robot's row computed on its own (a batch of one).

    torch's float32 matrix kernels round a row differently with the batch it is in (up to 4e-7 here), and a
    policy that steers bang-bang turns that into another trajectory within a few hundred steps: computed as
    a batch of one, an episode gets the same actions whether it runs alone or among 255 others, and the same
    bits as SB3's own `predict` on one observation. Supports SB3's `ActorCriticPolicy` (the action is the
    Gaussian's mean) and sb3-contrib's recurrent one (one LSTM step, then the same layers).
    """

    def __init__(self, policy):
        self.policy = policy
        self._layers = _plain_actor_layers(policy)

    def latent(self, observation):
        policy = self.policy
        return policy.extract_features(observation, policy.pi_features_extractor)

    def act(self, latent):
        return self.policy.action_net(self.policy.mlp_extractor.forward_actor(latent))

    def __call__(self, inputs: np.ndarray) -> np.ndarray:
        """Actions (n, action size) for normalised inputs (n, k)."""
        import torch

        with torch.no_grad():
            x = torch.as_tensor(inputs, dtype=torch.float32)
            if self._layers is None:
                return np.concatenate([self.act(self.latent(x[i:i + 1])).numpy() for i in range(len(x))])
            out = np.empty((len(x), self._layers[-1][1].shape[0]), dtype=np.float32)
            for i in range(len(x)):
                row = x[i:i + 1]
                for function, *parameters in self._layers:
                    row = function(row, *parameters)
                out[i] = row[0].numpy()
            return out

    def recurrent(self, inputs: np.ndarray, hidden: np.ndarray, cell: np.ndarray):
        """(actions, hidden, cell) after one LSTM step; hidden and cell (n, units), zero where an episode starts."""
        import torch

        actions, hiddens, cells = [], [], []
        with torch.no_grad():
            x = torch.as_tensor(inputs, dtype=torch.float32)
            h = torch.as_tensor(hidden, dtype=torch.float32)
            c = torch.as_tensor(cell, dtype=torch.float32)
            for i in range(len(x)):
                out, (h_i, c_i) = self.policy.lstm_actor(self.latent(x[i:i + 1]).unsqueeze(0), (h[None, i:i + 1], c[None, i:i + 1]))
                actions.append(self.act(out[0]).numpy())
                hiddens.append(h_i[0].numpy())
                cells.append(c_i[0].numpy())
        return np.concatenate(actions), np.concatenate(hiddens), np.concatenate(cells)


def _plain_actor_layers(policy) -> list[tuple] | None:
    """The actor of an SB3 `ActorCriticPolicy` whose features are its flat inputs and whose actor is Linear and
    tanh / ReLU layers, as (function, *parameters) calls: the very torch functions its modules call on a row
    (`nn.Linear.forward` is `F.linear`), without the modules' per-call overhead, so the same bits ten times
    faster. None for any other policy (it runs through its modules)."""
    import torch
    from stable_baselines3.common.torch_layers import FlattenExtractor

    if not isinstance(getattr(policy, "pi_features_extractor", None), FlattenExtractor) or hasattr(policy, "lstm_actor"):
        return None
    modules = [*getattr(policy.mlp_extractor, "policy_net", []), policy.action_net]
    layers: list[tuple] = []
    for module in modules:
        if type(module) is torch.nn.Linear:
            layers.append((torch.nn.functional.linear, module.weight, module.bias))
        elif type(module) is torch.nn.Tanh:
            layers.append((torch.tanh,))
        elif type(module) is torch.nn.ReLU:
            layers.append((torch.relu,))
        else:
            return None
    return layers if type(policy.action_net) is torch.nn.Linear else None


class PPOController:
    """A saved PPO policy behind the common `predict()`; normalises observations with the saved statistics.

    Reads the model folder format of :mod:`ugv_avoid.ppo_files`: no file is unpickled, so a folder from
    someone else cannot run code.

    A frame-stacked or recurrent policy keeps its memory in `predict`'s state, one row per robot: the stack
    of the last `frame_stack` normalised observations (M, frame_stack x inputs), or the LSTM's hidden and
    cell state (M, 2, 1, units); `episode_start` clears a robot's row. Deterministic actions are computed
    by `DeterministicPolicy`, a batch of one per robot, so a robot's action does not depend on its batch.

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
        self.policy_kind, self.frame_stack = self.meta.policy, self.meta.frame_stack
        self.deterministic_policy = DeterministicPolicy(self.policy)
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
        """Actions (1,) for one observation (6,), or (n, 1) for (n, 6); the new state (see the class)."""
        observation = np.asarray(observation, dtype=np.float32)
        if observation.shape[-1:] != (6,) or observation.ndim not in (1, 2):
            raise ValueError(f"observation: expected shape (6,) or (n, 6), got {observation.shape}")
        if not np.all(np.isfinite(observation)):
            raise ValueError("observation: must be finite")
        single = observation.ndim == 1
        batch = observation.reshape(-1, 6)
        if self.observation == "extended":
            if self.env is None or not single:
                raise ValueError("the extended-observation PPO needs its env and one observation at a time")
            distance = min(self.env.unwrapped.goal_distance_m / DISTANCE_SCALE_M, 1.0)
            batch = np.append(batch, [[distance]], axis=1).astype(np.float32)
        inputs = self.normalize(batch)
        count = len(inputs)
        starting = np.ones(count, dtype=bool) if episode_start is None or state is None else \
            np.asarray(episode_start, dtype=bool).reshape(count)
        if self.frame_stack > 1:
            stack = np.zeros((count, self.frame_stack * inputs.shape[1]), np.float32) if state is None else \
                np.array(state, dtype=np.float32).reshape(count, -1)
            stack[starting] = 0.0  # VecFrameStack's start of an episode: zeros before the first observation
            state = inputs = np.concatenate([stack[:, inputs.shape[1]:], inputs], axis=1)
        if self.policy_kind == "lstm":
            units = self.policy.lstm_actor.hidden_size
            hidden = np.zeros((count, 2, 1, units), np.float32) if state is None else \
                np.array(state, dtype=np.float32).reshape(count, 2, 1, units)
            hidden[starting] = 0.0  # a new episode starts from a zero state, as RecurrentPPO trains it
            if deterministic:
                action, h, c = self.deterministic_policy.recurrent(inputs, hidden[:, 0, 0], hidden[:, 1, 0])
                state = np.stack([h, c], axis=1)[:, :, None, :]
            else:
                carried = tuple(np.ascontiguousarray(hidden[:, k].transpose(1, 0, 2)) for k in range(2))
                action, (h, c) = self.policy.predict(inputs, state=carried, episode_start=starting, deterministic=False)
                state = np.stack([h, c], axis=0).transpose(2, 0, 1, 3).astype(np.float32)
        elif deterministic:
            action = self.deterministic_policy(inputs)
        else:
            action, _ = self.policy.predict(inputs, deterministic=False)
        action = np.clip(np.asarray(action, np.float32).reshape(count, -1), -1.0, 1.0)
        return (action[0] if single else action), state

