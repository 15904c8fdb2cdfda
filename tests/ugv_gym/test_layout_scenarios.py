"""Layout validation (every bad-layout case names its field) and the paper / random scenarios."""

import json
import math

import gymnasium as gym
import numpy as np
import pytest
import shapely
from env_helpers import empty_layout

from ugv_gym.geometry import CircleBody, RobotBody
from ugv_gym.layout import Layout, LayoutError, load_layout
from ugv_gym.scenarios import (RandomFieldConfig, ScenarioError, paper_layout, paper_random_layout, random_layout,
                               route_exists, seeded_random_layout)

CIRCLE = {"type": "circle", "center": [2.0, 1.5], "radius": 0.3}


def with_obstacle(obstacle):
    return empty_layout(obstacles=[CIRCLE, obstacle])


BAD_LAYOUTS = [
    ({**empty_layout(), "feild": {}}, r"feild: unknown key \(did you mean 'field'\?\)"),
    (with_obstacle({"type": "circel", "center": [1, 1], "radius": 0.2}), r"obstacles\[1\]\.type: unknown type 'circel' \(did you mean 'circle'\?\)"),
    (with_obstacle({"type": "circle", "center": [3, 3], "raduis": 0.2}), r"obstacles\[1\]\.raduis: unknown key \(did you mean 'radius'\?\)"),
    (with_obstacle({"type": "circle", "center": [3, 3]}), r"obstacles\[1\]\.radius: missing"),
    (with_obstacle({"center": [3, 3], "radius": 0.2}), r"obstacles\[1\]\.type: missing"),
    ({k: v for k, v in empty_layout().items() if k != "goal"}, r"goal: missing"),
    (with_obstacle({"type": "circle", "center": [3, 3], "radius": float("nan")}), r"obstacles\[1\]\.radius: must be finite"),
    (with_obstacle({"type": "circle", "center": [3, 3], "radius": 0.0}), r"obstacles\[1\]\.radius: must be in \[0.001, 200\] m, got 0.0"),
    (with_obstacle({"type": "rectangle", "center": [3, 3], "size": [0.4, -0.1]}), r"obstacles\[1\]\.size\[1\]: must be in \[0.001, 200\] m, got -0.1"),
    (with_obstacle({"type": "rectangle", "center": [3, "x"], "size": [0.4, 0.1]}), r"obstacles\[1\]\.center\[1\]: expected a number"),
    ({**empty_layout(), "field": {"width": -5.0, "height": 5.0}}, r"field\.width: must be in \[0.3, 100\] m, got -5.0"),
    (with_obstacle({"type": "polygon", "vertices": [[3, 3], [3.5, 3]]}), r"obstacles\[1\]\.vertices: a polygon needs at least 3 vertices"),
    (with_obstacle({"type": "polygon", "vertices": [[3, 3], [4, 4], [4, 3], [3, 4]]}), r"obstacles\[1\]\.vertices: polygon is self-intersecting"),
    (with_obstacle({"type": "polygon", "vertices": [[3, 3], [4, 3], [3.5, 3.2], [4, 4], [3, 4]]}), r"obstacles\[1\]\.vertices: polygon is not convex"),
    (empty_layout(start=(-1.0, 1.0, 0.0)), r"start: the body at \(-1\.0, 1\.0\) does not fit inside"),
    (empty_layout(goal=(6.0, 1.0)), r"goal: \(6\.0, 1\.0\) is outside the 5\.0 x 5\.0 m field"),
    (empty_layout(start=(2.0, 1.2, 0.0), obstacles=[CIRCLE]), r"start: the body at \(2\.0, 1\.2\) overlaps obstacles\[0\]"),
    (empty_layout(goal=(2.0, 1.5), obstacles=[CIRCLE]), r"goal: \(2\.0, 1\.5\) lies inside obstacles\[0\]"),
    ({**empty_layout(), "obstacles": {"type": "circle"}}, r"obstacles: expected a list"),
]


@pytest.mark.parametrize("data, message", BAD_LAYOUTS, ids=[m.split(":")[0].replace("\\", "") for _, m in BAD_LAYOUTS])
def test_bad_layout_raises_value_error_naming_the_field(data, message):
    with pytest.raises(ValueError, match=message):
        Layout.from_dict(data)


def test_impossible_layout_is_rejected_by_the_env():
    # A wall across the whole field separates start and goal.
    wall = {"type": "rectangle", "center": [2.5, 2.5], "size": [0.1, 5.0]}
    env = gym.make("UGVAvoid-v0").unwrapped
    with pytest.raises(LayoutError, match="impossible scenario"):
        env.reset(options={"layout": empty_layout(obstacles=[wall])})
    # A gap narrower than the body (0.26 m) is impossible as well; a wider one is not.
    for gap, possible in ((0.2, False), (0.3, True)):
        half = (5.0 - gap) / 4
        walls = [{"type": "rectangle", "center": [2.5, half], "size": [0.1, 2 * half]},
                 {"type": "rectangle", "center": [2.5, 5.0 - half], "size": [0.1, 2 * half]}]
        if possible:
            env.reset(options={"layout": empty_layout(obstacles=walls)})
        else:
            with pytest.raises(LayoutError, match="impossible scenario"):
                env.reset(options={"layout": empty_layout(obstacles=walls)})


