"""Export a trained FNN for the robot: one C header + source pair, an ONNX model, or readable YAML.

Both kinds of FNN export (``load_fnn`` in ``ugv_avoid.controllers`` reads either checkpoint):

* :class:`~fnn_torch.fnn.FuzzyNeuralNetwork`, the paper's FNN (Eqs. 8-13, 160 rules, shared or per-rule
  consequents). The C holds the parameters and the 160-rule table as const data and evaluates them with
  loops; the ONNX graph gathers the 160 firing strengths from the 15 memberships. Both are written here
  from the equations (they are short and classic), and the tests hold them to the torch module.
* :class:`~fnn_torch.behaviour.BehaviourFusionFNN`, the behaviour-fusion FNN, whose rules are data. Its C
  and ONNX are *traced* from the model's own evaluation function: ``BehaviourFusionFNN._evaluate`` runs once
  on symbolic tensors (:class:`_Symbol`, a ``torch.Tensor`` subclass that records every operation through
  ``__torch_function__``), which yields a small expression graph of elementwise float operations; the C and
  the ONNX are both emitted from that graph. So the port cannot drift from the model: a new rule or set
  changes the graph, and an operation the exporter cannot write in plain C (``exp``, say) stops the export
  with its name. The traced graph is checked against ``forward`` before anything is written.

The C is C99 in float32, with no heap, no state except the behaviour FNN's steering memory, and no
library call: ``fabsf`` is its only function from ``<math.h>``, and compilers inline it. It is
deterministic: the same model gives the same bytes (no dates, no paths; floats in the shortest decimal
that reads back as the same float32). Extra code that belongs on the robot with the controller (the
adaptive pair fusion of ``ugv_gym.fusion_c``) joins the same pair as :class:`CSection`.

Inputs everywhere: ``d1..d5`` [cm] (left -90 deg, left-front -45, front 0, right-front +45, right +90 deg),
then ``theta`` [deg] (bearing of the goal, negative = left), then for the behaviour FNN its steering memory
``m`` [deg] (an exponential average of its recent deflections, its one state). Output: the deflection ``TG``
[deg], negative = turn left.
"""

from __future__ import annotations

import copy
import hashlib
import json
import os
import re
import shutil
import subprocess
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import yaml

from fnn_torch.atomic import atomic_write_bytes, atomic_write_text
from fnn_torch.behaviour import BehaviourFusionFNN
from fnn_torch.fnn import FuzzyNeuralNetwork
from fnn_torch.membership import BEARING_DOMAIN_DEG, DISTANCE_DOMAIN, DISTANCE_UNITS
from fnn_torch.parameters import (
    BEARING_CENTRE_NAMES,
    BEARING_WIDTH_NAME,
    DISTANCE_WIDTH_NAMES,
    FAR_CENTRE_NAMES,
    NEAR_CENTRE_NAMES,
    OUTPUT_NAMES,
)
from fnn_torch.policy import MAX_DEFLECTION_DEG
from fnn_torch.rules import BEARING_LABELS, DEFLECTION_LABELS, DISTANCE_NAMES, NUM_DISTANCE_COMBINATIONS

EXPORT_FORMATS = ("c", "onnx", "yaml")
FORMAT = "fnn_torch.export/1"
#: ONNX operator set of the exported graphs (onnxruntime >= 1.12 runs it).
ONNX_OPSET = 17
#: What the tests and scripts/bench_export.py compile the C with: strict C99, float32 only (a double
#: promotion would be a slow software routine on a single-precision FPU), every warning an error.
STRICT_C_FLAGS = ("-std=c99", "-pedantic", "-Wall", "-Wextra", "-Wshadow", "-Wconversion", "-Wdouble-promotion",
                  "-Werror", "-O2")
INPUT_DESCRIPTIONS = (
    ("d1", "cm", "left sensor group (-90 deg)"),
    ("d2", "cm", "left-front sensor group (-45 deg)"),
    ("d3", "cm", "front sensor group (0 deg)"),
    ("d4", "cm", "right-front sensor group (+45 deg)"),
    ("d5", "cm", "right sensor group (+90 deg)"),
    ("theta", "deg", "bearing of the goal relative to the heading, negative = to the left"),
)
MEMORY_INPUT = ("m", "deg", "steering memory: m_k = decay m_(k-1) + (1 - decay) TG_(k-1), 0 at the start")
OUTPUT_DESCRIPTION = ("TG", "deg", "deflection: turn in place by TG, negative = left (counter-clockwise)")
_ONNX_HINT = "the ONNX export needs the onnx package: pip install -e '.[dev]' (or pip install onnx)"


@dataclass(frozen=True)
class CSection:
    """More C for the same header + source pair (e.g. the pair fusion); plain text, placed after the FNN.

    Attributes:
        title: one line naming the part, for the banner.
        header: declarations for the header (types, prototypes, documentation comments).
        source: definitions for the source file (may rely on ``<math.h>``, already included).
    """

    title: str
    header: str
    source: str


@dataclass(frozen=True)
class CExport:
    """The generated pair: ``header`` is written to ``<stem>.h``, ``source`` to ``<stem>.c``."""

    stem: str
    header: str
    source: str


