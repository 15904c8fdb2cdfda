"""Realistic sensor models: noise-free geometry, incidence cut-off, blind zone, IR fold-over, noise statistics,
configuration, info keys and the env checkers with the realistic default."""

import math

import gymnasium as gym
import numpy as np
import pytest
from env_helpers import empty_layout

from ugv_common.config import ConfigError
from ugv_gym.env_config import EnvConfig
from ugv_gym.geometry import Rectangle, RobotBody
from ugv_gym.layout import Layout, StartPose
from ugv_gym.sensors import (Compass, CompassConfig, InfraredConfig, InfraredSensor, RealisticSensors, SensorConfig,
                             UltrasonicConfig, UltrasonicSensor, measure_in_world)
from ugv_gym.world import World

BODY = RobotBody(0.28, 0.26)
FRONT = 2
QUIET_US = dict(noise_sd_cm=0.0, noise_sd_per_cm=0.0, resolution_cm=0.0, loss_probability=0.0, loss_probability_at_max=0.0,
                ghost_probability=0.0, temperature_sd_c=0.0)
QUIET_IR = dict(noise_sd_v=0.0, adc_resolution_v=0.0, gain_sd=0.0, spike_probability=0.0)
QUIET = SensorConfig(UltrasonicConfig(**QUIET_US), InfraredConfig(**QUIET_IR), CompassConfig(0.0, 0.0))


def wall_world(distance_cm: float, incidence_deg: float = 0.0) -> World:
    """The robot at (1, 3) facing +x; a wall whose face crosses the front beam at `distance_cm` from the front
    sensor, its normal `incidence_deg` from the beam."""
    hit_x = 1.0 + BODY.length_m / 2 + distance_cm / 100.0
    a = math.radians(incidence_deg)
    wall = Rectangle((hit_x + math.cos(a) * 0.05, 3.0 - math.sin(a) * 0.05), (3.0, 0.1), 90.0 - incidence_deg)
    return World(Layout(6.0, 6.0, StartPose(1.0, 3.0, 0.0), (5.5, 5.5), (wall,)), BODY)


def front_readings(suite: RealisticSensors, world: World, rng) -> tuple[np.ndarray, np.ndarray, dict]:
    measurement = measure_in_world(suite, world, world.pose, rng)
    details = measurement.details
    return details["range_readings_cm"][FRONT], details["range_valid"][FRONT], details


# -- noise-free geometry ------------------------------------------------------------------------------------
@pytest.mark.parametrize("distance_cm", [3.0, 12.5, 40.0, 79.0, 150.0, 350.0])
def test_noise_free_readings_are_the_exact_distance(distance_cm):
    suite = RealisticSensors(BODY, QUIET)
    rng = np.random.default_rng(0)
    suite.reset([rng])
    readings, valid, details = front_readings(suite, wall_world(distance_cm), rng)
    # Facing the wall squarely, the cone's edge rays are longer, so the axis echo wins: exact.
    assert np.all(readings[0] == pytest.approx(distance_cm, abs=1e-9)) and valid[0].all()
    if 10.0 <= distance_cm <= 80.0:
        assert np.all(readings[1] == pytest.approx(distance_cm, rel=1e-12)) and valid[1].all()
    elif distance_cm > 80.0:
        assert not valid[1].any()  # (nearer than 7 cm the infrared folds over: its own test)


def test_noise_free_walls_of_an_empty_field_read_the_analytic_distances():
    # Facing +y at (2, 1) in an empty 5 x 5 m field (the geometry of test_world's ideal-sensor test).
    env = gym.make("UGVAvoid-v0", sensor_models={"ultrasonic": QUIET_US, "infrared": QUIET_IR, "compass": {"noise_sd_deg": 0, "bias_sd_deg": 0}}).unwrapped
    _, info = env.reset(seed=0, options={"layout": empty_layout(start=(2.0, 1.0, 90.0), goal=(2.0, 4.5))})
    # d1 looks along -x from x = 1.87 and d5 along +x from x = 2.13: square on, the axis echo is exact.
    assert info["range_readings_cm"][0, 0] == pytest.approx(187.0, abs=1e-9)
    assert info["range_readings_cm"][4, 0] == pytest.approx(287.0, abs=1e-9)
    # d3 looks up from y = 1.14 to the top wall at 386 cm.
    assert info["range_readings_cm"][2, 0] == pytest.approx(386.0, abs=1e-9)
    # d2 meets the left wall at 45 deg incidence: beyond the cut-off for every ray of its cone (37.5 deg).
    assert not info["range_valid"][1, 0].any() and np.all(info["range_readings_cm"][1, 0] == 400.0)
    assert info["compass_heading_deg"] == pytest.approx(90.0)


