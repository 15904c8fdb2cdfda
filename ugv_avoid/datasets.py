"""Imitation datasets: a teacher's steering on the observations the env's own sensors and fusion produce.

`collect` runs seeded fields on the vector env (`ugv_avoid.batch_evaluation.run_batch`, one teacher per
robot) and records, per step, the observation the controllers would see, the previous deflection (the
steering memory's input), the teacher's deflection (the label), the field's seed and the step, and with
`score` the sensed-map teacher's cost of every candidate TG (what cost-sensitive imitation learns from).
The teacher drives (`collect_expert`; with `dart_noise_deg` the executed action is perturbed, DART, while
the label stays the teacher's clean choice, so the data covers states slightly off its path), or a learner
drives and the teacher labels every state it reaches (`collect_on_policy`: DAgger's half). A field's rows
depend only on its seed, not on how many robots ran beside it.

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
from ugv_avoid.evaluation import check_action_scale
from ugv_common.config import check_choice
from ugv_avoid.io import write_bytes, write_json
from ugv_gym.env_config import EnvConfig
from ugv_gym.kinematics import action_to_deflection_deg, deflection_to_action

COLUMNS = ("observations", "previous_deg", "labels_deg", "seeds", "steps", "candidate_cost_m", "candidate_clear")
#: dtype kind and row shape per column (None: any number K of candidates, the same for both candidate columns).
_COLUMN_LAYOUT = (("f", (6,)), ("f", ()), ("f", ()), ("i", ()), ("i", ()), ("f", None), ("i", None))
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
        seeds: (n,) int64 scenario seed of the episode; on the paper field -1 - its noise seed (`paper_field_seed`).
        steps: (n,) int32 step index within the episode.
        candidate_cost_m: (n, K) float32 the sensed-map teacher's cost-to-go after each candidate TG
            (`ugv_gym.sensed_expert.CandidateScores`: K = 33 TGs 5 deg apart), or (n, 0) unscored.
        candidate_clear: (n, K) int8 each candidate's motion: 2 clear with the safety margin, 1 clear
            without it, 0 touching a sensed point or wall; (n, 0) unscored.
    """

    observations: np.ndarray
    previous_deg: np.ndarray
    labels_deg: np.ndarray
    seeds: np.ndarray
    steps: np.ndarray
    candidate_cost_m: np.ndarray | None = None
    candidate_clear: np.ndarray | None = None

    def __post_init__(self) -> None:
        count = len(self.labels_deg)
        if self.candidate_cost_m is None:
            self.candidate_cost_m = np.zeros((count, 0), np.float32)
        if self.candidate_clear is None:
            self.candidate_clear = np.zeros((count, 0), np.int8)

    @property
    def scored(self) -> bool:
        """Whether every row holds the teacher's candidate scores."""
        return self.candidate_cost_m.shape[1] > 0

    @classmethod
    def empty(cls) -> "Dataset":
        return cls(np.zeros((0, 6), np.float32), np.zeros(0, np.float32), np.zeros(0, np.float32),
                   np.zeros(0, np.int64), np.zeros(0, np.int32))

    def __len__(self) -> int:
        return len(self.labels_deg)

    @classmethod
    def concatenate(cls, parts: Iterable["Dataset"]) -> "Dataset":
        parts = list(parts)
        parts = [p for p in parts if len(p)] or parts[:1]  # an empty part has no candidate columns to join
        if not parts:
            return cls.empty()
        return cls(*(np.concatenate([getattr(p, name) for p in parts]) for name in COLUMNS))

    def candidate_costs(self, touch_m: float, margin_m: float) -> np.ndarray:
        """(n, K) what each candidate TG costs the teacher at each state, relative to its best choice [m]
        (the costs of cost-sensitive imitation, `fnn_torch.training.cost_at`):

        - the cost-to-go after the candidate's motion (`candidate_cost_m`), at most `touch_m` above the best;
        - plus `margin_m` if its motion is clear only without the safety margin;
        - plus `touch_m` x (1 + the distance to the nearest candidate whose motion is clear, in candidates)
          if it touches a sensed point or wall, so that the cost also falls toward the way out.

        Raises:
            ValueError: the dataset holds no scores (collected without `score`).
        """
        if not self.scored:
            raise ValueError("candidate_costs: the dataset holds no candidate scores (collect it with score=True)")
        cost = self.candidate_cost_m.astype(np.float64)
        best = cost.min(axis=1, keepdims=True)
        cost = np.minimum(cost, best + touch_m)
        clear = self.candidate_clear
        cost = cost + margin_m * (clear == 1)
        touching = clear == 0
        cost = cost + touch_m * touching * (1.0 + _distance_to_clear(~touching))
        return cost - cost.min(axis=1, keepdims=True)

    def coached_labels(self, margin_m: float, tie_cm: float | None = None, memory_decay: float | None = None) -> np.ndarray:
        """(n,) the teacher's labels coached toward a side the learner's own inputs tell [deg]
        (`ugv_gym.sensed_expert.coached_deflection_deg`, with its default `tie_cm` when None); with
        `memory_decay`, toward the side the steering memory of that decay turns to (`memory_side`).

        Raises:
            ValueError: the dataset holds no scores (collected without `score`), or a negative margin.
        """
        if not self.scored:
            raise ValueError("coached_labels: the dataset holds no candidate scores (collect it with score=True)")
        from ugv_gym.sensed_expert import COACH_TIE_CM, coached_deflection_deg, memory_side

        side = None if memory_decay is None else memory_side(self.inputs(memory_decay)[:, 6])
        return coached_deflection_deg(self.observations, self.labels_deg, self.candidate_cost_m, self.candidate_clear == 2,
                                      margin_m, COACH_TIE_CM if tie_cm is None else tie_cm, side=side)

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
                arrays = [data[name] if name in data or not name.startswith("candidate_") else None for name in COLUMNS]
        except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile) as error:
            raise ValueError(f"{path}: not a dataset written by ugv_avoid.datasets ({error})") from None
        rows = len(arrays[0])
        candidates = next((a.shape[1] for a in arrays[5:] if a is not None and a.ndim == 2), 0)
        for name, array, (kind, tail) in zip(COLUMNS, arrays, _COLUMN_LAYOUT):
            if array is None:  # a dataset collected without candidate scores
                continue
            tail = (candidates,) if tail is None else tail
            if array.dtype.kind != kind or array.shape != (rows, *tail):
                raise ValueError(f"{path}: {name}: expected {rows} rows of shape {tail} ({kind}), got {array.dtype} {array.shape}")
            if kind == "f" and not np.all(np.isfinite(array)):
                raise ValueError(f"{path}: {name}: holds NaN or infinite values")
        if (arrays[5] is None) != (arrays[6] is None):
            raise ValueError(f"{path}: candidate_cost_m / candidate_clear: one without the other")
        if arrays[6] is not None and not np.isin(arrays[6], (0, 1, 2)).all():
            raise ValueError(f"{path}: candidate_clear: expected 0, 1 or 2 (touching, clear without / with the margin)")
        return cls(*arrays)


