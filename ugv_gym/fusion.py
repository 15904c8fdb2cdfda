"""Section 3.1 of the paper: adaptive weighted fusion of the sensor pairs (Eqs. 2-7), and an estimator that adapts.

- Eqs. 2-7 are pure functions named by their equation (`eq2_fused_value` ... `eq7_running_variance`), written
  over the n sensors of one group as the paper writes them, on plain sequences of floats: with n = 2 sensors
  and k = 5 samples, Python floats are several times faster than numpy calls on such tiny arrays.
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

Readings arrive per group as n sensors x k samples [cm]. `NO_ANSWER_CM` (-1) marks a sample the sensor did
not deliver at all (a dropout: the driver got no answer), as opposed to an invalid reading (a timeout, a
value out of range); NaN is taken the same way (a log with gaps), and never reaches the output. A sentinel
rather than NaN in the simulated readings keeps `info` comparable with ==, which Gymnasium's env checker
relies on. Units: distances in cm, variances in cm^2.
"""

from __future__ import annotations

import math
from bisect import bisect_left, bisect_right
from dataclasses import dataclass
from operator import mul
from typing import Callable, Sequence

import numpy as np

from ugv_common.config import ConfigError, check_positive, check_range

FUSION_METHODS = ("adaptive", "paper")
# Variances are floored here so that an exact (noise-free) sensor model still gives finite Eq. 4 weights.
MIN_VARIANCE_CM2 = 1e-12
_INF = math.inf
_NAN = math.nan
NO_ANSWER_CM = -1.0  # a reading the sensor did not deliver (dropout); any negative value or NaN counts as one


# -- Eqs. 2-7 ---------------------------------------------------------------------------------------------
def eq2_fused_value(values: Sequence[float], weights: Sequence[float]) -> float:
    """Eq. 2: the fused value X = sum_i phi_i X_i (weights summing to 1).

    Sensors with weight 0 do not take part (their value may be anything, even inf).
    """
    return sum([w * x for x, w in zip(values, weights) if w])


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
    if 0.0 in variances:
        exact = [v == 0.0 for v in variances]
        share = 1.0 / sum(exact)
        return [share if e else 0.0 for e in exact]
    inverse = [1.0 / v for v in variances]
    total = sum(inverse)
    return [i / total for i in inverse] if total > 0.0 else [0.0] * len(inverse)


def eq5_fused_variance(variances: Sequence[float]) -> float:
    """Eq. 5: the fused variance with the Eq. 4 weights, sigma^2 = 1 / sum_i (1 / sigma_i^2).

    Never larger than the smallest input variance. `inf` inputs (no reading) add nothing; the result is
    `inf` when no sensor has a reading and 0 when one is exact.
    """
    if 0.0 in variances:
        return 0.0
    total = sum([1.0 / v for v in variances])
    return 1.0 / total if total > 0.0 else _INF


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
    """One control step's fused output for all groups.

    Attributes:
        distance_cm: (groups,) fused distance [cm]; always finite.
        variance_cm2: (groups,) its variance (Eq. 5 over the sensors used) [cm^2]; finite.
        weights: (groups, n) weight of each sensor (0 for sensors not used); each row sums to 1 where the
            group had a reading, to 0 where it had none.
        gated: (groups,) the pair disagreed beyond the consistency gate and the nearer reading was taken.
        no_reading: (groups,) no sensor had a valid reading (see the estimator for what it reads then).
    """

    distance_cm: np.ndarray
    variance_cm2: np.ndarray
    weights: np.ndarray
    gated: np.ndarray
    no_reading: np.ndarray


def _result(distances: list[float], variances: list[float], weights: list[list[float]], gated: list[bool], no_reading: list[bool]) -> FusionResult:
    values = np.array([distances, variances])
    flags = np.array([gated, no_reading], dtype=bool)
    return FusionResult(values[0], values[1], np.array(weights), flags[0], flags[1])


