"""Sensor logs: the raw readings a robot records at each control step, as CSV, for `ugv-replay`.

One format serves the real robot and the simulator. `SensorLogRecorder` wraps a `UGVAvoid-v0` env and writes
one log per episode; `read_sensor_log` parses a log and reports every malformed row by its line number.

## Format (version 1)

UTF-8 CSV. Lines starting with `#` are comments; the recorder writes `# ugv-avoid sensor log v1` and
`# env_config: {...}` (the env config as JSON, which `ugv-replay` uses unless given another). Blank lines
are ignored. Then one header line naming the columns (any order; unknown names are an error), then **one
row per sample**: the robot takes k samples of every sensor while it stands still (the paper's multiple
sampling), and a control step is the k consecutive rows that share a `step`.

| column | unit | needed | meaning |
|---|---|---|---|
| `time_s` | s | yes | time of the row (the simulator samples at one instant: the k rows of a step share it) |
| `step` | - | no | control step number, an integer that never decreases; rows with the same value are one step. Without the column every row is a step of its own (k = 1) |
| `us_d1_cm` .. `us_d5_cm` | cm | yes | ultrasonic reading of groups d1 (left, -90 deg), d2 (-45), d3 (front), d4 (+45), d5 (right, +90); a timeout reads the maximum range (400) |
| `ir_d1_cm` .. `ir_d5_cm` | cm | yes | infrared reading of the same groups |
| `compass_deg` | deg | yes | heading as the compass reads it, counter-clockwise from the field's +x axis (a magnetometer's clockwise-from-north heading h is 90 - h when +x points east) |
| `goal_bearing_deg` | deg | no | bearing of the goal relative to the heading, negative = left, as the controller saw it. **Simulator-only in point-goal mode**: it needs the true position. Without it, `ugv-replay` holds a compass heading (`--goal-heading`), the paper's real-robot run |
| `us_d1_valid` .. `ir_d5_valid` | 0/1 | no (all or none) | the driver's validity flag of each reading. Without them validity follows the sensor models' windows: ultrasonic `min_range_cm <= r < max_range_cm`, infrared `min_range_cm <= r <= max_range_cm` |
| `tg_deg` | deg | no | the deflection the robot commanded after this step's readings (empty on the last step) |

A range cell that is empty, `nan` or negative is a sample the driver did not deliver (a dropout): it is
data, not a malformed row. Of a step's rows, the last one's time, compass, goal bearing and command count
(the values when the decision was taken). The recorder writes the columns in the order above, numbers in
Python's shortest exact form, so a replay sees bit for bit what the simulator's fusion saw.
"""

from __future__ import annotations

import csv
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import gymnasium as gym
import numpy as np

from ugv_common.config import check_choice, suggest, to_dict
from ugv_gym.sensors import SensorConfig
from ugv_gym.validity import Windows, valid_readings

LOG_FORMAT = "ugv-avoid sensor log v1"
GROUPS = ("d1", "d2", "d3", "d4", "d5")
SENSOR_PREFIXES = ("us", "ir")  # column order of (group, sensor) everywhere: ultrasonic, infrared
RANGE_COLUMNS = tuple(f"{sensor}_{group}_cm" for sensor in SENSOR_PREFIXES for group in GROUPS)
VALID_COLUMNS = tuple(f"{sensor}_{group}_valid" for sensor in SENSOR_PREFIXES for group in GROUPS)
REQUIRED_COLUMNS = ("time_s", *RANGE_COLUMNS, "compass_deg")
#: Every column, in the documented order (the recorder writes all of them).
COLUMNS = ("time_s", "step", *RANGE_COLUMNS, "compass_deg", "goal_bearing_deg", *VALID_COLUMNS, "tg_deg")
ON_MALFORMED = ("reject", "skip")
_ENV_CONFIG_PREFIX = "# env_config:"


class SensorLogError(ValueError):
    """A log that cannot be used: unreadable, a bad header, or (with on_malformed="reject") malformed rows."""