def _distance_to_clear(clear: np.ndarray) -> np.ndarray:
    """(n, K) for each candidate, how many candidates away the nearest clear one is (0 where it is clear; K
    when none is)."""
    count = clear.shape[1]
    left = np.full(clear.shape, float(count))
    right = np.full(clear.shape, float(count))
    for k in range(count):
        left[:, k] = np.where(clear[:, k], 0.0, left[:, k - 1] + 1.0 if k else count)
        j = count - 1 - k
        right[:, j] = np.where(clear[:, j], 0.0, right[:, j + 1] + 1.0 if k else count)
    return np.minimum(np.minimum(left, right), count)


def paper_field_seed(noise_seed: int) -> int:
    """The seed `collect` reads as the paper field's layout with sensor-noise seed `noise_seed` (>= 0): -1 - noise_seed."""
    if noise_seed < 0:
        raise ValueError(f"paper_field_seed: noise seed must be >= 0, got {noise_seed}")
    return -1 - noise_seed


def _episodes(seeds: list[int], body) -> list[tuple[int, Any]]:
    """(seed, layout) pairs for `run_batch`: a negative seed is the paper field (`paper_field_seed`)."""
    from ugv_gym.scenarios import paper_layout

    return [(-1 - seed, paper_layout(body)) if seed < 0 else (seed, None) for seed in seeds]