def test_unparseable_and_unreadable_files_name_the_file(tmp_path):
    broken = tmp_path / "broken.yaml"
    broken.write_text("field: {width: 5.0, height: [\n")
    with pytest.raises(LayoutError, match=r"broken.yaml: not valid YAML \(expected the node content, but found '<stream end>' at line 2, column 1\)"):
        load_layout(broken)
    bad_json = tmp_path / "bad.json"
    bad_json.write_text("{not json")
    with pytest.raises(LayoutError, match="bad.json: not valid JSON"):
        load_layout(bad_json)
    with pytest.raises(LayoutError, match="missing.yaml: cannot read layout file"):
        load_layout(tmp_path / "missing.yaml")
    with pytest.raises(LayoutError, match="must end in .yaml"):
        load_layout(tmp_path / "layout.txt")
    wrong_field = tmp_path / "wrong.yaml"
    wrong_field.write_text("field: {width: 5.0, height: 5.0}\nstart: {x: 0.4, y: 0.4}\ngoal: {x: 4.6, y: 4.6}\nobstacles:\n  - {type: square}\n")
    with pytest.raises(LayoutError, match=r"wrong.yaml: obstacles\[0\]\.type: unknown type 'square'"):
        load_layout(wrong_field)


def test_json_layout_and_issue_example_load(tmp_path):
    example = {
        "field": {"width": 5.0, "height": 5.0},
        "start": {"x": 0.4, "y": 0.4, "heading_deg": 45},
        "goal": {"x": 4.6, "y": 4.6},
        "obstacles": [
            {"type": "circle", "center": [2.0, 1.5], "radius": 0.3},
            {"type": "rectangle", "center": [3.2, 3.0], "size": [0.8, 0.4], "angle_deg": 30},
            {"type": "polygon", "vertices": [[1.0, 3.0], [1.6, 3.2], [1.2, 3.8]]},
        ],
    }
    path = tmp_path / "example.json"
    path.write_text(json.dumps(example))
    layout = load_layout(path)
    assert layout.name == "example" and len(layout.obstacles) == 3
    assert shapely.Polygon(layout.obstacles[2].vertices).exterior.is_ccw  # stored counter-clockwise


def test_paper_field_has_nine_obstacles_of_different_shapes_and_a_blocked_diagonal():
    layout = paper_layout()
    assert len(layout.obstacles) == 9
    assert {o.kind for o in layout.obstacles} == {"circle", "rectangle", "polygon"}
    assert layout.start.x < 1 and layout.start.y < 1 and layout.goal[0] > 4 and layout.goal[1] > 4
    diagonal = shapely.LineString([(layout.start.x, layout.start.y), layout.goal])
    assert any(diagonal.intersects(g) for g in layout.obstacle_geometries())
    assert route_exists(layout, RobotBody().circumradius_m + 0.10)


def test_random_fields_are_seeded_and_feasible():
    body = RobotBody()
    config = RandomFieldConfig()
    layouts = [random_layout(np.random.default_rng(seed), config, body) for seed in range(30)]
    again = [random_layout(np.random.default_rng(seed), config, body) for seed in range(30)]
    assert layouts == again
    assert len(set(map(repr, layouts))) == 30
    for layout in layouts:
        assert len(layout.obstacles) == config.n_obstacles
        geometries = layout.obstacle_geometries()
        start_body = shapely.Polygon(body.corners(layout.start.x, layout.start.y, math.radians(layout.start.heading_deg)))
        assert not any(g.intersects(start_body) for g in geometries)
        assert not any(g.contains(shapely.Point(layout.goal)) for g in geometries)
        assert route_exists(layout, body.circumradius_m + config.route_margin_m)
        for i, a in enumerate(geometries):  # no two obstacles overlap
            assert not any(a.intersects(b) for b in geometries[i + 1:])


