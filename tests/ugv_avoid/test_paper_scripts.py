"""scripts/paper_training.py and scripts/paper_claims.py: their measurements on cases with known answers."""

import json

import numpy as np
import pytest
import torch

from fnn_torch.parameters import FuzzyParameters


def test_the_forward_pass_is_counted_operation_by_operation(load_script):
    counts = load_script("paper_claims").forward_operations()
    # Eq. 11: 160 products of six memberships; Eqs. 12-13: a sum of 160, 160 divisions, a weighted sum of 160.
    assert counts["layer 3 (Eq. 11, 160 products)"] == {"multiplications": 800}
    assert counts["layers 4-5 (Eqs. 12-13)"] == {"additions": 319, "divisions": 160, "multiplications": 160, "comparisons": 1}
    factorised = counts["layers 3-5 factorised (the project's forward)"]
    assert sum(v for k, v in factorised.items() if k != "comparisons") < 800


def test_distances_to_table3_and_the_move_from_table2(load_script):
    training = load_script("paper_training")
    table2 = training.parameter_vector(FuzzyParameters.table2().values)
    table3 = training.parameter_vector(FuzzyParameters.table3().values)
    itself = training.distances(table3, table2, table3)
    assert itself["max_abs_to_table3"] == 0.0 and itself["cosine_with_table3_move"] == pytest.approx(1.0)
    start = training.distances(table2, table2, table3)
    assert start["max_abs_to_table3"] == pytest.approx(0.9)  # sigma1: 80 vs 80.9
    assert start["max_abs_to_table3_without_typos"] == pytest.approx(0.6)  # c61, c62, c65, ...
    assert start["cosine_with_table3_move"] is None  # no move at all
    half_way = training.distances((table2 + table3) / 2, table2, table3)
    assert half_way["rms_to_table3"] == pytest.approx(start["rms_to_table3"] / 2)


@pytest.mark.slow  # 3000 single-sample optimiser steps: about a minute on a loaded 2-core machine
def test_the_online_reading_makes_exactly_3000_single_sample_updates(load_script):
    training = load_script("paper_training")
    rng = np.random.default_rng(0)
    inputs = torch.tensor(np.column_stack([rng.uniform(0, 100, (1200, 5)), rng.uniform(-80, 80, 1200)]))
    targets = torch.zeros(1200, dtype=torch.float64)
    torch.set_num_threads(1)
    _, record = training.train("half_sse_online", inputs, targets, seed=0)
    assert (record["updates"], record["batch_size"], record["samples"]) == (3000, 1, 3000)
    assert record["final_loss"] < record["first_loss"]


def test_a_finished_claims_run_is_reused_only_with_the_same_shipped_models(load_script, tmp_path, monkeypatch):
    claims = load_script("paper_claims")
    model = tmp_path / "fnn.pt"
    model.write_bytes(b"first")
    monkeypatch.setattr(claims, "SHIPPED", {"fnn": model})
    runs = []

    def benchmark(argv):  # writes what a finished run leaves: its summary with the command as the CLI records it, no rows
        out = tmp_path / "runs" / "paper"
        out.mkdir(parents=True, exist_ok=True)
        (out / "summary.json").write_text(json.dumps({"command": " ".join(["ugv-benchmark", *argv])}))
        (out / "results.csv").write_text("controller,seed\n")
        runs.append(argv)
        return 0

    monkeypatch.setattr(claims, "benchmark_main", benchmark)
    monkeypatch.setattr(claims, "load_traces", lambda path: [])
    for _ in range(2):
        claims.run_benchmark("paper", 2, 1, 1, tmp_path / "runs")
    assert len(runs) == 1 and "--force" in runs[0]  # the second call reused the first run
    model.write_bytes(b"retrained")  # same command, another model: rerun
    claims.run_benchmark("paper", 2, 1, 1, tmp_path / "runs")
    assert len(runs) == 2