# -- ultrasonic: cone, incidence cut-off, blind zone ------------------------------------------------------------
@pytest.mark.parametrize("incidence_deg", [0.0, 10.0, 20.0, 30.0, 37.0])
def test_ultrasonic_cone_reports_the_nearest_returning_ray(incidence_deg):
    suite = RealisticSensors(BODY, QUIET)
    rng = np.random.default_rng(0)
    suite.reset([rng])
    readings, valid, _ = front_readings(suite, wall_world(100.0, incidence_deg), rng)
    # Rays at -7.5, 0, +7.5 deg; a ray returns while it meets the wall within 30 deg of its normal, and
    # the one nearest the normal is the shortest: perpendicular distance / cos(its angle off the normal).
    perpendicular = 100.0 * math.cos(math.radians(incidence_deg))
    offsets = [abs(incidence_deg - o) for o in (-7.5, 0.0, 7.5)]
    best = min(o for o in offsets if o <= 30.0)
    assert valid[0].all()
    assert readings[0] == pytest.approx(perpendicular / math.cos(math.radians(best)), rel=1e-9)


@pytest.mark.parametrize("incidence_deg", [38.0, 50.0, 70.0])
def test_ultrasonic_echo_is_lost_beyond_the_incidence_cut_off(incidence_deg):
    suite = RealisticSensors(BODY, QUIET)
    rng = np.random.default_rng(0)
    suite.reset([rng])
    readings, valid, details = front_readings(suite, wall_world(60.0, incidence_deg), rng)
    assert not valid[0].any() and np.all(readings[0] == 400.0)  # a timeout: max range, flagged invalid
    # The infrared does not depend on the incidence: the pair falls back on it.
    assert valid[1].all() and details["fusion_weights"][FRONT].tolist() == [0.0, 1.0]


def test_ultrasonic_blind_zone_reads_a_timeout():
    suite = RealisticSensors(BODY, QUIET)
    rng = np.random.default_rng(0)
    suite.reset([rng])
    readings, valid, _ = front_readings(suite, wall_world(1.5), rng)
    assert not valid[0].any() and np.all(readings[0] == 400.0)
    readings, valid, _ = front_readings(suite, wall_world(2.5), rng)
    assert valid[0].all() and readings[0] == pytest.approx(2.5)


def test_ultrasonic_echo_selection_from_rays():
    sensor = UltrasonicSensor(UltrasonicConfig())
    limit = math.cos(math.radians(30.0))
    # Cone 1: the off-axis ray sees a nearer object. Cone 2: only the axis ray returns. Cone 3: nothing returns.
    distances = [50.0, 80.0, 80.0, 90.0, 60.0, 55.0, 400.0, 40.0, 400.0]
    normals = [[-1.0, 0.0]] * 6 + [[0.0, 0.0], [0.0, -1.0], [0.0, 0.0]]
    directions = [(1.0, 0.0)] * 4 + [(limit - 1e-6, math.sqrt(1 - (limit - 1e-6) ** 2))] * 2 + [(1.0, 0.0)] * 3
    # Three cones; a batch of two robots, the second seeing the same as the first.
    echo, returned = sensor.echoes(np.array([distances] * 2), np.array([normals] * 2), np.array([directions] * 2))
    assert echo.tolist() == [[50.0, 90.0, 400.0]] * 2 and returned.tolist() == [[True, True, False]] * 2


# -- infrared: voltage curve and fold-over -----------------------------------------------------------------------
def test_infrared_voltage_follows_the_datasheet_curve_and_folds_over():
    sensor = InfraredSensor(InfraredConfig())
    for d in (7.0, 10.0, 30.0, 80.0):
        assert sensor.voltage(d) == pytest.approx(21.0 / d + 0.19)
    assert sensor.voltage(7.0) == pytest.approx(sensor.peak_v)
    # Nearer than the 7 cm peak the voltage falls again ...
    assert sensor.voltage(3.0) < sensor.voltage(7.0) and sensor.voltage(0.0) == 0.0
    # ... so the driver's inversion reads a very near object as farther away.
    assert sensor.to_distance(sensor.voltage(3.0)) > 10.0
    assert sensor.to_distance(0.0) == pytest.approx(InfraredConfig().saturation_cm)


