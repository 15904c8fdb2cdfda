"""Running the plan: jobs of episodes, batched on the vector env, in this process or in worker processes.

One episode is one (fault setting, scenario, seed, controller); the seed alone fixes the field and every
sensor-noise and fault draw, so a result does not depend on which process runs it, in which order, or beside
which other episodes. A job is a batch of episodes of one controller on one (fault setting, scenario), run
at once on the vector env (`make_jobs`, `EpisodeRunner.run`).
"""

from __future__ import annotations

import math
import multiprocessing
from dataclasses import dataclass, replace
from typing import Any

from ugv_avoid.batch_evaluation import can_batch, run_batch
from ugv_avoid.benchmark.plan import PROG, FaultSetting, Plan, Scenario, Task
from ugv_avoid.cli import UsageError
from ugv_avoid.controllers import make_controller
from ugv_avoid.evaluation import EpisodeResult, observation_of, run_episode
from ugv_gym.env_config import EnvConfig
from ugv_gym.layout import Layout
from ugv_gym.planner import PlanningError, shortest_path_length
from ugv_gym.scenarios import resolve_layout, seeded_random_layout

#: Robots stepped at once by one job (a batch of more only adds memory: the kernels' cost per robot is flat by then).
MAX_BATCH = 256

RESULT_COLUMNS = {
    "controller": "the controller spec (fuzzy, fnn-table2, fnn-paper, fnn[:PATH], fnn-design, ppo[:PATH], expert, expert-sensed)",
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
    "median_latency_us": "median wall time of one controller decision [us]; in a batched episode, of one batched "
                         "call divided by the robots it served",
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


@dataclass(frozen=True)
class Job:
    """A batch of episodes of one controller on one (fault setting, scenario): the tasks `tasks` with their seeds.

    Batched controllers run the whole job at once on the vector env (`ugv_avoid.batch_evaluation.run_batch`);
    controllers bound to one env (the experts read its true state) run it episode by episode. Either way an
    episode's result depends on its seed alone, not on the job it is in.
    """

    faults: FaultSetting
    scenario: Scenario
    controller: str
    tasks: tuple[int, ...]
    seeds: tuple[int, ...]


def make_jobs(plan: Plan, max_batch: int = MAX_BATCH) -> list[Job]:
    """The plan's tasks as jobs: per (fault setting, scenario) and controller, batches of at most `max_batch`
    episodes, and at least `plan.workers` batches where there are enough episodes (so the workers share them)."""
    groups: dict[tuple[FaultSetting, Scenario], list[Task]] = {}
    for task in plan.tasks():
        groups.setdefault((task.faults, task.scenario), []).append(task)
    jobs = []
    for (faults, scenario), tasks in groups.items():
        size = max(1, min(max_batch, math.ceil(len(tasks) / max(1, plan.workers))))
        for spec in plan.controllers:
            for start in range(0, len(tasks), size):
                chunk = tasks[start:start + size]
                jobs.append(Job(faults, scenario, spec, tuple(t.index for t in chunk), tuple(t.seed for t in chunk)))
    return jobs


class EpisodeRunner:
    """Runs jobs; keeps one env per (scenario, fault setting) and one controller per env and spec.

    Reusing envs and controllers across episodes is safe for reproducibility: `reset(seed=...)` replaces
    the env's generator and rebuilds its world and sensor state, and every controller is either stateless,
    keeps its state in `predict`'s state (reset at `episode_start`) or (the expert) replans at `episode_start`.
    """

    def __init__(self, env_config: EnvConfig | None = None):
        self.env_config = env_config or EnvConfig()
        self._envs: dict[tuple[str, str | None], Any] = {}
        self._controllers: dict[tuple[str, str | None, str], Any] = {}
        self._shortest: dict[str, float] = {}
        self._fixed_layouts: dict[str, Layout] = {}

    def env_settings(self, scenario: Scenario, faults: FaultSetting, observation: str = "standard") -> dict[str, Any]:
        """The env of an episode: the run's config with the scenario, fault setting and observation."""
        settings: dict[str, Any] = {"scenario": scenario.source, "observation": observation}
        if faults.spec is not None:
            settings["faults"] = faults.spec
        return {"config": self.env_config, **settings}

    def env(self, scenario: Scenario, faults: FaultSetting, observation: str = "standard"):
        key = (scenario.source, faults.spec, observation)
        if key not in self._envs:
            import gymnasium as gym

            import ugv_gym  # noqa: F401  (registers UGVAvoid-v0)

            self._envs[key] = gym.make("UGVAvoid-v0", **self.env_settings(scenario, faults, observation))
        return self._envs[key]

    def controller(self, spec: str, scenario: Scenario, faults: FaultSetting):
        """The controller `spec` and the env it reads (with the observation it was trained on)."""
        key = (scenario.source, faults.spec, spec)
        if key not in self._controllers:
            controller = make_controller(spec, self.env(scenario, faults))
            self._controllers[key] = (controller, self.env(scenario, faults, observation_of(controller)))
        return self._controllers[key]

    def check_controllers(self, plan: Plan) -> None:
        """Build every controller once now, so that a bad model fails in one line before any episode runs."""
        for spec in plan.controllers:
            try:
                self.controller(spec, plan.scenarios[0], plan.faults[0])
            except ValueError as err:
                raise UsageError(f"--controllers: {spec}: {err}") from None

    def layout(self, scenario: Scenario, seed: int) -> Layout:
        """The field of an episode: the scenario's own, or the random field of `seed` (as the env draws it)."""
        body = self.env_config.body
        if scenario.is_random:
            return seeded_random_layout(seed, self.env_config.random_field, body)[0]
        if scenario.source not in self._fixed_layouts:
            self._fixed_layouts[scenario.source] = resolve_layout(scenario.source, body)
        return self._fixed_layouts[scenario.source]

    def shortest_path_m(self, scenario: Scenario, seed: int) -> float:
        # A fixed scenario has one layout whatever the seed: plan it once.
        key = f"{scenario.source}#{seed}" if scenario.is_random else scenario.source
        if key not in self._shortest:
            try:
                length = shortest_path_length(self.layout(scenario, seed), self.env_config.body,
                                              goal_radius_m=self.env_config.goal_radius_m)
            except PlanningError:
                length = math.nan
            self._shortest[key] = length
        return self._shortest[key]

    def episodes(self, job: Job) -> list[EpisodeResult]:
        """The job's episodes, batched on the vector env where the controller allows it."""
        controller, env = self.controller(job.controller, job.scenario, job.faults)
        if can_batch(controller):
            settings = self.env_settings(job.scenario, job.faults, observation_of(controller))
            return run_batch(controller, [(seed, None) for seed in job.seeds], settings, robots=len(job.seeds),
                             name=job.controller, record_trace=True)
        return [run_episode(env, controller, seed=seed, name=job.controller, record_trace=True) for seed in job.seeds]

    def run(self, job: Job) -> list[tuple[int, Layout, BenchmarkEpisode]]:
        """Every episode of `job`: (task index, its field, the episode)."""
        try:
            results = self.episodes(job)
        except Exception as err:
            # Not a user error: say which episodes failed, and keep the traceback.
            raise RuntimeError(f"{job.controller} on {job.scenario.label} seeds {job.seeds[0]}..{job.seeds[-1]} "
                               f"(faults {job.faults.label}): {type(err).__name__}: {err}") from err
        out = []
        for index, seed, result in zip(job.tasks, job.seeds, results):
            shortest = self.shortest_path_m(job.scenario, seed)
            result = replace(result, scenario=job.scenario.label)
            episode = BenchmarkEpisode(result, job.faults.label, shortest,
                                       spl(result.outcome == "success", result.path_length_m, shortest))
            out.append((index, self.layout(job.scenario, seed), episode))
        return out


_WORKER_RUNNER: EpisodeRunner | None = None


def _init_worker(env_config: EnvConfig) -> None:
    global _WORKER_RUNNER
    import torch

    # One process per core already: torch's own threads would only compete for the same cores.
    torch.set_num_threads(1)
    _WORKER_RUNNER = EpisodeRunner(env_config)


def _run_job(job: Job) -> list[tuple[int, Layout, BenchmarkEpisode]]:
    return _WORKER_RUNNER.run(job)


def run_plan(plan: Plan, runner: EpisodeRunner, progress: bool = True) -> list[TaskResult]:
    """Run every job (in `plan.workers` processes when > 1) and return the results per task, in task order,
    each task's episodes in the plan's controller order."""
    from tqdm.auto import tqdm

    jobs = make_jobs(plan)
    bar = tqdm(total=sum(len(job.seeds) for job in jobs), desc=PROG, unit="episode", disable=not progress, dynamic_ncols=True)
    finished: list[tuple[int, Layout, BenchmarkEpisode]] = []
    try:
        workers = min(plan.workers, len(jobs))
        if workers <= 1:
            for job in jobs:
                finished.extend(runner.run(job))
                bar.update(len(job.seeds))
        else:
            # spawn, not fork: forking a process that has started torch's threads can deadlock.
            context = multiprocessing.get_context("spawn")
            with context.Pool(workers, initializer=_init_worker, initargs=(runner.env_config,)) as pool:
                for result in pool.imap_unordered(_run_job, jobs):
                    finished.extend(result)
                    bar.update(len(result))
    finally:
        bar.close()
    order = {spec: k for k, spec in enumerate(plan.controllers)}
    layouts: dict[int, Layout] = {}
    episodes: dict[int, list[BenchmarkEpisode]] = {}
    for index, layout, episode in finished:
        layouts[index] = layout
        episodes.setdefault(index, []).append(episode)
    return [TaskResult(index, layouts[index], sorted(episodes[index], key=lambda e: order[e.result.controller]))
            for index in sorted(episodes)]
