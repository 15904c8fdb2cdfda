"""Running the plan: jobs of episodes, batched on the vector env, in this process, in worker processes or on Ray.

One episode is one (fault setting, scenario, seed, controller); the seed alone fixes the field and every
sensor-noise and fault draw, so a result does not depend on which process runs it, in which order, or beside
which other episodes. A job is a batch of episodes of one controller on one (fault setting, scenario), run
at once on the vector env where the controller acts on batches (`make_jobs`, `EpisodeRunner.run`). Where
the jobs run is `ugv_avoid.parallel`'s business; each worker process keeps its own `EpisodeRunner` (envs
and loaded controllers) between the jobs it runs.

An episode that raises (a controller that fails mid-run, a model that cannot be built for a scenario) is
recorded with outcome `error` and its message, and the run goes on: one bad controller never costs the
results of the others. Ctrl-C still stops the run.
"""

from __future__ import annotations

import itertools
import json
import math
import uuid
from dataclasses import dataclass, replace
from typing import Any, Mapping

from ugv_avoid.batch_evaluation import MAX_ROBOTS, PerRobot, bound_to_env, can_batch, run_batch_with_layouts
from ugv_avoid.benchmark.plan import PROG, FaultSetting, Plan, Scenario, Task, env_record, episode_env
from ugv_avoid.cli import UsageError
from ugv_avoid.controllers import build_controller
from ugv_avoid.evaluation import OUTCOMES, EpisodeResult, observation_of, run_episode
from ugv_avoid.launch import raise_if_interrupted
from ugv_avoid.machine import cpu_model, library_versions
from ugv_avoid.parallel import Backend, Executor, map_jobs
from ugv_gym.env_config import EnvConfig
from ugv_gym.geometry import Body
from ugv_gym.layout import Layout
from ugv_gym.planner import PlanningError, shortest_path_length

MAX_BATCH = MAX_ROBOTS  # episodes of one job

RESULT_COLUMNS = {
    "controller": "the controller's label: its spec (fuzzy, fnn-table2, fnn-table3, fnn-paper, fnn[:PATH], fnn-design, "
                  "ppo[:PATH], expert, expert-sensed, sb3:PATH, module:attr; @RULES: the rule base) or the LABEL of LABEL=SPEC",
    "scenario": "paper, random, paper-random, heading, or the layout file's stem",
    "faults": "the fault setting (a preset name or the fault file's stem; none without --faults)",
    "env": "the env settings the episode ran with that differ from EnvConfig's defaults (JSON; "
           "ugv_gym.load_env_config(json.loads(env)) rebuilds its config)",
    "seed": "reset seed: picks a random field and every sensor-noise and fault draw",
    "outcome": "success, collision or timeout; error when the episode failed (see the error column)",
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
    "median_latency_us": "median wall time of one controller decision [us]; in a batched episode, of one batched "
                         "call divided by the robots it served",
    "cpu": "the CPU model of the process that ran the episode",
    "library_versions": "Python and the versions of the libraries that computed it (numpy, torch, pymunk, ...)",
    "error": "why the episode failed (outcome error): the exception and its message; empty otherwise",
}
ERROR = "error"  # the outcome of an episode that failed
BENCHMARK_OUTCOMES = (*OUTCOMES, ERROR)
CSV_COLUMNS = tuple(RESULT_COLUMNS)
# Wall time: the one column that differs between two runs of the same command.
WALL_TIME_COLUMNS = ("median_latency_us",)
# Where a row was computed: equal for runs on one machine, and the first thing to compare across machines.
MACHINE_COLUMNS = ("cpu", "library_versions")


