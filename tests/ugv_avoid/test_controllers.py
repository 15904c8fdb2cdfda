"""The controller registry: the paper's three parameter sets, rule bases chosen by name, and the action scale every
controller states and checks."""

import gymnasium as gym
import numpy as np
import pytest

import ugv_gym  # noqa: F401  (registers UGVAvoid-v0)
from fnn_torch import FuzzyParameters, RuleBase
from ugv_avoid.controllers import make_controller, parse_spec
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


def test_fnn_table3_holds_the_papers_trained_values_next_to_table2():
    table3 = make_controller("fnn-table3", env=None)
    assert table3.parameter_values() == pytest.approx(dict(FuzzyParameters.table3().values))
    assert make_controller("fnn-table2", env=None).parameter_values() == pytest.approx(dict(FuzzyParameters.table2().values))
    # Table 3 moves the output by a few degrees at most (4.18 deg at d = (90, 10, 0, 0, 100), theta = -40).
    observation = np.array([90.0, 10.0, 0.0, 0.0, 100.0, -40.0])
    difference = table3.deflection_deg(observation[None])[0] - make_controller("fnn-table2", None).deflection_deg(observation[None])[0]
    assert abs(difference) == pytest.approx(4.18, abs=0.01)


@pytest.mark.parametrize("name", ["fuzzy", "fnn-table2", "fnn-table3"])
def test_the_rule_based_controllers_take_a_rule_base_by_name(name):
    default, chosen = make_controller(name, None), make_controller(f"{name}@free_side", None)
    assert default.rule_base == RuleBase.load() and chosen.rule_base == RuleBase.load("free_side")
    # One rule fires alone at each observation. Table 1 row 2 (F,N,F,F,F, LF -> TL) is in both tables;
    # N,N,F,N,F with the goal left is ST for nearest_free, TR for free_side (more free sensors on the right).
    table_1_row_2 = np.array([[100.0, 0.0, 100.0, 100.0, 100.0, -40.0]])
    unpublished = np.array([[0.0, 0.0, 100.0, 0.0, 100.0, -80.0]])
    assert default.deflection_deg(table_1_row_2) == pytest.approx(chosen.deflection_deg(table_1_row_2))
    assert default.deflection_deg(table_1_row_2)[0] < -60.0
    assert default.deflection_deg(unpublished)[0] == pytest.approx(0.0, abs=0.5)
    assert chosen.deflection_deg(unpublished)[0] > 60.0
    assert parse_spec(f"{name}@free_side").rules == "free_side"


@pytest.mark.parametrize("spec, message", [
    ("fnn-tabel3", "unknown controller 'fnn-tabel3'.*did you mean 'fnn-table3'"),
    ("fuzzy@free_sde", "rule base: unknown value 'free_sde' \\(did you mean 'free_side'\\?\\)"),
    ("fnn-paper@free_side", "takes no @RULES"),
    ("fuzzy@/nonexistent/rules.csv", "no rule table /nonexistent/rules.csv"),
    ("fuzzy:x.pt", "takes no path"),
])
def test_bad_specs_are_one_clear_error(spec, message):
    with pytest.raises(ValueError, match=message):
        parse_spec(spec)
