"""Fusion (section 3.1): Eqs. 2-7, the paper's literal method, and the adaptive estimator."""

import math

import numpy as np
import pytest

from ugv_common.config import ConfigError
from ugv_gym.fusion import (NO_ANSWER_CM, AdaptiveFusion, AdaptiveFusionConfig, FusionResult, PaperFusion, RangeSensorModel, eq2_fused_value,
                            eq3_fused_variance, eq4_weights, eq5_fused_variance, eq6_sample_mean, eq7_running_variance)
from ugv_gym.geometry import Rectangle, RobotBody
from ugv_gym.layout import Layout, StartPose
from ugv_gym.sensors import InfraredConfig, InfraredSensor, RealisticSensors, UltrasonicConfig, UltrasonicSensor, measure_in_world
from ugv_gym.world import World

BODY = RobotBody(0.28, 0.26)
FRONT = 2
US_MODEL = UltrasonicSensor(UltrasonicConfig()).fusion_model()
IR_MODEL = InfraredSensor(InfraredConfig()).fusion_model()


def pair_step(us, ir, us_valid=None, ir_valid=None, groups=1):
    """Readings and validity for `groups` identical groups, lists of k samples per sensor."""
    us_valid = [True] * len(us) if us_valid is None else us_valid
    ir_valid = [True] * len(ir) if ir_valid is None else ir_valid
    return [[list(us), list(ir)]] * groups, [[list(us_valid), list(ir_valid)]] * groups


def fuse(method, readings, valid=None) -> FusionResult:
    """One robot's step through a fusion built for one robot: readings and validity (groups, 2, k), the
    result without the robot axis."""
    readings = np.asarray(readings, dtype=float)[None]
    valid = np.ones(readings.shape, dtype=bool) if valid is None else np.asarray(valid, dtype=bool)[None]
    result = method.fuse(readings, valid)
    return FusionResult(result.distance_cm[0], result.variance_cm2[0], result.weights[0], result.gated[0], result.no_reading[0])


# -- Eqs. 2-7 ----------------------------------------------------------------------------------------------
def test_eq4_weights_sum_to_one_and_eq5_is_at_most_the_smallest_variance():
    rng = np.random.default_rng(0)
    for _ in range(500):
        n = int(rng.integers(1, 6))
        variances = (10.0 ** rng.uniform(-3, 3, n)).tolist()
        weights = eq4_weights(variances)
        assert sum(weights) == pytest.approx(1.0) and min(weights) > 0.0
        assert eq5_fused_variance(variances) <= min(variances) * (1 + 1e-12)
        # Eq. 5 is Eq. 3 at the Eq. 4 weights, and Eq. 4 minimises Eq. 3 (any other weights do worse).
        assert eq3_fused_variance(weights, variances) == pytest.approx(eq5_fused_variance(variances))
        other = np.array(weights) + rng.normal(0, 0.05, n)
        other /= other.sum()
        assert eq3_fused_variance(other.tolist(), variances) >= eq5_fused_variance(variances) * (1 - 1e-12)


def test_eq4_and_eq5_edge_cases():
    assert eq4_weights([1.0, 3.0]) == pytest.approx([0.75, 0.25])
    assert eq5_fused_variance([1.0, 3.0]) == pytest.approx(0.75)
    assert eq4_weights([2.0, math.inf]) == [1.0, 0.0]  # a sensor without a reading gets weight 0
    assert eq4_weights([math.inf, math.inf]) == [0.0, 0.0] and eq5_fused_variance([math.inf, math.inf]) == math.inf
    assert eq4_weights([0.0, 1.0, 0.0]) == [0.5, 0.0, 0.5]  # Eq. 4's limit: exact sensors share the weight
    assert eq5_fused_variance([0.0, 1.0]) == 0.0
    assert eq2_fused_value([10.0, math.inf], [1.0, 0.0]) == 10.0  # weight 0 takes no part, even an inf value


def test_eq6_and_eq7_by_hand():
    samples = [[10.0, 14.0], [11.0, 13.0], [12.0, 12.0]]  # k = 3 samples of n = 2 sensors
    assert eq6_sample_mean(samples) == [12.0, 12.0, 12.0]
    running = eq7_running_variance(samples)
    assert running[0] == [4.0, 4.0]
    assert running[1] == [2.5, 2.5]  # (4 + 1) / 2
    assert running[2] == pytest.approx([5.0 / 3.0, 5.0 / 3.0])


