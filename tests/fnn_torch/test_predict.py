"""The stable-baselines3 shaped predict() of both controllers: shapes, dtype, range, errors."""

import numpy as np
import pytest
import torch

from fnn_torch import FuzzyController, FuzzyNeuralNetwork

CONTROLLERS = {
    "mamdani": lambda: FuzzyController.from_table2(),
    "mamdani-centre-average": lambda: FuzzyController.from_table3(defuzzifier="centre_average"),
    "fnn": lambda: FuzzyNeuralNetwork.from_table2(),
    "fnn-table3-per-rule-literal": lambda: FuzzyNeuralNetwork.from_table3(consequents="per_rule", triangle="literal"),
}


@pytest.fixture(params=sorted(CONTROLLERS))
def controller(request):
    return CONTROLLERS[request.param]()


def test_one_observation_gives_one_float32_action_and_passes_the_state_through(controller):
    sentinel = object()
    action, state = controller.predict(np.array([100.0, 100.0, 100.0, 100.0, 100.0, -80.0]), state=sentinel,
                                       episode_start=np.array([True]))
    assert action.shape == (1,) and action.dtype == np.float32 and state is sentinel
    action, state = controller.predict([20, 30.5, 100, 100, 100, 10])  # lists are fine
    assert action.shape == (1,) and state is None


def test_a_batch_gives_one_action_per_row(controller, draw_observations):
    observations = draw_observations(7, seed=0)
    actions, _ = controller.predict(observations)
    assert actions.shape == (7, 1) and actions.dtype == np.float32
    single = np.concatenate([controller.predict(observation)[0] for observation in observations])
    np.testing.assert_allclose(actions[:, 0], single, rtol=0, atol=1e-6)


def test_the_action_is_the_deflection_over_80(controller, draw_observations):
    observations = draw_observations(50, seed=1)
    actions, _ = controller.predict(observations)
    np.testing.assert_allclose(actions[:, 0], controller.deflection_deg(observations) / 80.0, rtol=0, atol=1e-6)


def test_any_finite_input_gives_an_action_in_minus_one_to_one(controller, draw_observations):
    extremes = np.array([
        [0, 0, 0, 0, 0, 0],
        [1e300, 1e300, 1e300, 1e300, 1e300, 1e300],
        [-1e300, -1e300, -1e300, -1e300, -1e300, -1e300],
        [np.finfo(float).max, 0, -np.finfo(float).max, 5e-324, 100, -180],
        [100, 100, 100, 100, 100, 80],
    ])
    wide = draw_observations(500, seed=2, distance_range=(-1e4, 1e4), bearing_range=(-1e4, 1e4))
    actions, _ = controller.predict(np.concatenate([extremes, wide]))
    assert np.isfinite(actions).all() and np.abs(actions).max() <= 1.0


def test_fully_left_is_minus_one_or_the_centroid_of_tl():
    action, _ = FuzzyNeuralNetwork.from_table2().predict([100, 100, 100, 100, 100, -80])
    assert action[0] == pytest.approx(-1.0)
    action, _ = FuzzyController.from_table2().predict([100, 100, 100, 100, 100, -80])
    assert action[0] == pytest.approx((-80 + 40 / 3) / 80)


def test_trained_outputs_beyond_80_deg_are_clipped():
    model = FuzzyNeuralNetwork.from_table2()
    with torch.no_grad():
        model.w1.fill_(-120.0)
    assert model.deflection_deg(np.array([[100, 100, 100, 100, 100, -80.0]]))[0] == pytest.approx(-120.0)
    assert model.predict([100, 100, 100, 100, 100, -80])[0][0] == -1.0


@pytest.mark.parametrize(("observation", "message"), [
    ([np.nan, 0, 0, 0, 0, 0], "must be finite"),
    ([0, 0, 0, 0, 0, np.inf], "must be finite"),
    ([[0, 0, 0, 0, 0, 0], [0, 0, 0, 0, -np.inf, 0]], "must be finite"),
    ([0, 0, 0, 0, 0], r"shape \(6,\) or \(n, 6\).*got shape \(5,\)"),
    (np.zeros((2, 7)), r"got shape \(2, 7\)"),
    (np.zeros((1, 2, 6)), r"got shape \(1, 2, 6\)"),
    (np.float64(3.0), r"got shape \(\)"),
    (["a", "b", "c", "d", "e", "f"], "must be numeric"),
])
def test_bad_observations_raise_a_clear_error(controller, observation, message):
    with pytest.raises(ValueError, match=message):
        controller.predict(observation)
