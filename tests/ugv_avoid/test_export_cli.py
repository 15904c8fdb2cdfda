"""export-fnn through `main(argv)`: the three formats from checkpoints of every kind and the built-in models,
the fusion in the C pair and its settings, same checkpoint -> same bytes, the shipped fnn's C (fusion, obstacle
memory, controller) driving an episode to the simulator's commands, and one-line errors (exit 2)."""

import argparse
import ctypes
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

import gymnasium as gym

from c_harness import load_library, pointer, requires_cc
from fnn_torch.behaviour import BehaviourFusionFNN
from fnn_torch.export import CExport, compile_c, undefined_symbols
from fnn_torch.fnn import FuzzyNeuralNetwork
from ugv_avoid.controllers import make_controller
from ugv_avoid.export_cli import build_parser, main

SHIPPED_FNN = Path(__file__).resolve().parents[2] / "models" / "fnn" / "model.pt"
SHIPPED_FNN_MEMORY = Path(__file__).resolve().parents[2] / "models" / "fnn_memory" / "model.pt"


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    """A trained-looking checkpoint of each kind (train-fnn's model.pt format)."""
    directory = tmp_path_factory.mktemp("checkpoints")
    paper = FuzzyNeuralNetwork.from_table2(consequents="per_rule")
    with torch.no_grad():
        paper.rule_outputs.copy_(torch.linspace(-70.0, 75.0, 160))
    paper.save(directory / "paper.pt")
    behaviour = BehaviourFusionFNN()
    behaviour.save(directory / "behaviour.pt")
    return {"paper": directory / "paper.pt", "behaviour": directory / "behaviour.pt"}


def run(argv, capsys) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@requires_cc
@pytest.mark.parametrize("kind", ["paper", "behaviour"])
def test_c_pair_with_the_fusion_compiles_clean_and_is_byte_identical(checkpoints, kind, tmp_path, capsys):
    outputs = []
    for run_name in ("first", "second"):
        code, out, err = run([checkpoints[kind], "--format", "c", "--out", tmp_path / run_name / "robot.c"], capsys)
        assert code == 0 and err == ""
        assert "robot.h" in out and "robot.c" in out
        outputs.append(((tmp_path / run_name / "robot.h").read_bytes(), (tmp_path / run_name / "robot.c").read_bytes()))
    assert outputs[0] == outputs[1]
    header, source = (part.decode() for part in outputs[0])
    assert "float fnn_steer(const float in[6]);" in header
    assert "int ugv_fuse_pair(" in header and "ugv_pair_reset" in header  # the fusion joins the same pair
    assert ("fnn_steer_with_memory" in header) == (kind == "behaviour")
    obj = compile_c([tmp_path / "first" / "robot.c"], tmp_path / "robot.o", object_only=True)
    assert undefined_symbols(obj) == []


ROBOT_LOOP = """\
#include STEM_H
/* One control step of the robot, as the header's documentation tells firmware to run it: fuse each group's k
 * samples, update the obstacle memory, steer. us/ir: (5, k) [cm], flags (5, k); d_out: the memory's d1..d5. */
static ugv_pair_state pairs[5];
static ugv_memory memory;

void robot_reset(double start_x_m, double start_y_m, double compass_rad)
{
    int g;
    for (g = 0; g < 5; ++g) {
        ugv_pair_reset(&pairs[g]);
    }
    ugv_memory_reset(&memory, start_x_m, start_y_m, compass_rad);
    fnn_reset();
}

float robot_step(const double *us, const unsigned char *us_valid, const double *ir, const unsigned char *ir_valid,
                 int k, double compass_rad, double advanced_m, double theta_deg, double *d_out)
{
    ugv_memory_real fused[5];
    unsigned char no_reading[5];
    float in[6];
    int g;
    for (g = 0; g < 5; ++g) {
        ugv_pair_result result;
        ugv_fuse_pair(&pairs[g], us + g * k, us_valid + g * k, ir + g * k, ir_valid + g * k, k, &result);
        fused[g] = result.distance_cm;
        no_reading[g] = (unsigned char)result.no_reading;
    }
    ugv_memory_observe(&memory, fused, no_reading, compass_rad, advanced_m, d_out);
    for (g = 0; g < 5; ++g) {
        in[g] = (float)d_out[g];
    }
    in[5] = (float)theta_deg;
    return fnn_steer(in);
}
"""


