"""Sensor logs: the raw readings a robot records at each control step, as CSV, for `ugv-replay`.

One format serves the real robot and the simulator. `SensorLogRecorder` wraps a `UGVAvoid-v0` env and writes
one log per episode; `read_sensor_log` opens a log and streams its control steps (a log of any length is
read in flat memory), reporting every malformed row by its line number.

## Format (version 1)

UTF-8 CSV (a byte-order mark is allowed). Lines starting with `#` are comments; the recorder writes `# ugv-avoid sensor log v1` and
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
| `advance_m` | m | no | odometry: the step length the robot advanced since the previous step's readings (0 or empty on the first step). Needed only to replay a controller on the obstacle memory (`observation="memory"`) under an env config whose step length varies (`step_length_action`); otherwise the env config's `step_length_m` is the advance |

A range cell that is empty, `nan` or negative is a sample the driver did not deliver (a dropout): it is
data, not a malformed row, unless its validity flag says 1 (then the row is malformed: the fusion cannot
weigh it). `time_s` never decreases from row to row, nor `step`; a row that goes back is malformed. A
malformed row is reported by its line number: `reject` (default) stops at it, `skip` leaves it out. Of a step's rows, the last one's time, compass, goal bearing, command and advance count
(the values when the decision was taken). The recorder writes the columns in the order above, numbers in
Python's shortest exact form, so a replay sees bit for bit what the simulator's fusion saw.
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import gymnasium as gym
import numpy as np

from ugv_common.config import ConfigError, check_choice, parse_json, shown, suggest, to_dict
from ugv_gym.sensors import SensorConfig
from ugv_gym.validity import Windows, valid_readings

LOG_FORMAT = "ugv-avoid sensor log v1"
GROUPS = ("d1", "d2", "d3", "d4", "d5")
SENSOR_PREFIXES = ("us", "ir")  # column order of (group, sensor) everywhere: ultrasonic, infrared
RANGE_COLUMNS = tuple(f"{sensor}_{group}_cm" for sensor in SENSOR_PREFIXES for group in GROUPS)
VALID_COLUMNS = tuple(f"{sensor}_{group}_valid" for sensor in SENSOR_PREFIXES for group in GROUPS)
REQUIRED_COLUMNS = ("time_s", *RANGE_COLUMNS, "compass_deg")
#: Every column, in the documented order (the recorder writes all of them).
COLUMNS = ("time_s", "step", *RANGE_COLUMNS, "compass_deg", "goal_bearing_deg", *VALID_COLUMNS, "tg_deg", "advance_m")
ON_MALFORMED = ("reject", "skip")
MAX_LINE_CHARACTERS = 1 << 16  # a longer line is malformed (a row of the format is ~400 characters)
MAX_MALFORMED_KEPT = 1000  # malformed rows kept in SensorLog.malformed; every one is still reported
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
        advance_m: the last row's odometry advance since the previous step [m], None when absent or empty.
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
    advance_m: float | None = None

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
    """A log's header (columns, recorded env config) and a stream of its control steps.

    `read_sensor_log` reads only the lines up to the header; `steps()` then reads the rest as it is
    iterated, one step in memory at a time, so a log of any length replays in flat memory. While it runs,
    `malformed` (the first `MAX_MALFORMED_KEPT` rows left out), `malformed_count` and `data_rows` grow.
    """

    path: Path
    columns: tuple[str, ...]
    env_config: dict[str, Any] | None
    on_malformed: str = "reject"
    header_line: int = 0
    malformed: list[MalformedRow] = field(default_factory=list)
    malformed_count: int = 0
    data_rows: int = 0

    @property
    def has_goal_bearing(self) -> bool:
        return "goal_bearing_deg" in self.columns

    @property
    def has_validity(self) -> bool:
        return VALID_COLUMNS[0] in self.columns

    @property
    def has_advance(self) -> bool:
        return "advance_m" in self.columns

    def steps(self, on_skip: Callable[[MalformedRow], None] | None = None) -> Iterator[LogStep]:
        """The control steps in file order, read as they are asked for.

        Args:
            on_skip: called with each malformed row as it is left out (with on_malformed="skip").

        Raises:
            SensorLogError: (reject) the first malformed row, naming its line; or no usable data row.
        """
        self.malformed, self.malformed_count, self.data_rows = [], 0, 0
        has_step = "step" in self.columns
        parse = _RowParser(self.columns)
        group: list[tuple[int, dict[str, Any]]] = []
        last: tuple[int, dict[str, Any]] | None = None  # the last row used, which the next one must follow
        position = 0
        for number, line in _lines(self.path):
            if number <= self.header_line or line is not None and _is_comment_or_blank(line):
                continue
            self.data_rows += 1
            try:
                if line is None:
                    raise ValueError(f"longer than {MAX_LINE_CHARACTERS:,} characters")
                row = parse(line)
                _check_order(row, last)
            except ValueError as error:
                self._malformed(MalformedRow(number, str(error)), on_skip)
                continue
            if group and not (has_step and group[-1][1]["step"] == row["step"]):
                yield _step(group, position)
                position += 1
                group = []
            group.append((number, row))
            last = (number, row)
        if group:
            yield _step(group, position)
        elif not position:
            counted = f" ({self.malformed_count} malformed)" if self.malformed_count else ""
            raise SensorLogError(f"{self.path}: no usable data row{counted}")

    def _malformed(self, row: MalformedRow, on_skip) -> None:
        if self.on_malformed == "reject":
            raise SensorLogError(f"{self.path}:{row.line}: {row.reason}; --on-malformed skip leaves such rows out")
        self.malformed_count += 1
        if len(self.malformed) < MAX_MALFORMED_KEPT:
            self.malformed.append(row)
        if on_skip is not None:
            on_skip(row)


# ------------------------------------------------------------------------------------------ reading
def _finite(text: str, column: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{column}: expected a number, got {shown(text)}") from None
    if not math.isfinite(value):
        raise ValueError(f"{column}: expected a finite number, got {shown(text)}")
    return value


def _reading(text: str, column: str) -> float:
    if not text:
        return math.nan  # an empty cell: the driver delivered nothing
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{column}: expected a reading in cm (empty or nan for no answer), got {shown(text)}") from None
    if math.isinf(value):
        raise ValueError(f"{column}: expected a finite reading in cm (empty or nan for no answer), got {shown(text)}")
    return value


def _check_header(fields: list[str], where: str) -> tuple[str, ...]:
    header = tuple(field.strip() for field in fields)
    for name in header:
        if name not in COLUMNS:
            raise SensorLogError(f"{where}: unknown column {shown(name)}{suggest(name[:40], COLUMNS)}; columns: {', '.join(COLUMNS)}")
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


class _RowParser:
    """Parses the data rows of one header. Column positions are looked up once, and a row is parsed in a few
    list comprehensions; only a row found wrong is looked at cell by cell, to say which cell and why (a 1M-row
    log parses in seconds)."""

    def __init__(self, header: tuple[str, ...]):
        position = {name: i for i, name in enumerate(header)}
        self.width = len(header)
        self.time = position["time_s"]
        self.step = position.get("step")
        self.compass = position["compass_deg"]
        self.bearing = position.get("goal_bearing_deg")
        self.command = position.get("tg_deg")
        self.advance = position.get("advance_m")
        self.ranges = [position[name] for name in RANGE_COLUMNS]  # sensor-major, as RANGE_COLUMNS
        self.validity = [position[name] for name in VALID_COLUMNS] if VALID_COLUMNS[0] in position else None

    def __call__(self, line: str) -> dict[str, Any]:
        """One data line -> typed values (`readings` and `valid` flat, in RANGE_COLUMNS order), or a ValueError
        saying what is wrong."""
        # The format's cells are plain numbers; csv is needed only for a quoted cell.
        fields = next(csv.reader([line])) if '"' in line else line.rstrip("\r\n").split(",")
        if len(fields) != self.width:
            raise ValueError(f"expected {self.width} fields as in the header, got {len(fields)}")
        if " " in line or "\t" in line:
            fields = [cell.strip() for cell in fields]
        row: dict[str, Any] = {"time_s": _finite(fields[self.time], "time_s")}
        if self.step is not None:
            text = fields[self.step]
            if not text.isdigit() or len(text) > 18:
                raise ValueError(f"step: expected a non-negative integer, got {shown(text)}")
            row["step"] = int(text)
        try:
            readings = [float(fields[i]) if fields[i] else math.nan for i in self.ranges]
        except ValueError:
            readings = [_reading(fields[i], name) for i, name in zip(self.ranges, RANGE_COLUMNS)]  # raises, naming it
        total = sum(readings)
        # Every reading finite and >= 0, the common case, settles the checks below at once.
        plain = math.isfinite(total) and min(readings) >= 0.0
        if not plain and (math.inf in readings or -math.inf in readings):
            readings = [_reading(fields[i], name) for i, name in zip(self.ranges, RANGE_COLUMNS)]  # raises, naming it
        row["readings"] = readings
        row["compass_deg"] = _finite(fields[self.compass], "compass_deg")
        if self.bearing is not None:
            row["goal_bearing_deg"] = _finite(fields[self.bearing], "goal_bearing_deg")
        if self.validity is not None:
            flags = [fields[i] for i in self.validity]
            valid = [flag == "1" for flag in flags]
            if valid.count(True) + flags.count("0") != len(flags):
                column, flag = next((c, f) for c, f in zip(VALID_COLUMNS, flags) if f not in ("0", "1"))
                raise ValueError(f"{column}: expected 0 or 1, got {shown(flag)}")
            if not plain:
                for column, valid_column, reading, flag in zip(RANGE_COLUMNS, VALID_COLUMNS, readings, valid):
                    if flag and not reading >= 0.0:  # NaN or negative: nothing the fusion can weigh
                        raise ValueError(f"{column}: {reading!r} is flagged valid ({valid_column}=1); a reading the "
                                         "driver did not deliver must be flagged 0")
            row["valid"] = valid
        if self.command is not None:
            text = fields[self.command]
            row["tg_deg"] = _finite(text, "tg_deg") if text else None
        if self.advance is not None:
            text = fields[self.advance]
            row["advance_m"] = _finite(text, "advance_m") if text else None
            if text and not row["advance_m"] >= 0.0:
                raise ValueError(f"advance_m: expected a step length >= 0 m, got {shown(text)}")
        return row


def _check_order(row: dict[str, Any], last: tuple[int, dict[str, Any]] | None) -> None:
    """Steps never decrease and time never runs backwards, from one used row to the next."""
    if last is None:
        return
    line, previous = last
    if "step" in row and row["step"] < previous["step"]:
        raise ValueError(f"step {row['step']} after step {previous['step']} (line {line}): steps must not decrease")
    if row["time_s"] < previous["time_s"]:
        raise ValueError(f"time_s {row['time_s']!r} after {previous['time_s']!r} (line {line}): time must not run backwards")


def _is_comment_or_blank(line: str) -> bool:
    stripped = line.strip()
    return not stripped or stripped.startswith("#")


def _lines(path: Path) -> Iterator[tuple[int, str | None]]:
    """(line number, text) of every line, decoded one by one (a byte-order mark is dropped), so a bad byte
    is named by its line; a line longer than `MAX_LINE_CHARACTERS` comes as None and is not kept."""
    try:
        file = open(path, "rb")
    except OSError as error:
        raise SensorLogError(f"{path}: cannot read the sensor log ({error.strerror or error})") from None
    with file:
        number = 0
        while True:
            try:
                raw = file.readline(MAX_LINE_CHARACTERS + 1)
                if len(raw) > MAX_LINE_CHARACTERS and not raw.endswith(b"\n"):
                    while raw and not raw.endswith(b"\n"):  # skip the rest of an overlong line
                        raw = file.readline(MAX_LINE_CHARACTERS)
                    raw = None
            except OSError as error:
                raise SensorLogError(f"{path}:{number + 1}: cannot read the sensor log ({error.strerror or error})") from None
            if raw == b"":
                return
            number += 1
            if raw is None:
                yield number, None
                continue
            try:
                yield number, raw.decode("utf-8-sig" if number == 1 else "utf-8")
            except UnicodeDecodeError:
                raise SensorLogError(f"{path}:{number}: not UTF-8 text") from None


def read_sensor_log(path: str | os.PathLike, on_malformed: str = "reject") -> SensorLog:
    """Open a sensor log (format in the module docstring): read and check its lines up to the header.

    Args:
        path: the CSV file.
        on_malformed: "reject" (a malformed data row is an error when `steps()` meets it) or "skip"
            (malformed rows are left out, each one reported; nothing is dropped without being reported).

    Returns:
        The log; iterate `log.steps()` for its control steps.

    Raises:
        SensorLogError: the file cannot be read, its `# env_config:` line is not a JSON object, or its header
            is missing or wrong; one line naming the file and the line.
    """
    check_choice("on_malformed", on_malformed, ON_MALFORMED)
    path = Path(path)
    env_config = None
    for number, line in _lines(path):
        if line is None:
            raise SensorLogError(f"{path}:{number}: longer than {MAX_LINE_CHARACTERS:,} characters before the header")
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            if stripped.startswith(_ENV_CONFIG_PREFIX):
                env_config = _env_config(stripped[len(_ENV_CONFIG_PREFIX):], f"{path}:{number}")
            continue
        header = _check_header(next(csv.reader([line])), f"{path}:{number}")
        return SensorLog(path, header, env_config, on_malformed, header_line=number)
    raise SensorLogError(f"{path}: no header line (expected the columns {', '.join(REQUIRED_COLUMNS)} at least)")


def _env_config(text: str, where: str) -> dict[str, Any]:
    try:
        config = parse_json(text, f"{where}: env_config")
    except ConfigError as error:
        raise SensorLogError(str(error)) from None
    if not isinstance(config, dict):
        raise SensorLogError(f"{where}: env_config must be a JSON object of env settings, got {shown(config)}")
    return config


def _step(group: list[tuple[int, dict[str, Any]]], position: int) -> LogStep:
    """The rows of one control step -> a LogStep (`position`: its index, the step number without a step column)."""
    last = group[-1][1]
    valid = _by_group([row["valid"] for _, row in group]) if "valid" in last else None
    return LogStep(step=last.get("step", position), first_line=group[0][0], last_line=group[-1][0],
                   time_s=last["time_s"], readings_cm=_by_group([row["readings"] for _, row in group]), valid=valid,
                   compass_deg=last["compass_deg"], goal_bearing_deg=last.get("goal_bearing_deg"), tg_deg=last.get("tg_deg"),
                   advance_m=last.get("advance_m"))


def _by_group(rows: list[list]) -> list[list[list]]:
    """k rows of ten cells, sensor-major as RANGE_COLUMNS -> 5 groups x 2 sensors (ultrasonic, infrared) x k."""
    columns = [list(column) for column in zip(*rows)]  # column s * 5 + g is sensor s of group g
    return [[columns[g], columns[len(GROUPS) + g]] for g in range(len(GROUPS))]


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
    command, the step length advanced (the obstacle memory's odometry), and the env config as a comment, so that `ugv-replay` reproduces the simulator's fused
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
        self._pending = self._rows(observation, info, advance_m=0.0)
        return observation, info

    def step(self, action):
        observation, reward, terminated, truncated, info = self.env.step(action)
        if self._writer is not None:
            command = repr(float(info["deflection_deg"]))
            self._writer.writerows([row[:-2] + [command, row[-1]] for row in self._pending])
            self._step += 1
            self._pending = self._rows(observation, info, advance_m=self.env.unwrapped.last_step_length_m)
            if terminated or truncated:
                self._finish()
        return observation, reward, terminated, truncated, info

    def close(self):
        self._finish()
        return super().close()

    def _rows(self, observation, info, advance_m: float) -> list[list[str]]:
        """The k rows of one observation, command cell empty (filled in when the next step tells it)."""
        readings = np.asarray(info["range_readings_cm"], dtype=float)  # (5, 2, k)
        valid = np.asarray(info["range_valid"], dtype=bool)
        common = [repr(float(info["time_s"])), str(self._step)]
        rows = []
        for sample in range(readings.shape[2]):
            ranges = [repr(float(readings[g, s, sample])) for s in range(2) for g in range(len(GROUPS))]
            flags = ["1" if valid[g, s, sample] else "0" for s in range(2) for g in range(len(GROUPS))]
            rows.append(common + ranges + [repr(float(info["compass_heading_deg"])), repr(float(observation[5]))]
                        + flags + ["", repr(float(advance_m))])
        return rows

    def _finish(self) -> None:
        """Write the last step (no command follows it) and close the episode's file."""
        if self._file is None:
            return
        self._writer.writerows(self._pending)
        self._pending = []
        self._file.close()
        self._file = self._writer = None