# ------------------------------------------------------------------------------------------ helpers
def _check_model(model) -> None:
    if not isinstance(model, (FuzzyNeuralNetwork, BehaviourFusionFNN)):
        raise ValueError(f"export: expected a FuzzyNeuralNetwork or BehaviourFusionFNN, got {type(model).__name__}")


def has_memory(model) -> bool:
    """Whether the model takes its steering memory as a seventh input (the behaviour FNN)."""
    return isinstance(model, BehaviourFusionFNN)


def input_count(model) -> int:
    """Inputs of the exported function: 6, or 7 with the steering memory."""
    return 7 if has_memory(model) else 6


def c_float(value: float) -> str:
    """A float32 C literal: the shortest decimal that reads back as the same float32 (so the text is the
    value, and the same value always gives the same text)."""
    single = np.float32(value)
    if not np.isfinite(single):
        raise ValueError(f"export: {value!r} is not a finite float32")
    magnitude = abs(float(single))
    if magnitude != 0.0 and not 1e-4 <= magnitude < 1e7:
        text = np.format_float_scientific(single, unique=True, trim="0")
    else:
        text = np.format_float_positional(single, unique=True, trim="0")
    return text.replace("e+", "e") + "f"


def _identifier(stem: str) -> str:
    return re.sub(r"[^0-9A-Za-z]", "_", stem).upper()


def model_fingerprint(model) -> str:
    """sha256 (hex) of what the export depends on: kind, options, every parameter bit, the rules."""
    _check_model(model)
    if isinstance(model, FuzzyNeuralNetwork):
        content = {"model": "FuzzyNeuralNetwork", "options": model.options(),
                   "rule_base_sha256": model.rule_base.fingerprint,
                   "parameters": {name: float(value).hex() for name, value in model.parameter_values().items()},
                   "rule_outputs": [float(v).hex() for v in model.rule_output_values().detach().double().tolist()]}
    else:
        design = model.design
        content = {"model": "BehaviourFusionFNN",
                   "parameters": {name: float(value).hex() for name, value in model.values().items()},
                   "groups": design.groups, "memory_decay": float(design.memory_decay).hex(),
                   "shapes": {f"{group}_{label}": spec[0] for (group, label), spec in design.memberships.items()},
                   "behaviours": [[b.name, [str(lit) for lit in b.activation], [str(rule) for rule in b.rules]]
                                  for b in design.behaviours]}
    return hashlib.sha256(json.dumps(content, sort_keys=True).encode("utf-8")).hexdigest()


def _describe(model) -> str:
    if isinstance(model, FuzzyNeuralNetwork):
        return (f"FuzzyNeuralNetwork (the paper's FNN, Eqs. 8-13): {len(model.rule_base)} rules, consequents="
                f"{model.consequents}, triangle={model.triangle}, distance_unit={model.distance_unit}")
    rules = sum(len(b.rules) for b in model.design.behaviours)
    return (f"BehaviourFusionFNN: behaviours {', '.join(b.name for b in model.design.behaviours)}; {rules} rules, "
            f"{len(model.values())} parameters")


# ------------------------------------------------------------------------------------------ the paper's FNN in C
def _c_list(values: Sequence[float]) -> str:
    return "{ " + ", ".join(c_float(v) for v in values) + " }"


