"""ugv_gym.fusion_c: the C port of the adaptive pair fusion, in the pair export-fnn writes (with a controller)
and compiled with the machine's compiler, against `AdaptiveFusion` on long random sequences (realistic sensor
models, harsh faults, 1..8 samples a step). It lives with the glue tests: it needs both ugv_gym and fnn_torch.

In double (UGV_FUSION_DOUBLE) the C matches Python to ~1e-12 with every flag equal; in float32 (the robot's
build) to a relative 1e-5, every flag and decision still equal.
"""

import ctypes

import numpy as np
import pytest

from c_harness import load_library, pointer, requires_cc, write_pair
from fnn_torch.export import CSection, compile_c, export_c, undefined_symbols
from fnn_torch.fnn import FuzzyNeuralNetwork
from ugv_gym.faults import FaultInjector, resolve_faults
from ugv_gym.fusion import NO_ANSWER_CM, AdaptiveFusion, AdaptiveFusionConfig, PaperFusion
from ugv_gym.fusion_c import pair_fusion_c
from ugv_gym.sensors import InfraredConfig, InfraredSensor, SensorConfig, UltrasonicConfig, UltrasonicSensor
from ugv_gym.validity import Windows

US_CONFIG, IR_CONFIG = UltrasonicConfig(), InfraredConfig()
HARNESS = """\
#include STEM_H
/* One group over `steps` control steps from a reset: readings and valid are steps x 2 x k (ultrasonic,
 * infrared); out is steps x 4 (distance, variance, two weights), flags steps x 2 (gated, no_reading). */
int run_pair(int steps, int k, const ugv_real *readings, const unsigned char *valid, ugv_real *out, int *flags)
{
    ugv_pair_state state;
    ugv_pair_result result;
    int s;
    ugv_pair_reset(&state);
    for (s = 0; s < steps; ++s) {
        const ugv_real *x = readings + (long)s * 2 * k;
        const unsigned char *v = valid + (long)s * 2 * k;
        if (ugv_fuse_pair(&state, x, v, x + k, v + k, k, &result) != 0) {
            return -1;
        }
        out[4 * s] = result.distance_cm;
        out[4 * s + 1] = result.variance_cm2;
        out[4 * s + 2] = result.weight[0];
        out[4 * s + 3] = result.weight[1];
        flags[2 * s] = result.gated;
        flags[2 * s + 1] = result.no_reading;
    }
    return 0;
}
"""
CONFIGS = {
    "default": AdaptiveFusionConfig(),
    # Every optional branch the other way: no residual memory, no stuck test, no hold, a tight gate.
    "branches": AdaptiveFusionConfig(gate_sigma=1.5, outlier_sigma=2.0, min_agreeing_fraction=0.8, residual_memory=0.0,
                                     stuck_samples=0, hold_steps=0),
}


def make_fusion(config: AdaptiveFusionConfig) -> AdaptiveFusion:
    models = (UltrasonicSensor(US_CONFIG, 1).fusion_model(), InfraredSensor(IR_CONFIG, 1).fusion_model())
    return AdaptiveFusion(models, config, far_cm=US_CONFIG.max_range_cm, groups=1)


