"""The Mamdani fuzzy controller: hand-computed values, scikit-fuzzy as oracle, the centre-average link to the FNN."""

import subprocess
import sys

import numpy as np
import pytest
import skfuzzy as fuzz
import torch

from fnn_torch import FuzzyController, FuzzyNeuralNetwork, FuzzyParameters
from fnn_torch.rules import BEARING_LABELS, DEFLECTION_LABELS

FAR = 100.0


def test_hand_computed_centroids_with_table2():
    controller = FuzzyController.from_table2()
    cases = [
        # Only "all far, goal L -> TL" fires, fully: the TL triangle cut at -80 deg, centroid -80 + 40/3.
        ([FAR] * 5 + [-80.0], -80.0 + 40.0 / 3.0),
        ([FAR] * 5 + [0.0], 0.0),  # all far, goal ahead: ST, symmetric
        ([FAR, FAR, 10.0, FAR, FAR, 0.0], 40.0),  # Table 1 row 3 fully: TRF, a whole triangle
        # d3 half near: TRF and ST cut at 0.5, a trapezoid -40, -20, 60, 80 symmetric about 20.
        ([FAR, FAR, 50.0, FAR, FAR, 0.0], 20.0),
        # Goal between L and LF: TL and TLF cut at 0.5: flat -80..-20 then down to 0 at 0.
        ([FAR] * 5 + [-60.0], (30.0 * -50.0 + 5.0 * (-20.0 + 20.0 / 3.0)) / 35.0),
        # All near, bearing 3/4 RF: every rule says TL; TL cut at 0.75: flat to -70, down to -40.
        ([0.0] * 5 + [30.0], (7.5 * -75.0 + 11.25 * -60.0) / 18.75),
    ]
    observations = np.array([observation for observation, _ in cases])
    expected = [value for _, value in cases]
    np.testing.assert_allclose(controller.deflection_deg(observations), expected, rtol=0, atol=1e-9)
    # Where the rules' strengths are the same under min and product, so are the centroids.
    product = FuzzyController.from_table2(and_operator="product")
    np.testing.assert_allclose(product.deflection_deg(observations), expected, rtol=0, atol=1e-9)


def test_centre_average_with_product_and_is_the_untrained_fnn(draw_observations):
    observations = draw_observations(500, seed=3, distance_range=(-20, 130), bearing_range=(-120, 120))
    centre_average = FuzzyController.from_table2(defuzzifier="centre_average", and_operator="product")
    fnn = FuzzyNeuralNetwork.from_table2(dtype=torch.float64)
    expected = fnn(torch.from_numpy(observations)).detach().numpy()
    np.testing.assert_allclose(centre_average.deflection_deg(observations), expected, rtol=0, atol=1e-10)
    # The defuzzifier alone changes the answer: "fully left" is -66.7 deg by centroid, -80 by the FNN.
    fully_left = np.array([[FAR] * 5 + [-80.0]])
    assert centre_average.deflection_deg(fully_left)[0] == pytest.approx(-80.0)
    assert FuzzyController.from_table2().deflection_deg(fully_left)[0] == pytest.approx(-66.6667, abs=1e-4)


