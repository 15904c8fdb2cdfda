"""The sensed map: joined surfaces, and the surface extensions that only the teacher's safety filter reads."""

import numpy as np
import pytest

from ugv_gym.sensed_map import POINT_SPACING_M, SensedMap

FAR = 400.0  # beyond max_range_cm: no hit


def _readings(beam: int, distance_cm: float) -> np.ndarray:
    readings = np.full(5, FAR)
    readings[beam] = distance_cm
    return readings


def _two_hits_of_one_beam(extend_m: float, join_m: float = 0.2) -> tuple[SensedMap, np.ndarray, np.ndarray]:
    """One beam (d1's) follows a surface that converges with the path: 30 cm, then 27 cm after a 5 cm
    advance. Returns the map and the two hit points."""
    sensed = SensedMap(5.0, 5.0, cell_m=0.05, join_m=join_m, extend_m=extend_m)
    hits = []
    for x, distance in ((1.0, 30.0), (1.05, 27.0)):
        pose = (x, 2.0, 0.0)
        sensed.add_readings(pose, _readings(0, distance))
        origins, directions = sensed.beams.world_beams(np.array([pose]))
        hits.append(origins[0, 0] + distance / 100.0 * directions[0, 0])
    return sensed, hits[0], hits[1]


def test_a_surface_followed_by_one_beam_is_extended_past_its_newest_hit_for_the_safety_filter_only():
    sensed, first, newest = _two_hits_of_one_beam(extend_m=0.1)
    direction = (newest - first) / np.hypot(*(newest - first))
    expected = newest + np.arange(1, 6)[:, None] * POINT_SPACING_M * direction  # 0.1 m in 2 cm steps
    np.testing.assert_allclose(sensed.extensions, expected, atol=1e-12)
    # a guess, kept apart: not a map point, not in the grid the route plans on
    assert not np.any(np.all(np.isclose(sensed.points[:, None, :], expected[None]), axis=-1))
    rows, cols = sensed.cells(expected[-2:])
    assert not sensed.occupied[rows, cols].any()
    # the safety filter's query sees them; the plain query does not
    near = sensed.points_near(*newest, 0.2, extensions=True)
    assert len(near) == len(sensed.points_near(*newest, 0.2)) + len(expected)
    # the joined surface between the two hits is a map point set, as before
    assert np.any(np.hypot(*(sensed.points - (first + newest) / 2).T) < POINT_SPACING_M)


def test_no_extension_when_off_or_when_the_hits_are_not_one_surface():
    assert len(_two_hits_of_one_beam(extend_m=0.0)[0].extensions) == 0
    # 30 cm then 27 cm, 5 cm on: the hits are ~6 cm apart, more than a 5 cm join_m: two surfaces, no direction
    assert len(_two_hits_of_one_beam(extend_m=0.1, join_m=0.05)[0].extensions) == 0
    with pytest.raises(ValueError, match="extend_m"):
        SensedMap(5.0, 5.0, extend_m=-0.1)
