#!/usr/bin/env python
"""train-ppo's env in one run: the SB3 vector env of N robots on the training fields in one process, and split
over 2 .. K processes (`ugv_avoid.sharded_vec_env.ShardedVecEnv`, train-ppo's `vec_env_workers`), with the
ratio to one process.

    python scripts/bench_train_env.py [--robots 256] [--steps 300] [--shards 1,2,3] [--observation route]

Random actions in [-1, 1], the same for every row; fresh training fields (each robot's schedule from its
first field, so the field draws and geodesic grids of the resets are included, as in a run's first pass over
its fields). Each row runs in a fresh process, so that none reuses the fields another drew and planned (each
process keeps them: `ugv_gym.scenarios.seeded_random_layout`, `ugv_gym.geodesic.geodesic_field`). Every row's
observations, rewards and dones are checked equal to the first row's (the shards give the same rollouts bit
for bit). The machine's load average is printed with the figures: on a
shared machine compare the ratios of one run. Prints figures; asserts nothing else.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from ugv_avoid.sb3_vec_env import training_vec_env


def rollout(shards: int, robots: int, actions: np.ndarray, env: dict) -> tuple[float, list[np.ndarray]]:
    """Seconds inside step() over `actions` (the first step excluded: numba's caches load), and each step's
    observations, rewards and dones."""
    vec = training_vec_env(env, "standard", robots, 0, 4096, workers=shards)
    try:
        vec.reset()
        vec.step(actions[0])
        outputs, start = [], time.perf_counter()
        for action in actions[1:]:
            observations, rewards, dones, _ = vec.step(action)
            outputs += [observations, rewards, dones]
        return time.perf_counter() - start, outputs
    finally:
        vec.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--robots", type=int, default=256, help="robots N (train-ppo's n_envs; default 256)")
    parser.add_argument("--steps", type=int, default=300, help="steps of all robots per row (default 300)")
    parser.add_argument("--shards", default="1,2,3", help="process counts to time, comma list (default 1,2,3)")
    parser.add_argument("--observation", default="route", help="the env observation: route (default), memory or standard")
    args = parser.parse_args(argv)
    env = {"scenario": "random", "observation": args.observation}
    actions = np.random.default_rng(0).uniform(-1, 1, (args.steps + 1, args.robots, 1)).astype(np.float32)
    print(f"train-ppo's env, {args.robots} robots, observation {args.observation}, {args.steps} steps "
          f"(load average before: {os.getloadavg()[0]:.2f})")
    print("| processes | robot-steps/s | x one process | same rollout |")
    print("|---|---|---|---|")
    reference, base = None, None
    for shards in (int(s) for s in args.shards.split(",")):
        with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as fresh:
            seconds, outputs = fresh.submit(rollout, shards, args.robots, actions, env).result()
        rate = args.steps * args.robots / seconds
        reference = reference if reference is not None else outputs
        base = base or rate
        same = all(np.array_equal(a, b) for a, b in zip(reference, outputs))
        print(f"| {shards} | {rate:,.0f} | {rate / base:.2f} | {'yes' if same else 'NO'} |")
    print(f"(load average after: {os.getloadavg()[0]:.2f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
