"""Running the plan: one episode per (task, controller), in this process or in worker processes.

One episode is one (fault setting, scenario, seed, controller); the seed alone fixes the field and every
sensor-noise and fault draw, so a result does not depend on which process runs it or in which order.
"""

from __future__ import annotations

import json
import math
import multiprocessing
from dataclasses import dataclass, replace
from typing import Any

from ugv_avoid.benchmark.plan import PROG, FaultSetting, Plan, Scenario, Task, env_record, episode_env
from ugv_avoid.cli import UsageError
from ugv_avoid.controllers import make_controller
from ugv_avoid.evaluation import EpisodeResult, observation_of, run_episode
from ugv_gym.env_config import EnvConfig
from ugv_gym.layout import Layout
from ugv_gym.planner import PlanningError, shortest_path_length

RESULT_COLUMNS = {
    "controller": "the controller spec (fuzzy, fnn-table2, fnn-table3, fnn-paper, fnn[:PATH], fnn-design, ppo[:PATH], "
                  "expert, expert-sensed; @RULES: the rule base)",
    "scenario": "paper, random, paper-random, heading, or the layout file's stem",
    "faults": "the fault setting (a preset name or the fault file's stem; none without --faults)",
    "env": "the env settings the episode ran with that differ from EnvConfig's defaults (JSON; "
           "ugv_gym.load_env_config(json.loads(env)) rebuilds its config)",
    "seed": "reset seed: picks a random field and every sensor-noise and fault draw",
    "outcome": "success, collision or timeout",
    "steps": "control steps",
    "time_s": "simulated time [s]",
    "path_length_m": "distance the body centre travelled [m]",
    "shortest_path_m": "the planner's shortest safe route to the goal disc [m] (nan: none found)",
    "spl": "success x shortest_path_m / max(path_length_m, shortest_path_m)",
    "min_clearance_m": "smallest exact body-to-obstacle distance [m]",
    "fraction_sensed_above_10cm": "share of steps whose minimum sensed distance exceeds 10 cm",
    "heading_changes": "steps with |TG| > 10 deg (the paper's \"number of movement direction changes\", 5.2; the "
                       "10 deg threshold is the project's)",
    "total_abs_steering_deg": "sum of |TG| [deg]",
    "median_latency_us": "median wall time of one controller decision [us]",
}
CSV_COLUMNS = tuple(RESULT_COLUMNS)
# Wall time: the one column that differs between two runs of the same command.
WALL_TIME_COLUMNS = ("median_latency_us",)


