"""Geodesic distance to the goal on a grid: the length of the shortest obstacle-free way, not the straight line.

Used by `reward.progress_metric="geodesic"`: progress measured along the way round obstacles has no local
minima in front of an obstacle or in a dead end, so a learner is never paid for approaching the goal
through a wall it then has to back out of (the source of the "wandering loops near the goal" of plain
progress rewards). It shapes training only; no controller observes it.

The grid (cell `cell_m`) marks as blocked every cell centre closer than `inflation_m` to an obstacle or a
wall (shapely, exact), and Dijkstra (scipy.sparse.csgraph) on the 8-connected free cells gives each cell's
distance to the goal. A position's distance is bilinear in its cell's corners; positions whose cells are
blocked take the nearest free cell's value plus the straight distance to it.
"""

from __future__ import annotations

import math
from collections import OrderedDict

import numpy as np
import shapely
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from ugv_gym.geometry import core_and_radius
from ugv_gym.layout import Layout

_NEIGHBOURS = [(0, 1, 1.0), (1, 0, 1.0), (1, 1, math.sqrt(2.0)), (1, -1, math.sqrt(2.0))]
MAX_CELLS = 4_000_000  # a 20 x 20 m field at 1 cm, a 100 x 100 m one at 5 cm: about 1 GB of work arrays
FIELD_CACHE_SIZE = 8192  # fields kept by `geodesic_field` (about 20 kB each on a 5 x 5 m field at 10 cm)
# (id(layout), inflation, cell) -> (layout, field); the layout is held so that its id cannot be reused.
_FIELDS: OrderedDict[tuple[int, float, float], tuple[Layout, "GeodesicField"]] = OrderedDict()


def geodesic_field(layout: Layout, inflation_m: float, cell_m: float) -> "GeodesicField":
    """`GeodesicField(layout, inflation_m, cell_m)`, kept for the last `FIELD_CACHE_SIZE` layouts.

    Keyed by the layout object (layouts are frozen): a scenario's fixed layout, and a seed's random field
    (`scenarios.seeded_random_layout` hands back the same object), is planned once per process. A field is
    read-only, so sharing it changes no result.
    """
    key = (id(layout), float(inflation_m), float(cell_m))
    cached = _FIELDS.get(key)
    if cached is not None and cached[0] is layout:
        _FIELDS.move_to_end(key)
        return cached[1]
    field = GeodesicField(layout, inflation_m, cell_m)
    _FIELDS[key] = (layout, field)
    if len(_FIELDS) > FIELD_CACHE_SIZE:
        _FIELDS.popitem(last=False)
    return field


