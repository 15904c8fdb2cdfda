"""The behaviour-fusion FNN: design parsing, the tensor and float paths agree, memory, gradients, persistence."""

import copy

import numpy as np
import pytest
import torch
import yaml

from fnn_torch.behaviour import DESIGN_PATH, BehaviourDesign, BehaviourFusionFNN, steering_memory


@pytest.fixture(scope="module")
def document():
    return yaml.safe_load(DESIGN_PATH.read_text())


def random_inputs(count, seed=0):
    rng = np.random.default_rng(seed)
    distances = rng.uniform(0, 120, (count, 5))
    distances[rng.random((count, 5)) < 0.3] = 100.0
    return np.column_stack([distances, rng.uniform(-180, 180, count), rng.uniform(-80, 80, count)])


def test_tensor_forward_equals_the_float_path():
    model = BehaviourFusionFNN(dtype=torch.float64)
    inputs = random_inputs(500)
    with torch.no_grad():
        batched = model(torch.as_tensor(inputs)).numpy()
    single = model.deflection_deg(inputs[:, :6], inputs[:, 6])
    assert np.max(np.abs(batched - single)) < 1e-9
    assert np.all(np.abs(single) <= 80.0 + 1e-9)


def test_hand_checked_situations():
    model = BehaviourFusionFNN()
    free_goal_ahead = model.deflection_deg(np.array([[100.0, 100.0, 100.0, 100.0, 100.0, 0.0]]))[0]
    assert free_goal_ahead == pytest.approx(0.0)
    # Goal fully left, everything free: the goal behaviour alone turns the full 80 deg left.
    assert model.deflection_deg(np.array([[100.0, 100.0, 100.0, 100.0, 100.0, -120.0]]))[0] == pytest.approx(-80.0)
    # Same, but something near on the left side: the 80 deg turn is not into a free sector, so no full turn.
    blocked_left = model.deflection_deg(np.array([[20.0, 100.0, 100.0, 100.0, 100.0, -120.0]]))[0]
    assert -80.0 < blocked_left < 0.0
    # An obstacle straight ahead with the goal straight ahead: a decisive turn, not "straight on".
    ahead = model.deflection_deg(np.array([[100.0, 100.0, 10.0, 100.0, 100.0, 0.0]]))[0]
    assert abs(ahead) > 40.0
    # The same obstacle with the goal to the left: pass it on the left.
    assert model.deflection_deg(np.array([[100.0, 100.0, 10.0, 100.0, 100.0, -60.0]]))[0] < -40.0
    # A front-left obstacle makes it veer right.
    assert model.deflection_deg(np.array([[100.0, 15.0, 100.0, 100.0, 100.0, 0.0]]))[0] > 20.0


def test_memory_blocks_turning_straight_back_and_predict_carries_it():
    model = BehaviourFusionFNN()
    free_goal_left = np.array([100.0, 100.0, 100.0, 100.0, 100.0, -60.0])
    fresh, memory = model.predict(free_goal_left, state=None, episode_start=np.array([True]))
    assert fresh[0] < -0.4
    # Just after a hard right avoiding turn the memory reads "turning right": no goal turn to the left yet.
    after_avoiding = model.deflection_deg(free_goal_left[None], np.array([40.0]))[0]
    assert after_avoiding > fresh[0] * 80.0 + 20.0
    assert memory[0] == pytest.approx(model.memory_decay * 0.0 + (1 - model.memory_decay) * fresh[0] * 80.0, abs=1e-4)
    # steering_memory rebuilds the same state from logged previous deflections.
    previous = np.array([0.0, 30.0, -10.0, 0.0, 50.0])
    steps = np.array([0, 1, 2, 0, 1])
    d = model.memory_decay
    expected = [0.0, (1 - d) * 30.0, d * (1 - d) * 30.0 + (1 - d) * -10.0, 0.0, (1 - d) * 50.0]
    assert np.allclose(steering_memory(previous, steps, d), expected)


def test_gradients_are_finite_for_every_parameter():
    model = BehaviourFusionFNN(dtype=torch.float64)
    inputs = torch.as_tensor(random_inputs(300, seed=1))
    model(inputs).pow(2).mean().backward()
    grads = {name: p.grad for name, p in model.named_parameters()}
    assert all(g is not None and torch.isfinite(g).all() for g in grads.values())
    assert sum(float(g.abs().sum() > 0) for g in grads.values()) >= 20  # most parameters matter


