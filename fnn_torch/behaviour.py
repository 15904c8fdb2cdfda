"""The behaviour-fusion FNN: the paper's fuzzy machinery with rules that fuse behaviours by priority.

The design (rules, sets, initial values) is data, ``configs/fnn/behaviour.yaml``; its header says why each
part is there. In short: zero-order TSK rules with product AND (Eq. 11) over the paper's N/F shoulders
(Eqs. 8-9) and bearing triangles (Eq. 10), normalised per behaviour (Eq. 12) and weighted-summed (Eq. 13);
behaviours blend in order, ``y = (1 - a) * y_before + a * y_behaviour``, where the activation ``a`` is the
fuzzy (probabilistic) OR of the memberships it lists. A derived set, "side is L" / "side is R", is a
ramp of the free space on either side, the goal's side and the previous turn, which makes an obstacle
straight ahead be passed on one side decisively.

Inputs: (batch, 6) ``[d1..d5 cm, theta deg]`` or (batch, 7) with the steering memory m [deg] as the seventh
column (0 when absent): ``m_k = decay * m_(k-1) + (1 - decay) * TG_(k-1)``, an exponential average of the
recent deflections (:func:`steering_memory`). The control loop's ``predict`` keeps m as its recurrent
state. Output: (batch,) deflection TG [deg], negative = left.

Every number of the design is an ``nn.Parameter`` named ``<group>_<set>_centre`` / ``_width``,
``theta_<set>`` / ``theta_width``, ``side_<gain>`` and ``out_<name>``; the same function runs on tensors
(training, batches) and on plain floats (one observation per control step, tens of microseconds).
"""

from __future__ import annotations

import io
import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from torch import nn

from fnn_torch import membership
from fnn_torch.atomic import atomic_write_bytes, atomic_write_text
from fnn_torch.checkpoint import read_checkpoint
from fnn_torch.policy import MAX_DEFLECTION_DEG, as_observation_batch, deflection_to_action, steering_memory_state
from fnn_torch.settings import CONFIG_DIR
from ugv_common.config import check_keys, parse_yaml, read_text_file, shown

DESIGN_PATH = CONFIG_DIR / "behaviour.yaml"
FORMAT = "fnn_torch.BehaviourFusionFNN/1"
DISTANCE_INPUTS = ("d1", "d2", "d3", "d4", "d5")
BEARING_SETS = ("L", "LF", "FR", "RF", "R")
SIDE_CHOICE_KEYS = ("steepness", "free_gain", "goal_gain", "bias", "memory_gain")
_LITERAL = re.compile(r"^(d[1-5]|theta|side|memory) is (not )?([A-Z]+)$")
_RULE = re.compile(r"^IF (.+) THEN (-?)([a-z_]+)$")


@dataclass(frozen=True)
class Literal:
    """One antecedent term, ``<variable> is [not] <set>``; `not` is the complement 1 - mu."""

    variable: str
    label: str
    negated: bool = False

    def __str__(self) -> str:
        return f"{self.variable} is {'not ' if self.negated else ''}{self.label}"


@dataclass(frozen=True)
class BehaviourRule:
    """IF literal AND literal ... THEN sign * output."""

    literals: tuple[Literal, ...]
    output: str
    sign: float

    def __str__(self) -> str:
        return f"IF {' AND '.join(map(str, self.literals))} THEN {'-' if self.sign < 0 else ''}{self.output}"


@dataclass(frozen=True)
class Behaviour:
    name: str
    rules: tuple[BehaviourRule, ...]
    activation: tuple[Literal, ...]  # empty: the base behaviour (activation 1)


def _parse_literal(text: str, where: str) -> Literal:
    match = _LITERAL.match(text.strip())
    if not match:
        raise ValueError(f"{where}: cannot read {text.strip()!r}; expected '<d1..d5|theta|side|memory> is [not] <SET>'")
    return Literal(match.group(1), match.group(3), bool(match.group(2)))


