"""Layers 3-5 of the FNN (paper Eqs. 11-13) for a zero-order TSK system with product AND.

Written once for numpy arrays and torch tensors: only operators, indexing, ``reshape``, ``sum``,
``prod`` and ``@`` are used, which both share. The memberships come from :mod:`fnn_torch.membership`,
batch-last so that every elementwise operation runs along contiguous rows of samples (on CPU this made
forward + backward twice as fast as batch-first, where the innermost dimension has 2 or 5 entries):

* ``distance_memberships``: (5, 2, batch), the N and F degrees of d1..d5;
* ``bearing_memberships``: (5, batch), the degrees of L, LF, FR, RF, R.

No rule fires when every firing strength is 0 (the literal Eq. 10 leaves such gaps in the bearing, and
trained shoulders can leave them in a distance); Eq. 12 would divide 0 by 0. Both forms below then answer
0 deg (ST, drive straight on), finite and with finite gradients: the denominator is replaced by 1 exactly
where it is 0, and the numerator is 0 there too.
"""

from __future__ import annotations


def _nonzero(total):
    """``total`` with its exact zeros replaced by 1 (a constant mask, so gradients stay finite)."""
    return total + (total == 0)


def rule_firing_strengths(distance_memberships, bearing_memberships, distance_index, bearing_index):
    """Eq. 11 (layer 3): the firing strength of every rule, the product of its six memberships.

    Args:
        distance_memberships: (5, 2, batch) N/F degrees.
        bearing_memberships: (5, batch) bearing degrees.
        distance_index: (rules, 5) ints, row of the flattened (10, batch) distance degrees per input
            (``RuleBase.distance_index``), same array type as the memberships.
        bearing_index: (rules,) ints, bearing set per rule (``RuleBase.bearing_index``).

    Returns:
        (rules, batch) firing strengths alpha_j.
    """
    flat = distance_memberships.reshape(-1, distance_memberships.shape[-1])
    return flat[distance_index].prod(1) * bearing_memberships[bearing_index]


def weighted_average(strengths, rule_outputs):
    """Eqs. 12-13 (layers 4-5): normalise the strengths and take the weighted sum of the rule outputs.

    Args:
        strengths: (rules, batch) firing strengths.
        rule_outputs: (rules,) the output singleton of each rule [deg].

    Returns:
        (batch,) deflection [deg]; 0 where no rule fires (see the module docstring).
    """
    normalised = strengths / _nonzero(strengths.sum(0))
    return rule_outputs @ normalised


def factorised_weighted_average(distance_memberships, bearing_memberships, grid_outputs):
    """Eqs. 11-13 at once, using that the rule grid is full (every combination is a rule).

    The firing strength of the rule with distance combination c and bearing set k is
    ``P[c] * bearing[k]`` with ``P`` the outer product of the five N/F pairs, so the 160 products need
    only 4 + 8 + 16 + 32 multiplications per sample, the numerator is one matrix product with the
    (32, 5) grid of outputs, and the denominator is ``sum(P) * sum(bearing)``. Equal to
    ``weighted_average(rule_firing_strengths(...), ...)`` up to rounding (tested).

    Args:
        distance_memberships: (5, 2, batch) N/F degrees.
        bearing_memberships: (5, batch) bearing degrees.
        grid_outputs: (32, 5) output singleton [deg] of the rule at [combination, bearing set], in
            :class:`~fnn_torch.rules.RuleBase` grid order (d1 the most significant N/F bit).

    Returns:
        (batch,) deflection [deg]; 0 where no rule fires.
    """
    batch = distance_memberships.shape[-1]
    strengths = distance_memberships[0]
    for pair in distance_memberships[1:]:
        strengths = (strengths[:, None, :] * pair[None, :, :]).reshape(2 * len(strengths), batch)
    numerator = ((grid_outputs.T @ strengths) * bearing_memberships).sum(0)
    denominator = strengths.sum(0) * bearing_memberships.sum(0)
    return numerator / _nonzero(denominator)
