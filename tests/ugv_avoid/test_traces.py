"""traces.npz round-trips: what load_traces reads back is, row by row, what the episodes recorded."""

import json

import numpy as np
import pytest

from ugv_avoid.benchmark.plan import FaultSetting, Scenario
from ugv_avoid.benchmark.runner import BenchmarkEpisode, TaskResult, failed_episode
from ugv_avoid.benchmark.traces import TRACE_FIELDS, load_traces, write_traces
from ugv_avoid.evaluation import EpisodeResult
from ugv_gym.geometry import RobotBody
from ugv_gym.scenarios import paper_layout


def recorded(controller: str, seed: int, steps: int, rng: np.random.Generator) -> BenchmarkEpisode:
    trace = {"pose": rng.normal(size=(steps + 1, 3)), "sensed": rng.uniform(0, 80, (steps + 1, 5)).astype(np.float32),
             "action": rng.uniform(-80, 80, steps), "clearance": rng.uniform(0, 1, steps + 1)}
    result = EpisodeResult(controller=controller, scenario="paper", seed=seed, outcome="timeout", steps=steps, time_s=1.0,
                           path_length_m=1.0, min_clearance_m=0.1, fraction_sensed_above_10cm=1.0, heading_changes=0,
                           total_abs_steering_deg=0.0, median_latency_us=1.0, episode_return=0.0, trace=trace)
    return BenchmarkEpisode(result, "mild", 2.0, 0.0, env=json.dumps({"seed": seed}))


@pytest.fixture
def tasks():
    rng = np.random.default_rng(0)
    layout = paper_layout(RobotBody())
    scenario = Scenario("paper", "paper", (7, 8, 9))
    error = failed_episode("fnn", scenario, FaultSetting("mild", "mild"), 9, RuntimeError("no model"))
    return [TaskResult(0, layout, [recorded("fuzzy", 7, 12, rng), recorded("fnn", 7, 0, rng)]),
            TaskResult(1, layout, [recorded("fuzzy", 8, 3, rng), error]),
            TaskResult(2, None, [failed_episode("fuzzy", scenario, FaultSetting("mild", "mild"), 9, RuntimeError("x"))])]


def test_each_row_reads_back_as_recorded(tasks, tmp_path):
    write_traces(tmp_path / "traces.npz", tasks)
    episodes = [e for task in tasks for e in task.episodes]
    layouts = [task.layout for task in tasks for _ in task.episodes]
    read = load_traces(tmp_path / "traces.npz")
    assert len(read) == len(episodes)
    for back, episode, layout in zip(read, episodes, layouts):
        assert (back["controller"], back["scenario"], back["faults"], back["env"], back["seed"]) == (
            episode.result.controller, episode.result.scenario, episode.faults, episode.env, episode.result.seed)
        # The field in the layout-file format (which names a field by its file, not inside it).
        assert (None if back["layout"] is None else back["layout"].to_dict()) == (None if layout is None else layout.to_dict())
        for field in TRACE_FIELDS:
            if episode.result.trace is None:  # a failed episode recorded none: no steps
                assert len(back[field]) == 0
            else:  # strict: the same shape and dtype too
                np.testing.assert_array_equal(back[field], episode.result.trace[field], strict=True)
    assert [read[3][field].shape for field in TRACE_FIELDS] == [(0, 3), (0, 5), (0,), (0,)]


def test_a_run_without_rows_writes_a_readable_file(tmp_path):
    write_traces(tmp_path / "traces.npz", [])
    assert load_traces(tmp_path / "traces.npz") == []


def test_the_earlier_layout_is_still_read(tasks, tmp_path):
    """Runs written before the concatenated layout (one array per episode and field) read back the same."""
    write_traces(tmp_path / "now.npz", tasks)
    now = load_traces(tmp_path / "now.npz")
    arrays = {f"layout/{k}": np.array(json.dumps(None if t.layout is None else t.layout.to_dict())) for k, t in enumerate(tasks)}
    for i, episode in enumerate(now):
        arrays.update({f"episode/{i}/{field}": episode[field] for field in TRACE_FIELDS})
    for name in ("controller", "scenario", "faults", "env"):
        arrays[name] = np.array([e[name] for e in now], dtype=str)
    arrays["seed"] = np.array([e["seed"] for e in now], dtype=np.int64)
    arrays["layout_index"] = np.array([k for k, t in enumerate(tasks) for _ in t.episodes], dtype=np.int64)
    np.savez_compressed(tmp_path / "before.npz", **arrays)
    before = load_traces(tmp_path / "before.npz")
    assert [{k: v for k, v in e.items() if k not in TRACE_FIELDS} for e in before] == [
        {k: v for k, v in e.items() if k not in TRACE_FIELDS} for e in now]
    for a, b in zip(before, now):
        for field in TRACE_FIELDS:
            np.testing.assert_array_equal(a[field], b[field])
    del arrays["episode/1/action"]  # an episode's array missing: one line, not a KeyError
    np.savez_compressed(tmp_path / "broken.npz", **arrays)
    with pytest.raises(ValueError, match="broken.npz: episode/1/action: missing"):
        load_traces(tmp_path / "broken.npz")


@pytest.mark.parametrize("change, match", [
    (lambda a: a.update(offsets=a["offsets"][:-1]), "offsets: expected"),
    (lambda a: a.update(offsets=a["offsets"].astype(float)), "offsets: expected"),
    (lambda a: a["offsets"].__setitem__((-1, 0), a["offsets"][-1, 0] + 5), "column 'pose'"),
    (lambda a: a["offsets"].__setitem__((1, 2), -1), "column 'action'"),
    (lambda a: a.update(seed=a["seed"][:-1]), "seed: missing"),
    (lambda a: a["layout_index"].__setitem__(0, 7), "layout_index: 7 names no layout"),
    (lambda a: a.pop("layouts"), "layouts: missing"),
    (lambda a: a.update(pose=a["pose"][:, :2]), r"pose of row 0: shape \(13, 2\), expected \(n, 3\)"),
])
def test_a_malformed_file_is_refused_in_one_line_naming_the_file_and_the_array(tasks, tmp_path, change, match):
    write_traces(tmp_path / "traces.npz", tasks)
    with np.load(tmp_path / "traces.npz") as data:
        arrays = {name: data[name].copy() for name in data.files}
    change(arrays)
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(ValueError, match=match) as error:
        load_traces(tmp_path / "bad.npz")
    assert str(tmp_path / "bad.npz") in str(error.value) and "\n" not in str(error.value)
