"""Scenarios: the paper's nine-obstacle field, seeded random fields, and the route-feasibility check.

Three kinds of field besides layout files:

- `paper`: one fixed field drawn by hand to the paper's description (section 4: "nine obstacles of
  different shapes randomly distributed in the field", start lower left, goal upper right); the paper
  gives no coordinates.
- `paper-random`: that description drawn at random, a new field per seed: the paper field's size, start
  pose and goal, and nine obstacles, three circles, three rectangles and three convex polygons, placed
  uniformly at random (sizes as `random_field` says).
- `random`: the training and benchmark fields: start and goal jittered around the corners, the start
  heading jittered around the goal direction, and each obstacle's shape drawn from `shape_mix`.

A random field is kept only when a disc of the body's circumradius plus a margin can travel from the start
to the goal: the robot turns in place, so anywhere it may need to turn it sweeps that disc. With shapely this
is exact topology rather than a search: inflate every obstacle (and shrink the field) by the radius and ask
whether start and goal lie in the same connected piece of what is left. Layout files are only rejected when
certainly impossible (no gap as wide as the body connects start and goal).
"""

from __future__ import annotations

import copy
import functools
import math
import os
from collections import OrderedDict
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import shapely

from ugv_common.config import ConfigError, check_count, check_range, shown, suggest
from ugv_common.resources import config_path
from ugv_gym.geometry import Body, Circle, ConvexPolygon, Obstacle, Rectangle, core_and_radius
from ugv_gym.layout import LIMITS as LAYOUT_LIMITS
from ugv_gym.layout import Layout, LayoutError, StartPose, load_layout

PAPER_LAYOUT_PATH = config_path("layouts", "paper.yaml")
SHAPES = ("circle", "rectangle", "polygon")
# Coarse circle polygons are enough for the feasibility test: their chord error (< 3 mm at 0.6 m) is far
# below the route margin.
_FEASIBILITY_QUAD_SEGMENTS = 8
# Draws per obstacle of a paper-random field before the whole field is drawn again.
_PLACEMENT_TRIES = 50


class ScenarioError(ValueError):
    """A scenario cannot be built (e.g. the random-field settings leave no feasible field)."""


@dataclass(frozen=True)
class RandomFieldConfig:
    """Settings of `scenario="random"` (all lengths in metres, angles in degrees).

    Attributes:
        width_m, height_m: field size.
        n_obstacles: number of obstacles.
        size_range_m: (min, max) characteristic obstacle size: a circle's diameter, a rectangle's long side,
            a polygon's circumscribed diameter.
        shape_mix: relative weight of each obstacle shape (circle, rectangle, polygon).
        polygon_vertices: (min, max) vertex count of random convex polygons.
        start_margin_m: distance of the nominal start and goal from their corners along x and y.
        start_jitter_m: uniform jitter of start and goal around the nominal points, per axis.
        heading_jitter_deg: start heading = direction to the goal +/- this, uniform.
        keepout_m: free radius around the start and the goal centre that no obstacle may enter.
        min_gap_m: obstacles must be farther apart than this (0: they may not touch or overlap).
        route_margin_m: clearance a route must keep beyond the body's circumradius for a field to count
            as feasible (the expert planner uses the same margin).
        max_attempts: fields drawn before giving up with a ScenarioError.
    """

    width_m: float = 5.0
    height_m: float = 5.0
    n_obstacles: int = 9
    size_range_m: tuple[float, float] = (0.3, 0.9)
    shape_mix: dict[str, float] = field(default_factory=lambda: {"circle": 1.0, "rectangle": 1.0, "polygon": 1.0})
    polygon_vertices: tuple[int, int] = (3, 6)
    start_margin_m: float = 0.5
    start_jitter_m: float = 0.15
    heading_jitter_deg: float = 45.0
    keepout_m: float = 0.45
    min_gap_m: float = 0.0
    route_margin_m: float = 0.10
    max_attempts: int = 200

    def __post_init__(self) -> None:
        for name in ("width_m", "height_m"):
            check_range(f"random_field.{name}", getattr(self, name), *LAYOUT_LIMITS["field"])
        check_count("random_field.n_obstacles", self.n_obstacles, 0, 1000)
        low, high = self.size_range_m
        for index, size in enumerate(self.size_range_m):
            check_range(f"random_field.size_range_m[{index}]", size, 0.01, 50.0)
        if high < low:
            raise ConfigError(f"random_field.size_range_m: max must be >= min, got {list(self.size_range_m)}")
        for name, weight in self.shape_mix.items():
            if name not in SHAPES:
                hint = suggest(name, SHAPES) if isinstance(name, str) else ""
                raise ConfigError(f"random_field.shape_mix: unknown shape {shown(name)}{hint}; choose from {list(SHAPES)}")
            check_range(f"random_field.shape_mix.{name}", weight, 0.0, 1e6)
        if sum(self.shape_mix.values()) <= 0:
            raise ConfigError(f"random_field.shape_mix: weights must not all be zero, got {self.shape_mix}")
        for index, count in enumerate(self.polygon_vertices):
            check_count(f"random_field.polygon_vertices[{index}]", count, 3, 64)
        if self.polygon_vertices[0] > self.polygon_vertices[1]:
            raise ConfigError(f"random_field.polygon_vertices: need 3 <= min <= max, got {list(self.polygon_vertices)}")
        for name in ("start_margin_m", "start_jitter_m", "keepout_m", "min_gap_m", "route_margin_m"):
            check_range(f"random_field.{name}", getattr(self, name), 0.0, 100.0)
        check_range("random_field.heading_jitter_deg", self.heading_jitter_deg, 0.0, 180.0)
        check_count("random_field.max_attempts", self.max_attempts, 1, 100_000)