def _noise_rng(noise_seed: int, seed: int) -> np.random.Generator:
    """The DART noise generator of one episode (a random field's seed, or a paper field's negative one)."""
    # Seed -1 (the paper field with noise seed 0, all that existed before paper_field_episodes) keeps the
    # stream it always had, so earlier runs' datasets still reproduce bit for bit.
    return np.random.default_rng([noise_seed, seed + 1] if seed >= -1 else [noise_seed, 0, -seed])


class _Labeller:
    """One teacher per robot of the vector env; labels (and with `score`, scores the candidate TGs of) the
    state of every running robot before the driver acts (`run_batch`'s `before_predict`), and records the
    rows of each episode."""

    def __init__(self, teacher: str, score: bool, teacher_config=None):
        check_choice("teacher", teacher, TEACHERS)
        self.teacher, self.score, self.teacher_config = teacher, score, teacher_config
        self.rows: dict[int, list] = {}
        self.labels = np.zeros(0)
        self._teachers: dict[int, Any] = {}
        self._robots = np.zeros(0, dtype=np.int64)
        self._previous = np.zeros(0)

    def _teacher_for(self, env, robot: int):
        if robot not in self._teachers:
            self._teachers[robot] = make_teacher(self.teacher, env.robot(robot), self.score, self.teacher_config)
        return self._teachers[robot]

    def __call__(self, env, robots: np.ndarray, episodes: np.ndarray, observations: np.ndarray) -> None:
        from ugv_gym.planner import PlanningError

        if len(self._previous) < env.num_envs:
            self._previous = np.zeros(env.num_envs)
        labels = np.full(len(robots), np.nan)
        for row, (robot, episode) in enumerate(zip(robots.tolist(), episodes.tolist())):
            teacher, view = self._teacher_for(env, robot), env.robot(robot)
            step = view.steps
            if step == 0:
                self._previous[robot] = 0.0
                if self.teacher == "sensed":
                    teacher.reset()
            try:
                label = teacher.deflection_deg() if self.teacher == "sensed" else teacher.deflection_deg(view.layout, view.pose)
            except PlanningError:  # no route from here any more (the body squeezed into a pocket): no label
                continue
            labels[row] = label
            scores = teacher.candidate_scores() if self.score else None
            self.rows.setdefault(episode, []).append((observations[row], self._previous[robot], label, step, scores))
        self.labels, self._robots = labels, robots

    def executed(self, deflection_deg: np.ndarray) -> None:
        """The driver's deflections for the robots just labelled: the next step's `previous_deg`."""
        self._previous[self._robots] = deflection_deg


class _Driver:
    """The batched controller of a collection run: the teacher (its labels, with DART noise from one
    generator per episode) or a learner (DAgger); tells the labeller what was executed."""

    def __init__(self, labeller: _Labeller, max_turn_deg: float, observation: str, learner=None,
                 dart_noise_deg: float = 0.0, noise_rngs: dict[int, np.random.Generator] | None = None):
        self.labeller, self.max_turn_deg, self.observation = labeller, float(max_turn_deg), observation
        self.learner, self.dart_noise_deg, self.noise_rngs = learner, dart_noise_deg, noise_rngs or {}
        self.episodes = np.zeros(0, dtype=np.int64)

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        if self.learner is not None:
            action, state = self.learner.predict(observation, state=state, episode_start=episode_start)
            executed = action_to_deflection_deg(np.asarray(action, dtype=float).reshape(len(observation)), self.max_turn_deg)
        else:
            executed = np.nan_to_num(self.labeller.labels.copy())
            if self.dart_noise_deg > 0:
                executed += np.array([self.noise_rngs[e].normal(0.0, self.dart_noise_deg) for e in self.episodes])
            executed = np.clip(executed, -self.max_turn_deg, self.max_turn_deg)
            action = deflection_to_action(executed, self.max_turn_deg).astype(np.float32)[:, None]
        self.labeller.executed(executed)
        return action, state


