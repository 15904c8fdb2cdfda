#!/usr/bin/env python
"""The FNN ablation: each model and each training change, success / collision on the same held-out fields.

    python scripts/ablation.py [--fields 100] [--out runs/ablation] [--shipped]

Rows without training use fixed parameters (Table 2, Table 3, the behaviour design); the trained rows run
train-fnn with small budgets (its default field counts) and the recipe named in the row; `--shipped` adds
the shipped models (models/fnn_paper, models/fnn). Every row is judged on seeds.TEST[0:fields] with the
default env (realistic sensors). Writes ablation.csv and ablation.md and prints the table.
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from pathlib import Path

import torch

from ugv_avoid import seeds
from ugv_avoid.controllers import SHIPPED, load_fnn
from ugv_avoid.evaluation import closed_loop, wilson_interval
from ugv_avoid.io import atomic_path, write_text
from ugv_avoid.train_fnn import new_model
from ugv_avoid.train_fnn import main as train_fnn

TRAINED_ROWS = [
    ("paper FNN (26), paper procedure: gradient descent, lr 0.001, 3000 epochs", ["preset=paper"]),
    ("paper FNN (26), Adam, plain imitation", ["preset=adam"]),
    ("per-rule FNN (160 singletons), Adam, plain imitation", ["preset=adam", "model=paper_per_rule"]),
    ("per-rule FNN (160 singletons), plain imitation + 2 DAgger rounds", ["preset=dagger"]),
    ("behaviour FNN, plain MSE imitation + 3 DAgger rounds (no anchor, last round kept)",
     ["preset=anchored", "fit.anchor_weight=0", "selection=imitation", "dart_noise_deg=0"]),
    ("behaviour FNN, anchored imitation + DART + 3 DAgger rounds, closed-loop selection (train-fnn default)", ["preset=anchored"]),
]


def fixed_rows():
    from fnn_torch import FuzzyController
    from fnn_torch.fnn import FuzzyNeuralNetwork

    return [
        ("fuzzy controller, Table 2, Mamdani centroid", FuzzyController.from_table2()),
        ("paper FNN, Table 2 (untrained)", FuzzyNeuralNetwork.from_table2()),
        ("paper FNN, Table 3 (the paper's trained values)", FuzzyNeuralNetwork.from_table3()),
        ("behaviour FNN, written design (untrained)", new_model("behaviour")),
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--fields", type=int, default=100, help="held-out random fields per row (default 100)")
    parser.add_argument("--out", default="runs/ablation", help="output directory (default runs/ablation)")
    parser.add_argument("--shipped", action="store_true", help="also evaluate the shipped models in models/")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    test = seeds.take(seeds.TEST, args.fields)
    env = {"scenario": "random"}
    rows = []

    def record(name: str, controller, seconds: float = 0.0) -> None:
        score = closed_loop(controller, test, env)
        successes = round(score["success_rate"] * args.fields)
        low, high = wilson_interval(successes, args.fields)
        rows.append({"controller": name, "success": score["success_rate"], "success_ci95": f"{low:.0%}-{high:.0%}",
                     "collision": score["collision_rate"], "timeout": score["timeout_rate"], "train_s": round(seconds)})
        print(f"{score['success_rate']:6.0%} {score['collision_rate']:6.0%}  {name}", file=sys.stderr)

    for name, controller in fixed_rows():
        record(name, controller)
    for name, overrides in TRAINED_ROWS:
        run_parent = out / "runs" / str(len(rows))
        start = time.perf_counter()
        argv_train = [item for o in overrides for item in ("--set", o)] + ["--set", "progress=false", "--out", str(run_parent)]
        if train_fnn(argv_train) != 0:
            raise SystemExit(f"ablation: train-fnn failed for {name!r}")
        (run,) = [p for p in run_parent.iterdir() if p.is_dir()]
        record(name, load_fnn(run / "model.pt"), time.perf_counter() - start)
    if args.shipped:
        for key, label in (("fnn-paper", "shipped fnn-paper"), ("fnn", "shipped fnn (behaviour FNN, configs/train_fnn_shipped.yaml)")):
            record(label, load_fnn(SHIPPED[key]))

    with atomic_path(out / "ablation.csv") as tmp, open(tmp, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    lines = [f"Success / collision / timeout on the same {args.fields} held-out random fields (seeds.TEST), realistic sensors:", "",
             "| controller | success (95% CI) | collision | timeout | training time [s] |", "|---|---|---|---|---|"]
    for row in rows:
        lines.append(f"| {row['controller']} | {row['success']:.0%} ({row['success_ci95']}) | {row['collision']:.0%} | "
                     f"{row['timeout']:.0%} | {row['train_s'] or ''} |")
    table = "\n".join(lines) + "\n"
    write_text(out / "ablation.md", table)
    print(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
