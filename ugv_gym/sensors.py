"""Range sensors on the body contour and the compass: ideal rays, and realistic models with faults and fusion.

Five sensor groups look at -90, -45, 0, 45 and 90 degrees from the heading (the paper's sign: negative is
left, so d1 is the left sensor). Each sits where a ray from the body centre in its direction leaves the body
rectangle, so its reading is the gap between the body and the obstacle in that direction. Each group of the
realistic suite holds one ultrasonic and one infrared sensor on that mount point (docs/design.md 6):

- `UltrasonicSensor` (HC-SR04 class): a cone of rays (3 over 15 deg), the nearest echo that returns wins; an
  echo is lost on a ray meeting the surface beyond `max_incidence_deg` (the ray's hit normal gives the
  incidence), inside the blind zone, and at random, more often at long range; lost echoes read as a timeout
  (`max_range_cm`, invalid). Timing jitter grows with range, readings are quantised to `resolution_cm`,
  ghost echoes appear at random, and the air temperature of the episode scales every reading (speed of
  sound).
- `InfraredSensor` (Sharp GP2Y0A21 class): one ray on the group axis, modelled in the voltage domain
  (V = 21 / d_cm + 0.19), so voltage noise becomes distance noise growing with d^2; readings outside
  10-80 cm are flagged invalid; nearer than the curve's peak (about 7 cm) the voltage falls again, so a very
  near object reads farther away (fold-over); occasional voltage spikes.
- `Compass`: heading with per-step noise and a per-episode bias.

**Batch-native.** Every model works on a batch of robots (a leading axis of M robots, which are slots
`index` of a suite built for `count` robots); the single env is the batch of one (slot 0), the vector env
(`ugv_gym.vector_env`) the batch of N. The suites do not cast rays: they say which rays they need
(`rays(poses)`), the caller casts them (pymunk for the single env, the closed-form kernels of
`ugv_gym.batch_geometry` for the vector env) and hands the hit distances and normals to `measure`. Each
robot draws its noise from its own generator (`rngs[j]` for slot `index[j]`), in the same order whatever
the batch, so a robot's readings never depend on how many others there are or which slot it has. The
per-sample arithmetic runs in numba kernels (numpy's per-call cost dominates at 5 groups x k samples).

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
from typing import Any, Sequence

import numpy as np
from numba import njit, typed

from ugv_common.config import ConfigError, check_choice, check_count, check_range
from ugv_gym.faults import FaultConfig, FaultInjector
from ugv_gym.fusion import FUSION_METHODS, AdaptiveFusion, AdaptiveFusionConfig, PaperFusion, RangeSensorModel
from ugv_gym.geometry import Body
from ugv_gym.kinematics import Pose, paper_deg_to_ccw_rad, wrap_angle_deg
from ugv_gym.slots import slots
from ugv_gym.validity import TOP_INCLUSIVE, Windows, in_window

SENSOR_ANGLES_DEG = (-90.0, -45.0, 0.0, 45.0, 90.0)
SENSOR_NAMES = ("d1_left", "d2_left_front", "d3_front", "d4_right_front", "d5_right")
RANGE_SENSOR_NAMES = ("ultrasonic", "infrared")  # column order of every (..., 5, 2) array in `info`
_US_TOP, _IR_TOP = TOP_INCLUSIVE


@njit(cache=True)
def _world_rays(poses, mounts, body_directions, rays_per_mount, origins, directions):
    for n in range(poses.shape[0]):
        x, y, heading = poses[n, 0], poses[n, 1], poses[n, 2]
        cos, sin = math.cos(heading), math.sin(heading)
        for m in range(mounts.shape[0]):
            px, py = mounts[m, 0], mounts[m, 1]
            ox, oy = x + px * cos - py * sin, y + px * sin + py * cos
            for k in range(rays_per_mount):
                r = m * rays_per_mount + k
                bx, by = body_directions[r, 0], body_directions[r, 1]
                origins[n, r, 0], origins[n, r, 1] = ox, oy
                # Rotate the body-frame beam direction by the heading (two products each, no cos/sin per ray).
                directions[n, r, 0], directions[n, r, 1] = bx * cos - by * sin, bx * sin + by * cos


@dataclass(frozen=True)
class SensorMounts:
    """Body-frame mount points [m] and beam directions [rad, counter-clockwise from the heading]."""

    positions: tuple[tuple[float, float], ...]
    angles_rad: tuple[float, ...]

    @classmethod
    def on_contour(cls, body: Body, angles_deg: tuple[float, ...] = SENSOR_ANGLES_DEG) -> "SensorMounts":
        angles = tuple(paper_deg_to_ccw_rad(a) for a in angles_deg)
        return cls(tuple(body.contour_point(a) for a in angles), angles)

    def world_rays(self, poses: np.ndarray, offsets_rad: tuple[float, ...] = (0.0,)) -> tuple[np.ndarray, np.ndarray]:
        """Origins [m] and unit directions of the beams in the world frame.

        Args:
            poses: (M, 3) robot poses: x [m], y [m], heading [rad].
            offsets_rad: beam directions relative to each mount's axis [rad, counter-clockwise]; every mount
                casts one ray per offset (a cone).

        Returns:
            origins, directions: (M, R, 2) each, mount-major (all offsets of mount 1, then mount 2...).
        """
        poses = np.asarray(poses, dtype=float).reshape(-1, 3)
        body_directions = _body_directions(self.angles_rad, tuple(offsets_rad))
        rays = len(body_directions)
        origins, directions = np.empty((len(poses), rays, 2)), np.empty((len(poses), rays, 2))
        _world_rays(poses, np.asarray(self.positions, dtype=float), body_directions, len(offsets_rad), origins, directions)
        return origins, directions


@functools.lru_cache(maxsize=16)
def _body_directions(angles_rad: tuple[float, ...], offsets_rad: tuple[float, ...]) -> np.ndarray:
    """Unit beam directions (R, 2) in the body frame, mount-major (cached: mounts and cones never change)."""
    directions = np.array([(math.cos(a + d), math.sin(a + d)) for a in angles_rad for d in offsets_rad])
    directions.flags.writeable = False
    return directions


@dataclass
class Measurement:
    """What the sensor suite reports for one control step of M robots.

    Attributes:
        distances_cm: (M, 5) distance per group [cm], d1..d5, before clipping to the observation range.
        heading_rad: (M,) heading as the compass reads it [rad, counter-clockwise from +x].
        true_distances_m: (M, 5) exact beam distances along each group's axis [m] (for info and metrics,
            never for controllers).
        details: per-sensor extras for `info`, each with the robot axis first (raw readings, validity,
            fusion weights, ...).
    """

    distances_cm: np.ndarray
    heading_rad: np.ndarray
    true_distances_m: np.ndarray
    details: dict[str, Any] = field(default_factory=dict)

    def robot(self, j: int) -> "Measurement":
        """Robot j's measurement as one env's holds it: arrays without the robot axis, the compass heading and
        scalar details as Python floats and bools (what `info` reports)."""
        details: dict[str, Any] = {}
        for key, value in self.details.items():
            if isinstance(value, dict):
                details[key] = {k: (bool(v[j]) if v.ndim == 1 else v[j]) for k, v in value.items()}
            else:
                details[key] = float(value[j]) if value.ndim == 1 else value[j]
        return Measurement(self.distances_cm[j], float(self.heading_rad[j]), self.true_distances_m[j], details)


def measure_in_world(sensors, world, pose: Pose, rng: np.random.Generator) -> Measurement:
    """One robot's measurement in a pymunk world (`ugv_gym.world.World`): the suite's rays cast with pymunk,
    then the suite's models (slot 0). What the single env does every step.

    Returns:
        The measurement without the robot axis (`Measurement.robot`).
    """
    poses = np.array([[pose.x, pose.y, pose.heading]])
    origins, directions = sensors.rays(poses)
    distances_m, normals = world.cast_rays(origins[0].tolist(), directions[0].tolist(), sensors.max_range_m)
    return sensors.measure(poses, distances_m[None], normals[None], directions, [rng]).robot(0)


class IdealSensors:
    """Exact ray distances from the five mount points and a perfect compass (for ablations and tests).

    Args:
        body: robot body, for the mount points.
        max_range_m: beam length; nothing within it reads as this value [m].
        count: robots in the batch (kept for the common interface: ideal sensors keep no state).
    """

    rays_per_step = len(SENSOR_ANGLES_DEG)
    ray_offsets_rad = (0.0,)

    def __init__(self, body: Body, max_range_m: float, count: int = 1):
        self.mounts = SensorMounts.on_contour(body)
        self.max_range_m = max_range_m
        self.count = count

    def reset(self, rngs: Sequence[np.random.Generator], index=None) -> None:
        """Start an episode (ideal sensors keep no state and draw nothing)."""

    def rays(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The rays to cast at the poses (M, 3): origins and directions (M, 5, 2)."""
        return self.mounts.world_rays(poses, self.ray_offsets_rad)

    def measure(self, poses: np.ndarray, distances_m: np.ndarray, normals: np.ndarray, directions: np.ndarray,
                rngs: Sequence[np.random.Generator], index=None) -> Measurement:
        """Exact distances along the five beams [cm] and the true heading, from the hit distances (M, 5) [m]."""
        distances_m = np.asarray(distances_m, dtype=float)
        return Measurement(distances_m * 100.0, np.asarray(poses, dtype=float).reshape(-1, 3)[:, 2].copy(), distances_m)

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
        check_range(p + "min_range_cm", self.min_range_cm, 0.1, 10_000.0)
        check_range(p + "max_range_cm", self.max_range_cm, 0.1, 10_000.0)
        if self.max_range_cm <= self.min_range_cm:
            raise ConfigError(f"{p}max_range_cm: must be > min_range_cm ({self.min_range_cm}), got {self.max_range_cm}")
        check_range(p + "cone_width_deg", self.cone_width_deg, 0.0, 90.0)
        check_count(p + "cone_rays", self.cone_rays, 1, 99)
        if self.cone_rays % 2 == 0:
            raise ConfigError(f"{p}cone_rays: must be an odd number >= 1 (one ray on the axis), got {self.cone_rays}")
        check_range(p + "max_incidence_deg", self.max_incidence_deg, 0.0, 89.0)
        check_range(p + "noise_sd_cm", self.noise_sd_cm, 0.0, 1000.0)
        check_range(p + "noise_sd_per_cm", self.noise_sd_per_cm, 0.0, 1.0)
        check_range(p + "resolution_cm", self.resolution_cm, 0.001, 100.0, or_zero=True)  # quantisation divides by it
        check_range(p + "temperature_sd_c", self.temperature_sd_c, 0.0, 30.0)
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
        for name in ("min_range_cm", "max_range_cm", "foldover_cm", "saturation_cm"):
            check_range(p + name, getattr(self, name), 0.1, 10_000.0)
        check_range(p + "curve_gain_v_cm", self.curve_gain_v_cm, 0.01, 10_000.0)
        check_range(p + "adc_full_scale_v", self.adc_full_scale_v, 0.1, 100.0)
        if not self.foldover_cm <= self.min_range_cm < self.max_range_cm < self.saturation_cm:
            raise ConfigError(f"{p}ranges: need foldover_cm <= min_range_cm < max_range_cm < saturation_cm, got "
                              f"{self.foldover_cm}, {self.min_range_cm}, {self.max_range_cm}, {self.saturation_cm}")
        for name in ("curve_offset_v", "noise_sd_v", "spike_sd_v"):
            check_range(p + name, getattr(self, name), 0.0, 100.0)
        check_range(p + "adc_resolution_v", self.adc_resolution_v, 1e-6, 10.0, or_zero=True)  # quantisation divides by it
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
# Per control step the models handle M robots x 5 groups x k samples. Each robot's random numbers are drawn
# in one call per model from its own generator (the same calls, in the same order, as a robot alone), and
# the per-sample arithmetic runs in the numba kernels below.
def _speed_of_sound_m_s(temperature_c: float) -> float:
    """Speed of sound in dry air [m/s] (the usual linearisation around 0 degC)."""
    return 331.3 + 0.606 * temperature_c


