"""Section 3.1 of the paper: adaptive weighted fusion of the sensor pairs (Eqs. 2-7), and an estimator that adapts.

- Eqs. 2-7 are pure functions named by their equation (`eq2_fused_value` ... `eq7_running_variance`), written
  over the n sensors of one group as the paper writes them. Eqs. 2, 4 and 5 are compiled (numba) and the
  adaptive estimator's kernel calls the same compiled functions.
- `PaperFusion` applies them literally over the k samples of a control step. With n = 2 sensors, every
  sample's deviations from the pair's mean (Eq. 6) are equal in magnitude, so Eq. 7 gives both sensors the
  same variance and Eq. 4 always weighs them 0.5 / 0.5 (docs/design.md 5.7): the paper's estimator cannot adapt.
  It has no notion of an invalid reading either: timeouts and out-of-range values are averaged in.
- `AdaptiveFusion` (the default) weighs each sensor by a variance taken from its own model as a function of
  the distance (per-sample noise over the number of samples kept, plus the per-episode systematic error
  that averaging cannot remove), scaled up by the sensor's own residuals over recent steps. Invalid readings
  get weight 0, outlying samples are rejected, a noisy sensor that keeps repeating one value is treated as
  stuck, and a pair that disagrees beyond `gate_sigma` takes the nearer reading and flags it (the infrared
  fold-over below its range; the ultrasonic cone seeing an object off the axis). The rule for a group with
  no valid reading is in `AdaptiveFusion`'s docstring.

Both are batch-native: one `fuse` call fuses one control step of M robots (slots `index` of a fusion built
for `count` robots; `ugv_gym.slots`), readings (M, groups, n sensors, k samples) [cm]; the single env and the
replay of a sensor log are the batch of one. The adaptive estimator runs as one numba kernel over robots
and groups, its running state (residual ratios, stuck counters, held values) in arrays with the robot axis
first.

`NO_ANSWER_CM` (-1) marks a sample the sensor did not deliver at all (a dropout: the driver got no answer),
as opposed to an invalid reading (a timeout, a value out of range); NaN is taken the same way (a log with
gaps), and never reaches the output. A sentinel rather than NaN in the simulated readings keeps `info`
comparable with ==, which Gymnasium's env checker relies on. Units: distances in cm, variances in cm^2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from numba import njit

from ugv_common.config import ConfigError, check_count, check_range
from ugv_gym.slots import slots

FUSION_METHODS = ("adaptive", "paper")
# Variances are floored here so that an exact (noise-free) sensor model still gives finite Eq. 4 weights.
MIN_VARIANCE_CM2 = 1e-12
_INF = math.inf
_NAN = math.nan
NO_ANSWER_CM = -1.0  # a reading the sensor did not deliver (dropout); any negative value or NaN counts as one


# -- Eqs. 2-7 ---------------------------------------------------------------------------------------------
@njit(cache=True)
def _eq2(values, weights):
    total = 0.0
    for i in range(values.shape[0]):
        if weights[i]:
            total += weights[i] * values[i]
    return total


@njit(cache=True)
def _eq4(variances, out):
    exact = 0
    for v in variances:
        if v == 0.0:
            exact += 1
    if exact:
        for i in range(variances.shape[0]):
            out[i] = 1.0 / exact if variances[i] == 0.0 else 0.0
        return
    total = 0.0
    for v in variances:
        total += 1.0 / v
    for i in range(variances.shape[0]):
        out[i] = (1.0 / variances[i]) / total if total > 0.0 else 0.0


@njit(cache=True)
def _eq5(variances):
    total = 0.0
    for v in variances:
        if v == 0.0:
            return 0.0
        total += 1.0 / v
    return 1.0 / total if total > 0.0 else np.inf


def eq2_fused_value(values: Sequence[float], weights: Sequence[float]) -> float:
    """Eq. 2: the fused value X = sum_i phi_i X_i (weights summing to 1).

    Sensors with weight 0 do not take part (their value may be anything, even inf).
    """
    return float(_eq2(np.asarray(values, dtype=float), np.asarray(weights, dtype=float)))


def eq3_fused_variance(weights: Sequence[float], variances: Sequence[float]) -> float:
    """Eq. 3: variance of the fused value for any weights, sigma^2 = sum_i phi_i^2 sigma_i^2 (independent errors)."""
    return sum([w * w * v for w, v in zip(weights, variances) if w])


def eq4_weights(variances: Sequence[float]) -> list[float]:
    """Eq. 4: the weights that minimise Eq. 3, phi_i = 1 / (sigma_i^2 sum_j 1 / sigma_j^2).

    Args:
        variances: sigma_i^2 of the n sensors; `inf` marks a sensor without a reading.

    Returns:
        n weights summing to 1 over the sensors with a finite variance (0 for the others); where some
        variances are 0, those sensors share the weight equally (Eq. 4's limit); all 0 when no sensor has
        a reading.
    """
    variances = np.asarray(variances, dtype=float)
    out = np.empty(len(variances))
    _eq4(variances, out)
    return out.tolist()


def eq5_fused_variance(variances: Sequence[float]) -> float:
    """Eq. 5: the fused variance with the Eq. 4 weights, sigma^2 = 1 / sum_i (1 / sigma_i^2).

    Never larger than the smallest input variance. `inf` inputs (no reading) add nothing; the result is
    `inf` when no sensor has a reading and 0 when one is exact.
    """
    return float(_eq5(np.asarray(variances, dtype=float)))


def eq6_sample_mean(samples: Sequence[Sequence[float]]) -> list[float]:
    """Eq. 6: the mean over the n sensors at each sample, X(k) = (1/n) sum_i X_i(k).

    Args:
        samples: k rows (samples) of n readings (sensors).
    """
    return [math.fsum(row) / len(row) for row in samples]


def eq7_running_variance(samples: Sequence[Sequence[float]]) -> list[list[float]]:
    """Eq. 7: each sensor's variance at sample k, sigma_i^2(k) = (1/k) sum_{s<=k} (X_i(s) - X(s))^2.

    Args:
        samples: k rows (samples) of n readings (sensors).

    Returns:
        k rows of n variances: the running estimate after each sample (the last row uses all k samples).
    """
    running = [0.0] * len(samples[0])
    rows = []
    for s, (row, mean) in enumerate(zip(samples, eq6_sample_mean(samples)), start=1):
        running = [total + (x - mean) ** 2 for total, x in zip(running, row)]
        rows.append([total / s for total in running])
    return rows



# -- results ---------------------------------------------------------------------------------------------------
@dataclass
class FusionResult:
    """One control step's fused output for all groups of M robots.

    Attributes:
        distance_cm: (M, groups) fused distance [cm]; always finite.
        variance_cm2: (M, groups) its variance (Eq. 5 over the sensors used) [cm^2]; finite.
        weights: (M, groups, n) weight of each sensor (0 for sensors not used); each row sums to 1 where the
            group had a reading, to 0 where it had none.
        gated: (M, groups) the pair disagreed beyond the consistency gate and the nearer reading was taken.
        no_reading: (M, groups) no sensor had a valid reading (see the estimator for what it reads then).
    """

    distance_cm: np.ndarray
    variance_cm2: np.ndarray
    weights: np.ndarray
    gated: np.ndarray
    no_reading: np.ndarray


class PaperFusion:
    """The paper's algorithm read literally (section 3.1), over the k samples of one control step.

    Per group: Eq. 6 mean of each sample, Eq. 7 running variance of each sensor after the k-th sample, Eq. 4
    weights, Eq. 2 fused value, Eq. 5 fused variance. Eq. 2 is applied to each sensor's mean over the k
    samples (the output "after multiple sampling"; applying it to the last sample alone would throw k - 1
    samples away and make the method look worse than it is). Readings are used as they are, timeouts and
    out-of-range values included: the paper defines no validity test. Two minimal extensions keep the output
    defined: a sensor that did not deliver every sample this step (a dropout: negative or NaN) is left out,
    and a group where no sensor delivered reads `far_cm`; when every sample of the sensors agrees exactly, Eq. 7 gives 0
    and Eq. 4's limit (equal weights) applies. The equations run robot by robot and group by group (the
    paper's method is a reference, not a throughput path).

    Args:
        far_cm: what a group reads when none of its sensors delivered a sample [cm].
        groups, count: kept for the common interface (the method is stateless).
    """

    def __init__(self, far_cm: float = 400.0, groups: int = 5, count: int = 1):
        self.far_cm = far_cm
        self.groups = groups
        self.count = count

    def reset(self, index=None) -> None:
        """Stateless: Eq. 7 restarts with every control step."""

    def fuse(self, readings: np.ndarray, valid: np.ndarray | None = None, index=None) -> FusionResult:
        """Fuse readings [cm] given as (M, groups, n sensors, k samples); `valid` and `index` are accepted
        for the common interface and ignored."""
        readings = np.asarray(readings, dtype=float)
        shape = readings.shape
        distances, variances = np.empty(shape[:2]), np.empty(shape[:2])
        weights, missing = np.zeros(shape[:3]), np.zeros(shape[:2], dtype=bool)
        for m, robot in enumerate(readings.tolist()):
            for g, sensors in enumerate(robot):
                answered = [i for i, column in enumerate(sensors) if all(x >= 0.0 for x in column)]  # False for NaN
                if not answered:
                    distances[m, g], variances[m, g], missing[m, g] = self.far_cm, self.far_cm**2, True
                    continue
                columns = [sensors[i] for i in answered]
                samples = list(zip(*columns))  # k rows of n readings, as Eqs. 6-7 index them
                sensor_variances = eq7_running_variance(samples)[-1]
                answered_weights = eq4_weights(sensor_variances)
                sensor_means = [math.fsum(column) / len(column) for column in columns]
                weights[m, g, answered] = answered_weights
                distances[m, g] = eq2_fused_value(sensor_means, answered_weights)
                variances[m, g] = eq5_fused_variance(sensor_variances)
        return FusionResult(distances, variances, weights, np.zeros(shape[:2], dtype=bool), missing)


# -- the adaptive estimator ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class RangeSensorModel:
    """What the adaptive fusion knows about one range sensor.

    The variances are polynomials in the distance d [cm]: each holds the coefficients of d^0 .. d^4 (a value
    is sum_i c_i d^i).

    Attributes:
        valid_range_cm: (low, high) window of valid readings [cm]; an invalid reading below or above it is
            evidence that the object is nearer or farther than that.
        invalid_is_lost: an invalid sample is a lost one (an ultrasonic timeout: the echo did not come back)
            that says nothing about the valid ones; otherwise it is a reading outside the window (the
            infrared), and the valid samples of a step that straddles an end of the window are a biased
            subset.
        noise_variance: variance of one sample [cm^2], quantisation included.
        systematic_variance: variance of the error shared by all samples of an episode [cm^2]
            (temperature, calibration, cone geometry): averaging samples does not reduce it.
        resolution_squared: square of the reading's resolution [cm^2]; a sensor whose noise variance is
            below it may legitimately repeat a value, so it is never called stuck.
    """

    valid_range_cm: tuple[float, float]
    invalid_is_lost: bool
    noise_variance: tuple[float, float, float, float, float]
    systematic_variance: tuple[float, float, float, float, float]
    resolution_squared: tuple[float, float, float, float, float]



def polynomial_coefficients(coefficients: Sequence[float]) -> list[float]:
    """The coefficients c_0 .. c_m of d -> sum_i c_i d^i cut at the highest non-zero one (at least c_0): the
    estimator (and its C port, `ugv_gym.fusion_c`) evaluates them by Horner's rule from c_m down, so the
    zero terms of a degree-4 form cost nothing."""
    c = [float(x) for x in coefficients]
    while len(c) > 1 and c[-1] == 0.0:
        c.pop()
    return c


@njit(cache=True)
def _horner(coefficients, degree, d):
    value = coefficients[degree]
    for i in range(degree - 1, -1, -1):
        value = coefficients[i] + d * value
    return value


@dataclass(frozen=True)
class AdaptiveFusionConfig:
    """Settings of `fusion="adaptive"`.

    Attributes:
        gate_sigma: the pair is inconsistent when its readings differ by more than this many standard
            deviations of their difference; the nearer reading is then taken and flagged.
        outlier_sigma: a sample farther than this many per-sample standard deviations (plus one resolution
            step) from its sensor's median is rejected.
        min_agreeing_fraction: a sensor has a reading only when at least this fraction of its samples are
            valid and agree (survive the outlier test), counted over its valid samples when invalid ones are
            lost ones (ultrasonic), over all k otherwise (infrared: the valid samples of a step straddling
            80 cm are a biased subset); scattered outliers (spikes) then give no reading either.
        residual_memory: weight of the newest step in each sensor's running ratio of observed to modelled
            sample variance (0: trust the model alone); the ratio scales the modelled noise, never below 1.
        stuck_samples: a noisy sensor that repeats exactly one reading this many samples in a row is treated
            as stuck (weight 0); 0 turns the check off.
        hold_steps: control steps a group with neither a reading nor out-of-range evidence holds its last
            fused value (5 steps: 25 cm of travel).
        hold_variance_growth_cm2: variance added to a held value per step [cm^2] (25: the robot moves up to
            one 5 cm step per control step).
    """

    gate_sigma: float = 3.0
    outlier_sigma: float = 3.0
    min_agreeing_fraction: float = 0.5
    residual_memory: float = 0.1
    stuck_samples: int = 10
    hold_steps: int = 5
    hold_variance_growth_cm2: float = 25.0

    def __post_init__(self) -> None:
        p = "adaptive_fusion."
        check_range(p + "gate_sigma", self.gate_sigma, 0.5, 100.0)
        check_range(p + "outlier_sigma", self.outlier_sigma, 0.5, 100.0)
        check_range(p + "min_agreeing_fraction", self.min_agreeing_fraction, 0.0, 1.0)
        check_range(p + "residual_memory", self.residual_memory, 0.0, 1.0)
        check_count(p + "stuck_samples", self.stuck_samples, 0, 1000)
        if self.stuck_samples == 1:
            raise ConfigError(f"{p}stuck_samples: must be 0 (off) or >= 2, got {self.stuck_samples}")
        check_count(p + "hold_steps", self.hold_steps, 0, 1_000_000)
        check_range(p + "hold_variance_growth_cm2", self.hold_variance_growth_cm2, 0.0, 1e6)



_BELOW, _BEYOND, _NONE = 1, 2, 0


@njit(cache=True)
def _estimate(samples, flags, ratio, run, value, lost, min_agreeing, stuck_samples, memory, outlier2,
              noise_c, noise_deg, systematic_c, systematic_deg, resolution_c, resolution_deg, scratch):
    """One sensor's robust mean [cm] and its variance [cm^2] from one step's k samples.

    Drops invalid samples (and all of a sensor found stuck), takes the median, rejects samples beyond
    `outlier_sigma` (plus one resolution step) of it and averages the rest. Returns (mean, variance, ratio,
    run, value): the running residual ratio and stuck counter (run, value) updated; (nan, inf, ...) when
    the sensor has no reading this step (too few valid samples that agree, or judged stuck).
    """
    k = samples.shape[0]
    all_valid = True
    for i in range(k):
        if not flags[i]:
            all_valid = False
    if not all_valid:
        run = 0
        m = 0
        for i in range(k):
            if flags[i]:
                scratch[m] = samples[i]
                m += 1
        needed = min_agreeing * (m if lost else k)
        if m == 0 or m < needed:
            return np.nan, np.inf, ratio, run, value
    else:
        if stuck_samples:
            same = True
            for i in range(1, k):
                if not samples[i] == samples[0]:
                    same = False
            if same:
                # All-valid samples that repeat one value continue a run; only a sensor whose noise exceeds
                # its resolution cannot repeat itself by chance.
                first = samples[0]
                run = run + k if first == value else k
                value = first
                if run >= stuck_samples and _horner(noise_c, noise_deg, first) > _horner(resolution_c, resolution_deg, first):
                    return np.nan, np.inf, ratio, run, value
            else:
                run = 0
        m = k
        for i in range(k):
            scratch[i] = samples[i]
        needed = min_agreeing * k
    # Insertion sort in place (k is a handful of samples; no allocation in the kernel's inner loop).
    for i in range(1, m):
        x = scratch[i]
        p = i - 1
        while p >= 0 and scratch[p] > x:
            scratch[p + 1] = scratch[p]
            p -= 1
        scratch[p + 1] = x
    readings = scratch[:m]
    median = readings[(m - 1) // 2]
    noise_var = _horner(noise_c, noise_deg, median)
    if noise_var < MIN_VARIANCE_CM2:
        noise_var = MIN_VARIANCE_CM2
    scaled_noise_var = noise_var * ratio if ratio > 1.0 else noise_var
    # Spikes and ghost echoes: keep the samples within outlier_sigma of the median (plus one resolution
    # step, so that quantised neighbours are never rejected); they are contiguous in sorted order.
    half_width = math.sqrt(outlier2 * scaled_noise_var + _horner(resolution_c, resolution_deg, median))
    low, high = median - half_width, median + half_width
    count = 0
    total = 0.0
    squares = 0.0
    for x in readings:
        if low <= x <= high:
            total += x
            squares += x * x
            count += 1
    if count < needed:
        return np.nan, np.inf, ratio, run, value
    mean = total / count
    if memory and count >= 2:
        squares = squares - count * mean * mean
        ratio += memory * ((squares if squares > 0.0 else 0.0) / ((count - 1) * noise_var) - ratio)
    variance = scaled_noise_var / count + _horner(systematic_c, systematic_deg, mean)
    return mean, (variance if variance > MIN_VARIANCE_CM2 else MIN_VARIANCE_CM2), ratio, run, value


@njit(cache=True)
def _out_of_range(samples, low, high):
    """Evidence from a step without a reading: (_BELOW, low) or (_BEYOND, high) when most samples read below
    or beyond the valid window (an ultrasonic timeout reads its maximum range: nothing heard within it),
    (_NONE, 0) otherwise (no answer, or no clear majority)."""
    half = samples.shape[0] / 2.0
    below = 0
    beyond = 0
    for x in samples:
        if 0.0 <= x < low:  # negative: no answer, not a reading
            below += 1
        if x >= high:
            beyond += 1
    if below > half:
        return _BELOW, low
    if beyond > half:
        return _BEYOND, high
    return _NONE, 0.0


@njit(cache=True)
def _adaptive_fuse(readings, valid, index, ratio, run, value, last_distance, last_variance, has_last, steps_without,
                   low, high, lost, noise_c, noise_deg, systematic_c, systematic_deg, resolution_c, resolution_deg,
                   min_agreeing, stuck_samples, memory, outlier2, gate2, hold_steps, hold_growth, far_cm,
                   distance_out, variance_out, weights_out, gated_out, missing_out):
    scratch = np.empty(readings.shape[3])
    pair_values, pair_variances, pair_weights = np.empty(2), np.empty(2), np.empty(2)
    estimates = np.empty((2, 2))
    for j in range(readings.shape[0]):
        n = index[j]
        for g in range(readings.shape[1]):
            for s in range(2):
                mean, var, ratio[n, g, s], run[n, g, s], value[n, g, s] = _estimate(
                    readings[j, g, s], valid[j, g, s], ratio[n, g, s], run[n, g, s], value[n, g, s], lost[s], min_agreeing,
                    stuck_samples, memory, outlier2, noise_c[s], noise_deg[s], systematic_c[s], systematic_deg[s],
                    resolution_c[s], resolution_deg[s], scratch)
                estimates[s, 0], estimates[s, 1] = mean, var
            mean_a, var_a = estimates[0, 0], estimates[0, 1]
            mean_b, var_b = estimates[1, 0], estimates[1, 1]
            gate = missing = held = False
            w_a = w_b = 0.0
            if var_a != np.inf and var_b != np.inf:
                difference = mean_b - mean_a
                if difference * difference > gate2 * (var_a + var_b):
                    # Consistency gate (fold-over guard): the pair disagrees; take the nearer reading alone.
                    gate = True
                    if difference >= 0.0:
                        w_a, distance, variance = 1.0, mean_a, var_a
                    else:
                        w_b, distance, variance = 1.0, mean_b, var_b
                else:
                    pair_values[0], pair_values[1] = mean_a, mean_b
                    pair_variances[0], pair_variances[1] = var_a, var_b
                    _eq4(pair_variances, pair_weights)
                    w_a, w_b = pair_weights[0], pair_weights[1]
                    distance, variance = _eq2(pair_values, pair_weights), _eq5(pair_variances)
            elif var_a != np.inf:
                w_a, distance, variance = 1.0, mean_a, var_a
            elif var_b != np.inf:
                w_b, distance, variance = 1.0, mean_b, var_b
            else:
                # No reading: out-of-range evidence (below wins: the conservative value), else hold, else far.
                missing = True
                kind_a, limit_a = _out_of_range(readings[j, g, 0], low[0], high[0])
                kind_b, limit_b = _out_of_range(readings[j, g, 1], low[1], high[1])
                if kind_a == _BELOW or kind_b == _BELOW:
                    distance = min(limit_a if kind_a == _BELOW else np.inf, limit_b if kind_b == _BELOW else np.inf)
                    variance = distance**2
                elif kind_a == _BEYOND or kind_b == _BEYOND:
                    distance = max(limit_a if kind_a == _BEYOND else -np.inf, limit_b if kind_b == _BEYOND else -np.inf)
                    variance = distance**2
                else:
                    held = True
                    steps_without[n, g] += 1
                    steps = steps_without[n, g]
                    if has_last[n, g] and steps <= hold_steps:
                        distance, variance = last_distance[n, g], last_variance[n, g] + hold_growth * steps
                    else:
                        distance, variance = far_cm, far_cm**2
            if not missing or not held:
                last_distance[n, g], last_variance[n, g], has_last[n, g] = distance, variance, True
                steps_without[n, g] = 0
            distance_out[j, g], variance_out[j, g] = distance, variance
            weights_out[j, g, 0], weights_out[j, g, 1] = w_a, w_b
            gated_out[j, g], missing_out[j, g] = gate, missing


class AdaptiveFusion:
    """Pair fusion (one ultrasonic and one infrared sensor per group) that adapts to each sensor's
    distance-dependent noise, to validity and to faults, for a batch of `count` robots.

    One `fuse` call is one control step. Per group:

    1. each sensor drops invalid samples (all of them for a sensor found stuck), takes the median, rejects
       samples beyond `outlier_sigma` of it and averages the rest; the sensor has a reading only if at least
       `min_agreeing_fraction` of its k samples survive. The mean's variance is the model's per-sample
       variance at that distance (times the sensor's residual ratio) over the number kept, plus the model's
       systematic variance;
    2. with both readings: when they differ by more than `gate_sigma` standard deviations of their
       difference, the nearer reading is taken alone (flag `gated`): the infrared fold-over makes a very near
       object read farther, never nearer, and a nearer echo from the wider ultrasonic cone is a real
       obstacle. Otherwise Eq. 4 weighs them, Eq. 2 fuses them and Eq. 5 gives the fused variance. With one
       reading, that reading is the fused value (Eq. 4 gives it weight 1);
    3. with no reading (flag `no_reading`, weights 0), the group reads what its sensors' out-of-range
       readings say: most samples of a sensor below its window (the infrared under 10 cm) -> that sensor's
       lower limit (the object is nearer: the conservative value); otherwise most samples beyond a window (an
       ultrasonic timeout, the infrared beyond 80 cm) -> the largest such upper limit (nothing seen within
       it); variance = that limit squared. With no such evidence at all (no answer: dropouts, a lost group;
       or scattered samples) the last fused value is held for `hold_steps` steps with its variance growing
       by `hold_variance_growth_cm2` per step, and after that, or with no earlier value, the group reads
       `far_cm` with variance far_cm^2.

    Args:
        models: the models of a group's two sensors, in column order (ultrasonic, infrared).
        config: the settings.
        far_cm: what a group reads with no reading, no evidence and no value to hold [cm].
        groups: number of sensor groups.
        count: robots in the batch.

    Attributes (the running state, robot axis first):
        residual_ratio: (count, groups, 2) each sensor's running mean of observed / modelled sample variance.
        flat_run, flat_value: (count, groups, 2) samples in a row that repeated `flat_value` exactly.
        last_distance_cm, last_variance_cm2, has_last: (count, groups) the last fused value (for holding).
        steps_without: (count, groups) steps in a row without a reading or evidence.
    """

    def __init__(self, models: Sequence[RangeSensorModel], config: AdaptiveFusionConfig | None = None,
                 far_cm: float = 400.0, groups: int = 5, count: int = 1):
        if len(models) != 2:
            raise ValueError(f"models: the adaptive fusion fuses pairs, got {len(models)} models")
        self.config = config or AdaptiveFusionConfig()
        self.models = tuple(models)
        self.far_cm = far_cm
        self.groups = groups
        self.count = count
        self._low = np.array([m.valid_range_cm[0] for m in self.models], dtype=float)
        self._high = np.array([m.valid_range_cm[1] for m in self.models], dtype=float)
        self._lost = np.array([m.invalid_is_lost for m in self.models], dtype=bool)
        for name in ("noise_variance", "systematic_variance", "resolution_squared"):
            trimmed = [polynomial_coefficients(getattr(m, name)) for m in self.models]
            coefficients = np.zeros((2, 5))
            for s, c in enumerate(trimmed):
                coefficients[s, :len(c)] = c
            setattr(self, f"_{name}", (coefficients, np.array([len(c) - 1 for c in trimmed], dtype=np.int64)))
        shape = (count, groups)
        self.residual_ratio = np.ones(shape + (2,))
        self.flat_run = np.zeros(shape + (2,), dtype=np.int64)
        self.flat_value = np.full(shape + (2,), _INF)
        self.last_distance_cm = np.zeros(shape)
        self.last_variance_cm2 = np.zeros(shape)
        self.has_last = np.zeros(shape, dtype=bool)
        self.steps_without = np.zeros(shape, dtype=np.int64)

    def reset(self, index=None) -> None:
        """Forget everything learnt in the episode of each robot in `index` (held values, residual ratios,
        stuck counters)."""
        index = slots(index, self.count)
        self.residual_ratio[index] = 1.0
        self.flat_run[index] = 0
        self.flat_value[index] = _INF
        self.has_last[index] = False
        self.steps_without[index] = 0

    def fuse(self, readings: np.ndarray, valid: np.ndarray, index=None) -> FusionResult:
        """Fuse one control step of M robots.

        Args:
            readings: (M, groups, 2 sensors, k samples) [cm]; `NO_ANSWER_CM` (or NaN) where a sensor
                delivered nothing.
            valid: validity flags of the readings, the same shape.
            index: the robots' slots (default: 0 .. M-1).

        Returns:
            The fused result (new arrays; nothing aliases the estimator's state).
        """
        readings = np.ascontiguousarray(readings, dtype=float)
        valid = np.ascontiguousarray(valid, dtype=bool)
        if readings.ndim != 4 or readings.shape[1:3] != (self.groups, 2) or valid.shape != readings.shape:
            raise ValueError(f"readings, valid: expected shape (M, {self.groups}, 2, k), got {readings.shape} and {valid.shape}")
        index = slots(index, len(readings))
        cfg = self.config
        shape = readings.shape[:2]
        distance, variance = np.empty(shape), np.empty(shape)
        weights, gated, missing = np.empty(shape + (2,)), np.empty(shape, dtype=bool), np.empty(shape, dtype=bool)
        (noise_c, noise_deg), (systematic_c, systematic_deg), (resolution_c, resolution_deg) = (
            self._noise_variance, self._systematic_variance, self._resolution_squared)
        _adaptive_fuse(readings, valid, index, self.residual_ratio, self.flat_run, self.flat_value, self.last_distance_cm,
                       self.last_variance_cm2, self.has_last, self.steps_without, self._low, self._high, self._lost,
                       noise_c, noise_deg, systematic_c, systematic_deg, resolution_c, resolution_deg,
                       float(cfg.min_agreeing_fraction), int(cfg.stuck_samples), float(cfg.residual_memory),
                       float(cfg.outlier_sigma) ** 2, float(cfg.gate_sigma) ** 2, int(cfg.hold_steps),
                       float(cfg.hold_variance_growth_cm2), float(self.far_cm), distance, variance, weights, gated, missing)
        return FusionResult(distance, variance, weights, gated, missing)