def collect(seeds: Iterable[int], env: EnvConfig | Mapping[str, Any] | None = None, *, learner=None,
            teacher: str = "true_map", dart_noise_deg: float = 0.0, noise_seed: int = 0, score: bool = False,
            robots: int = 64, progress: bool = True, description: str = "teacher data",
            executor=None, teacher_config=None) -> tuple[Dataset, list[str]]:
    """Labelled rollouts on the vector env: the teacher drives (with DART noise) or `learner` does (DAgger);
    the teacher labels every state reached. Returns the dataset (rows in seed order, then step order) and each
    episode's outcome.

    Args:
        seeds: scenario seeds, e.g. `ugv_avoid.seeds.take(seeds.TRAIN, 60)`; a negative seed is the paper field
            with sensor-noise seed -1 - seed (`paper_field_seed`; -1: noise seed 0).
        env: the UGVAvoid-v0 config as it is (its scenario too: random fields or the user's layouts), or a
            mapping of its fields (random fields unless it names a scenario); its `observation` is what the
            rows record.
        learner: the controller that drives (anything with the batched `predict`); None: the teacher drives.
        teacher: who labels (`TEACHERS`): the sensed-map teacher collects the readings of the very run it
            labels; the true-map expert plans a fresh route from each visited pose (a state from which no
            route exists gets no label).
        dart_noise_deg: with the teacher driving, Gaussian noise on the executed deflection [deg] (DART); the
            label stays the teacher's clean choice.
        noise_seed: seeds the DART noise (one generator per episode, from (noise_seed, seed)).
        score: record the sensed-map teacher's scores of every candidate TG (`candidate_cost_m`, `candidate_clear`).
        robots: robots stepped at once (only the speed depends on it).
        progress: show a progress bar (episodes finished).
        executor: a `ugv_avoid.parallel.Executor` to run the fields on (one job per field, one robot each);
            the data are the same bytes, since each field's rows depend on its seeds only.
        teacher_config: the sensed-map teacher's settings (a `ugv_gym.sensed_expert.SensedExpertConfig`;
            None: its defaults).
    """
    from ugv_avoid.batch_evaluation import run_batch
    from ugv_gym.env_config import load_env_config

    if score and teacher != "sensed":
        raise ValueError("score: only the sensed-map teacher scores candidate TGs")
    config = env if isinstance(env, EnvConfig) else load_env_config(None, **{"scenario": "random", **dict(env or {})})
    if learner is not None:
        check_action_scale(learner, config.max_turn_deg)
    seeds = list(seeds)
    if executor is not None and not executor.backend.in_process:
        settings = dict(learner=learner, teacher=teacher, dart_noise_deg=dart_noise_deg, noise_seed=noise_seed, score=score,
                        teacher_config=teacher_config)
        with tqdm(total=len(seeds), desc=description, unit="field", disable=not progress) as bar:
            parts = executor.map(_collect_job, [[seed] for seed in seeds], (config, settings), on_result=lambda *_: bar.update())
        return Dataset.concatenate(data for data, _ in parts), [outcome for _, outcomes in parts for outcome in outcomes]
    episodes = _episodes(seeds, config.robot_body)
    labeller = _Labeller(teacher, score, teacher_config)
    rngs = {i: _noise_rng(noise_seed, seed) for i, seed in enumerate(seeds)}
    driver = _Driver(labeller, config.max_turn_deg, config.observation, learner, dart_noise_deg, rngs)
    bar = tqdm(total=len(seeds), desc=description, unit="field", disable=not progress)

    def before_predict(vector_env, index, episode_ids, observations):
        labeller(vector_env, index, episode_ids, observations)
        driver.episodes = episode_ids
        bar.update(int(episode_ids.max()) + 1 - len(index) - bar.n)  # episodes started and no longer running

    results = run_batch(driver, episodes, config, robots=robots, before_predict=before_predict)
    bar.update(len(seeds) - bar.n)
    bar.close()
    parts = [_rows_to_dataset(labeller.rows.get(i, []), seed) for i, seed in enumerate(seeds)]
    return Dataset.concatenate(parts), [r.outcome for r in results]