def test_paper_method_gives_a_pair_equal_weights_whatever_the_readings():
    rng = np.random.default_rng(1)
    paper = PaperFusion()
    for _ in range(200):
        k = int(rng.integers(1, 8))
        us, ir = rng.uniform(2, 400, k).tolist(), rng.uniform(5, 150, k).tolist()
        # Each sample's two deviations from Eq. 6's mean are +-(us - ir) / 2: Eq. 7 gives both the same variance.
        variances = eq7_running_variance(list(zip(us, ir)))[-1]
        assert variances[0] == pytest.approx(variances[1])
        result = fuse(paper, *pair_step(us, ir)[:1])
        assert result.weights[0].tolist() == pytest.approx([0.5, 0.5])
        assert result.distance_cm[0] == pytest.approx((np.mean(us) + np.mean(ir)) / 2)


def test_paper_method_is_literal_about_invalid_readings_but_skips_sensors_that_did_not_answer():
    paper = PaperFusion(far_cm=400.0)
    # A timeout (400) is averaged in: the paper has no validity test.
    assert fuse(paper, [[[400.0] * 5, [50.0] * 5]]).distance_cm[0] == pytest.approx(225.0)
    # A sensor that gave no answer is left out; with none, the group reads far.
    assert fuse(paper, [[[NO_ANSWER_CM] * 5, [50.0] * 5]]).distance_cm[0] == pytest.approx(50.0)
    result = fuse(paper, [[[NO_ANSWER_CM] * 3, [math.nan] * 3]])
    assert result.distance_cm[0] == 400.0 and result.no_reading[0] and np.all(np.isfinite(result.variance_cm2))


# -- the adaptive estimator --------------------------------------------------------------------------------
def test_adaptive_weights_follow_each_sensors_noise_with_distance():
    fusion = AdaptiveFusion((US_MODEL, IR_MODEL), groups=1)
    near = fuse(fusion, *pair_step([20.1, 19.8, 20.1, 20.4, 19.8], [20.0, 20.02, 19.98, 20.01, 19.99]))
    fusion.reset()
    far = fuse(fusion, *pair_step([75.0, 74.7, 75.3, 75.0, 75.3], [74.0, 77.0, 73.0, 76.0, 75.5]))
    # The infrared's distance noise grows with d^2 (voltage noise through V = 21 / d + 0.19), the
    # ultrasonic's about with d: the infrared leads near and loses weight with distance.
    assert near.weights[0, 1] > 0.7 and far.weights[0, 1] < near.weights[0, 1] - 0.1
    assert near.weights[0].sum() == pytest.approx(1.0) and far.weights[0].sum() == pytest.approx(1.0)
    # Eq. 5: the fused variance is below each sensor's own.
    fusion.reset()
    us_alone = fuse(fusion, *pair_step([75.0, 74.7, 75.3, 75.0, 75.3], [74.0, 77.0, 73.0, 76.0, 75.5], ir_valid=[False] * 5))
    fusion.reset()
    ir_alone = fuse(fusion, *pair_step([75.0, 74.7, 75.3, 75.0, 75.3], [74.0, 77.0, 73.0, 76.0, 75.5], us_valid=[False] * 5))
    assert far.variance_cm2[0] <= min(us_alone.variance_cm2[0], ir_alone.variance_cm2[0])


def test_invalid_readings_get_weight_zero():
    fusion = AdaptiveFusion((US_MODEL, IR_MODEL), groups=1)
    result = fuse(fusion, *pair_step([120.0, 120.3, 119.7, 120.0, 120.3], [150.0, 148.0, 150.0, 141.0, 150.0], ir_valid=[False] * 5))
    assert result.weights[0].tolist() == [1.0, 0.0] and result.distance_cm[0] == pytest.approx(120.06)
    # Two of five valid infrared samples straddling 80 cm are a biased subset: no reading from the infrared.
    result = fuse(fusion, *pair_step([81.0, 81.3, 80.7, 81.0, 81.3], [79.0, 83.0, 79.5, 84.0, 82.0], ir_valid=[True, False, True, False, False]))
    assert result.weights[0].tolist() == [1.0, 0.0]
    # Lost ultrasonic echoes say nothing about the valid ones: two agreeing echoes out of five are a reading.
    result = fuse(fusion, *pair_step([400.0, 93.9, 400.0, 93.6, 400.0], [96.0, 109.0, 96.0, 94.0, 99.0],
                                    us_valid=[False, True, False, True, False], ir_valid=[False] * 5))
    assert result.weights[0].tolist() == [1.0, 0.0] and result.distance_cm[0] == pytest.approx(93.75)


