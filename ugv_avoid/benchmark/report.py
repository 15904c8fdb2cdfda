"""What a run writes: results.csv, the summaries (JSON and Markdown) and the paper's figures."""

from __future__ import annotations

import csv
import io
import json
import math
import time
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from ugv_avoid import figures, seeds
from ugv_avoid.benchmark.plan import Plan, env_record, episode_env
from ugv_avoid.benchmark.runner import BENCHMARK_OUTCOMES, CSV_COLUMNS, ERROR, RESULT_COLUMNS, BenchmarkEpisode, TaskResult
from ugv_avoid.benchmark.traces import write_traces
from ugv_avoid.evaluation import summarize, wilson_interval
from ugv_avoid.io import write_bytes, write_json, write_text
from ugv_avoid.machine import machine_description
from ugv_avoid.parallel import Backend, Executor
from ugv_common.config import difference, to_dict
from ugv_gym.env_config import EnvConfig
from ugv_gym.layout import Layout

FigureJob = tuple[Callable[..., bytes], tuple]  # a `ugv_avoid.figures` function and its arguments
# Random fields drawn in the trajectory figure: a grid of a few is enough to see how each controller moves.
TRAJECTORY_RANDOM_PANELS = 6
OUTPUT_FILES = ("results.csv", "traces.npz", "summary.json", "summary.md", "min_distance_vs_step.png",
                "min_distance_histogram.png", "success_vs_faults.png")
OUTPUT_FOLDERS = ("tensorboard",)  # --tensorboard's event files


def is_output(name: str) -> bool:
    """Whether a name in the output folder is one a run writes (its files and figures, `--tensorboard`'s folder,
    an interrupted atomic write's temporary)."""
    return (name in OUTPUT_FILES or name in OUTPUT_FOLDERS or (name.startswith("trajectories_") and name.endswith(".png"))
            or (name.startswith(".") and name.endswith(".tmp")))


def _mean(values: Iterable[float]) -> float:
    values = [v for v in values if math.isfinite(v)]
    return float(np.mean(values)) if values else math.nan


def _median(values: Iterable[float]) -> float:
    values = [v for v in values if math.isfinite(v)]
    return float(np.median(values)) if values else math.nan


def controller_summary(episodes: Sequence[BenchmarkEpisode]) -> dict[str, Any]:
    """Rates with 95% Wilson intervals and the mean metrics of one controller's episodes.

    Rates count every episode, failed ones (outcome error) included; the measurements come from the
    episodes that ran."""
    results = [e.result for e in episodes]
    summary: dict[str, Any] = dict(summarize(results))
    errors = sum(r.outcome == ERROR for r in results)
    summary["error_rate"] = errors / len(results) if results else math.nan
    for outcome in BENCHMARK_OUTCOMES:
        count = sum(r.outcome == outcome for r in results)
        summary[f"{outcome}_ci95"] = list(wilson_interval(count, len(results)))
    successes = [r for r in results if r.outcome == "success"]
    ran = [r for r in results if r.outcome != ERROR]  # measurements come from the episodes that ran
    clearances = [r.min_clearance_m for r in ran] or [math.nan]
    summary.update({
        "mean_spl": _mean(e.spl for e in episodes),
        "mean_path_length_success_m": _mean(r.path_length_m for r in successes),
        "mean_time_success_s": _mean(r.time_s for r in successes),
        "min_clearance_m": float(np.min(clearances)),
        "mean_min_clearance_m": float(np.mean(clearances)),
        "median_min_clearance_m": float(np.median(clearances)),
        "errors": [e.error for e in episodes if e.result.outcome == ERROR][:5],
        "mean_fraction_sensed_above_10cm": _mean(r.fraction_sensed_above_10cm for r in results),
        "mean_heading_changes": _mean(r.heading_changes for r in ran),
        "median_heading_changes": float(np.median([r.heading_changes for r in ran])) if ran else math.nan,
        "mean_total_abs_steering_deg": _mean(r.total_abs_steering_deg for r in results),
        "median_latency_us": _median(r.median_latency_us for r in results),
    })
    return summary


def group_episodes(plan: Plan, episodes: Sequence[BenchmarkEpisode]) -> list[dict[str, Any]]:
    """Per (fault setting, scenario group): per controller summary, in plan order."""
    groups = []
    for faults in plan.faults:
        for scenario in plan.scenarios:
            chosen = [e for e in episodes if e.faults == faults.label and e.result.scenario == scenario.label]
            groups.append({
                "scenario": scenario.label,
                "faults": faults.label,
                "env": json.loads(env_record(episode_env(plan.env, scenario, faults))),
                "seeds": [scenario.seeds[0], scenario.seeds[-1]],
                "controllers": {spec: controller_summary([e for e in chosen if e.result.controller == spec])
                                for spec in plan.controllers_for(scenario)},
            })
    return groups


