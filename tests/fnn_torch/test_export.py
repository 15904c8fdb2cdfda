"""export: the C (compiled with the machine's compiler) and the ONNX model against the torch modules, on
random inputs and the domain edges; deterministic bytes; the YAML; what the exporter refuses.

Tolerance: 1e-3 deg of the torch module evaluated in float64, for C and ONNX in float32 (the spec).
"""

import copy
import ctypes
import itertools
import math
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from c_harness import load_library, pointer, requires_cc, write_pair
from fnn_torch.behaviour import BehaviourFusionFNN
from fnn_torch.export import (CSection, c_float, compile_c, export_c, export_onnx, export_yaml, model_fingerprint,
                              output_paths, undefined_symbols, write_export)
from fnn_torch.fnn import FuzzyNeuralNetwork
from fnn_torch.grid_fnn import GridFNN, table2_values
from fnn_torch.parameters import PARAMETER_NAMES, WIDTH_NAMES, FuzzyParameters

TOLERANCE_DEG = 1e-3
RANDOM_INPUTS = 12_000
SHIPPED_FNN = Path(__file__).resolve().parents[2] / "models" / "fnn" / "model.pt"
SHIPPED_FNN_MEMORY = Path(__file__).resolve().parents[2] / "models" / "fnn_memory" / "model.pt"

HARNESS = """\
#include STEM_H
/* n inputs of `width` floats each -> n outputs; `function` 0: fnn_steer, 1: fnn_steer_with_memory. */
void steer_batch(const float *inputs, float *outputs, int n, int width, int function)
{
    int i;
    for (i = 0; i < n; ++i) {
#if FNN_HAS_MEMORY
        outputs[i] = function ? fnn_steer_with_memory(inputs + (long)i * width) : fnn_steer(inputs + (long)i * width);
#else
        (void)function;
        outputs[i] = fnn_steer(inputs + (long)i * width);
#endif
    }
}

void reset(void)
{
    fnn_reset();
}
"""


# ------------------------------------------------------------------------------------------ models
def perturbed_paper_fnn(seed: int, consequents: str = "shared", **options) -> FuzzyNeuralNetwork:
    """Table 2 moved the way training moves it (centres by a few units, widths by up to 10%, outputs by
    degrees); the N/F pairs keep overlapping, so the function stays continuous."""
    rng = np.random.default_rng(seed)
    values = {}
    for name, value in FuzzyParameters.table2().values.items():
        if name in WIDTH_NAMES:
            values[name] = value * rng.uniform(0.9, 1.1)
        elif name.startswith("w"):
            values[name] = value + rng.normal(0.0, 5.0)
        else:
            values[name] = value + rng.normal(0.0, 3.0)
    model = FuzzyNeuralNetwork(FuzzyParameters(values), consequents=consequents, **options)
    if consequents == "per_rule":
        with torch.no_grad():
            model.rule_outputs.copy_(torch.as_tensor(rng.uniform(-80.0, 80.0, len(model.rule_base))))
    return model


def perturbed_behaviour_fnn(seed: int, **overrides) -> BehaviourFusionFNN:
    """The design's values moved by a few percent (as anchored training moves them), widths kept positive."""
    rng = np.random.default_rng(seed)
    model = BehaviourFusionFNN()
    values = {name: value * rng.uniform(0.9, 1.1) + rng.normal(0.0, 0.5) * (not name.endswith("width"))
              for name, value in model.values().items()}
    values.update(overrides)
    return BehaviourFusionFNN(model.design, values)


def perturbed_grid_fnn(seed: int, distance_sets: int = 3, behind_set: bool = False) -> GridFNN:
    """The grown FNN moved the way training moves it: centres by a few units, widths by up to 10%, every rule
    singleton anywhere in +/-120 deg (trained singletons leave +/-80)."""
    rng = np.random.default_rng(seed)
    values = {}
    for name, value in table2_values(distance_sets, behind_set=behind_set).items():
        if name == "rule_outputs":
            values[name] = rng.uniform(-120.0, 120.0, np.shape(value))
        elif "width" in name:
            values[name] = value * rng.uniform(0.9, 1.1, np.shape(value))
        else:
            values[name] = value + rng.normal(0.0, 3.0, np.shape(value))
    return GridFNN(distance_sets, values, behind_set=behind_set)


