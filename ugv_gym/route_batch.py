"""The route observation's planners of many robots, stepped in one compiled call per env step.

Each robot's `ugv_gym.sensed_route.SensedRoute` owns its map, costs and route, as when it steps alone. A
`RouteBatch` keeps references to those arrays in numba typed lists (`SensedRoute.kernel_arrays`, filled when a
robot starts an episode), and `step_bearings` runs `step_route` for every robot observed inside one kernel,
which updates each robot's arrays in place. Only the point store can be replaced (it grows by doubling); the
kernel grows it and the robot's map takes the new one. So a robot's state, and its bearing, are bit for bit
those of `SensedRoute.step_bearing_deg`, whatever the batch; the batch saves the per-robot Python call and
numba's per-call unboxing of its ~25 arguments.

A route that is not `batchable` (a map with arcs or surface extensions, or a subclass with its own step) is
stepped by its own `step_bearing_deg`.

numba's on-disk cache keys each kernel by its own file's timestamp: `_step_routes` holds `step_route` (and
the `ugv_gym.sensed_map` kernels it calls) as they were when this file last changed. After editing those,
delete `ugv_gym/__pycache__/*.nb[ic]`, or the batched robots keep the old kernel (a fresh install has no cache).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numba.typed import List

from ugv_gym.sensed_map import COUNT, store_with_room
from ugv_gym.sensed_route import SensedRoute, step_route

_STORE = 3  # the point store's place in `kernel_arrays`


class RouteBatch:
    """The route planners of `count` robots, one episode each (`start`), stepped together (`step_bearings`).

    Attributes:
        routes: each robot's `SensedRoute` of its current episode, or None before its first.
    """

    def __init__(self, count: int):
        self.routes: list[SensedRoute | None] = [None] * count
        self._arrays: tuple | None = None  # a typed list per kernel array, made at the first batchable start
        self._batched = np.zeros(count, dtype=bool)  # each robot's route is `batchable`
        self._beams: tuple[np.ndarray, np.ndarray] | None = None

    def start(self, row: int, route: SensedRoute) -> None:
        """Robot `row` starts an episode with `route`."""
        self.routes[row] = route
        self._batched[row] = route.batchable
        if route.batchable:
            if self._arrays is None:  # in cached kernels: a typed list's own methods compile in every process (~3 s)
                self._arrays = _new_lists(route.kernel_arrays(), len(self.routes))
            _place(row, self._arrays, route.kernel_arrays())  # one call: a typed list's setitem from Python costs ~0.1 ms
            self._beams = (route.map.beams.mounts, route.map.beams.directions)  # the body's: the same for every robot

    def step_bearings(self, rows: np.ndarray, x: np.ndarray, y: np.ndarray, heading: np.ndarray, cos: np.ndarray,
                      sin: np.ndarray, distance_cm: np.ndarray, hits: np.ndarray) -> np.ndarray:
        """(M,) each robot's `SensedRoute.step_bearing_deg` [deg] for robots `rows` (M,) at poses (x, y, heading)
        [m, m, rad] (M,), with numpy's cosine and sine of the headings (M,), their readings (M, 5) [cm] and hits
        (M, 5)."""
        rows = np.asarray(rows, dtype=np.int64)
        bearings = np.empty(len(rows))
        batched = self._batched[rows]
        for j in np.flatnonzero(~batched).tolist():
            bearings[j] = self.routes[rows[j]].step_bearing_deg(float(x[j]), float(y[j]), float(heading[j]), float(cos[j]),
                                                                float(sin[j]), distance_cm[j], hits[j])
        if batched.any():
            grown = np.zeros(len(rows), dtype=bool)
            _step_routes(rows, batched, np.asarray(x, float), np.asarray(y, float), np.asarray(heading, float),
                         np.asarray(cos, float), np.asarray(sin, float), np.ascontiguousarray(distance_cm, dtype=float),
                         np.ascontiguousarray(hits, dtype=bool), *self._beams, *self._arrays, bearings, grown)
            for row in rows[grown].tolist():  # the kernel replaced the store: the robot's map takes the new one
                self.routes[row].map.replace_store(_item(self._arrays[_STORE], row))
        return bearings


@njit(cache=True)
def _repeated(array, count):
    """A typed list of `count` references to `array`."""
    arrays = List()
    for _ in range(count):
        arrays.append(array)
    return arrays


@njit(cache=True)
def _new_lists(placeholders, count):
    """A typed list per array of `placeholders` (a route's `kernel_arrays`, which give the lists their element
    types), each of `count` references to it (one cached kernel for all)."""
    p = placeholders
    return (_repeated(p[0], count), _repeated(p[1], count), _repeated(p[2], count), _repeated(p[3], count),
            _repeated(p[4], count), _repeated(p[5], count), _repeated(p[6], count), _repeated(p[7], count),
            _repeated(p[8], count), _repeated(p[9], count), _repeated(p[10], count), _repeated(p[11], count),
            _repeated(p[12], count), _repeated(p[13], count), _repeated(p[14], count), _repeated(p[15], count),
            _repeated(p[16], count), _repeated(p[17], count), _repeated(p[18], count))


@njit(cache=True)
def _item(arrays, row):
    return arrays[row]


@njit(cache=True)
def _place(row, lists, arrays):
    """Each of `arrays` into its typed list of `lists` at `row` (`SensedRoute.kernel_arrays`' order)."""
    (settings, map_tally, tally, store, last_hits, occupied, marked, clearance, walls, costs, offset_distance,
     cost_to_go, predecessors, used_costs, cells, centre_x, centre_y, stamps, pending) = lists
    settings[row], map_tally[row], tally[row], store[row], last_hits[row] = arrays[0], arrays[1], arrays[2], arrays[3], arrays[4]
    occupied[row], marked[row], clearance[row], walls[row], costs[row] = arrays[5], arrays[6], arrays[7], arrays[8], arrays[9]
    offset_distance[row], cost_to_go[row], predecessors[row], used_costs[row] = arrays[10], arrays[11], arrays[12], arrays[13]
    cells[row], centre_x[row], centre_y[row] = arrays[14], arrays[15], arrays[16]
    stamps[row], pending[row] = arrays[17], arrays[18]


@njit(cache=True)
def _step_routes(rows, batched, x, y, heading, cos, sin, distance_cm, hits, mounts, body_directions, settings, map_tally,
                 tally, store, last_hits, occupied, marked, clearance, walls, costs, offset_distance, cost_to_go,
                 predecessors, used_costs, cells, centre_x, centre_y, stamps, pending, bearings, grown):
    """`step_route` for each robot `rows[j]` that is `batched`, its arrays taken from the typed lists; its store
    first grown where the step's points might not fit (`grown[j]`)."""
    for j in range(len(rows)):
        if not batched[j]:
            continue
        r = rows[j]
        room = store_with_room(store[r], map_tally[r][COUNT], settings[r][0], 0)
        if len(room) != len(store[r]):
            store[r] = room
            grown[j] = True
        bearings[j] = step_route(x[j], y[j], heading[j], cos[j], sin[j], distance_cm[j], hits[j], mounts, body_directions,
                                 settings[r], map_tally[r], tally[r], store[r], last_hits[r], occupied[r], marked[r],
                                 clearance[r], walls[r], costs[r], offset_distance[r], cost_to_go[r], predecessors[r],
                                 used_costs[r], cells[r], centre_x[r], centre_y[r], stamps[r], pending[r])
