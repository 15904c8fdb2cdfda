"""The 160-rule base of the fuzzy controller and the FNN (paper section 3.2.2, Table 1).

Each rule reads ``IF d1 is F AND d2 is N AND ... AND theta is L THEN TG is TL``: one distance set (N or F)
for each of the five sensors, one bearing set, one deflection set. The grid is full, 2^5 x 5 = 160 rules,
each combination exactly once. The tables are data (``configs/fnn/rules_<principle>.csv``, written by
``scripts/generate_rule_base.py``); this module loads and checks them. The paper prints only 15 of the 160
rules (Table 1), so every table holds those 15 verbatim and fills in the other 145 by a named principle
(:data:`RULE_BASE_FILES`); ``nearest_free`` (``rules_160.csv``) is the default.

A :class:`RuleBase` always holds its rules in canonical grid order: rule ``j = 5 * c + k`` has bearing
set ``k`` and distance combination ``c = sum_i a_i * 2**(4 - i)`` with ``a_i = 0`` for N and 1 for F
(d1 the most significant bit). The FNN's factorised forward pass relies on that order.
"""

from __future__ import annotations

import csv
import hashlib
import itertools
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fnn_torch.settings import CONFIG_DIR
from ugv_common.config import check_choice

DISTANCE_NAMES = ("d1", "d2", "d3", "d4", "d5")
BEARING_NAME = "theta"
DEFLECTION_NAME = "TG"
COLUMNS = (*DISTANCE_NAMES, BEARING_NAME, DEFLECTION_NAME)
#: N (near) before F (far): index 0 and 1, as c_i1 and c_i2 in Table 2.
DISTANCE_LABELS = ("N", "F")
#: Left to right, centres -80, -40, 0, 40, 80 deg. "FR" is straight ahead (docs/design.md 5.3).
BEARING_LABELS = ("L", "LF", "FR", "RF", "R")
#: Turn left to turn right, centres -80, -40, 0, 40, 80 deg.
DEFLECTION_LABELS = ("TL", "TLF", "ST", "TRF", "TR")
NUM_DISTANCE_COMBINATIONS = len(DISTANCE_LABELS) ** len(DISTANCE_NAMES)  # 32
NUM_RULES = NUM_DISTANCE_COMBINATIONS * len(BEARING_LABELS)  # 160
#: Labels the paper prints that mean another one: Table 1 writes the bearing set RF as "LR".
_PAPER_SPELLINGS = {"LR": "RF"}

#: Rule-base name (the principle of the 145 unpublished rules) -> its file in ``configs/fnn/``.
RULE_BASE_FILES = {
    "nearest_free": "rules_160.csv",
    "right_tie": "rules_right_tie.csv",
    "free_side": "rules_free_side.csv",
    "expert_fit": "rules_expert_fit.csv",
}
DEFAULT_RULE_BASE = "nearest_free"
DEFAULT_RULES_PATH = CONFIG_DIR / RULE_BASE_FILES[DEFAULT_RULE_BASE]


def rule_base_path(name_or_path: str | os.PathLike | None = None) -> Path:
    """The file of a named rule base (:data:`RULE_BASE_FILES`), or ``name_or_path`` itself when it is a path.

    A plain name (no directory, no suffix) must be one of :data:`RULE_BASE_FILES`; anything else is a path.

    Raises:
        ValueError: an unknown name (with a suggestion and the known names).
    """
    if name_or_path is None:
        return DEFAULT_RULES_PATH
    text = str(name_or_path)
    if isinstance(name_or_path, str) and not Path(text).suffix and "/" not in text and os.sep not in text:
        check_choice("rule base", text, RULE_BASE_FILES)
        return CONFIG_DIR / RULE_BASE_FILES[text]
    return Path(name_or_path)


