"""ugv-benchmark: every controller on the same held-out seeded scenarios, with the paper's figures (Figs. 7-10).

    ugv-benchmark [--controllers SPECS] [--scenarios SPECS] [--faults SPECS] [--episodes N] [--seed N]
                  [--workers N] [--out DIR] [--full]

One episode is one (fault setting, scenario, seed, controller); the seed alone fixes the field (random
scenarios) and every sensor-noise and fault draw, so an episode's result does not depend on which process
runs it or in which order: `--workers N` writes the same results as `--workers 1` (apart from the measured
decision latency, which is wall time).

Seeds come from the held-out TEST range (`ugv_avoid.seeds`): episode k of a scenario uses seed
`TEST[--seed + k]`, so `random:N` is the first N held-out fields and the paper field's episodes differ only in
their sensor noise.

Outputs in `--out` (each written atomically):

- `results.csv`: one row per episode, columns `CSV_COLUMNS` (see `RESULT_COLUMNS` for their meaning).
- `traces.npz` (compressed numpy archive), the per-step traces: for results.csv data row i (0-based)
  `episode/{i}/pose` (n+1, 3) [x m, y m, heading deg], `episode/{i}/sensed` (n+1, 5) [cm, the observation's
  d1..d5], `episode/{i}/action` (n,) [TG deg], `episode/{i}/clearance` (n+1,) [m, true geometry];
  `controller`, `scenario`, `faults` (strings) and `seed` (int64), one entry per row, repeat the CSV's keys;
  `layout/{k}` is the JSON (layout-file format) of field k and `layout_index` (int64) maps each row to its
  field. `load_traces` reads it back.
- `summary.json` and `summary.md`: per scenario group and fault setting, per controller: success /
  collision / timeout rates with 95% Wilson intervals, mean SPL, clearance statistics, smoothness, latency.
- Figures: `trajectories_<scenario>.png` (Figs. 7-8, collisions circled in red), `min_distance_vs_step.png`
  (Fig. 9), `min_distance_histogram.png` (Fig. 10), and with `--faults` `success_vs_faults.png`.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import multiprocessing
import os
import platform
import re
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from ugv_avoid import figures, seeds
from ugv_avoid.cli import OneLineParser, UsageError, new_run_dir, run_cli
from ugv_avoid.controllers import NAMES, SHIPPED, make_controller, parse_spec
from ugv_avoid.evaluation import OUTCOMES, EpisodeResult, run_episode, summarize, wilson_interval
from ugv_avoid.io import atomic_path, write_bytes, write_json, write_text
from ugv_common.config import suggest
from ugv_gym.faults import check_fault_spec, fault_presets, resolve_faults
from ugv_gym.geometry import RobotBody
from ugv_gym.layout import Layout
from ugv_gym.planner import PlanningError, shortest_path_length
from ugv_gym.scenarios import resolve_layout

PROG = "ugv-benchmark"
DEFAULT_SCENARIOS = "paper,random:20"
DEFAULT_EPISODES = 5
FULL_RANDOM_FIELDS = 200
# faults.py has no numeric severity scale, so "sweep" is the presets ordered by severity.
FAULT_SWEEP = ("none", "mild", "harsh")
BASELINE_FAULTS = "none"
LAYOUT_SUFFIXES = (".yaml", ".yml", ".json")
# Random fields drawn in the trajectory figure: a grid of a few is enough to see how each controller moves.
TRAJECTORY_RANDOM_PANELS = 6

RESULT_COLUMNS = {
    "controller": "the controller spec (fuzzy, fnn-table2, fnn-paper, fnn[:PATH], ppo[:PATH], expert)",
    "scenario": "paper, random, or the layout file's stem",
    "faults": "the fault setting (a preset name or the fault file's stem; none without --faults)",
    "seed": "reset seed: picks a random field and every sensor-noise and fault draw",
    "outcome": "success, collision or timeout",
    "steps": "control steps",
    "time_s": "simulated time [s]",
    "path_length_m": "distance the body centre travelled [m]",
    "shortest_path_m": "the planner's shortest safe route to the goal disc [m] (nan: none found)",
    "spl": "success x shortest_path_m / max(path_length_m, shortest_path_m)",
    "min_clearance_m": "smallest exact body-to-obstacle distance [m]",
    "fraction_sensed_above_10cm": "share of steps whose minimum sensed distance exceeds 10 cm",
    "heading_changes": "steps with |TG| > 10 deg (the paper's smoothness count)",
    "total_abs_steering_deg": "sum of |TG| [deg]",
    "median_latency_us": "median wall time of one controller decision [us]",
}
CSV_COLUMNS = tuple(RESULT_COLUMNS)
# Wall time: the one column that differs between two runs of the same command.
WALL_TIME_COLUMNS = ("median_latency_us",)
TRACE_FIELDS = ("pose", "sensed", "action", "clearance")


# -- the plan: what to run -------------------------------------------------------------------------------
@dataclass(frozen=True)
class Scenario:
    """One scenario group.

    Attributes:
        label: its name in the results: "paper", "random" or the layout file's stem.
        source: the env's `scenario=`: "paper", "random" or the layout file's path.
        seeds: the reset seed of each episode (held-out TEST seeds).
    """

    label: str
    source: str
    seeds: tuple[int, ...]

    @property
    def is_random(self) -> bool:
        return self.source == "random"


@dataclass(frozen=True)
class FaultSetting:
    """A fault setting: its label and the env's `faults=` (None: the env's default, no faults)."""

    label: str
    spec: str | None


@dataclass(frozen=True)
class Task:
    """One scenario instance (fault setting, scenario, seed) on which every controller runs one episode."""

    index: int
    faults: FaultSetting
    scenario: Scenario
    seed: int
    controllers: tuple[str, ...]


@dataclass(frozen=True)
class Plan:
    controllers: tuple[str, ...]
    skipped: dict[str, str]
    scenarios: tuple[Scenario, ...]
    faults: tuple[FaultSetting, ...]
    episodes: int
    seed: int
    workers: int

    def tasks(self) -> list[Task]:
        items = [(f, s, seed) for f in self.faults for s in self.scenarios for seed in s.seeds]
        return [Task(i, f, s, seed, self.controllers) for i, (f, s, seed) in enumerate(items)]


def build_parser() -> OneLineParser:
    parser = OneLineParser(
        prog=PROG,
        description="Benchmark the obstacle-avoidance controllers on the same held-out seeded scenarios and write "
                    "results.csv, traces.npz, summary.json/.md and the paper's figures (Figs. 7-10).",
    )
    parser.add_argument("--controllers", metavar="SPECS",
                        help=f"comma list of {', '.join(NAMES)}, fnn:PATH (an FNN checkpoint) or ppo:PATH (a train-ppo run "
                             "or model directory). Default: all; a shipped model that is missing is then skipped with a note")
    parser.add_argument("--scenarios", metavar="SPECS", default=None,
                        help="comma list of 'paper' (the paper's nine-obstacle field), 'random:N' (the first N held-out random "
                             f"fields), layout files (.yaml/.yml/.json) or directories of them. Default: {DEFAULT_SCENARIOS}")
    parser.add_argument("--faults", metavar="SPECS", default=None,
                        help=f"robustness run: comma list of fault presets ({', '.join(fault_presets())}) or fault YAML files, "
                             f"in order of severity, or 'sweep' (= {','.join(FAULT_SWEEP)}); '{BASELINE_FAULTS}' is added first "
                             "as the baseline. Every scenario runs under each. Default: no faults")
    parser.add_argument("--episodes", type=int, default=DEFAULT_EPISODES, metavar="N",
                        help="episodes per fixed scenario (paper, layout files), each with its own sensor-noise seed; random "
                             f"fields run one episode each (default: {DEFAULT_EPISODES})")
    parser.add_argument("--seed", type=int, default=0, metavar="N",
                        help=f"offset into the held-out test seeds: episode k uses seed {seeds.TEST.start:,} + N + k (default: 0)")
    parser.add_argument("--workers", type=int, default=1, metavar="N",
                        help="episodes in N parallel processes; the results equal those of --workers 1 (default: 1)")
    parser.add_argument("--out", metavar="DIR", default=None,
                        help="output directory (created; existing files in it are replaced). Default: runs/benchmark-<timestamp>")
    parser.add_argument("--full", action="store_true",
                        help=f"the full benchmark: {FULL_RANDOM_FIELDS} random fields (replaces random:N, or adds it)")
    return parser


def parse_controllers(text: str | None) -> tuple[tuple[str, ...], dict[str, str]]:
    """The controller specs to run and the default ones skipped for a missing shipped model (name -> why)."""
    skipped: dict[str, str] = {}
    if text is None:
        specs = []
        for name in NAMES:
            if name in SHIPPED and not SHIPPED[name].exists():
                skipped[name] = f"shipped model {SHIPPED[name]} is missing"
            else:
                specs.append(name)
        return tuple(specs), skipped
    specs = [item.strip() for item in text.split(",") if item.strip()]
    if not specs:
        raise UsageError(f"--controllers: no controller given; choose from {list(NAMES)}")
    for spec in specs:
        try:
            parse_spec(spec)
        except ValueError as err:
            raise UsageError(f"--controllers: {err}") from None
    duplicates = sorted({s for s in specs if specs.count(s) > 1})
    if duplicates:
        raise UsageError(f"--controllers: {duplicates[0]!r} is given twice")
    return tuple(specs), skipped


def _layout_files(item: str) -> list[Path]:
    path = Path(item)
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.is_file() and p.suffix.lower() in LAYOUT_SUFFIXES)
        if not files:
            raise UsageError(f"--scenarios: {item}: directory holds no layout files ({', '.join(LAYOUT_SUFFIXES)})")
        return files
    if path.is_file():
        return [path]
    hint = suggest(item, ["paper", "random:N"])
    raise UsageError(f"--scenarios: {item!r}: no such layout file or directory{hint} "
                     "(scenarios are paper, random:N, layout files or directories of them)")


def parse_scenarios(text: str | None, full: bool, episodes: int, seed: int, body: RobotBody | None = None) -> tuple[Scenario, ...]:
    """The scenario groups, the paper field first; every layout file is read and checked now.

    Raises:
        UsageError: a malformed item, a missing path, two layouts with the same stem, too few held-out seeds.
        LayoutError: a layout file that cannot be read or is invalid (naming the file and the field).
    """
    items = [item.strip() for item in (DEFAULT_SCENARIOS if text is None else text).split(",") if item.strip()]
    if not items:
        raise UsageError("--scenarios: no scenario given (paper, random:N, layout files or directories)")
    fixed_seeds = tuple(seeds.take(seeds.TEST, episodes, offset=seed))
    scenarios: list[Scenario] = []
    random_fields = None
    for item in items:
        if item == "paper":
            scenarios.append(Scenario("paper", "paper", fixed_seeds))
        elif item.startswith("random"):
            match = re.fullmatch(r"random:(\d+)", item)
            if not match or int(match.group(1)) < 1:
                raise UsageError(f"--scenarios: expected random:N with N >= 1 random fields, got {item!r}")
            if random_fields is not None:
                raise UsageError(f"--scenarios: random fields are given twice ({item!r})")
            random_fields = int(match.group(1))
            scenarios.append(Scenario("random", "random", ()))
        else:
            for path in _layout_files(item):
                resolve_layout(str(path), body or RobotBody())  # raises LayoutError naming the file and field
                scenarios.append(Scenario(path.stem, str(path), fixed_seeds))
    if full:
        random_fields = FULL_RANDOM_FIELDS
        if not any(s.is_random for s in scenarios):
            scenarios.append(Scenario("random", "random", ()))
    if random_fields is not None:
        if seed + random_fields > len(seeds.TEST):
            raise UsageError(f"--seed {seed} + {random_fields} random fields exceeds the {len(seeds.TEST):,} held-out seeds")
        random_seeds = tuple(seeds.take(seeds.TEST, random_fields, offset=seed))
        scenarios = [replace(s, seeds=random_seeds) if s.is_random else s for s in scenarios]
    labels = [s.label for s in scenarios]
    for label in labels:
        if labels.count(label) > 1:
            sources = [s.source for s in scenarios if s.label == label]
            raise UsageError(f"--scenarios: scenario {label!r} is given twice ({', '.join(sources)}); "
                             "layout files must have distinct stems, other than 'paper' and 'random'")
    # The paper field first, as in the paper's Figs. 7-8.
    return tuple(sorted(scenarios, key=lambda s: s.label != "paper"))


def parse_faults(text: str | None) -> tuple[FaultSetting, ...]:
    """The fault settings in order of severity, the no-fault baseline first."""
    if text is None:
        return (FaultSetting(BASELINE_FAULTS, None),)
    items = [item.strip() for item in text.split(",") if item.strip()]
    if not items:
        raise UsageError(f"--faults: no fault setting given; presets: {fault_presets()}")
    expanded = [name for item in items for name in (FAULT_SWEEP if item == "sweep" else (item,))]
    settings = []
    for item in expanded:
        try:
            check_fault_spec("--faults", item)
            resolve_faults(item)  # a fault file is checked key by key now, not in a worker
        except ValueError as err:
            raise UsageError(str(err)) from None
        label = Path(item).stem if item.lower().endswith((".yaml", ".yml")) else item
        settings.append(FaultSetting(label, item))
    labels = [s.label for s in settings]
    for label in labels:
        if labels.count(label) > 1:
            raise UsageError(f"--faults: fault setting {label!r} is given twice")
    if BASELINE_FAULTS not in labels:
        settings.insert(0, FaultSetting(BASELINE_FAULTS, BASELINE_FAULTS))
    return tuple(settings)


def make_plan(args: argparse.Namespace) -> Plan:
    """Check every argument and resolve it into a Plan (raising UsageError / LayoutError with one clear line)."""
    if args.episodes < 1:
        raise UsageError(f"--episodes: must be >= 1, got {args.episodes}")
    if args.seed < 0:
        raise UsageError(f"--seed: must be >= 0, got {args.seed}")
    if args.workers < 1:
        raise UsageError(f"--workers: must be >= 1, got {args.workers}")
    if args.seed + args.episodes > len(seeds.TEST):
        raise UsageError(f"--seed {args.seed} + --episodes {args.episodes} exceeds the {len(seeds.TEST):,} held-out seeds")
    controllers, skipped = parse_controllers(args.controllers)
    if not controllers:
        raise UsageError(f"no controller left to run ({'; '.join(f'{k}: {v}' for k, v in skipped.items())})")
    scenarios = parse_scenarios(args.scenarios, args.full, args.episodes, args.seed)
    faults = parse_faults(args.faults)
    return Plan(controllers, skipped, scenarios, faults, args.episodes, args.seed, args.workers)


# -- running episodes ------------------------------------------------------------------------------------
@dataclass
class BenchmarkEpisode:
    """One episode's result with the benchmark's additions (the fault setting, the planner's length, SPL)."""

    result: EpisodeResult
    faults: str
    shortest_path_m: float
    spl: float

    def row(self) -> dict[str, Any]:
        values = {**self.result.row(), "faults": self.faults, "shortest_path_m": self.shortest_path_m, "spl": self.spl}
        return {column: values[column] for column in CSV_COLUMNS}


@dataclass
class TaskResult:
    index: int
    layout: Layout
    episodes: list[BenchmarkEpisode]


def spl(success: bool, path_length_m: float, shortest_path_m: float) -> float:
    """Success weighted by path length (Anderson et al. 2018): success x shortest / max(path, shortest)."""
    if not math.isfinite(shortest_path_m):
        return math.nan
    if not success:
        return 0.0
    return shortest_path_m / max(path_length_m, shortest_path_m)


class EpisodeRunner:
    """Runs tasks; keeps one env per (scenario, fault setting) and one controller per env and spec.

    Reusing envs and controllers across episodes is safe for reproducibility: `reset(seed=...)` replaces
    the env's generator and rebuilds its world and sensor state, and every controller is either stateless
    or (the expert) replans at `episode_start`.
    """

    def __init__(self):
        self._envs: dict[tuple[str, str | None], Any] = {}
        self._controllers: dict[tuple[str, str | None, str], Any] = {}
        self._shortest: dict[str, float] = {}

    def env(self, scenario: Scenario, faults: FaultSetting):
        key = (scenario.source, faults.spec)
        if key not in self._envs:
            import gymnasium as gym

            import ugv_gym  # noqa: F401  (registers UGVAvoid-v0)

            kwargs = {} if faults.spec is None else {"faults": faults.spec}
            self._envs[key] = gym.make("UGVAvoid-v0", scenario=scenario.source, **kwargs)
        return self._envs[key]

    def controller(self, spec: str, scenario: Scenario, faults: FaultSetting):
        key = (scenario.source, faults.spec, spec)
        if key not in self._controllers:
            self._controllers[key] = make_controller(spec, self.env(scenario, faults))
        return self._controllers[key]

    def check_controllers(self, plan: Plan) -> None:
        """Build every controller once now, so that a bad model fails in one line before any episode runs."""
        for spec in plan.controllers:
            try:
                self.controller(spec, plan.scenarios[0], plan.faults[0])
            except ValueError as err:
                raise UsageError(f"--controllers: {spec}: {err}") from None

    def shortest_path_m(self, env, scenario: Scenario, seed: int) -> float:
        # A fixed scenario has one layout whatever the seed: plan it once.
        key = f"{scenario.source}#{seed}" if scenario.is_random else scenario.source
        if key not in self._shortest:
            unwrapped = env.unwrapped
            try:
                length = shortest_path_length(unwrapped.layout, unwrapped.body, goal_radius_m=unwrapped.config.goal_radius_m)
            except PlanningError:
                length = math.nan
            self._shortest[key] = length
        return self._shortest[key]

    def run(self, task: Task) -> TaskResult:
        """Every controller of `task` for one episode on its scenario instance."""
        env = self.env(task.scenario, task.faults)
        episodes = []
        layout = None
        for spec in task.controllers:
            controller = self.controller(spec, task.scenario, task.faults)
            try:
                result = run_episode(env, controller, seed=task.seed, name=spec, record_trace=True)
            except Exception as err:
                # Not a user error: say which episode failed, and keep the traceback.
                raise RuntimeError(f"{spec} on {task.scenario.label} seed {task.seed} (faults {task.faults.label}): "
                                   f"{type(err).__name__}: {err}") from err
            layout = env.unwrapped.layout
            shortest = self.shortest_path_m(env, task.scenario, task.seed)
            result = replace(result, scenario=task.scenario.label)
            episodes.append(BenchmarkEpisode(result, task.faults.label, shortest,
                                             spl(result.outcome == "success", result.path_length_m, shortest)))
        return TaskResult(task.index, layout, episodes)


_WORKER_RUNNER: EpisodeRunner | None = None


def _init_worker() -> None:
    global _WORKER_RUNNER
    import torch

    # One process per core already: torch's own threads would only compete for the same cores.
    torch.set_num_threads(1)
    _WORKER_RUNNER = EpisodeRunner()


def _run_task(task: Task) -> TaskResult:
    return _WORKER_RUNNER.run(task)


def run_plan(plan: Plan, runner: EpisodeRunner, progress: bool = True) -> list[TaskResult]:
    """Run every task (in `plan.workers` processes when > 1) and return the results in task order."""
    from tqdm.auto import tqdm

    tasks = plan.tasks()
    bar = tqdm(total=len(tasks) * len(plan.controllers), desc=PROG, unit="episode", disable=not progress, dynamic_ncols=True)
    results: list[TaskResult] = []
    try:
        workers = min(plan.workers, len(tasks))
        if workers <= 1:
            for task in tasks:
                results.append(runner.run(task))
                bar.update(len(task.controllers))
        else:
            # spawn, not fork: forking a process that has started torch's threads can deadlock.
            context = multiprocessing.get_context("spawn")
            with context.Pool(workers, initializer=_init_worker) as pool:
                for result in pool.imap_unordered(_run_task, tasks):
                    results.append(result)
                    bar.update(len(result.episodes))
    finally:
        bar.close()
    return sorted(results, key=lambda r: r.index)


# -- summaries -------------------------------------------------------------------------------------------
def _mean(values: Iterable[float]) -> float:
    values = [v for v in values if math.isfinite(v)]
    return float(np.mean(values)) if values else math.nan


def controller_summary(episodes: Sequence[BenchmarkEpisode]) -> dict[str, Any]:
    """Rates with 95% Wilson intervals and the mean metrics of one controller's episodes."""
    results = [e.result for e in episodes]
    summary: dict[str, Any] = dict(summarize(results))
    for outcome in OUTCOMES:
        count = sum(r.outcome == outcome for r in results)
        summary[f"{outcome}_ci95"] = list(wilson_interval(count, len(results)))
    successes = [r for r in results if r.outcome == "success"]
    clearances = [r.min_clearance_m for r in results]
    summary.update({
        "mean_spl": _mean(e.spl for e in episodes),
        "mean_path_length_success_m": _mean(r.path_length_m for r in successes),
        "mean_time_success_s": _mean(r.time_s for r in successes),
        "min_clearance_m": float(np.min(clearances)),
        "mean_min_clearance_m": float(np.mean(clearances)),
        "median_min_clearance_m": float(np.median(clearances)),
        "mean_fraction_sensed_above_10cm": _mean(r.fraction_sensed_above_10cm for r in results),
        "mean_heading_changes": _mean(r.heading_changes for r in results),
        "mean_total_abs_steering_deg": _mean(r.total_abs_steering_deg for r in results),
        "median_latency_us": float(np.nanmedian([r.median_latency_us for r in results])),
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
                "seeds": [scenario.seeds[0], scenario.seeds[-1]],
                "controllers": {spec: controller_summary([e for e in chosen if e.result.controller == spec])
                                for spec in plan.controllers},
            })
    return groups


def machine_description() -> str:
    """CPU model, logical CPUs, OS and Python, for the record of where a result was measured."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        cpu = cpu or "unknown CPU"  # no /proc (not Linux): keep the platform module's answer
    return f"{cpu}, {os.cpu_count()} logical CPUs, {platform.system()} {platform.release()}, Python {platform.python_version()}"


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
        f"Wall time: {summary['wall_time_s']:.1f} s with {summary['workers']} worker(s)  ",
        f"Seeds: held-out test seeds from {summary['seed_start']:,}; {summary['episodes_per_fixed_scenario']} episode(s) "
        "per fixed scenario, one per random field",
    ]
    if summary["skipped_controllers"]:
        lines += ["", "Skipped (not in the tables):", ""]
        lines += [f"- {name}: {why}" for name, why in summary["skipped_controllers"].items()]
    lines += ["", "Rates with 95% Wilson intervals. SPL = success x shortest / max(path, shortest). Clearance is the "
              "smallest exact body-to-obstacle distance of an episode (min over episodes / mean). 'sensed > 10 cm' is "
              "the mean share of steps whose smallest sensed distance exceeds 10 cm; heading changes count steps with "
              "|TG| > 10 deg; latency is the median decision time.", ""]
    header = ("| controller | episodes | success | collision | timeout | SPL | clearance min / mean [m] | sensed > 10 cm "
              "| heading changes | steering [deg] | latency [us] |")
    for group in summary["groups"]:
        faults = "" if len(summary["faults"]) == 1 else f", faults: {group['faults']}"
        lines += [f"## {group['scenario']}{faults}", "", header, "|" + "---|" * 11]
        for spec, s in group["controllers"].items():
            lines.append(
                f"| {spec} | {s['episodes']} | {_percent(s['success_rate'], s['success_ci95'])} "
                f"| {_percent(s['collision_rate'], s['collision_ci95'])} | {_percent(s['timeout_rate'], s['timeout_ci95'])} "
                f"| {_number(s['mean_spl'], 3)} | {_number(s['min_clearance_m'], 3)} / {_number(s['mean_min_clearance_m'], 3)} "
                f"| {_number(100 * s['mean_fraction_sensed_above_10cm'], 0)}% | {_number(s['mean_heading_changes'], 1)} "
                f"| {_number(s['mean_total_abs_steering_deg'], 0)} | {_number(s['median_latency_us'], 0)} |")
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


def write_traces(path: Path, task_results: Sequence[TaskResult]) -> None:
    """traces.npz (see the module docstring for its keys), written atomically."""
    arrays: dict[str, np.ndarray] = {}
    keys: dict[str, list] = {"controller": [], "scenario": [], "faults": [], "seed": [], "layout_index": []}
    row = 0
    for k, task in enumerate(task_results):
        arrays[f"layout/{k}"] = np.array(json.dumps(task.layout.to_dict()))
        for episode in task.episodes:
            for field in TRACE_FIELDS:
                arrays[f"episode/{row}/{field}"] = episode.result.trace[field]
            keys["controller"].append(episode.result.controller)
            keys["scenario"].append(episode.result.scenario)
            keys["faults"].append(episode.faults)
            keys["seed"].append(episode.result.seed)
            keys["layout_index"].append(k)
            row += 1
    for name, values in keys.items():
        arrays[name] = np.array(values, dtype=np.int64) if name in ("seed", "layout_index") else np.array(values, dtype=str)
    with atomic_path(path) as tmp, open(tmp, "wb") as handle:
        np.savez_compressed(handle, **arrays)


def load_traces(path: str | Path) -> list[dict[str, Any]]:
    """Read traces.npz back: per results.csv row, its keys, its Layout and its trace arrays."""
    with np.load(path) as data:
        layouts = {}
        episodes = []
        for i, k in enumerate(data["layout_index"]):
            if int(k) not in layouts:
                layouts[int(k)] = Layout.from_dict(json.loads(str(data[f"layout/{k}"])), source=f"{path}: layout/{k}")
            episode = {name: data[name][i].item() for name in ("controller", "scenario", "faults", "seed")}
            episode["layout"] = layouts[int(k)]
            episode.update({field: data[f"episode/{i}/{field}"] for field in TRACE_FIELDS})
            episodes.append(episode)
    return episodes


def make_figures(plan: Plan, task_results: Sequence[TaskResult], episodes: Sequence[BenchmarkEpisode]) -> dict[str, bytes]:
    """The figures (file name -> PNG bytes); trajectories and distances show the baseline fault setting."""
    baseline = plan.faults[0].label
    by_instance: dict[tuple[str, int], tuple[Layout, dict[str, figures.Run]]] = {}
    for task in task_results:
        if task.episodes[0].faults != baseline:
            continue
        runs = {e.result.controller: figures.Run(e.result.trace, e.result.outcome) for e in task.episodes}
        by_instance[(task.episodes[0].result.scenario, task.episodes[0].result.seed)] = (task.layout, runs)
    output: dict[str, bytes] = {}
    for scenario in plan.scenarios:
        shown = scenario.seeds[:TRAJECTORY_RANDOM_PANELS] if scenario.is_random else scenario.seeds[:1]
        panels = []
        for seed in shown:
            layout, runs = by_instance[(scenario.label, seed)]
            title = f"random field, seed {seed}" if scenario.is_random else f"{scenario.label} (seed {seed})"
            panels.append((title, layout, runs))
        output[f"trajectories_{scenario.label}.png"] = figures.trajectory_figure(panels, plan.controllers)
    # Fig. 9 is the paper field's run; without it, the first scenario's first episode.
    first = plan.scenarios[0]
    _, runs = by_instance[(first.label, first.seeds[0])]
    output["min_distance_vs_step.png"] = figures.min_distance_figure(
        f"minimum sensed distance per step: {first.label}, seed {first.seeds[0]}", runs, plan.controllers)
    # Fig. 10 counts the readings each decision was taken on (the last reading follows no decision).
    histogram = {}
    for scenario in plan.scenarios:
        chosen = [e for e in episodes if e.faults == baseline and e.result.scenario == scenario.label]
        histogram[f"{scenario.label} ({len(scenario.seeds)} episode(s) per controller)"] = {
            spec: np.concatenate([figures.min_sensed_distance_cm(e.result.trace)[:-1] for e in chosen if e.result.controller == spec])
            for spec in plan.controllers}
    output["min_distance_histogram.png"] = figures.distance_histogram_figure(histogram, plan.controllers)
    if len(plan.faults) > 1:
        success = {}
        for spec in plan.controllers:
            points = []
            for faults in plan.faults:
                chosen = [e for e in episodes if e.faults == faults.label and e.result.controller == spec]
                wins = sum(e.result.outcome == "success" for e in chosen)
                points.append((wins / len(chosen), *wilson_interval(wins, len(chosen))))
            success[spec] = points
        output["success_vs_faults.png"] = figures.fault_figure([f.label for f in plan.faults], success, plan.controllers)
    return output


def _json_safe(value: Any) -> Any:
    """`value` with every nan / inf float replaced by None (null): strict JSON has no NaN."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


def write_outputs(out: Path, plan: Plan, task_results: Sequence[TaskResult], command: str, started: float) -> dict[str, Any]:
    """Write every output file atomically into `out`; return the summary.

    Args:
        started: `time.perf_counter()` at the start of the run, for the wall time recorded in the summary [s].
    """
    episodes = [e for task in task_results for e in task.episodes]
    write_text(out / "results.csv", results_csv(episodes))
    write_traces(out / "traces.npz", task_results)
    pictures = make_figures(plan, task_results, episodes)
    for name, png in pictures.items():
        write_bytes(out / name, png)
    summary = {
        "command": command,
        "machine": machine_description(),
        "wall_time_s": time.perf_counter() - started,
        "workers": plan.workers,
        "controllers": list(plan.controllers),
        "skipped_controllers": plan.skipped,
        "scenarios": {s.label: s.source for s in plan.scenarios},
        "faults": [f.label for f in plan.faults],
        "episodes_per_fixed_scenario": plan.episodes,
        "seed_start": seeds.TEST.start + plan.seed,
        "result_columns": RESULT_COLUMNS,
        "groups": group_episodes(plan, episodes),
        "figures": list(pictures),
    }
    write_json(out / "summary.json", _json_safe(summary))
    write_text(out / "summary.md", summary_markdown(summary))
    return summary


def _run(argv: list[str] | None) -> int:
    started = time.perf_counter()
    args = build_parser().parse_args(argv)
    plan = make_plan(args)
    if args.out and Path(args.out).exists() and not Path(args.out).is_dir():
        raise UsageError(f"--out: {args.out} exists and is not a directory")
    for name, why in plan.skipped.items():
        print(f"{PROG}: skipping {name}: {why}", file=sys.stderr)
    runner = EpisodeRunner()
    runner.check_controllers(plan)
    # Created only once every argument and model has been checked: a failed start leaves no empty run folder.
    out = Path(args.out) if args.out else new_run_dir("runs", "benchmark")
    out.mkdir(parents=True, exist_ok=True)
    task_results = run_plan(plan, runner)
    command = " ".join([PROG, *(sys.argv[1:] if argv is None else argv)])
    summary = write_outputs(out, plan, task_results, command, started)
    print(summary_markdown(summary).split("## Figures")[0].rstrip())
    print(f"\n{PROG}: wrote {out}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Console entry point `ugv-benchmark`; returns the exit status (2 for bad arguments)."""
    return run_cli(PROG, lambda: _run(argv))


if __name__ == "__main__":
    sys.exit(main())
