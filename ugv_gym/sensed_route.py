"""The cheapest route to the goal over what the robot's own readings have returned (a `SensedMap`), and the
point `lookahead_m` along it that pure pursuit steers for.

Two users, one implementation: the sensed-map teacher (`ugv_gym.sensed_expert`) steers for the pursuit
point, and `observation="route"` (`ugv_gym.observation`) gives a learner its bearing in place of the goal
bearing, so that the side of a turn around an obstacle, which rests on the whole route, is an input.

- **Cost-to-go** (a navigation function, recomputed only when the map changed, since it does not depend on
  the pose): Dijkstra (scipy) from the goal over an 8-connected grid whose cell cost grows as the clearance
  to the nearest hit or wall falls below `circumradius + margin_m` and is prohibitive below `lethal_m` (the
  circumradius: turning in place there can sweep a corner into the hit). Graded rather than forbidden, the
  inflated zone never traps the robot: when a late hit puts its own cell inside, the cost falls away from
  the hit and the route leads out.
- **Pursuit point**: the route point `lookahead_m` ahead of the robot's cell, or the goal itself within
  `lookahead_m` of it.

Units: metres, radians for poses (counter-clockwise from +x), bearings in degrees (negative = left).
"""

from __future__ import annotations

import functools
import math
from typing import TYPE_CHECKING

import numpy as np
from numba import njit
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from ugv_gym.geometry import RobotBody
from ugv_gym.kinematics import Pose, relative_bearing_deg
from ugv_gym.sensed_map import SensedMap

if TYPE_CHECKING:
    from ugv_gym.sensed_expert import SensedExpertConfig

LETHAL_COST = 1e4  # prohibitive but finite: a robot already inside still has a way out