def test_spikes_and_ghosts_are_rejected_by_the_median():
    fusion = AdaptiveFusion((US_MODEL, IR_MODEL), groups=1)
    result = fuse(fusion, *pair_step([50.1, 312.0, 49.8, 50.1, 7.5], [50.0, 50.1, 49.9, 50.05, 49.95]))
    assert result.distance_cm[0] == pytest.approx(50.0, abs=0.1) and not result.gated[0]
    # Scattered samples that do not agree are no reading.
    result = fuse(fusion, *pair_step([400.0] * 5, [12.0, 47.0, 150.0, 150.0, 70.0], us_valid=[False] * 5, ir_valid=[True, True, False, False, True]))
    assert result.no_reading[0]


def test_consistency_gate_takes_the_nearer_reading_and_flags_it():
    fusion = AdaptiveFusion((US_MODEL, IR_MODEL), groups=1)
    # IR fold-over: an object at 3 cm reads about 18 cm on the infrared.
    result = fuse(fusion, *pair_step([3.0, 3.3, 3.0, 2.7, 3.0], [17.9, 17.85, 17.95, 17.9, 17.9]))
    assert result.gated[0] and result.weights[0].tolist() == [1.0, 0.0] and result.distance_cm[0] == pytest.approx(3.0)
    # Within the gate both are weighed.
    result = fuse(fusion, *pair_step([30.0, 30.3, 30.0, 29.7, 30.0], [30.2, 30.25, 30.15, 30.2, 30.2]))
    assert not result.gated[0] and 0.0 < result.weights[0, 0] < 1.0


def test_group_without_a_reading_uses_evidence_then_holds_then_reads_far():
    config = AdaptiveFusionConfig(hold_steps=2, hold_variance_growth_cm2=25.0)
    fusion = AdaptiveFusion((US_MODEL, IR_MODEL), config, far_cm=400.0, groups=1)
    first = fuse(fusion, *pair_step([40.2, 39.9, 40.2, 40.2, 39.9], [40.0] * 5))
    silent = pair_step([NO_ANSWER_CM] * 5, [math.nan] * 5, [False] * 5, [False] * 5)
    held = [fuse(fusion, *silent) for _ in range(3)]
    assert held[0].no_reading[0] and held[0].distance_cm[0] == first.distance_cm[0]
    assert held[1].variance_cm2[0] == pytest.approx(first.variance_cm2[0] + 50.0)
    assert held[2].distance_cm[0] == 400.0 and held[2].variance_cm2[0] == 400.0**2
    assert all(r.weights[0].tolist() == [0.0, 0.0] for r in held)
    # Out-of-range evidence: the infrared beyond 80 cm (ultrasonic silent) -> 80; below 10 cm -> 10; a timeout -> 400.
    beyond = fuse(fusion, *pair_step([NO_ANSWER_CM] * 5, [95.0, 97.0, 93.0, 96.0, 99.0], [False] * 5, [False] * 5))
    assert beyond.distance_cm[0] == 80.0 and beyond.no_reading[0]
    below = fuse(fusion, *pair_step([400.0] * 5, [8.0, 8.1, 7.9, 8.0, 8.2], [False] * 5, [False] * 5))
    assert below.distance_cm[0] == 10.0
    timeout = fuse(fusion, *pair_step([400.0] * 5, [120.0] * 5, [False] * 5, [False] * 5))
    assert timeout.distance_cm[0] == 400.0


def test_no_nan_input_reaches_the_output():
    fusion = AdaptiveFusion((US_MODEL, IR_MODEL), groups=3)
    rng = np.random.default_rng(2)
    for _ in range(300):
        readings = rng.uniform(-1, 400, (3, 2, 5))
        readings[rng.random((3, 2, 5)) < 0.3] = math.nan
        valid = (rng.random((3, 2, 5)) < 0.7) & np.isfinite(readings) & (readings >= 0)
        result = fuse(fusion, readings, valid)
        assert np.all(np.isfinite(result.distance_cm)) and np.all(np.isfinite(result.variance_cm2)) and np.all(np.isfinite(result.weights))


def test_residual_ratio_learns_a_sensor_noisier_than_its_model():
    fusion = AdaptiveFusion((US_MODEL, IR_MODEL), AdaptiveFusionConfig(residual_memory=0.2), groups=1)
    rng = np.random.default_rng(3)
    weights = []
    for _ in range(60):
        us = (60.0 + rng.normal(0, 0.5, 5)).tolist()
        ir = (60.0 + rng.normal(0, 3.0, 5)).tolist()  # the model expects about 1.7 cm per sample at 60 cm
        weights.append(fuse(fusion, *pair_step(us, ir)).weights[0, 1])
    assert fusion.residual_ratio[0, 0, 1] > 2.0
    assert 0.8 < fusion.residual_ratio[0, 0, 0] < 1.3
    assert np.mean(weights[-20:]) < np.mean(weights[:3])