class GeodesicField:
    """Shortest-way distance [m] from any point of the field to the layout's goal.

    Args:
        layout: field, obstacles and goal.
        inflation_m: clearance a cell centre needs from obstacles and walls to count as free [m].
        cell_m: grid spacing [m].
    """

    def __init__(self, layout: Layout, inflation_m: float, cell_m: float = 0.05):
        self.cell = cell_m
        nx, ny = int(math.ceil(layout.width / cell_m)) + 1, int(math.ceil(layout.height / cell_m)) + 1
        if nx * ny > MAX_CELLS:
            raise ValueError(f"reward.geodesic_cell_m: {cell_m:g} m on a {layout.width:g} x {layout.height:g} m field "
                             f"makes {nx * ny:,} grid cells, more than {MAX_CELLS:,}; use a coarser cell")
        xs, ys = np.arange(nx) * cell_m, np.arange(ny) * cell_m
        grid_x, grid_y = np.meshgrid(xs, ys, indexing="ij")
        free = (grid_x >= inflation_m) & (grid_x <= layout.width - inflation_m) & (grid_y >= inflation_m) & (grid_y <= layout.height - inflation_m)
        points = shapely.points(grid_x, grid_y)
        for obstacle in layout.obstacles:
            core, radius = core_and_radius(obstacle)
            reach = radius + inflation_m
            # Only the grid points inside the obstacle's bounding box grown by `reach` can be that near.
            minx, miny, maxx, maxy = core.bounds
            i0, j0 = max(0, math.floor((minx - reach) / cell_m)), max(0, math.floor((miny - reach) / cell_m))
            i1, j1 = min(nx, math.ceil((maxx + reach) / cell_m) + 1), min(ny, math.ceil((maxy + reach) / cell_m) + 1)
            if i0 < i1 and j0 < j1:
                shapely.prepare(core)
                free[i0:i1, j0:j1] &= ~shapely.dwithin(core, points[i0:i1, j0:j1], reach)
        index = np.full((nx, ny), -1, dtype=np.int64)
        index[free] = np.arange(int(free.sum()))
        rows, cols, weights = [], [], []
        for dx, dy, length in _NEIGHBOURS:  # dx >= 0: each undirected edge once
            a = index[0:nx - dx, max(0, -dy):ny - max(0, dy)]
            b = index[dx:nx, max(0, dy):ny - max(0, -dy)]
            both = (a >= 0) & (b >= 0)
            rows.append(a[both])
            cols.append(b[both])
            weights.append(np.full(int(both.sum()), length * cell_m))
        count = int(free.sum())
        graph = coo_matrix((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))), shape=(count, count)).tocsr()
        goal_cell = self._nearest_free(free, layout.goal, cell_m)
        goal_offset = math.hypot(layout.goal[0] - goal_cell[0] * cell_m, layout.goal[1] - goal_cell[1] * cell_m)
        distances = dijkstra(graph, directed=False, indices=int(index[goal_cell])) + goal_offset
        field = np.full((nx, ny), np.inf)
        field[free] = distances
        # Blocked or unreachable cells: the nearest reachable cell's value plus the way to it. ndimage is imported
        # here: only the geodesic reward needs it, and every env import paid 0.1 s for it (the benchmark's too).
        from scipy import ndimage

        reachable = np.isfinite(field)
        gap, (near_i, near_j) = ndimage.distance_transform_edt(~reachable, return_indices=True)
        self.values = np.where(reachable, field, field[near_i, near_j] + gap * cell_m)
        self.shape = (nx, ny)

    @staticmethod
    def _nearest_free(free: np.ndarray, point, cell_m: float) -> tuple[int, int]:
        cells = np.argwhere(free)
        if not len(cells):
            raise ValueError("geodesic field: no free cell in the field")
        target = np.asarray(point, dtype=float) / cell_m
        return tuple(int(v) for v in cells[np.argmin(((cells - target) ** 2).sum(axis=1))])

    def distance(self, x: float, y: float) -> float:
        """Geodesic distance [m] from (x, y) to the goal (bilinear between grid points)."""
        fx, fy = _grid_position(x, y, self.cell, self.shape[0], self.shape[1])
        i, j = int(fx), int(fy)
        v = self.values
        return float(_bilinear(v[i, j], v[i + 1, j], v[i, j + 1], v[i + 1, j + 1], fx - i, fy - j))


class GeodesicBatch:
    """The geodesic fields of the N robots of a vector env, padded into one (N, nx, ny) array so that one
    step reads every robot's distance at once; each value equals `GeodesicField.distance`'s, bit for bit
    (the same operations in the same order, elementwise).

    The padding is the largest field seen (a 5 x 5 m field at the default 10 cm: 51 x 51, 21 kB a robot).
    """

    def __init__(self, count: int):
        self.values = np.zeros((count, 2, 2))
        self.cell = np.ones(count)
        self.shape = np.full((count, 2), 2)

    def set(self, n: int, field: GeodesicField) -> None:
        """Robot n reads `field` from now on."""
        nx, ny = field.shape
        if nx > self.values.shape[1] or ny > self.values.shape[2]:
            grown = np.zeros((len(self.values), max(nx, self.values.shape[1]), max(ny, self.values.shape[2])))
            grown[:, :self.values.shape[1], :self.values.shape[2]] = self.values
            self.values = grown
        self.values[n, :nx, :ny] = field.values
        self.cell[n], self.shape[n] = field.cell, (nx, ny)

    def distance(self, index: np.ndarray, xy: np.ndarray) -> np.ndarray:
        """(M,) geodesic distances [m] of robots `index` (M,) at positions `xy` (M, 2)."""
        fx, fy = _grid_position(xy[:, 0], xy[:, 1], self.cell[index], self.shape[index, 0], self.shape[index, 1])
        i, j = fx.astype(np.int64), fy.astype(np.int64)  # fx, fy >= 0: truncation is int()'s floor
        v = self.values
        return _bilinear(v[index, i, j], v[index, i + 1, j], v[index, i, j + 1], v[index, i + 1, j + 1], fx - i, fy - j)


def _grid_position(x, y, cell, nx, ny):
    """Grid coordinates of (x, y), clamped inside the grid (floats or arrays)."""
    return np.minimum(np.maximum(x / cell, 0.0), nx - 1.000001), np.minimum(np.maximum(y / cell, 0.0), ny - 1.000001)


def _bilinear(v00, v10, v01, v11, tx, ty):
    return (v00 * (1 - tx) + v10 * tx) * (1 - ty) + (v01 * (1 - tx) + v11 * tx) * ty