class SensedRoute:
    """The route planner of one robot's episode on a field of `width_m` x `height_m` [m] with a goal.

    Args:
        width_m, height_m: the field [m] (its walls are known).
        goal_xy: the goal [m].
        body: the robot body (beam mounts, circumradius).
        config: the planner's settings: a `ugv_gym.sensed_expert.SensedExpertConfig` (its `cell_m`,
            `margin_m`, `lethal_m`, `clearance_weight`, `lookahead_m` and map fields).

    Attributes:
        map: the `SensedMap` the readings go into (`add_readings`).
        replans: Dijkstra runs so far.
        cost_to_go: (rows * cols,) the last Dijkstra's cost-to-go [cells of clearance-weighted path], or None.
    """

    def __init__(self, width_m: float, height_m: float, goal_xy, body: RobotBody, config: "SensedExpertConfig"):
        self.config = config
        self.circumradius = body.circumradius_m
        self.goal = (float(goal_xy[0]), float(goal_xy[1]))
        # seen_range_m=0: the route never reads which cells the beams swept, so the map does not record it. The
        # surface extensions are the teacher's safety filter's (the route itself never reads them).
        self.map = SensedMap(width_m, height_m, body, config.cell_m, config.max_range_cm, config.join_m,
                             config.arc_half_angle_deg, seen_range_m=0.0, extend_m=config.extend_m)
        self.replans = 0
        self.cost_to_go: np.ndarray | None = None
        self._version = -1
        self._used_costs: np.ndarray | None = None
        self._used_version = -1
        self._hit_clearance: np.ndarray | None = None
        self._cost_grid: np.ndarray | None = None

    def add_readings(self, pose: Pose, distance_cm: np.ndarray, no_reading: np.ndarray | None = None) -> None:
        """Add one step's fused readings d1..d5 [cm], taken at `pose`, to the map."""
        self.map.add_readings(tuple(pose), distance_cm, no_reading)

    # -- costs ----------------------------------------------------------------------------------------
    def cell_costs(self) -> np.ndarray:
        """(rows * cols,) cost of each cell from its clearance to the nearest hit or wall (updated when the map
        changed, only in the neighbourhoods of the new hits: elsewhere the clearance, so the cost, is as
        before). The array is updated in place: keep a copy to compare later costs with."""
        if self._version == self.map.version:
            return self._cost_grid.ravel()
        clearance = self._clearance_to_hits()
        if self._cost_grid is None:
            self._cost_grid = self._cost_of(np.minimum(clearance, self._walls))
        else:
            for r0, r1, c0, c1 in self._changed:
                self._cost_grid[r0:r1, c0:c1] = self._cost_of(np.minimum(clearance[r0:r1, c0:c1], self._walls[r0:r1, c0:c1]))
        self._version = self.map.version
        return self._cost_grid.ravel()

    def _cost_of(self, clearance: np.ndarray) -> np.ndarray:
        """The cost of cells at `clearance` [m] to the nearest hit or wall (elementwise)."""
        c = self.config
        safe = self.circumradius + c.margin_m
        depth = np.minimum(np.maximum((safe - clearance) / (safe - c.lethal_m), 0.0), 1.0)  # np.clip, without its wrapper
        return np.where(clearance < c.lethal_m, LETHAL_COST, 1.0 + c.clearance_weight * depth**2)

    def _clearance_to_hits(self) -> np.ndarray:
        """(rows, cols) distance [m] from each cell to the nearest occupied cell, exact below the cost's safe
        distance (and at least that beyond it, where every cell costs the same): the Euclidean distance
        transform of the occupancy, kept up to date by each new cell's neighbourhood instead of recomputed
        (the neighbourhoods updated are kept in `_changed`).

        It equals `ndimage.distance_transform_edt(~occupied) * cell_m` wherever that is below the safe
        distance (the same float sqrt of the same squared cell offsets), so the costs are the same."""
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

    # -- the route ------------------------------------------------------------------------------------
    def route(self, pose: Pose) -> np.ndarray:
        """The cells of the cheapest route from the robot's cell to the goal (grid indices, row * cols + col).

        Adding hits only raises cell costs, so a route none of whose cells changed cost since the last
        Dijkstra is still the cheapest one: Dijkstra reruns only when the robot's route crosses a changed
        cell (or the goal is not reached), which gives the same route as replanning every step.
        """
        sensed = self.map
        cols = sensed.shape[1]
        row, col = sensed.cells(np.array([[pose.x, pose.y]]))
        start = int(row[0] * cols + col[0])
        costs = self.cell_costs()
        for attempt in range(2):
            if self._used_costs is None or attempt:
                self._replan(costs)
            cells = _route_cells(self._next, start, self._goal_cell)
            unchanged = self._used_version == self.map.version or np.array_equal(self._used_costs[cells], costs[cells])
            if cells[-1] == self._goal_cell and unchanged:
                return cells
        return cells

    def ensure_planned(self, pose: Pose) -> None:
        """Run Dijkstra if it has not run this episode (near the goal the pursuit needs no route)."""
        if self._used_costs is None:
            self.route(pose)

    def _replan(self, costs: np.ndarray) -> None:
        sensed = self.map
        rows, cols = sensed.shape
        src, dst, half_length, matrix = _grid_graph(rows, cols)
        _edge_weights(half_length, src, dst, costs, matrix.data)
        goal_row, goal_col = sensed.cells(np.array([self.goal]))
        self._goal_cell = int(goal_row[0] * cols + goal_col[0])
        self.cost_to_go, self._next = dijkstra(matrix, directed=True, indices=self._goal_cell, return_predecessors=True)
        self._used_costs, self._used_version = costs.copy(), self.map.version  # a copy: cell_costs updates in place
        self.replans += 1

    def pursuit_point(self, pose: Pose) -> tuple[float, float]:
        """The point pure pursuit steers for [m]: the goal within `lookahead_m` of it, else the route point
        `lookahead_m` ahead of the robot's cell on the cheapest route (the goal if the route is shorter)."""
        goal, lookahead = self.goal, self.config.lookahead_m
        if math.hypot(goal[0] - pose.x, goal[1] - pose.y) <= lookahead:
            return goal
        sensed = self.map
        cols = sensed.shape[1]
        xs, ys = sensed.cell_centres()
        travelled, previous = 0.0, (pose.x, pose.y)
        for node in self.route(pose)[1:]:
            point = (float(xs[node % cols]), float(ys[node // cols]))
            travelled += math.hypot(point[0] - previous[0], point[1] - previous[1])
            previous = point
            if travelled >= lookahead:
                return previous
        return goal

    def pursuit_bearing_deg(self, pose: Pose) -> float:
        """The bearing of the pursuit point relative to the heading [deg, negative = left], in [-180, 180)."""
        target = self.pursuit_point(pose)
        return relative_bearing_deg(pose.heading, math.atan2(target[1] - pose.y, target[0] - pose.x))


@njit(cache=True)
def _edge_weights(half_length: np.ndarray, src: np.ndarray, dst: np.ndarray, costs: np.ndarray, out: np.ndarray) -> None:
    """out[k] = half_length[k] * (costs[src[k]] + costs[dst[k]]): each edge's length times its two cells' mean cost."""
    for k in range(len(out)):
        out[k] = half_length[k] * (costs[src[k]] + costs[dst[k]])


@njit(cache=True)
def _route_cells(predecessors: np.ndarray, start: int, goal: int) -> np.ndarray:
    """The cells from `start` along Dijkstra's predecessors (towards its source, the goal) up to the goal, or up
    to the last cell that has a predecessor when the goal is not reached."""
    cells = np.empty(len(predecessors) + 1, dtype=np.int64)
    cells[0], count, node = start, 1, start
    while node != goal:
        node = predecessors[node]
        if node < 0:
            break
        cells[count] = node
        count += 1
    return cells[:count]


@functools.lru_cache(maxsize=4)
def _grid_graph(rows: int, cols: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, csr_matrix]:
    """The 8-connected grid as a CSR matrix and, in the order of its data, each edge's source cell, target
    cell and half length in cells (so a replan only writes new weights)."""
    index = np.arange(rows * cols).reshape(rows, cols)
    src, dst, length = [], [], []
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a = index[max(0, -dr):rows - max(0, dr), max(0, -dc):cols - max(0, dc)]
        b = index[max(0, dr):rows - max(0, -dr) or None, max(0, dc):cols - max(0, -dc) or None]
        a, b = a.ravel(), b.ravel()
        step = math.hypot(dr, dc)
        src += [a, b]
        dst += [b, a]
        length += [np.full(len(a), step)] * 2
    src, dst, length = np.concatenate(src), np.concatenate(dst), np.concatenate(length)
    matrix = csr_matrix((np.arange(1, len(src) + 1, dtype=float), (src, dst)), shape=(rows * cols, rows * cols))
    order = matrix.data.astype(np.int64) - 1
    return src[order], dst[order], length[order] * 0.5, matrix
