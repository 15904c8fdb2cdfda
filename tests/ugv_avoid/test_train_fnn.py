"""Imitation datasets and the train-fnn CLI: artefacts, determinism, resume, bad input."""

import contextlib
import json

import numpy as np
import pytest
import torch
import yaml

import ugv_avoid.train_fnn as train_fnn
from fnn_torch.training import TrainingConfig
from ugv_avoid import seeds
from ugv_avoid.controllers import load_fnn
from ugv_avoid.datasets import Dataset, collect_expert, collect_on_policy

TINY = ["--set", "train_fields=3", "--set", "dagger_fields=2", "--set", "dagger_rounds=1", "--set", "validation_fields=2",
        "--set", "test_fields=2", "--set", "fit.epochs=12", "--set", "checkpoint_every=4", "--set", "progress=false",
        "--set", "env={sensors: ideal}"]


def run_dir_of(parent):
    (run,) = [p for p in parent.iterdir() if p.is_dir()]
    return run


def test_expert_dataset_is_byte_identical_for_the_same_seeds(tmp_path):
    field_seeds = seeds.take(seeds.TRAIN, 3)
    first = collect_expert(field_seeds, {"sensors": "realistic"}, dart_noise_deg=5.0, progress=False)
    second = collect_expert(field_seeds, {"sensors": "realistic"}, dart_noise_deg=5.0, progress=False)
    first.save(tmp_path / "a.npz", {"seeds": field_seeds})
    second.save(tmp_path / "b.npz", {"seeds": field_seeds})
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
    loaded = Dataset.load(tmp_path / "a.npz")
    assert np.array_equal(loaded.observations, first.observations) and len(loaded) > 100
    assert set(np.unique(loaded.seeds)) == set(field_seeds)
    assert np.all(np.abs(loaded.labels_deg) <= 80.0)
    metadata = json.loads((tmp_path / "a.json").read_text())
    assert metadata["seeds"] == field_seeds and "package_version" in metadata and metadata["summary"]["samples"] == len(first)
    # DART perturbs what is executed, not the labels: the previous executed deflection differs from the label.
    assert not np.allclose(loaded.previous_deg[1:], loaded.labels_deg[:-1])


def test_on_policy_rollout_is_labelled_by_the_replanning_expert():
    class Straight:  # drives straight into whatever is ahead (a batched controller, as DAgger's drivers are)
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            return np.zeros((len(obs), 1), dtype=np.float32), state

    data, outcomes = collect_on_policy(Straight(), seeds.take(seeds.TRAIN, 2), {"sensors": "ideal"}, progress=False)
    assert len(outcomes) == 2 and len(data) > 0
    assert np.all(data.previous_deg == 0.0)
    assert np.any(np.abs(data.labels_deg) > 5.0), "the expert should correct a straight-driving robot"


def test_corrupt_dataset_names_the_file(tmp_path):
    path = tmp_path / "broken.npz"
    path.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="broken.npz: not a dataset"):
        Dataset.load(path)