def _paper_fnn_c(model: FuzzyNeuralNetwork) -> tuple[str, str]:
    """(header part, source part) of the paper's FNN."""
    values = model.parameter_values()
    scale = DISTANCE_UNITS[model.distance_unit]
    low, high = DISTANCE_DOMAIN
    bearing_low, bearing_high = BEARING_DOMAIN_DEG
    header = f"""\
/* fnn_steer: the deflection TG [deg] for one observation; stateless and reentrant.
 *   in[0..4]  d1..d5: fused distance of the left (-90 deg), left-front (-45), front (0), right-front (+45)
 *             and right (+90 deg) sensor group [cm]; each is clipped to {low:g}..{high:g} {model.distance_unit}
 *             (the paper: farther than {high:g} reads as {high:g}).
 *   in[5]     theta: bearing of the goal relative to the heading [deg], negative = goal to the left; clipped
 *             to {bearing_low:g}..{bearing_high:g}.
 *   returns   TG [deg], negative = turn left (counter-clockwise); 0 where no rule fires. Inputs must be
 *             finite (a NaN propagates to the output). */
float fnn_steer(const float in[6]);

/* fnn_reset: nothing to reset (this FNN has no memory); kept so firmware can treat both FNN kinds alike. */
void fnn_reset(void);
"""
    consequent_rows = []
    if model.consequents == "shared":
        table_name, table_type = "fnn_rule_consequent", "unsigned char"
        table_values = [str(label) for label in model.rule_base.deflection_index.tolist()]
        rule_output = "fnn_output[fnn_rule_consequent[rule]]"
    else:
        table_name, table_type = "fnn_rule_output", "float"
        table_values = [c_float(v) for v in model.rule_outputs.detach().double().tolist()]
        rule_output = "fnn_rule_output[rule]"
    width = max(len(v) for v in table_values)
    for index, (value, rule) in enumerate(zip(table_values, model.rule_base)):
        consequent_rows.append(f"    {value + ',':<{width + 1}} /* {index:3d}: {rule} */")
    outputs = ""
    if model.consequents == "shared":
        outputs = (f"/* Output singletons w1..w5 of TL, TLF, ST, TRF, TR [deg] (Eq. 13, shared by the rules with the label). */\n"
                   f"static const float fnn_output[5] = {_c_list([values[n] for n in OUTPUT_NAMES])};\n")
        table_comment = "consequent label of each rule (0..4 = TL, TLF, ST, TRF, TR)"
    else:
        table_comment = "output singleton of each rule [deg] (per-rule consequents)"
    if model.triangle == "half_width":
        triangle = "bearing[k] = value > 0.0f ? value : 0.0f;"
        triangle_comment = "Eq. 10 with half-width sigma6: support c +/- sigma6"
    else:
        triangle = "bearing[k] = offset < 0.5f * fnn_bearing_width ? value : 0.0f;"
        triangle_comment = "Eq. 10 read literally: support c +/- sigma6 / 2, a jump from 0.5 to 0 at its edges"
    scaled = "in[i]" if scale == 1.0 else f"in[i] * {c_float(scale)}"
    source = f"""\
/* The paper's parameter names (Tables 2-3) are given beside each array. Distances in {model.distance_unit}
 * (the 0..100 domain), angles in degrees. */
static const float fnn_near_centre[5] = {_c_list([values[n] for n in NEAR_CENTRE_NAMES])}; /* {', '.join(NEAR_CENTRE_NAMES)} */
static const float fnn_far_centre[5] = {_c_list([values[n] for n in FAR_CENTRE_NAMES])}; /* {', '.join(FAR_CENTRE_NAMES)} */
static const float fnn_distance_width[5] = {_c_list([values[n] for n in DISTANCE_WIDTH_NAMES])}; /* {', '.join(DISTANCE_WIDTH_NAMES)} */
static const float fnn_bearing_centre[5] = {_c_list([values[n] for n in BEARING_CENTRE_NAMES])}; /* {', '.join(BEARING_CENTRE_NAMES)}: L, LF, FR, RF, R */
static const float fnn_bearing_width = {c_float(values[BEARING_WIDTH_NAME])}; /* {BEARING_WIDTH_NAME} */
{outputs}
/* The {len(model.rule_base)} rules in grid order (rule base sha256 {model.rule_base.fingerprint[:16]}): rule j = 5 c + k has
 * bearing set k (0..4 = L, LF, FR, RF, R) and the distance labels of the bits of c, d1 the most
 * significant (0 = N, 1 = F). The table holds the {table_comment}. */
static const {table_type} {table_name}[{len(model.rule_base)}] = {{
{chr(10).join(consequent_rows)}
}};

static float fnn_clip(float x, float low, float high)
{{
    return x < low ? low : (x > high ? high : x);
}}

float fnn_steer(const float in[6])
{{
    float degree[5][2]; /* N and F degree of d1..d5 (Eqs. 8-9) */
    float bearing[5];   /* degrees of L, LF, FR, RF, R (Eq. 10) */
    float bearing_sum = 0.0f;
    /* The sum of all {len(model.rule_base)} firing strengths factorises: prod_i (N_i + F_i) * sum_k bearing_k (the grid is full). */
    float denominator = 1.0f;
    float numerator = 0.0f;
    const float theta = fnn_clip(in[5], {c_float(bearing_low)}, {c_float(bearing_high)});
    int i, c, k;

    for (i = 0; i < 5; ++i) {{
        const float x = fnn_clip({scaled}, {c_float(low)}, {c_float(high)});
        const float slope = 1.0f / fnn_distance_width[i];
        degree[i][0] = fnn_clip(1.0f - (x - fnn_near_centre[i]) * slope, 0.0f, 1.0f); /* Eq. 8 */
        degree[i][1] = fnn_clip(1.0f - (fnn_far_centre[i] - x) * slope, 0.0f, 1.0f);  /* Eq. 9 */
        denominator *= degree[i][0] + degree[i][1];
    }}
    for (k = 0; k < 5; ++k) {{
        /* {triangle_comment} */
        const float offset = fabsf(theta - fnn_bearing_centre[k]);
        const float value = 1.0f - offset * (1.0f / fnn_bearing_width);
        {triangle}
        bearing_sum += bearing[k];
    }}
    denominator *= bearing_sum;
    if (denominator == 0.0f) {{
        return 0.0f; /* no rule fires: straight on (as fnn_torch.inference) */
    }}
    /* Eqs. 11-13: strength of combination c (product AND), times the bearing-weighted outputs of its five rules. */
    for (c = 0; c < {NUM_DISTANCE_COMBINATIONS}; ++c) {{
        const float strength = degree[0][(c >> 4) & 1] * degree[1][(c >> 3) & 1] * degree[2][(c >> 2) & 1]
                               * degree[3][(c >> 1) & 1] * degree[4][c & 1];
        float weighted = 0.0f;
        if (strength == 0.0f) {{
            continue; /* most combinations do not fire: a distance is rarely both N and F */
        }}
        for (k = 0; k < 5; ++k) {{
            const int rule = 5 * c + k;
            weighted += bearing[k] * {rule_output};
        }}
        numerator += strength * weighted;
    }}
    return numerator / denominator;
}}

void fnn_reset(void)
{{
}}
"""
    return header, source


