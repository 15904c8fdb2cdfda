"""The obstacle memory (observation="memory"): sectors after a turn, limits, determinism, reset, batches."""

import math

import numpy as np
import pytest

from env_helpers import empty_layout
from ugv_avoid.evaluation import make_env
from ugv_common.config import ConfigError
from ugv_gym.geometry import RobotBody
from ugv_gym.obstacle_memory import ObstacleMemory, ObstacleMemoryConfig

FAR = 400.0


def memory_at_origin(config=None, count=1):
    memory = ObstacleMemory(RobotBody(), config, count)
    memory.reset(slice(None), np.zeros((count, 2)), np.zeros(count))
    return memory


def test_a_hit_seen_before_stays_in_its_sector_after_a_turn():
    memory = memory_at_origin()
    seen = memory.observe(np.array([[FAR, FAR, 50.0, FAR, FAR]]), None, np.array([0.0]), np.array([0.0]))
    assert seen[0, 2] == pytest.approx(50.0) and np.isinf(seen[0, [0, 1, 3, 4]]).all() == False  # noqa: E712
    # Turn 45 deg to the right (clockwise: the paper's TG = +45) and advance 5 cm: the front beam now reads far,
    # and the obstacle that was ahead lies to the left front (d2).
    after = memory.observe(np.array([[FAR] * 5]), None, np.array([-math.pi / 4]), np.array([0.05]))
    assert after[0, 1] < 60.0, after
    assert after[0, 2] == FAR and after[0, 0] == FAR and after[0, 3] == FAR and after[0, 4] == FAR


def test_hits_are_forgotten_after_max_age_steps_and_beyond_max_distance():
    memory = memory_at_origin(ObstacleMemoryConfig(max_age_steps=3, max_distance_m=1.0))
    memory.observe(np.array([[FAR, FAR, 40.0, FAR, FAR]]), None, np.array([0.0]), np.array([0.0]))
    readings = []
    for _ in range(4):  # drive straight on; the front beam reads far (as if the obstacle were lost)
        readings.append(memory.observe(np.array([[FAR] * 5]), None, np.array([0.0]), np.array([0.01]))[0, 2])
    assert readings[0] < 40.0 and readings[1] < 40.0  # still remembered, and nearer as the robot advanced
    assert readings[2] == FAR and readings[3] == FAR  # three steps old: forgotten
    far_memory = memory_at_origin(ObstacleMemoryConfig(max_distance_m=0.5, max_range_cm=400.0))
    far_memory.observe(np.array([[FAR, FAR, 80.0, FAR, FAR]]), None, np.array([0.0]), np.array([0.0]))
    assert far_memory.observe(np.array([[FAR] * 5]), None, np.array([0.0]), np.array([0.01]))[0, 2] == FAR


def test_far_readings_and_no_reading_values_are_no_hits():
    memory = memory_at_origin()
    out = memory.observe(np.array([[120.0, 80.0, 9.0, FAR, FAR]]), np.array([[False, True, True, False, False]]),
                         np.array([0.0]), np.array([0.0]))
    assert np.isinf(memory.sector_distances_cm()[0, [0, 1, 3, 4]]).all()  # beyond 100 cm, and "beyond 80" evidence
    assert memory.sector_distances_cm()[0, 2] == pytest.approx(9.0)  # "nearer than 10 cm" evidence is a hit
    assert out[0, 0] == 120.0 and out[0, 1] == 80.0  # the readings themselves pass through


def test_a_batch_equals_its_rows_run_alone():
    rng = np.random.default_rng(3)
    batch = memory_at_origin(count=3)
    singles = [memory_at_origin() for _ in range(3)]
    for step in range(30):
        distances = rng.uniform(5, 150, (3, 5))
        compass = rng.uniform(-math.pi, math.pi, 3)
        advanced = np.full(3, 0.05 if step else 0.0)
        together = batch.observe(distances, None, compass, advanced)
        for row, single in enumerate(singles):
            alone = single.observe(distances[row:row + 1], None, compass[row:row + 1], advanced[row:row + 1])
            assert np.array_equal(together[row], alone[0])


def test_memory_observation_is_deterministic_for_a_seed_and_clears_on_reset():
    layout = empty_layout(start=(1.0, 2.5, 0.0), goal=(4.5, 2.5), obstacles=[{"type": "circle", "center": [1.9, 2.5], "radius": 0.2}])
    env = make_env({"scenario": "random", "observation": "memory"})
    standard = make_env({"scenario": "random"})

    def run(which, actions):
        observations = [which.reset(seed=11, options={"layout": layout})[0]]
        for action in actions:
            observations.append(which.step(np.array([action], np.float32))[0])
        return np.array(observations)

    actions = [0.0] * 6 + [0.6, 0.0, 0.0]  # toward the circle, then turn 48 deg away to the right
    first, second = run(env, actions), run(env, actions)
    assert np.array_equal(first, second)
    plain = run(standard, actions)
    assert np.array_equal(first[0], plain[0])  # the memory draws nothing: same sensor noise, nothing remembered yet
    assert np.all(first[:, :5] <= plain[:, :5]) and np.any(first[:, :5] < plain[:, :5] - 5.0)  # it remembers
    # After a reset the memory is empty again: the first observation is the sensors' alone.
    again, _ = env.reset(seed=11, options={"layout": layout})
    assert np.array_equal(again, plain[0]) and np.all(env.unwrapped.observer.memory.sector_distances_cm()[0] >= again[:5])


def test_bad_memory_settings_are_rejected():
    with pytest.raises(ConfigError, match="memory.max_age_steps"):
        ObstacleMemoryConfig(max_age_steps=0)
    with pytest.raises(ValueError, match="observation"):
        make_env({"observation": "memroy"})