def scikit_fuzzy_centroid(observation, parameters, rule_base, universe, and_operator):
    """Mamdani with scikit-fuzzy's functional API: its membership functions, interpolation, clip, max, centroid."""
    values = parameters.values
    distance_universe = np.linspace(0.0, 100.0, 1001)
    bearing_universe = np.linspace(-80.0, 80.0, 1601)
    degrees = []
    for i in range(5):
        near_centre, far_centre, width = values[f"c{i + 1}1"], values[f"c{i + 1}2"], values[f"sigma{i + 1}"]
        near = fuzz.trapmf(distance_universe, [-1.0, -1.0, near_centre, near_centre + width])
        far = fuzz.trapmf(distance_universe, [far_centre - width, far_centre, 101.0, 101.0])
        x = float(np.clip(observation[i], 0.0, 100.0))
        degrees.append({"N": fuzz.interp_membership(distance_universe, near, x),
                        "F": fuzz.interp_membership(distance_universe, far, x)})
    theta = float(np.clip(observation[5], -80.0, 80.0))
    bearing = {}
    for label, k in zip(BEARING_LABELS, range(1, 6)):
        centre, width = values[f"c6{k}"], values["sigma6"]
        bearing[label] = fuzz.interp_membership(
            bearing_universe, fuzz.trimf(bearing_universe, [centre - width, centre, centre + width]), theta)
    combine = np.fmin if and_operator == "min" else np.multiply
    aggregated = np.zeros_like(universe)
    for rule in rule_base:
        strength = bearing[rule.bearing]
        for i, label in enumerate(rule.distances):
            strength = combine(strength, degrees[i][label])
        centre = values[f"w{DEFLECTION_LABELS.index(rule.deflection) + 1}"]
        output_set = fuzz.trimf(universe, [centre - 40.0, centre, centre + 40.0])
        aggregated = np.fmax(aggregated, np.fmin(strength, output_set))
    return fuzz.defuzz(universe, aggregated, "centroid")


@pytest.mark.parametrize("and_operator", ["min", "product"])
@pytest.mark.parametrize("preset", ["table2", "table3"])
def test_mamdani_equals_scikit_fuzzy_centroid(rule_base, draw_observations, and_operator, preset):
    parameters = FuzzyParameters.load(preset)
    controller = FuzzyController(parameters, and_operator=and_operator)
    # Grids with every kink of Table 2 on a sample: distances step 0.1, bearing and output step 0.1 deg.
    observations = np.round(draw_observations(20, seed=11), 1)
    ours = controller.deflection_deg(observations)
    theirs = [scikit_fuzzy_centroid(o, parameters, rule_base, controller.output_universe, and_operator)
              for o in observations]
    # The issue asks for 1e-2 deg; on the same output grid the two agree to rounding.
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-9)
    assert np.ptp(ours) > 20  # the inputs really steer left and right


@pytest.mark.slow
def test_mamdani_equals_scikit_fuzzy_control_system(rule_base, draw_observations):
    """scikit-fuzzy's rule engine (skfuzzy.control) with the same 160 rules; ~40 s to build and run."""
    from skfuzzy import control

    parameters = FuzzyParameters.table2()
    values = parameters.values
    distance_universe = np.linspace(0.0, 100.0, 1001)
    antecedents = []
    for i in range(1, 6):
        antecedent = control.Antecedent(distance_universe, f"d{i}")
        near_centre, far_centre, width = values[f"c{i}1"], values[f"c{i}2"], values[f"sigma{i}"]
        antecedent["N"] = fuzz.trapmf(distance_universe, [-1.0, -1.0, near_centre, near_centre + width])
        antecedent["F"] = fuzz.trapmf(distance_universe, [far_centre - width, far_centre, 101.0, 101.0])
        antecedents.append(antecedent)
    bearing_universe = np.linspace(-80.0, 80.0, 1601)
    theta = control.Antecedent(bearing_universe, "theta")
    for label, k in zip(BEARING_LABELS, range(1, 6)):
        centre = values[f"c6{k}"]
        theta[label] = fuzz.trimf(bearing_universe, [centre - 40.0, centre, centre + 40.0])
    controller = FuzzyController(parameters)
    deflection = control.Consequent(controller.output_universe, "TG", defuzzify_method="centroid")
    for label, k in zip(DEFLECTION_LABELS, range(1, 6)):
        centre = values[f"w{k}"]
        deflection[label] = fuzz.trimf(controller.output_universe, [centre - 40.0, centre, centre + 40.0])
    rules = []
    for rule in rule_base:
        condition = theta[rule.bearing]
        for antecedent, label in zip(antecedents, rule.distances):
            condition = condition & antecedent[label]
        rules.append(control.Rule(condition, deflection[rule.deflection]))
    simulation = control.ControlSystemSimulation(control.ControlSystem(rules))
    observations = draw_observations(20, seed=5)
    theirs = []
    for observation in observations:
        for i in range(5):
            simulation.input[f"d{i + 1}"] = observation[i]
        simulation.input["theta"] = observation[5]
        simulation.compute()
        theirs.append(simulation.output["TG"])
    np.testing.assert_allclose(controller.deflection_deg(observations), theirs, rtol=0, atol=1e-2)


