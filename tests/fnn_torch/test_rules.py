"""The 160-rule table: complete, Table 1 verbatim, reproduced by its generator, checked when loaded."""

import importlib.util
import itertools
import sys
from pathlib import Path

import numpy as np
import pytest

from fnn_torch import RuleBase
from fnn_torch.rules import (BEARING_LABELS, COLUMNS, DEFAULT_RULES_PATH, DEFLECTION_LABELS, DISTANCE_LABELS,
                             RULE_BASE_FILES, rule_base_path)

REPO = Path(__file__).resolve().parents[2]

# The paper's Table 1, as printed except that its "LR" is written RF (docs/design.md 5.3).
TABLE_1 = [
    ("F", "N", "F", "F", "F", "L", "TL"),
    ("F", "N", "F", "F", "F", "LF", "TL"),
    ("F", "F", "N", "F", "F", "FR", "TRF"),
    ("F", "F", "N", "F", "F", "RF", "TRF"),
    ("F", "N", "N", "F", "F", "RF", "TRF"),
    ("F", "N", "N", "N", "F", "LF", "TL"),
    ("F", "N", "N", "N", "F", "FR", "TR"),
    ("F", "F", "N", "N", "N", "L", "TL"),
    ("F", "F", "N", "N", "N", "LF", "TLF"),
    ("F", "N", "N", "N", "N", "FR", "TL"),
    ("F", "N", "N", "N", "N", "RF", "TL"),
    ("N", "F", "F", "N", "N", "L", "TLF"),
    ("N", "F", "F", "N", "N", "LF", "TLF"),
    ("N", "N", "N", "N", "N", "L", "TL"),
    ("N", "N", "N", "N", "N", "LF", "TL"),
]