class GeneratorRows:
    """Robots' generators as the draw kernel takes them: rows `rows` of a numba typed list of generators.

    Putting a generator into a typed list costs about 0.25 ms (numba unboxes it), so a typed list is built
    once for a set of robots and a subset of them (the robots a vector env observes while others stand
    still) is a choice of its rows, not a new list. Iterating or indexing gives the generator objects
    themselves, in row order (for the models that draw from Python).
    """

    def __init__(self, generators: typed.List, rows: np.ndarray, objects: Sequence[np.random.Generator]):
        self.generators, self.rows, self.objects = generators, np.asarray(rows, dtype=np.int64), tuple(objects)

    def subset(self, rows: np.ndarray) -> "GeneratorRows":
        """The generators of rows `rows` of this one's (e.g. a vector env's slots)."""
        rows = np.asarray(rows, dtype=np.int64)
        return GeneratorRows(self.generators, self.rows[rows], [self.objects[i] for i in rows.tolist()])

    def __len__(self) -> int:
        return len(self.rows)

    def __iter__(self):
        return iter(self.objects)

    def __getitem__(self, j: int) -> np.random.Generator:
        return self.objects[j]


# The typed list is built and filled in cached kernels: `typed.List()` and its `append` called from Python
# compile numba's list code for the generator type in every new process (0.4 s, measured), not cached.
@njit(cache=True)
def _list_of(rng):
    generators = typed.List()
    generators.append(rng)
    return generators


