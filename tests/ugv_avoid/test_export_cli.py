"""export-fnn through `main(argv)`: the three formats from checkpoints of both kinds and the built-in models,
the fusion in the C pair and its settings, same checkpoint -> same bytes, and one-line errors (exit 2)."""

import argparse

import numpy as np
import pytest
import torch
import yaml

from c_harness import requires_cc
from fnn_torch.behaviour import BehaviourFusionFNN
from fnn_torch.export import compile_c, undefined_symbols
from fnn_torch.fnn import FuzzyNeuralNetwork
from ugv_avoid.export_cli import build_parser, main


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


def test_onnx_and_yaml_from_checkpoints_and_built_in_models(checkpoints, tmp_path, capsys):
    ort = pytest.importorskip("onnxruntime", reason="onnxruntime is not installed (pip install -e '.[dev]')")
    for spec, width in ((checkpoints["paper"], 6), (checkpoints["behaviour"], 7), ("table3", 6), ("behaviour", 7)):
        name = str(spec).replace("/", "_")
        code, _, err = run([spec, "--format", "onnx", "--out", tmp_path / f"{name}.onnx"], capsys)
        assert code == 0, err
        session = ort.InferenceSession(str(tmp_path / f"{name}.onnx"), providers=["CPUExecutionProvider"])
        (output,) = session.run(None, {"inputs": np.full((3, width), 50.0, dtype=np.float32)})
        assert output.shape == (3,) and np.isfinite(output).all()
        code, _, err = run([spec, "--format", "yaml", "--out", tmp_path / f"{name}.yaml"], capsys)
        assert code == 0, err
        document = yaml.safe_load((tmp_path / f"{name}.yaml").read_text())
        assert document["model"] in ("FuzzyNeuralNetwork", "BehaviourFusionFNN") and document["parameters"]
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
