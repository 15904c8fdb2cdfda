#!/usr/bin/env python
"""The paper's training procedure under each reading of its undefined error, against its Table 3.

    python scripts/paper_training.py [--fields 20] [--eval-fields 30] [--out docs]

Section 4 trains the 26 parameters by gradient descent (Eqs. 14-16) with "the learning rate 0.001, and the
allowable error 0.001 ... When the error is less than 0.001 or the number of training times is greater
than 3000 times, the training stops", on expert paths, and reports the result as Table 3. The error E is
never defined, and what it is decides how far 3000 steps of 0.001 move anything. Each reading here starts
from Table 2 and runs that procedure (`fnn_torch.training`, `loss=`):

| reading | E | updates |
|---|---|---|
| normalised | MSE of TG / 80 (the project's default scale) | 3000 full-batch epochs |
| degrees | MSE in deg^2 | 3000 full-batch epochs |
| half_sse | 1/2 sum of squared errors over all samples [deg^2] | 3000 full-batch epochs |
| half_sse_online | 1/2 squared error of one sample (classical online backpropagation) | 3000 single-sample updates ("3000 training times"), shuffled passes over the data |
| rms | RMS error in degrees (an "allowable error" in the output's unit) | 3000 full-batch epochs |
| mae | mean absolute error in degrees | 3000 full-batch epochs |

Data: the planning expert on `--fields` random fields from seeds.TRAIN under the paper's conditions
(`configs/env/paper_conditions.yaml`: circle body, calculated distances). For every reading the script
reports the trained parameters' distance to Table 3 (largest and RMS difference over the 26 numbers, and
over 24 without sigma1 and sigma5, whose Table 3 values 80.9 and 80.5 break the pattern of their
neighbours, 80.19-80.20, and look like typos), how far training moved them from Table 2, the cosine
between that move and Table 3's, and closed-loop success with 95% Wilson intervals on `--eval-fields`
paper-random fields from seeds.VALIDATION under the paper's conditions and the realistic ones (the default
env). Table 2 and Table 3 themselves are evaluated the same way.

Writes `paper_training.md`, `paper_training.json` and `figures/paper_training_parameters.png` under
`--out` (default docs/) and prints the table. About 3 minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch

from fnn_torch.parameters import PARAMETER_NAMES, FuzzyParameters
from ugv_avoid import seeds
from ugv_avoid.datasets import collect_expert
from ugv_avoid.evaluation import make_env, run_episodes, wilson_interval
from ugv_avoid.io import write_bytes, write_json, write_text
from ugv_common.config import to_dict
from ugv_gym.env import load_env_config

def _conditions(preset: str | None) -> dict:
    """Every env setting of a preset except the scenario, which each use chooses."""
    settings = to_dict(load_env_config(preset))
    settings.pop("scenario")
    return settings


CONDITIONS = {"paper": _conditions("paper_conditions"), "realistic": _conditions(None)}
#: name -> (loss, batch size (None = full batch), epochs, samples used (None = all)).
READINGS = {
    "normalised": ("normalised", None, 3000, None),
    "degrees": ("degrees", None, 3000, None),
    "half_sse": ("half_sse", None, 3000, None),
    "half_sse_online": ("half_sse", 1, 1, 3000),
    "rms": ("rms", None, 3000, None),
    "mae": ("mae", None, 3000, None),
}
SUSPECTED_TYPOS = ("sigma1", "sigma5")


def parameter_vector(values) -> np.ndarray:
    return np.array([values[name] for name in PARAMETER_NAMES], dtype=np.float64)


def distances(trained: np.ndarray, table2: np.ndarray, table3: np.ndarray) -> dict[str, float]:
    """Distance to Table 3 and movement from Table 2 of one parameter vector (26,)."""
    keep = np.array([name not in SUSPECTED_TYPOS for name in PARAMETER_NAMES])
    to_table3 = trained - table3
    moved, table3_moved = trained - table2, table3 - table2
    norm = np.linalg.norm(moved) * np.linalg.norm(table3_moved)
    return {
        "max_abs_to_table3": float(np.max(np.abs(to_table3))),
        "rms_to_table3": float(np.sqrt(np.mean(to_table3**2))),
        "max_abs_to_table3_without_typos": float(np.max(np.abs(to_table3[keep]))),
        "rms_to_table3_without_typos": float(np.sqrt(np.mean(to_table3[keep] ** 2))),
        "max_abs_moved_from_table2": float(np.max(np.abs(moved))),
        "cosine_with_table3_move": float(moved @ table3_moved / norm) if norm > 0 else None,  # None: no move
    }


def train(reading: str, inputs: torch.Tensor, targets: torch.Tensor, seed: int) -> tuple[np.ndarray, dict]:
    """The paper's procedure (preset "paper": gradient descent, lr 0.001, stop at 0.001) under one reading."""
    from fnn_torch.fnn import FuzzyNeuralNetwork
    from fnn_torch.training import fit, loss_fn

    loss, batch_size, epochs, samples = READINGS[reading]
    if samples is not None:
        # Exactly `samples` single-sample updates: shuffled passes over the data, cut at that count.
        generator = torch.Generator().manual_seed(seed)
        passes = -(-samples // len(inputs))
        chosen = torch.cat([torch.randperm(len(inputs), generator=generator) for _ in range(passes)])[:samples]
        inputs, targets = inputs[chosen], targets[chosen]
    model = FuzzyNeuralNetwork.from_table2(dtype=torch.float64)

    def error() -> float:  # E over every sample used, in the reading's units (for online: 1/2 the sum)
        with torch.no_grad():
            return loss_fn(model(inputs), targets, loss).item()

    before, started = error(), time.perf_counter()
    result = fit(model, inputs, targets, preset="paper", seed=seed, loss=loss, batch_size=batch_size, epochs=epochs,
                 progress=False)
    record = {"loss": loss, "batch_size": batch_size or len(inputs), "epochs": result.state.epoch,
              "updates": result.state.epoch * math.ceil(len(inputs) / (batch_size or len(inputs))),
              "samples": len(inputs), "stop_reason": result.stop_reason, "first_loss": before,
              "final_loss": error(), "seconds": time.perf_counter() - started}
    return parameter_vector(model.parameter_values()), record


def closed_loop_row(vector: np.ndarray, field_seeds: list[int]) -> dict[str, dict]:
    """Success / collision with 95% Wilson intervals of the FNN with these parameters, per condition."""
    from fnn_torch.fnn import FuzzyNeuralNetwork

    try:
        parameters = FuzzyParameters(dict(zip(PARAMETER_NAMES, vector.tolist())))
    except ValueError:  # training diverged: a non-finite value or a width <= 0 drives nothing
        return {}
    model = FuzzyNeuralNetwork(parameters)
    row = {}
    for condition, overrides in CONDITIONS.items():
        env = make_env({**overrides, "scenario": "paper-random"})
        results = run_episodes(env, model, field_seeds)
        env.close()
        wins = sum(r.outcome == "success" for r in results)
        collisions = sum(r.outcome == "collision" for r in results)
        row[condition] = {"episodes": len(results), "success_rate": wins / len(results),
                          "success_ci95": list(wilson_interval(wins, len(results))),
                          "collision_rate": collisions / len(results)}
    return row


def parameter_figure(table2: np.ndarray, table3: np.ndarray, trained: dict[str, np.ndarray]) -> bytes:
    """Move from Table 2 of every parameter: Table 3's against each reading's (symmetric log scale)."""
    import io

    from matplotlib.figure import Figure

    figure = Figure(figsize=(11, 4.2), dpi=110, layout="constrained")
    axes = figure.subplots()
    x = np.arange(len(PARAMETER_NAMES))
    axes.plot(x, table3 - table2, "ks", markersize=7, label="Table 3 (the paper)", zorder=5)
    for k, (name, vector) in enumerate(trained.items()):
        if np.all(np.isfinite(vector)):
            axes.plot(x + 0.1 * (k - (len(trained) - 1) / 2), vector - table2, "o", markersize=4, label=name)
    axes.set_yscale("symlog", linthresh=0.01)
    axes.set_xticks(x, PARAMETER_NAMES, rotation=90)
    axes.axhline(0.0, color="0.5", linewidth=0.8)
    axes.set_ylabel("trained - Table 2 (symlog)")
    axes.set_title("The paper's procedure from Table 2 under each reading of its error, against Table 3")
    axes.legend(ncols=4, fontsize=8, loc="upper left")
    axes.grid(alpha=0.3)
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png")
    return buffer.getvalue()


def _percent(row: dict, condition: str) -> str:
    if condition not in row:
        return "-"
    cell = row[condition]
    low, high = cell["success_ci95"]
    return f"{100 * cell['success_rate']:.0f}% [{100 * low:.0f}-{100 * high:.0f}]"


def _cosine(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}"


def markdown(report: dict) -> str:
    lines = [
        "# The paper's training under each reading of its error",
        "",
        f"Command: `{report['command']}`  ",
        f"Expert data: {report['data']['samples']} samples from {report['data']['fields']} random fields "
        f"(seeds.TRAIN) under the paper's conditions. Closed loop: {report['eval_fields']} paper-random fields "
        "from seeds.VALIDATION, success with 95% Wilson intervals.",
        "",
        "| reading | updates | stop | E before -> after | max / RMS to Table 3 | the same without sigma1, sigma5 "
        "| largest move from Table 2 | cosine with Table 3's move | success, paper conditions | success, realistic |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, row in report["rows"].items():
        d = row["distance"]
        training = row.get("training")
        if training:
            head = (f"| {name} | {training['updates']} | {training['stop_reason']} "
                    f"| {training['first_loss']:.4g} -> {training['final_loss']:.4g} ")
        else:
            head = f"| {name} | - | - | - "
        lines.append(head + f"| {d['max_abs_to_table3']:.3g} / {d['rms_to_table3']:.3g} "
                     f"| {d['max_abs_to_table3_without_typos']:.3g} / {d['rms_to_table3_without_typos']:.3g} "
                     f"| {d['max_abs_moved_from_table2']:.3g} | {_cosine(d['cosine_with_table3_move'])} "
                     f"| {_percent(row['closed_loop'], 'paper')} | {_percent(row['closed_loop'], 'realistic')} |")
    lines += ["", f"Nearest to Table 3 (RMS over the 24 parameters without the suspected typos): **{report['nearest']}**.",
              "", "![parameter moves](figures/paper_training_parameters.png)", ""]
    return "\n".join(lines)


def run(fields: int, eval_fields: int, seed: int = 0, progress: bool = True) -> dict:
    """The whole study; returns the report (see `markdown`)."""
    data = collect_expert(seeds.take(seeds.TRAIN, fields), CONDITIONS["paper"], progress=progress)
    inputs = torch.as_tensor(data.inputs())
    targets = torch.as_tensor(data.labels_deg.astype(np.float64))
    table2 = parameter_vector(FuzzyParameters.table2().values)
    table3 = parameter_vector(FuzzyParameters.table3().values)
    evaluation_seeds = seeds.take(seeds.VALIDATION, eval_fields)
    rows: dict[str, dict] = {}
    for name, vector in (("Table 2 (the start)", table2), ("Table 3 (the paper's result)", table3)):
        rows[name] = {"distance": distances(vector, table2, table3), "closed_loop": closed_loop_row(vector, evaluation_seeds)}
    trained = {}
    for reading in READINGS:
        print(f"paper_training: {reading} ...", file=sys.stderr)
        vector, record = train(reading, inputs, targets, seed)
        trained[reading] = vector
        rows[reading] = {"training": record, "parameters": dict(zip(PARAMETER_NAMES, vector.tolist())),
                         "distance": distances(vector, table2, table3), "closed_loop": closed_loop_row(vector, evaluation_seeds)}
    finite = [r for r in READINGS if math.isfinite(rows[r]["distance"]["rms_to_table3_without_typos"])]
    nearest = min(finite, key=lambda r: rows[r]["distance"]["rms_to_table3_without_typos"]) if finite else "none (all diverged)"
    return {"data": {"fields": fields, "samples": len(data)}, "eval_fields": eval_fields, "rows": rows,
            "nearest": nearest, "figure": parameter_figure(table2, table3, trained)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--fields", type=int, default=20, help="expert fields from seeds.TRAIN (default 20)")
    parser.add_argument("--eval-fields", type=int, default=30, help="paper-random fields from seeds.VALIDATION (default 30)")
    parser.add_argument("--seed", type=int, default=0, help="seeds the online reading's sample choice and order (default 0)")
    parser.add_argument("--out", default="docs", help="output directory (default docs/)")
    args = parser.parse_args(argv)
    if args.fields < 1 or args.eval_fields < 1:
        parser.error("--fields and --eval-fields must be >= 1")
    torch.set_num_threads(1)
    out = Path(args.out)
    report = run(args.fields, args.eval_fields, args.seed)
    report["command"] = " ".join(["python scripts/paper_training.py", *(sys.argv[1:] if argv is None else argv)])
    write_bytes(out / "figures" / "paper_training_parameters.png", report.pop("figure"))
    write_json(out / "paper_training.json", report)
    text = markdown(report)
    write_text(out / "paper_training.md", text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
