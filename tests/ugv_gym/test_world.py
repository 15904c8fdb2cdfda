"""Motion (Eq. 1 vs pymunk), contacts, tunnelling, ideal ray distances and clearance against shapely."""

import math

import gymnasium as gym
import numpy as np
import pytest
import shapely
from env_helpers import empty_layout

from ugv_gym.batch_geometry import ClearanceField
from ugv_gym.geometry import Circle, CircleBody, ConvexPolygon, Rectangle, RobotBody, core_and_radius
from ugv_gym.kinematics import Pose, eq1_step, relative_bearing_deg, turn_then_advance, wrap_angle_deg
from ugv_gym.layout import Layout, StartPose


def make_env(layout: dict, **overrides):
    env = gym.make("UGVAvoid-v0", **overrides).unwrapped
    env.reset(seed=0, options={"layout": layout})
    return env


def test_eq1_step_is_the_paper_kinematics():
    pose = eq1_step(Pose(1.0, 2.0, math.radians(30)), v=0.5, omega=0.2, dt=0.1)
    assert pose.x == pytest.approx(1.0 + 0.5 * math.cos(math.radians(30)) * 0.1)
    assert pose.y == pytest.approx(2.0 + 0.5 * math.sin(math.radians(30)) * 0.1)
    assert pose.heading == pytest.approx(math.radians(30) + 0.02)


@pytest.mark.parametrize("action", [-1.0, -0.37, 0.0, 0.25, 1.0])
def test_pymunk_motion_agrees_with_eq1_in_free_space(action):
    env = make_env(empty_layout(start=(2.5, 2.5, 20.0)))
    pose = env.world.pose
    action = np.float32(action)  # the env sees the float32 action; Eq. 1 gets the same value
    for _ in range(5):
        env.step(np.array([action]))
        pose = turn_then_advance(pose, float(action) * 80.0, 0.05)
        simulated = env.world.pose
        assert simulated.x == pytest.approx(pose.x, abs=1e-9)
        assert simulated.y == pytest.approx(pose.y, abs=1e-9)
        assert wrap_angle_deg(math.degrees(simulated.heading - pose.heading)) == pytest.approx(0.0, abs=1e-7)


def test_turn_takes_time_at_the_bounded_rate():
    env = make_env(empty_layout(start=(2.5, 2.5, 0.0)), turn_rate_deg_s=90.0, speed_m_s=0.5)
    _, _, _, _, info = env.step(np.array([0.5], dtype=np.float32))  # 40 deg then 5 cm
    assert info["time_s"] == pytest.approx(40.0 / 90.0 + 0.05 / 0.5)


def test_ideal_sensor_distances_to_walls_are_exact():
    # Facing +y at (2, 1) in an empty 5 x 5 m field; the body is 0.28 m long, 0.26 m wide.
    env = make_env(empty_layout(start=(2.0, 1.0, 90.0), goal=(2.0, 4.5)), sensors="ideal", ideal_max_range_m=10.0)
    distances = env.measurement.true_distances_m
    expected = [
        2.0 - 0.13,                               # d1 left: looks along -x from x = 1.87
        (2.0 - 0.13) / math.cos(math.radians(45)),  # d2 left-front: from the corner-side point (1.87, 1.13) at 135 deg
        5.0 - 1.14,                               # d3 front: from y = 1.14 to the top wall
        (5.0 - 2.13) / math.cos(math.radians(45)),  # d4 right-front: from (2.13, 1.13) at 45 deg hits x = 5 first
        5.0 - 2.13,                               # d5 right
    ]
    assert np.max(np.abs(distances - expected)) < 1e-6
    assert np.allclose(env.measurement.distances_cm, np.array(expected) * 100.0)


def test_ideal_sensor_distance_to_an_obstacle_face_is_exact():
    layout = empty_layout(start=(1.0, 1.0, 0.0), obstacles=[{"type": "rectangle", "center": [2.0, 1.0], "size": [0.2, 2.0]}])
    env = make_env(layout, sensors="ideal")
    assert env.measurement.true_distances_m[2] == pytest.approx(1.9 - 1.14, abs=1e-6)
    obs, *_ = env.step(np.array([0.0], dtype=np.float32))
    assert obs[2] == pytest.approx((1.9 - 1.19) * 100.0, abs=1e-4)


def test_corner_only_contact_is_a_collision():
    """Fig. 7's case: the centre stays clear of the obstacle while the contour (here a corner) touches it."""
    body = RobotBody()
    # Where the front-left corner will be after a 30 deg left turn in place at (2, 2) facing +x.
    corner_angle = math.atan2(body.width_m / 2, body.length_m / 2) + math.radians(30)
    r = body.circumradius_m
    obstacle_center = (2.0 + (r + 0.02) * math.cos(corner_angle), 2.0 + (r + 0.02) * math.sin(corner_angle))
    layout = empty_layout(start=(2.0, 2.0, 0.0), obstacles=[{"type": "circle", "center": list(obstacle_center), "radius": 0.025}])
    env = make_env(layout)
    assert env.clearance_m > 0.0
    _, _, terminated, _, info = env.step(np.array([-30.0 / 80.0], dtype=np.float32))
    assert info["collision"] and terminated
    centre_gap = math.dist(obstacle_center, info["pose"][:2]) - 0.025
    assert centre_gap > body.width_m / 2  # a point robot would have been clear
    # The contact is caught during the (counter-clockwise) turn: the body never finished it.
    assert 0.0 < info["pose"][2] < 30.0


