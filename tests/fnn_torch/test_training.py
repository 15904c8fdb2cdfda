"""fit(): it learns Table 3 from Table 2, is deterministic, resumes exactly, honours frozen and anchored parameters."""

import dataclasses

import numpy as np
import pytest
import torch

from fnn_torch import FitState, FuzzyNeuralNetwork, fit
from fnn_torch.training import LOSSES, PRESETS, loss_fn


@pytest.fixture(scope="module")
def table3_labels():
    rng = np.random.default_rng(0)
    inputs = torch.tensor(np.column_stack([rng.uniform(0, 100, (1500, 5)), rng.uniform(-80, 80, 1500)]),
                          dtype=torch.float32)
    with torch.no_grad():
        targets = FuzzyNeuralNetwork.from_table3()(inputs)
    return inputs, targets


def distance(model: FuzzyNeuralNetwork, other: FuzzyNeuralNetwork) -> float:
    ours, theirs = model.parameter_values(), other.parameter_values()
    return float(np.sqrt(sum((ours[name] - theirs[name]) ** 2 for name in ours)))


def parameters_of(model) -> dict:
    return {name: tensor.clone() for name, tensor in model.state_dict().items()}


def test_training_on_table3_labels_from_table2_moves_toward_table3_and_reduces_the_loss(table3_labels):
    inputs, targets = table3_labels
    model, table3 = FuzzyNeuralNetwork.from_table2(), FuzzyNeuralNetwork.from_table3()
    start = distance(model, table3)
    result = fit(model, inputs, targets, preset="adam", epochs=150, progress=False)
    history = result.history
    assert len(history["train_loss"]) == len(history["val_loss"]) == 150
    assert history["train_loss"][-1] < 0.01 * history["train_loss"][0]
    assert history["val_loss"][result.best_epoch - 1] == min(history["val_loss"])
    assert distance(model, table3) < 0.7 * start
    values = model.parameter_values()
    # The bearing centres and outputs are identifiable and land on Table 3. (The distance shoulders are
    # not: normalisation leaves N/(N+F) unchanged along some directions, so they only approach it.)
    for name in ("c61", "c62", "c63", "c64", "c65", "w1", "w2", "w3", "w4", "w5"):
        assert values[name] == pytest.approx(table3.parameter_values()[name], abs=0.05), name
    with torch.no_grad():
        assert loss_fn(model(inputs), targets) < 1e-3 * loss_fn(FuzzyNeuralNetwork.from_table2()(inputs), targets)


def test_the_same_seed_gives_the_same_result_and_another_seed_another(table3_labels):
    inputs, targets = table3_labels
    runs = []
    for seed in (5, 5, 6):
        model = FuzzyNeuralNetwork.from_table2()
        result = fit(model, inputs, targets, seed=seed, epochs=12, batch_size=256, progress=False)
        runs.append((parameters_of(model), result.history))
    (first, first_history), (second, second_history), (third, third_history) = runs
    assert all(torch.equal(first[name], second[name]) for name in first) and first_history == second_history
    assert first_history != third_history


def test_a_fit_resumed_from_a_callback_state_continues_exactly(table3_labels, tmp_path):
    inputs, targets = table3_labels
    options = dict(seed=3, batch_size=300, progress=False, patience=50)
    straight = FuzzyNeuralNetwork.from_table2()
    straight_result = fit(straight, inputs, targets, epochs=20, **options)

    saved = []
    interrupted = FuzzyNeuralNetwork.from_table2()
    fit(interrupted, inputs, targets, epochs=10, callback=saved.append, callback_every=5, **options)
    assert [state.epoch for state in saved] == [5, 10]
    # Through torch.save / torch.load(weights_only=True), as a checkpointing CLI would.
    torch.save(saved[-1].to_dict(), tmp_path / "fit.pt")
    state = FitState.from_dict(torch.load(tmp_path / "fit.pt", weights_only=True))

    resumed = FuzzyNeuralNetwork.from_table2()  # fresh: everything comes from the state
    resumed_result = fit(resumed, inputs, targets, epochs=20, resume=state, **options)
    assert resumed_result.history == straight_result.history
    assert resumed_result.best_epoch == straight_result.best_epoch
    straight_parameters, resumed_parameters = parameters_of(straight), parameters_of(resumed)
    assert all(torch.equal(straight_parameters[name], resumed_parameters[name]) for name in straight_parameters)


