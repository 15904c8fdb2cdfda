"""The sensed-map teacher: it knows only what the readings returned, reaches goals, and finds a way out."""

import numpy as np
import pytest

from env_helpers import empty_layout
from ugv_avoid.evaluation import make_env, run_episode
from ugv_gym.sensed_expert import SensedExpertController

WALL = {"type": "rectangle", "center": [2.0, 2.5], "size": [0.3, 1.4], "angle_deg": 0.0}
HIDDEN = {"type": "circle", "center": [2.9, 2.5], "radius": 0.3}  # behind the wall, seen from the start


def test_the_teacher_never_plans_around_an_obstacle_no_beam_has_returned():
    """Two fields that differ only in an obstacle hidden behind another: until a beam returns the hidden
    one, the readings are equal, so the teacher's decisions must be equal too."""
    with_hidden = empty_layout(start=(0.6, 2.5, 0.0), goal=(4.5, 2.5), obstacles=[WALL, HIDDEN])
    without = empty_layout(start=(0.6, 2.5, 0.0), goal=(4.5, 2.5), obstacles=[WALL])
    env_a, env_b = make_env({"scenario": "random", "sensors": "ideal"}), make_env({"scenario": "random", "sensors": "ideal"})
    teacher_a, teacher_b = SensedExpertController(env_a), SensedExpertController(env_b)
    obs_a, _ = env_a.reset(seed=0, options={"layout": with_hidden})
    obs_b, _ = env_b.reset(seed=0, options={"layout": without})
    same_steps = 0
    for _ in range(200):
        if not np.array_equal(env_a.unwrapped.measurement.distances_cm, env_b.unwrapped.measurement.distances_cm):
            break  # a beam has returned the hidden obstacle
        action_a, _ = teacher_a.predict(obs_a)
        action_b, _ = teacher_b.predict(obs_b)
        assert np.array_equal(action_a, action_b)
        assert np.array_equal(teacher_a.map.points, teacher_b.map.points)
        same_steps += 1
        obs_a, _, done_a, _, _ = env_a.step(action_a)
        obs_b, _, done_b, _, _ = env_b.step(action_b)
        assert not (done_a or done_b)
    assert same_steps >= 10, "the hidden obstacle was seen at once: the test layout does not hide it"
    hidden_centre = np.array(HIDDEN["center"])
    assert not np.any(np.hypot(*(teacher_a.map.points - hidden_centre).T) < 0.35)  # nothing of it was in the map


@pytest.mark.parametrize("sensors", ["ideal", "realistic"])
def test_the_teacher_drives_around_what_it_senses_to_the_goal(sensors):
    layout = empty_layout(start=(0.6, 2.5, 0.0), goal=(4.5, 2.5), obstacles=[WALL, HIDDEN])
    env = make_env({"scenario": "random", "sensors": sensors})
    teacher = SensedExpertController(env)
    result = run_episode(env, teacher, seed=1, options={"layout": layout})
    assert result.outcome == "success" and result.min_clearance_m > 0.05
    assert len(teacher.map.points) > 20


def test_a_robot_started_next_to_an_obstacle_finds_a_way_out():
    """The robot's own cell inside the inflated zone of a hit it sees at once: the graded cost and the safety
    filter lead it out instead of leaving it stuck."""
    layout = empty_layout(start=(1.0, 2.5, 0.0), goal=(4.5, 2.5), obstacles=[{"type": "circle", "center": [1.0, 2.78], "radius": 0.1}])
    env = make_env({"scenario": "random", "sensors": "ideal"})
    result = run_episode(env, SensedExpertController(env), seed=0, options={"layout": layout})
    assert result.outcome == "success"


def test_odometry_pose_source_and_bad_input():
    env = make_env({"scenario": "random", "sensors": "realistic"})
    teacher = SensedExpertController(env, pose_source="odometry")
    obs, _ = env.reset(seed=5)
    for _ in range(5):
        obs, *_ = env.step(teacher.predict(obs)[0])
    teacher.observe()  # take in the last step (predict does so before deciding)
    true, believed = env.unwrapped.world.pose, teacher.pose()
    assert 0 < np.hypot(true.x - believed.x, true.y - believed.y) < 0.05  # compass noise, small drift
    with pytest.raises(ValueError, match="pose_source"):
        SensedExpertController(env, pose_source="gps")
    with pytest.raises(ValueError, match="shape"):
        teacher.predict(np.zeros((2, 6)))


