"""A setting that is accepted is never silently ignored: every env key of train-fnn's and train-ppo's configs
reaches the envs they build, and both train on a user's own layouts.

Each EnvConfig leaf gets a valid non-default value; the training config must hand exactly that to the env
(no key dropped or overridden, as `scenario` once was). Then tiny real runs record every env they build.
"""

import dataclasses
import json

import pytest

from ugv_avoid import train_fnn, train_ppo
from ugv_avoid.cli import load_config
from ugv_avoid.evaluation import make_env
from ugv_common.config import ConfigError, to_dict
from ugv_gym import env as env_module
from ugv_gym.env_config import EnvConfig
from ugv_gym.vector_env import UGVAvoidVectorEnv

LAYOUT = """\
field: {{width: 3.0, height: 3.0}}
start: {{x: 0.4, y: 0.4, heading_deg: 45}}
goal: {{x: 2.6, y: 2.6}}
obstacles:
  - {{type: circle, center: [{x}, 1.5], radius: 0.25}}
"""
# Candidate values for the string settings (the numbers, lists and booleans are changed generically), and
# the settings one needs beside it to be valid (heading mode has no goal point for a geodesic progress).
STRING_VALUES = {"sensors": ["ideal"], "fusion": ["paper"], "faults": ["mild"], "on_collision": ["continue"],
                 "goal_mode": ["heading"], "reward.progress_metric": ["geodesic", "euclidean"], "body": ["circle"],
                 "body_radius_m": [0.2], "observation": ["standard", "memory"]}
# Heading mode has no goal point, which the geodesic progress and the route observation (train-fnn's) need.
COMPANIONS = {"goal_mode": {"reward.progress_metric": "euclidean", "observation": "memory"}}
DEFAULT_CONFIGS = {train_fnn.TrainFNNConfig: train_fnn.DEFAULT_CONFIG, train_ppo.PPOTrainConfig: train_ppo.DEFAULT_CONFIG}


@pytest.fixture(scope="module")
def layouts(tmp_path_factory):
    folder = tmp_path_factory.mktemp("my_layouts")
    for name, x in (("left", 1.2), ("right", 1.8)):
        (folder / f"{name}.yaml").write_text(LAYOUT.format(x=x))
    return folder


def leaves(data, prefix=()):
    for key, value in data.items():
        if isinstance(value, dict):
            yield from leaves(value, prefix + (key,))
        else:
            yield prefix + (key,), value


def nested(path, value):
    for key in reversed(path):
        value = {key: value}
    return value


def env_sets(path, value):
    """The --set overrides that give env.PATH this value (and its companions)."""
    pairs = {".".join(path): value, **COMPANIONS.get(".".join(path), {})}
    return [f"env.{key}={json.dumps(item)}" for key, item in pairs.items()]


def candidates(path, default, layouts):
    name = ".".join(path)
    if name == "scenario":
        return [str(layouts)]
    if name in STRING_VALUES:
        return STRING_VALUES[name]
    if isinstance(default, bool):
        return [not default]
    if isinstance(default, (int, float)):
        values = [default * 1.25, default * 0.8, default + 1, default - 1, default + 2, 0.5] if default else [0.05, 1, 0.5]
        return [int(round(v)) if isinstance(default, int) else float(v) for v in values]
    if isinstance(default, list):
        values = [[v * 1.1 for v in default], [v * 0.9 for v in default], [default[0], default[-1] + 1]]
        return [[type(d)(round(v) if isinstance(d, int) else v) for d, v in zip(default, c)] for c in values]
    return []


def every_key(config_class, layouts):
    """(leaf path, a valid value other than the training config's own) for every EnvConfig leaf."""
    base = to_dict(load_config(config_class, DEFAULT_CONFIGS[config_class]).env)
    changes, unknown = [], []
    for path, default in leaves(base):
        for candidate in candidates(path, default, layouts):
            if candidate == default:
                continue
            try:
                load_config(config_class, DEFAULT_CONFIGS[config_class], env_sets(path, candidate))
            except (ConfigError, ValueError):
                continue
            changes.append((path, candidate))
            break
        else:
            unknown.append(".".join(path))
    assert not unknown, f"no test value for the env keys {unknown}: add one to STRING_VALUES"
    return changes


def get(data, path):
    for key in path:
        data = data[key]
    return data


