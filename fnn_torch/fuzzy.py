"""The paper's plain fuzzy controller (section 3.2): Mamdani inference with centroid defuzzification.

numpy only: importing this module does not import torch. Same rule base and membership functions as the
FNN. The options separate the ingredients (docs/design.md 5.6):

* ``and_operator``: ``"min"`` (classic Mamdani, the project's choice: the paper does not name it) or
  ``"product"`` (the FNN's Eq. 11).
* ``defuzzifier``: ``"centroid"`` (section 3.2.3: "The method used for defuzzification is the Centroid
  method"; as in every Mamdani system, each output triangle is clipped at its rule strength, the sets are
  aggregated by max and the centre of gravity is taken over [-80, 80] deg) or ``"centre_average"``
  (strength-weighted mean of the rule's output centres). ``centre_average`` with ``product`` AND is
  exactly the untrained FNN, so comparing it with the centroid controller isolates the defuzzifier, and
  comparing it with a trained FNN isolates the training.
* ``triangle``: the reading of Eq. 10, for the bearing and the output sets alike (see membership.py).

The output sets are not in Table 2 apart from their centres w1..w5; the project gives them the bearing
sets' half-width, 40 deg, by default (Figs. 3-4 draw them alike), so "fully left" gives -66.7 deg by centroid
(the TL triangle is cut at -80 deg) against -80 deg by the centre average.
"""

from __future__ import annotations

import numpy as np

from fnn_torch import membership
from fnn_torch.inference import rule_firing_strengths, weighted_average
from fnn_torch.membership import DEFLECTION_DOMAIN_DEG, DISTANCE_UNITS, TRIANGLE_FORMS
from fnn_torch.parameters import FuzzyParameters
from fnn_torch.policy import DeflectionPolicy
from fnn_torch.rules import DEFLECTION_LABELS, RuleBase
from ugv_common.config import check_choice

AND_OPERATORS = ("min", "product")
DEFUZZIFIERS = ("centroid", "centre_average")


def fuzzify(observations: np.ndarray, parameters: FuzzyParameters, triangle_form: str = "half_width",
            distance_unit: str = "cm") -> tuple[np.ndarray, np.ndarray]:
    """Layers 1-2 in numpy: clip the inputs to their domains and compute all 15 memberships.

    Args:
        observations: (n, 6) ``[d1..d5 cm, theta deg]``.
        parameters: centres and widths.
        triangle_form: reading of Eq. 10 for the bearing sets.
        distance_unit: what the 0..100 distance domain counts (``"cm"`` or ``"mm"``).

    Returns:
        ``(distance_memberships, bearing_memberships)``, batch-last: (5, 2, n) N/F degrees of d1..d5 and
        (5, n) degrees of L, LF, FR, RF, R.
    """
    distances = membership.distance_to_domain(observations[:, :5].T, distance_unit)
    bearing = membership.bearing_to_domain(observations[:, 5])
    distance_memberships = membership.shoulder(distances[:, None, :], parameters.shoulder_centres[:, :, None],
                                               parameters.shoulder_slopes[:, :, None])
    bearing_memberships = membership.triangle(bearing[None, :], parameters.bearing_centres[:, None],
                                              parameters.bearing_width, triangle_form)
    return distance_memberships, bearing_memberships


