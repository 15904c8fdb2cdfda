"""ugv-benchmark's --workers: by default every usable core, with the rows of --workers 1 (the route
observation's planner and the sensed-map teacher included, whose compiled kernels run in each worker)."""

import csv
import json
import os

from ugv_avoid import benchmark
from ugv_avoid.benchmark.cli import build_parser, local_workers, usable_cores


def exact_rows(path):
    """results.csv without the wall-time columns (the latency is the one thing a worker count may change)."""
    with open(path, newline="") as handle:
        rows = list(csv.DictReader(handle))
    keep = [c for c in benchmark.CSV_COLUMNS if c not in benchmark.WALL_TIME_COLUMNS]
    return [[row[c] for c in keep] for row in rows]


def test_the_default_is_every_usable_core_and_an_explicit_count_is_kept():
    parser = build_parser()
    expected = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    assert usable_cores() == max(1, expected)
    assert local_workers(parser.parse_args([])) == usable_cores()
    assert local_workers(parser.parse_args(["--workers", "1"])) == 1
    assert local_workers(parser.parse_args(["--workers", "3"])) == 3
    assert local_workers(parser.parse_args(["--backend", "ray"])) is None  # Ray: every CPU of the cluster
    assert f"every core this process may use, {usable_cores()} here" in " ".join(parser.format_help().split())


def test_default_workers_give_the_rows_of_one_process(tmp_path):
    args = ["--controllers", "fnn,expert-sensed,fuzzy", "--scenarios", "random:2"]
    assert benchmark.main(args + ["--workers", "1", "--out", str(tmp_path / "one")]) == 0
    assert benchmark.main(args + ["--out", str(tmp_path / "default")]) == 0
    assert json.loads((tmp_path / "default" / "summary.json").read_text())["workers"] == usable_cores()
    one = exact_rows(tmp_path / "one" / "results.csv")
    assert len(one) == 6 and one == exact_rows(tmp_path / "default" / "results.csv")


def test_jobs_run_the_largest_batches_first_and_every_episode_once():
    from ugv_avoid.benchmark.api import plan_benchmark
    from ugv_avoid.benchmark.runner import make_jobs

    plan = plan_benchmark(controllers="fuzzy,fnn-table2", scenarios="paper,random:20", episodes=5, workers=2)
    jobs = make_jobs(plan)
    sizes = [len(job.seeds) for job in jobs]
    assert sizes == sorted(sizes, reverse=True) and sizes[0] == 10 and sizes[-1] == 2
    episodes = sorted((job.controller, task) for job in jobs for task in job.tasks)
    assert episodes == sorted((spec, task.index) for task in plan.tasks() for spec in task.controllers)
