"""Table 2 / Table 3 presets: verbatim values, the paper's layout, checked input."""

import pytest
import yaml

from fnn_torch import PARAMETER_NAMES, FuzzyParameters

TABLE_3_TEXT = """\
weight    value  weight    value  weight    value  weight    value  weight    value
c11        9.95  c12       90.04  c21        9.91  c22       90.10  c31        9.90
c32       90.10  c41        9.91  c42       90.10  c51        9.91  c52       90.10
c61      -80.60  c62      -40.60  c63       -0.50  c64       40.50  c65       80.60
sigma1    80.90  sigma2    80.19  sigma3    80.20  sigma4    80.19  sigma5    80.50
sigma6    40.00  w1       -79.50  w2       -39.50  w3        -0.50  w4        39.50
w5        80.00"""


def test_table2_preset_is_the_papers_table_2():
    values = FuzzyParameters.table2().values
    assert list(values) == list(PARAMETER_NAMES) and len(values) == 26
    assert [values[f"c{i}1"] for i in range(1, 6)] == [10.0] * 5
    assert [values[f"c{i}2"] for i in range(1, 6)] == [90.0] * 5
    assert [values[f"c6{k}"] for k in range(1, 6)] == [-80.0, -40.0, 0.0, 40.0, 80.0]
    assert [values[f"sigma{i}"] for i in range(1, 7)] == [80.0] * 5 + [40.0]
    assert [values[f"w{k}"] for k in range(1, 6)] == [-80.0, -40.0, 0.0, 40.0, 80.0]


def test_table3_preset_is_verbatim_with_its_likely_typos_and_prints_like_the_paper():
    parameters = FuzzyParameters.table3()
    assert parameters.values["sigma1"] == 80.9 and parameters.values["sigma5"] == 80.5
    assert parameters.to_table() == TABLE_3_TEXT
    assert parameters.bearing_width == 40.0
    assert list(parameters.output_centres) == [-79.5, -39.5, -0.5, 39.5, 80.0]


def write(tmp_path, mapping):
    path = tmp_path / "parameters.yaml"
    path.write_text(yaml.safe_dump(mapping))
    return path


def test_a_misspelt_missing_or_bad_value_is_named(tmp_path):
    values = dict(FuzzyParameters.table2().values)
    values["sigma7"] = values.pop("sigma6")
    with pytest.raises(ValueError, match=r"parameters\.yaml: fuzzy parameters: unknown key 'sigma7' \(did you mean"):
        FuzzyParameters.load(write(tmp_path, values))
    values = dict(FuzzyParameters.table2().values)
    del values["w3"]
    with pytest.raises(ValueError, match="missing w3"):
        FuzzyParameters(values)
    with pytest.raises(ValueError, match=r"width sigma2 must be > 0, got -1\.0"):
        FuzzyParameters({**FuzzyParameters.table2().values, "sigma2": -1.0})
    with pytest.raises(ValueError, match="c11 must be finite"):
        FuzzyParameters({**FuzzyParameters.table2().values, "c11": float("nan")})
    with pytest.raises(ValueError, match="c11 must be a number"):
        FuzzyParameters({**FuzzyParameters.table2().values, "c11": "ten"})
    with pytest.raises(ValueError, match="expected a mapping"):
        FuzzyParameters.load(write(tmp_path, [1, 2, 3]))
    with pytest.raises(FileNotFoundError, match="presets are table2, table3"):
        FuzzyParameters.load("table4")


def test_parameters_are_read_only():
    parameters = FuzzyParameters.table2()
    with pytest.raises(TypeError):
        parameters.values["c11"] = 0.0
    with pytest.raises(ValueError):
        parameters.near_centres[0] = 0.0
