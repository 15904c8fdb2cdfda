"""ugv-replay and the sensor log: a recorded episode replays to the simulator's fused observations and commands
bit for bit (with faults; with the behaviour FNN's memory; with validity derived), and a controller on the
obstacle memory (the shipped fnn-memory) to its observations and commands to rounding, its odometry from the log's
advance_m or the config's step length; malformed rows reported by line number (reject vs skip), and one-line
errors (exit 2) for bad files, columns and controllers."""

import csv
import itertools
import json
import math

import gymnasium as gym
import numpy as np
import pytest

from fnn_torch.behaviour import BehaviourFusionFNN
from ugv_avoid.controllers import make_controller
from ugv_avoid.replay import REPLAY_COLUMNS, build_parser, main, replay
from ugv_gym.env_config import load_env_config
from ugv_gym.sensor_log import COLUMNS, VALID_COLUMNS, SensorLogRecorder, derive_validity, read_sensor_log

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def record(directory, spec: str, seed: int, max_steps: int = 120, **env_options):
    """Run one episode of `spec` under SensorLogRecorder; returns (log path, per-step infos, commands [deg])."""
    env = SensorLogRecorder(gym.make("UGVAvoid-v0", max_episode_steps=max_steps, **env_options), directory)
    controller = make_controller(spec, env)
    observation, info = env.reset(seed=seed)
    infos, commands, state, start, done = [info], [], None, True, False
    while not done:
        action, state = controller.predict(observation, state=state, episode_start=np.array([start]))
        start = False
        observation, _, terminated, truncated, info = env.step(action)
        infos.append(info)
        commands.append(info["deflection_deg"])
        done = terminated or truncated
    env.close()
    return env.paths[-1], infos, commands


@pytest.fixture(scope="module")
def behaviour_checkpoint(tmp_path_factory):
    path = tmp_path_factory.mktemp("fnn") / "model.pt"
    BehaviourFusionFNN().save(path)
    return path


@pytest.fixture(scope="module")
def recorded(tmp_path_factory, behaviour_checkpoint):
    """Episodes on random fields: the behaviour FNN (with its memory) under harsh faults, and fnn-table2 without."""
    directory = tmp_path_factory.mktemp("logs")
    spec = f"fnn:{behaviour_checkpoint}"
    return {
        "behaviour-harsh": (spec, *record(directory / "harsh", spec, seed=11, scenario="random", faults="harsh")),
        "table2-clean": ("fnn-table2", *record(directory / "clean", "fnn-table2", seed=5, scenario="random")),
    }


@pytest.fixture(scope="module")
def memory_episode(tmp_path_factory):
    """The shipped fnn-memory (a GridFNN on observation="memory") on a random field with mild faults."""
    directory = tmp_path_factory.mktemp("memory_logs")
    return record(directory, "fnn-memory", seed=8, max_steps=150, scenario="random", faults="mild", observation="memory")


def read_rows(path):
    with open(path, newline="") as file:
        return list(csv.DictReader(file))


def rewrite(path, target, keep=lambda name: True, edit=None):
    """Copy a log, keeping the columns `keep` accepts, and applying `edit(line_number, fields)` to data rows."""
    lines = path.read_text().splitlines()
    header_index = next(i for i, line in enumerate(lines) if not line.startswith("#"))
    header = lines[header_index].split(",")
    kept = [i for i, name in enumerate(header) if keep(name)]
    out = lines[:header_index] + [",".join(header[i] for i in kept)]
    for number, line in enumerate(lines[header_index + 1:], start=header_index + 2):
        fields = line.split(",")
        if edit is not None:
            fields = edit(number, fields)
        out.append(",".join(fields[i] for i in kept) if len(fields) == len(header) else ",".join(fields))
    target.write_text("\n".join(out) + "\n")
    return target


def run(argv, capsys):
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


