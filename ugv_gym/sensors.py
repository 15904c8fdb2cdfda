"""Range sensors on the body contour and the compass: ideal rays, and realistic models with faults and fusion.

Five sensor groups look at -90, -45, 0, 45 and 90 degrees from the heading (the paper's sign: negative is
left, so d1 is the left sensor). Each sits where a ray from the body centre in its direction leaves the body
rectangle, so its reading is the gap between the body and the obstacle in that direction. Each group of the
realistic suite holds one ultrasonic and one infrared sensor on that mount point (docs/design.md 6):

- `UltrasonicSensor` (HC-SR04 class): a cone of rays (3 over 15 deg), the nearest echo that returns wins; an
  echo is lost on a ray meeting the surface beyond `max_incidence_deg` (pymunk's hit normal gives the
  incidence), inside the blind zone, and at random, more often at long range; lost echoes read as a timeout
  (`max_range_cm`, invalid). Timing jitter grows with range, readings are quantised to `resolution_cm`,
  ghost echoes appear at random, and the air temperature of the episode scales every reading (speed of
  sound).
- `InfraredSensor` (Sharp GP2Y0A21 class): one ray on the group axis, modelled in the voltage domain
  (V = 21 / d_cm + 0.19), so voltage noise becomes distance noise growing with d^2; readings outside
  10-80 cm are flagged invalid; nearer than the curve's peak (about 7 cm) the voltage falls again, so a very
  near object reads farther away (fold-over); occasional voltage spikes.
- `Compass`: heading with per-step noise and a per-episode bias.

`RealisticSensors` casts all rays of a step at once (the robot stands still while it samples), draws
`samples_per_step` readings per sensor, injects faults (`ugv_gym.faults`) and fuses each pair
(`ugv_gym.fusion`). Each model also tells the fusion what it knows about itself (`fusion_model`: valid window,
per-sample and per-episode error as functions of the distance). All distances of the models are in
centimetres, voltages in volts, angles in degrees in the configs; every random draw comes from the generator
passed in.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from itertools import chain
from typing import Any

import numpy as np

from ugv_common.config import ConfigError, check_choice, check_positive, check_range
from ugv_gym.faults import FaultConfig, FaultInjector
from ugv_gym.fusion import FUSION_METHODS, AdaptiveFusion, AdaptiveFusionConfig, PaperFusion, RangeSensorModel
from ugv_gym.geometry import Body
from ugv_gym.kinematics import Pose, paper_deg_to_ccw_rad, wrap_angle_deg

SENSOR_ANGLES_DEG = (-90.0, -45.0, 0.0, 45.0, 90.0)
SENSOR_NAMES = ("d1_left", "d2_left_front", "d3_front", "d4_right_front", "d5_right")
RANGE_SENSOR_NAMES = ("ultrasonic", "infrared")  # column order of every (..., 5, 2) array in `info`


@dataclass(frozen=True)
class SensorMounts:
    """Body-frame mount points [m] and beam directions [rad, counter-clockwise from the heading]."""

    positions: tuple[tuple[float, float], ...]
    angles_rad: tuple[float, ...]

    @classmethod
    def on_contour(cls, body: Body, angles_deg: tuple[float, ...] = SENSOR_ANGLES_DEG) -> "SensorMounts":
        angles = tuple(paper_deg_to_ccw_rad(a) for a in angles_deg)
        return cls(tuple(body.contour_point(a) for a in angles), angles)

    def world_rays(self, pose: Pose, offsets_rad: tuple[float, ...] = (0.0,)) -> tuple[list[tuple[float, float]], list[tuple[float, float]]]:
        """Origins [m] and unit directions of the beams in the world frame.

        Args:
            pose: robot pose.
            offsets_rad: beam directions relative to each mount's axis [rad, counter-clockwise]; every mount
                casts one ray per offset (a cone).

        Returns:
            origins, directions: one (x, y) pair per ray, mount-major (all offsets of mount 1, then mount 2...).
        """
        cos, sin = math.cos(pose.heading), math.sin(pose.heading)
        repeat = len(offsets_rad)
        mounts = [(pose.x + px * cos - py * sin, pose.y + px * sin + py * cos) for px, py in self.positions]
        origins = mounts if repeat == 1 else [origin for origin in mounts for _ in range(repeat)]
        # Rotate the body-frame beam directions by the heading (two products each instead of a cos and a sin).
        directions = [(bx * cos - by * sin, bx * sin + by * cos) for bx, by in _body_directions(self.angles_rad, offsets_rad)]
        return origins, directions


@functools.lru_cache(maxsize=16)
def _body_directions(angles_rad: tuple[float, ...], offsets_rad: tuple[float, ...]) -> tuple[tuple[float, float], ...]:
    """Unit beam directions in the body frame, mount-major (cached: mounts and cones never change)."""
    return tuple((math.cos(a + d), math.sin(a + d)) for a in angles_rad for d in offsets_rad)


@dataclass
class Measurement:
    """What the sensor suite reports for one control step.

    Attributes:
        distances_cm: (5,) distance per group [cm], d1..d5, before clipping to the observation range.
        heading_rad: heading as the compass reads it [rad, counter-clockwise from +x].
        true_distances_m: (5,) exact beam distances along each group's axis [m] (for info and metrics,
            never for controllers).
        details: per-sensor extras for `info` (raw readings, validity, fusion weights, ...).
    """

    distances_cm: np.ndarray
    heading_rad: float
    true_distances_m: np.ndarray
    details: dict[str, Any] = field(default_factory=dict)


class IdealSensors:
    """Exact ray distances from the five mount points and a perfect compass (for ablations and tests).

    Args:
        body: robot body, for the mount points.
        max_range_m: beam length; nothing within it reads as this value [m].
    """

    rays_per_step = len(SENSOR_ANGLES_DEG)

    def __init__(self, body: Body, max_range_m: float):
        self.mounts = SensorMounts.on_contour(body)
        self.max_range_m = max_range_m

    def reset(self, rng: np.random.Generator) -> None:
        """Start an episode (ideal sensors keep no state and draw nothing)."""

    def measure(self, world, pose: Pose, rng: np.random.Generator) -> Measurement:
        """Exact distances along the five beams [cm] and the true heading."""
        origins, directions = self.mounts.world_rays(pose)
        distances_m, _ = world.cast_rays(origins, directions, self.max_range_m)
        return Measurement(distances_m * 100.0, pose.heading, distances_m)


# -- configuration ----------------------------------------------------------------------------------------
def _check_probability(key: str, value: float) -> None:
    check_range(key, value, 0.0, 1.0)


@dataclass(frozen=True)
class UltrasonicConfig:
    """HC-SR04-class ultrasonic ranger (docs/design.md 6; HC-SR04 datasheet: 2-400 cm, 15 deg, 3 mm).

    Attributes:
        min_range_cm: blind zone: nearer echoes are masked by the transducer's ringing and read as a timeout [cm].
        max_range_cm: timeout range: no echo within it reads as this value, flagged invalid [cm].
        cone_width_deg: full width of the beam [deg].
        cone_rays: rays cast across the cone, evenly from edge to edge (odd, so one lies on the axis).
        max_incidence_deg: an echo is lost on a ray that meets the surface more obliquely than this (the
            surface reflects it away like a mirror) [deg, from the surface normal].
        noise_sd_cm: timing jitter at zero range, as a distance [cm].
        noise_sd_per_cm: growth of the jitter with range [cm per cm of range].
        resolution_cm: quantisation of the echo time, as a distance [cm] (0: none).
        loss_probability: chance per sample that an echo is lost at zero range.
        loss_probability_at_max: chance per sample at `max_range_cm`; in between it grows with (d / max)^2
            (the echo weakens with the square of the range).
        ghost_probability: chance per sample of a ghost echo (cross-talk, multipath): a reading drawn
            uniformly over the valid range, flagged valid.
        temperature_c: mean air temperature, the one the driver assumes for the speed of sound [degC].
        temperature_sd_c: standard deviation of the episode's air temperature [degC]; the speed of sound
            c = 331.3 + 0.606 T m/s then scales every reading by c(assumed) / c(actual).
    """

    min_range_cm: float = 2.0
    max_range_cm: float = 400.0
    cone_width_deg: float = 15.0
    cone_rays: int = 3
    max_incidence_deg: float = 30.0
    noise_sd_cm: float = 0.2
    noise_sd_per_cm: float = 0.005
    resolution_cm: float = 0.3
    loss_probability: float = 0.01
    loss_probability_at_max: float = 0.3
    ghost_probability: float = 0.002
    temperature_c: float = 20.0
    temperature_sd_c: float = 5.0

    def __post_init__(self) -> None:
        p = "sensor_models.ultrasonic."
        check_positive(p + "min_range_cm", self.min_range_cm)
        check_positive(p + "max_range_cm", self.max_range_cm)
        if self.max_range_cm <= self.min_range_cm:
            raise ConfigError(f"{p}max_range_cm: must be > min_range_cm ({self.min_range_cm}), got {self.max_range_cm}")
        check_range(p + "cone_width_deg", self.cone_width_deg, 0.0, 90.0)
        if self.cone_rays < 1 or self.cone_rays % 2 == 0:
            raise ConfigError(f"{p}cone_rays: must be an odd number >= 1 (one ray on the axis), got {self.cone_rays}")
        check_range(p + "max_incidence_deg", self.max_incidence_deg, 0.0, 89.0)
        for name in ("noise_sd_cm", "noise_sd_per_cm", "resolution_cm", "temperature_sd_c"):
            check_positive(p + name, getattr(self, name), allow_zero=True)
        for name in ("loss_probability", "loss_probability_at_max", "ghost_probability"):
            _check_probability(p + name, getattr(self, name))
        check_range(p + "temperature_c", self.temperature_c, -40.0, 60.0)


@dataclass(frozen=True)
class InfraredConfig:
    """Sharp GP2Y0A21-class triangulating infrared ranger, modelled in the voltage domain.

    The output voltage follows the datasheet's curve V = curve_gain_v_cm / d + curve_offset_v beyond its
    peak at `foldover_cm` and falls linearly to 0 V nearer than that; the driver inverts the curve.

    Attributes:
        min_range_cm, max_range_cm: readings outside this window are flagged invalid [cm].
        curve_gain_v_cm: gain of the voltage curve [V cm].
        curve_offset_v: offset of the voltage curve [V].
        foldover_cm: distance of the curve's peak; nearer objects give a lower voltage and read farther [cm].
        noise_sd_v: output voltage noise per sample [V].
        adc_resolution_v: quantisation of the voltage (10 bits over 5 V: 4.9 mV) [V] (0: none).
        adc_full_scale_v: largest voltage the ADC reads [V].
        gain_sd: per-episode, per-unit calibration error of the output voltage (relative, e.g. 0.02 = 2 %).
        spike_probability: chance per sample of a voltage spike.
        spike_sd_v: standard deviation of a spike [V].
        saturation_cm: the driver clips its conversion here (a voltage at or below the curve offset has no
            finite distance) [cm].
    """

    min_range_cm: float = 10.0
    max_range_cm: float = 80.0
    curve_gain_v_cm: float = 21.0
    curve_offset_v: float = 0.19
    foldover_cm: float = 7.0
    noise_sd_v: float = 0.01
    adc_resolution_v: float = 0.0049
    adc_full_scale_v: float = 5.0
    gain_sd: float = 0.02
    spike_probability: float = 0.005
    spike_sd_v: float = 0.5
    saturation_cm: float = 150.0

    def __post_init__(self) -> None:
        p = "sensor_models.infrared."
        for name in ("min_range_cm", "max_range_cm", "curve_gain_v_cm", "foldover_cm", "adc_full_scale_v", "saturation_cm"):
            check_positive(p + name, getattr(self, name))
        if not self.foldover_cm <= self.min_range_cm < self.max_range_cm < self.saturation_cm:
            raise ConfigError(f"{p}ranges: need foldover_cm <= min_range_cm < max_range_cm < saturation_cm, got "
                              f"{self.foldover_cm}, {self.min_range_cm}, {self.max_range_cm}, {self.saturation_cm}")
        for name in ("curve_offset_v", "noise_sd_v", "adc_resolution_v", "spike_sd_v"):
            check_positive(p + name, getattr(self, name), allow_zero=True)
        check_range(p + "gain_sd", self.gain_sd, 0.0, 0.5)
        _check_probability(p + "spike_probability", self.spike_probability)
        peak_v = self.curve_gain_v_cm / self.foldover_cm + self.curve_offset_v
        if peak_v > self.adc_full_scale_v:
            raise ConfigError(f"{p}adc_full_scale_v: the curve's peak {peak_v:.2f} V at foldover_cm exceeds it ({self.adc_full_scale_v} V)")


@dataclass(frozen=True)
class CompassConfig:
    """Electronic compass.

    Attributes:
        noise_sd_deg: heading noise per control step [deg].
        bias_sd_deg: standard deviation of the per-episode heading bias (hard-iron offset, mounting) [deg].
    """

    noise_sd_deg: float = 1.0
    bias_sd_deg: float = 2.0

    def __post_init__(self) -> None:
        check_range("sensor_models.compass.noise_sd_deg", self.noise_sd_deg, 0.0, 180.0)
        check_range("sensor_models.compass.bias_sd_deg", self.bias_sd_deg, 0.0, 180.0)


@dataclass(frozen=True)
class SensorConfig:
    """Settings of `sensors="realistic"`: one sub-config per sensor type (shared by the five groups)."""

    ultrasonic: UltrasonicConfig = field(default_factory=UltrasonicConfig)
    infrared: InfraredConfig = field(default_factory=InfraredConfig)
    compass: CompassConfig = field(default_factory=CompassConfig)


# -- sensor models --------------------------------------------------------------------------------------------
# Per control step the models handle 5 groups x k samples: numpy's per-call overhead dominates at that size
# (measured here: a numpy version of this step cost 2.8x the ideal-sensor step), so the per-sample work runs on
# plain floats and numpy only draws each model's random numbers in one call. Readings travel as nested lists
# (groups x samples) between the models, the faults and the fusion; `info` gets them as arrays.
def _speed_of_sound_m_s(temperature_c: float) -> float:
    """Speed of sound in dry air [m/s] (the usual linearisation around 0 degC)."""
    return 331.3 + 0.606 * temperature_c


class UltrasonicSensor:
    """HC-SR04-class rangers, one per group (see `UltrasonicConfig`).

    Args:
        config: the model's parameters.
        groups: number of sensors of this type (one per group).
    """

    def __init__(self, config: UltrasonicConfig, groups: int = len(SENSOR_ANGLES_DEG)):
        self.config = config
        self.groups = groups
        half = math.radians(config.cone_width_deg) / 2.0
        self.ray_offsets_rad = tuple(np.linspace(-half, half, config.cone_rays).tolist()) if config.cone_rays > 1 else (0.0,)
        self._cos_max_incidence = math.cos(math.radians(config.max_incidence_deg))
        self._loss_growth = (config.loss_probability_at_max - config.loss_probability) / config.max_range_cm**2
        self.scale = 1.0

    @property
    def max_range_m(self) -> float:
        return self.config.max_range_cm / 100.0

    def reset(self, rng: np.random.Generator) -> None:
        """Draw the episode's air temperature; the driver assumes `temperature_c`."""
        c = self.config
        actual = c.temperature_c + c.temperature_sd_c * rng.standard_normal() if c.temperature_sd_c else c.temperature_c
        self.scale = _speed_of_sound_m_s(c.temperature_c) / _speed_of_sound_m_s(actual)

    def echoes(self, ray_distances_cm: list[float], normals: list[list[float]], directions: list[tuple[float, float]]) -> tuple[list[float], list[bool]]:
        """The nearest echo that returns from each cone.

        Args:
            ray_distances_cm: (groups * cone_rays,) hit distance of each ray [cm], cone by cone
                (`max_range_cm` or more for no hit).
            normals: (groups * cone_rays, 2) surface normal at each hit, pointing out of the surface
                (zeros for no hit), as pymunk's segment query returns it.
            directions: (groups * cone_rays, 2) unit direction of each ray.

        Returns:
            echo_cm: (groups,) nearest returning echo of each cone [cm], `max_range_cm` where none returns.
            returned: (groups,) whether any ray's echo returns (not too oblique, within range).
        """
        limit, far, rays = self._cos_max_incidence, self.config.max_range_cm, len(self.ray_offsets_rad)
        # The echo returns while the incidence (ray against the surface normal) stays within the limit; a ray
        # whose echo does not return counts as the timeout range, so the nearest returning one wins.
        heard = [d if -(nx * dx + ny * dy) >= limit and d < far else far
                 for d, (nx, ny), (dx, dy) in zip(ray_distances_cm, normals, directions)]
        echo_cm = [min(heard[i:i + rays]) for i in range(0, len(heard), rays)]
        return echo_cm, [d < far for d in echo_cm]

    def sample(self, echo_cm: list[float], returned: list[bool], count: int, rng: np.random.Generator) -> tuple[list[list[float]], list[list[bool]]]:
        """Draw `count` readings per sensor while the robot stands still.

        Args:
            echo_cm: (groups,) true distance of each cone's nearest returning echo [cm] (from `echoes`).
            returned: (groups,) whether an echo returns at all.
            count: samples per sensor.
            rng: the episode's generator.

        Returns:
            readings_cm: groups x count readings [cm]; `max_range_cm` (the timeout) where invalid.
            valid: groups x count: whether a reading is an echo within the valid range.
        """
        c = self.config
        low, high, ghost_p = c.min_range_cm, c.max_range_cm, c.ghost_probability
        ghost_scale = (high - low) / ghost_p if ghost_p else 0.0
        q = c.resolution_cm
        inv_q = 1.0 / q if q else 0.0
        uniforms = rng.random((len(echo_cm), 2, count)).tolist()
        normals = rng.standard_normal((len(echo_cm), count)).tolist()
        readings, valid = [], []
        for true_cm, echo_returns, (loss_u, ghost_u), noise in zip(echo_cm, returned, uniforms, normals):
            # Time of flight measured with the wrong speed of sound: every reading of the episode is scaled.
            distance = true_cm * self.scale
            sd = c.noise_sd_cm + c.noise_sd_per_cm * distance
            # The echo weakens with the square of the range, so a lost echo is more likely far away.
            loss_p = c.loss_probability + self._loss_growth * distance * distance
            audible = echo_returns and distance >= low
            if not audible:
                # Only ghost echoes can come back (the same arithmetic as below, without the dead branch).
                readings.append([low + ghost_scale * u if u < ghost_p else high for u in ghost_u])
                valid.append([u < ghost_p for u in ghost_u])
                continue
            group_readings, group_valid = [], []
            for z, u_loss, u_ghost in zip(noise, loss_u, ghost_u):
                if u_ghost < ghost_p:
                    # Given u < p, u / p is uniform on [0, 1): the ghost's range needs no draw of its own.
                    reading, ok = low + ghost_scale * u_ghost, True
                else:
                    reading = distance + sd * z
                    if q:
                        reading = round(reading * inv_q) * q
                    ok = audible and u_loss >= loss_p and low <= reading < high
                    if not ok:
                        reading = high
                group_readings.append(reading)
                group_valid.append(ok)
            readings.append(group_readings)
            valid.append(group_valid)
        return readings, valid

    def fusion_model(self) -> RangeSensorModel:
        """What the fusion knows about this sensor: its valid window and its errors as polynomials of d [cm].

        Per sample: (sd0 + sd1 d)^2 jitter plus q^2 / 12 quantisation. Per episode (systematic): the speed of
        sound's relative error 0.606 sd_T / c(T), and the cone's geometric error on oblique surfaces
        (`cone_error_rms`), both proportional to d.
        """
        c = self.config
        temperature_scale_sd = 0.606 * c.temperature_sd_c / _speed_of_sound_m_s(c.temperature_c)
        relative = temperature_scale_sd**2 + self.cone_error_rms() ** 2
        return RangeSensorModel(
            valid_range_cm=(c.min_range_cm, c.max_range_cm),
            invalid_is_lost=True,
            noise_variance=(c.noise_sd_cm**2 + c.resolution_cm**2 / 12.0, 2.0 * c.noise_sd_cm * c.noise_sd_per_cm, c.noise_sd_per_cm**2, 0.0, 0.0),
            systematic_variance=(0.0, 0.0, relative, 0.0, 0.0),
            resolution_squared=(c.resolution_cm**2, 0.0, 0.0, 0.0, 0.0),
        )

    def cone_error_rms(self) -> float:
        """RMS relative error of the cone's reading against the axis distance on a flat surface.

        The cone reports the nearest returning ray, so a surface met at incidence a reads as
        cos(a) / cos(a - offset) of the axis distance, offset being the returning ray nearest the normal.
        Averaged over incidences uniform from 0 to where the last ray's echo is lost.
        """
        offsets = np.asarray(self.ray_offsets_rad)
        max_incidence = math.radians(self.config.max_incidence_deg)
        incidence = np.linspace(0.0, max_incidence + offsets.max(), 2001)[:, None]
        off_normal = np.abs(incidence - offsets)
        best_cos = np.where(off_normal <= max_incidence, np.cos(off_normal), 0.0).max(axis=1)
        error = np.cos(incidence[:, 0]) / np.maximum(best_cos, 1e-12) - 1.0
        return float(np.sqrt(np.mean(np.where(best_cos > 0.0, error, 0.0) ** 2)))


