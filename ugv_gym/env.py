"""`UGVAvoid-v0`: the paper's UGV avoiding static obstacles on its way to a goal."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import gymnasium as gym
import numpy as np

from ugv_gym.config import CONFIG_DIR, ConfigError, check_choice, check_positive, check_range, from_dict, load_yaml, merge, suggest, to_dict
from ugv_gym.faults import FaultConfig, check_fault_spec, resolve_faults
from ugv_gym.fusion import FUSION_METHODS, AdaptiveFusionConfig
from ugv_gym.geodesic import GeodesicField
from ugv_gym.geometry import BODY_SHAPES, Body, CircleBody, ClearanceField, RobotBody
from ugv_gym.kinematics import Pose, relative_bearing_deg, wrap_angle_deg
from ugv_gym.layout import Layout
from ugv_gym.scenarios import RandomFieldConfig, paper_random_layout, random_layout, resolve_layout
from ugv_gym.sensors import IdealSensors, Measurement, RealisticSensors, SensorConfig
from ugv_gym.world import World

#: Scenarios drawn afresh from the reset seed, and how.
DRAWN_SCENARIOS = {"random": random_layout, "paper-random": paper_random_layout}
BUILT_IN_SCENARIOS = ("paper", *DRAWN_SCENARIOS)
OBS_DISTANCE_MAX_CM = 100.0  # the paper's distance domain: farther readings are treated as 100
OBS_BEARING_MAX_DEG = 180.0


@dataclass(frozen=True)
class RewardConfig:
    """Weights of the named reward terms (each reported in `info["reward_terms"]`).

    Attributes:
        progress: per metre the distance to the goal shrank this step.
        goal: once, when the goal is reached.
        collision: once per step with a contact (use a negative value).
        step: every step (use a negative value for a time cost).
        clearance: per metre the clearance is below `clearance_threshold_m` (use a negative value).
        clearance_threshold_m: clearance under which the clearance term applies [m].
        progress_metric: how progress is measured: "euclidean" (straight-line distance to the goal) or
            "geodesic" (length of the shortest way round the obstacles, on a grid; no local minima in front
            of obstacles, so no reward for approaching the goal into a dead end). Shapes the reward only.
        geodesic_cell_m: grid spacing of the geodesic distance [m].
    """

    progress: float = 1.0
    goal: float = 10.0
    collision: float = -10.0
    step: float = -0.01
    clearance: float = 0.0
    clearance_threshold_m: float = 0.10
    progress_metric: str = "euclidean"
    geodesic_cell_m: float = 0.10

    def __post_init__(self) -> None:
        check_positive("reward.clearance_threshold_m", self.clearance_threshold_m, allow_zero=True)
        check_choice("reward.progress_metric", self.progress_metric, ("euclidean", "geodesic"))
        check_positive("reward.geodesic_cell_m", self.geodesic_cell_m)


@dataclass(frozen=True)
class EnvConfig:
    """Every setting of UGVAvoid-v0; the defaults are `configs/env/default.yaml`.

    Attributes:
        scenario: "paper" (the fixed nine-obstacle field), "random" (seeded by reset), "paper-random" (the
            paper's description drawn at random per seed: its field, start and goal, three circles, three
            rectangles, three polygons; see `ugv_gym.scenarios`), or the path of a .yaml/.json layout file.
        random_field: settings of the random fields (paper-random uses its obstacle settings).
        body: "rectangle" (the real 280 x 260 mm UGV) or "circle" (a disc, as the paper's simulation assumed
            in section 4). The planner, collisions, clearance, the sensors' mount points and the rendering
            all follow it.
        body_length_m, body_width_m: body rectangle; the length lies along the heading [m].
        body_radius_m: radius of the circle body [m]; None = the circumradius of the rectangle (0.191 m),
            the disc the real body sweeps turning in place, so whatever clears the disc clears the robot.
        step_length_m: distance advanced after each turn [m].
        step_length_action: add a second action component that sets the step length (off by default, so the
            paper's one-output action stays the standard): a in [-1, 1] maps linearly onto
            `step_length_range_m`.
        step_length_range_m: (shortest, longest) step of the step-length action [m].
        max_turn_deg: deflection for action +/-1 [deg] (the paper's TG domain is +/-80).
        turn_rate_deg_s: angular speed of the turn in place [deg/s].
        speed_m_s: linear speed of the advance [m/s].
        max_substep_displacement_m: largest motion of any body point between two contact checks [m].
        sensors: "realistic" (ultrasonic + infrared pairs with noise, faults and fusion, and a noisy compass)
            or "ideal" (exact rays, perfect compass; for ablations).
        ideal_max_range_m: beam length of the ideal sensors [m].
        sensor_models: parameters of the realistic sensor models (`ultrasonic`, `infrared`, `compass`).
        samples_per_step: readings per sensor and control step (the paper's multiple sampling, k); the
            robot stands still while sampling.
        fusion: "adaptive" (default) or "paper" (section 3.1's Eqs. 2-7 literally).
        adaptive_fusion: settings of the adaptive fusion.
        faults: a preset name from `configs/faults/` ("none", "mild", "harsh", "ir_dead", "us_dead"), a YAML
            path, or a mapping of `FaultConfig` fields.
        on_collision: "terminate" ends the episode at the first contact; "continue" puts the body back at
            its last contact-free sub-step, counts the contact and goes on.
        goal_mode: "point" (reach the goal point) or "heading" (the paper's real-robot run: hold
            `goal_heading_deg` and reach the far side of the field).
        goal_radius_m: the goal counts as reached when the centre is this close [m].
        goal_heading_deg: heading to hold in heading mode [deg, counter-clockwise from +x].
        far_side_margin_m: heading mode succeeds once the wall ahead along the goal heading is this close [m].
        reward: reward term weights.
    """

    scenario: str = "paper"
    random_field: RandomFieldConfig = field(default_factory=RandomFieldConfig)
    body: str = "rectangle"
    body_length_m: float = 0.28
    body_width_m: float = 0.26
    body_radius_m: float | None = None
    step_length_m: float = 0.05
    step_length_action: bool = False
    step_length_range_m: tuple[float, float] = (0.01, 0.10)
    max_turn_deg: float = 80.0
    turn_rate_deg_s: float = 180.0
    speed_m_s: float = 0.25
    max_substep_displacement_m: float = 0.01
    sensors: str = "realistic"
    ideal_max_range_m: float = 4.0
    sensor_models: SensorConfig = field(default_factory=SensorConfig)
    samples_per_step: int = 5
    fusion: str = "adaptive"
    adaptive_fusion: AdaptiveFusionConfig = field(default_factory=AdaptiveFusionConfig)
    # FaultConfig first: a bad mapping then reports its own error, not "expected a string".
    faults: FaultConfig | str = "none"
    on_collision: str = "terminate"
    goal_mode: str = "point"
    goal_radius_m: float = 0.2
    goal_heading_deg: float = 90.0
    far_side_margin_m: float = 0.5
    reward: RewardConfig = field(default_factory=RewardConfig)

    def __post_init__(self) -> None:
        for name in ("body_length_m", "body_width_m", "step_length_m", "turn_rate_deg_s", "speed_m_s",
                     "max_substep_displacement_m", "ideal_max_range_m", "goal_radius_m", "far_side_margin_m"):
            check_positive(name, getattr(self, name))
        check_choice("body", self.body, BODY_SHAPES)
        if self.body_radius_m is not None:
            check_positive("body_radius_m", self.body_radius_m)
        check_range("max_turn_deg", self.max_turn_deg, 1e-6, 180.0)
        check_positive("step_length_range_m[0]", self.step_length_range_m[0])
        if self.step_length_range_m[1] < self.step_length_range_m[0]:
            raise ConfigError(f"step_length_range_m: longest must be >= shortest, got {list(self.step_length_range_m)}")
        check_choice("sensors", self.sensors, ("realistic", "ideal"))
        if not 1 <= self.samples_per_step <= 100:
            raise ConfigError(f"samples_per_step: must be in [1, 100], got {self.samples_per_step}")
        check_choice("fusion", self.fusion, FUSION_METHODS)
        check_fault_spec("faults", self.faults)
        check_choice("on_collision", self.on_collision, ("terminate", "continue"))
        check_choice("goal_mode", self.goal_mode, ("point", "heading"))
        if self.goal_mode == "heading" and self.reward.progress_metric == "geodesic":
            raise ConfigError("reward.progress_metric: 'geodesic' needs a goal point; use 'euclidean' with goal_mode='heading'")
        if self.scenario not in BUILT_IN_SCENARIOS and not self.scenario.lower().endswith((".yaml", ".yml", ".json")):
            raise ConfigError(f"scenario: expected one of {list(BUILT_IN_SCENARIOS)} or a .yaml/.json layout path, "
                              f"got {self.scenario!r}{suggest(self.scenario, BUILT_IN_SCENARIOS)}")

    @property
    def robot_body(self) -> Body:
        """The body geometry these settings describe (`RobotBody` rectangle or `CircleBody` disc)."""
        rectangle = RobotBody(self.body_length_m, self.body_width_m)
        if self.body == "circle":
            return CircleBody(self.body_radius_m if self.body_radius_m is not None else rectangle.circumradius_m)
        return rectangle


def load_env_config(config: EnvConfig | Mapping[str, Any] | str | Path | None = None, **overrides: Any) -> EnvConfig:
    """Resolve an env config from a preset name (`configs/env/<name>.yaml`), a YAML path, a mapping or an
    EnvConfig, with keyword overrides merged on top (nested mappings merge key by key)."""
    if isinstance(config, EnvConfig):
        if not overrides:
            return config
        data: Mapping[str, Any] = to_dict(config)
    elif config is None:
        data = {}
    elif isinstance(config, Mapping):
        data = config
    else:
        path = Path(config)
        if path.suffix not in (".yaml", ".yml"):
            path = CONFIG_DIR / "env" / f"{config}.yaml"
            if not path.exists():
                names = sorted(p.stem for p in (CONFIG_DIR / "env").glob("*.yaml"))
                raise ConfigError(f"config: unknown env preset {str(config)!r}; presets: {names}")
        data = load_yaml(path)
    return from_dict(EnvConfig, merge(data, overrides))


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

    Distances beyond 100 cm read as 100 (the paper's domain). In heading mode theta is the bearing of
    the goal heading. With `sensors="realistic"` (default) d1..d5 are the fused distances of each group's
    ultrasonic + infrared pair (`fusion="adaptive"` or `"paper"`) and theta uses the compass heading; with
    `sensors="ideal"` they are exact ray distances and the true heading.

    ## Info
    Every step: `pose`, `clearance_m`, `collision`, `contacts`, `reached_goal`, `distance_to_goal_m`,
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

    ## Starting State
    The scenario's start pose: fixed for "paper" and layout files, drawn from `reset(seed=...)` for
    "random" (start, goal and obstacles) and "paper-random" (obstacles).

    ## Episode End
    Terminated when the goal is reached or, with `on_collision="terminate"` (default), when the body
    touches an obstacle or a wall. Truncated by the registered time limit (600 steps).

    ## Arguments
    `gym.make("UGVAvoid-v0", config=None, render_mode=None, **overrides)`: `config` is a preset name from
    `configs/env/`, a YAML path, a mapping or an `EnvConfig`; keyword overrides are `EnvConfig` fields
    (unknown keys raise ValueError with a suggestion). `body="circle"` (radius `body_radius_m`, default the
    rectangle's 0.191 m circumradius) replaces the rectangle by the disc of the paper's simulation. `reset(options={"layout": {...}})` runs one episode
    on a given layout mapping. Sensor options: `sensors="realistic" | "ideal"`, `sensor_models={...}` (every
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
        # A fixed scenario is read (and checked) once; the layout file itself is never written.
        drawn = self.config.scenario in DRAWN_SCENARIOS
        self.fixed_layout = None if drawn else resolve_layout(self.config.scenario, self.body)
        self.sensors = self._make_sensors()
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2 if self.config.step_length_action else 1,), np.float32)
        low = np.array([0.0] * 5 + [-OBS_BEARING_MAX_DEG], dtype=np.float32)
        high = np.array([OBS_DISTANCE_MAX_CM] * 5 + [OBS_BEARING_MAX_DEG], dtype=np.float32)
        self.observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        self.world: World | None = None
        self._renderer = None

    # -- episode --------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        layout_spec = options.pop("layout", None)
        if options:
            raise ValueError(f"reset options: unknown keys {sorted(options)}; supported: ['layout']")
        if layout_spec is not None:
            self.layout = layout_spec if isinstance(layout_spec, Layout) else resolve_layout(layout_spec, self.body)
        elif self.fixed_layout is not None:
            self.layout = self.fixed_layout
        else:
            self.layout = DRAWN_SCENARIOS[self.config.scenario](self.np_random, self.config.random_field, self.body)
        self.world = World(self.layout, self.body)
        self.clearance_field = ClearanceField(self.layout.obstacles, (self.layout.width, self.layout.height), self.body)
        self.sensors.reset(self.np_random)
        self.steps = 0
        self.contacts = 0
        self.path_length_m = 0.0
        self.time_s = 0.0
        self.trail = [(self.layout.start.x, self.layout.start.y)]
        self.goal_distance_m = self._goal_distance(self.world.pose)
        self.geodesic = None
        if self.config.reward.progress_metric == "geodesic":
            # Free cells keep half the body width (plus 2 cm) from everything: where the centre can drive.
            self.geodesic = GeodesicField(self.layout, self.body.width_m / 2 + 0.02, self.config.reward.geodesic_cell_m)
        self.progress_distance_m = self._progress_distance(self.world.pose)
        self.clearance_m = self.clearance_field.distance(*self.world.pose)
        observation, info = self._observe(collided=False, reached=False, reward_terms=dict.fromkeys(self._reward_names, 0.0))
        if self.render_mode == "human":
            self.render()
        return observation, info

    _reward_names = ("progress", "goal", "collision", "step", "clearance")

    def step(self, action):
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        cfg = self.config
        fractions = self._action_fractions(action, 2 if cfg.step_length_action else 1)
        deflection_deg = fractions[0] * cfg.max_turn_deg
        step_length_m = cfg.step_length_m
        if cfg.step_length_action:
            shortest, longest = cfg.step_length_range_m
            step_length_m = shortest + (fractions[1] + 1.0) / 2.0 * (longest - shortest)
        result = self.world.move(
            turn_rad=-math.radians(deflection_deg),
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
        }
        observation, info = self._observe(result.collided, reached, reward_terms)
        info["deflection_deg"] = deflection_deg
        info["substeps"] = result.substeps
        terminated = reached or (result.collided and cfg.on_collision == "terminate")
        if self.render_mode == "human":
            self.render()
        return observation, float(sum(reward_terms.values())), terminated, False, info

    # -- helpers --------------------------------------------------------------------------------------
    def _make_sensors(self) -> IdealSensors | RealisticSensors:
        cfg = self.config
        if cfg.sensors == "ideal":
            return IdealSensors(self.body, cfg.ideal_max_range_m)
        return RealisticSensors(self.body, cfg.sensor_models, cfg.samples_per_step, cfg.fusion, cfg.adaptive_fusion,
                                resolve_faults(cfg.faults))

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
        if self.config.goal_mode == "point":
            return math.hypot(self.layout.goal[0] - pose.x, self.layout.goal[1] - pose.y)
        direction = math.radians(self.config.goal_heading_deg)
        cos, sin = math.cos(direction), math.sin(direction)
        limits = []
        if cos > 1e-9:
            limits.append((self.layout.width - pose.x) / cos)
        elif cos < -1e-9:
            limits.append(-pose.x / cos)
        if sin > 1e-9:
            limits.append((self.layout.height - pose.y) / sin)
        elif sin < -1e-9:
            limits.append(-pose.y / sin)
        return max(0.0, min(limits))

    def _progress_distance(self, pose: Pose) -> float:
        """The distance whose decrease the progress term pays [m]."""
        return self.geodesic.distance(pose.x, pose.y) if self.geodesic is not None else self.goal_distance_m

    def _reached(self, pose: Pose) -> bool:
        if self.config.goal_mode == "point":
            return self.goal_distance_m <= self.config.goal_radius_m
        return self.goal_distance_m <= self.config.far_side_margin_m

    def _goal_bearing_deg(self, pose: Pose, heading_rad: float) -> float:
        if self.config.goal_mode == "point":
            direction = math.atan2(self.layout.goal[1] - pose.y, self.layout.goal[0] - pose.x)
        else:
            direction = math.radians(self.config.goal_heading_deg)
        return relative_bearing_deg(heading_rad, direction)

    def _observe(self, collided: bool, reached: bool, reward_terms: dict[str, float]):
        pose = self.world.pose
        self.measurement: Measurement = self.sensors.measure(self.world, pose, self.np_random)
        bearing = self._goal_bearing_deg(pose, self.measurement.heading_rad)
        observation = np.empty(6, dtype=np.float32)
        observation[:5] = np.clip(self.measurement.distances_cm, 0.0, OBS_DISTANCE_MAX_CM)
        observation[5] = bearing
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