def free_space(layout: Layout, inflation_m: float) -> shapely.Geometry:
    """The set of centre positions where a disc of radius `inflation_m` touches nothing [m]."""
    inner = shapely.box(inflation_m, inflation_m, layout.width - inflation_m, layout.height - inflation_m)
    if not layout.obstacles:
        return inner
    cores, radii = zip(*(core_and_radius(o) for o in layout.obstacles))
    inflated = shapely.buffer(np.array(cores), np.array(radii) + inflation_m, quad_segs=_FEASIBILITY_QUAD_SEGMENTS)
    return inner.difference(shapely.union_all(inflated))


def route_exists(layout: Layout, inflation_m: float) -> bool:
    """True when a disc of radius `inflation_m` can travel from the layout's start to its goal."""
    space = free_space(layout, inflation_m)
    start, goal = shapely.Point(layout.start.x, layout.start.y), shapely.Point(layout.goal)
    for piece in getattr(space, "geoms", [space]):
        if piece.contains(start):
            return bool(piece.contains(goal))
    return False


def check_route(layout: Layout, body: Body, source: str = "layout") -> None:
    """Raise LayoutError when the layout is certainly impossible: not even a disc of half the body's width
    (what the body needs to drive straight through a gap) connects start and goal.

    This is a necessary condition only, so no drivable layout is rejected; random fields are held to the
    sufficient one (the turning circle plus a margin, see `random_layout`).
    """
    half_width = min(body.length_m, body.width_m) / 2.0
    if not route_exists(layout, half_width):
        raise LayoutError(
            f"{source}: impossible scenario: no gap of the body's width ({2 * half_width:.2f} m) connects the start "
            f"({layout.start.x}, {layout.start.y}) to the goal ({layout.goal[0]}, {layout.goal[1]})"
        )


@functools.lru_cache(maxsize=8)
def paper_layout(body: Body | None = None) -> Layout:
    """The fixed nine-obstacle field in the spirit of the paper's Figs. 7-8 (start lower-left, goal upper-right).

    Read once per body (layouts are immutable): paper-random fields take its size, start and goal on every reset.
    """
    layout = load_layout(PAPER_LAYOUT_PATH, body=body)
    return Layout(layout.width, layout.height, layout.start, layout.goal, layout.obstacles, name="paper")


def random_layout(rng: np.random.Generator, config: RandomFieldConfig, body: Body) -> Layout:
    """Draw a feasible random field.

    Obstacles are placed one at a time (rejected when they overlap another obstacle, leave the field or
    enter the start/goal keep-out discs); a finished field is kept only if a route for the body's turning
    circle plus `route_margin_m` exists, else a whole new field is drawn.

    Raises:
        ScenarioError: no feasible field within `config.max_attempts` fields.
    """
    w, h = config.width_m, config.height_m
    shapes = [s for s in SHAPES if config.shape_mix.get(s, 0.0) > 0]
    cumulative = np.cumsum([config.shape_mix[s] for s in shapes])
    cumulative /= cumulative[-1]
    inflation = body.circumradius_m + config.route_margin_m
    for _ in range(config.max_attempts):
        start_xy = np.array([config.start_margin_m, config.start_margin_m]) + rng.uniform(-config.start_jitter_m, config.start_jitter_m, 2)
        goal_xy = np.array([w - config.start_margin_m, h - config.start_margin_m]) + rng.uniform(-config.start_jitter_m, config.start_jitter_m, 2)
        direction = math.degrees(math.atan2(goal_xy[1] - start_xy[1], goal_xy[0] - start_xy[0]))
        heading = direction + rng.uniform(-config.heading_jitter_deg, config.heading_jitter_deg)
        keepout_centers = shapely.points([start_xy, goal_xy])
        obstacles: list[Obstacle] = []
        placed_cores: list[shapely.Geometry] = []
        placed_radii: list[float] = []
        for _ in range(config.n_obstacles * 50):
            if len(obstacles) == config.n_obstacles:
                break
            obstacle = _random_obstacle(rng, shapes[int(np.searchsorted(cumulative, rng.random(), side="right"))], config)
            if _placeable(obstacle, config, keepout_centers, placed_cores, placed_radii):
                obstacles.append(obstacle)
        if len(obstacles) < config.n_obstacles:
            continue
        layout = Layout(w, h, StartPose(float(start_xy[0]), float(start_xy[1]), float(heading)),
                        (float(goal_xy[0]), float(goal_xy[1])), tuple(obstacles), name="random")
        if route_exists(layout, inflation):
            return layout
    raise ScenarioError(
        f"random_field: no feasible field in {config.max_attempts} attempts with {config.n_obstacles} obstacles of "
        f"size {list(config.size_range_m)} m on {w} x {h} m (route margin {config.route_margin_m} m); "
        "use fewer or smaller obstacles or a larger field"
    )


