"""The FNN module: 26 parameters, hand-computed outputs, simpful as oracle, factorised == plain, gradients."""

import numpy as np
import pytest
import simpful
import torch
from torch.func import functional_call

from fnn_torch import PARAMETER_NAMES, FuzzyNeuralNetwork, FuzzyParameters
from fnn_torch.rules import BEARING_LABELS

FAR = 100.0
OPTION_SETS = [
    {},
    {"consequents": "per_rule"},
    {"triangle": "literal"},
    {"distance_unit": "mm"},
    {"consequents": "per_rule", "triangle": "literal"},
]


def randomised(model: FuzzyNeuralNetwork, seed: int, scale: float = 3.0) -> FuzzyNeuralNetwork:
    """The model with every parameter moved at random (widths kept positive), so tests see no special values."""
    generator = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, parameter in model.named_parameters():
            noise = torch.randn(parameter.shape, generator=generator, dtype=parameter.dtype) * scale
            parameter.add_(noise.abs() if name.startswith("sigma") else noise)
    return model


def test_exactly_26_scalar_parameters_named_as_in_the_paper():
    model = FuzzyNeuralNetwork.from_table2()
    names = [name for name, _ in model.named_parameters()]
    assert names == list(PARAMETER_NAMES)
    assert len(list(model.parameters())) == 26
    assert sum(parameter.numel() for parameter in model.parameters()) == 26
    assert all(parameter.ndim == 0 and parameter.requires_grad for parameter in model.parameters())
    assert model.state_dict().keys() == set(PARAMETER_NAMES)  # the rule-base index buffers are not state


def test_the_per_rule_variant_has_160_singletons_and_starts_as_the_shared_model(draw_observations):
    per_rule = FuzzyNeuralNetwork.from_table3(consequents="per_rule", dtype=torch.float64)
    shared = FuzzyNeuralNetwork.from_table3(dtype=torch.float64)
    parameters = dict(per_rule.named_parameters())
    assert "w1" not in parameters and parameters["rule_outputs"].shape == (160,)
    assert sum(parameter.numel() for parameter in per_rule.parameters()) == 21 + 160
    inputs = torch.from_numpy(draw_observations(300, seed=1))
    torch.testing.assert_close(per_rule(inputs), shared(inputs), rtol=0, atol=1e-12)


def test_hand_computed_outputs_with_table2():
    model = FuzzyNeuralNetwork.from_table2(dtype=torch.float64)
    cases = [
        ([FAR] * 5 + [-80.0], -80.0),  # only "all far, goal L -> TL" fires
        ([FAR] * 5 + [0.0], 0.0),
        ([FAR] * 5 + [-20.0], -20.0),  # LF and FR at 0.5: TLF (-40) and ST (0)
        ([FAR, FAR, 10.0, FAR, FAR, 0.0], 40.0),  # Table 1 row 3: TRF
        ([FAR, FAR, 50.0, FAR, FAR, 0.0], 20.0),  # d3 half near: TRF and ST, half each
        ([FAR] * 5 + [-60.0], -60.0),
        ([0.0] * 5 + [30.0], -80.0),  # all near: every rule says TL
        # d2 at 30 cm: N 0.75, F 0.25; goal at -10 deg: LF 0.25, FR 0.75. Four rules:
        # F N F F F LF -> TL, F N F F F FR -> ST (nearest free to 0 is d3), F F F F F LF -> TLF, F F F F F FR -> ST.
        ([FAR, 30.0, FAR, FAR, FAR, -10.0], 0.75 * 0.25 * -80 + 0.25 * 0.25 * -40),
    ]
    inputs = torch.tensor([observation for observation, _ in cases], dtype=torch.float64)
    expected = torch.tensor([value for _, value in cases], dtype=torch.float64)
    torch.testing.assert_close(model(inputs), expected, rtol=0, atol=1e-12)
    torch.testing.assert_close(model.forward_plain(inputs), expected, rtol=0, atol=1e-12)


