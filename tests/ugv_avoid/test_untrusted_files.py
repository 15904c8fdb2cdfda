"""Files from someone else are data: no loader runs code from a model folder, checkpoint or run directory, and
every load checks what it read (finite, the right shapes and dtypes, the right observation variant).

Each hostile file carries a payload that, if it were ever unpickled, would write a marker file; every test
asserts the marker never appears and the refusal is a one-line ValueError (or exit status 2) naming the file.
"""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from hostile import Payload, pickle_payload, sb3_zip_with_payload, torch_payload

import ugv_avoid.train_fnn as train_fnn
import ugv_avoid.train_ppo as train_ppo
from fnn_torch.behaviour import BehaviourFusionFNN
from fnn_torch.fnn import FuzzyNeuralNetwork
from ugv_avoid import export_cli
from ugv_avoid.controllers import SHIPPED, load_fnn
from ugv_avoid.ppo import PPOController
from ugv_avoid.ppo_files import ObservationNormalizer, PolicyMeta, read_model, write_model

SHIPPED_PPO = SHIPPED["ppo"]
#: The first release's shipped PPO, converted from its SB3 pickles, and the actions SB3 gave it before that.
CONVERTED_PPO = Path("tests/ugv_avoid/data/ppo_converted")
REFERENCE = "tests/ugv_avoid/data/ppo_converted_reference.npz"


@pytest.fixture
def marker(tmp_path):
    path = tmp_path / "PAYLOAD_RAN"
    yield path
    assert not path.exists(), "a payload from a handed file ran"


@pytest.fixture
def ppo_copy(tmp_path):
    directory = tmp_path / "ppo"
    shutil.copytree(SHIPPED_PPO, directory)
    return directory


# ------------------------------------------------------------------------------------------ PPO model folders
def test_a_converted_ppo_gives_the_actions_of_its_sb3_original():
    """The first release's models/ppo was converted from SB3's model.zip + vecnormalize.pkl
    (scripts/convert_ppo_model.py). The reference holds 405 observations and the actions that `PPO.load` with
    the pickled statistics gave for them before the conversion (commit ea0dd38); the pickle-free loader must
    give the same float32 actions. Bit for bit on the CPU kind the reference was made on (Intel Xeon); torch's
    float32 matrix kernels sum in another order on others (an AMD EPYC: 104 of 405 actions differ by at most
    4.8e-7, 4 float32 steps at 1.0), so the bound is a few float32 steps, far below any change of weights."""
    reference = np.load(REFERENCE, allow_pickle=False)
    controller = PPOController(CONVERTED_PPO)
    actions = np.stack([controller.predict(o)[0] for o in reference["observations"]])
    assert actions.dtype == np.float32 and actions.shape == reference["actions"].shape
    np.testing.assert_allclose(actions, reference["actions"], rtol=0, atol=2e-6)
    assert sorted(p.name for p in CONVERTED_PPO.iterdir() if p.suffix in (".pkl", ".zip")) == []


