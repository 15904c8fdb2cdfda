"""train-fnn: fit an FNN by imitating a planning teacher, optionally with DAgger and closed-loop selection.

    train-fnn [--config train_fnn|YAML] [--set key=value ...] [--out DIR] [--resume DIR]

Presets (`preset: NAME`, the files `configs/train_fnn/NAME.yaml`), each a documented recipe; the other keys of
a config change the preset's values key by key (e.g. `--set fit.epochs=500`):

| preset | model | data | fit | selection |
|---|---|---|---|---|
| `sensed` (default) | the grown FNN (`GridFNN`, 3 sets per distance, bearing sets round the circle, per-rule singletons) from Table 2, on the route observation (the obstacle memory's d1..d5, theta the bearing of the route over the robot's own sensed map) | sensed-map teacher runs with DART noise + DAgger rounds labelled (and every candidate TG scored) by the sensed-map teacher | Adam in batches on squared error + the teacher's cost of the predicted TG, refitted from the Table 2 start each round | closed-loop success on validation fields |
| `paper` | the paper's 26-parameter FNN from Table 2 | expert paths | full-batch gradient descent, lr 0.001, stop at loss 0.001 or 3000 epochs | the final parameters |
| `adam` | the paper's FNN (or `model=paper_per_rule`) | expert paths | Adam, 20% validation split, early stopping | best validation loss |
| `dagger` | the per-rule-consequent FNN (160 singletons) | expert paths + DAgger rounds | as `adam` | best validation loss |
| `anchored` | the behaviour-fusion FNN from its written design | expert paths with DART noise + DAgger rounds | Adam anchored to the design, structural parameters frozen | closed-loop success on validation fields |

Why the default differs from the paper's recipe: the true-map expert's labels depend on obstacles the five
beams have not seen, so squared-error imitation averages contradictory labels and learns "drive straight"
(docs/design.md 5.11); the sensed-map teacher knows only what the readings returned and the learner sees the
obstacle memory and the bearing of a route planned on those same readings, so both know nearly the same; DAgger shows the teacher's answer on the states the model
itself reaches, and only closed-loop success (never imitation loss) decides which candidate is kept. Where
the teacher's side of an obstacle rests on what the learner's inputs do not carry, squared error averages
the two sides into a straight line; the teacher's cost of the predicted TG (`fit.cost_weight`) is low at
either side and high between, so it pushes the prediction to a side, and it keeps later DAgger rounds from
undoing earlier ones (measured in the README). The
`anchored` preset is how `fnn-design` (the behaviour-fusion hand design) was tuned.

Seeds: training data from `seeds.TRAIN`, selection on `seeds.VALIDATION`, the final short evaluation on
`seeds.TEST` (held out; the benchmark uses the same range; `test_fields=0` skips it). The run directory holds config.yaml,
datasets/, dataset_summary.json, training_curve.png, parameters.txt (the Table 3 layout), model.pt (+ its
.yaml twin), selection.csv, evaluation.json / evaluation.md and checkpoints/ (resumable state).
"""

from __future__ import annotations

import csv
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch

from fnn_torch.checkpoint import check_finite, check_state_dict, load_torch_file
from ugv_avoid import seeds
from ugv_avoid.cli import UsageError, add_backend_flags, backend_from_args, load_config, new_run_dir, run_cli, training_parser
from ugv_avoid.datasets import TEACHERS, Dataset, collect_expert, collect_on_policy, paper_field_seed
from ugv_avoid.evaluation import closed_loop
from ugv_avoid.io import atomic_path, write_json, write_text, write_yaml
from ugv_avoid.parallel import open_executor
from fnn_torch.grid_fnn import DISTANCE_SET_COUNTS
from fnn_torch.training import TrainingConfig
from ugv_common.config import ConfigError, check_choice, check_count, check_range, load_yaml, read_json_file, to_dict
from ugv_gym.env_config import EnvConfig
from ugv_gym.observation import GROUPS
from ugv_gym.sensed_expert import SensedExpertConfig
from ugv_gym.sensed_route import ROUTE_SETTINGS

#: --config's default: configs/train_fnn.yaml.
DEFAULT_CONFIG = "train_fnn"
MODELS = ("grid", "behaviour", "paper", "paper_per_rule")
COACH_SIDES = ("inputs", "memory")
# Parameters of the behaviour design that training leaves alone: the bearing sets (the geometry of the
# goal's direction), the steepness of the side choice (what makes it decisive) and the straight-on output.
BEHAVIOUR_FROZEN = ("theta_L", "theta_LF", "theta_FR", "theta_RF", "theta_R", "theta_width", "side_steepness", "out_straight")
# Paper-field episodes take their sensor-noise seeds from seeds.TRAIN[PAPER_NOISE_OFFSET:] (round k: the k-th
# block of paper_field_episodes), apart from the random fields' seeds.
PAPER_NOISE_OFFSET = 90_000
# Fit seed s of round k fits with seed `seed + k + FIT_SEED_STRIDE * s` (s = 0: the seed of a single-fit run).
FIT_SEED_STRIDE = 1000
# `behind_weight` weighs the rows whose bearing input (observation column GROUPS, after d1..d5) is beyond this [deg].
BEARING_INPUT, BEHIND_DEG = GROUPS, 90.0
# Keys a run's config.yaml may predate (it holds every key of its time), with the value that rebuilds that
# run's model on --resume: the behind sets became the default after runs without them were written.
PREDATED_KEYS = {"behind_set": "false"}
# The closed-loop search needs no gradient, so it may also tune how decisive the side choice is.
SEARCH_FROZEN = tuple(name for name in BEHAVIOUR_FROZEN if name != "side_steepness")