@dataclass
class BenchmarkEpisode:
    """One episode's result with the benchmark's additions (the fault setting, the planner's length, SPL)."""

    result: EpisodeResult
    faults: str
    shortest_path_m: float
    spl: float
    env: str = "{}"

    def row(self) -> dict[str, Any]:
        values = {**self.result.row(), "faults": self.faults, "env": self.env, "shortest_path_m": self.shortest_path_m,
                  "spl": self.spl}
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
    """Runs tasks; keeps one env per distinct env setting and one controller per setting and spec.

    Reusing envs and controllers across episodes is safe for reproducibility: `reset(seed=...)` replaces
    the env's generator and rebuilds its world and sensor state, and every controller is either stateless
    or (the expert) replans at `episode_start`.
    """

    def __init__(self, env_config: EnvConfig | None = None):
        self.env_config = env_config or EnvConfig()
        # Keyed by the episode's env settings: one env per distinct setting, one controller per setting and spec.
        self._envs: dict[str, tuple[Any, str, dict | None]] = {}
        self._controllers: dict[tuple[str, str], Any] = {}
        self._shortest: dict[str, float] = {}

    def _settings(self, scenario: Scenario, faults: FaultSetting, observation: str) -> dict[str, Any]:
        return {**episode_env(self.env_config, scenario, faults), "observation": observation}

    def _env_key(self, scenario: Scenario, faults: FaultSetting, observation: str = "standard") -> str:
        return json.dumps(self._settings(scenario, faults, observation), sort_keys=True) + f"#{scenario.start_heading_deg}"

    def _env_entry(self, scenario: Scenario, faults: FaultSetting, observation: str = "standard") -> tuple[Any, str, dict | None]:
        """(env, its `env` record, the group's reset options) of a scenario group, a fault setting and the
        observation a controller reads."""
        key = self._env_key(scenario, faults, observation)
        if key not in self._envs:
            settings = self._settings(scenario, faults, observation)
            import gymnasium as gym

            import ugv_gym  # noqa: F401  (registers UGVAvoid-v0)

            env = gym.make("UGVAvoid-v0", **settings)
            options = None
            if scenario.start_heading_deg is not None:  # the fixed field, started at another heading
                layout = env.unwrapped.fixed_layout
                options = {"layout": replace(layout, start=replace(layout.start, heading_deg=scenario.start_heading_deg))}
            self._envs[key] = (env, env_record(settings), options)
        return self._envs[key]

    def env(self, scenario: Scenario, faults: FaultSetting, observation: str = "standard"):
        return self._env_entry(scenario, faults, observation)[0]

    def controller(self, spec: str, scenario: Scenario, faults: FaultSetting):
        """The controller `spec` and the env entry it reads (with the observation it was trained on)."""
        key = (self._env_key(scenario, faults), spec)
        if key not in self._controllers:
            controller = make_controller(spec, self.env(scenario, faults))
            self._controllers[key] = (controller, self._env_entry(scenario, faults, observation_of(controller)))
        return self._controllers[key]

    def check_controllers(self, plan: Plan) -> None:
        """Build every controller once now, so that a bad model fails in one line before any episode runs."""
        for spec in plan.controllers:
            scenario = next((s for s in plan.scenarios if spec in plan.controllers_for(s)), None)
            if scenario is None:
                raise UsageError(f"--controllers: {spec} runs on none of the scenarios (it needs a goal point; goal_mode is heading)")
            try:
                self.controller(spec, scenario, plan.faults[0])
            except ValueError as err:
                raise UsageError(f"--controllers: {spec}: {err}") from None

    def shortest_path_m(self, env, scenario: Scenario, seed: int) -> float:
        # A fixed scenario has one layout whatever the seed: plan it once.
        key = f"{scenario.label}#{seed}" if scenario.is_random else scenario.label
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
        episodes = []
        layout = None
        for spec in task.controllers:
            controller, (env, record, options) = self.controller(spec, task.scenario, task.faults)
            try:
                result = run_episode(env, controller, seed=task.seed, options=options, name=spec, record_trace=True)
            except Exception as err:
                # Not a user error: say which episode failed, and keep the traceback.
                raise RuntimeError(f"{spec} on {task.scenario.label} seed {task.seed} (faults {task.faults.label}): "
                                   f"{type(err).__name__}: {err}") from err
            layout = env.unwrapped.layout
            shortest = self.shortest_path_m(env, task.scenario, task.seed)
            result = replace(result, scenario=task.scenario.label)
            episodes.append(BenchmarkEpisode(result, task.faults.label, shortest,
                                             spl(result.outcome == "success", result.path_length_m, shortest), record))
        return TaskResult(task.index, layout, episodes)


_WORKER_RUNNER: EpisodeRunner | None = None


def _init_worker(env_config: EnvConfig) -> None:
    global _WORKER_RUNNER
    import torch

    # One process per core already: torch's own threads would only compete for the same cores.
    torch.set_num_threads(1)
    _WORKER_RUNNER = EpisodeRunner(env_config)


def _run_task(task: Task) -> TaskResult:
    return _WORKER_RUNNER.run(task)


def run_plan(plan: Plan, runner: EpisodeRunner, progress: bool = True) -> list[TaskResult]:
    """Run every task (in `plan.workers` processes when > 1) and return the results in task order."""
    from tqdm.auto import tqdm

    tasks = plan.tasks()
    bar = tqdm(total=sum(len(task.controllers) for task in tasks), desc=PROG, unit="episode", disable=not progress, dynamic_ncols=True)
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
            with context.Pool(workers, initializer=_init_worker, initargs=(runner.env_config,)) as pool:
                for result in pool.imap_unordered(_run_task, tasks):
                    results.append(result)
                    bar.update(len(result.episodes))
    finally:
        bar.close()
    return sorted(results, key=lambda r: r.index)