@requires_cc
def test_the_memory_fnn_in_c_drives_an_episode_to_the_simulators_commands(tmp_path, capsys):
    """export-fnn models/fnn_memory/model.pt --format c: the pair holds the controller, the fusion and the obstacle
    memory; run as firmware would (raw readings, compass and step length in, the turn out), it gives the
    simulator's commands on a recorded episode with faults."""
    code, out, err = run([SHIPPED_FNN_MEMORY, "--format", "c", "--out", tmp_path / "robot"], capsys)
    assert code == 0 and err == "" and "GridFNN" in out
    header = (tmp_path / "robot.h").read_text()
    assert "ugv_memory_observe" in header and "int ugv_fuse_pair(" in header and "#define FNN_OBSTACLE_MEMORY 1" in header
    assert "needs libm" in header
    pair = CExport("robot", header, (tmp_path / "robot.c").read_text())
    # The fusion and the memory in double match Python to rounding; the FNN is float32 (1e-3 deg, the export's
    # tolerance).
    library = load_library(tmp_path / "build", pair, ROBOT_LOOP, defines=["-DUGV_FUSION_DOUBLE", "-DUGV_MEMORY_DOUBLE", "-lm"])
    library.robot_step.restype = ctypes.c_float
    env = gym.make("UGVAvoid-v0", observation="memory", scenario="random", faults="mild", max_episode_steps=150)
    controller = make_controller("fnn-memory", env)
    observation, info = env.reset(seed=21)
    unwrapped = env.unwrapped
    library.robot_reset(ctypes.c_double(unwrapped.layout.start.x), ctypes.c_double(unwrapped.layout.start.y),
                        ctypes.c_double(unwrapped.measurement.heading_rad))
    advanced, done, steps, memory_used = 0.0, False, 0, 0
    while not done:
        readings = np.asarray(info["range_readings_cm"], dtype=np.float64)  # (5, 2, k)
        valid = np.asarray(info["range_valid"], dtype=np.uint8)
        us, ir = (np.ascontiguousarray(readings[:, s]) for s in (0, 1))
        us_valid, ir_valid = (np.ascontiguousarray(valid[:, s]) for s in (0, 1))
        d = np.zeros(5)
        tg = library.robot_step(pointer(us), pointer(us_valid), pointer(ir), pointer(ir_valid), ctypes.c_int(readings.shape[2]),
                                ctypes.c_double(unwrapped.measurement.heading_rad), ctypes.c_double(advanced),
                                ctypes.c_double(float(observation[5])), pointer(d))
        assert np.abs(np.clip(d, 0.0, 100.0) - observation[:5]).max() <= 1e-4, steps  # the memory's d1..d5
        memory_used += int((d < np.asarray(info["fused_distance_cm"]) - 1.0).any())
        action, _ = controller.predict(observation)
        observation, _, terminated, truncated, info = env.step(action)
        assert abs(float(np.clip(tg, -80.0, 80.0)) - info["deflection_deg"]) <= 1e-3, steps
        advanced = unwrapped.last_step_length_m
        done = terminated or truncated
        steps += 1
    assert steps >= 30 and memory_used >= 10  # a real episode, where the memory changed d1..d5


def test_c_fusion_takes_the_env_configs_settings(tmp_path, capsys):
    config = tmp_path / "robot_env.yaml"
    config.write_text(yaml.safe_dump({"adaptive_fusion": {"gate_sigma": 4.0, "hold_steps": 2}, "samples_per_step": 20,
                                      "sensor_models": {"infrared": {"max_range_cm": 60.0}}}))
    code, _, _ = run(["table2", "--format", "c", "--out", tmp_path / "fnn", "--env-config", config], capsys)
    assert code == 0
    source = (tmp_path / "fnn.c").read_text()
    assert "ugv_gate2 = UGV_R(16.0);" in source and "ugv_hold_steps = 2;" in source
    assert "{ UGV_R(10.0), UGV_R(60.0), 0 }" in source  # the infrared's valid window
    assert "#define UGV_FUSION_MAX_SAMPLES 20" in (tmp_path / "fnn.h").read_text()  # room for samples_per_step
    code, _, _ = run(["table2", "--format", "c", "--out", tmp_path / "bare.c", "--no-fusion"], capsys)
    assert code == 0 and "ugv_fuse_pair" not in (tmp_path / "bare.c").read_text()
    assert "ugv_memory_observe" not in (tmp_path / "fnn.c").read_text()  # the paper's FNN reads no memory


