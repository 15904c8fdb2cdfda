"""Seeded episodes run batched on the native vector env, measured exactly as `ugv_avoid.evaluation.run_episode`.

`run_batch(controller, episodes, env_overrides, robots)` runs each (seed, layout) episode on a robot of one
`UGVAvoidVectorEnv` (auto-reset disabled: a robot that finishes takes the next episode of the list), asks
the controller for all running robots at once (`predict(obs (M, 6), state, episode_start)`; a recurrent
state with the robot axis first, like the FNN's steering memory, is kept per robot) and returns one
`EpisodeResult` per episode, in the order given, computed by the same `episode_result` as the per-episode
loop. An episode's result does not depend on which robot ran it or how many ran beside it (each robot's
generator is seeded by its episode's seed), so `robots` only changes the speed; with ideal sensors the
results equal the pymunk env's up to the vector env's equivalence (see tests/ugv_gym/test_vector_env.py).
`median_latency_us` is the wall time of one batched `predict` call divided by the robots it served. The env
observes as the controller reads (`ugv_avoid.evaluation.observation_of`: the obstacle memory for a model
trained on it). `before_predict` lets a caller see each step's robots before the controller acts: the
imitation datasets label them with one teacher per robot there (`ugv_avoid.datasets`).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any, Callable, Mapping, Sequence

import numpy as np
from gymnasium.vector import AutoresetMode

from ugv_avoid.evaluation import Controller, EpisodeResult, check_action_scale, episode_result, observation_of
from ugv_gym.env_config import EnvConfig
from ugv_gym.layout import Layout
from ugv_gym.vector_env import UGVAvoidVectorEnv

MAX_ROBOTS = 256  # robots stepped at once beyond which a batch only adds memory (the kernels' cost per robot is flat)
Episode = tuple[int | None, Any]  # (seed, layout: a Layout, a layout mapping, or None for the scenario's)
#: `before_predict(env, robots, episodes, observations)`: the running robots' indices (M,), the index in the
#: episode list of the episode each runs (M,), and their observations (M, 6), before `predict` sees them.
BeforePredict = Callable[[UGVAvoidVectorEnv, np.ndarray, np.ndarray, np.ndarray], None]


def can_batch(controller: Any) -> bool:
    """Whether `controller` is known to act on a batch of observations alone, its memory (if any) in an array
    with the robot axis first: the fuzzy controllers and FNNs, and the project's PPO on the standard or memory
    observation. The experts read the true state of the one env they are bound to (`bound_to_env`: the
    benchmark runs them per robot); the benchmark runs the rest episode by episode: the extended-observation
    PPO reads its goal distance, and a user's controller may take one observation at a time."""
    from fnn_torch.behaviour import BehaviourFusionFNN
    from fnn_torch.policy import DeflectionPolicy
    from ugv_avoid.ppo import PPOController

    if isinstance(controller, PPOController):
        return controller.observation == "standard"
    return isinstance(controller, (DeflectionPolicy, BehaviourFusionFNN))


def bound_to_env(controller: Any) -> bool:
    """Whether `controller` steers the one env it was built on, reading its true state or its readings (the
    planning experts): the benchmark runs one per robot of the vector env (`PerRobot`)."""
    from ugv_gym.expert import ExpertController
    from ugv_gym.sensed_expert import SensedExpertController

    return isinstance(controller, (ExpertController, SensedExpertController))


class PerRobot:
    """Controllers bound to one env each, run on the robots of one vector env.

    `make(view)` builds the controller of one robot from its view (`UGVAvoidVectorEnv.robot(i)`, the single
    env's attributes for that robot); a robot keeps its controller across the episodes it runs, which is safe
    because the experts start afresh at `episode_start` (as they do when reused in one single env).

    Args:
        make: view -> controller (e.g. `lambda view: build_controller("expert", view)`).
        max_turn_deg: the controllers' action scale, checked against the env's (None: not checked).
    """

    observation = "standard"

    def __init__(self, make: Callable[[Any], Controller], max_turn_deg: float | None = None):
        self.make = make
        if max_turn_deg is not None:
            self.max_turn_deg = float(max_turn_deg)
        self._env: UGVAvoidVectorEnv | None = None
        self._controllers: dict[int, Controller] = {}

    def bind(self, env: UGVAvoidVectorEnv) -> None:
        """Steer the robots of `env` from now on (their controllers are built on first use)."""
        self._env, self._controllers = env, {}

    def predict_robots(self, robots: np.ndarray, observations: np.ndarray, episode_start: np.ndarray) -> np.ndarray:
        """(M, 1) actions of the robots `robots` (M,) for their observations (M, 6), each by its own controller."""
        if self._env is None:
            raise RuntimeError("PerRobot: bind() it to a vector env first")
        actions = np.empty((len(robots), 1), dtype=np.float32)
        for row, robot in enumerate(robots.tolist()):
            if robot not in self._controllers:
                self._controllers[robot] = self.make(self._env.robot(robot))
            action, _ = self._controllers[robot].predict(observations[row], episode_start=episode_start[row:row + 1])
            actions[row] = np.asarray(action, dtype=np.float32).reshape(-1)[:1]
        return actions


class _Record:
    """The per-step records of one running episode (what `episode_result` measures)."""

    def __init__(self, episode: int, seed: int | None, observation: np.ndarray, info_pose, clearance: float):
        self.episode, self.seed = episode, seed
        self.poses, self.sensed, self.clearances = [info_pose], [observation[:5].copy()], [clearance]
        self.actions: list[float] = []
        self.latencies_ns: list[float] = []
        self.total_reward = 0.0


