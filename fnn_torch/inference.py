"""Layers 3-5 of the FNN (paper Eqs. 11-13) for a zero-order TSK system with product AND.

Written once for numpy arrays and torch tensors: only operators, indexing, ``reshape``, ``sum``,
``prod`` and ``@`` are used, which both share. The memberships come from :mod:`fnn_torch.membership`,
batch-last so that every elementwise operation runs along contiguous rows of samples (on CPU this made
forward + backward twice as fast as batch-first, where the innermost dimension has 2 or 5 entries):

* ``distance_memberships``: (5, 2, batch), the N and F degrees of d1..d5 (exactly five sensors);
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

    The rule with distance combination ``c = (l, r)`` (l: the N/F labels of d1, d2; r: those of d3..d5)
    and bearing set k fires with ``L[l] * R[r] * bearing[k]``, where L (4 values) and R (8) are outer
    products of the N/F pairs. So the numerator of Eq. 12-13 is
    ``sum_l L[l] * sum_r R[r] * Q[l, r]`` with ``Q = grid_outputs @ bearing`` (the bearing-weighted output
    of each distance combination), and the denominator, the sum of all 160 strengths, is
    ``prod_i (N_i + F_i) * sum_k bearing[k]``. No (160, batch) tensor is formed; the split into 4 x 8
    keeps the largest intermediate at (32, batch) and was the fastest forward + backward measured on CPU.
    Equal to ``weighted_average(rule_firing_strengths(...), ...)`` up to rounding (tested).

    Args:
        distance_memberships: (5, 2, batch) N/F degrees.
        bearing_memberships: (5, batch) bearing degrees.
        grid_outputs: (32, 5) output singleton [deg] of the rule at [combination, bearing set], in
            :class:`~fnn_torch.rules.RuleBase` grid order (d1 the most significant N/F bit).

    Returns:
        (batch,) deflection [deg]; 0 where no rule fires.
    """
    d1, d2, d3, d4, d5 = distance_memberships
    batch = d1.shape[-1]
    left = (d1[:, None, :] * d2[None, :, :]).reshape(4, batch)
    right = (d3[:, None, :] * d4[None, :, :]).reshape(4, batch)
    right = (right[:, None, :] * d5[None, :, :]).reshape(8, batch)
    by_combination = (grid_outputs @ bearing_memberships).reshape(4, 8, batch)
    numerator = ((by_combination * right[None, :, :]).sum(1) * left).sum(0)
    denominator = distance_memberships.sum(1).prod(0) * bearing_memberships.sum(0)
    return numerator / _nonzero(denominator)
