"""The route planner's compiled parts give the arrays of the code they replace, bit for bit: the cost-to-go and
predecessors of scipy's Dijkstra (ties included: on a grid of equal costs they are everywhere, and they decide
the route), and so every observation of `observation="route"` and every action of the sensed-map teacher.

The references live here, not in the package: the planner's numpy and scipy code before it was compiled
(`ReferenceRoute`: scipy's `csgraph.dijkstra` on the grid as a CSR graph, the cell costs by numpy windows),
swapped in by monkeypatching to rerun whole episodes the old way."""

import hashlib
import math

import numpy as np
import pytest
import torch
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

import ugv_gym.observation
import ugv_gym.sensed_expert
from ugv_avoid import seeds
from ugv_avoid.controllers import make_controller
from ugv_avoid.evaluation import make_env
from ugv_gym.hits import hit_mask
from ugv_gym.kinematics import Pose
from ugv_gym.sensed_expert import SensedExpertController
from ugv_gym.sensed_map import POINT_SPACING_M, WALL_BAND_M, SensedMap
from ugv_gym.sensed_route import (_DIAGONAL_HALF, COSTS_VERSION, LETHAL_COST, PLANNED, REPLANS, USED_VERSION, SensedRoute,
                                  _grid_dijkstra_after_rise, _resume, grid_cost_to_go, grid_cost_to_go_after_rise)


def grid_graph(rows: int, cols: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, csr_matrix]:
    """The 8-connected grid as a CSR matrix and, in the order of its data, each edge's source cell, target cell
    and half length in cells (the planner's graph before `grid_cost_to_go`)."""
    index = np.arange(rows * cols).reshape(rows, cols)
    src, dst, length = [], [], []
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a = index[max(0, -dr):rows - max(0, dr), max(0, -dc):cols - max(0, dc)]
        b = index[max(0, dr):rows - max(0, -dr) or None, max(0, dc):cols - max(0, -dc) or None]
        a, b = a.ravel(), b.ravel()
        src += [a, b]
        dst += [b, a]
        length += [np.full(len(a), math.hypot(dr, dc))] * 2
    src, dst, length = np.concatenate(src), np.concatenate(dst), np.concatenate(length)
    matrix = csr_matrix((np.arange(1, len(src) + 1, dtype=float), (src, dst)), shape=(rows * cols, rows * cols))
    order = matrix.data.astype(np.int64) - 1
    return src[order], dst[order], length[order] * 0.5, matrix


def scipy_cost_to_go(costs: np.ndarray, rows: int, cols: int, source: int) -> tuple[np.ndarray, np.ndarray]:
    """The reference: scipy's Dijkstra from `source` on the grid graph weighted by the cell costs."""
    src, dst, half_length, matrix = grid_graph(rows, cols)
    matrix.data[:] = half_length * (costs[src] + costs[dst])
    return dijkstra(matrix, directed=True, indices=source, return_predecessors=True)