def test_tiny_end_to_end_run_writes_every_artefact(tmp_path, capsys):
    """The default recipe end to end: sensed-map teacher data on the route observation, a DAgger round labelled
    by the sensed teacher, every row with the teacher's scores of each candidate TG and the fit on its costs,
    closed-loop selection from the Table 2 start, the learning curve, the checkpoint's record of its origin and
    recipe."""
    assert train_fnn.main([*TINY, "--out", str(tmp_path)]) == 0
    run = run_dir_of(tmp_path)
    for name in ("config.yaml", "dataset_summary.json", "training_curve.png", "learning_curve.png", "parameters.txt",
                 "model.pt", "model.yaml", "selection.csv", "evaluation.json", "evaluation.md", "datasets/round_0.npz",
                 "datasets/round_1.npz"):
        assert (run / name).exists(), name
    evaluation = json.loads((run / "evaluation.json").read_text())
    assert set(evaluation["results"]) >= {"trained FNN", "same structure, Table 2 start (untrained)", "FNN, Table 2 (untrained)",
                                          "fuzzy controller (Table 2, centroid)"}
    rounds = [json.loads((run / "datasets" / f"round_{k}.json").read_text()) for k in (0, 1)]
    assert rounds[0]["config"]["preset"] == "sensed" and rounds[1]["kind"] == "dagger"
    assert (run / "selection.csv").read_text().splitlines()[1].startswith("table2")
    for k in (0, 1):  # cost-sensitive imitation: the teacher scored every candidate TG of every row
        data = Dataset.load(run / "datasets" / f"round_{k}.npz")
        assert data.scored and data.candidate_costs(1.0, 0.3).shape == (len(data), 33)
    model = load_fnn(run / "model.pt")
    assert type(model).__name__ == "GridFNN" and model.observation == "route"
    assert model.recipe["train_fnn_config"]["teacher"] == "sensed" and model.recipe["train_fnn_config"]["train_fields"] == 3
    assert model.recipe["train_fnn_config"]["fit"]["cost_weight"] == 1.0
    assert [c["round"] for c in model.recipe["candidates"]] == ["table2", 0, 1]
    checkpoint = torch.load(run / "model.pt", weights_only=True)
    assert checkpoint["origin"]["parameters"] == "table2"
    assert float(checkpoint["origin"]["initial_values"]["mid_centre"][0]) == 50.0
    action, _ = model.predict(np.array([50.0, 60.0, 70.0, 80.0, 90.0, 10.0]))
    assert action.shape == (1,) and -1.0 <= action[0] <= 1.0
    assert "c_M" in capsys.readouterr().out  # the learned parameters are printed


def test_several_fit_seeds_per_round_are_each_a_candidate_and_the_best_is_kept(tmp_path):
    """fit_seeds: each round fits its data several times (other seeds), every fit is judged closed-loop, and the
    kept model is the best candidate's own fit (seed 0 stays the round's learning-curve checkpoint)."""
    args = [*TINY, "--set", "fit_seeds=2", "--set", "test_fields=0", "--set", "validation_fields=3", "--out", str(tmp_path)]
    assert train_fnn.main(args) == 0
    run = run_dir_of(tmp_path)
    model = load_fnn(run / "model.pt")
    candidates = model.recipe["candidates"]
    assert [(c["round"], c.get("fit_seed")) for c in candidates] == [("table2", None), (0, 0), (0, 1), (1, 0), (1, 1)]
    fits = {(k, s): run / "checkpoints" / (f"fitted_round_{k}.pt" if s == 0 else f"fit_seeds/fitted_round_{k}_{s}.pt")
            for k in (0, 1) for s in (0, 1)}
    states = {key: torch.load(path, weights_only=True)["model_state"] for key, path in fits.items()}
    # The two seeds fit the same data to different parameters.
    assert not torch.equal(states[(0, 0)]["rule_outputs"], states[(0, 1)]["rule_outputs"])
    best = model.recipe["selected"]
    scores = [(c["success_rate"], -c["collision_rate"]) for c in candidates]
    assert (best["success_rate"], -best["collision_rate"]) == max(scores)
    if best["round"] != "table2":
        kept = torch.load(run / "model.pt", weights_only=True)["state_dict"]
        assert torch.equal(kept["rule_outputs"], states[(best["round"], best["fit_seed"])]["rule_outputs"])
    assert (run / "learning_curve.png").exists()


