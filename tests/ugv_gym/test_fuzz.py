"""Fuzzing layouts and env configs (hypothesis): whatever the input, the result is a clear one-line
ValueError or an env that resets and steps with finite observations and rewards, within a time bound.

The default run tries a few dozen derandomized examples per test (the same ones every run); the `slow`
variants try many more (`./run.sh test -m slow`).
"""

import contextlib
import math
import signal

import gymnasium as gym
import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ugv_common.config import to_dict
from ugv_gym.env_config import EnvConfig
from ugv_gym.layout import load_layout

SECONDS_PER_EXAMPLE = 30  # generous: the machine is shared; a hang is what this catches
FAST = settings(max_examples=25, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
THOROUGH = settings(FAST, max_examples=400)


class TookTooLong(Exception):
    """A generated input took longer than the time bound to be refused or built."""


@contextlib.contextmanager
def time_bound(seconds: float):
    """Fail (not hang) when the block runs longer than `seconds`."""
    def expire(signum, frame):
        raise TookTooLong(f"more than {seconds} s")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


# Numbers as hostile input brings them: tiny, huge, subnormal, negative, NaN, inf, 400-digit integers, text.
EDGES = [0, -0.0, 5e-324, 1e-300, 1e-9, 1e-3, 1e308, -1e308, 10**400, -(10**30), math.nan, math.inf, -math.inf]
numbers = st.one_of(st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True), st.integers(-(10**20), 10**20),
                    st.sampled_from(EDGES))
hostile = st.one_of(numbers, st.none(), st.booleans(), st.text(max_size=5), st.lists(numbers, max_size=3))


def with_mutations(base: st.SearchStrategy, paths: list[tuple]) -> st.SearchStrategy:
    """A sound document from `base` with up to three of its fields (`paths`) replaced by hostile values."""
    def apply(document, mutations):
        for path, replacement in mutations:
            target = document
            for part in path[:-1]:  # walk down while the document still has that shape
                if isinstance(target, dict) and isinstance(part, str):
                    target = target.setdefault(part, {})
                elif isinstance(target, list) and isinstance(part, int) and part < len(target):
                    target = target[part]
                else:
                    target = None
                    break
            last = path[-1]
            if isinstance(target, dict) and isinstance(last, str):
                target[last] = replacement
            elif isinstance(target, list) and isinstance(last, int) and last < len(target):
                target[last] = replacement
        return document

    return st.tuples(base, st.lists(st.tuples(st.sampled_from(paths), hostile), max_size=3)).map(lambda pair: apply(*pair))


point_in_field = st.tuples(st.floats(0.5, 4.5), st.floats(0.5, 4.5)).map(list)
obstacle = st.one_of(
    st.fixed_dictionaries({"type": st.just("circle"), "center": point_in_field, "radius": st.floats(0.01, 1.0)}),
    st.fixed_dictionaries({"type": st.just("rectangle"), "center": point_in_field,
                           "size": st.tuples(st.floats(0.01, 1.5), st.floats(0.01, 1.5)).map(list),
                           "angle_deg": st.floats(-360, 360)}),
    st.fixed_dictionaries({"type": st.just("polygon"), "vertices": st.lists(point_in_field, max_size=7)}),
)
sound_layouts = st.fixed_dictionaries(
    {"field": st.fixed_dictionaries({"width": st.floats(3.0, 8.0), "height": st.floats(3.0, 8.0)}),
     "start": st.fixed_dictionaries({"x": st.floats(0.25, 0.6), "y": st.floats(0.25, 0.6)},
                                    optional={"heading_deg": st.floats(-720, 720)}),
     "goal": st.fixed_dictionaries({"x": st.floats(1.0, 2.9), "y": st.floats(1.0, 2.9)})},
    optional={"obstacles": st.lists(obstacle, max_size=5), "name": st.text(max_size=8)})
LAYOUT_PATHS = [("field",), ("field", "width"), ("field", "height"), ("start", "x"), ("start", "y"), ("start", "heading_deg"),
                ("goal", "x"), ("goal", "y"), ("obstacles",), ("name",), ("colour",),
                *[("obstacles", i, key) for i in range(3) for key in ("type", "center", "radius", "size", "angle_deg", "vertices")],
                *[("obstacles", i, "vertices", j) for i in range(3) for j in range(3)],
                *[("obstacles", i, "center", j) for i in range(3) for j in range(2)]]
layouts = with_mutations(sound_layouts, LAYOUT_PATHS)


