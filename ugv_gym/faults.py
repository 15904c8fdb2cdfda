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
from typing import Any, ClassVar, Mapping

import numpy as np

from ugv_common.config import ConfigError, check_choice, check_range, from_dict, load_yaml
from ugv_common.resources import preset_file, preset_names
from ugv_gym.fusion import NO_ANSWER_CM

FAULT_PRESET_FOLDER = "faults"  # in the shipped configs/
RANGE_FAULT_SENSORS = ("both", "ultrasonic", "infrared")
ALL_GROUPS = (1, 2, 3, 4, 5)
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
            if self.start_step < 0:
                raise ConfigError(f"{p}start_step: must be >= 0 or null, got {self.start_step}")
            if self.probability > 0.0:
                raise ConfigError(f"{p}: give either probability ({self.probability}) or start_step ({self.start_step}), not both")
        if self.duration_steps < 0:
            raise ConfigError(f"{p}duration_steps: must be >= 0 (0: to the end of the episode), got {self.duration_steps}")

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
    """Which faults are active this control step.

    Attributes:
        active: kind -> mask: (groups, 2) bool for dropout, stuck, spike and drift (columns ultrasonic,
            infrared), (groups,) bool for group_loss, bool for compass.
        compass_offset_rad: heading error the compass adds this step [rad].
        injected: whether any range reading was changed this step.
    """

    active: dict[str, Any]
    compass_offset_rad: float = 0.0
    injected: bool = False


# Per sensor type (ultrasonic, infrared), shaped to broadcast like the windows: is the top of the window valid?
_TOP_INCLUSIVE = np.array([[False], [True]])


class FaultInjector:
    """Applies a FaultConfig to the (groups, 2, k) readings of each control step (columns ultrasonic, infrared).

    Args:
        config: the faults.
        groups: number of sensor groups.
        valid_low_cm, valid_high_cm: each sensor type's valid reading window (ultrasonic, infrared) [cm].
    """

    def __init__(self, config: FaultConfig, groups: int, valid_low_cm: tuple[float, float], valid_high_cm: tuple[float, float]):
        self.config = config
        self.enabled = config.enabled
        self.groups = groups
        # Shaped (2, 1) to broadcast over (groups, 2, k) readings.
        self._low = np.asarray(valid_low_cm, dtype=float).reshape(2, 1)
        self._high = np.asarray(valid_high_cm, dtype=float).reshape(2, 1)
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
        self.reset()

    def reset(self) -> None:
        """Start an episode: control step 0, nothing active."""
        self.step = 0
        self._remaining = {kind: np.zeros(self._targets[kind].shape, dtype=np.int64) for kind in FAULT_KINDS}
        self._was_active = {kind: np.zeros(self._targets[kind].shape, dtype=bool) for kind in FAULT_KINDS}
        self._stuck_value = np.zeros((self.groups, 2))
        self._drift_steps = np.zeros((self.groups, 2))

    def _activity(self, kind: str, rng: np.random.Generator) -> np.ndarray:
        """Which targets of `kind` are faulty this step (and advance its timers)."""
        spec = getattr(self.config, kind)
        targets = self._targets[kind]
        if spec.start_step is not None:
            on = self.step >= spec.start_step and (spec.duration_steps == 0 or self.step < spec.start_step + spec.duration_steps)
            return targets.copy() if on else np.zeros(targets.shape, dtype=bool)
        remaining = self._remaining[kind]
        if spec.probability > 0.0:
            starts = (remaining == 0) & targets & (rng.random(targets.shape) < spec.probability)
            remaining = np.where(starts, spec.duration_steps or _FOREVER, remaining)
        active = remaining > 0
        self._remaining[kind] = np.maximum(remaining - 1, 0)
        return active

    def apply(self, readings: np.ndarray, valid: np.ndarray, rng: np.random.Generator) -> FaultReport:
        """Inject this step's faults into `readings` [cm] and `valid`, both (groups, 2, k), in place; count the step."""
        cfg = self.config
        if not self.enabled:
            self.step += 1
            # Fresh masks every step (`info` must never share objects between steps): views of one new block.
            idle = dict(zip(RANGE_FAULT_KINDS, np.zeros((len(RANGE_FAULT_KINDS), self.groups, 2), dtype=bool)))
            idle["group_loss"] = np.zeros(self.groups, dtype=bool)
            idle["compass"] = False
            return FaultReport(idle)
        active = {kind: self._activity(kind, rng) if getattr(cfg, kind).enabled else np.zeros(self._targets[kind].shape, dtype=bool)
                  for kind in FAULT_KINDS}
        began = {kind: active[kind] & ~self._was_active[kind] for kind in FAULT_KINDS}
        self._was_active = active

        stuck = active["stuck"]
        if stuck.any():
            fresh = began["stuck"]
            self._stuck_value = np.where(fresh, readings[:, :, 0] if cfg.stuck.value_cm is None else cfg.stuck.value_cm, self._stuck_value)
            readings[stuck] = self._stuck_value[stuck][:, None]
            valid[stuck] = self._in_window(self._stuck_value[:, :, None])[stuck]
        spike = active["spike"]
        if spike.any():
            uniform = rng.random((2,) + readings.shape)
            hit = spike[:, :, None] & (uniform[0] < cfg.spike.sample_probability)
            readings[hit] = (self._low + (self._high - self._low) * uniform[1])[hit]
            valid[hit] = True
        drift = active["drift"]
        self._drift_steps = np.where(drift, self._drift_steps + 1.0, 0.0)
        if drift.any():
            shifted = valid & drift[:, :, None]
            readings += np.where(shifted, (cfg.drift.rate_cm_per_step * self._drift_steps)[:, :, None], 0.0)
            valid &= self._in_window(readings)
        lost = active["dropout"] | active["group_loss"][:, None]
        if lost.any():
            readings[lost] = NO_ANSWER_CM
            valid[lost] = False
        self.step += 1
        compass_offset = math.radians(cfg.compass.offset_deg) if active["compass"] else 0.0
        active["compass"] = bool(active["compass"])
        injected = bool(stuck.any() or spike.any() or drift.any() or lost.any())
        return FaultReport(active, compass_offset, injected)

    def _in_window(self, values: np.ndarray) -> np.ndarray:
        # The sensors' own validity rules: an ultrasonic reading at its maximum is a timeout (invalid), an
        # infrared reading at its maximum is still inside the datasheet's window.
        below_top = np.where(_TOP_INCLUSIVE, values <= self._high, values < self._high)
        return (values >= self._low) & below_top