@njit(cache=True)
def _append(generators, rng):
    generators.append(rng)


_LAST_GENERATORS: list = [(), None]  # (generators, their GeneratorRows): the single env asks with the same one each step


def generator_list(rngs: Sequence[np.random.Generator] | GeneratorRows) -> GeneratorRows:
    """The robots' generators as the draw kernel takes them (`GeneratorRows`; one passes through).

    Building a typed list costs tens of microseconds, so the last one built is reused while the same
    generator objects are asked for again (the single env's `np_random`, step after step)."""
    if isinstance(rngs, GeneratorRows):
        return rngs
    last, generators = _LAST_GENERATORS
    if len(last) == len(rngs) and (len(rngs) == 1 and last[0] is rngs[0] or all(a is b for a, b in zip(last, rngs))):
        return generators
    rngs = tuple(rngs)
    typed_list = _list_of(rngs[0]) if rngs else typed.List()  # an empty batch as before
    for rng in rngs[1:]:
        _append(typed_list, rng)
    generators = GeneratorRows(typed_list, np.arange(len(rngs)), rngs)
    _LAST_GENERATORS[:] = [rngs, generators]
    return generators


@njit(cache=True)
def _fill(rngs, rows, first, first_uniform, second, second_uniform):
    for j in range(len(rows)):
        rng = rngs[rows[j]]
        values = first[j].reshape(-1)
        for i in range(values.size):
            values[i] = rng.random() if first_uniform else rng.standard_normal()
        values = second[j].reshape(-1)
        for i in range(values.size):
            values[i] = rng.random() if second_uniform else rng.standard_normal()