@dataclass(frozen=True)
class TrainFNNConfig:
    """Settings of a train-fnn run. The defaults are the `sensed` preset; `preset: NAME` starts from
    `configs/train_fnn/NAME.yaml` instead, and the other keys change it key by key.

    Attributes:
        preset: the recipe the values started from (see the module table): sensed, anchored, adam, dagger or paper.
        model: grid (`GridFNN`: the paper's FNN grown to `distance_sets` sets per distance with per-rule
            singletons), behaviour, paper (26 parameters) or paper_per_rule (160 output singletons).
        distance_sets: sets per distance of the grid model (2: the paper's N and F; 3 adds a middle set M; 4 also a
            close set C below N, which resolves the distances below N's centre).
        steering_memory: give the grid model the steering memory as a seventh input (`GridFNN`, which way
            the robot has just been turning).
        behind_set: give the grid model Table 2's bearing sets continued round the circle (`GridFNN`: its
            domain ends at +/-80 deg, which reads a route that has turned back as fully left or right); the
            presets of the other models set it false.
        teacher: who labels: "sensed" (the sensed-map teacher, `ugv_gym.sensed_expert`) or "true_map"
            (the planning expert on the true map, `ugv_gym.expert`).
        teacher_config: the sensed-map teacher's settings (`SensedExpertConfig`, e.g. its map's
            `max_range_cm` or its cost `margin_m`); the defaults are the `expert-sensed` controller's.
        fit_from_start: fit every round afresh from the model's start on all the data so far (DAgger's
            aggregate-and-refit) instead of warm-starting from the selected model.
        initial_model: a behaviour-FNN checkpoint to start from instead of the written design (the anchor
            stays the design); e.g. to continue tuning a shipped model.
        seed: seeds the fit (split, batch order) and the DART noise; fields come from the seed ranges.
        env: the UGVAvoid-v0 config for data, selection and evaluation (EnvConfig keys, all honoured).
            `scenario` is random fields by default; a layout file, a folder of them or a list trains on those
            layouts, the field seeds then driving the sensor noise (and which layout each episode gets);
            `observation: route` (the default) gives the learner the obstacle memory and the route bearing,
            `observation: memory` the memory and the goal bearing.
        train_fields: expert-rollout fields (from seeds.TRAIN).
        include_paper_field: also roll the expert out on the paper field (one episode, sensor-noise seed 0).
        paper_field_episodes: episodes on the paper field's layout (each with its own sensor-noise seed from
            `seeds.TRAIN[PAPER_NOISE_OFFSET:]`) added to the teacher data and to every DAgger round; 0: none.
            The layout is the paper's own; the benchmark judges it with test-range noise seeds, never these.
        dart_noise_deg: DART noise on the expert's executed deflection [deg].
        dagger_rounds: DAgger rounds after the expert data.
        dagger_fields: fields the model drives per DAgger round (next seeds of TRAIN).
        validation_fields: closed-loop selection fields (from seeds.VALIDATION).
        test_fields: fields of the final short evaluation (from seeds.TEST, held out; 0: none).
        fit: how each round is fitted (`fnn_torch.training.TrainingConfig`: `preset` adam or paper, epochs,
            learning_rate, ...); `fit.anchor_weight` > 0 anchors the behaviour model to its design;
            `fit.cost_weight` > 0 adds the sensed-map teacher's cost at the predicted TG to the loss
            (cost-sensitive imitation, `ugv_avoid.datasets.Dataset.candidate_costs`).
        touch_cost_m, margin_cost_m: what a candidate TG whose motion touches a sensed point costs, and one
            clear only without the teacher's safety margin [m of path] (`Dataset.candidate_costs`).
        behind_weight: the loss weight of the rows whose bearing input points behind the robot (|theta| > 90
            deg; 1: as every other row). With the route input those are the states after a replan turned the
            route back, where the teacher turns hard and which are a few percent of the rows.
        coach_margin_m: None (off), or the labels are coached before each fit: where the teacher turns hard
            near an obstacle away from the side the learner's own inputs favour, and a candidate on that side
            costs at most this much more [m of path], that candidate is the label (`Dataset.coached_labels`;
            teacher: sensed). Measured: collisions halve, timeouts replace them, success unchanged (README).
        coach_side: the side coaching favours: "inputs" (the freer side by d1..d5, above) or "memory" (the
            side the learner's own steering memory is turning to, so that a learner with the memory input
            keeps a manoeuvre going the way it started; needs steering_memory).
        fit_seeds: fits per round, each with its own seed (split, batch order) on the same data; with
            closed-loop selection every fit is a candidate (what drives best on the validation fields is kept,
            and drives the next DAgger round), with imitation selection the one of lowest validation loss.
            Fits of one round's data that differ only in their seed drive 88-93% on the same 1000 validation
            fields; in the shipped recipe a second fit per round never beat the first (README), so it keeps 1.
        robots: robots of the vector env that runs the rollouts and the closed-loop validation at once.
        selection: "closed_loop" (keep the round that drives best on the validation fields) or
            "imitation" (keep the last round's fit, selected by imitation loss).
        checkpoint_every: epochs between resumable fit checkpoints.
        search_generations: generations of a closed-loop cross-entropy search after the DAgger rounds
            (behaviour model; 0 = off). Each generation drives `search_population` parameter vectors drawn
            around the current mean (relative spread `search_sigma`) on `search_fields` fresh training
            fields and moves the mean to the best quarter; the result is kept only if it also drives
            better on the validation fields.
        progress: show progress bars.
    """

    PRESET_FOLDER: ClassVar[str] = "train_fnn"
    PRESET_KIND: ClassVar[str] = "train-fnn"

    preset: str = "sensed"
    model: str = "grid"
    distance_sets: int = 3
    steering_memory: bool = False
    behind_set: bool = True
    teacher: str = "sensed"
    teacher_config: SensedExpertConfig = field(default_factory=SensedExpertConfig)
    fit_from_start: bool = True
    initial_model: str | None = None
    seed: int = 0
    env: EnvConfig = field(default_factory=lambda: EnvConfig(scenario="random", observation="route"))
    train_fields: int = 40
    include_paper_field: bool = False
    paper_field_episodes: int = 0
    dart_noise_deg: float = 10.0
    dagger_rounds: int = 2
    dagger_fields: int = 20
    validation_fields: int = 30
    test_fields: int = 30
    fit: TrainingConfig = field(default_factory=lambda: TrainingConfig(learning_rate=0.3, epochs=60, batch_size=512,
                                                                       patience=10, cost_weight=1.0))
    touch_cost_m: float = 1.0
    margin_cost_m: float = 0.3
    behind_weight: float = 1.0
    coach_margin_m: float | None = None
    coach_side: str = "inputs"
    fit_seeds: int = 1
    robots: int = 64
    selection: str = "closed_loop"
    checkpoint_every: int = 50
    search_generations: int = 0
    search_population: int = 12
    search_fields: int = 40
    search_sigma: float = 0.1
    progress: bool = True

    def __post_init__(self) -> None:
        check_choice("model", self.model, MODELS)
        check_choice("selection", self.selection, ("closed_loop", "imitation"))
        check_choice("teacher", self.teacher, TEACHERS)
        defaults = SensedExpertConfig()
        if self.teacher != "sensed" and self.teacher_config != defaults:
            raise ConfigError("teacher_config: settings of the sensed-map teacher, which needs teacher: sensed")
        if self.teacher == "sensed" and self.env.observation == "route":
            # The route input's planner takes the defaults: a teacher planning other routes labels against it.
            for name in ROUTE_SETTINGS:
                value, default = getattr(self.teacher_config, name), getattr(defaults, name)
                if value != default:
                    raise ConfigError(f"teacher_config.{name}: {value} plans other routes than the route observation "
                                      f"reads ({default}, the default its planner takes), so the labels would contradict "
                                      "the learner's theta; keep the default, or train on observation: memory")
        check_choice("distance_sets", self.distance_sets, DISTANCE_SET_COUNTS)
        check_choice("coach_side", self.coach_side, COACH_SIDES)
        for name in ("steering_memory", "behind_set"):
            if getattr(self, name) and self.model != "grid":
                raise ConfigError(f"{name}: a structure of the grid model (model: grid), got model: {self.model}; "
                                  f"set {name}: false")
        if self.coach_side == "memory" and not self.steering_memory:
            raise ConfigError("coach_side: 'memory' coaches toward the learner's steering memory, which needs steering_memory: true")
        # Counts and rates, each with its floor and a ceiling far beyond any sensible run.
        check_count("test_fields", self.test_fields, 0, 10_000)  # 0: no held-out evaluation
        for name, high in (("train_fields", 10_000), ("dagger_fields", 10_000), ("validation_fields", len(seeds.VALIDATION)),
                           ("checkpoint_every", 10**6), ("fit_seeds", 100), ("robots", 10_000), ("search_population", 1000), ("search_fields", 10_000)):
            check_count(name, getattr(self, name), 1, high)
        check_count("dagger_rounds", self.dagger_rounds, 0, 100)
        check_count("paper_field_episodes", self.paper_field_episodes, 0, 1000)
        check_count("search_generations", self.search_generations, 0, 10_000)
        check_count("seed", self.seed, 0, 2**32 - 1)
        check_range("dart_noise_deg", self.dart_noise_deg, 0.0, 90.0)
        check_range("search_sigma", self.search_sigma, 1e-6, 10.0)
        fields = self.train_fields + self.dagger_rounds * self.dagger_fields + self.search_generations * self.search_fields
        if fields > PAPER_NOISE_OFFSET:
            raise ConfigError(f"train_fields + dagger_rounds x dagger_fields + search_generations x search_fields: "
                              f"{fields:,} training fields, more than the {PAPER_NOISE_OFFSET:,} training seeds for random fields")
        if (self.dagger_rounds + 1) * self.paper_field_episodes > len(seeds.TRAIN) - PAPER_NOISE_OFFSET:
            raise ConfigError(f"paper_field_episodes: {self.paper_field_episodes} per round over {self.dagger_rounds + 1} rounds need more "
                              f"than the {len(seeds.TRAIN) - PAPER_NOISE_OFFSET:,} paper-field noise seeds")
        check_range("touch_cost_m", self.touch_cost_m, 0.0, 100.0)
        check_range("margin_cost_m", self.margin_cost_m, 0.0, 100.0)
        check_range("behind_weight", self.behind_weight, 1e-3, 1e3)
        if self.coach_margin_m is not None:
            check_range("coach_margin_m", self.coach_margin_m, 0.0, 100.0)
            if self.teacher != "sensed":
                raise ConfigError("coach_margin_m: coaching needs the candidate scores of the sensed-map teacher (teacher: sensed)")
        if self.fit.cost_weight > 0 and self.teacher != "sensed":
            raise ConfigError("fit.cost_weight: the candidate costs come from the sensed-map teacher (teacher: sensed)")
        if self.search_generations and self.model != "behaviour":
            raise ConfigError("search_generations: the closed-loop search tunes the behaviour model only")
        if self.search_generations and not self.closed_loop_selection:
            raise ConfigError("search_generations: the closed-loop search needs selection=closed_loop")
        if self.initial_model is not None:
            if self.model != "behaviour":
                raise ConfigError("initial_model: only a behaviour-FNN checkpoint can be the starting point")
            if not Path(self.initial_model).is_file():
                raise ConfigError(f"initial_model: no such file {self.initial_model!r}")
        if self.model != "behaviour" and self.fit.anchor_weight > 0:
            raise ConfigError("fit.anchor_weight: anchoring needs model=behaviour (the design it is anchored to)")

    @property
    def closed_loop_selection(self) -> bool:
        return self.selection == "closed_loop"


