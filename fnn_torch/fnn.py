"""The paper's fuzzy neural network (section 3.3, Eqs. 11-13) as a differentiable ``torch.nn.Module``.

Layers: 1 input (clipped to the domains), 2 fuzzification (Eqs. 8-10, 15 memberships), 3 rule firing
strengths (Eq. 11, product AND, 160 rules), 4 normalisation (Eq. 12), 5 weighted sum of the output
singletons (Eq. 13). The trainable numbers are the paper's 26, each its own scalar ``nn.Parameter``
named as in Tables 2-3 (``c11`` .. ``c65``, ``sigma1`` .. ``sigma6``, ``w1`` .. ``w5``); the output
singleton of a rule is the ``w`` of its consequent label, so the five are shared by all rules with the
same label (Eq. 13: "the weight ω_j is the central value in the membership function of the
linguistic variable corresponding to the inference result of the fuzzy rule"; docs/design.md 5.5).

``consequents="per_rule"`` replaces ``w1`` .. ``w5`` by one (160,) parameter ``rule_outputs``, a singleton
per rule in rule-base order, initialised from the ``w`` of each rule's label (181 trainable numbers).

Three evaluations of the same function, tested equal: :meth:`forward` (factorised over the full rule
grid, for training and batches), :meth:`forward_plain` (the 160 products literally, the reference), and
the pure-Python single-observation path behind :meth:`predict` (a control loop calls it once per step,
where tensor and array call overheads would dominate).
"""

from __future__ import annotations

import io
import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import torch
import yaml
from torch import nn

from fnn_torch import membership
from fnn_torch.atomic import atomic_write_bytes, atomic_write_text
from fnn_torch.inference import factorised_weighted_average, rule_firing_strengths, weighted_average
from fnn_torch.membership import DISTANCE_UNITS, TRIANGLE_FORMS
from fnn_torch.parameters import (
    BEARING_CENTRE_NAMES,
    BEARING_WIDTH_NAME,
    DISTANCE_WIDTH_NAMES,
    FAR_CENTRE_NAMES,
    NEAR_CENTRE_NAMES,
    OUTPUT_NAMES,
    PARAMETER_NAMES,
    SHOULDER_CENTRE_NAMES,
    FuzzyParameters,
    format_parameter_table,
)
from fnn_torch.policy import MAX_DEFLECTION_DEG, DeflectionPolicy, as_observation_batch
from fnn_torch.rules import BEARING_LABELS, DEFLECTION_LABELS, NUM_DISTANCE_COMBINATIONS, RuleBase
from fnn_torch.checkpoint import FLOAT_DTYPES, check_state_dict, load_torch_file
from ugv_common.config import check_choice, check_keys

CONSEQUENT_MODES = ("shared", "per_rule")
#: The 21 membership parameters, common to both consequent modes, in table order.
MEMBERSHIP_PARAMETER_NAMES = tuple(name for name in PARAMETER_NAMES if name not in OUTPUT_NAMES)
CHECKPOINT_FORMAT = "fnn_torch.FuzzyNeuralNetwork/1"
_OPTION_KEYS = ("consequents", "triangle", "distance_unit")


