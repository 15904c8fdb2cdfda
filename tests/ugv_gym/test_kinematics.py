"""kinematics: the paper's sign convention and the action <-> deflection scale, the one home of both."""

import math

import gymnasium as gym
import numpy as np
import pytest

import ugv_gym  # noqa: F401  (registers UGVAvoid-v0)
from ugv_gym.kinematics import (Pose, action_to_deflection_deg, ccw_rad_to_paper_deg, deflection_to_action,
                                paper_deg_to_ccw_rad, relative_bearing_deg, turn_then_advance)
from ugv_gym.sensors import SENSOR_ANGLES_DEG, SensorMounts


def test_a_negative_paper_angle_is_a_left_turn_counter_clockwise():
    assert paper_deg_to_ccw_rad(-90.0) == pytest.approx(math.pi / 2)
    assert ccw_rad_to_paper_deg(paper_deg_to_ccw_rad(37.5)) == pytest.approx(37.5)
    # Turning by TG = -90 from heading +x faces +y (left), then the step goes up.
    pose = turn_then_advance(Pose(0.0, 0.0, 0.0), -90.0, 1.0)
    assert (pose.x, pose.y, pose.heading) == pytest.approx((0.0, 1.0, math.pi / 2))
    # A goal to the left has a negative bearing: the TG that faces it.
    assert relative_bearing_deg(0.0, math.pi / 2) == pytest.approx(-90.0)


def test_sensor_d1_looks_left():
    mounts = SensorMounts.on_contour(ugv_gym.EnvConfig().robot_body, SENSOR_ANGLES_DEG)
    assert mounts.angles_rad[0] == pytest.approx(math.pi / 2)  # d1 at -90 deg in the paper: left, counter-clockwise


@pytest.mark.parametrize("max_turn_deg", [80.0, 60.0, 45.0])
def test_action_and_deflection_convert_both_ways_and_clip(max_turn_deg):
    for deflection in (-max_turn_deg, -12.5, 0.0, 30.0, max_turn_deg):
        assert action_to_deflection_deg(deflection_to_action(deflection, max_turn_deg), max_turn_deg) == pytest.approx(deflection)
    assert deflection_to_action(2 * max_turn_deg, max_turn_deg) == 1.0
    assert action_to_deflection_deg(-3.0, max_turn_deg) == -max_turn_deg


def test_env_reports_the_deflection_it_applied_with_its_own_scale():
    env = gym.make("UGVAvoid-v0", max_turn_deg=60.0, sensors="ideal")
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([0.5], dtype=np.float32))
    assert info["deflection_deg"] == action_to_deflection_deg(0.5, 60.0) == 30.0
    env.close()
