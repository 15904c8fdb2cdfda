#!/usr/bin/env python
"""Cost of the obstacle memory and of the route input: the realistic env step with `observation="memory"` and
`observation="route"` against the standard one.

    python scripts/bench_memory.py [--steps 3000] [--rounds 5]
    python scripts/bench_memory.py --profile 20


Both envs step the same random actions on random fields; the two are timed in alternating blocks (so load
from other processes falls on both alike) and the ratio of the medians is printed (target <= 1.5). The
memory's own call (`ObstacleMemory.observe`, n = 1) is timed alone as well. The route (a Dijkstra replan
whenever a new hit changes a cell the route crosses) has no target; its ratio is printed for the record.

`--profile N` instead runs the two users of `ugv_gym.sensed_route` on the first N validation fields (the
shipped `fnn` on `observation="route"`, and the sensed-map teacher `expert-sensed`) and prints the wall time
per step of the route's parts (the map update, the cell costs, Dijkstra, the route and pursuit point), timed
around each call without a profiler, so the figures are the real ones. The route observation runs all of them
inside one compiled call per env step (`ugv_gym.route_batch`), which is timed whole.
"""

from __future__ import annotations

import argparse
import collections
import statistics
import time

import numpy as np

from ugv_avoid.evaluation import make_env
from ugv_gym.geometry import RobotBody
from ugv_gym.obstacle_memory import ObstacleMemory
from ugv_gym.sensed_map import SensedMap
from ugv_gym.route_batch import RouteBatch
from ugv_gym.sensed_route import SensedRoute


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


def profile_route(fields: int) -> None:
    """Print the wall time per step [us] of each part of the route planner, for the route observation (driven by
    the shipped fnn) and for the sensed-map teacher, over the first `fields` validation fields."""
    import torch

    from ugv_avoid import seeds
    from ugv_avoid.controllers import make_controller
    from ugv_avoid.evaluation import run_episode

    torch.set_num_threads(1)
    parts = {"whole step, one kernel (RouteBatch.step_bearings)": (RouteBatch, "step_bearings"),
             "map update (SensedMap.add_readings)": (SensedMap, "add_readings"),
             "cell costs (SensedRoute.cell_costs)": (SensedRoute, "cell_costs"),
             "Dijkstra (SensedRoute._replan)": (SensedRoute, "_replan"),
             "route, incl. costs and Dijkstra": (SensedRoute, "route"),
             "pursuit bearing, incl. the route": (SensedRoute, "pursuit_bearing_deg")}
    seconds, calls = collections.Counter(), collections.Counter()

    def timed(label, method):
        def call(*args, **kwargs):
            start = time.perf_counter()
            try:
                return method(*args, **kwargs)
            finally:
                seconds[label] += time.perf_counter() - start
                calls[label] += 1
        return call

    originals = {label: getattr(cls, name) for label, (cls, name) in parts.items()}
    for label, (cls, name) in parts.items():
        setattr(cls, name, timed(label, originals[label]))
    try:
        users = {"route observation (fnn)": ({"observation": "route"}, "fnn"),
                 "sensed-map teacher (expert-sensed)": ({"goal_mode": "point"}, "expert-sensed")}
        field_seeds = seeds.take(seeds.VALIDATION, fields)
        for title, (settings, spec) in users.items():
            env = make_env({"scenario": "random", "sensors": "realistic", **settings})
            controller = make_controller(spec, env)
            run_episode(env, controller, seed=field_seeds[0])  # compiles the numba kernels
            seconds.clear()
            calls.clear()
            start, steps = time.perf_counter(), 0
            for seed in field_seeds:
                steps += run_episode(env, controller, seed=seed).steps
            total = time.perf_counter() - start
            print(f"{title}: {fields} validation fields, {steps} steps, {total / steps * 1e6:.0f} us per env step + decision")
            for label in parts:
                if calls[label]:
                    print(f"  {label:40s} {seconds[label] / steps * 1e6:6.0f} us/step  "
                          f"({calls[label]} calls, {seconds[label] / calls[label] * 1e6:.0f} us each)")
    finally:
        for label, (cls, name) in parts.items():
            setattr(cls, name, originals[label])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=3000, help="steps per block (default 3000)")
    parser.add_argument("--rounds", type=int, default=5, help="alternating blocks per env (default 5)")
    parser.add_argument("--profile", type=int, metavar="N", default=0,
                        help="instead: time the route planner's parts over the first N validation fields")
    args = parser.parse_args(argv)
    if args.profile:
        profile_route(args.profile)
        return 0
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