MODELS = {
    "table2": lambda: FuzzyNeuralNetwork.from_table2(),
    "table3": lambda: FuzzyNeuralNetwork.from_table3(),
    "perturbed-shared": lambda: perturbed_paper_fnn(1),
    "table2-per-rule": lambda: FuzzyNeuralNetwork.from_table2(consequents="per_rule"),
    "perturbed-per-rule": lambda: perturbed_paper_fnn(2, "per_rule"),
    # The literal Eq. 10 jumps from 0.5 to 0 at c +/- sigma6 / 2; with Table 2's whole numbers those edges are
    # exact in float32 and float64 alike, so both land on the same side of each jump.
    "literal-mm": lambda: FuzzyNeuralNetwork.from_table2(triangle="literal", distance_unit="mm"),
    "grid-table2": lambda: GridFNN(),
    "grid-perturbed": lambda: perturbed_grid_fnn(6),
    "grid-2-sets-perturbed": lambda: perturbed_grid_fnn(7, distance_sets=2),
    "grid-behind-table2": lambda: GridFNN(behind_set=True),
    "grid-behind-perturbed": lambda: perturbed_grid_fnn(8, behind_set=True),
    "grid-4-sets-behind-perturbed": lambda: perturbed_grid_fnn(9, distance_sets=4, behind_set=True),
    "shipped-fnn": lambda: GridFNN.load(SHIPPED_FNN),
    "shipped-fnn-memory": lambda: GridFNN.load(SHIPPED_FNN_MEMORY),
    "behaviour": lambda: BehaviourFusionFNN(),
    "behaviour-perturbed": lambda: perturbed_behaviour_fnn(4),
}


# ------------------------------------------------------------------------------------------ inputs
def breakpoints(model) -> list[list[float]]:
    """Per input column, the values where a membership changes slope (in cm / deg), and the domain edges."""
    edges = [[-5.0, 0.0, 100.0, 150.0] for _ in range(5)] + [[-180.0, -90.0, -80.0, 0.0, 80.0, 90.0, 180.0]]
    if isinstance(model, FuzzyNeuralNetwork):
        v = model.parameter_values()
        scale = 10.0 if model.distance_unit == "mm" else 1.0
        for i in range(5):
            near, far, width = v[f"c{i + 1}1"], v[f"c{i + 1}2"], v[f"sigma{i + 1}"]
            edges[i] += [x / scale for x in (near, near + width, far - width, far)]
        half = v["sigma6"] / (2.0 if model.triangle == "literal" else 1.0)
        for k in range(5):
            centre = v[f"c6{k + 1}"]
            edges[5] += [centre - half, centre, centre + half]
    elif isinstance(model, GridFNN):
        v = model.values()
        for i in range(5):
            edges[i] += [v["near_centre"][i], v["near_centre"][i] + v["width"][i], v["far_centre"][i] - v["width"][i],
                         v["far_centre"][i]]
            if model.distance_sets >= 3:
                edges[i] += [v["mid_centre"][i] + offset * v["mid_width"][i] for offset in (-1.0, 0.0, 1.0)]
            if model.distance_sets == 4:
                edges[i] += [v["close_centre"][i], v["close_centre"][i] + v["close_width"][i]]
        edges[5] += [centre + offset * float(v["bearing_width"]) for centre in v["bearing_centre"] for offset in (-1, 0, 1)]
    else:
        v = model.values()
        for i, column in enumerate(("d1", "d2", "d3", "d4", "d5")):
            group = model.design.groups[column]
            for name, label in model.design.memberships:
                if name == group:
                    centre, width = v[f"{group}_{label}_centre"], v[f"{group}_{label}_width"]
                    edges[i] += [centre - width, centre, centre + width]
        for label in ("L", "LF", "FR", "RF", "R"):
            edges[5] += [v[f"theta_{label}"] + offset for offset in (-v["theta_width"], 0.0, v["theta_width"])]
        # The memory column: its own sets' breakpoints, the side choice's clip at +/-avoid_front, the ends.
        edges.append([-100.0, -80.0, -v["out_avoid_front"], 0.0, v["out_avoid_front"], 80.0, 100.0])
        for (group, label) in model.design.memberships:
            if group == "memory":
                centre, width = v[f"memory_{label}_centre"], v[f"memory_{label}_width"]
                edges[6] += [centre - width, centre, centre + width]
    return [sorted(set(column)) for column in edges]


