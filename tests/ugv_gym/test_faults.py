"""Fault injection: presets and validation, timing, every fault kind (finite output, weight to the healthy
sensor), no NaN in the observation, and determinism with faults on."""

import math

import gymnasium as gym
import numpy as np
import pytest
import yaml

from ugv_common.config import ConfigError
from ugv_gym.faults import FaultConfig, FaultInjector, fault_presets, resolve_faults
from ugv_gym.fusion import NO_ANSWER_CM
from ugv_gym.geometry import Rectangle, RobotBody
from ugv_gym.layout import Layout, StartPose
from ugv_gym.sensors import RealisticSensors, measure_in_world
from ugv_gym.validity import Windows, valid_readings
from ugv_gym.world import World

BODY = RobotBody(0.28, 0.26)
FRONT = 2
US, IR = 0, 1
WINDOWS = Windows(np.array([2.0, 10.0]), np.array([400.0, 80.0]), np.array([False, True]))


def wall_world(distance_cm: float) -> World:
    """The robot at (1, 3) facing a wall square on, `distance_cm` ahead of the front sensor."""
    hit_x = 1.0 + BODY.length_m / 2 + distance_cm / 100.0
    wall = Rectangle((hit_x + 0.05, 3.0), (3.0, 0.1), 90.0)
    return World(Layout(6.0, 6.0, StartPose(1.0, 3.0, 0.0), (5.5, 5.5), (wall,)), BODY)


def run(faults: dict, steps: int = 12, distance_cm: float = 40.0, seed: int = 0, **suite_kwargs) -> list:
    """The front group's details over `steps` standing-still control steps with the given faults."""
    suite = RealisticSensors(BODY, faults=resolve_faults(faults), **suite_kwargs)
    world = wall_world(distance_cm)
    rng = np.random.default_rng(seed)
    suite.reset([rng])
    return [measure_in_world(suite, world, world.pose, rng) for _ in range(steps)]


def front(measurement, key):
    return measurement.details[key][FRONT]


# -- presets and validation ---------------------------------------------------------------------------------
def test_presets_exist_and_load():
    assert {"none", "mild", "harsh", "ir_dead", "us_dead"} <= set(fault_presets())
    assert not resolve_faults("none").enabled and resolve_faults(None) == FaultConfig()
    for name in ("mild", "harsh", "ir_dead", "us_dead"):
        assert resolve_faults(name).enabled
    assert resolve_faults("ir_dead").dropout.sensors == "infrared" and resolve_faults("ir_dead").dropout.start_step == 0
    assert resolve_faults("harsh").spike.probability > resolve_faults("mild").spike.probability


def test_faults_accept_a_preset_a_mapping_a_path_and_a_config(tmp_path):
    path = tmp_path / "mine.yaml"
    path.write_text(yaml.safe_dump({"stuck": {"start_step": 3, "groups": [2]}}))
    assert resolve_faults(str(path)).stuck.groups == (2,)
    env = gym.make("UGVAvoid-v0", faults={"drift": {"start_step": 5, "rate_cm_per_step": -1.0}}).unwrapped
    assert env.config.faults.drift.rate_cm_per_step == -1.0
    assert gym.make("UGVAvoid-v0", faults="mild").unwrapped.sensors.faults.enabled
    assert gym.make("UGVAvoid-v0", faults=str(path)).unwrapped.sensors.faults.config.stuck.start_step == 3


@pytest.mark.parametrize("faults, message", [
    ("mlid", r"faults: unknown fault preset 'mlid' \(did you mean 'mild'\?\)"),
    ("missing.yaml", "faults: fault file 'missing.yaml' does not exist"),
    ({"dropuot": {}}, r"unknown config key 'faults.dropuot' \(did you mean 'faults.dropout'\?\)"),
    ({"spike": {"probability": 1.5}}, r"faults.spike.probability: must be in \[0.0, 1.0\]"),
    ({"stuck": {"groups": [0, 6]}}, "faults.stuck.groups: expected distinct sensor groups"),
    ({"drift": {"sensors": "bothh"}}, r"faults.drift.sensors: unknown value 'bothh' \(did you mean 'both'\?\)"),
    ({"dropout": {"probability": 0.1, "start_step": 4}}, "give either probability .* or start_step"),
    ({"compass": {"duration_steps": -2}}, "faults.compass.duration_steps: must be >= 0"),
])
def test_bad_fault_settings_raise_config_errors_naming_the_key(faults, message):
    with pytest.raises(ConfigError, match=message):
        gym.make("UGVAvoid-v0", faults=faults)


