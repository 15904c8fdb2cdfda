#!/usr/bin/env python
"""The FNN ablation: what each model and each stage of training adds, on the same held-out fields.

    python scripts/ablation.py [--fields 100] [--run DIR] [--out runs/ablation] [--recipes] [--shipped]

Rows, every one judged on seeds.TEST[0:fields] with realistic sensors (each controller with the observation
it reads: the grown FNN on the route observation or the obstacle memory, the others on the standard one):

- fixed parameters: the fuzzy controller and the paper's FNN with Table 2 and Table 3, the grown FNN at its
  Table 2 start (on the obstacle memory, and on the route observation), the behaviour design (the hand
  design, untrained);
- the stages of one train-fnn run of the default recipe (`--run DIR`, e.g. the shipped model's run; without
  it, a fresh default run is trained into `--out`): after imitation of the sensed-map teacher (round 0),
  after each DAgger round, and the one closed-loop selection kept;
- the teachers: the sensed-map teacher (the ceiling of this sensor suite) and the true-map expert (the upper
  bound);
- `--recipes`: also train the older recipes with train-fnn's default budgets (the paper's procedure,
  Adam, per-rule, DAgger on the true-map expert, the anchored behaviour design);
- `--shipped`: the shipped models (models/fnn, models/fnn_memory, models/fnn_design, models/fnn_paper).

Writes ablation.csv, ablation.md and learning_curve.png (success and collisions vs training stage, on these
fields) to `--out` and prints the table.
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
from ugv_avoid.evaluation import closed_loop, make_env, run_episodes, summarize, wilson_interval
from ugv_avoid.io import atomic_path, write_text
from ugv_avoid.train_fnn import main as train_fnn
from ugv_avoid.train_fnn import new_model, plot_learning_curve

RECIPE_ROWS = [
    ("paper FNN (26), paper procedure: gradient descent, lr 0.001, 3000 epochs", ["preset=paper"]),
    ("paper FNN (26), Adam, plain imitation of the true-map expert", ["preset=adam"]),
    ("per-rule FNN (160 singletons), Adam, plain imitation of the true-map expert", ["preset=adam", "model=paper_per_rule"]),
    ("per-rule FNN (160 singletons), imitation + 2 DAgger rounds on the true-map expert", ["preset=dagger"]),
    ("behaviour design, plain MSE imitation + 3 DAgger rounds on the true-map expert (no anchor, last round kept)",
     ["preset=anchored", "fit.anchor_weight=0", "selection=imitation", "dart_noise_deg=0"]),
    ("behaviour design, anchored imitation + DART + 3 DAgger rounds on the true-map expert, closed-loop selection",
     ["preset=anchored"]),
]
STAGE_NAMES = {"0": "imitation of the sensed-map teacher (round 0)"}


def fixed_rows():
    from fnn_torch import FuzzyController
    from fnn_torch.fnn import FuzzyNeuralNetwork

    return [
        ("fuzzy controller, Table 2, Mamdani centroid", FuzzyController.from_table2()),
        ("paper FNN, Table 2 (untrained)", FuzzyNeuralNetwork.from_table2()),
        ("paper FNN, Table 3 (the paper's trained values)", FuzzyNeuralNetwork.from_table3()),
        ("grown FNN (3 sets, 1215 rules, obstacle memory), Table 2 start (untrained)", new_model("grid", "memory")),
        ("grown FNN (3 sets, 9 bearing sets, 2187 rules, route input), Table 2 start (untrained)",
         new_model("grid", "route", behind_set=True)),
        ("behaviour design (hand-written, untrained)", new_model("behaviour")),
    ]


def train_default(out: Path) -> Path:
    """A fresh train-fnn run of the default recipe (no held-out evaluation of its own); its directory."""
    parent = out / "runs" / "default"
    if train_fnn(["--set", "progress=false", "--set", "test_fields=0", "--out", str(parent)]) != 0:
        raise SystemExit("ablation: train-fnn failed for the default recipe")
    return max((p for p in parent.iterdir() if p.is_dir()), key=lambda p: p.stat().st_mtime)


def stage_models(run: Path):
    """(label, model) for each fitted round of a default-recipe run, then the selected model."""
    rounds = sorted((run / "checkpoints").glob("fitted_round_*.pt"), key=lambda p: int(p.stem.rsplit("_", 1)[1]))
    selected = load_fnn(run / "model.pt")
    for path in rounds:
        index = path.stem.rsplit("_", 1)[1]
        model = selected.restarted()
        model.load_state_dict(torch.load(path, map_location="cpu", weights_only=True)["model_state"])
        yield STAGE_NAMES.get(index, f"after DAgger round {index}"), index, model
    best = selected.recipe.get("selected", {}) or {}
    yield f"closed-loop selection (kept: round {best.get('round', '?')})", "selected", selected


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--fields", type=int, default=100, help="held-out random fields per row (default 100)")
    parser.add_argument("--run", type=Path, default=None, help="a train-fnn run directory of the default recipe whose stages to judge")
    parser.add_argument("--out", default="runs/ablation", help="output directory (default runs/ablation)")
    parser.add_argument("--recipes", action="store_true", help="also train and judge the older recipes")
    parser.add_argument("--shipped", action="store_true", help="also evaluate the shipped models in models/")
    args = parser.parse_args(argv)
    if args.run is not None and not (args.run / "model.pt").is_file():
        parser.error(f"--run {args.run}: not a finished train-fnn run (no model.pt)")
    torch.set_num_threads(1)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    test = seeds.take(seeds.TEST, args.fields)
    env = {"scenario": "random"}
    rows, curve = [], []

    def record(name: str, controller, seconds: float = 0.0, score=None) -> dict:
        score = score or closed_loop(controller, test, env)
        successes = round(score["success_rate"] * args.fields)
        low, high = wilson_interval(successes, args.fields)
        rows.append({"controller": name, "success": score["success_rate"], "success_ci95": f"{low:.0%}-{high:.0%}",
                     "collision": score["collision_rate"], "timeout": score["timeout_rate"], "train_s": round(seconds)})
        print(f"{score['success_rate']:6.0%} {score['collision_rate']:6.0%}  {name}", file=sys.stderr)
        return score

    start = time.perf_counter()
    run = args.run or train_default(out)
    seconds = 0.0 if args.run else time.perf_counter() - start
    observation = load_fnn(run / "model.pt").observation
    for name, controller in fixed_rows():
        score = record(name, controller)
        if getattr(controller, "observation", None) == observation:  # the run's own start: the curve's first point
            curve.append({"round": "table2", **score})
    for name, index, model in stage_models(run):
        score = record(f"grown FNN, {name}", model, seconds if index == "selected" else 0.0)
        curve.append({"round": index if index != "selected" else "selected", **score})
    plot_learning_curve(out / "learning_curve.png", curve)
    for label, spec in (("sensed-map teacher (the ceiling of this sensor suite)", "sensed"), ("true-map expert (upper bound)", "true_map")):
        from ugv_avoid.datasets import make_teacher

        teacher_env = make_env(env)
        record(label, None, score=summarize(run_episodes(teacher_env, make_teacher(spec, teacher_env), test)))
        teacher_env.close()
    if args.recipes:
        for name, overrides in RECIPE_ROWS:
            run_parent = out / "runs" / str(len(rows))
            start = time.perf_counter()
            argv_train = [item for o in overrides for item in ("--set", o)] + ["--set", "progress=false", "--set", "test_fields=0",
                                                                                "--out", str(run_parent)]
            if train_fnn(argv_train) != 0:
                raise SystemExit(f"ablation: train-fnn failed for {name!r}")
            (recipe_run,) = [p for p in run_parent.iterdir() if p.is_dir()]
            record(name, load_fnn(recipe_run / "model.pt"), time.perf_counter() - start)
    if args.shipped:
        for key in ("fnn", "fnn-memory", "fnn-design", "fnn-paper"):
            record(f"shipped {key}", load_fnn(SHIPPED[key]))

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