def run_batch(controller: Controller, episodes: Sequence[Episode], env_overrides: EnvConfig | Mapping[str, Any] | None = None,
              robots: int = 64, name: str = "", record_trace: bool = False,
              heading_change_threshold_deg: float = 10.0, before_predict: BeforePredict | None = None) -> list[EpisodeResult]:
    """Run `episodes` (seed, layout) of `controller` batched on `robots` robots; results in episode order.

    Args:
        controller: anything with the batched common `predict`.
        episodes: (seed, layout) pairs; the seed picks a random field (scenario "random") and drives the noise.
        env_overrides: an `EnvConfig`, or its settings as for `gym.make` (`observation` is the controller's).
        robots: robots stepped at once (at most the number of episodes).
        name, record_trace, heading_change_threshold_deg: as for `run_episode`.
        before_predict: called at every step before `predict` (see `BeforePredict`).
    """
    return run_batch_with_layouts(controller, episodes, env_overrides, robots, name, record_trace,
                                  heading_change_threshold_deg, before_predict)[0]


def run_batch_with_layouts(controller: Controller, episodes: Sequence[Episode],
                           env_overrides: EnvConfig | Mapping[str, Any] | None = None, robots: int = 64, name: str = "",
                           record_trace: bool = False, heading_change_threshold_deg: float = 10.0,
                           before_predict: BeforePredict | None = None) -> tuple[list[EpisodeResult], list[Layout]]:
    """`run_batch`, and the field each episode ran on (in episode order)."""
    episodes = list(episodes)
    if not episodes:
        return [], []
    count = max(1, min(robots, len(episodes)))
    if isinstance(env_overrides, EnvConfig):
        config = dataclasses.replace(env_overrides, observation=observation_of(controller))
        env = UGVAvoidVectorEnv(count, config=config, autoreset_mode=AutoresetMode.DISABLED)
    else:
        overrides = {**(env_overrides or {}), "observation": observation_of(controller)}
        env = UGVAvoidVectorEnv(count, autoreset_mode=AutoresetMode.DISABLED, **overrides)
    max_turn = env.config.max_turn_deg
    check_action_scale(controller, max_turn, name)
    per_robot = isinstance(controller, PerRobot)
    if per_robot:
        controller.bind(env)
    results: list[EpisodeResult | None] = [None] * len(episodes)
    fields: list[Layout | None] = [None] * len(episodes)
    seeds = [episodes[i][0] for i in range(count)]
    observations, info = env.reset(seed=seeds, options={"layouts": [episodes[i][1] for i in range(count)]})
    records: list[_Record | None] = [_Record(i, seeds[i], observations[i], info["pose"][i], info["clearance_m"][i]) for i in range(count)]
    following = count
    state = None
    starting = np.ones(count, dtype=bool)
    while any(r is not None for r in records):
        running = np.array([r is not None for r in records])
        index = np.flatnonzero(running)
        if before_predict is not None:
            before_predict(env, index, np.array([records[i].episode for i in index]), observations[index])
        start = time.perf_counter_ns()
        if per_robot:
            action, new_state = controller.predict_robots(index, observations[index], starting[index]), None
        else:
            sub_state = None if state is None else state[index]
            action, new_state = controller.predict(observations[index], state=sub_state, episode_start=starting[index],
                                                   deterministic=True)
        elapsed = (time.perf_counter_ns() - start) / len(index)
        actions = np.zeros((count,) + env.single_action_space.shape, dtype=np.float32)
        actions[index] = np.asarray(action, dtype=np.float32).reshape(len(index), -1)
        if new_state is not None:
            state = np.zeros((count,) + np.shape(new_state)[1:]) if state is None else state
            state[index] = new_state
        starting[:] = False
        observations, rewards, terminated, truncated, info = env.step(actions)
        finished = []
        for i in index:
            record = records[i]
            record.latencies_ns.append(elapsed)
            record.total_reward += float(rewards[i])
            record.actions.append(min(max(float(actions[i, 0]), -1.0), 1.0) * max_turn)  # np.clip's value, per robot in plain floats
            record.poses.append(info["pose"][i])
            record.sensed.append(observations[i, :5].copy())
            record.clearances.append(info["clearance_m"][i])
            if terminated[i] or truncated[i]:
                last = {key: info[key][i] for key in ("reached_goal", "collision", "contacts", "time_s", "path_length_m")}
                results[record.episode] = episode_result(
                    name, info["scenario"][i], record.seed, record.poses, record.sensed, record.actions, record.clearances,
                    record.latencies_ns, record.total_reward, last, record_trace, heading_change_threshold_deg)
                fields[record.episode] = env.layouts[i]
                records[i] = None
                finished.append(i)
        refill = [i for i in finished if following + finished.index(i) < len(episodes)]
        if refill:
            mask = np.zeros(count, dtype=bool)
            mask[refill] = True
            chosen = {i: following + k for k, i in enumerate(refill)}
            following += len(refill)
            new_seeds = [episodes[chosen[i]][0] if i in chosen else None for i in range(count)]
            layouts = [episodes[chosen[i]][1] if i in chosen else None for i in range(count)]
            observations, info = env.reset(seed=new_seeds, options={"reset_mask": mask, "layouts": layouts})
            for i in refill:
                records[i] = _Record(chosen[i], new_seeds[i], observations[i], info["pose"][i], info["clearance_m"][i])
                starting[i] = True
    env.close()
    return results, fields