@requires_cc
def test_c_memory_takes_the_env_configs_settings_or_stays_out(tmp_path, capsys):
    code, _, _ = run(["grid", "--format", "c", "--out", tmp_path / "fnn", "--set", "memory.max_age_steps=7",
                      "--set", "memory.sector_half_width_deg=15"], capsys)
    assert code == 0
    header = (tmp_path / "fnn.h").read_text()
    assert "#define UGV_MEMORY_MAX_AGE 7" in header and "+/-15 deg" in header
    code, _, _ = run(["grid", "--format", "c", "--out", tmp_path / "bare", "--no-memory", "--no-fusion"], capsys)
    assert code == 0
    bare = tmp_path / "bare.c"
    assert "ugv_memory_observe" not in bare.read_text()
    assert undefined_symbols(compile_c([bare], tmp_path / "bare.o", object_only=True)) == []  # no libm without it


def test_onnx_and_yaml_from_checkpoints_and_built_in_models(checkpoints, tmp_path, capsys):
    ort = pytest.importorskip("onnxruntime", reason="onnxruntime is not installed (pip install -e '.[dev]')")
    for spec, width in ((checkpoints["paper"], 6), (checkpoints["behaviour"], 7), (SHIPPED_FNN, 6), ("table3", 6),
                        ("grid", 6), ("behaviour", 7)):
        name = str(spec).replace("/", "_")
        code, _, err = run([spec, "--format", "onnx", "--out", tmp_path / f"{name}.onnx"], capsys)
        assert code == 0, err
        session = ort.InferenceSession(str(tmp_path / f"{name}.onnx"), providers=["CPUExecutionProvider"])
        (output,) = session.run(None, {"inputs": np.full((3, width), 50.0, dtype=np.float32)})
        assert output.shape == (3,) and np.isfinite(output).all()
        code, _, err = run([spec, "--format", "yaml", "--out", tmp_path / f"{name}.yaml"], capsys)
        assert code == 0, err
        document = yaml.safe_load((tmp_path / f"{name}.yaml").read_text())
        assert document["model"] in ("FuzzyNeuralNetwork", "GridFNN", "BehaviourFusionFNN") and document["parameters"]
    per_rule = yaml.safe_load((tmp_path / f"{str(checkpoints['paper']).replace('/', '_')}.yaml").read_text())
    assert per_rule["rules"][0]["TG_deg"] == -70.0 and per_rule["rules"][-1]["TG_deg"] == 75.0


def test_every_flag_has_help():
    for action in build_parser()._actions:
        if not isinstance(action, argparse._HelpAction):
            assert action.help and len(action.help) > 15, action.dest


@pytest.mark.parametrize("argv, message", [
    (["missing.pt", "--format", "c", "--out", "{tmp}/x"], "missing.pt: no such FNN checkpoint"),
    (["{tmp}/corrupt.pt", "--format", "c", "--out", "{tmp}/x"], "not a readable FNN checkpoint"),
    (["table2", "--format", "json", "--out", "{tmp}/x"], "invalid choice: 'json'"),
    (["table2", "--format", "c"], "the following arguments are required: --out"),
    (["table2", "--format", "onnx", "--out", "{tmp}/x.onnx", "--no-fusion"], "apply to --format c only"),
    (["grid", "--format", "onnx", "--out", "{tmp}/x.onnx", "--no-memory"], "apply to --format c only"),
    (["table2", "--format", "c", "--out", "{tmp}/x", "--max-samples", "0"], "--max-samples must be in [1, 256]"),
    # 10^9 samples once made C whose stack buffers overflowed at the first call.
    (["table2", "--format", "c", "--out", "{tmp}/x", "--max-samples", "1000000000"], "--max-samples must be in [1, 256]"),
    (["table2", "--format", "c", "--out", "{tmp}/x", "--max-samples", "3"], "below the env config's samples_per_step 5"),
    (["table2", "--format", "c", "--out", "{tmp}/my fnn.c"], "plain identifier"),
    (["table2", "--format", "c", "--out", "{tmp}/x", "--env-config", "nope"], "unknown env preset 'nope'"),
    (["table2", "--format", "c", "--out", "{tmp}/x", "--env-config", "{tmp}/paper.yaml"], "the C port is of the adaptive"),
])
def test_bad_input_exits_2_with_one_line(argv, message, tmp_path, capsys):
    (tmp_path / "corrupt.pt").write_bytes(b"not a torch file")
    (tmp_path / "paper.yaml").write_text("fusion: paper\n")
    code, out, err = run([a.replace("{tmp}", str(tmp_path)) for a in argv], capsys)
    assert code == 2 and out == ""
    assert err.startswith("export-fnn: error: ") and message in err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert not list(tmp_path.glob("x*"))  # nothing half written