def test_infrared_fold_over_reads_farther_and_the_gate_takes_the_nearer_ultrasonic():
    suite = RealisticSensors(BODY, QUIET)
    rng = np.random.default_rng(0)
    suite.reset([rng])
    readings, valid, details = front_readings(suite, wall_world(3.0), rng)
    peak = 21.0 / 7.0 + 0.19
    folded = 21.0 / (peak * 3.0 / 7.0 - 0.19)  # the reading the driver computes from the folded voltage
    assert readings[1] == pytest.approx(folded) and folded > 10.0 and valid[1].all()  # valid, and wrong
    assert readings[0] == pytest.approx(3.0) and valid[0].all()
    assert details["fusion_gated"][FRONT] and details["fused_distance_cm"][FRONT] == pytest.approx(3.0)
    assert details["fusion_weights"][FRONT].tolist() == [1.0, 0.0]
    # Between the fold-over and 10 cm the reading is below the valid window: flagged invalid.
    readings, valid, _ = front_readings(suite, wall_world(6.0), rng)
    assert not valid[1].any() and np.all(readings[1] < 10.0)


# -- noise statistics ------------------------------------------------------------------------------------------
def _check_mean_and_sd(samples: np.ndarray, mean: float, sd: float, z: float = 4.5) -> None:
    """Mean and standard deviation inside z-sigma confidence intervals (normal theory: se(sd) = sd / sqrt(2n))."""
    n = samples.size
    assert abs(samples.mean() - mean) <= z * sd / math.sqrt(n), (samples.mean(), mean)
    assert abs(samples.std(ddof=1) - sd) <= z * sd / math.sqrt(2 * n), (samples.std(ddof=1), sd)


@pytest.mark.parametrize("distance_cm", [20.0, 100.0, 300.0])
def test_ultrasonic_noise_statistics(distance_cm):
    config = UltrasonicConfig(loss_probability=0.0, loss_probability_at_max=0.0, ghost_probability=0.0, temperature_sd_c=0.0)
    sensor = UltrasonicSensor(config, groups=1)
    rng = np.random.default_rng(1)
    sensor.reset([rng])
    readings, valid = sensor.sample(np.array([[distance_cm]]), np.array([[True]]), 20000, [rng])
    readings = readings[0, 0]
    assert valid[0, 0].all()
    # Jitter sd0 + sd1 d, then quantisation to 3 mm (uniform error, variance q^2 / 12).
    sd = math.sqrt((config.noise_sd_cm + config.noise_sd_per_cm * distance_cm) ** 2 + config.resolution_cm**2 / 12)
    _check_mean_and_sd(readings, distance_cm, sd)
    steps = readings / config.resolution_cm
    assert np.allclose(steps, np.round(steps), atol=1e-9)


def test_ultrasonic_echo_loss_grows_with_range():
    config = UltrasonicConfig(ghost_probability=0.0)
    sensor = UltrasonicSensor(config, groups=2)
    rng = np.random.default_rng(2)
    sensor.reset([rng])
    _, valid = sensor.sample(np.array([[50.0, 350.0]]), np.array([[True, True]]), 20000, [rng])
    for d, flags in zip((50.0 * sensor.scale[0], 350.0 * sensor.scale[0]), valid[0]):
        p = config.loss_probability + (config.loss_probability_at_max - config.loss_probability) * (d / config.max_range_cm) ** 2
        lost = 1.0 - np.mean(flags)
        assert abs(lost - p) <= 4.5 * math.sqrt(p * (1 - p) / len(flags)), (d, lost, p)


def test_ultrasonic_ghosts_and_temperature_bias():
    config = UltrasonicConfig(ghost_probability=0.05, loss_probability=0.0, loss_probability_at_max=0.0)
    sensor = UltrasonicSensor(config, groups=1)
    rng = np.random.default_rng(3)
    sensor.reset([rng])
    # No echo at all: only ghosts come back, valid and uniform over the range.
    readings, valid = sensor.sample(np.array([[400.0]]), np.array([[False]]), 20000, [rng])
    ghosts = readings[0, 0][valid[0, 0]]
    assert abs(ghosts.size / 20000 - 0.05) <= 4.5 * math.sqrt(0.05 * 0.95 / 20000)
    assert ghosts.min() >= 2.0 and ghosts.max() < 400.0 and abs(ghosts.mean() - 201.0) < 10.0
    # The episode's air temperature scales every reading: sd of the scale = 0.606 sd_T / c(20 degC).
    scales = []
    for _ in range(4000):
        sensor.reset([rng])
        scales.append(sensor.scale[0])
    expected = 0.606 * config.temperature_sd_c / (331.3 + 0.606 * 20.0)
    _check_mean_and_sd(np.array(scales), 1.0, expected, z=5.0)


