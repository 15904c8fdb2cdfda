"""The cheapest route to the goal over what the robot's own readings have returned (a `SensedMap`), and the
point `lookahead_m` along it that pure pursuit steers for.

Two users, one implementation: the sensed-map teacher (`ugv_gym.sensed_expert`) steers for the pursuit
point, and `observation="route"` (`ugv_gym.observation`) gives a learner its bearing in place of the goal
bearing, so that the side of a turn around an obstacle, which rests on the whole route, is an input.

- **Cost-to-go** (a navigation function, recomputed only when the map changed, since it does not depend on
  the pose): Dijkstra (`grid_cost_to_go`) from the goal over an 8-connected grid whose cell cost grows as the clearance
  to the nearest hit or wall falls below `circumradius + margin_m` and is prohibitive below `lethal_m` (the
  circumradius: turning in place there can sweep a corner into the hit). Graded rather than forbidden, the
  inflated zone never traps the robot: when a late hit puts its own cell inside, the cost falls away from
  the hit and the route leads out. Hits only raise costs, so a replan recomputes only the cells whose route
  crosses a risen cell (`grid_cost_to_go_after_rise`: the same arrays as a full run), and a compiled step's
  replan stops once the robot's cell is solved, leaving the rest for when it is read (`step_route`).
- **Pursuit point**: the route point `lookahead_m` ahead of the robot's cell, or the goal itself within
  `lookahead_m` of it.

The cost-to-go and its predecessors are those scipy's `csgraph.dijkstra` gives on the grid as a CSR graph
(edge weight = the edge's length in cells times its two cells' mean cost), bit for bit, ties included: equal
paths are everywhere on a grid of equal costs, and which one scipy keeps decides the route, so the route
observation a model was trained on. scipy cost a replan ~2.3 ms on a 100 x 100 grid, mostly branch misses in
its binary heap; `grid_cost_to_go` gets the same arrays in a quarter of that (see its docstring for why they
are the same). The test suite checks it against scipy on many grids.

A route whose map has no arcs or extensions (the route observation's) steps in one compiled call,
`step_route`, which updates the route's arrays in place (its counters too, in `tally`), so that
`ugv_gym.route_batch` can step many robots' routes in one kernel. Within it, an episode's first Dijkstra
starts from a cached plan on the walls' costs alone (`_walls_plan`), and a route verified to reach the goal
over unchanged costs is stamped rather than walked again (`step_route` says when that holds).

Units: metres, radians for poses (counter-clockwise from +x), bearings in degrees (negative = left).
"""

from __future__ import annotations

import math
from collections import OrderedDict
from typing import TYPE_CHECKING

import numpy as np
from numba import njit

from ugv_gym.geometry import RobotBody
from ugv_gym.kinematics import Pose, relative_bearing_deg
from ugv_gym.sensed_map import COUNT, POINT_SPACING_M, VERSION, WALL_BAND_M, SensedMap, _add_points, _place_beams

if TYPE_CHECKING:
    from ugv_gym.sensed_expert import SensedExpertConfig

LETHAL_COST = 1e4  # prohibitive but finite: a robot already inside still has a way out
#: The `SensedExpertConfig` fields a route depends on (not the teacher's safety filter's, nor its pose source).
ROUTE_SETTINGS = ("cell_m", "margin_m", "lethal_m", "clearance_weight", "lookahead_m", "max_range_cm", "join_m",
                  "arc_half_angle_deg")
# An edge's length in cells times the mean of its two cells' costs: half the sum, scaled by this for a
# diagonal (math.hypot(1, 1) * 0.5, the same float as the length times 0.5) and by 0.5 for a side.
_DIAGONAL_HALF = math.hypot(1, 1) * 0.5
COSTS_VERSION, USED_VERSION, PLANNED, REPLANS, CHAIN, CHAINS, ANCHOR, UPHILL = range(8)  # `SensedRoute.tally`'s fields
_DEGREES_PER_RADIAN = 180.0 / math.pi  # CPython's `math.degrees` factor
_INVALID_COSTS = "costs: every cell cost must be positive and finite, the largest at most 2**24 times the smallest"


_WALLS_PLANS: OrderedDict = OrderedDict()  # `_walls_plan`'s cache, least recently used first
_WALLS_PLANS_KEPT = 64  # ~0.2 MB each on a 5 m field: the random fields' goals lie in fewer cells than this


