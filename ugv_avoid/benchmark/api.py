"""The benchmark as a Python call: `run_benchmark(controllers={"mine": obj, ...}, scenarios=..., out=...)`.

It writes the same outputs as `ugv-benchmark` (which calls it) and returns the summary (`summary.json`'s
content). A controller is given by its spec string (as on the command line), or as a Python object with the
common `predict()`, or as a factory `f(env) -> controller` called once per env it acts in:

    from ugv_avoid.benchmark import run_benchmark
    summary = run_benchmark(controllers={"mine": MyController(), "fnn": "fnn", "sac": "sb3:sac.zip"},
                            scenarios="paper,random:20", out="runs/mine")

With `workers > 1` the objects are pickled to the worker processes (define their classes in an importable
module, not in `__main__` of an interactive session); Ray pickles with cloudpickle, which also takes
classes defined in a notebook.
"""

from __future__ import annotations

import contextlib
import dataclasses
import sys
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

from ugv_avoid import seeds
from ugv_avoid.benchmark.plan import BASELINE_FAULTS, DEFAULT_EPISODES, PROG, Plan, parse_controllers, parse_faults, parse_scenarios
from ugv_avoid.benchmark.report import is_output, write_outputs
from ugv_avoid.benchmark.runner import ERROR, EpisodeRunner, make_jobs, run_plan
from ugv_avoid.cli import UsageError, WorkFailed, checked_backend, new_run_dir
from ugv_avoid.controllers import check_label, parse_spec
from ugv_avoid.output_folder import claim_output_folder
from ugv_avoid.parallel import for_jobs, open_executor, reproducible_torch
from ugv_avoid.tracking import require_tensorboard, write_summary_scalars
from ugv_gym.env_config import EnvConfig

ControllerSources = Mapping[str, Any] | Sequence[str] | str | None


class EpisodesFailed(WorkFailed):
    """Some episodes raised (outcome `error` in results.csv); everything was still written. `summary` holds it."""

    def __init__(self, message: str, summary: dict[str, Any]):
        super().__init__(message)
        self.summary = summary


def resolve_controllers(controllers: ControllerSources) -> tuple[tuple[str, ...], dict[str, str], dict[str, Any]]:
    """(labels, skipped, sources) of a controllers argument: None (the defaults), a comma list or sequence of
    specs (`LABEL=SPEC` allowed), or a mapping label -> spec string, controller object or factory."""
    if controllers is None or isinstance(controllers, str):
        return parse_controllers(controllers)
    if not isinstance(controllers, Mapping):
        return parse_controllers(",".join(controllers))
    if not controllers:
        raise UsageError("controllers: no controller given")
    sources: dict[str, Any] = {}
    for label, source in controllers.items():
        try:
            check_label(label)
            if isinstance(source, str):
                parse_spec(source)
        except ValueError as err:
            raise UsageError(f"controllers: {err}") from None
        sources[label] = source
    return tuple(sources), {}, sources


def check_env_settings(env: EnvConfig) -> None:
    """Refuse env settings that the benchmark sets itself, so that none is accepted and then silently replaced."""
    defaults = EnvConfig()
    if env.faults != BASELINE_FAULTS:
        raise UsageError(f"the env config sets faults={env.faults!r}: give fault settings with --faults, which also runs "
                         f"the '{BASELINE_FAULTS}' baseline and labels every result with its setting")
    if env.scenario != defaults.scenario:
        raise UsageError(f"the env config sets scenario={env.scenario!r}: give scenarios with --scenarios, which names "
                         "every result's group")
    if env.observation != defaults.observation:
        raise UsageError(f"the env config sets observation={env.observation!r}: each controller reads the observation it "
                         "was trained on (a checkpoint records it), so the benchmark chooses it per controller")


def plan_benchmark(controllers: ControllerSources = None, scenarios: str | None = None, faults: str | None = None,
                   episodes: int = DEFAULT_EPISODES, seed: int = 0, full: bool = False, workers: int = 1,
                   env: EnvConfig | None = None) -> Plan:
    """Check every argument and resolve it into a Plan (raising UsageError / LayoutError with one clear line)."""
    if episodes < 1:
        raise UsageError(f"--episodes: must be >= 1, got {episodes}")
    if seed < 0:
        raise UsageError(f"--seed: must be >= 0, got {seed}")
    if workers < 1:
        raise UsageError(f"--workers: must be >= 1, got {workers}")
    if seed + episodes > len(seeds.TEST):
        raise UsageError(f"--seed {seed} + --episodes {episodes} exceeds the {len(seeds.TEST):,} held-out seeds")
    env = env or EnvConfig()
    check_env_settings(env)
    labels, skipped, sources = resolve_controllers(controllers)
    if not labels:
        raise UsageError(f"no controller left to run ({'; '.join(f'{k}: {v}' for k, v in skipped.items())})")
    plan = Plan(labels, skipped, parse_scenarios(scenarios, full, episodes, seed, env.robot_body, env), parse_faults(faults),
                episodes, seed, workers, env, sources)
    if controllers is None:  # the defaults: one that runs on none of these scenarios sits the run out
        idle = [label for label in labels if not any(label in plan.controllers_for(s) for s in plan.scenarios)]
        why = "it steers to a goal point, and every scenario here holds a heading (goal_mode heading)"
        plan = dataclasses.replace(plan, controllers=tuple(c for c in labels if c not in idle),
                                   skipped={**skipped, **dict.fromkeys(idle, why)})
    return plan


