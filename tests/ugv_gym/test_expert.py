"""The expert: pure pursuit on the planned route, the predict() contract, and closed-loop success."""

import math
import time

import gymnasium as gym
import numpy as np
import pytest
from env_helpers import empty_layout

import ugv_gym  # noqa: F401  (registers UGVAvoid-v0)
from ugv_gym.expert import ExpertController, PathFollower, expert_deflection_deg
from ugv_gym.kinematics import Pose
from ugv_gym.layout import Layout
from ugv_gym.planner import RoutePlanner

MARGIN_M = 0.10
# Pure pursuit cuts the route's corners by about lookahead^2 / (8 R), under 2 cm for the default 0.2 m.
PURSUIT_CUT_M = 0.02


def run_episode(env, expert, seed=None):
    """One expert episode; returns (outcome, min clearance [m], steps)."""
    obs, info = env.reset(seed=seed)
    min_clearance = info["clearance_m"]
    while True:
        action, _ = expert.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        min_clearance = min(min_clearance, info["clearance_m"])
        if terminated or truncated:
            outcome = "collision" if info["collision"] else "success" if info["reached_goal"] else "timeout"
            return outcome, min_clearance, env.unwrapped.steps


def test_expert_reaches_the_goal_on_20_random_fields_without_collision():
    env = gym.make("UGVAvoid-v0", scenario="random")
    expert = ExpertController(env)
    started = time.perf_counter()
    results = [run_episode(env, expert, seed) for seed in range(20)]
    elapsed = time.perf_counter() - started
    outcomes = [outcome for outcome, _, _ in results]
    assert outcomes.count("success") == 20, outcomes
    # The body keeps the planning margin, less the pursuit's corner cutting.
    assert min(clearance for _, clearance, _ in results) >= MARGIN_M - PURSUIT_CUT_M
    assert elapsed < 60.0, f"20 expert episodes took {elapsed:.1f} s"


def test_expert_reaches_the_goal_on_the_paper_field_twice_in_a_row():
    env = gym.make("UGVAvoid-v0", scenario="paper")
    expert = ExpertController(env)
    first = run_episode(env, expert)
    replans = expert.replans
    # The second episode has the same layout object: the robot's jump back to the start must trigger a
    # replan on its own (no episode_start given).
    second = run_episode(env, expert)
    assert first[0] == second[0] == "success"
    assert first == second  # deterministic: ideal sensors, same route
    assert expert.replans == replans + 1
    assert first[1] >= MARGIN_M - PURSUIT_CUT_M


def test_route_length_is_close_to_the_driven_path():
    env = gym.make("UGVAvoid-v0", scenario="paper")
    expert = ExpertController(env)
    run_episode(env, expert)
    # The run ends on entering the goal disc; pursuit cuts corners, so it is a little shorter than the route.
    planned = expert.plan.length_to_goal_disc_m(env.unwrapped.config.goal_radius_m)
    assert env.unwrapped.path_length_m == pytest.approx(planned, abs=0.06)


def test_predict_contract_shape_dtype_range_and_state():
    env = gym.make("UGVAvoid-v0", scenario="random")
    expert = ExpertController(env)
    obs, _ = env.reset(seed=3)
    state = object()
    for _ in range(30):
        action, returned_state = expert.predict(obs, state=state, episode_start=np.array([False]), deterministic=True)
        assert action.shape == (1,) and action.dtype == np.float32
        assert -1.0 <= float(action[0]) <= 1.0
        assert env.action_space.contains(action)
        assert returned_state is state
        obs, *_ = env.step(action)


@pytest.mark.parametrize("shape", [(1, 6), (4, 6), (5,), ()])
def test_batched_or_malformed_observations_are_rejected(shape):
    env = gym.make("UGVAvoid-v0", scenario="paper")
    expert = ExpertController(env)
    env.reset()
    with pytest.raises(ValueError, match=r"expected shape \(6,\).*one ExpertController per env"):
        expert.predict(np.zeros(shape, dtype=np.float32))


def test_predict_before_reset_and_heading_mode_are_clear_errors():
    env = gym.make("UGVAvoid-v0", scenario="paper")
    with pytest.raises(RuntimeError, match="call reset"):
        ExpertController(env).predict(np.zeros(6, dtype=np.float32))
    with pytest.raises(ValueError, match="goal_mode='heading' has none"):
        ExpertController(gym.make("UGVAvoid-v0", scenario="paper", goal_mode="heading"))
    with pytest.raises(ValueError, match="lookahead_m: must be > 0"):
        ExpertController(env, lookahead_m=0.0)


