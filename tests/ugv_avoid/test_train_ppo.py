"""train-ppo: a tiny-budget run writes a loadable model; predictions repeat; resume continues; bad config exits 2."""

import json

import numpy as np
import pytest

import ugv_avoid.train_ppo as train_ppo
from ugv_avoid.controllers import SHIPPED as SHIPPED_MODELS
from ugv_avoid.ppo import PPOController

SHIPPED = SHIPPED_MODELS["ppo"]

TINY = ["--set", "total_timesteps=512", "--set", "n_envs=2", "--set", "n_steps=128", "--set", "batch_size=128",
        "--set", "n_epochs=2", "--set", "eval_every_steps=256", "--set", "eval_episodes=2", "--set", "checkpoint_every_steps=256",
        "--set", "progress_bar=false", "--set", "policy_layers=[16, 16]", "--set", "env={sensors: ideal}"]


def test_tiny_run_writes_a_loadable_deterministic_model_and_resumes(tmp_path):
    assert train_ppo.main([*TINY, "--out", str(tmp_path)]) == 0
    (run,) = list(tmp_path.iterdir())
    for name in ("config.yaml", "best/policy.pth", "best/vecnormalize.npz", "best/controller.json", "final/policy.pth",
                 "evaluations.csv", "learning_curve.png", "summary.json", "checkpoints/latest/state.json",
                 "checkpoints/latest/optimizer.pth"):
        assert (run / name).exists(), name
    controller = PPOController(run)
    observations = np.random.default_rng(0).uniform([0, 0, 0, 0, 0, -180], [100, 100, 100, 100, 100, 180], (20, 6)).astype(np.float32)
    first = [controller.predict(o)[0] for o in observations]
    again = [PPOController(run).predict(o)[0] for o in observations]
    assert all(a.shape == (1,) and -1 <= a[0] <= 1 for a in first)
    assert np.array_equal(np.array(first), np.array(again))
    # Resume to a larger budget continues from the checkpoint's step count; config.yaml stays as written.
    written = (run / "config.yaml").read_bytes()
    assert train_ppo.main(["--resume", str(run), "--set", "total_timesteps=1024"]) == 0
    assert (run / "config.yaml").read_bytes() == written
    summary = json.loads((run / "summary.json").read_text())
    assert summary["timesteps"] >= 1024
    state = json.loads((run / "checkpoints" / "latest" / "state.json").read_text())
    assert [e["timesteps"] for e in state["evaluations"]][:2] == [256, 512]  # the first run's evaluations are kept


def test_two_torch_threads_repeat_bit_for_bit_and_leave_the_callers_setting(tmp_path):
    import torch

    before = torch.get_num_threads()
    weights = []
    for name in ("a", "b"):
        assert train_ppo.main([*TINY, "--set", "eval_every_steps=100000", "--set", "torch_threads=2", "--out", str(tmp_path / name)]) == 0
        (run,) = list((tmp_path / name).iterdir())
        weights.append(torch.load(run / "final" / "policy.pth", weights_only=True))
        assert torch.get_num_threads() == before
    assert weights[0].keys() == weights[1].keys()
    assert all(torch.equal(weights[0][key], weights[1][key]) for key in weights[0])


def test_vec_env_workers_change_nothing_trained_and_may_change_on_resume(tmp_path):
    import torch

    def final_weights(run):
        return torch.load(run / "final" / "policy.pth", weights_only=True)

    runs = {}
    for workers in (1, 2):
        out = tmp_path / f"workers{workers}"
        assert train_ppo.main([*TINY, "--set", "eval_every_steps=100000", "--set", f"vec_env_workers={workers}",
                               "--out", str(out)]) == 0
        (runs[workers],) = list(out.iterdir())
    one, two = (final_weights(runs[w]) for w in (1, 2))
    assert one.keys() == two.keys() and all(torch.equal(one[key], two[key]) for key in one)
    # Each resumes with the other's count, and they still agree.
    for workers, other in ((1, 2), (2, 1)):
        assert train_ppo.main(["--resume", str(runs[workers]), "--set", "total_timesteps=1024",
                               "--set", f"vec_env_workers={other}"]) == 0
    one, two = (final_weights(runs[w]) for w in (1, 2))
    assert all(torch.equal(one[key], two[key]) for key in one)