@dataclass
class BenchmarkEpisode:
    """One episode's result with the benchmark's additions (the fault setting, the planner's length, SPL)."""

    result: EpisodeResult
    faults: str
    shortest_path_m: float
    spl: float
    env: str = "{}"
    cpu: str = ""
    library_versions: str = ""
    error: str = ""

    def row(self) -> dict[str, Any]:
        values = {**self.result.row(), "faults": self.faults, "env": self.env, "shortest_path_m": self.shortest_path_m,
                  "spl": self.spl, "cpu": self.cpu, "library_versions": self.library_versions, "error": self.error}
        return {column: values[column] for column in CSV_COLUMNS}


def failed_episode(spec: str, scenario: Scenario, faults: FaultSetting, seed: int, error: Exception,
                   env: str = "{}") -> BenchmarkEpisode:
    """The row of an episode that raised `error`: outcome `error`, no measurements, the message kept."""
    message = " ".join(f"{type(error).__name__}: {error}".split())[:500]
    nan = math.nan
    result = EpisodeResult(controller=spec, scenario=scenario.label, seed=seed, outcome=ERROR, steps=0,
                           time_s=nan, path_length_m=nan, min_clearance_m=nan, fraction_sensed_above_10cm=nan,
                           heading_changes=0, total_abs_steering_deg=nan, median_latency_us=nan, episode_return=nan)
    return BenchmarkEpisode(result, faults.label, nan, nan, env, cpu_model(), library_versions(), message)


@dataclass
class TaskResult:
    index: int
    layout: Layout | None  # None when no episode of the task got as far as its field
    episodes: list[BenchmarkEpisode]


def spl(success: bool, path_length_m: float, shortest_path_m: float) -> float:
    """Success weighted by path length (Anderson et al. 2018): success x shortest / max(path, shortest)."""
    if not math.isfinite(shortest_path_m):
        return math.nan
    if not success:
        return 0.0
    return shortest_path_m / max(path_length_m, shortest_path_m)


def reference_path_m(layout: Layout, body: Body, goal_radius_m: float) -> float:
    """SPL's reference length: the planner's shortest safe route from the start to the goal disc [m] (nan: none)."""
    try:
        return shortest_path_length(layout, body, goal_radius_m=goal_radius_m)
    except PlanningError:
        return math.nan


@dataclass(frozen=True)
class Job:
    """A batch of episodes of one controller on one (fault setting, scenario): the tasks `tasks` with their seeds.

    Batched controllers run the whole job at once on the vector env (`ugv_avoid.batch_evaluation`), and so do
    the experts, one per robot (they read the true state or the readings of the env they are bound to); the
    others (a user's controller may take one observation at a time) run it episode by episode. Either way an
    episode's result depends on its seed alone, not on its job.
    """

    faults: FaultSetting
    scenario: Scenario
    controller: str
    tasks: tuple[int, ...]
    seeds: tuple[int, ...]


def make_jobs(plan: Plan, max_batch: int = MAX_BATCH) -> list[Job]:
    """The plan's tasks as jobs: per (fault setting, scenario) and controller, batches of at most `max_batch`
    episodes, and at least `plan.workers` batches where there are enough episodes (so the workers share them).

    The largest batches come first: each process takes the next job when free, so the last jobs decide how
    long one waits for the other at the end, and small ones there fill the gap (a --full run: the paper
    field's 2-3-episode batches after the 100-episode random ones, not the expert-sensed random ones last).
    """
    jobs = []
    # `Plan.tasks` lists each (fault setting, scenario) group's tasks one after another.
    for _, group in itertools.groupby(plan.tasks(), key=lambda task: (id(task.faults), id(task.scenario))):
        tasks = list(group)
        faults, scenario = tasks[0].faults, tasks[0].scenario
        size = max(1, min(max_batch, math.ceil(len(tasks) / max(1, plan.workers or 1))))
        for spec in tasks[0].controllers:  # the same for every task of a group (`Plan.controllers_for`)
            for start in range(0, len(tasks), size):
                chunk = tasks[start:start + size]
                jobs.append(Job(faults, scenario, spec, tuple(t.index for t in chunk), tuple(t.seed for t in chunk)))
    return sorted(jobs, key=lambda job: -len(job.seeds))  # stable: plan order among equal sizes


