"""Imitation datasets: the expert's steering on the observations the env's own sensors and fusion produce.

`collect_expert` rolls the planning expert out on seeded fields and records, per step, the observation the
controllers would see, the previous deflection (the behaviour FNN's memory input), the expert's deflection
(the label), the field's seed and the step. With `dart_noise_deg`, the executed action is perturbed (DART)
while the label stays the expert's clean choice, so the data covers states slightly off the expert's path.
`collect_on_policy` is DAgger's half: another controller drives and the expert, replanned from every
visited pose, labels.

Saved as `.npz` (written with fixed zip timestamps, so the same seeds give the same bytes) plus a `.json`
metadata file (the resolved config, the seeds, the package version).
"""

from __future__ import annotations

import io
import math
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np
from tqdm.auto import tqdm

import ugv_avoid
from ugv_avoid.evaluation import check_action_scale, make_env
from ugv_avoid.io import write_bytes, write_json
from ugv_gym.env_config import EnvConfig
from ugv_gym.kinematics import action_to_deflection_deg, deflection_to_action

COLUMNS = ("observations", "previous_deg", "labels_deg", "seeds", "steps")
#: Who labels: the planner with the true map (`ugv_gym.expert`), or the sensed-map teacher that knows only
#: what the robot's readings returned (`ugv_gym.sensed_expert`).
TEACHERS = ("true_map", "sensed")


