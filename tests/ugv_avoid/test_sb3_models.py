"""sb3:PATH: any stable-baselines3 / sb3-contrib zip acts exactly as SB3's own loader makes it act, read as data.

SB3's `Algorithm.load` is the oracle here (on files this test wrote itself); the loader under test never
unpickles, and hostile files are refused without running anything.
"""

import base64
import io
import json
import os
import pickle
import zipfile

import gymnasium as gym
import numpy as np
import pytest
import sb3_contrib as contrib  # the dev extra installs both
import stable_baselines3 as sb3
import torch

import ugv_gym  # noqa: F401  (registers UGVAvoid-v0)
from ugv_avoid import sb3_convert
from ugv_avoid.controllers import make_controller
from ugv_avoid.sb3_models import SB3Controller, describe, pickled_global


ALGORITHMS = {
    "PPO": (sb3.PPO, "MlpPolicy", {"n_steps": 16, "batch_size": 16, "policy_kwargs": {"net_arch": [16, 16],
                                                                                        "activation_fn": torch.nn.ReLU}}),
    "A2C": (sb3.A2C, "MlpPolicy", {"n_steps": 8}),
    "SAC": (sb3.SAC, "MlpPolicy", {"policy_kwargs": {"net_arch": [32, 32]}}),
    "TD3": (sb3.TD3, "MlpPolicy", {}),
    "RecurrentPPO": (contrib.RecurrentPPO, "MlpLstmPolicy", {"n_steps": 16, "batch_size": 16,
                                                             "policy_kwargs": {"lstm_hidden_size": 8, "net_arch": [16]}}),
}


@pytest.fixture(scope="module")
def env():
    environment = gym.make("UGVAvoid-v0", scenario="random")
    yield environment
    environment.close()


@pytest.fixture(scope="module")
def observations(env):
    """Real observations of one short random rollout, plus its episode starts."""
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=3)
    rows, starts = [obs], [True]
    for _ in range(24):
        obs, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 1).astype(np.float32))
        if terminated or truncated:
            obs, _ = env.reset(seed=int(rng.integers(1000)))
        rows.append(obs)
        starts.append(bool(terminated or truncated))
    return np.array(rows), np.array(starts)


@pytest.fixture(scope="module")
def zips(tmp_path_factory, env):
    folder = tmp_path_factory.mktemp("sb3")
    paths = {}
    for name, (cls, policy, kwargs) in ALGORITHMS.items():
        model = cls(policy, env, seed=1, device="cpu", **kwargs)
        (folder / name).mkdir()
        paths[name] = folder / name / "model.zip"
        model.save(paths[name])
    return paths


def sb3_actions(algorithm, path, observations, starts):
    model = ALGORITHMS[algorithm][0].load(path, device="cpu")
    state, actions = None, []
    for obs, start in zip(*[observations, starts]):
        action, state = model.predict(obs, state=state, episode_start=np.array([start]), deterministic=True)
        actions.append(action)
    return np.array(actions)


def our_actions(controller, observations, starts):
    state, actions = None, []
    for obs, start in zip(observations, starts):
        action, state = controller.predict(obs, state=state, episode_start=np.array([start]), deterministic=True)
        actions.append(action)
    return np.array(actions)


@pytest.mark.parametrize("algorithm", list(ALGORITHMS))
def test_every_algorithm_acts_as_sb3_loads_it(algorithm, zips, env, observations):
    controller = make_controller(f"sb3:{zips[algorithm]}", env)
    assert isinstance(controller, SB3Controller)
    ours = our_actions(controller, *observations)
    theirs = sb3_actions(algorithm, zips[algorithm], *observations)
    assert ours.shape == theirs.shape == (len(observations[0]), 1)
    np.testing.assert_array_equal(ours, theirs)
    assert np.ptp(ours) > 0  # the actions depend on the observation: the weights were loaded, not left at zero


def test_recurrent_state_is_carried_and_reset_at_episode_start(zips, env, observations):
    controller = SB3Controller(zips["RecurrentPPO"], env)
    obs, _ = observations
    # The same observation gives another action once the LSTM state has moved, and the first one again after a reset.
    first, state = controller.predict(obs[0], episode_start=np.array([True]))
    for row in obs[1:8]:
        _, state = controller.predict(row, state=state, episode_start=np.array([False]))
    later, state = controller.predict(obs[0], state=state, episode_start=np.array([False]))
    again, _ = controller.predict(obs[0], state=state, episode_start=np.array([True]))
    assert not np.array_equal(first, later)
    np.testing.assert_array_equal(first, again)


