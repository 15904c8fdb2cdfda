"""tune-fnn: search train-fnn's recipe settings with optuna; trials prune on validation success.

    tune-fnn [--trials 20] [--storage URL] [--study-name NAME] [--config train_fnn|YAML]
             [--set KEY=VALUE ...] [--backend local|ray] [--workers N] [--address ADDR]

Each trial is a train-fnn run (`<out>/trial-<number>/`) of the base config (its field budgets: keep them
small) with the sampled recipe settings (`suggest`) on top. train-fnn selects each DAgger round in closed
loop on VALIDATION fields; every round's validation success is reported, and optuna prunes a trial below
the median of the others at that round. The trial's value is the validation success of the model train-fnn
selects. Test fields are never used to choose.
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

from ugv_avoid.cli import UsageError, load_config, run_cli
from ugv_avoid.tuning.study import run_study, tuning_parser

PROG = "tune-fnn"


def suggest(trial, base):
    """The sampled recipe settings of one trial on top of `base` (a TrainFNNConfig)."""
    fit = replace(base.fit, learning_rate=trial.suggest_float("learning_rate", 1e-3, 0.1, log=True),
                  epochs=trial.suggest_int("epochs", 50, 400, log=True))
    if base.model == "behaviour":  # anchoring is to the behaviour design; the other models have none
        fit = replace(fit, anchor_weight=trial.suggest_float("anchor_weight", 1e-5, 1e-1, log=True))
    return replace(base, fit=fit, dart_noise_deg=trial.suggest_float("dart_noise_deg", 0.0, 20.0), progress=False)


def objective(trial, base, run_dir: Path) -> float:
    """Train one trial; report each round's validation success (pruning may stop it); return the selected one."""
    import optuna

    from ugv_avoid.io import write_yaml
    from ugv_avoid.train_fnn import Run
    from ugv_common.config import to_dict

    config = suggest(trial, base)
    run_dir.mkdir(parents=True, exist_ok=True)
    write_yaml(run_dir / "config.yaml", to_dict(config))

    def report(round_index: int, score: dict[str, float]) -> None:
        trial.report(score["success_rate"], round_index)
        if trial.should_prune():
            raise optuna.TrialPruned(f"validation success {score['success_rate']:.0%} after round {round_index}")

    run = Run(run_dir, config, on_validation=report)
    run.execute()
    return float(run.state["best"]["success_rate"])


def main(argv: list[str] | None = None) -> int:
    """Console entry point `tune-fnn`; returns the exit status (2 for bad arguments)."""
    from ugv_avoid.train_fnn import DEFAULT_CONFIG, TrainFNNConfig

    parser = tuning_parser(PROG, "Search train-fnn's recipe settings with optuna (pruning on validation success), on a "
                                 "study stored in an RDB so that it resumes and many machines can share it.", "runs/tune-fnn.db", DEFAULT_CONFIG, "train_fields=20")

    def body() -> int:
        args = parser.parse_args(argv)
        base = load_config(TrainFNNConfig, args.config, args.overrides)
        if not base.closed_loop_selection:
            raise UsageError(f"tune-fnn prunes on closed-loop validation success; preset {base.preset!r} selects by "
                             "imitation loss (use the anchored preset or --set selection=closed_loop)")
        return run_study(PROG, args, objective, base)

    return run_cli(PROG, body)


if __name__ == "__main__":
    sys.exit(main())