def simpful_tsk(model: FuzzyNeuralNetwork) -> simpful.FuzzySystem:
    """A zero-order TSK system with product AND built in simpful from the model's rules and parameters."""
    values = model.parameter_values()
    system = simpful.FuzzySystem(operators=["AND_PRODUCT"], show_banner=False, verbose=False)
    for i in range(1, 6):
        near_centre, far_centre, width = values[f"c{i}1"], values[f"c{i}2"], values[f"sigma{i}"]
        system.add_linguistic_variable(f"d{i}", simpful.LinguisticVariable([
            simpful.FuzzySet(points=[[near_centre, 1.0], [near_centre + width, 0.0]], term="N"),
            simpful.FuzzySet(points=[[far_centre - width, 0.0], [far_centre, 1.0]], term="F"),
        ], universe_of_discourse=[0.0, 100.0]))
    width = values["sigma6"]
    bearing_sets = [simpful.FuzzySet(points=[[c - width, 0.0], [c, 1.0], [c + width, 0.0]], term=label)
                    for label, c in zip(BEARING_LABELS, [values[f"c6{k}"] for k in range(1, 6)])]
    system.add_linguistic_variable("theta", simpful.LinguisticVariable(bearing_sets, universe_of_discourse=[-80, 80]))
    rules = []
    outputs = model.rule_output_values().tolist()
    for number, (rule, output) in enumerate(zip(model.rule_base, outputs)):
        # One crisp output per rule (simpful's zero-order TSK): shared labels simply repeat a value.
        system.set_crisp_output_value(f"out{number}", output)
        condition = " AND ".join(f"(d{i + 1} IS {label})" for i, label in enumerate(rule.distances))
        rules.append(f"IF {condition} AND (theta IS {rule.bearing}) THEN (TG IS out{number})")
    system.add_rules(rules)
    return system


@pytest.mark.parametrize(("consequents", "count"), [("shared", 200), ("per_rule", 40)])
def test_the_fnn_equals_a_simpful_zero_order_tsk_system(draw_observations, consequents, count):
    model = randomised(FuzzyNeuralNetwork.from_table3(consequents=consequents, dtype=torch.float64), seed=7)
    system = simpful_tsk(model)
    observations = draw_observations(count, seed=2)
    theirs = []
    for observation in observations:
        for i in range(5):
            system.set_variable(f"d{i + 1}", observation[i])
        system.set_variable("theta", observation[5])
        theirs.append(system.Sugeno_inference(["TG"])["TG"])
    ours = model(torch.from_numpy(observations)).detach().numpy()
    assert np.abs(ours - np.array(theirs)).max() <= 1e-9
    assert np.ptp(ours) > 20


@pytest.mark.parametrize("options", OPTION_SETS)
def test_factorised_plain_and_single_observation_forms_agree(draw_observations, options):
    model = randomised(FuzzyNeuralNetwork.from_table3(dtype=torch.float64, **options), seed=3)
    observations = draw_observations(2000, seed=4, distance_range=(-20, 130), bearing_range=(-120, 120))
    inputs = torch.from_numpy(observations)
    factorised = model(inputs)
    torch.testing.assert_close(model.forward_plain(inputs), factorised, rtol=0, atol=1e-10)
    # The plain-Python path behind predict(), one observation at a time whatever the batch.
    single = np.concatenate([model.deflection_deg(observations[i : i + 1]) for i in range(300)])
    np.testing.assert_allclose(single, factorised[:300].detach().numpy(), rtol=0, atol=1e-10)
    np.testing.assert_allclose(model.deflection_deg(observations), factorised.detach().numpy(), rtol=0, atol=1e-10)


def test_the_plain_and_factorised_forms_agree_in_float32(draw_observations):
    model = FuzzyNeuralNetwork.from_table3()
    inputs = torch.from_numpy(draw_observations(5000, seed=9)).float()
    torch.testing.assert_close(model.forward_plain(inputs), model(inputs), rtol=0, atol=1e-4)


