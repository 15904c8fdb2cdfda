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

    Split the distance combination c into l (the N/F labels of d1, d2: 4 values) and r (those of d3..d5:
    8 values). The rule (l, r, k) fires with ``L[l] * R[r] * bearing[k]``, where L and R are outer
    products of the N/F pairs, so the numerator of Eqs. 12-13 is
    ``sum_l L[l] * sum_k bearing[k] * sum_r W[l, k, r] * R[r]`` with W the (4 x 5, 8) rearranged grid of
    outputs (one small matrix product), and the denominator, the sum of all 160 strengths, is
    ``prod_i (N_i + F_i) * sum_k bearing[k]``. No (160, batch) tensor is formed and the largest
    intermediate is (20, batch): this order was the fastest forward + backward of those measured on CPU,
    where the cost is memory traffic. Equal to ``weighted_average(rule_firing_strengths(...), ...)`` up
    to rounding (tested).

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
    outputs = grid_outputs.reshape(4, 8, 5).swapaxes(1, 2).reshape(20, 8)  # [5 l + k, r]
    by_left_and_bearing = (outputs @ right).reshape(4, 5, batch)
    numerator = ((by_left_and_bearing * bearing_memberships[None, :, :]).sum(1) * left).sum(0)
    # prod_i (N_i + F_i) as explicit products: prod()'s backward takes a slow path wherever a factor is 0.
    n1, n2, n3, n4, n5 = distance_memberships.sum(1)
    denominator = n1 * n2 * n3 * n4 * n5 * bearing_memberships.sum(0)
    return numerator / _nonzero(denominator)