def _draw(rngs: Sequence[np.random.Generator], draws: tuple[tuple[str, tuple[int, ...]], ...]) -> list[np.ndarray]:
    """Each robot's random numbers for one step: for every robot in turn, its (kind, shape) `draws` in that
    order ("random": uniform [0, 1), "normal": standard normal), from its own generator, into arrays with the
    robot axis first. numba's Generator support draws exactly numpy's streams (the same as
    `rng.random(shape)` then `rng.standard_normal(shape)`, on the generator's own state) without a Python call
    per robot. Two draws (`_fill`'s arity) serve every model here."""
    (first_kind, first_shape), (second_kind, second_shape) = draws
    rows = generator_list(rngs)
    first, second = np.empty((len(rows),) + first_shape), np.empty((len(rows),) + second_shape)
    _fill(rows.generators, rows.rows, first, first_kind == "random", second, second_kind == "random")
    return [first, second]


def _readings(count: int, groups: int, samples: int) -> tuple[np.ndarray, np.ndarray]:
    """Empty readings [cm] and validity flags (count, groups, samples) for a sampling kernel to fill."""
    return np.empty((count, groups, samples)), np.empty((count, groups, samples), dtype=bool)


@njit(cache=True)
def _ultrasonic_echoes(distances_cm, normals, directions, rays_per_cone, cos_max_incidence, far_cm, echo_cm, returned):
    for n in range(distances_cm.shape[0]):
        for g in range(echo_cm.shape[1]):
            best = far_cm
            for k in range(rays_per_cone):
                r = g * rays_per_cone + k
                d = distances_cm[n, r]
                # The echo returns while the incidence (ray against the surface normal) stays within the
                # limit; a ray whose echo does not return counts as the timeout range.
                heard = d if -(normals[n, r, 0] * directions[n, r, 0] + normals[n, r, 1] * directions[n, r, 1]) >= cos_max_incidence and d < far_cm else far_cm
                best = min(best, heard)
            echo_cm[n, g] = best
            returned[n, g] = best < far_cm