def test_inputs_are_clipped_to_the_domains():
    model = FuzzyNeuralNetwork.from_table3(dtype=torch.float64)
    raw = torch.tensor([[-30.0, 250.0, 40.0, 1e6, 100.0, -179.0], [5.0, 0.0, 120.0, 60.0, 99.0, 95.0]],
                       dtype=torch.float64)
    clipped = torch.tensor([[0.0, 100.0, 40.0, 100.0, 100.0, -80.0], [5.0, 0.0, 100.0, 60.0, 99.0, 80.0]],
                           dtype=torch.float64)
    torch.testing.assert_close(model(raw), model(clipped), rtol=0, atol=0)
    in_mm = FuzzyNeuralNetwork.from_table3(dtype=torch.float64, distance_unit="mm")
    torch.testing.assert_close(in_mm(clipped / torch.tensor([10, 10, 10, 10, 10, 1.0])), model(clipped))


def test_where_no_rule_fires_the_output_is_zero_with_finite_gradients():
    model = FuzzyNeuralNetwork.from_table2(triangle="literal", dtype=torch.float64)
    inputs = torch.tensor([[FAR] * 5 + [theta] for theta in (-60.0, -20.0, 20.0, 60.0)], dtype=torch.float64,
                          requires_grad=True)
    assert torch.all(model.firing_strengths(inputs) == 0)
    for output in (model(inputs), model.forward_plain(inputs)):
        assert torch.equal(output, torch.zeros(4, dtype=torch.float64))
        gradients = torch.autograd.grad(output.sum(), [inputs, *model.parameters()], allow_unused=True)
        assert all(g is None or torch.isfinite(g).all() for g in gradients)
    np.testing.assert_array_equal(model.deflection_deg(inputs.detach().numpy()), 0.0)
    # Distances can leave gaps too, once training pulls N and F apart.
    with torch.no_grad():
        model.c12.fill_(95.0)
        model.c11.fill_(5.0)
        model.sigma1.fill_(20.0)  # N is 0 above 25, F is 0 below 75
    gap = torch.tensor([[50.0, FAR, FAR, FAR, FAR, 0.0]], dtype=torch.float64)
    assert model(gap).item() == 0.0 and model.deflection_deg(gap.numpy())[0] == 0.0


def test_gradcheck_for_all_26_parameters_away_from_kinks():
    model = FuzzyNeuralNetwork.from_table3(dtype=torch.float64)
    names = [name for name, _ in model.named_parameters()]
    # Distances inside (15, 85) and bearings away from every centre and support edge (Table 3).
    inputs = torch.tensor([
        [22.0, 47.0, 63.0, 81.0, 35.0, -63.0],
        [71.0, 18.0, 55.0, 29.0, 84.0, -27.0],
        [40.0, 66.0, 17.0, 52.0, 73.0, 13.0],
        [58.0, 33.0, 79.0, 44.0, 26.0, 57.0],
        [83.0, 61.0, 38.0, 19.0, 49.0, 71.0],
    ], dtype=torch.float64, requires_grad=True)

    def output(x, *parameters):
        return functional_call(model, dict(zip(names, parameters)), (x,))

    parameters = tuple(p.detach().clone().requires_grad_(True) for p in model.parameters())
    assert len(parameters) == 26
    assert torch.autograd.gradcheck(output, (inputs, *parameters), eps=1e-6, atol=1e-7, rtol=1e-5)
    gradients = torch.autograd.grad(output(inputs, *parameters).sum(), parameters)
    assert sum(int(g.abs() > 0) for g in gradients) == 26  # every parameter matters at these points


def test_gradcheck_for_the_per_rule_outputs():
    model = FuzzyNeuralNetwork.from_table3(consequents="per_rule", dtype=torch.float64)
    inputs = torch.tensor([[22.0, 47.0, 63.0, 81.0, 35.0, -63.0], [71.0, 18.0, 55.0, 29.0, 84.0, 13.0]],
                          dtype=torch.float64)

    def output(rule_outputs, sigma6):
        return functional_call(model, {"rule_outputs": rule_outputs, "sigma6": sigma6}, (inputs,))

    arguments = (model.rule_outputs.detach().clone().requires_grad_(True),
                 model.sigma6.detach().clone().requires_grad_(True))
    assert torch.autograd.gradcheck(output, arguments, eps=1e-6, atol=1e-7, rtol=1e-5)