class InfraredSensor:
    """Sharp GP2Y0A21-class rangers, one per group (see `InfraredConfig`).

    Args:
        config: the model's parameters.
        groups: number of sensors of this type (one per group).
    """

    def __init__(self, config: InfraredConfig, groups: int = len(SENSOR_ANGLES_DEG)):
        self.config = config
        self.groups = groups
        self.peak_v = config.curve_gain_v_cm / config.foldover_cm + config.curve_offset_v
        # The smallest excess over the curve offset that still converts to a distance within saturation.
        self._min_excess_v = config.curve_gain_v_cm / config.saturation_cm
        self.gains = [1.0] * groups

    def reset(self, rng: np.random.Generator) -> None:
        """Draw the per-unit calibration error of the episode."""
        sd = self.config.gain_sd
        self.gains = (1.0 + sd * rng.standard_normal(self.groups)).tolist() if sd else [1.0] * self.groups

    def voltage(self, distance_cm: float) -> float:
        """Noise-free output voltage at a true distance [V]: the datasheet curve, folding over below its peak."""
        c = self.config
        if distance_cm >= c.foldover_cm:
            return c.curve_gain_v_cm / distance_cm + c.curve_offset_v
        return self.peak_v * max(distance_cm, 0.0) / c.foldover_cm

    def to_distance(self, voltage_v: float) -> float:
        """The driver's inversion of the curve [cm], clipped to `saturation_cm` (it cannot see the fold-over)."""
        c = self.config
        return c.curve_gain_v_cm / max(voltage_v - c.curve_offset_v, self._min_excess_v)

    def sample(self, distance_cm: list[float], count: int, rng: np.random.Generator) -> tuple[list[list[float]], list[list[bool]]]:
        """Draw `count` readings per sensor while the robot stands still.

        Args:
            distance_cm: (groups,) true distance along each axis [cm].
            count: samples per sensor.
            rng: the episode's generator.

        Returns:
            readings_cm: groups x count converted readings [cm], within (0, saturation_cm].
            valid: groups x count: whether a reading lies in [min_range_cm, max_range_cm].
        """
        c = self.config
        low, high, full_scale = c.min_range_cm, c.max_range_cm, c.adc_full_scale_v
        noise_sd, spike_p, spike_sd = c.noise_sd_v, c.spike_probability, c.spike_sd_v
        adc = c.adc_resolution_v
        inv_adc = 1.0 / adc if adc else 0.0
        # The driver's inversion (`to_distance`), inlined: it runs for every sample.
        gain_v_cm, offset_v, min_excess = c.curve_gain_v_cm, c.curve_offset_v, self._min_excess_v
        normals = rng.standard_normal((len(distance_cm), 2, count)).tolist()
        uniforms = rng.random((len(distance_cm), count)).tolist()
        readings, valid = [], []
        for true_cm, gain, (noise, spike_size), spike_u in zip(distance_cm, self.gains, normals, uniforms):
            clean_v = self.voltage(true_cm) * gain
            group_readings = []
            for z, z_spike, u in zip(noise, spike_size, spike_u):
                volts = clean_v + noise_sd * z
                if u < spike_p:
                    volts += spike_sd * z_spike
                if adc:
                    volts = round(volts * inv_adc) * adc
                # Below the curve offset the inversion saturates; only the ADC's top needs clipping.
                excess = (volts if volts < full_scale else full_scale) - offset_v
                group_readings.append(gain_v_cm / (excess if excess > min_excess else min_excess))
            readings.append(group_readings)
            valid.append([low <= r <= high for r in group_readings])
        return readings, valid

    def fusion_model(self) -> RangeSensorModel:
        """What the fusion knows about this sensor: its valid window and its errors as polynomials of d [cm].

        d = a / (V - b) gives dd/dV = -d^2 / a: voltage noise sd_V (and the ADC's q^2 / 12) becomes distance
        noise sd_V d^2 / a per sample, and a relative gain error g (V -> (1 + g) V) becomes a systematic
        g d (1 + b d / a). Spikes are left to the outlier test.
        """
        c = self.config
        a, b = c.curve_gain_v_cm, c.curve_offset_v
        per_sample = (c.noise_sd_v**2 + c.adc_resolution_v**2 / 12.0) / a**2
        g2 = c.gain_sd**2
        return RangeSensorModel(
            valid_range_cm=(c.min_range_cm, c.max_range_cm),
            invalid_is_lost=False,
            noise_variance=(0.0, 0.0, 0.0, 0.0, per_sample),
            systematic_variance=(0.0, 0.0, g2, 2.0 * g2 * b / a, g2 * (b / a) ** 2),
            resolution_squared=(0.0, 0.0, 0.0, 0.0, (c.adc_resolution_v / a) ** 2),
        )