@njit(cache=True)
def _ultrasonic_sample(echo_cm, returned, scale, uniforms, normals, low, high, ghost_p, noise_sd_cm, noise_sd_per_cm,
                       resolution_cm, loss_probability, loss_growth, readings, valid):
    ghost_scale = (high - low) / ghost_p if ghost_p else 0.0
    q = resolution_cm
    inv_q = 1.0 / q if q else 0.0
    for n in range(echo_cm.shape[0]):
        for g in range(echo_cm.shape[1]):
            # Time of flight measured with the wrong speed of sound: every reading of the episode is scaled.
            distance = echo_cm[n, g] * scale[n]
            sd = noise_sd_cm + noise_sd_per_cm * distance
            # The echo weakens with the square of the range, so a lost echo is more likely far away.
            loss_p = loss_probability + loss_growth * distance * distance
            audible = returned[n, g] and distance >= low
            for k in range(readings.shape[2]):
                u_loss, u_ghost = uniforms[n, g, 0, k], uniforms[n, g, 1, k]
                if u_ghost < ghost_p:
                    # Given u < p, u / p is uniform on [0, 1): the ghost's range needs no draw of its own.
                    reading, ok = low + ghost_scale * u_ghost, True
                elif not audible:
                    reading, ok = high, False
                else:
                    reading = distance + sd * normals[n, g, k]
                    if q:
                        reading = np.rint(reading * inv_q) * q
                    ok = u_loss >= loss_p and in_window(reading, low, high, _US_TOP)
                    if not ok:
                        reading = high
                readings[n, g, k] = reading
                valid[n, g, k] = ok


@njit(cache=True)
def _infrared_voltage(distance_cm, curve_gain_v_cm, curve_offset_v, foldover_cm, peak_v):
    if distance_cm >= foldover_cm:
        return curve_gain_v_cm / distance_cm + curve_offset_v
    return peak_v * max(distance_cm, 0.0) / foldover_cm


@njit(cache=True)
def _infrared_to_distance(voltage_v, curve_gain_v_cm, curve_offset_v, min_excess_v):
    excess = voltage_v - curve_offset_v
    return curve_gain_v_cm / (excess if excess > min_excess_v else min_excess_v)


@njit(cache=True)
def _infrared_sample(distance_cm, gains, normals, uniforms, low, high, curve_gain_v_cm, curve_offset_v, foldover_cm,
                     peak_v, min_excess_v, full_scale_v, noise_sd_v, spike_p, spike_sd_v, adc_v, readings, valid):
    inv_adc = 1.0 / adc_v if adc_v else 0.0
    for n in range(distance_cm.shape[0]):
        for g in range(distance_cm.shape[1]):
            clean_v = _infrared_voltage(distance_cm[n, g], curve_gain_v_cm, curve_offset_v, foldover_cm, peak_v) * gains[n, g]
            for k in range(readings.shape[2]):
                volts = clean_v + noise_sd_v * normals[n, g, 0, k]
                if uniforms[n, g, k] < spike_p:
                    volts += spike_sd_v * normals[n, g, 1, k]
                if adc_v:
                    volts = np.rint(volts * inv_adc) * adc_v
                # Below the curve offset the inversion saturates; only the ADC's top needs clipping.
                reading = _infrared_to_distance(min(volts, full_scale_v), curve_gain_v_cm, curve_offset_v, min_excess_v)
                readings[n, g, k] = reading
                valid[n, g, k] = in_window(reading, low, high, _IR_TOP)


