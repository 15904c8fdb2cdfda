"""What tune-ppo and tune-fnn share: an optuna study on RDB storage, its trials run by workers, its CLI.

The study lives in optuna's RDB storage (SQLite by default, any SQLAlchemy database URL, e.g.
`postgresql://user@host/db`, when many machines share it), so it survives the process: running the same
command again continues it until `--trials` trials have finished (completed or pruned). A trial that was
running when its process died keeps a heartbeat in the storage; once the heartbeat is older than the grace
period the trial is marked failed, and a new one takes its place.

Trials run in workers, each its own loop of "ask the storage for a trial, train, report, repeat":
`--backend local` runs one worker in this process (or `--workers N` processes), `--backend ray` runs the
workers as Ray tasks (one CPU each) on a cluster or a local Ray. Each worker samples with its own seed
(`--seed` + its index), so two workers never propose the same start.

Pruning: each trial reports its validation success after every evaluation (`Trial.report`), and optuna's
median pruner stops a trial whose success is below the median of earlier trials at the same step.
"""

from __future__ import annotations

import contextlib
import math
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from ugv_avoid.cli import OneLineParser, UsageError, add_backend_flags, add_config_arguments, backend_from_args
from ugv_common.optional import require

# A trial whose heartbeat is older than the grace period [s] belongs to a process that died; its slot is freed.
GRACE_PERIOD_S = 30


@dataclass(frozen=True)
class StudySettings:
    """Where a study lives and how long it runs.

    Attributes:
        storage: an optuna RDB storage URL (`sqlite:///runs/tune-ppo.db`, `postgresql://...`).
        study_name: the study's name in the storage.
        trials: the study ends when this many trials have finished (completed or pruned).
        seed: the samplers' seed (worker k samples with seed + k).
        out: the folder of the trials' run directories (`trial-<number>/`).
        startup_trials: trials that are never pruned and that the median pruner compares against.
        grace_period_s: a running trial whose heartbeat is older than this belongs to a dead process [s].
    """

    storage: str
    study_name: str
    trials: int
    seed: int
    out: Path
    startup_trials: int = 4
    grace_period_s: int = GRACE_PERIOD_S

    @property
    def heartbeat_interval_s(self) -> int:
        return max(1, self.grace_period_s // 3)


def require_optuna():
    return require("optuna", "tune", "tuning")


@contextlib.contextmanager
def _quiet_experimental():
    """optuna marks the heartbeat helpers experimental; they are what resuming a study after a crash needs."""
    optuna = require_optuna()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        yield


def storage_url(text: str) -> str:
    """A storage URL, or a plain file path taken as SQLite; a SQLite file's folder is created."""
    if "://" not in text:
        text = f"sqlite:///{text}"
    if text.startswith("sqlite:///"):
        Path(text[len("sqlite:///"):]).parent.mkdir(parents=True, exist_ok=True)
    return text


def open_study(settings: StudySettings, worker: int = 0):
    """The study in its storage (created on first use), with heartbeats, a seeded sampler and the pruner."""
    optuna = require_optuna()
    with _quiet_experimental():
        storage = optuna.storages.RDBStorage(settings.storage, heartbeat_interval=settings.heartbeat_interval_s,
                                             grace_period=settings.grace_period_s)
    sampler = optuna.samplers.TPESampler(seed=settings.seed + worker, n_startup_trials=settings.startup_trials)
    pruner = optuna.pruners.MedianPruner(n_startup_trials=settings.startup_trials, n_warmup_steps=0)
    return optuna.create_study(storage=storage, study_name=settings.study_name, direction="maximize", sampler=sampler,
                               pruner=pruner, load_if_exists=True)


def _counts(study) -> tuple[int, int]:
    from optuna.trial import TrialState

    trials = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.PRUNED, TrialState.RUNNING))
    finished = sum(t.state != TrialState.RUNNING for t in trials)
    return finished, len(trials) - finished


