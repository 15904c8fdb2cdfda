#!/usr/bin/env python
"""DummyVecEnv vs SubprocVecEnv throughput for PPO's env set-up (random actions, no learning).

    python scripts/bench_vec_env.py [--n-envs 8] [--steps 4000]

Prints environment steps/s (summed over envs) for each; train-ppo's `vec_env` default follows the faster.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ugv_avoid.ppo import make_env


def measure(kind: str, n_envs: int, steps: int, env_overrides: dict) -> float:
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    factories = [lambda i=i: make_env(env_overrides, "standard", i, n_envs) for i in range(n_envs)]
    venv = (DummyVecEnv if kind == "dummy" else SubprocVecEnv)(factories)
    venv.seed(0)
    venv.reset()
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.3, 0.3, (steps, n_envs, 1)).astype(np.float32)
    start = time.perf_counter()
    for action in actions:
        venv.step(action)
    elapsed = time.perf_counter() - start
    venv.close()
    return steps * n_envs / elapsed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--n-envs", type=int, default=8, help="parallel envs (default 8)")
    parser.add_argument("--steps", type=int, default=3000, help="vector steps to time (default 3000)")
    parser.add_argument("--sensors", default=None, help="sensor model override (default: the env default)")
    args = parser.parse_args(argv)
    overrides = {"scenario": "random", **({"sensors": args.sensors} if args.sensors else {})}
    for kind in ("dummy", "subproc"):
        print(f"{kind:<8} {args.n_envs} envs: {measure(kind, args.n_envs, args.steps, overrides):,.0f} env steps/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
