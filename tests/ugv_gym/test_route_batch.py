"""The route observation's batch (`ugv_gym.route_batch`) gives every robot the bearing and planner state it gets
stepping alone, and its compiled helpers give Python's floats."""

import math

import numpy as np
import pytest

from ugv_gym.geometry import RobotBody
from ugv_gym.hits import hit_mask
from ugv_gym.kinematics import relative_bearing_deg
from ugv_gym.route_batch import RouteBatch
from ugv_gym.sensed_expert import SensedExpertConfig
from ugv_gym.sensed_route import SensedRoute, python_hypot, relative_bearing

BODY, CONFIG = RobotBody(), SensedExpertConfig()


def test_python_hypot_is_pythons_math_hypot():
    """The same float as `math.hypot` on the route's own step lengths (cell centre to cell centre), on wide
    ranges of magnitude and on the special values; the C library's hypot, and the plain square root, differ."""
    rng = np.random.default_rng(0)
    centres = (np.arange(100) + 0.5) * 0.05
    samples = [
        (rng.uniform(-1, 1, 20000), rng.uniform(-1, 1, 20000)),
        (rng.choice(centres, 20000) - rng.uniform(0, 5, 20000), rng.choice(centres, 20000) - rng.uniform(0, 5, 20000)),
        (np.exp(rng.uniform(-300, 300, 20000)) * rng.choice([-1, 1], 20000), np.exp(rng.uniform(-300, 300, 20000))),
        (rng.uniform(-10, 10, 200), np.zeros(200)),
    ]
    naive_differs = 0
    for xs, ys in samples:
        for x, y in zip(xs.tolist(), ys.tolist()):
            assert python_hypot(x, y) == math.hypot(x, y), (x, y)
            naive_differs += math.sqrt(x * x + y * y) != math.hypot(x, y)
    assert naive_differs > 100  # the samples do tell the algorithms apart
    for x, y in ((0.0, 0.0), (-0.0, 3.0), (math.inf, 1.0), (1.0, -math.inf), (math.nan, 1.0), (math.inf, math.nan)):
        got, expected = python_hypot(x, y), math.hypot(x, y)
        assert got == expected or (math.isnan(got) and math.isnan(expected))


def test_relative_bearing_is_the_kinematics_one():
    rng = np.random.default_rng(1)
    for heading, direction in zip(rng.uniform(-10, 10, 20000).tolist(), rng.uniform(-4, 4, 20000).tolist()):
        got, expected = relative_bearing(heading, direction), relative_bearing_deg(heading, direction)
        assert got == expected and math.copysign(1, got) == math.copysign(1, expected)
    assert relative_bearing(0.0, math.pi) == relative_bearing_deg(0.0, math.pi) == -180.0


def state(route: SensedRoute) -> tuple:
    """What a route's next steps depend on, and what it has computed."""
    sensed = route.map
    parts = [sensed.points.copy(), sensed.occupied.copy(), sensed.version, route.replans, route._cost_grid.copy(),
             route._hit_clearance.copy(), route._used_costs.copy(), sensed._last_hits.copy()]
    if route.cost_to_go is not None:
        parts += [route.cost_to_go.copy(), route._next.copy()]
    return tuple(p.tobytes() if isinstance(p, np.ndarray) else p for p in parts)


class Walker:
    """A random walk of one robot over a field, with readings that hit now and then."""

    def __init__(self, rng: np.random.Generator, width: float, height: float):
        self.rng, self.width, self.height = rng, width, height
        self.goal = (rng.uniform(0.6, width - 0.3), rng.uniform(0.6, height - 0.3))
        self.x, self.y, self.heading = rng.uniform(0.3, 1.0), rng.uniform(0.3, 1.0), rng.uniform(-np.pi, np.pi)

    def step(self):
        rng = self.rng
        self.heading += rng.normal(0, 0.4)
        self.x = min(max(self.x + 0.05 * math.cos(self.heading), 0.2), self.width - 0.2)
        self.y = min(max(self.y + 0.05 * math.sin(self.heading), 0.2), self.height - 0.2)
        distance = np.where(rng.random(5) < 0.4, 150.0, rng.uniform(3.0, 160.0, 5))
        hits = hit_mask(distance, rng.random(5) < 0.2, CONFIG.max_range_cm)
        return self.x, self.y, self.heading, distance, hits