# ------------------------------------------------------------------------------------------ round trip
@pytest.mark.parametrize("name", ["behaviour-harsh", "table2-clean"])
def test_recorded_episode_replays_to_the_simulators_commands_bit_for_bit(recorded, name, tmp_path, capsys):
    spec, log, infos, commands = recorded[name]
    code, out, err = run([log, "--controller", spec, "--out", tmp_path], capsys)
    assert code == 0 and err == ""
    assert "control steps" in out
    rows = read_rows(tmp_path / "replay.csv")
    assert list(rows[0]) == list(REPLAY_COLUMNS)
    # One row per observation the simulator made (the last one had no command executed after it).
    assert len(rows) == len(infos) == len(commands) + 1
    assert [float(r["tg_deg"]) for r in rows[:-1]] == commands
    assert [float(r["logged_tg_deg"]) for r in rows[:-1]] == commands and rows[-1]["logged_tg_deg"] == ""
    for row, info in zip(rows, infos):
        assert [float(row[f"fused_d{g}_cm"]) for g in range(1, 6)] == info["fused_distance_cm"].tolist()
        assert [float(row[f"variance_d{g}_cm2"]) for g in range(1, 6)] == info["fused_variance_cm2"].tolist()
        weights = [[float(row[f"weight_{s}_d{g}"]) for s in ("us", "ir")] for g in range(1, 6)]
        assert weights == info["fusion_weights"].tolist()
        assert [int(row[f"valid_us_d{g}"]) for g in range(1, 6)] == info["range_valid"][:, 0].sum(axis=1).tolist()
        assert [row[f"no_reading_d{g}"] == "1" for g in range(1, 6)] == info["fusion_no_reading"].tolist()
        assert [row[f"gated_d{g}"] == "1" for g in range(1, 6)] == info["fusion_gated"].tolist()
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["max_abs_difference_from_logged_deg"] == 0.0 and summary["malformed_rows_skipped"] == []
    assert summary["env_config"] == "recorded in the log" and summary["samples_per_step"] == [5, 5]
    assert (tmp_path / "replay.png").read_bytes().startswith(PNG_MAGIC)


def test_the_harsh_episode_exercised_faults_and_the_memory(recorded):
    # Guards the round trip above against proving nothing: faults fired, some groups lost their reading,
    # and the behaviour FNN's steering memory changed its commands.
    spec, log, infos, commands = recorded["behaviour-harsh"]
    assert any(info["faults_active"]["dropout"].any() for info in infos)
    assert sum(info["fusion_no_reading"].sum() for info in infos) > 0
    log_steps = list(read_sensor_log(log).steps())
    assert [s.samples for s in log_steps] == [5] * len(log_steps)
    observations = np.array([np.append(np.clip(info["fused_distance_cm"], 0.0, 100.0), step.goal_bearing_deg)
                             for info, step in zip(infos, log_steps)])
    memoryless = np.clip(BehaviourFusionFNN().deflection_deg(observations[:-1]), -80.0, 80.0)
    assert np.abs(memoryless - np.array(commands)).max() > 1.0


def test_validity_derived_from_the_windows_replays_a_fault_free_log_exactly(recorded, tmp_path, capsys):
    spec, log, infos, commands = recorded["table2-clean"]
    bare = rewrite(log, tmp_path / "bare.csv", keep=lambda name: name not in VALID_COLUMNS)
    parsed = read_sensor_log(bare)
    assert not parsed.has_validity
    config = load_env_config(parsed.env_config)
    for step, info in zip(parsed.steps(), infos):
        assert derive_validity(step.readings_cm, config.sensor_models).tolist() == info["range_valid"].tolist()
    code, _, _ = run([bare, "--controller", spec, "--out", tmp_path / "out", "--no-plot"], capsys)
    assert code == 0
    assert [float(r["tg_deg"]) for r in read_rows(tmp_path / "out" / "replay.csv")[:-1]] == commands
    assert not (tmp_path / "out" / "replay.png").exists()


def test_heading_mode_replays_from_the_compass_alone(tmp_path, capsys):
    # The paper's real-robot run: hold 90 deg with the compass; no goal bearing column is needed.
    log, infos, commands = record(tmp_path / "logs", "fnn-table2", seed=3, max_steps=60, goal_mode="heading")
    compass_only = rewrite(log, tmp_path / "compass.csv", keep=lambda name: name != "goal_bearing_deg")
    code, _, err = run([compass_only, "--controller", "fnn-table2", "--out", tmp_path / "out", "--goal-heading", "90"], capsys)
    assert code == 0, err
    rows = read_rows(tmp_path / "out" / "replay.csv")
    # The simulator takes the bearing from the unwrapped heading, the log holds the wrapped compass reading:
    # the same angle up to rounding, so the commands agree to rounding too.
    replayed = np.array([float(r["tg_deg"]) for r in rows[:-1]])
    assert np.abs(replayed - np.array(commands)).max() <= 1e-3
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["goal_bearing"] == "held compass heading 90 deg"