# --------------------------------------------------------------------------------------------- models
def new_model(name: str, observation: str = "memory", distance_sets: int = 3, steering_memory: bool = False,
              behind_set: bool = False):
    """A fresh model `name` (see `MODELS`) at its start: Table 2, or the behaviour design."""
    if name == "grid":
        from fnn_torch.grid_fnn import GridFNN

        return GridFNN(distance_sets, dtype=torch.float64, observation=observation, steering_memory=steering_memory,
                       behind_set=behind_set)
    if name == "behaviour":
        from fnn_torch.behaviour import BehaviourFusionFNN

        return BehaviourFusionFNN(dtype=torch.float64)
    from fnn_torch.fnn import FuzzyNeuralNetwork

    return FuzzyNeuralNetwork.from_table2(consequents="per_rule" if name == "paper_per_rule" else "shared", dtype=torch.float64)


def resumed_config(run_dir: Path) -> TrainFNNConfig:
    """The config of the run in `run_dir` (its config.yaml), a key it predates at `PREDATED_KEYS`'s value."""
    path = run_dir / "config.yaml"
    written = load_yaml(path)
    predated = [f"{key}={value}" for key, value in PREDATED_KEYS.items() if key not in written]
    return load_config(TrainFNNConfig, path, predated)


def memory_decay(model) -> float | None:
    """The steering-memory decay of a model with memory (the behaviour FNN, a GridFNN with it), else None."""
    return getattr(model, "memory_decay", None)


