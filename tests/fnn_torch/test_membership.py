"""Eqs. 8-10: shapes, the two readings of Eq. 10, partitions of unity with Table 2, one code for all array types."""

import numpy as np
import pytest
import torch

from fnn_torch import FuzzyParameters
from fnn_torch.membership import (
    bearing_to_domain,
    distance_to_domain,
    far_shoulder,
    near_shoulder,
    triangle,
)


def test_shoulders_follow_eqs_8_and_9():
    x = np.array([-5.0, 0.0, 10.0, 30.0, 50.0, 90.0, 95.0, 100.0])
    np.testing.assert_allclose(near_shoulder(x, 10.0, 80.0), [1, 1, 1, 0.75, 0.5, 0, 0, 0])
    np.testing.assert_allclose(far_shoulder(x, 90.0, 80.0), [0, 0, 0, 0.25, 0.5, 1, 1, 1])


def test_triangle_half_width_and_literal_readings_of_eq_10():
    offsets = np.array([0.0, 10.0, 19.99, 20.0, 30.0, 40.0, 50.0])
    np.testing.assert_allclose(triangle(offsets, 0.0, 40.0), [1, 0.75, 0.50025, 0.5, 0.25, 0, 0])
    # Literal: support c +/- sigma/2 with strict inequalities, so the value jumps from ~0.5 to 0.
    np.testing.assert_allclose(triangle(offsets, 0.0, 40.0, "literal"), [1, 0.75, 0.50025, 0, 0, 0, 0])
    np.testing.assert_allclose(triangle(-offsets, 0.0, 40.0, "literal"), [1, 0.75, 0.50025, 0, 0, 0, 0])


def test_with_table2_near_plus_far_is_one_over_the_whole_domain():
    parameters = FuzzyParameters.table2()
    x = distance_to_domain(np.linspace(-50.0, 150.0, 20001))
    for near_centre, far_centre, width in zip(parameters.near_centres, parameters.far_centres,
                                              parameters.distance_widths):
        total = near_shoulder(x, near_centre, width) + far_shoulder(x, far_centre, width)
        np.testing.assert_allclose(total, 1.0, rtol=0, atol=1e-12)


def test_with_table2_the_five_bearing_triangles_sum_to_one_over_the_whole_domain():
    parameters = FuzzyParameters.table2()
    theta = bearing_to_domain(np.linspace(-180.0, 180.0, 36001))
    total = triangle(theta[:, None], parameters.bearing_centres, parameters.bearing_width).sum(-1)
    np.testing.assert_allclose(total, 1.0, rtol=0, atol=1e-12)


def test_literal_eq_10_leaves_bearings_where_no_set_fires():
    table2 = FuzzyParameters.table2()
    theta = np.linspace(-80.0, 80.0, 16001)  # step 0.01 deg, contains -60, -20, 20, 60
    total = triangle(theta[:, None], table2.bearing_centres, table2.bearing_width, "literal").sum(-1)
    gaps = theta[total == 0]
    np.testing.assert_allclose(gaps, [-60.0, -20.0, 20.0, 60.0], atol=1e-9)
    # Elsewhere the literal sets no longer sum to one: between 0.5 and 1.
    assert total[total > 0].min() == pytest.approx(0.5, abs=1e-3) and total.max() == pytest.approx(1.0)
    # Table 3's centres -0.5 and 40.5 lie 41 deg apart with sigma 40: a whole interval fires nothing.
    table3 = FuzzyParameters.table3()
    inside_gap = np.linspace(19.5, 20.5, 101)
    total = triangle(inside_gap[:, None], table3.bearing_centres, table3.bearing_width, "literal").sum(-1)
    assert np.all(total == 0)


def test_one_definition_serves_floats_numpy_and_torch():
    x, centre, width = 37.5, 10.0, 80.0
    for function in (near_shoulder, far_shoulder, triangle):
        as_float = function(x, centre, width)
        as_numpy = function(np.array([x]), np.array([centre]), np.array([width]))
        as_torch = function(torch.tensor([x], dtype=torch.float64), torch.tensor([centre], dtype=torch.float64),
                            torch.tensor([width], dtype=torch.float64))
        assert isinstance(as_float, float)
        assert as_float == as_numpy[0] == as_torch[0].item()
    assert triangle(10.0, 0.0, 40.0, "literal") == 0.75 and triangle(25.0, 0.0, 40.0, "literal") == 0.0


def test_memberships_are_differentiable_in_the_input_centre_and_width():
    x = torch.tensor(30.0, dtype=torch.float64, requires_grad=True)
    centre = torch.tensor(10.0, dtype=torch.float64, requires_grad=True)
    width = torch.tensor(80.0, dtype=torch.float64, requires_grad=True)
    near_shoulder(x, centre, width).backward()
    # N = 1 - (x - c) / s: dN/dx = -1/s, dN/dc = 1/s, dN/ds = (x - c) / s^2.
    assert x.grad.item() == pytest.approx(-1 / 80)
    assert centre.grad.item() == pytest.approx(1 / 80)
    assert width.grad.item() == pytest.approx(20 / 80**2)
    for form in ("half_width", "literal"):
        x = torch.tensor(-10.0, dtype=torch.float64, requires_grad=True)
        centre = torch.tensor(0.0, dtype=torch.float64, requires_grad=True)
        width = torch.tensor(40.0, dtype=torch.float64, requires_grad=True)
        triangle(x, centre, width, form).backward()
        assert (x.grad.item(), centre.grad.item()) == pytest.approx((1 / 40, -1 / 40))
        assert width.grad.item() == pytest.approx(10 / 40**2)


def test_domains_clip_and_the_distance_unit_scales():
    np.testing.assert_array_equal(distance_to_domain(np.array([-3.0, 42.0, 250.0])), [0.0, 42.0, 100.0])
    assert distance_to_domain(5.0, "mm") == 50.0 and distance_to_domain(12.0, "mm") == 100.0
    np.testing.assert_array_equal(bearing_to_domain(np.array([-170.0, -12.0, 95.0])), [-80.0, -12.0, 80.0])


def test_an_unknown_triangle_form_is_rejected():
    with pytest.raises(ValueError, match="triangle: unknown value"):
        triangle(0.0, 0.0, 40.0, "halfwidth")
