"""scripts/bench_teacher.py: the teacher decides alike with and without scoring its candidates, the same on a
rerun, and the script prints one row per mode and round."""

from ugv_avoid import seeds


def test_scoring_changes_no_decision_and_a_rerun_repeats_every_digest(load_script, capsys):
    script = load_script("bench_teacher")
    fields = seeds.take(seeds.VALIDATION, 1, 0)  # the field main() drives with --fields 1
    plain = script.drive(fields, score=False)
    scored = script.drive(fields, score=True)
    assert len(plain[0]) == len(scored[0]) > 10  # one timing per decision, the same decisions
    assert plain[1] == scored[1] and plain[2] == "-" and scored[2] != "-"
    assert script.drive(fields, score=True)[1:] == scored[1:]
    assert script.main(["--fields", "1", "--rounds", "1"]) == 0
    rows = [line.split() for line in capsys.readouterr().out.splitlines() if line.strip().startswith("1 ")]
    assert [row[1] for row in rows] == ["plain", "scored"] and rows[0][5] == rows[1][5] == plain[1]