def run_worker(context: tuple[StudySettings, Callable, Any], worker: int) -> int:
    """One worker: run trials of the study until `settings.trials` have finished; returns how many it ran.

    A job for `ugv_avoid.parallel` (one per worker); `context` is (settings, objective, objective's
    settings), the objective a module-level `f(trial, settings, run_dir) -> value`.
    """
    settings, objective, objective_settings = context
    optuna = require_optuna()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = open_study(settings, worker)
    ran = 0
    while True:
        with _quiet_experimental():
            optuna.storages.fail_stale_trials(study)
        finished, running = _counts(study)
        if finished >= settings.trials:
            return ran
        if finished + running >= settings.trials:
            time.sleep(settings.heartbeat_interval_s)  # the last trials run elsewhere, or belong to a dead process
            continue

        def run_trial(trial) -> float:
            return objective(trial, objective_settings, settings.out / f"trial-{trial.number}")

        study.optimize(run_trial, n_trials=1, catch=())
        ran += 1


def tuning_parser(prog: str, description: str, default_storage: str, default_config: str, set_example: str) -> OneLineParser:
    """The flags tune-ppo and tune-fnn share: the study, its size, where trials run."""
    parser = OneLineParser(prog=prog, description=description)
    parser.add_argument("--trials", type=int, default=20, metavar="N",
                        help="the study ends once N trials have finished, completed or pruned (default: 20); run the "
                             "same command again to resume an interrupted study")
    parser.add_argument("--storage", default=default_storage, metavar="URL",
                        help=f"optuna RDB storage: a SQLite file path or any database URL shared by every machine "
                             f"(default: {default_storage})")
    parser.add_argument("--study-name", default=prog, metavar="NAME", help=f"the study's name in the storage (default: {prog})")
    parser.add_argument("--seed", type=int, default=0, metavar="N", help="sampler seed; worker k uses N + k (default: 0)")
    parser.add_argument("--out", default=None, metavar="DIR",
                        help="folder of the trials' run directories (default: runs/<study name>)")
    parser.add_argument("--grace-period", type=int, default=GRACE_PERIOD_S, metavar="S",
                        help="a running trial without a heartbeat for S seconds belongs to a process that died: it is marked "
                             f"failed and another trial takes its place (default: {GRACE_PERIOD_S})")
    add_config_arguments(parser, "the training config every trial starts from", default_config, set_example)
    add_backend_flags(parser, "trials")
    return parser


def study_settings(args) -> StudySettings:
    if args.trials < 1:
        raise UsageError(f"--trials: must be >= 1, got {args.trials}")
    if args.seed < 0:
        raise UsageError(f"--seed: must be >= 0, got {args.seed}")
    if args.grace_period < 2:
        raise UsageError(f"--grace-period: must be >= 2 s, got {args.grace_period}")
    out = Path(args.out) if args.out else Path("runs") / args.study_name
    return StudySettings(storage_url(args.storage), args.study_name, args.trials, args.seed, out, grace_period_s=args.grace_period)


def run_study(prog: str, args, objective: Callable, objective_settings: Any) -> int:
    """Run (or resume) the study on the chosen backend and print its best trial."""
    from ugv_avoid.parallel import open_executor

    require_optuna()
    settings = study_settings(args)
    backend = backend_from_args(args)
    study = open_study(settings)  # created (or found) once here, before the workers
    settings.out.mkdir(parents=True, exist_ok=True)
    finished, _ = _counts(study)
    print(f"{prog}: study {settings.study_name!r} in {settings.storage}: {finished} of {settings.trials} trials finished",
          file=sys.stderr)
    started = time.perf_counter()
    with open_executor(backend) as executor:
        executor.map(run_worker, list(range(executor.parallelism)), (settings, objective, objective_settings))
    print(summary_text(study, time.perf_counter() - started))
    return 0


def summary_text(study, wall_s: float) -> str:
    from optuna.trial import TrialState

    trials = study.get_trials(deepcopy=False)
    counts = {state.name.lower(): sum(t.state == state for t in trials) for state in
              (TrialState.COMPLETE, TrialState.PRUNED, TrialState.FAIL, TrialState.RUNNING)}
    lines = [f"study {study.study_name}: " + ", ".join(f"{n} {name}" for name, n in counts.items()) + f" ({wall_s:.0f} s this run)"]
    complete = [t for t in trials if t.state == TrialState.COMPLETE and t.value is not None and math.isfinite(t.value)]
    if complete:
        best = max(complete, key=lambda t: t.value)
        lines.append(f"best: trial {best.number}, validation success {best.value:.0%}, params {best.params}")
    return "\n".join(lines)
