"""ugv-benchmark through `main(argv)`: every output with its documented columns, external layouts, workers, bad input.

Controllers that need no shipped model (fuzzy, fnn-table2, expert) and a few small scenarios keep it fast.
"""

import csv
import json
import math
import re

import numpy as np
import pytest

from ugv_avoid import benchmark, controllers, machine, seeds
from ugv_avoid.benchmark import CSV_COLUMNS, load_traces, main
from ugv_avoid.evaluation import OUTCOMES
from ugv_gym.layout import load_layout
from ugv_gym.planner import shortest_path_length

# Pinned literally: these are the documented columns of results.csv (README, module docstring).
DOCUMENTED_COLUMNS = [
    "controller", "scenario", "faults", "env", "seed", "outcome", "steps", "time_s", "path_length_m", "shortest_path_m", "spl",
    "min_clearance_m", "fraction_sensed_above_10cm", "heading_changes", "total_abs_steering_deg", "median_latency_us",
    "cpu", "library_versions", "error",
]
FIGURES = ["trajectories_random.png", "trajectories_walls.png", "min_distance_vs_step.png", "min_distance_histogram.png"]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

LAYOUT_TEXT = """\
field: {width: 3.0, height: 3.0}
start: {x: 0.4, y: 0.4, heading_deg: 45}
goal: {x: 2.6, y: 2.6}
obstacles:
  - {type: rectangle, center: [1.5, 1.5], size: [0.7, 0.3], angle_deg: -45}
  - {type: circle, center: [2.3, 0.9], radius: 0.2}
"""


@pytest.fixture(scope="module")
def layout_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("layouts") / "walls.yaml"
    path.write_text(LAYOUT_TEXT)
    return path


def base_args(layout_file, out):
    return ["--controllers", "fuzzy,expert", "--scenarios", f"random:2,{layout_file}", "--episodes", "1", "--out", str(out)]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory, layout_file):
    out = tmp_path_factory.mktemp("bench") / "run"
    assert main(base_args(layout_file, out) + ["--workers", "1"]) == 0  # the reference the slow workers test compares with
    return out


def read_rows(path):
    with open(path, newline="") as handle:
        reader = csv.DictReader(handle)
        return reader.fieldnames, list(reader)


def test_results_csv_has_the_documented_columns_and_one_row_per_episode(run_dir):
    columns, rows = read_rows(run_dir / "results.csv")
    assert columns == DOCUMENTED_COLUMNS == list(CSV_COLUMNS)
    # 2 controllers x (2 random fields + 1 episode of the layout file).
    assert len(rows) == 6
    assert sorted((r["scenario"], r["controller"]) for r in rows) == sorted(
        [(s, c) for s in ("random", "random", "walls") for c in ("fuzzy", "expert")])
    assert {int(r["seed"]) for r in rows if r["scenario"] == "random"} == set(seeds.TEST[:2])
    for row in rows:
        assert row["outcome"] in OUTCOMES
        assert row["faults"] == "none"
        steps, path, shortest, spl = int(row["steps"]), float(row["path_length_m"]), float(row["shortest_path_m"]), float(row["spl"])
        assert steps >= 1 and path > 0 and shortest > 0
        expected_spl = shortest / max(path, shortest) if row["outcome"] == "success" else 0.0
        assert spl == pytest.approx(expected_spl)
        assert 0.0 <= float(row["fraction_sensed_above_10cm"]) <= 1.0
        assert float(row["min_clearance_m"]) >= 0.0
        assert int(row["heading_changes"]) <= steps
        assert float(row["total_abs_steering_deg"]) <= 80.0 * steps + 1e-9
        assert float(row["median_latency_us"]) > 0
        assert row["cpu"] == machine.cpu_model() and row["library_versions"] == machine.library_versions()
        assert row["library_versions"].startswith("python=") and " torch=" in row["library_versions"]
    # The reference controller reaches the goal on these feasible fields; its SPL is then positive.
    assert all(r["outcome"] == "success" and float(r["spl"]) > 0.5 for r in rows if r["controller"] == "expert")