def test_replay_function_carries_fusion_and_controller_state(recorded):
    spec, log, infos, commands = recorded["behaviour-harsh"]
    parsed = read_sensor_log(log)
    config = load_env_config(parsed.env_config)
    steps = list(replay(parsed, make_controller(spec, None), config))
    assert [s.deflection_deg for s in steps[:-1]] == commands
    # Replaying from a fresh start again gives the same (nothing leaks between runs) ...
    assert [s.deflection_deg for s in list(replay(parsed, make_controller(spec, None), config))[:-1]] == commands
    # ... and the fusion state matters: fusing each step from a fresh estimator changes the result.
    all_steps = parsed.steps
    parsed.steps = lambda on_skip=None: itertools.islice(all_steps(on_skip), 1, None)
    shifted = list(replay(parsed, make_controller(spec, None), config))
    assert [s.fused_distance_cm.tolist() for s in shifted] != [info["fused_distance_cm"].tolist() for info in infos[1:]]


# ------------------------------------------------------------------------------------------ the obstacle memory
MEMORY_TOLERANCE_DEG = 1e-9  # the env's heading in radians, the log's wrapped in degrees: rounding apart


@pytest.mark.parametrize("odometry", ["advance_m column", "config step length"])
def test_a_memory_controller_replays_to_the_simulators_observations_and_commands(memory_episode, odometry, tmp_path, capsys):
    log, infos, commands = memory_episode
    if odometry == "config step length":
        log = rewrite(log, tmp_path / "no_advance.csv", keep=lambda name: name != "advance_m")
    code, out, err = run([log, "--controller", "fnn-memory", "--out", tmp_path / "out", "--no-plot"], capsys)
    assert code == 0 and err == "", err
    rows = read_rows(tmp_path / "out" / "replay.csv")
    assert len(rows) == len(infos) == len(commands) + 1 >= 30
    replayed = np.array([float(r["tg_deg"]) for r in rows[:-1]])
    assert np.abs(replayed - np.array(commands)).max() <= MEMORY_TOLERANCE_DEG
    seen = np.array([[float(r[f"observed_d{g}_cm"]) for g in range(1, 6)] for r in rows])
    fused = np.array([info["fused_distance_cm"] for info in infos])
    for row, info in zip(rows, infos):
        assert [float(row[f"fused_d{g}_cm"]) for g in range(1, 6)] == info["fused_distance_cm"].tolist()
    # The memory made a difference (the replay above would prove nothing otherwise): d1..d5 the controller saw
    # are often nearer than the readings.
    assert (seen < np.clip(fused, 0.0, 100.0) - 1.0).any(axis=1).mean() > 0.3
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["observation"] == "memory"
    assert summary["memory_odometry"] == ("the log's advance_m column" if odometry == "advance_m column"
                                          else "the env config's step_length_m 0.05 m")
    assert summary["max_abs_difference_from_logged_deg"] <= MEMORY_TOLERANCE_DEG


def test_the_memory_observations_equal_the_envs(memory_episode):
    log, infos, commands = memory_episode
    parsed = read_sensor_log(log)
    steps = list(replay(parsed, make_controller("fnn-memory", None), load_env_config(parsed.env_config)))
    env = gym.make("UGVAvoid-v0", max_episode_steps=150, scenario="random", faults="mild", observation="memory")
    controller = make_controller("fnn-memory", env)
    observation, _ = env.reset(seed=8)
    for step in steps[:-1]:
        assert np.abs(step.observation - observation).max() <= 1e-4  # float32 observations, rounding apart
        observation = env.step(controller.predict(observation)[0])[0]
    # A wrong odometry (a 10 cm step where the robot made 5) misplaces the remembered hits: other commands.
    parsed_no_advance = rewrite(log, log.with_name("wrong.csv"), keep=lambda name: name != "advance_m")
    wrong = list(replay(read_sensor_log(parsed_no_advance), make_controller("fnn-memory", None),
                        load_env_config({**parsed.env_config, "step_length_m": 0.1})))
    assert max(abs(a.deflection_deg - b) for a, b in zip(wrong, commands)) > 1.0