# --------------------------------------------------------------------------------------------- checkpoints
# A run directory may come from someone else: its torch files are read as tensors and plain data only, and
# every part is checked before it is used (`ValueError` naming the file and the field).
def read_fit_state(path: Path, model):
    """The resumable fit state of `checkpoints/fit_round_<k>.pt`, checked against `model`."""
    from fnn_torch.training import FitState

    data = load_torch_file(path, "fit checkpoint")
    if not isinstance(data, dict):
        raise ValueError(f"{path}: not a fit checkpoint (expected a mapping, got {type(data).__name__})")
    for name in ("model_state", "best_model_state"):
        if data.get(name) is not None:
            check_state_dict(str(path), data[name], model.state_dict(), field=name)
    check_finite(str(path), "optimizer_state", data.get("optimizer_state"))
    try:
        return FitState.from_dict(data)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{path}: not a fit checkpoint ({error})") from None


def read_fitted_round(path: Path, model) -> tuple[dict, dict, dict]:
    """(model state, round record, loss history) of a finished fit, `checkpoints/fitted_round_<k>.pt`."""
    data = load_torch_file(path, "fitted-round checkpoint")
    if not isinstance(data, dict) or set(data) != {"model_state", "record", "history"}:
        raise ValueError(f"{path}: not a fitted-round checkpoint (expected model_state, record and history)")
    history = data["history"]
    if not isinstance(data["record"], dict) or not isinstance(history, dict) or any(
            not isinstance(history.get(key), list) for key in ("train_loss", "val_loss")):
        raise ValueError(f"{path}: record / history: expected a mapping and two loss lists")
    return check_state_dict(str(path), data["model_state"], model.state_dict(), field="model_state"), data["record"], history