def pair_sequence(rng: np.random.Generator, steps: int, k: int, faults: str = "harsh"):
    """(steps, 2, k) readings [cm] and validity of one group from the simulator's own sensor models and fault
    injector: a wandering distance, mostly within 100 cm, sometimes jumping anywhere up to 450 cm (fold-over
    below 7 cm, beyond every range), lost echoes."""
    ultrasonic, infrared = UltrasonicSensor(US_CONFIG, 1), InfraredSensor(IR_CONFIG, 1)
    ultrasonic.reset([rng])
    infrared.reset([rng])
    injector = FaultInjector(resolve_faults(faults), 1, Windows.of(SensorConfig(US_CONFIG, IR_CONFIG)))
    readings, valid = np.zeros((steps, 2, k)), np.zeros((steps, 2, k), dtype=bool)
    far = rng.random() < 0.3  # most sequences stay where both sensors see (the infrared: 10-80 cm)
    distance = rng.uniform(0.0, 450.0 if far else 100.0)
    for t in range(steps):
        jump = rng.random() < 0.05
        distance = float(np.clip(rng.uniform(0.0, 450.0) if jump else distance + rng.normal(0.0, 5.0), 0.0, 450.0))
        us, us_valid = ultrasonic.sample(np.array([[distance]]), np.array([[rng.random() > 0.15]]), k, [rng])
        ir, ir_valid = infrared.sample(np.array([[distance]]), k, [rng])
        # one robot, one group: (1, 1, 2, k)
        step_readings, step_valid = np.stack([us, ir], axis=2), np.stack([us_valid, ir_valid], axis=2)
        injector.apply(step_readings, step_valid, [rng])
        readings[t], valid[t] = step_readings[0, 0], step_valid[0, 0]
    return readings, valid


def python_fusion(config, readings, valid) -> tuple[np.ndarray, np.ndarray]:
    fusion = make_fusion(config)
    values, flags = [], []
    for step_readings, step_valid in zip(readings, valid):
        result = fusion.fuse(step_readings[None, None], step_valid[None, None])
        values.append([result.distance_cm[0, 0], result.variance_cm2[0, 0], *result.weights[0, 0]])
        flags.append([result.gated[0, 0], result.no_reading[0, 0]])
    return np.array(values), np.array(flags, dtype=int)


def c_fusion(library, dtype, readings, valid) -> tuple[np.ndarray, np.ndarray]:
    steps, _, k = readings.shape
    readings = np.ascontiguousarray(readings, dtype=dtype)
    valid = np.ascontiguousarray(valid, dtype=np.uint8)
    out, flags = np.zeros((steps, 4), dtype=dtype), np.zeros((steps, 2), dtype=np.intc)
    status = library.run_pair(ctypes.c_int(steps), ctypes.c_int(k), pointer(readings), pointer(valid), pointer(out), pointer(flags))
    assert status == 0
    return out.astype(np.float64), flags.astype(int)


@pytest.fixture(scope="module")
def libraries(tmp_path_factory):
    """(config name, "float" | "double") -> the compiled fusion (in a pair with a controller, as shipped)."""
    built = {}
    for name, config in CONFIGS.items():
        header, source = pair_fusion_c(make_fusion(config))
        pair = export_c(FuzzyNeuralNetwork.from_table2(), "robot", [CSection("pair fusion", header, source)])
        for mode, defines in (("float", []), ("double", ["-DUGV_FUSION_DOUBLE"])):
            built[name, mode] = load_library(tmp_path_factory.mktemp(f"{name}-{mode}"), pair, HARNESS, defines=defines)
    return built


@requires_cc
@pytest.mark.parametrize("config_name", list(CONFIGS))
def test_c_fusion_equals_python_on_random_sequences_with_faults(libraries, config_name):
    rng = np.random.default_rng(7)
    config = CONFIGS[config_name]
    compared = {"float": 0, "double": 0}
    seen = np.zeros(4, dtype=int)  # steps that were: gated, without a reading, fused from both, the whole count
    for _ in range(150):
        k = int(rng.integers(1, 9))
        readings, valid = pair_sequence(rng, 40, k)
        expected, expected_flags = python_fusion(config, readings, valid)
        got, flags = c_fusion(libraries[config_name, "double"], np.float64, readings, valid)
        assert (flags == expected_flags).all()
        np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-9)
        compared["double"] += len(got)
        # float32: Python on the same float32-rounded readings, so both see identical inputs.
        rounded = readings.astype(np.float32).astype(np.float64)
        expected, expected_flags = python_fusion(config, rounded, valid)
        got, flags = c_fusion(libraries[config_name, "float"], np.float32, rounded, valid)
        assert (flags == expected_flags).all()
        np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-5)
        compared["float"] += len(got)
        both = (expected[:, 2] > 0) & (expected[:, 3] > 0)
        seen += [expected_flags[:, 0].sum(), expected_flags[:, 1].sum(), both.sum(), len(both)]
    assert compared == {"float": 6000, "double": 6000}
    # The sequences exercised every branch: the gate, missing readings, true two-sensor fusion.
    assert seen[0] > 50 and seen[1] > 300 and seen[2] > 300, seen