def load_generator():
    spec = importlib.util.spec_from_file_location("generate_rule_base", REPO / "scripts" / "generate_rule_base.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def data_lines() -> list[str]:
    return [line for line in DEFAULT_RULES_PATH.read_text().splitlines() if line and not line.startswith("#")]


def write_table(tmp_path, lines) -> Path:
    path = tmp_path / "rules.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_the_committed_table_has_every_combination_exactly_once(rule_base):
    assert len(rule_base) == 160
    antecedents = {rule.antecedent for rule in rule_base}
    expected = {(*d, b) for d in itertools.product(DISTANCE_LABELS, repeat=5) for b in BEARING_LABELS}
    assert antecedents == expected
    assert {rule.deflection for rule in rule_base} <= set(DEFLECTION_LABELS)


def test_the_committed_table_contains_table_1_verbatim(rule_base):
    for *distances, bearing, deflection in TABLE_1:
        assert rule_base.rule_for(distances, bearing).deflection == deflection, (distances, bearing)
    # And as literal lines of the file, not only after parsing.
    lines = set(data_lines())
    for row in TABLE_1:
        assert ",".join(row) in lines


def test_the_generator_reproduces_table_1_and_writes_the_committed_file(rule_base, tmp_path):
    generator = load_generator()
    generated = RuleBase(generator.generate_rows())
    assert generator.table_1_mismatches(generated) == []
    assert generated.fingerprint == rule_base.fingerprint
    assert generator.main(["--check", "--principle", "nearest_free"]) == 0
    output = tmp_path / "rules.csv"
    assert generator.main(["--principle", "nearest_free", "--output", str(output)]) == 0
    assert output.read_text() == DEFAULT_RULES_PATH.read_text()


@pytest.mark.parametrize("name", sorted(RULE_BASE_FILES))
def test_every_rule_file_is_complete_and_reproduces_table_1(name):
    path = rule_base_path(name)
    assert path.name == RULE_BASE_FILES[name] and path.parent == DEFAULT_RULES_PATH.parent
    rules = RuleBase.load(name)
    assert rules == RuleBase.load(path) and len(rules) == 160
    for *distances, bearing, deflection in TABLE_1:
        assert rules.rule_for(distances, bearing).deflection == deflection, (name, distances, bearing)
    lines = set(line for line in path.read_text().splitlines() if not line.startswith("#"))
    assert all(",".join(row) in lines for row in TABLE_1)


@pytest.mark.parametrize("name", ["right_tie", "free_side"])
def test_the_generator_writes_the_committed_file_of_each_rule_principle(name):
    assert load_generator().main(["--check", "--principle", name]) == 0


@pytest.mark.slow
def test_the_expert_fitted_table_is_reproduced_from_its_training_fields():
    assert load_generator().main(["--check", "--principle", "expert_fit"]) == 0


def test_the_principles_differ_where_the_paper_is_silent(rule_base):
    differing = {name: sum(a != b for a, b in zip(RuleBase.load(name), rule_base)) for name in RULE_BASE_FILES}
    assert differing["nearest_free"] == 0
    assert differing["right_tie"] == 3 and differing["free_side"] == 20
    assert differing["expert_fit"] > 20
    # Each file names the Table 1 rows its principle would have given differently.
    assert "Table 1 row 2 (F,N,F,F,F,LF): the principle gives ST, the paper TL" in rule_base_path("right_tie").read_text()
    assert "Table 1 row 2 (F,N,F,F,F,LF): the principle gives TRF, the paper TL" in rule_base_path("free_side").read_text()


def test_an_unknown_rule_base_name_gets_a_suggestion():
    with pytest.raises(ValueError, match="rule base: unknown value 'free_sde' \\(did you mean 'free_side'\\?\\)"):
        RuleBase.load("free_sde")


def test_the_generator_principles_on_cases_beyond_table_1():
    generator = load_generator()
    nearest_free, right_tie, free_side = generator.nearest_free, generator.right_tie, generator.free_side
    assert nearest_free("FFFFF", "R") == "TR"  # all free: straight to the goal's side
    assert nearest_free("FFFFF", "FR") == "ST"
    assert nearest_free("NNNNN", "R") == "TL"  # nothing free: TL
    assert nearest_free("FNNNN", "R") == "TL"  # only the left is free
    assert nearest_free("NNNNF", "L") == "TR"  # only the right is free
    assert nearest_free("FFNFF", "FR") == "TRF"  # tie at +-40 with the goal ahead: the right
    assert nearest_free("NFNFN", "LF") == "TLF"
    assert nearest_free("FNFNF", "RF") == "TR"  # tie between ST and TR, both 40 deg away: the goal's side
    assert nearest_free("FNFNF", "LF") == "TL"
    assert right_tie("FNFNF", "LF") == "ST"  # the same tie, always to the right
    assert right_tie("FNFNF", "RF") == "TR"
    assert free_side("FNFFF", "LF") == "TRF"  # goal direction blocked: two free on the right beat one on the left
    assert free_side("FNNFF", "L") == "TL"  # the goal's own direction is free: take it
    assert free_side("NFNNF", "FR") == "TLF"  # one free on each side: as nearest_free (-40 is nearer than +80)
    assert free_side("NFNFF", "FR") == "TRF"  # two free on the right: the right, though -40 and +40 tie
def test_rules_read_as_if_then_text(rule_base):
    rule = rule_base.rule_for(("F", "N", "F", "F", "F"), "L")
    assert str(rule) == "IF d1 is F AND d2 is N AND d3 is F AND d4 is F AND d5 is F AND theta is L THEN TG is TL"


def test_rules_are_held_in_grid_order_with_matching_index_arrays(rule_base):
    for position, rule in enumerate(rule_base):
        combination, bearing_set = divmod(position, 5)
        bits = [int(bit) for bit in format(combination, "05b")]
        assert rule.distances == tuple(DISTANCE_LABELS[bit] for bit in bits)
        assert rule.bearing == BEARING_LABELS[bearing_set]
        np.testing.assert_array_equal(rule_base.distance_index[position], [2 * i + bit for i, bit in enumerate(bits)])
        assert rule_base.bearing_index[position] == bearing_set
        assert DEFLECTION_LABELS[rule_base.deflection_index[position]] == rule.deflection


def test_the_fingerprint_ignores_row_order_and_comments_but_not_content(rule_base, tmp_path):
    header, *rows = data_lines()
    rng = np.random.default_rng(0)
    shuffled = [rows[i] for i in rng.permutation(len(rows))]
    path = write_table(tmp_path, ["# a comment", header, "", *shuffled])
    assert RuleBase.load(path).fingerprint == rule_base.fingerprint == RuleBase.load(path).fingerprint
    assert len(rule_base.fingerprint) == 64
    changed = [header, rows[0].replace(",TL", ",TR"), *rows[1:]]
    assert RuleBase.load(write_table(tmp_path, changed)).fingerprint != rule_base.fingerprint


def test_an_unknown_label_is_named_with_its_line(tmp_path):
    header, *rows = data_lines()
    rows[3] = rows[3].replace(",RF,", ",LR,")  # line 5: header is line 1
    path = write_table(tmp_path, [header, *rows])
    with pytest.raises(ValueError, match=r"rules\.csv:5: theta label 'LR' unknown.*writes RF as 'LR'"):
        RuleBase.load(path)
    rows = data_lines()[1:]
    rows[0] = rows[0].replace("N,N,N,N,N,", "N,N,X,N,N,")
    with pytest.raises(ValueError, match=r"rules\.csv:2: d3 label 'X' unknown; known: N, F"):
        RuleBase.load(write_table(tmp_path, [header, *rows]))


def test_a_repeated_combination_is_named_with_both_lines(tmp_path):
    header, *rows = data_lines()
    rows[10] = rows[9]
    with pytest.raises(ValueError, match=r"rules\.csv:12: repeats the rule of .*rules\.csv:11"):
        RuleBase.load(write_table(tmp_path, [header, *rows]))


def test_a_missing_combination_is_named(tmp_path):
    header, *rows = data_lines()
    with pytest.raises(ValueError, match=r"lacks 1 of the 160 combinations, first: d1..d5 = N,N,N,N,N, theta = L"):
        RuleBase.load(write_table(tmp_path, [header, *rows[1:]]))


def test_a_wrong_header_or_row_length_is_named(tmp_path):
    header, *rows = data_lines()
    with pytest.raises(ValueError, match=r"rules\.csv:1: header must be d1,d2,d3,d4,d5,theta,TG"):
        RuleBase.load(write_table(tmp_path, [header.replace("theta", "bearing"), *rows]))
    with pytest.raises(ValueError, match=r"rules\.csv:3: expected 7 fields"):
        RuleBase.load(write_table(tmp_path, [header, rows[0], rows[1] + ",ST", *rows[2:]]))
    with pytest.raises(ValueError, match="empty rule table"):
        RuleBase.load(write_table(tmp_path, ["# nothing"]))


def test_rows_given_in_code_are_named_by_row_number():
    rows = [(*rule.antecedent, rule.deflection) for rule in RuleBase.load()]
    rows[7] = (*rows[7][:6], "LEFT")
    with pytest.raises(ValueError, match=r"row 8: TG label 'LEFT' unknown"):
        RuleBase(rows)
    assert COLUMNS == ("d1", "d2", "d3", "d4", "d5", "theta", "TG")
