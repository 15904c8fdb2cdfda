"""The geodesic distance field used for progress shaping."""

import math

import gymnasium as gym
import numpy as np
import pytest
from env_helpers import empty_layout

from ugv_gym.geodesic import GeodesicField
from ugv_gym.layout import Layout


def test_empty_field_geodesic_is_close_to_the_straight_line():
    layout = Layout.from_dict(empty_layout(goal=(4.5, 4.5)))
    field = GeodesicField(layout, inflation_m=0.15, cell_m=0.05)
    for x, y in [(1.0, 1.0), (2.0, 4.0), (4.0, 1.5)]:
        straight = math.dist((x, y), (4.5, 4.5))
        # 8-connected grid paths are at most ~8% longer than the straight line.
        assert straight - 0.05 <= field.distance(x, y) <= straight * 1.09 + 0.05
    assert field.distance(4.5, 4.5) == pytest.approx(0.0, abs=0.05)


def test_a_wall_makes_the_way_round_longer_and_there_is_no_dead_end_minimum():
    wall = {"type": "rectangle", "center": [2.5, 2.0], "size": [0.2, 4.0]}  # open only above y = 4
    layout = Layout.from_dict(empty_layout(start=(1.0, 1.0, 0.0), goal=(4.0, 1.0), obstacles=[wall]))
    field = GeodesicField(layout, inflation_m=0.15, cell_m=0.05)
    behind_wall = field.distance(2.2, 1.0)
    assert behind_wall > 2 * (4.0 - 2.0) + 1.0  # up past the wall's end and down again
    # Straight-line progress would pay for driving up to the wall (1.8 m to go); the geodesic distance is
    # 4x that there, and it falls only when the robot heads for the opening.
    assert behind_wall > 3.5 * math.dist((2.2, 1.0), (4.0, 1.0))
    assert field.distance(1.8, 3.0) < field.distance(1.8, 1.0) - 1.5


def test_geodesic_progress_reward_option():
    env = gym.make("UGVAvoid-v0", scenario="random", sensors="ideal", reward={"progress_metric": "geodesic"}).unwrapped
    env.reset(seed=5)
    before = env.progress_distance_m
    _, _, _, _, info = env.step(np.array([0.0], dtype=np.float32))
    assert info["reward_terms"]["progress"] == pytest.approx(before - env.progress_distance_m)
    assert env.progress_distance_m >= info["distance_to_goal_m"] - 0.05  # the way round is never shorter
    with pytest.raises(ValueError, match="progress_metric: 'geodesic' needs a goal point"):
        gym.make("UGVAvoid-v0", goal_mode="heading", reward={"progress_metric": "geodesic"})


def test_geodesic_fields_are_planned_once_per_layout():
    from ugv_gym.geodesic import geodesic_field
    from ugv_gym.geometry import RobotBody
    from ugv_gym.scenarios import RandomFieldConfig, seeded_random_layout

    layout, _ = seeded_random_layout(5, RandomFieldConfig(), RobotBody())
    first = geodesic_field(layout, 0.15, 0.1)
    assert geodesic_field(seeded_random_layout(5, RandomFieldConfig(), RobotBody())[0], 0.15, 0.1) is first
    assert geodesic_field(layout, 0.15, 0.05) is not first  # another grid
    fresh = GeodesicField(layout, 0.15, 0.1)
    assert np.array_equal(fresh.values, first.values)


def test_the_batch_reads_each_robots_field_bit_for_bit_as_the_field_does():
    from ugv_gym.geodesic import GeodesicBatch

    small = GeodesicField(Layout.from_dict(empty_layout(goal=(4.5, 4.5))), inflation_m=0.15, cell_m=0.1)
    wall = {"type": "rectangle", "center": [2.5, 2.0], "size": [0.2, 4.0]}
    large = Layout.from_dict(empty_layout(width=7.0, height=6.0, goal=(6.0, 1.0), obstacles=[wall]))
    large = GeodesicField(large, inflation_m=0.15, cell_m=0.05)
    batch = GeodesicBatch(3)
    batch.set(0, small)
    batch.set(2, large)  # grows the padding; robot 0's field stays as it was
    batch.set(1, small)
    rng = np.random.default_rng(0)
    xy = rng.uniform(-0.5, 7.5, size=(200, 2))  # outside the fields too: clamped like the field's own lookup
    index = rng.integers(0, 3, size=200)
    got = batch.distance(index, xy)
    fields = [small, small, large]
    expected = np.array([fields[n].distance(x, y) for n, (x, y) in zip(index, xy)])
    assert np.array_equal(got, expected)
