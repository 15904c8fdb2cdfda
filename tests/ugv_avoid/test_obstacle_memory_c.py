"""The obstacle memory's C port (ugv_gym.obstacle_memory_c) against ObstacleMemory: long random runs with
turns, far readings and no-reading flags, in double (to rounding) and in float32 (within 1e-3 cm), for the
default settings and others; what the C needs from libm. It lives with the glue tests: it needs both ugv_gym
and fnn_torch (the C toolchain helper)."""

import ctypes
import math

import numpy as np
import pytest

from c_harness import load_library, pointer, requires_cc
from fnn_torch.export import CExport, compile_c, undefined_symbols
from ugv_gym.geometry import RobotBody
from ugv_gym.obstacle_memory import ObstacleMemory, ObstacleMemoryConfig
from ugv_gym.obstacle_memory_c import obstacle_memory_c

HARNESS = """\
#include STEM_H
#include <stddef.h>
/* `steps` control steps of one run: fused (steps, 5) [cm], no_reading (steps, 5) or NULL, compass (steps,)
 * [rad], advanced (steps,) [m, 0 on the first] -> out (steps, 5) [cm]. */
void run_memory(int steps, const ugv_memory_real *fused, const unsigned char *no_reading,
                const ugv_memory_real *compass, const ugv_memory_real *advanced, ugv_memory_real start_x,
                ugv_memory_real start_y, ugv_memory_real *out)
{
    static ugv_memory memory;
    int t;
    ugv_memory_reset(&memory, start_x, start_y, compass[0]);
    for (t = 0; t < steps; ++t) {
        ugv_memory_observe(&memory, fused + (long)t * 5, no_reading == NULL ? NULL : no_reading + (long)t * 5,
                           compass[t], advanced[t], out + (long)t * 5);
    }
}
"""


def random_run(seed: int, steps: int = 600):
    """Readings of a robot weaving past obstacles: near hits in some groups, timeouts and far values in
    others, no-reading flags (some of them the "nearer than 10 cm" evidence), a compass that turns by up to
    +/-60 deg a step."""
    rng = np.random.default_rng(seed)
    fused = np.where(rng.random((steps, 5)) < 0.5, rng.uniform(3.0, 99.0, (steps, 5)), rng.choice([150.0, 400.0], (steps, 5)))
    no_reading = rng.random((steps, 5)) < 0.1
    fused[no_reading & (rng.random((steps, 5)) < 0.5)] = 8.0
    compass = np.cumsum(rng.uniform(-math.pi / 3, math.pi / 3, steps)) + 0.3
    advanced = np.where(np.arange(steps) == 0, 0.0, rng.choice([0.03, 0.05], steps))
    return fused, no_reading, compass, advanced


def python_memory(config, fused, no_reading, compass, advanced, start):
    memory = ObstacleMemory(RobotBody(), config)
    memory.reset(np.array([0]), np.array([start]), compass[:1])
    return np.concatenate([memory.observe(fused[t:t + 1], None if no_reading is None else no_reading[t:t + 1],
                                          compass[t:t + 1], advanced[t:t + 1]) for t in range(len(fused))])


def c_memory(library, dtype, fused, no_reading, compass, advanced, start):
    arrays = [np.ascontiguousarray(a, dtype=dtype) for a in (fused, compass, advanced)]
    flags = None if no_reading is None else np.ascontiguousarray(no_reading, dtype=np.uint8)
    out = np.zeros((len(fused), 5), dtype=dtype)
    real = ctypes.c_double if dtype == np.float64 else ctypes.c_float
    library.run_memory(ctypes.c_int(len(fused)), pointer(arrays[0]), None if flags is None else pointer(flags),
                       pointer(arrays[1]), pointer(arrays[2]), real(start[0]), real(start[1]), pointer(out))
    return out.astype(np.float64)


CONFIGS = {"default": ObstacleMemoryConfig(),
           "other": ObstacleMemoryConfig(max_age_steps=7, max_distance_m=0.6, max_range_cm=90.0, sector_half_width_deg=15.0)}


@requires_cc
@pytest.mark.parametrize("name", list(CONFIGS))
def test_c_memory_matches_python_in_double_and_float(name, tmp_path):
    config = CONFIGS[name]
    pair = CExport("memory", *obstacle_memory_c(config, RobotBody()))
    pair = CExport("memory", pair.header, '#include "memory.h"\n#include <math.h>\n' + pair.source)
    for seed, flags in ((1, True), (2, False)):
        fused, no_reading, compass, advanced = random_run(seed)
        no_reading = no_reading if flags else None
        start = (1.25, 2.5)
        expected = python_memory(config, fused, no_reading, compass, advanced, start)
        # The runs exercise the memory: many sectors hold a remembered hit nearer than the reading.
        assert (expected < fused - 1.0).mean() > 0.2
        for dtype, defines, tolerance in ((np.float64, ["-DUGV_MEMORY_DOUBLE", "-lm"], 1e-9), (np.float32, ["-lm"], 1e-3)):
            library = load_library(tmp_path / f"{name}{seed}{dtype.__name__}", pair, HARNESS, defines=defines)
            got = c_memory(library, dtype, fused, no_reading, compass, advanced, start)
            error = np.abs(np.minimum(got, 1e3) - np.minimum(expected, 1e3))
            worst = np.unravel_index(np.argmax(error), error.shape)
            assert error.max() <= tolerance, f"{name} {dtype.__name__}: {error.max():.3g} cm at step {worst}"


@requires_cc
def test_c_memory_compiles_strict_and_needs_only_libm(tmp_path):
    header, source = obstacle_memory_c(ObstacleMemoryConfig(), RobotBody())
    (tmp_path / "memory.h").write_text(header)
    (tmp_path / "memory.c").write_text('#include "memory.h"\n#include <math.h>\n' + source)
    assert "max_age_steps" not in header and "20 control steps" in header  # the settings are constants
    for defines in ([], ["-DUGV_MEMORY_DOUBLE"]):
        obj = compile_c([tmp_path / "memory.c"], tmp_path / f"memory{len(defines)}.o", object_only=True, extra=defines)
        # cos and sin (or their fused sincos), atan2 and sqrt: libm, nothing else (no heap, no libc).
        names = {name.rstrip("f") for name in undefined_symbols(obj)}
        assert names <= {"cos", "sin", "sincos", "atan2", "sqrt"}, names
        assert {"atan2", "sqrt"} <= names
