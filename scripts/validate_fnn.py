#!/usr/bin/env python
"""Judge learned FNNs on validation fields that no train-fnn selection used.

    python scripts/validate_fnn.py [--fields 500] [--offset 1000] [--set KEY=VALUE ...] [--run DIR ...] [SPEC ...]

train-fnn selects on `seeds.VALIDATION[0:validation_fields]`; the maximum of several noisy candidates on
those fields flatters the kept one. This script judges on `seeds.VALIDATION[offset:offset+fields]` instead
(never the test range, so it may be used to compare recipes): every fitted round of each `--run` (its
`checkpoints/fitted_round_<k>.pt`, the learning curve a recipe really has) and each controller SPEC (e.g.
`fnn`, `fnn:runs/x/model.pt`, `fnn-design`), realistic sensors, each on the observation it reads, batched on
the vector env. Prints one line per model: success, collision and timeout rates, median heading changes per
episode, and the mean share of steps whose smallest sensed distance exceeds 10 cm. `--set` changes the env
(any `EnvConfig` key, as `ugv-benchmark --set`), e.g. `--set memory.max_age_steps=60` for a model trained
with that obstacle memory: a checkpoint records that it reads the memory, not the memory's settings.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from ugv_avoid import seeds
from ugv_avoid.batch_evaluation import run_batch_with_layouts
from ugv_avoid.benchmark.runner import reference_path_m, spl
from ugv_avoid.cli import UsageError, load_env_settings
from ugv_avoid.controllers import load_fnn, make_controller
from ugv_avoid.evaluation import summarize
from ugv_avoid.train_fnn import read_fitted_round
from ugv_common.config import ConfigError


def fitted_rounds(run: Path):
    """(label, model) for each fitted round of a grid-model train-fnn run, in round order."""
    selected = load_fnn(run / "model.pt")
    paths = sorted(run.glob("checkpoints/fitted_round_*.pt"), key=lambda p: int(p.stem.rsplit("_", 1)[1]))
    if not paths:
        raise SystemExit(f"validate_fnn: {run}: no checkpoints/fitted_round_*.pt (not a train-fnn run directory)")
    for path in paths:
        model = selected.restarted()
        state, _, _ = read_fitted_round(path, model)
        model.load_state_dict(state)
        yield f"{run.name} round {path.stem.rsplit('_', 1)[1]}", model


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("specs", nargs="*", help="controller specs to judge, e.g. fnn or fnn:PATH")
    parser.add_argument("--run", type=Path, action="append", default=[], help="a train-fnn run directory whose fitted rounds to judge (repeatable)")
    parser.add_argument("--fields", type=int, default=500, help="validation fields per model (default 500)")
    parser.add_argument("--offset", type=int, default=1000,
                        help="first validation seed index (default 1000: beyond any selection set train-fnn uses by default)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="an env setting for every episode (repeatable; any EnvConfig key, nested keys dotted, "
                             "e.g. memory.max_age_steps=60); the scenario is random")
    args = parser.parse_args(argv)
    if not args.specs and not args.run:
        parser.error("give at least one SPEC or --run DIR")
    torch.set_num_threads(1)
    fields = seeds.take(seeds.VALIDATION, args.fields, args.offset)
    try:
        env = load_env_settings(None, ["scenario=random", *args.overrides])
    except (ConfigError, UsageError) as error:
        parser.error(str(error))
    models = [(spec, make_controller(spec, None)) for spec in args.specs]
    for run in args.run:
        models.extend(fitted_rounds(run))
    shortest: dict[int, float] = {}  # per field seed: the same fields for every model
    for label, model in models:
        start = time.perf_counter()
        results, layouts = run_batch_with_layouts(model, [(seed, None) for seed in fields], env)
        r = summarize(results)
        for seed, layout in zip(fields, layouts):
            if seed not in shortest:
                shortest[seed] = reference_path_m(layout, env.robot_body, env.goal_radius_m)
        mean_spl = np.nanmean([spl(res.outcome == "success", res.path_length_m, shortest[seed]) for seed, res in zip(fields, results)])
        print(f"{label}: seeds.VALIDATION[{args.offset}:{args.offset + args.fields}] success {r['success_rate']:.1%} "
              f"collision {r['collision_rate']:.1%} timeout {r['timeout_rate']:.1%} median heading changes "
              f"{r['median_heading_changes']:.0f} sensed > 10 cm {r['sensed_above_10cm']:.1%} SPL {mean_spl:.3f} "
              f"({time.perf_counter() - start:.0f} s)", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
