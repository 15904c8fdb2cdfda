"""Write the 160-rule table ``configs/fnn/rules_160.csv`` from the principle of docs/design.md 5.4.

The paper has 160 rules but prints only 15 (Table 1). This principle reproduces all 15 exactly and fills
in the other 145:

    Steer toward the free sensor direction nearest the goal's bearing. The five sensor directions
    (d1 left ... d5 right) map to the deflections TL, TLF, ST, TRF, TR, i.e. to -80, -40, 0, 40, 80 deg,
    the same centres as the bearing sets L, LF, FR, RF, R. A direction is free when its distance is F.
    On a tie (two free directions equally near), take the side the goal is on, and the right when the goal
    is straight ahead. When no direction is free, TL.

The script refuses to write a table that does not contain Table 1's rows verbatim.

Usage:
    python scripts/generate_rule_base.py            # (re)write configs/fnn/rules_160.csv
    python scripts/generate_rule_base.py --check    # exit 1 if the committed file differs
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from fnn_torch.rules import (
    BEARING_LABELS,
    DEFAULT_RULES_PATH,
    DEFLECTION_LABELS,
    RuleBase,
    all_antecedents,
)

#: Direction of each sensor and centre of each bearing set, in the deflection scale [deg].
SET_CENTRES_DEG = (-80.0, -40.0, 0.0, 40.0, 80.0)

#: The paper's Table 1 (No., d1..d5, theta, TG) with its "LR" written as RF (docs/design.md 5.3).
TABLE_1 = (
    (1, "F", "N", "F", "F", "F", "L", "TL"),
    (2, "F", "N", "F", "F", "F", "LF", "TL"),
    (3, "F", "F", "N", "F", "F", "FR", "TRF"),
    (4, "F", "F", "N", "F", "F", "RF", "TRF"),
    (5, "F", "N", "N", "F", "F", "RF", "TRF"),
    (6, "F", "N", "N", "N", "F", "LF", "TL"),
    (7, "F", "N", "N", "N", "F", "FR", "TR"),
    (8, "F", "F", "N", "N", "N", "L", "TL"),
    (9, "F", "F", "N", "N", "N", "LF", "TLF"),
    (10, "F", "N", "N", "N", "N", "FR", "TL"),
    (11, "F", "N", "N", "N", "N", "RF", "TL"),
    (12, "N", "F", "F", "N", "N", "L", "TLF"),
    (13, "N", "F", "F", "N", "N", "LF", "TLF"),
    (14, "N", "N", "N", "N", "N", "L", "TL"),
    (15, "N", "N", "N", "N", "N", "LF", "TL"),
)

HEADER = """\
# The 160 rules of the fuzzy controller and the FNN: IF d1..d5 (N/F) AND theta THEN TG.
# d1 = left (-90 deg) ... d5 = right (+90 deg); theta sets L, LF, FR (straight ahead), RF, R; TG sets TL .. TR.
# Contains the paper's Table 1 verbatim (its "LR" is RF). Written by scripts/generate_rule_base.py with the
# principle: steer toward the free (F) sensor direction nearest the goal's bearing, sensor directions mapping
# to TL, TLF, ST, TRF, TR; on a tie take the side the goal is on (the right when it is straight ahead);
# when no direction is free, TL. Do not edit by hand: change the generator and rerun it.
"""


def deflection_for(distances: Sequence[str], bearing: str) -> str:
    """The deflection label the principle gives for five N/F labels and a bearing label."""
    goal_deg = SET_CENTRES_DEG[BEARING_LABELS.index(bearing)]
    free = [index for index, label in enumerate(distances) if label == "F"]
    if not free:
        return "TL"
    # Nearest free direction; on a tie the key's second part prefers the goal's side (the right at 0 deg).
    prefer_right = goal_deg >= 0.0
    best = min(
        free,
        key=lambda index: (
            abs(SET_CENTRES_DEG[index] - goal_deg),
            -SET_CENTRES_DEG[index] if prefer_right else SET_CENTRES_DEG[index],
        ),
    )
    return DEFLECTION_LABELS[best]


def generate_rows() -> list[tuple[str, ...]]:
    """All 160 rows (d1..d5, theta, TG) in canonical grid order."""
    return [(*antecedent, deflection_for(antecedent[:5], antecedent[5])) for antecedent in all_antecedents()]


def table_1_mismatches(rule_base: RuleBase) -> list[str]:
    """Table 1 rows that ``rule_base`` does not contain verbatim, as readable lines (empty when all match)."""
    problems = []
    for number, *labels in TABLE_1:
        rule = rule_base.rule_for(labels[:5], labels[5])
        if rule.deflection != labels[6]:
            problems.append(f"Table 1 row {number}: paper says TG is {labels[6]}, table has {rule}")
    return problems


def render(rule_base: RuleBase) -> str:
    """File text: the explanatory comment, then the canonical CSV."""
    return HEADER + rule_base.to_csv()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--output", type=Path, default=DEFAULT_RULES_PATH, help="where to write the table")
    parser.add_argument("--check", action="store_true", help="only compare with the existing file")
    args = parser.parse_args(argv)

    rule_base = RuleBase(generate_rows())
    problems = table_1_mismatches(rule_base)
    if problems:
        print("generate_rule_base: the principle does not reproduce Table 1:", *problems, sep="\n  ", file=sys.stderr)
        return 1
    text = render(rule_base)
    if args.check:
        current = args.output.read_text(encoding="utf-8") if args.output.exists() else None
        if current != text:
            print(f"generate_rule_base: {args.output} is not what the generator writes; rerun it", file=sys.stderr)
            return 1
        print(f"{args.output}: up to date (sha256 {rule_base.fingerprint[:12]})")
        return 0
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(text, encoding="utf-8")
    print(f"wrote {args.output}: {len(rule_base)} rules, all 15 of Table 1 verbatim, sha256 {rule_base.fingerprint[:12]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
