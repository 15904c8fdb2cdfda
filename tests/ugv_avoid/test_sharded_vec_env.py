"""The sharded vector env: shards of robots stepped in worker processes give what one vector env of all robots
gives, bit for bit (observations, rewards, dones, infos, terminal observations, seed schedules), and a worker's
failure is raised in the parent."""

from functools import partial

import numpy as np
import pytest

from ugv_avoid.sb3_vec_env import training_vec_env
from ugv_avoid.sharded_vec_env import ShardedVecEnv, robot_shards

# Short episodes, so that auto-resets, terminal observations and the next fields of the schedules come up.
ENV = {"scenario": "random", "observation": "route", "max_episode_steps": 12}


def _shard(env, count, robots):
    # A partial of the library function: a worker unpickles it before it has the test's import path.
    return partial(training_vec_env, env, "standard", count, 5, 4096, robots)


def test_robot_shards_split_contiguously_and_refuse_impossible_counts():
    assert robot_shards(5, 2) == [range(0, 2), range(2, 5)]
    assert robot_shards(4, 4) == [range(k, k + 1) for k in range(4)]
    assert [len(r) for r in robot_shards(256, 3)] == [85, 85, 86]
    with pytest.raises(ValueError, match=r"shards: must be in \[1, 2\] for 2 robots, got 3"):
        robot_shards(2, 3)


def test_shards_in_worker_processes_step_exactly_as_one_vector_env():
    count = 7
    one = training_vec_env(ENV, "standard", count, 5, 4096)
    sharded = ShardedVecEnv([_shard(ENV, count, robots) for robots in robot_shards(count, 3)])
    try:
        assert sharded.num_envs == count and sharded.shards == 3
        assert sharded.observation_space == one.observation_space
        assert np.array_equal(one.reset(), sharded.reset())
        rng = np.random.default_rng(0)
        ended = 0
        for _ in range(30):
            actions = rng.uniform(-1, 1, (count, 1)).astype(np.float32)
            expected, got = one.step(actions), sharded.step(actions)
            for a, b in zip(expected[:3], got[:3]):
                assert a.dtype == b.dtype and np.array_equal(a, b)
            assert len(got[3]) == count
            for a, b in zip(expected[3], got[3]):
                assert a.keys() == b.keys()
                assert all(np.array_equal(a[key], b[key]) for key in a)
            ended += int(expected[2].sum())
        assert ended >= count  # every robot went on to its next training field
        assert sharded.get_attr("resets") == one.get_attr("resets")
        assert sharded.get_attr("resets", indices=[1, 6]) == one.get_attr("resets", indices=[1, 6])
        # train-ppo's resume hook reaches the right robot of the right shard.
        sharded.env_method("set_reset_count", 40, indices=[5])
        one.env_method("set_reset_count", 40, indices=[5])
        assert sharded.get_attr("resets") == one.get_attr("resets")
        sharded.set_attr("resets", 3, indices=[0, 4])
        assert sharded.get_attr("resets", indices=[0, 4]) == [3, 3]
    finally:
        sharded.close()
        one.close()
    sharded.close()  # a second close does nothing


def test_a_failing_worker_is_raised_in_the_parent_naming_the_shard():
    bad = {**ENV, "max_episode_stpes": 5}
    with pytest.raises(RuntimeError, match=r"vector env worker 1 \(shard 1\) failed:(.|\n)*max_episode_stpes"):
        ShardedVecEnv([_shard(ENV, 2, range(0, 1)), _shard(bad, 2, range(1, 2))])


def test_after_a_step_cut_short_in_this_process_the_workers_answer_the_next_command(monkeypatch):
    # train-ppo's Ctrl-C: the local shard's step raises while the workers' answers are still in the pipes,
    # then the checkpoint asks every shard for its reset counts.
    count = 3
    sharded = ShardedVecEnv([_shard(ENV, count, robots) for robots in robot_shards(count, 3)])
    try:
        sharded.reset()
        actions = np.zeros((count, 1), dtype=np.float32)
        sharded.step(actions)

        def interrupted():
            raise KeyboardInterrupt

        monkeypatch.setattr(sharded._local, "step_wait", interrupted)
        with pytest.raises(KeyboardInterrupt):
            sharded.step(actions)
        assert sharded.get_attr("resets") == [1, 1, 1]
        monkeypatch.undo()
        observations, rewards, dones, infos = sharded.step(actions)
        assert observations.shape == (count, 6) and len(infos) == count
    finally:
        sharded.close()