def test_a_coached_teacher_scores_its_candidates_and_still_reaches_the_goal():
    """With `coach_margin_m` the teacher's TG follows the side the observation it is given favours (here the
    obstacle memory, the learner's inputs) and it still drives around what it senses."""
    layout = empty_layout(start=(0.6, 2.5, 0.0), goal=(4.5, 2.5), obstacles=[WALL, HIDDEN])
    env = make_env({"scenario": "random", "sensors": "realistic", "observation": "memory"})
    teacher = SensedExpertController(env, coach_margin_m=0.3)
    assert teacher.score_candidates
    result = run_episode(env, teacher, seed=1, options={"layout": layout})
    assert result.outcome == "success" and result.min_clearance_m > 0.05
    with pytest.raises(ValueError, match="coach_margin_m"):
        SensedExpertController(env, coach_margin_m=-1.0)


def test_the_kept_clearance_gives_the_costs_of_the_distance_transform():
    """The clearance kept up to date cell by cell equals scipy's Euclidean distance transform of the occupancy
    wherever it matters (below the safe distance), so the cell costs and the routes are the same."""
    from scipy import ndimage

    env = make_env({"scenario": "random"})
    env.reset(seed=5)
    teacher = SensedExpertController(env)
    teacher.reset()
    sensed = teacher.map
    safe = teacher.circumradius + teacher.config.margin_m
    rng = np.random.default_rng(0)
    for _ in range(6):  # hits arrive a few cells at a time, as readings add them
        rows, cols = rng.integers(0, sensed.shape[0], 4), rng.integers(0, sensed.shape[1], 4)
        sensed.occupied[rows, cols] = True
        sensed.version += 1
        kept = teacher.planner._clearance_to_hits()
        exact = ndimage.distance_transform_edt(~sensed.occupied) * teacher.config.cell_m
        near = exact < safe
        assert near.any() and np.array_equal(kept[near], exact[near])
        assert np.all(kept[~near] >= safe)


def test_the_safety_filter_takes_the_first_clear_candidate_of_the_exhaustive_check():
    """`_first_clear` (which stops at the first clear candidate) chooses as checking every candidate does: the
    pursuit TG, else the grid's nearest it first (stable order), with the safety margin, then without, else
    none (the pursuit TG kept); its points are those of `points_near`, the map's points then its extensions
    within the reach in each axis."""
    from ugv_gym.kinematics import paper_deg_to_ccw_rad
    from ugv_gym.sensed_expert import _clear_motions, _first_clear, candidate_grid_deg
    from ugv_gym.sensed_map import points_near

    rng = np.random.default_rng(7)
    grid = candidate_grid_deg(80.0)
    turns = np.asarray(paper_deg_to_ccw_rad(grid), dtype=float)
    fractions, advances, margins = np.linspace(0.0, 1.0, 9), np.array([0.05, 0.1, 0.2]), np.array([0.03, 0.0])
    half_l, half_w, reach, width, height = 0.14, 0.13, 0.45, 3.0, 3.0
    choices = set()
    for _ in range(300):
        x, y, heading = *rng.uniform(0.3, 2.7, 2), rng.uniform(-np.pi, np.pi)
        points = rng.uniform(0.0, 3.0, (int(rng.integers(0, 60)), 2))
        extensions = rng.uniform(0.0, 3.0, (int(rng.integers(0, 10)), 2))
        pursuit = float(rng.uniform(-80.0, 80.0))
        both = np.concatenate([points, extensions])
        near = both[(np.abs(both[:, 0] - x) <= reach) & (np.abs(both[:, 1] - y) <= reach)]
        assert np.array_equal(points_near(points, extensions, x, y, reach), near)
        candidates = np.concatenate([[pursuit], grid[np.argsort(np.abs(grid - pursuit), kind="stable")]])
        expected = (2, pursuit)
        for margin in margins:
            clear = _clear_motions(x, y, heading, np.asarray(paper_deg_to_ccw_rad(candidates), dtype=float), fractions,
                                   advances, near, half_l + margin, half_w + margin, width, height)
            if clear.any():
                first = int(np.argmax(clear))
                expected = (0 if first == 0 else 1, float(candidates[first]))
                break
        chosen = _first_clear(x, y, heading, pursuit, float(paper_deg_to_ccw_rad(pursuit)), grid, turns, fractions,
                              advances, points_near(points, extensions, x, y, reach), half_l, half_w, margins, width, height)
        assert (chosen[0], float(chosen[1])) == expected
        choices.add(expected[0])
    assert choices == {0, 1, 2}  # the scenes reach every branch: pursuit, a safe grid TG, none clear