@pytest.mark.parametrize("step_length_m", [0.05, 0.2, 0.5])
@pytest.mark.parametrize("heading_deg", [0.0, 33.0])
def test_no_tunnelling_through_a_1cm_wall(step_length_m, heading_deg):
    wall = {"type": "rectangle", "center": [1.5, 2.5], "size": [0.01, 4.0]}
    env = make_env(empty_layout(start=(1.0, 2.5, heading_deg), goal=(4.5, 2.5), obstacles=[wall]), step_length_m=step_length_m)
    for _ in range(40):
        _, _, terminated, _, info = env.step(np.array([0.0], dtype=np.float32))
        assert info["pose"][0] < 1.5, "the centre crossed the wall"
        if terminated:
            break
    assert info["collision"]
    corners = env.body.corners(*env.world.pose)
    assert corners[:, 0].max() < 1.505 + 0.01  # at most one sub-step past the near face


def test_largest_turn_into_a_1cm_wall_is_caught():
    # The corner sweeps through a thin wall during a full 80 deg turn.
    wall = {"type": "rectangle", "center": [2.0, 2.17], "size": [0.6, 0.01]}
    env = make_env(empty_layout(start=(2.0, 2.0, 0.0), obstacles=[wall]))
    assert env.clearance_m > 0
    _, _, terminated, _, info = env.step(np.array([-1.0], dtype=np.float32))
    assert info["collision"] and terminated


def test_walls_are_obstacles():
    env = make_env(empty_layout(start=(0.5, 2.5, 180.0), goal=(4.5, 2.5)))
    for _ in range(20):
        _, _, terminated, _, info = env.step(np.array([0.0], dtype=np.float32))
        if terminated:
            break
    assert info["collision"]
    assert info["pose"][0] - 0.14 <= 0.01


def random_obstacles(rng, count):
    obstacles = []
    for _ in range(count):
        kind = rng.integers(3)
        center = tuple(rng.uniform(0.5, 4.5, 2))
        if kind == 0:
            obstacles.append(Circle(center, float(rng.uniform(0.1, 0.4))))
        elif kind == 1:
            obstacles.append(Rectangle(center, (float(rng.uniform(0.1, 0.8)), float(rng.uniform(0.05, 0.5))), float(rng.uniform(-90, 90))))
        else:
            angles = np.array([0.0, 2.2, 4.1]) + rng.uniform(0, 1)  # a triangle, counter-clockwise
            obstacles.append(ConvexPolygon(tuple((center[0] + 0.3 * math.cos(a), center[1] + 0.3 * math.sin(a)) for a in angles)))
    return obstacles


@pytest.mark.parametrize("body", [RobotBody(), CircleBody()], ids=["rectangle", "circle"])
def test_clearance_is_exact_against_shapely(body):
    rng = np.random.default_rng(4)
    field = shapely.box(0.0, 0.0, 5.0, 5.0)
    checked = 0
    for _ in range(20):
        obstacles = random_obstacles(rng, 6)
        clearance = ClearanceField(Layout(5.0, 5.0, StartPose(0.5, 0.5), (4.5, 4.5), tuple(obstacles)), body)
        # Exact shapely oracle: the body and the circles as a core with a radius, polygons as themselves.
        for _ in range(40):
            x, y, heading = rng.uniform(0.3, 4.7), rng.uniform(0.3, 4.7), rng.uniform(-math.pi, math.pi)
            core, radius = body.footprint(x, y, heading)
            wall = core.distance(field.exterior) - radius
            if not field.contains(core) or wall <= 0:
                continue
            distances = [wall]
            for obstacle in obstacles:
                obstacle_core, obstacle_radius = core_and_radius(obstacle)
                distances.append(core.distance(obstacle_core) - radius - obstacle_radius)
            if min(distances) <= 0:
                continue
            assert clearance.distance(x, y, heading) == pytest.approx(min(distances), abs=1e-9)
            checked += 1
    assert checked > 150


def test_relative_bearing_convention():
    assert relative_bearing_deg(0.0, math.radians(90)) == pytest.approx(-90.0)  # target to the left
    assert relative_bearing_deg(0.0, math.radians(-30)) == pytest.approx(30.0)  # to the right
    assert relative_bearing_deg(math.radians(170), math.radians(-170)) == pytest.approx(-20.0)  # across +-180


def test_layout_round_trips_through_dict():
    layout = Layout.from_dict(empty_layout(obstacles=[
        {"type": "circle", "center": [2.0, 1.5], "radius": 0.3},
        {"type": "rectangle", "center": [3.2, 3.0], "size": [0.8, 0.4], "angle_deg": 30},
        {"type": "polygon", "vertices": [[1.0, 3.0], [1.6, 3.2], [1.2, 3.8]]},
    ]))
    assert Layout.from_dict(layout.to_dict()) == layout