def test_the_paper_preset_is_plain_gradient_descent_stopping_at_loss_0_001(table3_labels):
    inputs, targets = table3_labels
    assert PRESETS["paper"].optimizer == "sgd" and PRESETS["paper"].learning_rate == 0.001
    assert PRESETS["paper"].epochs == 3000 and PRESETS["paper"].target_loss == 0.001
    # Table 2 is already within the paper's allowable error of Table 3's labels: it stops at once.
    result = fit(FuzzyNeuralNetwork.from_table2(), inputs, targets, preset="paper", progress=False)
    assert result.stop_reason == "target_loss" and result.state.epoch == 1
    # One epoch is one full-batch step p <- p - 0.001 * dE/dp (Eqs. 14-16).
    model, reference = FuzzyNeuralNetwork.from_table2(), FuzzyNeuralNetwork.from_table2()
    loss_fn(reference(inputs), targets * 3).backward()
    result = fit(model, inputs, targets * 3, preset="paper", epochs=1, target_loss=None, progress=False)
    assert result.stop_reason == "epochs" and result.history["val_loss"] == []
    for name, parameter in reference.named_parameters():
        expected = parameter.detach() - 0.001 * parameter.grad
        torch.testing.assert_close(model.state_dict()[name], expected, rtol=0, atol=1e-6)


def test_early_stopping_keeps_the_best_validation_parameters(table3_labels):
    inputs, targets = table3_labels
    noisy = targets + torch.randn(len(targets), generator=torch.Generator().manual_seed(0)) * 30
    model = FuzzyNeuralNetwork.from_table2(consequents="per_rule")
    result = fit(model, inputs, noisy, epochs=400, patience=15, learning_rate=1.0, progress=False)
    assert result.stop_reason == "early_stopping"
    best = result.best_epoch
    assert result.state.epoch == best + 15
    validation = result.history["val_loss"]
    assert validation[best - 1] == min(validation)
    torch.testing.assert_close(model.state_dict()["rule_outputs"], result.state.best_model_state["rule_outputs"])


def test_frozen_parameters_stay_and_an_anchor_pulls(table3_labels):
    inputs, targets = table3_labels
    table2_values = FuzzyNeuralNetwork.from_table2().parameter_values()
    frozen = ["sigma6", "w1", "w2", "w3", "w4", "w5"]
    model = FuzzyNeuralNetwork.from_table2()
    fit(model, inputs, targets, epochs=30, frozen=frozen, progress=False)
    values = model.parameter_values()
    assert all(values[name] == table2_values[name] for name in frozen)
    assert values["c63"] != table2_values["c63"]

    free = FuzzyNeuralNetwork.from_table2()
    fit(free, inputs, targets, epochs=60, progress=False)
    anchored = FuzzyNeuralNetwork.from_table2()
    anchor = {name: torch.tensor(value) for name, value in table2_values.items()}
    fit(anchored, inputs, targets, epochs=60, anchor=anchor, anchor_weight=1.0, progress=False)
    start = FuzzyNeuralNetwork.from_table2()
    assert distance(anchored, start) < 0.2 * distance(free, start)