# --------------------------------------------------------------------------------------------- the run
class Run:
    """A train-fnn run directory and its resumable progress (`checkpoints/state.json`)."""

    def __init__(self, directory: Path, config: TrainFNNConfig, executor=None, on_validation=None):
        # Where the fields of data collection, selection and search run (`ugv_avoid.parallel`; None: here).
        # Every field's episode is fixed by its seeds, so the run's result does not depend on it.
        self.directory, self.config, self.executor = directory, config, executor
        # Called with (round, validation rates) after each round's closed-loop selection; an exception it
        # raises ends the run there (tune-fnn prunes a trial this way).
        self.on_validation = on_validation
        self.state_path = directory / "checkpoints" / "state.json"
        if self.state_path.exists():
            self.state = read_json_file(self.state_path, "train-fnn state")
            if not isinstance(self.state, dict) or not isinstance(self.state.get("rounds"), list):
                raise ValueError(f"{self.state_path}: not a train-fnn state (expected an object with rounds)")
        else:
            self.state = {"rounds": [], "best": None, "history": {"train_loss": [], "val_loss": [], "round_starts": []}}

    def save_state(self) -> None:
        write_json(self.state_path, self.state)

    @property
    def teacher_config(self) -> SensedExpertConfig | None:
        """What the labelling teacher is built with (None: the true-map expert, which has no settings)."""
        return self.config.teacher_config if self.config.teacher == "sensed" else None

    def say(self, text: str) -> None:
        print(f"train-fnn: {text}", file=sys.stderr)

    # Fields: expert data takes TRAIN[0:train_fields]; DAgger round k takes the next dagger_fields.
    # Paper-field episodes of round k (`paper_field_episodes`) follow its random fields.
    def expert_seeds(self) -> list[int]:
        chosen = seeds.take(seeds.TRAIN, self.config.train_fields)
        return ([-1] if self.config.include_paper_field else []) + chosen + self.paper_seeds(0)

    def dagger_seeds(self, round_index: int) -> list[int]:
        chosen = seeds.take(seeds.TRAIN, self.config.dagger_fields, self.config.train_fields + (round_index - 1) * self.config.dagger_fields)
        return chosen + self.paper_seeds(round_index)

    def paper_seeds(self, round_index: int) -> list[int]:
        count = self.config.paper_field_episodes
        return [paper_field_seed(noise) for noise in seeds.take(seeds.TRAIN, count, PAPER_NOISE_OFFSET + round_index * count)]

    def dataset(self, round_index: int, model) -> Dataset:
        """The aggregated dataset up to `round_index`, collecting the missing rounds (saved as they come)."""
        config = self.config
        parts = []
        for k in range(round_index + 1):
            path = self.directory / "datasets" / f"round_{k}.npz"
            if path.exists():
                parts.append(Dataset.load(path))
                continue
            if k == 0:
                field_seeds = self.expert_seeds()
                data = collect_expert(field_seeds, config.env, dart_noise_deg=config.dart_noise_deg, noise_seed=config.seed,
                                      progress=config.progress, teacher=config.teacher, score=config.teacher == "sensed",
                                      robots=config.robots, executor=self.executor, teacher_config=self.teacher_config)
                extra = {"kind": "expert", "dart_noise_deg": config.dart_noise_deg}
            else:
                field_seeds = self.dagger_seeds(k)
                data, outcomes = collect_on_policy(model, field_seeds, config.env, progress=config.progress,
                                                   description=f"DAgger round {k}", teacher=config.teacher,
                                                   score=config.teacher == "sensed", robots=config.robots,
                                                   teacher_config=self.teacher_config,
                                                   executor=self.executor)
                extra = {"kind": "dagger", "round": k, "driver_outcomes": outcomes}
            data.save(path, {"config": to_dict(config), "seeds": field_seeds, **extra})
            parts.append(data)
        return Dataset.concatenate(parts)

    def fit_round(self, round_index: int, model, data: Dataset, design_values: dict[str, float] | None, fit_seed: int = 0):
        from fnn_torch.training import FitState, fit

        config = self.config
        anchor, frozen = None, ()
        if design_values is not None:
            frozen = BEHAVIOUR_FROZEN
            if config.fit.anchor_weight > 0:
                anchor = {name: value for name, value in design_values.items() if name not in frozen}
        checkpoint = self.directory / "checkpoints" / (f"fit_round_{round_index}.pt" if not fit_seed else
                                                       f"fit_seeds/fit_round_{round_index}_{fit_seed}.pt")
        resume = None
        if checkpoint.exists():
            resume = read_fit_state(checkpoint, model)

        def save(state: FitState) -> None:
            with atomic_path(checkpoint) as tmp:
                torch.save(state.to_dict(), tmp)

        inputs = torch.as_tensor(data.inputs(memory_decay(model)))
        labels = data.labels_deg if config.coach_margin_m is None else data.coached_labels(
            config.coach_margin_m, memory_decay=memory_decay(model) if config.coach_side == "memory" else None)
        targets = torch.as_tensor(labels.astype(np.float64))
        costs = candidates = None
        if config.fit.cost_weight > 0:
            from ugv_gym.sensed_expert import candidate_grid_deg

            costs = torch.as_tensor(data.candidate_costs(config.touch_cost_m, config.margin_cost_m))
            candidates = torch.as_tensor(candidate_grid_deg(config.env.max_turn_deg))
        weights = None
        if config.behind_weight != 1.0:
            weights = torch.where(inputs[:, BEARING_INPUT].abs() > BEHIND_DEG, config.behind_weight, 1.0).to(inputs.dtype)
        result = fit(model, inputs, targets, config=config.fit, seed=config.seed + round_index + FIT_SEED_STRIDE * fit_seed, anchor=anchor,
                     frozen=frozen, resume=resume, callback=save, callback_every=config.checkpoint_every,
                     progress=config.progress, weights=weights, costs=costs, candidates_deg=candidates)
        return result

    def fitted(self, round_index: int, fit_seed: int, model, data: Dataset, design_values):
        """Fit `model` for (round, fit seed), or reload that fit if it finished before an interruption; returns
        its record and loss history. Fit seed 0 is `checkpoints/fitted_round_<k>.pt` (the round's learning-curve
        point); the others are `checkpoints/fit_seeds/fitted_round_<k>_<s>.pt`."""
        folder = self.directory / "checkpoints" / ("fit_seeds" if fit_seed else "")
        suffix = f"_{fit_seed}" if fit_seed else ""
        fitted = folder / f"fitted_round_{round_index}{suffix}.pt"
        if fitted.exists():  # the fit finished before an interruption: do not train past its stop
            model_state, record, history = read_fitted_round(fitted, model)
            model.load_state_dict(model_state)
            return record, history
        folder.mkdir(parents=True, exist_ok=True)
        result = self.fit_round(round_index, model, data, design_values, fit_seed)
        record = {"round": round_index, "fit_seed": fit_seed, "samples": len(data), "epochs": result.state.epoch,
                  "stop_reason": result.stop_reason, "best_epoch": result.best_epoch,
                  "final_train_loss": result.history["train_loss"][-1],
                  "final_val_loss": result.history["val_loss"][-1] if result.history["val_loss"] else None}
        with atomic_path(fitted) as tmp:
            torch.save({"model_state": model.state_dict(), "record": record, "history": result.history}, tmp)
        return record, result.history

    def execute(self) -> dict[str, Any]:
        config = self.config
        model = new_model(config.model, config.env.observation, config.distance_sets, config.steering_memory, config.behind_set)
        design_values = {k: v.item() for k, v in model.named_parameters()} if config.model == "behaviour" else None
        if config.initial_model is not None:
            from fnn_torch.behaviour import BehaviourFusionFNN

            model.load_state_dict(BehaviourFusionFNN.load(config.initial_model).state_dict())
        validation = seeds.take(seeds.VALIDATION, config.validation_fields)
        rounds = config.dagger_rounds
        selected_state = {k: v.clone() for k, v in model.state_dict().items()}
        if config.closed_loop_selection and self.state["best"] is None:
            # The starting point (the design) is candidate 0, so training is only kept if it drives better.
            score = closed_loop(model, validation, config.env, self.executor, config.robots)
            start = ("table2" if config.model == "grid" else "design") if config.initial_model is None else "initial"
            self.state["best"] = {"round": start, "success_rate": score["success_rate"], "collision_rate": score["collision_rate"]}
            self.state["candidates"] = [{"round": start, **score}]
            self.save_state()
            self.say(f"{start}: validation success {score['success_rate']:.0%} collision {score['collision_rate']:.0%}")
        best_path = self.directory / "checkpoints" / "best_model.pt"
        if best_path.exists():
            selected_state = check_state_dict(str(best_path), load_torch_file(best_path, "model state"), model.state_dict())
        start_state = {k: v.clone() for k, v in model.state_dict().items()}
        for round_index in range(rounds + 1):
            done = {r["round"] for r in self.state["rounds"]}
            if round_index in done:
                continue
            model.load_state_dict(selected_state)  # DAgger drives (and training warm-starts) with the selected model
            data = self.dataset(round_index, model)
            # Every fit of the round starts alike: from the model's start, or warm from the selected model.
            round_start = start_state if config.fit_from_start else {k: v.clone() for k, v in selected_state.items()}
            record = None
            for fit_seed in range(config.fit_seeds):
                model.load_state_dict(round_start)
                fit_record, history = self.fitted(round_index, fit_seed, model, data, design_values)
                self.state["history"]["round_starts"].append(len(self.state["history"]["train_loss"]))
                self.state["history"]["train_loss"].extend(history["train_loss"])
                self.state["history"]["val_loss"].extend(history["val_loss"])
                label = f"round {round_index}" + (f" fit {fit_seed}" if config.fit_seeds > 1 else "")
                if config.closed_loop_selection:
                    score = closed_loop(model, validation, config.env, self.executor, config.robots)
                    fit_record.update({"validation_" + k: v for k, v in score.items()})
                    self.state["candidates"].append({"round": round_index, "fit_seed": fit_seed, **score})
                    self.say(f"{label}: {len(data)} samples, validation success {score['success_rate']:.0%} "
                             f"collision {score['collision_rate']:.0%}")
                    best = self.state["best"]
                    if (score["success_rate"], -score["collision_rate"]) > (best["success_rate"], -best["collision_rate"]):
                        self.state["best"] = {"round": round_index, "fit_seed": fit_seed, "success_rate": score["success_rate"],
                                              "collision_rate": score["collision_rate"]}
                        selected_state = {k: v.clone() for k, v in model.state_dict().items()}
                    if self.on_validation is not None:
                        self.on_validation(round_index, score)
                    if record is None or (score["success_rate"], -score["collision_rate"]) > (
                            record["validation_success_rate"], -record["validation_collision_rate"]):
                        record = fit_record  # the round's row: its best fit
                else:
                    # Imitation selection: the last fit of the round with the lowest final validation loss.
                    loss = fit_record["final_val_loss"]
                    if record is None or (loss is not None and record["final_val_loss"] is not None and loss < record["final_val_loss"]):
                        record = fit_record
                        selected_state = {k: v.clone() for k, v in model.state_dict().items()}
                    self.say(f"{label}: {len(data)} samples, {fit_record['epochs']} epochs ({fit_record['stop_reason']})")
            with atomic_path(best_path) as tmp:
                torch.save(selected_state, tmp)
            self.state["rounds"].append(record)
            self.save_state()
        if config.search_generations:
            selected_state = self.search(model, selected_state, validation)
        model.load_state_dict(selected_state)
        return self.finish(model)

    def search(self, model, selected_state: dict, validation: list[int]) -> dict:
        """Closed-loop cross-entropy search around the selected parameters (resumable per generation)."""
        config = self.config
        model.load_state_dict(selected_state)
        names = [name for name, _ in model.named_parameters() if name not in SEARCH_FROZEN]
        search = self.state.setdefault("search", {"generation": 0, "generations": []})
        if "mean" not in search:
            values = model.values()
            search["mean"] = {n: values[n] for n in names}
            search["std"] = {n: config.search_sigma * max(abs(values[n]), 1.0) for n in names}
        first_field = config.train_fields + config.dagger_rounds * config.dagger_fields
        elite_count = max(2, config.search_population // 4)
        while search["generation"] < config.search_generations:
            g = search["generation"]
            rng = np.random.default_rng([config.seed, 7919, g])
            mean = np.array([search["mean"][n] for n in names])
            std = np.array([search["std"][n] for n in names])
            candidates = [mean] + [mean + std * rng.standard_normal(len(names)) for _ in range(config.search_population - 1)]
            # Widths stay positive; fresh training fields every generation, the same for all candidates.
            floor = np.array([1.0 if n.endswith("_width") else -np.inf for n in names])
            candidates = [np.maximum(c, floor) for c in candidates]
            fields = seeds.take(seeds.TRAIN, config.search_fields, first_field + g * config.search_fields)
            scores = []
            for candidate in candidates:
                self._set_values(model, dict(zip(names, candidate.tolist())))
                score = closed_loop(model, fields, config.env, self.executor, config.robots)
                scores.append((score["success_rate"], -score["collision_rate"]))
            order = sorted(range(len(candidates)), key=lambda i: scores[i], reverse=True)
            elite = np.array([candidates[i] for i in order[:elite_count]])
            search["mean"] = dict(zip(names, elite.mean(axis=0).tolist()))
            search["std"] = dict(zip(names, np.maximum(elite.std(axis=0), 0.2 * std).tolist()))
            search["generations"].append({"generation": g, "best_success_rate": scores[order[0]][0],
                                          "mean_candidate_success_rate": scores[0][0],
                                          "elite_success_rate": float(np.mean([scores[i][0] for i in order[:elite_count]]))})
            search["generation"] = g + 1
            self.save_state()
            self.say(f"search generation {g}: best {scores[order[0]][0]:.0%}, mean candidate {scores[0][0]:.0%} on {len(fields)} training fields")
        self._set_values(model, search["mean"])
        score = closed_loop(model, validation, config.env, self.executor, config.robots)
        self.state["candidates"].append({"round": "search", **score})
        self.say(f"search result: validation success {score['success_rate']:.0%} collision {score['collision_rate']:.0%}")
        best = self.state["best"]
        if (score["success_rate"], -score["collision_rate"]) > (best["success_rate"], -best["collision_rate"]):
            self.state["best"] = {"round": "search", "success_rate": score["success_rate"], "collision_rate": score["collision_rate"]}
            selected_state = {k: v.clone() for k, v in model.state_dict().items()}
        self.save_state()
        return selected_state

    @staticmethod
    def _set_values(model, values: dict[str, float]) -> None:
        with torch.no_grad():
            for name, value in values.items():
                getattr(model, name).fill_(value)

    def finish(self, model) -> dict[str, Any]:
        directory = self.directory
        if hasattr(model, "recipe"):  # the checkpoint records how it was trained
            model.recipe = {"train_fnn_config": to_dict(self.config), "selected": self.state.get("best"),
                            "candidates": self.state.get("candidates", [])}
        model.save(directory / "model.pt")
        table = model.to_table()
        write_text(directory / "parameters.txt", table + "\n")
        print(table)
        data = Dataset.concatenate(Dataset.load(p) for p in sorted((directory / "datasets").glob("round_*.npz")))
        write_json(directory / "dataset_summary.json", {"all_rounds": data.summary(),
                                                         "rounds": [json.loads(p.with_suffix(".json").read_text())["summary"]
                                                                    for p in sorted((directory / "datasets").glob("round_*.npz"))]})
        write_selection(directory, self.state)
        plot_training_curve(directory, self.state, self.config.fit.loss)
        if self.state.get("candidates"):
            plot_learning_curve(directory / "learning_curve.png", self.state["candidates"])
        if not self.config.test_fields:
            return {}
        evaluation = self.evaluate(model)
        write_json(directory / "evaluation.json", evaluation)
        write_text(directory / "evaluation.md", evaluation_table(evaluation))
        print(evaluation_table(evaluation))
        return evaluation

    def evaluate(self, model) -> dict[str, Any]:
        """The short held-out evaluation: the trained FNN vs the Table 2 FNN and the fuzzy controller."""
        from fnn_torch import FuzzyController
        from fnn_torch.fnn import FuzzyNeuralNetwork

        test = seeds.take(seeds.TEST, self.config.test_fields)
        rows = {"trained FNN": closed_loop(model, test, self.config.env, self.executor),
                "FNN, Table 2 (untrained)": closed_loop(FuzzyNeuralNetwork.from_table2(), test, self.config.env, self.executor),
                "fuzzy controller (Table 2, centroid)": closed_loop(FuzzyController.from_table2(), test, self.config.env,
                                                                    self.executor)}
        if self.config.model == "behaviour":
            rows["behaviour design (untrained)"] = closed_loop(new_model("behaviour"), test, self.config.env, self.executor)
        if self.config.model == "grid":
            start = new_model("grid", self.config.env.observation, self.config.distance_sets, self.config.steering_memory,
                              self.config.behind_set)
            rows["same structure, Table 2 start (untrained)"] = closed_loop(start, test, self.config.env, self.executor)
        return {"fields": f"seeds.TEST[0:{len(test)}]", "model": self.config.model, "preset": self.config.preset, "results": rows}


def evaluation_table(evaluation: dict[str, Any]) -> str:
    lines = [f"Held-out evaluation on {evaluation['fields']} (model {evaluation['model']}, preset {evaluation['preset']}):", "",
             "| controller | success | collision | timeout |", "|---|---|---|---|"]
    for name, row in evaluation["results"].items():
        lines.append(f"| {name} | {row['success_rate']:.0%} | {row['collision_rate']:.0%} | {row['timeout_rate']:.0%} |")
    return "\n".join(lines) + "\n"


def write_selection(directory: Path, state: dict[str, Any]) -> None:
    rows = state.get("candidates") or state["rounds"]
    if not rows:
        return
    fields = sorted({key for row in rows for key in row}, key=lambda k: (k != "round", k))
    with atomic_path(directory / "selection.csv") as tmp, open(tmp, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)


def plot_training_curve(directory: Path, state: dict[str, Any], loss: str = "normalised") -> None:
    """training_curve.png: training and validation loss (in the run's loss units) over all epochs of all rounds."""
    from fnn_torch.training import LOSSES
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    history = state["history"]
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(np.arange(1, len(history["train_loss"]) + 1), history["train_loss"], label="training loss")
    if history["val_loss"]:
        ax.plot(np.arange(1, len(history["val_loss"]) + 1), history["val_loss"], label="validation loss")
    for start in history["round_starts"][1:]:
        ax.axvline(start, color="gray", lw=0.8, ls="--")
    ax.set_yscale("log")
    ax.set_xlabel("epoch (all rounds; dashed lines: a new DAgger round)")
    ax.set_ylabel(LOSSES[loss])
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    with atomic_path(directory / "training_curve.png") as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)


