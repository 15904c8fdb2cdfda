"""ugv-replay: run a recorded sensor log through the same fusion and controller as the simulator.

    ugv-replay LOG --controller SPEC --out DIR [--config PRESET|YAML] [--set key=value ...]
               [--goal-heading DEG] [--on-malformed reject|skip] [--no-plot]

The log holds raw readings (format: `ugv_gym.sensor_log`, one row per sample). For each control step the
replay fuses the k samples of every sensor pair with the env's fusion (`fusion` and `adaptive_fusion` of the
env config, the fusion state carried from step to step as in an episode), builds the observation the env
would (d1..d5 clipped to 0..100 cm, then the goal bearing), asks the controller for its command (its
recurrent state carried too) and turns it into the deflection exactly as `UGVAvoidEnv.step` does. A log
recorded with `ugv_gym.sensor_log.SensorLogRecorder` therefore replays to the simulator's commands bit for
bit.

A controller on the obstacle memory (`observation="memory"`: the shipped `fnn`, a GridFNN, or a PPO model
trained on it) sees d1..d5 as the env builds them there (`ugv_gym.observation.Observer`): the fused readings
joined with the hits of the recent steps, carried along by odometry. The odometry is the env's: the robot
advances along the compass heading (`compass_deg`, required) by the step length, which is the log's
`advance_m` column where it has one, else the env config's `step_length_m` (a config whose step length
varies, `step_length_action`, needs the column: without it the replay stops with one line naming the log
and the column). The memory starts empty at the log's first step, and every control step of the log is
one step of it. The env takes the heading in radians and the log holds it wrapped in degrees, so such a
replay matches the simulator's commands to rounding (1e-9 deg), not bit for bit.

The env config (sensor models, fusion settings, `max_turn_deg`) is the one the log names in its
`# env_config:` comment, else `default`; `--config` (alias `--env-config`) replaces it and `--set` changes
its keys. The goal bearing is the log's
`goal_bearing_deg` column; `--goal-heading DEG` (or a heading-mode env config) instead derives it from the
compass, as the paper's real robot held a heading of 90 deg.

Outputs in DIR:

- `replay.csv`, one row per control step: `step`, `time_s` [s], `first_line`, `last_line` (its rows in the
  log), `samples` (k); `fused_d1_cm` .. `fused_d5_cm` (fused distance before the clip to 0..100) and
  `variance_d1_cm2` ..; `weight_us_d1` .. `weight_us_d5`, `weight_ir_d1` .. (each sensor's weight; a group's
  two sum to 1, or 0 without a reading); `valid_us_d1` .. `valid_ir_d5` (valid samples of k); `gated_d1` ..,
  `no_reading_d1` .. (0/1, see `ugv_gym.fusion`); `observed_d1_cm` .. `observed_d5_cm` (d1..d5 as the
  controller saw them: clipped to 0..100, and with a memory controller the nearest obstacle per sector);
  `theta_deg` (the observation's goal bearing); `tg_deg` (the controller's deflection, negative = left);
  `logged_tg_deg` (the log's command, empty if none).
- `replay.png`: the distances the controller saw, ultrasonic weights and the deflection against time
  (unless `--no-plot`).
- `summary.json`: the log, controller, env config, the observation (and for the memory, where its odometry's
  step length came from), counts, the malformed rows skipped (line and reason) and, where the log has
  commands, the largest difference from them.
- `malformed.csv` (`line,reason`), when rows were skipped. Every skipped row is also printed.

Exit status (`ugv_avoid.launch`): 0 done; 1 an output could not be written; 2, with one line, a bad argument,
a bad file, missing columns, or (with the default `--on-malformed reject`) a malformed row, and then nothing
of the replay is left in DIR; 130 interrupted.
"""

from __future__ import annotations

import csv
import io
import json
import math
import sys
from collections.abc import Iterator
from contextlib import ExitStack
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from ugv_avoid.cli import OneLineParser, UsageError, add_config_arguments, load_env_settings, run_cli
from ugv_avoid.controllers import NAMES, make_controller, parse_spec
from ugv_avoid.evaluation import check_action_scale, observation_of
from ugv_avoid.io import atomic_path, write_bytes, write_json
from ugv_common.config import ConfigError
from ugv_gym.env_config import EnvConfig
from ugv_gym.kinematics import action_to_deflection_deg, relative_bearing_deg
from ugv_gym.observation import Observer
from ugv_gym.sensor_log import GROUPS, ON_MALFORMED, SENSOR_PREFIXES, SensorLog, derive_validity, read_sensor_log
from ugv_gym.sensing import make_fusion

