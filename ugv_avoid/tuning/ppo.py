"""tune-ppo: search PPO's hyperparameters with optuna; trials prune on validation success.

    tune-ppo [--trials 20] [--storage URL] [--study-name NAME] [--timesteps N] [--evaluations K]
             [--config ppo|YAML] [--set KEY=VALUE ...] [--backend local|ray] [--workers N] [--address ADDR]

Each trial is a train-ppo run (`<out>/trial-<number>/`) of `--timesteps` steps from the base config, with
the sampled settings (`SEARCH_SPACE`) on top. It is evaluated `--evaluations` times on the first
`eval_episodes` VALIDATION fields; every evaluation is reported to optuna, which prunes a trial below the
median of the others at that step. The trial's value is its best validation success (the model train-ppo
keeps as `best/`). Test fields are never used.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from ugv_avoid.cli import UsageError, load_config, run_cli
from ugv_avoid.tuning.study import run_study, tuning_parser

PROG = "tune-ppo"


@dataclass(frozen=True)
class PPOTuning:
    """The base config every trial starts from, and each trial's budget."""

    base: Any  # PPOTrainConfig
    timesteps: int
    evaluations: int


def suggest(trial, base):
    """The sampled settings of one trial on top of `base` (a PPOTrainConfig)."""
    n_steps = trial.suggest_categorical("n_steps", [64, 128, 256])
    rollout = n_steps * base.n_envs
    batch_size = trial.suggest_categorical("batch_size", [64, 128, 256, 512])
    layers = trial.suggest_categorical("policy_layers", ["64x64", "128x128", "256x256"])
    learning_rate = trial.suggest_float("learning_rate", 1e-4, 3e-3, log=True)
    return replace(base, n_steps=n_steps, batch_size=min(batch_size, rollout), learning_rate=learning_rate,
                   learning_rate_final=learning_rate * trial.suggest_float("learning_rate_decay", 0.05, 1.0, log=True),
                   gamma=trial.suggest_float("gamma", 0.95, 0.999), gae_lambda=trial.suggest_float("gae_lambda", 0.8, 0.99),
                   ent_coef=trial.suggest_float("ent_coef", 1e-4, 0.05, log=True),
                   clip_range=trial.suggest_float("clip_range", 0.1, 0.3), n_epochs=trial.suggest_int("n_epochs", 3, 10),
                   policy_layers=tuple(int(n) for n in layers.split("x")))


def objective(trial, tuning: PPOTuning, run_dir: Path) -> float:
    """Train one trial; report each validation success (pruning may stop it); return the best one."""
    import optuna

    from ugv_avoid.io import write_yaml
    from ugv_avoid.train_ppo import train
    from ugv_common.config import to_dict

    every = max(1, tuning.timesteps // tuning.evaluations)
    config = replace(suggest(trial, tuning.base), total_timesteps=tuning.timesteps, eval_every_steps=every,
                     checkpoint_every_steps=tuning.timesteps, progress_bar=False)
    run_dir.mkdir(parents=True, exist_ok=True)
    write_yaml(run_dir / "config.yaml", to_dict(config))
    successes = []

    def report(steps: int, metrics: dict[str, float]) -> None:
        successes.append(metrics["success_rate"])
        trial.report(metrics["success_rate"], steps)
        if trial.should_prune():
            raise optuna.TrialPruned(f"validation success {metrics['success_rate']:.0%} at {steps:,} steps")

    train(config, run_dir, on_evaluation=report)
    return max(successes) if successes else 0.0


def main(argv: list[str] | None = None) -> int:
    """Console entry point `tune-ppo`; returns the exit status (2 for bad arguments)."""
    from ugv_avoid.train_ppo import DEFAULT_CONFIG, PPOTrainConfig

    parser = tuning_parser(PROG, "Search PPO's hyperparameters with optuna (pruning on validation success), on a study "
                                 "stored in an RDB so that it resumes and many machines can share it.", "runs/tune-ppo.db", DEFAULT_CONFIG, "n_envs=4")
    parser.add_argument("--timesteps", type=int, default=20_000, metavar="N", help="training steps per trial (default: 20,000)")
    parser.add_argument("--evaluations", type=int, default=4, metavar="K",
                        help="validation evaluations per trial, each reported for pruning (default: 4)")

    def body() -> int:
        args = parser.parse_args(argv)
        if args.timesteps < 1 or args.evaluations < 1 or args.evaluations > args.timesteps:
            raise UsageError("--timesteps and --evaluations: need 1 <= evaluations <= timesteps")
        base = load_config(PPOTrainConfig, args.config, args.overrides)
        return run_study(PROG, args, objective, PPOTuning(base, args.timesteps, args.evaluations))

    return run_cli(PROG, body)


if __name__ == "__main__":
    sys.exit(main())
