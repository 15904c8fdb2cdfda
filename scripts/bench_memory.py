#!/usr/bin/env python
"""Cost of the obstacle memory and of the route input: the realistic env step with `observation="memory"` and
`observation="route"` against the standard one.

    python scripts/bench_memory.py [--steps 3000] [--rounds 5]

Both envs step the same random actions on random fields; the two are timed in alternating blocks (so load
from other processes falls on both alike) and the ratio of the medians is printed (target <= 1.5). The
memory's own call (`ObstacleMemory.observe`, n = 1) is timed alone as well. The route (a Dijkstra replan
whenever a new hit changes a cell the route crosses) has no target; its ratio is printed for the record.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from ugv_avoid.evaluation import make_env
from ugv_gym.geometry import RobotBody
from ugv_gym.obstacle_memory import ObstacleMemory


def time_steps(env, steps: int, seed: int) -> float:
    """Mean wall time of one env step [us] over `steps` random-action steps (resets not counted)."""
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    total = 0.0
    for _ in range(steps):
        action = rng.uniform(-0.4, 0.4, 1).astype(np.float32)
        start = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        total += time.perf_counter() - start
        if terminated or truncated:
            env.reset()
    return total / steps * 1e6


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=3000, help="steps per block (default 3000)")
    parser.add_argument("--rounds", type=int, default=5, help="alternating blocks per env (default 5)")
    args = parser.parse_args(argv)
    envs = {mode: make_env({"scenario": "random", "sensors": "realistic", "observation": mode}) for mode in ("standard", "memory", "route")}
    times = {mode: [] for mode in envs}
    for block in range(args.rounds):
        for mode, env in envs.items():
            times[mode].append(time_steps(env, args.steps, seed=block))
    standard, memory = statistics.median(times["standard"]), statistics.median(times["memory"])
    print(f"realistic step, standard observation: {standard:.0f} us (median of {args.rounds} blocks of {args.steps})")
    print(f"realistic step, memory observation:   {memory:.0f} us")
    print(f"ratio memory / standard: {memory / standard:.2f} (target <= 1.5)")
    route = statistics.median(times["route"])
    print(f"realistic step, route observation:    {route:.0f} us (ratio to standard {route / standard:.2f})")
    alone = ObstacleMemory(RobotBody())
    alone.reset(slice(None), np.array([[1.0, 1.0]]), np.array([0.0]))
    rng = np.random.default_rng(0)
    distances, compass = rng.uniform(5, 150, (args.steps, 1, 5)), rng.uniform(-3, 3, (args.steps, 1))
    start = time.perf_counter()
    for k in range(args.steps):
        alone.observe(distances[k], None, compass[k], np.array([0.05]))
    print(f"ObstacleMemory.observe alone (n = 1, {alone.capacity} slots): {(time.perf_counter() - start) / args.steps * 1e6:.0f} us")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
