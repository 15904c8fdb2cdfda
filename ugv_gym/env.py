"""`UGVAvoid-v0`: the paper's UGV avoiding static obstacles on its way to a goal."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping

import gymnasium as gym
import numpy as np

from ugv_common.config import shown
from ugv_gym.batch_geometry import ClearanceField
from ugv_gym.env_config import REWARD_TERMS, EnvConfig, RewardConfig, load_env_config
from ugv_gym.geodesic import geodesic_field
from ugv_gym.goal import goal_bearing_deg, goal_distance_m, goal_reached, step_cost
from ugv_gym.kinematics import Pose, action_to_deflection_deg, paper_deg_to_ccw_rad, wrap_angle_deg
from ugv_gym.layout import Layout
from ugv_gym.observation import OBS_BEARING_MAX_DEG, OBS_DISTANCE_MAX_CM, Observer, observation_space
from ugv_gym.scenarios import DRAWN_SCENARIOS, fixed_layouts, resolve_layout, seeded_random_layout
from ugv_gym.sensing import make_sensors
from ugv_gym.sensors import Measurement, measure_in_world
from ugv_gym.world import World

# Re-exported: the config and the observation's ranges lived here before they got their own modules
# (ugv_gym.env_config, ugv_gym.observation).
__all__ = ["EnvConfig", "OBS_BEARING_MAX_DEG", "OBS_DISTANCE_MAX_CM", "RewardConfig", "UGVAvoidEnv", "load_env_config",
           "step_cost"]


class UGVAvoidEnv(gym.Env):
    """
    ## Description
    The unmanned ground vehicle of "Research on obstacle avoidance algorithm for unmanned ground vehicle
    based on multi-sensor information fusion": a 280 x 260 mm differential-drive body that turns in place
    by a deflection angle TG and then advances one step, on a field of static obstacles, from a start pose
    to a goal. Physics, contacts and ray casts run in pymunk.

    ## Action Space
    `Box(-1, 1, (1,), float32)`: the deflection TG as a fraction of `max_turn_deg` (default 80 deg);
    negative turns left (counter-clockwise), as in the paper. Values outside [-1, 1] are clipped; NaN or
    inf raises ValueError. With `step_length_action=True` the action is `Box(-1, 1, (2,))`, the second
    component setting the step length within `step_length_range_m`.

    ## Observation Space
    `Box(float32, (6,))`:

    | index | name | unit | range |
    |---|---|---|---|
    | 0-4 | d1..d5: distance seen by the left, left-front, front, right-front, right sensor | cm | 0 - 100 |
    | 5 | theta: bearing of the goal relative to the heading, negative = left | deg | -180 - 180 |

    Distances beyond 100 cm read as 100 (the paper's 0..100 domain, read in cm). In heading mode theta is the
    bearing of the goal heading. With `sensors="realistic"` (default) d1..d5 are the fused distances of each group's
    ultrasonic + infrared pair (`fusion="adaptive"` or `"paper"`) and theta uses the compass heading; with
    `sensors="ideal"` they are exact ray distances and the true heading. With `observation="memory"`
    d1..d5 are the nearest obstacle per sector from the current readings and the hits of the last
    `memory.max_age_steps` steps carried along by odometry (`ugv_gym.obstacle_memory`); it clears on reset.
    With `observation="route"` d1..d5 are the memory's and theta is the bearing of the point 0.25 m along
    the cheapest route to the goal over a map of the episode's readings placed by that odometry
    (`ugv_gym.sensed_route`); it needs goal mode "point".

    ## Info
    Every step: `pose`, `clearance_m`, `collision`, `contacts`, `cost`, `reached_goal`, `distance_to_goal_m`,
    `path_length_m`, `time_s`, `ray_distances_m` (true axis distances, (5,) m), `sensed_distances_cm` (what
    the observation was clipped from, (5,) cm), `reward_terms`, `scenario`; after `step` also
    `deflection_deg` and `substeps`. With realistic sensors also (group axis first, d1..d5; sensor columns
    0 = ultrasonic, 1 = infrared; k = `samples_per_step`):

    | key | shape, unit | meaning |
    |---|---|---|
    | range_readings_cm | (5, 2, k) float, cm | raw readings: ultrasonic timeouts read 400, -1 = no answer (dropout) |
    | range_valid | (5, 2, k) bool | the driver's validity flag of each reading |
    | fusion_weights | (5, 2) float | weight of each sensor in the fused value (rows sum to 1, or 0 without a reading) |
    | fused_distance_cm | (5,) float, cm | fused distance per group (before the clip to 0-100) |
    | fused_variance_cm2 | (5,) float, cm^2 | its variance (Eq. 5, or the hold / out-of-range rule) |
    | fusion_gated | (5,) bool | the pair disagreed beyond the consistency gate; the nearer reading was taken |
    | fusion_no_reading | (5,) bool | no valid reading: out-of-range evidence, a held value or far |
    | compass_heading_deg | float, deg | the compass reading (counter-clockwise from +x, in [-180, 180)) |
    | faults_active | dict | dropout, stuck, spike, drift: (5, 2) bool; group_loss: (5,) bool; compass: bool |

    ## Rewards
    - progress: `reward.progress` x metres gained toward the goal this step (straight-line, or along the
      shortest way round the obstacles with `reward.progress_metric="geodesic"`)
    - goal: `reward.goal` when the goal is reached
    - collision: `reward.collision` on a step with a contact
    - step: `reward.step` every step
    - clearance: `reward.clearance` x metres of clearance below `reward.clearance_threshold_m`
    - smoothness: `reward.smoothness` x |TG - previous TG| / `max_turn_deg` (action smoothness; the previous
      TG is 0 at the start of an episode)
    - steering: `reward.steering` x max(0, |TG| - `reward.steering_threshold_deg`) / `max_turn_deg` (the
      steering the benchmark counts as heading changes)

    ## Cost (safe RL)
    `info["cost"]` follows the safety-gymnasium convention (a per-step cost beside the reward, for
    constrained methods such as PPO-Lagrangian or CPO): 1.0 on a step with a contact, else 0.0. With
    `cost_clearance_m > 0` a contact-free step also costs `(cost_clearance_m - clearance) / cost_clearance_m`
    when the clearance is below `cost_clearance_m` (in [0, 1), growing as the body nears an obstacle). Use
    `on_collision="continue"` so that an episode goes on after a contact and its costs add up.

    ## Starting State
    The scenario's start pose: fixed for "paper" and layout files, drawn from `reset(seed=...)` for
    "random" (start, goal and obstacles) and "paper-random" (obstacles); with several layouts (a folder or a
    list) the reset's seed picks one.

    ## Episode End
    Terminated when the goal is reached or, with `on_collision="terminate"` (default), when the body
    touches an obstacle or a wall. Truncated by the registered time limit (600 steps).

    ## Arguments
    `gym.make("UGVAvoid-v0", config=None, render_mode=None, **overrides)`: `config` is a preset name from
    `configs/env/`, a YAML path, a mapping or an `EnvConfig`; keyword overrides are `EnvConfig` fields
    (unknown keys raise ValueError with a suggestion). `body="circle"` (radius `body_radius_m`, default the
    rectangle's 0.191 m circumradius) replaces the rectangle by the disc of the paper's simulation.
    `reset(options={"layout": {...}})` runs one episode on a given layout mapping. Sensor options: `sensors="realistic" | "ideal"`, `sensor_models={...}` (every
    model parameter with its unit), `samples_per_step`, `fusion="adaptive" | "paper"`, `adaptive_fusion={...}`
    and `faults=` a preset name (`none`, `mild`, `harsh`, `ir_dead`, `us_dead`), a YAML path or a mapping.

    ## Version History
    - v0: initial release (realistic sensors with fusion and fault injection the default; ideal for ablations).
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 20}

    def __init__(self, config: EnvConfig | Mapping[str, Any] | str | Path | None = None,
                 render_mode: str | None = None, **overrides: Any):
        self.config = load_env_config(config, **overrides)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode: unknown value {render_mode!r}; choose from {self.metadata['render_modes']}")
        self.render_mode = render_mode
        self.body = self.config.robot_body
        # Fixed layouts are read (and checked) once; a layout file itself is never written.
        self.fixed_layouts = fixed_layouts(self.config.scenario, self.body)
        self.sensors = make_sensors(self.config)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2 if self.config.step_length_action else 1,), np.float32)
        self.observation_space = observation_space()
        self.observer = Observer(self.config)
        self.world: World | None = None
        self._renderer = None
        self.last_step_length_m = 0.0
        self.last_deflection_deg = 0.0

    # -- episode --------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if options is not None and not isinstance(options, Mapping):
            raise ValueError(f"reset options: expected a mapping such as {{'layout': ...}}, got {shown(options)}")
        options = dict(options or {})
        layout_spec = options.pop("layout", None)
        if options:
            raise ValueError(f"reset options: unknown keys {[shown(key) for key in options]}; supported: ['layout']")
        if layout_spec is not None:
            self.layout = layout_spec if isinstance(layout_spec, Layout) else resolve_layout(layout_spec, self.body)
        elif self.fixed_layouts is not None:
            # One layout draws nothing, so the noise of a single-layout scenario does not depend on this.
            count = len(self.fixed_layouts)
            self.layout = self.fixed_layouts[int(self.np_random.integers(count)) if count > 1 else 0]
        elif seed is not None:  # a freshly seeded generator: its field (and its state after it) may be cached
            self.layout, self.np_random.bit_generator.state = seeded_random_layout(seed, self.config.random_field, self.body,
                                                                                   self.config.scenario)
        else:
            self.layout = DRAWN_SCENARIOS[self.config.scenario](self.np_random, self.config.random_field, self.body)
        self.world = World(self.layout, self.body)
        self.clearance_field = ClearanceField(self.layout, self.body)
        self.sensors.reset([self.np_random])
        self.steps = 0
        self.contacts = 0
        self.path_length_m = 0.0
        self.time_s = 0.0
        self.trail = [(self.layout.start.x, self.layout.start.y)]
        self.last_deflection_deg = 0.0
        self.goal_distance_m = self._goal_distance(self.world.pose)
        self.geodesic = None
        if self.config.reward.progress_metric == "geodesic":
            # Free cells keep half the body width (plus 2 cm) from everything: where the centre can drive.
            self.geodesic = geodesic_field(self.layout, self.body.width_m / 2 + 0.02, self.config.reward.geodesic_cell_m)
        self.progress_distance_m = self._progress_distance(self.world.pose)
        self.clearance_m = self.clearance_field.distance(*self.world.pose)
        observation, info = self._observe(collided=False, reached=False, reward_terms=dict.fromkeys(self._reward_names, 0.0))
        info["cost"] = 0.0
        if self.render_mode == "human":
            self.render()
        return observation, info

    _reward_names = REWARD_TERMS

    def step(self, action):
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        cfg = self.config
        fractions = self._action_fractions(action, 2 if cfg.step_length_action else 1)
        deflection_deg = action_to_deflection_deg(fractions[0], cfg.max_turn_deg)
        step_length_m = cfg.step_length_m
        if cfg.step_length_action:
            shortest, longest = cfg.step_length_range_m
            step_length_m = shortest + (fractions[1] + 1.0) / 2.0 * (longest - shortest)
        self.last_step_length_m = step_length_m  # what odometry knows of the step (the obstacle memory)
        result = self.world.move(
            turn_rad=paper_deg_to_ccw_rad(deflection_deg),
            advance_m=step_length_m,
            turn_rate_rad_s=math.radians(cfg.turn_rate_deg_s),
            speed_m_s=cfg.speed_m_s,
            max_substep_displacement_m=cfg.max_substep_displacement_m,
            stop_before_contact=cfg.on_collision == "continue",
            clearance_m=self.clearance_m,
        )
        self.steps += 1
        self.contacts += int(result.collided)
        self.path_length_m += result.distance_m
        self.time_s += result.time_s
        pose = self.world.pose
        self.trail.append((pose.x, pose.y))
        self.goal_distance_m = self._goal_distance(pose)
        previous_distance, self.progress_distance_m = self.progress_distance_m, self._progress_distance(pose)
        reached = self._reached(pose) and not (result.collided and cfg.on_collision == "terminate")
        clearance = self.clearance_m = 0.0 if result.collided else self.clearance_field.distance(*pose)
        weights = cfg.reward
        reward_terms = {
            "progress": weights.progress * (previous_distance - self.progress_distance_m),
            "goal": weights.goal if reached else 0.0,
            "collision": weights.collision if result.collided else 0.0,
            "step": weights.step,
            "clearance": weights.clearance * max(0.0, weights.clearance_threshold_m - clearance),
            "smoothness": weights.smoothness * abs(deflection_deg - self.last_deflection_deg) / cfg.max_turn_deg,
            "steering": weights.steering * max(0.0, abs(deflection_deg) - weights.steering_threshold_deg) / cfg.max_turn_deg,
        }
        self.last_deflection_deg = deflection_deg
        observation, info = self._observe(result.collided, reached, reward_terms)
        info["cost"] = float(step_cost(result.collided, clearance, cfg.cost_clearance_m))
        info["deflection_deg"] = deflection_deg
        info["substeps"] = result.substeps
        terminated = reached or (result.collided and cfg.on_collision == "terminate")
        if self.render_mode == "human":
            self.render()
        return observation, float(sum(reward_terms.values())), terminated, False, info

    # -- helpers --------------------------------------------------------------------------------------
    @staticmethod
    def _action_fractions(action, size: int) -> list[float]:
        """The action's components clipped to [-1, 1]; a wrong size or a non-finite value raises ValueError."""
        values = np.asarray(action, dtype=np.float64)
        if values.size != size:
            raise ValueError(f"action: expected shape ({size},), got {values.shape}")
        fractions = values.reshape(-1).tolist()
        for value in fractions:
            if not math.isfinite(value):
                raise ValueError(f"action: must be finite, got {value!r}")
        return [min(max(value, -1.0), 1.0) for value in fractions]

    def _goal_distance(self, pose: Pose) -> float:
        """Point mode: centre to goal [m]. Heading mode: distance to the field wall ahead along the goal heading [m]."""
        cfg = self.config
        return float(goal_distance_m(np.array([pose.x]), np.array([pose.y]), np.array([self.layout.goal], dtype=float),
                                     np.array([[self.layout.width, self.layout.height]]), cfg.goal_mode, cfg.goal_heading_deg)[0])

    def _progress_distance(self, pose: Pose) -> float:
        """The distance whose decrease the progress term pays [m]."""
        return self.geodesic.distance(pose.x, pose.y) if self.geodesic is not None else self.goal_distance_m

    def _reached(self, pose: Pose) -> bool:
        return bool(goal_reached(self.goal_distance_m, self.config.goal_mode, self.config.goal_radius_m, self.config.far_side_margin_m))

    def _observe(self, collided: bool, reached: bool, reward_terms: dict[str, float]):
        pose = self.world.pose
        self.measurement: Measurement = measure_in_world(self.sensors, self.world, pose, self.np_random)
        cfg = self.config
        bearing = goal_bearing_deg(np.array([pose.x]), np.array([pose.y]), np.array([self.measurement.heading_rad]),
                                   np.array([self.layout.goal], dtype=float), cfg.goal_mode, cfg.goal_heading_deg)
        no_reading = self.measurement.details.get("fusion_no_reading")
        start_xy = np.array([[self.layout.start.x, self.layout.start.y]])
        observation = self.observer.observe(np.zeros(1, dtype=np.int64), self.measurement.distances_cm[None],
                                            None if no_reading is None else no_reading[None],
                                            np.array([self.measurement.heading_rad]), bearing, start_xy,
                                            np.array([self.last_step_length_m]), np.array([self.steps == 0]),
                                            [self.layout])[0]
        info = {
            "pose": (pose.x, pose.y, wrap_angle_deg(math.degrees(pose.heading))),
            "clearance_m": self.clearance_m,
            "collision": collided,
            "contacts": self.contacts,
            "reached_goal": reached,
            "distance_to_goal_m": self.goal_distance_m,
            "path_length_m": self.path_length_m,
            "time_s": self.time_s,
            "ray_distances_m": self.measurement.true_distances_m,
            "sensed_distances_cm": self.measurement.distances_cm,
            "reward_terms": reward_terms,
            "scenario": self.layout.name,
        }
        info.update(self.measurement.details)
        return observation, info

    # -- rendering ------------------------------------------------------------------------------------
    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human' to gym.make")
            return None
        if self.world is None:
            raise RuntimeError("call reset() before render()")
        if self._renderer is None:
            from ugv_gym.rendering import Renderer

            self._renderer = Renderer(self.render_mode, self.metadata["render_fps"])
        return self._renderer.draw(self)

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self):
        # A pygame window cannot be pickled; a copy draws its own when asked.
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state
