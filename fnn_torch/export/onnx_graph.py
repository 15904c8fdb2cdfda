"""The FNN as an ONNX model: the paper's FNN gathers its 160 firing strengths, the behaviour FNN is its trace.

Named ``onnx_graph`` so that it is never mistaken for the onnx package, which is imported on first use (it
is the ``onnx`` extra), with the install line when missing.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from fnn_torch.behaviour import BehaviourFusionFNN
from fnn_torch.export.model_info import (FORMAT, check_model, describe, input_count, input_descriptions,
                                         model_fingerprint)
from fnn_torch.export.tracing import INPUT_NAMES, trace_behaviour
from fnn_torch.fnn import FuzzyNeuralNetwork
from fnn_torch.grid_fnn import GridFNN
from fnn_torch.membership import BEARING_DOMAIN_DEG, DISTANCE_DOMAIN, DISTANCE_UNITS
from fnn_torch.parameters import (BEARING_CENTRE_NAMES, BEARING_WIDTH_NAME, DISTANCE_WIDTH_NAMES, FAR_CENTRE_NAMES,
                                  NEAR_CENTRE_NAMES, OUTPUT_NAMES)
from ugv_common.optional import require

#: ONNX operator set of the exported graphs (onnxruntime >= 1.12 runs it).
ONNX_OPSET = 17

class _OnnxBuilder:
    """Nodes and initializers of one graph, named in the order they are made (deterministic)."""

    def __init__(self) -> None:
        self.onnx = require("onnx", "onnx", "the ONNX export")
        self.nodes: list = []
        self.initializers: list = []
        self._constants: dict[tuple, str] = {}
        self._count = 0

    def initializer(self, name: str, value, dtype=np.float32) -> str:
        array = np.asarray(value, dtype=dtype)
        self.initializers.append(self.onnx.numpy_helper.from_array(array, name))
        return name

    def constant(self, value, dtype=np.float32) -> str:
        array = np.asarray(value, dtype=dtype)
        key = (array.dtype.str, array.shape, array.tobytes())
        if key not in self._constants:
            self._constants[key] = self.initializer(f"const_{len(self._constants)}", array, dtype)
        return self._constants[key]

    def node(self, op: str, inputs: Sequence[str], name: str | None = None, **attributes) -> str:
        self._count += 1
        output = name or f"{op.lower()}_{self._count}"
        self.nodes.append(self.onnx.helper.make_node(op, list(inputs), [output], name=f"n{self._count}_{op}", **attributes))
        return output

    def model(self, inputs: int, doc: str, metadata: Mapping[str, str]) -> bytes:
        helper, TensorProto = self.onnx.helper, self.onnx.TensorProto
        graph = helper.make_graph(
            self.nodes, "fnn",
            [helper.make_tensor_value_info("inputs", TensorProto.FLOAT, ["batch", inputs])],
            [helper.make_tensor_value_info("deflection_deg", TensorProto.FLOAT, ["batch"])],
            self.initializers, doc_string=doc)
        model = helper.make_model(graph, producer_name="export-fnn", producer_version=FORMAT,
                                  opset_imports=[helper.make_opsetid("", ONNX_OPSET)], doc_string=doc)
        # ir_version 8 is what onnxruntime releases since 1.12 read; the helper's default follows the newest onnx.
        model.ir_version = 8
        helper.set_model_props(model, dict(metadata))
        self.onnx.checker.check_model(model)
        return model.SerializeToString(deterministic=True)


def _paper_fnn_onnx(model: FuzzyNeuralNetwork, b: _OnnxBuilder) -> None:
    values = model.parameter_values()
    rule_base = model.rule_base
    low, high = DISTANCE_DOMAIN
    bearing_low, bearing_high = BEARING_DOMAIN_DEG
    axis1 = b.constant([1], np.int64)
    distances = b.node("Slice", ["inputs", b.constant([0], np.int64), b.constant([5], np.int64), axis1])
    scale = DISTANCE_UNITS[model.distance_unit]
    if scale != 1.0:
        distances = b.node("Mul", [distances, b.constant(scale)])
    distances = b.node("Clip", [distances, b.constant(low), b.constant(high)], name="distances_domain")  # (batch, 5)
    theta = b.node("Slice", ["inputs", b.constant([5], np.int64), b.constant([6], np.int64), axis1])
    theta = b.node("Clip", [theta, b.constant(bearing_low), b.constant(bearing_high)], name="theta_domain")  # (batch, 1)
    near_c = b.initializer("near_centres", [values[n] for n in NEAR_CENTRE_NAMES])
    far_c = b.initializer("far_centres", [values[n] for n in FAR_CENTRE_NAMES])
    widths = b.initializer("distance_widths", [values[n] for n in DISTANCE_WIDTH_NAMES])
    slope = b.node("Reciprocal", [widths])
    one, zero = b.constant(1.0), b.constant(0.0)
    near = b.node("Clip", [b.node("Sub", [one, b.node("Mul", [b.node("Sub", [distances, near_c]), slope])]), zero, one],
                  name="near_degrees")  # Eq. 8, (batch, 5)
    far = b.node("Clip", [b.node("Sub", [one, b.node("Mul", [b.node("Sub", [far_c, distances]), slope])]), zero, one],
                 name="far_degrees")  # Eq. 9
    # (batch, 5, 2) -> (batch, 10) in the order N1, F1, N2, F2, ... that RuleBase.distance_index counts in.
    pairs = b.node("Concat", [b.node("Unsqueeze", [near, b.constant([2], np.int64)]),
                              b.node("Unsqueeze", [far, b.constant([2], np.int64)])], axis=2)
    flat = b.node("Reshape", [pairs, b.constant([0, 10], np.int64)])
    gathered = b.node("Gather", [flat, b.constant(rule_base.distance_index, np.int64)], axis=1)  # (batch, 160, 5)
    distance_strengths = b.node("ReduceProd", [gathered], axes=[2], keepdims=0)  # Eq. 11 over the distances
    bearing_c = b.initializer("bearing_centres", [values[n] for n in BEARING_CENTRE_NAMES])
    bearing_w = b.initializer("bearing_width", values[BEARING_WIDTH_NAME])
    offset = b.node("Abs", [b.node("Sub", [theta, bearing_c])])  # (batch, 5)
    value = b.node("Sub", [one, b.node("Mul", [offset, b.node("Reciprocal", [bearing_w])])])
    if model.triangle == "half_width":
        bearing = b.node("Max", [value, zero], name="bearing_degrees")  # Eq. 10, support c +/- sigma6
    else:
        inside = b.node("Less", [offset, b.node("Mul", [bearing_w, b.constant(0.5)])])
        bearing = b.node("Mul", [value, b.node("Cast", [inside], to=b.onnx.TensorProto.FLOAT)], name="bearing_degrees")
    strengths = b.node("Mul", [distance_strengths, b.node("Gather", [bearing, b.constant(rule_base.bearing_index, np.int64)], axis=1)],
                       name="firing_strengths")  # (batch, 160)
    if model.consequents == "shared":
        outputs = b.initializer("output_singletons", [values[n] for n in OUTPUT_NAMES])
        rule_outputs = b.node("Gather", [outputs, b.constant(rule_base.deflection_index, np.int64)], axis=0, name="rule_outputs")
    else:
        rule_outputs = b.initializer("rule_outputs", model.rule_outputs.detach().double().numpy())
    numerator = b.node("MatMul", [strengths, rule_outputs])  # (batch,)
    denominator = b.node("ReduceSum", [strengths, b.constant([1], np.int64)], keepdims=0)
    # Eq. 12 where no rule fires would be 0 / 0: the denominator becomes 1 there (fnn_torch.inference).
    nonzero = b.node("Add", [denominator, b.node("Cast", [b.node("Equal", [denominator, zero])], to=b.onnx.TensorProto.FLOAT)])
    b.node("Div", [numerator, nonzero], name="deflection_deg")


def _grid_fnn_onnx(model: GridFNN, b: _OnnxBuilder) -> None:
    """The grown FNN: (batch, 5, sets) degrees, the sets^5 combination strengths gathered from them, times the
    bearing-weighted rule singletons (`GridFNN._evaluate`'s sums, in another order)."""
    values = model.values()
    sets = model.distance_sets
    combinations = sets**5
    low, high = DISTANCE_DOMAIN
    bearing_low, bearing_high = BEARING_DOMAIN_DEG
    axis1 = b.constant([1], np.int64)
    one, zero = b.constant(1.0), b.constant(0.0)
    distances = b.node("Slice", ["inputs", b.constant([0], np.int64), b.constant([5], np.int64), axis1])
    distances = b.node("Clip", [distances, b.constant(low), b.constant(high)], name="distances_domain")  # (batch, 5)
    theta = b.node("Slice", ["inputs", b.constant([5], np.int64), b.constant([6], np.int64), axis1])
    if not model.behind_set:  # with the behind sets theta keeps its range: the sets close the circle
        theta = b.node("Clip", [theta, b.constant(bearing_low), b.constant(bearing_high)], name="theta_domain")  # (batch, 1)
    slope = b.node("Reciprocal", [b.initializer("distance_widths", values["width"])])
    near_c = b.initializer("near_centres", values["near_centre"])
    far_c = b.initializer("far_centres", values["far_centre"])
    degrees = [b.node("Clip", [b.node("Sub", [one, b.node("Mul", [b.node("Sub", [distances, near_c]), slope])]), zero, one],
                      name="near_degrees")]  # Eq. 8, (batch, 5)
    if sets == 4:  # the close set before N: Eq. 8 at its own centre and width
        close_slope = b.node("Reciprocal", [b.initializer("close_widths", values["close_width"])])
        close = b.node("Sub", [distances, b.initializer("close_centres", values["close_centre"])])
        degrees.insert(0, b.node("Clip", [b.node("Sub", [one, b.node("Mul", [close, close_slope])]), zero, one],
                                 name="close_degrees"))
    if sets >= 3:
        mid_slope = b.node("Reciprocal", [b.initializer("mid_widths", values["mid_width"])])
        offset = b.node("Abs", [b.node("Sub", [distances, b.initializer("mid_centres", values["mid_centre"])])])
        degrees.append(b.node("Max", [b.node("Sub", [one, b.node("Mul", [offset, mid_slope])]), zero], name="mid_degrees"))
    degrees.append(b.node("Clip", [b.node("Sub", [one, b.node("Mul", [b.node("Sub", [far_c, distances]), slope])]), zero, one],
                          name="far_degrees"))  # Eq. 9
    unsqueeze = b.constant([2], np.int64)
    stacked = b.node("Concat", [b.node("Unsqueeze", [d, unsqueeze]) for d in degrees], axis=2)  # (batch, 5, sets)
    flat = b.node("Reshape", [stacked, b.constant([0, 5 * sets], np.int64)])  # column i * sets + s
    # Combination c = s1 sets^4 + ... + s5 (d1 most significant, as GridFNN's grid) takes column i * sets + s_i.
    digits = np.array([[(c // sets ** (4 - i)) % sets for i in range(5)] for c in range(combinations)])
    gathered = b.node("Gather", [flat, b.constant(digits + sets * np.arange(5), np.int64)], axis=1)  # (batch, C, 5)
    strengths = b.node("ReduceProd", [gathered], axes=[2], keepdims=0, name="combination_strengths")  # Eq. 11
    offset = b.node("Sub", [theta, b.initializer("bearing_centres", values["bearing_centre"])])
    if model.behind_set:  # along the circle, in [-180, 180): x - 360 floor(x / 360) - 180 of x = offset + 180
        turned = b.node("Add", [offset, b.constant(180.0)])
        turns = b.node("Floor", [b.node("Mul", [turned, b.constant(1.0 / 360.0)])])
        offset = b.node("Sub", [b.node("Sub", [turned, b.node("Mul", [turns, b.constant(360.0)])]), b.constant(180.0)])
    offset = b.node("Abs", [offset])
    bearing_w = b.initializer("bearing_width", float(values["bearing_width"]))
    bearing = b.node("Max", [b.node("Sub", [one, b.node("Mul", [offset, b.node("Reciprocal", [bearing_w])])]), zero],
                     name="bearing_degrees")  # Eq. 10, (batch, K bearing sets)
    outputs = b.initializer("rule_outputs", values["rule_outputs"].reshape(combinations, len(model.bearing_labels)).T)  # (K, C)
    weighted = b.node("MatMul", [bearing, outputs])  # (batch, C): each combination's rules, bearing-weighted
    numerator = b.node("ReduceSum", [b.node("Mul", [strengths, weighted]), axis1], keepdims=0)
    set_sums = b.node("ReduceSum", [stacked, unsqueeze], keepdims=0)  # (batch, 5)
    denominator = b.node("Mul", [b.node("ReduceProd", [set_sums], axes=[1], keepdims=0),
                                 b.node("ReduceSum", [bearing, axis1], keepdims=0)])
    nonzero = b.node("Add", [denominator, b.node("Cast", [b.node("Equal", [denominator, zero])], to=b.onnx.TensorProto.FLOAT)])
    b.node("Div", [numerator, nonzero], name="deflection_deg")


def _behaviour_onnx(model: BehaviourFusionFNN, b: _OnnxBuilder) -> None:
    trace = trace_behaviour(model)
    graph = trace.graph
    names: dict[int, str] = {}
    used = graph.used(trace.output)
    ops = {"add": "Add", "sub": "Sub", "mul": "Mul", "div": "Div", "neg": "Neg", "abs": "Abs", "gt": "Greater",
           "lt": "Less", "where": "Where"}
    for index in used:
        node = graph.nodes[index]
        args = [names[arg] for arg in node.args]
        if node.op == "input":
            names[index] = b.node("Gather", ["inputs", b.constant(node.attr, np.int64)], name=INPUT_NAMES[node.attr], axis=1)
        elif node.op == "param":
            names[index] = b.initializer(node.attr, trace.parameters[node.attr])
        elif node.op == "const":
            names[index] = b.constant(node.attr)
        elif node.op == "clip":
            low, high = node.attr
            if high is None:
                names[index] = b.node("Max", [args[0], b.constant(low)])
            else:
                names[index] = b.node("Clip", [args[0], "" if low is None else b.constant(low), b.constant(high)])
        elif node.op == "to_float":
            names[index] = b.node("Cast", args, to=b.onnx.TensorProto.FLOAT)
        else:
            names[index] = b.node(ops[node.op], args)
    b.node("Identity", [names[trace.output]], name="deflection_deg")


def export_onnx(model) -> bytes:
    """The model as a serialized ONNX model (float32, opset :data:`ONNX_OPSET`).

    Input ``inputs``: (batch, 6) ``[d1..d5 cm, theta deg]``, or (batch, 7) with the steering memory ``m``
    [deg] for the behaviour FNN (0 at a first step; the caller keeps it, see :func:`export_c`). Output ``deflection_deg``: (batch,) TG [deg], equal to the torch
    ``forward``. The batch dimension is dynamic. Deterministic bytes.

    Raises:
        ValueError: not an FNN, onnx not installed, or a design that cannot be exported.
    """
    check_model(model)
    builder = _OnnxBuilder()
    if isinstance(model, FuzzyNeuralNetwork):
        _paper_fnn_onnx(model, builder)
    elif isinstance(model, GridFNN):
        _grid_fnn_onnx(model, builder)
    else:
        _behaviour_onnx(model, builder)
    inputs = [f"{name} [{unit}]" for name, unit, _ in input_descriptions(model)]
    doc = (f"{describe(model)}. inputs (batch, {input_count(model)}): {', '.join(inputs)}; "
           "output deflection_deg (batch,): TG [deg], negative = turn left.")
    metadata = {"model_sha256": model_fingerprint(model), "inputs": ", ".join(inputs),
                "input_meanings": "; ".join(f"{name}: {meaning}" for name, _, meaning in input_descriptions(model)),
                "output": "deflection_deg: TG [deg], negative = turn left", "export_format": FORMAT}
    return builder.model(input_count(model), doc, metadata)