def test_behind_weight_weighs_the_rows_whose_bearing_points_behind_the_robot(tmp_path, monkeypatch):
    """behind_weight: the fit's sample weights are behind_weight where |theta| > 90 deg and 1 elsewhere."""
    import fnn_torch.training as training

    seen = []
    real_fit = training.fit

    def recording_fit(model, inputs, targets, **kwargs):
        seen.append((inputs.clone(), kwargs.get("weights")))
        return real_fit(model, inputs, targets, **kwargs)

    monkeypatch.setattr(training, "fit", recording_fit)
    args = [*TINY, "--set", "dagger_rounds=0", "--set", "test_fields=0", "--set", "behind_weight=4", "--out", str(tmp_path)]
    assert train_fnn.main(args) == 0
    ((inputs, weights),) = seen
    behind = inputs[:, 5].abs() > 90.0
    assert torch.equal(weights, torch.where(behind, 4.0, 1.0).to(inputs.dtype))
    assert load_fnn(run_dir_of(tmp_path) / "model.pt").recipe["train_fnn_config"]["behind_weight"] == 4.0


def test_paper_field_episodes_join_every_round_with_their_own_training_noise_seeds(tmp_path):
    from ugv_avoid.datasets import paper_field_seed

    args = [*TINY, "--set", "paper_field_episodes=1", "--set", "test_fields=0", "--set", "validation_fields=1",
            "--set", "fit.epochs=2", "--out", str(tmp_path)]
    assert train_fnn.main(args) == 0
    run = run_dir_of(tmp_path)
    for k in (0, 1):
        meta = json.loads((run / "datasets" / f"round_{k}.json").read_text())
        noise = seeds.TRAIN[train_fnn.PAPER_NOISE_OFFSET + k]
        assert meta["seeds"][-1] == paper_field_seed(noise) == -1 - noise
        data = Dataset.load(run / "datasets" / f"round_{k}.npz")
        assert (data.seeds == -1 - noise).sum() > 5  # the paper field's rows, labelled like any other
    # The paper field with another noise seed is another episode on the same layout.
    a = collect_expert([paper_field_seed(1)], {"sensors": "realistic"}, teacher="sensed", progress=False)
    b = collect_expert([paper_field_seed(2)], {"sensors": "realistic"}, teacher="sensed", progress=False)
    assert not np.array_equal(a.observations[:20], b.observations[:20])
    assert np.allclose(a.observations[0, 5], b.observations[0, 5], atol=10.0)  # same start and goal: bearings alike


def test_anchored_preset_still_trains_the_behaviour_design(tmp_path, capsys):
    assert train_fnn.main([*TINY, "--set", "preset=anchored", "--set", "dagger_rounds=0", "--set", "test_fields=0",
                           "--out", str(tmp_path)]) == 0
    model = load_fnn(run_dir_of(tmp_path) / "model.pt")
    assert type(model).__name__ == "BehaviourFusionFNN"
    assert "side_free_gain" in capsys.readouterr().out


def test_paper_preset_trains_the_26_parameter_fnn_and_prints_table3_layout(tmp_path, capsys):
    args = [*TINY, "--set", "preset=paper", "--set", "fit.epochs=5", "--set", "fit.loss=degrees", "--out", str(tmp_path)]
    assert train_fnn.main(args) == 0
    run = run_dir_of(tmp_path)
    config = yaml.safe_load((run / "config.yaml").read_text())
    assert config["preset"] == "paper" and config["fit"]["loss"] == "degrees"
    state = torch.load(run / "checkpoints" / "fit_round_0.pt", weights_only=False)
    assert state["config"]["loss"] == "degrees"
    model = load_fnn(run / "model.pt")
    assert sum(p.numel() for p in model.parameters()) == 26
    assert "c11" in capsys.readouterr().out and "c11" in (run / "parameters.txt").read_text()


class Interrupt:
    """Patch train_fnn.atomic_path so that Ctrl-C arrives right after the first fit checkpoint of round 1."""

    def __init__(self, real):
        self.real, self.fired = real, False

    @contextlib.contextmanager
    def __call__(self, path):
        with self.real(path) as tmp:
            yield tmp
        if not self.fired and path.name == "fit_round_1.pt":
            self.fired = True
            raise KeyboardInterrupt


