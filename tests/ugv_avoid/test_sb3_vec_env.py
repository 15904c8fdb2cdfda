"""The SB3 adapter of the vector env: SB3's conventions (terminal observations in infos), the training seed
schedule of `TrainingSeeds`, and an SB3 algorithm training on it."""

import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from ugv_avoid.evaluation import make_env
from ugv_avoid.ppo import TrainingSeeds
from ugv_avoid.sb3_vec_env import SB3VecEnv, training_vec_env
from ugv_gym.vector_env import UGVAvoidVectorEnv


def test_terminal_observations_and_time_limits_are_in_the_infos():
    env = SB3VecEnv(UGVAvoidVectorEnv(3, scenario="paper", sensors="ideal", max_episode_steps=8,
                                      autoreset_mode=AutoresetMode.SAME_STEP))
    env.seed(0)
    observations = env.reset()
    assert observations.shape == (3, 6)
    for _ in range(8):
        observations, rewards, dones, infos = env.step(np.zeros((3, 1), dtype=np.float32))
    assert dones.all() and rewards.dtype == np.float32
    for i, info in enumerate(infos):
        assert info["TimeLimit.truncated"] and info["terminal_observation"].shape == (6,)
        assert not np.array_equal(info["terminal_observation"], observations[i])  # the new episode's first is returned
    assert env.get_attr("resets") == [2, 2, 2]


def test_the_training_schedule_is_train_ppos_per_env_schedule():
    count, offset = 3, 17
    vector = training_vec_env({"scenario": "random", "sensors": "ideal", "max_episode_steps": 4}, "standard", count, offset)
    vector.reset()
    single = TrainingSeeds(make_env({"scenario": "random", "sensors": "ideal"}), index=1, count=count, offset=offset)
    single.reset()
    assert vector.env.layouts[1] == single.unwrapped.layout
    for _ in range(4):
        vector.step(np.zeros((count, 1), dtype=np.float32))
    single.reset()
    assert vector.env.layouts[1] == single.unwrapped.layout  # the second field of robot 1 too
    vector.env_method("set_reset_count", 5, indices=[1])
    assert vector.get_attr("resets", indices=[1]) == [5]


def test_extended_observation_appends_the_scaled_goal_distance():
    env = training_vec_env({"scenario": "paper", "sensors": "ideal"}, "extended", 2)
    observations = env.reset()
    assert observations.shape == (2, 7) and env.observation_space.shape == (7,)
    assert 0.0 < observations[0, 6] <= 1.0


def test_an_sb3_algorithm_trains_on_it():
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor

    env = VecMonitor(training_vec_env({"scenario": "random", "sensors": "ideal"}, "standard", 4))
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu",
                policy_kwargs={"net_arch": [16]})
    model.learn(512)
    assert model.num_timesteps >= 512


def test_it_needs_same_step_autoreset():
    with pytest.raises(ValueError, match="SAME_STEP"):
        SB3VecEnv(UGVAvoidVectorEnv(2, sensors="ideal"))
