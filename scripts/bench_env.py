#!/usr/bin/env python
"""Env throughput: steps/s with random actions, random-field reset cost, and the env's overhead over the raw
pymunk work each step performs (its sub-steps, contact queries and ray casts replayed on the same space).

    python scripts/bench_env.py [--steps 20000] [--sensors ideal]

Targets (one core): env step <= 2x its raw pymunk work, >= 10,000 steps/s with ideal sensors, random reset
< 5 ms. Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import math
import time

import gymnasium as gym
import numpy as np

import ugv_gym  # noqa: F401  (registers the env)
from ugv_gym.world import RAY_FILTER


def time_steps(env, steps: int, seed: int) -> tuple[float, list]:
    """Seconds spent inside step() for `steps` random actions (resets excluded), and per-step replay data."""
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1, 1, (steps, 1)).astype(np.float32)
    env.reset(seed=seed)
    inner = env.unwrapped
    spent = 0.0
    replay = []
    for action in actions:
        world = inner.world
        start = time.perf_counter()
        _, _, terminated, truncated, info = env.step(action)
        spent += time.perf_counter() - start
        replay.append((world, info["substeps"], float(action[0])))
        if terminated or truncated:
            env.reset()
    return spent, replay


def raw_pymunk_seconds(replay, rays_per_step: int, max_range_m: float) -> float:
    """Replay each step's pymunk work alone: the same number of space steps and shape queries, and the same
    number of segment queries, on the same space."""
    spent = 0.0
    for world, substeps, _ in replay:
        space, shape = world.space, world.robot_shape
        x, y = world.robot.position
        start = time.perf_counter()
        for _ in range(substeps):
            space.step(0.001)
            space.shape_query(shape)
        for k in range(rays_per_step):
            angle = k * 2 * math.pi / rays_per_step
            space.segment_query_first((x, y), (x + max_range_m * math.cos(angle), y + max_range_m * math.sin(angle)), 0.0, RAY_FILTER)
        spent += time.perf_counter() - start
    return spent


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=20000, help="random-action steps per scenario (default 20000)")
    parser.add_argument("--resets", type=int, default=300, help="random-field resets to time (default 300)")
    parser.add_argument("--sensors", default="ideal", help="sensor model to benchmark (default ideal)")
    args = parser.parse_args(argv)

    print(f"UGVAvoid-v0 benchmark, sensors={args.sensors}, {args.steps} random-action steps per row, one process")
    print(f"{'scenario':<10} {'steps/s (wrapped)':>18} {'steps/s (unwrapped)':>20} {'raw pymunk us/step':>19} {'env us/step':>12} {'ratio':>6} {'substeps/step':>14}")
    for scenario in ("paper", "random"):
        wrapped = gym.make("UGVAvoid-v0", scenario=scenario, sensors=args.sensors)
        wrapped_s, _ = time_steps(wrapped, args.steps, seed=0)
        bare = gym.make("UGVAvoid-v0", scenario=scenario, sensors=args.sensors).unwrapped
        bare_s, replay = time_steps(bare, args.steps, seed=0)
        rays = bare.sensors.rays_per_step if hasattr(bare.sensors, "rays_per_step") else 5
        raw_s = raw_pymunk_seconds(replay, rays, 4.0)
        substeps = np.mean([r[1] for r in replay])
        print(f"{scenario:<10} {args.steps / wrapped_s:>18,.0f} {args.steps / bare_s:>20,.0f} {raw_s / args.steps * 1e6:>19.1f} "
              f"{bare_s / args.steps * 1e6:>12.1f} {bare_s / raw_s:>6.2f} {substeps:>14.2f}")

    env = gym.make("UGVAvoid-v0", scenario="random", sensors=args.sensors).unwrapped
    from ugv_gym.scenarios import random_layout

    start = time.perf_counter()
    for seed in range(args.resets):
        random_layout(np.random.default_rng(seed), env.config.random_field, env.body)
    generate = (time.perf_counter() - start) / args.resets
    start = time.perf_counter()
    for seed in range(args.resets):
        env.reset(seed=seed)
    full = (time.perf_counter() - start) / args.resets
    print(f"random-field reset: {full * 1e3:.2f} ms per reset, of which field generation + feasibility check {generate * 1e3:.2f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