# -- timing --------------------------------------------------------------------------------------------------
def test_schedule_is_active_from_step_k_for_its_duration():
    injector = FaultInjector(resolve_faults({"dropout": {"start_step": 3, "duration_steps": 2, "groups": [3], "sensors": "infrared"}}),
                             5, WINDOWS)
    rng = np.random.default_rng(0)
    active = []
    for _ in range(7):
        readings, valid = np.full((1, 5, 2, 4), 50.0), np.ones((1, 5, 2, 4), dtype=bool)
        active.append(bool(injector.apply(readings, valid, [rng]).active["dropout"][0, FRONT, IR]))
        assert np.all(valid[0, :FRONT]) and np.all(valid[0, FRONT, US])  # other targets untouched
    assert active == [False, False, False, True, True, False, False]


def test_random_onset_matches_its_probability():
    injector = FaultInjector(resolve_faults({"spike": {"probability": 0.2, "duration_steps": 1}}), 5, WINDOWS)
    rng = np.random.default_rng(1)
    hits = np.mean([injector.apply(np.full((1, 5, 2, 3), 50.0), np.ones((1, 5, 2, 3), bool), [rng]).active["spike"] for _ in range(2000)])
    assert abs(hits - 0.2) < 4.5 * math.sqrt(0.2 * 0.8 / 20000)


def test_a_started_fault_lasts_its_duration_and_zero_means_forever():
    injector = FaultInjector(resolve_faults({"group_loss": {"probability": 1.0, "duration_steps": 0, "groups": [1]}}), 5, WINDOWS)
    rng = np.random.default_rng(2)
    masks = [injector.apply(np.full((1, 5, 2, 3), 50.0), np.ones((1, 5, 2, 3), bool), [rng]).active["group_loss"][0] for _ in range(20)]
    assert all(m.tolist() == [True, False, False, False, False] for m in masks)
    injector.reset()
    assert injector.step.tolist() == [0]


# -- each fault kind ---------------------------------------------------------------------------------------
def test_dropout_reads_no_answer_and_moves_all_weight_to_the_healthy_sensor():
    for dead, alive in ((IR, US), (US, IR)):
        sensors = ("ultrasonic", "infrared")[dead]
        steps = run({"dropout": {"start_step": 2, "sensors": sensors}})
        assert front(steps[0], "fusion_weights")[dead] > 0.0  # before the fault both count
        for m in steps[2:]:
            assert np.all(front(m, "range_readings_cm")[dead] == NO_ANSWER_CM) and not front(m, "range_valid")[dead].any()
            assert front(m, "fusion_weights")[alive] == 1.0
            assert m.details["faults_active"]["dropout"][FRONT, dead]
            assert front(m, "fused_distance_cm") == pytest.approx(40.0, abs=2.0)


def test_stuck_sensor_is_detected_and_dropped():
    steps = run({"stuck": {"start_step": 1, "sensors": "infrared"}})
    values = [front(m, "range_readings_cm")[IR] for m in steps[1:]]
    assert all(np.all(v == values[0][0]) for v in values)  # one repeated value, flagged valid by the driver
    assert all(front(m, "range_valid")[IR].all() for m in steps[1:])
    # Two steps of k = 5 identical samples reach stuck_samples = 10: from then on the infrared weighs nothing.
    assert all(front(m, "fusion_weights")[IR] == 0.0 for m in steps[2:])
    # Stuck at a wrong value: the pair disagrees at once and the gate takes the healthy, nearer reading.
    steps = run({"stuck": {"start_step": 0, "sensors": "infrared", "value_cm": 70.0}})
    assert front(steps[0], "fusion_gated") and front(steps[0], "fusion_weights")[IR] == 0.0
    assert all(front(m, "fused_distance_cm") == pytest.approx(40.0, abs=2.0) for m in steps)


def test_spikes_are_rejected_and_cost_the_spiky_sensor_weight():
    healthy = run({}, steps=40, seed=3)
    spiky = run({"spike": {"start_step": 0, "sensors": "infrared", "sample_probability": 0.4}}, steps=40, seed=3)
    truth = 40.0
    errors = [abs(front(m, "fused_distance_cm") - truth) for m in spiky]
    assert max(errors) < 3.0 and all(np.isfinite(errors))
    ir_weight = lambda steps: np.mean([front(m, "fusion_weights")[IR] for m in steps])  # noqa: E731
    assert ir_weight(spiky) < ir_weight(healthy)
    # Some infrared samples really were outliers, and were flagged valid (the driver cannot tell).
    readings = np.array([front(m, "range_readings_cm")[IR] for m in spiky])
    assert np.mean(np.abs(readings - truth) > 5.0) > 0.2


def test_drift_that_reads_farther_moves_weight_to_the_healthy_sensor():
    steps = run({"drift": {"start_step": 0, "sensors": "infrared", "rate_cm_per_step": 2.0}}, steps=15)
    assert front(steps[0], "fusion_weights")[IR] > 0.0
    late = steps[8:]  # 16 cm and more: far beyond the pair's gate
    assert all(front(m, "fusion_gated") and front(m, "fusion_weights")[IR] == 0.0 for m in late)
    assert all(front(m, "fused_distance_cm") == pytest.approx(40.0, abs=2.0) for m in late)