# ------------------------------------------------------------------------------------------ tracing
@dataclass(frozen=True)
class _Node:
    """One operation of a traced graph. ``op`` is a leaf (input, param, const) or an elementwise operation
    on the nodes ``args``; ``attr`` holds the leaf's column / name / value or a clip's bounds."""

    op: str
    args: tuple[int, ...] = ()
    attr: object = None


_BOOLEAN_OPS = ("gt", "lt")


class _Graph:
    """A straight-line expression graph; identical operations are stored once (common subexpressions)."""

    def __init__(self) -> None:
        self.nodes: list[_Node] = []
        self._index: dict[_Node, int] = {}

    def add(self, op: str, args: tuple[int, ...] = (), attr: object = None) -> int:
        node = _Node(op, args, attr)
        if node not in self._index:
            self._index[node] = len(self.nodes)
            self.nodes.append(node)
        return self._index[node]

    def is_boolean(self, index: int) -> bool:
        return self.nodes[index].op in _BOOLEAN_OPS

    def constant(self, value: float) -> int:
        return self.add("const", attr=float(value))

    def as_float(self, index: int) -> int:
        return self.add("to_float", (index,)) if self.is_boolean(index) else index

    def binary(self, op: str, a: int, b: int) -> int:
        a, b = self.as_float(a), self.as_float(b)
        one = self._index.get(_Node("const", (), 1.0))
        # x * 1 and 1 * x are exactly x in IEEE arithmetic: the traced code multiplies by the cm scale (1) and
        # starts every product of memberships at 1.0.
        if op == "mul" and one is not None and one in (a, b):
            return b if a == one else a
        return self.add(op, (a, b))

    def used(self, output: int) -> list[int]:
        """The nodes ``output`` depends on, in creation (= topological) order."""
        needed = {output}
        for index in range(output, -1, -1):
            if index in needed:
                needed.update(self.nodes[index].args)
        return sorted(needed)


class _UnsupportedOperation(Exception):
    """An operation of the traced model that the C writer cannot express (the export stops, naming it)."""


class _Symbol(torch.Tensor):
    """A value of the traced graph: a ``torch.Tensor`` subclass so that the model's tensor code path runs,
    every operation on it being recorded by ``__torch_function__`` instead of computed."""

    graph: _Graph
    node: int

    @staticmethod
    def make(graph: _Graph, node: int) -> _Symbol:
        symbol = torch.empty(0).as_subclass(_Symbol)
        symbol.graph, symbol.node = graph, node
        return symbol

    @classmethod
    def __torch_function__(cls, func, types, args=(), kwargs=None):
        name = getattr(func, "__name__", repr(func))
        graph = next(a.graph for a in args if isinstance(a, _Symbol))

        def node(value) -> int:
            if isinstance(value, _Symbol):
                return value.node
            if isinstance(value, (bool, int, float)):
                return graph.constant(float(value))
            raise _UnsupportedOperation(f"{name} on a {type(value).__name__}")

        if kwargs:
            raise _UnsupportedOperation(f"{name} with keyword arguments {sorted(kwargs)}")
        binary = {"add": "add", "__add__": "add", "__radd__": "add", "sub": "sub", "__sub__": "sub", "mul": "mul",
                  "__mul__": "mul", "__rmul__": "mul", "div": "div", "__truediv__": "div"}
        reflected = {"__rsub__": "sub", "__rdiv__": "div", "__rtruediv__": "div"}
        if name in binary:
            result = graph.binary(binary[name], node(args[0]), node(args[1]))
        elif name in reflected:
            result = graph.binary(reflected[name], node(args[1]), node(args[0]))
        elif name in ("neg", "__neg__", "abs", "__abs__"):
            result = graph.add(name.strip("_"), (graph.as_float(node(args[0])),))
        elif name in ("clip", "clamp", "clamp_min"):
            bounds = tuple(args[1:]) if name != "clamp_min" else (args[1], None)
            bounds = bounds + (None,) * (2 - len(bounds))
            if not all(bound is None or isinstance(bound, (int, float)) for bound in bounds):
                raise _UnsupportedOperation(f"{name} with tensor bounds")
            result = graph.add("clip", (graph.as_float(node(args[0])),),
                               tuple(None if b is None else float(b) for b in bounds))
        elif name in ("gt", "__gt__", "lt", "__lt__"):
            result = graph.add(name.strip("_"), (graph.as_float(node(args[0])), graph.as_float(node(args[1]))))
        elif name == "where":
            condition = node(args[0])
            if not graph.is_boolean(condition):
                raise _UnsupportedOperation("where on a non-boolean condition")
            result = graph.add("where", (condition, graph.as_float(node(args[1])), graph.as_float(node(args[2]))))
        elif name == "zeros_like":
            result = graph.constant(0.0)
        else:
            raise _UnsupportedOperation(name)
        return _Symbol.make(graph, result)


@dataclass(frozen=True)
class _Trace:
    graph: _Graph
    output: int
    parameters: dict[str, float]


