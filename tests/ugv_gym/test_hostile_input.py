"""Hostile and odd input to the env's files and settings: every case is a one-line ValueError naming the file
and the field, quickly, with the value shown truncated; numbers parse as numbers and are bounded."""

import time

import gymnasium as gym
import numpy as np
import pytest
from env_helpers import empty_layout
from hostile import billion_laughs

from fnn_torch import FuzzyController
from ugv_common.config import MAX_YAML_DEPTH, ConfigError, apply_overrides, load_yaml, parse_yaml
from ugv_gym.layout import LayoutError, load_layout
from ugv_gym.scenarios import RandomFieldConfig

LAYOUT = "field: {width: 5.0, height: 5.0}\nstart: {x: 0.4, y: 0.4}\ngoal: {x: 4.6, y: 4.6}\n"


def write(tmp_path, text, name="layout.yaml"):
    path = tmp_path / name
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    return path


def test_nested_aliases_are_refused_before_they_expand(tmp_path):
    # A 378-byte layout whose aliases expand to 9^8 strings once took 36 s and 0.7 GB to build a 351 MB message.
    anchors = billion_laughs(8).replace("\n", ", ").replace(": &", ": &")
    path = write(tmp_path, LAYOUT + "name: {" + anchors.rstrip(", ") + "}\n")
    assert path.stat().st_size < 600
    started = time.perf_counter()
    with pytest.raises(LayoutError, match=r"layout.yaml: expands to more than 200,000 values \(nested aliases\?\)") as error:
        load_layout(path)
    assert time.perf_counter() - started < 5.0 and len(str(error.value)) < 200
    with pytest.raises(ConfigError, match="a recursive alias"):
        parse_yaml("a: &a [*a]", "config.yaml")


def test_deep_nesting_is_refused_without_recursion_errors(tmp_path):
    deep = "[" * 20_000 + "]" * 20_000
    with pytest.raises(LayoutError, match=f"nested more than {MAX_YAML_DEPTH} levels deep"):
        load_layout(write(tmp_path, LAYOUT + f"obstacles: {deep}\n"))
    with pytest.raises(LayoutError, match="deep.json: nested too deeply"):
        load_layout(write(tmp_path, deep, "deep.json"))


def test_numbers_in_exponent_form_are_numbers_and_are_bounded(tmp_path):
    layout = load_layout(write(tmp_path, LAYOUT.replace("y: 0.4}", "y: 0.4, heading_deg: 1e-300}")))
    assert layout.start.heading_deg == 1e-300
    with pytest.raises(LayoutError, match=r"field.width: must be in \[0.3, 100\] m, got 1e\+308"):
        load_layout(write(tmp_path, LAYOUT.replace("width: 5.0", "width: 1e308")))
    with pytest.raises(LayoutError, match=r"field.width: 1000000000000\.\.\.0+ is too large for a number"):
        load_layout(write(tmp_path, LAYOUT.replace("width: 5.0", "width: 1" + "0" * 400)))
    assert apply_overrides({}, ["learning_rate=1e-3", "n=1E5", "x=-2.5e-2", "word=1e"]) == {
        "learning_rate": 0.001, "n": 100000.0, "x": -0.025, "word": "1e"}


def test_polygon_vertex_errors_say_what_is_wrong(tmp_path):
    ring = "obstacles:\n  - {type: polygon, vertices: [[1, 1], [2, 1], [2, 2], [1, 1]]}\n"
    with pytest.raises(LayoutError, match=r"obstacles\[0\].vertices\[3\]: repeats vertex 0: list each vertex once"):
        load_layout(write(tmp_path, LAYOUT + ring))
    repeated = "obstacles:\n  - {type: polygon, vertices: [[1, 1], [2, 1], [2, 1], [2, 2]]}\n"
    with pytest.raises(LayoutError, match=r"obstacles\[0\].vertices\[2\]: repeats vertex 1 \(2, 1\)"):
        load_layout(write(tmp_path, LAYOUT + repeated))