def test_a_written_model_acts_like_sb3_itself(tmp_path):
    """An SB3 PPO (with VecNormalize) saved by write_model and read back gives SB3's own deterministic actions."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from ugv_avoid.ppo import make_env

    venv = VecNormalize(DummyVecEnv([lambda: make_env({"sensors": "ideal", "scenario": "random"}, "standard")]), clip_obs=10.0)
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, n_epochs=1, seed=3, device="cpu",
                policy_kwargs={"net_arch": {"pi": [16, 8], "vf": [16, 8]}})
    model.learn(128)
    meta = PolicyMeta("standard", 1, (16, 8), True, {"sensors": "ideal"})
    write_model(tmp_path / "m", model.policy, meta, ObservationNormalizer.of(venv))
    controller = PPOController(tmp_path / "m")
    observations = np.random.default_rng(1).uniform([0] * 5 + [-180], [100] * 5 + [180], (50, 6)).astype(np.float32)
    for observation in observations:
        expected, _ = model.predict(venv.normalize_obs(observation), deterministic=True)
        assert np.array_equal(controller.predict(observation)[0], np.clip(expected, -1, 1).astype(np.float32))


def test_a_pickled_normaliser_is_refused_and_not_run(ppo_copy, marker):
    # The old format: vecnormalize.pkl read with pickle.load ran whatever it held.
    (ppo_copy / "vecnormalize.pkl").write_bytes(pickle_payload(marker))
    meta = json.loads((ppo_copy / "controller.json").read_text())
    (ppo_copy / "controller.json").write_text(json.dumps({k: meta[k] for k in ("observation", "env", "policy_layers")}))
    with pytest.raises(ValueError, match="older ugv-avoid .* pickles, which can run code, and are not loaded"):
        PPOController(ppo_copy)


def test_an_sb3_zip_with_a_serialized_schedule_is_never_unpickled(tmp_path, marker):
    # The old format: PPO.load unpickled model.zip's `data` entry (lr_schedule) with cloudpickle.
    folder = tmp_path / "old"
    folder.mkdir()
    sb3_zip_with_payload(folder / "model.zip", marker)
    (folder / "controller.json").write_text(json.dumps({"observation": "standard", "policy_layers": [8]}))
    with pytest.raises(ValueError, match="convert it once with"):
        PPOController(folder)


def legacy_folder(folder, marker, meta, policy_state=None, statistics=None):
    """An older ugv-avoid model folder: controller.json, an SB3 model.zip, a pickled vecnormalize.pkl."""
    import pickle

    folder.mkdir()
    sb3_zip_with_payload(folder / "model.zip", marker, policy_state)
    (folder / "controller.json").write_text(json.dumps(meta))
    statistics = statistics or {"mean": np.zeros(6), "var": np.ones(6), "count": 10.0, "clip_obs": 10.0, "epsilon": 1e-8}
    (folder / "vecnormalize.pkl").write_bytes(pickle.dumps(statistics))
    return folder


def test_the_converter_turns_an_older_folder_into_data_files(tmp_path, marker):
    from ugv_avoid.ppo_files import build_policy, convert_legacy

    meta = PolicyMeta("standard", 1, (8,), True, {})
    weights = build_policy(meta).state_dict()
    folder = legacy_folder(tmp_path / "old", marker, {"observation": "standard", "policy_layers": [8]}, weights)
    convert_legacy(folder)
    assert sorted(p.name for p in folder.iterdir()) == ["controller.json", "policy.pth", "vecnormalize.npz"]
    read_meta, policy, normalizer = read_model(folder)
    assert read_meta.policy_layers == (8,) and normalizer.count == 10.0
    assert all(torch.equal(policy.state_dict()[k], v) for k, v in weights.items())


@pytest.mark.parametrize("meta, message", [
    ({"observation": "standard", "policy_layers": "8"}, r"controller.json: policy_layers: expected 1 to 8 layer sizes"),
    ({"observation": "memory?", "policy_layers": [8]}, r"controller.json: observation: expected one of"),
    ({"observation": "standard", "policy_layers": [8], "env": [1]}, r"controller.json: env: expected a mapping"),
    ([1, 2], r"controller.json: expected a JSON object, got list"),
])
def test_the_converter_checks_the_older_controller_json(tmp_path, marker, meta, message):
    from ugv_avoid.ppo_files import convert_legacy

    folder = legacy_folder(tmp_path / "old", marker, meta)
    with pytest.raises(ValueError, match=message):
        convert_legacy(folder)
    assert (folder / "model.zip").exists()  # nothing removed when the conversion fails


def test_the_converter_checks_the_older_weights(tmp_path, marker):
    from ugv_avoid.ppo_files import convert_legacy

    folder = legacy_folder(tmp_path / "old", marker, {"observation": "standard", "policy_layers": [8]},
                           {"mlp_extractor.policy_net.0.weight": torch.full((8, 6), float("nan"))})
    with pytest.raises(ValueError, match=r"model.zip: policy.pth"):
        convert_legacy(folder)


def test_a_policy_holding_code_is_refused(ppo_copy, marker):
    torch_payload(ppo_copy / "policy.pth", marker)
    with pytest.raises(ValueError, match=r"policy.pth: refused: it names code to run on loading \(Unsupported global"):
        PPOController(ppo_copy)


def test_npz_statistics_holding_objects_are_refused(ppo_copy, marker):
    objects = np.empty(6, dtype=object)
    objects[:] = [Payload(marker)] * 6
    with open(ppo_copy / "vecnormalize.npz", "wb") as handle:
        np.savez(handle, mean=objects, var=np.ones(6), count=1.0, clip_obs=10.0, epsilon=1e-8)
    with pytest.raises(ValueError, match="vecnormalize.npz: not readable observation statistics"):
        PPOController(ppo_copy)


def test_a_folder_without_its_statistics_is_refused_not_run_unnormalised(ppo_copy):
    (ppo_copy / "vecnormalize.npz").unlink()
    with pytest.raises(ValueError, match="vecnormalize.npz: missing; .*trained on normalised observations"):
        PPOController(ppo_copy)


@pytest.mark.parametrize("change, message", [
    (lambda meta: meta.update(observation="extended"),
     r"policy.pth: state_dict.mlp_extractor.policy_net.0.weight: shape \(128, 24\), expected \(128, 28\)"),
    (lambda meta: meta.update(policy_layers=[8]), r"policy.pth: state_dict: parameters do not fit the model \(missing \[\], "
                                                  r"unexpected \['mlp_extractor.policy_net.2.bias'"),
    (lambda meta: meta.update(observation="wide"), r"controller.json: observation: expected one of"),
    (lambda meta: meta.update(activation="relu"), r"controller.json: activation: expected one of \['tanh'\]"),
    (lambda meta: meta.update(policy_layers=[10**9]), r"controller.json: policy_layers: expected 1 to 8 layer sizes"),
    (lambda meta: meta.update(extra=1), r"controller.json: 'extra': unknown key"),
])
def test_controller_json_must_fit_the_saved_network(ppo_copy, change, message):
    # `observation: extended` beside a standard model once crashed mid-run with a broadcast error.
    meta = json.loads((ppo_copy / "controller.json").read_text())
    change(meta)
    (ppo_copy / "controller.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match=message):
        PPOController(ppo_copy)


@pytest.mark.parametrize("corrupt, message", [
    (lambda state: state.update({"action_net.bias": torch.tensor([float("nan")])}), "action_net.bias: holds NaN"),
    (lambda state: state.update({"log_std": state["log_std"].double()}), "log_std: dtype torch.float64"),
    (lambda state: state.pop("value_net.bias"), r"missing \['value_net.bias'\]"),
])
def test_policy_weights_are_checked(ppo_copy, corrupt, message):
    state = torch.load(ppo_copy / "policy.pth", weights_only=True)
    corrupt(state)
    torch.save(state, ppo_copy / "policy.pth")
    with pytest.raises(ValueError, match=message):
        PPOController(ppo_copy)


def test_statistics_are_checked(ppo_copy):
    with np.load(ppo_copy / "vecnormalize.npz") as data:
        arrays = dict(data)
    for name, value, message in (("var", -np.ones(6), "var: variances must be >= 0"),
                                 ("mean", np.full(6, np.nan), "mean: holds NaN"),
                                 ("mean", np.zeros(7), r"mean: expected a float array of shape \(6,\)")):
        with open(ppo_copy / "vecnormalize.npz", "wb") as handle:
            np.savez(handle, **{**arrays, name: value})
        with pytest.raises(ValueError, match=message):
            read_model(ppo_copy)


# ------------------------------------------------------------------------------------------ FNN checkpoints
@pytest.mark.parametrize("content, message", [
    (b"", "not a readable"),  # EOFError from torch
    (b"garbage", "not a readable"),  # UnpicklingError
    (b"PK\x03\x04truncated", "not a readable"),  # a broken zip: RuntimeError
])
def test_fnn_load_raises_only_value_errors(tmp_path, content, message):
    path = tmp_path / "model.pt"
    path.write_bytes(content)
    for load in (FuzzyNeuralNetwork.load, BehaviourFusionFNN.load, load_fnn):
        with pytest.raises(ValueError, match=message):
            load(path)


@pytest.mark.parametrize("edit, message", [
    (lambda c: c.pop("options"), "options: expected a mapping"),  # was a KeyError
    (lambda c: c.update(state_dict={}), "state_dict: expected a mapping of parameter tensors"),  # was StopIteration
    (lambda c: c["state_dict"].update(c11=torch.tensor(float("nan"))), r"state_dict.c11: holds NaN"),
    (lambda c: c["state_dict"].update(c11=torch.tensor(1, dtype=torch.int64)), "state_dict: expected float32 or float64 tensors"),
    (lambda c: c.update(rule_base_sha256=5), "rule_base_sha256: expected"),
    (lambda c: c["options"].update(triangle="round"), "options: triangle: unknown value 'round'"),
])
def test_fnn_checkpoint_fields_are_checked(tmp_path, edit, message):
    path = tmp_path / "model.pt"
    FuzzyNeuralNetwork.from_table2().save(path)
    checkpoint = torch.load(path, weights_only=True)
    edit(checkpoint)
    torch.save(checkpoint, path)
    with pytest.raises(ValueError, match=f"model.pt: {message}"):
        FuzzyNeuralNetwork.load(path)


def test_a_checkpoint_holding_code_is_refused(tmp_path, marker):
    path = torch_payload(tmp_path / "model.pt", marker, wrap=lambda p: {"format": "fnn_torch.BehaviourFusionFNN/1", "values": p})
    with pytest.raises(ValueError, match="model.pt: refused: it names code to run"):
        load_fnn(path)


def test_a_nan_behaviour_checkpoint_is_refused_and_not_exported(tmp_path, capsys):
    path = tmp_path / "model.pt"
    BehaviourFusionFNN().save(path)
    checkpoint = torch.load(path, weights_only=True)
    checkpoint["values"]["out_avoid_front"] = float("nan")
    torch.save(checkpoint, path)
    for export_format in ("onnx", "yaml", "c"):
        assert export_cli.main([str(path), "--format", export_format, "--out", str(tmp_path / f"x.{export_format}")]) == 2
        err = capsys.readouterr().err
        assert "values.out_avoid_front: expected a finite number, got nan" in err and err.count("\n") == 1
    assert not list(tmp_path.glob("x.*"))


# ------------------------------------------------------------------------------------------ run directories
def test_train_fnn_resume_refuses_a_checkpoint_holding_code(tmp_path, marker, capsys):
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "config.yaml").write_text("preset: paper\ntrain_fields: 1\nprogress: false\nenv: {sensors: ideal}\n")
    torch_payload(run / "checkpoints" / "best_model.pt", marker)
    assert train_fnn.main(["--resume", str(run)]) == 2
    errors = [line for line in capsys.readouterr().err.splitlines() if "error" in line]
    assert len(errors) == 1 and "best_model.pt: refused: it names code to run on loading" in errors[0]


def test_train_fnn_fit_checkpoints_are_read_as_data(tmp_path, marker):
    model = FuzzyNeuralNetwork.from_table2(dtype=torch.float64)
    fit = torch_payload(tmp_path / "fit_round_0.pt", marker)  # was torch.load(weights_only=False)
    fitted = torch_payload(tmp_path / "fitted_round_0.pt", marker)
    with pytest.raises(ValueError, match="fit_round_0.pt: refused"):
        train_fnn.read_fit_state(fit, model)
    with pytest.raises(ValueError, match="fitted_round_0.pt: refused"):
        train_fnn.read_fitted_round(fitted, model)
    torch.save({"model_state": {k: v * float("nan") for k, v in model.state_dict().items()}, "record": {},
                "history": {"train_loss": [], "val_loss": []}}, fitted)
    with pytest.raises(ValueError, match=r"fitted_round_0.pt: model_state.c11: holds NaN"):
        train_fnn.read_fitted_round(fitted, model)


TINY_PPO = ["--set", "total_timesteps=256", "--set", "n_envs=2", "--set", "n_steps=64", "--set", "batch_size=64",
            "--set", "n_epochs=1", "--set", "eval_every_steps=256", "--set", "eval_episodes=1",
            "--set", "checkpoint_every_steps=128", "--set", "progress_bar=false", "--set", "policy_layers=[8]",
            "--set", "env={sensors: ideal}"]


@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory):
    parent = tmp_path_factory.mktemp("ppo_runs")
    assert train_ppo.main([*TINY_PPO, "--out", str(parent)]) == 0
    (run,) = list(parent.iterdir())
    return run


@pytest.mark.parametrize("setting", ["n_envs=1", "normalize_observations=false", "policy_layers=[16]", "env={sensors: realistic}"])
def test_train_ppo_resume_refuses_settings_that_change_what_was_trained(ppo_run, setting, capsys):
    # Each was accepted and rewrote config.yaml: n_envs=1 then crashed (IndexError) and left the run
    # unresumable, normalize_observations=false left stale statistics, policy_layers broke controller.json.
    written = (ppo_run / "config.yaml").read_bytes()
    checkpoint = sorted((ppo_run / "checkpoints" / "latest").iterdir())
    assert train_ppo.main(["--resume", str(ppo_run), "--set", setting]) == 2
    err = capsys.readouterr().err
    key = setting.split("=")[0]
    assert err.count("\n") == 1 and f"cannot change {key}" in err and "start a new run" in err
    assert (ppo_run / "config.yaml").read_bytes() == written
    assert sorted((ppo_run / "checkpoints" / "latest").iterdir()) == checkpoint


def test_train_ppo_resume_refuses_an_edited_config(ppo_run, capsys, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(ppo_run, run)
    (run / "config.yaml").write_text((run / "config.yaml").read_text().replace("n_envs: 2", "n_envs: 3"))
    assert train_ppo.main(["--resume", str(run)]) == 2
    assert "config.yaml was edited since the checkpoint cannot change n_envs (2 -> 3)" in capsys.readouterr().err


def test_train_ppo_resume_refuses_checkpoints_holding_code(ppo_run, tmp_path, marker, capsys):
    run = tmp_path / "run"
    shutil.copytree(ppo_run, run)
    latest = run / "checkpoints" / "latest"
    torch_payload(latest / "optimizer.pth", marker)
    assert train_ppo.main(["--resume", str(run), "--set", "total_timesteps=512"]) == 2
    assert "optimizer.pth: refused: it names code to run on loading" in capsys.readouterr().err
    (latest / "vecnormalize_full.pkl").write_bytes(pickle_payload(marker))  # the old checkpoint format
    assert train_ppo.main(["--resume", str(run), "--set", "total_timesteps=512"]) == 2
    assert "a checkpoint of an older train-ppo (pickles" in capsys.readouterr().err


def test_the_shipped_ppo_acts_on_a_batch_as_on_each_row_and_through_its_modules():
    """The deterministic MLP actor runs row by row through the very torch functions of its modules: a batch gets
    each row's own bits, and those are the bits of the policy's modules."""
    observations = np.load(REFERENCE, allow_pickle=False)["observations"]
    controller = PPOController(SHIPPED_PPO)
    batched, _ = controller.predict(observations)
    rows = np.stack([controller.predict(o)[0] for o in observations])
    assert np.array_equal(batched, rows)
    controller.deterministic_policy._layers = None  # through the modules
    assert np.array_equal(controller.predict(observations)[0], batched)