@dataclass(frozen=True)
class Rule:
    """One rule: ``IF d1 is distances[0] AND ... AND theta is bearing THEN TG is deflection``.

    Attributes:
        distances: five labels from :data:`DISTANCE_LABELS`, sensors d1 (left) .. d5 (right).
        bearing: a label from :data:`BEARING_LABELS`.
        deflection: a label from :data:`DEFLECTION_LABELS`.
    """

    distances: tuple[str, str, str, str, str]
    bearing: str
    deflection: str

    @property
    def antecedent(self) -> tuple[str, ...]:
        """The six input labels, d1..d5 then theta: the key that must be unique in a rule base."""
        return (*self.distances, self.bearing)

    def __str__(self) -> str:
        conditions = [f"{name} is {label}" for name, label in zip(DISTANCE_NAMES, self.distances)]
        conditions.append(f"{BEARING_NAME} is {self.bearing}")
        return f"IF {' AND '.join(conditions)} THEN {DEFLECTION_NAME} is {self.deflection}"


def _describe(antecedent: Sequence[str]) -> str:
    return f"d1..d5 = {','.join(antecedent[:5])}, theta = {antecedent[5]}"


def _parse_row(fields: Sequence[str], where: str) -> Rule:
    """One row of seven labels (d1..d5, theta, TG) -> Rule, or a ValueError naming ``where``."""
    if len(fields) != len(COLUMNS):
        raise ValueError(f"{where}: expected {len(COLUMNS)} fields ({','.join(COLUMNS)}), got {len(fields)}")
    fields = [str(field).strip() for field in fields]
    allowed = [DISTANCE_LABELS] * len(DISTANCE_NAMES) + [BEARING_LABELS, DEFLECTION_LABELS]
    for column, label, labels in zip(COLUMNS, fields, allowed):
        if label not in labels:
            hint = ""
            if _PAPER_SPELLINGS.get(label) in labels:
                hint = f" (the paper's Table 1 writes {_PAPER_SPELLINGS[label]} as {label!r}; use {_PAPER_SPELLINGS[label]})"
            raise ValueError(f"{where}: {column} label {label!r} unknown; known: {', '.join(labels)}{hint}")
    return Rule(distances=tuple(fields[:5]), bearing=fields[5], deflection=fields[6])


def _grid_position(antecedent: Sequence[str]) -> int:
    """Canonical index of a rule (see the module docstring)."""
    combination = 0
    for label in antecedent[:5]:
        combination = 2 * combination + DISTANCE_LABELS.index(label)
    return combination * len(BEARING_LABELS) + BEARING_LABELS.index(antecedent[5])


def all_antecedents() -> list[tuple[str, ...]]:
    """The 160 antecedents (d1..d5, theta) in canonical grid order."""
    return [
        (*distances, bearing)
        for distances in itertools.product(DISTANCE_LABELS, repeat=len(DISTANCE_NAMES))
        for bearing in BEARING_LABELS
    ]