def test_vecnormalize_statistics_converted_from_the_pickle_are_applied(tmp_path, env, observations):
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    venv = VecNormalize(DummyVecEnv([lambda: gym.make("UGVAvoid-v0", scenario="random")]), norm_reward=False, clip_obs=5.0)
    venv.reset()
    for _ in range(30):
        venv.step(np.array([[0.3]], dtype=np.float32))
    model = sb3.SAC("MlpPolicy", venv, seed=2, device="cpu")
    model.save(tmp_path / "sac.zip")
    venv.save(str(tmp_path / "vecnormalize.pkl"))
    # The pickle beside the zip is refused, naming the converter.
    with pytest.raises(ValueError, match=r"vecnormalize\.pkl: VecNormalize statistics as a pickle.*ugv-convert-sb3"):
        SB3Controller(tmp_path / "sac.zip", env)
    assert sb3_convert.main([str(tmp_path / "vecnormalize.pkl")]) == 0
    controller = SB3Controller(tmp_path / "sac.zip", env)
    assert controller.statistics_path == tmp_path / "vecnormalize.npz"
    obs, starts = observations
    oracle = sb3.SAC.load(tmp_path / "sac.zip", device="cpu")
    loaded = VecNormalize.load(str(tmp_path / "vecnormalize.pkl"), DummyVecEnv([lambda: gym.make("UGVAvoid-v0")]))
    expected = np.array([oracle.predict(loaded.normalize_obs(o), deterministic=True)[0] for o in obs])
    np.testing.assert_array_equal(our_actions(controller, obs, starts), expected)
    venv.close()
    loaded.close()


def _rewrite_data(source, target, edit):
    with zipfile.ZipFile(source) as archive:
        entries = {name: archive.read(name) for name in archive.namelist()}
    data = json.loads(entries["data"])
    edit(data, entries)
    entries["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(target, "w") as archive:
        for name, content in entries.items():
            archive.writestr(name, content)
    return target


class _Boom:
    """Unpickling this would create a file: the proof that a loader ran code."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (open, (self.marker, "w"))


def test_a_custom_policy_class_is_refused_without_running_it(zips, tmp_path):
    marker = tmp_path / "ran"
    blob = base64.b64encode(pickle.dumps(_Boom(str(marker)))).decode()
    path = _rewrite_data(zips["PPO"], tmp_path / "custom.zip",
                         lambda data, _: data["policy_class"].update({":serialized:": blob}))
    with pytest.raises(ValueError, match=r"custom\.zip: policy_class: not a reference to a stable-baselines3 policy"):
        describe(path)
    assert not marker.exists()
    assert pickled_global(blob) is None
    other = base64.b64encode(pickle.dumps(os.system)).decode()
    path = _rewrite_data(zips["PPO"], tmp_path / "other.zip", lambda data, _: data["policy_class"].update({":serialized:": other}))
    with pytest.raises(ValueError, match=r"policy_class: (posix|os)\.system is not one of the policies rebuilt here"):
        describe(path)


def test_refusals_name_the_file_and_the_field(zips, tmp_path, env):
    unknown = _rewrite_data(zips["SAC"], tmp_path / "kw.zip", lambda data, _: data["policy_kwargs"].update({"callback": 1}))
    with pytest.raises(ValueError, match=r"kw\.zip: policy_kwargs\.callback: unknown policy setting"):
        describe(unknown)
    activation = _rewrite_data(zips["PPO"], tmp_path / "act.zip",
                               lambda data, _: data["policy_kwargs"].update({"activation_fn": "<class 'os.system'>"}))
    with pytest.raises(ValueError, match=r"act\.zip: policy_kwargs\.activation_fn: .*not one of the classes rebuilt here"):
        describe(activation)

    def hostile_weights(data, entries):
        buffer = io.BytesIO()
        torch.save({"x": _Boom(str(tmp_path / "ran"))}, buffer)
        entries["policy.pth"] = buffer.getvalue()

    weights = _rewrite_data(zips["TD3"], tmp_path / "weights.zip", hostile_weights)
    with pytest.raises(ValueError, match=r"weights\.zip: policy\.pth: not loadable as weights only"):
        SB3Controller(weights, env)
    assert not (tmp_path / "ran").exists()
    (tmp_path / "notzip.zip").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match=r"notzip\.zip: not a zip file"):
        SB3Controller(tmp_path / "notzip.zip", env)
    wrong = gym.make("UGVAvoid-v0", step_length_action=True)
    with pytest.raises(ValueError, match=r"the model takes 6 observations and gives 1 action\(s\); this env has 6 and 2"):
        SB3Controller(zips["SAC"], wrong)
    wrong.close()


def test_the_converter_reads_a_hostile_pickle_as_data(tmp_path, capsys):
    marker = tmp_path / "ran"
    (tmp_path / "vecnormalize.pkl").write_bytes(pickle.dumps({"obs_rms": _Boom(str(marker))}))
    assert sb3_convert.main([str(tmp_path / "vecnormalize.pkl")]) == 2
    assert "expected VecNormalize statistics" in capsys.readouterr().err
    assert not marker.exists() and not (tmp_path / "vecnormalize.npz").exists()
