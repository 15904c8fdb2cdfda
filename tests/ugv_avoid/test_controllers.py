"""The controller registry: every controller states the action scale it was built for, and refuses another."""

import gymnasium as gym
import numpy as np
import pytest

import ugv_gym  # noqa: F401  (registers UGVAvoid-v0)
from ugv_avoid.controllers import make_controller
from ugv_avoid.evaluation import run_episode


@pytest.fixture(scope="module")
def narrow_env():
    env = gym.make("UGVAvoid-v0", max_turn_deg=60.0, sensors="ideal")
    yield env
    env.close()


@pytest.mark.parametrize("spec", ["fuzzy", "fnn-table2", "fnn", "ppo"])
def test_a_controller_made_for_80_deg_refuses_a_60_deg_env(spec, narrow_env):
    with pytest.raises(ValueError, match=rf"controller '{spec}' scales its actions for max_turn_deg=80 deg, but the env "
                                         r"has max_turn_deg=60 deg \(every command would be scaled by 0\.75\)"):
        make_controller(spec, narrow_env)


def test_run_episode_refuses_a_mismatched_controller_built_elsewhere(narrow_env):
    from fnn_torch import FuzzyController

    with pytest.raises(ValueError, match="FuzzyController scales its actions for max_turn_deg=80 deg"):
        run_episode(narrow_env, FuzzyController.from_table2())


def test_the_expert_takes_the_env_scale(narrow_env):
    expert = make_controller("expert", narrow_env)
    result = run_episode(narrow_env, expert, seed=3, record_trace=True)
    assert expert.max_turn_deg == 60.0
    assert np.abs(result.trace["action"]).max() <= 60.0