def centroid_weights(universe: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weights that turn samples of a membership function into its area and first moment.

    The function is taken as linear between the samples (scikit-fuzzy's ``defuzz(..., "centroid")``
    convention), so per interval of length h the area is ``h (m0 + m1) / 2`` and the first moment
    ``h (y0 (2 m0 + m1) + y1 (m0 + 2 m1)) / 6``. Both are linear in the samples m, so they are
    ``m @ area_weights`` and ``m @ moment_weights``.

    Args:
        universe: (g,) increasing sample points [deg].

    Returns:
        ``(area_weights, moment_weights)``, each (g,).
    """
    step = np.diff(universe)
    area_weights = np.zeros_like(universe)
    area_weights[:-1] += step / 2
    area_weights[1:] += step / 2
    moment_weights = np.zeros_like(universe)
    moment_weights[:-1] += step * (2 * universe[:-1] + universe[1:]) / 6
    moment_weights[1:] += step * (universe[:-1] + 2 * universe[1:]) / 6
    return area_weights, moment_weights


def centroid(memberships: np.ndarray, area_weights: np.ndarray, moment_weights: np.ndarray) -> np.ndarray:
    """Centre of gravity of sampled piecewise-linear membership functions (exact, see :func:`centroid_weights`).

    Args:
        memberships: (n, g) aggregated membership at the universe's sample points.
        area_weights, moment_weights: from :func:`centroid_weights` of that universe.

    Returns:
        (n,) centroid [deg]; 0 (ST) where the membership is 0 everywhere (no rule fired).
    """
    # Row sums, not matrix-vector products: BLAS sums in an order that changes with the number of rows, and a
    # robot's decision must not depend on how many robots are batched with it.
    area = (memberships * area_weights).sum(axis=1)
    moment = (memberships * moment_weights).sum(axis=1)
    return np.where(area > 0, moment / np.where(area > 0, area, 1.0), 0.0)


class FuzzyController(DeflectionPolicy):
    """The paper's fuzzy controller (section 3.2) as a Mamdani system, with the options of the module docstring.

    Args:
        parameters: centres and widths; default Table 2.
        rule_base: the 160 rules; default ``configs/fnn/rules_160.csv``.
        and_operator: ``"min"`` or ``"product"``.
        defuzzifier: ``"centroid"`` or ``"centre_average"``.
        triangle: ``"half_width"`` or ``"literal"`` (Eq. 10).
        distance_unit: what the 0..100 distance domain counts, ``"cm"`` (default) or ``"mm"`` (paper text).
        output_width_deg: half-width of the output triangles TL .. TR [deg] (not in Table 2).
        output_step_deg: sampling step of the output universe for the centroid [deg]; the centroid is exact
            for the sampled piecewise-linear function, so only kinks between samples cost accuracy.

    Raises:
        ValueError: an unknown option or a non-positive width or step.
    """

    def __init__(self, parameters: FuzzyParameters | None = None, rule_base: RuleBase | None = None, *,
                 and_operator: str = "min", defuzzifier: str = "centroid", triangle: str = "half_width",
                 distance_unit: str = "cm", output_width_deg: float = 40.0, output_step_deg: float = 0.1) -> None:
        self.parameters = FuzzyParameters.table2() if parameters is None else parameters
        self.rule_base = RuleBase.load() if rule_base is None else rule_base
        self.and_operator = check_choice("and_operator", and_operator, AND_OPERATORS)
        self.defuzzifier = check_choice("defuzzifier", defuzzifier, DEFUZZIFIERS)
        self.triangle = check_choice("triangle", triangle, TRIANGLE_FORMS)
        self.distance_unit = check_choice("distance_unit", distance_unit, DISTANCE_UNITS)
        if not output_width_deg > 0:
            raise ValueError(f"output_width_deg must be > 0, got {output_width_deg}")
        low, high = DEFLECTION_DOMAIN_DEG
        if not 0 < output_step_deg <= (high - low) / 2:
            raise ValueError(f"output_step_deg must be in (0, {(high - low) / 2}], got {output_step_deg}")
        self.output_width_deg = float(output_width_deg)
        self.output_step_deg = float(output_step_deg)
        self.output_universe = np.linspace(low, high, int(round((high - low) / output_step_deg)) + 1)
        # (5, g): the output sets TL .. TR sampled on the universe, fixed for the controller's life.
        self.output_memberships = membership.triangle(
            self.output_universe[None, :], self.parameters.output_centres[:, None], self.output_width_deg,
            self.triangle,
        )
        self._area_weights, self._moment_weights = centroid_weights(self.output_universe)
        # (160,) output centre of each rule, for the centre average; (160, 5) which output set a rule has.
        self._rule_output_centres = self.parameters.output_centres[self.rule_base.deflection_index]
        self._rule_has_output = self.rule_base.deflection_index[:, None] == np.arange(len(DEFLECTION_LABELS))

    @classmethod
    def from_table2(cls, **options) -> FuzzyController:
        """The paper's controller: Table 2 parameters, the 160 rules, the given options (default Mamdani)."""
        return cls(FuzzyParameters.table2(), **options)

    @classmethod
    def from_table3(cls, **options) -> FuzzyController:
        """The same with the paper's trained parameters (Table 3)."""
        return cls(FuzzyParameters.table3(), **options)

    def fuzzify(self, observations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(n, 6) observations -> ((5, 2, n) distance, (5, n) bearing memberships); see :func:`fuzzify`."""
        return fuzzify(observations, self.parameters, self.triangle, self.distance_unit)

    def rule_strengths(self, observations: np.ndarray) -> np.ndarray:
        """(n, 6) observations -> (n, 160) firing strength of each rule (AND of its six memberships)."""
        return self._rule_strengths(np.asarray(observations, dtype=np.float64).reshape(-1, 6)).T

    def _rule_strengths(self, observations: np.ndarray) -> np.ndarray:
        """(n, 6) observations -> (160, n) firing strengths, batch-last like the memberships."""
        distance_memberships, bearing_memberships = self.fuzzify(observations)
        if self.and_operator == "product":
            return rule_firing_strengths(distance_memberships, bearing_memberships,
                                         self.rule_base.distance_index, self.rule_base.bearing_index)
        flat = distance_memberships.reshape(-1, len(observations))
        return np.minimum(flat[self.rule_base.distance_index].min(1),
                          bearing_memberships[self.rule_base.bearing_index])

    def deflection_deg(self, observations: np.ndarray) -> np.ndarray:
        """(n, 6) ``[d1..d5 cm, theta deg]`` -> (n,) deflection TG [deg]; 0 (ST) where no rule fires."""
        observations = np.asarray(observations, dtype=np.float64).reshape(-1, 6)
        if not len(observations):  # an empty batch: no decision to take (as the FNNs answer)
            return np.zeros(0)
        strengths = self._rule_strengths(observations)
        if self.defuzzifier == "centre_average":
            return weighted_average(strengths, self._rule_output_centres)
        # Max over the rules of each output set, then clip (min implication) and aggregate (max).
        set_strengths = np.where(self._rule_has_output[:, :, None], strengths[:, None, :], 0.0).max(0)
        aggregated = np.minimum(set_strengths[:, :, None], self.output_memberships[:, None, :]).max(0)
        return centroid(aggregated, self._area_weights, self._moment_weights)

    def __repr__(self) -> str:
        return (f"FuzzyController(and_operator={self.and_operator!r}, defuzzifier={self.defuzzifier!r}, "
                f"triangle={self.triangle!r}, distance_unit={self.distance_unit!r}, "
                f"output_width_deg={self.output_width_deg}, rules={len(self.rule_base)} "
                f"sha256 {self.rule_base.fingerprint[:12]})")