def test_rollouts_run_on_one_torch_thread_and_updates_on_torch_threads(tmp_path, monkeypatch):
    import torch
    from stable_baselines3 import PPO

    from ugv_avoid.sb3_vec_env import SB3VecEnv

    seen = {"rollout": set(), "update": set()}
    step_wait, update = SB3VecEnv.step_wait, PPO.train

    def recording_step_wait(self):
        seen["rollout"].add(torch.get_num_threads())
        return step_wait(self)

    def recording_update(self):
        seen["update"].add(torch.get_num_threads())
        return update(self)

    monkeypatch.setattr(SB3VecEnv, "step_wait", recording_step_wait)
    monkeypatch.setattr(PPO, "train", recording_update)
    assert train_ppo.main([*TINY, "--set", "eval_every_steps=100000", "--set", "torch_threads=2", "--out", str(tmp_path)]) == 0
    assert seen == {"rollout": {1}, "update": {2}}


def test_missing_or_corrupt_model_gives_a_clear_error(tmp_path):
    with pytest.raises(ValueError, match="no PPO model found"):
        PPOController(tmp_path)
    (tmp_path / "policy.pth").write_bytes(b"garbage")
    (tmp_path / "controller.json").write_text(json.dumps({"observation": "standard"}))
    with pytest.raises(ValueError, match="controller.json: format: expected 'ugv_avoid.PPOModel/1', got None"):
        PPOController(tmp_path)
    meta = json.loads((SHIPPED / "controller.json").read_text())
    (tmp_path / "controller.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="policy.pth: not a readable PPO policy"):
        PPOController(tmp_path)


@pytest.mark.parametrize("args, message", [
    (["--set", "n_env=2"], "unknown config key 'n_env' \\(did you mean 'n_envs'\\?\\)"),
    (["--set", "vec_env=threads"], "vec_env: unknown value 'threads'"),
    (["--set", "observation=route"], "observation: 'route' is an env observation: set env.observation=route"),
    (["--set", "torch_threads=0"], "torch_threads: must be"),
    (["--set", "n_envs=2", "--set", "vec_env_workers=3"], "vec_env_workers: must be <= 2"),
    (["--set", "vec_env=dummy", "--set", "vec_env_workers=2"], "vec_env_workers: 2 needs vec_env vector"),
    (["--set", "learning_rate=-1"], "learning_rate: must be in \\[1e-10, 1.0\\], got -1"),
    (["--set", "n_envs=100000000000000000000000000000"], "n_envs: must be <= 4,096"),
    (["--set", "env={rewrad: {}}"], "rewrad"),
    (["--resume", "/nonexistent"], "no checkpoint found"),
])
def test_bad_config_exits_2_with_one_line(args, message, capsys, tmp_path):
    assert train_ppo.main([*args, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("train-ppo: error:")
    import re

    assert re.search(message, err), err


def test_tensorboard_without_its_extra_is_a_one_line_usage_error(monkeypatch, capsys, tmp_path):
    monkeypatch.setattr(train_ppo, "is_installed", lambda module: module != "tensorboard")
    assert train_ppo.main(["--set", "tensorboard=true", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "tensorboard=true needs the tensorboard package: pip install 'ugv-avoid[tensorboard]'" in err
    assert not any(tmp_path.iterdir())  # no run directory for a run that cannot start


@pytest.mark.parametrize("memory", [["--set", "policy=lstm", "--set", "lstm_hidden_size=8"], ["--set", "frame_stack=3"]],
                         ids=["lstm", "frame_stack"])
def test_memory_policies_train_save_safely_resume_and_act_per_robot(memory, tmp_path):
    assert train_ppo.main([*TINY, *memory, "--out", str(tmp_path)]) == 0
    (run,) = list(tmp_path.iterdir())
    assert not list(run.rglob("*.zip")) and not list(run.rglob("*.pkl"))  # nothing pickled is written
    meta = json.loads((run / "best" / "controller.json").read_text())
    assert (meta["policy"], meta["frame_stack"]) == (("lstm", 1) if "policy=lstm" in memory else ("mlp", 3))
    controller = PPOController(run)
    rng = np.random.default_rng(1)
    episodes = rng.uniform([0, 0, 0, 0, 0, -180], [100, 100, 100, 100, 100, 180], (3, 5, 6)).astype(np.float32)
    # One robot at a time, its memory carried from step to step ...
    alone = []
    for robot in episodes:
        state, actions = None, []
        for t, observation in enumerate(robot):
            action, state = controller.predict(observation[None], state=state, episode_start=np.array([t == 0]))
            actions.append(action[0])
        alone.append(actions)
    # ... equals three robots at once; the memory does act (the same observation after others differs).
    state, batched = None, []
    for t in range(5):
        action, state = controller.predict(episodes[:, t], state=state, episode_start=np.full(3, t == 0))
        batched.append(action)
    np.testing.assert_allclose(np.stack(batched, 1), np.array(alone), atol=1e-6)
    fresh, _ = controller.predict(episodes[0, 4][None])
    assert not np.allclose(fresh, alone[0][4], atol=1e-7)
    # episode_start clears a robot's memory: a new episode acts as on a fresh start.
    restarted, _ = controller.predict(episodes[0, 4][None], state=state[:1], episode_start=np.array([True]))
    np.testing.assert_allclose(restarted, fresh, atol=1e-6)
    assert train_ppo.main(["--resume", str(run), "--set", "total_timesteps=1024"]) == 0
    assert json.loads((run / "summary.json").read_text())["timesteps"] >= 1024


def test_lstm_with_frame_stack_is_refused(capsys, tmp_path):
    assert train_ppo.main([*TINY, "--set", "policy=lstm", "--set", "frame_stack=2", "--out", str(tmp_path)]) == 2
    assert "frame_stack: an lstm policy keeps its own memory" in capsys.readouterr().err


def test_deterministic_actions_are_torchs_and_do_not_depend_on_the_batch():
    """PPOController computes deterministic actions as a batch of one per robot: a robot's action is the same
    bit for bit alone or among others (torch's kernels round a row by batch size, here by up to 4e-7)."""
    controller = PPOController(SHIPPED)
    observations = np.random.default_rng(2).uniform([0, 0, 0, 0, 0, -180], [100, 100, 100, 100, 100, 180], (64, 6)).astype(np.float32)
    batched, _ = controller.predict(observations)
    alone = np.array([controller.predict(o)[0] for o in observations])
    assert np.array_equal(batched, alone)
    inputs = controller.normalize(observations)
    if controller.frame_stack > 1:  # a fresh episode's stack: zeros before the first observation
        inputs = np.concatenate([np.zeros((len(inputs), (controller.frame_stack - 1) * 6), np.float32), inputs], axis=1)
    torch_actions, _ = controller.policy.predict(inputs, deterministic=True)
    np.testing.assert_allclose(batched, np.clip(torch_actions, -1, 1), atol=1e-5)


def test_training_fields_cycle_through_the_pool():
    from ugv_avoid import seeds
    from ugv_avoid.ppo import training_seed

    pool = [training_seed(index, 4, 1, resets, fields=10) for resets in range(3) for index in range(4)]
    assert pool == [seeds.TRAIN[(1 + i + 4 * r) % 10] for r in range(3) for i in range(4)]
    assert set(pool) == set(seeds.TRAIN[:10])


def test_a_loaded_policy_acts_as_sb3s_own_without_building_an_optimizer():
    """Loading a model builds its policy without SB3's Adam (whose first use imports torch._dynamo, ~2 s per
    benchmark process); the policy acts bit for bit as one built the SB3 way with the same weights."""
    import subprocess
    import sys

    import torch

    from ugv_avoid.ppo_files import NoOptimizer, build_policy, policy_class, policy_kwargs

    controller = PPOController(SHIPPED)
    assert isinstance(controller.policy.optimizer, NoOptimizer)
    reference = policy_class(controller.meta.policy)(controller.policy.observation_space, controller.policy.action_space,
                                                     lambda _: 0.0, **policy_kwargs(controller.meta))
    assert isinstance(reference.optimizer, torch.optim.Adam)
    reference.load_state_dict(controller.policy.state_dict())
    inputs = np.random.default_rng(3).normal(size=(16, controller.policy.observation_space.shape[0])).astype(np.float32)
    assert np.array_equal(controller.policy.predict(inputs, deterministic=True)[0], reference.predict(inputs, deterministic=True)[0])
    assert build_policy(controller.meta).state_dict().keys() == reference.state_dict().keys()
    loaded = subprocess.run([sys.executable, "-c", "import sys; from ugv_avoid.ppo import PPOController; "
                             f"PPOController({str(SHIPPED)!r}); print('torch._dynamo' in sys.modules)"],
                            capture_output=True, text=True, check=True)
    assert loaded.stdout.strip() == "False"
