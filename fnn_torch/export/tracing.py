"""Tracing the behaviour-fusion FNN into an expression graph, from which its C and ONNX are written.

``BehaviourFusionFNN._evaluate`` runs once on symbolic tensors (:class:`_Symbol`, a ``torch.Tensor``
subclass that records every operation through ``__torch_function__``); the result is a straight-line graph
of elementwise float operations. The C writer and the ONNX writer both walk that graph, so neither can
drift from the model; :func:`trace_behaviour` holds the graph to ``forward`` before anyone uses it.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import torch

from fnn_torch.behaviour import BehaviourFusionFNN

#: Names of the traced model's seven inputs (the C variables and the ONNX node names).
INPUT_NAMES = ("d1_cm", "d2_cm", "d3_cm", "d4_cm", "d5_cm", "theta_deg", "memory_deg")


@dataclass(frozen=True)
class _Node:
    """One operation of a traced graph. ``op`` is a leaf (input, param, const) or an elementwise operation
    on the nodes ``args``; ``attr`` holds the leaf's column / name / value or a clip's bounds."""

    op: str
    args: tuple[int, ...] = ()
    attr: object = None


BOOLEAN_OPS = ("gt", "lt")


class Graph:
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
        return self.nodes[index].op in BOOLEAN_OPS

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

    graph: Graph
    node: int

    @staticmethod
    def make(graph: Graph, node: int) -> _Symbol:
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
class Trace:
    graph: Graph
    output: int
    parameters: dict[str, float]


def trace_behaviour(model: BehaviourFusionFNN) -> Trace:
    """Run the model's own evaluation on symbols: inputs and parameters in, the expression graph out.

    Raises:
        ValueError: the evaluation uses an operation the exporter cannot write (named), or the traced graph
            disagrees with ``forward`` (a bug of the exporter).
    """
    graph = Graph()
    graph.constant(1.0)  # known up front so that products starting at 1.0 fold away (see Graph.binary)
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
    trace = Trace(graph, output.node, parameters)
    _check_trace(model, trace)
    return trace


def _evaluate_trace(trace: Trace, inputs: np.ndarray) -> np.ndarray:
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


def _check_trace(model: BehaviourFusionFNN, trace: Trace) -> None:
    """Hold the traced graph to ``forward`` (float64, on a copy) on inputs across and beyond the domains."""
    rng = np.random.default_rng(0)
    inputs = np.column_stack([rng.uniform(-10.0, 110.0, (512, 5)), rng.uniform(-100.0, 100.0, 512),
                              rng.uniform(-90.0, 90.0, 512)])
    with torch.no_grad():
        expected = copy.deepcopy(model).double()(torch.as_tensor(inputs)).numpy()
    error = float(np.max(np.abs(_evaluate_trace(trace, inputs) - expected)))
    if not error <= 1e-9:
        raise ValueError(f"export: the traced graph differs from the model by up to {error:g} deg (an exporter bug)")