def test_a_cached_field_continues_its_generator_bit_for_bit():
    from gymnasium.utils import seeding

    body, config = RobotBody(), RandomFieldConfig()
    for seed in (3, 1_000_000):
        rng, _ = seeding.np_random(seed)
        drawn = random_layout(rng, config, body)
        expected = rng.standard_normal(5)
        for _ in range(2):  # drawn, then from the cache
            layout, state = seeded_random_layout(seed, config, body)
            fresh, _ = seeding.np_random(seed)
            fresh.bit_generator.state = state
            assert layout == drawn
            assert np.array_equal(fresh.standard_normal(5), expected)
    # The env's rollout with the cache equals one that draws the field itself.
    env = gym.make("UGVAvoid-v0", scenario="random").unwrapped
    env.reset(seed=11)
    cached = [env.step(np.array([0.3], dtype=np.float32))[0] for _ in range(3)]
    env._np_random, _ = seeding.np_random(11)
    env.reset()  # not seeded by reset: the field is drawn from the generator, not taken from the cache
    assert env.layout == seeded_random_layout(11, env.config.random_field, env.body)[0]
    drawn = [env.step(np.array([0.3], dtype=np.float32))[0] for _ in range(3)]
    assert np.array_equal(np.array(cached), np.array(drawn))


def test_random_field_options_are_honoured():
    env = gym.make("UGVAvoid-v0", scenario="random", random_field={
        "n_obstacles": 4, "width_m": 3.0, "height_m": 4.0, "shape_mix": {"circle": 1.0, "rectangle": 0.0, "polygon": 0.0},
        "size_range_m": [0.2, 0.3]}).unwrapped
    env.reset(seed=1)
    assert (env.layout.width, env.layout.height) == (3.0, 4.0)
    assert len(env.layout.obstacles) == 4 and all(o.kind == "circle" for o in env.layout.obstacles)
    assert all(0.1 <= o.radius <= 0.15 for o in env.layout.obstacles)


def test_impossible_random_field_settings_raise_a_clear_error():
    env = gym.make("UGVAvoid-v0", scenario="random", random_field={"n_obstacles": 60, "size_range_m": [0.8, 0.9], "max_attempts": 3}).unwrapped
    with pytest.raises(ScenarioError, match="no feasible field in 3 attempts with 60 obstacles"):
        env.reset(seed=0)


@pytest.mark.parametrize("override, message", [
    ({"shape_mix": {"cirlce": 1.0}}, r"shape_mix: unknown shape 'cirlce' \(did you mean 'circle'\?\)"),
    ({"size_range_m": [0.5, 0.2]}, r"size_range_m: max must be >= min"),
    ({"n_obstacles": -1}, r"n_obstacles: must be >= 0"),
    ({"obstacels": 3}, r"unknown config key 'random_field.obstacels'"),
])
def test_bad_random_field_config_names_the_key(override, message):
    with pytest.raises(ValueError, match=message):
        gym.make("UGVAvoid-v0", scenario="random", random_field=override)


@pytest.mark.parametrize("body", [RobotBody(), CircleBody()], ids=["rectangle", "circle"])
def test_paper_random_fields_are_the_papers_description_feasible_and_deterministic(body):
    config = RandomFieldConfig()
    paper = paper_layout(body)
    layouts = [paper_random_layout(np.random.default_rng(seed), config, body) for seed in range(25)]
    assert layouts == [paper_random_layout(np.random.default_rng(seed), config, body) for seed in range(25)]
    assert len(set(map(repr, layouts))) == 25
    for layout in layouts:
        assert layout.name == "paper-random"
        assert (layout.width, layout.height, layout.start, layout.goal) == (paper.width, paper.height, paper.start, paper.goal)
        assert sorted(o.kind for o in layout.obstacles) == ["circle"] * 3 + ["polygon"] * 3 + ["rectangle"] * 3
        assert route_exists(layout, body.circumradius_m + config.route_margin_m)
        geometries = layout.obstacle_geometries()
        field = shapely.box(0.0, 0.0, layout.width, layout.height)
        assert all(field.contains(g) for g in geometries)
        for i, a in enumerate(geometries):
            assert not any(a.intersects(b) for b in geometries[i + 1:])
        keepouts = shapely.points([(layout.start.x, layout.start.y), layout.goal]).tolist()
        assert all(g.distance(k) > config.keepout_m for g in geometries for k in keepouts)
    # The obstacles are spread over the field, not placed in one region.
    centres = np.array([shapely.centroid(g).coords[0] for layout in layouts for g in layout.obstacle_geometries()])
    assert centres.min(axis=0) == pytest.approx([0.3, 0.3], abs=0.4) and centres.max(axis=0) == pytest.approx([4.7, 4.7], abs=0.4)


def test_the_env_draws_a_paper_random_field_per_seed():
    env = gym.make("UGVAvoid-v0", scenario="paper-random").unwrapped
    _, info = env.reset(seed=7)
    first = env.layout
    env.reset(seed=8)
    assert env.layout != first and info["scenario"] == "paper-random"
    env.reset(seed=7)
    assert env.layout == first == paper_random_layout(np.random.default_rng(7), env.config.random_field, env.body)
    with pytest.raises(ValueError, match="scenario: expected one of .*did you mean 'paper-random'"):
        gym.make("UGVAvoid-v0", scenario="paper_random")
