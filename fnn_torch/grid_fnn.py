"""The learned FNN: the paper's five layers grown where measurement asked, every number from Table 2.

Same layers as :mod:`fnn_torch.fnn` (Eqs. 8-13: fuzzify, product AND over a full rule grid, normalise,
weighted sum of singletons), with two changes of structure:

* **sets per distance** (``distance_sets``): 2 (the paper's N, F), 3 (N, M, F) or 4 (C, N, M, F). The paper
  has no middle set; M is stated from Table 2: a triangle (Eq. 10, half-width reading) centred halfway
  between N's and F's centres, ``(c_i1 + c_i2) / 2`` = 50, with half-width half their distance,
  ``(c_i2 - c_i1) / 2`` = 40, so it rises from N's centre and falls to F's. With 3 sets the grid has
  3^5 x 5 = 1215 rules. Below the point where M starts to rise, N is the only set of an input with a degree,
  and Eq. 12's normalisation divides that degree out: the output is the same for every distance there (with
  Table 2, every distance below 10 cm). The close set C (4 sets) gives the near range a resolution: Eq. 8's
  near shoulder at the domain's start, 0 cm (contact), with N's centre as its width (1 at contact, 0 from
  c_i1 = 10 cm), its rules starting at the singleton of the same combination with C read as N, so the model
  at its start *is* the 3-set model. With 4 sets the grid has 4^5 x 5 = 5120 rules.
* **per-rule consequents**: one output singleton per rule (Eq. 13's w_j indexed by rule), each starting at
  the Table 2 output centre (w1..w5 = -80, -40, 0, 40, 80) of the label the 160-rule base gives the rule,
  reading C as N and M as F (free: the principle steers into any direction not near).

Everything else is Table 2 as printed: N/F centres c_i1 = 10, c_i2 = 90 and widths sigma_i = 80 for
d1..d5, bearing centres -80 .. 80 and width 40. So the model at its start *is* the paper's FNN with a
finer rule grid; every change from there is training's (`train-fnn`), and the checkpoint says so: it
records the Table 2 origin (each parameter's initial value and the rule base's fingerprint) and the
recipe that trained it.

Inputs: (batch, 6) ``[d1..d5 cm, theta deg]`` (the env's ``observation="memory"`` puts the nearest remembered
obstacle per sector in d1..d5; the model does not care where they come from). Output: (batch,) TG [deg].

**Steering memory** (``steering_memory=True``, off by default): a seventh input, the behaviour FNN's steering
memory m [deg] (``m_k = decay m_(k-1) + (1 - decay) TG_(k-1)``, 0 at an episode start, decay 0.75 as in
``configs/fnn/behaviour.yaml``; ``predict`` keeps it as its recurrent state), with three sets stated from
Table 2's output centres: TL a shoulder at w2 = -40 (1 below it, 0 at w3 = 0), ST a triangle at w3 = 0 and TR a
shoulder at w4 = 40, all of width 40 (the centres' spacing), so the degrees sum to 1. The grid grows to
3^5 x 3 x 5 = 3645 rules, each starting at its memory-free rule's singleton: the model at its start is the
memory-free one. m says which way the robot has just been turning, which the six inputs do not.

**Behind sets** (``behind_set=True``, off by default): Table 2's bearing sets continued round the circle.
Its domain ends at +/-80 deg, so the paper's FNN reads every bearing beyond as fully L or R, and a route that
has turned back (theta near +/-180, where the sign flips between two ways round that cost the same) drives a
hard turn to whichever side the sign happens to say. With the sets, theta keeps its full range [-180, 180)
and four sets continue Table 2's centres at their own spacing (c_62 - c_61 = 40 deg) round the back:
LB at -120, BL at -160, BR at 160, RB at 120 (BL and BR are 40 deg apart across 180 deg, so the nine sets
close the circle), all with the shared width sigma_6 and measured along the circle, so the degrees are
continuous through +/-180. Their rules start at the singleton of the same side's Table 2 set (LB and BL at
L's, RB and BR at R's), so the model at its start is the paper's grid with a clipped bearing for |theta| <= 160
deg and blends the two sides' rules from there to 180. The grid grows to 3^5 x 9 = 2187 rules; straight
behind, which way to turn round is then the distances' to say.
"""