class PaperFusion:
    """The paper's algorithm read literally (section 3.1), over the k samples of one control step.

    Per group: Eq. 6 mean of each sample, Eq. 7 running variance of each sensor after the k-th sample, Eq. 4
    weights, Eq. 2 fused value, Eq. 5 fused variance. Eq. 2 is applied to each sensor's mean over the k
    samples (the output "after multiple sampling"; applying it to the last sample alone would throw k - 1
    samples away and make the method look worse than it is). Readings are used as they are, timeouts and
    out-of-range values included: the paper defines no validity test. Two minimal extensions keep the output
    defined: a sensor that did not deliver every sample this step (a dropout: negative or NaN) is left out,
    and a group where no sensor delivered reads `far_cm`; when every sample of the sensors agrees exactly, Eq. 7 gives 0
    and Eq. 4's limit (equal weights) applies.

    Args:
        far_cm: what a group reads when none of its sensors delivered a sample [cm].
    """

    def __init__(self, far_cm: float = 400.0):
        self.far_cm = far_cm

    def reset(self) -> None:
        """Stateless: Eq. 7 restarts with every control step."""

    def fuse(self, readings: Sequence[Sequence[Sequence[float]]], valid=None) -> FusionResult:
        """Fuse readings [cm] given as groups x n sensors x k samples (nested lists or an array's `tolist()`);
        `valid` is accepted for the common interface and ignored."""
        distances, variances, weights, missing = [], [], [], []
        for sensors in readings:
            answered = [i for i, column in enumerate(sensors) if all(x >= 0.0 for x in column)]  # False for NaN
            group_weights = [0.0] * len(sensors)
            if not answered:
                distances.append(self.far_cm)
                variances.append(self.far_cm**2)
                weights.append(group_weights)
                missing.append(True)
                continue
            columns = [sensors[i] for i in answered]
            samples = list(zip(*columns))  # k rows of n readings, as Eqs. 6-7 index them
            sensor_variances = eq7_running_variance(samples)[-1]
            answered_weights = eq4_weights(sensor_variances)
            sensor_means = [math.fsum(column) / len(column) for column in columns]
            for i, w in zip(answered, answered_weights):
                group_weights[i] = w
            distances.append(eq2_fused_value(sensor_means, answered_weights))
            variances.append(eq5_fused_variance(sensor_variances))
            weights.append(group_weights)
            missing.append(False)
        return _result(distances, variances, weights, [False] * len(distances), missing)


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


def polynomial(coefficients: Sequence[float]) -> Callable[[float], float]:
    """The function d -> sum_i c_i d^i, with Horner's rule cut at the highest non-zero coefficient (it runs
    three times per sensor and step, so the zero terms of a degree-4 form are worth skipping)."""
    c = [float(x) for x in coefficients]
    while len(c) > 1 and c[-1] == 0.0:
        c.pop()
    c += [0.0] * (5 - len(c))
    c0, c1, c2, c3, c4 = c
    if c4:
        return lambda d: c0 + d * (c1 + d * (c2 + d * (c3 + d * c4)))
    if c3:
        return lambda d: c0 + d * (c1 + d * (c2 + d * c3))
    if c2:
        return lambda d: c0 + d * (c1 + d * c2)
    if c1:
        return lambda d: c0 + d * c1
    return lambda d: c0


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
        if self.stuck_samples < 0 or self.stuck_samples == 1:
            raise ConfigError(f"{p}stuck_samples: must be 0 (off) or >= 2, got {self.stuck_samples}")
        if self.hold_steps < 0:
            raise ConfigError(f"{p}hold_steps: must be >= 0, got {self.hold_steps}")
        check_positive(p + "hold_variance_growth_cm2", self.hold_variance_growth_cm2, allow_zero=True)


# One sensor's contribution to its group for one control step: (mean of the samples kept [cm], variance of
# that mean [cm^2]); (nan, inf) when the sensor has no reading. A plain tuple: ten are made per control step.
SensorEstimate = tuple[float, float]
_NO_ESTIMATE: SensorEstimate = (_NAN, _INF)


