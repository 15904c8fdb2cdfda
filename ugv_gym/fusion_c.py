"""The adaptive pair fusion (`ugv_gym.fusion.AdaptiveFusion`) ported to C, for the robot to fuse on board.

`pair_fusion_c(fusion)` writes the C of one group's fusion (one ultrasonic + one infrared sensor) with the
sensor models and settings of `fusion` as constants; `export-fnn --format c` puts it in the same header +
source pair as the controller. It is a line-by-line port of the estimator's kernel (`_estimate`) and of one group of
`AdaptiveFusion.fuse` (same validity rules, median and outlier window, stuck test, consistency gate, Eq. 4
weights, out-of-range evidence, hold and far rules, same state), kept beside the module it ports so that a
change there is seen here; tests/ugv_gym/test_fusion_c.py holds the two to each other on long random
sequences with faults.

Two changes of arithmetic, not of the mathematics, keep the C free of libm and accurate in float32:

- the outlier window |x - median| <= sqrt(outlier_sigma^2 var + res^2) is tested squared (no `sqrtf`);
- the sum of squared deviations behind the residual ratio is taken in two passes, sum (x - mean)^2, where
  Python uses sum x^2 - n mean^2, which cancels catastrophically in float32 (readings of 400 cm, deviations
  of 2 cm).

Both change only rounding at the boundaries; with `UGV_FUSION_DOUBLE` defined the C matches Python to
about 1e-12.

This module writes text only; it imports neither torch nor fnn_torch (ugv_gym must not).
"""

from __future__ import annotations

import math
from typing import Sequence

from ugv_gym.fusion import MIN_VARIANCE_CM2, AdaptiveFusion, RangeSensorModel, polynomial_coefficients

#: Largest number of samples per sensor and step the C accepts (its sort buffers live on the stack).
DEFAULT_MAX_SAMPLES = 16
#: The ceiling of max_samples: the env takes at most 100 samples per step, and the C's buffers then stay a
#: few kB of stack (a microcontroller's whole stack may be 8 kB; 10^9 samples overflowed any stack at once).
MAX_SAMPLES_LIMIT = 256
_SENSORS = ("us", "ir")


def _real(value: float) -> str:
    """A constant in the C's `ugv_real` (float or double): the double's shortest repr, cast."""
    if not math.isfinite(value):
        raise ValueError(f"fusion export: {value!r} is not finite")
    return f"UGV_R({float(value)!r})"


def _polynomial(name: str, coefficients: Sequence[float]) -> str:
    """A C function of d with the same Horner evaluation as `ugv_gym.fusion` (`polynomial_coefficients`: the
    same cut at the highest non-zero coefficient, same order of operations, so double results are bit for bit Python's)."""
    c = polynomial_coefficients(coefficients)
    expression = _real(c[-1])
    for coefficient in reversed(c[:-1]):
        expression = f"{_real(coefficient)} + d * ({expression})"
    body = f"    return {expression};" if len(c) > 1 else f"    (void)d;\n    return {expression};"
    return f"static ugv_real {name}(ugv_real d)\n{{\n{body}\n}}\n"


def _model_row(model: RangeSensorModel) -> str:
    low, high = model.valid_range_cm
    return f"    {{ {_real(low)}, {_real(high)}, {1 if model.invalid_is_lost else 0} }}"