@dataclass
class LogStep:
    """One control step of a log.

    Attributes:
        step: the `step` column's value (without it, the row's position among the data rows, from 0).
        first_line, last_line: the file lines of its rows (1-based).
        time_s: the last row's time [s].
        readings_cm: 5 groups x 2 sensors (ultrasonic, infrared) x k samples [cm]; NaN or negative = no answer.
        valid: the same shape, the driver's flags; None when the log has no validity columns.
        compass_deg: the last row's compass heading [deg, counter-clockwise from +x].
        goal_bearing_deg: the last row's goal bearing [deg], None without the column.
        tg_deg: the last row's logged command [deg], None when absent or empty.
    """

    step: int
    first_line: int
    last_line: int
    time_s: float
    readings_cm: list[list[list[float]]]
    valid: list[list[list[bool]]] | None
    compass_deg: float
    goal_bearing_deg: float | None
    tg_deg: float | None

    @property
    def samples(self) -> int:
        """k, the samples per sensor of this step."""
        return len(self.readings_cm[0][0])


@dataclass(frozen=True)
class MalformedRow:
    """A data row that was not used: its line number and why."""

    line: int
    reason: str

    def __str__(self) -> str:
        return f"line {self.line}: {self.reason}"


@dataclass
class SensorLog:
    """A parsed log: its steps, the rows skipped, and the env config it was recorded with (if any)."""

    path: Path
    columns: tuple[str, ...]
    steps: list[LogStep]
    malformed: list[MalformedRow]
    env_config: dict[str, Any] | None
    data_rows: int

    @property
    def has_goal_bearing(self) -> bool:
        return "goal_bearing_deg" in self.columns

    @property
    def has_validity(self) -> bool:
        return VALID_COLUMNS[0] in self.columns


# ------------------------------------------------------------------------------------------ reading
def _finite(text: str, column: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{column}: expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"{column}: expected a finite number, got {text!r}")
    return value


def _reading(text: str, column: str) -> float:
    if not text:
        return math.nan  # an empty cell: the driver delivered nothing
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{column}: expected a reading in cm (empty or nan for no answer), got {text!r}") from None
    if math.isinf(value):
        raise ValueError(f"{column}: expected a finite reading in cm (empty or nan for no answer), got {text!r}")
    return value


def _check_header(fields: list[str], where: str) -> tuple[str, ...]:
    header = tuple(field.strip() for field in fields)
    for name in header:
        if name not in COLUMNS:
            raise SensorLogError(f"{where}: unknown column {name!r}{suggest(name, COLUMNS)}; columns: {', '.join(COLUMNS)}")
    repeated = sorted({name for name in header if header.count(name) > 1})
    if repeated:
        raise SensorLogError(f"{where}: column {repeated[0]!r} appears twice")
    missing = [name for name in REQUIRED_COLUMNS if name not in header]
    if missing:
        raise SensorLogError(f"{where}: missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)} "
                             f"(needed: {', '.join(REQUIRED_COLUMNS)})")
    present = [name for name in VALID_COLUMNS if name in header]
    if present and len(present) != len(VALID_COLUMNS):
        absent = [name for name in VALID_COLUMNS if name not in header]
        raise SensorLogError(f"{where}: validity columns must be all present or all absent; missing {', '.join(absent)}")
    return header


def _parse_row(values: dict[str, str], header: tuple[str, ...]) -> dict[str, Any]:
    """One data row's cells -> typed values, or a ValueError saying what is wrong."""
    row: dict[str, Any] = {"time_s": _finite(values["time_s"], "time_s")}
    if "step" in header:
        text = values["step"]
        if not text.isdigit():
            raise ValueError(f"step: expected a non-negative integer, got {text!r}")
        row["step"] = int(text)
    row["readings"] = [[_reading(values[f"{sensor}_{group}_cm"], f"{sensor}_{group}_cm") for sensor in SENSOR_PREFIXES]
                       for group in GROUPS]
    row["compass_deg"] = _finite(values["compass_deg"], "compass_deg")
    if "goal_bearing_deg" in header:
        row["goal_bearing_deg"] = _finite(values["goal_bearing_deg"], "goal_bearing_deg")
    if VALID_COLUMNS[0] in header:
        flags = []
        for group in GROUPS:
            pair = []
            for sensor in SENSOR_PREFIXES:
                column = f"{sensor}_{group}_valid"
                if values[column] not in ("0", "1"):
                    raise ValueError(f"{column}: expected 0 or 1, got {values[column]!r}")
                pair.append(values[column] == "1")
            flags.append(pair)
        row["valid"] = flags
    if "tg_deg" in header:
        row["tg_deg"] = _finite(values["tg_deg"], "tg_deg") if values["tg_deg"] else None
    return row


