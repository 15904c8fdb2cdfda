"""Every setting of UGVAvoid-v0 as one typed, validated config: `EnvConfig`, its reward weights and its presets.

`load_env_config` is the one way from a preset name, a YAML file, a mapping or keyword overrides to an
`EnvConfig`; the env, the training configs, replay and export all parse env settings through it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from ugv_common.config import ConfigError, check_choice, check_positive, check_range, from_dict, load_yaml, merge, suggest, to_dict
from ugv_common.resources import preset_file
from ugv_gym.faults import FaultConfig, check_fault_spec
from ugv_gym.fusion import FUSION_METHODS, AdaptiveFusionConfig
from ugv_gym.geometry import BODY_SHAPES, Body, CircleBody, RobotBody
from ugv_gym.obstacle_memory import ObstacleMemoryConfig
from ugv_gym.scenarios import BUILT_IN_SCENARIOS, RandomFieldConfig
from ugv_gym.sensors import SensorConfig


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
        observation: "standard" (d1..d5 are the current fused readings) or "memory" (d1..d5 are the
            nearest obstacle per sector from the current readings and the recent hits carried along by
            odometry, `ugv_gym.obstacle_memory`; same six inputs).
        memory: settings of the obstacle memory (`ObstacleMemoryConfig`: max_age_steps, max_distance_m,
            max_range_cm, sector_half_width_deg).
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
    observation: str = "standard"
    memory: ObstacleMemoryConfig = field(default_factory=ObstacleMemoryConfig)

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
        check_choice("observation", self.observation, ("standard", "memory"))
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
        data = load_yaml(preset_file("config", config, "env", kind="env"))
    return from_dict(EnvConfig, merge(data, overrides))