def _trace_behaviour(model: BehaviourFusionFNN) -> _Trace:
    """Run the model's own evaluation on symbols: inputs and parameters in, the expression graph out.

    Raises:
        ValueError: the evaluation uses an operation the exporter cannot write (named), or the traced graph
            disagrees with ``forward`` (a bug of the exporter).
    """
    graph = _Graph()
    graph.constant(1.0)  # known up front so that products starting at 1.0 fold away (see _Graph.binary)
    parameters = model.values()
    symbols = {name: _Symbol.make(graph, graph.add("param", attr=name)) for name in parameters}
    columns = [_Symbol.make(graph, graph.add("input", attr=column)) for column in range(7)]
    try:
        # The model's own function (private but the single source of truth; see the module docstring).
        output = model._evaluate(symbols, columns)
    except _UnsupportedOperation as error:
        raise ValueError(f"export: the behaviour FNN uses the operation {error}, which the C/ONNX exporter cannot "
                         "write; keep the design piecewise polynomial (see fnn_torch/behaviour.py)") from None
    if not isinstance(output, _Symbol):
        raise ValueError("export: the behaviour FNN's output does not depend on its inputs")
    trace = _Trace(graph, output.node, parameters)
    _check_trace(model, trace)
    return trace


def _evaluate_trace(trace: _Trace, inputs: np.ndarray) -> np.ndarray:
    """The traced graph on (n, 7) float64 inputs, in numpy (the check against ``forward``)."""
    values: dict[int, np.ndarray | float] = {}
    with np.errstate(divide="ignore", invalid="ignore"):
        for index in trace.graph.used(trace.output):
            node = trace.graph.nodes[index]
            a = [values[arg] for arg in node.args]
            if node.op == "input":
                values[index] = inputs[:, node.attr]
            elif node.op == "param":
                values[index] = trace.parameters[node.attr]
            elif node.op == "const":
                values[index] = node.attr
            elif node.op == "clip":
                low, high = node.attr
                values[index] = np.clip(a[0], -np.inf if low is None else low, np.inf if high is None else high)
            else:
                operations = {"add": np.add, "sub": np.subtract, "mul": np.multiply, "div": np.divide, "neg": np.negative,
                              "abs": np.abs, "gt": np.greater, "lt": np.less, "where": np.where,
                              "to_float": lambda x: np.asarray(x, dtype=float)}
                values[index] = operations[node.op](*a)
    return np.broadcast_to(values[trace.output], (len(inputs),)).astype(float)


def _check_trace(model: BehaviourFusionFNN, trace: _Trace) -> None:
    """Hold the traced graph to ``forward`` (float64, on a copy) on inputs across and beyond the domains."""
    rng = np.random.default_rng(0)
    inputs = np.column_stack([rng.uniform(-10.0, 110.0, (512, 5)), rng.uniform(-100.0, 100.0, 512),
                              rng.uniform(-90.0, 90.0, 512)])
    with torch.no_grad():
        expected = copy.deepcopy(model).double()(torch.as_tensor(inputs)).numpy()
    error = float(np.max(np.abs(_evaluate_trace(trace, inputs) - expected)))
    if not error <= 1e-9:
        raise ValueError(f"export: the traced graph differs from the model by up to {error:g} deg (an exporter bug)")


# ------------------------------------------------------------------------------------------ the behaviour FNN in C
_INPUT_NAMES_C = ("d1_cm", "d2_cm", "d3_cm", "d4_cm", "d5_cm", "theta_deg", "memory_deg")