def test_resume_after_ctrl_c_equals_an_uninterrupted_run(tmp_path, monkeypatch):
    whole, broken = tmp_path / "whole", tmp_path / "broken"
    assert train_fnn.main([*TINY, "--out", str(whole)]) == 0
    interrupt = Interrupt(train_fnn.atomic_path)
    monkeypatch.setattr(train_fnn, "atomic_path", interrupt)
    assert train_fnn.main([*TINY, "--out", str(broken)]) == 130
    assert interrupt.fired and not (run_dir_of(broken) / "model.pt").exists()
    monkeypatch.undo()
    assert train_fnn.main(["--resume", str(run_dir_of(broken))]) == 0
    reference = torch.load(run_dir_of(whole) / "model.pt", weights_only=True)["state_dict"]
    resumed = torch.load(run_dir_of(broken) / "model.pt", weights_only=True)["state_dict"]
    assert reference.keys() == resumed.keys() and all(torch.equal(reference[k], resumed[k]) for k in reference)
    assert (run_dir_of(whole) / "selection.csv").read_text() == (run_dir_of(broken) / "selection.csv").read_text()


@pytest.mark.parametrize("args, message", [
    (["--set", "preset=papr"], "--set preset=papr: preset: unknown train-fnn preset 'papr' \\(did you mean 'paper'\\?\\)"),
    (["--set", "train_feilds=3"], "--set train_feilds=3: unknown config key 'train_feilds' \\(did you mean 'train_fields'\\?\\)"),
    (["--set", "train_fields=0"], "train_fields: must be >= 1"),
    (["--set", "fit.loss=mse"], "fit.loss: unknown value 'mse'"),
    (["--set", "behind_weight=0"], "behind_weight: must be in"),
    (["--set", "env={step_lenght_m: 0.1}"], "step_lenght_m"),
    (["--config", "/nonexistent.yaml"], "cannot read config file"),
    (["--resume", "/nonexistent"], "not a train-fnn run directory"),
    (["--bogus"], "unrecognized arguments"),
])
def test_bad_config_exits_2_with_one_line(args, message, capsys, tmp_path):
    assert train_fnn.main([*args, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("train-fnn: error:")
    import re

    assert re.search(message, err), err


def test_the_presets_are_yaml_files_and_sensed_is_the_default():
    from ugv_common.config import from_dict
    from ugv_common.resources import preset_names

    assert preset_names("train_fnn") == ["adam", "anchored", "dagger", "paper", "sensed"]
    assert from_dict(train_fnn.TrainFNNConfig, {"preset": "sensed"}) == train_fnn.TrainFNNConfig()
    assert (train_fnn.TrainFNNConfig().teacher, train_fnn.TrainFNNConfig().env.observation) == ("sensed", "route")
    paper = from_dict(train_fnn.TrainFNNConfig, {"preset": "paper", "fit": {"epochs": 5}})
    assert (paper.model, paper.dagger_rounds, paper.selection) == ("paper", 0, "imitation")
    # The older presets say that they imitate the true-map expert on the standard observation.
    assert (paper.teacher, paper.env.observation, paper.fit_from_start) == ("true_map", "standard", False)
    assert (paper.fit.preset, paper.fit.optimizer, paper.fit.learning_rate, paper.fit.epochs) == ("paper", "sgd", 0.001, 5)
    # The env is typed and parsed once; a mapping changes the training default (random fields) key by key.
    config = from_dict(train_fnn.TrainFNNConfig, {"env": {"sensors": "ideal"}})
    assert (config.env.scenario, config.env.sensors) == ("random", "ideal")


def test_sensed_teacher_rows_and_scores_do_not_depend_on_the_number_of_robots():
    field_seeds = seeds.take(seeds.TRAIN, 3)
    settings = dict(teacher="sensed", dart_noise_deg=8.0, score=True, progress=False)
    few = collect_expert(field_seeds, {"observation": "memory"}, robots=1, **settings)
    many = collect_expert(field_seeds, {"observation": "memory"}, robots=3, **settings)
    for name in ("observations", "previous_deg", "labels_deg", "seeds", "steps", "candidate_cost_m", "candidate_clear"):
        assert np.array_equal(getattr(few, name), getattr(many, name)), name
    assert few.candidate_cost_m.shape == (len(few), 33) and set(np.unique(few.candidate_clear)) <= {0, 1, 2}
    # The teacher's own choice is never a touching motion when a clear one exists.
    grid = np.linspace(-80.0, 80.0, 33)
    chosen = np.abs(grid[None, :] - few.labels_deg[:, None]).argmin(axis=1)
    has_clear = (few.candidate_clear > 0).any(axis=1)
    assert np.mean(few.candidate_clear[np.arange(len(few)), chosen][has_clear] > 0) > 0.95


def test_the_sensed_teachers_settings_reach_the_teachers_that_label():
    from ugv_common.config import from_dict
    from ugv_gym.sensed_expert import SensedExpertConfig

    field_seeds = seeds.take(seeds.TRAIN, 2)
    settings = dict(teacher="sensed", score=True, progress=False, robots=2)
    default = collect_expert(field_seeds, {"observation": "memory"}, **settings)
    same = collect_expert(field_seeds, {"observation": "memory"}, teacher_config=SensedExpertConfig(), **settings)
    wider = collect_expert(field_seeds, {"observation": "memory"}, teacher_config=SensedExpertConfig(margin_m=0.3), **settings)
    assert np.array_equal(default.labels_deg, same.labels_deg)
    assert len(wider) != len(default) or not np.array_equal(wider.candidate_cost_m, default.candidate_cost_m)
    config = from_dict(train_fnn.TrainFNNConfig, {"env": {"observation": "memory"}, "teacher_config": {"max_range_cm": 100}})
    assert config.teacher_config == SensedExpertConfig(max_range_cm=100.0)
    with pytest.raises(ValueError, match="teacher_config.max_range_cm"):
        from_dict(train_fnn.TrainFNNConfig, {"teacher_config": {"max_range_cm": -1}})
    with pytest.raises(ValueError, match="teacher_config: settings of the sensed-map teacher"):
        from_dict(train_fnn.TrainFNNConfig, {"teacher": "true_map", "fit": {"cost_weight": 0.0}, "teacher_config": {"margin_m": 0.2}})


@pytest.mark.parametrize("name, value", [("margin_m", 0.15), ("cell_m", 0.1), ("lookahead_m", 0.5), ("join_m", 0.3)])
def test_a_teacher_planning_other_routes_than_the_route_input_is_refused(name, value):
    # Labels from routes the learner's theta does not show contradict it (README, "A better teacher": 92%).
    from ugv_common.config import from_dict

    with pytest.raises(ValueError, match=rf"^teacher_config.{name}: {value} plans other routes than the route observation"):
        from_dict(train_fnn.TrainFNNConfig, {"teacher_config": {name: value}})
    # The same teacher is fine for a learner that reads no route, and the safety filter's settings for either.
    assert getattr(from_dict(train_fnn.TrainFNNConfig, {"env": {"observation": "memory"}, "teacher_config": {name: value}}).teacher_config, name) == value
    assert from_dict(train_fnn.TrainFNNConfig, {"teacher_config": {"extend_m": 0.1, "safety_m": 0.05}}).teacher_config.extend_m == 0.1


def test_candidate_costs_are_relative_to_the_best_and_fall_toward_the_way_out():
    # One state: cost-to-go falling to the right; the middle five candidates touch, two more only lack the margin.
    cost_to_go = np.linspace(3.0, 2.0, 33, dtype=np.float32)[None]
    clear = np.full((1, 33), 2, dtype=np.int8)
    clear[0, 14:19] = 0
    clear[0, [13, 19]] = 1
    data = Dataset(np.zeros((1, 6), np.float32), np.zeros(1, np.float32), np.zeros(1, np.float32), np.zeros(1, np.int64),
                   np.zeros(1, np.int32), cost_to_go, clear)
    costs = data.candidate_costs(touch_m=1.0, margin_m=0.3)[0]
    assert costs.min() == 0.0 and costs.argmin() == 32  # the cheapest route, clear
    assert costs[13] - costs[12] == pytest.approx(0.3 - 1.0 / 32, abs=1e-6)  # the margin penalty
    assert costs[16] > costs[15] > costs[14] > costs[13]  # inside the touching run the cost falls toward its edges
    assert costs[16] > costs[17] > costs[18] > costs[19]
    with pytest.raises(ValueError, match="holds no candidate scores"):
        Dataset.empty().candidate_costs(1.0, 0.3)


def test_coached_labels_take_the_side_the_inputs_favour_within_the_margin():
    """Imitation by coaching: a turn toward the side the learner's inputs call blocked, with an obstacle
    ahead, becomes the cheapest turn to the freer side when that costs at most the margin more; other
    labels stay the teacher's."""
    grid = np.linspace(-80.0, 80.0, 33)
    cost = np.where(grid == -60, 2.0, np.where(grid == 60, 2.2, np.where(grid == 40, 2.25, 3.0)))
    cost = np.tile(cost, (8, 1)).astype(np.float32)
    clear = np.full((8, 33), 2, dtype=np.int8)
    clear[1, grid > 0] = 1  # the freer side is clear only without the safety margin
    blocked_left = [20, 20, 100, 100, 100, 0]
    observations = np.array([blocked_left, blocked_left, [100, 100, 40, 100, 100, 30], blocked_left, [100, 100, 100, 20, 20, 0],
                             [60, 60, 30, 62, 62, -30], [20, 80, 100, 100, 100, 0], blocked_left], np.float32)
    labels = np.array([-60, -60, -60, 0, -60, 60, -60, -15], np.float32)
    data = Dataset(observations, np.zeros(8, np.float32), labels, np.zeros(8, np.int64), np.zeros(8, np.int32), cost, clear)
    # right freer: coached to the right; only margin-less clear there: kept; a tie: the bearing (right)
    # decides; straight on: kept; already on the freer side: kept; within the tie the bearing says left:
    # coached left; nothing within 50 cm ahead: kept; a mild turn: kept.
    assert data.coached_labels(0.3).tolist() == [60, -60, 60, 0, -60, -60, -60, -15]
    assert data.coached_labels(0.1).tolist() == [-60, -60, -60, 0, -60, -60, -60, -15]  # the right turn costs 0.2 more
    assert data.coached_labels(0.3, tie_cm=0.0)[5] == 60  # without a tie band, right (62 cm) is freer
    with pytest.raises(ValueError, match="holds no candidate scores"):
        Dataset.empty().coached_labels(0.3)
    with pytest.raises(ValueError, match="margin_m"):
        data.coached_labels(-0.1)
    with pytest.raises(ValueError, match="coach_margin_m"):
        train_fnn.TrainFNNConfig(teacher="true_map", fit=TrainingConfig(cost_weight=0.0), coach_margin_m=0.3)


def test_coaching_toward_the_steering_memory_takes_the_side_the_learner_is_turning_to():
    """coach_side: memory: the side is the learner's own steering memory's (m from the previous deflections
    of each episode), not the inputs'; a memory within the tie of straight coaches nothing."""
    grid = np.linspace(-80.0, 80.0, 33)
    cost = np.tile(np.where(np.abs(grid) == 60, 2.0, 3.0), (5, 1)).astype(np.float32)
    clear = np.full((5, 33), 2, dtype=np.int8)
    ahead = [100, 100, 30, 100, 100, 0]  # both sides equally free: the inputs' rule takes the bearing's side
    observations = np.array([ahead] * 5, np.float32)
    previous = np.array([0, 40, -80, 2, 30], np.float32)  # turns executed before each row (rows are one episode)
    labels = np.array([60, 60, 60, -60, 60], np.float32)
    data = Dataset(observations, previous, labels, np.zeros(5, np.int64), np.arange(5, dtype=np.int32), cost, clear)
    memory = data.inputs(0.75)[:, 6]
    assert np.allclose(memory, [0.0, 10.0, -12.5, -8.875, 0.84375])  # none, right, left, left, within the tie
    assert data.coached_labels(0.3, memory_decay=0.75).tolist() == [60, 60, -60, -60, 60]
    assert data.coached_labels(0.3).tolist() == labels.tolist()  # the inputs' rule: a tie, the bearing 0 has no side
    with pytest.raises(ValueError, match="coach_side: 'memory' .* needs steering_memory: true"):
        train_fnn.TrainFNNConfig(coach_margin_m=0.3, coach_side="memory")
    for name in ("steering_memory", "behind_set"):
        with pytest.raises(ValueError, match=f"{name}: a structure of the grid model"):
            train_fnn.TrainFNNConfig(model="behaviour", **{name: True})


def recorded_in(recorded, loaded) -> bool:
    """Every key of `recorded` holds the same value in `loaded` (which may hold more), recursively."""
    if isinstance(recorded, dict):
        return isinstance(loaded, dict) and all(k in loaded and recorded_in(v, loaded[k]) for k, v in recorded.items())
    return recorded == loaded


@pytest.mark.parametrize("model, recipe, observation, exact", [
    ("fnn", "configs/train_fnn_shipped.yaml", "route", True),
    # Trained before the config grew keys (steering_memory, teacher_config, reward.smoothness, ...), which
    # its recipe therefore does not record; the ones it records are what its recipe file loads to.
    ("fnn_memory", "models/fnn_memory/train_config.yaml", "memory", False),
])
def test_the_shipped_fnns_are_the_results_of_their_recipes(model, recipe, observation, exact):
    """Each shipped learned FNN starts from Table 2, reads the observation it was trained on, and records the
    train-fnn config that the recipe file in the repository loads to."""
    from pathlib import Path

    from ugv_avoid.cli import load_config
    from ugv_common.config import from_dict, to_dict

    root = Path(__file__).resolve().parents[2]
    path = root / "models" / model / "model.pt"
    checkpoint = torch.load(path, weights_only=True)
    assert checkpoint["origin"]["parameters"] == "table2" and checkpoint["observation"] == observation
    shipped = load_fnn(path)
    assert shipped.observation == observation and shipped.recipe["train_fnn_config"]["env"]["observation"] == observation
    loaded = to_dict(load_config(train_fnn.TrainFNNConfig, root / recipe))
    recorded = shipped.recipe["train_fnn_config"]
    if exact:  # keys added since (at their defaults, which change nothing) are filled in by the current schema
        assert loaded == to_dict(from_dict(train_fnn.TrainFNNConfig, recorded))
    else:
        assert recorded_in(recorded, loaded)


def test_a_run_written_before_the_behind_sets_resumes_with_its_own_structure(tmp_path):
    """A run's config.yaml holds every key of its time; one written before `behind_set` existed built the
    clipped-bearing model, and --resume rebuilds that one, not the new default."""
    import yaml

    from ugv_common.config import to_dict

    document = to_dict(train_fnn.TrainFNNConfig())
    (tmp_path / "new").mkdir()
    (tmp_path / "new" / "config.yaml").write_text(yaml.safe_dump(document))
    assert train_fnn.resumed_config(tmp_path / "new").behind_set is True
    del document["behind_set"]
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "config.yaml").write_text(yaml.safe_dump(document))
    old = train_fnn.resumed_config(tmp_path / "old")
    assert old.behind_set is False and old == train_fnn.TrainFNNConfig(behind_set=False)