class EpisodeRunner:
    """Runs jobs; keeps one env per distinct env setting and one controller per setting and label.

    Reusing envs and controllers across episodes is safe for reproducibility: `reset(seed=...)` replaces
    the env's generator and rebuilds its world and sensor state, and every controller is either stateless,
    keeps its memory in `predict`'s state or resets it at `episode_start` (the expert replans there).

    Args:
        env_config: the env config every episode starts from (`Plan.env`).
        sources: label -> spec string, controller object or factory (`Plan.sources`); a label missing from
            it is its own spec.
    """

    def __init__(self, env_config: EnvConfig | None = None, sources: Mapping[str, Any] | None = None):
        self.env_config = env_config or EnvConfig()
        self.sources = dict(sources or {})
        # Keyed by the episode's env settings: one env per distinct setting, one controller per setting and label.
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
                layout = env.unwrapped.fixed_layouts[0]
                options = {"layout": replace(layout, start=replace(layout.start, heading_deg=scenario.start_heading_deg))}
            self._envs[key] = (env, env_record(settings), options)
        return self._envs[key]

    def env(self, scenario: Scenario, faults: FaultSetting, observation: str = "standard"):
        return self._env_entry(scenario, faults, observation)[0]

    def controller(self, label: str, scenario: Scenario, faults: FaultSetting):
        """The controller `label` and the env entry it reads (with the observation it was trained on)."""
        key = (self._env_key(scenario, faults), label)
        if key not in self._controllers:
            controller = build_controller(self.sources.get(label, label), self.env(scenario, faults))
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

    def shortest_path_m(self, layout: Layout, scenario: Scenario, faults: FaultSetting, seed: int) -> float:
        # A random field per seed; a fixed scenario's layouts (one, or those of a folder or list) planned once each.
        key = f"{scenario.label}#{seed}" if scenario.is_random else f"{scenario.label}#{layout.name}"
        if key not in self._shortest:  # the env (its body and goal radius) looked up only then: its key costs ~0.5 ms
            unwrapped = self.env(scenario, faults).unwrapped
            self._shortest[key] = reference_path_m(layout, unwrapped.body, unwrapped.config.goal_radius_m)
        return self._shortest[key]

    def episodes(self, job: Job) -> list[tuple[EpisodeResult, Layout]]:
        """The job's episodes with their fields, batched on the vector env where the controller allows it."""
        controller, (_, _, options) = self.controller(job.controller, job.scenario, job.faults)
        source = self.sources.get(job.controller, job.controller)
        if bound_to_env(controller) and isinstance(source, str):  # one per robot, each bound to its robot's view
            controller = PerRobot(lambda view: build_controller(source, view), getattr(controller, "max_turn_deg", None))
        elif not can_batch(controller):
            return [self.episode(job, seed) for seed in job.seeds]
        settings = self._settings(job.scenario, job.faults, observation_of(controller))
        layout = None if options is None else options["layout"]
        results, layouts = run_batch_with_layouts(controller, [(seed, layout) for seed in job.seeds], settings,
                                                  robots=len(job.seeds), name=job.controller, record_trace=True)
        return list(zip(results, layouts))

    def episode(self, job: Job, seed: int) -> tuple[EpisodeResult, Layout]:
        """One episode of the job in its single env."""
        controller, (env, _, options) = self.controller(job.controller, job.scenario, job.faults)
        result = run_episode(env, controller, seed=seed, options=options, name=job.controller, record_trace=True)
        return result, env.unwrapped.layout

    def run(self, job: Job) -> list[tuple[int, Layout | None, BenchmarkEpisode]]:
        """Every episode of `job`: (task index, its field or None, the episode or its `error` row)."""
        record = env_record(self._settings(job.scenario, job.faults, "standard"))
        try:
            done: list[Any] = self.episodes(job)
        except Exception:  # a batch fails as a whole: rerun it episode by episode, so only those that fail are errors
            done = []
            for seed in job.seeds:
                try:
                    done.append(self.episode(job, seed))
                except Exception as err:  # an `error` row; Ctrl-C (not an Exception) still stops the run
                    done.append(err)
        out = []
        for index, seed, item in zip(job.tasks, job.seeds, done):
            if isinstance(item, Exception):
                out.append((index, None, failed_episode(job.controller, job.scenario, job.faults, seed, item, record)))
                continue
            result, layout = item
            shortest = self.shortest_path_m(layout, job.scenario, job.faults, seed)
            result = replace(result, scenario=job.scenario.label)
            out.append((index, layout, BenchmarkEpisode(result, job.faults.label, shortest,
                                                        spl(result.outcome == "success", result.path_length_m, shortest),
                                                        record, cpu_model(), library_versions())))
        return out