def _behaviour_c(model: BehaviourFusionFNN) -> tuple[str, str]:
    trace = _trace_behaviour(model)
    graph = trace.graph
    names = list(trace.parameters)
    used = graph.used(trace.output)
    expressions: dict[int, str] = {}
    lines: list[str] = []
    used_parameters = sorted({graph.nodes[i].attr for i in used if graph.nodes[i].op == "param"}, key=names.index)
    used_inputs = sorted({graph.nodes[i].attr for i in used if graph.nodes[i].op == "input"})
    temporaries = 0
    helpers: set[str] = set()  # static helpers the code calls (an unused static function is a warning)
    c_ops = {"add": "{0} + {1}", "sub": "{0} - {1}", "mul": "{0} * {1}", "div": "{0} / {1}", "neg": "-{0}",
             "abs": "fabsf({0})", "gt": "{0} > {1}", "lt": "{0} < {1}", "where": "{0} ? {1} : {2}",
             "to_float": "(float){0}"}
    for index in used:
        node = graph.nodes[index]
        if node.op == "input":
            expressions[index] = _INPUT_NAMES_C[node.attr]
            continue
        if node.op == "param":
            expressions[index] = f"p_{node.attr}"
            continue
        if node.op == "const":
            expressions[index] = c_float(node.attr)
            continue
        args = [expressions[arg] for arg in node.args]
        if node.op == "clip":
            low, high = node.attr
            if high is None:
                text = f"fnn_at_least({args[0]}, {c_float(low)})"
                helpers.add("fnn_at_least")
            elif low is None:
                text = f"{args[0]} > {c_float(high)} ? {c_float(high)} : {args[0]}"
            else:
                text = f"fnn_clip({args[0]}, {c_float(low)}, {c_float(high)})"
        else:
            text = c_ops[node.op].format(*args)
        kind = "int" if node.op in _BOOLEAN_OPS else "float"
        name = f"t{temporaries}"
        temporaries += 1
        lines.append(f"    const {kind} {name} = {text};")
        expressions[index] = name
    parameter_rows = [f"    {c_float(trace.parameters[name]) + ',':<16} /* [{i:2d}] {name} */" for i, name in enumerate(names)]
    aliases = [f"    const float p_{name} = fnn_param[{names.index(name)}];" for name in used_parameters]
    inputs = [f"    const float {_INPUT_NAMES_C[i]} = in[{i}];" for i in used_inputs]
    design_lines = []
    for behaviour in model.design.behaviours:
        activation = " OR ".join(map(str, behaviour.activation)) if behaviour.activation else "always (the base)"
        design_lines.append(f" *   {behaviour.name}: active when {activation}")
        design_lines += [f" *     {rule}" for rule in behaviour.rules]
    bearing_low, bearing_high = BEARING_DOMAIN_DEG
    low, high = DISTANCE_DOMAIN
    max_turn = c_float(MAX_DEFLECTION_DEG)
    decay = model.design.memory_decay
    rest = 1.0 - decay
    at_least = ("static float fnn_at_least(float x, float low)\n{\n    return x < low ? low : x;\n}\n\n"
                if "fnn_at_least" in helpers else "")
    header = f"""\
/* fnn_steer_with_memory: the deflection TG [deg] for one observation and a steering memory; pure
 * (no state), equal to BehaviourFusionFNN.forward.
 *   in[0..4]  d1..d5: fused distance of the left (-90 deg), left-front (-45), front (0), right-front (+45)
 *             and right (+90 deg) sensor group [cm]; each is clipped to {low:g}..{high:g}.
 *   in[5]     theta: bearing of the goal relative to the heading [deg], negative = goal to the left; clipped
 *             to {bearing_low:g}..{bearing_high:g}.
 *   in[6]     m: the steering memory [deg], m_k = {decay:g} m_(k-1) + {rest:g} TG_(k-1), an exponential average of
 *             the recent deflections (0 at the start); it keeps a manoeuvre turning the way it started.
 *   returns   TG [deg], negative = turn left (counter-clockwise). Inputs must be finite. */
float fnn_steer_with_memory(const float in[7]);

/* fnn_steer: the control-loop call, as BehaviourFusionFNN.predict: keeps the memory m in a static variable
 * (the only state; not reentrant: one controller per program), feeds it as in[6], clips the result TG to
 * +/-{MAX_DEFLECTION_DEG:g} deg, updates m = {decay:g} m + {rest:g} TG and returns TG. in[0..5] as above. */
float fnn_steer(const float in[6]);

/* fnn_reset: start a new run (m = 0); call it before the first fnn_steer of each run. */
void fnn_reset(void);
"""
    source = f"""\
/* The design (configs/fnn/behaviour.yaml), as the rules that the code below evaluates:
{chr(10).join(design_lines)}
 * Memberships are the paper's shoulders (Eqs. 8-9) and triangles (Eq. 10), AND is the product, each
 * behaviour's rules are normalised (Eq. 12; 0 when none fires) and a behaviour blends over what came before
 * it by its activation: y = (1 - a) y_before + a y_behaviour. */

/* The parameters by name (distances in cm, angles and outputs in degrees). */
static const float fnn_param[{len(names)}] = {{
{chr(10).join(parameter_rows)}
}};

static float fnn_clip(float x, float low, float high)
{{
    return x < low ? low : (x > high ? high : x);
}}

{at_least}float fnn_steer_with_memory(const float in[7])
{{
    /* Straight-line code traced from BehaviourFusionFNN._evaluate: t<n> are its intermediate values. */
{chr(10).join(aliases)}
{chr(10).join(inputs)}
{chr(10).join(lines)}
    return {expressions[trace.output]};
}}

static const float fnn_memory_decay = {c_float(decay)}; /* the design's memory_decay */
static float fnn_memory = 0.0f; /* the steering memory m [deg] */

float fnn_steer(const float in[6])
{{
    const float inputs[7] = {{ in[0], in[1], in[2], in[3], in[4], in[5], fnn_memory }};
    const float deflection = fnn_clip(fnn_steer_with_memory(inputs), -{max_turn}, {max_turn});
    fnn_memory = fnn_memory_decay * fnn_memory + (1.0f - fnn_memory_decay) * deflection;
    return deflection;
}}

void fnn_reset(void)
{{
    fnn_memory = 0.0f;
}}
"""
    return header, source