def test_a_batch_steps_each_robot_as_it_steps_alone():
    """Five robots in one batch, each against its twin stepped alone by `step_bearing_deg`, over episodes on
    fields of two sizes (a same-size field restarts the same arrays, another size starts a new route), with a
    subset of robots observed at some steps and stores that grow: the same bearing and state every step. A
    restarted route is also the state of a new one."""
    rng = np.random.default_rng(3)
    batch, robots = RouteBatch(5), 5
    twins: list[SensedRoute | None] = [None] * robots
    walkers: list[Walker | None] = [None] * robots
    restarts = news = grown = 0
    for step in range(900):
        rows = np.arange(robots) if step % 7 else rng.choice(robots, 3, replace=False)
        for row in rows.tolist():
            if walkers[row] is None or rng.random() < 0.01:
                size = (4.0, 5.0) if rng.random() < 0.7 else (3.0, 3.0)
                walkers[row] = Walker(rng, *size)
                twins[row] = SensedRoute(*size, walkers[row].goal, BODY, CONFIG)
                route = batch.routes[row]
                if route is not None and (route.map.width_m, route.map.height_m) == size:
                    route.restart(walkers[row].goal)
                    restarts += 1
                    assert state(route) == state(twins[row])
                else:
                    batch.start(row, SensedRoute(*size, walkers[row].goal, BODY, CONFIG))
                    news += 1
        poses = [walkers[row].step() for row in rows.tolist()]
        x, y, heading = (np.array([p[k] for p in poses]) for k in range(3))
        distance, hits = np.array([p[3] for p in poses]), np.array([p[4] for p in poses])
        capacity = [len(batch.routes[row].map._buffer) for row in rows.tolist()]
        got = batch.step_bearings(rows, x, y, heading, np.cos(heading), np.sin(heading), distance, hits)
        grown += sum(len(batch.routes[row].map._buffer) != before for row, before in zip(rows.tolist(), capacity))
        for j, row in enumerate(rows.tolist()):
            angle = np.array([heading[j]])
            expected = twins[row].step_bearing_deg(x[j], y[j], heading[j], float(np.cos(angle)[0]), float(np.sin(angle)[0]),
                                                   distance[j], hits[j])
            assert got[j] == expected, (step, row)
            assert state(batch.routes[row]) == state(twins[row]), (step, row)
    assert restarts > 5 and news > 5 and grown > 3
    assert sum(route.replans for route in batch.routes) > 20


def test_a_route_that_is_not_batchable_steps_alone_in_a_batch():
    """A map with beam arcs (the sensed-map teacher's kind) takes its own step beside batched routes."""
    arcs = SensedExpertConfig(arc_half_angle_deg=7.5)
    rng = np.random.default_rng(4)
    batch = RouteBatch(2)
    walkers = [Walker(rng, 4.0, 4.0) for _ in range(2)]
    routes = [SensedRoute(4.0, 4.0, walkers[0].goal, BODY, CONFIG), SensedRoute(4.0, 4.0, walkers[1].goal, BODY, arcs)]
    twins = [SensedRoute(4.0, 4.0, walkers[0].goal, BODY, CONFIG), SensedRoute(4.0, 4.0, walkers[1].goal, BODY, arcs)]
    assert routes[0].batchable and not routes[1].batchable
    for row, route in enumerate(routes):
        batch.start(row, route)
    for _ in range(200):
        poses = [walker.step() for walker in walkers]
        x, y, heading = (np.array([p[k] for p in poses]) for k in range(3))
        distance, hits = np.array([p[3] for p in poses]), np.array([p[4] for p in poses])
        got = batch.step_bearings(np.arange(2), x, y, heading, np.cos(heading), np.sin(heading), distance, hits)
        for j, twin in enumerate(twins):
            assert got[j] == twin.step_bearing_deg(x[j], y[j], heading[j], float(np.cos(heading[j:j + 1])[0]),
                                                   float(np.sin(heading[j:j + 1])[0]), distance[j], hits[j])
            assert state(routes[j]) == state(twin)
    assert routes[1].map.points.shape[0] > routes[0].map.points.shape[0]  # the arcs did mark more


@pytest.mark.parametrize("size", [(5.0, 5.0), (2.0, 3.5)])
def test_walls_plan_is_the_full_dijkstra_on_the_walls(size):
    """A new route's last-Dijkstra arrays before its first replan: Dijkstra on the walls' costs alone."""
    from ugv_gym.sensed_route import grid_cost_to_go

    route = SensedRoute(*size, (size[0] - 0.4, size[1] - 0.5), BODY, CONFIG)
    rows, cols = route.map.shape
    cost_to_go, predecessors = grid_cost_to_go(route.cell_costs().copy(), rows, cols, route._goal_cell)
    assert route.cost_to_go is None  # not planned yet: the arrays only wait for the first replan
    assert np.array_equal(route._cost_to_go, cost_to_go) and np.array_equal(route._next, predecessors)
    assert np.array_equal(route._used_costs, route.cell_costs())