def test_a_memory_replay_needs_the_step_length_a_varying_config_does_not_give(memory_episode, tmp_path, capsys):
    log, _, _ = memory_episode
    bare = rewrite(log, tmp_path / "bare.csv", keep=lambda name: name != "advance_m")
    code, out, err = run([bare, "--controller", "fnn-memory", "--out", tmp_path / "out", "--set", "step_length_action=true"], capsys)
    assert code == 2 and out == "" and err.count("\n") == 1
    assert f"{bare}: no advance_m column" in err and "step_length_action" in err
    assert not (tmp_path / "out").exists()
    # A controller on the readings alone needs no odometry.
    code, _, err = run([bare, "--controller", "fnn-table2", "--out", tmp_path / "out", "--no-plot",
                        "--set", "step_length_action=true"], capsys)
    assert code == 0, err
    # An empty advance_m in a step after the first is named by its line (step 5: its five sample rows).
    holed = rewrite(log, tmp_path / "holed.csv",
                    edit=lambda number, fields: fields[:-1] + [""] if fields[COLUMNS.index("step")] == "5" else fields)
    code, _, err = run([holed, "--controller", "fnn-memory", "--out", tmp_path / "holed_out"], capsys)
    assert code == 2 and err.count("\n") == 1
    assert "advance_m is empty" in err and str(holed) in err


# ------------------------------------------------------------------------------------------ malformed rows
def corrupt(log, target):
    """Three malformed rows: a bad number, a short row, a step that goes back. Returns their line numbers."""
    lines = log.read_text().splitlines()
    first_data = next(i for i, line in enumerate(lines) if not line.startswith("#")) + 1
    bad_number, short_row, back_step = first_data + 7, first_data + 12, first_data + 23
    fields = lines[bad_number].split(",")
    fields[COLUMNS.index("us_d3_cm")] = "12,5cm".replace(",", ".")  # "12.5cm"
    lines[bad_number] = ",".join(fields)
    lines[short_row] = ",".join(lines[short_row].split(",")[:9])
    fields = lines[back_step].split(",")
    fields[COLUMNS.index("step")] = "0"
    lines[back_step] = ",".join(fields)
    target.write_text("\n".join(lines) + "\n")
    return [bad_number + 1, short_row + 1, back_step + 1]


def test_malformed_rows_are_rejected_by_default_naming_the_first_line(recorded, tmp_path, capsys):
    spec, log, _, _ = recorded["table2-clean"]
    bad = tmp_path / "bad.csv"
    lines = corrupt(log, bad)
    code, out, err = run([bad, "--controller", spec, "--out", tmp_path / "out"], capsys)
    assert code == 2 and out == ""
    assert err == (f"ugv-replay: error: {bad}:{lines[0]}: us_d3_cm: expected a reading in cm (empty or nan for no answer), "
                   "got '12.5cm'; --on-malformed skip leaves such rows out\n")
    assert not (tmp_path / "out").exists()


def test_malformed_rows_skipped_are_each_reported_and_listed(recorded, tmp_path, capsys):
    spec, log, infos, _ = recorded["table2-clean"]
    bad = tmp_path / "bad.csv"
    lines = corrupt(log, bad)
    code, out, err = run([bad, "--controller", spec, "--out", tmp_path / "out", "--on-malformed", "skip"], capsys)
    assert code == 0 and "3 malformed rows skipped" in out
    reported = [line for line in err.splitlines() if line.startswith("ugv-replay: skipped")]
    assert [int(line.split(":")[2]) for line in reported] == lines
    assert f"expected {len(COLUMNS)} fields as in the header, got 9" in reported[1]
    assert "step 0 after step 4" in reported[2] and "steps must not decrease" in reported[2]
    listed = read_rows(tmp_path / "out" / "malformed.csv")
    assert [int(r["line"]) for r in listed] == lines
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert [r["line"] for r in summary["malformed_rows_skipped"]] == lines
    # Nothing else was dropped: every other sample row is in some step, each step lost at most its bad row.
    rows = read_rows(tmp_path / "out" / "replay.csv")
    assert sum(int(r["samples"]) for r in rows) == summary["data_rows"] - 3 == 5 * len(infos) - 3
    assert sorted(int(r["samples"]) for r in rows)[:3] == [4, 4, 4]