@pytest.mark.parametrize("config_class", list(DEFAULT_CONFIGS), ids=["train-fnn", "train-ppo"])
def test_every_env_key_of_a_training_config_reaches_the_env(config_class, layouts):
    changes = every_key(config_class, layouts)
    assert len(changes) == len(list(leaves(to_dict(EnvConfig()))))  # nothing skipped
    for path, value in changes:
        # The way a user sets it: --set env.KEY=VALUE on the shipped config.
        config = load_config(config_class, DEFAULT_CONFIGS[config_class], env_sets(path, value))
        built = make_env(config.env)  # what the trainers build (evaluation.make_env, datasets, PPO's factories)
        try:
            assert get(to_dict(built.unwrapped.config), path) == value, f"env.{'.'.join(path)} = {value!r} did not reach the env"
        finally:
            built.close()


@pytest.fixture
def built_envs(monkeypatch):
    """The config of every UGVAvoid env built while the test runs, and the layout of every reset."""
    built, layouts_seen = [], []
    original_init, original_reset = env_module.UGVAvoidEnv.__init__, env_module.UGVAvoidEnv.reset

    def init(self, *args, **kwargs):
        original_init(self, *args, **kwargs)
        built.append(self.config)

    def reset(self, *args, **kwargs):
        result = original_reset(self, *args, **kwargs)
        layouts_seen.append(self.layout.name)
        return result

    monkeypatch.setattr(env_module.UGVAvoidEnv, "__init__", init)
    monkeypatch.setattr(env_module.UGVAvoidEnv, "reset", reset)
    # train-fnn collects and selects on the vector env: its config and its robots' layouts count too.
    original_vector_init, original_vector_reset = UGVAvoidVectorEnv.__init__, UGVAvoidVectorEnv.reset

    def vector_init(self, *args, **kwargs):
        original_vector_init(self, *args, **kwargs)
        built.append(self.config)

    def vector_reset(self, *args, **kwargs):
        result = original_vector_reset(self, *args, **kwargs)
        layouts_seen.extend(layout.name for layout in self.layouts if layout is not None)
        return result

    monkeypatch.setattr(UGVAvoidVectorEnv, "__init__", vector_init)
    monkeypatch.setattr(UGVAvoidVectorEnv, "reset", vector_reset)
    return built, layouts_seen


def configured_env(out, pattern, config_class):
    """The EnvConfig a run's config.yaml asks for (a list scenario round-trips through YAML as a tuple)."""
    (run_dir,) = out.glob(pattern)
    return load_config(config_class, run_dir / "config.yaml").env


def test_train_fnn_trains_selects_and_evaluates_on_the_given_layouts(layouts, tmp_path, built_envs):
    env = {"scenario": str(layouts), "sensors": "ideal", "step_length_m": 0.06, "reward.goal": 3.0}
    overrides = [*[f"env.{key}={json.dumps(value)}" for key, value in env.items()], "train_fields=2", "dagger_rounds=1", "dagger_fields=1", "fit.epochs=2",
                 "validation_fields=2", "test_fields=2", "progress=false"]
    assert train_fnn.main(["--out", str(tmp_path), *[f"--set={o}" for o in overrides]]) == 0
    built, seen = built_envs
    expected = configured_env(tmp_path, "fnn-*", train_fnn.TrainFNNConfig)
    assert expected.scenario == str(layouts) and expected.sensors == "ideal" and expected.reward.goal == 3.0
    # The Table 2 comparisons of the held-out evaluation read the observation they were designed for; every
    # other setting of every env is the run's.
    assert built and all(dataclasses.replace(config, observation=expected.observation) == expected for config in built)
    assert {config.observation for config in built} == {expected.observation, "standard"}
    # Expert data, DAgger, selection and the held-out evaluation all ran on the user's two layouts only.
    assert set(seen) == {"left", "right"}


def test_train_ppo_trains_and_validates_on_the_given_layouts(layouts, tmp_path, built_envs):
    env = {"scenario": [str(layouts / "left.yaml"), str(layouts / "right.yaml")], "step_length_m": 0.06}
    overrides = [*[f"env.{key}={json.dumps(value)}" for key, value in env.items()], "total_timesteps=64", "n_envs=2", "n_steps=32", "batch_size=32", "n_epochs=1",
                 "eval_every_steps=64", "eval_episodes=2", "checkpoint_every_steps=64", "progress_bar=false"]
    if "vec_env" in {f.name for f in dataclasses.fields(train_ppo.PPOTrainConfig)}:
        overrides.append("vec_env=dummy")
    assert train_ppo.main(["--out", str(tmp_path), *[f"--set={o}" for o in overrides]]) == 0
    built, seen = built_envs
    # The run's own config (configs/ppo.yaml's reward shaping plus these overrides), as written to config.yaml.
    expected = configured_env(tmp_path, "ppo-*", train_ppo.PPOTrainConfig)
    assert expected.scenario == tuple(env["scenario"]) and expected.step_length_m == 0.06
    assert built and all(config == expected for config in built)
    assert set(seen) == {"left", "right"}