def near(default):
    """A setting near its default: a third to three times it."""
    if isinstance(default, bool):
        return st.booleans()
    if isinstance(default, int):
        return st.integers(max(0, default // 3), default * 3 + 1)
    low, high = sorted((default / 3, default * 3))
    return st.floats(low, high) if default else st.floats(-1.0, 1.0)


DEFAULTS = to_dict(EnvConfig())
ENV_KEYS = ["body_length_m", "body_width_m", "step_length_m", "max_turn_deg", "turn_rate_deg_s", "speed_m_s",
            "max_substep_displacement_m", "ideal_max_range_m", "samples_per_step", "goal_radius_m", "goal_heading_deg",
            "far_side_margin_m"]
NESTED = {"reward": ["progress", "goal", "collision", "step", "clearance", "clearance_threshold_m", "geodesic_cell_m"],
          "random_field": ["width_m", "height_m", "n_obstacles", "start_margin_m", "keepout_m", "max_attempts"],
          "adaptive_fusion": ["gate_sigma", "outlier_sigma", "stuck_samples", "hold_steps", "hold_variance_growth_cm2"],
          "sensor_models.ultrasonic": ["min_range_cm", "max_range_cm", "cone_rays", "noise_sd_cm", "resolution_cm"],
          "sensor_models.infrared": ["min_range_cm", "max_range_cm", "noise_sd_v", "adc_resolution_v", "curve_gain_v_cm"],
          "sensor_models.compass": ["noise_sd_deg", "bias_sd_deg"]}


def default_of(group: str, key: str):
    value = DEFAULTS
    for part in group.split("."):
        value = value[part]
    return value[key]


sound_configs = st.fixed_dictionaries({}, optional={
    **{key: near(DEFAULTS[key]) for key in ENV_KEYS},
    "reward": st.fixed_dictionaries({}, optional={k: near(default_of("reward", k)) for k in NESTED["reward"]}),
    "random_field": st.fixed_dictionaries({}, optional={k: near(default_of("random_field", k)) for k in NESTED["random_field"]}),
    "sensors": st.sampled_from(["realistic", "ideal"]),
    "scenario": st.sampled_from(["paper", "random"]),
})
CONFIG_PATHS = [(key,) for key in ENV_KEYS] + [(*group.split("."), key) for group, keys in NESTED.items() for key in keys] \
    + [("sensors",), ("scenario",), ("faults",), ("reward",), ("reward_metric",)]
configs = with_mutations(sound_configs, CONFIG_PATHS)


def assert_clear(error: ValueError) -> None:
    message = str(error)
    assert message and "\n" not in message and len(message) < 600, message


def assert_env_runs(env, options=None, steps=3) -> None:
    observation, info = env.reset(seed=0, options=options)
    for action in (-1.0, 0.3, 1.0)[:steps]:
        assert np.all(np.isfinite(observation)) and env.observation_space.contains(observation)
        observation, reward, terminated, truncated, info = env.step(np.array([action] * env.action_space.shape[0], np.float32))
        assert math.isfinite(reward)
        if terminated or truncated:
            break


def check_layout(data, tmp_path) -> None:
    with time_bound(SECONDS_PER_EXAMPLE):
        try:
            text = yaml.safe_dump(data)
        except (OverflowError, ValueError):  # not representable in YAML: nothing to test through a file
            text = None
        if text is not None:
            path = tmp_path / "fuzz.yaml"
            path.write_text(text)
            try:
                load_layout(path)
            except ValueError as error:
                assert_clear(error)
                assert str(error).startswith(str(path))
        env = gym.make("UGVAvoid-v0", sensors="ideal", max_episode_steps=5)
        try:
            assert_env_runs(env, options={"layout": data})
        except ValueError as error:
            assert_clear(error)
        finally:
            env.close()


def check_config(config) -> None:
    with time_bound(SECONDS_PER_EXAMPLE):
        try:
            env = gym.make("UGVAvoid-v0", max_episode_steps=5, **config)
        except ValueError as error:
            assert_clear(error)
            return
        try:
            assert_env_runs(env)
        except ValueError as error:  # e.g. an impossible random field or layout: said at reset
            assert_clear(error)
        finally:
            env.close()


@FAST
@given(data=layouts)
def test_fuzzed_layouts_give_a_clear_error_or_a_valid_env(data, tmp_path_factory):
    check_layout(data, tmp_path_factory.mktemp("fuzz"))


@FAST
@given(config=configs)
def test_fuzzed_env_configs_give_a_clear_error_or_a_valid_env(config):
    check_config(config)


@pytest.mark.slow
@THOROUGH
@given(data=layouts)
def test_fuzzed_layouts_thoroughly(data, tmp_path_factory):
    check_layout(data, tmp_path_factory.mktemp("fuzz"))


@pytest.mark.slow
@THOROUGH
@given(config=configs)
def test_fuzzed_env_configs_thoroughly(config):
    check_config(config)