def _walls_plan(key: tuple, costs: np.ndarray, rows: int, cols: int, goal_cell: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The cell costs (rows * cols,) of a field's walls alone (`costs`: a new route's, before any hit) and
    Dijkstra's cost-to-go and predecessors on them from `goal_cell`, kept per `key` (the grid, the field size,
    the cell and cost settings, the goal cell). Every episode's first replan starts from them: hits only raise
    costs, so it recomputes only what the first hits affect, to the same arrays as a full run (a full run cost
    ~0.45 ms a robot-episode on a 5 m field). Shared: the caller copies them."""
    plan = _WALLS_PLANS.get(key)
    if plan is None:
        plan = (costs.copy(), *grid_cost_to_go(costs, rows, cols, goal_cell))
        _WALLS_PLANS[key] = plan
        if len(_WALLS_PLANS) > _WALLS_PLANS_KEPT:
            _WALLS_PLANS.popitem(last=False)
    else:
        _WALLS_PLANS.move_to_end(key)
    return plan


class SensedRoute:
    """The route planner of one robot's episode on a field of `width_m` x `height_m` [m] with a goal.

    Args:
        width_m, height_m: the field [m] (its walls are known).
        goal_xy: the goal [m].
        body: the robot body (beam mounts, circumradius).
        config: the planner's settings: a `ugv_gym.sensed_expert.SensedExpertConfig` (its `cell_m`,
            `margin_m`, `lethal_m`, `clearance_weight`, `lookahead_m` and map fields).
        solve_whole: a compiled step's replan solves every cell, for a caller that reads the whole cost-to-go
            at most steps (the teacher scoring its candidates); by default it stops once the robot's cell is
            solved, and `cost_to_go` solves the rest when read. The same routes and arrays either way.

    Attributes:
        map: the `SensedMap` the readings go into (`add_readings`).
        tally: (8,) int64 [the costs' map version, the last Dijkstra's map version, planned (0 or 1),
            replans, the verified route's stamp (0: none), stamps used, the robot's cell at the last replan,
            whether it went uphill since (`step_route`)]: an array, so that a compiled step
            (`step_bearing_deg`, `ugv_gym.route_batch`) updates it in place.
        batchable: `step_bearing_deg` is one compiled call (`step_route`), so a `ugv_gym.route_batch.RouteBatch`
            may step this route with others in one call: a map without arcs or surface extensions (the route
            observation's), and the step not overridden.
    """

    def __init__(self, width_m: float, height_m: float, goal_xy, body: RobotBody, config: "SensedExpertConfig",
                 solve_whole: bool = False):
        self.config = config
        self.circumradius = body.circumradius_m
        self.goal = (float(goal_xy[0]), float(goal_xy[1]))
        # seen_range_m=0: the route never reads which cells the beams swept, so the map does not record it. The
        # surface extensions are the teacher's safety filter's (the route itself never reads them).
        self.map = SensedMap(width_m, height_m, body, config.cell_m, config.max_range_cm, config.join_m,
                             config.arc_half_angle_deg, seen_range_m=0.0, extend_m=config.extend_m)
        cells = self.map.occupied.size
        self._goal_cell = self.map.cell_index(*self.goal)
        self.tally = np.array([-1, -1, 0, 0, 0, 0, 0, 0], dtype=np.int64)
        self._cost_to_go = np.empty(cells)  # the last Dijkstra's arrays, and the costs it ran on
        self._next = np.empty(cells, dtype=np.int32)
        self._used_costs = np.empty(cells)
        self._hit_clearance: np.ndarray | None = None
        self._cost_grid: np.ndarray | None = None
        self._centres = self.map.cell_centres()  # x by column, y by row [m]
        self._cells = np.empty(cells + 1, dtype=np.int64)  # the route's cells (`_route_cells`)
        self._stamps = np.zeros(cells, dtype=np.int64)  # the cells of a verified route carry its stamp (`step_route`)
        self._pending = np.zeros(cells, dtype=np.int8)  # cells the last Dijkstra left unsolved (`step_route`)
        self.batchable = (config.extend_m == 0 and config.arc_half_angle_deg == 0
                          and type(self).step_bearing_deg is SensedRoute.step_bearing_deg)
        # `step_route`'s settings: the map's (join_m, spacing, width, height, band, cell_m), the costs' (safe,
        # lethal, weight, lethal cost), the pursuit's (lookahead, the goal's x and y) and whether a replan
        # solves every cell (1) or stops at the robot's (0)
        self._settings = np.array([config.join_m, POINT_SPACING_M, width_m, height_m, WALL_BAND_M, config.cell_m,
                                   self.circumradius + config.margin_m, config.lethal_m, config.clearance_weight,
                                   LETHAL_COST, config.lookahead_m, self.goal[0], self.goal[1], float(solve_whole)])
        self.cell_costs()  # every cell's cost once (no hits yet); later steps update the new hits' neighbourhoods
        self._walls_costs = self._cost_grid.ravel()  # until `_load_walls_plan` takes the cache's copy
        self._load_walls_plan()

    def restart(self, goal_xy) -> None:
        """Start a new episode on a field of the same size with the goal `goal_xy` [m]: the state of a new
        route, in the same arrays (a `ugv_gym.route_batch.RouteBatch` keeps pointing at them)."""
        self.goal = (float(goal_xy[0]), float(goal_xy[1]))
        self._goal_cell = self.map.cell_index(*self.goal)
        self._settings[11], self._settings[12] = self.goal
        self.map.clear()
        self._marked.fill(False)
        self._hit_clearance.fill(np.inf)
        self._cost_grid.ravel()[:] = self._walls_costs
        self.tally[:CHAINS] = (0, -1, 0, 0, 0)  # the stamps count on: no stamp of the last episode matches
        self.tally[ANCHOR:] = 0
        self._load_walls_plan()

    def _load_walls_plan(self) -> None:
        """The last Dijkstra's arrays are those on the walls' costs alone (`_walls_plan`), where the first replan
        starts from: costs only rise from those."""
        key = (*self.map.shape, *self._settings[2:10].tolist(), self._goal_cell)  # what the walls-only plan rests on
        plan = _walls_plan(key, self._walls_costs, *self.map.shape, self._goal_cell)
        self._walls_costs = plan[0]  # the same costs for every goal cell of this field size; shared, never written
        for array, planned in zip((self._used_costs, self._cost_to_go, self._next), plan):
            array[:] = planned
        self._pending.fill(0)

    @property
    def replans(self) -> int:
        """Dijkstra runs so far."""
        return int(self.tally[REPLANS])

    @property
    def cost_to_go(self) -> np.ndarray | None:
        """(rows * cols,) the last Dijkstra's cost-to-go [cells of clearance-weighted path], or None before one;
        with `_next`, its predecessors, every cell solved (`_solve_pending`)."""
        if not self.tally[PLANNED]:
            return None
        self._solve_pending()
        return self._cost_to_go

    def _solve_pending(self) -> None:
        """Solve the cells a compiled step's Dijkstra left unsolved (`step_route`), on the costs it ran on."""
        if self._pending.any():
            _resume(self._used_costs, *self.map.shape, self._goal_cell, self._cost_to_go, self._next, self._pending)

    def add_readings(self, pose: Pose, distance_cm: np.ndarray, no_reading: np.ndarray | None = None) -> None:
        """Add one step's fused readings d1..d5 [cm], taken at `pose`, to the map."""
        self.map.add_readings(tuple(pose), distance_cm, no_reading)

    def step_bearing_deg(self, x: float, y: float, heading: float, cos: float, sin: float, distance_cm: np.ndarray,
                         hits: np.ndarray) -> float:
        """`add_readings` then `pursuit_bearing_deg` at pose (x, y, heading), given the readings' hits and numpy's
        cosine and sine of the heading (`SensedMap.add_hits`): the same float and the same planner state, in one
        compiled call (`step_route`) where the route is `batchable`."""
        if not self.batchable:
            self.map.add_hits(x, y, cos, sin, distance_cm, hits)
            return self.pursuit_bearing_deg(Pose(x, y, heading))
        self.map.reserve()
        return step_route(x, y, heading, cos, sin, distance_cm, hits, self.map.beams.mounts, self.map.beams.directions,
                          *self.kernel_arrays())

    def kernel_arrays(self) -> tuple[np.ndarray, ...]:
        """This route's arrays in `step_route`'s order (after its beams): its state, which the kernel updates in
        place, and the point store, which `SensedMap.reserve` may replace."""
        sensed = self.map
        store, _, last_hits = sensed.point_store()
        return (self._settings, sensed.tally, self.tally, store, last_hits, sensed.occupied, self._marked,
                self._hit_clearance, self._walls, self._cost_grid, self._offset_distance, self._cost_to_go, self._next,
                self._used_costs, self._cells, self._centres[0], self._centres[1], self._stamps, self._pending)

    # -- costs ----------------------------------------------------------------------------------------
    def cell_costs(self) -> np.ndarray:
        """(rows * cols,) cost of each cell from its clearance to the nearest hit or wall (updated when the map
        changed, only in the neighbourhoods of the new hits: elsewhere the clearance, so the cost, is as
        before). The array is updated in place: keep a copy to compare later costs with."""
        if self.tally[COSTS_VERSION] != self.map.version:
            self._clearance_to_hits()
            self.tally[COSTS_VERSION] = self.map.version
            self.tally[CHAIN] = 0  # costs changed unchecked: `step_route` walks its route afresh
        return self._cost_grid.ravel()

    def _clearance_to_hits(self) -> np.ndarray:
        """(rows, cols) distance [m] from each cell to the nearest occupied cell, exact below the cost's safe
        distance (and at least that beyond it, where every cell costs the same): the Euclidean distance
        transform of the occupancy, kept up to date by each new cell's neighbourhood instead of recomputed,
        and with it the cell costs in those neighbourhoods (`_update_costs`).

        It equals `ndimage.distance_transform_edt(~occupied) * cell_m` wherever that is below the safe
        distance (the same float sqrt of the same squared cell offsets), so the costs are the same."""
        sensed, c = self.map, self.config
        first = self._hit_clearance is None
        if first:
            xs, ys = sensed.cell_centres()
            self._walls = np.minimum.outer(np.minimum(ys, sensed.height_m - ys), np.minimum(xs, sensed.width_m - xs))
            self._hit_clearance = np.full(sensed.shape, np.inf)
            self._marked = np.zeros(sensed.shape, dtype=bool)
            self._cost_grid = np.empty(sensed.shape)
            reach = math.ceil((self.circumradius + c.margin_m) / c.cell_m) + 1
            offsets = np.arange(-reach, reach + 1)
            self._offset_distance = np.sqrt((offsets[:, None] ** 2 + offsets[None, :] ** 2).astype(float)) * c.cell_m
        _update_costs(sensed.occupied, self._marked, self._hit_clearance, self._walls, self._cost_grid, self._offset_distance,
                      self.circumradius + c.margin_m, c.lethal_m, c.clearance_weight, LETHAL_COST, first)
        return self._hit_clearance

    # -- the route ------------------------------------------------------------------------------------
    def route(self, pose: Pose) -> np.ndarray:
        """The cells of the cheapest route from the robot's cell to the goal (grid indices, row * cols + col).

        Adding hits only raises cell costs, so a route none of whose cells changed cost since the last
        Dijkstra is still the cheapest one: Dijkstra reruns only when the robot's route crosses a changed
        cell (or the goal is not reached), which gives the same route as replanning every step.
        """
        return self._cells[:self._route_count(pose)].copy()

    def _route_count(self, pose: Pose) -> int:
        """`route` into `self._cells`: its number of cells."""
        start = self.map.cell_index(pose.x, pose.y)
        costs = self.cell_costs()
        self._solve_pending()
        for attempt in range(2):
            if not self.tally[PLANNED] or attempt:
                self._replan(costs)
            count, unchanged = _route_cells(self._next, start, self._goal_cell, self._used_costs, costs,
                                            self.tally[USED_VERSION] != self.map.version, self._cells)
            if self._cells[count - 1] == self._goal_cell and unchanged:
                break
        return count

    def ensure_planned(self, pose: Pose) -> None:
        """Run Dijkstra if it has not run this episode (near the goal the pursuit needs no route)."""
        if not self.tally[PLANNED]:
            self._route_count(pose)

    def _replan(self, costs: np.ndarray) -> None:
        rows, cols = self.map.shape
        _replan(costs, rows, cols, self._goal_cell, self._cost_to_go, self._next, self._used_costs, self.tally,
                self.map.version, self._pending, -1)

    def pursuit_point(self, pose: Pose) -> tuple[float, float]:
        """The point pure pursuit steers for [m]: the goal within `lookahead_m` of it, else the route point
        `lookahead_m` ahead of the robot's cell on the cheapest route (the goal if the route is shorter)."""
        goal, lookahead = self.goal, self.config.lookahead_m
        if math.hypot(goal[0] - pose.x, goal[1] - pose.y) <= lookahead:
            return goal
        self._route_count(pose)  # the predecessors are those of the cheapest route now
        return _pursuit_along(pose.x, pose.y, self.map.cell_index(pose.x, pose.y), self._goal_cell, self._next,
                              self._centres[0], self._centres[1], lookahead, goal[0], goal[1])

    def pursuit_bearing_deg(self, pose: Pose) -> float:
        """The bearing of the pursuit point relative to the heading [deg, negative = left], in [-180, 180)."""
        target = self.pursuit_point(pose)
        return relative_bearing_deg(pose.heading, math.atan2(target[1] - pose.y, target[0] - pose.x))


@njit(cache=True)
def _update_costs(occupied: np.ndarray, marked: np.ndarray, clearance: np.ndarray, walls: np.ndarray, costs: np.ndarray,
                  offset_distance: np.ndarray, safe: float, lethal: float, weight: float, lethal_cost: float,
                  everywhere: bool) -> None:
    """Bring `clearance` (rows, cols) [m] to the occupied cells not yet `marked` (each lowers its neighbourhood
    to `offset_distance`, (2 reach + 1, 2 reach + 1) [m] around it), mark them, and recompute `costs` in those
    neighbourhoods (or `everywhere`) from the clearance to the nearest hit or wall (`walls` [m]): `lethal_cost`
    below `lethal` [m], else 1 + weight * depth^2, depth rising from 0 at `safe` [m] to 1 at `lethal`."""
    new = np.nonzero(occupied & ~marked)
    _update_costs_at(new[0], new[1], marked, clearance, walls, costs, offset_distance, safe, lethal, weight, lethal_cost,
                     everywhere)


@njit(cache=True)
def _update_costs_at(new_rows: np.ndarray, new_cols: np.ndarray, marked: np.ndarray, clearance: np.ndarray,
                     walls: np.ndarray, costs: np.ndarray, offset_distance: np.ndarray, safe: float, lethal: float,
                     weight: float, lethal_cost: float, everywhere: bool) -> None:
    """`_update_costs` for the given new occupied cells, in any order: each lowers the clearance of its
    neighbourhood to a minimum, and the costs are recomputed from the clearance only once all have."""
    rows, cols = marked.shape
    reach = offset_distance.shape[0] // 2
    for k in range(len(new_rows)):
        row, col = new_rows[k], new_cols[k]
        for r in range(max(0, row - reach), min(rows, row + reach + 1)):
            for c in range(max(0, col - reach), min(cols, col + reach + 1)):
                clearance[r, c] = min(clearance[r, c], offset_distance[r - row + reach, c - col + reach])
        marked[row, col] = True
    span = safe - lethal
    for k in range(1 if everywhere else len(new_rows)):
        if everywhere:
            r0, r1, c0, c1 = 0, rows, 0, cols
        else:
            row, col = new_rows[k], new_cols[k]
            r0, r1, c0, c1 = max(0, row - reach), min(rows, row + reach + 1), max(0, col - reach), min(cols, col + reach + 1)
        for r in range(r0, r1):
            for c in range(c0, c1):
                nearest = min(clearance[r, c], walls[r, c])
                depth = min(max((safe - nearest) / span, 0.0), 1.0)
                costs[r, c] = lethal_cost if nearest < lethal else 1.0 + weight * (depth * depth)


@njit(cache=True)
def step_route(x, y, heading, cos, sin, distance_cm, hits, mounts, body_directions, settings, map_tally, tally, store,
               last_hits, occupied, marked, clearance, walls, costs, offset_distance, cost_to_go, predecessors, used_costs,
               cells, centre_x, centre_y, stamps, pending) -> float:
    """One step of `SensedRoute.step_bearing_deg` for a `batchable` route, whose arrays (`kernel_arrays`) it
    updates in place; the store has room for the step's points (`SensedMap.reserve`). Returns the bearing.

    - The map: `SensedMap.add_hits` for a map without arcs, extensions or seen cells (`_place_beams`,
      `_add_points`).
    - Within `lookahead_m` of the goal, the goal's bearing: the route is not needed, and the costs wait until
      it is (`tally`'s costs version then lags the map's).
    - Else the costs (`_update_costs` where they lag, else the step's new cells), the route along the last
      Dijkstra's predecessors, a replan (`_replan`) unless it still reaches the goal over unchanged costs, and
      the bearing of its point `lookahead_m` along (`_pursuit_along`).

    The route's check is the costliest part of a step where nothing is replanned: its ~100 cells lie in three
    arrays per robot that a batch of robots has long pushed out of the cache. So a route found to reach the goal
    over unchanged costs is stamped (`stamps`, `tally[CHAIN]`) and is not walked again while the robot's cell
    lies on it and no stamped cell's cost changed (checked in the windows `_update_costs_at` recomputed): the
    robot's route is then the stamped one from its cell on, the same cells with the same costs.

    A replan stops once the robot's cell is solved (`_grid_dijkstra_after_rise`'s `target`; about one affected
    cell in seven is needed): the cells it leaves `pending` are solved at the next replan, or all at once when
    a later step's cell is one of them (`_resume`, on the costs of that Dijkstra: the robot went uphill, and
    stopping again would seed the rest afresh at every such step) or a reader of the whole cost-to-go asks
    (`SensedRoute.cost_to_go`). A robot that went uphill since its last replan (to a cell that costs more than
    its cell then, `tally`'s anchor) is likely to again, as a random walk does: its next replan solves every
    cell, which costs less than stopping and resuming. Which cells are solved when changes no route: the
    robot's route and bearing are those of the whole run's arrays.
    """
    join_m, spacing, width, height, band, cell_m = settings[0], settings[1], settings[2], settings[3], settings[4], settings[5]
    lookahead, goal_x, goal_y = settings[10], settings[11], settings[12]
    version = map_tally[VERSION]
    stale, compare = tally[COSTS_VERSION] != version, tally[USED_VERSION] != version
    hit_points = _place_beams(x, y, cos, sin, mounts, body_directions, distance_cm, hits, 0.0)[3]
    count, fresh = _add_points(hit_points, hits, np.empty((0, 2)), last_hits, join_m, spacing, width, height, band, cell_m,
                               occupied, store, map_tally[COUNT])
    changed = len(fresh) > 0
    map_tally[COUNT] = count
    map_tally[VERSION] += changed
    if python_hypot(goal_x - x, goal_y - y) <= lookahead:
        return relative_bearing(heading, math.atan2(goal_y - y, goal_x - x))
    safe, lethal, weight, lethal_cost = settings[6], settings[7], settings[8], settings[9]
    rows, cols = occupied.shape
    flat = costs.reshape(-1)
    if stale:
        _update_costs(occupied, marked, clearance, walls, costs, offset_distance, safe, lethal, weight, lethal_cost, False)
        tally[CHAIN] = 0
    elif changed:  # the costs were those of the map before this step: its new cells are all there is to add
        _update_costs_at(fresh // cols, fresh % cols, marked, clearance, walls, costs, offset_distance, safe, lethal,
                         weight, lethal_cost, False)
        if tally[CHAIN] and _stamped_cost_changed(fresh, rows, cols, offset_distance.shape[0] // 2, stamps, tally[CHAIN],
                                                  flat, used_costs):
            tally[CHAIN] = 0
    tally[COSTS_VERSION] = map_tally[VERSION]
    start, goal = _cell_index(x, y, cell_m, rows, cols), _cell_index(goal_x, goal_y, cell_m, rows, cols)
    if tally[PLANNED] and not pending[start] and cost_to_go[start] > cost_to_go[tally[ANCHOR]]:
        tally[UPHILL] = 1  # above its cell at the last replan: the next replan solves every cell
    if not (tally[CHAIN] and stamps[start] == tally[CHAIN]):
        route_count, unchanged = 0, False
        if tally[PLANNED]:
            if pending[start]:  # the last Dijkstra stopped short of this cell: on with it to the end, on its costs
                _resume(used_costs, rows, cols, goal, cost_to_go, predecessors, pending)
                tally[UPHILL] = 1
            route_count, unchanged = _route_cells(predecessors, start, goal, used_costs, flat, compare or changed, cells)
        if not (tally[PLANNED] and unchanged and cells[route_count - 1] == goal):
            _replan(flat, rows, cols, goal, cost_to_go, predecessors, used_costs, tally, map_tally[VERSION], pending,
                    -1 if settings[13] or tally[UPHILL] else start)
            tally[ANCHOR], tally[UPHILL] = start, 0
            route_count, _ = _route_cells(predecessors, start, goal, used_costs, flat, False, cells)
        if cells[route_count - 1] == goal:  # it reaches the goal over the costs of its Dijkstra: stamp it
            tally[CHAINS] += 1
            tally[CHAIN] = tally[CHAINS]
            for k in range(route_count):
                stamps[cells[k]] = tally[CHAIN]
    target_x, target_y = _pursuit_along(x, y, start, goal, predecessors, centre_x, centre_y, lookahead, goal_x, goal_y)
    return relative_bearing(heading, math.atan2(target_y - y, target_x - x))


@njit(cache=True, inline="always")
def _cell_index(x: float, y: float, cell_m: float, rows: int, cols: int) -> int:
    """`SensedMap.cell_index` in a kernel: the same truncation and clipping."""
    return min(max(int(y / cell_m), 0), rows - 1) * cols + min(max(int(x / cell_m), 0), cols - 1)


@njit(cache=True)
def _stamped_cost_changed(fresh, rows, cols, reach, stamps, chain, costs, used_costs) -> bool:
    """Whether a cell stamped `chain` in the windows (2 reach + 1 cells wide) around the `fresh` cells, those
    whose costs `_update_costs_at` recomputed, now costs other than at the last Dijkstra (`used_costs`)."""
    for k in range(len(fresh)):
        row, col = fresh[k] // cols, fresh[k] % cols
        for r in range(max(0, row - reach), min(rows, row + reach + 1)):
            for c in range(max(0, col - reach), min(cols, col + reach + 1)):
                i = r * cols + c
                if stamps[i] == chain and costs[i] != used_costs[i]:
                    return True
    return False


@njit(cache=True)
def _replan(costs, rows, cols, goal, cost_to_go, predecessors, used_costs, tally, version, pending, target) -> None:
    """Dijkstra from the `goal` cell on `costs` into `cost_to_go` and `predecessors`, in place: only the cells
    whose route crosses a cost that rose since the last Dijkstra, on `used_costs`, and those it left `pending`
    (`_grid_dijkstra_after_rise`, which stops once the `target` cell is solved, -1: never; an episode's first
    starts from the plan on the walls' costs alone, `SensedRoute._load_walls_plan`). Where that cannot run,
    the full run. Then `used_costs` are `costs`, and `tally` says so."""
    if not _grid_dijkstra_after_rise(costs, rows, cols, goal, used_costs, cost_to_go, predecessors, _DIAGONAL_HALF,
                                     pending, target):
        _solve_whole(costs, rows, cols, goal, cost_to_go, predecessors, pending)
    used_costs[:] = costs
    tally[USED_VERSION] = version
    tally[PLANNED] = 1
    tally[REPLANS] += 1
    tally[CHAIN] = 0  # new predecessors: no route is verified yet


@njit(cache=True)
def _solve_whole(costs, rows, cols, goal, cost_to_go, predecessors, pending) -> None:
    """The full Dijkstra on `costs` into `cost_to_go` and `predecessors`, in place; nothing left pending."""
    full_cost_to_go, full_predecessors, valid = _grid_dijkstra(costs, rows, cols, goal, _DIAGONAL_HALF)
    if not valid:
        raise ValueError(_INVALID_COSTS)
    cost_to_go[:] = full_cost_to_go
    predecessors[:] = full_predecessors
    pending[:] = 0


@njit(cache=True)
def _resume(used_costs, rows, cols, goal, cost_to_go, predecessors, pending) -> None:
    """Go on with the last Dijkstra, on the costs it ran on (`used_costs`), to the end: the arrays it would have
    had with nothing left `pending`. Not a replan (`tally` unchanged)."""
    if not _grid_dijkstra_after_rise(used_costs, rows, cols, goal, used_costs, cost_to_go, predecessors, _DIAGONAL_HALF,
                                     pending, -1):
        _solve_whole(used_costs, rows, cols, goal, cost_to_go, predecessors, pending)


@njit(cache=True)
def _pursuit_along(x, y, start, goal, predecessors, centre_x, centre_y, lookahead, goal_x, goal_y) -> tuple[float, float]:
    """The centre of the first cell of the route from cell `start` along the `predecessors` to the `goal` cell
    that lies at least `lookahead` [m] along it from (x, y) [m], or the goal (`goal_x`, `goal_y`) if the route is
    shorter (`centre_x` by column, `centre_y` by row [m])."""
    cols = len(centre_x)
    travelled, previous_x, previous_y, node = 0.0, x, y, start
    while node != goal:
        node = predecessors[node]
        if node < 0:
            break
        point_x, point_y = centre_x[node % cols], centre_y[node // cols]
        travelled += python_hypot(point_x - previous_x, point_y - previous_y)
        previous_x, previous_y = point_x, point_y
        if travelled >= lookahead:
            return previous_x, previous_y
    return goal_x, goal_y


@njit(cache=True, inline="always")
def _exact_square(x: float) -> tuple[float, float]:
    """x * x and its rounding error, exactly (Dekker's product of Veltkamp halves; no overflow here)."""
    t = x * 134217729.0  # 2**27 + 1
    high = t - (t - x)
    low = x - high
    product = high * high
    cross = high * low + low * high
    square = product + cross
    return square, product - square + cross + low * low


@njit(cache=True)
def python_hypot(x: float, y: float) -> float:
    """Python's `math.hypot(x, y)`, the same float: CPython's `vector_norm` for two coordinates (scaled by a power
    of two, the squares summed with their rounding errors, then a square root with a differential correction),
    which is not the C library's `hypot` that numba's `math.hypot` calls. Subnormal inputs are not handled
    (distances on a field are never that small)."""
    ax, ay = abs(x), abs(y)
    if math.isinf(ax) or math.isinf(ay):
        return math.inf
    if math.isnan(ax) or math.isnan(ay):
        return math.nan
    largest = max(ax, ay)
    if largest == 0.0:
        return 0.0
    scale = math.ldexp(1.0, -math.frexp(largest)[1])
    total, errors_of_squares, errors_of_sums = 1.0, 0.0, 0.0
    for value in (ax * scale, ay * scale):
        square, error = _exact_square(value)
        summed = total + square
        errors_of_sums += (total - summed) + square
        total = summed
        errors_of_squares += error
    root = math.sqrt(total - 1.0 + (errors_of_squares + errors_of_sums))
    square, error = _exact_square(root)
    summed = total - square
    errors_of_sums += (total - summed) - square
    errors_of_squares -= error
    root += (summed - 1.0 + (errors_of_squares + errors_of_sums)) / (2.0 * root)
    return root / scale


@njit(cache=True)
def relative_bearing(heading: float, direction: float) -> float:
    """`ugv_gym.kinematics.relative_bearing_deg` for floats, the same float: `math.degrees` is a product with
    180 / pi, and numba's float `%` has Python's sign rule."""
    return (-((direction - heading) * _DEGREES_PER_RADIAN) + 180.0) % 360.0 - 180.0


@njit(cache=True)
def _route_cells(predecessors: np.ndarray, start: int, goal: int, used_costs: np.ndarray, costs: np.ndarray,
                 compare: bool, cells: np.ndarray) -> tuple[int, bool]:
    """The cells from `start` along Dijkstra's predecessors (towards its source, the goal) up to the goal, or up
    to the last cell that has a predecessor when the goal is not reached, written to `cells` (rows * cols + 1,);
    their count, and whether each of them still costs what it cost at that Dijkstra (`used_costs` against
    `costs`; True without comparing unless `compare`)."""
    cells[0], count, node = start, 1, start
    while node != goal:
        node = predecessors[node]
        if node < 0:
            break
        cells[count] = node
        count += 1
    unchanged = True
    if compare:
        for k in range(count):
            if used_costs[cells[k]] != costs[cells[k]]:
                unchanged = False
                break
    return count, unchanged


def grid_cost_to_go(costs: np.ndarray, rows: int, cols: int, source: int) -> tuple[np.ndarray, np.ndarray]:
    """Dijkstra from cell `source` over the 8-connected `rows` x `cols` grid of cell `costs` (rows * cols,),
    the weight of an edge being its length in cells times its two cells' mean cost.

    Returns:
        cost_to_go: (rows * cols,) float64, each cell's cost from `source` (inf: unreachable).
        predecessors: (rows * cols,) int32, each cell's next cell towards `source` (-9999: the source, or
            unreachable), exactly the arrays of
            `scipy.sparse.csgraph.dijkstra(graph, indices=source, return_predecessors=True)`.

    Raises:
        ValueError: a cost that is not positive and finite, or above 2**24 times the smallest (the bucket
            queue needs a lightest edge > 0, and holds a bucket per lightest cost up to the heaviest edge).
    """
    costs = np.ascontiguousarray(costs, dtype=float)
    if costs.shape != (rows * cols,):
        raise ValueError(f"costs: expected shape ({rows * cols},) for a {rows} x {cols} grid, got {costs.shape}")
    cost_to_go, predecessors, valid = _grid_dijkstra(costs, rows, cols, source, _DIAGONAL_HALF)
    if not valid:
        raise ValueError(_INVALID_COSTS)
    return cost_to_go, predecessors


def grid_cost_to_go_after_rise(costs: np.ndarray, rows: int, cols: int, source: int, previous_costs: np.ndarray,
                               previous_cost_to_go: np.ndarray, previous_predecessors: np.ndarray):
    """`grid_cost_to_go(costs, rows, cols, source)` given its arrays for `previous_costs`, where no cost is
    lower now: the same arrays, bit for bit, recomputing only the cells whose route to `source` crosses a cell
    whose cost rose (`_grid_dijkstra_after_rise` says why they are the same). Falls back to the full run where
    a cost fell, the source's cost changed or a cost is not valid there. The previous arrays are not changed."""
    costs = np.ascontiguousarray(costs, dtype=float)
    cells = (rows * cols,)
    if costs.shape == cells == np.shape(previous_costs) == np.shape(previous_cost_to_go) == np.shape(previous_predecessors):
        cost_to_go = np.array(previous_cost_to_go, dtype=float)  # copies: the kernel works in place
        predecessors = np.array(previous_predecessors, dtype=np.int32)
        if _grid_dijkstra_after_rise(costs, rows, cols, source, np.ascontiguousarray(previous_costs, dtype=float),
                                     cost_to_go, predecessors, _DIAGONAL_HALF, np.zeros(rows * cols, dtype=np.int8), -1):
            return cost_to_go, predecessors
    return grid_cost_to_go(costs, rows, cols, source)


@njit(cache=True, inline="always")
def _push_entry(cell: int, cost: float, scale: float, mask: int, head: np.ndarray, following: np.ndarray,
                entry_cell: np.ndarray, entry_cost: np.ndarray, filled: np.ndarray, used: int) -> int:
    """Queue entry `used` = (`cell`, `cost`) in its bucket of the incremental replan's ring (and its block's
    count in `filled`); returns the next free entry."""
    b = int(cost * scale) & mask
    entry_cell[used], entry_cost[used], following[used] = cell, cost, head[b]
    head[b] = used
    filled[b >> 6] += 1
    return used + 1


@njit(cache=True)
def _grid_dijkstra_after_rise(costs, rows, cols, source, previous_costs, cost_to_go, predecessors, diagonal_half,
                              pending, target) -> bool:
    """`grid_cost_to_go_after_rise`'s kernel, in place: `cost_to_go` and `predecessors`, those of the run on
    `previous_costs`, become those on `costs`. Returns whether it could run (else nothing changed, and the
    caller runs `_grid_dijkstra`). Each cell outside the affected set keeps its values, so working in place
    reads the same: the descendants are found before any predecessor changes, and each kept cell's cost-to-go
    is final from the start.

    `pending` (rows * cols,) int8 marks the cells an earlier call left unsolved: they are affected too. With
    `target` a cell (>= 0) the search stops once that cell is solved (or kept), at the end of its bucket, and
    the affected cells not solved by then are marked `pending`, their values not final (-1: solve every
    one). Stopping there is exact for every solved cell: the unsolved ones all cost more (they lie in later
    buckets, and a bucket is no wider than the lightest edge), so none is a solved cell's predecessor, and
    the solved cells' predecessors are solved or kept cells: the target's route to the source reads only
    final values. A later call (a replan, or a resume on the same costs) seeds the pending cells afresh from
    their final neighbours.

    Why the arrays are `_grid_dijkstra`'s on `costs`:
    - Each float sum `d[v] + half * (cost[v] + cost[u])` rounds monotonically, so a cell's cost-to-go (the
      smallest fold of such sums over its paths) never falls when costs rise. A cell whose predecessor chain
      to the source crosses no risen cell (nor starts at one) keeps every sum along that chain, so it keeps its
      cost-to-go; and its predecessor: the old one still reaches that cost, and every other neighbour's
      (cost-to-go, -index) key can only have grown since it lost.
    - The other cells ("affected": a risen cell and its descendants in the predecessor tree) are solved by
      Dijkstra among themselves, each started at the smallest sum from its kept neighbours and taken in
      nondecreasing order (`_grid_dijkstra`'s buckets; equal costs in any order): each ends at the smallest
      sum over its neighbours, as there. Its predecessor is then set by `_grid_dijkstra`'s rule from the final
      costs: the neighbour whose sum equals its cost with the smallest (cost-to-go, -index).
    - The seeds from kept cells may lie farther apart than the ring of buckets is long: they enter it in order
      of cost once their bucket is within its reach, so every bucket holds only cells of its own cost range.
    """
    n = rows * cols
    state = np.zeros(n, dtype=np.int8)  # 0 kept, 1 affected, 2 affected and solved
    affected = np.empty(n, dtype=np.int64)
    count = 0
    lightest, heaviest = np.inf, 0.0
    for i in range(n):
        if not (0.0 < previous_costs[i] <= costs[i] < np.inf):  # a fall, or not positive and finite (NaN too)
            return False
        lightest = min(lightest, costs[i])
        heaviest = max(heaviest, costs[i])
        if costs[i] != previous_costs[i] or pending[i]:
            state[i] = 1
            affected[count] = i
            count += 1
    if state[source] or cost_to_go[source] != 0.0 or heaviest > lightest * 2.0**24:
        return False
    d_rows = np.array([-1, -1, -1, 0, 0, 1, 1, 1])
    d_cols = np.array([-1, 0, 1, -1, 1, -1, 0, 1])
    halves = np.array([diagonal_half, 0.5, diagonal_half, 0.5, 0.5, diagonal_half, 0.5, diagonal_half])
    k = 0
    while k < count:  # the descendants: a cell's children are the neighbours whose predecessor it is
        v = affected[k]
        k += 1
        r, c = v // cols, v % cols
        for j in range(8):
            rr, cc = r + d_rows[j], c + d_cols[j]
            if 0 <= rr < rows and 0 <= cc < cols:
                u = rr * cols + cc
                if not state[u] and predecessors[u] == v:
                    state[u] = 1
                    affected[count] = u
                    count += 1
    affected = affected[:count]
    dist = cost_to_go
    if not count:
        return True
    seeds = np.empty(count, dtype=np.int64)
    count_seeds = 0
    for u in affected:
        best = np.inf
        r, c = u // cols, u % cols
        for j in range(8):
            rr, cc = r + d_rows[j], c + d_cols[j]
            if 0 <= rr < rows and 0 <= cc < cols and not state[rr * cols + cc]:
                v = rr * cols + cc
                best = min(best, dist[v] + halves[j] * (costs[v] + costs[u]))
        dist[u] = best
        if best < np.inf:
            seeds[count_seeds] = u
            count_seeds += 1
    # `_grid_dijkstra`'s bucket queue, with entries (cell, cost) left in place when a cell improves (a stale
    # entry is skipped), and the seeds let in by cost.
    seeds = seeds[:count_seeds][np.argsort(dist[seeds[:count_seeds]])]
    seed_costs = dist[seeds]
    scale, ring = _buckets(lightest, heaviest, diagonal_half)
    mask = ring - 1
    head = np.full(ring, -1, dtype=np.int64)
    # entries per block of 64 buckets: the lethal cells' costs lie thousands of buckets apart, and the empty
    # blocks between them are passed whole
    filled = np.zeros(ring // 64, dtype=np.int64)
    entries = count_seeds + 8 * count
    following = np.empty(entries, dtype=np.int64)
    entry_cell = np.empty(entries, dtype=np.int64)
    entry_cost = np.empty(entries)
    used, queued, next_seed = 0, 0, 0
    bucket = int(seed_costs[0] * scale) if count_seeds else 0
    while next_seed < count_seeds or queued:
        if target >= 0 and state[target] != 1:  # between buckets: the target is solved (or was kept)
            break
        while next_seed < count_seeds and int(seed_costs[next_seed] * scale) < bucket + ring:
            used = _push_entry(seeds[next_seed], seed_costs[next_seed], scale, mask, head, following, entry_cell,
                               entry_cost, filled, used)
            queued += 1
            next_seed += 1
        if not queued:  # nothing within the ring's reach: on to the next seed's bucket
            bucket = int(seed_costs[next_seed] * scale)
            continue
        slot = bucket & mask
        if not filled[slot >> 6]:
            bucket += 64 - (slot & 63)
            continue
        while head[slot] >= 0:
            e = head[slot]
            head[slot] = following[e]
            filled[slot >> 6] -= 1
            queued -= 1
            u, du = entry_cell[e], entry_cost[e]
            if state[u] != 1 or du != dist[u]:  # solved already, or a stale entry
                continue
            state[u] = 2
            r, c = u // cols, u % cols
            for j in range(8):
                rr, cc = r + d_rows[j], c + d_cols[j]
                if 0 <= rr < rows and 0 <= cc < cols and state[rr * cols + cc] == 1:
                    w = rr * cols + cc
                    reach = du + halves[j] * (costs[u] + costs[w])
                    if reach < dist[w]:
                        dist[w] = reach
                        used = _push_entry(w, reach, scale, mask, head, following, entry_cell, entry_cost, filled, used)
                        queued += 1
        bucket += 1
    for u in affected:
        pending[u] = state[u] == 1
        if pending[u]:
            continue
        best = -1
        r, c = u // cols, u % cols
        for j in range(8):
            rr, cc = r + d_rows[j], c + d_cols[j]
            if 0 <= rr < rows and 0 <= cc < cols:
                v = rr * cols + cc
                if dist[v] + halves[j] * (costs[v] + costs[u]) == dist[u]:
                    if best < 0 or dist[v] < dist[best] or (dist[v] == dist[best] and v > best):
                        best = v
        predecessors[u] = best
    return True


@njit(cache=True)
def _buckets(lightest: float, heaviest: float, diagonal_half: float) -> tuple[float, int]:
    """The bucket queue of Dijkstra on cell costs from `lightest` to `heaviest`: 1 / the bucket width (a power
    of two, the width no wider than the lightest edge) and the ring's length in buckets (a power of two, at
    least 64, longer than the heaviest edge)."""
    scale = 1.0
    while scale * lightest < 1.0:
        scale *= 2.0
    while scale * lightest >= 2.0:
        scale *= 0.5
    span = int(2.0 * diagonal_half * heaviest * scale) + 2
    ring = 64
    while ring < span:
        ring *= 2
    return scale, ring


@njit(cache=True)
def _grid_dijkstra(costs: np.ndarray, rows: int, cols: int, source: int, diagonal_half: float):
    """`grid_cost_to_go`'s kernel: Dijkstra with a bucket queue (Dial's) in place of a heap, and scipy's ties.
    Returns the cost-to-go, the predecessors and whether the costs were valid (`grid_cost_to_go`; else nothing ran).

    Why the arrays are scipy's, bit for bit:
    - **Cost-to-go**: with positive weights and float sums that only grow (fl(d + w) >= d), every cell's value
      is the smallest fl(d[v] + w(v, u)) over its neighbours v, which fixes it whatever order cells are taken
      in, so long as each is taken after every cheaper one. scipy's heap and these buckets both do; each sum
      is the same float expression, `d[v] + half * (cost[v] + cost[u])`.
    - **Predecessors**: scipy sets one only on a strict improvement, and pops equal costs by the larger index
      first (a max-heap of (-cost, index) pairs), so a cell's predecessor is the neighbour that reaches its
      final cost and comes first in (cost, -index) order. Cells here leave a bucket in any order, so the
      predecessor is kept to that rule explicitly: an equal reach from an earlier neighbour takes it over.
    - **The buckets**: widths are a power of two no wider than the lightest edge (the smallest cost: the two
      cells' mean times a length >= 1), so a cell's neighbours always land in later buckets (a cell is final
      when its bucket is reached) and `cost * scale` is exact; a ring of buckets longer than the heaviest
      edge serves the whole run. A one-cell border counted as done spares the bounds checks.
    """
    width = cols + 2
    padded = (rows + 2) * width
    done = np.ones(padded, dtype=np.bool_)
    cost = np.empty(padded)
    lightest, heaviest = np.inf, 0.0
    for r in range(rows):
        for c in range(cols):
            p = (r + 1) * width + c + 1
            done[p] = False
            cost[p] = costs[r * cols + c]
            if not (0.0 < cost[p] < np.inf):  # NaN too
                return np.empty(0), np.empty(0, dtype=np.int32), False
            lightest = min(lightest, cost[p])
            heaviest = max(heaviest, cost[p])
    if heaviest > lightest * 2.0**24:
        return np.empty(0), np.empty(0, dtype=np.int32), False
    scale, count = _buckets(lightest, heaviest, diagonal_half)
    mask = count - 1
    head = np.full(count, -1, dtype=np.int64)  # each bucket's cells: a doubly linked list
    following = np.empty(padded, dtype=np.int64)
    preceding = np.empty(padded, dtype=np.int64)
    dist = np.full(padded, np.inf)
    pred = np.full(padded, -1, dtype=np.int64)
    offsets = np.array([-width - 1, -width, -width + 1, -1, 1, width - 1, width, width + 1])
    halves = np.array([diagonal_half, 0.5, diagonal_half, 0.5, 0.5, diagonal_half, 0.5, diagonal_half])
    start = (source // cols + 1) * width + source % cols + 1
    dist[start] = 0.0
    head[0], following[start], preceding[start] = start, -1, -1
    queued, bucket = 1, 0
    while queued:
        slot = bucket & mask
        v = head[slot]
        while v >= 0:
            head[slot] = following[v]
            if following[v] >= 0:
                preceding[following[v]] = -1
            queued -= 1
            done[v] = True
            dv, cv = dist[v], cost[v]
            for k in range(8):
                u = v + offsets[k]
                if done[u]:
                    continue
                reach = dv + halves[k] * (cv + cost[u])
                du = dist[u]
                if du > reach:
                    if du < np.inf:  # unlink u from its bucket
                        if preceding[u] >= 0:
                            following[preceding[u]] = following[u]
                        else:
                            head[int(du * scale) & mask] = following[u]
                        if following[u] >= 0:
                            preceding[following[u]] = preceding[u]
                    else:
                        queued += 1
                    dist[u], pred[u] = reach, v
                    b = int(reach * scale) & mask
                    following[u], preceding[u] = head[b], -1
                    if head[b] >= 0:
                        preceding[head[b]] = u
                    head[b] = u
                elif du == reach:
                    q = pred[u]
                    if dv < dist[q] or (dv == dist[q] and v > q):
                        pred[u] = v
            v = head[slot]
        bucket += 1
    cost_to_go = np.empty(rows * cols)
    predecessors = np.full(rows * cols, -9999, dtype=np.int32)
    for r in range(rows):
        for c in range(cols):
            p = (r + 1) * width + c + 1
            cost_to_go[r * cols + c] = dist[p]
            if pred[p] >= 0:
                predecessors[r * cols + c] = (pred[p] // width - 1) * cols + pred[p] % width - 1
    return cost_to_go, predecessors, True