@requires_cc
def test_c_fusion_hold_then_far_and_out_of_range_evidence(libraries):
    k = 5
    good = [[50.0] * k, [50.2] * k], [[True] * k, [True] * k]
    silent = [[NO_ANSWER_CM] * k, [np.nan] * k], [[False] * k, [False] * k]  # dropouts: no evidence
    below = [[1.0] * k, [150.0] * k], [[False] * k, [False] * k]  # ultrasonic under its 2 cm window
    steps = [good] + [silent] * 7 + [below] + [silent] * 2
    readings = np.array([s[0] for s in steps])
    valid = np.array([s[1] for s in steps])
    expected, expected_flags = python_fusion(CONFIGS["default"], readings, valid)
    got, flags = c_fusion(libraries["default", "double"], np.float64, readings, valid)
    assert (flags == expected_flags).all()
    np.testing.assert_allclose(got, expected, rtol=1e-12)
    # What that exercised: held for hold_steps (variance growing), then far, then the below-window limit.
    assert got[1:6, 0].tolist() == [got[0, 0]] * 5
    assert np.allclose(got[1:6, 1] - got[0, 1], 25.0 * np.arange(1, 6), rtol=1e-12)
    assert got[6:8, 0].tolist() == [400.0, 400.0] and got[8, 0] == 2.0 and got[9, 0] == 2.0


@requires_cc
def test_c_fusion_rejects_a_sample_count_it_has_no_room_for(libraries):
    library = libraries["default", "float"]
    for k in (0, 17):  # UGV_FUSION_MAX_SAMPLES is 16 by default
        readings = np.ones((1, 2, max(k, 1)), dtype=np.float32)
        valid = np.ones((1, 2, max(k, 1)), dtype=np.uint8)
        out, flags = np.zeros((1, 4), np.float32), np.zeros((1, 2), np.intc)
        assert library.run_pair(1, k, pointer(readings), pointer(valid), pointer(out), pointer(flags)) == -1


@requires_cc
def test_c_fusion_needs_no_library_and_is_deterministic(tmp_path):
    fusion = make_fusion(AdaptiveFusionConfig())
    assert pair_fusion_c(fusion) == pair_fusion_c(make_fusion(AdaptiveFusionConfig()))
    header, source = pair_fusion_c(fusion)
    assert "ugv_pair_state" in header and "State (ugv_pair_state" in header  # the state is documented
    pair = export_c(FuzzyNeuralNetwork.from_table2(), "robot", [CSection("pair fusion", header, source)])
    path = write_pair(tmp_path, pair)
    for defines in ([], ["-DUGV_FUSION_DOUBLE"]):
        obj = compile_c([path], tmp_path / "robot.o", object_only=True, extra=defines)
        assert undefined_symbols(obj) == []  # no sqrtf (the window is compared squared), no memcpy


def test_pair_fusion_c_refuses_the_paper_method():
    with pytest.raises(ValueError, match="adaptive estimator, got PaperFusion"):
        pair_fusion_c(PaperFusion())
    for max_samples in (0, 10**9):  # 10^9 made C that overflowed its stack at the first call
        with pytest.raises(ValueError, match=r"max_samples must be in \[1, 256\]"):
            pair_fusion_c(make_fusion(AdaptiveFusionConfig()), max_samples=max_samples)
