"""Benchmark of fnn_torch: prints the figures asked for in issue 4 (a report, not a timed test).

Figures: batched forward throughput (batch 1, 256, 65536), single-call predict() latency of the FNN
and of the Mamdani controller, forward+backward time per epoch and the total for 3000 full-batch epochs
on 20,000 samples, and the outputs of the plain and factorised forward passes on the same inputs.

Usage:
    python scripts/bench_fnn.py               # the full run (about a minute)
    python scripts/bench_fnn.py --quick       # 300 epochs instead of 3000, fewer repeats
    python scripts/bench_fnn.py --threads 2   # torch intra-op threads (default 1, see below)

Threads: the tensors here are small (26 parameters, at most (32, batch) intermediates), so a second
intra-op thread buys little, and on a 2-core machine where anything else runs it costs several times
over (each operation waits for the descheduled thread). The default is therefore 1 thread; the
training section also times forward + backward with every thread count up to the cores available.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import numpy as np
import torch

from fnn_torch import FuzzyController, FuzzyNeuralNetwork, fit

TARGETS = {
    "batched forward": ">= 1,000,000 samples/s (batch 65536)",
    "FNN predict": "<= 50 us",
    "Mamdani predict": "<= 500 us",
    "3000 epochs on 20,000": "<= 30 s",
}


def random_observations(count: int, seed: int) -> np.ndarray:
    """(count, 6) observations: distances uniform on 0..100 cm, bearing uniform on -80..80 deg."""
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(0.0, 100.0, (count, 5)), rng.uniform(-80.0, 80.0, count)])


def best_of(function, repeats: int, round_s: float = 0.2) -> float:
    """Smallest mean time of one call [s] over ``repeats`` rounds of about ``round_s`` each.

    The minimum is the round least disturbed by other load on the machine.
    """
    start = time.perf_counter()
    function()
    calls = max(1, int(round_s / max(time.perf_counter() - start, 1e-7)))
    rounds = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(calls):
            function()
        rounds.append((time.perf_counter() - start) / calls)
    return min(rounds)


def verdict(ok: bool) -> str:
    return "meets target" if ok else "MISSES target"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads (default 1)")
    parser.add_argument("--epochs", type=int, default=3000, help="full-batch epochs of the training figure")
    parser.add_argument("--samples", type=int, default=20_000, help="training samples")
    parser.add_argument("--quick", action="store_true", help="300 epochs and fewer repeats, for a smoke run")
    args = parser.parse_args(argv)
    if args.threads < 1:
        parser.error("--threads must be >= 1")
    epochs = 300 if args.quick else args.epochs
    repeats = 3 if args.quick else 7
    torch.set_num_threads(args.threads)
    print(f"fnn_torch benchmark: torch {torch.__version__}, numpy {np.__version__}, python {platform.python_version()}, "
          f"{os.cpu_count()} CPUs, torch threads {torch.get_num_threads()}, float32 unless stated")
    print("times are the best of several rounds (least disturbed by other load on the machine)\n")

    model = FuzzyNeuralNetwork.from_table3()
    mamdani = FuzzyController.from_table3()

    print("batched forward (no grad, factorised):")
    throughput = {}
    with torch.no_grad():
        for batch in (1, 256, 65536):
            inputs = torch.from_numpy(random_observations(batch, seed=batch)).float()
            seconds = best_of(lambda: model(inputs), repeats)
            throughput[batch] = batch / seconds
            print(f"  batch {batch:>6}: {throughput[batch]:>13,.0f} samples/s  ({seconds * 1e6:,.1f} us per call)")
    print(f"  -> {verdict(throughput[65536] >= 1e6)} {TARGETS['batched forward']}\n")

    print("single-call predict(obs) latency, obs of shape (6,):")
    observations = list(random_observations(200, seed=1))
    open_field = np.array([100.0, 100.0, 100.0, 100.0, 100.0, 25.0])
    latency = {}
    for name, controller, target in (("FNN predict", model, 50.0), ("Mamdani predict", mamdani, 500.0)):
        per_observation = [best_of(lambda o=o: controller.predict(o), repeats, 0.005) * 1e6 for o in observations]
        open_field_us = best_of(lambda: controller.predict(open_field), repeats) * 1e6
        latency[name] = statistics.median(per_observation)
        print(f"  {name:<16}: median {latency[name]:6.1f} us, worst {max(per_observation):6.1f} us over 200 random "
              f"observations; {open_field_us:6.1f} us all sensors far -> {verdict(latency[name] <= target)} "
              f"{TARGETS[name]}")
    print()

    print(f"training: full batch, {args.samples:,} samples, labels from the Table 3 model, start Table 2:")
    inputs = torch.from_numpy(random_observations(args.samples, seed=2)).float()
    with torch.no_grad():
        targets = model(inputs)
    student = FuzzyNeuralNetwork.from_table2()

    def forward_backward():
        student.zero_grad(set_to_none=True)
        torch.mean(((student(inputs) - targets) / 80.0) ** 2).backward()

    for threads in range(1, len(os.sched_getaffinity(0)) + 1):
        torch.set_num_threads(threads)
        per_epoch = best_of(forward_backward, repeats)
        print(f"  forward+backward with {threads} thread(s): {per_epoch * 1e3:.2f} ms per epoch")
    torch.set_num_threads(args.threads)
    # The paper preset (gradient descent, lr 0.001) with its 0.001 loss stop switched off, so all epochs run.
    fit(FuzzyNeuralNetwork.from_table2(), inputs[:100], targets[:100], preset="paper", epochs=2, target_loss=None,
        progress=False)  # warm-up: the first optimizer pulls in torch._dynamo (~2 s, once per process)
    start = time.perf_counter()
    result = fit(student, inputs, targets, preset="paper", epochs=epochs, target_loss=None, progress=False)
    total = time.perf_counter() - start
    scaled = total * 3000 / epochs
    print(f"  fit(preset='paper', target_loss=None): {epochs} epochs in {total:.1f} s ({total / epochs * 1e3:.2f} ms "
          f"per epoch incl. optimizer step); loss {result.history['train_loss'][0]:.2e} -> "
          f"{result.history['train_loss'][-1]:.2e}")
    print(f"  -> 3000 epochs {'measured' if epochs == 3000 else 'extrapolated'}: {scaled:.1f} s, "
          f"{verdict(scaled <= 30.0)} {TARGETS['3000 epochs on 20,000']}\n")

    print("plain (160 gathered products) vs factorised forward, same inputs:")
    probe = torch.tensor([[35.0, 80.0, 52.0, 100.0, 18.0, -27.0]])
    with torch.no_grad():
        print(f"  input {probe[0].tolist()}: plain {model.forward_plain(probe).item():.6f} deg, "
              f"factorised {model(probe).item():.6f} deg")
        batch = torch.from_numpy(random_observations(65536, seed=3))
        double = FuzzyNeuralNetwork.from_table3(dtype=torch.float64)
        difference = (double.forward_plain(batch) - double(batch)).abs().max().item()
        print(f"  65536 random inputs, float64: max |plain - factorised| = {difference:.1e} deg")
        batch = batch.float()
        plain_s = best_of(lambda: model.forward_plain(batch), repeats)
        factorised_s = best_of(lambda: model(batch), repeats)
        print(f"  batch 65536, float32: plain {plain_s * 1e3:.1f} ms, factorised {factorised_s * 1e3:.1f} ms "
              f"({plain_s / factorised_s:.1f}x)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