@pytest.mark.parametrize("distance_cm", [15.0, 40.0, 70.0])
def test_infrared_noise_is_voltage_noise(distance_cm):
    config = InfraredConfig(gain_sd=0.0, spike_probability=0.0)
    sensor = InfraredSensor(config, groups=1)
    rng = np.random.default_rng(4)
    sensor.reset([rng])
    readings = sensor.sample(np.array([[distance_cm]]), 20000, [rng])[0][0, 0]
    volts = 21.0 / readings + 0.19
    _check_mean_and_sd(volts, 21.0 / distance_cm + 0.19, math.sqrt(config.noise_sd_v**2 + config.adc_resolution_v**2 / 12))
    # In distance the noise grows about with d^2: sd_V d^2 / 21 to first order.
    expected_sd = math.sqrt(config.noise_sd_v**2 + config.adc_resolution_v**2 / 12) * distance_cm**2 / 21.0
    assert readings.std() == pytest.approx(expected_sd, rel=0.1)


def test_infrared_spikes_and_calibration_gain():
    config = InfraredConfig(spike_probability=0.02, noise_sd_v=0.0, adc_resolution_v=0.0, gain_sd=0.0)
    sensor = InfraredSensor(config, groups=1)
    rng = np.random.default_rng(5)
    sensor.reset([rng])
    readings = sensor.sample(np.array([[40.0]]), 20000, [rng])[0][0, 0]
    spiked = np.abs(readings - 40.0) > 1e-6
    assert abs(spiked.mean() - 0.02) <= 4.5 * math.sqrt(0.02 * 0.98 / 20000)
    gains = []
    sensor = InfraredSensor(InfraredConfig(), groups=5)
    for _ in range(1000):
        sensor.reset([rng])
        gains.extend(sensor.gains[0])
    _check_mean_and_sd(np.array(gains), 1.0, InfraredConfig().gain_sd)


def test_compass_noise_and_bias_statistics():
    compass = Compass(CompassConfig(noise_sd_deg=1.0, bias_sd_deg=2.0))
    rng = np.random.default_rng(6)
    compass.reset([rng])
    errors = np.degrees([compass.read(np.array([0.5]), [rng])[0] - 0.5 for _ in range(20000)])
    _check_mean_and_sd(errors, math.degrees(compass.bias_rad[0]), 1.0)
    biases = []
    for _ in range(4000):
        compass.reset([rng])
        biases.append(math.degrees(compass.bias_rad[0]))
    _check_mean_and_sd(np.array(biases), 0.0, 2.0)


def test_the_observed_bearing_uses_the_compass_heading():
    env = gym.make("UGVAvoid-v0", sensor_models={"compass": {"noise_sd_deg": 0.0, "bias_sd_deg": 10.0}}).unwrapped
    obs, info = env.reset(seed=3, options={"layout": empty_layout(start=(1.0, 1.0, 0.0), goal=(1.0, 4.0))})
    bias_deg = math.degrees(env.sensors.compass.bias_rad[0])
    assert abs(bias_deg) > 0.1
    # The compass reads the heading bias_deg too far counter-clockwise, so the goal seems that much further right.
    assert obs[5] == pytest.approx(-90.0 + bias_deg, abs=1e-4)
    assert info["compass_heading_deg"] == pytest.approx(bias_deg)


# -- configuration, info, env ----------------------------------------------------------------------------------
def test_realistic_sensors_are_the_default_and_cast_three_rays_per_cone():
    assert EnvConfig().sensors == "realistic" and EnvConfig().fusion == "adaptive"
    env = gym.make("UGVAvoid-v0").unwrapped
    assert isinstance(env.sensors, RealisticSensors) and env.sensors.rays_per_step == 15
    assert gym.make("UGVAvoid-v0", sensor_models={"ultrasonic": {"cone_rays": 5}}).unwrapped.sensors.rays_per_step == 25