# ------------------------------------------------------------------------------------------ C assembly
def export_c(model, stem: str = "fnn", sections: Sequence[CSection] = ()) -> CExport:
    """The model (and ``sections``) as one C99 header + source pair.

    Args:
        model: a FuzzyNeuralNetwork or BehaviourFusionFNN.
        stem: file name without suffix; the source includes ``<stem>.h``.
        sections: more code for the same pair, placed after the FNN.

    Returns:
        The pair's text; deterministic (the same model and stem give the same bytes).

    Raises:
        ValueError: not an FNN, or a behaviour design that cannot be written in plain C.
    """
    _check_model(model)
    if isinstance(model, FuzzyNeuralNetwork):
        fnn_header, fnn_source = _paper_fnn_c(model)
    else:
        fnn_header, fnn_source = _behaviour_c(model)
    guard = f"{_identifier(Path(stem).name)}_H"
    fingerprint = model_fingerprint(model)
    parts = "".join(f"\n *   - {section.title}" for section in sections)
    banner = f"""\
/* Generated by export-fnn ({FORMAT}); do not edit: regenerate from the checkpoint.
 * Model: {_describe(model)}
 * Model sha256: {fingerprint}
 * Contents:
 *   - the controller: fnn_steer (and fnn_reset{', fnn_steer_with_memory' if has_memory(model) else ''}){parts}
 * Portable C99, float32, no heap, no library calls (fabsf from <math.h> only, which compilers inline).
 * Units: distances in cm, angles in degrees; negative angles are to the left, as in the paper. */
"""
    section_headers = "".join(f"\n/* ==== {s.title} ==== */\n{s.header}" for s in sections)
    section_sources = "".join(f"\n/* ==== {s.title} ==== */\n{s.source}" for s in sections)
    header = f"""\
{banner}
#ifndef {guard}
#define {guard}

#ifdef __cplusplus
extern "C" {{
#endif

#define FNN_INPUTS 6 /* fnn_steer's inputs: d1..d5 [cm], theta [deg] */
#define FNN_HAS_MEMORY {1 if has_memory(model) else 0} /* 1: the controller keeps a steering memory (see fnn_steer) */

/* ==== the controller ==== */
{fnn_header}{section_headers}
#ifdef __cplusplus
}}
#endif

#endif /* {guard} */
"""
    source = f"""\
{banner}
#include "{Path(stem).name}.h"

#include <math.h>

/* ==== the controller ==== */
{fnn_source}{section_sources}"""
    return CExport(Path(stem).name, header, source)


# ------------------------------------------------------------------------------------------ ONNX
class _OnnxBuilder:
    """Nodes and initializers of one graph, named in the order they are made (deterministic)."""

    def __init__(self) -> None:
        try:
            import onnx
        except ImportError:
            raise ValueError(_ONNX_HINT) from None
        self.onnx = onnx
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


def _behaviour_onnx(model: BehaviourFusionFNN, b: _OnnxBuilder) -> None:
    trace = _trace_behaviour(model)
    graph = trace.graph
    names: dict[int, str] = {}
    used = graph.used(trace.output)
    ops = {"add": "Add", "sub": "Sub", "mul": "Mul", "div": "Div", "neg": "Neg", "abs": "Abs", "gt": "Greater",
           "lt": "Less", "where": "Where"}
    for index in used:
        node = graph.nodes[index]
        args = [names[arg] for arg in node.args]
        if node.op == "input":
            names[index] = b.node("Gather", ["inputs", b.constant(node.attr, np.int64)], name=_INPUT_NAMES_C[node.attr], axis=1)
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
    _check_model(model)
    builder = _OnnxBuilder()
    if isinstance(model, FuzzyNeuralNetwork):
        _paper_fnn_onnx(model, builder)
    else:
        _behaviour_onnx(model, builder)
    inputs = [f"{name} [{unit}]" for name, unit, _ in INPUT_DESCRIPTIONS]
    if has_memory(model):
        inputs.append(f"{MEMORY_INPUT[0]} [{MEMORY_INPUT[1]}]")
    doc = (f"{_describe(model)}. inputs (batch, {input_count(model)}): {', '.join(inputs)}; "
           "output deflection_deg (batch,): TG [deg], negative = turn left.")
    metadata = {"model_sha256": model_fingerprint(model), "inputs": ", ".join(inputs),
                "output": "deflection_deg: TG [deg], negative = turn left", "export_format": FORMAT}
    return builder.model(input_count(model), doc, metadata)


# ------------------------------------------------------------------------------------------ YAML
def _readable(value: float, dtype: torch.dtype) -> float:
    """The shortest decimal that is still exactly the parameter in its dtype (a float32 9.95 prints as 9.95,
    not 9.949999809265137)."""
    if dtype == torch.float32:
        return float(np.format_float_positional(np.float32(value), unique=True, trim="0"))
    return float(value)