def paper_random_layout(rng: np.random.Generator, config: RandomFieldConfig, body: Body) -> Layout:
    """Draw a feasible field as the paper describes its simulation field, at random (`scenario="paper-random"`).

    The paper field's size, start pose and goal (start lower left, goal upper right, no jitter);
    `config.n_obstacles` obstacles (nine by default) whose shapes take turns: circle, rectangle, polygon, so
    nine are three of each, placed in a random order, each uniformly at random until it fits (the same
    tests as `random_layout`: inside the field, clear of the start/goal keep-out discs and of the other
    obstacles). Sizes, keep-out, gaps and the route margin come from `config`; its field size, start
    settings and `shape_mix` do not apply. A finished field is kept only if a route for the body's turning
    circle plus `route_margin_m` exists, exactly as for `random`.

    Raises:
        ScenarioError: no feasible field within `config.max_attempts` fields.
    """
    paper = paper_layout(body)
    config = replace(config, width_m=paper.width, height_m=paper.height)
    keepout_centers = shapely.points([(paper.start.x, paper.start.y), paper.goal])
    inflation = body.circumradius_m + config.route_margin_m
    shapes = [SHAPES[i % len(SHAPES)] for i in range(config.n_obstacles)]
    for _ in range(config.max_attempts):
        obstacles: list[Obstacle] = []
        placed_cores: list[shapely.Geometry] = []
        placed_radii: list[float] = []
        for shape in rng.permutation(shapes):
            for _ in range(_PLACEMENT_TRIES):
                obstacle = _random_obstacle(rng, str(shape), config)
                if _placeable(obstacle, config, keepout_centers, placed_cores, placed_radii):
                    obstacles.append(obstacle)
                    break
            else:
                break  # this obstacle found no place: draw a whole new field
        if len(obstacles) < config.n_obstacles:
            continue
        layout = Layout(paper.width, paper.height, paper.start, paper.goal, tuple(obstacles), name="paper-random")
        if route_exists(layout, inflation):
            return layout
    raise ScenarioError(
        f"random_field: no feasible paper-random field in {config.max_attempts} attempts with {config.n_obstacles} "
        f"obstacles of size {list(config.size_range_m)} m (route margin {config.route_margin_m} m); use fewer or "
        "smaller obstacles"
    )


def _placeable(obstacle: Obstacle, config: RandomFieldConfig, keepout_centers: shapely.Geometry,
               placed_cores: list[shapely.Geometry], placed_radii: list[float]) -> bool:
    """True when `obstacle` lies inside the field, clear of the keep-out discs and of every placed obstacle,
    in which case its core and radius are appended to `placed_cores` / `placed_radii`."""
    core, radius = core_and_radius(obstacle)
    minx, miny, maxx, maxy = core.bounds
    if minx - radius < 0 or miny - radius < 0 or maxx + radius > config.width_m or maxy + radius > config.height_m:
        return False
    if shapely.distance(core, keepout_centers).min() <= radius + config.keepout_m:
        return False
    if placed_cores and np.any(shapely.distance(core, placed_cores) <= np.array(placed_radii) + radius + config.min_gap_m):
        return False
    placed_cores.append(core)
    placed_radii.append(radius)
    return True


# Seed -> (field, its generator's state after drawing it): the benchmark runs every controller on the same
# fields, and validation returns to the same fields at every evaluation; each one is drawn once per process.
_SEEDED_FIELDS: OrderedDict[tuple, tuple[Layout, dict]] = OrderedDict()
SEEDED_FIELD_CACHE_SIZE = 8192  # room for a pool of training fields (train-ppo's train_fields) beside the validation fields