class Compass:
    """Electronic compass: true heading + per-episode bias + per-step noise (see `CompassConfig`)."""

    def __init__(self, config: CompassConfig):
        self.config = config
        self.bias_rad = 0.0

    def reset(self, rng: np.random.Generator) -> None:
        sd = self.config.bias_sd_deg
        self.bias_rad = math.radians(sd * rng.standard_normal()) if sd else 0.0

    def read(self, heading_rad: float, rng: np.random.Generator, disturbance_rad: float = 0.0) -> float:
        """The heading the compass reports [rad, counter-clockwise from +x, not wrapped]."""
        noise = math.radians(self.config.noise_sd_deg) * rng.standard_normal() if self.config.noise_sd_deg else 0.0
        return heading_rad + self.bias_rad + noise + disturbance_rad


# -- the suite ------------------------------------------------------------------------------------------------
class RealisticSensors:
    """Five groups of one ultrasonic and one infrared sensor, a compass, fault injection and pair fusion.

    One `measure` call is one control step: the robot stands still while every sensor takes
    `samples_per_step` readings (the paper's multiple sampling), so the rays are cast once (all groups in
    one call) and only the noise is drawn per sample. The infrared sensor looks along the ultrasonic cone's
    axis ray, and that ray's distance is the truth reported in `true_distances_m`.

    Args:
        body: robot body, for the mount points.
        config: sensor model parameters.
        samples_per_step: readings per sensor and control step (k).
        fusion: "adaptive" (default) or "paper" (Eqs. 2-7 literally).
        fusion_config: settings of the adaptive fusion.
        faults: fault settings (`ugv_gym.faults.resolve_faults` turns a preset name into one).
    """

    def __init__(self, body: Body, config: SensorConfig | None = None, samples_per_step: int = 5,
                 fusion: str = "adaptive", fusion_config: AdaptiveFusionConfig | None = None, faults: FaultConfig | None = None):
        config = config or SensorConfig()
        self.config = config
        self.mounts = SensorMounts.on_contour(body)
        groups = len(self.mounts.angles_rad)
        self.samples_per_step = samples_per_step
        self.ultrasonic = UltrasonicSensor(config.ultrasonic, groups)
        self.infrared = InfraredSensor(config.infrared, groups)
        self.compass = Compass(config.compass)
        self.ray_offsets_rad = self.ultrasonic.ray_offsets_rad
        self._axis_ray = len(self.ray_offsets_rad) // 2
        self.rays_per_step = groups * len(self.ray_offsets_rad)
        self.max_range_m = self.ultrasonic.max_range_m
        lows = (config.ultrasonic.min_range_cm, config.infrared.min_range_cm)
        highs = (config.ultrasonic.max_range_cm, config.infrared.max_range_cm)
        self.faults = FaultInjector(faults or FaultConfig(), groups, lows, highs)
        check_choice("fusion", fusion, FUSION_METHODS)
        # Without any reading or evidence a group reads the ultrasonic timeout range: nothing seen.
        far_cm = config.ultrasonic.max_range_cm
        if fusion == "paper":
            self.fusion = PaperFusion(far_cm)
        else:
            self.fusion = AdaptiveFusion((self.ultrasonic.fusion_model(), self.infrared.fusion_model()),
                                         fusion_config or AdaptiveFusionConfig(), far_cm=far_cm, groups=groups)

    def reset(self, rng: np.random.Generator) -> None:
        """Start an episode: draw the per-episode biases and clear fault and fusion state."""
        self.ultrasonic.reset(rng)
        self.infrared.reset(rng)
        self.compass.reset(rng)
        self.faults.reset()
        self.fusion.reset()

    def measure(self, world, pose: Pose, rng: np.random.Generator) -> Measurement:
        """One control step of sensing: rays, k samples per sensor, faults, fusion, compass.

        Args:
            world: the pymunk world (`ugv_gym.world.World`), for the ray casts.
            pose: the robot's pose.
            rng: the episode's generator (`env.np_random`).

        Returns:
            The fused distances (d1..d5 [cm]), the compass heading, the true axis distances and the
            per-sensor details for `info` (keys in the env card of `UGVAvoidEnv`).
        """
        origins, directions = self.mounts.world_rays(pose, self.ray_offsets_rad)
        distances_m, normals = world.cast_rays(origins, directions, self.max_range_m)
        rays = len(self.ray_offsets_rad)
        distances_cm = (distances_m * 100.0).tolist()
        echo_cm, returned = self.ultrasonic.echoes(distances_cm, normals.tolist(), directions)
        count = self.samples_per_step
        us_readings, us_valid = self.ultrasonic.sample(echo_cm, returned, count, rng)
        ir_readings, ir_valid = self.infrared.sample(distances_cm[self._axis_ray::rays], count, rng)
        groups = len(us_readings)
        # groups x (ultrasonic, infrared) x k; fromiter skips np.array's nested-list shape discovery.
        readings = np.fromiter(chain.from_iterable(us_readings + ir_readings), float, 2 * groups * count).reshape(2, groups, count).transpose(1, 0, 2)
        valid = np.array([us_valid, ir_valid], dtype=bool).transpose(1, 0, 2)
        faults = self.faults.apply(readings, valid, rng)
        if faults.injected:
            fused = self.fusion.fuse(readings.tolist(), valid.tolist())
        else:
            fused = self.fusion.fuse([list(pair) for pair in zip(us_readings, ir_readings)], [list(pair) for pair in zip(us_valid, ir_valid)])
        heading = self.compass.read(pose.heading, rng, faults.compass_offset_rad)
        details = {
            "range_readings_cm": readings,
            "range_valid": valid,
            "fusion_weights": fused.weights,
            "fused_distance_cm": fused.distance_cm,
            "fused_variance_cm2": fused.variance_cm2,
            "fusion_gated": fused.gated,
            "fusion_no_reading": fused.no_reading,
            "compass_heading_deg": wrap_angle_deg(math.degrees(heading)),
            "faults_active": faults.active,
        }
        return Measurement(fused.distance_cm, heading, distances_m[self._axis_ray::rays], details)