def comparison_inputs(model, seed: int) -> np.ndarray:
    """>= 10,000 random inputs across and beyond the domains, plus the edges: the full product of the domain
    ends, and every breakpoint of every column with the other columns random. float32, as the C takes them."""
    rng = np.random.default_rng(seed)
    width = 7 if isinstance(model, BehaviourFusionFNN) else 6
    bearing_span = 200.0 if getattr(model, "behind_set", False) else 100.0  # round the circle and beyond it
    random = np.column_stack([rng.uniform(-10.0, 110.0, (RANDOM_INPUTS, 5)), rng.uniform(-bearing_span, bearing_span, RANDOM_INPUTS)]
                             + ([rng.uniform(-90.0, 90.0, RANDOM_INPUTS)] if width == 7 else []))
    edges = breakpoints(model)
    corners = np.array(list(itertools.product([0.0, 100.0, 150.0], repeat=5)))
    product = [np.column_stack([corners, np.full(len(corners), bearing)] + ([np.full(len(corners), memory)] if width == 7 else []))
               for bearing in edges[5] for memory in (edges[6] if width == 7 else [0.0])]
    singles = []
    for column, values in enumerate(edges):
        for value in values:
            block = random[rng.integers(0, RANDOM_INPUTS, 40)].copy()
            block[:, column] = value
            singles.append(block)
    return np.concatenate([random, *product, *singles]).astype(np.float32)


def torch_reference(model, inputs: np.ndarray) -> np.ndarray:
    """The torch module's forward in float64 on the (float32) inputs."""
    with torch.no_grad():
        return copy.deepcopy(model).double()(torch.as_tensor(inputs.astype(np.float64))).numpy()


def run_c(library, inputs: np.ndarray, function: int = 1) -> np.ndarray:
    inputs = np.ascontiguousarray(inputs, dtype=np.float32)
    outputs = np.zeros(len(inputs), dtype=np.float32)
    library.steer_batch(pointer(inputs), pointer(outputs), ctypes.c_int(len(inputs)), ctypes.c_int(inputs.shape[1]),
                        ctypes.c_int(function))
    return outputs.astype(np.float64)


# ------------------------------------------------------------------------------------------ C
@requires_cc
@pytest.mark.parametrize("name", list(MODELS))
def test_c_matches_torch_on_random_inputs_and_domain_edges(name, tmp_path):
    model = MODELS[name]()
    library = load_library(tmp_path, export_c(model, "fnn"), HARNESS)
    inputs = comparison_inputs(model, seed=len(name))
    assert len(inputs) >= 10_000
    error = np.abs(run_c(library, inputs) - torch_reference(model, inputs))
    worst = int(np.argmax(error))
    assert error.max() <= TOLERANCE_DEG, f"{name}: C differs by {error.max():.3g} deg at input {inputs[worst].tolist()}"