def run_benchmark(controllers: ControllerSources = None, scenarios: str | None = None, faults: str | None = None, *,
                  episodes: int = DEFAULT_EPISODES, seed: int = 0, full: bool = False, workers: int | None = None,
                  backend: str = "local", address: str | None = None, out: str | Path | None = None,
                  force: bool = False, env: EnvConfig | None = None, tensorboard: bool = False, progress: bool = True,
                  command: str | None = None) -> dict[str, Any]:
    """Run the benchmark and write its outputs into `out`; return the summary.

    Args:
        controllers: None (every default controller), specs (a comma list or a sequence), or a mapping
            label -> spec string, controller object or factory `f(env) -> controller`.
        scenarios, faults: as `--scenarios` / `--faults` (None: the defaults).
        episodes, seed, full: as `--episodes`, `--seed`, `--full`.
        workers: local: parallel processes (default 1: everything in this process, so the controller objects
            given are the ones driven; `ugv-benchmark` defaults to every usable core). ray: the most tasks in
            flight (default: every CPU).
        backend: "local" or "ray" (`ugv_avoid.parallel`); results are the same on either.
        address: the Ray cluster to join (None: a local Ray, or the session already connected).
        out: output folder, new or empty (default: a new runs/benchmark-<timestamp>); locked while the run writes.
        force: reuse a non-empty `out` by first deleting an earlier run's outputs (anything else there is refused).
        env: the env config every episode starts from (`ugv_gym.load_env_config(...)`; default: the defaults).
        tensorboard: also write the summary as TensorBoard scalars into `out/tensorboard`.
        progress: show a progress bar.
        command: the command line recorded in the summary (default: this call).

    Raises:
        UsageError, ValueError: a bad argument or controller, before any episode runs.
        EpisodesFailed: some episodes raised; they are rows with outcome `error`, and everything is written.
    """
    started = time.perf_counter()
    run_on = checked_backend(backend, workers, address)
    if tensorboard:
        require_tensorboard("--tensorboard")
    plan = plan_benchmark(controllers, scenarios, faults, episodes, seed, full, run_on.workers or 1, env)
    if out is not None and Path(out).exists() and not Path(out).is_dir():
        raise UsageError(f"--out {out}: exists and is not a folder")
    for name, why in plan.skipped.items():
        print(f"{PROG}: skipping {name}: {why}", file=sys.stderr)
    executor_backend = for_jobs(run_on, len(make_jobs(plan)))
    with contextlib.ExitStack() as stack:
        # Local workers start now, importing while this process imports torch and checks the controllers (else
        # one core idles for ~2 s); Ray only once the controllers are checked. Open through the outputs: the
        # worker and this process share the figures.
        executor = stack.enter_context(open_executor(executor_backend, this_process_too=True)) if run_on.name == "local" else None
        # Every process that runs episodes, this one included, runs torch on one thread and MKL reproducibly.
        reproducible_torch()
        runner = EpisodeRunner(plan.env, plan.sources)
        runner.check_controllers(plan)
        # Created only once every argument and model has been checked: a failed start leaves no empty run folder.
        directory = Path(out) if out is not None else new_run_dir("runs", "benchmark")
        stack.enter_context(claim_output_folder(directory, force, is_output))
        executor = executor or stack.enter_context(open_executor(executor_backend, this_process_too=True))
        task_results = run_plan(plan, runner, progress=progress, executor=executor)
        summary = write_outputs(directory, plan, task_results, command or f"run_benchmark(out={str(directory)!r})",
                                started, backend=run_on.describe(), executor=executor)
        if tensorboard:
            write_summary_scalars(directory / "tensorboard", summary)
    failed = [e for task in task_results for e in task.episodes if e.result.outcome == ERROR]
    if failed:
        first = failed[0].result
        raise EpisodesFailed(f"{len(failed)} of {sum(len(t.episodes) for t in task_results)} episodes failed (outcome "
                             f"error in {directory / 'results.csv'}; everything else is written); the first: "
                             f"{first.controller} on {first.scenario} seed {first.seed}: {failed[0].error}", summary)
    return summary
