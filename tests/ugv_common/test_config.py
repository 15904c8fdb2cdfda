"""ugv_common: one config machinery, one phrase for unknown names, the shipped files, optional packages."""

from dataclasses import dataclass, field
from pathlib import Path

import pytest

from ugv_common.config import ConfigError, check_choice, check_keys, from_dict, unknown
from ugv_common.optional import MissingDependency, require
from ugv_common.resources import config_path, model_path, preset_file, preset_names


@dataclass(frozen=True)
class Inner:
    a: int = 1
    b: str = "x"


@dataclass(frozen=True)
class Outer:
    inner: Inner = field(default_factory=lambda: Inner(a=5))
    name: str = "outer"


def test_one_phrase_for_every_unknown_name():
    assert unknown("value", "papr", ["paper", "adam"]) == "unknown value 'papr' (did you mean 'paper'?); choose from ['paper', 'adam']"
    with pytest.raises(ConfigError, match=r"^mode: unknown value 'fats'.*\(did you mean 'fast'\?\); choose from \['fast', 'slow'\]$"):
        check_choice("mode", "fats", ("fast", "slow"))
    with pytest.raises(ConfigError, match=r"^table\.yaml: unknown key 'sigma7' \(did you mean 'sigma2'\?\); known keys: \['sigma1', 'sigma2'\]$"):
        check_keys("table.yaml", ["sigma1", "sigma7"], ["sigma1", "sigma2"])
    # Nested keys: the suggestion is found among the field names and written with the prefix.
    with pytest.raises(ConfigError, match=r"unknown config key 'inner\.aa' \(did you mean 'inner\.a'\?\); known keys: \['a', 'b'\]"):
        from_dict(Outer, {"inner": {"aa": 2}})


def test_a_nested_mapping_changes_the_fields_default_key_by_key():
    assert from_dict(Outer, {"inner": {"b": "y"}}) == Outer(inner=Inner(a=5, b="y"))
    assert from_dict(Outer, {}) == Outer()


def test_a_preset_key_starts_from_the_shipped_preset():
    from fnn_torch.training import TrainingConfig

    paper = from_dict(TrainingConfig, {"preset": "paper", "epochs": 9})
    assert (paper.optimizer, paper.learning_rate, paper.epochs) == ("sgd", 0.001, 9)
    with pytest.raises(ConfigError, match=r"^preset: unknown fit preset 'papr' \(did you mean 'paper'\?\); presets: \['adam', 'paper'\]"):
        from_dict(TrainingConfig, {"preset": "papr"})


def test_shipped_files_resolve_by_name_and_user_files_by_path(tmp_path):
    assert preset_names("faults") == ["harsh", "ir_dead", "mild", "none", "us_dead"]
    assert preset_file("faults", "mild", "faults", "fault") == config_path("faults", "mild.yaml")
    mine = tmp_path / "mine.yaml"
    assert preset_file("faults", str(mine), "faults", "fault") == mine  # a path is the user's, read as given
    assert model_path("fnn", "model.pt").is_file() and config_path("fnn", "rules_160.csv").is_file()
    with pytest.raises(ConfigError, match=r"faults: unknown fault preset 'mld' \(did you mean 'mild'\?\)"):
        preset_file("faults", "mld", "faults", "fault")
    # A name is looked up among the presets only: it cannot reach outside the folder.
    with pytest.raises(ConfigError, match="unknown fault preset '../env/default'"):
        preset_file("faults", "../env/default", "faults", "fault")
    assert isinstance(config_path(), Path)


def test_a_missing_optional_package_names_its_extra(monkeypatch):
    from ugv_common import optional

    monkeypatch.setattr(optional, "is_installed", lambda module: False)
    with pytest.raises(MissingDependency) as error:
        require("moviepy", "video", "--record")
    assert isinstance(error.value, ImportError) and isinstance(error.value, ConfigError)
    assert str(error.value) == "--record needs the moviepy package: pip install 'ugv-avoid[video]' (or pip install moviepy)"
