"""`gymnasium.make_vec("UGVAvoid-v0", num_envs=N, vectorization_mode="vector_entry_point")`: N robots stepped at once.

The single env (`ugv_gym.env.UGVAvoidEnv`) runs one robot in pymunk; this vector env runs N robots on
arrays, with the geometry in closed form (`ugv_gym.batch_geometry`, numba kernels over padded arrays of
each robot's walls, polygons and circles) and the very same sensor models, faults, fusion, observation,
goal and reward code as the single env (they are batch-native; the single env is their batch of one).
What it keeps from the single env:

- each robot has its own layout (the paper field, a random field drawn from its own generator, a layout
  file, or one given in `reset(options={"layouts": [...]})`), its own generator and its own episode;
- the motion: turn in place, then advance, integrated like pymunk integrates the kinematic body, with the
  same sub-step schedule (no body point moves more than `max_substep_displacement_m` between two contact
  tests; one step per phase when the clearance exceeds the whole sweep), and the same exact contact test of
  the body contour (touching counts); so the step of the first contact is the single env's;
- seeds: robot i of `reset(seed=s)` is seeded with s + i (Gymnasium's convention), or `reset(seed=[...])`
  seeds each robot; its generator draws its layout and its noise in the single env's order, so a robot's
  rollout is bit for bit the same whatever N and whatever its slot, and the same as the single env's
  sensor noise for the same seed;
- observation, reward terms and info keys (as arrays with the robot axis first, Gymnasium's vector info
  convention with `_key` masks); the registered time limit (`max_episode_steps`, 600) as truncation.

Auto-reset (`autoreset_mode`): `NEXT_STEP` (Gymnasium's default: the step after a robot's episode ends
resets it and returns its first observation with reward 0), `SAME_STEP` (the ending step returns the reset
observation; the last one is in `info["final_obs"]`, its info in `info["final_info"]`: what
stable-baselines3 expects, see `ugv_avoid.sb3_vec_env`), or `DISABLED` (reset robots yourself with
`reset(options={"reset_mask": mask})`; ended robots stand still meanwhile; `ugv_avoid.batch_evaluation`
runs given (seed, layout) episodes that way).

What it does not serve is refused when it is made (`VectorEnvError`), never silently replaced: rendering
(use `gym.make` for one robot) and any env setting it does not know (a new option added to `EnvConfig`
without vector support).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ugv_gym.batch_geometry import (ObstacleArrays, SceneBatch, body_arrays, body_clearance, body_normals, cast_rays,
                                    turn_then_advance)
from ugv_gym.env_config import REWARD_TERMS, EnvConfig, load_env_config
from ugv_gym.geodesic import GeodesicBatch, geodesic_field
from ugv_gym.goal import goal_bearing_deg, goal_distance_m, goal_reached, step_cost
from ugv_gym.kinematics import Pose, action_to_deflection_deg, paper_deg_to_ccw_rad, wrap_angle_deg
from ugv_gym.layout import Layout
from ugv_gym.observation import Observer, observation_space
from ugv_gym.scenarios import DRAWN_SCENARIOS, fixed_layouts, resolve_layout, seeded_random_layout
from ugv_gym.sensing import make_sensors
from ugv_gym.sensors import Measurement, generator_list

#: EnvConfig fields the vector env serves; a field not listed that differs from its default is refused.
SERVED_SETTINGS = frozenset({
    "scenario", "random_field", "body", "body_length_m", "body_width_m", "body_radius_m", "step_length_m",
    "step_length_action",
    "step_length_range_m", "max_turn_deg", "turn_rate_deg_s", "speed_m_s", "max_substep_displacement_m", "sensors",
    "ideal_max_range_m", "sensor_models", "samples_per_step", "fusion", "adaptive_fusion", "faults", "on_collision",
    "goal_mode", "goal_radius_m", "goal_heading_deg", "far_side_margin_m", "reward", "observation", "memory",
    "cost_clearance_m",
})


class VectorEnvError(ValueError):
    """A setting the vector env cannot serve; the message names it and says what to use instead."""


def check_served(config: EnvConfig, render_mode: str | None = None) -> None:
    """Raise VectorEnvError for anything the vector env cannot do the single env's way."""
    if render_mode is not None:
        raise VectorEnvError(f"render_mode={render_mode!r}: the vector env does not render; "
                             "use gym.make('UGVAvoid-v0', render_mode=...) for one robot")
    defaults = EnvConfig()
    for item in dataclasses.fields(EnvConfig):
        if item.name not in SERVED_SETTINGS and getattr(config, item.name) != getattr(defaults, item.name):
            raise VectorEnvError(f"{item.name}={getattr(config, item.name)!r}: not served by the vector env yet; "
                                 "use gym.make('UGVAvoid-v0', ...) (or gymnasium's vectorization_mode='sync')")