def test_new_layout_and_straying_trigger_a_replan():
    env = gym.make("UGVAvoid-v0", scenario="random")
    expert = ExpertController(env)
    obs, _ = env.reset(seed=0)
    expert.predict(obs)
    first_plan = expert.plan
    obs, _ = env.reset(seed=1)
    expert.predict(obs)
    assert expert.replans == 2 and expert.plan is not first_plan
    # Push the robot sideways off its route, further than the threshold (a teleport, no stepping).
    pose = env.unwrapped.world.pose
    route_direction = expert.plan.waypoints[1] - expert.plan.waypoints[0]
    normal = np.array([-route_direction[1], route_direction[0]]) / np.linalg.norm(route_direction)
    moved = np.array([pose.x, pose.y]) + 0.08 * normal
    env.unwrapped.world.set_pose(Pose(moved[0], moved[1], pose.heading))
    expert.predict(obs)
    assert expert.replans == 3
    np.testing.assert_allclose(expert.plan.waypoints[0], moved)


def test_deflection_follows_the_paper_sign_and_the_turn_limit():
    layout = Layout.from_dict(empty_layout(start=(1.0, 1.0, 0.0), goal=(4.0, 1.0)))
    planner = RoutePlanner(layout)
    facing = expert_deflection_deg(planner, Pose(1.0, 1.0, 0.0))
    assert facing == pytest.approx(0.0, abs=1e-9)
    # The goal 30 deg to the left (counter-clockwise) of the heading needs TG = -30 (negative = left).
    assert expert_deflection_deg(planner, Pose(1.0, 1.0, math.radians(-30.0))) == pytest.approx(-30.0, abs=1e-9)
    assert expert_deflection_deg(planner, Pose(1.0, 1.0, math.radians(30.0))) == pytest.approx(30.0, abs=1e-9)
    # Behind the robot: clipped to the env's limit.
    assert abs(expert_deflection_deg(planner, Pose(1.0, 1.0, math.radians(170.0)), max_turn_deg=80.0)) == 80.0


def test_labels_for_states_another_controller_visits():
    env = gym.make("UGVAvoid-v0", scenario="random")
    expert = ExpertController(env)
    env.reset(seed=5)
    layout = env.unwrapped.layout
    rng = np.random.default_rng(0)
    obstacle = layout.obstacles[0]
    poses = [Pose(*rng.uniform(0.3, 4.7, 2), rng.uniform(-math.pi, math.pi)) for _ in range(20)]
    # Next to (and inside) an obstacle: the label still exists and leads back to the free space.
    center = np.mean(obstacle.vertices, axis=0) if hasattr(obstacle, "vertices") else np.array(obstacle.center)
    poses.append(Pose(float(center[0]), float(center[1]), 0.0))
    for pose in poses:
        deflection = expert.deflection_deg(layout, pose)
        assert -80.0 <= deflection <= 80.0
    assert expert.planner_for(layout) is expert.planner_for(layout)  # built once, then cached


def test_path_follower_tracks_progress_and_cross_track_distance():
    follower = PathFollower(np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]]), lookahead_m=0.5)
    assert follower.track(1.0, 0.1) == pytest.approx(0.1)
    assert follower.progress_m == pytest.approx(1.0)
    assert follower.point_at(follower.progress_m + follower.lookahead_m) == pytest.approx((1.5, 0.0))
    # Around the corner the look-ahead point moves onto the second leg.
    follower.track(1.9, 0.0)
    assert follower.point_at(follower.progress_m + follower.lookahead_m) == pytest.approx((2.0, 0.4))
    # Progress never runs backwards.
    follower.track(1.0, 0.0)
    assert follower.progress_m == pytest.approx(1.9)
    assert follower.point_at(10.0) == (2.0, 2.0)
    with pytest.raises(ValueError, match=r"waypoints: expected shape"):
        PathFollower(np.zeros((1, 2)))


def test_path_follower_projects_onto_the_nearest_leg_of_its_window():
    """track() against a shapely oracle: the distance to the legs within its arc-length window, and the
    progress to the nearest point on them (routes short enough that the window holds every leg)."""
    from shapely.geometry import LineString, Point

    rng = np.random.default_rng(3)
    for _ in range(200):
        waypoints = np.cumsum(rng.uniform(0.02, 0.1, size=(int(rng.integers(2, 8)), 2)) * rng.choice([-1, 1], 2), axis=0)
        follower = PathFollower(waypoints, lookahead_m=0.2)
        route = LineString(waypoints)
        assert route.length <= follower.lookahead_m + 0.5  # every leg in the window from progress 0
        x, y = waypoints[0] + rng.normal(scale=0.05, size=2)
        assert follower.track(x, y) == pytest.approx(route.distance(Point(x, y)), abs=1e-12)
        assert follower.progress_m == pytest.approx(route.project(Point(x, y)), abs=1e-9)


@pytest.mark.slow
def test_expert_success_rate_on_200_random_fields():
    env = gym.make("UGVAvoid-v0", scenario="random")
    expert = ExpertController(env)
    results = [run_episode(env, expert, seed) for seed in range(200)]
    successes = sum(outcome == "success" for outcome, _, _ in results)
    assert successes >= 198, f"{successes}/200"
    assert not any(outcome == "collision" for outcome, _, _ in results)