@requires_cc
def test_c_compiles_strict_c99_with_no_library_symbols(tmp_path):
    for name in ("perturbed-per-rule", "grid-perturbed", "grid-behind-perturbed", "grid-4-sets-behind-perturbed", "shipped-fnn",
                 "behaviour"):
        source = write_pair(tmp_path / name, export_c(MODELS[name](), "fnn"))
        for level in ("-O2", "-O0", "-Os"):
            flags = [flag if flag != "-O2" else level for flag in compile_c.__kwdefaults__["flags"]]
            obj = compile_c([source], tmp_path / name / f"fnn{level}.o", object_only=True, flags=flags)
            # Nothing undefined: no libm (fabsf is inlined), no libc (no memcpy, no printf), no heap.
            assert undefined_symbols(obj) == [], (name, level)


@requires_cc
def test_behind_sets_in_c_wrap_any_bearing_and_give_0_for_a_nan_one(tmp_path):
    model = MODELS["grid-behind-perturbed"]()
    library = load_library(tmp_path, export_c(model, "fnn"), HARNESS)
    rng = np.random.default_rng(3)
    base = np.column_stack([rng.uniform(0, 100, (200, 5)), rng.uniform(-180, 180, 200)])
    turned = base.copy()
    turned[:, 5] += 360.0 * rng.integers(-50, 50, 200)  # whole turns more: the same direction
    expected = torch_reference(model, base.astype(np.float32))
    assert np.abs(run_c(library, turned.astype(np.float32)) - expected).max() <= 1e-2  # float32 of |theta| < 18,000
    odd = np.tile(base[:1], (3, 1))
    odd[:, 5] = [np.nan, np.inf, -np.inf]
    assert run_c(library, odd.astype(np.float32)).tolist() == [0.0, 0.0, 0.0]


@requires_cc
def test_behaviour_fnn_steer_keeps_the_steering_memory_clips_and_resets(tmp_path):
    # out_goal_wide = 95 makes the raw output leave +/-80, where fnn_steer must clip as predict() does.
    model = perturbed_behaviour_fnn(5, out_goal_wide=95.0)
    library = load_library(tmp_path, export_c(model, "fnn"), HARNESS)
    rng = np.random.default_rng(0)
    observations = np.column_stack([rng.uniform(0.0, 100.0, (3000, 5)), rng.uniform(-100.0, 100.0, 3000)]).astype(np.float32)
    library.reset()
    streamed = run_c(library, observations, function=0)
    # The memory the C held at each step, m = decay m + (1 - decay) TG in float32 as the C computes it; torch
    # on (observation, that memory) must give the C's command (so float32 errors do not compound).
    decay = np.float32(model.memory_decay)
    memory = np.zeros(len(streamed), dtype=np.float32)
    for t in range(1, len(streamed)):
        memory[t] = decay * memory[t - 1] + (np.float32(1.0) - decay) * np.float32(streamed[t - 1])
    expected = np.clip(torch_reference(model, np.column_stack([observations, memory])), -80.0, 80.0)
    assert np.abs(streamed - expected).max() <= TOLERANCE_DEG
    assert np.abs(streamed).max() == 80.0  # the clip was exercised
    # The memory matters (otherwise this test would prove nothing) and fnn_reset clears it.
    without_memory = np.clip(torch_reference(model, np.column_stack([observations, np.zeros(3000)])), -80, 80)
    assert np.abs(streamed - without_memory).max() > 1.0
    library.reset()
    assert run_c(library, observations[:50], function=0).tolist() == streamed[:50].tolist()
    # The memory is the one predict() keeps as its state.
    for t, observation in enumerate(observations[:300].astype(np.float64)):
        assert abs(model.predict(observation, state=memory[t:t + 1].astype(np.float64))[1][0] - memory[t + 1]) <= TOLERANCE_DEG


@requires_cc
def test_paper_fnn_reset_is_a_no_op_and_steer_is_stateless(tmp_path):
    model = MODELS["perturbed-shared"]()
    library = load_library(tmp_path, export_c(model, "fnn"), HARNESS)
    inputs = comparison_inputs(model, 0)[:500]
    first = run_c(library, inputs, function=0)
    library.reset()
    assert run_c(library, inputs[::-1], function=0)[::-1].tolist() == first.tolist()


