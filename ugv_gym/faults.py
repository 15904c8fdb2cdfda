"""Fault injection for the realistic sensor suite: dropout, stuck-at, spikes, drift, group loss, compass disturbance.

Each kind of fault strikes its targets (sensor groups 1..5 and, for range faults, the ultrasonic and/or the
infrared sensor of each) either at random (`probability`: the chance per control step that it starts on each
target not already faulted) or on a schedule (`start_step`: active on every target from that control step
on); once started it lasts `duration_steps` steps (0: to the end of the episode). Control step 0 is the
observation returned by `reset`. While active:

- dropout: no reading at all: the driver gets no answer and reports `NO_ANSWER_CM` (-1), flagged invalid
  (an HC-SR04 whose echo line never rises, an infrared output stuck at 0 V: both outside what a working
  sensor produces, so the driver can tell them from a timeout or a far object);
- stuck: every sample repeats one value (`value_cm`, or the reading when the fault began), flagged as the
  driver would flag that value;
- spike: each sample is, with `sample_probability`, replaced by a value drawn uniformly over the sensor's
  valid range (an outlier the driver cannot tell from a reading);
- drift: an offset growing by `rate_cm_per_step` each active step is added to every valid reading;
- group_loss: both sensors of a group give no reading (a cable or a board lost);
- compass: the heading reads `offset_deg` off (a magnetic disturbance).

`faults=` of the env takes a preset name (`configs/faults/<name>.yaml`: none, mild, harsh, ir_dead, us_dead),
the path of such a YAML file, a mapping of `FaultConfig` fields or a `FaultConfig`. Every random draw comes
from the generator passed to `FaultInjector.apply`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar, Mapping, Sequence

import numpy as np

from ugv_common.config import ConfigError, check_choice, check_count, check_range, from_dict, load_yaml
from ugv_common.resources import preset_file, preset_names
from ugv_gym.fusion import NO_ANSWER_CM
from ugv_gym.slots import slots
from ugv_gym.validity import Windows, valid_readings

FAULT_PRESET_FOLDER = "faults"  # in the shipped configs/
RANGE_FAULT_SENSORS = ("both", "ultrasonic", "infrared")
ALL_GROUPS = (1, 2, 3, 4, 5)
MAX_STEPS = 10**9  # a step count in a fault schedule: beyond any episode
_FOREVER = np.iinfo(np.int64).max // 4


@dataclass(frozen=True)
class FaultTiming:
    """When a fault strikes.

    Attributes:
        probability: chance per control step that the fault starts on each target not already faulted.
        start_step: schedule instead: active on every target from this control step on (None: off).
        duration_steps: control steps a started fault lasts; 0 = to the end of the episode.
    """

    kind: ClassVar[str] = "fault"

    probability: float = 0.0
    start_step: int | None = None
    duration_steps: int = 0

    def __post_init__(self) -> None:
        p = f"faults.{self.kind}."
        check_range(p + "probability", self.probability, 0.0, 1.0)
        if self.start_step is not None:
            check_count(p + "start_step", self.start_step, 0, MAX_STEPS)
            if self.probability > 0.0:
                raise ConfigError(f"{p}: give either probability ({self.probability}) or start_step ({self.start_step}), not both")
        check_count(p + "duration_steps", self.duration_steps, 0, MAX_STEPS)  # 0: to the end of the episode

    @property
    def enabled(self) -> bool:
        return self.probability > 0.0 or self.start_step is not None


def _check_groups(key: str, groups: tuple[int, ...]) -> None:
    if not groups or len(set(groups)) != len(groups) or not all(g in ALL_GROUPS for g in groups):
        raise ConfigError(f"{key}: expected distinct sensor groups from {list(ALL_GROUPS)} (1 = left), got {list(groups)}")


@dataclass(frozen=True)
class RangeFault(FaultTiming):
    """A fault of range sensors.

    Attributes:
        groups: sensor groups it may strike (1 = left .. 5 = right).
        sensors: "both", "ultrasonic" or "infrared".
    """

    groups: tuple[int, ...] = ALL_GROUPS
    sensors: str = "both"

    def __post_init__(self) -> None:
        super().__post_init__()
        _check_groups(f"faults.{self.kind}.groups", self.groups)
        check_choice(f"faults.{self.kind}.sensors", self.sensors, RANGE_FAULT_SENSORS)


@dataclass(frozen=True)
class DropoutFault(RangeFault):
    """No reading while active."""

    kind: ClassVar[str] = "dropout"


@dataclass(frozen=True)
class StuckFault(RangeFault):
    """Stuck-at: every sample repeats one value.

    Attributes:
        value_cm: the value [cm]; None: the sensor's first reading of the step the fault began.
    """

    kind: ClassVar[str] = "stuck"
    value_cm: float | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.value_cm is not None:
            check_range("faults.stuck.value_cm", self.value_cm, 0.0, 1e4)


@dataclass(frozen=True)
class SpikeFault(RangeFault):
    """Outliers.

    Attributes:
        sample_probability: chance per sample, while active, that it is replaced by a value drawn uniformly
            over the sensor's valid range.
    """

    kind: ClassVar[str] = "spike"
    sample_probability: float = 0.3

    def __post_init__(self) -> None:
        super().__post_init__()
        check_range("faults.spike.sample_probability", self.sample_probability, 0.0, 1.0)


@dataclass(frozen=True)
class DriftFault(RangeFault):
    """Slow drift.

    Attributes:
        rate_cm_per_step: growth of the offset per active control step [cm/step] (negative: reads nearer).
    """

    kind: ClassVar[str] = "drift"
    rate_cm_per_step: float = 0.5

    def __post_init__(self) -> None:
        super().__post_init__()
        check_range("faults.drift.rate_cm_per_step", self.rate_cm_per_step, -100.0, 100.0)


@dataclass(frozen=True)
class GroupLossFault(FaultTiming):
    """Both sensors of a group give no reading.

    Attributes:
        groups: sensor groups it may strike (1 = left .. 5 = right).
    """

    kind: ClassVar[str] = "group_loss"
    groups: tuple[int, ...] = ALL_GROUPS

    def __post_init__(self) -> None:
        super().__post_init__()
        _check_groups("faults.group_loss.groups", self.groups)


@dataclass(frozen=True)
class CompassFault(FaultTiming):
    """Magnetic disturbance of the compass.

    Attributes:
        offset_deg: heading error while active [deg, counter-clockwise positive].
    """

    kind: ClassVar[str] = "compass"
    offset_deg: float = 20.0

    def __post_init__(self) -> None:
        super().__post_init__()
        check_range("faults.compass.offset_deg", self.offset_deg, -180.0, 180.0)


@dataclass(frozen=True)
class FaultConfig:
    """All fault kinds; the defaults inject nothing (the `none` preset)."""

    dropout: DropoutFault = field(default_factory=DropoutFault)
    stuck: StuckFault = field(default_factory=StuckFault)
    spike: SpikeFault = field(default_factory=SpikeFault)
    drift: DriftFault = field(default_factory=DriftFault)
    group_loss: GroupLossFault = field(default_factory=GroupLossFault)
    compass: CompassFault = field(default_factory=CompassFault)

    @property
    def enabled(self) -> bool:
        return any(getattr(self, name).enabled for name in FAULT_KINDS)


FAULT_KINDS = ("dropout", "stuck", "spike", "drift", "group_loss", "compass")
RANGE_FAULT_KINDS = ("dropout", "stuck", "spike", "drift")


def fault_presets() -> list[str]:
    """Names of the fault presets in `configs/faults/`."""
    return preset_names(FAULT_PRESET_FOLDER)


def check_fault_spec(key: str, spec: Any) -> None:
    """Raise ConfigError unless a string `spec` names a preset or an existing YAML file."""
    if isinstance(spec, str) and not preset_file(key, spec, FAULT_PRESET_FOLDER, "fault").is_file():
        raise ConfigError(f"{key}: fault file {spec!r} does not exist")


def resolve_faults(spec: FaultConfig | Mapping[str, Any] | str | None) -> FaultConfig:
    """A FaultConfig from a preset name, a YAML path, a mapping or a FaultConfig (None: no faults)."""
    if spec is None:
        return FaultConfig()
    if isinstance(spec, FaultConfig):
        return spec
    if isinstance(spec, Mapping):
        return from_dict(FaultConfig, spec, prefix="faults.")
    check_fault_spec("faults", spec)
    return from_dict(FaultConfig, load_yaml(preset_file("faults", spec, FAULT_PRESET_FOLDER, "fault")), prefix="faults.")


@dataclass
class FaultReport:
    """Which faults are active this control step, for a batch of M robots.

    Attributes:
        active: kind -> mask: (M, groups, 2) bool for dropout, stuck, spike and drift (columns ultrasonic,
            infrared), (M, groups) bool for group_loss, (M,) bool for compass.
        compass_offset_rad: (M,) heading error the compass adds this step [rad].
    """

    active: dict[str, Any]
    compass_offset_rad: np.ndarray


class FaultInjector:
    """Applies a FaultConfig to the (groups, 2, k) readings of each control step (columns ultrasonic,
    infrared) of each robot of a batch; each robot has its own timers and its own step count.

    Args:
        config: the faults.
        groups: number of sensor groups.
        windows: the sensors' validity windows (`ugv_gym.validity.Windows`), for re-flagging changed readings.
        count: robots in the batch.
    """

    def __init__(self, config: FaultConfig, groups: int, windows: Windows, count: int = 1):
        self.config = config
        self.enabled = config.enabled
        self.groups = groups
        self.count = count
        self.windows = windows
        # Shaped (2, 1) to broadcast over (..., groups, 2, k) readings.
        self._low = np.asarray(windows.low, dtype=float).reshape(2, 1)
        self._high = np.asarray(windows.high, dtype=float).reshape(2, 1)
        self._targets = {}
        for kind in RANGE_FAULT_KINDS:
            spec = getattr(config, kind)
            mask = np.zeros((groups, 2), dtype=bool)
            columns = {"both": [0, 1], "ultrasonic": [0], "infrared": [1]}[spec.sensors]
            for g in spec.groups:
                if g <= groups:
                    mask[g - 1, columns] = True
            self._targets[kind] = mask
        self._targets["group_loss"] = np.isin(np.arange(1, groups + 1), config.group_loss.groups)
        self._targets["compass"] = np.ones((), dtype=bool)
        self.step = np.zeros(count, dtype=np.int64)
        self._remaining = {kind: np.zeros((count,) + self._targets[kind].shape, dtype=np.int64) for kind in FAULT_KINDS}
        self._was_active = {kind: np.zeros((count,) + self._targets[kind].shape, dtype=bool) for kind in FAULT_KINDS}
        self._stuck_value = np.zeros((count, groups, 2))
        self._drift_steps = np.zeros((count, groups, 2))

    def reset(self, index=None) -> None:
        """Start an episode of each robot in `index`: control step 0, nothing active."""
        index = slots(index, self.count)
        self.step[index] = 0
        for kind in FAULT_KINDS:
            self._remaining[kind][index] = 0
            self._was_active[kind][index] = False
        self._stuck_value[index] = 0.0
        self._drift_steps[index] = 0.0

    def _activity(self, kind: str, index: np.ndarray, rngs: Sequence[np.random.Generator]) -> np.ndarray:
        """Which targets of `kind` are faulty this step for each robot (and advance its timers)."""
        spec = getattr(self.config, kind)
        targets = self._targets[kind]
        if spec.start_step is not None:
            step = self.step[index].reshape((-1,) + (1,) * targets.ndim)
            on = (step >= spec.start_step) & ((spec.duration_steps == 0) | (step < spec.start_step + spec.duration_steps))
            return on & targets
        remaining = self._remaining[kind][index]
        if spec.probability > 0.0:
            draws = np.array([rng.random(targets.shape) for rng in rngs]).reshape(remaining.shape)
            starts = (remaining == 0) & targets & (draws < spec.probability)
            remaining = np.where(starts, spec.duration_steps or _FOREVER, remaining)
        active = remaining > 0
        self._remaining[kind][index] = np.maximum(remaining - 1, 0)
        return active

    def apply(self, readings: np.ndarray, valid: np.ndarray, rngs: Sequence[np.random.Generator], index=None) -> FaultReport:
        """Inject this step's faults into `readings` [cm] and `valid`, both (M, groups, 2, k), in place; count
        the step of each robot in `index`."""
        cfg = self.config
        index = slots(index, len(readings))
        count = len(index)
        if not self.enabled:
            self.step[index] += 1
            # Fresh masks every step (`info` must never share objects between steps): views of one new block.
            idle = dict(zip(RANGE_FAULT_KINDS, np.zeros((len(RANGE_FAULT_KINDS), count, self.groups, 2), dtype=bool)))
            idle["group_loss"] = np.zeros((count, self.groups), dtype=bool)
            idle["compass"] = np.zeros(count, dtype=bool)
            return FaultReport(idle, np.zeros(count))
        active = {kind: self._activity(kind, index, rngs) if getattr(cfg, kind).enabled
                  else np.zeros((count,) + self._targets[kind].shape, dtype=bool) for kind in FAULT_KINDS}
        began = {kind: active[kind] & ~self._was_active[kind][index] for kind in FAULT_KINDS}
        for kind in FAULT_KINDS:
            self._was_active[kind][index] = active[kind]

        stuck = active["stuck"]
        if stuck.any():
            fresh = began["stuck"]
            value = self._stuck_value[index]
            value = np.where(fresh, readings[..., 0] if cfg.stuck.value_cm is None else cfg.stuck.value_cm, value)
            self._stuck_value[index] = value
            readings[stuck] = value[stuck][:, None]
            valid[stuck] = valid_readings(value[..., None], self.windows)[stuck]
        spike = active["spike"]
        for j in np.flatnonzero(spike.any(axis=(1, 2))):
            uniform = rngs[j].random((2,) + readings.shape[1:])
            hit = spike[j][:, :, None] & (uniform[0] < cfg.spike.sample_probability)
            readings[j][hit] = (self._low + (self._high - self._low) * uniform[1])[hit]
            valid[j][hit] = True
        drift = active["drift"]
        drift_steps = self._drift_steps[index] = np.where(drift, self._drift_steps[index] + 1.0, 0.0)
        drifting = drift.any(axis=(1, 2))
        if drifting.any():
            shifted = valid & drift[..., None]
            readings += np.where(shifted, (cfg.drift.rate_cm_per_step * drift_steps)[..., None], 0.0)
            valid[drifting] &= valid_readings(readings[drifting], self.windows)
        lost = active["dropout"] | active["group_loss"][..., None]
        if lost.any():
            readings[lost] = NO_ANSWER_CM
            valid[lost] = False
        self.step[index] += 1
        compass_offset = np.where(active["compass"], math.radians(cfg.compass.offset_deg), 0.0)
        return FaultReport(active, compass_offset)