class SensorEstimator:
    """The adaptive fusion's running view of one range sensor: its model, residual ratio and stuck counter.

    Args:
        model: the sensor's model.
        config: the fusion settings.
    """

    def __init__(self, model: RangeSensorModel, config: AdaptiveFusionConfig):
        self.model = model
        self.config = config
        self._outlier2 = config.outlier_sigma**2
        self._memory, self._stuck_samples, self._min_agreeing = config.residual_memory, config.stuck_samples, config.min_agreeing_fraction
        self._low, self._high = model.valid_range_cm
        self._lost = model.invalid_is_lost
        self._build_polynomials()
        self.reset()

    def _build_polynomials(self) -> None:
        self._noise = polynomial(self.model.noise_variance)
        self._systematic = polynomial(self.model.systematic_variance)
        self._resolution = polynomial(self.model.resolution_squared)

    def __getstate__(self) -> dict:
        # The polynomials are closures (fast, not picklable): rebuild them from the model on unpickling.
        return {k: v for k, v in self.__dict__.items() if k not in ("_noise", "_systematic", "_resolution")}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._build_polynomials()

    def reset(self) -> None:
        self.residual_ratio = 1.0  # running mean of observed / modelled per-sample variance
        self.flat_run = 0  # samples in a row that repeated `flat_value` exactly
        self.flat_value = _INF

    def estimate(self, samples: list[float], valid: list[bool]) -> SensorEstimate:
        """Robust mean [cm] and its variance [cm^2] from one control step's samples, updating the running state.

        Args:
            samples: the k readings of the step [cm] (negative or NaN: not delivered, and never valid).
            valid: their validity flags.

        Returns:
            (mean, variance); (nan, inf) when the sensor has no reading this step (too few valid samples
            that agree, or judged stuck).
        """
        if False in valid:
            self.flat_run = 0
            readings = sorted([x for x, ok in zip(samples, valid) if ok])
            needed = self._min_agreeing * (len(readings) if self._lost else len(samples))
            if not readings or len(readings) < needed:
                return _NO_ESTIMATE
        else:
            if self._stuck_samples:
                if samples.count(samples[0]) == len(samples):
                    if self._is_stuck(samples):
                        return _NO_ESTIMATE
                else:
                    self.flat_run = 0
            readings = sorted(samples)
            needed = self._min_agreeing * len(samples)
        median = readings[(len(readings) - 1) // 2]
        noise_var = self._noise(median)
        if noise_var < MIN_VARIANCE_CM2:
            noise_var = MIN_VARIANCE_CM2
        scaled_noise_var = noise_var * self.residual_ratio if self.residual_ratio > 1.0 else noise_var
        # Spikes and ghost echoes: keep the samples within outlier_sigma of the median (plus one resolution
        # step, so that quantised neighbours are never rejected); the readings are sorted, so bisect.
        half_width = math.sqrt(self._outlier2 * scaled_noise_var + self._resolution(median))
        kept = readings[bisect_left(readings, median - half_width):bisect_right(readings, median + half_width)]
        count = len(kept)
        if count < needed:
            return _NO_ESTIMATE
        mean = sum(kept) / count
        if self._memory and count >= 2:
            squares = sum(map(mul, kept, kept)) - count * mean * mean
            self.residual_ratio += self._memory * ((squares if squares > 0.0 else 0.0) / ((count - 1) * noise_var) - self.residual_ratio)
        variance = scaled_noise_var / count + self._systematic(mean)
        return mean, (variance if variance > MIN_VARIANCE_CM2 else MIN_VARIANCE_CM2)

    def out_of_range(self, samples: list[float]) -> tuple[str, float] | None:
        """Evidence from a step without a reading: ("below", low) or ("beyond", high) when most samples read
        below or beyond the valid window (an ultrasonic timeout reads its maximum range: nothing heard within
        it), None otherwise (no answer, or no clear majority)."""
        half = len(samples) / 2.0
        if sum(1 for x in samples if 0.0 <= x < self._low) > half:  # negative: no answer, not a reading
            return "below", self._low
        if sum(1 for x in samples if x >= self._high) > half:
            return "beyond", self._high
        return None

    def _is_stuck(self, samples: list[float]) -> bool:
        """Whether all-valid samples that repeat one value continue a run long enough to call the sensor stuck."""
        first = samples[0]
        self.flat_run = self.flat_run + len(samples) if first == self.flat_value else len(samples)
        self.flat_value = first
        # Only a sensor whose noise exceeds its resolution cannot repeat itself by chance.
        return self.flat_run >= self._stuck_samples and self._noise(first) > self._resolution(first)


class AdaptiveFusion:
    """Pair fusion (one ultrasonic and one infrared sensor per group) that adapts to each sensor's
    distance-dependent noise, to validity and to faults.

    One `fuse` call is one control step. Per group:

    1. each sensor's `SensorEstimator` drops invalid samples (all of them for a sensor found stuck), takes the
       median, rejects samples beyond `outlier_sigma` of it and averages the rest; the sensor has a reading
       only if at least `min_agreeing_fraction` of its k samples survive. The mean's variance is the model's
       per-sample variance at that distance (times the sensor's residual ratio) over the number kept, plus
       the model's systematic variance;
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
    """

    def __init__(self, models: Sequence[RangeSensorModel], config: AdaptiveFusionConfig | None = None,
                 far_cm: float = 400.0, groups: int = 5):
        if len(models) != 2:
            raise ValueError(f"models: the adaptive fusion fuses pairs, got {len(models)} models")
        self.config = config or AdaptiveFusionConfig()
        self.models = tuple(models)
        self.far_cm = far_cm
        self.groups = groups
        self._gate2 = self.config.gate_sigma**2
        self.estimators = [[SensorEstimator(m, self.config) for m in self.models] for _ in range(groups)]
        self.reset()

    def reset(self) -> None:
        """Forget everything learnt in the episode (held values, residual ratios, stuck counters)."""
        for pair in self.estimators:
            for estimator in pair:
                estimator.reset()
        self._last: list[tuple[float, float] | None] = [None] * self.groups  # last fused (distance, variance)
        self._steps_without = [0] * self.groups

    def fuse(self, readings: Sequence[Sequence[Sequence[float]]], valid: Sequence[Sequence[Sequence[bool]]]) -> FusionResult:
        """Fuse one control step.

        Args:
            readings: groups x 2 sensors x k samples [cm], nested lists (an array's `tolist()`);
                `NO_ANSWER_CM` (or NaN) where a sensor delivered nothing.
            valid: validity flags of the readings, the same shape.

        Returns:
            The fused result (new arrays; nothing aliases the estimator's state).
        """
        gate2 = self._gate2
        distances, variances, weights, gated, no_reading = [], [], [], [], []
        for g, (pair, samples, flags) in enumerate(zip(self.estimators, readings, valid)):
            mean_a, var_a = pair[0].estimate(samples[0], flags[0])
            mean_b, var_b = pair[1].estimate(samples[1], flags[1])
            gate = missing = held = False
            if var_a != _INF and var_b != _INF:
                difference = mean_b - mean_a
                if difference * difference > gate2 * (var_a + var_b):
                    # Consistency gate (fold-over guard): the pair disagrees; take the nearer reading alone.
                    gate = True
                    pair_weights = [1.0, 0.0] if difference >= 0.0 else [0.0, 1.0]
                    distance, variance = (mean_a, var_a) if difference >= 0.0 else (mean_b, var_b)
                else:
                    pair_weights = eq4_weights((var_a, var_b))
                    distance, variance = eq2_fused_value((mean_a, mean_b), pair_weights), eq5_fused_variance((var_a, var_b))
            elif var_a != _INF:
                pair_weights, distance, variance = [1.0, 0.0], mean_a, var_a
            elif var_b != _INF:
                pair_weights, distance, variance = [0.0, 1.0], mean_b, var_b
            else:
                missing = True
                pair_weights = [0.0, 0.0]
                distance, variance, held = self._without_reading(g, pair, samples)
            if not missing or not held:
                self._last[g] = (distance, variance)
                self._steps_without[g] = 0
            distances.append(distance)
            variances.append(variance)
            weights.append(pair_weights)
            gated.append(gate)
            no_reading.append(missing)
        return _result(distances, variances, weights, gated, no_reading)

    def _without_reading(self, g: int, pair: list[SensorEstimator], samples: Sequence[Sequence[float]]) -> tuple[float, float, bool]:
        """Group g has no reading (rule 3): (distance, variance, whether it is a held or far value rather
        than this step's out-of-range evidence)."""
        evidence = [e.out_of_range(s) for e, s in zip(pair, samples)]
        below = [limit for kind, limit in filter(None, evidence) if kind == "below"]
        if below:
            return min(below), min(below) ** 2, False
        beyond = [limit for kind, limit in filter(None, evidence) if kind == "beyond"]
        if beyond:
            return max(beyond), max(beyond) ** 2, False
        self._steps_without[g] += 1
        steps = self._steps_without[g]
        last = self._last[g]
        if last is not None and steps <= self.config.hold_steps:
            return last[0], last[1] + self.config.hold_variance_growth_cm2 * steps, True
        return self.far_cm, self.far_cm**2, True