def test_bad_arguments_are_rejected_with_a_hint(table3_labels):
    inputs, targets = table3_labels
    model = FuzzyNeuralNetwork.from_table2()
    with pytest.raises(ValueError, match=r"unknown config key 'learning_rat' \(did you mean 'learning_rate'\?\)"):
        fit(model, inputs, targets, learning_rat=0.1, progress=False)
    with pytest.raises(ValueError, match=r"preset: unknown fit preset 'sgd'; presets: \['adam', 'paper'\]"):
        fit(model, inputs, targets, preset="sgd", progress=False)
    with pytest.raises(ValueError, match="frozen: unknown key 'sigma7'"):
        fit(model, inputs, targets, frozen=["sigma7"], progress=False)
    with pytest.raises(ValueError, match="anchor and anchor_weight go together"):
        fit(model, inputs, targets, anchor={"w1": -80.0}, progress=False)
    with pytest.raises(ValueError, match=r"targets_deg \(n,\)"):
        fit(model, inputs, targets[:-1], progress=False)
    with pytest.raises(ValueError, match=r"validation_fraction: must be in \[0, 1\)"):
        fit(model, inputs, targets, validation_fraction=1.0, progress=False)
    saved = []
    fit(model, inputs, targets, epochs=2, seed=1, callback=saved.append, progress=False)
    with pytest.raises(ValueError, match="resume: the state was trained with seed 1, not 2"):
        fit(model, inputs, targets, epochs=4, seed=2, resume=saved[-1], progress=False)
    with pytest.raises(ValueError, match="resume: the state used learning_rate=0.05, not 0.1"):
        fit(model, inputs, targets, epochs=4, seed=1, learning_rate=0.1, resume=saved[-1], progress=False)


def test_the_presets_are_the_shipped_yaml_files_and_adam_is_the_default():
    from fnn_torch.training import TrainingConfig, training_config
    from ugv_common.config import load_yaml
    from ugv_common.resources import config_path, preset_names

    assert set(PRESETS) == set(preset_names("fnn/training")) == {"adam", "paper"}
    assert PRESETS["adam"] == TrainingConfig()  # the dataclass defaults are the adam preset
    assert load_yaml(config_path("fnn", "training", "paper.yaml"))["optimizer"] == "sgd"
    # A preset with overrides: the preset's values, changed key by key.
    assert training_config("paper", epochs=7) == dataclasses.replace(PRESETS["paper"], epochs=7)


# -- the readings of the paper's undefined error E ------------------------------------------------------------
def test_the_loss_readings_give_their_documented_values_on_a_hand_computed_batch():
    predicted = torch.tensor([10.0, -20.0, 0.0], dtype=torch.float64)
    target = torch.tensor([0.0, 20.0, 40.0], dtype=torch.float64)
    # errors 10, -40, -40 deg: squares 100, 1600, 1600, sum 3300, mean 1100
    assert loss_fn(predicted, target, "normalised").item() == pytest.approx(1100.0 / 6400.0)
    assert loss_fn(predicted, target).item() == pytest.approx(0.171875)  # the default is normalised
    assert loss_fn(predicted, target, "degrees").item() == pytest.approx(1100.0)
    assert loss_fn(predicted, target, "half_sse").item() == pytest.approx(1650.0)
    assert loss_fn(predicted, target, "rms").item() == pytest.approx(1100.0**0.5)
    assert loss_fn(predicted, target, "mae").item() == pytest.approx(30.0)
    # Weights 1, 1, 2: weighted squares 100 + 1600 + 3200 = 4900 over a weight of 4.
    weights = torch.tensor([1.0, 1.0, 2.0], dtype=torch.float64)
    assert loss_fn(predicted, target, "degrees", weights).item() == pytest.approx(1225.0)
    assert loss_fn(predicted, target, "half_sse", weights).item() == pytest.approx(2450.0)
    assert loss_fn(predicted, target, "rms", weights).item() == pytest.approx(35.0)
    assert loss_fn(predicted, target, "mae", weights).item() == pytest.approx(130.0 / 4)
    assert set(LOSSES) == {"normalised", "degrees", "half_sse", "rms", "mae"}
    with pytest.raises(ValueError, match="loss: unknown value 'mse'"):
        loss_fn(predicted, target, "mse")
    with pytest.raises(ValueError, match="loss: unknown value 'sse'"):
        fit(FuzzyNeuralNetwork.from_table2(), torch.zeros(2, 6), torch.zeros(2), loss="sse", progress=False)


def test_the_gradients_of_the_readings_scale_as_the_losses_do(table3_labels):
    inputs, targets = table3_labels[0][:40].double(), table3_labels[1][:40].double() + 5.0
    gradients = {}
    for loss in LOSSES:
        model = FuzzyNeuralNetwork.from_table2(dtype=torch.float64)
        loss_fn(model(inputs), targets, loss).backward()
        gradients[loss] = torch.stack([p.grad for p in model.parameters()])
    torch.testing.assert_close(gradients["degrees"], 6400.0 * gradients["normalised"])
    torch.testing.assert_close(gradients["half_sse"], len(inputs) / 2 * gradients["degrees"])
    with torch.no_grad():
        rms = loss_fn(FuzzyNeuralNetwork.from_table2(dtype=torch.float64)(inputs), targets, "rms")
    torch.testing.assert_close(gradients["rms"], gradients["degrees"] / (2 * rms))