from __future__ import annotations

import io
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from torch import nn

from fnn_torch import membership
from fnn_torch.atomic import atomic_write_bytes, atomic_write_text
from fnn_torch.checkpoint import FLOAT_DTYPES, check_finite, read_checkpoint
from fnn_torch.parameters import FuzzyParameters
from fnn_torch.policy import (MAX_DEFLECTION_DEG, DeflectionPolicy, as_observation_batch, deflection_to_action,
                              steering_memory_state)
from fnn_torch.rules import BEARING_LABELS, DEFLECTION_LABELS, RuleBase
from ugv_common.config import shown

FORMAT = "fnn_torch.GridFNN/1"
DISTANCE_SET_COUNTS = (2, 3, 4)
#: Labels of the distance sets, near to far.
SET_LABELS = {2: ("N", "F"), 3: ("N", "M", "F"), 4: ("C", "N", "M", "F")}
#: The 160-rule base's reading of each set (C is a nearer N, M reads as F: the principle steers into any
#: direction not near).
RULE_BASE_LABEL = {"C": "N", "N": "N", "M": "F", "F": "F"}
#: The steering memory's decay, the behaviour FNN's (configs/fnn/behaviour.yaml, memory_decay).
MEMORY_DECAY = 0.75
MEMORY_LABELS = ("TL", "ST", "TR")
#: The behind sets (see the module docstring): label, and the Table 2 set whose rules each starts from.
BEHIND_LEFT, BEHIND_RIGHT = {"BL": "L", "LB": "L"}, {"RB": "R", "BR": "R"}


def bearing_labels(behind_set: bool = False) -> tuple[str, ...]:
    """The bearing sets of a GridFNN round the circle from behind-left, the order of the rule grid's last axis."""
    return (*BEHIND_LEFT, *BEARING_LABELS, *BEHIND_RIGHT) if behind_set else BEARING_LABELS


def table2_values(distance_sets: int = 3, rule_base: RuleBase | None = None, steering_memory: bool = False,
                  behind_set: bool = False) -> dict[str, np.ndarray]:
    """Every parameter's starting value by the rules of the module docstring, from Table 2 and the rule base."""
    if distance_sets not in DISTANCE_SET_COUNTS:
        raise ValueError(f"distance_sets: must be one of {DISTANCE_SET_COUNTS}, got {distance_sets!r}")
    table2 = FuzzyParameters.table2()
    rule_base = rule_base or RuleBase.load()
    near, far = table2.near_centres, table2.far_centres
    values = {"near_centre": near, "far_centre": far, "width": table2.distance_widths,
              "bearing_centre": table2.bearing_centres, "bearing_width": np.array(table2.bearing_width)}
    if distance_sets >= 3:
        values["mid_centre"] = (near + far) / 2.0
        values["mid_width"] = (far - near) / 2.0
    if distance_sets == 4:
        values["close_centre"] = np.full_like(near, membership.DISTANCE_DOMAIN[0])  # contact
        values["close_width"] = near - membership.DISTANCE_DOMAIN[0]  # 0 from N's centre on
    # The label of rule (s1..s5, k): the 160-rule base's, with C read as N and M as F.
    labels = SET_LABELS[distance_sets]
    bearings = bearing_labels(behind_set)
    grid = np.empty((distance_sets,) * 5 + (len(bearings),))
    centres = table2.output_centres
    for index in np.ndindex(grid.shape):
        *sets, bearing = index
        distances = [RULE_BASE_LABEL[labels[s]] for s in sets]
        label = bearings[bearing]
        rule = rule_base.rule_for(distances, {**BEHIND_LEFT, **BEHIND_RIGHT}.get(label, label))
        grid[index] = centres[DEFLECTION_LABELS.index(rule.deflection)]
    if behind_set:  # Table 2's centres continued at their spacing: -160, -120, ..., 120, 160
        c, step = table2.bearing_centres, table2.bearing_centres[1] - table2.bearing_centres[0]
        values["bearing_centre"] = np.concatenate([c[0] - step * np.arange(len(BEHIND_LEFT), 0, -1), c,
                                                   c[-1] + step * np.arange(1, len(BEHIND_RIGHT) + 1)])
    if steering_memory:
        values["memory_centre"] = centres[1:4].copy()  # w2, w3, w4 = -40, 0, 40
        values["memory_width"] = np.array(centres[2] - centres[1])
        grid = np.repeat(grid[..., None, :], len(MEMORY_LABELS), axis=-2)  # every memory set starts as the rule was
    values["rule_outputs"] = grid
    return values