PROG = "ugv-replay"
PLOT_MAX_STEPS = 5_000  # replay.png draws at most this many evenly spaced steps of a long log
#: Columns of replay.csv, in order (the module docstring says what each holds).
REPLAY_COLUMNS = (
    "step", "time_s", "first_line", "last_line", "samples",
    *(f"fused_{g}_cm" for g in GROUPS), *(f"variance_{g}_cm2" for g in GROUPS),
    *(f"weight_{s}_{g}" for s in SENSOR_PREFIXES for g in GROUPS),
    *(f"valid_{s}_{g}" for s in SENSOR_PREFIXES for g in GROUPS),
    *(f"gated_{g}" for g in GROUPS), *(f"no_reading_{g}" for g in GROUPS), *(f"observed_{g}_cm" for g in GROUPS),
    "theta_deg", "tg_deg", "logged_tg_deg",
)


@dataclass
class ReplayStep:
    """What the replay computed for one control step (arrays over the groups d1..d5)."""

    step: int
    time_s: float
    first_line: int
    last_line: int
    samples: int
    fused_distance_cm: np.ndarray  # (5,) before the clip to the observation range
    fused_variance_cm2: np.ndarray  # (5,)
    weights: np.ndarray  # (5, 2): ultrasonic, infrared
    valid_samples: np.ndarray  # (5, 2) int
    gated: np.ndarray  # (5,) bool
    no_reading: np.ndarray  # (5,) bool
    observation: np.ndarray  # (6,) float32, what the controller saw (d1..d5 [cm], theta [deg])
    deflection_deg: float
    logged_deflection_deg: float | None

    def row(self) -> list[str]:
        # tolist() first: repr of a Python float is its shortest exact form, and far cheaper than per numpy element.
        floats = [*self.fused_distance_cm.tolist(), *self.fused_variance_cm2.tolist(),
                  *self.weights.T.ravel().tolist()]  # weights sensor-major: us d1..d5, then ir d1..d5
        counts = [*self.valid_samples.T.ravel().tolist(), *map(int, self.gated.tolist()), *map(int, self.no_reading.tolist())]
        logged = "" if self.logged_deflection_deg is None else repr(self.logged_deflection_deg)
        return [str(self.step), repr(self.time_s), str(self.first_line), str(self.last_line), str(self.samples),
                *map(repr, floats), *map(str, counts), *map(repr, self.observation.tolist()), repr(self.deflection_deg),
                logged]


def replay_fusion(config: EnvConfig):
    """A fresh fusion of the kind and settings the env builds for `config` (its state starts empty)."""
    if config.sensors != "realistic":
        raise UsageError("the env config has sensors='ideal', which fuse nothing; a log replays through sensors='realistic'")
    return make_fusion(config)


def memory_advance(log: SensorLog, config: EnvConfig, controller, spec: str) -> float | None:
    """The odometry step length [m] for a controller on the obstacle memory: the env config's fixed
    `step_length_m`, or None when the log's `advance_m` column gives it per step; None too for a controller
    on the standard observation (no memory). See the module docstring.

    Raises:
        UsageError: a memory controller, a varying step length and no `advance_m` column.
    """
    if observation_of(controller) != "memory" or log.has_advance:
        return None
    if config.step_length_action:
        raise UsageError(f"{log.path}: no advance_m column: the obstacle memory of --controller {spec} needs the step "
                         "length advanced between control steps, and the env config varies it (step_length_action)")
    return config.step_length_m


def resolve_goal_heading(log: SensorLog, config: EnvConfig, goal_heading_deg: float | None) -> float | None:
    """The compass heading to hold [deg], or None to use the log's goal bearing.

    A given heading wins; else the log's `goal_bearing_deg`; else a heading-mode env config's heading.

    Raises:
        UsageError: none of them.
    """
    if goal_heading_deg is not None or log.has_goal_bearing:
        return goal_heading_deg
    if config.goal_mode == "heading":
        return config.goal_heading_deg
    raise UsageError(f"{log.path} has no goal_bearing_deg column: pass --goal-heading DEG (the compass heading to "
                     "hold, counter-clockwise from +x)")


