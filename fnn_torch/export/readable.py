"""The FNN's parameters as readable YAML: inputs and output with units, every parameter, the sets, the rules."""

from __future__ import annotations

import numpy as np
import torch
import yaml

from fnn_torch.export.model_info import FORMAT, OUTPUT_DESCRIPTION, check_model, input_descriptions, model_fingerprint
from fnn_torch.fnn import FuzzyNeuralNetwork
from fnn_torch.grid_fnn import SET_LABELS, GridFNN
from fnn_torch.parameters import (BEARING_CENTRE_NAMES, BEARING_WIDTH_NAME, DISTANCE_WIDTH_NAMES, FAR_CENTRE_NAMES,
                                  NEAR_CENTRE_NAMES, OUTPUT_NAMES)
from fnn_torch.rules import BEARING_LABELS, DEFLECTION_LABELS, DISTANCE_NAMES


def _readable(value: float, dtype: torch.dtype) -> float:
    """The shortest decimal that is still exactly the parameter in its dtype (a float32 9.95 prints as 9.95,
    not 9.949999809265137)."""
    if dtype == torch.float32:
        return float(np.format_float_positional(np.float32(value), unique=True, trim="0"))
    return float(value)


def export_yaml(model) -> str:
    """The parameters in human-readable form: inputs and output with units, every parameter (exactly, in the
    shortest decimal of the model's dtype), the fuzzy sets as breakpoints, and the rules as text."""
    check_model(model)
    dtype = next(iter(model.parameters())).dtype
    inputs = [{"name": n, "unit": u, "meaning": m} for n, u, m in input_descriptions(model)]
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
    elif isinstance(model, GridFNN):
        values = model.values()
        document["distance_sets"] = list(SET_LABELS[model.distance_sets])
        document["observation"] = model.observation
        document["behind_set"] = model.behind_set
        document["parameters"] = {name: [_readable(v, dtype) for v in np.ravel(value)] if np.ndim(value) else _readable(value, dtype)
                                  for name, value in values.items() if name != "rule_outputs"}
        document["rule_outputs_deg"] = {
            "rows": f"distance-set combination c = s1 {model.distance_sets}^4 + ... + s5 (d1 most significant)",
            "columns": list(model.bearing_labels),
            "values": [[_readable(v, dtype) for v in row] for row in values["rule_outputs"].reshape(-1, len(model.bearing_labels))]}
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