def pair_fusion_c(fusion: AdaptiveFusion, max_samples: int = DEFAULT_MAX_SAMPLES) -> tuple[str, str]:
    """The C of one group's adaptive fusion with `fusion`'s models and settings.

    Args:
        fusion: the Python estimator whose models (ultrasonic, infrared), settings and `far_cm` the C gets.
        max_samples: the most samples per sensor and step the C accepts (the default can be raised at
            compile time with -DUGV_FUSION_MAX_SAMPLES=n).

    Returns:
        (header text, source text); deterministic.

    Raises:
        ValueError: not an AdaptiveFusion, or a non-finite model value.
    """
    if not isinstance(fusion, AdaptiveFusion):
        raise ValueError(f"fusion export: the C port is of the adaptive estimator, got {type(fusion).__name__}")
    if not 1 <= max_samples <= MAX_SAMPLES_LIMIT:
        raise ValueError(f"fusion export: max_samples must be in [1, {MAX_SAMPLES_LIMIT}], got {max_samples}")
    cfg = fusion.config
    us, ir = fusion.models
    header = f"""\
/* The adaptive fusion of one sensor group: one ultrasonic + one infrared range sensor on one mount
 * (ugv_gym.fusion.AdaptiveFusion, ported). One ugv_fuse_pair call is one control step of one group:
 *   in:  the k samples of each sensor [cm] taken while the robot stands still (multiple sampling), and
 *        the driver's validity flag of each (nonzero = valid). The ultrasonic reads its maximum range
 *        ({us.valid_range_cm[1]:g} cm) on a timeout; a sample the driver did not deliver is negative or NaN (invalid).
 *   out: the fused distance [cm] (always finite), its variance [cm^2], each sensor's weight (summing to 1,
 *        or both 0 without a reading), gated (the pair disagreed beyond {cfg.gate_sigma:g} sigma and the nearer
 *        reading was taken: the infrared fold-over guard) and no_reading (no valid reading: out-of-range
 *        evidence, a held value, or {fusion.far_cm:g} cm).
 * Feed the fused distance, clipped to 0..100, to fnn_steer as d1..d5 (for a controller on the obstacle
 * memory, FNN_OBSTACLE_MEMORY 1: through ugv_memory_observe first).
 *
 * State (ugv_pair_state, one per group: five on the robot; ugv_pair_reset each at the start of a run):
 *   per sensor: residual_ratio, the running ratio of observed to modelled sample variance (memory
 *     {cfg.residual_memory:g} per step; it scales the modelled noise when above 1), and flat_run / flat_value, the
 *     run of identical all-valid readings behind the stuck test ({cfg.stuck_samples} samples);
 *   per group: the last fused distance and variance, and the steps without a reading (held for
 *     {cfg.hold_steps} steps, the variance growing by {cfg.hold_variance_growth_cm2:g} cm^2 a step, then {fusion.far_cm:g} cm).
 * Arithmetic in ugv_real: float, or double where UGV_FUSION_DOUBLE is defined when compiling. */
#ifdef UGV_FUSION_DOUBLE
typedef double ugv_real;
#else
typedef float ugv_real;
#endif

#ifndef UGV_FUSION_MAX_SAMPLES
#define UGV_FUSION_MAX_SAMPLES {max_samples} /* most samples per sensor and step (k) */
#endif

typedef struct {{
    ugv_real residual_ratio; /* observed / modelled per-sample variance, running mean; starts at 1 */
    int flat_run;            /* all-valid samples in a row that repeated flat_value exactly */
    ugv_real flat_value;     /* that value [cm]; +infinity: none yet */
}} ugv_sensor_state;

typedef struct {{
    ugv_sensor_state sensor[2]; /* 0 = ultrasonic, 1 = infrared */
    int has_last;               /* a fused value to hold exists */
    ugv_real last_distance_cm;
    ugv_real last_variance_cm2;
    int steps_without;          /* control steps without a reading or evidence, in a row */
}} ugv_pair_state;

typedef struct {{
    ugv_real distance_cm;  /* fused distance [cm], finite */
    ugv_real variance_cm2; /* its variance [cm^2] (Eq. 5, or the hold / out-of-range rule) */
    ugv_real weight[2];    /* weight of the ultrasonic and the infrared reading */
    int gated;             /* the pair disagreed beyond the gate; the nearer reading was taken */
    int no_reading;        /* no sensor had a valid reading */
}} ugv_pair_result;

/* ugv_pair_reset: forget a run (held value, residual ratios, stuck counters). */
void ugv_pair_reset(ugv_pair_state *state);

/* ugv_fuse_pair: fuse one control step of one group (see above); samples = k, 1..UGV_FUSION_MAX_SAMPLES.
 * Returns 0, or -1 (nothing changed) when samples is out of range. */
int ugv_fuse_pair(ugv_pair_state *state, const ugv_real us_cm[], const unsigned char us_valid[],
                  const ugv_real ir_cm[], const unsigned char ir_valid[], int samples, ugv_pair_result *result);
"""
    polynomials = "\n".join(
        _polynomial(f"ugv_{prefix}_{kind}", getattr(model, field))
        for prefix, model in zip(_SENSORS, (us, ir))
        for kind, field in (("noise", "noise_variance"), ("systematic", "systematic_variance"),
                            ("resolution2", "resolution_squared")))
    source = f"""\
#define UGV_R(x) ((ugv_real)(x))

/* Each sensor's model (RangeSensorModel): the valid window [cm], whether an invalid sample is a lost one
 * (an ultrasonic timeout) or a reading outside the window (the infrared), and its variances [cm^2] as
 * polynomials of the distance d [cm]: per sample, per run (systematic), and the resolution squared. */
{polynomials}
/* The variances of sensor 0 (ultrasonic) or 1 (infrared) at distance d [cm]. */
static ugv_real ugv_noise(int sensor, ugv_real d)
{{
    return sensor == 0 ? ugv_us_noise(d) : ugv_ir_noise(d);
}}

static ugv_real ugv_systematic(int sensor, ugv_real d)
{{
    return sensor == 0 ? ugv_us_systematic(d) : ugv_ir_systematic(d);
}}

static ugv_real ugv_resolution2(int sensor, ugv_real d)
{{
    return sensor == 0 ? ugv_us_resolution2(d) : ugv_ir_resolution2(d);
}}

typedef struct {{
    ugv_real low_cm, high_cm;
    int invalid_is_lost;
}} ugv_sensor_model;

static const ugv_sensor_model ugv_models[2] = {{
{_model_row(us)},
{_model_row(ir)},
}};

/* The settings (AdaptiveFusionConfig) and the far value. */
static const ugv_real ugv_gate2 = {_real(cfg.gate_sigma ** 2)};           /* gate_sigma^2 */
static const ugv_real ugv_outlier2 = {_real(cfg.outlier_sigma ** 2)};     /* outlier_sigma^2 */
static const ugv_real ugv_min_agreeing = {_real(cfg.min_agreeing_fraction)};
static const ugv_real ugv_residual_memory = {_real(cfg.residual_memory)};
static const int ugv_stuck_samples = {int(cfg.stuck_samples)};
static const int ugv_hold_steps = {int(cfg.hold_steps)};
static const ugv_real ugv_hold_growth_cm2 = {_real(cfg.hold_variance_growth_cm2)};
static const ugv_real ugv_far_cm = {_real(fusion.far_cm)};
static const ugv_real ugv_min_variance_cm2 = {_real(MIN_VARIANCE_CM2)};

/* Insert value into the sorted x[0..n-1]; returns n + 1. Sorting by insertion while collecting (k is a
 * handful of samples) also keeps compilers from turning a plain copy loop into a memcpy call. */
static int ugv_insert_sorted(ugv_real *x, int n, ugv_real value)
{{
    int j;
    for (j = n; j > 0 && x[j - 1] > value; --j) {{
        x[j] = x[j - 1];
    }}
    x[j] = value;
    return n + 1;
}}

/* the estimator's stuck test: all-valid samples that repeat one value continue a run long enough to call
 * the sensor stuck; only a sensor whose noise exceeds its resolution cannot repeat itself by chance. */
static int ugv_is_stuck(ugv_sensor_state *s, int sensor, const ugv_real *samples, int k)
{{
    const ugv_real first = samples[0];
    s->flat_run = first == s->flat_value ? s->flat_run + k : k;
    s->flat_value = first;
    return s->flat_run >= ugv_stuck_samples && ugv_noise(sensor, first) > ugv_resolution2(sensor, first);
}}

/* the estimator (_estimate): robust mean [cm] and its variance [cm^2] of one step's samples; 0 when the
 * sensor has no reading (too few valid samples that agree, or stuck). Updates the sensor's state. */
static int ugv_estimate(ugv_sensor_state *s, int sensor, const ugv_real *samples, const unsigned char *valid, int k,
                        ugv_real *mean_out, ugv_real *variance_out)
{{
    const ugv_sensor_model *m = &ugv_models[sensor];
    ugv_real readings[UGV_FUSION_MAX_SAMPLES];
    ugv_real needed, median, noise_var, scaled_noise_var, window2, sum = UGV_R(0.0), mean, variance;
    int n = 0, count = 0, all_valid = 1, first_kept = -1, i;

    for (i = 0; i < k; ++i) {{
        if (!valid[i]) {{
            all_valid = 0;
        }}
    }}
    if (!all_valid) {{
        s->flat_run = 0;
        for (i = 0; i < k; ++i) {{
            if (valid[i]) {{
                n = ugv_insert_sorted(readings, n, samples[i]);
            }}
        }}
        /* Lost samples (ultrasonic timeouts) say nothing about the valid ones; out-of-window ones do. */
        needed = ugv_min_agreeing * (ugv_real)(m->invalid_is_lost ? n : k);
        if (n == 0 || (ugv_real)n < needed) {{
            return 0;
        }}
    }} else {{
        if (ugv_stuck_samples) {{
            int same = 1;
            for (i = 1; i < k; ++i) {{
                if (samples[i] != samples[0]) {{
                    same = 0;
                }}
            }}
            if (same) {{
                if (ugv_is_stuck(s, sensor, samples, k)) {{
                    return 0;
                }}
            }} else {{
                s->flat_run = 0;
            }}
        }}
        for (i = 0; i < k; ++i) {{
            n = ugv_insert_sorted(readings, n, samples[i]);
        }}
        needed = ugv_min_agreeing * (ugv_real)k;
    }}
    median = readings[(n - 1) / 2];
    noise_var = ugv_noise(sensor, median);
    if (noise_var < ugv_min_variance_cm2) {{
        noise_var = ugv_min_variance_cm2;
    }}
    scaled_noise_var = s->residual_ratio > UGV_R(1.0) ? noise_var * s->residual_ratio : noise_var;
    /* Spikes and ghost echoes: keep the samples within outlier_sigma of the median plus one resolution step
     * (compared squared: no sqrt). The kept samples are contiguous in sorted order, summed in that order. */
    window2 = ugv_outlier2 * scaled_noise_var + ugv_resolution2(sensor, median);
    for (i = 0; i < n; ++i) {{
        const ugv_real deviation = readings[i] - median;
        if (deviation * deviation <= window2) {{
            if (first_kept < 0) {{
                first_kept = i;
            }}
            sum += readings[i];
            ++count;
        }}
    }}
    if ((ugv_real)count < needed) {{
        return 0;
    }}
    mean = sum / (ugv_real)count;
    if (ugv_residual_memory != UGV_R(0.0) && count >= 2) {{
        /* Two passes: sum (x - mean)^2 does not cancel as sum x^2 - n mean^2 does in float32. */
        ugv_real squares = UGV_R(0.0);
        for (i = first_kept; i < first_kept + count; ++i) {{
            const ugv_real deviation = readings[i] - mean;
            squares += deviation * deviation;
        }}
        s->residual_ratio += ugv_residual_memory * (squares / ((ugv_real)(count - 1) * noise_var) - s->residual_ratio);
    }}
    variance = scaled_noise_var / (ugv_real)count + ugv_systematic(sensor, mean);
    *mean_out = mean;
    *variance_out = variance > ugv_min_variance_cm2 ? variance : ugv_min_variance_cm2;
    return 1;
}}

/* _out_of_range: 1 when most samples read below the valid window (limit = its low end),
 * 2 when most read at or beyond its high end (an ultrasonic timeout: nothing heard within it), else 0. */
static int ugv_out_of_range(const ugv_sensor_model *m, const ugv_real *samples, int k, ugv_real *limit)
{{
    const ugv_real half = (ugv_real)k / UGV_R(2.0);
    int below = 0, beyond = 0, i;
    for (i = 0; i < k; ++i) {{
        if (samples[i] >= UGV_R(0.0) && samples[i] < m->low_cm) {{ /* negative: no answer, not a reading */
            ++below;
        }}
        if (samples[i] >= m->high_cm) {{
            ++beyond;
        }}
    }}
    if ((ugv_real)below > half) {{
        *limit = m->low_cm;
        return 1;
    }}
    if ((ugv_real)beyond > half) {{
        *limit = m->high_cm;
        return 2;
    }}
    return 0;
}}

void ugv_pair_reset(ugv_pair_state *state)
{{
    int i;
    for (i = 0; i < 2; ++i) {{
        state->sensor[i].residual_ratio = UGV_R(1.0);
        state->sensor[i].flat_run = 0;
        state->sensor[i].flat_value = (ugv_real)INFINITY;
    }}
    state->has_last = 0;
    state->last_distance_cm = UGV_R(0.0);
    state->last_variance_cm2 = UGV_R(0.0);
    state->steps_without = 0;
}}

int ugv_fuse_pair(ugv_pair_state *state, const ugv_real us_cm[], const unsigned char us_valid[],
                  const ugv_real ir_cm[], const unsigned char ir_valid[], int samples, ugv_pair_result *result)
{{
    ugv_real mean_a = UGV_R(0.0), var_a = UGV_R(0.0), mean_b = UGV_R(0.0), var_b = UGV_R(0.0);
    ugv_real distance, variance, weight_a = UGV_R(0.0), weight_b = UGV_R(0.0);
    int has_a, has_b, gated = 0, missing = 0, held = 0;

    if (samples < 1 || samples > UGV_FUSION_MAX_SAMPLES) {{
        return -1;
    }}
    has_a = ugv_estimate(&state->sensor[0], 0, us_cm, us_valid, samples, &mean_a, &var_a);
    has_b = ugv_estimate(&state->sensor[1], 1, ir_cm, ir_valid, samples, &mean_b, &var_b);
    if (has_a && has_b) {{
        const ugv_real difference = mean_b - mean_a;
        if (difference * difference > ugv_gate2 * (var_a + var_b)) {{
            /* Consistency gate (fold-over guard): the pair disagrees; take the nearer reading alone. */
            gated = 1;
            if (difference >= UGV_R(0.0)) {{
                weight_a = UGV_R(1.0);
                distance = mean_a;
                variance = var_a;
            }} else {{
                weight_b = UGV_R(1.0);
                distance = mean_b;
                variance = var_b;
            }}
        }} else {{
            /* Eq. 4 weights, Eq. 2 fused value, Eq. 5 fused variance. */
            const ugv_real inverse_a = UGV_R(1.0) / var_a, inverse_b = UGV_R(1.0) / var_b;
            const ugv_real total = inverse_a + inverse_b;
            weight_a = inverse_a / total;
            weight_b = inverse_b / total;
            distance = weight_a * mean_a + weight_b * mean_b;
            variance = UGV_R(1.0) / total;
        }}
    }} else if (has_a) {{
        weight_a = UGV_R(1.0);
        distance = mean_a;
        variance = var_a;
    }} else if (has_b) {{
        weight_b = UGV_R(1.0);
        distance = mean_b;
        variance = var_b;
    }} else {{
        /* No reading: out-of-range evidence (below wins: the conservative value), else hold, else far. */
        ugv_real limit_a = UGV_R(0.0), limit_b = UGV_R(0.0);
        const int kind_a = ugv_out_of_range(&ugv_models[0], us_cm, samples, &limit_a);
        const int kind_b = ugv_out_of_range(&ugv_models[1], ir_cm, samples, &limit_b);
        missing = 1;
        if (kind_a == 1 || kind_b == 1) {{
            distance = kind_a == 1 && kind_b == 1 ? (limit_a < limit_b ? limit_a : limit_b) : (kind_a == 1 ? limit_a : limit_b);
            variance = distance * distance;
        }} else if (kind_a == 2 || kind_b == 2) {{
            distance = kind_a == 2 && kind_b == 2 ? (limit_a > limit_b ? limit_a : limit_b) : (kind_a == 2 ? limit_a : limit_b);
            variance = distance * distance;
        }} else {{
            held = 1;
            state->steps_without += 1;
            if (state->has_last && state->steps_without <= ugv_hold_steps) {{
                distance = state->last_distance_cm;
                variance = state->last_variance_cm2 + ugv_hold_growth_cm2 * (ugv_real)state->steps_without;
            }} else {{
                distance = ugv_far_cm;
                variance = ugv_far_cm * ugv_far_cm;
            }}
        }}
    }}
    if (!missing || !held) {{
        state->has_last = 1;
        state->last_distance_cm = distance;
        state->last_variance_cm2 = variance;
        state->steps_without = 0;
    }}
    result->distance_cm = distance;
    result->variance_cm2 = variance;
    result->weight[0] = weight_a;
    result->weight[1] = weight_b;
    result->gated = gated;
    result->no_reading = missing;
    return 0;
}}
"""
    return header, source