def replay(log: SensorLog, controller, config: EnvConfig, goal_heading_deg: float | None = None,
           on_skip=None, spec: str = "the controller") -> Iterator[ReplayStep]:
    """Fuse every step of `log` and run `controller` on it, as one episode of the simulator would; the steps
    come one by one as the log is read (flat memory).

    Args:
        log: the parsed log.
        controller: anything with the common `predict()`; its recurrent state is carried across the steps.
            One on the obstacle memory (`ugv_avoid.evaluation.observation_of`) sees the memory's d1..d5.
        config: the env config (sensor models, fusion, `max_turn_deg`, the memory's settings and step length).
        goal_heading_deg: hold this compass heading [deg, counter-clockwise from +x] instead of the log's
            goal bearing (see `resolve_goal_heading`).
        on_skip: called with each malformed row the log leaves out (see `SensorLog.steps`).
        spec: how the controller was named, for errors.

    Raises:
        UsageError: no goal bearing in the log and no goal heading; a memory controller whose odometry the
            log and config cannot give (`memory_advance`).
        SensorLogError: (reject) a malformed row.
    """
    goal_heading_deg = resolve_goal_heading(log, config, goal_heading_deg)
    fusion = replay_fusion(config)
    step_length_m = memory_advance(log, config, controller, spec)
    # The env's observer, with the memory where the controller reads it (the env config may say "standard":
    # a log recorded under another controller).
    observer = Observer(replace(config, observation=observation_of(controller)))
    origin = np.zeros((1, 2))  # odometry starts at the origin: the memory uses only relative positions
    state, episode_start = None, True
    for step in log.steps(on_skip):
        readings = np.array(step.readings_cm, dtype=float)
        valid = np.array(step.valid, dtype=bool) if step.valid is not None else derive_validity(readings, config.sensor_models)
        fused = fusion.fuse(readings[None], valid[None])
        if goal_heading_deg is not None:
            bearing = relative_bearing_deg(math.radians(step.compass_deg), math.radians(goal_heading_deg))
        else:
            bearing = step.goal_bearing_deg
        # The observation exactly as UGVAvoidEnv._observe builds it.
        advance_m = 0.0 if episode_start else (step_length_m if step_length_m is not None else step.advance_m)
        if observer.memory is not None and advance_m is None:
            raise UsageError(f"{log.path}:{step.last_line}: advance_m is empty; the obstacle memory needs the step "
                             "length advanced since the previous step")
        observation = observer.observe(np.zeros(1, dtype=np.int64), fused.distance_cm, fused.no_reading,
                                       np.array([math.radians(step.compass_deg)]), np.array([bearing]), origin,
                                       np.array([advance_m or 0.0]), np.array([episode_start]))[0]
        action, state = controller.predict(observation, state=state, episode_start=np.array([episode_start]),
                                           deterministic=True)
        episode_start = False
        # The deflection as UGVAvoidEnv.step makes it.
        deflection_deg = action_to_deflection_deg(np.asarray(action, dtype=np.float64).reshape(-1)[0], config.max_turn_deg)
        yield ReplayStep(
            step=step.step, time_s=step.time_s, first_line=step.first_line, last_line=step.last_line,
            samples=step.samples, fused_distance_cm=fused.distance_cm[0], fused_variance_cm2=fused.variance_cm2[0],
            weights=fused.weights[0], valid_samples=valid.sum(axis=2), gated=fused.gated[0],
            no_reading=fused.no_reading[0], observation=observation, deflection_deg=deflection_deg,
            logged_deflection_deg=step.tg_deg)


class PlotSamples:
    """At most `limit` evenly spaced steps of a replay, for the figure: every step while they fit, then every
    second one, every fourth, ... (the stride doubles whenever the buffer fills), so memory stays flat."""

    def __init__(self, limit: int = PLOT_MAX_STEPS):
        self.limit, self.stride, self.seen, self.steps = limit, 1, 0, []

    def add(self, step: ReplayStep) -> None:
        if self.seen % self.stride == 0:
            self.steps.append(step)
            if len(self.steps) >= self.limit:
                self.steps, self.stride = self.steps[::2], self.stride * 2
        self.seen += 1