def test_c_is_deterministic_and_carries_sections(tmp_path):
    for name in ("perturbed-per-rule", "grid-perturbed", "behaviour-perturbed"):
        a, b = export_c(MODELS[name](), "robot"), export_c(MODELS[name](), "robot")
        assert (a.header, a.source) == (b.header, b.source)
    section = CSection("extra part", "int extra_answer(void);\n", "int extra_answer(void)\n{\n    return 42;\n}\n")
    pair = export_c(FuzzyNeuralNetwork.from_table2(), "robot", [section])
    assert "extra part" in pair.header and "int extra_answer(void);" in pair.header
    assert pair.source.rstrip().endswith("return 42;\n}") and '#include "robot.h"' in pair.source
    # Through the file writer: same checkpoint, same bytes.
    model = MODELS["perturbed-shared"]()
    model.save(tmp_path / "model.pt")
    written = []
    for run in ("a", "b"):
        loaded = FuzzyNeuralNetwork.load(tmp_path / "model.pt")
        paths = write_export(loaded, "c", tmp_path / run / "fnn_controller.c")
        paths += write_export(loaded, "onnx", tmp_path / run / "fnn.onnx")
        paths += write_export(loaded, "yaml", tmp_path / run / "fnn.yaml")
        written.append([p.read_bytes() for p in paths])
    assert [p.name for p in paths] == ["fnn_controller.h", "fnn_controller.c", "fnn.onnx", "fnn.yaml"]
    assert written[0] == written[1]


def test_c_holds_the_parameters_and_rule_table_as_const_data():
    model = FuzzyNeuralNetwork.from_table2()
    source = export_c(model).source
    assert "static const float fnn_output[5] = { -80.0f, -40.0f, 0.0f, 40.0f, 80.0f };" in source
    assert "static const unsigned char fnn_rule_consequent[160]" in source
    for index, rule in enumerate(model.rule_base):  # every rule, in grid order, with its label index
        label = model.rule_base.deflection_index[index]
        assert f"{label}, /* {index:3d}: {rule} */" in source
    header = export_c(model).header
    assert "float fnn_steer(const float in[6]);" in header
    assert "[cm]" in header and "theta" in header and "negative = turn left" in header
    behaviour_header = export_c(BehaviourFusionFNN()).header
    assert "float fnn_steer_with_memory(const float in[7]);" in behaviour_header and "void fnn_reset(void);" in behaviour_header


def test_grid_fnn_c_holds_its_rule_grid_and_says_what_d1_to_d5_are():
    model = MODELS["shipped-fnn-memory"]()
    pair = export_c(model)
    outputs = model.values()["rule_outputs"].reshape(243, 5)
    assert "static const float fnn_rule_output[243][5] = {" in pair.source
    row = ", ".join(c_float(v) for v in outputs[121])  # combination 121 = (M, M, M, M, M)
    assert row in " ".join(pair.source.split()) and "/* 121: d1=M d2=M d3=M d4=M d5=M */" in pair.source
    # fnn-memory reads the obstacle memory: the header and the banner say so, and how to compute it.
    assert model.observation == "memory"
    assert "nearest obstacle in the left (-90 deg)" in pair.header and "ugv_memory_observe" in pair.header
    assert "observation=memory" in pair.header and "#define FNN_OBSTACLE_MEMORY 1" in pair.header
    assert "bearing of the goal" in pair.header
    # The shipped fnn reads the route observation: the memory's d1..d5, and theta from the route planner.
    route = MODELS["shipped-fnn"]()
    header = export_c(route).header
    assert route.observation == "route" and "#define FNN_OBSTACLE_MEMORY 1" in header
    assert "bearing of the point 0.25 m along the cheapest route" in header and "bearing of the goal relative" not in header
    assert "#define FNN_OBSTACLE_MEMORY 0" in export_c(GridFNN(observation="standard")).header
    assert "fused distance of the left (-90 deg)" in export_c(GridFNN(observation="standard")).header
    assert model_fingerprint(model) != model_fingerprint(GridFNN()) != model_fingerprint(GridFNN(2))


