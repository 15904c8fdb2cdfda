"""Batched episodes on the vector env: the per-episode loop's results, whatever the number of robots."""

import dataclasses

import pytest

from ugv_avoid.batch_evaluation import PerRobot, run_batch
from ugv_avoid.controllers import build_controller, make_controller
from ugv_avoid.evaluation import make_env, observation_of, run_episode

SEEDS = list(range(1_000_000, 1_000_010))


def _without_latency(result):
    return dataclasses.replace(result, median_latency_us=0.0)


@pytest.fixture(scope="module")
def fnn():
    return make_controller("fnn", make_env({"sensors": "ideal"}))


def test_batched_episodes_measure_like_the_per_episode_loop(fnn):
    overrides = {"scenario": "random", "sensors": "ideal"}
    env = make_env(overrides, observation=observation_of(fnn))  # run_batch observes as the controller reads
    single = [run_episode(env, fnn, seed=seed, name="fnn") for seed in SEEDS]
    batched = run_batch(fnn, [(seed, None) for seed in SEEDS], overrides, robots=4, name="fnn")
    assert [r.seed for r in batched] == SEEDS
    same = sum(a.outcome == b.outcome and a.steps == b.steps for a, b in zip(single, batched))
    assert same >= len(SEEDS) - 1  # ideal sensors: the same episodes, up to the vector env's equivalence
    for a, b in zip(single, batched):
        if a.steps == b.steps:
            assert b.min_clearance_m == pytest.approx(a.min_clearance_m, abs=1e-6)
            assert b.path_length_m == pytest.approx(a.path_length_m, abs=1e-6)
            assert b.heading_changes == a.heading_changes


@pytest.mark.parametrize("spec", ["fnn", "fuzzy", "fnn-table2"])
def test_results_do_not_depend_on_the_number_of_robots(spec):
    """Bit for bit whatever the batch: 12 robots at once (more than 8, where the FNN of Table 2 once switched
    to a tensor path that rounded differently, until the batch had shrunk) and 3 at a time."""
    overrides = {"scenario": "random", "faults": "mild"}
    controller = make_controller(spec, make_env(overrides))
    episodes = [(seed, None) for seed in range(SEEDS[0], SEEDS[0] + 12)]
    few = [_without_latency(r) for r in run_batch(controller, episodes, overrides, robots=3, name=spec)]
    many = [_without_latency(r) for r in run_batch(controller, episodes, overrides, robots=12, name=spec)]
    assert few == many


@pytest.mark.parametrize("spec", ["expert", "expert-sensed"])
def test_experts_run_per_robot_give_the_per_episode_results(spec):
    """The planning experts, one per robot of the vector env, give the single env's episodes exactly (realistic
    sensors: the same noise draws), whatever the number of robots."""
    overrides = {"scenario": "random", "faults": "mild"}
    env = make_env(overrides)
    single = [_without_latency(run_episode(env, make_controller(spec, env), seed=seed, name=spec)) for seed in SEEDS[:4]]
    for robots in (1, 3):
        per_robot = PerRobot(lambda view: build_controller(spec, view), env.unwrapped.config.max_turn_deg)
        batched = run_batch(per_robot, [(seed, None) for seed in SEEDS[:4]], overrides, robots=robots, name=spec)
        assert [_without_latency(r) for r in batched] == single