def replay_figure(steps: list[ReplayStep], title: str) -> bytes:
    """replay.png: d1..d5 as the controller saw them (clipped; the memory's with a memory controller),
    ultrasonic weights, deflection."""
    from matplotlib.figure import Figure

    time = np.array([s.time_s for s in steps])
    figure = Figure(figsize=(9.0, 7.5), dpi=110, layout="constrained")
    distance_axes, weight_axes, command_axes = figure.subplots(3, 1, sharex=True)
    observations = np.array([s.observation[:5] for s in steps])
    weights = np.array([s.weights[:, 0] for s in steps])
    no_reading = np.array([s.no_reading for s in steps])
    for g, name in enumerate(GROUPS):
        distance_axes.plot(time, observations[:, g], label=name, linewidth=1.2)
        line, = weight_axes.plot(time, weights[:, g], label=name, linewidth=1.0)
        missing = no_reading[:, g]
        if missing.any():
            weight_axes.plot(time[missing], np.full(missing.sum(), -0.08 - 0.03 * g), "|", color=line.get_color(),
                             markersize=6)
    distance_axes.set_ylabel("d1..d5 seen [cm]")
    distance_axes.set_ylim(-3, 103)
    distance_axes.legend(loc="upper right", ncols=5, fontsize="small")
    distance_axes.set_title(title, fontsize="medium")
    weight_axes.set_ylabel("ultrasonic weight")
    weight_axes.set_ylim(-0.25, 1.05)
    weight_axes.text(0.01, 0.02, "ticks below 0: no reading", transform=weight_axes.transAxes, fontsize="x-small")
    command_axes.plot(time, [s.deflection_deg for s in steps], label="replayed TG", color="tab:blue", linewidth=1.2)
    logged = [(t, s.logged_deflection_deg) for t, s in zip(time, steps) if s.logged_deflection_deg is not None]
    if logged:
        command_axes.plot(*zip(*logged), label="logged TG", color="tab:orange", linestyle="--", linewidth=1.0)
    command_axes.axhline(0.0, color="0.6", linewidth=0.6)
    command_axes.set_ylabel("deflection TG [deg]\n(negative = left)")
    command_axes.set_xlabel("time [s]")
    command_axes.legend(loc="upper right", fontsize="small")
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png")
    return buffer.getvalue()


def build_parser() -> OneLineParser:
    parser = OneLineParser(
        prog=PROG,
        description="Replay a recorded sensor log (raw readings, one CSV row per sample) through the simulator's fusion "
                    "and a controller; write the fused distances, weights, validity and the steering command per control "
                    "step (replay.csv), a plot (replay.png) and summary.json. Log format: ugv_gym/sensor_log.py.")
    parser.add_argument("log", metavar="LOG", help="the sensor log (CSV)")
    parser.add_argument("--controller", required=True, metavar="SPEC",
                        help=f"the controller: {', '.join(n for n in NAMES if n != 'expert')}, fnn:PATH (an FNN checkpoint) "
                             "or ppo:PATH; 'expert' needs the true map and pose and cannot replay")
    parser.add_argument("--out", required=True, metavar="DIR", help="output directory (created; its replay files are replaced)")
    add_config_arguments(parser, "the env config (sensor models, fusion settings, max_turn_deg)", None,
                         "adaptive_fusion.gate_sigma=4", aliases=("--env-config",),
                         default_help="the config recorded in the log's '# env_config:' line, else 'default'")
    parser.add_argument("--goal-heading", type=float, default=None, metavar="DEG",
                        help="hold this compass heading [deg, counter-clockwise from +x] instead of the log's "
                             "goal_bearing_deg (the paper's real-robot run held 90)")
    parser.add_argument("--on-malformed", choices=ON_MALFORMED, default="reject",
                        help="a malformed row: 'reject' the log (exit 2, naming the line; default) or 'skip' it "
                             "(each one reported on stderr and in malformed.csv / summary.json)")
    parser.add_argument("--no-plot", action="store_true", help="do not draw replay.png")
    return parser


def _env_config(args, log: SensorLog) -> tuple[EnvConfig, str]:
    """The env config and where it came from."""
    if args.config is not None:
        base, source = args.config, args.config
    elif log.env_config is not None:
        base, source = log.env_config, "recorded in the log"
    else:
        base, source = "default", "default"
    try:
        return load_env_settings(base, args.overrides), source
    except ConfigError as error:
        raise UsageError(f"env config ({source}): {error}") from None


def _run(argv: list[str] | None) -> int:
    args = build_parser().parse_args(argv)
    name = parse_spec(args.controller).name
    if name == "expert":
        raise UsageError("--controller expert plans on the true map and pose, which a sensor log does not hold; it "
                         f"cannot replay (choose from {', '.join(n for n in NAMES if n != 'expert')})")
    if args.goal_heading is not None and not math.isfinite(args.goal_heading):
        raise UsageError(f"--goal-heading must be finite, got {args.goal_heading}")
    log = read_sensor_log(args.log, args.on_malformed)
    config, config_source = _env_config(args, log)
    controller = make_controller(args.controller, None)
    if getattr(controller, "observation", "standard") not in ("standard", "memory"):
        needs = "a route over the field to its goal" if controller.observation == "route" else "the goal distance"
        raise UsageError(f"--controller {args.controller} reads the {controller.observation!r} observation ({needs}), "
                         "which replay does not reproduce from a sensor log")
    try:
        check_action_scale(controller, config.max_turn_deg, args.controller)
    except ValueError as error:
        raise UsageError(str(error)) from None
    goal_heading = resolve_goal_heading(log, config, args.goal_heading)
    memory_advance(log, config, controller, args.controller)  # a missing odometry column stops here, before DIR
    out = Path(args.out)
    created = not out.exists()
    try:
        summary = _write_outputs(out, log, controller, config, goal_heading, args, config_source)
    except BaseException:
        if created and out.is_dir() and not any(out.iterdir()):
            out.rmdir()  # a rejected log leaves nothing behind
        raise
    difference = summary["max_abs_difference_from_logged_deg"]
    compared = f"; largest difference from the logged commands {difference:.3g} deg" if difference is not None else ""
    skipped = f"; {log.malformed_count} malformed rows skipped" if log.malformed_count else ""
    print(f"{PROG}: {summary['control_steps']} control steps from {log.data_rows} rows{skipped}{compared}; wrote {out}")
    return 0


