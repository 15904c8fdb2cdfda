"""Write the 160-rule tables ``configs/fnn/rules_<principle>.csv``, one per principle for the unpublished rules.

The paper has 160 rules but prints only 15 (Table 1) and does not say how the other 145 were made. Each
principle below fills them in; every table then holds Table 1's 15 rows verbatim (where a principle would
give a row differently, the paper's row wins and the file's header says which rows were overridden). The
script refuses to write a table that does not contain Table 1's rows verbatim.

Principles (the set centres and the sensor directions share the scale -80, -40, 0, 40, 80 deg: d1 left ..
d5 right map to TL, TLF, ST, TRF, TR, and to the bearing sets L, LF, FR, RF, R; a direction is free when
its distance is F):

* ``nearest_free`` (``rules_160.csv``, the default): steer toward the free sensor direction nearest the
  goal's bearing; on a tie (two free directions equally near), the side the goal is on, the right when
  the goal is straight ahead; when no direction is free, TL. Reproduces all 15 rows of Table 1.
* ``right_tie`` (``rules_right_tie.csv``): the same without the goal-side tie rule: a tie always goes
  right. Reproduces 14 rows (row 2, a tie between TL and ST with the goal left-front, becomes ST). The
  tie rules "the larger turn, then the right" or "the outer direction" give exactly ``nearest_free``'s
  160 rules, so they are no separate principle.
* ``free_side`` (``rules_free_side.csv``): steer to the goal's own direction when it is free; otherwise
  to the side (d1-d2 or d4-d5) with more free sensors, to its free direction nearest the goal; equal
  counts fall back to ``nearest_free``. Reproduces 14 rows (row 2 would turn right, TRF, toward the
  two free right sensors).
* ``expert_fit`` (``rules_expert_fit.csv``): fitted to the planning expert's deflections: each rule takes
  the output set whose centre is nearest the expert's mean deflection over the samples where it fires
  (weighted by its normalised firing strength, Eq. 12, with the Table 2 memberships). The data are
  ``EXPERT_FIELDS`` expert runs on random fields from ``seeds.TRAIN`` in the default env. Rules that
  fire on less than ``EXPERT_MIN_WEIGHT`` samples' worth of weight keep ``nearest_free``'s label.

Usage:
    python scripts/generate_rule_base.py                        # (re)write every table
    python scripts/generate_rule_base.py --principle free_side  # one table
    python scripts/generate_rule_base.py --check                # exit 1 if a committed table differs
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fnn_torch.rules import (
    BEARING_LABELS,
    DEFLECTION_LABELS,
    RuleBase,
    all_antecedents,
    rule_base_path,
)

#: Direction of each sensor and centre of each bearing and output set, in the deflection scale [deg].
SET_CENTRES_DEG = (-80.0, -40.0, 0.0, 40.0, 80.0)
LEFT_SENSORS, RIGHT_SENSORS = (0, 1), (3, 4)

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

#: expert_fit: expert runs (random fields from seeds.TRAIN, default env) and the least firing weight
#: (in samples' worth of normalised strength) a rule needs to take the fitted label.
EXPERT_FIELDS = 40
EXPERT_MIN_WEIGHT = 1.0


def _free(distances: Sequence[str]) -> list[int]:
    return [index for index, label in enumerate(distances) if label == "F"]


def _nearest(candidates: Sequence[int], bearing: str, ties_to_goal_side: bool = True) -> str:
    """Deflection label of the candidate direction nearest the goal's bearing set (TL when none)."""
    if not candidates:
        return "TL"
    goal_deg = SET_CENTRES_DEG[BEARING_LABELS.index(bearing)]
    prefer_right = goal_deg >= 0.0 or not ties_to_goal_side
    best = min(candidates, key=lambda index: (
        abs(SET_CENTRES_DEG[index] - goal_deg),
        -SET_CENTRES_DEG[index] if prefer_right else SET_CENTRES_DEG[index],
    ))
    return DEFLECTION_LABELS[best]


def nearest_free(distances: Sequence[str], bearing: str) -> str:
    """The free direction nearest the goal; ties to the goal's side (the right when it is ahead); none: TL."""
    return _nearest(_free(distances), bearing)


def right_tie(distances: Sequence[str], bearing: str) -> str:
    """The free direction nearest the goal; ties always to the right; none: TL."""
    return _nearest(_free(distances), bearing, ties_to_goal_side=False)