class UltrasonicSensor:
    """HC-SR04-class rangers, one per group and robot (see `UltrasonicConfig`).

    Args:
        config: the model's parameters.
        groups: number of sensors of this type per robot (one per group).
        count: robots in the batch.

    Attributes:
        scale: (count,) this episode's reading scale of each robot (speed of sound assumed / actual).
    """

    def __init__(self, config: UltrasonicConfig, groups: int = len(SENSOR_ANGLES_DEG), count: int = 1):
        self.config = config
        self.groups = groups
        self.count = count
        half = math.radians(config.cone_width_deg) / 2.0
        self.ray_offsets_rad = tuple(np.linspace(-half, half, config.cone_rays).tolist()) if config.cone_rays > 1 else (0.0,)
        self._cos_max_incidence = math.cos(math.radians(config.max_incidence_deg))
        self._loss_growth = (config.loss_probability_at_max - config.loss_probability) / config.max_range_cm**2
        self.scale = np.ones(count)

    @property
    def max_range_m(self) -> float:
        return self.config.max_range_cm / 100.0

    def reset(self, rngs: Sequence[np.random.Generator], index=None) -> None:
        """Draw the episode's air temperature of each robot in `index`; the driver assumes `temperature_c`."""
        c = self.config
        for rng, n in zip(rngs, slots(index, self.count)):
            actual = c.temperature_c + c.temperature_sd_c * rng.standard_normal() if c.temperature_sd_c else c.temperature_c
            self.scale[n] = _speed_of_sound_m_s(c.temperature_c) / _speed_of_sound_m_s(actual)

    def echoes(self, ray_distances_cm: np.ndarray, normals: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The nearest echo that returns from each cone.

        Args:
            ray_distances_cm: (M, cones * cone_rays) hit distance of each ray [cm], cone by cone
                (`max_range_cm` or more for no hit).
            normals: (M, cones * cone_rays, 2) surface normal at each hit, pointing out of the surface
                (zeros for no hit), as pymunk's segment query returns it.
            directions: (M, cones * cone_rays, 2) unit direction of each ray.

        Returns:
            echo_cm: (M, cones) nearest returning echo of each cone [cm], `max_range_cm` where none returns.
            returned: (M, cones) whether any ray's echo returns (not too oblique, within range).
        """
        distances = np.asarray(ray_distances_cm, dtype=float)
        count, cones = len(distances), distances.shape[1] // len(self.ray_offsets_rad)
        echo_cm, returned = np.empty((count, cones)), np.empty((count, cones), dtype=bool)
        _ultrasonic_echoes(distances, np.asarray(normals, dtype=float), np.asarray(directions, dtype=float),
                           len(self.ray_offsets_rad), self._cos_max_incidence, float(self.config.max_range_cm), echo_cm, returned)
        return echo_cm, returned

    def sample(self, echo_cm: np.ndarray, returned: np.ndarray, samples: int, rngs: Sequence[np.random.Generator],
               index=None) -> tuple[np.ndarray, np.ndarray]:
        """Draw `samples` readings per sensor while the robots stand still.

        Args:
            echo_cm: (M, groups) true distance of each cone's nearest returning echo [cm] (from `echoes`).
            returned: (M, groups) whether an echo returns at all.
            samples: samples per sensor (k).
            rngs: each robot's generator.
            index: the robots' slots (default: 0 .. M-1).

        Returns:
            readings_cm: (M, groups, k) readings [cm]; `max_range_cm` (the timeout) where invalid.
            valid: (M, groups, k): whether a reading is an echo within the valid range.
        """
        c = self.config
        echo_cm = np.asarray(echo_cm, dtype=float)
        count, groups = echo_cm.shape
        uniforms, normals = _draw(rngs, (("random", (groups, 2, samples)), ("normal", (groups, samples))))
        readings, valid = _readings(count, groups, samples)
        _ultrasonic_sample(echo_cm, np.asarray(returned, dtype=bool), self.scale[slots(index, count)], uniforms, normals,
                           float(c.min_range_cm), float(c.max_range_cm), float(c.ghost_probability), float(c.noise_sd_cm),
                           float(c.noise_sd_per_cm), float(c.resolution_cm), float(c.loss_probability), self._loss_growth,
                           readings, valid)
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
    """Sharp GP2Y0A21-class rangers, one per group and robot (see `InfraredConfig`).

    Args:
        config: the model's parameters.
        groups: number of sensors of this type per robot (one per group).
        count: robots in the batch.

    Attributes:
        gains: (count, groups) this episode's calibration gain of each unit.
    """

    def __init__(self, config: InfraredConfig, groups: int = len(SENSOR_ANGLES_DEG), count: int = 1):
        self.config = config
        self.groups = groups
        self.count = count
        self.peak_v = config.curve_gain_v_cm / config.foldover_cm + config.curve_offset_v
        # The smallest excess over the curve offset that still converts to a distance within saturation.
        self._min_excess_v = config.curve_gain_v_cm / config.saturation_cm
        self.gains = np.ones((count, groups))

    def reset(self, rngs: Sequence[np.random.Generator], index=None) -> None:
        """Draw the per-unit calibration error of the episode of each robot in `index`."""
        sd = self.config.gain_sd
        for rng, n in zip(rngs, slots(index, self.count)):
            self.gains[n] = 1.0 + sd * rng.standard_normal(self.groups) if sd else 1.0

    def voltage(self, distance_cm: float) -> float:
        """Noise-free output voltage at a true distance [V]: the datasheet curve, folding over below its peak."""
        c = self.config
        return _infrared_voltage(float(distance_cm), c.curve_gain_v_cm, c.curve_offset_v, c.foldover_cm, self.peak_v)

    def to_distance(self, voltage_v: float) -> float:
        """The driver's inversion of the curve [cm], clipped to `saturation_cm` (it cannot see the fold-over)."""
        c = self.config
        return _infrared_to_distance(float(voltage_v), c.curve_gain_v_cm, c.curve_offset_v, self._min_excess_v)

    def sample(self, distance_cm: np.ndarray, samples: int, rngs: Sequence[np.random.Generator], index=None) -> tuple[np.ndarray, np.ndarray]:
        """Draw `samples` readings per sensor while the robots stand still.

        Args:
            distance_cm: (M, groups) true distance along each axis [cm].
            samples: samples per sensor (k).
            rngs: each robot's generator.
            index: the robots' slots (default: 0 .. M-1).

        Returns:
            readings_cm: (M, groups, k) converted readings [cm], within (0, saturation_cm].
            valid: (M, groups, k): whether a reading lies in [min_range_cm, max_range_cm].
        """
        c = self.config
        distance_cm = np.asarray(distance_cm, dtype=float)
        count, groups = distance_cm.shape
        normals, uniforms = _draw(rngs, (("normal", (groups, 2, samples)), ("random", (groups, samples))))
        readings, valid = _readings(count, groups, samples)
        _infrared_sample(distance_cm, self.gains[slots(index, count)], normals, uniforms, float(c.min_range_cm), float(c.max_range_cm),
                         float(c.curve_gain_v_cm), float(c.curve_offset_v), float(c.foldover_cm), self.peak_v, self._min_excess_v,
                         float(c.adc_full_scale_v), float(c.noise_sd_v), float(c.spike_probability), float(c.spike_sd_v),
                         float(c.adc_resolution_v), readings, valid)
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
    """Electronic compass: true heading + per-episode bias + per-step noise (see `CompassConfig`), per robot.

    Attributes:
        bias_rad: (count,) this episode's bias of each robot [rad].
    """

    def __init__(self, config: CompassConfig, count: int = 1):
        self.config = config
        self.count = count
        self.bias_rad = np.zeros(count)

    def reset(self, rngs: Sequence[np.random.Generator], index=None) -> None:
        sd = self.config.bias_sd_deg
        for rng, n in zip(rngs, slots(index, self.count)):
            self.bias_rad[n] = math.radians(sd * rng.standard_normal()) if sd else 0.0

    def read(self, heading_rad: np.ndarray, rngs: Sequence[np.random.Generator], index=None,
             disturbance_rad: np.ndarray | float = 0.0) -> np.ndarray:
        """The headings (M,) the compasses report [rad, counter-clockwise from +x, not wrapped]."""
        heading_rad = np.asarray(heading_rad, dtype=float).reshape(-1)
        if self.config.noise_sd_deg:
            noise = math.radians(self.config.noise_sd_deg) * _draw(rngs, (("normal", (1,)), ("normal", (0,))))[0][:, 0]
        else:
            noise = np.zeros(len(heading_rad))
        return heading_rad + self.bias_rad[slots(index, len(heading_rad))] + noise + disturbance_rad


# -- the suite ------------------------------------------------------------------------------------------------
class RealisticSensors:
    """Five groups of one ultrasonic and one infrared sensor, a compass, fault injection and pair fusion, for
    a batch of `count` robots.

    One `measure` call is one control step: each robot stands still while every sensor takes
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
        count: robots in the batch.
    """

    def __init__(self, body: Body, config: SensorConfig | None = None, samples_per_step: int = 5,
                 fusion: str = "adaptive", fusion_config: AdaptiveFusionConfig | None = None, faults: FaultConfig | None = None,
                 count: int = 1):
        config = config or SensorConfig()
        self.config = config
        self.count = count
        self.mounts = SensorMounts.on_contour(body)
        groups = len(self.mounts.angles_rad)
        self.samples_per_step = samples_per_step
        self.ultrasonic = UltrasonicSensor(config.ultrasonic, groups, count)
        self.infrared = InfraredSensor(config.infrared, groups, count)
        self.compass = Compass(config.compass, count)
        self.ray_offsets_rad = self.ultrasonic.ray_offsets_rad
        self._axis_ray = len(self.ray_offsets_rad) // 2
        self.rays_per_step = groups * len(self.ray_offsets_rad)
        self.max_range_m = self.ultrasonic.max_range_m
        self.faults = FaultInjector(faults or FaultConfig(), groups, Windows.of(config), count)
        check_choice("fusion", fusion, FUSION_METHODS)
        # Without any reading or evidence a group reads the ultrasonic timeout range: nothing seen.
        far_cm = config.ultrasonic.max_range_cm
        if fusion == "paper":
            self.fusion = PaperFusion(far_cm, groups, count)
        else:
            self.fusion = AdaptiveFusion((self.ultrasonic.fusion_model(), self.infrared.fusion_model()),
                                         fusion_config or AdaptiveFusionConfig(), far_cm=far_cm, groups=groups, count=count)

    def reset(self, rngs: Sequence[np.random.Generator], index=None) -> None:
        """Start an episode of each robot in `index`: draw its per-episode biases, clear its fault and fusion state."""
        index = slots(index, self.count)
        # One robot at a time in the single env's order (ultrasonic, infrared, compass): each robot's draws
        # come from its own generator, so their order across robots does not matter.
        self.ultrasonic.reset(rngs, index)
        self.infrared.reset(rngs, index)
        self.compass.reset(rngs, index)
        self.faults.reset(index)
        self.fusion.reset(index)

    def rays(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The rays to cast at the poses (M, 3): origins and directions (M, 5 * cone_rays, 2), cone by cone."""
        return self.mounts.world_rays(poses, self.ray_offsets_rad)

    def measure(self, poses: np.ndarray, distances_m: np.ndarray, normals: np.ndarray, directions: np.ndarray,
                rngs: Sequence[np.random.Generator], index=None) -> Measurement:
        """One control step of sensing for M robots: k samples per sensor, faults, fusion, compass.

        Args:
            poses: (M, 3) the robots' poses (x [m], y [m], heading [rad]).
            distances_m, normals, directions: the rays of `rays(poses)` as cast: (M, R) hit distances [m]
                (`max_range_m` for no hit), (M, R, 2) hit normals and the rays' directions.
            rngs: each robot's generator (`env.np_random` for the single env).
            index: the robots' slots (default: 0 .. M-1).

        Returns:
            The fused distances (d1..d5 [cm]), the compass headings, the true axis distances and the
            per-sensor details for `info` (keys in the env card of `UGVAvoidEnv`), robot axis first.
        """
        index = slots(index, len(poses))
        rngs = generator_list(rngs)  # once for the three models that draw per sample
        distances_m = np.asarray(distances_m, dtype=float)
        rays = len(self.ray_offsets_rad)
        distances_cm = distances_m * 100.0
        echo_cm, returned = self.ultrasonic.echoes(distances_cm, normals, directions)
        count = self.samples_per_step
        us_readings, us_valid = self.ultrasonic.sample(echo_cm, returned, count, rngs, index)
        ir_readings, ir_valid = self.infrared.sample(distances_cm[:, self._axis_ray::rays], count, rngs, index)
        # robots x groups x (ultrasonic, infrared) x k
        readings = np.stack([us_readings, ir_readings], axis=2)
        valid = np.stack([us_valid, ir_valid], axis=2)
        faults = self.faults.apply(readings, valid, rngs, index)
        fused = self.fusion.fuse(readings, valid, index)
        heading = self.compass.read(np.asarray(poses, dtype=float).reshape(-1, 3)[:, 2], rngs, index, faults.compass_offset_rad)
        details = {
            "range_readings_cm": readings,
            "range_valid": valid,
            "fusion_weights": fused.weights,
            "fused_distance_cm": fused.distance_cm,
            "fused_variance_cm2": fused.variance_cm2,
            "fusion_gated": fused.gated,
            "fusion_no_reading": fused.no_reading,
            "compass_heading_deg": wrap_angle_deg(np.degrees(heading)),
            "faults_active": faults.active,
        }
        return Measurement(fused.distance_cm, heading, distances_m[:, self._axis_ray::rays], details)