def read_sensor_log(path: str | os.PathLike, on_malformed: str = "reject") -> SensorLog:
    """Read and check a sensor log (format in the module docstring).

    Args:
        path: the CSV file.
        on_malformed: "reject" (any malformed data row is an error) or "skip" (malformed rows are left out
            and listed in `SensorLog.malformed`; nothing is dropped without being listed).

    Returns:
        The log's control steps in file order.

    Raises:
        SensorLogError: the file cannot be read, its header is wrong, it has no usable row, or (reject) a
            row is malformed; the message is one line naming the file and, for a row, its line number.
    """
    check_choice("on_malformed", on_malformed, ON_MALFORMED)
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        reason = error.strerror if isinstance(error, OSError) else "not UTF-8 text"
        raise SensorLogError(f"{path}: cannot read the sensor log ({reason})") from None
    header: tuple[str, ...] | None = None
    env_config = None
    malformed: list[MalformedRow] = []
    rows: list[tuple[int, dict[str, Any]]] = []
    data_rows = 0
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            if header is None and stripped.startswith(_ENV_CONFIG_PREFIX):
                try:
                    env_config = json.loads(stripped[len(_ENV_CONFIG_PREFIX):])
                except json.JSONDecodeError as error:
                    raise SensorLogError(f"{path}:{number}: env_config is not valid JSON ({error.msg})") from None
            continue
        fields = next(csv.reader([line]))
        if header is None:
            header = _check_header(fields, f"{path}:{number}")
            continue
        data_rows += 1
        if len(fields) != len(header):
            malformed.append(MalformedRow(number, f"expected {len(header)} fields as in the header, got {len(fields)}"))
            continue
        try:
            row = _parse_row({name: field.strip() for name, field in zip(header, fields)}, header)
        except ValueError as error:
            malformed.append(MalformedRow(number, str(error)))
            continue
        if "step" in row and rows and row["step"] < rows[-1][1]["step"]:
            malformed.append(MalformedRow(number, f"step {row['step']} after step {rows[-1][1]['step']} (line "
                                                  f"{rows[-1][0]}): steps must not decrease"))
            continue
        rows.append((number, row))
    if header is None:
        raise SensorLogError(f"{path}: no header line (expected the columns {', '.join(REQUIRED_COLUMNS)} at least)")
    if malformed and on_malformed == "reject":
        first = malformed[0]
        more = f" (and {len(malformed) - 1} more malformed row{'s' if len(malformed) > 2 else ''})" if len(malformed) > 1 else ""
        raise SensorLogError(f"{path}:{first.line}: {first.reason}{more}; --on-malformed skip leaves them out")
    if not rows:
        raise SensorLogError(f"{path}: no usable data row" + (f" ({len(malformed)} malformed)" if malformed else ""))
    return SensorLog(path, header, _group_steps(rows, "step" in header), malformed, env_config, data_rows)


def _group_steps(rows: list[tuple[int, dict[str, Any]]], has_step: bool) -> list[LogStep]:
    """Consecutive rows with the same step -> one LogStep (each row alone without a step column)."""
    groups: list[list[tuple[int, dict[str, Any]]]] = []
    for number, row in rows:
        if has_step and groups and groups[-1][-1][1]["step"] == row["step"]:
            groups[-1].append((number, row))
        else:
            groups.append([(number, row)])
    steps = []
    for position, group in enumerate(groups):
        last = group[-1][1]
        readings = [[[row["readings"][g][s] for _, row in group] for s in range(2)] for g in range(len(GROUPS))]
        valid = None
        if "valid" in last:
            valid = [[[row["valid"][g][s] for _, row in group] for s in range(2)] for g in range(len(GROUPS))]
        steps.append(LogStep(step=last.get("step", position), first_line=group[0][0], last_line=group[-1][0],
                             time_s=last["time_s"], readings_cm=readings, valid=valid, compass_deg=last["compass_deg"],
                             goal_bearing_deg=last.get("goal_bearing_deg"), tg_deg=last.get("tg_deg")))
    return steps