def _seeds(seed: int | Sequence[int | None] | None, count: int) -> list[int | None]:
    if seed is None:
        return [None] * count
    if isinstance(seed, (int, np.integer)):
        return [int(seed) + i for i in range(count)]
    seeds = list(seed)
    if len(seeds) != count:
        raise ValueError(f"seed: expected an int or {count} seeds, got {len(seeds)}")
    return seeds


class UGVAvoidVectorEnv(VectorEnv):
    """N robots of `UGVAvoid-v0` stepped together (see the module docstring; the single env's card in
    `ugv_gym.env.UGVAvoidEnv` describes the observation, action, rewards and episode end).

    Args:
        num_envs: N, the number of robots.
        config: as for `gym.make`: a preset name, a YAML path, a mapping or an `EnvConfig`.
        render_mode: must be None (refused otherwise).
        max_episode_steps: time limit per episode (steps); `make_vec` passes the registered 600.
        autoreset_mode: `AutoresetMode.NEXT_STEP` (default), `SAME_STEP` or `DISABLED` (or their values).
        seed_schedule: optional `(robot, reset count) -> seed` giving every reset of robot `robot` (the
            first and every auto-reset) its seed, e.g. a disjoint schedule of training fields per robot.
        **overrides: `EnvConfig` fields, as for `gym.make`.

    Attributes:
        config: the resolved EnvConfig.
        rngs: each robot's generator.
        layouts: each robot's current layout.
        poses: (N, 3) x [m], y [m], heading [rad, not wrapped].
        resets: (N,) resets of each robot so far.
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, config: EnvConfig | Mapping[str, Any] | str | Path | None = None,
                 render_mode: str | None = None, max_episode_steps: int | None = None,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 seed_schedule: Callable[[int, int], int] | None = None, **overrides: Any):
        from ugv_gym import MAX_EPISODE_STEPS

        if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs: must be an integer >= 1, got {num_envs!r}")
        self.config = cfg = load_env_config(config, **overrides)
        check_served(cfg, render_mode)
        self.num_envs = int(num_envs)
        self.render_mode = None
        self.max_episode_steps = MAX_EPISODE_STEPS if max_episode_steps is None else int(max_episode_steps)
        self.autoreset_mode = AutoresetMode(autoreset_mode)
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode}
        self.seed_schedule = seed_schedule
        self.single_observation_space = observation_space()
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (2 if cfg.step_length_action else 1,), np.float32)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.body = cfg.robot_body
        self.body_vertices, self.body_radius = body_arrays(self.body)
        self.body_normals = body_normals(self.body_vertices)
        self.fixed_layouts = fixed_layouts(cfg.scenario, self.body)
        for layout in self.fixed_layouts or ():
            ObstacleArrays.from_layout(layout)  # an obstacle the kernels cannot take fails here
        count = self.num_envs
        self.sensors = make_sensors(cfg, count=count)
        self.observer = Observer(cfg, count)
        self.commanded_step_m = np.zeros(count)  # the last step length commanded (what odometry knows)
        self.last_deflection_deg = np.zeros(count)  # the last TG commanded (the smoothness term)
        self.scenes = SceneBatch.empty(count)
        self.rngs: list[np.random.Generator | None] = [None] * count
        self._generators = None  # the same generators as a numba typed list, for the sensors' draw kernel
        self.layouts: list[Layout | None] = [None] * count
        self._scenario_names = np.full(count, "", dtype=object)
        self.geodesics = GeodesicBatch(count) if cfg.reward.progress_metric == "geodesic" else None
        self.poses = np.zeros((count, 3))
        self.goal_xy = np.zeros((count, 2))
        self.field_size = np.zeros((count, 2))
        self.clearance_m = np.zeros(count)
        self.steps = np.zeros(count, dtype=np.int64)
        self.contacts = np.zeros(count, dtype=np.int64)
        self.path_length_m = np.zeros(count)
        self.time_s = np.zeros(count)
        self.goal_distance_m = np.zeros(count)
        self.progress_distance_m = np.zeros(count)
        self.resets = np.zeros(count, dtype=np.int64)
        self._ended = np.zeros(count, dtype=bool)
        self._started = False
        self._all = np.arange(count)
        self._last_obs = np.zeros((count, 6), dtype=np.float32)
        self._last_measurement: dict[str, np.ndarray] = {}  # each robot's latest readings, for `robot`

    # -- episodes -------------------------------------------------------------------------------------
    def reset(self, *, seed: int | Sequence[int | None] | None = None, options: dict[str, Any] | None = None):
        """Reset all robots, or those of `options["reset_mask"]` (N,) bool.

        Args:
            seed: an int (robot i gets seed + i), a sequence of N seeds (None: keep that robot's generator,
                or a fresh one on its first reset), or None.
            options: `layouts`: N layouts (a `Layout`, a layout mapping, or None for the scenario's),
                `reset_mask`: which robots to reset (the others keep running and return their last
                observation).

        Returns:
            observations (N, 6) and the vector info (see `step`).
        """
        options = dict(options or {})
        layouts = options.pop("layouts", None)
        mask = options.pop("reset_mask", None)
        if options:
            raise ValueError(f"reset options: unknown keys {sorted(options)}; supported: ['layouts', 'reset_mask']")
        seeds = _seeds(seed, self.num_envs)
        if layouts is not None and len(layouts) != self.num_envs:
            raise ValueError(f"options['layouts']: expected {self.num_envs} layouts (None for the scenario's), got {len(layouts)}")
        if mask is None:
            index = self._all
        else:
            mask = np.asarray(mask, dtype=bool)
            if mask.shape != (self.num_envs,):
                raise ValueError(f"options['reset_mask']: expected shape ({self.num_envs},), got {mask.shape}")
            if not self._started and not mask.all():
                raise ValueError("options['reset_mask']: the first reset must reset every robot")
            index = np.flatnonzero(mask)
        self._started = True
        observations = self._last_obs.copy()
        chosen = None if layouts is None else [layouts[i] for i in index]
        self._start_episodes(index, [seeds[i] for i in index], chosen)
        obs, info = self._observe(index, *self._idle_outcome(len(index)))
        observations[index] = obs
        self._last_obs = observations.copy()
        return observations, self._vector_info(info, index)

    def _start_episodes(self, index: np.ndarray, seeds: Sequence[int | None], layouts: Sequence[Any] | None) -> None:
        """Start a new episode of each robot in `index` (its layout, pose, sensors and counters; not its
        observation, which `_observe` takes for all robots of a step at once)."""
        cfg = self.config
        for j, n in enumerate(index):
            seed = seeds[j]
            if self.seed_schedule is not None:
                seed = self.seed_schedule(int(n), int(self.resets[n]))
            self.resets[n] += 1
            if seed is not None or self.rngs[n] is None:
                fresh, _ = seeding.np_random(seed)
                if self.rngs[n] is None:
                    self.rngs[n] = fresh
                else:  # reseeded in place: the draw kernel's typed list holds this object (`generator_list`)
                    self.rngs[n].bit_generator.state = fresh.bit_generator.state
            spec = None if layouts is None else layouts[j]
            if spec is not None:
                layout = spec if isinstance(spec, Layout) else resolve_layout(spec, self.body)
            elif self.fixed_layouts is not None:
                # As the single env draws it: one layout draws nothing, several are picked by the reset's seed.
                count = len(self.fixed_layouts)
                layout = self.fixed_layouts[int(self.rngs[n].integers(count)) if count > 1 else 0]
            elif seed is not None:  # a freshly seeded generator: its field (and its state after it) may be cached
                layout, self.rngs[n].bit_generator.state = seeded_random_layout(seed, cfg.random_field, self.body, cfg.scenario)
            else:
                layout = DRAWN_SCENARIOS[cfg.scenario](self.rngs[n], cfg.random_field, self.body)
            self.layouts[n] = layout
            self._scenario_names[n] = layout.name
            self.scenes.set(int(n), ObstacleArrays.from_layout(layout))
            self.poses[n] = layout.start.x, layout.start.y, math.radians(layout.start.heading_deg)
            self.goal_xy[n] = layout.goal
            self.field_size[n] = layout.width, layout.height
            if self.geodesics is not None:
                self.geodesics.set(int(n), geodesic_field(layout, self.body.width_m / 2 + 0.02, cfg.reward.geodesic_cell_m))
        if self._generators is None and all(rng is not None for rng in self.rngs):
            self._generators = generator_list(self.rngs)
        rngs = [self.rngs[n] for n in index]
        self.sensors.reset(rngs, index)
        self.steps[index] = 0
        self.last_deflection_deg[index] = 0.0
        self.contacts[index] = 0
        self.path_length_m[index] = 0.0
        self.time_s[index] = 0.0
        self._ended[index] = False
        poses = self.poses[index]
        self.goal_distance_m[index] = self._goal_distance(index, poses)
        self.progress_distance_m[index] = self._progress_distance(index, poses)
        self.clearance_m[index] = self._clearance(index, poses)

    @staticmethod
    def _idle_outcome(count: int) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """(collided, reached, reward terms) of robots that did not move (a reset): all False and 0."""
        zeros = np.zeros(count)
        return np.zeros(count, dtype=bool), np.zeros(count, dtype=bool), {name: zeros for name in REWARD_TERMS}

    def step(self, actions):
        """Step every robot (resetting, in NEXT_STEP mode, those whose episode ended on the previous step).

        Args:
            actions: (N, 1) (or (N, 2) with `step_length_action`) in [-1, 1]; clipped; NaN/inf raise.

        Returns:
            observations (N, 6) float32, rewards (N,), terminated (N,), truncated (N,), info: a dict of
            arrays with the robot axis first (`pose`, `clearance_m`, `collision`, `contacts`,
            `reached_goal`, `distance_to_goal_m`, `path_length_m`, `time_s`, `ray_distances_m`,
            `sensed_distances_cm`, `reward_terms` (a dict), `scenario`, `deflection_deg`, `substeps` and,
            with realistic sensors, the sensor details), each with its `_key` mask of the robots it holds.
        """
        if not self._started:
            raise RuntimeError("call reset() before step()")
        cfg = self.config
        width = 2 if cfg.step_length_action else 1
        actions = np.asarray(actions, dtype=np.float64).reshape(self.num_envs, -1)
        if actions.shape[1] != width:
            raise ValueError(f"actions: expected shape ({self.num_envs}, {width}), got {np.shape(actions)}")
        if not np.all(np.isfinite(actions)):
            bad = np.argwhere(~np.isfinite(actions))[0]
            raise ValueError(f"actions[{bad[0]}]: must be finite, got {actions[tuple(bad)]!r}")
        fractions = np.clip(actions, -1.0, 1.0)
        count = self.num_envs
        ended = self._ended.copy()  # _start_episodes clears the restarting robots' flags
        # NEXT_STEP and SAME_STEP: robots whose episode ended on the previous step start a new one instead of
        # moving. DISABLED: they stand still, unobserved (their last observation is returned, their info
        # masked out), until `reset(options={"reset_mask": ...})` starts them again.
        idle = ended if self.autoreset_mode == AutoresetMode.DISABLED else np.zeros(count, dtype=bool)
        restarting = np.flatnonzero(ended & ~idle)
        if len(restarting):
            self._start_episodes(restarting, [None] * len(restarting), None)
        index = self._all if not idle.any() else np.flatnonzero(~idle)
        moved = ~ended[index]
        collided, reached, terms, deflection_deg, substeps = self._move(index, fractions[index], moved)
        obs, robot_info = self._observe(index, collided, reached, terms)
        robot_info["deflection_deg"], robot_info["substeps"] = deflection_deg, substeps
        observations = self._last_obs.copy()
        observations[index] = obs
        rewards = np.zeros(count)
        terminated = np.zeros(count, dtype=bool)
        truncated = np.zeros(count, dtype=bool)
        for name in REWARD_TERMS:  # the single env sums the terms in this order (a Python sum of floats)
            rewards[index] = rewards[index] + terms[name]
        terminated[index] = (reached | (collided & (self.config.on_collision == "terminate"))) & moved
        truncated[index] = (self.steps[index] >= self.max_episode_steps) & moved
        info = self._vector_info(robot_info, index)
        moved_mask = np.zeros(count, dtype=bool)
        moved_mask[index] = moved
        if len(restarting):
            info["_deflection_deg"] = info["_substeps"] = moved_mask
        done = terminated | truncated
        self._ended = done | idle
        if self.autoreset_mode == AutoresetMode.SAME_STEP and done.any():
            index = np.flatnonzero(done)
            info["final_obs"] = np.where(done[:, None], observations, 0.0).astype(np.float32)
            info["_final_obs"] = done
            info["final_info"] = self._subset_info(info, done)
            info["_final_info"] = done
            self._start_episodes(index, [None] * len(index), None)
            obs, reset_info = self._observe(index, *self._idle_outcome(len(index)))
            observations[index] = obs
            info = self._merge_info(info, self._vector_info(reset_info, index))
            info["_deflection_deg"] = info["_substeps"] = moved_mask & ~done  # the reset robots' info is their reset's
            self._ended = np.zeros(count, dtype=bool)
        self._last_obs = observations
        return observations, rewards, terminated, truncated, info

    def _move(self, index: np.ndarray, fractions: np.ndarray, moved: np.ndarray):
        """Turn and advance the robots `index` (those with `moved` False stand still: they were just reset)
        and update their episode counters; returns collided, reached, reward terms, deflection [deg] and
        sub-steps, per robot."""
        cfg = self.config
        deflection_deg = np.where(moved, action_to_deflection_deg(fractions[:, 0], cfg.max_turn_deg), 0.0)
        if cfg.step_length_action:
            shortest, longest = cfg.step_length_range_m
            step_length_m = shortest + (fractions[:, 1] + 1.0) / 2.0 * (longest - shortest)
        else:
            step_length_m = np.full(len(index), cfg.step_length_m)
        step_length_m = np.where(moved, step_length_m, 0.0)
        self.commanded_step_m[index] = step_length_m
        count = len(index)
        poses = self.poses[index]
        collided, elapsed, distance, substeps = (np.empty(count, dtype=bool), np.empty(count), np.empty(count),
                                                 np.empty(count, dtype=np.int64))
        turn_then_advance(index, poses, paper_deg_to_ccw_rad(deflection_deg), step_length_m, math.radians(cfg.turn_rate_deg_s),
                          float(cfg.speed_m_s), float(cfg.max_substep_displacement_m), cfg.on_collision == "continue",
                          self.clearance_m[index], self.body_vertices, self.body_normals, self.body_radius,
                          *self.scenes.arrays, collided, elapsed, distance, substeps)
        self.poses[index] = poses
        self.steps[index] += moved
        self.contacts[index] += collided
        self.path_length_m[index] += distance
        self.time_s[index] += elapsed
        self.goal_distance_m[index] = self._goal_distance(index, poses)
        previous = self.progress_distance_m[index]
        progress = self.progress_distance_m[index] = self._progress_distance(index, poses)
        stopped = collided & (cfg.on_collision == "terminate")
        reached = goal_reached(self.goal_distance_m[index], cfg.goal_mode, cfg.goal_radius_m, cfg.far_side_margin_m) & ~stopped & moved
        clearance = np.where(collided, 0.0, self._clearance(index, poses))
        self.clearance_m[index] = clearance
        weights = cfg.reward
        terms = {
            "progress": weights.progress * (previous - progress),
            "goal": np.where(reached, weights.goal, 0.0),
            "collision": np.where(collided, weights.collision, 0.0),
            "step": np.where(moved, weights.step, 0.0),
            "clearance": np.where(moved, weights.clearance * np.maximum(0.0, weights.clearance_threshold_m - clearance), 0.0),
            "smoothness": weights.smoothness * np.abs(deflection_deg - self.last_deflection_deg[index]) / cfg.max_turn_deg,
            "steering": weights.steering * np.maximum(0.0, np.abs(deflection_deg) - weights.steering_threshold_deg) / cfg.max_turn_deg,
        }
        self.last_deflection_deg[index] = np.where(moved, deflection_deg, self.last_deflection_deg[index])
        return collided, reached, terms, deflection_deg, substeps

    # -- sensing, goal, clearance --------------------------------------------------------------------
    def _observe(self, index: np.ndarray, collided: np.ndarray, reached: np.ndarray, terms: dict[str, np.ndarray]):
        cfg = self.config
        poses = self.poses[index]
        origins, directions = self.sensors.rays(poses)
        distances = np.empty(origins.shape[:2])
        normals = np.empty(origins.shape)
        cast_rays(index, origins, directions, float(self.sensors.max_range_m), *self.scenes.arrays, distances, normals)
        rngs = self._generators if len(index) == self.num_envs else self._generators.subset(index)
        measurement = self.sensors.measure(poses, distances, normals, directions, rngs, index)
        bearing = goal_bearing_deg(poses[:, 0], poses[:, 1], measurement.heading_rad, self.goal_xy[index], cfg.goal_mode,
                                   cfg.goal_heading_deg)
        no_reading = measurement.details.get("fusion_no_reading")
        self._keep_measurement(index, measurement, no_reading)
        observations = self.observer.observe(index, measurement.distances_cm, no_reading, measurement.heading_rad, bearing,
                                             poses[:, :2], self.commanded_step_m[index], self.steps[index] == 0,
                                             None if self.observer.routes is None else [self.layouts[i] for i in index.tolist()])
        info = {
            "pose": np.column_stack([poses[:, 0], poses[:, 1], wrap_angle_deg(np.degrees(poses[:, 2]))]),
            "clearance_m": self.clearance_m[index],
            "collision": collided,
            "contacts": self.contacts[index],
            # The single env's `info["cost"]`, 0 at a reset (a robot that has not moved yet).
            "cost": np.where(self.steps[index] == 0, 0.0, step_cost(collided, self.clearance_m[index], cfg.cost_clearance_m)),
            "reached_goal": reached,
            "distance_to_goal_m": self.goal_distance_m[index],
            "path_length_m": self.path_length_m[index],
            "time_s": self.time_s[index],
            "ray_distances_m": measurement.true_distances_m,
            "sensed_distances_cm": measurement.distances_cm,
            "reward_terms": terms,
            "scenario": self._scenario_names[index],
        }
        info.update(measurement.details)
        return observations, info

    def _keep_measurement(self, index: np.ndarray, measurement: Measurement, no_reading: np.ndarray | None) -> None:
        kept = self._last_measurement
        if not kept:
            count = self.num_envs
            kept.update(distances_cm=np.zeros((count, 5)), heading_rad=np.zeros(count), true_distances_m=np.zeros((count, 5)))
            if no_reading is not None:
                kept["fusion_no_reading"] = np.zeros((count, 5), dtype=bool)
        kept["distances_cm"][index] = measurement.distances_cm
        kept["heading_rad"][index] = measurement.heading_rad
        kept["true_distances_m"][index] = measurement.true_distances_m
        if no_reading is not None:
            kept["fusion_no_reading"][index] = no_reading

    def robot(self, i: int) -> "RobotView":
        """Robot i seen as one env (its layout, pose, step count and latest readings), for a controller that
        is bound to one env, such as the planning teachers (`ugv_gym.expert`, `ugv_gym.sensed_expert`)."""
        return RobotView(self, i)

    def _goal_distance(self, index: np.ndarray, poses: np.ndarray) -> np.ndarray:
        cfg = self.config
        return goal_distance_m(poses[:, 0], poses[:, 1], self.goal_xy[index], self.field_size[index], cfg.goal_mode,
                               cfg.goal_heading_deg)

    def _progress_distance(self, index: np.ndarray, poses: np.ndarray) -> np.ndarray:
        if self.geodesics is None:
            return self.goal_distance_m[index]
        return self.geodesics.distance(index, poses[:, :2])

    def _clearance(self, index: np.ndarray, poses: np.ndarray) -> np.ndarray:
        out = np.empty(len(index))
        body_clearance(index, poses, self.body_vertices, self.body_normals, self.body_radius, *self.scenes.arrays, out)
        return out

    # -- info ------------------------------------------------------------------------------------------
    def _vector_info(self, robot_info: dict[str, Any], index: np.ndarray) -> dict[str, Any]:
        """Per-robot arrays (M, ...) of the robots `index` -> Gymnasium's vector info (N, ...) with masks."""
        mask = np.zeros(self.num_envs, dtype=bool)
        mask[index] = True
        everyone = len(index) == self.num_envs
        out: dict[str, Any] = {}
        for key, value in robot_info.items():
            if isinstance(value, dict):
                out[key] = self._vector_info(value, index)
            elif everyone:
                out[key] = value  # the robots in slot order: the arrays are already the vector info's
            else:
                full = np.zeros((self.num_envs,) + value.shape[1:], dtype=value.dtype)
                full[index] = value
                out[key] = full
            out[f"_{key}"] = mask
        return out

    def _merge_info(self, into: dict[str, Any], other: dict[str, Any], overwrite: bool = False) -> dict[str, Any]:
        """Combine two vector infos of disjoint (or, with `overwrite`, newer) robots."""
        if not into:
            return other
        for key, value in other.items():
            if key.startswith("_") or key not in into:
                into[key] = value if key not in into else into[key] | value
                continue
            if isinstance(value, dict):
                self._merge_info(into[key], value, overwrite)
                continue
            mask = other[f"_{key}"]
            merged = into[key].copy()
            merged[mask] = value[mask]
            into[key] = merged
        return into

    def _subset_info(self, info: dict[str, Any], mask: np.ndarray) -> dict[str, Any]:
        out = {}
        for key, value in info.items():
            if key in ("final_obs", "_final_obs", "final_info", "_final_info"):
                continue
            if isinstance(value, dict):
                out[key] = self._subset_info(value, mask)
            elif key.startswith("_"):
                out[key] = value & mask
            else:
                out[key] = value.copy()
        return out

    def robot_info(self, info: dict[str, Any], i: int) -> dict[str, Any]:
        """Robot i's entries of a vector info, as the single env's info holds them."""
        out = {}
        for key, value in info.items():
            if key.startswith("_") or key in ("final_obs", "final_info") or not info.get(f"_{key}", np.ones(1, bool))[i]:
                continue
            out[key] = self.robot_info(value, i) if isinstance(value, dict) else value[i]
        return out


class RobotView:
    """Robot i of a `UGVAvoidVectorEnv` with the attributes a single env offers to controllers bound to it:
    `config`, `body`, `layout`, `world.pose` (the true pose), `steps` and `measurement` (the robot's latest
    readings: fused distances, compass heading, exact beam distances, the fusion's no-reading flags). A view
    reads the vector env's arrays when asked, so it stays current as the env steps."""

    def __init__(self, env: UGVAvoidVectorEnv, i: int):
        self._env, self.index = env, int(i)
        self.config, self.body = env.config, env.body
        self.world = self  # `world.pose`, as the single env's World offers it

    @property
    def unwrapped(self) -> "RobotView":
        return self

    @property
    def layout(self) -> Layout | None:
        return self._env.layouts[self.index]

    @property
    def pose(self) -> Pose:
        x, y, heading = self._env.poses[self.index]
        return Pose(float(x), float(y), float(heading))

    @property
    def steps(self) -> int:
        return int(self._env.steps[self.index])

    @property
    def measurement(self) -> Measurement:
        kept, i = self._env._last_measurement, self.index
        details = {"fusion_no_reading": kept["fusion_no_reading"][i]} if "fusion_no_reading" in kept else {}
        return Measurement(kept["distances_cm"][i], float(kept["heading_rad"][i]), kept["true_distances_m"][i], details)
