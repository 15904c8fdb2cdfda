"""Layouts and rollouts used by several env tests."""

from __future__ import annotations

import numpy as np


def empty_layout(width: float = 5.0, height: float = 5.0, start=(1.0, 1.0, 0.0), goal=(4.5, 4.5), obstacles=()) -> dict:
    """A layout mapping with the given start (x, y, heading_deg), goal and obstacles."""
    return {
        "field": {"width": width, "height": height},
        "start": {"x": start[0], "y": start[1], "heading_deg": start[2]},
        "goal": {"x": goal[0], "y": goal[1]},
        "obstacles": list(obstacles),
    }


def rollout(env, seed: int, steps: int, action_seed: int = 0):
    """Random-action rollout with resets; returns the list of (obs, reward, terminated, truncated, info)."""
    rng = np.random.default_rng(action_seed)
    records = []
    obs, info = env.reset(seed=seed)
    records.append((obs, 0.0, False, False, info))
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, size=1).astype(np.float32))
        records.append((obs, reward, terminated, truncated, info))
        if terminated or truncated:
            obs, info = env.reset()
            records.append((obs, 0.0, False, False, info))
    return records


def assert_identical(a, b, path="") -> None:
    """Recursive bit-exact equality of nested dicts / tuples / arrays / floats."""
    if isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for key in a:
            assert_identical(a[key], b[key], f"{path}.{key}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            assert_identical(x, y, f"{path}[{i}]")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape, path
        assert np.array_equal(a, b), path
    else:
        assert type(a) is type(b) and a == b, f"{path}: {a!r} != {b!r}"