def test_c_float_literals_read_back_as_the_same_float32():
    for value in [0.1, 1.0 / 3.0, -80.0, 1e-12, 3.0e38, 12345678.9, 0.0, -0.0, 9.95]:
        text = c_float(value)
        assert text.endswith("f")
        assert np.float32(float(text[:-1])) == np.float32(value)
    with pytest.raises(ValueError, match="not a finite float32"):
        c_float(math.inf)


# ------------------------------------------------------------------------------------------ ONNX
@pytest.mark.parametrize("name", list(MODELS))
def test_onnx_matches_torch_with_a_dynamic_batch(name):
    ort = pytest.importorskip("onnxruntime", reason="onnxruntime is not installed (pip install -e '.[dev]')")
    model = MODELS[name]()
    data = export_onnx(model)
    assert data == export_onnx(MODELS[name]())  # deterministic bytes
    session = ort.InferenceSession(data, providers=["CPUExecutionProvider"])
    (graph_input,), (graph_output,) = session.get_inputs(), session.get_outputs()
    assert graph_input.name == "inputs" and graph_output.name == "deflection_deg"
    assert graph_input.shape[0] == "batch" and graph_output.shape == ["batch"]
    inputs = comparison_inputs(model, seed=100 + len(name))
    expected = torch_reference(model, inputs)
    for batch in (inputs, inputs[:1], inputs[:7]):
        (got,) = session.run(None, {"inputs": batch})
        assert got.shape == (len(batch),)
        error = np.abs(got.astype(np.float64) - expected[:len(batch)])
        assert error.max() <= TOLERANCE_DEG, f"{name}: ONNX differs by {error.max():.3g} deg"


def test_onnx_names_its_parameters_and_units():
    onnx = pytest.importorskip("onnx", reason="onnx is not installed (pip install -e '.[dev]')")
    model = onnx.load_from_string(export_onnx(FuzzyNeuralNetwork.from_table2()))
    initializers = {i.name: onnx.numpy_helper.to_array(i) for i in model.graph.initializer}
    assert initializers["output_singletons"].tolist() == [-80.0, -40.0, 0.0, 40.0, 80.0]
    assert initializers["bearing_width"] == 40.0
    metadata = {p.key: p.value for p in model.metadata_props}
    assert "d1 [cm]" in metadata["inputs"] and "theta [deg]" in metadata["inputs"]
    assert metadata["model_sha256"] == model_fingerprint(FuzzyNeuralNetwork.from_table2())
    grid = onnx.load_from_string(export_onnx(GridFNN.load(SHIPPED_FNN)))
    grid_initializers = {i.name: onnx.numpy_helper.to_array(i) for i in grid.graph.initializer}
    assert grid_initializers["rule_outputs"].shape == (9, 243) and grid_initializers["mid_centres"].shape == (5,)
    assert grid_initializers["bearing_centres"].shape == (9,)  # the shipped fnn has the behind sets
    grid_metadata = {p.key: p.value for p in grid.metadata_props}
    assert "nearest obstacle in the left sector" in grid_metadata["input_meanings"]
    behaviour = onnx.load_from_string(export_onnx(BehaviourFusionFNN()))
    assert {"side_steepness", "out_avoid_front"} <= {i.name for i in behaviour.graph.initializer}


