"""The expert's route planner: safe routes on real geometry, exact lengths, replanning from any pose."""

import math

import numpy as np
import pytest
import shapely
from env_helpers import empty_layout
from extremitypathfinder import PolygonEnvironment

from ugv_gym.geometry import Circle, RobotBody, core_and_radius
from ugv_gym.layout import Layout, StartPose
from ugv_gym.planner import (
    DEFAULT_MARGIN_M,
    _Component,
    _free_components,
    Plan,
    PlanningError,
    RoutePlanner,
    body_straight_margin_m,
    inflate_obstacle,
    outer_free_space,
    shortest_path_length,
)
from ugv_gym.scenarios import RandomFieldConfig, paper_layout, random_layout

BODY = RobotBody()
RADIUS = BODY.circumradius_m
TOLERANCE = 1e-7  # [m] the planner's own cover tolerance


def route_clearance_m(layout: Layout, waypoints: np.ndarray) -> float:
    """Smallest distance [m] from the route (centre line) to any obstacle or wall, on exact geometry:
    a circle is its centre and radius, not a polygon (`core_and_radius`)."""
    route = shapely.LineString(waypoints)
    obstacle = min((shapely.distance(route, core) - radius for core, radius in map(core_and_radius, layout.obstacles)), default=math.inf)
    xs, ys = waypoints[:, 0], waypoints[:, 1]
    wall = min(xs.min(), ys.min(), layout.width - xs.max(), layout.height - ys.max())
    return min(obstacle, wall)


def random_fields(seeds):
    return [random_layout(np.random.default_rng(seed), RandomFieldConfig(), BODY) for seed in seeds]


def test_empty_field_route_is_the_straight_line():
    layout = Layout.from_dict(empty_layout(start=(0.6, 0.7, 0.0), goal=(4.2, 3.9)))
    plan = RoutePlanner(layout).plan()
    assert plan.length_m == pytest.approx(math.hypot(4.2 - 0.6, 3.9 - 0.7), abs=1e-12)
    np.testing.assert_allclose(plan.waypoints, [[0.6, 0.7], [4.2, 3.9]])
    assert plan.margin_m == DEFAULT_MARGIN_M and plan.free_start is None


@pytest.mark.parametrize("layout", [paper_layout(), *random_fields(range(4))], ids=lambda l: l.name)
def test_route_keeps_the_margin_from_every_obstacle_and_wall(layout):
    plan = RoutePlanner(layout).plan()
    assert plan.margin_m == DEFAULT_MARGIN_M  # these fields are feasible at the paper's boundary
    np.testing.assert_allclose(plan.waypoints[0], (layout.start.x, layout.start.y))
    np.testing.assert_allclose(plan.waypoints[-1], layout.goal)
    # Segment by segment, on exact circles: the body's turning circle keeps the margin everywhere.
    for a, b in zip(plan.waypoints[:-1], plan.waypoints[1:]):
        assert route_clearance_m(layout, np.array([a, b])) >= RADIUS + DEFAULT_MARGIN_M - TOLERANCE
    # The route bends around obstacles, so it is longer than the straight line, and shortest among the
    # routes shapely can check: it touches the inflated obstacles (no slack anywhere).
    assert plan.length_m > math.dist((layout.start.x, layout.start.y), layout.goal)
    assert route_clearance_m(layout, plan.waypoints) < RADIUS + DEFAULT_MARGIN_M + 0.02


@pytest.mark.parametrize("layout", [paper_layout(), *random_fields(range(4, 7))], ids=lambda l: l.name)
def test_visibility_graph_agrees_with_extremitypathfinder(layout):
    # Two independent searches on the same free space: shapely's predicate + Dijkstra, and the
    # extremity graph + A* of extremitypathfinder.
    default = RoutePlanner(layout).plan()
    reference = RoutePlanner(layout, search="extremitypathfinder").plan()
    assert (default.method, reference.method) == ("visibility-graph", "extremitypathfinder")
    assert default.length_m == pytest.approx(reference.length_m, abs=1e-9)


def test_failing_extremitypathfinder_falls_back_to_the_visibility_graph(monkeypatch):
    layout = paper_layout()
    expected = RoutePlanner(layout).plan()

    def broken(self, *args, **kwargs):
        raise IndexError("degenerate ring")

    monkeypatch.setattr(PolygonEnvironment, "find_shortest_path", broken)
    plan = RoutePlanner(layout, search="extremitypathfinder").plan()
    assert plan.method == "visibility-graph"
    assert plan.length_m == pytest.approx(expected.length_m, abs=1e-9)


