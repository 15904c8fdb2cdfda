"""Where the fnn config files live, and how named options are checked.

Every reading of the paper that is a choice (docs/reading_the_paper.md) is a named string option; a misspelt
option must fail loudly with a suggestion, never be ignored.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable
from ugv_common.resources import config_path

#: The shipped ``configs/fnn/``: the rule table, the Table 2 / Table 3 presets and the behaviour design.
CONFIG_DIR = config_path("fnn")


def _suggestion(value: str, choices: Iterable[str]) -> str:
    close = difflib.get_close_matches(str(value), [str(choice) for choice in choices], n=1)
    return f"; did you mean {close[0]!r}?" if close else ""


def check_choice(option: str, value: str, choices: Iterable[str]) -> str:
    """Return ``value`` if it is one of ``choices``, else raise a ValueError that lists them.

    Args:
        option: name of the option, for the message (e.g. ``"and_operator"``).
        value: the value given.
        choices: the allowed values.

    Raises:
        ValueError: ``value`` is not among ``choices``.
    """
    choices = tuple(choices)
    if value not in choices:
        raise ValueError(
            f"{option} must be one of {', '.join(map(repr, choices))}, got {value!r}"
            f"{_suggestion(value, choices)}"
        )
    return value


def reject_unknown_keys(where: str, keys: Iterable[str], known: Iterable[str]) -> None:
    """Raise a ValueError naming the first key of ``keys`` that is not in ``known``.

    Args:
        where: what the keys belong to, for the message (e.g. ``"table2.yaml"``).
        keys: the keys given.
        known: the keys allowed.
    """
    known = tuple(known)
    for key in keys:
        if key not in known:
            raise ValueError(
                f"{where}: unknown key {key!r}{_suggestion(key, known)} (known: {', '.join(known)})"
            )