@dataclass
class Dataset:
    """Aligned arrays, one row per control step.

    Attributes:
        observations: (n, 6) float32 [d1..d5 cm, theta deg], exactly as the env returned them.
        previous_deg: (n,) float32 deflection executed at the step before [deg] (0 at an episode start).
        labels_deg: (n,) float32 the expert's deflection TG for this state [deg].
        seeds: (n,) int64 scenario seed of the episode (-1 for the paper field).
        steps: (n,) int32 step index within the episode.
    """

    observations: np.ndarray
    previous_deg: np.ndarray
    labels_deg: np.ndarray
    seeds: np.ndarray
    steps: np.ndarray

    @classmethod
    def empty(cls) -> "Dataset":
        return cls(np.zeros((0, 6), np.float32), np.zeros(0, np.float32), np.zeros(0, np.float32),
                   np.zeros(0, np.int64), np.zeros(0, np.int32))

    def __len__(self) -> int:
        return len(self.labels_deg)

    @classmethod
    def concatenate(cls, parts: Iterable["Dataset"]) -> "Dataset":
        parts = list(parts)
        if not parts:
            return cls.empty()
        return cls(*(np.concatenate([getattr(p, name) for p in parts]) for name in COLUMNS))

    def inputs(self, memory_decay: float | None = None) -> np.ndarray:
        """Model inputs: (n, 6) observations, or with `memory_decay` (n, 7) with the steering memory appended
        (the exponential average of the previous deflections that the behaviour FNN keeps as its state)."""
        if memory_decay is None:
            return self.observations.astype(np.float64)
        from fnn_torch.behaviour import steering_memory

        memory = steering_memory(self.previous_deg, self.steps, memory_decay)
        return np.concatenate([self.observations.astype(np.float64), memory[:, None]], axis=1)

    def summary(self) -> dict[str, Any]:
        """Counts and label statistics (for the run directory's dataset summary)."""
        labels = self.labels_deg.astype(np.float64)
        return {
            "samples": len(self),
            "episodes": int(len(np.unique(self.seeds))),
            "label_mean_deg": float(labels.mean()) if len(self) else math.nan,
            "label_std_deg": float(labels.std()) if len(self) else math.nan,
            "share_abs_label_above_20deg": float(np.mean(np.abs(labels) > 20.0)) if len(self) else math.nan,
            "min_sensed_cm_median": float(np.median(self.observations[:, :5].min(axis=1))) if len(self) else math.nan,
        }

    def save(self, path: str | Path, metadata: dict[str, Any]) -> None:
        """Write `path` (.npz) and `path.with_suffix('.json')`, both atomically and byte-reproducibly."""
        path = Path(path)
        buffer = io.BytesIO()
        with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED) as archive:
            for name in COLUMNS:
                array_bytes = io.BytesIO()
                np.lib.format.write_array(array_bytes, np.ascontiguousarray(getattr(self, name)), allow_pickle=False)
                # A fixed timestamp: numpy's savez stamps the current time, which would break byte equality.
                info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
                info.compress_type = zipfile.ZIP_DEFLATED
                archive.writestr(info, array_bytes.getvalue())
        write_bytes(path, buffer.getvalue())
        write_json(path.with_suffix(".json"), {"package_version": ugv_avoid.__version__, **metadata, "summary": self.summary()})

    @classmethod
    def load(cls, path: str | Path) -> "Dataset":
        """Read a dataset written by `save`; a missing or malformed file raises ValueError naming it."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = [data[name] for name in COLUMNS]
        except (OSError, KeyError, ValueError, zipfile.BadZipFile) as error:
            raise ValueError(f"{path}: not a dataset written by ugv_avoid.datasets ({error})") from None
        return cls(*arrays)


def _reset(env, seed: int):
    if seed == -1:
        from ugv_gym.scenarios import paper_layout

        return env.reset(seed=0, options={"layout": paper_layout(env.unwrapped.body)})
    return env.reset(seed=seed)


def collect_expert(seeds: Iterable[int], env: EnvConfig | Mapping[str, Any] | None = None, dart_noise_deg: float = 0.0,
                   noise_seed: int = 0, progress: bool = True, teacher: str = "true_map") -> Dataset:
    """Roll the teacher out on `seeds` (-1 = the paper field) and record (observation, teacher TG) pairs.

    Args:
        seeds: scenario seeds, e.g. `ugv_avoid.seeds.take(seeds.TRAIN, 60)`.
        env: the UGVAvoid-v0 config, or a mapping of its fields (the scenario is always random).
        dart_noise_deg: standard deviation of Gaussian noise added to the executed deflection [deg].
        noise_seed: seeds the DART noise (one generator per episode, from (noise_seed, seed)).
        progress: show a progress bar.
        teacher: "true_map" (the planning expert) or "sensed" (the sensed-map teacher).
    """
    env = make_env(env, scenario="random")
    expert = make_teacher(teacher, env)
    max_turn = env.unwrapped.config.max_turn_deg
    parts = []
    seeds = list(seeds)
    for seed in tqdm(seeds, desc="expert data", unit="field", disable=not progress):
        rng = np.random.default_rng([noise_seed, seed + 1])
        obs, _ = _reset(env, seed)
        rows, previous, step = [], 0.0, 0
        terminated = truncated = False
        state, start = None, True
        while not (terminated or truncated):
            action, state = expert.predict(obs, state=state, episode_start=np.array([start]))
            start = False
            label = action_to_deflection_deg(action[0], max_turn)
            rows.append((obs, previous, label, step))
            executed = label + (rng.normal(0.0, dart_noise_deg) if dart_noise_deg > 0 else 0.0)
            executed = min(max(executed, -max_turn), max_turn)
            obs, _, terminated, truncated, _ = env.step(np.array([deflection_to_action(executed, max_turn)], dtype=np.float32))
            previous, step = executed, step + 1
        parts.append(_rows_to_dataset(rows, seed))
    env.close()
    return Dataset.concatenate(parts)


def make_teacher(teacher: str, env):
    """The labelling controller `teacher` (see `TEACHERS`) bound to `env`."""
    if teacher == "true_map":
        from ugv_gym.expert import ExpertController

        return ExpertController(env)
    if teacher == "sensed":
        from ugv_gym.sensed_expert import SensedExpertController

        return SensedExpertController(env)
    raise ValueError(f"teacher: expected one of {list(TEACHERS)}, got {teacher!r}")


def collect_on_policy(controller, seeds: Iterable[int], env: EnvConfig | Mapping[str, Any] | None = None,
                      progress: bool = True, description: str = "DAgger data", teacher: str = "true_map") -> tuple[Dataset, list[str]]:
    """DAgger: `controller` (anything with the common `predict()`) drives; the teacher labels every state
    it visits. Returns the dataset and each episode's outcome.

    The true-map expert replans from each visited pose; states from which no route exists any more (the
    body squeezed into a pocket) get no label and end the episode, as they teach nothing it can show. The
    sensed-map teacher collects the readings of the run the controller drives, so it knows exactly what
    the robot has sensed, and labels every state.
    """
    from ugv_gym.planner import PlanningError

    env = make_env(env, scenario="random")
    check_action_scale(controller, env.unwrapped.config.max_turn_deg)
    expert = make_teacher(teacher, env)
    parts, outcomes = [], []
    for seed in tqdm(list(seeds), desc=description, unit="field", disable=not progress):
        obs, info = _reset(env, seed)
        rows, previous, step = [], 0.0, 0
        terminated = truncated = False
        state = None
        while not (terminated or truncated):
            inner = env.unwrapped
            try:
                label = expert.deflection_deg() if teacher == "sensed" else expert.deflection_deg(inner.layout, inner.world.pose)
            except PlanningError:
                break
            rows.append((obs, previous, label, step))
            action, state = controller.predict(obs, state=state, episode_start=np.array([step == 0]))
            obs, _, terminated, truncated, info = env.step(action)
            previous, step = info["deflection_deg"], step + 1
        outcomes.append("success" if info["reached_goal"] else "collision" if info["contacts"] else "timeout")
        parts.append(_rows_to_dataset(rows, seed))
    env.close()
    return Dataset.concatenate(parts), outcomes


def _rows_to_dataset(rows: list, seed: int) -> Dataset:
    if not rows:
        return Dataset.empty()
    observations, previous, labels, steps = zip(*rows)
    count = len(rows)
    return Dataset(np.array(observations, dtype=np.float32), np.array(previous, dtype=np.float32),
                   np.array(labels, dtype=np.float32), np.full(count, seed, dtype=np.int64), np.array(steps, dtype=np.int32))