def test_stuck_sensor_is_dropped_but_an_exact_model_never_is():
    fusion = AdaptiveFusion((US_MODEL, IR_MODEL), AdaptiveFusionConfig(stuck_samples=10), groups=1)
    results = [fuse(fusion, *pair_step([50.1, 49.8, 50.4, 50.1, 49.8], [50.3] * 5)) for _ in range(3)]
    assert results[0].weights[0, 1] > 0.0 and results[1].weights[0, 1] == 0.0 and results[2].weights[0, 1] == 0.0
    exact = RangeSensorModel((10.0, 80.0), False, (0.0,) * 5, (0.0,) * 5, (0.0,) * 5)
    fusion = AdaptiveFusion((exact, exact), groups=1)
    results = [fuse(fusion, *pair_step([50.0] * 5, [50.0] * 5)) for _ in range(5)]
    assert results[-1].weights[0].tolist() == [0.5, 0.5] and results[-1].distance_cm[0] == 50.0


def test_fusion_state_survives_pickling():
    import pickle

    fusion = AdaptiveFusion((US_MODEL, IR_MODEL), groups=1)
    fuse(fusion, *pair_step([50.1, 49.8, 50.4, 50.1, 49.8], [50.0, 50.3, 49.9, 50.1, 50.0]))
    twin = pickle.loads(pickle.dumps(fusion))
    step = pair_step([51.0, 50.7, 51.3, 51.0, 51.3], [51.0, 50.8, 51.1, 51.2, 50.9])
    assert fuse(fusion, *step).distance_cm[0] == fuse(twin, *step).distance_cm[0]


@pytest.mark.parametrize("overrides, message", [
    ({"gate_sigma": 0.1}, r"adaptive_fusion.gate_sigma: must be in \[0.5, 100.0\]"),
    ({"stuck_samples": 1}, "adaptive_fusion.stuck_samples: must be 0"),
    ({"hold_steps": -1}, "adaptive_fusion.hold_steps: must be >= 0"),
    ({"gate_sigmaa": 3.0}, r"did you mean 'adaptive_fusion.gate_sigma'"),
])
def test_bad_fusion_settings_raise_config_errors(overrides, message):
    import gymnasium as gym

    with pytest.raises(ConfigError, match=message):
        gym.make("UGVAvoid-v0", adaptive_fusion=overrides)


# -- accuracy over 5-150 cm --------------------------------------------------------------------------------
def _wall(distance_cm: float, incidence_deg: float) -> World:
    hit_x = 1.0 + BODY.length_m / 2 + distance_cm / 100.0
    a = math.radians(incidence_deg)
    wall = Rectangle((hit_x + math.cos(a) * 0.05, 3.0 - math.sin(a) * 0.05), (3.0, 0.1), 90.0 - incidence_deg)
    return World(Layout(6.0, 6.0, StartPose(1.0, 3.0, 0.0), (5.5, 5.5), (wall,)), BODY)


def test_adaptive_fusion_beats_either_sensor_alone_and_the_paper_method_over_5_to_150_cm():
    suite = RealisticSensors(BODY)
    models = (suite.ultrasonic.fusion_model(), suite.infrared.fusion_model())
    alone = [AdaptiveFusion(models, suite.fusion.config) for _ in range(2)]
    paper = PaperFusion()
    rng = np.random.default_rng(4)
    errors = {"ultrasonic": [], "infrared": [], "paper": [], "adaptive": []}
    for cell in np.arange(5.0, 150.0, 5.0):
        for incidence in (0.0, 15.0, 30.0):
            world = _wall(float(cell + 5.0 * rng.random()), incidence)
            suite.reset([rng])
            for fusion in alone:
                fusion.reset()
            for _ in range(3):
                measurement = measure_in_world(suite, world, world.pose, rng)
                truth = measurement.true_distances_m[FRONT] * 100.0
                readings, valid = measurement.details["range_readings_cm"], measurement.details["range_valid"]
                errors["adaptive"].append(measurement.distances_cm[FRONT] - truth)
                errors["paper"].append(fuse(paper, readings).distance_cm[FRONT] - truth)
                for column, (name, fusion) in enumerate(zip(("ultrasonic", "infrared"), alone)):
                    masked = valid.copy()
                    masked[:, 1 - column] = False
                    errors[name].append(fuse(fusion, readings, masked).distance_cm[FRONT] - truth)
    rmse = {name: float(np.sqrt(np.mean(np.square(e)))) for name, e in errors.items()}
    assert rmse["adaptive"] < rmse["ultrasonic"] and rmse["adaptive"] < rmse["infrared"], rmse
    assert rmse["adaptive"] * 2.0 < rmse["paper"], rmse