def _write_outputs(out: Path, log: SensorLog, controller, config: EnvConfig, goal_heading: float | None, args,
                   config_source: str) -> dict[str, Any]:
    """Stream the replay into replay.csv (and malformed.csv), then draw replay.png and write summary.json.
    Every file appears whole or not at all: on an error nothing of this run is left in `out`."""
    plot = PlotSamples()
    steps = 0
    samples = [math.inf, 0]
    logged, largest_difference = 0, None
    with ExitStack() as files:  # closed in reverse: each file is closed, then moved into place
        replay_file = files.enter_context(open(files.enter_context(atomic_path(out / "replay.csv")), "w", newline="",
                                               encoding="utf-8"))
        writer = csv.writer(replay_file, lineterminator="\n")
        writer.writerow(REPLAY_COLUMNS)
        malformed_file = None

        def skipped(row) -> None:
            nonlocal malformed_file
            print(f"{PROG}: skipped {log.path}:{row.line}: {row.reason}", file=sys.stderr)
            if malformed_file is None:
                malformed_file = files.enter_context(open(files.enter_context(atomic_path(out / "malformed.csv")), "w",
                                                          newline="", encoding="utf-8"))
                malformed_file.write("line,reason\n")
            malformed_file.write(f"{row.line},{json.dumps(row.reason)}\n")

        for step in replay(log, controller, config, goal_heading, on_skip=skipped, spec=args.controller):
            writer.writerow(step.row())
            plot.add(step)
            steps += 1
            samples = [min(samples[0], step.samples), max(samples[1], step.samples)]
            if step.logged_deflection_deg is not None:
                logged += 1
                difference = abs(step.deflection_deg - step.logged_deflection_deg)
                largest_difference = difference if largest_difference is None else max(largest_difference, difference)
    if not log.malformed_count:
        (out / "malformed.csv").unlink(missing_ok=True)  # an earlier run's list, not this one's
    if not args.no_plot:
        write_bytes(out / "replay.png", replay_figure(plot.steps, f"{log.path.name} - {args.controller}"))
    summary = {
        "log": str(log.path), "controller": args.controller, "env_config": config_source,
        "goal_bearing": "the log's goal_bearing_deg" if goal_heading is None else f"held compass heading {goal_heading:g} deg",
        "validity": "the log's validity columns" if log.has_validity else "derived from the sensor models' windows",
        "observation": observation_of(controller),
        "memory_odometry": _odometry_source(log, config, controller, args.controller),
        "data_rows": log.data_rows, "control_steps": steps, "samples_per_step": samples,
        "malformed_rows": log.malformed_count,
        "malformed_rows_skipped": [{"line": r.line, "reason": r.reason} for r in log.malformed],
        "logged_commands": logged, "max_abs_difference_from_logged_deg": largest_difference,
        "plotted_steps": f"every {plot.stride}" if plot.stride > 1 else "all",
        "outputs": ["replay.csv"] + ([] if args.no_plot else ["replay.png"]) + (["malformed.csv"] if log.malformed_count else []),
    }
    write_json(out / "summary.json", summary)
    return summary


def _odometry_source(log: SensorLog, config: EnvConfig, controller, spec: str) -> str | None:
    """Where the memory's step length came from (summary.json), None without a memory."""
    if observation_of(controller) != "memory":
        return None
    step_length_m = memory_advance(log, config, controller, spec)
    return "the log's advance_m column" if step_length_m is None else f"the env config's step_length_m {step_length_m:g} m"


def main(argv: list[str] | None = None) -> int:
    """Console entry point `ugv-replay`; returns the exit status (see the module docstring)."""
    return run_cli(PROG, lambda: _run(argv))


if __name__ == "__main__":
    sys.exit(main())