class FuzzyNeuralNetwork(nn.Module, DeflectionPolicy):
    """The five-layer FNN: (batch, 6) ``[d1..d5 cm, theta deg]`` -> (batch,) deflection TG [deg].

    Args:
        parameters: initial values; default Table 2.
        rule_base: the 160 rules; default ``configs/fnn/rules_160.csv``.
        consequents: ``"shared"`` (the paper's 5 singletons w1..w5) or ``"per_rule"`` (160 singletons).
        triangle: reading of Eq. 10 for the bearing sets, ``"half_width"`` (default) or ``"literal"``.
        distance_unit: what the 0..100 distance domain counts, ``"cm"`` (default) or ``"mm"``.
        dtype: floating dtype of the parameters; default torch's default dtype.

    Raises:
        ValueError: an unknown option.
    """

    def __init__(self, parameters: FuzzyParameters | None = None, rule_base: RuleBase | None = None, *,
                 consequents: str = "shared", triangle: str = "half_width", distance_unit: str = "cm",
                 dtype: torch.dtype | None = None) -> None:
        super().__init__()
        parameters = FuzzyParameters.table2() if parameters is None else parameters
        self.rule_base = RuleBase.load() if rule_base is None else rule_base
        self.consequents = check_choice("consequents", consequents, CONSEQUENT_MODES)
        self.triangle = check_choice("triangle", triangle, TRIANGLE_FORMS)
        self.distance_unit = check_choice("distance_unit", distance_unit, DISTANCE_UNITS)
        dtype = torch.get_default_dtype() if dtype is None else dtype

        scalar_names = MEMBERSHIP_PARAMETER_NAMES + (OUTPUT_NAMES if consequents == "shared" else ())
        for name in scalar_names:
            self.register_parameter(name, nn.Parameter(torch.tensor(parameters.values[name], dtype=dtype)))
        if consequents == "per_rule":
            initial = parameters.output_centres[self.rule_base.deflection_index]
            self.rule_outputs = nn.Parameter(torch.tensor(initial, dtype=dtype))
        self._scalar_names = scalar_names

        # Slope sign of the N and F shoulders (Eq. 8: falling, Eq. 9: rising); a float buffer so it
        # follows the module's dtype.
        self.register_buffer("shoulder_slope_signs", torch.tensor([1.0, -1.0], dtype=dtype), persistent=False)
        # Index tensors of the rule base; not persistent: they are the rule base, which the checkpoint
        # names by its fingerprint.
        self.register_buffer("distance_index", torch.as_tensor(self.rule_base.distance_index), persistent=False)
        self.register_buffer("bearing_index", torch.as_tensor(self.rule_base.bearing_index), persistent=False)
        self.register_buffer("deflection_index", torch.as_tensor(self.rule_base.deflection_index),
                             persistent=False)
        # Plain lists for the single-observation path (see deflection_deg).
        self._rule_labels = self.rule_base.deflection_index.tolist()
        self._rule_numbers = list(range(len(self.rule_base)))

    # ----------------------------------------------------------------- construction
    @classmethod
    def from_table2(cls, **options) -> FuzzyNeuralNetwork:
        """The untrained FNN: Table 2 values (options as for the constructor)."""
        return cls(FuzzyParameters.table2(), **options)

    @classmethod
    def from_table3(cls, **options) -> FuzzyNeuralNetwork:
        """The paper's trained FNN: Table 3 values, verbatim (options as for the constructor)."""
        return cls(FuzzyParameters.table3(), **options)

    # ----------------------------------------------------------------- layers
    def _stacked(self, names) -> torch.Tensor:
        return torch.stack([self._parameters[name] for name in names])

    def fuzzify(self, inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Layers 1-2: clip to the domains and compute the memberships (Eqs. 8-10).

        Args:
            inputs: (batch, 6) ``[d1..d5 cm, theta deg]``.

        Returns:
            ``(distance_memberships, bearing_memberships)``, batch-last (see :mod:`fnn_torch.inference`):
            (5, 2, batch) N/F degrees of d1..d5 and (5, batch) degrees of L, LF, FR, RF, R.
        """
        distances = membership.distance_to_domain(inputs[:, :5].T, self.distance_unit)
        bearing = membership.bearing_to_domain(inputs[:, 5])
        # All ten N/F degrees in one expression: (5, 1, batch) against (5, 2, 1) centres and slopes.
        centres = self._stacked(SHOULDER_CENTRE_NAMES).reshape(len(DISTANCE_WIDTH_NAMES), 2)
        slopes = self.shoulder_slope_signs / self._stacked(DISTANCE_WIDTH_NAMES)[:, None]
        distance_memberships = membership.shoulder(distances[:, None, :], centres[:, :, None], slopes[:, :, None])
        bearing_memberships = membership.triangle(bearing[None, :], self._stacked(BEARING_CENTRE_NAMES)[:, None],
                                                  self._parameters[BEARING_WIDTH_NAME], self.triangle)
        return distance_memberships, bearing_memberships

    def rule_output_values(self) -> torch.Tensor:
        """(160,) output singleton [deg] of each rule in rule-base order (Eq. 13's w_j)."""
        if self.consequents == "per_rule":
            return self.rule_outputs
        return self._stacked(OUTPUT_NAMES)[self.deflection_index]

    def _checked(self, inputs: torch.Tensor) -> torch.Tensor:
        if inputs.ndim != 2 or inputs.shape[1] != 6:
            raise ValueError(f"inputs must have shape (batch, 6) = [d1..d5 cm, theta deg], got {tuple(inputs.shape)}")
        return inputs.to(self._parameters[BEARING_WIDTH_NAME].dtype)

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        """Deflection for a batch, factorised over the full rule grid (see ``factorised_weighted_average``).

        Args:
            inputs: (batch, 6) ``[d1..d5 cm, theta deg]``; values outside the domains are clipped.

        Returns:
            (batch,) deflection TG [deg], negative = turn left; 0 where no rule fires.
        """
        distance_memberships, bearing_memberships = self.fuzzify(self._checked(inputs))
        grid_outputs = self.rule_output_values().reshape(NUM_DISTANCE_COMBINATIONS, len(BEARING_LABELS))
        return factorised_weighted_average(distance_memberships, bearing_memberships, grid_outputs)

    def firing_strengths(self, inputs: torch.Tensor) -> torch.Tensor:
        """Layer 3 (Eq. 11): (batch, 6) inputs -> (batch, 160) firing strength of each rule."""
        distance_memberships, bearing_memberships = self.fuzzify(self._checked(inputs))
        return rule_firing_strengths(distance_memberships, bearing_memberships, self.distance_index,
                                     self.bearing_index).T

    def forward_plain(self, inputs: torch.Tensor) -> torch.Tensor:
        """The same as :meth:`forward`, computed literally: 160 products, normalise, weighted sum."""
        return weighted_average(self.firing_strengths(inputs).T, self.rule_output_values())

    # ----------------------------------------------------------------- control loop
    def deflection_deg(self, observations: np.ndarray) -> np.ndarray:
        """(n, 6) checked observations -> (n,) deflection [deg], without autograd.

        Each observation is evaluated on its own in float64 plain Python (about 80 us on the project's 2-core
        machines, against about 460 us for a tensor forward pass of batch 1), so a decision never depends on
        the batch it came in: a robot of a vector env decides the same whichever robots are stepped with it,
        and however many of them are still driving (a tensor path for large batches rounded differently, in
        the module's dtype, and moved some benchmark rows with the worker count). Equal to :meth:`forward`
        to rounding (tested).
        """
        values = self.parameter_values()
        near_centres = [values[name] for name in NEAR_CENTRE_NAMES]
        far_centres = [values[name] for name in FAR_CENTRE_NAMES]
        near_slopes = [1 / values[name] for name in DISTANCE_WIDTH_NAMES]
        far_slopes = [-slope for slope in near_slopes]
        bearing_centres = [values[name] for name in BEARING_CENTRE_NAMES]
        bearing_width = values[BEARING_WIDTH_NAME]
        # Output singleton of rule j: outputs[labels[j]], by label (shared) or by rule (per_rule).
        if self.consequents == "per_rule":
            outputs, labels = self.rule_outputs.detach().tolist(), self._rule_numbers
        else:
            outputs, labels = [values[name] for name in OUTPUT_NAMES], self._rule_labels
        deflections = []
        for *distances_cm, bearing_deg in observations.tolist():
            distances = [membership.distance_to_domain(value, self.distance_unit) for value in distances_cm]
            bearing = membership.bearing_to_domain(bearing_deg)
            near = [membership.shoulder(x, c, slope) for x, c, slope in zip(distances, near_centres, near_slopes)]
            far = [membership.shoulder(x, c, slope) for x, c, slope in zip(distances, far_centres, far_slopes)]
            bearing_memberships = [membership.triangle(bearing, c, bearing_width, self.triangle)
                                   for c in bearing_centres]
            deflections.append(_weighted_average_one(near, far, bearing_memberships, outputs, labels))
        return np.array(deflections)

    # ----------------------------------------------------------------- reading it
    def parameter_values(self) -> dict[str, float]:
        """The scalar parameters by name, in table order (``rule_outputs`` of per-rule mode excluded)."""
        return {name: self._parameters[name].item() for name in self._scalar_names}

    def to_parameters(self) -> FuzzyParameters:
        """The current 26 values as :class:`FuzzyParameters` (e.g. for a ``FuzzyController``).

        Raises:
            ValueError: per-rule consequents have no w1..w5.
        """
        if self.consequents != "shared":
            raise ValueError("to_parameters() needs consequents='shared'; per-rule outputs have no w1..w5")
        return FuzzyParameters(self.parameter_values())

    def to_table(self) -> str:
        """The parameters laid out like the paper's Table 3 (two decimals); per-rule outputs listed after."""
        table = format_parameter_table(self.parameter_values(), self._scalar_names)
        if self.consequents == "per_rule":
            lines = [f"{value:8.2f}  {rule}" for rule, value in zip(self.rule_base, self.rule_outputs.tolist())]
            table += "\nrule outputs [deg]:\n" + "\n".join(lines)
        return table

    def extra_repr(self) -> str:
        values = self.parameter_values()
        lines = [
            f"consequents={self.consequents}, triangle={self.triangle}, distance_unit={self.distance_unit}, "
            f"rules={len(self.rule_base)} (sha256 {self.rule_base.fingerprint[:12]})",
        ]
        for index, (near, far, width) in enumerate(zip(NEAR_CENTRE_NAMES, FAR_CENTRE_NAMES, DISTANCE_WIDTH_NAMES)):
            lines.append(f"d{index + 1}: N falls {values[near]:.2f} -> {values[near] + values[width]:.2f}, "
                         f"F rises {values[far] - values[width]:.2f} -> {values[far]:.2f} [{self.distance_unit}]")
        centres = ", ".join(f"{label}={values[name]:.2f}" for label, name in zip(BEARING_LABELS, BEARING_CENTRE_NAMES))
        lines.append(f"theta: {centres}, sigma6={values[BEARING_WIDTH_NAME]:.2f} [deg]")
        if self.consequents == "shared":
            outputs = ", ".join(f"{label}={values[name]:.2f}" for label, name in zip(DEFLECTION_LABELS, OUTPUT_NAMES))
            lines.append(f"TG: {outputs} [deg]")
        else:
            lines.append(f"TG: {len(self.rule_base)} per-rule singletons (see to_table())")
        return "\n".join(lines)

    def explain(self, observation, top_k: int = 5) -> str:
        """The strongest firing rules for one observation, as readable text.

        Args:
            observation: (6,) ``[d1..d5 cm, theta deg]``.
            top_k: how many rules to list (rules with zero strength are never listed).

        Returns:
            A line with the deflection and action, then one line per rule: normalised strength (its share
            of Eq. 12), output singleton [deg], and the rule.

        Raises:
            ValueError: not a single finite observation.
        """
        batch, single = as_observation_batch(observation)
        if not single:
            raise ValueError(f"explain() takes one observation of shape (6,), got shape {np.shape(observation)}")
        with torch.no_grad():
            inputs = torch.as_tensor(batch, dtype=self._parameters[BEARING_WIDTH_NAME].dtype)
            strengths = self.firing_strengths(inputs)[0]
            outputs = self.rule_output_values()
            deflection = float(self.forward(inputs)[0])
        total = float(strengths.sum())
        shares = (strengths / total if total > 0 else strengths).tolist()
        distances = ", ".join(f"{value:g}" for value in batch[0, :5])
        lines = [f"TG = {deflection:.2f} deg (action {deflection / MAX_DEFLECTION_DEG:+.3f}) for "
                 f"d1..d5 = [{distances}] cm, theta = {batch[0, 5]:g} deg"]
        if total == 0:
            lines.append("no rule fires (a gap of the literal Eq. 10, or of the shoulders): TG = 0, drive straight on")
        ranked = sorted(range(len(shares)), key=lambda j: -shares[j])
        for j in ranked[:top_k]:
            if shares[j] <= 0:
                break
            lines.append(f"  {shares[j]:.3f}  {float(outputs[j]):+7.2f} deg  {self.rule_base[j]}")
        return "\n".join(lines)

    # ----------------------------------------------------------------- persistence
    def options(self) -> dict[str, str]:
        """The constructor options that shape the model: consequents, triangle, distance_unit."""
        return {"consequents": self.consequents, "triangle": self.triangle, "distance_unit": self.distance_unit}

    def save(self, path: str | os.PathLike) -> Path:
        """Write the checkpoint ``path`` and its human-readable twin ``path.with_suffix(".yaml")``.

        The checkpoint (``torch.save``) holds the state_dict, the options and the rule base fingerprint;
        the YAML holds the same values in the Table 2/3 layout. Both writes are atomic.

        Args:
            path: checkpoint file, e.g. ``runs/fnn/model.pt``; must not end in ``.yaml``.

        Returns:
            The path of the YAML twin.

        Raises:
            ValueError: ``path`` ends in ``.yaml``.
        """
        path = Path(path)
        if path.suffix == ".yaml":
            raise ValueError(f"{path}: give the checkpoint path (e.g. model.pt); the .yaml twin is written beside it")
        state = {name: tensor.detach().cpu().clone() for name, tensor in self.state_dict().items()}
        checkpoint = {"format": CHECKPOINT_FORMAT, "options": self.options(),
                      "rule_base_sha256": self.rule_base.fingerprint, "state_dict": state}
        buffer = io.BytesIO()
        torch.save(checkpoint, buffer)
        yaml_path = path.with_suffix(".yaml")
        atomic_write_text(yaml_path, self._to_yaml())
        atomic_write_bytes(path, buffer.getvalue())
        return yaml_path

    def _to_yaml(self) -> str:
        document = {"format": CHECKPOINT_FORMAT, **self.options(), "rule_base_sha256": self.rule_base.fingerprint,
                    "parameters": self.parameter_values()}
        if self.consequents == "per_rule":
            document["rule_outputs"] = [{"rule": str(rule), "TG_deg": value}
                                        for rule, value in zip(self.rule_base, self.rule_outputs.tolist())]
        header = ("# FuzzyNeuralNetwork parameters in the layout of the paper's Tables 2-3 (full precision).\n"
                  "# Written beside the torch checkpoint of the same name, which is what load() reads.\n")
        return header + yaml.safe_dump(document, sort_keys=False, width=120)

    @classmethod
    def load(cls, path: str | os.PathLike, rule_base: RuleBase | None = None) -> FuzzyNeuralNetwork:
        """Read a checkpoint written by :meth:`save`.

        Args:
            path: the checkpoint file (not its .yaml twin).
            rule_base: the rule base the model was trained with; default ``configs/fnn/rules_160.csv``.

        Raises:
            ValueError: naming the file and the field: not such a checkpoint (or one holding anything but
                tensors and plain data, which is not loaded), a rule base with another fingerprint, unknown
                options, or parameters whose names, shapes or dtypes do not fit the model, or that are not
                finite.
        """
        path = Path(path)
        checkpoint = load_torch_file(path, "FuzzyNeuralNetwork checkpoint")
        if not isinstance(checkpoint, Mapping) or checkpoint.get("format") != CHECKPOINT_FORMAT:
            raise ValueError(f"{path}: not a FuzzyNeuralNetwork checkpoint (format {CHECKPOINT_FORMAT})")
        check_keys(str(path), checkpoint, ("format", "options", "rule_base_sha256", "state_dict"))
        rule_base = RuleBase.load() if rule_base is None else rule_base
        fingerprint = checkpoint.get("rule_base_sha256")
        if not isinstance(fingerprint, str):
            raise ValueError(f"{path}: rule_base_sha256: expected the rule base's sha256 text, got {type(fingerprint).__name__}")
        if fingerprint != rule_base.fingerprint:
            raise ValueError(
                f"{path}: saved with the rule base sha256 {fingerprint[:12]}, but the given one "
                f"is {rule_base.fingerprint[:12]}; pass rule_base= the table the model was trained with"
            )
        options = checkpoint.get("options")
        if not isinstance(options, Mapping):
            raise ValueError(f"{path}: options: expected a mapping, got {type(options).__name__}")
        check_keys(f"{path}: options", options, _OPTION_KEYS)
        state = checkpoint.get("state_dict")
        if not isinstance(state, Mapping) or not state:
            raise ValueError(f"{path}: state_dict: expected a mapping of parameter tensors")
        dtypes = {tensor.dtype for tensor in state.values() if isinstance(tensor, torch.Tensor)}
        if len(dtypes) != 1 or not dtypes <= set(FLOAT_DTYPES):
            raise ValueError(f"{path}: state_dict: expected float32 or float64 tensors of one dtype, got {sorted(map(str, dtypes))}")
        try:
            model = cls(rule_base=rule_base, dtype=dtypes.pop(), **options)
        except ValueError as error:
            raise ValueError(f"{path}: options: {error}") from None
        model.load_state_dict(check_state_dict(str(path), state, model.state_dict()))
        return model


def _weighted_average_one(near, far, bearing_memberships, outputs, labels) -> float:
    """Eqs. 11-13 for one observation in plain Python, visiting only the rules that fire.

    The firing combinations of the five N/F pairs are built sensor by sensor (a sensor whose N or F
    degree is 0 does not split them), so an observation with most sensors plainly far touches a handful
    of rules instead of 160. Rule ``j = 5 * c + k`` as in the rule base's grid order.

    Args:
        near, far: five floats each, the N and F degrees of d1..d5.
        bearing_memberships: five floats, L .. R.
        outputs, labels: the output singleton of rule j is ``outputs[labels[j]]``.

    Returns:
        The deflection [deg]; 0.0 where no rule fires.
    """
    combinations = [(0, 1.0)]  # (distance combination c, product of its degrees so far)
    for near_degree, far_degree in zip(near, far):
        if near_degree and far_degree:
            combinations = [pair for c, strength in combinations
                            for pair in ((2 * c, strength * near_degree), (2 * c + 1, strength * far_degree))]
        elif near_degree:
            combinations = [(2 * c, strength * near_degree) for c, strength in combinations]
        elif far_degree:
            combinations = [(2 * c + 1, strength * far_degree) for c, strength in combinations]
        else:
            return 0.0  # neither N nor F: no rule fires
    bearing_sets = [(k, degree) for k, degree in enumerate(bearing_memberships) if degree]
    numerator = 0.0
    for c, strength in combinations:
        first_rule = len(bearing_memberships) * c
        for k, degree in bearing_sets:
            numerator += strength * degree * outputs[labels[first_rule + k]]
    denominator = sum(strength for _, strength in combinations) * sum(bearing_memberships)
    return numerator / denominator if denominator else 0.0