class ReferenceMap(SensedMap):
    """`SensedMap` with its readings placed the way they were before the compiled kernels (numpy)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._chunks, self._points = [], np.zeros((0, 2))

    @property
    def points(self) -> np.ndarray:
        if self._points is None:
            self._points = np.concatenate(self._chunks) if self._chunks else np.zeros((0, 2))
        return self._points

    def add_readings(self, pose, distance_cm, no_reading=None) -> int:
        distance_cm = np.asarray(distance_cm, dtype=float).reshape(5)
        hits = hit_mask(distance_cm, None if no_reading is None else np.asarray(no_reading).reshape(5), self.max_range_cm)
        origins, directions = self.beams.world_beams(np.asarray(pose, dtype=float).reshape(1, 3))
        origins, directions = origins[0], directions[0]
        distance_m = np.where(hits, distance_cm / 100.0, self.seen_range_m)
        if self.seen_range_m > 0:
            self._mark_seen(origins, directions, np.minimum(distance_m, self.seen_range_m) - np.where(hits, self.cell_m, 0.0))
        hit_points = origins + distance_m[:, None] * directions
        new = []
        if hits.any():
            new.append(hit_points[hits])
            if self.arc_half_angle_rad > 0:
                new.append(self._arcs(origins[hits], directions[hits], distance_m[hits]))
            if self.join_m > 0:
                new.extend(self._joins(hit_points, hits))
            if self.extend_m > 0 and self.join_m > 0:
                extended = self._inside_walls(self._surface_extensions(hit_points, hits))
                if len(extended):
                    self._extension_chunks.append(extended)
                    self._extensions = None
        self._last_hits = np.where(hits[:, None], hit_points, np.nan)
        if not new:
            return 0
        points = np.concatenate(new)
        w = WALL_BAND_M
        points = points[(points[:, 0] >= w) & (points[:, 0] <= self.width_m - w) & (points[:, 1] >= w) & (points[:, 1] <= self.height_m - w)]
        if not len(points):
            return 0
        self._chunks.append(points)
        self._points = None
        rows, cols = self.cells(points)
        if not self.occupied[rows, cols].all():
            self.occupied[rows, cols] = True
            self.version += 1
        return len(points)

    def _joins(self, hit_points, hits):
        pairs = [(self._last_hits[g], hit_points[g]) for g in range(5) if hits[g] and not np.isnan(self._last_hits[g, 0])]
        pairs += [(hit_points[g], hit_points[g + 1]) for g in range(4) if hits[g] and hits[g + 1]]
        segments = []
        for a, b in pairs:
            length = float(np.hypot(*(b - a)))
            if 0 < length <= self.join_m:
                segments.append(a + np.linspace(0.0, 1.0, max(2, math.ceil(length / POINT_SPACING_M) + 1))[1:-1, None] * (b - a))
        return segments


class ReferenceRoute(SensedRoute):
    """`SensedRoute` with its map, cell costs and cost-to-go computed the way they were before the compiled
    kernels: numpy (`ReferenceMap`, the costs per neighbourhood), and scipy's Dijkstra."""

    def __init__(self, width_m, height_m, goal_xy, body, config, solve_whole=False):
        super().__init__(width_m, height_m, goal_xy, body, config, solve_whole)
        self.map = ReferenceMap(width_m, height_m, body, config.cell_m, config.max_range_cm, config.join_m,
                                config.arc_half_angle_deg, seen_range_m=0.0, extend_m=config.extend_m)

    def cell_costs(self) -> np.ndarray:
        if self.tally[COSTS_VERSION] == self.map.version:
            return self._cost_grid.ravel()
        clearance = self._clearance_to_hits()
        if self._cost_grid is None:
            self._cost_grid = self._cost_of(np.minimum(clearance, self._walls))
        else:
            for r0, r1, c0, c1 in self._changed:
                self._cost_grid[r0:r1, c0:c1] = self._cost_of(np.minimum(clearance[r0:r1, c0:c1], self._walls[r0:r1, c0:c1]))
        self.tally[COSTS_VERSION] = self.map.version
        return self._cost_grid.ravel()

    def _cost_of(self, clearance: np.ndarray) -> np.ndarray:
        c = self.config
        safe = self.circumradius + c.margin_m
        depth = np.minimum(np.maximum((safe - clearance) / (safe - c.lethal_m), 0.0), 1.0)
        return np.where(clearance < c.lethal_m, LETHAL_COST, 1.0 + c.clearance_weight * depth**2)

    def _clearance_to_hits(self) -> np.ndarray:
        sensed, cell = self.map, self.config.cell_m
        if self._hit_clearance is None:
            xs, ys = sensed.cell_centres()
            self._walls = np.minimum.outer(np.minimum(ys, sensed.height_m - ys), np.minimum(xs, sensed.width_m - xs))
            self._hit_clearance = np.full(sensed.shape, np.inf)
            self._marked = np.zeros(sensed.shape, dtype=bool)
            reach = math.ceil((self.circumradius + self.config.margin_m) / cell) + 1
            offsets = np.arange(-reach, reach + 1)
            self._reach = reach
            self._offset_distance = np.sqrt((offsets[:, None] ** 2 + offsets[None, :] ** 2).astype(float)) * cell
        rows, cols = sensed.shape
        reach, clearance = self._reach, self._hit_clearance
        self._changed = []
        for row, col in zip(*np.nonzero(sensed.occupied & ~self._marked)):
            r0, r1, c0, c1 = max(0, row - reach), min(rows, row + reach + 1), max(0, col - reach), min(cols, col + reach + 1)
            window = self._offset_distance[r0 - row + reach:r1 - row + reach, c0 - col + reach:c1 - col + reach]
            np.minimum(clearance[r0:r1, c0:c1], window, out=clearance[r0:r1, c0:c1])
            self._changed.append((r0, r1, c0, c1))
        self._marked[:] = sensed.occupied
        return clearance

    def step_bearing_deg(self, x, y, heading, cos, sin, distance_cm, hits) -> float:
        """The readings through the map's `add_readings` (the hits as readings at or beyond the range: no
        no-reading flags), then the pursuit bearing."""
        self.map.add_readings((x, y, heading), np.where(hits, distance_cm, self.map.max_range_cm))
        return self.pursuit_bearing_deg(Pose(x, y, heading))

    def _replan(self, costs: np.ndarray) -> None:
        sensed = self.map
        rows, cols = sensed.shape
        goal_row, goal_col = sensed.cells(np.array([self.goal]))
        self._goal_cell = int(goal_row[0] * cols + goal_col[0])
        cost_to_go, predecessors = scipy_cost_to_go(costs, rows, cols, self._goal_cell)
        self._cost_to_go[:], self._next[:], self._used_costs[:] = cost_to_go, predecessors, costs
        self.tally[USED_VERSION], self.tally[PLANNED], self.tally[REPLANS] = self.map.version, 1, self.tally[REPLANS] + 1