def test_a_real_robot_style_log_without_optional_columns(tmp_path, capsys):
    # No step column (each row a step, k = 1), no validity, no goal bearing, a dropout (empty cell) and a nan.
    header = ["time_s", *(f"us_d{g}_cm" for g in range(1, 6)), *(f"ir_d{g}_cm" for g in range(1, 6)), "compass_deg"]
    rows = [[0.0, 120, 85, 40, 90, 400, 70, 60, 38.2, 75, 150, 91.0],
            [0.2, 118, 84, "", 91, 400, 71, 61, 36.9, 74, 150, 88.5],
            [0.4, 115, 82, 33, "nan", 400, 72, 62, 30.1, 73, 150, 85.0]]
    log = tmp_path / "robot.csv"
    log.write_text(",".join(header) + "\n" + "".join(",".join(map(str, r)) + "\n" for r in rows))
    code, out, err = run([log, "--controller", "fuzzy", "--out", tmp_path / "out", "--goal-heading", "90"], capsys)
    assert code == 0, err
    replayed = read_rows(tmp_path / "out" / "replay.csv")
    assert [r["samples"] for r in replayed] == ["1", "1", "1"] and [r["first_line"] for r in replayed] == ["2", "3", "4"]
    assert replayed[1]["valid_us_d3"] == "0" and replayed[2]["valid_us_d4"] == "0"  # no answer: invalid, not malformed
    assert all(math.isfinite(float(r["tg_deg"])) for r in replayed)
    # Heading 91 deg against the goal heading 90: the goal is 1 deg to the right.
    assert float(replayed[0]["theta_deg"]) == pytest.approx(1.0, abs=1e-5)
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["validity"] == "derived from the sensor models' windows"


# ------------------------------------------------------------------------------------------ errors
def test_every_flag_has_help():
    for action in build_parser()._actions:
        if action.dest != "help":
            assert action.help and len(action.help) > 15, action.dest


@pytest.mark.parametrize("content, argv, message", [
    (None, [], "cannot read the sensor log (No such file or directory)"),
    (b"\xff\xfe\x00garbage", [], "log.csv:1: not UTF-8 text"),
    (b"# only a comment\n", [], "no header line"),
    (b"time_s,us_d1_cm\n0,1\n", [], "missing columns us_d2_cm, us_d3_cm"),
    (b"time_s,step,compass_dg\n", [], "unknown column 'compass_dg' (did you mean 'compass_deg'?)"),
    ("{header}\n", ["--goal-heading", "0"], "no usable data row"),
    ("{header},us_d1_valid\n", [], "validity columns must be all present or all absent"),
    ("{header}\n0,1,2,3,4,5,6,7,8,9,10,90\n", [], "has no goal_bearing_deg column: pass --goal-heading DEG"),
    ("{header}\n0,1,2,3,4,5,6,7,8,9,10,90\n", ["--controller", "expert"], "cannot replay"),
    ("{header}\n0,1,2,3,4,5,6,7,8,9,10,90\n", ["--controller", "fnn:{tmp}/missing.pt"], "no such FNN checkpoint"),
    ("{header}\n0,1,2,3,4,5,6,7,8,9,10,90\n", ["--controller", "fnn:{tmp}/corrupt.pt"], "not a readable FNN checkpoint"),
    ("{header}\n0,1,2,3,4,5,6,7,8,9,10,90\n", ["--env-config", "nope"], "unknown env preset 'nope'"),
    ("{header}\n0,1,2,3,4,5,6,7,8,9,10,90\n", ["--set", "sensors=ideal", "--goal-heading", "0"], "fuse nothing"),
    ("{header}\n0,1,2,3,4,5,6,7,8,9,10,90\n", ["--set", "fusion=magic", "--goal-heading", "0"], "fusion"),
    ("{header}\n0,1,2,3,4,5,6,7,8,9,10,90\n", ["--goal-heading", "nan"], "--goal-heading must be finite"),
])
def test_bad_input_exits_2_with_one_line(content, argv, message, tmp_path, capsys):
    header = ",".join(["time_s", *(f"us_d{g}_cm" for g in range(1, 6)), *(f"ir_d{g}_cm" for g in range(1, 6)), "compass_deg"])
    log = tmp_path / "log.csv"
    if content is not None:
        log.write_bytes(content if isinstance(content, bytes) else content.format(header=header).encode())
    (tmp_path / "corrupt.pt").write_bytes(b"not a checkpoint")
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    if "--controller" not in argv:
        argv = ["--controller", "fuzzy", *argv]
    code, out, err = run([log, *argv, "--out", tmp_path / "out"], capsys)
    assert code == 2 and out == ""
    assert err.startswith("ugv-replay: error: ") and message in err, err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------------------------------ hostile logs
