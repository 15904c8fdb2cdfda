#!/usr/bin/env python
"""Compare PPO models on the validation fields, the set models are selected on (never the test range).

    python scripts/validate_ppo.py models/ppo runs/ppo12/fs/ppo-*/best [--fields 500] [--offset 0] [--scenario paper]

Each model drives `--fields` random fields of `seeds.VALIDATION` from `--offset` on with the default env
(realistic sensors; train-ppo's evaluations, which pick a run's `best/`, use the first `eval_episodes`, so an
offset past them judges a kept model on fields its selection never saw), or with `--scenario paper` the
paper field with those seeds as its sensor-noise seeds, all episodes batched on the vector env
(`ugv_avoid.batch_evaluation.run_batch`, the per-episode metrics), with the benchmark's torch settings (one
thread, MKL's CPU-independent path: `ugv_avoid.parallel.reproducible_torch`), so that a model's figures here
are the benchmark's on the same seeds. Prints, per model: success, collision
and timeout rates with 95% Wilson intervals, and the mean / median heading changes (steps with |TG| > 10
deg). Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import statistics

from ugv_avoid import seeds
from ugv_avoid.batch_evaluation import run_batch
from ugv_avoid.evaluation import OUTCOMES, wilson_interval
from ugv_avoid.parallel import reproducible_torch


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", nargs="+", help="PPO run or model folders")
    parser.add_argument("--fields", type=int, default=500, help="validation fields per model (default 500)")
    parser.add_argument("--offset", type=int, default=0, help="first validation field (default 0)")
    parser.add_argument("--robots", type=int, default=256, help="robots stepped at once (speed only; default 256)")
    parser.add_argument("--scenario", choices=("random", "paper"), default="random",
                        help="random fields, or the paper field with each seed as its noise seed (default random)")
    args = parser.parse_args()
    reproducible_torch()  # before torch's first matrix work
    from ugv_avoid.ppo import PPOController

    field_seeds = seeds.take(seeds.VALIDATION, args.fields, offset=args.offset)
    print(f"{args.fields} {args.scenario} episodes (seeds {field_seeds[0]}..{field_seeds[-1]}), default env (realistic sensors)")
    print("| model | success | collision | timeout | heading changes mean / median |")
    print("|---|---|---|---|---|")
    for path in args.models:
        controller = PPOController(path)
        results = run_batch(controller, [(seed, None) for seed in field_seeds], {"scenario": args.scenario},
                            robots=args.robots, name=path)
        cells = []
        for outcome in OUTCOMES:
            count = sum(r.outcome == outcome for r in results)
            low, high = wilson_interval(count, len(results))
            cells.append(f"{count / len(results):.1%} [{low:.0%}-{high:.0%}]")
        changes = [r.heading_changes for r in results]
        print(f"| {path} | {' | '.join(cells)} | {statistics.mean(changes):.1f} / {statistics.median(changes):.0f} |",
              flush=True)


if __name__ == "__main__":
    main()
