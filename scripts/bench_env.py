#!/usr/bin/env python
"""Env throughput in one run: the single env (pymunk) and the native vector env at N = 1 .. 1024, with ideal and
realistic sensors, and the ratio between them; numpy against numba on the vector env's hot kernels; the
random-field reset cost.

    python scripts/bench_env.py [--steps 20000] [--sizes 1,16,64,256,1024] [--scenario paper] [--observation route]
    python scripts/bench_env.py --single-detail      # the single env's overhead over its raw pymunk work

Random actions in [-1, 1] on the paper field (a fixed layout, so a reset costs little; `--scenario random`
adds the random-field generation to every reset). The vector env's figures include its auto-resets, the
single env's exclude them (as before). Targets (2 cores, one process): ideal N = 256 >= 100k steps/s and
>= 25x the single env; realistic N = 256 >= 30k steps/s. The machine's load average is printed with the
figures: on a shared machine compare the ratios of one run. Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import math
import os
import time

import gymnasium as gym
import numpy as np

import ugv_gym  # noqa: F401  (registers the env)
from ugv_gym.world import RAY_FILTER


def single_env_rate(scenario: str, sensors: str, steps: int, seed: int = 0, observation: str = "standard") -> float:
    """Steps/s of `gym.make` inside step() with random actions (resets excluded)."""
    env = gym.make("UGVAvoid-v0", scenario=scenario, sensors=sensors, observation=observation)
    seconds, _ = time_steps(env, steps, seed)
    return steps / seconds


def vector_env_rate(scenario: str, sensors: str, count: int, steps: int, seed: int = 0,
                    observation: str = "standard") -> float:
    """Robot-steps/s of the vector env with random actions (auto-resets included)."""
    env = gym.make_vec("UGVAvoid-v0", num_envs=count, vectorization_mode="vector_entry_point", scenario=scenario,
                       sensors=sensors, observation=observation)
    env.reset(seed=seed)
    calls = max(10, steps // count)
    actions = np.random.default_rng(seed).uniform(-1, 1, (calls + 1, count, 1)).astype(np.float32)
    env.step(actions[0])  # compiled kernels load on the first call
    start = time.perf_counter()
    for action in actions[1:]:
        env.step(action)
    return calls * count / (time.perf_counter() - start)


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


# -- numpy against numba on the hot kernels -----------------------------------------------------------------
def numpy_cast_rays(origins, directions, max_range_m, polygons, normals, sizes, circles):
    """The ray kernel written with numpy: every ray against every edge and circle at once, then masked
    (the same chipmunk rules as `ugv_gym.batch_geometry.cast_rays`, without its early exits)."""
    o = origins[:, :, None, None, :]  # (M, R, 1, 1, 2)
    d = directions[:, :, None, None, :]
    a = polygons[:, None]  # (M, 1, P, V, 2)
    vertex = np.arange(polygons.shape[2])
    following = np.where(vertex[None, None, :] + 1 < sizes[:, :, None], vertex[None, None, :] + 1, 0)  # (M, P, V)
    b = np.take_along_axis(polygons, following[..., None], axis=2)[:, None]
    n = normals[:, None]
    valid_edge = (vertex[None, None, None, :] < sizes[:, None, :, None])
    ahead = ((o - a) * n).sum(-1)
    closing = -(d * n).sum(-1) * max_range_m
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(closing > 0, ahead / closing, 2.0)  # 2: beyond the ray, masked below
    hit = o + d * max_range_m * t[..., None]
    edge = b - a
    position = ((hit - a) * edge).sum(-1)
    ok = valid_edge & (ahead >= 0) & (closing > 0) & (t >= 0) & (t <= 1) & (position >= 0) & (position <= (edge * edge).sum(-1))
    t_poly = np.where(ok, t, np.inf).reshape(t.shape[0], t.shape[1], -1).min(-1)
    rel = origins[:, :, None, :] - circles[:, None, :, :2]  # (M, R, C, 2)
    far = rel + directions[:, :, None, :] * max_range_m
    aa, ab, bb = (rel * rel).sum(-1), (rel * far).sum(-1), (far * far).sum(-1)
    qa, qb = aa - 2 * ab + bb, ab - aa
    radius = circles[:, None, :, 2]
    det = qb * qb - qa * (aa - radius * radius)
    with np.errstate(invalid="ignore", divide="ignore"):
        tc = (-qb - np.sqrt(np.maximum(det, 0.0))) / qa
    tc = np.where((radius >= 0) & (det >= 0) & (tc >= 0) & (tc <= 1), tc, np.inf)
    tc = np.where((radius >= 0) & (aa <= radius * radius), 0.0, tc)
    best = np.minimum(t_poly, tc.min(-1) if tc.shape[-1] else np.inf)
    return np.where(np.isfinite(best), best * max_range_m, max_range_m)


def kernel_comparison(count: int, repeats: int) -> list[tuple[str, float, float, float]]:
    """(kernel, numba us/call, numpy us/call, max difference) on `count` robots of the vector env's scenes."""
    from ugv_gym.batch_geometry import cast_rays

    env = gym.make_vec("UGVAvoid-v0", num_envs=count, vectorization_mode="vector_entry_point", scenario="random",
                       sensors="realistic").unwrapped
    env.reset(seed=0)
    origins, directions = env.sensors.rays(env.poses)
    polygons, normals, sizes, circles, bounds = env.scenes.arrays
    index = np.arange(count)
    distances, hit_normals = np.empty(origins.shape[:2]), np.empty(origins.shape)
    rows = []

    def numba_rays():
        cast_rays(index, origins, directions, 4.0, polygons, normals, sizes, circles, bounds, distances, hit_normals)
        return distances

    for name, compiled, vectorised in [("rays (15 per robot)", numba_rays,
                                        lambda: numpy_cast_rays(origins, directions, 4.0, polygons, normals, sizes, circles))]:
        compiled()
        timings = []
        for function in (compiled, vectorised):
            start = time.perf_counter()
            for _ in range(repeats):
                result = function()
            timings.append((time.perf_counter() - start) / repeats * 1e6)
        rows.append((name, timings[0], timings[1], float(np.abs(numba_rays() - vectorised()).max())))
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=20000, help="robot-steps per row (default 20000)")
    parser.add_argument("--sizes", default="1,16,64,256,1024", help="vector env sizes N (default 1,16,64,256,1024)")
    parser.add_argument("--scenario", default="paper", help="paper (default) or random")
    parser.add_argument("--observation", default="standard",
                        help="the env's observation: standard (default), memory or route (the route planner's bearing)")
    parser.add_argument("--resets", type=int, default=200, help="random-field resets to time (default 200)")
    parser.add_argument("--single-detail", action="store_true",
                        help="instead: the single env's overhead over the raw pymunk work of its steps")
    args = parser.parse_args(argv)
    if args.single_detail:
        return single_detail(args.steps)
    sizes = [int(size) for size in args.sizes.split(",")]
    print(f"UGVAvoid-v0, scenario={args.scenario}, observation={args.observation}, random actions, one process; "
          f"load average before: "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    for sensors in ("ideal", "realistic"):
        single = single_env_rate(args.scenario, sensors, max(2000, args.steps // 4), observation=args.observation)
        print(f"\nsensors={sensors}: single env (gym.make, pymunk) {single:>9,.0f} steps/s")
        print(f"{'N':>6} {'vector env steps/s':>19} {'x single env':>13}")
        for count in sizes:
            rate = vector_env_rate(args.scenario, sensors, count, args.steps, observation=args.observation)
            print(f"{count:>6} {rate:>19,.0f} {rate / single:>13.1f}")
    print("\nhot kernels on 256 robots (random fields): numba vs numpy")
    print(f"{'kernel':<22} {'numba us/call':>14} {'numpy us/call':>14} {'numpy / numba':>14} {'max |diff| [m]':>15}")
    for name, compiled, vectorised, difference in kernel_comparison(256, 50):
        print(f"{name:<22} {compiled:>14.1f} {vectorised:>14.1f} {vectorised / compiled:>14.1f} {difference:>15.2e}")
    env = gym.make_vec("UGVAvoid-v0", num_envs=64, vectorization_mode="vector_entry_point", scenario="random",
                       sensors="ideal").unwrapped
    env.reset(seed=0)
    start = time.perf_counter()
    rounds = max(1, args.resets // 64)
    for r in range(rounds):
        env.reset(seed=1000 + 64 * r)
    print(f"\nrandom-field reset (vector env, field generation + feasibility check + arrays): "
          f"{(time.perf_counter() - start) / (rounds * 64) * 1e3:.2f} ms per robot")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


def single_detail(steps: int) -> int:
    """The single env's steps/s, its overhead over the raw pymunk work, and its random-field reset cost."""
    for sensors in ("ideal", "realistic"):
        print(f"single env, sensors={sensors}, {steps} random-action steps per row, one process")
        print(f"{'scenario':<10} {'steps/s (wrapped)':>18} {'steps/s (unwrapped)':>20} {'raw pymunk us/step':>19} {'env us/step':>12} {'ratio':>6} {'substeps/step':>14}")
        for scenario in ("paper", "random"):
            wrapped = gym.make("UGVAvoid-v0", scenario=scenario, sensors=sensors)
            wrapped_s, _ = time_steps(wrapped, steps, seed=0)
            bare = gym.make("UGVAvoid-v0", scenario=scenario, sensors=sensors).unwrapped
            bare_s, replay = time_steps(bare, steps, seed=0)
            raw_s = raw_pymunk_seconds(replay, bare.sensors.rays_per_step, 4.0)
            substeps = np.mean([r[1] for r in replay])
            print(f"{scenario:<10} {steps / wrapped_s:>18,.0f} {steps / bare_s:>20,.0f} {raw_s / steps * 1e6:>19.1f} "
                  f"{bare_s / steps * 1e6:>12.1f} {bare_s / raw_s:>6.2f} {substeps:>14.2f}")
    env = gym.make("UGVAvoid-v0", scenario="random", sensors="ideal").unwrapped
    start = time.perf_counter()
    for seed in range(300):
        env.reset(seed=seed)
    print(f"random-field reset: {(time.perf_counter() - start) / 300 * 1e3:.2f} ms per reset")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