def derive_validity(readings_cm: np.ndarray, sensors: SensorConfig) -> np.ndarray:
    """The validity flags of readings by the sensor models' windows, for logs without validity columns.

    The simulated drivers' rule (`ugv_gym.validity`): an ultrasonic reading is valid in
    `[min_range_cm, max_range_cm)` (a timeout reads `max_range_cm`), an infrared one in
    `[min_range_cm, max_range_cm]`; a sample not delivered (NaN, negative) never is. Equal to the simulator's
    flags without faults; a stuck ultrasonic repeating its timeout is flagged valid by the fault injector,
    which only recorded validity columns reproduce.

    Args:
        readings_cm: (groups, 2 sensors (ultrasonic, infrared), k) [cm].
        sensors: the sensor models (their windows).

    Returns:
        The flags, the same shape (bool).
    """
    return valid_readings(np.asarray(readings_cm, dtype=float), Windows.of(sensors))


# ------------------------------------------------------------------------------------------ recording
class SensorLogRecorder(gym.Wrapper):
    """Record each episode of a `UGVAvoid-v0` env (realistic sensors) as a sensor log in `directory`.

    Episode n (counting resets from 0) goes to `directory/<prefix>_<n:04d>.csv`, written as it runs (the
    rows of a step when the command that follows it is known, the last step at the episode's end). Every
    column of the format is written: the raw readings and the driver's validity flags of all k samples,
    the compass reading, the goal bearing the controller saw (simulator-only in point-goal mode), the
    command, and the env config as a comment, so that `ugv-replay` reproduces the simulator's fused
    observations and commands bit for bit.

    Args:
        env: the env (any wrapper stack over `UGVAvoid-v0` whose info is the env's).
        directory: where the logs go (created).
        prefix: file name prefix.

    Attributes:
        paths: the logs written so far, in order.
    """

    def __init__(self, env: gym.Env, directory: str | os.PathLike, prefix: str = "episode"):
        super().__init__(env)
        self.directory = Path(directory)
        self.prefix = prefix
        self.paths: list[Path] = []
        self._file: TextIO | None = None
        self._writer = None
        self._pending: list[list[str]] = []
        self._episodes = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        self._finish()
        observation, info = self.env.reset(seed=seed, options=options)
        if "range_readings_cm" not in info:
            raise ValueError("SensorLogRecorder needs sensors='realistic': ideal sensors have no raw readings to log")
        self.directory.mkdir(parents=True, exist_ok=True)
        path = self.directory / f"{self.prefix}_{self._episodes:04d}.csv"
        self._episodes += 1
        self.paths.append(path)
        self._file = path.open("w", newline="", encoding="utf-8")
        config = json.dumps(to_dict(self.env.unwrapped.config), separators=(",", ":"))
        self._file.write(f"# {LOG_FORMAT}\n{_ENV_CONFIG_PREFIX} {config}\n"
                         "# one row per sample; distances in cm, angles in deg; goal_bearing_deg is simulator-only in "
                         "point-goal mode (format: ugv_gym/sensor_log.py)\n")
        self._writer = csv.writer(self._file, lineterminator="\n")
        self._writer.writerow(COLUMNS)
        self._step = 0
        self._pending = self._rows(observation, info)
        return observation, info

    def step(self, action):
        observation, reward, terminated, truncated, info = self.env.step(action)
        if self._writer is not None:
            command = repr(float(info["deflection_deg"]))
            self._writer.writerows([row[:-1] + [command] for row in self._pending])
            self._step += 1
            self._pending = self._rows(observation, info)
            if terminated or truncated:
                self._finish()
        return observation, reward, terminated, truncated, info

    def close(self):
        self._finish()
        return super().close()

    def _rows(self, observation, info) -> list[list[str]]:
        """The k rows of one observation, command cell empty (filled in when the next step tells it)."""
        readings = np.asarray(info["range_readings_cm"], dtype=float)  # (5, 2, k)
        valid = np.asarray(info["range_valid"], dtype=bool)
        common = [repr(float(info["time_s"])), str(self._step)]
        rows = []
        for sample in range(readings.shape[2]):
            ranges = [repr(float(readings[g, s, sample])) for s in range(2) for g in range(len(GROUPS))]
            flags = ["1" if valid[g, s, sample] else "0" for s in range(2) for g in range(len(GROUPS))]
            rows.append(common + ranges + [repr(float(info["compass_heading_deg"])), repr(float(observation[5]))]
                        + flags + [""])
        return rows

    def _finish(self) -> None:
        """Write the last step (no command follows it) and close the episode's file."""
        if self._file is None:
            return
        self._writer.writerows(self._pending)
        self._pending = []
        self._file.close()
        self._file = self._writer = None