class GridFNN(nn.Module, DeflectionPolicy):
    """The grown FNN (see the module docstring): (batch, 6) -> (batch,) TG [deg].

    Args:
        distance_sets: 2 (N, F), 3 (N, M, F) or 4 (C, N, M, F).
        values: parameter values by name (default: the Table 2 start, `table2_values`).
        dtype: parameter dtype.
        observation: the env observation the model reads, "memory" (default: d1..d5 from the obstacle memory),
            "route" (the memory's d1..d5 and the bearing of the route on the robot's sensed map as theta) or
            "standard"; evaluation loops build the env with it (`ugv_avoid.evaluation.observation_of`).
        steering_memory: add the steering memory m as a seventh input (see the module docstring).
        behind_set: continue Table 2's bearing sets round the circle (the behind sets, see the module docstring).
    """

    def __init__(self, distance_sets: int = 3, values: Mapping[str, Any] | None = None, dtype: torch.dtype | None = None,
                 observation: str = "memory", steering_memory: bool = False, behind_set: bool = False):
        super().__init__()
        start = table2_values(distance_sets, steering_memory=steering_memory, behind_set=behind_set)
        if values is not None:
            unknown = set(values) - set(start)
            if unknown:
                raise ValueError(f"GridFNN: unknown parameters {sorted(unknown)}; expected {sorted(start)}")
            for name, value in values.items():
                if np.shape(value) != np.shape(start[name]):
                    raise ValueError(f"GridFNN: {name} must have shape {np.shape(start[name])}, got {np.shape(value)}")
            start.update(values)
        if observation not in ("memory", "route", "standard"):
            raise ValueError(f"GridFNN: observation must be 'memory', 'route' or 'standard', got {observation!r}")
        self.distance_sets = distance_sets
        self.observation = observation
        self.steering_memory = bool(steering_memory)
        self.behind_set = bool(behind_set)
        self.bearing_labels = bearing_labels(self.behind_set)
        #: The steering memory's decay (train-fnn builds the seventh input from it), None without the input.
        self.memory_decay = MEMORY_DECAY if steering_memory else None
        dtype = torch.get_default_dtype() if dtype is None else dtype
        self._names = tuple(start)
        for name, value in start.items():
            self.register_parameter(name, nn.Parameter(torch.tensor(np.array(value, dtype=float), dtype=dtype)))
        self.origin: dict[str, Any] = {"parameters": "table2", "rule_base_sha256": RuleBase.load().fingerprint,
                                       "rules": "per-rule singletons from the 160-rule base's labels, M read as F"}
        self.recipe: dict[str, Any] = {}

    # ----------------------------------------------------------------- the function
    def memberships(self, distances, bearing, p: Mapping[str, Any]):
        """(batch, 5, sets) distance degrees and (batch, 5) bearing degrees (torch or numpy)."""
        x = membership.distance_to_domain(distances)
        near = membership.near_shoulder(x, p["near_centre"], p["width"])
        far = membership.far_shoulder(x, p["far_centre"], p["width"])
        sets = [near]
        if self.distance_sets == 4:
            sets.insert(0, membership.near_shoulder(x, p["close_centre"], p["close_width"]))
        if self.distance_sets >= 3:
            sets.append(membership.triangle(x, p["mid_centre"], p["mid_width"]))
        sets.append(far)
        stack = torch.stack if isinstance(x, torch.Tensor) else np.stack
        if not self.behind_set:
            theta = membership.bearing_to_domain(bearing)
            return stack(sets, -1), membership.triangle(theta[:, None], p["bearing_centre"], p["bearing_width"])
        along_circle = (bearing[:, None] - p["bearing_centre"] + 180.0) % 360.0 - 180.0  # in [-180, 180)
        return stack(sets, -1), membership.triangle(along_circle, 0.0, p["bearing_width"])

    def memory_degrees(self, memory_deg, p: Mapping[str, Any]):
        """(batch, 3) degrees of the steering memory's TL, ST, TR (torch or numpy)."""
        m = membership.clip(memory_deg, *membership.DEFLECTION_DOMAIN_DEG)
        centre, width = p["memory_centre"], p["memory_width"]
        stack = torch.stack if isinstance(m, torch.Tensor) else np.stack
        return stack([membership.near_shoulder(m, centre[0], width), membership.triangle(m, centre[1], width),
                      membership.far_shoulder(m, centre[2], width)], -1)

    def _evaluate(self, inputs, p: Mapping[str, Any]):
        """Eqs. 11-13 over the full grid, contracted one input at a time (no (batch, rules) array)."""
        mu, beta = self.memberships(inputs[:, :5], inputs[:, 5], p)
        sets = self.distance_sets
        batch = inputs.shape[0]
        outputs = p["rule_outputs"].reshape(-1, len(self.bearing_labels))
        table = beta @ outputs.T  # (batch, sets^5 [x 3]): sum over the bearing sets first
        denominator = mu.sum(-1).prod(-1) * beta.sum(-1)
        if self.steering_memory:  # then over the memory's sets
            memory = self.memory_degrees(inputs[:, 6], p)
            table = (table.reshape(batch, -1, len(MEMORY_LABELS)) * memory[:, None, :]).sum(-1)
            denominator = denominator * memory.sum(-1)
        for i in range(4, -1, -1):  # d5 is the least significant index of the grid
            table = (table.reshape(batch, -1, sets) * mu[:, i, None, :]).sum(-1)
        numerator = table.reshape(batch)
        safe = denominator + (denominator == 0)
        return numerator / safe

    @property
    def input_size(self) -> int:
        """6, or 7 with the steering memory."""
        return 7 if self.steering_memory else 6

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        if inputs.ndim != 2 or inputs.shape[1] != self.input_size:
            layout = "[d1..d5 cm, theta deg" + (", m deg]" if self.steering_memory else "]")
            raise ValueError(f"inputs must have shape (batch, {self.input_size}) = {layout}, got {tuple(inputs.shape)}")
        return self._evaluate(inputs.to(self.width.dtype), dict(self.named_parameters()))

    def deflection_deg(self, observations: np.ndarray, memory_deg: np.ndarray | None = None) -> np.ndarray:
        """(n, 6) checked observations (and with the steering memory, its (n,) values [deg], 0 if None) ->
        (n,) TG [deg], in numpy (a control step costs microseconds).

        The numpy copy of the parameters is refreshed whenever a parameter changed (torch counts in-place
        changes per tensor), so training and the control loop never disagree.
        """
        versions = tuple(p._version for p in self.parameters()) + tuple(id(p) for p in self.parameters())
        if self._numpy_versions != versions:
            self._numpy_values = {name: value.detach().cpu().double().numpy() for name, value in self.named_parameters()}
            self._numpy_versions = versions
        inputs = np.asarray(observations, dtype=float)
        if self.steering_memory:
            memory = np.zeros(len(inputs)) if memory_deg is None else np.asarray(memory_deg, dtype=float).reshape(-1)
            inputs = np.column_stack([inputs, memory])
        return self._evaluate(inputs, self._numpy_values)

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """The common call (`DeflectionPolicy.predict`); with the steering memory, ``state`` is m [deg] per
        observation (None or a new episode: 0) and the returned state ``decay * m + (1 - decay) * TG``."""
        if not self.steering_memory:
            return DeflectionPolicy.predict(self, observation, state, episode_start, deterministic)
        batch, single = as_observation_batch(observation)
        memory = steering_memory_state(state, episode_start, len(batch))
        deflection = np.clip(self.deflection_deg(batch, memory), -MAX_DEFLECTION_DEG, MAX_DEFLECTION_DEG)
        decay = self.memory_decay
        return deflection_to_action(deflection, single), decay * memory + (1.0 - decay) * deflection

    _numpy_versions: tuple | None = None
    _numpy_values: dict | None = None

    # ----------------------------------------------------------------- reading it
    def table2_start(self) -> dict[str, np.ndarray]:
        """This structure's parameters at its Table 2 start (`table2_values`)."""
        return table2_values(self.distance_sets, steering_memory=self.steering_memory, behind_set=self.behind_set)

    def restarted(self) -> "GridFNN":
        """A model of this structure and observation at its Table 2 start (e.g. to load a training round into)."""
        return GridFNN(self.distance_sets, dtype=self.width.dtype, observation=self.observation,
                       steering_memory=self.steering_memory, behind_set=self.behind_set)

    def values(self) -> dict[str, np.ndarray]:
        return {name: self._parameters[name].detach().cpu().numpy().copy() for name in self._names}

    def extra_repr(self) -> str:
        rules = self.distance_sets**5 * len(self.bearing_labels) * (len(MEMORY_LABELS) if self.steering_memory else 1)
        count = sum(p.numel() for p in self.parameters())
        return (f"distance_sets={self.distance_sets} ({'/'.join(SET_LABELS[self.distance_sets])}), rules={rules}, "
                f"parameters={count}, observation={self.observation}, steering_memory={self.steering_memory}, "
                f"behind_set={self.behind_set}")

    def to_table(self) -> str:
        """Membership parameters per input (Table 3 layout, two decimals) and a summary of the rule outputs."""
        v = self.values()
        extra = {"c_M": "mid_centre", "sigma_M": "mid_width", "c_C": "close_centre", "sigma_C": "close_width"}
        extra = {label: name for label, name in extra.items() if name in v}
        lines = ["input  c_N     c_F     sigma   " + "".join(f"{label:8s}" for label in extra)]
        for i in range(5):
            row = f"d{i + 1}     {v['near_centre'][i]:6.2f}  {v['far_centre'][i]:6.2f}  {v['width'][i]:6.2f}"
            row += "".join(f"  {v[name][i]:6.2f}" for name in extra.values())
            lines.append(row)
        lines.append("theta  " + "  ".join(f"{c:7.2f}" for c in v["bearing_centre"]) + f"   sigma6 {float(v['bearing_width']):.2f}")
        if self.steering_memory:
            lines.append("m      " + "  ".join(f"{c:7.2f}" for c in v["memory_centre"]) + f"   width {float(v['memory_width']):.2f}")
        outputs = v["rule_outputs"].ravel()
        start = self.table2_start()["rule_outputs"].ravel()
        lines.append(f"rule outputs [deg]: {outputs.size} singletons, range {outputs.min():.1f} .. {outputs.max():.1f}, "
                     f"mean |change| from Table 2 {np.abs(outputs - start).mean():.2f}")
        return "\n".join(lines)

    # ----------------------------------------------------------------- persistence
    def save(self, path: str | os.PathLike) -> Path:
        """Write the checkpoint (torch, tensors and plain data only) and its readable YAML twin, atomically.

        The checkpoint holds the parameters, the Table 2 origin (every parameter's starting value, the rule
        base's fingerprint) and the training recipe (`self.recipe`, set by train-fnn).
        """
        path = Path(path)
        if path.suffix == ".yaml":
            raise ValueError(f"{path}: give the checkpoint path (e.g. model.pt); the .yaml twin is written beside it")
        start = {name: torch.tensor(np.array(value)) for name, value in self.table2_start().items()}
        checkpoint = {"format": FORMAT, "distance_sets": self.distance_sets, "observation": self.observation,
                      "steering_memory": self.steering_memory, "behind_set": self.behind_set,
                      "state_dict": {k: v.detach().cpu().clone() for k, v in self.state_dict().items()},
                      "origin": {**self.origin, "initial_values": start}, "recipe": self.recipe}
        buffer = io.BytesIO()
        torch.save(checkpoint, buffer)
        values = self.values()
        document = {"format": FORMAT, "distance_sets": self.distance_sets, "observation": self.observation,
                    "steering_memory": self.steering_memory, "behind_set": self.behind_set, "origin": self.origin,
                    "recipe": self.recipe,
                    "parameters": {name: values[name].tolist() for name in self._names if name != "rule_outputs"},
                    "rule_outputs_deg": values["rule_outputs"].reshape(-1, len(self.bearing_labels)).round(4).tolist()}
        yaml_path = path.with_suffix(".yaml")
        atomic_write_text(yaml_path, "# GridFNN parameters; load() reads the torch checkpoint beside this file.\n"
                          "# rule_outputs_deg: one row per distance-set combination (d1 most significant)"
                          + (", then memory set (TL, ST, TR)" if self.steering_memory else "")
                          + f", columns {', '.join(self.bearing_labels)}.\n"
                          + yaml.safe_dump(document, sort_keys=False, width=120))
        atomic_write_bytes(path, buffer.getvalue())
        return yaml_path

    @classmethod
    def load(cls, path: str | os.PathLike) -> "GridFNN":
        """Read a checkpoint written by :meth:`save` (``torch.load(weights_only=True)``: data, never code).

        Raises:
            ValueError: not such a checkpoint, or parameters that do not fit.
        """
        path = Path(path)
        checkpoint = read_checkpoint(path, FORMAT)
        state = checkpoint.get("state_dict")
        if not isinstance(state, Mapping) or not state or not all(isinstance(v, torch.Tensor) for v in state.values()):
            raise ValueError(f"{path}: state_dict: expected a mapping of parameter tensors")
        dtypes = {tensor.dtype for tensor in state.values()}
        if len(dtypes) != 1 or not dtypes <= set(FLOAT_DTYPES):
            raise ValueError(f"{path}: state_dict: expected float32 or float64 tensors of one dtype, got {sorted(map(str, dtypes))}")
        check_finite(str(path), "state_dict", dict(state))
        distance_sets = checkpoint.get("distance_sets")
        if distance_sets not in DISTANCE_SET_COUNTS or isinstance(distance_sets, bool):
            raise ValueError(f"{path}: distance_sets: must be one of {DISTANCE_SET_COUNTS}, got {shown(distance_sets)}")
        flags = {name: checkpoint.get(name, False) for name in ("steering_memory", "behind_set")}
        for name, flag in flags.items():
            if not isinstance(flag, bool):
                raise ValueError(f"{path}: {name}: must be true or false, got {shown(flag)}")
        try:
            model = cls(int(distance_sets), {k: v.numpy() for k, v in state.items()}, dtype=dtypes.pop(),
                        observation=str(checkpoint.get("observation", "memory")), **flags)
        except ValueError as error:
            raise ValueError(f"{path}: {error}") from None
        origin = dict(checkpoint.get("origin", {}))
        origin.pop("initial_values", None)
        model.origin, model.recipe = origin, dict(checkpoint.get("recipe", {}))
        return model
