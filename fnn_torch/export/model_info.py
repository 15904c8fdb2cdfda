"""What every export format says about a model: its kind, its inputs and output with units, its fingerprint.

The C banner, the ONNX metadata and the YAML header all take these from here, so the three formats
describe a model in the same words and name it by the same sha256.
"""

from __future__ import annotations

import hashlib
import json

import numpy as np

from fnn_torch.behaviour import BehaviourFusionFNN
from fnn_torch.fnn import FuzzyNeuralNetwork
from fnn_torch.grid_fnn import SET_LABELS, GridFNN

#: Version of the export formats, written into every file.
FORMAT = "fnn_torch.export/1"
INPUT_DESCRIPTIONS = (
    ("d1", "cm", "left sensor group (-90 deg)"),
    ("d2", "cm", "left-front sensor group (-45 deg)"),
    ("d3", "cm", "front sensor group (0 deg)"),
    ("d4", "cm", "right-front sensor group (+45 deg)"),
    ("d5", "cm", "right sensor group (+90 deg)"),
    ("theta", "deg", "bearing of the goal relative to the heading, negative = to the left"),
)
#: d1..d5 of a model on the env's obstacle memory (``observation="memory"``, ``ugv_gym.obstacle_memory``).
OBSTACLE_MEMORY_INPUTS = tuple(
    (name, unit, f"nearest obstacle in the {side} sector ({angle} deg +/- 22.5 by default): the smaller of the fused "
                 "reading and the obstacle memory's remembered hits (ugv_memory_observe in the C export)")
    for (name, unit, _), side, angle in zip(INPUT_DESCRIPTIONS[:5], ("left", "left-front", "front", "right-front", "right"),
                                           ("-90", "-45", "0", "+45", "+90"))) + INPUT_DESCRIPTIONS[5:]
#: theta of a model on ``observation="route"`` (``ugv_gym.sensed_route``): the robot runs the planner beside it.
ROUTE_BEARING_INPUT = ("theta", "deg", "bearing of the point 0.25 m along the cheapest route to the goal over the robot's "
                       "own sensed map (ugv_gym.sensed_route, run beside the controller), negative = to the left")
MEMORY_INPUT = ("m", "deg", "steering memory: m_k = decay m_(k-1) + (1 - decay) TG_(k-1), 0 at the start")
OUTPUT_DESCRIPTION = ("TG", "deg", "deflection: turn in place by TG, negative = left (counter-clockwise)")


def check_model(model) -> None:
    if not isinstance(model, (FuzzyNeuralNetwork, GridFNN, BehaviourFusionFNN)):
        raise ValueError(f"export: expected a FuzzyNeuralNetwork, GridFNN or BehaviourFusionFNN, got {type(model).__name__}")
    if getattr(model, "steering_memory", False):
        raise ValueError("export: a GridFNN with the steering memory input (steering_memory=True) has no C or ONNX form yet; "
                         "export a GridFNN without it")


def reads_obstacle_memory(model) -> bool:
    """Whether d1..d5 of the model are the obstacle memory's per-sector distances (a GridFNN on
    ``observation="memory"`` or ``"route"``) rather than the fused readings."""
    return getattr(model, "observation", "standard") in ("memory", "route")


def input_descriptions(model) -> tuple[tuple[str, str, str], ...]:
    """(name, unit, meaning) of each input of the exported function, in order."""
    inputs = OBSTACLE_MEMORY_INPUTS if reads_obstacle_memory(model) else INPUT_DESCRIPTIONS
    if getattr(model, "observation", "standard") == "route":
        inputs = inputs[:5] + (ROUTE_BEARING_INPUT,)
    return inputs + ((MEMORY_INPUT,) if has_memory(model) else ())


def has_memory(model) -> bool:
    """Whether the model takes its steering memory as a seventh input (the behaviour FNN)."""
    return isinstance(model, BehaviourFusionFNN)


def input_count(model) -> int:
    """Inputs of the exported function: 6, or 7 with the steering memory."""
    return 7 if has_memory(model) else 6


def model_fingerprint(model) -> str:
    """sha256 (hex) of what the export depends on: kind, options, every parameter bit, the rules."""
    check_model(model)
    if isinstance(model, FuzzyNeuralNetwork):
        content = {"model": "FuzzyNeuralNetwork", "options": model.options(),
                   "rule_base_sha256": model.rule_base.fingerprint,
                   "parameters": {name: float(value).hex() for name, value in model.parameter_values().items()},
                   "rule_outputs": [float(v).hex() for v in model.rule_output_values().detach().double().tolist()]}
    elif isinstance(model, GridFNN):
        content = {"model": "GridFNN", "distance_sets": model.distance_sets, "observation": model.observation,
                   **({"behind_set": True} if model.behind_set else {}),
                   "parameters": {name: [float(v).hex() for v in np.asarray(value, dtype=float).ravel()]
                                  for name, value in model.values().items()}}
    else:
        design = model.design
        content = {"model": "BehaviourFusionFNN",
                   "parameters": {name: float(value).hex() for name, value in model.values().items()},
                   "groups": design.groups, "memory_decay": float(design.memory_decay).hex(),
                   "shapes": {f"{group}_{label}": spec[0] for (group, label), spec in design.memberships.items()},
                   "behaviours": [[b.name, [str(lit) for lit in b.activation], [str(rule) for rule in b.rules]]
                                  for b in design.behaviours]}
    return hashlib.sha256(json.dumps(content, sort_keys=True).encode("utf-8")).hexdigest()


def describe(model) -> str:
    if isinstance(model, FuzzyNeuralNetwork):
        return (f"FuzzyNeuralNetwork (the paper's FNN, Eqs. 8-13): {len(model.rule_base)} rules, consequents="
                f"{model.consequents}, triangle={model.triangle}, distance_unit={model.distance_unit}")
    if isinstance(model, GridFNN):
        return (f"GridFNN (the grown FNN, Eqs. 8-13 over a full grid): {model.distance_sets} sets per distance "
                f"({'/'.join(SET_LABELS[model.distance_sets])}), {model.distance_sets ** 5 * len(model.bearing_labels)} rules "
                f"with per-rule singletons, observation={model.observation}"
                + (f", bearing sets {'/'.join(model.bearing_labels)} round the circle" if model.behind_set else ""))
    rules = sum(len(b.rules) for b in model.design.behaviours)
    return (f"BehaviourFusionFNN: behaviours {', '.join(b.name for b in model.design.behaviours)}; {rules} rules, "
            f"{len(model.values())} parameters")
