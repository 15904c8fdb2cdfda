"""The grown FNN: its Table 2 start, the paper's FNN as its 2-set case, checkpoints that record their origin."""

import numpy as np
import pytest
import torch

from fnn_torch.fnn import FuzzyNeuralNetwork
from fnn_torch.grid_fnn import GridFNN, table2_values
from fnn_torch.parameters import FuzzyParameters


def random_inputs(count=400, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform([-5, -5, -5, -5, -5, -150], [130, 130, 130, 130, 130, 150], (count, 6))


def test_two_sets_at_the_table2_start_is_the_papers_per_rule_fnn():
    x = random_inputs()
    grid = GridFNN(2, dtype=torch.float64)
    paper = FuzzyNeuralNetwork.from_table2(consequents="per_rule", dtype=torch.float64)
    expected = paper(torch.as_tensor(x)).detach().numpy()
    assert np.allclose(grid(torch.as_tensor(x)).detach().numpy(), expected, atol=1e-10)
    assert np.allclose(grid.deflection_deg(x), expected, atol=1e-10)  # the numpy control-loop path


def test_every_starting_value_follows_table2_by_a_stated_rule():
    table2 = FuzzyParameters.table2()
    values = table2_values(3)
    assert np.array_equal(values["near_centre"], table2.near_centres) and np.array_equal(values["width"], table2.distance_widths)
    assert np.array_equal(values["mid_centre"], (table2.near_centres + table2.far_centres) / 2)  # halfway: 50
    assert np.array_equal(values["mid_width"], (table2.far_centres - table2.near_centres) / 2)  # 40
    assert set(np.unique(values["rule_outputs"])) <= set(table2.output_centres)
    model = GridFNN(3, dtype=torch.float64)
    # All far: the rules of the all-F combination steer to the goal's bearing (linear between the set centres).
    obs = np.array([[100, 100, 100, 100, 100, b] for b in (-80, -20, 0, 30, 80)], dtype=float)
    assert np.allclose(model.deflection_deg(obs), obs[:, 5])


def test_the_close_set_starts_as_the_three_set_model_and_resolves_the_near_range():
    table2 = FuzzyParameters.table2()
    values = table2_values(4, behind_set=True)
    assert np.array_equal(values["close_centre"], np.zeros(5))  # contact
    assert np.array_equal(values["close_width"], table2.near_centres)  # 0 from N's centre on
    four, three = GridFNN(4, dtype=torch.float64, behind_set=True), GridFNN(3, dtype=torch.float64, behind_set=True)
    x = random_inputs(500) * np.array([1, 1, 1, 1, 1, 1.2])  # bearings round to +/-180 for the behind sets
    assert np.allclose(four.deflection_deg(x), three.deflection_deg(x), atol=1e-10)
    # Below N's centre only N has a degree in the 3-set model, so its output cannot tell 2 cm from 8 cm ...
    near = np.array([[d, 100, 100, 100, 100, 170.0] for d in (2.0, 8.0)])
    with torch.no_grad():
        three.rule_outputs.copy_(torch.as_tensor(np.random.default_rng(1).uniform(-80, 80, three.rule_outputs.shape)))
        four.rule_outputs.copy_(torch.as_tensor(np.random.default_rng(1).uniform(-80, 80, four.rule_outputs.shape)))
    assert three.deflection_deg(near)[0] == pytest.approx(three.deflection_deg(near)[1], abs=1e-12)
    # ... and the close set's rules can.
    assert abs(four.deflection_deg(near)[0] - four.deflection_deg(near)[1]) > 1.0
    assert "rules=9216" in repr(four) and "c_C" in four.to_table()


def test_checkpoint_records_table2_origin_and_recipe_and_round_trips(tmp_path):
    model = GridFNN(3, dtype=torch.float64)
    with torch.no_grad():
        model.rule_outputs += 1.5
    model.recipe = {"preset": "sensed", "dagger_rounds": 3}
    model.save(tmp_path / "m.pt")
    checkpoint = torch.load(tmp_path / "m.pt", weights_only=True)
    assert checkpoint["origin"]["parameters"] == "table2"
    assert torch.equal(checkpoint["origin"]["initial_values"]["rule_outputs"], torch.as_tensor(table2_values(3)["rule_outputs"]))
    assert checkpoint["recipe"] == {"preset": "sensed", "dagger_rounds": 3}
    loaded = GridFNN.load(tmp_path / "m.pt")
    x = random_inputs(50)
    assert np.array_equal(loaded.deflection_deg(x), model.deflection_deg(x)) and loaded.recipe == model.recipe
    assert "rule_outputs_deg" in (tmp_path / "m.yaml").read_text()


def test_the_control_loop_sees_parameter_changes():
    model = GridFNN(3, dtype=torch.float64)
    x = random_inputs(5)
    before = model.deflection_deg(x)
    with torch.no_grad():
        model.rule_outputs.mul_(0.5)
    assert not np.allclose(model.deflection_deg(x), before)


def test_bad_input_and_files(tmp_path):
    with pytest.raises(ValueError, match="distance_sets"):
        GridFNN(5)
    with pytest.raises(ValueError, match="shape"):
        GridFNN(3, values={"width": np.ones(3)})
    (tmp_path / "bad.pt").write_bytes(b"junk")
    with pytest.raises(ValueError, match="bad.pt: not a readable checkpoint"):
        GridFNN.load(tmp_path / "bad.pt")
    with pytest.raises(ValueError, match="observation"):
        GridFNN(3, observation="camera")


# ------------------------------------------------------------------ the steering memory input
def test_the_steering_memory_starts_as_the_memory_free_model_and_its_sets_come_from_the_output_centres():
    table2 = FuzzyParameters.table2()
    values = table2_values(3, steering_memory=True)
    assert np.array_equal(values["memory_centre"], table2.output_centres[1:4])  # w2, w3, w4 = -40, 0, 40
    assert float(values["memory_width"]) == 40.0
    plain, memory = GridFNN(3, dtype=torch.float64), GridFNN(3, dtype=torch.float64, steering_memory=True)
    x = random_inputs()
    m = np.random.default_rng(1).uniform(-100, 100, len(x))
    assert np.allclose(memory.deflection_deg(x, m), plain.deflection_deg(x), atol=1e-10)
    assert np.allclose(memory(torch.as_tensor(np.column_stack([x, m]))).detach().numpy(), plain.deflection_deg(x), atol=1e-10)
    degrees = memory.memory_degrees(np.array([-80.0, -40.0, -20.0, 0.0, 10.0, 40.0, 90.0]), memory.values())
    assert np.allclose(degrees.sum(-1), 1.0)  # TL, ST, TR partition the deflection domain
    assert np.allclose(degrees[[1, 3, 5]], np.eye(3))


def test_the_steering_memory_carries_the_recent_turns_and_changes_the_output_once_trained():
    model = GridFNN(3, dtype=torch.float64, steering_memory=True)
    with torch.no_grad():
        model.rule_outputs[..., 2, :] += 30.0  # the rules of "memory is TR" turn 30 deg further right
    obs = np.tile([100.0, 100.0, 100.0, 100.0, 100.0, 0.0], (2, 1))
    assert np.allclose(model.deflection_deg(obs, np.array([0.0, 40.0])), [0.0, 30.0])
    # predict keeps m as the state: m' = 0.75 m + 0.25 TG, and an episode start forgets it
    action, state = model.predict(obs, state=np.array([40.0, 40.0]), episode_start=np.array([False, True]))
    assert np.allclose(action.ravel() * 80.0, [30.0, 0.0], atol=1e-5)
    assert np.allclose(state, [0.75 * 40.0 + 0.25 * 30.0, 0.0])
    with pytest.raises(ValueError, match=r"shape \(batch, 7\)"):
        model(torch.zeros(3, 6, dtype=torch.float64))


def test_a_steering_memory_checkpoint_round_trips_and_a_bad_flag_is_refused(tmp_path):
    model = GridFNN(3, dtype=torch.float64, steering_memory=True)
    with torch.no_grad():
        model.rule_outputs[..., 0, :] -= 7.0
    model.save(tmp_path / "m.pt")
    loaded = GridFNN.load(tmp_path / "m.pt")
    x, m = random_inputs(50), np.linspace(-60, 60, 50)
    assert loaded.steering_memory and loaded.memory_decay == 0.75
    assert np.array_equal(loaded.deflection_deg(x, m), model.deflection_deg(x, m))
    assert "memory set (TL, ST, TR)" in (tmp_path / "m.yaml").read_text()
    checkpoint = torch.load(tmp_path / "m.pt", weights_only=True)
    checkpoint["steering_memory"] = "yes"
    torch.save(checkpoint, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match="bad.pt: steering_memory: must be true or false"):
        GridFNN.load(tmp_path / "bad.pt")
    from fnn_torch.export import export_c

    with pytest.raises(ValueError, match="steering memory input .* has no C or ONNX form yet"):
        export_c(model)


# ------------------------------------------------------------------ the behind sets
def test_the_behind_sets_continue_table2_round_the_circle_and_start_as_the_clipped_grid():
    table2 = FuzzyParameters.table2()
    values = table2_values(3, behind_set=True)
    assert np.array_equal(values["bearing_centre"], [-160, -120, *table2.bearing_centres, 120, 160])  # spacing 40
    plain, behind = GridFNN(3, dtype=torch.float64), GridFNN(3, dtype=torch.float64, behind_set=True)
    assert behind.bearing_labels == ("BL", "LB", "L", "LF", "FR", "RF", "R", "RB", "BR")
    x = random_inputs(2000, seed=3)
    x[:, 5] = np.random.default_rng(4).uniform(-160, 160, len(x))
    assert np.allclose(behind.deflection_deg(x), plain.deflection_deg(x), atol=1e-10)  # the paper's clipped bearing
    # The nine triangles partition the circle, continuously through +/-180 deg.
    circle = np.linspace(-180, 180, 721)
    _, degrees = behind.memberships(np.full((len(circle), 5), 100.0), circle, behind.values())
    assert np.allclose(degrees.sum(-1), 1.0) and np.allclose(degrees[0], degrees[-1])
    # Straight behind, the two sides' rules weigh the same: 0 in free space, the shared side near an obstacle.
    free, blocked_left = [100.0] * 5, [5.0, 5.0, 100.0, 100.0, 100.0]
    obs = np.array([free + [180.0], free + [-179.9], free + [170.0], blocked_left + [180.0]])
    assert np.allclose(behind.deflection_deg(obs)[:2], 0.0, atol=0.5)
    assert behind.deflection_deg(obs)[2] > 30.0  # still the right-hand side's way round at 170 deg
    assert plain.deflection_deg(obs)[0] == plain.deflection_deg(obs[2:3])[0]  # the clipped grid reads 180 as R


def test_behind_rules_act_behind_only_and_learn_by_gradient_and_round_trip(tmp_path):
    model = GridFNN(3, dtype=torch.float64, behind_set=True)
    before = random_inputs(200)
    before[:, 5] = np.clip(before[:, 5], -120, 120)
    reference = model.deflection_deg(before)
    with torch.no_grad():
        model.rule_outputs[..., 0] += 25.0  # BL's rules
    assert np.array_equal(model.deflection_deg(before), reference)
    assert model.deflection_deg(np.array([[100.0] * 5 + [-170.0]]))[0] > GridFNN(3, behind_set=True).deflection_deg(
        np.array([[100.0] * 5 + [-170.0]]))[0] + 10.0
    loss = model(torch.as_tensor(np.array([[50.0] * 5 + [175.0]]))).sum()
    loss.backward()
    assert model.rule_outputs.grad[..., [0, -1]].abs().sum() > 0 and model.rule_outputs.grad[..., 2:7].abs().sum() == 0
    model.save(tmp_path / "m.pt")
    loaded = GridFNN.load(tmp_path / "m.pt")
    x = random_inputs(50)
    assert loaded.behind_set and np.array_equal(loaded.deflection_deg(x), model.deflection_deg(x))
    assert "columns BL, LB, L, LF, FR, RF, R, RB, BR" in (tmp_path / "m.yaml").read_text()
    checkpoint = torch.load(tmp_path / "m.pt", weights_only=True)
    checkpoint["behind_set"] = 1
    torch.save(checkpoint, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match="bad.pt: behind_set: must be true or false"):
        GridFNN.load(tmp_path / "bad.pt")