@dataclass(frozen=True)
class RunnerContext:
    """What every task of a run shares: the controllers' sources, and a token naming the run, under which
    each worker process keeps its EpisodeRunner."""

    token: str
    sources: Mapping[str, Any]
    env_config: EnvConfig


# token -> the EpisodeRunner of this process for that run (in the main process: the one passed to run_plan).
_RUNNERS: dict[str, EpisodeRunner] = {}


def _run_job(context: RunnerContext, job: Job) -> list[tuple[int, Layout | None, BenchmarkEpisode]]:
    runner = _RUNNERS.get(context.token)
    if runner is None:
        _RUNNERS.clear()  # a worker (a reused Ray worker too) holds the runner of one run at a time
        runner = _RUNNERS[context.token] = EpisodeRunner(context.env_config, context.sources)
    return runner.run(job)


def job_fields(job: Job) -> tuple[str, tuple[int, ...]]:
    """The fields a job drives (its scenario and seeds): the affinity key under which a process keeps a job's
    fields and their SPL references (`EpisodeRunner.shortest_path_m`) for the next controller on them. Without
    it, both processes of a --full run planned all 201 references (1.35 s and 1.51 s)."""
    return job.scenario.label, job.seeds


def run_plan(plan: Plan, runner: EpisodeRunner, progress: bool = True, backend: Backend | None = None,
             executor: Executor | None = None) -> list[TaskResult]:
    """Run every job on `backend` (default: `plan.workers` local processes), or on `executor` (one the caller
    keeps open for more work), and return the results per task, in task order, each task's episodes in the
    plan's controller order.

    `runner` runs the jobs that run in this process; worker processes build their own from `plan.sources`.
    """
    from tqdm.auto import tqdm

    backend = backend or Backend("local", plan.workers)
    jobs = make_jobs(plan)
    context = RunnerContext(uuid.uuid4().hex, dict(plan.sources), plan.env)
    _RUNNERS[context.token] = runner
    bar = tqdm(total=sum(len(job.seeds) for job in jobs), desc=PROG, unit="episode", disable=not progress, dynamic_ncols=True)

    def job_done(_, result) -> None:
        bar.update(len(result))
        raise_if_interrupted()  # a Ctrl-C that a library swallowed stops the run here

    try:
        if executor is None:
            finished = map_jobs(_run_job, jobs, context, backend, on_result=job_done, affinity=job_fields)
        else:
            finished = executor.map(_run_job, jobs, context, on_result=job_done, affinity=job_fields)
    finally:
        bar.close()
        _RUNNERS.pop(context.token, None)
    order = {label: k for k, label in enumerate(plan.controllers)}
    layouts: dict[int, Layout | None] = {}
    episodes: dict[int, list[BenchmarkEpisode]] = {}
    for index, layout, episode in (row for rows in finished for row in rows):
        layouts[index] = layouts.get(index) or layout
        episodes.setdefault(index, []).append(episode)
    return [TaskResult(index, layouts[index], sorted(episodes[index], key=lambda e: order[e.result.controller]))
            for index in sorted(episodes)]