def test_traces_match_the_results_row_by_row(run_dir):
    _, rows = read_rows(run_dir / "results.csv")
    episodes = load_traces(run_dir / "traces.npz")
    assert len(episodes) == len(rows)
    for row, episode in zip(rows, episodes):
        assert (episode["controller"], episode["scenario"], episode["faults"], episode["seed"]) == (
            row["controller"], row["scenario"], row["faults"], int(row["seed"]))
        steps = int(row["steps"])
        assert episode["pose"].shape == (steps + 1, 3)
        assert episode["sensed"].shape == (steps + 1, 5)
        assert episode["action"].shape == (steps,)
        assert episode["clearance"].shape == (steps + 1,)
        assert np.all(np.abs(episode["action"]) <= 80.0)
        assert float(episode["clearance"].min()) == pytest.approx(float(row["min_clearance_m"]))
        # The pose trace is the path that was measured (every step advances along a straight segment).
        travelled = np.linalg.norm(np.diff(episode["pose"][:, :2], axis=0), axis=1).sum()
        assert travelled == pytest.approx(float(row["path_length_m"]), rel=0.02, abs=0.01)
        assert tuple(episode["pose"][0, :2]) == pytest.approx((episode["layout"].start.x, episode["layout"].start.y), abs=1e-9)


def test_external_layout_is_honoured(run_dir, layout_file):
    _, rows = read_rows(run_dir / "results.csv")
    layout = load_layout(layout_file)
    walls = [r for r in rows if r["scenario"] == "walls"]
    assert len(walls) == 2
    for episode in (e for e in load_traces(run_dir / "traces.npz") if e["scenario"] == "walls"):
        assert episode["layout"].obstacles == layout.obstacles
        assert (episode["layout"].width, episode["layout"].height) == (3.0, 3.0)
        assert np.all(episode["pose"][:, :2] <= 3.0)
    # SPL's reference length is the planner's, to the env's goal disc (0.2 m by default).
    assert float(walls[0]["shortest_path_m"]) == pytest.approx(shortest_path_length(layout, goal_radius_m=0.2))


def test_summary_has_rates_with_intervals_per_scenario_group(run_dir):
    # Strict JSON: an undefined mean (e.g. the path length of successes when there are none) is null, not NaN.
    summary = json.loads((run_dir / "summary.json").read_text(), parse_constant=lambda c: pytest.fail(f"{c} in summary.json"))
    assert [g["scenario"] for g in summary["groups"]] == ["random", "walls"]
    _, rows = read_rows(run_dir / "results.csv")
    for group in summary["groups"]:
        assert list(group["controllers"]) == ["fuzzy", "expert"]
        for spec, stats in group["controllers"].items():
            mine = [r for r in rows if r["scenario"] == group["scenario"] and r["controller"] == spec]
            assert stats["episodes"] == len(mine)
            assert sum(stats[f"{o}_rate"] for o in OUTCOMES) == pytest.approx(1.0)
            for outcome in OUTCOMES:
                low, high = stats[f"{outcome}_ci95"]
                assert low <= stats[f"{outcome}_rate"] <= high
            assert stats["success_rate"] == sum(r["outcome"] == "success" for r in mine) / len(mine)
            assert stats["mean_spl"] == pytest.approx(np.mean([float(r["spl"]) for r in mine]))
            assert stats["min_clearance_m"] == pytest.approx(min(float(r["min_clearance_m"]) for r in mine))
            for key in ("mean_heading_changes", "median_latency_us", "mean_min_clearance_m"):
                assert math.isfinite(stats[key])
    markdown = (run_dir / "summary.md").read_text()
    assert "## random\n" in markdown and "## walls\n" in markdown
    assert markdown.count("| controller | episodes | success |") == 2
    assert set(summary["figures"]) == set(FIGURES)


def test_figures_are_pngs(run_dir):
    for name in FIGURES:
        data = (run_dir / name).read_bytes()
        assert data.startswith(PNG_MAGIC) and len(data) > 10_000, name
    assert not (run_dir / "success_vs_faults.png").exists()


@pytest.mark.slow  # half a minute; test_own_controllers checks --workers 2 against --workers 1 in the default run
def test_workers_2_equal_workers_1(run_dir, layout_file, tmp_path):
    out = tmp_path / "parallel"
    assert main(base_args(layout_file, out) + ["--workers", "2"]) == 0
    columns, serial = read_rows(run_dir / "results.csv")
    _, parallel = read_rows(out / "results.csv")
    # median_latency_us is wall time, the one column that may differ between two runs; every other is exact.
    exact = [c for c in columns if c not in benchmark.WALL_TIME_COLUMNS]
    assert [[r[c] for c in exact] for r in parallel] == [[r[c] for c in exact] for r in serial]
    for a, b in zip(load_traces(run_dir / "traces.npz"), load_traces(out / "traces.npz")):
        for field in benchmark.TRACE_FIELDS:
            np.testing.assert_array_equal(a[field], b[field])