def robot_log(tmp_path, rows, prefix="", name="robot.csv", header=None):
    header = header or ["time_s", *(f"us_d{g}_cm" for g in range(1, 6)), *(f"ir_d{g}_cm" for g in range(1, 6)), "compass_deg"]
    path = tmp_path / name
    path.write_bytes((prefix + ",".join(header) + "\n" + "".join(",".join(map(str, r)) + "\n" for r in rows)).encode("utf-8"))
    return path


ROW = [120, 85, 40, 90, 400, 70, 60, 38.2, 75, 150, 91.0]


def test_a_byte_order_mark_before_the_header_is_accepted(tmp_path, capsys):
    log = robot_log(tmp_path, [[0.0, *ROW], [0.2, *ROW]], prefix="\ufeff")
    code, _, err = run([log, "--controller", "fuzzy", "--out", tmp_path / "out", "--goal-heading", "90"], capsys)
    assert code == 0, err
    assert len(read_rows(tmp_path / "out" / "replay.csv")) == 2


@pytest.mark.parametrize("comment, message", [
    ("# env_config: [1,2,3]\n", "robot.csv:1: env_config must be a JSON object of env settings, got [1, 2, 3]"),
    ("# env_config: " + "[" * 50_000 + "\n", "robot.csv:1: env_config: nested too deeply"),
    ("# " + "x" * 70_000 + "\n", "robot.csv:1: longer than 65,536 characters before the header"),
])
def test_a_bad_preamble_is_one_line(tmp_path, capsys, comment, message):
    log = robot_log(tmp_path, [[0.0, *ROW]], prefix=comment)
    code, _, err = run([log, "--controller", "fuzzy", "--out", tmp_path / "out", "--goal-heading", "90"], capsys)
    assert code == 2 and err.count("\n") == 1 and message in err, err


def test_time_running_backwards_is_a_malformed_row(tmp_path, capsys):
    log = robot_log(tmp_path, [[0.0, *ROW], [0.4, *ROW], [0.2, *ROW], [0.6, *ROW]])
    code, _, err = run([log, "--controller", "fuzzy", "--out", tmp_path / "out", "--goal-heading", "90"], capsys)
    assert code == 2 and "robot.csv:4: time_s 0.2 after 0.4 (line 3): time must not run backwards" in err
    code, _, err = run([log, "--controller", "fuzzy", "--out", tmp_path / "out", "--goal-heading", "90",
                        "--on-malformed", "skip"], capsys)
    assert code == 0 and [r["time_s"] for r in read_rows(tmp_path / "out" / "replay.csv")] == ["0.0", "0.4", "0.6"]


