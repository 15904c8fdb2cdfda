"""The controller registry: the paper's three parameter sets, and rule bases chosen by name."""

import numpy as np
import pytest

from fnn_torch import FuzzyParameters, RuleBase
from ugv_avoid.controllers import make_controller, parse_spec


def test_fnn_table3_holds_the_papers_trained_values_next_to_table2():
    table3 = make_controller("fnn-table3", env=None)
    assert table3.parameter_values() == pytest.approx(dict(FuzzyParameters.table3().values))
    assert make_controller("fnn-table2", env=None).parameter_values() == pytest.approx(dict(FuzzyParameters.table2().values))
    # Table 3 moves the output by a few degrees at most (4.18 deg at d = (90, 10, 0, 0, 100), theta = -40).
    observation = np.array([90.0, 10.0, 0.0, 0.0, 100.0, -40.0])
    difference = table3.deflection_deg(observation[None])[0] - make_controller("fnn-table2", None).deflection_deg(observation[None])[0]
    assert abs(difference) == pytest.approx(4.18, abs=0.01)


@pytest.mark.parametrize("name", ["fuzzy", "fnn-table2", "fnn-table3"])
def test_the_rule_based_controllers_take_a_rule_base_by_name(name):
    default, chosen = make_controller(name, None), make_controller(f"{name}@free_side", None)
    assert default.rule_base == RuleBase.load() and chosen.rule_base == RuleBase.load("free_side")
    # One rule fires alone at each observation. Table 1 row 2 (F,N,F,F,F, LF -> TL) is in both tables;
    # N,N,F,N,F with the goal left is ST for nearest_free, TR for free_side (more free sensors on the right).
    table_1_row_2 = np.array([[100.0, 0.0, 100.0, 100.0, 100.0, -40.0]])
    unpublished = np.array([[0.0, 0.0, 100.0, 0.0, 100.0, -80.0]])
    assert default.deflection_deg(table_1_row_2) == pytest.approx(chosen.deflection_deg(table_1_row_2))
    assert default.deflection_deg(table_1_row_2)[0] < -60.0
    assert default.deflection_deg(unpublished)[0] == pytest.approx(0.0, abs=0.5)
    assert chosen.deflection_deg(unpublished)[0] > 60.0
    assert parse_spec(f"{name}@free_side").rules == "free_side"


@pytest.mark.parametrize("spec, message", [
    ("fnn-tabel3", "unknown controller 'fnn-tabel3'.*did you mean 'fnn-table3'"),
    ("fuzzy@free_sde", "rule base must be one of .*did you mean 'free_side'"),
    ("fnn-paper@free_side", "takes no @RULES"),
    ("fuzzy@/nonexistent/rules.csv", "no rule table /nonexistent/rules.csv"),
    ("fuzzy:x.pt", "takes no path"),
])
def test_bad_specs_are_one_clear_error(spec, message):
    with pytest.raises(ValueError, match=message):
        parse_spec(spec)
