"""Every setting of UGVAvoid-v0 as one typed, validated config: `EnvConfig`, its reward weights and its presets.

`load_env_config` is the one way from a preset name, a YAML file, a mapping or keyword overrides to an
`EnvConfig`; the env, the training configs, replay and export all parse env settings through it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from ugv_common.config import (ConfigError, check_choice, check_range, from_dict, load_yaml, merge, shown,
                               suggest, to_dict)
from ugv_common.resources import preset_file
from ugv_gym.faults import FaultConfig, check_fault_spec
from ugv_gym.fusion import FUSION_METHODS, AdaptiveFusionConfig
from ugv_gym.geometry import BODY_SHAPES, Body, CircleBody, RobotBody
from ugv_gym.obstacle_memory import ObstacleMemoryConfig
from ugv_gym.scenarios import BUILT_IN_SCENARIOS, DRAWN_SCENARIOS, RandomFieldConfig, is_layout_path
from ugv_gym.sensors import SensorConfig


#: The named reward terms, in the order the env sums them (`info["reward_terms"]`; one weight each in RewardConfig).
REWARD_TERMS = ("progress", "goal", "collision", "step", "clearance", "smoothness", "steering")
REWARD_WEIGHT_LIMIT = 1e6  # |weight| of a reward term: far beyond any shaping, short of float trouble
#: The env observations (`ugv_gym.observation`): the readings, the obstacle memory, the memory with the route bearing.
OBSERVATIONS = ("standard", "memory", "route")
# (floor, ceiling) of each physical setting. The floors keep a step finite and bounded in time: the number of
# sub-steps is the step's sweep over max_substep_displacement_m, a turn lasts its angle over the turn rate.
LIMITS = {
    "body_length_m": (0.05, 2.0),  # [m] a small ground robot
    "body_width_m": (0.05, 2.0),  # [m]
    "step_length_m": (0.001, 1.0),  # [m]
    "max_turn_deg": (1e-6, 180.0),  # [deg]
    "turn_rate_deg_s": (1.0, 3600.0),  # [deg/s]
    "speed_m_s": (0.001, 10.0),  # [m/s]
    "max_substep_displacement_m": (0.001, 0.1),  # [m] at most ~1000 contact checks per step
    "ideal_max_range_m": (0.01, 100.0),  # [m]
    "goal_radius_m": (0.01, 10.0),  # [m]
    "goal_heading_deg": (-360.0, 360.0),  # [deg]
    "far_side_margin_m": (0.01, 10.0),  # [m]
    "cost_clearance_m": (0.0, 10.0),  # [m] 0 = the cost counts contacts only
}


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
        smoothness: per unit of change of the steering action since the previous step, |TG_t - TG_t-1| /
            `max_turn_deg` (the previous TG is 0 at the start of an episode; use a negative value): a penalty
            on swinging from one side to the other.
        steering: per unit of steering beyond `steering_threshold_deg`, max(0, |TG| - threshold) /
            `max_turn_deg` (use a negative value): a penalty on the heading changes the benchmark counts.
        steering_threshold_deg: |TG| under which the steering term is 0 [deg] (the benchmark counts a heading
            change above 10 deg).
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
    smoothness: float = 0.0
    steering: float = 0.0
    steering_threshold_deg: float = 10.0
    progress_metric: str = "euclidean"
    geodesic_cell_m: float = 0.10

    def __post_init__(self) -> None:
        for name in REWARD_TERMS:
            check_range(f"reward.{name}", getattr(self, name), -REWARD_WEIGHT_LIMIT, REWARD_WEIGHT_LIMIT)
        check_range("reward.clearance_threshold_m", self.clearance_threshold_m, 0.0, 10.0)
        check_range("reward.steering_threshold_deg", self.steering_threshold_deg, 0.0, 180.0)
        check_choice("reward.progress_metric", self.progress_metric, ("euclidean", "geodesic"))
        check_range("reward.geodesic_cell_m", self.geodesic_cell_m, 0.01, 1.0)


@dataclass(frozen=True)
class EnvConfig:
    """Every setting of UGVAvoid-v0; the defaults are `configs/env/default.yaml`.

    Attributes:
        scenario: "paper" (the fixed nine-obstacle field), "random" (seeded by reset), "paper-random" (the
            paper's description drawn at random per seed: its field, start and goal, three circles, three
            rectangles, three polygons; see `ugv_gym.scenarios`), the path of a .yaml/.json layout file, a
            folder of them, or a list of layout files, folders and "paper"; with several layouts each reset
            draws one from the reset's seed (which also drives the sensor noise).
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
        samples_per_step: readings per sensor and control step, k: the paper fuses "after multiple
            sampling" (section 3.1) without saying how many; the robot stands still while sampling.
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
        cost_clearance_m: `info["cost"]` (safe RL): 0 = 1 per contact step only; > 0 also charges contact-free
            steps closer than this, linearly from 0 to 1 [m].
        observation: "standard" (d1..d5 are the current fused readings) or "memory" (d1..d5 are the
            nearest obstacle per sector from the current readings and the recent hits carried along by
            odometry, `ugv_gym.obstacle_memory`; same six inputs) or "route" (d1..d5 as "memory", and theta
            the bearing of the pursuit point of a route planned on the robot's own sensed map instead of the
            goal bearing, `ugv_gym.sensed_route`; needs goal_mode "point").
        memory: settings of the obstacle memory (`ObstacleMemoryConfig`: max_age_steps, max_distance_m,
            max_range_cm, sector_half_width_deg).
    """

    scenario: str | tuple[str, ...] = "paper"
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
    cost_clearance_m: float = 0.0
    observation: str = "standard"
    memory: ObstacleMemoryConfig = field(default_factory=ObstacleMemoryConfig)

    def __post_init__(self) -> None:
        for name, (low, high) in LIMITS.items():
            check_range(name, getattr(self, name), low, high)
        for index, length in enumerate(self.step_length_range_m):
            check_range(f"step_length_range_m[{index}]", length, *LIMITS["step_length_m"])
        check_choice("body", self.body, BODY_SHAPES)
        if self.body_radius_m is not None:
            check_range("body_radius_m", self.body_radius_m, *LIMITS["body_length_m"])
        if self.step_length_range_m[1] < self.step_length_range_m[0]:
            raise ConfigError(f"step_length_range_m: longest must be >= shortest, got {list(self.step_length_range_m)}")
        check_choice("sensors", self.sensors, ("realistic", "ideal"))
        if isinstance(self.samples_per_step, bool) or not 1 <= self.samples_per_step <= 100:
            raise ConfigError(f"samples_per_step: must be in [1, 100], got {shown(self.samples_per_step)}")
        check_choice("fusion", self.fusion, FUSION_METHODS)
        check_fault_spec("faults", self.faults)
        check_choice("on_collision", self.on_collision, ("terminate", "continue"))
        check_choice("goal_mode", self.goal_mode, ("point", "heading"))
        check_choice("observation", self.observation, OBSERVATIONS)
        if self.observation == "route" and self.goal_mode != "point":
            raise ConfigError("observation: 'route' plans a route to the goal point; it needs goal_mode='point', "
                              f"got {self.goal_mode!r}")
        if self.goal_mode == "heading" and self.reward.progress_metric == "geodesic":
            raise ConfigError("reward.progress_metric: 'geodesic' needs a goal point; use 'euclidean' with goal_mode='heading'")
        check_scenario(self.scenario)

    @property
    def robot_body(self) -> Body:
        """The body geometry these settings describe (`RobotBody` rectangle or `CircleBody` disc)."""
        rectangle = RobotBody(self.body_length_m, self.body_width_m)
        if self.body == "circle":
            return CircleBody(self.body_radius_m if self.body_radius_m is not None else rectangle.circumradius_m)
        return rectangle


def check_scenario(scenario: str | tuple[str, ...]) -> None:
    """Raise ConfigError unless `scenario` is a built-in scenario, a layout path or folder, or a list of layout
    paths, folders and "paper" (files are read when the env is built)."""
    items = (scenario,) if isinstance(scenario, str) else scenario
    if not items:
        raise ConfigError("scenario: an empty list names no layout")
    for index, item in enumerate(items):
        key = "scenario" if isinstance(scenario, str) else f"scenario[{index}]"
        if item in DRAWN_SCENARIOS and isinstance(scenario, str) or item == "paper" or is_layout_path(item) or Path(item).is_dir():
            continue
        if item in DRAWN_SCENARIOS:
            raise ConfigError(f"{key}: {item!r} cannot be mixed with fixed layouts in a list")
        raise ConfigError(f"{key}: expected one of {list(BUILT_IN_SCENARIOS)}, a .yaml/.json layout path or a folder of "
                          f"them, got {item!r}{suggest(item, BUILT_IN_SCENARIOS)}")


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
        data = load_yaml(preset_file("config", config, "env", kind="env"))
    return from_dict(EnvConfig, merge(data, overrides))