# ------------------------------------------------------------------------------------------ YAML
def test_yaml_holds_every_parameter_exactly_with_units_and_rules():
    for name in ("perturbed-per-rule", "table3", "grid-perturbed", "behaviour-perturbed"):
        model = MODELS[name]()
        text = export_yaml(model)
        assert text == export_yaml(MODELS[name]())
        document = yaml.safe_load(text)
        assert [item["unit"] for item in document["inputs"]][:6] == ["cm"] * 5 + ["deg"]
        assert document["output"]["unit"] == "deg"
        if isinstance(model, FuzzyNeuralNetwork):
            values = model.parameter_values()
            rules = document["rules"]
            assert len(rules) == 160
            if model.consequents == "per_rule":
                assert [np.float32(r["TG_deg"]) for r in rules] == model.rule_outputs.detach().numpy().tolist()
                assert rules[0]["rule"] == str(model.rule_base[0])
            else:
                assert rules == [str(rule) for rule in model.rule_base]
                assert set(document["parameters"]) == set(PARAMETER_NAMES)
        elif isinstance(model, GridFNN):
            values = model.values()
            assert document["distance_sets"] == ["N", "M", "F"] and document["observation"] == "memory"
            assert np.array(document["rule_outputs_deg"]["values"], dtype=np.float32).tolist() == \
                values.pop("rule_outputs").reshape(243, 5).tolist()
            assert {k: np.float32(v).tolist() for k, v in document["parameters"].items()} == \
                {k: v.tolist() for k, v in values.items()}
            continue
        else:
            values = model.values()
            assert [b["name"] for b in document["behaviours"]] == ["goal", "avoid", "keep"]
        # Exact in the model's dtype (float32), written in the shortest decimal.
        assert {k: np.float32(v) for k, v in document["parameters"].items()} == {k: np.float32(v) for k, v in values.items()}
    assert "c11: 9.95\n" in export_yaml(FuzzyNeuralNetwork.from_table3())


# ------------------------------------------------------------------------------------------ refusals
def test_export_refuses_what_it_cannot_write(monkeypatch, tmp_path):
    with pytest.raises(ValueError, match="expected a FuzzyNeuralNetwork, GridFNN or BehaviourFusionFNN"):
        export_c(torch.nn.Linear(6, 1))
    with pytest.raises(ValueError, match=r"export format: unknown value 'json'; choose from \['c', 'onnx', 'yaml'\]"):
        output_paths("json", tmp_path / "x")
    with pytest.raises(ValueError, match="plain identifier"):
        write_export(FuzzyNeuralNetwork.from_table2(), "c", tmp_path / "my fnn.c")

    # A design that leaves piecewise-polynomial territory (a logistic) is refused, naming the operation.
    from fnn_torch import behaviour

    monkeypatch.setattr(behaviour, "_ramp", lambda x: torch.sigmoid(x) if isinstance(x, torch.Tensor) else 1 / (1 + math.exp(-x)))
    with pytest.raises(ValueError, match="uses the operation sigmoid"):
        export_c(BehaviourFusionFNN())
    with pytest.raises(ValueError, match="uses the operation sigmoid"):
        export_onnx(BehaviourFusionFNN())


def test_traced_graph_is_checked_against_forward(monkeypatch):
    # If the tracer recorded an operation wrongly, the export must stop rather than write a wrong controller.
    from fnn_torch.export import tracing

    original = tracing.Graph.binary

    def swapped(self, op, a, b):
        return original(self, "add" if op == "sub" else op, a, b)

    monkeypatch.setattr(tracing.Graph, "binary", swapped)
    with pytest.raises(ValueError, match="traced graph differs from the model"):
        export_c(BehaviourFusionFNN())


def test_output_paths_for_c_drop_a_c_or_h_suffix(tmp_path):
    assert output_paths("c", tmp_path / "fnn.c") == [tmp_path / "fnn.h", tmp_path / "fnn.c"]
    assert output_paths("c", tmp_path / "fnn.h") == [tmp_path / "fnn.h", tmp_path / "fnn.c"]
    assert output_paths("c", tmp_path / "fnn") == [tmp_path / "fnn.h", tmp_path / "fnn.c"]
    assert output_paths("onnx", tmp_path / "m.onnx") == [tmp_path / "m.onnx"]