def _collect_job(context, seeds: list[int]) -> tuple[Dataset, list[str]]:
    """`collect` of a few fields in a worker (one robot: the rows are the same as beside others)."""
    env, settings = context
    return collect(seeds, env, robots=1, progress=False, **settings)


def collect_expert(seeds: Iterable[int], env: EnvConfig | Mapping[str, Any] | None = None, dart_noise_deg: float = 0.0,
                   noise_seed: int = 0, progress: bool = True, teacher: str = "true_map", score: bool = False,
                   robots: int = 64, executor=None, teacher_config=None) -> Dataset:
    """The teacher drives (with DART noise) and labels: `collect` without a learner."""
    data, _ = collect(seeds, env, teacher=teacher, dart_noise_deg=dart_noise_deg, noise_seed=noise_seed, score=score,
                      robots=robots, progress=progress, executor=executor, teacher_config=teacher_config)
    return data


def make_teacher(teacher: str, env, score: bool = False, teacher_config=None):
    """The labelling controller `teacher` (see `TEACHERS`) bound to `env` (a single env, or a vector env's
    robot); with `score`, the sensed-map teacher also scores every candidate TG; `teacher_config` is its
    `SensedExpertConfig` (None: the defaults)."""
    check_choice("teacher", teacher, TEACHERS)
    if teacher == "true_map":
        if teacher_config is not None:
            raise ValueError("teacher_config: settings of the sensed-map teacher (teacher: sensed)")
        from ugv_gym.expert import ExpertController

        return ExpertController(env)
    from ugv_gym.sensed_expert import SensedExpertController

    return SensedExpertController(env, teacher_config, score_candidates=score)


def collect_on_policy(controller, seeds: Iterable[int], env: EnvConfig | Mapping[str, Any] | None = None,
                      progress: bool = True, description: str = "DAgger data", teacher: str = "true_map",
                      score: bool = False, robots: int = 64, executor=None, teacher_config=None) -> tuple[Dataset, list[str]]:
    """DAgger: `controller` (anything with the batched `predict`) drives and the teacher labels every state it
    reaches: `collect` with a learner. Returns the dataset and each episode's outcome."""
    return collect(seeds, env, learner=controller, teacher=teacher, score=score, robots=robots, progress=progress,
                   description=description, executor=executor, teacher_config=teacher_config)


def _rows_to_dataset(rows: list, seed: int) -> Dataset:
    if not rows:
        return Dataset.empty()
    observations, previous, labels, steps, scores = zip(*rows)
    count = len(rows)
    if scores[0] is None:
        costs, clear = np.zeros((count, 0), np.float32), np.zeros((count, 0), np.int8)
    else:
        costs = np.array([s.cost_to_go_m for s in scores], dtype=np.float32)
        clear = np.array([s.clear.astype(np.int8) + s.clear_with_margin for s in scores], dtype=np.int8)
    return Dataset(np.array(observations, dtype=np.float32), np.array(previous, dtype=np.float32),
                   np.array(labels, dtype=np.float32), np.full(count, seed, dtype=np.int64), np.array(steps, dtype=np.int32),
                   costs, clear)