def random_costs(rng: np.random.Generator, rows: int, cols: int, kind: int) -> np.ndarray:
    """Cell costs with exact ties everywhere: all equal (0), a few lethal cells (1), a few graded values as
    well (2), or the planner's own cost of random clearances (3)."""
    costs = np.ones(rows * cols)
    if kind in (1, 2):
        costs[rng.random(rows * cols) < 0.05] = LETHAL_COST
    if kind == 2:
        graded = rng.random(rows * cols) < 0.2
        costs[graded] = 1.0 + 100.0 * rng.choice([0.0625, 0.25, 0.5], graded.sum()) ** 2
    if kind == 3:
        depth = np.minimum(np.maximum(rng.random(rows * cols) * 1.6 - 0.5, 0.0), 1.1)
        costs = np.where(depth > 1.0, LETHAL_COST, 1.0 + 100.0 * np.minimum(depth, 1.0) ** 2)
    return costs


def solved_grids(rng: np.random.Generator, rows: int, cols: int, trials: int):
    """(costs, source, cost_to_go, predecessors) of `trials` tied grids (`random_costs`, each kind in turn) with a
    random source, solved by `grid_cost_to_go`."""
    for trial in range(trials):
        costs = random_costs(rng, rows, cols, trial % 4)
        source = int(rng.integers(rows * cols))
        yield costs, source, *grid_cost_to_go(costs, rows, cols, source)


def raised(rng: np.random.Generator, costs: np.ndarray, share: float) -> np.ndarray:
    """`costs` with about `share` of the cells raised to one of the planner's graded or lethal costs (never lowered)."""
    risen = costs.copy()
    cells = rng.random(len(costs)) < share
    levels = [1.0 + 100.0 * 0.25**2, 1.0 + 100.0 * 0.5**2, LETHAL_COST]
    risen[cells] = np.maximum(risen[cells], rng.choice(levels, cells.sum()))
    return risen