def _stage_label(label: str) -> str:
    """A candidate's x label: the start, imitation (round 0) or a DAgger round, with "/s" for fit seed s > 0."""
    if label in ("table2", "design", "initial"):
        return "start"
    round_index, _, fit_seed = label.partition("/")
    if not round_index.isdigit():
        return label
    return ("imitation" if round_index == "0" else f"DAgger {round_index}") + (f"/{fit_seed}" if fit_seed else "")


def plot_learning_curve(path: Path, candidates: list[dict[str, Any]]) -> None:
    """Closed-loop validation success (and collisions) of each candidate: the start, each round, the search."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [str(c["round"]) + (f"/{c['fit_seed']}" if c.get("fit_seed") else "") for c in candidates]
    x = np.arange(len(candidates))
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(x, [100 * c["success_rate"] for c in candidates], "o-", label="success")
    ax.plot(x, [100 * c["collision_rate"] for c in candidates], "s--", label="collision")
    # Rotated from 8 labels on: "imitation" and "DAgger k" side by side overlap at this width.
    ax.set_xticks(x, [_stage_label(lab) for lab in labels], **({"rotation": 45, "fontsize": 8, "ha": "right"} if len(labels) > 7 else {}))
    ax.set_ylabel(f"% of {candidates[0].get('episodes', '')} validation fields")
    ax.set_ylim(0, 100)
    ax.set_title("closed-loop success vs training stage")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = training_parser("train-fnn", "Train an FNN by imitating the planning expert (see the presets in the module docs).",
                             DEFAULT_CONFIG, "--set preset=paper or --set train_fields=80",
                             "continue the run in DIR from its checkpoints (its config is reused)")
    add_backend_flags(parser, "the fields of expert data, DAgger collection, closed-loop selection, search and evaluation")

    def body() -> int:
        args = parser.parse_args(argv)
        torch.set_num_threads(1)
        if args.resume:
            run_dir = Path(args.resume)
            if not (run_dir / "config.yaml").exists():
                raise UsageError(f"--resume {run_dir}: not a train-fnn run directory (no config.yaml)")
            if args.overrides or args.env_config:
                raise UsageError("--resume continues a run with its own config; --set and --env-config cannot change it")
            config = resumed_config(run_dir)
        else:
            config = load_config(TrainFNNConfig, args.config, args.overrides, args.env_config)
            run_dir = new_run_dir(args.out, "fnn")
            write_yaml(run_dir / "config.yaml", to_dict(config))
        print(f"train-fnn: run directory {run_dir}", file=sys.stderr)
        start = time.perf_counter()
        try:
            with open_executor(backend_from_args(args)) as executor:
                Run(run_dir, config, executor).execute()
        except KeyboardInterrupt:
            print(f"\ntrain-fnn: interrupted; resume with: train-fnn --resume {run_dir}", file=sys.stderr)
            raise
        print(f"train-fnn: done in {time.perf_counter() - start:.0f} s; model: {run_dir / 'model.pt'}", file=sys.stderr)
        return 0

    return run_cli("train-fnn", body)


if __name__ == "__main__":
    raise SystemExit(main())