def free_side(distances: Sequence[str], bearing: str) -> str:
    """The goal's direction if free; else the side with more free sensors; equal counts: nearest_free."""
    goal_set = BEARING_LABELS.index(bearing)
    if distances[goal_set] == "F":
        return DEFLECTION_LABELS[goal_set]
    left = [i for i in LEFT_SENSORS if distances[i] == "F"]
    right = [i for i in RIGHT_SENSORS if distances[i] == "F"]
    if len(left) != len(right):
        return _nearest(left if len(left) > len(right) else right, bearing)
    return nearest_free(distances, bearing)


# -- expert_fit --------------------------------------------------------------------------------------------
def expert_data(fields: int = EXPERT_FIELDS, progress: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """(n, 6) observations and (n,) expert deflections [deg] from `fields` random TRAIN fields."""
    from ugv_avoid import seeds
    from ugv_avoid.datasets import collect_expert

    dataset = collect_expert(seeds.take(seeds.TRAIN, fields), progress=progress)
    return dataset.observations.astype(np.float64), dataset.labels_deg.astype(np.float64)


def fit_labels(observations: np.ndarray, targets_deg: np.ndarray,
               min_weight: float = EXPERT_MIN_WEIGHT) -> tuple[list[str | None], np.ndarray, np.ndarray]:
    """Per rule (grid order): the output label nearest the firing-weighted mean target, or None when the
    rule's total normalised firing weight is below `min_weight`.

    Returns:
        labels, mean target [deg] and total weight of every rule, each (160,).
    """
    from fnn_torch import FuzzyController

    # The antecedents alone decide the firing strengths; any complete rule base gives the same index arrays.
    controller = FuzzyController.from_table2(and_operator="product")
    strengths = controller.rule_strengths(observations)  # (n, 160)
    totals = strengths.sum(1, keepdims=True)
    normalised = np.divide(strengths, totals, out=np.zeros_like(strengths), where=totals > 0)
    weight = normalised.sum(0)
    mean = np.divide(normalised.T @ targets_deg, weight, out=np.full(weight.shape, np.nan), where=weight > 0)
    centres = np.asarray(SET_CENTRES_DEG)
    labels = [DEFLECTION_LABELS[int(np.argmin(np.abs(centres - m)))] if w >= min_weight else None
              for m, w in zip(mean, weight)]
    return labels, mean, weight


@dataclass(frozen=True)
class Principle:
    """How the 145 unpublished rules are made: a rule function, or (``fitted``) labels from expert data."""

    name: str
    summary: str
    deflection_for: Callable[[Sequence[str], str], str] | None

    @property
    def path(self) -> Path:
        return rule_base_path(self.name)


PRINCIPLES = {
    "nearest_free": Principle(
        "nearest_free",
        "steer toward the free (F) sensor direction nearest the goal's bearing, sensor directions mapping\n"
        "to TL, TLF, ST, TRF, TR; on a tie take the side the goal is on (the right when it is straight ahead);\n"
        "when no direction is free, TL.", nearest_free),
    "right_tie": Principle(
        "right_tie",
        "steer toward the free (F) sensor direction nearest the goal's bearing, sensor directions mapping\n"
        "to TL, TLF, ST, TRF, TR; on a tie always take the right; when no direction is free, TL.", right_tie),
    "free_side": Principle(
        "free_side",
        "steer to the goal's own sensor direction when it is free; otherwise to the side (d1-d2 or d4-d5)\n"
        "with more free sensors, to its free direction nearest the goal; equal counts: the free direction\n"
        "nearest the goal, ties to the goal's side (the right when it is straight ahead); none free: TL.", free_side),
    "expert_fit": Principle(
        "expert_fit",
        f"fitted to the planning expert: each rule takes the output set nearest the expert's mean deflection\n"
        f"where it fires (weighted by its normalised strength, Table 2 memberships), on {EXPERT_FIELDS} random fields\n"
        f"from seeds.TRAIN in the default env; rules with less than {EXPERT_MIN_WEIGHT:g} sample of weight keep nearest_free.",
        None),
}


def generate_rows(principle: str = "nearest_free", fitted: Sequence[str | None] | None = None) -> list[tuple[str, ...]]:
    """All 160 rows (d1..d5, theta, TG) of a principle in canonical grid order, before Table 1 is applied.

    Args:
        principle: a name of :data:`PRINCIPLES`.
        fitted: for ``expert_fit``, the labels of :func:`fit_labels` (None entries keep ``nearest_free``).
    """
    rule = PRINCIPLES[principle].deflection_for
    if rule is None:
        if fitted is None:
            raise ValueError(f"principle {principle!r} needs fitted labels (see fit_labels)")
        return [(*a, label or nearest_free(a[:5], a[5])) for a, label in zip(all_antecedents(), fitted)]
    return [(*antecedent, rule(antecedent[:5], antecedent[5])) for antecedent in all_antecedents()]


def with_table_1(rows: Sequence[tuple[str, ...]]) -> tuple[list[tuple[str, ...]], list[str]]:
    """The rows with Table 1's 15 put in verbatim, and a note for each row the principle gave differently."""
    by_antecedent = {tuple(row[:6]): row for row in rows}
    notes = []
    for number, *labels in TABLE_1:
        antecedent = tuple(labels[:6])
        given = by_antecedent[antecedent][6]
        if given != labels[6]:
            notes.append(f"Table 1 row {number} ({','.join(antecedent)}): the principle gives {given}, the paper {labels[6]}")
            by_antecedent[antecedent] = (*antecedent, labels[6])
    return [by_antecedent[tuple(row[:6])] for row in rows], notes


def table_1_mismatches(rule_base: RuleBase) -> list[str]:
    """Table 1 rows that ``rule_base`` does not contain verbatim, as readable lines (empty when all match)."""
    problems = []
    for number, *labels in TABLE_1:
        rule = rule_base.rule_for(labels[:5], labels[5])
        if rule.deflection != labels[6]:
            problems.append(f"Table 1 row {number}: paper says TG is {labels[6]}, table has {rule}")
    return problems


def render(principle: str, rule_base: RuleBase, notes: Sequence[str]) -> str:
    """File text: the explanatory comment, then the canonical CSV."""
    lines = [
        "The 160 rules of the fuzzy controller and the FNN: IF d1..d5 (N/F) AND theta THEN TG.",
        "d1 = left (-90 deg) ... d5 = right (+90 deg); theta sets L, LF, FR (straight ahead), RF, R; TG sets TL .. TR.",
        f"Contains the paper's Table 1 verbatim (its \"LR\" is RF). Principle {principle!r} for the other 145:",
        *PRINCIPLES[principle].summary.splitlines(),
    ]
    lines += notes or ["The principle itself reproduces all 15 rows of Table 1."]
    lines.append("Written by scripts/generate_rule_base.py; do not edit by hand: change the generator and rerun it.")
    return "".join(f"# {line}\n" for line in lines) + rule_base.to_csv()


def build(principle: str, progress: bool = True) -> tuple[str, RuleBase, list[str]]:
    """The file text, rule base and Table 1 notes of one principle (expert_fit collects its data first)."""
    fitted = fit_labels(*expert_data(progress=progress))[0] if PRINCIPLES[principle].deflection_for is None else None
    rows, notes = with_table_1(generate_rows(principle, fitted))
    rule_base = RuleBase(rows)
    problems = table_1_mismatches(rule_base)
    if problems:  # with_table_1 makes this impossible; kept as the file's guarantee
        raise ValueError("the table does not reproduce Table 1:\n  " + "\n  ".join(problems))
    return render(principle, rule_base, notes), rule_base, notes


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--principle", default="all", choices=["all", *PRINCIPLES],
                        help="which table to write or check (default: all)")
    parser.add_argument("--output", type=Path, default=None,
                        help="where to write the table (one principle only; default configs/fnn/rules_<principle>.csv)")
    parser.add_argument("--check", action="store_true", help="only compare with the existing file(s)")
    args = parser.parse_args(argv)
    names = list(PRINCIPLES) if args.principle == "all" else [args.principle]
    if args.output is not None and len(names) > 1:
        parser.error("--output needs one --principle")
    status = 0
    for name in names:
        text, rule_base, notes = build(name)
        output = args.output or PRINCIPLES[name].path
        if args.check:
            current = output.read_text(encoding="utf-8") if output.exists() else None
            if current != text:
                print(f"generate_rule_base: {output} is not what the generator writes; rerun it", file=sys.stderr)
                status = 1
                continue
            print(f"{output}: up to date (sha256 {rule_base.fingerprint[:12]})")
            continue
        output.parent.mkdir(parents=True, exist_ok=True)
        output.write_text(text, encoding="utf-8")
        differs = sum(a != b for a, b in zip(rule_base, RuleBase.load()))
        print(f"wrote {output}: {len(rule_base)} rules, Table 1 verbatim ({len(notes)} row(s) overridden), "
              f"{differs} differ from rules_160.csv, sha256 {rule_base.fingerprint[:12]}")
    return status


if __name__ == "__main__":
    raise SystemExit(main())
