"""Your own controller in the benchmark: module:attr (objects and factories, with workers), LABEL=SPEC, the
run_benchmark API, a user's SAC script run unchanged, stable figure styles and TensorBoard scalars."""

import csv
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ugv_avoid import benchmark, figures
from ugv_avoid.benchmark import run_benchmark
from ugv_avoid.controllers import make_controller, parse_spec, split_label

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
README = Path(__file__).resolve().parents[2] / "README.md"


def rows(path):
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def exact(path):
    keep = [c for c in benchmark.CSV_COLUMNS if c not in benchmark.WALL_TIME_COLUMNS]
    return [[row[c] for c in keep] for row in rows(path)]


@pytest.fixture
def example_modules(monkeypatch):
    monkeypatch.syspath_prepend(str(EXAMPLES))


def test_a_python_controller_runs_as_object_and_factory_with_workers(example_modules, tmp_path):
    args = ["--controllers", "obj=my_controller:controller,mine=my_controller:GapFollower,fuzzy", "--scenarios", "random:2"]
    assert benchmark.main(args + ["--workers", "1", "--out", str(tmp_path / "one")]) == 0
    assert benchmark.main(args + ["--workers", "2", "--out", str(tmp_path / "two")]) == 0
    assert exact(tmp_path / "one" / "results.csv") == exact(tmp_path / "two" / "results.csv")
    results = rows(tmp_path / "one" / "results.csv")
    assert [r["controller"] for r in results[:3]] == ["obj", "mine", "fuzzy"]
    # An object and a factory of the same controller drive the same episodes.
    by = {c: [(r["outcome"], r["steps"], r["path_length_m"]) for r in results if r["controller"] == c] for c in ("obj", "mine")}
    assert by["obj"] == by["mine"]


def test_run_benchmark_writes_the_outputs_and_returns_the_summary(tmp_path):
    class Turner:
        def __init__(self):
            self.starts = 0

        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            self.starts += bool(episode_start[0])
            return np.array([0.2], np.float32), state

    turner = Turner()
    summary = run_benchmark({"turner": turner, "table2": "fnn-table2"}, scenarios="paper,random:1", episodes=1,
                            out=tmp_path / "api", progress=False)
    assert turner.starts == 2  # the object itself was driven: one paper episode and one random field
    assert summary["controllers"] == ["turner", "table2"] and summary["out"] == str(tmp_path / "api")
    assert {p.name for p in (tmp_path / "api").iterdir()} >= {"results.csv", "traces.npz", "summary.json", "summary.md",
                                                            "trajectories_paper.png", "trajectories_random.png"}
    assert [g["scenario"] for g in summary["groups"]] == ["paper", "random"]
    assert summary["groups"][0]["controllers"]["turner"]["episodes"] == 1


@pytest.mark.parametrize("spec, message", [
    ("nosuchmodule_xyz:thing", r"cannot import 'nosuchmodule_xyz'"),
    ("my_controller:missing", r"my_controller has no attribute 'missing'"),
    ("my_controller:BEARINGS_DEG", r"ndarray has no predict\(observation, state, episode_start, deterministic\) method"),
])
def test_bad_python_controllers_are_one_line(spec, message, example_modules, tmp_path, capsys):
    assert benchmark.main(["--controllers", spec, "--scenarios", "random:1", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and re.search(message, err[0]), err
    assert not (tmp_path / "x").exists()


def test_spec_grammar():
    assert parse_spec("sb3:runs/a.zip")[:2] == ("sb3", "runs/a.zip")
    assert parse_spec("pkg.mod:make.factory")[:2] == ("python", "pkg.mod:make.factory")
    assert split_label("mine=sb3:a.zip") == ("mine", "sb3:a.zip")
    assert split_label("fnn") == ("fnn", "fnn")
    with pytest.raises(ValueError, match="empty path"):
        parse_spec("sb3")
    with pytest.raises(ValueError, match="unknown controller 'fuzy' \\(did you mean 'fuzzy'\\?\\)"):
        parse_spec("fuzy")
    with pytest.raises(ValueError, match="controller label 'a b'"):
        split_label("a b=fnn")
    with pytest.raises(ValueError, match="takes no path"):
        parse_spec("fuzzy:x")


def test_readme_shows_the_sac_script_that_is_shipped():
    script = (EXAMPLES / "train_sac.py").read_text()
    body = script.split('"""', 2)[2].strip()
    assert body in README.read_text()
    assert len(body.splitlines()) <= 22


def test_a_users_sac_script_trains_and_its_model_runs_through_the_benchmark(tmp_path):
    from ugv_avoid import sb3_convert

    out = tmp_path / "sac"
    subprocess.run([sys.executable, str(EXAMPLES / "train_sac.py"), "--timesteps", "101", "--out", str(out)], check=True,
                   cwd=tmp_path, timeout=300, capture_output=True)
    with pytest.raises(ValueError, match="vecnormalize.pkl: VecNormalize statistics as a pickle"):
        make_controller(f"sb3:{out / 'model.zip'}", None)  # refused until converted once
    assert sb3_convert.main([str(out / "vecnormalize.pkl")]) == 0
    assert benchmark.main(["--controllers", f"sac=sb3:{out / 'model.zip'}", "--scenarios", "random:1", "--out",
                           str(tmp_path / "b")]) == 0
    assert [r["controller"] for r in rows(tmp_path / "b" / "results.csv")] == ["sac"]
    controller = make_controller(f"sb3:{out / 'model.zip'}", None)
    assert controller.statistics is not None and "SAC" in repr(controller)


def test_each_controller_keeps_its_style_whatever_the_order():
    forward = ["fuzzy", "fnn", "ppo", "sb3:runs/sac.zip", "mine"]
    assert figures.controller_colors(forward) == figures.controller_colors(list(reversed(forward)))
    styles = [figures.controller_style(name) for name in figures.KNOWN_STYLES]
    assert len({(s.color, s.linestyle) for s in styles}) == len(styles)
    # Red is the goal's; collisions are marked in black, unlike every path.
    assert all(s.color not in ("red", "tab:red") for s in styles)
    assert figures.COLLISION_MARKER["markerfacecolor"] == "black"
    assert figures.controller_style("fnn-paper").linestyle != figures.controller_style("fnn-table2").linestyle
    widths = figures.path_widths(forward)
    assert all(a > b for a, b in zip([widths[n] for n in forward], [widths[n] for n in forward[1:]]))


def test_benchmark_summary_as_tensorboard_scalars(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    summary = run_benchmark("fnn-table2", scenarios="random:1", out=tmp_path / "tb", tensorboard=True, progress=False)
    events = EventAccumulator(str(tmp_path / "tb" / "tensorboard"))
    events.Reload()
    tag = "benchmark/none/random/fnn-table2/success_rate"
    assert tag in events.Tags()["scalars"]
    assert events.Scalars(tag)[0].value == pytest.approx(summary["groups"][0]["controllers"]["fnn-table2"]["success_rate"])


def test_benchmark_tensorboard_without_the_package_is_one_line(monkeypatch, tmp_path, capsys):
    from ugv_avoid import tracking

    monkeypatch.setattr(tracking, "is_installed", lambda module: module != "tensorboard")
    assert benchmark.main(["--controllers", "fuzzy", "--scenarios", "random:1", "--tensorboard", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--tensorboard needs the tensorboard package: pip install 'ugv-avoid[tensorboard]'" in err[0]
    assert not (tmp_path / "x").exists()
