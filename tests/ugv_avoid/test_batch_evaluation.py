"""Batched episodes on the vector env: the per-episode loop's results, whatever the number of robots."""

import dataclasses

import pytest

from ugv_avoid.batch_evaluation import run_batch
from ugv_avoid.controllers import make_controller
from ugv_avoid.evaluation import make_env, run_episode

SEEDS = list(range(1_000_000, 1_000_010))


def _without_latency(result):
    return dataclasses.replace(result, median_latency_us=0.0)


@pytest.fixture(scope="module")
def fnn():
    return make_controller("fnn", make_env({"sensors": "ideal"}))


def test_batched_episodes_measure_like_the_per_episode_loop(fnn):
    overrides = {"scenario": "random", "sensors": "ideal"}
    env = make_env(overrides)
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


def test_results_do_not_depend_on_the_number_of_robots(fnn):
    overrides = {"scenario": "random", "faults": "mild"}
    episodes = [(seed, None) for seed in SEEDS[:6]]
    few = [_without_latency(r) for r in run_batch(fnn, episodes, overrides, robots=2, name="fnn")]
    many = [_without_latency(r) for r in run_batch(fnn, episodes, overrides, robots=6, name="fnn")]
    assert few == many


def test_closed_loop_rates_are_batched_and_equal_the_per_episode_ones(fnn, monkeypatch):
    """train-fnn's closed-loop selection and search score through `closed_loop`: batched on the vector env for
    a batched controller, with the per-episode rates (realistic sensors: the same noise per seed)."""
    from ugv_avoid import batch_evaluation, evaluation

    env = {"scenario": "random"}
    calls = []
    real = batch_evaluation.run_batch
    monkeypatch.setattr(batch_evaluation, "run_batch", lambda *a, **k: calls.append(len(a[1])) or real(*a, **k))
    batched = evaluation.closed_loop(fnn, SEEDS[:8], env)
    assert calls == [8]  # one batch of the eight fields
    monkeypatch.setattr(batch_evaluation, "can_batch", lambda controller: False)
    single = evaluation.closed_loop(fnn, SEEDS[:8], env)
    assert batched == single
