"""What every CLI shares: --version, --config / --set, and errors that name where a bad key was written."""

import re

import pytest

from ugv_avoid import benchmark, demo, export_cli, replay, train_fnn, train_ppo
from ugv_avoid.cli import load_config, load_env_settings
from ugv_common import __version__
from ugv_common.config import ConfigError

CLIS = {"train-fnn": train_fnn.main, "train-ppo": train_ppo.main, "ugv-benchmark": benchmark.main,
        "export-fnn": export_cli.main, "ugv-replay": replay.main, "python -m ugv_gym": demo.main}


@pytest.mark.parametrize("prog", CLIS)
def test_every_cli_prints_its_version(prog, capsys):
    with pytest.raises(SystemExit) as exit_info:
        CLIS[prog](["--version"])
    assert exit_info.value.code == 0
    assert capsys.readouterr().out.strip() == f"{prog} {__version__}"


@pytest.mark.parametrize("prog", CLIS)
def test_every_cli_takes_config_and_set(prog, capsys):
    with pytest.raises(SystemExit):
        CLIS[prog](["--help"])
    text = capsys.readouterr().out
    assert "--config PRESET|YAML" in text and "--set KEY=VALUE" in text


def test_a_bad_set_key_is_a_set_error_and_a_bad_file_key_names_the_file(tmp_path):
    good = tmp_path / "good.yaml"
    good.write_text("train_fields: 3\n")
    with pytest.raises(ConfigError, match=r"^--set train_feilds=3: unknown config key 'train_feilds' "
                                          r"\(did you mean 'train_fields'\?\)"):
        load_config(train_fnn.TrainFNNConfig, good, ["train_feilds=3"])
    bad = tmp_path / "bad.yaml"
    bad.write_text("train_feilds: 3\n")
    with pytest.raises(ConfigError, match=rf"^{re.escape(str(bad))}: unknown config key 'train_feilds'"):
        load_config(train_fnn.TrainFNNConfig, bad, ["seed=1"])
    # The --set that breaks the config is named, even when an earlier one was fine.
    with pytest.raises(ConfigError, match=r"^--set train_fields=0: train_fields: must be >= 1"):
        load_config(train_fnn.TrainFNNConfig, good, ["seed=2", "train_fields=0"])
    # A --set may repair the file: only the combination counts.
    bad.write_text("train_fields: 0\n")
    assert load_config(train_fnn.TrainFNNConfig, bad, ["train_fields=5"]).train_fields == 5


def test_config_takes_a_shipped_name_or_a_path():
    assert load_config(train_fnn.TrainFNNConfig, "train_fnn_design").search_generations == 8
    assert load_config(train_fnn.TrainFNNConfig, "train_fnn_shipped").preset == "sensed"
    with pytest.raises(ConfigError, match=r"--config: unknown config preset 'train_fnn_shiped' \(did you mean "
                                          r"'train_fnn_shipped'\?\)"):
        load_config(train_fnn.TrainFNNConfig, "train_fnn_shiped")
    env = load_env_settings("heading", ["sensors=ideal"])
    assert env.goal_mode == "heading" and env.sensors == "ideal"
    with pytest.raises(ConfigError, match=r"^--set sensors=perfect: sensors: unknown value 'perfect'"):
        load_env_settings("default", ["sensors=perfect"])


def test_a_malformed_set_is_named_once(tmp_path):
    with pytest.raises(ConfigError, match=r"^--set 'seed': expected key=value$"):
        load_env_settings("default", ["seed"])
