"""--env-config and --set env.KEY=VALUE on the training CLIs: merged into the config's env, checked up front."""

import pytest

from ugv_avoid import train_fnn, train_ppo
from ugv_avoid.cli import load_config


@pytest.mark.parametrize("config_class, default", [(train_fnn.TrainFNNConfig, train_fnn.DEFAULT_CONFIG),
                                                     (train_ppo.PPOTrainConfig, train_ppo.DEFAULT_CONFIG)])
def test_env_config_merges_into_the_env_and_set_applies_after_it(config_class, default, tmp_path):
    env_file = tmp_path / "env.yaml"
    env_file.write_text("sensors: ideal\nbody: circle\nreward: {goal: 4.0}\n")
    config = load_config(config_class, default, ["env.body_radius_m=0.15", "env.reward.step=-0.02"], env_config=env_file)
    assert (config.env.sensors, config.env.body, config.env.body_radius_m) == ("ideal", "circle", 0.15)
    assert (config.env.reward.goal, config.env.reward.step) == (4.0, -0.02)
    assert config.env.scenario == "random"  # the training config's own env keys stay
    preset = load_config(config_class, default, ["env.body=rectangle"], env_config="paper_conditions")
    assert (preset.env.sensors, preset.env.fusion, preset.env.body) == ("ideal", "paper", "rectangle")


@pytest.mark.parametrize("main, prog", [(train_fnn.main, "train-fnn"), (train_ppo.main, "train-ppo")])
@pytest.mark.parametrize("args, message", [
    (["--env-config", "paper_conditons"], r"unknown env preset 'paper_conditons' \(did you mean 'paper_conditions'\?\)"),
    (["--env-config", "/no/such/env.yaml"], r"cannot read config file"),
    (["--set", "env.sensor=ideal"], r"sensor"),
])
def test_bad_env_settings_exit_2_with_one_line_before_any_work(main, prog, args, message, tmp_path, capsys):
    import re

    assert main([*args, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith(f"{prog}: error:"), err
    assert re.search(message, err), err
    assert not any(tmp_path.iterdir())