@pytest.mark.parametrize("loss", sorted(LOSSES))
def test_an_epochs_loss_is_reported_in_the_readings_units(table3_labels, loss):
    inputs, targets = table3_labels[0][:30].double(), table3_labels[1][:30].double() + 5.0
    with torch.no_grad():
        expected = loss_fn(FuzzyNeuralNetwork.from_table2(dtype=torch.float64)(inputs), targets, loss).item()
    # Per-sample steps too small to move anything: the epoch's loss is that of the untouched model.
    model = FuzzyNeuralNetwork.from_table2(dtype=torch.float64)
    result = fit(model, inputs, targets, preset="paper", loss=loss, learning_rate=1e-10, epochs=1, batch_size=1,
                 target_loss=None, progress=False)
    assert result.history["train_loss"][0] == pytest.approx(expected, rel=1e-7)


def test_cost_at_interpolates_between_the_candidates_and_holds_beyond_them():
    from fnn_torch.training import cost_at

    candidates = torch.tensor([-10.0, 0.0, 10.0], dtype=torch.float64)
    costs = torch.tensor([[0.0, 1.0, 3.0], [2.0, 2.0, 0.0]], dtype=torch.float64)
    predicted = torch.tensor([5.0, -30.0], dtype=torch.float64)
    assert torch.allclose(cost_at(predicted, costs, candidates), torch.tensor([2.0, 2.0], dtype=torch.float64))
    predicted = torch.tensor([-2.5, 10.0], dtype=torch.float64, requires_grad=True)
    value = cost_at(predicted, costs, candidates)
    assert torch.allclose(value, torch.tensor([0.75, 0.0], dtype=torch.float64))
    value.sum().backward()
    assert torch.allclose(predicted.grad, torch.tensor([0.1, -0.2], dtype=torch.float64))  # the slopes [cost / deg]


class Constant(torch.nn.Module):
    """One deflection for every input: the smallest model that can average two answers."""

    def __init__(self):
        super().__init__()
        self.deflection = torch.nn.Parameter(torch.tensor(2.0, dtype=torch.float64))

    def forward(self, inputs):
        return self.deflection.expand(len(inputs))


def test_cost_sensitive_fit_picks_a_side_where_squared_error_averages_two():
    """Half the labels pass an obstacle on the left (-40 deg), half on the right (+40): squared error learns the
    average, straight into it; with the teacher's costs (both sides cheap, straight ahead costly) the fit leaves
    the blocked middle for a side."""
    n = 200
    inputs = torch.zeros((n, 6), dtype=torch.float64)
    targets = torch.tensor([-40.0, 40.0] * (n // 2), dtype=torch.float64)
    candidates = torch.linspace(-80.0, 80.0, 33, dtype=torch.float64)
    costs = (1.0 - (candidates.abs() - 40.0).abs() / 40.0).clamp(min=0.0)  # 0 at +-40, 1 straight ahead
    costs = (1.0 - costs).expand(n, -1).contiguous()
    settings = dict(learning_rate=0.5, epochs=400, patience=None, validation_fraction=0.0, progress=False)
    plain = Constant()
    fit(plain, inputs, targets, **settings)
    assert abs(plain.deflection.item()) < 2.0
    sensitive = Constant()
    fit(sensitive, inputs, targets, costs=costs, candidates_deg=candidates, cost_weight=5.0, **settings)
    assert abs(sensitive.deflection.item()) > 30.0
    with pytest.raises(ValueError, match="costs and cost_weight go together"):
        fit(Constant(), inputs, targets, costs=costs, candidates_deg=candidates, **settings)
    with pytest.raises(ValueError, match=r"costs must be \(n, K\)"):
        fit(Constant(), inputs, targets, costs=costs[:, :5], candidates_deg=candidates, cost_weight=1.0, **settings)
