"""The body option: the real rectangle or the disc of the paper's simulation, followed by every part of the env."""

import math

import gymnasium as gym
import numpy as np
import pytest
from env_helpers import empty_layout

from ugv_common.config import ConfigError
from ugv_gym.env import load_env_config
from ugv_gym.geometry import CircleBody, RobotBody
from ugv_gym.layout import Layout, LayoutError
from ugv_gym.planner import PlanningError, shortest_path_length


def make_env(layout: dict, **overrides):
    env = gym.make("UGVAvoid-v0", **overrides).unwrapped
    env.reset(seed=0, options={"layout": layout})
    return env


def test_the_circle_body_defaults_to_the_rectangles_turning_circle():
    config = load_env_config(None, body="circle")
    assert config.robot_body == CircleBody(math.hypot(0.28, 0.26) / 2)
    assert config.robot_body.circumradius_m == pytest.approx(0.19105, abs=1e-5)
    assert load_env_config(None, body="circle", body_radius_m=0.15).robot_body == CircleBody(0.15)
    assert load_env_config(None).robot_body == RobotBody(0.28, 0.26)
    with pytest.raises(ConfigError, match="body: unknown value 'circel'.*did you mean 'circle'"):
        load_env_config(None, body="circel")
    with pytest.raises(ConfigError, match=r"body_radius_m: must be in \[0.05, 2.0\], got -0.1"):
        load_env_config(None, body="circle", body_radius_m=-0.1)


def test_ideal_sensors_sit_on_the_circle_and_read_exact_distances():
    radius = 0.2
    env = make_env(empty_layout(start=(2.0, 1.0, 90.0), goal=(2.0, 4.5)), body="circle", body_radius_m=radius,
                   sensors="ideal", ideal_max_range_m=10.0)
    mounts = np.array(env.sensors.mounts.positions)
    np.testing.assert_allclose(np.hypot(mounts[:, 0], mounts[:, 1]), radius, atol=1e-12)
    expected = [2.0 - radius, 2.0 * math.sqrt(2.0) - radius, 5.0 - 1.0 - radius, 3.0 * math.sqrt(2.0) - radius, 3.0 - radius]
    np.testing.assert_allclose(env.measurement.true_distances_m, expected, atol=1e-6)
    assert env.clearance_m == pytest.approx(1.0 - radius)


def test_a_disc_turning_in_place_never_touches_what_a_rectangle_corner_hits():
    # A wall 0.17 m ahead of the centre: the rectangle's front is 3 cm from it, its corners sweep 0.191 m.
    wall = {"type": "rectangle", "center": [2.17 + 0.05, 2.5], "size": [0.1, 2.0]}
    layout = empty_layout(start=(2.0, 2.5, 0.0), obstacles=[wall])
    rectangle = make_env(layout, sensors="ideal", step_length_m=1e-3)
    disc = make_env(layout, sensors="ideal", body="circle", body_radius_m=0.15, step_length_m=1e-3)
    assert rectangle.clearance_m == pytest.approx(0.03) and disc.clearance_m == pytest.approx(0.02)
    _, _, terminated, _, info = rectangle.step(np.array([0.5], dtype=np.float32))  # turn 40 deg right
    assert info["collision"] and terminated
    _, _, terminated, _, info = disc.step(np.array([0.5], dtype=np.float32))
    assert not info["collision"] and not terminated
    assert info["clearance_m"] == pytest.approx(0.02 - 1e-3 * math.cos(math.radians(40)), abs=1e-9)


def test_a_disc_driving_into_an_obstacle_collides_at_its_radius():
    circle = {"type": "circle", "center": [3.0, 2.5], "radius": 0.3}
    env = make_env(empty_layout(start=(2.02, 2.5, 0.0), obstacles=[circle]), body="circle", body_radius_m=0.2,
                   sensors="ideal")
    steps = 0
    while True:
        _, _, terminated, _, info = env.step(np.array([0.0], dtype=np.float32))
        steps += 1
        if terminated:
            break
    assert info["collision"]
    # Contact when the centre comes within 0.5 m of the obstacle's centre, at x = 2.5: in the tenth 5 cm step.
    assert steps == 10
    assert env.world.pose.x == pytest.approx(2.5, abs=0.011)


def test_the_planner_inflates_by_the_discs_radius():
    # Two walls leave a 0.34 m gap on the direct route: a 0.05 m disc plus the 0.1 m margin passes it, the
    # rectangle's 0.191 m turning circle does not, even without a margin.
    walls = [{"type": "rectangle", "center": [2.5, 1.17], "size": [0.2, 2.32]},
             {"type": "rectangle", "center": [2.5, 3.83], "size": [0.2, 2.32]}]
    layout = Layout.from_dict(empty_layout(start=(1.0, 2.5, 0.0), goal=(4.0, 2.5), obstacles=walls))
    assert shortest_path_length(layout, CircleBody(0.05)) == pytest.approx(3.0)
    with pytest.raises(PlanningError, match="radius 0.191 m"):
        shortest_path_length(layout, RobotBody())


def test_the_start_check_follows_the_body():
    # A circle whose edge is 0.16 m from the start: clear of the rectangle's 0.14 m half-length, not of the disc.
    data = empty_layout(start=(1.0, 2.5, 0.0), obstacles=[{"type": "circle", "center": [1.46, 2.5], "radius": 0.3}])
    Layout.from_dict(data, body=RobotBody())
    with pytest.raises(LayoutError, match=r"start: the body at \(1.0, 2.5\) overlaps obstacles\[0\]"):
        Layout.from_dict(data, body=CircleBody())
    with pytest.raises(LayoutError, match="does not fit inside"):
        Layout.from_dict(empty_layout(start=(0.18, 2.5, 0.0)), body=CircleBody())


def test_rendering_draws_the_body_it_simulates():
    scale = 580 / 5.0  # px per m (600 px window, 10 px border, 5 m field)
    extent = {}
    for body in ("rectangle", "circle"):
        env = gym.make("UGVAvoid-v0", body=body, render_mode="rgb_array", sensors="ideal").unwrapped
        env.reset(seed=0, options={"layout": empty_layout(start=(2.0, 2.5, 0.0))})
        for _ in range(20):  # 1 m away from the start marker, which has the body's colour
            env.step(np.array([0.0], dtype=np.float32))
        frame = env.render()
        env.close()
        rows, columns = np.nonzero(np.all(frame == (31, 119, 180), axis=-1))
        columns = columns[columns > 10 + 2.5 * scale]
        extent[body] = np.ptp(columns) + 1
    assert extent["rectangle"] == pytest.approx(0.28 * scale, abs=3)
    assert extent["circle"] == pytest.approx(2 * 0.19105 * scale, abs=3)
