"""Membership functions of the fuzzifier: the paper's Eqs. 8, 9 and 10 (section 3.2.1).

Each function is written with arithmetic operators, ``abs`` and a clip only, so one definition serves
Python floats, numpy arrays and torch tensors alike, and is differentiable in torch with respect to the
input, the centre and the width. Arguments broadcast against each other. This module imports neither
numpy nor torch, so the numpy controller never pulls torch in. Divisions by a width are written as a
product with ``1 / width``: the reciprocal is taken on the small parameter array, and the batch-sized
work (and its backward pass) is then multiplications, which are much cheaper than divisions.

The two readings of Eq. 10 (docs/design.md 5.2) are the ``form`` option of :func:`triangle`:

* ``"half_width"`` (default): support ``c +/- sigma``, value ``1 - |x - c| / sigma``. With Table 2 the
  five bearing sets then sum to one everywhere on the domain, as the N/F pair of each distance does.
* ``"literal"``: the paper's text, support ``c +/- sigma/2`` with the same value, so the function jumps
  from 0.5 to 0 at its edges and some bearings fire no set at all. The controllers answer 0 deg (ST)
  where no rule fires (see :mod:`fnn_torch.inference`).
"""

from __future__ import annotations

from ugv_common.config import ConfigError, unknown

#: Distance domain in the chosen distance unit (section 3.2.1: "greater than 100 ... treated as 100").
DISTANCE_DOMAIN = (0.0, 100.0)
#: Bearing domain [deg]; a goal further round than 80 deg reads as fully left or right.
BEARING_DOMAIN_DEG = (-80.0, 80.0)
#: Deflection (output TG) domain [deg]: the Mamdani centroid is taken over it.
DEFLECTION_DOMAIN_DEG = (-80.0, 80.0)
#: Distance unit of the 0..100 domain -> domain units per centimetre of observation. Section 3.2.1 writes
#: "[0, 100 mm]", but the 260 x 280 mm robot (5.1) and the result that all distances are "greater than
#: 10cm" (4) read as cm (docs/design.md 5.1).
DISTANCE_UNITS = {"cm": 1.0, "mm": 10.0}
#: The readings of Eq. 10, see the module docstring.
TRIANGLE_FORMS = ("half_width", "literal")


def clip(value, low, high=None):
    """Clip to ``[low, high]`` (no upper bound when ``high`` is None) for floats, arrays and tensors."""
    if isinstance(value, (float, int)):
        value = max(value, low)
        return value if high is None else min(value, high)
    return value.clip(low, high)


def distance_to_domain(distances_cm, distance_unit: str = "cm"):
    """Distances [cm] -> the distance domain: scaled to ``distance_unit``, clipped to :data:`DISTANCE_DOMAIN`.

    Args:
        distances_cm: d1..d5 [cm], any shape.
        distance_unit: what the 0..100 domain counts, a key of :data:`DISTANCE_UNITS`.
    """
    scale = DISTANCE_UNITS[distance_unit]
    return clip(distances_cm * scale if scale != 1.0 else distances_cm, *DISTANCE_DOMAIN)


def bearing_to_domain(bearing_deg):
    """Goal bearing [deg] (negative = goal to the left) clipped to :data:`BEARING_DOMAIN_DEG`."""
    return clip(bearing_deg, *BEARING_DOMAIN_DEG)


def shoulder(x, centre, slope):
    """Eqs. 8 and 9 as one formula: ``clip(1 - (x - centre) * slope, 0, 1)``.

    With ``slope = 1 / sigma`` this is Eq. 8 (the N set: 1 below ``centre``, 0 from ``centre + sigma``);
    with ``slope = -1 / sigma`` it is Eq. 9 (the F set: 0 below ``centre - sigma``, 1 from ``centre``),
    since ``1 - (c - x) / sigma = 1 - (x - c) * (-1 / sigma)``. One formula lets a caller compute all ten
    N/F degrees in one broadcast expression.

    Args:
        x: distance in domain units.
        centre: c_i1 (N) or c_i2 (F).
        slope: ``1 / sigma_i`` (N) or ``-1 / sigma_i`` (F), per domain unit.

    Returns:
        Membership in [0, 1], broadcast shape of the arguments.
    """
    return clip(1 - (x - centre) * slope, 0.0, 1.0)


def near_shoulder(x, centre, width):
    """Eq. 8, the N (near) set of a distance: 1 below ``centre``, falling linearly to 0 at ``centre + width``.

    Args:
        x: distance in domain units.
        centre: c_i1, where the set starts to fall.
        width: sigma_i > 0, the length of the fall.

    Returns:
        Membership in [0, 1], broadcast shape of the arguments.
    """
    return shoulder(x, centre, 1 / width)


def far_shoulder(x, centre, width):
    """Eq. 9, the F (far) set of a distance: 0 below ``centre - width``, rising linearly to 1 at ``centre``.

    Args:
        x: distance in domain units.
        centre: c_i2, where the set reaches 1.
        width: sigma_i > 0, the length of the rise (shared with the N set of the same input).

    Returns:
        Membership in [0, 1], broadcast shape of the arguments.
    """
    return shoulder(x, centre, -1 / width)


def triangle(x, centre, width, form: str = "half_width"):
    """Eq. 10, a triangular set of the bearing or of the deflection, centred on ``centre``.

    Args:
        x: bearing or deflection [deg].
        centre: c_6k (or w_k for the output sets) [deg].
        width: sigma_6 > 0 [deg]; the value falls by 1 per ``width`` from the centre.
        form: ``"half_width"`` (support ``centre +/- width``) or ``"literal"`` (the paper's support
            ``centre +/- width/2``, strict inequalities, so the value jumps from 0.5 to 0 at the edge).

    Returns:
        Membership in [0, 1], broadcast shape of the arguments.

    Raises:
        ValueError: unknown ``form``.
    """
    offset = abs(x - centre)
    value = 1 - offset * (1 / width)
    if form == "half_width":
        return clip(value, 0.0)
    if form == "literal":
        # A comparison is a constant mask for autograd, so the gradient inside the support is untouched.
        return value * (offset < width / 2)
    raise ConfigError(f"triangle: {unknown('value', form, TRIANGLE_FORMS)}")