class RuleBase:
    """A complete, checked 160-rule table in canonical grid order.

    Args:
        rows: 160 rows of seven labels ``(d1, d2, d3, d4, d5, theta, TG)`` in any order.
        locations: where each row came from, for error messages (default ``"row 1"``, ``"row 2"``, ...).

    Raises:
        ValueError: a row with an unknown label or the wrong number of fields, a combination given twice,
            or a combination missing; the message names the row.

    Attributes:
        rules: the 160 :class:`Rule` in canonical grid order.
        fingerprint: sha256 (hex) of :meth:`to_csv`, the canonical table; two rule bases with the same
            rules in any file order have the same fingerprint.
        distance_index: (160, 5) int array; entry ``[j, i]`` is ``2 * i + a`` with ``a`` the label index
            (0 = N, 1 = F) of input i in rule j, i.e. the column of a flattened (batch, 5, 2) membership.
        bearing_index: (160,) int array, the bearing label index of each rule.
        deflection_index: (160,) int array, the deflection label index of each rule.
    """

    def __init__(self, rows: Iterable[Sequence[str]], locations: Sequence[str] | None = None) -> None:
        rows = list(rows)
        if locations is None:
            locations = [f"row {number}" for number in range(1, len(rows) + 1)]
        by_position: dict[int, tuple[Rule, str]] = {}
        for fields, where in zip(rows, locations):
            rule = _parse_row(fields, where)
            position = _grid_position(rule.antecedent)
            if position in by_position:
                raise ValueError(
                    f"{where}: repeats the rule of {by_position[position][1]} ({_describe(rule.antecedent)}); "
                    "each combination must appear exactly once"
                )
            by_position[position] = (rule, where)
        missing = [antecedent for antecedent in all_antecedents() if _grid_position(antecedent) not in by_position]
        if missing:
            raise ValueError(
                f"rule base lacks {len(missing)} of the {NUM_RULES} combinations, first: {_describe(missing[0])}"
            )
        self.rules: tuple[Rule, ...] = tuple(by_position[position][0] for position in range(NUM_RULES))
        self.fingerprint = hashlib.sha256(self.to_csv().encode("utf-8")).hexdigest()
        self.distance_index = np.array(
            [[2 * i + DISTANCE_LABELS.index(label) for i, label in enumerate(rule.distances)] for rule in self.rules]
        )
        self.bearing_index = np.array([BEARING_LABELS.index(rule.bearing) for rule in self.rules])
        self.deflection_index = np.array([DEFLECTION_LABELS.index(rule.deflection) for rule in self.rules])

    @classmethod
    def load(cls, path: str | os.PathLike | None = None) -> RuleBase:
        """Read and check a rule table (CSV with header ``d1,d2,d3,d4,d5,theta,TG``; ``#`` lines are comments).

        Args:
            path: the CSV file, or the name of a shipped table (:data:`RULE_BASE_FILES`, e.g.
                ``"free_side"``); default ``configs/fnn/rules_160.csv`` (``nearest_free``).

        Raises:
            FileNotFoundError: no such file.
            ValueError: an unknown name, a wrong header, or a bad row (named by file and line number, see
                the class).
        """
        path = rule_base_path(path)
        rows: list[list[str]] = []
        locations: list[str] = []
        header_seen = False
        with path.open(newline="", encoding="utf-8") as file:
            for line_number, fields in enumerate(csv.reader(file), start=1):
                if not fields or fields[0].lstrip().startswith("#") or not "".join(fields).strip():
                    continue
                if not header_seen:
                    header = tuple(field.strip() for field in fields)
                    if header != COLUMNS:
                        raise ValueError(
                            f"{path}:{line_number}: header must be {','.join(COLUMNS)}, got {','.join(header)}"
                        )
                    header_seen = True
                    continue
                rows.append(fields)
                locations.append(f"{path}:{line_number}")
        if not header_seen:
            raise ValueError(f"{path}: empty rule table (no header line {','.join(COLUMNS)})")
        return cls(rows, locations)

    def to_csv(self) -> str:
        """The canonical table: header and 160 rows in grid order, ``\\n`` line ends, no comments."""
        lines = [",".join(COLUMNS)]
        lines += [",".join((*rule.antecedent, rule.deflection)) for rule in self.rules]
        return "\n".join(lines) + "\n"

    def rule_for(self, distances: Sequence[str], bearing: str) -> Rule:
        """The rule whose antecedent is ``distances`` (five N/F labels) and ``bearing``."""
        return self.rules[_grid_position((*distances, bearing))]

    def __len__(self) -> int:
        return len(self.rules)

    def __iter__(self):
        return iter(self.rules)

    def __getitem__(self, index: int) -> Rule:
        return self.rules[index]

    def __eq__(self, other: object) -> bool:
        return isinstance(other, RuleBase) and other.fingerprint == self.fingerprint

    def __hash__(self) -> int:
        return hash(self.fingerprint)

    def __repr__(self) -> str:
        return f"RuleBase({len(self)} rules, sha256 {self.fingerprint[:12]})"


def load_rule_base(path: str | os.PathLike | None = None) -> RuleBase:
    """Shorthand for :meth:`RuleBase.load` (a path or a name of :data:`RULE_BASE_FILES`); default ``nearest_free``."""
    return RuleBase.load(path)