def export_yaml(model) -> str:
    """The parameters in human-readable form: inputs and output with units, every parameter (exactly, in the
    shortest decimal of the model's dtype), the fuzzy sets as breakpoints, and the rules as text."""
    _check_model(model)
    dtype = next(iter(model.parameters())).dtype
    inputs = [{"name": n, "unit": u, "meaning": m} for n, u, m in INPUT_DESCRIPTIONS]
    if has_memory(model):
        inputs.append(dict(zip(("name", "unit", "meaning"), MEMORY_INPUT)))
    document: dict = {"format": FORMAT, "model": type(model).__name__, "model_sha256": model_fingerprint(model),
                      "inputs": inputs, "output": dict(zip(("name", "unit", "meaning"), OUTPUT_DESCRIPTION))}
    if isinstance(model, FuzzyNeuralNetwork):
        values = {name: _readable(value, dtype) for name, value in model.parameter_values().items()}
        unit = model.distance_unit
        document["options"] = model.options()
        document["rule_base_sha256"] = model.rule_base.fingerprint
        document["parameters"] = values
        sets = {}
        for name, near, far, width in zip(DISTANCE_NAMES, NEAR_CENTRE_NAMES, FAR_CENTRE_NAMES, DISTANCE_WIDTH_NAMES):
            sets[name] = {f"N (1 below, 0 from) [{unit}]": [values[near], _readable(values[near] + values[width], dtype)],
                          f"F (0 below, 1 from) [{unit}]": [_readable(values[far] - values[width], dtype), values[far]]}
        sets["theta"] = {f"{label} (centre, half-width) [deg]": [values[c], values[BEARING_WIDTH_NAME]]
                         for label, c in zip(BEARING_LABELS, BEARING_CENTRE_NAMES)}
        document["sets"] = sets
        if model.consequents == "shared":
            document["outputs [deg]"] = {label: values[n] for label, n in zip(DEFLECTION_LABELS, OUTPUT_NAMES)}
            document["rules"] = [str(rule) for rule in model.rule_base]
        else:
            document["rules"] = [{"rule": str(rule), "TG_deg": _readable(value, dtype)}
                                 for rule, value in zip(model.rule_base, model.rule_outputs.detach().double().tolist())]
    else:
        design = model.design
        document["parameters"] = {name: _readable(value, dtype) for name, value in model.values().items()}
        document["groups"] = dict(design.groups)
        document["behaviours"] = [{"name": b.name, "activation": [str(lit) for lit in b.activation] or "always (the base)",
                                   "rules": [str(rule) for rule in b.rules]} for b in design.behaviours]
    header = (f"# export-fnn: the parameters of a {type(model).__name__} in readable form ({FORMAT}).\n"
              "# Distances in cm, angles and outputs in degrees; negative = left. Full precision; the checkpoint is "
              "what loads.\n")
    return header + yaml.safe_dump(document, sort_keys=False, width=120, allow_unicode=False)


# ------------------------------------------------------------------------------------------ writing
def output_paths(fmt: str, out: str | os.PathLike) -> list[Path]:
    """Where :func:`write_export` puts a format: C: ``<out>.h`` and ``<out>.c`` (a ``.c`` or ``.h`` suffix of
    ``out`` is dropped); ONNX and YAML: ``out`` itself."""
    out = Path(out)
    if fmt == "c":
        stem = out.with_suffix("") if out.suffix in (".c", ".h") else out
        return [stem.with_name(stem.name + ".h"), stem.with_name(stem.name + ".c")]
    if fmt in ("onnx", "yaml"):
        return [out]
    raise ValueError(f"export format must be one of {', '.join(EXPORT_FORMATS)}, got {fmt!r}")


def write_export(model, fmt: str, out: str | os.PathLike, sections: Sequence[CSection] = ()) -> list[Path]:
    """Export ``model`` as ``fmt`` to ``out`` (see :func:`output_paths`), each file written atomically.

    Returns:
        The paths written.
    """
    paths = output_paths(fmt, out)
    if fmt == "c":
        if paths[0].stem == "" or not re.fullmatch(r"[A-Za-z_][0-9A-Za-z_\-]*", paths[0].stem):
            raise ValueError(f"--out {out}: the C file name must be a plain identifier (letters, digits, _ or -)")
        pair = export_c(model, paths[0].stem, sections)
        atomic_write_text(paths[0], pair.header)
        atomic_write_text(paths[1], pair.source)
    elif fmt == "onnx":
        atomic_write_bytes(paths[0], export_onnx(model))
    else:
        atomic_write_text(paths[0], export_yaml(model))
    return paths


# ------------------------------------------------------------------------------------------ checking the C
def find_c_compiler() -> str | None:
    """The machine's C compiler (``$CC``, else cc, gcc or clang on PATH), or None."""
    candidates = [os.environ["CC"]] if os.environ.get("CC") else []
    candidates += ["cc", "gcc", "clang"]
    return next((path for path in map(shutil.which, candidates) if path), None)


def compile_c(sources: Sequence[str | os.PathLike], output: str | os.PathLike, *, flags: Sequence[str] = STRICT_C_FLAGS,
              object_only: bool = False, shared: bool = False, extra: Sequence[str] = ()) -> Path:
    """Compile C sources with the machine's compiler (for the tests and scripts/bench_export.py).

    Args:
        sources: the .c files.
        output: the object file, shared library or executable to write.
        flags: compiler flags (default :data:`STRICT_C_FLAGS`).
        object_only: compile only (``-c``, one source).
        shared: link a shared library (``-shared -fPIC``).
        extra: more arguments (defines, include paths, libraries).

    Raises:
        RuntimeError: no compiler, or the compiler failed (its messages included).
    """
    compiler = find_c_compiler()
    if compiler is None:
        raise RuntimeError("no C compiler found (set CC, or install gcc or clang)")
    command = [compiler, *flags, *(["-c"] if object_only else []), *(["-shared", "-fPIC"] if shared else []),
               *map(str, sources), "-o", str(output), *extra]
    result = subprocess.run(command, capture_output=True, text=True)
    if result.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} failed:\n{result.stdout}{result.stderr}")
    return Path(output)


def undefined_symbols(object_file: str | os.PathLike) -> list[str]:
    """Symbols an object file needs from elsewhere (``nm -u``): none means no libm and no libc."""
    nm = shutil.which("nm")
    if nm is None:
        raise RuntimeError("nm not found (binutils)")
    result = subprocess.run([nm, "-u", str(object_file)], capture_output=True, text=True, check=True)
    return [line.split()[-1] for line in result.stdout.splitlines() if line.strip()]