def test_long_values_are_shown_truncated(tmp_path):
    with pytest.raises(LayoutError) as error:
        load_layout(write(tmp_path, LAYOUT + "name: [" + ", ".join(["123456789"] * 5000) + "]\n"))
    assert "name: expected a string, got [123456789, 123456789" in str(error.value) and len(str(error.value)) < 200


def test_files_that_are_not_utf8_are_named(tmp_path):
    with pytest.raises(LayoutError, match=r"bad.yaml: not UTF-8 text \(byte 0xff at offset 7\)"):
        load_layout(write(tmp_path, b"field: \xff\xfe", "bad.yaml"))
    with pytest.raises(ConfigError, match=r"env.yaml: not UTF-8 text"):
        load_yaml(write(tmp_path, b"speed_m_s: \xe9", "env.yaml"))
    assert load_yaml(write(tmp_path, "\ufeffspeed_m_s: 0.2\n", "bom.yaml")) == {"speed_m_s": 0.2}


def test_reset_options_of_the_wrong_type_are_value_errors():
    env = gym.make("UGVAvoid-v0").unwrapped
    with pytest.raises(ValueError, match=r"reset options: expected a mapping such as \{'layout': ...\}, got \[1, 2\]"):
        env.reset(options=[1, 2])
    with pytest.raises(ValueError, match="layout: expected a layout mapping, a layout file path or 'paper', got 5"):
        env.reset(options={"layout": 5})
    env.reset(seed=0, options={"layout": empty_layout()})  # and a good one still works


@pytest.mark.parametrize("settings, message", [
    ({"max_substep_displacement_m": 1e-9}, r"max_substep_displacement_m: must be in \[0.001, 0.1\]"),  # hung a step
    ({"speed_m_s": 5e-324}, r"speed_m_s: must be in \[0.001, 10.0\]"),  # NaN rewards
    ({"turn_rate_deg_s": 5e-324}, r"turn_rate_deg_s: must be in \[1.0, 3600.0\]"),  # divided by zero
    ({"reward": {"goal": 1e300}}, r"reward.goal: must be in \[-1000000.0, 1000000.0\]"),
    ({"samples_per_step": 10**6}, r"samples_per_step: must be in \[1, 100\]"),
    ({"sensor_models": {"ultrasonic": {"resolution_cm": 1e-300}}}, r"resolution_cm: must be 0 or in \[0.001, 100.0\]"),
    ({"sensor_models": {"ultrasonic": {"cone_rays": 10**9 + 1}}}, r"cone_rays: must be <= 99"),
    ({"adaptive_fusion": {"hold_steps": 10**12}}, r"hold_steps: must be <= 1,000,000"),
    ({"faults": {"dropout": {"start_step": 10**30}}}, r"faults.dropout.start_step: must be <= 1,000,000,000"),
    ({"reward": {"progress_metric": "geodesic", "geodesic_cell_m": 1e-5}}, r"geodesic_cell_m: must be in \[0.01, 1.0\]"),
    ({"random_field": {"n_obstacles": 10**9}}, r"random_field.n_obstacles: must be <= 1,000"),
])
def test_every_setting_is_bounded(settings, message):
    with pytest.raises(ValueError, match=message):
        gym.make("UGVAvoid-v0", **settings)


def test_the_geodesic_grid_is_capped_on_large_fields():
    env = gym.make("UGVAvoid-v0", scenario="random", random_field=RandomFieldConfig(width_m=100.0, height_m=100.0),
                   reward={"progress_metric": "geodesic", "geodesic_cell_m": 0.01}).unwrapped
    with pytest.raises(ValueError, match="geodesic_cell_m: 0.01 m on a 100 x 100 m field makes 100,020,001 grid cells"):
        env.reset(seed=0)


def test_the_fuzzy_controller_answers_an_empty_batch():
    action, state = FuzzyController.from_table2().predict(np.zeros((0, 6)))
    assert action.shape == (0, 1) and action.dtype == np.float32 and state is None