def seeded_random_layout(seed: int, config: RandomFieldConfig, body: Body, scenario: str = "random") -> tuple[Layout, dict]:
    """The field that the drawn `scenario` ("random", "paper-random") draws from a generator freshly seeded with
    `seed` (Gymnasium's `seeding.np_random(seed)`, which every `reset(seed=...)` makes), and that generator's
    state after the draw.

    Setting a freshly seeded generator's `bit_generator.state` to the returned state continues its stream bit
    for bit as if it had drawn the field itself, so a cached field changes nothing downstream (the sensor
    noise). Fields are kept per process, for the last `SEEDED_FIELD_CACHE_SIZE` seeds (layouts are frozen).
    """
    from gymnasium.utils import seeding

    key = (int(seed), scenario, repr(config), repr(body))
    cached = _SEEDED_FIELDS.get(key)
    if cached is None:
        rng, _ = seeding.np_random(int(seed))
        cached = _SEEDED_FIELDS[key] = (DRAWN_SCENARIOS[scenario](rng, config, body), rng.bit_generator.state)
        if len(_SEEDED_FIELDS) > SEEDED_FIELD_CACHE_SIZE:
            _SEEDED_FIELDS.popitem(last=False)
    else:
        _SEEDED_FIELDS.move_to_end(key)
    return cached[0], copy.deepcopy(cached[1])


def _random_obstacle(rng: np.random.Generator, shape: str, config: RandomFieldConfig) -> Obstacle:
    size = float(rng.uniform(*config.size_range_m))
    # Centres keep the bounding circle inside the field, so few draws are rejected for leaving it.
    center = (float(rng.uniform(size / 2, config.width_m - size / 2)), float(rng.uniform(size / 2, config.height_m - size / 2)))
    if shape == "circle":
        return Circle(center, size / 2.0)
    if shape == "rectangle":
        width = size * float(rng.uniform(0.3, 1.0))
        return Rectangle(center, (size, width), float(rng.uniform(-90.0, 90.0)))
    # A convex polygon: vertices on a circle, evenly spaced with jitter, so no two nearly coincide.
    count = int(rng.integers(config.polygon_vertices[0], config.polygon_vertices[1] + 1))
    angles = (np.arange(count) + rng.uniform(-0.3, 0.3, count)) * (2 * math.pi / count) + rng.uniform(0.0, 2 * math.pi)
    radius = size / 2.0
    return ConvexPolygon(tuple((center[0] + radius * math.cos(a), center[1] + radius * math.sin(a)) for a in angles))


def resolve_layout(spec: str | Mapping, body: Body) -> Layout:
    """A fixed scenario: `"paper"`, a layout file path, or a layout mapping; checked for a feasible route."""
    if isinstance(spec, Mapping):
        layout = Layout.from_dict(spec, body=body)
        source = "layout"
    elif spec == "paper":
        return paper_layout(body)
    elif isinstance(spec, (str, os.PathLike)):
        layout = load_layout(spec, body=body)
        source = str(spec)
    else:
        raise LayoutError(f"layout: expected a layout mapping, a layout file path or 'paper', got {shown(spec)}")
    check_route(layout, body, source)
    return layout


#: Scenarios drawn afresh from the reset seed, and how; with "paper" the env's built-in scenario names.
DRAWN_SCENARIOS = {"random": random_layout, "paper-random": paper_random_layout}
BUILT_IN_SCENARIOS = ("paper", *DRAWN_SCENARIOS)


LAYOUT_SUFFIXES = (".yaml", ".yml", ".json")


def is_layout_path(text: str) -> bool:
    """Whether `text` names a layout file by its suffix (.yaml, .yml, .json)."""
    return text.lower().endswith(LAYOUT_SUFFIXES)


def layout_files(path: str | Path) -> list[Path]:
    """The layout files a path names: the file itself, or a folder's .yaml/.yml/.json files in name order.

    Raises:
        LayoutError: a missing path, or a folder that holds no layout file.
    """
    path = Path(path)
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.is_file() and is_layout_path(p.name))
        if not files:
            raise LayoutError(f"{path}: folder holds no layout files ({', '.join(LAYOUT_SUFFIXES)})")
        return files
    if not path.is_file():
        raise LayoutError(f"{path}: no such layout file or folder")
    return [path]


def fixed_layouts(scenario: str | Sequence[str], body: Body) -> list[Layout] | None:
    """The layouts of a fixed scenario, each read and checked once; None for a drawn one ("random",
    "paper-random").

    Args:
        scenario: a drawn scenario, "paper", a layout file, a folder of them, or a list of these (not drawn).
    """
    if isinstance(scenario, str):
        if scenario in DRAWN_SCENARIOS:
            return None
        scenario = [scenario]
    layouts = []
    for item in scenario:
        if item == "paper":
            layouts.append(paper_layout(body))
        else:
            layouts.extend(resolve_layout(str(path), body) for path in layout_files(item))
    return layouts