def test_a_robot_log_with_odometry_replays_the_memory_controller_and_a_bad_advance_is_malformed(tmp_path, capsys):
    header = ["time_s", *(f"us_d{g}_cm" for g in range(1, 6)), *(f"ir_d{g}_cm" for g in range(1, 6)), "compass_deg",
              "advance_m"]
    rows = [[0.0, *ROW, ""], [0.4, *ROW, 0.05], [0.8, *ROW, -0.05], [1.2, *ROW, "nan"], [1.6, *ROW, 0.05]]
    log = robot_log(tmp_path, rows, header=header)
    code, _, err = run([log, "--controller", "fnn-memory", "--out", tmp_path / "out", "--goal-heading", "90"], capsys)
    assert code == 2 and "robot.csv:4: advance_m: expected a step length >= 0 m, got '-0.05'" in err, err
    code, _, err = run([log, "--controller", "fnn-memory", "--out", tmp_path / "out", "--goal-heading", "90",
                        "--on-malformed", "skip", "--no-plot"], capsys)
    assert code == 0 and "robot.csv:5: advance_m: expected a finite number, got 'nan'" in err
    assert [r["time_s"] for r in read_rows(tmp_path / "out" / "replay.csv")] == ["0.0", "0.4", "1.6"]
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["observation"] == "memory" and summary["memory_odometry"] == "the log's advance_m column"


def test_unusable_readings_are_named_by_line_and_skipped(recorded, tmp_path, capsys):
    # A NaN flagged valid once aborted the whole replay from inside the fusion, naming no line, even with skip.
    spec, log, _, _ = recorded["table2-clean"]
    lines = log.read_text().splitlines()
    first_data = next(i for i, line in enumerate(lines) if not line.startswith("#")) + 1
    fields = lines[first_data + 6].split(",")
    fields[COLUMNS.index("ir_d2_cm")] = "nan"
    fields[COLUMNS.index("ir_d2_valid")] = "1"
    lines[first_data + 6] = ",".join(fields)
    lines.insert(first_data + 9, "1," * 5000)  # a junk row
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(lines) + "\n")
    code, _, err = run([bad, "--controller", spec, "--out", tmp_path / "out"], capsys)
    assert code == 2 and f"bad.csv:{first_data + 7}: ir_d2_cm: nan is flagged valid (ir_d2_valid=1)" in err
    code, out, err = run([bad, "--controller", spec, "--out", tmp_path / "out", "--on-malformed", "skip"], capsys)
    assert code == 0 and "2 malformed rows skipped" in out
    assert [int(r["line"]) for r in read_rows(tmp_path / "out" / "malformed.csv")] == [first_data + 7, first_data + 10]
    assert all(math.isfinite(float(r["tg_deg"])) for r in read_rows(tmp_path / "out" / "replay.csv"))


def test_the_plot_keeps_a_bounded_number_of_steps():
    from ugv_avoid.replay import PlotSamples

    plot = PlotSamples(limit=100)
    for index in range(10_000):
        plot.add(index)
    assert len(plot.steps) < 100 and plot.steps[:3] == [0, plot.stride, 2 * plot.stride] and plot.stride == 128


def test_a_controller_on_the_goal_distance_observation_is_refused(tmp_path, capsys, monkeypatch):
    """A log carries no goal distance, so a controller reading the extended observation cannot be replayed."""
    (tmp_path / "goal_reader.py").write_text(
        "class GoalReader:\n"
        "    observation = 'extended'\n"
        "    def predict(self, observation, deterministic=True):\n"
        "        return [0.0], None\n"
        "controller = GoalReader()\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    log = robot_log(tmp_path, [[0.0, *ROW], [1.0, *ROW]])
    code, out, err = run([log, "--controller", "goal_reader:controller", "--out", tmp_path / "out"], capsys)
    assert code == 2 and out == ""
    assert "reads the 'extended' observation (the goal distance)" in err and err.count("\n") == 1, err
    assert not (tmp_path / "out").exists()


def test_a_controller_on_the_route_observation_is_refused(tmp_path, capsys):
    """The route runs over the field to its goal, which a sensor log does not hold: the shipped fnn (on the
    route observation) is refused in one line, and fnn-memory is the one to replay."""
    log = robot_log(tmp_path, [[0.0, *ROW], [1.0, *ROW]])
    code, out, err = run([log, "--controller", "fnn", "--out", tmp_path / "out"], capsys)
    assert code == 2 and out == ""
    assert "reads the 'route' observation (a route over the field to its goal)" in err and err.count("\n") == 1, err
    assert not (tmp_path / "out").exists()