class BehaviourDesign:
    """The parsed, validated design file.

    Raises:
        ValueError: naming the key, rule or set that is wrong.
    """

    def __init__(self, document: Mapping[str, Any], source: str = "design"):
        self.source = source
        known = {"format", "memberships", "groups", "bearing", "side_choice", "memory_decay", "outputs", "behaviours"}
        check_keys(source, document, sorted(known))
        if document.get("format", FORMAT) != FORMAT:
            raise ValueError(f"{source}: format must be {FORMAT!r}, got {document.get('format')!r}")
        self.memberships = {}
        for group, sets in document["memberships"].items():
            for label, spec in sets.items():
                if spec.get("shape") not in ("near", "far") or set(spec) != {"shape", "centre", "width"}:
                    raise ValueError(f"{source}: memberships.{group}.{label}: need shape near|far, centre, width")
                if not float(spec["width"]) > 0:
                    raise ValueError(f"{source}: memberships.{group}.{label}.width must be > 0, got {spec['width']}")
                self.memberships[(group, label)] = (spec["shape"], float(spec["centre"]), float(spec["width"]))
        self.groups = dict(document["groups"])
        if set(self.groups) != set(DISTANCE_INPUTS):
            raise ValueError(f"{source}: groups must map each of {list(DISTANCE_INPUTS)} to a membership group")
        self.bearing = {label: float(document["bearing"][label]) for label in BEARING_SETS}
        self.bearing_width = float(document["bearing"]["width"])
        self.side_choice = {key: float(document["side_choice"][key]) for key in SIDE_CHOICE_KEYS}
        self.memory_decay = float(document["memory_decay"])
        if not 0.0 <= self.memory_decay < 1.0:
            raise ValueError(f"{source}: memory_decay must be in [0, 1), got {self.memory_decay}")
        self.outputs = {name: float(value) for name, value in document["outputs"].items()}
        self.behaviours = []
        for b_index, spec in enumerate(document["behaviours"]):
            where = f"{source}: behaviours[{b_index}]"
            rules = []
            for r_index, text in enumerate(spec["rules"]):
                match = _RULE.match(" ".join(str(text).split()))
                if not match:
                    raise ValueError(f"{where}.rules[{r_index}]: cannot read {text!r}; expected 'IF ... THEN [-]output'")
                literals = tuple(self._checked(_parse_literal(part, f"{where}.rules[{r_index}]"), f"{where}.rules[{r_index}]")
                                 for part in match.group(1).split(" AND "))
                if match.group(3) not in self.outputs:
                    raise ValueError(f"{where}.rules[{r_index}]: unknown output {match.group(3)!r}; outputs: {sorted(self.outputs)}")
                rules.append(BehaviourRule(literals, match.group(3), -1.0 if match.group(2) else 1.0))
            activation = tuple(self._checked(_parse_literal(t, f"{where}.activation"), f"{where}.activation")
                               for t in spec.get("activation", []))
            if b_index == 0 and activation:
                raise ValueError(f"{where}: the first behaviour is the base and takes no activation")
            if b_index > 0 and not activation:
                raise ValueError(f"{where}: needs an activation (the memberships that make it take over)")
            self.behaviours.append(Behaviour(str(spec["name"]), tuple(rules), activation))

    def _checked(self, literal: Literal, where: str) -> Literal:
        if literal.variable == "theta":
            ok = literal.label in BEARING_SETS
        elif literal.variable == "side":
            ok = literal.label in ("L", "R")
        elif literal.variable == "memory":
            ok = ("memory", literal.label) in self.memberships
        else:
            ok = (self.groups[literal.variable], literal.label) in self.memberships
        if not ok:
            raise ValueError(f"{where}: {literal} names a set that {literal.variable} does not have")
        return literal

    @classmethod
    def load(cls, path: str | os.PathLike | None = None) -> "BehaviourDesign":
        path = Path(path) if path is not None else DESIGN_PATH
        document = parse_yaml(read_text_file(path, "behaviour design"), str(path))
        if not isinstance(document, Mapping):
            raise ValueError(f"{path}: expected a mapping (the behaviour design), got {shown(document)}")
        return cls(document, source=str(path))

    def initial_values(self) -> dict[str, float]:
        """Every parameter's design value, by parameter name."""
        values = {}
        for (group, label), (_, centre, width) in self.memberships.items():
            values[f"{group}_{label}_centre"] = centre
            values[f"{group}_{label}_width"] = width
        values.update({f"theta_{label}": centre for label, centre in self.bearing.items()})
        values["theta_width"] = self.bearing_width
        values.update({f"side_{key}": value for key, value in self.side_choice.items()})
        values.update({f"out_{name}": value for name, value in self.outputs.items()})
        return values