def test_drift_that_reads_nearer_is_taken_as_the_nearer_reading_and_flagged():
    # A pair cannot tell which sensor drifted; it takes the nearer one: the safe side, flagged.
    steps = run({"drift": {"start_step": 0, "sensors": "infrared", "rate_cm_per_step": -2.0}}, steps=12)
    late = steps[8:]
    assert all(front(m, "fusion_gated") and front(m, "fusion_weights")[IR] == 1.0 for m in late)
    assert all(np.isfinite(front(m, "fused_distance_cm")) and front(m, "fused_distance_cm") < 40.0 for m in late)


def test_group_loss_holds_then_reads_far_and_leaves_other_groups_alone():
    steps = run({"group_loss": {"start_step": 2, "groups": [3]}}, steps=10)
    before = front(steps[1], "fused_distance_cm")
    for i, m in enumerate(steps[2:], start=1):
        assert front(m, "fusion_no_reading") and np.all(front(m, "range_readings_cm") == NO_ANSWER_CM)
        assert np.all(np.isfinite(m.distances_cm))
        assert front(m, "fused_distance_cm") == (before if i <= 5 else 400.0)  # hold_steps = 5, then far
        assert m.details["faults_active"]["group_loss"].tolist() == [False, False, True, False, False]


def test_compass_disturbance_offsets_the_heading():
    quiet = {"compass": {"noise_sd_deg": 0.0, "bias_sd_deg": 0.0}}
    from ugv_gym.sensors import CompassConfig, SensorConfig

    steps = run({"compass": {"start_step": 2, "duration_steps": 3, "offset_deg": 25.0}}, steps=7, config=SensorConfig(compass=CompassConfig(**quiet["compass"])))
    headings = [m.details["compass_heading_deg"] for m in steps]
    assert headings == pytest.approx([0.0, 0.0, 25.0, 25.0, 25.0, 0.0, 0.0])
    assert [m.details["faults_active"]["compass"] for m in steps] == [False, False, True, True, True, False, False]


# -- the env with faults -----------------------------------------------------------------------------------
@pytest.mark.parametrize("faults", ["mild", "harsh", "ir_dead", "us_dead"])
def test_no_nan_reaches_the_observation(faults):
    env = gym.make("UGVAvoid-v0", scenario="random", faults=faults, on_collision="continue")
    rng = np.random.default_rng(0)
    obs, info = env.reset(seed=1)
    for _ in range(150):
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, 1).astype(np.float32))
        assert np.all(np.isfinite(obs)) and env.observation_space.contains(obs)
        assert np.all(np.isfinite(info["fused_distance_cm"])) and np.all(np.isfinite(info["fused_variance_cm2"]))
        if terminated or truncated:
            obs, info = env.reset()
    if faults == "ir_dead":
        assert np.all(info["fusion_weights"][:, IR] == 0.0)
    if faults == "us_dead":
        assert np.all(info["fusion_weights"][:, US] == 0.0)


def _rollout(seed: int, faults: str, steps: int = 300) -> list:
    env = gym.make("UGVAvoid-v0", scenario="random", faults=faults)
    rng = np.random.default_rng(5)
    records = [env.reset(seed=seed)]
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, 1).astype(np.float32))
        records.append((obs, reward, info))
        if terminated or truncated:
            records.append(env.reset())
    return records


def test_same_seed_same_rollout_bit_for_bit_with_faults_on():
    from env_helpers import assert_identical

    first, second = _rollout(11, "harsh"), _rollout(11, "harsh")
    assert_identical(first, second)
    assert any(r[2]["faults_active"]["dropout"].any() for r in first if len(r) == 3)  # faults did strike
    other = _rollout(12, "harsh", steps=20)
    assert not all(np.array_equal(a[0], b[0]) for a, b in zip(first, other))


def test_stuck_ultrasonic_at_its_timeout_value_is_invalid_like_a_real_timeout():
    """A fault may not make a reading valid that the sensor itself would call invalid (400 cm = timeout)."""
    values = np.array([[[400.0, 399.9]], [[80.0, 80.1]]]).transpose(1, 0, 2)  # (groups=1, 2 sensors, k=2)
    assert valid_readings(values, WINDOWS).tolist() == [[[False, True], [True, False]]]
    # The stuck fault re-flags its value with the same windows.
    injector = FaultInjector(resolve_faults({"stuck": {"start_step": 0, "sensors": "ultrasonic", "value_cm": 400.0}}), 1, WINDOWS)
    readings, valid = np.full((1, 1, 2, 2), 50.0), np.ones((1, 1, 2, 2), dtype=bool)
    injector.apply(readings, valid, [np.random.default_rng(0)])
    assert readings[0, 0, US].tolist() == [400.0, 400.0] and not valid[0, 0, US].any() and valid[0, 0, IR].all()