def test_extremitypathfinder_is_an_optional_extra(monkeypatch):
    from ugv_common import optional

    monkeypatch.setattr(optional, "is_installed", lambda module: module != "extremitypathfinder")
    with pytest.raises(ImportError, match=r"search='extremitypathfinder' needs the extremitypathfinder package: "
                                          r"pip install 'ugv-avoid\[extremity\]'"):
        RoutePlanner(paper_layout(), search="extremitypathfinder")


REPLAN_STARTS = [(0.5, 0.5), (1.0, 2.0), (2.0, 3.3), (3.0, 2.5)]  # the last one lies inside the margin


def test_visibility_graph_is_built_once_and_a_replan_checks_only_the_new_edges(monkeypatch):
    checked = []
    original = _Component._visible
    monkeypatch.setattr(_Component, "_visible", lambda self, a, b: (checked.append(len(a)), original(self, a, b))[1])
    _free_components.cache_clear()  # the free space is shared by the planners of one layout in a process
    planner = RoutePlanner(paper_layout())
    per_plan = []
    for start in REPLAN_STARTS:
        before = sum(checked)
        plan = planner.plan(start)
        per_plan.append(sum(checked) - before)
        np.testing.assert_allclose(plan.waypoints[0], start)
    component = next(p for p in planner.free_space(DEFAULT_MARGIN_M) if p.covers(shapely.Point(REPLAN_STARTS[0])))
    vertices = len(component.exterior.coords) - 1 + sum(len(r.coords) - 1 for r in component.interiors)
    assert 2 * vertices + 2 < per_plan[0] < vertices * (vertices - 1) // 2  # the first plan: the tangent vertex pairs
    assert all(count <= 2 * vertices + 2 for count in per_plan[1:])  # a replan: start and goal edges only


def test_pruning_to_tangent_edges_gives_the_routes_of_the_full_visibility_graph(monkeypatch):
    """Only the edges tangent at their vertices are tested and kept; on random fields and the paper field,
    from their starts and from replan poses (inside the margin too), the routes equal, bit for bit, those of
    the graph of every visible vertex pair."""
    import ugv_gym.planner as planner_module

    rng = np.random.default_rng(7)
    layouts = [paper_layout(), *random_fields(range(40))]
    starts = [[None, *map(tuple, rng.uniform(0.2, [layout.width - 0.2, layout.height - 0.2], (4, 2)))] for layout in layouts]

    def routes() -> list:
        _free_components.cache_clear()
        out = []
        for layout, layout_starts in zip(layouts, starts):
            planner = RoutePlanner(layout, min_margin_m=body_straight_margin_m(BODY))
            for start in layout_starts:
                plan = planner.plan(start)
                out.append((plan.waypoints, plan.length_m, plan.margin_m))
        return out

    pruned = routes()
    monkeypatch.setattr(planner_module, "_tangent", lambda vertex, *_: np.ones(len(vertex), dtype=bool))
    full = routes()
    _free_components.cache_clear()
    for (waypoints, length, margin), (full_waypoints, full_length, full_margin) in zip(pruned, full, strict=True):
        np.testing.assert_array_equal(waypoints, full_waypoints)
        assert (length, margin) == (full_length, full_margin)
    assert sum(len(w) > 2 for w, _, _ in pruned) > len(pruned) // 2  # most routes bend around obstacles


def test_planners_of_one_layout_share_its_free_space_and_graph():
    """The SPL reference and the expert plan on the same field: the second planner reuses the first's graph."""
    first, second = RoutePlanner(paper_layout()), RoutePlanner(paper_layout(), min_margin_m=-0.05)
    first.plan()
    assert second._components_at(DEFAULT_MARGIN_M) is first._components_at(DEFAULT_MARGIN_M)
    np.testing.assert_array_equal(second.plan().waypoints, first.plan().waypoints)


def test_visibility_prefilter_gives_the_whole_segment_test():
    """Testing a few points of each segment first only skips segments that the whole test rejects too."""
    planner = RoutePlanner(paper_layout())
    component = planner._components_at(DEFAULT_MARGIN_M)[0]
    vertices = np.vstack(component.rings())
    i, j = np.triu_indices(len(vertices), 1)
    whole = shapely.covers(component.cover, shapely.linestrings(np.stack([vertices[i], vertices[j]], axis=1)))
    np.testing.assert_array_equal(component._visible(vertices[i], vertices[j]), whole)
    assert 0 < whole.sum() < len(whole)