def test_gradcheck_on_smooth_points():
    model = BehaviourFusionFNN(dtype=torch.float64)
    inputs = torch.tensor([[30.0, 45.0, 40.0, 70.0, 60.0, 25.0, 5.0], [60.0, 30.0, 35.0, 50.0, 20.0, -50.0, -12.0]], dtype=torch.float64)
    names = ["mid_N_centre", "mid_N_width", "front_N_centre", "out_avoid_front", "side_free_gain"]

    def function(*values):
        return model._evaluate({**dict(model.named_parameters()), **dict(zip(names, values))},
                               [*inputs.unbind(1)])

    values = tuple(getattr(model, name).detach().clone().requires_grad_(True) for name in names)
    assert torch.autograd.gradcheck(function, values)


def test_explain_names_behaviours_and_rules():
    text = BehaviourFusionFNN().explain(np.array([100.0, 100.0, 10.0, 100.0, 100.0, 0.0]))
    assert text.startswith("TG = ") and "avoid (activation" in text and "IF d3 is N" in text


def test_save_and_load_round_trip(tmp_path):
    model = BehaviourFusionFNN(dtype=torch.float64)
    with torch.no_grad():
        model.out_avoid_front += 3.0
    yaml_path = model.save(tmp_path / "model.pt")
    loaded = BehaviourFusionFNN.load(tmp_path / "model.pt")
    inputs = random_inputs(50)
    assert np.array_equal(loaded.deflection_deg(inputs[:, :6], inputs[:, 6]), model.deflection_deg(inputs[:, :6], inputs[:, 6]))
    assert yaml.safe_load(yaml_path.read_text())["values"]["out_avoid_front"] == pytest.approx(61.0)
    (tmp_path / "broken.pt").write_bytes(b"junk")
    with pytest.raises(ValueError, match="broken.pt: not a readable checkpoint"):
        BehaviourFusionFNN.load(tmp_path / "broken.pt")


@pytest.mark.parametrize("change, message", [
    (lambda d: d.__setitem__("colour", 1), "unknown key 'colour'"),
    (lambda d: d["behaviours"][1]["rules"].append("IF d3 is Q THEN straight"), "d3 is Q names a set"),
    (lambda d: d["behaviours"][1]["rules"].append("IF d3 is N THEN sideways"), "unknown output 'sideways'"),
    (lambda d: d["behaviours"][1]["rules"].append("WHEN d3 is N THEN straight"), "expected 'IF ... THEN"),
    (lambda d: d["memberships"]["mid"]["N"].__setitem__("width", 0.0), "width must be > 0"),
    (lambda d: d.__setitem__("memory_decay", 1.0), "memory_decay must be in"),
    (lambda d: d["behaviours"][1].pop("activation"), "needs an activation"),
])
def test_bad_design_raises_a_clear_error(document, change, message):
    broken = copy.deepcopy(document)
    change(broken)
    with pytest.raises(ValueError, match=message):
        BehaviourDesign(broken)


def test_predict_contract():
    model = BehaviourFusionFNN()
    batch = random_inputs(8)[:, :6]
    action, state = model.predict(batch)
    assert action.shape == (8, 1) and action.dtype == np.float32 and np.all(np.abs(action) <= 1.0)
    assert state.shape == (8,)
    with pytest.raises(ValueError, match="finite"):
        model.predict(np.array([np.nan, 1, 1, 1, 1, 0]))
    with pytest.raises(ValueError, match="shape"):
        model.predict(np.zeros(5))


def test_a_batch_gets_the_bits_of_each_row_alone():
    """deflection_deg evaluates the rows at once as float64 columns; every operation is elementwise, so each
    row gets the bits of the same function on Python floats, saturated and silent inputs included."""
    fnn = BehaviourFusionFNN()
    rng = np.random.default_rng(3)
    observations = np.column_stack([rng.uniform(5.0, 160.0, (500, 5)), rng.uniform(-180.0, 180.0, 500)])
    observations[::7, :5] = 150.0  # nothing near: no avoidance rule fires
    observations[::11, 2] = 5.0
    memory = rng.uniform(-80.0, 80.0, 500)
    memory[::3] = 0.0
    batched = fnn.deflection_deg(observations, memory)
    values = fnn.values()
    rows = np.array([fnn._evaluate(values, [*row, m]) for row, m in zip(observations.tolist(), memory.tolist())])
    np.testing.assert_array_equal(batched.view(np.int64), rows.view(np.int64))