@pytest.mark.parametrize("rows, cols", [(2, 2), (3, 7), (7, 3), (10, 10), (17, 23), (40, 40), (100, 100), (60, 120)])
def test_cost_to_go_and_predecessors_equal_scipys_on_tied_grids(rows, cols):
    rng = np.random.default_rng(rows * 1000 + cols)
    n = rows * cols
    for trial in range(30):  # 8 shapes x 30: 240 grids
        costs = random_costs(rng, rows, cols, trial % 4)
        source = [0, n - 1, cols - 1, (rows - 1) * cols, int(rng.integers(n)), n // 2][trial % 6]
        expected_cost, expected_next = scipy_cost_to_go(costs, rows, cols, source)
        cost, next_cell = grid_cost_to_go(costs, rows, cols, source)
        assert cost.dtype == expected_cost.dtype and next_cell.dtype == expected_next.dtype
        assert np.array_equal(cost, expected_cost), (trial, source)
        assert np.array_equal(next_cell, expected_next), (trial, source)


def test_one_row_and_one_cell_grids():
    cost, next_cell = grid_cost_to_go(np.ones(1), 1, 1, 0)
    assert cost.tolist() == [0.0] and next_cell.tolist() == [-9999]
    cost, next_cell = grid_cost_to_go(np.array([1.0, 1.0, 3.0, 1.0]), 1, 4, 0)  # a corridor: sums of half-sums
    assert cost.tolist() == [0.0, 1.0, 3.0, 5.0] and next_cell.tolist() == [-9999, 0, 1, 2]


@pytest.mark.parametrize("costs", [np.zeros(4), np.array([1.0, np.inf, 1.0, 1.0]), np.array([1.0, np.nan, 1.0, 1.0]),
                                   np.array([1.0, 1e8, 1.0, 1.0]), np.ones(5)])
def test_cost_to_go_rejects_costs_it_cannot_order(costs):
    with pytest.raises(ValueError, match="costs"):
        grid_cost_to_go(costs, 2, 2, 0)


@pytest.mark.parametrize("rows, cols", [(1, 5), (2, 2), (3, 7), (10, 10), (17, 23), (40, 40), (100, 100), (60, 120)])
def test_cost_to_go_after_a_rise_equals_a_full_run(rows, cols):
    """Costs rising on a few cells, many or none, one after the other (each update starts from the last): the
    same arrays as a full run on the new costs, ties included; a fall or a risen source runs in full."""
    rng = np.random.default_rng(rows * 1000 + cols + 7)
    n = rows * cols
    updates = 0
    for costs, source, cost_to_go, predecessors in solved_grids(rng, rows, cols, 24):
        for rise in range(4):
            risen = raised(rng, costs, [0.0, 0.002, 0.02, 0.2][rise])
            expected = grid_cost_to_go(risen, rows, cols, source)
            got = grid_cost_to_go_after_rise(risen, rows, cols, source, costs, cost_to_go, predecessors)
            assert all(a.dtype == b.dtype and np.array_equal(a, b) for a, b in zip(got, expected)), (source, rise)
            costs, (cost_to_go, predecessors) = risen, got
            updates += 1
    fallen = costs.copy()
    fallen[int(rng.integers(n))] *= 0.5
    raised_source = costs.copy()
    raised_source[source] += 1.0
    for changed in (fallen, raised_source):
        got = grid_cost_to_go_after_rise(changed, rows, cols, source, costs, cost_to_go, predecessors)
        assert all(np.array_equal(a, b) for a, b in zip(got, grid_cost_to_go(changed, rows, cols, source)))
    assert updates == 96
    # previous arrays of another grid, or of another dtype: the full run, not a read beyond them
    got = grid_cost_to_go_after_rise(costs, rows, cols, source, costs, cost_to_go[:-1], predecessors[:-1])
    assert all(np.array_equal(a, b) for a, b in zip(got, (cost_to_go, predecessors)))
    got = grid_cost_to_go_after_rise(costs, rows, cols, source, costs, cost_to_go, predecessors.astype(np.int64))
    assert all(a.dtype == b.dtype and np.array_equal(a, b) for a, b in zip(got, (cost_to_go, predecessors)))
    invalid = costs.copy()
    invalid[int(rng.integers(n))] = np.inf  # the full run says why
    with pytest.raises(ValueError, match="positive and finite"):
        grid_cost_to_go_after_rise(invalid, rows, cols, source, costs, cost_to_go, predecessors)


@pytest.mark.parametrize("rows, cols", [(3, 7), (10, 10), (40, 40), (100, 100)])
def test_a_dijkstra_stopped_at_a_cell_solves_what_its_route_reads_and_resumes_exactly(rows, cols):
    """Rises one after the other, each replan stopping once a random target cell is solved, the cells it leaves
    pending carried into the next (and a resume on the same costs after each): every cell not pending has the
    full run's cost-to-go and predecessor, and the target's route reaches the source over such cells only.
    Solving the rest gives the full run's arrays."""
    rng = np.random.default_rng(rows * 1000 + cols + 11)
    n = rows * cols
    stopped_early = 0
    for costs, source, cost_to_go, predecessors in solved_grids(rng, rows, cols, 12):
        pending = np.zeros(n, dtype=np.int8)
        for rise in range(6):
            risen = raised(rng, costs, [0.002, 0.02, 0.2][rise % 3])
            for costs_now, previous in ((risen, costs), (risen, risen)):  # a replan, then a resume on its costs
                target = int(rng.integers(n))
                full_cost, full_next = grid_cost_to_go(costs_now, rows, cols, source)
                if not _grid_dijkstra_after_rise(costs_now, rows, cols, source, previous, cost_to_go, predecessors,
                                                 _DIAGONAL_HALF, pending, target):  # as `_replan`: the full run
                    cost_to_go[:], predecessors[:], pending[:] = full_cost, full_next, 0
                    continue
                solved = pending == 0
                assert not pending[target]
                assert np.array_equal(cost_to_go[solved], full_cost[solved]) and np.array_equal(predecessors[solved], full_next[solved])
                node, steps = target, 0
                while node != source:
                    node, steps = int(predecessors[node]), steps + 1
                    assert node >= 0 and solved[node] and steps <= n
                stopped_early += int((~solved).any())
            costs = risen
        _resume(costs, rows, cols, source, cost_to_go, predecessors, pending)
        expected = grid_cost_to_go(costs, rows, cols, source)
        assert not pending.any() and np.array_equal(cost_to_go, expected[0]) and np.array_equal(predecessors, expected[1])
    assert stopped_early > 20  # the stop did leave cells for later


@pytest.mark.parametrize("settings", [{}, {"join_m": 0.0}, {"join_m": 0.5, "arc_half_angle_deg": 12.0, "seen_range_m": 1.0},
                                      {"extend_m": 0.1}])
def test_map_updates_equal_numpys(settings):
    """Random walks with readings near and far, timeouts, out-of-range evidence and hits on the walls: the same
    points, surface extensions, occupied and seen cells, versions and counts as the numpy map."""
    rng = np.random.default_rng(7)
    points = versions = extensions = 0
    for walk in range(20):
        args = (4.0 + walk % 3, 5.0, None, 0.05, 150.0)
        new, old = SensedMap(*args, **{"seen_range_m": 0.0, **settings}), ReferenceMap(*args, **{"seen_range_m": 0.0, **settings})
        pose = np.array([rng.uniform(0.3, 3.5), rng.uniform(0.3, 4.5), rng.uniform(-np.pi, np.pi)])
        for _ in range(60):
            pose += [rng.normal(0, 0.04), rng.normal(0, 0.04), rng.normal(0, 0.3)]
            distance = np.where(rng.random(5) < 0.3, 150.0, rng.uniform(3.0, 160.0, 5))
            no_reading = rng.random(5) < 0.2 if walk % 2 else None
            assert new.add_readings(tuple(pose), distance, no_reading) == old.add_readings(tuple(pose), distance, no_reading)
            assert np.array_equal(new.points, old.points) and new.version == old.version
            assert np.array_equal(new.occupied, old.occupied) and np.array_equal(new.seen, old.seen)
            assert np.array_equal(new.extensions, old.extensions)
        points, versions, extensions = points + len(new.points), versions + new.version, extensions + len(new.extensions)
    assert points > 2000 and versions > 200  # the walks did place points and change the grid
    assert (extensions > 500) if settings.get("extend_m") else (extensions == 0)


def test_one_call_step_equals_adding_the_readings_then_asking_the_bearing():
    """`SensedRoute.step_bearing_deg` (one compiled call) against `add_readings` then `pursuit_bearing_deg`
    on random walks that pass within the look-ahead of the goal and leave it again (steps that take the
    map's own update, after which the costs are stale): the same bearing and planner state every step."""
    from ugv_gym.geometry import RobotBody
    from ugv_gym.sensed_expert import SensedExpertConfig

    rng = np.random.default_rng(5)
    body, config = RobotBody(), SensedExpertConfig()
    near_goal = replans = 0
    for walk in range(6):
        goal = (rng.uniform(1.0, 3.0), rng.uniform(1.0, 4.0))
        one_call, reference = (SensedRoute(4.0, 5.0, goal, body, config) for _ in range(2))
        x, y, heading = goal[0] + rng.uniform(-0.6, 0.6), goal[1] + rng.uniform(-0.6, 0.6), rng.uniform(-np.pi, np.pi)
        for _ in range(150):
            heading += rng.normal(0, 0.4)
            x = min(max(x + 0.05 * math.cos(heading), 0.2), 3.8)
            y = min(max(y + 0.05 * math.sin(heading), 0.2), 4.8)
            distance = np.where(rng.random(5) < 0.3, 150.0, rng.uniform(3.0, 160.0, 5))
            no_reading = rng.random(5) < 0.2
            hits = hit_mask(distance, no_reading, config.max_range_cm)
            angle = np.array([heading])
            got = one_call.step_bearing_deg(x, y, heading, float(np.cos(angle)[0]), float(np.sin(angle)[0]), distance, hits)
            reference.add_readings(Pose(x, y, heading), distance, no_reading)
            assert got == reference.pursuit_bearing_deg(Pose(x, y, heading))
            assert planner_state(one_call) == planner_state(reference)
            near_goal += math.hypot(goal[0] - x, goal[1] - y) <= config.lookahead_m
        replans += one_call.replans
    assert near_goal > 20 and replans > 50


# -- whole episodes: the route observation and the sensed teacher, new against old --------------------------
def digest(*arrays: np.ndarray) -> str:
    return hashlib.sha1(b"".join(np.ascontiguousarray(a).tobytes() for a in arrays)).hexdigest()


def planner_state(planner) -> str:
    """Everything the planner computed: map points, occupied grid and version, costs, cost-to-go, replans."""
    if planner is None:
        return ""
    sensed = planner.map
    parts = [sensed.points, sensed.occupied, np.array([sensed.version, planner.replans])]
    if planner._cost_grid is not None:  # read, not `cell_costs()`: that would update it before its time
        parts.append(planner._cost_grid)
    if planner.cost_to_go is not None:
        parts += [planner.cost_to_go, planner._next]
    return digest(*parts)


def route_rollouts(field_seeds, state: bool = True) -> list:
    """Per step of the shipped fnn on `observation="route"`: the observation, the action and the planner's state
    (with `state` False, not read: reading it solves the cells a replan left pending)."""
    torch.set_num_threads(1)
    env = make_env({"scenario": "random", "sensors": "realistic", "observation": "route"})
    controller = make_controller("fnn", env)
    records = []
    for seed in field_seeds:
        observation, _ = env.reset(seed=seed)
        for _ in range(400):
            action, _ = controller.predict(observation, deterministic=True)
            observation, _, terminated, truncated, _ = env.step(action)
            records.append((observation.tobytes(), np.asarray(action).tobytes(),
                            planner_state(env.unwrapped.observer.routes[0]) if state else "-"))
            if terminated or truncated:
                break
    return records


def teacher_rollouts(field_seeds) -> list:
    """Per step of the sensed-map teacher: its action, its pursuit choice and its planner's state."""
    env = make_env({"scenario": "random", "sensors": "realistic", "goal_mode": "point"})
    teacher = SensedExpertController(env)
    records = []
    for seed in field_seeds:
        observation, _ = env.reset(seed=seed)
        for _ in range(400):
            action, _ = teacher.predict(observation)
            records.append((action.tobytes(), teacher.last_choice, planner_state(teacher.planner)))
            observation, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                break
    return records


def route_observations(field_seeds) -> list:
    return route_rollouts(field_seeds, state=False)


@pytest.mark.parametrize("rollouts", [route_rollouts, route_observations, teacher_rollouts],
                         ids=["route-observation", "route-observation-unread", "sensed-teacher"])
def test_episodes_equal_those_of_the_scipy_planner(rollouts, monkeypatch):
    field_seeds = seeds.take(seeds.VALIDATION, 10)
    new = rollouts(field_seeds)
    with monkeypatch.context() as patch:
        for module in (ugv_gym.observation, ugv_gym.sensed_expert):
            patch.setattr(module, "SensedRoute", ReferenceRoute)
        old = rollouts(field_seeds)
    assert len(new) == len(old) > 500
    assert any(state for *_, state in new)  # the planner ran
    for step, (a, b) in enumerate(zip(new, old)):
        assert a == b, f"step {step} differs"