def steering_memory(previous_deg: np.ndarray, episode_steps: np.ndarray, decay: float) -> np.ndarray:
    """The memory input for logged data: m_k from the previous deflections TG_(k-1) of each row.

    Args:
        previous_deg: (n,) deflection executed at the step before each row [deg] (0 at an episode start).
        episode_steps: (n,) step index of each row within its episode; rows of an episode are consecutive.
        decay: the design's memory decay.

    Returns:
        (n,) memory m [deg], as the controller's own state would have held it.
    """
    memory = np.zeros(len(previous_deg))
    value = 0.0
    for i, (previous, step) in enumerate(zip(np.asarray(previous_deg, float).tolist(), np.asarray(episode_steps).tolist())):
        value = 0.0 if step == 0 else decay * value + (1.0 - decay) * previous
        memory[i] = value
    return memory


def _ramp(x):
    """The side-choice membership: a linear ramp from 0 to 1 around x = 0 with the logistic's slope (1/4).

    A ramp instead of a logistic keeps the whole controller piecewise polynomial, so it ports exactly to
    C without libm (export-fnn), and it is as decisive: both saturate a few units away from the tie.
    """
    return membership.clip(0.5 + x / 4.0, 0.0, 1.0)


def _ratio(numerator, denominator):
    """numerator / denominator, 0 where no rule fires (denominator 0): a finite answer, never NaN."""
    if isinstance(denominator, torch.Tensor):
        safe = denominator.clamp_min(1e-12)
        return torch.where(denominator > 1e-12, numerator / safe, torch.zeros_like(numerator))
    if isinstance(denominator, np.ndarray):
        return np.where(denominator > 1e-12, numerator / np.maximum(denominator, 1e-12), 0.0)
    return numerator / denominator if denominator > 1e-12 else 0.0