@pytest.mark.parametrize("options", OPTION_SETS)
def test_no_nan_gradients_at_kinks_and_clip_bounds(options):
    model = FuzzyNeuralNetwork.from_table2(dtype=torch.float64, **options)
    special_distances = [-5.0, 0.0, 10.0, 50.0, 90.0, 100.0, 150.0]
    special_bearings = [-200.0, -80.0, -60.0, -40.0, -20.0, 0.0, 20.0, 40.0, 60.0, 80.0, 200.0]
    rows = [[d, d2, 50.0, 90.0, 10.0, theta] for d in special_distances for d2 in (0.0, 10.0, 100.0)
            for theta in special_bearings]
    inputs = torch.tensor(rows, dtype=torch.float64, requires_grad=True)
    for forward in (model.forward, model.forward_plain):
        output = forward(inputs)
        assert torch.isfinite(output).all()
        gradients = torch.autograd.grad(output.sum(), [inputs, *model.parameters()])
        assert all(torch.isfinite(g).all() for g in gradients)


def test_explain_lists_the_strongest_rules_as_text():
    model = FuzzyNeuralNetwork.from_table2()
    text = model.explain([FAR, FAR, FAR, FAR, FAR, -20.0], top_k=3)
    lines = text.splitlines()
    assert lines[0] == "TG = -20.00 deg (action -0.250) for d1..d5 = [100, 100, 100, 100, 100] cm, theta = -20 deg"
    assert len(lines) == 3  # only two rules fire
    assert "0.500   -40.00 deg  IF d1 is F AND d2 is F AND d3 is F AND d4 is F AND d5 is F AND theta is LF " \
           "THEN TG is TLF" in text
    assert "0.500    +0.00 deg  IF d1 is F AND d2 is F AND d3 is F AND d4 is F AND d5 is F AND theta is FR " \
           "THEN TG is ST" in text
    gap = FuzzyNeuralNetwork.from_table2(triangle="literal").explain([FAR] * 5 + [20.0])
    assert "no rule fires" in gap and gap.startswith("TG = 0.00 deg")
    with pytest.raises(ValueError, match="one observation"):
        model.explain(np.zeros((2, 6)))


def test_repr_and_table_are_readable():
    model = FuzzyNeuralNetwork.from_table3()
    text = repr(model)
    assert "consequents=shared, triangle=half_width, distance_unit=cm, rules=160" in text
    assert "d1: N falls 9.95 -> 90.85, F rises 9.14 -> 90.04 [cm]" in text
    assert "theta: L=-80.60, LF=-40.60, FR=-0.50, RF=40.50, R=80.60, sigma6=40.00 [deg]" in text
    assert "TG: TL=-79.50, TLF=-39.50, ST=-0.50, TRF=39.50, TR=80.00 [deg]" in text
    assert model.to_table() == FuzzyParameters.table3().to_table()
    per_rule = FuzzyNeuralNetwork.from_table2(consequents="per_rule")
    assert " -80.00  IF d1 is N AND d2 is N AND d3 is N AND d4 is N AND d5 is N AND theta is L THEN TG is TL" in \
        per_rule.to_table()
    assert "160 per-rule singletons" in repr(per_rule)


def test_to_parameters_gives_the_current_values_for_the_fuzzy_controller():
    model = FuzzyNeuralNetwork.from_table3(dtype=torch.float64)
    assert model.to_parameters().values == pytest.approx(dict(FuzzyParameters.table3().values), abs=1e-12)
    with pytest.raises(ValueError, match="consequents='shared'"):
        FuzzyNeuralNetwork.from_table2(consequents="per_rule").to_parameters()


def test_bad_inputs_and_options_are_rejected():
    model = FuzzyNeuralNetwork.from_table2()
    with pytest.raises(ValueError, match=r"inputs must have shape \(batch, 6\)"):
        model(torch.zeros(6))
    with pytest.raises(ValueError, match=r"got \(3, 5\)"):
        model(torch.zeros(3, 5))
    with pytest.raises(ValueError, match="did you mean 'per_rule'"):
        FuzzyNeuralNetwork.from_table2(consequents="perrule")
    assert model(torch.zeros(0, 6)).shape == (0,)