def test_extremitypathfinder_graph_is_built_once_and_reused_for_replans(monkeypatch):
    stores = []
    original = PolygonEnvironment.store
    monkeypatch.setattr(PolygonEnvironment, "store", lambda self, *a, **k: (stores.append(1), original(self, *a, **k))[1])
    _free_components.cache_clear()
    planner = RoutePlanner(paper_layout(), search="extremitypathfinder")
    for start in REPLAN_STARTS:
        plan = planner.plan(start)
        assert plan.method == "extremitypathfinder"
        np.testing.assert_allclose(plan.waypoints[0], start)
    assert len(stores) == 1


def test_replanning_from_inside_the_margin_starts_at_the_nearest_free_point():
    layout = paper_layout()
    circle = layout.obstacles[0]  # centre (1.35, 1.45), radius 0.30
    planner = RoutePlanner(layout)
    for gap_m in (0.15, 0.02, -0.1):  # inside the margin, nearly touching, inside the obstacle itself
        pose = (circle.center[0] - circle.radius - gap_m, circle.center[1])
        plan = planner.plan(pose)
        assert plan.margin_m == DEFAULT_MARGIN_M  # it goes back to the full margin rather than lowering it
        np.testing.assert_allclose(plan.waypoints[0], pose)
        # The nearest free point lies straight away from the circle, on the inflated boundary.
        free_x, free_y = plan.free_start
        assert free_y == pytest.approx(circle.center[1], abs=1e-3)
        assert free_x == pytest.approx(circle.center[0] - circle.radius - RADIUS - DEFAULT_MARGIN_M, abs=0.01)
        assert route_clearance_m(layout, plan.waypoints[1:]) >= RADIUS + DEFAULT_MARGIN_M - TOLERANCE


def test_margin_is_lowered_when_the_only_gap_is_too_narrow():
    # Two circles leave a 0.50 m gap on the only way: the turning circle (0.382 m) passes with 0.059 m
    # on each side, so 0.10 and 0.08 fail and 0.04 is the first margin that works.
    gap_m = 0.50
    half = 2.5 - gap_m / 2
    layout = Layout(5.0, 5.0, StartPose(2.5, 0.6, 90.0), (2.5, 4.4),
                    (Circle((half / 2, 2.5), half / 2), Circle((5.0 - half / 2, 2.5), half / 2)), name="narrow")
    plan = RoutePlanner(layout).plan()
    assert plan.margin_m == pytest.approx(0.04)
    assert route_clearance_m(layout, plan.waypoints) >= RADIUS + 0.04 - TOLERANCE
    assert plan.length_m == pytest.approx(3.8, abs=1e-9)


def test_overlapping_obstacles_and_obstacles_merged_with_walls():
    # A chain of overlapping circles from the left wall, and one touching the right wall: the only way
    # is the free strip between them; start and goal are on either side.
    chain = tuple(Circle((x, 2.5), 0.35) for x in (0.3, 0.8, 1.3, 1.8, 2.3))
    layout = Layout(5.0, 5.0, StartPose(1.0, 0.8, 0.0), (1.0, 4.2), chain + (Circle((4.8, 2.5), 0.4),), name="merged")
    space = outer_free_space(layout, RADIUS + DEFAULT_MARGIN_M)
    assert space.geom_type == "Polygon" and len(space.interiors) == 0  # everything merged into the boundary
    plan = RoutePlanner(layout).plan()
    assert route_clearance_m(layout, plan.waypoints) >= RADIUS + DEFAULT_MARGIN_M - TOLERANCE
    assert plan.waypoints[:, 0].max() > 2.3 + 0.35 + RADIUS  # it went round the end of the chain


def test_impossible_layout_raises_a_clear_error():
    wall = tuple(Circle((x, 2.5), 0.3) for x in np.arange(0.25, 5.0, 0.5))  # a fence across the field
    layout = Layout(5.0, 5.0, StartPose(1.0, 1.0, 0.0), (4.0, 4.0), wall, name="fenced")
    with pytest.raises(PlanningError, match=r"fenced: no route from \(1.000, 1.000\) to the goal .* down to 0.000 m"):
        RoutePlanner(layout).plan()
    with pytest.raises(PlanningError, match="no route"):
        shortest_path_length(layout)