@pytest.mark.parametrize("overrides, message", [
    ({"sensor_models": {"ultrasonic": {"cone_widht_deg": 10}}}, r"unknown config key 'sensor_models.ultrasonic.cone_widht_deg' \(did you mean 'sensor_models.ultrasonic.cone_width_deg'\?\)"),
    ({"sensor_models": {"ultrasonic": {"cone_rays": 2}}}, "sensor_models.ultrasonic.cone_rays: must be an odd number"),
    ({"sensor_models": {"ultrasonic": {"min_range_cm": 500.0}}}, "sensor_models.ultrasonic.max_range_cm: must be > min_range_cm"),
    ({"sensor_models": {"ultrasonic": {"ghost_probability": 1.5}}}, r"sensor_models.ultrasonic.ghost_probability: must be in \[0.0, 1.0\]"),
    ({"sensor_models": {"infrared": {"noise_sd_v": -0.1}}}, "sensor_models.infrared.noise_sd_v: must be in \\[0.0, 100.0\\], got -0.1"),
    ({"sensor_models": {"infrared": {"min_range_cm": 5.0}}}, "sensor_models.infrared.ranges: need foldover_cm <= min_range_cm"),
    ({"sensor_models": {"compas": {}}}, r"did you mean 'sensor_models.compass'"),
    ({"sensors": "realistc"}, r"sensors: unknown value 'realistc' \(did you mean 'realistic'\?\)"),
    ({"samples_per_step": 0}, r"samples_per_step: must be in \[1, 100\]"),
    ({"fusion": "papr"}, r"fusion: unknown value 'papr' \(did you mean 'paper'\?\)"),
])
def test_bad_sensor_settings_raise_config_errors_naming_the_key(overrides, message):
    with pytest.raises(ConfigError, match=message):
        gym.make("UGVAvoid-v0", **overrides)


def test_info_reports_raw_readings_validity_weights_and_fused_values():
    env = gym.make("UGVAvoid-v0", scenario="random", samples_per_step=4)
    env.reset(seed=1)
    _, _, _, _, info = env.step(np.array([0.2], dtype=np.float32))
    assert info["range_readings_cm"].shape == (5, 2, 4) and info["range_valid"].dtype == bool
    assert info["fusion_weights"].shape == (5, 2)
    has_reading = ~info["fusion_no_reading"]
    assert np.allclose(info["fusion_weights"].sum(axis=1)[has_reading], 1.0)
    assert np.all(info["fusion_weights"][~has_reading] == 0.0)
    assert np.array_equal(info["fused_distance_cm"], info["sensed_distances_cm"])
    assert np.all(np.isfinite(info["fused_distance_cm"])) and np.all(np.isfinite(info["fused_variance_cm2"]))
    assert set(info["faults_active"]) == {"dropout", "stuck", "spike", "drift", "group_loss", "compass"}
    # Sensors never weighed in a group: invalid readings get weight 0.
    no_valid = ~info["range_valid"].any(axis=2)
    assert np.all(info["fusion_weights"][no_valid] == 0.0)


def test_ideal_sensors_remain_available_for_ablations():
    env = gym.make("UGVAvoid-v0", sensors="ideal").unwrapped
    _, info = env.reset(seed=0)
    assert "range_readings_cm" not in info and env.sensors.rays_per_step == 5
    assert np.array_equal(info["sensed_distances_cm"], info["ray_distances_m"] * 100.0)


@pytest.mark.parametrize("faults", ["none", "harsh"])
def test_env_checkers_pass_without_warnings_with_realistic_sensors(faults):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make("UGVAvoid-v0", scenario="random", faults=faults)
    assert env.unwrapped.config.sensors == "realistic"
    check_env(env.unwrapped)  # warnings are errors in this test run
    sb3_check_env(gym.make("UGVAvoid-v0", scenario="random", faults=faults), warn=True)


def test_a_subset_of_the_generators_draws_their_own_streams():
    """The draw kernel on some rows of a typed list of generators draws what those generators give alone."""
    from ugv_gym.sensors import _draw, generator_list

    rngs = [np.random.default_rng(seed) for seed in range(5)]
    twins = [np.random.default_rng(seed) for seed in range(5)]
    rows = generator_list(rngs).subset(np.array([3, 1]))
    assert list(rows) == [rngs[3], rngs[1]]
    uniforms, normals = _draw(rows, (("random", (2, 3)), ("normal", (4,))))
    for j, n in enumerate((3, 1)):
        np.testing.assert_array_equal(uniforms[j], twins[n].random((2, 3)))
        np.testing.assert_array_equal(normals[j], twins[n].standard_normal(4))
    rngs[1].bit_generator.state = np.random.default_rng(9).bit_generator.state  # reseeded in place, as the vector env does
    np.testing.assert_array_equal(_draw(rows, (("random", (1,)), ("random", (0,))))[0][1], np.random.default_rng(9).random(1))
