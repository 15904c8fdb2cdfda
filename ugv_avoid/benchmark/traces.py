"""traces.npz: the per-step traces of every episode, and reading them back.

Each trace field is one array of every row's steps, one after another (`offsets` says where each row's
begin), and the fields' layouts are one JSON list: a dozen arrays for any number of episodes,
stored uncompressed. One array per episode and field (8,411 in a `--full` run) with deflate took 1.3 s to
write and 7.4 s to read back; the float traces deflate by only 30%.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ugv_avoid.benchmark.runner import TaskResult
from ugv_avoid.io import atomic_path
from ugv_gym.layout import Layout

TRACE_FIELDS = ("pose", "sensed", "action", "clearance")
KEY_FIELDS = ("controller", "scenario", "faults", "env", "seed")
# The trace of an episode that failed (outcome error): no steps, the same shapes.
_EMPTY_TRACE = {"pose": np.zeros((0, 3)), "sensed": np.zeros((0, 5), np.float32), "action": np.zeros(0), "clearance": np.zeros(0)}


def write_traces(path: Path, task_results: Sequence[TaskResult]) -> None:
    """traces.npz (see the package docstring for its keys), written atomically."""
    episodes = [(k, episode) for k, task in enumerate(task_results) for episode in task.episodes]
    traces = [e.result.trace if e.result.trace is not None else _EMPTY_TRACE for _, e in episodes]
    # The empty trace first: it fixes each field's dtype and trailing shape when there are no rows.
    arrays = {field: np.concatenate([_EMPTY_TRACE[field]] + [t[field] for t in traces]) for field in TRACE_FIELDS}
    lengths = np.array([[len(t[field]) for field in TRACE_FIELDS] for t in traces], dtype=np.int64).reshape(-1, len(TRACE_FIELDS))
    arrays["offsets"] = np.concatenate([np.zeros((1, len(TRACE_FIELDS)), np.int64), np.cumsum(lengths, axis=0)])
    # One JSON list: an array of strings would pad every field's JSON to the longest.
    arrays["layouts"] = np.array(json.dumps([None if t.layout is None else t.layout.to_dict() for t in task_results]))
    arrays["layout_index"] = np.array([k for k, _ in episodes], dtype=np.int64)
    arrays["controller"] = np.array([e.result.controller for _, e in episodes], dtype=str)
    arrays["scenario"] = np.array([e.result.scenario for _, e in episodes], dtype=str)
    arrays["faults"] = np.array([e.faults for _, e in episodes], dtype=str)
    arrays["env"] = np.array([e.env for _, e in episodes], dtype=str)
    arrays["seed"] = np.array([e.result.seed for _, e in episodes], dtype=np.int64)
    with atomic_path(path) as tmp, open(tmp, "wb") as handle:
        np.savez(handle, **arrays)


def load_traces(path: str | Path) -> list[dict[str, Any]]:
    """Read traces.npz back: per results.csv row, its keys, its Layout (None where every episode of the field
    failed before it was built) and its trace arrays (empty for a failed episode). Also reads the earlier
    layout, one array per episode and field (`episode/{i}/{field}`, `layout/{k}`)."""
    with np.load(path, allow_pickle=False) as data:
        arrays = {name: data[name] for name in data.files}  # each read once: NpzFile reads a member per access
    for name in ("layout_index", *KEY_FIELDS):
        if name not in arrays or arrays[name].ndim != 1 or len(arrays[name]) != len(arrays.get("layout_index", ())):
            raise ValueError(f"{path}: {name}: missing, or not one entry per row")
    rows = len(arrays["layout_index"])
    if "offsets" in arrays:
        listed = json.loads(str(_member(path, arrays, "layouts")))
        documents = dict(enumerate(listed)) if isinstance(listed, list) else {}
        offsets = _checked_offsets(path, arrays, rows)
        fields = [{field: arrays[field][offsets[i, f]:offsets[i + 1, f]] for f, field in enumerate(TRACE_FIELDS)}
                  for i in range(rows)]
    else:  # one array per episode and field, one per layout
        documents = {int(k): json.loads(str(_member(path, arrays, f"layout/{k}"))) for k in arrays["layout_index"]}
        fields = [{field: _member(path, arrays, f"episode/{i}/{field}") for field in TRACE_FIELDS} for i in range(rows)]
    for i, trace in enumerate(fields):
        for field, array in trace.items():
            if array.shape[1:] != _EMPTY_TRACE[field].shape[1:]:
                expected = "".join(f", {size}" for size in _EMPTY_TRACE[field].shape[1:])
                raise ValueError(f"{path}: {field} of row {i}: shape {array.shape}, expected (n{expected})")
    layouts: dict[int, Layout | None] = {}
    episodes = []
    for i, k in enumerate(int(k) for k in arrays["layout_index"]):
        if k not in layouts:
            if k not in documents:
                raise ValueError(f"{path}: layout_index: {k} names no layout (there are {len(documents)})")
            document = documents[k]
            layouts[k] = None if document is None else Layout.from_dict(document, source=f"{path}: layout {k}")
        episode = {name: arrays[name][i].item() for name in KEY_FIELDS}
        episode["layout"] = layouts[k]
        episode.update(fields[i])
        episodes.append(episode)
    return episodes


def _member(path, arrays: dict[str, np.ndarray], name: str) -> np.ndarray:
    """The archive's array `name`, or one line naming the file and the array."""
    if name not in arrays:
        raise ValueError(f"{path}: {name}: missing")
    return arrays[name]


def _checked_offsets(path, arrays: dict[str, np.ndarray], rows: int) -> np.ndarray:
    """`offsets` if it is (rows + 1, fields) of integers, rising from 0 to each field's length; else one line."""
    offsets = arrays["offsets"]
    if offsets.shape != (rows + 1, len(TRACE_FIELDS)) or offsets.dtype.kind not in "iu":
        raise ValueError(f"{path}: offsets: expected ({rows + 1}, {len(TRACE_FIELDS)}) integers, got {offsets.shape} {offsets.dtype}")
    for f, field in enumerate(TRACE_FIELDS):
        column = offsets[:, f]
        if field not in arrays or column[0] != 0 or column[-1] != len(arrays[field]) or np.any(np.diff(column) < 0):
            raise ValueError(f"{path}: offsets: column {field!r} must rise from 0 to the length of {field!r}")
    return offsets
