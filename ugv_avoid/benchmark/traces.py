"""traces.npz: the per-step traces of every episode, and reading them back."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ugv_avoid.benchmark.runner import TaskResult
from ugv_avoid.io import atomic_path
from ugv_gym.layout import Layout

TRACE_FIELDS = ("pose", "sensed", "action", "clearance")
# The trace of an episode that failed (outcome error): no steps, the same shapes.
_EMPTY_TRACE = {"pose": np.zeros((0, 3)), "sensed": np.zeros((0, 5), np.float32), "action": np.zeros(0), "clearance": np.zeros(0)}


def write_traces(path: Path, task_results: Sequence[TaskResult]) -> None:
    """traces.npz (see the module docstring for its keys), written atomically."""
    arrays: dict[str, np.ndarray] = {}
    keys: dict[str, list] = {"controller": [], "scenario": [], "faults": [], "env": [], "seed": [], "layout_index": []}
    row = 0
    for k, task in enumerate(task_results):
        arrays[f"layout/{k}"] = np.array(json.dumps(None if task.layout is None else task.layout.to_dict()))
        for episode in task.episodes:
            trace = episode.result.trace if episode.result.trace is not None else _EMPTY_TRACE
            for field in TRACE_FIELDS:
                arrays[f"episode/{row}/{field}"] = trace[field]
            keys["controller"].append(episode.result.controller)
            keys["scenario"].append(episode.result.scenario)
            keys["faults"].append(episode.faults)
            keys["env"].append(episode.env)
            keys["seed"].append(episode.result.seed)
            keys["layout_index"].append(k)
            row += 1
    for name, values in keys.items():
        arrays[name] = np.array(values, dtype=np.int64) if name in ("seed", "layout_index") else np.array(values, dtype=str)
    with atomic_path(path) as tmp, open(tmp, "wb") as handle:
        np.savez_compressed(handle, **arrays)


def load_traces(path: str | Path) -> list[dict[str, Any]]:
    """Read traces.npz back: per results.csv row, its keys, its Layout (None where every episode of the field
    failed before it was built) and its trace arrays (empty for a failed episode)."""
    with np.load(path, allow_pickle=False) as data:
        layouts = {}
        episodes = []
        for i, k in enumerate(data["layout_index"]):
            if int(k) not in layouts:
                document = json.loads(str(data[f"layout/{k}"]))
                layouts[int(k)] = None if document is None else Layout.from_dict(document, source=f"{path}: layout/{k}")
            episode = {name: data[name][i].item() for name in ("controller", "scenario", "faults", "env", "seed")}
            episode["layout"] = layouts[int(k)]
            episode.update({field: data[f"episode/{i}/{field}"] for field in TRACE_FIELDS})
            episodes.append(episode)
    return episodes