def _percent(rate: float, ci: Sequence[float]) -> str:
    return f"{100 * rate:.0f}% [{100 * ci[0]:.0f}-{100 * ci[1]:.0f}]"


def _number(value: float, digits: int) -> str:
    return "-" if not math.isfinite(value) else f"{value:.{digits}f}"


def summary_markdown(summary: dict[str, Any]) -> str:
    """summary.md: the run's settings and one table per scenario group (and fault setting)."""
    lines = [
        "# Benchmark results",
        "",
        f"Command: `{summary['command']}`  ",
        f"Machine: {summary['machine']}  ",
        f"Wall time: {summary['wall_time_s']:.1f} s on {summary['backend']}  ",
        f"Seeds: held-out test seeds from {summary['seed_start']:,}; {summary['episodes_per_fixed_scenario']} episode(s) "
        "per fixed scenario, one per random field  ",
        f"Env config (what differs from the defaults; summary.json has it whole): "
        f"`{json.dumps(difference(summary['env'], to_dict(EnvConfig())), sort_keys=True)}`",
    ]
    if summary["skipped_controllers"]:
        lines += ["", "Skipped (not in the tables):", ""]
        lines += [f"- {name}: {why}" for name, why in summary["skipped_controllers"].items()]
    lines += ["", "Rates with 95% Wilson intervals. SPL = success x shortest / max(path, shortest). Clearance is the "
              "smallest exact body-to-obstacle distance of an episode (min over episodes / mean). 'sensed > 10 cm' is "
              "the mean share of steps whose smallest sensed distance exceeds 10 cm; heading changes count steps with "
              "|TG| > 10 deg; latency is the median decision time.", ""]
    header = ("| controller | episodes | success | collision | timeout | SPL | clearance min / mean [m] | sensed > 10 cm "
              "| heading changes mean / median | steering [deg] | latency [us] |")
    for group in summary["groups"]:
        faults = "" if len(summary["faults"]) == 1 else f", faults: {group['faults']}"
        lines += [f"## {group['scenario']}{faults}", "", f"Env settings of its episodes: `{json.dumps(group['env'], sort_keys=True)}`",
                  "", header, "|" + "---|" * 11]
        failed = {spec: s for spec, s in group["controllers"].items() if s["error_rate"] > 0}
        for spec, s in group["controllers"].items():
            lines.append(
                f"| {spec} | {s['episodes']} | {_percent(s['success_rate'], s['success_ci95'])} "
                f"| {_percent(s['collision_rate'], s['collision_ci95'])} | {_percent(s['timeout_rate'], s['timeout_ci95'])} "
                f"| {_number(s['mean_spl'], 3)} | {_number(s['min_clearance_m'], 3)} / {_number(s['mean_min_clearance_m'], 3)} "
                f"| {_number(100 * s['mean_fraction_sensed_above_10cm'], 1)}% | {_number(s['mean_heading_changes'], 1)} / "
                f"{_number(s['median_heading_changes'], 0)} "
                f"| {_number(s['mean_total_abs_steering_deg'], 0)} | {_number(s['median_latency_us'], 0)} |")
        for spec, s in failed.items():
            lines.append(f"\n**{spec}: {100 * s['error_rate']:.0f}% of the episodes failed** (outcome error in results.csv; "
                         f"counted as not successful): {s['errors'][0]}")
        lines.append("")
    lines += ["## Figures", ""] + [f"![{name}]({name})" for name in summary["figures"]] + [""]
    return "\n".join(lines)


# -- outputs ---------------------------------------------------------------------------------------------
def results_csv(episodes: Sequence[BenchmarkEpisode]) -> str:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=CSV_COLUMNS, lineterminator="\n")
    writer.writeheader()
    for episode in episodes:
        writer.writerow(episode.row())
    return buffer.getvalue()