def test_the_output_grid_is_fine_enough(draw_observations):
    observations = draw_observations(200, seed=8)
    default = FuzzyController.from_table3().deflection_deg(observations)
    fine = FuzzyController.from_table3(output_step_deg=0.005).deflection_deg(observations)
    np.testing.assert_allclose(default, fine, rtol=0, atol=1e-3)


@pytest.mark.parametrize("defuzzifier", ["centroid", "centre_average"])
@pytest.mark.parametrize("and_operator", ["min", "product"])
def test_where_the_literal_eq_10_fires_no_rule_the_controller_drives_straight(defuzzifier, and_operator):
    controller = FuzzyController.from_table2(triangle="literal", defuzzifier=defuzzifier, and_operator=and_operator)
    gaps = np.array([[FAR] * 5 + [theta] for theta in (-60.0, -20.0, 20.0, 60.0)])
    assert np.all(controller.rule_strengths(gaps) == 0)
    np.testing.assert_array_equal(controller.deflection_deg(gaps), 0.0)
    # Just beside a gap the literal sets fire again, at about half strength.
    assert controller.deflection_deg(np.array([[FAR] * 5 + [-60.5]]))[0] < -40.0


def test_the_controller_runs_without_torch():
    code = ("import sys; from fnn_torch import FuzzyController; "
            "action, _ = FuzzyController.from_table2().predict([50, 60, 70, 80, 90, -30]); "
            "assert 'torch' not in sys.modules, 'torch was imported'; print(action)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr


def test_unknown_options_are_rejected_with_a_suggestion():
    with pytest.raises(ValueError, match=r"and_operator: unknown value 'mn' \(did you mean 'min'\?\); choose from \['min', 'product'\]"):
        FuzzyController.from_table2(and_operator="mn")
    with pytest.raises(ValueError, match="did you mean 'centroid'"):
        FuzzyController.from_table2(defuzzifier="centroide")
    with pytest.raises(ValueError, match="distance_unit"):
        FuzzyController.from_table2(distance_unit="m")
    with pytest.raises(ValueError, match="output_width_deg must be > 0"):
        FuzzyController.from_table2(output_width_deg=0.0)
    with pytest.raises(ValueError, match="output_step_deg"):
        FuzzyController.from_table2(output_step_deg=-1.0)


def test_the_distance_unit_mm_reads_the_domain_as_millimetres():
    in_mm = FuzzyController.from_table2(distance_unit="mm")
    in_cm = FuzzyController.from_table2()
    observations = np.array([[1.0, 3.0, 5.0, 7.0, 12.0, -25.0]])  # cm
    np.testing.assert_allclose(in_mm.deflection_deg(observations),
                               in_cm.deflection_deg(observations * [10, 10, 10, 10, 10, 1]), atol=1e-12)


def test_rule_strengths_are_per_observation_and_match_the_fnn_with_product_and(draw_observations):
    observations = draw_observations(40, seed=12)
    product = FuzzyController.from_table3(and_operator="product").rule_strengths(observations)
    fnn = FuzzyNeuralNetwork.from_table3(dtype=torch.float64).firing_strengths(torch.from_numpy(observations))
    assert product.shape == (40, 160)
    np.testing.assert_allclose(product, fnn.detach().numpy(), rtol=0, atol=1e-14)
    minimum = FuzzyController.from_table3().rule_strengths(observations)
    assert np.all(minimum >= product - 1e-15)  # min of degrees in [0, 1] is never below their product