def test_faults_run_adds_the_baseline_and_the_severity_figure(tmp_path):
    out = tmp_path / "faults"
    assert main(["--controllers", "fnn-table2", "--scenarios", "random:1", "--faults", "mild", "--out", str(out)]) == 0
    _, rows = read_rows(out / "results.csv")
    assert [r["faults"] for r in rows] == ["none", "mild"]
    assert rows[0]["seed"] == rows[1]["seed"]
    assert (out / "success_vs_faults.png").read_bytes().startswith(PNG_MAGIC)
    summary = json.loads((out / "summary.json").read_text())
    assert [(g["scenario"], g["faults"]) for g in summary["groups"]] == [("random", "none"), ("random", "mild")]


@pytest.fixture()
def bad_layout(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text(LAYOUT_TEXT.replace("radius: 0.2", "radius: -0.2"))
    return path


@pytest.mark.parametrize("args, message", [
    (["--scenarios", "no/such/layout.yaml"], r"--scenarios: 'no/such/layout.yaml': no such layout file or directory"),
    (["--scenarios", "papr"], r"did you mean 'paper'"),
    (["--scenarios", "random:0"], r"expected random:N with N >= 1"),
    (["--scenarios", "BAD_LAYOUT"], r"broken\.yaml: obstacles\[1\]\.radius: must be in \[0\.001, 200\] m, got -0\.2"),
    (["--controllers", "fuzzzy"], r"unknown controller 'fuzzzy' \(did you mean 'fuzzy'\?\)"),
    (["--controllers", "fnn:no/such/model.pt"], r"fnn:no/such/model\.pt: no/such/model\.pt: no such FNN checkpoint"),
    (["--controllers", "fuzzy,fuzzy"], r"'fuzzy' is given twice"),
    (["--faults", "mid"], r"unknown fault preset 'mid' \(did you mean 'mild'\?\)"),
    (["--episodes", "0"], r"--episodes: must be >= 1"),
    (["--workers", "0"], r"--workers: must be >= 1"),
    (["--scenarios", "paper-random:x"], r"expected paper-random:N with N >= 1"),
    (["--scenarios", "headng"], r"did you mean 'heading'"),
    (["--set", "env.sensor=ideal"], r"unknown config key 'sensor' \(did you mean 'sensors'\?\)"),
    (["--set", "env.body=circel"], r"body: unknown value 'circel' \(did you mean 'circle'\?\)"),
    (["--set", "sensor_models.infrared.noise_sd=0.1"], r"'sensor_models.infrared.noise_sd' \(did you mean"),
    (["--set", "env.faults=mild"], r"the env config sets faults='mild': give fault settings with --faults"),
    (["--env-config", "no/such/env.yaml"], r"cannot read config file"),
    (["--env-config", "paper_conditons"], r"unknown env preset 'paper_conditons' \(did you mean 'paper_conditions'\?\)"),
])
def test_bad_arguments_exit_2_with_one_line(args, message, bad_layout, tmp_path, capsys):
    out = tmp_path / "never"
    args = [str(bad_layout) if a == "BAD_LAYOUT" else a for a in args]
    assert main(args + ["--out", str(out)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith("ugv-benchmark: error: ")
    assert re.search(message, lines[0]), lines[0]
    assert not out.exists()


def test_missing_shipped_model_is_one_line_when_asked_and_skipped_by_default(monkeypatch, tmp_path, capsys):
    missing = tmp_path / "models" / "ppo"
    monkeypatch.setitem(controllers.SHIPPED, "ppo", missing)
    assert main(["--controllers", "ppo", "--scenarios", "random:1", "--out", str(tmp_path / "out")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and f"shipped model {missing} is missing" in lines[0]
    specs, skipped, _ = benchmark.parse_controllers(None)
    assert "ppo" not in specs and skipped["ppo"] == f"shipped model {missing} is missing"
    assert {"fuzzy", "fnn-table2", "expert"} <= set(specs)


def test_seed_offsets_and_full_pick_held_out_seeds(layout_file):
    scenarios = benchmark.parse_scenarios(f"random:3,{layout_file},paper", full=False, episodes=2, seed=5)
    assert [s.label for s in scenarios] == ["paper", "random", "walls"]  # the paper field first
    by_label = {s.label: s for s in scenarios}
    assert by_label["random"].seeds == tuple(seeds.TEST[5:8])
    assert by_label["paper"].seeds == by_label["walls"].seeds == tuple(seeds.TEST[5:7])
    full = benchmark.parse_scenarios("paper", full=True, episodes=1, seed=0)
    assert [(s.label, len(s.seeds)) for s in full] == [("paper", 1), ("random", benchmark.FULL_RANDOM_FIELDS)]


def test_spl():
    assert benchmark.spl(True, 10.0, 5.0) == 0.5
    assert benchmark.spl(True, 4.9, 5.0) == 1.0  # a run may cut the planner's margin; SPL stays <= 1
    assert benchmark.spl(False, 5.0, 5.0) == 0.0
    assert math.isnan(benchmark.spl(True, 5.0, math.nan))


def test_env_flags_round_trip_into_every_output(tmp_path):
    env_file = tmp_path / "conditions.yaml"
    env_file.write_text("sensors: ideal\nbody: circle\n")
    out = tmp_path / "run"
    args = ["--controllers", "fuzzy,fnn-table3", "--scenarios", "paper,paper-random:2,heading", "--episodes", "1",
            "--env-config", str(env_file), "--set", "env.fusion=paper", "--set", "body_radius_m=0.15",
            "--set", "env.reward.goal=3", "--out", str(out)]
    assert main(args) == 0
    wanted = {"sensors": "ideal", "body": "circle", "body_radius_m": 0.15, "fusion": "paper", "reward": {"goal": 3.0}}
    summary = json.loads((out / "summary.json").read_text())
    from ugv_common.config import difference, to_dict
    from ugv_gym.env_config import EnvConfig

    assert difference(summary["env"], to_dict(EnvConfig())) == wanted  # summary.json holds the whole config
    _, rows = read_rows(out / "results.csv")
    extra = {"paper": {}, "paper-random": {"scenario": "paper-random"}, "heading": {"goal_mode": "heading"}}
    assert {row["scenario"] for row in rows} == set(extra)
    for row in rows:
        assert json.loads(row["env"]) == {**wanted, **extra[row["scenario"]]}
    assert {g["scenario"]: g["env"] for g in summary["groups"]} == {k: {**wanted, **v} for k, v in extra.items()}
    assert [t["env"] for t in load_traces(out / "traces.npz")] == [row["env"] for row in rows]
    # The recorded settings rebuild each episode exactly: same steps, outcome and trace.
    import gymnasium as gym

    from ugv_avoid.controllers import make_controller
    from ugv_avoid.evaluation import run_episode

    traces = load_traces(out / "traces.npz")
    for row, trace in zip(rows, traces):
        env = gym.make("UGVAvoid-v0", **json.loads(row["env"]))
        options = {"layout": trace["layout"]} if row["scenario"] == "heading" else None
        again = run_episode(env, make_controller(row["controller"], env), seed=int(row["seed"]), options=options,
                            record_trace=True)
        assert (again.steps, again.outcome) == (int(row["steps"]), row["outcome"])
        np.testing.assert_array_equal(again.trace["pose"], trace["pose"])
        env.close()
    assert "Env settings of its episodes" in (out / "summary.md").read_text()


def test_the_paper_random_and_heading_groups(layout_file):
    scenarios = benchmark.parse_scenarios("heading,paper-random:3,random:2", full=False, episodes=2, seed=4)
    by_label = {s.label: s for s in scenarios}
    assert by_label["paper-random"].seeds == by_label["random"].seeds[:2] + (seeds.TEST[6],)
    assert by_label["paper-random"].is_random and not by_label["heading"].is_random
    heading = by_label["heading"]
    assert (heading.source, heading.seeds, dict(heading.env), heading.start_heading_deg) == (
        "paper", tuple(seeds.TEST[4:6]), {"goal_mode": "heading"}, 90.0)
    from ugv_gym.env_config import EnvConfig

    shifted = benchmark.parse_scenarios("heading", full=False, episodes=1, seed=0, env=EnvConfig(goal_heading_deg=60.0))
    assert shifted[0].start_heading_deg == 60.0
    plan = benchmark.Plan(("fuzzy", "expert", "fnn", "fnn-memory"), {}, scenarios, (benchmark.FaultSetting("none", None),), 2, 4, 1)
    # The expert plans to a goal point, and so does the route the shipped fnn reads; fnn-memory steers by the bearing.
    assert plan.controllers_for(heading) == ("fuzzy", "fnn-memory")
    assert plan.controllers_for(by_label["random"]) == ("fuzzy", "expert", "fnn", "fnn-memory")


def test_batched_jobs_give_the_per_episode_rows(layout_file, tmp_path, monkeypatch):
    """The benchmark batches each controller's episodes on the vector env (the expert one per robot); with ideal
    sensors every row equals the row of the same episode run alone in the pymunk env (up to the vector env's
    1e-6 equivalence)."""
    from ugv_avoid.benchmark import runner

    args = ["--controllers", "fuzzy,fnn-table2,ppo,expert", "--scenarios", f"random:6,{layout_file}", "--episodes", "2",
            "--set", "sensors=ideal", "--workers", "1"]  # one process: the patches below reach every job
    batched_calls = []
    real = runner.run_batch_with_layouts
    monkeypatch.setattr(runner, "run_batch_with_layouts", lambda controller, episodes, *a, **k: (
        batched_calls.append(len(episodes)) or real(controller, episodes, *a, **k)))
    assert main([*args, "--out", str(tmp_path / "batched")]) == 0
    # One batch per (scenario, controller); the expert (true state) runs one per robot.
    assert sorted(batched_calls) == [2, 2, 2, 2, 6, 6, 6, 6]
    monkeypatch.setattr(runner, "can_batch", lambda controller: False)
    monkeypatch.setattr(runner, "bound_to_env", lambda controller: False)
    assert main([*args, "--out", str(tmp_path / "single")]) == 0
    columns, batched = read_rows(tmp_path / "batched" / "results.csv")
    _, single = read_rows(tmp_path / "single" / "results.csv")
    assert [(r["controller"], r["scenario"], r["seed"]) for r in batched] == [(r["controller"], r["scenario"], r["seed"]) for r in single]
    same = [a for a, b in zip(batched, single) if (a["outcome"], a["steps"]) == (b["outcome"], b["steps"])]
    assert len(same) >= len(single) - 1
    for a, b in zip(batched, single):
        assert (a["shortest_path_m"], a["faults"], a["error"]) == (b["shortest_path_m"], b["faults"], b["error"])  # the same field
        if a in same:
            for column in ("time_s", "path_length_m", "spl", "min_clearance_m", "total_abs_steering_deg"):
                assert float(a[column]) == pytest.approx(float(b[column]), abs=1e-5), column
            assert a["heading_changes"] == b["heading_changes"]
    for a, b in zip(load_traces(tmp_path / "batched" / "traces.npz"), load_traces(tmp_path / "single" / "traces.npz")):
        if len(a["pose"]) == len(b["pose"]):
            np.testing.assert_allclose(a["pose"], b["pose"], atol=1e-5)


def test_a_batch_that_fails_is_rerun_episode_by_episode(monkeypatch):
    """A controller that cannot take a batch: its job reruns episode by episode, and every episode is measured."""
    from ugv_avoid.benchmark import runner
    from ugv_avoid.benchmark.plan import FaultSetting, Scenario

    class OneAtATime:
        max_turn_deg = 80.0

        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            observation = np.atleast_2d(observation)
            if observation.shape[0] > 1:
                raise RuntimeError("one observation at a time")
            return np.zeros(1, np.float32), state

    monkeypatch.setattr(runner, "can_batch", lambda controller: True)
    episode_runner = runner.EpisodeRunner(sources={"odd": OneAtATime()})
    scenario = Scenario("random", "random", tuple(seeds.take(seeds.VALIDATION, 3)))
    job = runner.Job(FaultSetting("none", None), scenario, "odd", (0, 1, 2), scenario.seeds)
    rows = episode_runner.run(job)
    assert [index for index, _, _ in rows] == [0, 1, 2]
    assert all(episode.error == "" and episode.result.outcome in OUTCOMES and layout is not None for _, layout, episode in rows)
