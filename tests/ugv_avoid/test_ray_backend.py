"""Ray gives the same results as this process: the benchmark (with a user's own controller), train-fnn's
data collection and closed-loop evaluation, on one local Ray with 2 CPUs shared by the session."""

import csv

import numpy as np
import pytest

from ugv_avoid import benchmark, seeds
from ugv_avoid.benchmark import load_traces, run_benchmark
from ugv_avoid.datasets import collect_expert, collect_on_policy
from ugv_avoid.evaluation import closed_loop
from ugv_avoid.parallel import Executor, make_backend, open_executor

CONTROLLER_MODULE = '''
import numpy as np


class TowardGoal:
    """Turns toward the goal, away from the nearer front-side reading."""

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        turn = np.clip(obs[5] / 80.0, -1.0, 1.0)
        if obs[1:4].min() < 35.0:
            turn = 0.8 if obs[1] < obs[3] else -0.8
        return np.array([turn], dtype=np.float32), state


controller = TowardGoal()


def make(env):
    return TowardGoal()
'''


def rows(path):
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def assert_same_results(a, b):
    exact = [c for c in benchmark.CSV_COLUMNS if c not in benchmark.WALL_TIME_COLUMNS]
    assert [[r[c] for c in exact] for r in rows(a / "results.csv")] == [[r[c] for c in exact] for r in rows(b / "results.csv")]
    for x, y in zip(load_traces(a / "traces.npz"), load_traces(b / "traces.npz"), strict=True):
        for field in benchmark.TRACE_FIELDS:
            np.testing.assert_array_equal(x[field], y[field])


def test_benchmark_on_ray_equals_one_process_with_a_users_controller(local_ray, user_modules, tmp_path):
    (user_modules / "ray_user_controller.py").write_text(CONTROLLER_MODULE)
    args = ["--controllers", "mine=ray_user_controller:controller,factory=ray_user_controller:make,fuzzy",
            "--scenarios", "random:2", "--episodes", "1"]
    assert benchmark.main(args + ["--out", str(tmp_path / "local")]) == 0
    assert benchmark.main(args + ["--backend", "ray", "--out", str(tmp_path / "ray")]) == 0
    assert_same_results(tmp_path / "local", tmp_path / "ray")
    assert {r["controller"] for r in rows(tmp_path / "ray" / "results.csv")} == {"mine", "factory", "fuzzy"}


def test_run_benchmark_takes_objects_and_factories_on_ray(local_ray, tmp_path):
    class Straight:  # defined here: Ray's cloudpickle carries it to the workers
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            return np.zeros(1, np.float32), state

    controllers = {"straight": Straight(), "made": lambda env: Straight(), "fnn-table2": "fnn-table2"}
    local = run_benchmark(controllers, scenarios="random:2", out=tmp_path / "local", progress=False)
    remote = run_benchmark(controllers, scenarios="random:2", backend="ray", out=tmp_path / "ray", progress=False)
    assert_same_results(tmp_path / "local", tmp_path / "ray")
    assert local["groups"] == remote["groups"] or all(
        {k: v for k, v in a.items() if k != "median_latency_us"} == {k: v for k, v in b.items() if k != "median_latency_us"}
        for ga, gb in zip(local["groups"], remote["groups"]) for a, b in zip(ga["controllers"].values(), gb["controllers"].values()))
    assert remote["backend"].startswith("Ray") and list(remote["controllers"]) == ["straight", "made", "fnn-table2"]


def test_train_fnn_collection_and_closed_loop_on_ray_equal_this_process(local_ray):
    from fnn_torch.fnn import FuzzyNeuralNetwork

    fields = seeds.take(seeds.TRAIN, 2)
    env = {"scenario": "random"}
    with open_executor(make_backend("ray")) as executor:
        assert isinstance(executor, Executor) and executor.parallelism == 2
        expert = collect_expert(fields, env, dart_noise_deg=5.0, noise_seed=3, progress=False, executor=executor)
        driven, outcomes = collect_on_policy(FuzzyNeuralNetwork.from_table2(), fields, env, progress=False, executor=executor)
        rates = closed_loop(FuzzyNeuralNetwork.from_table2(), seeds.take(seeds.VALIDATION, 3), env, executor)
    here = collect_expert(fields, env, dart_noise_deg=5.0, noise_seed=3, progress=False)
    driven_here, outcomes_here = collect_on_policy(FuzzyNeuralNetwork.from_table2(), fields, env, progress=False)
    for name in ("observations", "previous_deg", "labels_deg", "seeds", "steps"):
        np.testing.assert_array_equal(getattr(expert, name), getattr(here, name))
        np.testing.assert_array_equal(getattr(driven, name), getattr(driven_here, name))
    assert outcomes == outcomes_here and len(expert) > 0
    assert rates == closed_loop(FuzzyNeuralNetwork.from_table2(), seeds.take(seeds.VALIDATION, 3), env)


def test_bad_backend_arguments_are_one_line(tmp_path, capsys):
    assert benchmark.main(["--controllers", "fuzzy", "--address", "1.2.3.4:6379", "--out", str(tmp_path / "x")]) == 2
    assert "--address: only the ray backend joins a cluster" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
