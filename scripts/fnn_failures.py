#!/usr/bin/env python
"""Where a learned FNN fails, in the sensed-map teacher's own terms (validation fields only).

    python scripts/fnn_failures.py [--spec fnn] [--fields 150] [--offset 1000] [--scenario random|paper]
                                   [--run RUN_DIR] [--steps 8]

The FNN drives `seeds.VALIDATION[offset:offset+fields]` (on the paper field these are its noise seeds) while
the sensed-map teacher labels every state it reaches and scores every candidate TG (DAgger's collection,
`ugv_avoid.datasets.collect_on_policy`, nothing trained). Printed:

- the outcomes, and over all rows how often the FNN's TG is a motion the teacher rates as touching;
- for each collision, its last `--steps` steps: the memory inputs d1..d5 [cm] and the bearing [deg], the
  FNN's TG, the teacher's TG, the teacher's cost of the FNN's TG and its clear flags (one digit per candidate
  TG -80..80 deg: 2 clear with the margin, 1 clear without it, 0 touching);
- with `--run` (a train-fnn run directory, its `datasets/`): how the FNN fits the teacher's hard turns
  (|TG| >= 60 deg) on its own training rows, and how often a 10-nearest-neighbour lookup of those rows
  (inputs scaled to 10 cm / 10 deg) gets the side of the teacher's hard turns on the validation rows right,
  against the FNN: whether the six inputs carry the side at all.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from ugv_avoid import seeds
from ugv_avoid.controllers import make_controller
from ugv_avoid.datasets import Dataset, collect_on_policy
from ugv_gym.env_config import EnvConfig
from ugv_gym.sensed_expert import candidate_grid_deg

HARD_TURN_DEG = 60.0


def _scaled(observations: np.ndarray) -> np.ndarray:
    """Inputs for the neighbour lookup: distances per 10 cm (capped at the 100 cm domain), bearing per 10 deg."""
    o = observations.astype(float)
    return np.c_[np.minimum(o[:, :5], 100.0) / 10.0, o[:, 5] / 10.0]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--spec", default="fnn", help="the FNN to diagnose (a controller spec, default fnn)")
    parser.add_argument("--fields", type=int, default=150, help="validation fields (default 150)")
    parser.add_argument("--offset", type=int, default=1000, help="first validation seed index (default 1000)")
    parser.add_argument("--scenario", choices=("random", "paper"), default="random", help="random fields or the paper field")
    parser.add_argument("--run", type=Path, help="a train-fnn run directory: also compare with its training rows")
    parser.add_argument("--steps", type=int, default=8, help="steps shown before each collision (default 8)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    model = make_controller(args.spec, None)
    if not hasattr(model, "deflection_deg"):
        parser.error(f"--spec {args.spec}: not an FNN with deflection_deg")
    fields = seeds.take(seeds.VALIDATION, args.fields, args.offset)
    env = EnvConfig(scenario=args.scenario, observation=getattr(model, "observation", "standard"))
    data, outcomes = collect_on_policy(model, fields, env, progress=True, teacher="sensed", score=True)
    print(f"{args.spec} on {args.scenario} seeds.VALIDATION[{args.offset}:{args.offset + args.fields}]: "
          + ", ".join(f"{o} {outcomes.count(o)}" for o in ("success", "collision", "timeout")))
    predicted = model.deflection_deg(data.observations.astype(float))
    grid = candidate_grid_deg(env.max_turn_deg)
    rows = np.arange(len(data))
    nearest = np.clip(np.round((predicted - grid[0]) / (grid[1] - grid[0])).astype(int), 0, len(grid) - 1)
    clear_at = data.candidate_clear[rows, nearest]
    cost_at = data.candidate_costs(1.0, 0.3)[rows, nearest]
    print(f"all {len(data)} rows: FNN's TG touching {np.mean(clear_at == 0):.2%}, clear only without the margin "
          f"{np.mean(clear_at == 1):.2%}, median |FNN - teacher| {np.median(np.abs(predicted - data.labels_deg)):.1f} deg")
    for seed, outcome in zip(fields, outcomes):
        if outcome != "collision":
            continue
        episode = np.flatnonzero(data.seeds == seed)
        print(f"-- seed {seed}: collision after {len(episode)} steps")
        for i in episode[-args.steps:]:
            d = np.round(data.observations[i, :5]).astype(int)
            print(f"  step {data.steps[i]:3d} d={d} theta={data.observations[i, 5]:6.1f} fnn={predicted[i]:6.1f} "
                  f"teacher={data.labels_deg[i]:6.1f} cost@fnn={cost_at[i]:5.2f} m clear={''.join(map(str, data.candidate_clear[i]))}")
    if args.run is not None:
        train = Dataset.concatenate(Dataset.load(p) for p in sorted((args.run / "datasets").glob("round_*.npz")))
        fitted = model.deflection_deg(train.observations.astype(float))
        hard = np.abs(train.labels_deg) >= HARD_TURN_DEG
        print(f"training rows {len(train)}: teacher's hard turns (|TG| >= {HARD_TURN_DEG:.0f}) {hard.mean():.1%}; the FNN on them: "
              f"within 30 deg {np.mean(np.abs(fitted[hard] - train.labels_deg[hard]) < 30):.1%}, "
              f"|TG| < 20 deg {np.mean(np.abs(fitted[hard]) < 20):.1%}")
        from scipy.spatial import cKDTree

        distance, index = cKDTree(_scaled(train.observations)).query(_scaled(data.observations), k=10)
        side = np.sign(np.median(train.labels_deg[index], axis=1))
        hard_here = np.abs(data.labels_deg) >= HARD_TURN_DEG
        truth = np.sign(data.labels_deg[hard_here])
        print(f"validation rows with a hard turn: {hard_here.sum()}; side right: 10 nearest training rows {np.mean(side[hard_here] == truth):.1%}, "
              f"the FNN {np.mean(np.sign(predicted[hard_here]) == truth):.1%}; spread (std) of the neighbours' TG, median "
              f"{np.median(train.labels_deg[index][hard_here].std(axis=1)):.0f} deg; nearest-row distance, median {np.median(distance[hard_here, 0]):.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