def figure_jobs(plan: Plan, task_results: Sequence[TaskResult], episodes: Sequence[BenchmarkEpisode]) -> dict[str, FigureJob]:
    """What each figure is drawn from (file name -> its `ugv_avoid.figures` function and arguments: plain data,
    which a worker process draws while this one writes the results); trajectories and distances show the
    baseline fault setting."""
    baseline = plan.faults[0].label
    by_instance: dict[tuple[str, int], tuple[Layout, dict[str, figures.Run]]] = {}
    for task in task_results:
        if task.episodes[0].faults != baseline or task.layout is None:
            continue
        runs = {e.result.controller: figures.Run(e.result.trace, e.result.outcome) for e in task.episodes
                if e.result.outcome != ERROR}
        by_instance[(task.episodes[0].result.scenario, task.episodes[0].result.seed)] = (task.layout, runs)
    output: dict[str, FigureJob] = {}
    for scenario in plan.scenarios:
        shown = scenario.seeds[:TRAJECTORY_RANDOM_PANELS] if scenario.is_random else scenario.seeds[:1]
        panels = []
        for seed in shown:
            if (scenario.label, seed) not in by_instance:
                continue
            layout, runs = by_instance[(scenario.label, seed)]
            title = f"{scenario.label} field, seed {seed}" if scenario.is_random else f"{scenario.label} (seed {seed})"
            panels.append((title, layout, runs))
        if panels:  # none when every episode of the scenario failed
            output[f"trajectories_{scenario.label}.png"] = (figures.trajectory_figure, (panels, plan.controllers, plan.body))
    # Fig. 9 is the paper field's run; without it, the first scenario's first episode.
    first = plan.scenarios[0]
    _, runs = by_instance.get((first.label, first.seeds[0]), (None, {}))
    if runs:
        output["min_distance_vs_step.png"] = (figures.min_distance_figure, (
            f"minimum sensed distance per step: {first.label}, seed {first.seeds[0]}", runs, plan.controllers))
    # Fig. 10 counts the readings each decision was taken on (the last reading follows no decision).
    histogram = {}
    for scenario in plan.scenarios:
        chosen = [e for e in episodes if e.faults == baseline and e.result.scenario == scenario.label and e.result.outcome != ERROR]
        histogram[f"{scenario.label} ({len(scenario.seeds)} episode(s) per controller)"] = {
            spec: np.concatenate([np.zeros(0)] + [figures.min_sensed_distance_cm(e.result.trace)[:-1] for e in chosen
                                                  if e.result.controller == spec])
            for spec in plan.controllers_for(scenario)}
    output["min_distance_histogram.png"] = (figures.distance_histogram_figure, (histogram, plan.controllers))
    if len(plan.faults) > 1:
        success = {}
        for spec in plan.controllers:
            points = []
            for faults in plan.faults:
                chosen = [e for e in episodes if e.faults == faults.label and e.result.controller == spec]
                wins = sum(e.result.outcome == "success" for e in chosen)
                points.append((wins / len(chosen) if chosen else math.nan, *wilson_interval(wins, len(chosen))))
            success[spec] = points
        output["success_vs_faults.png"] = (figures.fault_figure, ([f.label for f in plan.faults], success, plan.controllers))
    return output


def draw_figure(_, job: FigureJob) -> bytes:
    """One figure of `figure_jobs`, as PNG bytes; a job function of `ugv_avoid.parallel`."""
    draw, arguments = job
    return draw(*arguments)


def _json_safe(value: Any) -> Any:
    """`value` with every nan / inf float replaced by None (null): strict JSON has no NaN."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


def write_outputs(out: Path, plan: Plan, task_results: Sequence[TaskResult], command: str, started: float,
                  backend: str = "local", executor: Executor | None = None) -> dict[str, Any]:
    """Write every output file atomically into `out`; return the summary.

    Args:
        started: `time.perf_counter()` at the start of the run, for the wall time recorded in the summary [s].
        backend: where the episodes ran (`ugv_avoid.parallel.Backend.describe()`).
        executor: where the figures are drawn, this process taking its share where it runs jobs too (the run's
            open executor; None: here).
    """
    episodes = [e for task in task_results for e in task.episodes]
    jobs = figure_jobs(plan, task_results, episodes)
    # Each figure is a job, so that the worker and this process share the drawing (measured on a --full run:
    # 3.3 s of CPU, against 0.3 s for results.csv and traces.npz, which this process writes afterwards, also
    # when a figure fails).
    try:
        pictures = dict(zip(jobs, (executor or Executor(Backend())).map(draw_figure, list(jobs.values()))))
    finally:
        write_text(out / "results.csv", results_csv(episodes))
        write_traces(out / "traces.npz", task_results)
    for name, png in pictures.items():
        write_bytes(out / name, png)
    summary = {
        "command": command,
        "out": str(out),
        "machine": machine_description(),
        "wall_time_s": time.perf_counter() - started,
        "workers": plan.workers,
        "backend": backend,
        "controllers": list(plan.controllers),
        "skipped_controllers": plan.skipped,
        "scenarios": {s.label: s.source for s in plan.scenarios},
        "faults": [f.label for f in plan.faults],
        "episodes_per_fixed_scenario": plan.episodes,
        "env": to_dict(plan.env),
        "seed_start": seeds.TEST.start + plan.seed,
        "result_columns": RESULT_COLUMNS,
        "groups": group_episodes(plan, episodes),
        "figures": list(pictures),
    }
    write_json(out / "summary.json", _json_safe(summary))
    write_text(out / "summary.md", summary_markdown(summary))
    return summary
