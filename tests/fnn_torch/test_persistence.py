"""save()/load(): identical outputs, a readable YAML twin, clear errors, atomic writes."""

import os

import numpy as np
import pytest
import torch
import yaml

from fnn_torch import PARAMETER_NAMES, FuzzyNeuralNetwork, RuleBase
from fnn_torch.atomic import atomic_write_text


@pytest.mark.parametrize("options", [{}, {"consequents": "per_rule"}, {"triangle": "literal", "distance_unit": "mm"},
                                     {"dtype": torch.float64}])
def test_save_then_load_gives_identical_outputs(tmp_path, draw_observations, options):
    model = FuzzyNeuralNetwork.from_table3(**options)
    generator = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for parameter in model.parameters():
            parameter.add_(torch.rand(parameter.shape, generator=generator, dtype=parameter.dtype))
    yaml_path = model.save(tmp_path / "model.pt")
    loaded = FuzzyNeuralNetwork.load(tmp_path / "model.pt")
    assert yaml_path == tmp_path / "model.yaml" and loaded.options() == model.options()
    observations = draw_observations(500, seed=1)
    inputs = torch.from_numpy(observations).to(model.c11.dtype)
    assert torch.equal(loaded(inputs), model(inputs))
    assert np.array_equal(loaded.predict(observations)[0], model.predict(observations)[0])
    assert loaded.c11.dtype == model.c11.dtype


def test_the_yaml_twin_holds_the_table_layout_and_the_rule_fingerprint(tmp_path, rule_base):
    model = FuzzyNeuralNetwork.from_table3()
    document = yaml.safe_load(model.save(tmp_path / "model.pt").read_text())
    assert list(document["parameters"]) == list(PARAMETER_NAMES)
    assert document["parameters"]["c61"] == pytest.approx(-80.6)
    assert document["rule_base_sha256"] == rule_base.fingerprint
    assert (document["consequents"], document["triangle"], document["distance_unit"]) == ("shared", "half_width", "cm")
    per_rule = FuzzyNeuralNetwork.from_table2(consequents="per_rule")
    document = yaml.safe_load(per_rule.save(tmp_path / "per_rule.pt").read_text())
    assert len(document["rule_outputs"]) == 160 and "w1" not in document["parameters"]
    assert document["rule_outputs"][0] == {"rule": str(rule_base[0]), "TG_deg": -80.0}


def test_loading_with_another_rule_base_is_refused(tmp_path):
    FuzzyNeuralNetwork.from_table2().save(tmp_path / "model.pt")
    rows = [(*rule.antecedent, rule.deflection) for rule in RuleBase.load()]
    rows[0] = (*rows[0][:6], "TR")
    other = RuleBase(rows)
    with pytest.raises(ValueError, match="saved with the rule base sha256 .* pass rule_base="):
        FuzzyNeuralNetwork.load(tmp_path / "model.pt", rule_base=other)


def test_a_checkpoint_whose_shapes_do_not_fit_is_refused(tmp_path):
    path = tmp_path / "model.pt"
    FuzzyNeuralNetwork.from_table2(consequents="per_rule").save(path)
    checkpoint = torch.load(path, weights_only=True)
    checkpoint["state_dict"]["rule_outputs"] = torch.zeros(5)
    torch.save(checkpoint, path)
    with pytest.raises(ValueError, match=r"state_dict\.rule_outputs: shape \(5,\), expected \(160,\)"):
        FuzzyNeuralNetwork.load(path)
    checkpoint["options"]["consequents"] = "shared"
    torch.save(checkpoint, path)
    with pytest.raises(ValueError, match=r"state_dict: parameters do not fit the model \(missing \['w1', 'w2', 'w3', 'w4', 'w5'\], unexpected \['rule_outputs'\]\)"):
        FuzzyNeuralNetwork.load(path)
    torch.save({"weights": torch.zeros(3)}, path)
    with pytest.raises(ValueError, match="not a FuzzyNeuralNetwork checkpoint"):
        FuzzyNeuralNetwork.load(path)
    with pytest.raises(ValueError, match="give the checkpoint path"):
        FuzzyNeuralNetwork.from_table2().save(tmp_path / "model.yaml")


def test_writes_are_atomic_and_leave_no_temporary_files(tmp_path, monkeypatch):
    model = FuzzyNeuralNetwork.from_table2()
    model.save(tmp_path / "model.pt")
    model.save(tmp_path / "model.pt")  # overwriting is fine
    assert sorted(os.listdir(tmp_path)) == ["model.pt", "model.yaml"]
    before = (tmp_path / "model.pt").read_bytes()

    def failing_replace(source, destination):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", failing_replace)
    with pytest.raises(OSError, match="disk full"):
        FuzzyNeuralNetwork.from_table3().save(tmp_path / "model.pt")
    with pytest.raises(OSError, match="disk full"):
        atomic_write_text(tmp_path / "new.txt", "text")
    assert sorted(os.listdir(tmp_path)) == ["model.pt", "model.yaml"]
    assert (tmp_path / "model.pt").read_bytes() == before