class BehaviourFusionFNN(nn.Module):
    """Differentiable behaviour-fusion fuzzy controller; see the module docstring.

    Args:
        design: the parsed design (default ``configs/fnn/behaviour.yaml``).
        values: parameter values overriding the design's (e.g. a trained checkpoint's).
        dtype: floating dtype of the parameters.
    """

    #: The env ``max_turn_deg`` [deg] that the actions of ``predict`` are scaled for.
    max_turn_deg: float = MAX_DEFLECTION_DEG

    def __init__(self, design: BehaviourDesign | None = None, values: Mapping[str, float] | None = None,
                 dtype: torch.dtype | None = None):
        super().__init__()
        self.design = design if design is not None else BehaviourDesign.load()
        initial = self.design.initial_values()
        if values is not None:
            unknown = set(values) - set(initial)
            if unknown:
                raise ValueError(f"unknown behaviour-FNN parameters {sorted(unknown)}")
            initial.update({k: float(v) for k, v in values.items()})
        dtype = torch.get_default_dtype() if dtype is None else dtype
        self._names = tuple(initial)
        for name, value in initial.items():
            self.register_parameter(name, nn.Parameter(torch.tensor(value, dtype=dtype)))

    # ----------------------------------------------------------------- the function
    def _evaluate(self, p: Mapping[str, Any], columns, trace: list | None = None):
        """TG [deg] from parameter values `p` and input columns (floats or (batch,) tensors).

        With `trace` (float inputs only), appends (behaviour, activation, [(share, value, rule)]) per behaviour.
        """
        design = self.design
        distances = [membership.distance_to_domain(columns[i]) for i in range(5)]
        theta = membership.bearing_to_domain(columns[5])
        memory_deg = columns[6]
        cache: dict[tuple[str, str], Any] = {}

        def mu(variable: str, label: str):
            key = (variable, label)
            if key not in cache:
                if variable == "theta":
                    cache[key] = membership.triangle(theta, p[f"theta_{label}"], p["theta_width"])
                elif variable == "memory":
                    shape = design.memberships[("memory", label)][0]
                    function = membership.near_shoulder if shape == "near" else membership.far_shoulder
                    cache[key] = function(memory_deg, p[f"memory_{label}_centre"], p[f"memory_{label}_width"])
                elif variable == "side":
                    d1, d2, _, d4, d5 = distances
                    memory = membership.clip(memory_deg / p["out_avoid_front"], -1.0, 1.0)
                    left = _ramp(p["side_steepness"] * (p["side_free_gain"] * ((d1 + d2) - (d4 + d5)) / 100.0
                                                          - p["side_goal_gain"] * theta / 80.0 + p["side_bias"]
                                                          - p["side_memory_gain"] * memory))
                    cache[("side", "L")], cache[("side", "R")] = left, 1.0 - left
                else:
                    group = design.groups[variable]
                    shape = design.memberships[(group, label)][0]
                    function = membership.near_shoulder if shape == "near" else membership.far_shoulder
                    x = distances[DISTANCE_INPUTS.index(variable)]
                    cache[key] = function(x, p[f"{group}_{label}_centre"], p[f"{group}_{label}_width"])
            return cache[key]

        def truth(literal: Literal):
            value = mu(literal.variable, literal.label)
            return 1.0 - value if literal.negated else value

        output = None
        for behaviour in design.behaviours:
            strengths = []
            for rule in behaviour.rules:
                strength = 1.0
                for literal in rule.literals:
                    strength = strength * truth(literal)
                strengths.append(strength)
            total = sum(strengths)
            values = [rule.sign * p[f"out_{rule.output}"] for rule in behaviour.rules]
            y = _ratio(sum(s * v for s, v in zip(strengths, values)), total)
            if not behaviour.activation:
                activation, output = 1.0, y
            else:
                inactive = 1.0
                for literal in behaviour.activation:
                    inactive = inactive * (1.0 - truth(literal))
                activation = 1.0 - inactive
                output = (1.0 - activation) * output + activation * y
            if trace is not None:
                shares = [s / total if total > 1e-12 else 0.0 for s in strengths]
                trace.append((behaviour.name, activation, list(zip(shares, values, behaviour.rules))))
        return output

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        """(batch, 6) or (batch, 7) inputs -> (batch,) deflection TG [deg]."""
        if inputs.ndim != 2 or inputs.shape[1] not in (6, 7):
            raise ValueError(f"inputs must have shape (batch, 6) or (batch, 7), got {tuple(inputs.shape)}")
        columns = list(inputs.unbind(1))
        if len(columns) == 6:
            columns.append(torch.zeros_like(columns[0]))
        return self._evaluate(self._parameters, columns)

    # ----------------------------------------------------------------- control loop
    def values(self) -> dict[str, float]:
        """Parameter values by name, as floats."""
        return {name: self._parameters[name].item() for name in self._names}

    @property
    def memory_decay(self) -> float:
        return self.design.memory_decay

    def deflection_deg(self, observations: np.ndarray, memory_deg: np.ndarray | None = None) -> np.ndarray:
        """(n, 6) checked observations (+ optional (n,) memory m [deg]) -> (n,) TG [deg], float64, no autograd.

        The rows are evaluated at once as float64 columns: every operation is elementwise, so each row gets the
        bits it gets alone as Python floats (tested)."""
        p = self.values()
        observations = np.asarray(observations, dtype=float)
        memory = np.zeros(len(observations)) if memory_deg is None else np.asarray(memory_deg, dtype=float).reshape(-1)
        output = self._evaluate(p, [*observations.T, memory])
        return np.broadcast_to(np.asarray(output, dtype=float), (len(observations),)).copy()

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """The common call: ``state`` is the steering memory m [deg] (None or a new episode: 0).

        Returns:
            ``(action, state)``: float32 TG / 80 in [-1, 1], shape (1,) or (n, 1), and the memory for the
            next step, ``decay * m + (1 - decay) * TG``.

        Raises:
            ValueError: wrong shape, or a NaN / infinite entry.
        """
        batch, single = as_observation_batch(observation)
        memory = steering_memory_state(state, episode_start, len(batch))
        deflection = np.clip(self.deflection_deg(batch, memory), -MAX_DEFLECTION_DEG, MAX_DEFLECTION_DEG)
        decay = self.design.memory_decay
        return deflection_to_action(deflection, single), decay * memory + (1.0 - decay) * deflection

    def explain(self, observation, memory_deg: float = 0.0, top_k: int = 3) -> str:
        """Which behaviours act and which rules fire for one observation, as readable text."""
        batch, single = as_observation_batch(observation)
        if not single:
            raise ValueError(f"explain() takes one observation of shape (6,), got shape {np.shape(observation)}")
        trace: list = []
        deflection = self._evaluate(self.values(), [*batch[0].tolist(), float(memory_deg)], trace)
        distances = ", ".join(f"{v:g}" for v in batch[0, :5])
        lines = [f"TG = {deflection:.2f} deg (action {deflection / MAX_DEFLECTION_DEG:+.3f}) for d1..d5 = [{distances}] cm, "
                 f"theta = {batch[0, 5]:g} deg, memory = {memory_deg:g} deg"]
        for name, activation, rules in trace:
            lines.append(f"{name} (activation {activation:.2f}):")
            for share, value, rule in sorted(rules, key=lambda r: -r[0])[:top_k]:
                if share > 0:
                    lines.append(f"  {share:.3f}  {value:+7.2f} deg  {rule}")
        return "\n".join(lines)

    def extra_repr(self) -> str:
        rules = sum(len(b.rules) for b in self.design.behaviours)
        behaviours = ", ".join(b.name for b in self.design.behaviours)
        return f"behaviours=[{behaviours}], rules={rules}, parameters={len(self._names)}"

    def to_table(self) -> str:
        """All parameters with two decimals, grouped like the design file."""
        return "\n".join(f"{name:<24} {value:10.2f}" for name, value in self.values().items())

    # ----------------------------------------------------------------- persistence
    def save(self, path: str | os.PathLike) -> Path:
        """Write the checkpoint `path` (torch) and its readable twin `path.with_suffix(".yaml")`, atomically."""
        path = Path(path)
        if path.suffix == ".yaml":
            raise ValueError(f"{path}: give the checkpoint path (e.g. model.pt); the .yaml twin is written beside it")
        checkpoint = {"format": FORMAT, "design_source": self.design.source, "values": self.values()}
        buffer = io.BytesIO()
        torch.save(checkpoint, buffer)
        yaml_path = path.with_suffix(".yaml")
        atomic_write_text(yaml_path, "# BehaviourFusionFNN parameters (full precision); load() reads the checkpoint beside it.\n"
                          + yaml.safe_dump({"format": FORMAT, "values": self.values()}, sort_keys=False))
        atomic_write_bytes(path, buffer.getvalue())
        return yaml_path

    @classmethod
    def load(cls, path: str | os.PathLike, design: BehaviourDesign | None = None) -> "BehaviourFusionFNN":
        """Read a checkpoint written by :meth:`save` (its parameter names must match the design).

        Raises:
            ValueError: naming the file and the field: not such a checkpoint (or one holding anything but
                tensors and plain data, which is not loaded), or parameters that do not fit the design, are
                not finite, or give a width <= 0.
        """
        path = Path(path)
        checkpoint = read_checkpoint(path, FORMAT)
        check_keys(str(path), checkpoint, ("format", "design_source", "values"))
        design = design if design is not None else BehaviourDesign.load()
        values = checkpoint.get("values")
        if not isinstance(values, Mapping):
            raise ValueError(f"{path}: values: expected a mapping of parameter values, got {type(values).__name__}")
        expected = set(design.initial_values())
        if set(values) != expected:
            names = sorted(map(str, set(values) ^ expected))
            raise ValueError(f"{path}: values: parameters {names[:8]} do not match the design {design.source}")
        for name, value in values.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"{path}: values.{name}: expected a finite number, got {shown(value)}")
            if name.endswith("_width") and not value > 0:
                raise ValueError(f"{path}: values.{name}: a width must be > 0, got {value!r}")
        return cls(design, values)