def test_pocket_behind_a_gap_only_the_body_fits_through_needs_the_straight_body_margin():
    # A pocket closed by a 0.30 m gap: wider than the body (0.26 m) but narrower than its turning circle.
    half = (5.0 - 0.30) / 2
    fence = (Circle((half / 2, 2.5), half / 2), Circle((5.0 - half / 2, 2.5), half / 2))
    layout = Layout(5.0, 5.0, StartPose(2.5, 4.4, -90.0), (2.5, 0.6), fence, name="pocket")
    with pytest.raises(PlanningError):
        RoutePlanner(layout).plan()
    plan = RoutePlanner(layout, min_margin_m=body_straight_margin_m(BODY)).plan()
    assert plan.margin_m == pytest.approx(BODY.width_m / 2 - RADIUS)
    assert route_clearance_m(layout, plan.waypoints) >= BODY.width_m / 2 - TOLERANCE


def test_shortest_path_length_for_spl():
    layout = paper_layout()
    length = shortest_path_length(layout)
    assert length == pytest.approx(RoutePlanner(layout).plan().length_m)
    # To the env's goal disc: the last leg is straight into the goal, so exactly the radius less.
    assert shortest_path_length(layout, goal_radius_m=0.2) == pytest.approx(length - 0.2, abs=1e-9)
    empty = Layout.from_dict(empty_layout(start=(1.0, 1.0, 0.0), goal=(4.0, 1.0)))
    assert shortest_path_length(empty, goal_radius_m=0.5) == pytest.approx(2.5, abs=1e-12)
    assert Plan(np.array([[0.0, 0.0], [0.1, 0.0]]), 0.1, 0.1, None, "x").length_to_goal_disc_m(0.3) == 0.0


def test_inflation_is_never_smaller_than_the_exact_rounded_shape():
    circle = Circle((1.0, 2.0), 0.3)
    inflated = inflate_obstacle(circle, 0.25, circle_segments=16)
    exact_radius = 0.55
    # Its edges touch the exact circle, its corners are 1 / cos(pi / 16) farther out.
    assert shapely.distance(shapely.Point(circle.center), inflated.exterior) == pytest.approx(exact_radius, abs=1e-12)
    corner_distances = np.linalg.norm(shapely.get_coordinates(inflated) - circle.center, axis=1)
    assert corner_distances.max() == pytest.approx(exact_radius / math.cos(math.pi / 16), abs=1e-12)
    triangle = paper_layout().obstacles[2]
    inflated = inflate_obstacle(triangle, 0.2)
    assert shapely.distance(triangle.to_shapely(), inflated.exterior) == pytest.approx(0.2, abs=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"margin_m": -0.1}, "margin_m: must be >= 0"), ({"margin_step_m": 0.0}, "margin_step_m: must be > 0"),
     ({"circle_segments": 2}, "circle_segments: must be an integer >= 3"),
     ({"min_margin_m": 0.05}, r"min_margin_m: must be in \[-0.19"), ({"search": "astar"}, "search: unknown value")],
)
def test_bad_planner_arguments_are_rejected(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RoutePlanner(paper_layout(), **kwargs)


def test_non_finite_start_is_rejected():
    with pytest.raises(ValueError, match="start_xy: must be finite"):
        RoutePlanner(paper_layout()).plan((math.nan, 1.0))


def test_the_free_space_of_every_full_benchmark_field_is_kept_until_the_expert_plans_on_it(monkeypatch):
    """`ugv-benchmark --full` plans the SPL reference of all its fields (at the first controller's job) before
    the expert's job plans on the same ones: the first field's graph is still the one built for it then."""
    from ugv_avoid.benchmark.plan import FULL_RANDOM_FIELDS

    builds = []
    original = _Component._visible
    monkeypatch.setattr(_Component, "_visible", lambda self, a, b: (builds.append(len(a)), original(self, a, b))[1])
    _free_components.cache_clear()
    fields = [Layout.from_dict(empty_layout(goal=(4.0 + k / 1000, 4.5))) for k in range(FULL_RANDOM_FIELDS + 5)]
    references = [shortest_path_length(layout) for layout in fields]
    before = len(builds)
    expert = RoutePlanner(fields[0], min_margin_m=body_straight_margin_m(BODY))
    assert expert.plan().length_m == RoutePlanner(fields[0]).plan().length_m
    assert references[0] == shortest_path_length(fields[0])
    assert len(builds) - before == 3  # the three queries' start and goal edges, no graph rebuilt
