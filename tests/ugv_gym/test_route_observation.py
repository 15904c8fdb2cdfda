"""observation="route": the memory's d1..d5 and, as theta, the bearing of the route over the robot's own
sensed map (`ugv_gym.sensed_route`), shared with the sensed-map teacher."""

import numpy as np
import pytest

from env_helpers import empty_layout
from ugv_avoid.evaluation import make_env
from ugv_common.config import ConfigError
from ugv_gym.env_config import EnvConfig
from ugv_gym.sensed_expert import SensedExpertController

WALL = {"type": "rectangle", "center": [2.0, 2.5], "size": [0.3, 1.4], "angle_deg": 0.0}
HIDDEN = {"type": "circle", "center": [2.9, 2.5], "radius": 0.3}  # behind the wall, seen from the start
STRAIGHT = np.array([0.0], np.float32)


def drive(env, layout, actions, seed=0):
    observations = [env.reset(seed=seed, options={"layout": layout})[0]]
    for action in actions:
        observation, _, terminated, truncated, _ = env.step(np.array([action], np.float32))
        observations.append(observation)
        if terminated or truncated:
            break
    return np.array(observations)


def test_theta_is_the_goal_bearing_on_an_empty_map_and_leads_around_a_sensed_wall():
    far_wall = {**WALL, "center": [2.7, 2.5]}  # 1.95 m ahead: beyond the map's 150 cm reach at the start
    layout = empty_layout(start=(0.6, 2.5, 0.0), goal=(4.5, 2.5), obstacles=[far_wall])
    route = drive(make_env({"scenario": "random", "sensors": "ideal", "observation": "route"}), layout, [0.0] * 12)
    memory = drive(make_env({"scenario": "random", "sensors": "ideal", "observation": "memory"}), layout, [0.0] * 12)
    assert np.array_equal(route[:, :5], memory[:, :5])  # d1..d5 are the memory's
    assert np.all(np.abs(memory[:, 5]) < 1e-3)  # the goal is straight ahead all along
    # Nothing sensed yet: the route is the grid's straight line, so theta is the goal's bearing to within one
    # 5 cm cell at the 25 cm look-ahead (11 deg).
    assert abs(route[0, 5]) < 11.4
    assert np.abs(route[-1, 5]) > 20.0  # the wall is in the map: the route turns off to pass it


def test_the_route_never_plans_around_an_obstacle_no_beam_has_returned():
    """Two fields that differ only in an obstacle hidden behind a wall give equal observations, route bearing
    included, until a beam returns the hidden one."""
    with_hidden = empty_layout(start=(0.6, 2.5, 0.0), goal=(4.5, 2.5), obstacles=[WALL, HIDDEN])
    without = empty_layout(start=(0.6, 2.5, 0.0), goal=(4.5, 2.5), obstacles=[WALL])
    env_a = make_env({"scenario": "random", "sensors": "ideal", "observation": "route"})
    env_b = make_env({"scenario": "random", "sensors": "ideal", "observation": "route"})
    obs_a, obs_b = env_a.reset(seed=0, options={"layout": with_hidden})[0], env_b.reset(seed=0, options={"layout": without})[0]
    same_steps = 0
    for _ in range(60):
        if not np.array_equal(env_a.unwrapped.measurement.distances_cm, env_b.unwrapped.measurement.distances_cm):
            break
        assert np.array_equal(obs_a, obs_b)
        same_steps += 1
        action = np.array([np.clip(obs_a[5] / 90.0, -1, 1)], np.float32)  # follow the route
        obs_a, obs_b = env_a.step(action)[0], env_b.step(action)[0]
    assert same_steps >= 10, "the hidden obstacle was seen at once: the test layout does not hide it"


def test_the_route_is_deterministic_for_a_seed_and_clears_on_reset():
    layout = empty_layout(start=(0.6, 2.5, 0.0), goal=(4.5, 2.5), obstacles=[WALL, HIDDEN])
    env = make_env({"scenario": "random", "observation": "route"})
    actions = [0.0] * 10 + [0.4] * 4
    first, second = drive(env, layout, actions, seed=5), drive(env, layout, actions, seed=5)
    assert np.array_equal(first, second)
    fresh = make_env({"scenario": "random", "observation": "route"})
    drive(env, layout, actions, seed=9)  # another episode's map must not leak into the next one
    assert np.array_equal(env.reset(seed=5, options={"layout": layout})[0], fresh.reset(seed=5, options={"layout": layout})[0])


@pytest.mark.parametrize("sensors", ["ideal", "realistic"])
def test_theta_is_the_sensed_teachers_pursuit_bearing_on_odometry(sensors):
    """One implementation: the observation's route is the sensed-map teacher's (pose from odometry), so the
    teacher's pursuit bearing (before its clip and safety filter) is the observation's theta."""
    env = make_env({"scenario": "random", "sensors": sensors, "observation": "route"})
    teacher = SensedExpertController(env, pose_source="odometry")
    observation, _ = env.reset(seed=21)
    for _ in range(80):
        action, _ = teacher.predict(observation)
        assert np.float32(teacher.planner.pursuit_bearing_deg(teacher.pose())) == observation[5]
        observation, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            break


def test_the_route_needs_a_goal_point():
    with pytest.raises(ConfigError, match="goal_mode='point'"):
        EnvConfig(observation="route", goal_mode="heading")
    with pytest.raises(ConfigError, match="observation"):
        EnvConfig(observation="routes")
